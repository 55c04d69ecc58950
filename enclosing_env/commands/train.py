"""``enclosing-env train``: PPO (or another SB3 algorithm) with one policy shared by all robots."""

from __future__ import annotations

import argparse
import json

HELP = "train a shared policy with stable-baselines3 (default) or Ray RLlib (--backend rllib)"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=("sb3", "rllib"), default="sb3")
    p.add_argument("--algo", default="PPO", help="SB3 algorithm class name (PPO, SAC, TD3, A2C, ...)")
    p.add_argument("--timesteps", type=int, default=20_000_000, help="total agent-steps")
    p.add_argument("--n-agents", type=int, default=5)
    p.add_argument("--n-envs", type=int, default=32, help="parallel environments (slots = n_envs × n_agents)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dt", type=float, default=0.1, help="control period (s)")
    p.add_argument("--max-time", type=float, default=40.0, help="episode length (s)")
    p.add_argument("--init", default="mixed", help="start states: in_range, square, mixed")
    p.add_argument("--obs-mode", default="rl", choices=("raw", "sincos", "rl", "rl_nn"))
    p.add_argument("--reward", default="rl", choices=("rl", "rl_safe", "default"))
    p.add_argument("--reward-weights", type=json.loads, default=None,
                   help='JSON dict overriding reward weights, e.g. \'{"exit": 10}\'')
    p.add_argument("--action-scale", type=float, nargs=2, default=(3.0, 5.0), metavar=("V", "OMEGA"))
    p.add_argument("--algo-kwargs", type=json.loads, default=None, help="JSON dict of algorithm arguments")
    p.add_argument("--eval-freq", type=int, default=500_000)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--checkpoint-freq", type=int, default=2_000_000)
    p.add_argument("--tensorboard", default=None, help="TensorBoard log dir (needs `pip install tensorboard`)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--out", default="runs/ppo", help="run directory")
    # RLlib-only
    p.add_argument("--num-env-runners", type=int, default=2)
    p.add_argument("--num-envs-per-runner", type=int, default=8)
    p.add_argument("--address", default=None, help="Ray cluster address (RLlib); local by default")
    p.add_argument("--iterations", type=int, default=None, help="RLlib: stop after this many iterations")


def run(args: argparse.Namespace) -> int:
    if args.backend == "rllib":
        from ..training import rllib_train

        return rllib_train.main_from_args(args)
    from ..training.sb3 import REWARDS, train, training_config

    extra = {}
    if args.reward_weights:
        base = REWARDS[args.reward]()
        extra["reward_weights"] = {**base.__dict__, **args.reward_weights}
    if args.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise SystemExit("--tensorboard needs the tensorboard package: pip install tensorboard") from None
    cfg = training_config(reward=args.reward, n_agents=args.n_agents, dt=args.dt, max_time=args.max_time,
                          init=args.init, obs_mode=args.obs_mode, action_scale=tuple(args.action_scale), **extra)
    run_dir = train(cfg, args.out, total_timesteps=args.timesteps, n_envs=args.n_envs, seed=args.seed,
                    algo=args.algo, algo_kwargs=args.algo_kwargs, eval_episodes=args.eval_episodes,
                    eval_seed=args.eval_seed, eval_freq=args.eval_freq, checkpoint_freq=args.checkpoint_freq,
                    tensorboard=args.tensorboard, progress=not args.no_progress)
    print(f"run written to {run_dir}")
    return 0
