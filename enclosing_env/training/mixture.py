"""Training over the world models: a mixture of conditions as one SB3 ``VecEnv``.

A *condition* is a named set of world-model overrides (``TRAIN_CONDITIONS``): the condition
presets of ``core.config.PRESETS`` (``noisy``, ``dropout``, ``moving``, ``actuators``,
``failures``, ``stall``; not ``realistic``, whose actuation delay only the benchmark's test split
has), the ideal world, and a few harder variants
(``noisy_strong`` σ = 0.03, ``noisy_wide`` σ = 0.1, ``moving_walk`` / ``moving_circle`` at
0.3 m/s, ``stall_detect``), and other team sizes and control periods (``team_4``, ``team_8``,
``period_008``, ``period_012``: a group's ``n_agents`` / ``dt``; its slots are its environments
times its own team size). A *mixture* is a list of them: ``parse_conditions("noisy,moving")``,
or a named one (``MIXTURES``, e.g. ``"world"``).

``MixtureVecEnv(config, conditions, num_envs, seed)`` splits the ``num_envs`` environments into
one group per condition (as evenly as ``numpy.array_split`` does; repeat a name to weight it),
each group an ``EnclosingVecEnv`` over ``config`` with that condition's overrides (a failure
time the episode does not reach moves to a third to half-way through it), and
concatenates their slots. Every group draws from the "train" split of the random streams, with
its own root seed (``group_seed``), so no two groups replay each other's episodes and no test
seed replays any of them. Every group has the same observation layout: the union of the
observation groups the conditions ask for (``obs_extras``) is added to every one, so one policy
reads all of them (``mixture_config``). Domain randomisation is therefore per group, not per
episode: a group keeps its condition, and its episodes redraw the starts, noise, target heading
and failure times from the condition's distribution at every reset.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from ..core.config import OBS_EXTRAS, PRESETS, EnclosingConfig
from ..core.sim import check_actions
from ..vector import EnclosingVecEnv

# ``realistic`` is no training condition: its actuation delay is a test-only family of the
# benchmark (experiments.protocol), and no training mixture may contain one.
_PRESET_CONDITIONS = ("noisy", "dropout", "moving", "actuators", "failures", "stall")

#: Named conditions: world-model overrides of a base configuration.
TRAIN_CONDITIONS: dict[str, dict[str, Any]] = {
    "ideal": {},
    **{name: dict(PRESETS[name]) for name in _PRESET_CONDITIONS},
    "noisy_strong": {"sensor_noise": {"d": 0.03, "alpha": 0.03, "psi": 0.03}},
    "noisy_wide": {"sensor_noise": {"d": 0.1, "alpha": 0.1, "psi": 0.1}},
    "moving_walk": {"target_motion": {"kind": "random_walk", "speed": 0.3}, "obs_extras": ("rates",)},
    "moving_circle": {"target_motion": {"kind": "circle", "speed": 0.3}, "obs_extras": ("rates",)},
    "stall_detect": {"failures": {"mode": "stall", "count": 1, "time": (20.0, 30.0), "detect": True}},
    # team sizes and control periods around the default (n = 5, 0.1 s); the benchmark's test-only
    # sizes (3, 12) and period (0.05 s) stay outside every training world
    "team_4": {"n_agents": 4},
    "team_8": {"n_agents": 8},
    "period_008": {"dt": 0.08},
    "period_012": {"dt": 0.12},
}

#: Named mixtures (``--conditions NAME``).
MIXTURES: dict[str, tuple[str, ...]] = {
    # one of each world-model family, with the stronger noise and the wandering target added
    "world": ("ideal", "noisy", "noisy_strong", "noisy_wide", "dropout", "moving", "moving_walk", "actuators",
              "failures", "stall_detect"),
    # sensing only
    "sensing": ("ideal", "noisy", "noisy_strong", "dropout"),
    # the benchmark's train tasks (experiments.protocol, EnclosingBench-v1), one group each
    "protocol_train": ("ideal", "noisy_strong", "dropout", "moving", "moving_walk", "actuators", "failures",
                       "stall_detect"),
    # broad domain randomisation: the train tasks, three noise levels, two more team sizes and
    # two more control periods (the recurrent policy's mixture)
    "broad": ("ideal", "noisy", "noisy_strong", "noisy_wide", "dropout", "moving", "moving_walk", "actuators",
              "failures", "stall_detect", "team_4", "team_8", "period_008", "period_012"),
}


def parse_conditions(spec: str | Sequence[str]) -> tuple[str, ...]:
    """Condition names from ``"a,b,c"`` (or a list), or a named mixture. ``ValueError`` naming
    the offending value and listing the valid ones."""
    if isinstance(spec, str):
        if spec in MIXTURES:
            return MIXTURES[spec]
        names = [s.strip() for s in spec.split(",")]
    else:
        names = [str(s).strip() for s in spec]
    if not names or any(not s for s in names):
        raise ValueError(f"conditions={spec!r} is invalid: give a mixture name {sorted(MIXTURES)} or "
                         f"comma-separated condition names from {sorted(TRAIN_CONDITIONS)}")
    bad = [s for s in names if s not in TRAIN_CONDITIONS]
    if bad:
        raise ValueError(f"condition {bad[0]!r} is unknown: choose from {sorted(TRAIN_CONDITIONS)} "
                         f"or a mixture {sorted(MIXTURES)}")
    return tuple(names)


def union_extras(config: EnclosingConfig, conditions: Iterable[str]) -> tuple[str, ...]:
    """The observation groups of ``config`` and of every condition, in the canonical order."""
    want = set(config.obs_extras)
    for c in conditions:
        want |= set(TRAIN_CONDITIONS[c].get("obs_extras", ()))
    return tuple(g for g in OBS_EXTRAS if g in want)


def mixture_config(config: EnclosingConfig, conditions: Iterable[str]) -> EnclosingConfig:
    """``config`` with the union of the conditions' observation groups (the layout every group
    of the mixture shares, and the one a policy trained on it reads)."""
    conditions = tuple(conditions)
    extras = union_extras(config, conditions)
    return config.replace(obs_extras=extras) if extras != config.obs_extras else config


def condition_config(config: EnclosingConfig, name: str, extras: tuple[str, ...] | None = None) -> EnclosingConfig:
    """``config`` under condition ``name`` (its world-model fields replaced), with ``extras`` as
    the observation groups (default: ``config``'s and the condition's)."""
    if name not in TRAIN_CONDITIONS:
        raise ValueError(f"condition {name!r} is unknown: choose from {sorted(TRAIN_CONDITIONS)}")
    ov = dict(TRAIN_CONDITIONS[name])
    ov.pop("obs_extras", None)
    ex = union_extras(config, [name]) if extras is None else tuple(extras)
    fl = ov.get("failures")
    if fl is not None and isinstance(fl.get("time"), tuple) and fl["time"][1] > config.episode_time:
        # a window the episode would not cover (a config refuses it): a third to half-way through it instead
        ov["failures"] = {**fl, "time": (config.episode_time / 3.0, config.episode_time / 2.0)}
    return config.replace(obs_extras=ex, **ov)


def group_seed(seed: int, group: int) -> int:
    """Root seed of group ``group`` of a mixture trained with ``seed``: distinct for every
    (seed, group) with group < 1000, and in the "train" split like every training stream."""
    return int(seed) * 1000 + int(group)


class MixtureVecEnv(VecEnv):
    """Several ``EnclosingVecEnv`` groups, one per condition, as one ``VecEnv`` (slots concatenated
    in group order). See the module docstring."""

    def __init__(self, config: EnclosingConfig, conditions: Sequence[str], num_envs: int = 32,
                 seed: int | None = 0) -> None:
        conditions = parse_conditions(list(conditions))
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < len(conditions):
            raise ValueError(f"num_envs={num_envs!r} is invalid: a mixture of {len(conditions)} conditions needs "
                             f"at least {len(conditions)} environments (one group each)")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed={seed!r} is invalid: must be None or an integer >= 0")
        self.conditions = conditions
        self.config = mixture_config(config, conditions)
        sizes = [len(a) for a in np.array_split(np.arange(int(num_envs)), len(conditions))]
        self.group_sizes = tuple(sizes)
        self.envs = [EnclosingVecEnv(condition_config(self.config, c, self.config.obs_extras), batch_size=b,
                                     seed=None if seed is None else group_seed(seed, g))
                     for g, (c, b) in enumerate(zip(conditions, sizes))]
        first = self.envs[0]
        self.n_agents = first.n_agents
        self._bounds = np.cumsum([0] + [e.num_envs for e in self.envs])
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)
        self.render_mode = None
        self._actions: np.ndarray | None = None

    def group_of(self, slot: int) -> int:
        """The group (condition index) of a slot."""
        return int(np.searchsorted(self._bounds, slot, side="right") - 1)

    def reset(self) -> np.ndarray:
        obs = np.concatenate([e.reset() for e in self.envs])
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        # One check of the whole array before any group steps (a bad slot in a later group
        # must not leave the earlier groups a step ahead).
        a = check_actions(self._actions, (self.num_envs, 2), axes=("slot",), layout="(slots, (v, ω))",
                          ignore=np.concatenate([e.dead_slots() for e in self.envs]))
        obs, rew, done, infos = [], [], [], []
        for e, lo, hi in zip(self.envs, self._bounds[:-1], self._bounds[1:]):
            e.step_async(a[lo:hi])
            o, r, d, i = e.step_wait()
            obs.append(o)
            rew.append(r)
            done.append(d)
            infos.extend(i)
        return np.concatenate(obs), np.concatenate(rew), np.concatenate(done), infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        out: list[int | None] = []
        for g, e in enumerate(self.envs):
            out += list(e.seed(None if seed is None else group_seed(seed, g)))
        return out

    def _split(self, indices: VecEnvIndices) -> list[tuple[int, list[int]]]:
        if indices is None:
            idx = list(range(self.num_envs))
        elif isinstance(indices, (int, np.integer)):
            idx = [int(indices)]
        else:
            idx = [int(i) for i in indices]
        bad = [i for i in idx if not 0 <= i < self.num_envs]
        if bad:
            raise IndexError(f"slot indices {bad} out of range [0, {self.num_envs})")
        return [(self.group_of(i), [i - int(self._bounds[self.group_of(i)])]) for i in idx]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(self._split(indices))
        return [self.envs[g].get_attr(attr_name, k)[0] for g, k in self._split(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if indices is not None and len(set(int(i) for i in np.atleast_1d(indices))) != self.num_envs:
            raise ValueError("set_attr applies to every slot of a mixture (indices=None)")
        for e in self.envs:
            e.set_attr(attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return [self.envs[g].env_method(method_name, *method_args, indices=k, **method_kwargs)[0]
                for g, k in self._split(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._split(indices))

    def close(self) -> None:
        for e in self.envs:
            e.close()

    def render(self, mode: str | None = None) -> None:  # pragma: no cover - not drawn
        return None

    def get_images(self) -> Sequence[None]:  # pragma: no cover - not drawn
        return [None] * self.num_envs


def describe(conditions: Sequence[str], sizes: Sequence[int]) -> list[dict[str, Any]]:
    """The mixture as recorded in a run's config.json: one entry per group."""
    return [{"condition": c, "envs": int(b), "overrides": _jsonable(TRAIN_CONDITIONS[c])}
            for c, b in zip(conditions, sizes)]


def _jsonable(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    return v
