"""The robustness study: every controller under every world model, on the same starts.

A *condition* is a named set of world-model overrides of a base configuration (``CONDITIONS``):
the ideal world, sensor noise σ (the same σ on distances in m, bearings and ψ± in rad),
dropout, each kind of target motion at each speed, actuator noise, and one failure of each mode.
A *cell* is (policy, control period dt, condition): ``episodes`` episodes from the test split's
starts of ``seed`` — episode k starts from the same state in every cell, and its noise, failure
and target draws are the same for every policy (``core.streams``). Each cell is judged by
``evaluation.evaluate`` (truth at physics resolution; success = the formation held through the
final 5 s at tolerance 0.05).

``run_study(...)`` returns one summary row per cell; ``enclosing-env robustness`` writes them as
CSV and Markdown with two figures (success and steady radial error against σ and against target
speed).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .core.config import EnclosingConfig
from .evaluation import evaluate, summarize

NOISE_LEVELS: tuple[float, ...] = (0.003, 0.01, 0.03, 0.1)
DROPOUT_LEVELS: tuple[float, ...] = (0.1, 0.3)
TARGET_SPEEDS: tuple[float, ...] = (0.1, 0.3, 1.0)
TARGET_KINDS: tuple[str, ...] = ("constant", "random_walk", "circle", "evasive")


@dataclass(frozen=True)
class Condition:
    """One world: ``family`` (ideal, noise, dropout, target, actuators, failure), the varied
    ``level`` (σ, p, speed, σ or 1) with its ``kind`` where there is one, and the config overrides."""

    name: str
    family: str
    level: float
    overrides: Mapping[str, Any]
    kind: str = ""


def conditions(noise: Iterable[float] = NOISE_LEVELS, dropout: Iterable[float] = DROPOUT_LEVELS,
               speeds: Iterable[float] = TARGET_SPEEDS, kinds: Iterable[str] = TARGET_KINDS,
               actuator: float = 0.1, failure_time: tuple[float, float] = (20.0, 30.0)) -> list[Condition]:
    """The study's grid of conditions (the ideal world first)."""
    out = [Condition("ideal", "ideal", 0.0, {})]
    out += [Condition(f"noise {s:g}", "noise", s, {"sensor_noise": {"d": s, "alpha": s, "psi": s}}) for s in noise]
    out += [Condition(f"dropout {p:g}", "dropout", p, {"sensor_noise": {"dropout": p}}) for p in dropout]
    out += [Condition(f"{k} {v:g} m/s", "target", v, {"target_motion": {"kind": k, "speed": v}}, k)
            for k in kinds for v in speeds]
    if actuator > 0:
        out.append(Condition(f"actuators {actuator:g}", "actuators", actuator,
                             {"actuator_noise": {"v": actuator, "omega": actuator}}))
    for mode in ("vanish", "stall"):  # at a time drawn in ``failure_time`` (default: a third to half of 60 s)
        out.append(Condition(f"{mode} 1", "failure", 1.0,
                             {"failures": {"mode": mode, "count": 1, "time": failure_time}}, mode))
    return out


#: A policy entry: (label, factory(config) -> policy, base config for that policy or None).
PolicyEntry = tuple[str, Callable[[EnclosingConfig], Any], EnclosingConfig | None]

#: Columns of the study table: the cell, then ``summarize`` keys.
ROW_KEYS: tuple[str, ...] = (
    "policy", "dt", "condition", "family", "kind", "level", "episodes", "success_rate", "success_rate_fine",
    "convergence_time_median", "steady_y_error_mean", "steady_theta_error_mean", "final_spacing_error_mean",
    "min_distance_min", "pair_below_5cm_rate", "d0_exit_rate", "z0_entry_rate", "reformation_time_median",
    "reformed_rate", "wall_time_s",
)


