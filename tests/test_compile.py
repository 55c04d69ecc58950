"""The first run: what is compiled, how numba's inliner copies IR, and the "compiling…" line."""

from __future__ import annotations

import copy
import dataclasses
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from numba.core import ir

from enclosing_env.core import jit
from enclosing_env.core import step as core_step
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim

ROOT = Path(__file__).resolve().parents[1]


def _flat(x: object, prefix: str = "") -> dict[str, object]:
    """Every array and scalar of a record tree (dataclasses of arrays), by dotted name."""
    if dataclasses.is_dataclass(x):
        out: dict[str, object] = {}
        for name, value in vars(x).items():
            out.update(_flat(value, f"{prefix}{name}."))
        return out
    return {prefix.rstrip("."): x}


def _assert_same_bits(a: object, b: object) -> None:
    fa, fb = _flat(a), _flat(b)
    assert fa.keys() == fb.keys()
    for name in fa:
        x, y = fa[name], fb[name]
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, name
            assert x.tobytes() == y.tobytes(), name  # bit for bit (NaN, −0.0 included)
        else:
            assert x == y or (x is None and y is None), name


CONFIGS = [
    EnclosingConfig.preset("paper"),
    EnclosingConfig(n_agents=3, init="square"),
    EnclosingConfig(obs_mode="rl", obs_extras=("nearest", "neighbours")),
    EnclosingConfig(obs_mode="rl_nn", n_agents=8, sensing_radius=12.5),
    EnclosingConfig(n_agents=40, init="mixed"),  # the sweep branch of the minimum distance (n > 32)
    EnclosingConfig(actuator_noise={"v_max_range": (9.0, 12.0)}),  # own bounds per episode, still fused
]


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: f"n{c.n_agents}-{c.obs_mode}-{c.init}")
def test_the_fused_reset_is_the_staged_reset_bit_for_bit(config: EnclosingConfig) -> None:
    P = core_step.make_plan(config)
    assert P.fused
    sim = BatchSim(config, 7)
    sim.reset(seed=3)
    state = dataclasses.replace(sim.world, steps=0)
    starts = [state, dataclasses.replace(state, robots=np.where(np.arange(3) == 2, -0.0, state.robots))]
    for start in starts:
        fused = core_step._reset_fused(P, start)
        staged = core_step._reset_staged(config, P, start)
        _assert_same_bits(fused[1], staged[1])
        _assert_same_bits(fused[0], staged[0])


