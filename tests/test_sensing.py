import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from enclosing_env.core.sensing import (
    angle_mod_2pi,
    orbit_errors,
    range_flags,
    relay,
    sense,
    separation_angles,
    target_geometry,
)

TWO_PI = 2 * np.pi


def _polar_state(d, phi, theta=None):
    d, phi = np.asarray(d, float), np.asarray(phi, float)
    th = np.zeros_like(d) if theta is None else np.asarray(theta, float)
    return np.stack([d * np.cos(phi), d * np.sin(phi), th], axis=-1)[None]


def brute_force(phi, in_range):
    """Reference: docs/model.md §2 literally, O(n²)."""
    B, n = phi.shape
    pm, pp = np.zeros((B, n)), np.zeros((B, n))
    has = np.zeros((B, n), bool)
    for b in range(B):
        for i in range(n):
            others = [j for j in range(n) if j != i and in_range[b, j]]
            if not in_range[b, i] or not others:
                continue
            psi = [angle_mod_2pi(phi[b, j] - phi[b, i]) for j in others]
            pm[b, i], pp[b, i], has[b, i] = min(psi), angle_mod_2pi(TWO_PI - max(psi)), True
    return pm, pp, has


def test_geometry_and_orbit_errors_at_known_points():
    # Robot at (4, 0) heading −y (clockwise tangent at φ = 0): θ_e = 0, y_e = 1.
    state = np.array([[[4.0, 0.0, -np.pi / 2], [0.0, 2.0, np.pi / 2], [-3.0, 0.0, 0.0]]])
    phi, d, alpha = target_geometry(state, (0.0, 0.0))
    np.testing.assert_allclose(d, [[4.0, 2.0, 3.0]])
    np.testing.assert_allclose(phi, [[0.0, np.pi / 2, np.pi]])
    # target bearings: from (4,0) heading −y the target (direction π) is at −π/2 (to the right) → α = −π/2
    np.testing.assert_allclose(alpha, [[-np.pi / 2, -np.pi, 0.0]], atol=1e-12)
    y_e, th_e = orbit_errors(d, alpha, 3.0)
    np.testing.assert_allclose(y_e, [[1.0, -1.0, 0.0]])
    # second robot heads radially outward (θ_e = +π/2); third heads at the target (θ_e = −π/2)
    np.testing.assert_allclose(th_e, [[0.0, np.pi / 2, -np.pi / 2]], atol=1e-12)
    # θ_e = θ − (φ − π/2) (docs/model.md §2)
    np.testing.assert_allclose(th_e, np.angle(np.exp(1j * (state[..., 2] - (phi - np.pi / 2)))), atol=1e-12)


@given(st.floats(-np.pi, np.pi - 1e-9))
def test_theta_e_equals_papers_piecewise_formula(alpha):
    _, th = orbit_errors(np.array([1.0]), np.array([alpha]), 1.0)
    paper = -alpha - np.pi / 2 if alpha <= np.pi / 2 else -alpha + 1.5 * np.pi
    assert -np.pi <= th[0] < np.pi
    assert th[0] == pytest.approx(paper, abs=1e-12)


def test_range_flags_closed_D0_open_Z0():
    in_d0, in_rng = range_flags(np.array([0.0, 0.1, 0.25, 3.0, 6.0, 6.0001]), 3.0, 0.25)
    np.testing.assert_array_equal(in_d0, [True, True, True, True, True, False])
    np.testing.assert_array_equal(in_rng, [False, False, True, True, True, False])


