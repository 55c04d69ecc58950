"""The command line's one vocabulary: configuration flags derived from ``EnclosingConfig``'s
fields, and the options every command spells the same way.

``add_config_options(parser, ...)`` adds, for every field of ``EnclosingConfig``:

* a scalar field (int, float, str, optionally None) → a typed flag, ``n_agents`` → ``--n-agents``;
* a pair of numbers (``target``, ``action_scale``) → two values, ``--target X Y``;
* a nested dataclass (``reward_weights``, …) or any other structured field → a JSON value; a JSON
  object changes only the keys it names (``--reward-weights '{"exit": 10}'``);

plus ``--preset NAME``, ``--config FILE.json`` and ``--set KEY=VALUE`` (repeatable; dotted keys
reach into nested fields, ``--set reward_weights.exit=10``; the value is read as JSON when it
parses, else as a string). ``config_from_options(args, ...)`` builds the configuration, layered:

    EnclosingConfig's defaults < the command's defaults < the preset's fields < --config FILE
    < the field flags < --set

All values are validated by ``EnclosingConfig`` itself (``from_kwargs`` / ``replace``), so a bad
value is refused with the config's own message. New config fields get their flags automatically.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import math
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..core.config import PRESETS, EnclosingConfig
from ..core.validation import int_at_least

#: Sentinel: the flag was not given (argparse.SUPPRESS keeps it out of the namespace).
_UNSET = argparse.SUPPRESS


def flag(name: str) -> str:
    """The command-line flag of a config field: ``n_agents`` → ``--n-agents``."""
    return "--" + name.replace("_", "-")


def _optional(tp: Any) -> tuple[Any, bool]:
    """(inner type, whether None is allowed) of ``X | None``."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return (args[0] if len(args) == 1 else Any), len(args) < len(typing.get_args(tp))
    return tp, False


def _number(kind: type) -> Any:
    def parse(text: str) -> Any:
        if text.lower() == "none":
            return None
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid {kind.__name__} value: {text!r}") from None
    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def _json_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError(f"not valid JSON: {text!r}") from None


def _set_item(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value  # a bare word: a string
    return key.strip(), parsed


def _describe(value: Any) -> str:
    if dataclasses.is_dataclass(value):
        return json.dumps(dataclasses.asdict(value))
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value) if all(not isinstance(v, tuple) for v in value) else "(array)"
    return str(value)


def config_fields() -> dict[str, Any]:
    """Field name → resolved type hint, in declaration order."""
    hints = typing.get_type_hints(EnclosingConfig)
    return {f.name: hints[f.name] for f in dataclasses.fields(EnclosingConfig)}


def field_docs() -> dict[str, str]:
    """Field name → its one-paragraph description in ``EnclosingConfig``'s "Attributes:" section
    (``a, b: text`` documents both)."""
    doc = inspect.getdoc(EnclosingConfig) or ""
    body = doc.split("Attributes:", 1)[1] if "Attributes:" in doc else ""
    out: dict[str, str] = {}
    current: list[str] = []
    for line in body.splitlines():
        if line and not line.startswith(" "):  # the end of the indented section
            break
        text = line.strip()
        head, sep, rest = text.partition(": ")
        names = [n.strip() for n in head.split(",")]
        if sep and line.startswith("    ") and not line.startswith("     ") and all(n.isidentifier() for n in names):
            current = [rest]
            for n in names:
                out[n] = current  # type: ignore[assignment]  (joined below)
        elif text and current:
            current.append(text)
    return {k: " ".join(v).replace("%", "%%") for k, v in out.items()}  # argparse formats help with %


