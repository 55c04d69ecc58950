"""Running an entry on the protocol's tasks: one *job* per (run, task), here, in a local pool of
processes, or as Ray tasks on a cluster; every job is deterministic by (task, split, episode),
so all three give the same per-episode records, hence the same results file.

A job's record keeps, per episode, what the protocol's figures are computed from
(``EPISODE_COLUMNS``); ``experiments.results`` turns the records into the results file.
"""

from __future__ import annotations

import math
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..evaluation import evaluate, safe_episodes
from .protocol import MEASURES, Task, split_seed

#: Per-episode columns a results file keeps (the rest of ``evaluation.METRIC_COLUMNS`` is not
#: needed by any protocol figure).
EPISODE_COLUMNS: tuple[str, ...] = (
    "success", "success_fine", "safe", "convergence_time", "steady_y_error", "steady_theta_error",
    "final_spacing_error", "min_distance", "start_min_distance", "d0_exit", "z0_entry", "control_effort",
)


@dataclass(frozen=True)
class Job:
    """One run of an entry on one task (picklable: it travels to workers)."""

    run: Any
    task: Task
    split: str
    episodes: int
    batch_size: int = 1000


def run_job(job: Job) -> dict[str, Any]:
    """Evaluate one job; ``{"task", "seed", "episodes": {column: list}}`` plus its wall time."""
    policy, cfg = job.run.build(job.task)
    _one_thread()
    seed, stream = split_seed(job.split)
    t0 = time.perf_counter()
    ev = evaluate(policy, cfg, job.episodes, seed, split=stream, batch_size=min(job.batch_size, job.episodes),
                  near_distance=MEASURES["near_distance"], final_window=job.task.final_window)
    c = {k: np.asarray(v) for k, v in ev.columns.items()}
    cols = {
        "success": c["success"].astype(bool), "success_fine": c["success_fine"].astype(bool),
        "safe": safe_episodes(c), "convergence_time": c["convergence_time"].astype(float),
        "steady_y_error": c["steady_y_error"], "steady_theta_error": c["steady_theta_error"],
        "final_spacing_error": c["final_spacing_error"], "min_distance": c["min_distance"],
        "start_min_distance": c["start_min_distance"], "d0_exit": np.asarray(c["d0_exits"]) > 0,
        "z0_entry": np.asarray(c["z0_entries"]) > 0, "control_effort": c["control_effort"],
    }
    return {"task": job.task.name, "seed": job.run.seed,
            "episodes": {k: _plain_list(np.asarray(v)) for k, v in cols.items()},
            "wall_time_s": time.perf_counter() - t0}


def _one_thread() -> None:
    """One torch thread per job: a learned policy's small batches run 7x faster so on a loaded
    2-core machine (measured: 57.6 -> 7.9 s for a 40-episode job), and jobs run side by side."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _plain_list(a: np.ndarray) -> list[Any]:
    if a.dtype == bool:
        return [bool(x) for x in a]
    # 9 significant digits: the figures are stable, and the file stays small
    return [None if not math.isfinite(float(x)) else float(f"{float(x):.9g}") for x in a]


def run_jobs(jobs: Sequence[Job], *, address: str | None = None, workers: int = 1,
             log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Every job's record, in ``jobs`` order: here (``workers`` = 1), in a pool of ``workers``
    processes, or on the Ray cluster at ``address`` ("local" starts one here)."""
    def note(i: int, rec: dict[str, Any]) -> None:
        if log is not None:
            e = rec["episodes"]
            log(f"[{i}/{len(jobs)}] {rec['task']} seed {rec['seed']}: success {np.mean(e['success']):.0%}, "
                f"safe success {np.mean(np.logical_and(e['success'], e['safe'])):.0%} "
                f"({rec['wall_time_s']:.1f} s)")

    if address is not None:
        return _on_ray(jobs, address, note)
    if workers <= 1:
        out = []
        for i, j in enumerate(jobs, 1):
            out.append(run_job(j))
            note(i, out[-1])
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    out_: list[dict[str, Any] | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futs = {pool.submit(run_job, j): i for i, j in enumerate(jobs)}
        for done, f in enumerate(as_completed(futs), 1):
            out_[futs[f]] = f.result()
            note(done, out_[futs[f]])  # type: ignore[arg-type]
    return out_  # type: ignore[return-value]


#: Seconds to wait for a Ray cluster's port to answer: ``ray.init`` itself retries an
#: unreachable cluster for a minute or more before it gives up.
CONNECT_TIMEOUT = 3.0


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Refuse a Ray cluster address that nothing answers at within ``timeout`` seconds. ``HOST:PORT``
    (the head's GCS port) and ``ray://HOST:PORT`` (its client server) are tried with one TCP
    connection; "local" and "auto" are Ray's to resolve. ``ValueError`` naming the address."""
    if address in ("local", "auto"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"address={address!r} is invalid: give HOST:PORT, ray://HOST:PORT, 'auto' or 'local'")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as err:
        reason = "timed out" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise ValueError(f"address={address!r}: no Ray cluster answers at {host}:{port} ({reason})") from None


def _on_ray(jobs: Sequence[Job], address: str, note: Callable[[int, dict[str, Any]], None]) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError as err:
        raise ValueError(f"address={address!r} needs Ray (pip install 'enclosing-env[rllib]'): {err}") from None
    check_reachable(address)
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
        remote = ray.remote(num_cpus=1)(run_job)
        refs = [remote.remote(j) for j in jobs]
        index = {r: i for i, r in enumerate(refs)}
        out: list[dict[str, Any] | None] = [None] * len(refs)
        pending, done = list(refs), 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                out[index[r]] = ray.get(r)
                done += 1
                note(done, out[index[r]])  # type: ignore[arg-type]
        return out  # type: ignore[return-value]
    finally:
        if started:
            ray.shutdown()
