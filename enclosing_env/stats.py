"""Small-sample statistics of success rates: how sure a rate out of a few dozen episodes is, and
whether two controllers' rates differ by more than the episodes' own chance.

A cell of the leaderboard is 40 episodes: one controller at 38/40 and another at 40/40 are not
told apart by those episodes (Fisher's exact test, p = 0.49). ``fisher_exact`` gives that p-value,
``wilson_interval`` the interval a rate lies in. Pure Python (``math.lgamma``): exact for any
count, no SciPy in the core install.
"""

from __future__ import annotations

import math
import numbers

#: A two-sided p-value at or above this: the two rates are not told apart (a tie).
ALPHA = 0.05
#: The standard normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054


def _check_count(name: str, k: int, n: int) -> tuple[int, int]:
    """(k, n) as ints: integers >= 0 (numpy's too, which count rows of a table), k <= n. Bools
    and floats are refused: True is no count, and 38.0 is a mean, not a tally."""
    for label, v in ((name, k), (f"{name} episodes", n)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 0:
            raise ValueError(f"{label}={v!r} is invalid: must be a non-negative integer")
    if k > n:
        raise ValueError(f"{name}={k} is invalid: more successes than its {n} episodes")
    return int(k), int(n)


def _log_comb(n: int, k: int) -> float:
    return math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)


def fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of Fisher's exact test that k1 successes of n1 and k2 of n2 come from one
    rate: the probability, under the hypergeometric law of the 2×2 table with its margins fixed,
    of every table at most as likely as the observed one (R's and SciPy's convention, with the
    same relative tolerance of 1e-7 for ties in probability). 1.0 when either sample is empty."""
    k1, n1 = _check_count("k1", k1, n1)
    k2, n2 = _check_count("k2", k2, n2)
    if n1 == 0 or n2 == 0:
        return 1.0
    total, succ = n1 + n2, k1 + k2
    lo, hi = max(0, succ - n2), min(succ, n1)
    norm = _log_comb(total, succ)
    logp = {x: _log_comb(n1, x) + _log_comb(n2, succ - x) - norm for x in range(lo, hi + 1)}
    cut = logp[k1] + math.log1p(1e-7)
    return min(1.0, math.fsum(math.exp(v) for v in logp.values() if v <= cut))


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a rate k/n (default: 95 %); (0, 1) when n = 0."""
    k, n = _check_count("k", k, n)
    if not (isinstance(z, (int, float)) and math.isfinite(z) and z > 0):
        raise ValueError(f"z={z!r} is invalid: must be a finite number > 0")
    if n == 0:
        return 0.0, 1.0
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # The exact interval always holds p (its ends are the roots of a quadratic that is negative at
    # p); in floating point centre ± half can miss it by an ulp (k = n = 10 gives 1 − 2⁻⁵³ as the
    # upper end), so the ends are widened to p where round-off put them on the wrong side.
    return max(0.0, min(centre - half, p)), min(1.0, max(centre + half, p))
