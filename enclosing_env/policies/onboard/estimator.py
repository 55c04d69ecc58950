"""The onboard estimator: any controller shown filtered readings, and the world from the target's
frame. Design and measurements: docs/world_models.md ("Coping with the world models").

What the robot is assumed to know: its own readings, all relative (the target's range and
bearing, the gaps, the other robots' distances and bearings), its own commands, and, from its
configuration, its control period, its actuation delay and saturation. Not the world's noise
levels (measured from the readings), not the target's motion (estimated), nothing from another
robot. Each robot keeps:

* its pose by dead reckoning (``odometry.Odometry``), in a frame fixed where its episode started;
* the target's position and velocity in that frame (``target_filter.TargetFilter``);
* the two neighbour gaps ψ⁻, ψ⁺, filtered (``gap_filter.GapFilter``).

The inner controller sees the observation rebuilt from the estimates: d_i0 and α_i0 from the
filtered target, ψ± filtered, the flags and every learner feature recomputed from those
(``core.observation.rl_features``), and, with the ``"rates"`` group, ḋ_i0 and α̇_i0 from the
filter's relative velocity. With a static target and exact readings the filter reproduces the
readings (to float32 rounding), so only the gap filter changes what the inner controller sees.

**Target-motion compensation** (``compensate``). The robot's motion relative to a target moving at
v_T, ṗ = v·e(θ) − v_T, is that of a virtual unicycle of heading θ' = angle(e(θ) − v_T/v). The inner
controller is shown the bearings relative to θ' and its action (v', ω') is read as the virtual
robot's: the real command turns the heading, within one step, to the direction of
v̂_T + v'·e(θ' + ω'·dt) and sets the speed to its length (the inner action itself where v̂_T = 0 or
the real velocity would be nearly zero).

**Speed-up around a moving target** (``speedup`` = k; needs compensation and ``"nearest"``). The
slow part of the virtual speed (its ``speedup_time`` average, weighted by how clearly the target
moves) is scaled by k on an orbit of the same radius: v' + e, ω' − e/d̂, e = (k − 1)·v̄'·w_room, so
the inner controller's own corrections keep their gain. w_room is 1 within ``speedup_band`` of the
circle with no robot within ``speedup_near`` + ``speedup_clear``, falls at once and rises over
``speedup_rise`` s: the extra speed comes after any safety filter inside, so it is withheld near
robots and off the circle.

**Phase lead while sped up** (``lead`` = λ periods): the range is shown λ·dt ahead, d̂ + λ·dt·w·ḋ,
ḋ from the filter and the last command (derivative feedback on the range).

**Integral action on the radius** (``radial_time`` = T_I): within ``radial_band`` of the circle
b ← b + (dt/T_I)·(d̂ − R), clipped to ±``radial_max``, is added to the range shown, so that a
controller that holds a steady radial offset settles where d̂ = R.

The estimator reads and returns the inner controller's own observation layout (``self.config``
is ``config``); it uses ``age`` and ``rates`` when present. The tuning history of every
parameter is in docs/log/2026-12-24-onboard-tuning.md.

**State and episodes.** Sized on the first ``act`` and kept between calls: call ``reset()`` when
an episode starts (``evaluation.evaluate`` does), or ``reset(mask)`` with a boolean mask over the
robots whose episodes restart. A batch of a different size starts a fresh state. ``act``
accepts any leading shape with the same number of robots as the state.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...core.config import EnclosingConfig
from ...core.dynamics import wrap_angle
from ...core.observation import RL_FIELDS, layout_for, rl_features
from .._common import check_wrapper_args, wrapper_reset
from ..base import real_observation
from .gap_filter import GapFilter
from .odometry import Odometry
from .params import EstimatorParams
from .target_filter import D_FLOOR, TargetFilter

#: Below this speed (m/s) a commanded velocity has no direction worth turning to.
_W_FLOOR = 0.01
#: Every bearing of the observation, with the flag that says it is measured.
_BEARINGS = (("alpha_target", "target_sensed"), ("relay_bearing", "relay_flag"),
             ("nearest_bearing", "nearest_flag"), ("ahead_bearing", "has_neighbour"),
             ("behind_bearing", "has_neighbour"))


class Estimator:
    """``inner`` (any controller reading ``config``'s observations) behind the estimator of the
    module docstring.

    Args:
        inner: the controller, with ``act(obs)``; a ``SafetyFilter`` is also given the readings.
        config: the configuration of the observations it reads and of the robot's own actuator.
        params: an ``EstimatorParams``, or its fields as keywords (not both).
    """

    def __init__(self, inner: Any, config: EnclosingConfig, params: EstimatorParams | None = None,
                 **kwargs: Any) -> None:
        check_wrapper_args(inner, config, "config", params, kwargs, "estimator")
        self.params = EstimatorParams.of(params if params is not None else kwargs)
        self.inner, self.config = inner, config
        self._layout = lay = layout_for(config)
        self._dim = lay.dim
        # the dead reckoning moves by the saturated action; a training wrapper whose action box is
        # smaller sets its own ``bound``
        self.odometry = Odometry(config.actuator_noise.delay,
                                 np.array([config.v_max, config.omega_max], dtype=np.float64))
        self.target = TargetFilter(self.params, config.dt)
        self.gaps = GapFilter(self.params, config.dt)
        self._rl = lay["y_e_norm"] if "y_e_norm" in lay.fields else None
        self._bearings = [(lay[f], lay[flag]) for f, flag in _BEARINGS if f in lay.fields]
        self._nn = (lay["nn_sin_bearing"], lay["nn_cos_bearing"]) if "nn_sin_bearing" in lay.fields else None
        self._n: int | None = None

    @property
    def bound(self) -> np.ndarray:
        """The saturation (v̄, ω̄) the world applies to a command, which the dead reckoning applies."""
        return self.odometry.bound

    @bound.setter
    def bound(self, value: np.ndarray) -> None:
        self.odometry.bound = value

    # ----------------------------------------------------------------- state
    def reset(self, rows: np.ndarray | None = None) -> None:
        """``reset()``: forget every robot's estimates (the next ``act`` starts new episodes);
        ``reset(mask)``: only those of the robots where the boolean ``mask`` (over the flattened
        robots) is True (their episodes restart). These are the only forms: an integer or an index
        array is refused with a ``ValueError`` naming it, state untouched (``reset(100)`` would
        restart robot row 100, not start 100 episodes). Passed on to the inner controller when it
        has a ``reset`` (a ``SafetyFilter``)."""
        mask = wrapper_reset(self.inner, rows, self._n, type(self).__name__)
        if mask is None:
            self._n = None
            return
        self.odometry.reset(mask)
        self.target.reset(mask)
        self.gaps.reset(mask)
        self.v_slow[mask] = 0.0
        self.room[mask] = 0.0
        self.radial[mask] = 0.0

    def _start(self, M: int) -> None:
        self._n = M
        self.odometry.start(M)
        self.target.start(M)
        self.gaps.start(M)
        self.v_slow = np.zeros(M)             # the virtual speed, averaged over speedup_time
        self.room = np.zeros(M)               # how free the robot is to speed up (rise-limited)
        self.radial = np.zeros(M)             # the integrated radial offset (m)

    def target_velocity(self) -> np.ndarray:
        """The estimated target velocity (M, 2), in each robot's odometry frame."""
        return self.target.x[:, 2:].copy()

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
            self.odometry.advance(self.config.dt)
            self.target.predict(self.odometry.pose, self.odometry.applied)
        lay, cfg = self._layout, self.config
        sensed = o[:, lay["target_sensed"]] > 0.5
        fresh = sensed & ((o[:, lay["age"]] == 0) if "age" in lay.fields else True)
        self.target.update(self.odometry.pose, fresh, o[:, lay["d_target"]], o[:, lay["alpha_target"]])
        ok = sensed & self.target.tracked
        rel = self.target.x[:, :2] - self.odometry.pose[:, :2]
        d_hat = np.hypot(rel[:, 0], rel[:, 1])
        th = self.odometry.pose[:, 2]
        alpha_hat = wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - th)
        v_prev = self.odometry.applied[:, 0]
        # the virtual heading: the direction of the motion relative to the target
        vt = self.target.x[:, 2:] if self.params.compensate else np.zeros((M, 2))
        ux = np.cos(th) - np.divide(vt[:, 0], v_prev, out=np.zeros(M), where=v_prev != 0.0)
        uy = np.sin(th) - np.divide(vt[:, 1], v_prev, out=np.zeros(M), where=v_prev != 0.0)
        speed_t = np.hypot(vt[:, 0], vt[:, 1])
        moving = ok & (np.abs(v_prev) > 2.0 * speed_t)
        th_v = np.where(moving, np.arctan2(uy, ux), th)
        turn = wrap_angle(th - th_v)  # bearings from θ' = bearings from θ + (θ − θ')
        boost = self._boost(ok & moving, o, d_hat, speed_t)
        # ṗ_rel = v·e(θ) − v_T, so −ṗ_rel = (wx, wy) and ḋ = r̂·(−ṗ_rel) seen from the robot
        wx, wy = vt[:, 0] - v_prev * np.cos(th), vt[:, 1] - v_prev * np.sin(th)
        dsafe = np.maximum(d_hat, D_FLOOR)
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
        mid = th - 0.5 * self.odometry.applied[:, 1] * cfg.dt
        mx, my = vt[:, 0] - v_prev * np.cos(mid), vt[:, 1] - v_prev * np.sin(mid)  # −ṗ_rel
        own_rate = np.where(ok, -(rel[:, 0] * my - rel[:, 1] * mx) / dsafe ** 2, 0.0)
        gaps = self.gaps.smooth(o[:, lay["has_neighbour"]] > 0.5, o[:, [lay["psi_minus"], lay["psi_plus"]]],
                                 own_rate)
        out[:, lay["psi_minus"]], out[:, lay["psi_plus"]] = gaps[:, 0], gaps[:, 1]
        if self._rl is not None:
            out[:, self._rl:self._rl + len(RL_FIELDS)] = rl_features(out[:, :10], cfg.R)
        if "d_target_rate" in lay.fields:  # α̇ = (r × −ṗ_rel)/d² − θ̇'
            out[:, lay["d_target_rate"]] = np.where(ok, d_rate, 0.0)
            out[:, lay["alpha_target_rate"]] = np.where(
                ok, (rel[:, 0] * wy - rel[:, 1] * wx) / dsafe ** 2 - self.odometry.applied[:, 1], 0.0)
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
        self.odometry.issue(phys)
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

