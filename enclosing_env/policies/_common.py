"""Shared plumbing of the reference controllers: parameter checks, the observation groups a law
needs, named field access, the tracking fallback and the final saturation.

Every controller built on ``LocalController`` is a pure function of one robot's observation row:
``act(obs (..., obs_dim)) -> (..., 2)`` physical (v, ω), saturated to (v̄, ω̄), never NaN.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..core.config import EnclosingConfig
from ..core.dynamics import saturate
from ..core.observation import layout_for
from ..core.sensing import orbit_errors
from .base import real_observation

#: Floor on distances used as denominators (d_i0 = 0 exactly has no defined bearing).
D_FLOOR = 1e-9

_RAW = ("in_range", "target_sensed", "d_target", "alpha_target", "has_neighbour",
        "psi_minus", "psi_plus", "relay_flag", "relay_distance", "relay_bearing")
_GROUP_FIELDS = {
    "rates": ("d_target_rate", "alpha_target_rate"),
    "age": ("age",),
    "nearest": ("nearest_flag", "nearest_distance", "nearest_bearing"),
    "neighbours": ("ahead_distance", "ahead_bearing", "behind_distance", "behind_bearing"),
}


def check_param(name: str, value: Any, *, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False) -> float:
    """``float(value)`` if it is a finite real in the stated interval, else ``ValueError`` naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} is invalid: must be a real number")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name}={value!r} is invalid: must be finite")
    if low is not None and (x <= low if low_open else x < low):
        raise ValueError(f"{name}={value!r} is invalid: must be {'>' if low_open else '>='} {low:g}")
    if high is not None and (x >= high if high_open else x > high):
        raise ValueError(f"{name}={value!r} is invalid: must be {'<' if high_open else '<='} {high:g}")
    return x


def check_wrapper_args(inner: Any, config: Any, config_name: str, params: Any, kwargs: dict[str, Any],
                       who: str) -> None:
    """The checks an onboard wrapper (``Estimator``, ``SafetyFilter``) makes of its arguments: an ``inner``
    with ``act(obs)``, an ``EnclosingConfig`` (argument ``config_name``), parameters as ``params=`` or as
    keywords, not both; ``ValueError`` naming the offending one."""
    if not callable(getattr(inner, "act", None)):
        raise ValueError(f"inner={type(inner).__name__} is invalid: it has no act(obs) method")
    if not isinstance(config, EnclosingConfig):
        raise ValueError(f"{config_name}={config!r} is invalid: must be an EnclosingConfig")
    if params is not None and kwargs:
        raise ValueError(f"give the {who}'s parameters either as params= or as keywords, not both")


def param(default: float | None, **bounds: Any) -> Any:
    """A parameter record's real field with its check beside it: ``check_fields`` gives it to
    ``check_param(name, value, **bounds)``. A bound given as a field's name is that field's
    (already checked) value; a None default means None is allowed (it stands for "not given")."""
    return dataclasses.field(default=default, metadata={"bounds": bounds})


def check_fields(record: Any) -> None:
    """Check every ``param`` field of a frozen dataclass in field order, storing ``float(value)``."""
    for f in dataclasses.fields(record):
        if "bounds" not in f.metadata:
            continue
        value = getattr(record, f.name)
        if value is None and f.default is None:
            continue
        bounds = {k: getattr(record, b) if isinstance(b, str) else b for k, b in f.metadata["bounds"].items()}
        object.__setattr__(record, f.name, check_param(f.name, value, **bounds))


def require_extras(config: EnclosingConfig, groups: tuple[str, ...], who: str) -> None:
    """``ValueError`` naming every observation group in ``groups`` that ``config`` lacks."""
    missing = [g for g in groups if g not in config.obs_extras]
    if missing:
        want = tuple(dict.fromkeys(tuple(config.obs_extras) + tuple(missing)))
        raise ValueError(
            f"{who} needs the observation group(s) {tuple(missing)} but config.obs_extras="
            f"{tuple(config.obs_extras)}; build the config with EnclosingConfig(obs_extras={want!r}) "
            f"(or config.replace(obs_extras={want!r}))")


