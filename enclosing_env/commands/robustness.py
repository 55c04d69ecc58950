"""``enclosing-env robustness``: the robustness study — policies × control periods × world
models (noise σ, dropout, each target-motion kind × speed, actuator noise, one failure of each
mode), the same held-out starts and the same world-model draws in every cell.

Writes ``robustness.csv`` and ``robustness.md`` (one row per cell), ``headline.md`` (compact
tables: success against each world model, steady radial error against target speed, the
smallest distance) and ``robustness.png`` to ``--out``. The base
configuration comes from the shared config flags (``--preset``, ``--set``, …; default: in-range
starts, 60 s); every cell overrides its control period and its world model.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path
from typing import Any

from . import _options as opt

HELP = "robustness study: policies x dt x world models (noise, dropout, moving target, actuators, failures)"

#: The files this command writes (removed from --out before a run).
FILES = ("robustness.csv", "robustness.md", "headline.md", "robustness.png")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", action="append", default=None,
                   help="a registered policy name or module:callable; repeat for several (default: hybrid)")
    p.add_argument("--model", action="append", default=[],
                   help="a trained SB3 run directory (e.g. baselines/models/ppo_n5); repeatable")
    p.add_argument("--episodes", type=opt.positive_int, default=100, help="episodes per cell")
    p.add_argument("--seed", type=opt.nonneg_int, default=7,
                   help="root seed of the test starts (7: held out from every run behind the committed policy)")
    p.add_argument("--sweep-dt", type=opt.positive_float, nargs="+", default=[0.01, 0.1], help="control periods")
    p.add_argument("--sweep-noise", type=float, nargs="*", default=None,
                   help="sensor noise levels σ (m and rad alike; default 0.003 0.01 0.03 0.1)")
    p.add_argument("--sweep-dropout", type=float, nargs="*", default=None, help="dropout levels (default 0.1 0.3)")
    p.add_argument("--sweep-speed", type=float, nargs="*", default=None,
                   help="target speeds in m/s (default 0.1 0.3 1.0)")
    p.add_argument("--sweep-kind", nargs="*", default=None,
                   help="target motion kinds (default constant random_walk circle evasive)")
    p.add_argument("--batch-size", type=opt.positive_int, default=1000, help="episodes simulated at once")
    opt.add_out(p, "runs/robustness")
    opt.add_quiet(p)
    opt.add_config_options(p, defaults={"init": "in_range", "max_time": 60.0})


def run(args: argparse.Namespace) -> int:
    from ..policies.registry import make_policy, with_required_extras
    from ..reporting import prepare_output_dir, write_rows_csv
    from ..robustness import (
        DROPOUT_LEVELS,
        NOISE_LEVELS,
        ROW_KEYS,
        TARGET_KINDS,
        TARGET_SPEEDS,
        conditions,
        headline,
        markdown,
        plot,
        run_study,
    )

    for model_dir in args.model:  # before the learner (torch, SB3) is imported: a bad directory fails at once
        opt.check_model_dir(model_dir)
    base = opt.config_from_options(args, defaults={"init": "in_range", "max_time": 60.0})
    conds = conditions(noise=NOISE_LEVELS if args.sweep_noise is None else args.sweep_noise,
                       dropout=DROPOUT_LEVELS if args.sweep_dropout is None else args.sweep_dropout,
                       speeds=TARGET_SPEEDS if args.sweep_speed is None else args.sweep_speed,
                       kinds=TARGET_KINDS if args.sweep_kind is None else tuple(args.sweep_kind),
                       failure_time=(base.episode_time / 3.0, base.episode_time / 2.0))
    for c in conds:  # every cell's configuration is valid before anything runs
        for dt in args.sweep_dt:
            base.replace(dt=dt, **c.overrides)
    entries: list[Any] = []
    for spec in args.policy or ["hybrid"]:
        own = with_required_extras(base, spec)  # e.g. moving_target reads the measured rates
        with warnings.catch_warnings():  # the paper's k1 is 0.17 % over its bound: documented
            warnings.simplefilter("ignore", UserWarning)
            make_policy(spec, own)  # a bad spec fails before anything runs
        entries.append((spec, lambda cfg, spec=spec: make_policy(spec, cfg, seed=args.seed), own))
    for model_dir in args.model:
        from ..training.sb3 import check_held_out, load_controller
        from ..training.task import evaluation_config

        learned = load_controller(model_dir)  # ValueError naming the directory if it holds no model
        check_held_out(learned.run_meta, args.seed)
        own = evaluation_config(learned.train_config, init=base.init, max_time=base.max_time, n_agents=base.n_agents)
        entries.append((f"learned ({Path(model_dir).name})", lambda cfg, p=learned: p, own))
    out = prepare_output_dir(args.out, FILES)  # before simulating: a bad --out fails at once
    t0 = time.perf_counter()
    rows = run_study(entries, base, args.sweep_dt, conds, args.episodes, args.seed, batch_size=args.batch_size,
                     progress=not args.quiet, log=lambda s: print(s, flush=True))
    write_rows_csv(rows, out / "robustness.csv", ROW_KEYS)
    md = markdown(rows, args.episodes, base.max_time)
    (out / "robustness.md").write_text(md)
    head = headline(rows)
    (out / "headline.md").write_text(head)
    plot(rows, out / "robustness.png")
    print(md)
    print(head)
    print(f"robustness: {len(rows)} cells in {time.perf_counter() - t0:.0f} s; wrote "
          + ", ".join(str(out / f) for f in FILES))
    return 0
