"""The SB3 vector adapter (enclosing_env.vector) and the SuperSuit path."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor  # noqa: E402

import enclosing_env  # noqa: E402
from enclosing_env.core.config import EnclosingConfig  # noqa: E402
from enclosing_env.vector import NO_INFO, EnclosingVecEnv  # noqa: E402

N = 4  # robots per environment in most tests


def _venv(B: int = 3, n: int = N, max_cycles: int = 5, **kw) -> EnclosingVecEnv:
    return EnclosingVecEnv(batch_size=B, n_agents=n, max_cycles=max_cycles, **kw)


def _actions(rng: np.random.Generator, slots: int) -> np.ndarray:
    # slightly beyond [−1, 1] so that clipping is exercised too
    return rng.uniform(-1.1, 1.1, (slots, 2)).astype(np.float32)


# ---------------------------------------------------------------------- the VecEnv contract
def test_spaces_shapes_dtypes_and_reset_step_contract():
    v = _venv(seed=0)
    assert v.num_envs == 3 * N and v.batch_size == 3 and v.n_agents == N
    assert v.action_space.shape == (2,) and v.action_space.dtype == np.float32
    assert (v.action_space.low == -1).all() and (v.action_space.high == 1).all()  # normalised here
    assert v.observation_space.dtype == np.float32 and v.observation_space.shape == (v.obs_dim,)
    obs = v.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (v.num_envs, v.obs_dim) and obs.dtype == np.float32
    assert all(v.observation_space.contains(o) for o in obs)
    assert len(v.reset_infos) == v.num_envs and all(i == {} for i in v.reset_infos)
    rng = np.random.default_rng(0)
    for t in range(v.config.n_steps):
        obs, rew, done, infos = v.step(_actions(rng, v.num_envs))
        assert obs.shape == (v.num_envs, v.obs_dim) and obs.dtype == np.float32
        assert rew.shape == (v.num_envs,) and rew.dtype == np.float32 and np.isfinite(rew).all()
        assert done.shape == (v.num_envs,) and done.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == v.num_envs and all(isinstance(i, dict) for i in infos)
        assert all(v.observation_space.contains(o) for o in obs)
        assert done.all() == (t == v.config.n_steps - 1) and done.any() == done.all()


def test_vec_check_nan_and_evaluate_policy():
    from stable_baselines3.common.evaluation import evaluate_policy

    v = VecCheckNan(_venv(B=2, max_cycles=6, seed=1), raise_exception=True)
    v.reset()
    rng = np.random.default_rng(1)
    for _ in range(13):
        v.step(_actions(rng, v.num_envs))

    class Zero:  # the predict() interface evaluate_policy needs
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 2), np.float32), None

    mean, std = evaluate_policy(Zero(), VecMonitor(_venv(B=2, max_cycles=6, seed=1)), n_eval_episodes=4,
                                warn=False)
    assert np.isfinite(mean) and np.isfinite(std)


def test_terminal_observation_on_every_ended_slot_and_truncation_flagged():
    v = _venv(seed=3)
    v.reset()
    rng = np.random.default_rng(3)
    last = None
    for t in range(v.config.n_steps):
        obs, rew, done, infos = v.step(_actions(rng, v.num_envs))
        if t < v.config.n_steps - 1:
            assert not done.any()
            assert all(i is NO_INFO for i in infos)
            last = obs
    assert done.all()
    for k, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert isinstance(info["is_success"], bool)
        term = info["terminal_observation"]
        assert term.shape == (v.obs_dim,) and term.dtype == np.float32
        assert not np.array_equal(term, last[k])  # the last step's observation, not the one before
    # the returned observations start the next episodes (auto-reset), not the terminal ones
    assert not np.array_equal(obs, np.stack([i["terminal_observation"] for i in infos]))
    assert v.sim.steps == 0 and len(v.reset_infos) == v.num_envs
    # the shared "nothing happened" info refuses writes (they would appear in every slot)
    with pytest.raises(TypeError):
        NO_INFO["x"] = 1
    with pytest.raises(TypeError):
        NO_INFO.update(x=1)
    assert dict(NO_INFO) == {} and NO_INFO.copy() == {}


def test_trajectories_equal_the_parallel_env():
    # B·n = 260 slots: BatchSim takes its large-array paths; the ParallelEnv (B = 1) its small ones.
    B, n, T, seed = 65, N, 4, 11
    v = _venv(B=B, n=n, max_cycles=T, seed=seed)
    obs0 = v.reset()
    rng = np.random.default_rng(5)
    acts = [_actions(rng, v.num_envs) for _ in range(2 * T)]
    steps = []
    for a in acts:
        steps.append(v.step(a))
    for b in (0, 37, B - 1):
        pe = enclosing_env.parallel_env(n_agents=n, max_cycles=T, action_mode="normalized", split="train")
        o, _ = pe.reset(seed=seed)
        for _ in range(b):  # environment b's first episode is the ParallelEnv's episode b
            o, _ = pe.reset()
        sl = slice(b * n, (b + 1) * n)
        np.testing.assert_array_equal(np.stack(list(o.values())), obs0[sl])
        for t, a in enumerate(acts):
            if t == T:  # its second episode is episode B + b
                for _ in range(B):
                    o, _ = pe.reset()
                np.testing.assert_array_equal(np.stack(list(o.values())), steps[T - 1][0][sl])
            o, r, term, trunc, _ = pe.step({ag: a[b * n + i] for i, ag in enumerate(pe.possible_agents)})
            obs, rew, done, infos = steps[t]
            np.testing.assert_array_equal(np.array(list(r.values()), np.float32), rew[sl])
            assert all(trunc.values()) == bool(done[sl].all()) and not any(term.values())
            got = np.stack(list(o.values()))
            if t % T == T - 1:
                np.testing.assert_array_equal(got, np.stack([i["terminal_observation"] for i in infos[sl]]))
            else:
                np.testing.assert_array_equal(got, obs[sl])


def test_seed_is_used_at_the_next_reset_only():
    a, b = _venv(), _venv()
    assert a.seed(7) == list(range(7, 7 + a.num_envs))  # SB3: slot k gets seed + k
    b.seed(7)
    first = a.reset()
    np.testing.assert_array_equal(first, b.reset())
    np.testing.assert_array_equal(first, _venv(seed=7).reset())  # seed= at construction
    assert not np.array_equal(first, a.reset())  # seeds are used once: the stream continues
    assert not np.array_equal(first, _venv(seed=8).reset())
    with pytest.raises(ValueError):
        a.seed(-1)


def test_actions_with_a_boolean_are_refused():
    v = _venv(B=1, n=2)
    v.reset()
    with pytest.raises(ValueError, match="boolean"):
        v.step([[True, 0.0], [0.0, 0.0]])
    assert v.sim.steps == 0


def test_reset_options_initial_state():
    v = _venv(B=2, n=3)
    start = np.array([[3.0, 0.0, -np.pi / 2], [0.0, 3.0, 0.0], [-3.0, 0.0, np.pi / 2]])
    v.set_options({"initial_state": start})
    v.reset()
    np.testing.assert_array_equal(v.sim.state, np.broadcast_to(start, (2, 3, 3)))
    v.reset()  # options are used once
    assert not np.array_equal(v.sim.state, np.broadcast_to(start, (2, 3, 3)))
    v.set_options({"nope": 1})
    with pytest.warns(UserWarning, match=r"ignoring unknown reset option\(s\) \['nope'\]"):  # as parallel_env
        v.reset()
    v.set_options([{"initial_state": start}] + [{}] * (v.num_envs - 1))
    with pytest.raises(ValueError, match="same for every slot"):
        v.reset()


def test_get_set_attr_env_method_and_wrappers():
    v = _venv(B=2)
    v.reset()
    assert v.get_attr("render_mode") == [None] * v.num_envs
    assert v.get_attr("B", indices=[0, 5]) == [2, 2] and v.get_attr("n", indices=3) == [N]
    assert v.has_attr("config") and not v.has_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        v.get_attr("no_such_attribute")
    v.set_attr("tag", "x")
    assert v.get_attr("tag") == ["x"] * v.num_envs and v.sim.tag == "x"
    with pytest.raises(ValueError, match="share one BatchSim"):
        v.set_attr("tag", "y", indices=[0])
    out = v.env_method("check_actions", np.zeros((2, N, 2)), indices=[1, 2])
    assert len(out) == 2 and out[0] is out[1]
    assert v.env_is_wrapped(VecMonitor) == [False] * v.num_envs
    with pytest.raises(IndexError):
        v.get_attr("B", indices=[v.num_envs])


def test_constructor_options():
    v = EnclosingVecEnv(num_envs=2, n_agents=3)
    assert v.batch_size == 2 and v.num_envs == 6 and v.config.action_mode == "normalized"
    phys = EnclosingVecEnv(EnclosingConfig(n_agents=3), batch_size=2)  # a full config is kept as is
    assert phys.config.action_mode == "physical" and phys.action_space.high[0] == phys.config.v_max
    assert EnclosingVecEnv({"n_agents": 2}, 1).config.action_mode == "normalized"
    assert EnclosingVecEnv(preset="paper", batch_size=1).config.dt == 0.01
    with pytest.raises(ValueError, match="not both"):
        EnclosingVecEnv(batch_size=2, num_envs=2)
    with pytest.raises(ValueError):
        EnclosingVecEnv(batch_size=0)
    with pytest.raises(ValueError):
        EnclosingVecEnv(no_such_field=1)
    with pytest.raises(ValueError, match="render_mode"):
        EnclosingVecEnv(render_mode="ascii")


def test_bad_actions_and_step_before_reset():
    v = _venv(B=2)
    with pytest.raises(RuntimeError, match="reset"):
        v.step(np.zeros((v.num_envs, 2), np.float32))
    v.reset()
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((v.num_envs + 1, 2), np.float32))
    a = np.zeros((v.num_envs, 2), np.float32)
    a[N + 1, 1] = np.nan  # environment 1, robot 1
    with pytest.raises(ValueError, match="env 1, robot 1"):
        v.step(a)


def test_render():
    v = _venv(B=2)
    v.reset()
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert v.render() is None
    pytest.importorskip("matplotlib")
    try:
        from enclosing_env.render.viewer import Viewer  # noqa: F401
    except ImportError:
        pytest.skip("the viewer is not available")
    r = _venv(B=2, render_mode="rgb_array")
    r.reset()
    img = r.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    with pytest.warns(UserWarning):
        assert r.render(mode="human") is None
    r.close()


# ---------------------------------------------------------------------- VecMonitor statistics
def test_vec_monitor_counts_robot_episodes_of_environment_length():
    B, n, T = 2, 3, 4
    v = VecMonitor(_venv(B=B, n=n, max_cycles=T, seed=2))
    v.reset()
    rng = np.random.default_rng(2)
    ret = np.zeros(B * n, np.float32)
    records = []
    for _ in range(2 * T):
        _, rew, done, infos = v.step(_actions(rng, B * n))
        ret += rew
        if done.any():
            assert done.all()
            records.append(([i["episode"]["r"] for i in infos], [i["episode"]["l"] for i in infos], ret.copy()))
            ret[:] = 0
    assert v.episode_count == 2 * B * n  # one record per slot: environment episodes = count / n
    for r, ell, expect in records:
        assert ell == [T] * (B * n)  # length in environment steps
        np.testing.assert_allclose(r, expect, rtol=1e-6)  # each robot's own return


# ---------------------------------------------------------------------- learners
@pytest.fixture(autouse=False)
def one_thread():
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_ppo_runs_through_the_adapter(one_thread):
    from stable_baselines3 import PPO

    v = VecMonitor(_venv(B=4, max_cycles=20, seed=0))
    model = PPO("MlpPolicy", v, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=400)
    assert model.num_timesteps >= 400 and len(model.ep_info_buffer) > 0
    assert len(model.ep_success_buffer) > 0  # is_success reached SB3


def test_sac_runs_through_the_adapter(one_thread):
    from stable_baselines3 import SAC

    v = _venv(B=2, max_cycles=20, seed=0)
    model = SAC("MlpPolicy", v, learning_starts=64, buffer_size=2000, batch_size=32, train_freq=1,
                gradient_steps=1, seed=0, device="cpu", policy_kwargs={"net_arch": [32, 32]})
    model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300
    # time-limit ends are stored as timeouts, not as terminal transitions
    rb = model.replay_buffer
    filled = rb.buffer_size if rb.full else rb.pos
    assert rb.timeouts[:filled].any() and not (rb.dones[:filled] * (1 - rb.timeouts[:filled])).any()


# ---------------------------------------------------------------------- the SuperSuit path
def _supersuit_venv(B: int = 2, n: int = 3, max_cycles: int = 8):
    ss = pytest.importorskip("supersuit")
    par = enclosing_env.parallel_env(n_agents=n, max_cycles=max_cycles, action_mode="normalized", split="train")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vec = ss.pettingzoo_env_to_vec_env_v1(par)
        return ss.concat_vec_envs_v1(vec, B, num_cpus=0, base_class="stable_baselines3"), ss


def test_ppo_trains_through_supersuit(one_thread):
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    venv, _ = _supersuit_venv()
    set_random_seed(0)  # PPO(seed=…) would call venv.seed(), missing in SuperSuit 3.11 (below)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SuperSuit's wrapper lacks render_mode: SB3 warns
        model = PPO("MlpPolicy", VecMonitor(venv), n_steps=32, batch_size=48, n_epochs=1, device="cpu")
        model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300


def test_supersuit_known_problems():
    """What the README says about SuperSuit 3.11 (re-check these when SuperSuit changes)."""
    venv, ss = _supersuit_venv(max_cycles=3)
    if not ss.__version__.startswith("3.11"):
        pytest.skip(f"documents SuperSuit 3.11, found {ss.__version__}")
    with pytest.raises(AttributeError):
        venv.seed(0)  # seeding raises AttributeError (ConcatVecEnv has no seed())
    venv.reset()
    for _ in range(3):
        _, _, done, infos = venv.step(np.zeros((venv.num_envs, 2), np.float32))
    assert done.all()
    # a time limit reaches SB3 as a true end: no TimeLimit.truncated, so no value bootstrap
    assert all("TimeLimit.truncated" not in i for i in infos)
    # and the last step's infos are overwritten by the next episode's reset infos
    assert all(i["team"]["time"] == 0.0 for i in infos)


# ---------------------------------------------------------------------- failures, dead slots, seeding
LAST_STEP_FAILURE = {"n_agents": 3, "max_time": 3.0,  # dt 0.05: the last control step is (2.95, 3.0]
                     "failures": {"mode": "vanish", "count": 1, "time": 2.985, "robots": (1,)}}


def test_a_failure_during_the_last_step_is_a_termination_as_in_the_gymnasium_adapter():
    from enclosing_env.gym_vector import EnclosingVectorEnv

    v = EnclosingVecEnv(LAST_STEP_FAILURE, batch_size=2, seed=0)
    g = EnclosingVectorEnv(LAST_STEP_FAILURE, batch_size=2)
    v.reset()
    g.reset(seed=0)
    zeros = np.zeros((v.num_envs, 2), np.float32)
    for _ in range(v.config.n_steps):
        _, _, dones, infos = v.step(zeros)
        _, _, term, trunc, ginfo = g.step(zeros)
    assert dones.all() and v.sim.steps == 0  # the time limit: every slot ended, the batch was reset
    failed = np.array([i.get("failed", False) for i in infos])
    np.testing.assert_array_equal(failed, [False, True, False] * 2)  # robot 1 of each environment
    for info, f in zip(infos, failed):
        assert info["TimeLimit.truncated"] is (not f)  # the failed robot: nothing to bootstrap
    np.testing.assert_array_equal(term, failed)  # the two adapters agree, slot by slot
    np.testing.assert_array_equal(trunc, ~failed)
    np.testing.assert_array_equal(ginfo["failed"], failed)


def test_a_dead_slots_action_is_ignored_whatever_it_holds():
    cfg = {"n_agents": 3, "max_time": 3.0, "failures": {"mode": "vanish", "count": 1, "time": 0.5, "robots": (1,)}}
    a, b = EnclosingVecEnv(cfg, batch_size=2, seed=0), EnclosingVecEnv(cfg, batch_size=2, seed=0)
    a.reset(), b.reset()
    zeros = np.zeros((a.num_envs, 2), np.float32)
    while not (~a.sim.alive).any():
        a.step(zeros), b.step(zeros)
    dead = ~a.sim.alive.reshape(-1)
    assert dead.tolist() == [False, True, False] * 2
    junk = zeros.astype(np.float64)
    junk[dead] = [[np.nan, np.inf], [-np.inf, 5.0]]
    given = junk.copy()
    got, ref = a.step(junk), b.step(zeros)
    np.testing.assert_array_equal(junk, given)  # the caller's array is not written to
    for x, y in zip(got[:3], ref[:3]):  # obs, rewards, dones: as if the dead slots held zeros
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.sim.state, b.sim.state)
    assert a.sim.clip_count.tolist() == b.sim.clip_count.tolist()  # 5.0, outside [−1, 1], is not clipped: not applied
    live = zeros.copy()
    live[0] = np.nan  # a live slot's NaN is still refused, before anything is stepped
    steps = a.sim.steps
    with pytest.raises(ValueError, match="env 0, robot 0"):
        a.step(live)
    assert a.sim.steps == steps


@pytest.mark.parametrize("bad, dtype", [(np.ones((6, 2), np.complex64), "complex64"),
                                        (np.ones((6, 2), bool), "bool"),
                                        (np.full((6, 2), "1"), "<U1"),
                                        (np.full((6, 2), 1.0, object), "object")])
def test_non_real_action_dtypes_are_refused_naming_the_dtype(bad, dtype):
    v = EnclosingVecEnv({"n_agents": 3}, batch_size=2, seed=0)
    v.reset()
    s0 = v.sim.state.copy()
    with pytest.raises(ValueError, match=f"dtype {dtype}"):
        v.step(bad)
    assert v.sim.steps == 0
    np.testing.assert_array_equal(v.sim.state, s0)


def test_environment_bs_kth_episode_is_episode_kB_plus_b_of_the_same_split():
    # the mapping docs/world_models.md states: episode k·B + b of seed s *in the adapter's split*
    # ("train"), i.e. of parallel_env(split="train"); the default ParallelEnv ("test") differs
    B, n, seed = 3, 2, 5
    v = EnclosingVecEnv({"n_agents": n, "max_cycles": 1}, batch_size=B, seed=seed)
    v.reset()
    starts = [v.sim.state.copy()]
    for _ in range(2):  # each step ends the episodes (max_cycles=1) and auto-resets the batch
        v.step(np.zeros((v.num_envs, 2), np.float32))
        starts.append(v.sim.state.copy())
    train = enclosing_env.parallel_env(n_agents=n, split="train")
    test = enclosing_env.parallel_env(n_agents=n)
    for j in range(3 * B):  # ParallelEnv episode j = k·B + b
        train.reset(seed=seed if j == 0 else None)
        test.reset(seed=seed if j == 0 else None)
        k, b = divmod(j, B)
        np.testing.assert_array_equal(train.state(), starts[k][b])
        assert not np.array_equal(test.state(), starts[k][b])
