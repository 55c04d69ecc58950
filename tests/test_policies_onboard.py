"""The onboard components' behaviour pinned: observations of a short rollout under every noisy
world model at once (delay 1, 10 % actuator noise, σ = 0.03 sensor noise with dropout, a target on
a random walk), replayed through fresh components, give the actions recorded with the code before
the split into ``policies.onboard`` (tests/data/onboard_actions.npz; leaderboards computed before
the split stay reproducible). Exact to 1e-12: the split moved code, not arithmetic (it is in fact
bit-exact)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.policies.onboard import Estimator, SafetyFilter
from enclosing_env.policies.registry import make_policy

DATA = Path(__file__).parent / "data" / "onboard_actions.npz"


def _components(cfg: EnclosingConfig) -> dict[str, object]:
    def law() -> object:
        return make_policy("hybrid_smooth", cfg)

    return {"sf": SafetyFilter(law(), cfg), "est_sf": Estimator(SafetyFilter(law(), cfg), cfg),
            "est": Estimator(law(), cfg)}


@pytest.mark.parametrize("name", ["sf", "est_sf", "est"])
def test_the_onboard_components_answer_the_recorded_observations_as_recorded(name: str) -> None:
    data = np.load(DATA)
    obs = data["obs"]  # (T, B, n, dim): 30 instants × 20 robots
    world = json.loads(str(data["world"]))  # the world of the recording (tests/data/make_onboard_actions.py)
    assert world["actuator_noise"]["delay"] == 1 and world["target_motion"]["kind"] == "random_walk"
    pol = _components(EnclosingConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in world.items()}))[name]
    pol.reset()
    got = np.stack([pol.act(o) for o in obs])
    assert np.abs(got).max() > 0.1  # the recorded case acts (not a pin of zeros)
    np.testing.assert_allclose(got, data[name], rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("old, names", [("estimator", ["Estimator", "EstimatorParams"]),
                                        ("safety_filter", ["SafetyFilter", "filter_config", "FILTER_DEFAULTS"])])
def test_the_old_module_paths_still_import_with_a_deprecation_warning(old, names):
    import importlib
    import warnings

    from enclosing_env.policies import onboard

    with warnings.catch_warnings():  # the first import (if this is it) warns too
        warnings.simplefilter("ignore", DeprecationWarning)
        module = importlib.import_module(f"enclosing_env.policies.{old}")
    with pytest.warns(DeprecationWarning, match=f"policies.{old} is deprecated"):
        importlib.reload(module)
    for name in names:
        assert getattr(module, name) is getattr(onboard, name)
