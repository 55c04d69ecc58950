"""``enclosing-env study``: the attraction-domain study of the hybrid law (Theorem 3.6: "for almost
all initial states in D0 the formation is reached").

Runs every cell of n × init × dt (default {3, 5, 8, 12} × {in_range, square} × {0.01, 0.05}),
``--episodes`` episodes each (default 200, 60 s), under the hybrid law, and writes to ``--out``:

* ``cells/<cell>/episodes.csv`` and ``summary.json`` for every cell (as ``evaluate`` writes them);
  a cell whose ``summary.json`` already matches (config, seed, episodes, policy) is reused, so an
  interrupted study resumes (``--fresh`` recomputes everything);
* ``study.csv`` and ``study.md``: one row per cell; ``study.png``: the figure.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from . import _options as opt

HELP = "attraction-domain study of the hybrid law: n x init x dt, many episodes each"

#: Columns of study.csv: the cell, then summary quantities (see evaluation.summarize).
STUDY_COLUMNS: tuple[str, ...] = (
    "n_agents", "init", "dt", "episodes", "success_rate", "success_rate_fine",
    "convergence_time_median", "convergence_time_p95", "convergence_time_max",
    "convergence_time_median_fine", "final_hold_fraction_mean", "final_hold_fraction_fine_mean",
    "settle_time_spacing_median", "settle_time_y_median", "settle_time_theta_median",
    "final_spacing_error_mean", "all_in_range_rate", "min_distance_min",
    "near_collision_rate", "d0_exit_rate", "z0_entry_rate", "saturations_mean", "wall_time_s",
)


#: Files of the whole study (removed first when it is rerun); cells are reused or, with --fresh, removed.
STUDY_FILES: tuple[str, ...] = ("study.csv", "study.md", "study.png")


def configure(parser: argparse.ArgumentParser) -> None:
    opt.add_out(parser, "runs/study")
    parser.add_argument("--episodes", type=opt.positive_int, default=200, help="episodes per cell")
    parser.add_argument("--seed", type=opt.nonneg_int, default=0, help="root seed of the starts")
    parser.add_argument("--sweep-n-agents", type=opt.positive_int, nargs="+", default=[3, 5, 8, 12],
                        help="team sizes of the cells")
    parser.add_argument("--sweep-init", nargs="+", default=["in_range", "square"], choices=("in_range", "square"),
                        help="start-state generators of the cells")
    parser.add_argument("--sweep-dt", type=opt.positive_float, nargs="+", default=[0.01, 0.05],
                        help="control periods of the cells (s)")
    parser.add_argument("--batch-size", type=opt.positive_int, default=1000, help="episodes simulated at once")
    opt.add_near_distance(parser)
    parser.add_argument("--fresh", action="store_true", help="recompute cells that already have results")
    opt.add_quiet(parser)
    opt.add_config_options(parser, skip=("n_agents", "init", "dt"))


def cell_name(n_agents: int, init: str, dt: float) -> str:
    return f"n{n_agents}_{init}_dt{dt:g}"


def _reusable(path: Path, config: Any, seed: int, episodes: int, near_distance: float) -> dict[str, Any] | None:
    """The stored summary record of a cell if it was made with exactly these settings."""
    if not path.exists():
        return None
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    want = {"config": json.loads(json.dumps(_json_config(config))), "seed": seed, "episodes": episodes,
            "policy": "hybrid", "near_distance": near_distance}
    complete = all(k in rec.get("summary", {}) for k in STUDY_COLUMNS[4:-1])  # made by an older version?
    return rec if complete and all(rec.get(k) == v for k, v in want.items()) else None


def _json_config(config: Any) -> dict[str, Any]:
    from ..reporting import json_safe

    return json_safe(config.to_dict())


def study_row(n_agents: int, init: str, dt: float, record: Mapping[str, Any]) -> dict[str, Any]:
    """One row of the study table from a cell's summary record."""
    s = record["summary"]
    row: dict[str, Any] = {"n_agents": n_agents, "init": init, "dt": dt, "episodes": int(s["episodes"])}
    for k in STUDY_COLUMNS[4:-1]:
        v = s.get(k)
        row[k] = math.nan if v is None else float(v)
    row["wall_time_s"] = float(record.get("wall_time_s", math.nan))
    return row


def _fmt(v: float, digits: int = 3) -> str:
    from ..reporting import format_number

    return format_number(v, f"{{:.{digits}g}}")


