"""``enclosing-env compare``: a trained SB3 policy against the paper's hybrid law, same starts.

Both are judged by ``evaluation.evaluate`` on the same (config, seed) — so on exactly the same
initial states — at the learned policy's control period; the hybrid law also at its native
dt = 0.01 s (starts do not depend on dt). The learned policy is also tested at other team sizes.
Writes ``comparison.md``, ``comparison.csv``, ``summary.json`` and figures.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ._options import (
    add_config_options,
    add_near_distance,
    add_out,
    add_quiet,
    check_model_dir,
    config_from_options,
    nonneg_int,
    positive_float,
    positive_int,
)

HELP = "compare a trained SB3 policy with the hybrid law on the same starts (table + figures)"

#: Files this command writes (removed first when it is rerun into the same directory).
COMPARE_FILES: tuple[str, ...] = ("comparison.md", "comparison.csv", "summary.json", "spacing_error.png",
                                  "trajectories_side_by_side.png", "learning_curve.png")

#: Columns of the comparison table: (header, summary key, format).
TABLE: tuple[tuple[str, str, str], ...] = (
    ("policy", "policy", "{}"),
    ("starts", "starts", "{}"),
    ("n", "n", "{}"),
    ("dt (s)", "dt", "{:g}"),
    ("success 0.05", "success_rate", "{:.1%}"),
    ("success 0.01", "success_rate_fine", "{:.1%}"),
    ("median conv. 0.05 (s)", "convergence_time_median", "{:.2f}"),
    ("p95 conv. 0.05 (s)", "convergence_time_p95", "{:.2f}"),
    ("median conv. 0.01 (s)", "convergence_time_median_fine", "{:.2f}"),
    ("p95 conv. 0.01 (s)", "convergence_time_p95_fine", "{:.2f}"),
    ("final spacing err. (rad)", "final_spacing_error_mean", "{:.2e}"),
    ("min distance (m)", "min_distance_min", "{:.3f}"),
    ("episodes with a pair < near (m)", "near_collision_rate", "{:.1%}"),
    ("control effort", "control_effort_mean", "{:.0f}"),
    ("episodes with a D0 exit", "d0_exit_rate", "{:.1%}"),
    ("episodes with a Z0 entry", "z0_entry_rate", "{:.1%}"),
)


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="baselines/models/ppo_n5", help="run directory of a trained SB3 policy")
    p.add_argument("--episodes", type=positive_int, default=200, help="episodes per table row")
    p.add_argument("--seed", type=nonneg_int, default=7,
                   help="root seed of the test starts (test split: never a training or validation stream; a model "
                        "trained before the splits refuses its own training and evaluation seeds)")
    p.add_argument("--hybrid-dt", type=positive_float, default=0.01, help="the hybrid law's native control period")
    p.add_argument("--sweep-n-agents", type=positive_int, nargs="*", default=[3, 8, 12],
                   help="other team sizes for the learned policy")
    add_near_distance(p, default=0.05)
    p.add_argument("--curves", nargs="*", default=None,
                   help="learning_curve.csv files to plot (default: the model's own)")
    p.add_argument("--batch-size", type=positive_int, default=200, help="episodes simulated at once")
    add_out(p, "runs/compare")
    add_quiet(p)
    add_config_options(p, preset=None, defaults={"max_time": 60.0}, skip=("n_agents", "init"),
                       base_label="the model's training configuration, physical actions, 60 s episodes")


def comparison_rows(learned: Any, base: Any, *, episodes: int, seed: int, hybrid_dt: float, sizes: list[int],
                    near: float, batch_size: int, progress: bool = True) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Evaluate every (policy, starts, n, dt) case on the evaluation configuration ``base``;
    returns table rows and spacing-error bands."""
    from ..evaluation import evaluate, summarize
    from ..policies.hybrid import HybridPolicy

    rows: list[dict[str, Any]] = []
    bands: dict[str, Any] = {}

    def case(name: str, policy: Any, cfg: Any, starts: str, band: bool = False) -> None:
        ev = evaluate(policy, cfg, episodes, seed=seed, batch_size=batch_size, near_distance=near,
                      record_spacing=band, spacing_stride=max(1, int(round(0.1 / cfg.dt))),
                      progress=progress, progress_desc=f"{name} {starts} n={cfg.n_agents} dt={cfg.dt:g}")
        s = summarize(ev.columns)
        rows.append({"policy": name, "starts": starts, "n": cfg.n_agents, "dt": cfg.dt,
                     "near_distance": near, **s})
        if band:
            bands[f"{name} (dt {cfg.dt:g} s)"] = ev.spacing_quantiles()

    def hybrid(cfg: Any) -> Any:
        return HybridPolicy(cfg, warn=False)  # the paper's k1 over its bound: known (docs/model.md)

    for starts in ("in_range", "square"):
        cfg = base.replace(init=starts)
        main = starts == "in_range"
        case("learned", learned, cfg, starts, band=main)
        case("hybrid", hybrid(cfg), cfg, starts, band=main)
        if hybrid_dt and hybrid_dt != cfg.dt:
            c2 = cfg.replace(dt=hybrid_dt)
            case("hybrid", hybrid(c2), c2, starts, band=main)
    for n in sizes:
        cfg = base.replace(init="in_range", n_agents=n)
        case("learned", learned, cfg, "in_range")
        case("hybrid", hybrid(cfg), cfg, "in_range")
    return rows, bands


