"""The target filter: a linear Kalman filter of the target's position and velocity in the robot's
odometry frame, with a constant-velocity model (white acceleration).

What the robot knows: its own dead reckoning (``odometry``) and its own readings (d̃_i0, α̃_i0)
of the target, relative to itself; not the world's noise levels. Each fresh reading becomes a
point z of the odometry frame, with the reading's covariance rotated from polar form (σ_d
radially, d·σ_α across the line of sight).

* **Measured noise** (``meas_noise_time`` > 0). The second difference z_k − 2z_{k−1} + z_{k−2} of
  a target moving steadily is white noise's alone (variance 6σ²); its radial and cross parts,
  averaged from ``sigma_d``, ``sigma_alpha`` as the prior and kept between ``sigma_min`` and them,
  are the readings' variance.
* **Manoeuvres.** The acceleration density is ``accel`` while the filter is consistent and grows
  up to ``accel_max`` as accel·(NIS̄/2)^``accel_power``, NIS̄ the mean normalised innovation
  squared over ``accel_time`` s (2 for a consistent 2-D reading).
* **Actuation noise** moves the true pose off the dead reckoning: re-anchored at the estimate,
  each step's error is a white step of the target point, σ_v·|v|·dt along the heading and
  d·σ_ω·|ω|·dt across the line of sight (``odo_v``, ``odo_omega``). It is added only once
  detected, latched for the episode: when the mean NIS over ``odo_time`` s exceeds ``odo_nis``,
  or when the target point *walks* (``_stats.random_walk``: the steps' lag-one product tells a
  walk from white noise; it dominates where ``_stats.dominant``). Once latched, the readings'
  noise is the white part of those running means (the prior would make the filter lag the drift).
* A stale reading (``age`` > 0 under dropout) is not used twice.
"""

from __future__ import annotations

import numpy as np

from . import _stats
from .params import EstimatorParams

#: A range below which the bearing's covariance is floored (m): d·σ_α vanishes at the target.
D_FLOOR = 0.05
#: The initial standard deviation of the target's velocity (m/s): a moving target is not known.
V0_STD = 1.0


