"""The pure core: ``reset(config, root, episodes)`` and ``step(config, state, actions)``.

One control step of B environments, in order:

1. actuation (``models.actuators``): delay, multiplicative noise, saturation to each robot's
   bounds (counted); failed robots get v = ω = 0;
2. motion: exact ZOH arcs over dt (eq. (1)); a robot that fails inside the step moves until the
   failure instant; the robots at the k physics instants j·h of the step are the same arcs
   evaluated at j·h, so the end state is bit for bit the one-arc step whatever h;
3. target motion at the physics step (``models.target``);
4. the physics trace: distances to the target, D0/Z0 flags and the minimum pairwise distance at
   every physics instant (the safety metrics' resolution);
5. truth: ``sense`` at the new instant relative to the target's new position; the team's
   metrics over the alive robots; the reward components;
6. observation: the sensor model turns the true measurements into the observed ones (noise,
   dropout hold, rates, age); failed robots observe zeros.

Actions are physical (v, ω), validated by the caller (``BatchSim.check_actions``). Nothing is
modified in place: the new ``SimState`` shares unchanged arrays with the old one.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from .config import EnclosingConfig
from .dynamics import _arc, _clip, saturate_to, unicycle_step, wrap_angle
from .jit import kernel, pick, prange, threads
from .metrics import (
    TeamMetrics,
    _min_distance_row,
    _team_row,
    min_pairwise_distance,
    target_frame_heading_error,
    team_metrics,
)
from .models.actuators import delay_commands, draw_bounds, perturb
from .models.failures import draw_failure, failure_step
from .models.sensors import NOISE_COLUMNS, add_noise, hold
from .models.target import TargetState, advance_target, init_target
from .observation import _MODES as OBS_MODES
from .observation import EXTRA_FIELDS, ObsLayout, _robot_obs, build_observation, layout_for
from .reward import REWARD_COMPONENTS, Components, _robot_reward, _total, reward_components, total_reward
from .scenarios import initial_states
from .sensing import (
    _B_D0,
    _B_HAS,
    _B_NEAR,
    _B_RELAY,
    _B_RNG,
    _B_SENSED,
    _F_AB,
    _F_AD,
    _F_ALPHA,
    _F_BB,
    _F_BD,
    _F_D,
    _F_NB,
    _F_ND,
    _F_PSIM,
    _F_PSIP,
    _F_RB,
    _F_RD,
    _F_THE,
    _F_YE,
    B_PLANES,
    F_PLANES,
    I_PLANES,
    Measurements,
    _range_flag,
    _sense_kernel,
    _sense_row,
    measurements_from_planes,
    range_flags,
    sense,
    separation_angles,
)
from .state import PhysicsTrace, SimState, StepResult
from .streams import BLOCK, Root, per_episode, purpose_rng


@dataclass(frozen=True)
class Plan:
    """Constants derived once per configuration (cached)."""

    k: int                      # physics steps per control period
    h: float                    # physics step (s)
    layout: ObsLayout
    base_dim: int               # observation width before the obs_extras groups
    nearest: bool               # the O(n²) nearest-robot measurement is needed
    neighbours: bool            # the angular neighbours' distances and bearings are observed
    bound: np.ndarray           # (2,) the config's (v̄, ω̄)
    moving: bool
    static_target: tuple[float, float]
    fused: bool                 # the ideal world: one kernel (``_fused_kernel``)
    params: np.ndarray          # its float parameters (FP_…)
    options: np.ndarray         # its integer options (FO_…)
    weights: np.ndarray         # the reward weights, in REWARD_COMPONENTS order
    bound3: np.ndarray          # (1, 1, 2) the bounds as every robot's
    traces: dict = dataclasses.field(default_factory=dict, compare=False)  # B → ``_ideal_trace``


#: id(config) → (config, its plan): the step's lookup. Hashing a frozen config walks all of its
#: fields (~5 µs); an identity hit does not. The config is held, so its id cannot be reused.
_PLANS: dict[int, tuple[EnclosingConfig, Plan]] = {}


def plan(config: EnclosingConfig) -> Plan:
    """The configuration's ``Plan``: by identity first, then by value."""
    hit = _PLANS.get(id(config))
    if hit is not None and hit[0] is config:
        return hit[1]
    P = _plan(config)
    if len(_PLANS) >= 256:
        _PLANS.clear()
    _PLANS[id(config)] = (config, P)
    return P


