"""Learned policies across the world models, on held-out test starts (the tables and the figure of
README's learned-policy section).

    python baselines/evaluate_robust.py headline --model runs/warm_s0/best --model ... --out runs/headline
    python baselines/evaluate_robust.py sweep --model baselines/models/ppo_world --out runs/sweep \\
        --merge docs/robustness/robustness.csv --figure docs/rl/robustness_learned.png

``headline``: every model (as its run directory says: with its safety filter when config.json has
one; ``--no-filter`` also evaluates it bare, ``--filter`` also with the default filter) under the
conditions of the issue's goals at n = 5 (ideal; noise σ 0.03 and 0.1; the target at 0.3 m/s,
constant and random walk; a robot vanishing; a robot stalling, detected), plus the ideal world
at other team sizes. ``sweep``: the robustness study's noise and target-speed sweeps for the
models, merged with the rows of an earlier ``enclosing-env robustness`` CSV (the scripted laws,
same seed and starts) into one table and the figure of success against σ and against speed.

Every cell: ``evaluate`` on the test split of ``--seed`` (7: held out from every training run),
60 s episodes from in-D0 starts, truth at physics resolution (h = 0.01 s), success held through
the final 5 s at tolerance 0.05 (and 0.01).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

from enclosing_env.policies.onboard import Estimator, SafetyFilter
from enclosing_env.reporting import markdown_table, write_rows_csv
from enclosing_env.robustness import ROW_KEYS, Condition, conditions, headline, plot, run_study
from enclosing_env.training.sb3 import SB3Policy, check_held_out, load_controller
from enclosing_env.training.task import evaluation_config

STALL_DETECT = Condition("stall detect", "failure", 1.0,
                         {"failures": {"mode": "stall", "count": 1, "time": (20.0, 30.0), "detect": True}}, "stall")

HEADLINE_TABLE = (
    ("policy", "policy", "{}"), ("n", "n", "{}"), ("condition", "condition", "{}"),
    ("success 0.05", "success_rate", "{:.1%}"), ("success 0.01", "success_rate_fine", "{:.1%}"),
    ("median t_conv (s)", "convergence_time_median", "{:.1f}"),
    ("steady max\\|y_e\\| (m)", "steady_y_error_mean", "{:.3f}"),
    ("min distance (m)", "min_distance_min", "{:.3f}"), ("pair < 0.05 m", "pair_below_5cm_rate", "{:.1%}"),
    ("D0 exit", "d0_exit_rate", "{:.1%}"), ("Z0 entry", "z0_entry_rate", "{:.1%}"),
    ("re-formation median (s)", "reformation_time_median", "{:.1f}"),
)


def entries(models: list[str], seed: int, bare: bool, filtered: bool,
            filter_only: bool = False, estimator: dict[str, Any] | None = None,
            filter_params: dict[str, Any] | None = None) -> list[tuple[str, Any, Any]]:
    out = []
    for m in models:
        name = Path(m).name if Path(m).name != "best" else Path(m).parent.name
        ctrl = load_controller(m)
        check_held_out(ctrl.run_meta, seed)
        if filter_only and not isinstance(ctrl, (SafetyFilter, Estimator)):
            ctrl, name = _filtered(ctrl, filter_params), f"{name} + filter"
            if estimator is None:
                out.append((name, ctrl))
                continue
        if estimator is not None:  # the controller behind an onboard estimator with these parameters
            est = Estimator(ctrl, ctrl.train_config, **estimator)
            est.train_config = est.config  # type: ignore[attr-defined]
            out.append((f"{name} + estimator {json.dumps(estimator, separators=(',', ':'))}", est))
            continue
        out.append((name, ctrl))
        if bare and isinstance(ctrl, SafetyFilter):
            out.append((f"{name} (no filter)", ctrl.inner))
        if filtered and not isinstance(ctrl, SafetyFilter):
            out.append((f"{name} + filter", _filtered(ctrl)))
    return [(label, lambda cfg, p=p: p, getattr(p, "train_config", None) or p.config) for label, p in out]


def _filtered(pol: SB3Policy, params: dict[str, Any] | None = None) -> SafetyFilter:
    f = SafetyFilter(pol, pol.train_config, **(params or {}))
    f.train_config = f.config  # type: ignore[attr-defined]
    return f


def _base(own: Any, n: int) -> Any:
    return evaluation_config(own, init="in_range", max_time=60.0, n_agents=n)


def run_headline(args: argparse.Namespace) -> list[dict[str, Any]]:
    ents = entries(args.model, args.seed, args.no_filter, args.filter, args.filter_only, args.estimator,
                   args.filter_params)
    conds = conditions(noise=(0.03, 0.1), dropout=(), speeds=(0.3,), kinds=("constant", "random_walk"), actuator=0.0)
    conds = [c for c in conds if c.name != "stall 1"] + [STALL_DETECT]
    if args.only_ideal:
        conds = conds[:1]
    rows = []
    for label, factory, own in ents:
        for n, cs in [(5, conds)] + [(n, conds[:1]) for n in args.sizes]:
            base = _base(own, n)
            for r in run_study([(label, factory, base)], base, [base.dt], cs, args.episodes, args.seed,
                               log=lambda s: print(s, flush=True)):
                rows.append({**r, "n": n})
    return rows


def run_sweep(args: argparse.Namespace) -> list[dict[str, Any]]:
    ents = entries(args.model, args.seed, args.no_filter, args.filter, args.filter_only, args.estimator,
                   args.filter_params)
    conds = conditions(noise=args.noise, dropout=(), speeds=args.speeds, kinds=("constant", "random_walk"),
                       actuator=0.0)
    conds = [c for c in conds if c.family != "failure"]
    rows = []
    for label, factory, own in ents:
        base = _base(own, 5)
        rows += run_study([(f"learned ({label})", factory, base)], base, [base.dt], conds, args.episodes, args.seed,
                          log=lambda s: print(s, flush=True))
    return rows


def _read(path: str) -> list[dict[str, Any]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k not in ("policy", "condition", "family", "kind"):
                r[k] = float(v) if v not in ("", "nan") else math.nan
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("headline", "sweep"))
    p.add_argument("--model", action="append", required=True, help="a trained run directory; repeatable")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--sizes", type=int, nargs="*", default=[3, 8, 12, 30], help="headline: team sizes, ideal world")
    p.add_argument("--no-filter", action="store_true", help="also evaluate a filtered model without its filter")
    p.add_argument("--filter", action="store_true", help="also evaluate an unfiltered model with the default filter")
    p.add_argument("--filter-only", action="store_true",
                   help="evaluate an unfiltered model only with the default filter")
    p.add_argument("--only-ideal", action="store_true", help="headline: the ideal world only")
    p.add_argument("--filter-params", type=json.loads, default=None, metavar="JSON",
                   help="the safety filter's parameters for --filter/--filter-only (e.g. '{\"d_min\": 0.45}')")
    p.add_argument("--estimator", type=json.loads, default=None, metavar="JSON",
                   help='evaluate each model behind policies.onboard.Estimator with these parameters '
                        '(e.g. \'{"accel": 0.5}\'), instead of as its run directory says')
    p.add_argument("--noise", type=float, nargs="*", default=[0.003, 0.01, 0.03, 0.1], help="sweep: noise σ")
    p.add_argument("--speeds", type=float, nargs="*", default=[0.1, 0.3, 1.0], help="sweep: target speeds (m/s)")
    p.add_argument("--merge", default=None, help="sweep: a robustness.csv whose rows (other policies) join the table")
    p.add_argument("--keep", nargs="*", default=["hybrid", "hybrid_smooth", "learned (ppo_n5)"],
                   help="sweep: the policies of --merge to keep")
    p.add_argument("--figure", default=None, help="sweep: write the figure here")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.what == "headline":
        rows = run_headline(args)
        write_rows_csv(rows, out / "headline.csv", ("n",) + ROW_KEYS)
        md = markdown_table(rows, HEADLINE_TABLE)
    else:
        rows = run_sweep(args)
        if args.merge:
            keep = [r for r in _read(args.merge) if r["policy"] in args.keep
                    and r["family"] in ("ideal", "noise", "target") and r["kind"] in ("", "constant", "random_walk")]
            rows = keep + rows
        write_rows_csv(rows, out / "sweep.csv", ROW_KEYS)
        md = headline([r for r in rows if r["family"] in ("ideal", "noise", "target")])
        if args.figure:
            plot([r for r in rows if r["family"] in ("ideal", "noise", "target")], args.figure)
    md += (f"\n{args.episodes} episodes per cell (seed {args.seed}, test split), 60 s from in-D0 starts; "
           "success held through the final 5 s; safety at physics resolution.\n")
    (out / f"{args.what}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
