"""``enclosing-env train``: a policy shared by all robots, trained with stable-baselines3 (default)
or Ray RLlib (``--backend rllib``). One parser for both backends: the task (environment, reward,
training-time evaluation) is ``training.task``'s, so the same command line trains the same task
whatever the backend. Options of one backend only are grouped under it.
"""

from __future__ import annotations

import argparse
import csv
import os

from ..training.sb3 import ALGORITHMS
from ._options import (
    add_config_options,
    add_out,
    add_quiet,
    check_ray_address,
    config_from_options,
    json_object,
    nonneg_int,
    positive_int,
)

HELP = "train a shared policy with stable-baselines3 (default) or Ray RLlib (--backend rllib)"


def configure(p: argparse.ArgumentParser) -> None:
    from ..training.task import DEFAULT_REWARD, EVAL_DEFAULTS, REWARDS, task_defaults

    p.add_argument("--backend", choices=("sb3", "rllib"), default="sb3", help="learning library")
    p.add_argument("--algo", default="PPO", choices=ALGORITHMS,
                   help="algorithm: an SB3 class name (those for continuous actions) or sb3-contrib's "
                        "RecurrentPPO (an LSTM policy); RLlib: PPO only")
    p.add_argument("--lstm-hidden", type=positive_int, default=64,
                   help="with --algo RecurrentPPO: the LSTM's hidden units (actor and critic)")
    p.add_argument("--timesteps", type=positive_int, default=20_000_000, help="total agent-steps")
    p.add_argument("--seed", type=nonneg_int, default=0, help="training seed")
    p.add_argument("--reward", default=DEFAULT_REWARD, choices=sorted(REWARDS),
                   help="named reward weights; --reward-weights / --set reward_weights.KEY=V change some of them")
    p.add_argument("--conditions", default=None, metavar="NAMES",
                   help="train over world models: a mixture name or comma-separated conditions, one group of "
                        "environments each (names: `enclosing-env train --list-conditions`); default: the "
                        "configuration's own world")
    p.add_argument("--list-conditions", action="store_true", help="print the training conditions and mixtures, exit")
    p.add_argument("--init-model", default=None, metavar="DIR",
                   help="start from a trained SB3 run directory's weights and normalisation (fine-tuning; new "
                        "observation fields start with zero weight)")
    p.add_argument("--estimator", type=json_object, default=None, metavar="JSON",
                   help="train behind the onboard estimator (policies.onboard) with these parameters, '{}' "
                        "for its defaults; recorded in config.json, so the model is evaluated behind it too")
    p.add_argument("--command-scale", type=float, nargs=2, default=None, metavar=("V", "OMEGA"),
                   help="with --estimator: the environments' action box for the real command (m/s, rad/s), when "
                        "it must exceed the learner's --action-scale (the estimator's speed-up)")
    p.add_argument("--algo-kwargs", type=json_object, default=None,
                   help="JSON object of algorithm arguments (SB3 constructor / RLlib PPOConfig.training)")
    p.add_argument("--checkpoint-freq", type=nonneg_int, default=2_000_000,
                   help="checkpoint every this many agent-steps into OUT/checkpoints (0: only the final model)")
    add_out(p, "runs/ppo", "run directory")
    add_quiet(p)
    v = p.add_argument_group("evaluation during training (the project's evaluate(), fixed starts)")
    v.add_argument("--eval-freq", type=nonneg_int, default=EVAL_DEFAULTS["eval_freq"],
                   help="evaluate every this many agent-steps, keep the best in OUT/best (0: only at the end)")
    v.add_argument("--eval-episodes", type=positive_int, default=EVAL_DEFAULTS["eval_episodes"], help="episodes")
    v.add_argument("--eval-conditions", default=None, metavar="NAMES",
                   help="with --conditions: the conditions of the training-time evaluation, which share "
                        "--eval-episodes (default: the training conditions)")
    v.add_argument("--eval-seed", type=nonneg_int, default=EVAL_DEFAULTS["eval_seed"], help="seed of the starts")
    v.add_argument("--eval-max-time", type=float, default=EVAL_DEFAULTS["eval_max_time"], help="episode length (s)")
    s = p.add_argument_group("stable-baselines3 (--backend sb3)")
    s.add_argument("--n-envs", type=positive_int, default=32, help="parallel environments (slots = n_envs × n_agents)")
    s.add_argument("--tensorboard", default=None, help="TensorBoard log dir (needs `pip install tensorboard`)")
    r = p.add_argument_group("Ray RLlib (--backend rllib)")
    r.add_argument("--num-env-runners", type=nonneg_int, default=2,
                   help="EnvRunner actors (processes); 0 = sample in the driver")
    r.add_argument("--num-envs-per-runner", type=positive_int, default=8, help="environments per EnvRunner")
    r.add_argument("--address", default=None,
                   help="Ray cluster ('auto' or HEAD_IP:6379; default $RAY_ADDRESS); otherwise a local Ray")
    r.add_argument("--num-cpus", type=positive_int, default=None, help="CPUs of the local Ray (default: all)")
    r.add_argument("--torch-threads", type=positive_int, default=1, help="torch threads of the driver/learner")
    r.add_argument("--iterations", type=positive_int, default=None, help="also stop after this many iterations")
    r.add_argument("--checkpoint-dir", default=None, help="final checkpoint directory (default OUT/checkpoint)")
    r.add_argument("--train-batch", type=positive_int, default=None,
                   help="agent-steps per PPO iteration (default: training.rllib_train.TRAIN_BATCH_AGENT_STEPS)")
    r.add_argument("--lr", type=float, default=None,
                   help="initial learning rate, linear to 0 at --timesteps (default: rllib_train.LEARNING_RATE)")
    r.add_argument("--per-robot", action="store_true", help="one policy per robot instead of a shared one")
    add_config_options(p, defaults=task_defaults(), title="environment (training.task.RL_ENV_DEFAULTS)")