def _clear_plans() -> None:
    """Forget every plan (tests that patch a plan use this)."""
    _PLANS.clear()
    _plan.cache_clear()


plan.cache_clear = _clear_plans  # type: ignore[attr-defined]


@lru_cache(maxsize=256)
def _plan(config: EnclosingConfig) -> Plan:
    lay = layout_for(config)
    extra = sum(len(EXTRA_FIELDS[g]) for g in config.obs_extras)
    bound = np.array([config.v_max, config.omega_max])
    bound.flags.writeable = False
    nearest = config.obs_mode == "rl_nn" or config.reward_weights.proximity > 0 or "nearest" in config.obs_extras
    neighbours = "neighbours" in config.obs_extras
    tx, ty = config.target
    params = np.array([config.dt, config.physics_step, tx, ty, config.R, config.r0, config.sensing_radius,
                       config.tol, config.tol_fine, config.v_max * config.dt, config.reward_weights.speed_ref])
    options = np.array([config.substeps, OBS_MODES[config.obs_mode], nearest, neighbours,
                        lay["nearest_flag"] if "nearest" in config.obs_extras else -1,
                        lay["ahead_distance"] if neighbours else -1, config.n_agents], dtype=np.int64)
    weights = np.array([float(getattr(config.reward_weights, c)) for c in REWARD_COMPONENTS])
    # (writable, as the arrays a step creates: one compiled specialisation serves both)
    return Plan(config.substeps, config.physics_step, lay, lay.dim - extra, nearest, neighbours, bound,
                config.target_motion.moving, config.target, _fused_eligible(config), params, options, weights,
                np.array([[[config.v_max, config.omega_max]]]))


@dataclass(frozen=True)
class Instant:
    """What the reset instant gives: the observation, the true and observed measurements, the
    team's metrics."""

    obs: np.ndarray
    measurements: Measurements
    observed: Measurements
    team: TeamMetrics
    goal: Measurements


# ---------------------------------------------------------------------- reset
def reset(config: EnclosingConfig, root: Root, episodes: np.ndarray,
          initial_state: np.ndarray | None = None) -> tuple[SimState, Instant]:
    """New episodes ``episodes`` (B,) under ``root`` (``core.streams``). ``initial_state``
    (B, n, 3) overrides the scenario's starts (validated by the caller)."""
    P = plan(config)
    episodes = np.asarray(episodes, dtype=np.int64)
    B, n = len(episodes), config.n_agents
    robots = initial_states(config, root, episodes) if initial_state is None else np.array(initial_state, np.float64)
    robots[..., 2] = wrap_angle(robots[..., 2])
    tm = config.target_motion
    if tm.moving and tm.heading is None:
        headings = per_episode(root, episodes, "target", 0, lambda g: g.uniform(-np.pi, np.pi))
    else:
        headings = np.full(B, 0.0 if tm.heading is None else tm.heading)
    tgt = init_target(tm, config.target, headings)
    fl, act = config.failures, config.actuator_noise
    fail_mask = np.zeros((B, n), dtype=bool)
    fail_step = np.full(B, -1, dtype=np.int64)
    if fl.active:
        for b, k in enumerate(episodes):
            mask, when = draw_failure(fl, n, purpose_rng(root, int(k), "failure"))
            fail_mask[b], fail_step[b] = mask, failure_step(when, P.h)
    failed = fail_mask & (fail_step == 0)[:, None]  # a failure at t = 0 happens before anything moves
    alive = ~failed
    present = ~failed if fl.mode == "vanish" else np.ones((B, n), dtype=bool)
    bounds = None
    if act.heterogeneous:
        u = per_episode(root, episodes, "bounds", 0, lambda g: g.random((n, 2)))
        bounds = np.stack([draw_bounds(act, config.v_max, config.omega_max, ub) for ub in u])
    queue = np.zeros((B, act.delay, n, 2)) if act.delay else None
    state = SimState(robots, tgt, alive, present, fail_mask, fail_step, 0, root, episodes,
                     last_d=np.zeros((B, n)), bounds=bounds, queue=queue)
    if P.fused:
        return _reset_fused(P, state)
    return _reset_staged(config, P, state)


