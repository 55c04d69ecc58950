"""Training end to end (small): PPO through the adapter, save, load as a Policy, evaluate, compare."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from enclosing_env.cli import main  # noqa: E402
from enclosing_env.core.observation import layout_for  # noqa: E402
from enclosing_env.evaluation import evaluate  # noqa: E402
from enclosing_env.training.sb3 import SB3Policy, train  # noqa: E402
from enclosing_env.training.task import evaluation_config, training_config  # noqa: E402

MODEL = Path(__file__).resolve().parents[1] / "baselines" / "models" / "ppo_n5"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    cfg = training_config(max_time=4.0, n_agents=3)
    return train(cfg, tmp_path_factory.mktemp("ppo"), total_timesteps=3000, n_envs=4, seed=1,
                 algo_kwargs={"n_steps": 32, "batch_size": 128, "n_epochs": 1}, eval_episodes=4,
                 eval_freq=1500, checkpoint_freq=1500, progress=False)


def test_run_directory_contents(run_dir):
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "learning_curve.csv", "learning_curve.png"):
        assert (run_dir / name).exists(), name
    assert any((run_dir / "checkpoints").iterdir())
    assert (run_dir / "best" / "model.zip").exists()


def test_loaded_policy_matches_the_model(run_dir):
    pol = SB3Policy.load(run_dir)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(7, pol.model.observation_space.shape[0])).astype(np.float32)
    expected, _ = pol.model.predict(pol.normalize(obs), deterministic=True)
    np.testing.assert_allclose(pol.act(obs), np.clip(expected, -1, 1) * pol.action_scale)
    assert pol.act(obs[None, :3]).shape == (1, 3, 2)  # any leading shape
    np.testing.assert_array_equal(pol.act(obs), pol.act(obs))


def test_evaluate_and_compare_end_to_end(run_dir, tmp_path):
    pol = SB3Policy.load(run_dir)
    cfg = evaluation_config(pol.train_config, init="in_range", max_time=3.0)
    ev = evaluate(pol, cfg, episodes=4, seed=0, batch_size=4)
    assert len(ev) == 4
    out = tmp_path / "cmp"
    assert main(["compare", "--model", str(run_dir), "--episodes", "3", "--max-time", "2", "--sweep-n-agents", "4",
                 "--hybrid-dt", "0.05", "--out", str(out)]) == 0
    md = (out / "comparison.md").read_text()
    assert md.count("| learned |") == 3 and md.count("| hybrid |") == 5
    for name in ("comparison.csv", "summary.json", "spacing_error.png", "trajectories_side_by_side.png",
                 "learning_curve.png"):
        assert (out / name).exists(), name


def test_sac_trains_through_the_adapter(tmp_path):
    cfg = training_config(max_time=2.0, n_agents=2)
    run = train(cfg, tmp_path / "sac", total_timesteps=400, n_envs=2, seed=0, algo="SAC",
                algo_kwargs={"learning_starts": 100, "batch_size": 32, "buffer_size": 1000},
                eval_episodes=2, eval_freq=10_000, checkpoint_freq=0, progress=False)
    pol = SB3Policy.load(run)
    assert pol.act(np.zeros((2, pol.model.observation_space.shape[0]), np.float32)).shape == (2, 2)


def test_recurrent_ppo_trains_over_team_sizes_and_periods_and_keeps_a_memory_per_robot(tmp_path):
    pytest.importorskip("sb3_contrib")
    cfg = training_config(max_time=2.0, n_agents=3)
    run = train(cfg, tmp_path / "rppo", total_timesteps=1200, n_envs=4, seed=0, algo="RecurrentPPO",
                algo_kwargs={"n_steps": 16, "batch_size": 64, "n_epochs": 1}, conditions="ideal,team_4,period_012",
                eval_conditions="ideal", eval_episodes=2, eval_freq=0, checkpoint_freq=0, progress=False,
                lstm_hidden=8)
    pol = SB3Policy.load(run)
    assert pol.recurrent and pol.run_meta["lstm_hidden"] == 8
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2, 3, pol.model.observation_space.shape[0])).astype(np.float32)
    first = pol.act(obs)
    # the same observation after a step differs (the memory moved); after reset() it is the first again
    assert not np.allclose(pol.act(obs), first)
    pol.reset()
    np.testing.assert_allclose(pol.act(obs), first)
    # reset(mask) restarts only the masked robots; the others keep their memory
    again = pol.act(obs)
    pol.reset(np.array([True] + [False] * 5))
    a = pol.act(obs).reshape(6, 2)
    np.testing.assert_allclose(a[0], first.reshape(6, 2)[0], rtol=1e-6)
    assert not np.allclose(a[1:], again.reshape(6, 2)[1:])
    with pytest.raises(ValueError, match="boolean mask"):
        pol.reset(3)
    with pytest.raises(ValueError, match="lstm_hidden=0"):
        train(cfg, tmp_path / "bad", total_timesteps=100, n_envs=2, algo="RecurrentPPO", lstm_hidden=0,
              progress=False)
    assert not (tmp_path / "bad").exists()


@pytest.mark.skipif(not (MODEL / "model.zip").exists(), reason="no committed model yet")
def test_committed_model_loads_and_acts():
    pol = SB3Policy.load(MODEL)
    cfg = evaluation_config(pol.train_config, init="in_range", max_time=5.0)
    ev = evaluate(pol, cfg, episodes=2, seed=0, batch_size=2)
    assert len(ev) == 2 and np.isfinite(ev.columns["final_spacing_error"]).all()


@pytest.mark.skipif(not (MODEL / "model.zip").exists(), reason="no committed model yet")
def test_a_learned_policy_refuses_observations_that_are_not_real_numbers():
    pol = SB3Policy.load(MODEL)
    obs = np.zeros((2, pol.model.observation_space.shape[0]), np.float32)
    assert pol.act(obs).shape == (2, 2)
    for bad, dtype in ((obs.astype(str), "<U"), (obs.astype(np.complex64), "complex64"), (obs > 0, "bool")):
        with pytest.raises(ValueError, match=f"observation.*dtype {dtype}"):
            pol.act(bad)


COMMITTED = sorted(p.parent for p in (MODEL.parent).glob("*/config.json"))  # a controller may reuse weights
@pytest.mark.parametrize("model_dir", COMMITTED, ids=lambda p: p.name)
def test_committed_models_load_and_act_under_every_task(model_dir):
    """Every committed model, as a benchmark entry with its own components, builds and acts on
    every task of the protocol (3 s of each: loading and acting, not the figures)."""
    from enclosing_env.experiments.protocol import TASKS
    from enclosing_env.training.entries import resolve

    _, training, runs = resolve(str(model_dir))
    assert training["seeds"] and all(r.seed in training["seeds"] for r in runs)
    for task in TASKS:
        pol, cfg = runs[0].build(task)
        short = {"max_time": 3.0}
        if cfg.failures.mode != "none":
            f = cfg.failures
            short["failures"] = {"mode": f.mode, "count": 1, "time": (1.0, 1.5), "detect": f.detect}
        cfg = cfg.replace(**short)
        ev = evaluate(pol, cfg, episodes=2, seed=0, batch_size=2)
        assert len(ev) == 2, task.name
        assert np.isfinite(ev.columns["min_distance"]).all(), task.name
        acts = pol.act(np.zeros((3, 2, layout_for(cfg).dim), np.float32))
        assert acts.shape == (3, 2, 2) and np.isfinite(acts).all(), task.name


def test_train_command_relative_out_summary_and_no_stale_files(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    stale = Path("run") / "checkpoints" / "model_999_steps.zip"
    stale.parent.mkdir(parents=True)
    stale.write_text("from an earlier run")
    args = ["train", "--timesteps", "400", "--n-envs", "2", "--n-agents", "2", "--max-time", "1",
            "--eval-episodes", "2", "--eval-max-time", "1", "--eval-freq", "0", "--checkpoint-freq", "0",
            "--algo-kwargs", '{"n_steps": 32, "batch_size": 64, "n_epochs": 1}', "--quiet", "--out", "run"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "PPO learned, after" in out and "success" in out and "final spacing error" in out
    assert not stale.exists() and not Path("run/checkpoints").exists()  # nothing left from the earlier run
    assert Path("run/model.zip").exists()
    assert len(Path("run/learning_curve.csv").read_text().splitlines()) == 2  # --eval-freq 0: the final point only
    # compare from the same working directory, relative paths only
    assert main(["compare", "--model", "run", "--episodes", "2", "--max-time", "1", "--sweep-n-agents",
                 "--hybrid-dt", "0.1", "--out", "cmp", "--quiet"]) == 0
    assert Path("cmp/comparison.md").exists()
    assert SB3Policy.load("run/best").train_config == SB3Policy.load("run").train_config  # best/ uses the run's


def _copy_model(tmp_path, name="ppo_n5", **changes):
    """A copy of a committed run directory whose config.json has ``changes`` (None: delete)."""
    import json
    import shutil

    run = tmp_path / name
    shutil.copytree(MODEL.parent / name, run)
    meta = json.loads((run / "config.json").read_text())
    meta.update(changes)
    (run / "config.json").write_text(json.dumps(meta))
    return run


@pytest.mark.parametrize("changes, field", [
    (dict(env=None), "env=None"), (dict(env=[1, 2]), r"env=\[1, 2\]"), (dict(env={"dt": -1.0}), "env.*dt=-1.0"),
    (dict(algo="common"), "algo='common'"), (dict(algo=5), "algo=5"), (dict(weights_from=3), "weights_from=3"),
    (dict(safety_filter=[1]), r"safety_filter=\[1\]"), (dict(estimator={"accel": "fast"}), "estimator=.*accel"),
])
def test_a_malformed_config_json_is_a_value_error_naming_the_directory_and_the_field(tmp_path, changes, field):
    import re

    from enclosing_env.training.sb3 import check_model_dir, load_controller

    run = _copy_model(tmp_path, **changes)
    for load in (check_model_dir, SB3Policy.load, load_controller):
        with pytest.raises(ValueError, match=re.escape(repr(str(run))) + f".*{field}"):
            load(run)


def test_check_model_dir_reads_every_committed_run_without_importing_torch():
    import subprocess
    import sys

    code = ("import sys\nfrom enclosing_env.training.sb3 import check_model_dir\n"
            f"metas = [check_model_dir(d) for d in {[str(p) for p in COMMITTED]!r}]\n"
            "assert all('env' in m for m in metas)\n"
            "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules, 'imported'\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1], timeout=120)
    assert done.returncode == 0, done.stderr
