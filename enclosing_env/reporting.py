"""Writing results to files: the one place where evaluations, tables and run records become CSV,
JSON, Markdown and figures. The commands and the trainers all write through here, so a number is
formatted, a NaN spelled and an output directory checked the same way everywhere.

* ``json_safe`` / ``write_json``: JSON with NaN/inf as ``null`` and numpy scalars as Python ones;
* ``write_episodes_csv`` / ``read_episodes_csv``: per-episode metric columns (typed round trip);
* ``write_rows_csv``: any list of flat dict rows (learning curves, tables, progress logs);
* ``format_number`` / ``markdown_table``: table cells ("–" for a missing value) and tables;
* ``summary_record`` / ``format_summary``: an evaluation's summary as a record and as text;
* ``write_evaluation``: every file of one evaluation (what ``enclosing-env evaluate`` writes);
* ``prepare_output_dir``: refuse an unusable ``--out`` before any work, and remove the files a
  previous run of the same writer left there, so a rerun never mixes old and new results.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .evaluation import BOOL_COLUMNS, INT_COLUMNS, Evaluation, RowsLike, as_columns, rows_of, summarize

#: Files of one evaluation, as ``write_evaluation`` names them.
EVALUATION_FILES: tuple[str, ...] = (
    "episodes.csv", "summary.json", "spacing_quantiles.csv", "spacing_error.png", "convergence_hist.png",
)


# ---------------------------------------------------------------------- output directories
def prepare_output_dir(path: str | Path, owned: Iterable[str] = (), *, name: str = "--out") -> Path:
    """Check that ``path`` can be a results directory and clear what a previous run left in it.

    Raises ``ValueError`` (naming ``name`` and the path) when it is an existing file, when a
    parent is a file, or when it cannot be created or written. ``owned``: the file and folder
    names this writer produces; those already present are removed (folders with their
    contents), nothing else is touched. Returns the path, created.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{name} {str(out)!r} is an existing file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"{name} {str(out)!r} cannot be created: {err.strerror or err}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ValueError(f"{name} {str(out)!r} is not writable")
    for item in owned:
        stale = out / item
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale)
        elif stale.exists() or stale.is_symlink():
            stale.unlink()
    return out


def check_output_file(path: str | Path, *, name: str = "--out") -> Path:
    """Check, creating nothing, that a single output file can be written: it is not a directory,
    the nearest of its folders that exists is a folder, and a file can be made there (tried with
    a nameless temporary file: ``os.access`` says yes to root on a read-only or virtual file
    system). The writer creates the missing folders. ``ValueError`` naming ``name`` and the path."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{name} {str(p)!r} is a directory, not a file")
    folder = p.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    where = f"{name} {str(p)!r}: folder {str(folder)!r}"
    if not folder.is_dir():
        raise ValueError(f"{where} is an existing file, not a directory")
    if p.exists() and not os.access(p, os.W_OK):
        raise ValueError(f"{name} {str(p)!r} is not writable")
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as err:
        raise ValueError(f"{where} is not writable ({err.strerror or err})") from None
    return p


# ---------------------------------------------------------------------- JSON and CSV
def json_safe(x: Any) -> Any:
    """``x`` with NaN/inf as None (JSON has neither), numpy scalars and arrays as Python values."""
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.integer, np.bool_)):
        return x.item()
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def write_json(data: Any, path: str | Path) -> Path:
    """JSON file with NaN/inf written as ``null``; the folder is created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(data), indent=2) + "\n")
    return path


def write_rows_csv(rows: Sequence[Mapping[str, Any]], path: str | Path,
                   fieldnames: Sequence[str] | None = None) -> Path:
    """CSV of flat dict rows; the header is ``fieldnames`` (default: the first row's keys, then
    any new key of later rows). Keys outside ``fieldnames`` are dropped."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fieldnames is None:
        names: dict[str, None] = {}
        for r in rows:
            names.update(dict.fromkeys(r))
        fieldnames = list(names)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(fieldnames), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def write_episodes_csv(rows: RowsLike, path: str | Path) -> Path:
    """Per-episode CSV, one row per episode, header = column names. NaN is written as ``nan``;
    floats with ``repr`` precision (round-trips exactly through ``read_episodes_csv``)."""
    return write_rows_csv(rows_of(as_columns(rows)), path)


def read_episodes_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read back a ``write_episodes_csv`` file as columns (bools, ints and floats as written)."""
    with Path(path).open(newline="") as f:
        table = list(csv.DictReader(f))
    if not table:
        raise ValueError(f"{str(path)!r} has no episodes")
    out: dict[str, np.ndarray] = {}
    for name in table[0]:
        vals = [r[name] for r in table]
        if name in BOOL_COLUMNS:
            out[name] = np.array([v == "True" for v in vals])
        elif name in INT_COLUMNS:
            out[name] = np.array([int(v) for v in vals], dtype=np.int64)
        else:
            out[name] = np.array([float(v) for v in vals])
    return out


