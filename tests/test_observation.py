import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import enclosing_env
from enclosing_env.core.observation import OBS_FIELDS, build_observation, layout
from enclosing_env.core.sensing import sense


def test_layout_names():
    lay = layout("raw")
    assert lay.fields == OBS_FIELDS and lay.dim == 10
    assert lay["psi_minus"] == 5 and lay["relay_bearing"] == 9
    sc = layout("sincos")
    assert sc.fields[:10] == OBS_FIELDS and sc["cos_alpha_target"] == 11


@given(arrays(np.float64, (2, 5, 3), elements=st.floats(-40, 40)),
       st.sampled_from(["raw", "sincos", "rl", "rl_nn"]), st.sampled_from([np.inf, 12.0, 30.0]))
def test_random_states_give_observations_inside_the_space(state, obs_mode, sr):
    env = enclosing_env.parallel_env(obs_mode=obs_mode, sensing_radius=sr)
    space = env.observation_space("robot_0")
    m = sense(state, 3.0, 0.25, (0.0, 0.0), sr, nearest=obs_mode == "rl_nn")
    obs = build_observation(m, obs_mode, 3.0)
    assert obs.dtype == np.float32
    for o in obs.reshape(-1, obs.shape[-1]):
        assert space.contains(o), o


def test_unsensed_entries_are_zero_with_flag_zero():
    state = np.array([[[3.0, 0.0, 0.0], [50.0, 0.0, 0.0]]])
    m = sense(state, 3.0, 0.25, (0.0, 0.0), 12.0)
    obs = build_observation(m)[0]
    lay = layout()
    assert obs[1, lay["target_sensed"]] == 0 and obs[1, lay["d_target"]] == 0 and obs[1, lay["alpha_target"]] == 0
    assert obs[1, lay["relay_flag"]] == 0 and obs[1, lay["relay_distance"]] == 0
    assert obs[0, lay["has_neighbour"]] == 0


def test_nearest_robot_features():
    # robot 0 at the origin heading +x; robot 1 at (0, 0.5): nearest, distance 0.5, bearing +π/2
    state = np.array([[[3.0, 0.0, 0.0], [3.0, 0.5, 0.0], [-3.0, 0.0, 0.0]]])
    m = sense(state, 3.0, 0.25, (0.0, 0.0), nearest=True)
    np.testing.assert_allclose(m.nearest.dist[0], [0.5, 0.5, 6.0])
    np.testing.assert_allclose(m.nearest.bearing[0, 0], np.pi / 2)
    lay = layout("rl_nn")
    obs = build_observation(m, "rl_nn", 3.0)[0]
    assert obs[0, lay["nn_distance_fine"]] == np.float32(0.5) and obs[2, lay["nn_distance_fine"]] == 1.0
    assert obs[0, lay["nn_sin_bearing"]] == np.float32(1.0)
    lone = sense(state[:, :1], 3.0, 0.25, (0.0, 0.0), nearest=True)
    assert not lone.nearest.flag.any()


