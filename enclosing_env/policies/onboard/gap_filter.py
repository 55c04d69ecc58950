"""The gap filter: the two neighbour gaps ψ⁻, ψ⁺, filtered.

What the robot knows: its own readings of the gaps and its own clockwise rate around the target
(from its own motion and the target filter, relative quantities only); not the neighbours' rates
nor the world's noise level.

Each gap is predicted from the robot's own rate (this keeps its own feedback free of filter lag)
and an estimated rate of the neighbour, then corrected by the reading with gain g and the
neighbour's rate with gain ``psi_rate_gain``·(g/``psi_gain``)². g = clip((``psi_noise_ref``/σ̂)²,
``psi_gain_min``, ``psi_gain``), σ̂² the gaps' noise measured from the readings alone (the mean,
over ``psi_noise_time`` s, of (z_k − 2z_{k−1} + z_{k−2})²/6), not from the filter's residuals,
which its own lag would inflate. A gap whose own walk dominates (actuation noise moves the robots
at random around the circle) is corrected with at least the steady-state Kalman gain of that walk
(``_stats.walk_gain``). A gap restarts from its reading when it jumps by more than
min(``psi_jump``, ``psi_jump_frac`` × the gap) (a neighbour changed, appeared or vanished) or when
the robot had no neighbour.
"""

from __future__ import annotations

import numpy as np

from . import _stats
from .params import EstimatorParams


class GapFilter:
    """ψ± (M, 2) and the neighbours' clockwise rates (M, 2) of M robots.

    Args:
        params: the estimator's parameters (the ``psi_*`` fields, ``drift_margin``, ``drift_ratio``,
            ``sigma_min``).
        dt: the control period (s).
    """

    def __init__(self, params: EstimatorParams, dt: float) -> None:
        self.params, self.dt = params, dt

    def start(self, M: int) -> None:
        """A fresh state for M robots: no gap tracked yet."""
        self.psi = np.zeros((M, 2))
        self.psi_on = np.zeros(M, dtype=bool)
        self.nu = np.zeros((M, 2))            # clockwise rates of the robots behind and ahead (rad/s)
        self.psi_var = np.zeros((M, 2))       # the gaps' measured noise variance (rad²)
        self.psi_z = np.zeros((M, 2, 2))      # the last two gap readings (newest first)
        self.psi_count = np.zeros(M, dtype=np.int64)  # readings since the gaps' last restart
        self.psi_step = np.zeros((M, 2))      # the gaps' last step less its prediction
        self.psi_walk = np.zeros((M, 2, 2))   # its mean square and lag-one product (C0, C1)

    def reset(self, rows: np.ndarray) -> None:
        """Restart the robots of the boolean mask ``rows``."""
        for arr in (self.psi, self.nu, self.psi_var, self.psi_z, self.psi_step, self.psi_walk):
            arr[rows] = 0.0
        self.psi_on[rows] = False
        self.psi_count[rows] = 0

    def smooth(self, has: np.ndarray, gaps: np.ndarray, own_rate: np.ndarray) -> np.ndarray:
        """ψ± (M, 2) filtered (module docstring) from the readings ``gaps`` (M, 2) where ``has`` (M,)
        and the robot's own clockwise rate ``own_rate`` (M,); the readings where there is none."""
        prm, dt = self.params, self.dt
        # ψ⁻ grows with the robot's own rate and shrinks with the robot behind's; ψ⁺ the reverse
        pred = self.psi + dt * np.stack([own_rate - self.nu[:, 0], self.nu[:, 1] - own_rate], axis=1)
        resid = gaps - pred
        # a neighbour changed: a jump beyond psi_jump, or beyond psi_jump_frac of the gap (a large
        # team's gaps are smaller than psi_jump)
        jump = np.minimum(prm.psi_jump, prm.psi_jump_frac * np.maximum(gaps, pred))
        restart = has & (~self.psi_on | (np.abs(resid) > jump).any(axis=1))
        # the gaps' noise from the readings alone: only across three readings with no restart in between
        track = has & ~restart
        second = track & (self.psi_count >= 2)
        lam, d2 = dt / prm.psi_noise_time, _stats.second_difference(gaps, self.psi_z)
        self.psi_var = np.where(second[:, None], (1.0 - lam) * self.psi_var + lam * d2 ** 2 / 6.0, self.psi_var)
        # a gap also walks at random (actuation noise): its step less the predicted one tells how much
        first = track & (self.psi_count >= 1)
        step = np.where(first[:, None], gaps - self.psi_z[:, 0] - (pred - self.psi), 0.0)
        self.psi_walk[..., 0] = _stats.blend(self.psi_walk[..., 0], step ** 2, lam, first[:, None])
        self.psi_walk[..., 1] = _stats.blend(self.psi_walk[..., 1], step * self.psi_step, lam, second[:, None])
        self.psi_step = step
        self.psi_count = np.where(track, self.psi_count + 1, np.where(has, 1, 0))
        self.psi_z = _stats.push(self.psi_z, gaps, has)
        g, b = self._gains(resid)
        nu = self.nu + (b / dt) * resid * np.array([-1.0, 1.0])
        self.psi = np.where(restart[:, None], gaps, np.where(has[:, None], pred + g * resid, self.psi))
        # a restarted pair of gaps assumes its neighbours move as the robot does
        self.nu = np.where(restart[:, None], own_rate[:, None], np.where(has[:, None], nu, self.nu))
        self.psi_on = has
        return np.where(has[:, None], self.psi, gaps)

    def _gains(self, resid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The gains (M, 2) of the gaps and of the neighbours' rates, from the measured noise."""
        prm = self.params
        if prm.psi_noise_ref > 0.0:
            g = np.clip(prm.psi_noise_ref ** 2 / np.maximum(self.psi_var, 1e-300), prm.psi_gain_min, prm.psi_gain)
        else:
            g = np.full_like(resid, prm.psi_gain)
        b = prm.psi_rate_gain * (g / prm.psi_gain) ** 2  # the rates' gain falls as the square (α-β)
        # a gap whose walk dominates its second difference (actuation noise; also a law's own
        # unpredicted approach, read exactly) is followed as a walk is, up to the reading itself
        walk = _stats.random_walk(self.psi_walk, prm.drift_margin)
        white = np.maximum(self.psi_var - walk / 3.0, 0.0)
        g = np.where(_stats.dominant(walk, white, prm.drift_ratio, prm.sigma_min),
                     np.maximum(g, _stats.walk_gain(walk, white)), g)
        return g, b
