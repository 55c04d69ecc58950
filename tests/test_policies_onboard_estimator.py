"""The onboard estimator: a Kalman filter on the target, smoothed gaps, target-motion compensation."""

import copy
import json
import shutil

import numpy as np
import pytest
from onboard_checks import CFG, MODELS, Recorder, roll

from enclosing_env.core.observation import RL_FIELDS, layout_for, rl_features
from enclosing_env.core.sim import BatchSim
from enclosing_env.evaluation import evaluate
from enclosing_env.policies.onboard import Estimator, EstimatorParams
from enclosing_env.policies.registry import make_policy

pytestmark = pytest.mark.filterwarnings("ignore::enclosing_env.policies.hybrid.GainBoundWarning")



@pytest.mark.parametrize("compensate, atol", [(False, 2e-5), (True, 2e-4)])
def test_exact_readings_pass_through_to_float32_precision(compensate, atol):
    rec = Recorder(CFG)
    est = Estimator(rec, CFG, psi_gain=1.0, psi_noise_ref=0.0, compensate=compensate, radial_time=0.0)  # readings only
    _, _, raw = roll(CFG, est, 60)
    lay = layout_for(CFG)
    keep = [i for i, f in enumerate(lay.fields) if f not in ("d_target_rate", "alpha_target_rate")]
    for shown, o in zip(rec.seen, raw):
        # a static target seen exactly: the filter's d, α are the readings (float32 rounding); with
        # compensation the velocity that rounding suggests (~1e-5 m/s) turns the bearings by ~v̂/v
        np.testing.assert_allclose(shown.reshape(o.shape)[..., keep], o[..., keep], atol=atol)


def test_compensation_makes_a_constant_target_look_static():
    cfg = CFG.replace(target_motion={"kind": "constant", "speed": 0.3}, max_time=40.0)
    ctrl = make_policy("hybrid", cfg)
    bare = evaluate(ctrl, cfg, 8, seed=1, split="validation")
    comp = evaluate(Estimator(ctrl, cfg), cfg, 8, seed=1, split="validation")
    # the law alone settles about 0.5 m off; behind the estimator most episodes settle within 2 cm
    assert np.median(bare.columns["steady_y_error"]) > 0.3
    assert np.median(comp.columns["steady_y_error"]) < 0.02


def test_without_target_velocity_the_virtual_action_is_the_action():
    est = Estimator(Recorder(CFG), CFG)
    est._start(2)
    a = np.array([[2.0, -0.7], [-1.0, 0.3]])
    th = np.array([0.4, -2.0])
    out = est._real(a, th, th, np.zeros((2, 2)), np.array([True, True]), np.full(2, 3.0), np.zeros((2, 2)))
    np.testing.assert_allclose(out, a, atol=1e-12)


def test_the_real_command_heads_along_the_target_velocity_plus_the_virtual_one():
    est = Estimator(Recorder(CFG), CFG)
    est._start(1)
    vt = np.array([[0.3, 0.0]])
    a = np.array([[2.0, 1.0]])
    th = np.array([0.5])
    v, w = est._real(a, th, th, vt, np.array([True]), np.array([3.0]), np.zeros((1, 2)))[0]
    want = vt[0] + 2.0 * np.array([np.cos(0.5 + 0.1), np.sin(0.5 + 0.1)])
    assert v == pytest.approx(np.hypot(*want))
    assert 0.5 + w * 0.1 == pytest.approx(np.arctan2(want[1], want[0]))


