"""Training behind the onboard estimator: the VecEnv wrapper and the train option."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from enclosing_env.cli import main  # noqa: E402
from enclosing_env.policies.estimator import Estimator, EstimatorParams  # noqa: E402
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
    before = est.x.copy()
    venv.step_async(np.zeros((venv.num_envs, 2)))
    obs, _, dones, infos = venv.step_wait()
    assert dones.all()
    # every slot restarted from its new reading: the target estimate is that reading's point
    assert not np.allclose(est.x[:, :2], before[:, :2])
    np.testing.assert_array_equal(est.pose, 0.0)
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
