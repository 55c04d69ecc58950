"""``enclosing-env info``: version, default configuration and observation layout."""

from __future__ import annotations

import argparse
import json

HELP = "print the version, the default configuration and the observation layout"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="default", help="configuration preset to show (default, paper)")


def run(args: argparse.Namespace) -> int:
    from .. import __version__
    from ..core.config import EnclosingConfig
    from ..core.observation import layout

    cfg = EnclosingConfig.preset(args.preset)
    print(f"enclosing-env {__version__}")
    print(f"\nconfiguration (preset {args.preset!r}):")
    print(json.dumps(cfg.to_dict(), indent=2, default=str))
    lay = layout(cfg.obs_mode, cfg.sensing_radius)
    print(f"\nobservation layout (obs_mode={cfg.obs_mode!r}, {lay.dim} float32 per robot):")
    for i, name, lo, hi in lay.describe():
        print(f"  {i:2d}  {name:<18s} [{lo:.4g}, {hi:.4g}]")
    print("\naction: (v, omega), physical units (m/s, rad/s) unless action_mode='normalized'")
    return 0
