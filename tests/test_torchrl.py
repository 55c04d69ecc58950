"""The native TorchRL env: specs, per-environment resets, seeding, equality with BatchSim, and a
few MAPPO / IPPO iterations from TorchRL's building blocks (collector + loss)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

from enclosing_env.actions import ActionScaler  # noqa: E402
from enclosing_env.core.sim import BatchSim  # noqa: E402
from enclosing_env.torchrl import EnclosingTorchRLEnv  # noqa: E402


def _reset_mask(B, rows):
    r = torch.zeros(B, 1, dtype=torch.bool)
    r[rows] = True
    return TensorDict({"_reset": r}, batch_size=[B])


@pytest.mark.parametrize("fields", [{}, {"info": False},
                                    {"failures": {"mode": "vanish", "count": 1, "time": (0.5, 1.0)}, "max_time": 2.0},
                                    {"preset": "realistic"}], ids=["default", "noinfo", "failures",
                                                                                  "realistic"])
def test_check_env_specs(fields):
    env = EnclosingTorchRLEnv(batch_size=3, seed=0, **fields)
    check_env_specs(env, seed=None)
    td = env.rollout(5)
    assert td["robots", "observation"].shape == (3, 5, 5, env.obs_dim)
    assert td["next", "robots", "reward"].shape == (3, 5, 5, 1)
    assert td["next", "state"].shape == (3, 5, 15)


def test_trajectory_equals_batchsim_and_seeding():
    B = 4
    env = EnclosingTorchRLEnv(batch_size=B, seed=7)
    sim = BatchSim(env.config, B, split="train")
    obs = sim.reset(seed=7)
    td = env.reset()
    np.testing.assert_array_equal(td["robots", "observation"].numpy(), obs)
    rng = np.random.default_rng(0)
    sc = ActionScaler(env.config)
    for _ in range(5):
        a = rng.uniform(-1.2, 1.2, size=(B, 5, 2)).astype(np.float32)
        td["robots", "action"] = torch.from_numpy(a)
        td = env.step(td)
        phys, pre = sc.to_physical(a.astype(np.float64))
        res = sim.step(phys, pre_clipped=pre)
        np.testing.assert_array_equal(td["next", "robots", "observation"].numpy(), res.obs)
        np.testing.assert_allclose(td["next", "robots", "reward"].numpy()[..., 0], res.reward, rtol=1e-6)
        np.testing.assert_array_equal(td["next", "robots", "info", "clip_count"].numpy(), sim.clip_count)
        np.testing.assert_allclose(td["next", "state"].numpy(), sim.state.reshape(B, 15), rtol=1e-6)
        td = step_mdp(td)
    # set_seed restarts the seeded sequence
    env.set_seed(7)
    np.testing.assert_array_equal(env.reset()["robots", "observation"].numpy(), obs)


def test_partial_reset_splices_only_the_masked_rows():
    B = 4
    env = EnclosingTorchRLEnv(batch_size=B, seed=3, max_time=1.0)
    env.reset()
    for _ in range(3):
        env.rand_step(TensorDict({}, batch_size=[B]))
    before = env.world.robots.copy()
    out = env.reset(_reset_mask(B, [1, 2]))
    after = env.world.robots
    np.testing.assert_array_equal(after[[0, 3]], before[[0, 3]])
    # rows 1, 2 are episodes 4, 5 of the seeded sequence: the starts BatchSim draws for them
    sim = BatchSim(env.config, 2, split="train")
    sim.reset(seed=3, episodes=np.array([4, 5]))
    np.testing.assert_array_equal(after[[1, 2]], sim.state)
    np.testing.assert_array_equal(out["robots", "observation"].numpy()[[1, 2]], sim.last_obs)
    assert env.elapsed.tolist() == [3, 0, 0, 3]
    # row 0 reaches its time limit alone (20 steps of 0.05 s), the reset rows 3 steps later
    for i in range(17):
        td = env.rand_step(TensorDict({}, batch_size=[B]))
        done = td["next", "done"][:, 0].tolist()
        assert done == ([True, False, False, True] if i == 16 else [False] * 4)
        assert td["next", "robots", "truncated"][:, :, 0].all(1).tolist() == done


def test_partial_reset_refused_with_moving_target():
    env = EnclosingTorchRLEnv(batch_size=2, seed=0, target_motion={"kind": "constant", "speed": 0.3})
    env.reset()
    with pytest.raises(NotImplementedError, match="moving target"):
        env.reset(_reset_mask(2, [0]))


def test_failed_robot_is_terminated_and_env_goes_on():
    env = EnclosingTorchRLEnv(batch_size=2, seed=0, max_time=2.0,
                              failures={"mode": "vanish", "count": 1, "time": (0.2, 0.4)})
    td = env.rollout(20, break_when_any_done=False)
    term = td["next", "robots", "terminated"][..., 0]
    assert term[:, -1].sum(-1).tolist() == [1, 1]             # one robot each, sticky
    assert not td["next", "done"][:, -1].any()                   # the environments go on
    assert (td["next", "robots", "mask"] == ~term).all()


@pytest.mark.parametrize("centralised", [True, False], ids=["mappo", "ippo"])
def test_mappo_ippo_building_blocks(centralised):
    from tensordict.nn import TensorDictModule
    from tensordict.nn.distributions import NormalParamExtractor
    from torch import nn
    from torchrl.collectors import SyncDataCollector
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(0)
    env = EnclosingTorchRLEnv(batch_size=8, seed=0, max_time=1.0, info=False)
    n, d = env.n, env.obs_dim
    policy_net = nn.Sequential(MultiAgentMLP(d, 4, n, centralized=False, share_params=True, depth=1, num_cells=32),
                               NormalParamExtractor())
    policy = ProbabilisticActor(
        TensorDictModule(policy_net, in_keys=[("robots", "observation")],
                         out_keys=[("robots", "loc"), ("robots", "scale")]),
        spec=env.full_action_spec["robots", "action"], in_keys=[("robots", "loc"), ("robots", "scale")],
        out_keys=[("robots", "action")], distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True,
        log_prob_key=("robots", "sample_log_prob"))
    if centralised:  # MAPPO: the critic reads the global state, one value per robot
        critic_net = nn.Sequential(nn.Linear(3 * n, 32), nn.Tanh(), nn.Linear(32, n), nn.Unflatten(-1, (n, 1)))
        critic = TensorDictModule(critic_net, in_keys=["state"], out_keys=[("robots", "state_value")])
    else:
        critic = TensorDictModule(MultiAgentMLP(d, 1, n, centralized=False, share_params=True, depth=1, num_cells=32),
                                  in_keys=[("robots", "observation")], out_keys=[("robots", "state_value")])
    collector = SyncDataCollector(env, policy, frames_per_batch=8 * 20, total_frames=8 * 20 * 3)
    loss = ClipPPOLoss(policy, critic, normalize_advantage=False)
    loss.set_keys(reward=("robots", "reward"), action=("robots", "action"), value=("robots", "state_value"),
                  sample_log_prob=("robots", "sample_log_prob"), done=("robots", "done"),
                  terminated=("robots", "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    opt = torch.optim.Adam(loss.parameters(), 3e-4)
    iters = 0
    for batch in collector:
        assert batch.batch_size == (8, 20)
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        out = loss(batch.reshape(-1))
        total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
        assert torch.isfinite(total)
        opt.zero_grad()
        total.backward()
        opt.step()
        iters += 1
    collector.shutdown()
    assert iters == 3


def test_benchmarl_task_matches_the_projects_rl_task():
    pytest.importorskip("benchmarl")
    from enclosing_env.benchmarl import RL_TASK
    from enclosing_env.core.config import EnclosingConfig
    from enclosing_env.training.task import training_config

    assert EnclosingConfig.from_kwargs(**RL_TASK) == training_config()


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_benchmarl_short_run(algorithm, tmp_path):
    pytest.importorskip("benchmarl")
    import json

    from enclosing_env.benchmarl import EnclosingTask, experiment

    task = EnclosingTask.ENCLOSING.get_task({"max_time": 0.5})
    env = task.get_env_fun(4, True, 0, "cpu")()
    assert task.group_map(env) == {"robots": [f"robot_{i}" for i in range(5)]}
    assert task.state_spec(env)["state"].shape == (15,)
    assert task.observation_spec(env)["robots", "observation"].shape == (5, env.obs_dim)
    exp = experiment(algorithm, {"max_time": 0.5, "reward_scale": 0.1}, frames=80, n_envs=4, out=str(tmp_path),
                     evaluation_episodes=2, minibatch_iters=2, minibatch_size=20)
    exp.run()
    assert exp.total_frames == 80 and exp.n_iters_performed == 2
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    data = json.loads(next(run.glob("*.json")).read_text())
    assert "enclosing" in json.dumps(data)
    if algorithm == "mappo":  # the trained actor as a project Policy, on held-out test starts
        from enclosing_env.benchmarl import evaluate_experiment

        summary = evaluate_experiment(exp, episodes=2)
        assert summary["episodes"] == 2 and 0.0 <= summary["success_rate"] <= 1.0


def test_mappos_critic_reads_the_global_state_or_every_robots_observation():
    pytest.importorskip("benchmarl")
    from enclosing_env.benchmarl import RL_TASK, experiment

    keys = {}
    for cs in (True, False):
        exp = experiment("mappo", {**RL_TASK, "critic_state": cs}, frames=12800, n_envs=2, seed=0)
        keys[cs] = list(exp.losses["robots"].critic_network.in_keys)
    assert keys == {True: ["state"], False: [("robots", "observation")]}
    with pytest.raises(ValueError, match="critic_state='no'"):
        experiment("mappo", {**RL_TASK, "critic_state": "no"}, frames=12800, n_envs=2, seed=0)


def test_benchmarl_one_command(tmp_path):
    pytest.importorskip("benchmarl")
    from enclosing_env.benchmarl import main

    main(["--algorithm", "ippo", "--task", "default", "--frames", "40", "--n-envs", "4", "--set", "max_time=0.5",
          "--minibatch-iters", "1", "--minibatch-size", "20", "--algo-set", "lmbda=0.95", "--out", str(tmp_path)])
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert list(run.glob("checkpoints/*.pt"))


@pytest.mark.parametrize("dtype", ["bool", "complex64"])
def test_non_real_action_dtypes_are_refused_and_nothing_is_stepped(dtype):
    import warnings

    env = EnclosingTorchRLEnv({"n_agents": 3}, batch_size=2, seed=0)
    td = env.reset()
    s0 = env.world.robots.copy()
    td["robots", "action"] = torch.ones(2, 3, 2, dtype=getattr(torch, dtype))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not a ComplexWarning: an error
        with pytest.raises(ValueError, match=f"dtype {dtype}"):
            env.step(td)
    assert env.elapsed.tolist() == [0, 0]
    np.testing.assert_array_equal(env.world.robots, s0)


@pytest.mark.parametrize("bad", [[2, 3], [], (), torch.Size([]), [True], [2.0], True, 0, [0], "2"])
def test_batch_size_other_than_B_or_a_one_element_sequence_is_refused(bad):
    with pytest.raises(ValueError, match="batch_size="):
        EnclosingTorchRLEnv({"n_agents": 2}, batch_size=bad)


@pytest.mark.parametrize("good", [3, np.int64(3), [3], (3,), torch.Size([3])])
def test_batch_size_forms(good):
    env = EnclosingTorchRLEnv({"n_agents": 2}, batch_size=good)
    assert env.B == 3 and env.batch_size == torch.Size([3])
