"""Statistical plots of evaluations: convergence-time histograms, spacing-error bands over
episodes, and the attraction-domain study figure.

matplotlib is imported lazily, inside the functions, and only through the Agg canvas (no pyplot,
no window, no global state), so these work on a server and in parallel processes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .style import outside_legend

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def no_data(ax: Any, why: str = "") -> None:
    """Mark an axis that has nothing to show with "no data" (and why), so that an empty run's figure
    reads as empty rather than as a broken plot."""
    ax.text(0.5, 0.5, "no data" + (f"\n({why})" if why else ""), transform=ax.transAxes, ha="center",
            va="center", fontsize="large", color="#7f7f7f")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_convergence_histogram(columns: Mapping[str, Any], path: str | Path, *, tol: float = 0.05,
                               tol_fine: float = 0.01, max_time: float | None = None,
                               title: str | None = None, dpi: int = 120) -> Path:
    """Histogram of convergence times over the converged episodes, at ``tol`` and ``tol_fine``;
    the legend counts the episodes that did not converge (they have no time to plot)."""
    fig = _figure(6.4, 3.8)
    ax = fig.add_subplot()
    times = {s: np.asarray(columns["convergence_time" + s], dtype=np.float64) for s in ("", "_fine")}
    finite = np.concatenate([t[~np.isnan(t)] for t in times.values()])
    hi = max_time if max_time is not None else (float(finite.max()) if finite.size else 1.0)
    bins = np.linspace(0.0, max(hi, 1e-9), 41)
    for s, tl, color in (("", tol, "#1f77b4"), ("_fine", tol_fine, "#ff7f0e")):
        t = times[s]
        ok = t[~np.isnan(t)]
        ax.hist(ok, bins=bins, histtype="stepfilled" if s == "" else "step", alpha=0.55 if s == "" else 1.0,
                color=color, linewidth=1.5, label=f"tol {tl:g}: {ok.size} converged, {t.size - ok.size} not")
    ax.set_xlabel("convergence time (s)")
    ax.set_ylabel("episodes")
    ax.set_xlim(0.0, bins[-1])
    outside_legend(ax)
    if not finite.size:
        no_data(ax, "no episode converged")
    ax.set_title(title or f"convergence time over {times[''].size} episodes")
    return _save(fig, path, dpi)


def plot_spacing_band(times: np.ndarray, quantiles: np.ndarray, path: str | Path, *, n_agents: int | None = None,
                      tol: float | None = 0.05, labels: Sequence[str] = ("5 %", "median", "95 %"),
                      title: str | None = None, dpi: int = 120) -> Path:
    """Spacing error e_ψ against time over episodes: the median with the 5–95 % band.

    ``quantiles`` is (3, T): low, median, high (``Evaluation.spacing_quantiles()``). Log scale,
    since e_ψ falls over orders of magnitude to its relay floor ~γ0·dt.
    """
    q = np.asarray(quantiles, dtype=np.float64)
    fig = _figure(6.4, 3.8)
    ax = fig.add_subplot()
    ax.set_title(title or ("spacing error" + (f", n = {n_agents}" if n_agents else "")))
    if not np.isfinite(q).any():
        no_data(ax, "no spacing error recorded")
        return _save(fig, path, dpi)
    floor = 1e-6  # log scale: e_ψ can be exactly 0 for an instant
    ax.fill_between(times, np.maximum(q[0], floor), np.maximum(q[2], floor), color="#1f77b4", alpha=0.25,
                    linewidth=0, label=f"{labels[0]}–{labels[2]} of episodes")
    ax.plot(times, np.maximum(q[1], floor), color="#1f77b4", linewidth=1.5, label=labels[1])
    if tol is not None:
        ax.axhline(tol, color="#d62728", linestyle="--", linewidth=1.0, label=f"tol {tol:g}")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$e_\psi = \max_i |\psi^-_i - 2\pi/n|$ (rad)")
    ax.set_xlim(float(times[0]), float(times[-1]))
    outside_legend(ax)
    return _save(fig, path, dpi)


def plot_study(table: Sequence[Mapping[str, Any]], path: str | Path, *, tol: float = 0.05, tol_fine: float = 0.01,
               dpi: int = 120) -> Path:
    """The attraction-domain study figure, against n, one colour per (init, dt): success rate at tol
    (solid) and tol_fine (dotted); median convergence time with a bar up to the p95; the final
    spacing error (the discrete-time relay floor) against the tolerances; the share of episodes
    with a near collision."""
    fig = _figure(11.0, 7.5)
    (ax_s, ax_t), (ax_e, ax_c) = fig.subplots(2, 2)
    if not table:
        for ax in (ax_s, ax_t, ax_e, ax_c):
            no_data(ax, "no cell")
        return _save(fig, path, dpi)
    keys = sorted({(r["init"], float(r["dt"])) for r in table})
    colors = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
    for c, (init, dt) in enumerate(keys):
        rows = sorted((r for r in table if r["init"] == init and float(r["dt"]) == dt), key=lambda r: r["n_agents"])
        n = np.array([r["n_agents"] for r in rows], dtype=float)
        col = np.array  # short alias for the columns below
        color = colors[c % len(colors)]
        label = f"{init}, dt = {dt:g}"
        ax_s.plot(n, col([100 * r["success_rate"] for r in rows]), "o-", color=color, label=label)
        ax_s.plot(n, col([100 * r["success_rate_fine"] for r in rows]), "s:", color=color)
        med = col([r["convergence_time_median"] for r in rows], dtype=float)
        p95 = col([r["convergence_time_p95"] for r in rows], dtype=float)
        off = (c - (len(keys) - 1) / 2) * 0.12  # side by side, so bars do not hide each other
        ax_t.errorbar(n + off, med, yerr=[np.zeros_like(med), np.nan_to_num(p95 - med)], fmt="o-", color=color,
                      capsize=3)
        ax_e.plot(n, col([r["final_spacing_error_mean"] for r in rows]), "o-", color=color)
        ax_c.plot(n, col([100 * r["near_collision_rate"] for r in rows]), "o-", color=color)
    ax_s.set_ylabel("episodes converged (%)")
    ax_s.set_title(f"success: solid tol {tol:g}, dotted tol {tol_fine:g}")
    ax_s.set_ylim(-5, 105)
    outside_legend(ax_s)
    ax_t.set_ylabel("convergence time (s)")
    ax_t.set_title(f"median convergence time at tol {tol:g} (bar: to p95)")
    ax_e.set_yscale("log")
    for v, ls in ((tol, "--"), (tol_fine, ":")):
        ax_e.axhline(v, color="#7f7f7f", linestyle=ls, linewidth=1.0)
        ax_e.annotate(f"tol {v:g}", (1.0, v), xycoords=("axes fraction", "data"), ha="right", va="bottom",
                      fontsize="small", color="#7f7f7f")
    ax_e.set_ylabel(r"final $e_\psi$, mean of the last 5 s (rad)")
    ax_e.set_title("spacing error floor (discrete-time relay)")
    ax_c.set_ylabel("episodes (%)")
    ax_c.set_title("episodes with a near collision")
    ax_c.set_ylim(-5, 105)
    for ax in (ax_s, ax_t, ax_e, ax_c):
        ax.set_xticks(sorted({r["n_agents"] for r in table}))
        ax.set_xlabel("robots n")
        ax.grid(alpha=0.3)
    return _save(fig, path, dpi)


def plot_learning_curves(curves: Mapping[str, str | Path], path: str | Path, *, dpi: int = 120) -> Path:
    """Learning curves of one or more training runs (``{label: learning_curve.csv}``): success
    rate at both tolerances and the median convergence time (fine tolerance) against agent-steps,
    from the training-time evaluations on a fixed seed."""
    import csv

    fig = _figure(9.0, 3.2)
    ax_s, ax_t = fig.subplots(1, 2)
    evaluations, converged = 0, 0
    for j, (label, csv_path) in enumerate(curves.items()):
        with open(csv_path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        steps = np.array([float(r["timesteps"]) for r in rows]) / 1e6
        times = np.array([_float(r["median_convergence_time_fine"]) for r in rows])
        evaluations += len(rows)
        converged += int(np.isfinite(times).sum())
        col = f"C{j}"
        ax_s.plot(steps, [float(r["success"]) for r in rows], color=col, label=f"{label} (tol 0.05)")
        ax_s.plot(steps, [float(r["success_fine"]) for r in rows], color=col, ls="--", label=f"{label} (tol 0.01)")
        ax_t.plot(steps, times, color=col, label=label)
    ax_s.set(xlabel="agent-steps (millions)", ylabel="success rate", ylim=(-0.02, 1.02),
             title="evaluation during training")
    ax_t.set(xlabel="agent-steps (millions)", ylabel="median convergence time, tol 0.01 (s)",
             title="convergence time (converged episodes)")
    for ax in (ax_s, ax_t):
        ax.grid(alpha=0.3)
    handles, labels = ax_s.get_legend_handles_labels()  # line styles tell the tolerances apart
    if not evaluations:  # a run shorter than one evaluation period
        no_data(ax_s, "no evaluation during training yet")
    else:
        outside_legend(ax_t, handles=handles, labels=labels, fontsize=7)
    if not converged:
        no_data(ax_t, "no episode converged" if evaluations else "no evaluation during training yet")
    return _save(fig, path, dpi)


def _float(text: str) -> float:
    """A CSV cell as a float; an empty cell (NaN written as nothing) is NaN."""
    return float(text) if text.strip() else math.nan


def plot_spacing_bands(bands: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str | Path, *,
                       tol: float | None = 0.01, title: str | None = None, dpi: int = 120) -> Path:
    """Several policies' spacing error against time on one axis: ``{label: (times, q (3, T))}``
    with q = (5 %, median, 95 %) over episodes (``Evaluation.spacing_quantiles()``)."""
    fig = _figure(6.8, 3.8)
    ax = fig.add_subplot()
    if not bands:
        no_data(ax, "no policy")
        ax.set_title(title or "spacing error over episodes (same starts)")
        return _save(fig, path, dpi)
    floor = 1e-6  # log scale: e_ψ can be exactly 0 for an instant
    for j, (label, (times, q)) in enumerate(bands.items()):
        q = np.asarray(q, dtype=np.float64)
        col = f"C{j}"
        ax.fill_between(times, np.maximum(q[0], floor), np.maximum(q[2], floor), color=col, alpha=0.2, linewidth=0)
        ax.plot(times, np.maximum(q[1], floor), color=col, linewidth=1.5, label=f"{label}: median, 5–95 %")
    if tol is not None:
        ax.axhline(tol, color="k", linestyle="--", linewidth=0.8, label=f"tol {tol:g}")
    ax.set_yscale("log")
    ax.set(xlabel="t (s)", ylabel=r"$e_\psi = \max_i |\psi^-_i - 2\pi/n|$ (rad)",
           title=title or "spacing error over episodes (same starts)")
    ax.grid(alpha=0.3)
    outside_legend(ax)
    return _save(fig, path, dpi)