def markdown_table(rows: Sequence[Mapping[str, Any]], max_time: float, near_distance: float = 0.1) -> str:
    """The study table in Markdown (times in s; "–" where no episode converged)."""
    head = ("| n | init | dt (s) | converged, tol 0.05 | t_conv median / p95 / max (s) | converged, tol 0.01 "
            "| holds in last 5 s, tol 0.01 | settling median e_ψ / y_e / θ_e (s) | final e_ψ (rad) "
            "| min distance (m) | episodes with a near collision | leaving D0 | entering Z0 |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(
            f"| {r['n_agents']} | {r['init']} | {r['dt']:g} | {r['success_rate']:.1%} "
            f"| {_fmt(r['convergence_time_median'])} / {_fmt(r['convergence_time_p95'])} / "
            f"{_fmt(r['convergence_time_max'])} | {r['success_rate_fine']:.1%} "
            f"| {r['final_hold_fraction_fine_mean']:.1%} "
            f"| {_fmt(r['settle_time_spacing_median'])} / {_fmt(r['settle_time_y_median'])} / "
            f"{_fmt(r['settle_time_theta_median'])} | {r['final_spacing_error_mean']:.2g} "
            f"| {r['min_distance_min']:.2g} "
            f"| {r['near_collision_rate']:.1%} | {r['d0_exit_rate']:.1%} | {r['z0_entry_rate']:.1%} |")
    note = (f"\n{rows[0]['episodes'] if rows else 0} episodes per cell, {max_time:g} s each, hybrid law with the "
            "paper's gains. The formation holds when all robots are in D0 \\ Z0 and e_ψ, max|y_e|, max|θ_e| are "
            "below tol; converged = holds from t_conv to the end (docs/metrics.md); times are over converged episodes; "
            "settling: the time after which that error stays below 0.05; final e_ψ: mean over the last 5 s; "
            "min distance: the smallest over all episodes; "
            f"near collision: two robots closer than {near_distance:g} m.\n")
    return "\n".join(lines) + "\n" + note


def run(args: argparse.Namespace) -> int:
    from ..evaluation import evaluate
    from ..policies.hybrid import HybridPolicy
    from ..render.stats import plot_study
    from ..reporting import prepare_output_dir, summary_record, write_episodes_csv, write_json, write_rows_csv

    base = opt.config_from_options(args)
    cells = [(n, init, dt) for dt in sorted(args.sweep_dt, reverse=True)  # coarse dt first: results come early
             for init in args.sweep_init for n in args.sweep_n_agents]
    configs = [base.replace(n_agents=n, init=init, dt=dt) for n, init, dt in cells]  # all checked first
    out = prepare_output_dir(args.out, STUDY_FILES + (("cells",) if args.fresh else ()))
    rows: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    for i, ((n, init, dt), config) in enumerate(zip(cells, configs), 1):
        name = cell_name(n, init, dt)
        cell_dir = out / "cells" / name
        rec = None if args.fresh else _reusable(cell_dir / "summary.json", config, args.seed, args.episodes,
                                                args.near_distance)
        if rec is None:
            policy = HybridPolicy(config, warn=False)  # the paper's k1: known, reported
            ev = evaluate(policy, config, args.episodes, args.seed, batch_size=args.batch_size,
                          near_distance=args.near_distance, progress=not args.quiet,
                          progress_desc=f"[{i}/{len(cells)}] {name}")
            ev.meta["policy"] = "hybrid"
            write_episodes_csv(ev, cell_dir / "episodes.csv")
            write_json(summary_record(ev), cell_dir / "summary.json")
            rec = json.loads((cell_dir / "summary.json").read_text())  # as stored: NaN → null, like a reused cell
            how = f"{ev.wall_time:.0f} s"
        else:
            how = "reused"
        row = study_row(n, init, dt, rec)
        rows.append(row)
        print(f"[{i}/{len(cells)}] {name}: converged {row['success_rate']:.1%} (tol), "
              f"{row['success_rate_fine']:.1%} (tol_fine), median t_conv {_fmt(row['convergence_time_median'])} s "
              f"[{how}]", flush=True)
    rows.sort(key=lambda r: (r["n_agents"], r["init"], r["dt"]))
    write_rows_csv(rows, out / "study.csv", STUDY_COLUMNS)
    md = markdown_table(rows, base.episode_time, args.near_distance)
    (out / "study.md").write_text(md)
    plot_study(rows, out / "study.png")
    print(md)
    print(f"study: {len(cells)} cells in {time.perf_counter() - t_start:.0f} s; wrote {out / 'study.csv'}, "
          f"{out / 'study.md'}, {out / 'study.png'}")
    return 0
