"""PettingZoo adapter: ``EnclosingParallelEnv`` over ``BatchSim`` with B = 1."""

from __future__ import annotations

import functools
import inspect
import math
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from . import reference
from .actions import ActionScaler
from .core.config import EnclosingConfig, safe_repr, validate_states
from .core.observation import layout_for
from .core.reward import REWARD_COMPONENTS
from .core.sim import BatchSim, StepResult, check_actions
from .render.mixin import ViewerMixin

#: The one name of the environment: PettingZoo's registry, ``metadata["name"]`` and RLlib's registry.
ENV_ID = "enclosing/TargetEnclosing-v1"
RESET_OPTIONS = ("initial_state",)


def warn_unknown_reset_options(options: Mapping[Any, Any], stacklevel: int = 3) -> None:
    """Unknown reset options are ignored with a warning, by every adapter alike (PettingZoo's
    API test passes foreign options, so refusing them would fail it)."""
    unknown = sorted(set(options) - set(RESET_OPTIONS), key=repr)  # keys of any type
    if unknown:
        warnings.warn(f"ignoring unknown reset option(s) {unknown}: known are {list(RESET_OPTIONS)}",
                      UserWarning, stacklevel=stacklevel)


def robot_spaces(config: EnclosingConfig) -> tuple[spaces.Box, spaces.Box]:
    """One robot's observation and action spaces (float32), from the config: the observation
    layout's bounds, and the physical box [−v̄, v̄] × [−ω̄, ω̄] or [−1, 1]² when normalised."""
    lay = layout_for(config)
    obs_space = spaces.Box(np.array(lay.low, np.float32), np.array(lay.high, np.float32), dtype=np.float32)
    if config.action_mode == "normalized":
        return obs_space, spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    bound = np.array([config.v_max, config.omega_max], np.float32)
    return obs_space, spaces.Box(-bound, bound, dtype=np.float32)


@functools.lru_cache(maxsize=8)
def _record_maker(keys: tuple[str, ...]) -> Callable[..., dict[str, Any]]:
    """A function of len(keys) values returning the dict {keys[k]: values[k]}: a dict display
    compiled once for these keys, about twice as fast as ``dict(zip(keys, values))`` (the
    per-robot ``reward_components`` of every step's infos). Keys are identifiers from the code
    (``REWARD_COMPONENTS``), never user input."""
    if not all(isinstance(k, str) and k.isidentifier() for k in keys):
        return lambda *values: dict(zip(keys, values))
    args = ", ".join(f"_{k}" for k in range(len(keys)))
    body = ", ".join(f"{key!r}: _{k}" for k, key in enumerate(keys))
    return eval(f"lambda {args}: {{{body}}}")  # noqa: S307 - a dict display over fixed identifiers


