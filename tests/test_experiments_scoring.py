"""The protocol's statistics against hand-computed answers (enclosing_env.experiments.scoring)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enclosing_env.experiments.scoring import (
    iqm,
    median_interval,
    performance_profile,
    point_iqm,
    probability_of_improvement,
    restricted_mean_time,
    run_scores,
    stratified_bootstrap,
)
from enclosing_env.stats import wilson_interval


def test_iqm_known_answers():
    assert iqm(np.arange(1, 9)) == 4.5              # 8 values: 2 cut each end, mean(3..6)
    assert iqm([0, 0, 0, 1]) == 0.0                 # 4 values: 1 cut each end
    assert iqm([5.0]) == 5.0 and iqm([1, 2, 3]) == 2.0
    assert iqm([0, 10, 1, 2, 3, 100, 4, 5, 6, 7]) == pytest.approx(np.mean([2, 3, 4, 5, 6, 7]))
    with pytest.raises(ValueError):
        iqm([])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=40))
def test_iqm_lies_between_the_quartiles(xs):
    v = np.sort(xs)
    k = int(0.25 * len(v))
    assert v[k] - 1e-12 <= iqm(xs) <= v[len(v) - 1 - k] + 1e-12


def test_wilson_known_answers():
    lo, hi = wilson_interval(5, 10)
    assert (round(lo, 4), round(hi, 4)) == (0.2366, 0.7634)
    lo, hi = wilson_interval(0, 40)
    assert lo == 0.0 and hi == pytest.approx(0.0876, abs=1e-4)
    assert wilson_interval(40, 40)[1] == 1.0


def test_run_scores_are_per_run_means():
    np.testing.assert_allclose(run_scores([np.array([[1, 0, 1, 1], [0, 0, 0, 0]]), np.array([[1, 1]])]),
                               [0.75, 0.0, 1.0])


def test_bootstrap_known_answers():
    # one task, one run, episodes (1, 0): a replicate's mean is 0, 0.5 or 1 with probabilities 1/4, 1/2, 1/4
    p, lo, hi = stratified_bootstrap([np.array([[1, 0]])], replicates=4000, seed=3)
    assert (p, lo, hi) == (0.5, 0.0, 1.0)
    # a constant matrix has no spread
    assert stratified_bootstrap([np.ones((3, 10)), np.zeros((3, 10))], replicates=200) == (0.5, 0.5, 0.5)
    # the fixed seed reproduces the interval exactly
    rng = np.random.default_rng(0)
    m = [rng.random((3, 20)) < q for q in (0.2, 0.5, 0.9, 0.95)]
    assert stratified_bootstrap(m, replicates=300, seed=1) == stratified_bootstrap(m, replicates=300, seed=1)


def test_bootstrap_interval_holds_the_point_and_shrinks_with_episodes():
    rng = np.random.default_rng(2)
    few = [(rng.random((3, 10)) < q).astype(float) for q in (0.3, 0.6, 0.8, 0.9)]
    many = [(rng.random((3, 400)) < q).astype(float) for q in (0.3, 0.6, 0.8, 0.9)]
    p1, lo1, hi1 = stratified_bootstrap(few, replicates=400)
    p2, lo2, hi2 = stratified_bootstrap(many, replicates=400)
    assert lo1 <= p1 <= hi1 and lo2 <= p2 <= hi2
    assert hi2 - lo2 < hi1 - lo1
    assert p2 == pytest.approx(point_iqm(many))


def test_bootstrap_refuses_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        stratified_bootstrap([np.ones(3)])
    with pytest.raises(ValueError, match="empty"):
        stratified_bootstrap([])


def test_performance_profile_known_answer():
    m = [np.array([[1.0, 1.0]]), np.array([[0.0, 1.0]]), np.array([[0.0, 0.0]])]  # scores 1, 0.5, 0
    np.testing.assert_allclose(performance_profile(m, np.array([-0.1, 0.0, 0.5, 0.75, 1.0])),
                               [1.0, 2 / 3, 1 / 3, 1 / 3, 0.0])


def test_probability_of_improvement_known_answers():
    one, zero = [np.ones((2, 5))], [np.zeros((3, 5))]
    assert probability_of_improvement(one, zero, replicates=100)[0] == 1.0
    assert probability_of_improvement(zero, one, replicates=100)[0] == 0.0
    assert probability_of_improvement(one, one, replicates=100) == (0.5, 0.5, 0.5)
    # two tasks: X wins the first (runs 1 vs 0), ties the second: (1 + 0.5) / 2
    x = [np.array([[1.0]]), np.array([[1.0]])]
    y = [np.array([[0.0]]), np.array([[1.0]])]
    assert probability_of_improvement(x, y, replicates=50)[0] == 0.75
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(x, y[:1])


def test_restricted_mean_counts_failures_at_the_horizon():
    t = np.array([10.0, np.nan, 30.0, 200.0])
    assert restricted_mean_time(t, 120.0) == pytest.approx((10 + 120 + 30 + 120) / 4)
    assert math.isnan(restricted_mean_time(np.array([]), 120.0))


def test_median_interval():
    m, lo, hi = median_interval(np.array([3.0, 3.0, 3.0, np.nan]))
    assert (m, lo, hi) == (3.0, 3.0, 3.0)
    m, lo, hi = median_interval(np.arange(101.0))
    assert m == 50.0 and lo < 50.0 < hi and hi - lo < 30
    assert all(math.isnan(v) for v in median_interval(np.array([np.nan])))
