"""The committed learners: one family per (library, algorithm, training world), each over several
training seeds, with its learning curves and budget (``enclosing-env learners``).

A family is a committed model directory and its replicas (``training.entries.replicas``): one
directory per training seed, each with the run's ``config.json`` and ``learning_curve.csv`` (the
training-time evaluations on validation starts: ``training.task.LEARNING_CURVE_COLUMNS``, in
agent-steps, one robot's step each). ``page()`` tables the families (budget, wall time, what each
trains on, the validation figures of the selected checkpoints); ``plot_curves()`` draws success
against agent-steps: the mean over seeds and the range the seeds span.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: The checkout's model directories (``Learner.model_dir`` is relative to the checkout).
ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Learner:
    """One committed learner family.

    Args:
        name: the family's label (library and algorithm).
        model_dir: its model directory, relative to the checkout (replicas: the other seeds).
        world: what it trains on, in words.
    """

    name: str
    model_dir: str
    world: str

    def runs(self, root: Path = ROOT) -> list[tuple[int | None, Path]]:
        """(training seed, directory) of every seed of the family."""
        from .entries import replicas

        return replicas(root / self.model_dir)


#: The families of the benchmark's learned rows (docs/rl/learners.md). Each trains on the train
#: split only: the "train" streams of train-task worlds; every choice is made on validation starts.
LEARNERS: tuple[Learner, ...] = (
    Learner("SB3 PPO (fine-tuned)", "baselines/models/ppo_world",
            "mixture `world` (10 train conditions), fine-tuned from `ppo_n5` (ideal world, 20 M agent-steps)"),
    Learner("SB3 PPO", "baselines/models/sb3_ppo", "mixture `protocol_train` (the 8 train tasks), from scratch"),
    Learner("sb3-contrib RecurrentPPO (LSTM)", "baselines/models/sb3_rppo",
            "mixture `broad` (train tasks, 3 noise levels, n = 4, 5, 8, dt = 0.08, 0.1, 0.12 s), from scratch"),
    Learner("BenchMARL MAPPO", "baselines/models/benchmarl_mappo", "the ideal train task, from scratch"),
    Learner("BenchMARL IPPO", "baselines/models/benchmarl_ippo", "the ideal train task, from scratch"),
    Learner("BenchMARL MASAC", "baselines/models/benchmarl_masac", "the ideal train task, from scratch"),
)


def committed(learners: Sequence[Learner] = LEARNERS, root: Path = ROOT) -> list[Learner]:
    """The families whose model directory is in the checkout."""
    return [ln for ln in learners if (root / ln.model_dir / "config.json").is_file()]


def read_curve(path: str | Path) -> dict[str, np.ndarray]:
    """A ``learning_curve.csv`` as columns of floats (an empty cell is NaN)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{str(path)!r} has no evaluation rows")
    return {k: np.array([float(r[k]) if r[k].strip() else math.nan for r in rows]) for k in rows[0]}


