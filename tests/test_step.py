"""The pure step and the physics resolution:

* with every world model off, trajectories (states, observations, rewards) equal those of the
  simulator before the world models existed, to round-off (recorded in tests/data);
* the physics step h: dt = k·h with k an integer, default h = dt for dt ≤ 0.01, else the largest
  h ≤ 0.01 dividing dt; for a fixed target h changes nothing;
* the physics trace holds the exact arcs at every physics instant; safety quantities (minimum
  pairwise distance, D0 exits, Z0 entries) are evaluated there, so a pass between two control
  instants is caught;
* ``step`` is pure: it never modifies the state it is given and is a function of its inputs.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from _truth import arc, min_distance
from hypothesis import given
from hypothesis import strategies as st

from enclosing_env.core import step as core_step
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim

DATA = Path(__file__).parent / "data"


def _reference_module():
    spec = importlib.util.spec_from_file_location("make_pre_v2", DATA / "make_pre_v2_trajectories.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_ideal_world_reproduces_pre_world_model_trajectories():
    """Open loops of 30–60 steps: states and rewards within 1e-12 (a start moved by 1e-12 moves
    an open loop's states by about as much, tests/_goldens.py; a last-bit difference, e.g.
    numpy's AVX-512 atan2 against the C library's, by ~1e-15), observations within one float32
    ulp (the same last bits, rounded to float32)."""
    ref = np.load(DATA / "pre_v2_trajectories.npz")
    now = _reference_module().trajectories()
    assert set(ref.files) <= set(now)  # columns added since (success, steady errors, failures) are extra
    for key in ref.files:
        a, b = ref[key], now[key]
        assert b.dtype == a.dtype and b.shape == a.shape, key
        if key.endswith("/obs"):
            ulp = np.spacing(np.maximum(np.abs(a), np.abs(b))).astype(np.float64)
            assert np.all(np.abs(a.astype(np.float64) - b) <= ulp), key
        else:
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("physics_dt", [0.05, 0.01, 0.001, 0.0125])
def test_physics_step_changes_nothing_for_a_fixed_target(physics_dt):
    base = EnclosingConfig(n_agents=4, dt=0.05, max_cycles=30, sensing_radius=12.0, init="mixed")
    other = base.replace(physics_dt=physics_dt)
    assert other.substeps == round(0.05 / physics_dt)
    out = []
    for c in (base, other):
        sim = BatchSim(c, 2)
        obs = [sim.reset(seed=8)]
        rng = np.random.default_rng(1)
        rec = []
        for _ in range(c.n_steps):
            res = sim.step(rng.uniform(-1, 1, (2, 4, 2)) * [5.0, 4.0])
            rec += [sim.state.copy(), res.obs, res.reward]
        out.append(obs + rec)
    for x, y in zip(*out):
        assert x.tobytes() == y.tobytes()


@pytest.mark.parametrize("dt, k", [(0.005, 1), (0.01, 1), (0.02, 2), (0.025, 3), (0.05, 5), (0.07, 7),
                                   (0.1, 10), (0.015, 2), (0.29, 29), (0.57, 57)])
def test_default_physics_step(dt, k):
    c = EnclosingConfig(dt=dt, max_time=5.0)
    assert c.substeps == k
    assert c.physics_step == pytest.approx(dt / k, rel=1e-15)
    assert c.physics_step <= 0.01 * (1 + 1e-12)


@given(m=st.integers(1, 120))
def test_default_physics_step_for_multiples_of_the_limit(m):
    # dt = m·0.01 (as the float it is): the largest h ≤ 0.01 dividing it is 0.01, k = m
    assert EnclosingConfig(dt=m * 0.01, max_time=10.0).substeps == m


def test_trace_holds_exact_arcs_at_every_physics_instant():
    c = EnclosingConfig(n_agents=3, dt=0.1, max_cycles=4, init="given",
                        initial_state=((1.0, 0.0, 0.2), (-2.0, 1.0, -1.0), (0.0, -3.0, 3.0)))
    assert c.substeps == 10
    sim = BatchSim(c, 1)
    sim.reset(seed=0)
    a = np.array([[[3.0, 2.0], [-1.5, 0.0], [6.0, -20.0]]])
    for _ in range(4):
        start = sim.state[0].copy()
        res = sim.step(a)
        assert res.trace.positions.shape == (10, 1, 3, 2)
        for j in range(10):
            for i in range(3):
                want = arc(start[i], a[0, i, 0], a[0, i, 1], (j + 1) * c.physics_step)
                np.testing.assert_allclose(res.trace.positions[j, 0, i], want[:2], atol=1e-12)
            assert res.trace.min_distance[j, 0] == pytest.approx(min_distance(res.trace.positions[j, 0]), abs=1e-12)
        np.testing.assert_array_equal(res.trace.positions[-1, 0], sim.state[0, :, :2])
        assert res.team.min_distance[0] == res.trace.min_distance[:, 0].min()


def _head_on(gap=0.003):
    """Two robots on a line towards each other at 12 m/s each: 1.2 m apart at both control
    instants t = 0 and t = 0.1 s, 'gap' m apart (laterally) at t = 0.05 s, a physics instant."""
    c = EnclosingConfig(n_agents=2, dt=0.1, max_cycles=3, init="given",
                        initial_state=((-0.6, 4.0, 0.0), (0.6, 4.0 + gap, math.pi)))
    sim = BatchSim(c, 1)
    sim.reset(seed=0)
    return c, sim, np.array([[[12.0, 0.0], [12.0, 0.0]]])


def test_close_pass_between_control_instants_is_caught():
    c, sim, a = _head_on()
    assert sim.team.min_distance[0] == pytest.approx(math.hypot(1.2, 0.003), abs=1e-12)
    res = sim.step(a)
    # sampling at control instants misses it ...
    assert min_distance(sim.state[0, :, :2]) == pytest.approx(math.hypot(1.2, 0.003), abs=1e-9)
    # ... the physics resolution does not
    assert res.trace.min_distance[:, 0].min() == pytest.approx(0.003, abs=1e-9)
    assert int(np.argmin(res.trace.min_distance[:, 0])) == 4            # t = 0.05 s = 5·h
    assert res.team.min_distance[0] == pytest.approx(0.003, abs=1e-9)
    res = sim.step(a)  # moving apart: the next step's minimum is its own
    assert res.team.min_distance[0] > 1.2


def test_close_pass_counts_in_the_env_infos():
    import enclosing_env

    c, _, a = _head_on()
    env = enclosing_env.parallel_env(config=c)
    env.reset(seed=0)
    _, _, _, _, infos = env.step({ag: a[0, i] for i, ag in enumerate(env.agents)})
    assert infos["robot_0"]["team"]["min_distance"] == pytest.approx(0.003, abs=1e-9)


def test_d0_exit_between_control_instants_is_caught():
    # a robot at d = 5.9 heading radially out, turning hard: it leaves D0 (d > 6) and comes back
    # within one control period; in D0 at both control instants
    c = EnclosingConfig(n_agents=2, dt=0.1, max_cycles=2, init="given",
                        initial_state=((5.9, 0.0, 0.0), (-3.0, 0.0, 1.0)))
    sim = BatchSim(c, 1)
    sim.reset(seed=0)
    assert sim.measurements.in_d0[0, 0]
    res = sim.step(np.array([[[12.0, 50.0], [0.0, 0.0]]]))
    assert sim.measurements.in_d0[0, 0]
    fine = [arc((5.9, 0.0, 0.0), 12.0, 50.0, (j + 1) * 0.01) for j in range(10)]
    out = [math.hypot(p[0], p[1]) > 6.0 for p in fine]
    assert any(out)                                         # the geometry does leave D0 ...
    np.testing.assert_array_equal(~res.trace.in_d0[:, 0, 0], out)   # ... and the trace says when
    assert res.trace.in_d0[:, 0, 1].all()


def test_z0_entry_between_control_instants_is_caught():
    # a robot crossing the target: 0.6 m from it at both control instants, 0.01 m at t = 0.05 s
    c = EnclosingConfig(n_agents=2, dt=0.1, max_cycles=2, init="given",
                        initial_state=((-0.6, 0.01, 0.0), (3.0, 0.0, 1.0)))
    sim = BatchSim(c, 1)
    sim.reset(seed=0)
    res = sim.step(np.array([[[12.0, 0.0], [0.0, 0.0]]]))
    assert not sim.measurements.in_d0[0, 0] or sim.measurements.in_range[0, 0]  # not in Z0 at the instant
    d = np.array([math.hypot(-0.6 + 12 * (j + 1) * 0.01, 0.01) for j in range(10)])
    np.testing.assert_array_equal(res.trace.in_z0[:, 0, 0], d < c.r0)
    assert res.trace.in_z0[:, 0, 0].any()
    assert not res.trace.in_z0[:, 0, 1].any()


@pytest.mark.parametrize("preset", ["default", "realistic", "stall", "moving", "dropout"])
def test_step_is_pure(preset):
    c = EnclosingConfig.preset(preset, max_cycles=8, failures={"mode": "stall", "count": 1, "time": 0.12}
                               if preset in ("realistic", "stall") else EnclosingConfig().failures)
    sim = BatchSim(c, 2)
    sim.reset(seed=3)
    a = np.full((2, c.n_agents, 2), 0.7)
    for _ in range(4):
        sim.step(a)
    state = sim.world
    snapshot = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(state).items()}
    s1, r1 = core_step.step(c, state, a)
    s2, r2 = core_step.step(c, state, a)
    for k, v in snapshot.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(getattr(state, k), v, err_msg=k)
    np.testing.assert_array_equal(state.target.pos, snapshot["target"].pos)
    for x, y in ((s1.robots, s2.robots), (r1.obs, r2.obs), (r1.reward, r2.reward),
                 (s1.target.pos, s2.target.pos), (r1.physical_actions, r2.physical_actions)):
        assert x.tobytes() == y.tobytes()


def test_ideal_world_evaluation_rows_equal_the_pre_world_model_ones():
    """Every column of the evaluation is unchanged — counts and flags exactly, the rest within
    1e-6, the round-off a closed loop can amplify (tests/_goldens.py) — except the minimum
    distance at dt > 0.01, which is now taken at physics resolution: it can only be smaller."""
    spec = importlib.util.spec_from_file_location("make_pre_v2_ev", DATA / "make_pre_v2_evaluation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ref = np.load(DATA / "pre_v2_evaluation.npz")
    now = mod.rows()
    assert set(ref.files) <= set(now)  # columns added since (success, steady errors, failures) are extra
    for key in ref.files:
        if key == "default/min_distance" or key == "square/min_distance":   # dt = 0.05: h = 0.01
            assert np.all(now[key] <= ref[key]), key
            continue
        if ref[key].dtype.kind == "f":
            np.testing.assert_allclose(now[key], ref[key], rtol=0, atol=1e-6, err_msg=key)
        else:
            np.testing.assert_array_equal(now[key], ref[key], err_msg=key)
