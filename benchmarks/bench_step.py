"""Stepping speed of enclosing-env against its peers, every ratio measured in this one run.

Contenders, on a grid of batch sizes B ∈ {1, 32, 1024, 8192} and team sizes n ∈ {5, 50, 500, 1000}
(agent-steps/s = B·n·steps/s):

1. ``ours``: the installed package's ``BatchSim.step`` (whatever ``import enclosing_env`` finds;
   its file is printed): dynamics, sensing, observation, reward and the per-step metrics.
2. ``previous numpy``: the package as of commit ``a31c44f`` (the last numpy core), extracted
   from git into a temporary folder (``git archive``) and timed in a subprocess that imports it;
   its rounds alternate with the others. Skipped, with a message, without git or that commit.
3. ``numpy floor``: the bare exact unicycle update, distance and bearing to the target and the
   neighbour gaps ψ± by sorting, in plain numpy: what any numpy simulator of this task computes.
4. ``bare kernel``: the same physics and sensing as one numba kernel written here (exact arc,
   distance and bearing, ψ± by sorting within each environment) — no observation, reward or
   metric: the reference of the goal "ours ≥ 0.5× the bare kernel at B = 1024, dt = 0.01" (issue 33).
5. ``mpe2``: ``simple_spread`` (v4 in mpe2 ≥ 1.2, v3 before; the one that ran is printed) with
   N = n continuous agents, at B = 1 (one env per process is all it has).
6. ``VMAS``: a scenario of n ``DiffDrive`` (unicycle) agents around a landmark, on CPU.

The goals of issue 33 close the run, one PASS/MISS line each, every ratio from this run (a goal
whose peer is not installed is a MISS, "unmeasured"); the control-period goals time B = 1024,
n = 5 at dt = 0.01 and 0.05 (full runs only).

Also ``parallel_env()`` at n = 5 against mpe2's ``simple_spread`` parallel env (random actions,
episodes of 1000 steps, resets included), and the adapter's own cost at B = 1: one
``parallel_env().step`` minus one ``BatchSim.step``, ours and the previous package's.

Timing: each figure is the best of ``--repeats`` rounds; within a comparison the contenders'
rounds alternate (the subprocess's included), so that background load on a shared machine hits
them alike and the ratios stay meaningful. Steps per round are calibrated per contender to
about ``--round-s`` seconds. Random actions are drawn before timing and cycled. Cells with
B·n > ``--max-agents`` are left out (said in the output), and mpe2 runs only up to
``--mpe2-max-n`` agents (its step is quadratic in n, in Python).

A peer that is not installed is reported on a ``MISSING`` line and the script exits with status
3 (``--allow-missing``: exit 0 all the same, for smoke runs without the ``bench`` extra).

    python benchmarks/bench_step.py              # full run (about 15 minutes on 2 cores)
    python benchmarks/bench_step.py --quick      # smoke run (seconds)
    python benchmarks/bench_step.py --threads 2  # also numba's parallel kernels on 2 threads
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import prange

DT = 0.05
PREVIOUS_REF = "a31c44f"  # the last numpy core
REPO = Path(__file__).resolve().parents[1]
EXIT_MISSING = 3

# ---------------------------------------------------------------------- timing
CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}
clock = CLOCKS["wall"]


def cycle(items: list[Any]) -> Callable[[], Any]:
    """A function returning the next item of ``items`` on each call, round and round."""
    state = [0]
    n = len(items)

    def nxt() -> Any:
        k = state[0]
        state[0] = k + 1 if k + 1 < n else 0
        return items[k]

    return nxt


class Local:
    """A contender timed in this process: ``step()`` runs one step; ``enter``/``leave`` run
    around each round, outside the timed region (e.g. to switch numba's thread count)."""

    def __init__(self, step: Callable[[], Any], enter: Callable[[], Any] | None = None,
                 leave: Callable[[], Any] | None = None) -> None:
        self.step, self.enter, self.leave = step, enter, leave

    def run(self, steps: int) -> float:
        if self.enter is not None:
            self.enter()
        try:
            step = self.step
            t0 = clock()
            for _ in range(steps):
                step()
            return clock() - t0
        finally:
            if self.leave is not None:
                self.leave()

    def close(self) -> None:
        pass


class Remote:
    """A contender timed in the previous-package subprocess (``Worker``), round by round."""

    def __init__(self, worker: Worker, kind: str, B: int, n: int) -> None:
        self.worker = worker
        worker.call(cmd="setup", kind=kind, B=B, n=n)

    def run(self, steps: int) -> float:
        return float(self.worker.call(cmd="run", steps=steps)["seconds"])

    def close(self) -> None:
        pass


def best_rates(contenders: dict[str, Any], repeats: int, round_s: float, budget_s: float,
               max_steps: int = 100_000) -> tuple[dict[str, float], dict[str, int]]:
    """Best (highest) steps/s of each contender over ``repeats`` alternating rounds of about
    ``round_s`` seconds each (steps calibrated on one timed step after a warm-up step). Rounds
    stop early after ``budget_s`` (at least one round is always run). Returns (rates, steps)."""
    steps: dict[str, int] = {}
    best: dict[str, float] = {}
    for name, c in contenders.items():
        c.run(1)  # warm-up: compilation, caches, first allocations
        t1 = max(c.run(1), 1e-7)
        steps[name] = int(min(max_steps, max(1, round(round_s / t1))))
        best[name] = t1
    t_start = time.perf_counter()
    for _ in range(repeats):
        for name, c in contenders.items():
            best[name] = min(best[name], c.run(steps[name]) / steps[name])
        if time.perf_counter() - t_start > budget_s:
            break
    return {name: 1.0 / t for name, t in best.items()}, steps


# ---------------------------------------------------------------------- steppers (shared with the worker)
def sim_stepper(enclosing_env: Any, B: int, n: int, dt: float = DT) -> Callable[[], None]:
    """One ``BatchSim`` step (physical random actions, defaults otherwise), resetting at the
    time limit. Only the API common to the previous and the current package is used."""
    from enclosing_env.core.config import EnclosingConfig
    from enclosing_env.core.sim import BatchSim

    sim = BatchSim(EnclosingConfig(n_agents=n, dt=dt), B)
    sim.reset(seed=0)
    rng = np.random.default_rng(0)
    c = sim.config
    pool = [rng.uniform(-1, 1, (B, n, 2)) * np.array([c.v_max, c.omega_max]) for _ in range(8)]
    nxt = cycle(pool)
    limit = c.n_steps

    def step() -> None:
        if sim.steps >= limit:
            sim.reset()
        sim.step(nxt())

    return step


def parallel_stepper(env: Any, seed: int = 0) -> Callable[[], None]:
    """One step of a PettingZoo ParallelEnv under pre-drawn random actions, resetting at the end."""
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    agents = list(env.possible_agents)
    pool = []
    for _ in range(64):
        acts = {}
        for a in agents:
            sp = env.action_space(a)
            acts[a] = rng.uniform(sp.low, sp.high).astype(sp.dtype)
        pool.append(acts)
    nxt = cycle(pool)

    def step() -> None:
        if not env.agents:
            env.reset()
        env.step(nxt())

    return step


def penv_stepper(enclosing_env: Any, n: int) -> Callable[[], None]:
    return parallel_stepper(enclosing_env.parallel_env(n_agents=n, dt=DT, max_cycles=1000))


def adapter_stepper(enclosing_env: Any, n: int) -> Callable[[], None]:
    """The adapter alone: ``parallel_env().step`` with its BatchSim's ``step`` replaced by one
    that returns a stored result (validation, scaling, dict packing and infos; no physics)."""
    env = enclosing_env.parallel_env(n_agents=n, dt=DT, max_cycles=10**9)
    step = parallel_stepper(env)
    sim = env.sim
    res = sim.step(np.zeros((1, n, 2)))
    sim.step = lambda *args, **kwargs: res  # an instance attribute shadows the method
    return step


STEPPERS: dict[str, Callable[[Any, int, int], Callable[[], None]]] = {
    "sim": lambda pkg, B, n: sim_stepper(pkg, B, n),
    "penv": lambda pkg, B, n: penv_stepper(pkg, n),
    "adapter": lambda pkg, B, n: adapter_stepper(pkg, n),
}


# ---------------------------------------------------------------------- the previous package (subprocess)
def worker_main() -> int:
    """The subprocess: imports the package found on PYTHONPATH (the extracted old tree) and
    answers JSON lines: setup (build a stepper), run (time k steps), quit."""
    import enclosing_env

    global clock
    clock = CLOCKS[os.environ.get("BENCH_CLOCK", "wall")]
    out = sys.stdout
    sys.stdout = sys.stderr  # nothing but the protocol on the pipe
    out.write(json.dumps({"ready": True, "file": enclosing_env.__file__}) + "\n")
    out.flush()
    current: Local | None = None
    for line in sys.stdin:
        msg = json.loads(line)
        try:
            if msg["cmd"] == "quit":
                break
            if msg["cmd"] == "setup":
                current = None
                current = Local(STEPPERS[msg["kind"]](enclosing_env, msg["B"], msg["n"]))
                reply: dict[str, Any] = {"ok": True}
            else:
                reply = {"seconds": current.run(int(msg["steps"]))}
        except Exception as e:  # noqa: BLE001 - reported to the parent, which stops
            reply = {"error": f"{type(e).__name__}: {e}"}
        out.write(json.dumps(reply) + "\n")
        out.flush()
    return 0


class Worker:
    """The previous package (``git archive REF enclosing_env``) in a subprocess."""

    def __init__(self, ref: str) -> None:
        self.tmp = tempfile.mkdtemp(prefix="bench_prev_")
        try:
            archive = subprocess.run(["git", "-C", str(REPO), "archive", ref, "enclosing_env"],
                                     capture_output=True, check=True, timeout=120).stdout
            subprocess.run(["tar", "-x", "-C", self.tmp], input=archive, capture_output=True, check=True,
                           timeout=120)
        except Exception:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        env = dict(os.environ, PYTHONPATH=self.tmp, BENCH_CLOCK=os.environ.get("BENCH_CLOCK", "wall"))
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
                                     cwd=self.tmp)
        hello = json.loads(self.proc.stdout.readline() or "{}")
        if not hello.get("ready"):
            self.close()
            raise RuntimeError("the previous-package worker did not start")
        self.file = hello["file"]
        if not self.file.startswith(self.tmp):
            self.close()
            raise RuntimeError(f"the worker imported {self.file}, not the extracted {ref}")

    def call(self, **msg: Any) -> dict[str, Any]:
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the previous-package worker died")
        reply = json.loads(line)
        if "error" in reply:
            raise RuntimeError(f"previous-package worker: {reply['error']}")
        return reply

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=30)
        except Exception:  # noqa: BLE001
            self.proc.kill()
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)


