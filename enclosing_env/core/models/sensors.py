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


@kernel
def _noise_kernel(d, alpha, has, psi_minus, psi_plus, next_idx, prev_idx, relay, relay_dist, relay_bearing,
                  nn_flag, nn_dist, nn_bearing, use_nearest, nb, use_neighbours, xi, sigma_d, sigma_a, sigma_psi,
                  R, r0, sensing_radius, fout, bout, iout):
    """fout (14, B, n): d, α, y_e, θ_e, ψ⁻, ψ⁺, relay distance and bearing, nearest distance and
    bearing, then (in ``nb``'s order, 4 rows) the neighbours' readings; bout (3, B, n): in D0, in
    range, has a neighbour; iout (2, B, n): next and previous neighbour."""
    B, n = d.shape
    for b in prange(B):
        for i in range(n):
            x = xi[b, i]
            dn, an, y_e, th_e, in_d0, in_rng = _noisy_target(d[b, i], alpha[b, i], x[0], x[1], sigma_d, sigma_a,
                                                             R, r0)
            h = has[b, i] and in_rng
            fout[0, b, i], fout[1, b, i], fout[2, b, i], fout[3, b, i] = dn, an, y_e, th_e
            fout[4, b, i] = _clip(psi_minus[b, i] + sigma_psi * x[2], 0.0, TWO_PI) if h else 0.0
            fout[5, b, i] = _clip(psi_plus[b, i] + sigma_psi * x[3], 0.0, TWO_PI) if h else 0.0
            r = relay[b, i]
            fout[6, b, i] = _clip(relay_dist[b, i] + sigma_d * x[4], 0.0, sensing_radius) if r else 0.0
            fout[7, b, i] = _noisy_bearing(relay_bearing[b, i], sigma_a, x[5]) if r else 0.0
            if use_nearest:
                f = nn_flag[b, i]
                fout[8, b, i] = _noisy_distance(nn_dist[b, i], sigma_d, x[6]) if f else 0.0
                fout[9, b, i] = _noisy_bearing(nn_bearing[b, i], sigma_a, x[7]) if f else 0.0
            if use_neighbours:
                for c in range(4):
                    if not h:
                        fout[10 + c, b, i] = 0.0
                    elif c % 2 == 0:
                        fout[10 + c, b, i] = _noisy_distance(nb[c, b, i], sigma_d, x[8 + c])
                    else:
                        fout[10 + c, b, i] = _noisy_bearing(nb[c, b, i], sigma_a, x[8 + c])
            bout[0, b, i], bout[1, b, i], bout[2, b, i] = in_d0, in_rng, h
            iout[0, b, i] = next_idx[b, i] if h else -1
            iout[1, b, i] = prev_idx[b, i] if h else -1


def add_noise(noise: SensorNoise, m: Measurements, xi: np.ndarray, R: float, r0: float,
              sensing_radius: float = np.inf) -> Measurements:
    """The measurements robots observe: ``m`` with noise added. ``xi`` (B, n, 12): standard normal
    draws in ``NOISE_COLUMNS`` order. φ (not observed) is left true. A relay reading is kept
    within [0, sensing_radius] (a robot is relayed only while it is within range)."""
    if not noise.noisy:
        return m
    B, n = m.d.shape
    sep, rl, nn, nbr = m.sep, m.relay, m.nearest, m.neighbours
    fout = np.empty((14, B, n))
    bout = np.empty((3, B, n), dtype=bool)
    iout = np.empty((2, B, n), dtype=sep.next_idx.dtype)
    nb = (np.stack([nbr.ahead_dist, nbr.ahead_bearing, nbr.behind_dist, nbr.behind_bearing]) if nbr is not None
          else fout[:4])
    _noise_kernel(m.d, m.alpha, sep.has_neighbour, sep.psi_minus, sep.psi_plus, sep.next_idx, sep.prev_idx,
                  rl.flag, rl.dist, rl.bearing, rl.flag if nn is None else nn.flag, m.d if nn is None else nn.dist,
                  m.d if nn is None else nn.bearing, nn is not None, nb, nbr is not None,
                  np.asarray(xi, dtype=np.float64), float(noise.d), float(noise.alpha), float(noise.psi), float(R),
                  float(r0), float(sensing_radius), fout, bout, iout)
    has = bout[2]
    new_sep = Separation(fout[4], fout[5], has, iout[0], iout[1])
    relay = Relay(rl.flag, rl.idx, fout[6], fout[7])
    nearest = None if nn is None else Nearest(nn.flag, fout[8], fout[9])
    nb_out = None if nbr is None else Neighbours(fout[10], fout[11], fout[12], fout[13])
    return dataclasses.replace(m, d=fout[0], alpha=fout[1], y_e=fout[2], theta_e=fout[3], in_d0=bout[0],
                               in_range=bout[1], sep=new_sep, relay=relay, nearest=nearest, neighbours=nb_out)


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