def test_the_speed_up_scales_the_slow_speed_on_an_orbit_of_the_same_radius():
    est = Estimator(Recorder(CFG), CFG, speedup=3.0)
    est._start(1)
    vt, a, th, d = np.array([[0.3, 0.0]]), np.array([[1.5, -0.5]]), np.array([0.5]), np.array([2.9])
    est.v_slow[:] = 1.5  # the virtual speed's average has settled on the current one
    v, w = est._real(a, th, th, vt, np.array([True]), d, np.ones((1, 2)))[0]
    # the virtual robot runs at 3 × 1.5 m/s and turns by the inner's ω less the extra speed's orbit rate
    v_v, w_v = 4.5, -0.5 - 3.0 / 2.9
    want = vt[0] + v_v * np.array([np.cos(0.5 + w_v * 0.1), np.sin(0.5 + w_v * 0.1)])
    assert v == pytest.approx(np.hypot(*want))
    assert 0.5 + w * 0.1 == pytest.approx(np.arctan2(want[1], want[0]))
    half = est._real(a, th, th, vt, np.array([True]), d, np.array([[1.0, 0.5]]))[0]  # half the boost: half the extra
    v_h = 1.5 + 0.5 * 2.0 * 1.5
    want_h = vt[0] + v_h * np.array([np.cos(0.5 + (-0.5 - 1.5 / 2.9) * 0.1), np.sin(0.5 + (-0.5 - 1.5 / 2.9) * 0.1)])
    assert half[0] == pytest.approx(np.hypot(*want_h))


def test_the_speed_up_needs_a_moving_target_the_circle_and_room():
    cfg = CFG.replace(obs_extras=("nearest",))
    est = Estimator(Recorder(cfg), cfg)
    est._start(5)
    lay = layout_for(cfg)
    o = np.zeros((5, lay.dim))
    o[:, lay["nearest_flag"]] = 1.0
    o[:, lay["nearest_distance"]] = [3.0, 3.0, 3.0, 0.5, 3.0]
    d_hat = np.array([3.0, 3.0, 3.5, 3.0, 3.2])
    vt = np.array([0.3, 0.1, 0.3, 0.3, 0.3])  # the estimated target speeds (m/s)
    on = np.ones(5, dtype=bool)
    first = est._boost(on, o, d_hat, vt)
    np.testing.assert_allclose(first[:, 1], [0.02, 0.02, 0.0, 0.02, 0.02])  # rises by dt / speedup_rise
    for _ in range(60):
        r = est._boost(on, o, d_hat, vt)
    # how clearly the target moves: 0.1 m/s is half-way from speedup_v0 to speedup_v1
    np.testing.assert_allclose(r[:, 0], [1.0, 0.5, 1.0, 1.0, 1.0])
    # room: all of it; all of it; 0.5 m off the circle (none beyond 2 × 0.15); a robot 0.5 m away
    # (0.15 into its ramp); 0.2 m off (2 − 0.2/0.15 of it)
    np.testing.assert_allclose(r[:, 1], [1.0, 1.0, 0.0, 0.15, 2.0 - 0.2 / 0.15])
    o[0, lay["nearest_distance"]] = 0.3
    assert est._boost(on, o, d_hat, vt)[0, 1] == 0.0  # a robot too near: none, at once
    assert not est._boost(~on, o, d_hat, vt).any()
    bare = Estimator(Recorder(CFG), CFG)
    bare._start(5)
    assert not bare._boost(on, np.zeros((5, layout_for(CFG).dim)), d_hat, vt).any()  # no nearest reading


def test_reset_restarts_and_evaluate_resets_every_batch():
    class Counting(Estimator):
        resets = 0

        def reset(self):
            type(self).resets += 1
            super().reset()

    est = Counting(make_policy("hybrid", CFG), CFG)
    cfg = CFG.replace(max_time=2.0)
    rows = evaluate(est, cfg, 6, seed=0, batch_size=2, split="validation").columns
    assert Counting.resets == 3
    again = evaluate(est, cfg, 6, seed=0, batch_size=2, split="validation").columns
    for k in ("convergence_time", "final_spacing_error", "min_distance"):  # state never leaks across runs
        np.testing.assert_array_equal(rows[k], again[k])


