"""The benchmark scripts run (``--quick``: seconds) and print their tables; peers may be absent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: A hang guard, not a speed target: in a fresh clone the script first compiles the numba core
#: (bench_ppo --quick: about 105 s on two idle cores, most of it compiling), and CI machines are shared.
TIMEOUT_S = 600


def _run(script: str, tmp_path: Path) -> tuple[str, dict]:
    out = tmp_path / f"{script}.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / f"{script}.py"), "--quick", "--json", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout, json.loads(out.read_text())


def test_bench_step_quick(tmp_path: Path):
    """The smallest grid, with the peers hidden (importing torch and mpe2 alone takes longer than
    the run): every own contender is timed, and the missing peers are reported on MISSING lines
    and fail the run (exit 3) rather than being dropped silently."""
    hide = tmp_path / "hide"
    for peer in ("mpe2", "vmas"):
        (hide / peer).mkdir(parents=True)
        (hide / peer / "__init__.py").write_text("raise ImportError('hidden for the test')\n")
    out = tmp_path / "bench_step.json"
    # NUMBA_DISABLE_JIT: the bare kernel runs as Python (a fresh clone would compile it first)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(hide), str(ROOT)]), NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_step.py"), "--quick", "--json", str(out),
                           "--ns", "5", "--batches", "1", "4", "--repeats", "1", "--round-s", "0.001"],
                          cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
    text, data = proc.stdout, json.loads(out.read_text())
    assert proc.returncode == 3, text + proc.stderr
    assert "MISSING: mpe2" in text and "MISSING: vmas" in text and len(data["missing"]) == 2
    assert "ParallelEnv, n = 5" in text and "numpy floor" in text and "bare kernel" in text and "goal " in text
    assert data["parallel_env"]["ours"] > 0 and data["parallel_env"]["ours_us"]["adapter"] > 0
    assert data["parallel_env"]["mpe2"] is None
    for B in ("1", "4"):
        rates = data["grid"]["5"][B]["agent_steps_per_s"]
        assert rates["ours"] > 0 and rates["floor"] > 0 and rates["kernel"] > 0
        assert "vmas" not in rates and "mpe2" not in rates
        # the previous package runs wherever git has its commit (a shallow clone may not)
        assert ("previous" in rates) == (data["previous"] is not None)


def test_bench_ppo_quick(tmp_path: Path):
    pytest.importorskip("stable_baselines3")
    text, data = _run("bench_ppo", tmp_path)
    assert "EnclosingVecEnv" in text and "env share" in text
    assert "issue" not in text  # the output stands alone (no stale tracker numbers)
    ours = data["paths"]["EnclosingVecEnv (this package)"]
    assert ours["timesteps"] > 0 and 0 < ours["env_share"] < 1
