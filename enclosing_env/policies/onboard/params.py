"""The parameter records of the onboard components, each field defined once: its default, one line
saying what it is and how it was chosen (the validation experiments are dated in
docs/log/2026-12-24-onboard-tuning.md; "val." = the validation split, seed 10000, n = 5 unless
stated), and its check. Committed model config.json files and results files store these fields
by name, so the names are part of the format.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...core.models.actuators import ActuatorNoise
from .._common import check_fields, param


def _record(cls: type, spec: Any, what: str) -> Any:
    """``spec`` itself if it is a ``cls``, else one from a dict of its fields; ``ValueError`` naming it."""
    if isinstance(spec, cls):
        return spec
    if not isinstance(spec, dict):
        raise ValueError(f"{what} parameters {spec!r} are invalid: must be an object of the {what}'s parameters")
    try:
        return cls(**spec)
    except TypeError as err:
        raise ValueError(f"{what} parameters {spec!r} are invalid ({err})") from None


@dataclass(frozen=True)
class EstimatorParams:
    """The estimator's parameters (``Estimator``, ``TargetFilter``, ``GapFilter``)."""

    #: assumed σ of the range reading (m), the measured noise's prior and cap; val.: 0.05 (prototype), 0.1 kept
    sigma_d: float = param(0.1, low=0.0, low_open=True)
    #: assumed σ of the bearing reading (rad), likewise; chosen with sigma_d (σ_d = σ_α in the sweep)
    sigma_alpha: float = param(0.1, low=0.0, low_open=True)
    #: target acceleration density at rest (m²/s³); val. sweep 1e-2…1e-8: 1e-8 holds σ = 0.1 (97 %)
    accel: float = param(1e-8, low=0.0, low_open=True)
    #: its largest value for a manoeuvring target (= accel: fixed); a bound on the NIS-raised q (not swept)
    accel_max: float = param(1.0, low="accel")
    #: accel × (NIS̄/2)^power; val. powers 4/8/16: 8 and 16 cost σ = 0.1 (97 → 83 %), 4 kept
    accel_power: float = param(4.0, low=0.0)
    #: averaging time of that NIS (s); set with accel_power (not swept)
    accel_time: float = param(2.0, low=0.0, low_open=True)
    #: largest correction gain of ψ± per control step, in (0, 1]; val. gains 0.05/0.1/0.3: 0.3 fastest ideal
    psi_gain: float = param(0.3, low=0.0, high=1.0, low_open=True)
    #: the neighbours' rate gain at psi_gain, in [0, 1]; val. pairs (0.3, 0.05)/(0.1, 0.01)/(0.05, 0.002)
    psi_rate_gain: float = param(0.05, low=0.0, high=1.0)
    #: the ψ gain is (ref/σ̂)², σ̂ the gaps' measured noise (rad), 0: fixed; val.: σ = 0.1 0 → 60 % with it
    psi_noise_ref: float = param(0.0164, low=0.0)
    #: the smallest ψ gain; chosen with psi_noise_ref on the same validation rows
    psi_gain_min: float = param(0.01, low=0.0, high="psi_gain", low_open=True)
    #: averaging time of σ̂² (s); set to match meas_noise_time (not swept)
    psi_noise_time: float = param(5.0, low=0.0, low_open=True)
    #: a gap reading this far (rad) from the estimate restarts it; set by hand (too large at n = 30: below)
    psi_jump: float = param(0.5, low=0.0, low_open=True)
    #: … or this fraction of the gap, if smaller; val. n = 30 (gaps 0.21 rad): 100 %, pairs 30 → 10 %
    psi_jump_frac: float = param(0.4, low=0.0, low_open=True)
    #: show the world in the target's frame (docs/world_models.md); a design choice, not swept off
    compensate: bool = True
    #: averaging time (s) of the readings' measured noise, 0: assume sigma_*; val. actuators 0 → 60 %
    meas_noise_time: float = param(5.0, low=0.0)
    #: the measured σ's floor (m for the range, rad for the bearing); a float-rounding floor (not swept)
    sigma_min: float = param(1e-3, low=0.0, low_open=True)
    #: relative σ of the applied v once actuation noise is detected; val. 3 %/10 %: 10 % holds actuators 100 %
    odo_v: float = param(0.1, low=0.0)
    #: … of the applied ω; chosen with odo_v
    odo_omega: float = param(0.1, low=0.0)
    #: the long mean NIS above which actuation noise is latched; val.: latched at 4 keeps σ = 0.03 at 100 %
    odo_nis: float = param(4.0, low=2.0, low_open=True)
    #: averaging time of that NIS (s); val.: a 2 s NIS switched on and off (93 %), 10 s latched kept
    odo_time: float = param(10.0, low=0.0, low_open=True)
    #: a random walk counts beyond this × the white noise's variance (its scatter over ~50 readings; not swept)
    drift_margin: float = param(0.6, low=0.0)
    #: … and dominates beyond this × white noise's share; val. ratio ≤ 5 under sensor noise, ≥ 1e10 under drift
    drift_ratio: float = param(10.0, low=0.0)
    #: orbit-speed factor around a moving target (1: off); val. × 1.5…4, best worst case over three seeds
    speedup: float = param(3.5, low=1.0)
    #: averaging time (s) of the virtual speed that is scaled; val.: the 2 s average against the instantaneous
    speedup_time: float = param(2.0, low=0.0, low_open=True)
    #: full speed-up within |d̂ − R| <= this (m), none beyond twice it; val.: the flat band row (0.15)
    speedup_band: float = param(0.15, low=0.0, low_open=True)
    #: nearest robot at or within this distance (m): no speed-up …; val.: pairs 53 → 0 % at × 4 (evasive)
    speedup_near: float = param(0.35, low=0.0)
    #: … full speed-up from speedup_near + this (m); chosen with speedup_near (ramps to 1.35 m)
    speedup_clear: float = param(1.0, low=0.0, low_open=True)
    #: time (s) the room weight takes to rise from 0 to 1; val.: random walk 97 %, evasive 100 % (kept row)
    speedup_rise: float = param(5.0, low=0.0, low_open=True)
    #: estimated target speed (m/s) below which there is no speed-up …; val. ramp 0.05–0.15 averaged: 97 %
    speedup_v0: float = param(0.05, low=0.0)
    #: … full speed-up from this one; val.: an instantaneous 0.1–0.2 ramp gave 53 % on the random walk
    speedup_v1: float = param(0.15, low="speedup_v0", low_open=True)
    #: while sped up, the range shown this many control periods ahead, in [0, 1]; val. 3 seeds, ≥ 0.3 rings
    lead: float = param(0.2, low=0.0, high=1.0)
    #: integral time (s) of the radial offset added to the range shown, 0: off; val. 2/5/10 s, two robots left
    radial_time: float = param(5.0, low=0.0)
    #: … integrated within |d̂ − R| <= this (m), forgotten beyond (not swept)
    radial_band: float = param(0.1, low=0.0)
    #: … and at most this (m) either way (the offsets seen were ≤ 0.022 m; not swept)
    radial_max: float = param(0.05, low=0.0)

    def __post_init__(self) -> None:
        check_fields(self)
        if not isinstance(self.compensate, (bool, np.bool_)):
            raise ValueError(f"compensate={self.compensate!r} is invalid: must be True or False")

    @classmethod
    def of(cls, spec: Any) -> EstimatorParams:
        """``spec`` itself if it is an ``EstimatorParams``, else one from a dict of its fields
        (``{}``: the defaults); ``ValueError`` naming the value otherwise."""
        return _record(cls, spec, "estimator")


