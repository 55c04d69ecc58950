"""Benchmark entries: a controller, optionally inside components, evaluated on a task.

An *entry* (docs/protocol.md, "Entries and components") is anything that acts from observations
— a registered controller, ``module:callable``, or a trained model (``training.entries``) — with
a *composition*: the onboard components around it, innermost first. Two components exist, and
they nest one way only, so the order they are named in does not matter:

=================  ===========================================================================
``safety_filter``  ``policies.onboard.SafetyFilter`` around the controller: keeps each
                   command's arc clear of robots, of Z0 and of D0's edge
``estimator``      ``policies.onboard.Estimator`` outermost: filters the readings the
                   controller (and the filter) sees and turns its action into the real command
=================  ===========================================================================

An entry has one *run* per training seed (one for a scripted law); a run's ``build(task)`` gives
the policy and the configuration to evaluate it in (the task's world with the observation groups
its controller and components read). Runs are plain picklable records: they travel to Ray and
pool workers and are rebuilt there.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..core.config import EnclosingConfig
from ..policies.registry import make_policy, with_required_extras
from .protocol import Task

#: The components, innermost first (the only order in which they nest).
COMPONENTS: tuple[str, ...] = ("safety_filter", "estimator")

Composition = tuple[tuple[str, Mapping[str, Any]], ...]


def parse_wrap(wrap: str | Sequence[str] | None, params: str | Mapping[str, Any] | None = None) -> Composition:
    """The composition ``--wrap`` names ("estimator,safety_filter", "safety_filter", "" or "none"
    for the bare controller), with each component's parameters from ``params`` (a dict, or its
    JSON: ``{"estimator": {"speedup": 1.0}}``); canonical order, innermost first."""
    if wrap is None:
        names: list[str] = []
    elif isinstance(wrap, str):
        names = [w.strip() for w in wrap.split(",") if w.strip() and w.strip() != "none"]
    else:
        names = [str(w) for w in wrap]
    bad = [w for w in names if w not in COMPONENTS]
    if bad:
        raise ValueError(f"--wrap {','.join(names)!r}: unknown component(s) {bad}; choose from {list(COMPONENTS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--wrap {','.join(names)!r} names a component twice")
    prm = _params(params)
    extra = sorted(set(prm) - set(names))
    if extra:
        raise ValueError(f"--wrap-params names {extra}, which --wrap does not use ({names or 'none'})")
    return tuple((c, dict(prm.get(c, {}))) for c in COMPONENTS if c in names)


def _params(params: str | Mapping[str, Any] | None) -> dict[str, dict[str, Any]]:
    if params is None or params == "":
        return {}
    if isinstance(params, str):
        try:
            params = json.loads(params)
        except json.JSONDecodeError as err:
            raise ValueError(f"--wrap-params {params!r} is not JSON ({err})") from None
    if not isinstance(params, Mapping) or not all(isinstance(v, Mapping) for v in params.values()):
        raise ValueError(f"--wrap-params {params!r} is invalid: must be an object component -> its parameters")
    return {str(k): dict(v) for k, v in params.items()}


def compose(policy: Any, config: EnclosingConfig, composition: Composition) -> tuple[Any, EnclosingConfig]:
    """``policy`` (reading ``config``'s observations) inside the components of ``composition``,
    and the configuration to evaluate the result in (the components add the observation groups
    they read). ``ValueError`` naming the component if its parameters are refused."""
    from ..policies.onboard import Estimator, SafetyFilter

    builders = {"safety_filter": SafetyFilter, "estimator": Estimator}
    ctrl, cfg = policy, config
    for name, prm in composition:
        try:
            ctrl = builders[name](ctrl, cfg, **prm)
        except TypeError as err:
            raise ValueError(f"component {name} with {dict(prm)!r} is invalid ({err})") from None
        cfg = ctrl.config
    return ctrl, cfg


def label(controller: str, composition: Composition) -> str:
    """An entry's name: the controller, then its components from the inside out
    (``hybrid_smooth+safety_filter+estimator``); non-default parameters are in the results file."""
    return "+".join([controller, *(name for name, _ in composition)])


def composition_record(composition: Composition) -> list[dict[str, Any]]:
    return [{"name": n, "params": dict(p)} for n, p in composition]


@dataclass(frozen=True)
class ScriptedRun:
    """A registered controller or ``module:callable`` (``spec``) inside ``composition``.
    ``policy_seed``: the generator seed of a controller that draws (``random``), fixed so that
    every run of an entry gives the same file. A scripted run has no training seed (``seed``)."""

    spec: str
    composition: Composition = ()
    policy_seed: int = 0
    seed = None  # the training seed of a learned run; a scripted law has none

    def build(self, task: Task) -> tuple[Any, EnclosingConfig]:
        """The policy for ``task`` and the configuration to evaluate it in."""
        return self._built(task.config())

    def _built(self, world: EnclosingConfig) -> tuple[Any, EnclosingConfig]:
        cfg = with_required_extras(world, self.spec)
        with warnings.catch_warnings():  # the paper's k1 is 0.17 % over its bound: docs/model.md says so
            warnings.simplefilter("ignore", UserWarning)
            pol = make_policy(self.spec, cfg, seed=self.policy_seed)
        return compose(pol, cfg, self.composition)
