"""Results files and the leaderboard built from them (enclosing_env.experiments.results, .leaderboard)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from enclosing_env.experiments import leaderboard, protocol, results
from enclosing_env.experiments.bench import EPISODE_COLUMNS

TASKS = ("ideal", "noise", "delay")


def _records(rate: float, seeds=(None,), episodes: int = 10, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for s in seeds:
        for t in TASKS:
            ok = rng.random(episodes) < rate
            eps = {c: [0.5] * episodes for c in EPISODE_COLUMNS}
            eps.update(success=[bool(x) for x in ok], success_fine=[bool(x) for x in ok], safe=[True] * episodes,
                       d0_exit=[False] * episodes, z0_entry=[False] * episodes, min_distance=[0.3] * episodes,
                       start_min_distance=[0.4] * episodes,
                       convergence_time=[float(5 + i) if x else None for i, x in enumerate(ok)])
            out.append({"task": t, "seed": s, "episodes": eps, "wall_time_s": 1.0})
    return out


def _doc(name: str, rate: float, seeds=(None,), seed: int = 0) -> dict:
    kind = "model" if seeds != (None,) else "registered"
    entry = {"name": name, "controller": name, "kind": kind, "composition": []}
    training = {"seeds": list(seeds)} if kind == "model" else None
    return results.build(entry, training, "test", _records(rate, seeds, seed=seed), f"enclosing-env bench {name}")


def test_build_summarizes_each_task_with_intervals():
    recs = _records(1.0)
    recs[0]["episodes"]["safe"][0] = False        # ideal: one unsafe success
    recs[0]["episodes"]["min_distance"][0] = 0.01
    doc = results.build({"name": "x", "controller": "x", "kind": "registered", "composition": []}, None, "test",
                        recs, "cmd")
    s = doc["tasks"]["ideal"]["summary"]
    assert s["success"]["k"] == 10 and s["safe_success"]["k"] == 9 and s["pair_below_5cm"]["k"] == 1
    lo, hi = s["safe_success"]["ci"]
    assert lo < 0.9 < hi and s["min_distance_min"] == 0.01
    assert s["convergence_time_median"]["value"] == 9.5 and s["convergence_time_restricted_mean"] == 9.5
    assert list(doc["tasks"]) == list(TASKS) and doc["evaluation"]["seed"] == protocol.TEST_SEED
    agg = doc["aggregate"]
    assert agg["iqm_safe_success_test_only"]["tasks"] == 1 and agg["iqm_safe_success_all"]["tasks"] == 3
    assert doc["protocol"] == {"version": protocol.VERSION, "fingerprint": protocol.FINGERPRINT}


def test_results_files_round_trip(tmp_path):
    doc = _doc("a", 0.7, seeds=(0, 1, 2))
    path = results.write(doc, tmp_path / "a.json")
    assert results.read(path) == json.loads(json.dumps(doc))
    assert [r["seed"] for r in doc["tasks"]["ideal"]["runs"]] == [0, 1, 2]
    assert doc["training"]["seeds"] == [0, 1, 2]


def test_read_refuses_what_is_not_a_results_file(tmp_path):
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(ValueError, match="is not a results file of schema"):
        results.read(tmp_path / "x.json")
    (tmp_path / "y.json").write_text("not json")
    with pytest.raises(ValueError, match="is not a results file"):
        results.read(tmp_path / "y.json")
    doc = _doc("a", 0.5)
    del doc["tasks"]["ideal"]["runs"][0]["episodes"]["safe"]
    (tmp_path / "z.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="'ideal' has no runs with the columns"):
        results.read(tmp_path / "z.json")


def test_merge_refuses_mixed_versions_splits_tasks_and_episodes():
    a, b = _doc("a", 0.5), _doc("b", 0.9)
    results.check_mergeable([("a", a), ("b", b)])
    old = copy.deepcopy(b)
    old["protocol"]["version"] = "EnclosingBench-v0"
    with pytest.raises(ValueError, match="results of different protocol never merge"):
        results.check_mergeable([("a", a), ("old", old)])
    with pytest.raises(ValueError, match="this package's is"):
        results.check_mergeable([("old", old)])
    val = copy.deepcopy(b)
    val["evaluation"]["split"] = "validation"
    with pytest.raises(ValueError, match="split"):
        results.check_mergeable([("a", a), ("val", val)])
    fewer = copy.deepcopy(b)
    del fewer["tasks"]["delay"]
    with pytest.raises(ValueError, match="tasks"):
        results.check_mergeable([("a", a), ("fewer", fewer)])
    short = results.build(b["entry"], None, "test", _records(0.9, episodes=4), "cmd")
    with pytest.raises(ValueError, match="episodes on 'ideal'"):
        results.check_mergeable([("a", a), ("short", short)])


def test_leaderboard_pages(tmp_path):
    docs = [("s.json", _doc("scripted", 0.5)), ("l.json", _doc("learned", 0.95, seeds=(0, 1, 2), seed=1))]
    paths = leaderboard.pages(docs, tmp_path, note="made in a test")
    assert [p.name for p in paths] == list(leaderboard.FILES)
    md = (tmp_path / "leaderboard.md").read_text()
    head = md.split("## Headline")[1].split("##")[0]
    assert head.index("`learned`") < head.index("`scripted`")        # best IQM first
    assert "0, 1, 2" in head and "[" in head                         # seeds and intervals
    assert "## What learning adds" in md and "made in a test" in md
    rows = (tmp_path / "leaderboard.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * len(TASKS) and "safe_success_lo" in rows[0]


def test_learning_adds_compares_the_same_components_and_says_where_it_loses():
    scripted, learned = _doc("scripted", 1.0), _doc("learned", 0.0, seeds=(0, 1, 2))
    adds = leaderboard.learning_adds([("s", scripted), ("l", learned)])
    assert {r["family"] for r in adds} == {protocol.task(t).family for t in TASKS}
    assert all(r["poi"] == 0.0 for r in adds)
    assert all("learning loses" in leaderboard.adds_sentence(r) for r in adds)
    other = copy.deepcopy(scripted)
    other["entry"]["composition"] = [{"name": "safety_filter", "params": {}}]
    assert leaderboard.learning_adds([("s", other), ("l", learned)]) == []  # no peer with the same components
