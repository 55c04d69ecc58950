"""The reward kernel against a brute-force reference: the formulas of core/reward.py's docstring,
one robot at a time in plain Python."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enclosing_env.core.config import EnclosingConfig, RewardWeights
from enclosing_env.core.reward import (
    FINE,
    PROX_FAR,
    PROX_SPAN,
    REWARD_COMPONENTS,
    effective_psi_minus,
    reward_components,
    total_reward,
)
from enclosing_env.core.sensing import sense


def _clip(x, lo, hi):
    return min(max(x, lo), hi)


def _reference(m, d_prev, v, config, alive=None):
    """Each component of each robot, from the docstring's formulas."""
    B, n = m.d.shape
    R, two_pi = config.R, 2.0 * math.pi
    out = {k: np.zeros((B, n)) for k in REWARD_COMPONENTS}
    for b in range(B):
        team = n if alive is None or alive.all() else int(alive[b].sum())
        for i in range(n):
            if alive is not None and not alive.all() and not alive[b, i]:
                continue  # failed robots get 0
            y, th, inr = m.y_e[b, i], m.theta_e[b, i], m.in_range[b, i]
            has, pm, pp = m.sep.has_neighbour[b, i], m.sep.psi_minus[b, i], m.sep.psi_plus[b, i]
            eff = pm if has else two_pi
            outside = -1.0 if team > 1 else 0.0
            if alive is None or alive.all():
                spacing = 0.0 if n == 1 else (-min(abs(eff - two_pi / n) / math.pi, 1.0) if inr else -1.0)
            else:
                spacing = -min(abs(eff - two_pi / team) / math.pi, 1.0) if inr else outside
            dpsi = abs(pm - pp)
            was_out = d_prev[b, i] > 2.0 * R
            c = out
            c["orbit"][b, i] = -min(abs(y) / R, 1.0)
            c["heading"][b, i] = -abs(th) / math.pi
            c["spacing"][b, i] = spacing
            c["progress"][b, i] = (_clip((d_prev[b, i] - m.d[b, i]) / (config.v_max * config.dt), -1.0, 1.0)
                                   if was_out else 0.0)
            c["local_spacing"][b, i] = -min(dpsi / math.pi, 1.0) if has else (0.0 if inr else outside)
            c["fine_orbit"][b, i] = -min(abs(y) / FINE, 1.0)
            c["fine_heading"][b, i] = -min(abs(th) / FINE, 1.0)
            c["fine_spacing"][b, i] = -min(dpsi / FINE, 1.0) if has else (0.0 if inr else outside)
            c["speed"][b, i] = -_clip(1.0 - v[b, i] / config.reward_weights.speed_ref, 0.0, 1.0)
            c["exit"][b, i] = 0.0 if (was_out or m.in_d0[b, i]) else -1.0
            nn = m.nearest
            c["proximity"][b, i] = (-_clip((PROX_FAR - nn.dist[b, i]) / PROX_SPAN, 0.0, 1.0)
                                    if nn is not None and nn.flag[b, i] else 0.0)
            c["z0"][b, i] = -1.0 if m.d[b, i] < config.r0 else 0.0
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2, 5, 12]), st.integers(1, 4), st.booleans(),
       st.sampled_from([None, "some", "row"]), st.sampled_from([np.inf, 12.0]))
def test_components_match_the_reference(seed, n, B, nearest, failed, sr):
    rng = np.random.default_rng(seed)
    cfg = EnclosingConfig(n_agents=n, sensing_radius=sr)
    state = rng.normal(size=(B, n, 3)) * rng.choice([0.5, 3.0, 10.0])
    m = sense(state, cfg.R, cfg.r0, (0.0, 0.0), sr, nearest=nearest)
    d_prev = np.where(rng.random((B, n)) < 0.3, 100.0, m.d + rng.normal(size=(B, n)) * 0.05)
    v = rng.normal(size=(B, n))
    alive = None
    if failed is not None:
        alive = rng.random((B, n)) < 0.6
        if failed == "row":
            alive[0] = False
    got = reward_components(m, d_prev, v, cfg, alive=alive)
    ref = _reference(m, d_prev, v, cfg, alive)
    assert tuple(got) == REWARD_COMPONENTS
    for k in REWARD_COMPONENTS:
        assert got[k].shape == (B, n)
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-15, atol=0, err_msg=k)
        assert np.all(got[k] >= -1.0) and np.all(got[k] <= 1.0)
    for w in (RewardWeights(), RewardWeights.rl()):
        want = sum(getattr(w, k) * ref[k] for k in REWARD_COMPONENTS)
        np.testing.assert_allclose(total_reward(got, w), want, rtol=1e-12, atol=1e-15)
        # any dict of the arrays gives the same bits as the one-pass sum over the stack
        np.testing.assert_array_equal(total_reward(dict(got), w), total_reward(got, w))


