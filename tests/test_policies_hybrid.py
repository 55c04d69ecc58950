"""Tests of the hybrid law (12) — docs/model.md §3–§6, the paper's Sec. 3 and 5.

Expected numbers are computed here from the printed formulas with concrete values, never by
calling the implementation. Tolerances:

* ``OBS_TOL`` = 1e-6 for "stays in S / S0 / D0": the env's observation is float32, so the policy
  knows d_i0 to 2R·2⁻²⁴ ≈ 3.6e-7 m and α_i0 to π·2⁻²⁴ ≈ 1.9e-7 rad; a state that close to a
  boundary may be classified on the other side for a step. On top of that, ZOH lets y_e cross
  y_e = R by at most k3·k4²·dt³/16 ≈ 6e-8 in S3 (v changes sign within a step when θ_e does).
  Measured excursions are ~1e-12.
* ``2·γ0·dt`` for the steady spacing error: in discrete time Γ acts as a relay, each step moving
  a gap by at most γ0·dt (docs/model.md §6).
"""

from __future__ import annotations

import copy
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enclosing_env.core.config import OBS_MODES, EnclosingConfig
from enclosing_env.core.dynamics import unicycle_step
from enclosing_env.core.metrics import convergence_time
from enclosing_env.core.observation import build_observation, layout
from enclosing_env.core.sensing import sense
from enclosing_env.core.sim import BatchSim
from enclosing_env.policies import HybridGains, HybridPolicy, Policy, Region, check_gains, classify
from enclosing_env.policies import hybrid as hybrid_module
from enclosing_env.policies.hybrid import GainBoundWarning, documented_violation, sat_delta

PAPER = EnclosingConfig.preset("paper")
R, R0, VMAX, WMAX, DT = 3.0, 0.25, 12.0, 50.0, 0.01
A, EPS = 1.3, 0.1
DELTA = math.sin(0.1)
OBS_TOL = 1e-6
L = layout()
#: The paper's gains with k1 lowered just inside its bound (0.39 <= 0.39933): admissible.
ADMISSIBLE = HybridGains(k1=0.39)


def make_policy(config: EnclosingConfig = PAPER, gains: HybridGains | None = None) -> HybridPolicy:
    """A policy, without the (expected) warning about the paper's k1."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return HybridPolicy(config, HybridGains.paper() if gains is None else gains)


def obs_row(**values: float) -> np.ndarray:
    """An observation vector (float64) with the named fields set, the rest 0."""
    o = np.zeros(L.dim)
    for name, v in values.items():
        o[L[name]] = v
    return o


def in_d0(y_e: float, theta_e: float, **values: float) -> np.ndarray:
    """Observation of a robot in D0 with reduced coordinates (y_e, θ_e).

    θ_e = wrap(−α − π/2) (docs/model.md §2) inverts to α = wrap(−θ_e − π/2); d = R + y_e.
    """
    alpha = -theta_e - math.pi / 2
    if alpha < -math.pi:
        alpha += 2 * math.pi
    return obs_row(in_range=1.0, target_sensed=1.0, d_target=R + y_e, alpha_target=alpha, **values)


def states_from(y_e: np.ndarray, theta_e: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Robot states (B, 1, 3) at polar angle φ about the origin with the given (y_e, θ_e).

    Heading θ = θ_e + φ − π/2 (docs/model.md §2: θ_e = θ − (φ − π/2)).
    """
    d = R + np.asarray(y_e)
    return np.stack([d * np.cos(phi), d * np.sin(phi), phi - np.pi / 2 + theta_e], axis=-1)[:, None, :]


def s_violation(y_e: np.ndarray, theta_e: np.ndarray, a: float = A) -> np.ndarray:
    """How far outside S a point is (≤ 0 inside), docs/model.md §3."""
    return np.maximum.reduce([np.abs(y_e) - a, np.abs(theta_e) - a, np.abs(y_e + theta_e) - a])


def assert_action(act: np.ndarray, v: float, w: float) -> None:
    np.testing.assert_allclose(act, [v, w], rtol=1e-12, atol=1e-12)


# ====================================================================== gains and check_gains
def test_paper_gains_are_section_5() -> None:
    g = HybridGains.paper()
    assert (g.gamma0, g.c, g.a, g.eps, g.k, g.k1, g.k2, g.k3, g.k4, g.k5) == (
        0.24, 0.5, 1.3, 0.1, 4.0, 0.4, 0.3, 1.0, 1.0, 1.0)
    assert g.delta == pytest.approx(math.sin(0.1), abs=0)
    assert g.v_out is None and g.k_alpha == 2.0 and not g.swap_spacing_sign
    assert HybridGains() == g


def test_gains_replace_rederives_default_delta() -> None:
    g = HybridGains.paper()
    assert g.replace(eps=0.2).delta == math.sin(0.2)
    assert g.replace(delta=0.05).delta == 0.05
    assert HybridGains(delta=0.05).replace(eps=0.2).delta == 0.05


@pytest.mark.parametrize("changes", [dict(k=0.0), dict(delta=0.0), dict(eps=-0.1), dict(c=math.nan),
                                     dict(k1=math.inf), dict(v_out=-1.0), dict(k_alpha=-1.0), dict(a="1")])
def test_gains_refuse_undefined_laws(changes: dict) -> None:
    with pytest.raises(ValueError):
        HybridGains(**changes)


