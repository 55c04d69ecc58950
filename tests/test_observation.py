import numpy as np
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