# ---------------------------------------------------------------- the kernel against a reference
def _obs_reference(m, obs_mode, R):
    """Each robot's observation from the module docstring, in numpy float64, rounded to float32
    once per field (the learner features from the float32 raw readings)."""
    from enclosing_env.core.observation import FINE_SCALE, NN_SCALE

    f32 = np.float32
    s, rl = m.target_sensed, m.relay
    raw = [m.in_range, s, np.where(s, m.d, 0.0), np.where(s, m.alpha, 0.0), m.sep.has_neighbour,
           m.sep.psi_minus, m.sep.psi_plus, rl.flag, rl.dist, rl.bearing]
    cols = [np.asarray(c, dtype=np.float64).astype(f32) for c in raw]
    if obs_mode == "sincos":
        cols += [np.where(s, np.sin(m.alpha), 0.0), np.where(s, np.cos(m.alpha), 0.0),
                 np.where(rl.flag, np.sin(rl.bearing), 0.0), np.where(rl.flag, np.cos(rl.bearing), 0.0)]
    if obs_mode in ("rl", "rl_nn"):
        d, al, pm, pp, rb = (cols[k].astype(np.float64) for k in (2, 3, 5, 6, 9))
        y = np.where(s, d - R, 0.0)
        th = np.where(s, np.mod(-al - 0.5 * np.pi + np.pi, 2 * np.pi) - np.pi, 0.0)
        th = np.where(th >= np.pi, th - 2 * np.pi, th)
        dpsi = np.where(m.sep.has_neighbour, pm - pp, 0.0)
        cols += [np.clip(y / R, -1, 1), np.clip(y / FINE_SCALE, -1, 1), np.where(s, np.sin(th), 0.0),
                 np.where(s, np.cos(th), 0.0), np.clip(th / FINE_SCALE, -1, 1), dpsi / (2 * np.pi),
                 np.clip(dpsi / FINE_SCALE, -1, 1), np.where(s, np.log1p(np.maximum(y, 0.0) / R), 0.0),
                 np.where(s, np.sin(al), 0.0), np.where(s, np.cos(al), 0.0),
                 np.where(rl.flag, np.sin(rb), 0.0), np.where(rl.flag, np.cos(rb), 0.0),
                 (s & (d <= 2 * R)).astype(float), np.where(s, np.clip((2 * R - d) / FINE_SCALE, -1, 1), -1.0)]
    if obs_mode == "rl_nn":
        nn = m.nearest
        cols += [np.where(nn.flag, np.minimum(nn.dist / NN_SCALE, 1.0), 1.0),
                 np.where(nn.flag, np.sin(nn.bearing), 0.0), np.where(nn.flag, np.cos(nn.bearing), 0.0)]
    obs = np.stack([np.asarray(c).astype(f32) for c in cols], axis=-1)
    obs[..., 5:7] = np.minimum(obs[..., 5:7], f32(2 * np.pi))
    return obs


@pytest.mark.parametrize("obs_mode", ["raw", "sincos", "rl", "rl_nn"])
@pytest.mark.parametrize("n, sr", [(1, np.inf), (2, 12.0), (5, 12.0), (5, np.inf), (1000, 30.0)])
def test_observation_matches_the_reference(obs_mode, n, sr):
    from enclosing_env.core.models.sensors import SensorNoise, add_noise

    rng = np.random.default_rng(n)
    B = 2 if n == 1000 else 6
    state = rng.normal(size=(B, n, 3)) * (20.0 if n == 1000 else 6.0)
    state[0, 0, :2] = 0.0  # a robot on the target
    m = sense(state, 3.0, 0.25, (0.0, 0.0), sr, nearest=obs_mode == "rl_nn")
    for mm in (m, add_noise(SensorNoise(d=0.2, alpha=0.3, psi=0.3), m, rng.normal(size=(B, n, 12)), 3.0, 0.25, sr)):
        obs = build_observation(mm, obs_mode, 3.0, pad=2)
        ref = _obs_reference(mm, obs_mode, 3.0)
        assert obs.shape == (B, n, ref.shape[-1] + 2) and obs.dtype == np.float32 and obs.flags.c_contiguous
        assert not obs[..., -2:].any()
        got = obs[..., :-2]
        exact = np.ones(ref.shape[-1], bool)
        if obs_mode in ("rl", "rl_nn"):  # log1p: numpy's and libm's may differ in the last float64 bit
            exact[layout(obs_mode)["far_field"]] = False
            np.testing.assert_array_max_ulp(got[..., ~exact], ref[..., ~exact], maxulp=1)
        np.testing.assert_array_equal(got[..., exact], ref[..., exact])


def test_rl_features_of_a_raw_observation():
    from enclosing_env.core.observation import RL_FIELDS, rl_features

    rng = np.random.default_rng(7)
    m = sense(rng.normal(size=(3, 4, 3)) * 5, 3.0, 0.25, (0.0, 0.0), 12.0)
    full = build_observation(m, "rl", 3.0)
    raw = build_observation(m, "raw", 3.0)
    np.testing.assert_array_equal(rl_features(raw, 3.0), full[..., 10:])
    out = np.zeros((3, 4, 30), np.float32)
    rl_features(raw, 3.0, out=out[..., 5:5 + len(RL_FIELDS)])
    np.testing.assert_array_equal(out[..., 5:19], full[..., 10:])
    np.testing.assert_array_equal(rl_features(raw[0, 0], 3.0), full[0, 0, 10:])  # one robot


def test_observation_modes_errors():
    m = sense(np.zeros((1, 2, 3)) + [[[3.0, 0.0, 0.0]], ], 3.0, 0.25, (0.0, 0.0))
    with pytest.raises(ValueError, match="nearest"):
        build_observation(m, "rl_nn", 3.0)
    with pytest.raises(KeyError):
        build_observation(m, "bogus", 3.0)
