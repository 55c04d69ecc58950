"""``enclosing-env paper``: the paper's Section 5 scenario under the hybrid law (12).

Five robots from the paper's initial states, dt = 0.01, 60 s. Writes the figures of the paper
(Figs. 10–12 trajectories at t = 5, 15, 35 s; Fig. 13 y_e; Fig. 14 θ_e; Fig. 15 ψ⁻ with 2π/5),
the inputs and regions, ``metrics.json`` and prints a summary.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from ._options import add_config_options, add_out, add_quiet, config_from_options

HELP = "reproduce the paper's Section 5 simulation under the hybrid law: figures and metrics.json"


#: Files this command writes (removed first when it is rerun into the same directory).
PAPER_FILES: tuple[str, ...] = ("trajectories.png", "y_e.png", "theta_e.png", "psi_minus.png", "inputs.png",
                                "regions.png", "metrics.json")


def configure(p: argparse.ArgumentParser) -> None:
    add_out(p, "runs/paper")
    p.add_argument("--snapshots", type=float, nargs="+", default=(5.0, 15.0, 35.0),
                   help="times of the trajectory snapshots (s), as in Figs. 10–12")
    add_quiet(p)
    add_config_options(p, preset="paper")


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


def paper_metrics(cfg: Any = None, progress: bool = False) -> tuple[dict[str, Any], Any]:
    """Run the scenario (default: the "paper" preset); returns (metrics dict, recorded rollout)."""
    from ..core.config import EnclosingConfig
    from ..evaluation import evaluate
    from ..policies.hybrid import HybridPolicy, Region, check_gains
    from ..render.recording import RolloutRecorder

    cfg = EnclosingConfig.preset("paper") if cfg is None else cfg
    max_time = cfg.episode_time
    policy = HybridPolicy(cfg, warn=False)  # the paper's k1: known, reported
    # One simulation gives both the figures' trajectory and the metrics of docs/metrics.md (same
    # start: the paper's states). The law saturates its own output before the env could clip it,
    # so the law's own saturation flags are counted too.
    counting = _CountSaturation(policy)
    recorder = RolloutRecorder(policy, cfg)
    row = evaluate(counting, cfg, episodes=1, seed=0, batch_size=1, observer=recorder, progress=progress,
                   progress_desc="paper").rows()[0]
    ro = recorder.rollout()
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
        "scenario": (f"paper Section 5: n={cfg.n_agents}, R={cfg.R:g}, v_max={cfg.v_max:g}, "
                     f"omega_max={cfg.omega_max:g}, r0={cfg.r0:g}, dt={cfg.dt:g}"),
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
    from ..reporting import prepare_output_dir, write_json

    cfg = config_from_options(args)
    out = prepare_output_dir(args.out, PAPER_FILES)
    metrics, ro = paper_metrics(cfg, progress=not args.quiet)
    figs = paper_figures(ro, snapshot_times=tuple(args.snapshots))
    paths = save_figures(figs, out, dpi=150)
    write_json(metrics, out / "metrics.json")
    print(f"Section 5 of Lan, Yan & Lin (2010) under the hybrid law (12), dt = {cfg.dt:g} s:")
    for key in ("time_all_in_D0", "time_all_in_S", "convergence_time_tol_0.05", "convergence_time_tol_0.01",
                "final_spacing_error", "final_abs_y_e", "final_abs_theta_e", "min_psi_minus_while_all_in_S",
                "min_pairwise_distance", "saturation_events", "robots_that_left_D0_after_entering"):
        print(f"  {key:<36s} {metrics[key]}")
    for i, seq in enumerate(metrics["region_sequence"]):
        print(f"  robot_{i}: " + " → ".join(f"{name}@{t:g}s" for name, t in seq))
    for violation in metrics["gain_warnings"]:  # said here once, not warned on every run of the law
        print(f"note: the paper's gains break an admissibility bound, {violation} (docs/model.md §5)")
    print(f"wrote {len(paths)} figures and metrics.json to {out}/")
    return 0
