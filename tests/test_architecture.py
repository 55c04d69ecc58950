"""Imports point down (docs/architecture.md): no module imports from a layer above its own —
lazy imports inside functions included."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "enclosing_env"

DOC = PKG.parent / "docs" / "architecture.md"


def _layers() -> dict[str, int]:
    """The layer of each top-level part of the package, from docs/architecture.md's table (the
    one place the order is written)."""
    table = DOC.read_text().split("<!-- layers -->")[1].split("<!-- /layers -->")[0]
    out: dict[str, int] = {}
    for line in table.strip().splitlines()[2:]:
        layer, parts = (c.strip() for c in line.strip("|").split("|"))
        for part in re.findall(r"`([^`]+)`", parts):
            out[part] = int(layer)
    return out


#: Layer of each top-level part of the package; a module may import its own layer and below.
LAYERS: dict[str, int] = _layers()


def _part(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "enclosing_env" else None


def _imports(path: Path) -> list[tuple[str, int]]:
    """(absolute module imported, line) for every import in the file."""
    rel = path.relative_to(PKG.parent).with_suffix("")
    package = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                if node.module is None:  # from . import x: x may be a module
                    out += [(f"{mod}.{a.name}", node.lineno) for a in node.names]
                    continue
            else:
                mod = node.module or ""
            out.append((mod, node.lineno))
    return out


def test_no_module_imports_from_a_layer_above_its_own() -> None:
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        if rel.parts == ("enclosing_env", "__init__"):
            continue  # the package's front door re-exports from every layer
        own = LAYERS[rel.parts[1]]
        for mod, line in _imports(path):
            part = _part(mod)
            if part is not None and part in LAYERS and LAYERS[part] > own:
                bad.append(f"{'/'.join(rel.parts)}.py:{line} imports {mod}")
    assert not bad, "imports pointing up:\n" + "\n".join(bad)


def test_the_layer_table_covers_the_package() -> None:
    parts = {p.relative_to(PKG).parts[0].removesuffix(".py") for p in PKG.rglob("*.py")} - {"__init__"}
    assert parts <= set(LAYERS), parts - set(LAYERS)
