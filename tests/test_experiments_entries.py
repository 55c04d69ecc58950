"""Benchmark entries and their components (enclosing_env.experiments.entries, training.entries)."""

from __future__ import annotations

from pathlib import Path

import pytest

from enclosing_env.experiments import protocol
from enclosing_env.experiments.entries import ScriptedRun, label, parse_wrap
from enclosing_env.policies.onboard import Estimator, SafetyFilter
from enclosing_env.training.entries import replicas, resolve

MODELS = Path(__file__).resolve().parents[1] / "baselines" / "models"


def test_wrap_is_canonical_innermost_first():
    assert parse_wrap("estimator,safety_filter") == parse_wrap("safety_filter, estimator")
    assert [c for c, _ in parse_wrap("estimator,safety_filter")] == ["safety_filter", "estimator"]
    assert parse_wrap("none") == parse_wrap("") == parse_wrap(None) == ()
    comp = parse_wrap("estimator", '{"estimator": {"speedup": 1.0}}')
    assert comp == (("estimator", {"speedup": 1.0}),)
    assert label("hybrid", parse_wrap("estimator,safety_filter")) == "hybrid+safety_filter+estimator"


@pytest.mark.parametrize("wrap, params, match", [
    ("filter", None, "unknown component"),
    ("estimator,estimator", None, "twice"),
    ("safety_filter", '{"estimator": {}}', "does not use"),
    ("estimator", "{bad", "is not JSON"),
    ("estimator", '{"estimator": 3}', "must be an object"),
])
def test_bad_wraps_are_refused(wrap, params, match):
    with pytest.raises(ValueError, match=match):
        parse_wrap(wrap, params)


def test_a_scripted_run_builds_its_components_around_the_controller():
    run = ScriptedRun("hybrid_smooth", parse_wrap("estimator,safety_filter"))
    pol, cfg = run.build(protocol.task("ideal"))
    assert isinstance(pol, Estimator) and isinstance(pol.inner, SafetyFilter)
    assert "nearest" in cfg.obs_extras and cfg.dt == 0.1 and cfg.max_time == 120.0
    pol, cfg = ScriptedRun("moving_target").build(protocol.task("period_005"))
    assert "rates" in cfg.obs_extras and cfg.dt == 0.05  # the controller's own groups, the task's world
    with pytest.raises(ValueError, match="component safety_filter"):
        ScriptedRun("hybrid", parse_wrap("safety_filter", '{"safety_filter": {"warp": 1}}')).build(
            protocol.task("ideal"))


def test_a_model_entry_pools_every_training_seed():
    seeds = [s for s, _ in replicas(MODELS / "ppo_world")]
    assert seeds == [0, 1, 2]
    entry, training, runs = resolve(str(MODELS / "ppo_world_estimator"))
    assert entry["name"] == "ppo_world+safety_filter+estimator" and entry["kind"] == "model"
    assert training["seeds"] == [0, 1, 2] and len(runs) == 3
    assert training["selection_split"] == "validation"
    entry, training, runs = resolve(str(MODELS / "ppo_world"), wrap="none")
    assert entry["name"] == "ppo_world" and entry["composition"] == []
    _, training, runs = resolve(str(MODELS / "ppo_world"), wrap="none", seeds=[1])
    assert training["seeds"] == [1] and [r.seed for r in runs] == [1]
    with pytest.raises(ValueError, match=r"--seeds \[7\] are not training seeds"):
        resolve(str(MODELS / "ppo_world"), seeds=[7])
    with pytest.raises(ValueError, match="a scripted controller has no training seeds"):
        resolve("hybrid", seeds=[0])


def test_a_learned_runs_components_see_the_tasks_world():
    _, _, runs = resolve(str(MODELS / "ppo_world_estimator"))
    pol, cfg = runs[0].build(protocol.task("period_005"))
    assert isinstance(pol, Estimator) and pol.config.dt == 0.05 and pol.inner.inner_config.dt == 0.05
    assert cfg.action_mode == "physical" and cfg.n_agents == 5


def test_a_directory_without_a_model_is_refused(tmp_path):
    (tmp_path / "config.json").write_text('{"env": null}')
    with pytest.raises(ValueError, match="is not a trained model.*env=None"):
        resolve(str(tmp_path))