def test_an_ideal_world_first_run_compiles_the_fused_kernel_and_no_staged_one(tmp_path: Path) -> None:
    """In a fresh cache, a reset and a step of the ideal world leave index files for the fused
    kernel but none for the staged sensing, observation and team kernels."""
    code = ("import numpy as np; from enclosing_env import BatchSim, EnclosingConfig\n"
            "sim = BatchSim(EnclosingConfig(n_agents=3, max_time=0.2), 2); sim.reset(seed=0)\n"
            "sim.step(np.zeros((2, 3, 2)))\n")
    env = {"NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    names = {p.name.split("-")[0] for p in tmp_path.rglob("*.nbi")}
    assert "step._fused_kernel" in names
    assert not names & {"sensing._sense_kernel", "observation._obs_kernel", "metrics._team_kernel",
                        "metrics._min_distance_kernel"}, names


def test_a_world_model_run_compiles_one_specialisation_per_kernel(tmp_path: Path) -> None:
    """Views and broadcasts passed to a kernel (robots[..., :2], broadcast_to) compiled a second
    layout of five kernels; the callers pass contiguous arrays. Only ``_hold_kernel`` has two, one
    per dtype (observations are float32, readings float64)."""
    import pickle

    code = ("import numpy as np; from enclosing_env import BatchSim, EnclosingConfig\n"
            "sim = BatchSim(EnclosingConfig.preset('realistic'), 2); sim.reset(seed=0)\n"
            "for _ in range(3): sim.step(np.zeros((2, sim.n, 2)))\n")
    env = {"NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    counts = {}
    for path in tmp_path.rglob("*.nbi"):
        with path.open("rb") as fh:
            pickle.load(fh)  # numba's version
            _, overloads = pickle.loads(fh.read())
        counts[path.name.split("-")[0]] = len(overloads)
    assert len(counts) > 10 and counts.pop("sensors._hold_kernel") == 2
    assert {name: c for name, c in counts.items() if c != 1} == {}


# ---------------------------------------------------------------------- numba's inliner
def test_inlining_copies_a_callees_scope_once_per_copy(monkeypatch: pytest.MonkeyPatch) -> None:
    """numba deep-copies an inlined callee block by block; with a fresh memo each, every block
    copied the whole scope again (quadratic). ``jit`` makes one copy per callee IR."""
    assert jit.LINEAR_INLINE_COPIES
    copies, depth = [], [0]

    def counting(self: ir.Scope, memo: dict) -> ir.Scope:
        copies.append(depth[0] == 0)  # a scope copied for its own sake, not inside another's copy
        new = object.__new__(ir.Scope)
        memo[id(self)] = new
        depth[0] += 1
        try:
            for name, value in vars(self).items():
                setattr(new, name, copy.deepcopy(value, memo))
        finally:
            depth[0] -= 1
        return new

    monkeypatch.setattr(ir.Scope, "__deepcopy__", counting, raising=False)

    @numba.njit(inline="always")
    def branchy(x: float) -> float:  # many blocks
        y = 0.0
        for i in range(3):
            if x > i:
                y += x
            elif x < -i:
                y -= x
            else:
                y *= 2.0
        return y

    @numba.njit
    def caller(x: float) -> float:
        return branchy(x) + branchy(-x)

    assert caller(1.5) == branchy.py_func(1.5) + branchy.py_func(-1.5)
    # two call sites, two copies of the callee each (numba keeps an unmutated one); block by block
    # with a fresh memo it was one per block and copy (36 here)
    assert sum(copies) == 2 * 2


# ---------------------------------------------------------------------- the notice
def test_the_notice_is_printed_once_and_only_for_a_cold_cache(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setitem(jit._NOTICE, "said", False)
    monkeypatch.setitem(jit._NOTICE, "enabled", True)
    warm = core_step._fused_kernel
    sim = BatchSim(EnclosingConfig(n_agents=3), 1)
    sim.reset(seed=0)
    sim.step(np.zeros((1, 3, 2)))  # compiled (or loaded) here
    assert jit.is_cached(warm) or jit.JIT_DISABLED
    assert not jit.notice_compiling([warm], 5.0)

    @numba.njit(cache=True)
    def never_compiled(x: float) -> float:
        return x + 1.0

    assert not jit.is_cached(never_compiled)
    assert jit.notice_compiling([warm, never_compiled], 7.4)
    assert not jit.notice_compiling([never_compiled], 7.4)  # once per process
    assert capsys.readouterr().err == "compiling the simulator's kernels (first run only, about 7 s)…\n"
    monkeypatch.setitem(jit._NOTICE, "said", False)
    monkeypatch.setitem(jit._NOTICE, "enabled", False)  # the library (not the command line) is silent
    assert not jit.notice_compiling([never_compiled], 7.4)


def test_a_first_command_says_it_is_compiling_before_the_progress_bar(tmp_path: Path) -> None:
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin",
           "MPLBACKEND": "Agg"}
    argv = [sys.executable, "-m", "enclosing_env", "evaluate", "--episodes", "2", "--max-time", "0.2",
            "--n-agents", "3", "--out", str(tmp_path / "e"), "--no-plots"]
    cold = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert cold.returncode == 0, cold.stderr
    lines = cold.stderr.splitlines()
    assert lines[0].startswith("compiling the simulator's kernels (first run only, about ")
    warm = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert warm.returncode == 0 and "compiling" not in warm.stderr
