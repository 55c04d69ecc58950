"""An onboard estimator in front of any controller: a Kalman filter on the target, a smoother on
the neighbour gaps, and (optionally) compensation of the target's motion. Design and
measurements: docs/world_models.md ("Coping with the world models").

``Estimator(inner, config)`` is a *stateful* controller: each robot keeps, from its own readings
and its own commands only (nothing global, nothing from another robot):

* **its pose by dead reckoning** (x, y, θ) in an odometry frame fixed at its pose when the episode
  started, moved by the exact arc (eq. (1)) of the action it applied (saturated to (v̄, ω̄));
* **the target's position and velocity** in that frame: a linear Kalman filter with a
  constant-velocity model (white acceleration). Each fresh reading (d̃_i0, α̃_i0) is turned into
  a point of the odometry frame, with the reading's covariance rotated from polar form (σ_d
  radially, d·σ_α across). The robot does not know the world's σ: it *measures* it from its own
  readings — the second difference z_k − 2z_{k−1} + z_{k−2} of three consecutive target points
  (odometry frame) of a target moving steadily is white noise's alone (variance 6σ²), split into
  its radial part (σ_d²) and its part across the line of sight (d²σ_α²), averaged over
  ``meas_noise_time`` s from ``sigma_d`` and ``sigma_alpha`` as the prior and kept between
  ``sigma_min`` and them (``meas_noise_time`` = 0: the filter assumes ``sigma_d``, ``sigma_alpha``).
  **Actuation noise** (the applied (v, ω) off the commanded one by a relative σ) moves the robot's
  true pose off its dead reckoning; re-anchored at the estimate, each step's error is a white step
  of the target's position in the odometry frame — σ_v·|v|·dt along the heading, d·σ_ω·|ω|·dt
  across the line of sight — which the filter adds (``odo_v``, ``odo_omega``) once the mean NIS
  over ``odo_time`` s exceeds ``odo_nis``: exact readings of a target that the dead reckoning
  makes wander are inconsistent with the filter's tiny process noise, noisy readings of a still
  one are not. The detection is latched for the episode: assumed everywhere, this noise would stop
  the filter averaging sensor noise away (σ = 0.03: 100 % → 0 % success, README's log). It is
  also latched, usually within a second of the first ``meas_noise_time`` s, when the target point
  *walks*: drift is a random walk of the point, which the second difference mistakes for white
  noise (a third of its step variance), while the steps' lag-one product tells them apart (white
  noise of variance r: mean square of the steps 2r, lag-one product −r; a walk of step variance q:
  q and 0). From running means with no prior, the walk is q̂ = C0 − (2 + ``drift_margin``)·r̂ with
  r̂ = max(−C1, 0) (the margin: the estimate's own scatter under white noise), and it dominates
  where q̂/3 > max(``drift_ratio``·(Δ²/6 − q̂/3), ``sigma_min``²): exact readings of a drifting
  robot, or of a target on a random walk; sensor noise alone never (validation: the largest
  ratio at σ = 0.03 or 0.1 is about 5, against ≥ 10¹⁰ under 10 % actuation noise). Once latched,
  the filter takes the readings' noise as the white part of those running means (the prior,
  forgotten over tens of seconds, would make it lag the drift: under 10 % actuation noise the
  formation took 21 s to settle, against 4 s for the learned law alone). The
  acceleration density is ``accel`` while the filter is consistent and grows up to
  ``accel_max`` as accel·(NIS̄/2)^``accel_power`` when it is not, NIS̄ being the mean (over
  ``accel_time`` s) normalised innovation squared, 2 for a consistent 2-D reading: a small value
  averages noise away, a manoeuvring target raises it. A stale reading (``age`` > 0 under
  dropout) is not used twice (without the ``"age"`` group a repeated reading counts as new);
* **the two neighbour gaps ψ⁻, ψ⁺**, each predicted from the robot's own clockwise rate around
  the target (known from its own motion: this keeps its own feedback free of filter lag) and an
  estimated rate of the neighbour, then corrected by the reading with gain g and the neighbour's
  rate with gain ``psi_rate_gain``·(g/``psi_gain``)². g = clip((``psi_noise_ref``/σ̂)²,
  ``psi_gain_min``, ``psi_gain``), σ̂² being the gaps' noise measured from the readings alone (the
  mean, over ``psi_noise_time`` s, of (z_k − 2z_{k−1} + z_{k−2})²/6, which white noise of σ gives
  as σ² and a smooth gap as almost 0) — not from the filter's residuals, which its own lag would
  inflate. A gap whose own walk dominates (the same test, on its step less the predicted one:
  actuation noise moves the robots at random around the circle) is corrected with at least the
  steady-state Kalman gain of that walk, (√(ρ² + 4ρ) − ρ)/2 for ρ = q̂/r̂: up to the reading
  itself when the reading is exact. A gap restarts from its reading when it jumps by more than min(``psi_jump``,
  ``psi_jump_frac`` × the gap) (a neighbour changed, appeared or vanished) or when the robot had
  no neighbour.

The inner controller sees the observation rebuilt from the estimates: d_i0 and α_i0 from the
filtered target, ψ± smoothed, the flags and every learner feature recomputed from those
(``core.observation.rl_features``, the same function the environment uses), and, with the
``"rates"`` group, ḋ_i0 and α̇_i0 from the filter's relative velocity instead of differenced noisy
readings. With a static target and exact readings the filter reproduces the readings (to float32
rounding: the observation's own precision), so only the gap filter changes what the inner
controller sees.

**Target-motion compensation** (``compensate=True``, the default). For a target moving at v_T the
robot's motion relative to the target, ṗ = v·e(θ) − v_T, is that of a *virtual* unicycle with
heading θ' = angle(e(θ) − v_T/v) and speed v' = v·|e(θ) − v_T/v|. The inner controller is shown the
bearings relative to θ' (the world as if the target stood still) and its action (v', ω') is read
as the virtual robot's: the real command turns the heading, within one step, to the direction of
v̂_T + v'·e(θ' + ω'·dt) and sets the speed to its length (signed as v'). With v̂_T = 0 this is the
inner action itself, and so is a command whose real velocity would be (nearly) zero. Off with
``compensate=False``.

**Speed-up around a moving target** (``speedup`` = k, default 3.5; 1: off; only with
compensation and the ``"nearest"`` group). A target whose velocity turns between two control
instants (a random walk, an evasive target) turns the robot's velocity relative to it by about
|Δv_T|/v: at the learned law's orbit speed (about 1.5 m/s) and dt = 0.1 s that alone takes θ_e in
the target's frame past 0.05 in most 5 s windows, whatever the controller does at its instants.
So the virtual action is sped up on an orbit of the same radius: v' + e, ω' − e/d̂ with
e = (k − 1)·v̄'·w_room, v̄' the average over ``speedup_time`` s of v'·w_moving. Only this slow part
is scaled, so the inner controller's own (fast) corrections, its spacing feedback among them, keep
their gain (scaling the whole action by 2 already made the formation oscillate: README's log).
w_moving ramps from 0 to 1 as |v̂_T| goes from ``speedup_v0`` to ``speedup_v1``; w_room is 1 within
``speedup_band`` of the circle and 0 beyond twice that, times a ramp from 0 at ``speedup_near`` to
1 at ``speedup_near`` + ``speedup_clear`` in the nearest robot's distance, and may fall at once but
rise only over ``speedup_rise`` s (the extra speed is added after the inner controller, and after
any safety filter inside it, so it is withheld wherever a robot is not settled or has a robot
near).

**Phase lead while sped up** (``lead`` = λ control periods, default 0.2). At the sped-up orbit
(about 6 m/s) the inner controller's radius-and-heading loop rings with a period of four control
steps, and a random-walk target's episodes fail on single samples of that ringing. While sped up
the inner controller is shown the range λ·dt ahead, d̂ + λ·dt·w_moving·w_room·ḋ, with ḋ = r̂·(v̂_T −
v·e(θ)) from the filter and the last command (nowhere else is anything shown changed, but the
features computed from d). This is derivative feedback on the range through the robot's own last
turn, so it has a limit: its gain per control step grows as λ·dt²·v·∂ω/∂d, and beyond about 0.3 of
a period the loop flips (period two, θ_e ≈ 0.24 rad) around a constant target; 0.2 was chosen on
validation starts (README's log).

**Integral action on the radius** (``radial_time`` = T_I s, default 5; 0: off). A learned law
can hold a steady radial offset where it was not trained (two robots left: about 2 cm outside
the circle; 30 robots: about 6 mm). Each robot within ``radial_band`` of the circle adds
b ← b + (dt/T_I)·(d̂ − R) (clipped to ±``radial_max``; b = 0 beyond the band or without the target)
to the range it shows, so the inner controller settles where d̂ = R.

The estimator reads and returns the inner controller's own observation layout (``self.config``
is ``config``); it needs no observation group, and uses ``age`` and ``rates`` when present.

**State and episodes.** The state is sized on the first ``act`` and kept between calls: call
``reset()`` when an episode starts (``evaluation.evaluate`` and everything built on it do), or
``reset(mask)`` with a boolean mask over the robots whose episodes restart; an integer is refused.
A batch of a different size starts a fresh state, so does a robot whose reading is the first of
its episode. ``act`` accepts any leading shape with the same number of robots as the state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.config import EnclosingConfig
from ..core.dynamics import unicycle_step, wrap_angle
from ..core.observation import RL_FIELDS, layout_for, rl_features
from ._common import check_param, reset_inner, reset_mask
from .base import real_observation


@dataclass(frozen=True)
class EstimatorParams:
    """The estimator's design parameters (module docstring). Defaults: chosen on validation starts
    (README's learned-policy section, ``baselines/evaluate_robust.py estimator-sweep``)."""

    sigma_d: float = 0.1          # assumed σ of the range reading (m)
    sigma_alpha: float = 0.1      # assumed σ of the bearing reading (rad)
    accel: float = 1e-8           # spectral density of the target's acceleration (m²/s³), at rest
    accel_max: float = 1.0        # its largest value, for a manoeuvring target (= accel: fixed)
    accel_power: float = 4.0      # accel × (NIS/2)^power, NIS the mean normalised innovation squared
    accel_time: float = 2.0       # averaging time of the NIS (s)
    psi_gain: float = 0.3         # correction gain of ψ± per control step (its largest), in (0, 1]
    psi_rate_gain: float = 0.05   # correction gain of the neighbours' rates at psi_gain, in [0, 1]
    psi_noise_ref: float = 0.0164  # the gain is (ref/σ̂)², σ̂ the gaps' measured noise (rad); 0: fixed
    psi_gain_min: float = 0.01    # the smallest gain
    psi_noise_time: float = 5.0   # averaging time of σ̂² (s)
    psi_jump: float = 0.5         # a gap reading this far (rad) from the estimate restarts it
    psi_jump_frac: float = 0.4    # … or this fraction of the gap, if smaller
    compensate: bool = True       # present the world in the target's frame (module docstring)
    meas_noise_time: float = 5.0  # averaging time (s) of the readings' measured noise; 0: assume sigma_*
    sigma_min: float = 1e-3       # the measured σ's floor (m for the range, rad for the bearing)
    odo_v: float = 0.1            # relative σ of the applied v once actuation noise is detected
    odo_omega: float = 0.1        # … of the applied ω
    odo_nis: float = 4.0          # the long mean NIS above which actuation noise is detected (latched)
    odo_time: float = 10.0        # averaging time of that NIS (s)
    drift_margin: float = 0.6     # a random walk counts beyond this × the white noise's variance (its scatter)
    drift_ratio: float = 10.0     # … and dominates once its share of Δ² exceeds this × white noise's
    speedup: float = 3.5          # orbit-speed factor around a moving target (1: off)
    speedup_time: float = 2.0     # averaging time (s) of the virtual speed that is scaled
    speedup_band: float = 0.15    # full speed-up within |d̂ − R| <= this (m), none beyond twice it
    speedup_near: float = 0.35    # nearest robot at or within this distance (m): no speed-up …
    speedup_clear: float = 1.0    # … full speed-up from speedup_near + this (m)
    speedup_rise: float = 5.0     # the time (s) the free-to-speed-up weight takes to rise from 0 to 1
    speedup_v0: float = 0.05      # estimated target speed (m/s) below which there is no speed-up …
    speedup_v1: float = 0.15      # … full speed-up from this one (averaged with the speed)
    lead: float = 0.2             # while sped up, the range shown this many control periods ahead, in [0, 1]
    radial_time: float = 5.0      # integral time (s) of the radial offset added to the range shown; 0: off
    radial_band: float = 0.1      # … integrated within |d̂ − R| <= this (m), forgotten beyond
    radial_max: float = 0.05      # … and at most this (m) either way

    def __post_init__(self) -> None:
        for name in ("sigma_d", "sigma_alpha", "accel", "accel_time", "sigma_min"):
            object.__setattr__(self, name, check_param(name, getattr(self, name), low=0.0, low_open=True))
        object.__setattr__(self, "accel_max", check_param("accel_max", self.accel_max, low=self.accel))
        object.__setattr__(self, "accel_power", check_param("accel_power", self.accel_power, low=0.0))
        object.__setattr__(self, "psi_gain", check_param("psi_gain", self.psi_gain, low=0.0, high=1.0,
                                                         low_open=True))
        object.__setattr__(self, "psi_rate_gain", check_param("psi_rate_gain", self.psi_rate_gain, low=0.0,
                                                              high=1.0))
        object.__setattr__(self, "psi_noise_ref", check_param("psi_noise_ref", self.psi_noise_ref, low=0.0))
        object.__setattr__(self, "psi_gain_min", check_param("psi_gain_min", self.psi_gain_min, low=0.0,
                                                             high=self.psi_gain, low_open=True))
        object.__setattr__(self, "psi_noise_time", check_param("psi_noise_time", self.psi_noise_time, low=0.0,
                                                               low_open=True))
        object.__setattr__(self, "psi_jump", check_param("psi_jump", self.psi_jump, low=0.0, low_open=True))
        object.__setattr__(self, "psi_jump_frac", check_param("psi_jump_frac", self.psi_jump_frac, low=0.0,
                                                              low_open=True))
        for name in ("meas_noise_time", "odo_v", "odo_omega", "speedup_near", "speedup_v0", "drift_margin",
                     "drift_ratio"):
            object.__setattr__(self, name, check_param(name, getattr(self, name), low=0.0))
        # no further ahead than the next reading
        object.__setattr__(self, "lead", check_param("lead", self.lead, low=0.0, high=1.0))
        for name in ("radial_time", "radial_band", "radial_max"):
            object.__setattr__(self, name, check_param(name, getattr(self, name), low=0.0))
        for name in ("odo_time", "speedup_time", "speedup_band", "speedup_clear", "speedup_rise"):
            object.__setattr__(self, name, check_param(name, getattr(self, name), low=0.0, low_open=True))
        object.__setattr__(self, "odo_nis", check_param("odo_nis", self.odo_nis, low=2.0, low_open=True))
        object.__setattr__(self, "speedup", check_param("speedup", self.speedup, low=1.0))
        object.__setattr__(self, "speedup_v1", check_param("speedup_v1", self.speedup_v1, low=self.speedup_v0,
                                                           low_open=True))
        if not isinstance(self.compensate, (bool, np.bool_)):
            raise ValueError(f"compensate={self.compensate!r} is invalid: must be True or False")

    @classmethod
    def of(cls, spec: Any) -> EstimatorParams:
        """``spec`` itself if it is an ``EstimatorParams``, else one from a dict of its fields
        (``{}``: the defaults); ``ValueError`` naming the value otherwise."""
        if isinstance(spec, cls):
            return spec
        if not isinstance(spec, dict):
            raise ValueError(f"estimator parameters {spec!r} are invalid: must be an object of the "
                             "estimator's parameters")
        try:
            return cls(**spec)
        except TypeError as err:
            raise ValueError(f"estimator parameters {spec!r} are invalid ({err})") from None


#: A range below which the bearing's covariance is floored (m): d·σ_α vanishes at the target.
_D_FLOOR = 0.05
#: Below this speed (m/s) a commanded velocity has no direction worth turning to.
_W_FLOOR = 0.01
#: The initial standard deviation of the target's velocity (m/s): a moving target is not known.
_V0_STD = 1.0
#: Every bearing of the observation, with the flag that says it is measured.
_BEARINGS = (("alpha_target", "target_sensed"), ("relay_bearing", "relay_flag"),
             ("nearest_bearing", "nearest_flag"), ("ahead_bearing", "has_neighbour"),
             ("behind_bearing", "has_neighbour"))


def _second_difference(z: np.ndarray, hist: np.ndarray) -> np.ndarray:
    """z_k − 2z_{k−1} + z_{k−2} for readings z (M, 2) and ``hist`` (M, 2, 2), the last two (newest
    first): white noise of variance σ² gives 6σ², a smooth signal almost nothing."""
    return z - 2.0 * hist[:, 0] + hist[:, 1]


def _blend(avg: np.ndarray, x: np.ndarray, lam: Any, where: np.ndarray) -> np.ndarray:
    """The exponential mean ``avg`` moved by ``lam`` towards ``x`` where ``where`` (broadcast)."""
    return np.where(where, (1.0 - lam) * avg + lam * x, avg)


def _running_rate(count: np.ndarray, lam: float) -> np.ndarray:
    """The weight (M, 1) of a new sample: a running mean over the first 1/lam samples (no prior), an
    exponential one of rate ``lam`` after them."""
    return np.maximum(1.0 / np.maximum(count, 1.0), lam)[:, None]


def _random_walk(c: np.ndarray, margin: float) -> np.ndarray:
    """The variance per step of a random walk under white noise, from ``c`` (..., 2): the mean
    square C0 and lag-one product C1 of a reading's step less its predicted step. White noise of
    variance r gives C0 = 2r, C1 = −r; a random walk of step variance q gives C0 = q, C1 = 0. So
    q = C0 − 2r with r = max(−C1, 0); it counts only beyond ``margin``·r, above the estimate's own
    scatter under white noise alone (about 0.3 r over 50 readings)."""
    white = np.maximum(-c[..., 1], 0.0)
    return np.maximum(c[..., 0] - (2.0 + margin) * white, 0.0)


def _walk_gain(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The steady-state Kalman gain of a random walk of step variance q read under white noise of
    variance r: (√(ρ² + 4ρ) − ρ)/2, ρ = q/r (0 for q = 0, 1 for r = 0)."""
    rho = q / np.maximum(r, 1e-300)
    return np.where(q > 0.0, 2.0 / (1.0 + np.sqrt(1.0 + 4.0 / np.maximum(rho, 1e-300))), 0.0)


def _dominant(walk: np.ndarray, white: np.ndarray, prm: EstimatorParams) -> np.ndarray:
    """Where a walk dominates a second difference: its share (walk/3) beyond ``drift_ratio`` × the
    white noise's, and beyond ``sigma_min``² (exact readings: both are float rounding)."""
    return walk / 3.0 > np.maximum(prm.drift_ratio * white, prm.sigma_min ** 2)


def _push(hist: np.ndarray, z: np.ndarray, where: np.ndarray) -> np.ndarray:
    """``hist`` with ``z`` as its newest reading where ``where``."""
    return np.where(where[:, None, None], np.stack([z, hist[:, 0]], axis=1), hist)


class Estimator:
    """``inner`` (any controller reading ``config``'s observations) behind the estimator of the
    module docstring. ``params`` (an ``EstimatorParams`` or its fields as keywords)."""

    def __init__(self, inner: Any, config: EnclosingConfig, params: EstimatorParams | None = None,
                 **kwargs: Any) -> None:
        if not callable(getattr(inner, "act", None)):
            raise ValueError(f"inner={type(inner).__name__} is invalid: it has no act(obs) method")
        if not isinstance(config, EnclosingConfig):
            raise ValueError(f"config={config!r} is invalid: must be an EnclosingConfig")
        if params is not None and kwargs:
            raise ValueError("give the estimator's parameters either as params= or as keywords, not both")
        self.params = EstimatorParams.of(params if params is not None else kwargs)
        self.inner, self.config = inner, config
        self._layout = lay = layout_for(config)
        self._dim = lay.dim
        #: the saturation the world applies to a command (the dead reckoning moves by the saturated
        #: action); a training wrapper whose action box is smaller sets its own
        self.bound = np.array([config.v_max, config.omega_max], dtype=np.float64)
        self._rl = lay["y_e_norm"] if "y_e_norm" in lay.fields else None
        self._bearings = [(lay[f], lay[flag]) for f, flag in _BEARINGS if f in lay.fields]
        self._nn = (lay["nn_sin_bearing"], lay["nn_cos_bearing"]) if "nn_sin_bearing" in lay.fields else None
        self._n: int | None = None
        self._meas_prior = np.array([self.params.sigma_d ** 2, self.params.sigma_alpha ** 2])

    # ----------------------------------------------------------------- state
    def reset(self, rows: np.ndarray | None = None) -> None:
        """``reset()``: forget every robot's estimates (the next ``act`` starts new episodes);
        ``reset(mask)``: only those of the robots where the boolean ``mask`` (over the flattened
        robots) is True (their episodes restart). These are the only forms: an integer or an index
        array is refused with a ``ValueError`` naming it, state untouched (``reset(100)`` would
        restart robot row 100, not start 100 episodes). Passed on to the inner controller when it
        has a ``reset`` (a ``SafetyFilter``)."""
        mask = reset_mask(rows, self._n, type(self).__name__)
        reset_inner(self.inner, mask)
        if mask is None or self._n is None:
            self._n = None
            return
        rows = mask
        for arr in (self.pose, self.x, self.P, self.psi, self.nu, self.psi_var, self.psi_z, self.applied, self.queue,
                    self.z_hist, self.z_step, self.z_walk, self.z_mean, self.psi_step, self.psi_walk):
            arr[rows] = 0.0
        self.meas_var[rows] = self._meas_prior
        self.z_count[rows] = 0
        self.noise_n[rows] = 0
        self.z_steps[rows] = 0
        self.tracked[rows] = False
        self.nis[rows] = 2.0
        self.nis_long[rows] = 2.0
        self.odo_on[rows] = False
        self.v_slow[rows] = 0.0
        self.room[rows] = 0.0
        self.radial[rows] = 0.0
        self.psi_on[rows] = False
        self.psi_count[rows] = 0

    def _start(self, M: int) -> None:
        self._n = M
        self.pose = np.zeros((M, 3))
        self.x = np.zeros((M, 4))            # target (x, y, vx, vy) in the odometry frame
        self.P = np.zeros((M, 4, 4))
        self.tracked = np.zeros(M, dtype=bool)
        self.nis = np.full(M, 2.0)            # mean normalised innovation squared (2 when consistent)
        self.nis_long = np.full(M, 2.0)       # the same over odo_time
        self.odo_on = np.zeros(M, dtype=bool)  # actuation noise detected
        self.v_slow = np.zeros(M)             # the virtual speed, averaged over speedup_time
        self.room = np.zeros(M)               # how free the robot is to speed up (rise-limited)
        self.radial = np.zeros(M)             # the integrated radial offset (m)
        self.psi = np.zeros((M, 2))
        self.psi_on = np.zeros(M, dtype=bool)
        self.nu = np.zeros((M, 2))            # clockwise rates of the robots behind and ahead (rad/s)
        self.psi_var = np.zeros((M, 2))       # the gaps' measured noise variance (rad²)
        self.psi_z = np.zeros((M, 2, 2))      # the last two gap readings (newest first)
        self.psi_count = np.zeros(M, dtype=np.int64)  # readings since the gaps' last restart
        self.psi_step = np.zeros((M, 2))      # the gaps' last step less its prediction
        self.psi_walk = np.zeros((M, 2, 2))   # its mean square and lag-one product (C0, C1)
        self.applied = np.zeros((M, 2))       # the physical action applied over the last period
        self.queue = np.zeros((M, self.config.actuator_noise.delay, 2))  # commands not yet applied (oldest first)
        self.z_hist = np.zeros((M, 2, 2))     # the last two fresh target points (newest first)
        self.z_count = np.zeros(M, dtype=np.int64)  # consecutive fresh readings
        self.noise_n = np.zeros(M, dtype=np.int64)  # second differences averaged into z_walk
        self.meas_var = np.tile(self._meas_prior, (M, 1))  # the readings' variance: range (m²), bearing (rad²)
        self.z_step = np.zeros((M, 2))        # the target point's last step less its mean (odometry frame)
        self.z_mean = np.zeros((M, 2))        # that mean (the target's motion over a step)
        self.z_steps = np.zeros(M, dtype=np.int64)  # steps averaged into it
        self.z_walk = np.zeros((M, 2, 3))     # its mean square, lag-one product (C0, C1), and Δ²/6: range, bearing

    def target_velocity(self) -> np.ndarray:
        """The estimated target velocity (M, 2), in each robot's odometry frame."""
        return self.x[:, 2:].copy()

    # ----------------------------------------------------------------- filter
    def _predict(self, dt: float) -> None:
        self.pose = unicycle_step(self.pose, self.applied, dt)
        prm = self.params
        # the acceleration the model allows grows while the innovations are larger than the
        # assumed noise explains (mean NIS above its expectation, 2): a manoeuvring target
        q = (np.clip(prm.accel * (self.nis / 2.0) ** prm.accel_power, prm.accel, prm.accel_max)
             if prm.accel_max > prm.accel else np.full(len(self.nis), prm.accel))
        self.x[:, :2] += dt * self.x[:, 2:]
        P = self.P
        # F P Fᵀ for F = [[I, dt·I], [0, I]], then the white-acceleration Q
        P[:, :2, :] += dt * P[:, 2:, :]
        P[:, :, :2] += dt * P[:, :, 2:]
        for i in range(2):
            P[:, i, i] += q * (dt ** 3 / 3.0)
            P[:, i, i + 2] += q * (dt ** 2 / 2.0)
            P[:, i + 2, i] += q * (dt ** 2 / 2.0)
            P[:, i + 2, i + 2] += q * dt
        if prm.odo_v > 0.0 or prm.odo_omega > 0.0:
            # the applied action's error moves the robot's pose estimate off its true pose; re-anchored
            # at the estimate, that is a white step of the target's position in the odometry frame:
            # along the heading by σ_v·|v|·dt, across the line of sight by d·σ_ω·|ω|·dt
            th = self.pose[:, 2]
            rel = self.x[:, :2] - self.pose[:, :2]
            d = np.hypot(rel[:, 0], rel[:, 1])
            e = rel / np.maximum(d, _D_FLOOR)[:, None]
            s_v = (prm.odo_v * np.abs(self.applied[:, 0]) * dt) ** 2
            s_w = (prm.odo_omega * np.abs(self.applied[:, 1]) * dt * d) ** 2
            h = np.stack([np.cos(th), np.sin(th)], axis=-1)
            n_ = np.stack([-e[:, 1], e[:, 0]], axis=-1)
            # only once detected (latched): assumed always, it would stop the filter averaging noise
            # or once the target point walks more than white noise explains (a walk dominating the
            # second difference: sensor noise alone never does), after meas_noise_time s of readings
            walk, white = self.drift()
            self.odo_on |= self.nis_long > prm.odo_nis
            dominant = _dominant(walk, white, prm).any(axis=1)
            self.odo_on |= (self.noise_n * self.config.dt >= prm.meas_noise_time) & dominant
            s_v, s_w = np.where(self.odo_on, s_v, 0.0), np.where(self.odo_on, s_w, 0.0)
            P[:, :2, :2] += s_v[:, None, None] * h[:, :, None] * h[:, None, :]
            P[:, :2, :2] += s_w[:, None, None] * n_[:, :, None] * n_[:, None, :]

    def _update(self, fresh: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> None:
        prm = self.params
        beta = self.pose[:, 2] + alpha
        cb, sb = np.cos(beta), np.sin(beta)
        z = self.pose[:, :2] + d[:, None] * np.stack([cb, sb], axis=-1)
        if prm.meas_noise_time > 0.0:
            self._measure_noise(fresh, z, cb, sb, d)
            # once actuation noise is detected, the readings' noise is the white part of the running
            # means (the slowly forgotten prior would make the filter lag the drift)
            var = np.where(self.odo_on[:, None], self.drift()[1], self.meas_var)
            var_r = np.clip(var[:, 0], prm.sigma_min ** 2, prm.sigma_d ** 2)
            var_t = np.maximum(d, _D_FLOOR) ** 2 * np.clip(var[:, 1], prm.sigma_min ** 2, prm.sigma_alpha ** 2)
        else:
            var_r, var_t = prm.sigma_d ** 2, (np.maximum(d, _D_FLOOR) * prm.sigma_alpha) ** 2
        Rm = np.empty((len(d), 2, 2))
        Rm[:, 0, 0] = var_r * cb ** 2 + var_t * sb ** 2
        Rm[:, 1, 1] = var_r * sb ** 2 + var_t * cb ** 2
        Rm[:, 0, 1] = Rm[:, 1, 0] = (var_r - var_t) * cb * sb
        first = fresh & ~self.tracked
        if first.any():
            self.x[first] = np.concatenate([z[first], np.zeros((int(first.sum()), 2))], axis=1)
            P0 = np.zeros((int(first.sum()), 4, 4))
            P0[:, :2, :2] = Rm[first]
            P0[:, 2, 2] = P0[:, 3, 3] = _V0_STD ** 2
            self.P[first] = P0
            self.tracked |= first
        upd = fresh & ~first
        if upd.any():
            x, P = self.x[upd], self.P[upd]
            S = P[:, :2, :2] + Rm[upd]
            det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
            Si = np.stack([np.stack([S[:, 1, 1], -S[:, 0, 1]], -1), np.stack([-S[:, 1, 0], S[:, 0, 0]], -1)], -2)
            Si /= det[:, None, None]
            K = P[:, :, :2] @ Si                                   # (m, 4, 2)
            innov = z[upd] - x[:, :2]
            nis = np.einsum("ki,kij,kj->k", innov, Si, innov)
            lam = self.config.dt / prm.accel_time
            self.nis[upd] = (1.0 - lam) * self.nis[upd] + lam * nis
            lam = self.config.dt / prm.odo_time
            self.nis_long[upd] = (1.0 - lam) * self.nis_long[upd] + lam * nis
            x = x + np.einsum("kij,kj->ki", K, innov)
            P = P - K @ P[:, :2, :]
            self.x[upd], self.P[upd] = x, 0.5 * (P + np.swapaxes(P, 1, 2))

    def _measure_noise(self, fresh: np.ndarray, z: np.ndarray, cb: np.ndarray, sb: np.ndarray,
                       d: np.ndarray) -> None:
        """The readings' noise from the readings alone: the second difference of three consecutive
        target points z (odometry frame) of a target that moves steadily is white noise's only
        (variance 6σ²), split into its radial part (σ_d²) and its part across the line of sight
        (d²σ_α²). Averaged over ``meas_noise_time`` s, from the assumed σ as the prior."""
        def polar(v: np.ndarray) -> np.ndarray:
            return np.stack([v[:, 0] * cb + v[:, 1] * sb, (-v[:, 0] * sb + v[:, 1] * cb) / np.maximum(d, _D_FLOOR)],
                            axis=-1)

        d2 = polar(_second_difference(z, self.z_hist))
        use, lam = fresh & (self.z_count >= 2), self.config.dt / self.params.meas_noise_time
        self.meas_var = np.where(use[:, None], (1.0 - lam) * self.meas_var + lam * (d2 ** 2 / 6.0), self.meas_var)
        # Drift of the dead reckoning (actuation noise) is a random walk of the target point, which
        # the second difference takes for white noise (of a third of its step variance). It is told
        # apart by the steps' lag-one product (white noise: −σ², a walk: 0), from running means with
        # no prior (the prior, the largest σ assumed, is what meas_var forgets slowly on purpose).
        self.noise_n = self.noise_n + use
        one = fresh & (self.z_count >= 1)
        raw = z - self.z_hist[:, 0]
        # centred on the steps' own mean (the target's motion), not on the filter's velocity, which
        # a drifting dead reckoning moves and so would hide the walk
        self.z_steps = np.where(one, self.z_steps + 1, self.z_steps)
        self.z_mean = _blend(self.z_mean, raw, _running_rate(self.z_steps, lam), one[:, None])
        step = raw - self.z_mean
        e, e_prev = polar(step), polar(self.z_step)
        self.z_walk = _blend(self.z_walk, np.stack([e ** 2, e * e_prev, d2 ** 2 / 6.0], axis=-1),
                             _running_rate(self.noise_n, lam)[..., None], use[:, None, None])
        self.z_step = np.where(one[:, None], step, 0.0)
        self.z_hist = _push(self.z_hist, z, fresh)
        self.z_count = np.where(fresh, self.z_count + 1, 0)

    def drift(self) -> tuple[np.ndarray, np.ndarray]:
        """The target point's random walk per step and its readings' white-noise variance, each
        (M, 2): range (m²), bearing (rad²), from the running means of ``_measure_noise``."""
        walk = _random_walk(self.z_walk[..., :2], self.params.drift_margin)
        return walk, np.maximum(self.z_walk[..., 2] - walk / 3.0, 0.0)

    def _smooth_gaps(self, has: np.ndarray, gaps: np.ndarray, own_rate: np.ndarray) -> np.ndarray:
        """ψ± (M, 2) filtered (module docstring): predicted from the robot's own clockwise rate
        around the target and the neighbours' estimated rates, then corrected, with gains that
        fall as the measured noise of the gaps rises; restarted from the reading after a jump."""
        prm, dt = self.params, self.config.dt
        # ψ⁻ grows with the robot's own rate and shrinks with the robot behind's; ψ⁺ the reverse
        pred = self.psi + dt * np.stack([own_rate - self.nu[:, 0], self.nu[:, 1] - own_rate], axis=1)
        resid = gaps - pred
        # a neighbour changed: a jump beyond psi_jump, or beyond psi_jump_frac of the gap (a large
        # team's gaps are smaller than psi_jump)
        jump = np.minimum(prm.psi_jump, prm.psi_jump_frac * np.maximum(gaps, pred))
        restart = has & (~self.psi_on | (np.abs(resid) > jump).any(axis=1))
        # the gaps' noise from the readings alone (not from this filter's residuals, which its own lag
        # would inflate): a second difference z_k − 2z_{k−1} + z_{k−2} of white noise has variance
        # 6σ², of a smooth gap almost none. Only across three readings with no restart in between.
        track = has & ~restart
        second = track & (self.psi_count >= 2)
        lam, d2 = dt / prm.psi_noise_time, _second_difference(gaps, self.psi_z)
        self.psi_var = np.where(second[:, None], (1.0 - lam) * self.psi_var + lam * d2 ** 2 / 6.0, self.psi_var)
        # a gap also walks at random (actuation noise): its step less the predicted one tells how much
        first = track & (self.psi_count >= 1)
        step = np.where(first[:, None], gaps - self.psi_z[:, 0] - (pred - self.psi), 0.0)
        self.psi_walk[..., 0] = _blend(self.psi_walk[..., 0], step ** 2, lam, first[:, None])
        self.psi_walk[..., 1] = _blend(self.psi_walk[..., 1], step * self.psi_step, lam, second[:, None])
        self.psi_step = step
        self.psi_count = np.where(track, self.psi_count + 1, np.where(has, 1, 0))
        self.psi_z = _push(self.psi_z, gaps, has)
        if prm.psi_noise_ref > 0.0:
            g = np.clip(prm.psi_noise_ref ** 2 / np.maximum(self.psi_var, 1e-300), prm.psi_gain_min, prm.psi_gain)
        else:
            g = np.full_like(resid, prm.psi_gain)
        b = prm.psi_rate_gain * (g / prm.psi_gain) ** 2  # the rates' gain falls as the square (α-β)
        # a gap whose walk dominates its second difference (actuation noise; also a law's own
        # unpredicted approach, read exactly) is followed as a walk is, up to the reading itself
        walk = _random_walk(self.psi_walk, prm.drift_margin)
        white = np.maximum(self.psi_var - walk / 3.0, 0.0)
        g = np.where(_dominant(walk, white, prm), np.maximum(g, _walk_gain(walk, white)), g)
        nu = self.nu + (b / dt) * resid * np.array([-1.0, 1.0])
        self.psi = np.where(restart[:, None], gaps, np.where(has[:, None], pred + g * resid, self.psi))
        # a restarted pair of gaps assumes its neighbours move as the robot does
        self.nu = np.where(restart[:, None], own_rate[:, None], np.where(has[:, None], nu, self.nu))
        self.psi_on = has
        return np.where(has[:, None], self.psi, gaps)

    # ----------------------------------------------------------------- act
    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = real_observation(obs, self._dim, "observation (the inner controller's layout)")
        flat = obs.reshape(-1, self._dim)
        shown, ctx = self.observe(flat)
        shown = shown.astype(obs.dtype if obs.dtype.kind == "f" else np.float32)
        if getattr(self.inner, "takes_readings", False):  # a safety filter checks the edges on them too
            a = self.inner.act(shown, readings=self.readings(flat, ctx))
        else:
            a = self.inner.act(shown)
        return self.command(np.asarray(a, dtype=np.float64).reshape(-1, 2), ctx).reshape(obs.shape[:-1] + (2,))

    def observe(self, obs: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """One control instant's readings (M, dim) in: the state moves on and the observation to
        show the inner controller (M, dim, float64) comes out, with what ``command`` needs."""
        o = np.asarray(obs, dtype=np.float64)
        M = o.shape[0]
        if self._n != M:
            self._start(M)
        else:
            self._predict(self.config.dt)
        lay, cfg = self._layout, self.config
        sensed = o[:, lay["target_sensed"]] > 0.5
        fresh = sensed & ((o[:, lay["age"]] == 0) if "age" in lay.fields else True)
        self._update(fresh, o[:, lay["d_target"]], o[:, lay["alpha_target"]])
        ok = sensed & self.tracked
        rel = self.x[:, :2] - self.pose[:, :2]
        d_hat = np.hypot(rel[:, 0], rel[:, 1])
        th = self.pose[:, 2]
        alpha_hat = wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - th)
        v_prev = self.applied[:, 0]
        # the virtual heading: the direction of the motion relative to the target
        vt = self.x[:, 2:] if self.params.compensate else np.zeros((M, 2))
        ux = np.cos(th) - np.divide(vt[:, 0], v_prev, out=np.zeros(M), where=v_prev != 0.0)
        uy = np.sin(th) - np.divide(vt[:, 1], v_prev, out=np.zeros(M), where=v_prev != 0.0)
        speed_t = np.hypot(vt[:, 0], vt[:, 1])
        moving = ok & (np.abs(v_prev) > 2.0 * speed_t)
        th_v = np.where(moving, np.arctan2(uy, ux), th)
        turn = wrap_angle(th - th_v)  # bearings from θ' = bearings from θ + (θ − θ')
        boost = self._boost(ok & moving, o, d_hat, speed_t)
        # ṗ_rel = v·e(θ) − v_T, so −ṗ_rel = (wx, wy) and ḋ = r̂·(−ṗ_rel) seen from the robot
        wx, wy = vt[:, 0] - v_prev * np.cos(th), vt[:, 1] - v_prev * np.sin(th)
        dsafe = np.maximum(d_hat, _D_FLOOR)
        d_rate = (rel[:, 0] * wx + rel[:, 1] * wy) / dsafe
        # the phase lead: while sped up, the range a fraction of a control period ahead
        d_show = d_hat + self.params.lead * cfg.dt * boost[:, 0] * boost[:, 1] * d_rate
        prm = self.params
        if prm.radial_time > 0.0:  # integral action on the radius: a steady offset is shown, so removed
            err = d_hat - cfg.R
            near = ok & (np.abs(err) <= prm.radial_band)
            self.radial = np.where(near, np.clip(self.radial + cfg.dt / prm.radial_time * err, -prm.radial_max,
                                                 prm.radial_max), 0.0)
            d_show = d_show + self.radial
        out = o.copy()
        out[:, lay["d_target"]] = np.where(ok, d_show, o[:, lay["d_target"]])
        out[:, lay["alpha_target"]] = np.where(ok, alpha_hat, o[:, lay["alpha_target"]])
        for j, flag in self._bearings:
            out[:, j] = np.where(moving & (o[:, flag] > 0.5), wrap_angle(out[:, j] + turn), out[:, j])
        if self._nn is not None:  # rl_nn's sin/cos of the nearest bearing, turned likewise
            s_, c_ = o[:, self._nn[0]], o[:, self._nn[1]]
            ct, st = np.cos(turn), np.sin(turn)
            out[:, self._nn[0]] = np.where(moving, s_ * ct + c_ * st, s_)
            out[:, self._nn[1]] = np.where(moving, c_ * ct - s_ * st, c_)
        dd = out[:, lay["d_target"]]
        out[:, lay["in_range"]] = np.where(ok, ((dd >= cfg.r0) & (dd <= 2.0 * cfg.R)).astype(float),
                                           o[:, lay["in_range"]])
        # the robot's own clockwise rate around the target over the last step: (r × ṗ_rel)/d²
        mid = th - 0.5 * self.applied[:, 1] * cfg.dt
        mx, my = vt[:, 0] - v_prev * np.cos(mid), vt[:, 1] - v_prev * np.sin(mid)  # −ṗ_rel
        own_rate = np.where(ok, -(rel[:, 0] * my - rel[:, 1] * mx) / dsafe ** 2, 0.0)
        gaps = self._smooth_gaps(o[:, lay["has_neighbour"]] > 0.5, o[:, [lay["psi_minus"], lay["psi_plus"]]],
                                 own_rate)
        out[:, lay["psi_minus"]], out[:, lay["psi_plus"]] = gaps[:, 0], gaps[:, 1]
        if self._rl is not None:
            out[:, self._rl:self._rl + len(RL_FIELDS)] = rl_features(out[:, :10], cfg.R)
        if "d_target_rate" in lay.fields:  # α̇ = (r × −ṗ_rel)/d² − θ̇'
            out[:, lay["d_target_rate"]] = np.where(ok, d_rate, 0.0)
            out[:, lay["alpha_target_rate"]] = np.where(
                ok, (rel[:, 0] * wy - rel[:, 1] * wx) / dsafe ** 2 - self.applied[:, 1], 0.0)
        return out, (th, th_v, vt, moving, d_hat, boost)

    def readings(self, obs: np.ndarray, ctx: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
        """This instant's own target reading (range, bearing), each (M,), in the frame the inner
        controller is shown (the bearing turned to the virtual heading where the world is shown in
        the target's frame); the range is NaN where there is no fresh reading. A ``SafetyFilter``
        inside checks Z0 and D0's edge on these as well as on the estimate: an estimate that lags a
        wandering target by centimetres is what let a robot driving past the target enter Z0."""
        lay = self._layout
        o = np.asarray(obs, dtype=np.float64)
        th, th_v, moving = ctx[0], ctx[1], ctx[3]
        fresh = o[:, lay["target_sensed"]] > 0.5
        if "age" in lay.fields:
            fresh &= o[:, lay["age"]] == 0
        alpha = wrap_angle(o[:, lay["alpha_target"]] + np.where(moving, wrap_angle(th - th_v), 0.0))
        return np.where(fresh, o[:, lay["d_target"]], np.nan), alpha

    def _boost(self, on: np.ndarray, o: np.ndarray, d_hat: np.ndarray, speed_t: np.ndarray) -> np.ndarray:
        """The speed-up's two weights (M, 2), each in [0, 1] and ramped, not switched: how clearly
        the target moves (it is averaged with the speed in ``_real``), and how free the robot is
        to speed up (near the circle, no robot near: applied at once)."""
        prm, lay = self.params, self._layout
        if prm.speedup == 1.0 or not prm.compensate or "nearest_flag" not in lay.fields:
            return np.zeros((len(on), 2))  # without the nearest robot's reading no speed-up is safe
        moving = np.clip((speed_t - prm.speedup_v0) / (prm.speedup_v1 - prm.speedup_v0), 0.0, 1.0)
        # flat near the circle: robots a few cm apart in radius must take the same speed-up
        room = np.clip(2.0 - np.abs(d_hat - self.config.R) / prm.speedup_band, 0.0, 1.0)
        near = np.where(o[:, lay["nearest_flag"]] > 0.5, o[:, lay["nearest_distance"]], np.inf)
        room *= np.clip((near - prm.speedup_near) / prm.speedup_clear, 0.0, 1.0)
        # it falls at once but rises only over speedup_rise s: a robot that has just reached the
        # circle, or just left a neighbour behind, is not sped up at once
        self.room = np.minimum(np.where(on, room, 0.0), self.room + self.config.dt / prm.speedup_rise)
        return np.where(on[:, None], np.stack([moving, self.room], axis=-1), 0.0)

    def command(self, action: np.ndarray, ctx: tuple[np.ndarray, ...]) -> np.ndarray:
        """The real command (M, 2) for the inner controller's action (M, 2) on ``observe``'s
        observation; queued for the dead reckoning, which moves by the command applied over each
        period (saturated to ``bound``): under ``config.actuator_noise.delay`` = m, the one issued m
        instants earlier (zero before the first arrives), as the world applies it."""
        phys = self._real(np.asarray(action, dtype=np.float64), *ctx)
        stack = np.concatenate([self.queue, phys[:, None]], axis=1)
        self.queue = stack[:, 1:]
        self.applied = np.clip(stack[:, 0], -self.bound, self.bound)
        return phys

    def _real(self, a: np.ndarray, th: np.ndarray, th_v: np.ndarray, vt: np.ndarray,
              moving: np.ndarray, d_hat: np.ndarray, boost: np.ndarray) -> np.ndarray:
        """The real (v, ω) that realises the virtual action ``a`` (module docstring)."""
        if not self.params.compensate:
            return a
        dt = self.config.dt
        # the speed-up: the slow part of the virtual speed is scaled, on an orbit of the same radius
        # (ω' − extra/d̂), so the inner controller's own (fast) corrections keep their gain
        prm = self.params
        lam = dt / prm.speedup_time
        self.v_slow = (1.0 - lam) * self.v_slow + lam * a[:, 0] * boost[:, 0]
        extra = (prm.speedup - 1.0) * self.v_slow * boost[:, 1]
        a = np.stack([a[:, 0] + extra, a[:, 1] - extra / np.maximum(d_hat, self.config.r0)], axis=-1)
        v_v, w_v = a[:, 0], a[:, 1]
        th_next = th_v + w_v * dt
        wx = vt[:, 0] + v_v * np.cos(th_next)
        wy = vt[:, 1] + v_v * np.sin(th_next)
        sign = np.where(v_v < 0.0, -1.0, 1.0)
        heading = np.arctan2(sign * wy, sign * wx)
        real = np.stack([sign * np.hypot(wx, wy), wrap_angle(heading - th) / dt], axis=-1)
        # a real velocity of (nearly) zero has no direction: turning towards it (noise when v̂_T ≈ 0
        # and the inner robot stands still) would spin the robot; it keeps the inner action then
        use = moving & (np.hypot(wx, wy) > _W_FLOOR)
        return np.where(use[:, None], real, a)

