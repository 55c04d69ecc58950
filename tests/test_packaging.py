"""Packaging: the wheel and sdist build and pass ``twine check``, the metadata lists the extras,
the CHANGELOG records the release; and the environment id's version guards the dynamics and
observations (a change to either fails ``test_env_id_version_pins_dynamics_and_observations``
until the id's version is bumped and the CHANGELOG says why)."""

from __future__ import annotations

import hashlib
import importlib.util
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import enclosing_env
from enclosing_env.core.config import OBS_MODES, EnclosingConfig
from enclosing_env.core.observation import layout_for
from enclosing_env.core.sim import BatchSim

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
ROOT = Path(__file__).resolve().parents[1]
EXTRAS = {"rl", "dev", "bench", "rllib", "torchrl", "benchmarl"}


def _fingerprint() -> str:
    """Observation layouts of every obs mode and two short trajectories (ideal and realistic)."""
    h = hashlib.sha256()
    for mode in OBS_MODES:
        lay = layout_for(EnclosingConfig(obs_mode=mode))
        h.update(repr((mode, lay.dim, lay.low, lay.high)).encode())
    for cfg, steps in ((EnclosingConfig(), 100), (EnclosingConfig.preset("realistic"), 100)):
        sim = BatchSim(cfg, 4)
        obs = sim.reset(seed=11)
        rng = np.random.default_rng(0)
        bound = np.array([cfg.v_max, cfg.omega_max])
        for _ in range(steps):
            res = sim.step(rng.uniform(-1, 1, (4, cfg.n_agents, 2)) * bound)
            obs = res.obs
            for arr in (sim.state, obs, res.reward):
                h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


#: The fingerprint of each environment-id version. A change of the dynamics or observations
#: changes the fingerprint: bump ENV_ID's version (env.py), add the new id and fingerprint here,
#: and record the change under the release in CHANGELOG.md.
FINGERPRINTS = {
    "enclosing/TargetEnclosing-v0": "fe1fb36b9e17edd9485abec5c70bb3d13746981cf569466cd8c5418e52200cb8",
    # v1: the compiled core (libm's atan2 and float64 sin/cos of the float32 readings: last bits)
    "enclosing/TargetEnclosing-v1": "59c7e787034f733cbc7114c7869aa4b178233f990d3234d19ff79d1d957a3a21",
}


def test_env_id_version_pins_dynamics_and_observations() -> None:
    assert re.fullmatch(r"enclosing/TargetEnclosing-v\d+", enclosing_env.ENV_ID)
    assert enclosing_env.ENV_ID in FINGERPRINTS, "a new env id needs its fingerprint recorded here"
    assert _fingerprint() == FINGERPRINTS[enclosing_env.ENV_ID], (
        "dynamics or observations changed: bump ENV_ID's version (enclosing_env/env.py), record the new "
        "fingerprint in tests/test_packaging.py and the change in CHANGELOG.md")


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