def test_known_angles_neighbours_and_gaps():
    # Four robots in range at 0, π/2, π, 3π/2 — plus one outside D0 (ignored as a neighbour).
    phi = np.array([0.0, np.pi / 2, np.pi, 1.5 * np.pi, 0.1])
    st_ = _polar_state([3, 3, 3, 3, 10], phi)
    m = sense(st_, 3.0, 0.25, (0.0, 0.0))
    np.testing.assert_array_equal(m.in_range[0], [True, True, True, True, False])
    np.testing.assert_allclose(m.psi_minus[0, :4], np.pi / 2)
    np.testing.assert_allclose(m.psi_plus[0, :4], np.pi / 2)
    np.testing.assert_array_equal(m.sep.next_idx[0], [1, 2, 3, 0, -1])   # counter-clockwise = behind
    np.testing.assert_array_equal(m.sep.prev_idx[0], [3, 0, 1, 2, -1])   # clockwise = ahead
    assert m.psi_minus[0, 4] == 0 and not m.has_neighbour[0, 4]


def test_uneven_gaps():
    phi = np.array([0.0, 0.5, 2.0])
    sep = separation_angles(phi[None], np.ones((1, 3), bool))
    np.testing.assert_allclose(sep.psi_minus[0], [0.5, 1.5, TWO_PI - 2.0])
    np.testing.assert_allclose(sep.psi_plus[0], [TWO_PI - 2.0, 0.5, 1.5])


def test_lone_robot_in_range_has_no_neighbour():
    m = sense(_polar_state([3.0, 20.0], [0.3, 1.0]), 3.0, 0.25, (0.0, 0.0))
    assert not m.has_neighbour[0].any()
    assert m.psi_minus[0, 0] == 0 and m.psi_plus[0, 0] == 0
    assert m.sep.next_idx[0, 0] == -1


def test_exactly_one_neighbour_gaps_sum_to_two_pi():
    m = sense(_polar_state([3.0, 4.0], [0.3, 2.0]), 3.0, 0.25, (0.0, 0.0))
    np.testing.assert_allclose(m.psi_minus[0] + m.psi_plus[0], TWO_PI)
    np.testing.assert_allclose(m.psi_minus[0], [1.7, TWO_PI - 1.7])


def test_two_robots_on_one_ray():
    sep = separation_angles(np.array([[1.0, 1.0, 3.0]]), np.ones((1, 3), bool))
    np.testing.assert_allclose(sep.psi_minus[0], [0.0, 0.0, TWO_PI - 2.0])
    np.testing.assert_allclose(sep.psi_plus[0], [TWO_PI - 2.0, TWO_PI - 2.0, 2.0])
    assert sep.next_idx[0, 0] == 1 and sep.next_idx[0, 1] == 0
    pm, pp, _ = brute_force(np.array([[1.0, 1.0, 3.0]]), np.ones((1, 3), bool))
    np.testing.assert_allclose(sep.psi_minus, pm)
    np.testing.assert_allclose(sep.psi_plus, pp)


def test_all_on_one_ray_and_minus_pi_equals_pi():
    sep = separation_angles(np.array([[np.pi, -np.pi, np.pi]]), np.ones((1, 3), bool))
    np.testing.assert_array_equal(sep.psi_minus, 0.0)
    np.testing.assert_array_equal(sep.psi_plus, 0.0)
    assert sep.has_neighbour.all()


def test_robot_exactly_at_target_is_finite():
    st_ = np.array([[[0.0, 0.0, 1.0], [3.0, 0.0, 0.0]]])
    m = sense(st_, 3.0, 0.25, (0.0, 0.0), sensing_radius=12.0)
    for name in ("phi", "d", "alpha", "y_e", "theta_e"):
        assert np.all(np.isfinite(getattr(m, name))), name
    assert m.alpha[0, 0] == 0.0 and not m.in_range[0, 0] and m.in_d0[0, 0]
    assert np.all(np.isfinite(m.psi_minus)) and not m.has_neighbour[0, 1]