def _reset_staged(config: EnclosingConfig, P: Plan, state: SimState) -> tuple[SimState, Instant]:
    """The first instant, stage by stage (any world model)."""
    robots, tgt, alive, present, B, n = state.robots, state.target, state.alive, state.present, *state.alive.shape
    m, members = _sense(config, P, robots, tgt, alive, present)
    goal = _goal_view(config, m, members, alive, tgt, robots, np.zeros((B, n)))
    team = _team(config, goal, alive, robots, min_pairwise_distance(robots[..., :2], present))
    obs, observed, state = _observe(config, P, state, m, alive, first=True)
    return dataclasses.replace(state, last_d=m.d), Instant(obs, m, observed, team, goal)


# ---------------------------------------------------------------------- step
def step(config: EnclosingConfig, state: SimState, actions: np.ndarray) -> tuple[SimState, StepResult]:
    """Advance every environment by one control period dt (see the module docstring)."""
    P = plan(config)
    if P.fused:
        return _step_fused(config, P, state, actions)
    act, fl = config.actuator_noise, config.failures
    B, n = state.alive.shape
    s, k, h, dt = state.steps, P.k, P.h, config.dt
    blocks = dict(state.blocks)
    a, queue = actions, state.queue
    if act.delay:
        a, queue = delay_commands(queue, a)
    if act.noisy:
        a = perturb(act, a, _row(blocks, "actuator", state, s, lambda g: (g.standard_normal((BLOCK, n, 2)),))[0])
    high = P.bound if state.bounds is None else state.bounds
    a, clipped = saturate_to(a, -high, high)
    alive, present = state.alive, state.present
    failing = np.zeros((B, n), dtype=bool)
    tau: Any = dt
    if fl.active:
        if not alive.all():
            a = np.where(alive[..., None], a, 0.0)
            clipped = clipped & alive
        failing = state.fail_mask & alive & ((state.fail_step > 0) & (state.fail_step <= (s + 1) * k))[:, None]
        if failing.any():
            stop = np.clip((state.fail_step - s * k) * h, 0.0, dt)[:, None]
            tau = np.where(failing, stop, dt)
    robots = unicycle_step(state.robots, a, tau)

    # the step at physics resolution
    new_alive = alive & ~failing
    new_present = present & ~failing if fl.mode == "vanish" else present
    if k == 1:
        pos = robots[None, ..., :2]
        pres_tr, alive_tr = new_present[None], new_alive[None]
    else:
        j = np.arange(1, k, dtype=np.float64)[:, None, None] * h           # (k−1, 1, 1)
        # robots[None]: the kernel broadcasts its size-1 axes itself (a broadcast_to view, read-only
        # and strided, would compile a second specialisation)
        mid = unicycle_step(state.robots[None], a[None], np.minimum(j, tau) if fl.active else j)
        pos = np.concatenate([mid[..., :2], robots[None, ..., :2]])
        if failing.any():
            jf = (state.fail_step - s * k)[None, :, None]                    # failure substep
            gone = failing[None] & (np.arange(1, k + 1)[:, None, None] >= jf)
            alive_tr = alive[None] & ~gone
            pres_tr = (present[None] & ~gone) if fl.mode == "vanish" else np.broadcast_to(present, (k, B, n))
        else:
            alive_tr, pres_tr = np.broadcast_to(alive, (k, B, n)), np.broadcast_to(present, (k, B, n))
    tgt = state.target
    if P.moving:
        starts = np.concatenate([state.robots[None, ..., :2], pos[:-1]])
        starts_present = np.concatenate([present[None], pres_tr[:-1]])
        incr = None
        if config.target_motion.needs_draws:
            incr = _row(blocks, "target", state, s, lambda g: (g.standard_normal((BLOCK, k)),), block_offset=1)[0]
        traj, tgt = advance_target(config.target_motion, tgt, h, k, dt, incr, starts, starts_present, 2.0 * config.R,
                                   t_start=s * dt, t_end=(s + 1) * dt)
    else:
        traj = np.broadcast_to(tgt.pos, (k, B, 2))
    diff = pos - traj[:, :, None, :]
    in_d0_tr, in_rng_tr = range_flags(np.hypot(diff[..., 0], diff[..., 1]), config.R, config.r0)
    # every physics instant at once: the k instants stacked as k·B environments
    vanishing = fl.mode == "vanish" and not pres_tr.all()
    md_tr = min_pairwise_distance(pos.reshape(k * B, n, 2),
                                  pres_tr.reshape(k * B, n) if vanishing else None).reshape(k, B)
    trace = PhysicsTrace(pos, traj, pres_tr, alive_tr, in_d0_tr, in_d0_tr & ~in_rng_tr, md_tr)

    # truth at the new instant
    m, members = _sense(config, P, robots, tgt, new_alive, new_present)
    goal = _goal_view(config, m, members, new_alive, tgt, robots, a[..., 0])
    team = _team(config, goal, new_alive, robots, md_tr.min(axis=0) if k > 1 else md_tr[0])
    comps = reward_components(goal, state.last_d, a[..., 0], config, alive=new_alive if fl.active else None)
    state = dataclasses.replace(state, robots=robots, target=tgt, alive=new_alive, present=new_present,
                                steps=s + 1, queue=queue, last_d=m.d, blocks=blocks)
    obs, observed, state = _observe(config, P, state, m, new_alive)
    truncated = (np.ones if s + 1 >= config.n_steps else np.zeros)(B, dtype=bool)  # np.full is slow
    return state, StepResult(obs, total_reward(comps, config.reward_weights), comps, clipped, truncated, team, m,
                             a, failing, observed, trace, new_alive, tgt.pos, goal)


