"""The docs site (mkdocs.yml: MkDocs, Material, mkdocstrings over docs/) builds with --strict: a
broken link, a missing page or an API page whose module does not import fails the suite."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 300

pytest.importorskip("mkdocs")
pytest.importorskip("mkdocstrings_handlers.python")
pytest.importorskip("material")


def _build(config: Path, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config),
                           "--site-dir", str(site)], cwd=site.parent, capture_output=True, text=True,
                          timeout=TIMEOUT_S, env={**_env(), "NO_MKDOCS_2_WARNING": "1"})


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def test_the_site_builds_strictly_with_every_api_page(tmp_path: Path) -> None:
    proc = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for page, name in (("env", "parallel_env"), ("config", "EnclosingConfig"), ("models", "TargetMotion"),
                       ("policies", "HybridPolicy")):
        html = (tmp_path / "site" / "api" / page / "index.html").read_text()
        assert 'id="enclosing_env.' in html and name in html, page  # rendered from the docstrings
    assert not (ROOT / "site").exists()


def _copy(tmp_path: Path, edit: str) -> Path:
    """The site's config and pages under tmp_path, with ``edit`` appended to docs/cli.md."""
    docs = tmp_path / "docs"
    shutil.copytree(ROOT / "docs", docs)
    (docs / "cli.md").write_text((docs / "cli.md").read_text() + edit)
    config = (ROOT / "mkdocs.yml").read_text().replace("paths: [.]", f"paths: [{ROOT}]")
    (tmp_path / "mkdocs.yml").write_text(config)
    return tmp_path / "mkdocs.yml"


@pytest.mark.parametrize("edit", ["\nSee [a page](no_such_page.md).\n",
                                  "\nSee [a heading](model.md#no_such_heading).\n"],
                         ids=["missing page", "missing heading"])
def test_a_broken_link_fails_the_build(tmp_path: Path, edit: str) -> None:
    proc = _build(_copy(tmp_path, edit), tmp_path / "site")
    assert proc.returncode != 0 and "no_such" in proc.stdout + proc.stderr
