"""Results files: one JSON document per evaluated entry (schema in docs/protocol.md).

``build(entry, training, split, records, command)`` makes the document from ``bench.run_job``'s
records; ``write``/``read`` store and load it (``read`` validates it); ``check_mergeable``
refuses files of another protocol version, fingerprint or split, or of other tasks and episode
counts, naming the file. Nothing in a document depends on where or how fast it was computed, so
a local run and a Ray run of the same entry give the same document (the ``command`` aside).

The per-task ``summary`` holds the protocol's figures (PROTOCOL §3), each rate with its Wilson
95 % interval over the episodes of every run pooled; ``aggregate`` holds the IQM of safe success
and of success over the document's tasks (and over the test-only ones) with stratified
bootstrap intervals (``experiments.scoring``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..stats import wilson_interval
from . import protocol
from .bench import EPISODE_COLUMNS
from .scoring import median_interval, restricted_mean_time, stratified_bootstrap

SCHEMA = "enclosing-env/results/1"
_TOP = ("schema", "protocol", "entry", "training", "evaluation", "tasks", "aggregate", "command", "package_version")


def _rate(flags: np.ndarray) -> dict[str, Any]:
    k, n = int(np.sum(flags)), int(flags.size)
    lo, hi = wilson_interval(k, n)
    return {"rate": k / n if n else math.nan, "k": k, "n": n, "ci": [lo, hi]}


def _arr(episodes: Mapping[str, Sequence[Any]], key: str) -> np.ndarray:
    v = episodes[key]
    if key in ("success", "success_fine", "safe", "d0_exit", "z0_entry"):
        return np.asarray(v, dtype=bool)
    return np.asarray([math.nan if x is None else x for x in v], dtype=np.float64)


def pooled(runs: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    """One column over every run's episodes, concatenated."""
    return np.concatenate([_arr(r["episodes"], key) for r in runs])


