"""Unicycle kinematics, eq. (1): exact zero-order-hold integration and physical saturation.

Arrays carry a leading batch axis: states (B, n, 3) = (x, y, θ), actions (B, n, 2) = (v, ω).

Each quantity is one ``@inline`` function in the paper's symbols (``_arc``, ``_clip``), a
``@kernel`` loop over environments calling it, and the public function that shapes the arrays
and calls the kernel. The public functions broadcast like the numpy expressions they replace:
the kernels take (L, B, n, …) arrays whose size-1 axes are broadcast inside the loop (``_at``).
"""

from __future__ import annotations

import numpy as np

from .jit import TWO_PI, inline, kernel, prange, wrap

__all__ = ["TWO_PI", "wrap_angle", "saturate", "saturate_to", "unicycle_step"]

# ------------------------------------------------------------------ shared helpers
@inline
def _at(i: int, size: int) -> int:
    """Index i along an axis of ``size`` under broadcasting (a size-1 axis repeats)."""
    return np.int64(i) if size != 1 else np.int64(0)  # int64 both ways (see core.jit.row)


@inline
def _fmax(a: float, b: float) -> float:
    """``np.maximum`` for two floats (NaN propagates; b when equal, as numpy returns)."""
    return a if (a > b or a != a) else b


@inline
def _fmin(a: float, b: float) -> float:
    """``np.minimum`` for two floats (NaN propagates; b when equal, as numpy returns)."""
    return a if (a < b or a != a) else b


_NONES = tuple((None,) * k for k in range(5))
_ZEROS = tuple((0,) * k for k in range(5))


def _lead(x: np.ndarray, nd: int) -> np.ndarray:
    """``x`` as an ``nd``-dimensional view, size-1 axes prepended (broadcasting's alignment)."""
    return x if x.ndim == nd else x[_NONES[nd - x.ndim]]


@inline
def _size(s0: int, s1: int, s2: int) -> int:
    """The broadcast size of one axis of three operands (each 1 or the common size)."""
    out = s0
    if s1 != 1:
        if out != 1 and s1 != out:
            raise ValueError("operands could not be broadcast together")
        out = s1
    if s2 != 1:
        if out != 1 and s2 != out:
            raise ValueError("operands could not be broadcast together")
        out = s2
    return out


def _f64(x: object) -> np.ndarray:
    return x if type(x) is np.ndarray and x.dtype == np.float64 else np.asarray(x, dtype=np.float64)


# ------------------------------------------------------------------ wrap
@kernel
def _wrap_kernel(a: np.ndarray, out: np.ndarray) -> None:
    for i in prange(a.shape[0]):
        out[i] = wrap(a[i])


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [−π, π) (float64, the shape of ``a``).

    The modulo can round a tiny negative input up to exactly π; that case is folded back to −π
    so that the half-open interval really holds.
    """
    a = _f64(a)
    if not a.flags.c_contiguous:  # one compiled layout: a strided view would add a second
        a = a.copy()
    out = np.empty(a.shape)
    _wrap_kernel(a.reshape(-1), out.reshape(-1))
    return out


# ------------------------------------------------------------------ saturation
@inline
def _clip(a: float, low: float, high: float) -> float:
    """``np.minimum(np.maximum(a, low), high)``: the saturation of one command."""
    return _fmin(_fmax(a, low), high)


@kernel
def _saturate_kernel(a: np.ndarray, low: np.ndarray, high: np.ndarray, out: np.ndarray, clipped: np.ndarray) -> None:
    """Each row of commands a (M, c) clipped to [low, high] (M, c) into out; clipped (M,): whether
    any component of the row changed."""
    for r in prange(a.shape[0]):
        hit = False
        for q in range(a.shape[1]):
            y = _clip(a[r, q], low[r, q], high[r, q])
            out[r, q] = y
            hit |= y != a[r, q]
        clipped[r] = hit


def saturate(actions: np.ndarray, v_max: float, omega_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip (v, ω) to [−v̄, v̄] × [−ω̄, ω̄] (symmetric: v may be negative, docs/model.md §1).

    Returns the clipped actions and a boolean mask (…,) of where clipping happened.
    """
    bound = np.array([v_max, omega_max], dtype=np.float64)
    return saturate_to(actions, -bound, bound)


