"""A BenchMARL-trained actor as a project ``Policy``, with plain torch (no BenchMARL or TorchRL).

A model directory of a BenchMARL run (``enclosing_env.benchmarl.export``) holds:

* ``actor.pt``: the state dict of the shared actor MLP as ``torch.nn.Sequential`` (``Linear``,
  activation, …, ``Linear``; keys ``"0.weight"``, ``"0.bias"``, ``"2.weight"``…);
* ``config.json``: ``"algo": "benchmarl:<name>"``, ``"env"`` (the ``EnclosingConfig`` record it
  trained in), ``"actor"`` (the network: ``obs_dim``, ``hidden``, ``activation``, the
  distribution's action bounds ``low``/``high``), seed, budget and selection;
* ``learning_curve.csv``: its validation curve.

The MLP's output is the TanhNormal's (loc, scale) per robot; the deterministic action, as
BenchMARL's ``ExplorationType.DETERMINISTIC`` takes it (``TanhNormal.deterministic_sample``: the
base Normal's mean through the tanh and the affine map onto [low, high]), is
``low + (high − low)·(tanh(loc) + 1)/2``. A test checks it equal to the BenchMARL policy's.
Nothing here is imported by ``check_model_dir`` but ``ACTOR_FILE``, ``ALGO_PREFIX`` and
``check_actor_record`` (no torch).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import EnclosingConfig, safe_repr
from ..policies.base import real_observation

#: The network file of a BenchMARL model directory (``model.zip`` is SB3's).
ACTOR_FILE = "actor.pt"
#: ``"algo"`` of a BenchMARL model directory: this prefix and the algorithm's name.
ALGO_PREFIX = "benchmarl:"
#: The algorithms whose actors this module loads (a shared MLP with a TanhNormal head).
BENCHMARL_ALGORITHMS: tuple[str, ...] = ("mappo", "ippo", "masac")
#: Activations the actor may use (BenchMARL's ``MlpConfig.activation_class``, by name).
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu", "elu")


def is_benchmarl(algo: Any) -> bool:
    """Whether a config.json's ``"algo"`` names a BenchMARL run."""
    return isinstance(algo, str) and algo.startswith(ALGO_PREFIX)


def check_actor_record(meta: Mapping[str, Any], what: str) -> None:
    """Check a BenchMARL config.json's ``"algo"`` and ``"actor"`` without importing torch;
    ``ValueError`` naming the field."""
    algo = meta.get("algo")
    name = algo[len(ALGO_PREFIX):] if is_benchmarl(algo) else None
    if name not in BENCHMARL_ALGORITHMS:
        raise ValueError(f"{what}: config.json has algo={safe_repr(algo)}, expected one of "
                         f"{[ALGO_PREFIX + a for a in BENCHMARL_ALGORITHMS]}")
    actor = meta.get("actor")
    if not isinstance(actor, dict):
        raise ValueError(f"{what}: config.json has actor={safe_repr(actor)}, expected an object (obs_dim, hidden, "
                         "activation, low, high)")
    dim, hidden = actor.get("obs_dim"), actor.get("hidden")
    if not (isinstance(dim, int) and dim > 0):
        raise ValueError(f"{what}: config.json has actor.obs_dim={safe_repr(dim)}, expected a positive integer")
    if not (isinstance(hidden, list) and all(isinstance(h, int) and h > 0 for h in hidden)):
        raise ValueError(f"{what}: config.json has actor.hidden={safe_repr(hidden)}, expected a list of positive "
                         "integers")
    if actor.get("activation") not in ACTIVATIONS:
        raise ValueError(f"{what}: config.json has actor.activation={safe_repr(actor.get('activation'))}, expected "
                         f"one of {ACTIVATIONS}")
    for key in ("low", "high"):
        v = actor.get(key)
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
            raise ValueError(f"{what}: config.json has actor.{key}={safe_repr(v)}, expected two numbers")
    if not all(lo < hi for lo, hi in zip(actor["low"], actor["high"])):
        raise ValueError(f"{what}: config.json has actor.low={actor['low']} not below actor.high={actor['high']}")


def build_mlp(actor: Mapping[str, Any]) -> Any:
    """The plain ``torch.nn.Sequential`` of an ``"actor"`` record (outputs loc and scale: 4)."""
    import torch

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[actor["activation"]]
    sizes = [int(actor["obs_dim"]), *map(int, actor["hidden"]), 4]
    layers: list[Any] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(torch.nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(act())
    return torch.nn.Sequential(*layers)


class TorchActorPolicy:
    """The deterministic action of a BenchMARL actor as a ``Policy``: observations in the training
    layout (any leading shape, last axis the features) → physical (v, ω). ``train_config`` and
    ``run_meta`` as ``SB3Policy``'s."""

    def __init__(self, mlp: Any, config: EnclosingConfig, actor: Mapping[str, Any],
                 meta: Mapping[str, Any] | None = None) -> None:
        from ..actions import ActionScaler

        self.mlp = mlp.eval()
        self.obs_dim = int(actor["obs_dim"])
        self.low = np.asarray(actor["low"], np.float64)
        self.high = np.asarray(actor["high"], np.float64)
        self.train_config = config
        self.run_meta = dict(meta or {})
        self._scaler = ActionScaler(config)

    @classmethod
    def load(cls, run_dir: str | Path) -> TorchActorPolicy:
        """Load ``actor.pt`` and ``config.json`` (checked first by ``check_model_dir``)."""
        import torch

        from .sb3 import _not_a_model, _weights_dir, check_model_dir

        meta = check_model_dir(run_dir, ACTOR_FILE)
        path = _weights_dir(Path(run_dir), meta) / ACTOR_FILE
        mlp = build_mlp(meta["actor"])
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
            mlp.load_state_dict(state)
        except Exception as err:  # noqa: BLE001 - corrupt file or other shapes: the directory is not a model
            raise ValueError(f"{_not_a_model(run_dir)}: {ACTOR_FILE} cannot be loaded ({type(err).__name__}: "
                             f"{err})") from None
        return cls(mlp, EnclosingConfig.from_dict(meta["env"]), meta["actor"], meta)

    def normalized_action(self, obs: np.ndarray) -> np.ndarray:
        """The network's deterministic action in [low, high] (BenchMARL's action space)."""
        import torch

        o = real_observation(obs, self.obs_dim, "observation (the model's training layout)")
        with torch.no_grad():
            loc = self.mlp(torch.as_tensor(np.asarray(o, np.float32)))[..., :2].double().numpy()
        return self.low + (self.high - self.low) * (np.tanh(loc) + 1.0) / 2.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        physical, _ = self._scaler.to_physical(self.normalized_action(obs))
        return physical
