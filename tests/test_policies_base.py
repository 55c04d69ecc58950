import numpy as np
import pytest

import enclosing_env
from enclosing_env.policies import Policy, actions_to_array, as_action_dict, obs_dict_to_array, policy_action_dict
from enclosing_env.policies.hybrid import HybridPolicy


def test_dict_helpers_round_trip():
    env = enclosing_env.parallel_env(n_agents=3)
    obs, _ = env.reset(seed=0)
    arr = obs_dict_to_array(obs, env.agents)
    assert arr.shape == (3, env.sim.layout.dim)
    np.testing.assert_array_equal(arr[1], obs["robot_1"])
    acts = np.arange(6.0).reshape(3, 2)
    d = as_action_dict(acts, env.agents)
    np.testing.assert_array_equal(actions_to_array(d, env.agents), acts)
    with pytest.raises(ValueError, match="shape"):
        as_action_dict(np.zeros((2, 2)), env.agents)


def test_policy_drives_the_pettingzoo_env():
    env = enclosing_env.parallel_env(n_agents=4, max_time=2.0)
    pol = HybridPolicy(env.config)
    assert isinstance(pol, Policy)
    obs, _ = env.reset(seed=1)
    while env.agents:
        acts = policy_action_dict(pol, obs, env.agents)
        np.testing.assert_array_equal(np.stack(list(acts.values())), pol.act(obs_dict_to_array(obs, env.agents)))
        obs, *_ = env.step(acts)


def test_policies_refuse_what_is_not_an_observation_or_a_config() -> None:
    import warnings

    from enclosing_env.core.config import EnclosingConfig
    from enclosing_env.policies import HybridPolicy
    from enclosing_env.policies.registry import RandomPolicy, ZeroPolicy, make_policy

    cfg = EnclosingConfig(n_agents=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policies = [HybridPolicy(cfg), RandomPolicy(cfg, seed=0), ZeroPolicy(cfg)]
    for pol in policies:
        for bad, why in (("abc", "dtype <U3"), (np.zeros(10) + 1j, "dtype complex"), (np.zeros(10, bool), "dtype bool"),
                         (np.zeros((2, 3)), r"shape \(2, 3\)"), ([[0.0] * 9, [0.0] * 10], "cannot be read")):
            with pytest.raises(ValueError, match=f"observation.*{why}"):
                pol.act(bad)
        assert pol.act(np.zeros((3, 2, 10), np.float32)).shape == (3, 2, 2)
    for make in (HybridPolicy, RandomPolicy, ZeroPolicy, lambda c: make_policy("zero", c)):
        with pytest.raises(ValueError, match="config='x' is invalid"):
            make("x")
    with pytest.raises(ValueError, match="seed='a' is invalid"):
        RandomPolicy(cfg, seed="a")
    with pytest.raises(ValueError, match="gains=.* is invalid"):
        HybridPolicy(cfg, gains={"k1": 0.3})


class _Anything:
    """An inner controller that takes whatever it is given: the wrapper must check on its own."""

    def act(self, obs):
        return np.zeros(np.shape(obs)[:-1] + (2,))


def _not_real(obs: np.ndarray) -> list[tuple[np.ndarray, str]]:
    """The observation, well shaped, as strings, complex numbers and booleans."""
    return [(obs.astype(str), "dtype <U"), (obs.astype(np.complex64), "dtype complex64"),
            (obs > 0.5, "dtype bool")]


def _registered() -> list[str]:
    from enclosing_env.policies.registry import available_policies

    return list(available_policies())


@pytest.mark.parametrize("name", _registered())
def test_every_registered_policy_refuses_observations_that_are_not_real_numbers(name) -> None:
    import warnings

    from controller_checks import real_obs

    from enclosing_env.core.config import EnclosingConfig
    from enclosing_env.policies.registry import make_policy, with_required_extras

    cfg = with_required_extras(EnclosingConfig(n_agents=3), name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # hybrid: the paper's k1
        pol = make_policy(name, cfg, seed=0)
    obs = real_obs(cfg, batch=2)
    assert pol.act(obs).shape == (2, 3, 2)
    for bad, dtype in _not_real(obs):
        with pytest.raises(ValueError, match=f"observation.*{dtype}"):
            pol.act(bad)


@pytest.mark.parametrize("wrapper", ["Estimator", "SafetyFilter"])
def test_the_estimator_and_the_safety_filter_refuse_observations_that_are_not_real_numbers(wrapper) -> None:
    from controller_checks import real_obs

    from enclosing_env.core.config import EnclosingConfig
    from enclosing_env.policies.onboard import Estimator, SafetyFilter

    cfg = EnclosingConfig(n_agents=3, dt=0.1, obs_mode="rl", obs_extras=("rates", "age"))
    ctrl = Estimator(_Anything(), cfg) if wrapper == "Estimator" else SafetyFilter(_Anything(), cfg)
    obs = real_obs(ctrl.config, batch=2)
    assert ctrl.act(obs).shape == (2, 3, 2)
    for bad, dtype in _not_real(obs):
        with pytest.raises(ValueError, match=f"observation.*{dtype}"):
            ctrl.act(bad)
