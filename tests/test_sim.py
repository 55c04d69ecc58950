import re

import numpy as np
import pytest

import enclosing_env
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim


def _random_actions(rng, B, n, c):
    return rng.uniform(-1.2, 1.2, (B, n, 2)) * [c.v_max / 3, c.omega_max / 10]


def test_batch_equals_single_environments():
    c = EnclosingConfig(max_time=3.0)
    B = 64
    batch = BatchSim(c, B)
    batch.reset(seed=5)
    singles = []
    for b in range(B):
        e = enclosing_env.parallel_env(config=c)
        e.reset(options={"initial_state": batch.state[b]})
        singles.append(e)
    rng = np.random.default_rng(0)
    for _ in range(c.n_steps):
        a = _random_actions(rng, B, c.n_agents, c)
        res = batch.step(a)
        for b, e in enumerate(singles):
            obs, rew, *_ , info = e.step({ag: a[b, i] for i, ag in enumerate(e.possible_agents)})
            np.testing.assert_array_equal(np.stack(list(obs.values())), res.obs[b])
            np.testing.assert_array_equal(np.array(list(rew.values())), res.reward[b])
            np.testing.assert_array_equal(e.state(), batch.state[b])
    assert res.truncated.all()


def test_single_env_seed_equals_batch_episode_zero():
    c = EnclosingConfig()
    sim = BatchSim(c, 3)
    sim.reset(seed=9)
    e = enclosing_env.parallel_env(config=c)
    e.reset(seed=9)
    np.testing.assert_array_equal(e.state(), sim.state[0])


def test_bad_actions_leave_state_untouched():
    c = EnclosingConfig()
    sim = BatchSim(c, 2)
    sim.reset(seed=1)
    before = sim.state.copy()
    bad = np.zeros((2, 5, 2))
    bad[1, 3, 1] = np.nan
    with pytest.raises(ValueError, match="env 1, robot 3"):
        sim.step(bad)
    with pytest.raises(ValueError, match="shape"):
        sim.step(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="dtype"):
        sim.step(np.zeros((2, 5, 2), dtype=bool))
    np.testing.assert_array_equal(sim.state, before)
    assert sim.steps == 0


def test_saturation_counted():
    c = EnclosingConfig()
    sim = BatchSim(c, 1)
    sim.reset(seed=1)
    a = np.zeros((1, 5, 2))
    a[0, 2] = [100.0, 0.0]
    res = sim.step(a)
    assert res.clipped[0].tolist() == [False, False, True, False, False]
    assert res.physical_actions[0, 2, 0] == c.v_max
    sim.step(a)
    assert sim.clip_count[0].tolist() == [0, 0, 2, 0, 0]


def test_core_takes_physical_actions_whatever_the_action_mode():
    # normalisation is the adapters' concern (enclosing_env.actions): the core never scales
    c = EnclosingConfig(action_mode="normalized")
    sim = BatchSim(c, 1)
    sim.reset(seed=1)
    res = sim.step(np.full((1, 5, 2), 0.5))
    np.testing.assert_allclose(res.physical_actions[0], [[0.5, 0.5]] * 5)
    assert not res.clipped.any()
    res = sim.step(np.full((1, 5, 2), 13.0))  # beyond v̄ = 12: the physical bound saturates
    assert res.clipped.all()
    np.testing.assert_allclose(res.physical_actions[0, :, 0], 12.0)


def test_reset_without_seed_continues_seeded_stream():
    c = EnclosingConfig()
    a, b = BatchSim(c, 2), BatchSim(c, 2)
    a.reset(seed=3)
    b.reset(seed=3)
    np.testing.assert_array_equal(a.reset(), b.reset())
    first = BatchSim(c, 4)
    first.reset(seed=3)
    np.testing.assert_array_equal(first.state[2:], a.state)  # episodes 2, 3


