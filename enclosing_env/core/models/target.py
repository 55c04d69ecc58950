"""Target motion (the target's position p_T and velocity v_T are state, per environment).

Kinds, all at speed s (m/s) and integrated at the physics step h:

* ``static``      — p_T fixed (the paper).
* ``constant``    — p_T(t) = p_T(0) + s·t·(cos φ, sin φ), heading φ given or drawn per episode.
* ``random_walk`` — speed s, heading diffusing: φ_{j+1} = φ_j + σ_φ·√h·ξ_j (σ_φ in rad/√s),
                    p_{j+1} = p_j + s·h·(cos φ_j, sin φ_j).
* ``circle``      — a circle of radius ρ through the start position, travelled at speed s
                    (counter-clockwise unless ``clockwise``), starting along heading φ: exact in t.
* ``evasive``     — speed s, turning at most ``turn_rate`` rad/s towards the direction away from
                    the robots within D0 (the negated mean of the unit vectors from the target to
                    them); with none within D0 it keeps its heading.

Randomness (the drawn heading, the random walk's increments) comes from the episode's
``target`` stream (``core.streams``), so it depends only on (seed, episode).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics import _clip
from ..jit import PI, inline, kernel, prange, wrap
from ..validation import check_bool, choice, real_in

TARGET_KINDS = ("static", "constant", "random_walk", "circle", "evasive")
_KIND = {kind: code for code, kind in enumerate(TARGET_KINDS)}


@dataclass(frozen=True)
class TargetMotion:
    """How the target moves. ``speed`` must be below every robot's speed bound (checked by
    ``EnclosingConfig``): a target faster than the robots cannot be enclosed.

    Attributes:
        kind: one of ``TARGET_KINDS``.
        speed: s (m/s), >= 0; 0 for ``static``.
        heading: initial direction of motion φ (rad); None: uniform in [−π, π) per episode.
        heading_noise: σ_φ of ``random_walk`` (rad/√s), >= 0.
        radius: ρ of ``circle`` (m), > 0.
        clockwise: direction of travel on the circle.
        turn_rate: bound on the heading rate of ``evasive`` (rad/s), > 0.
    """

    kind: str = "static"
    speed: float = 0.0
    heading: float | None = None
    heading_noise: float = 0.5
    radius: float = 5.0
    clockwise: bool = False
    turn_rate: float = 1.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        choice("target_motion.kind", self.kind, TARGET_KINDS)
        set_(self, "speed", real_in("target_motion.speed", self.speed))
        if self.kind == "static" and self.speed != 0.0:
            raise ValueError(f"target_motion.speed={self.speed!r} is invalid for kind='static': a moving target "
                             f"needs one of {TARGET_KINDS[1:]}")
        if self.heading is not None:
            set_(self, "heading", real_in("target_motion.heading", self.heading, -1e6, 1e6))
        set_(self, "heading_noise", real_in("target_motion.heading_noise", self.heading_noise, 0.0, 1e6))
        set_(self, "radius", real_in("target_motion.radius", self.radius, 0.0, low_open=True))
        check_bool("target_motion.clockwise", self.clockwise)
        set_(self, "clockwise", bool(self.clockwise))
        set_(self, "turn_rate", real_in("target_motion.turn_rate", self.turn_rate, 0.0, 1e6, low_open=True))

    @property
    def moving(self) -> bool:
        """Whether the target ever moves."""
        return self.kind != "static" and self.speed > 0.0

    @property
    def needs_draws(self) -> bool:
        """Whether the motion draws random numbers during the episode (not only at its start)."""
        return self.moving and self.kind == "random_walk" and self.heading_noise > 0.0


@dataclass(frozen=True)
class TargetState:
    """Per-environment target state: position, velocity, ``phase`` (the heading; for ``circle``
    the phase β(0) at t = 0) and ``centre`` (the circle's centre; for the others the position at
    t = 0). Each (B, 2) or (B,)."""

    pos: np.ndarray
    vel: np.ndarray
    phase: np.ndarray
    centre: np.ndarray


def init_target(motion: TargetMotion, start: tuple[float, float], headings: np.ndarray) -> TargetState:
    """The target at t = 0 for B environments; ``headings`` (B,) are the initial headings φ
    (the given one, or the episode's draw)."""
    B = headings.shape[0]
    pos = np.empty((B, 2))
    pos[:, 0], pos[:, 1] = start
    if not motion.moving:
        return TargetState(pos, np.zeros((B, 2)), np.zeros(B), pos.copy())
    s = motion.speed
    vel = s * np.stack([np.cos(headings), np.sin(headings)], axis=-1)
    if motion.kind == "circle":
        side = -1.0 if motion.clockwise else 1.0  # centre to the left of the heading when counter-clockwise
        normal = headings + side * 0.5 * np.pi
        centre = pos + motion.radius * np.stack([np.cos(normal), np.sin(normal)], axis=-1)
        beta = np.arctan2(pos[:, 1] - centre[:, 1], pos[:, 0] - centre[:, 0])
        return TargetState(pos, vel, beta, centre)
    return TargetState(pos, vel, headings.astype(np.float64), pos.copy())


@inline
def _escape(tx: float, ty: float, robots: np.ndarray, present: np.ndarray, radius: float):
    """(direction, has): the angle of −Σ_j u_j over the unit vectors u_j from the target (tx, ty)
    to the present robots j within ``radius`` (and not on it); ``has`` False where there are none
    or they balance out exactly. ``robots`` (n, 2), ``present`` (n,)."""
    mx, my = 0.0, 0.0
    near_any = False
    for j in range(robots.shape[0]):
        dx, dy = robots[j, 0] - tx, robots[j, 1] - ty
        d = np.hypot(dx, dy)
        near = present[j] and d <= radius and d > 0.0
        ux = dx / (d if d > 0.0 else 1.0) if near else 0.0
        uy = dy / (d if d > 0.0 else 1.0) if near else 0.0
        if j == 0:  # the sum starts from the first term, as numpy's reduction does
            mx, my = ux, uy
        else:
            mx, my = mx + ux, my + uy
        near_any = near_any or near
    return np.arctan2(-my, -mx), near_any and (mx != 0.0 or my != 0.0)


@kernel
def _escape_kernel(target, robots, present, radius, want, has):
    for b in prange(target.shape[0]):
        want[b], has[b] = _escape(target[b, 0], target[b, 1], robots[b], present[b], radius)


def escape_direction(target: np.ndarray, robots: np.ndarray, present: np.ndarray,
                     radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Direction (B,) away from the robots within ``radius`` of the target: the angle of the
    negated mean of their unit vectors; ``has`` (B,) is False where none is within (or they
    balance out exactly)."""
    B = target.shape[0]
    want, has = np.empty(B), np.empty(B, dtype=bool)
    _escape_kernel(np.asarray(target, np.float64), np.asarray(robots, np.float64), present, float(radius), want, has)
    return want, has


@inline
def _walk(x: float, y: float, phi: float, step: float) -> tuple[float, float]:
    """One physics step of length ``step`` = s·h along heading φ."""
    return x + step * np.cos(phi), y + step * np.sin(phi)


@inline
def _target_row(b, kind, pos, vel, phase, centre, times, s, h, radius, clockwise, noise_scale, increments,
                use_increments, turn, robots, present, d0_radius, traj, new_pos, new_vel, new_phase) -> None:
    """Environment b's target over the k physics instants ``times``: traj[:, b] (k, 2), and its
    state after them into new_pos[b], new_vel[b], new_phase[b]. ``kind`` codes TARGET_KINDS
    (moving kinds only); ``noise_scale`` = σ_φ·√h, ``turn`` = turn_rate·h (the evasive target's
    largest turn); ``robots`` (k, B, n, 2) and ``present`` (k, B, n) are read by ``evasive`` only."""
    k = traj.shape[0]
    if kind == 1:  # constant: p(t) = p(0) + v·t (centre holds p(0))
        for j in range(k):
            traj[j, b, 0] = centre[b, 0] + vel[b, 0] * times[j]
            traj[j, b, 1] = centre[b, 1] + vel[b, 1] * times[j]
        new_vel[b, 0], new_vel[b, 1] = vel[b, 0], vel[b, 1]
        new_phase[b] = phase[b]
    elif kind == 3:  # circle: β(t) = β(0) + (±s/ρ)·t about the centre
        rate = (-s if clockwise else s) / radius
        beta = 0.0
        for j in range(k):
            beta = phase[b] + rate * times[j]
            traj[j, b, 0] = centre[b, 0] + radius * np.cos(beta)
            traj[j, b, 1] = centre[b, 1] + radius * np.sin(beta)
        tangent = beta + (-0.5 * PI if clockwise else 0.5 * PI)
        new_vel[b, 0], new_vel[b, 1] = s * np.cos(tangent), s * np.sin(tangent)
        new_phase[b] = phase[b]
    else:  # random_walk (2) and evasive (4): sequential in the physics steps
        x, y, phi = pos[b, 0], pos[b, 1], phase[b]
        for j in range(k):
            if kind == 2:
                x, y = _walk(x, y, phi, s * h)
                if use_increments:
                    phi = phi + noise_scale * increments[b, j]
            else:  # evasive: turn (rate-bounded) towards the escape direction, then move
                want, has = _escape(x, y, robots[j, b], present[j, b], d0_radius)
                if has:
                    phi = phi + _clip(wrap(want - phi), -turn, turn)
                x, y = _walk(x, y, phi, s * h)
            traj[j, b, 0], traj[j, b, 1] = x, y
        phi = wrap(phi)
        new_vel[b, 0], new_vel[b, 1] = s * np.cos(phi), s * np.sin(phi)
        new_phase[b] = phi
    new_pos[b, 0], new_pos[b, 1] = traj[k - 1, b, 0], traj[k - 1, b, 1]


@kernel
def _target_kernel(kind, pos, vel, phase, centre, times, s, h, radius, clockwise, noise_scale, increments,
                   use_increments, turn, robots, present, d0_radius, traj, new_pos, new_vel, new_phase):
    """``_target_row`` for every environment: traj (k, B, 2), new_pos, new_vel (B, 2), new_phase (B,)."""
    for b in prange(traj.shape[1]):
        _target_row(b, kind, pos, vel, phase, centre, times, s, h, radius, clockwise, noise_scale, increments,
                    use_increments, turn, robots, present, d0_radius, traj, new_pos, new_vel, new_phase)


def advance_target(motion: TargetMotion, tgt: TargetState, h: float, k: int, dt: float,
                   increments: np.ndarray | None = None, robots: np.ndarray | None = None,
                   present: np.ndarray | None = None, d0_radius: float = 0.0,
                   t_start: float = 0.0, t_end: float | None = None) -> tuple[np.ndarray, TargetState]:
    """Advance the target by one control period dt = k·h, from t_start to t_end (= t_start + dt).

    Returns its positions at the k physics instants (k, B, 2) (the last one is the new position)
    and the new state. ``constant`` and ``circle`` are closed forms in the time since the start
    (no drift over long episodes: p(t) = p(0) + v·t, β(t) = β(0) + (s/ρ)·t); ``random_walk``
    and ``evasive`` integrate at h. ``increments`` (B, k): the random walk's standard normal draws;
    ``robots`` (k, B, n, 2) and ``present`` (k, B, n): the robots at the start of each physics
    step (``evasive`` flees those within ``d0_radius`` = 2R).
    """
    B = tgt.pos.shape[0]
    s = motion.speed
    times = t_start + np.arange(1, k + 1, dtype=np.float64) * h     # the physics instants
    times[-1] = t_start + dt if t_end is None else t_end
    kind = _KIND[motion.kind]
    if kind in (0, 4) and robots is None:
        raise ValueError("the evasive target needs the robots' positions")
    if robots is None:  # unused: arrays of the right types
        robots, present = np.zeros((k, B, 0, 2)), np.zeros((k, B, 0), dtype=bool)
    traj = np.empty((k, B, 2))
    new_pos, new_vel, new_phase = np.empty((B, 2)), np.empty((B, 2)), np.empty(B)
    _target_kernel(kind, tgt.pos, tgt.vel, tgt.phase, tgt.centre, times, float(s), float(h), float(motion.radius),
                   motion.clockwise, motion.heading_noise * np.sqrt(h),
                   tgt.phase[:, None] if increments is None else np.asarray(increments, np.float64),
                   increments is not None, motion.turn_rate * h, np.asarray(robots, np.float64),
                   np.ascontiguousarray(present),  # one compiled layout (a view would add a second)
                   float(d0_radius), traj, new_pos, new_vel, new_phase)
    if kind in (1, 3):  # closed forms: the phase and centre stay those of t = 0
        return traj, TargetState(new_pos, tgt.vel if kind == 1 else new_vel, tgt.phase, tgt.centre)
    return traj, TargetState(new_pos, new_vel, new_phase, tgt.centre)