# ---------------------------------------------------------------------- the ideal world, fused
# With the target at rest, ideal sensors and actuators and no failures (the paper's world, and
# RL's default), the whole step is one compiled pass per environment over the same row
# functions the staged path below calls one by one: saturation, arcs at every physics instant,
# the physics trace, sensing, the team's metrics, the reward and the observation.

# Float parameters (``_fused_params``) and integer options of the fused kernel.
(FP_DT, FP_H, FP_TX, FP_TY, FP_R, FP_R0, FP_RS, FP_TOL, FP_TOL_FINE, FP_CLOSE, FP_SPEED_REF) = range(11)
(FO_K, FO_MODE, FO_NEAREST, FO_NEIGHBOURS, FO_NEAREST_COL, FO_NEIGHBOURS_COL, FO_N) = range(7)
# Planes of the fused kernel's float output beyond sense's (see ``sensing._F_…``).
_FF_REWARD = F_PLANES                       # the total reward
_FF_COMP = F_PLANES + 1                     # 12 reward components
_FF_PLANES = _FF_COMP + len(REWARD_COMPONENTS)


@kernel
def _fused_kernel(robots, actions, bound, last_d, prm, opt, weights,
                  new_robots, applied, FF, Bo, I, clipped, trace_pos, trace_flags, trace_md, team, team_b,
                  obs):  # pragma: no cover - compiled
    B, n = robots.shape[0], robots.shape[1]
    k, mode = opt[FO_K], opt[FO_MODE]
    dt, h, tx, ty, R, r0 = prm[FP_DT], prm[FP_H], prm[FP_TX], prm[FP_TY], prm[FP_R], prm[FP_R0]
    nearest, neighbours = opt[FO_NEAREST] != 0, opt[FO_NEIGHBOURS] != 0
    nearest_col, neighbours_col = opt[FO_NEAREST_COL], opt[FO_NEIGHBOURS_COL]
    heterogeneous = bound.shape[0] > 1
    nobody = np.zeros((1, 0), dtype=np.bool_)
    hold = k == 0  # the reset (``_reset_fused``): the team as it stands, measured as after a step
    for b in prange(B):
        q0, q = robots[b], new_robots[b]
        # 1. saturation to the bounds (counted), 2. the arc over dt (eq. (1))
        for i in range(n):
            if hold:
                q[i, 0], q[i, 1], q[i, 2] = q0[i, 0], q0[i, 1], q0[i, 2]
                applied[b, i, 0], applied[b, i, 1] = 0.0, 0.0
                clipped[b, i] = False
                continue
            bv = bound[pick(b, heterogeneous), pick(i, heterogeneous)]
            v = _clip(actions[b, i, 0], -bv[0], bv[0])
            w = _clip(actions[b, i, 1], -bv[1], bv[1])
            applied[b, i, 0], applied[b, i, 1] = v, w
            clipped[b, i] = v != actions[b, i, 0] or w != actions[b, i, 1]
            q[i, 0], q[i, 1], q[i, 2] = _arc(q0[i, 0], q0[i, 1], q0[i, 2], v, w, dt)
        # 4. the physics trace: the same arcs at j·h, j = 1 … k − 1, then the end state
        # (held: one instant, the start itself)
        md = np.inf
        kk = 1 if hold else k
        for j in range(kk):
            p = trace_pos[j, b]
            for i in range(n):
                if j == kk - 1:
                    p[i, 0], p[i, 1] = q[i, 0], q[i, 1]
                else:
                    x, y, _ = _arc(q0[i, 0], q0[i, 1], q0[i, 2], applied[b, i, 0], applied[b, i, 1],
                                   float(j + 1) * h)
                    p[i, 0], p[i, 1] = x, y
                in_d0, in_rng = _range_flag(math.hypot(p[i, 0] - tx, p[i, 1] - ty), R, r0)
                trace_flags[0, j, b, i] = in_d0
                trace_flags[1, j, b, i] = in_d0 and not in_rng
            mj = _min_distance_row(p, nobody[0], False)
            trace_md[j, b] = mj
            if mj < md or mj != mj:
                md = mj
        # 5. truth at the new instant, the team's metrics
        F, Bb, Ib = FF[:, b], Bo[:, b], I[:, b]
        _sense_row(q, tx, ty, R, r0, prm[FP_RS], nobody[0], False, nobody[0], False, nearest, neighbours,
                   F, Bb, Ib)
        (team[0, b], team[1, b], team[2, b], team_b[0, b], team_b[1, b], team_b[2, b]) = _team_row(
            F[_F_PSIM], Bb[_B_HAS], Bb[_B_RNG], F[_F_YE], F[_F_THE], nobody[0], False, opt[FO_N],
            prm[FP_TOL], prm[FP_TOL_FINE])
        team[3, b] = md
        # the reward, 6. the observation
        for i in range(n):
            r = _robot_reward(F[_F_YE, i], F[_F_THE, i], Bb[_B_RNG, i], Bb[_B_HAS, i], F[_F_PSIM, i],
                              F[_F_PSIP, i], Bb[_B_D0, i], F[_F_D, i], last_d[b, i], applied[b, i, 0],
                              nearest and Bb[_B_NEAR, i], F[_F_ND, i], float(opt[FO_N]), True, R, r0,
                              prm[FP_CLOSE], prm[FP_SPEED_REF])
            for c in range(len(r)):
                F[_FF_COMP + c, i] = r[c]
            F[_FF_REWARD, i] = _total(r, weights)
            o = obs[b, i]
            o[:] = 0.0
            _robot_obs(o, mode, R, Bb[_B_RNG, i], Bb[_B_SENSED, i], F[_F_D, i], F[_F_ALPHA, i], Bb[_B_HAS, i],
                       F[_F_PSIM, i], F[_F_PSIP, i], Bb[_B_RELAY, i], F[_F_RD, i], F[_F_RB, i],
                       nearest and Bb[_B_NEAR, i], F[_F_ND, i], F[_F_NB, i])
            if nearest_col >= 0:
                o[nearest_col] = np.float32(1.0 if Bb[_B_NEAR, i] else 0.0)
                o[nearest_col + 1] = np.float32(F[_F_ND, i])
                o[nearest_col + 2] = np.float32(F[_F_NB, i])
            if neighbours_col >= 0:
                o[neighbours_col] = np.float32(F[_F_AD, i])
                o[neighbours_col + 1] = np.float32(F[_F_AB, i])
                o[neighbours_col + 2] = np.float32(F[_F_BD, i])
                o[neighbours_col + 3] = np.float32(F[_F_BB, i])