def start_worker(ref: str, notes: list[str]) -> Worker | None:
    if shutil.which("git") is None or shutil.which("tar") is None:
        notes.append(f"previous numpy step skipped: git or tar is not available (needs commit {ref})")
        return None
    probe = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        notes.append(f"previous numpy step skipped: commit {ref} is not in the git repository at {REPO}")
        return None
    try:
        return Worker(ref)
    except Exception as e:  # noqa: BLE001
        notes.append(f"previous numpy step skipped: {e}")
        return None


# ---------------------------------------------------------------------- the numpy floor
class NumpyFloor:
    """The least a simulator of this task computes per step, in plain numpy: exact ZOH unicycle
    update, distance and bearing of the target (at the origin), and each robot's gaps to its
    angular neighbours (ψ⁻, ψ⁺) by sorting the polar angles."""

    def __init__(self, B: int, n: int, dt: float, seed: int = 0) -> None:
        self.state = initial_states(B, n, seed)
        self.dt = dt

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
        s, dt = self.state, self.dt
        x, y, th = s[..., 0], s[..., 1], s[..., 2]
        v, w = actions[..., 0], actions[..., 1]
        h = 0.5 * dt * w
        chord = v * dt * np.sinc(h / np.pi)
        mid = th + h
        x = x + chord * np.cos(mid)
        y = y + chord * np.sin(mid)
        th = np.mod(th + w * dt + np.pi, 2 * np.pi) - np.pi
        self.state = np.stack([x, y, th], axis=-1)
        d = np.hypot(x, y)
        bearing = np.mod(np.arctan2(-y, -x) - th + np.pi, 2 * np.pi) - np.pi
        phi = np.arctan2(y, x)
        order = np.argsort(phi, axis=1)
        sp = np.take_along_axis(phi, order, axis=1)
        gap = np.mod(np.roll(sp, -1, axis=1) - sp, 2 * np.pi)  # to the next ray counter-clockwise
        psi_minus = np.empty_like(gap)
        psi_plus = np.empty_like(gap)
        np.put_along_axis(psi_minus, order, gap, axis=1)
        np.put_along_axis(psi_plus, order, np.roll(gap, 1, axis=1), axis=1)
        return d, bearing, psi_minus, psi_plus