@pytest.mark.parametrize("name", ["gamma0", "k", "k1", "k_alpha"])
def test_a_gain_given_as_none_is_named(name: str) -> None:
    """Only δ and v_out mean something by None; any other gain given as None is refused by name
    (it used to slip past the checks: accepted, or a TypeError later)."""
    with pytest.raises(ValueError, match=f"^{name}=None is invalid: must be a real number$"):
        HybridGains(**{name: None})
    assert HybridGains(delta=None, v_out=None).delta_is_default


def test_check_gains_flags_exactly_papers_k1() -> None:
    msgs = check_gains(HybridGains.paper(), PAPER)
    bound = DELTA * VMAX / R  # sin(0.1)·12/3 = 0.399334
    assert bound == pytest.approx(0.39933, abs=5e-6)
    assert msgs == [f"0 < k1 <= delta*v_max/R: 0.4 > {bound:.5g}"]
    assert "0.39933" in msgs[0]
    assert check_gains(ADMISSIBLE, PAPER) == []


VCAP = VMAX * math.cos(A) / (R + A)  # v̄ cos a/(R + a) = 0.746512


@pytest.mark.parametrize("changes, cfg_changes, label, numbers, exact", [
    # label: the constraint's name in the message; numbers: (value, bound) as printed.
    (dict(k=1.1), {}, "k >= max(1, (a + 2 sin a)/b)",
     (1.1, (A + 2 * math.sin(A)) / (WMAX / VMAX - A - math.cos(A) / (R - A))), True),
    (dict(gamma0=0.0), {}, "0 < gamma0 < v_max cos a/(R + a)", (0.0,), True),
    (dict(gamma0=0.75), {}, "0 < gamma0 < v_max cos a/(R + a)", (0.75, VCAP), False),
    (dict(c=0.6), {}, "0 < c <= v_max cos a/(R + a) - gamma0", (0.6, VCAP - 0.24), True),
    (dict(k1=0.4), {}, "0 < k1 <= delta*v_max/R", (0.4, DELTA * VMAX / R), True),
    (dict(k2=0.0), {}, "0 < k2 <= (r0 omega_max - v_max)/(r0 (pi - a + eps))", (0.0,), True),
    (dict(k2=1.1), {}, "0 < k2 <= (r0 omega_max - v_max)/(r0 (pi - a + eps))",
     (1.1, (R0 * WMAX - VMAX) / (R0 * (math.pi - A + EPS))), False),
    (dict(k1=0.3, k2=0.3), {}, "k1 > k2", (0.3, 0.3), True),
    (dict(k3=11.0), {}, "0 < k3 <= v_max/(a - eps)", (11.0, VMAX / (A - EPS)), True),
    (dict(k3=0.0), {}, "0 < k3 <= v_max/(a - eps)", (0.0,), True),
    (dict(k4=47.0), {}, "0 < k4 <= omega_max - v_max/R", (47.0, WMAX - VMAX / R), True),
    (dict(k5=2.5), {}, "0 < k5 <= omega_max - v_max/r0", (2.5, WMAX - VMAX / R0), True),
    (dict(k5=-1.0), {}, "0 < k5 <= omega_max - v_max/r0", (-1.0,), True),
    (dict(a=1.6), {}, "0 < a < min(pi/2, R)", (1.6, math.pi / 2), False),
    (dict(eps=1.4), {}, "0 < eps < a", (1.4, 1.3), False),
    (dict(), dict(v_max=40.0), "b = omega_max/v_max - (a + cos a/(R - a)) > 0",
     (WMAX / 40.0 - A - math.cos(A) / (R - A),), False),
    (dict(v_out=13.0, k_alpha=2.5), {}, "0 < v_out <= v_max", (13.0, 12.0), True),
    (dict(k_alpha=16.0), {}, "k_alpha*pi <= omega_max", (16.0 * math.pi, 50.0), True),
    (dict(k_alpha=0.2), {}, "k_alpha > v_out/(2R)", (0.2, 0.5 * R / (2 * R)), True),
])
def test_check_gains_flags_each_broken_constraint(changes: dict, cfg_changes: dict, label: str,
                                                  numbers: tuple, exact: bool) -> None:
    gains = ADMISSIBLE.replace(**changes)
    cfg = PAPER.replace(**cfg_changes) if cfg_changes else PAPER
    msgs = check_gains(gains, cfg)
    hits = [m for m in msgs if m.split(":")[0] == label]
    assert len(hits) == 1, msgs
    for x in numbers:
        assert f"{x:.5g}" in hits[0], (x, hits[0])
    if exact:
        assert msgs == hits


def test_b_nonpositive_also_flags_k() -> None:
    msgs = check_gains(ADMISSIBLE, PAPER.replace(v_max=40.0))
    assert any(m.startswith("k >= max(1, (a + 2 sin a)/b)") for m in msgs)


def test_policy_warns_about_violations_but_accepts_them() -> None:
    gains = HybridGains(k1=0.5)  # not the paper's: a violation worth saying
    with pytest.warns(UserWarning, match=r"k1 <= delta\*v_max/R: 0.5 > 0.39933"):
        pol = HybridPolicy(PAPER, gains)
    assert pol.violations == check_gains(gains, PAPER)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert HybridPolicy(PAPER, ADMISSIBLE).violations == []


