"""``enclosing-env evaluate``: roll a policy over many episodes (batched) and report SPEC §7's metrics.

Writes to ``--out``: ``episodes.csv`` (one row per episode, ``evaluation.METRIC_COLUMNS``),
``summary.json`` (summary, config, seed, timing; NaN written as null), ``spacing_quantiles.csv``
(5 %, median, 95 % of e_ψ over episodes every 0.05 s or every step if dt is larger),
``convergence_hist.png`` and ``spacing_error.png``; prints a summary table.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

HELP = "evaluate a policy (hybrid, random, zero or module:callable) over many episodes"

#: e_ψ is recorded for the band plot at this interval (s), or every step when dt is larger.
SPACING_RECORD_INTERVAL = 0.05


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="hybrid",
                        help="hybrid | random | zero | module:callable (callable(config) -> policy); default hybrid")
    parser.add_argument("--episodes", type=int, default=200, help="number of episodes (default 200)")
    parser.add_argument("--n-agents", type=int, default=5, help="robots n (default 5)")
    parser.add_argument("--init", default="in_range", choices=("in_range", "square", "paper"),
                        help="start states (default in_range; paper needs n=5)")
    parser.add_argument("--dt", type=float, default=None,
                        help="control period (s); default: the preset's (0.05, or 0.01 for --init paper)")
    parser.add_argument("--max-time", type=float, default=60.0, help="episode length (s), default 60")
    parser.add_argument("--seed", type=int, default=0, help="root seed of the starts (default 0)")
    parser.add_argument("--batch-size", type=int, default=1000, help="episodes simulated at once (default 1000)")
    parser.add_argument("--near-distance", type=float, default=0.1,
                        help="pairs closer than this (m) count as near collisions (default 0.1)")
    parser.add_argument("--out", default="evaluation", help="output directory (default ./evaluation)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_config(n_agents: int, init: str, dt: float | None, max_time: float) -> Any:
    """The EnclosingConfig of the command-line options (``init='paper'`` uses the paper preset)."""
    from ..core.config import EnclosingConfig

    fields: dict[str, Any] = {"n_agents": n_agents, "max_time": max_time}
    if dt is not None:
        fields["dt"] = dt
    if init == "paper":
        return EnclosingConfig.preset("paper", **fields)
    return EnclosingConfig.preset("default", init=init, **fields)


def spacing_stride(dt: float) -> int:
    """Steps between recorded e_ψ samples: SPACING_RECORD_INTERVAL, or 1 when dt is larger."""
    return max(1, round(SPACING_RECORD_INTERVAL / dt))


def write_outputs(ev: Any, out: Path, *, plots: bool = True, title: str | None = None) -> dict[str, Path]:
    """Write the files of an ``Evaluation`` to ``out``; returns name → path."""
    from ..evaluation import summary_record, write_csv, write_json

    out.mkdir(parents=True, exist_ok=True)
    paths = {"episodes": write_csv(ev, out / "episodes.csv"),
             "summary": write_json(summary_record(ev), out / "summary.json")}
    if ev.spacing is not None:
        times, q = ev.spacing_quantiles((0.05, 0.5, 0.95))
        paths["spacing_quantiles"] = out / "spacing_quantiles.csv"
        with paths["spacing_quantiles"].open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t", "q05", "median", "q95"])
            w.writerows(zip(times.tolist(), *(row.tolist() for row in q)))
        if plots:
            from ..render.stats import plot_spacing_band

            paths["spacing_plot"] = plot_spacing_band(times, q, out / "spacing_error.png",
                                                      n_agents=ev.config.n_agents, tol=ev.config.tol, title=title)
    if plots:
        from ..render.stats import plot_convergence_histogram

        paths["histogram"] = plot_convergence_histogram(
            ev.columns, out / "convergence_hist.png", tol=ev.config.tol, tol_fine=ev.config.tol_fine,
            max_time=ev.config.episode_time, title=title)
    return paths


def run(args: argparse.Namespace) -> int:
    from ..evaluation import evaluate, format_summary, summarize
    from ..policies.registry import make_policy

    try:
        config = build_config(args.n_agents, args.init, args.dt, args.max_time)
        policy = make_policy(args.policy, config, seed=args.seed)  # seed: only the random policy draws
    except ValueError as exc:
        print(f"enclosing-env evaluate: {exc}", file=sys.stderr)
        return 2
    try:
        ev = evaluate(policy, config, args.episodes, args.seed, batch_size=args.batch_size,
                      near_distance=args.near_distance, record_spacing=True,
                      spacing_stride=spacing_stride(config.dt), progress=not args.no_progress,
                      progress_desc=f"{args.policy} n={config.n_agents}")
    except ValueError as exc:  # bad counts, or a policy that returned bad actions (named by BatchSim)
        print(f"enclosing-env evaluate: {exc}", file=sys.stderr)
        return 2
    ev.meta["policy"] = args.policy
    title = f"{args.policy}, n={config.n_agents}, init={config.init}, dt={config.dt:g}"
    paths = write_outputs(ev, Path(args.out), plots=not args.no_plots, title=title)
    steps = args.episodes * config.n_steps
    speed = (f"{ev.wall_time:.1f} s ({args.episodes / ev.wall_time:.1f} episodes/s, "
             f"{steps * config.n_agents / ev.wall_time:,.0f} agent-steps/s)")
    print(format_summary(summarize(ev), title=f"{title}, {config.episode_time:g} s, seed {args.seed}",
                         extra=[("wall time", speed)]))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
