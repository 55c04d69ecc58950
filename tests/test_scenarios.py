import numpy as np
import pytest

from enclosing_env.core.config import PAPER_INITIAL_STATE, EnclosingConfig
from enclosing_env.core.scenarios import initial_states


def test_in_range_annulus_uniform_by_area():
    c = EnclosingConfig(n_agents=4000, init="in_range")
    s = initial_states(c, 7, [0])[0]
    d = np.hypot(s[:, 0], s[:, 1])
    assert d.min() >= c.r0 and d.max() <= 2 * c.R
    # uniform by area: P(d ≤ r) = (r² − r0²)/((2R)² − r0²); at r = R·√2 ... check the median
    r_med = np.sqrt(0.5 * ((2 * c.R) ** 2 + c.r0 ** 2))
    assert np.mean(d <= r_med) == pytest.approx(0.5, abs=0.03)
    assert np.all((s[:, 2] >= -np.pi) & (s[:, 2] < np.pi))


def test_square_outside_Z0_and_inside_square():
    c = EnclosingConfig(n_agents=3000, init="square", square_size=0.6, r0=0.25)
    s = initial_states(c, 3, [0])[0]
    assert np.all(np.hypot(s[:, 0], s[:, 1]) >= c.r0)
    assert np.all(np.abs(s[:, :2]) <= 0.3)


def test_target_offset_moves_starts():
    c = EnclosingConfig(n_agents=50, target=(100.0, -5.0))
    s = initial_states(c, 3, [0])[0]
    d = np.hypot(s[:, 0] - 100.0, s[:, 1] + 5.0)
    assert d.min() >= c.r0 and d.max() <= 6.0


def test_start_depends_only_on_seed_and_episode_index():
    c = EnclosingConfig()
    a = initial_states(c, 11, [0, 1, 2, 3])
    b = initial_states(c, 11, [2, 3])
    np.testing.assert_array_equal(a[2:], b)
    assert not np.array_equal(initial_states(c, 12, [0]), a[:1])


def test_paper_starts():
    s = initial_states(EnclosingConfig.preset("paper"), 0, [0, 1])
    np.testing.assert_array_equal(s[0], np.array(PAPER_INITIAL_STATE))
    np.testing.assert_array_equal(s[1], s[0])
    # three robots start in D0 (Sec. 5)
    assert (np.hypot(s[0, :, 0], s[0, :, 1]) <= 6.0).sum() == 3


def test_mixed_draws_both_kinds():
    c = EnclosingConfig(init="mixed", n_agents=20)
    s = initial_states(c, 0, range(40))
    far = (np.hypot(s[..., 0], s[..., 1]) > 2 * c.R).any(axis=1)
    assert 5 < far.sum() < 35  # square episodes put someone outside D0; in_range ones never
