"""Comparison metrics of SPEC §7: spacing and orbit errors, formation-holds, convergence time,
minimum pairwise distance. Batched over a leading axis; computed per step, so long episodes
never need their trajectories stored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .reward import effective_psi_minus
from .sensing import Measurements


@dataclass(frozen=True)
class TeamMetrics:
    """Episode-level quantities at one instant, each (B,)."""

    spacing_error: np.ndarray      # e_ψ = max over robots in range of |ψ⁻_i − 2π/n| (2π if none)
    y_error: np.ndarray            # max_i |y_e|
    theta_error: np.ndarray        # max_i |θ_e|
    all_in_range: np.ndarray       # every robot in D0 \ Z0
    holds: np.ndarray              # formation holds at tolerance tol
    holds_fine: np.ndarray         # ... at tol_fine
    min_distance: np.ndarray       # minimum pairwise distance (inf when n = 1)


def spacing_error(m: Measurements, n_agents: int) -> np.ndarray:
    """e_ψ = max over robots in range of |ψ⁻_i − 2π/n|; 2π when no robot is in range."""
    err = np.abs(effective_psi_minus(m) - 2.0 * np.pi / n_agents)
    worst = np.max(np.where(m.in_range, err, 0.0), axis=-1)
    return np.where(m.in_range.any(axis=-1), worst, 2.0 * np.pi)


def formation_holds(e_psi: np.ndarray, e_y: np.ndarray, e_theta: np.ndarray,
                    all_in_range: np.ndarray, tol: float) -> np.ndarray:
    """All robots in range and all three errors below ``tol`` (SPEC §7)."""
    return all_in_range & (e_psi < tol) & (e_y < tol) & (e_theta < tol)


def min_pairwise_distance(pos: np.ndarray) -> np.ndarray:
    """Minimum distance over pairs of robots, positions (B, n, 2) → (B,). Exact.

    Sweep over robots sorted by x: pairs k places apart in that order are examined for
    k = 1, 2, … until every such pair is further apart in x than the best distance so far
    (further offsets can only be further apart). Near O(n log n) for spread-out robots.
    """
    B, n, _ = pos.shape
    best = np.full(B, np.inf)
    if n < 2:
        return best
    order = np.argsort(pos[..., 0], axis=1)
    x = np.take_along_axis(pos[..., 0], order, axis=1)
    y = np.take_along_axis(pos[..., 1], order, axis=1)
    for k in range(1, n):  # offsets in sorted order, not robots
        dx = x[:, k:] - x[:, :-k]
        if not np.any(dx < best[:, None]):
            break
        best = np.minimum(best, np.hypot(dx, y[:, k:] - y[:, :-k]).min(axis=1))
    return best


def close_pairs(pos: np.ndarray, distance: float) -> np.ndarray:
    """Which pairs of robots are strictly closer than ``distance``: positions (B, n, 2) →
    (B, n(n−1)/2) bool, pairs (i < j) in ``np.triu_indices(n, 1)`` order. O(B·n²); call it
    only for the environments that need it (e.g. where ``min_pairwise_distance < distance``).
    """
    i, j = np.triu_indices(pos.shape[-2], 1)
    diff = pos[..., i, :] - pos[..., j, :]
    return np.hypot(diff[..., 0], diff[..., 1]) < distance


def team_metrics(m: Measurements, pos: np.ndarray, n_agents: int, tol: float,
                 tol_fine: float) -> TeamMetrics:
    """All of SPEC §7's per-instant quantities."""
    e_psi = spacing_error(m, n_agents)
    e_y = np.max(np.abs(m.y_e), axis=-1)
    e_th = np.max(np.abs(m.theta_e), axis=-1)
    allin = m.in_range.all(axis=-1)
    return TeamMetrics(e_psi, e_y, e_th, allin,
                       formation_holds(e_psi, e_y, e_th, allin, tol),
                       formation_holds(e_psi, e_y, e_th, allin, tol_fine),
                       min_pairwise_distance(pos))


def convergence_time(holds: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Earliest time after which the formation holds until the end (NaN if it never settles).

    ``holds`` (T, …) sampled at ``times`` (T,). If it holds at the last sample, the answer is
    the time of the first sample of the final unbroken run of True.
    """
    holds = np.asarray(holds, dtype=bool)
    T = holds.shape[0]
    idx = np.arange(T).reshape((T,) + (1,) * (holds.ndim - 1))
    last_fail = np.max(np.where(~holds, idx, -1), axis=0)
    start = np.minimum(last_fail + 1, T - 1)
    return np.where(holds[-1], np.asarray(times)[start], np.nan)


class ConvergenceTracker:
    """Incremental ``convergence_time``: feed (holds, t) each step, read ``result()`` at the end."""

    def __init__(self, batch: int) -> None:
        self.since = np.full(batch, np.nan)
        self._prev = np.zeros(batch, dtype=bool)

    def update(self, holds: np.ndarray, t: float) -> None:
        self.since = np.where(holds, np.where(self._prev, self.since, t), np.nan)
        self._prev = np.asarray(holds, dtype=bool).copy()

    def result(self) -> np.ndarray:
        """Convergence time per environment (NaN where the formation does not hold now)."""
        return self.since.copy()
