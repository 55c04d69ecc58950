"""Input fuzzing (issue 8): random valid configurations never crash and never produce NaN/inf;
invalid ones raise ValueError naming the field; garbage actions, starts and seeds are either
used as documented or refused with a ValueError — and a refused call changes nothing (state,
random streams, step counter), so the environment continues bit for bit as if it never happened.

Bounded: each hypothesis test runs a fixed small number of examples (the whole file stays well
under a minute on two cores).
"""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import enclosing_env
from enclosing_env.actions import ActionScaler
from enclosing_env.core.config import (
    INIT_MODES,
    MAX_MAGNITUDE,
    MIN_MAGNITUDE,
    EnclosingConfig,
    RewardWeights,
    action_box,
    safe_repr,
)
from enclosing_env.core.sim import BatchSim
from enclosing_env.policies.hybrid import HybridPolicy


def fuzz(examples: int) -> settings:
    """A fixed, small example budget per test (CI time), no deadline (first calls import lazily)."""
    return settings(max_examples=examples, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(autouse=True)
def _quiet():
    # Inadmissible gains for odd scales warn (docs/model.md §5); unknown reset options warn. Not failures.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


# ---------------------------------------------------------------------- helpers
def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats spread over orders of magnitude, with both ends included."""
    return st.one_of(
        st.floats(math.log10(lo), math.log10(hi)).map(lambda e: min(max(10.0 ** e, lo), hi)),
        st.sampled_from([lo, hi]),
    )


def assert_finite_tree(x: Any, where: str = "infos") -> None:
    """Every number in a nested dict/list/array is finite (None allowed only for min_distance)."""
    if isinstance(x, dict):
        for k, v in x.items():
            if v is None:
                assert k == "min_distance", f"{where}.{k} is None"
                continue
            assert_finite_tree(v, f"{where}.{k}")
    elif isinstance(x, (list, tuple)):
        for i, v in enumerate(x):
            assert_finite_tree(v, f"{where}[{i}]")
    elif isinstance(x, (bool, np.bool_, str)):
        pass
    else:
        assert np.all(np.isfinite(np.asarray(x, dtype=np.float64))), f"{where} = {x!r} is not finite"


def rng_fingerprint(sim: BatchSim) -> tuple:
    """Everything random-stream related in a BatchSim: the root seed, the episode counter, the
    current episode ids, and the state of any Generator it may hold (now or after a refactor)."""
    gens = tuple(sorted((k, repr(v.bit_generator.state)) for k, v in vars(sim).items()
                        if isinstance(v, np.random.Generator)))
    return sim._root, sim._next_episode, sim.episode_ids.tolist(), gens


def sim_fingerprint(sim: BatchSim) -> tuple:
    return (sim.state.tobytes(), sim.steps, sim.clip_count.tobytes(), rng_fingerprint(sim),
            id(sim.measurements), id(sim.team))


def env_fingerprint(env: enclosing_env.EnclosingParallelEnv) -> tuple:
    return sim_fingerprint(env.sim) + (tuple(env.agents),)


def zero_actions(env: enclosing_env.EnclosingParallelEnv) -> dict[str, np.ndarray]:
    return {a: np.zeros(2) for a in env.possible_agents}


def assert_same_future(env: enclosing_env.EnclosingParallelEnv, twin: enclosing_env.EnclosingParallelEnv,
                       steps: int = 3) -> None:
    """After a refused call, env and an untouched twin continue bit for bit."""
    rng = np.random.default_rng(7)
    for _ in range(steps):
        if not env.agents:
            break
        acts = {a: rng.uniform(-2, 2, 2) for a in env.agents}
        o1, r1, _, _, i1 = env.step(acts)
        o2, r2, _, _, i2 = twin.step(acts)
        assert all(np.array_equal(o1[a], o2[a]) for a in o1) and r1 == r2 and i1 == i2
    np.testing.assert_array_equal(env.state(), twin.state())


# ---------------------------------------------------------------------- valid configurations
@st.composite
def valid_configs(draw: st.DrawFn) -> dict[str, Any]:
    n = draw(st.integers(1, 7))
    R = draw(log_uniform(1e-3, 1e6))
    kw: dict[str, Any] = dict(
        n_agents=n, R=R,
        r0=R * draw(st.floats(1e-6, 0.99)),
        v_max=draw(log_uniform(MIN_MAGNITUDE, MAX_MAGNITUDE)),
        omega_max=draw(log_uniform(MIN_MAGNITUDE, MAX_MAGNITUDE)),
        dt=draw(log_uniform(1e-4, 10.0)),
        max_cycles=draw(st.integers(1, 150)),
        action_mode=draw(st.sampled_from(["physical", "normalized"])),
        obs_mode=draw(st.sampled_from(["raw", "sincos", "rl"])),
        target=(draw(st.floats(-1e6, 1e6)), draw(st.floats(-1e6, 1e6))),
        tol=draw(log_uniform(1e-6, 10.0)),
    )
    kw["square_size"] = 2 * kw["r0"] + R * draw(log_uniform(1e-3, 100.0))
    if draw(st.booleans()):
        kw["sensing_radius"] = min(4 * R * draw(st.floats(1.0, 10.0)), MAX_MAGNITUDE)
    if kw["action_mode"] == "normalized" and draw(st.booleans()):
        kw["action_scale"] = (kw["v_max"] * draw(st.floats(1e-3, 1.0)), kw["omega_max"] * draw(st.floats(1e-3, 1.0)))
    if draw(st.booleans()):
        kw["reward_weights"] = RewardWeights.rl() if draw(st.booleans()) else {
            f: draw(st.sampled_from([0.0, 1.0, 1e-9, MAX_MAGNITUDE])) for f in ("orbit", "spacing", "exit", "speed")}
    init = draw(st.sampled_from([m for m in INIT_MODES if m != "paper"]))
    kw["init"] = init
    if init == "given":  # positions up to 1e6·R away, within MAX_MAGNITUDE
        far = min(draw(st.sampled_from([1.0, 10.0, 1e6])), 1e11 / R)
        xy = draw(st.lists(st.floats(-far, far), min_size=2 * n, max_size=2 * n))
        th = draw(st.lists(st.floats(-1e6, 1e6), min_size=n, max_size=n))
        kw["initial_state"] = [(kw["target"][0] + R * xy[2 * i], kw["target"][1] + R * xy[2 * i + 1], th[i])
                               for i in range(n)]
    return kw


def action_source(draw: st.DrawFn, config: EnclosingConfig) -> str:
    return draw(st.sampled_from(["zero", "box", "beyond", "huge", "hybrid"]))


@fuzz(40)
@given(kw=valid_configs(), data=st.data())
def test_valid_configurations_stay_finite(kw: dict[str, Any], data: st.DataObject) -> None:
    env = enclosing_env.parallel_env(**kw)
    c = env.config
    obs, infos = env.reset(seed=data.draw(st.integers(0, 2**32)))
    policy = HybridPolicy(c)
    source = action_source(data.draw, c)
    bound = np.array([c.v_max, c.omega_max]) if c.action_mode == "physical" else np.ones(2)
    rng = np.random.default_rng(0)
    space = env.observation_space("robot_0")
    clips = np.zeros(c.n_agents, dtype=np.int64)
    while env.agents:
        for a in env.possible_agents:
            assert obs[a].dtype == np.float32 and np.all(np.isfinite(obs[a])), (a, obs[a])
            assert space.contains(obs[a]), (a, obs[a])
        assert_finite_tree(infos)
        assert (infos["robot_0"]["team"]["min_distance"] is None) == (c.n_agents == 1)
        if source == "hybrid":
            arr = policy.act(np.stack([obs[a] for a in env.possible_agents]))
            if c.action_mode == "normalized":
                arr = arr / np.array(action_box(c))
        else:
            scale = {"zero": 0.0, "box": 1.0, "beyond": 3.0, "huge": 1e300 / max(bound.max(), 1.0)}[source]
            arr = rng.uniform(-1, 1, (c.n_agents, 2)) * bound * scale
        acts = {a: arr[i] for i, a in enumerate(env.possible_agents)}
        obs, rew, term, trunc, infos = env.step(acts)
        expect_clip = np.any(np.abs(arr) > bound, axis=1)
        clips += expect_clip
        for i, a in enumerate(env.possible_agents):
            assert math.isfinite(rew[a]), (a, rew[a])
            assert infos[a]["action_clipped"] == bool(expect_clip[i])
            assert infos[a]["clip_count"] == clips[i]
            assert not term[a]
        assert np.all(np.isfinite(env.state()))
        th = env.state()[:, 2]
        assert np.all((th >= -np.pi) & (th < np.pi))
    assert_finite_tree(infos)
    assert env.sim.steps == c.n_steps


@fuzz(25)
@given(kw=valid_configs(), B=st.integers(1, 6))
def test_valid_configurations_stay_finite_in_batchsim(kw: dict[str, Any], B: int) -> None:
    c = EnclosingConfig(**kw)
    sim = BatchSim(c, B)
    obs = sim.reset(seed=1)
    policy = HybridPolicy(c)
    for _ in range(min(c.n_steps, 60)):
        a = policy.act(obs)
        if c.action_mode == "normalized":
            a = a / np.array(action_box(c))
        res = sim.step(a)
        obs = res.obs
        for name, arr in (("obs", obs), ("reward", res.reward), ("state", sim.state),
                          ("actions", res.physical_actions), *res.components.items()):
            assert np.all(np.isfinite(arr)), name
        t = res.team
        for name in ("spacing_error", "y_error", "theta_error"):
            assert np.all(np.isfinite(getattr(t, name))), name
        assert np.all(np.isfinite(t.min_distance)) or c.n_agents == 1


# ---------------------------------------------------------------------- invalid configurations
BAD_VALUES: list[tuple[str, Any]] = [
    *[(f, v) for f in ("R", "v_max", "omega_max", "dt", "max_time", "square_size", "tol", "tol_fine", "r0")
      for v in ("3", None, True, math.nan, math.inf, -math.inf, 0.0, -1.0, [1.0], 1 + 1j)],
    *[(f, v) for f in ("R", "v_max", "omega_max", "dt", "max_time", "square_size") for v in (1e13, 1e300)],
    *[(f, v) for f in ("R", "v_max", "omega_max", "dt") for v in (1e-13, 5e-324)],
    ("r0", 3.0), ("r0", 1e9), ("square_size", 0.5), ("square_size", 0.1),
    *[("n_agents", v) for v in (0, -1, 2.5, True, "5", None, np.float64(5.0))],
    *[("max_cycles", v) for v in (0, -3, 1.5, True, "10")],
    *[("sensing_radius", v) for v in (0.0, 11.9, -1.0, math.nan, -math.inf, "far", None, True, 1e13)],
    *[("target", v) for v in ((0.0,), (0.0, 0.0, 0.0), (0.0, math.nan), (math.inf, 0.0), "ab", None, 5.0,
                             (1e13, 0.0), ("a", "b"))],
    *[("init", v) for v in ("bogus", None, 3, "")],
    *[("action_mode", v) for v in ("bogus", None, 1)],
    *[("obs_mode", v) for v in ("bogus", None, 2)],
    *[("action_scale", v) for v in ((0.0, 1.0), (1.0,), (13.0, 1.0), (1.0, 51.0), (math.nan, 1.0), "ab", 5.0,
                                   (-1.0, 1.0))],
    *[("reward_weights", v) for v in ("heavy", 3, [1.0])],
    *[("reward_weights.orbit", {"orbit": v}) for v in (-1.0, math.nan, math.inf, "1", None, 1e13)],
    ("reward_weights.speed_ref", {"speed_ref": 0.0}), ("reward_weights.bogus", {"bogus": 1.0}),
    *[("initial_state", v) for v in ([[0, 0, 0]], [[0, 0]] * 5, [[0, 0, math.nan]] * 5, "x", [[1e13, 0, 0]] * 5,
                                    np.ones((5, 3), dtype=bool), np.ones((5, 3), dtype=complex),
                                    [[0, 0, 0]] * 4 + [[0, 0]])],
]


@pytest.mark.parametrize("field, value", BAD_VALUES, ids=[f"{f}={v!r:.20}" for f, v in BAD_VALUES])
def test_invalid_configuration_names_the_field(field: str, value: Any) -> None:
    key = field.split(".")[0]
    kwargs: dict[str, Any] = {key: value}
    if key == "initial_state":
        kwargs["init"] = "given"
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        EnclosingConfig(**kwargs)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        enclosing_env.parallel_env(**kwargs)


@fuzz(60)
@given(field=st.sampled_from(["R", "v_max", "omega_max", "dt", "square_size", "max_time"]),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20)))
def test_numeric_fields_either_valid_or_named(field: str, value: float) -> None:
    try:
        c = EnclosingConfig(**{field: value})
    except ValueError as e:
        assert field in str(e)
        return
    # accepted: then it was a sensible number, and a few steps stay finite
    sim = BatchSim(c.replace(max_cycles=3), 2)
    obs = sim.reset(seed=0)
    res = sim.step(np.ones((2, c.n_agents, 2)))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(res.obs)) and np.all(np.isfinite(res.reward))


def test_unknown_keys_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="n_robots"):
        enclosing_env.parallel_env(n_robots=3)
    with pytest.raises(ValueError, match="config"):
        enclosing_env.parallel_env(config=42)


# ---------------------------------------------------------------------- actions
class _Unreadable:
    """An object numpy cannot turn into an array and whose repr fails too."""

    def __array__(self, *args: Any, **kwargs: Any) -> np.ndarray:
        raise RuntimeError("no array for you")

    def __repr__(self) -> str:
        raise RuntimeError("no repr either")


class _BadRepr:
    def __repr__(self) -> str:
        raise RuntimeError("no repr")


VALID, INVALID = "valid", "invalid"


class Case:
    """A drawn input with its expected verdict. Hypothesis prints drawn values; this repr never
    raises, even for the deliberately unprintable objects above. Unpacks like a tuple."""

    def __init__(self, *items: Any) -> None:
        self.items = items

    def __iter__(self):
        return iter(self.items)

    def __repr__(self) -> str:
        return "Case(" + ", ".join(safe_repr(x, 60) for x in self.items) + ")"


def cases(strategy: st.SearchStrategy) -> st.SearchStrategy[Case]:
    return strategy.map(lambda t: Case(*t))


@st.composite
def _one_action(draw: st.DrawFn, bound: tuple[float, float]) -> tuple[Any, str]:
    """(value, verdict) for one robot's action."""
    vb, wb = bound
    finite = st.floats(-1e308, 1e308)
    scaled = st.tuples(st.floats(-3, 3), st.floats(-3, 3)).map(lambda p: (p[0] * vb, p[1] * wb))
    kind = draw(st.sampled_from([
        "list", "tuple", "f64", "f32", "f16", "int", "uint", "huge", "tiny", "reversed_view",
        "nan", "inf", "bool", "bool_list", "scalar", "zero_d", "three", "nested", "string", "strings",
        "none", "none_in", "object", "unreadable", "badrepr", "complex", "object_array", "dict", "empty",
        "bigint", "datetime",
    ]))
    pair = draw(scaled)
    if kind == "list":
        return list(pair), VALID
    if kind == "tuple":
        return pair, VALID
    if kind == "f64":
        return np.array(pair), VALID
    if kind == "f32":
        return np.array(pair, dtype=np.float32), VALID if np.all(np.isfinite(np.float32(pair))) else INVALID
    if kind == "f16":
        h = np.array(pair, dtype=np.float16)  # may overflow to inf: then it is a non-finite action
        return h, VALID if np.all(np.isfinite(h)) else INVALID
    if kind == "int":
        return np.array([int(p) for p in pair], dtype=draw(st.sampled_from([np.int8, np.int32, np.int64]))) \
            if max(abs(p) for p in pair) < 127 else [int(p) for p in pair], VALID
    if kind == "uint":
        return np.array([draw(st.integers(0, 2**64 - 1)), 0], dtype=np.uint64), VALID
    if kind == "huge":
        return [draw(finite), draw(finite)], VALID
    if kind == "tiny":
        return [5e-324, -5e-324], VALID
    if kind == "reversed_view":
        return np.array([pair[1], pair[0], 0.0])[1::-1], VALID
    if kind == "nan":
        return [math.nan, pair[1]] if draw(st.booleans()) else np.array([pair[0], np.nan]), INVALID
    if kind == "inf":
        return [draw(st.sampled_from([math.inf, -math.inf])), pair[1]], INVALID
    if kind == "bool":
        return np.array([True, False]), INVALID
    if kind == "bool_list":
        return [True, True], INVALID
    if kind == "scalar":
        return draw(st.sampled_from([1.0, 3, np.float64(2.0)])), INVALID
    if kind == "zero_d":
        return np.array(1.5), INVALID
    if kind == "three":
        return [*pair, 0.0], INVALID
    if kind == "nested":
        return [list(pair)], INVALID
    if kind == "string":
        return draw(st.sampled_from(["1 2", "", "v"])), INVALID
    if kind == "strings":
        return ["1", "2"], INVALID
    if kind == "none":
        return None, INVALID
    if kind == "none_in":
        return [pair[0], None], INVALID
    if kind == "object":
        return object(), INVALID
    if kind == "unreadable":
        return _Unreadable(), INVALID
    if kind == "badrepr":
        return _BadRepr(), INVALID
    if kind == "complex":
        return np.array(pair, dtype=complex), INVALID
    if kind == "object_array":
        return np.array(pair, dtype=object), INVALID
    if kind == "dict":
        return {"v": pair[0], "omega": pair[1]}, INVALID
    if kind == "empty":
        return [], INVALID
    if kind == "bigint":
        return [10**30, 0], INVALID  # beyond int64: numpy gives an object array, refused
    return np.array(["2020-01-01", "2020-01-02"], dtype="datetime64[D]"), INVALID


def _float_pair(value: Any) -> np.ndarray:
    return np.asarray(value, dtype=np.float64)


@fuzz(150)
@given(data=st.data(), n=st.integers(1, 4), mode=st.sampled_from(["physical", "normalized"]))
def test_random_action_dicts(data: st.DataObject, n: int, mode: str) -> None:
    env = enclosing_env.parallel_env(n_agents=n, action_mode=mode, max_cycles=5)
    env.reset(seed=data.draw(st.integers(0, 1000)))
    env.step({a: np.ones(2) for a in env.agents})
    twin = copy.deepcopy(env)
    bound = (1.0, 1.0) if mode == "normalized" else (env.config.v_max, env.config.omega_max)
    drawn = {a: data.draw(cases(_one_action(bound))) for a in env.possible_agents}
    acts: Any = {a: v for a, (v, _) in drawn.items()}
    key_change = data.draw(st.sampled_from(["none"] * 6 + ["drop", "extra", "int_key", "renamed", "list", "none_dict"]))
    if key_change == "drop":
        acts.pop(env.possible_agents[-1])
    elif key_change == "extra":
        acts["robot_99"] = np.zeros(2)
    elif key_change == "int_key":
        acts[0] = acts.pop("robot_0")
    elif key_change == "renamed":
        acts["Robot_0"] = acts.pop("robot_0")
    elif key_change == "list":
        acts = [v for v, _ in drawn.values()]
    elif key_change == "none_dict":
        acts = None
    before = env_fingerprint(env)
    bad = [a for a, (_, verdict) in drawn.items() if verdict == INVALID]
    if key_change != "none" or bad:
        with pytest.raises(ValueError) as e:
            env.step(acts)
        msg = str(e.value)
        if key_change == "none":
            assert bad[0] in msg, msg  # the first bad robot, in possible_agents order, is named
        elif key_change in ("list", "none_dict"):
            assert "dict" in msg
        else:
            assert "missing" in msg and "unknown" in msg
        assert env_fingerprint(env) == before
        assert_same_future(env, twin)
        return
    obs, rew, _, _, infos = env.step(acts)
    for a in env.possible_agents:
        x = _float_pair(acts[a])
        clipped = bool(abs(x[0]) > bound[0] or abs(x[1]) > bound[1])
        assert infos[a]["action_clipped"] == clipped
        assert infos[a]["clip_count"] == int(clipped)  # the first step's ones were in the box
        assert np.all(np.isfinite(obs[a])) and math.isfinite(rew[a])
    # the same step through BatchSim's array API from the twin: identical state
    arr = np.stack([_float_pair(acts[a]) for a in env.possible_agents])[None]
    physical, pre = ActionScaler(env.config).to_physical(arr)  # the core takes physical actions
    twin.sim.step(physical, pre_clipped=pre)
    np.testing.assert_array_equal(env.state(), twin.state())


def test_step_after_the_end_and_before_reset() -> None:
    env = enclosing_env.parallel_env(n_agents=2, max_cycles=1)
    assert env.step({}) == ({}, {}, {}, {}, {})  # PettingZoo: stepping a finished env with no agents
    with pytest.raises(ValueError, match="reset"):
        env.step(zero_actions(env))
    env.reset(seed=0)
    env.step(zero_actions(env))
    before = env_fingerprint(env)
    with pytest.raises(ValueError, match="reset"):
        env.step({0: 1, "robot_0": 2})  # keys of mixed types must not break the message
    assert env_fingerprint(env) == before


# ---------------------------------------------------------------------- reset(options=…)
@st.composite
def _initial_states(draw: st.DrawFn, n: int) -> tuple[Any, str]:
    good = np.array([[4.0 + i, -1.0, 0.3 * i] for i in range(n)])
    kind = draw(st.sampled_from([
        "array", "list", "int", "f32", "theta_big", "far", "limit",
        "short", "long", "flat", "batched", "nan", "inf", "ninf_theta", "beyond", "string", "none_in",
        "bool", "complex", "ragged", "unreadable", "badrepr", "object_strings", "numeric_strings",
        "object_numbers", "dict", "scalar", "datetime",
    ]))
    if kind == "array":
        return good, VALID
    if kind == "list":
        return good.tolist(), VALID
    if kind == "int":
        return good.astype(int), VALID
    if kind == "f32":
        return good.astype(np.float32), VALID
    if kind == "theta_big":
        g = good.copy()
        g[:, 2] = draw(st.floats(-1e300, 1e300))
        return g, VALID
    if kind == "far":
        return good + [draw(st.floats(-1e6, 1e6)), draw(st.floats(-1e6, 1e6)), 0.0], VALID
    if kind == "limit":
        g = good.copy()
        g[0, 0] = MAX_MAGNITUDE
        return g, VALID
    if kind == "short":
        return good[:-1] if n > 1 else np.zeros((0, 3)), INVALID
    if kind == "long":
        return np.vstack([good, good[:1]]), INVALID
    if kind == "flat":
        return good.ravel(), INVALID
    if kind == "batched":
        return good[None], INVALID  # the env takes (n, 3) only
    if kind in ("nan", "inf", "beyond"):
        g = good.copy()
        g[draw(st.integers(0, n - 1)), draw(st.integers(0, 1))] = {"nan": math.nan, "inf": math.inf,
                                                                    "beyond": 10 * MAX_MAGNITUDE}[kind]
        return g, INVALID
    if kind == "ninf_theta":
        g = good.copy()
        g[0, 2] = -math.inf
        return g, INVALID
    if kind == "string":
        return "zeros", INVALID
    if kind == "none_in":
        g = good.tolist()
        g[0][1] = None
        return g, INVALID
    if kind == "bool":
        return good > 0, INVALID
    if kind == "complex":
        return good.astype(complex), INVALID
    if kind == "ragged":
        g = good.tolist()
        g[0] = g[0][:2]
        return g, INVALID if n > 0 else VALID
    if kind == "unreadable":
        return _Unreadable(), INVALID
    if kind == "badrepr":
        return _BadRepr(), INVALID
    if kind == "object_strings":
        return np.array([["a", "b", "c"]] * n, dtype=object), INVALID
    if kind == "numeric_strings":  # numpy would parse these silently
        return np.array([["1", "2", "0.5"]] * n, dtype=object), INVALID
    if kind == "object_numbers":
        return np.array(good.tolist(), dtype=object), VALID
    if kind == "dict":
        return {"x": 1}, INVALID
    if kind == "scalar":
        return 3.0, INVALID
    return np.zeros((n, 3), dtype="datetime64[s]"), INVALID


@fuzz(100)
@given(data=st.data(), n=st.integers(1, 4))
def test_reset_options_with_bad_initial_states(data: st.DataObject, n: int) -> None:
    env = enclosing_env.parallel_env(n_agents=n, max_cycles=50)
    env.reset(seed=data.draw(st.integers(0, 1000)))
    env.step({a: np.ones(2) for a in env.agents})
    twin = copy.deepcopy(env)
    init, verdict = data.draw(cases(_initial_states(n)))
    seed = data.draw(st.one_of(st.none(), st.integers(0, 5)))
    before = env_fingerprint(env)
    if verdict == INVALID:
        with pytest.raises(ValueError, match="initial_state"):
            env.reset(seed=seed, options={"initial_state": init})
        assert env_fingerprint(env) == before
        assert_same_future(env, twin)
        return
    obs, infos = env.reset(seed=seed, options={"initial_state": init})
    want = np.asarray(init, dtype=np.float64)
    np.testing.assert_array_equal(env.state()[:, :2], want[:, :2])
    th = env.state()[:, 2]
    assert np.all((th >= -np.pi) & (th < np.pi))
    small = np.abs(want[:, 2]) < 1e3  # beyond, wrapping a huge float is exact but meaningless
    np.testing.assert_allclose(np.cos(th[small]), np.cos(want[small, 2]), atol=1e-9)
    assert all(np.all(np.isfinite(o)) for o in obs.values())
    assert_finite_tree(infos)


@pytest.mark.parametrize("options", [1, "initial_state", [("initial_state", None)], object(), _BadRepr()])
def test_reset_options_must_be_a_dict(options: Any) -> None:
    env = enclosing_env.parallel_env(n_agents=2)
    env.reset(seed=3)
    before = env_fingerprint(env)
    with pytest.raises(ValueError, match="options"):
        env.reset(options=options)
    assert env_fingerprint(env) == before


def test_unknown_reset_options_warn_and_mixed_keys_do_not_crash() -> None:
    env = enclosing_env.parallel_env(n_agents=2)
    with pytest.warns(UserWarning, match="ignoring unknown reset option"):
        env.reset(seed=0, options={1: 2, "x": 3, None: 4})


@pytest.mark.parametrize("seed", [-1, 1.5, True, "1", [1], np.array(3), np.float64(2.0), math.nan, object()])
def test_bad_seeds_are_refused_and_change_nothing(seed: Any) -> None:
    env = enclosing_env.parallel_env(n_agents=3)
    env.reset(seed=11)
    env.step(zero_actions(env))
    twin = copy.deepcopy(env)
    before = env_fingerprint(env)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)
    assert env_fingerprint(env) == before
    assert_same_future(env, twin)


