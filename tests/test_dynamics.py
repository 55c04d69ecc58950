import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from enclosing_env.core.dynamics import saturate, saturate_to, unicycle_step, wrap_angle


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


# ---------------------------------------------------------------- the kernels against references
def _wrap_reference(a):
    """wrap_angle as numpy writes it (the formula; np.mod's bits)."""
    w = np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w >= np.pi, w - 2.0 * np.pi, w)


def _arc_reference(state, actions, dt):
    """The arc with np.sinc, elementwise numpy (the formula of unicycle_step's docstring)."""
    th, v, w = state[..., 2], actions[..., 0], actions[..., 1]
    h = 0.5 * dt * w
    chord = v * dt * np.sinc(h / np.pi)
    return np.stack([state[..., 0] + chord * np.cos(th + h), state[..., 1] + chord * np.sin(th + h),
                     _wrap_reference(th + w * dt)], axis=-1)


_angles = st.floats(-1e12, 1e12, allow_nan=False) | st.sampled_from(
    [0.0, -0.0, np.pi, -np.pi, 2 * np.pi, -2 * np.pi, np.nextafter(np.pi, 0), -1e-17, 1e-300, 5e15])


@given(st.lists(_angles, min_size=1, max_size=40))
def test_wrap_angle_is_numpys_formula_bit_for_bit(values):
    a = np.array(values)
    w = wrap_angle(a)
    assert w.dtype == np.float64 and w.shape == a.shape
    np.testing.assert_array_equal(w.view(np.int64), _wrap_reference(a).view(np.int64))
    assert np.all(w >= -np.pi) and np.all(w < np.pi)


def test_wrap_angle_shapes_and_types():
    assert wrap_angle(np.float64(3 * np.pi)).shape == ()
    assert wrap_angle(3 * np.pi) == -np.pi
    assert wrap_angle(np.zeros((2, 0, 3))).shape == (2, 0, 3)
    x = np.linspace(-20, 20, 60).reshape(3, 4, 5)[:, ::2]  # a strided view
    np.testing.assert_array_equal(wrap_angle(x), _wrap_reference(x))
    np.testing.assert_array_equal(wrap_angle([1, 7]), _wrap_reference([1.0, 7.0]))  # ints give floats


_finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(st.lists(st.tuples(_finite, _finite, _finite, _finite, _finite | st.just(0.0)), min_size=1, max_size=12),
       st.floats(0.0, 10.0) | st.just(0.0))
def test_arc_matches_the_sinc_reference(rows, dt):
    arr = np.array(rows)
    state, actions = arr[None, :, :3], arr[None, :, 3:]
    out = unicycle_step(state, actions, dt)
    ref = _arc_reference(state, actions, dt)
    # np.sinc(h/π) computes sin(π·(h/π))/(π·(h/π)): a few ulps from sin(h)/h
    scale = 1.0 + np.abs(arr[None, :, 3]) * dt
    assert np.all(np.abs(out[..., :2] - ref[..., :2]) <= 1e-13 * (np.abs(ref[..., :2]) + scale[..., None]))
    np.testing.assert_array_equal(out[..., 2], ref[..., 2])  # the heading: the same operations


@given(st.floats(-5, 5), st.floats(-20, 20), st.floats(-np.pi, np.pi), st.floats(1e-3, 2.0), st.integers(2, 7))
def test_arc_composes_exactly(v, w, th, dt, m):
    # exact ZOH: m steps of dt/m equal one step of dt (up to rounding)
    s = np.array([[[0.5, -1.0, th]]])
    a = np.array([[[v, w]]])
    one = unicycle_step(s, a, dt)
    many = s
    for _ in range(m):
        many = unicycle_step(many, a, dt / m)
    np.testing.assert_allclose(many[..., :2], one[..., :2], atol=1e-9 * (1 + abs(v) * dt))
    assert abs(wrap_angle(many[0, 0, 2] - one[0, 0, 2])) < 1e-9


def test_arc_broadcasts_like_the_step_uses_it():
    rng = np.random.default_rng(0)
    B, n, k = 4, 3, 5
    s = rng.normal(size=(B, n, 3))
    a = rng.normal(size=(B, n, 2))
    tau = rng.uniform(0, 0.1, (B, n))
    j = np.arange(1, k, dtype=np.float64)[:, None, None] * 0.02
    for t in (j, np.minimum(j, tau)):
        out = unicycle_step(np.broadcast_to(s, (k - 1, B, n, 3)), a[None], t)
        assert out.shape == (k - 1, B, n, 3)
        tb = np.broadcast_to(t, (k - 1, B, n))
        for ell in range(k - 1):
            np.testing.assert_array_equal(out[ell], _arc_reference(s, a, tb[ell]))
    np.testing.assert_array_equal(unicycle_step(s, a, tau), _arc_reference(s, a, tau))
    np.testing.assert_array_equal(unicycle_step(s[0, 0], a[0, 0], 0.1), _arc_reference(s[0, 0], a[0, 0], 0.1))
    s5 = rng.normal(size=(2, 2, 2, 2, 3))
    np.testing.assert_array_equal(unicycle_step(s5, a[:2, :2], 0.1), _arc_reference(s5, a[:2, :2], 0.1))
    with pytest.raises(ValueError):
        unicycle_step(s, rng.normal(size=(B + 1, n, 2)), 0.1)


def test_arc_edge_values():
    s = np.array([[[0.0, 0.0, 1.0]] * 4])
    a = np.array([[[1.0, 0.0], [0.0, 5.0], [-2.0, -0.0], [1e300, 1e300]]])
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(unicycle_step(s, a, 0.5), _arc_reference(s, a, 0.5))
    np.testing.assert_array_equal(unicycle_step(s[:, :3], a[:, :3], 0.0)[..., :2], 0.0)  # τ = 0: no motion


@given(st.lists(st.tuples(_finite, _finite), min_size=1, max_size=10), st.floats(0.0, 100.0), st.floats(0.0, 100.0))
def test_saturate_is_numpys_clip(rows, vm, wm):
    a = np.array(rows)[None]
    out, mask = saturate(a, vm, wm)
    bound = np.array([vm, wm])
    ref = np.minimum(np.maximum(a, -bound), bound)
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(mask, (ref != a).any(axis=-1))


def test_saturate_to_per_robot_bounds_and_nan():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 4, 2)) * 5
    a[0, 0, 0] = np.nan
    high = rng.uniform(0.5, 3, (3, 4, 2))
    out, mask = saturate_to(a, -high, high)
    ref = np.minimum(np.maximum(a, -high), high)
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(mask, (ref != a).any(axis=-1))
    out1, mask1 = saturate_to(a[0, 0], -high[0, 0], high[0, 0])  # one robot, (2,)
    assert out1.shape == (2,) and mask1.shape == () and bool(mask1)


def test_parallel_kernels_give_the_serial_bits():
    from enclosing_env.core import jit

    rng = np.random.default_rng(2)
    s, a = rng.normal(size=(64, 5, 3)), rng.normal(size=(64, 5, 2))
    serial = unicycle_step(s, a, 0.1), wrap_angle(s * 10), saturate(a, 0.5, 0.5)
    prev = jit.set_threads(None)
    try:
        par = unicycle_step(s, a, 0.1), wrap_angle(s * 10), saturate(a, 0.5, 0.5)
    finally:
        jit.set_threads(prev)
    np.testing.assert_array_equal(serial[0], par[0])
    np.testing.assert_array_equal(serial[1], par[1])
    np.testing.assert_array_equal(serial[2][0], par[2][0])
    np.testing.assert_array_equal(serial[2][1], par[2][1])
