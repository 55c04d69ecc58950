import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test

import enclosing_env
from enclosing_env.core.config import EnclosingConfig, RewardWeights
from enclosing_env.core.reward import REWARD_COMPONENTS


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


def test_pettingzoo_parallel_api():
    parallel_api_test(enclosing_env.parallel_env(max_time=10.0), num_cycles=300)


def test_pettingzoo_aec_api():
    api_test(enclosing_env.env(max_time=10.0), num_cycles=300)


def test_pettingzoo_max_cycles():
    max_cycles_test(enclosing_env)


def test_registry_and_metadata():
    e = pettingzoo.make("parallel", enclosing_env.ENV_ID, n_agents=3)
    assert isinstance(e, enclosing_env.EnclosingParallelEnv) and e.config.n_agents == 3
    a = pettingzoo.make("aec", enclosing_env.ENV_ID)
    a.reset(seed=0)
    assert a.agents[0] == "robot_0"
    md = enclosing_env.EnclosingParallelEnv.metadata
    assert {"name", "render_modes", "is_parallelizable", "render_fps"} <= set(md)
    assert isinstance(md["render_modes"], list)
    assert md["name"] == enclosing_env.ENV_ID == "enclosing/TargetEnclosing-v1"  # one name everywhere
    assert isinstance(enclosing_env.raw_env(), enclosing_env.EnclosingParallelEnv)


def test_spaces_are_the_same_object():
    e = enclosing_env.parallel_env()
    assert e.observation_space("robot_1") is e.observation_space("robot_1")
    assert e.action_space("robot_1") is e.action_space("robot_1")
    assert e.possible_agents == [f"robot_{i}" for i in range(5)]


def _rollout(seed, steps=200, **kw):
    e = enclosing_env.parallel_env(**kw)
    obs, _ = e.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        acts = {a: rng.uniform(-3, 3, 2) for a in e.agents}
        obs, rew, term, trunc, info = e.step(acts)
        out.append((np.stack(list(obs.values())), np.array(list(rew.values())), info, e.state()))
    return out


def test_determinism_over_200_steps():
    a, b, c = _rollout(4), _rollout(4), _rollout(5)
    for (oa, ra, ia, sa), (ob, rb, ib, sb) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(sa, sb)
        assert ia == ib
    assert not np.array_equal(a[-1][3], c[-1][3])


def test_episode_ends_by_truncation_only():
    e = enclosing_env.parallel_env(max_cycles=3)
    e.reset(seed=0)
    for k in range(3):
        _, _, term, trunc, _ = e.step({a: np.zeros(2) for a in e.agents})
        assert not any(term.values())
        assert all(trunc.values()) == (k == 2)
    assert e.agents == []
    with pytest.raises(ValueError, match="reset"):
        e.step({"robot_0": np.zeros(2)})


def test_bad_actions_name_the_robot_and_do_not_step():
    e = enclosing_env.parallel_env()
    e.reset(seed=0)
    s0 = e.state()
    good = {a: np.zeros(2) for a in e.agents}
    cases = [
        ({**good, "robot_2": np.array([np.nan, 0.0])}, "robot_2"),
        ({**good, "robot_4": np.array([0.0, np.inf])}, "robot_4"),
        ({**good, "robot_1": np.zeros(3)}, "robot_1"),
        ({**good, "robot_3": np.array([True, False])}, "robot_3"),
        ({**good, "robot_0": "ab"}, "robot_0"),
        ({**good, "robot_1": [True, 1.0]}, "robot_1 contains a boolean"),
        ({**good, "robot_2": (0.5, np.bool_(True))}, "robot_2 contains a boolean"),
        ({k: v for k, v in good.items() if k != "robot_3"}, "robot_3"),
        ({**good, "robot_9": np.zeros(2)}, "robot_9"),
    ]
    for acts, name in cases:
        with pytest.raises(ValueError, match=name):
            e.step(acts)
        np.testing.assert_array_equal(e.state(), s0)
        assert e.sim.steps == 0


def test_aec_refuses_a_bad_action_at_once_and_carries_on():
    e = enclosing_env.env(n_agents=3)
    e.reset(seed=0)
    e.step(np.zeros(2))  # robot_0
    with pytest.raises(ValueError, match="robot_1 is not finite"):
        e.step(np.array([np.nan, 0.0]))
    assert e.agent_selection == "robot_1" and e.unwrapped.sim.steps == 0  # nothing stored, nothing stepped
    e.step(np.zeros(2))  # robot_1 again, now valid
    e.step(np.zeros(2))  # robot_2: the team steps
    assert e.unwrapped.sim.steps == 1 and e.agent_selection == "robot_0"
    for _ in range(3):  # and keeps stepping
        e.step(np.zeros(2))
    assert e.unwrapped.sim.steps == 2