@pytest.mark.parametrize("seed", [0, np.int64(3), np.uint64(2**64 - 1), 2**200])
def test_unusual_but_valid_seeds_are_deterministic(seed: Any) -> None:
    a, b = enclosing_env.parallel_env(), enclosing_env.parallel_env()
    a.reset(seed=seed)
    b.reset(seed=int(seed))
    np.testing.assert_array_equal(a.state(), b.state())


# ---------------------------------------------------------------------- BatchSim's array API
@st.composite
def _batch_actions(draw: st.DrawFn, B: int, n: int) -> tuple[Any, str, tuple[int, int] | None]:
    """(actions, verdict, (env, robot) of the first non-finite entry if that is the fault)."""
    good = draw(st.sampled_from([0.0, 1.0, 100.0, 1e308])) * np.random.default_rng(draw(st.integers(0, 99))).uniform(
        -1, 1, (B, n, 2))
    kind = draw(st.sampled_from(["good", "int", "f32", "list", "nan", "inf", "shape_short", "shape_flat",
                                 "shape_extra", "bool", "complex", "object", "string", "none", "ragged",
                                 "unreadable", "scalar"]))
    if kind == "good":
        return good, VALID, None
    if kind == "int":
        return np.clip(good, -1e6, 1e6).astype(np.int64), VALID, None
    if kind == "f32":
        return np.clip(good, -1e30, 1e30).astype(np.float32), VALID, None
    if kind == "list":
        return good.tolist(), VALID, None
    if kind in ("nan", "inf"):
        b, i, k = draw(st.integers(0, B - 1)), draw(st.integers(0, n - 1)), draw(st.integers(0, 1))
        good[b, i, k] = math.nan if kind == "nan" else -math.inf
        return good, INVALID, (b, i)
    if kind == "shape_short":
        return good[:, :, :1], INVALID, None
    if kind == "shape_flat":
        return good.reshape(B, -1), INVALID, None
    if kind == "shape_extra":
        return good[None], INVALID, None
    if kind == "bool":
        return good > 0, INVALID, None
    if kind == "complex":
        return good.astype(complex), INVALID, None
    if kind == "object":
        return good.astype(object), INVALID, None
    if kind == "string":
        return "go", INVALID, None
    if kind == "none":
        return None, INVALID, None
    if kind == "ragged":
        lst = good.tolist()
        lst[0][0] = [1.0]
        return lst, INVALID, None
    if kind == "unreadable":
        return _Unreadable(), INVALID, None
    return 1.0, INVALID, None


