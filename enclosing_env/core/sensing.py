"""Geometry and local measurements (docs/model.md §2; the paper's Sections 2.2 and 3.1).

Each quantity is computed here, once, by one function, and reused by the environment, the
policies, the metrics and the plots:

* ``target_geometry``  — φ_i, d_i0, α_i0
* ``orbit_errors``     — y_e = d_i0 − R, θ_e = wrap(−α_i0 − π/2)
* ``range_flags``      — in D0 (d ≤ 2R) and in range (r0 ≤ d ≤ 2R)
* ``separation_angles``— ψ⁻_i, ψ⁺_i, next- and pre-neighbour, among the *other* robots in range
* ``relay``            — for robots that do not sense the target (finite sensing radius)
* ``nearest_robot``, ``neighbour_offsets`` — the other robots a robot measures
* ``sense``            — all of the above as one ``Measurements`` record

All arrays have a leading batch axis (B, n, …).

Every quantity is written once, as a compiled loop over the robots of one environment in the
paper's symbols (the ``_…_row`` functions, or a scalar function for a per-robot quantity such as
``_geometry``). A ``@kernel`` loops over environments calling it, and the public function
allocates the outputs and calls the kernel once. The row functions take arrays and scalars only
and write into the output rows they are given (scratch rows, where they need them, are passed
in), so a fused step kernel can call them directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from .jit import TWO_PI, angle_mod_2pi_s, inline, kernel, pick, prange, wrap
from .records import fast_record


def angle_mod_2pi(a: np.ndarray) -> np.ndarray:
    """a mod 2π in [0, 2π); a floating-point result of exactly 2π maps to 0 (docs/model.md §2).
    The array form of ``jit.angle_mod_2pi_s`` (the same bits)."""
    r = np.mod(a, TWO_PI)
    return np.where(r >= TWO_PI, 0.0, r)


def target_xy(target: Any) -> tuple[Any, Any]:
    """The target's coordinates, broadcastable against (B, n): a fixed (x, y) pair, or (B, 2)
    positions of a moving target (one per environment)."""
    if isinstance(target, np.ndarray) and target.ndim == 2:
        return target[:, 0:1], target[:, 1:2]
    return target[0], target[1]


@lru_cache(maxsize=64)
def _fixed_target(x: float, y: float) -> np.ndarray:
    return np.array([[x, y]], dtype=np.float64)  # writable (one specialisation with (B, 2)); never written


def _target_array(target: Any) -> np.ndarray:
    """``target`` as a (1, 2) or (B, 2) float64 array: row b (or row 0 for every b) is z0."""
    if isinstance(target, np.ndarray) and target.ndim == 2:
        return target if target.dtype == np.float64 else target.astype(np.float64)
    try:
        return _fixed_target(float(target[0]), float(target[1]))
    except TypeError:  # array-valued coordinates: broadcast against the batch
        return np.ascontiguousarray(np.stack(np.broadcast_arrays(np.asarray(target[0], np.float64).ravel(),
                                                                 np.asarray(target[1], np.float64).ravel()), -1))


# ------------------------------------------------------------------ angles, without fmod
# glibc's fmod costs ~15 ns, more than everything else in a wrap. For the arguments the measurements
# meet (an atan2 minus a wrapped heading, a difference of two rays) it is not needed: for x in
# [−2π, 4π), np.mod(x, 2π) is x + k·2π with k ∈ {−1, 0, 1} (fmod is exact there and equals x, or
# x − 2π for x ≥ 2π by Sterbenz's lemma; numpy then adds 2π to a negative remainder, the same
# rounded addition), and +0.0 for a zero result. Elsewhere these fall back to jit's fmod forms.
# The empty mask passed where no mask applies (``masked`` False: every robot counts). Writable,
# like the masks callers pass, so both calls share one compiled specialisation; nothing writes it.
_NO_MASK = np.ones((1, 0), dtype=np.bool_)


def _mask(mask: np.ndarray | None) -> tuple[np.ndarray, bool]:
    if mask is None:
        return _NO_MASK, False
    return mask, True


# ------------------------------------------------------------------ target geometry
@inline
def _geometry(x: float, y: float, theta: float, tx: float, ty: float) -> tuple[float, float, float]:
    """φ_i = atan2(y − z0_y, x − z0_x), d_i0 and α_i0 = wrap(atan2(z0 − p_i) − θ_i) of one robot;
    α = 0 at d_i0 = 0 (the bearing is undefined there)."""
    dx = x - tx
    dy = y - ty
    d = np.hypot(dx, dy)
    phi = math.atan2(dy, dx)
    alpha = wrap(math.atan2(-dy, -dx) - theta)
    if not d > 0.0:
        alpha = 0.0
    return phi, d, alpha


@inline
def _geometry_row(q: np.ndarray, tx: float, ty: float, phi: np.ndarray, d: np.ndarray,
                  alpha: np.ndarray) -> None:
    """``_geometry`` for the robots q (n, 3) of one environment, into the rows φ, d, α."""
    for i in range(q.shape[0]):
        phi[i], d[i], alpha[i] = _geometry(q[i, 0], q[i, 1], q[i, 2], tx, ty)


@kernel
def _target_geometry_kernel(state, tgt):  # pragma: no cover - compiled
    B, n = state.shape[0], state.shape[1]
    phi = np.empty((B, n))
    d = np.empty((B, n))
    alpha = np.empty((B, n))
    moving = tgt.shape[0] == B and B > 1
    for b in prange(B):
        t = pick(b, moving)
        _geometry_row(state[b], tgt[t, 0], tgt[t, 1], phi[b], d[b], alpha[b])
    return phi, d, alpha


def target_geometry(state: np.ndarray, target: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Polar angle φ_i about the target, distance d_i0 and bearing α_i0 of the target.

    α_i0 = wrap(atan2(z0 − p_i) − θ_i), counter-clockwise from the heading, in [−π, π).
    At d_i0 = 0 the bearing is undefined; it is defined as 0 (and φ as 0) so nothing is NaN.
    ``target``: (x, y), or (B, 2) for one target position per environment.
    """
    return _target_geometry_kernel(state, _target_array(target))


