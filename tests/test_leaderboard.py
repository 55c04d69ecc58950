"""The leaderboard (enclosing_env.leaderboard and its command)."""

from __future__ import annotations

import csv
import math
import os
import time
from pathlib import Path

import pytest

from enclosing_env.cli import main
from enclosing_env.core.config import PRESETS, EnclosingConfig
from enclosing_env.leaderboard import (
    ROW_KEYS,
    Registered,
    condition_config,
    families,
    markdown,
    run_leaderboard,
    summary_markdown,
    winners,
)

REPO = Path(__file__).resolve().parents[1]


def test_families_are_the_presets_one_per_world_model() -> None:
    conds = families()
    assert [c.name for c in conds] == ["ideal", "noisy", "dropout", "moving constant", "moving random_walk",
                                       "moving circle", "moving evasive", "actuators", "failures", "stall"]
    base = EnclosingConfig(max_time=60.0)
    by = {c.name: condition_config(base, 5, c) for c in conds}
    assert by["ideal"].ideal and not any(c.ideal for k, c in by.items() if k != "ideal")
    assert by["noisy"].sensor_noise == EnclosingConfig(**PRESETS["noisy"]).sensor_noise
    for k in ("constant", "random_walk", "circle", "evasive"):
        tm = by[f"moving {k}"].target_motion
        assert (tm.kind, tm.speed) == (k, 0.3)
    assert by["failures"].failures.mode == "vanish" and by["stall"].failures.mode == "stall"
    assert {c.n_agents for c in by.values()} == {5}
    # failure times follow the episode when asked
    short = families(failure_time=(2.0, 3.0))
    assert condition_config(base, 3, short[-1]).failures.time == (2.0, 3.0)


def test_observation_groups_are_added_never_replaced() -> None:
    moving = next(c for c in families() if c.name == "moving constant")
    cfg = Registered("cyclic_pursuit").cell_config(condition_config(EnclosingConfig(), 5, moving))
    assert set(cfg.obs_extras) >= {"neighbours", "rates"}
    dropout = next(c for c in families() if c.name == "dropout")
    cfg = Registered("hybrid_safe").cell_config(condition_config(EnclosingConfig(), 5, dropout))
    assert set(cfg.obs_extras) >= {"nearest", "age"}


def _tiny(n=(3,), names=("ideal", "noisy", "failures")):
    base = EnclosingConfig(max_time=6.0, init="in_range")
    conds = [c for c in families(failure_time=(2.0, 3.0)) if c.name in names]
    return base, list(n), conds


def test_rows_share_their_starts() -> None:
    base, ns, conds = _tiny()
    rows = run_leaderboard([Registered("zero"), Registered("hybrid")], base, ns, conds, episodes=3, seed=4)
    assert [(r["condition"], r["policy"]) for r in rows] == [(c.name, p) for c in conds for p in ("zero", "hybrid")]
    assert all(set(ROW_KEYS) <= set(r) for r in rows)
    zero = {r["condition"]: r for r in rows if r["policy"] == "zero"}
    # robots that never move: noise changes nothing the truth sees, from the same starts
    assert zero["ideal"]["min_distance_min"] == zero["noisy"]["min_distance_min"]
    assert zero["ideal"]["success_rate"] == 0.0
    assert not math.isnan(zero["failures"]["min_distance_min"])
    md = markdown(rows, 3, 6.0, 0.05)
    assert "| ideal | hybrid |" in md and "### n = 3" in md
    head, sep = md.split("### n = 3\n", 1)[1].strip().splitlines()[:2]
    assert sep.count("---") == head.replace("\\|", "").count("|") - 1 == 15  # one separator per column
    assert "| zero |" in summary_markdown(rows)
    best = winners(rows)
    assert [w["condition"] for w in best] == [c.name for c in conds]
    assert {w["policy"] for w in best} == {"none"}  # 6 s episodes: nobody holds a formation for 5 s


def _cell(policy: str, successes: int, episodes: int = 40, fine: float = 0.0, pairs: float = 0.0,
          safe: int | None = None) -> dict:
    return {"n": 5, "condition": "actuators", "policy": policy, "episodes": episodes,
            "success_rate": successes / episodes, "success_rate_fine": fine, "pair_below_10cm_rate": pairs,
            "safe_success_rate": (successes if safe is None else safe) / episodes,
            "convergence_time_median": 10.0}


def test_winners_name_the_controllers_the_episodes_cannot_tell_apart() -> None:
    rows = [_cell("a", 38), _cell("b", 40), _cell("c", 30), _cell("d", 40, pairs=0.05)]
    (w,) = winners(rows)
    assert w["policy"] == "b"  # 40/40, and fewer close pairs than d
    # 38/40 against 40/40: p = 0.49, a tie; 30/40: p = 0.001, a loss; d's 40/40: p = 1
    assert w["tied"] == "a (95%, p = 0.49); d (100%, p = 1.00)"
    (w,) = winners(rows, alpha=0.5)
    assert w["tied"] == "d (100%, p = 1.00)"
    (w,) = winners([_cell("a", 0), _cell("b", 0)])
    assert w["policy"] == "none" and w["tied"] == ""
    # the same rates out of 400 episodes are told apart
    (w,) = winners([_cell("a", 380, 400), _cell("b", 400, 400)])
    assert w["policy"] == "b" and w["tied"] == ""


