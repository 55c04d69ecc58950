"""The safety filter: a one-period look-ahead on another controller's action."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.dynamics import unicycle_step
from enclosing_env.core.observation import layout_for
from enclosing_env.evaluation import evaluate, summarize
from enclosing_env.policies.onboard import SafetyFilter, filter_config
from enclosing_env.policies.registry import make_policy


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
    assert flt.config.obs_extras == ("rates", "nearest", "neighbours")
    assert filter_config(flt.config, flt.required_extras) == flt.config
    assert SafetyFilter(inner, CFG, neighbours=0.0).config.obs_extras == ("rates", "nearest")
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


def _arc_target_distances(a, d, bearing, k=200):
    t = np.linspace(0, 0.1, k)
    v, w = a
    x = v * t if abs(w) < 1e-9 else v * np.sin(w * t) / w
    y = 0 * t if abs(w) < 1e-9 else v * (1 - np.cos(w * t)) / w
    return np.hypot(x - d * np.cos(bearing), y - d * np.sin(bearing))


@settings(max_examples=80, deadline=None)
@given(edge=st.sampled_from(["d0", "z0"]), depth=st.floats(0.0, 0.049), bearing=st.floats(-np.pi, np.pi),
       v=st.floats(-3.0, 3.0), w=st.floats(-5.0, 5.0))
def test_a_robot_at_an_edge_retreats_from_it(edge, depth, bearing, v, w):
    # within the edge bands (D0: 0.1 m inside 2R = 6 m; Z0: 0.05 m outside r0 = 0.25 m) the applied
    # arc moves the robot away from the edge by retreat·dt = 0.05 m wherever a candidate can (every
    # bearing but near the robot's side), by at least 0.03 m everywhere, and never towards the edge
    flt = SafetyFilter(Constant(v, w, layout_for(CFG).dim), CFG, remember=0.0)
    d = 6.0 - 0.05 - depth if edge == "d0" else 0.25 + 0.001 + depth
    a = flt.act(_obs(flt, d_target=d, alpha_target=bearing))[0]
    dist = _arc_target_distances(a, d, bearing)
    gain = d - dist[-1] if edge == "d0" else dist[-1] - d
    assert gain >= 0.03
    if abs(np.cos(bearing)) >= 0.1:
        assert gain >= 0.05 - 1e-9
    if edge == "d0":
        assert dist.max() <= d + 1e-3
    else:
        assert dist.min() >= d - 1e-3


def test_a_robot_turning_on_the_spot_at_an_edge_reverses_and_off_the_edges_nothing_changes():
    # the start traced in the log: 60 mm inside D0's edge with the target behind it to the left, the
    # inner law turning on the spot; the filter backs the robot towards the target instead
    flt = SafetyFilter(Constant(0.0, -3.0, layout_for(CFG).dim), CFG, remember=0.0)
    a = flt.act(_obs(flt, d_target=5.94, alpha_target=1.9))[0]
    assert a[0] < 0.0
    assert 5.94 - _arc_target_distances(a, 5.94, 1.9)[-1] >= 0.05 - 1e-9
    off = SafetyFilter(Constant(0.0, -3.0, layout_for(CFG).dim), CFG, remember=0.0, retreat=0.0)
    np.testing.assert_allclose(off.act(_obs(off, d_target=5.94, alpha_target=1.9)), [[0.0, -3.0]])
    # a robot neither near D0's edge nor near Z0 gets the same action whether the retreat is on or off
    rng = np.random.default_rng(3)
    for _ in range(50):
        d, b = rng.uniform(0.31, 5.89), rng.uniform(-np.pi, np.pi)
        fields = dict(d_target=d, alpha_target=b, nearest_flag=1.0, nearest_distance=rng.uniform(0.05, 1.0),
                      nearest_bearing=rng.uniform(-np.pi, np.pi))
        inner = Constant(rng.uniform(-3, 3), rng.uniform(-5, 5), layout_for(CFG).dim)
        on, off = SafetyFilter(inner, CFG), SafetyFilter(inner, CFG, retreat=0.0)
        np.testing.assert_array_equal(on.act(_obs(on, **fields)), off.act(_obs(off, **fields)))


@pytest.mark.parametrize("retreat, exits", [(0.0, 1), (0.5, 0)])
def test_the_retreat_keeps_a_robot_in_d0_as_the_target_walks_away(retreat, exits):
    # physics resolution: a robot 60 mm inside D0's edge turning on the spot while the target moves
    # away from it at 0.3 m/s leaves D0 within 0.2 s; retreating, it stays
    start = np.array([[5.94, 0.0, np.pi - 1.9], [-3.0, 0.5, 0.0]])  # the target 1.9 rad to its left
    cfg = CFG.replace(n_agents=2, init="given", initial_state=start, max_time=1.0,
                      target_motion={"kind": "constant", "speed": 0.3, "heading": np.pi})
    flt = SafetyFilter(Constant(0.0, -3.0, layout_for(cfg).dim), cfg, remember=0.0, retreat=retreat)
    row = evaluate(flt, flt.config, 1, seed=0).rows()[0]
    assert row["d0_exits"] == exits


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
    with pytest.raises(ValueError, match="gamma"):
        SafetyFilter(inner, CFG, gamma=1.5)
    with pytest.raises(ValueError, match="neighbours"):
        SafetyFilter(inner, CFG, neighbours=-0.1)
    with pytest.raises(ValueError, match="d_hard"):
        SafetyFilter(inner, CFG, d_hard=float("nan"))
    with pytest.raises(ValueError, match="retreat=-0.5"):
        SafetyFilter(inner, CFG, retreat=-0.5)
    with pytest.raises(ValueError, match="reciprocal=-0.1"):
        SafetyFilter(inner, CFG, reciprocal=-0.1)


def test_the_angular_neighbours_are_obstacles_too():
    # the nearest reading is 2 m away, but the neighbour ahead (whose ray defines ψ⁺) is 0.3 m
    # dead ahead: 3 m/s for one period would leave 0 m (a third robot nearer than the one hit is
    # how close pairs formed at n = 30)
    reading = dict(nearest_flag=1.0, nearest_distance=2.0, nearest_bearing=np.pi, has_neighbour=1.0,
                   ahead_distance=0.3, ahead_bearing=0.0, behind_distance=2.0, behind_bearing=np.pi,
                   psi_plus=0.1, psi_minus=0.5)
    flt = SafetyFilter(Constant(3.0, 0.0, layout_for(CFG).dim), CFG)
    a = flt.act(_obs(flt, **reading))[0]
    assert _arc_min_distance(a, 0.3, 0.0) >= flt._clear(0.35, np.array(0.3)) - 1e-6
    off = SafetyFilter(Constant(3.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0)
    np.testing.assert_allclose(off.act(_obs(off, **{k: v for k, v in reading.items() if "ahead" not in k
                                                   and "behind" not in k}))[0], [3.0, 0.0])


def test_the_barrier_lets_a_robot_pass_one_beside_it():
    # the n = 30 deadlock: a robot 0.18 m away, 84° to the right; driving straight on brings it
    # about 1 mm nearer before it falls behind. "Never nearer" stopped the robot for ever (and the
    # team queued behind it); the barrier lets it lose a tenth of its margin over d_hard
    reading = dict(nearest_flag=1.0, nearest_distance=0.18, nearest_bearing=-1.46)
    strict = SafetyFilter(Constant(2.0, 0.0, layout_for(CFG).dim), CFG, gamma=0.0, neighbours=0.0)
    assert strict.act(_obs(strict, **reading))[0, 0] == 0.0
    flt = SafetyFilter(Constant(2.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0)
    np.testing.assert_allclose(flt.act(_obs(flt, **reading))[0], [2.0, 0.0])


@settings(max_examples=60, deadline=None)
@given(d=st.floats(0.02, 1.0), bearing=st.floats(-np.pi, np.pi), v=st.floats(-3.0, 3.0), w=st.floats(-5.0, 5.0),
       gamma=st.sampled_from([0.0, 0.1, 0.5]))
def test_the_chosen_arc_keeps_the_barrier(d, bearing, v, w, gamma):
    # along the applied arc the obstacle stays at least min(d_min, d − γ·(d − d_hard)⁺) away: a
    # fixed obstacle is approached at most geometrically, never below d_hard (nor below d if nearer)
    flt = SafetyFilter(Constant(v, w, layout_for(CFG).dim), CFG, gamma=gamma, neighbours=0.0, remember=0.0)
    a = flt.act(_obs(flt, d_target=30.0, nearest_flag=1.0, nearest_distance=d, nearest_bearing=bearing))[0]
    need = min(0.35, d - gamma * max(d - 0.1, 0.0))
    assert _arc_min_distance(a, d * np.cos(bearing), d * np.sin(bearing)) >= need - 1e-3
    assert need >= min(d, 0.1)


def test_filtered_law_keeps_robots_apart_at_physics_resolution():
    cfg = EnclosingConfig(dt=0.05, max_time=20.0, n_agents=5, init="in_range")
    law = make_policy("hybrid", cfg)
    flt = SafetyFilter(law, cfg, d_min=0.3)
    plain = summarize(evaluate(law, cfg, 12, seed=3, batch_size=12))
    safe = summarize(evaluate(flt, flt.config, 12, seed=3, batch_size=12))
    assert safe["min_distance_min"] > plain["min_distance_min"]
    assert safe["min_distance_min"] > 0.1


def _arc_min_distance(a, px, py):
    t = np.linspace(0, 0.1, 200)[1:]
    v, w = a
    x = v * t if abs(w) < 1e-9 else v * np.sin(w * t) / w
    y = 0 * t if abs(w) < 1e-9 else v * (1 - np.cos(w * t)) / w
    return np.hypot(x - px, y - py).min()


def _queued(flt, steps=3):
    """The robot stands still 0.4 m behind a stalled robot (read as nearest for ``steps``
    instants), then a third robot comes 0.3 m behind it and becomes the nearest reading."""
    for _ in range(steps):
        flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.4, nearest_bearing=0.0))
    return flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.3, nearest_bearing=np.pi))[0]


class Switch(Constant):
    """Stands still until told to go."""

    go = False

    def act(self, obs):
        a = super().act(obs)
        return a if self.go else a * 0.0


def test_a_remembered_still_robot_is_avoided_when_another_robot_is_nearer():
    inner = Switch(3.0, 0.0, layout_for(CFG).dim)
    flt = SafetyFilter(inner, CFG, d_min=0.35)
    for _ in range(3):
        flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.4, nearest_bearing=0.0))
    inner.go = True
    a = flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.3, nearest_bearing=np.pi))[0]
    assert _arc_min_distance(a, 0.4, 0.0) >= 0.35 - 1e-6  # 3 m/s straight on would leave 0.1 m
    # without the memory the robot drives at the stalled robot it can no longer read
    inner.go = False
    off = SafetyFilter(inner, CFG, d_min=0.35, remember=0.0)
    for _ in range(3):
        off.act(_obs(off, nearest_flag=1.0, nearest_distance=0.4, nearest_bearing=0.0))
    inner.go = True
    b = off.act(_obs(off, nearest_flag=1.0, nearest_distance=0.3, nearest_bearing=np.pi))[0]
    np.testing.assert_allclose(b, [3.0, 0.0])


def test_memory_follows_the_robots_own_motion():
    # the robot drives 0.1 m/step straight at a still robot 1.0 m ahead: each reading, moved by the
    # dead reckoning, is the same point, so it is remembered; then a robot 0.5 m behind is nearer
    inner = Constant(1.0, 0.0, layout_for(CFG).dim)
    flt = SafetyFilter(inner, CFG, d_min=0.35)
    for k in range(3):
        flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.9 - 0.1 * k, nearest_bearing=0.0))
    assert flt.mem_on.sum() == 1
    np.testing.assert_allclose(flt.mem[0, flt.mem_on[0]], [[0.9, 0.0]], atol=1e-12)
    assert flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.5, nearest_bearing=np.pi)).tolist() == [[1.0, 0.0]]
    # 0.5 m ahead after that step: 1 m/s keeps it at 0.4 ≥ d_min; the next one would not
    assert _arc_min_distance(flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.45,
                                          nearest_bearing=np.pi))[0], 0.5, 0.0) >= 0.35 - 1e-6


@pytest.mark.parametrize("reading", [
    dict(nearest_flag=1.0, nearest_distance=0.6, nearest_bearing=np.pi),   # nearest is farther: gone
    dict(nearest_flag=0.0, nearest_distance=0.0, nearest_bearing=0.0),      # nobody sensed
    dict(nearest_flag=1.0, nearest_distance=0.5, nearest_bearing=0.0),     # it moved away (matched)
])
def test_a_remembered_robot_is_forgotten_when_the_readings_contradict_it(reading):
    flt = SafetyFilter(Switch(3.0, 0.0, layout_for(CFG).dim), CFG)
    for _ in range(3):
        flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.4, nearest_bearing=0.0))
    assert flt.mem_on.any()
    flt.act(_obs(flt, **reading))
    assert not flt.mem_on.any()


def test_a_moving_reading_is_not_remembered_and_a_far_one_is_dropped():
    flt = SafetyFilter(Switch(3.0, 0.0, layout_for(CFG).dim), CFG)
    for k in range(4):  # the nearest robot moves 5 cm per step (> still_tol)
        flt.act(_obs(flt, nearest_flag=1.0, nearest_distance=0.4 + 0.05 * k, nearest_bearing=0.0))
    assert not flt.mem_on.any()
    near = SafetyFilter(Switch(3.0, 0.0, layout_for(CFG).dim), CFG, remember=0.3)
    for _ in range(3):  # still, but beyond the memory radius
        near.act(_obs(near, nearest_flag=1.0, nearest_distance=0.4, nearest_bearing=0.0))
    assert not near.mem_on.any()


def test_only_a_robot_inside_a_neighbour_gap_is_remembered():
    # the robot on the circle (target 3 m to its right, heading clockwise); a still robot 0.4 m
    # dead ahead lies 0.133 rad clockwise around the target; the robot 0.3 m behind is the
    # neighbour behind (ψ⁻ its angle), a team member
    on_circle = dict(d_target=3.0, alpha_target=-np.pi / 2, nearest_flag=1.0, nearest_distance=0.4,
                     nearest_bearing=0.0, has_neighbour=1.0, psi_minus=2.0 * np.arctan(0.15 / 3.0))
    at = 2.0 * np.arctan(0.2 / 3.0)  # its angle around the target
    behind = dict(nearest_flag=1.0, nearest_distance=0.3, nearest_bearing=np.pi)
    # the neighbour ahead itself; beyond the neighbour (ψ⁺ smaller); inside a gap of 1.5 rad
    for psi_plus, kept in [(at, False), (0.5 * at, False), (1.5, True)]:
        flt = SafetyFilter(Switch(3.0, 0.0, layout_for(CFG).dim), CFG)
        for _ in range(3):
            flt.act(_obs(flt, **on_circle, psi_plus=psi_plus))
        assert flt.mem_on.any() == kept, psi_plus
        # a nearer robot behind: the remembered one stays while it stays inside the gap
        flt.act(_obs(flt, **{**on_circle, **behind}, psi_plus=psi_plus))
        assert flt.mem_on.any() == kept, psi_plus
    # the gap closes in front of it (a neighbour now nearer in angle): no longer vouched for
    flt.act(_obs(flt, **{**on_circle, **behind}, psi_plus=0.5 * at))
    assert not flt.mem_on.any()


def test_reset_forgets_and_an_estimator_passes_its_reset_on():
    from enclosing_env.policies.onboard import Estimator

    inner = Switch(3.0, 0.0, layout_for(CFG).dim)
    flt = SafetyFilter(inner, CFG)
    for _ in range(3):
        flt.act(np.repeat(_obs(flt, nearest_flag=1.0, nearest_distance=0.4, nearest_bearing=0.0), 2, axis=0))
    assert flt.mem_on.any(axis=1).all()
    flt.reset(np.array([True, False]))
    assert flt.mem_on.any(axis=1).tolist() == [False, True]
    est = Estimator(flt, flt.config)
    est.reset()
    assert flt._m is None
    inner.go = True
    # a fresh episode: the same readings give the same action as a fresh filter's
    fresh = SafetyFilter(inner, CFG)
    o = _obs(flt, nearest_flag=1.0, nearest_distance=0.3, nearest_bearing=np.pi)
    np.testing.assert_array_equal(flt.act(o), fresh.act(o))


def test_memory_parameters_are_checked():
    inner = Constant(1.0, 0.0, layout_for(CFG).dim)
    for name in ("remember", "still_tol"):
        with pytest.raises(ValueError, match=name):
            SafetyFilter(inner, CFG, **{name: -0.1})
    assert SafetyFilter(inner, CFG, remember=0.5).params()["remember"] == 0.5


class Forward:
    def __init__(self, v):
        self.v = v

    def act(self, obs):
        a = np.zeros(obs.shape[:-1] + (2,))
        a[..., 0] = self.v
        return a


@pytest.mark.parametrize("remember", [0.0, 1.0])
def test_a_queue_behind_a_detected_stalled_robot_at_physics_resolution(remember):
    # robot 0 stalls at once; robot 1, 0.45 m behind it, stops short of it; robot 2 arrives from
    # 1.5 m further back at 3 m/s and stops just behind robot 1, nearer to it than robot 0 is
    cfg = EnclosingConfig(dt=0.1, physics_dt=0.01, max_time=4.0, n_agents=3, init="given", obs_mode="rl",
                          action_scale=(3.0, 5.0),
                          initial_state=((0.0, 2.0, 0.0), (-0.45, 2.0, 0.0), (-1.95, 2.0, 0.0)),
                          failures={"mode": "stall", "count": 1, "time": 0.0, "robots": (0,), "detect": True})
    flt = SafetyFilter(Forward(3.0), cfg, remember=remember)
    res = summarize(evaluate(flt, flt.config, 1, seed=0, batch_size=1))
    if remember:
        assert res["min_distance_min"] >= 0.35 - 1e-9
    else:  # the queued robot forgets the stalled one and is pushed into it
        assert res["min_distance_min"] < 0.1


def test_the_edge_bounds_hold_for_the_robots_own_reading_too():
    # an estimate 1 m off while the reading says the target is 0.4 m dead ahead (Z0 + 0.15 m):
    # full speed ahead is kept on the estimate alone, refused on the reading
    flt = SafetyFilter(Constant(3.0, 0.0, layout_for(CFG).dim), CFG, remember=0.0)
    o = _obs(flt, d_target=1.4, alpha_target=0.0)
    np.testing.assert_allclose(flt.act(o), [[3.0, 0.0]])
    a = flt.act(o, readings=(np.array([0.4]), np.array([0.0])))[0]
    assert _arc_target_distances(a, 0.4, 0.0).min() >= 0.3 - 1e-3
    np.testing.assert_allclose(flt.act(o, readings=(np.array([np.nan]), np.array([0.0]))), [[3.0, 0.0]])
    # D0's edge likewise: the reading 5.95 m away behind the robot, the estimate 5 m
    o = _obs(flt, d_target=5.0, alpha_target=np.pi)
    a = flt.act(o, readings=(np.array([5.95]), np.array([np.pi])))[0]
    assert _arc_target_distances(a, 5.95, np.pi).max() <= 5.95 + 1e-3
    with pytest.raises(ValueError, match="readings have shapes"):
        flt.act(o, readings=(np.zeros(2), np.zeros(2)))
    with pytest.raises(ValueError, match="expected 2"):
        flt.act(o, readings=(np.zeros(1),))


def test_behind_a_lagging_estimate_a_robot_driving_past_the_target_stays_out_of_z0():
    # the case the log traced: an estimate lagging a wandering target by 0.07-0.1 m as a robot drove
    # past it, the robot came within 0.211 m of the target (Z0: 0.25 m) while the estimate said
    # 0.31 m. Here an estimate held 0.15 m off, a robot driving straight to pass 0.2 m from the
    # target: checked on the estimate alone it enters Z0 (physics resolution), on the reading too it
    # does not
    from enclosing_env.policies.onboard import Estimator, TargetFilter

    class LaggingTarget(TargetFilter):
        def update(self, pose, fresh, d, alpha):
            super().update(pose, fresh, d, alpha)
            self.x[0, 1] = -0.35  # robot 0's odometry frame: the target is at (2, -0.2); estimated 0.15 m off

    class Lagging(Estimator):
        def __init__(self, inner, config):
            super().__init__(inner, config)
            self.target = LaggingTarget(self.params, config.dt)

    class Straight:
        def act(self, obs):
            return np.broadcast_to(np.array([2.0, 0.0]), obs.shape[:-1] + (2,)).copy()

    cfg = CFG.replace(n_agents=2, init="given", initial_state=np.array([[-2.0, 0.2, 0.0], [3.0, 0.0, -np.pi / 2]]),
                      max_time=2.0)
    entries = {}
    for checked in (False, True):
        flt = SafetyFilter(Straight(), cfg, remember=0.0)
        flt.takes_readings = checked
        entries[checked] = evaluate(Lagging(flt, flt.config), flt.config, 1, seed=0).rows()[0]["z0_entries"]
    assert entries == {False: 1, True: 0}, entries


def _pair_period(flt, p, h, actions_of, k=400):
    """Two robots at positions p (2, 2) and headings h (2,), each reading the other as its nearest
    robot, filtered by ``flt`` for one period: their distance at k instants of it, and the actions."""
    rel = p[::-1] - p
    d = np.hypot(*rel.T)
    bearing = np.arctan2(rel[:, 1], rel[:, 0]) - h
    o = np.concatenate([_obs(flt, d_target=30.0, nearest_flag=1.0, nearest_distance=d[i],
                             nearest_bearing=bearing[i]) for i in range(2)])
    flt.inner.a = actions_of
    a = flt.act(o)
    t = np.linspace(0.0, flt.inner_config.dt, k)[:, None]
    xy = unicycle_step(np.c_[p, h], a, t)[..., :2]  # (k, 2 robots, 2)
    return np.hypot(*(xy[:, 0] - xy[:, 1]).T), a


def _advance(p, h, a, dt):
    """Positions and headings after one period of the exact unicycle arcs ``a`` (2, 2)."""
    s = unicycle_step(np.c_[p, h], a, dt)
    return s[:, :2], s[:, 2]


class PerRobot(Constant):
    def act(self, obs):
        return np.array(self.a, dtype=float).reshape(obs.shape[:-1] + (2,))


def test_two_robots_that_each_turn_away_do_not_close_in_together():
    # the traced n = 12 start: 0.080 m apart, each with the other slightly ahead on its side and
    # their headings converging by 0.24 rad; each alone turns away from the other's current point,
    # and together they closed to 0.047 m in one period
    p = np.array([[0.0, 0.0], [0.0802 * np.cos(-1.433), 0.0802 * np.sin(-1.433)]])
    h = np.array([0.0, 0.239])
    acts = np.array([[2.166, 0.705], [1.937, -0.315]])
    off = SafetyFilter(PerRobot(0.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0, reciprocal=0.0)
    dist, a = _pair_period(off, p, h, acts)
    np.testing.assert_allclose(a, acts)  # each arc alone keeps the other's point: both kept
    assert dist.min() < 0.06
    on = SafetyFilter(PerRobot(0.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0)
    dist, a = _pair_period(on, p, h, acts)
    assert dist.min() >= 0.0802 - 1e-4
    # both are held, and turn on the spot away from the other (robot 0 has it on its right)
    np.testing.assert_allclose(a, [[0.0, 0.6 * 5.0], [0.0, -0.6 * 5.0]])


def test_two_robots_holding_each_other_get_going_again():
    # the n = 30 deadlock: 0.09 m apart, each with the other slightly ahead on its side, both
    # wanting to drive straight on; standing still at the inner turn rate (0) would be for good
    p = np.array([[0.0, 0.0], [0.0896 * np.cos(-1.394), 0.0896 * np.sin(-1.394)]])
    h = np.array([0.0, -1.394 + np.pi - 1.471])
    flt = SafetyFilter(PerRobot(0.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0)
    d0, moved = np.hypot(*(p[1] - p[0])), 0
    for _ in range(6):
        dist, a = _pair_period(flt, p, h, np.array([[2.8, 0.0], [1.5, 0.0]]))
        assert dist.min() >= d0 - 1e-4
        moved += a[:, 0] > 0
        p, h = _advance(p, h, a, CFG.dt)
    assert np.all(moved >= 3)  # both drive on within a few periods
    assert np.hypot(*(p[1] - p[0])) > 0.3


@settings(max_examples=400, deadline=None)  # without the rule, about 1 % of such cases close in
@given(d=st.floats(0.02, 0.099), b1=st.floats(-np.pi, np.pi), dh=st.floats(-np.pi, np.pi),
       v=st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=2),
       w=st.lists(st.floats(-5.0, 5.0), min_size=2, max_size=2))
def test_two_near_robots_under_the_filter_never_come_nearer(d, b1, dh, v, w):
    p = np.array([[0.0, 0.0], [d * np.cos(b1), d * np.sin(b1)]])
    flt = SafetyFilter(PerRobot(0.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0)
    dist, _ = _pair_period(flt, p, np.array([0.0, dh]), np.stack([v, w], axis=1))
    assert dist.min() >= d - 1e-4  # checked at 10 samples of the arcs: the worst of 3,000 draws lost 1.3e-5 m


# ------------------------------------------------------------------ actuation delay and noise
def _readings(rng, lay, M):
    """Random filter observations (M, dim): targets near Z0, near D0's edge or between, robots
    read near and far, neighbours; a few rows without the target or the nearest robot."""
    o = np.zeros((M, lay.dim))
    u = rng.random((M, 6))
    fields = dict(target_sensed=u[:, 0] < 0.9, in_range=1.0,
                  d_target=np.where(u[:, 1] < 0.3, rng.uniform(0.2, 0.4, M),
                                    np.where(u[:, 1] < 0.6, rng.uniform(5.8, 6.1, M), rng.uniform(0.3, 6.0, M))),
                  alpha_target=rng.uniform(-np.pi, np.pi, M), nearest_flag=u[:, 2] < 0.9,
                  nearest_distance=rng.uniform(0.02, 0.8, M), nearest_bearing=rng.uniform(-np.pi, np.pi, M),
                  has_neighbour=u[:, 3] < 0.8, ahead_distance=rng.uniform(0.05, 1.0, M),
                  ahead_bearing=rng.uniform(-np.pi, np.pi, M), behind_distance=rng.uniform(0.05, 1.0, M),
                  behind_bearing=rng.uniform(-np.pi, np.pi, M), psi_minus=rng.uniform(0, 2, M),
                  psi_plus=rng.uniform(0, 2, M))
    for k, v in fields.items():
        o[:, lay[k]] = v
    return o


def _rollout(flt, seed, steps=4, M=12):
    """``flt``'s actions (steps, M, 2) over ``steps`` instants of random readings (half the rows keep
    theirs from one instant to the next, so the memory fills), random inner actions (a fifth zero)
    and random own readings of the target (a third missing)."""
    rng = np.random.default_rng(seed)
    lay = layout_for(flt.config)
    o, outs = _readings(rng, lay, M), []
    for _ in range(steps):
        o = np.where(rng.random((M, 1)) < 0.5, o, _readings(rng, lay, M))
        flt.inner.a = np.where(rng.random((M, 1)) < 0.2, 0.0, rng.uniform([-3, -5], [3, 5], (M, 2)))
        rd = np.where(rng.random(M) < 0.3, np.nan, rng.uniform(0.2, 6.1, M))
        outs.append(flt.act(o, readings=(rd, rng.uniform(-np.pi, np.pi, M))))
    return np.array(outs)


#: The filter's actions on ``_rollout(seed=0)`` before it knew of delay and noise (the main branch
#: at 8d14a96, rounded to 1e-12); 24 of the 48 differ from the inner action.
_BEFORE = np.array([
    [[2.619396500846, -1.123257880443], [-1.508478065703, 3.76932893329], [2.368370981321, -4.517344049981],
     [-1.810655814963, 1.362836535995], [1.733070933809, 1.066925067406], [0.0, 0.0],
     [0.0, 3.15510406659], [-1.697596913567, -4.248673051272], [1.5, -3.0],
     [-0.0, 2.732645980413], [1.927359636468, -1.016644489018], [-1.23554183899, -2.22879110563]],
    [[0.0, 0.0], [0.351454316323, 3.451430809582], [-3.0, 3.0],
     [0.0, 0.0], [-0.0, 3.144143079997], [-2.461840666702, 4.125459074537],
     [0.0, -3.031368852395], [-1.225876518014, 0.95554854841], [1.5, 3.0],
     [0.0, 3.0], [0.0, 0.0], [-2.329513108182, -3.387921828933]],
    [[-0.351761054503, 4.419395858731], [-2.328855921593, 2.691824905148], [-0.0, -2.636793364585],
     [0.0, -1.498950001887], [0.0, 0.0], [0.0, -1.038945507752],
     [0.0, -0.428956630712], [-1.682225122115, 3.519583689192], [1.897480226531, -3.644345595477],
     [0.0, 3.0], [1.461544551073, -2.318239792003], [-1.280423322803, 3.483128149077]],
    [[0.0, 0.0], [0.0, -3.0], [-3.0, 3.0],
     [-1.5, 0.0], [0.0, 3.730073484107], [0.0, 0.0],
     [-2.787887470869, 2.429635082731], [0.0, 0.0], [-2.785316643827, 3.12811658297],
     [-0.0, 1.665897137616], [0.0, -2.4838189532], [0.0, 0.0]],
])


def test_without_delay_or_noise_the_actions_are_those_of_before():
    flt = SafetyFilter(PerRobot(0.0, 0.0, layout_for(CFG).dim), CFG)
    assert (flt.delay, flt.sigma_v, flt.sigma_omega) == (0, 0.0, 0.0)
    np.testing.assert_allclose(_rollout(flt, 0), _BEFORE, rtol=0.0, atol=1e-9)


def test_the_delay_and_the_noise_come_from_the_robots_own_config():
    cfg = CFG.replace(actuator_noise={"delay": 2, "v": 0.1, "omega": 0.05})
    inner = Constant(1.0, 0.0, layout_for(cfg).dim)
    flt = SafetyFilter(inner, cfg)
    assert (flt.delay, flt.sigma_v, flt.sigma_omega) == (2, 0.1, 0.05)
    told = SafetyFilter(inner, CFG, delay=1, sigma_v=0.2, sigma_omega=0.0, noise_k=2.0)
    assert {k: told.params()[k] for k in ("delay", "sigma_v", "sigma_omega", "noise_k")} == \
        dict(delay=1, sigma_v=0.2, sigma_omega=0.0, noise_k=2.0)
    for kw, name in [(dict(delay=-1), "delay=-1"), (dict(delay=1.5), "delay=1.5"), (dict(delay=True), "delay=True"),
                     (dict(sigma_v=-0.1), "sigma_v=-0.1"), (dict(sigma_omega=float("nan")), "sigma_omega=nan"),
                     (dict(noise_k=-1.0), "noise_k=-1.0")]:
        with pytest.raises(ValueError, match=name):
            SafetyFilter(inner, CFG, **kw)


def _queued_run(flt, start, obstacle, actions, delay, k=40):
    """Robots at ``start`` (R, 3), each reading the other (two robots) or a still robot at
    ``obstacle`` (one robot) as its nearest, filtered by ``flt`` with the inner actions
    ``actions[s]`` (R, 2) at instant s; as in the world, each command is applied ``delay`` periods
    after it was issued (zero actions before the first arrives). Returns the distance at k instants
    of each period, (periods, k), and whether the command applied in each period was issued while
    the two were closer than the filter's ``reciprocal``."""
    state, queue, near_q = np.array(start, float), np.zeros((delay,) + np.shape(actions[0])), [True] * delay
    dists, near = [], []
    for a in actions:
        pts = state[::-1, :2] if obstacle is None else np.asarray(obstacle, float)[None]
        rel = pts - state[:, :2]
        d = np.hypot(*rel.T)
        bearing = np.arctan2(rel[:, 1], rel[:, 0]) - state[:, 2]
        flt.inner.a = a
        c = flt.act(np.concatenate([_obs(flt, d_target=30.0, nearest_flag=1.0, nearest_distance=d[i],
                                         nearest_bearing=bearing[i]) for i in range(len(state))]))
        queue, near_q = np.concatenate([queue, c[None]]), near_q + [bool(d[0] < flt.reciprocal)]
        applied, queue, was_near, near_q = queue[0], queue[1:], near_q[0], near_q[1:]
        xy = unicycle_step(state, applied, np.linspace(0.0, flt.inner_config.dt, k)[:, None])
        other = xy[:, ::-1, :2] if obstacle is None else np.asarray(obstacle, float)
        dists.append(np.hypot(*(xy[:, 0, :2] - other[:, 0] if obstacle is None else xy[:, 0, :2] - other).T))
        near.append(was_near)
        state = xy[-1]
    return np.array(dists), np.array(near)