def safe_success(runs: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """(runs, episodes) 0/1: succeeded and safe throughout."""
    return np.stack([_arr(r["episodes"], "success") & _arr(r["episodes"], "safe") for r in runs])


def success(runs: Sequence[Mapping[str, Any]]) -> np.ndarray:
    return np.stack([_arr(r["episodes"], "success") for r in runs])


def task_summary(runs: Sequence[Mapping[str, Any]], horizon: float) -> dict[str, Any]:
    """The protocol's per-task figures over ``runs`` (one per training seed) pooled."""
    ok, safe = pooled(runs, "success"), pooled(runs, "safe")
    ct = pooled(runs, "convergence_time")
    ct_ok = ct[ok & ~np.isnan(ct)]
    md = pooled(runs, "min_distance")
    out: dict[str, Any] = {
        "runs": len(runs), "episodes": int(ok.size),
        "success": _rate(ok), "safe_success": _rate(ok & safe), "success_fine": _rate(pooled(runs, "success_fine")),
        "convergence_time_median": _median(ct_ok),
        "convergence_time_restricted_mean": restricted_mean_time(np.where(ok, ct, math.nan), horizon),
        "pair_below_5cm": _rate(md < protocol.MEASURES["collision_distance"]),
        "start_pair_below_5cm": _rate(pooled(runs, "start_min_distance") < protocol.MEASURES["collision_distance"]),
        "d0_exit": _rate(pooled(runs, "d0_exit")), "z0_entry": _rate(pooled(runs, "z0_entry")),
        "min_distance_min": float(np.nanmin(md)),
        "per_seed_safe_success": [float(x) for x in safe_success(runs).mean(axis=1)],
    }
    for key in ("steady_y_error", "steady_theta_error", "final_spacing_error", "control_effort"):
        out[key + "_mean"] = float(np.nanmean(pooled(runs, key)))
    return _clean(out)


def _median(x: np.ndarray) -> dict[str, Any]:
    m, lo, hi = median_interval(x)
    return {"value": m, "ci": [lo, hi], "n": int(np.isfinite(x).sum())}


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def aggregate(tasks: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """IQM of safe success and of success, with 95 % stratified bootstrap intervals, over all the
    document's tasks and over its test-only ones."""
    out: dict[str, Any] = {}
    groups = {"all": list(tasks)}
    novel = [t for t in tasks if protocol.task(t).test_only]
    if novel:
        groups["test_only"] = novel
    for group, names in groups.items():
        for key, fn in (("safe_success", safe_success), ("success", success)):
            p, lo, hi = stratified_bootstrap([fn(tasks[t]["runs"]) for t in names])
            out[f"iqm_{key}_{group}"] = {"value": p, "ci": [lo, hi], "tasks": len(names)}
    ct = np.concatenate([np.where(pooled(tasks[t]["runs"], "success"), pooled(tasks[t]["runs"], "convergence_time"),
                                  math.nan) for t in tasks])
    out["convergence_time_median"] = _median(ct)
    return _clean(out)


def build(entry: Mapping[str, Any], training: Mapping[str, Any] | None, split: str,
          records: Sequence[Mapping[str, Any]], command: str) -> dict[str, Any]:
    """The results document of one entry from its jobs' records (any order)."""
    from .. import __version__

    seed, stream = protocol.split_seed(split)
    by_task: dict[str, list[dict[str, Any]]] = {}
    for rec in records:
        by_task.setdefault(rec["task"], []).append({"seed": rec["seed"], "episodes": rec["episodes"]})
    order = [t.name for t in protocol.TASKS if t.name in by_task]
    tasks: dict[str, Any] = {}
    for name in order:
        t = protocol.task(name)
        runs = sorted(by_task[name], key=lambda r: (r["seed"] is None, r["seed"] if r["seed"] is not None else 0))
        tasks[name] = {"task": t.record(), "runs": runs, "summary": task_summary(runs, t.fields()["max_time"])}
    return {
        "schema": SCHEMA,
        "protocol": {"version": protocol.VERSION, "fingerprint": protocol.FINGERPRINT},
        "entry": dict(entry),
        "training": dict(training) if training is not None else None,
        "evaluation": {"split": split, "stream": stream, "seed": seed,
                       "episodes": {n: tasks[n]["summary"]["episodes"] for n in order}},
        "tasks": tasks,
        "aggregate": aggregate(tasks),
        "command": command,
        "package_version": __version__,
    }


def write(doc: Mapping[str, Any], path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(doc, separators=(",", ":")) + "\n")  # compact: per-episode columns are long
    return p


def read(path: str | Path) -> dict[str, Any]:
    """A results document, validated; ``ValueError`` naming the file otherwise."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{str(path)!r} is not a results file ({err})") from None
    validate(doc, str(path))
    return doc


def validate(doc: Any, name: str = "results") -> None:
    """``ValueError`` naming ``name`` and the first problem if ``doc`` does not follow the schema."""
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"{name!r} is not a results file of schema {SCHEMA!r}")
    missing = [k for k in _TOP if k not in doc]
    if missing:
        raise ValueError(f"{name!r} lacks {missing}")
    if not isinstance(doc["tasks"], dict) or not doc["tasks"]:
        raise ValueError(f"{name!r} has no tasks")
    for tname, t in doc["tasks"].items():
        runs = t.get("runs") if isinstance(t, dict) else None
        if not runs or not all(isinstance(r, dict) and set(EPISODE_COLUMNS) <= set(r.get("episodes", {}))
                               for r in runs):
            raise ValueError(f"{name!r}: task {tname!r} has no runs with the columns {list(EPISODE_COLUMNS)}")


def check_mergeable(docs: Sequence[tuple[str, Mapping[str, Any]]]) -> None:
    """``ValueError`` unless every (name, document) is of one protocol version and fingerprint,
    one split, the same tasks and the same episodes per task and run."""
    if not docs:
        raise ValueError("nothing to merge: give at least one results file")
    ref_name, ref = docs[0]
    for name, d in docs[1:]:
        for what, a, b in (("protocol", d["protocol"], ref["protocol"]),
                           ("split", d["evaluation"]["split"], ref["evaluation"]["split"]),
                           ("tasks", list(d["tasks"]), list(ref["tasks"]))):
            if a != b:
                raise ValueError(f"{name!r} has {what} {a!r} but {ref_name!r} has {b!r}: results of different "
                                 f"{what} never merge")
        for t in ref["tasks"]:
            ea = {len(r["episodes"]["success"]) for r in d["tasks"][t]["runs"]}
            eb = {len(r["episodes"]["success"]) for r in ref["tasks"][t]["runs"]}
            if ea != eb:
                raise ValueError(f"{name!r} has {sorted(ea)} episodes on {t!r} but {ref_name!r} {sorted(eb)}")
    cur = {"version": protocol.VERSION, "fingerprint": protocol.FINGERPRINT}
    if ref["protocol"] != cur:
        raise ValueError(f"{ref_name!r} is of protocol {ref['protocol']!r}, this package's is {cur!r}")
