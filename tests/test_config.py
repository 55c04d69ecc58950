import math

import numpy as np
import pytest

from enclosing_env.core.config import PAPER_INITIAL_STATE, EnclosingConfig, action_box


def test_defaults_match_issue():
    c = EnclosingConfig()
    assert (c.n_agents, c.R, c.v_max, c.omega_max, c.r0, c.dt, c.max_time) == (5, 3.0, 12.0, 50.0, 0.25, 0.05, 60.0)
    assert c.n_steps == 1200 and math.isinf(c.sensing_radius) and c.target == (0.0, 0.0)


def test_paper_preset_is_section_5():
    c = EnclosingConfig.preset("paper")
    assert (c.n_agents, c.R, c.v_max, c.omega_max, c.r0, c.dt) == (5, 3.0, 12.0, 50.0, 0.25, 0.01)
    assert c.n_steps == 6000 and c.init == "paper"
    assert c.initial_state == PAPER_INITIAL_STATE
    assert c.initial_state[2] == (-10.0, -10.8, -0.35 * math.pi)


@pytest.mark.parametrize("field,value", [
    ("R", 0.0), ("R", -1.0), ("r0", 3.0), ("r0", 5.0), ("n_agents", 0), ("dt", 0.0), ("dt", -0.1),
    ("R", math.nan), ("v_max", math.inf), ("omega_max", -1.0), ("max_time", math.nan), ("tol", 0.0),
    ("n_agents", 2.5), ("n_agents", True), ("sensing_radius", 5.0), ("sensing_radius", math.nan),
    ("init", "bogus"), ("action_mode", "weird"), ("obs_mode", "x"), ("max_cycles", 0),
    ("target", (0.0, math.inf)), ("target", (1.0,)), ("square_size", 0.4),
])
def test_invalid_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        EnclosingConfig(**{field: value})


def test_error_names_value_and_allowed_range():
    with pytest.raises(ValueError) as e:
        EnclosingConfig(r0=4.0)
    assert "r0=4.0" in str(e.value) and "R=3.0" in str(e.value)


def test_unknown_keys_and_presets():
    with pytest.raises(ValueError, match="bogus_key"):
        EnclosingConfig.from_kwargs(bogus_key=1)
    with pytest.raises(ValueError, match="nope"):
        EnclosingConfig.from_kwargs(preset="nope")
    with pytest.raises(ValueError, match="n_agents=4"):
        EnclosingConfig.from_kwargs(preset="paper", n_agents=4)
    with pytest.raises(ValueError, match="reward_weights.oops"):
        EnclosingConfig(reward_weights={"oops": 1.0})
    with pytest.raises(ValueError, match="reward_weights.orbit"):
        EnclosingConfig(reward_weights={"orbit": -1.0})


def test_max_cycles_overrides_max_time_and_roundtrip():
    c = EnclosingConfig.from_kwargs(max_cycles=7, dt=0.1)
    assert c.n_steps == 7 and c.episode_time == pytest.approx(0.7)
    assert EnclosingConfig.from_dict(c.to_dict()) == c
    p = EnclosingConfig.preset("paper")
    assert EnclosingConfig.from_dict(p.to_dict()) == p
    assert c.replace(max_time=2.0).n_steps == 20


def test_initial_state_validation():
    with pytest.raises(ValueError, match="shape"):
        EnclosingConfig(init="given", n_agents=2, initial_state=[[0, 1, 0]])
    with pytest.raises(ValueError, match="non-finite"):
        EnclosingConfig(init="given", n_agents=1, initial_state=[[0, math.nan, 0]])
    with pytest.raises(ValueError, match="initial_state"):
        EnclosingConfig(init="given", n_agents=1)
    c = EnclosingConfig(init="given", n_agents=1, initial_state=[[4, 0, 0]])
    assert c.initial_state == ((4.0, 0.0, 0.0),)


