"""Normalised actions, an adapter concern: the core takes physical (v, ω) only.

With ``action_mode="normalized"`` an adapter's action space is [−1, 1]²; ``ActionScaler`` clips
an action to that box (the clipping is counted like a physical saturation: a user can see it in
``info``) and scales it by ``action_scale`` (default (v̄, ω̄)) — Gymnasium's ``RescaleAction``
in array form. With ``action_mode="physical"`` it passes actions through unchanged.
"""

from __future__ import annotations

import numpy as np

from .core.config import EnclosingConfig, action_box


class ActionScaler:
    """[−1, 1]² → physical (v, ω), for the adapters (env, SB3 VecEnv, RLlib through the env)."""

    def __init__(self, config: EnclosingConfig) -> None:
        self.normalized = config.action_mode == "normalized"
        self.scale = np.array(action_box(config), dtype=np.float64)
        self.scale.flags.writeable = False

    def to_physical(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(physical actions, mask (...) of actions clipped to [−1, 1]² or None) for validated
        (finite) float actions (..., 2). A finite action is clipped exactly where some |a_k| > 1;
        minimum(maximum(·)) is ``np.clip`` without its Python-level dispatch (B = 1 adapters)."""
        if not self.normalized:
            return actions, None
        m = np.abs(actions)
        clipped = (m[..., 0] > 1.0) | (m[..., 1] > 1.0)  # a reduction over a last axis of 2 is slow
        return np.minimum(np.maximum(actions, -1.0), 1.0) * self.scale, clipped

    def to_normalized(self, physical: np.ndarray) -> np.ndarray:
        """The inverse map (no clipping): what a normalised policy would emit for ``physical``."""
        return np.asarray(physical, dtype=np.float64) / self.scale if self.normalized else physical