def test_total_reward_of_edited_or_partial_dicts():
    cfg = EnclosingConfig(n_agents=3)
    m = sense(np.array([[[3.0, 0.0, 0.0], [0.0, 3.0, 1.0], [-2.0, -1.0, 2.0]]]), cfg.R, cfg.r0, (0.0, 0.0))
    comps = reward_components(m, m.d, np.ones((1, 3)), cfg)
    comps["orbit"] = np.full((1, 3), -0.5)  # an edited entry is summed, not the stale stack
    w = RewardWeights()
    want = -0.5 + w.heading * comps["heading"] + comps["spacing"] + comps["progress"]
    np.testing.assert_allclose(total_reward(comps, w), want)
    only = {"orbit": np.array([[-0.0, -1.0]]), "heading": np.array([[0.5, 0.25]])}
    zero = RewardWeights(orbit=0.0, heading=0.0, spacing=0.0, progress=0.0)
    np.testing.assert_array_equal(total_reward(only, zero), np.zeros((1, 2)))
    sum_ = total_reward(only, RewardWeights(heading=0.0, spacing=0.0, progress=0.0))
    assert not np.signbit(sum_[0, 0])  # −0.0 + 0.0: the first term turns into +0.0
    np.testing.assert_array_equal(total_reward({"orbit": np.array([-0.25, -1.0])},
                                               RewardWeights(heading=0.0, spacing=0.0, progress=0.0)),
                                  [-0.25, -1.0])


def test_effective_psi_minus_and_pickling():
    import pickle

    cfg = EnclosingConfig(n_agents=4)
    rng = np.random.default_rng(3)
    m = sense(rng.normal(size=(5, 4, 3)) * 4, cfg.R, cfg.r0, (0.0, 0.0))
    np.testing.assert_array_equal(effective_psi_minus(m), np.where(m.sep.has_neighbour, m.sep.psi_minus, 2 * np.pi))
    comps = reward_components(m, m.d, np.ones((5, 4)), cfg)
    back = pickle.loads(pickle.dumps(comps))
    assert type(back) is dict and back.keys() == comps.keys()


@pytest.mark.parametrize("threads", [None])
def test_parallel_reward_is_the_serial_one(threads):
    from enclosing_env.core import jit

    cfg = EnclosingConfig(n_agents=5)
    rng = np.random.default_rng(4)
    m = sense(rng.normal(size=(64, 5, 3)) * 4, cfg.R, cfg.r0, (0.0, 0.0), nearest=True)
    alive = rng.random((64, 5)) < 0.8
    a = reward_components(m, m.d + 0.01, np.ones((64, 5)), cfg, alive)
    prev = jit.set_threads(threads)
    try:
        b = reward_components(m, m.d + 0.01, np.ones((64, 5)), cfg, alive)
    finally:
        jit.set_threads(prev)
    for k in REWARD_COMPONENTS:
        np.testing.assert_array_equal(a[k], b[k])


def test_inline_functions_give_the_batch_results():
    """The per-robot functions a fused step calls: the same bits as the batch functions."""
    from enclosing_env.core.reward import RewardInputs, _robot_reward, _total, _weight_vector, reward_params

    cfg = EnclosingConfig(n_agents=4)
    rng = np.random.default_rng(5)
    m = sense(rng.normal(size=(3, 4, 3)) * 4, cfg.R, cfg.r0, (0.0, 0.0), nearest=True)
    d_prev, v = m.d + rng.normal(size=(3, 4)) * 0.1, rng.normal(size=(3, 4))
    comps = reward_components(m, d_prev, v, cfg)
    for w in (RewardWeights(), RewardWeights.rl()):
        tot = total_reward(comps, w)
        for b in range(3):
            for i in range(4):
                x = RewardInputs(m.y_e[b, i], m.theta_e[b, i], m.in_range[b, i], m.sep.has_neighbour[b, i],
                                 m.sep.psi_minus[b, i], m.sep.psi_plus[b, i], m.in_d0[b, i], m.d[b, i],
                                 d_prev[b, i], v[b, i], m.nearest.flag[b, i], m.nearest.dist[b, i])
                r = _robot_reward(x, 4.0, True, reward_params(cfg))
                assert len(r) == len(REWARD_COMPONENTS)
                np.testing.assert_array_equal(np.array(r), comps.stack[:, b, i])
                assert _total(r, _weight_vector(w)) == tot[b, i]