def initial_states(B: int, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.25, 6.0, (B, n))
    a = rng.uniform(-np.pi, np.pi, (B, n))
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi, (B, n))], axis=-1)


def random_actions(B: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.uniform(-1, 1, (B, n, 2)) * np.array([12.0, 50.0]) for _ in range(8)]


def floor_stepper(B: int, n: int) -> Callable[[], None]:
    fl = NumpyFloor(B, n, DT)
    nxt = cycle(random_actions(B, n))
    return lambda: fl.step(nxt())


# ---------------------------------------------------------------------- the bare compiled kernel
TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """a wrapped to [−π, π) (as the floor's np.mod expression)."""
    r = np.fmod(a + math.pi, TWO_PI)
    if r < 0.0:
        r += TWO_PI
    return r - math.pi


def _bare_step(state: np.ndarray, actions: np.ndarray, dt: float, d: np.ndarray, bearing: np.ndarray,
               psi_minus: np.ndarray, psi_plus: np.ndarray) -> None:
    """The floor's computation as one loop over environments and robots: the exact arc, the
    target's distance and bearing (target at the origin), ψ± by sorting the polar angles."""
    B, n = state.shape[0], state.shape[1]
    for b in prange(B):
        phi = np.empty(n)
        for i in range(n):
            x, y, th = state[b, i, 0], state[b, i, 1], state[b, i, 2]
            v, w = actions[b, i, 0], actions[b, i, 1]
            h = 0.5 * dt * w
            sinc = math.sin(h) / h if h != 0.0 else 1.0
            chord = v * dt * sinc
            x += chord * math.cos(th + h)
            y += chord * math.sin(th + h)
            th = _wrap(th + w * dt)
            state[b, i, 0], state[b, i, 1], state[b, i, 2] = x, y, th
            d[b, i] = math.hypot(x, y)
            bearing[b, i] = _wrap(math.atan2(-y, -x) - th)
            phi[i] = math.atan2(y, x)
        order = np.argsort(phi)
        for k in range(n):
            i = order[k]
            j = order[k + 1] if k + 1 < n else order[0]
            gap = np.fmod(phi[j] - phi[i], TWO_PI)
            if gap < 0.0:
                gap += TWO_PI
            psi_minus[b, i] = gap
            psi_plus[b, j] = gap


