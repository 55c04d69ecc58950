"""Array helpers for the step loop: the same bits as the plain numpy expressions, fewer passes.

numpy's costs that matter here (measured at B = 1024, n = 5, and at B = 1): ``np.mod`` on floats
is ~10× an addition; a reduction along a short last axis (``x.max(axis=-1)`` over n = 5) is
~10× folding the n columns with n − 1 elementwise calls; and at B = 1 every call costs ~0.5 µs
whatever it does, so there the plain single call wins. Each helper picks accordingly.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi

#: Up to this many elements per call, numpy's per-call overhead dominates: use the one-call form
#: (measured: BatchSim.step at n = 5 is fastest with the switch near B = 50).
SMALL = 256
#: Fold a short last axis column by column up to this length (beyond, ``ufunc.reduce`` is faster).
FOLD_MAX_N = 8


def mod_2pi_near(x: np.ndarray) -> np.ndarray:
    """``np.mod(x, 2π)`` bit for bit; fast for float64 x in [−2π, 4π) (elsewhere ``np.mod``).

    numpy's float remainder is fmod plus a sign fix (r + 2π when r < 0, +0.0 for a zero result).
    In that range fmod is exact and equals x, or x − 2π for x ≥ 2π (Sterbenz: exact), so the
    result is x + k·2π with k ∈ {−1, 0, 1} — the same rounded additions numpy performs — and
    x + 0.0 turns −0.0 into +0.0 as numpy does.
    """
    if x.size <= SMALL or x.dtype != np.float64 or not (x.min() >= -TWO_PI and x.max() < 2.0 * TWO_PI):
        return np.mod(x, TWO_PI)
    k = (x < 0.0).view(np.int8) - (x >= TWO_PI).view(np.int8)
    return x + TWO_PI * k


def mod_2pi_small(x: np.ndarray) -> np.ndarray:
    """``np.mod(x, 2π)`` bit for bit for float64 x the caller knows to lie in [−2π, 2π)
    (a difference of two angles in [0, 2π)): x + 2π where x < 0, else x + 0.0."""
    if x.size <= SMALL:
        return np.mod(x, TWO_PI)
    return x + TWO_PI * (x < 0.0)


def row_reduce(ufunc: np.ufunc, x: np.ndarray) -> np.ndarray:
    """``ufunc.reduce(x, axis=-1)`` for an associative, exact ufunc (maximum, minimum,
    logical_and/or) — so the order of the fold cannot change the result."""
    n = x.shape[-1]
    if n < 2 or n > FOLD_MAX_N or x.size <= SMALL:
        return ufunc.reduce(x, axis=-1)
    acc = ufunc(x[..., 0], x[..., 1])
    for k in range(2, n):
        ufunc(acc, x[..., k], out=acc)
    return acc


def row_count(mask: np.ndarray) -> np.ndarray:
    """``mask.sum(axis=-1)`` of a boolean (…, n) array, as int64."""
    n = mask.shape[-1]
    if n < 2 or n > FOLD_MAX_N or mask.size <= SMALL:
        return mask.sum(axis=-1)
    acc = mask[..., 0].astype(np.int64)
    for k in range(1, n):
        acc += mask[..., k]
    return acc
