"""The safety filter: a one-period look-ahead on any controller's action.

``SafetyFilter(inner, inner_config)`` wraps a policy that reads ``inner_config``'s observations.
The filter's own configuration (``self.config``) adds the ``"nearest"`` group (the nearest sensed
robot's distance and bearing) and, unless ``neighbours`` is 0, the ``"neighbours"`` group (the two
angular neighbours whose rays define ψ±); the inner policy is given exactly its own fields.

What the robot is assumed to know: relative readings only (the target's, the nearest robot's, the
angular neighbours', the gaps), its own commands (integrated by ``odometry.Odometry``), and, from
its configuration, its own actuator: the delay m and the relative noise σ_v, σ_ω. Other robots'
motion is not known: they are taken fixed at their measured positions, so ``d_min`` and
``neighbours`` must cover what another robot closes in m + 1 periods. A heuristic, not a
certificate; its effect is measured at physics resolution by ``evaluation.evaluate``.

Each instant the filter predicts the exact arc of the next period (``samples`` points) for the
inner action and alternatives (the speed times ``SPEED_SCALES``, at the inner turn rate or
turning away from the nearest robot at ``turn`` × the turn-rate scale), and applies the safe
candidate nearest the inner action (cost |Δv|/v̄ + ``w_cost``·|Δω|/ω̄); standing still is always
safe. A candidate is safe when, along its arc:

* each guarded robot (the nearest within ``d_min``, the angular neighbours within ``neighbours``,
  the remembered still robots within ``d_min``), now d away, stays at least
  min(band, d − ``gamma``·max(d − ``d_hard``, 0)) away: a discrete barrier, never below ``d_hard``;
* within ``reciprocal`` of a guarded robot, it never moves towards it along the line between
  them (two robots that both keep that cannot close in); a robot so held turns on the spot away
  from the nearest robot;
* the target stays at least min(r0 + ``z0_margin``, its distance) away (Z0) and, inside D0, within
  max(2R − ``d0_margin``, its distance); also for the robot's own fresh reading of the target
  (``act(obs, readings=...)``, which an ``Estimator`` passes: its estimate may lag the target).

**Retreat** (``retreat`` > 0): a robot within ``d0_margin`` of D0's edge or ``z0_margin`` of Z0 is
also offered ``RETREAT_SPEEDS`` candidates and keeps only those ending ``retreat``·dt farther from
that edge (else the safe ones that retreat most): a target slower than ``retreat`` cannot catch it.

**Memory of still robots** (``remember`` > 0): up to ``MEMORY_SLOTS`` robots read as still (a
nearest reading that moved less than ``still_tol``) that are no team member (inside a neighbour
gap by min(ψ − ``MEMBER_MARGIN``, ψ/2), or the robot has no neighbour: a detected failed robot) are
kept in the odometry frame and guarded like the nearest reading; forgotten when the reading
within ``MATCH`` of one moves, when the nearest reading is farther than it by ``still_tol``, when
nothing is sensed, or beyond ``remember``.

**Actuation delay** m: bounds are checked from the pose the queued commands take the robot to;
within ``reciprocal`` of a robot it reads, a robot translates only at every (m + 1)-th instant of
its episode (so the reciprocal rule's argument holds as without delay).

**Actuation noise** (σ_v, σ_ω, bound ``noise_k``·σ): every bound holds for the worst case of the
reachable set, k σ_v |v| t + |v| (1 + k σ_v)(e_θ t + k σ_ω |ω| t²/2) around each nominal point.

State: call ``reset()`` when an episode starts (``evaluation.evaluate`` does; an ``Estimator``
passes its own on), or ``reset(mask)`` with a boolean mask over the flattened robots.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ...core.config import OBS_EXTRAS, EnclosingConfig, action_box
from ...core.dynamics import unicycle_step
from ...core.observation import layout_for
from .._common import check_wrapper_args, wrapper_reset
from ..base import real_observation
from .odometry import Odometry
from .params import FILTER_DEFAULTS, SafetyFilterParams

_FIELDS = frozenset(f.name for f in dataclasses.fields(SafetyFilterParams))

#: How many still robots each robot remembers.
MEMORY_SLOTS = 3
#: A nearest reading within this distance (m) of a remembered robot is that robot.
MATCH = 0.1
#: How far (rad) inside a neighbour gap a robot must be to be no team member.
MEMBER_MARGIN = 0.05
#: Speed fractions of the candidates (the inner speed times each).
SPEED_SCALES: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25, 0.0)
#: Speeds of the retreat candidates, as fractions of the speed scale (negative: reversing); each
#: straight and turning either way at ``turn`` × the turn-rate scale.
RETREAT_SPEEDS: tuple[float, ...] = (1.0, 0.5, -1.0, -0.5)


def filter_config(config: EnclosingConfig, groups: tuple[str, ...] = ("nearest",)) -> EnclosingConfig:
    """``config`` with the observation ``groups`` the filter reads added (``"nearest"``, and
    ``"neighbours"`` when it guards the angular neighbours too)."""
    if all(g in config.obs_extras for g in groups):
        return config
    extras = tuple(g for g in OBS_EXTRAS if g in config.obs_extras or g in groups)
    return config.replace(obs_extras=extras)


def _trailing(a: np.ndarray, ndim: int) -> np.ndarray:
    """A per-robot array (M,) with trailing unit axes up to ``ndim`` (to broadcast over slots)."""
    return a.reshape(a.shape + (1,) * (ndim - a.ndim))


def _around(f: dict[str, np.ndarray], px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """The clockwise angle around the target from the robot to the point (px, py) of its own frame
    (broadcast over the trailing axes of px, py), in [0, 2π)."""
    dt_, at = f["d_target"], f["alpha_target"]
    tx, ty = dt_ * np.cos(at), dt_ * np.sin(at)
    own = np.arctan2(-ty, -tx)
    tx, ty, own = (_trailing(a, px.ndim) for a in (tx, ty, own))
    return np.mod(own - np.arctan2(py - ty, px - tx), 2.0 * np.pi)


def _inside_gap(f: dict[str, np.ndarray], ahead: np.ndarray) -> np.ndarray:
    """Whether robots at clockwise angles ``ahead`` around the target lie inside a neighbour gap
    (module docstring): nearer than min(ψ − ``MEMBER_MARGIN``, ψ/2) ahead (ψ⁺) or behind (ψ⁻), or
    the robot has no neighbour. Such a robot is no team member. Without the target sensed, no."""
    pm, pp, has, sensed = (_trailing(f[k], ahead.ndim) for k in ("psi_minus", "psi_plus", "has_neighbour",
                                                                  "target_sensed"))
    behind = 2.0 * np.pi - ahead
    inside = (ahead < np.minimum(pp - MEMBER_MARGIN, 0.5 * pp)) | (behind < np.minimum(pm - MEMBER_MARGIN, 0.5 * pm))
    return (sensed > 0.5) & ((has <= 0.5) | inside)


class SafetyFilter:
    """``inner`` (reading ``inner_config``'s observations) followed by the barriers of the module
    docstring. ``self.config`` is the configuration to evaluate it in (``inner_config`` plus the
    ``"nearest"`` group); ``act(obs)`` takes observations of that layout.

    Args:
        inner: the controller, with ``act(obs)``.
        inner_config: the configuration of its observations and of the robot's own actuator.
        params: a ``SafetyFilterParams``, or its fields as keywords (not both); ``params()`` gives
            them back by name, the actuator's resolved.
    """

    required_extras: tuple[str, ...] = ("nearest",)
    #: ``act`` takes the robot's own target readings besides the observation (an ``Estimator``
    #: passes them: module docstring)
    takes_readings: bool = True

    def __init__(self, inner: Any, inner_config: EnclosingConfig, params: SafetyFilterParams | None = None,
                 **kwargs: Any) -> None:
        check_wrapper_args(inner, inner_config, "inner_config", params, kwargs, "safety filter")
        self.inner = inner
        self.inner_config = inner_config
        #: the parameters, with the robot's own actuator (delay, noise) from ``inner_config`` unless given
        self.p = SafetyFilterParams(**kwargs).resolved(inner_config.actuator_noise) if params is None \
            else SafetyFilterParams.of(params).resolved(inner_config.actuator_noise)
        if self.p.d0_margin >= inner_config.R:
            raise ValueError(f"d0_margin={self.p.d0_margin!r} is invalid: must be < R={inner_config.R!r}")
        self.required_extras = ("nearest", "neighbours") if self.p.neighbours else ("nearest",)
        self.config = filter_config(inner_config, self.required_extras)
        outer, own = layout_for(self.config), layout_for(inner_config)
        self._dim = outer.dim
        self._inner_idx = np.array([outer[f] for f in own.fields])
        self._f = {k: outer[k] for k in ("target_sensed", "d_target", "alpha_target", "nearest_flag",
                                         "nearest_distance", "nearest_bearing", "has_neighbour",
                                         "psi_minus", "psi_plus")}
        if self.p.neighbours:
            self._f.update({k: outer[k] for k in ("ahead_distance", "ahead_bearing", "behind_distance",
                                                  "behind_bearing")})
        self._v_bound, self._w_bound = action_box(inner_config)
        self._t = inner_config.dt * np.arange(1, self.p.samples + 1) / self.p.samples
        self.odometry = Odometry(self.p.delay, np.array([inner_config.v_max, inner_config.omega_max],
                                                        dtype=np.float64))
        self._m: int | None = None

    def __getattr__(self, name: str) -> Any:
        """A parameter by its name (``flt.d_min``), as before the parameter record."""
        if name != "p" and name in _FIELDS:
            return getattr(self.p, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def params(self) -> dict[str, float]:
        """The parameters by name (as config.json and results files store them), the actuator's resolved."""
        return dataclasses.asdict(self.p)

    # ----------------------------------------------------------------- memory
    def reset(self, rows: np.ndarray | None = None) -> None:
        """``reset()``: forget every robot's memory and queued commands (the next ``act`` starts new
        episodes); ``reset(mask)``: only those of the robots where the boolean ``mask`` (over the
        flattened robots) is True. Any other argument (an integer, an index array) is refused with
        a ``ValueError`` (``_common.reset_mask``), state untouched. Passed on to the inner controller."""
        mask = wrapper_reset(self.inner, rows, self._m, type(self).__name__)
        if mask is None:
            self._m = None
            return
        self.odometry.reset(mask)
        self.steps[mask] = 0
        self.mem_on[mask] = False
        self.last_on[mask] = False
    def _start(self, M: int) -> None:
        self._m = M
        self.odometry.start(M)                             # (x, y, θ) from the episode's start, the queue
        self.steps = np.zeros(M, dtype=np.int64)           # the instants of the episode so far
        self.mem = np.zeros((M, MEMORY_SLOTS, 2))          # remembered still robots (odometry frame)
        self.mem_on = np.zeros((M, MEMORY_SLOTS), dtype=bool)
        self.last = np.zeros((M, 2))                       # the previous nearest reading's point
        self.last_on = np.zeros(M, dtype=bool)

    def _remembered(self, nn: np.ndarray, dn: np.ndarray, bn: np.ndarray,
                    f: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Update the memory with this instant's nearest reading (module docstring) and return the
        remembered robots to avoid besides the reading: (M, S, 2) positions in the robot's frame
        (x ahead, y left) and (M, S) which slots count. ``f``: the observation's fields by name."""
        x, y, th = self.odometry.pose[:, 0], self.odometry.pose[:, 1], self.odometry.pose[:, 2]
        z = np.stack([x + dn * np.cos(th + bn), y + dn * np.sin(th + bn)], axis=-1)
        still = nn & self.last_on & (np.hypot(*(z - self.last).T) < self.p.still_tol)
        known = nn & _inside_gap(f, _around(f, dn * np.cos(bn), dn * np.sin(bn)))  # no team member
        gap = np.hypot(*(self.mem - z[:, None]).transpose(2, 0, 1))              # (M, S)
        own = np.hypot(*(self.mem - self.odometry.pose[:, None, :2]).transpose(2, 0, 1))  # (M, S)
        match = self.mem_on & nn[:, None] & (gap < MATCH)
        keep = self.mem_on & nn[:, None] & (own >= dn[:, None] - self.p.still_tol) & (own <= self.p.remember)
        # still inside a gap: still no team member (the gaps vouch for it)
        keep &= _inside_gap(f, _around(f, *self._local(self.mem)))
        keep &= ~(match & ~still[:, None])
        # a still reading of no team member refreshes the slot it matches; otherwise it takes a free slot,
        # else the farthest one if that is farther than it
        hit = match & (still & known)[:, None]
        self.mem = np.where(hit[..., None], z[:, None], self.mem)
        slot = np.argmax(np.where(keep, own, np.inf), axis=1)  # a free slot is inf
        far = np.take_along_axis(np.where(keep, own, np.inf), slot[:, None], axis=1)[:, 0]
        rows = np.flatnonzero(still & known & ~hit.any(axis=1) & (far > dn))
        self.mem[rows, slot[rows]] = z[rows]
        keep[rows, slot[rows]] = True
        self.mem_on = keep
        self.last, self.last_on = z, nn
        # the slot the reading itself is (matched) is the reading's obstacle
        gap = np.hypot(*(self.mem - z[:, None]).transpose(2, 0, 1))
        return np.stack(self._local(self.mem), axis=-1), self.mem_on & ~(nn[:, None] & (gap < MATCH))

    def _local(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (M, S, 2) of the odometry frame in the robot's frame: (x ahead, y left), each (M, S)."""
        rel = pts - self.odometry.pose[:, None, :2]
        c, s_ = np.cos(self.odometry.pose[:, 2])[:, None], np.sin(self.odometry.pose[:, 2])[:, None]
        return c * rel[..., 0] + s_ * rel[..., 1], -s_ * rel[..., 0] + c * rel[..., 1]

    def _clear(self, band: float, d: np.ndarray) -> np.ndarray:
        """The distance a robot now ``d`` away must keep along the arc: ``band``, or where it is
        nearer, d less ``gamma`` of its margin over ``d_hard`` (a discrete barrier)."""
        return np.minimum(band, d - self.p.gamma * np.maximum(d - self.p.d_hard, 0.0))

    def _keeps(self, x: np.ndarray, y: np.ndarray, px: np.ndarray, py: np.ndarray, d: np.ndarray,
               band: float, spread: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Which candidate arcs (x, y: (N, C, K)) keep a robot now at (px, py) of the robot's frame,
        d away, at least ``_clear(band, d)`` away, and, where d < ``reciprocal``, never move
        towards it along the line between them: (N, C). ``spread``: the actuation noise's reach
        (``_reach``); the bounds then hold for its worst case, from the worst-case start."""
        dist = np.hypot(x - px[:, None, None], y - py[:, None, None])
        if spread is not None:
            r, e0 = spread
            dist, d = dist - r, np.maximum(d - e0, 0.0)
        ok = dist.min(axis=-1) >= self._clear(band, d)[:, None] - 1e-9
        near = d < self.p.reciprocal
        if near.any():  # reciprocal: never move towards a robot this near (module docstring)
            toward = x * px[:, None, None] + y * py[:, None, None]
            if spread is not None:  # the displacement's own spread, along the line (times its length)
                toward = toward + (r - e0[:, None, None]) * np.hypot(px, py)[:, None, None]
            ok &= ~near[:, None] | (toward.max(axis=-1) <= 1e-9 * np.maximum(d, 1e-9)[:, None])
        return ok

    def _arcs(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (x ahead, y left) along the arcs of (v, ω) (shape (N, C)) at the sample
        times: (N, C, K) each."""
        t = self._t
        wt = w[..., None] * t
        small = np.abs(w[..., None]) < 1e-9
        safe_w = np.where(small, 1.0, w[..., None])
        x = np.where(small, v[..., None] * t, v[..., None] * np.sin(wt) / safe_w)
        y = np.where(small, 0.5 * v[..., None] * w[..., None] * t * t, v[..., None] * (1.0 - np.cos(wt)) / safe_w)
        return x, y

    def _edges(self, x: np.ndarray, y: np.ndarray, d: np.ndarray, bearing: np.ndarray,
               on: np.ndarray, spread: tuple[np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Which candidate arcs (x, y: (N, C, K)) keep the Z0 and D0 bounds (module docstring) for a
        target now at range ``d`` and ``bearing`` of the robot's frame, where ``on`` (elsewhere all):
        (N, C); and the arcs' distances to that target (N, C, K). ``spread``: as for ``_keeps``."""
        R, r0 = self.inner_config.R, self.inner_config.r0
        tx, ty = (d * np.cos(bearing))[:, None, None], (d * np.sin(bearing))[:, None, None]
        dist = np.hypot(x - tx, y - ty)
        lo, hi, d_lo, d_hi = dist, dist, d, d
        if spread is not None:
            lo, hi, d_lo, d_hi = dist - spread[0], dist + spread[0], d - spread[1], d + spread[1]
        ok = ~on[:, None] | (lo.min(axis=-1) >= np.minimum(r0 + self.p.z0_margin, d_lo)[:, None] - 1e-9)
        inside = on & (d <= 2.0 * R)
        ok &= ~inside[:, None] | (hi.max(axis=-1) <= np.maximum(2.0 * R - self.p.d0_margin, d_hi)[:, None] + 1e-9)
        return ok, dist

    def _retreat(self, ok: np.ndarray, end: np.ndarray, outer: np.ndarray, inner: np.ndarray,
                 d: np.ndarray, n_inner: int) -> np.ndarray:
        """The candidates allowed near an edge (module docstring): a robot in D0 within ``d0_margin``
        of its edge (``outer``) or within ``z0_margin`` of Z0 (``inner``) keeps only the safe
        candidates whose arc ends at least ``retreat`` · dt farther from that edge (the retreat
        candidates included), else the safe ones that retreat most, if any retreats at all.
        Elsewhere the retreat candidates (columns ``n_inner`` on) are not offered. ``end``: each
        arc's final distance to the target; ``d``: the current one."""
        edge = outer | inner
        gain = np.where(outer[:, None], d[:, None] - end, end - d[:, None])
        ok = ok & (edge[:, None] | (np.arange(ok.shape[1]) < n_inner))
        good = ok & (gain >= self.p.retreat * self.inner_config.dt - 1e-12)
        best = np.where(ok, gain, -np.inf).max(axis=1)
        fallback = ok & (gain >= best[:, None] - 1e-12) & (best > 1e-12)[:, None]
        use = np.where(good.any(axis=1)[:, None], good, fallback)
        return np.where((edge & use.any(axis=1))[:, None], use, ok)

    def act(self, obs: np.ndarray, readings: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The filtered actions for ``obs`` (..., dim). ``readings``: the robot's own target reading
        (range, bearing), each of ``obs``'s leading shape, in the frame of ``obs``, range NaN where
        there is none; the edge bounds then hold for it as well as for ``obs``'s target."""
        obs = real_observation(obs, self._dim, "observation (the filter's layout: the inner policy's plus the "
                               "nearest robot)")
        lead = obs.shape[:-1]
        if readings is not None:
            if len(readings) != 2:
                raise ValueError(f"readings has {len(readings)} arrays, expected 2 (range, bearing)")
            rd, ra = (np.asarray(r, dtype=np.float64) for r in readings)
            if rd.shape != lead or ra.shape != lead:
                raise ValueError(f"readings have shapes {rd.shape} and {ra.shape}, expected {lead} each "
                                 "(the observations' leading shape)")
            readings = (rd.reshape(-1), ra.reshape(-1))
        a = np.array(self.inner.act(obs[..., self._inner_idx]), dtype=np.float64).reshape(-1, 2)
        o = obs.reshape(-1, obs.shape[-1]).astype(np.float64)
        f = {k: o[:, i] for k, i in self._f.items()}
        if self._m != len(o):
            self._start(len(o))
        elif self.p.remember > 0.0:  # the odometry moves by the command applied over the last period
            self.odometry.advance(self.inner_config.dt)
        nn = f["nearest_flag"] > 0.5
        if self.p.remember > 0.0:  # the memory follows this instant's readings
            pts, use = self._remembered(nn, f["nearest_distance"], f["nearest_bearing"], f)
        pose, e_p, e_th = self._committed()
        waits = self._waits(f)
        if self.p.delay:  # everything as the robot will see it when its new command applies
            f = self._seen_after(f, pose)
            if self.p.remember > 0.0:
                pts = np.stack(_seen_from(pose, pts[..., 0], pts[..., 1]), axis=-1)
            if readings is not None:
                readings = _polar(*_seen_from(pose, *_cartesian(*readings)))
        v0, w0 = a[:, 0], a[:, 1]
        side = np.where(np.sin(f["nearest_bearing"]) >= 0.0, -1.0, 1.0)  # turn away from the nearest robot
        s = np.array(SPEED_SCALES)
        vc = np.concatenate([v0[:, None] * s, v0[:, None] * s], axis=1)           # (N, C)
        wc = np.concatenate([np.repeat(w0[:, None], len(s), 1),
                             np.repeat((side * self.p.turn * self._w_bound)[:, None], len(s), 1)], axis=1)
        n_inner = vc.shape[1]
        sensed = f["target_sensed"] > 0.5
        dt_, at = f["d_target"], f["alpha_target"]
        R, r0 = self.inner_config.R, self.inner_config.r0
        outer = sensed & (dt_ <= 2.0 * R) & (dt_ > 2.0 * R - self.p.d0_margin)  # near D0's edge, inside
        inner = sensed & (dt_ < r0 + self.p.z0_margin)                          # near Z0
        retreat = self.p.retreat > 0.0 and bool((outer | inner).any())
        if retreat:  # the retreat candidates, offered near an edge only (_retreat)
            ev = np.repeat(np.array(RETREAT_SPEEDS) * self._v_bound, 3)
            ew = np.tile(np.array([0.0, 1.0, -1.0]) * self.p.turn * self._w_bound, len(RETREAT_SPEEDS))
            vc = np.concatenate([vc, np.broadcast_to(ev, (len(v0), len(ev)))], axis=1)
            wc = np.concatenate([wc, np.broadcast_to(ew, (len(v0), len(ew)))], axis=1)
        x, y = self._arcs(vc, wc)
        spread = self._reach(vc, wc, e_p, e_th)
        ok = np.ones(vc.shape, dtype=bool)
        dn, bn = f["nearest_distance"], f["nearest_bearing"]
        ok &= ~nn[:, None] | self._keeps(x, y, dn * np.cos(bn), dn * np.sin(bn), dn, self.p.d_min, spread)
        if self.p.neighbours:
            nb = f["has_neighbour"] > 0.5
            for side_ in ("ahead", "behind"):
                dj, bj = f[f"{side_}_distance"], f[f"{side_}_bearing"]
                ok &= ~nb[:, None] | self._keeps(x, y, dj * np.cos(bj), dj * np.sin(bj), dj, self.p.neighbours, spread)
        if self.p.remember > 0.0:
            for j in range(MEMORY_SLOTS):
                px, py = pts[:, j, 0], pts[:, j, 1]
                ok &= ~use[:, j, None] | self._keeps(x, y, px, py, np.hypot(px, py), self.p.d_min, spread)
        edges, dist_t = self._edges(x, y, dt_, at, sensed, spread)
        ok &= edges
        if readings is not None:  # the same edge bounds on the robot's own reading of the target
            has = np.isfinite(readings[0])
            ok &= self._edges(x, y, np.where(has, readings[0], 1.0), readings[1], has, spread)[0]
        ok &= ~waits[:, None] | (vc == 0.0)
        ok[:, len(s) - 1] = True  # standing still (inner turn rate) changes no distance
        cost = np.abs(vc - v0[:, None]) / self._v_bound + self.p.w_cost * np.abs(wc - w0[:, None]) / self._w_bound
        if retreat:
            ok = self._retreat(ok, dist_t[..., -1], outer, inner, dt_, n_inner)
        pick = np.argmin(np.where(ok, cost, np.inf), axis=1)
        rows = np.arange(len(pick))
        if self.p.reciprocal > 0.0:  # held by a near robot: turn on the spot, away from it (docstring)
            spin = n_inner - 1  # the turn-away candidate at speed 0
            held = nn & (dn < self.p.reciprocal) & (vc[rows, pick] == 0.0) & ok[:, spin]
            pick = np.where(held, spin, pick)
        out = np.stack([vc[rows, pick], wc[rows, pick]], axis=-1)
        self._issue(out)
        return out.reshape(lead + (2,))

    # ----------------------------------------------------------------- delay and noise
    def _waits(self, f: dict[str, np.ndarray]) -> np.ndarray:
        """Which robots may not translate at this instant (M,): under a delay, those within
        ``reciprocal`` of a robot they read (the nearest, an angular neighbour) except at every
        (delay + 1)-th instant of the episode (module docstring). Counts the instant."""
        slot = self.steps % (self.p.delay + 1) == 0
        self.steps = self.steps + 1
        if not self.p.delay or self.p.reciprocal == 0.0:
            return np.zeros(len(slot), dtype=bool)
        near = (f["nearest_flag"] > 0.5) & (f["nearest_distance"] < self.p.reciprocal)
        if self.p.neighbours:
            close = np.minimum(f["ahead_distance"], f["behind_distance"]) < self.p.reciprocal
            near |= (f["has_neighbour"] > 0.5) & close
        return near & ~slot

    def _issue(self, out: np.ndarray) -> None:
        """Queue the commands ``out`` (M, 2); the oldest leaves the queue: it is the one applied over
        the coming period (``out`` itself without delay), which the odometry moves by next."""
        self.odometry.issue(out)

    def _committed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the queued commands take the robot before its new command applies: its pose (M, 3)
        in its current frame (saturated as the world does), and how far the actuation noise may
        take it off that position (m) and heading (rad), (M,) each (zero without noise)."""
        M, dt = self._m, self.inner_config.dt
        pose, e_p, e_th = np.zeros((M, 3)), np.zeros(M), np.zeros(M)
        for j in range(self.p.delay):
            cmd = self.odometry.queue[:, j]
            e_p = e_p + self._stray(cmd[:, 0], cmd[:, 1], e_th, dt)
            e_th = e_th + self.p.noise_k * self.p.sigma_omega * np.abs(cmd[:, 1]) * dt
            pose = unicycle_step(pose, np.clip(cmd, -self.odometry.bound, self.odometry.bound), dt)
        return pose, e_p, e_th

    def _stray(self, v: np.ndarray, w: np.ndarray, e_th: np.ndarray, t: Any) -> Any:
        """How far the arc of (v, ω) after time t may stray from its nominal end under actuation
        noise bounded by ``noise_k`` σ, with the heading already up to ``e_th`` off (module
        docstring): k σ_v |v| t + |v| (1 + k σ_v) (e_θ t + k σ_ω |ω| t²/2)."""
        kv, kw = self.p.noise_k * self.p.sigma_v, self.p.noise_k * self.p.sigma_omega
        av = np.abs(v)
        return kv * av * t + av * (1.0 + kv) * (e_th * t + 0.5 * kw * np.abs(w) * t * t)

    def _reach(self, vc: np.ndarray, wc: np.ndarray, e_p: np.ndarray,
               e_th: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The actuation noise's reach along the candidate arcs (vc, wc: (N, C)): the radius (N, C, K)
        around each sample within which the robot stays, and that at the arc's start (N,); None
        without noise (the nominal arcs are exact)."""
        if self.p.sigma_v == 0.0 and self.p.sigma_omega == 0.0:
            return None
        r = e_p[:, None, None] + self._stray(vc[..., None], wc[..., None], e_th[:, None, None], self._t)
        return r, e_p

    @staticmethod
    def _seen_after(f: dict[str, np.ndarray], pose: np.ndarray) -> dict[str, np.ndarray]:
        """The fields ``f`` with every position read (the target, the nearest robot, the angular
        neighbours) seen from ``pose`` (M, 3) of the robot's current frame, taken fixed."""
        g = dict(f)
        for dk, bk in _POLAR_FIELDS:
            if dk in g:
                g[dk], g[bk] = _polar(*_seen_from(pose, *_cartesian(g[dk], g[bk])))
        return g


#: The (distance, bearing) pairs of the filter's observation.
_POLAR_FIELDS = (("d_target", "alpha_target"), ("nearest_distance", "nearest_bearing"),
                 ("ahead_distance", "ahead_bearing"), ("behind_distance", "behind_bearing"))


def _cartesian(d: np.ndarray, bearing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return d * np.cos(bearing), d * np.sin(bearing)


def _polar(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.hypot(x, y), np.arctan2(y, x)


def _seen_from(pose: np.ndarray, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (px, py) of the robot's frame (M, ...) in the frame of ``pose`` (M, 3): (x ahead, y left)."""
    X, Y, th = (_trailing(pose[:, i], px.ndim) for i in range(3))
    rx, ry = px - X, py - Y
    c, s_ = np.cos(th), np.sin(th)
    return c * rx + s_ * ry, -s_ * rx + c * ry


__all__ = ["FILTER_DEFAULTS", "MATCH", "MEMBER_MARGIN", "MEMORY_SLOTS", "RETREAT_SPEEDS", "SPEED_SCALES",
           "SafetyFilter", "filter_config"]