def _check_separation(phi: np.ndarray, in_rng: np.ndarray):
    """separation_angles against brute_force; the named neighbours are others in range and the
    next-neighbour realises ψ⁻. Returns (sep, ψ⁺ reference, the (b, i) with a neighbour, P_i)."""
    sep = separation_angles(phi, in_rng)
    pm, pp, has = brute_force(phi, in_rng)
    np.testing.assert_allclose(sep.psi_minus, pm, atol=1e-12)
    np.testing.assert_allclose(sep.psi_plus, pp, atol=1e-12)
    np.testing.assert_array_equal(sep.has_neighbour, has)
    b, i = np.nonzero(has)
    j, k = sep.next_idx[b, i], sep.prev_idx[b, i]
    assert np.all(j != i) and np.all(k != i) and in_rng[b, j].all() and in_rng[b, k].all()
    np.testing.assert_allclose(angle_mod_2pi(phi[b, j] - phi[b, i]), pm[b, i], atol=1e-12)
    return sep, pp, b, i, k


@given(arrays(np.float64, (3, 7), elements=st.sampled_from(np.linspace(-np.pi, np.pi, 9)[:-1].tolist()
                                                              + [np.pi, 0.1234, -2.5])),
       arrays(np.bool_, (3, 7)))
def test_sort_matches_brute_force_even_with_ties(phi, in_rng):
    _check_separation(phi, in_rng)


@given(arrays(np.float64, (4, 6, 2), elements=st.floats(-8, 8)))
def test_sum_of_psi_minus_is_two_pi(xy):
    state = np.concatenate([xy, np.zeros((4, 6, 1))], axis=-1)
    m = sense(state, 3.0, 0.25, (0.0, 0.0))
    for b in range(4):
        inr = m.in_range[b]
        rays = np.sort(angle_mod_2pi(m.phi[b, inr]))
        gaps = np.diff(np.r_[rays, rays[:1] + TWO_PI]) if rays.size else rays
        # Shared rays are the paper's degenerate case; rays closer than float64's resolution of an
        # angle near 2π (4.4e-16) are numerically shared (ψ mod 2π rounds to 2π ↦ 0), so keep a margin.
        if inr.sum() >= 2 and gaps.min() > 1e-9:
            assert m.psi_minus[b, inr].sum() == pytest.approx(TWO_PI, abs=1e-9)
            assert m.psi_plus[b, inr].sum() == pytest.approx(TWO_PI, abs=1e-9)


def test_relay_follows_fewest_hops_then_nearest():
    # sensing radius 12: robot 1 at 10 m senses the target; robot 2 at 20 m senses robot 1 only;
    # robot 3 at 31 m senses robot 2 (hop 2) and robot 4 (hop 2, farther) — nearest wins;
    # robot 5 is isolated.
    pos = np.array([[3, 0], [10, 0], [20, 0], [31, 0], [31, 11.5], [200, 200]], float)
    pos[4] = [20 + 0.0, 11.9]
    state = np.concatenate([pos, np.zeros((6, 1))], axis=1)[None]
    sensed = np.hypot(pos[:, 0], pos[:, 1]) <= 12.0
    r = relay(state, sensed[None], 12.0)
    assert list(r.flag[0]) == [False, False, True, True, True, False]
    assert r.idx[0, 2] == 1 and r.idx[0, 3] == 2 and r.idx[0, 5] == -1
    assert r.dist[0, 2] == pytest.approx(10.0) and r.dist[0, 5] == 0.0
    # robot 2 at (20, 0) heading 0 sees robot 1 at (10, 0) behind it: bearing −π
    assert r.bearing[0, 2] == pytest.approx(-np.pi)


def test_relay_absent_with_infinite_sensing():
    m = sense(_polar_state([100.0, 3.0], [0.0, 1.0]), 3.0, 0.25, (0.0, 0.0))
    assert m.target_sensed.all() and not m.relay.flag.any()


# ---------------------------------------------------------------- the compiled kernels against
# brute-force references written from the definitions (loops over robots and pairs)
from enclosing_env.core.jit import JIT_DISABLED  # noqa: E402
from enclosing_env.core.sensing import nearest_robot, neighbour_offsets  # noqa: E402

