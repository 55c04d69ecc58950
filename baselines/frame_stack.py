"""Experiment: frame stacking for the learned law (log in baselines/README.md; not a shipped option).

`ppo_world`'s network is given the last K observations instead of one (SB3's ``VecFrameStack``
during training, the same stacking at evaluation), warm-started so that it first acts exactly as
`ppo_world` (the newest frame gets the trained first-layer weights, older frames start at zero;
each frame's normalisation is the source's), then fine-tuned over the same world-model mixture
with the same settings as `ppo_world`. It is evaluated behind the same safety filter on
validation starts (seed 10000, validation split), n = 5, 60 s, next to `ppo_world` itself::

    python baselines/frame_stack.py --k 4 --timesteps 1000000 --seed 0 --out runs/frame_stack_k4
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from enclosing_env.core.observation import layout_for
from enclosing_env.evaluation import evaluate, summarize
from enclosing_env.policies.onboard import SafetyFilter
from enclosing_env.training.mixture import MixtureVecEnv, mixture_config, parse_conditions
from enclosing_env.training.sb3 import PPO_DEFAULTS, SB3Policy
from enclosing_env.training.task import evaluation_config

#: Validation conditions of the comparison (n = 5).
CONDITIONS: dict[str, dict[str, Any]] = {
    "ideal": {},
    "noise 0.01": {"sensor_noise": {"d": 0.01, "alpha": 0.01, "psi": 0.01}},
    "noise 0.03": {"sensor_noise": {"d": 0.03, "alpha": 0.03, "psi": 0.03}},
    "noise 0.1": {"sensor_noise": {"d": 0.1, "alpha": 0.1, "psi": 0.1}},
    "random_walk 0.3 m/s": {"target_motion": {"kind": "random_walk", "speed": 0.3}},
    "actuators": {"actuator_noise": {"v": 0.1, "omega": 0.1}},
}


class Stacked:
    """A policy on K stacked observations as a controller of single observations: keeps each
    robot's last K (oldest first, as ``VecFrameStack``: zeros before the episode's first)."""

    def __init__(self, inner: SB3Policy, k: int) -> None:
        self.inner, self.k = inner, k
        self.hist: np.ndarray | None = None

    def reset(self, rows: Any = None) -> None:
        if rows is None or self.hist is None:
            self.hist = None
        else:
            self.hist[rows] = 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        flat = obs.reshape(-1, obs.shape[-1])
        if self.hist is None or self.hist.shape[0] != len(flat):
            self.hist = np.zeros((len(flat), self.k, flat.shape[-1]))
        self.hist = np.roll(self.hist, -1, axis=1)
        self.hist[:, -1] = flat
        a = self.inner.act(self.hist.reshape(len(flat), -1))
        return a.reshape(obs.shape[:-1] + (2,))


def warm_start_stacked(model: Any, venv: Any, source: SB3Policy, k: int) -> None:
    """The source's weights on the newest frame, zeros on the older ones; its statistics on each."""
    import torch

    state = model.policy.state_dict()
    for key, value in source.model.policy.state_dict().items():
        if key.endswith("net.0.weight"):
            w = torch.zeros_like(state[key])
            w[:, -value.shape[1]:] = value
            state[key] = w
        else:
            state[key] = value.clone()
    model.policy.load_state_dict(state)
    venv.obs_rms.mean[:] = np.tile(source.obs_mean, k)
    venv.obs_rms.var[:] = np.tile(source.obs_var, k)
    src_vn = source.vecnormalize  # type: ignore[attr-defined]
    venv.obs_rms.count = float(src_vn.obs_rms.count)
    venv.ret_rms = src_vn.ret_rms


def run(k: int, timesteps: int, seed: int, out: Path, episodes: int, source_dir: str) -> list[dict[str, Any]]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor, VecNormalize

    torch.set_num_threads(1)
    source = SB3Policy.load(source_dir)
    meta = source.run_meta  # type: ignore[attr-defined]
    conds = parse_conditions("world")
    config = mixture_config(source.train_config, conds)  # type: ignore[attr-defined]
    venv = MixtureVecEnv(config, conds, num_envs=int(meta["n_envs"]), seed=seed)
    venv = VecNormalize(VecFrameStack(VecMonitor(venv), k), norm_obs=True, norm_reward=True, gamma=0.99)
    kwargs = {**PPO_DEFAULTS, **{k_: v for k_, v in meta["algo_kwargs"].items() if k_ in PPO_DEFAULTS}}
    lr = float(kwargs.pop("learning_rate"))
    model = PPO("MlpPolicy", venv, seed=seed, verbose=0, device="cpu", learning_rate=lambda p: lr * p,
                policy_kwargs=dict(net_arch=list(meta["net_arch"]), activation_fn=torch.nn.Tanh,
                                   log_std_init=float(meta["log_std_init"])), **kwargs)
    warm_start_stacked(model, venv, source, k)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    venv.save(str(out / "vecnormalize.pkl"))
    venv.training = False
    learned = SB3Policy.from_model(model, venv, source.train_config)  # type: ignore[attr-defined]
    rows = []
    base = SafetyFilter(source, source.train_config)  # type: ignore[attr-defined]
    for name, flt in ((f"frame stack {k} + filter", SafetyFilter(Stacked(learned, k), base.inner_config)),
                      ("ppo_world + filter", base)):
        for cond, world in CONDITIONS.items():
            cfg = evaluation_config(flt.config, init="in_range", max_time=60.0, n_agents=5, **world)
            s = summarize(evaluate(flt, cfg, episodes, seed=10000, batch_size=episodes, split="validation"))
            rows.append({"controller": name, "condition": cond, **{key: s[key] for key in (
                "success_rate", "success_rate_fine", "convergence_time_median", "steady_y_error_mean",
                "steady_theta_error_mean", "pair_below_5cm_rate")}})
            print(json.dumps(rows[-1]), flush=True)
    (out / "results.json").write_text(json.dumps({"k": k, "timesteps": timesteps, "seed": seed, "train_wall_s": wall,
                                                  "obs_dim": layout_for(source.train_config).dim * k,  # type: ignore[attr-defined]
                                                  "rows": rows}, indent=2, default=str))
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--k", type=int, default=4, help="frames stacked (default: 4)")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="agent-steps of fine-tuning")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=40, help="validation episodes per condition")
    p.add_argument("--source", default="baselines/models/ppo_world", help="the run directory to start from")
    p.add_argument("--out", type=Path, default=Path("runs/frame_stack"))
    a = p.parse_args()
    if a.k < 2:
        p.error(f"--k={a.k} is invalid: stack at least 2 frames")
    run(a.k, a.timesteps, a.seed, a.out, a.episodes, a.source)


if __name__ == "__main__":
    main()
