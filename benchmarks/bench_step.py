"""Stepping speed of enclosing-env against its peers, every ratio measured in this one run.

1. ``parallel_env()`` env-steps/s (n = 5, random actions) against mpe2's
   ``simple_spread_v3.parallel_env(N=5, continuous_actions=True)``.
2. ``BatchSim`` agent-steps/s at B ∈ {1, 32, 1024, 8192}, n = 5, against a raw numpy floor (the
   bare exact unicycle update, distance and bearing to the target, neighbour gaps by sorting —
   what any simulator of this task must compute) and against VMAS on CPU with 5 DiffDrive
   (unicycle) agents.
3. Time per step at B = 1 for n ∈ {5, 50, 500, 1000} (BatchSim and the ParallelEnv).

Timing: each figure is the best of ``--repeats`` rounds (wall clock), and the rounds of the
contenders of one comparison alternate, so that background load on a shared machine hits them
alike and the ratios stay meaningful. Random actions are drawn before timing and cycled. Peers
that are not installed are skipped with a note.

    python benchmarks/bench_step.py            # full run (a few minutes on 2 cores)
    python benchmarks/bench_step.py --quick    # smoke run (seconds)
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import enclosing_env
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim

N_AGENTS = 5
DT = 0.05


# ---------------------------------------------------------------------- timing
CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}
clock = CLOCKS["wall"]


def best_rates(contenders: dict[str, tuple[Callable[[], Any], int]], repeats: int,
               budget_s: float | None = None) -> dict[str, float]:
    """Best (highest) calls/s of each contender over ``repeats`` rounds of its ``steps`` calls,
    after one warm-up call each. Rounds alternate between the contenders, so that all of them
    meet the same background load (the ratios are what matter); ``budget_s`` cuts the rounds
    short for slow steps."""
    best = dict.fromkeys(contenders, np.inf)
    for step, _ in contenders.values():
        step()
    t_total = time.perf_counter()
    for _ in range(repeats):
        for name, (step, steps) in contenders.items():
            t0 = clock()
            for _ in range(steps):
                step()
            best[name] = min(best[name], (clock() - t0) / steps)
        if budget_s is not None and time.perf_counter() - t_total > budget_s:
            break
    return {name: 1.0 / t for name, t in best.items()}


def best_rate(step: Callable[[], Any], steps: int, repeats: int, budget_s: float | None = None) -> float:
    """``best_rates`` for one contender."""
    return best_rates({"x": (step, steps)}, repeats, budget_s)["x"]


def cycle(items: list[Any]) -> Callable[[], Any]:
    """A function returning the next item of ``items`` on each call, round and round."""
    state = {"k": 0}
    n = len(items)

    def nxt() -> Any:
        k = state["k"]
        state["k"] = k + 1 if k + 1 < n else 0
        return items[k]

    return nxt


# ---------------------------------------------------------------------- the numpy floor
class NumpyFloor:
    """The least a simulator of this task computes per step, in plain numpy: exact ZOH unicycle
    update, distance and bearing of the target (at the origin), and each robot's gaps to its
    angular neighbours (ψ⁻, ψ⁺) by sorting the polar angles."""

    def __init__(self, B: int, n: int, dt: float, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        r = rng.uniform(0.25, 6.0, (B, n))
        a = rng.uniform(-np.pi, np.pi, (B, n))
        self.state = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi, (B, n))], axis=-1)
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


# ---------------------------------------------------------------------- peers
def mpe2_stepper() -> Callable[[], None] | None:
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        return None
    return parallel_stepper(simple_spread_v3.parallel_env(N=N_AGENTS, continuous_actions=True, max_cycles=1000))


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


def vmas_env(B: int, seed: int = 0) -> Any | None:
    """VMAS with 5 DiffDrive agents around a landmark at the origin (collisions off: the
    lightest VMAS world with these dynamics), or None if VMAS is not installed."""
    try:
        import torch
        import vmas
        from vmas.simulator.core import Agent, Landmark, World
        from vmas.simulator.dynamics.diff_drive import DiffDrive
        from vmas.simulator.scenario import BaseScenario
    except ImportError:
        return None

    class DiffDriveAround(BaseScenario):
        """n unicycles (DiffDrive: forward speed and turn rate) and a target landmark."""

        def make_world(self, batch_dim: int, device: Any, **kwargs: Any) -> Any:
            n = kwargs.pop("n_agents", N_AGENTS)
            world = World(batch_dim, device, dt=DT, substeps=1)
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


def vmas_stepper(B: int) -> Callable[[], None] | None:
    env = vmas_env(B)
    if env is None:
        return None
    import torch

    g = torch.Generator().manual_seed(0)
    pool = [[torch.rand(B, 2, generator=g) * 2 - 1 for _ in range(N_AGENTS)] for _ in range(8)]
    nxt = cycle(pool)

    def step() -> None:
        with torch.no_grad():
            env.step(nxt())

    return step


# ---------------------------------------------------------------------- ours
def sim_stepper(B: int, n: int) -> Callable[[], None]:
    """One BatchSim step (physical actions, defaults otherwise), resetting at the time limit."""
    sim = BatchSim(EnclosingConfig(n_agents=n, dt=DT), B)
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


def floor_stepper(B: int, n: int) -> Callable[[], None]:
    fl = NumpyFloor(B, n, DT)
    rng = np.random.default_rng(0)
    pool = [rng.uniform(-1, 1, (B, n, 2)) * np.array([12.0, 50.0]) for _ in range(8)]
    nxt = cycle(pool)
    return lambda: fl.step(nxt())


# ---------------------------------------------------------------------- report
def fmt_rate(x: float | None) -> str:
    return "—" if x is None else f"{x:,.0f}"


def fmt_ratio(a: float | None, b: float | None) -> str:
    return "—" if a is None or b is None else f"{a / b:.2f}×"


def table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    return "\n".join([line, sep, *body])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: tiny sizes and step counts (seconds)")
    p.add_argument("--repeats", type=int, default=None, help="timing rounds per figure (best is kept)")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads for VMAS (default 1: one core, as numpy uses here)")
    p.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                   help="wall: elapsed time (default); cpu: this process's CPU time, steadier on a "
                        "machine shared with other jobs (it does not count time spent descheduled)")
    p.add_argument("--json", type=str, default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    global clock
    clock = CLOCKS[args.clock]
    quick = args.quick
    repeats = args.repeats or (1 if quick else 5)
    batches = (1, 32) if quick else (1, 32, 1024, 8192)
    ns = (5, 50) if quick else (5, 50, 500, 1000)
    notes: list[str] = []
    out: dict[str, Any] = {"quick": quick, "repeats": repeats, "clock": args.clock}

    try:
        import torch

        torch.set_num_threads(args.torch_threads)
        out["torch_threads"] = args.torch_threads
    except ImportError:
        pass
    print(f"enclosing-env {enclosing_env.__version__}, numpy {np.__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}, best of {repeats} round(s), {args.clock} clock{' (quick)' if quick else ''}")

    # 1. ParallelEnv against mpe2
    pz_steps = 50 if quick else 1000
    contenders = {"ours": (parallel_stepper(enclosing_env.parallel_env(n_agents=N_AGENTS, dt=DT, max_cycles=1000)),
                           pz_steps)}
    mpe_step = mpe2_stepper()
    if mpe_step is None:
        notes.append("mpe2 is not installed (pip install mpe2): its row is skipped")
    else:
        contenders["mpe2"] = (mpe_step, pz_steps)
    rates = best_rates(contenders, repeats)
    ours_pz, mpe = rates["ours"], rates.get("mpe2")
    print("\nParallelEnv, n = 5, random actions (env-steps/s; episodes of 1000 steps, resets included)")
    print(table(["environment", "env-steps/s", "µs/step"],
                [["enclosing_env.parallel_env()", fmt_rate(ours_pz), f"{1e6 / ours_pz:.0f}"],
                 ["mpe2 simple_spread_v3 (N=5, continuous)", fmt_rate(mpe),
                  "—" if mpe is None else f"{1e6 / mpe:.0f}"]]))
    if mpe is not None:
        print(f"ours / mpe2 = {ours_pz / mpe:.2f}× (target ≥ 5×)")
    out["parallel_env"] = {"ours": ours_pz, "mpe2": mpe}

    # 2. BatchSim against the floor and VMAS
    rows, out["batch"] = [], {}
    vmas_missing = False
    for B in batches:
        steps = max(2, (20 if quick else 1000) * 32 // max(B, 32))
        contenders = {"ours": (sim_stepper(B, N_AGENTS), steps), "floor": (floor_stepper(B, N_AGENTS), steps)}
        vm_step = None if vmas_missing else vmas_stepper(B)
        if vm_step is None and not vmas_missing:
            vmas_missing = True
            notes.append("vmas is not installed (pip install vmas): its column is skipped")
        if vm_step is not None:
            contenders["vmas"] = (vm_step, max(2, steps // 4))
        rates = {k: B * N_AGENTS * v for k, v in best_rates(contenders, repeats, 1.0 if quick else 30.0).items()}
        ours, floor, vm = rates["ours"], rates["floor"], rates.get("vmas")
        rows.append([str(B), fmt_rate(ours), fmt_rate(floor), fmt_ratio(ours, floor),
                     fmt_rate(vm), fmt_ratio(ours, vm)])
        out["batch"][B] = {"ours": ours, "floor": floor, "vmas": vm}
    print(f"\nBatchSim, n = {N_AGENTS} (agent-steps/s); VMAS on CPU, {args.torch_threads} torch thread(s)")
    print(table(["B", "BatchSim", "numpy floor", "ours/floor", "VMAS DiffDrive", "ours/VMAS"], rows))

    # 3. time per step at B = 1
    rows, out["per_step_B1"] = [], {}
    for n in ns:
        steps = 10 if quick else max(50, 20000 // n)
        env = enclosing_env.parallel_env(n_agents=n, dt=DT, max_cycles=1000)
        rates = best_rates({"sim": (sim_stepper(1, n), steps), "env": (parallel_stepper(env), steps)}, repeats)
        t_sim, t_env = 1e3 / rates["sim"], 1e3 / rates["env"]
        rows.append([str(n), f"{t_sim:.3f}", f"{t_env:.3f}"])
        out["per_step_B1"][n] = {"batchsim_ms": t_sim, "parallel_env_ms": t_env}
    print("\nOne step at B = 1 (ms)")
    print(table(["n", "BatchSim.step", "parallel_env().step"], rows))

    for note in notes:
        print(f"note: {note}")
    out["notes"] = notes
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
