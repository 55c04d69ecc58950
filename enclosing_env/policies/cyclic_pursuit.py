"""Cyclic pursuit of the robot ahead with a target term (``cyclic_pursuit``).

Sources: Marshall, Broucke & Francis, "Formations of vehicles in cyclic pursuit", IEEE TAC 49(11)
2004 (MBF04): each vehicle pursues the next one; with the pursuit direction rotated by a fixed
angle the vehicles settle on an evenly spaced circle (a regular polygon formation), whose centre
and radius depend on the initial state. Kim & Sugie, "Cooperative control for target-capturing
task based on a cyclic pursuit strategy", Automatica 43 (2007) (KS07): the same rotated pursuit
written relative to a target, plus a target term, so that the circle is centred on the target.

**Law (planar velocity of robot i, in its own frame).** With a_i the position of the robot ahead
(the pre-neighbour, whose ray defines ψ⁺; observation group ``"neighbours"``: ahead_distance,
ahead_bearing), p_i = d_i0·(cos α_i0, sin α_i0) the target's position and p̂_i = p_i/d_i0:

    u_i = k_p·Rot(β)·a_i  +  k_r·(d_i0 − R)·p̂_i,            β = π/n,  k_p = v0 / (2R·sin(π/n)).

On the evenly spaced circle of radius R the chord a_i to the robot ahead (clockwise, gap 2π/n) is
the clockwise tangent rotated clockwise by π/n, so Rot(+π/n)·a_i is the tangent at speed v0; a
larger gap ahead gives a longer chord and a faster robot (the MBF04/KS07 spacing mechanism), and
the radial term removes the range error. Without a neighbour the pursuit term is replaced by the
tangent itself: u_i = v0·Rot(π/2)·p̂_i + k_r·(d_i0 − R)·p̂_i. KS07's target term (attraction to the
target balanced by a slightly larger rotation) is replaced here by the explicit range feedback
k_r·(d_i0 − R) of the single-integrator form of the public re-implementations (linearised; its cubic
(|x − c|² − R²) version is not used). The rotation β needs n: like KS07 we give the designer n
(``config.n_agents``); the paper's robots do not know n.

**Unicycle mapping.** With e_i = atan2(u_y, u_x) the angle of u_i from the heading:
v = u_x (the projection on the heading; negative means reversing), ω = k_ω·e_i − v·cos θ_e/d_i0.
The last term is the rate at which the clockwise tangent turns for a robot moving at v (reduced
dynamics (2)), so on the circle θ̇_e = −k_ω θ_e. (MBF04 uses ω = k·α with a constant speed; the
near-identity point-offset map of that form needs an offset ℓ with v0·dt/ℓ < 2 to be stable in
discrete time, which would put the heading point ℓ ≈ 0.05R off the robot.)
Outside D0 or without a target reading: the tracking law of ``HybridPolicy`` (docs/model.md §4).

Parameters: ``speed`` v0 (default c·R = 0.5·R m/s), ``k_r`` (1/s, default 1), ``k_omega``
(1/s, default 4), ``beta`` (rad, default π/n), ``k_alpha`` (fallback, default 2).

Measured (tests; dt = 0.05, n = 5, 40 in-range starts, 40 s): 82.5 % of the episodes end on the
evenly spaced clockwise circle (tol 0.05 and 0.01 alike; median convergence 14.4 s, max 18.5 s,
no D0 exit); every other episode is the pursuit's **rendezvous mode** — the team collapses to one
point and stays there (min distance ~1e-9 m): for the front robot of a bunched team the "robot
ahead" sits just behind it across the big gap, its chord is short, so it is slow as well (the chord
is not monotone in the gap beyond ψ⁺ = π). Larger β (1.1·π/n) or other k_r did not remove it. We
kept the law as written above rather than patch it. It is **not** KS07's law as published: the
pursuit term follows MBF04/KS07, but the target term is the stand-in range feedback described
above, so figures of this controller are not figures of KS07.

Verified: the chord/tangent geometry and the signs above by derivation. Not verified: the exact
form of KS07's law and its gains (we could not retrieve the paper with the search tools); the
closed loop of this variant is measured in the tests, not proved.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.config import EnclosingConfig
from ._common import D_FLOOR, LocalController, check_param, tracking_fallback


class CyclicPursuitPolicy(LocalController):
    """Rotated cyclic pursuit of the robot ahead plus range feedback (module docstring)."""

    required_extras: tuple[str, ...] = ("neighbours",)

    def __init__(self, config: EnclosingConfig, *, speed: float | None = None, k_r: float = 1.0,
                 k_omega: float = 4.0, beta: float | None = None, k_alpha: float = 2.0) -> None:
        super().__init__(config)
        R, n = config.R, config.n_agents
        self.speed = check_param("speed", 0.5 * R if speed is None else speed, low=0.0, low_open=True,
                                 high=config.v_max)
        self.k_r = check_param("k_r", k_r, low=0.0)
        self.k_omega = check_param("k_omega", k_omega, low=0.0, low_open=True)
        self.beta = check_param("beta", math.pi / max(n, 2) if beta is None else beta,
                                low=-math.pi, high=math.pi)
        self.k_alpha = check_param("k_alpha", k_alpha, low=0.0)
        chord = 2.0 * R * math.sin(math.pi / max(n, 2))
        self.k_p = self.speed / chord

    def _law(self, f: dict[str, np.ndarray]) -> np.ndarray:
        R = self.config.R
        d, alpha = f["d_target"], f["alpha_target"]
        inside = (f["target_sensed"] > 0.5) & (d <= 2.0 * R)
        ph = np.stack([np.cos(alpha), np.sin(alpha)], axis=-1)             # p̂ (unit, even at d = 0)
        tangent = np.stack([-ph[..., 1], ph[..., 0]], axis=-1)              # Rot(π/2)·p̂: clockwise tangent
        ab = f["ahead_bearing"] + self.beta
        pursuit = (self.k_p * f["ahead_distance"])[..., None] * np.stack([np.cos(ab), np.sin(ab)], axis=-1)
        has = (f["has_neighbour"] > 0.5)[..., None]
        u = np.where(has, pursuit, self.speed * tangent) + (self.k_r * (d - R))[..., None] * ph
        v = u[..., 0]
        e = np.arctan2(u[..., 1], u[..., 0])
        w = self.k_omega * e - v * np.cos(f["theta_e"]) / np.maximum(d, D_FLOOR)
        law = np.stack([v, w], axis=-1)
        return np.where(inside[..., None], law, tracking_fallback(f, self.speed, self.k_alpha))


__all__ = ["CyclicPursuitPolicy"]
