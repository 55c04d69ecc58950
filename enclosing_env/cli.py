"""The ``enclosing-env`` console script (also ``python -m enclosing_env``). Subcommands live in
``enclosing_env.commands``; the options they have in common in ``commands._options``.

A user error — a bad value, a file that cannot be written, a policy that cannot be built — is
reported as one line, ``enclosing-env CMD: error: …``, with exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import warnings
from collections.abc import Sequence

from . import commands
from .commands._budget import apply_budget

PROG = "enclosing-env"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default; an option whose help already says "(default: …)" (config
    flags, from the command's preset; None meaning something else) keeps its own words."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        return text if "(default:" in text else super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line too (the usage is in ``--help``)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _commands() -> dict[str, str]:
    return {m.name: f"{commands.__name__}.{m.name}" for m in pkgutil.iter_modules(commands.__path__)
            if not m.name.startswith("_")}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    parser = _Parser(prog=PROG, description="Cooperative target enclosing benchmark")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    mods = {}
    for name, modname in sorted(_commands().items()):
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP, formatter_class=_HelpFormatter)
        mod.configure(p)
        mods[name] = mod
    return parser, mods


def error(command: str, message: str) -> int:
    """Print ``enclosing-env COMMAND: error: message`` on stderr; returns the exit status 2."""
    print(f"{PROG} {command}: error: {message}", file=sys.stderr)
    return 2


def _one_line_warning(command: str):  # noqa: ANN202 - the signature of warnings.showwarning
    """Warnings on the command line as one line each, like errors (no source line, no path)."""
    def show(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
        print(f"{PROG} {command}: warning: {message}", file=sys.stderr if file is None else file)
    return show


def main(argv: Sequence[str] | None = None) -> int:
    parser, mods = build_parser()
    args, extra = parser.parse_known_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for commands that record their command line
    if extra:  # named after the subcommand, like its other usage errors
        return error(args.command, f"unrecognized arguments: {' '.join(extra)} (see {PROG} {args.command} --help)")
    from .core.jit import announce_compiling

    announce_compiling()  # a first run says that it compiles (once per machine), not silent for seconds
    try:
        apply_budget(args)  # ENCLOSING_ENV_BUDGET=tiny (the docs' tests): a token amount of work
        with warnings.catch_warnings():  # restores the caller's warning display afterwards
            warnings.showwarning = _one_line_warning(args.command)
            return int(mods[args.command].run(args) or 0)
    except ValueError as err:  # every user error is a ValueError naming the argument and its value
        return error(args.command, str(err))
    except BrokenPipeError:  # `enclosing-env info | head`: the reader left; nothing more to say
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush does not fail
        except (OSError, ValueError):
            pass
        return 0


if __name__ == "__main__":
    sys.exit(main())
