"""The per-robot observation vector and its named layout.

Default ("raw") layout, physical units, float32: every entry is a local measurement of robot i
(Sec. 2.2, Fig. 1/5); unavailable entries are 0 with their flag 0. The table of every field, its
bounds and meaning in each mode is generated from ``layout`` by ``enclosing_env.reference``
(``enclosing-env info --markdown``, docs/observation.md), so it cannot drift from the code:
in_range, target_sensed, d_target, alpha_target, has_neighbour, psi_minus, psi_plus, relay_flag,
relay_distance, relay_bearing (``RAW_FIELDS``).

``obs_mode="sincos"`` appends sin/cos of the two bearings (indices 10–13) without changing the
meaning of indices 0–9. ``obs_mode="rl"`` appends learner-friendly features computed from the raw
ones (indices 10–22; see ``RL_FIELDS``): normalised and fine-scale copies of y_e, θ_e and
Δψ = ψ⁻ − ψ⁺ — all local and independent of n — plus a far-field distance that never saturates.
``obs_mode="rl_nn"`` appends to those the nearest sensed robot's distance and bearing
(``NN_FIELDS``), so that a learner can keep clear of the others.
Optional groups (``obs_extras``, appended last, in this order, whatever the mode):

* ``"rates"`` — ``d_target_rate`` (m/s) and ``alpha_target_rate`` (rad/s): ḋ_i0 and α̇_i0 as the
  robot measures them, the change of its own (noisy) readings since its previous fresh reading
  divided by the time between them; 0 until two readings of the target exist;
* ``"age"`` — ``age``: control steps since the robot's last fresh reading (0 without dropout);
* ``"nearest"`` — ``nearest_flag``, ``nearest_distance`` (m), ``nearest_bearing`` (rad): the
  nearest sensed robot (Fig. 1's d_ij, α_ij), whatever its place on the circle;
* ``"neighbours"`` — ``ahead_distance``, ``ahead_bearing``, ``behind_distance``,
  ``behind_bearing``: the robots whose rays define ψ⁺ (ahead, the pre-neighbour) and ψ⁻ (behind,
  the next-neighbour); 0 when ``has_neighbour`` is 0.

Use ``layout(obs_mode)[name]`` rather than bare numbers.

The learner features are computed from the float32 readings (a robot computes them from what it
observes), in float64, and rounded to float32 once.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any, NamedTuple

import numpy as np

from .dynamics import _clip, _fmax, _fmin
from .jit import PI, inline, kernel, prange
from .sensing import Measurements, _orbit_error

RAW_FIELDS: tuple[str, ...] = (
    "in_range", "target_sensed", "d_target", "alpha_target", "has_neighbour",
    "psi_minus", "psi_plus", "relay_flag", "relay_distance", "relay_bearing",
)
SINCOS_FIELDS: tuple[str, ...] = (
    "sin_alpha_target", "cos_alpha_target", "sin_relay_bearing", "cos_relay_bearing",
)
#: Learner features (obs_mode="rl"), appended after the raw fields. FINE_SCALE sets the fine copies.
RL_FIELDS: tuple[str, ...] = (
    "y_e_norm", "y_e_fine", "sin_theta_e", "cos_theta_e", "theta_e_fine", "dpsi_norm", "dpsi_fine",
    "far_field", "sin_alpha_target", "cos_alpha_target", "sin_relay_bearing", "cos_relay_bearing",
    "in_d0", "d0_margin_fine",
)
FINE_SCALE = 0.25
#: Nearest-robot features (obs_mode="rl_nn" = raw + RL_FIELDS + NN_FIELDS): its distance d_ij,
#: finely up to NN_SCALE (1 beyond, or when no robot is sensed), and its bearing α_ij.
NN_FIELDS: tuple[str, ...] = ("nn_distance_fine", "nn_sin_bearing", "nn_cos_bearing")
NN_SCALE = 1.0
#: Optional groups of fields (``EnclosingConfig.obs_extras``), with their bounds.
EXTRA_FIELDS: dict[str, tuple[tuple[str, float, float], ...]] = {
    "rates": (("d_target_rate", -np.inf, np.inf), ("alpha_target_rate", -np.inf, np.inf)),
    "age": (("age", 0.0, np.inf),),
    "nearest": (("nearest_flag", 0.0, 1.0), ("nearest_distance", 0.0, np.inf),
                ("nearest_bearing", -np.pi, np.pi)),
    "neighbours": (("ahead_distance", 0.0, np.inf), ("ahead_bearing", -np.pi, np.pi),
                   ("behind_distance", 0.0, np.inf), ("behind_bearing", -np.pi, np.pi)),
}
#: The default layout's field names, in index order.
OBS_FIELDS = RAW_FIELDS


@dataclass(frozen=True)
class ObsLayout:
    """Names, indices and bounds of an observation layout."""

    fields: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]

    @property
    def dim(self) -> int:
        return len(self.fields)

    def __getitem__(self, name: str) -> int:
        try:
            return self.fields.index(name)
        except ValueError:
            raise KeyError(f"no observation field {name!r}; fields are {self.fields}") from None

    def describe(self) -> list[tuple[int, str, float, float]]:
        return [(i, f, lo, hi) for i, (f, lo, hi) in enumerate(zip(self.fields, self.low, self.high))]


def layout_for(config: Any) -> ObsLayout:
    """The observation layout of an ``EnclosingConfig``."""
    return layout(config.obs_mode, config.sensing_radius, config.obs_extras)


@cache
def layout(obs_mode: str = "raw", sensing_radius: float = np.inf, extras: tuple[str, ...] = ()) -> ObsLayout:
    """The layout for an observation mode (bounds depend on the sensing radius), with the
    optional ``extras`` groups appended."""
    pi, inf = float(np.pi), float(np.inf)
    low = [0, 0, 0, -pi, 0, 0, 0, 0, 0, -pi]
    high = [1, 1, inf, pi, 1, 2 * pi, 2 * pi, 1, float(sensing_radius), pi]
    fields = RAW_FIELDS
    if obs_mode == "sincos":
        fields = RAW_FIELDS + SINCOS_FIELDS
        low += [-1, -1, -1, -1]
        high += [1, 1, 1, 1]
    elif obs_mode in ("rl", "rl_nn"):
        fields = RAW_FIELDS + RL_FIELDS
        low += [-1] * 7 + [0] + [-1] * 4 + [0, -1]
        high += [1] * 7 + [inf] + [1] * 4 + [1, 1]
        if obs_mode == "rl_nn":
            fields += NN_FIELDS
            low += [0, -1, -1]
            high += [1, 1, 1]
    elif obs_mode != "raw":
        raise ValueError(f"obs_mode={obs_mode!r} is invalid: must be 'raw', 'sincos', 'rl' or 'rl_nn'")
    for group in extras:
        if group not in EXTRA_FIELDS:
            raise ValueError(f"obs_extras group {group!r} is unknown: choose from {tuple(EXTRA_FIELDS)}")
        for name, lo, hi in EXTRA_FIELDS[group]:
            fields += (name,)
            low.append(lo)
            high.append(hi)
    return ObsLayout(fields, tuple(float(v) for v in low), tuple(float(v) for v in high))


_MODES = {"raw": 0, "sincos": 1, "rl": 2, "rl_nn": 3}
_EXTRA_DIM = (0, len(SINCOS_FIELDS), len(RL_FIELDS), len(RL_FIELDS) + len(NN_FIELDS))
_RAW, _RL = len(RAW_FIELDS), len(RL_FIELDS)
_PSI_CAP = np.float32(2 * np.pi)  # float32 rounding can lift a value just below 2π onto it


class ObsInputs(NamedTuple):
    """What a robot observes: one robot's values in ``_robot_obs``, (B, n) arrays in
    ``_obs_kernel``'s arguments. The nearest robot's fields are read in mode "rl_nn" only."""

    in_range: bool
    sensed: bool
    d: float
    alpha: float
    has_neighbour: bool
    psi_minus: float
    psi_plus: float
    relay: bool
    relay_dist: float
    relay_bearing: float
    nn_flag: bool
    nn_dist: float
    nn_bearing: float


@inline
def _rl_features(x: ObsInputs, R: float):
    """The RL_FIELDS of one robot (a 14-tuple) from its raw observation's values (float32 in the
    observation, hence computed here from those): y_e, θ_e from (d, α) as
    ``sensing.orbit_errors``; unavailable values are 0. Reads neither the flags of range nor
    the relay's distance nor the nearest robot."""
    sensed, d, alpha = x.sensed, x.d, x.alpha
    y_e, th_e = _orbit_error(d, alpha, R) if sensed else (0.0, 0.0)
    dpsi = x.psi_minus - x.psi_plus if x.has_neighbour else 0.0
    relay, relay_bearing = x.relay, x.relay_bearing
    return (
        _clip(y_e / R, -1.0, 1.0), _clip(y_e / FINE_SCALE, -1.0, 1.0),
        np.sin(th_e) if sensed else 0.0, np.cos(th_e) if sensed else 0.0,
        _clip(th_e / FINE_SCALE, -1.0, 1.0), dpsi / (2.0 * PI), _clip(dpsi / FINE_SCALE, -1.0, 1.0),
        np.log1p(_fmax(y_e, 0.0) / R) if sensed else 0.0,
        np.sin(alpha) if sensed else 0.0, np.cos(alpha) if sensed else 0.0,
        np.sin(relay_bearing) if relay else 0.0, np.cos(relay_bearing) if relay else 0.0,
        1.0 if (sensed and d <= 2.0 * R) else 0.0,
        # how far inside D0's edge, finely: the clipped y_e/R saturates exactly at that edge
        _clip((2.0 * R - d) / FINE_SCALE, -1.0, 1.0) if sensed else -1.0,
    )