def test_unknown_reset_options_warn_in_every_adapter():
    from enclosing_env.vector import EnclosingVecEnv

    msg = r"ignoring unknown reset option\(s\) \['nope'\]"
    with pytest.warns(UserWarning, match=msg):
        enclosing_env.parallel_env(n_agents=2).reset(seed=0, options={"nope": 1})
    v = EnclosingVecEnv({"n_agents": 2}, batch_size=1)
    v.set_options({"nope": 1})
    with pytest.warns(UserWarning, match=msg):
        v.reset()


def test_lists_and_ints_accepted_and_clipping_counted():
    e = enclosing_env.parallel_env()
    e.reset(seed=0)
    acts = {a: [1, 0] for a in e.agents}
    acts["robot_1"] = np.array([20.0, -70.0])
    _, _, _, _, info = e.step(acts)
    assert info["robot_1"]["action_clipped"] and info["robot_1"]["clip_count"] == 1
    assert not info["robot_0"]["action_clipped"]


def test_reset_with_initial_state_and_state():
    e = enclosing_env.parallel_env(n_agents=2)
    init = np.array([[3.0, 0.0, -np.pi / 2], [-3.0, 0.0, np.pi / 2]])
    obs, info = e.reset(options={"initial_state": init})
    np.testing.assert_array_equal(e.state(), init)
    assert e.state_space.contains(e.state())
    assert info["robot_0"]["y_e"] == 0.0 and abs(info["robot_0"]["theta_e"]) < 1e-15
    assert info["robot_0"]["team"]["spacing_error"] == pytest.approx(0.0, abs=1e-12)
    for bad in (np.zeros((3, 3)), [[0, 0, np.nan], [1, 1, 1]], "x"):
        with pytest.raises(ValueError, match="initial_state"):
            e.reset(options={"initial_state": bad})


def test_infos_have_documented_keys():
    e = enclosing_env.parallel_env()
    _, info = e.reset(seed=1)
    keys = {"y_e", "theta_e", "psi_minus", "psi_plus", "in_range", "has_neighbour",
            "reward_components", "action_clipped", "clip_count", "team"}
    assert keys <= set(info["robot_0"])
    _, rew, _, _, info = e.step({a: np.zeros(2) for a in e.agents})
    comps = info["robot_0"]["reward_components"]
    assert set(comps) == set(REWARD_COMPONENTS)
    w = e.config.reward_weights
    total = (w.orbit * comps["orbit"] + w.heading * comps["heading"] + w.spacing * comps["spacing"]
             + w.progress * comps["progress"])
    assert rew["robot_0"] == pytest.approx(total)  # default weights: the four documented terms
    team_keys = {"spacing_error", "y_error", "theta_error", "formation_holds", "min_distance"}
    assert team_keys <= set(info["robot_0"]["team"])


def test_step_outputs_are_plain_values_matching_the_step_result():
    """The packed dicts (fast paths of the adapter) hold plain Python values equal to the core's
    arrays, robot by robot; a huge finite action (its sum overflows) still takes the exact path."""
    e = enclosing_env.parallel_env()
    e.reset(seed=3)
    acts = {a: np.array([1e308, 1e308]) for a in e.agents}  # finite; their sum is inf
    obs, rew, term, trunc, info = e.step(acts)
    res = e._last
    for i, a in enumerate(e.possible_agents):
        assert np.array_equal(obs[a], res.obs[0, i]) and rew[a] == res.reward[0, i]
        assert type(rew[a]) is float and term[a] is False and trunc[a] is False
        comps = info[a]["reward_components"]
        assert type(comps) is dict and comps == {k: v[0, i] for k, v in res.components.items()}
        assert all(type(v) is float for v in comps.values())
        assert info[a]["action_clipped"] is True and info[a]["clip_count"] == 1
        assert type(info[a]) is dict and info[a]["team"] is info["robot_0"]["team"]


def test_formation_reward_is_maximal_on_the_orbit():
    n, R = 4, 3.0
    phi = np.arange(n) * 2 * np.pi / n
    init = np.stack([R * np.cos(phi), R * np.sin(phi), phi - np.pi / 2], axis=1)
    e = enclosing_env.parallel_env(n_agents=n)
    e.reset(options={"initial_state": init})
    v = 1.0
    _, rew, _, _, info = e.step({a: np.array([v, -v / R]) for a in e.agents})  # follow the orbit
    assert all(r == pytest.approx(0.0, abs=1e-9) for r in rew.values())
    assert info["robot_0"]["team"]["formation_holds_fine"]


def test_config_kwargs_and_preset():
    e = enclosing_env.parallel_env(preset="paper")
    assert e.config == EnclosingConfig.preset("paper")
    e.reset()
    np.testing.assert_allclose(e.state(), np.array(e.config.initial_state))
    with pytest.raises(ValueError, match="n_agents"):
        enclosing_env.parallel_env(preset="paper", n_agents=3)
    with pytest.raises(ValueError, match="render_mode"):
        enclosing_env.parallel_env(render_mode="ansi")


