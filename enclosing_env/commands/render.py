"""``enclosing-env render``: simulate one episode with a policy and write it as a GIF or MP4.

    enclosing-env render --policy hybrid --preset paper --out runs/render/paper.gif --every 20

Frames are taken at steps 0, k, 2k, … (k = ``--every``) and at the last step; by default k makes
the playback real time at ``--fps``.
"""

from __future__ import annotations

import argparse
import math

from ._options import add_config_options, add_quiet, config_from_options, nonneg_int

HELP = "simulate one episode with a policy and write it as an animated GIF or MP4"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="hybrid",
                        help="hybrid | random | zero | module:callable (called with the config, must "
                             "return an object with act(obs))")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="seed of the start state and of 'random'")
    parser.add_argument("--out", default="runs/render/episode.gif",
                        help="output file, .gif or .mp4 (MP4 needs ffmpeg on PATH)")
    parser.add_argument("--fps", type=float, default=20.0, help="playback frames per second")
    parser.add_argument("--every", type=int, default=None,
                        help="simulation steps per frame (default: real-time playback, 1/(fps·dt))")
    parser.add_argument("--size", type=int, default=480, help="frame width and height in pixels")
    parser.add_argument("--trail", type=float, default=5.0,
                        help="trail length in simulated seconds; 0: none, inf: whole episode")
    parser.add_argument("--psi", action="store_true", help="label each robot with its ψ⁻")
    parser.add_argument("--no-regions", action="store_true", help="do not label robots with their region")
    parser.add_argument("--still", default=None, metavar="PNG", help="also save the last frame as a PNG")
    add_quiet(parser)
    add_config_options(parser)


def run(args: argparse.Namespace) -> int:
    from ..policies.registry import make_policy
    from ..render.animation import (
        FfmpegMissingError,
        check_image_path,
        check_output_path,
        save_animation,
        save_still,
    )
    from ..render.recording import record_rollout
    from ..reporting import check_output_file

    # every check before simulating, and before anything is written: a missing ffmpeg or a bad
    # path fails in a second
    try:
        out = check_output_file(check_output_path(args.out))
    except FfmpegMissingError as err:
        raise ValueError(str(err)) from None
    if args.still:
        check_output_file(check_image_path(args.still), name="--still")
    if not (args.fps > 0 and math.isfinite(args.fps)):
        raise ValueError(f"--fps {args.fps} is invalid: must be a positive number")
    if args.size < 64 or args.size % 2:
        raise ValueError(f"--size {args.size} is invalid: must be an even number >= 64")
    if not (args.trail >= 0):
        raise ValueError(f"--trail {args.trail} is invalid: must be >= 0 (or inf)")
    config = config_from_options(args)
    every = args.every if args.every is not None else max(1, round(1.0 / (args.fps * config.dt)))
    if every < 1:
        raise ValueError(f"--every {every} is invalid: must be >= 1")
    policy = make_policy(args.policy, config, seed=args.seed)

    n_frames = config.n_steps // every + 1 + (config.n_steps % every != 0)
    print(f"{args.policy} policy, preset {args.preset!r}, n = {config.n_agents}, {config.episode_time:g} s at "
          f"dt = {config.dt:g}: {n_frames} frames, one per {every} steps ({every * config.dt:g} s), "
          f"{n_frames / args.fps:.1f} s at {args.fps:g} fps")
    rollout = record_rollout(policy, config, seed=args.seed, every=every, progress=not args.quiet)
    trail = None if math.isinf(args.trail) else args.trail
    save_animation(rollout, out, fps=args.fps, trail_length=trail, show_regions=not args.no_regions,
                   show_psi=args.psi, size=(args.size, args.size), progress=not args.quiet)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    if args.still:
        still = save_still(rollout, args.still, trail_length=trail, show_regions=not args.no_regions,
                           show_psi=args.psi, size=(args.size, args.size))
        print(f"wrote {still}")
    return 0