# Compiled on first call (cache=True: once per machine). The threaded twin is the same code under
# another name, so that numba's cache keeps the two compilations apart.
_wrap = numba.njit(cache=True, nogil=True, inline="always")(_wrap)
_threads_py = types.FunctionType(_bare_step.__code__, globals(), "_bare_step_threads")
_threads_py.__qualname__ = "_bare_step_threads"
_KERNELS: dict[bool, Any] = {False: numba.njit(cache=True, nogil=True)(_bare_step),
                             True: numba.njit(cache=True, nogil=True, parallel=True)(_threads_py)}


def kernel_stepper(B: int, n: int, parallel: bool, dt: float = DT) -> Callable[[], None]:
    fn = _KERNELS[parallel]
    state = initial_states(B, n, 0)
    d, bearing, pm, pp = (np.empty((B, n)) for _ in range(4))
    nxt = cycle(random_actions(B, n))
    return lambda: fn(state, nxt(), dt, d, bearing, pm, pp)


# ---------------------------------------------------------------------- peers
def mpe2_module() -> tuple[Any, str] | None:
    """mpe2's simple_spread (v4 from mpe2 1.2 on, v3 before) and its name, or None."""
    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            return importlib.import_module(f"mpe2.{name}"), name
        except ImportError:
            continue
    return None


def mpe2_version() -> str:
    try:
        from importlib.metadata import version

        return version("mpe2")
    except Exception:  # noqa: BLE001
        return "?"


def mpe2_stepper(module: Any, n: int) -> Callable[[], None]:
    return parallel_stepper(module.parallel_env(N=n, continuous_actions=True, max_cycles=1000))


def vmas_available() -> bool:
    try:
        import vmas  # noqa: F401  (first: it needs torch, the slow import)
    except ImportError:
        return False
    return True


