"""The benchmark protocol's tasks and splits (enclosing_env.experiments.protocol)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from enclosing_env.core.scenarios import initial_states
from enclosing_env.core.streams import root_entropy
from enclosing_env.experiments import protocol
from enclosing_env.experiments.protocol import TASKS, Task, novelty, tasks, world_features
from enclosing_env.training.mixture import MIXTURES, TRAIN_CONDITIONS

MODELS = Path(__file__).resolve().parents[1] / "baselines" / "models"


def test_the_tasks_are_frozen_under_their_version():
    """A task, a measure or a seed changed without a version bump fails here: bump
    ``protocol.VERSION`` and set ``FINGERPRINT`` to the new ``fingerprint()``."""
    assert protocol.fingerprint() == protocol.FINGERPRINT, (
        f"{protocol.VERSION}'s tasks changed: bump VERSION and set FINGERPRINT = {protocol.fingerprint()!r}")


def test_the_fingerprint_sees_a_changed_task(monkeypatch):
    changed = tuple(dataclasses.replace(t, episodes=t.episodes + 1) if t.name == "ideal" else t for t in TASKS)
    monkeypatch.setattr(protocol, "TASKS", changed)
    assert protocol.fingerprint() != protocol.FINGERPRINT
    monkeypatch.setattr(protocol, "TASKS", TASKS)
    monkeypatch.setitem(protocol.BASE, "max_time", 60.0)
    assert protocol.fingerprint() != protocol.FINGERPRINT


def test_task_names_are_unique_and_every_task_builds():
    names = [t.name for t in TASKS]
    assert len(set(names)) == len(names)
    for t in TASKS:
        cfg = t.config()
        assert cfg.n_agents == t.n_agents and cfg.max_time == protocol.BASE["max_time"]
        assert cfg.init == "in_range"


def test_splits():
    train, val, test = tasks("train"), tasks("validation"), tasks("test")
    assert train == val and set(train) < set(test) and test == TASKS
    only = [t for t in test if t.test_only]
    assert not set(only) & set(train)
    assert all(t.novel for t in only) and not any(t.novel for t in train)
    assert len({t.family for t in only} | {t.novel for t in only}) >= 4
    with pytest.raises(ValueError, match="split='tests'"):
        tasks("tests")
    with pytest.raises(ValueError, match="not in the 'train' split"):
        tasks("train", ["delay"])
    with pytest.raises(ValueError, match="task='nope' does not exist"):
        tasks("test", ["nope"])


def test_the_starts_of_the_splits_are_disjoint():
    cfg = protocol.task("ideal").config()
    seed_t, stream_t = protocol.split_seed("test")
    seed_v, stream_v = protocol.split_seed("validation")
    assert stream_t == "test" and stream_v == "validation" and protocol.split_seed("train") == (seed_v, stream_v)
    ks = range(40)
    a = initial_states(cfg, root_entropy(seed_t, stream_t), ks)
    b = initial_states(cfg, root_entropy(seed_v, stream_v), ks)
    c = initial_states(cfg, root_entropy(seed_t, "train"), ks)  # what a training run with that seed draws
    for other in (b, c):
        assert not np.isclose(a[:, None], other[None]).all(axis=(2, 3)).any()


def _training_worlds() -> list[tuple[str, dict]]:
    """Every world a training run in this repository can see: each named training condition and
    mixture member at each committed model's team size and control period, and each committed
    model's own recorded mixture."""
    worlds = []
    metas = [json.loads(p.read_text()) for p in sorted(MODELS.glob("*/config.json"))]
    sizes = {(m["env"]["n_agents"], m["env"]["dt"]) for m in metas if isinstance(m.get("env"), dict)}
    sizes.add((5, 0.1))  # training.task.RL_ENV_DEFAULTS' dt at the default team size
    names = set(TRAIN_CONDITIONS) | {c for mix in MIXTURES.values() for c in mix}
    for n, dt in sorted(sizes):
        for name in sorted(names):
            cond = dict(TRAIN_CONDITIONS[name])  # a condition's own team size / period replaces the model's
            cn, cdt = cond.pop("n_agents", n), cond.pop("dt", dt)
            worlds.append((f"{name} (n={cn}, dt={cdt})", world_features(cn, cdt, cond)))
    for m in metas:
        env = m.get("env") or {}
        for c in m.get("conditions", []) or [{"condition": "env", "overrides": {}}]:
            ov = {**{k: env[k] for k in ("target_motion", "sensor_noise", "actuator_noise", "failures") if k in env},
                  **c["overrides"]}
            cn, cdt = ov.pop("n_agents", env["n_agents"]), ov.pop("dt", env["dt"])
            worlds.append((f"model {m.get('seed')} {c['condition']}", world_features(cn, cdt, ov)))
    return worlds