def seed_band(curves: Sequence[dict[str, np.ndarray]], key: str = "success",
              points: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(agent-steps, mean, min, max) of ``key`` over seeds, on a common grid of ``points`` steps
    spanning the range every seed covers (each seed's curve linearly interpolated)."""
    if not curves:
        raise ValueError("seed_band needs at least one curve")
    lo = max(float(c["timesteps"][0]) for c in curves)
    hi = min(float(c["timesteps"][-1]) for c in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    ys = np.array([np.interp(grid, c["timesteps"], c[key]) for c in curves])
    return grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0)


def _selected_row(meta: dict[str, Any], curve: dict[str, np.ndarray]) -> int:
    """The learning-curve row of the committed checkpoint: ``meta["selected"]["timesteps"]`` if the
    run records it, else the row the training-time selection kept (``task.best_key``, the first
    best row, as SB3's ``best/``)."""
    from .task import best_key

    at = (meta.get("selected") or {}).get("timesteps")
    if at is not None:
        return int(np.argmin(np.abs(curve["timesteps"] - float(at))))
    coarse = len(meta.get("eval_conditions") or ()) > 1
    keys = [best_key({k: float(v[i]) for k, v in curve.items()}, coarse) for i in range(len(curve["timesteps"]))]
    return max(range(len(keys)), key=lambda i: (keys[i], -i))


def summary(learner: Learner, root: Path = ROOT) -> dict[str, Any]:
    """The family's budget, wall time and selected validation figures, per seed and pooled."""
    seeds, budget, wall, succ, fine, d0 = [], [], [], [], [], []
    algo = None
    from .sb3 import check_model_dir

    for seed, path in learner.runs(root):
        meta, curve = check_model_dir(path), read_curve(path / "learning_curve.csv")
        k = _selected_row(meta, curve)
        seeds.append(seed)
        algo = algo or meta.get("algo")
        budget.append(float(meta.get("total_timesteps", curve["timesteps"][-1])))
        wall.append(float(meta.get("wall_s", curve["wall_s"][-1])))
        succ.append(float(curve["success"][k]))
        fine.append(float(curve["success_fine"][k]))
        d0.append(float(curve["d0_exit_rate"][k]))
    conds = meta.get("eval_conditions") or []
    validated = f"{len(conds)} train conditions, pooled" if len(conds) > 1 else (conds[0] if conds else "ideal")
    return {"name": learner.name, "algo": algo, "seeds": seeds, "world": learner.world, "validated": validated,
            "agent_steps": budget, "wall_s": wall, "success": succ, "success_fine": fine, "d0_exit": d0}


def _range(values: Sequence[float], scale: float = 100.0, spec: str = ".0f") -> str:
    v = np.asarray(values, float) * scale
    return f"{v.mean():{spec}} [{v.min():{spec}}, {v.max():{spec}}]"


def page(learners: Sequence[Learner], figure: str = "learning_curves.png", root: Path = ROOT) -> str:
    """The learners page: one row per family, then the learning curves."""
    out = ["# Learners\n",
           "Every learned family of the leaderboard, each trained with several seeds on the train split only "
           "(the \"train\" streams of train-task worlds). The learning curves are the training-time evaluations "
           "on validation starts of the train tasks (starts in D0, 40 s episodes); checkpoints are chosen there. "
           "Figures: mean over seeds [lowest, highest seed]. A family validated on a mixture pools its "
           "conditions' episodes, so its curve is not comparable with one validated on the ideal task alone: "
           "compare families on the leaderboard, where every entry plays every task. The test-split figures "
           "are in the leaderboard.\n",
           "| family | algorithm | seeds | trains on | validated on | agent-steps per seed "
           "| wall time per seed (s, 1 core) | validation success, tol 0.05 (%) | tol 0.01 (%) "
           "| episodes leaving D0 (%) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for ln in learners:
        s = summary(ln, root)
        out.append(f"| {s['name']} | {s['algo']} | {', '.join(str(x) for x in s['seeds'])} | {s['world']} "
                   f"| {s['validated']} "
                   f"| {np.mean(s['agent_steps']) / 1e6:.1f} M | {_range(s['wall_s'], 1.0)} | {_range(s['success'])} "
                   f"| {_range(s['success_fine'])} | {_range(s['d0_exit'])} |")
    out += ["", f"![learning curves]({figure})", "",
            "Regenerate: `enclosing-env learners --out DIR` (this page and the figure, from the committed "
            "directories' `config.json` and `learning_curve.csv`).", ""]
    return "\n".join(out)


def plot_curves(learners: Sequence[Learner], path: str | Path, root: Path = ROOT, dpi: int = 120) -> Path:
    """Validation success (tol 0.05) and episodes leaving D0 against agent-steps, per family: the
    mean over seeds with the band the seeds span."""
    from ..render.plots import new_figure, save_figure

    fig, (ax_s, ax_d) = new_figure(1, 2, figsize=(10.0, 3.6))
    for j, ln in enumerate(learners):
        curves = [read_curve(p / "learning_curve.csv") for _, p in ln.runs(root)]
        for ax, key in ((ax_s, "success"), (ax_d, "d0_exit_rate")):
            x, mean, lo, hi = seed_band(curves, key)
            ax.plot(x / 1e6, 100 * mean, color=f"C{j}", label=f"{ln.name} ({len(curves)} seeds)")
            ax.fill_between(x / 1e6, 100 * lo, 100 * hi, color=f"C{j}", alpha=0.2, lw=0)
    ax_s.set(xlabel="agent-steps (millions)", ylabel="validation success, tol 0.05 (%)", ylim=(-2, 102))
    ax_d.set(xlabel="agent-steps (millions)", ylabel="episodes leaving D0 (%)", ylim=(-2, 102))
    for ax in (ax_s, ax_d):
        ax.grid(alpha=0.3)
    ax_d.legend(fontsize=7, loc="upper right")
    return save_figure(fig, path, dpi=dpi)
