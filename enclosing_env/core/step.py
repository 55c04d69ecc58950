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
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .config import EnclosingConfig
from .dynamics import _arc, _clip, saturate_to, unicycle_step, wrap_angle
from .jit import inline, kernel, pick, prange, threads
from .metrics import (
    _ALL_PAIRS_MAX_N,
    TeamInputs,
    TeamMetrics,
    TeamParams,
    _min_distance_row,
    _team_row,
    min_pairwise_distance,
    target_frame_heading_error,
    team_metrics,
)
from .models.actuators import delay_commands, draw_bounds, perturb
from .models.failures import draw_failure, failure_step
from .models.sensors import NOISE_COLUMNS, add_noise, hold
from .models.target import Evaders, TargetState, advance_target, init_target, physics_instants
from .observation import _MODES as OBS_MODES
from .observation import EXTRA_FIELDS, ObsInputs, ObsLayout, _robot_obs, build_observation, layout_for
from .reward import (
    REWARD_COMPONENTS,
    Components,
    RewardInputs,
    RewardParams,
    _robot_reward,
    _total,
    reward_components,
    total_reward,
)
from .scenarios import initial_states
from .sensing import (
    B_PLANES,
    F_PLANES,
    I_PLANES,
    Measurements,
    Roles,
    SenseParams,
    SenseRows,
    _range_flag,
    _sense_envs,
    _sense_kernel,
    _sense_rows,
    measurements_from_planes,
    measurements_from_rows,  # noqa: F401 - the fused kernel's rows by name (tests read it from here)
    range_flags,
    sense,
    separation_angles,
)
from .state import PhysicsTrace, SimState, StepResult
from .streams import BLOCK, Root, per_episode, purpose_rng

#: The configuration as the fused ideal-world kernel reads it: one numpy record (named fields;
#: numba reads a record array as fast as any array, where a tuple of twenty scalars would cost
#: the B = 1 step a tenth of its time to unbox).
FUSED_PARAMS = np.dtype([
    ("k", np.int64),                # physics steps per control period
    ("hold", np.int64),             # 1: the reset (the team held still, one instant); 0: a step
    ("h", np.float64),              # the physics step (s)
    ("dt", np.float64),             # the control period (s)
    ("tx", np.float64),             # the target, at rest
    ("ty", np.float64),
    ("R", np.float64),              # the desired orbit radius
    ("r0", np.float64),             # Z0's radius
    ("sensing_radius", np.float64),
    ("nearest", np.bool_),          # the nearest robot is measured
    ("neighbours", np.bool_),       # the two angular neighbours are measured
    ("n_agents", np.int64),
    ("tol", np.float64),            # the formation-holds tolerances
    ("tol_fine", np.float64),
    ("closing_scale", np.float64),  # v̄·dt: the progress reward's scale
    ("speed_ref", np.float64),      # the speed floor's reference speed
    ("obs_mode", np.int64),         # observation.OBS_MODES' code
    ("nearest_col", np.int64),      # the first column of the "nearest" obs_extras group (−1: none)
    ("neighbours_col", np.int64),   # ... of the "neighbours" group (−1: none)
])


@dataclass(frozen=True)
class Plan:
    """Constants derived once from a configuration (``make_plan``); ``BatchSim`` holds its own."""

    config: EnclosingConfig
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
    params: np.ndarray          # (1,) FUSED_PARAMS
    weights: np.ndarray         # the reward weights, in REWARD_COMPONENTS order
    bound3: np.ndarray          # (1, 1, 2) the bounds as every robot's
    n_steps: int                # control steps per episode (``config.n_steps``, a property that computes)
    traces: dict = dataclasses.field(default_factory=dict, compare=False)  # B → ``_ideal_trace``


