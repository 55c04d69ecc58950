"""The one dead reckoning of the onboard components."""

import numpy as np
import pytest
from onboard_checks import CFG, Recorder, roll

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.observation import layout_for
from enclosing_env.core.sim import BatchSim
from enclosing_env.policies.onboard import Estimator, Odometry, SafetyFilter
from enclosing_env.policies.registry import make_policy


def test_a_delayed_command_applies_saturated_m_periods_later():
    odo = Odometry(delay=1, bound=np.array([1.0, 2.0]))
    odo.start(2)
    odo.issue(np.array([[3.0, -5.0], [0.5, 0.5]]))
    np.testing.assert_array_equal(odo.applied, 0.0)  # nothing arrived yet
    odo.advance(0.1)
    np.testing.assert_array_equal(odo.pose, 0.0)
    odo.issue(np.zeros((2, 2)))
    np.testing.assert_array_equal(odo.applied, [[1.0, -2.0], [0.5, 0.5]])  # the first, saturated
    odo.advance(0.1)
    assert odo.pose[0, 0] > 0.0 and odo.pose[0, 2] == pytest.approx(-0.2)
    odo.reset(np.array([True, False]))
    np.testing.assert_array_equal(odo.pose[0], 0.0)
    np.testing.assert_array_equal(odo.queue[0], 0.0)
    assert odo.pose[1, 2] == pytest.approx(0.05)


def test_the_estimator_and_its_filter_share_one_dead_reckoning():
    # without compensation the estimator's command is its filter's: the two odometries (the same
    # class) must then agree exactly, under a delay
    cfg = EnclosingConfig(n_agents=4, dt=0.1, obs_extras=("nearest", "neighbours"), actuator_noise={"delay": 1})
    flt = SafetyFilter(make_policy("hybrid_smooth", cfg), cfg)
    est = Estimator(flt, cfg, compensate=False)
    assert type(est.odometry) is Odometry and type(flt.odometry) is Odometry
    sim = BatchSim(cfg, batch_size=2)
    obs = sim.reset(seed=0)
    est.reset()
    for _ in range(30):
        obs = sim.step(est.act(obs)).obs
    assert np.abs(est.odometry.pose).max() > 0.1
    np.testing.assert_array_equal(est.odometry.pose, flt.odometry.pose)
    np.testing.assert_array_equal(est.odometry.queue, flt.odometry.queue)


@pytest.mark.parametrize("delay", [1, 2])
def test_under_actuation_delay_the_dead_reckoning_moves_by_the_applied_command(delay):
    # the world applies each command `delay` periods after it was issued: dead-reckoned by the
    # command just issued (as before), exact readings of a static target no longer pass through
    cfg = CFG.replace(actuator_noise={"delay": delay}, max_time=10.0)
    shown = {}
    for told in (True, False):
        rec = Recorder(cfg)
        est = Estimator(rec, cfg if told else CFG, psi_gain=1.0, psi_noise_ref=0.0, compensate=False, radial_time=0.0)
        _, _, raw = roll(cfg, est, 40)
        lay = layout_for(cfg)
        keep = [lay["d_target"], lay["alpha_target"]]
        shown[told] = max(np.abs(s.reshape(o.shape)[..., keep] - o[..., keep]).max() for s, o in zip(rec.seen, raw))
    assert shown[True] < 2e-5 < 1e-2 < shown[False], shown