class EnclosingParallelEnv(ViewerMixin, ParallelEnv):
    """Cooperative target enclosing (Lan, Yan & Lin 2010): n unicycles must circle a target
    clockwise on the circle of radius R, evenly spaced, each from local measurements only.

    ## Dynamics
    Unicycles, eq. (1): ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, |v| ≤ v̄, |ω| ≤ ω̄ (v may be negative).
    Inputs are held over the control period ``dt`` and integrated exactly (a circular arc).

    ## Observation space (per robot, float32, ``Box``; layout ``enclosing_env.layout(obs_mode)``)
    y_e = d_i0 − R and θ_e = wrap(−α_i0 − π/2) follow from d_i0, α_i0 (docs/model.md).

@OBSERVATION@

    ## Action space (per robot, ``Box`` of shape (2,))

@ACTION@

    A finite action outside the box is clipped (physical saturation) and counted in
    ``infos[agent]["action_clipped"]`` / ``["clip_count"]``. NaN/inf, a wrong shape, a non-real
    dtype or a bool, or a missing/unknown robot raises ``ValueError`` naming the robot; nothing
    is stepped.

    ## Reward (per robot): r_i = Σ_k w_k · component_k, each component in [−1, 1]
    All components are reported in ``infos[agent]["reward_components"]``; the weights are the
    ``reward_weights`` field (a ``RewardWeights`` or a dict of some of its fields).

@REWARD@

    ## Starting state
    ``init``: "in_range" (uniform by area in r0 ≤ d ≤ 2R, headings uniform; default), "square"
    (uniform in an L×L square about the target, outside Z0), "paper" (Section 5's five states),
    "given" (``initial_state``), or ``reset(options={"initial_state": (n, 3) array})``.

    ## Episode end
    Truncation at ``max_time`` seconds (default 60) or ``max_cycles`` steps: then every robot is
    truncated and ``agents`` becomes []. Without a failure model no robot terminates. With
    ``failures`` (docs/world_models.md) a robot that vanishes or stalls terminates
    (``terminations[agent] = True``) and leaves ``agents`` (PettingZoo's agent death); the others
    go on and must form around the target at 2π/n_alive.

    ## Global state (centralised critics)
    ``state()`` is the (n, 3) float64 array of every robot's (x, y, θ) in ``possible_agents``
    order, with ``state_space`` its Box; it is for a centralised critic (MAPPO), never an actor's
    input (the robots act on their local observations). The other adapters expose the same
    state: ``EnclosingVecEnv.state()`` (B, n, 3), TorchRL's ``"state"`` key (B, 3n), RLlib's
    ``global_state=True`` option.

    ## World models (all off by default: the paper's ideal world, bit for bit)
    ``physics_dt`` (safety metrics at physics resolution), ``target_motion`` (static, constant,
    random_walk, circle, evasive), ``sensor_noise`` (σ on distances, bearings, ψ±; dropout),
    ``actuator_noise`` (relative σ, delay, heterogeneous bounds), ``failures`` (vanish, stall),
    ``obs_extras`` ("rates", "age", "nearest", "neighbours"): each a dict of its fields, or a
    preset ("noisy", "dropout", "moving", "actuators", "failures", "stall", "realistic"). Rewards,
    metrics and infos use the truth (``env.sim.goal``); the robots observe ``env.sim.observed``.

    ## Infos
    ``infos[agent]``: y_e, theta_e, psi_minus, psi_plus, in_range, has_neighbour (the truth;
    θ_e in the target's frame), reward_components, action_clipped, clip_count, ``failed`` (only
    once a robot failed), and ``"team"`` — the same dict for every robot — with the episode
    quantities of docs/metrics.md: time, n_alive, target (its position), spacing_error (e_ψ),
    y_error (max|y_e|), theta_error (max|θ_e|), all_in_range, formation_holds (tol),
    formation_holds_fine (tol_fine), min_distance (the minimum pairwise distance over the last
    control period at physics resolution; ``None`` when n = 1).

    ## Arguments
    ``parallel_env(render_mode=None, *, preset=None, config=None, split="test", **fields)`` where
    fields are ``EnclosingConfig``'s (``help(enclosing_env.EnclosingConfig)``; defaults:
    ``EnclosingConfig().to_dict()``, ``enclosing-env info`` prints them). ``preset="paper"`` is
    Section 5 exactly (dt = 0.01). ``split`` names the family of random streams the seeds index
    ("test", "train", "validation"; docs/world_models.md).
    """

    metadata = {
        "name": ENV_ID,
        "render_modes": ["human", "rgb_array"],
        "is_parallelizable": True,
        "render_fps": 20,
    }

    def __init__(self, render_mode: str | None = None, *, split: str = "test", **kwargs: Any) -> None:
        self.config = EnclosingConfig.from_kwargs(**kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is invalid: must be None or one of "
                             f"{self.metadata['render_modes']}")
        self.render_mode = render_mode
        c = self.config
        self.possible_agents = [f"robot_{i}" for i in range(c.n_agents)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._n = c.n_agents
        self._agent_set = frozenset(self.possible_agents)  # ``actions.keys() ==`` it: one C-level check
        self._pairs = c.n_agents > 1
        self._sim = BatchSim(c, batch_size=1, split=split)
        self._scaler = ActionScaler(c)
        obs_space, act_space = robot_spaces(c)
        # One object per robot, returned on every call (PettingZoo expects identity).
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        self.state_space = spaces.Box(
            np.tile(np.array([-np.inf, -np.inf, -np.pi]), (c.n_agents, 1)),
            np.tile(np.array([np.inf, np.inf, np.pi]), (c.n_agents, 1)), dtype=np.float64)
        self._last: StepResult | None = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    @property
    def sim(self) -> BatchSim:
        """The underlying BatchSim (B = 1)."""
        return self._sim

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        initial = None
        if options is not None:
            if not isinstance(options, Mapping):
                raise ValueError(f"options={safe_repr(options)} is invalid: must be a dict")
            warn_unknown_reset_options(options)
            initial = options.get("initial_state")
            if initial is not None:  # (n, 3) only (BatchSim would also take (B, n, 3)); any input
                initial = validate_states(initial, self.config.n_agents, "initial_state")
        obs = self._sim.reset(seed=seed, initial_state=initial)[0]
        alive = self._sim.alive[0]
        self.agents = self.possible_agents[:] if alive.all() else [
            a for a in self.possible_agents if alive[self._index[a]]]  # a failure at t = 0
        self._last = None
        infos = self._infos(None, self.agents)
        if self.render_mode == "human":
            self.render()
        return {a: obs[self._index[a]] for a in self.agents}, infos

    def step(self, actions: Mapping[str, Any]):
        acting = self.agents
        if not acting:
            if actions:
                raise ValueError("the episode is over (all robots truncated): call reset() "
                                 f"before stepping; got actions for {safe_repr(list(actions))}")
            return {}, {}, {}, {}, {}
        physical, pre = self._scaler.to_physical(self._parse_actions(actions))
        res = self._sim.step(physical, validated=True, pre_clipped=pre)
        self._last = res
        obs = res.obs[0]
        rew = res.reward[0].tolist()
        died = res.terminated[0].tolist()
        done = bool(res.truncated[0])
        if len(acting) == self._n:
            observations = dict(zip(acting, obs))  # iterating rows gives the same views as obs[i]
            rewards = dict(zip(acting, rew))
            terminations = dict(zip(acting, died))
        else:
            index = self._index
            observations = {a: obs[index[a]] for a in acting}
            rewards = {a: rew[index[a]] for a in acting}
            terminations = {a: died[index[a]] for a in acting}
        truncations = dict.fromkeys(acting, done)
        infos = self._infos(res, acting)
        if done:
            self.agents = []
        elif True in died:  # PettingZoo's agent death: a failed robot leaves the team
            self.agents = [a for a in acting if not died[self._index[a]]]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _parse_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        """(1, n, 2) float64 actions after one validation pass (failed robots: zero); ValueError
        naming the robot and the value otherwise, before anything is stepped."""
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: (v, omega)}}, got {type(actions).__name__}")
        live = self.agents
        full = len(live) == self._n
        if full and actions.keys() == self._agent_set:  # the common case, in one comparison
            fast = self._stack_actions(actions)
            if fast is not None:
                return fast
        elif len(actions) != len(live) or any(a not in self._index for a in actions) or (
                not full and any(a not in live for a in actions)):
            missing = [a for a in live if a not in actions]
            unknown = [a for a in actions if a not in live]
            raise ValueError(f"actions must name every active robot exactly once: missing {missing}, "
                             f"unknown or inactive {unknown}")
        out = np.zeros((1, self._n, 2))  # failed robots: zero (they cannot act)
        for agent in live:
            out[0, self._index[agent]] = self.check_action(agent, actions[agent])
        return out

    def check_action(self, agent: str, a: Any) -> np.ndarray:
        """One robot's action as a (2,) real, finite float64 array (``core.sim.check_actions``,
        the check of every adapter); ``ValueError`` naming the robot otherwise."""
        if type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (2,) and math.isfinite(a[0]) \
                and math.isfinite(a[1]):
            return a  # what policies give (the AEC checks every call): the same answer, sooner
        return check_actions(a, (2,), what=f"action for {agent}", axes=(), layout="(v, omega)")

    def _stack_actions(self, actions: Mapping[str, Any]) -> np.ndarray | None:
        """(1, n, 2) actions in one call when every action is a real (2,) ndarray and all are
        finite (what policies and samplers give); None sends the input through the per-robot
        checks of ``_parse_actions``, which find the culprit and word the error."""
        vals = [actions[a] for a in self.possible_agents]
        for v in vals:
            if type(v) is not np.ndarray or v.dtype.kind not in "fiu" or v.shape != (2,):
                return None
        out = np.array(vals, dtype=np.float64)  # the same casts as assigning row by row
        # A finite sum means every entry is finite (NaN and ±inf propagate); a sum that
        # overflows from finite entries only sends the input down the exact per-robot path.
        if not math.isfinite(out.sum()):
            return None
        return out.reshape(1, self._n, 2)

    def _infos(self, res: StepResult | None, agents: list[str] | None = None) -> dict[str, dict[str, Any]]:
        sim = self._sim
        m, t = sim.goal, sim.team  # the truth that judges the team (target frame, alive robots)
        alive = sim.alive[0].tolist()
        n_alive = sum(alive)
        tx, ty = sim.target_position[0].tolist()
        team = {
            "time": sim.time,
            "n_alive": n_alive,
            "target": (tx, ty),
            "spacing_error": float(t.spacing_error[0]),
            "y_error": float(t.y_error[0]),
            "theta_error": float(t.theta_error[0]),
            "all_in_range": bool(t.all_in_range[0]),
            "formation_holds": bool(t.holds[0]),
            "formation_holds_fine": bool(t.holds_fine[0]),
            "min_distance": float(t.min_distance[0]) if self._pairs else None,
        }
        sep = m.sep
        ye, te = m.y_e[0].tolist(), m.theta_e[0].tolist()
        pm, pp = sep.psi_minus[0].tolist(), sep.psi_plus[0].tolist()
        inr, hn = m.in_range[0].tolist(), sep.has_neighbour[0].tolist()
        cc = sim.clip_count[0].tolist()
        if res is None:
            clipped = [False] * self._n
            comps = [dict.fromkeys(REWARD_COMPONENTS, 0.0) for _ in range(self._n)]
        else:
            clipped = res.clipped[0].tolist()
            components = res.components
            record = _record_maker(tuple(components))
            stack = getattr(components, "stack", None)  # (12, B, n) in the keys' order, unless edited
            if stack is not None:
                comps = [record(*row) for row in stack[:, 0].T.tolist()]  # one conversion, not twelve
            else:
                comps = list(map(record, *[v[0].tolist() for v in components.values()]))
        out = {
            a: {"y_e": y, "theta_e": th, "psi_minus": p_m, "psi_plus": p_p, "in_range": i_r,
                "has_neighbour": h_n, "reward_components": comp, "action_clipped": cl, "clip_count": c_c,
                "team": team}
            for a, y, th, p_m, p_p, i_r, h_n, comp, cl, c_c
            in zip(self.possible_agents, ye, te, pm, pp, inr, hn, comps, clipped, cc)
        }
        if agents is not None and len(agents) != self._n:
            out = {a: out[a] for a in agents}
        if n_alive != self._n:
            for a in out:
                out[a]["failed"] = not alive[self._index[a]]
        return out

    def state(self) -> np.ndarray:
        """Global state: (n, 3) float64 array of (x, y, θ) in ``possible_agents`` order."""
        return self._sim.state[0].copy()

    # ------------------------------------------------------------------ rendering
    def render(self, *_: Any) -> np.ndarray | None:
        """Draw the current state (RLlib passes a positional argument, ignored)."""
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None: pass render_mode='rgb_array' "
                          "or 'human' to parallel_env()", UserWarning, stacklevel=2)
            return None
        return self._draw_world(self._sim, 0, self.render_mode, self._sim.measurements)

    def close(self) -> None:
        self._close_viewer()


