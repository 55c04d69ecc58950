"""Unicycle kinematics, eq. (1): exact zero-order-hold integration and physical saturation.

Arrays carry a leading batch axis: states (B, n, 3) = (x, y, θ), actions (B, n, 2) = (v, ω).
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [−π, π).

    The modulo can round a tiny negative input up to exactly π; that case is folded back to −π
    so that the half-open interval really holds.
    """
    w = np.mod(np.asarray(a) + np.pi, TWO_PI) - np.pi
    return np.where(w >= np.pi, w - TWO_PI, w)


def saturate(actions: np.ndarray, v_max: float, omega_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip (v, ω) to [−v̄, v̄] × [−ω̄, ω̄] (symmetric: v may be negative, SPEC §1).

    Returns the clipped actions and a boolean mask (…,) of where clipping happened.
    """
    bound = np.array([v_max, omega_max], dtype=np.float64)
    clipped = np.clip(actions, -bound, bound)
    return clipped, np.any(clipped != actions, axis=-1)


def unicycle_step(state: np.ndarray, actions: np.ndarray, dt: float) -> np.ndarray:
    """One exact ZOH step of ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω (a circular arc; a segment if ω = 0).

    With h = ω·dt/2: x⁺ = x + v·dt·sinc(h)·cos(θ + h), y⁺ = y + v·dt·sinc(h)·sin(θ + h),
    θ⁺ = wrap(θ + ω·dt). ``np.sinc`` is the normalised sinc, hence the division by π.
    """
    x, y, th = state[..., 0], state[..., 1], state[..., 2]
    v, w = actions[..., 0], actions[..., 1]
    h = 0.5 * dt * w
    chord = v * dt * np.sinc(h / np.pi)
    mid = th + h
    out = np.empty_like(state)
    out[..., 0] = x + chord * np.cos(mid)
    out[..., 1] = y + chord * np.sin(mid)
    out[..., 2] = wrap_angle(th + w * dt)
    return out