def test_winners_by_safe_success() -> None:
    # b succeeds in every episode but leaves D0 in 12 of them; a succeeds in 39, all safe
    rows = [_cell("a", 39), _cell("b", 40, safe=28), _cell("c", 36, safe=36)]
    (w,) = winners(rows)
    assert w["policy"] == "b" and w["tied"] == "a (98%, p = 1.00); c (90%, p = 0.12)"
    (w,) = winners(rows, key="safe_success_rate")
    assert w["policy"] == "a" and w["safe_success_rate"] == 39 / 40
    assert w["tied"] == "c (90%, p = 0.36)"  # b's 28/40 against 39/40: p < 0.05
    # equal safe success: the success at 0.05 decides
    (w,) = winners([_cell("a", 30, safe=20), _cell("b", 36, safe=20)], key="safe_success_rate")
    assert w["policy"] == "b"
    (w,) = winners([_cell("a", 40, safe=0), _cell("b", 3, safe=0)], key="safe_success_rate")
    assert w["policy"] == "none" and w["tied"] == ""
    with pytest.raises(ValueError, match="key='pairs' is invalid"):
        winners(rows, key="pairs")


def test_quick_mode_end_to_end(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    assert main(["leaderboard", "--quick", "--quiet", "--out", "lb"]) == 0
    assert time.perf_counter() - t0 < 120
    with open(tmp_path / "lb" / "leaderboard.csv") as f:
        rows = list(csv.DictReader(f))
    policies = ["hybrid", "hybrid_smooth", "hybrid_safe", "splay", "cyclic_pursuit", "moving_target", "ceccarelli"]
    assert list(dict.fromkeys(r["policy"] for r in rows)) == policies
    assert len(rows) == len(policies) * len(families())
    assert {r["n"] for r in rows} == {"3"} and {r["episodes"] for r in rows} == {"2"}
    assert (tmp_path / "lb" / "leaderboard.png").stat().st_size > 0
    text = (tmp_path / "lb" / "leaderboard.md").read_text()
    assert "| moving circle | moving_target |" in text and "Best controller per cell" in text
    assert "not told apart at tol 0.05 (Fisher p >= 0.05)" in text
    assert "counting only the safe successes" in text and "not told apart in safe success" in text


def test_command_refuses_a_bad_policy_before_running(capsys, tmp_path) -> None:
    assert main(["leaderboard", "--policy", "nope", "--quick", "--quiet", "--out", str(tmp_path / "lb")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enclosing-env leaderboard: error: policy 'nope'") and err.count("\n") == 1
    assert not (tmp_path / "lb").exists()


@pytest.mark.slow
def test_ray_gives_the_rows_of_a_local_run(monkeypatch) -> None:
    pytest.importorskip("ray")
    # local Ray workers import this checkout (they inherit the environment of the driver)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    base, ns, conds = _tiny(names=("ideal", "noisy"))
    entries = [Registered("hybrid")]
    local = run_leaderboard(entries, base, ns, conds, episodes=2, seed=1)
    remote = run_leaderboard(entries, base, ns, conds, episodes=2, seed=1, address="local")
    assert len(remote) == len(local)
    for a, b in zip(local, remote):
        assert a.keys() == b.keys()
        for k in a:
            if k != "wall_time_s":  # identical, NaN included
                assert a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k])), k


def test_merge_keeps_earlier_rows_and_adds_the_new_ones(tmp_path) -> None:
    first = tmp_path / "a"
    quick = ["leaderboard", "--quick", "--quiet", "--max-time", "2", "--kind", "constant"]
    assert main([*quick, "--policy", "hybrid", "--policy", "zero", "--out", str(first)]) == 0
    second = tmp_path / "b"
    assert main([*quick, "--policy", "zero", "--policy", "splay", "--merge", str(first / "leaderboard.csv"),
                 "--out", str(second)]) == 0
    with open(first / "leaderboard.csv") as f:
        old = list(csv.DictReader(f))
    with open(second / "leaderboard.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(dict.fromkeys(r["policy"] for r in rows)) == ["hybrid", "zero", "splay"]
    assert [r for r in rows if r["policy"] == "hybrid"] == [r for r in old if r["policy"] == "hybrid"]
    conds = list(dict.fromkeys(r["condition"] for r in old))
    assert [r["condition"] for r in rows][::3] == conds  # grouped by condition, in the earlier order
    text = (second / "leaderboard.md").read_text()
    assert "| ideal | splay |" in text
    n_new = sum(r["policy"] in ("zero", "splay") for r in rows)
    assert f"{len(rows)} cells ({n_new} cells computed in " in text
    assert f"merged from {first / 'leaderboard.csv'}" in text
    assert main([*quick, "--episodes", "3", "--policy", "zero", "--merge", str(first / "leaderboard.csv"),
                 "--out", str(tmp_path / "c")]) == 2
    assert main([*quick, "--merge", str(tmp_path / "nothing.csv"), "--out", str(tmp_path / "d")]) == 2
