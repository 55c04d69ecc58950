"""``enclosing-env leaderboard``: a thin alias of ``enclosing-env bench --leaderboard`` — every
published row of the EnclosingBench leaderboard on ``--split`` (default: test), then the pages
(docs/protocol.md). The per-family leaderboard of earlier versions is retired (CHANGELOG)."""

from __future__ import annotations

import argparse

from . import _options as opt

HELP = "leaderboard: every published EnclosingBench row on the test split, then the pages (= bench --leaderboard)"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--split", default="test", help="train, validation or test (reporting)")
    p.add_argument("--tasks", default=None, help="comma-separated task names (default: every task of --split)")
    p.add_argument("--episodes", type=opt.positive_int, default=None,
                   help="episodes per task and run (default: each task's own)")
    p.add_argument("--quick", action="store_true", help="4 episodes per task (a smoke run)")
    p.add_argument("--workers", type=opt.positive_int, default=2, help="local worker processes")
    p.add_argument("--address", default=None, help="a Ray cluster ('local', 'auto', 'HOST:PORT')")
    opt.add_out(p, "runs/leaderboard")
    opt.add_quiet(p)


def run(args: argparse.Namespace) -> int:
    from . import bench

    args = argparse.Namespace(**vars(args), entry=None, list=False, merge=None, leaderboard=True, wrap=None,
                              wrap_params=None, seeds=None)
    return bench.run(args)