def make_plan(config: EnclosingConfig) -> Plan:
    """The configuration's ``Plan`` (``BatchSim`` makes one per simulator and passes it to
    ``reset`` and ``step``)."""
    lay = layout_for(config)
    extra = sum(len(EXTRA_FIELDS[g]) for g in config.obs_extras)
    bound = np.array([config.v_max, config.omega_max])
    bound.flags.writeable = False
    nearest = config.obs_mode == "rl_nn" or config.reward_weights.proximity > 0 or "nearest" in config.obs_extras
    neighbours = "neighbours" in config.obs_extras
    params = np.zeros(1, dtype=FUSED_PARAMS)
    fields = dict(k=config.substeps, h=config.physics_step, dt=config.dt, tx=config.target[0], ty=config.target[1],
                  R=config.R, r0=config.r0, sensing_radius=config.sensing_radius, nearest=nearest,
                  neighbours=neighbours, n_agents=config.n_agents, tol=config.tol, tol_fine=config.tol_fine,
                  closing_scale=config.v_max * config.dt, speed_ref=config.reward_weights.speed_ref,
                  obs_mode=OBS_MODES[config.obs_mode],
                  nearest_col=lay["nearest_flag"] if "nearest" in config.obs_extras else -1,
                  neighbours_col=lay["ahead_distance"] if neighbours else -1)
    for name, value in fields.items():
        params[0][name] = value
    # (writable, as the arrays a step creates: one compiled specialisation serves both)
    weights = np.array([float(getattr(config.reward_weights, c)) for c in REWARD_COMPONENTS])
    return Plan(config, config.substeps, config.physics_step, lay, lay.dim - extra, nearest, neighbours, bound,
                config.target_motion.moving, config.target, _fused_eligible(config), params, weights,
                np.array([[[config.v_max, config.omega_max]]]), config.n_steps)


def _plan_for(config: EnclosingConfig, plan: Plan | None) -> Plan:
    """``plan`` if it is the config's, a new one if None."""
    if plan is None:
        return make_plan(config)
    if plan.config is not config and plan.config != config:
        raise ValueError("plan= was made for another configuration")
    return plan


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
          initial_state: np.ndarray | None = None, plan: Plan | None = None) -> tuple[SimState, Instant]:
    """New episodes ``episodes`` (B,) under ``root`` (``core.streams``). ``initial_state``
    (B, n, 3) overrides the scenario's starts (validated by the caller). ``plan``: the config's
    ``make_plan`` (made here if None)."""
    P = _plan_for(config, plan)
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
                     last_d=np.zeros((B, n)), bounds=bounds, queue=queue,
                     clip_count=np.zeros((B, n), dtype=np.int64), next_episode=int(episodes.max(initial=-1)) + 1)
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
def step(config: EnclosingConfig, state: SimState, actions: np.ndarray, plan: Plan | None = None,
         pre_clipped: np.ndarray | None = None, checked: bool = True) -> tuple[SimState, StepResult]:
    """Advance every environment by one control period dt (see the module docstring).

    ``plan``: the config's ``make_plan`` (made here if None). ``pre_clipped`` (B, n): robots
    whose action the caller clipped before scaling, counted with the saturations.
    ``checked=False``: the actions are a (B, n, 2) float64 array not yet checked for finiteness;
    the fused kernel counts the non-finite ones and ``NonFiniteActions`` is raised (nothing
    returned, nothing changed) if any (only in the ideal world: the caller checks otherwise).
    The ideal world runs the fused kernel, every other the staged path (``staged_step``)."""
    P = _plan_for(config, plan)
    if P.fused:
        return _step_fused(config, P, state, actions, pre_clipped, checked)
    return staged_step(config, state, actions, P, pre_clipped)


def staged_step(config: EnclosingConfig, state: SimState, actions: np.ndarray, plan: Plan | None = None,
                pre_clipped: np.ndarray | None = None) -> tuple[SimState, StepResult]:
    """The step, one stage after another: the definition, for every world model (``step``
    runs the ideal world's fused accelerator instead; tests/test_step.py checks they agree)."""
    P = _plan_for(config, plan)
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
        mid = unicycle_step(state.robots[None], a[None],
                            np.minimum(j, tau) if fl.active else j)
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
        traj, tgt = advance_target(config.target_motion, tgt, physics_instants(h, k, s * dt, (s + 1) * dt), h, incr,
                                   Evaders(starts, starts_present), 2.0 * config.R)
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
    if pre_clipped is not None:
        clipped = clipped | pre_clipped
    state = dataclasses.replace(state, robots=robots, target=tgt, alive=new_alive, present=new_present,
                                steps=s + 1, queue=queue, last_d=m.d, blocks=blocks,
                                clip_count=state.clip_count + clipped)
    obs, observed, state = _observe(config, P, state, m, new_alive)
    truncated = (np.ones if s + 1 >= P.n_steps else np.zeros)(B, dtype=bool)  # np.full is slow
    return state, StepResult(obs, total_reward(comps, config.reward_weights), comps, clipped, truncated, team, m,
                             a, failing, observed, trace, new_alive, tgt.pos, goal)