def test_bad_seed_and_step_before_reset():
    sim = BatchSim(EnclosingConfig(), 1)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(np.zeros((1, 5, 2)))
    for seed in (-1, 1.5, "x", True):
        with pytest.raises(ValueError, match="seed"):
            sim.reset(seed=seed)
    with pytest.raises(ValueError, match="batch_size"):
        BatchSim(EnclosingConfig(), 0)


def test_a_boolean_inside_nested_list_actions_is_refused():
    sim = BatchSim(EnclosingConfig(n_agents=2), 1)
    sim.reset(seed=0)
    before = sim.state.copy()
    with pytest.raises(ValueError, match="boolean"):
        sim.step([[[True, 1.0], [0.5, 0.0]]])
    np.testing.assert_array_equal(sim.state, before)
    assert sim.steps == 0


def test_check_actions_is_the_one_action_check():
    from enclosing_env.core.sim import check_actions

    with pytest.raises(ValueError, match="contains a boolean"):  # numpy would read it as 1.0
        check_actions([[True, 0.5]], (1, 2), axes=("slot",))
    for dtype in (bool, np.complex64, object, "U1", "datetime64[s]"):
        with pytest.raises(ValueError, match=re.escape(f"dtype {np.dtype(dtype)};")):
            check_actions(np.zeros((1, 2), dtype), (1, 2))
    given = np.array([[0.0, 1.0], [np.nan, 7.0], [2, 3]])
    out = check_actions(given, (3, 2), view=(1, 3, 2), ignore=np.array([[False, True, False]]))
    np.testing.assert_array_equal(out, [[[0.0, 1.0], [0.0, 0.0], [2.0, 3.0]]])  # ignored: zero
    assert np.isnan(given[1, 0])  # the input is not modified
    with pytest.raises(ValueError, match="not finite: nan for env 0, robot 1 [(]v[)]"):
        check_actions(given, (3, 2), view=(1, 3, 2))
    with pytest.raises(ValueError, match=r"action for robot_0 has shape \(3,\); expected \(2,\)"):
        check_actions(np.zeros(3), (2,), what="action for robot_0", axes=())


@pytest.mark.parametrize("world", [{}, {"sensor_noise": {"d": 0.01}}])
def test_a_non_finite_action_is_refused_whatever_path_checks_it(world):
    """In the ideal world the fused kernel counts the non-finite actions of a float64 array
    (``core.step.NonFiniteActions``); the error is the full check's, and nothing changes."""
    sim = BatchSim(EnclosingConfig(**world), 3)
    sim.reset(seed=0)
    assert sim.plan.fused == (not world)
    before, now = sim.world, sim.last_obs
    for bad, where in ((np.nan, "env 2, robot 4 [(]omega[)]"), (np.inf, "env 2, robot 4 [(]omega[)]")):
        a = np.ones((3, 5, 2))
        a[2, 4, 1] = bad
        with pytest.raises(ValueError, match=f"not finite: {bad} for {where}"):
            sim.step(a)
        assert sim.world is before and sim.last_obs is now and sim.steps == 0
    sim.step(np.ones((3, 5, 2)))
    assert sim.steps == 1


def test_the_fused_step_counts_the_callers_clipped_robots_as_the_staged_step():
    from enclosing_env.core import step as core_step

    config = EnclosingConfig()
    sim = BatchSim(config, 4)
    sim.reset(seed=2)
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.5, 1.5, (4, 5, 2)) * [config.v_max, config.omega_max]
    pre = rng.random((4, 5)) < 0.5
    fused, r1 = core_step.step(config, sim.world, a, sim.plan, pre)
    staged, r2 = core_step.staged_step(config, sim.world, a, sim.plan, pre)
    np.testing.assert_array_equal(r1.clipped, r2.clipped)
    np.testing.assert_array_equal(fused.clip_count, staged.clip_count)
    again, _ = core_step.step(config, fused, a, sim.plan, pre)
    np.testing.assert_array_equal(again.clip_count, fused.clip_count + r1.clipped)
    assert (again.clip_count == 2).any()