def _reset_fused(P: Plan, state: SimState) -> tuple[SimState, Instant]:
    """The first instant of the ideal world by the fused kernel holding the team still (k = 0:
    no arc, no trace): the same bits as ``_reset_staged``, and a first run compiles one kernel
    for reset and step instead of five."""
    B, n = state.alive.shape
    out = _fused_outputs(P, B, n)
    hold = P.options.copy()
    hold[FO_K] = 0
    _fused_kernel(state.robots, np.zeros((B, n, 2)), P.bound3, state.last_d, P.params, hold, P.weights, *out)
    FF, Bo, I, team, team_b, obs = out[2], out[3], out[4], out[9], out[10], out[11]
    m = measurements_from_planes(FF, Bo, I, P.nearest, P.neighbours)
    tm = TeamMetrics.of(team[0], team[1], team[2], team_b[0], team_b[1], team_b[2], team[3])
    return dataclasses.replace(state, last_d=m.d), Instant(obs, m, m, tm, m)


#: About how long compiling the kernels of a first ideal-world run, and of a first run with world
#: models, takes on a two-core machine (s; `NUMBA_CACHE_DIR=$(mktemp -d) enclosing-env paper`).
FIRST_COMPILE_S = {"ideal": 10.0, "models": 15.0}


def first_kernels(config: EnclosingConfig) -> tuple[tuple[Any, ...], float]:
    """The kernels whose cache tells whether a first reset and step of ``config`` compile (the
    fused kernel in the ideal world; the staged sensing otherwise), and about how long it takes."""
    if _fused_eligible(config):
        return (_fused_kernel,), FIRST_COMPILE_S["ideal"]
    return (_sense_kernel,), FIRST_COMPILE_S["models"]


