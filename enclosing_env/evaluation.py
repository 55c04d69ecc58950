"""Roll a policy over many episodes at once in ``BatchSim`` and measure the task's metrics (``docs/metrics.md``).

**Identical starts.** Episode k's initial state depends only on (config, seed, k): it is drawn by
``core.scenarios.initial_states(config, seed, [k])`` from its own random stream. It never depends
on the policy, on the batch size, or on the other episodes. Two policies evaluated with the same
config and seed therefore face exactly the same starts, and ``batch_size`` changes nothing but speed.

**Sampling.** An episode of N = ``config.n_steps`` steps has N + 1 samples, k = 0 … N at
t = k·dt; sample 0 is the reset state. Every per-instant quantity (spacing and orbit errors,
formation-holds, minimum distance, …) is taken from the simulator's ``TeamMetrics`` and
``Measurements`` (``core.metrics``, ``core.sensing``); nothing is recomputed here. Metrics are
accumulated step by step (``MetricAccumulator``), so no trajectory is stored unless asked.

Per-episode columns (``METRIC_COLUMNS``):

=========================  =====================================================================
episode                    episode index k (its start is a function of (config, seed, k))
success, success_fine      the formation holds at *every* sample of the final window (the last
                           ``final_window`` = 5 s), at ``config.tol`` / ``tol_fine``: the
                           benchmark's success (holding at the last instant is not enough)
converged                  the formation holds at tolerance ``config.tol`` at the last sample
convergence_time           start of the final unbroken run of holding samples (s); NaN if not
converged_fine, …_time_fine  the same at ``config.tol_fine``
final_spacing_error        mean of e_ψ over the last round(final_window/dt) samples (the last 5 s)
final_y_error              max_i |y_e| at the last sample (m)
final_theta_error          max_i |θ_e| at the last sample (rad)
final_in_range             robots in D0 \\ Z0 at the last sample
final_hold_fraction, …_fine  fraction of the final-window samples at which the formation holds
                           (robust where "holds at the last sample" is a coin flip: an error
                           floor near the tolerance makes holds flicker)
steady_y_error, …_theta_error  mean over the final window of max|y_e| and max|θ_e| (the
                           steady errors: under noise or a moving target they do not vanish)
settle_time_spacing, _y, _theta  earliest t after which e_ψ, max|y_e|, max|θ_e| stay below
                           ``config.tol`` (NaN if above at the end): which error limits convergence
min_distance               minimum pairwise distance (m) over the episode **at physics
                           resolution** (every physics step h <= 0.01 s, not only at control
                           instants: a pair can pass within millimetres between two instants)
start_min_distance         the minimum pairwise distance of the start (m): a pair born closer than
                           5 cm is no controller's doing
near_collisions            near-collision *events* (physics resolution): times a pair of robots came strictly closer
                           than ``near_distance`` — a pair counts once per entry into that
                           distance (a pair already closer at t = 0 counts once)
near_pairs                 distinct pairs that were ever closer than ``near_distance``
control_effort             Σ over robots and steps of (v² + ω²)·dt, with the applied (clipped)
                           physical actions — a Riemann sum that is exact for ZOH inputs
saturations                robot-steps whose action was clipped to the bounds
time_all_in_range          first t at which all robots are in D0 \\ Z0 (s); NaN if never
d0_exits                   robot-events (physics resolution): in D0 (d ≤ 2R) at one physics
                           instant, outside at the next (alive robots)
z0_entries                 robot-events (physics resolution): in Z0 (d < r0) at an instant and
                           not at the previous one (a robot starting in Z0 counts once)
n_alive                    robots still in the team at the end (failures)
failure_time               the instant robots failed (s); NaN without a failure
reformation_time           convergence time counted from the failure instant (s); NaN if no
                           failure or not re-formed
=========================  =====================================================================

Under the world models, every quantity is the truth (never what the robots measured), taken
over the alive robots with spacing 2π/n_alive, and θ_e in the target's frame.

Optionally (``record_spacing=True``) the spacing error e_ψ of every episode is kept every
``spacing_stride`` steps as float32 (T, episodes); ``Evaluation.spacing_quantiles`` then gives
exact per-time quantiles over episodes (of the float32 values).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .core.config import EnclosingConfig, safe_repr
from .core.metrics import ConvergenceTracker, TeamMetrics, close_pairs
from .core.sim import BatchSim, StepResult
from .core.state import PhysicsTrace
from .policies.base import Policy

#: ``evaluate``'s per-sample hook: (sample k, the simulator at it, the observations (B, n, obs_dim)
#: at it, the step's result or None at k = 0).
Observer = Callable[[int, BatchSim, np.ndarray, StepResult | None], None]

#: Column names of one episode's row, in order.
METRIC_COLUMNS: tuple[str, ...] = (
    "episode", "success", "success_fine", "converged", "convergence_time", "converged_fine",
    "convergence_time_fine", "final_spacing_error", "final_y_error", "final_theta_error", "final_in_range",
    "final_hold_fraction", "final_hold_fraction_fine", "steady_y_error", "steady_theta_error",
    "settle_time_spacing", "settle_time_y", "settle_time_theta", "min_distance", "start_min_distance",
    "near_collisions", "near_pairs", "control_effort", "saturations", "time_all_in_range",
    "d0_exits", "z0_entries", "n_alive", "failure_time", "reformation_time",
)
INT_COLUMNS = frozenset({"episode", "final_in_range", "near_collisions", "near_pairs", "saturations",
                         "d0_exits", "z0_entries", "n_alive"})
BOOL_COLUMNS = frozenset({"converged", "converged_fine", "success", "success_fine"})


#: Two robots closer than this (m) have collided: the safety figures' threshold (``pair_below_5cm_rate``,
#: ``safe_success_rate``).
COLLISION_DISTANCE = 0.05

#: e_ψ is recorded for spacing-error bands at this interval (s), or every step when dt is larger.
SPACING_RECORD_INTERVAL = 0.05


def spacing_stride(dt: float) -> int:
    """Steps between recorded e_ψ samples: ``SPACING_RECORD_INTERVAL``, or 1 when dt is larger."""
    return max(1, round(SPACING_RECORD_INTERVAL / dt))


def window_samples(n_steps: int, dt: float, final_window: float) -> int:
    """Number of final samples averaged for ``final_spacing_error``: round(final_window/dt),
    at least 1 and at most all N + 1 samples."""
    return int(min(n_steps + 1, max(1, round(final_window / dt))))


class MetricAccumulator:
    """Per-episode metrics of B episodes, updated one sample at a time.

    Feed ``update(k, …)`` for k = 0, 1, …, n_steps in order (k = 0 is the reset state, without
    actions), then read ``result()``. Inputs are plain arrays, so synthetic trajectories can be
    fed in tests exactly as the simulator's are. ``tol`` (``config.tol``) is the tolerance of the
    settling times; formation-holds comes ready-made in ``TeamMetrics`` (both tolerances).
    """

    def __init__(self, batch: int, n_agents: int, n_steps: int, dt: float, near_distance: float = 0.1,
                 final_window: float = 5.0, spacing_stride: int | None = None, tol: float = 0.05) -> None:
        if near_distance < 0 or not math.isfinite(near_distance):
            raise ValueError(f"near_distance={near_distance!r} is invalid: must be finite and >= 0")
        if final_window <= 0:
            raise ValueError(f"final_window={final_window!r} is invalid: must be > 0")
        if spacing_stride is not None and spacing_stride < 1:
            raise ValueError(f"spacing_stride={spacing_stride!r} is invalid: must be >= 1")
        self.B, self.n, self.n_steps, self.dt = batch, n_agents, n_steps, dt
        self.near_distance = float(near_distance)
        self.tol = float(tol)
        self._window_from = n_steps + 1 - window_samples(n_steps, dt, final_window)
        self._k = 0
        B, n = batch, n_agents
        self._conv = ConvergenceTracker(B)
        self._conv_fine = ConvergenceTracker(B)
        self._settle = [ConvergenceTracker(B) for _ in range(3)]  # e_ψ, max|y_e|, max|θ_e| < tol
        self._window_sum = np.zeros(B)
        self._window_holds = np.zeros(B, dtype=np.int64)
        self._window_holds_fine = np.zeros(B, dtype=np.int64)
        self._window_count = 0
        self._min_distance = np.full(B, np.inf)
        self._start_min = np.full(B, np.inf)
        n_pairs = n * (n - 1) // 2
        self._prev_close = np.zeros((B, n_pairs), dtype=bool)   # pairs closer than near_distance now
        self._prev_rows = np.zeros(0, dtype=np.int64)              # environments with such a pair
        self._near_ever = np.zeros((B, n_pairs), dtype=bool)
        self._near_events = np.zeros(B, dtype=np.int64)
        self._effort = np.zeros(B)
        self._saturations = np.zeros(B, dtype=np.int64)
        self._first_all_in = np.full(B, np.nan)
        self._prev_in_d0 = np.zeros((B, n), dtype=bool)
        self._prev_in_z0 = np.zeros((B, n), dtype=bool)
        self._d0_exits = np.zeros(B, dtype=np.int64)
        self._z0_entries = np.zeros(B, dtype=np.int64)
        self._window_y = np.zeros(B)
        self._window_th = np.zeros(B)
        self._n_alive = np.full(B, n, dtype=np.int64)
        self._failure_time = np.full(B, np.nan)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._stride = spacing_stride
        self.spacing: np.ndarray | None = None
        if spacing_stride is not None:
            self.spacing = np.empty((n_steps // spacing_stride + 1, B), dtype=np.float32)

    def update(self, k: int, team: TeamMetrics, in_d0: np.ndarray, in_range: np.ndarray, pos: np.ndarray,
               actions: np.ndarray | None = None, clipped: np.ndarray | None = None,
               trace: PhysicsTrace | None = None, alive: np.ndarray | None = None) -> None:
        """Account for sample k at t = k·dt.

        ``team``: the instant's ``TeamMetrics`` (each (B,)); ``in_d0``, ``in_range``: (B, n) from
        ``Measurements``; ``pos``: (B, n, 2) positions (only used for pairs closer than
        ``near_distance``); ``actions`` (B, n, 2) applied physical (v, ω) and ``clipped`` (B, n)
        over the step that ended at this sample (None at k = 0). ``trace``: the step at physics
        resolution (``StepResult.trace``): the safety quantities (distances, near collisions,
        D0 exits, Z0 entries) are then taken at every physics instant of the step instead of at
        this sample only. ``alive`` (B, n): the team after the step (failures).
        """
        if k != self._k or k > self.n_steps:
            raise ValueError(f"sample k={k} out of order: expected k={self._k} (at most {self.n_steps})")
        self._k += 1
        t = k * self.dt
        self._conv.update(team.holds, t)
        self._conv_fine.update(team.holds_fine, t)
        for tracker, err in zip(self._settle, (team.spacing_error, team.y_error, team.theta_error)):
            tracker.update(err < self.tol, t)  # the same strict test as core.metrics.formation_holds
        if k >= self._window_from:
            self._window_sum += team.spacing_error
            self._window_holds += team.holds
            self._window_holds_fine += team.holds_fine
            self._window_count += 1
        if alive is not None:
            n_alive = alive.sum(axis=1)
            dropped = (n_alive < self._n_alive) & np.isnan(self._failure_time)
            self._failure_time[dropped] = t
            self._n_alive = n_alive
        if k >= self._window_from:
            self._window_y += team.y_error
            self._window_th += team.theta_error
        if actions is not None:
            self._effort += np.einsum("bnc,bnc->b", actions, actions) * self.dt
        if clipped is not None:
            self._saturations += clipped.sum(axis=1)
        first = np.isnan(self._first_all_in) & team.all_in_range
        self._first_all_in[first] = t
        if k == 0:
            self._start_min = np.array(team.min_distance, dtype=np.float64)
        if trace is None:
            in_z0 = in_d0 & ~in_range  # D0 \ (D0 \ Z0) = Z0, since r0 < 2R: no second definition of Z0
            self._safety(k == 0, team.min_distance, pos, in_d0, in_z0, None, None)
        else:  # every physics instant of the step, in order
            for j in range(trace.positions.shape[0]):
                self._safety(False, trace.min_distance[j], trace.positions[j], trace.in_d0[j], trace.in_z0[j],
                             trace.alive[j], trace.present[j])
        if self._stride is not None and k % self._stride == 0:
            self.spacing[k // self._stride] = team.spacing_error
        self._last = (team.y_error, team.theta_error, in_range.sum(axis=1))

    def _safety(self, first: bool, min_distance: np.ndarray, pos: np.ndarray, in_d0: np.ndarray,
                in_z0: np.ndarray, alive: np.ndarray | None, present: np.ndarray | None) -> None:
        """One instant of the safety record: distances, near collisions, D0 exits, Z0 entries."""
        np.minimum(self._min_distance, min_distance, out=self._min_distance)
        self._update_pairs(min_distance, pos, present)
        if alive is not None and not alive.all():
            in_d0 = in_d0 | ~alive  # a failed robot cannot exit nor enter anything
            in_z0 = in_z0 & alive
        if not first:
            self._d0_exits += (self._prev_in_d0 & ~in_d0).sum(axis=1)
        self._z0_entries += (in_z0 & ~self._prev_in_z0).sum(axis=1)
        self._prev_in_d0, self._prev_in_z0 = in_d0, in_z0

    def _update_pairs(self, min_distance: np.ndarray, pos: np.ndarray, present: np.ndarray | None = None) -> None:
        # Pairwise distances are O(n²): compute them only in the environments where some pair is
        # close (min_distance < near_distance, the same strict test as close_pairs), and touch only
        # those rows and the ones that were close at the previous sample (whose entry state resets).
        near = np.flatnonzero(min_distance < self.near_distance)
        if near.size == 0 and self._prev_rows.size == 0:
            return
        close = close_pairs(pos[near], self.near_distance, None if present is None else present[near])
        self._near_events[near] += (close & ~self._prev_close[near]).sum(axis=1)
        self._near_ever[near] |= close
        self._prev_close[self._prev_rows] = False
        self._prev_close[near] = close
        self._prev_rows = near

    def result(self, episode_ids: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The columns of ``METRIC_COLUMNS`` for the B episodes (call after sample n_steps)."""
        if self._k != self.n_steps + 1 or self._last is None:
            raise RuntimeError(f"only {self._k} of {self.n_steps + 1} samples were fed")
        conv, conv_fine = self._conv.result(), self._conv_fine.result()
        y_err, th_err, n_in = self._last
        ids = np.arange(self.B) if episode_ids is None else np.asarray(episode_ids, dtype=np.int64)
        full = self._window_count
        fail = self._failure_time
        reform = np.where(np.isnan(fail) | np.isnan(conv), np.nan, np.maximum(conv - fail, 0.0))
        return {
            "episode": ids,
            "success": self._window_holds == full, "success_fine": self._window_holds_fine == full,
            "converged": ~np.isnan(conv), "convergence_time": conv,
            "converged_fine": ~np.isnan(conv_fine), "convergence_time_fine": conv_fine,
            "final_spacing_error": self._window_sum / self._window_count,
            "final_y_error": np.asarray(y_err, dtype=np.float64),
            "final_theta_error": np.asarray(th_err, dtype=np.float64),
            "final_in_range": np.asarray(n_in, dtype=np.int64),
            "final_hold_fraction": self._window_holds / self._window_count,
            "final_hold_fraction_fine": self._window_holds_fine / self._window_count,
            "steady_y_error": self._window_y / full,
            "steady_theta_error": self._window_th / full,
            "settle_time_spacing": self._settle[0].result(),
            "settle_time_y": self._settle[1].result(),
            "settle_time_theta": self._settle[2].result(),
            "min_distance": self._min_distance.copy(),
            "start_min_distance": self._start_min.copy(),
            "near_collisions": self._near_events.copy(),
            "near_pairs": self._near_ever.sum(axis=1).astype(np.int64),
            "control_effort": self._effort.copy(),
            "saturations": self._saturations.copy(),
            "time_all_in_range": self._first_all_in.copy(),
            "d0_exits": self._d0_exits.copy(),
            "z0_entries": self._z0_entries.copy(),
            "n_alive": self._n_alive.copy(),
            "failure_time": fail.copy(),
            "reformation_time": reform,
        }


