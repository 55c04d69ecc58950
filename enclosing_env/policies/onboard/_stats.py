"""Running statistics of a reading, shared by the target and gap filters: second differences
(white noise), running means, and the test that tells a random walk from white noise."""

from __future__ import annotations

from typing import Any

import numpy as np


def second_difference(z: np.ndarray, hist: np.ndarray) -> np.ndarray:
    """z_k − 2z_{k−1} + z_{k−2} for readings z (M, 2) and ``hist`` (M, 2, 2), the last two (newest
    first): white noise of variance σ² gives 6σ², a smooth signal almost nothing."""
    return z - 2.0 * hist[:, 0] + hist[:, 1]


def blend(avg: np.ndarray, x: np.ndarray, lam: Any, where: np.ndarray) -> np.ndarray:
    """The exponential mean ``avg`` moved by ``lam`` towards ``x`` where ``where`` (broadcast)."""
    return np.where(where, (1.0 - lam) * avg + lam * x, avg)


def running_rate(count: np.ndarray, lam: float) -> np.ndarray:
    """The weight (M, 1) of a new sample: a running mean over the first 1/lam samples (no prior), an
    exponential one of rate ``lam`` after them."""
    return np.maximum(1.0 / np.maximum(count, 1.0), lam)[:, None]


def random_walk(c: np.ndarray, margin: float) -> np.ndarray:
    """The variance per step of a random walk under white noise, from ``c`` (..., 2): the mean
    square C0 and lag-one product C1 of a reading's step less its predicted step. White noise of
    variance r gives C0 = 2r, C1 = −r; a random walk of step variance q gives C0 = q, C1 = 0. So
    q = C0 − 2r with r = max(−C1, 0); it counts only beyond ``margin``·r, above the estimate's own
    scatter under white noise alone (about 0.3 r over 50 readings)."""
    white = np.maximum(-c[..., 1], 0.0)
    return np.maximum(c[..., 0] - (2.0 + margin) * white, 0.0)


def walk_gain(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The steady-state Kalman gain of a random walk of step variance q read under white noise of
    variance r: (√(ρ² + 4ρ) − ρ)/2, ρ = q/r (0 for q = 0, 1 for r = 0)."""
    rho = q / np.maximum(r, 1e-300)
    return np.where(q > 0.0, 2.0 / (1.0 + np.sqrt(1.0 + 4.0 / np.maximum(rho, 1e-300))), 0.0)


def dominant(walk: np.ndarray, white: np.ndarray, drift_ratio: float, sigma_min: float) -> np.ndarray:
    """Where a walk dominates a second difference: its share (walk/3) beyond ``drift_ratio`` × the
    white noise's, and beyond ``sigma_min``² (exact readings: both are float rounding)."""
    return walk / 3.0 > np.maximum(drift_ratio * white, sigma_min ** 2)


def push(hist: np.ndarray, z: np.ndarray, where: np.ndarray) -> np.ndarray:
    """``hist`` with ``z`` as its newest reading where ``where``."""
    return np.where(where[:, None, None], np.stack([z, hist[:, 0]], axis=1), hist)