def test_bad_input_names_the_value():
    pol = make_policy("hybrid", CFG)
    with pytest.raises(ValueError, match="accel"):
        Estimator(pol, CFG, accel=-1.0)
    with pytest.raises(ValueError, match="psi_gain"):
        Estimator(pol, CFG, psi_gain=0.0)
    with pytest.raises(ValueError, match="compensate"):
        Estimator(pol, CFG, compensate="yes")
    with pytest.raises(ValueError, match="speedup"):
        Estimator(pol, CFG, speedup=0.5)
    with pytest.raises(ValueError, match="odo_nis"):
        Estimator(pol, CFG, odo_nis=1.5)
    with pytest.raises(ValueError, match="speedup_v1"):
        Estimator(pol, CFG, speedup_v0=0.2, speedup_v1=0.1)
    with pytest.raises(ValueError, match="meas_noise_time"):
        Estimator(pol, CFG, meas_noise_time=-1.0)
    with pytest.raises(ValueError, match="bogus"):
        Estimator(pol, CFG, bogus=1.0)
    with pytest.raises(ValueError, match="either"):
        Estimator(pol, CFG, EstimatorParams(), accel=1.0)
    with pytest.raises(ValueError, match="act"):
        Estimator(object(), CFG)
    est = Estimator(pol, CFG)
    with pytest.raises(ValueError, match=r"\(3, 5\)"):
        est.act(np.zeros((3, 5)))


def test_load_controller_applies_the_estimator_of_config_json(tmp_path):
    from enclosing_env.policies.onboard import SafetyFilter
    from enclosing_env.training.sb3 import load_controller

    src = MODELS / "ppo_world"
    run = tmp_path / "run"
    shutil.copytree(src, run)
    meta = json.loads((run / "config.json").read_text())
    meta["estimator"] = {"accel": 0.05}
    (run / "config.json").write_text(json.dumps(meta))
    ctrl = load_controller(run)
    assert isinstance(ctrl, Estimator) and isinstance(ctrl.inner, SafetyFilter)
    assert ctrl.params.accel == 0.05 and ctrl.train_config == ctrl.inner.config
    sim = BatchSim(ctrl.train_config.replace(init="in_range"), 2)
    a = ctrl.act(sim.reset(seed=0))
    assert a.shape == (2, ctrl.train_config.n_agents, 2) and np.isfinite(a).all()
    meta["estimator"] = {"accel": "fast"}
    (run / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="estimator"):
        load_controller(run)


def test_the_phase_lead_shows_the_range_a_fraction_of_a_period_ahead_while_sped_up():
    cfg = CFG.replace(obs_extras=("rates", "age", "nearest"), target_motion={"kind": "constant", "speed": 0.3})
    lay = layout_for(cfg)
    weights = np.array([[1.0, 1.0], [1.0, 0.5], [0.0, 1.0], [1.0, 0.0], [0.5, 1.0]])  # per robot
    inner = make_policy("hybrid", cfg)
    plain, ahead = Estimator(inner, cfg, lead=0.0), Estimator(inner, cfg, lead=0.6)
    for est in (plain, ahead):  # the speed-up's weights held fixed, so the shift's factor is known
        est._boost = lambda on, o, d_hat, speed_t: np.where(on[:, None], np.tile(weights, (2, 1)), 0.0)
    derived = {"in_range", "d_target", "y_e_norm", "y_e_fine", "sin_theta_e", "cos_theta_e", "theta_e_fine",
               "far_field", "in_d0", "d0_margin_fine"}
    same = [i for i, f in enumerate(lay.fields) if f not in derived]
    sim = BatchSim(cfg, 2, split="validation")
    obs = sim.reset(seed=4)
    shifts, rates, on = [], [], []
    target_before, applied = sim.target_position.copy(), np.zeros((2 * cfg.n_agents, 2))
    for _ in range(120):
        o = np.asarray(obs, np.float64).reshape(-1, lay.dim)
        # the true range rate at this instant, under the command in force: r̂·(v_T − v·e(θ))
        pose = sim.state.reshape(-1, 3)
        v_t = np.repeat((sim.target_position - target_before) / cfg.dt, cfg.n_agents, axis=0)
        rel = np.repeat(sim.target_position, cfg.n_agents, axis=0) - pose[:, :2]
        w = v_t - applied[:, :1] * np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], axis=-1)
        rates.append((rel * w).sum(axis=1) / np.hypot(rel[:, 0], rel[:, 1]))
        seen, ctx = plain.observe(o)
        seen_ahead, ctx_ahead = ahead.observe(o)
        a = np.asarray(inner.act(seen.astype(np.float32)), np.float64).reshape(-1, 2)
        cmd = plain.command(a, ctx)
        ahead.command(a, ctx_ahead)  # the same action: both estimators stay in one state
        shifts.append(seen_ahead[:, lay["d_target"]] - seen[:, lay["d_target"]])
        on.append(ctx[3])  # sensed, tracked and moving faster than the target: sped up
        # what does not depend on the range is unchanged; what does follows the range shown
        np.testing.assert_array_equal(seen_ahead[:, same], seen[:, same])
        np.testing.assert_allclose(seen_ahead[:, lay["y_e_norm"]:lay["y_e_norm"] + len(RL_FIELDS)],
                                   rl_features(seen_ahead[:, :10], cfg.R), atol=1e-6)
        target_before, applied = sim.target_position.copy(), plain.odometry.applied.copy()  # saturated, as the robots
        obs = sim.step(cmd.reshape(np.shape(obs)[:-1] + (2,))).obs
    # once the target's velocity is known
    shifts, rates, on = np.array(shifts[60:]), np.array(rates[60:]), np.array(on[60:])
    factor = 0.6 * cfg.dt * np.tile(weights.prod(axis=1), 2) * on
    assert on.mean() > 0.5 and np.abs(rates[on]).max() > 0.5  # the robots do move radially, sped up
    np.testing.assert_allclose(shifts, factor * rates, atol=1e-4)
    assert not shifts[factor == 0.0].any()  # no speed-up, no lead


