"""``enclosing-env bench``: the benchmark protocol (docs/protocol.md).

    enclosing-env bench --list [--split S]                 the tasks
    enclosing-env bench ENTRY [--split test] [--out DIR]   one entry's results file
    enclosing-env bench --merge FILE... --out DIR          the leaderboard from results files
    enclosing-env bench --leaderboard [--out DIR]          every published row, then the leaderboard

ENTRY is a registered controller, ``module:callable`` or a trained model directory;
``--wrap estimator,safety_filter`` puts components around it (a model directory keeps its
config.json's own unless ``--wrap`` says otherwise; ``--wrap none`` is bare).
"""

from __future__ import annotations

import argparse
import shlex
import time
from pathlib import Path
from typing import Any

from . import _options as opt
from ._budget import budget

HELP = "bench: the EnclosingBench protocol (tasks, one entry's results file, the leaderboard)"

#: ``--quick``: episodes per task (the horizon stays the task's, so slow laws still converge).
QUICK_EPISODES = 4


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("entry", nargs="?", default=None,
                   help="a registered controller, module:callable or a trained model directory")
    p.add_argument("--list", action="store_true", help="print the tasks of --split and exit")
    p.add_argument("--split", default="test", help="train, validation or test (reporting)")
    p.add_argument("--wrap", default=None,
                   help="components around the controller: safety_filter, estimator (comma-separated), or none")
    p.add_argument("--wrap-params", default=None, metavar="JSON",
                   help='component parameters, e.g. \'{"estimator": {"speedup": 1.0}}\'')
    p.add_argument("--tasks", default=None, help="comma-separated task names (default: every task of --split)")
    p.add_argument("--episodes", type=opt.positive_int, default=None,
                   help="episodes per task and run (default: each task's own)")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="training seeds of a model entry to pool (default: all of its replicas)")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_EPISODES} episodes per task (a smoke run; its results do not merge with full ones)")
    p.add_argument("--workers", type=opt.positive_int, default=1, help="local worker processes")
    p.add_argument("--address", default=None,
                   help="a Ray cluster ('local' starts one here, 'auto', 'HOST:PORT'); the same file as a local run")
    p.add_argument("--merge", nargs="+", default=None, metavar="FILE",
                   help="results files to build the leaderboard from")
    p.add_argument("--leaderboard", action="store_true",
                   help="evaluate every published leaderboard row, then build the leaderboard")
    opt.add_out(p, "runs/bench", "output directory")
    opt.add_quiet(p)


def _command(argv: list[str]) -> str:
    return "enclosing-env " + " ".join(shlex.quote(a) for a in argv)


def _print_tasks(split: str) -> None:
    from ..experiments import protocol
    from ..reporting import markdown_table

    cols = (("task", "task", "{}"), ("family", "family", "{}"), ("n", "n", "{}"), ("world", "world", "{}"),
            ("dt (s)", "dt", "{}"), ("horizon (s)", "horizon", "{:g}"), ("episodes", "episodes", "{}"),
            ("splits", "splits", "{}"), ("new in test", "novel", "{}"))
    print(f"{protocol.VERSION} ({protocol.fingerprint()[:12]}), split {split!r}: "
          f"{protocol.describe(split)[0]['starts']}")
    print(markdown_table(protocol.describe(split), cols))


def _file_name(entry_name: str, split: str) -> str:
    safe = "".join(c if c.isalnum() or c in "+-_." else "_" for c in entry_name)
    return f"{safe}.{split}.json"


def evaluate_entry(text: str, split: str, wrap: str | None, wrap_params: str | None, task_names: list[str] | None,
                   episodes: int | None, seeds: list[int] | None, workers: int, address: str | None,
                   command: str, log: Any = None) -> dict[str, Any]:
    """The results document of one entry (``bench ENTRY``'s work, without the files)."""
    from ..experiments import protocol, results
    from ..experiments.bench import Job, check_reachable, run_jobs
    from ..training.entries import resolve

    chosen = protocol.tasks(split, task_names)
    if address is not None:
        check_reachable(address)
    entry, training, runs = resolve(text, wrap, wrap_params, seeds)
    jobs = [Job(run, t, split, episodes or t.episodes) for run in runs for t in chosen]
    records = run_jobs(jobs, address=address, workers=workers, log=log)
    return results.build(entry, training, split, records, command)


