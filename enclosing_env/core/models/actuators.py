"""Actuation imperfections: multiplicative noise, delay, heterogeneous speed bounds.

Applied to the commanded (v, ω) of each robot, in this order:

1. delay — the command applied now is the one given m control steps ago (zero actions until
   the first arrives);
2. noise — v ← v·(1 + σ_v·ξ_v), ω ← ω·(1 + σ_ω·ξ_ω), ξ standard normal per robot and step;
3. saturation — to the robot's own bounds v̄_i, ω̄_i (drawn per episode, uniformly in the given
   ranges, when a range is set; else the config's v̄, ω̄). Clipping is counted like any other.

The policy's action space stays the config's box: robots do not know their own bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics import _ZEROS, _at, _f64, _lead, _size
from ..jit import inline, kernel, prange
from ..validation import check_int, real_in, real_range


@dataclass(frozen=True)
class ActuatorNoise:
    """Relative σ of the noise on v and ω, the delay m (control steps), and optional ranges
    (low, high) from which each robot's v̄_i and ω̄_i are drawn per episode (within the config's
    v_max and omega_max, and a delay below the episode's n_steps: checked by ``EnclosingConfig``)."""

    v: float = 0.0
    omega: float = 0.0
    delay: int = 0
    v_max_range: tuple[float, float] | None = None
    omega_max_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "v", real_in("actuator_noise.v", self.v, 0.0, 1e3))
        set_(self, "omega", real_in("actuator_noise.omega", self.omega, 0.0, 1e3))
        check_int("actuator_noise.delay", self.delay, 0)
        if self.delay > 10_000:
            raise ValueError(f"actuator_noise.delay={self.delay!r} is invalid: must be <= 10000 control steps")
        set_(self, "delay", int(self.delay))
        for name in ("v_max_range", "omega_max_range"):
            value = getattr(self, name)
            if value is not None:
                set_(self, name, real_range(f"actuator_noise.{name}", value, 0.0, low_open=True))

    @property
    def noisy(self) -> bool:
        return self.v > 0.0 or self.omega > 0.0

    @property
    def heterogeneous(self) -> bool:
        return self.v_max_range is not None or self.omega_max_range is not None

    @property
    def active(self) -> bool:
        return self.noisy or self.delay > 0 or self.heterogeneous


@inline
def _bound(default: float, ranged: bool, low: float, high: float, u: float) -> float:
    """One robot's bound: the config's, or low + (high − low)·u drawn in the range."""
    return low + (high - low) * u if ranged else default


@kernel
def _bounds_kernel(u, defaults, ranged, low, high, out):
    n = out.shape[0]
    for i in prange(n):
        for c in range(2):
            out[i, c] = _bound(defaults[c], ranged[c], low[c], high[c], u[i, c])


def draw_bounds(model: ActuatorNoise, v_max: float, omega_max: float, u: np.ndarray) -> np.ndarray:
    """Per-robot bounds (n, 2) from uniform draws ``u`` (n, 2) in [0, 1)."""
    ranges = (model.v_max_range, model.omega_max_range)
    out = np.empty(np.shape(u))
    _bounds_kernel(_f64(u), np.array([v_max, omega_max], dtype=np.float64),
                   np.array([r is not None for r in ranges]),
                   np.array([0.0 if r is None else r[0] for r in ranges]),
                   np.array([0.0 if r is None else r[1] for r in ranges]), out)
    return out


@kernel
def _delay_kernel(queue, commands, out):
    B, m = out.shape[0], out.shape[1]
    for b in prange(B):
        for j in range(m - 1):
            out[b, j] = queue[b, j + 1]
        out[b, m - 1] = commands[b]


def delay_commands(queue: np.ndarray, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(applied now, new queue): ``queue`` (B, m, n, 2) holds the last m commands, oldest first."""
    out = np.empty(queue.shape, dtype=np.result_type(queue, commands))
    _delay_kernel(queue, commands, out)
    return queue[:, 0], out


@inline
def _perturbed(a: float, sigma: float, xi: float) -> float:
    """a·(1 + σ·ξ): a command under multiplicative noise."""
    return a * (1.0 + sigma * xi)


@kernel
def _perturb_kernel(a, sigma, xi):
    """a·(1 + σ·ξ) (L, B, n, c) for actions a and draws xi (L, B, n, c) (size-1 axes broadcast)."""
    L, B = _size(a.shape[0], xi.shape[0], 1), _size(a.shape[1], xi.shape[1], 1)
    n, c = _size(a.shape[2], xi.shape[2], 1), _size(a.shape[3], xi.shape[3], sigma.shape[0])
    out = np.empty((L, B, n, c))
    for b in prange(B):
        for ell in range(L):
            for i in range(n):
                for q in range(c):
                    out[ell, b, i, q] = _perturbed(
                        a[_at(ell, a.shape[0]), _at(b, a.shape[1]), _at(i, a.shape[2]), _at(q, a.shape[3])],
                        sigma[_at(q, sigma.shape[0])],
                        xi[_at(ell, xi.shape[0]), _at(b, xi.shape[1]), _at(i, xi.shape[2]), _at(q, xi.shape[3])])
    return out


def perturb(model: ActuatorNoise, actions: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Multiplicative noise: a·(1 + σ·ξ), ``xi`` (B, n, 2) standard normal."""
    a, x = _f64(actions), _f64(xi)
    nd = max(a.ndim, x.ndim)
    if nd > 4:  # more than three leading axes (no caller does this): fold them into one
        shape = np.broadcast_shapes(a.shape, x.shape)
        fold = (-1,) + shape[-3:]
        return _perturb_kernel(np.broadcast_to(a, shape).reshape(fold), np.array([model.v, model.omega]),
                               np.broadcast_to(x, shape).reshape(fold)).reshape(shape)
    return _perturb_kernel(_lead(a, 4), np.array([model.v, model.omega]), _lead(x, 4))[_ZEROS[4 - nd]]
