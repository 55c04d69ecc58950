"""Ray RLlib adapter (needs the ``rllib`` extra; never imported by ``enclosing_env/__init__``).

Why our own ``MultiAgentEnv`` rather than RLlib's ``ParallelPettingZooEnv`` (both exist in the
installed Ray, 2.61): ``MultiAgentEnv`` asks new-API-stack envs for per-agent
``observation_spaces`` / ``action_spaces`` dicts (what ``get_observation_space`` and the vector
env read first), while ``ParallelPettingZooEnv`` sets only the Dict ``observation_space`` /
``action_space`` that ``MultiAgentEnv`` marks "@OldAPIStack" (used through a fallback), builds
``agents``/``possible_agents`` from a ``set`` (so the robot order can differ between worker
processes) and calls ``render(self.render_mode)``. The adapter below is the same thin mapping
with the new-stack attributes, a fixed robot order, per-worker seed streams and optional infos.

    from enclosing_env.rllib import register, ppo_config
    register()                                   # the env is now ENV_ID for RLlib
    algo = ppo_config({"n_agents": 5, "obs_mode": "rl"}, num_env_runners=2).build_algo()
    algo.train()

Shared policy (default): every robot maps to the module ``SHARED_POLICY``. Per-robot policies:
``multi_agent_kwargs(config, per_robot=True)`` — one module per robot, named after it
(``policy_mapping_fn`` = ``per_robot_mapping``); ``RLlibPolicy`` then applies module k to robot k.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from .core.config import EnclosingConfig, action_box
from .env import ENV_ID, EnclosingParallelEnv

DEFAULT_ENV_NAME = ENV_ID  # the same name as in PettingZoo's registry
#: Module id of the policy that all robots share by default.
SHARED_POLICY = "shared"

ConfigLike = EnclosingConfig | Mapping[str, Any] | None


def _as_config(config: ConfigLike) -> EnclosingConfig:
    if isinstance(config, EnclosingConfig):
        return config
    # RLlib hands an EnvContext (a dict subclass carrying worker_index): keep only its items.
    return EnclosingConfig.from_dict(dict(config or {}))


def worker_seed(seed: int, worker_index: int) -> int:
    """The seed an RLlib-built env really uses for ``reset(seed)`` on EnvRunner ``worker_index``.

    RLlib seeds runner i with ``config.seed + i`` and its j-th sub-env with that + j, so runners
    i and i + 1 would replay the same episodes whenever ``num_envs_per_env_runner`` > 1; and the
    plain seeds 0, 1, … are the ones evaluations use. Mixing in the worker index makes every
    (runner, sub-env) stream distinct, and distinct from ``evaluate``'s starts.
    """
    state = np.random.SeedSequence([int(seed), int(worker_index)]).generate_state(2, np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1  # 62 bits, non-negative


class EnclosingMultiAgentEnv(MultiAgentEnv):
    """``EnclosingParallelEnv`` through RLlib's (new API stack) ``MultiAgentEnv`` interface.

    Without a failure model robots never leave mid-episode, so ``agents == possible_agents`` (as
    in RLlib's own PettingZoo wrappers). Episodes end by the time limit: then every robot is
    truncated, ``truncateds["__all__"]`` is True and ``terminateds["__all__"]`` stays False, so
    RLlib bootstraps the value of the last state. With ``failures`` a failed robot is terminated
    (``terminateds[robot] = True``) and leaves ``agents``; the others go on. Built by RLlib (a
    worker index), the env draws from the "train" split of the random streams, disjoint from the
    test sets'; built by hand it is ``parallel_env`` exactly ("test"; ``split=`` to choose).

    Args:
        config: ``EnclosingConfig`` or a dict of its fields (RLlib's ``env_config``).
        infos: pass the env's per-robot info dicts on (False: ``{}``; RLlib stores infos in every
            episode it ships to the learner, and PPO never reads them).
        worker_index: RLlib EnvRunner index, mixed into reset seeds (``worker_seed``); None (a
            plain construction): seeds are used as given, so the env equals ``parallel_env``.
        render_mode: as for ``parallel_env``.
        global_state: each robot's observation becomes ``{"obs": local, "state": global}`` (a
            ``Dict`` space; "state" is ``parallel_env().state()`` flattened, (3n,) float32), so a
            MAPPO-style RLModule can feed "state" to its critic and "obs" alone to its actor.
    """

    def __init__(self, config: ConfigLike = None, *, infos: bool = True, worker_index: int | None = None,
                 render_mode: str | None = None, split: str | None = None, global_state: bool = False) -> None:
        # RLlib-built envs (a worker index) train: "train" streams; a plain construction is
        # parallel_env itself ("test"), unless told otherwise.
        split = split or ("train" if worker_index is not None else "test")
        self.par_env = EnclosingParallelEnv(render_mode=render_mode, config=_as_config(config), split=split)
        self.config = self.par_env.config
        self.possible_agents = list(self.par_env.possible_agents)
        self.agents = list(self.possible_agents)
        self.observation_spaces = dict(self.par_env.observation_spaces)
        self.action_spaces = dict(self.par_env.action_spaces)
        self._global = bool(global_state)
        if self._global:
            n = self.config.n_agents
            state = spaces.Box(np.tile(np.array([-np.inf, -np.inf, -np.pi], np.float32), n),
                               np.tile(np.array([np.inf, np.inf, np.pi], np.float32), n), dtype=np.float32)
            self.observation_spaces = {a: spaces.Dict({"obs": sp, "state": state})
                                       for a, sp in self.observation_spaces.items()}
        super().__init__()
        self.render_mode = render_mode
        self._infos = bool(infos)
        self._worker_index = worker_index

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and self._worker_index is not None:
            seed = worker_seed(seed, self._worker_index)
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return self._with_state(obs), (infos if self._infos else {})

    def step(self, action_dict: Mapping[str, Any]):
        obs, rewards, terminateds, truncateds, infos = self.par_env.step(action_dict)
        # The time limit ends every robot together ("__all__" truncated, so RLlib bootstraps);
        # a failed robot terminates alone (failures=...) and is not asked to act again.
        # A no-op step after the end has no robots: the episode is still over by truncation, and
        # all() of nothing must not turn that into a termination.
        if self.par_env.agents:  # after the time limit the list stays as it was until reset()
            self.agents = list(self.par_env.agents)
        terminateds["__all__"] = bool(terminateds) and all(terminateds.values())
        truncateds["__all__"] = all(truncateds.values()) if truncateds else not self.par_env.agents
        return self._with_state(obs), rewards, terminateds, truncateds, (infos if self._infos else {})

    def _with_state(self, obs: dict[str, Any]) -> dict[str, Any]:
        if not self._global:
            return obs
        state = self.par_env.state().reshape(-1).astype(np.float32)
        return {a: {"obs": o, "state": state} for a, o in obs.items()}

    def render(self) -> np.ndarray | None:
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()

    @property
    def unwrapped_env(self) -> EnclosingParallelEnv:
        """The PettingZoo env underneath."""
        return self.par_env


def make_env(env_config: ConfigLike = None, *, infos: bool = True,
             render_mode: str | None = None, global_state: bool = False) -> EnclosingMultiAgentEnv:
    """The env creator RLlib calls on every EnvRunner: ``env_config`` holds ``EnclosingConfig``
    fields. From RLlib it is an ``EnvContext``, whose ``worker_index`` feeds ``worker_seed``; a
    plain dict gives exactly ``parallel_env(**env_config)``. A module-level function, so it
    pickles by reference; bind the options with ``functools.partial`` (``env_creator``)."""
    from ray.rllib.env.env_context import EnvContext

    worker_index = int(env_config.worker_index or 0) if isinstance(env_config, EnvContext) else None
    return EnclosingMultiAgentEnv(env_config, infos=infos, worker_index=worker_index, render_mode=render_mode,
                                  global_state=global_state)


def env_creator(*, infos: bool = True, render_mode: str | None = None,
                global_state: bool = False) -> Callable[[Any], EnclosingMultiAgentEnv]:
    """A picklable creator (``functools.partial`` of ``make_env``)."""
    return functools.partial(make_env, infos=infos, render_mode=render_mode, global_state=global_state)


def register(name: str = DEFAULT_ENV_NAME, *, infos: bool = True, render_mode: str | None = None,
             global_state: bool = False) -> Callable[[Any], EnclosingMultiAgentEnv]:
    """Register the env with Ray Tune/RLlib under ``name``; returns the creator.

    Call it on the driver (after or before ``ray.init``): Ray stores the pickled creator in the
    cluster, and remote EnvRunners build their envs from ``config.environment(env_config=...)``
    — a plain dict of ``EnclosingConfig`` fields (e.g. ``EnclosingConfig(...).to_dict()``). The
    creator pickles by reference, so every node needs ``enclosing_env`` importable (installed).
    """
    from ray.tune.registry import register_env

    creator = env_creator(infos=infos, render_mode=render_mode, global_state=global_state)
    register_env(name, creator)
    return creator


# ---------------------------------------------------------------------- policies
def shared_mapping(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """``policy_mapping_fn``: every robot uses ``SHARED_POLICY`` (parameter sharing)."""
    return SHARED_POLICY


def per_robot_mapping(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """``policy_mapping_fn``: robot ``robot_k`` uses its own module ``robot_k``."""
    return agent_id


def module_ids(config: ConfigLike, per_robot: bool = False) -> list[str]:
    """The RLModule ids: ``[SHARED_POLICY]``, or one per robot (robot_0 … robot_{n-1})."""
    if not per_robot:
        return [SHARED_POLICY]
    return [f"robot_{i}" for i in range(_as_config(config).n_agents)]


def multi_agent_kwargs(config: ConfigLike, per_robot: bool = False) -> dict[str, Any]:
    """Keyword arguments of ``AlgorithmConfig.multi_agent``: shared policy, or one per robot."""
    return {"policies": set(module_ids(config, per_robot)),
            "policy_mapping_fn": per_robot_mapping if per_robot else shared_mapping}


def ppo_config(config: ConfigLike = None, *, env_name: str = DEFAULT_ENV_NAME, per_robot: bool = False,
               num_env_runners: int = 0, num_envs_per_env_runner: int = 1, hidden: Sequence[int] = (64, 64),
               seed: int | None = None, **training: Any) -> Any:
    """A ``PPOConfig`` on the env registered as ``env_name`` (``register()`` it first), new API
    stack, torch, with a tanh MLP; ``training`` goes to ``PPOConfig.training``."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    cfg = _as_config(config)
    model = DefaultModelConfig(fcnet_hiddens=list(hidden), fcnet_activation="tanh", vf_share_layers=False)
    specs = {mid: RLModuleSpec(model_config=model) for mid in module_ids(cfg, per_robot)}
    algo_config = (
        PPOConfig()
        .environment(env_name, env_config=cfg.to_dict())
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_env_runner)
        .multi_agent(**multi_agent_kwargs(cfg, per_robot))
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=specs))
    )
    if training:
        algo_config = algo_config.training(**training)
    if seed is not None:
        algo_config = algo_config.debugging(seed=seed)
    return algo_config


