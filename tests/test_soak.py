"""The short version of ``benchmarks/soak.py`` (long runs: finite, wrapped, memory flat) and a
smoke run of ``benchmarks/transients.py`` (what the paper does not promise, measured)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_soak_quick() -> None:
    soak = _load("soak")
    results = soak.run(quick=True)
    assert {r.name for r in results} >= {"sim B=1 hybrid", "sim B=1 random", "env hybrid", "env random"}
    for r in results:
        assert r.nonfinite == 0 and r.unwrapped == 0, r
        assert r.rss_growth < 32.0, r  # MiB; the full run's figure is ~0
    traced = [r for r in results if r.traced_kib is not None]
    assert traced and traced[0].traced_kib[1] - traced[0].traced_kib[0] < 100.0  # KiB over ~100 env steps
    assert [r for r in results if r.name.startswith("env hybrid")][0].episodes >= 4  # reset ran too
    assert "µs/step" in soak.format_table(results)


def test_transients_smoke() -> None:
    tr = _load("transients")
    from enclosing_env.core.config import EnclosingConfig

    out = tr.measure(EnclosingConfig(max_time=5.0), episodes=16, seed=1)
    assert all(len(v) == 16 for v in out.values())
    assert np.all(out["ray_crossings_in_range"] <= out["ray_crossings"])
    assert np.all(out["ray_crossings_after_all_in_S"] <= out["ray_crossings"])
    assert np.all(out["near_pairs"] <= out["near_collisions"])
    row = tr.summarize("smoke", out)
    assert row["episodes"] == "16" and "crossing eps" in tr.format_rows([row])