#: The largest team checked (smaller when numba is off: the kernels then run as Python loops).
BIG = 120 if JIT_DISABLED else 1000


def _wrap(a):
    w = np.mod(np.asarray(a, float) + np.pi, TWO_PI) - np.pi
    return np.where(w >= np.pi, w - TWO_PI, w)


def brute_relay(state, sensed, radius, members=None):
    """Relay by definition: hops by repeated relaxation over pairs, then fewest hops, nearest, lowest index."""
    n = len(state)
    mem = np.ones(n, bool) if members is None else members
    d = np.hypot(*(state[None, :, :2] - state[:, None, :2]).transpose(2, 0, 1))
    adj = (d <= radius) & ~np.eye(n, dtype=bool) & mem[None, :] & mem[:, None]
    hops = [0 if (sensed[i] and mem[i]) else np.inf for i in range(n)]
    for _ in range(n):
        hops = [min([hops[i]] + [hops[j] + 1 for j in range(n) if adj[i, j]]) for i in range(n)]
    out = []
    for i in range(n):
        cands = [j for j in range(n) if adj[i, j] and np.isfinite(hops[j])]
        if sensed[i] or not mem[i] or not cands:
            out.append((False, -1, 0.0, 0.0))
            continue
        h = min(hops[j] for j in cands)
        j = min((j for j in cands if hops[j] == h), key=lambda j: (d[i, j], j))
        dx, dy = state[j, :2] - state[i, :2]
        out.append((True, j, d[i, j], float(_wrap(np.arctan2(dy, dx) - state[i, 2]))))
    return out


def brute_nearest(state, radius, present=None):
    n = len(state)
    pres = np.ones(n, bool) if present is None else present
    out = []
    for i in range(n):
        best, bj = np.inf, -1
        for j in range(n):
            if j == i or not (pres[i] and pres[j]):
                continue
            dij = np.hypot(*(state[j, :2] - state[i, :2]))
            if dij <= radius and dij < best:
                best, bj = dij, j
        if bj < 0:
            out.append((False, 0.0, 0.0))
        else:
            dx, dy = state[bj, :2] - state[i, :2]
            out.append((True, best, float(_wrap(np.arctan2(dy, dx) - state[i, 2]))))
    return out


def _random_state(rng, B, n, spread=6.0):
    st = rng.normal(size=(B, n, 3)) * spread
    st[..., 2] = rng.uniform(-np.pi, np.pi, (B, n))
    return st


@pytest.mark.parametrize("n", [1, 2, 5, 40])
def test_relay_matches_brute_force(rng, n):
    for radius in (4.0, 9.0):
        st = _random_state(rng, 6, n, spread=10.0)
        sensed = np.hypot(st[..., 0], st[..., 1]) <= radius
        members = rng.random((6, n)) < 0.75
        for mem in (None, members):
            r = relay(st, sensed, radius, mem)
            for b in range(6):
                ref = brute_relay(st[b], sensed[b], radius, None if mem is None else mem[b])
                np.testing.assert_array_equal(r.flag[b], [x[0] for x in ref])
                np.testing.assert_array_equal(r.idx[b], [x[1] for x in ref])
                np.testing.assert_array_equal(r.dist[b], [x[2] for x in ref])
                np.testing.assert_allclose(r.bearing[b], [x[3] for x in ref], atol=1e-12)


def test_relay_chain_of_many_hops():
    # robots every 1 m along a line, only the first senses the target: hop k follows robot k − 1
    n = 60
    st = np.zeros((1, n, 3))
    st[0, :, 0] = np.arange(n, dtype=float)
    sensed = np.zeros((1, n), bool)
    sensed[0, 0] = True
    r = relay(st, sensed, 1.0)
    assert not r.flag[0, 0] and r.flag[0, 1:].all()
    np.testing.assert_array_equal(r.idx[0, 1:], np.arange(n - 1))
    np.testing.assert_array_equal(r.bearing[0, 1:], -np.pi)  # heading +x, the leader right behind


