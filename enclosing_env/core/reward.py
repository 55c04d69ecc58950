"""The dense reward, per robot, scale-free: every component lies in [−1, 1].

With y_e, θ_e from Sec. 3.1, ψ± from Sec. 3.1 (ψ⁻ = 2π for a robot in range with no other robot
in range), Δψ = ψ⁻ − ψ⁺, d_i0 and its value d⁻ one step earlier, v the applied forward speed:

default components (weights 1, 0.5, 1, 1):
    orbit    = −min(|y_e| / R, 1)
    heading  = −|θ_e| / π
    spacing  = −min(|ψ⁻ − 2π/n| / π, 1)   for robots in range; −1 outside (0 when n = 1)
    progress = clip((d⁻ − d_i0) / (v̄·dt), −1, 1)   for robots that were outside D0, else 0
shaping components (weight 0 unless chosen, e.g. ``RewardWeights.rl()``):
    local_spacing = −min(|Δψ| / π, 1) in range with a neighbour, −1 out of range, else 0
    fine_orbit    = −min(|y_e| / 0.1, 1);  fine_heading = −min(|θ_e| / 0.1, 1)
    fine_spacing  = −min(|Δψ| / 0.1, 1) in range with a neighbour, −1 out of range, else 0
    speed         = −clip(1 − v / speed_ref, 0, 1)   (a soft floor on forward speed)
    exit          = −1 on the step a robot leaves D0
    proximity     = −clip((0.3 − d_nn) / 0.25, 0, 1), d_nn the nearest robot's distance (m)
    z0            = −1 while a robot is in Z0

    r_i = Σ_k w_k · component_k

The default terms are errors of docs/metrics.md made per-robot; the progress term rewards closing in on
D0 from outside (Sec. 4). The shaping terms follow baselines/README.md: robots do not know n, so the
learnable spacing signal is the local one (ψ⁻ = ψ⁺ at the even formation); fine L1 terms give a
gradient near the orbit; without the speed floor, policies learn to park on the circle.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from .config import EnclosingConfig, RewardWeights
from .dynamics import _clip, _fmin
from .jit import PI, TWO_PI, inline, kernel, prange
from .sensing import Measurements

REWARD_COMPONENTS: tuple[str, ...] = ("orbit", "heading", "spacing", "progress", "local_spacing",
                                      "fine_orbit", "fine_heading", "fine_spacing", "speed", "exit",
                                      "proximity", "z0")
FINE = 0.1  # about twice the success tolerance (baselines/README.md)
PROX_FAR, PROX_SPAN = 0.3, 0.25  # proximity penalty: 0 beyond 0.3 m, −1 at 0.05 m and closer


@inline
def _psi_minus_eff(has: bool, psi_minus: float) -> float:
    """ψ⁻ for metrics: the gap behind, or the whole circle 2π for a robot alone in range."""
    return psi_minus if has else TWO_PI


class RewardParams(NamedTuple):
    """What the reward needs of the configuration."""

    n_agents: int
    R: float
    r0: float
    closing_scale: float    # v̄·dt: the progress term's scale
    speed_ref: float        # the speed floor's reference speed


class RewardInputs(NamedTuple):
    """What a robot's reward reads: one robot's values in ``_robot_reward``, (B, n) arrays in
    ``_reward_kernel``'s arguments."""

    y_e: float
    theta_e: float
    in_range: bool
    has_neighbour: bool
    psi_minus: float
    psi_plus: float
    in_d0: bool
    d: float
    d_prev: float           # d_i0 one step earlier
    v: float                # the applied forward speed
    nn_flag: bool           # a nearest robot is sensed (False without that measurement)
    nn_dist: float


