"""A stable-baselines3 ``VecEnv`` over ``BatchSim``: one slot per (environment, robot).

``EnclosingVecEnv(config, batch_size=B)`` runs B episodes at once and exposes them to SB3 as
``num_envs = B · n`` slots, slot ``b·n + i`` being robot i of environment b, so that one policy
controls every robot (parameter sharing). Everything per step is array work on the whole batch;
no per-robot Python runs except building SB3's list of info dicts.

Contract (what SB3 expects, and what this adapter adds):

* ``reset()`` returns observations (B·n, obs_dim) float32 only; ``reset_infos`` holds one empty
  dict per slot. Seeds from ``seed(s)`` are used at the next ``reset()``: the batch takes root
  seed ``s`` (the seed of slot 0), so environment b's k-th episode is episode ``k·B + b`` of
  seed s in the adapter's split: the ParallelEnv's episode ``k·B + b`` after ``reset(seed=s)``
  when it draws from the same split (``parallel_env(split="train")``; its default, "test", is a
  different family) — starts depend only on (split, root seed, episode index).
* ``step(actions (B·n, 2))`` returns (obs, rewards float32, dones bool, infos). Actions are
  normalised [−1, 1]² by default here (``action_mode="normalized"``; a config that says
  otherwise wins). Episodes have a fixed length, so all B environments end on the same step;
  then every slot has ``dones = True``, ``infos[k]["terminal_observation"]`` (its last
  observation), ``infos[k]["TimeLimit.truncated"] = True`` (a time limit, so PPO bootstraps
  the value; except a robot that failed during that last step: see Failures) and
  ``infos[k]["is_success"]`` (the formation holds at the end, docs/metrics.md;
  SB3 logs it as ``rollout/success_rate``), and the batch is reset automatically.
* Streams: the adapter draws from the "train" split of the random streams (``core.streams``),
  so no seed given to it reproduces a start or a noise draw of a test set (``evaluate``, the
  commands' tables); ``split="validation"`` / ``"test"`` choose another family.
* Failures (``failures=...``): a robot that fails ends its slot with ``dones = True``,
  ``TimeLimit.truncated = False`` (a real termination: nothing to bootstrap) and
  ``infos[k]["failed"] = True``, also when it fails during the last control step. Until its
  environment's episode ends, that slot is a dead slot: zero observation, zero reward,
  ``dones = False``; its action is ignored, whatever it holds (NaN included). At the time limit
  it ends with every other slot (``TimeLimit.truncated = True``). ``slot_ends`` is the rule,
  shared with the Gymnasium VectorEnv.
* Bad actions (a wrong shape, NaN/inf in a live slot, a bool, complex, string or object dtype)
  raise ``ValueError`` before anything is stepped (``core.sim.check_actions``, every adapter's
  one check).
* On the other steps all slots share one empty, read-only info dict (B·n fresh dicts per step
  would add ~15 % to a step at B = 1024); writing to it raises TypeError. SB3's wrappers only
  write to the infos of slots that ended, which are fresh dicts.
* ``VecMonitor`` on top counts one episode per *slot*: after E batch episodes its
  ``episode_count`` is E·B·n, each record's ``r`` is that robot's return and ``l`` the episode
  length in steps (every slot advances once per environment step). Environment episodes are
  therefore ``episode_count / n_agents``, and ``ep_rew_mean`` is the mean per-robot return. SB3
  averages its logs over the last ``stats_window_size`` (100) records: with B·n > 100 slots
  ending together, raise it to B·n to average over a whole batch.
* ``get_attr`` / ``set_attr`` / ``env_method`` act on the one ``BatchSim`` behind every slot
  (``render_mode`` is answered by the adapter). The slots share that simulator, so
  ``env_method`` calls the method once and repeats its result per requested slot, and
  ``set_attr`` accepts only ``indices=None`` (all slots).
* ``render()`` draws environment ``render_env`` (default 0) with the project's viewer.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from .actions import ActionScaler
from .core.config import EnclosingConfig
from .core.sim import BatchSim, StepResult, check_actions, check_seed
from .env import robot_spaces, warn_unknown_reset_options
from .render.mixin import ViewerMixin

RENDER_MODES = ("human", "rgb_array")


class _NoInfo(dict):
    """The info of a slot where nothing happened: empty, shared by all such slots, read-only
    (a write meant for one slot would otherwise show up in all of them)."""

    __slots__ = ()

    def _refuse(self, *_: Any, **__: Any) -> None:
        raise TypeError("this info dict is shared by every slot where nothing happened this step and "
                        "is read-only: copy it (dict(info)) before adding keys")

    __setitem__ = __delitem__ = update = setdefault = pop = popitem = clear = __ior__ = _refuse  # type: ignore[assignment]


NO_INFO: dict[str, Any] = _NoInfo()


def vec_config(config: EnclosingConfig | Mapping[str, Any] | None = None, preset: str | None = None,
               **fields: Any) -> EnclosingConfig:
    """The adapter's configuration: like ``parallel_env``'s, but normalised actions unless the
    caller chose an action mode (in ``fields``, a config dict, or a complete ``EnclosingConfig``)."""
    chosen = "action_mode" in fields or isinstance(config, EnclosingConfig) or (
        isinstance(config, Mapping) and "action_mode" in config)
    if not chosen:
        fields["action_mode"] = "normalized"
    return EnclosingConfig.from_kwargs(config=config, preset=preset, **fields)


class EnclosingVecEnv(ViewerMixin, VecEnv):
    """B enclosing tasks as B·n SB3 slots (slot b·n + i = robot i of environment b), one shared
    policy. See the module docstring for the exact contract.

    Args:
        config: an ``EnclosingConfig``, a dict of its fields, or None (defaults); ``fields``
            override it, ``preset`` names a preset, as in ``parallel_env``.
        batch_size: number of environments B run in parallel (default 32).
        num_envs: the same as ``batch_size`` (environments, not slots: ``self.num_envs`` is
            SB3's slot count B·n); give one or the other.
        seed: root seed for the first ``reset()`` (same as calling ``seed(seed)`` first).
        render_mode: None, "rgb_array" or "human".
    """

    def __init__(self, config: EnclosingConfig | Mapping[str, Any] | None = None,
                 batch_size: int | None = None, *, num_envs: int | None = None, seed: int | None = None,
                 render_mode: str | None = None, preset: str | None = None, split: str = "train",
                 **fields: Any) -> None:
        if batch_size is not None and num_envs is not None:
            raise ValueError(f"give batch_size= or num_envs= (both mean environments), not both: "
                             f"got {batch_size!r} and {num_envs!r}")
        B = batch_size if batch_size is not None else (num_envs if num_envs is not None else 32)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode={render_mode!r} is invalid: must be None or one of {RENDER_MODES}")
        seed = check_seed(seed)
        self.config = vec_config(config, preset, **fields)
        self.sim = BatchSim(self.config, B, split=split)  # validates B and split
        self._scaler = ActionScaler(self.config)
        self.batch_size = self.sim.B
        self.n_agents = self.config.n_agents
        self.render_mode = render_mode
        self.render_env = 0
        c = self.config
        self.obs_dim = self.sim.layout.dim
        obs_space, act_space = robot_spaces(c)
        super().__init__(self.batch_size * self.n_agents, obs_space, act_space)
        self.metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}
        self._actions: np.ndarray | None = None
        self._started = False
        if seed is not None:
            self.seed(seed)

    # ------------------------------------------------------------------ reset / step
    def reset(self) -> np.ndarray:
        """Start B new episodes (root seed and options from ``seed()``/``set_options()``, once)."""
        root = self._seeds[0] if self._seeds else None
        initial = self._initial_state_option()
        obs = self.sim.reset(seed=check_seed(root), initial_state=initial)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._started = True
        return obs.reshape(self.num_envs, self.obs_dim)

    def _initial_state_option(self) -> Any:
        opts = [o for o in self._options if o]
        if not opts:
            return None
        first = opts[0]
        if len(opts) != len(self._options) or any(o is not first and not _same_options(o, first) for o in opts):
            raise ValueError("reset options must be the same for every slot (the slots of one environment "
                             "share its episode): use set_options(dict)")
        warn_unknown_reset_options(first, stacklevel=4)  # as the ParallelEnv does
        return first.get("initial_state")

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        N = self.num_envs
        a = check_actions(self._actions, (N, 2), view=(self.batch_size, self.n_agents, 2), ignore=~self.sim.alive,
                          layout=f"(B·n slots, (v, ω)) with B={self.batch_size}, n={self.n_agents}")
        physical, pre = self._scaler.to_physical(a)
        res = self.sim.step(physical, validated=True, pre_clipped=pre)
        obs = res.obs.reshape(N, self.obs_dim)
        rewards = res.reward.reshape(N).astype(np.float32)
        ends = slot_ends(res)
        if not ends.time_limit:
            if not ends.failed.any():
                return obs, rewards, np.zeros(N, dtype=bool), [NO_INFO] * N
            infos: list[dict[str, Any]] = [NO_INFO] * N
            for k in np.flatnonzero(ends.failed):
                infos[k] = _failed_info(obs[k])
            return obs, rewards, ends.failed, infos
        infos = self._end_infos(res, obs, ends.failed)
        obs = self.sim.reset().reshape(N, self.obs_dim)  # auto-reset, next episodes
        self.reset_infos = [{} for _ in range(N)]
        return obs, rewards, np.ones(N, dtype=bool), infos

    def dead_slots(self) -> np.ndarray:
        """(B·n,) bool: slots of robots that failed before this step; their actions are ignored."""
        return ~self.sim.alive.reshape(self.num_envs)

    def _end_infos(self, res: StepResult, obs: np.ndarray, failed: np.ndarray) -> list[dict[str, Any]]:
        """Fresh dicts for the slots that ended (SB3 wrappers rewrite terminal_observation in place):
        a time limit, except for a robot that failed during this last step."""
        success = np.repeat(res.team.holds, self.n_agents).tolist()
        return [_failed_info(o) if f else {"terminal_observation": o, "TimeLimit.truncated": True, "is_success": s}
                for o, s, f in zip(obs, success, failed.tolist())]

    def state(self) -> np.ndarray:
        """Global state for centralised critics: (B, n, 3) float64 (x, y, θ) of every robot of
        every environment (slot b·n + i reads row b); ``state_space`` is one environment's."""
        return self.sim.state.copy()

    @property
    def state_space(self) -> spaces.Box:
        n = self.n_agents
        return spaces.Box(np.tile(np.array([-np.inf, -np.inf, -np.pi]), (n, 1)),
                          np.tile(np.array([np.inf, np.inf, np.pi]), (n, 1)), dtype=np.float64)

    # ------------------------------------------------------------------ seeding, attributes
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Store seeds for the next ``reset()`` (SB3 semantics: slot k gets seed + k); the batch
        uses slot 0's as its root seed."""
        if seed is None:  # SB3 would draw one from numpy's global generator: no global state here
            self._seeds = [None] * self.num_envs  # the next reset() continues the seeded sequence
            return list(self._seeds)
        check_seed(seed)
        return super().seed(seed)

    def _target(self, name: str) -> Any:
        if name == "render_mode":
            return self.render_mode
        return getattr(self.sim, name)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """``attr_name`` of the shared BatchSim, once per requested slot."""
        k = len(list(self._get_indices(indices)))
        return [self._target(attr_name)] * k

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on the shared BatchSim (all slots: ``indices`` must be None or all)."""
        idx = list(self._get_indices(indices))
        if sorted(idx) != list(range(self.num_envs)):
            raise ValueError("the slots share one BatchSim: set_attr applies to all of them (indices=None), "
                             f"got indices for {len(idx)} of {self.num_envs} slots")
        if attr_name == "render_mode":
            raise ValueError("render_mode is fixed at construction: create a new EnclosingVecEnv")
        setattr(self.sim, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call ``method_name`` of the shared BatchSim once; its result is repeated per requested slot."""
        k = len(list(self._get_indices(indices)))
        result = getattr(self.sim, method_name)(*method_args, **method_kwargs)
        return [result] * k

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            indices = [int(indices)]
        out = list(indices)
        bad = [i for i in out if not 0 <= int(i) < self.num_envs]
        if bad:
            raise IndexError(f"slot indices {bad} out of range [0, {self.num_envs})")
        return out

    # ------------------------------------------------------------------ rendering
    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Draw environment ``render_env``: an RGB array in "rgb_array" mode, None in "human"."""
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None: pass render_mode='rgb_array' or "
                          "'human' to EnclosingVecEnv", UserWarning, stacklevel=2)
            return None
        if mode is not None and mode != self.render_mode:
            warnings.warn(f"render(mode={mode!r}) ignored: this VecEnv renders in its construction "
                          f"mode {self.render_mode!r}", UserWarning, stacklevel=2)
            return None
        if not self._started:
            raise RuntimeError("call reset() before render()")
        return self._draw(int(self.render_env))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One image per slot (environment b's frame for its n slots). Draws all B environments:
        slow for large B, prefer ``render()``."""
        if self.render_mode != "rgb_array":
            warnings.warn(f"get_images() needs render_mode='rgb_array', not {self.render_mode!r}",
                          UserWarning, stacklevel=2)
            return [None] * self.num_envs
        frames = [self._draw(b) for b in range(self.batch_size)]
        return [frames[k // self.n_agents] for k in range(self.num_envs)]

    def _draw(self, b: int) -> np.ndarray | None:
        if not 0 <= b < self.batch_size:
            raise IndexError(f"render_env={b} out of range [0, {self.batch_size})")
        return self._draw_world(self.sim, b, self.render_mode or "rgb_array")

    def close(self) -> None:
        self._close_viewer()


class SlotEnds(NamedTuple):
    """How the slots of one ``BatchSim`` step ended (``slot_ends``), (B·n,) arrays."""

    failed: np.ndarray      # the robot failed during this step: terminated, nothing to bootstrap
    truncated: np.ndarray   # the time limit, for every slot that did not fail on this step
    time_limit: bool        # the batch's episodes ended (BatchSim steps them in lockstep)


def slot_ends(res: StepResult) -> SlotEnds:
    """The one end rule of the vector adapters (SB3 and Gymnasium): a robot that fails during a
    step terminates, even when that step is the last one; at the time limit every other slot is
    truncated, the dead slots of earlier failures included."""
    B, n = res.reward.shape
    failed = np.zeros(B * n, dtype=bool) if res.terminated is None else res.terminated.reshape(B * n).copy()
    if not res.truncated.any():
        return SlotEnds(failed, np.zeros(B * n, dtype=bool), False)
    if not res.truncated.all():
        raise RuntimeError("environments of one batch ended on different steps")
    return SlotEnds(failed, ~failed, True)


def _failed_info(obs: np.ndarray) -> dict[str, Any]:
    """The info of a slot whose robot failed this step (a true termination)."""
    return {"terminal_observation": obs, "TimeLimit.truncated": False, "is_success": False, "failed": True}


def _same_options(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    if set(a) != set(b):
        return False
    return all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


def vec_env(config: EnclosingConfig | Mapping[str, Any] | None = None, batch_size: int = 32,
            **kwargs: Any) -> EnclosingVecEnv:
    """``EnclosingVecEnv(config, batch_size, **kwargs)``: B environments as B·n SB3 slots."""
    return EnclosingVecEnv(config, batch_size, **kwargs)
