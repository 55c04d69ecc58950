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
