"""Random streams under every world model:

* same seed ⇒ bit-identical trajectories (observations, rewards, states, target, failures);
* episode k's trajectory is the same whether it runs in a batch of 1, 3 or 7 (episodes are
  numbered across the batch: a batch of B after ``reset(seed)`` runs episodes 0 … B−1, the next
  reset B … 2B−1);
* purpose independence: changing one model's options does not change the draws of another
  (starts, failures, target headings, actuator bounds, sensor noise);
* the "train", "validation" and "test" splits never share starts or draws for the same seed.
"""

from __future__ import annotations

import numpy as np
import pytest
from _truth import row_policy

import enclosing_env
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim

QUICK_FAIL = (0.1, 0.6)


def _preset(name, **kw):
    over = dict(max_cycles=15)
    if name == "paper":
        over["max_cycles"] = 30
    if name in ("failures", "stall", "realistic"):
        base = EnclosingConfig.preset(name).failures
        over["failures"] = {"mode": base.mode, "count": base.count, "time": QUICK_FAIL}
    over.update(kw)
    return EnclosingConfig.preset(name, **over)


PRESETS = ["default", "paper", "noisy", "dropout", "moving", "actuators", "failures", "stall", "realistic"]


def _episodes(config, B, n_episodes, seed, split="test"):
    """Per episode: the list of byte strings of everything it produced, step by step (closed
    loop: each robot's action is a function of its own observation)."""
    sim = BatchSim(config, B, split=split)
    out = []
    first = True
    while len(out) < n_episodes:
        obs = sim.reset(seed=seed) if first else sim.reset()
        first = False
        rec = [[obs[b].tobytes(), sim.state[b].tobytes(), sim.target_position[b].tobytes(),
                sim.world.fail_mask[b].tobytes(), sim.world.fail_step[b].tobytes()] for b in range(B)]
        for _ in range(config.n_steps):
            res = sim.step(row_policy(obs))
            obs = res.obs
            for b in range(B):
                rec[b] += [obs[b].tobytes(), res.reward[b].tobytes(), sim.state[b].tobytes(),
                           sim.target_position[b].tobytes(), res.alive[b].tobytes(), res.physical_actions[b].tobytes(),
                           res.trace.min_distance[:, b].tobytes(), res.team.spacing_error[b].tobytes()]
        out += rec
    return out[:n_episodes]


@pytest.mark.parametrize("name", PRESETS)
def test_episode_trajectories_do_not_depend_on_the_batch_size(name):
    c = _preset(name)
    runs = {B: _episodes(c, B, 7, seed=17) for B in (1, 3, 7)}
    for k in range(7):
        for B in (3, 7):
            assert runs[B][k] == runs[1][k], f"{name}: episode {k} differs between B=1 and B={B}"
    # and episodes differ from each other (real draws per episode; the paper's start is fixed)
    assert (runs[7][0] != runs[7][1]) == (name != "paper")


@pytest.mark.parametrize("name", PRESETS)
def test_same_seed_same_trajectory_other_seed_other_trajectory(name):
    c = _preset(name)
    a = _episodes(c, 2, 2, seed=5)
    b = _episodes(c, 2, 2, seed=5)
    assert a == b
    if name != "paper":      # the paper's start is fixed; with no model on, nothing is random
        assert _episodes(c, 2, 2, seed=6) != a


def test_world_model_draws_differ_between_seeds_even_with_a_fixed_start():
    # the paper's fixed start with every model on: only the models' draws can differ
    c = EnclosingConfig.preset("paper", max_cycles=20, sensor_noise={"d": 0.01, "dropout": 0.1},
                               actuator_noise={"v": 0.1, "v_max_range": (10.0, 12.0)},
                               target_motion={"kind": "random_walk", "speed": 0.5},
                               failures={"mode": "vanish", "count": 1, "time": (0.05, 0.15)})
    a, b = _episodes(c, 1, 1, seed=1), _episodes(c, 1, 1, seed=2)
    assert a[0][1] == b[0][1]          # same start state
    assert a != b


def _reset_draws(config, seed=3, B=4, split="test"):
    sim = BatchSim(config, B, split=split)
    obs = sim.reset(seed=seed)
    w = sim.world
    return {"start": sim.state.copy(), "fail_mask": w.fail_mask.copy(), "fail_step": w.fail_step.copy(),
            "target_vel": w.target.vel.copy(), "bounds": None if w.bounds is None else w.bounds.copy(), "obs": obs}


