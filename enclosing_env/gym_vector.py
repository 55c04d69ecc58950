"""A Gymnasium ``VectorEnv`` over ``BatchSim``: one sub-environment per (environment, robot).

``EnclosingVectorEnv(config, batch_size=B)`` is the parameter-sharing view of the SB3 adapter
(``enclosing_env.vector``) in Gymnasium's vector API: ``num_envs = B·n`` sub-environments, slot
``b·n + i`` being robot i of environment b; ``single_observation_space`` / ``single_action_space``
are one robot's. It is registered as ``ENV_ID`` with Gymnasium's ``vector_entry_point``::

    envs = gymnasium.make_vec("enclosing/TargetEnclosing-v1", num_envs=160)   # B = 32, n = 5

(``make_vec``'s ``num_envs`` counts slots, so it must be a multiple of ``n_agents``; keyword
arguments are ``EnclosingConfig`` fields, ``preset=``, ``split=``.)

Contract:

* ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP`` (Gymnasium's default): a step that
  ends a slot returns its final observation; the next ``step()`` resets it, ignores its action
  and returns its first observation with reward 0 and both flags False. Episodes have a fixed
  length and ``BatchSim`` steps in lockstep, so every slot ends at the time limit together
  (``truncations`` all True) and the step after is a reset of the whole batch.
* Failures (``failures=...``): a failed robot's slot ends with ``terminations = True``; its
  "reset" at the next step makes it a dead slot (zero observation, reward 0, flags False) until
  the batch's time limit, where it is truncated with every other slot (as in the SB3 adapter;
  ``vector.slot_ends`` is the one rule of both). A robot that fails during the last step is
  terminated, not truncated. A dead slot's action is ignored, whatever it holds (NaN included).
* Infos follow Gymnasium's vector convention, a dict of arrays with a boolean ``"_key"`` mask per
  key: at the time limit ``is_success`` (the formation holds at the end, per slot of an
  environment); on a failure ``failed``. Other steps return ``{}``.
* Actions: normalised [−1, 1]² by default (``action_mode="normalized"``), as the SB3 adapter;
  a wrong shape, NaN/inf in a live slot, a bool anywhere, complex, string or object dtypes raise
  ``ValueError`` before anything is stepped (``core.sim.check_actions``).
  ``reset(seed=s)`` takes root seed s (an int, or a list whose first entry is used) — episode
  starts depend only on (seed, episode index); the "train" split of the random streams is the
  default. ``reset(options={"initial_state": ...})`` as the ParallelEnv.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .actions import ActionScaler
from .core.config import EnclosingConfig, safe_repr
from .core.sim import BatchSim, check_actions, check_seed
from .env import robot_spaces, warn_unknown_reset_options
from .render.mixin import ViewerMixin
from .vector import slot_ends, vec_config


class EnclosingVectorEnv(ViewerMixin, VectorEnv):
    """B enclosing tasks as B·n Gymnasium sub-environments (see the module docstring).

    Args:
        config, preset, **fields: as ``EnclosingVecEnv``.
        batch_size: environments B; or ``num_envs``: slots B·n (Gymnasium's count, as
            ``make_vec`` passes it); give one or the other (default B = 32).
        split: the random streams' family ("train").
        render_mode: None or "rgb_array" (environment ``render_env``, default 0).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, config: EnclosingConfig | Mapping[str, Any] | None = None, batch_size: int | None = None, *,
                 num_envs: int | None = None, split: str = "train", render_mode: str | None = None,
                 preset: str | None = None, **fields: Any) -> None:
        self.config = vec_config(config, preset, **fields)
        n = self.config.n_agents
        if batch_size is not None and num_envs is not None:
            raise ValueError(f"give batch_size= (environments) or num_envs= (slots), not both: got "
                             f"{batch_size!r} and {num_envs!r}")
        if num_envs is not None:
            if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < n \
                    or num_envs % n:
                raise ValueError(f"num_envs={safe_repr(num_envs)} is invalid: it counts slots (environment, robot) "
                                 f"and must be a positive multiple of n_agents={n}")
            batch_size = int(num_envs) // n
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is invalid: must be None or 'rgb_array'")
        self.sim = BatchSim(self.config, 32 if batch_size is None else batch_size, split=split)
        self.batch_size, self.n_agents = self.sim.B, n
        self.num_envs = self.batch_size * n
        self.single_observation_space, self.single_action_space = robot_spaces(self.config)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self.render_env = 0
        self._scaler = ActionScaler(self.config)
        self.obs_dim = self.sim.layout.dim
        self._pending_reset = False  # NEXT_STEP: the previous step ended the batch
        self._dead = np.zeros(self.num_envs, dtype=bool)  # slots of failed robots, already reported
        self._started = False

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, (list, tuple)):
            seed = seed[0] if seed else None
        seed = check_seed(seed)
        initial = None
        if options is not None:
            if not isinstance(options, Mapping):
                raise ValueError(f"options={safe_repr(options)} is invalid: must be a dict")
            warn_unknown_reset_options(options, stacklevel=3)
            initial = options.get("initial_state")
        obs = self.sim.reset(seed=seed, initial_state=initial)
        self._pending_reset = False
        self._dead[:] = False
        self._started = True
        return obs.reshape(self.num_envs, self.obs_dim), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        N = self.num_envs
        zeros = np.zeros(N, dtype=bool)
        if self._pending_reset:  # NEXT_STEP autoreset: this step's actions are ignored
            obs, _ = self.reset()
            return obs, np.zeros(N, np.float32), zeros, zeros.copy(), {}
        a = check_actions(actions, (N, 2), view=(self.batch_size, self.n_agents, 2), ignore=~self.sim.alive,
                          layout=f"(B·n slots, (v, ω)) with B={self.batch_size}, n={self.n_agents}")
        physical, pre = self._scaler.to_physical(a)
        res = self.sim.step(physical, validated=True, pre_clipped=pre)
        obs = res.obs.reshape(N, self.obs_dim)
        rewards = res.reward.reshape(N).astype(np.float32)
        if self._dead.any():  # dead slots earn nothing (and observe zeros, from the core)
            rewards[self._dead] = 0.0
        infos: dict[str, Any] = {}
        ends = slot_ends(res)  # the SB3 adapter's rule: a failure on the last step terminates
        if ends.failed.any():
            self._dead |= ends.failed
            infos["failed"], infos["_failed"] = ends.failed.copy(), ends.failed.copy()
        if ends.time_limit:
            self._pending_reset = True
            infos["is_success"] = np.repeat(res.team.holds, self.n_agents)
            infos["_is_success"] = np.ones(N, dtype=bool)
        return obs, rewards, ends.failed, ends.truncated, infos

    def state(self) -> np.ndarray:
        """Global state for centralised critics: (B, n, 3) float64 (x, y, θ); slot b·n + i reads row b."""
        return self.sim.state.copy()

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return self._draw_world(self.sim, int(self.render_env), "rgb_array")

    def close_extras(self, **kwargs: Any) -> None:
        self._close_viewer()


def make_vector_env(num_envs: int = 160, **kwargs: Any) -> EnclosingVectorEnv:
    """Gymnasium's ``vector_entry_point``: ``num_envs`` slots (a multiple of ``n_agents``)."""
    kwargs.pop("max_episode_steps", None)  # the episode length is the config's max_time
    return EnclosingVectorEnv(num_envs=num_envs, **kwargs)


__all__ = ["EnclosingVectorEnv", "make_vector_env"]
