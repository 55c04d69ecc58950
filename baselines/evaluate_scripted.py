"""Scripted-baseline evaluation: the paper's hybrid law (or random / zero / module:callable) over
many episodes. A thin wrapper over ``enclosing-env evaluate`` — same options, same code, same files.

    python baselines/evaluate_scripted.py --policy hybrid --episodes 200 --out runs/hybrid
"""

from __future__ import annotations

import argparse
import sys

from enclosing_env.commands import evaluate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="evaluate_scripted.py", description=evaluate.HELP)
    evaluate.configure(parser)
    return evaluate.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
