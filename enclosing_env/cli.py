"""The ``enclosing-env`` console script. Subcommands live in ``enclosing_env.commands``."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from . import commands


def _commands() -> dict[str, str]:
    return {m.name: f"{commands.__name__}.{m.name}" for m in pkgutil.iter_modules(commands.__path__)
            if not m.name.startswith("_")}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    parser = argparse.ArgumentParser(prog="enclosing-env", description="Cooperative target enclosing benchmark")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    mods = {}
    for name, modname in sorted(_commands().items()):
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.configure(p)
        mods[name] = mod
    return parser, mods


def main(argv: Sequence[str] | None = None) -> int:
    parser, mods = build_parser()
    args = parser.parse_args(argv)
    return int(mods[args.command].run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
