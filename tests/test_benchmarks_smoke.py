"""The benchmark scripts run (``--quick``: seconds) and print their tables; peers may be absent."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, tmp_path: Path) -> tuple[str, dict]:
    out = tmp_path / f"{script}.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / f"{script}.py"), "--quick", "--json", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout, json.loads(out.read_text())


def test_bench_step_quick(tmp_path: Path):
    text, data = _run("bench_step", tmp_path)
    assert "ParallelEnv, n = 5" in text and "numpy floor" in text and "One step at B = 1" in text
    assert data["parallel_env"]["ours"] > 0
    assert all(row["ours"] > 0 and row["floor"] > 0 for row in data["batch"].values())
    for peer, key in (("mpe2", data["parallel_env"]["mpe2"]), ("vmas", data["batch"]["1"]["vmas"])):
        assert (key is None) == any(peer in note for note in data["notes"])  # skipped ⇔ noted


def test_bench_ppo_quick(tmp_path: Path):
    pytest.importorskip("stable_baselines3")
    text, data = _run("bench_ppo", tmp_path)
    assert "EnclosingVecEnv" in text and "env share" in text
    ours = data["paths"]["EnclosingVecEnv (this package)"]
    assert ours["timesteps"] > 0 and 0 < ours["env_share"] < 1
