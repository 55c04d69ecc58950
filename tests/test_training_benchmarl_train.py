"""``training.benchmarl_train`` (and ``enclosing_env.benchmarl``'s MASAC): short runs of each learner
with the validation curve and export, the exported actor equal to BenchMARL's deterministic policy,
and refusals."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402

from enclosing_env.benchmarl import RL_TASK, TorchPolicy, actor_state, experiment, train_config  # noqa: E402
from enclosing_env.training.benchmarl_train import ValidationCurve, export, main, train  # noqa: E402
from enclosing_env.training.sb3 import load_controller, load_network  # noqa: E402
from enclosing_env.training.task import LEARNING_CURVE_COLUMNS  # noqa: E402
from enclosing_env.training.torch_actor import TorchActorPolicy  # noqa: E402

#: The project's RL task, made tiny: 3 robots, 2 s episodes (20 steps at dt 0.1).
TINY = {**RL_TASK, "n_agents": 3, "max_time": 2.0, "reward_scale": 0.1}
SMALL = {"on": dict(minibatch_iters=1, minibatch_size=40, model_cells=(16, 16)),
         "off": dict(optimizer_steps=4, train_batch_size=16, init_random_frames=0, model_cells=(16, 16))}


def _small(algorithm: str) -> dict:
    return SMALL["off" if algorithm == "masac" else "on"]


@pytest.mark.parametrize("algorithm", ["mappo", "ippo", "masac"])
def test_a_short_run_writes_the_validation_curve_and_a_model_that_loads_and_acts(algorithm, tmp_path):
    torch.manual_seed(0)
    # on-policy: batches of 4 x 20 = 80 frames; off-policy: 4 x 20 (25 steps capped at the episode's 20)
    model = train(algorithm, TINY, tmp_path / "run", frames=240, n_envs=4, seed=3, validate_every=160,
                  validation_episodes=3, validation_max_time=2.0, **_small(algorithm))
    with open(tmp_path / "run" / "learning_curve.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == LEARNING_CURVE_COLUMNS
    assert [int(r["timesteps"]) for r in rows] == [160 * 3, 240 * 3]  # every 160 frames, then the last batch
    meta = json.loads((model / "config.json").read_text())
    assert meta["algo"] == f"benchmarl:{algorithm}" and meta["seed"] == 3
    assert meta["train_split"] == "train" and meta["eval_split"] == "validation" and meta["eval_seed"] == 10_000
    assert meta["budget"]["frames"] == 240 and meta["budget"]["agent_steps"] == 720 and meta["budget"]["wall_s"] > 0
    assert meta["selected"]["of"] == 2 and meta["selected"]["timesteps"] in (480, 720)
    assert (model / "learning_curve.csv").read_text() == (tmp_path / "run" / "learning_curve.csv").read_text()
    pol = load_controller(model)
    assert isinstance(pol, TorchActorPolicy) and pol.train_config.n_agents == 3
    acts = pol.act(np.zeros((2, 3, pol.obs_dim), np.float32))
    assert acts.shape == (2, 3, 2) and np.isfinite(acts).all()
    assert (np.abs(acts) <= np.array(pol.train_config.action_scale) + 1e-9).all()


@pytest.mark.parametrize("algorithm", ["mappo", "masac"])
def test_the_exported_actor_acts_as_benchmarls_deterministic_policy(algorithm, tmp_path):
    """Equal actions, with the last layer scaled up so that loc reaches tanh's saturation (where
    tanh(loc), loc and the clip of loc differ): the deterministic action is the base Normal's mean
    through tanh and the affine map, not the mean of the TanhNormal, nor a clipped loc."""
    torch.manual_seed(1)
    exp = experiment(algorithm, TINY, frames=80, n_envs=4, out=str(tmp_path / "b"), **_small(algorithm))
    exp.run()
    with torch.no_grad():
        last = [p for n, p in exp.policy.named_parameters() if n.endswith("weight")][-1]
        last.mul_(40.0)
    cfg = train_config(exp)
    model = export(actor_state(exp), tmp_path / "m", {"algo": f"benchmarl:{algorithm}", "env": cfg.to_dict(),
                                                      "seed": 0})
    loaded = TorchActorPolicy.load(model)
    obs = np.random.default_rng(0).normal(size=(5, 3, loaded.obs_dim)).astype(np.float32)
    expected = TorchPolicy(exp.policy, cfg).act(obs)
    np.testing.assert_allclose(loaded.act(obs), expected, rtol=1e-5, atol=1e-5)
    a = loaded.normalized_action(obs)
    assert (np.abs(a) > 0.999).any() and (np.abs(a) < 0.9).any()  # saturated and unsaturated actions both checked
    assert loaded.act(obs[0, 0]).shape == (2,) and loaded.act(obs[None]).shape == (1, 5, 3, 2)


def test_the_validation_curve_evaluates_on_validation_starts_only(tmp_path, monkeypatch):
    import enclosing_env.evaluation as evaluation

    calls = []
    real = evaluation.evaluate

    def spy(*args, **kwargs):
        calls.append((kwargs.get("split"), kwargs.get("seed")))
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate", spy)
    curve = ValidationCurve(tmp_path, every=80, episodes=2, max_time=1.0)
    exp = experiment("mappo", TINY, frames=160, n_envs=4, out=str(tmp_path / "b"), callbacks=[curve],
                     **_small("mappo"))
    exp.run()
    assert calls == [("validation", 10_000)] * 2 and len(curve.rows) == 2 and curve.best is not None


def test_bad_input_is_a_clear_value_error(tmp_path):
    with pytest.raises(ValueError, match="algorithm='dqn' is invalid: must be one of"):
        experiment("dqn", TINY, frames=80, n_envs=4)
    with pytest.raises(ValueError, match=r"\['memory_size'\] are off-policy options; mappo is on-policy"):
        train("mappo", TINY, tmp_path / "x", frames=80, n_envs=4, memory_size=100)
    assert not (tmp_path / "x").exists()  # refused before anything is written
    with pytest.raises(ValueError, match="every=0 is invalid"):
        ValidationCurve(tmp_path, every=0)
    net = {"0.weight": torch.zeros(4, 10), "0.bias": torch.zeros(4)}
    record = {"obs_dim": 10, "hidden": [], "activation": "tanh", "low": [-1.0, -1.0], "high": [1.0, 1.0]}
    env = _tiny_env_record()
    with pytest.raises(ValueError, match="algo='benchmarl:dqn', expected one of"):
        export((net, record), tmp_path / "e", {"algo": "benchmarl:dqn", "env": env})
    with pytest.raises(ValueError, match=r"meta\['env'\]=None is invalid"):
        export((net, record), tmp_path / "e", {"algo": "benchmarl:mappo", "env": None})
    with pytest.raises(ValueError, match="actor.hidden='x'"):
        export((net, {**record, "hidden": "x"}), tmp_path / "e", {"algo": "benchmarl:mappo", "env": env})
    assert not (tmp_path / "e").exists()


def _tiny_env_record() -> dict:
    from enclosing_env.core.config import EnclosingConfig

    return EnclosingConfig.from_kwargs(**{k: v for k, v in TINY.items() if k != "reward_scale"}).to_dict()


def test_main_trains_validates_and_exports(tmp_path, capsys):
    main(["--algorithm", "ippo", "--frames", "80", "--n-envs", "4", "--set", "max_time=2.0", "--set", "n_agents=3",
          "--minibatch-iters", "1", "--minibatch-size", "40", "--model-cells", "8", "--validate-every", "80",
          "--val-episodes", "2", "--out", str(tmp_path / "o")])  # RL_TASK with 3 robots, 2 s
    assert "exported to" in capsys.readouterr().out
    assert load_network(tmp_path / "o" / "model").run_meta["actor"]["hidden"] == [8]


@pytest.mark.parametrize("argv, message", [
    (["--frames", "80"], "--out is required"),
    (["--out", "o", "--model-cells", "6x6"], "--model-cells '6x6' is invalid"),
    (["--out", "o", "--validate-every", "0"], "argument --validate-every: must be a positive integer, got 0"),
    (["--out", "o", "--algorithm", "ippo", "--memory-size", "5"], "are off-policy options; ippo is on-policy"),
])
def test_main_refuses_bad_options_in_one_line_before_writing(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("coarse_first, kept", [(True, 0), (False, 1)])
def test_the_kept_actor_follows_best_key_coarse_first_by_default(coarse_first, kept, tmp_path, monkeypatch):
    import enclosing_env.evaluation as evaluation

    real = evaluation.summarize
    crafted = iter([dict(success_rate=1.0, success_rate_fine=0.0, d0_exit_rate=0.0),
                    dict(success_rate=0.05, success_rate_fine=0.05, d0_exit_rate=0.92)])
    monkeypatch.setattr(evaluation, "summarize", lambda cols: {**real(cols), **next(crafted)})
    curve = ValidationCurve(tmp_path, every=80, episodes=2, max_time=1.0, coarse_first=coarse_first)
    exp = experiment("mappo", TINY, frames=160, n_envs=4, out=str(tmp_path / "b"), callbacks=[curve],
                     **_small("mappo"))
    exp.run()
    assert curve.best_row is curve.rows[kept]
    final = actor_state(exp)[0]
    same = all(torch.equal(final[k], v) for k, v in curve.best[0].items())
    assert same == (kept == 1)  # the kept copy is the actor as it was at that evaluation
