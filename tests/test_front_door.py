"""What a new user meets first: commands write under runs/, ENCLOSING_ENV_BUDGET=tiny makes any
command cheap, figures of empty runs say "no data"."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
import pytest

from enclosing_env.cli import build_parser, main
from enclosing_env.commands._budget import VARIABLE, apply_budget
from enclosing_env.render import stats
from enclosing_env.training.task import LEARNING_CURVE_COLUMNS


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser, _ = build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_no_command_writes_outside_runs_by_default() -> None:
    for name, sub in _subparsers().items():
        out = next((a for a in sub._actions if a.dest == "out"), None)
        if out is not None:
            assert out.default is not None and str(out.default).startswith("runs/"), (name, out.default)
            assert "docs" not in str(out.default), name


def test_evaluate_without_out_writes_under_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "--episodes", "1", "--max-time", "0.3", "--quiet", "--no-plots"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    assert (tmp_path / "runs" / "evaluate" / "summary.json").exists()


def test_tiny_budget_caps_what_is_larger_and_keeps_what_is_smaller(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    parsers = _subparsers()
    monkeypatch.setenv(VARIABLE, "tiny")
    args = apply_budget(parsers["evaluate"].parse_args([]))
    assert args.episodes == 2 and args.cfg_max_time == 2.0
    assert f"{VARIABLE}=tiny: episodes=2, max_time=2" in capsys.readouterr().err
    args = apply_budget(parsers["evaluate"].parse_args(["--episodes", "1", "--max-time", "0.5"]))
    assert args.episodes == 1 and args.cfg_max_time == 0.5
    args = apply_budget(parsers["train"].parse_args([]))
    assert args.timesteps == 512 and args.eval_episodes == 2 and args.eval_freq == 256
    args = apply_budget(parsers["evaluate"].parse_args(["--preset", "realistic"]))
    assert args.cfg_max_time == 21.0  # failures from t = 20 s on: the episode reaches past it
    info = parsers["info"].parse_args(["--preset", "realistic"])
    info.command = "info"
    assert "cfg_max_time" not in vars(apply_budget(info))  # simulates nothing: shown as given
    monkeypatch.delenv(VARIABLE)
    assert apply_budget(parsers["evaluate"].parse_args([])).episodes == 200  # unset: nothing changes


def test_tiny_budget_reaches_the_command_and_a_bad_value_is_refused(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv(VARIABLE, "tiny")
    assert main(["evaluate", "--out", str(tmp_path / "e"), "--quiet", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "episodes                                 2\n" in text and ", 2 s, seed 0" in text
    monkeypatch.setenv(VARIABLE, "huge")
    assert main(["evaluate", "--out", str(tmp_path / "e"), "--quiet"]) == 2
    assert f"{VARIABLE}='huge' is invalid: must be 'tiny' or unset" in capsys.readouterr().err


# ---------------------------------------------------------------------- empty figures
def _texts(monkeypatch: pytest.MonkeyPatch, draw) -> list[str]:  # noqa: ANN001 - a plotting call
    figs = []
    monkeypatch.setattr(stats, "_save", lambda fig, path, dpi: figs.append(fig) or Path(path))
    draw()
    return [t.get_text() for ax in figs[0].axes for t in ax.texts]


def _curve(path: Path, rows: list[dict[str, float]]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=LEARNING_CURVE_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def test_a_learning_curve_without_a_converged_evaluation_says_no_data(tmp_path, monkeypatch) -> None:
    row = dict.fromkeys(LEARNING_CURVE_COLUMNS, 0.0) | {"median_convergence_time_fine": float("nan")}
    short = _curve(tmp_path / "short.csv", [row | {"timesteps": 512}])
    texts = _texts(monkeypatch, lambda: stats.plot_learning_curves({"short": short}, tmp_path / "a.png"))
    assert texts == ["no data\n(no episode converged)"]
    empty = _curve(tmp_path / "empty.csv", [])
    texts = _texts(monkeypatch, lambda: stats.plot_learning_curves({"empty": empty}, tmp_path / "b.png"))
    assert texts == ["no data\n(no evaluation during training yet)"] * 2
    good = _curve(tmp_path / "good.csv", [row | {"timesteps": 512, "median_convergence_time_fine": 4.0}])
    assert _texts(monkeypatch, lambda: stats.plot_learning_curves({"good": good}, tmp_path / "c.png")) == []


def test_other_empty_figures_say_no_data(tmp_path, monkeypatch) -> None:
    nan = np.full(3, np.nan)
    cols = {"convergence_time": nan, "convergence_time_fine": nan}
    assert _texts(monkeypatch, lambda: stats.plot_convergence_histogram(cols, tmp_path / "h.png")) == [
        "no data\n(no episode converged)"]
    assert _texts(monkeypatch, lambda: stats.plot_study([], tmp_path / "s.png")) == ["no data\n(no cell)"] * 4
    band = (np.arange(3.0), np.full((3, 3), np.nan))
    assert _texts(monkeypatch, lambda: stats.plot_spacing_band(*band, tmp_path / "b.png")) == [
        "no data\n(no spacing error recorded)"]
    assert _texts(monkeypatch, lambda: stats.plot_spacing_bands({}, tmp_path / "c.png")) == ["no data\n(no policy)"]
    ok = {"convergence_time": np.array([1.0, np.nan]), "convergence_time_fine": np.array([2.0, np.nan])}
    assert _texts(monkeypatch, lambda: stats.plot_convergence_histogram(ok, tmp_path / "h.png")) == []


# ---------------------------------------------------------------------- the install
def test_the_core_install_already_has_the_gymnasium_that_ray_pins() -> None:
    """`pip install -e .` then the test extras (rllib): Ray pins gymnasium exactly, so the core range
    must admit that version and nothing newer, or the second install downgrades the first's."""
    tomllib = pytest.importorskip("tomllib")
    from packaging.requirements import Requirement

    root = Path(__file__).resolve().parents[1]
    meta = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    core = next(Requirement(r) for r in meta["dependencies"] if r.startswith("gymnasium"))
    ray = next(Requirement(r) for r in meta["optional-dependencies"]["rllib"] if r.startswith("ray"))
    metadata = pytest.importorskip("importlib.metadata")
    try:
        ray_requires = metadata.requires("ray") or []
    except metadata.PackageNotFoundError:
        pytest.skip("ray is not installed")
    assert metadata.version("ray") in ray.specifier
    pin = next(Requirement(r) for r in ray_requires if r.startswith("gymnasium") and "rllib" in r)
    (version,) = [s.version for s in pin.specifier if s.operator == "=="]
    major, minor, patch = (int(x) for x in version.split("."))
    newer = [f"{major}.{minor}.{patch + 1}", f"{major}.{minor + 1}.0", f"{major + 1}.0.0"]
    assert core.specifier.contains(version), (str(core), version)
    assert not [v for v in newer if core.specifier.contains(v)], (str(core), version)  # pip would pick a newer one


