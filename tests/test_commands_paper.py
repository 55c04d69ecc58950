import json

from enclosing_env.cli import main


def test_paper_command_writes_figures_and_metrics(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path), "--max-time", "12", "--snapshots", "2", "6"]) == 0
    for name in ("trajectories", "y_e", "theta_e", "psi_minus", "inputs", "regions"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5000
    m = json.loads((tmp_path / "metrics.json").read_text())
    # Section 5: three robots start in D0, the two others join (all in D0 at 6.33 s)
    assert 5.0 < m["time_all_in_D0"] < 8.0
    assert m["saturation_events"] == 0 and m["robots_that_left_D0_after_entering"] == 0
    assert [seq[0][0] for seq in m["region_sequence"]].count("OUT") == 2
    assert m["gain_warnings"] and "k1" in m["gain_warnings"][0]
    out = capsys.readouterr().out
    assert "time_all_in_S" in out
    assert out.count("note: the paper's gains break an admissibility bound, 0 < k1 <= delta*v_max/R") == 1


def test_paper_command_simulates_its_scenario_once(tmp_path, monkeypatch):
    import warnings

    from enclosing_env.core.sim import BatchSim

    steps = []
    original = BatchSim.step
    monkeypatch.setattr(BatchSim, "step", lambda self, a: steps.append(1) or original(self, a))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the paper's known gain violation is reported, not warned
        assert main(["paper", "--out", str(tmp_path), "--max-time", "0.5", "--snapshots", "0.2", "--quiet"]) == 0
    assert len(steps) == 50  # 0.5 s at dt = 0.01: one rollout, not two
