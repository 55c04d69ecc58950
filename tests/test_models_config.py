"""Validation of the world-model fields of the configuration: a bad value raises ValueError
naming the field; dicts of a model's fields are accepted; to_dict/from_dict round-trips."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import enclosing_env
from enclosing_env.core.config import PRESETS, EnclosingConfig
from enclosing_env.core.models import ActuatorNoise, Failures, SensorNoise, TargetMotion

BAD = [
    # (field named in the message, overrides)
    ("sensor_noise.d", dict(sensor_noise={"d": -0.1})),
    ("sensor_noise.alpha", dict(sensor_noise={"alpha": -1e-9})),
    ("sensor_noise.psi", dict(sensor_noise={"psi": math.nan})),
    ("sensor_noise.d", dict(sensor_noise={"d": math.inf})),
    ("sensor_noise.d", dict(sensor_noise={"d": True})),
    ("sensor_noise.d", dict(sensor_noise={"d": "0.1"})),
    ("sensor_noise.dropout", dict(sensor_noise={"dropout": 1.0})),
    ("sensor_noise.dropout", dict(sensor_noise={"dropout": -0.01})),
    ("sensor_noise.bogus", dict(sensor_noise={"bogus": 1})),
    ("sensor_noise", dict(sensor_noise=0.1)),
    ("actuator_noise.v", dict(actuator_noise={"v": -0.5})),
    ("actuator_noise.omega", dict(actuator_noise={"omega": math.nan})),
    ("actuator_noise.delay", dict(actuator_noise={"delay": -1})),
    ("actuator_noise.delay", dict(actuator_noise={"delay": 1.5})),
    ("actuator_noise.delay", dict(actuator_noise={"delay": True})),
    ("actuator_noise.v_max_range", dict(actuator_noise={"v_max_range": (5.0, 13.0)})),   # beyond v_max = 12
    ("actuator_noise.v_max_range", dict(actuator_noise={"v_max_range": (8.0, 5.0)})),
    ("actuator_noise.v_max_range", dict(actuator_noise={"v_max_range": (0.0, 5.0)})),
    ("actuator_noise.omega_max_range", dict(actuator_noise={"omega_max_range": (10.0, 51.0)})),
    ("actuator_noise.omega_max_range", dict(actuator_noise={"omega_max_range": 10.0})),
    ("target_motion.kind", dict(target_motion={"kind": "teleport"})),
    ("target_motion.speed", dict(target_motion={"kind": "constant", "speed": 12.0})),             # = v̄
    ("target_motion.speed", dict(target_motion={"kind": "constant", "speed": -1.0})),
    ("target_motion.speed", dict(target_motion={"kind": "static", "speed": 1.0})),
    ("target_motion.speed", dict(target_motion={"kind": "constant", "speed": 6.0},
                                 actuator_noise={"v_max_range": (5.0, 12.0)})),                   # ≥ slowest robot
    ("target_motion.heading_noise", dict(target_motion={"kind": "random_walk", "speed": 1, "heading_noise": -1})),
    ("target_motion.radius", dict(target_motion={"kind": "circle", "speed": 1, "radius": 0.0})),
    ("target_motion.turn_rate", dict(target_motion={"kind": "evasive", "speed": 1, "turn_rate": 0.0})),
    ("target_motion.heading", dict(target_motion={"kind": "constant", "speed": 1, "heading": math.inf})),
    ("target_motion.clockwise", dict(target_motion={"kind": "circle", "speed": 1, "clockwise": "yes"})),
    ("failures.mode", dict(failures={"mode": "explode"})),
    ("failures.count", dict(failures={"mode": "vanish", "count": 5})),                           # = n
    ("failures.count", dict(failures={"mode": "stall", "count": 0})),
    ("failures.time", dict(failures={"mode": "vanish", "time": -1.0})),
    ("failures.time", dict(failures={"mode": "vanish", "time": (3.0, 1.0)})),
    ("failures.time", dict(failures={"mode": "vanish", "time": 60.0})),                          # episode end
    ("failures.robots", dict(failures={"mode": "vanish", "count": 1, "robots": [5]})),
    ("failures.robots", dict(failures={"mode": "vanish", "count": 2, "robots": [1, 1]})),
    ("failures.robots", dict(failures={"mode": "vanish", "count": 2, "robots": [1]})),
    ("failures.detect", dict(failures={"mode": "stall", "detect": 1})),
    ("physics_dt", dict(physics_dt=0.03)),                                                     # 0.05 / 0.03
    ("physics_dt", dict(physics_dt=0.0)),
    ("physics_dt", dict(physics_dt=-0.01)),
    ("physics_dt", dict(physics_dt=0.1)),                                                      # > dt
    ("physics_dt", dict(physics_dt=math.nan)),
    ("obs_extras", dict(obs_extras=("bogus",))),
    ("obs_extras", dict(obs_extras="age")),
    ("obs_extras", dict(obs_extras=("age", "age"))),
]


@pytest.mark.parametrize("field, overrides", BAD, ids=[f"{f}-{i}" for i, (f, _) in enumerate(BAD)])
def test_bad_model_values_raise_naming_the_field(field, overrides):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        EnclosingConfig(**overrides)
    # and through every public entry point
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        enclosing_env.parallel_env(**overrides)


@pytest.mark.parametrize("cls, kwargs", [
    (SensorNoise, dict(d=-1.0)), (SensorNoise, dict(dropout=1.0)), (ActuatorNoise, dict(delay=-2)),
    (TargetMotion, dict(kind="nope")), (Failures, dict(mode="vanish", count=0)),
])
def test_model_dataclasses_validate_on_their_own(cls, kwargs):
    with pytest.raises(ValueError):
        cls(**kwargs)


def test_dicts_and_instances_are_the_same_model():
    as_dict = EnclosingConfig(sensor_noise={"d": 0.1, "dropout": 0.2},
                              actuator_noise={"v": 0.1, "delay": 2, "v_max_range": [6, 9]},
                              target_motion={"kind": "circle", "speed": 1.0, "radius": 2.0},
                              failures={"mode": "stall", "count": 2, "time": [1, 2], "robots": [0, 3]})
    as_obj = EnclosingConfig(sensor_noise=SensorNoise(d=0.1, dropout=0.2),
                             actuator_noise=ActuatorNoise(v=0.1, delay=2, v_max_range=(6.0, 9.0)),
                             target_motion=TargetMotion(kind="circle", speed=1.0, radius=2.0),
                             failures=Failures(mode="stall", count=2, time=(1.0, 2.0), robots=(0, 3)))
    assert as_dict == as_obj and hash(as_dict) == hash(as_obj)
    assert isinstance(as_dict.sensor_noise, SensorNoise) and isinstance(as_dict.failures.time, tuple)
    assert as_dict.actuator_noise.v_max_range == (6.0, 9.0)


def test_numpy_scalars_are_accepted():
    c = EnclosingConfig(sensor_noise={"d": np.float32(0.5), "dropout": np.float64(0.1)},
                        actuator_noise={"delay": np.int64(3)}, physics_dt=np.float64(0.01))
    assert c.actuator_noise.delay == 3 and type(c.actuator_noise.delay) is int
    assert c.substeps == 5


def test_obs_extras_order_is_canonical():
    a = EnclosingConfig(obs_extras=["neighbours", "rates"])
    b = EnclosingConfig(obs_extras=("rates", "neighbours"))
    assert a == b and a.obs_extras == ("rates", "neighbours")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_round_trip(name):
    c = EnclosingConfig.preset(name)
    d = c.to_dict()
    assert EnclosingConfig.from_dict(d) == c
    assert EnclosingConfig.from_dict(json.loads(json.dumps(d))) == c
    assert c.replace() == c
    assert c.ideal == (name in ("default", "paper"))


@given(sd=st.floats(0, 1), p=st.floats(0, 0.99), delay=st.integers(0, 5),
       speed=st.floats(0, 11.9), kind=st.sampled_from(["constant", "random_walk", "circle", "evasive"]),
       heading=st.one_of(st.none(), st.floats(-3.14, 3.14)),
       time=st.one_of(st.floats(0, 50), st.tuples(st.floats(0, 20), st.floats(20, 50))),
       mode=st.sampled_from(["none", "vanish", "stall"]), pdt=st.sampled_from([None, 0.05, 0.01, 0.005]))
def test_any_valid_model_config_round_trips(sd, p, delay, speed, kind, heading, time, mode, pdt):
    c = EnclosingConfig(sensor_noise={"d": sd, "alpha": sd / 2, "dropout": p},
                        actuator_noise={"v": sd, "delay": delay, "omega_max_range": (10.0, 50.0)},
                        target_motion={"kind": kind, "speed": speed, "heading": heading},
                        failures={"mode": mode, "count": 2, "time": time}, physics_dt=pdt,
                        obs_extras=("age", "rates"))
    assert EnclosingConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c


def test_the_task_speed_check_uses_the_slowest_possible_robot():
    EnclosingConfig(target_motion={"kind": "constant", "speed": 4.9}, actuator_noise={"v_max_range": (5.0, 12.0)})
    EnclosingConfig(target_motion={"kind": "constant", "speed": 11.99})


def test_failures_off_ignore_count():
    # mode "none": nothing fails, the count is not a constraint
    EnclosingConfig(n_agents=2, failures={"mode": "none", "count": 3})


def _refused(field: str, **overrides) -> str:
    """Refused naming ``field`` by the config, by ``replace`` (evaluation_config's path) and by the env."""
    for build in (lambda: EnclosingConfig(**overrides), lambda: EnclosingConfig().replace(**overrides),
                  lambda: enclosing_env.parallel_env(**overrides)):
        with pytest.raises(ValueError, match=field.replace(".", r"\.")) as err:
            build()
    return str(err.value)


def test_a_delay_no_command_outlives_is_refused():
    # 200 steps: with a delay of 200 or more no command ever arrives (zero actions throughout)
    msg = _refused("actuator_noise.delay", dt=0.05, max_time=10.0, actuator_noise={"delay": 250})
    assert "< 200" in msg
    _refused("actuator_noise.delay", dt=0.05, max_cycles=200, actuator_noise={"delay": 200})
    assert EnclosingConfig(dt=0.05, max_cycles=200, actuator_noise={"delay": 199}).actuator_noise.delay == 199


def test_a_failure_window_beyond_the_episode_is_refused():
    # (10, 1000) in a 60 s episode: about 95 % of the draws would fall after its end
    msg = _refused("failures.time", failures={"mode": "vanish", "time": (10.0, 1000.0)})
    assert "<= 60" in msg
    _refused("failures.time", max_cycles=100, dt=0.05, failures={"mode": "stall", "time": (1.0, 5.01)})
    # both ends within the episode: accepted, the end may be the episode's last instant
    assert EnclosingConfig(failures={"mode": "vanish", "time": (10.0, 60.0)}).failures.time == (10.0, 60.0)
    assert EnclosingConfig(dt=0.1, max_time=0.3, failures={"mode": "vanish", "time": (0.1, 0.3)}).n_steps == 3
    # with the failures off the window is no constraint (the default (10, 30) in a short episode)
    EnclosingConfig(max_time=5.0, failures={"mode": "none", "time": (10.0, 30.0)})


@pytest.mark.parametrize("robots", [{2: "x"}, {2}, "2", b"\x02", (i for i in [2]), 2, [2.0], [True], np.array([2.0]),
                                    {"a": 2}.values()])
def test_failed_robots_must_be_a_sequence_of_indices(robots):
    _refused("failures.robots", failures={"mode": "vanish", "count": 1, "robots": robots})


@pytest.mark.parametrize("robots", [[2], (2,), np.array([2]), range(2, 3), [np.int64(2)]])
def test_failed_robots_accept_lists_tuples_and_integer_arrays(robots):
    assert EnclosingConfig(failures={"mode": "vanish", "count": 1, "robots": robots}).failures.robots == (2,)
