"""The fused ideal-world kernel is an accelerator of the staged step, the definition.

``core.step.staged_step`` runs one stage after another (actuators, arcs, target, trace,
sensing, sensor model, observation) for every world model; ``step`` runs the ideal world
through ``_fused_kernel`` instead. For every world model and both control-period regimes
(dt = physics step, and dt = k·h with k > 1), each step of a staged trajectory is recomputed by
the fused kernel from the same state and the actions the staged step applied (after delay,
noise and saturation), and everything the world model leaves ideal must agree: the arcs, the
physics trace, the true measurements, the team's metrics, the reward and the observation.

Tolerance: both paths call the same row functions (``_arc``, ``_sense_row``, ``_team_row``,
``_robot_reward``, ``_robot_obs``) on the same inputs, so they agree today to the last bit; the
floats are compared within 1e-12 (m, rad, reward units), a few hundred float64 ulps of the
O(10) quantities of one step — room for an operation order a compiler may choose, far below
any physical effect — and flags, indices and float32 observations within one float32 ulp
(observations) or exactly (flags, indices).
"""

from __future__ import annotations

import numpy as np
import pytest

from enclosing_env.core import step as core_step
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sensing import sense_rows
from enclosing_env.core.sim import BatchSim

ATOL = 1e-12

WORLDS = {
    "ideal": {},
    "ideal_rl_nn_extras": dict(obs_mode="rl_nn", obs_extras=("nearest", "neighbours")),
    "heterogeneous_bounds": dict(actuator_noise={"v_max_range": (6.0, 12.0), "omega_max_range": (20.0, 50.0)}),
    "sensor_noise": dict(sensor_noise={"d": 0.05, "alpha": 0.05, "psi": 0.05}),
    "dropout": dict(sensor_noise={"dropout": 0.3}, obs_extras=("age",)),
    "target_constant": dict(target_motion={"kind": "constant", "speed": 0.5}),
    "target_random_walk": dict(target_motion={"kind": "random_walk", "speed": 0.5, "heading_noise": 0.5}),
    "target_circle": dict(target_motion={"kind": "circle", "speed": 0.5, "radius": 3.0}),
    "target_evasive": dict(target_motion={"kind": "evasive", "speed": 0.5, "turn_rate": 2.0}),
    "actuator_noise": dict(actuator_noise={"v": 0.1, "omega": 0.1}),
    "delay": dict(actuator_noise={"delay": 2}),
    "failures_vanish": dict(failures={"mode": "vanish", "count": 2, "time": 0.06}),
    "failures_stall": dict(failures={"mode": "stall", "count": 2, "time": 0.06}),
}
REGIMES = {"dt_is_physics_dt": 0.01, "dt_is_5_physics_dt": 0.05}
STEPS, B = 12, 3


def _close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, what
    if a.dtype.kind == "f" and a.dtype.itemsize == 8:
        np.testing.assert_allclose(a, b, rtol=0, atol=ATOL, err_msg=what)
    elif a.dtype == np.float32:
        ulp = np.spacing(np.maximum(np.abs(a), np.abs(b)))
        assert np.all(np.abs(a.astype(np.float64) - b) <= ulp), what
    else:
        np.testing.assert_array_equal(a, b, err_msg=what)


def _fused(P: core_step.Plan, state, actions: np.ndarray, target: np.ndarray | None) -> core_step.FusedOutputs:
    """The fused kernel from ``state`` under ``actions``, environment by environment when the
    target moves (its position after the step stands for the kernel's target at rest)."""
    Bn = state.robots.shape[:2]
    bounds = P.bound3 if state.bounds is None else state.bounds
    if target is None:
        return core_step.run_fused(P, core_step.FusedInputs(state.robots, actions, bounds, state.last_d))
    parts = []
    for b in range(Bn[0]):
        x = core_step.FusedInputs(state.robots[b:b + 1], actions[b:b + 1],
                                  bounds if bounds.shape[0] == 1 else bounds[b:b + 1], state.last_d[b:b + 1])
        params = P.params.copy()
        params[0]["tx"], params[0]["ty"] = target[b]
        parts.append(core_step.run_fused(P, x, params))
    return core_step.FusedOutputs._make(np.concatenate([p[j] for p in parts], axis=ax)
                                        for j, ax in enumerate(core_step._BATCH_AXIS))