def test_the_lead_is_checked():
    assert EstimatorParams().lead == 0.2  # a fifth of a control period (chosen on validation starts)
    with pytest.raises(ValueError, match="lead=-0.1"):
        EstimatorParams(lead=-0.1)
    with pytest.raises(ValueError, match="lead=1.5"):
        EstimatorParams(lead=1.5)  # beyond the next reading


class Still:
    """An inner controller whose robots stand still."""

    def act(self, obs):
        return np.zeros(np.shape(obs)[:-1] + (2,), np.float32)


def test_the_radial_integral_adds_up_the_offset_from_the_circle_within_its_band():
    lay = layout_for(CFG)
    est = Estimator(Still(), CFG, radial_time=2.0, radial_band=1.0, radial_max=0.05, psi_gain=1.0, psi_noise_ref=0.0)
    sim = BatchSim(CFG, 4, split="validation")
    obs = sim.reset(seed=5)
    d = np.asarray(sim.measurements.d, np.float64).reshape(-1)  # the robots stand still: d is fixed
    err = d - CFG.R
    assert (np.abs(err) <= 1.0).any() and (np.abs(err) > 1.0).any()
    for k in range(1, 41):
        o = np.asarray(obs, np.float64).reshape(-1, lay.dim)
        seen, ctx = est.observe(o)
        est.command(np.zeros((len(o), 2)), ctx)
        # d̂ is the reading (a still robot, exact readings); the shown range adds the clipped sum
        want = np.where(np.abs(err) <= 1.0, np.clip(k * CFG.dt / 2.0 * err, -0.05, 0.05), 0.0)
        np.testing.assert_allclose(seen[:, lay["d_target"]] - o[:, lay["d_target"]], want, atol=1e-5)
        obs = sim.step(np.zeros(np.shape(obs)[:-1] + (2,))).obs
    off = Estimator(Still(), CFG, radial_time=0.0)
    seen, _ = off.observe(np.asarray(sim.reset(seed=5), np.float64).reshape(-1, lay.dim))
    np.testing.assert_allclose(seen[:, lay["d_target"]], np.asarray(sim.measurements.d).reshape(-1), atol=1e-5)


@pytest.mark.slow
def test_the_radial_integral_removes_the_two_robot_offset_of_the_learned_law():
    from enclosing_env.training.sb3 import load_controller
    from enclosing_env.training.task import evaluation_config

    c = load_controller(MODELS / "ppo_world_estimator")
    cfg = evaluation_config(c.config, init="in_range", max_time=40.0, n_agents=3,
                            failures={"mode": "vanish", "count": 1, "time": (10.0, 15.0)})
    steady = {}
    for rt in (0.0, 5.0):
        ctrl = Estimator(c.inner, c.config, **{**c.params.__dict__, "radial_time": rt})
        steady[rt] = evaluate(ctrl, cfg, 4, seed=3, split="validation").columns["steady_y_error"]
    # with two robots left the network alone keeps about 2 cm outside the circle
    assert np.min(steady[0.0]) > 0.015
    assert np.max(steady[5.0]) < 0.002


