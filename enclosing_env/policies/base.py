"""The Policy protocol and the glue between array policies and the PettingZoo dict API."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from ..core.config import EnclosingConfig, safe_repr


@runtime_checkable
class Policy(Protocol):
    """Maps observations (..., obs_dim) — e.g. (B, n, obs_dim) or (obs_dim,) — to physical
    actions (..., 2) = (v, ω). Pure: the same observation gives the same action — except a
    controller with memory, which also has ``reset()`` (called when its episodes start; see
    ``policies.onboard``)."""

    def act(self, obs: np.ndarray) -> np.ndarray: ...


def real_observation(obs: object, dim: int, name: str = "observation") -> np.ndarray:
    """``obs`` as an array (..., dim) of real numbers (not converted), or a ``ValueError`` naming
    ``name`` and the value: strings, complex numbers, booleans and objects are not observations."""
    try:
        arr = np.asarray(obs)
    except Exception:  # noqa: BLE001 - ragged or unreadable input
        raise ValueError(f"{name} cannot be read as an array: {safe_repr(obs)}") from None
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} has dtype {arr.dtype} ({safe_repr(obs)}); expected real numbers")
    if arr.ndim < 1 or arr.shape[-1] != dim:
        raise ValueError(f"{name} has shape {arr.shape}, expected (..., {dim})")
    return arr


def check_config(config: object, name: str = "config") -> EnclosingConfig:
    """``config`` if it is an ``EnclosingConfig``; a ``ValueError`` naming it otherwise."""
    if not isinstance(config, EnclosingConfig):
        raise ValueError(f"{name}={safe_repr(config)} is invalid: must be an EnclosingConfig")
    return config


def obs_dict_to_array(observations: Mapping[str, np.ndarray], agents: Sequence[str]) -> np.ndarray:
    """Stack a PettingZoo observation dict into (n, obs_dim) in ``agents`` order."""
    return np.stack([np.asarray(observations[a]) for a in agents])


def as_action_dict(actions: np.ndarray, agents: Sequence[str]) -> dict[str, np.ndarray]:
    """Split (n, 2) actions into the PettingZoo dict ``{agent: (v, ω)}``."""
    actions = np.asarray(actions)
    if actions.shape != (len(agents), 2):
        raise ValueError(f"actions have shape {actions.shape}, expected {(len(agents), 2)}")
    return {a: actions[i] for i, a in enumerate(agents)}


def actions_to_array(actions: Mapping[str, np.ndarray], agents: Sequence[str]) -> np.ndarray:
    """The inverse of ``as_action_dict``: (n, 2) in ``agents`` order."""
    return np.stack([np.asarray(actions[a], dtype=np.float64) for a in agents])


def policy_action_dict(policy: Policy, observations: Mapping[str, np.ndarray],
                       agents: Sequence[str]) -> dict[str, np.ndarray]:
    """One call: PettingZoo observation dict in, action dict out."""
    return as_action_dict(policy.act(obs_dict_to_array(observations, agents)), agents)