@dataclass
class Evaluation:
    """What ``evaluate`` returns: per-episode columns plus what is needed to reproduce them."""

    columns: dict[str, np.ndarray]
    config: EnclosingConfig
    seed: int
    near_distance: float
    final_window: float
    wall_time: float
    spacing_times: np.ndarray | None = None     # (T,) s, when record_spacing
    spacing: np.ndarray | None = None           # (T, episodes) float32 e_ψ, when record_spacing
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.columns["episode"])

    def rows(self) -> list[dict[str, Any]]:
        """One dict per episode, plain Python scalars, columns in ``METRIC_COLUMNS`` order."""
        return rows_of(self.columns)

    def spacing_quantiles(self, qs: Sequence[float] = (0.05, 0.5, 0.95)) -> tuple[np.ndarray, np.ndarray]:
        """(times (T,), quantiles (len(qs), T)) of e_ψ over episodes at each recorded time.
        Exact (``np.quantile``, linear interpolation) over the stored float32 values."""
        if self.spacing is None or self.spacing_times is None:
            raise ValueError("spacing error was not recorded: call evaluate(..., record_spacing=True)")
        return self.spacing_times, np.quantile(self.spacing, np.asarray(qs), axis=1)


def evaluate(policy: Policy, config: EnclosingConfig, episodes: int, seed: int = 0, *, batch_size: int = 1000,
             near_distance: float = 0.1, final_window: float = 5.0, record_spacing: bool = False,
             spacing_stride: int = 1, first_episode: int = 0, progress: bool = False,
             progress_desc: str | None = None, observer: Observer | None = None,
             split: str = "test") -> Evaluation:
    """Roll ``policy`` (anything with ``act(obs (B, n, obs_dim)) -> (B, n, 2)``) over ``episodes``
    episodes, ``batch_size`` at a time, and return one row of ``METRIC_COLUMNS`` per episode.

    The episodes are k = first_episode … first_episode + episodes − 1. Identical-starts guarantee:
    episode k starts from ``core.scenarios.initial_states(config, seed, [k])``, which depends only
    on (config, seed, k) — never on the policy or the batch size — so two policies evaluated with
    the same config and seed face exactly the same starts, and the rows do not depend on
    ``batch_size`` (for a policy that acts on each observation independently). The policy's
    actions are physical (v, ω) whatever ``config.action_mode``. A stateful policy (one with a
    ``reset()`` method, such as ``policies.onboard.Estimator``) is reset after every batch's
    reset, before its first action.
    ``near_distance``: the near-collision distance (m); ``final_window``: the length (s) of the final
    window (success, steady errors); ``record_spacing``: keep e_ψ every ``spacing_stride`` steps.
    ``split``: the stream family of the starts and world-model draws (``core.streams``): "test"
    (default; published tables), "validation" (model selection during training) or "train".
    Every world model of ``config`` applies; the metrics are the truth, at physics resolution.
    ``observer``: called as ``observer(k, sim, obs, result)`` at every sample of every batch —
    k = 0 after the reset (``result`` None), then after step k with its ``StepResult`` — so that other
    records (a trajectory for figures, counts) come from this one rollout loop instead of a second.
    """
    config = EnclosingConfig.from_kwargs(config=config)  # an EnclosingConfig or a dict of its fields
    for name, value, low in (("episodes", episodes, 1), ("batch_size", batch_size, 1),
                             ("first_episode", first_episode, 0), ("seed", seed, 0),
                             ("spacing_stride", spacing_stride, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
    _check_number("near_distance", near_distance, strict=False)
    _check_number("final_window", final_window, strict=True)
    for name, flag in (("record_spacing", record_spacing), ("progress", progress)):
        if not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"{name}={safe_repr(flag)} is invalid: must be True or False")
    if not callable(getattr(policy, "act", None)):
        raise ValueError(f"policy {safe_repr(policy)} has no act(obs) method")
    if observer is not None and not callable(observer):
        raise ValueError(f"observer={safe_repr(observer)} is invalid: must be callable(k, sim, obs, result)")
    reset_policy = getattr(policy, "reset", None)
    if reset_policy is not None and not callable(reset_policy):
        raise ValueError(f"policy {safe_repr(policy)} has a reset attribute that is not callable")
    N, dt = config.n_steps, config.dt
    stride = spacing_stride if record_spacing else None
    ids_all = np.arange(first_episode, first_episode + episodes)
    batches = [ids_all[i:i + batch_size] for i in range(0, episodes, batch_size)]
    parts: list[dict[str, np.ndarray]] = []
    spacing_parts: list[np.ndarray] = []
    bar = None  # started by the first step: a first run compiles until then, and a bar would sit at 0 %
    sims: dict[int, BatchSim] = {}
    t0 = time.perf_counter()
    try:
        for b, ids in enumerate(batches, 1):
            B = len(ids)
            sim = sims.get(B) or sims.setdefault(B, BatchSim(config, B, split=split))
            obs = sim.reset(seed=seed, episodes=ids)
            if reset_policy is not None:
                reset_policy()  # a stateful controller (an estimator) starts its episodes afresh
            acc = MetricAccumulator(B, config.n_agents, N, dt, near_distance, final_window, stride, config.tol)
            m = sim.measurements
            acc.update(0, sim.team, m.in_d0, m.in_range, sim.state[..., :2], alive=sim.alive)
            if observer is not None:
                observer(0, sim, obs, None)
            for k in range(1, N + 1):
                res = sim.step(policy.act(obs))
                obs, m = res.obs, res.measurements
                acc.update(k, res.team, m.in_d0, m.in_range, sim.state[..., :2], res.physical_actions, res.clipped,
                           trace=res.trace, alive=res.alive)
                if observer is not None:
                    observer(k, sim, obs, res)
                if bar is None and progress:
                    bar = _progress_bar(episodes * N, progress_desc or f"evaluate n={config.n_agents}", progress)
                if bar is not None and (k % 100 == 0 or k == N):
                    bar.update(B * (k - 100 * ((k - 1) // 100)))  # the steps since the last update
                    bar.set_postfix_str(f"batch {b}/{len(batches)}", refresh=False)
            parts.append(acc.result(ids))
            if acc.spacing is not None:
                spacing_parts.append(acc.spacing)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    columns = {name: np.concatenate([p[name] for p in parts]) for name in METRIC_COLUMNS}
    ev = Evaluation(columns, config, int(seed), float(near_distance), float(final_window), wall,
                    meta={"batch_size": int(batch_size), "first_episode": int(first_episode), "split": split,
                          "episodes": int(episodes), "policy": _policy_name(policy)})
    if stride is not None:
        ev.spacing = np.concatenate(spacing_parts, axis=1)
        ev.spacing_times = np.arange(ev.spacing.shape[0]) * stride * dt
    return ev


def _check_number(name: str, value: Any, strict: bool) -> None:
    """A finite real number > 0 (``strict``) or >= 0; ``ValueError`` naming it otherwise."""
    ok = (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
          and math.isfinite(value) and (value > 0 if strict else value >= 0))
    if not ok:
        raise ValueError(f"{name}={safe_repr(value)} is invalid: must be a finite number {'>' if strict else '>='} 0")


def _progress_bar(total: int, desc: str, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm.auto import tqdm  # lazy: the library itself does not need tqdm

    # Counted in episode-steps, updated inside a batch: one big batch would otherwise sit at 0 %.
    return tqdm(total=total, desc=desc, unit="step", unit_scale=True, dynamic_ncols=True)


def _policy_name(policy: Any) -> str:
    return getattr(policy, "name", None) or type(policy).__name__


# ---------------------------------------------------------------------- summaries (files: ``reporting``)
RowsLike = Evaluation | Mapping[str, Sequence[Any]] | Sequence[Mapping[str, Any]]


def as_columns(rows: RowsLike) -> dict[str, np.ndarray]:
    """Columns (name → array) from an ``Evaluation``, a column mapping or a list of row dicts."""
    if isinstance(rows, Evaluation):
        return rows.columns
    if isinstance(rows, Mapping):
        return {k: np.asarray(v) for k, v in rows.items()}
    if isinstance(rows, (str, bytes)) or not isinstance(rows, Sequence):
        raise ValueError(f"rows={safe_repr(rows)} are invalid: expected an Evaluation, a column mapping "
                         "or a list of row dicts")
    rows = list(rows)
    if not rows:
        raise ValueError("no episodes to summarise")
    if not all(isinstance(r, Mapping) for r in rows):
        raise ValueError(f"rows are invalid: every row must be a dict of columns ({safe_repr(rows)})")
    return {k: np.asarray([r[k] for r in rows]) for k in rows[0]}


def _nan_stat(fn: Any, x: np.ndarray) -> float:
    return float(fn(x)) if x.size else math.nan


def safe_episodes(c: Mapping[str, np.ndarray]) -> np.ndarray:
    """(episodes,) bool: no pair came closer than ``COLLISION_DISTANCE``, no robot left D0 and none
    entered Z0 (all at physics resolution): the benchmark's safety goal, per episode. A pair the
    start already put closer than 5 cm counts too: it is the same for every controller."""
    return ((np.asarray(c["min_distance"], dtype=np.float64) >= COLLISION_DISTANCE)
            & (np.asarray(c["d0_exits"]) == 0) & (np.asarray(c["z0_entries"]) == 0))


def summarize(rows: RowsLike) -> dict[str, float]:
    """Episode-level summary: success rates (the formation held through the final window, at tol
    and tol_fine) and converged rates (held at the end); median, 95th percentile (linear
    interpolation) and max convergence time over the *successful* episodes (NaN if none); the
    means of the other columns, the steady errors, re-formation after failures, and the safety
    figures (worst minimum distance, the share of episodes with a pair closer than 5 cm / 10 cm,
    with a D0 exit, a Z0 entry), and the *safe* success rates: the share of episodes that
    succeeded and were safe throughout (``safe_episodes``)."""
    c = as_columns(rows)
    missing = [name for name in METRIC_COLUMNS if name not in c]
    if missing:
        raise ValueError(f"rows are invalid: missing column(s) {missing} (columns are evaluation.METRIC_COLUMNS)")
    out: dict[str, float] = {"episodes": float(len(c["episode"]))}
    safe = safe_episodes(c)
    for suffix in ("", "_fine"):
        conv = np.asarray(c["converged" + suffix], dtype=bool)
        # success holds the formation for the whole final window (older files: at the end only)
        ok = np.asarray(c["success" + suffix], dtype=bool) if "success" + suffix in c else conv
        ct = np.asarray(c["convergence_time" + suffix], dtype=np.float64)[ok]
        out["success_rate" + suffix] = float(ok.mean())
        out["safe_success_rate" + suffix] = float((ok & safe).mean())
        out["converged_rate" + suffix] = float(conv.mean())
        out["convergence_time_median" + suffix] = _nan_stat(np.median, ct)
        out["convergence_time_p95" + suffix] = _nan_stat(lambda x: np.percentile(x, 95), ct)
        out["convergence_time_max" + suffix] = _nan_stat(np.max, ct)
    for name in ("final_spacing_error", "final_y_error", "final_theta_error", "final_in_range",
                 "final_hold_fraction", "final_hold_fraction_fine", "min_distance",
                 "near_collisions", "near_pairs", "control_effort", "saturations", "d0_exits", "z0_entries"):
        out[name + "_mean"] = float(np.mean(np.asarray(c[name], dtype=np.float64)))
    for name in ("steady_y_error", "steady_theta_error", "n_alive"):
        if name in c:
            out[name + "_mean"] = float(np.mean(np.asarray(c[name], dtype=np.float64)))
    for name in ("settle_time_spacing", "settle_time_y", "settle_time_theta", "reformation_time"):
        if name not in c:
            continue
        st = np.asarray(c[name], dtype=np.float64)
        out[name + "_median"] = _nan_stat(np.median, st[~np.isnan(st)])
    if "failure_time" in c:
        ft = np.asarray(c["failure_time"], dtype=np.float64)
        rt = np.asarray(c["reformation_time"], dtype=np.float64)
        out["failure_rate"] = float(np.mean(~np.isnan(ft)))
        # of the episodes with a failure, the share that re-formed and held to the end
        out["reformed_rate"] = float(np.mean(~np.isnan(rt[~np.isnan(ft)]))) if (~np.isnan(ft)).any() else math.nan
    md = np.asarray(c["min_distance"], dtype=np.float64)
    out["pair_below_5cm_rate"] = float(np.mean(md < COLLISION_DISTANCE))
    out["safe_rate"] = float(safe.mean())
    out["pair_below_10cm_rate"] = float(np.mean(md < 0.1))
    # a pair already closer than 5 cm at the start: no controller can avoid it (uniform starts)
    out["start_pair_below_5cm_rate"] = float(np.mean(np.asarray(c["start_min_distance"], dtype=np.float64)
                                                      < COLLISION_DISTANCE))
    tin = np.asarray(c["time_all_in_range"], dtype=np.float64)
    out["all_in_range_rate"] = float(np.mean(~np.isnan(tin)))
    out["time_all_in_range_mean"] = _nan_stat(np.mean, tin[~np.isnan(tin)])
    out["min_distance_min"] = float(np.min(c["min_distance"]))
    out["near_collision_rate"] = float(np.mean(np.asarray(c["near_collisions"]) > 0))
    out["d0_exit_rate"] = float(np.mean(np.asarray(c["d0_exits"]) > 0))
    out["z0_entry_rate"] = float(np.mean(np.asarray(c["z0_entries"]) > 0))
    return out


def _scalar(v: Any, name: str) -> Any:
    if name in BOOL_COLUMNS:
        return bool(v)
    if name in INT_COLUMNS:
        return int(v)
    return float(v)


def rows_of(c: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """One dict of plain Python scalars per episode, ``METRIC_COLUMNS`` first, from columns."""
    names = [n for n in METRIC_COLUMNS if n in c] + [n for n in c if n not in METRIC_COLUMNS]
    return [{n: _scalar(c[n][i], n) for n in names} for i in range(len(c["episode"]))]
