"""A safety filter for any controller: a one-period look-ahead on its action.

``SafetyFilter(inner, inner_config)`` wraps a policy (a learned one, typically) that reads the
observation layout of ``inner_config``. The filter's own configuration adds the ``"nearest"``
observation group (the nearest sensed robot's distance d_ij and bearing α_ij, whatever its place
on the circle: a stalled robot is still an obstacle); the inner policy is given exactly its own
fields, picked out of the filter's observation by name.

Each control instant, the filter predicts the robot's exact arc over the next control period
(the unicycle under the held action, sampled ``samples`` times) in the robot's own frame, for
the inner action and a few alternatives: the speed scaled by ``SPEED_SCALES``, with the inner
turn rate or a turn away from the nearest robot at ``turn`` × the turn-rate scale. A candidate is
safe when, along its arc, treating the nearest robot and the target as fixed at their measured
positions:

* the nearest robot stays at least min(``d_min``, its current distance) away;
* the target stays at least min(r0 + ``z0_margin``, its current distance) away (Z0);
* for a robot inside D0, the target stays within max(2R − ``d0_margin``, its current distance).

The filter applies the safe candidate closest to the inner action (cost |Δv|/v̄ + ``w_cost`` ·
|Δω|/ω̄); standing still is always safe (no distance changes), so one always exists. The inner
action is kept whenever it is safe.

This is a heuristic on measured (possibly noisy) distances, for the nearest robot only, with the
other robot's motion unknown (``d_min`` must cover what the other robot can close in one period):
not a certificate. Its effect is measured at physics resolution by ``evaluation.evaluate``
(README's learned-policy section).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.config import OBS_EXTRAS, EnclosingConfig
from ..core.observation import layout_for
from ._common import check_param

#: Defaults of the filter (m, m, m, fraction of the turn-rate scale, arc samples, cost weight).
FILTER_DEFAULTS: dict[str, float] = dict(d_min=0.35, z0_margin=0.05, d0_margin=0.1, turn=0.6, samples=10, w_cost=0.3)
#: Speed fractions of the candidates (the inner speed times each).
SPEED_SCALES: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25, 0.0)


def filter_config(config: EnclosingConfig) -> EnclosingConfig:
    """``config`` with the ``"nearest"`` observation group added (the filter reads it)."""
    if "nearest" in config.obs_extras:
        return config
    extras = tuple(g for g in OBS_EXTRAS if g in config.obs_extras or g == "nearest")
    return config.replace(obs_extras=extras)


class SafetyFilter:
    """``inner`` (reading ``inner_config``'s observations) followed by the barriers of the module
    docstring. ``self.config`` is the configuration to evaluate it in (``inner_config`` plus the
    ``"nearest"`` group); ``act(obs)`` takes observations of that layout."""

    required_extras: tuple[str, ...] = ("nearest",)

    def __init__(self, inner: Any, inner_config: EnclosingConfig, *, d_min: float = FILTER_DEFAULTS["d_min"],
                 z0_margin: float = FILTER_DEFAULTS["z0_margin"], d0_margin: float = FILTER_DEFAULTS["d0_margin"],
                 turn: float = FILTER_DEFAULTS["turn"], samples: int = int(FILTER_DEFAULTS["samples"]),
                 w_cost: float = FILTER_DEFAULTS["w_cost"]) -> None:
        if not callable(getattr(inner, "act", None)):
            raise ValueError(f"inner={type(inner).__name__} is invalid: it has no act(obs) method")
        if not isinstance(inner_config, EnclosingConfig):
            raise ValueError(f"inner_config={inner_config!r} is invalid: must be an EnclosingConfig")
        self.inner = inner
        self.inner_config = inner_config
        self.d_min = check_param("d_min", d_min, low=0.0)
        self.z0_margin = check_param("z0_margin", z0_margin, low=0.0)
        self.d0_margin = check_param("d0_margin", d0_margin, low=0.0)
        self.turn = check_param("turn", turn, low=0.0, high=1.0)
        self.w_cost = check_param("w_cost", w_cost, low=0.0)
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 1 <= samples <= 1000:
            raise ValueError(f"samples={samples!r} is invalid: must be an integer in [1, 1000]")
        self.samples = int(samples)
        if self.d0_margin >= inner_config.R:
            raise ValueError(f"d0_margin={d0_margin!r} is invalid: must be < R={inner_config.R!r}")
        self.config = filter_config(inner_config)
        outer, own = layout_for(self.config), layout_for(inner_config)
        self._dim = outer.dim
        self._inner_idx = np.array([outer[f] for f in own.fields])
        self._f = {k: outer[k] for k in ("target_sensed", "d_target", "alpha_target", "nearest_flag",
                                         "nearest_distance", "nearest_bearing")}
        scale = inner_config.action_scale or (inner_config.v_max, inner_config.omega_max)
        self._v_bound, self._w_bound = float(scale[0]), float(scale[1])
        self._t = inner_config.dt * np.arange(1, self.samples + 1) / self.samples

    def params(self) -> dict[str, float]:
        return dict(d_min=self.d_min, z0_margin=self.z0_margin, d0_margin=self.d0_margin, turn=self.turn,
                    samples=self.samples, w_cost=self.w_cost)

    def _arcs(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (x ahead, y left) along the arcs of (v, ω) (shape (N, C)) at the sample
        times: (N, C, K) each."""
        t = self._t
        wt = w[..., None] * t
        small = np.abs(w[..., None]) < 1e-9
        safe_w = np.where(small, 1.0, w[..., None])
        x = np.where(small, v[..., None] * t, v[..., None] * np.sin(wt) / safe_w)
        y = np.where(small, 0.5 * v[..., None] * w[..., None] * t * t, v[..., None] * (1.0 - np.cos(wt)) / safe_w)
        return x, y

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.shape[-1] != self._dim:
            raise ValueError(f"observations have {obs.shape[-1]} fields, expected {self._dim} (the filter's "
                             "layout: the inner policy's plus the nearest robot)")
        lead = obs.shape[:-1]
        a = np.array(self.inner.act(obs[..., self._inner_idx]), dtype=np.float64).reshape(-1, 2)
        o = obs.reshape(-1, obs.shape[-1]).astype(np.float64)
        f = {k: o[:, i] for k, i in self._f.items()}
        v0, w0 = a[:, 0], a[:, 1]
        side = np.where(np.sin(f["nearest_bearing"]) >= 0.0, -1.0, 1.0)  # turn away from the nearest robot
        s = np.array(SPEED_SCALES)
        vc = np.concatenate([v0[:, None] * s, v0[:, None] * s], axis=1)           # (N, C)
        wc = np.concatenate([np.repeat(w0[:, None], len(s), 1),
                             np.repeat((side * self.turn * self._w_bound)[:, None], len(s), 1)], axis=1)
        x, y = self._arcs(vc, wc)
        ok = np.ones(vc.shape, dtype=bool)
        nn = f["nearest_flag"] > 0.5
        dn, bn = f["nearest_distance"], f["nearest_bearing"]
        ox, oy = (dn * np.cos(bn))[:, None, None], (dn * np.sin(bn))[:, None, None]
        dist_n = np.hypot(x - ox, y - oy).min(axis=-1)
        ok &= ~nn[:, None] | (dist_n >= np.minimum(self.d_min, dn)[:, None] - 1e-9)
        sensed = f["target_sensed"] > 0.5
        dt_, at = f["d_target"], f["alpha_target"]
        tx, ty = (dt_ * np.cos(at))[:, None, None], (dt_ * np.sin(at))[:, None, None]
        dist_t = np.hypot(x - tx, y - ty)
        R, r0 = self.inner_config.R, self.inner_config.r0
        ok &= ~sensed[:, None] | (dist_t.min(axis=-1) >= np.minimum(r0 + self.z0_margin, dt_)[:, None] - 1e-9)
        inside = sensed & (dt_ <= 2.0 * R)
        ok &= ~inside[:, None] | (dist_t.max(axis=-1) <= np.maximum(2.0 * R - self.d0_margin, dt_)[:, None] + 1e-9)
        ok[:, len(s) - 1] = True  # standing still (inner turn rate) changes no distance
        cost = np.abs(vc - v0[:, None]) / self._v_bound + self.w_cost * np.abs(wc - w0[:, None]) / self._w_bound
        pick = np.argmin(np.where(ok, cost, np.inf), axis=1)
        rows = np.arange(len(pick))
        out = np.stack([vc[rows, pick], wc[rows, pick]], axis=-1)
        return out.reshape(lead + (2,))


__all__ = ["FILTER_DEFAULTS", "SPEED_SCALES", "SafetyFilter", "filter_config"]
