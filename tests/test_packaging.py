"""Packaging: the wheel and sdist build and pass ``twine check``, the metadata lists the extras,
the CHANGELOG records the release; and the environment id's version guards the behaviour: a
change of the dynamics, observations or rewards beyond round-off fails
``test_env_id_version_pins_behaviour_within_round_off`` until the id's version is bumped, its
goldens recorded and the CHANGELOG says why (docs/architecture.md, "Versioning")."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from _goldens import compare, fingerprint_trajectories

import enclosing_env

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
EXTRAS = {"rl", "dev", "bench", "rllib", "torchrl", "benchmarl", "docs"}


def _goldens() -> dict:
    """The golden arrays of ENV_ID's version (tests/data/goldens_<version>.npz)."""
    version = re.fullmatch(r"enclosing/TargetEnclosing-(v\d+)", enclosing_env.ENV_ID)
    assert version, enclosing_env.ENV_ID
    path = DATA / f"goldens_{version.group(1)}.npz"
    assert path.exists(), f"a new env id needs its golden trajectories: python tests/_goldens.py {path}"
    with np.load(path) as f:
        return dict(f)


def test_env_id_version_pins_behaviour_within_round_off() -> None:
    """Layouts of every obs mode and two open-loop trajectories (ideal, realistic) equal the
    version's recording within round-off (tests/_goldens.py says why 1e-9). A change beyond it
    is a change of behaviour: bump ENV_ID's version (docs/architecture.md, "Versioning")."""
    _goldens_compare(_goldens(), fingerprint_trajectories())


def _goldens_compare(ref: dict, now: dict) -> None:
    try:
        compare(ref, now, "fingerprint/")
    except AssertionError as err:
        raise AssertionError(
            "dynamics, observations or rewards changed beyond round-off: bump ENV_ID's version "
            "(enclosing_env/env.py), record new goldens (python tests/_goldens.py tests/data/goldens_vN.npz) and "
            f"the change in CHANGELOG.md\n{err}") from None


@pytest.mark.parametrize("perturb, changed", [(1e-12, False), (1e-7, True)])
def test_the_fingerprint_forgives_round_off_not_a_change(perturb: float, changed: bool) -> None:
    """Every start moved by 1e-12 (a thousand times a last-bit difference) passes; by 1e-7 fails."""
    ref = _goldens()
    if changed:
        with pytest.raises(AssertionError, match="bump ENV_ID"):
            _goldens_compare(ref, fingerprint_trajectories(perturb))
    else:
        _goldens_compare(ref, fingerprint_trajectories(perturb))


def test_changelog_records_this_release_and_the_env_id() -> None:
    text = (ROOT / "CHANGELOG.md").read_text()
    assert f"## [{enclosing_env.__version__}]" in text
    assert enclosing_env.ENV_ID in text


def test_pyproject_version_and_extras() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["version"] == enclosing_env.__version__
    assert set(meta["optional-dependencies"]) == EXTRAS
    for extra in ("torchrl", "benchmarl"):  # torch itself is never pulled in by an extra
        assert not any(d.startswith("torch=") or d.startswith("torch>") or d == "torch"
                       for d in meta["optional-dependencies"][extra])


@pytest.mark.skipif(importlib.util.find_spec("build") is None or shutil.which("twine") is None,
                    reason="needs the dev extra's build and twine")
def test_wheel_and_sdist_build_and_pass_twine_check(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "CHANGELOG.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "enclosing_env", src / "enclosing_env", ignore=shutil.ignore_patterns("__pycache__"))
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--skip-dependency-check", "--outdir",
                    str(dist), str(src)], check=True, capture_output=True, timeout=300)
    files = sorted(dist.iterdir())
    assert {f.suffix for f in files} == {".whl", ".gz"}
    out = subprocess.run(["twine", "check", "--strict", *map(str, files)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    wheel = next(f for f in files if f.suffix == ".whl")
    with zipfile.ZipFile(wheel) as z:
        meta = z.read(f"enclosing_env-{enclosing_env.__version__}.dist-info/METADATA").decode()
        names = z.namelist()
    assert set(re.findall(r"^Provides-Extra: (\S+)$", meta, re.M)) == EXTRAS
    assert "enclosing_env/torchrl.py" in names and "enclosing_env/gym_vector.py" in names
    assert all(n.startswith(("enclosing_env/", "enclosing_env-")) for n in names)