@inline
def _raw_reading(o: np.ndarray) -> ObsInputs:
    """The raw fields of an observation row (float32), widened exactly to float64."""
    f64 = np.float64
    return ObsInputs(o[0] > 0, o[1] > 0, f64(o[2]), f64(o[3]), o[4] > 0, f64(o[5]), f64(o[6]), o[7] > 0, f64(o[8]),
                     f64(o[9]), False, 0.0, 0.0)


@inline
def _robot_obs(o: np.ndarray, mode: int, R: float, x: ObsInputs) -> None:
    """One robot's observation into ``o`` (float32, the mode's width or more: the rest is left)."""
    f32 = np.float32
    sensed, relay = x.sensed, x.relay
    o[0] = f32(1.0 if x.in_range else 0.0)
    o[1] = f32(1.0 if sensed else 0.0)
    o[2] = f32(x.d if sensed else 0.0)
    o[3] = f32(x.alpha if sensed else 0.0)
    o[4] = f32(1.0 if x.has_neighbour else 0.0)
    o[5] = f32(x.psi_minus)
    o[6] = f32(x.psi_plus)
    o[7] = f32(1.0 if relay else 0.0)
    o[8] = f32(x.relay_dist)  # 0 when not relaying (Relay's convention)
    o[9] = f32(x.relay_bearing)
    if mode == 1:
        o[10] = f32(np.sin(x.alpha) if sensed else 0.0)
        o[11] = f32(np.cos(x.alpha) if sensed else 0.0)
        o[12] = f32(np.sin(x.relay_bearing) if relay else 0.0)
        o[13] = f32(np.cos(x.relay_bearing) if relay else 0.0)
    elif mode >= 2:
        feats = _rl_features(_raw_reading(o), R)  # from the float32 readings, as a robot computes them
        for k in range(14):
            o[10 + k] = f32(feats[k])
        if mode == 3:
            o[24] = f32(_fmin(x.nn_dist / NN_SCALE, 1.0) if x.nn_flag else 1.0)
            o[25] = f32(np.sin(x.nn_bearing) if x.nn_flag else 0.0)
            o[26] = f32(np.cos(x.nn_bearing) if x.nn_flag else 0.0)
    o[5] = _fmin(o[5], _PSI_CAP)
    o[6] = _fmin(o[6], _PSI_CAP)