class TargetFilter:
    """The target's (x, y, vx, vy) (M, 4) and covariance (M, 4, 4) in each robot's odometry frame.

    Args:
        params: the estimator's parameters (the fields named in the module docstring).
        dt: the control period (s).
    """

    def __init__(self, params: EstimatorParams, dt: float) -> None:
        self.params, self.dt = params, dt
        self._meas_prior = np.array([params.sigma_d ** 2, params.sigma_alpha ** 2])

    def start(self, M: int) -> None:
        """A fresh state for M robots: nothing tracked yet."""
        self.x = np.zeros((M, 4))            # target (x, y, vx, vy) in the odometry frame
        self.P = np.zeros((M, 4, 4))
        self.tracked = np.zeros(M, dtype=bool)
        self.nis = np.full(M, 2.0)            # mean normalised innovation squared (2 when consistent)
        self.nis_long = np.full(M, 2.0)       # the same over odo_time
        self.odo_on = np.zeros(M, dtype=bool)  # actuation noise detected
        self.z_hist = np.zeros((M, 2, 2))     # the last two fresh target points (newest first)
        self.z_count = np.zeros(M, dtype=np.int64)  # consecutive fresh readings
        self.noise_n = np.zeros(M, dtype=np.int64)  # second differences averaged into z_walk
        self.meas_var = np.tile(self._meas_prior, (M, 1))  # the readings' variance: range (m²), bearing (rad²)
        self.z_step = np.zeros((M, 2))        # the target point's last step less its mean (odometry frame)
        self.z_mean = np.zeros((M, 2))        # that mean (the target's motion over a step)
        self.z_steps = np.zeros(M, dtype=np.int64)  # steps averaged into it
        self.z_walk = np.zeros((M, 2, 3))     # its mean square, lag-one product (C0, C1), and Δ²/6: range, bearing

    def reset(self, rows: np.ndarray) -> None:
        """Restart the robots of the boolean mask ``rows``."""
        for arr in (self.x, self.P, self.z_hist, self.z_step, self.z_walk, self.z_mean):
            arr[rows] = 0.0
        self.meas_var[rows] = self._meas_prior
        self.z_count[rows] = 0
        self.noise_n[rows] = 0
        self.z_steps[rows] = 0
        self.tracked[rows] = False
        self.nis[rows] = 2.0
        self.nis_long[rows] = 2.0
        self.odo_on[rows] = False

    def predict(self, pose: np.ndarray, applied: np.ndarray) -> None:
        """Move the estimate on by one period; ``pose`` (M, 3): the dead reckoning at its end,
        ``applied`` (M, 2): the command applied over it."""
        prm, dt = self.params, self.dt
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
            self._odometry_noise(pose, applied)

    def _odometry_noise(self, pose: np.ndarray, applied: np.ndarray) -> None:
        """The applied action's error, once detected (module docstring), as process noise of the
        target point: along the heading by σ_v·|v|·dt, across the line of sight by d·σ_ω·|ω|·dt."""
        prm, dt, P = self.params, self.dt, self.P
        th = pose[:, 2]
        rel = self.x[:, :2] - pose[:, :2]
        d = np.hypot(rel[:, 0], rel[:, 1])
        e = rel / np.maximum(d, D_FLOOR)[:, None]
        s_v = (prm.odo_v * np.abs(applied[:, 0]) * dt) ** 2
        s_w = (prm.odo_omega * np.abs(applied[:, 1]) * dt * d) ** 2
        h = np.stack([np.cos(th), np.sin(th)], axis=-1)
        n_ = np.stack([-e[:, 1], e[:, 0]], axis=-1)
        # only once detected (latched): assumed always, it would stop the filter averaging noise;
        # or once the target point walks more than white noise explains (a walk dominating the
        # second difference: sensor noise alone never does), after meas_noise_time s of readings
        walk, white = self.drift()
        self.odo_on |= self.nis_long > prm.odo_nis
        dominant = _stats.dominant(walk, white, prm.drift_ratio, prm.sigma_min).any(axis=1)
        self.odo_on |= (self.noise_n * self.dt >= prm.meas_noise_time) & dominant
        s_v, s_w = np.where(self.odo_on, s_v, 0.0), np.where(self.odo_on, s_w, 0.0)
        P[:, :2, :2] += s_v[:, None, None] * h[:, :, None] * h[:, None, :]
        P[:, :2, :2] += s_w[:, None, None] * n_[:, :, None] * n_[:, None, :]

    def update(self, pose: np.ndarray, fresh: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> None:
        """Correct with the readings (d, α) (M,) where ``fresh``, taken from ``pose`` (M, 3)."""
        prm = self.params
        beta = pose[:, 2] + alpha
        cb, sb = np.cos(beta), np.sin(beta)
        z = pose[:, :2] + d[:, None] * np.stack([cb, sb], axis=-1)
        if prm.meas_noise_time > 0.0:
            self._measure_noise(fresh, z, cb, sb, d)
            # once actuation noise is detected, the readings' noise is the white part of the running
            # means (the slowly forgotten prior would make the filter lag the drift)
            var = np.where(self.odo_on[:, None], self.drift()[1], self.meas_var)
            var_r = np.clip(var[:, 0], prm.sigma_min ** 2, prm.sigma_d ** 2)
            var_t = np.maximum(d, D_FLOOR) ** 2 * np.clip(var[:, 1], prm.sigma_min ** 2, prm.sigma_alpha ** 2)
        else:
            var_r, var_t = prm.sigma_d ** 2, (np.maximum(d, D_FLOOR) * prm.sigma_alpha) ** 2
        Rm = np.empty((len(d), 2, 2))
        Rm[:, 0, 0] = var_r * cb ** 2 + var_t * sb ** 2
        Rm[:, 1, 1] = var_r * sb ** 2 + var_t * cb ** 2
        Rm[:, 0, 1] = Rm[:, 1, 0] = (var_r - var_t) * cb * sb
        first = fresh & ~self.tracked
        if first.any():
            self.x[first] = np.concatenate([z[first], np.zeros((int(first.sum()), 2))], axis=1)
            P0 = np.zeros((int(first.sum()), 4, 4))
            P0[:, :2, :2] = Rm[first]
            P0[:, 2, 2] = P0[:, 3, 3] = V0_STD ** 2
            self.P[first] = P0
            self.tracked |= first
        upd = fresh & ~first
        if upd.any():
            self._correct(upd, z, Rm)

    def _correct(self, upd: np.ndarray, z: np.ndarray, Rm: np.ndarray) -> None:
        """The Kalman update of the rows ``upd`` by the points z (M, 2) of covariance Rm (M, 2, 2)."""
        prm = self.params
        x, P = self.x[upd], self.P[upd]
        S = P[:, :2, :2] + Rm[upd]
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        Si = np.stack([np.stack([S[:, 1, 1], -S[:, 0, 1]], -1), np.stack([-S[:, 1, 0], S[:, 0, 0]], -1)], -2)
        Si /= det[:, None, None]
        K = P[:, :, :2] @ Si                                   # (m, 4, 2)
        innov = z[upd] - x[:, :2]
        nis = np.einsum("ki,kij,kj->k", innov, Si, innov)
        lam = self.dt / prm.accel_time
        self.nis[upd] = (1.0 - lam) * self.nis[upd] + lam * nis
        lam = self.dt / prm.odo_time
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
            return np.stack([v[:, 0] * cb + v[:, 1] * sb, (-v[:, 0] * sb + v[:, 1] * cb) / np.maximum(d, D_FLOOR)],
                            axis=-1)

        d2 = polar(_stats.second_difference(z, self.z_hist))
        use, lam = fresh & (self.z_count >= 2), self.dt / self.params.meas_noise_time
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
        self.z_mean = _stats.blend(self.z_mean, raw, _stats.running_rate(self.z_steps, lam), one[:, None])
        step = raw - self.z_mean
        e, e_prev = polar(step), polar(self.z_step)
        self.z_walk = _stats.blend(self.z_walk, np.stack([e ** 2, e * e_prev, d2 ** 2 / 6.0], axis=-1),
                                   _stats.running_rate(self.noise_n, lam)[..., None], use[:, None, None])
        self.z_step = np.where(one[:, None], step, 0.0)
        self.z_hist = _stats.push(self.z_hist, z, fresh)
        self.z_count = np.where(fresh, self.z_count + 1, 0)

    def drift(self) -> tuple[np.ndarray, np.ndarray]:
        """The target point's random walk per step and its readings' white-noise variance, each
        (M, 2): range (m²), bearing (rad²), from the running means of ``_measure_noise``."""
        walk = _stats.random_walk(self.z_walk[..., :2], self.params.drift_margin)
        return walk, np.maximum(self.z_walk[..., 2] - walk / 3.0, 0.0)