class Readings(Recorder):
    """A recorder that takes the robot's own target readings, as a safety filter does."""

    takes_readings = True

    def __init__(self, config):
        super().__init__(config)
        self.readings = []

    def act(self, obs, readings=None):
        self.readings.append(tuple(np.array(r) for r in readings))
        return super().act(obs)


@pytest.mark.parametrize("world", ["constant", "dropout"])
def test_the_inner_filter_is_given_the_raw_reading_in_the_frame_it_is_shown(world):
    over = ({"target_motion": {"kind": "constant", "speed": 0.3}} if world == "constant"
            else {"sensor_noise": {"dropout": 0.3}})
    cfg = CFG.replace(**over)
    lay = layout_for(cfg)
    rec = Readings(cfg)
    est = Estimator(rec, cfg)
    sim = BatchSim(cfg, 3, split="validation")
    obs = sim.reset(seed=5)
    est.reset()
    turned = stale = 0
    for _ in range(30):
        o = np.array(obs, np.float64).reshape(-1, lay.dim)
        _, ctx = copy.deepcopy(est).observe(o)  # the instant act is about to see, on a copy of the state
        obs = sim.step(est.act(obs)).obs
        d, a = rec.readings[-1]
        th, th_v, moving = ctx[0], ctx[1], ctx[3]
        fresh = (o[:, lay["target_sensed"]] > 0.5) & (o[:, lay["age"]] == 0)
        np.testing.assert_array_equal(np.isnan(d), ~fresh)
        np.testing.assert_allclose(d[fresh], o[fresh, lay["d_target"]])
        want = np.angle(np.exp(1j * (o[:, lay["alpha_target"]] + np.where(moving, th - th_v, 0.0))))
        np.testing.assert_allclose(np.angle(np.exp(1j * (a - want))), 0.0, atol=1e-12)
        turned += int((moving & (np.abs(np.angle(np.exp(1j * (th - th_v)))) > 1e-3)).sum())
        stale += int((~fresh).sum())
    assert (turned > 0) == (world == "constant")  # a moving target turns the bearings to the virtual heading
    assert (stale > 0) == (world == "dropout")


def _filtered_estimator():
    from enclosing_env.policies.onboard import SafetyFilter

    flt = SafetyFilter(make_policy("hybrid", CFG), CFG)
    est = Estimator(flt, flt.config)
    sim = BatchSim(flt.config, 2, split="validation")
    obs = sim.reset(seed=1)
    for _ in range(5):
        obs = sim.step(est.act(obs)).obs
    return est, flt


@pytest.mark.parametrize("bad", [100, np.int64(2), np.array([0, 1]), [1, 0], np.array([0.0, 1.0]), True])
def test_reset_takes_nothing_or_a_boolean_mask_and_refuses_an_index(bad):
    # reset(100) would restart robot row 100, not start 100 episodes: refused, the state untouched
    est, flt = _filtered_estimator()

    def state():
        return (est.target.x, est.odometry.pose, est.target.tracked, flt.odometry.pose, flt.odometry.queue, flt.steps)

    before = [a.copy() for a in state()]
    with pytest.raises(ValueError, match=r"Estimator\.reset\(rows=" + __import__("re").escape(repr(bad))):
        est.reset(bad)
    for a, b in zip(before, state()):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="the mask has 3 entries, the state 10 robots"):
        est.reset(np.array([True, False, True]))
    with pytest.raises(ValueError, match=r"SafetyFilter\.reset\(rows="):
        flt.reset(bad)


def test_reset_with_a_mask_restarts_those_robots_and_passes_the_mask_on():
    est, flt = _filtered_estimator()
    first = np.arange(10) < 5  # the robots of the batch's first episode
    x = est.target.x.copy()
    est.reset(first)
    assert not est.target.tracked[first].any() and est.target.tracked[~first].all()
    np.testing.assert_array_equal(est.target.x[~first], x[~first])
    assert (flt.steps[first] == 0).all() and (flt.steps[~first] == 5).all()
    est.reset()
    assert est._n is None and flt._m is None
