"""``ENCLOSING_ENV_BUDGET=tiny``: every command does a token amount of its work.

The documentation's commands are run by the test suite as written (tests/test_doc_blocks.py);
with this variable set, the same command lines finish in seconds: episodes, training steps and
episode lengths are capped (a value already below its cap is kept). Results made under it are not
results: the variable is for smoke tests of the commands, never for published numbers.
"""

from __future__ import annotations

import argparse
import os
import sys

#: The environment variable, and its one value (anything else but empty is refused).
VARIABLE = "ENCLOSING_ENV_BUDGET"

#: Caps of the tiny budget: option destination → its largest value. ``cfg_max_time`` is the
#: configuration's episode length (s), capped whether it came from the flag or the preset.
TINY: dict[str, float] = {
    "episodes": 2, "eval_episodes": 2, "timesteps": 512, "eval_freq": 256, "checkpoint_freq": 256,
    "eval_max_time": 2.0, "n_envs": 2, "num_envs_per_runner": 2, "cfg_max_time": 2.0,
}


def budget() -> str | None:
    """The budget named by ``ENCLOSING_ENV_BUDGET`` ("tiny"), or None when it is unset or empty."""
    value = os.environ.get(VARIABLE, "").strip()
    if value not in ("", "tiny"):
        raise ValueError(f"{VARIABLE}={value!r} is invalid: must be 'tiny' or unset")
    return value or None


def apply_budget(args: argparse.Namespace) -> argparse.Namespace:
    """Cap ``args`` (parsed options of any command) to the budget, in place; says so on stderr."""
    if budget() is None:
        return args
    capped = []
    for name, cap in TINY.items():
        value = getattr(args, name, None)
        if name == "cfg_max_time" and "cfg_max_time" not in vars(args) and hasattr(args, "preset"):
            value = float("inf")  # not given: the preset's length, capped too
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value > cap:
            setattr(args, name, cap)
            capped.append(f"{name.removeprefix('cfg_')}={cap:g}")
    if capped:
        print(f"{VARIABLE}=tiny: " + ", ".join(capped), file=sys.stderr)
    return args
