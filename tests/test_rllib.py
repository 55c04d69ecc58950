"""The Ray RLlib adapter and training script (skipped without the ``rllib`` extra).

One local Ray (2 CPUs, no dashboard) serves the module; the end-to-end test trains one tiny PPO
iteration on 2 EnvRunner processes and evaluates the checkpoint with ``evaluation.evaluate``.
"""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")
torch = pytest.importorskip("torch")

import enclosing_env  # noqa: E402
from enclosing_env.core.config import EnclosingConfig, RewardWeights  # noqa: E402
from enclosing_env.rllib import (  # noqa: E402
    SHARED_POLICY,
    EnclosingMultiAgentEnv,
    RLlibPolicy,
    env_creator,
    multi_agent_kwargs,
    per_robot_mapping,
    register,
    shared_mapping,
    worker_seed,
)

CONFIG = EnclosingConfig(n_agents=4, dt=0.1, max_time=2.0, obs_mode="rl", action_mode="normalized",
                         action_scale=(3.0, 5.0), reward_weights=RewardWeights.rl())


@pytest.fixture(scope="module")
def local_ray():
    if ray.is_initialized():  # someone else's Ray: use it, leave it running
        yield
        return
    # address="local": a new Ray of our own, even if a `ray start` cluster or RAY_ADDRESS exists
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield
    finally:
        ray.shutdown()


def _rollout(env, seed: int, steps: int):
    """obs/rewards/truncations of ``steps`` steps with fixed pseudo-random actions."""
    rng = np.random.default_rng(7)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents}
        obs, rew, _, trunc, _ = env.step(act)
        out.append((obs, rew, {a: trunc[a] for a in env.possible_agents}))
    return out


def _assert_same(a, b) -> None:
    assert a[0].keys() == b[0].keys()
    for k in a[0]:
        np.testing.assert_array_equal(a[0][k], b[0][k])
    for (oa, ra, ta), (ob, rb, tb) in zip(a[1:], b[1:]):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        assert ra == rb and ta == tb


def test_registered_creator_equals_parallel_env(local_ray):
    from ray.tune.registry import ENV_CREATOR, _global_registry

    register("enclosing_test")
    creator = _global_registry.get(ENV_CREATOR, "enclosing_test")  # the lookup EnvRunner.make_env does
    cfg = CONFIG.to_dict()
    env = creator(cfg)
    assert isinstance(env, EnclosingMultiAgentEnv)
    pz = enclosing_env.parallel_env(**cfg)
    assert env.possible_agents == pz.possible_agents == [f"robot_{i}" for i in range(4)]
    assert env.observation_spaces == {a: pz.observation_space(a) for a in pz.possible_agents}
    assert env.action_spaces == {a: pz.action_space(a) for a in pz.possible_agents}
    _assert_same(_rollout(env, 3, 8), _rollout(pz, 3, 8))
    from enclosing_env.rllib import DEFAULT_ENV_NAME

    assert DEFAULT_ENV_NAME == enclosing_env.ENV_ID  # one name of the environment everywhere


def test_truncation_reaches_rllib_as_truncation():
    env = EnclosingMultiAgentEnv(CONFIG.replace(max_cycles=3))
    env.reset(seed=0)
    act = {a: np.zeros(2, np.float32) for a in env.possible_agents}
    for step in range(1, 4):
        obs, rew, term, trunc, infos = env.step(act)
        assert set(term) == set(trunc) == {*env.possible_agents, "__all__"}
        assert not any(term.values())  # never a termination: the value is bootstrapped
        assert all(trunc[a] == (step == 3) for a in env.possible_agents)
        assert trunc["__all__"] == (step == 3)
        assert set(obs) == set(rew) == set(infos) == set(env.possible_agents)
        assert env.agents == env.possible_agents  # no robot leaves mid-episode
    lean = EnclosingMultiAgentEnv(CONFIG, infos=False)
    assert lean.reset(seed=0)[1] == {} and lean.step(act)[4] == {}


def test_noop_step_after_truncation_is_not_a_termination():
    env = EnclosingMultiAgentEnv(CONFIG.replace(max_cycles=1))
    env.reset(seed=0)
    env.step({a: np.zeros(2, np.float32) for a in env.possible_agents})
    obs, rew, term, trunc, infos = env.step({})  # RLlib may step an episode that has ended
    assert term == {"__all__": False} and trunc == {"__all__": True}
    assert obs == rew == infos == {}


def test_creator_pickles_and_builds_the_same_env():
    import cloudpickle
    from ray.rllib.env.env_context import EnvContext

    creator = env_creator(infos=False)
    cfg = CONFIG.to_dict()
    for dumps, loads in ((pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)):
        clone = loads(dumps(creator))
        _assert_same(_rollout(clone(cfg), 5, 4), _rollout(creator(cfg), 5, 4))
    # Built by RLlib (an EnvContext), each EnvRunner gets its own start stream.
    starts = [creator(EnvContext(cfg, worker_index=w)).reset(seed=11)[0]["robot_0"] for w in (1, 2)]
    plain = creator(cfg).reset(seed=11)[0]["robot_0"]
    assert not np.array_equal(starts[0], starts[1]) and not np.array_equal(starts[0], plain)
    assert worker_seed(11, 1) == worker_seed(11, 1) != worker_seed(12, 0)