def _indent(table: str) -> str:
    return "\n".join("    " + line for line in table.splitlines())


# The tables are rendered from the code (``reference``), like docs/observation.md: one source.
EnclosingParallelEnv.__doc__ = (EnclosingParallelEnv.__doc__ or "").replace(
    "@OBSERVATION@", _indent(reference.mode_table() + "\n\n" + reference.observation_table())).replace(
    "@ACTION@", _indent(reference.action_table())).replace("@REWARD@", _indent(reference.reward_table()))


def raw_env(render_mode: str | None = None, **kwargs: Any) -> EnclosingParallelEnv:
    """The ParallelEnv itself, without wrappers."""
    return EnclosingParallelEnv(render_mode=render_mode, **kwargs)


def parallel_env(render_mode: str | None = None, **kwargs: Any) -> EnclosingParallelEnv:
    return EnclosingParallelEnv(render_mode=render_mode, **kwargs)


parallel_env.__doc__ = ("The PettingZoo ParallelEnv (keyword arguments: ``EnclosingConfig`` fields, ``preset``, "
                        "``config``).\n\n" + inspect.cleandoc(EnclosingParallelEnv.__doc__))


class _CheckedAEC(parallel_to_aec_wrapper):
    """PettingZoo's AEC form of the ParallelEnv, checking each robot's action when it is given.

    The plain wrapper stores actions until the last robot acts: an early robot's bad action then
    fails every later ``step()`` (it is replayed) until ``reset()``. Here it is refused at once,
    nothing is stored, and the same robot may act again. What is stored is a checked copy (a
    caller reusing its action buffer cannot change it afterwards), and a done robot's step must
    be ``None`` (anything else is refused, and nothing changes)."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations.get(agent) or self.truncations.get(agent):
            if action is not None:  # the plain wrapper would drop the robot's entry, then assert
                raise ValueError(f"{agent} is done (terminated or truncated): its step takes None, "
                                 f"got {safe_repr(action)}")
            super().step(None)
            return
        # Store the checked copy: a later change to the caller's array cannot reach the joint step.
        super().step(self.env.check_action(agent, action).copy())


def env(render_mode: str | None = None, **kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC version (PettingZoo's ``parallel_to_aec`` wrapping, with ``OrderEnforcingWrapper``),
    refusing a robot's bad action when it is given (``ValueError``; that robot acts again)."""
    return OrderEnforcingWrapper(_CheckedAEC(parallel_env(render_mode=render_mode, **kwargs)))
