"""Policy specs as strings, for the command line: ``make_policy("hybrid", config)``.

A spec is one of:

* a **registered name** (``available_policies()``); built in:

  - ``hybrid``          — the paper's hybrid law, ``policies.hybrid.HybridPolicy(config)``
  - ``hybrid_smooth``   — the paper's law with a boundary layer for Γ (``policies.hybrid_smooth``)
  - ``hybrid_safe``     — the paper's law with a speed barrier on the nearest robot; needs
    ``obs_extras`` ⊇ ("nearest",) (``policies.hybrid_safe``)
  - ``splay``           — SPL circular control with a ring splay term (``policies.splay``)
  - ``cyclic_pursuit``  — MBF/KS pursuit of the robot ahead; needs ("neighbours",)
  - ``moving_target``   — PD-like range/range-rate law for a moving target; needs ("rates",)
  - ``ceccarelli``      — Ceccarelli et al. (2008) log-gain steering law; needs ("neighbours",),
    uses ("nearest",) when present
  - ``ceccarelli_wide`` — the same with a visibility that covers the formation's chord (a
    documented variant, beside the original)
  - ``random``          — uniform in the action box [−v̄, v̄] × [−ω̄, ω̄], from its own seeded generator
  - ``zero``            — v = ω = 0 (the robots stay where they are)

* ``module:callable`` — ``module.callable(config)`` must return an object with ``act(obs)``
  (``callable`` may be dotted, e.g. ``mypkg.agents:Factory.build``); ``module`` is looked up on
  ``sys.path`` and in the current directory, as ``python -m`` would

Third-party policies join the names with ``register_policy(name, factory)``: ``factory(config)``
(or ``factory(config, seed=seed)`` when it takes a ``seed`` argument) returns the policy.
``required_extras(name)`` tells which ``obs_extras`` groups a registered policy needs.
A factory that raises ``TypeError`` (it cannot be called with the config: other arguments, or a
bad keyword bound into it) or ``ValueError`` (it refused the config) makes ``make_policy`` raise
a ``ValueError`` naming the policy, by either path.

Every policy returns physical (v, ω), shape (..., 2) for observations (..., obs_dim).
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core.config import EnclosingConfig
from ..core.observation import layout_for
from .base import Policy, check_config, real_observation

#: The policies registered when this module is imported (``available_policies()`` adds later ones).
BUILTIN_POLICIES = ("hybrid", "hybrid_smooth", "hybrid_safe", "splay", "cyclic_pursuit", "moving_target",
                    "ceccarelli", "ceccarelli_wide", "random", "zero")


class ZeroPolicy:
    """v = ω = 0 for every robot."""

    def __init__(self, config: EnclosingConfig) -> None:
        self.config = check_config(config)
        self._dim = layout_for(config).dim

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(real_observation(obs, self._dim).shape[:-1] + (2,))


class RandomPolicy:
    """Uniform in the physical action box; reproducible from ``seed`` (not pure: it draws)."""

    def __init__(self, config: EnclosingConfig, seed: int | None = None) -> None:
        self.config = check_config(config)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed={seed!r} is invalid: must be None or an integer >= 0")
        self._bound = np.array([config.v_max, config.omega_max])
        self._dim = layout_for(config).dim
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        shape = real_observation(obs, self._dim).shape[:-1]
        return self.rng.uniform(-self._bound, self._bound, size=shape + (2,))


def _import_here(name: str) -> object:
    """``importlib.import_module``, also finding modules in the current directory (the console
    script's sys.path does not have it, unlike ``python -m``)."""
    cwd = os.getcwd()
    if cwd in sys.path or "" in sys.path:
        return importlib.import_module(name)
    sys.path.insert(0, cwd)
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(cwd)


def _resolve(spec: str) -> Callable[..., object]:
    mod_name, _, attr = spec.partition(":")
    if not mod_name or not attr:
        raise ValueError(f"policy {spec!r} is not valid: use one of {available_policies()} or 'module:callable'")
    try:
        obj: object = _import_here(mod_name)
    except ImportError as err:
        raise ValueError(f"policy {spec!r}: cannot import module {mod_name!r} ({err})") from err
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"policy {spec!r}: {mod_name!r} has no attribute {attr!r}") from None
    if not callable(obj):
        raise ValueError(f"policy {spec!r}: {attr!r} is not callable")
    return obj  # type: ignore[return-value]


# ---------------------------------------------------------------------- the registry
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.\-]*$")


