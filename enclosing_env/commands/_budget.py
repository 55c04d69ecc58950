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


#: Commands that simulate nothing: left as they are (``info`` shows the configuration as given).
UNCAPPED = ("info",)


def apply_budget(args: argparse.Namespace) -> argparse.Namespace:
    """Cap ``args`` (parsed options of any command) to the budget, in place; says so on stderr."""
    if budget() is None or getattr(args, "command", None) in UNCAPPED:
        return args
    capped = []
    for name, cap in TINY.items():
        value = getattr(args, name, None)
        if name == "cfg_max_time" and hasattr(args, "preset"):
            if "cfg_max_time" not in vars(args):
                value = float("inf")  # not given: the preset's length, capped too
            cap = _episode_cap(args, cap)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value > cap:
            setattr(args, name, cap)
            capped.append(f"{name.removeprefix('cfg_')}={cap:g}")
    if capped:
        print(f"{VARIABLE}=tiny: " + ", ".join(capped), file=sys.stderr)
    return args


def _episode_cap(args: argparse.Namespace, cap: float) -> float:
    """The episode length cap for the command's configuration: ``cap``, or just past the start of
    its failure window when failures are on (a failure must fall inside the episode)."""
    from ._options import config_from_options

    try:
        config = config_from_options(args)
    except ValueError:  # the command itself reports it, as without a budget
        return cap
    if not config.failures.active:
        return cap
    t = config.failures.time
    return float(max(cap, (t[0] if isinstance(t, tuple) else t) + 1.0))
