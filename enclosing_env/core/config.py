"""Configuration of an enclosing task: a frozen, validated dataclass with named presets.

Every field is checked on construction; a bad value raises ``ValueError`` naming the field,
the value and what is allowed. ``EnclosingConfig.from_kwargs`` is what ``parallel_env(**kwargs)``
uses: it accepts the field names, ``preset=`` and ``config=``, and refuses unknown keys.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .models import ActuatorNoise, Failures, SensorNoise, TargetMotion
from .validation import MAX_MAGNITUDE, build, coerce, model_dict, safe_repr
from .validation import check_int as _check_int
from .validation import check_real as _check_real

#: Section 5 of the paper: the five initial states (x, y, θ).
PAPER_INITIAL_STATE: tuple[tuple[float, float, float], ...] = (
    (2.0, 0.0, -0.15 * math.pi),
    (-6.0, -4.0, 0.2 * math.pi),
    (-10.0, -10.8, -0.35 * math.pi),
    (2.5, 3.0, -0.1 * math.pi),
    (-3.0, 0.0, 0.2 * math.pi),
)

INIT_MODES = ("in_range", "square", "mixed", "paper", "given")
ACTION_MODES = ("physical", "normalized")
OBS_MODES = ("raw", "sincos", "rl", "rl_nn")
#: Optional observation groups, appended after the mode's fields (in this order).
OBS_EXTRAS = ("rates", "age", "nearest", "neighbours")
#: Largest physics step (s): the resolution of target motion, failures and safety metrics.
PHYSICS_DT_MAX = 0.01
#: Most physics instants per control step, k = dt / h. A step's physics trace
#: (``core.state.PhysicsTrace``) holds every instant of every robot of every environment —
#: positions alone are k·B·n·2 float64 — so an unbounded k (dt = 1e12 at the default h asks for
#: petabytes, physics_dt = 1e-9 for gigabytes a step) would fail in the first step, not here.
MAX_SUBSTEPS = 10_000

#: Largest size accepted for scales (R, v̄, ω̄, dt, max_time, square_size, a finite sensing radius,
#: reward weights) and coordinates (target, start positions). Beyond it, v̄·dt, ω̄·dt, (2R)²,
#: max_time/dt or a sum of weighted rewards can overflow float64, and distances the float32
#: observation (max 3.4e38): a "valid" configuration would then produce inf/NaN.
#: (``MAX_MAGNITUDE`` = 1e12, defined in ``core.validation``.)
#: Smallest R, v̄, ω̄ and dt: (2R)² and v̄·dt must not underflow to 0 (robots drawn at the target,
#: 0/0 in the progress reward), which happens below ~1e-154; 1e-12 keeps a wide margin.
MIN_MAGNITUDE = 1e-12
_SCALES = ("R", "v_max", "omega_max", "dt")            # bounded on both sides
_SIZES = ("max_time", "square_size")                   # bounded above only


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward's components (see ``core.reward``). All must be ≥ 0.

    The first four make the default reward; the others (0 by default) are the learner-oriented
    shaping terms of ``RewardWeights.rl()``. ``speed_ref`` (m/s, > 0) is the forward speed below
    which the ``speed`` term penalises.
    """

    orbit: float = 1.0
    heading: float = 0.5
    spacing: float = 1.0
    progress: float = 1.0
    local_spacing: float = 0.0
    fine_orbit: float = 0.0
    fine_heading: float = 0.0
    fine_spacing: float = 0.0
    speed: float = 0.0
    exit: float = 0.0
    proximity: float = 0.0
    z0: float = 0.0
    speed_ref: float = 1.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            _check_real(f"reward_weights.{f.name}", value)
            if value < 0 or (f.name == "speed_ref" and value == 0):
                raise ValueError(f"reward_weights.{f.name}={value!r} is invalid: must be "
                                 + ("> 0" if f.name == "speed_ref" else ">= 0"))
            if value > MAX_MAGNITUDE:
                raise ValueError(f"reward_weights.{f.name}={value!r} is invalid: must be <= {MAX_MAGNITUDE:g}")
            object.__setattr__(self, f.name, float(value))  # numpy scalars → float: to_dict stays JSON

    @classmethod
    def rl_safe(cls) -> RewardWeights:
        """``rl()`` plus penalties for coming near another robot and for being in Z0 (the
        proximity term needs the nearest-robot measurement; the simulator computes it when this
        weight is > 0, and obs_mode="rl_nn" lets a learner see it)."""
        return dataclasses.replace(cls.rl(), proximity=2.0, z0=5.0)

    @classmethod
    def rl(cls) -> RewardWeights:
        """Shaping for learners: local spacing (ψ⁻ = ψ⁺, n unknown to robots), fine-scale L1
        terms near the orbit, a soft forward-speed floor and a D0-exit penalty (baselines/README.md)."""
        return cls(orbit=1.0, heading=0.5, spacing=0.0, progress=1.0, local_spacing=1.0,
                   fine_orbit=1.0, fine_heading=0.5, fine_spacing=1.0, speed=0.5, exit=30.0)


