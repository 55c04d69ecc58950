"""Small-sample statistics of success rates (``enclosing_env.stats``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enclosing_env.stats import ALPHA, fisher_exact, wilson_interval


def _table(draw_n: int = 60):
    return st.integers(0, draw_n).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n)))


def test_fisher_exact_by_hand() -> None:
    # 38/40 against 40/40: the two tables as extreme are x = 38 (p = 0.2468) and x = 40 (0.2468)
    # of the hypergeometric law with 78 successes among 80; their sum is the p-value
    p38 = math.comb(40, 38) * math.comb(40, 40) / math.comb(80, 78)
    assert fisher_exact(38, 40, 40, 40) == pytest.approx(2 * p38, rel=1e-12)
    assert fisher_exact(38, 40, 40, 40) == pytest.approx(0.4936708860759, rel=1e-10)
    # Fisher's tea-tasting table, 3 of 4 against 1 of 4: p = 0.4857 (two-sided)
    assert fisher_exact(3, 4, 1, 4) == pytest.approx(34 / 70, rel=1e-12)
    assert fisher_exact(0, 40, 40, 40) < 1e-20
    assert fisher_exact(0, 40, 0, 40) == 1.0 and fisher_exact(5, 9, 0, 0) == 1.0


def test_fisher_exact_matches_scipy() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    for k1, n1, k2, n2 in ((38, 40, 40, 40), (3, 10, 9, 10), (195, 200, 197, 200), (0, 5, 5, 5), (12, 40, 3, 17),
                           (177, 200, 193, 200), (1, 1, 0, 1)):
        want = scipy_stats.fisher_exact([[k1, n1 - k1], [k2, n2 - k2]]).pvalue
        assert fisher_exact(k1, n1, k2, n2) == pytest.approx(want, rel=1e-9), (k1, n1, k2, n2)


@settings(max_examples=200, deadline=None)
@given(_table(), _table())
def test_fisher_exact_is_a_symmetric_p_value(a, b) -> None:
    p = fisher_exact(a[0], a[1], b[0], b[1])
    assert 0.0 < p <= 1.0
    assert p == pytest.approx(fisher_exact(b[0], b[1], a[0], a[1]), rel=1e-9)  # the samples swapped
    # successes and failures swapped: the same table read the other way
    assert p == pytest.approx(fisher_exact(a[1] - a[0], a[1], b[1] - b[0], b[1]), rel=1e-9)
    if a[1] and b[1] and a[0] * b[1] == b[0] * a[1]:
        assert p == pytest.approx(1.0)  # equal rates are never told apart


def test_fisher_exact_tells_a_real_difference_from_chance() -> None:
    assert fisher_exact(195, 200, 197, 200) >= ALPHA  # 97.5 % against 98.5 % out of 200: chance
    assert fisher_exact(30, 40, 40, 40) < ALPHA        # 75 % against 100 % out of 40: not


@settings(max_examples=200, deadline=None)
@given(_table(500))
def test_wilson_interval_holds_the_rate(t) -> None:
    k, n = t
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= hi <= 1.0
    if n:
        assert lo <= k / n <= hi
        lo99, hi99 = wilson_interval(k, n, z=2.5758293035489)
        assert lo99 <= lo + 1e-12 and hi - 1e-12 <= hi99  # a surer interval is wider


def test_wilson_interval_by_hand() -> None:
    lo, hi = wilson_interval(38, 40)
    # centre (p + z²/2n)/(1 + z²/n), half-width z·sqrt(p(1−p)/n + z²/4n²)/(1 + z²/n)
    z = 1.959963984540054
    c = (0.95 + z * z / 80) / (1 + z * z / 40)
    h = z * math.sqrt(0.95 * 0.05 / 40 + z * z / 6400) / (1 + z * z / 40)
    assert (lo, hi) == pytest.approx((c - h, c + h), rel=1e-12)
    assert (lo, hi) == pytest.approx((0.8350, 0.9862), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(40, 40)[1] == 1.0 and wilson_interval(0, 40)[0] == 0.0


@pytest.mark.parametrize("args, name", [((41, 40, 1, 2), "k1=41"), ((-1, 40, 1, 2), "k1=-1"),
                                        ((1, 2, 1.5, 2), "k2=1.5"), ((1, 2, 1, True), "k2 episodes=True")])
def test_fisher_exact_refuses_bad_counts(args, name) -> None:
    with pytest.raises(ValueError, match=name):
        fisher_exact(*args)


def test_wilson_interval_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="k=3"):
        wilson_interval(3, 2)
    with pytest.raises(ValueError, match="z=-1"):
        wilson_interval(1, 2, z=-1.0)


def test_counts_may_be_numpy_integers_but_not_bools_or_floats() -> None:
    assert fisher_exact(np.int64(38), 40, np.int32(40), np.uint8(40)) == fisher_exact(38, 40, 40, 40)
    assert wilson_interval(np.int64(3), np.int16(10)) == wilson_interval(3, 10)
    for bad in (True, np.bool_(True), 38.0, np.float64(38.0)):
        with pytest.raises(ValueError, match="k1=.* is invalid"):
            fisher_exact(bad, 40, 40, 40)
        with pytest.raises(ValueError, match="k episodes=.* is invalid"):
            wilson_interval(0, bad)


@pytest.mark.parametrize("k, n", [(10, 10), (0, 10), (1, 1), (0, 1), (40, 40), (7, 7), (3, 10)])
def test_the_interval_always_holds_the_observed_rate(k, n) -> None:
    lo, hi = wilson_interval(k, n)
    assert lo <= k / n <= hi     # (10, 10): the formula's upper end is 0.9999999999999999 by round-off
    assert 0.0 <= lo and hi <= 1.0
