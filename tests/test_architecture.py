"""Imports point down (docs/architecture.md): no module imports from a layer above its own —
lazy imports inside functions included."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "enclosing_env"

#: Layer of each top-level part of the package; a module may import its own layer and below.
LAYERS: dict[str, int] = {
    "core": 0,
    "stats": 1, "policies": 1, "evaluation": 1, "render": 1, "reference": 1,
    "reporting": 2, "robustness": 2, "leaderboard": 2, "experiments": 2,
    "env": 3, "vector": 3, "rllib": 3, "actions": 3, "torchrl": 3, "gym_vector": 3, "benchmarl": 3,
    "training": 4,
    "commands": 5, "cli": 5, "__main__": 5,
}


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
