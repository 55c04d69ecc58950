import numpy as np
import pytest

from enclosing_env.core.metrics import (
    ConvergenceTracker,
    convergence_time,
    formation_holds,
    min_pairwise_distance,
    spacing_error,
)
from enclosing_env.core.sensing import sense


def test_convergence_time_known_answers():
    t = np.arange(6) * 0.5
    holds = np.array([[0, 0], [1, 1], [1, 0], [1, 1], [1, 1], [1, 0]], bool)
    np.testing.assert_array_equal(convergence_time(holds, t), [0.5, np.nan])
    assert convergence_time(np.ones((3, 1), bool), t[:3])[0] == 0.0
    tr = ConvergenceTracker(2)
    for k in range(6):
        tr.update(holds[k], t[k])
    np.testing.assert_array_equal(tr.result(), [0.5, np.nan])


def test_formation_holds_needs_all_in_range():
    assert not formation_holds(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([False]), 0.05)[0]
    assert formation_holds(np.array([0.04]), np.array([0.0]), np.array([0.01]), np.array([True]), 0.05)[0]


def test_spacing_error_even_and_uneven():
    phi = np.array([0.0, 2.0, 4.0])
    st = np.stack([3 * np.cos(phi), 3 * np.sin(phi), np.zeros(3)], -1)[None]
    m = sense(st, 3.0, 0.25, (0.0, 0.0))
    assert spacing_error(m, 3)[0] == pytest.approx(abs(2 * np.pi - 4.0 - 2 * np.pi / 3))
    # a lone robot in range counts its gap as the whole circle
    m1 = sense(st[:, :1], 3.0, 0.25, (0.0, 0.0))
    assert spacing_error(m1, 1)[0] == 0.0


def test_min_pairwise_distance_matches_brute_force(rng):
    for n in (1, 2, 5, 40, 300):
        pos = rng.normal(size=(3, n, 2)) * 5
        got = min_pairwise_distance(pos)
        if n == 1:
            assert np.isinf(got).all()
            continue
        d = np.hypot(*(pos[:, :, None, :] - pos[:, None, :, :]).transpose(3, 0, 1, 2))
        d[:, np.arange(n), np.arange(n)] = np.inf
        np.testing.assert_allclose(got, d.min(axis=(1, 2)))
    line = np.zeros((1, 30, 2))
    line[0, :, 1] = np.arange(30) ** 1.5  # all on one vertical line
    assert min_pairwise_distance(line)[0] == pytest.approx(1.0)


# ---------------------------------------------------------------- kernels against brute force
from enclosing_env.core.jit import JIT_DISABLED  # noqa: E402
from enclosing_env.core.metrics import close_pairs, target_frame_heading_error, team_metrics  # noqa: E402

BIG = 120 if JIT_DISABLED else 1000


def _brute_min(pos, present=None):
    n = pos.shape[0]
    best = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            if present is None or (present[i] and present[j]):
                best = min(best, np.hypot(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]))
    return best


@pytest.mark.parametrize("n", [1, 2, 3, 32, 33, 100, pytest.param(BIG, marks=pytest.mark.slow)])
def test_min_pairwise_distance_exact_with_and_without_present(rng, n):
    pos = rng.normal(size=(4, n, 2)) * np.array([1e-3, 1.0, 1e3, 1.0])[:, None, None]
    pos[3, :, 0] = 0.0  # all on one vertical line: the sweep in x cannot prune
    if n >= 2:
        pos[1, -1] = pos[1, 0]  # a coincident pair
    present = rng.random((4, n)) < 0.5
    got, got_p = min_pairwise_distance(pos), min_pairwise_distance(pos, present)
    for b in range(4):
        assert got[b] == _brute_min(pos[b])  # exact: the same hypot of the same pair
        assert got_p[b] == _brute_min(pos[b], present[b])
    state = np.concatenate([pos, np.zeros((4, n, 1))], axis=-1)
    np.testing.assert_array_equal(min_pairwise_distance(state[..., :2]), got)  # a strided view


def test_min_pairwise_distance_tiny_and_huge_scales():
    # squared distances that under- or overflow are settled by hypot
    for scale in (1e-170, 1e-155, 1e160, 1e200):
        pos = np.array([[[0.0, 0.0], [3.0, 4.0], [10.0, 0.0], [3.0, 4.5]]]) * scale
        assert min_pairwise_distance(pos)[0] == _brute_min(pos[0]) > 0.0


