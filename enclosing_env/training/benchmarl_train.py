"""Training BenchMARL learners the project's way: validation curves, selection and export.

``ValidationCurve`` (a BenchMARL ``Callback``) evaluates the current policy every K frames with
the project's evaluation on *validation* starts and keeps the best actor by ``task.best_key``;
``export`` writes it as a model directory that needs no BenchMARL (``training.torch_actor``);
``train`` does both around one ``enclosing_env.benchmarl.experiment``. The command::

    python -m enclosing_env.training.benchmarl_train --algorithm mappo --frames 1408000 --seed 0 \
        --minibatch-iters 6 --minibatch-size 512 --algo-set lmbda=0.95 \
        --algo-set scale_mapping=biased_softplus_0.5 --validate-every 128000 --out runs/learners/benchmarl_mappo_s0

takes ``python -m enclosing_env.benchmarl``'s options and writes, under ``--out``, BenchMARL's
folder (``benchmarl/``), ``learning_curve.csv`` (``task.LEARNING_CURVE_COLUMNS``, timesteps in
agent-steps), ``validation.csv`` (with the safety figures) and ``model/``, the validation-selected
actor (its ``config.json`` records the budget in frames, agent-steps and wall seconds).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from benchmarl.experiment.callback import Callback

from ..benchmarl import (
    GROUP,
    RL_TASK,
    TorchPolicy,
    actor_state,
    check_options,
    experiment,
    parser,
    task_and_options,
    train_config,
)

#: What ``export`` writes into a model directory (removed first when it is written again).
EXPORT_FILES: tuple[str, ...] = ("actor.pt", "config.json", "learning_curve.csv", "validation.csv")


def export(actor: tuple[dict[str, Any], dict[str, Any]], out_dir: str | Path, meta: dict[str, Any],
           curve_dir: str | Path | None = None) -> Path:
    """Write a model directory that needs no BenchMARL: ``actor.pt`` (``actor``: ``actor_state``'s
    pair), ``config.json`` (``meta`` plus the ``"actor"`` record; ``meta`` must hold ``"algo"``
    ``"benchmarl:<name>"`` and ``"env"``) and, from ``curve_dir``, ``learning_curve.csv`` and
    ``validation.csv``. Checked by loading it back (``load_network``); returns the directory."""
    import json
    import shutil

    import torch

    from ..reporting import prepare_output_dir
    from .sb3 import load_network
    from .torch_actor import check_actor_record

    net, record = actor
    meta = {**meta, "actor": record}
    check_actor_record(meta, f"export to {str(out_dir)!r}")
    if not isinstance(meta.get("env"), dict):
        raise ValueError(f"meta['env']={meta.get('env')!r} is invalid: must be the EnclosingConfig record (to_dict)")
    out = prepare_output_dir(out_dir, EXPORT_FILES, name="out_dir")
    torch.save(net, out / "actor.pt")
    (out / "config.json").write_text(json.dumps(meta, indent=2, default=str))
    for name in ("learning_curve.csv", "validation.csv"):
        if curve_dir is not None and (Path(curve_dir) / name).is_file():
            shutil.copyfile(Path(curve_dir) / name, out / name)
    load_network(out)
    return out


class ValidationCurve(Callback):
    """Every ``every`` frames (and after the last batch): the project's evaluation of the current
    policy (``TorchPolicy``, deterministic) on ``episodes`` *validation* starts (seed
    ``experiments.protocol.VALIDATION_SEED``, in D0, ``max_time`` s: never test starts), one row
    of ``learning_curve.csv`` (``training.task.LEARNING_CURVE_COLUMNS``; ``timesteps`` in
    agent-steps, ``ep_rew_mean`` the unscaled return per robot of the episodes that ended in the
    last batch) and of ``validation.csv`` (its safety figures) in ``out_dir``; keeps a copy of the
    best actor (``actor_state``) by ``training.task.best_key`` in ``best`` / ``best_row``.

    ``coarse_first`` (default): ``best_key``'s order with success at tol first, then at tol_fine,
    then the fastest convergence. BenchMARL's learners stay near 0 % at tol_fine on this task (the
    fine-first order then picks among a few lucky episodes: on validation, MAPPO's seed 0 had
    5 % fine and 5 % coarse success with 92 % of episodes leaving D0 ranked above 100 % coarse
    with none), and the issue's goal is stated at tol."""

    def __init__(self, out_dir: str | Path, every: int, episodes: int = 40, seed: int | None = None,
                 max_time: float = 40.0, coarse_first: bool = True) -> None:
        from ..experiments.protocol import VALIDATION_SEED

        super().__init__()
        if int(every) <= 0:
            raise ValueError(f"every={every!r} is invalid: must be a positive number of frames")
        self.out_dir, self.every, self.episodes = Path(out_dir), int(every), int(episodes)
        self.seed = VALIDATION_SEED if seed is None else int(seed)
        self.max_time, self.coarse_first = float(max_time), bool(coarse_first)
        self.rows: list[dict[str, Any]] = []
        self.val_rows: list[dict[str, Any]] = []
        self.best: tuple[dict[str, Any], dict[str, Any]] | None = None
        self.best_row: dict[str, Any] | None = None
        self._next, self._t0, self._ep_rew = self.every, 0.0, float("nan")

    def __getstate__(self) -> dict[str, Any]:  # BenchMARL pickles its callbacks into config.pkl
        return {**self.__dict__, "experiment": None, "best": None}

    def on_setup(self) -> None:
        import time

        self._t0 = time.perf_counter()

    def on_batch_collected(self, batch: Any) -> None:
        done = batch.get(("next", "done"))[..., 0]
        key = ("next", GROUP, "episode_reward")
        if done.any() and key in batch.keys(True):
            scale = float(self.experiment.task.config.get("reward_scale") or 1.0)
            self._ep_rew = float(batch.get(key)[done].mean()) / scale

    def on_train_end(self, training_td: Any, group: str) -> None:
        exp = self.experiment
        last = exp.total_frames >= exp.config.get_max_n_frames(exp.on_policy)
        if exp.total_frames >= self._next or last:
            while self._next <= exp.total_frames:
                self._next += self.every
            self.evaluate()

    def evaluate(self) -> dict[str, Any]:
        """Evaluate now; append and write the rows; keep the actor if it is the best so far."""
        import time

        from ..evaluation import evaluate, summarize
        from ..reporting import write_rows_csv
        from .sb3 import VALIDATION_COLUMNS
        from .task import LEARNING_CURVE_COLUMNS, best_key, learning_curve_row

        exp = self.experiment
        train_cfg = train_config(exp)
        cfg = train_cfg.replace(max_time=self.max_time, init="in_range")
        s = summarize(evaluate(TorchPolicy(exp.policy, train_cfg), cfg, self.episodes, seed=self.seed,
                               split="validation", batch_size=self.episodes))
        steps = int(exp.total_frames) * train_cfg.n_agents
        row = learning_curve_row(steps, time.perf_counter() - self._t0, self._ep_rew, s)
        row["frames"] = int(exp.total_frames)
        self.rows.append(row)
        self.val_rows.append({"timesteps": steps, "condition": "rl_task", "episodes": self.episodes,
                              "success": s["success_rate"], "success_fine": s["success_rate_fine"],
                              "median_convergence_time": s["convergence_time_median"],
                              "d0_exit_rate": s["d0_exit_rate"], "pair_below_5cm_rate": s["pair_below_5cm_rate"]})
        write_rows_csv(self.rows, self.out_dir / "learning_curve.csv", LEARNING_CURVE_COLUMNS)
        write_rows_csv(self.val_rows, self.out_dir / "validation.csv", VALIDATION_COLUMNS)
        if self.best_row is None or best_key(row, self.coarse_first) > best_key(self.best_row, self.coarse_first):
            self.best, self.best_row = actor_state(exp), row
        return row


