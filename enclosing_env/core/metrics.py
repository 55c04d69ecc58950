"""Comparison metrics (docs/metrics.md): spacing and orbit errors, formation-holds, convergence time,
minimum pairwise distance. Batched over a leading axis; computed per step, so long episodes
never need their trajectories stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .jit import PI, TWO_PI, inline, kernel, pick, prange, wrap
from .records import fast_record
from .sensing import Measurements, _stable_sort


@fast_record
@dataclass(frozen=True)
class TeamMetrics:
    """Episode-level quantities at one instant, each (B,)."""

    spacing_error: np.ndarray      # e_ψ = max over robots in range of |ψ⁻_i − 2π/n| (2π if none)
    y_error: np.ndarray            # max_i |y_e|
    theta_error: np.ndarray        # max_i |θ_e|
    all_in_range: np.ndarray       # every robot in D0 \ Z0
    holds: np.ndarray              # formation holds at tolerance tol
    holds_fine: np.ndarray         # ... at tol_fine
    min_distance: np.ndarray       # minimum pairwise distance (inf when n = 1)


# The empty mask passed where no mask applies (``masked`` False: every robot counts). Writable,
# like the masks callers pass, so both calls share one compiled specialisation; nothing writes it.
_NO_MASK = np.ones((1, 0), dtype=np.bool_)


@inline
def _max(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates)."""
    return a if (a >= b or a != a) else b


# ------------------------------------------------------------------ spacing, orbit errors, holds
@inline
def _spacing_error_row(psi_minus: np.ndarray, has: np.ndarray, in_range: np.ndarray, alive: np.ndarray,
                       masked: bool, spacing: float) -> float:
    """e_ψ = max over the robots in range (and alive, if ``masked``) of |ψ⁻_i − spacing|, where a
    robot alone in range counts ψ⁻ = 2π (``reward.effective_psi_minus``); 2π when none is in range."""
    worst = 0.0
    anyone = False
    for i in range(psi_minus.shape[0]):
        if in_range[i] and (not masked or alive[i]):
            eff = psi_minus[i] if has[i] else TWO_PI
            worst = _max(worst, abs(eff - spacing))
            anyone = True
    return worst if anyone else TWO_PI


@inline
def _formation_holds(e_psi: float, e_y: float, e_theta: float, all_in_range: bool, tol: float) -> bool:
    """All robots in range and all three errors below ``tol`` (docs/metrics.md)."""
    return all_in_range and e_psi < tol and e_y < tol and e_theta < tol


class TeamParams(NamedTuple):
    """What the team's metrics need of the configuration."""

    n_agents: int
    tol: float          # the formation-holds tolerance
    tol_fine: float     # ... and the fine one


class TeamInputs(NamedTuple):
    """The measurements the team's metrics read, each (B, n) (``sensing.SenseRows`` has the
    same fields and serves as well)."""

    psi_minus: np.ndarray
    has_neighbour: np.ndarray
    in_range: np.ndarray
    y_e: np.ndarray
    theta_e: np.ndarray


@inline
def _team_row(m: TeamInputs, b: int, alive: np.ndarray, masked: bool,
              p: TeamParams) -> tuple[float, float, float, bool, bool, bool]:
    """(e_ψ, e_y, e_θ, all in range, holds at tol, holds at tol_fine) of environment b
    (``alive``: its row).

    ``masked``: over the alive robots only, e_ψ against 2π/n_alive, "all in range" meaning every
    alive robot (and at least one alive); else over every robot against 2π/n_agents.
    """
    psi_minus, has, in_range, y_e, theta_e = m.psi_minus[b], m.has_neighbour[b], m.in_range[b], m.y_e[b], m.theta_e[b]
    n = psi_minus.shape[0]
    e_y = 0.0
    e_theta = 0.0
    all_in = True
    n_alive = 0
    for i in range(n):
        if not masked or alive[i]:
            e_y = _max(e_y, abs(y_e[i]))
            e_theta = _max(e_theta, abs(theta_e[i]))
            all_in = all_in and in_range[i]
            n_alive += 1
    if masked:
        spacing = TWO_PI / max(n_alive, 1)
        all_in = all_in and n_alive > 0
    else:
        spacing = TWO_PI / p.n_agents
    e_psi = _spacing_error_row(psi_minus, has, in_range, alive, masked, spacing)
    return (e_psi, e_y, e_theta, all_in, _formation_holds(e_psi, e_y, e_theta, all_in, p.tol),
            _formation_holds(e_psi, e_y, e_theta, all_in, p.tol_fine))