def test_close_pairs_match_brute_force(rng):
    pos = rng.normal(size=(3, 6, 2))
    present = rng.random((3, 6)) < 0.7
    i, j = np.triu_indices(6, 1)
    for pres in (None, present):
        got = close_pairs(pos, 1.0, pres)
        assert got.shape == (3, 15) and got.dtype == bool
        for b in range(3):
            ref = [np.hypot(*(pos[b, a] - pos[b, c])) < 1.0 and (pres is None or (pres[b, a] and pres[b, c]))
                   for a, c in zip(i, j)]
            np.testing.assert_array_equal(got[b], ref)
    assert close_pairs(pos[0], 1.0).shape == (15,)  # no batch axis


def _brute_team(m, b, n_agents, tol, alive=None):
    n = m.phi.shape[1]
    al = np.ones(n, bool) if alive is None else alive[b]
    k = int(al.sum()) if alive is not None else n_agents
    inr = m.in_range[b] & al
    eff = np.where(m.has_neighbour[b], m.psi_minus[b], 2 * np.pi)
    e_psi = max([abs(eff[i] - 2 * np.pi / max(k, 1)) for i in range(n) if inr[i]], default=2 * np.pi)
    e_y = max([abs(m.y_e[b, i]) for i in range(n) if al[i]], default=0.0)
    e_th = max([abs(m.theta_e[b, i]) for i in range(n) if al[i]], default=0.0)
    allin = bool(np.all(inr == al)) and al.any()
    return e_psi, e_y, e_th, allin, allin and max(e_psi, e_y, e_th) < tol


def test_team_metrics_match_brute_force(rng):
    n, B = 6, 8
    phi = np.sort(rng.uniform(0, 2 * np.pi, (B, n)), axis=1)
    d = 3.0 + rng.normal(size=(B, n)) * 0.02
    d[0, 0] = 9.0  # one out of range
    st = np.stack([d * np.cos(phi), d * np.sin(phi), phi - np.pi / 2 + rng.normal(size=(B, n)) * 0.01], -1)
    m = sense(st, 3.0, 0.25, (0.0, 0.0))
    alive = rng.random((B, n)) < 0.8
    alive[1] = False  # nobody alive: never holds
    for al in (None, alive, np.ones((B, n), bool)):
        tm = team_metrics(m, st[..., :2], n, 0.3, 0.05, alive=al)
        for b in range(B):
            ref = _brute_team(m, b, n, 0.3, None if al is None or al.all() else al)
            assert tm.spacing_error[b] == ref[0] and tm.y_error[b] == ref[1] and tm.theta_error[b] == ref[2]
            assert tm.all_in_range[b] == ref[3] and tm.holds[b] == ref[4]
            assert tm.holds_fine[b] == (ref[3] and max(ref[:3]) < 0.05)
        np.testing.assert_array_equal(tm.min_distance, min_pairwise_distance(st[..., :2]))
    np.testing.assert_array_equal(spacing_error(m, n), team_metrics(m, st[..., :2], n, 0.3, 0.05).spacing_error)
    np.testing.assert_array_equal(
        formation_holds(tm.spacing_error, tm.y_error, tm.theta_error, tm.all_in_range, 0.3), tm.holds)


def test_target_frame_heading_error_matches_definition(rng):
    B, n = 4, 5
    st = rng.normal(size=(B, n, 3)) * 3
    m = sense(st, 3.0, 0.25, (0.0, 0.0))
    speed = rng.normal(size=(B, n))
    speed[:, 0] = 0.0
    vel = rng.normal(size=(B, 2))
    vel[1] = 0.0
    assert target_frame_heading_error(m, st[..., 2], speed, np.zeros((B, 2))) is m.theta_e
    got = target_frame_heading_error(m, st[..., 2], speed, vel)
    for b in range(B):
        for i in range(n):
            wx = speed[b, i] * np.cos(st[b, i, 2]) - vel[b, 0]
            wy = speed[b, i] * np.sin(st[b, i, 2]) - vel[b, 1]
            if (vel[b] == 0).all() or (wx == 0 and wy == 0):
                assert got[b, i] == m.theta_e[b, i]
            else:
                a = np.mod(np.arctan2(wy, wx) - (m.phi[b, i] - np.pi / 2) + np.pi, 2 * np.pi) - np.pi
                assert got[b, i] == pytest.approx(a, abs=1e-12)