# ---------------------------------------------------------------------- the ideal world, fused
# With the target at rest, ideal sensors and actuators and no failures (the paper's world, and
# RL's default), the whole step is one compiled pass per environment over the same row
# functions the staged path below calls one by one: saturation, arcs at every physics instant,
# the physics trace, sensing, the team's metrics, the reward and the observation.

class FusedInputs(NamedTuple):
    """What the fused kernel reads of the state and the actions."""

    robots: np.ndarray          # (B, n, 3) poses at t_k
    actions: np.ndarray         # (B, n, 2) commanded (v, ω)
    bounds: np.ndarray          # (1, 1, 2) the config's (v̄, ω̄), or (B, n, 2) each robot's
    last_d: np.ndarray          # (B, n) d_i0 at t_k (the progress reward)


class FusedOutputs(NamedTuple):
    """What the fused kernel writes (fresh arrays of each step: the caller keeps them)."""

    robots: np.ndarray          # (B, n, 3) poses at t_k + dt
    applied: np.ndarray         # (B, n, 2) the saturated (v, ω)
    clipped: np.ndarray         # (B, n) saturation changed the action
    sense_f: np.ndarray         # (F_PLANES, B, n) sense's float rows (``sensing.SenseRows``), ...
    sense_b: np.ndarray         # (B_PLANES, B, n) ... its boolean rows ...
    sense_i: np.ndarray         # (I_PLANES, B, n) ... and its index rows
    reward: np.ndarray          # (B, n) the weighted total
    components: np.ndarray      # (12, B, n) the reward components, in REWARD_COMPONENTS order
    trace_pos: np.ndarray       # (k, B, n, 2) positions at the physics instants
    trace_in_d0: np.ndarray     # (k, B, n)
    trace_in_z0: np.ndarray     # (k, B, n)
    trace_md: np.ndarray        # (k, B) the minimum pairwise distance at each physics instant
    team_f: np.ndarray          # (4, B): e_ψ, e_y, e_θ and the step's minimum distance
    team_b: np.ndarray          # (3, B): all in range, holds, holds_fine
    obs: np.ndarray             # (B, n, obs_dim) float32


#: The batch axis of each of the fused kernel's outputs (the threads' slices are joined along it).
_BATCH_AXIS = FusedOutputs(0, 0, 0, 1, 1, 1, 0, 1, 1, 1, 1, 1, 1, 1, 0)

N_COMPONENTS = len(REWARD_COMPONENTS)


class Packed(NamedTuple):
    """The fused kernel's outputs as it writes them: nine arrays, one allocation each (the
    fifteen ``FusedOutputs`` are views of them: ``unpack``; the B = 1 step pays per array)."""

    planes_f: np.ndarray        # (F_PLANES + 1 + 12, B, n): the sense floats, the reward, the components
    planes_b: np.ndarray        # (1 + B_PLANES + 2k, B, n): clipped, the sense booleans, trace D0, trace Z0
    sense_i: np.ndarray         # (I_PLANES + 1, B, n): the sense indices, then the new saturation counts
    robots: np.ndarray          # (B, n, 3)
    applied: np.ndarray         # (B, n, 2)
    trace_pos: np.ndarray       # (k, B, n, 2)
    env_f: np.ndarray           # (k + 4, B): the trace's minimum distances, then team_f
    team_b: np.ndarray          # (3, B)
    obs: np.ndarray             # (B, n, obs_dim) float32


_PACKED_BATCH_AXIS = Packed(1, 1, 1, 0, 0, 1, 1, 1, 0)
_REWARD_PLANE = F_PLANES           # planes_f: the reward after the sense floats, then the components
_CLIPPED_PLANE = 0                 # planes_b: clipped first, then the sense booleans, then the trace flags
_COUNT_PLANE = I_PLANES            # sense_i: the saturation counts after the sense indices


def _unpack(pk: Packed, k: int) -> FusedOutputs:
    """The named outputs, as views of the packed arrays (the one place that maps one to the other)."""
    f, b = pk.planes_f, pk.planes_b
    return FusedOutputs(pk.robots, pk.applied, b[_CLIPPED_PLANE], f[:F_PLANES], b[1:1 + B_PLANES],
                        pk.sense_i[:I_PLANES],
                        f[_REWARD_PLANE], f[_REWARD_PLANE + 1:], pk.trace_pos, b[1 + B_PLANES:1 + B_PLANES + k],
                        b[1 + B_PLANES + k:], pk.env_f[:k], pk.env_f[k:], pk.team_b, pk.obs)


_unpack_compiled = inline(_unpack)