def test_replace_refuses_team_size_that_breaks_the_start():
    with pytest.raises(ValueError, match="n_agents"):
        EnclosingConfig.preset("paper").replace(n_agents=3)


@pytest.mark.parametrize("field", ["target", "action_scale"])
@pytest.mark.parametrize("bad", [(True, 1.0), [1.0, False], "12", {1.0, 2.0}, {"a": 1.0, "b": 2.0}, True,
                                 (1.0, 2.0, 3.0), np.array([[1.0, 2.0]]), np.array([True, False])])
def test_pairs_refuse_bools_strings_sets(field, bad):
    with pytest.raises(ValueError, match=f"{field}=.* is invalid"):
        EnclosingConfig(**{field: bad})


def test_pairs_accept_sequences_and_arrays_in_order():
    c = EnclosingConfig(target=np.array([1, 2]), action_scale=[3, np.float32(5.0)])
    assert c.target == (1.0, 2.0) and c.action_scale == (3.0, 5.0)
    assert all(type(v) is float for v in c.target + c.action_scale)


def test_to_dict_is_json_with_numpy_numbers():
    import json

    c = EnclosingConfig(n_agents=np.int64(3), max_cycles=np.int32(10), reward_weights={"exit": np.float32(2.0)})
    back = EnclosingConfig.from_dict(json.loads(json.dumps(c.to_dict())))
    assert back == c and type(c.n_agents) is int and type(c.max_cycles) is int
    assert type(c.reward_weights.exit) is float


def test_start_states_refuse_bools():
    with pytest.raises(ValueError, match="initial_state is invalid: a boolean"):
        EnclosingConfig(init="given", n_agents=1, initial_state=[[True, 1.0, 0.0]])
    with pytest.raises(ValueError, match="a boolean"):
        EnclosingConfig(init="given", n_agents=1, initial_state=((4.0, np.bool_(False), 0.0),))


@pytest.mark.parametrize("field, overrides", [
    ("dt", dict(dt=1e12, max_time=1e12)),                     # h = 0.01 by default: 1e14 samples a step
    ("dt", dict(dt=1000.0, max_time=2000.0)),                 # 1e5 samples a step
    ("physics_dt", dict(physics_dt=1e-9)),                   # 5e7 samples a step
    ("physics_dt", dict(dt=0.1, physics_dt=0.1 / 20_000)),
])
def test_a_physics_trace_too_large_for_memory_is_refused(field, overrides):
    import enclosing_env
    from enclosing_env.core.config import MAX_SUBSTEPS
    from enclosing_env.core.sim import BatchSim

    for build in (lambda: EnclosingConfig(**overrides), lambda: enclosing_env.parallel_env(**overrides),
                  lambda: BatchSim(EnclosingConfig().replace(**overrides), 1)):
        with pytest.raises(ValueError, match=rf"{field}=.*<= MAX_SUBSTEPS = {MAX_SUBSTEPS}"):
            build()
    # at the bound: accepted, and a step runs (the trace holds MAX_SUBSTEPS instants)
    cfg = EnclosingConfig(n_agents=2, dt=0.1, physics_dt=0.1 / MAX_SUBSTEPS, max_cycles=1)
    assert cfg.substeps == MAX_SUBSTEPS
    sim = BatchSim(cfg, 1)
    sim.reset(seed=0)
    sim.step(np.zeros((1, 2, 2)))
    # the default physics step stays within the bound up to dt = MAX_SUBSTEPS · 0.01
    assert EnclosingConfig(dt=MAX_SUBSTEPS * 0.01, max_time=MAX_SUBSTEPS * 0.01).substeps == MAX_SUBSTEPS


def test_action_box_is_the_action_scale_or_the_saturation():
    assert action_box(EnclosingConfig(v_max=2.0, omega_max=4.0)) == (2.0, 4.0)
    box = action_box(EnclosingConfig(action_mode="normalized", action_scale=(1.5, 3.0)))
    assert box == (1.5, 3.0) and all(type(x) is float for x in box)