def saturate_to(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``saturate`` with precomputed bounds (the step loop reuses them), broadcasting like
    ``np.minimum(np.maximum(actions, low), high)``; the mask has the shape without the last axis."""
    a, lo, hi = _f64(actions), _f64(low), _f64(high)
    shape = np.broadcast_shapes(a.shape, lo.shape, hi.shape)
    out, clipped = np.empty(shape), np.empty(shape[:-1], dtype=np.bool_)
    _saturate_kernel(_rows(a, shape), _rows(lo, shape), _rows(hi, shape), _rows(out, shape), clipped.reshape(-1))
    return out, clipped


def _rows(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` broadcast to ``shape``, as rows (M, shape[-1]) (a copy where it is broadcast)."""
    return (x if x.shape == shape else np.broadcast_to(x, shape)).reshape(-1, shape[-1])


# ------------------------------------------------------------------ the arc
@inline
def _sinc(h: float) -> float:
    """sin(h)/h, 1 at h = 0."""
    return np.sin(h) / h if h != 0.0 else 1.0


@inline
def _arc(x: float, y: float, th: float, v: float, w: float, tau: float) -> tuple[float, float, float]:
    """One exact ZOH step of eq. (1) over τ: (x⁺, y⁺, θ⁺).

    With h = ω·τ/2: x⁺ = x + v·τ·sinc(h)·cos(θ + h), y⁺ = y + v·τ·sinc(h)·sin(θ + h),
    θ⁺ = wrap(θ + ω·τ), sinc(h) = sin(h)/h (1 at h = 0).
    """
    h = 0.5 * tau * w
    chord = v * tau * _sinc(h)
    mid = th + h
    return x + chord * np.cos(mid), y + chord * np.sin(mid), wrap(th + w * tau)


@kernel
def _unicycle_kernel(s: np.ndarray, a: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The arcs (L, B, n, 3) of states s (L, B, n, 3) under actions a (L, B, n, 2) over
    τ (L, B, n); the inputs' size-1 axes broadcast."""
    L = _size(s.shape[0], a.shape[0], tau.shape[0])
    B = _size(s.shape[1], a.shape[1], tau.shape[1])
    n = _size(s.shape[2], a.shape[2], tau.shape[2])
    out = np.empty((L, B, n, 3))
    for b in prange(B):
        bs, ba, bt = _at(b, s.shape[1]), _at(b, a.shape[1]), _at(b, tau.shape[1])
        for ell in range(L):
            ls, la, lt = _at(ell, s.shape[0]), _at(ell, a.shape[0]), _at(ell, tau.shape[0])
            for i in range(n):
                i_s, i_a = _at(i, s.shape[2]), _at(i, a.shape[2])
                x, y, th = _arc(s[ls, bs, i_s, 0], s[ls, bs, i_s, 1], s[ls, bs, i_s, 2],
                                a[la, ba, i_a, 0], a[la, ba, i_a, 1], tau[lt, bt, _at(i, tau.shape[2])])
                out[ell, b, i, 0] = x
                out[ell, b, i, 1] = y
                out[ell, b, i, 2] = th
    return out


def unicycle_step(state: np.ndarray, actions: np.ndarray, dt: float | np.ndarray) -> np.ndarray:
    """One exact ZOH step of ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω (a circular arc; a segment if ω = 0).

    ``state`` (…, 3), ``actions`` (…, 2), ``dt`` a number or an array of step lengths (…);
    the leading axes broadcast. See ``_arc`` for the formula.
    """
    s, a, tau = _f64(state), _f64(actions), _f64(dt)
    nd = max(s.ndim - 1, a.ndim - 1, tau.ndim)
    if nd > 3:  # more than three leading axes (no caller does this): fold them into one
        shape = np.broadcast_shapes(s.shape[:-1], a.shape[:-1], tau.shape)
        fold = (-1,) + shape[-2:]
        out = _unicycle_kernel(np.broadcast_to(s, shape + (3,)).reshape(fold + (3,)),
                               np.broadcast_to(a, shape + (2,)).reshape(fold + (2,)),
                               np.broadcast_to(tau, shape).reshape(fold))
        return out.reshape(shape + (3,))
    return _unicycle_kernel(_lead(s, 4), _lead(a, 4), _lead(tau, 3))[_ZEROS[3 - nd]]
