"""Validation helpers shared by the configuration and the world models.

Every check raises ``ValueError`` naming the field, its value and what is allowed. Kept apart
from ``config`` so that the world-model dataclasses (``core.models``), which ``config`` imports,
can use them without an import cycle.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

#: Largest size accepted for scales and coordinates (see ``config.MAX_MAGNITUDE``).
MAX_MAGNITUDE = 1e12


def safe_repr(value: Any, limit: int = 80) -> str:
    """``repr`` for error messages: shortened, and never raising (a user object's ``__repr__`` may)."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001
        text = f"<{type(value).__name__} object>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def check_real(name: str, value: Any) -> None:
    """A finite real number (bools, strings, complex numbers refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={safe_repr(value)} is invalid: must be a real number")
    if not math.isfinite(float(value)):
        raise ValueError(f"{name}={value!r} is invalid: must be finite")


def check_int(name: str, value: Any, low: int) -> None:
    """An integer >= ``low`` (bools refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name}={safe_repr(value)} is invalid: must be an integer >= {low}")


def int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: the text as an integer >= ``low``, else ``argparse.ArgumentTypeError`` (which
    argparse prints after the option's name). Shared by ``enclosing-env``'s commands and the BenchMARL
    script, so that both word a bad count alike."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid integer: {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {value}")
        return value
    parse.__name__ = f"integer >= {low}"
    return parse


def check_bool(name: str, value: Any) -> None:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}={safe_repr(value)} is invalid: must be true or false")


def real_in(name: str, value: Any, low: float = 0.0, high: float = MAX_MAGNITUDE, *,
            low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float, checked to lie in [low, high] (open ends where asked)."""
    check_real(name, value)
    v = float(value)
    if (v <= low if low_open else v < low) or (v >= high if high_open else v > high):
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        raise ValueError(f"{name}={value!r} is invalid: must be in {lo}{low:g}, {high:g}{hi}")
    return v


def real_range(name: str, value: Any, low: float = 0.0, high: float = MAX_MAGNITUDE, *,
               low_open: bool = False) -> tuple[float, float]:
    """A (lo, hi) pair with low <= lo <= hi <= high (lo > low when ``low_open``)."""
    if isinstance(value, (str, bytes, Mapping, set, frozenset)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{name}={safe_repr(value)} is invalid: must be a pair (low, high)")
    lo = real_in(f"{name}[0]", value[0], low, high, low_open=low_open)
    hi = real_in(f"{name}[1]", value[1], low, high, low_open=low_open)
    if lo > hi:
        raise ValueError(f"{name}={safe_repr(value)} is invalid: low {lo:g} > high {hi:g}")
    return lo, hi


def choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name}={safe_repr(value)} is invalid: must be one of {allowed}")
    return value


def build(cls: type, kwargs: Mapping[str, Any], prefix: str = "") -> Any:
    """``cls(**kwargs)`` refusing unknown keys with a message that lists the allowed ones."""
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(str(k) for k in kwargs if k not in names)
    if unknown:
        raise ValueError(
            f"unknown configuration key(s) {', '.join(prefix + u for u in unknown)}: "
            f"allowed keys are {sorted(names)}"
        )
    return cls(**dict(kwargs))


def coerce(name: str, value: Any, cls: type) -> Any:
    """A nested model field: an instance of ``cls``, or a dict of its fields (validated)."""
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        return build(cls, value, prefix=f"{name}.")
    raise ValueError(f"{name}={safe_repr(value)} is invalid: must be a {cls.__name__} or a dict of its fields")


def model_dict(obj: Any) -> dict[str, Any]:
    """A frozen model dataclass as a JSON-friendly dict (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        v = getattr(obj, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out