@dataclass(frozen=True)
class SafetyFilterParams:
    """The safety filter's parameters (``SafetyFilter``). ``delay``, ``sigma_v``, ``sigma_omega``:
    None takes the robot's own actuator from its configuration (``resolved``)."""

    #: guard band (m) of the nearest reading and remembered robots; val. 0.35/0.45/0.5: 0.45 cost n = 30 (75 %)
    d_min: float = param(0.35, low=0.0)
    #: Z0 kept at r0 + this (m), retreat within it; set by hand, confirmed by the retreat's val. (200 episodes)
    z0_margin: float = param(0.05, low=0.0)
    #: D0 kept within 2R − this (m), retreat within it; set by hand, confirmed likewise
    d0_margin: float = param(0.1, low=0.0)
    #: the turn-away rate, a fraction of the turn-rate scale, in [0, 1]; set by hand (not swept)
    turn: float = param(0.6, low=0.0, high=1.0)
    #: arc samples per control period (an integer in [1, 1000]); the arc check's resolution (not swept)
    samples: int = 10
    #: weight of |Δω|/ω̄ against |Δv|/v̄ in choosing the safe candidate; set by hand (not swept)
    w_cost: float = param(0.3, low=0.0)
    #: memory radius of still robots (m), 0: off; val. stall detect pairs 12.5/42.5 → 0/2.5 % (seeds 0/1)
    remember: float = param(1.0, low=0.0)
    #: a nearest reading moving less than this (m) per period is still; set by hand (not swept)
    still_tol: float = param(0.02, low=0.0)
    #: guard band (m) of the two angular neighbours, 0: not guarded; val. n = 30 0.15/0.25/0.35: pairs 21.7 → 5 %
    neighbours: float = param(0.35, low=0.0)
    #: the barrier's rate (a fraction of the margin per period), in [0, 1]; val. n = 30 0.1/0.3, 0 deadlocks
    gamma: float = param(0.1, low=0.0, high=1.0)
    #: the barrier's floor (m); chosen with gamma on the n = 30 validation episodes
    d_hard: float = param(0.1, low=0.0)
    #: least retreat speed from an edge (m/s), 0: off; val.: the D0 exits and Z0 entries gone, success kept
    retreat: float = param(0.5, low=0.0)
    #: within this (m) of a guarded robot, never move towards it, 0: off; val. σ = 0.03/0.1 pairs 1 % → 0
    reciprocal: float = param(0.1, low=0.0)
    #: the robot's actuation delay (control steps), None: its config's; known from the robot's own config
    delay: int | None = None
    #: relative σ of the robot's v actuator, None: its config's; known from the config, not measured
    sigma_v: float | None = param(None, low=0.0)
    #: relative σ of its ω actuator, None: its config's; likewise
    sigma_omega: float | None = param(None, low=0.0)
    #: the actuation noise's bound in σ (k = 3 covers 99.7 % of each draw; not swept)
    noise_k: float = param(3.0, low=0.0)

    def __post_init__(self) -> None:
        check_fields(self)
        delay = self.delay
        if delay is not None:
            if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or not 0 <= delay <= 10_000:
                raise ValueError(f"delay={delay!r} is invalid: must be an integer in [0, 10000] (control steps)")
            object.__setattr__(self, "delay", int(delay))
        s = self.samples
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 1 <= s <= 1000:
            raise ValueError(f"samples={s!r} is invalid: must be an integer in [1, 1000]")
        object.__setattr__(self, "samples", int(s))

    def resolved(self, actuator: ActuatorNoise) -> SafetyFilterParams:
        """These parameters with ``delay``, ``sigma_v``, ``sigma_omega`` that are None taken from the
        robot's own ``actuator`` model."""
        return dataclasses.replace(self, delay=actuator.delay if self.delay is None else self.delay,
                                   sigma_v=actuator.v if self.sigma_v is None else self.sigma_v,
                                   sigma_omega=actuator.omega if self.sigma_omega is None else self.sigma_omega)

    @classmethod
    def of(cls, spec: Any) -> SafetyFilterParams:
        """``spec`` itself if it is a ``SafetyFilterParams``, else one from a dict of its fields."""
        return _record(cls, spec, "safety filter")


#: The filter's defaults by name (the fields with a default that is not the robot's own actuator).
FILTER_DEFAULTS: dict[str, float] = {f.name: f.default for f in dataclasses.fields(SafetyFilterParams)
                                     if f.default is not None}
