"""Benchmark of the batched evaluation: the hybrid law over many episodes in BatchSim.

Goal (issue 15, the compiled core): 1,000 episodes of 60 s at dt = 0.01 (6,000 steps each) with
n = 5 in at most 5 s of wall time on a 2-core machine (issue 4's target was 60 s). Prints
episodes/s, agent-steps/s and the share of the time spent in the policy (the rest is
BatchSim.step — dynamics, sensing, observation, reward — and the metric accumulation).

    python benchmarks/bench_eval.py            # the target case
    python benchmarks/bench_eval.py --quick    # CI smoke run (seconds)
    python benchmarks/bench_eval.py --profile  # plus the top functions by own time (cProfile)
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.evaluation import evaluate, summarize
from enclosing_env.policies.hybrid import HybridPolicy

TARGET_S = 5.0
#: Issue 33's goal: at most this fraction of the reference core's time for the target case.
TARGET_RATIO = 0.4
REFERENCE_REV = "eb70d5f"
REPO = Path(__file__).resolve().parents[1]


class TimedPolicy:
    """Forwards ``act`` and adds up the time spent in it."""

    def __init__(self, inner: HybridPolicy) -> None:
        self.inner, self.seconds, self.calls = inner, 0.0, 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        out = self.inner.act(obs)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--max-time", type=float, default=60.0)
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--n-agents", type=int, default=5)
    p.add_argument("--batch-size", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="smoke run: 50 episodes of 2 s")
    p.add_argument("--profile", action="store_true", help="print the top functions by own time")
    p.add_argument("--previous", default=None, metavar="REV",
                   help=f"also time the same case with the package as of git commit REV (issue 33's reference: "
                        f"{REFERENCE_REV}, the core of the day the goal was set), in a subprocess, alternating "
                        f"with this package's, --rounds times; the goal is then the ratio of their CPU times")
    p.add_argument("--rounds", type=int, default=1, help="alternating rounds with --previous (best kept)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.quick:
        args.episodes, args.max_time, args.batch_size = 50, 2.0, 50
    if args.worker:
        return _worker(args)
    if args.previous is not None:
        return _compare(args, argv if argv is not None else sys.argv[1:])

    cfg = EnclosingConfig(n_agents=args.n_agents, dt=args.dt, max_time=args.max_time)
    policy = TimedPolicy(HybridPolicy(cfg, warn=False))  # the paper's k1 over its bound: known
    threads = os.environ.get("OMP_NUM_THREADS", "unset")
    print(f"bench_eval: hybrid law, n={cfg.n_agents}, dt={cfg.dt:g}, {cfg.episode_time:g} s ({cfg.n_steps} steps), "
          f"{args.episodes} episodes, batch {args.batch_size}")
    print(f"  python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"OMP_NUM_THREADS={threads}")
    prof = cProfile.Profile() if args.profile else None
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    t0, c0 = time.perf_counter(), time.process_time()
    if prof is not None:
        prof.enable()
    ev = evaluate(policy, cfg, args.episodes, args.seed, batch_size=args.batch_size)
    if prof is not None:
        prof.disable()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    agent_steps = args.episodes * cfg.n_steps * cfg.n_agents
    s = summarize(ev)
    print(f"  wall {wall:.2f} s: {args.episodes / wall:,.1f} episodes/s, {agent_steps / wall:,.0f} agent-steps/s, "
          f"{args.episodes * cfg.n_steps / wall:,.0f} env-steps/s")
    # On a shared machine wall time depends on the others' load: CPU time of this process is the
    # steadier figure (numpy here is single-threaded, so CPU ≈ wall on an idle machine).
    print(f"  CPU time {cpu:.2f} s ({args.episodes / cpu:,.1f} episodes/s of CPU); load average at start {load:.2f}")
    print(f"  policy.act {policy.seconds:.2f} s ({policy.seconds / wall:.0%}), BatchSim.step + metrics "
          f"{wall - policy.seconds:.2f} s ({1 - policy.seconds / wall:.0%})")
    print(f"  sanity: success rate {s['success_rate']:.1%} (tol {cfg.tol:g}), median t_conv "
          f"{s['convergence_time_median']:.3g} s")
    target_case = (args.episodes, cfg.n_steps, cfg.n_agents) == (1000, 6000, 5)
    if target_case:
        print(f"  goal: <= {TARGET_S:g} s for this case: {wall:.2f} s, {'PASS' if wall <= TARGET_S else 'MISS'}")
    if prof is not None:
        print()
        pstats.Stats(prof, stream=sys.stdout).sort_stats("tottime").print_stats(20)
    return 0


def _worker(args: argparse.Namespace) -> int:
    """One timed evaluation of the case, as a JSON line (the package on PYTHONPATH's)."""
    import enclosing_env

    cfg = EnclosingConfig(n_agents=args.n_agents, dt=args.dt, max_time=args.max_time)
    policy = HybridPolicy(cfg, warn=False)
    evaluate(policy, cfg, min(args.batch_size, 4), args.seed, batch_size=min(args.batch_size, 4))  # compile
    c0 = time.process_time()
    evaluate(policy, cfg, args.episodes, args.seed, batch_size=args.batch_size)
    print(json.dumps({"cpu": time.process_time() - c0, "file": enclosing_env.__file__}))
    return 0


def _run_worker(pythonpath: str, argv: list[str]) -> dict:
    rest = [a for a in argv if not a.startswith("--previous") and not a.startswith("--rounds")]
    env = dict(os.environ, PYTHONPATH=pythonpath)
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), *_strip_values(rest), "--worker"],
                          capture_output=True, text=True, env=env, cwd=pythonpath)
    if proc.returncode != 0:
        raise RuntimeError(f"the worker failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _strip_values(argv: list[str]) -> list[str]:
    """argv without the values of --previous and --rounds given as separate words."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--previous", "--rounds"):
            skip = True
        else:
            out.append(a)
    return out


def _compare(args: argparse.Namespace, argv: list[str]) -> int:
    """This package against the one at ``args.previous``, alternating rounds, CPU time of each."""
    tmp = tempfile.mkdtemp(prefix="bench_eval_prev_")
    try:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", args.previous, "enclosing_env"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        argv = _strip_values([a for a in argv if "=" not in a or not a.startswith(("--previous", "--rounds"))])
        best: dict[str, float] = {}
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        for _ in range(max(1, args.rounds)):
            for name, path in (("ours", str(REPO)), ("previous", tmp)):
                r = _run_worker(path, argv)
                if not r["file"].startswith(path):
                    raise RuntimeError(f"the {name} worker imported {r['file']}, not the package under {path}")
                best[name] = min(best.get(name, float("inf")), r["cpu"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    ratio = best["ours"] / best["previous"]
    print(f"bench_eval: hybrid law, n={args.n_agents}, dt={args.dt:g}, {args.max_time:g} s, {args.episodes} episodes, "
          f"batch {args.batch_size}; CPU time, best of {max(1, args.rounds)} alternating round(s), load {load:.2f}")
    print(f"  ours {best['ours']:.2f} s, at {args.previous} {best['previous']:.2f} s: {ratio:.2f}×")
    target_case = (args.episodes, round(args.max_time / args.dt), args.n_agents) == (1000, 6000, 5)
    what = "1,000 hybrid episodes of 60 s at dt = 0.01: ours / the reference core"
    if target_case:
        print(f"goal  {what}: {ratio:.2f}× (≤ {TARGET_RATIO:.2f}×) {'PASS' if ratio <= TARGET_RATIO else 'MISS'}")
    else:
        print(f"goal  {what}: MISS (unmeasured: not the target case; this case's ratio is {ratio:.2f}×)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
