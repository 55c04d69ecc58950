"""``enclosing-env leaderboard``: every registered controller (and any learned models given)
under every world-model family (ideal, noisy, dropout, the target moving at 0.3 m/s in each way,
actuator noise, a robot vanishing, a robot stalling), at n = 3, 5, 8, 12, on the same held-out
starts.

Writes ``leaderboard.csv``, ``leaderboard.md`` and ``leaderboard.png`` to ``--out``. ``--quick``
is a smoke test of every row (n = 3, 2 episodes of 8 s); ``--address`` spreads the cells over a
Ray cluster (one task per cell), with the same rows as a local run. The base configuration comes
from the shared config flags (default: in-range starts, 60 s, dt 0.05); every cell overrides its
team size and its world model.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import _options as opt

HELP = "leaderboard: every controller x world-model family x team size, on the same starts"

#: The files this command writes (removed from --out before a run).
FILES = ("leaderboard.csv", "leaderboard.md", "leaderboard.png")

_DEFAULTS = {"init": "in_range", "max_time": 60.0}

#: The columns of the best-controller table.
WINNER_COLUMNS = (("n", "n", "{}"), ("condition", "condition", "{}"), ("controller", "policy", "{}"),
                  ("success 0.01", "success_rate_fine", "{:.0%}"), ("success 0.05", "success_rate", "{:.0%}"),
                  ("pair < 0.1 m", "pair_below_10cm_rate", "{:.0%}"),
                  ("not told apart at tol 0.05 (Fisher p >= 0.05)", "tied", "{}"))
#: The same, ranked by safe success (``leaderboard.winners(key="safe_success_rate")``).
SAFE_WINNER_COLUMNS = (WINNER_COLUMNS[:3] + (("safe success 0.05", "safe_success_rate", "{:.0%}"),)
                       + WINNER_COLUMNS[3:-1] + (("not told apart in safe success (Fisher p >= 0.05)", "tied", "{}"),))


@dataclass(frozen=True)
class Learned:
    """A trained SB3 run directory as a leaderboard entry: evaluated in its training
    configuration (observations, dt, physical actions) with the cell's team size, starts,
    episode length and world model. Loaded where the cell runs (the directory must be readable
    there)."""

    model_dir: str

    @property
    def label(self) -> str:
        return f"learned ({Path(self.model_dir).name})"

    def _policy(self) -> Any:
        from ..training.sb3 import load_controller

        return load_controller(self.model_dir)

    def cell_config(self, config: Any) -> Any:
        from ..training.task import evaluation_config

        train = self._policy().train_config
        world = {k: getattr(config, k) for k in ("target_motion", "sensor_noise", "actuator_noise", "failures")}
        # the model reads only the observation groups it was trained on
        return evaluation_config(train, init=config.init, max_time=config.max_time, n_agents=config.n_agents, **world)

    def build(self, config: Any) -> Any:
        return self._policy()


def configure(p: argparse.ArgumentParser) -> None:
    from ..leaderboard import EPISODES, TEAM_SIZES

    p.add_argument("--policy", action="append", default=None,
                   help="a registered policy name or module:callable; repeat for several (default: every "
                        "registered controller but random and zero)")
    p.add_argument("--model", action="append", default=[],
                   help="a trained SB3 run directory (e.g. baselines/models/ppo_n5); repeatable")
    p.add_argument("--n", type=opt.positive_int, nargs="+", default=None,
                   help=f"team sizes (default: {' '.join(map(str, TEAM_SIZES))})")
    p.add_argument("--episodes", type=opt.positive_int, default=None,
                   help=f"episodes per cell (default: {EPISODES}; 2 with --quick)")
    p.add_argument("--seed", type=opt.nonneg_int, default=7,
                   help="root seed of the test starts (7: never used to tune a controller or train a policy)")
    p.add_argument("--kind", nargs="+", default=None,
                   help="target motion kinds of the moving rows (default: constant random_walk circle evasive)")
    p.add_argument("--speed", type=opt.positive_float, default=None,
                   help="moving target speed, m/s (default: 0.3, the moving preset's)")
    p.add_argument("--quick", action="store_true",
                   help="a smoke test of every row: n = 3, 2 episodes of 8 s per cell (unless --n/--episodes/"
                        "--max-time say)")
    p.add_argument("--address", default=None,
                   help="a Ray cluster to run the cells on, one task per cell ('auto', 'ray://HOST:10001', "
                        "or 'local' to start one here); the same rows as a local run")
    p.add_argument("--batch-size", type=opt.positive_int, default=1000, help="episodes simulated at once")
    p.add_argument("--merge", default=None, metavar="CSV",
                   help="an earlier leaderboard.csv (same seed, episodes and base configuration) whose rows join "
                        "this run's; without --policy, only the --model rows are computed")
    opt.add_out(p, "runs/leaderboard")
    opt.add_quiet(p)
    opt.add_config_options(p, defaults=_DEFAULTS)


def default_policies() -> list[str]:
    from ..policies.registry import available_policies

    return [p for p in available_policies() if p not in ("random", "zero")]


def _read_rows(path: str, episodes: int) -> list[dict[str, Any]]:
    """The rows of an earlier leaderboard.csv, typed; ``ValueError`` if it is not one or its
    episode count differs from this run's."""
    import csv
    import math

    from ..leaderboard import ROW_KEYS

    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as err:
        raise ValueError(f"--merge {path!r} cannot be read ({err})") from None
    if not rows or set(ROW_KEYS) - set(rows[0]):
        raise ValueError(f"--merge {path!r} is not a leaderboard.csv (columns {sorted(ROW_KEYS)})")
    text = ("policy", "condition", "family", "kind")
    out = []
    for r in rows:
        row: dict[str, Any] = {}
        for k in ROW_KEYS:
            v = r[k]
            row[k] = v if k in text else (int(float(v)) if k in ("n", "episodes") else
                                          (float(v) if v not in ("", "nan") else math.nan))
        out.append(row)
    bad = sorted({r["episodes"] for r in out} - {episodes})
    if bad:
        raise ValueError(f"--merge {path!r} has cells of {bad} episodes, this run {episodes}: give --episodes "
                         f"{bad[0]} to merge them")
    return out


