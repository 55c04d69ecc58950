"""Robot failures: at a time drawn per episode (or given), ``count`` robots fail.

* ``vanish`` — the robot is removed: nobody senses it again, it is no obstacle, and it leaves
  the PettingZoo env's ``agents`` with a termination.
* ``stall``  — v = ω = 0 from then on: the robot stays where it stopped and is still sensed as
  a neighbour by the others (who cannot tell it failed) unless ``detect=True``, which removes it
  from their neighbour sets and relays while it stays an obstacle (nearest robot, distances).
  As an agent it terminates too: it no longer acts.

Either way, the survivors' goal is the formation of the n_alive robots left, spacing 2π/n_alive.
The failure instant is the first physics step at or after the drawn time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..validation import check_bool, check_int, choice, real_in, real_range, safe_repr

FAILURE_MODES = ("none", "vanish", "stall")


@dataclass(frozen=True)
class Failures:
    """``mode``: "none", "vanish" or "stall"; ``count``: robots that fail (>= 1 unless "none",
    fewer than n, checked by ``EnclosingConfig``); ``time``: the failure time (s), a number or a
    range (low, high) drawn uniformly per episode (within the episode: checked by
    ``EnclosingConfig``); ``robots``: which robots fail (a sequence of indices), or None to draw
    them per episode; ``detect``: whether the others know a stalled robot failed."""

    mode: str = "none"
    count: int = 1
    time: float | tuple[float, float] = (10.0, 30.0)
    robots: tuple[int, ...] | None = None
    detect: bool = False

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        choice("failures.mode", self.mode, FAILURE_MODES)
        check_int("failures.count", self.count, 1)
        set_(self, "count", int(self.count))
        t = self.time
        if isinstance(t, (list, tuple, np.ndarray)):
            set_(self, "time", real_range("failures.time", t, 0.0))
        else:
            set_(self, "time", real_in("failures.time", t, 0.0))
        if self.robots is not None:
            if not _is_index_sequence(self.robots):  # a dict, set or generator has no order to take
                raise ValueError(f"failures.robots={safe_repr(self.robots)} is invalid: "
                                 "must be a list of robot indices (a sequence of ints, or a 1-D integer array)")
            idx = list(self.robots)
            for i in idx:
                check_int("failures.robots[...]", i, 0)
            if len(set(idx)) != len(idx) or len(idx) != self.count:
                raise ValueError(f"failures.robots={safe_repr(self.robots)} is invalid: must be {self.count} "
                                 "distinct robot indices (count)")
            set_(self, "robots", tuple(int(i) for i in idx))
        check_bool("failures.detect", self.detect)
        set_(self, "detect", bool(self.detect))

    @property
    def active(self) -> bool:
        return self.mode != "none"

    @property
    def earliest(self) -> float:
        return self.time[0] if isinstance(self.time, tuple) else float(self.time)


def _is_index_sequence(value: object) -> bool:
    """A list, tuple, range or 1-D integer array: an ordered sequence, not a string of characters."""
    if isinstance(value, np.ndarray):
        return value.ndim == 1 and value.dtype.kind in "iu"
    return isinstance(value, Sequence) and not isinstance(value, (str, bytes, bytearray))


def draw_failure(model: Failures, n: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """(which robots fail (n,) bool, when (s)) for one episode, from its ``failure`` stream."""
    t = model.time
    when = float(t[0] + (t[1] - t[0]) * rng.random()) if isinstance(t, tuple) else float(t)
    mask = np.zeros(n, dtype=bool)
    if model.robots is not None:
        mask[list(model.robots)] = True
    else:
        mask[rng.permutation(n)[:model.count]] = True
    return mask, when


def failure_step(when: float, h: float) -> int:
    """Index of the first physics instant j·h at or after ``when`` (a relative 1e-9 forgives
    the rounding of a time given as a multiple of h)."""
    return max(0, int(math.ceil(when / h * (1.0 - 1e-12) - 1e-9)))
