"""Golden trajectories of the current environment version (``enclosing_env.ENV_ID``), stored in
tests/data/goldens_<version>.npz and compared within stated tolerances (``compare``) by
tests/test_packaging.py (the fingerprint: open-loop random actions, ideal and realistic worlds)
and tests/test_world_metrics.py (closed loops under the paper's law).

Regenerate only when behaviour is *meant* to change, together with a bump of ENV_ID's version
(docs/architecture.md, "Versioning"):

    python tests/_goldens.py tests/data/goldens_v2.npz

Tolerances (``TOLERANCES``), measured by perturbing every start by 1e-12 m (rad), far more than
the ~1e-15 of a last-bit difference (libm's atan2, an operation order):

* open loop (random actions): the recorded states and rewards move by ≤ 5e-12, so 1e-9 is
  round-off with a margin of 200 over that perturbation, and 1000 times below the 1e-6 of the
  smallest change of a formula the test is meant to catch;
* closed loop (the law feeds back on the observations): ≤ 1e-7 after 300–6000 steps (the loop
  amplifies a start error by up to 1e5), so 1e-6 m (rad); formation-holds and saturation
  counts are compared exactly (a flip needs an error within round-off of a tolerance at a
  recorded instant, and none flipped under the perturbation);
* observations are float32: within rtol = atol = 1e-5 (≈ 10 float32 ulps at the distances of
  the task), layouts (bounds of every field) exactly.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

#: The closed-loop cases: (name, config fields, B, steps, with observations).
CLOSED_LOOP = (
    ("paper", dict(preset="paper"), 1, 6000, True),
    ("square_relay", dict(n_agents=7, init="square", dt=0.05, sensing_radius=12.0), 16, 400, True),
    ("rl_nn", dict(n_agents=5, obs_mode="rl_nn", dt=0.1), 32, 300, True),
)
SAMPLES = 10  # recorded instants per trajectory (evenly spaced, the last one included)
KEPT = 8      # environments whose states and observations are recorded (the file stays small)


def _config(fields: dict):
    from enclosing_env.core.config import EnclosingConfig

    fields = dict(fields)
    preset = fields.pop("preset", None)
    return EnclosingConfig.preset(preset, **fields) if preset else EnclosingConfig(**fields)


def _sampled(steps: int) -> set[int]:
    return {round(steps * (j + 1) / SAMPLES) for j in range(SAMPLES)}


def fingerprint_trajectories(perturb: float = 0.0) -> dict[str, np.ndarray]:
    """Observation layouts of every obs mode and two open-loop trajectories (4 environments,
    100 steps of uniform random actions): the ideal world and the "realistic" preset."""
    from enclosing_env.core.config import OBS_MODES, EnclosingConfig
    from enclosing_env.core.observation import layout_for
    from enclosing_env.core.sim import BatchSim

    out: dict[str, np.ndarray] = {}
    for mode in OBS_MODES:
        lay = layout_for(EnclosingConfig(obs_mode=mode))
        out[f"layout/{mode}"] = np.array([lay.low, lay.high])
    for name, cfg in (("ideal", EnclosingConfig()), ("realistic", EnclosingConfig.preset("realistic"))):
        sim = BatchSim(cfg, 4)
        sim.reset(seed=11)
        if perturb:
            sim.reset(seed=11, initial_state=sim.state + perturb)
        rng = np.random.default_rng(0)
        bound = np.array([cfg.v_max, cfg.omega_max])
        rec: dict[str, list] = {"state": [], "obs": [], "reward": []}
        for t in range(1, 101):
            res = sim.step(rng.uniform(-1, 1, (4, cfg.n_agents, 2)) * bound)
            if t in _sampled(100):
                rec["state"].append(sim.state.copy())
                rec["obs"].append(res.obs.copy())
                rec["reward"].append(res.reward.copy())
        for key, rows in rec.items():
            out[f"{name}/{key}"] = np.stack(rows)
    return out


def closed_loop_trajectories(perturb: float = 0.0) -> dict[str, np.ndarray]:
    """The closed loops of ``CLOSED_LOOP`` under the paper's law (reset with seed 3): states and
    observations of the first ``KEPT`` environments at ``SAMPLES`` instants, formation-holds
    (both tolerances) at every step, and each robot's count of saturated steps."""
    from enclosing_env.core.sim import BatchSim
    from enclosing_env.policies.hybrid import HybridPolicy

    out: dict[str, np.ndarray] = {}
    for name, fields, B, steps, with_obs in CLOSED_LOOP:
        cfg = _config(fields)
        sim = BatchSim(cfg, B)
        obs = sim.reset(seed=3)
        if perturb:
            obs = sim.reset(seed=3, initial_state=sim.state + perturb)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pol = HybridPolicy(cfg)
        states, observed, holds, fine = [], [], [], []
        for t in range(1, steps + 1):
            res = sim.step(pol.act(obs))
            obs = res.obs
            holds.append(res.team.holds.copy())
            fine.append(res.team.holds_fine.copy())
            if t in _sampled(steps):
                states.append(sim.state[:KEPT].copy())
                observed.append(obs[:KEPT].copy())
        out[f"{name}/state"] = np.stack(states)
        if with_obs:
            out[f"{name}/obs"] = np.stack(observed)
        out[f"{name}/holds"] = np.stack(holds)
        out[f"{name}/holds_fine"] = np.stack(fine)
        out[f"{name}/clip_count"] = sim.clip_count.copy()
    return out


TOLERANCES = {"fingerprint": 1e-9, "closed_loop": 1e-6, "obs": 1e-5}


def compare(ref: dict, now: dict, prefix: str) -> None:
    """Assert that every array of ``ref`` under ``prefix`` equals ``now``'s within its tolerance
    (``TOLERANCES``: floats by the prefix's, float32 observations by "obs", the rest exactly)."""
    keys = [k for k in ref if k.startswith(prefix)]
    assert keys, f"no golden arrays under {prefix!r}"
    atol = TOLERANCES[prefix.rstrip("/")]
    for key in keys:
        a, b = np.asarray(ref[key]), np.asarray(now[key[len(prefix):]])
        assert a.shape == b.shape and a.dtype == b.dtype, f"{key}: {b.dtype}{b.shape}, recorded {a.dtype}{a.shape}"
        if key.split("/")[-2] == "layout" or a.dtype.kind != "f":
            np.testing.assert_array_equal(b, a, err_msg=key)
        elif a.dtype == np.float32:
            tol = TOLERANCES["obs"]
            np.testing.assert_allclose(b, a, rtol=tol, atol=tol, err_msg=key)
        else:
            np.testing.assert_allclose(b, a, rtol=0, atol=atol, err_msg=key)


if __name__ == "__main__":
    data = {f"fingerprint/{k}": v for k, v in fingerprint_trajectories().items()}
    data.update({f"closed_loop/{k}": v for k, v in closed_loop_trajectories().items()})
    np.savez_compressed(sys.argv[1], **data)