def test_no_test_only_family_appears_in_any_training_mixture_or_condition_list():
    worlds = [w for _, w in _training_worlds()]
    assert len(worlds) > 20  # the conditions, at every size, and the committed models' mixtures were read
    bad = [line for t in tasks("test") if t.test_only for line in novelty(t, worlds)]
    assert not bad, "\n".join(bad)


def test_novelty_flags_a_training_world_that_has_the_feature():
    delay = protocol.task("delay")
    assert novelty(delay, [world_features(5, 0.1, {"actuator_noise": {"delay": 1}})])
    assert novelty(delay, [world_features(5, 0.1, {"actuator_noise": {"delay": 2}})])  # stronger covers it
    assert not novelty(delay, [world_features(5, 0.1, {"actuator_noise": {"v": 0.1}})])
    combined = protocol.task("combined")
    both = {"sensor_noise": {"d": 0.01}, "target_motion": {"kind": "constant", "speed": 0.1},
            "actuator_noise": {"v": 0.05}}
    assert novelty(combined, [world_features(5, 0.1, both)])
    assert novelty(protocol.task("team_3"), [world_features(3, 0.1, {})])
    assert novelty(protocol.task("target_fast"), [world_features(5, 0.1, {"target_motion": {"kind": "circle",
                                                                                             "speed": 0.6}})])
    assert novelty(protocol.task("period_005"), [world_features(5, 0.05, {})])


def test_the_realistic_preset_would_break_the_delay_family():
    from enclosing_env.core.config import PRESETS

    assert novelty(protocol.task("delay"), [world_features(5, 0.1, dict(PRESETS["realistic"]))])


def test_describe_lists_every_task_of_the_split():
    rows = protocol.describe("train")
    assert [r["task"] for r in rows] == [t.name for t in tasks("train")]
    assert all("validation streams" in r["starts"] for r in rows)
    assert all("test streams, seed 2010" in r["starts"] for r in protocol.describe("test"))


def test_a_task_config_keeps_the_entrys_observation_and_action_fields():
    from enclosing_env.training.task import training_config

    base = training_config(n_agents=5, obs_extras=("rates",))
    cfg = protocol.task("team_12").config(base)
    assert cfg.obs_mode == base.obs_mode and cfg.obs_extras == ("rates",) and cfg.n_agents == 12
    assert cfg.dt == 0.1 and cfg.init == "in_range" and cfg.max_time == 120.0
    assert Task("x", "ideal", world={"dt": 0.05}).config().dt == 0.05


def test_docs_protocol_shows_the_suite_as_the_command_prints_it(capsys):
    from enclosing_env.cli import main

    assert main(["bench", "--list"]) == 0
    table = capsys.readouterr().out.split("\n", 1)[1].strip()
    text = (Path(__file__).resolve().parents[1] / "docs" / "protocol.md").read_text()
    shown = text.split("<!-- task-table -->")[1].split("<!-- /task-table -->")[0].strip()
    assert shown == table, "docs/protocol.md's task table is stale: paste `enclosing-env bench --list`"
