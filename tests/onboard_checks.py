"""Shared by the onboard tests: the world, a recording reference law, and a closed-loop roll."""

from pathlib import Path

import numpy as np

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim
from enclosing_env.policies.registry import make_policy

MODELS = Path(__file__).resolve().parents[1] / "baselines" / "models"
CFG = EnclosingConfig(dt=0.1, obs_mode="rl", obs_extras=("rates", "age"), init="in_range", max_time=30.0)


class Recorder:
    """A reference law (the hybrid law by default), keeping what it was shown."""

    def __init__(self, config, name="hybrid"):
        self.inner = make_policy(name, config)
        self.seen = []

    def act(self, obs):
        self.seen.append(np.array(obs, np.float64))
        return self.inner.act(obs)


def roll(config, est, steps, B=4, seed=3):
    """``steps`` control steps of ``est`` on a validation batch: (sim, true measurements, raw observations)."""
    sim = BatchSim(config, B, split="validation")
    obs = sim.reset(seed=seed)
    est.reset()
    truth, raw = [], []
    for _ in range(steps):
        raw.append(np.array(obs, np.float64))
        truth.append(sim.measurements)
        obs = sim.step(est.act(obs)).obs
    return sim, truth, raw
