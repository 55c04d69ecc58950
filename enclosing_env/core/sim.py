"""BatchSim: B independent enclosing tasks stepped together, all arrays, no loops over robots.

State (B, n, 3) = (x, y, θ); actions (B, n, 2) = (v, ω) in the config's action mode. The
ParallelEnv is BatchSim with B = 1; the SB3 adapter and the evaluation use B in the thousands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import EnclosingConfig, safe_repr, validate_states
from .dynamics import saturate_to, unicycle_step, wrap_angle
from .metrics import TeamMetrics, team_metrics
from .observation import build_observation, layout
from .reward import reward_components, total_reward
from .sensing import Measurements, sense


@dataclass(frozen=True)
class StepResult:
    """What one step produced. Arrays are (B, n) unless noted."""

    obs: np.ndarray                     # (B, n, obs_dim) float32
    reward: np.ndarray
    components: dict[str, np.ndarray]
    clipped: np.ndarray                 # action clipped this step
    truncated: np.ndarray               # (B,) time limit reached
    team: TeamMetrics
    measurements: Measurements
    physical_actions: np.ndarray        # (B, n, 2) the (v, ω) actually applied


def check_seed(seed: Any) -> int | None:
    """A seed is None or a non-negative integer."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} is invalid: must be None or an integer >= 0")
    return int(seed)


class BatchSim:
    """B environments of one configuration.

    Randomness: ``reset(seed)`` fixes a root seed; episode k (counted across resets) draws its
    start from its own stream (see ``core.scenarios``), so a reset without a seed continues the
    seeded sequence deterministically and starts never depend on B.
    """

    def __init__(self, config: EnclosingConfig, batch_size: int = 1) -> None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size={batch_size!r} is invalid: must be an integer >= 1")
        self.config = config
        self.B = int(batch_size)
        self.n = config.n_agents
        self.layout = layout(config.obs_mode, config.sensing_radius)
        self._bound = np.array(config.action_scale or (config.v_max, config.omega_max))
        # the O(n²) nearest-robot measurement only when the observation or the reward uses it
        self._nearest = config.obs_mode == "rl_nn" or config.reward_weights.proximity > 0
        self._normalized = config.action_mode == "normalized"
        # saturation box of the incoming actions: [−1, 1]² when normalised, else the bounds
        self._high = np.array([1.0, 1.0]) if self._normalized else np.array([config.v_max, config.omega_max])
        self._low = -self._high
        self._root: int | None = None
        self._next_episode = 0
        self.episode_ids = np.zeros(self.B, dtype=np.int64)
        self.state = np.zeros((self.B, self.n, 3))
        self.steps = 0
        self.clip_count = np.zeros((self.B, self.n), dtype=np.int64)
        self.measurements: Measurements | None = None
        self.team: TeamMetrics | None = None

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, initial_state: Any = None) -> np.ndarray:
        """Start B new episodes; returns the observations (B, n, obs_dim).

        ``initial_state``: (n, 3) for every environment or (B, n, 3); otherwise the config's
        scenario draws them. Invalid input raises ValueError and changes nothing.
        """
        seed = check_seed(seed)
        given = None
        if initial_state is not None:
            try:
                ndim = np.ndim(initial_state)
            except Exception:  # noqa: BLE001 - unreadable (ragged, …): validate_states says why
                ndim = 2
            given = validate_states(initial_state, self.n, "initial_state",
                                    batch=self.B if ndim == 3 else None)
        from .scenarios import initial_states  # local: keeps sim importable in isolation

        if seed is not None:
            self._root, self._next_episode = seed, 0
        elif self._root is None:
            self._root = int(np.random.SeedSequence().entropy % (2**63))
            self._next_episode = 0
        ids = np.arange(self._next_episode, self._next_episode + self.B)
        self._next_episode += self.B
        if given is None:
            state = initial_states(self.config, self._root, ids)
        else:
            state = np.broadcast_to(given, (self.B, self.n, 3)).copy()
        state[..., 2] = wrap_angle(state[..., 2])
        self.episode_ids = ids
        self.state = state
        self.steps = 0
        self.clip_count[:] = 0
        return self._observe()

    def _observe(self) -> np.ndarray:
        c = self.config
        self.measurements = sense(self.state, c.R, c.r0, c.target, c.sensing_radius, self._nearest)
        self.team = team_metrics(self.measurements, self.state[..., :2], self.n, c.tol, c.tol_fine)
        return build_observation(self.measurements, c.obs_mode, c.R)

    # ------------------------------------------------------------------ step
    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate (B, n, 2) real, finite actions; ValueError names the env and robot."""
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

    def step(self, actions: Any) -> StepResult:
        """Advance every environment by dt. Finite actions outside the box are clipped (counted)."""
        if self.measurements is None:
            raise RuntimeError("call reset() before step()")
        if self.steps >= self.config.n_steps:
            raise RuntimeError("the episode has ended (time limit): call reset()")
        return self._advance(self.check_actions(actions))

    def _advance(self, a: np.ndarray) -> StepResult:
        """``step`` after validation: ``a`` is a float64 (B, n, 2) array of finite actions."""
        c = self.config
        a, clipped = saturate_to(a, self._low, self._high)
        if self._normalized:
            a = a * self._bound
        d_prev = self.measurements.d
        self.state = unicycle_step(self.state, a, c.dt)
        self.steps += 1
        self.clip_count += clipped
        obs = self._observe()
        comps = reward_components(self.measurements, d_prev, a[..., 0], c)
        trunc = (np.ones if self.steps >= c.n_steps else np.zeros)(self.B, dtype=bool)  # np.full is slow
        return StepResult(obs, total_reward(comps, c.reward_weights), comps, clipped, trunc,
                          self.team, self.measurements, a)

    @property
    def time(self) -> float:
        """Simulated time (s) since the reset."""
        return self.steps * self.config.dt
