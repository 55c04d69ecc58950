"""The leaderboard: every controller under every world-model family, at several team sizes, on
the same held-out starts.

A *family* is one representative condition of each world model of docs/world_models.md, taken
from the presets of ``core.config.PRESETS`` (``FAMILIES``): the ideal world, ``noisy`` (1 cm /
0.01 rad on every reading), ``dropout`` (a fifth of the readings lost), the target moving at
0.3 m/s in each way it can (``constant``, ``random_walk``, ``circle``, ``evasive``),
``actuators`` (10 % noise on v and ω) and one failure of each mode (``failures``: a robot
vanishes; ``stall``: a robot stops), a third to half-way through the episode.

A *cell* is (entry, n, family): ``episodes`` episodes from the test split's starts of ``seed`` —
episode k starts from the same state and sees the same noise, failure and target draws in every
row of a given n (``core.streams``). Each cell is judged by ``evaluation.evaluate`` at physics
resolution with ``near_distance`` = 0.1 m; its row holds ``summarize``'s figures (``ROW_KEYS``).

An *entry* is anything with ``label``, ``cell_config(config) -> config`` (the cell's
configuration as this controller sees it: e.g. with the observation groups it reads) and
``build(config) -> policy``; ``Registered(spec)`` is the entry of a registered controller or a
``module:callable``. Entries must pickle (they travel to Ray workers): a module-level class
with plain fields does.

``run_leaderboard(entries, base, ns, families, episodes, seed, address=None)`` evaluates the
cells one after another here, or — with ``address`` — as one Ray task per cell on the cluster at
that address (``"local"`` starts one on this machine); the evaluation is deterministic by seed, so
both give the same rows (``wall_time_s`` aside). ``markdown``, ``winners`` and ``plot`` report them;
``winners`` also names the controllers whose success the cell's episodes cannot tell from the
best's (``stats.fisher_exact``): 38/40 against 40/40 is not a loss (p = 0.49). It ranks by the
benchmark's success or, with ``key="safe_success_rate"``, by *safe* success: the episodes that
succeeded with no pair closer than 0.05 m, no D0 exit and no Z0 entry (``evaluation.safe_episodes``),
so that a controller does not win a cell by success it bought with collisions.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .core.config import PRESETS, EnclosingConfig
from .evaluation import evaluate, summarize
from .policies.registry import make_policy, with_required_extras
from .robustness import TARGET_KINDS, Condition
from .stats import ALPHA, fisher_exact

#: Team sizes of the full leaderboard.
TEAM_SIZES: tuple[int, ...] = (3, 5, 8, 12)
#: The near-collision distance (m) of the safety columns.
NEAR_DISTANCE = 0.1
#: Default budget: episodes per cell and episode length (s). Measured: the full default run (7
#: controllers x 10 families x 4 team sizes = 280 cells) took 10.6 min wall on 2 CPU cores shared
#: with another job (load ~5); n = 3 / 5 / 8 / 12 cells ~1.8 / 2.2 / 2.5 / 3.9 s each.
EPISODES = 40
MAX_TIME = 60.0
#: ``--quick``: a smoke test of every row (CI), seconds in all.
QUICK = dict(ns=(3,), episodes=2, max_time=8.0)

_WORLD_FIELDS = ("target_motion", "sensor_noise", "actuator_noise", "failures")


def _preset(name: str) -> dict[str, Any]:
    return dict(PRESETS[name])


def families(kinds: Iterable[str] = TARGET_KINDS, speed: float | None = None,
             failure_time: tuple[float, float] | None = None) -> list[Condition]:
    """One condition per world-model family, from the presets (the ideal world first).

    ``speed``: the moving target's speed (default: the ``moving`` preset's 0.3 m/s), one row per
    motion ``kind``; ``failure_time``: when the failure happens (default: the presets' 20–30 s).
    The presets' ``obs_extras`` (``age`` for dropout, ``rates`` for a moving target) are kept in
    the overrides: ``cell_config`` adds them to the controller's own groups.
    """
    out = [Condition("ideal", "ideal", 0.0, {})]
    out.append(Condition("noisy", "noise", 0.01, _preset("noisy")))
    out.append(Condition("dropout", "dropout", 0.2, _preset("dropout")))
    moving = _preset("moving")
    v = moving["target_motion"]["speed"] if speed is None else float(speed)
    for k in kinds:
        out.append(Condition(f"moving {k}", "target", v,
                             {**moving, "target_motion": {**moving["target_motion"], "kind": k, "speed": v}}, k))
    out.append(Condition("actuators", "actuators", 0.1, _preset("actuators")))
    for name, mode in (("failures", "vanish"), ("stall", "stall")):
        ov = _preset(name)
        if failure_time is not None:
            ov["failures"] = {**ov["failures"], "time": tuple(failure_time)}
        out.append(Condition(name, "failure", 1.0, ov, mode))
    return out


def condition_config(base: EnclosingConfig, n: int, cond: Condition) -> EnclosingConfig:
    """The world of a cell: ``base`` at ``n`` robots under ``cond`` (its observation groups added
    to the base's, never replacing them)."""
    ov = dict(cond.overrides)
    extras = tuple(ov.pop("obs_extras", ()))
    cfg = base.replace(n_agents=n, **ov)
    need = tuple(g for g in extras if g not in cfg.obs_extras)
    return cfg.replace(obs_extras=cfg.obs_extras + need) if need else cfg


class Entry(Protocol):
    label: str

    def cell_config(self, config: EnclosingConfig) -> EnclosingConfig: ...

    def build(self, config: EnclosingConfig) -> Any: ...


@dataclass(frozen=True)
class Registered:
    """A registered controller (or ``module:callable``) as a leaderboard entry: its cell
    configuration has the observation groups it needs (``with_required_extras``)."""

    spec: str
    seed: int | None = None

    @property
    def label(self) -> str:
        return self.spec

    def cell_config(self, config: EnclosingConfig) -> EnclosingConfig:
        return with_required_extras(config, self.spec)

    def build(self, config: EnclosingConfig) -> Any:
        with warnings.catch_warnings():  # the paper's k1 is 0.17 % over its bound: documented
            warnings.simplefilter("ignore", UserWarning)
            return make_policy(self.spec, config, seed=self.seed)


#: Columns of the leaderboard CSV: the cell, then ``summarize`` keys, then the wall time.
ROW_KEYS: tuple[str, ...] = (
    "policy", "n", "condition", "family", "kind", "level", "episodes",
    "success_rate", "success_rate_fine", "safe_success_rate", "convergence_time_median", "convergence_time_p95",
    "steady_y_error_mean", "steady_theta_error_mean", "final_spacing_error_mean",
    "min_distance_min", "pair_below_10cm_rate", "near_collision_rate", "d0_exit_rate", "z0_entry_rate",
    "control_effort_mean", "reformed_rate", "wall_time_s",
)
_SUMMARY_KEYS = ROW_KEYS[7:-1]


@dataclass(frozen=True)
class Cell:
    """One leaderboard cell: everything a worker needs to evaluate it (picklable)."""

    entry: Any
    n: int
    condition: Condition
    base: EnclosingConfig
    episodes: int
    seed: int
    batch_size: int = 1000
    near_distance: float = NEAR_DISTANCE


def run_cell(cell: Cell) -> dict[str, Any]:
    """Evaluate one cell; its row (``ROW_KEYS``)."""
    cfg = cell.entry.cell_config(condition_config(cell.base, cell.n, cell.condition))
    policy = cell.entry.build(cfg)
    t0 = time.perf_counter()
    ev = evaluate(policy, cfg, cell.episodes, cell.seed, batch_size=min(cell.batch_size, cell.episodes),
                  near_distance=cell.near_distance)
    s = summarize(ev)
    c = cell.condition
    return {"policy": cell.entry.label, "n": cell.n, "condition": c.name, "family": c.family, "kind": c.kind,
            "level": c.level, "episodes": cell.episodes, **{k: s.get(k, math.nan) for k in _SUMMARY_KEYS},
            "wall_time_s": time.perf_counter() - t0}


def cells(entries: Sequence[Entry], base: EnclosingConfig, ns: Sequence[int], conds: Sequence[Condition],
          episodes: int, seed: int, *, batch_size: int = 1000, near_distance: float = NEAR_DISTANCE) -> list[Cell]:
    """The cells, ordered n, then condition, then entry; every configuration is checked (a bad one
    raises ``ValueError`` here, before anything runs)."""
    out = []
    for n in ns:
        for cond in conds:
            for e in entries:
                cell = Cell(e, int(n), cond, base, int(episodes), int(seed), int(batch_size), float(near_distance))
                e.cell_config(condition_config(base, cell.n, cond))
                out.append(cell)
    return out


def run_leaderboard(entries: Sequence[Entry], base: EnclosingConfig, ns: Sequence[int] = TEAM_SIZES,
                    conds: Sequence[Condition] | None = None, episodes: int = EPISODES, seed: int = 0, *,
                    address: str | None = None, batch_size: int = 1000, near_distance: float = NEAR_DISTANCE,
                    log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Every (n, family, entry) cell; one row each, in ``cells`` order. ``address``: a Ray
    cluster's address (``"auto"``, ``"ray://host:10001"``, ``"local"`` for one started here):
    one remote task per cell, the same rows as a local run."""
    conds = families(failure_time=(base.episode_time / 3.0, base.episode_time / 2.0)) if conds is None else conds
    todo = cells(entries, base, ns, conds, episodes, seed, batch_size=batch_size, near_distance=near_distance)

    def note(i: int, row: Mapping[str, Any]) -> None:
        if log is not None:
            log(f"[{i}/{len(todo)}] n={row['n']} {row['condition']} {row['policy']}: success "
                f"{row['success_rate']:.0%} (fine {row['success_rate_fine']:.0%}), min distance "
                f"{row['min_distance_min']:.3g} m ({row['wall_time_s']:.1f} s)")

    if address is None:
        rows = []
        for i, cell in enumerate(todo, 1):
            rows.append(run_cell(cell))
            note(i, rows[-1])
        return rows
    return _run_on_ray(todo, address, note)


def _run_on_ray(todo: Sequence[Cell], address: str,
                note: Callable[[int, Mapping[str, Any]], None]) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError as err:
        raise ValueError(f"address={address!r} needs Ray (pip install 'enclosing-env[rllib]'): {err}") from None
    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address != "local":
            kw["address"] = address
        try:
            ray.init(**kw)
        except (ConnectionError, RuntimeError) as err:
            raise ValueError(f"address={address!r}: cannot connect to a Ray cluster ({err})") from None
    try:
        remote = ray.remote(num_cpus=1)(run_cell)
        refs = [remote.remote(c) for c in todo]
        index = {r: i for i, r in enumerate(refs)}
        rows: list[dict[str, Any] | None] = [None] * len(refs)
        pending = list(refs)
        done_count = 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                rows[index[r]] = ray.get(r)
                done_count += 1
                note(done_count, rows[index[r]])  # type: ignore[arg-type]
        return rows  # type: ignore[return-value]
    finally:
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------- reporting
def _f(v: Any, spec: str) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def markdown(rows: Sequence[Mapping[str, Any]], episodes: int, max_time: float, dt: float) -> str:
    """The leaderboard: one table per team size, one row per (condition, controller)."""
    head = ("| condition | controller | success 0.05 | success 0.01 | safe success 0.05 | t_conv median (s) "
            "| t_conv p95 (s) "
            "| steady \\|y_e\\| (m) | steady \\|θ_e\\| (rad) | spacing e_ψ (rad) | min distance (m) "
            "| pair < 0.1 m | D0 exit | Z0 entry | effort |")
    out = []
    for n in dict.fromkeys(r["n"] for r in rows):
        out += [f"\n### n = {n}\n", head, "|" + "---|" * (head.replace("\\|", "").count("|") - 1)]
        for r in (r for r in rows if r["n"] == n):
            out.append(
                f"| {r['condition']} | {r['policy']} | {_f(r['success_rate'], '.0%')} "
                f"| {_f(r['success_rate_fine'], '.0%')} | {_f(r['safe_success_rate'], '.0%')} "
                f"| {_f(r['convergence_time_median'], '.1f')} "
                f"| {_f(r['convergence_time_p95'], '.1f')} | {_f(r['steady_y_error_mean'], '.2g')} "
                f"| {_f(r['steady_theta_error_mean'], '.2g')} | {_f(r['final_spacing_error_mean'], '.2g')} "
                f"| {_f(r['min_distance_min'], '.3f')} | {_f(r['pair_below_10cm_rate'], '.0%')} "
                f"| {_f(r['d0_exit_rate'], '.0%')} | {_f(r['z0_entry_rate'], '.0%')} "
                f"| {_f(r['control_effort_mean'], '.3g')} |")
    note = (f"\n{episodes} episodes per cell, {max_time:g} s each at dt = {dt:g} s; the same starts (test "
            "split) and the same world-model draws in every row of a team size. Success: the formation "
            "(all alive robots in D0 \\ Z0, spacing error, max|y_e| and max|θ_e| in the target's frame below "
            "the tolerance) holds at every control instant of the final 5 s, at tolerance 0.05 and 0.01; "
            "safe success: successful (tol 0.05) and safe throughout, no pair closer than 0.05 m, no D0 exit, no "
            "Z0 entry; convergence times over the successful episodes (tol 0.05). Steady errors: means over the final "
            "5 s; spacing e_ψ at the end. Safety at physics resolution: the smallest distance between two "
            "robots over all episodes, the share of episodes in which a pair came closer than 0.1 m, with a "
            "D0 exit, with a Z0 entry. Effort: the mean control effort per episode (evaluation.py).\n")
    return "\n".join(out) + "\n" + note


#: The success columns ``winners`` can rank by: the benchmark's success (tol 0.05), and the
#: same counted only in the episodes that stayed safe (``evaluation.safe_episodes``).
RANK_COLUMNS = ("success_rate", "safe_success_rate")


def _rank_key(r: Mapping[str, Any], key: str = "success_rate") -> tuple[float, ...]:
    t = r["convergence_time_median"]
    return (-r[key], -r["success_rate"], -r["success_rate_fine"], r["pair_below_10cm_rate"],
            t if not math.isnan(t) else math.inf)


def _successes(r: Mapping[str, Any], key: str = "success_rate") -> int:
    """The successful episodes (``key``) of a row: its rate times its episodes."""
    return int(round(r[key] * r["episodes"]))


def winners(rows: Sequence[Mapping[str, Any]], alpha: float = ALPHA, key: str = "success_rate") -> list[dict[str, Any]]:
    """The best controller of each (n, condition): highest ``key`` (``RANK_COLUMNS``: success at
    0.05, the benchmark's tolerance, or that success counted only in safe episodes), then success
    at 0.05, then at 0.01, then fewest episodes with a pair closer than 0.1 m, then fastest median
    convergence; "none" where no controller ever succeeds by ``key``. ``tied``: the other
    controllers whose ``key`` the cell's episodes do not tell from the best's (Fisher's exact
    test, two-sided p >= ``alpha``; ``stats.fisher_exact``), each with its p-value, "" if none."""
    if key not in RANK_COLUMNS:
        raise ValueError(f"key={key!r} is invalid: choose one of {list(RANK_COLUMNS)}")
    out = []
    for n in dict.fromkeys(r["n"] for r in rows):
        for c in dict.fromkeys(r["condition"] for r in rows if r["n"] == n):
            group = [r for r in rows if r["n"] == n and r["condition"] == c]
            best = min(group, key=lambda r: _rank_key(r, key))
            won = best[key] > 0  # success at tol 0.01 is success at 0.05 too
            tied = []
            if won:
                k, e = _successes(best, key), int(best["episodes"])
                for r in group:
                    if r is not best:
                        pv = fisher_exact(k, e, _successes(r, key), int(r["episodes"]))
                        if pv >= alpha:
                            tied.append(f"{r['policy']} ({r[key]:.0%}, p = {pv:.2f})")
            out.append({"n": n, "condition": c, "policy": best["policy"] if won else "none",
                        "success_rate": best["success_rate"], "success_rate_fine": best["success_rate_fine"],
                        "safe_success_rate": best.get("safe_success_rate", math.nan),
                        "pair_below_10cm_rate": best["pair_below_10cm_rate"], "tied": "; ".join(tied)})
    return out


def summary_markdown(rows: Sequence[Mapping[str, Any]], key: str = "success_rate_fine", spec: str = ".0%") -> str:
    """A compact pivot: controllers × conditions of one column (default success at 0.01), per n."""
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    out = []
    for n in dict.fromkeys(r["n"] for r in rows):
        conds = list(dict.fromkeys(r["condition"] for r in rows if r["n"] == n))
        by = {(r["policy"], r["condition"]): r for r in rows if r["n"] == n}
        out += [f"\n| n = {n} | " + " | ".join(conds) + " |", "|" + "---|" * (len(conds) + 1)]
        for p in policies:
            out.append(f"| {p} | " + " | ".join(_f(by[(p, c)][key], spec) if (p, c) in by else "–"
                                               for c in conds) + " |")
    return "\n".join(out) + "\n"


def plot(rows: Sequence[Mapping[str, Any]], path: Any) -> Any:
    """Heat maps, one column per team size: success at tol 0.05 (top), at tol 0.01, safe success at
    tol 0.05 and the share of episodes with a pair closer than 0.1 m (bottom), controllers × conditions."""
    from .render.plots import new_figure, save_figure

    ns = list(dict.fromkeys(r["n"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    conds = list(dict.fromkeys(r["condition"] for r in rows))
    panels = (("success_rate", "success (tol 0.05)", "RdYlGn"), ("success_rate_fine", "success (tol 0.01)", "RdYlGn"),
              ("safe_success_rate", "safe success (tol 0.05)", "RdYlGn"),
              ("pair_below_10cm_rate", "pair < 0.1 m", "RdYlGn_r"))
    fig, axs = new_figure(len(panels), len(ns), figsize=(2.2 + 3.4 * len(ns), 1.2 + 3.2 * len(panels)))
    axs = np.asarray(axs).reshape(len(panels), len(ns))
    by = {(r["n"], r["policy"], r["condition"]): r for r in rows}
    for j, n in enumerate(ns):
        for i, (key, title, cmap) in enumerate(panels):
            a = np.full((len(policies), len(conds)), np.nan)
            for pi, p in enumerate(policies):
                for ci, c in enumerate(conds):
                    if (n, p, c) in by:
                        a[pi, ci] = by[(n, p, c)][key]
            ax = axs[i, j]
            ax.imshow(a, vmin=0.0, vmax=1.0, cmap=cmap, aspect="auto")
            for pi in range(len(policies)):
                for ci in range(len(conds)):
                    if not np.isnan(a[pi, ci]):
                        ax.text(ci, pi, f"{100 * a[pi, ci]:.0f}", ha="center", va="center", fontsize=6)
            ax.set_xticks(range(len(conds)))
            ax.set_xticklabels(conds, rotation=60, ha="right", fontsize=7)
            ax.set_yticks(range(len(policies)))
            ax.set_yticklabels(policies if j == 0 else [""] * len(policies), fontsize=7)
            ax.set_title(f"{title}, n = {n}", fontsize=9)
            ax.grid(False)
    fig.suptitle("Leaderboard: every controller under every world-model family (%)")
    return save_figure(fig, path, dpi=110)
