"""``enclosing-env paper``: the paper's Section 5 scenario under the hybrid law (12).

Five robots from the paper's initial states, dt = 0.01, 60 s. Writes the figures of the paper
(Figs. 10–12 trajectories at t = 5, 15, 35 s; Fig. 13 y_e; Fig. 14 θ_e; Fig. 15 ψ⁻ with 2π/5),
the inputs and regions, ``metrics.json`` and prints a summary.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

HELP = "reproduce the paper's Section 5 simulation under the hybrid law: figures and metrics.json"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/paper", help="output directory")
    p.add_argument("--max-time", type=float, default=60.0, help="simulated time (s)")
    p.add_argument("--snapshots", type=float, nargs="+", default=(5.0, 15.0, 35.0),
                   help="times of the trajectory snapshots (s), as in Figs. 10–12")


def region_sequence(times: np.ndarray, regions: np.ndarray) -> list[list[list[Any]]]:
    """Per robot: [[region name, entry time], …] with consecutive repeats merged."""
    from ..policies.hybrid import Region

    out = []
    for i in range(regions.shape[1]):
        col = regions[:, i]
        change = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
        out.append([[Region(int(col[k])).name, round(float(times[k]), 4)] for k in change])
    return out


class _CountSaturation:
    """The hybrid policy, counting the robot-steps at which law (12) hit the bounds."""

    def __init__(self, policy: Any) -> None:
        self.policy, self.count = policy, 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        actions, _, saturated = self.policy.act_with_info(obs)
        self.count += int(np.count_nonzero(saturated))
        return actions


def paper_metrics(max_time: float = 60.0) -> tuple[dict[str, Any], Any]:
    """Run the scenario; returns (metrics dict, recorded rollout)."""
    from ..core.config import EnclosingConfig
    from ..evaluation import evaluate
    from ..policies.hybrid import HybridPolicy, Region, check_gains
    from ..render.recording import record_rollout

    cfg = EnclosingConfig.preset("paper", max_time=max_time)
    with warnings.catch_warnings():  # the paper's k1 exceeds δv̄/R by 0.17 % (SPEC §5): reported below
        warnings.simplefilter("ignore", UserWarning)
        policy = HybridPolicy(cfg)
    ro = record_rollout(policy, cfg, seed=0)
    # SPEC §7 metrics from the project's evaluation (same start: the paper's states). The law
    # saturates its own output before the env could clip it, so count the law's own flags too.
    counting = _CountSaturation(policy)
    row = evaluate(counting, cfg, episodes=1, seed=0, batch_size=1).rows()[0]
    t = ro.times
    d = np.hypot(ro.states[..., 0] - cfg.target[0], ro.states[..., 1] - cfg.target[1])
    all_d0 = (d <= 2 * cfg.R).all(axis=1)
    all_s = (ro.regions == Region.S).all(axis=1)

    def first(mask: np.ndarray) -> float | None:
        idx = np.flatnonzero(mask)
        return round(float(t[idx[0]]), 4) if idx.size else None

    psi_in_s = np.where(ro.has_neighbour, ro.psi_minus, np.inf)[all_s]
    entered = np.maximum.accumulate(d <= 2 * cfg.R, axis=0)
    left_d0 = int(((d > 2 * cfg.R) & entered).any(axis=0).sum())

    def num(x: Any) -> float | None:
        x = float(x)
        return None if math.isnan(x) else float(f"{x:.6g}")

    metrics = {
        "scenario": "paper Section 5: n=5, R=3, v_max=12, omega_max=50, r0=0.25, dt=0.01",
        "gain_warnings": check_gains(policy.gains, cfg),
        "max_time": max_time,
        "time_all_in_D0": first(all_d0),
        "time_all_in_S": first(all_s),
        "convergence_time_tol_0.05": num(row["convergence_time"]),
        "convergence_time_tol_0.01": num(row["convergence_time_fine"]),
        "final_spacing_error": num(row["final_spacing_error"]),
        "final_abs_y_e": num(row["final_y_error"]),
        "final_abs_theta_e": num(row["final_theta_error"]),
        "min_psi_minus_while_all_in_S": num(psi_in_s.min()) if psi_in_s.size else None,
        "min_pairwise_distance": num(row["min_distance"]),
        "saturation_events": int(row["saturations"]) + counting.count,
        "robots_that_left_D0_after_entering": left_d0,
        "control_effort": num(row["control_effort"]),
        "region_sequence": region_sequence(t, ro.regions),
    }
    return metrics, ro


def run(args: argparse.Namespace) -> int:
    from ..render.plots import paper_figures, save_figures

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    metrics, ro = paper_metrics(args.max_time)
    figs = paper_figures(ro, snapshot_times=tuple(args.snapshots))
    paths = save_figures(figs, out, dpi=150)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    print("Section 5 of Lan, Yan & Lin (2010) under the hybrid law (12), dt = 0.01 s:")
    for key in ("time_all_in_D0", "time_all_in_S", "convergence_time_tol_0.05", "convergence_time_tol_0.01",
                "final_spacing_error", "final_abs_y_e", "final_abs_theta_e", "min_psi_minus_while_all_in_S",
                "min_pairwise_distance", "saturation_events", "robots_that_left_D0_after_entering"):
        print(f"  {key:<36s} {metrics[key]}")
    for i, seq in enumerate(metrics["region_sequence"]):
        print(f"  robot_{i}: " + " → ".join(f"{name}@{t:g}s" for name, t in seq))
    print(f"wrote {len(paths)} figures and metrics.json to {out}/")
    return 0