@fuzz(100)
@given(data=st.data(), B=st.integers(1, 4), n=st.integers(1, 4))
def test_batchsim_step_refuses_garbage_and_changes_nothing(data: st.DataObject, B: int, n: int) -> None:
    sim = BatchSim(EnclosingConfig(n_agents=n, max_cycles=10), B)
    sim.reset(seed=2)
    sim.step(np.ones((B, n, 2)))
    twin = copy.deepcopy(sim)
    actions, verdict, where = data.draw(cases(_batch_actions(B, n)))
    before = sim_fingerprint(sim)
    if verdict == INVALID:
        with pytest.raises(ValueError) as e:
            sim.step(actions)
        if where is not None:  # the first non-finite entry (C order) is where the fault is
            assert f"env {where[0]}, robot {where[1]}" in str(e.value)
        assert sim_fingerprint(sim) == before
    else:
        res = sim.step(actions)
        tw = twin.step(np.asarray(actions, dtype=np.float64))
        np.testing.assert_array_equal(res.obs, tw.obs)
        assert np.all(np.isfinite(res.obs)) and np.all(np.isfinite(res.reward))
        return
    res, tw = sim.step(np.zeros((B, n, 2))), twin.step(np.zeros((B, n, 2)))
    np.testing.assert_array_equal(sim.state, twin.state)
    np.testing.assert_array_equal(res.reward, tw.reward)