@dataclass(frozen=True)
class EnclosingConfig:
    """All parameters of one enclosing task (docs/model.md §1–§2, docs/metrics.md).

    Attributes:
        n_agents: number of robots n (≥ 1).
        R: radius of the desired orbit γ (m), > 0; D0 is the disk of radius 2R.
        v_max, omega_max: physical bounds v̄ (m/s) and ω̄ (rad/s), eq. (1).
        r0: radius of the forbidden disk Z0 (m), 0 < r0 < R.
        dt: control period (s): inputs are held over dt and integrated exactly.
        max_time: episode length (s); ignored when ``max_cycles`` is set.
        max_cycles: episode length in steps (overrides ``max_time``).
        init: start-state generator: "in_range", "square", "mixed", "paper" or "given".
        square_size: side L (m) of the square for ``init="square"``.
        sensing_radius: range of every robot's sensor (m); ``inf`` (default) means every robot
            senses the target. Finite values must be ≥ 4R (the paper's assumption, Sec. 2.2,
            under which robots in D0 sense each other and the target).
        target: position z0 of the stationary target.
        action_mode: "physical" (v, ω) or "normalized" ([−1, 1]², scaled by ``action_scale``).
        action_scale: (v, ω) that a normalised action of 1 means; default (v̄, ω̄). Must lie
            within the bounds: a smaller range gives learners finer control resolution.
        obs_mode: "raw" (the named layout) or "sincos" (raw plus sin/cos of its angles).
        reward_weights: weights of the reward components.
        tol, tol_fine: success tolerances of docs/metrics.md (rad and m alike).
        initial_state: fixed start (n, 3) used by ``init="paper"`` / ``"given"``.
        physics_dt: the physics step h (s); dt must be a whole multiple of it. None: dt when
            dt <= 0.01, else the largest h <= 0.01 that divides dt. Target motion, failures and
            every safety metric are resolved at h; robots move on exact arcs whatever h.
            dt / h is at most ``MAX_SUBSTEPS`` (the step's physics trace must fit in memory).
        target_motion: ``TargetMotion`` (or a dict of its fields): static (default), constant,
            random_walk, circle, evasive.
        sensor_noise: ``SensorNoise``: σ of the noise on distances, bearings and ψ±; dropout.
        actuator_noise: ``ActuatorNoise``: relative σ on v and ω, delay, heterogeneous bounds.
        failures: ``Failures``: robots that vanish or stall at a drawn time.
        obs_extras: optional observation groups: "rates" (ḋ_i0, α̇_i0 measured over the last
            control period), "age" (control steps since the last fresh reading, for dropout),
            "nearest" (the nearest robot's distance and bearing), "neighbours" (distance and
            bearing of the robots ahead and behind, whose rays define ψ±).

    Magnitudes: R, v_max, omega_max and dt lie in [MIN_MAGNITUDE, MAX_MAGNITUDE] = [1e-12, 1e12];
    max_time, square_size, a finite sensing radius, reward weights and coordinates are at most
    1e12 in size — beyond, some product overflows and a "valid" task would produce inf/NaN.
    """

    n_agents: int = 5
    R: float = 3.0
    v_max: float = 12.0
    omega_max: float = 50.0
    r0: float = 0.25
    dt: float = 0.05
    max_time: float = 60.0
    max_cycles: int | None = None
    init: str = "in_range"
    square_size: float = 30.0
    sensing_radius: float = math.inf
    target: tuple[float, float] = (0.0, 0.0)
    action_mode: str = "physical"
    action_scale: tuple[float, float] | None = None
    obs_mode: str = "raw"
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    tol: float = 0.05
    tol_fine: float = 0.01
    initial_state: tuple[tuple[float, float, float], ...] | None = None
    physics_dt: float | None = None
    target_motion: TargetMotion = field(default_factory=TargetMotion)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    actuator_noise: ActuatorNoise = field(default_factory=ActuatorNoise)
    failures: Failures = field(default_factory=Failures)
    obs_extras: tuple[str, ...] = ()

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        set_ = object.__setattr__  # normalise containers of a frozen instance
        _check_int("n_agents", self.n_agents, low=1)
        set_(self, "n_agents", int(self.n_agents))  # a numpy integer → int: to_dict stays JSON
        for name in ("R", "v_max", "omega_max", "r0", "dt", "max_time", "square_size", "tol", "tol_fine"):
            _check_real(name, getattr(self, name))
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}={getattr(self, name)!r} is invalid: must be > 0")
            low = MIN_MAGNITUDE if name in _SCALES else 0.0
            if (name in _SCALES or name in _SIZES) and not low <= getattr(self, name) <= MAX_MAGNITUDE:
                raise ValueError(f"{name}={getattr(self, name)!r} is invalid: must be in "
                                 f"[{low:g}, {MAX_MAGNITUDE:g}] (see MAX_MAGNITUDE)")
            set_(self, name, float(getattr(self, name)))
        if self.r0 >= self.R:
            raise ValueError(f"r0={self.r0!r} is invalid: must be < R={self.R!r}")
        if self.square_size <= 2 * self.r0:
            raise ValueError(f"square_size={self.square_size!r} is invalid: must be > 2·r0 = {2 * self.r0!r}")
        if self.max_cycles is not None:
            _check_int("max_cycles", self.max_cycles, low=1)
            set_(self, "max_cycles", int(self.max_cycles))
        elif self.n_steps < 1:
            raise ValueError(f"max_time={self.max_time!r} is invalid: shorter than one step dt={self.dt!r}")
        sr = self.sensing_radius
        if isinstance(sr, bool) or not isinstance(sr, (int, float, np.floating, np.integer)) or math.isnan(sr):
            raise ValueError(f"sensing_radius={sr!r} is invalid: must be a real number >= 4R or inf")
        if sr < 4 * self.R:
            raise ValueError(
                f"sensing_radius={sr!r} is invalid: must be >= 4R = {4 * self.R!r} (the paper's "
                "assumption that robots in D0 sense each other and the target), or inf"
            )
        if math.isfinite(sr) and sr > MAX_MAGNITUDE:
            raise ValueError(f"sensing_radius={sr!r} is invalid: a finite radius must be <= {MAX_MAGNITUDE:g} "
                             "(use inf for unlimited sensing)")
        set_(self, "sensing_radius", float(sr))
        target = _real_pair("target", self.target, "two finite numbers")
        if not all(math.isfinite(c) for c in target):
            raise ValueError(f"target={self.target!r} is invalid: must be two finite numbers")
        if max(abs(c) for c in target) > MAX_MAGNITUDE:
            raise ValueError(f"target={self.target!r} is invalid: coordinates must be within ±{MAX_MAGNITUDE:g}")
        set_(self, "target", target)
        for name, allowed in (("init", INIT_MODES), ("action_mode", ACTION_MODES), ("obs_mode", OBS_MODES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is invalid: must be one of {allowed}")
        if self.action_scale is not None:
            scale = _real_pair("action_scale", self.action_scale, "(v, omega)")
            if (not all(math.isfinite(v) and v > 0 for v in scale)
                    or scale[0] > self.v_max or scale[1] > self.omega_max):
                raise ValueError(f"action_scale={self.action_scale!r} is invalid: must be two numbers in "
                                 f"(0, v_max={self.v_max}] and (0, omega_max={self.omega_max}]")
            set_(self, "action_scale", scale)
        if isinstance(self.reward_weights, Mapping):
            set_(self, "reward_weights", _build(RewardWeights, dict(self.reward_weights), "reward_weights."))
        elif not isinstance(self.reward_weights, RewardWeights):
            raise ValueError(f"reward_weights={self.reward_weights!r} is invalid: must be RewardWeights or a dict")
        if self.initial_state is not None:
            arr = validate_states(self.initial_state, self.n_agents, name="initial_state")
            set_(self, "initial_state", tuple(tuple(float(v) for v in row) for row in arr))
        self._check_world_models()
        if self.init in ("paper", "given") and self.initial_state is None:
            if self.init == "paper" and self.n_agents == 5:
                set_(self, "initial_state", PAPER_INITIAL_STATE)
            else:
                raise ValueError(
                    f"init={self.init!r} needs initial_state (an (n_agents, 3) array); "
                    + ("the paper's start has n_agents=5" if self.init == "paper" else "none was given")
                )

    def _check_world_models(self) -> None:
        set_ = object.__setattr__
        for name, cls in (("target_motion", TargetMotion), ("sensor_noise", SensorNoise),
                          ("actuator_noise", ActuatorNoise), ("failures", Failures)):
            set_(self, name, coerce(name, getattr(self, name), cls))
        if self.physics_dt is not None:
            _check_real("physics_dt", self.physics_dt)
            h = float(self.physics_dt)
            ratio = self.dt / h if h > 0 else math.inf
            if not (MIN_MAGNITUDE <= h <= self.dt) or abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ValueError(f"physics_dt={self.physics_dt!r} is invalid: must be > 0 and divide dt={self.dt!r} "
                                 "a whole number of times")
            set_(self, "physics_dt", h)
        self._check_substeps()
        extras = self.obs_extras
        if isinstance(extras, str) or not isinstance(extras, (tuple, list)):
            raise ValueError(f"obs_extras={safe_repr(extras)} is invalid: must be a list drawn from {OBS_EXTRAS}")
        bad = [e for e in extras if not isinstance(e, str) or e not in OBS_EXTRAS]
        if bad or len(set(extras)) != len(extras):
            raise ValueError(f"obs_extras={safe_repr(extras)} is invalid: must be distinct names from {OBS_EXTRAS}")
        set_(self, "obs_extras", tuple(e for e in OBS_EXTRAS if e in extras))  # one order, one layout
        act = self.actuator_noise
        for rng, bound, name in ((act.v_max_range, self.v_max, "v_max"), (act.omega_max_range, self.omega_max,
                                                                          "omega_max")):
            if rng is not None and rng[1] > bound:
                raise ValueError(f"actuator_noise.{name}_range={list(rng)!r} is invalid: must lie within "
                                 f"(0, {name}={bound!r}]")
        if act.delay >= self.n_steps:
            raise ValueError(f"actuator_noise.delay={act.delay!r} is invalid: must be < {self.n_steps}, the "
                             "episode's number of control steps (no command would arrive before it ends)")
        tm = self.target_motion
        slowest = act.v_max_range[0] if act.v_max_range is not None else self.v_max
        if tm.speed >= slowest:
            raise ValueError(f"target_motion.speed={tm.speed!r} is invalid: must be below the robots' speed bound "
                             f"{slowest!r} (a faster target cannot be enclosed)")
        fl = self.failures
        if fl.active:
            if fl.count >= self.n_agents:
                raise ValueError(f"failures.count={fl.count!r} is invalid: must be < n_agents={self.n_agents} "
                                 "(at least one robot survives)")
            if fl.robots is not None and max(fl.robots) >= self.n_agents:
                raise ValueError(f"failures.robots={list(fl.robots)!r} is invalid: indices must be < "
                                 f"n_agents={self.n_agents}")
            if fl.earliest >= self.episode_time:
                raise ValueError(f"failures.time={fl.time!r} is invalid: must start before the episode ends "
                                 f"({self.episode_time:g} s)")
            # a relative 1e-9 forgives the rounding of n_steps·dt (as failure_step does)
            if isinstance(fl.time, tuple) and fl.time[1] > self.episode_time * (1.0 + 1e-9):
                raise ValueError(f"failures.time={list(fl.time)!r} is invalid: the failure window must lie within "
                                 f"the episode, its end <= {self.episode_time:g} s (n_steps·dt); a draw beyond "
                                 "it would be no failure at all")

    def _check_substeps(self) -> None:
        """k = dt / h within ``MAX_SUBSTEPS``: the physics trace of a step must fit in memory."""
        k = self.substeps
        if k <= MAX_SUBSTEPS:
            return
        why = (f"must be <= MAX_SUBSTEPS = {MAX_SUBSTEPS} physics instants per control step (the physics trace "
               "holds each of them for every robot)")
        if self.physics_dt is None:
            raise ValueError(f"dt={self.dt!r} is invalid: at the default physics step (<= {PHYSICS_DT_MAX} s) it "
                             f"spans {k} physics instants, which {why}; give physics_dt >= dt / {MAX_SUBSTEPS}")
        raise ValueError(f"physics_dt={self.physics_dt!r} is invalid: dt / physics_dt = {k} physics instants, which "
                         f"{why}")

    # ------------------------------------------------------------------ derived quantities
    @property
    def physics_step(self) -> float:
        """The physics step h (s): ``physics_dt``, or the default rule (h = dt for dt <= 0.01,
        else dt / ceil(dt / 0.01))."""
        return self.dt / self.substeps

    @property
    def substeps(self) -> int:
        """Physics steps per control period, k = dt / h (>= 1)."""
        if self.physics_dt is not None:
            return max(1, int(round(self.dt / self.physics_dt)))
        if self.dt <= PHYSICS_DT_MAX:
            return 1
        return int(math.ceil(self.dt / PHYSICS_DT_MAX * (1.0 - 1e-12)))

    @property
    def ideal(self) -> bool:
        """Whether every world model is off (the paper's world)."""
        return not (self.target_motion.moving or self.sensor_noise.active or self.actuator_noise.active
                    or self.failures.active)

    @property
    def n_steps(self) -> int:
        """Episode length in steps."""
        if self.max_cycles is not None:
            return int(self.max_cycles)
        return max(int(round(self.max_time / self.dt)), 0)

    @property
    def episode_time(self) -> float:
        """Episode length in seconds (n_steps · dt)."""
        return self.n_steps * self.dt

    @property
    def finite_sensing(self) -> bool:
        return math.isfinite(self.sensing_radius)

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def preset(cls, name: str, **overrides: Any) -> EnclosingConfig:
        """A named preset ("default" or "paper"), with field overrides."""
        if name not in PRESETS:
            raise ValueError(f"preset={name!r} does not exist: choose one of {sorted(PRESETS)}")
        base = dict(PRESETS[name])
        if name == "paper" and overrides.get("n_agents", 5) != 5:
            raise ValueError(
                f"n_agents={overrides['n_agents']!r} is invalid for preset='paper': "
                "Section 5 has exactly 5 robots"
            )
        base.update(overrides)
        return _build(cls, base)

    @classmethod
    def from_kwargs(cls, config: EnclosingConfig | Mapping[str, Any] | None = None,
                    preset: str | None = None, **kwargs: Any) -> EnclosingConfig:
        """Build from ``config=`` (instance or dict), ``preset=`` and field keyword arguments.

        ``max_cycles`` wins over ``max_time``. Unknown keys raise ``ValueError``.
        """
        if config is not None and preset is not None:
            raise ValueError("give config= or preset=, not both")
        if isinstance(config, EnclosingConfig):
            return config.replace(**kwargs) if kwargs else config
        if config is not None:
            if not isinstance(config, Mapping):
                raise ValueError(f"config={config!r} is invalid: must be an EnclosingConfig or a dict")
            kwargs = {**dict(config), **kwargs}
        if preset is not None:
            return cls.preset(preset, **kwargs)
        return _build(cls, kwargs)

    def replace(self, **changes: Any) -> EnclosingConfig:
        """A copy with some fields changed (validated)."""
        base = self.to_dict()
        if "max_time" in changes and "max_cycles" not in changes:
            base["max_cycles"] = None  # a new time limit replaces a step limit
        if "n_agents" in changes and self.init in ("paper", "given") and "initial_state" not in changes:
            if changes["n_agents"] != self.n_agents:
                raise ValueError(
                    f"n_agents={changes['n_agents']!r} conflicts with init={self.init!r}, whose "
                    f"initial_state has {self.n_agents} robots: change init or initial_state too"
                )
        base.update(changes)
        return _build(type(self), base)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dict (``inf`` stays a float)."""
        out = dataclasses.asdict(self)
        out["target"] = list(self.target)
        for name in ("target_motion", "sensor_noise", "actuator_noise", "failures"):
            out[name] = model_dict(getattr(self, name))
        out["obs_extras"] = list(self.obs_extras)
        if self.action_scale is not None:
            out["action_scale"] = list(self.action_scale)
        if self.initial_state is not None:
            out["initial_state"] = [list(r) for r in self.initial_state]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EnclosingConfig:
        return _build(cls, dict(data))


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    # Section 5 exactly: R = 3, v̄ = 12, ω̄ = 50, r0 = 0.25, dt = 0.01, 60 s, the five starts.
    "paper": dict(n_agents=5, R=3.0, v_max=12.0, omega_max=50.0, r0=0.25, dt=0.01, max_time=60.0,
                  init="paper", initial_state=PAPER_INITIAL_STATE),
    # The condition families of the robustness study and the leaderboard (defaults otherwise).
    # noisy: 1 cm / 0.01 rad on every reading; dropout: a fifth of the readings lost (with the age).
    "noisy": dict(sensor_noise={"d": 0.01, "alpha": 0.01, "psi": 0.01}),
    "dropout": dict(sensor_noise={"dropout": 0.2}, obs_extras=("age",)),
    # moving: a target at 0.3 m/s on a straight line, heading drawn per episode.
    "moving": dict(target_motion={"kind": "constant", "speed": 0.3}, obs_extras=("rates",)),
    "actuators": dict(actuator_noise={"v": 0.1, "omega": 0.1}),
    # failures: one robot vanishes between 20 and 30 s (60 s episodes: 30 s left to re-form).
    "failures": dict(failures={"mode": "vanish", "count": 1, "time": (20.0, 30.0)}),
    "stall": dict(failures={"mode": "stall", "count": 1, "time": (20.0, 30.0)}),
    # realistic: all of it at once, milder: noise, dropout, a wandering target, actuator noise
    # with a one-step delay and a heterogeneous team, and one robot lost.
    "realistic": dict(sensor_noise={"d": 0.01, "alpha": 0.01, "psi": 0.01, "dropout": 0.05},
                      target_motion={"kind": "random_walk", "speed": 0.1, "heading_noise": 0.3},
                      actuator_noise={"v": 0.05, "omega": 0.05, "delay": 1, "v_max_range": (9.0, 12.0),
                                      "omega_max_range": (40.0, 50.0)},
                      failures={"mode": "vanish", "count": 1, "time": (20.0, 30.0)},
                      obs_extras=("rates", "age")),
}


# ---------------------------------------------------------------------- helpers
_build = build  # the historical name, used across the package


def _real_pair(name: str, value: Any, what: str) -> tuple[float, float]:
    """Two real numbers from an ordered sequence (tuple, list, 1-D array). Refused: bools (also
    inside), strings (a string is a sequence of characters), sets and dicts (no order)."""
    bad = ValueError(f"{name}={safe_repr(value)} is invalid: must be {what}, a sequence of two real numbers")
    if isinstance(value, np.ndarray):
        if value.ndim != 1 or value.dtype.kind not in "iuf":
            raise bad
        value = value.tolist()
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise bad
    if not all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in value):
        raise bad
    return (float(value[0]), float(value[1]))


def validate_states(states: Any, n_agents: int, name: str = "initial_state",
                    batch: int | None = None) -> np.ndarray:
    """Check a start-state array: (n, 3) — or (B, n, 3) when ``batch`` is given — real and finite.

    Returns a float64 copy. Raises ``ValueError`` naming ``name`` and the problem, whatever the
    input (ragged lists, objects numpy cannot read, complex, strings, dates: all refused).
    Positions must lie within ±``MAX_MAGNITUDE``; θ may be any finite angle (it is wrapped).
    """
    unreadable = f"{name} is invalid: cannot be read as a float array ({safe_repr(states)})"
    if contains_bool(states):  # numpy would read [True, 1.0, 0.0] as the number 1.0
        raise ValueError(f"{name} is invalid: a boolean is not a coordinate ({safe_repr(states)})")
    try:
        src = np.asarray(states)
    except Exception:  # noqa: BLE001 - ragged lists, objects whose __array__ raises: bad values
        raise ValueError(unreadable) from None
    if src.dtype.kind not in "fiuO":  # bool, complex, str, datetime, records: not coordinates
        kind = "boolean array" if src.dtype.kind == "b" else f"dtype {src.dtype}"
        raise ValueError(f"{name} is invalid: {kind}, expected real (x, y, θ) numbers")
    if src.dtype.kind == "O" and not all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
                                         for v in src.flat):  # numpy would parse "1" or take None as NaN
        raise ValueError(f"{name} is invalid: an element is not a real number ({safe_repr(states)})")
    try:
        arr = np.array(src, dtype=np.float64)
    except Exception:  # noqa: BLE001 - an object array of non-numbers
        raise ValueError(unreadable) from None
    want = (n_agents, 3) if batch is None else (batch, n_agents, 3)
    if arr.shape != want:
        raise ValueError(f"{name} has shape {arr.shape}, expected {want} (x, y, θ per robot)")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = tuple(int(b) for b in bad)
        raise ValueError(f"{name} is invalid: non-finite value {arr[tuple(bad)]!r} at index {where}")
    if np.abs(arr[..., :2]).max(initial=0.0) > MAX_MAGNITUDE:
        bad = np.argwhere(np.abs(arr[..., :2]) > MAX_MAGNITUDE)[0]
        raise ValueError(f"{name} is invalid: position {arr[..., :2][tuple(bad)]!r} at index "
                         f"{tuple(int(b) for b in bad)} is beyond ±{MAX_MAGNITUDE:g} m (see MAX_MAGNITUDE)")
    return arr


def contains_bool(value: Any) -> bool:
    """Whether a (nested) list or tuple holds a bool, which numpy would silently read as 0 or 1."""
    if isinstance(value, (bool, np.bool_)):
        return True
    return isinstance(value, (list, tuple)) and any(contains_bool(v) for v in value)


def action_box(config: EnclosingConfig) -> tuple[float, float]:
    """The (v, ω) scale of a normalised action: ``config.action_scale`` if set, else (v̄, ω̄)."""
    v, w = config.action_scale or (config.v_max, config.omega_max)
    return float(v), float(w)
