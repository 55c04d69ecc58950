"""The Gymnasium VectorEnv: registration (vector_entry_point), spaces, NEXT_STEP autoreset, vector
info conventions, seeding, failures, and Gymnasium's own vector wrappers on top.

Gymnasium ships no checker for vector environments (``check_env`` takes a ``gym.Env``); the
tests apply its checks' substance per slot (``passive_env_checker.check_obs``, seed determinism
with ``data_equivalence``) and run its vector wrappers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.utils.passive_env_checker import check_obs
from gymnasium.vector import AutoresetMode

import enclosing_env
from enclosing_env.actions import ActionScaler
from enclosing_env.core.sim import BatchSim
from enclosing_env.gym_vector import EnclosingVectorEnv

ID = enclosing_env.ENV_ID


def test_make_vec_through_the_vector_entry_point():
    envs = gym.make_vec(ID, num_envs=15, max_time=1.0)
    assert isinstance(envs, EnclosingVectorEnv)
    assert envs.num_envs == 15 and envs.batch_size == 3
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.single_action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert envs.observation_space.shape == (15, envs.obs_dim)
    obs, info = envs.reset(seed=0)
    assert info == {} and obs.dtype == np.float32 and envs.observation_space.contains(obs)
    for row in obs:
        check_obs(row, envs.single_observation_space, "reset")
    out = envs.step(envs.action_space.sample())
    assert [x.dtype for x in out[:4]] == [np.float32, np.float32, np.bool_, np.bool_]
    for row in out[0]:
        check_obs(row, envs.single_observation_space, "step")
    with pytest.raises(ValueError, match="multiple of n_agents"):
        gym.make_vec(ID, num_envs=7)


def test_seed_determinism_and_equality_with_batchsim():
    a, b = EnclosingVectorEnv(batch_size=2, max_time=1.0), EnclosingVectorEnv(batch_size=2, max_time=1.0)
    oa, ob = a.reset(seed=5)[0], b.reset(seed=5)[0]
    assert data_equivalence(oa, ob, exact=True)
    sim = BatchSim(a.config, 2, split="train")
    np.testing.assert_array_equal(oa, sim.reset(seed=5).reshape(10, -1))
    rng = np.random.default_rng(1)
    sc = ActionScaler(a.config)
    for _ in range(4):
        act = rng.uniform(-1, 1, (10, 2)).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        assert all(data_equivalence(x, y, exact=True) for x, y in zip(ra, rb))
        res = sim.step(sc.to_physical(act.reshape(2, 5, 2).astype(np.float64))[0])
        np.testing.assert_array_equal(ra[0], res.obs.reshape(10, -1))
        np.testing.assert_allclose(ra[1], res.reward.reshape(10), rtol=1e-6)


def test_time_limit_then_next_step_autoreset():
    envs = EnclosingVectorEnv(batch_size=2, max_time=1.0)  # 20 steps of 0.05 s
    envs.reset(seed=0)
    sim = BatchSim(envs.config, 2, split="train")
    sim.reset(seed=0)
    zero = np.zeros((10, 2), np.float32)
    for _ in range(19):
        _, _, term, trunc, info = envs.step(zero)
        assert not term.any() and not trunc.any() and info == {}
    obs, _, term, trunc, info = envs.step(zero)
    assert trunc.all() and not term.any()
    assert set(info) == {"is_success", "_is_success"} and info["_is_success"].all()
    assert info["is_success"].shape == (10,) and info["is_success"].dtype == np.bool_
    obs, rew, term, trunc, info = envs.step(np.full((10, 2), np.nan))  # ignored: an autoreset step
    assert not rew.any() and not term.any() and not trunc.any() and info == {}
    np.testing.assert_array_equal(obs, sim.reset().reshape(10, -1))  # the next episodes of the seed
    envs.step(zero)


def test_failure_terminates_a_slot_then_it_is_dead_until_the_time_limit():
    envs = EnclosingVectorEnv(batch_size=2, max_time=1.0, failures={"mode": "vanish", "count": 1, "time": (0.2, 0.3)})
    envs.reset(seed=0)
    seen = np.zeros(10, bool)
    for t in range(20):
        obs, rew, term, trunc, info = envs.step(np.zeros((10, 2), np.float32))
        if term.any():
            assert info["_failed"].tolist() == term.tolist() and info["failed"][term].all()
            assert not (seen & term).any()
            seen |= term
        if t < 19:
            assert not trunc.any()
        dead = seen & ~term
        assert not rew[dead].any() and not obs[dead].any()
    assert seen.reshape(2, 5).sum(1).tolist() == [1, 1]
    assert trunc.sum() == 10 - term.sum()


def test_gymnasium_vector_wrappers_run_on_it():
    from gymnasium.wrappers.vector import (
        ClipAction,
        DictInfoToList,
        NormalizeObservation,
        NormalizeReward,
        RecordEpisodeStatistics,
    )

    envs = DictInfoToList(RecordEpisodeStatistics(NormalizeReward(NormalizeObservation(ClipAction(
        gym.make_vec(ID, num_envs=10, max_time=0.5))))))
    envs.reset(seed=0)
    envs.action_space.seed(0)
    ended = 0
    for _ in range(12):
        _, _, term, trunc, infos = envs.step(envs.action_space.sample())
        assert isinstance(infos, list) and len(infos) == 10
        ended += int((term | trunc).sum())
        if trunc.all():
            assert all("episode" in i and i["episode"]["l"] == 10 for i in infos)
    assert ended == 10


def test_global_state_is_exposed_by_every_adapter():
    """Centralised critics: the PettingZoo ``state()`` in each adapter (TorchRL's in test_torchrl)."""
    pz = enclosing_env.parallel_env(split="train")
    pz.reset(seed=4)
    s = pz.state()
    assert s.shape == (5, 3) and pz.state_space.contains(s)
    venv = EnclosingVectorEnv(batch_size=2)
    venv.reset(seed=4)
    np.testing.assert_array_equal(venv.state()[0], s)
    pytest.importorskip("stable_baselines3")
    from enclosing_env.vector import EnclosingVecEnv

    sb3 = EnclosingVecEnv(batch_size=2, seed=4)
    sb3.reset()
    np.testing.assert_array_equal(sb3.state()[0], s)
    assert sb3.state_space == pz.state_space


def test_rllib_global_state_option():
    pytest.importorskip("ray.rllib")
    from enclosing_env.rllib import EnclosingMultiAgentEnv

    env = EnclosingMultiAgentEnv({"max_time": 1.0}, global_state=True)
    obs, _ = env.reset(seed=2)
    for a, o in obs.items():
        assert env.observation_spaces[a].contains(o)
        np.testing.assert_array_equal(o["state"], env.par_env.state().reshape(-1).astype(np.float32))
    obs, *_ = env.step({a: env.action_spaces[a].sample() for a in env.agents})
    assert all(env.observation_spaces[a].contains(o) for a, o in obs.items())
    plain, _ = EnclosingMultiAgentEnv({"max_time": 1.0}).reset(seed=2)
    np.testing.assert_array_equal(plain["robot_0"], obs_reset := env.reset(seed=2)[0]["robot_0"]["obs"])
    assert obs_reset.dtype == np.float32


@pytest.mark.parametrize("bad, match", [([[True, 0.5]] * 6, "contains a boolean"),
                                        (np.ones((6, 2), bool), "dtype bool"),
                                        (np.ones((6, 2), np.complex64), "dtype complex64"),
                                        ([["0", "0"]] * 6, "dtype <U1"),
                                        ([[None, 0.0]] * 6, "dtype object")])
def test_non_real_actions_are_refused_and_nothing_is_stepped(bad, match):
    envs = EnclosingVectorEnv(batch_size=2, n_agents=3)
    envs.reset(seed=0)
    s0 = envs.sim.state.copy()
    with pytest.raises(ValueError, match=match):  # numpy alone would read [True, 0.5] as (1.0, 0.5)
        envs.step(bad)
    assert envs.sim.steps == 0
    np.testing.assert_array_equal(envs.sim.state, s0)


def test_a_dead_slots_action_is_ignored():
    cfg = {"n_agents": 3, "max_time": 2.0, "failures": {"mode": "vanish", "count": 1, "time": 0.5, "robots": (2,)}}
    a, b = EnclosingVectorEnv(cfg, batch_size=1), EnclosingVectorEnv(cfg, batch_size=1)
    a.reset(seed=0), b.reset(seed=0)
    zeros = np.zeros((3, 2))
    while a.sim.alive.all():
        a.step(zeros), b.step(zeros)
    junk = zeros.copy()
    junk[2] = np.nan
    for x, y in zip(a.step(junk)[:4], b.step(zeros)[:4]):
        np.testing.assert_array_equal(x, y)