def _fused_eligible(config: EnclosingConfig) -> bool:
    """The ideal world (see above): what the fused kernel covers."""
    return (not config.target_motion.moving and not config.sensor_noise.active and not config.failures.active
            and not config.actuator_noise.noisy and not config.actuator_noise.delay
            and not set(config.obs_extras) & {"rates", "age"})


def _step_fused(config: EnclosingConfig, P: Plan, state: SimState, a: np.ndarray) -> tuple[SimState, StepResult]:
    B, n = state.alive.shape
    bound = P.bound3 if state.bounds is None else state.bounds
    T = threads()
    if T > 1 and B >= _MIN_SLICE * T:
        out = _fused_sliced(P, state, a, bound, B, n, T)
    else:
        out = _fused_outputs(P, B, n)
        _fused_kernel(state.robots, a, bound, state.last_d, P.params, P.options, P.weights, *out)
    robots, applied, FF, Bo, I, clipped, trace_pos, trace_flags, trace_md, team, team_b, obs = out
    m = measurements_from_planes(FF, Bo, I, P.nearest, P.neighbours)
    everyone, target = _ideal_trace(P, B, n)
    trace = PhysicsTrace.of(trace_pos, target, everyone, everyone, trace_flags[0], trace_flags[1], trace_md)
    tm = TeamMetrics.of(team[0], team[1], team[2], team_b[0], team_b[1], team_b[2], team[3])
    s = state.steps + 1
    state = state.evolve(robots=robots, steps=s, last_d=m.d)
    truncated = (np.ones if s >= config.n_steps else np.zeros)(B, dtype=bool)
    return state, StepResult.of(obs, FF[_FF_REWARD], Components(FF[_FF_COMP:]), clipped, truncated, tm, m, applied,
                                np.zeros((B, n), dtype=bool), m, trace, state.alive, state.target.pos, m)


#: The batch axis of each of ``_fused_kernel``'s outputs (in ``_fused_outputs`` order).
_OUT_AXES = (0, 0, 1, 1, 1, 0, 1, 2, 1, 1, 1, 0)
#: Fewest environments per thread worth a slice (below, the serial kernel is as fast).
_MIN_SLICE = 64


