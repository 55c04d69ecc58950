"""The onboard parameter records: each field defined once, with its provenance, and the names
that committed config.json and results files store."""

import dataclasses
import inspect

import numpy as np
import pytest

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.policies.onboard import FILTER_DEFAULTS, EstimatorParams, SafetyFilter, SafetyFilterParams
from enclosing_env.policies.onboard import params as params_module

CFG = EnclosingConfig(dt=0.1, obs_mode="rl", action_scale=(3.0, 5.0),
                      actuator_noise={"delay": 2, "v": 0.05, "omega": 0.07})
#: The names and order of ``SafetyFilter.params()`` as model config.json and results files store them.
STORED = ["d_min", "z0_margin", "d0_margin", "turn", "samples", "w_cost", "remember", "still_tol", "neighbours",
          "gamma", "d_hard", "retreat", "reciprocal", "delay", "sigma_v", "sigma_omega", "noise_k"]


class Still:
    def act(self, obs):
        return np.zeros(obs.shape[:-1] + (2,))


@pytest.mark.parametrize("record", [EstimatorParams, SafetyFilterParams])
def test_every_field_has_one_line_saying_what_it_is_and_how_it_was_chosen(record):
    lines = inspect.getsource(params_module).splitlines()
    for f in dataclasses.fields(record):
        i = next(k for k, line in enumerate(lines) if line.strip().startswith(f"{f.name}:"))
        comment = lines[i - 1].strip()
        assert comment.startswith("#: ") and len(comment) > 30, f.name
        assert "README's log" not in comment


def test_the_filter_params_are_the_stored_names_with_the_robots_own_actuator():
    flt = SafetyFilter(Still(), CFG, d_min=0.4)
    p = flt.params()
    assert list(p) == STORED
    assert p["d_min"] == 0.4 and (p["delay"], p["sigma_v"], p["sigma_omega"]) == (2, 0.05, 0.07)
    assert {k: v for k, v in p.items() if k in FILTER_DEFAULTS and k != "d_min"} == \
        {k: v for k, v in FILTER_DEFAULTS.items() if k != "d_min"}
    # the stored dict rebuilds the same filter, as load_controller does from config.json
    assert SafetyFilter(Still(), CFG, **p).params() == p
    assert flt.d_min == 0.4 and flt.delay == 2  # the parameters by name, as before the record


def test_a_record_or_keywords_give_the_same_filter_not_both():
    rec = SafetyFilterParams(d_min=0.3, gamma=0.2, delay=0)
    by_keywords = SafetyFilter(Still(), CFG, d_min=0.3, gamma=0.2, delay=0)
    assert SafetyFilter(Still(), CFG, rec).params() == by_keywords.params()
    with pytest.raises(ValueError, match="either"):
        SafetyFilter(Still(), CFG, rec, d_min=0.3)
    with pytest.raises(TypeError, match="bogus"):  # as before: load_controller reports it as invalid
        SafetyFilter(Still(), CFG, bogus=1.0)


@pytest.mark.parametrize("field, value", [("d_min", -0.1), ("turn", 1.5), ("gamma", -1.0), ("samples", 0),
                                          ("samples", 2.5), ("delay", -1), ("delay", True), ("sigma_v", -0.1),
                                          ("noise_k", float("nan"))])
def test_a_bad_filter_parameter_is_named(field, value):
    with pytest.raises(ValueError, match=f"{field}="):
        SafetyFilterParams(**{field: value})


def test_estimator_params_of_a_dict_or_a_record():
    assert EstimatorParams.of({"lead": 0.1}) == EstimatorParams(lead=0.1)
    assert SafetyFilterParams.of({"d_min": 0.2}).d_min == 0.2
    with pytest.raises(ValueError, match="safety filter parameters"):
        SafetyFilterParams.of([1])


@pytest.mark.parametrize("record", [EstimatorParams, SafetyFilterParams])
def test_every_real_field_is_checked_and_stored_as_a_float(record):
    reals = [f.name for f in dataclasses.fields(record) if f.type in ("float", "float | None")]
    assert len(reals) > 10
    for name in reals:
        with pytest.raises(ValueError, match=rf"^{name}=nan is invalid: must be finite$"):
            record(**{name: float("nan")})
    p = record(**{name: np.float32(getattr(record(), name) or 0.5) for name in reals})
    assert all(type(getattr(p, name)) is float for name in reals)


@pytest.mark.parametrize("fields, message", [
    ({"accel": 0.5, "accel_max": 0.1}, "accel_max=0.1 is invalid: must be >= 0.5"),
    ({"psi_gain": 0.2, "psi_gain_min": 0.3}, "psi_gain_min=0.3 is invalid: must be <= 0.2"),
    ({"speedup_v0": 0.2, "speedup_v1": 0.2}, "speedup_v1=0.2 is invalid: must be > 0.2"),
])
def test_a_bound_set_by_another_field_is_that_fields_value(fields, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        EstimatorParams(**fields)


def test_a_none_actuator_field_stays_none_until_resolved():
    p = SafetyFilterParams(sigma_v=None, sigma_omega=0.2)
    assert p.sigma_v is None and p.sigma_omega == 0.2
