"""SB3 PPO throughput through enclosing-env's vector adapter and through SuperSuit, and the share
of wall time spent stepping the environment in each (all in this one run).

Paths (parameter sharing: one policy, one SB3 slot per robot per environment):

* ``EnclosingVecEnv``: B environments of n = 5 robots in one BatchSim (B·n slots).
* SuperSuit on our ParallelEnv: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(B,
  base_class="stable_baselines3")``, the usual PettingZoo recipe.
* SuperSuit on mpe2's ``simple_spread`` (``_v4`` in mpe2 ≥ 1.2, ``_v3`` before; N = 5, continuous),
  the peer, when installed.

The environment's time is measured by a thin VecEnv wrapper right above each path (its
``reset`` and ``step_wait``: everything the learner waits for). PPO settings are baselines/README.md's
(n_steps 64, batch 2048, 5 epochs, 2×64 tanh MLP), one torch thread, CPU.

    python benchmarks/bench_ppo.py            # full run (about a minute per path on 2 cores)
    python benchmarks/bench_ppo.py --quick    # smoke run (seconds)
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

N_AGENTS = 5


def _timer_class() -> type:
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class EnvTimer(VecEnvWrapper):
        """Accumulates the wall time spent in the wrapped VecEnv's reset and step."""

        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self.seconds = 0.0

        def reset(self) -> Any:
            t = time.perf_counter()
            out = self.venv.reset()
            self.seconds += time.perf_counter() - t
            return out

        def step_async(self, actions: np.ndarray) -> None:
            t = time.perf_counter()
            self.venv.step_async(actions)
            self.seconds += time.perf_counter() - t

        def step_wait(self) -> Any:
            t = time.perf_counter()
            out = self.venv.step_wait()
            self.seconds += time.perf_counter() - t
            return out

    return EnvTimer


def enclosing_config(quick: bool) -> Any:
    """The RL task of ``enclosing-env train`` (``training.task``: control period 0.1 s, 40 s episodes,
    normalised actions scaled to (3 m/s, 5 rad/s), learner observations, shaping reward), with
    in-D0 starts."""
    from enclosing_env.training.task import training_config

    return training_config(n_agents=N_AGENTS, init="in_range", max_time=4.0 if quick else 40.0)


def make_adapter(B: int, quick: bool) -> Any:
    from enclosing_env.vector import EnclosingVecEnv

    return EnclosingVecEnv(enclosing_config(quick), batch_size=B, seed=0)


def mpe2_simple_spread() -> tuple[Any, str] | None:
    """mpe2's simple_spread module and its name (v4 from mpe2 1.2 on, v3 before), or None."""
    from bench_step import mpe2_module  # the script's own folder is on sys.path

    return mpe2_module()


def make_supersuit(par_env_fn: Callable[[], Any], B: int) -> Any:
    import supersuit as ss

    vec = ss.pettingzoo_env_to_vec_env_v1(par_env_fn())
    return ss.concat_vec_envs_v1(vec, B, num_cpus=0, base_class="stable_baselines3")


def run_ppo(venv: Any, timesteps: int, ppo_kwargs: dict[str, Any], seed: int) -> dict[str, float]:
    """Train PPO for ``timesteps`` slot-steps; wall time, env time and throughput."""
    # One untimed reset and step first: a compiled core loads its kernels from numba's cache on
    # first use in a process (a one-off second or so), which is not the environment's per-step cost.
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    venv.reset()
    venv.step(np.zeros((venv.num_envs,) + venv.action_space.shape, dtype=np.float32))
    timed = _timer_class()(venv)
    env = VecMonitor(timed)
    set_random_seed(seed)  # not PPO(seed=…): it calls env.seed(), which SuperSuit 3.11 lacks
    model = PPO("MlpPolicy", env, device="cpu", verbose=0,
                policy_kwargs={"net_arch": [64, 64], "activation_fn": torch.nn.Tanh, "log_std_init": -0.5},
                **ppo_kwargs)
    timed.seconds = 0.0
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    wall = time.perf_counter() - t0
    env.close()
    return {"slots": float(venv.num_envs), "timesteps": float(model.num_timesteps), "wall_s": wall,
            "env_s": timed.seconds, "timesteps_per_s": model.num_timesteps / wall, "env_share": timed.seconds / wall}


