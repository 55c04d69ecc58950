"""The onboard components' behaviour pinned: observations of a short rollout under every noisy
world model at once (delay 1, 10 % actuator noise, σ = 0.03 sensor noise with dropout, a target on
a random walk), replayed through fresh components, give the actions recorded with the code before
the split into ``policies.onboard`` (tests/data/onboard_actions.npz; leaderboards computed before
the split stay reproducible). Exact to 1e-12: the split moved code, not arithmetic (it is in fact
bit-exact)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.policies.onboard import Estimator, SafetyFilter
from enclosing_env.policies.registry import make_policy

DATA = Path(__file__).parent / "data" / "onboard_actions.npz"
#: The world of the recorded rollout (4 episodes of 3 s, seed 11, n = 5).
WORLD = dict(n_agents=5, R=3.0, dt=0.1, max_time=3.0, obs_extras=("nearest", "neighbours", "age", "rates"),
             actuator_noise={"delay": 1, "v": 0.1, "omega": 0.1},
             sensor_noise={"d": 0.03, "alpha": 0.03, "psi": 0.03, "dropout": 0.1},
             target_motion={"kind": "random_walk", "speed": 0.3})


def _components(cfg: EnclosingConfig) -> dict[str, object]:
    def law() -> object:
        return make_policy("hybrid_smooth", cfg)

    return {"sf": SafetyFilter(law(), cfg), "est_sf": Estimator(SafetyFilter(law(), cfg), cfg),
            "est": Estimator(law(), cfg)}


@pytest.mark.parametrize("name", ["sf", "est_sf", "est"])
def test_the_onboard_components_answer_the_recorded_observations_as_recorded(name: str) -> None:
    data = np.load(DATA)
    obs = data["obs"]  # (T, B, n, dim): 30 instants × 20 robots
    pol = _components(EnclosingConfig(**WORLD))[name]
    pol.reset()
    got = np.stack([pol.act(o) for o in obs])
    assert np.abs(got).max() > 0.1  # the recorded case acts (not a pin of zeros)
    np.testing.assert_allclose(got, data[name], rtol=0.0, atol=1e-12)