@kernel
def _spacing_error_kernel(psi_minus, has, in_range, spacing):  # pragma: no cover - compiled
    B = psi_minus.shape[0]
    out = np.empty(B)
    for b in prange(B):
        out[b] = _spacing_error_row(psi_minus[b], has[b], in_range[b], _NO_MASK[0], False, spacing)
    return out


@kernel
def _formation_holds_kernel(e_psi, e_y, e_theta, all_in_range, tol, out):  # pragma: no cover - compiled
    for k in prange(out.shape[0]):
        out[k] = _formation_holds(e_psi[k], e_y[k], e_theta[k], all_in_range[k], tol)


@kernel
def _team_kernel(m, alive, masked, p):  # pragma: no cover - compiled
    B = m.psi_minus.shape[0]
    if masked:  # the alive variant only when someone has failed somewhere in the batch
        masked = False
        for b in range(B):
            for i in range(alive.shape[1]):
                if not alive[b, i]:
                    masked = True
    F = np.empty((3, B))
    Bo = np.empty((3, B), dtype=np.bool_)
    for b in prange(B):
        F[0, b], F[1, b], F[2, b], Bo[0, b], Bo[1, b], Bo[2, b] = _team_row(m, b, alive[pick(b, masked)], masked, p)
    return F, Bo


def spacing_error(m: Measurements, n_agents: int) -> np.ndarray:
    """e_ψ = max over robots in range of |ψ⁻_i − 2π/n|; 2π when no robot is in range."""
    return _spacing_error_kernel(m.sep.psi_minus, m.sep.has_neighbour, m.in_range, 2.0 * np.pi / n_agents)


def formation_holds(e_psi: np.ndarray, e_y: np.ndarray, e_theta: np.ndarray,
                    all_in_range: np.ndarray, tol: float) -> np.ndarray:
    """All robots in range and all three errors below ``tol`` (docs/metrics.md)."""
    e_psi, e_y, e_theta, allin = np.broadcast_arrays(np.asarray(e_psi, np.float64), np.asarray(e_y, np.float64),
                                                     np.asarray(e_theta, np.float64), np.asarray(all_in_range, bool))
    out = np.empty(e_psi.shape, dtype=np.bool_)
    _formation_holds_kernel(e_psi.reshape(-1), e_y.reshape(-1), e_theta.reshape(-1), allin.reshape(-1), float(tol),
                            out.reshape(-1))
    return out


# ------------------------------------------------------------------ distances between robots
#: Up to this many robots every pair; beyond, a sweep in x order.
_ALL_PAIRS_MAX_N = 32


@inline
def _pair_min_update(dx: float, dy: float, best: float, best2: float) -> tuple[float, float]:
    """Fold the pair (dx, dy) into (best = the smallest hypot so far, best2 = the smallest
    dx² + dy² so far). hypot (slow) is evaluated only for pairs whose squared distance is within
    a 1e-12 relative margin of the smallest so far: the pair with the smallest hypot has a
    squared distance within a few ulps of the smallest one (each is accurate to ~2 ulps), unless
    the squares under- or overflow (then hypot settles it). NaN propagates as in ``np.minimum``."""
    d2 = dx * dx + dy * dy
    if d2 <= best2 * (1.0 + 1e-12) or not (d2 > 1e-280 and d2 < 1e280):
        h = np.hypot(dx, dy)
        if h < best or h != h:
            if best == best:  # a NaN stays
                best = h
        if d2 < best2:
            best2 = d2
    return best, best2


