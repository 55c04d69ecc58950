"""core.records.fast_record: ``cls.of(*values)`` is the object ``cls(*values)`` would be."""

from __future__ import annotations

import dataclasses
import pickle
from dataclasses import dataclass

import numpy as np
import pytest

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.records import fast_record
from enclosing_env.core.sensing import Measurements, Separation
from enclosing_env.core.sim import BatchSim


@fast_record
@dataclass(frozen=True)
class _Pair:
    a: int
    b: object = None


def test_of_builds_what_init_builds():
    x, y = _Pair.of(1, "z"), _Pair(1, "z")
    assert x == y and repr(x) == repr(y) and hash(x) == hash(y)
    assert pickle.loads(pickle.dumps(x)) == y
    assert dataclasses.replace(x, a=2) == _Pair(2, "z")
    with pytest.raises(dataclasses.FrozenInstanceError):
        x.a = 3  # type: ignore[misc]


def test_of_needs_every_field_and_refuses_validating_records():
    with pytest.raises(TypeError, match="takes 2 values"):
        _Pair.of(1)

    @dataclass(frozen=True)
    class Checked:
        a: int

        def __post_init__(self) -> None:
            if self.a < 0:
                raise ValueError

    with pytest.raises(TypeError, match="__post_init__"):
        fast_record(Checked)


def test_the_step_builds_the_same_records():
    sim = BatchSim(EnclosingConfig(), 2)
    sim.reset(seed=1)
    res = sim.step(np.ones((2, 5, 2)))
    m = res.measurements
    fields = {f.name: getattr(m, f.name) for f in dataclasses.fields(Measurements)}
    rebuilt = Measurements(**fields)
    assert rebuilt.__dict__.keys() == m.__dict__.keys()
    assert isinstance(m.sep, Separation) and set(m.sep.__dict__) == {f.name for f in dataclasses.fields(Separation)}


def test_a_lazy_step_result_is_the_built_one():
    """The fused step builds its records on first read (``StepResult.lazy``): every field reads
    as the staged step's, defaulted fields included, and copies, pickles and ``replace`` see them."""
    import copy

    from enclosing_env.core import step as core_step
    from enclosing_env.core.state import StepResult

    sim = BatchSim(EnclosingConfig(), 2)
    sim.reset(seed=3)
    a = np.random.default_rng(4).uniform(-1.5, 1.5, (2, 5, 2)) * [sim.config.v_max, sim.config.omega_max]
    world = sim.world
    res = sim.step(a)
    assert "measurements" not in res.__dict__  # not built yet: the fused step ran
    assert res.goal is res.measurements is res.observed and res.goal is sim.goal  # defaulted fields too
    assert "trace" not in res.__dict__ and "team" not in res.__dict__  # each record on its own first read
    _, staged = core_step.staged_step(sim.config, world, a, sim.plan)
    for f in dataclasses.fields(StepResult):
        x, y = getattr(res, f.name), getattr(staged, f.name)
        assert type(x) is type(y), f.name
    np.testing.assert_allclose(res.measurements.d, staged.measurements.d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.trace.min_distance, staged.trace.min_distance, rtol=0, atol=1e-12)
    assert sim.team.min_distance.tolist() == res.team.min_distance.tolist()
    fresh = sim.step(a)
    for other in (pickle.loads(pickle.dumps(fresh)), copy.copy(fresh), dataclasses.replace(fresh, reward=fresh.reward)):
        for f in dataclasses.fields(StepResult):
            x, y = getattr(other, f.name), getattr(fresh, f.name)
            assert type(x) is type(y) or f.name == "components", f.name  # Components pickles as a dict
        assert {c: v.tolist() for c, v in other.components.items()} == \
            {c: v.tolist() for c, v in fresh.components.items()}
        np.testing.assert_array_equal(other.team.spacing_error, fresh.team.spacing_error)
        np.testing.assert_array_equal(other.measurements.sep.psi_minus, fresh.measurements.sep.psi_minus)
    with pytest.raises(AttributeError, match="no attribute 'bogus'"):
        fresh.bogus  # noqa: B018


def test_a_step_never_writes_into_what_an_earlier_step_returned():
    """The fused step's outputs are fresh arrays each step (packed, not reused): a result kept
    by the caller stays as it was."""
    sim = BatchSim(EnclosingConfig(), 1)
    sim.reset(seed=0)
    first = sim.step(np.full((1, 5, 2), 0.5))
    kept = {"obs": first.obs.copy(), "reward": first.reward.copy(), "robots": sim.state.copy()}
    state = sim.world
    m = first.measurements
    d = m.d.copy()
    sim.step(np.full((1, 5, 2), -0.5))
    np.testing.assert_array_equal(first.obs, kept["obs"])
    np.testing.assert_array_equal(first.reward, kept["reward"])
    np.testing.assert_array_equal(state.robots, kept["robots"])
    np.testing.assert_array_equal(m.d, d)