def table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))) + " |"
            for r in rows]
    return "\n".join([line, sep, *body])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: a few small rollouts (seconds)")
    p.add_argument("--batch", type=int, default=None, help="environments B (slots = 5·B); default 32")
    p.add_argument("--rollouts", type=int, default=None, help="PPO rollouts per path; default 12")
    p.add_argument("--json", type=str, default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    quick = args.quick
    B = args.batch or (4 if quick else 32)
    rollouts = args.rollouts or (2 if quick else 12)
    if quick:
        ppo_kwargs: dict[str, Any] = dict(n_steps=8, batch_size=40, n_epochs=1)
    else:
        from enclosing_env.training.sb3 import PPO_DEFAULTS

        ppo_kwargs = dict(PPO_DEFAULTS)  # what `enclosing-env train` uses
    timesteps = rollouts * ppo_kwargs["n_steps"] * B * N_AGENTS

    import stable_baselines3
    import torch

    torch.set_num_threads(1)
    print(f"stable-baselines3 {stable_baselines3.__version__}, torch {torch.__version__} (1 thread), "
          f"Python {platform.python_version()}; B = {B} environments × {N_AGENTS} robots, "
          f"{rollouts} rollouts of {ppo_kwargs['n_steps']} steps{' (quick)' if quick else ''}")

    import enclosing_env

    paths: list[tuple[str, Callable[[], Any] | None, str | None]] = [
        ("EnclosingVecEnv (this package)", lambda: make_adapter(B, quick), None)]
    try:
        import supersuit  # noqa: F401

        cfg = enclosing_config(quick)
        paths.append(("SuperSuit + enclosing_env.parallel_env()",
                      lambda: make_supersuit(lambda: enclosing_env.parallel_env(config=cfg), B), None))
        spread = mpe2_simple_spread()
        if spread is not None:
            module, spread_name = spread
            cycles = 40 if quick else 400  # the same episode length in steps as ours
            paths.append((f"SuperSuit + mpe2 {spread_name}",
                          lambda: make_supersuit(lambda: module.parallel_env(
                              N=N_AGENTS, continuous_actions=True, max_cycles=cycles), B), None))
        else:
            paths.append(("SuperSuit + mpe2 simple_spread", None, "mpe2 is not installed (pip install mpe2)"))
    except ImportError:
        paths.append(("SuperSuit paths", None, "supersuit is not installed (pip install supersuit)"))

    rows, out, notes = [], {"quick": quick, "B": B, "rollouts": rollouts, "paths": {}}, []
    for name, make, skip in paths:
        if make is None:
            notes.append(f"{name}: skipped, {skip}")
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SuperSuit/gymnasium deprecation chatter
            r = run_ppo(make(), timesteps, ppo_kwargs, seed=0)
        out["paths"][name] = r
        rows.append([name, f"{r['slots']:.0f}", f"{r['timesteps']:,.0f}", f"{r['wall_s']:.1f}",
                     f"{r['timesteps_per_s']:,.0f}", f"{100 * r['env_share']:.0f} %"])
    print(table(["path", "slots", "timesteps", "wall s", "timesteps/s", "env share of wall time"], rows))
    ours = out["paths"].get(paths[0][0])
    for name, r in out["paths"].items():
        if r is not ours and ours is not None:
            print(f"{paths[0][0]} / {name}: {ours['timesteps_per_s'] / r['timesteps_per_s']:.2f}× timesteps/s")
    if ours is not None:
        print(f"environment share through our adapter: {100 * ours['env_share']:.1f} % (goal ≤ 5 %)")
    for note in notes:
        print(f"note: {note}")
    out["notes"] = notes
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
