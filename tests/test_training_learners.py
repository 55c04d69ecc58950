"""The learner families page: seed bands, the selected checkpoint's row, the page and figure."""

import json

import numpy as np
import pytest

from enclosing_env.cli import main
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.training.learners import LEARNERS, Learner, committed, page, plot_curves, seed_band, summary
from enclosing_env.training.task import LEARNING_CURVE_COLUMNS


def _curve(steps, success, d0=None):
    return {"timesteps": np.asarray(steps, float), "success": np.asarray(success, float),
            "d0_exit_rate": np.asarray(d0 if d0 is not None else np.zeros(len(steps)), float)}


def test_seed_band_interpolates_every_seed_on_the_range_all_cover():
    a = _curve([0, 10, 20], [0.0, 0.5, 1.0])
    b = _curve([5, 15, 25], [0.2, 0.4, 0.6])
    x, mean, lo, hi = seed_band([a, b], points=3)
    np.testing.assert_allclose(x, [5, 12.5, 20])
    ya = [0.25, 0.625, 1.0]              # a at 5, 12.5, 20
    yb = [0.2, 0.35, 0.5]                # b at 5, 12.5, 20
    np.testing.assert_allclose(mean, np.mean([ya, yb], axis=0))
    np.testing.assert_allclose(lo, np.minimum(ya, yb))
    np.testing.assert_allclose(hi, np.maximum(ya, yb))
    with pytest.raises(ValueError, match="at least one"):
        seed_band([])


def _family(tmp_path, seeds_success, selected=None):
    """A fake family: one directory per seed (config.json, an empty model.zip, a learning curve)."""
    dirs = []
    for seed, succ in seeds_success:
        d = tmp_path / f"fam_s{seed}"
        d.mkdir()
        (d / "model.zip").write_bytes(b"")
        meta = {"algo": "PPO", "env": EnclosingConfig().to_dict(), "seed": seed, "total_timesteps": 2000}
        if selected is not None:
            meta["selected"] = {"timesteps": selected}
        dirs.append((d, meta))
        rows = [dict.fromkeys(LEARNING_CURVE_COLUMNS, 0.0) for _ in succ]
        for k, (r, s) in enumerate(zip(rows, succ)):
            r.update(timesteps=1000 * k, wall_s=10.0 * (k + 1), success=s, success_fine=s / 2,
                     median_convergence_time_fine=5.0, d0_exit_rate=0.1 * k)
        lines = [",".join(LEARNING_CURVE_COLUMNS)] + [",".join(str(r[c]) for c in LEARNING_CURVE_COLUMNS) for r in rows]
        (d / "learning_curve.csv").write_text("\n".join(lines) + "\n")
    head, meta = dirs[0]
    meta["replicas"] = [f"../{d.name}" for d, _ in dirs[1:]]
    for d, m in dirs:
        (d / "config.json").write_text(json.dumps(m))
    return Learner("fake", head.name, "nowhere")


def test_summary_reads_the_selected_row_of_every_seed(tmp_path):
    fam = _family(tmp_path, [(0, [0.0, 0.8, 0.6]), (1, [0.2, 0.4, 1.0])])
    s = summary(fam, tmp_path)
    assert s["seeds"] == [0, 1]
    # no recorded selection: the best row by task.best_key (fine success first), the first one on ties
    assert s["success"] == [0.8, 1.0] and s["d0_exit"] == [0.1, 0.2]
    assert s["wall_s"] == [30.0, 30.0] and s["agent_steps"] == [2000.0, 2000.0]
    other = tmp_path / "recorded"
    other.mkdir()
    fam2 = _family(other, [(0, [0.0, 0.8, 0.6])], selected=2000)  # a recorded selection wins
    assert summary(fam2, other)["success"] == [0.6]


def test_page_and_figure_of_a_family(tmp_path):
    fam = _family(tmp_path, [(0, [0.0, 0.8, 0.6]), (1, [0.2, 0.4, 1.0])])
    md = page([fam], root=tmp_path)
    row = "| fake | PPO | 0, 1 | nowhere | ideal | 0.0 M | 30 [30, 30] | 90 [80, 100] | 45 [40, 50] | 15 [10, 20] |"
    assert row in md
    assert plot_curves([fam], tmp_path / "c.png", root=tmp_path).stat().st_size > 0


def test_the_command_tables_every_committed_family(tmp_path, capsys):
    families = committed()
    assert families and set(families) <= set(LEARNERS)
    assert main(["learners", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "learners.md").read_text()
    for fam in families:
        assert f"| {fam.name} |" in md
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
