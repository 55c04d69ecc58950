"""The world models' kernels against brute-force references (plain loops or numpy formulas)."""

import math

import numpy as np
import pytest

from enclosing_env.core.models.actuators import ActuatorNoise, delay_commands, draw_bounds, perturb
from enclosing_env.core.models.sensors import SensorNoise, add_noise, hold
from enclosing_env.core.models.target import (
    Evaders,
    TargetMotion,
    advance_target,
    escape_direction,
    init_target,
    physics_instants,
)
from enclosing_env.core.sensing import sense


def _wrap(a):
    w = math.fmod(a + math.pi, 2 * math.pi)
    w = w + 2 * math.pi if w < 0 else w
    w -= math.pi
    return w - 2 * math.pi if w >= math.pi else w


def _escape_reference(target, robots, present, radius):
    want, has = np.zeros(len(target)), np.zeros(len(target), bool)
    for b in range(len(target)):
        mx = my = 0.0
        any_near = False
        for j in range(robots.shape[1]):
            dx, dy = robots[b, j, 0] - target[b, 0], robots[b, j, 1] - target[b, 1]
            d = math.hypot(dx, dy)
            if present[b, j] and 0.0 < d <= radius:
                mx, my, any_near = mx + dx / d, my + dy / d, True
        want[b] = math.atan2(-my, -mx)
        has[b] = any_near and (mx != 0.0 or my != 0.0)
    return want, has


@pytest.mark.parametrize("n", [1, 2, 5, 1000])
def test_escape_direction_matches_the_reference(n):
    rng = np.random.default_rng(n)
    B = 9
    target = rng.normal(size=(B, 2))
    robots = target[:, None, :] + rng.normal(size=(B, n, 2)) * 3
    robots[0, 0] = target[0]  # a robot on the target does not count
    robots[1] = target[1] + np.array([1.0, 0.0]) * np.array([[1.0], [-1.0]] * n)[:n]  # balanced pairs
    present = rng.random((B, n)) < 0.8
    present[1] = True
    want, has = escape_direction(target, robots, present, 3.0)
    rw, rh = _escape_reference(target, robots, present, 3.0)
    np.testing.assert_array_equal(has, rh)
    np.testing.assert_allclose(want[has], rw[has], rtol=0, atol=1e-12)
    if n % 2 == 0:
        assert not has[1]


def _advance_reference(motion, tgt, h, k, dt, incr, robots, present, d0, t0):
    """advance_target in plain Python loops (the module docstring's equations)."""
    s = motion.speed
    B = tgt.pos.shape[0]
    times = [t0 + (j + 1) * h for j in range(k)]
    times[-1] = t0 + dt
    traj = np.zeros((k, B, 2))
    vel, phase = np.zeros((B, 2)), np.zeros(B)
    for b in range(B):
        if motion.kind == "constant":
            for j, t in enumerate(times):
                traj[j, b] = tgt.centre[b] + tgt.vel[b] * t
            vel[b], phase[b] = tgt.vel[b], tgt.phase[b]
        elif motion.kind == "circle":
            rate = (-s if motion.clockwise else s) / motion.radius
            for j, t in enumerate(times):
                beta = tgt.phase[b] + rate * t
                traj[j, b] = tgt.centre[b] + motion.radius * np.array([math.cos(beta), math.sin(beta)])
            tangent = beta + (-0.5 if motion.clockwise else 0.5) * math.pi
            vel[b], phase[b] = s * np.array([math.cos(tangent), math.sin(tangent)]), tgt.phase[b]
        else:
            x, y, phi = tgt.pos[b, 0], tgt.pos[b, 1], tgt.phase[b]
            for j in range(k):
                if motion.kind == "random_walk":
                    x, y = x + s * h * math.cos(phi), y + s * h * math.sin(phi)
                    if incr is not None:
                        phi += motion.heading_noise * math.sqrt(h) * incr[b, j]
                else:
                    want, has = _escape_reference(np.array([[x, y]]), robots[j, b:b + 1], present[j, b:b + 1], d0)
                    if has[0]:
                        lim = motion.turn_rate * h
                        phi += min(max(_wrap(want[0] - phi), -lim), lim)
                    x, y = x + s * h * math.cos(phi), y + s * h * math.sin(phi)
                traj[j, b] = x, y
            phi = _wrap(phi)
            vel[b], phase[b] = s * np.array([math.cos(phi), math.sin(phi)]), phi
    return traj, vel, phase


