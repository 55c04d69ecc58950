"""A safety filter for any controller: a one-period look-ahead on its action.

``SafetyFilter(inner, inner_config)`` wraps a policy (a learned one, typically) that reads the
observation layout of ``inner_config``. The filter's own configuration adds the ``"nearest"``
observation group (the nearest sensed robot's distance d_ij and bearing α_ij, whatever its place
on the circle: a stalled robot is still an obstacle) and, unless ``neighbours`` is 0, the
``"neighbours"`` group (the distance and bearing of the two angular neighbours whose rays define
ψ±); the inner policy is given exactly its own fields, picked out of the filter's observation by
name.

Each control instant, the filter predicts the robot's exact arc over the next control period
(the unicycle under the held action, sampled ``samples`` times) in the robot's own frame, for
the inner action and a few alternatives: the speed scaled by ``SPEED_SCALES``, with the inner
turn rate or a turn away from the nearest robot at ``turn`` × the turn-rate scale. A candidate is
safe when, along its arc, treating the robots and the target as fixed at their measured
positions:

* each robot it guards (the nearest reading within ``d_min``, the two angular neighbours within
  ``neighbours``, the remembered still robots below within ``d_min``), now at distance d, stays at
  least min(band, d − ``gamma`` · max(d − ``d_hard``, 0)) away;
* the target stays at least min(r0 + ``z0_margin``, its current distance) away (Z0);
* for a robot inside D0, the target stays within max(2R − ``d0_margin``, its current distance).

The robot bound is a discrete barrier: within the band a fixed obstacle may be approached by
at most a fraction ``gamma`` of the margin over ``d_hard`` per period, so never below ``d_hard``
(nor below d if it is nearer). ``gamma`` = 0 is the strict "never nearer" bound, which deadlocks:
a robot 0.18 m away and almost beside it comes 1 mm nearer before it falls behind, so every
forward arc was refused, the robot stood still for good and 30 robots queued behind it (README's
log). The angular neighbours are guarded because the nearest reading names one robot only: at
n = 30 nearly every pair closer than 5 cm was a robot driving into one it did not read, a third
robot being nearer (the robot it hit was its neighbour).

**Reciprocal near robots** (``reciprocal`` > 0, m, the default 0.1 = ``d_hard``; 0: off). The
robot bounds take the other robot as fixed, but it moves too, under the same filter. Two robots
0.08 m apart, each with the other slightly ahead on its side and their headings converging by
0.24 rad, each drove on turning away from the other's *current* point, and together they closed
to 0.047 m in one period (a start at n = 12, README's log). So within ``reciprocal`` of a robot
it guards, a candidate must never move towards it along the line between them: the projection
of its displacement on that line stays ≤ 0 at every sample. When both robots keep that, their
distance cannot shrink (their relative displacement has a non-negative component along the
line); a still robot needs nothing of the kind, so the rule only adds caution. Two robots that
each have the other slightly ahead would both stand still for good, and the team queue behind
them (a start at n = 30 did, with inner turn rates near 0), so a robot the rule holds still
turns on the spot away from the nearest robot (``turn`` × the turn-rate scale) instead of at
the inner turn rate: within a period or two the other falls behind its beam, and driving on
moves it away.

The filter applies the safe candidate closest to the inner action (cost |Δv|/v̄ + ``w_cost`` ·
|Δω|/ω̄); standing still is always safe (no distance changes), so one always exists. The inner
action is kept whenever it is safe.

**Retreat from an edge** (``retreat`` > 0, m/s, the default 0.5; 0: off). The two edge bounds
hold the current distance to a target taken as fixed. A target that moves carries the edge with
it, and before the robot knows the target's velocity (its first readings; an ``Estimator`` shows
the world in the target's frame only once it does) a robot standing at an edge is overtaken by
it: the inner law, with the target beside or behind it, turns on the spot, and left D0 or
entered Z0 in 0.5–1 % of episodes with a target moving at 0.3 m/s (README's log). So a robot in
D0 within ``d0_margin`` of its edge, or within ``z0_margin`` of Z0, is offered ``RETREAT_SPEEDS``
candidates as well (forward and reversing, straight or turning either way at ``turn``) and keeps
only the safe candidates whose arc ends at least ``retreat`` · dt farther from that edge, else
the safe ones that retreat most (every bearing but about the robot's side allows the full
retreat at the default scales). A target slower than ``retreat`` then cannot catch it. Away from
both edges the filter acts as without it.

**Memory of still robots** (``remember`` > 0, the default: the radius, m; 0: off). The reading
names only the nearest robot, so a robot queued behind a stalled one forgets the stalled robot as
soon as a third robot comes nearer from behind, and drives into it (every near collision around
a detected stalled robot went so: README's log). So each robot keeps, in its own odometry frame
(dead-reckoned from the actions the filter applies, saturated to (v̄, ω̄)), up to
``MEMORY_SLOTS`` robots it has read as *still* (a nearest reading whose point moved less than
``still_tol`` since the previous instant) that are *no team member*: the neighbour gaps do not
account for it — its clockwise angle around the target, from the robot, is less than
min(ψ⁺ − ``MEMBER_MARGIN``, ψ⁺/2) (counter-clockwise: the same with ψ⁻), or the robot has no
neighbour. That is a failed robot the others have detected (removed from their gaps); it is kept
while it stays inside the gap. Team members are not remembered (tried, README's log): a
neighbour that left while another robot was nearer became a ghost that held the robot for ever,
and remembered neighbours that wait for each other deadlocked large teams (n = 30: 0–10 %
success). A stalled robot nobody detected is still a team member, guarded against while it is
the nearest reading or an angular neighbour. The half-gap bound leaves room for gaps an
``Estimator`` has smoothed. A remembered robot is one more obstacle of the same test (band
``d_min``); a new one takes a free slot, else the farthest if that is farther. It is forgotten
too when

* the nearest reading falls within ``MATCH`` of it and has moved (the robot there is moving: the
  reading itself is the obstacle then), or
* the nearest reading is farther than it by more than ``still_tol`` (nothing is there any more),
  or no robot is sensed at all, or
* it is farther than ``remember`` from the robot.

**Actuation delay** (``delay`` = m control steps: the robot's own ``actuator_noise.delay``, from
``inner_config`` unless given). The world applies each command m periods after it was issued
(zero actions until the first arrives: ``core.models.actuators``), so the command issued now
drives the robot over the period that starts m periods on, from wherever the m queued commands
take it. The robot knows those: it keeps the commands it issued (``queue``), rolls its queue
forward (the queued arcs, saturated to (v̄, ω̄), from its current pose), and checks every bound
above from that predicted pose, with the target and the other robots still taken fixed at their
measured positions; the memory's odometry moves by the command actually applied. Blind to the
delay, the filter checked a command's arc from a pose the robot would have left by the time it
applied it: driving at random near a still robot d away, about one run in 200 at a delay of 2 or
3 came nearer than min(d, d_hard), and two near robots closed in (tests). What another robot
does over those m periods is not known, and the reciprocal rule (both robots keep to the line
between them at the start of the period) holds only if neither moves meanwhile. So under a delay
a robot within ``reciprocal`` of a robot it reads (the nearest, an angular neighbour) translates
only at every (m + 1)-th instant of its episode, and may only turn on the spot at the others:
when a slot instant comes, the commands queued by both are rotations, each stands where the
other read it until the slot's commands apply, and the rule's argument holds as without delay.
From a near pair with no translation queued (an episode's start) their distance cannot shrink.
Other robots' motion is unseen for m + 1 periods, not one: ``d_min`` and ``neighbours`` must
cover what another robot closes in that time.

**Actuation noise** (``sigma_v``, ``sigma_omega``: the relative σ of the robot's own actuators, from
``inner_config.actuator_noise`` unless given; ``noise_k`` = k, the bound in σ, default 3). Known
from the config, not measured: the filter reads relative positions of robots that move on their
own, which cannot tell its own actuation error from their motion (the ``Estimator`` detects a
drift of the target point, latched, but does not size σ_v and σ_ω). Under v' = v (1 + σ_v ξ_v),
ω' = ω (1 + σ_ω ξ_ω) with |ξ| ≤ k, an arc started with its heading up to e_θ off strays from its
nominal point after time t by at most k σ_v |v| t + |v| (1 + k σ_v)(e_θ t + k σ_ω |ω| t²/2)
(|e(a) − e(b)| ≤ |a − b|; saturation only shrinks differences). Summed over the queued arcs this
is the start's uncertainty e_p (e_θ grows by k σ_ω |ω| dt per arc), and every bound holds for the
worst case of that reachable set: a robot's distance less the radius, against the barrier of a
start e_p nearer (d − e_p); the Z0 and D0 bounds likewise; the reciprocal projection plus the
displacement's own spread. Gaussian ξ is unbounded, so this is a margin, not a certificate
(k = 3 covers 99.7 % of each draw). Without noise the nominal arcs are exact and nothing changes.

The filter is then stateful: call ``reset()`` when an episode starts (``evaluation.evaluate``
does; an ``Estimator`` around it passes its own ``reset`` on), or ``reset(mask)`` with a boolean
mask over the flattened robots whose episodes restart; an integer or an index array is refused
(``reset(100)`` would restart robot row 100, not start 100 episodes). Inside an ``Estimator`` the filter
sees the world from the target's frame; with the target at rest that is the world.

**The robot's own reading, too** (``act(obs, readings=(d, α))``; an ``Estimator`` passes them, as
``takes_readings`` asks). Inside an estimator the target the filter sees is the estimate, which
can lag a wandering target by several centimetres at short range: a robot driving past a target
on a random walk came within 0.211 m of it (Z0: 0.25 m) while the estimate said 0.31 m (README's
log). So the Z0 and D0 bounds (not the retreat) hold for the fresh reading as well as for the
estimate; a range of NaN (no fresh reading) is skipped.

This is a heuristic on measured (possibly noisy) distances, for at most three robots read at once, with the
other robots' motion unknown (``d_min`` must cover what another robot can close in one period):
not a certificate. Its effect is measured at physics resolution by ``evaluation.evaluate``
(README's learned-policy section).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.config import OBS_EXTRAS, EnclosingConfig
from ..core.dynamics import unicycle_step
from ..core.observation import layout_for
from ._common import check_param, reset_inner, reset_mask
from .base import real_observation

#: Defaults of the filter (m, m, m, fraction of the turn-rate scale, arc samples, cost weight,
#: memory radius (m), still tolerance (m), the angular neighbours' band (m; 0: not guarded), the
#: barrier's rate and its floor (m), the retreat speed at an edge (m/s; 0: off), the distance (m)
#: within which a moving robot is met reciprocally (0: off), the actuation noise's bound in σ).
FILTER_DEFAULTS: dict[str, float] = dict(d_min=0.35, z0_margin=0.05, d0_margin=0.1, turn=0.6, samples=10, w_cost=0.3,
                                         remember=1.0, still_tol=0.02, neighbours=0.35, gamma=0.1, d_hard=0.1,
                                         retreat=0.5, reciprocal=0.1, noise_k=3.0)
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
    ``"nearest"`` group); ``act(obs)`` takes observations of that layout."""

    required_extras: tuple[str, ...] = ("nearest",)
    #: ``act`` takes the robot's own target readings besides the observation (an ``Estimator``
    #: passes them: module docstring)
    takes_readings: bool = True

    def __init__(self, inner: Any, inner_config: EnclosingConfig, *, d_min: float = FILTER_DEFAULTS["d_min"],
                 z0_margin: float = FILTER_DEFAULTS["z0_margin"], d0_margin: float = FILTER_DEFAULTS["d0_margin"],
                 turn: float = FILTER_DEFAULTS["turn"], samples: int = int(FILTER_DEFAULTS["samples"]),
                 w_cost: float = FILTER_DEFAULTS["w_cost"], remember: float = FILTER_DEFAULTS["remember"],
                 still_tol: float = FILTER_DEFAULTS["still_tol"],
                 neighbours: float = FILTER_DEFAULTS["neighbours"], gamma: float = FILTER_DEFAULTS["gamma"],
                 d_hard: float = FILTER_DEFAULTS["d_hard"], retreat: float = FILTER_DEFAULTS["retreat"],
                 reciprocal: float = FILTER_DEFAULTS["reciprocal"], delay: int | None = None,
                 sigma_v: float | None = None, sigma_omega: float | None = None,
                 noise_k: float = FILTER_DEFAULTS["noise_k"]) -> None:
        if not callable(getattr(inner, "act", None)):
            raise ValueError(f"inner={type(inner).__name__} is invalid: it has no act(obs) method")
        if not isinstance(inner_config, EnclosingConfig):
            raise ValueError(f"inner_config={inner_config!r} is invalid: must be an EnclosingConfig")
        self.inner = inner
        self.inner_config = inner_config
        self.d_min = check_param("d_min", d_min, low=0.0)
        self.z0_margin = check_param("z0_margin", z0_margin, low=0.0)
        self.d0_margin = check_param("d0_margin", d0_margin, low=0.0)
        self.turn = check_param("turn", turn, low=0.0, high=1.0)
        self.w_cost = check_param("w_cost", w_cost, low=0.0)
        self.remember = check_param("remember", remember, low=0.0)
        self.still_tol = check_param("still_tol", still_tol, low=0.0)
        self.neighbours = check_param("neighbours", neighbours, low=0.0)
        self.gamma = check_param("gamma", gamma, low=0.0, high=1.0)
        self.d_hard = check_param("d_hard", d_hard, low=0.0)
        self.retreat = check_param("retreat", retreat, low=0.0)
        self.reciprocal = check_param("reciprocal", reciprocal, low=0.0)
        # the robot's own actuator (module docstring): its delay and noise, from inner_config unless given
        act = inner_config.actuator_noise
        self.delay = act.delay if delay is None else delay
        if isinstance(self.delay, bool) or not isinstance(self.delay, (int, np.integer)) \
                or not 0 <= self.delay <= 10_000:
            raise ValueError(f"delay={delay!r} is invalid: must be an integer in [0, 10000] (control steps)")
        self.delay = int(self.delay)
        self.sigma_v = check_param("sigma_v", act.v if sigma_v is None else sigma_v, low=0.0)
        self.sigma_omega = check_param("sigma_omega", act.omega if sigma_omega is None else sigma_omega, low=0.0)
        self.noise_k = check_param("noise_k", noise_k, low=0.0)
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 1 <= samples <= 1000:
            raise ValueError(f"samples={samples!r} is invalid: must be an integer in [1, 1000]")
        self.samples = int(samples)
        if self.d0_margin >= inner_config.R:
            raise ValueError(f"d0_margin={d0_margin!r} is invalid: must be < R={inner_config.R!r}")
        self.required_extras = ("nearest", "neighbours") if self.neighbours else ("nearest",)
        self.config = filter_config(inner_config, self.required_extras)
        outer, own = layout_for(self.config), layout_for(inner_config)
        self._dim = outer.dim
        self._inner_idx = np.array([outer[f] for f in own.fields])
        self._f = {k: outer[k] for k in ("target_sensed", "d_target", "alpha_target", "nearest_flag",
                                         "nearest_distance", "nearest_bearing", "has_neighbour",
                                         "psi_minus", "psi_plus")}
        if self.neighbours:
            self._f.update({k: outer[k] for k in ("ahead_distance", "ahead_bearing", "behind_distance",
                                                  "behind_bearing")})
        scale = inner_config.action_scale or (inner_config.v_max, inner_config.omega_max)
        self._v_bound, self._w_bound = float(scale[0]), float(scale[1])
        self._t = inner_config.dt * np.arange(1, self.samples + 1) / self.samples
        self._bound = np.array([inner_config.v_max, inner_config.omega_max], dtype=np.float64)
        self._m: int | None = None

    def params(self) -> dict[str, float]:
        return dict(d_min=self.d_min, z0_margin=self.z0_margin, d0_margin=self.d0_margin, turn=self.turn,
                    samples=self.samples, w_cost=self.w_cost, remember=self.remember, still_tol=self.still_tol,
                    neighbours=self.neighbours, gamma=self.gamma, d_hard=self.d_hard, retreat=self.retreat,
                    reciprocal=self.reciprocal, delay=self.delay, sigma_v=self.sigma_v, sigma_omega=self.sigma_omega,
                    noise_k=self.noise_k)

    # ----------------------------------------------------------------- memory
    def reset(self, rows: np.ndarray | None = None) -> None:
        """``reset()``: forget every robot's memory and queued commands (the next ``act`` starts new
        episodes); ``reset(mask)``: only those of the robots where the boolean ``mask`` (over the
        flattened robots) is True. Any other argument (an integer, an index array) is refused with
        a ``ValueError`` (``_common.reset_mask``), state untouched. Passed on to the inner controller."""
        mask = reset_mask(rows, self._m, type(self).__name__)
        reset_inner(self.inner, mask)
        if mask is None or self._m is None:
            self._m = None
            return
        self.pose[mask] = 0.0
        self.applied[mask] = 0.0
        self.queue[mask] = 0.0
        self.steps[mask] = 0
        self.mem_on[mask] = False
        self.last_on[mask] = False

    def _start(self, M: int) -> None:
        self._m = M
        self.pose = np.zeros((M, 3))                       # odometry: (x, y, θ) from the episode's start
        self.applied = np.zeros((M, 2))                    # the command applied over the last period (saturated)
        self.queue = np.zeros((M, self.delay, 2))          # the commands issued, not yet applied (oldest first)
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
        x, y, th = self.pose[:, 0], self.pose[:, 1], self.pose[:, 2]
        z = np.stack([x + dn * np.cos(th + bn), y + dn * np.sin(th + bn)], axis=-1)
        still = nn & self.last_on & (np.hypot(*(z - self.last).T) < self.still_tol)
        known = nn & _inside_gap(f, _around(f, dn * np.cos(bn), dn * np.sin(bn)))  # no team member
        gap = np.hypot(*(self.mem - z[:, None]).transpose(2, 0, 1))              # (M, S)
        own = np.hypot(*(self.mem - self.pose[:, None, :2]).transpose(2, 0, 1))  # (M, S)
        match = self.mem_on & nn[:, None] & (gap < MATCH)
        keep = self.mem_on & nn[:, None] & (own >= dn[:, None] - self.still_tol) & (own <= self.remember)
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
        rel = pts - self.pose[:, None, :2]
        c, s_ = np.cos(self.pose[:, 2])[:, None], np.sin(self.pose[:, 2])[:, None]
        return c * rel[..., 0] + s_ * rel[..., 1], -s_ * rel[..., 0] + c * rel[..., 1]

    def _clear(self, band: float, d: np.ndarray) -> np.ndarray:
        """The distance a robot now ``d`` away must keep along the arc: ``band``, or where it is
        nearer, d less ``gamma`` of its margin over ``d_hard`` (a discrete barrier)."""
        return np.minimum(band, d - self.gamma * np.maximum(d - self.d_hard, 0.0))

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
        near = d < self.reciprocal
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
        ok = ~on[:, None] | (lo.min(axis=-1) >= np.minimum(r0 + self.z0_margin, d_lo)[:, None] - 1e-9)
        inside = on & (d <= 2.0 * R)
        ok &= ~inside[:, None] | (hi.max(axis=-1) <= np.maximum(2.0 * R - self.d0_margin, d_hi)[:, None] + 1e-9)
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
        good = ok & (gain >= self.retreat * self.inner_config.dt - 1e-12)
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
        elif self.remember > 0.0:  # the odometry moves by the command applied over the last period
            self.pose = unicycle_step(self.pose, self.applied, self.inner_config.dt)
        nn = f["nearest_flag"] > 0.5
        if self.remember > 0.0:  # the memory follows this instant's readings
            pts, use = self._remembered(nn, f["nearest_distance"], f["nearest_bearing"], f)
        pose, e_p, e_th = self._committed()
        waits = self._waits(f)
        if self.delay:  # everything as the robot will see it when its new command applies
            f = self._seen_after(f, pose)
            if self.remember > 0.0:
                pts = np.stack(_seen_from(pose, pts[..., 0], pts[..., 1]), axis=-1)
            if readings is not None:
                readings = _polar(*_seen_from(pose, *_cartesian(*readings)))
        v0, w0 = a[:, 0], a[:, 1]
        side = np.where(np.sin(f["nearest_bearing"]) >= 0.0, -1.0, 1.0)  # turn away from the nearest robot
        s = np.array(SPEED_SCALES)
        vc = np.concatenate([v0[:, None] * s, v0[:, None] * s], axis=1)           # (N, C)
        wc = np.concatenate([np.repeat(w0[:, None], len(s), 1),
                             np.repeat((side * self.turn * self._w_bound)[:, None], len(s), 1)], axis=1)
        n_inner = vc.shape[1]
        sensed = f["target_sensed"] > 0.5
        dt_, at = f["d_target"], f["alpha_target"]
        R, r0 = self.inner_config.R, self.inner_config.r0
        outer = sensed & (dt_ <= 2.0 * R) & (dt_ > 2.0 * R - self.d0_margin)  # near D0's edge, inside
        inner = sensed & (dt_ < r0 + self.z0_margin)                          # near Z0
        retreat = self.retreat > 0.0 and bool((outer | inner).any())
        if retreat:  # the retreat candidates, offered near an edge only (_retreat)
            ev = np.repeat(np.array(RETREAT_SPEEDS) * self._v_bound, 3)
            ew = np.tile(np.array([0.0, 1.0, -1.0]) * self.turn * self._w_bound, len(RETREAT_SPEEDS))
            vc = np.concatenate([vc, np.broadcast_to(ev, (len(v0), len(ev)))], axis=1)
            wc = np.concatenate([wc, np.broadcast_to(ew, (len(v0), len(ew)))], axis=1)
        x, y = self._arcs(vc, wc)
        spread = self._reach(vc, wc, e_p, e_th)
        ok = np.ones(vc.shape, dtype=bool)
        dn, bn = f["nearest_distance"], f["nearest_bearing"]
        ok &= ~nn[:, None] | self._keeps(x, y, dn * np.cos(bn), dn * np.sin(bn), dn, self.d_min, spread)
        if self.neighbours:
            nb = f["has_neighbour"] > 0.5
            for side_ in ("ahead", "behind"):
                dj, bj = f[f"{side_}_distance"], f[f"{side_}_bearing"]
                ok &= ~nb[:, None] | self._keeps(x, y, dj * np.cos(bj), dj * np.sin(bj), dj, self.neighbours, spread)
        if self.remember > 0.0:
            for j in range(MEMORY_SLOTS):
                px, py = pts[:, j, 0], pts[:, j, 1]
                ok &= ~use[:, j, None] | self._keeps(x, y, px, py, np.hypot(px, py), self.d_min, spread)
        edges, dist_t = self._edges(x, y, dt_, at, sensed, spread)
        ok &= edges
        if readings is not None:  # the same edge bounds on the robot's own reading of the target
            has = np.isfinite(readings[0])
            ok &= self._edges(x, y, np.where(has, readings[0], 1.0), readings[1], has, spread)[0]
        ok &= ~waits[:, None] | (vc == 0.0)
        ok[:, len(s) - 1] = True  # standing still (inner turn rate) changes no distance
        cost = np.abs(vc - v0[:, None]) / self._v_bound + self.w_cost * np.abs(wc - w0[:, None]) / self._w_bound
        if retreat:
            ok = self._retreat(ok, dist_t[..., -1], outer, inner, dt_, n_inner)
        pick = np.argmin(np.where(ok, cost, np.inf), axis=1)
        rows = np.arange(len(pick))
        if self.reciprocal > 0.0:  # held by a near robot: turn on the spot, away from it (docstring)
            spin = n_inner - 1  # the turn-away candidate at speed 0
            held = nn & (dn < self.reciprocal) & (vc[rows, pick] == 0.0) & ok[:, spin]
            pick = np.where(held, spin, pick)
        out = np.stack([vc[rows, pick], wc[rows, pick]], axis=-1)
        self._issue(out)
        return out.reshape(lead + (2,))

    # ----------------------------------------------------------------- delay and noise
    def _waits(self, f: dict[str, np.ndarray]) -> np.ndarray:
        """Which robots may not translate at this instant (M,): under a delay, those within
        ``reciprocal`` of a robot they read (the nearest, an angular neighbour) except at every
        (delay + 1)-th instant of the episode (module docstring). Counts the instant."""
        slot = self.steps % (self.delay + 1) == 0
        self.steps = self.steps + 1
        if not self.delay or self.reciprocal == 0.0:
            return np.zeros(len(slot), dtype=bool)
        near = (f["nearest_flag"] > 0.5) & (f["nearest_distance"] < self.reciprocal)
        if self.neighbours:
            close = np.minimum(f["ahead_distance"], f["behind_distance"]) < self.reciprocal
            near |= (f["has_neighbour"] > 0.5) & close
        return near & ~slot

    def _issue(self, out: np.ndarray) -> None:
        """Queue the commands ``out`` (M, 2); the oldest leaves the queue: it is the one applied over
        the coming period (``out`` itself without delay), which the odometry moves by next."""
        stack = np.concatenate([self.queue, out[:, None]], axis=1)
        self.queue = stack[:, 1:]
        self.applied = np.clip(stack[:, 0], -self._bound, self._bound)

    def _committed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the queued commands take the robot before its new command applies: its pose (M, 3)
        in its current frame (saturated as the world does), and how far the actuation noise may
        take it off that position (m) and heading (rad), (M,) each (zero without noise)."""
        M, dt = self._m, self.inner_config.dt
        pose, e_p, e_th = np.zeros((M, 3)), np.zeros(M), np.zeros(M)
        for j in range(self.delay):
            cmd = self.queue[:, j]
            e_p = e_p + self._stray(cmd[:, 0], cmd[:, 1], e_th, dt)
            e_th = e_th + self.noise_k * self.sigma_omega * np.abs(cmd[:, 1]) * dt
            pose = unicycle_step(pose, np.clip(cmd, -self._bound, self._bound), dt)
        return pose, e_p, e_th

    def _stray(self, v: np.ndarray, w: np.ndarray, e_th: np.ndarray, t: Any) -> Any:
        """How far the arc of (v, ω) after time t may stray from its nominal end under actuation
        noise bounded by ``noise_k`` σ, with the heading already up to ``e_th`` off (module
        docstring): k σ_v |v| t + |v| (1 + k σ_v) (e_θ t + k σ_ω |ω| t²/2)."""
        kv, kw = self.noise_k * self.sigma_v, self.noise_k * self.sigma_omega
        av = np.abs(v)
        return kv * av * t + av * (1.0 + kv) * (e_th * t + 0.5 * kw * np.abs(w) * t * t)

    def _reach(self, vc: np.ndarray, wc: np.ndarray, e_p: np.ndarray,
               e_th: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The actuation noise's reach along the candidate arcs (vc, wc: (N, C)): the radius (N, C, K)
        around each sample within which the robot stays, and that at the arc's start (N,); None
        without noise (the nominal arcs are exact)."""
        if self.sigma_v == 0.0 and self.sigma_omega == 0.0:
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