@inline
def _min_distance_row(pos: np.ndarray, present: np.ndarray, masked: bool) -> float:
    """min over pairs of (present, if ``masked``) robots of d_ij = hypot(x_j − x_i, y_j − y_i);
    inf with fewer than two. Exact. Small teams: every pair. Larger ones: a sweep over the robots
    sorted by x, each paired with the following ones while they are closer in x than the best
    distance so far (further ones can only be further apart)."""
    n = pos.shape[0]
    best = np.inf
    best2 = np.inf
    if n <= _ALL_PAIRS_MAX_N:
        for i in range(n):
            if masked and not present[i]:
                continue
            for j in range(i + 1, n):
                if masked and not present[j]:
                    continue
                best, best2 = _pair_min_update(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], best, best2)
        return best
    m = 0
    keep = np.empty(n, dtype=np.int64)
    for i in range(n):
        if not masked or present[i]:
            keep[m] = i
            m += 1
    x = np.empty(m)
    y = np.empty(m)
    for k in range(m):
        x[k] = pos[keep[k], 0]
        y[k] = pos[keep[k], 1]
        if x[k] != x[k] or y[k] != y[k]:
            return np.nan
    # the project's own stable sort, not np.argsort: numba's quicksort costs seconds of compiling
    # (the sweep's minimum does not depend on how ties in x are ordered)
    order = np.empty(m, dtype=np.int64)
    for k in range(m):
        order[k] = k
    _stable_sort(order, m, x, np.empty(m, dtype=np.int64))
    for a in range(m):
        i = order[a]
        for c in range(a + 1, m):
            j = order[c]
            dx = x[j] - x[i]  # ≥ 0
            if not dx < best:
                break
            best, best2 = _pair_min_update(dx, y[j] - y[i], best, best2)
    return best


@kernel
def _min_distance_kernel(pos, present, masked):  # pragma: no cover - compiled
    B = pos.shape[0]
    out = np.empty(B)
    for b in prange(B):
        out[b] = _min_distance_row(pos[b], present[pick(b, masked)], masked)
    return out


def min_pairwise_distance(pos: np.ndarray, present: np.ndarray | None = None) -> np.ndarray:
    """Minimum distance over pairs of robots, positions (B, n, 2) → (B,). Exact.

    ``present`` (B, n): only pairs of present robots count (a vanished robot is gone); inf where
    fewer than two are present. None: every robot. Small teams: every pair; larger ones (n > 32):
    a sweep over the robots sorted by x (``_min_distance_row``), near O(n log n) for spread-out
    robots. Both give the same bits: a pair's distance is hypot(|Δx|, |Δy|) whichever robot
    comes first (IEEE subtraction is sign-symmetric).
    """
    pos = np.ascontiguousarray(pos)  # one compiled layout: callers pass views such as robots[..., :2]
    if present is None:
        return _min_distance_kernel(pos, _NO_MASK, False)
    return _min_distance_kernel(pos, present, True)


@inline
def _close_pairs_row(pos: np.ndarray, distance: float, present: np.ndarray, masked: bool,
                     out: np.ndarray) -> None:
    """d_ij < distance for each pair i < j (both present, if ``masked``), in ``np.triu_indices``
    order, of one environment."""
    n = pos.shape[0]
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            out[k] = (np.hypot(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]) < distance
                      and (not masked or (present[i] and present[j])))
            k += 1