@inline
def _saturated(v: float, w: float, v_max: float, w_max: float) -> tuple[float, float, bool]:
    """(v, ω) clipped to [−v̄, v̄] × [−ω̄, ω̄] and whether that changed them (eq. (1)'s bounds)."""
    vc = _clip(v, -v_max, v_max)
    wc = _clip(w, -w_max, w_max)
    return vc, wc, vc != v or wc != w


class TraceRows(NamedTuple):
    """Where ``_trace_row`` writes: positions (k, B, n, 2), D0 and Z0 flags (k, B, n), the
    minimum pairwise distance (k, B)."""

    pos: np.ndarray
    in_d0: np.ndarray
    in_z0: np.ndarray
    md: np.ndarray


@inline
def _trace_row(q0: np.ndarray, q: np.ndarray, applied: np.ndarray, p: Any, tr: TraceRows, b: int,
               nobody: np.ndarray) -> float:
    """Environment b's physics trace: the arcs from q0 under ``applied`` at j·h, j = 1 … k − 1,
    then the end state q; the D0/Z0 flags and the minimum pairwise distance at each instant
    (among everyone: ``nobody`` is the empty mask). Returns the step's minimum distance.

    The same figures as the dense trace, with less work: a flag is decided on the squared
    distance unless that is within round-off of a threshold (``_range_flag_sq``), and the
    pairs that cannot be the closest at any instant of the step skip the sub-instants
    (``_sub_instant_minima``)."""
    n, h = q0.shape[0], p["h"]
    k = 1 if p["hold"] else p["k"]  # the reset holds the team: one instant, the start itself
    two_r, r0 = 2.0 * p["R"], p["r0"]
    for i in range(n):
        v = applied[i, 0]
        # The arc at τ = j·h (eq. (1), ``_arc``): chord v·τ·sinc(jφ) along θ0 + jφ, φ = ω·h/2,
        # with e^{ijφ} and e^{i(θ0 + jφ)} by rotations: four sin/cos per robot for the k − 1
        # sub-instants instead of three each (the same positions to a few ulps).
        phi = 0.5 * h * applied[i, 1]
        cf, sf = np.cos(phi), np.sin(phi)
        c0, s0 = np.cos(q0[i, 2]), np.sin(q0[i, 2])
        cj, sj = 1.0, 0.0
        for j in range(k):
            pos = tr.pos[j, b]
            if j == k - 1:
                pos[i, 0], pos[i, 1] = q[i, 0], q[i, 1]
            else:
                cj, sj = cj * cf - sj * sf, sj * cf + cj * sf
                tau = float(j + 1) * h
                chord = v * tau * (sj / ((j + 1) * phi) if phi != 0.0 else 1.0)
                pos[i, 0] = q0[i, 0] + chord * (c0 * cj - s0 * sj)
                pos[i, 1] = q0[i, 1] + chord * (s0 * cj + c0 * sj)
            in_d0, in_rng = _range_flag_sq(pos[i, 0] - p["tx"], pos[i, 1] - p["ty"], two_r, r0, p["R"])
            tr.in_d0[j, b, i] = in_d0
            tr.in_z0[j, b, i] = in_d0 and not in_rng
    end = _min_distance_row(tr.pos[k - 1, b], nobody, False)
    tr.md[k - 1, b] = end
    md = end
    if k > 1:
        if n <= _ALL_PAIRS_MAX_N:
            _sub_instant_minima(tr.pos[:, b], applied, p["dt"], tr.md[:, b])
        else:  # large teams: the x-sorted sweep of every instant (near n log n already)
            for j in range(k - 1):
                tr.md[j, b] = _min_distance_row(tr.pos[j, b], nobody, False)
        for j in range(k - 1):
            mj = tr.md[j, b]
            if mj < md or mj != mj:
                md = mj
    return md


#: Margins of the trace's exact shortcuts: far above the ~1e-15 relative round-off of a squared
#: distance or of an arc's position, far below any figure (the shortcut falls back to the full
#: computation inside them).
_REL_MARGIN = 1e-12
_ABS_MARGIN = 1e-9  # m


