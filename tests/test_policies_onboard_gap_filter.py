"""The gap filter (``policies.onboard.gap_filter``): ψ± predicted from the robot's own rate and
corrected with gains from their measured noise."""

import numpy as np
import pytest
from onboard_checks import MODELS, Recorder, roll

from enclosing_env.core.observation import layout_for
from enclosing_env.policies.onboard import Estimator

pytestmark = pytest.mark.filterwarnings("ignore::enclosing_env.policies.hybrid.GainBoundWarning")


def test_the_gap_noise_is_measured_and_the_gaps_are_smoothed_accordingly():
    pytest.importorskip("stable_baselines3")
    from enclosing_env.training.sb3 import SB3Policy

    # the committed learned law (continuous feedback; the hybrid law's switching keeps its robots
    # re-ordering for longer than this episode)
    ppo = SB3Policy.load(MODELS / "ppo_world")
    noisy = ppo.train_config.replace(init="in_range", max_time=45.0, sensor_noise={"psi": 0.1})
    rec = Recorder(noisy)
    rec.inner = ppo
    est = Estimator(rec, noisy)
    _, truth, raw = roll(noisy, est, 400, B=8)
    on = est.gaps.psi_count >= 50
    assert on.mean() > 0.3  # robots whose neighbours kept their order for 5 s
    np.testing.assert_allclose(np.sqrt(np.median(est.gaps.psi_var[on])), 0.1, rtol=0.3)  # σ̂ from second differences
    lay = layout_for(noisy)
    seen = [s_.reshape(r.shape) for s_, r in zip(rec.seen, raw)]
    rows = on.reshape(raw[0].shape[:-1])  # robots whose gaps were tracked through the last 5 s
    err_f = np.concatenate([(seen[k][..., lay["psi_minus"]] - truth[k].sep.psi_minus)[rows] for k in range(350, 400)])
    err_r = np.concatenate([(raw[k][..., lay["psi_minus"]] - truth[k].sep.psi_minus)[rows] for k in range(350, 400)])
    assert err_f.std() < 0.5 * err_r.std()
    # exact gaps: the measured noise stays near zero once formed, so the gain stays at its largest
    exact = noisy.replace(sensor_noise={})
    rec_i = Recorder(exact)
    rec_i.inner = ppo
    ideal = Estimator(rec_i, exact)
    roll(exact, ideal, 200, B=8)
    assert np.sqrt(np.median(ideal.gaps.psi_var)) < 0.01
