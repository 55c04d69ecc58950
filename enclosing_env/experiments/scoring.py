"""The protocol's statistics (docs/protocol.md, "Measurement and statistics").

Per task, rates carry a Wilson 95 % interval (``stats.wilson_interval``), pooled over an entry's
runs. Across tasks, after Agarwal et al. (2021, the ``rliable`` package; written here in numpy,
so the core install needs no SciPy, and tested against hand-computed answers):

* ``iqm``: the interquartile mean of the (run, task) scores: the mean of the middle half, after
  ``scipy.stats.trim_mean(x, 0.25)`` (``int(0.25·N)`` scores cut from each end);
* ``stratified_bootstrap``: its 95 % interval. Each replicate resamples, within every task (the
  strata), the entry's runs with replacement and then each chosen run's episodes with
  replacement (so a single-run entry still has the episodes' uncertainty);
* ``performance_profile``: the share of (run, task) scores above each threshold τ;
* ``probability_of_improvement``: P(X > Y), over tasks, of a run of entry X scoring above a run
  of entry Y on the same task (ties count a half), with its bootstrap interval.

A *score matrix* is a list, one item per task, of 2-D boolean (or 0/1) arrays (runs, episodes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: Bootstrap replicates and the generator seed of every published interval (reproducible figures).
REPLICATES = 2000
BOOTSTRAP_SEED = 0

Scores = Sequence[np.ndarray]  # per task: (runs, episodes) of 0/1


def _check(scores: Scores) -> list[np.ndarray]:
    out = []
    for i, s in enumerate(scores):
        a = np.asarray(s, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
            raise ValueError(f"scores[{i}] has shape {a.shape}: must be (runs >= 1, episodes >= 1)")
        out.append(a)
    if not out:
        raise ValueError("scores is empty: give at least one task")
    return out


def iqm(x: np.ndarray) -> float:
    """Interquartile mean of the values of ``x`` (flattened): the mean after cutting
    ``int(0.25·N)`` values from each end of the sorted values (``scipy.stats.trim_mean(x, 0.25)``)."""
    v = np.sort(np.asarray(x, dtype=np.float64).ravel())
    if v.size == 0:
        raise ValueError("iqm of no values")
    k = int(0.25 * v.size)
    return float(v[k:v.size - k].mean())


def run_scores(scores: Scores) -> np.ndarray:
    """The (run, task) scores of a score matrix, flattened: each run's mean over its episodes."""
    return np.concatenate([a.mean(axis=1) for a in _check(scores)])


def point_iqm(scores: Scores) -> float:
    return iqm(run_scores(scores))


def _resample(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One stratum's replicate: runs with replacement, then each chosen run's episodes."""
    runs, eps = a.shape
    chosen = a[rng.integers(0, runs, size=runs)]
    idx = rng.integers(0, eps, size=(runs, eps))
    return np.take_along_axis(chosen, idx, axis=1).mean(axis=1)


def stratified_bootstrap(scores: Scores, replicates: int = REPLICATES, seed: int = BOOTSTRAP_SEED,
                         level: float = 0.95) -> tuple[float, float, float]:
    """(IQM, lower, upper): the IQM of the run scores and its percentile bootstrap interval."""
    mats = _check(scores)
    rng = np.random.default_rng(seed)
    reps = np.empty(int(replicates))
    for r in range(reps.size):
        reps[r] = iqm(np.concatenate([_resample(a, rng) for a in mats]))
    lo, hi = np.percentile(reps, [50 * (1 - level), 50 * (1 + level)])
    return point_iqm(mats), float(lo), float(hi)


def performance_profile(scores: Scores, taus: np.ndarray) -> np.ndarray:
    """The share of (run, task) scores strictly above each τ of ``taus`` (rliable's convention)."""
    s = run_scores(scores)
    return np.array([(s > t).mean() for t in np.asarray(taus, dtype=np.float64)])


def _poi(x: Sequence[np.ndarray], y: Sequence[np.ndarray]) -> float:
    per_task = []
    for a, b in zip(x, y):
        diff = a[:, None] - b[None, :]
        per_task.append(float((diff > 0).mean() + 0.5 * (diff == 0).mean()))
    return float(np.mean(per_task))


def probability_of_improvement(x: Scores, y: Scores, replicates: int = REPLICATES, seed: int = BOOTSTRAP_SEED,
                               level: float = 0.95) -> tuple[float, float, float]:
    """(P(X > Y), lower, upper) over the tasks both score matrices cover, in the same order."""
    xs, ys = _check(x), _check(y)
    if len(xs) != len(ys):
        raise ValueError(f"x has {len(xs)} tasks and y {len(ys)}: compare entries on the same tasks")
    point = _poi([a.mean(axis=1) for a in xs], [b.mean(axis=1) for b in ys])
    rng = np.random.default_rng(seed)
    reps = np.empty(int(replicates))
    for r in range(reps.size):
        reps[r] = _poi([_resample(a, rng) for a in xs], [_resample(b, rng) for b in ys])
    lo, hi = np.percentile(reps, [50 * (1 - level), 50 * (1 + level)])
    return point, float(lo), float(hi)


def restricted_mean_time(times: np.ndarray, horizon: float) -> float:
    """The mean convergence time with every failure (NaN) counted at ``horizon``: a censored
    measure that tells a slow law (large, finite) from a failing one (the horizon)."""
    t = np.asarray(times, dtype=np.float64)
    if t.size == 0:
        return math.nan
    return float(np.where(np.isnan(t), horizon, np.minimum(t, horizon)).mean())


def median_interval(x: np.ndarray, replicates: int = REPLICATES, seed: int = BOOTSTRAP_SEED,
                    level: float = 0.95) -> tuple[float, float, float]:
    """(median, lower, upper) of the finite values of ``x``, with a percentile bootstrap
    interval (all NaN when there are none)."""
    v = np.asarray(x, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    reps = np.median(v[rng.integers(0, v.size, size=(int(replicates), v.size))], axis=1)
    lo, hi = np.percentile(reps, [50 * (1 - level), 50 * (1 + level)])
    return float(np.median(v)), float(lo), float(hi)