def vmas_env(B: int, n: int, seed: int = 0, dt: float = DT) -> Any:
    """VMAS with n DiffDrive agents around a landmark at the origin (collisions off: the lightest
    VMAS world with these dynamics)."""
    import torch
    import vmas
    from vmas.simulator.core import Agent, Landmark, World
    from vmas.simulator.dynamics.diff_drive import DiffDrive
    from vmas.simulator.scenario import BaseScenario

    class DiffDriveAround(BaseScenario):
        """n unicycles (DiffDrive: forward speed and turn rate) and a target landmark."""

        def make_world(self, batch_dim: int, device: Any, **kwargs: Any) -> Any:
            world = World(batch_dim, device, dt=dt, substeps=1)
            for i in range(n):
                world.add_agent(Agent(name=f"robot_{i}", collide=False, u_range=[1.0, 1.0],
                                      dynamics=DiffDrive(world)))
            self.target = Landmark(name="target", collide=False)
            world.add_landmark(self.target)
            return world

        def reset_world_at(self, env_index: int | None = None) -> None:
            w = self.world
            rows = w.batch_dim if env_index is None else 1
            for agent in w.agents:
                pos = (torch.rand(rows, 2, device=w.device) - 0.5) * 12.0
                rot = (torch.rand(rows, 1, device=w.device) - 0.5) * 2 * torch.pi
                agent.set_pos(pos if env_index is None else pos[0], batch_index=env_index)
                agent.set_rot(rot if env_index is None else rot[0], batch_index=env_index)
            zero = torch.zeros(rows, 2, device=w.device)
            self.target.set_pos(zero if env_index is None else zero[0], batch_index=env_index)

        def reward(self, agent: Any) -> Any:
            return -torch.linalg.vector_norm(agent.state.pos - self.target.state.pos, dim=-1)

        def observation(self, agent: Any) -> Any:
            rel = self.target.state.pos - agent.state.pos
            return torch.cat([agent.state.pos, agent.state.vel, agent.state.rot, rel], dim=-1)

    return vmas.make_env(scenario=DiffDriveAround(), num_envs=B, device="cpu", continuous_actions=True,
                         seed=seed)


def vmas_stepper(B: int, n: int, dt: float = DT) -> Callable[[], None]:
    import torch

    env = vmas_env(B, n, dt=dt)
    g = torch.Generator().manual_seed(0)
    pool = [[torch.rand(B, 2, generator=g) * 2 - 1 for _ in range(n)] for _ in range(4)]
    nxt = cycle(pool)

    def step() -> None:
        with torch.no_grad():
            env.step(nxt())

    return step


# ---------------------------------------------------------------------- report
def fmt_rate(x: float | None) -> str:
    if x is None:
        return "—"
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.1f} k" if x >= 1e3 else f"{x:.0f}"


def fmt_ratio(a: float | None, b: float | None) -> str:
    return "—" if a is None or b is None else f"{a / b:.2f}×"


def table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    return "\n".join([line, sep, *body])


def goal_line(what: str, value: float | None, target: float, higher: bool, unit: str = "×",
              why: str = "") -> str:
    """One goal as a PASS/MISS line; an unmeasured goal (a peer not installed) is a MISS."""
    if value is None:
        return f"goal  {what}: MISS (unmeasured{': ' + why if why else ''})"
    ok = value >= target if higher else value <= target
    fmt = (lambda v: f"{v:.2f}{unit}") if unit == "×" else (lambda v: f"{v:.1f} {unit}")
    return f"goal  {what}: {fmt(value)} ({'≥' if higher else '≤'} {fmt(target)}) {'PASS' if ok else 'MISS'}"


def ratio(rates: dict[str, float], a: str, b: str) -> float | None:
    """rates[a] / rates[b], None when either was not measured."""
    return rates[a] / rates[b] if a in rates and b in rates else None


#: The control periods of the goal on the physics trace: the finest (one physics step per control
#: step) and the default (five).
FINE_DT = 0.01


