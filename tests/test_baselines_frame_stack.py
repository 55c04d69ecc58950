"""The frame-stacking experiment (baselines/frame_stack.py): its stacking is SB3's, and its warm
start acts exactly as the network it starts from."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("frame_stack", ROOT / "baselines" / "frame_stack.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("k", [2, 4])
def test_stacking_matches_vec_frame_stack_and_the_warm_start_acts_as_the_source(k):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    from enclosing_env.training.sb3 import SB3Policy
    from enclosing_env.vector import EnclosingVecEnv

    mod = _module()
    source = SB3Policy.load(ROOT / "baselines" / "models" / "ppo_world")
    cfg = source.train_config
    raw = EnclosingVecEnv(cfg, num_envs=2, seed=3)
    stacked = VecFrameStack(raw, k)
    venv = VecNormalize(stacked, norm_obs=True, norm_reward=True)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, device="cpu", seed=0,
                policy_kwargs=dict(net_arch=[64, 64], activation_fn=torch.nn.Tanh))
    mod.warm_start_stacked(model, venv, source, k)
    venv.training = False
    ctrl = mod.Stacked(SB3Policy.from_model(model, venv, cfg), k)
    class Record:
        def act(self, obs):
            self.seen = obs
            return np.zeros(obs.shape[:-1] + (2,))

    probe = mod.Stacked(Record(), k)  # records the stacks it builds
    got = stacked.reset()
    rng = np.random.default_rng(0)
    for _ in range(k + 2):
        flat = np.asarray(got)[:, -raw.observation_space.shape[0]:]
        np.testing.assert_allclose(ctrl.act(flat), source.act(flat), atol=1e-5)  # older frames weigh 0
        probe.act(flat)
        np.testing.assert_array_equal(probe.inner.seen, got)                      # the same stack as SB3's
        got, *_ = stacked.step(rng.uniform(-1, 1, (raw.num_envs, 2)))
    ctrl.reset()
    assert ctrl.hist is None
