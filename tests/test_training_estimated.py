"""Training behind the onboard estimator: the VecEnv wrapper and the train option."""

import copy
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from enclosing_env.cli import main  # noqa: E402
from enclosing_env.policies.onboard import Estimator, EstimatorParams  # noqa: E402
from enclosing_env.training.estimated import EstimatedVecEnv  # noqa: E402
from enclosing_env.training.mixture import MixtureVecEnv  # noqa: E402
from enclosing_env.training.sb3 import load_controller  # noqa: E402
from enclosing_env.training.task import training_config  # noqa: E402
from enclosing_env.vector import EnclosingVecEnv  # noqa: E402

CFG = training_config(max_time=2.0, n_agents=3, obs_extras=("rates", "age"))


class Replay:
    """A controller that returns given normalised actions, physical, and keeps what it saw."""

    def __init__(self, actions, scale):
        self.actions, self.scale, self.seen = actions, scale, []

    def act(self, obs):
        self.seen.append(np.array(obs, np.float32))
        return self.actions[len(self.seen) - 1] * self.scale


def test_the_learner_sees_what_the_estimator_shows_at_evaluation():
    cfg = CFG.replace(sensor_noise={"d": 0.03, "alpha": 0.03, "psi": 0.03},
                      target_motion={"kind": "constant", "speed": 0.3})
    rng = np.random.default_rng(0)
    steps, n_envs = cfg.n_steps, 2  # one episode: evaluate() resets the estimator between episodes
    acts = rng.uniform(-1, 1, size=(steps, n_envs * cfg.n_agents, 2))
    wrapped = EstimatedVecEnv(EnclosingVecEnv(cfg, num_envs=n_envs, seed=4), cfg)
    learner = [wrapped.reset()]
    for k in range(steps - 1):
        wrapped.step_async(acts[k])
        learner.append(wrapped.step_wait()[0])
    # the same environment stepped by Estimator.act around a controller replaying those actions
    scale = np.array(cfg.action_scale)
    plain = EnclosingVecEnv(cfg, num_envs=n_envs, seed=4)
    est = Estimator(Replay(acts, scale), cfg)
    est.bound = scale  # the normalised action box is the applied saturation here
    obs = plain.reset()
    for _ in range(steps - 1):
        plain.step_async(est.act(obs) / scale)
        obs = plain.step_wait()[0]
    est.act(obs)
    for k in range(steps):
        np.testing.assert_array_equal(learner[k], est.inner.seen[k])


def test_an_ended_episode_restarts_its_estimates_and_its_terminal_observation_is_filtered():
    cfg = CFG.replace(sensor_noise={"d": 0.05, "alpha": 0.05, "psi": 0.05})
    venv = EstimatedVecEnv(MixtureVecEnv(cfg, ["ideal", "noisy_strong"], num_envs=2, seed=1), cfg)
    venv.reset()
    est = venv.get_estimator()
    for _ in range(cfg.n_steps - 1):
        venv.step_async(np.zeros((venv.num_envs, 2)))
        _, _, dones, _ = venv.step_wait()
        assert not dones.any()
    before = est.target.x.copy()
    venv.step_async(np.zeros((venv.num_envs, 2)))
    obs, _, dones, infos = venv.step_wait()
    assert dones.all()
    # every slot restarted from its new reading: the target estimate is that reading's point
    assert not np.allclose(est.target.x[:, :2], before[:, :2])
    np.testing.assert_array_equal(est.odometry.pose, 0.0)
    lay = est._layout
    raw_d = venv.venv.envs[1].sim.observed.d.ravel()
    np.testing.assert_allclose(obs[cfg.n_agents:, lay["d_target"]], raw_d, rtol=1e-6)
    for k in range(venv.num_envs):
        assert infos[k]["terminal_observation"].dtype == np.float32
        assert infos[k]["terminal_observation"].shape == (lay.dim,)


def test_estimator_params_errors():
    assert EstimatorParams.of({}) == EstimatorParams()
    assert EstimatorParams.of({"accel": 0.5}).accel == 0.5
    with pytest.raises(ValueError, match="bogus"):
        EstimatorParams.of({"bogus": 1})
    with pytest.raises(ValueError, match="object"):
        EstimatorParams.of([1])


