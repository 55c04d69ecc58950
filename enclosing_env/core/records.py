"""Frozen records built in the step's hot path without a dataclass ``__init__``.

A frozen dataclass's generated ``__init__`` sets each field through ``object.__setattr__`` (about
0.3 µs a field here); a step builds some 60 fields of records (measurements, metrics, the trace,
the result). ``fast_record`` gives such a class ``cls.of(*values)``: the same object — the same
``__dict__``, so equality, ``repr``, ``replace`` and pickling are unchanged — built in one
assignment. It is only for records without ``__post_init__`` checks, with every field given.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")

_set = object.__setattr__


def fast_record(cls: type[T]) -> type[T]:
    names = tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} validates in __post_init__: build it with its __init__")
    # A dict display written out per class: twice as fast as dict(zip(names, values)).
    items = ", ".join(f"{name!r}: values[{i}]" for i, name in enumerate(names))
    source = (f"def of(*values):\n"
              f"    if len(values) != {len(names)}:\n"
              f"        raise TypeError(f'{cls.__name__}.of takes {len(names)} values ({', '.join(names)}), "
              f"got {{len(values)}}')\n"
              f"    obj = new(cls)\n"
              f"    _set(obj, '__dict__', {{{items}}})\n"
              f"    return obj\n")
    scope: dict[str, Any] = {"new": object.__new__, "cls": cls, "_set": _set}
    exec(source, scope)  # noqa: S102 - the source is built above from the dataclass's field names
    cls.of = staticmethod(scope["of"])  # type: ignore[attr-defined]
    return cls
