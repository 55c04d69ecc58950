"""Metrics under the world models: success over the final window, safety at physics
resolution, re-formation after a failure, the ideal world's closed loops against their recording."""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from _goldens import closed_loop_trajectories, compare

import enclosing_env
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim
from enclosing_env.evaluation import MetricAccumulator, evaluate, summarize
from enclosing_env.policies.hybrid import HybridPolicy

DATA = Path(__file__).parent / "data"


def _hybrid(cfg: EnclosingConfig) -> HybridPolicy:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return HybridPolicy(cfg)


def _closed_loop_goldens() -> dict:
    version = re.fullmatch(r"enclosing/TargetEnclosing-(v\d+)", enclosing_env.ENV_ID).group(1)
    with np.load(DATA / f"goldens_{version}.npz") as f:
        return dict(f)


# Closed loops under the paper's law in the ideal world (the paper's scenario, a square start
# with relays, rl_nn at dt = 0.1): states and observations at ten instants, formation-holds at
# every step and the saturation counts equal the version's recording (tests/_goldens.py: within
# 1e-6 for states, the round-off a feedback loop can amplify; flags and counts exactly).
def test_ideal_world_closed_loops_equal_the_recording() -> None:
    compare(_closed_loop_goldens(), closed_loop_trajectories(), "closed_loop/")


def test_the_closed_loop_recording_forgives_round_off_not_a_change() -> None:
    ref = _closed_loop_goldens()
    compare(ref, closed_loop_trajectories(perturb=1e-12), "closed_loop/")
    with pytest.raises(AssertionError):
        compare(ref, closed_loop_trajectories(perturb=1e-5), "closed_loop/")


def test_success_needs_the_whole_final_window() -> None:
    from enclosing_env.core.metrics import TeamMetrics

    N, dt = 10, 1.0
    acc = MetricAccumulator(2, 3, N, dt, final_window=3.0)
    ones, zeros = np.ones(2), np.zeros(2)
    for k in range(N + 1):
        # env 0 holds from t = 5 on; env 1 only at the last sample (t = 10)
        holds = np.array([k >= 5, k == N])
        team = TeamMetrics(zeros, zeros, zeros, np.ones(2, bool), holds, holds, ones)
        acc.update(k, team, np.ones((2, 3), bool), np.ones((2, 3), bool), np.zeros((2, 3, 2)))
    r = acc.result()
    assert r["converged"].tolist() == [True, True]
    assert r["success"].tolist() == [True, False]
    assert r["convergence_time"].tolist() == [5.0, 10.0]


def test_safety_is_measured_between_control_instants() -> None:
    # two robots driving head-on at 5 m/s each, 0.5 m apart along x and 0.01 m apart in y, with
    # dt = 0.1: they pass each other at t = 0.05 s, 0.01 m apart, and at both control instants
    # they are 0.5 m apart (each moved 0.5 m): only the physics resolution sees the pass.
    cfg = EnclosingConfig(n_agents=2, dt=0.1, max_cycles=2, init="given",
                          initial_state=((-0.25, 4.0, 0.0), (0.25, 4.01, math.pi)))
    sim = BatchSim(cfg, 1)
    sim.reset(seed=0)
    res = sim.step(np.array([[[5.0, 0.0], [5.0, 0.0]]]))
    at_instant = float(np.hypot(*(sim.state[0, 0, :2] - sim.state[0, 1, :2])))
    assert at_instant == pytest.approx(math.hypot(0.5, 0.01))
    assert res.trace.positions.shape[0] == 10    # h = 0.01 s
    assert float(res.team.min_distance[0]) == pytest.approx(0.01, abs=1e-9)  # the pass at t = 0.05
    acc_cols = evaluate(_ConstantPolicy([[5.0, 0.0], [5.0, 0.0]]), cfg, 1, near_distance=0.05).columns
    assert acc_cols["min_distance"][0] == pytest.approx(0.01, abs=1e-9)
    assert acc_cols["near_collisions"][0] == 1


class _ConstantPolicy:
    def __init__(self, action: list[list[float]]) -> None:
        self.action = np.asarray(action, dtype=np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.action, obs.shape[:-1] + (2,)).copy()


def test_vanished_robot_reformation_is_measured() -> None:
    cfg = EnclosingConfig(n_agents=4, dt=0.05, max_time=40.0, failures={"mode": "vanish", "time": 20.0})
    ev = evaluate(_hybrid(cfg), cfg, 6, seed=5)
    c = ev.columns
    assert (c["n_alive"] == 3).all()
    np.testing.assert_allclose(c["failure_time"], 20.0)
    assert np.isfinite(c["reformation_time"]).all()  # the law re-spaces 3 robots at 2π/3
    np.testing.assert_allclose(c["reformation_time"], c["convergence_time"] - 20.0)
    s = summarize(ev)
    assert s["failure_rate"] == 1.0 and s["reformed_rate"] == 1.0


def test_moving_target_metrics_use_the_target_frame() -> None:
    # the hybrid law does not know v_T: against a target at 0.3 m/s its radial error stays large
    cfg = EnclosingConfig(n_agents=5, dt=0.05, max_time=40.0, target_motion={"kind": "constant", "speed": 0.3})
    ev = evaluate(_hybrid(cfg), cfg, 8, seed=2)
    assert summarize(ev)["steady_y_error_mean"] > 0.05
    ideal = evaluate(_hybrid(cfg.replace(target_motion={})), cfg.replace(target_motion={}), 8, seed=2)
    assert summarize(ideal)["steady_y_error_mean"] < 1e-3


def test_models_trained_before_the_splits_refuse_their_own_seeds() -> None:
    from enclosing_env.training.sb3 import check_held_out

    legacy = {"seed": 0, "eval_seed": 10000}
    for seed in (0, 10000):
        with pytest.raises(ValueError, match=f"--seed {seed} is not held out"):
            check_held_out(legacy, seed)
    check_held_out(legacy, 7)
    check_held_out({**legacy, "train_split": "train", "eval_split": "validation"}, 0)  # held out by construction