def test_sensor_options_do_not_change_other_draws():
    base = _preset("realistic")
    a = _reset_draws(base)
    for noise in ({}, {"d": 0.3}, {"dropout": 0.5, "alpha": 0.2}):
        b = _reset_draws(base.replace(sensor_noise=noise))
        for key in ("start", "fail_mask", "fail_step", "target_vel", "bounds"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{key} changed with sensor_noise={noise}")


def test_other_options_do_not_change_the_starts_or_sensor_draws():
    base = EnclosingConfig(n_agents=5, max_cycles=10, sensor_noise={"d": 0.1, "alpha": 0.1, "psi": 0.1})
    ref = _reset_draws(base)
    for change in (dict(actuator_noise={"v": 0.3, "delay": 2, "v_max_range": (5.0, 12.0)}),
                   dict(failures={"mode": "stall", "count": 2, "time": (0.1, 0.3)}),
                   dict(target_motion={"kind": "constant", "speed": 0.0}),
                   dict(physics_dt=0.001)):
        other = _reset_draws(base.replace(**change))
        np.testing.assert_array_equal(ref["start"], other["start"], err_msg=str(change))
        # the reset observation carries the same sensor noise (nobody has moved yet)
        np.testing.assert_array_equal(ref["obs"], other["obs"], err_msg=str(change))
    # a moving target draws its heading from its own stream: starts unchanged
    moving = _reset_draws(base.replace(target_motion={"kind": "constant", "speed": 0.5}))
    np.testing.assert_array_equal(ref["start"], moving["start"])


def test_failure_draws_do_not_depend_on_other_models():
    f = {"mode": "vanish", "count": 2, "time": (0.1, 0.5)}
    a = _reset_draws(EnclosingConfig(n_agents=5, max_cycles=20, failures=f), B=8)
    b = _reset_draws(EnclosingConfig(n_agents=5, max_cycles=20, failures=f, sensor_noise={"d": 0.2},
                                     target_motion={"kind": "random_walk", "speed": 1.0},
                                     actuator_noise={"omega_max_range": (10.0, 20.0)}), B=8)
    np.testing.assert_array_equal(a["fail_mask"], b["fail_mask"])
    np.testing.assert_array_equal(a["fail_step"], b["fail_step"])


def test_actuator_noise_draws_do_not_depend_on_sensor_options():
    # open loop: the applied actions are the commands times the actuator draws only
    base = EnclosingConfig(n_agents=4, max_cycles=10, actuator_noise={"v": 0.2, "omega": 0.2})
    applied = []
    for noise in ({}, {"d": 0.5, "dropout": 0.4}):
        sim = BatchSim(base.replace(sensor_noise=noise), 3)
        sim.reset(seed=2)
        applied.append([sim.step(np.full((3, 4, 2), 1.0)).physical_actions for _ in range(10)])
    np.testing.assert_array_equal(applied[0], applied[1])


@pytest.mark.parametrize("name", ["default", "realistic"])
def test_splits_never_share_starts_or_draws(name):
    c = _preset(name)
    draws = {s: _reset_draws(c, seed=3, split=s) for s in ("test", "train", "validation")}
    for s1, s2 in (("test", "train"), ("test", "validation"), ("train", "validation")):
        assert not np.array_equal(draws[s1]["start"], draws[s2]["start"]), (s1, s2)
        assert not np.array_equal(draws[s1]["obs"], draws[s2]["obs"]), (s1, s2)
        if name == "realistic":
            assert not np.array_equal(draws[s1]["fail_step"], draws[s2]["fail_step"]), (s1, s2)
            assert not np.array_equal(draws[s1]["bounds"], draws[s2]["bounds"]), (s1, s2)
    # no start of one split is any start of another (over 50 episodes each)
    starts = {s: _reset_draws(c, seed=3, B=50, split=s)["start"].reshape(-1, 3)[:, :2] for s in draws}
    for s1 in starts:
        for s2 in starts:
            if s1 < s2:
                common = {tuple(p) for p in starts[s1]} & {tuple(p) for p in starts[s2]}
                assert not common


def test_the_test_split_is_the_bare_seed_of_the_parallel_env():
    c = _preset("realistic")
    env = enclosing_env.parallel_env(config=c)
    env.reset(seed=11)
    np.testing.assert_array_equal(env.state(), _reset_draws(c, seed=11, B=1)["start"][0])


def test_training_vecenv_draws_from_the_train_split():
    from enclosing_env.vector import EnclosingVecEnv

    c = _preset("noisy")
    venv = EnclosingVecEnv(config=c, batch_size=3, seed=11)
    venv.reset()
    test = _reset_draws(c, seed=11, B=3, split="test")["start"]
    train = _reset_draws(c, seed=11, B=3, split="train")["start"]
    np.testing.assert_array_equal(venv.sim.state, train)
    assert not np.array_equal(venv.sim.state, test)


def test_unseeded_resets_continue_the_seeded_sequence():
    c = _preset("realistic")
    one = BatchSim(c, 2)
    one.reset(seed=4)
    one.reset()
    two = BatchSim(c, 4)
    two.reset(seed=4)
    np.testing.assert_array_equal(one.state, two.state[2:])
    np.testing.assert_array_equal(one.world.fail_step, two.world.fail_step[2:])
    np.testing.assert_array_equal(one.world.bounds, two.world.bounds[2:])


@pytest.mark.parametrize("name", ["realistic", "stall", "moving"])
def test_large_batches_take_no_other_numerical_path(name):
    # B·n > 256 switches some kernels to their large-array variants: an episode must still give
    # the same bits as when it runs alone (episodes addressed directly through the pure core)
    from enclosing_env.core import step as core_step
    from enclosing_env.core.streams import root_entropy

    c = _preset(name, obs_extras=("rates", "age", "nearest", "neighbours"), max_cycles=12)  # QUICK_FAIL ends at 0.6 s
    root = root_entropy(23)
    big_state, big = core_step.reset(c, root, np.arange(80))
    picks = (0, 41, 79)
    alone = {k: core_step.reset(c, root, np.array([k])) for k in picks}
    for k in picks:
        assert big.obs[k].tobytes() == alone[k][1].obs[0].tobytes()
    obs_big = big.obs
    obs_alone = {k: alone[k][1].obs for k in picks}
    states = {k: alone[k][0] for k in picks}
    for _ in range(c.n_steps):
        big_state, rb = core_step.step(c, big_state, row_policy(obs_big))
        obs_big = rb.obs
        for k in picks:
            states[k], r = core_step.step(c, states[k], row_policy(obs_alone[k]))
            obs_alone[k] = r.obs
            assert rb.obs[k].tobytes() == r.obs[0].tobytes(), (name, k)
            assert rb.reward[k].tobytes() == r.reward[0].tobytes()
            assert big_state.robots[k].tobytes() == states[k].robots[0].tobytes()
            assert rb.trace.min_distance[:, k].tobytes() == r.trace.min_distance[:, 0].tobytes()
            assert rb.team.spacing_error[k] == r.team.spacing_error[0]


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("obs_mode", ["raw", "rl_nn"])
def test_observations_stay_in_the_observation_space(name, obs_mode):
    c = _preset(name, obs_mode=obs_mode, obs_extras=("rates", "age", "nearest", "neighbours"))
    env = enclosing_env.parallel_env(config=c)
    obs, _ = env.reset(seed=1)
    space = env.observation_space("robot_0")
    for _ in range(c.n_steps):
        for ag, o in obs.items():
            assert o.dtype == np.float32 and space.contains(o), (name, ag, o[~((o >= space.low) & (o <= space.high))])
        obs, *_ = env.step({ag: row_policy(obs[ag]) for ag in env.agents})


def test_observation_extras_do_not_change_the_sensor_draws():
    base = EnclosingConfig(n_agents=5, max_cycles=10, sensor_noise={"d": 0.1, "alpha": 0.1, "psi": 0.1,
                                                                    "dropout": 0.3})
    rows = []
    for extras in ((), ("nearest", "neighbours", "rates", "age")):
        sim = BatchSim(base.replace(obs_extras=extras), 3)
        obs = [sim.reset(seed=2)[..., :10]]
        obs += [sim.step(np.full((3, 5, 2), 0.5)).obs[..., :10] for _ in range(10)]
        rows.append(np.stack(obs))
    np.testing.assert_array_equal(rows[0], rows[1])