def train(algorithm: str, task_config: dict[str, Any], out: str | Path, *, frames: int, seed: int = 0,
          validate_every: int | None = None, validation_episodes: int = 40, validation_max_time: float = 40.0,
          coarse_first: bool = True, **kwargs: Any) -> Path:
    """Train with ``ValidationCurve`` (``validate_every`` frames; default a tenth of ``frames``)
    and export the validation-selected actor to ``out/model`` (``export``); returns that directory.
    ``out`` also holds BenchMARL's folder and the curves; ``kwargs`` go to ``experiment``."""
    import time

    import torch

    from ..reporting import prepare_output_dir

    check_options(algorithm, **{k: kwargs.get(k) for k in ("optimizer_steps", "train_batch_size", "memory_size",
                                                            "init_random_frames")})
    out = prepare_output_dir(out, ("learning_curve.csv", "validation.csv", "model"))
    every = int(validate_every or max(1, frames // 10))
    curve = ValidationCurve(out, every, validation_episodes, max_time=validation_max_time, coarse_first=coarse_first)
    exp = experiment(algorithm, task_config, frames=frames, seed=seed, out=str(out / "benchmarl"),
                     callbacks=[curve], **kwargs)
    t0 = time.perf_counter()
    exp.run()
    wall = time.perf_counter() - t0
    if curve.best is None:
        raise ValueError("no validation evaluation ran (frames below one batch?)")
    train_cfg = train_config(exp)
    n = train_cfg.n_agents
    sel = curve.best_row
    meta = {"algo": f"benchmarl:{algorithm}", "env": train_cfg.to_dict(), "seed": int(seed),
            "budget": {"frames": int(exp.total_frames), "agent_steps": int(exp.total_frames) * n,
                       "wall_s": round(wall, 1), "torch_threads": torch.get_num_threads()},
            "total_timesteps": int(exp.total_frames) * n, "task": "RL_TASK (training.task.training_config)"
            if all(task_config.get(k) == v for k, v in RL_TASK.items()) else "custom",
            "task_config": {k: v for k, v in task_config.items() if k != "reward_weights"},
            "algorithm_config": {k: v for k, v in vars(exp.algorithm_config).items()},
            "experiment_config": {k: getattr(exp.config, k) for k in vars(exp.config)
                                  if k.startswith("on_policy" if exp.on_policy else "off_policy")
                                  or k in ("lr", "gamma", "max_n_frames")},
            "model_cells": list(exp.model_config.num_cells),
            "train_split": "train", "eval_split": "validation", "eval_seed": curve.seed,
            "eval_episodes": curve.episodes, "eval_max_time": curve.max_time, "eval_init": "in_range",
            "selected": {"rule": f"training.task.best_key(coarse_first={curve.coarse_first})",
                         "timesteps": sel["timesteps"], "frames": sel["frames"],
                         "evaluation": curve.rows.index(sel), "of": len(curve.rows),
                         "validation": curve.val_rows[curve.rows.index(sel)]}}
    return export(curve.best, out / "model", meta, curve_dir=out)


def main(argv: list[str] | None = None) -> None:
    ap = parser("python -m enclosing_env.training.benchmarl_train")
    ap.add_argument("--validate-every", type=_positive, default=None,
                    help="frames between validation evaluations (default: a tenth of --frames)")
    ap.add_argument("--val-episodes", type=_positive, default=40, help="validation starts per evaluation")
    ap.add_argument("--select", choices=("coarse", "fine"), default="coarse",
                    help="best_key's order: success at tol first (coarse) or at tol_fine first (fine)")
    args = ap.parse_args(argv)
    try:  # a bad value is one line, before anything is written
        if args.out is None:
            raise ValueError("--out is required (where the curves and the model go)")
        fields, kwargs = task_and_options(args)
        model = train(args.algorithm, fields, args.out, frames=args.frames, seed=args.seed,
                      validate_every=args.validate_every, validation_episodes=args.val_episodes,
                      coarse_first=args.select == "coarse", **kwargs)
    except ValueError as err:
        ap.exit(2, f"{ap.prog}: error: {err}\n")
    print(f"validation-selected actor exported to {model}")


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


if __name__ == "__main__":
    # the importable module's main, so that the pickled callbacks (config.pkl) name this module
    from enclosing_env.training.benchmarl_train import main as _main

    _main()
