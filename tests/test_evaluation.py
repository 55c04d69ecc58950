"""Tests of enclosing_env.evaluation: metric accumulation on synthetic trajectories with known
answers, determinism, batch-size independence, identical starts, and the CLI end to end."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.metrics import (
    TeamMetrics,
    close_pairs,
    convergence_time,
    min_pairwise_distance,
    team_metrics,
)
from enclosing_env.core.scenarios import initial_states
from enclosing_env.core.sensing import sense
from enclosing_env.evaluation import (
    METRIC_COLUMNS,
    MetricAccumulator,
    evaluate,
    safe_episodes,
    summarize,
)
from enclosing_env.reporting import format_summary
from enclosing_env.reporting import read_episodes_csv as read_csv

DT = 0.1


def hybrid(config: EnclosingConfig):
    from enclosing_env.policies.hybrid import HybridPolicy

    with warnings.catch_warnings():  # the paper's k1 is 0.17 % over its bound (docs/model.md §5)
        warnings.simplefilter("ignore", UserWarning)
        return HybridPolicy(config)


class Zero:
    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(obs.shape[:-1] + (2,))


class FirstObs:
    """Wraps a policy and keeps the first observation it is shown."""

    def __init__(self, inner) -> None:
        self.inner, self.first = inner, None

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.first is None:
            self.first = obs.copy()
        return self.inner.act(obs)


def team(holds, spacing=None, allin=None, min_distance=None, y_error=None, theta_error=None) -> TeamMetrics:
    """A synthetic TeamMetrics of B episodes (each argument (B,))."""
    holds = np.asarray(holds, dtype=bool)
    B = holds.shape[0]

    def arr(x, default):
        return np.full(B, default, dtype=np.float64) if x is None else np.asarray(x, dtype=np.float64)

    return TeamMetrics(arr(spacing, 0.0), arr(y_error, 0.0), arr(theta_error, 0.0),
                       np.ones(B, bool) if allin is None else np.asarray(allin, bool),
                       holds, holds.copy(), arr(min_distance, 10.0))


def feed(holds_seq: np.ndarray, n_agents: int = 2, **per_step) -> dict[str, np.ndarray]:
    """Feed holds (T, B) (and optional per-step (T, B) arrays) through a MetricAccumulator."""
    holds_seq = np.asarray(holds_seq, dtype=bool)
    T, B = holds_seq.shape
    acc = MetricAccumulator(B, n_agents, T - 1, DT)
    ones = np.ones((B, n_agents), dtype=bool)
    pos = np.zeros((B, n_agents, 2))
    for k in range(T):
        kw = {name: v[k] for name, v in per_step.items()}
        acc.update(k, team(holds_seq[k], **kw), ones, ones, pos)
    return acc.result()


# ---------------------------------------------------------------------- synthetic trajectories
def test_entered_and_kept_gives_that_time_exactly() -> None:
    T = 50
    holds = np.zeros((T, 3), dtype=bool)
    holds[17:, 0] = True       # entered at step 17, kept
    holds[0:, 1] = True        # holds from the start
    holds[5:9, 2] = True       # a first visit that is lost ...
    holds[30:, 2] = True       # ... then entered again at step 30 and kept
    r = feed(holds)
    assert r["converged"].tolist() == [True, True, True]
    assert r["convergence_time"].tolist() == [17 * DT, 0.0, 30 * DT]
    # the same as the non-incremental core function on the whole trajectory
    np.testing.assert_array_equal(r["convergence_time"], convergence_time(holds, np.arange(T) * DT))


def test_entered_then_lost_is_not_converged() -> None:
    T = 40
    holds = np.zeros((T, 2), dtype=bool)
    holds[10:39, 0] = True     # lost at the very last sample
    holds[3:20, 1] = True
    r = feed(holds)
    assert not r["converged"].any()
    assert np.isnan(r["convergence_time"]).all()
    assert np.isnan(r["convergence_time_fine"]).all()


def _formation(n: int, R: float = 3.0) -> np.ndarray:
    """n robots evenly spaced on the circle, heading along the clockwise tangent: (1, n, 3)."""
    phi = 2 * np.pi * np.arange(n) / n
    return np.stack([R * np.cos(phi), R * np.sin(phi), phi - np.pi / 2], axis=-1)[None]


def test_robots_out_of_range_do_not_hold() -> None:
    cfg = EnclosingConfig(n_agents=4)
    state = np.concatenate([_formation(4), _formation(4)])   # (2, 4, 3)
    state[1, 2, :2] *= 2.5                                   # robot 2 of env 1 outside D0 (d = 7.5 > 6)
    m = sense(state, cfg.R, cfg.r0, cfg.target)
    tm = team_metrics(m, state[..., :2], 4, cfg.tol, cfg.tol_fine)
    assert tm.holds.tolist() == [True, False]
    assert tm.all_in_range.tolist() == [True, False]
    # kept for a whole episode: env 0 converges at t = 0, env 1 never
    acc = MetricAccumulator(2, 4, 10, DT)
    for k in range(11):
        acc.update(k, tm, m.in_d0, m.in_range, state[..., :2], np.zeros((2, 4, 2)), np.zeros((2, 4), bool))
    r = acc.result()
    assert r["convergence_time"][0] == 0.0 and np.isnan(r["convergence_time"][1])
    assert r["time_all_in_range"][0] == 0.0 and np.isnan(r["time_all_in_range"][1])
    assert r["final_in_range"].tolist() == [4, 3]
    assert r["d0_exits"].tolist() == [0, 0]


def test_final_window_and_last_sample() -> None:
    T = 101   # N = 100 steps at dt = 0.1: a 5 s window is the last 50 samples
    spacing = np.linspace(0.0, 1.0, T)[:, None]
    ye = np.arange(T, dtype=float)[:, None]
    r = feed(np.ones((T, 1), bool), spacing=spacing, y_error=ye, theta_error=2 * ye)
    assert r["final_spacing_error"][0] == pytest.approx(spacing[51:, 0].mean(), rel=1e-12)
    assert r["final_y_error"][0] == 100.0 and r["final_theta_error"][0] == 200.0


def test_hold_fraction_and_settling_times() -> None:
    T = 101   # final window: samples 51 … 100
    k = np.arange(T)[:, None]
    holds = (k >= 30) & (k % 4 != 0)   # flickers: holds at 3 samples out of 4 after step 30
    spacing = np.where(k >= 10, 0.01, 0.2)
    ye = np.where(k >= 20, 0.0, 1.0)
    th = np.where((k >= 30) | (k == 5), 0.0, 1.0)
    r = feed(holds, spacing=spacing, y_error=ye, theta_error=th)
    window = holds[51:, 0]
    assert r["final_hold_fraction"][0] == window.mean() == 37 / 50
    assert not r["converged"][0]   # holds at the last sample? 100 % 4 == 0: no
    assert r["settle_time_spacing"][0] == 10 * DT
    assert r["settle_time_y"][0] == 20 * DT
    assert r["settle_time_theta"][0] == 30 * DT


def test_time_all_in_range_is_the_first_time() -> None:
    allin = np.zeros((20, 1), bool)
    allin[6:9] = True
    allin[12:] = True
    r = feed(np.zeros((20, 1), bool), allin=allin)
    assert r["time_all_in_range"][0] == 6 * DT


def test_effort_and_saturations() -> None:
    B, n, N = 2, 3, 40
    acc = MetricAccumulator(B, n, N, DT)
    ones = np.ones((B, n), bool)
    acts = np.zeros((B, n, 2))
    acts[0] = (1.5, -2.0)          # v² + ω² = 6.25 per robot
    clipped = np.zeros((B, n), bool)
    clipped[1, 0] = True
    acc.update(0, team(np.zeros(B, bool)), ones, ones, np.zeros((B, n, 2)))
    for k in range(1, N + 1):
        acc.update(k, team(np.zeros(B, bool)), ones, ones, np.zeros((B, n, 2)), acts, clipped)
    r = acc.result()
    assert r["control_effort"][0] == pytest.approx(N * DT * n * 6.25, rel=1e-12)
    assert r["control_effort"][1] == 0.0
    assert r["saturations"].tolist() == [0, N]


def test_near_collision_events_and_pairs() -> None:
    """Robot 1 passes robot 0 twice (two events, one pair); robot 2 starts on robot 0 (counted)."""
    gaps = [0.05, 0.5, 0.5, 0.02, 0.08, 0.3, 0.3]   # distance of robot 1 from robot 0 over time
    n, T = 3, len(gaps)
    acc = MetricAccumulator(1, n, T - 1, DT, near_distance=0.1)
    ones = np.ones((1, n), bool)
    for k, g in enumerate(gaps):
        pos = np.array([[[0.0, 0.0], [g, 0.0], [-0.06 if k == 0 else -2.0, 0.0]]])  # (1,2): 0.11 m at k=0
        acc.update(k, team([False], min_distance=min_pairwise_distance(pos)), ones, ones, pos)
    r = acc.result()
    # k=0: pairs (0,1) and (0,2) close → 2 entries; (0,1) re-enters at k=3 and stays at k=4 → 1 more
    assert r["near_collisions"][0] == 3
    assert r["near_pairs"][0] == 2
    assert r["min_distance"][0] == pytest.approx(0.02)
    assert r["start_min_distance"][0] == pytest.approx(0.05)  # the start's own closest pair


def test_start_pairs_are_told_apart_from_pairs_a_controller_made() -> None:
    # episode 0 starts with a pair at 0.03 m that separates; episode 1 starts apart and closes to 0.04
    n, T = 2, 3
    acc = MetricAccumulator(2, n, T - 1, DT)
    ones = np.ones((2, n), bool)
    for k, (g0, g1) in enumerate([(0.03, 1.0), (0.5, 0.3), (0.5, 0.04)]):
        pos = np.array([[[0.0, 0.0], [g0, 0.0]], [[0.0, 0.0], [g1, 0.0]]])
        acc.update(k, team([False, False], min_distance=min_pairwise_distance(pos)), ones, ones, pos)
    r = acc.result()
    np.testing.assert_allclose(r["start_min_distance"], [0.03, 1.0])
    np.testing.assert_allclose(r["min_distance"], [0.03, 0.04])
    s = summarize({**{name: np.zeros(2) for name in METRIC_COLUMNS}, **r})
    assert s["pair_below_5cm_rate"] == 1.0 and s["start_pair_below_5cm_rate"] == 0.5


def test_safe_success_needs_every_safety_figure() -> None:
    # five successful episodes: safe; a pair at 0.049 m; a D0 exit; a Z0 entry; a pair at exactly
    # 0.05 m (not closer: safe); and a safe episode that did not succeed
    cols = {name: np.zeros(6) for name in METRIC_COLUMNS}
    cols.update(episode=np.arange(6), success=np.array([1, 1, 1, 1, 1, 0], bool),
                success_fine=np.array([1, 0, 0, 0, 0, 0], bool),
                min_distance=np.array([0.3, 0.049, 0.3, 0.3, 0.05, 0.3]),
                d0_exits=np.array([0, 0, 2, 0, 0, 0]), z0_entries=np.array([0, 0, 0, 1, 0, 0]),
                failure_time=np.full(6, np.nan), reformation_time=np.full(6, np.nan))
    np.testing.assert_array_equal(safe_episodes(cols), [True, False, False, False, True, True])
    s = summarize(cols)
    assert s["success_rate"] == pytest.approx(5 / 6)
    assert s["safe_success_rate"] == pytest.approx(2 / 6)
    assert s["safe_success_rate_fine"] == pytest.approx(1 / 6)
    assert s["safe_rate"] == pytest.approx(3 / 6)
    assert s["pair_below_5cm_rate"] == pytest.approx(1 / 6)


def test_close_pairs_order_and_strictness() -> None:
    pos = np.array([[[0.0, 0.0], [0.1, 0.0], [0.0, 0.05]]])
    # pairs (0,1), (0,2), (1,2): 0.1 is not strictly closer than 0.1
    assert close_pairs(pos, 0.1).tolist() == [[False, True, False]]
    assert close_pairs(pos, 0.2).tolist() == [[True, True, True]]


def test_d0_exits_and_z0_entries() -> None:
    # one robot: in D0 → out → in → out; in Z0 at samples 1–2 and at 6
    in_d0 = np.array([1, 0, 1, 1, 0, 1, 1], bool)
    in_z0 = np.array([0, 0, 1, 1, 0, 0, 1], bool)
    in_range = in_d0 & ~in_z0
    acc = MetricAccumulator(1, 1, len(in_d0) - 1, DT)
    for k in range(len(in_d0)):
        acc.update(k, team([False]), in_d0[None, k:k + 1], in_range[None, k:k + 1], np.zeros((1, 1, 2)))
    r = acc.result()
    assert r["d0_exits"][0] == 2
    assert r["z0_entries"][0] == 2


def test_updates_must_come_in_order() -> None:
    acc = MetricAccumulator(1, 2, 3, DT)
    ones = np.ones((1, 2), bool)
    with pytest.raises(ValueError, match="out of order"):
        acc.update(1, team([True]), ones, ones, np.zeros((1, 2, 2)))
    with pytest.raises(RuntimeError):
        acc.result()


def test_summarize_known_answers() -> None:
    conv = np.array([1.0, 2.0, 3.0, 4.0, np.nan])
    cols = {name: np.zeros(5) for name in METRIC_COLUMNS}
    cols.update(episode=np.arange(5), converged=~np.isnan(conv), convergence_time=conv,
                converged_fine=np.zeros(5, bool), convergence_time_fine=np.full(5, np.nan),
                # episode 3 converged at the end but did not hold through the final window
                success=np.array([True, True, True, False, False]), success_fine=np.zeros(5, bool),
                min_distance=np.array([0.5, 0.2, 0.9, 1.0, 3.0]), near_collisions=np.array([0, 2, 0, 0, 0]),
                time_all_in_range=np.array([0.0, 1.0, np.nan, 2.0, 3.0]),
                failure_time=np.full(5, np.nan), reformation_time=np.full(5, np.nan))
    s = summarize(cols)
    assert s["success_rate"] == 0.6 and s["success_rate_fine"] == 0.0
    assert s["converged_rate"] == 0.8
    assert s["pair_below_5cm_rate"] == 0.0 and s["pair_below_10cm_rate"] == 0.0
    assert s["failure_rate"] == 0.0 and math.isnan(s["reformed_rate"])
    cols["convergence_time"] = conv  # times over the successful episodes only
    cols["success"] = ~np.isnan(conv)
    s = summarize(cols)
    assert s["success_rate"] == 0.8
    assert s["convergence_time_median"] == 2.5
    assert s["convergence_time_p95"] == pytest.approx(np.percentile([1, 2, 3, 4], 95))
    assert s["convergence_time_max"] == 4.0
    assert math.isnan(s["convergence_time_median_fine"])
    assert s["min_distance_min"] == 0.2 and s["near_collision_rate"] == 0.2
    assert s["all_in_range_rate"] == 0.8 and s["time_all_in_range_mean"] == 1.5
    assert "success rate" in format_summary(s)


# ---------------------------------------------------------------------- evaluation
SMALL = EnclosingConfig(n_agents=3, dt=0.05, max_time=4.0)


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    for name in METRIC_COLUMNS:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_deterministic_for_a_seed() -> None:
    a = evaluate(hybrid(SMALL), SMALL, 6, seed=3, batch_size=6)
    b = evaluate(hybrid(SMALL), SMALL, 6, seed=3, batch_size=6)
    _same(a.columns, b.columns)
    c = evaluate(hybrid(SMALL), SMALL, 6, seed=4, batch_size=6)
    assert not np.array_equal(a.columns["min_distance"], c.columns["min_distance"])


def test_batch_size_does_not_matter() -> None:
    cfg = SMALL.replace(init="square")
    full = evaluate(hybrid(cfg), cfg, 5, seed=1, batch_size=4, record_spacing=True)
    single = evaluate(hybrid(cfg), cfg, 5, seed=1, batch_size=1, record_spacing=True)
    _same(full.columns, single.columns)
    np.testing.assert_array_equal(full.spacing, single.spacing)
    # a slice of episode ids gives the same rows as the same episodes inside a larger run
    part = evaluate(hybrid(cfg), cfg, 2, seed=1, batch_size=2, first_episode=3)
    _same(part.columns, {k: v[3:] for k, v in full.columns.items()})


def test_batched_equals_a_plain_env_loop() -> None:
    """Independent check: the PettingZoo env, one episode at a time, whole-trajectory metrics and
    brute-force near-collision counting (every pair at every sample)."""
    from enclosing_env import parallel_env
    from enclosing_env.policies.base import obs_dict_to_array

    cfg = EnclosingConfig(n_agents=5, dt=0.05, max_time=10.0)   # near collisions happen at t ≈ 5–10 s
    pol = hybrid(cfg)
    ev = evaluate(pol, cfg, 3, seed=7, batch_size=3)
    env = parallel_env(config=cfg)
    starts = initial_states(cfg, 7, [0, 1, 2])
    for k in range(3):
        obs, infos = env.reset(options={"initial_state": starts[k]})
        holds, dmin, e_psi, effort, events = [], [], [], 0.0, 0
        prev = np.zeros(10, bool)
        while True:
            team_info = infos["robot_0"]["team"]
            holds.append(team_info["formation_holds"])
            dmin.append(team_info["min_distance"])
            e_psi.append(team_info["spacing_error"])
            close = close_pairs(env.state()[None, :, :2], 0.1)[0]
            events += int((close & ~prev).sum())
            prev = close
            if not env.agents:
                break
            a = pol.act(obs_dict_to_array(obs, env.agents))
            effort += float(np.sum(a ** 2)) * cfg.dt    # hybrid actions are never clipped
            obs, _, _, _, infos = env.step({ag: a[i] for i, ag in enumerate(env.possible_agents)})
        t = np.arange(len(holds)) * cfg.dt
        np.testing.assert_equal(ev.columns["convergence_time"][k], convergence_time(np.array(holds), t))
        assert ev.columns["min_distance"][k] == min(dmin)
        assert ev.columns["final_spacing_error"][k] == pytest.approx(np.mean(e_psi[-100:]), rel=1e-12)
        assert ev.columns["control_effort"][k] == pytest.approx(effort, rel=1e-12)
        assert ev.columns["near_collisions"][k] == events
    assert ev.columns["near_collisions"].sum() > 0   # the case does exercise the counting


def test_identical_starts_for_different_policies() -> None:
    cfg = SMALL.replace(init="square")
    a, b = FirstObs(hybrid(cfg)), FirstObs(Zero())
    evaluate(a, cfg, 4, seed=11, batch_size=4)
    evaluate(b, cfg, 4, seed=11, batch_size=2)   # another batch size: b keeps its first batch (episodes 0, 1)
    c = FirstObs(Zero())
    evaluate(c, cfg, 4, seed=11, batch_size=4)
    np.testing.assert_array_equal(a.first, c.first)
    np.testing.assert_array_equal(b.first, c.first[:2])


def test_actions_are_physical_whatever_the_action_mode() -> None:
    a = evaluate(hybrid(SMALL), SMALL, 2, seed=2)
    cfg = SMALL.replace(action_mode="normalized")
    b = evaluate(hybrid(cfg), cfg, 2, seed=2)
    _same(a.columns, b.columns)


def test_zero_policy_has_no_effort_and_stays_put() -> None:
    ev = evaluate(Zero(), SMALL, 3, seed=0, batch_size=3)
    assert (ev.columns["control_effort"] == 0).all()
    assert (ev.columns["saturations"] == 0).all()
    assert not ev.columns["converged"].any()


def test_observer_sees_every_sample_and_changes_nothing() -> None:
    seen: list[tuple[int, int, bool]] = []

    def observer(k, sim, obs, res):
        seen.append((k, obs.shape[0], res is None))
        assert sim.steps == k

    plain = evaluate(hybrid(SMALL), SMALL, 3, seed=4, batch_size=2)
    watched = evaluate(hybrid(SMALL), SMALL, 3, seed=4, batch_size=2, observer=observer)
    _same(plain.columns, watched.columns)
    N = SMALL.n_steps
    assert seen == [(k, 2, k == 0) for k in range(N + 1)] + [(k, 1, k == 0) for k in range(N + 1)]


def test_wrong_types_are_refused_by_name() -> None:
    cases = ((dict(near_distance="a"), "near_distance='a'"), (dict(near_distance=1j), "near_distance=1j"),
             (dict(near_distance=True), "near_distance=True"), (dict(final_window=math.nan), "final_window"),
             (dict(final_window="5"), "final_window='5'"), (dict(record_spacing="yes"), "record_spacing"),
             (dict(progress=1), "progress=1"), (dict(observer=3), "observer=3"))
    for kwargs, name in cases:
        with pytest.raises(ValueError, match=name):
            evaluate(Zero(), SMALL, 1, **kwargs)
    with pytest.raises(ValueError, match="config='x' is invalid"):
        evaluate(Zero(), "x", 1)
    assert len(evaluate(Zero(), {"n_agents": 3, "dt": 0.05, "max_time": 0.2}, 1)) == 1  # a dict of fields works
    for rows in ("abc", 5, [1, 2]):
        with pytest.raises(ValueError, match="rows"):
            summarize(rows)
    with pytest.raises(ValueError, match=r"missing column\(s\) \['success'"):
        summarize({"episode": [0]})


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="episodes"):
        evaluate(Zero(), SMALL, 0)
    with pytest.raises(ValueError, match="near_distance"):
        evaluate(Zero(), SMALL, 1, near_distance=-1.0)
    with pytest.raises(ValueError, match="act"):
        evaluate(object(), SMALL, 1)


# ---------------------------------------------------------------------- command line
@pytest.mark.filterwarnings("ignore:HybridPolicy gains violate")
def test_cli_evaluate_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from enclosing_env.cli import main

    out = tmp_path / "ev"
    rc = main(["evaluate", "--policy", "hybrid", "--episodes", "3", "--n-agents", "3", "--max-time", "2",
               "--dt", "0.05", "--batch-size", "2", "--out", str(out), "--quiet"])
    assert rc == 0
    for f in ("episodes.csv", "summary.json", "spacing_quantiles.csv", "convergence_hist.png", "spacing_error.png"):
        assert (out / f).stat().st_size > 0, f
    assert len(read_csv(out / "episodes.csv")["episode"]) == 3
    rec = json.loads((out / "summary.json").read_text())
    assert rec["summary"]["episodes"] == 3 and rec["seed"] == 0 and rec["config"]["n_agents"] == 3
    assert "success rate" in capsys.readouterr().out


def test_baseline_script_and_study(tmp_path: Path) -> None:
    import importlib.util

    from enclosing_env.cli import main

    path = Path(__file__).resolve().parents[1] / "baselines" / "evaluate_scripted.py"
    spec = importlib.util.spec_from_file_location("evaluate_scripted", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--policy", "zero", "--episodes", "2", "--n-agents", "2", "--max-time", "0.5",
                     "--out", str(tmp_path / "z"), "--quiet", "--no-plots"]) == 0
    assert (tmp_path / "z" / "episodes.csv").exists()

    out = tmp_path / "study"
    args = ["study", "--out", str(out), "--episodes", "2", "--max-time", "0.5", "--sweep-n-agents", "3", "4",
            "--sweep-dt", "0.05", "--sweep-init", "in_range", "--quiet"]
    assert main(args) == 0
    for f in ("study.csv", "study.md", "study.png", "cells/n3_in_range_dt0.05/episodes.csv"):
        assert (out / f).exists(), f
    assert (out / "study.md").read_text().count("| in_range |") == 2
    assert main(args) == 0   # second run reuses the cells