def run_study(policies: Sequence[PolicyEntry], base: EnclosingConfig, dts: Sequence[float],
              conds: Sequence[Condition], episodes: int, seed: int, *, batch_size: int = 1000,
              progress: bool = False, log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Evaluate every (policy, dt, condition) cell; one summary row each (``ROW_KEYS``)."""
    rows: list[dict[str, Any]] = []
    total = len(policies) * len(dts) * len(conds)
    i = 0
    for label, factory, own_base in policies:
        for dt in dts:
            for cond in conds:
                i += 1
                cfg = (own_base or base).replace(dt=dt, **cond.overrides)
                with warnings.catch_warnings():  # the paper's k1 is 0.17 % over its bound: known
                    warnings.simplefilter("ignore", UserWarning)
                    policy = factory(cfg)
                t0 = time.perf_counter()
                ev = evaluate(policy, cfg, episodes, seed, batch_size=min(batch_size, episodes),
                              near_distance=0.05, progress=progress,
                              progress_desc=f"[{i}/{total}] {label} dt={dt:g} {cond.name}")
                s = summarize(ev)
                row = {"policy": label, "dt": dt, "condition": cond.name, "family": cond.family,
                       "kind": cond.kind, "level": cond.level, **{k: s.get(k, math.nan) for k in ROW_KEYS[6:-1]},
                       "wall_time_s": time.perf_counter() - t0}
                rows.append(row)
                if log is not None:
                    log(f"[{i}/{total}] {label} dt={dt:g} {cond.name}: success {row['success_rate']:.0%}, "
                        f"steady |y_e| {row['steady_y_error_mean']:.3g} m, min distance "
                        f"{row['min_distance_min']:.3g} m ({row['wall_time_s']:.0f} s)")
    return rows


#: The study table's columns: (header, row key, format).
TABLE: tuple[tuple[str, str, str], ...] = (
    ("policy", "policy", "{}"), ("dt (s)", "dt", "{:g}"), ("condition", "condition", "{}"),
    ("success (tol 0.05, final 5 s)", "success_rate", "{:.0%}"), ("success (tol 0.01)", "success_rate_fine", "{:.0%}"),
    ("median t_conv (s)", "convergence_time_median", "{:.1f}"),
    ("steady max\\|y_e\\| (m)", "steady_y_error_mean", "{:.3g}"),
    ("steady max\\|θ_e\\| (rad)", "steady_theta_error_mean", "{:.3g}"),
    ("final e_ψ (rad)", "final_spacing_error_mean", "{:.2g}"), ("min distance (m)", "min_distance_min", "{:.3g}"),
    ("pair < 5 cm", "pair_below_5cm_rate", "{:.0%}"), ("D0 exit", "d0_exit_rate", "{:.0%}"),
    ("Z0 entry", "z0_entry_rate", "{:.0%}"), ("re-formation median (s)", "reformation_time_median", "{:.1f}"),
)


def markdown(rows: Sequence[Mapping[str, Any]], episodes: int, max_time: float) -> str:
    """The study table, one row per cell."""
    from .reporting import markdown_table

    note = (f"\n{episodes} episodes per cell, {max_time:g} s each, the same starts (test split) in every cell. "
            "Success: the formation (all alive robots in D0 \\ Z0, spacing error, max|y_e| and max|θ_e| "
            "in the target's frame below the tolerance) holds at every control instant of the final 5 s. "
            "Steady errors: means over the final 5 s. Safety at physics resolution (h ≤ 0.01 s). "
            "Noise σ applies to distances (m), bearings and ψ± (rad) alike.\n")
    return markdown_table(rows, TABLE) + note


def pivot(rows: Sequence[Mapping[str, Any]], families: Sequence[str], key: str, spec: str,
          title: str) -> str:
    """A compact Markdown table: one line per (policy, dt), one column per condition of the
    given families (in the study's order), cells ``key`` formatted with ``spec``."""
    from .reporting import format_number

    conds = list(dict.fromkeys(r["condition"] for r in rows if r["family"] in families))
    keys = list(dict.fromkeys((r["policy"], r["dt"]) for r in rows))
    cell = {(r["policy"], r["dt"], r["condition"]): r for r in rows}
    lines = [f"**{title}**", "", "| policy | dt (s) | " + " | ".join(conds) + " |",
             "|---|---|" + "---|" * len(conds)]
    for pol, dt in keys:
        vals = [format_number(cell[(pol, dt, c)][key], "{:" + spec + "}") if (pol, dt, c) in cell else ""
                for c in conds]
        lines.append(f"| {pol} | {dt:g} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def headline(rows: Sequence[Mapping[str, Any]]) -> str:
    """The study's headline tables: success against every world model, steady radial error
    against the target's speed, and safety (the smallest distance)."""
    return "\n".join([
        pivot(rows, ("ideal", "noise", "dropout", "actuators", "failure"), "success_rate", ".0%",
              "Success (tol 0.05, held through the final 5 s) against sensing, actuation and failures"),
        pivot(rows, ("ideal", "target"), "success_rate", ".0%", "Success against target motion"),
        pivot(rows, ("ideal", "target"), "steady_y_error_mean", ".3f",
              "Steady radial error max|y_e| (m, mean over the final 5 s) against target motion"),
        pivot(rows, ("ideal", "noise", "target", "failure"), "min_distance_min", ".3f",
              "Smallest distance between two robots over all episodes (m, physics resolution)"),
    ])


def plot(rows: Sequence[Mapping[str, Any]], path: Any) -> Any:
    """Success and steady radial error against noise σ (left) and target speed (right)."""
    from .render.plots import new_figure, save_figure

    fig, axs = new_figure(2, 2, figsize=(11.0, 7.5))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    dts = sorted({r["dt"] for r in rows})
    ideal = {(r["policy"], r["dt"]): r for r in rows if r["family"] == "ideal"}
    for pi, pol in enumerate(policies):
        for di, dt in enumerate(dts):
            style = dict(marker="o", linestyle="-" if di == 0 else "--", color=f"C{pi}")
            base = ideal.get((pol, dt))
            pts = sorted([(r["level"], r) for r in rows if r["policy"] == pol and r["dt"] == dt
                          and r["family"] == "noise"], key=lambda x: x[0])
            if base is not None:
                pts = [(0.0, base)] + pts
            if pts:
                xs = [max(x, 1e-3) for x, _ in pts]  # σ = 0 drawn at 1e-3 on the log axis
                axs[0, 0].plot(xs, [r["success_rate"] for _, r in pts], label=f"{pol}, dt {dt:g}", **style)
                axs[1, 0].plot(xs, [r["steady_y_error_mean"] for _, r in pts], **style)
            kinds = list(dict.fromkeys(r["kind"] for r in rows if r["family"] == "target"))
            for ki, kind in enumerate(kinds):
                tp = sorted([(r["level"], r) for r in rows if r["policy"] == pol and r["dt"] == dt
                             and r["family"] == "target" and r["kind"] == kind], key=lambda x: x[0])
                if not tp:  # this (policy, dt) has no row of this kind: no empty legend entry
                    continue
                if base is not None:
                    tp = [(0.0, base)] + tp
                mk = "osD^v"[ki % 5]
                kw = dict(style, marker=mk, alpha=0.85)
                axs[0, 1].plot([x for x, _ in tp], [r["success_rate"] for _, r in tp],
                               label=f"{pol}, dt {dt:g}, {kind}", **kw)
                axs[1, 1].plot([x for x, _ in tp], [r["steady_y_error_mean"] for _, r in tp], **kw)
    for ax in axs[:, 0]:
        ax.set_xscale("log")
        ax.set_xlabel("sensor noise σ (m, rad); ideal world drawn at 1e-3")
    for ax in axs[:, 1]:
        ax.set_xlabel("target speed (m/s)")
    for ax in axs[0]:
        ax.set_ylabel("success (tol 0.05, held 5 s)")
        ax.set_ylim(-0.03, 1.03)
    for ax in axs[1]:
        ax.set_ylabel("steady max|y_e| (m)")
        ax.set_yscale("log")
    axs[0, 0].legend(fontsize=7, loc="lower left")
    axs[0, 1].legend(fontsize=6, loc="center right", ncol=2)
    fig.suptitle("Robustness: success and steady radial error against noise and target speed")
    return save_figure(fig, path, dpi=120)