@kernel
def _obs_kernel(mode, R, m, out):
    """out (B, n, width): every robot's observation from the (B, n) arrays of ``m`` (ObsInputs)."""
    B, n = m.d.shape
    for b in prange(B):
        for i in range(n):
            x = ObsInputs(m.in_range[b, i], m.sensed[b, i], m.d[b, i], m.alpha[b, i], m.has_neighbour[b, i],
                          m.psi_minus[b, i], m.psi_plus[b, i], m.relay[b, i], m.relay_dist[b, i],
                          m.relay_bearing[b, i], m.nn_flag[b, i], m.nn_dist[b, i], m.nn_bearing[b, i])
            _robot_obs(out[b, i], mode, R, x)


def build_observation(m: Measurements, obs_mode: str = "raw", R: float = 1.0, pad: int = 0) -> np.ndarray:
    """Observation array (B, n, obs_dim), float32, from the measurements (R for ``"rl"``).

    ``pad`` zero columns are left at the end for the ``obs_extras`` groups (filled by the caller).
    """
    B, n = m.d.shape
    mode = _MODES[obs_mode]
    nn = m.nearest
    if mode == 3 and nn is None:
        raise ValueError("obs_mode='rl_nn' needs the nearest-robot measurement: sense(..., nearest=True)")
    obs = np.zeros((B, n, _RAW + _EXTRA_DIM[mode] + pad), dtype=np.float32)
    sep, rl = m.sep, m.relay
    if nn is None:  # unused (mode < 3): any arrays of the right types
        nn_flag, nn_dist, nn_bearing = m.in_range, m.d, m.d
    else:
        nn_flag, nn_dist, nn_bearing = nn.flag, nn.dist, nn.bearing
    _obs_kernel(mode, float(R), ObsInputs(m.in_range, m.target_sensed, m.d, m.alpha, sep.has_neighbour, sep.psi_minus,
                                          sep.psi_plus, rl.flag, rl.dist, rl.bearing, nn_flag, nn_dist, nn_bearing),
                obs)
    return obs


@kernel
def _rl_kernel(raw, R, out):
    M = raw.shape[0]
    for b in prange(M):
        feats = _rl_features(_raw_reading(raw[b]), R)
        for k in range(14):
            out[b, k] = feats[k]


def rl_features(raw: np.ndarray, R: float, out: np.ndarray | None = None) -> np.ndarray:
    """The ``RL_FIELDS`` from a raw observation (..., 10): a robot computes them itself.

    y_e, θ_e as ``sensing.orbit_errors`` gives them from (d, α); unavailable values are 0.
    Returns ``out`` (float32 (..., 14) unless given).
    """
    raw = np.asarray(raw)
    if out is None:
        out = np.empty(raw.shape[:-1] + (_RL,), dtype=np.float32)
    flat = np.ascontiguousarray(raw).reshape(-1, raw.shape[-1])
    res = np.empty((flat.shape[0], _RL), dtype=out.dtype)
    _rl_kernel(flat, float(R), res)
    out[...] = res.reshape(out.shape)
    return out
