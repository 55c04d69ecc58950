"""The fused kernel's physics trace with its shortcuts (flags from squared distances, the pair
broad phase of ``core.step._sub_instant_minima``) gives the dense trace's figures, bit for bit:
on random states built to sit near the thresholds and near each other, over several control
periods and team sizes (the kernel covers the ideal world; tests/test_step_fused.py checks it
against the staged step under every world model)."""

from __future__ import annotations

import numpy as np
import pytest

from enclosing_env.core import step as core_step
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.metrics import min_pairwise_distance
from enclosing_env.core.sensing import range_flags


def _states(rng: np.random.Generator, B: int, n: int, R: float, r0: float) -> np.ndarray:
    """Robots at all scales: spread out, clustered (pairs nearly touching) and on the D0 and
    Z0 boundaries (radius 2R and r0 to within an ulp or so, where a square and hypot disagree)."""
    r = rng.uniform(0.0, 6.0 * R, (B, n))
    kind = rng.integers(0, 4, (B, n))
    r = np.where(kind == 1, 2.0 * R * (1.0 + rng.uniform(-3e-16, 3e-16, (B, n))), r)
    r = np.where(kind == 2, r0 * (1.0 + rng.uniform(-3e-16, 3e-16, (B, n))), r)
    a = rng.uniform(-np.pi, np.pi, (B, n))
    q = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi, (B, n))], axis=-1)
    cluster = rng.random(B) < 0.5  # half the environments: everyone within a metre of robot 0
    q[cluster, :, :2] = q[cluster, :1, :2] + rng.uniform(-1.0, 1.0, (int(cluster.sum()), n, 2))
    return q


@pytest.mark.parametrize("n", [2, 5, 12, 40])
@pytest.mark.parametrize("dt", [0.02, 0.05, 0.1])
def test_the_trace_equals_the_dense_trace(n: int, dt: float) -> None:
    config = EnclosingConfig(n_agents=n, dt=dt)
    P = core_step.make_plan(config)
    assert P.fused and P.k == round(dt / config.physics_step)
    rng = np.random.default_rng(n * 100 + int(dt * 100))
    B = 64
    q = _states(rng, B, n, config.R, config.r0)
    a = rng.uniform(-1.2, 1.2, (B, n, 2)) * [config.v_max, config.omega_max]
    a[: B // 4, :, 0] = 0.0  # robots at rest: a travel of zero
    out = core_step.run_fused(P, core_step.FusedInputs(q, a, P.bound3, np.zeros((B, n))))
    k = P.k
    pos = out.trace_pos
    dense_md = min_pairwise_distance(pos.reshape(k * B, n, 2)).reshape(k, B)
    assert out.trace_md.tobytes() == dense_md.tobytes()
    diff = pos - np.asarray(config.target)
    in_d0, in_rng = range_flags(np.hypot(diff[..., 0], diff[..., 1]), config.R, config.r0)
    np.testing.assert_array_equal(out.trace_in_d0, in_d0)
    np.testing.assert_array_equal(out.trace_in_z0, in_d0 & ~in_rng)
    assert out.team_f[3].tobytes() == dense_md.min(axis=0).tobytes()
