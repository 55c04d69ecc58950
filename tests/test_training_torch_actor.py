"""``training.torch_actor``: a BenchMARL model directory (actor.pt + config.json) loads with plain
torch, through ``check_model_dir``, ``load_controller``, benchmark entries and replicas."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from enclosing_env.core.config import EnclosingConfig  # noqa: E402
from enclosing_env.training.sb3 import SB3Policy, check_model_dir, load_controller, load_network  # noqa: E402
from enclosing_env.training.task import training_config  # noqa: E402
from enclosing_env.training.torch_actor import TorchActorPolicy, build_mlp  # noqa: E402

RECORD = {"obs_dim": None, "hidden": [8, 8], "activation": "tanh", "low": [-1.0, -1.0], "high": [1.0, 1.0]}


def _model(path, seed=0, **meta):
    """A BenchMARL-style model directory written with plain torch (random weights)."""
    from enclosing_env.core.observation import layout_for

    cfg = training_config()
    record = {**RECORD, "obs_dim": layout_for(cfg).dim}
    torch.manual_seed(seed)
    path.mkdir(parents=True)
    torch.save(build_mlp(record).state_dict(), path / "actor.pt")
    (path / "config.json").write_text(json.dumps({"algo": "benchmarl:mappo", "env": cfg.to_dict(), "seed": seed,
                                                  "actor": record, "train_split": "train",
                                                  "eval_split": "validation", **meta}))
    return path


def test_the_deterministic_action_is_the_tanh_of_loc_mapped_onto_the_bounds(tmp_path):
    pol = TorchActorPolicy.load(_model(tmp_path / "m"))
    obs = np.random.default_rng(0).normal(size=(4, 5, pol.obs_dim)).astype(np.float32)
    with torch.no_grad():
        loc = pol.mlp(torch.as_tensor(obs))[..., :2].double().numpy()
    np.testing.assert_allclose(pol.normalized_action(obs), np.tanh(loc), rtol=1e-12)
    np.testing.assert_allclose(pol.act(obs), np.tanh(loc) * np.array(pol.train_config.action_scale), rtol=1e-12)
    assert isinstance(pol.train_config, EnclosingConfig) and pol.run_meta["seed"] == 0
    with pytest.raises(ValueError, match=r"observation.*shape \(4, 3\)"):
        pol.act(np.zeros((4, 3), np.float32))


@pytest.mark.parametrize("changes, field", [
    (dict(algo="benchmarl:qmix"), "algo='benchmarl:qmix'"), (dict(actor=None), "actor=None"),
    (dict(actor={**RECORD, "obs_dim": 0}), "actor.obs_dim=0"),
    (dict(actor={**RECORD, "obs_dim": 3, "hidden": [8, -1]}), r"actor.hidden=\[8, -1\]"),
    (dict(actor={**RECORD, "obs_dim": 3, "activation": "gelu"}), "actor.activation='gelu'"),
    (dict(actor={**RECORD, "obs_dim": 3, "low": [1.0, 1.0]}), "actor.low=.*not below"),
])
def test_a_bad_config_json_is_a_value_error_naming_the_field(tmp_path, changes, field):
    run = _model(tmp_path / "m")
    meta = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**meta, **changes}))
    for load in (check_model_dir, load_network, load_controller):
        with pytest.raises(ValueError, match=re.escape(repr(str(run))) + f".*{field}"):
            load(run)


def test_a_missing_or_corrupt_actor_is_a_value_error(tmp_path):
    run = _model(tmp_path / "m")
    (run / "actor.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="actor.pt cannot be loaded"):
        load_network(run)
    other = _model(tmp_path / "o")
    meta = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps({**meta, "actor": {**meta["actor"], "hidden": [16]}}))
    with pytest.raises(ValueError, match="(?s)actor.pt cannot be loaded.*size mismatch"):
        load_network(other)
    (run / "actor.pt").unlink()
    with pytest.raises(ValueError, match="has no actor.pt"):
        check_model_dir(run)
    with pytest.raises(ValueError, match="deterministic=False is invalid"):
        load_network(other, deterministic=False)
    with pytest.raises(ValueError, match="not an SB3 algorithm"):  # an SB3 loader does not guess
        SB3Policy.load(_model(tmp_path / "p"))


def test_a_benchmarl_directory_is_a_benchmark_entry_with_replicas_and_components(tmp_path):
    from enclosing_env.experiments.protocol import task
    from enclosing_env.policies.onboard import Estimator, SafetyFilter
    from enclosing_env.training.entries import replicas, resolve

    main = _model(tmp_path / "bm", seed=0, replicas=["../bm_s1"])
    _model(tmp_path / "bm_s1", seed=1)
    assert [s for s, _ in replicas(main)] == [0, 1]
    entry, training, runs = resolve(str(main), wrap="safety_filter,estimator")
    assert entry["name"] == "bm+safety_filter+estimator" and training["seeds"] == [0, 1]
    assert training["algo"] == "benchmarl:mappo" and training["selection_split"] == "validation"
    ctrl, cfg = runs[1].build(task("ideal"))
    assert isinstance(ctrl, Estimator) and isinstance(ctrl.inner, SafetyFilter)
    assert isinstance(ctrl.inner.inner, TorchActorPolicy) and ctrl.inner.inner.run_meta["seed"] == 1
    from enclosing_env.evaluation import evaluate

    ev = evaluate(ctrl, cfg.replace(max_time=2.0), episodes=2, seed=0, batch_size=2, split="validation")
    assert len(ev) == 2 and np.isfinite(ev.columns["min_distance"]).all()
