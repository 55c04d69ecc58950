"""Trained models as benchmark entries (``experiments.entries`` holds the scripted ones).

A model directory names one trained network (its ``config.json``: ``seed``, ``env``, the
components it is meant to run in — ``"safety_filter"`` and ``"estimator"`` objects — and
optionally ``"weights_from"``, another directory whose network it reuses). Its *replicas* are the
same training command run with other seeds: ``"replicas": ["../ppo_world_s0", …]`` in the
config.json of the directory whose network is used. An entry of a model directory has one run
per replica and the directory itself, each the network inside the same composition, so its
figures pool every training seed (PROTOCOL §4).

``resolve(text, wrap, wrap_params, seeds)`` turns ``bench``'s ENTRY argument into the entry
record and its runs: a registered name or ``module:callable`` (one run), or a model directory.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.config import EnclosingConfig
from ..experiments import protocol
from ..experiments.entries import Composition, ScriptedRun, compose, composition_record, label, parse_wrap
from ..experiments.protocol import Task
from .task import evaluation_config


@dataclass(frozen=True)
class ModelRun:
    """One trained network (``model_dir``, training seed ``seed``) inside ``composition``.
    Loaded where the job runs; the components see the task's world with the network's own
    observation groups and action scaling (as ``load_controller`` builds them)."""

    model_dir: str
    seed: int | None
    composition: Composition = ()

    def build(self, task: Task) -> tuple[Any, EnclosingConfig]:
        from .sb3 import load_network

        net = load_network(self.model_dir)
        world = task.config(net.train_config)  # type: ignore[attr-defined]
        ctrl, cfg = compose(net, world, self.composition)
        return ctrl, evaluation_config(cfg)


def _meta(path: Path) -> dict[str, Any]:
    """The config.json of a model directory, checked (``sb3.check_model_dir``: no torch import)."""
    from .sb3 import check_model_dir

    return check_model_dir(path)


def replicas(model_dir: str | Path) -> list[tuple[int | None, Path]]:
    """(training seed, directory) of the network a model directory uses and of its replicas."""
    path = _network_dir(Path(model_dir), _meta(Path(model_dir)))
    meta = _meta(path)
    out = [(meta.get("seed"), path)]
    for rel in meta.get("replicas", []):
        p = (path / str(rel)).resolve()
        out.append((_meta(p).get("seed"), p))
    seeds = [s for s, _ in out]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{str(model_dir)!r}: its replicas repeat a training seed ({seeds})")
    return sorted(out, key=lambda sp: (sp[0] is None, sp[0] or 0))


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def resolve(text: str, wrap: str | None = None, wrap_params: str | None = None,
            seeds: Sequence[int] | None = None) -> tuple[dict[str, Any], dict[str, Any] | None, list[Any]]:
    """(entry record, training record or None, runs) of ``bench``'s ENTRY.

    ``wrap`` (``--wrap``): the components; ``None`` keeps a model directory's own (its
    config.json's), and for a scripted law means bare. ``seeds``: the training seeds to pool
    (default: all of a model's); refused for a scripted law."""
    path = Path(text)
    if not (path.is_dir() and (path / "config.json").is_file()):
        if seeds:
            raise ValueError(f"--seeds {list(seeds)} is invalid for {text!r}: a scripted controller has no "
                             "training seeds")
        comp = parse_wrap(wrap, wrap_params)
        run = ScriptedRun(text, comp)
        run.build(protocol.task("ideal"))  # a bad spec or bad parameters fail before anything runs
        kind = "callable" if ":" in text else "registered"
        return ({"name": label(text, comp), "controller": text, "kind": kind,
                 "composition": composition_record(comp)}, None, [run])
    meta = _meta(path)
    if wrap is None:
        own = {k: meta[k] for k in ("safety_filter", "estimator") if isinstance(meta.get(k), dict)}
        comp = parse_wrap(list(own), own)
        if wrap_params:
            raise ValueError("--wrap-params needs --wrap (the components whose parameters it sets)")
    else:
        comp = parse_wrap(wrap, wrap_params)
    reps = replicas(path)
    if seeds:
        have = {s for s, _ in reps}
        bad = sorted(set(seeds) - have)
        if bad:
            raise ValueError(f"--seeds {bad} are not training seeds of {text!r} (it has {sorted(have, key=str)})")
        reps = [(s, p) for s, p in reps if s in set(seeds)]
    runs = [ModelRun(str(p), s, comp) for s, p in reps]
    runs[0].build(protocol.task("ideal"))  # an unloadable model or bad parameters fail here
    net = _network_dir(path, meta)
    primary = _meta(net)
    name = label(net.name, comp)
    training = {"seeds": [s for s, _ in reps], "models": [_display(p) for _, p in reps],
                "train_split": primary.get("train_split", "bare seeds (before splits)"),
                "selection_split": primary.get("eval_split", "validation"),
                "selection_seed": primary.get("eval_seed"), "algo": primary.get("algo"),
                "timesteps": primary.get("total_timesteps"), "init_model": primary.get("init_model")}
    entry = {"name": name, "controller": net.name, "kind": "model", "model": _display(path),
             "composition": composition_record(comp)}
    return entry, training, runs


def _network_dir(path: Path, meta: dict[str, Any]) -> Path:
    """The directory whose network a model directory uses (``ppo_world`` for ``ppo_world_estimator``)."""
    if meta.get("weights_from") is not None:
        return (path / str(meta["weights_from"])).resolve()
    return path.resolve()
