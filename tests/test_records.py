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