def test_gain_warning_is_once_per_gain_set_and_can_be_silenced_alone() -> None:
    over = HybridGains(k1=0.5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            HybridPolicy(PAPER, over)
        HybridPolicy(EnclosingConfig(n_agents=3, dt=0.01), over)  # same gains, same bounds: already said
        HybridPolicy(PAPER.replace(v_max=20.0), over)  # other bounds: other violations, said once more
        HybridPolicy(PAPER.replace(v_max=20.0), over)
    assert [w.category for w in caught] == [GainBoundWarning, GainBoundWarning]
    assert issubclass(GainBoundWarning, UserWarning)
    hybrid_module._WARNED_GAINS.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        warnings.simplefilter("ignore", GainBoundWarning)  # silences this one, not other UserWarnings
        assert HybridPolicy(PAPER, over).violations
        with pytest.raises(UserWarning, match="other"):
            warnings.warn("other", UserWarning, stacklevel=1)
    hybrid_module._WARNED_GAINS.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert HybridPolicy(PAPER, over, warn=False).violations  # a caller that reports them itself


def test_the_papers_own_gains_do_not_warn_their_documented_violation() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default evaluate's policy: the paper's law, no warning
        for config in (PAPER, EnclosingConfig(), EnclosingConfig(n_agents=8, dt=0.05)):
            pol = HybridPolicy(config)
            assert pol.violations == check_gains(HybridGains.paper(), PAPER)  # still listed
            assert documented_violation(pol.gains, config)
    with pytest.warns(GainBoundWarning, match="v_max"):  # the paper's gains under other bounds break more
        HybridPolicy(PAPER.replace(v_max=20.0))


# ====================================================================== partition (docs/model.md §3)
def test_region_codes() -> None:
    assert [int(r) for r in (Region.S, Region.S1, Region.S2, Region.S3, Region.S4, Region.OUT)] == list(range(6))


# Dyadic a = 1.25, ε = 0.125 (a − ε = 1.125) make the boundaries exact in floating point.
DA, DE, H = 1.25, 0.125, 1e-9
BOUNDARY_CASES = [
    # |y_e| = a
    (1.25, 0.0, Region.S), (1.25 + H, 0.0, Region.S3), (1.25, -0.5, Region.S), (1.25 + H, -0.5, Region.S3),
    (-1.25, 0.0, Region.S), (-1.25 - H, 0.0, Region.S4), (-1.25, 0.5, Region.S), (-1.25 - H, 0.5, Region.S4),
    # |θ_e| = a
    (0.0, 1.25, Region.S), (0.0, 1.25 + H, Region.S1), (-0.5, 1.25, Region.S), (-0.5, 1.25 + H, Region.S1),
    (0.0, -1.25, Region.S), (0.0, -1.25 - H, Region.S2), (0.5, -1.25, Region.S), (0.5, -1.25 - H, Region.S2),
    # |y_e + θ_e| = a
    (0.5, 0.75, Region.S), (0.5, 0.75 + H, Region.S3), (1.0, 0.25, Region.S), (1.0 + H, 0.25, Region.S3),
    (0.125, 1.125, Region.S), (0.125 + H, 1.125, Region.S1), (0.125, 1.125 + H, Region.S1),
    (-0.5, -0.75, Region.S), (-0.5, -0.75 - H, Region.S4),
    (-0.125, -1.125, Region.S), (-0.125 - H, -1.125, Region.S2),
    # corners of S
    (1.25, -1.25, Region.S), (-1.25, 1.25, Region.S),
    # θ_e = a − ε (S1 closed) and θ_e = −a + ε (S2 closed), away from S
    (1.0, 1.125, Region.S1), (1.0, 1.125 - H, Region.S3), (-2.0, 1.125, Region.S1), (-2.0, 1.125 - H, Region.S4),
    (-1.0, -1.125, Region.S2), (-1.0, -1.125 + H, Region.S4), (2.0, -1.125, Region.S2), (2.0, -1.125 + H, Region.S3),
    # θ_e → π belongs to S1; θ_e = −π (and π, the same angle) to S2
    (1.0, math.pi - H, Region.S1), (1.0, -math.pi, Region.S2), (1.0, math.pi, Region.S2),
    (-2.0, -math.pi + H, Region.S2),
    # y_e = 0 with |θ_e| < a − ε is always in S; S3 / S4 by the sign of y_e
    (0.0, 1.125 - H, Region.S), (0.0, -1.125 + H, Region.S), (0.0, 0.0, Region.S),
    (2.0, 0.0, Region.S3), (-2.0, 0.0, Region.S4), (2.0, 1.0, Region.S3), (-2.0, -1.0, Region.S4),
    # edges of S0 (y_e = R, y_e = −R + r0) and Z0 beyond it: the same rules
    (3.0, 0.0, Region.S3), (3.0, 2.0, Region.S1), (3.0, -2.0, Region.S2),
    (-2.75, 0.0, Region.S4), (-2.75 - H, 0.0, Region.S4), (-3.0, 0.0, Region.S4), (-3.0, -math.pi / 2, Region.S2),
]


@pytest.mark.parametrize("y_e, theta_e, expected", BOUNDARY_CASES)
def test_classify_on_and_next_to_boundaries(y_e: float, theta_e: float, expected: Region) -> None:
    assert classify(np.array(y_e), np.array(theta_e), DA, DE) == expected


@pytest.mark.parametrize("y_e, theta_e, expected", [
    (1.3, 0.0, Region.S), (1.3 + H, 0.0, Region.S3), (-1.3, 1.3, Region.S), (0.0, 1.3 + H, Region.S1),
    (0.0, -1.3 - H, Region.S2), (0.5, 0.8 - H, Region.S), (0.5, 0.8 + H, Region.S3),
    (2.0, 1.2 - H, Region.S3), (2.0, 1.2 + H, Region.S1), (-2.0, -1.2 + H, Region.S4), (-2.0, -1.2 - H, Region.S2),
])
def test_classify_paper_values(y_e: float, theta_e: float, expected: Region) -> None:
    assert classify(np.array(y_e), np.array(theta_e), A, EPS) == expected


def test_classify_matches_spec_sets_on_grid() -> None:
    """On a grid of S0 (through every boundary value), exactly one of docs/model.md §3's sets holds and
    classify names it; the sets are written here straight from docs/model.md §3."""
    ys = np.unique(np.concatenate([np.linspace(-R + R0, R, 45), [-DA, 0.0, DA, -0.125, 0.125]]))
    ths = np.unique(np.concatenate([np.linspace(-math.pi, math.pi, 64, endpoint=False),
                                    [-DA, -DA + DE, 0.0, DA - DE, DA]]))
    y, th = (g.ravel() for g in np.meshgrid(ys, ths))
    s = (np.abs(y) <= DA) & (np.abs(th) <= DA) & (np.abs(y + th) <= DA)
    s1 = ~s & (DA - DE <= th) & (th < math.pi)
    s2 = ~s & (-math.pi <= th) & (th <= -DA + DE)
    rest = ~s & ~s1 & ~s2
    s3, s4 = rest & (y > 0), rest & (y < 0)
    members = np.stack([s, s1, s2, s3, s4])
    assert np.all(members.sum(axis=0) == 1)
    np.testing.assert_array_equal(classify(y, th, DA, DE), members.argmax(axis=0))


def test_classify_is_vectorised() -> None:
    y = np.zeros((2, 3, 4))
    assert classify(y, y, A, EPS).shape == (2, 3, 4)


# ====================================================================== Sat_δ and each law
@pytest.mark.parametrize("x, expected", [
    (0.0, DELTA), (DELTA / 2, DELTA), (-DELTA / 2, -DELTA), (DELTA, DELTA), (-DELTA, -DELTA),
    (2 * DELTA, 2 * DELTA), (-2 * DELTA, -2 * DELTA), (0.9, 0.9), (-0.9, -0.9),
])
def test_sat_delta(x: float, expected: float) -> None:
    assert sat_delta(np.array(x), DELTA) == expected


def test_law_4_in_S() -> None:
    pol = make_policy()
    y, th, d = 0.3, 0.2, 3.3
    bracket = -(y + 4 * th + 2 * math.sin(th)) / 4 - math.cos(th) / d
    # gap behind smaller than ahead: Γ = −γ0, speed c + γ0 = 0.74
    v = 0.74 * d / math.cos(th)
    assert_action(pol.act(in_d0(y, th, has_neighbour=1, psi_minus=0.5, psi_plus=2.0)), v, v * bracket)
    # gap behind larger (Γ = 0), equal (Γ(0) = 0), or no neighbour: speed c = 0.5
    v = 0.5 * d / math.cos(th)
    assert_action(pol.act(in_d0(y, th, has_neighbour=1, psi_minus=2.0, psi_plus=0.5)), v, v * bracket)
    assert_action(pol.act(in_d0(y, th, has_neighbour=1, psi_minus=1.0, psi_plus=1.0)), v, v * bracket)
    assert_action(pol.act(in_d0(y, th, has_neighbour=0, psi_minus=0.5, psi_plus=2.0)), v, v * bracket)
    # on the orbit, on the tangent: v = c·R, ω = −c (the clockwise circle's rate)
    assert_action(pol.act(in_d0(0.0, 0.0)), 1.5, -0.5)


def test_law_4_swapped_sign() -> None:
    pol = make_policy(gains=HybridGains(swap_spacing_sign=True))
    y, th, d = -0.4, -0.3, 2.6
    bracket = -(y + 4 * th + 2 * math.sin(th)) / 4 - math.cos(th) / d
    v = 0.5 * d / math.cos(th)  # Γ(ψ⁺ − ψ⁻) = Γ(1.5) = 0
    assert_action(pol.act(in_d0(y, th, has_neighbour=1, psi_minus=0.5, psi_plus=2.0)), v, v * bracket)
    v = 0.74 * d / math.cos(th)
    assert_action(pol.act(in_d0(y, th, has_neighbour=1, psi_minus=2.0, psi_plus=0.5)), v, v * bracket)


def test_law_8_in_S1() -> None:
    pol = make_policy()
    # |sin θ_e| ≥ δ: feedback linearisation, ẏ_e = −k1·y_e
    y, th, d = 1.0, 1.5, 4.0
    v = -0.4 * 1.0 / math.sin(1.5)
    assert_action(pol.act(in_d0(y, th)), v, -0.3 * (1.5 - 1.3 + 0.1) - v * math.cos(1.5) / d)
    # sin θ_e < δ near π: Sat_δ gives δ
    y, th, d = -1.0, 3.1, 2.0
    v = -0.4 * -1.0 / DELTA
    assert_action(pol.act(in_d0(y, th)), v, -0.3 * (3.1 - 1.3 + 0.1) - v * math.cos(3.1) / d)


@pytest.mark.parametrize("sin_th, sat", [(DELTA / 2, DELTA), (2 * DELTA, 2 * DELTA)])
def test_law_8_uses_sat_not_clip(sin_th: float, sat: float) -> None:
    """θ_e = π − asin(s) lies in S1; a clip would give δ/2 (resp. δ) instead of δ (resp. 2δ)."""
    th = math.pi - math.asin(sin_th)
    y = 0.5
    v = -0.4 * y / sat
    act = make_policy().act(in_d0(y, th))
    np.testing.assert_allclose(act[0], v, rtol=1e-9)


def test_law_9_in_S2() -> None:
    pol = make_policy()
    y, th, d = -2.0, -1.5, 1.0
    v = -0.4 * -2.0 / math.sin(-1.5)
    assert_action(pol.act(in_d0(y, th)), v, -0.3 * (-1.5 + 1.3 - 0.1) - v * math.cos(-1.5) / d)
    y, th, d = 2.0, -3.1, 5.0  # sin θ_e ∈ (−δ, 0): Sat_δ gives −δ
    v = -0.4 * 2.0 / -DELTA
    assert_action(pol.act(in_d0(y, th)), v, -0.3 * (-3.1 + 1.3 - 0.1) - v * math.cos(-3.1) / d)


def test_law_10_in_S3() -> None:
    y, th, d = 2.0, 0.5, 5.0
    v = -1.0 * 0.5
    assert_action(make_policy().act(in_d0(y, th)), v, -1.0 - v * math.cos(0.5) / d)


def test_law_11_in_S4() -> None:
    y, th, d = -2.0, -0.5, 1.0
    v = 1.0 * -0.5
    assert_action(make_policy().act(in_d0(y, th)), v, 1.0 - v * math.cos(-0.5) / d)


def test_tracking_law_outside_d0() -> None:
    pol = make_policy()
    # target sensed beyond 2R: v = v_out·cos α with v_out = c·R = 1.5, ω = k_α·α
    assert_action(pol.act(obs_row(target_sensed=1, d_target=8.0, alpha_target=0.7)), 1.5 * math.cos(0.7), 2 * 0.7)
    assert_action(pol.act(obs_row(target_sensed=1, d_target=8.0, alpha_target=-3.0)), 1.5 * math.cos(-3.0), -6.0)
    # target not sensed: the relay bearing (the target's fields are 0 in the observation)
    assert_action(pol.act(obs_row(relay_flag=1, relay_distance=10.0, relay_bearing=-0.4)),
                  1.5 * math.cos(-0.4), -0.8)
    # nothing sensed on a path to the target: stop
    assert_action(pol.act(obs_row()), 0.0, 0.0)
    # explicit v_out, k_α
    pol = make_policy(gains=HybridGains(v_out=2.0, k_alpha=1.0))
    assert_action(pol.act(obs_row(target_sensed=1, d_target=6.5, alpha_target=0.3)), 2.0 * math.cos(0.3), 0.3)


def test_d0_boundary_and_regions() -> None:
    pol = make_policy()
    rows = np.stack([
        in_d0(3.0, 0.0),                                    # d = 2R exactly: in D0 (closed), S3
        obs_row(target_sensed=1, d_target=6.0 + 1e-6, alpha_target=0.1),  # just outside
        obs_row(relay_flag=1, relay_distance=3.0, relay_bearing=0.2),     # target not sensed
        in_d0(0.1, 0.1), in_d0(1.0, 1.5), in_d0(-1.0, -1.5), in_d0(-2.0, 0.0),
    ])
    expected = [Region.S3, Region.OUT, Region.OUT, Region.S, Region.S1, Region.S2, Region.S4]
    np.testing.assert_array_equal(pol.modes(rows), expected)
    np.testing.assert_array_equal(pol.act_with_info(rows)[1], expected)


def test_saturation_is_applied_and_reported() -> None:
    pol = make_policy(gains=ADMISSIBLE.replace(k3=20.0))
    act, region, sat = pol.act_with_info(np.stack([in_d0(2.0, 0.9), in_d0(2.0, 0.1)]))
    assert list(region) == [Region.S3, Region.S3]
    assert list(sat) == [True, False]
    assert act[0, 0] == -12.0  # v = −20·0.9 = −18, clipped to −v̄
    assert act[0, 1] == pytest.approx(-1.0 + 18.0 * math.cos(0.9) / 5.0, rel=1e-12)  # ω from the law's v


@pytest.mark.parametrize("d", [0.0, 5e-324, 1e-300, 1e-12, 0.1])
def test_inside_z0_is_finite(d: float) -> None:
    """In Z0 (d < r0) the laws stay finite; at d = 0 the bearing reads 0 (docs/model.md §4)."""
    pol = make_policy()
    for alpha in (0.0, 1.0, -2.5):
        act, region, _ = pol.act_with_info(obs_row(target_sensed=1, d_target=d, alpha_target=alpha))
        assert np.all(np.isfinite(act)) and region != Region.OUT
    assert pol.modes(obs_row(target_sensed=1, d_target=0.0)) == Region.S2  # y_e = −R, θ_e = −π/2




@settings(max_examples=300, deadline=None)
@given(d=st.one_of(st.floats(0, 60), st.sampled_from([0.0, R0, 2 * R, R - A, R + A])),
       alpha=st.floats(-math.pi, math.pi, exclude_max=True),
       flags=st.tuples(*[st.sampled_from([0.0, 1.0])] * 4),
       psi=st.tuples(st.floats(0, 2 * math.pi), st.floats(0, 2 * math.pi)),
       relay_bearing=st.floats(-math.pi, math.pi, exclude_max=True))
def test_any_observation_gives_bounded_finite_actions(d: float, alpha: float, flags: tuple, psi: tuple,
                                                      relay_bearing: float) -> None:
    """Never NaN; with admissible gains the saturation never acts in D0 \\ Z0 nor outside D0
    (docs/model.md §5: the constraints guarantee |v| ≤ v̄, |ω| ≤ ω̄)."""
    sensed, in_rng, has_nb, relay = flags
    o = obs_row(in_range=in_rng, target_sensed=sensed, d_target=d * sensed, alpha_target=alpha * sensed,
                has_neighbour=has_nb, psi_minus=psi[0], psi_plus=psi[1], relay_flag=relay,
                relay_bearing=relay_bearing * relay)
    for gains in (HybridGains.paper(), ADMISSIBLE):
        act, region, sat = make_policy(gains=gains).act_with_info(o.astype(np.float32))
        assert np.all(np.isfinite(act))
        assert abs(act[0]) <= VMAX and abs(act[1]) <= WMAX
        if gains is ADMISSIBLE and (region == Region.OUT or d >= R0):
            assert not sat, (o, act, region)


# ====================================================================== shapes and purity
def test_policy_protocol_and_shapes() -> None:
    pol = make_policy()
    assert isinstance(pol, Policy)
    rng = np.random.default_rng(0)
    sim = BatchSim(PAPER.replace(init="in_range", initial_state=None), batch_size=3)
    obs = sim.reset(seed=1)                                           # (3, 5, obs_dim)
    acts = pol.act(obs)
    assert acts.shape == (3, 5, 2) and pol.modes(obs).shape == (3, 5)
    assert pol.act(obs[1]).shape == (5, 2) and pol.act(obs[1, 2]).shape == (2,)
    np.testing.assert_array_equal(pol.act(obs[1, 2]), acts[1, 2])
    np.testing.assert_array_equal(pol.act(obs[None, ...]), acts[None])
    perm = rng.permutation(5)  # no coupling between rows: permuting robots permutes actions
    np.testing.assert_array_equal(pol.act(obs[:, perm]), acts[:, perm])
    with pytest.raises(ValueError, match="shape"):
        pol.act(obs[..., :-1])
    bad = obs.copy()
    bad[0, 0, L["d_target"]] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        pol.act(bad)


def test_policy_is_pure() -> None:
    """Same observation, same action; obs untouched; works on a copy with the env gone."""
    pol = make_policy()
    sim = BatchSim(PAPER, batch_size=1)
    obs = sim.reset(seed=0)
    for _ in range(50):
        obs = sim.step(pol.act(obs)).obs
    saved = obs.copy()
    first = pol.act(obs)
    pol.act(np.roll(obs, 1, axis=1))  # another input in between must not matter
    del sim
    np.testing.assert_array_equal(pol.act(saved), first)
    np.testing.assert_array_equal(copy.deepcopy(pol).act(saved), first)
    np.testing.assert_array_equal(obs, saved)
    assert not any(isinstance(v, BatchSim) for v in vars(pol).values())


@pytest.mark.parametrize("obs_mode", OBS_MODES)
def test_every_layout_gives_same_actions(obs_mode: str) -> None:
    """Fields are looked up by name, so extra fields of other modes change nothing."""
    cfg = PAPER.replace(obs_mode=obs_mode)
    o_raw, o_mode = BatchSim(PAPER).reset(seed=0), BatchSim(cfg).reset(seed=0)
    np.testing.assert_array_equal(make_policy(cfg).act(o_mode), make_policy().act(o_raw))


# ====================================================================== Theorem 3.1: S invariant
def run_single(states: np.ndarray, steps: int, policy: HybridPolicy, rng: np.random.Generator | None) -> np.ndarray:
    """Integrate lone robots (B, 1, 3) under the policy; the measurements and observation come
    from core.sensing / core.observation, then the neighbour fields are overwritten by random
    ones (whatever the neighbours do). Returns the worst S violation of each robot."""
    worst = np.full(states.shape[0], -np.inf)
    for _ in range(steps + 1):
        m = sense(states, R, R0, (0.0, 0.0))
        worst = np.maximum(worst, s_violation(m.y_e[:, 0], m.theta_e[:, 0]))
        obs = build_observation(m)
        if rng is not None:
            b = states.shape[0]
            obs[:, 0, L["has_neighbour"]] = rng.integers(0, 2, b)
            obs[:, 0, L["psi_minus"]] = rng.uniform(0, 2 * np.pi, b)
            obs[:, 0, L["psi_plus"]] = rng.uniform(0, 2 * np.pi, b)
        states = unicycle_step(states, policy.act(obs), DT)
    return worst


def s_boundary(n_per_edge: int) -> np.ndarray:
    """Points on the six edges μ1…μ6 of S (the paper's proof of Thm 3.1)."""
    t = np.linspace(0.0, 1.0, n_per_edge)
    edges = [(-A + 0 * t, A * t), (-A * t, A + 0 * t), (A * t, A - A * t),
             (A + 0 * t, -A * t), (A * t, -A + 0 * t), (-A * t, -A + A * t)]
    return np.concatenate([np.stack(e, axis=-1) for e in edges])


def test_theorem_3_1_from_the_boundary_of_S() -> None:
    pts = s_boundary(30)
    phi = np.random.default_rng(3).uniform(-np.pi, np.pi, len(pts))
    worst = run_single(states_from(pts[:, 0], pts[:, 1], phi), 2000, make_policy(), np.random.default_rng(4))
    assert worst.max() <= OBS_TOL, pts[np.argmax(worst)]


in_s = st.tuples(st.floats(-A, A), st.floats(-A, A)).filter(lambda p: abs(p[0] + p[1]) <= A)


@settings(max_examples=6, deadline=None)
@given(points=st.lists(in_s, min_size=8, max_size=8), phi=st.floats(-math.pi, math.pi),
       seed=st.integers(0, 2**32 - 1))
def test_theorem_3_1_stays_in_S(points: list, phi: float, seed: int) -> None:
    """From anywhere in S, 20 s at dt = 0.01 with random ψ± every step: still in S."""
    p = np.array(points)
    phis = phi + np.linspace(0.0, 2 * np.pi, len(p), endpoint=False)
    worst = run_single(states_from(p[:, 0], p[:, 1], phis), 2000, make_policy(), np.random.default_rng(seed))
    assert worst.max() <= OBS_TOL, p[np.argmax(worst)]


# ====================================================================== Theorems 3.4–3.5: S1–S4 → S
LONE = EnclosingConfig(n_agents=1, R=R, v_max=VMAX, omega_max=WMAX, r0=R0, dt=DT, max_time=20.0,
                       init="given", initial_state=((R, 0.0, -math.pi / 2),))


def reach_s(y_e: np.ndarray, theta_e: np.ndarray, phi: np.ndarray, gains: HybridGains,
            stop_when_reached: bool = False) -> dict[str, np.ndarray]:
    """Run lone robots for 20 s in BatchSim (or until all reached S); time to reach S, S0
    excursion, left S after."""
    pol = make_policy(LONE, gains)
    sim = BatchSim(LONE, batch_size=len(y_e))
    obs = sim.reset(seed=0, initial_state=states_from(y_e, theta_e, phi))
    b = len(y_e)
    reach = np.full(b, np.nan)
    excursion = np.full(b, -np.inf)
    left_s = np.zeros(b, dtype=bool)
    saturated = np.zeros(b, dtype=bool)
    for k in range(LONE.n_steps + 1):
        m = sim.measurements
        y, th = m.y_e[:, 0], m.theta_e[:, 0]
        inside = s_violation(y, th) <= OBS_TOL
        left_s |= ~inside & ~np.isnan(reach)
        reach = np.where(np.isnan(reach) & inside, k * DT, reach)
        excursion = np.maximum(excursion, np.maximum(y - R, (-R + R0) - y))
        if k == LONE.n_steps or (stop_when_reached and not np.isnan(reach).any()):
            break
        act, _, sat = pol.act_with_info(obs)
        saturated |= sat[:, 0]
        obs = sim.step(act).obs
    return dict(reach=reach, excursion=excursion, left_s=left_s, saturated=saturated)


def check_reach(res: dict[str, np.ndarray]) -> None:
    assert not np.any(np.isnan(res["reach"])), "a robot did not reach S within 20 s"
    assert res["excursion"].max() <= OBS_TOL, "a robot left S0"
    assert not res["left_s"].any(), "a robot left S after reaching it"


@pytest.mark.slow
def test_theorems_3_4_3_5_grid_over_S0() -> None:
    """Every cell of S0 \\ S on a grid (boundaries of S0 included) reaches S, without leaving S0.
    With admissible gains the saturation never acts; the paper's k1 = 0.4 makes it act at
    |y_e| ≈ R, |sin θ_e| < δ (v = k1·R/δ = 12.02 > v̄), which is why check_gains flags it."""
    ys = np.linspace(-R + R0, R, 23)
    ths = np.linspace(-np.pi, np.pi, 36, endpoint=False)
    y, th = (g.ravel() for g in np.meshgrid(ys, ths))
    cell = classify(y, th, A, EPS)
    keep = cell != Region.S
    y, th, cell = y[keep], th[keep], cell[keep]
    assert set(np.unique(cell)) == {Region.S1, Region.S2, Region.S3, Region.S4}
    phi = np.random.default_rng(5).uniform(-np.pi, np.pi, len(y))
    res = reach_s(y, th, phi, ADMISSIBLE)
    check_reach(res)
    assert not res["saturated"].any()
    check_reach(reach_s(y, th, phi, HybridGains.paper()))


#: Each cell of S0 \\ S as a box (docs/model.md §3) from which S itself is filtered out.
_Y, _TH = (-R + R0, R), (-math.pi, math.pi)
CELL_BOXES = {
    # θ_e within float32 resolution (2.4e-7 rad) of π is the heading −π, i.e. S2, once it passes
    # through the float32 observation: keep the sampled S1 points clear of that wrap.
    Region.S1: (st.floats(*_Y), st.floats(A - EPS, math.pi - 1e-6)),
    Region.S2: (st.floats(*_Y), st.floats(-math.pi, -A + EPS)),
    Region.S3: (st.floats(0.0, R, exclude_min=True), st.floats(-A + EPS, A - EPS, exclude_min=True, exclude_max=True)),
    Region.S4: (st.floats(-R + R0, 0.0, exclude_max=True),
                st.floats(-A + EPS, A - EPS, exclude_min=True, exclude_max=True)),
}


@settings(max_examples=6, deadline=None)
@given(data=st.data())
def test_theorems_3_4_3_5_sampled(data: st.DataObject) -> None:
    """From sampled states of each cell S1–S4 a lone robot reaches S within 20 s, staying in S0."""
    cells, points = [], []
    for region, box in CELL_BOXES.items():
        drawn = data.draw(st.lists(st.tuples(*box).filter(lambda p: s_violation(p[0], p[1]) > 0),
                                   min_size=3, max_size=3), label=region.name)
        cells += [region] * 3
        points += drawn
    p = np.array(points)
    np.testing.assert_array_equal(classify(p[:, 0], p[:, 1], A, EPS), cells)
    phi = np.array(data.draw(st.lists(st.floats(-math.pi, math.pi), min_size=12, max_size=12), label="phi"))
    check_reach(reach_s(p[:, 0], p[:, 1], phi, HybridGains.paper(), stop_when_reached=True))


# ====================================================================== spacing sign (Thm 3.2–3.3)
def bunched_run(swap: bool, seconds: float = 30.0) -> tuple[float, float]:
    """Five robots on the circle within 0.4 rad, θ_e = 0: (final spacing error, final min ψ⁻)."""
    phi = np.arange(5) * 0.1
    start = np.stack([R * np.cos(phi), R * np.sin(phi), phi - np.pi / 2], axis=-1)
    cfg = PAPER.replace(init="given", initial_state=start, max_time=seconds)
    pol = make_policy(cfg, HybridGains(swap_spacing_sign=swap))
    sim = BatchSim(cfg)
    obs = sim.reset(seed=0)
    assert np.all(pol.modes(obs) == Region.S)
    for _ in range(cfg.n_steps):
        res = sim.step(pol.act(obs))
        obs = res.obs
    return float(res.team.spacing_error[0]), float(res.measurements.psi_minus[0].min())


def test_spacing_term_spreads_the_robots() -> None:
    e_psi, _ = bunched_run(swap=False)
    assert e_psi < 2 * 0.24 * DT


def test_swapped_spacing_term_bunches_the_robots() -> None:
    e_psi, min_gap = bunched_run(swap=True)
    assert e_psi > 2 * np.pi / 5  # the largest gap is still (nearly) the whole circle
    assert min_gap < 2 * 0.24 * DT  # and the robots closed up instead


# ====================================================================== Section 5: the paper scenario
@pytest.fixture(scope="module")
def paper_run() -> dict[str, np.ndarray]:
    pol = make_policy()
    sim = BatchSim(PAPER, batch_size=1)
    obs = sim.reset(seed=0)
    T = PAPER.n_steps
    out = {k: np.zeros(T + 1, dtype=bool) for k in ("holds", "holds_fine", "saturated", "clipped")}
    out["in_d0"] = np.zeros((T + 1, 5), dtype=bool)
    out["d"] = np.zeros((T + 1, 5))
    out["e_psi"] = np.zeros(T + 1)
    out["regions"] = np.zeros((T + 1, 5), dtype=np.int64)
    for k in range(T + 1):
        team, m = sim.team, sim.measurements
        out["holds"][k], out["holds_fine"][k] = team.holds[0], team.holds_fine[0]
        out["in_d0"][k], out["d"][k], out["e_psi"][k] = m.in_d0[0], m.d[0], team.spacing_error[0]
        act, region, sat = pol.act_with_info(obs)
        out["regions"][k], out["saturated"][k] = region[0], sat.any()
        if k < T:
            res = sim.step(act)
            out["clipped"][k + 1] = res.clipped.any()
            obs = res.obs
    out["times"] = np.arange(T + 1) * DT
    return out


def test_paper_scenario_converges_before_40s(paper_run: dict[str, np.ndarray]) -> None:
    t_conv = convergence_time(paper_run["holds"], paper_run["times"])
    assert t_conv < 40.0  # NaN (never settles) fails too
    assert paper_run["holds"][paper_run["times"] >= t_conv].all()


def test_paper_scenario_final_spacing(paper_run: dict[str, np.ndarray]) -> None:
    last_5s = paper_run["times"] > paper_run["times"][-1] - 5.0
    assert paper_run["e_psi"][last_5s].mean() < 0.01


def test_paper_scenario_start_and_d0_kept(paper_run: dict[str, np.ndarray]) -> None:
    in_d0, d = paper_run["in_d0"], paper_run["d"]
    assert in_d0[0].sum() == 3  # three robots start in D0, the others join (Sec. 5)
    entered = np.maximum.accumulate(in_d0, axis=0)
    assert np.all(d[entered] <= 2 * R + OBS_TOL)
    assert in_d0[-1].all()
    out = paper_run["regions"] == Region.OUT
    assert np.all(out == ~in_d0)


def test_paper_scenario_never_saturates(paper_run: dict[str, np.ndarray]) -> None:
    assert not paper_run["saturated"].any() and not paper_run["clipped"].any()
