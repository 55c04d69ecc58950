"""``enclosing-env bench`` and its ``leaderboard`` alias (enclosing_env.commands.bench)."""

from __future__ import annotations

import json

import pytest

from enclosing_env.cli import main
from enclosing_env.experiments import protocol, results


def test_list_prints_the_tasks_of_a_split(capsys):
    assert main(["bench", "--list"]) == 0
    out = capsys.readouterr().out
    assert protocol.VERSION in out and all(f"| {t.name} |" in out for t in protocol.TASKS)
    assert main(["bench", "--list", "--split", "train"]) == 0
    out = capsys.readouterr().out
    assert "| ideal |" in out and "| delay |" not in out and "validation streams" in out


def test_quick_mode_shows_the_papers_law_succeeding_on_the_ideal_task(tmp_path, capsys):
    assert main(["bench", "hybrid", "--quick", "--tasks", "ideal,team_3", "--quiet", "--out", str(tmp_path)]) == 0
    doc = results.read(tmp_path / "hybrid.test.json")
    assert doc["tasks"]["ideal"]["summary"]["success"]["rate"] > 0
    assert doc["evaluation"]["episodes"] == {"ideal": 4, "team_3": 4}
    assert doc["command"].startswith("enclosing-env bench hybrid") and doc["training"] is None
    assert "IQM safe success" in capsys.readouterr().out


def test_bench_then_merge_builds_the_leaderboard(tmp_path, capsys):
    common = ["--tasks", "ideal,delay", "--episodes", "2", "--quiet", "--out", str(tmp_path / "r")]
    assert main(["bench", "hybrid", *common]) == 0
    assert main(["bench", "zero", "--wrap", "safety_filter", *common]) == 0
    files = sorted(str(p) for p in (tmp_path / "r").glob("*.json"))
    assert [p.rsplit("/", 1)[1] for p in files] == ["hybrid.test.json", "zero+safety_filter.test.json"]
    assert main(["bench", "--merge", *files, "--out", str(tmp_path / "lb")]) == 0
    md = (tmp_path / "lb" / "leaderboard.md").read_text()
    assert "`hybrid`" in md and "`zero+safety_filter`" in md and "## Headline" in md
    assert (tmp_path / "lb" / "profiles.png").stat().st_size > 0
    # a file of another protocol version does not merge, and nothing is written
    doc = json.loads((tmp_path / "r" / "hybrid.test.json").read_text())
    doc["protocol"]["version"] = "EnclosingBench-v0"
    (tmp_path / "old.json").write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["bench", "--merge", files[1], str(tmp_path / "old.json"), "--out", str(tmp_path / "lb2")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enclosing-env bench: error:") and "never merge" in err and err.count("\n") == 1
    assert not (tmp_path / "lb2").exists()


@pytest.mark.parametrize("argv, match", [
    (["bench"], "exactly one of"),
    (["bench", "hybrid", "--list"], "exactly one of"),
    (["bench", "hybrid", "--split", "tests"], "split='tests'"),
    (["bench", "hybrid", "--tasks", "nope"], "task='nope'"),
    (["bench", "hybrid", "--split", "train", "--tasks", "delay"], "not in the 'train' split"),
    (["bench", "hybrid", "--seeds", "0"], "no training seeds"),
    (["bench", "nope"], "policy 'nope'"),
    (["bench", "hybrid", "--wrap", "filter"], "unknown component"),
    (["bench", "hybrid", "--address", "127.0.0.1:1"], "no Ray cluster answers"),
])
def test_errors_are_one_line_and_write_nothing(argv, match, tmp_path, capsys):
    out = tmp_path / "o"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize("entry", ["splay", "random"])  # random draws: its generator is seeded
def test_workers_give_the_same_file(entry, tmp_path):
    base = ["bench", entry, "--tasks", "ideal,noise", "--episodes", "3", "--quiet"]
    assert main([*base, "--out", str(tmp_path / "one")]) == 0
    assert main([*base, "--workers", "2", "--out", str(tmp_path / "two")]) == 0
    a = results.read(tmp_path / "one" / f"{entry}.test.json")
    b = results.read(tmp_path / "two" / f"{entry}.test.json")
    a.pop("command"), b.pop("command")
    assert a == b


@pytest.mark.slow
def test_a_ray_run_gives_the_same_file_as_a_local_one(tmp_path):
    pytest.importorskip("ray")
    base = ["bench", "hybrid", "--tasks", "ideal,vanish", "--episodes", "2", "--quiet"]
    assert main([*base, "--out", str(tmp_path / "local")]) == 0
    assert main([*base, "--address", "local", "--out", str(tmp_path / "ray")]) == 0
    a = results.read(tmp_path / "local" / "hybrid.test.json")
    b = results.read(tmp_path / "ray" / "hybrid.test.json")
    assert a.pop("command") != b.pop("command")
    assert a == b


def test_leaderboard_is_an_alias_of_bench_leaderboard(tmp_path, monkeypatch):
    from enclosing_env.experiments import leaderboard

    monkeypatch.setattr(leaderboard, "rows", lambda: [("zero", "none", None), ("hybrid", "safety_filter", None)])
    assert main(["leaderboard", "--tasks", "ideal", "--episodes", "2", "--workers", "1", "--quiet",
                 "--out", str(tmp_path)]) == 0
    md = (tmp_path / "leaderboard.md").read_text()
    assert "`zero`" in md and "`hybrid+safety_filter`" in md and "Computed by" in md
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["hybrid+safety_filter.test.json",
                                                                       "zero.test.json"]