def write_table(rows: list[dict[str, Any]], out: Path) -> str:
    """``comparison.md`` and ``comparison.csv`` of the rows; returns the Markdown."""
    from ..reporting import markdown_table, write_rows_csv

    md = markdown_table(rows, TABLE)
    (out / "comparison.md").write_text(md)
    keys = ["policy", "starts", "n", "dt", "near_distance"] + [k for _, k, _ in TABLE[4:]]
    write_rows_csv(rows, out / "comparison.csv", keys)
    return md


def side_by_side(learned: Any, base: Any, seed: int, path: Path) -> dict[str, float]:
    """Trajectories of both policies from one shared start (episode 0 of the seed); returns
    each one's mean forward speed over the last 5 s (the formation's orbit speed)."""
    from ..core.scenarios import initial_states
    from ..policies.hybrid import HybridPolicy
    from ..render.plots import new_figure, plot_trajectories, save_figure, trajectory_limits
    from ..render.recording import record_rollout

    cfg = base.replace(init="in_range")
    start = initial_states(cfg, seed, [0])[0]
    hyb = HybridPolicy(cfg, warn=False)
    ros = {"learned": record_rollout(learned, cfg, initial_state=start, regions=False),
           "hybrid law": record_rollout(hyb, cfg, initial_state=start, regions=False)}
    fig, axs = new_figure(1, 2, figsize=(9.0, 4.4))
    lim = trajectory_limits(np.concatenate([r.states for r in ros.values()]), cfg)
    speeds = {}
    for ax, (name, ro) in zip(np.atleast_1d(axs), ros.items()):
        t_show = min(20.0, float(ro.times[-1]))
        plot_trajectories(ro.states, times=ro.times, t=t_show, config=cfg, ax=ax, limits=lim,
                          legend=name == "learned", title=f"{name}, dt = {cfg.dt:g} s, t = {t_show:g} s")
        tail = ro.times >= ro.times[-1] - 5.0
        speeds[name] = float(np.mean(ro.actions[tail, :, 0]))
    save_figure(fig, path, dpi=130)
    return speeds


def run(args: argparse.Namespace) -> int:
    check_model_dir(args.model)  # before the learner (torch, SB3) is imported: a bad directory fails at once
    from ..render.stats import plot_learning_curves, plot_spacing_bands
    from ..reporting import prepare_output_dir, write_json
    from ..training.sb3 import check_held_out, load_controller
    from ..training.task import evaluation_config

    learned = load_controller(args.model)
    check_held_out(learned.run_meta, args.seed)
    train_cfg = learned.train_config
    base = config_from_options(args, base=evaluation_config(train_cfg, max_time=60.0))
    out = prepare_output_dir(args.out, COMPARE_FILES)
    rows, bands = comparison_rows(learned, base, episodes=args.episodes, seed=args.seed, hybrid_dt=args.hybrid_dt,
                                  sizes=args.sweep_n_agents, near=args.near_distance, batch_size=args.batch_size,
                                  progress=not args.quiet)
    md = write_table(rows, out)
    speeds = side_by_side(learned, base, args.seed, out / "trajectories_side_by_side.png")
    plot_spacing_bands(bands, out / "spacing_error.png", tol=train_cfg.tol_fine)
    own = Path(args.model) / "learning_curve.csv"
    curves = args.curves or ([str(own)] if own.exists() else [])
    if curves:
        plot_learning_curves({Path(c).parent.name: c for c in curves}, out / "learning_curve.png")
    write_json({"model": str(args.model), "seed": args.seed, "episodes": args.episodes,
                "orbit_speed_last_5s": speeds, "rows": rows}, out / "summary.json")
    print(md)
    print("mean forward speed over the last 5 s (shared start):",
          ", ".join(f"{k} {v:.2f} m/s" for k, v in speeds.items()))
    print(f"wrote comparison.md, comparison.csv, summary.json and figures to {out}/")
    return 0