_ACTIONS = st.lists(st.tuples(st.floats(-3.0, 3.0), st.floats(-5.0, 5.0)), min_size=8, max_size=8)


@settings(max_examples=300, deadline=None)
@given(d=st.floats(0.05, 0.6), bearing=st.floats(-np.pi, np.pi), heading=st.floats(-np.pi, np.pi),
       delay=st.integers(0, 3), actions=_ACTIONS)
def test_under_delay_a_still_robot_is_approached_through_the_barrier_never_past_it(d, bearing, heading, delay,
                                                                                   actions):
    # the commands come out of the delay queue; the filter predicts the queued ones, so each new
    # command's arc keeps the barrier from where the robot will be: a still robot d away is never
    # nearer than min(d, d_hard) (blind to the delay, about 5 % of such runs went past it)
    flt = SafetyFilter(PerRobot(0.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0, delay=delay)
    start = [[-d * np.cos(bearing), -d * np.sin(bearing), heading]]
    dist, _ = _queued_run(flt, start, (0.0, 0.0), [np.array([a]) for a in actions], delay)
    assert dist.min() >= min(d, flt.d_hard) - 1e-4


@settings(max_examples=400, deadline=None)
@example(d=0.0955, b1=-0.848, dh=1.446, delay=3, seed=2454782792, hold=False)  # blind: 73 mm nearer
@example(d=0.0893, b1=-1.768, dh=2.804, delay=2, seed=152221564, hold=False)   # blind: 27 mm nearer
@example(d=0.0501, b1=-1.421, dh=-0.075, delay=3, seed=1784230430, hold=True)  # translating at every instant: 16 mm
@given(d=st.floats(0.02, 0.099), b1=st.floats(-np.pi, np.pi), dh=st.floats(-np.pi, np.pi),
       delay=st.integers(0, 3), seed=st.integers(0, 2 ** 32 - 1), hold=st.booleans())
def test_two_near_robots_under_delay_never_come_nearer(d, b1, dh, delay, seed, hold):
    # both robots filtered, their commands out of the delay queue (empty at the start, as in an
    # episode), random inner actions (held for the run or new each instant): while the commands
    # applied were issued with the two inside `reciprocal`, their distance never shrinks. Blind to
    # the delay about 1 % of such runs came nearer; predicting its own queue but translating at
    # every instant, about one in 1,000 did (the other's queue is not known to it): the examples
    p = np.array([[0.0, 0.0, 0.0], [d * np.cos(b1), d * np.sin(b1), dh]])
    flt = SafetyFilter(PerRobot(0.0, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0, delay=delay)
    acts = np.random.default_rng(seed).uniform([-3.0, -5.0], [3.0, 5.0], (1 if hold else 3 * (delay + 1), 2, 2))
    dist, near = _queued_run(flt, p, None, np.broadcast_to(acts, (3 * (delay + 1), 2, 2)), delay)
    upto = len(near) if near.all() else int(np.argmin(near))  # the periods before the first far-issued command
    assert dist[:upto].min(initial=np.inf) >= d - 1e-4


def test_under_actuation_noise_the_worst_case_of_the_arc_keeps_the_bound():
    # a robot 0.5 m dead ahead; 1.4 m/s for a period ends 0.36 m from it (d_min 0.35): kept with
    # exact actuators; under 10 % speed noise bounded at 3σ the arc may end 4.2 cm shorter, so the
    # filter slows to 1.05 m/s, whose worst case ends 0.364 m away
    reading = dict(nearest_flag=1.0, nearest_distance=0.5, nearest_bearing=0.0)
    exact = SafetyFilter(Constant(1.4, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0)
    np.testing.assert_allclose(exact.act(_obs(exact, **reading)), [[1.4, 0.0]])
    noisy = SafetyFilter(Constant(1.4, 0.0, layout_for(CFG).dim), CFG, neighbours=0.0, remember=0.0, sigma_v=0.1)
    a = noisy.act(_obs(noisy, **reading))[0]
    np.testing.assert_allclose(a, [1.05, 0.0])
    assert 0.5 - a[0] * 0.1 * (1.0 + 3 * 0.1) >= 0.35


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("known", [False, True])
def test_a_queue_behind_a_stalled_robot_under_actuation_noise_at_physics_resolution(delay, known):
    # the queue of the test above under 10 % actuation noise (and a delay): a filter that assumes
    # exact actuators lets a robot stop short of the stalled one by less than d_min in some
    # episodes; with the noise's reach in its bounds none does
    cfg = EnclosingConfig(dt=0.1, physics_dt=0.01, max_time=4.0, n_agents=3, init="given", obs_mode="rl",
                          action_scale=(3.0, 5.0),
                          initial_state=((0.0, 2.0, 0.0), (-0.45, 2.0, 0.0), (-1.95, 2.0, 0.0)),
                          failures={"mode": "stall", "count": 1, "time": 0.0, "robots": (0,), "detect": True},
                          actuator_noise={"v": 0.1, "omega": 0.1, "delay": delay})
    flt = SafetyFilter(Forward(3.0), cfg, **({} if known else dict(sigma_v=0.0, sigma_omega=0.0)))
    closest = np.array([r["min_distance"] for r in evaluate(flt, flt.config, 20, seed=0, batch_size=20).rows()])
    assert (closest.min() >= 0.35) == known, closest.min()