@inline
def _robot_reward(x: RewardInputs, n_team: float, scalar_n: bool, p: RewardParams):
    """The REWARD_COMPONENTS of one robot, in that order (a 12-tuple). ``n_team``: the team size
    (the config's n with ``scalar_n``, where n = 1 means no spacing term; else n_alive)."""
    ay, ath = abs(x.y_e), abs(x.theta_e)
    out_val = -1.0 if n_team > 1 else 0.0  # out of range: no spacing to speak of for a robot alone
    if scalar_n and n_team == 1:
        spacing = 0.0
    elif x.in_range:
        spacing = -_fmin(abs(_psi_minus_eff(x.has_neighbour, x.psi_minus) - TWO_PI / n_team) / PI, 1.0)
    else:
        spacing = out_val
    adpsi = abs(x.psi_minus - x.psi_plus)
    no_neighbour = 0.0 if x.in_range else out_val
    was_out = x.d_prev > 2.0 * p.R
    return (
        -_fmin(ay / p.R, 1.0),                                                  # orbit
        -ath / PI,                                                              # heading
        spacing,                                                                # spacing
        _clip((x.d_prev - x.d) / p.closing_scale, -1.0, 1.0) if was_out else 0.0,  # progress
        -_fmin(adpsi / PI, 1.0) if x.has_neighbour else no_neighbour,           # local_spacing
        -_fmin(ay / FINE, 1.0),                                                 # fine_orbit
        -_fmin(ath / FINE, 1.0),                                                # fine_heading
        -_fmin(adpsi / FINE, 1.0) if x.has_neighbour else no_neighbour,         # fine_spacing
        -_clip(1.0 - x.v / p.speed_ref, 0.0, 1.0),                              # speed
        0.0 if (was_out or x.in_d0) else -1.0,                                  # exit
        -_clip((PROX_FAR - x.nn_dist) / PROX_SPAN, 0.0, 1.0) if x.nn_flag else 0.0,  # proximity
        -1.0 if x.d < p.r0 else 0.0,                                            # z0
    )


@kernel
def _reward_kernel(m, use_nearest, alive, use_alive, p, out):
    """out (12, B, n): every robot's components from the (B, n) arrays of ``m`` (RewardInputs);
    with ``use_alive``, failed robots get 0 and the team is the alive robots."""
    B, N = m.d.shape
    for b in prange(B):
        n_team = float(p.n_agents)
        if use_alive:
            count = 0
            for i in range(N):
                if alive[b, i]:
                    count += 1
            n_team = float(count)
        for i in range(N):
            if use_alive and not alive[b, i]:
                for c in range(12):
                    out[c, b, i] = 0.0
                continue
            x = RewardInputs(m.y_e[b, i], m.theta_e[b, i], m.in_range[b, i], m.has_neighbour[b, i],
                             m.psi_minus[b, i], m.psi_plus[b, i], m.in_d0[b, i], m.d[b, i], m.d_prev[b, i],
                             m.v[b, i], use_nearest and m.nn_flag[b, i], m.nn_dist[b, i])
            r = _robot_reward(x, n_team, not use_alive, p)
            for c in range(12):
                out[c, b, i] = r[c]


@kernel
def _psi_eff_kernel(has, psi_minus, out):
    B, N = out.shape
    for b in prange(B):
        for i in range(N):
            out[b, i] = _psi_minus_eff(has[b, i], psi_minus[b, i])


def effective_psi_minus(m: Measurements) -> np.ndarray:
    """ψ⁻ for metrics: the gap behind, or the whole circle 2π for a robot alone in range."""
    sep = m.sep
    out = np.empty(sep.psi_minus.shape)
    _psi_eff_kernel(sep.has_neighbour, sep.psi_minus, out)
    return out


def reward_params(config: EnclosingConfig) -> RewardParams:
    return RewardParams(config.n_agents, float(config.R), float(config.r0), float(config.v_max * config.dt),
                        float(config.reward_weights.speed_ref))