@pytest.mark.parametrize("motion", [TargetMotion(kind="constant", speed=0.5),
                                    TargetMotion(kind="circle", speed=0.5, radius=2.0),
                                    TargetMotion(kind="circle", speed=0.5, clockwise=True),
                                    TargetMotion(kind="random_walk", speed=0.5, heading_noise=2.0),
                                    TargetMotion(kind="random_walk", speed=0.5, heading_noise=0.0),
                                    TargetMotion(kind="evasive", speed=0.5, turn_rate=3.0)])
@pytest.mark.parametrize("k, n", [(1, 1), (4, 2), (3, 5), (2, 1000)])
def test_advance_target_matches_the_reference(motion, k, n):
    rng = np.random.default_rng(k * 7 + n)
    B, dt = 5, 0.1
    h = dt / k
    tgt = init_target(motion, (0.3, -0.4), rng.uniform(-np.pi, np.pi, B))
    for step in range(4):
        incr = rng.normal(size=(B, k)) if motion.needs_draws else None
        robots = tgt.pos[None, :, None, :] + rng.normal(size=(k, B, n, 2)) * 2.5
        present = rng.random((k, B, n)) < 0.9
        traj, new = advance_target(motion, tgt, physics_instants(h, k, step * dt, (step + 1) * dt), h, incr,
                                   Evaders(robots, present), 3.0)
        rt, rv, rp = _advance_reference(motion, tgt, h, k, dt, incr, robots, present, 3.0, step * dt)
        np.testing.assert_allclose(traj, rt, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(new.pos, traj[-1])
        np.testing.assert_allclose(new.vel, rv, rtol=0, atol=1e-12)
        np.testing.assert_allclose(new.phase, rp, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(new.centre, tgt.centre)
        tgt = new


def test_evasive_target_needs_robots():
    motion = TargetMotion(kind="evasive", speed=0.5)
    tgt = init_target(motion, (0.0, 0.0), np.zeros(2))
    with pytest.raises(ValueError, match="robots"):
        advance_target(motion, tgt, physics_instants(0.1, 1, 0.0, 0.1), 0.1)


def _noise_reference(noise, m, xi, R, r0, sr):
    """add_noise's formulas in numpy (the module docstring)."""
    def wrap(a):
        w = np.mod(a + np.pi, 2 * np.pi) - np.pi
        return np.where(w >= np.pi, w - 2 * np.pi, w)
    sd, sa, sp = noise.d, noise.alpha, noise.psi
    d = np.maximum(m.d + sd * xi[..., 0], 0.0)
    alpha = wrap(m.alpha + sa * xi[..., 1])
    in_d0 = d <= 2 * R
    in_rng = in_d0 & (d >= r0)
    has = m.sep.has_neighbour & in_rng
    out = dict(d=d, alpha=alpha, y_e=d - R, theta_e=wrap(-alpha - 0.5 * np.pi), in_d0=in_d0, in_range=in_rng,
               has=has, psi_minus=np.where(has, np.clip(m.sep.psi_minus + sp * xi[..., 2], 0, 2 * np.pi), 0.0),
               psi_plus=np.where(has, np.clip(m.sep.psi_plus + sp * xi[..., 3], 0, 2 * np.pi), 0.0),
               next=np.where(has, m.sep.next_idx, -1), prev=np.where(has, m.sep.prev_idx, -1),
               relay_dist=np.where(m.relay.flag, np.clip(m.relay.dist + sd * xi[..., 4], 0.0, sr), 0.0),
               relay_bearing=np.where(m.relay.flag, wrap(m.relay.bearing + sa * xi[..., 5]), 0.0))
    if m.nearest is not None:
        f = m.nearest.flag
        out["nn_dist"] = np.where(f, np.maximum(m.nearest.dist + sd * xi[..., 6], 0.0), 0.0)
        out["nn_bearing"] = np.where(f, wrap(m.nearest.bearing + sa * xi[..., 7]), 0.0)
    if m.neighbours is not None:
        nb = m.neighbours
        for c, name, x in ((8, "ahead_dist", nb.ahead_dist), (9, "ahead_bearing", nb.ahead_bearing),
                           (10, "behind_dist", nb.behind_dist), (11, "behind_bearing", nb.behind_bearing)):
            out[name] = np.where(has, np.maximum(x + sd * xi[..., c], 0.0) if c % 2 == 0 else wrap(x + sa * xi[..., c]),
                                 0.0)
    return out


@pytest.mark.parametrize("n, sr", [(1, np.inf), (2, 12.0), (5, 12.0), (1000, 30.0)])
@pytest.mark.parametrize("extras", [False, True])
def test_add_noise_matches_the_reference_bit_for_bit(n, sr, extras):
    rng = np.random.default_rng(n)
    B = 2 if n == 1000 else 7
    m = sense(rng.normal(size=(B, n, 3)) * (15.0 if n == 1000 else 5.0), 3.0, 0.25, (0.0, 0.0), sr,
              nearest=extras, neighbours=extras)
    xi = rng.normal(size=(B, n, 12)) * 2
    noise = SensorNoise(d=0.4, alpha=0.6, psi=0.5)
    got = add_noise(noise, m, xi, 3.0, 0.25, sr)
    ref = _noise_reference(noise, m, xi, 3.0, 0.25, sr)
    pairs = dict(d=got.d, alpha=got.alpha, y_e=got.y_e, theta_e=got.theta_e, in_d0=got.in_d0,
                 in_range=got.in_range, has=got.sep.has_neighbour, psi_minus=got.sep.psi_minus,
                 psi_plus=got.sep.psi_plus, next=got.sep.next_idx, prev=got.sep.prev_idx,
                 relay_dist=got.relay.dist, relay_bearing=got.relay.bearing)
    if extras:
        pairs.update(nn_dist=got.nearest.dist, nn_bearing=got.nearest.bearing, ahead_dist=got.neighbours.ahead_dist,
                     ahead_bearing=got.neighbours.ahead_bearing, behind_dist=got.neighbours.behind_dist,
                     behind_bearing=got.neighbours.behind_bearing)
    else:
        assert got.nearest is None and got.neighbours is None
    for k, v in pairs.items():
        assert v.dtype == ref[k].dtype, k
        np.testing.assert_array_equal(v, ref[k], err_msg=k)
    np.testing.assert_array_equal(got.phi, m.phi)
    assert got.relay.flag is m.relay.flag
    assert add_noise(SensorNoise(dropout=0.5), m, xi, 3.0, 0.25, sr) is m


def test_hold_perturb_delay_bounds_match_numpy():
    rng = np.random.default_rng(0)
    fresh = rng.random((4, 3)) < 0.5
    for dtype in (np.float32, np.float64):
        new, last = rng.normal(size=(4, 3, 6)).astype(dtype), rng.normal(size=(4, 3, 6)).astype(dtype)
        out = hold(fresh, new, last)
        assert out.dtype == dtype
        np.testing.assert_array_equal(out, np.where(fresh[..., None], new, last))
    model = ActuatorNoise(v=0.3, omega=0.2)
    a, xi = rng.normal(size=(4, 3, 2)), rng.normal(size=(4, 3, 2))
    np.testing.assert_array_equal(perturb(model, a, xi), a * (1.0 + np.array([0.3, 0.2]) * xi))
    np.testing.assert_array_equal(perturb(model, a[0, 0], xi[0, 0]), a[0, 0] * (1.0 + np.array([0.3, 0.2]) * xi[0, 0]))
    queue = rng.normal(size=(4, 2, 3, 2))
    applied, q = delay_commands(queue, a)
    np.testing.assert_array_equal(applied, queue[:, 0])
    np.testing.assert_array_equal(q, np.concatenate([queue[:, 1:], a[:, None]], axis=1))
    u = rng.random((3, 2))
    het = ActuatorNoise(v_max_range=(0.5, 1.0))
    np.testing.assert_array_equal(draw_bounds(het, 1.5, 3.0, u), np.stack([0.5 + 0.5 * u[:, 0], np.full(3, 3.0)], -1))
