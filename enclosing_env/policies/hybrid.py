"""The paper's hybrid law (12) as a reference policy (docs/model.md §3–§5; Lan, Yan & Lin 2010, Sec. 3–5).

Each robot acts from its own observation vector alone: d_i0 and α_i0 give the reduced
coordinates (y_e, θ_e) of Sec. 3.1 (through ``core.sensing.orbit_errors``, the one place they are
computed), (y_e, θ_e) picks the cell of the partition of S0 (Fig. 6), and the cell picks the law:

=======  =========  ==================================================================
region   law        what it does
=======  =========  ==================================================================
S        (4)        converge to the clockwise orbit; Γ(ψ⁻ − ψ⁺) evens out the spacing
S1, S2   (8), (9)   feedback linearisation towards (0, ±(a − ε)); Sat_δ avoids sin θ_e = 0
S3, S4   (10), (11) turn at constant rate −k4 / +k5 until S (or S2 / S1) is reached
OUT      (docs/model.md §4)  outside D0 or target not sensed: v = v_out cos α, ω = k_α α
=======  =========  ==================================================================

The result is saturated to (v̄, ω̄) with ``core.dynamics.saturate``; with admissible gains
(``check_gains`` returns nothing) the saturation never acts.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from ..core.config import EnclosingConfig, safe_repr
from ..core.dynamics import saturate
from ..core.jit import inline, kernel, prange, wrap
from ..core.observation import layout_for
from ..core.sensing import _orbit_error, orbit_errors
from ._common import check_fields, param
from .base import check_config, real_observation

#: Floor on d_i0 = R + y_e in the terms v·cos θ_e / (R + y_e): only a robot closer than this to
#: the target (deep in Z0, where no robot should be) sees it, and it keeps ω finite at d = 0.
_D_FLOOR = 1e-9


#: The observation fields the law reads, in the order ``_act_kernel`` indexes them.
_FIELDS = ("target_sensed", "d_target", "alpha_target", "has_neighbour", "psi_minus", "psi_plus",
           "relay_flag", "relay_bearing")


class Region(IntEnum):
    """Cells of the partition of S0 (docs/model.md §3, the paper's Fig. 6), plus OUT (outside D0)."""

    S = 0
    S1 = 1
    S2 = 2
    S3 = 3
    S4 = 4
    OUT = 5


@dataclass(frozen=True)
class HybridGains:
    """Parameters of the hybrid law (12). Defaults are the paper's Section 5 values.

    Attributes:
        gamma0: spacing gain γ0 of Γ in law (4).
        c: nominal angular speed on the orbit (rad/s), law (4).
        a: size of the invariant set S (Sec. 3.1), 0 < a < min(π/2, R).
        eps: ε, the margin of S1/S2 (Sec. 3.1).
        k: gain of law (4).
        k1, k2: gains of laws (8), (9).
        k3, k4, k5: gains of laws (10), (11).
        delta: δ of Sat_δ; ``None`` means sin ε (the paper's choice, eq. (8)).
        v_out: forward speed of the tracking law outside D0 (docs/model.md §4); ``None`` means c·R of the
            policy's configuration, resolved when the policy is built.
        k_alpha: turning gain k_α of the tracking law outside D0 (docs/model.md §4).
        swap_spacing_sign: for tests and ablation only — use Γ(ψ⁺ − ψ⁻) instead of the printed
            Γ(ψ⁻ − ψ⁺), which makes robots bunch instead of spreading out.

    Only what would make the law undefined is refused here (``ValueError``: non-finite values,
    k ≤ 0, δ ≤ 0, v_out < 0, k_α < 0); the paper's admissibility constraints (docs/model.md §5) are
    reported by ``check_gains``. Use ``replace`` rather than ``dataclasses.replace`` so that a
    default δ follows a new ε.
    """

    gamma0: float = param(0.24)
    c: float = param(0.5)
    a: float = param(1.3)
    eps: float = param(0.1)
    k: float = param(4.0)
    k1: float = param(0.4)
    k2: float = param(0.3)
    k3: float = param(1.0)
    k4: float = param(1.0)
    k5: float = param(1.0)
    delta: float | None = param(None)
    v_out: float | None = param(None)
    k_alpha: float = param(2.0)
    swap_spacing_sign: bool = False
    # True when δ was defaulted to sin ε (so that ``replace(eps=...)`` re-derives it).
    delta_is_default: bool = field(default=False, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        check_fields(self)  # every gain a finite real (δ and v_out: or None)
        if not isinstance(self.swap_spacing_sign, (bool, np.bool_)):
            raise ValueError(f"swap_spacing_sign={self.swap_spacing_sign!r} is invalid: must be a bool")
        if self.delta is None:
            set_(self, "delta", math.sin(self.eps))
            set_(self, "delta_is_default", True)
        if self.k <= 0:
            raise ValueError(f"k={self.k!r} is invalid: must be > 0 (law (4) divides by k)")
        if self.delta <= 0:
            raise ValueError(f"delta={self.delta!r} is invalid: must be > 0 (law (8) divides by Sat_delta, "
                             "which is at least delta in size); with eps <= 0 give delta explicitly")
        if self.v_out is not None and self.v_out < 0:
            raise ValueError(f"v_out={self.v_out!r} is invalid: must be >= 0 or None (c*R)")
        if self.k_alpha < 0:
            raise ValueError(f"k_alpha={self.k_alpha!r} is invalid: must be >= 0")

    @classmethod
    def paper(cls) -> HybridGains:
        """Section 5: γ0 = 0.24, c = 0.5, a = 1.3, ε = 0.1, k = 4, k1 = 0.4, k2 = 0.3, k3 = k4 = k5 = 1."""
        return cls(gamma0=0.24, c=0.5, a=1.3, eps=0.1, k=4.0, k1=0.4, k2=0.3, k3=1.0, k4=1.0, k5=1.0)

    def replace(self, **changes: Any) -> HybridGains:
        """A copy with some fields changed; a defaulted δ is re-derived from the new ε."""
        base = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        if self.delta_is_default and "delta" not in changes:
            base["delta"] = None
        base.update(changes)
        return type(self)(**base)


# ---------------------------------------------------------------------- admissibility (docs/model.md §5)
def check_gains(gains: HybridGains, config: EnclosingConfig) -> list[str]:
    """Every violated admissibility constraint, as "constraint: value vs bound" messages.

    The constraints of docs/model.md §5 (the paper's Sec. 3, which guarantee |v| ≤ v̄ and |ω| ≤ ω̄ in
    D0), preceded by those of the partition (Sec. 3.1: 0 < a < min(π/2, R), 0 < ε < a) and
    followed by those of our tracking law outside D0 (docs/model.md §4: 0 < v_out ≤ v̄, k_α·π ≤ ω̄, and
    k_α > v_out/(2R) for the bearing to decay). The paper's own values violate exactly one:
    k1 = 0.4 > δ·v̄/R = 0.39933.
    """
    g, R, vb, wb, r0 = gains, config.R, config.v_max, config.omega_max, config.r0
    a, eps, delta = g.a, g.eps, g.delta
    v_out = g.v_out if g.v_out is not None else g.c * R
    out: list[str] = []

    def upper(name: str, value: float, bound: float, strict: bool = False, positive: bool = True) -> None:
        """Check 0 < value <= bound (or < bound when strict)."""
        rel = "<" if strict else "<="
        label = f"0 < {name} {rel} {_BOUND_LABELS[name]}" if positive else f"{name} {rel} {_BOUND_LABELS[name]}"
        if positive and not value > 0:
            out.append(f"{label}: {name} = {value:.5g} <= 0")
        elif (value >= bound) if strict else (value > bound):
            out.append(f"{label}: {value:.5g} {'>=' if strict else '>'} {bound:.5g}")

    upper("a", a, min(math.pi / 2, R), strict=True)
    upper("eps", eps, a, strict=True)
    b = wb / vb - (a + math.cos(a) / (R - a)) if R != a else -math.inf
    if not b > 0:
        out.append(f"b = omega_max/v_max - (a + cos a/(R - a)) > 0: b = {b:.5g} <= 0")
        out.append(f"k >= max(1, (a + 2 sin a)/b): bound undefined since b = {b:.5g} <= 0")
    else:
        k_min = max(1.0, (a + 2.0 * math.sin(a)) / b)
        if g.k < k_min:
            out.append(f"k >= max(1, (a + 2 sin a)/b): {g.k:.5g} < {k_min:.5g}")
    vcap = vb * math.cos(a) / (R + a)  # the speed budget of law (4) on S
    upper("gamma0", g.gamma0, vcap, strict=True)
    upper("c", g.c, vcap - g.gamma0)
    upper("k1", g.k1, delta * vb / R)
    upper("k2", g.k2, (r0 * wb - vb) / (r0 * (math.pi - a + eps)))
    if not g.k1 > g.k2:
        out.append(f"k1 > k2: {g.k1:.5g} <= {g.k2:.5g}")
    upper("k3", g.k3, vb / (a - eps) if a > eps else -math.inf)
    upper("k4", g.k4, wb - vb / R)
    upper("k5", g.k5, wb - vb / r0)
    upper("v_out", v_out, vb)
    upper("k_alpha*pi", g.k_alpha * math.pi, wb, positive=False)
    if not g.k_alpha > v_out / (2.0 * R):
        out.append(f"k_alpha > v_out/(2R): {g.k_alpha:.5g} <= {v_out / (2.0 * R):.5g}")
    return out


_BOUND_LABELS: dict[str, str] = {
    "a": "min(pi/2, R)",
    "eps": "a",
    "gamma0": "v_max cos a/(R + a)",
    "c": "v_max cos a/(R + a) - gamma0",
    "k1": "delta*v_max/R",
    "k2": "(r0 omega_max - v_max)/(r0 (pi - a + eps))",
    "k3": "v_max/(a - eps)",
    "k4": "omega_max - v_max/R",
    "k5": "omega_max - v_max/r0",
    "v_out": "v_max",
    "k_alpha*pi": "omega_max",
}


# ---------------------------------------------------------------------- partition (docs/model.md §3)
@inline
def _region(y: float, th: float, a: float, eps: float) -> int:
    """The cell of (y_e, θ_e), θ_e already wrapped (see ``classify``)."""
    if abs(y) <= a and abs(th) <= a and abs(y + th) <= a:
        return 0  # Region.S
    if th >= a - eps:
        return 1  # Region.S1
    if th <= -a + eps:
        return 2  # Region.S2
    return 3 if y > 0.0 else 4  # Region.S3, Region.S4


@kernel
def _classify_kernel(y: np.ndarray, th: np.ndarray, a: float, eps: float, out: np.ndarray) -> None:
    for i in prange(y.size):
        out[i] = _region(y[i], wrap(th[i]), a, eps)


def classify(y_e: np.ndarray, theta_e: np.ndarray, a: float, eps: float) -> np.ndarray:
    """Region code (``Region`` S…S4) of each (y_e, θ_e), elementwise (Sec. 3.1, Fig. 6).

    S is closed (ties go to S); then S1 = {θ_e ≥ a − ε}, S2 = {θ_e ≤ −a + ε}, S3 = rest with
    y_e > 0, S4 = rest with y_e ≤ 0 (y_e = 0 outside S cannot occur when ε < a). θ_e is wrapped
    to [−π, π) first, so θ_e = π counts as −π (S2). Points outside S0 — y_e < −R + r0 (Z0) or
    y_e > R — are classified by the same rules: the laws stay defined there, and the caller
    decides what "outside D0" means (``HybridPolicy`` uses OUT for d_i0 > 2R).
    """
    y, th = np.broadcast_arrays(np.asarray(y_e, dtype=np.float64), np.asarray(theta_e, dtype=np.float64))
    out = np.empty(y.shape, dtype=np.int64)
    _classify_kernel(np.ascontiguousarray(y).reshape(-1), np.ascontiguousarray(th).reshape(-1),
                     float(a), float(eps), out.reshape(-1))
    return out


@inline
def _sat_delta(x: float, delta: float) -> float:
    if abs(x) >= delta:
        return x
    return delta if x >= 0.0 else -delta


@inline
def _gamma(x: float, gamma0: float) -> float:
    return 0.0 if x >= 0.0 else -gamma0


@kernel
def _elementwise_kernel(x: np.ndarray, param: float, sat: bool, out: np.ndarray) -> None:
    for i in prange(x.size):
        out[i] = _sat_delta(x[i], param) if sat else _gamma(x[i], param)


def _elementwise(x: np.ndarray, param: float, sat: bool) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    out = np.empty(x.shape)
    _elementwise_kernel(np.ascontiguousarray(x).reshape(-1), float(param), sat, out.reshape(-1))
    return out


def sat_delta(x: np.ndarray, delta: float) -> np.ndarray:
    """Sat_δ of eq. (8): x where |x| ≥ δ, +δ on [0, δ), −δ on (−δ, 0). Keeps |x| ≥ δ (not a clip).
    Elementwise ``_sat_delta``, the function the law itself uses."""
    return _elementwise(x, delta, True)


def gamma(x: np.ndarray, gamma0: float) -> np.ndarray:
    """Γ of law (4): 0 for x ≥ 0, −γ0 for x < 0. Elementwise ``_gamma``, as the law uses it."""
    return _elementwise(x, gamma0, False)


# The law's constants, packed for the kernels: P_R, P_GAMMA0, … index the parameter vector.
(P_R, P_GAMMA0, P_C, P_A, P_EPS, P_K, P_K1, P_K2, P_K3, P_K4, P_K5, P_DELTA, P_VOUT, P_KALPHA, P_SWAP,
 P_VMAX, P_WMAX) = range(17)


@inline
def _hybrid_law(region: int, y: float, th: float, has_nb: float, psi_m: float, psi_p: float,
                sensed: float, relay_flag: float, alpha_t: float, relay_b: float,
                p: np.ndarray) -> tuple[float, float]:
    """(v, ω) of the law the cell ``region`` selects (before saturation); p: the constants."""
    R = p[P_R]
    if region == 5:  # OUT (docs/model.md §4): track the target if sensed, else the relay; nothing → stop
        sees = sensed > 0.5
        if not (sees or relay_flag > 0.5):
            return 0.0, 0.0
        alpha = alpha_t if sees else relay_b
        return p[P_VOUT] * math.cos(alpha), p[P_KALPHA] * alpha
    s, co = math.sin(th), math.cos(th)
    d = max(R + y, _D_FLOOR)
    if region == 0:  # law (4); cos θ_e ≥ cos a > 0 in S
        gap = psi_m - psi_p
        if p[P_SWAP] != 0.0:
            gap = -gap
        speed = p[P_C] - _gamma(gap, p[P_GAMMA0]) if has_nb > 0.5 else p[P_C]
        v = speed * d / co
        k = p[P_K]
        return v, v * (-(y + k * th + 2.0 * s) / k - co / d)
    if region == 1 or region == 2:  # laws (8), (9): Sat_δ(sin θ_e) is never smaller than δ > 0
        v = -p[P_K1] * y / _sat_delta(s, p[P_DELTA])
        shift = th - p[P_A] + p[P_EPS] if region == 1 else th + p[P_A] - p[P_EPS]
        return v, -p[P_K2] * shift - v * co / d
    if region == 3:  # law (10)
        v = -p[P_K3] * th
        return v, -p[P_K4] - v * co / d
    v = p[P_K3] * th  # law (11)
    return v, p[P_K5] - v * co / d


@kernel
def _law_kernel(region: np.ndarray, y: np.ndarray, th: np.ndarray, has_nb: np.ndarray, psi_m: np.ndarray,
                psi_p: np.ndarray, sensed: np.ndarray, relay_flag: np.ndarray, alpha_t: np.ndarray,
                relay_b: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    for i in prange(region.size):
        out[i, 0], out[i, 1] = _hybrid_law(region[i], y[i], th[i], has_nb[i], psi_m[i], psi_p[i], sensed[i],
                                           relay_flag[i], alpha_t[i], relay_b[i], p)


@kernel
def _act_kernel(obs: np.ndarray, idx: np.ndarray, p: np.ndarray, actions: np.ndarray, region: np.ndarray,
                saturated: np.ndarray) -> None:
    """The whole law from observation rows (M, obs_dim): fields, y_e and θ_e, cell, law, saturation."""
    R, vb, wb = p[P_R], p[P_VMAX], p[P_WMAX]
    for i in prange(obs.shape[0]):
        o = obs[i]
        # np.float64, not float(): numba's float() keeps a float32 a float32
        sensed, d_t, alpha_t = np.float64(o[idx[0]]), np.float64(o[idx[1]]), np.float64(o[idx[2]])
        y, th = _orbit_error(d_t, alpha_t, R)
        if sensed > 0.5 and d_t <= 2.0 * R:
            cell = _region(y, wrap(th), p[P_A], p[P_EPS])
        else:
            cell = 5
        region[i] = cell
        v, w = _hybrid_law(cell, y, th, np.float64(o[idx[3]]), np.float64(o[idx[4]]), np.float64(o[idx[5]]),
                           sensed, np.float64(o[idx[6]]), alpha_t, np.float64(o[idx[7]]), p)
        vs, ws = min(max(v, -vb), vb), min(max(w, -wb), wb)
        actions[i, 0], actions[i, 1] = vs, ws
        saturated[i] = vs != v or ws != w


# ---------------------------------------------------------------------- the policy
class GainBoundWarning(UserWarning):
    """Gains outside the admissibility constraints (``check_gains``). The paper's own k1 is one
    (0.17 % over its bound). Issued once per gain set and bounds; silence it alone with
    ``warnings.simplefilter("ignore", GainBoundWarning)``."""


#: The bounds of the paper's Section 5 (its gains' one violation there is documented).
_PAPER_BOUNDS = EnclosingConfig.preset("paper")

#: (gains, R, v̄, ω̄, r0) already warned about in this process.
_WARNED_GAINS: set[tuple[object, ...]] = set()


def documented_violation(gains: HybridGains, config: EnclosingConfig) -> bool:
    """Whether ``gains`` are the paper's own and break, under ``config``'s bounds, exactly what they
    break under the paper's (k1 = 0.4 against δ v̄/R = 0.39933): a documented fact (docs/model.md §5,
    stated by ``enclosing-env paper``), not news to warn about on every run of the paper's law."""
    return gains == HybridGains.paper() and check_gains(gains, config) == check_gains(gains, _PAPER_BOUNDS)


class HybridPolicy:
    """The hybrid control (12) with the tracking law of docs/model.md §4 outside D0.

    A pure function of the observation: ``act(obs)`` for obs of shape (..., obs_dim) — one
    robot (obs_dim,), a team (n, obs_dim), a batch (B, n, obs_dim) — returns physical (v, ω) of
    shape (..., 2), computed row by row from that robot's own measurements. It holds only the
    configuration's constants (R, v̄, ω̄, the layout) and the gains; it never sees a simulator.

    Constructing it with gains that violate the admissibility constraints warns once per gain
    set (``GainBoundWarning``, listing them; ``warn=False``: not at all, for callers that report
    ``violations`` themselves). The paper's own gains break one bound (k1, by 0.17 %): that
    documented fact (``documented_violation``) is not warned about; ``violations`` still lists it.
    """

    def __init__(self, config: EnclosingConfig, gains: HybridGains | None = None, *, warn: bool = True) -> None:
        self.config = check_config(config)
        if gains is not None and not isinstance(gains, HybridGains):
            raise ValueError(f"gains={safe_repr(gains)} is invalid: must be HybridGains")
        self.gains = HybridGains.paper() if gains is None else gains
        self.violations = check_gains(self.gains, config)
        key = (self.gains, config.R, config.v_max, config.omega_max, config.r0)
        if warn and self.violations and key not in _WARNED_GAINS and not documented_violation(self.gains, config):
            _WARNED_GAINS.add(key)  # once per gain set: every hybrid run would repeat the same fact
            warnings.warn(
                "HybridPolicy gains violate the paper's admissibility constraints (docs/model.md; "
                "|v| <= v_max, |omega| <= omega_max not guaranteed): " + "; ".join(self.violations),
                GainBoundWarning, stacklevel=2,
            )
        g = self.gains
        self.v_out = g.v_out if g.v_out is not None else g.c * config.R
        self.layout = layout_for(config)
        self._idx = {name: self.layout[name] for name in _FIELDS}
        self._idx_array = np.array([self._idx[name] for name in _FIELDS], dtype=np.int64)
        self._params = np.array([config.R, g.gamma0, g.c, g.a, g.eps, g.k, g.k1, g.k2, g.k3, g.k4, g.k5, g.delta,
                                 self.v_out, g.k_alpha, float(g.swap_spacing_sign), config.v_max, config.omega_max])
        # subclasses that reshape the fields or the law take the general path (fields → law)
        self._fused = type(self)._fields is HybridPolicy._fields and type(self)._law is HybridPolicy._law

    # -------------------------------------------------------------- public API
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Saturated physical actions (..., 2) = (v, ω)."""
        return self.act_with_info(obs)[0]

    def modes(self, obs: np.ndarray) -> np.ndarray:
        """Region code (``Region``) of each robot, shape (...)."""
        return self._regions(self._fields(obs))

    def act_with_info(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(actions (..., 2), regions (...), saturated (...)): the law, the cell that chose it,
        and whether the saturation to (v̄, ω̄) changed it."""
        if self._fused:
            o = self._checked(obs)
            lead = o.shape[:-1]
            rows = np.ascontiguousarray(o).reshape(-1, o.shape[-1])
            actions, region = np.empty((rows.shape[0], 2)), np.empty(rows.shape[0], dtype=np.int64)
            saturated = np.empty(rows.shape[0], dtype=bool)
            _act_kernel(rows, self._idx_array, self._params, actions, region, saturated)
            return actions.reshape(lead + (2,)), region.reshape(lead), saturated.reshape(lead)
        f = self._fields(obs)
        region = self._regions(f)
        raw = self._law(f, region)
        actions, saturated = saturate(raw, self.config.v_max, self.config.omega_max)
        return actions, region, saturated

    # -------------------------------------------------------------- internals
    def _checked(self, obs: np.ndarray) -> np.ndarray:
        """The observation as a real, finite array (..., obs_dim) (float32 or float64: the law
        computes in float64 either way)."""
        o = real_observation(obs, self.layout.dim, f"observation (obs_mode={self.config.obs_mode!r})")
        if o.dtype.kind != "f":
            o = o.astype(np.float64)
        if not np.isfinite(o).all():
            raise ValueError("observation contains non-finite values")
        return o

    def _fields(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        o = np.asarray(self._checked(obs), dtype=np.float64)
        f = {name: o[..., i] for name, i in self._idx.items()}
        f["y_e"], f["theta_e"] = orbit_errors(f["d_target"], f["alpha_target"], self.config.R)
        return f

    def _regions(self, f: dict[str, np.ndarray]) -> np.ndarray:
        inside = (f["target_sensed"] > 0.5) & (f["d_target"] <= 2.0 * self.config.R)
        cell = classify(f["y_e"], f["theta_e"], self.gains.a, self.gains.eps)
        return np.where(inside, cell, np.int64(Region.OUT))

    def _law(self, f: dict[str, np.ndarray], region: np.ndarray) -> np.ndarray:
        """The unsaturated (v, ω) (..., 2) of the law each robot's cell selects (``_hybrid_law``)."""
        shape = region.shape
        flat = [np.ascontiguousarray(np.broadcast_to(np.asarray(f[k], dtype=np.float64), shape)).reshape(-1)
                for k in ("y_e", "theta_e", "has_neighbour", "psi_minus", "psi_plus", "target_sensed",
                          "relay_flag", "alpha_target", "relay_bearing")]
        out = np.empty(shape + (2,))
        _law_kernel(np.ascontiguousarray(region, dtype=np.int64).reshape(-1), *flat, self._params,
                    out.reshape(-1, 2))
        return out


__all__ = ["HybridGains", "HybridPolicy", "Region", "check_gains", "classify", "gamma", "sat_delta"]