def reward_components(m: Measurements, d_prev: np.ndarray, v: np.ndarray,
                      config: EnclosingConfig, alive: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """All components, each (B, n), in [−1, 1].

    With failures, ``alive`` (B, n) marks the robots still in the team: the spacing target is
    2π/n_alive and failed robots get 0 in every component.
    """
    B, n = m.d.shape
    out = np.empty((len(REWARD_COMPONENTS), B, n))
    sep, nn = m.sep, m.nearest
    use_alive = alive is not None and not alive.all()
    inputs = RewardInputs(m.y_e, m.theta_e, m.in_range, sep.has_neighbour, sep.psi_minus, sep.psi_plus, m.in_d0,
                          m.d, np.asarray(d_prev, np.float64), np.asarray(v, np.float64),
                          m.in_range if nn is None else nn.flag, m.d if nn is None else nn.dist)
    _reward_kernel(inputs, nn is not None, alive if use_alive else m.in_range, use_alive, reward_params(config), out)
    return Components(out)


@inline
def _total(r, w: np.ndarray) -> float:
    """Σ_k w_k·r_k over one robot's components ``r`` (a tuple or a vector, in the order of ``w``);
    zero weights are skipped (only a speed-up: every component is finite)."""
    acc = 0.0
    for k in range(w.shape[0]):
        if w[k] != 0.0:
            acc += w[k] * r[k]
    return acc


@kernel
def _total_kernel(stack, w, out):
    """out (M,) = the weighted sum of the components ``stack`` (m, M) with weights w (m,):
    ``_total`` for every robot, term by term (so the inner loop runs along memory)."""
    m, M = stack.shape
    for j in prange(M):
        out[j] = 0.0
    for k in range(m):
        wk = w[k]
        if wk != 0.0:
            for j in prange(M):
                out[j] += wk * stack[k, j]


class Components(dict):
    """The components by name (``reward_components``'s result), each a row of one (12, B, n)
    array, ``stack``, which ``total_reward`` sums in one pass; editing the dict drops it."""

    def __init__(self, stack: np.ndarray) -> None:
        super().__init__(zip(REWARD_COMPONENTS, stack))
        self.stack: np.ndarray | None = stack

    def __setitem__(self, key, value):
        self.stack = None
        super().__setitem__(key, value)

    def __delitem__(self, key):
        self.stack = None
        super().__delitem__(key)

    def __ior__(self, other):
        self.stack = None
        return super().__ior__(other)

    def update(self, *args, **kwargs):
        self.stack = None
        super().update(*args, **kwargs)

    def pop(self, *args):
        self.stack = None
        return super().pop(*args)

    def popitem(self):
        self.stack = None
        return super().popitem()

    def setdefault(self, *args):
        self.stack = None
        return super().setdefault(*args)

    def clear(self):
        self.stack = None
        super().clear()

    def __reduce__(self):  # pickles as a plain dict
        return dict, (dict(self),)


@lru_cache(maxsize=64)
def _weight_vector(weights: RewardWeights) -> np.ndarray:
    w = np.array([float(getattr(weights, k)) for k in REWARD_COMPONENTS])
    w.flags.writeable = False
    return w


def total_reward(components: dict[str, np.ndarray], weights: RewardWeights) -> np.ndarray:
    """Weighted sum of the components (zero weights skipped)."""
    w = _weight_vector(weights)
    stack = getattr(components, "stack", None)
    if stack is None:  # any dict of (broadcastable) arrays: stack the weighted ones
        keys = [k for k, wk in zip(REWARD_COMPONENTS, w) if wk]
        if not keys:
            return np.zeros_like(components["orbit"])
        terms = np.broadcast_arrays(*(np.asarray(components[k], np.float64) for k in keys))
        shape = terms[0].shape
        out = np.empty(shape)
        _total_kernel(np.stack(terms).reshape(len(keys), -1), np.array([wk for wk in w if wk]), out.reshape(-1))
        return out
    out = np.empty(stack.shape[1:])
    _total_kernel(stack.reshape(len(w), -1), w, out.reshape(-1))
    return out
