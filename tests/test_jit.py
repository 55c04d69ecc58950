"""The compiler layer (core.jit): thread settings, serial and threaded kernels giving the same
bits, numpy-exact angle helpers, and NUMBA_DISABLE_JIT running everything as plain Python."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from enclosing_env.core import jit
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim

TWO_PI = 2.0 * np.pi


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "2", None.__class__])
def test_set_threads_rejects_what_is_not_a_positive_int(bad):
    with pytest.raises(ValueError, match="threads="):
        jit.set_threads(bad)
    assert jit.threads() == 1


def test_set_threads_rejects_more_than_numba_has():
    with pytest.raises(ValueError, match="NUMBA_NUM_THREADS"):
        jit.set_threads(numba.config.NUMBA_NUM_THREADS + 1)
    with pytest.raises(ValueError, match="threads="):
        BatchSim(EnclosingConfig(), 2, threads=0)


@numba.njit
def _mod_and_wrap(x):
    m, w = np.empty_like(x), np.empty_like(x)
    for i in range(x.size):
        m[i], w[i] = jit.mod_2pi(x[i]), jit.wrap(x[i])
    return m, w


_EDGES = [0.0, -0.0, TWO_PI, -TWO_PI, 2 * TWO_PI, -2 * TWO_PI, np.pi, -np.pi, 5e-324, -5e-324, 1e300, -1e300,
          np.nextafter(TWO_PI, 0), np.nextafter(-TWO_PI, -10), np.nextafter(2 * TWO_PI, 0), np.inf, -np.inf]


@given(st.lists(st.one_of(st.floats(allow_nan=False), st.sampled_from(_EDGES),
                          st.floats(-4 * TWO_PI, 4 * TWO_PI)), min_size=1, max_size=50))
def test_angle_helpers_are_numpy_bit_for_bit(xs):
    x = np.array(xs, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ref_mod = np.mod(x, TWO_PI)
        w = np.mod(x + np.pi, TWO_PI) - np.pi
        ref_wrap = np.where(w >= np.pi, w - TWO_PI, w)
    m, wr = _mod_and_wrap(x)
    assert m.tobytes() == ref_mod.tobytes()
    assert wr.tobytes() == ref_wrap.tobytes()


def _config(preset: str | None, cycles: int) -> EnclosingConfig:
    """The default world, or the realistic preset with its failure early enough to happen."""
    if preset is None:
        return EnclosingConfig(max_cycles=cycles)
    c = EnclosingConfig.preset(preset)
    return c.replace(max_cycles=cycles, failures=dict(c.failures.__dict__, time=(0.2, 0.4)))


def _rollout(config: EnclosingConfig, B: int, steps: int, threads: int | None) -> list[np.ndarray]:
    sim = BatchSim(config, B, threads=threads)
    out = [sim.reset(seed=11)]
    rng = np.random.default_rng(3)
    for _ in range(steps):
        res = sim.step(rng.uniform(-1, 1, (B, config.n_agents, 2)) * [config.v_max / 3, config.omega_max / 10])
        out += [res.obs, res.reward, sim.state, res.team.spacing_error, res.trace.min_distance]
    return out


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two cores")
@pytest.mark.parametrize("preset", [None, "realistic"])
@pytest.mark.parametrize("B", [300, 7])  # sliced over the threads (≥ 64 per thread) or not
def test_threads_give_the_serial_bits(preset, B):
    config = _config(preset, 30)
    serial = _rollout(config, B, 25, None)
    threaded = _rollout(config, B, 25, 2)
    assert jit.threads() == 1  # the simulator's setting is scoped to its own calls
    assert len(serial) == len(threaded)
    assert all(a.shape == b.shape and a.tobytes() == b.tobytes() for a, b in zip(serial, threaded))


def test_sliced_fused_step_is_the_whole_batch_step():
    """The sliced path itself (not only through BatchSim): every output equal to the serial one."""
    from enclosing_env.core import step as core_step
    from enclosing_env.core.sensing import sense_rows

    config = EnclosingConfig(obs_mode="rl_nn", dt=0.1, obs_extras=("nearest", "neighbours"))
    sim = BatchSim(config, 257)
    sim.reset(seed=2)
    actions = np.random.default_rng(5).uniform(-1, 1, (257, config.n_agents, 2)) * [4.0, 3.0]
    P = sim.plan
    assert P.fused
    x = core_step.FusedInputs(sim.world.robots, actions, P.bound3, sim.world.last_d)
    whole = core_step.run_fused(P, x)
    sliced = core_step._fused_sliced(P, x, 3)

    def results(out):  # what a step exposes (the sense rows' scratch is the kernel's own)
        r = sense_rows(out.sense_f, out.sense_b, out.sense_i)
        scratch = {"member", "order", "work", "hops", "queue", "nearest_idx"}
        exposed = [getattr(r, f) for f in r._fields if f not in scratch]
        return [getattr(out, f) for f in out._fields if not f.startswith("sense_")] + exposed

    assert all(a.shape == b.shape and a.tobytes() == b.tobytes() for a, b in zip(results(whole), results(sliced)))


_SCRIPT = """
import json, sys, numpy as np
from enclosing_env.core import jit
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim
out = {"disabled": jit.JIT_DISABLED}
for name in ("default", "realistic"):
    c = EnclosingConfig(max_cycles=8)
    if name != "default":
        c = EnclosingConfig.preset(name)
        c = c.replace(max_cycles=8, failures=dict(c.failures.__dict__, time=(0.1, 0.3)))
    sim = BatchSim(c, 2)
    sim.reset(seed=4)
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(8):
        res = sim.step(rng.uniform(-1, 1, (2, c.n_agents, 2)))
        rows.append(np.concatenate([sim.state.ravel(), res.obs.ravel(), res.reward.ravel()]).tolist())
    out[name] = rows
json.dump(out, sys.stdout)
"""


def _run(disable: bool) -> dict:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1" if disable else "0")
    proc = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def test_numba_disable_jit_runs_everything_as_python():
    """With the compiler off, the same code runs as Python: the same trajectories, to the last
    bits of the few functions Python computes differently (math.hypot is Python's own)."""
    plain, compiled = _run(True), _run(False)
    assert plain["disabled"] and not compiled["disabled"]
    for name in ("default", "realistic"):
        np.testing.assert_allclose(np.array(plain[name]), np.array(compiled[name]), rtol=1e-6, atol=1e-9)