def tracking_fallback(f: dict[str, np.ndarray], v_out: float, k_alpha: float) -> np.ndarray:
    """The tracking law that ``HybridPolicy`` uses outside D0 (docs/model.md §4): v = v_out·cos α,
    ω = k_α·α with α the bearing of the target if sensed, else of the relay robot; v = ω = 0 when
    neither is sensed. Returns (..., 2)."""
    sensed = f["target_sensed"] > 0.5
    follows = sensed | (f["relay_flag"] > 0.5)
    alpha = np.where(sensed, f["alpha_target"], f["relay_bearing"])
    v = np.where(follows, v_out * np.cos(alpha), 0.0)
    w = np.where(follows, k_alpha * alpha, 0.0)
    return np.stack([v, w], axis=-1)


class LocalController:
    """Base of the reference controllers: subclasses set ``required_extras`` and implement
    ``_law(f) -> (..., 2)`` from the named fields ``f`` (float64 arrays of the leading shape,
    plus ``y_e``, ``theta_e`` from ``core.sensing.orbit_errors``)."""

    #: Observation groups (``EnclosingConfig.obs_extras``) the law reads.
    required_extras: tuple[str, ...] = ()

    def __init__(self, config: EnclosingConfig) -> None:
        if not isinstance(config, EnclosingConfig):
            raise ValueError(f"config={config!r} is invalid: must be an EnclosingConfig")
        require_extras(config, self.required_extras, type(self).__name__)
        self.config = config
        self.layout = layout_for(config)
        names = _RAW + tuple(n for g in self.required_extras for n in _GROUP_FIELDS[g])
        self._idx = {name: self.layout[name] for name in names}

    def _fields(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        what = f"observation (obs_mode={self.config.obs_mode!r}, obs_extras={self.config.obs_extras!r})"
        o = real_observation(obs, self.layout.dim, what).astype(np.float64, copy=False)
        if not np.all(np.isfinite(o)):
            raise ValueError("observation contains non-finite values")
        f = {name: o[..., i] for name, i in self._idx.items()}
        f["y_e"], f["theta_e"] = orbit_errors(f["d_target"], f["alpha_target"], self.config.R)
        return f

    def _law(self, f: dict[str, np.ndarray]) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Saturated physical actions (..., 2) = (v, ω)."""
        raw = self._law(self._fields(obs))
        return saturate(raw, self.config.v_max, self.config.omega_max)[0]


def reset_mask(rows: Any, robots: int | None, who: str) -> np.ndarray | None:
    """The robots a stateful controller's ``reset(rows)`` restarts: None (``reset()``: every robot),
    or ``rows`` as a boolean mask (M,) over the flattened robots, M = ``robots`` (the state's size;
    None: no state yet, any length). Anything else is refused with a ``ValueError`` naming it: an
    integer or an index array is ambiguous (``reset(100)`` would restart robot row 100, not start
    100 new episodes), so it is not accepted."""
    if rows is None:
        return None
    mask = np.asarray(rows)
    if mask.dtype != np.bool_ or mask.ndim != 1:
        raise ValueError(f"{who}.reset(rows={rows!r}) is invalid: call reset() to restart every robot, or "
                         "reset(mask) with a boolean mask over the robots (an integer or an index array is "
                         "not accepted: reset(100) would restart robot row 100, not 100 new episodes)")
    if robots is not None and len(mask) != robots:
        raise ValueError(f"{who}.reset(rows=...) is invalid: the mask has {len(mask)} entries, the state "
                         f"{robots} robots")
    return mask


def reset_inner(inner: Any, rows: np.ndarray | None) -> None:
    """Pass a wrapper's ``reset(rows)`` (None or a boolean mask, ``reset_mask``) on to the
    controller it wraps, if that one has a reset (a stateful controller: ``SafetyFilter``,
    ``Estimator``)."""
    inner_reset = getattr(inner, "reset", None)
    if callable(inner_reset):
        if rows is None:
            inner_reset()
        else:
            inner_reset(rows)


def wrapper_reset(inner: Any, rows: Any, robots: int | None, who: str) -> np.ndarray | None:
    """A wrapper's ``reset(rows)``: checks ``rows`` (``reset_mask``), passes the reset on to ``inner``
    (``reset_inner``) and returns the mask of the robots to restart, or None when the wrapper drops
    all of its state (``reset()``, or no state yet: ``robots`` None)."""
    mask = reset_mask(rows, robots, who)
    reset_inner(inner, mask)
    return None if robots is None else mask