@inline
def _range_flag_sq(dx: float, dy: float, two_r: float, r0: float, R: float) -> tuple[bool, bool]:
    """``_range_flag(hypot(dx, dy), R, r0)``, from dx² + dy² where that is clear of both
    thresholds by the relative margin (hypot is correctly rounded to within an ulp, the square
    to a few): the same flags, hypot only within round-off of 2R or r0 (or where the square
    under- or overflows)."""
    d2 = dx * dx + dy * dy
    if d2 > 1e-280 and d2 < 1e280:
        a, c = two_r * two_r, r0 * r0
        if abs(d2 - a) > _REL_MARGIN * a and abs(d2 - c) > _REL_MARGIN * c:
            in_d0 = d2 < a
            return in_d0, in_d0 and d2 > c
    return _range_flag(np.hypot(dx, dy), R, r0)


@inline
def _sub_instant_minima(pos: np.ndarray, applied: np.ndarray, dt: float, md: np.ndarray) -> None:
    """md[j] for the sub-instants j < k − 1 of one environment (pos (k, n, 2); md[k − 1], the
    end instant's, is given), equal to the dense minimum over every pair.

    Broad phase: over the step, robot i moves at most s_i = |v_i|·dt (its arc's length), so a
    pair at d_end apart at the end is between d_end − s_i − s_l and d_end + s_i + s_l apart at
    every instant. U, the least upper bound over pairs, bounds every instant's minimum; a pair
    whose lower bound exceeds U is never the closest and skips the sub-instants. The others
    fold in with the dense fold's rule (hypot where the square is within round-off of the
    best so far), so each md[j] is the same hypot, the same bits."""
    k, n = pos.shape[0], pos.shape[1]
    end = pos[k - 1]
    upper = np.inf
    for i in range(n):
        si = abs(applied[i, 0]) * dt
        for l in range(i + 1, n):
            dx, dy = end[l, 0] - end[i, 0], end[l, 1] - end[i, 1]
            u = np.sqrt(dx * dx + dy * dy) + si + abs(applied[l, 0]) * dt
            if u < upper:
                upper = u
    upper += _REL_MARGIN * upper + _ABS_MARGIN
    for j in range(k - 1):
        md[j] = np.inf
    for i in range(n):
        si = abs(applied[i, 0]) * dt
        for l in range(i + 1, n):
            dx, dy = end[l, 0] - end[i, 0], end[l, 1] - end[i, 1]
            if np.sqrt(dx * dx + dy * dy) - si - abs(applied[l, 0]) * dt > upper:
                continue  # never the closest pair: no sub-samples
            for j in range(k - 1):
                md[j] = _pair_min_fold(pos[j, l, 0] - pos[j, i, 0], pos[j, l, 1] - pos[j, i, 1], md[j])


@inline
def _pair_min_fold(dx: float, dy: float, best: float) -> float:
    """min(best, hypot(dx, dy)), hypot evaluated only where dx² + dy² is within round-off of
    best² (a smaller hypot has a smaller square, to a few ulps) or the square under- or
    overflows (``metrics._pair_min_update``'s rule, without its running square)."""
    d2 = dx * dx + dy * dy
    if d2 <= best * best * (1.0 + _REL_MARGIN) or not (d2 > 1e-280 and d2 < 1e280):
        h = np.hypot(dx, dy)
        if h < best or h != h:
            if best == best:
                best = h
    return best


@inline
def _extra_columns(o: np.ndarray, p: Any, nearest: tuple, neighbours: tuple) -> None:
    """The "nearest" (flag, distance, bearing) and "neighbours" (ahead and behind distance and
    bearing) obs_extras groups into o, where the layout has them."""
    if p["nearest_col"] >= 0:
        for c in range(3):
            o[p["nearest_col"] + c] = np.float32(nearest[c])
    if p["neighbours_col"] >= 0:
        for c in range(4):
            o[p["neighbours_col"] + c] = np.float32(neighbours[c])


