"""The simulator's state as one frozen record, and what an instant or a step produces.

``SimState`` holds everything the next step depends on, so that ``core.step.step`` is a pure
function ``(config, state, actions) -> (state, StepResult)``: the robots, the target, who is
alive, the step counter, the episode keys of the random streams (and the current block of each
stream's draws), the buffers of the world models (actuator delay, dropout hold, the last
readings behind the measured rates), the saturation counts and the episode counter. Arrays are
never modified in place once in a record.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .metrics import TeamMetrics
from .models.target import TargetState
from .records import fast_record
from .sensing import Measurements
from .streams import Root


@dataclass(frozen=True)
class SimState:
    """State of B environments (arrays (B, n, …) unless noted).

    Attributes:
        robots: (B, n, 3) poses (x, y, θ).
        target: position, velocity, heading/phase and circle centre of each environment's target.
        alive: robots still in the team (neither vanished nor stalled).
        present: robots that physically exist (not vanished): obstacles, counted in distances.
        fail_mask: robots that fail during the episode (drawn at reset); fail_step (B,): the
            physics-step index of the failure (−1: none).
        steps: control steps since the reset (all B environments step together).
        root, episodes: the random streams' keys (``core.streams``): root entropy, and (B,)
            episode indices.
        bounds: (B, n, 2) per-robot (v̄_i, ω̄_i), or None (the config's bounds).
        queue: (B, m, n, 2) commands waiting out the actuation delay, or None.
        last_obs, age: the previous observation and the steps since each robot's last fresh
            reading (dropout), or None.
        last_reading: (B, n, 3) the last fresh (d̃_i0, α̃_i0, target sensed) (rates), or None.
        last_d: (B, n) true distances to the target at the last instant (the progress reward).
        blocks: purpose → (block index, draws) of the current block of per-step random draws.
        clip_count: (B, n) actions saturated since the reset (``StepResult.clipped`` summed).
        next_episode: the episode index after the last of ``episodes``: where a reset without
            explicit episodes continues the sequence.
    """

    robots: np.ndarray
    target: TargetState
    alive: np.ndarray
    present: np.ndarray
    fail_mask: np.ndarray
    fail_step: np.ndarray
    steps: int
    root: Root
    episodes: np.ndarray
    last_d: np.ndarray
    bounds: np.ndarray | None = None
    queue: np.ndarray | None = None
    last_obs: np.ndarray | None = None
    age: np.ndarray | None = None
    last_reading: np.ndarray | None = None
    blocks: dict[str, tuple[int, tuple[np.ndarray, ...]]] = field(default_factory=dict)
    clip_count: np.ndarray | None = None
    next_episode: int = 0

    @property
    def batch_size(self) -> int:
        return self.robots.shape[0]

    def evolve(self, **changes: object) -> SimState:
        """A copy with some fields changed: ``dataclasses.replace`` without its per-field
        ``__init__`` (the step calls this every time; the fields are the same, so no check is lost)."""
        new = object.__new__(SimState)
        d = new.__dict__
        d.update(self.__dict__)
        d.update(changes)
        return new


@fast_record
@dataclass(frozen=True)
class PhysicsTrace:
    """The step at physics resolution: k instants t_k + j·h, j = 1 … k (the last is the new state).

    positions (k, B, n, 2), target (k, B, 2), present and alive (k, B, n), in_d0 and in_z0
    (k, B, n) from the true distances to the target at each instant, and the minimum pairwise
    distance among present robots (k, B).
    """

    positions: np.ndarray
    target: np.ndarray
    present: np.ndarray
    alive: np.ndarray
    in_d0: np.ndarray
    in_z0: np.ndarray
    min_distance: np.ndarray


@fast_record
@dataclass(frozen=True)
class StepResult:
    """What one step produced. Arrays are (B, n) unless noted.

    ``measurements`` is the truth at the new instant as the robots' sensors see it (stalled
    robots included as neighbours unless detected); ``goal`` is the truth that judges the team
    (ψ± among the alive robots, θ_e in the target's frame): what metrics, rewards and infos
    use — the same object as ``measurements`` in the ideal world. ``observed`` is what the
    robots measured (the same object when sensing is ideal). ``team`` holds the per-instant
    metrics of the alive team, its ``min_distance`` taken over the whole step at physics
    resolution.
    """

    obs: np.ndarray                     # (B, n, obs_dim) float32
    reward: np.ndarray
    components: dict[str, np.ndarray]
    clipped: np.ndarray                 # action clipped this step
    truncated: np.ndarray               # (B,) time limit reached
    team: TeamMetrics
    measurements: Measurements
    physical_actions: np.ndarray        # (B, n, 2) the (v, ω) actually applied
    terminated: np.ndarray | None = None    # (B, n) robots that failed during this step
    observed: Measurements | None = None
    trace: PhysicsTrace | None = None
    alive: np.ndarray | None = None         # (B, n) after the step
    target: np.ndarray | None = None        # (B, 2) target position after the step
    goal: Measurements | None = None        # the truth that judges the team (see below)

    @classmethod
    def lazy(cls, builders: dict[str, Callable[..., dict[str, Any]]], args: tuple, **given: Any) -> StepResult:
        """A result with the fields ``given`` now and each other field from its builder,
        ``builders[name](*args)`` (a dict of that field and the others it builds), run on the
        first read of the field: the same object once built (equality, ``repr``, ``replace``,
        pickling and copies read the fields)."""
        obj = object.__new__(cls)
        object.__setattr__(obj, "__dict__", given)
        given[_PENDING] = (builders, args)
        return obj

    def _build(self) -> None:
        """Every field still to be built."""
        d = self.__dict__
        if _PENDING in d:
            for name in _FIELDS:
                if name not in d:
                    getattr(self, name)
            del d[_PENDING]

    def __getstate__(self) -> dict[str, Any]:
        self._build()
        return self.__dict__


_PENDING = "_pending"
_FIELDS = tuple(f.name for f in fields(StepResult))


class _Lazy:
    """A field of ``StepResult.lazy``'s results: a non-data descriptor, so the instance's own
    value, once there, is found first (at dict speed); before, the first read builds it."""

    __slots__ = ("name",)

    def __init__(self, name: str) -> None:
        self.name = name

    def __get__(self, obj: StepResult | None, owner: type | None = None) -> Any:
        if obj is None:
            return self
        d = obj.__dict__
        pending = d.get(_PENDING)
        if pending is None:
            raise AttributeError(f"'StepResult' object has no attribute {self.name!r}")
        d.update(pending[0][self.name](*pending[1]))
        return d[self.name]


# The class attributes of the fields (a default's value otherwise, which would answer for a
# field still to be built); __init__ keeps its own copy of the defaults.
for _name in _FIELDS:
    setattr(StepResult, _name, _Lazy(_name))
