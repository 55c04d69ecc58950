"""The policy registry: names first, then module:callable; third-party factories; named errors."""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
from controller_checks import real_obs

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.policies import registry
from enclosing_env.policies.registry import (
    BUILTIN_POLICIES,
    available_policies,
    make_policy,
    register_policy,
    required_extras,
    unregister_policy,
)

CFG = EnclosingConfig(obs_extras=("rates", "nearest", "neighbours"))


class _Constant:
    def __init__(self, config, value: float = 0.5) -> None:
        self.value = value

    def act(self, obs):
        return np.full(np.shape(obs)[:-1] + (2,), self.value)


@pytest.fixture
def scratch_name():
    names: list[str] = []
    yield names.append
    for n in names:
        if n in available_policies():
            unregister_policy(n)


def test_builtins_are_registered_and_build() -> None:
    assert set(BUILTIN_POLICIES) <= set(available_policies())
    obs = real_obs(CFG, batch=2)
    for name in BUILTIN_POLICIES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)   # hybrid: the paper's k1
            pol = make_policy(name, CFG, seed=3)
        assert pol.act(obs).shape == obs.shape[:-1] + (2,)
    assert required_extras("hybrid_safe") == ("nearest",)
    assert required_extras("cyclic_pursuit") == ("neighbours",)
    assert required_extras("moving_target") == ("rates",)
    assert required_extras("ceccarelli") == ("neighbours",)
    assert required_extras("hybrid") == () and required_extras("zero") == ()


def test_seed_reaches_random_only() -> None:
    obs = real_obs(CFG, batch=1)
    a = make_policy("random", CFG, seed=5).act(obs)
    np.testing.assert_array_equal(a, make_policy("random", CFG, seed=5).act(obs))
    assert not np.array_equal(a, make_policy("random", CFG, seed=6).act(obs))


def test_third_party_factory(scratch_name) -> None:
    scratch_name("const-half")
    register_policy("const-half", _Constant)
    assert "const-half" in available_policies()
    pol = make_policy("const-half", CFG)
    assert isinstance(pol, _Constant) and pol.act(np.zeros((3, 4))).shape == (3, 2)
    with pytest.raises(ValueError, match="already registered"):
        register_policy("const-half", _Constant)
    register_policy("const-half", lambda config: _Constant(config, 0.25), replace=True)
    assert make_policy("const-half", CFG).value == 0.25
    # a seeded factory gets the seed
    scratch_name("seeded")
    seen = []
    register_policy("seeded", lambda config, seed=None: seen.append(seed) or _Constant(config))
    make_policy("seeded", CFG, seed=11)
    assert seen == [11]


def test_registration_errors_are_named(scratch_name) -> None:
    for bad in ("", "a:b", "1abc", "has space", None, 3):
        with pytest.raises(ValueError, match="name"):
            register_policy(bad, _Constant)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not callable"):
        register_policy("fine_name", 42)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="already registered"):
        register_policy("hybrid", _Constant)
    with pytest.raises(ValueError, match="replace"):
        register_policy("fine_name", _Constant, replace="yes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not registered"):
        unregister_policy("never_registered")
    with pytest.raises(ValueError, match="not registered"):
        required_extras("never_registered")
    scratch_name("no_act")
    register_policy("no_act", lambda config: object())
    with pytest.raises(ValueError, match="no act"):
        make_policy("no_act", CFG)


def test_specs_resolve_names_then_module_callable() -> None:
    assert isinstance(make_policy("enclosing_env.policies.registry:ZeroPolicy", CFG), registry.ZeroPolicy)
    with pytest.raises(ValueError, match="unknown.*cyclic_pursuit"):
        make_policy("nope", CFG)
    with pytest.raises(ValueError, match="cannot import"):
        make_policy("no_such_module_xyz:f", CFG)


def test_missing_extras_error_names_the_group() -> None:
    with pytest.raises(ValueError, match=r"needs the observation group\(s\) \('nearest',\)"):
        make_policy("hybrid_safe", EnclosingConfig())


#: A factory with a keyword bound by mistake (ZeroPolicy takes no ``bogus``): the user's error.
_bad_keyword = functools.partial(registry.ZeroPolicy, bogus=1)


def _refuses_config(config):
    raise ValueError("needs a bigger team")


@pytest.mark.parametrize("factory, why", [("_bad_keyword", r"TypeError: .*bogus"),
                                          ("_refuses_config", "needs a bigger team")])
def test_a_factory_that_fails_is_a_value_error_naming_the_policy_by_name_and_by_path(scratch_name, factory, why):
    scratch_name("failing")
    register_policy("failing", globals()[factory])
    with pytest.raises(ValueError, match=f"policy 'failing'.*{why}") as by_name:
        make_policy("failing", CFG)
    spec = f"{__name__}:{factory}"
    with pytest.raises(ValueError, match=f"policy '{spec}'.*{why}") as by_path:
        make_policy(spec, CFG)
    # the two paths give the same message, but for the spec they name
    assert str(by_name.value).replace("'failing'", "") == str(by_path.value).replace(f"'{spec}'", "")