# ---------------------------------------------------------------------- trained module → Policy
class RLlibPolicy:
    """A trained RLlib RLModule (or several, one per robot) as our ``Policy``.

    ``act(obs (..., obs_dim)) -> (..., 2)`` physical (v, ω). Deterministic: the mean of the
    module's action distribution (``to_deterministic()``). The mean then goes the way RLlib's
    ``NormalizeAndClipActions`` sends it to the env during training — unsquashed from [−1, 1] to
    the env's action-space bounds (``normalize_actions``, RLlib's default) or clipped to them
    (``clip_actions``) — and, when the env used ``action_mode="normalized"``, is scaled by
    ``action_scale`` (default (v̄, ω̄)), as the simulator does. No observation filter is applied:
    train without RLlib obs-normalising connectors (``ppo_config`` adds none).

    With one module per robot, ``obs`` must be (..., n, obs_dim) and module k acts for robot k.
    """

    def __init__(self, modules: Any | Sequence[Any], config: EnclosingConfig, *, normalize_actions: bool = True,
                 clip_actions: bool = False, name: str = "rllib") -> None:
        import torch

        self._torch = torch
        self.modules = list(modules) if isinstance(modules, (list, tuple)) else [modules]
        self.config = config
        self.name = name
        self.normalize_actions = bool(normalize_actions)
        self.clip_actions = bool(clip_actions)
        if len(self.modules) not in (1, config.n_agents):
            raise ValueError(f"got {len(self.modules)} modules: need 1 (shared) or n_agents={config.n_agents}")
        space = EnclosingParallelEnv(config=config).action_spaces["robot_0"]
        self._low, self._high = space.low.astype(np.float64), space.high.astype(np.float64)
        self._scale = (np.array(action_box(config), np.float64)
                       if config.action_mode == "normalized" else None)
        for m in self.modules:
            m.eval()

    @classmethod
    def from_algorithm(cls, algo: Any, config: EnclosingConfig | None = None,
                       module_ids: str | Sequence[str] = SHARED_POLICY, **kwargs: Any) -> RLlibPolicy:
        """From a live ``Algorithm`` (its env config is used when ``config`` is None)."""
        config = config or _as_config(algo.config.env_config)
        ids = [module_ids] if isinstance(module_ids, str) else list(module_ids)
        kwargs.setdefault("normalize_actions", algo.config.normalize_actions)
        kwargs.setdefault("clip_actions", algo.config.clip_actions)
        return cls([algo.get_module(i) for i in ids], config, **kwargs)

    @classmethod
    def from_checkpoint(cls, path: str | Path, config: EnclosingConfig,
                        module_ids: str | Sequence[str] = SHARED_POLICY, **kwargs: Any) -> RLlibPolicy:
        """From an ``Algorithm.save_to_path`` checkpoint: loads only the RLModules (no Ray cluster).
        ``path`` may be relative (RLlib's loader needs an absolute one: it is resolved here)."""
        from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE
        from ray.rllib.core.rl_module.rl_module import RLModule

        root = Path(path).resolve() / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE
        ids = [module_ids] if isinstance(module_ids, str) else list(module_ids)
        return cls([RLModule.from_checkpoint(root / i) for i in ids], config, **kwargs)

    def _mean(self, module: Any, x: np.ndarray) -> np.ndarray:
        from ray.rllib.core.columns import Columns

        torch = self._torch
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.from_numpy(x)})
            dist = module.get_inference_action_dist_cls().from_logits(out[Columns.ACTION_DIST_INPUTS])
            return dist.to_deterministic().sample().numpy().astype(np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(obs, dtype=np.float32)
        if len(self.modules) == 1:
            a = self._mean(self.modules[0], x.reshape(-1, x.shape[-1])).reshape(*x.shape[:-1], 2)
        else:
            if x.ndim < 2 or x.shape[-2] != len(self.modules):
                raise ValueError(f"per-robot modules need obs (..., n={len(self.modules)}, obs_dim), got {x.shape}")
            a = np.stack([self._mean(m, x[..., k, :].reshape(-1, x.shape[-1])).reshape(*x.shape[:-2], 2)
                          for k, m in enumerate(self.modules)], axis=-2)
        if self.normalize_actions:  # RLlib's unsquash_action: [−1, 1] → [low, high], then clip
            a = np.clip(self._low + (a + 1.0) * (self._high - self._low) / 2.0, self._low, self._high)
        elif self.clip_actions:
            a = np.clip(a, self._low, self._high)
        if self._scale is not None:  # the env's normalised action → physical units, as BatchSim does
            a = np.clip(a, -1.0, 1.0) * self._scale
        return a