def test_batchsim_nonfinite_names_env_and_robot() -> None:
    sim = BatchSim(EnclosingConfig(n_agents=4), 3)
    sim.reset(seed=0)
    a = np.zeros((3, 4, 2))
    a[2, 1, 1] = math.inf
    a[2, 3, 0] = math.nan
    with pytest.raises(ValueError, match=r"env 2, robot 1 \(omega\)"):
        sim.step(a)


@fuzz(60)
@given(data=st.data(), B=st.integers(1, 3), n=st.integers(1, 3))
def test_batchsim_reset_refuses_garbage_and_changes_nothing(data: st.DataObject, B: int, n: int) -> None:
    sim = BatchSim(EnclosingConfig(n_agents=n, max_cycles=10), B)
    sim.reset(seed=5)
    sim.step(np.ones((B, n, 2)))
    twin = copy.deepcopy(sim)
    choice = data.draw(st.sampled_from(["state", "batched_wrong_B", "seed", "both"]))
    init: Any = None
    seed: Any = None
    if choice in ("state", "both"):
        init, verdict = data.draw(cases(_initial_states(n)))
        batched = isinstance(init, np.ndarray) and init.ndim == 3  # (1, n, 3): valid here when B = 1
        if verdict == VALID or batched or (choice == "both" and data.draw(st.booleans())):
            init = np.full((B + 1, n, 3), 1.0)  # a batch of the wrong size
    elif choice == "batched_wrong_B":
        init = np.full((B + 1, n, 3), 1.0)
    if choice in ("seed", "both"):
        seed = data.draw(st.sampled_from([-5, 2.0, "7", True, [3], None if choice == "both" else -1]))
    before = sim_fingerprint(sim)
    with pytest.raises(ValueError, match="initial_state|seed"):
        sim.reset(seed=seed, initial_state=init)
    assert sim_fingerprint(sim) == before
    res, tw = sim.step(np.zeros((B, n, 2))), twin.step(np.zeros((B, n, 2)))
    np.testing.assert_array_equal(res.obs, tw.obs)
    np.testing.assert_array_equal(sim.state, twin.state)


