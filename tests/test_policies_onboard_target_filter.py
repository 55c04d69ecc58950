"""The target filter (``policies.onboard.target_filter``): a Kalman filter of the target in the
odometry frame, with measured reading noise and detected actuation noise."""

import numpy as np
import pytest
from onboard_checks import CFG, Recorder, roll

from enclosing_env.core.observation import layout_for
from enclosing_env.policies.onboard import Estimator
from enclosing_env.policies.onboard._stats import dominant, random_walk, walk_gain

pytestmark = pytest.mark.filterwarnings("ignore::enclosing_env.policies.hybrid.GainBoundWarning")


def test_noisy_range_and_bearing_are_filtered():
    cfg = CFG.replace(sensor_noise={"d": 0.05, "alpha": 0.05, "psi": 0.0})
    rec = Recorder(cfg)
    est = Estimator(rec, cfg, sigma_d=0.05, sigma_alpha=0.05, accel=1e-4, psi_gain=1.0, psi_noise_ref=0.0,
                    radial_time=0.0)  # the filter's estimate alone
    _, truth, raw = roll(cfg, est, 250, B=8)
    lay = layout_for(cfg)
    seen = [s_.reshape(r.shape) for s_, r in zip(rec.seen, raw)]
    err_f = np.concatenate([(seen[k][..., lay["d_target"]] - truth[k].d).ravel() for k in range(150, 250)])
    err_r = np.concatenate([(raw[k][..., lay["d_target"]] - truth[k].d).ravel() for k in range(150, 250)])
    assert 0.04 < err_r.std() < 0.06
    assert err_f.std() < 0.4 * err_r.std()
    a_f = np.concatenate([np.angle(np.exp(1j * (seen[k][..., lay["alpha_target"]] - truth[k].alpha))).ravel()
                          for k in range(150, 250)])
    assert a_f.std() < 0.4 * 0.05


def test_a_constant_target_velocity_is_estimated():
    cfg = CFG.replace(target_motion={"kind": "constant", "speed": 0.3})
    est = Estimator(Recorder(cfg), cfg)
    roll(cfg, est, 200)
    speed = np.hypot(*est.target_velocity().T)  # in each robot's odometry frame: the speed is frame-free
    np.testing.assert_allclose(speed, 0.3, atol=0.01)


def test_the_readings_noise_is_measured_from_second_differences():
    noisy = CFG.replace(sensor_noise={"d": 0.03, "alpha": 0.02, "psi": 0.0})
    est = Estimator(Recorder(noisy), noisy)
    roll(noisy, est, 300, B=8)
    np.testing.assert_allclose(np.sqrt(np.median(est.target.meas_var, axis=0)), [0.03, 0.02], rtol=0.25)
    exact = Estimator(Recorder(CFG), CFG)
    roll(CFG, exact, 300, B=8)
    # exact readings: the prior (sigma_d, sigma_alpha = 0.1) has decayed to almost nothing
    assert np.sqrt(np.median(exact.target.meas_var, axis=0)).max() < 0.01


@pytest.mark.parametrize("world, detected", [({"actuator_noise": {"v": 0.1, "omega": 0.1}}, True),
                                             ({}, False),
                                             ({"sensor_noise": {"d": 0.03, "alpha": 0.03, "psi": 0.03}}, False)])
def test_actuation_noise_is_detected_only_where_there_is_some(world, detected):
    cfg = CFG.replace(**world)
    est = Estimator(Recorder(cfg), cfg)
    roll(cfg, est, 300, B=8)
    if detected:
        assert est.target.odo_on.mean() > 0.5
    else:
        assert not est.target.odo_on.any()