# ---------------------------------------------------------------------- the one command that writes docs/
def test_publish_lists_its_jobs_and_stages_every_output_under_runs(tmp_path: Path, capsys) -> None:
    from enclosing_env import publish

    assert publish.main(["--list", "--root", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []  # --list runs nothing
    for job in publish.JOBS:
        assert f"{job.name}: " in text and all(f"docs/{job.dest}/{f}".replace("/./", "/") in text for f in job.files)
        for flag, value in zip(job.argv, job.argv[1:]):
            if flag in ("--out", "--figure", "--still"):
                assert value.startswith("{out}"), (job.name, flag, value)  # staged, then copied


def test_publish_regenerates_a_page_into_docs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    from enclosing_env import publish, reference

    monkeypatch.setenv(VARIABLE, "tiny")
    before = (publish.ROOT / "docs" / "observation.md").stat().st_mtime_ns
    assert publish.main(["--only", "observation"]) == 2  # token results never reach the checkout's docs/
    assert "are not published" in capsys.readouterr().err
    assert (publish.ROOT / "docs" / "observation.md").stat().st_mtime_ns == before
    (tmp_path / "docs").mkdir()
    assert publish.main(["--only", "observation", "paper_gif", "--root", str(tmp_path)]) == 0
    assert (tmp_path / "docs" / "observation.md").read_text() == reference.document()
    assert (tmp_path / "docs" / "img" / "paper.gif").stat().st_size > 1000
    assert (tmp_path / "docs" / "img" / "paper_frame.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["docs", "runs"]
