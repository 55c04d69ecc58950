"""Every code block of the documentation runs as written (``check_page(path, cwd)``).

The rules a page follows (docs/cli.md, "Documentation"):

* ```` ```python ```` blocks run as a script;
* ```` ```bash ```` blocks run in bash, with ``enclosing-env`` and ``python`` being this checkout's
  (``python -m enclosing_env`` and this interpreter) and ``ENCLOSING_ENV_BUDGET=tiny`` set, so an
  expensive command does a token amount of its work; set-up commands that change the environment
  or never return (``pip``, ``mkdocs``: the site has its own test) are echoed, not run;
* anything that is not meant to run — an output sample, a diagram — is fenced as ```` ```text ````
  (or another data language: json, csv, toml, yaml); an untyped fence is an error, so that no block
  escapes the test by accident;
* no command writes into ``docs/``: the committed pages are regenerated only by
  ``python -m enclosing_env.publish``.

Each page runs in its own temporary directory (commands write under ``runs/`` there). README.md can
be added to ``PAGES`` as it is.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]

RUN_PYTHON = {"python", "py"}
RUN_SHELL = {"bash", "sh", "shell", "console"}
DATA = {"text", "json", "csv", "toml", "yaml", "yml", "ini", "output"}
#: Commands a block may show but the test does not run (echoed instead).
SKIPPED = ("pip", "mkdocs", "git")
#: A command that writes into docs/ (an output option or a redirection whose target is under docs/).
WRITES_DOCS = re.compile(r"(--out|--figure|--json|--still|>)[ =]*\S*\bdocs/")
TIMEOUT_S = 600

_FENCE = re.compile(r"^(?P<indent> {0,3})(?P<fence>`{3,}|~{3,})(?P<info>[^\n`]*)$")


@dataclass(frozen=True)
class Block:
    """One fenced code block of a Markdown page."""

    path: Path
    line: int  # of the opening fence, 1-based
    lang: str
    text: str

    def where(self) -> str:
        return f"{self.path.relative_to(ROOT) if self.path.is_relative_to(ROOT) else self.path}:{self.line}"


def code_blocks(path: Path) -> list[Block]:
    """The fenced code blocks of ``path``, in order (a fence closes with the same or a longer run of
    the same character; the language is the info string's first word)."""
    blocks, lines = [], path.read_text().splitlines()
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang, start = m["fence"], (m["info"].split() or [""])[0].lower(), i
        body = []
        i += 1
        while i < len(lines) and not (lines[i].strip().startswith(fence[0] * len(fence))
                                      and set(lines[i].strip()) == {fence[0]}):
            body.append(lines[i][len(m["indent"]):])
            i += 1
        if i == len(lines):
            raise AssertionError(f"{path}:{start + 1}: unclosed code fence")
        blocks.append(Block(path, start + 1, lang, "\n".join(body) + "\n"))
        i += 1
    return blocks


def _shell_prelude() -> str:
    skipped = "".join(f'{name}() {{ echo "(not run: {name} $*)"; }}\n' for name in SKIPPED)
    return (f"set -euo pipefail\n"
            # the test command itself (README's) is the suite this test is part of: not run again
            f'python() {{ if [ "${{1:-}} ${{2:-}}" = "-m pytest" ]; then echo "(not run: python $*)"; '
            f'else "{sys.executable}" "$@"; fi; }}\n'
            f'function enclosing-env {{ "{sys.executable}" -m enclosing_env "$@"; }}\n'
            f"{skipped}")


def run_block(block: Block, cwd: Path) -> subprocess.CompletedProcess | None:
    """Run ``block`` in ``cwd`` as the module docstring says; None for a data block. Raises an
    AssertionError naming the block when it cannot run or fails."""
    if block.lang in DATA:
        return None
    if block.lang in RUN_PYTHON:
        argv = [sys.executable, "-c", block.text]
    elif block.lang in RUN_SHELL:
        bad = [line for line in block.text.splitlines() if WRITES_DOCS.search(line)]
        assert not bad, f"{block.where()}: a command writes into docs/ (use runs/ or the publish command): {bad}"
        argv = ["bash", "-c", _shell_prelude() + block.text]
    else:
        raise AssertionError(f"{block.where()}: fence language {block.lang!r} is neither run nor data: use "
                             f"python or bash for code, text for output ({sorted(DATA)})")
    env = dict(os.environ, ENCLOSING_ENV_BUDGET="tiny", MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 0, (f"{block.where()} ({block.lang}) failed with status {proc.returncode}:\n"
                                  f"{block.text}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-3000:]}")
    return proc


def check_page(path: Path, cwd: Path) -> list[Block]:
    """Run every block of ``path`` in ``cwd`` (in order: a later block may use an earlier one's
    files); returns the blocks that ran."""
    ran = []
    for block in code_blocks(path):
        if run_block(block, cwd) is not None:
            ran.append(block)
    return ran


def _docs_state() -> dict[str, int]:
    return {str(p): p.stat().st_mtime_ns for p in (ROOT / "docs").rglob("*") if p.is_file()}


@pytest.mark.parametrize("path", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_block_of_the_docs_runs(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "baselines").symlink_to(ROOT / "baselines")  # snippets read the committed models
    before = _docs_state()
    check_page(path, tmp_path)
    assert not (tmp_path / "docs").exists(), f"{path.name}: a block wrote into docs/"
    assert _docs_state() == before, f"{path.name}: a block wrote into the checkout's docs/"


# ---------------------------------------------------------------------- the checker itself
def _page(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "page.md"
    path.write_text(text)
    return path


def test_blocks_are_extracted_with_their_language_and_line(tmp_path: Path) -> None:
    path = _page(tmp_path, "# t\n\n```python\nx = 1\n```\n\n````text\n```\ninner\n```\n````\n  ```bash\n  ls\n  ```\n")
    blocks = code_blocks(path)
    assert [(b.lang, b.line, b.text) for b in blocks] == [("python", 3, "x = 1\n"), ("text", 7, "```\ninner\n```\n"),
                                                          ("bash", 12, "ls\n")]


def test_a_failing_python_or_shell_block_fails_the_check(tmp_path: Path) -> None:
    for text in ("```python\nraise SystemExit(3)\n```\n", "```bash\nenclosing-env nosuchcommand\n```\n",
                 "```bash\npython -c 'import sys; sys.exit(1)'\n```\n"):
        with pytest.raises(AssertionError, match="failed with status"):
            check_page(_page(tmp_path, text), tmp_path)


def test_untyped_fences_and_commands_into_docs_are_refused(tmp_path: Path) -> None:
    with pytest.raises(AssertionError, match="fence language ''"):
        check_page(_page(tmp_path, "```\nenclosing-env paper\n```\n"), tmp_path)
    with pytest.raises(AssertionError, match="writes into docs/"):
        check_page(_page(tmp_path, "```bash\nenclosing-env study --out docs/study\n```\n"), tmp_path)


def test_shell_blocks_run_this_checkout_with_a_tiny_budget(tmp_path: Path) -> None:
    code = "import os, enclosing_env; print(os.environ['ENCLOSING_ENV_BUDGET'], enclosing_env.__file__)"
    page = _page(tmp_path, f'```bash\npip install nothing-at-all\npython -c "{code}"\n```\n')
    proc = run_block(code_blocks(page)[0], tmp_path)
    assert "(not run: pip install nothing-at-all)" in proc.stdout
    assert f"tiny {ROOT / 'enclosing_env' / '__init__.py'}" in proc.stdout