# ------------------------------------------------------------------ orbit errors, range flags
@inline
def _orbit_error(d: float, alpha: float, R: float) -> tuple[float, float]:
    """y_e = d_i0 − R and θ_e = wrap(−α_i0 − π/2) of one robot."""
    return d - R, wrap(-alpha - 0.5 * np.pi)


@inline
def _range_flag(d: float, R: float, r0: float) -> tuple[bool, bool]:
    """(in D0: d ≤ 2R, in range: r0 ≤ d ≤ 2R) of one robot."""
    in_d0 = d <= 2.0 * R
    return in_d0, in_d0 and d >= r0


@kernel
def _orbit_errors_kernel(d, alpha, R, y_e, theta_e):  # pragma: no cover - compiled
    for k in prange(d.shape[0]):
        y_e[k], theta_e[k] = _orbit_error(d[k], alpha[k], R)


@kernel
def _range_flags_kernel(d, R, r0, in_d0, in_rng):  # pragma: no cover - compiled
    for k in prange(d.shape[0]):
        in_d0[k], in_rng[k] = _range_flag(d[k], R, r0)


def orbit_errors(d: np.ndarray, alpha: np.ndarray, R: float) -> tuple[np.ndarray, np.ndarray]:
    """Reduced coordinates of Sec. 3.1: y_e = d_i0 − R, θ_e = wrap(−α_i0 − π/2) ∈ [−π, π).

    This equals the paper's piecewise formula and θ_i − (φ_i − π/2): θ_e = 0 is heading along
    the clockwise tangent, θ_e = +π/2 heading radially outward. Any (equal or broadcastable) shapes.
    """
    d = np.asarray(d, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    if d.shape != alpha.shape:
        d, alpha = np.broadcast_arrays(d, alpha)
    y_e, theta_e = np.empty(d.shape), np.empty(d.shape)
    _orbit_errors_kernel(d.reshape(-1), alpha.reshape(-1), float(R), y_e.reshape(-1), theta_e.reshape(-1))
    return y_e, theta_e


def range_flags(d: np.ndarray, R: float, r0: float) -> tuple[np.ndarray, np.ndarray]:
    """(in D0: d ≤ 2R, in range: r0 ≤ d ≤ 2R). D0 is closed; Z0 (d < r0) is open. Any shape."""
    d = np.asarray(d, dtype=np.float64)
    in_d0, in_rng = np.empty(d.shape, dtype=np.bool_), np.empty(d.shape, dtype=np.bool_)
    _range_flags_kernel(d.reshape(-1), float(R), float(r0), in_d0.reshape(-1), in_rng.reshape(-1))
    return in_d0, in_rng


# ------------------------------------------------------------------ separation angles ψ±
@fast_record
@dataclass(frozen=True)
class Separation:
    """ψ± and the neighbour relation (each (B, n)); unavailable entries are 0 / −1."""

    psi_minus: np.ndarray
    psi_plus: np.ndarray
    has_neighbour: np.ndarray
    next_idx: np.ndarray
    prev_idx: np.ndarray


#: Up to this many robots an insertion sort; beyond, a merge sort (both stable).
_INSERTION_MAX = 32


@inline
def _stable_sort(order: np.ndarray, m: int, key: np.ndarray, work: np.ndarray) -> None:
    """Sort the indices order[:m] by key[index], stably (equal keys keep their order), in place;
    ``work``: scratch of at least m indices."""
    if m <= _INSERTION_MAX:
        for a in range(1, m):
            o = order[a]
            k = key[o]
            c = a - 1
            while c >= 0 and key[order[c]] > k:
                order[c + 1] = order[c]
                c -= 1
            order[c + 1] = o
        return
    src, dst = order, work  # bottom-up merge sort, back and forth between order and work
    in_order = True
    width = 1
    while width < m:
        lo = 0
        while lo < m:
            mid = min(lo + width, m)
            hi = min(lo + 2 * width, m)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                if key[src[j]] < key[src[i]]:
                    dst[k] = src[j]
                    j += 1
                else:
                    dst[k] = src[i]
                    i += 1
                k += 1
            while i < mid:
                dst[k] = src[i]
                i += 1
                k += 1
            while j < hi:
                dst[k] = src[j]
                j += 1
                k += 1
            lo = hi
        src, dst = dst, src
        in_order = not in_order
        width *= 2
    if not in_order:
        for a in range(m):
            order[a] = work[a]


class SeparationRows(NamedTuple):
    """Where ``_separation_row`` writes one environment's ψ± and neighbour relation (n each)."""

    psi_minus: np.ndarray
    psi_plus: np.ndarray
    has: np.ndarray
    nxt: np.ndarray
    prv: np.ndarray


@inline
def _separation_row(phi: np.ndarray, member: np.ndarray, out: SeparationRows, scratch: tuple) -> None:
    """ψ⁻_i, ψ⁺_i, has-neighbour, N_i and P_i of one environment, among the robots with ``member``.

    The rays ang_i = φ_i mod 2π of the members, sorted (stably: ties by robot index), form runs
    of equal angles. A robot whose run has others is tied: ψ⁻ = 0, its next-neighbour the run's
    first robot (the first one's: the second). Otherwise N_i is the first robot of the next run
    (cyclically) and ψ⁻_i = (ang_N − ang_i) mod 2π. With two runs or more, P_i is the last robot
    of the previous run and ψ⁺_i = (ang_i − ang_P) mod 2π; with one run (all on one ray) ψ⁺ = 0
    and P_i is the tie partner. Rows of non-members: 0, False, −1.
    ``scratch``: (ang (n floats), order, work (n indices each)).
    """
    psi_minus, psi_plus, has, nxt, prv = out
    ang, order, work = scratch
    n = phi.shape[0]
    m = 0
    for i in range(n):
        psi_minus[i] = 0.0
        psi_plus[i] = 0.0
        has[i] = False
        nxt[i] = -1
        prv[i] = -1
        if member[i]:
            ang[i] = angle_mod_2pi_s(phi[i])  # −π and π are the same ray
            order[m] = i
            m += 1
    if m < 2:
        return
    _stable_sort(order, m, ang, work)
    several_rays = ang[order[0]] != ang[order[m - 1]]
    start = 0
    while start < m:  # the run of equal rays at sorted places start..end
        end = start
        while end + 1 < m and ang[order[end + 1]] == ang[order[start]]:
            end += 1
        after = order[end + 1] if end + 1 < m else order[0]
        before = order[start - 1] if start >= 1 else order[m - 1]
        for p in range(start, end + 1):
            i = order[p]
            has[i] = True
            if end > start:  # tied: a robot on the same ray is the next-neighbour, ψ⁻ = 0
                partner = order[start + 1] if p == start else order[start]
                nxt[i] = partner
                if not several_rays:
                    prv[i] = partner
            else:
                nxt[i] = after
                psi_minus[i] = angle_mod_2pi_s(ang[after] - ang[i])
            if several_rays:
                prv[i] = before
                psi_plus[i] = angle_mod_2pi_s(ang[i] - ang[before])
        start = end + 1


@kernel
def _separation_kernel(phi, member):  # pragma: no cover - compiled
    B, n = phi.shape
    psi_minus = np.empty((B, n))
    psi_plus = np.empty((B, n))
    has = np.empty((B, n), dtype=np.bool_)
    nxt = np.empty((B, n), dtype=np.int64)
    prv = np.empty((B, n), dtype=np.int64)
    ang = np.empty((B, n))
    order = np.empty((B, n), dtype=np.int64)
    work = np.empty((B, n), dtype=np.int64)
    for b in prange(B):
        _separation_row(phi[b], member[b], SeparationRows(psi_minus[b], psi_plus[b], has[b], nxt[b], prv[b]),
                        (ang[b], order[b], work[b]))
    return psi_minus, psi_plus, has, nxt, prv


def separation_angles(phi: np.ndarray, in_range: np.ndarray) -> Separation:
    """ψ⁻_i = min_j ψ_ij and ψ⁺_i = (2π − max_j ψ_ij) mod 2π over the other robots j in range.

    ψ_ij = (φ_j − φ_i) mod 2π. Computed for robots in range only (elsewhere 0, flag False,
    index −1). O(n log n) by sorting the angles in each environment (``_separation_row``), exact
    under ties: a robot sharing its ray with another has ψ⁻ = 0 (that robot is its
    next-neighbour); its ψ⁺ is the gap back to the nearest distinct ray clockwise, or 0 when
    every robot in range is on its ray.
    """
    return Separation(*_separation_kernel(phi, in_range))


# ------------------------------------------------------------------ relay
@fast_record
@dataclass(frozen=True)
class Relay:
    """What a robot that does not sense the target follows (each (B, n)).

    flag: a sensed robot on a path to the target exists; idx: that robot (−1 if none);
    dist, bearing: its distance and bearing in the follower's frame (0 when flag is False).
    """

    flag: np.ndarray
    idx: np.ndarray
    dist: np.ndarray
    bearing: np.ndarray


@inline
def _bearing(q: np.ndarray, i: int, j: int) -> float:
    """α_ij: bearing of robot j in robot i's frame (Fig. 1), in [−π, π)."""
    return wrap(math.atan2(q[j, 1] - q[i, 1], q[j, 0] - q[i, 0]) - q[i, 2])


@inline
def _distance(q: np.ndarray, i: int, j: int) -> float:
    """d_ij = |p_j − p_i| (the same bits either way round: IEEE subtraction is sign-symmetric)."""
    return np.hypot(q[j, 0] - q[i, 0], q[j, 1] - q[i, 1])


class RelayRows(NamedTuple):
    """Where ``_relay_row`` writes one environment's relays (n each)."""

    flag: np.ndarray
    idx: np.ndarray
    dist: np.ndarray
    bearing: np.ndarray


@inline
def _relay_row(q: np.ndarray, sensed: np.ndarray, member: np.ndarray, masked: bool, sensing_radius: float,
               out: RelayRows, scratch: tuple) -> None:
    """The relay of each robot of one environment that does not sense the target.

    Robots i, j sense each other when d_ij ≤ sensing radius (members only, if ``masked``). Hops
    h_j: 0 for the members that sense the target, else 1 + min over the sensed robots (a
    breadth-first search from them). A member i that does not sense the target follows the
    robot j it senses with h_j = h_i − 1 (the fewest hops); ties go to the nearest, then the
    lowest index. ``scratch``: (hops, queue) (n indices each).
    """
    flag, idx, dist, bearing = out
    hops, queue = scratch
    n = q.shape[0]
    head = 0
    tail = 0
    for i in range(n):
        flag[i] = False
        idx[i] = -1
        dist[i] = 0.0
        bearing[i] = 0.0
        hops[i] = -1  # not reached
        if sensed[i] and (not masked or member[i]):
            hops[i] = 0
            queue[tail] = i
            tail += 1
    if tail == n:
        return
    needed = False
    for i in range(n):
        if not sensed[i] and (not masked or member[i]):
            needed = True
    if not needed or tail == 0:
        return
    while head < tail:  # breadth-first from the robots that sense the target
        j = queue[head]
        head += 1
        for i in range(n):
            if hops[i] < 0 and i != j and (not masked or member[i]) and _distance(q, i, j) <= sensing_radius:
                hops[i] = hops[j] + 1
                queue[tail] = i
                tail += 1
    for i in range(n):
        if hops[i] <= 0:  # senses the target, or no path to it (or not a member)
            continue
        best = np.inf
        follow = -1
        for j in range(n):
            if j != i and hops[j] == hops[i] - 1:
                d_ij = _distance(q, i, j)
                if d_ij <= sensing_radius and d_ij < best:
                    best = d_ij
                    follow = j
        flag[i] = True
        idx[i] = follow
        dist[i] = best
        bearing[i] = _bearing(q, i, follow)


@kernel
def _relay_kernel(state, sensed, member, masked, sensing_radius):  # pragma: no cover - compiled
    B, n = sensed.shape
    flag = np.empty((B, n), dtype=np.bool_)
    idx = np.empty((B, n), dtype=np.int64)
    dist = np.empty((B, n))
    bearing = np.empty((B, n))
    hops = np.empty((B, n), dtype=np.int64)
    queue = np.empty((B, n), dtype=np.int64)
    for b in prange(B):
        _relay_row(state[b], sensed[b], member[pick(b, masked)], masked, sensing_radius,
                   RelayRows(flag[b], idx[b], dist[b], bearing[b]), (hops[b], queue[b]))
    return flag, idx, dist, bearing


def relay(state: np.ndarray, target_sensed: np.ndarray, sensing_radius: float,
          members: np.ndarray | None = None) -> Relay:
    """Relay measurement for robots that do not sense the target (docs/model.md §4, the paper's Sec. 4).

    Robots sense each other within ``sensing_radius``. Hops h_j: 0 for robots that sense the
    target, else 1 + min over sensed robots (breadth-first). A robot that does not sense the
    target follows the sensed robot with the fewest hops; ties go to the nearest.
    ``members`` (B, n): the robots that take part (failed ones do not); None: all.
    """
    member, masked = _mask(members)
    return Relay(*_relay_kernel(state, target_sensed, member, masked, float(sensing_radius)))


# ------------------------------------------------------------------ nearest robot
@fast_record
@dataclass(frozen=True)
class Nearest:
    """The nearest other robot within the sensing radius, as robot i measures it (Fig. 1):
    flag, distance d_ij and bearing α_ij in i's frame (0 when flag is False). Each (B, n)."""

    flag: np.ndarray
    dist: np.ndarray
    bearing: np.ndarray


@inline
def _nearest_row(q: np.ndarray, present: np.ndarray, masked: bool, sensing_radius: float, flag: np.ndarray,
                 dist: np.ndarray, bearing: np.ndarray, nearest: np.ndarray) -> None:
    """Each robot's nearest other robot j with d_ij ≤ sensing radius (present ones only, if
    ``masked``; ties: the lowest index), its distance and bearing; one environment.
    Each pair's distance is computed once. Scratch: ``nearest`` (n indices)."""
    n = q.shape[0]
    for i in range(n):
        dist[i] = np.inf
        nearest[i] = -1
    for i in range(n):
        if masked and not present[i]:
            continue
        for j in range(i + 1, n):  # each robot sees its candidates in increasing index order
            if masked and not present[j]:
                continue
            d_ij = _distance(q, i, j)
            if d_ij <= sensing_radius:
                if d_ij < dist[i]:
                    dist[i] = d_ij
                    nearest[i] = j
                if d_ij < dist[j]:
                    dist[j] = d_ij
                    nearest[j] = i
    for i in range(n):
        j = nearest[i]
        flag[i] = j >= 0
        if j >= 0:
            bearing[i] = _bearing(q, i, j)
        else:
            dist[i] = 0.0
            bearing[i] = 0.0


@kernel
def _nearest_kernel(state, present, masked, sensing_radius):  # pragma: no cover - compiled
    B, n = state.shape[0], state.shape[1]
    flag = np.empty((B, n), dtype=np.bool_)
    dist = np.empty((B, n))
    bearing = np.empty((B, n))
    nearest = np.empty((B, n), dtype=np.int64)
    for b in prange(B):
        _nearest_row(state[b], present[pick(b, masked)], masked, sensing_radius, flag[b], dist[b],
                     bearing[b], nearest[b])
    return flag, dist, bearing


def nearest_robot(state: np.ndarray, sensing_radius: float = np.inf,
                  present: np.ndarray | None = None) -> Nearest:
    """Distance and bearing of each robot's nearest sensed robot. O(n²) pairs: computed only for
    the learner observation ``obs_mode="rl_nn"`` and the proximity reward, never by default.
    ``present`` (B, n): robots that physically exist (a vanished one is no obstacle); None: all."""
    mask, masked = _mask(present)
    return Nearest(*_nearest_kernel(state, mask, masked, float(sensing_radius)))


# ------------------------------------------------------------------ the two angular neighbours
@fast_record
@dataclass(frozen=True)
class Neighbours:
    """Distance d_ij and bearing α_ij (in robot i's frame, Fig. 1) of the two angular neighbours
    that define ψ±: the pre-neighbour P_i (ahead, ψ⁺'s robot) and the next-neighbour N_i
    (behind, ψ⁻'s robot). 0 where the robot has no neighbour. Each (B, n)."""

    ahead_dist: np.ndarray
    ahead_bearing: np.ndarray
    behind_dist: np.ndarray
    behind_bearing: np.ndarray


@inline
def _neighbours_row(q: np.ndarray, has: np.ndarray, nxt: np.ndarray, prv: np.ndarray, ahead_dist: np.ndarray,
                    ahead_bearing: np.ndarray, behind_dist: np.ndarray, behind_bearing: np.ndarray) -> None:
    """d and α of P_i (ahead) and N_i (behind) for each robot of one environment (0 without)."""
    for i in range(q.shape[0]):
        if has[i]:
            ahead_dist[i] = _distance(q, i, prv[i])
            ahead_bearing[i] = _bearing(q, i, prv[i])
            behind_dist[i] = _distance(q, i, nxt[i])
            behind_bearing[i] = _bearing(q, i, nxt[i])
        else:
            ahead_dist[i] = 0.0
            ahead_bearing[i] = 0.0
            behind_dist[i] = 0.0
            behind_bearing[i] = 0.0


@kernel
def _neighbours_kernel(state, has, nxt, prv):  # pragma: no cover - compiled
    B, n = has.shape
    out = np.empty((4, B, n))
    for b in prange(B):
        _neighbours_row(state[b], has[b], nxt[b], prv[b], out[0, b], out[1, b], out[2, b], out[3, b])
    return out


def neighbour_offsets(state: np.ndarray, sep: Separation) -> Neighbours:
    """The measurements of the neighbours behind ψ±: O(n) gathers of the robots ``sep`` names."""
    return Neighbours(*_neighbours_kernel(state, sep.has_neighbour, sep.next_idx, sep.prev_idx))


# ------------------------------------------------------------------ everything at once
@fast_record
@dataclass(frozen=True)
class Measurements:
    """Everything a robot can measure, plus the truth the env and metrics use. Each (B, n)."""

    phi: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    y_e: np.ndarray
    theta_e: np.ndarray
    in_d0: np.ndarray
    in_range: np.ndarray
    target_sensed: np.ndarray
    sep: Separation
    relay: Relay
    nearest: Nearest | None = None  # computed on request (sense(..., nearest=True))
    neighbours: Neighbours | None = None  # computed on request (sense(..., neighbours=True))

    @property
    def psi_minus(self) -> np.ndarray:
        return self.sep.psi_minus

    @property
    def psi_plus(self) -> np.ndarray:
        return self.sep.psi_plus

    @property
    def has_neighbour(self) -> np.ndarray:
        return self.sep.has_neighbour


class SenseParams(NamedTuple):
    """What sensing needs of the configuration."""

    R: float                # the desired orbit radius
    r0: float               # the radius of the forbidden zone Z0
    sensing_radius: float   # robots and the target are sensed within it
    nearest: bool           # also measure each robot's nearest robot (O(n²))
    neighbours: bool        # also measure the two angular neighbours


class Roles(NamedTuple):
    """Who takes part: masks (B, n), or the empty (1, 0) mask where every robot does."""

    members: np.ndarray     # in the neighbour sets and relays (read only where ``masked``)
    masked: bool
    present: np.ndarray     # physically there: obstacles for the nearest robot (only where ``pmasked``)
    pmasked: bool


class SenseRows(NamedTuple):
    """``sense``'s output for the batch, each (B, n): views of three packed buffers (floats,
    booleans, indices) allocated at once, in this field order (``_sense_rows`` and
    ``sense_rows`` are the one place that maps planes to names). Made once per kernel call:
    row functions take it with an environment index b (a record of per-environment views made
    inside the loop over environments costs the step a third of its time)."""

    phi: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    y_e: np.ndarray
    theta_e: np.ndarray
    psi_minus: np.ndarray
    psi_plus: np.ndarray
    relay_dist: np.ndarray
    relay_bearing: np.ndarray
    nearest_dist: np.ndarray        # also the angle scratch of the separation (written after it)
    nearest_bearing: np.ndarray
    ahead_dist: np.ndarray
    ahead_bearing: np.ndarray
    behind_dist: np.ndarray
    behind_bearing: np.ndarray
    in_d0: np.ndarray
    in_range: np.ndarray
    target_sensed: np.ndarray
    has_neighbour: np.ndarray
    relay: np.ndarray
    nearest: np.ndarray
    member: np.ndarray              # scratch: who is in the separation's set
    next_idx: np.ndarray
    prev_idx: np.ndarray
    relay_idx: np.ndarray
    order: np.ndarray               # scratch rows from here on
    work: np.ndarray
    hops: np.ndarray
    queue: np.ndarray
    nearest_idx: np.ndarray


F_PLANES, B_PLANES, I_PLANES = 15, 7, 8  # SenseRows' float, boolean and index fields, in that order


@inline
def _sense_rows(F: np.ndarray, Bo: np.ndarray, I: np.ndarray) -> SenseRows:
    """The named views of the packed buffers F (15, B, n), Bo (7, B, n), I (8, B, n)."""
    return SenseRows(F[0], F[1], F[2], F[3], F[4], F[5], F[6], F[7], F[8], F[9], F[10], F[11], F[12], F[13], F[14],
                     Bo[0], Bo[1], Bo[2], Bo[3], Bo[4], Bo[5], Bo[6],
                     I[0], I[1], I[2], I[3], I[4], I[5], I[6], I[7])


def sense_rows(F: np.ndarray, Bo: np.ndarray, I: np.ndarray) -> SenseRows:
    """``_sense_rows`` in Python."""
    return SenseRows._make((*F, *Bo, *I))


@inline
def _sense_envs(state: np.ndarray, tgt: np.ndarray, p: SenseParams, who: Roles, r: SenseRows) -> None:
    """``sense`` for every environment: robots ``state`` (B, n, 3), the target ``tgt`` (1, 2)
    or (B, 2) (row b, or row 0 for every b), into r. One loop over the environments here, the
    record passed in once: a record of 30 arrays passed to a function per environment costs
    numba a reference count per array and environment, a third of the ideal world's step."""
    B, n = state.shape[0], state.shape[1]
    moving = tgt.shape[0] == B and B > 1
    for b in prange(B):
        q = state[b]
        t = pick(b, moving)
        members, present = who.members[pick(b, who.masked)], who.present[pick(b, who.pmasked)]
        _geometry_row(q, tgt[t, 0], tgt[t, 1], r.phi[b], r.d[b], r.alpha[b])
        for i in range(n):
            r.y_e[b, i], r.theta_e[b, i] = _orbit_error(r.d[b, i], r.alpha[b, i], p.R)
            r.in_d0[b, i], r.in_range[b, i] = _range_flag(r.d[b, i], p.R, p.r0)
            r.target_sensed[b, i] = r.d[b, i] <= p.sensing_radius
            r.member[b, i] = r.in_range[b, i] and (not who.masked or members[i])
        # the angle scratch: the nearest robot's distance row (written later, if at all)
        _separation_row(r.phi[b], r.member[b],
                        SeparationRows(r.psi_minus[b], r.psi_plus[b], r.has_neighbour[b], r.next_idx[b],
                                       r.prev_idx[b]),
                        (r.nearest_dist[b], r.order[b], r.work[b]))
        _relay_row(q, r.target_sensed[b], members, who.masked, p.sensing_radius,
                   RelayRows(r.relay[b], r.relay_idx[b], r.relay_dist[b], r.relay_bearing[b]), (r.hops[b], r.queue[b]))
        if p.nearest:
            _nearest_row(q, present, who.pmasked, p.sensing_radius, r.nearest[b], r.nearest_dist[b],
                         r.nearest_bearing[b], r.nearest_idx[b])
        if p.neighbours:
            _neighbours_row(q, r.has_neighbour[b], r.next_idx[b], r.prev_idx[b], r.ahead_dist[b],
                            r.ahead_bearing[b], r.behind_dist[b], r.behind_bearing[b])


@kernel
def _sense_kernel(state, tgt, p, who):  # pragma: no cover - compiled
    B, n = state.shape[0], state.shape[1]
    F = np.empty((F_PLANES, B, n))
    Bo = np.empty((B_PLANES, B, n), dtype=np.bool_)
    I = np.empty((I_PLANES, B, n), dtype=np.int64)
    _sense_envs(state, tgt, p, who, _sense_rows(F, Bo, I))
    return F, Bo, I


def sense(state: np.ndarray, R: float, r0: float, target: Any,
          sensing_radius: float = np.inf, nearest: bool = False, members: np.ndarray | None = None,
          present: np.ndarray | None = None, neighbours: bool = False) -> Measurements:
    """All measurements of docs/model.md §2 for states (B, n, 3) (and the nearest robot, if asked).

    ``target``: (x, y) or (B, 2). With failures (``core.models.failures``): ``members`` (B, n)
    are the robots that take part in the neighbour sets and relays (others are nobody's
    neighbour), ``present`` the ones that exist physically (obstacles for the nearest robot).
    None means every robot. Rows of non-members keep their own geometry (φ, d, α, …).
    ``neighbours``: also measure the two angular neighbours (``neighbour_offsets``).
    One compiled pass (``_sense_row`` per environment).
    """
    member, masked = _mask(members)
    pres, pmasked = _mask(present)
    F, Bo, I = _sense_kernel(state, _target_array(target),
                             SenseParams(float(R), float(r0), float(sensing_radius), bool(nearest), bool(neighbours)),
                             Roles(member, masked, pres, pmasked))
    return measurements_from_rows(sense_rows(F, Bo, I), nearest, neighbours)


def _plane(name: str) -> int:
    """The plane of ``SenseRows`` field ``name`` within its buffer (floats, booleans or indices)."""
    i = SenseRows._fields.index(name)
    return i if i < F_PLANES else i - F_PLANES if i < F_PLANES + B_PLANES else i - F_PLANES - B_PLANES


_PHI, _D, _ALPHA, _Y_E, _THETA_E, _PSI_M, _PSI_P, _RELAY_D, _RELAY_B, _NEAR_D, _NEAR_B, _AHEAD_D, _AHEAD_B, \
    _BEHIND_D, _BEHIND_B = (_plane(f) for f in SenseRows._fields[:F_PLANES])
_IN_D0, _IN_RANGE, _SENSED, _HAS, _RELAY, _NEAR = (_plane(f) for f in SenseRows._fields[F_PLANES:F_PLANES + 6])
_NEXT, _PREV, _RELAY_I = (_plane(f) for f in ("next_idx", "prev_idx", "relay_idx"))


def measurements_from_planes(F: np.ndarray, Bo: np.ndarray, I: np.ndarray, nearest: bool,
                             neighbours: bool) -> Measurements:
    """``measurements_from_rows(sense_rows(F, Bo, I), ...)`` taking only the planes it keeps
    (the B = 1 step pays per view)."""
    sep = Separation.of(F[_PSI_M], F[_PSI_P], Bo[_HAS], I[_NEXT], I[_PREV])
    return Measurements.of(F[_PHI], F[_D], F[_ALPHA], F[_Y_E], F[_THETA_E], Bo[_IN_D0], Bo[_IN_RANGE], Bo[_SENSED],
                           sep, Relay.of(Bo[_RELAY], I[_RELAY_I], F[_RELAY_D], F[_RELAY_B]),
                           Nearest.of(Bo[_NEAR], F[_NEAR_D], F[_NEAR_B]) if nearest else None,
                           Neighbours.of(F[_AHEAD_D], F[_AHEAD_B], F[_BEHIND_D], F[_BEHIND_B]) if neighbours else None)


def measurements_from_rows(r: SenseRows, nearest: bool, neighbours: bool) -> Measurements:
    """The ``Measurements`` record over the rows ``_sense_row`` wrote (views, no copies)."""
    sep = Separation.of(r.psi_minus, r.psi_plus, r.has_neighbour, r.next_idx, r.prev_idx)
    return Measurements.of(r.phi, r.d, r.alpha, r.y_e, r.theta_e, r.in_d0, r.in_range, r.target_sensed, sep,
                           Relay.of(r.relay, r.relay_idx, r.relay_dist, r.relay_bearing),
                           Nearest.of(r.nearest, r.nearest_dist, r.nearest_bearing) if nearest else None,
                           Neighbours.of(r.ahead_dist, r.ahead_bearing, r.behind_dist, r.behind_bearing)
                           if neighbours else None)
