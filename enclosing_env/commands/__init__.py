"""Subcommands of the ``enclosing-env`` console script.

Each module here is one subcommand named after the module: it defines ``HELP`` (one line),
``configure(parser)`` (adds its arguments) and ``run(args) -> int``. ``cli`` discovers them.
"""
