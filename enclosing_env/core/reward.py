"""The default dense reward, per robot, scale-free (every component lies in [−1, 1]).

With y_e, θ_e from Sec. 3.1, ψ⁻ from Sec. 3.1 (ψ⁻ = 2π for a robot in range with no other robot
in range), d_i0 and its value d⁻ one step earlier:

    orbit    = −min(|y_e| / R, 1)
    heading  = −|θ_e| / π
    spacing  = −min(|ψ⁻ − 2π/n| / π, 1)   for robots in range; −1 outside (0 when n = 1)
    progress = clip((d⁻ − d_i0) / (v̄·dt), −1, 1)   for robots that were outside D0, else 0

    r_i = w_orbit·orbit + w_heading·heading + w_spacing·spacing + w_progress·progress

The components are SPEC §7's errors, made per-robot and normalised; the progress term rewards
closing in on D0 from outside (Sec. 4), at most 1 per step at full speed.
"""

from __future__ import annotations

import numpy as np

from .config import RewardWeights
from .sensing import Measurements

REWARD_COMPONENTS: tuple[str, ...] = ("orbit", "heading", "spacing", "progress")


def effective_psi_minus(m: Measurements) -> np.ndarray:
    """ψ⁻ for metrics: the gap behind, or the whole circle 2π for a robot alone in range."""
    return np.where(m.sep.has_neighbour, m.sep.psi_minus, 2.0 * np.pi)


def reward_components(m: Measurements, d_prev: np.ndarray, n_agents: int, R: float,
                      v_max: float, dt: float) -> dict[str, np.ndarray]:
    """The four components, each (B, n), in [−1, 1]."""
    orbit = -np.minimum(np.abs(m.y_e) / R, 1.0)
    heading = -np.abs(m.theta_e) / np.pi
    if n_agents == 1:
        spacing = np.zeros_like(orbit)
    else:
        err = np.minimum(np.abs(effective_psi_minus(m) - 2.0 * np.pi / n_agents) / np.pi, 1.0)
        spacing = np.where(m.in_range, -err, -1.0)
    was_out = d_prev > 2.0 * R
    progress = np.where(was_out, np.clip((d_prev - m.d) / (v_max * dt), -1.0, 1.0), 0.0)
    return {"orbit": orbit, "heading": heading, "spacing": spacing, "progress": progress}


def total_reward(components: dict[str, np.ndarray], weights: RewardWeights) -> np.ndarray:
    """Weighted sum of the components."""
    return sum(getattr(weights, k) * components[k] for k in REWARD_COMPONENTS)