class _Lazy:
    """A factory named by "module:attr", imported on first use (keeps the registry import light)."""

    def __init__(self, target: str) -> None:
        self.target = target
        self._obj: Callable[..., object] | None = None

    def resolve(self) -> Callable[..., object]:
        if self._obj is None:
            mod_name, _, attr = self.target.partition(":")
            obj: Any = importlib.import_module(mod_name)
            for part in attr.split("."):
                obj = getattr(obj, part)
            self._obj = obj
        return self._obj

    def __call__(self, *args: Any, **kwargs: Any) -> object:
        return self.resolve()(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<lazy policy factory {self.target}>"


_REGISTRY: dict[str, Callable[..., object]] = {}


def register_policy(name: str, factory: Callable[..., object], *, replace: bool = False) -> None:
    """Make ``make_policy(name, config)`` return ``factory(config)``.

    ``name``: letters, digits, ``_ . -``, starting with a letter (no ``:``, which means
    ``module:callable``). ``factory(config, **kw)`` returns an object with ``act(obs)``; if it
    takes a ``seed`` argument, ``make_policy``'s seed is passed to it. A registered name is
    refused (``ValueError``) unless ``replace=True``.
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"policy name {name!r} is invalid: use letters, digits, '_', '.', '-', "
                         "starting with a letter (':' is reserved for 'module:callable')")
    if not callable(factory):
        raise ValueError(f"policy factory for {name!r} is invalid: {factory!r} is not callable")
    if not isinstance(replace, bool):
        raise ValueError(f"replace={replace!r} is invalid: must be a bool")
    if name in _REGISTRY and not replace:
        raise ValueError(f"policy {name!r} is already registered: pass replace=True to override it")
    _REGISTRY[name] = factory


def unregister_policy(name: str) -> None:
    """Remove a registered name (``ValueError`` if it is not registered)."""
    if name not in _REGISTRY:
        raise ValueError(f"policy {name!r} is not registered: registered are {available_policies()}")
    del _REGISTRY[name]


def available_policies() -> tuple[str, ...]:
    """The registered policy names, in registration order."""
    return tuple(_REGISTRY)


def _factory_object(factory: Callable[..., object]) -> Any:
    return factory.resolve() if isinstance(factory, _Lazy) else factory


def required_extras(name: str) -> tuple[str, ...]:
    """The ``obs_extras`` groups that the registered policy ``name`` needs (its factory's
    ``required_extras`` attribute; () when it declares none)."""
    if name not in _REGISTRY:
        raise ValueError(f"policy {name!r} is not registered: registered are {available_policies()}")
    return tuple(getattr(_factory_object(_REGISTRY[name]), "required_extras", ()))


def with_required_extras(config: EnclosingConfig, spec: str) -> EnclosingConfig:
    """``config`` with the ``obs_extras`` groups the registered policy ``spec`` needs added (the
    measurements it reads: e.g. the rates for ``moving_target``); unchanged for other specs."""
    if spec not in _REGISTRY:
        return config
    need = [g for g in required_extras(spec) if g not in config.obs_extras]
    return config.replace(obs_extras=config.obs_extras + tuple(need)) if need else config


def _takes_seed(factory: Callable[..., object]) -> bool:
    try:
        params = inspect.signature(_factory_object(factory)).parameters
    except (TypeError, ValueError):
        return False
    return "seed" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def _checked(spec: str, policy: object) -> Policy:
    if not callable(getattr(policy, "act", None)):
        raise ValueError(f"policy {spec!r} returned {type(policy).__name__}, which has no act(obs) method")
    return policy  # type: ignore[return-value]


def _hybrid(config: EnclosingConfig) -> Policy:
    """The paper's law (warns about the paper's own k1, as ``HybridPolicy`` does)."""
    try:
        from .hybrid import HybridPolicy  # lazy: the policy module is heavier than the registry
    except ImportError as err:
        raise ValueError(f"policy 'hybrid' is not available: {err}") from err
    return HybridPolicy(config)


for _name, _factory in (
    ("hybrid", _hybrid),
    ("hybrid_smooth", _Lazy("enclosing_env.policies.hybrid_smooth:HybridSmoothPolicy")),
    ("hybrid_safe", _Lazy("enclosing_env.policies.hybrid_safe:HybridSafePolicy")),
    ("splay", _Lazy("enclosing_env.policies.splay:SplayPolicy")),
    ("cyclic_pursuit", _Lazy("enclosing_env.policies.cyclic_pursuit:CyclicPursuitPolicy")),
    ("moving_target", _Lazy("enclosing_env.policies.moving_target:MovingTargetPolicy")),
    ("ceccarelli", _Lazy("enclosing_env.policies.ceccarelli:CeccarelliPolicy")),
    ("ceccarelli_wide", _Lazy("enclosing_env.policies.ceccarelli:CeccarelliWidePolicy")),
    ("random", RandomPolicy),
    ("zero", ZeroPolicy),
):
    register_policy(_name, _factory)
del _name, _factory


def make_policy(spec: str, config: EnclosingConfig, *, seed: int | None = None) -> Policy:
    """Build the policy named by ``spec`` for ``config`` (see the module docstring).

    Registered names are resolved first, then ``module:callable``. ``seed`` is passed to
    registered factories that take one (``random``); the other built-in policies are deterministic.
    Raises ``ValueError`` naming ``spec`` with the reason when the spec cannot be resolved or its
    factory fails with a ``TypeError`` or ``ValueError`` (both paths alike).
    """
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"policy={spec!r} is invalid: use one of {available_policies()} or 'module:callable'")
    check_config(config)
    if spec in _REGISTRY:
        factory = _REGISTRY[spec]
        return _built(spec, lambda: factory(config, seed=seed) if _takes_seed(factory) else factory(config))
    if ":" not in spec:
        raise ValueError(f"policy {spec!r} is unknown: use one of {available_policies()} or 'module:callable'")
    factory = _resolve(spec)
    return _built(spec, lambda: factory(config))


def _built(spec: str, call: Callable[[], object]) -> Policy:
    """The policy ``call()`` builds, whichever path found its factory. A ``TypeError`` there means
    the factory cannot be called with the config — it takes other arguments, or was given a bad
    keyword (``functools.partial(Cls, bogus=1)``) — and a ``ValueError`` that it refused the
    config or a parameter: the user's error either way, a ``ValueError`` naming the policy."""
    try:
        policy = call()
    except TypeError as err:
        raise ValueError(f"policy {spec!r} is not a policy factory of this config: calling it with the config "
                         f"failed (TypeError: {err})") from err
    except ValueError as err:
        raise ValueError(f"policy {spec!r}: {err}") from err
    return _checked(spec, policy)
