"""BatchSim: B independent enclosing tasks stepped together — a thin mutable shell over the pure
``core.step`` functions, for the adapters.

State (B, n, 3) = (x, y, θ); actions (B, n, 2) = physical (v, ω): the core never sees
normalised actions (the adapters scale them, see ``enclosing_env.actions``). The ParallelEnv is
BatchSim with B = 1; the SB3 adapter and the evaluation use B in the thousands.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import step as core_step
from .config import EnclosingConfig, contains_bool, safe_repr, validate_states
from .jit import check_threads, notice_compiling, using_threads
from .metrics import TeamMetrics
from .observation import layout_for
from .sensing import Measurements
from .state import PhysicsTrace, SimState, StepResult
from .streams import SPLITS, root_entropy

__all__ = ["BatchSim", "PhysicsTrace", "SimState", "StepResult", "check_seed"]


def check_seed(seed: Any) -> int | None:
    """A seed is None or a non-negative integer."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={safe_repr(seed)} is invalid: must be None or an integer >= 0")
    return int(seed)


class BatchSim:
    """B environments of one configuration.

    Randomness: ``reset(seed)`` fixes a root seed; episode k (counted across resets) draws its
    start and every world model's draws from its own streams (see ``core.streams``), so a reset
    without a seed continues the seeded sequence deterministically and nothing depends on B.
    ``split`` ("test", "train" or "validation") names the stream family the seeds index:
    training adapters use "train", so their episodes can never be a test set's.

    Attributes (read-only for users): ``world`` (the ``SimState`` record), ``state`` (its robots,
    (B, n, 3)), ``measurements`` (the truth at the current instant), ``goal`` (the truth that
    judges the team: see ``StepResult``), ``observed`` (what the robots measured), ``team``,
    ``steps``, ``time``, ``episode_ids``, ``clip_count`` (B, n), ``alive``.

    ``threads``: run this simulator's kernels on that many of numba's threads (None: the
    process-wide ``core.jit.set_threads`` setting, serial by default). Results are the same bits
    whatever the thread count.
    """

    def __init__(self, config: EnclosingConfig, batch_size: int = 1, split: str = "test",
                 threads: int | None = None) -> None:
        if isinstance(batch_size, (bool, np.bool_)) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size={safe_repr(batch_size)} is invalid: must be an integer >= 1")
        if split not in SPLITS:
            raise ValueError(f"split={safe_repr(split)} is invalid: must be one of {SPLITS}")
        if threads is not None:
            check_threads(threads)
        self.threads = threads
        notice_compiling(*core_step.first_kernels(config))  # the command line's "compiling…" line
        self.config = config
        self.B = int(batch_size)
        self.n = config.n_agents
        self.split = split
        self.layout = layout_for(config)
        self._root: int | None = None
        self._next_episode = 0
        self.episode_ids = np.zeros(self.B, dtype=np.int64)
        self.world: SimState | None = None
        self.steps = 0
        self.clip_count = np.zeros((self.B, self.n), dtype=np.int64)
        self.measurements: Measurements | None = None
        self.observed: Measurements | None = None
        self.team: TeamMetrics | None = None
        self.goal: Measurements | None = None
        self.last_obs: np.ndarray | None = None

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, initial_state: Any = None, episodes: Any = None) -> np.ndarray:
        """Start B new episodes; returns the observations (B, n, obs_dim).

        ``initial_state``: (n, 3) for every environment or (B, n, 3); otherwise the config's
        scenario draws them. ``episodes``: the B episode indices to run (their starts and random
        streams); default: the next B of the seeded sequence. Invalid input raises ValueError and
        changes nothing.
        """
        seed = check_seed(seed)
        if episodes is not None:
            ids = np.asarray(episodes)
            if ids.shape != (self.B,) or ids.dtype.kind not in "iu" or (ids < 0).any():
                raise ValueError(f"episodes={safe_repr(episodes)} is invalid: must be {self.B} integers >= 0")
        given = None
        if initial_state is not None:
            try:
                ndim = np.ndim(initial_state)
            except Exception:  # noqa: BLE001 - unreadable (ragged, …): validate_states says why
                ndim = 2
            given = validate_states(initial_state, self.n, "initial_state",
                                    batch=self.B if ndim == 3 else None)
            given = np.broadcast_to(given, (self.B, self.n, 3)).copy()
        if seed is not None:
            self._root, self._next_episode = seed, 0
        elif self._root is None:
            self._root = int(np.random.SeedSequence().entropy % (2**63))
            self._next_episode = 0
        if episodes is None:
            ids = np.arange(self._next_episode, self._next_episode + self.B)
            self._next_episode += self.B
        else:
            ids = ids.astype(np.int64)
            self._next_episode = int(ids.max()) + 1
        with using_threads(self.threads):
            self.world, first = core_step.reset(self.config, root_entropy(self._root, self.split), ids, given)
        self.episode_ids = ids
        self.steps = 0
        self.clip_count[:] = 0
        self.measurements, self.observed, self.team = first.measurements, first.observed, first.team
        self.goal = first.goal
        self.last_obs = first.obs
        return first.obs

    # ------------------------------------------------------------------ step
    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate (B, n, 2) real, finite actions; ValueError names the env and robot."""
        if not isinstance(actions, np.ndarray) and contains_bool(actions):  # numpy reads True as 1.0
            raise ValueError(f"actions contain a boolean ({safe_repr(actions)}): expected real numbers (v, ω)")
        try:
            a = np.asarray(actions)
        except Exception:  # noqa: BLE001 - ragged lists, objects whose __array__ raises
            raise ValueError(f"actions cannot be read as a {(self.B, self.n, 2)} array: "
                             f"{safe_repr(actions)}") from None
        if a.shape != (self.B, self.n, 2):
            raise ValueError(f"actions have shape {a.shape}, expected {(self.B, self.n, 2)} = (B, n, (v, ω))")
        # dtype.kind "f" is the common case; the subtype test (slow) settles the rest
        if a.dtype.kind != "f" and (a.dtype == np.bool_ or not (
                np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer))):
            raise ValueError(f"actions have dtype {a.dtype}, expected real numbers")
        a = a.astype(np.float64, copy=False)
        if not np.isfinite(a).all():
            b, i, k = (int(v) for v in np.argwhere(~np.isfinite(a))[0])
            raise ValueError(f"non-finite action {a[b, i, k]!r} for env {b}, robot {i} "
                             f"({'v' if k == 0 else 'omega'}): actions must be finite")
        return a

    def step(self, actions: Any, *, validated: bool = False, pre_clipped: np.ndarray | None = None) -> StepResult:
        """Advance every environment by dt with physical actions (B, n, 2). Finite actions
        outside the bounds are clipped (physical saturation, counted in ``clip_count``).

        ``validated``: the caller already checked the actions (an adapter's own single pass);
        ``pre_clipped`` (B, n): robots whose action the adapter clipped before scaling (a
        normalised action outside [−1, 1]²), counted with the saturations.
        """
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.steps >= self.config.n_steps:
            raise RuntimeError("the episode has ended (time limit): call reset()")
        a = actions if validated else self.check_actions(actions)
        if self.threads is None:
            self.world, res = core_step.step(self.config, self.world, a)
        else:
            with using_threads(self.threads):
                self.world, res = core_step.step(self.config, self.world, a)
        if pre_clipped is not None:  # the step's own fresh mask: merged in place, no new record
            np.logical_or(res.clipped, pre_clipped, out=res.clipped)
        self.steps = self.world.steps
        self.clip_count += res.clipped
        self.measurements, self.observed, self.team = res.measurements, res.observed, res.team
        self.goal = res.goal
        self.last_obs = res.obs
        return res

    # ------------------------------------------------------------------ views
    @property
    def state(self) -> np.ndarray:
        """Robot poses (B, n, 3) = (x, y, θ) at the current instant."""
        if self.world is None:
            return np.zeros((self.B, self.n, 3))
        return self.world.robots

    @property
    def alive(self) -> np.ndarray:
        """(B, n) robots still in the team (all, unless a failure model struck)."""
        return np.ones((self.B, self.n), dtype=bool) if self.world is None else self.world.alive

    @property
    def target_position(self) -> np.ndarray:
        """(B, 2) the target's current position."""
        if self.world is None:
            return np.tile(np.asarray(self.config.target, np.float64), (self.B, 1))
        return self.world.target.pos

    @property
    def time(self) -> float:
        """Simulated time (s) since the reset."""
        return self.steps * self.config.dt