@pytest.mark.parametrize("n", [1, 2, 5, 40])
def test_nearest_robot_matches_brute_force(rng, n):
    st = _random_state(rng, 5, n)
    st[0, -1] = st[0, 0]  # two robots at one spot (distance 0, the first index wins)
    present = rng.random((5, n)) < 0.7
    for radius in (np.inf, 3.0):
        for pres in (None, present):
            near = nearest_robot(st, radius, pres)
            for b in range(5):
                ref = brute_nearest(st[b], radius, None if pres is None else pres[b])
                np.testing.assert_array_equal(near.flag[b], [x[0] for x in ref])
                np.testing.assert_array_equal(near.dist[b], [x[1] for x in ref])
                np.testing.assert_allclose(near.bearing[b], [x[2] for x in ref], atol=1e-12)


def test_neighbour_offsets_measure_the_named_neighbours(rng):
    st = _random_state(rng, 4, 7, spread=3.0)
    m = sense(st, 3.0, 0.25, (0.0, 0.0), neighbours=True)
    nb = neighbour_offsets(st, m.sep)
    for field in ("ahead_dist", "ahead_bearing", "behind_dist", "behind_bearing"):
        np.testing.assert_array_equal(getattr(nb, field), getattr(m.neighbours, field))
    for b in range(4):
        for i in range(7):
            if not m.has_neighbour[b, i]:
                assert nb.ahead_dist[b, i] == nb.behind_bearing[b, i] == 0.0
                continue
            for j, dist, bear in ((m.sep.prev_idx[b, i], nb.ahead_dist, nb.ahead_bearing),
                                  (m.sep.next_idx[b, i], nb.behind_dist, nb.behind_bearing)):
                dx, dy = st[b, j, :2] - st[b, i, :2]
                assert dist[b, i] == np.hypot(dx, dy)
                assert bear[b, i] == pytest.approx(float(_wrap(np.arctan2(dy, dx) - st[b, i, 2])), abs=1e-12)


@pytest.mark.parametrize("n", [1, 2, 5, BIG])
def test_sense_matches_the_definitions(rng, n):
    """Every field of ``sense`` against the definitions, fixed and moving target, masks, finite sensing."""
    from _truth import separation
    from _truth import target_geometry as truth_geometry

    B = 3
    st = _random_state(rng, B, n, spread=4.0)
    members = rng.random((B, n)) < 0.8
    present = members | (rng.random((B, n)) < 0.5)
    for target in ((0.0, 0.0), (0.75, -0.5), rng.normal(size=(B, 2))):
        for radius, mem, pres in ((np.inf, None, None), (5.0, members, present)):
            m = sense(st, 3.0, 0.25, target, radius, nearest=n <= 200, members=mem, present=pres,
                      neighbours=True)
            for b in range(B):
                tgt = target[b] if isinstance(target, np.ndarray) else target
                phi, d, alpha = truth_geometry(st[b], tgt)
                np.testing.assert_allclose(m.phi[b], phi, atol=1e-12)
                np.testing.assert_array_equal(m.d[b], d)
                np.testing.assert_allclose(m.alpha[b], alpha, atol=1e-12)
                np.testing.assert_array_equal(m.y_e[b], d - 3.0)
                np.testing.assert_allclose(m.theta_e[b], _wrap(-alpha - np.pi / 2), atol=1e-12)
                np.testing.assert_array_equal(m.in_range[b], (d >= 0.25) & (d <= 6.0))
                np.testing.assert_array_equal(m.target_sensed[b], d <= radius)
                if n <= 200:
                    ref = separation(st[b], tgt, 3.0, 0.25, None if mem is None else mem[b])
                    np.testing.assert_array_equal(m.has_neighbour[b], [x[0] for x in ref])
                    np.testing.assert_allclose(m.psi_minus[b], [x[1] for x in ref], atol=1e-12)
                    np.testing.assert_allclose(m.psi_plus[b], [x[2] for x in ref], atol=1e-12)
                    nref = brute_nearest(st[b], radius, None if pres is None else pres[b])
                    np.testing.assert_array_equal(m.nearest.dist[b], [x[1] for x in nref])
                inr = m.in_range[b] if mem is None else m.in_range[b] & mem[b]
                if inr.sum() >= 2:  # gaps around the circle add up to 2π (no ties here)
                    assert m.psi_minus[b, inr].sum() == pytest.approx(TWO_PI, abs=1e-9)
            if radius < np.inf and n <= 200:
                sensed = m.target_sensed
                r = relay(st, sensed, radius, mem)
                for f in ("flag", "idx", "dist", "bearing"):
                    np.testing.assert_array_equal(getattr(m.relay, f), getattr(r, f))