def test_rl_options_reward_and_observation():
    e = enclosing_env.parallel_env(obs_mode="rl", reward_weights=RewardWeights.rl(), action_mode="normalized",
                                   action_scale=(3.0, 5.0), n_agents=2)
    init = np.array([[3.0, 0.0, -np.pi / 2], [-3.0, 0.0, np.pi / 2]])
    obs, _ = e.reset(options={"initial_state": init})
    lay = e.sim.layout
    o = obs["robot_0"]
    assert o[lay["y_e_norm"]] == 0 and o[lay["cos_theta_e"]] == pytest.approx(1.0) and o[lay["dpsi_norm"]] == 0
    assert e.observation_space("robot_0").contains(o)
    # normalised 0.5 → 1.5 m/s with action_scale (3, 5); ω = −v/R follows the orbit: only the
    # speed floor (speed_ref = 1.5 m/s) is exactly met, so every shaping term is 0.
    _, rew, _, _, info = e.step({a: np.array([0.5, -0.1]) for a in e.agents})
    assert all(r == pytest.approx(0.0, abs=1e-9) for r in rew.values())
    assert info["robot_0"]["reward_components"]["exit"] == 0.0
    with pytest.raises(ValueError, match="action_scale"):
        enclosing_env.parallel_env(action_scale=(13.0, 5.0))


def test_exit_penalty_on_leaving_D0():
    e = enclosing_env.parallel_env(n_agents=1, reward_weights=RewardWeights.rl())
    e.reset(options={"initial_state": np.array([[5.99, 0.0, 0.0]])})
    _, rew, _, _, info = e.step({"robot_0": np.array([1.0, 0.0])})
    assert info["robot_0"]["reward_components"]["exit"] == -1.0
    _, rew, _, _, info = e.step({"robot_0": np.array([1.0, 0.0])})
    assert info["robot_0"]["reward_components"]["exit"] == 0.0


def test_proximity_and_z0_penalties():
    e = enclosing_env.parallel_env(n_agents=3, obs_mode="rl_nn", reward_weights=RewardWeights.rl_safe())
    init = np.array([[3.0, 0.0, 0.0], [3.0, 0.1, 0.0], [0.1, 0.0, 0.0]])  # a close pair; one robot in Z0
    e.reset(options={"initial_state": init})
    _, _, _, _, info = e.step({a: np.zeros(2) for a in e.agents})
    prox = [info[a]["reward_components"]["proximity"] for a in e.agents]
    assert prox[0] == pytest.approx(-(0.3 - 0.1) / 0.25) and prox[1] == prox[0] and prox[2] == 0.0
    assert [info[a]["reward_components"]["z0"] for a in e.agents] == [0.0, 0.0, -1.0]
    plain = enclosing_env.parallel_env(n_agents=3)  # default: no nearest-robot work, term 0
    plain.reset(options={"initial_state": init})
    _, _, _, _, info = plain.step({a: np.zeros(2) for a in plain.agents})
    assert plain.sim.measurements.nearest is None and info["robot_0"]["reward_components"]["proximity"] == 0.0


def test_aec_stores_a_copy_of_each_checked_action():
    e = enclosing_env.env(n_agents=3)
    e.reset(seed=0)
    buf = np.zeros(2)  # a policy reusing its output buffer
    e.step(buf)
    buf[0] = np.nan  # after robot_0 acted: its stored action must not change
    e.step(np.zeros(2))
    e.step(np.zeros(2))  # robot_2: the team steps with robot_0's action as given
    assert e.unwrapped.sim.steps == 1
    for _ in range(3):  # and goes on
        e.step(np.zeros(2))
    assert e.unwrapped.sim.steps == 2


def test_aec_refuses_an_action_for_a_done_robot_and_changes_nothing():
    e = enclosing_env.env(n_agents=3, max_time=3.0, failures={"mode": "vanish", "count": 1, "time": 0.5,
                                                              "robots": (1,)})
    e.reset(seed=0)
    while not e.terminations[e.agent_selection]:
        e.step(np.zeros(2))
    dead, steps = e.agent_selection, e.unwrapped.sim.steps
    with pytest.raises(ValueError, match=f"{dead} is done .* takes None"):
        e.step(np.zeros(2))
    assert e.agent_selection == dead and e.unwrapped.sim.steps == steps
    e.step(None)  # PettingZoo's dead step still works
    assert e.agent_selection != dead and dead not in e.agents
    for _ in range(2 * len(e.agents)):
        e.step(np.zeros(2))
    assert e.unwrapped.sim.steps == steps + 2
