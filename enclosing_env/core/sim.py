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
from .observation import layout_for
from .state import PhysicsTrace, SimState, StepResult
from .step import Instant
from .streams import SPLITS, root_entropy

_F64 = np.dtype(np.float64)

__all__ = ["BatchSim", "PhysicsTrace", "SimState", "StepResult", "check_actions", "check_seed"]


def check_seed(seed: Any) -> int | None:
    """A seed is None or a non-negative integer."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={safe_repr(seed)} is invalid: must be None or an integer >= 0")
    return int(seed)


def check_actions(actions: Any, shape: tuple[int, ...], *, what: str = "action array",
                  axes: tuple[str, ...] = ("env", "robot"), layout: str = "(B, n, (v, ω))",
                  view: tuple[int, ...] | None = None, ignore: np.ndarray | None = None) -> np.ndarray:
    """The one action check of every adapter: ``actions`` of ``shape`` (..., 2) as a float64
    array of real, finite numbers, reshaped to ``view`` (default ``shape``); ``ValueError``
    naming ``what`` and the dtype, the shape or the first non-finite entry (its index in ``view``,
    named by ``axes``) otherwise. A bool anywhere (numpy would read it as 0 or 1), complex,
    string or object dtypes are refused.

    ``ignore`` (``view[:-1]``, bool): entries nobody applies (dead robots); whatever real value
    they hold (NaN included) is accepted and returned as 0. The input is never modified."""
    if not isinstance(actions, np.ndarray) and contains_bool(actions):
        raise ValueError(f"{what} contains a boolean ({safe_repr(actions)}); expected real numbers (v, ω)")
    try:
        a = np.asarray(actions)  # torch tensors (on the CPU) included
    except Exception:  # noqa: BLE001 - ragged lists, objects whose __array__ raises
        raise ValueError(f"{what} cannot be read as a {shape} array: {safe_repr(actions)}") from None
    if a.dtype.kind not in "fiu":  # bool "b", complex "c", strings, objects, dates
        raise ValueError(f"{what} has dtype {a.dtype}; expected real numbers (v, ω)")
    if a.shape != shape:
        raise ValueError(f"{what} has shape {a.shape}; expected {shape} = {layout}")
    a = a.astype(np.float64, copy=False)
    if view is not None:
        a = a.reshape(view)
    if ignore is not None and ignore.any():
        a = np.where(ignore[..., None], 0.0, a)  # a new array: the caller's stays as given
    finite = np.isfinite(a)
    if not finite.all():
        *where, k = (int(v) for v in np.argwhere(~finite)[0])
        at = ", ".join(f"{name} {i}" for name, i in zip(axes, where))
        at = f" for {at}" if at else ""
        raise ValueError(f"{what} is not finite: {float(a[(*where, k)])}{at} ({'v' if k == 0 else 'omega'})")
    return a


def _current(name: str, doc: str) -> property:
    """A read-only view of the current instant's ``name`` (None before the first reset)."""
    return property(lambda self: None if self._now is None else getattr(self._now, name), doc=doc)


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
        self.plan = core_step.make_plan(config)
        self._root: int | None = None
        self.n_steps = self.plan.n_steps
        self._action_shape = (self.B, self.n, 2)
        self.world: SimState | None = None
        self._now: Instant | StepResult | None = None  # what the last reset or step gave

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
        start = self._next_episode
        if seed is not None:
            self._root, start = seed, 0
        elif self._root is None:
            self._root = int(np.random.SeedSequence().entropy % (2**63))
            start = 0
        ids = np.arange(start, start + self.B) if episodes is None else ids.astype(np.int64)
        with using_threads(self.threads):
            self.world, first = core_step.reset(self.config, root_entropy(self._root, self.split), ids, given,
                                                plan=self.plan)
        self._now = first
        return first.obs

    # ------------------------------------------------------------------ step
    def check_actions(self, actions: Any, ignore: np.ndarray | None = None) -> np.ndarray:
        """Validate (B, n, 2) real, finite actions (``check_actions``); ValueError names the env and robot."""
        return check_actions(actions, (self.B, self.n, 2), ignore=ignore)

    def step(self, actions: Any, *, validated: bool = False, pre_clipped: np.ndarray | None = None) -> StepResult:
        """Advance every environment by dt with physical actions (B, n, 2). Finite actions
        outside the bounds are clipped (physical saturation, counted in ``clip_count``).

        ``validated``: the caller already checked the actions (an adapter's own single pass);
        ``pre_clipped`` (B, n): robots whose action the adapter clipped before scaling (a
        normalised action outside [−1, 1]²), counted with the saturations.
        """
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.world.steps >= self.n_steps:
            raise RuntimeError("the episode has ended (time limit): call reset()")
        # A float64 array of the right shape in the ideal world: the fused kernel checks the
        # finiteness itself (one pass less); anything else gets the full check first.
        checked = validated or not (self.plan.fused and type(actions) is np.ndarray and actions.dtype is _F64
                                    and actions.shape == self._action_shape)
        a = actions if validated or not checked else self.check_actions(actions)
        try:
            if self.threads is None:
                world, res = core_step.step(self.config, self.world, a, self.plan, pre_clipped, checked)
            else:
                with using_threads(self.threads):
                    world, res = core_step.step(self.config, self.world, a, self.plan, pre_clipped, checked)
        except core_step.NonFiniteActions:
            self.check_actions(actions)  # raises the ValueError naming the env and the robot
            raise
        self.world, self._now = world, res
        return res

    # ------------------------------------------------------------------ views
    # (read from the last result when asked: the fused step builds its records on first use)
    measurements = _current("measurements", "The truth at the current instant, as the robots' sensors see it.")
    observed = _current("observed", "What the robots measured at the current instant.")
    team = _current("team", "The team's metrics at the current instant (``TeamMetrics``).")
    goal = _current("goal", "The truth that judges the team (``StepResult.goal``).")
    last_obs = _current("obs", "The observation at the current instant (B, n, obs_dim).")

    @property
    def steps(self) -> int:
        """Control steps since the reset."""
        return 0 if self.world is None else self.world.steps

    @property
    def clip_count(self) -> np.ndarray:
        """(B, n) saturated actions since the reset."""
        return np.zeros((self.B, self.n), dtype=np.int64) if self.world is None else self.world.clip_count

    @property
    def episode_ids(self) -> np.ndarray:
        """(B,) the episode indices being run."""
        return np.zeros(self.B, dtype=np.int64) if self.world is None else self.world.episodes

    @property
    def _next_episode(self) -> int:
        """Where a reset without episodes or a seed continues the sequence."""
        return 0 if self.world is None else self.world.next_episode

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