def run(args: argparse.Namespace) -> int:
    from ..training.task import learned_summary, task_defaults

    if args.list_conditions:
        from ..training.mixture import MIXTURES, TRAIN_CONDITIONS

        for name, ov in TRAIN_CONDITIONS.items():
            print(f"{name}: {ov or 'the ideal world'}")
        for name, conds in MIXTURES.items():
            print(f"mixture {name}: {','.join(conds)}")
        return 0
    config = config_from_options(args, defaults=task_defaults(args.reward))
    conditions = None
    if args.conditions is not None:
        from ..training.mixture import parse_conditions

        conditions = parse_conditions(args.conditions)  # an unknown name fails before anything runs
    if args.eval_conditions is not None:
        if conditions is None:
            raise ValueError("--eval-conditions needs --conditions (a mixture to train on)")
        from ..training.mixture import parse_conditions

        parse_conditions(args.eval_conditions)
    if args.backend == "rllib":
        if conditions is not None or args.init_model is not None or args.estimator is not None \
                or args.command_scale is not None:
            raise ValueError("--conditions, --init-model, --estimator and --command-scale are available with "
                             "--backend sb3 only")
        return _run_rllib(args, config)
    from ..training.sb3 import train
    if args.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise ValueError("--tensorboard needs the tensorboard package: pip install tensorboard") from None
    run_dir = train(config, args.out, total_timesteps=args.timesteps, n_envs=args.n_envs, seed=args.seed,
                    algo=args.algo, algo_kwargs=args.algo_kwargs, eval_episodes=args.eval_episodes,
                    eval_seed=args.eval_seed, eval_freq=args.eval_freq, eval_max_time=args.eval_max_time,
                    checkpoint_freq=args.checkpoint_freq, tensorboard=args.tensorboard, progress=not args.quiet,
                    conditions=conditions, eval_conditions=args.eval_conditions, init_model=args.init_model,
                    estimator=args.estimator, lstm_hidden=args.lstm_hidden,
                    command_scale=None if args.command_scale is None else tuple(args.command_scale))
    with (run_dir / "learning_curve.csv").open(newline="") as fh:
        last = {k: float(v) for k, v in list(csv.DictReader(fh))[-1].items()}
    print(f"{args.algo} learned, " + learned_summary(last))
    print(f"run written to {run_dir}")
    return 0


def _run_rllib(args: argparse.Namespace, config: object) -> int:
    if args.algo != "PPO":
        raise ValueError(f"--algo {args.algo!r} is not available with --backend rllib: only PPO")
    address = args.address or os.environ.get("RAY_ADDRESS")  # as rllib_train resolves it
    if address:
        check_ray_address(address)  # an unreachable cluster fails here, before config.json, not after a long wait
    from ..reporting import format_summary
    from ..training import rllib_train

    record = rllib_train.train_rllib(
        config, args.out, timesteps=args.timesteps, iterations=args.iterations,
        num_env_runners=args.num_env_runners, num_envs_per_runner=args.num_envs_per_runner,
        address=args.address, num_cpus=args.num_cpus, seed=args.seed,
        train_batch=args.train_batch or rllib_train.TRAIN_BATCH_AGENT_STEPS,
        lr=rllib_train.LEARNING_RATE if args.lr is None else args.lr, per_robot=args.per_robot,
        algo_kwargs=args.algo_kwargs, checkpoint_dir=args.checkpoint_dir, checkpoint_freq=args.checkpoint_freq,
        eval_episodes=args.eval_episodes, eval_seed=args.eval_seed, eval_max_time=args.eval_max_time,
        eval_freq=args.eval_freq, progress=not args.quiet, torch_threads=args.torch_threads)
    print(format_summary(record["summary"], title=f"rllib-ppo learned, after {record['agent_steps']:,} agent-steps"))
    print(f"  throughput: {record['env_steps_per_s']:,.0f} env-steps/s, {record['agent_steps_per_s']:,.0f} "
          f"agent-steps/s (training, after the first iteration); wrote {args.out}")
    return 0
