"""The safety filter: a one-period look-ahead on another controller's action."""

import numpy as np
import pytest

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.observation import layout_for
from enclosing_env.evaluation import evaluate, summarize
from enclosing_env.policies.registry import make_policy
from enclosing_env.policies.safety_filter import SafetyFilter, filter_config


class Constant:
    def __init__(self, v, w, dim):
        self.a, self.dim, self.seen = np.array([v, w], float), dim, None

    def act(self, obs):
        assert obs.shape[-1] == self.dim
        self.seen = obs
        return np.broadcast_to(self.a, obs.shape[:-1] + (2,)).copy()


CFG = EnclosingConfig(dt=0.1, obs_mode="rl", obs_extras=("rates",), action_scale=(3.0, 5.0))


def _obs(flt, **fields):
    lay = layout_for(flt.config)
    o = np.zeros((1, lay.dim))
    base = dict(target_sensed=1.0, in_range=1.0, d_target=3.0, alpha_target=np.pi / 2)
    for k, v in {**base, **fields}.items():
        o[0, lay[k]] = v
    return o


def test_config_adds_the_nearest_group_and_the_inner_sees_its_own_fields():
    inner = Constant(1.0, 0.0, layout_for(CFG).dim)
    flt = SafetyFilter(inner, CFG)
    assert flt.config.obs_extras == ("rates", "nearest") and filter_config(flt.config) == flt.config
    o = _obs(flt, d_target_rate=0.7)
    flt.act(o)
    assert inner.seen[0, layout_for(CFG)["d_target_rate"]] == 0.7
    with pytest.raises(ValueError, match="expected"):
        flt.act(np.zeros((1, layout_for(CFG).dim)))


def test_a_safe_action_is_kept():
    flt = SafetyFilter(Constant(2.0, 0.5, layout_for(CFG).dim), CFG)
    a = flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=2.0, nearest_bearing=0.0))
    np.testing.assert_allclose(a, [[2.0, 0.5]])


def test_a_robot_straight_ahead_slows_the_robot_or_turns_it():
    flt = SafetyFilter(Constant(3.0, 0.0, layout_for(CFG).dim), CFG, d_min=0.35)
    a = flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.5, nearest_bearing=0.0))[0]
    assert a[0] < 3.0 or abs(a[1]) > 0  # 0.3 m in one period would leave 0.2 m < d_min
    # whatever it chose, its own arc keeps the obstacle beyond d_min
    t = np.linspace(0, 0.1, 50)[1:]
    x = a[0] * t if abs(a[1]) < 1e-9 else a[0] * np.sin(a[1] * t) / a[1]
    y = 0 * t if abs(a[1]) < 1e-9 else a[0] * (1 - np.cos(a[1] * t)) / a[1]
    assert np.hypot(x - 0.5, y).min() >= 0.35 - 1e-3


def test_already_too_close_means_no_closer_and_reversing_away_is_free():
    flt = SafetyFilter(Constant(-1.0, 0.0, layout_for(CFG).dim), CFG)
    a = flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.1, nearest_bearing=0.0))
    np.testing.assert_allclose(a, [[-1.0, 0.0]])  # backing away from a robot ahead
    flt = SafetyFilter(Constant(2.0, 0.0, layout_for(CFG).dim), CFG)
    a = flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.1, nearest_bearing=0.0))[0]
    assert a[0] < 2.0


def test_z0_and_d0_edge():
    flt = SafetyFilter(Constant(3.0, 0.0, layout_for(CFG).dim), CFG)
    into_z0 = flt.act(_obs(flt, d_target=0.4, alpha_target=0.0))[0]  # the target dead ahead, 0.4 m
    assert into_z0[0] * 0.1 < 0.4 - 0.3 + 1e-9 or abs(into_z0[1]) > 0
    out_of_d0 = flt.act(_obs(flt, d_target=5.8, alpha_target=np.pi))[0]  # the edge (6 m) 0.2 m ahead
    assert out_of_d0[0] < 3.0 or abs(out_of_d0[1]) > 0
    outside = flt.act(_obs(flt, d_target=8.0, alpha_target=np.pi))  # outside D0: no edge constraint
    np.testing.assert_allclose(outside, [[3.0, 0.0]])


def test_parameters_are_checked():
    inner = Constant(1.0, 0.0, layout_for(CFG).dim)
    with pytest.raises(ValueError, match="d_min"):
        SafetyFilter(inner, CFG, d_min=-1)
    with pytest.raises(ValueError, match="turn"):
        SafetyFilter(inner, CFG, turn=2.0)
    with pytest.raises(ValueError, match="samples"):
        SafetyFilter(inner, CFG, samples=0)
    with pytest.raises(ValueError, match="act"):
        SafetyFilter(object(), CFG)


def test_filtered_law_keeps_robots_apart_at_physics_resolution():
    cfg = EnclosingConfig(dt=0.05, max_time=20.0, n_agents=5, init="in_range")
    law = make_policy("hybrid", cfg)
    flt = SafetyFilter(law, cfg, d_min=0.3)
    plain = summarize(evaluate(law, cfg, 12, seed=3, batch_size=12))
    safe = summarize(evaluate(flt, flt.config, 12, seed=3, batch_size=12))
    assert safe["min_distance_min"] > plain["min_distance_min"]
    assert safe["min_distance_min"] > 0.1