def _merge(previous: list[dict[str, Any]], new: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Earlier rows and this run's, ordered by n, then condition (the earlier order), then
    policy; a policy computed again replaces its earlier rows."""
    fresh = {r["policy"] for r in new}
    rows = [r for r in previous if r["policy"] not in fresh] + list(new)
    ns = list(dict.fromkeys(r["n"] for r in rows))
    conds = list(dict.fromkeys(r["condition"] for r in rows))
    pols = list(dict.fromkeys(r["policy"] for r in rows))
    return sorted(rows, key=lambda r: (ns.index(r["n"]), conds.index(r["condition"]), pols.index(r["policy"])))


def run(args: argparse.Namespace) -> int:
    from ..leaderboard import (
        EPISODES,
        QUICK,
        ROW_KEYS,
        TEAM_SIZES,
        Registered,
        condition_config,
        families,
        markdown,
        plot,
        run_leaderboard,
        summary_markdown,
        winners,
    )
    from ..reporting import markdown_table, prepare_output_dir, write_rows_csv
    from ..robustness import TARGET_KINDS

    defaults = dict(_DEFAULTS)
    if args.quick:
        defaults["max_time"] = QUICK["max_time"]
    base = opt.config_from_options(args, defaults=defaults)
    ns = args.n or (QUICK["ns"] if args.quick else TEAM_SIZES)
    episodes = args.episodes or (QUICK["episodes"] if args.quick else EPISODES)
    conds = families(kinds=tuple(args.kind) if args.kind else TARGET_KINDS, speed=args.speed,
                     failure_time=(base.episode_time / 3.0, base.episode_time / 2.0))
    for n in ns:  # every cell's world is valid (e.g. --kind) before anything is written
        for c in conds:
            condition_config(base, n, c)
    if args.address is not None:
        opt.check_ray_address(args.address)  # an unreachable cluster fails here, not after a long wait
    previous = _read_rows(args.merge, episodes) if args.merge else []
    specs = args.policy if args.policy else ([] if args.merge else default_policies())
    entries: list[Any] = [Registered(spec, seed=args.seed) for spec in specs]
    for e in entries:  # a bad spec fails before anything runs
        e.build(e.cell_config(base))
    for model_dir in args.model:
        opt.check_model_dir(model_dir)  # before the learner (torch, SB3) is imported
        learned = Learned(model_dir)
        learned._policy()  # ValueError naming the directory if it holds no model
        entries.append(learned)
    out = prepare_output_dir(args.out, FILES)  # before simulating: a bad --out fails at once
    t0 = time.perf_counter()
    rows = run_leaderboard(entries, base, ns, conds, episodes, args.seed, address=args.address,
                           batch_size=args.batch_size, log=None if args.quiet else (lambda s: print(s, flush=True)))
    wall = time.perf_counter() - t0
    done = f"{len(rows)} cells in {wall:.0f} s"
    if previous:
        done = f"{len(rows)} cells computed in {wall:.0f} s, the others merged from {args.merge}"
        rows = _merge(previous, rows)
    write_rows_csv(rows, out / "leaderboard.csv", ROW_KEYS)
    md = ("## Success at tol 0.01, held for the final 5 s\n" + summary_markdown(rows)
          + "\n## Success at tol 0.05\n" + summary_markdown(rows, "success_rate")
          + "\n## Safe success at tol 0.05: succeeded with no pair closer than 0.05 m, no D0 exit, no Z0 entry\n"
          + summary_markdown(rows, "safe_success_rate")
          + "\n## Share of episodes with a pair closer than 0.1 m\n" + summary_markdown(rows, "pair_below_10cm_rate")
          + "\n## Best controller per cell\n\n"
          + markdown_table(winners(rows), WINNER_COLUMNS)
          + "\n## Best controller per cell, counting only the safe successes\n\n"
          + markdown_table(winners(rows, key="safe_success_rate"), SAFE_WINNER_COLUMNS)
          + "\n## All figures\n" + markdown(rows, episodes, base.max_time, base.dt)
          + f"\n{len(rows)} cells ({done}; seed {args.seed}).\n")
    (out / "leaderboard.md").write_text(md)
    plot(rows, out / "leaderboard.png")
    if not args.quiet:
        print(md)
    print(f"leaderboard: {len(rows)} cells ({done}); wrote " + ", ".join(str(out / f) for f in FILES))
    return 0
