"""A native TorchRL ``EnvBase`` over the batched core: ``EnclosingTorchRLEnv(config, batch_size=B)``.

Install the optional extra first (``pip install -e .[torchrl]``, after torch==2.13.0).

Layout (``batch_size=[B]``, one agent group ``"robots"`` of shape [B, n]):

* ``("robots", "observation")`` [B, n, obs_dim] float32: each robot's local observation
  (``enclosing_env.layout(obs_mode)``; Unbounded, since some fields have infinite bounds).
* ``("robots", "action")`` [B, n, 2] float32, Bounded: [−1, 1]² (normalised, the default here
  as for the SB3 adapter) or the physical box when ``action_mode="physical"``. A wrong shape,
  NaN/inf for a live robot, or a bool, complex or other non-real dtype raises ``ValueError``
  before anything is stepped (``core.sim.check_actions``, the check of every adapter); a failed
  robot's action is ignored.
* ``("robots", "reward")`` [B, n, 1] float32.
* ``("robots", "done" | "terminated" | "truncated")`` [B, n, 1] bool: per robot. A robot that
  failed (``failures=...``) is terminated from its failure on (no bootstrap); truncated is the
  time limit. ``"done" | "terminated" | "truncated"`` [B, 1] at the root: per environment
  (terminated: every robot failed; truncated: the time limit). TorchRL's partial resets use the
  root ``"_reset"`` only, so an environment is reset when its episode ends, not when one robot
  fails (PettingZoo's agent death; the failed robot observes zeros and earns 0).
* ``("robots", "mask")`` [B, n] bool: robots still alive.
* ``"state"`` [B, 3n] float32: the global state (x, y, θ) of every robot, robot-major — the
  PettingZoo ``state()`` flattened, for centralised critics (MAPPO); actors keep the local
  ``("robots", "observation")``.
* ``("robots", "info", k)`` [B, n]: the per-robot infos of the PettingZoo env as numbers
  (y_e, theta_e, psi_minus, psi_plus, in_range, has_neighbour, action_clipped, clip_count);
  ``("info", k)`` [B] / [B, 2]: the team's (time, n_alive, target, spacing_error, y_error,
  theta_error, all_in_range, formation_holds, formation_holds_fine, min_distance — ``inf``
  when n = 1). All are the truth (``BatchSim.goal``) as in the other adapters.

Random streams: the "train" split by default (``split=``), as every training adapter.
``set_seed(s)`` makes the next reset start episodes 0 … B−1 of root seed s; later resets take
the next episode indices of that sequence (so episode starts depend only on (seed, index)).

Per-environment resets. ``BatchSim`` resets all B environments at once; this adapter keeps its
own ``SimState`` (the pure ``core.step.reset`` / ``core.step.step`` that ``BatchSim`` wraps) and
a step counter per environment. A reset with a partial ``"_reset"`` mask runs
``core.step.reset`` for fresh episode indices of the masked rows only and splices those rows
into the state (every per-environment array of the record; the failure instants are shifted
by the batch's step counter so they stay relative to the new episode's start; the blocks of
per-step random draws are dropped, so the next step redraws them from each row's episode
streams). A spliced episode draws its start exactly as that episode index always does; its
per-step noise comes from its own streams but at the batch's step index, so it is a valid
episode, not a bit-identical replay. A moving target's motion is parametrised by the batch's
time, so partial resets are refused with a moving target (full resets work). Without partial
resets every episode is bit for bit ``BatchSim``'s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from .actions import ActionScaler
from .core import step as core_step
from .core.config import EnclosingConfig, safe_repr
from .core.observation import layout_for
from .core.sim import check_actions, check_seed
from .core.state import SimState
from .core.streams import SPLITS, root_entropy
from .vector import vec_config

GROUP = "robots"
#: Per-robot info entries: name -> dtype.
ROBOT_INFO = {"y_e": torch.float32, "theta_e": torch.float32, "psi_minus": torch.float32,
              "psi_plus": torch.float32, "in_range": torch.bool, "has_neighbour": torch.bool,
              "action_clipped": torch.bool, "clip_count": torch.int64}
#: Team info entries: name -> (dtype, trailing shape).
TEAM_INFO = {"time": (torch.float32, ()), "n_alive": (torch.int64, ()), "target": (torch.float32, (2,)),
             "spacing_error": (torch.float32, ()), "y_error": (torch.float32, ()),
             "theta_error": (torch.float32, ()), "all_in_range": (torch.bool, ()),
             "formation_holds": (torch.bool, ()), "formation_holds_fine": (torch.bool, ()),
             "min_distance": (torch.float32, ())}
_NP = {torch.float32: np.float32, torch.bool: np.bool_, torch.int64: np.int64}


class EnclosingTorchRLEnv(EnvBase):
    """B enclosing tasks as one batched TorchRL environment (see the module docstring).

    Args:
        config, preset, **fields: as ``EnclosingVecEnv`` (normalised actions unless chosen).
        batch_size: B (an int) or ``[B]`` (a one-element list, tuple or ``torch.Size``); any other
            form (``[]``, ``[2, 3]``, a bool, a float) raises ``ValueError``.
        split: the random streams' family ("train" by default).
        info: include the ``info`` entries (default True; False saves ~20 % of a step).
        seed: root seed of the first reset (same as ``set_seed(seed)``).
        device: torch device of the tensors (the simulation runs in numpy on the CPU).
    """

    batch_locked = True

    def __init__(self, config: EnclosingConfig | Mapping[str, Any] | None = None, batch_size: Any = 32, *,
                 split: str = "train", info: bool = True, seed: int | None = None,
                 device: Any = None, preset: str | None = None, **fields: Any) -> None:
        B = _batch_count(batch_size)
        if split not in SPLITS:
            raise ValueError(f"split={split!r} is invalid: must be one of {SPLITS}")
        super().__init__(device=device, batch_size=torch.Size([int(B)]))
        self.config = vec_config(config, preset, **fields)
        self._plan = core_step.make_plan(self.config)
        self.B, self.n = int(B), self.config.n_agents
        self.split = split
        self.info = bool(info)
        self.obs_dim = layout_for(self.config).dim
        self._scaler = ActionScaler(self.config)
        self._root: int | None = None
        self._next_episode = 0
        self.world: SimState | None = None
        self.elapsed = np.zeros(self.B, np.int64)   # control steps since each environment's reset
        self.clip_count = np.zeros((self.B, self.n), np.int64)
        self._make_specs()
        if seed is not None:
            self._set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, n, dev = self.B, self.n, self.device
        c = self.config
        if c.action_mode == "normalized":
            low, high = -torch.ones(B, n, 2), torch.ones(B, n, 2)
        else:
            bound = torch.tensor([c.v_max, c.omega_max], dtype=torch.float32)
            low, high = -bound.expand(B, n, 2), bound.expand(B, n, 2)
        self.action_spec = Composite(
            {GROUP: Composite({"action": Bounded(low, high, shape=(B, n, 2), dtype=torch.float32, device=dev)},
                              shape=(B, n))}, shape=(B,))
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=(B, n, 1), dtype=torch.float32, device=dev)},
                              shape=(B, n))}, shape=(B,))
        names = ("done", "terminated", "truncated")
        flags = {k: Unbounded(shape=(B, n, 1), dtype=torch.bool, device=dev) for k in names}
        root_flags = {k: Unbounded(shape=(B, 1), dtype=torch.bool, device=dev) for k in names}
        self.done_spec = Composite({**root_flags, GROUP: Composite(flags, shape=(B, n))}, shape=(B,))
        robots: dict[str, Any] = {
            "observation": Unbounded(shape=(B, n, self.obs_dim), dtype=torch.float32, device=dev),
            "mask": Unbounded(shape=(B, n), dtype=torch.bool, device=dev),
        }
        root: dict[str, Any] = {"state": Unbounded(shape=(B, 3 * n), dtype=torch.float32, device=dev)}
        if self.info:
            robots["info"] = Composite({k: Unbounded(shape=(B, n), dtype=dt, device=dev)
                                        for k, dt in ROBOT_INFO.items()}, shape=(B, n))
            root["info"] = Composite({k: Unbounded(shape=(B, *s), dtype=dt, device=dev)
                                      for k, (dt, s) in TEAM_INFO.items()}, shape=(B,))
        self.observation_spec = Composite({GROUP: Composite(robots, shape=(B, n)), **root}, shape=(B,))

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        seed = check_seed(seed)
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**63))
        self._root, self._next_episode = seed, 0
        self.world = None  # the next reset starts the seeded sequence for every environment

    def _episodes(self, k: int) -> np.ndarray:
        if self._root is None:
            self._set_seed(None)
        ids = np.arange(self._next_episode, self._next_episode + k, dtype=np.int64)
        self._next_episode += k
        return ids

    # ------------------------------------------------------------------ reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.B).cpu().numpy().astype(bool)
        if self.world is None or mask is None or mask.all():
            ids = self._episodes(self.B)
            self.world, first = core_step.reset(self.config, root_entropy(self._root, self.split), ids, plan=self._plan)
            self.elapsed[:] = 0
            self.clip_count[:] = 0
            self._obs, self._goal, self._team = first.obs, first.goal, first.team
            self._clipped = np.zeros((self.B, self.n), bool)
        elif mask.any():
            self._reset_rows(np.flatnonzero(mask))
        return self._output(None, self._obs, truncated=self.elapsed >= self.config.n_steps)

    def _reset_rows(self, rows: np.ndarray) -> None:
        if self.config.target_motion.moving:
            raise NotImplementedError("partial resets are not supported with a moving target (its motion is "
                                      "parametrised by the batch's time): reset every environment at once")
        ids = self._episodes(len(rows))
        new, first = core_step.reset(self.config, root_entropy(self._root, self.split), ids, plan=self._plan)
        old = self.world
        s, k = old.steps, self.config.substeps
        fail_step = np.where(new.fail_step > 0, new.fail_step + s * k, new.fail_step)
        new = dataclasses.replace(new, fail_step=fail_step)
        self.world = _splice(old, new, rows)
        self.elapsed[rows] = 0
        self.clip_count[rows] = 0
        self._clipped = self._clipped.copy()
        self._clipped[rows] = False
        obs = self._obs.copy()
        obs[rows] = first.obs
        self._obs = obs
        self._goal = _splice(self._goal, first.goal, rows)
        self._team = _splice(self._team, first.team, rows)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        a = check_actions(tensordict.get((GROUP, "action")).detach().cpu().numpy(), (self.B, self.n, 2),
                          what=f"action {(GROUP, 'action')}", ignore=~self.world.alive)
        physical, pre = self._scaler.to_physical(a)
        self.world, res = core_step.step(self.config, self.world, physical, self._plan)
        clipped = res.clipped if pre is None else res.clipped | pre
        self.clip_count += clipped
        self.elapsed += 1
        self._obs, self._goal, self._team, self._clipped = res.obs, res.goal, res.team, clipped
        return self._output(res.reward, res.obs, truncated=self.elapsed >= self.config.n_steps)

    def _output(self, reward: np.ndarray | None, obs: np.ndarray, truncated: np.ndarray) -> TensorDictBase:
        B, n = self.B, self.n
        w = self.world
        alive = w.alive
        dead = ~alive
        trunc_env = torch.from_numpy(truncated.reshape(B, 1))
        term_env = torch.from_numpy(dead.all(axis=1).reshape(B, 1))
        term = torch.from_numpy(dead.reshape(B, n, 1))
        trunc = trunc_env.reshape(B, 1, 1).expand(B, n, 1)
        robots: dict[str, Any] = {
            "observation": torch.from_numpy(obs),
            "mask": torch.from_numpy(alive.copy()),
            "terminated": term, "truncated": trunc, "done": term | trunc,
        }
        if reward is not None:
            robots["reward"] = torch.from_numpy(reward.astype(np.float32).reshape(B, n, 1))
        out: dict[str, Any] = {
            "state": torch.from_numpy(w.robots.reshape(B, 3 * n).astype(np.float32)),
            "terminated": term_env, "truncated": trunc_env, "done": term_env | trunc_env,
        }
        if self.info:
            ri, ti = self._infos()
            robots["info"] = TensorDict(ri, batch_size=(B, n))
            out["info"] = TensorDict(ti, batch_size=(B,))
        out[GROUP] = TensorDict(robots, batch_size=(B, n))
        td = TensorDict(out, batch_size=self.batch_size)
        return td if self.device is None or self.device.type == "cpu" else td.to(self.device)

    def _infos(self) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        g, t, w = self._goal, self._team, self.world
        robot = {"y_e": g.y_e, "theta_e": g.theta_e, "psi_minus": g.sep.psi_minus, "psi_plus": g.sep.psi_plus,
                 "in_range": g.in_range, "has_neighbour": g.sep.has_neighbour, "action_clipped": self._clipped,
                 "clip_count": self.clip_count}
        team = {"time": self.elapsed * self.config.dt, "n_alive": w.alive.sum(axis=1), "target": w.target.pos,
                "spacing_error": t.spacing_error, "y_error": t.y_error, "theta_error": t.theta_error,
                "all_in_range": t.all_in_range, "formation_holds": t.holds, "formation_holds_fine": t.holds_fine,
                "min_distance": t.min_distance}
        ri = {k: torch.from_numpy(np.array(robot[k], dtype=_NP[dt])) for k, dt in ROBOT_INFO.items()}
        ti = {k: torch.from_numpy(np.array(np.broadcast_to(team[k], (self.B, *s)), dtype=_NP[dt]))
              for k, (dt, s) in TEAM_INFO.items()}
        return ri, ti

    # ------------------------------------------------------------------ views
    @property
    def n_agents(self) -> int:
        return self.n


def _batch_count(batch_size: Any) -> int:
    """B from ``batch_size``: an integer >= 1 or a one-element sequence of one (``[B]``,
    ``(B,)``, ``torch.Size([B])``): the environment has exactly one batch dimension."""
    value = batch_size
    if isinstance(batch_size, (list, tuple)):  # torch.Size is a tuple
        if len(batch_size) != 1:
            raise ValueError(f"batch_size={safe_repr(batch_size)} is invalid: this environment has one batch "
                             f"dimension, so give B or [B] (got {len(batch_size)} dimensions)")
        value = batch_size[0]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"batch_size={safe_repr(batch_size)} is invalid: must be an integer B >= 1 or [B]")
    return int(value)


def _splice(old: Any, new: Any, rows: np.ndarray) -> Any:
    """``old`` (a frozen dataclass of arrays with a leading batch axis, possibly nested) with rows
    ``rows`` replaced by ``new``'s rows 0 … len(rows)−1. Scalars, roots and dicts are kept from
    ``old``, except the blocks of per-step draws, which are dropped (redrawn at the next step)."""
    B = old.robots.shape[0] if isinstance(old, SimState) else None
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(old):
        a, b = getattr(old, f.name), getattr(new, f.name)
        if f.name == "blocks":
            changes[f.name] = {}
        elif dataclasses.is_dataclass(a) and b is not None:
            changes[f.name] = _splice(a, b, rows)
        elif isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.ndim >= 1 and (
                B is None or a.shape[0] == B):
            out = a.copy()
            out[rows] = b
            changes[f.name] = out
    return dataclasses.replace(old, **changes)


def torchrl_env(config: EnclosingConfig | Mapping[str, Any] | None = None, batch_size: int = 32,
                **kwargs: Any) -> EnclosingTorchRLEnv:
    """``EnclosingTorchRLEnv(config, batch_size, **kwargs)``."""
    return EnclosingTorchRLEnv(config, batch_size, **kwargs)