def test_train_behind_the_estimator_records_it(tmp_path):
    out = tmp_path / "run"
    rc = main(["train", "--conditions", "ideal,noisy_strong", "--estimator", '{"accel": 0.01}', "--n-envs", "4",
               "--timesteps", "1500", "--algo-kwargs", '{"n_steps": 32, "batch_size": 128}', "--eval-freq", "0",
               "--eval-episodes", "20", "--eval-max-time", "2", "--checkpoint-freq", "0", "--max-time", "2",
               "--quiet", "--out", str(out)])
    assert rc == 0
    meta = json.loads((out / "config.json").read_text())
    assert meta["estimator"]["accel"] == 0.01
    ctrl = load_controller(out)
    assert isinstance(ctrl, Estimator) and ctrl.params.accel == 0.01
    with pytest.raises(SystemExit):
        main(["train", "--estimator", "not json", "--out", str(tmp_path / "x")])


class _Recording(EnclosingVecEnv):
    """An EnclosingVecEnv that keeps the normalised actions it is given."""

    def step_async(self, actions):
        self.given = np.array(actions, dtype=np.float64)
        super().step_async(actions)


def test_a_command_box_larger_than_the_learners_lets_the_real_command_out():
    # a target moving at 0.3 m/s: the compensated command of a learner at its speed bound (3 m/s)
    # exceeds it. With the environment's box at (8, 12) it arrives whole, in that box's units.
    cfg = CFG.replace(target_motion={"kind": "constant", "speed": 0.3})
    big = (8.0, 12.0)
    env = _Recording(cfg.replace(action_scale=big), num_envs=2, seed=3)
    venv = EstimatedVecEnv(env, cfg, command_scale=big)
    assert np.array_equal(venv.estimator.bound, big)  # the dead reckoning saturates where the world does
    venv.reset()
    real = []
    for _ in range(8):
        act = np.tile([1.0, 0.0], (venv.num_envs, 1))  # full speed ahead, no turn
        ctx = venv._ctx
        shadow = copy.deepcopy(venv.estimator)  # what the command will be, computed aside
        real.append(shadow.command(np.clip(act, -1, 1) * np.array(cfg.action_scale), ctx))
        venv.step_async(act)
        np.testing.assert_allclose(env.given * np.array(big), real[-1], rtol=1e-12, atol=1e-12)
        venv.step_wait()
    assert np.abs(np.array(real)[..., 0]).max() > cfg.action_scale[0]  # beyond the learner's box


def test_command_box_errors():
    with pytest.raises(ValueError, match=r"action_scale=\(3.0, 5.0\) is not the command's \(8.0, 12.0\)"):
        EstimatedVecEnv(EnclosingVecEnv(CFG, num_envs=1, seed=0), CFG, command_scale=(8.0, 12.0))
    env = EnclosingVecEnv(CFG.replace(action_scale=(8.0, 12.0)), num_envs=1, seed=0)
    for bad in ((8.0,), (8.0, -1.0), (float("nan"), 1.0)):
        with pytest.raises(ValueError, match="command_scale="):
            EstimatedVecEnv(env, CFG, command_scale=bad)


def test_train_with_a_command_box_records_it(tmp_path):
    from enclosing_env.training.sb3 import train

    with pytest.raises(ValueError, match="command_scale=.* needs estimator"):
        train(CFG, tmp_path / "x", total_timesteps=100, command_scale=(8.0, 12.0))
    with pytest.raises(ValueError, match="action_scale"):
        train(CFG, tmp_path / "y", total_timesteps=100, estimator={}, command_scale=(80.0, 12.0))
    out = tmp_path / "run"
    rc = main(["train", "--conditions", "ideal,moving", "--estimator", "{}", "--command-scale", "8", "12",
               "--n-envs", "4", "--timesteps", "1500", "--algo-kwargs", '{"n_steps": 32, "batch_size": 128}',
               "--eval-freq", "0", "--eval-episodes", "4", "--eval-max-time", "2", "--checkpoint-freq", "0",
               "--max-time", "2", "--quiet", "--out", str(out)])
    assert rc == 0
    meta = json.loads((out / "config.json").read_text())
    assert meta["command_scale"] == [8.0, 12.0]
    assert meta["env"]["action_scale"] == list(CFG.action_scale)  # the learner's box is unchanged
    assert isinstance(load_controller(out), Estimator)