@kernel
def _fused_kernel(inputs, counts, params, weights, outputs):  # pragma: no cover - compiled
    """The ideal world's step for every environment: ``FusedInputs`` and ``Packed`` (as
    plain tuples: numba unboxes those faster than named ones), ``counts`` = (the saturation
    counts so far (B, n), the robots the caller clipped (B, n), or (1, 0): none),
    ``FUSED_PARAMS`` and the reward weights; the stages of ``staged_step``. Records of many
    arrays are used here and passed to the row functions whole only once per call (see
    ``sensing._sense_envs``). Returns the number of non-finite actions (their results are
    meaningless: the caller refuses them)."""
    x, p = FusedInputs(*inputs), params[0]
    counts_in, pre = counts
    has_pre = pre.shape[1] > 0
    nonfinite = 0
    pk = Packed(*outputs)
    out = _unpack_compiled(pk, p["k"])
    counts_out = pk.sense_i[_COUNT_PLANE]
    sense_p = SenseParams(p["R"], p["r0"], p["sensing_radius"], p["nearest"], p["neighbours"])
    team_p = TeamParams(p["n_agents"], p["tol"], p["tol_fine"])
    reward_p = RewardParams(p["n_agents"], p["R"], p["r0"], p["closing_scale"], p["speed_ref"])
    B, n = x.robots.shape[0], x.robots.shape[1]
    own_bounds = x.bounds.shape[0] > 1
    nobody = np.zeros((1, 0), dtype=np.bool_)
    tr = TraceRows(out.trace_pos, out.trace_in_d0, out.trace_in_z0, out.trace_md)
    hold = p["hold"] != 0  # the reset (``_reset_fused``): the team as it stands, measured as after a step
    for b in prange(B):
        q0, q, applied = x.robots[b], out.robots[b], out.applied[b]
        # 1. saturation to the bounds (counted), 2. the arc over dt (eq. (1))
        for i in range(n):
            if hold:
                q[i, 0], q[i, 1], q[i, 2] = q0[i, 0], q0[i, 1], q0[i, 2]
                applied[i, 0], applied[i, 1], out.clipped[b, i] = 0.0, 0.0, False
                counts_out[b, i] = counts_in[b, i]
                continue
            bound = x.bounds[pick(b, own_bounds), pick(i, own_bounds)]
            a = x.actions[b, i]
            if not (np.isfinite(a[0]) and np.isfinite(a[1])):
                nonfinite += 1
            v, w, hit = _saturated(a[0], a[1], bound[0], bound[1])
            hit = hit or (has_pre and pre[b, i])
            applied[i, 0], applied[i, 1], out.clipped[b, i] = v, w, hit
            counts_out[b, i] = counts_in[b, i] + (1 if hit else 0)
            q[i, 0], q[i, 1], q[i, 2] = _arc(q0[i, 0], q0[i, 1], q0[i, 2], v, w, p["dt"])
        # 4. the physics trace (its minimum distance is the team's)
        out.team_f[3, b] = _trace_row(q0, q, applied, p, tr, b, nobody[0])
    # 5. truth at the new instant
    r = _sense_rows(out.sense_f, out.sense_b, out.sense_i)
    target = np.empty((1, 2))
    target[0, 0], target[0, 1] = p["tx"], p["ty"]
    _sense_envs(out.robots, target, sense_p, Roles(nobody, False, nobody, False), r)
    team = TeamInputs(r.psi_minus, r.has_neighbour, r.in_range, r.y_e, r.theta_e)
    for b in prange(B):
        # the team's metrics
        tf, tb = out.team_f, out.team_b
        tf[0, b], tf[1, b], tf[2, b], tb[0, b], tb[1, b], tb[2, b] = _team_row(team, b, nobody[0], False, team_p)
        # the reward, 6. the observation
        for i in range(n):
            near = p["nearest"] and r.nearest[b, i]
            rw = _robot_reward(RewardInputs(r.y_e[b, i], r.theta_e[b, i], r.in_range[b, i], r.has_neighbour[b, i],
                                            r.psi_minus[b, i], r.psi_plus[b, i], r.in_d0[b, i], r.d[b, i],
                                            x.last_d[b, i], out.applied[b, i, 0], near, r.nearest_dist[b, i]),
                               float(p["n_agents"]), True, reward_p)
            for c in range(len(rw)):
                out.components[c, b, i] = rw[c]
            out.reward[b, i] = _total(rw, weights)
            o = out.obs[b, i]
            o[:] = 0.0
            _robot_obs(o, p["obs_mode"], p["R"],
                       ObsInputs(r.in_range[b, i], r.target_sensed[b, i], r.d[b, i], r.alpha[b, i],
                                 r.has_neighbour[b, i], r.psi_minus[b, i], r.psi_plus[b, i], r.relay[b, i],
                                 r.relay_dist[b, i], r.relay_bearing[b, i], near, r.nearest_dist[b, i],
                                 r.nearest_bearing[b, i]))
            _extra_columns(o, p, (1.0 if r.nearest[b, i] else 0.0, r.nearest_dist[b, i], r.nearest_bearing[b, i]),
                           (r.ahead_dist[b, i], r.ahead_bearing[b, i], r.behind_dist[b, i], r.behind_bearing[b, i]))
    return nonfinite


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