@pytest.mark.parametrize("dt", REGIMES.values(), ids=REGIMES.keys())
@pytest.mark.parametrize("world", WORLDS)
def test_fused_kernel_equals_the_staged_step(world: str, dt: float) -> None:
    config = EnclosingConfig(n_agents=5, dt=dt, init="mixed", sensing_radius=12.0, **WORLDS[world])
    assert config.substeps == round(dt / 0.01)
    ideal = config.replace(sensor_noise={}, target_motion={}, failures={},
                           obs_extras=tuple(g for g in config.obs_extras if g not in ("rates", "age")),
                           actuator_noise={"v_max_range": config.actuator_noise.v_max_range,
                                           "omega_max_range": config.actuator_noise.omega_max_range})
    assert (world.startswith("ideal") or world == "heterogeneous_bounds") == core_step.make_plan(config).fused
    P, P_ideal = core_step.make_plan(config), core_step.make_plan(ideal)
    assert P_ideal.fused
    sim = BatchSim(config, B)
    sim.reset(seed=5)
    state = sim.world
    rng = np.random.default_rng(9)
    bound = np.array([config.v_max, config.omega_max])
    for _ in range(STEPS):
        actions = rng.uniform(-1.3, 1.3, (B, config.n_agents, 2)) * bound  # some beyond the bounds
        new, res = core_step.staged_step(config, state, actions, P)
        fused_in = actions if P.fused else res.physical_actions
        moving = config.target_motion.moving
        out = _fused(P_ideal, state, fused_in, res.target if moving else None)
        fused_m = core_step.measurements_from_rows(sense_rows(out.sense_f, out.sense_b, out.sense_i),
                                                   P_ideal.nearest, P_ideal.neighbours)
        moved = ~res.terminated.any(axis=1)  # no robot failed inside the step: every arc runs the whole dt
        _close(out.applied[moved], res.physical_actions[moved], "applied actions")
        if P.fused:
            _close(out.clipped, res.clipped, "clipped")
        _close(out.robots[moved], new.robots[moved], "robots")
        _close(out.trace_pos[:, moved], res.trace.positions[:, moved], "trace positions")
        last = slice(None) if not moving else slice(-1, None)  # a moving target is at rest only at the end
        _close(out.trace_in_d0[last][:, moved], res.trace.in_d0[last][:, moved], "trace in D0")
        _close(out.trace_in_z0[last][:, moved], res.trace.in_z0[last][:, moved], "trace in Z0")
        whole = moved & res.alive.all(axis=1) & new.present.all(axis=1)  # nobody failed yet
        if not moving:
            _close(out.trace_md[:, whole], res.trace.min_distance[:, whole], "trace min distance")
        for name in ("phi", "d", "alpha", "y_e", "theta_e", "in_d0", "in_range", "target_sensed"):
            _close(getattr(fused_m, name)[whole], getattr(res.measurements, name)[whole], name)
        for name in ("psi_minus", "psi_plus", "has_neighbour", "next_idx", "prev_idx"):
            _close(getattr(fused_m.sep, name)[whole], getattr(res.measurements.sep, name)[whole], name)
        for name in ("flag", "idx", "dist", "bearing"):
            _close(getattr(fused_m.relay, name)[whole], getattr(res.measurements.relay, name)[whole], "relay " + name)
        if not moving:  # θ_e of the goal is taken in the target's frame
            spacing, e_y, e_theta, md = out.team_f
            for name, x in (("spacing_error", spacing), ("y_error", e_y), ("theta_error", e_theta)):
                _close(x[whole], getattr(res.team, name)[whole], name)
            for name, x in zip(("all_in_range", "holds", "holds_fine"), out.team_b):
                _close(x[whole], getattr(res.team, name)[whole], name)
            _close(out.components[:, whole], res.components.stack[:, whole], "reward components")
            _close(out.reward[whole], res.reward[whole], "reward")
        if not config.sensor_noise.active and not moving:
            _close(out.obs[whole], res.obs[whole], "observation")
        state = new
    if config.failures.active:
        assert not state.alive.all()  # the failure happened within the episode: both sides were compared


def test_step_runs_the_fused_kernel_in_the_ideal_world_and_its_results_are_the_staged_ones() -> None:
    config = EnclosingConfig(n_agents=6, dt=0.05, obs_mode="rl", init="mixed")
    P = core_step.make_plan(config)
    assert P.fused
    sim = BatchSim(config, 4)
    sim.reset(seed=1)
    a = np.random.default_rng(2).uniform(-1.5, 1.5, (4, 6, 2)) * [config.v_max, config.omega_max]
    s1, r1 = core_step.step(config, sim.world, a, P)
    s2, r2 = core_step.staged_step(config, sim.world, a, P)
    for x, y, what in ((s1.robots, s2.robots, "robots"), (r1.obs, r2.obs, "obs"), (r1.reward, r2.reward, "reward"),
                       (r1.clipped, r2.clipped, "clipped"), (s1.clip_count, s2.clip_count, "clip_count"),
                       (r1.trace.min_distance, r2.trace.min_distance, "min distance")):
        _close(x, y, what)