def _is_nested(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def add_config_options(parser: argparse.ArgumentParser, *, defaults: Mapping[str, Any] | None = None,
                       preset: str | None = "default", skip: Sequence[str] = (),
                       base_label: str | None = None, title: str = "configuration") -> None:
    """Add the configuration flags (see the module docstring) to ``parser``.

    ``defaults``: this command's own field defaults (shown in ``--help``); ``preset``: the preset
    used when ``--preset`` is not given, or None for a command whose configuration comes from
    elsewhere (then there is no ``--preset``/``--config``, only the field flags and ``--set``);
    ``skip``: fields this command sets itself (no flag); ``base_label``: what the defaults are
    when they are only known at run time (e.g. "the model's training configuration").
    """
    shown = EnclosingConfig.from_kwargs(**(defaults or {})) if preset is None else _base(preset, defaults or {})
    g = parser.add_argument_group(title, "fields of the environment configuration (docs/cli.md); "
                                         "later sources win: preset, --config, field flags, --set")
    if preset is not None:
        g.add_argument("--preset", default=preset, choices=sorted(PRESETS),
                       help="named configuration to start from")
        g.add_argument("--config", default=None, metavar="FILE.json",
                       help="JSON file of configuration fields (e.g. a run's config.json)")
    g.add_argument("--set", dest="set_items", action="append", type=_set_item, default=_UNSET, metavar="KEY=VALUE",
                   help="set one field; dotted keys for nested fields (reward_weights.exit=10); repeatable; "
                        "VALUE is read as JSON, else as a string (default: none)")
    docs = field_docs()
    for name, tp in config_fields().items():
        if name in skip:
            continue
        inner, nullable = _optional(tp)
        default = getattr(shown, name)
        help_ = f"{docs.get(name, name)} (default: {base_label or _describe(default)})"
        if inner in (int, float) or (inner is str and not nullable):
            g.add_argument(flag(name), dest=f"cfg_{name}", default=_UNSET, type=_number(inner) if inner is not str
                           else str, metavar=name.upper() if inner is not str else "NAME", help=help_)
        elif typing.get_origin(inner) is tuple and typing.get_args(inner) in ((float, float), (int, int)):
            g.add_argument(flag(name), dest=f"cfg_{name}", default=_UNSET, type=float, nargs=2,
                           metavar=("A", "B"), help=help_ + ("; or --set " + name + "=null" if nullable else ""))
        else:
            what = "; a JSON object: only the keys given change" if _is_nested(inner) else "; JSON"
            g.add_argument(flag(name), dest=f"cfg_{name}", default=_UNSET, type=_json_value, metavar="JSON",
                           help=help_.replace(" (default:", what + " (default:", 1))


def _base(preset: str, defaults: Mapping[str, Any]) -> EnclosingConfig:
    """The preset over the command's defaults: a field the preset sets keeps the preset's value."""
    if preset not in PRESETS:
        raise ValueError(f"--preset {preset!r} does not exist: choose one of {sorted(PRESETS)}")
    mine = {k: v for k, v in defaults.items() if k not in PRESETS[preset]}
    return EnclosingConfig.preset(preset, **mine)


def _merge_nested(current: Any, value: Any) -> Any:
    """A JSON object for a nested dataclass field changes only the keys it names."""
    if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
        return {**dataclasses.asdict(current), **value}
    return value


def _apply(config: EnclosingConfig, changes: Mapping[str, Any]) -> EnclosingConfig:
    merged = {k: _merge_nested(getattr(config, k, None), v) for k, v in changes.items()}
    return config.replace(**merged) if merged else config


def _read_config_file(path: str) -> dict[str, Any]:
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as err:
        raise ValueError(f"--config {path!r} cannot be read: {err.strerror or err}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"--config {path!r} is not valid JSON: {err}") from None
    if isinstance(data, Mapping) and isinstance(data.get("env"), Mapping):
        data = data["env"]  # a training run's config.json: its environment
    if not isinstance(data, Mapping):
        raise ValueError(f"--config {path!r} must hold a JSON object of configuration fields")
    return dict(data)


def _dotted(items: Sequence[tuple[str, Any]], config: EnclosingConfig) -> dict[str, Any]:
    """--set items as field changes: ``a.b=v`` becomes a change of field ``a``'s key ``b``."""
    changes: dict[str, Any] = {}
    for key, value in items:
        head, _, rest = key.partition(".")
        if head not in config_fields():
            raise ValueError(f"--set {key}: unknown configuration field {head!r}; fields are {sorted(config_fields())}")
        if not rest:
            changes[head] = value
            continue
        if "." in rest or not dataclasses.is_dataclass(getattr(config, head)):
            raise ValueError(f"--set {key}: field {head!r} has no key {rest!r}")
        nested = changes.get(head)
        nested = dict(nested) if isinstance(nested, Mapping) else {}
        nested[rest] = value
        changes[head] = nested
    return changes


def config_from_options(args: argparse.Namespace, *, defaults: Mapping[str, Any] | None = None,
                        base: EnclosingConfig | None = None) -> EnclosingConfig:
    """The configuration of parsed options (``add_config_options``), validated by the config.

    ``base``: the configuration to start from when the command has no ``--preset`` (e.g. a
    trained model's); otherwise the preset over ``defaults``. Raises ``ValueError``.
    """
    if base is None:
        base = _base(getattr(args, "preset", "default"), defaults or {})
        path = getattr(args, "config", None)
        if path:
            base = _apply(base, _read_config_file(path))
    given = {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg_")}
    config = _apply(base, {k: (tuple(v) if isinstance(v, list) and k in ("target", "action_scale") else v)
                           for k, v in given.items()})
    return _apply(config, _dotted(getattr(args, "set_items", None) or [], config))


# ---------------------------------------------------------------------- common options
def add_quiet(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def add_out(parser: argparse.ArgumentParser, default: str, what: str = "output directory") -> None:
    parser.add_argument("--out", default=default, help=what)


def add_near_distance(parser: argparse.ArgumentParser, default: float = 0.1) -> None:
    parser.add_argument("--near-distance", type=nonneg_float, default=default,
                        help="pairs of robots closer than this (m) count as a near collision")


#: argparse types: an integer >= 1, an integer >= 0.
positive_int = int_at_least(1)
nonneg_int = int_at_least(0)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number: {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def nonneg_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number: {text!r}") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def json_object(text: str) -> dict[str, Any]:
    """argparse type: a JSON object."""
    value = _json_value(text)
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def check_ray_address(address: str) -> None:
    """``experiments.bench.check_reachable``: an address nothing answers at fails in seconds."""
    from ..experiments.bench import check_reachable

    check_reachable(address)


def check_model_dir(path: str, name: str = "--model") -> None:
    """Refuse a directory that cannot be a trained model before torch and SB3 are imported
    (``training.sb3.check_model_dir``), naming the option."""
    from ..training.sb3 import check_model_dir as check

    try:
        check(path)
    except ValueError as err:
        raise ValueError(f"{name} {err}") from None