def run(args: argparse.Namespace) -> int:
    from ..experiments import protocol

    protocol.check_split(args.split)
    modes = [m for m, on in (("--list", args.list), ("ENTRY", args.entry is not None), ("--merge", args.merge),
                             ("--leaderboard", args.leaderboard)) if on]
    if len(modes) != 1:
        raise ValueError(f"give exactly one of ENTRY, --list, --merge or --leaderboard (got {modes or 'none'})")
    if args.list:
        _print_tasks(args.split)
        return 0
    if args.merge:
        return _merge(args.merge, args.out)
    names = [t.strip() for t in args.tasks.split(",") if t.strip()] if args.tasks else None
    protocol.tasks(args.split, names)  # a bad task name fails before anything runs
    episodes = QUICK_EPISODES if args.quick else args.episodes
    if budget() == "tiny":  # a token run (tests of the docs): one task, two episodes, two rows
        names = names or [protocol.tasks(args.split)[0].name]
        episodes = min(episodes or 2, 2)
    log = None if args.quiet else (lambda s: print(s, flush=True))
    if args.leaderboard:
        return _leaderboard(args, names, episodes, log)
    from ..experiments import results
    from ..reporting import prepare_output_dir

    out = Path(args.out)
    t0 = time.perf_counter()
    doc = evaluate_entry(args.entry, args.split, args.wrap, args.wrap_params, names, episodes, args.seeds,
                         args.workers, args.address, _command(args.argv), log)
    out = prepare_output_dir(out)
    path = results.write(doc, out / _file_name(doc["entry"]["name"], args.split))
    a = doc["aggregate"]["iqm_safe_success_all"]
    wall = time.perf_counter() - t0
    print(f"bench: {doc['entry']['name']} on {len(doc['tasks'])} {args.split} tasks in {wall:.0f} s: "
          f"IQM safe success {100 * a['value']:.0f} % [{100 * a['ci'][0]:.0f}, {100 * a['ci'][1]:.0f}]; wrote {path}")
    return 0


def _merge(files: list[str], out_dir: str, note: str = "") -> int:
    from ..experiments import leaderboard, results
    from ..reporting import prepare_output_dir

    docs = [(Path(f).name, results.read(f)) for f in files]
    results.check_mergeable(docs)
    out = prepare_output_dir(out_dir, leaderboard.FILES)
    paths = leaderboard.pages(docs, out, note)
    print(leaderboard.headline(docs))
    print(f"bench: leaderboard of {len(docs)} entries; wrote " + ", ".join(str(p) for p in paths))
    return 0


def _leaderboard(args: argparse.Namespace, names: list[str] | None, episodes: int | None, log: Any) -> int:
    from ..experiments import leaderboard, results
    from ..reporting import prepare_output_dir

    if args.address is not None:
        from ..experiments.bench import check_reachable

        check_reachable(args.address)  # before anything is written
    out = prepare_output_dir(Path(args.out), leaderboard.FILES)
    res_dir = out / "results"
    res_dir.mkdir(exist_ok=True)
    files = []
    t0 = time.perf_counter()
    for entry, wrap, params in leaderboard.rows()[:2] if budget() == "tiny" else leaderboard.rows():
        t1 = time.perf_counter()
        cmd = ["bench", entry, "--split", args.split, "--wrap", wrap]
        if params:
            cmd += ["--wrap-params", params]
        doc = evaluate_entry(entry, args.split, wrap, params, names, episodes, None, args.workers, args.address,
                             _command(cmd), None)
        path = results.write(doc, res_dir / _file_name(doc["entry"]["name"], args.split))
        files.append(str(path))
        a = doc["aggregate"]["iqm_safe_success_all"]
        if log is not None:
            log(f"{doc['entry']['name']}: IQM safe success {100 * a['value']:.0f} % "
                f"({time.perf_counter() - t1:.0f} s)")
    wall = time.perf_counter() - t0
    note = (f"Computed by `{_command(args.argv)}` in {wall / 60:.1f} min ({args.workers} worker(s)"
            + (f", Ray at {args.address}" if args.address else "") + ").")
    return _merge(files, str(out), note)