class _StubModule:
    """An RLModule stand-in whose action distribution has mean ``loc`` (per row)."""

    def __init__(self, loc) -> None:
        self.loc = torch.tensor(loc, dtype=torch.float32)

    def eval(self) -> None:
        pass

    def forward_inference(self, batch):
        n = batch["obs"].shape[0]
        loc = self.loc.expand(n, 2)
        return {"action_dist_inputs": torch.cat([loc, torch.full((n, 2), -1.0)], dim=-1)}

    def get_inference_action_dist_cls(self):
        from ray.rllib.core.distribution.torch.torch_distribution import TorchDiagGaussian

        return TorchDiagGaussian


def test_rllib_policy_returns_physical_units():
    obs = np.zeros((6, 4, 23), np.float32)
    # normalized actions: RLlib unsquashes into [-1, 1] (clip), the sim scales by action_scale.
    a = RLlibPolicy(_StubModule([0.5, -2.0]), CONFIG).act(obs)
    assert a.shape == (6, 4, 2)
    np.testing.assert_allclose(a, np.broadcast_to([1.5, -5.0], a.shape))
    # physical actions: unsquash maps [-1, 1] onto [-v̄, v̄] × [-ω̄, ω̄].
    phys = CONFIG.replace(action_mode="physical", action_scale=None)
    np.testing.assert_allclose(RLlibPolicy(_StubModule([0.5, -2.0]), phys).act(obs[0, 0]), [6.0, -50.0])
    # without normalize_actions/clip_actions the raw mean goes to the env (which saturates).
    np.testing.assert_allclose(RLlibPolicy(_StubModule([0.5, 0.1]), phys, normalize_actions=False).act(obs[0]),
                               np.broadcast_to([0.5, 0.1], (4, 2)))


def test_per_robot_policies_option():
    kw = multi_agent_kwargs(CONFIG, per_robot=True)
    assert kw["policies"] == {f"robot_{i}" for i in range(4)} and kw["policy_mapping_fn"] is per_robot_mapping
    assert per_robot_mapping("robot_2", None) == "robot_2" and shared_mapping("robot_2", None) == SHARED_POLICY
    assert multi_agent_kwargs(CONFIG)["policies"] == {SHARED_POLICY}
    pol = RLlibPolicy([_StubModule([k / 10, 0.0]) for k in range(4)], CONFIG)
    a = pol.act(np.zeros((3, 4, 23), np.float32))
    np.testing.assert_allclose(a[..., 0], np.broadcast_to([0.0, 0.3, 0.6, 0.9], (3, 4)), rtol=1e-6)
    with pytest.raises(ValueError, match="per-robot"):
        pol.act(np.zeros((3, 23), np.float32))


@pytest.mark.slow
def test_train_on_two_env_runners_and_evaluate(local_ray, tmp_path, monkeypatch):
    from enclosing_env.cli import main
    from enclosing_env.evaluation import METRIC_COLUMNS
    from enclosing_env.reporting import read_episodes_csv as read_csv

    monkeypatch.chdir(tmp_path)
    out = Path("run")  # relative, as in the README: RLlib's checkpoint loader needs an absolute path
    rc = main(["train", "--backend", "rllib",
               "--num-env-runners", "2", "--iterations", "1", "--timesteps", "100000", "--n-agents", "3",
               "--max-time", "3", "--train-batch", "180", "--eval-episodes", "4", "--eval-max-time", "3",
               "--eval-freq", "0", "--quiet", "--out", str(out)])
    assert rc == 0
    run = json.loads((out / "run.json").read_text())
    assert run["iterations"] == 1 and run["agent_steps"] >= 180
    pids = {r["pid"] for r in run["env_runners"]}
    assert len(pids) == 2 and os.getpid() not in pids  # two separate sampling processes
    summary = json.loads((out / "evaluation" / "summary.json").read_text())
    assert summary["summary"]["episodes"] == 4 and summary["policy"] == "rllib-ppo"
    assert summary["config"]["action_mode"] == "physical"  # a Policy returns physical (v, ω)
    episodes = read_csv(out / "evaluation" / "episodes.csv")
    assert set(METRIC_COLUMNS) <= set(episodes) and len(episodes["episode"]) == 4
    assert (out / "summary.csv").read_text().startswith("policy,")
    # The checkpoint reloads without the algorithm, into the same actions.
    cfg = EnclosingConfig.from_dict(json.loads((out / "config.json").read_text())["env"])
    pol = RLlibPolicy.from_checkpoint(out / "checkpoint", cfg)
    a = pol.act(np.zeros((2, 3, cfg_obs_dim(cfg)), np.float32))
    assert a.shape == (2, 3, 2) and np.all(np.abs(a) <= np.array([3.0, 5.0]) + 1e-9)


def cfg_obs_dim(cfg: EnclosingConfig) -> int:
    return enclosing_env.parallel_env(config=cfg).observation_space("robot_0").shape[0]


def test_per_robot_policies_train_and_act(local_ray):
    from enclosing_env.evaluation import evaluate
    from enclosing_env.rllib import module_ids, ppo_config

    register("enclosing_test")
    cfg = CONFIG.replace(n_agents=2, max_time=1.0)
    algo = ppo_config(cfg, env_name="enclosing_test", per_robot=True, num_env_runners=0, hidden=(8,),
                      train_batch_size_per_learner=20, minibatch_size=10, num_epochs=1).build_algo()
    try:
        result = algo.train()
        trained = set(result["learners"]) - {"__all_modules__"}
        assert trained == {"robot_0", "robot_1"}  # one module per robot, each updated
        pol = RLlibPolicy.from_algorithm(algo, module_ids=module_ids(cfg, per_robot=True))
    finally:
        algo.stop()
    assert len(pol.modules) == 2 and pol.config == cfg
    ev = evaluate(pol, cfg.replace(action_mode="physical", action_scale=None), 2, seed=0, batch_size=2)
    assert len(ev) == 2