def _fused_outputs(P: Plan, B: int, n: int) -> tuple[np.ndarray, ...]:
    """Fresh output arrays of the fused kernel for B environments (a step never reuses them:
    what it returns is the caller's to keep)."""
    k = P.k
    return (np.empty((B, n, 3)), np.empty((B, n, 2)), np.empty((_FF_PLANES, B, n)),
            np.empty((B_PLANES, B, n), dtype=np.bool_), np.empty((I_PLANES, B, n), dtype=np.int64),
            np.empty((B, n), dtype=np.bool_), np.empty((k, B, n, 2)), np.empty((2, k, B, n), dtype=np.bool_),
            np.empty((k, B)), np.empty((4, B)), np.empty((3, B), dtype=np.bool_),
            np.empty((B, n, P.layout.dim), dtype=np.float32))


def _fused_sliced(P: Plan, state: SimState, a: np.ndarray, bound: np.ndarray, B: int, n: int,
                  T: int) -> tuple[np.ndarray, ...]:
    """The fused kernel over T slices of the batch, one per thread, joined: every environment's
    computation is the serial one, so are its bits."""
    cuts = [B * t // T for t in range(T + 1)]
    own_bounds = bound.shape[0] == B

    def run(lo: int, hi: int) -> tuple[np.ndarray, ...]:
        out = _fused_outputs(P, hi - lo, n)
        _fused_kernel(state.robots[lo:hi], a[lo:hi], bound[lo:hi] if own_bounds else bound, state.last_d[lo:hi],
                      P.params, P.options, P.weights, *out)
        return out

    parts = list(_pool(T).map(run, cuts[:-1], cuts[1:]))
    return tuple(np.concatenate([p[j] for p in parts], axis=ax) for j, ax in enumerate(_OUT_AXES))


_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(T: int) -> ThreadPoolExecutor:
    pool = _POOLS.get(T)
    if pool is None:
        pool = _POOLS[T] = ThreadPoolExecutor(max_workers=T, thread_name_prefix="enclosing-step")
    return pool


def _ideal_trace(P: Plan, B: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Read-only (k, B, n) all True (who is alive and present at each physics instant of the
    ideal world) and (k, B, 2) the target at rest at each instant, made once per batch size."""
    hit = P.traces.get(B)
    if hit is None:
        everyone = np.ones((P.k, B, n), dtype=bool)
        target = np.empty((P.k, B, 2))
        target[...] = P.static_target
        for arr in (everyone, target):
            arr.flags.writeable = False
        hit = P.traces[B] = (everyone, target)
    return hit


# ---------------------------------------------------------------------- pieces
def _members(config: EnclosingConfig, alive: np.ndarray, present: np.ndarray) -> np.ndarray | None:
    """Who takes part in the neighbour sets and relays: everyone present, except a stalled robot
    the others know has failed (``detect``). None: everyone (no failure yet)."""
    members = alive if config.failures.detect else present
    return None if members.all() else members


def _sense(config: EnclosingConfig, P: Plan, robots: np.ndarray, tgt: TargetState, alive: np.ndarray,
           present: np.ndarray) -> tuple[Measurements, np.ndarray | None]:
    members = _members(config, alive, present)
    target = tgt.pos if P.moving else P.static_target
    m = sense(robots, config.R, config.r0, target, config.sensing_radius, P.nearest, members,
              None if present.all() else present, P.neighbours)
    return m, members


def _goal_view(config: EnclosingConfig, m: Measurements, members: np.ndarray | None, alive: np.ndarray,
               tgt: TargetState, robots: np.ndarray, speed: np.ndarray) -> Measurements:
    """The truth that judges the team: ψ± among the alive robots only (a stalled robot the others
    still sense is no part of the goal), θ_e in the target's frame. ``m`` itself when those are
    the same (no undetected stall, target at rest)."""
    sep = m.sep
    if not alive.all() and (members is None or not np.array_equal(members, alive)):
        sep = separation_angles(m.phi, m.in_range & alive)
    theta = target_frame_heading_error(m, robots[..., 2], speed, tgt.vel)
    if sep is m.sep and theta is m.theta_e:
        return m
    return dataclasses.replace(m, sep=sep, theta_e=theta)


def _team(config: EnclosingConfig, goal: Measurements, alive: np.ndarray, robots: np.ndarray,
          min_distance: np.ndarray) -> TeamMetrics:
    return team_metrics(goal, robots[..., :2], config.n_agents, config.tol, config.tol_fine,
                        alive=alive if config.failures.active else None, min_distance=min_distance)


def _row(blocks: dict[str, tuple[int, tuple[np.ndarray, ...]]], purpose: str, state: SimState, s: int,
         draw: Any, block_offset: int = 0) -> tuple[np.ndarray, ...]:
    """Row s of the per-step draws of ``purpose`` (each (B, …)), refilling ``blocks`` (a fresh
    dict of the step, so the old state's record is untouched) when s enters a new block."""
    index = s // BLOCK + block_offset
    held = blocks.get(purpose)
    if held is None or held[0] != index:
        parts = [draw(purpose_rng(state.root, int(k), purpose, index)) for k in state.episodes]
        held = (index, tuple(np.stack([p[c] for p in parts]) for c in range(len(parts[0]))))
        blocks[purpose] = held
    return tuple(arr[:, s % BLOCK] for arr in held[1])


def _observe(config: EnclosingConfig, P: Plan, state: SimState, m: Measurements, alive: np.ndarray,
             first: bool = False) -> tuple[np.ndarray, Measurements, SimState]:
    """The observation at instant ``state.steps`` from the true measurements ``m``, and the state
    with the sensor model's buffers updated."""
    noise, extras = config.sensor_noise, config.obs_extras
    B, n = alive.shape
    observed, fresh = m, None
    if noise.active:
        blocks = dict(state.blocks)
        xi, u = _row(blocks, "sensor", state, state.steps,
                     lambda g: (g.standard_normal((BLOCK, n, len(NOISE_COLUMNS))), g.random((BLOCK, n))))
        state = dataclasses.replace(state, blocks=blocks)
        observed = add_noise(noise, m, xi, config.R, config.r0, config.sensing_radius)
        if noise.dropout > 0.0 and not first:
            fresh = u >= noise.dropout
    obs = build_observation(observed, config.obs_mode, config.R, pad=P.layout.dim - P.base_dim)
    age = None
    if noise.dropout > 0.0:
        age = np.zeros((B, n), np.int64) if fresh is None else np.where(fresh, 0, state.age + 1)
    lay = P.layout
    if "rates" in extras:
        reading = np.stack([observed.d, observed.alpha, observed.target_sensed.astype(np.float64)], axis=-1)
        if not first and state.last_reading is not None:
            last = state.last_reading
            gap = config.dt * (1.0 if state.age is None else state.age + 1.0)
            both = (last[..., 2] > 0) & observed.target_sensed
            obs[..., lay["d_target_rate"]] = np.where(both, (reading[..., 0] - last[..., 0]) / gap, 0.0)
            obs[..., lay["alpha_target_rate"]] = np.where(both, wrap_angle(reading[..., 1] - last[..., 1]) / gap, 0.0)
            reading = reading if fresh is None else hold(fresh, reading, last)
        state = dataclasses.replace(state, last_reading=reading)
    if "nearest" in extras:
        nn = observed.nearest
        for name, x in (("nearest_flag", nn.flag), ("nearest_distance", nn.dist), ("nearest_bearing", nn.bearing)):
            obs[..., lay[name]] = x
    if "neighbours" in extras:
        nb = observed.neighbours
        for name, x in (("ahead_distance", nb.ahead_dist), ("ahead_bearing", nb.ahead_bearing),
                        ("behind_distance", nb.behind_dist), ("behind_bearing", nb.behind_bearing)):
            obs[..., lay[name]] = x
    if fresh is not None:
        obs = hold(fresh, obs, state.last_obs)
    if "age" in extras:
        obs[..., lay["age"]] = 0.0 if age is None else age
    if not alive.all():
        obs = np.where(alive[..., None], obs, np.float32(0.0))
    if noise.dropout > 0.0:  # a copy: the caller may write into the observation it gets
        state = dataclasses.replace(state, last_obs=obs.copy(), age=age)
    return obs, observed, state