# ---------------------------------------------------------------------- numbers and tables
def format_number(value: Any, spec: str = "{:.3g}") -> str:
    """``spec.format(value)``, or "–" for a missing value (None or NaN)."""
    if value is None or (isinstance(value, (float, np.floating)) and math.isnan(value)):
        return "–"
    return spec.format(value)


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """A Markdown table: ``columns`` are (header, row key, format spec) triples."""
    lines = ["| " + " | ".join(h for h, _, _ in columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(format_number(r.get(k), f) for _, k, f in columns) + " |")
    return "\n".join(lines) + "\n"


def summary_record(ev: Evaluation) -> dict[str, Any]:
    """Summary plus what produced it: config, seed, near distance, window, wall time, policy."""
    return {"summary": summarize(ev), "config": ev.config.to_dict(), "seed": ev.seed,
            "near_distance": ev.near_distance, "final_window": ev.final_window,
            "wall_time_s": ev.wall_time, **ev.meta}


def format_summary(summary: Mapping[str, float], title: str | None = None,
                   extra: Sequence[tuple[str, str]] = ()) -> str:
    """A plain-text table of a ``summarize`` result."""
    def f(v: float, unit: str = "", digits: int = 3) -> str:
        return format_number(v, f"{{:.{digits}g}}{unit}")

    s = summary
    lines = [
        ("episodes", f"{int(s['episodes'])}"),
        ("success rate (tol / tol_fine)", f"{s['success_rate']:.1%} / {s['success_rate_fine']:.1%}"),
        ("convergence time median (s)", f"{f(s['convergence_time_median'])} / {f(s['convergence_time_median_fine'])}"),
        ("convergence time p95 (s)", f"{f(s['convergence_time_p95'])} / {f(s['convergence_time_p95_fine'])}"),
        ("convergence time max (s)", f"{f(s['convergence_time_max'])} / {f(s['convergence_time_max_fine'])}"),
        ("settling median e_ψ / |y_e| / |θ_e| (s)",
         f"{f(s['settle_time_spacing_median'])} / {f(s['settle_time_y_median'])} / "
         f"{f(s['settle_time_theta_median'])}"),
        ("all robots in range (rate, mean t)", f"{s['all_in_range_rate']:.1%}, {f(s['time_all_in_range_mean'], ' s')}"),
        ("final spacing error (mean, rad)", f(s["final_spacing_error_mean"])),
        ("holds in the final window (tol / fine)", f"{s['final_hold_fraction_mean']:.1%} / "
                                                   f"{s['final_hold_fraction_fine_mean']:.1%}"),
        ("final |y_e| / |θ_e| (mean)", f"{f(s['final_y_error_mean'])} m / {f(s['final_theta_error_mean'])} rad"),
        ("min pairwise distance (mean, min)", f"{f(s['min_distance_mean'])} m, {f(s['min_distance_min'])} m"),
        ("near collisions (mean, rate)", f"{f(s['near_collisions_mean'])}, {s['near_collision_rate']:.1%}"),
        ("control effort ∫(v²+ω²)dt (mean)", f(s["control_effort_mean"], digits=4)),
        ("saturated robot-steps (mean)", f(s["saturations_mean"])),
        ("D0 exits (mean, rate)", f"{f(s['d0_exits_mean'])}, {s['d0_exit_rate']:.1%}"),
        ("Z0 entries (mean, rate)", f"{f(s['z0_entries_mean'])}, {s['z0_entry_rate']:.1%}"),
    ] + list(extra)
    width = max(len(k) for k, _ in lines)
    out = [title] if title else []
    out += [f"  {k:<{width}}  {v}" for k, v in lines]
    return "\n".join(out)


# ---------------------------------------------------------------------- one evaluation's files
def write_evaluation(ev: Evaluation, out: str | Path, *, plots: bool = True,
                     title: str | None = None) -> dict[str, Path]:
    """Write the files of an ``Evaluation`` to ``out`` (``EVALUATION_FILES``: per-episode CSV,
    summary JSON, and — when the spacing error was recorded — its 5 %/median/95 % band as CSV;
    with ``plots``, the band and the convergence-time histogram as PNG). Files of these names
    left by an earlier run are removed first. Returns name → path."""
    out = prepare_output_dir(out, EVALUATION_FILES)
    paths = {"episodes": write_episodes_csv(ev, out / "episodes.csv"),
             "summary": write_json(summary_record(ev), out / "summary.json")}
    if ev.spacing is not None:
        times, q = ev.spacing_quantiles((0.05, 0.5, 0.95))
        band = [{"t": t, "q05": a, "median": b, "q95": c} for t, a, b, c in zip(times.tolist(), *q.tolist())]
        paths["spacing_quantiles"] = write_rows_csv(band, out / "spacing_quantiles.csv")
        if plots:
            from .render.stats import plot_spacing_band

            paths["spacing_plot"] = plot_spacing_band(times, q, out / "spacing_error.png",
                                                      n_agents=ev.config.n_agents, tol=ev.config.tol, title=title)
    if plots:
        from .render.stats import plot_convergence_histogram

        paths["histogram"] = plot_convergence_histogram(
            ev.columns, out / "convergence_hist.png", tol=ev.config.tol, tol_fine=ev.config.tol_fine,
            max_time=ev.config.episode_time, title=title)
    return paths
