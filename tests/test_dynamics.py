import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from enclosing_env.core.dynamics import saturate, unicycle_step, wrap_angle


def _step(state, action, dt):
    return unicycle_step(np.array(state, float)[None, None], np.array(action, float)[None, None], dt)[0, 0]


def test_straight_line():
    out = _step([1.0, 2.0, np.pi / 3], [2.0, 0.0], 0.5)
    np.testing.assert_allclose(out, [1.0 + np.cos(np.pi / 3), 2.0 + np.sin(np.pi / 3), np.pi / 3], atol=1e-15)


def test_reverse_motion():
    out = _step([0.0, 0.0, 0.0], [-3.0, 0.0], 1.0)
    np.testing.assert_allclose(out, [-3.0, 0.0, 0.0], atol=1e-15)


def test_arc_matches_closed_form():
    # v = 1, ω = 1 from the origin heading +x: a circle of radius 1 centred at (0, 1).
    v, w, dt = 1.0, 1.0, 0.3
    out = _step([0.0, 0.0, 0.0], [v, w], dt)
    np.testing.assert_allclose(out, [np.sin(dt), 1 - np.cos(dt), dt], atol=1e-15)


def test_full_circle_returns_to_start():
    state = np.array([[[1.0, -2.0, 0.4]]])
    a = np.array([[[2.0, 0.5]]])
    steps = 400
    dt = 2 * np.pi / 0.5 / steps
    s = state.copy()
    for _ in range(steps):
        s = unicycle_step(s, a, dt)
    np.testing.assert_allclose(s[0, 0, :2], state[0, 0, :2], atol=1e-9)
    assert abs(wrap_angle(s[0, 0, 2] - 0.4)) < 1e-9


def test_exact_for_zoh_independent_of_substeps():
    # Exact integration: one step of 2·dt equals two steps of dt under constant inputs.
    s0 = np.array([[[0.3, 0.1, -2.0]]])
    a = np.array([[[-1.5, 3.0]]])
    np.testing.assert_allclose(unicycle_step(unicycle_step(s0, a, 0.1), a, 0.1), unicycle_step(s0, a, 0.2), atol=1e-14)


@given(st.floats(-1e6, 1e6))
def test_wrap_angle_half_open(a):
    w = wrap_angle(np.array([a, -np.pi, np.pi, -1e-17, 3 * np.pi]))
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    assert w[1] == -np.pi and w[2] == -np.pi


def test_saturate_clips_and_flags():
    a = np.array([[[13.0, 0.0], [-1.0, -60.0], [5.0, 5.0]]])
    out, mask = saturate(a, 12.0, 50.0)
    np.testing.assert_array_equal(out, [[[12.0, 0.0], [-1.0, -50.0], [5.0, 5.0]]])
    np.testing.assert_array_equal(mask, [[True, True, False]])