# ---------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: B ∈ {1, 32}, n ∈ {5, 50}, short rounds")
    p.add_argument("--repeats", type=int, default=None, help="timing rounds per figure, best kept (default 7; quick 2)")
    p.add_argument("--round-s", type=float, default=None, help="seconds per contender per round (default 0.1)")
    p.add_argument("--cell-budget-s", type=float, default=None,
                   help="stop a cell's rounds after this many seconds (default 30)")
    p.add_argument("--batches", type=int, nargs="+", default=None, help="batch sizes (default 1 32 1024 8192)")
    p.add_argument("--ns", type=int, nargs="+", default=None, help="team sizes (default 5 50 500 1000)")
    p.add_argument("--max-agents", type=int, default=600_000,
                   help="leave out cells with B·n above this (default 600,000: a numpy step there takes a "
                        "second or more on this machine)")
    p.add_argument("--mpe2-max-n", type=int, default=50, help="largest N for mpe2's simple_spread (default 50)")
    p.add_argument("--threads", type=int, default=None,
                   help="also time ours (enclosing_env.core.jit.set_threads) and the bare kernel on this many "
                        "numba threads")
    p.add_argument("--previous", default=PREVIOUS_REF,
                   help=f"commit of the previous numpy core (default {PREVIOUS_REF})")
    p.add_argument("--no-previous", action="store_true", help="skip the previous-package subprocess")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads for VMAS (default 1: one core, as ours uses by default)")
    p.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                   help="wall: elapsed time (default); cpu: each process's CPU time, steadier on a machine "
                        "shared with other jobs")
    p.add_argument("--allow-missing", action="store_true",
                   help="exit 0 even when mpe2 or VMAS is missing (still reported on a MISSING line)")
    p.add_argument("--json", type=str, default=None, help="also write the figures to this JSON file")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker_main()

    global clock
    clock = CLOCKS[args.clock]
    os.environ["BENCH_CLOCK"] = args.clock
    quick = args.quick
    repeats = args.repeats or (2 if quick else 7)
    round_s = args.round_s or (0.01 if quick else 0.1)
    budget_s = args.cell_budget_s or (2.0 if quick else 30.0)
    batches = args.batches or ([1, 32] if quick else [1, 32, 1024, 8192])
    ns = args.ns or ([5, 50] if quick else [5, 50, 500, 1000])
    notes: list[str] = []
    missing: list[str] = []

    import enclosing_env

    out: dict[str, Any] = {"quick": quick, "repeats": repeats, "round_s": round_s, "clock": args.clock,
                           "package": enclosing_env.__file__, "dt": DT}
    print(f"enclosing-env {enclosing_env.__version__} ({Path(enclosing_env.__file__).parent}), numpy {np.__version__}, "
          f"numba {numba.__version__}, Python {platform.python_version()}, {platform.machine()}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}; best of {repeats} round(s) of ~{round_s:g} s, "
          f"{args.clock} clock{' (quick)' if quick else ''}")

    set_threads = None
    if args.threads is not None:
        try:
            from enclosing_env.core.jit import set_threads
        except ImportError:
            notes.append("--threads: this package has no enclosing_env.core.jit.set_threads; ours runs serial only")
    threads = args.threads
    if threads is not None and args.clock == "cpu":
        notes.append("--clock cpu: the threaded columns count the CPU time of all threads (not their "
                     "throughput); time them with the wall clock")
    t_run = time.perf_counter()

    mpe = mpe2_module()
    if mpe is None:
        missing.append("mpe2 (pip install -e '.[bench]'): the mpe2 rows are not measured")
    else:
        print(f"mpe2 {mpe2_version()}: {mpe[1]}")
    has_vmas = vmas_available()
    if has_vmas:
        import torch

        torch.set_num_threads(args.torch_threads)
    else:
        missing.append("vmas (pip install -e '.[bench]'): the VMAS columns are not measured")
    worker = None if args.no_previous else start_worker(args.previous, notes)
    if args.no_previous:
        notes.append("previous numpy step skipped (--no-previous)")
    if worker is not None:
        print(f"previous numpy step: commit {args.previous}, imported from {worker.file} (subprocess)")
    elif not args.no_previous:
        print(f"{notes[-1]} (its column stays empty)")
    out["previous"] = None if worker is None else args.previous
    out["mpe2"] = None if mpe is None else {"module": mpe[1], "version": mpe2_version()}

    try:
        # 1. ParallelEnv against mpe2, and the adapter's own cost
        print("\nParallelEnv, n = 5, random actions (episodes of 1000 steps, resets included)")
        kinds = {"penv": "parallel_env().step", "sim": "BatchSim.step (B = 1)",
                 "adapter": "adapter alone (BatchSim.step stubbed)"}
        contenders: dict[str, Any] = {k: Local(STEPPERS[k](enclosing_env, 1, 5)) for k in kinds}
        if mpe is not None:
            contenders["mpe2"] = Local(mpe2_stepper(mpe[0], 5))
        rates, _ = best_rates(contenders, repeats, round_s, budget_s)
        prev: dict[str, float] = {}
        if worker is not None:  # kind by kind, each against ours (the worker holds one stepper)
            for k in kinds:
                r, _ = best_rates({"ours": contenders[k], "prev": Remote(worker, k, 1, 5)}, repeats, round_s, budget_s)
                prev[k] = r["prev"]
                rates[k] = max(rates[k], r["ours"])
        us = {k: 1e6 / v for k, v in rates.items()}
        rows = [[f"ours: {label}", fmt_rate(rates[k]), f"{us[k]:.1f}",
                 fmt_rate(prev.get(k)), "—" if k not in prev else f"{1e6 / prev[k]:.1f}",
                 fmt_ratio(rates[k], prev.get(k))] for k, label in kinds.items()]
        rows.append([f"mpe2 {mpe[1] if mpe else 'simple_spread'} (N=5, continuous)",
                     fmt_rate(rates.get("mpe2")), f"{us['mpe2']:.1f}" if "mpe2" in us else "peer not installed",
                     "", "", ""])
        print(table(["environment", "steps/s", "µs/step", f"at {args.previous}", "µs/step", "speed-up"], rows))
        pz_ratio = rates["penv"] / rates["mpe2"] if "mpe2" in rates else None
        if pz_ratio is not None:
            print(f"parallel_env() / mpe2 = {pz_ratio:.2f}×")
        out["parallel_env"] = {"ours_us": {k: us[k] for k in kinds}, "mpe2_us": us.get("mpe2"),
                               "previous_us": {k: 1e6 / v for k, v in prev.items()} or None,
                               "ours": rates["penv"], "mpe2": rates.get("mpe2"), "ratio_mpe2": pz_ratio}

        # 2. the grid
        out["grid"] = {}
        skipped_cells: list[str] = []
        for n in ns:
            rows = []
            out["grid"][n] = {}
            for B in batches:
                if B * n > args.max_agents:
                    skipped_cells.append(f"B={B}·n={n}")
                    continue
                cont: dict[str, Any] = {"ours": Local(sim_stepper(enclosing_env, B, n))}
                if worker is not None:
                    cont["previous"] = Remote(worker, "sim", B, n)
                cont["floor"] = Local(floor_stepper(B, n))
                cont["kernel"] = Local(kernel_stepper(B, n, parallel=False))
                if threads is not None:
                    def enter_k(t: int = threads) -> None:
                        numba.set_num_threads(t)

                    cont[f"kernel {threads}T"] = Local(kernel_stepper(B, n, parallel=True), enter_k)
                    if set_threads is not None:
                        cont[f"ours {threads}T"] = Local(sim_stepper(enclosing_env, B, n),
                                                         lambda t=threads, st=set_threads: st(t),
                                                         lambda st=set_threads: st(1))
                if has_vmas:
                    cont["vmas"] = Local(vmas_stepper(B, n))
                if mpe is not None and B == 1 and n <= args.mpe2_max_n:
                    cont["mpe2"] = Local(mpe2_stepper(mpe[0], n))
                t0 = time.perf_counter()
                rates, steps = best_rates(cont, repeats, round_s, budget_s)
                agent_rates = {k: v * B * n for k, v in rates.items()}
                out["grid"][n][B] = {"agent_steps_per_s": agent_rates, "steps_per_round": steps,
                                     "us_per_step_ours": 1e6 / rates["ours"], "seconds": time.perf_counter() - t0}
                a = agent_rates
                row = [str(B), fmt_rate(a["ours"]), f"{1e6 / rates['ours']:.1f}",
                       fmt_rate(a.get("previous")), fmt_ratio(a["ours"], a.get("previous")),
                       fmt_rate(a["floor"]), fmt_ratio(a["ours"], a["floor"]),
                       fmt_rate(a["kernel"]), fmt_ratio(a["ours"], a["kernel"])]
                if threads is not None:
                    row += [fmt_rate(a.get(f"ours {threads}T")), fmt_rate(a.get(f"kernel {threads}T"))]
                absent = "peer not installed"
                row += [fmt_rate(a.get("vmas")) if has_vmas else absent, fmt_ratio(a["ours"], a.get("vmas")),
                        fmt_rate(a.get("mpe2")) if mpe is not None or B > 1 else absent,
                        fmt_ratio(a["ours"], a.get("mpe2"))]
                rows.append(row)
                for c in cont.values():
                    c.close()
            if not rows:
                continue
            header = ["B", "ours", "µs/step", "previous", "ours/prev", "numpy floor", "ours/floor",
                      "bare kernel", "ours/kernel"]
            if threads is not None:
                header += [f"ours {threads}T", f"kernel {threads}T"]
            header += ["VMAS", "ours/VMAS", "mpe2", "ours/mpe2"]
            print(f"\nn = {n}: agent-steps/s (µs/step: one BatchSim.step of ours); VMAS on CPU, "
                  f"{args.torch_threads} torch thread(s); mpe2 at B = 1, N ≤ {args.mpe2_max_n}")
            print(table(header, rows), flush=True)
        if skipped_cells:
            notes.append(f"cells left out (B·n > --max-agents {args.max_agents:,}): {', '.join(skipped_cells)}")
        out["skipped_cells"] = skipped_cells

        # 3. the control period at B = 1024, n = 5: ours at dt = 0.01 and 0.05 (the physics
        # trace: five instants a step), the bare kernel and VMAS at dt = 0.01, in one comparison
        Bc, nc = 1024, 5
        period: dict[str, float] = {}
        if Bc * nc <= args.max_agents and not quick:
            cont = {"ours dt=0.01": Local(sim_stepper(enclosing_env, Bc, nc, FINE_DT)),
                    f"ours dt={DT:g}": Local(sim_stepper(enclosing_env, Bc, nc, DT)),
                    "kernel dt=0.01": Local(kernel_stepper(Bc, nc, parallel=False, dt=FINE_DT))}
            if has_vmas:
                cont["vmas dt=0.01"] = Local(vmas_stepper(Bc, nc, FINE_DT))
            rates, _ = best_rates(cont, repeats, round_s, budget_s)
            period = {k: v * Bc * nc for k, v in rates.items()}
            print(f"\nB = {Bc}, n = {nc}: agent-steps/s by control period (physics step 0.01 s)")
            print(table(["contender", "agent-steps/s"], [[k, fmt_rate(v)] for k, v in period.items()]
                        + [["VMAS dt=0.01", "peer not installed"]] * (not has_vmas)))
        out["control_period"] = period

        # 4. the goals (issue 33), every ratio from this run
        print()
        no_mpe2 = "" if mpe is not None else "mpe2 peer not installed"
        no_vmas = "" if has_vmas else "vmas peer not installed"
        print(goal_line("parallel_env() / mpe2 simple_spread, n = 5", pz_ratio, 20.0, True, why=no_mpe2))
        g5 = out["grid"].get(5, {})
        b1 = g5.get(1)
        print(goal_line("BatchSim.step at B = 1, n = 5 / the plain numpy step",
                        b1 and ratio(b1["agent_steps_per_s"], "ours", "floor"), 3.0, True,
                        why="" if b1 else "the cell B = 1, n = 5 was not run"))
        skipped = "" if period else "the B = 1024 control-period cells were not run (--quick or --max-agents)"
        print(goal_line("B = 1024, n = 5, dt = 0.01: ours / bare kernel (one thread)",
                        ratio(period, "ours dt=0.01", "kernel dt=0.01"), 0.5, True, why=skipped))
        print(goal_line("B = 1024, n = 5, dt = 0.01: ours / VMAS", ratio(period, "ours dt=0.01", "vmas dt=0.01"),
                        3.0, True, why=skipped or no_vmas))
        print(goal_line(f"B = 1024, n = 5: agent-steps/s at dt = {DT:g} / at dt = 0.01",
                        ratio(period, f"ours dt={DT:g}", "ours dt=0.01"), 0.75, True, why=skipped))
        print("goal  1,000 hybrid episodes of 60 s at dt = 0.01: see benchmarks/bench_eval.py")
    finally:
        if worker is not None:
            worker.close()

    print(f"\ntotal {time.perf_counter() - t_run:.0f} s")
    for note in notes:
        print(f"note: {note}")
    for m in missing:
        print(f"MISSING: {m}")
    out["notes"], out["missing"] = notes, missing
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    if missing and not args.allow_missing:
        print(f"exit status {EXIT_MISSING}: a peer is missing (--allow-missing to accept)", file=sys.stderr)
        return EXIT_MISSING
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
