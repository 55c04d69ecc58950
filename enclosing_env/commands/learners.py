"""``enclosing-env learners``: the committed learner families (``training.learners``), their budgets
and validation learning curves over seeds — docs/rl/learners.md and its figure."""

from __future__ import annotations

import argparse

from . import _options as opt

HELP = "learners: the committed learner families' budgets and validation learning curves over seeds"

#: What the command writes into --out.
FILES = ("learners.md", "learning_curves.png")


def configure(p: argparse.ArgumentParser) -> None:
    opt.add_out(p, "runs/learners_page")


def run(args: argparse.Namespace) -> int:
    from ..reporting import prepare_output_dir
    from ..training.learners import committed, page, plot_curves

    families = committed()
    if not families:
        raise ValueError("no committed learner family in baselines/models (training.learners.LEARNERS)")
    out = prepare_output_dir(args.out, FILES)
    plot_curves(families, out / FILES[1])
    (out / FILES[0]).write_text(page(families, FILES[1]))
    print(f"learners: {len(families)} families; wrote {out / FILES[0]}, {out / FILES[1]}")
    return 0