@kernel
def _close_pairs_kernel(pos, distance, present, masked):  # pragma: no cover - compiled
    B, n = pos.shape[0], pos.shape[1]
    out = np.empty((B, n * (n - 1) // 2), dtype=np.bool_)
    for b in prange(B):
        _close_pairs_row(pos[b], distance, present[pick(b, masked)], masked, out[b])
    return out


def close_pairs(pos: np.ndarray, distance: float, present: np.ndarray | None = None) -> np.ndarray:
    """Which pairs of robots are strictly closer than ``distance``: positions (B, n, 2) →
    (B, n(n−1)/2) bool, pairs (i < j) in ``np.triu_indices(n, 1)`` order. O(B·n²); call it
    only for the environments that need it (e.g. where ``min_pairwise_distance < distance``).
    ``present`` (B, n): pairs with a vanished robot never count.
    """
    lead, n = pos.shape[:-2], pos.shape[-2]
    p = pos.reshape(-1, n, 2)
    if present is None:
        out = _close_pairs_kernel(p, float(distance), _NO_MASK, False)
    else:
        out = _close_pairs_kernel(p, float(distance), np.broadcast_to(present, lead + (n,)).reshape(-1, n), True)
    return out.reshape(lead + (n * (n - 1) // 2,))


# ------------------------------------------------------------------ the team
def team_metrics(m: Measurements, pos: np.ndarray, n_agents: int, tol: float,
                 tol_fine: float, alive: np.ndarray | None = None,
                 min_distance: np.ndarray | None = None) -> TeamMetrics:
    """All of the per-instant quantities of docs/metrics.md (``_team_row`` per environment).

    With failures, ``alive`` (B, n) marks the team that must form: errors are taken over alive
    robots only, against 2π/n_alive, and "all in range" means every alive robot (docs/world_models.md).
    ``min_distance`` (B,): a precomputed minimum pairwise distance (the step's, at physics
    resolution); None: computed from ``pos`` at this instant.
    """
    md = min_pairwise_distance(pos) if min_distance is None else min_distance
    sep = m.sep
    F, Bo = _team_kernel(TeamInputs(sep.psi_minus, sep.has_neighbour, m.in_range, m.y_e, m.theta_e),
                         _NO_MASK if alive is None else alive, alive is not None,
                         TeamParams(int(n_agents), float(tol), float(tol_fine)))
    return TeamMetrics(F[0], F[1], F[2], Bo[0], Bo[1], Bo[2], md)


# ------------------------------------------------------------------ θ_e in the target's frame
@inline
def _target_frame_heading_error_row(phi: np.ndarray, theta_e: np.ndarray, heading: np.ndarray, speed: np.ndarray,
                                    vx: float, vy: float, out: np.ndarray) -> None:
    """θ_e in the target's frame, one environment: wrap(atan2(w) − (φ_i − π/2)) with the
    relative velocity w = v_i·(cos θ_i, sin θ_i) − v_T; the heading-based θ_e where v_T = 0 or w = 0."""
    still = vx == 0.0 and vy == 0.0
    for i in range(phi.shape[0]):
        wx = speed[i] * math.cos(heading[i]) - vx
        wy = speed[i] * math.sin(heading[i]) - vy
        if still or (wx == 0.0 and wy == 0.0):
            out[i] = theta_e[i]
        else:
            out[i] = wrap(math.atan2(wy, wx) - (phi[i] - 0.5 * PI))


@kernel
def _target_frame_kernel(phi, theta_e, heading, speed, target_vel):  # pragma: no cover - compiled
    B, n = phi.shape
    out = np.empty((B, n))
    for b in prange(B):
        _target_frame_heading_error_row(phi[b], theta_e[b], heading[b], speed[b], target_vel[b, 0],
                                        target_vel[b, 1], out[b])
    return out


def target_frame_heading_error(m: Measurements, heading: np.ndarray, speed: np.ndarray,
                               target_vel: np.ndarray) -> np.ndarray:
    """θ_e in the target's frame (docs/world_models.md): the angle from the clockwise tangent to the robot's
    velocity relative to the target, v_i·(cos θ_i, sin θ_i) − v_T; (B, n).

    Equals the heading-based θ_e of ``orbit_errors`` wherever v_T = 0 (returned as is, bit for
    bit, when the target is still in every environment), and where the relative velocity is 0.
    """
    if not target_vel.any():
        return m.theta_e
    speed = np.asarray(speed, dtype=np.float64)
    if speed.shape != m.phi.shape:
        speed = np.broadcast_to(speed, m.phi.shape)
    # contiguous inputs: one compiled specialisation (views and broadcasts would each add one)
    return _target_frame_kernel(m.phi, m.theta_e, np.ascontiguousarray(heading), np.ascontiguousarray(speed),
                                target_vel)


def convergence_time(holds: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Earliest time after which the formation holds until the end (NaN if it never settles).

    ``holds`` (T, …) sampled at ``times`` (T,). If it holds at the last sample, the answer is
    the time of the first sample of the final unbroken run of True.
    """
    holds = np.asarray(holds, dtype=bool)
    T = holds.shape[0]
    idx = np.arange(T).reshape((T,) + (1,) * (holds.ndim - 1))
    last_fail = np.max(np.where(~holds, idx, -1), axis=0)
    start = np.minimum(last_fail + 1, T - 1)
    return np.where(holds[-1], np.asarray(times)[start], np.nan)


class ConvergenceTracker:
    """Incremental ``convergence_time``: feed (holds, t) each step, read ``result()`` at the end."""

    def __init__(self, batch: int) -> None:
        self.since = np.full(batch, np.nan)
        self._prev = np.zeros(batch, dtype=bool)

    def update(self, holds: np.ndarray, t: float) -> None:
        self.since = np.where(holds, np.where(self._prev, self.since, t), np.nan)
        self._prev = np.asarray(holds, dtype=bool).copy()

    def result(self) -> np.ndarray:
        """Convergence time per environment (NaN where the formation does not hold now)."""
        return self.since.copy()
