"""Ceccarelli, Di Marco, Garulli & Giannitrapani, "Collective circular motion of multi-vehicle
systems", Automatica 44(12) 2008, 3025–3035 (``ceccarelli``).

Unicycles at a constant speed v steer only:

    ω_i = k_b·g(ρ_i; c_b, ρ_0)·α_i + Σ_{j ∈ N_i} k_v·g(ρ_ij; c_v, d_0)·β_ij,
    g(ρ; c, ρ_0) = ln(((c − 1)·ρ + ρ_0) / (c·ρ_0))          (the paper's eq. (5); zero at ρ = ρ_0)

with ρ_i = d_i0, α_i the bearing of the beacon (the target) wrapped into a window set by the
constant ψ, β_ij the bearing of vehicle j wrapped into (−π, π], and N_i the vehicles with ρ_ij < d_s
or inside the cone |β_ij| < α_v with ρ_ij < d_l. The beacon term (g > 0 beyond ρ_0) turns the
vehicle towards the beacon when far and away from it when close; the neighbour term repels
(ρ_ij < d_0, g < 0) or attracts (ρ_ij > d_0).

**Direction of rotation.** The public re-implementation (xsro/cooperative-fencing-simulation,
``circular2008ceccarelli_car/rhs.m``, read with the search tools) takes γ = bearing mod 2π ∈ [0, 2π)
and α = γ if γ ≤ ψ else γ − 2π, with ψ = 7π/4; its single-vehicle equilibrium is then
counter-clockwise (target on the left, α = π/2: k_b·g(ρ*)·π/2 = v/ρ*, ρ* ≈ 26.7 for its v = 1,
k_b = 0.05, c_b = 2, ρ_0 = 12; a clockwise circle would need g < 0, i.e. ρ < ρ_0, where
|k_b g|·3π/2 < v/ρ — no solution). Mirroring the plane (γ → 2π − γ, ω → −ω) gives the clockwise
law used here: α = γ if γ < ψ_cw else γ − 2π, ψ_cw = 2π − 7π/4 = π/4, i.e. α ∈ [ψ_cw − 2π, ψ_cw);
the equilibrium has the target on the right (α = −π/2) and ω = −v/ρ. β_ij is mirrored likewise
(the wrap into (−π, π] becomes [−π, π), which is what the observation gives).

**Scaling to the project.** The re-implementation's lengths are rescaled by s = R/ρ* (ρ* its
single-vehicle radius above) and its gains by v/(v_ref·s), so that its geometry is kept and the
single-vehicle circle has radius R: ρ_0 = 0.4498R, d_0 = 0.3748R, d_s = 0.1124R, d_l = 0.4498R,
α_v = π/4, c_b = c_v = 2; v = c·R (default c = 0.5 as in the paper); k_b is then solved from
k_b·g(R; c_b, ρ_0)·π/2 = v/R (0.667 1/s at R = 3, v = 1.5) and k_v = 0.09·v/(1·s) (1.20).

**Neighbours from the observation.** The law sums over all vehicles in N_i; a robot here observes
at most three: the robots ahead and behind (group ``"neighbours"``, required) and the nearest
(group ``"nearest"``, used when present, counted once if it is also the robot ahead or behind).
With n = 5 on the circle of radius R the chord 2R·sin(π/5) = 1.18R exceeds d_l and d_s, so at the
formation no neighbour is in N_i — as in the re-implementation's scale (chord ≫ d_l for 8 vehicles).
Without a target reading: the tracking law of ``HybridPolicy`` (docs/model.md §4).

Guarantees (the paper's abstract): global asymptotic stability of the circular motion with the
prescribed direction for a single vehicle; local stability of multi-vehicle equilibria under
conditions on the parameters. Not verified: the paper's own parameter values and conditions (we
read only the re-implementation); whether its multi-vehicle equilibria are evenly spaced.

Measured (tests; dt = 0.05, n = 5, 20 in-range starts, 60 s, obs_extras = ("nearest",
"neighbours")): in 90 % of the episodes every robot ends within 0.05 of the clockwise circle of
radius R (|y_e| and |θ_e|; the other two have one robot 0.08–0.10 m off, still interacting with a
close neighbour); the spacing is **not** controlled — success at tol 0.05 is 0 %, final spacing
error ≥ 0.49 rad in every episode. The neighbour term does avoid collisions: minimum pairwise
distance 0.108 m over all episodes, none below 0.1 m, against 0.0072 m and 50 % of the episodes
below 0.1 m with k_v = 0 (the beacon term alone puts every robot on the circle within 5e-4 m).
Widening the visibility to the formation's chord (d_l = 4, d_0 = 3.53) did not space the robots
either within 60 s (5 % success) and degraded the radius. ``ceccarelli`` stays as published.

**Variant ``ceccarelli_wide``** (``CeccarelliWidePolicy``): the source's regime does not fit the
task — its visibility d_l = 0.45R is shorter than the formation's chord 2R·sin(π/n) for n ≤ 6,
so its spacing term never acts on the formed circle. The variant sets d_0 to that chord and
d_l = 4R/3 (4 m at R = 3: the chord of n = 5 is 3.53 m), all else as published. It is documented
beside the original, never instead of it (docs/protocol.md).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.config import EnclosingConfig
from ..core.observation import layout_for
from ._common import LocalController, check_param, tracking_fallback

#: Single-vehicle radius of the re-implementation's parameters (v = 1, k_b = 0.05, c_b = 2,
#: ρ_0 = 12): the root of 0.05·ln((ρ + 12)/24)·π/2 = 1/ρ.
_RHO_REF = 26.679025538938518


def log_gain(rho: np.ndarray, c: float, rho0: float) -> np.ndarray:
    """g(ρ; c, ρ_0) = ln(((c − 1)ρ + ρ_0)/(c ρ_0)), eq. (5); finite for ρ ≥ 0 when c ≥ 1."""
    return np.log(((c - 1.0) * np.asarray(rho, dtype=np.float64) + rho0) / (c * rho0))


class CeccarelliPolicy(LocalController):
    """The Ceccarelli et al. (2008) steering law, clockwise, rescaled to R (module docstring)."""

    required_extras: tuple[str, ...] = ("neighbours",)
    optional_extras: tuple[str, ...] = ("nearest",)

    def __init__(self, config: EnclosingConfig, *, c: float = 0.5, k_b: float | None = None,
                 k_v: float | None = None, c_b: float = 2.0, c_v: float = 2.0, rho0: float | None = None,
                 d0: float | None = None, d_s: float | None = None, d_l: float | None = None,
                 alpha_v: float = math.pi / 4, psi: float = math.pi / 4, k_alpha: float = 2.0) -> None:
        super().__init__(config)
        R = config.R
        s = R / _RHO_REF
        self.speed = check_param("c*R", c * R, low=0.0, low_open=True, high=config.v_max)
        self.c_b = check_param("c_b", c_b, low=1.0)
        self.c_v = check_param("c_v", c_v, low=1.0)
        self.rho0 = check_param("rho0", 12.0 * s if rho0 is None else rho0, low=0.0, low_open=True)
        self.d0 = check_param("d0", 10.0 * s if d0 is None else d0, low=0.0, low_open=True)
        self.d_s = check_param("d_s", 3.0 * s if d_s is None else d_s, low=0.0)
        self.d_l = check_param("d_l", 12.0 * s if d_l is None else d_l, low=0.0)
        self.alpha_v = check_param("alpha_v", alpha_v, low=0.0, high=math.pi)
        self.psi = check_param("psi", psi, low=0.0, high=2 * math.pi)
        self.k_alpha = check_param("k_alpha", k_alpha, low=0.0)
        if k_b is None:
            g_R = float(log_gain(R, self.c_b, self.rho0))
            if not g_R > 0:
                raise ValueError(f"rho0={self.rho0!r} is invalid for the default k_b: the circle of radius R={R!r} "
                                 f"needs g(R) > 0, i.e. R > rho0; give k_b explicitly")
            k_b = 2.0 * self.speed / (math.pi * R * g_R)
        self.k_b = check_param("k_b", k_b, low=0.0, low_open=True)
        self.k_v = check_param("k_v", 0.09 * (self.speed / 1.0) / s if k_v is None else k_v, low=0.0)
        lay = layout_for(config)
        self._nearest = "nearest" in config.obs_extras
        if self._nearest:
            self._nn = (lay["nearest_flag"], lay["nearest_distance"], lay["nearest_bearing"])

    def _fields(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        f = super()._fields(obs)
        if self._nearest:
            o = np.asarray(obs, dtype=np.float64)
            f["nearest_flag"], f["nearest_distance"], f["nearest_bearing"] = (o[..., i] for i in self._nn)
        return f

    def _neighbour_term(self, flag: np.ndarray, rho: np.ndarray, beta: np.ndarray) -> np.ndarray:
        counted = flag & ((rho < self.d_s) | ((np.abs(beta) < self.alpha_v) & (rho < self.d_l)))
        return np.where(counted, self.k_v * log_gain(rho, self.c_v, self.d0) * beta, 0.0)

    def _law(self, f: dict[str, np.ndarray]) -> np.ndarray:
        gam = np.mod(f["alpha_target"], 2.0 * np.pi)
        alpha = np.where(gam < self.psi, gam, gam - 2.0 * np.pi)          # [ψ − 2π, ψ)
        w = self.k_b * log_gain(f["d_target"], self.c_b, self.rho0) * alpha
        has = f["has_neighbour"] > 0.5
        a_d, a_b = f["ahead_distance"], f["ahead_bearing"]
        b_d, b_b = f["behind_distance"], f["behind_bearing"]
        w = w + self._neighbour_term(has, a_d, a_b)
        distinct_behind = has & ~((b_d == a_d) & (b_b == a_b))           # n = 2: one robot, seen twice
        w = w + self._neighbour_term(distinct_behind, b_d, b_b)
        if self._nearest:
            n_d, n_b = f["nearest_distance"], f["nearest_bearing"]
            same = has & (((n_d == a_d) & (n_b == a_b)) | ((n_d == b_d) & (n_b == b_b)))
            w = w + self._neighbour_term((f["nearest_flag"] > 0.5) & ~same, n_d, n_b)
        law = np.stack([np.full_like(w, self.speed), w], axis=-1)
        sensed = f["target_sensed"] > 0.5
        return np.where(sensed[..., None], law, tracking_fallback(f, self.speed, self.k_alpha))


class CeccarelliWidePolicy(CeccarelliPolicy):
    """The ``ceccarelli_wide`` variant (module docstring): d_0 = the formation's chord
    2R·sin(π/n), d_l = 4R/3; every other parameter as published."""

    def __init__(self, config: EnclosingConfig, *, d0: float | None = None, d_l: float | None = None) -> None:
        chord = 2.0 * config.R * math.sin(math.pi / max(int(config.n_agents), 2))
        super().__init__(config, d0=chord if d0 is None else d0, d_l=4.0 * config.R / 3.0 if d_l is None else d_l)


__all__ = ["CeccarelliPolicy", "CeccarelliWidePolicy", "log_gain"]
