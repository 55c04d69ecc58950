"""The command line as a user meets it: clean one-line errors, relative paths, help, python -m."""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from enclosing_env.cli import _HelpFormatter, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--n-agents", "2", "--max-time", "0.5", "--dt", "0.1"]


def _error_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [x for x in err.strip().splitlines() if f"enclosing-env {command}: warning: " not in x]  # own lines
    assert len(lines) == 1 and lines[0].startswith(f"enclosing-env {command}: error: "), err
    return lines[0]


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str], match: str) -> None:
    try:
        rc = main(argv)
    except SystemExit as stop:  # argparse's own usage errors
        rc = stop.code
    assert rc == 2
    assert match in _error_line(capsys, argv[0])


@pytest.mark.parametrize(("argv", "match"), [
    (["evaluate", "--episodes", "0"], "--episodes: must be an integer >= 1, got 0"),
    (["evaluate", "--max-time", "-1"], "max_time=-1.0 is invalid"),
    (["evaluate", "--max-time", "0"], "max_time=0.0 is invalid"),
    (["evaluate", "--preset", "nope"], "argument --preset: invalid choice: 'nope'"),
    (["evaluate", "--policy", "nope"], "policy 'nope' is unknown"),
    (["evaluate", "--policy", "os:getcwd"], "is not a policy factory"),
    (["evaluate", "--policy", "math:pi"], "is not callable"),
    (["evaluate", "--set", "nope=1"], "unknown configuration field 'nope'"),
    (["evaluate", "--set", "reward_weights.nope=1"], "unknown configuration key(s) reward_weights.nope"),
    (["evaluate", "--reward-weights", "{bad"], "not valid JSON"),
    (["evaluate", "--config", "missing.json"], "--config 'missing.json' cannot be read"),
    (["render", "--out", "x.avi"], "must end in .gif or .mp4"),
    (["paper", "--n-agents", "4"], "n_agents=4 conflicts with init='paper'"),
    (["train", "--algo", "Nope", "--timesteps", "10"], "argument --algo: invalid choice: 'Nope'"),
    (["train", "--algo", "common", "--timesteps", "10"], "argument --algo: invalid choice: 'common'"),
    (["train", "--algo-kwargs", '{"warp": 1}', "--timesteps", "10"], "PPO takes no argument 'warp'"),
    (["train", "--algo", "SAC", "--algo-kwargs", '{"n_epochs": 1}', "--timesteps", "10"],
     "SAC takes no argument 'n_epochs'"),
    (["train", "--algo-kwargs", '{"seed": 1}', "--timesteps", "10"], "train sets 'seed' itself"),
    (["evaluate", "--near-distance", "-1"], "argument --near-distance: must be a finite number >= 0, got -1"),
    (["leaderboard", "--split", "tests"], "split='tests' is invalid"),
    (["evaluate", "--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
    (["train", "--backend", "rllib", "--algo", "SAC"], "only PPO"),
    (["study", "--sweep-dt", "0"], "--sweep-dt: must be a finite number > 0"),
])
def test_user_errors_are_one_line_and_exit_2(argv, match, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    _fails([*argv, "--out", "out"] if argv[0] != "render" else argv, capsys, match)
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_out_that_is_a_file_or_unwritable_fails_before_simulating(capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("file").write_text("x")
    for cmd in (["evaluate", "--episodes", "1", *TINY], ["paper", "--max-time", "0.1"],
                ["study", "--episodes", "1", "--sweep-n-agents", "2", "--sweep-dt", "0.1", "--max-time", "0.2"]):
        _fails([*cmd, "--out", "file", "--quiet"], capsys, "--out 'file' is an existing file")
        _fails([*cmd, "--out", "file/sub", "--quiet"], capsys, "--out 'file/sub' cannot be created")
    _fails(["render", "--out", "file/x.gif"], capsys, "--out 'file/x.gif': folder 'file' is an existing file")
    _fails(["render", "--out", "ok.gif", "--still", "file/s.png"], capsys, "--still 'file/s.png': folder 'file'")


def test_a_directory_that_is_not_a_model(capsys, tmp_path) -> None:
    pytest.importorskip("stable_baselines3")
    _fails(["compare", "--model", str(tmp_path), "--out", str(tmp_path / "c")], capsys, "is not a trained model")
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / "model.zip").write_text("not a zip")
    _fails(["compare", "--model", str(tmp_path), "--out", str(tmp_path / "c")], capsys, "is not a trained model")


def test_broken_pipe_is_quiet(monkeypatch, capsys) -> None:
    class Closed(io.StringIO):
        def write(self, s: str) -> int:
            raise BrokenPipeError(32, "Broken pipe")

        def fileno(self) -> int:
            raise io.UnsupportedOperation("no file descriptor")

    monkeypatch.setattr(sys, "stdout", Closed())
    assert main(["info"]) == 0
    assert capsys.readouterr().err == ""


def test_info_through_a_closed_pipe_prints_no_traceback() -> None:
    cmd = f"{sys.executable} -m enclosing_env info --preset paper | head -1"
    res = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.stdout.startswith("enclosing-env ") and "Traceback" not in res.stderr


def test_python_dash_m_runs_the_cli() -> None:
    res = subprocess.run([sys.executable, "-m", "enclosing_env", "info", "--n-agents", "3"], capture_output=True,
                         text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0 and '"n_agents": 3' in res.stdout


def test_help_shows_every_default() -> None:
    parser, _ = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        fmt = _HelpFormatter(p.prog)
        for action in p._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            text = fmt._get_help_string(action) or ""
            assert "%(default)" in text or "(default:" in text, f"{name} {action.option_strings}"


def test_module_callable_is_found_in_the_current_directory(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    Path("my_policy_mod.py").write_text(
        "import numpy as np\n"
        "class Still:\n"
        "    def act(self, obs):\n"
        "        return np.zeros(np.shape(obs)[:-1] + (2,))\n"
        "def make(config):\n"
        "    return Still()\n")
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    assert main(["evaluate", "--policy", "my_policy_mod:make", "--episodes", "2", *TINY, "--out", "ev",
                 "--quiet", "--no-plots"]) == 0
    assert json.loads(Path("ev/summary.json").read_text())["policy"] == "my_policy_mod:make"


def test_every_command_works_with_relative_paths(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    Path("cfg.json").write_text(json.dumps({"n_agents": 3}))
    assert main(["info", "--config", "cfg.json"]) == 0
    assert main(["evaluate", "--config", "cfg.json", "--episodes", "2", "--max-time", "0.5", "--out", "ev",
                 "--quiet"]) == 0
    assert Path("ev/convergence_hist.png").exists()
    assert main(["paper", "--max-time", "0.5", "--snapshots", "0.2", "--out", "paper"]) == 0
    assert Path("paper/metrics.json").exists()
    assert main(["render", "--policy", "zero", *TINY, "--out", "a/b.gif", "--still", "a/c.png", "--quiet"]) == 0
    assert Path("a/b.gif").exists() and Path("a/c.png").exists()
    assert main(["study", "--episodes", "2", "--sweep-n-agents", "2", "--sweep-dt", "0.1", "--max-time", "0.5",
                 "--out", "st", "--quiet"]) == 0
    assert Path("st/study.md").exists()


def test_rerun_into_the_same_out_leaves_no_stale_files(tmp_path, capsys) -> None:
    out = tmp_path / "ev"
    args = ["evaluate", "--policy", "zero", "--episodes", "2", *TINY, "--out", str(out), "--quiet"]
    assert main(args) == 0
    assert (out / "spacing_error.png").exists()
    assert main([*args, "--no-plots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["episodes.csv", "spacing_quantiles.csv", "summary.json"]


def test_warnings_are_one_line_and_the_gain_warning_comes_once(tmp_path, capsys, monkeypatch) -> None:
    from enclosing_env.policies import hybrid

    hybrid._WARNED_GAINS.clear()
    monkeypatch.chdir(tmp_path)
    Path("over_gains.py").write_text(
        "from enclosing_env.policies import HybridGains, HybridPolicy\n"
        "def make(config):\n    return HybridPolicy(config, HybridGains(k1=0.5))\n")
    assert main(["evaluate", "--episodes", "1", *TINY, "--out", "e", "--quiet", "--no-plots"]) == 0
    assert capsys.readouterr().err == ""  # the paper's own law: its documented k1 is not warned about
    for _ in range(2):
        assert main(["evaluate", "--policy", "over_gains:make", "--episodes", "1", *TINY, "--out", "e", "--quiet",
                     "--no-plots"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["enclosing-env evaluate: warning: HybridPolicy gains violate the paper's admissibility constraints "
                   "(docs/model.md; |v| <= v_max, |omega| <= omega_max not guaranteed): 0 < k1 <= delta*v_max/R: "
                   "0.5 > 0.39933"]


MODEL = ROOT / "baselines" / "models" / "ppo_n5"


def _model_dir(path: Path, **changes: object) -> Path:
    """A copy of the committed model whose config.json has ``changes``."""
    path.mkdir()
    for name in ("model.zip", "vecnormalize.pkl"):
        (path / name).write_bytes((MODEL / name).read_bytes())
    meta = json.loads((MODEL / "config.json").read_text())
    (path / "config.json").write_text(json.dumps({**meta, **changes}))
    return path


@pytest.mark.parametrize("command", [["compare"], ["robustness", "--policy", "zero"]])
@pytest.mark.parametrize(("change", "match"), [
    ({"env": None}, "env=None"), ({"env": [1, 2]}, "env=[1, 2]"), ({"algo": "common"}, "algo='common'"),
])
def test_a_model_with_a_malformed_config_is_refused_naming_it(command, change, match, capsys, tmp_path) -> None:
    model = _model_dir(tmp_path / "m", **change)
    assert main([*command, "--model", str(model), "--out", str(tmp_path / "o")]) == 2
    line = _error_line(capsys, command[0])
    assert f"--model {str(model)!r} is not a trained model" in line and match in line
    assert not (tmp_path / "o").exists()


def test_a_bad_model_directory_is_refused_before_the_learner_is_imported(tmp_path) -> None:
    # a fresh interpreter: whether torch and SB3 were imported says whether the check came first
    (tmp_path / "no_config").mkdir()
    (tmp_path / "no_model").mkdir()
    (tmp_path / "no_model" / "config.json").write_text(json.dumps({"env": {}, "algo": "PPO"}))
    cases = [[cmd, *extra, "--model", str(tmp_path / d), "--out", str(tmp_path / "o")]
             for cmd, extra in (("compare", []), ("robustness", ["--policy", "zero"]))
             for d in ("missing", "no_config", "no_model")]
    script = ("import json, sys\nfrom enclosing_env.cli import main\n"
              f"rcs = [main(a) for a in {cases!r}]\n"
              "print(json.dumps([rcs, [m for m in ('torch', 'stable_baselines3') if m in sys.modules]]))")
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.splitlines()[-1]) == [[2] * len(cases), []]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == len(cases) and all("is not a trained model" in x for x in lines), res.stderr
    assert [x.split(": ")[-1] for x in lines[:3]] == ["no such directory", "it has no config.json",
                                                       f"{tmp_path / 'no_model'} has no model.zip"]
    assert not (tmp_path / "o").exists()


def test_an_unreachable_ray_cluster_fails_at_once(tmp_path) -> None:
    # a fresh interpreter with a timeout: Ray itself waits a minute or more for this address
    # (RAY_AUTH_MODE=disabled: otherwise this Ray refuses early for want of an auth token)
    env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "enclosing_env", "leaderboard", "--quick", "--address", "127.0.0.1:1",
                          "--out", str(tmp_path / "o"), "--quiet"],
                         capture_output=True, text=True, cwd=ROOT, timeout=60, env=env)
    assert time.perf_counter() - t0 < 30
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0].startswith("enclosing-env leaderboard: error: address='127.0.0.1:1': no Ray cluster answers")
    assert "Connection refused" in lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("address", "match"), [("127.0.0.1:1", "address='127.0.0.1:1': no Ray cluster answers"),
                                                ("ray://127.0.0.1:1", "no Ray cluster answers"),
                                                ("nope", "address='nope' is invalid"),
                                                ("127.0.0.1:70000", "address='127.0.0.1:70000' is invalid")])
def test_ray_addresses_are_checked_before_anything_is_written(address, match, capsys, tmp_path,
                                                             monkeypatch) -> None:
    ray = pytest.importorskip("ray")

    def init(*args: object, **kwargs: object) -> None:  # where an unchecked address would wait
        raise AssertionError("ray.init reached")

    monkeypatch.setattr(ray, "init", init)
    _fails(["leaderboard", "--quick", "--address", address, "--out", str(tmp_path / "o")], capsys, match)
    _fails(["train", "--backend", "rllib", "--address", address, "--timesteps", "10", "--out", str(tmp_path / "o")],
           capsys, match)
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc, where no file can be made")
def test_render_refuses_a_still_it_cannot_write_before_simulating(capsys, tmp_path) -> None:
    gif = tmp_path / "a.gif"
    _fails(["render", *TINY, "--out", str(gif), "--still", "/proc/still.png", "--quiet"], capsys,
           "--still '/proc/still.png': folder '/proc' is not writable")
    _fails(["render", *TINY, "--out", str(gif), "--still", str(tmp_path / "still.txt"), "--quiet"], capsys,
           "an image's name must end in one of")
    _fails(["render", *TINY, "--out", str(tmp_path / "new" / "a.gif"), "--still", "/proc/still.png", "--quiet"],
           capsys, "folder '/proc' is not writable")
    assert list(tmp_path.iterdir()) == []  # neither the animation nor --out's new folder