def test_a_random_walk_is_told_from_white_noise_by_the_steps_lag_one_product():
    g = np.random.default_rng(0)
    q, r, T = 0.5, 2.0, 200_000

    def stats(z):
        e = np.diff(z)
        e = e - e.mean()
        return np.array([np.mean(e ** 2), np.mean(e[1:] * e[:-1])])

    white = stats(np.sqrt(r) * g.standard_normal(T))            # C0 = 2r, C1 = −r
    walk = stats(np.cumsum(np.sqrt(q) * g.standard_normal(T)))  # C0 = q, C1 = 0
    both = stats(np.cumsum(np.sqrt(q) * g.standard_normal(T)) + np.sqrt(r) * g.standard_normal(T))
    np.testing.assert_allclose(white, [2 * r, -r], rtol=0.02)
    np.testing.assert_allclose(walk, [q, 0.0], atol=0.02)
    assert random_walk(white, 0.0) < 0.05 * r
    np.testing.assert_allclose(random_walk(walk, 0.0), q, rtol=0.03)
    np.testing.assert_allclose(random_walk(both, 0.0), q, rtol=0.1)
    # the margin removes margin × the white variance: nothing is left of white noise's scatter
    assert random_walk(np.array([2 * r * 1.1, -r]), 0.6) == 0.0
    np.testing.assert_allclose(random_walk(np.array([4.0 + 2 * 0.5, -0.5]), 0.6), 4.0 - 0.6 * 0.5)


def test_the_walk_gain_is_the_steady_state_kalman_gain():
    q, r = np.array([0.0, 1e-4, 1.0, 100.0, 1.0]), np.array([1.0, 1.0, 1.0, 1.0, 0.0])
    rho = q / np.maximum(r, 1e-300)
    expected = np.where(r > 0, (np.sqrt(rho ** 2 + 4 * rho) - rho) / 2, 1.0)
    np.testing.assert_allclose(walk_gain(q, r), expected, rtol=1e-9)
    # it is the fixed point of P⁻ = P⁺ + q, K = P⁻/(P⁻ + r), P⁺ = (1 − K)P⁻
    P = 1.0
    for _ in range(2000):
        K = (P + 1.0) / (P + 1.0 + 1.0)
        P = (1 - K) * (P + 1.0)
    np.testing.assert_allclose(walk_gain(np.array(1.0), np.array(1.0)), K, rtol=1e-9)


def test_drift_of_the_dead_reckoning_is_detected_within_seconds_and_not_under_sensor_noise():
    act = CFG.replace(actuator_noise={"v": 0.1, "omega": 0.1})
    est = Estimator(Recorder(act), act, odo_nis=1e9, radial_time=0.0)  # the drift test alone, not the NIS's
    roll(act, est, 150, B=8)
    assert est.target.odo_on.mean() > 0.95  # 5 s of readings, then a walk far above the white part
    walk, white = est.target.drift()
    assert np.median(white) < 1e-3 * np.median(est.target.meas_var)  # exact readings: no white noise
    noisy = CFG.replace(sensor_noise={"d": 0.03, "alpha": 0.02, "psi": 0.03})
    quiet = Estimator(Recorder(noisy), noisy, odo_nis=1e9)
    roll(noisy, quiet, 300, B=8)
    assert not quiet.target.odo_on.any()
    # the running means measure the readings' σ without the prior that meas_var forgets slowly
    np.testing.assert_allclose(np.sqrt(np.median(quiet.target.drift()[1], axis=0)), [0.03, 0.02], rtol=0.25)
    # the gaps: a walk dominates under actuation noise, never under sensor noise
    for e, most in ((est, True), (quiet, False)):
        gw = random_walk(e.gaps.psi_walk, e.params.drift_margin)
        share = dominant(gw, np.maximum(e.gaps.psi_var - gw / 3, 0), e.params.drift_ratio, e.params.sigma_min).mean()
        assert share > 0.5 if most else share == 0.0


def test_a_manoeuvring_target_raises_the_allowed_acceleration():
    walk = CFG.replace(target_motion={"kind": "random_walk", "speed": 0.3, "heading_noise": 1.0})
    est = Estimator(Recorder(walk), walk, sigma_d=0.01, sigma_alpha=0.01)
    roll(walk, est, 200)
    still = Estimator(Recorder(CFG), CFG, sigma_d=0.01, sigma_alpha=0.01)
    roll(CFG, still, 200)
    assert np.median(est.target.nis) > 10 * max(np.median(still.target.nis), 1e-3)