def test_ties_at_scale_match_brute_force(rng):
    # many robots on few rays (power-of-two multiples of a few points give identical angles)
    n = min(BIG, 300)
    base = rng.normal(size=(4, 2)) * 2.0
    xy = base[rng.integers(0, 4, n)] * (2.0 ** rng.integers(-1, 2, n))[:, None]
    phi = np.arctan2(xy[:, 1], xy[:, 0])[None]
    inr = (rng.random((1, n)) < 0.9)
    _check_separation(phi, inr)


@given(arrays(np.float64, (2, 40), elements=st.sampled_from([-np.pi, -1.0, 0.0, 0.5, 2.0, np.pi])),
       arrays(np.bool_, (2, 40)))
def test_merge_sort_path_matches_brute_force_with_ties(phi, in_rng):
    """More than 32 robots in range take the merge sort; ties must still resolve as the definition says."""
    sep, pp, b, i, k = _check_separation(phi, in_rng)
    several = np.array([len(set(angle_mod_2pi(phi[bb, in_rng[bb]]))) >= 2 for bb in b], bool)
    np.testing.assert_allclose(angle_mod_2pi(phi[b, i] - phi[b, k])[several], pp[b, i][several], atol=1e-12)


def test_elementwise_helpers_keep_any_shape():
    d = np.linspace(0.0, 7.0, 24).reshape(2, 3, 4)
    alpha = np.linspace(-np.pi, np.pi, 24, endpoint=False).reshape(2, 3, 4)
    y_e, th = orbit_errors(d, alpha, 3.0)
    assert y_e.shape == th.shape == (2, 3, 4)
    np.testing.assert_array_equal(y_e, d - 3.0)
    np.testing.assert_allclose(th, _wrap(-alpha - np.pi / 2), atol=1e-15)
    in_d0, in_rng = range_flags(d[:, ::2], 3.0, 0.25)  # a strided view
    np.testing.assert_array_equal(in_d0, d[:, ::2] <= 6.0)
    np.testing.assert_array_equal(in_rng, (d[:, ::2] <= 6.0) & (d[:, ::2] >= 0.25))
    y1, t1 = orbit_errors(np.float64(4.0), np.float64(0.0), 3.0)
    assert float(y1) == 1.0 and float(t1) == pytest.approx(-np.pi / 2)


def test_angles_far_from_the_usual_range_wrap_like_numpy():
    # headings many turns away take the fmod path of the wraps: same bits as numpy's np.mod
    st = np.array([[[1.0, 2.0, 1e6], [-3.0, 0.5, -40.0], [2.0, -2.0, 7.0]]])
    _, _, alpha = target_geometry(st, (0.0, 0.0))
    dx, dy = st[0, :, 0], st[0, :, 1]
    np.testing.assert_allclose(alpha[0], _wrap(np.arctan2(-dy, -dx) - st[0, :, 2]), atol=1e-12)
    assert np.all((alpha >= -np.pi) & (alpha < np.pi))
