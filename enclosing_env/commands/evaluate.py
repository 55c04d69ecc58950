"""``enclosing-env evaluate``: roll a policy over many episodes (batched) and report the metrics
of ``docs/metrics.md``.

Writes to ``--out`` (``reporting.write_evaluation``): ``episodes.csv`` (one row per episode,
``evaluation.METRIC_COLUMNS``), ``summary.json`` (summary, config, seed, timing; NaN written as
null), ``spacing_quantiles.csv`` (5 %, median, 95 % of e_ψ over episodes every 0.05 s or every
step if dt is larger), ``convergence_hist.png`` and ``spacing_error.png``; prints a summary table.
"""

from __future__ import annotations

import argparse

from . import _options as opt

HELP = "evaluate a policy (hybrid, random, zero or module:callable) over many episodes"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="hybrid",
                        help="hybrid | random | zero | module:callable (callable(config) -> policy)")
    parser.add_argument("--episodes", type=opt.positive_int, default=200, help="number of episodes")
    parser.add_argument("--seed", type=opt.nonneg_int, default=0, help="root seed of the starts")
    parser.add_argument("--batch-size", type=opt.positive_int, default=1000, help="episodes simulated at once")
    opt.add_near_distance(parser)
    opt.add_out(parser, "runs/evaluate")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    opt.add_quiet(parser)
    opt.add_config_options(parser)


def run(args: argparse.Namespace) -> int:
    from ..evaluation import evaluate, spacing_stride, summarize
    from ..policies.registry import make_policy
    from ..reporting import EVALUATION_FILES, format_summary, prepare_output_dir, write_evaluation

    config = opt.config_from_options(args)
    policy = make_policy(args.policy, config, seed=args.seed)  # seed: only the random policy draws
    prepare_output_dir(args.out, EVALUATION_FILES)  # before simulating: a bad --out fails at once
    ev = evaluate(policy, config, args.episodes, args.seed, batch_size=args.batch_size,
                  near_distance=args.near_distance, record_spacing=True,
                  spacing_stride=spacing_stride(config.dt), progress=not args.quiet,
                  progress_desc=f"{args.policy} n={config.n_agents}")
    ev.meta["policy"] = args.policy
    title = f"{args.policy}, n={config.n_agents}, init={config.init}, dt={config.dt:g}"
    paths = write_evaluation(ev, args.out, plots=not args.no_plots, title=title)
    steps = args.episodes * config.n_steps
    speed = (f"{ev.wall_time:.1f} s ({args.episodes / ev.wall_time:.1f} episodes/s, "
             f"{steps * config.n_agents / ev.wall_time:,.0f} agent-steps/s)")
    print(format_summary(summarize(ev), title=f"{title}, {config.episode_time:g} s, seed {args.seed}",
                         extra=[("wall time", speed)]))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