def test_batchsim_accepts_one_start_for_all_or_one_per_env() -> None:
    sim = BatchSim(EnclosingConfig(n_agents=2), 3)
    one = [[4.0, 0.0, 0.0], [0.0, 4.0, 7.0]]
    sim.reset(seed=0, initial_state=one)
    assert np.all(sim.state[:, :, :2] == np.array(one)[None, :, :2])
    per = np.arange(18, dtype=float).reshape(3, 2, 3)
    sim.reset(seed=0, initial_state=per)
    np.testing.assert_array_equal(sim.state[..., :2], per[..., :2])


def test_aec_refused_step_can_be_retried() -> None:
    """Through PettingZoo's AEC wrapper the joint step happens at the last robot's turn: a bad
    action there raises, nothing is stepped, and that robot can act again."""
    aec = enclosing_env.env(n_agents=3, max_cycles=10)
    aec.reset(seed=0)
    twin = copy.deepcopy(aec)
    for e in (aec, twin):
        e.step(np.array([1.0, 0.0]))
        e.step(np.array([1.0, 0.5]))
    with pytest.raises(ValueError, match="robot_2"):
        aec.step(np.array([np.nan, 0.0]))
    assert aec.agent_selection == twin.agent_selection == "robot_2"
    for k in range(7):
        aec.step(np.array([2.0, 0.1 * k]))
        twin.step(np.array([2.0, 0.1 * k]))
    np.testing.assert_array_equal(aec.unwrapped.state(), twin.unwrapped.state())
    assert aec.last()[1] == twin.last()[1]