def _step_fused(config: EnclosingConfig, P: Plan, state: SimState, a: np.ndarray,
                pre_clipped: np.ndarray | None, checked: bool = True) -> tuple[SimState, StepResult]:
    B, n = state.alive.shape
    x = FusedInputs(state.robots, a, P.bound3 if state.bounds is None else state.bounds, state.last_d)
    counts = (state.clip_count, _NO_PRE if pre_clipped is None else pre_clipped)
    T = threads()
    if T > 1 and B >= _MIN_SLICE * T:
        out, nonfinite = _packed_sliced(P, x, T, counts)
    else:
        out, nonfinite = run_packed(P, x, counts=counts)
    if nonfinite and not checked:
        raise NonFiniteActions(f"{nonfinite} action(s) not finite")
    clipped = out.planes_b[_CLIPPED_PLANE]
    s = state.steps + 1
    state = state.evolve(robots=out.robots, steps=s, last_d=out.planes_f[_D_PLANE],
                         clip_count=out.sense_i[_COUNT_PLANE])
    truncated = (np.ones if s >= P.n_steps else np.zeros)(B, dtype=bool)
    nobody_failed, _, _ = _ideal_trace(P, B, n)
    # The records over the kernel's rows (measurements, metrics, trace, components) are built
    # on first use: a caller that reads only the observation and the reward never pays for them.
    return state, StepResult.lazy(_FUSED_BUILDERS, (P, out), obs=out.obs, reward=out.planes_f[_REWARD_PLANE],
                                  clipped=clipped, truncated=truncated, terminated=nobody_failed, alive=state.alive,
                                  target=state.target.pos)


class NonFiniteActions(ValueError):
    """``step(..., checked=False)`` was given a non-finite action (the caller words the error)."""


_NO_PRE = np.zeros((1, 0), dtype=np.bool_)  # counts' "nobody was clipped by the caller"


#: d_i0's plane among the sense rows' floats (``SenseRows`` field order).
_D_PLANE = SenseRows._fields.index("d")


def _fused_measurements(P: Plan, pk: Packed) -> dict[str, Any]:
    """The fused step's lazily built ``StepResult`` fields, by group: records over the kernel's
    rows (views of ``Packed`` taken directly: ``_unpack`` gives the same arrays)."""
    m = measurements_from_planes(pk.planes_f, pk.planes_b[1:1 + B_PLANES], pk.sense_i, P.nearest, P.neighbours)
    return {"measurements": m, "observed": m, "goal": m}


def _fused_team(P: Plan, pk: Packed) -> dict[str, Any]:
    ef, tb, k = pk.env_f, pk.team_b, P.k
    return {"team": TeamMetrics.of(ef[k], ef[k + 1], ef[k + 2], tb[0], tb[1], tb[2], ef[k + 3])}


def _fused_trace(P: Plan, pk: Packed) -> dict[str, Any]:
    bo, k = pk.planes_b, P.k
    _, everyone, target = _ideal_trace(P, pk.robots.shape[0], pk.robots.shape[1])
    return {"trace": PhysicsTrace.of(pk.trace_pos, target, everyone, everyone, bo[1 + B_PLANES:1 + B_PLANES + k],
                                     bo[1 + B_PLANES + k:], pk.env_f[:k])}


def _fused_components(P: Plan, pk: Packed) -> dict[str, Any]:
    return {"components": Components(pk.planes_f[_REWARD_PLANE + 1:])}


def _fused_applied(P: Plan, pk: Packed) -> dict[str, Any]:
    return {"physical_actions": pk.applied}


#: Which builder makes each lazily built field of the fused step's result.
_FUSED_BUILDERS = {"measurements": _fused_measurements, "observed": _fused_measurements, "goal": _fused_measurements,
                   "team": _fused_team, "trace": _fused_trace, "components": _fused_components,
                   "physical_actions": _fused_applied}


def _reset_fused(P: Plan, state: SimState) -> tuple[SimState, Instant]:
    """The first instant of the ideal world by the fused kernel holding the team still (``hold``:
    no arc; the trace is the start itself): the same bits as ``_reset_staged``, and a first run
    compiles one kernel for reset and step instead of five."""
    B, n = state.alive.shape
    hold = P.params.copy()
    hold["hold"] = 1
    bounds = P.bound3 if state.bounds is None else state.bounds
    out = run_fused(P, FusedInputs(state.robots, np.zeros((B, n, 2)), bounds, state.last_d), hold)
    m = measurements_from_planes(out.sense_f, out.sense_b, out.sense_i, P.nearest, P.neighbours)
    spacing, e_y, e_theta, md = out.team_f
    all_in, holds, holds_fine = out.team_b
    tm = TeamMetrics.of(spacing, e_y, e_theta, all_in, holds, holds_fine, md)
    return dataclasses.replace(state, last_d=m.d), Instant(out.obs, m, m, tm, m)


