"""Sensing imperfections: Gaussian measurement noise and dropout.

Per robot and control step, independent Gaussian noise on every measured quantity:

* d_i0 and the distances to other robots (relay, nearest robot, neighbours): σ_d (m); a noisy
  distance is floored at 0 (a range sensor never reads a negative distance), and a relay
  distance capped at the sensing radius;
* α_i0 and the bearings of other robots: σ_α (rad), wrapped to [−π, π);
* ψ⁻, ψ⁺: σ_ψ (rad), clamped to [0, 2π].

The flags come from the noisy readings: "in range" is r0 ≤ d̃_i0 ≤ 2R (a robot may believe it is
in D0 when it is not), and a robot reports its neighbour gaps only while it believes itself in
range. Whether the target or another robot is detected at all is physical (the true distance
against the sensing radius): noise changes readings, it does not create or delete them.

Dropout: with probability p per robot and step the robot gets no fresh reading; its observation
repeats the previous one and its ``age`` counts the steps since the last fresh reading.

The true record stays untouched: rewards, metrics and infos use it (``core.step``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..dynamics import _clip, _fmax
from ..jit import TWO_PI, inline, kernel, prange, wrap
from ..sensing import Measurements, Nearest, Neighbours, Relay, Separation, _orbit_error, _range_flag
from ..validation import real_in

#: Columns of the per-step normal draws (fixed, so a stream's use never depends on the options).
NOISE_COLUMNS = ("d", "alpha", "psi_minus", "psi_plus", "relay_dist", "relay_bearing",
                 "nearest_dist", "nearest_bearing", "ahead_dist", "ahead_bearing", "behind_dist",
                 "behind_bearing")


@dataclass(frozen=True)
class SensorNoise:
    """σ of the Gaussian noise on distances (``d``, m), bearings (``alpha``, rad) and separation
    angles (``psi``, rad), and the dropout probability (``dropout``, in [0, 1))."""

    d: float = 0.0
    alpha: float = 0.0
    psi: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        for name in ("d", "alpha", "psi"):
            object.__setattr__(self, name, real_in(f"sensor_noise.{name}", getattr(self, name), 0.0, 1e6))
        object.__setattr__(self, "dropout", real_in("sensor_noise.dropout", self.dropout, 0.0, 1.0,
                                                    high_open=True))

    @property
    def noisy(self) -> bool:
        return self.d > 0.0 or self.alpha > 0.0 or self.psi > 0.0

    @property
    def active(self) -> bool:
        return self.noisy or self.dropout > 0.0


@inline
def _noisy_distance(x: float, sigma_d: float, xi: float) -> float:
    """A range reading: x + σ_d·ξ, floored at 0."""
    return _fmax(x + sigma_d * xi, 0.0)


@inline
def _noisy_bearing(x: float, sigma_a: float, xi: float) -> float:
    """A bearing reading: x + σ_α·ξ, wrapped to [−π, π)."""
    return wrap(x + sigma_a * xi)


@inline
def _noisy_target(d: float, alpha: float, xi_d: float, xi_a: float, sigma_d: float, sigma_a: float, R: float,
                  r0: float):
    """The noisy target reading and what follows from it: (d̃, α̃, y_e, θ_e, in D0, in range),
    y_e = d̃ − R, θ_e = wrap(−α̃ − π/2), in D0: d̃ ≤ 2R, in range: r0 ≤ d̃ ≤ 2R (as
    ``sensing.orbit_errors`` and ``sensing.range_flags``)."""
    dn = _noisy_distance(d, sigma_d, xi_d)
    an = _noisy_bearing(alpha, sigma_a, xi_a)
    y_e, theta_e = _orbit_error(dn, an, R)
    in_d0, in_range = _range_flag(dn, R, r0)
    return dn, an, y_e, theta_e, in_d0, in_range


class NoiseParams(NamedTuple):
    """The noise model and the geometry the noisy flags need."""

    sigma_d: float
    sigma_alpha: float
    sigma_psi: float
    R: float
    r0: float
    sensing_radius: float
    nearest: bool           # the nearest robot is measured
    neighbours: bool        # the two angular neighbours are measured


class Readings(NamedTuple):
    """The measured quantities, (B, n) each: the true ones in, the noisy ones out. Without the
    nearest robot or the neighbours, their fields are any (B, n) arrays, neither read nor written."""

    d: np.ndarray
    alpha: np.ndarray
    y_e: np.ndarray
    theta_e: np.ndarray
    in_d0: np.ndarray
    in_range: np.ndarray
    has_neighbour: np.ndarray
    psi_minus: np.ndarray
    psi_plus: np.ndarray
    next_idx: np.ndarray
    prev_idx: np.ndarray
    relay: np.ndarray
    relay_dist: np.ndarray
    relay_bearing: np.ndarray
    nn_flag: np.ndarray
    nn_dist: np.ndarray
    nn_bearing: np.ndarray
    ahead_dist: np.ndarray
    ahead_bearing: np.ndarray
    behind_dist: np.ndarray
    behind_bearing: np.ndarray


@kernel
def _noise_kernel(m, xi, p, out):
    """``out`` (Readings) = the readings ``m`` with the noise of the draws xi (B, n, 12,
    NOISE_COLUMNS order): noisy target reading and its flags, ψ± only while the robot believes
    itself in range, the relay, the nearest robot and the neighbours."""
    B, n = m.d.shape
    for b in prange(B):
        for i in range(n):
            x = xi[b, i]
            dn, an, y_e, th_e, in_d0, in_rng = _noisy_target(m.d[b, i], m.alpha[b, i], x[0], x[1], p.sigma_d,
                                                             p.sigma_alpha, p.R, p.r0)
            h = m.has_neighbour[b, i] and in_rng
            out.d[b, i], out.alpha[b, i], out.y_e[b, i], out.theta_e[b, i] = dn, an, y_e, th_e
            out.in_d0[b, i], out.in_range[b, i], out.has_neighbour[b, i] = in_d0, in_rng, h
            out.psi_minus[b, i] = _clip(m.psi_minus[b, i] + p.sigma_psi * x[2], 0.0, TWO_PI) if h else 0.0
            out.psi_plus[b, i] = _clip(m.psi_plus[b, i] + p.sigma_psi * x[3], 0.0, TWO_PI) if h else 0.0
            out.next_idx[b, i] = m.next_idx[b, i] if h else -1
            out.prev_idx[b, i] = m.prev_idx[b, i] if h else -1
            r = m.relay[b, i]
            out.relay[b, i] = r
            out.relay_dist[b, i] = _clip(m.relay_dist[b, i] + p.sigma_d * x[4], 0.0, p.sensing_radius) if r else 0.0
            out.relay_bearing[b, i] = _noisy_bearing(m.relay_bearing[b, i], p.sigma_alpha, x[5]) if r else 0.0
            if p.nearest:
                f = m.nn_flag[b, i]
                out.nn_flag[b, i] = f
                out.nn_dist[b, i] = _noisy_distance(m.nn_dist[b, i], p.sigma_d, x[6]) if f else 0.0
                out.nn_bearing[b, i] = _noisy_bearing(m.nn_bearing[b, i], p.sigma_alpha, x[7]) if f else 0.0
            if p.neighbours:
                out.ahead_dist[b, i] = _noisy_distance(m.ahead_dist[b, i], p.sigma_d, x[8]) if h else 0.0
                out.ahead_bearing[b, i] = _noisy_bearing(m.ahead_bearing[b, i], p.sigma_alpha, x[9]) if h else 0.0
                out.behind_dist[b, i] = _noisy_distance(m.behind_dist[b, i], p.sigma_d, x[10]) if h else 0.0
                out.behind_bearing[b, i] = _noisy_bearing(m.behind_bearing[b, i], p.sigma_alpha, x[11]) if h else 0.0


def _readings(m: Measurements) -> Readings:
    """The ``Readings`` of a ``Measurements`` record (views)."""
    sep, rl, nn, nb = m.sep, m.relay, m.nearest, m.neighbours
    nn_fields = (rl.flag, m.d, m.d) if nn is None else (nn.flag, nn.dist, nn.bearing)
    nb_fields = (m.d,) * 4 if nb is None else (nb.ahead_dist, nb.ahead_bearing, nb.behind_dist, nb.behind_bearing)
    return Readings(m.d, m.alpha, m.y_e, m.theta_e, m.in_d0, m.in_range, sep.has_neighbour, sep.psi_minus,
                    sep.psi_plus, sep.next_idx, sep.prev_idx, rl.flag, rl.dist, rl.bearing, *nn_fields, *nb_fields)


def add_noise(noise: SensorNoise, m: Measurements, xi: np.ndarray, R: float, r0: float,
              sensing_radius: float = np.inf) -> Measurements:
    """The measurements robots observe: ``m`` with noise added. ``xi`` (B, n, 12): standard normal
    draws in ``NOISE_COLUMNS`` order. φ (not observed) is left true. A relay reading is kept
    within [0, sensing_radius] (a robot is relayed only while it is within range)."""
    if not noise.noisy:
        return m
    nn, nbr = m.nearest, m.neighbours
    true = _readings(m)
    out = Readings._make(np.empty_like(a) for a in true)
    p = NoiseParams(float(noise.d), float(noise.alpha), float(noise.psi), float(R), float(r0), float(sensing_radius),
                    nn is not None, nbr is not None)
    _noise_kernel(true, np.asarray(xi, dtype=np.float64), p, out)
    new_sep = Separation(out.psi_minus, out.psi_plus, out.has_neighbour, out.next_idx, out.prev_idx)
    relay = Relay(m.relay.flag, m.relay.idx, out.relay_dist, out.relay_bearing)
    nearest = None if nn is None else Nearest(nn.flag, out.nn_dist, out.nn_bearing)
    nb_out = None if nbr is None else Neighbours(out.ahead_dist, out.ahead_bearing, out.behind_dist, out.behind_bearing)
    return dataclasses.replace(m, d=out.d, alpha=out.alpha, y_e=out.y_e, theta_e=out.theta_e, in_d0=out.in_d0,
                               in_range=out.in_range, sep=new_sep, relay=relay, nearest=nearest, neighbours=nb_out)


@kernel
def _hold_kernel(fresh, new, last, out):
    B, n, c = out.shape
    for b in prange(B):
        for i in range(n):
            src = new if fresh[b, i] else last
            for q in range(c):
                out[b, i, q] = src[b, i, q]


def hold(fresh: np.ndarray, new: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Dropout: ``new`` rows where a fresh reading arrived (``fresh`` (B, n)), else ``last``."""
    if new.shape != last.shape or new.ndim != 3 or new.dtype != last.dtype:  # not the step's rows
        return np.where(fresh[..., None], new, last)
    out = np.empty(new.shape, dtype=new.dtype)
    _hold_kernel(fresh, new, last, out)
    return out