#: Fewest environments per thread worth a slice (below, the serial kernel is as fast).
_MIN_SLICE = 64


def _packed_outputs(P: Plan, B: int, n: int) -> Packed:
    """Fresh output arrays of the fused kernel for B environments (a step never reuses them:
    what it returns is the caller's to keep)."""
    k = P.k
    return Packed(np.empty((F_PLANES + 1 + N_COMPONENTS, B, n)), np.empty((1 + B_PLANES + 2 * k, B, n), dtype=np.bool_),
                  np.empty((I_PLANES + 1, B, n), dtype=np.int64), np.empty((B, n, 3)), np.empty((B, n, 2)),
                  np.empty((k, B, n, 2)), np.empty((k + 4, B)), np.empty((3, B), dtype=np.bool_),
                  np.empty((B, n, P.layout.dim), dtype=np.float32))


def run_packed(P: Plan, x: FusedInputs, params: np.ndarray | None = None,
               counts: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[Packed, int]:
    """The fused kernel on ``x`` into fresh outputs, and the number of non-finite actions.
    ``params``: ``P.params`` unless given; ``counts``: (saturation counts so far, the caller's
    clipped mask or ``_NO_PRE``), zero counts if None."""
    B, n = x.robots.shape[0], x.robots.shape[1]
    out = _packed_outputs(P, B, n)
    if counts is None:
        counts = (np.zeros((B, n), dtype=np.int64), _NO_PRE)
    nonfinite = _fused_kernel(tuple(x), counts, P.params if params is None else params, P.weights, tuple(out))
    return out, nonfinite


def run_fused(P: Plan, x: FusedInputs, params: np.ndarray | None = None) -> FusedOutputs:
    """``run_packed``'s outputs by name."""
    return _unpack(run_packed(P, x, params)[0], P.k)


def _packed_sliced(P: Plan, x: FusedInputs, T: int,
                   counts: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[Packed, int]:
    """The fused kernel over T slices of the batch, one per thread, joined: every environment's
    computation is the serial one, so are its bits."""
    B = x.robots.shape[0]
    cuts = [B * t // T for t in range(T + 1)]
    own_bounds = x.bounds.shape[0] == B
    if counts is None:
        counts = (np.zeros((B, x.robots.shape[1]), dtype=np.int64), _NO_PRE)
    given, pre = counts

    def run(lo: int, hi: int) -> tuple[Packed, int]:
        return run_packed(P, FusedInputs(x.robots[lo:hi], x.actions[lo:hi], x.bounds[lo:hi] if own_bounds else x.bounds,
                                         x.last_d[lo:hi]),
                          counts=(given[lo:hi], pre if pre.shape[1] == 0 else pre[lo:hi]))

    parts = list(_pool(T).map(run, cuts[:-1], cuts[1:]))
    joined = Packed._make(np.concatenate([p[0][j] for p in parts], axis=ax) for j, ax in enumerate(_PACKED_BATCH_AXIS))
    return joined, sum(p[1] for p in parts)


def _fused_sliced(P: Plan, x: FusedInputs, T: int) -> FusedOutputs:
    """``_packed_sliced``'s outputs by name."""
    return _unpack(_packed_sliced(P, x, T)[0], P.k)


_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(T: int) -> ThreadPoolExecutor:
    pool = _POOLS.get(T)
    if pool is None:
        pool = _POOLS[T] = ThreadPoolExecutor(max_workers=T, thread_name_prefix="enclosing-step")
    return pool


def _ideal_trace(P: Plan, B: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read-only arrays of the ideal world, made once per batch size: (B, n) all False (nobody
    fails), (k, B, n) all True (who is alive and present at each physics instant) and (k, B, 2)
    the target at rest at each instant."""
    hit = P.traces.get(B)
    if hit is None:
        nobody = np.zeros((B, n), dtype=bool)
        everyone = np.ones((P.k, B, n), dtype=bool)
        target = np.empty((P.k, B, 2))
        target[...] = P.static_target
        for arr in (nobody, everyone, target):
            arr.flags.writeable = False
        hit = P.traces[B] = (nobody, everyone, target)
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
