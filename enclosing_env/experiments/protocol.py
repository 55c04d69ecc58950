"""EnclosingBench: the benchmark's fixed tasks, their splits, and the rule that keeps them fixed.

A *task* is a frozen record (``Task``): the world (team size, world models, control period),
the starts, the horizon, the tolerance and success window, and the number of evaluation
episodes. ``TASKS`` is the whole suite, one table; ``VERSION`` names it, and ``FINGERPRINT`` is
the SHA-256 of its canonical form (``fingerprint()``), so a changed task without a new version
fails the test suite, and results of two versions never merge (``experiments.results``).

**Splits** (docs/protocol.md):

=============  ==============================================================================
train          the tasks a learner may train on and any parameter may be tuned on
               (``split="train"`` streams); ``validation`` is the same tasks on the validation
               starts (``VALIDATION_SEED``), the only place to choose gains, filter
               parameters, checkpoints or seeds
test           the train tasks on held-out starts (``TEST_SEED``, the "test" streams), *and* the
               test-only tasks: team sizes, kinds, levels and combinations of disturbance that
               no training mixture contains (``Task.novel`` names what is new)
=============  ==============================================================================

The streams of the three splits are disjoint by construction (``core.streams``). ``novelty``
checks a test-only task against a list of training worlds; the suite's test runs it on every
training condition and mixture in the package and every committed model's configuration.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from ..core.config import EnclosingConfig

#: The protocol's name and version: bump it whenever a task, a metric or a start distribution changes.
VERSION = "EnclosingBench-v1"
#: ``fingerprint()`` of ``TASKS`` and ``MEASURES`` under ``VERSION`` (the version check's pin).
FINGERPRINT = "9fdcba085f84cf55db226765b3e13083615b191a49819b8aab3e7fc4c1ad654b"
#: Root seed of the reported starts ("test" streams): never used by a training or tuning run.
TEST_SEED = 2010
#: Root seed of the model-selection starts ("validation" streams of the train tasks).
VALIDATION_SEED = 10_000
SPLITS = ("train", "validation", "test")

#: How a task is judged, the same for every task (part of the fingerprint).
MEASURES: dict[str, Any] = {
    "success": "the formation holds at every control instant of the final window (tol)",
    "safe_success": "success with no pair closer than 0.05 m, no D0 exit, no Z0 entry (physics resolution)",
    "collision_distance": 0.05,
    "near_distance": 0.1,
    "convergence_time": "median over successes; restricted mean with failures counted at the horizon",
    "interval": "Wilson 95 % per task; IQM with a stratified bootstrap 95 % CI across tasks",
}

#: The world every task starts from: control period 0.1 s (physics at 0.01 s), 120 s episodes,
#: starts drawn in D0 (so every law can reach the formation; slow laws show as slow, not failed).
BASE: dict[str, Any] = {"dt": 0.1, "max_time": 120.0, "init": "in_range", "tol": 0.05, "tol_fine": 0.01}
#: The failure window of the failure tasks: a third to half-way through the episode.
_FAIL_TIME = (40.0, 60.0)
_NOISE = {"d": 0.03, "alpha": 0.03, "psi": 0.03}


@dataclass(frozen=True)
class Task:
    """One task of the suite.

    Args:
        name: unique, stable; results files key their summaries by it.
        family: what the task varies ("ideal", "team size", "noise", "target", …): its stratum.
        n_agents: team size.
        world: world-model fields (``target_motion``, ``sensor_noise``, ``actuator_noise``,
            ``failures``) and any other ``EnclosingConfig`` field that differs from ``BASE``.
        splits: "train" (trainable, hence "validation" too, and reported on "test") or only "test".
        novel: for a test-only task, the features (``world_features``) that no training world has.
        episodes: evaluation episodes per run of an entry.
        final_window: the success window (s).
    """

    name: str
    family: str
    n_agents: int = 5
    world: Mapping[str, Any] = field(default_factory=dict)
    splits: tuple[str, ...] = ("train", "validation", "test")
    novel: tuple[str, ...] = ()
    episodes: int = 40
    final_window: float = 5.0

    def __hash__(self) -> int:  # names are unique in a suite; ``world`` is a dict
        return hash(self.name)

    def fields(self) -> dict[str, Any]:
        """The ``EnclosingConfig`` fields of the task's world (``BASE`` with the task's own)."""
        return {**BASE, "n_agents": self.n_agents, **{k: _plain(v) for k, v in self.world.items()}}

    def config(self, base: EnclosingConfig | None = None) -> EnclosingConfig:
        """The task's configuration; ``base`` supplies the fields a task leaves open (observation
        mode and groups, action scaling: what an entry reads and emits), else the defaults."""
        if base is None:
            return EnclosingConfig.from_kwargs(**self.fields())
        return base.replace(initial_state=None, max_cycles=None, **self.fields())

    @property
    def test_only(self) -> bool:
        return "train" not in self.splits

    def record(self) -> dict[str, Any]:
        """The task as plain data (results files and the fingerprint)."""
        d = asdict(self)
        d["world"] = _plain(dict(self.world))
        d["fields"] = self.fields()
        return d


def _plain(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in sorted(v.items())}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _moving(kind: str, speed: float) -> dict[str, Any]:
    return {"target_motion": {"kind": kind, "speed": speed}}


#: The suite. Train tasks first; then the test-only tasks.
TASKS: tuple[Task, ...] = (
    Task("ideal", "ideal"),
    Task("noise", "noise", world={"sensor_noise": _NOISE}),
    Task("dropout", "dropout", world={"sensor_noise": {"dropout": 0.2}}),
    Task("target_constant", "target", world=_moving("constant", 0.3)),
    Task("target_random_walk", "target", world=_moving("random_walk", 0.3)),
    Task("actuators", "actuators", world={"actuator_noise": {"v": 0.1, "omega": 0.1}}),
    Task("vanish", "failure", world={"failures": {"mode": "vanish", "count": 1, "time": _FAIL_TIME}}),
    Task("stall_detected", "failure",
         world={"failures": {"mode": "stall", "count": 1, "time": _FAIL_TIME, "detect": True}}),
    # test only: what no training mixture contains
    Task("team_3", "team size", n_agents=3, splits=("test",), novel=("n_agents",)),
    Task("team_12", "team size", n_agents=12, splits=("test",), novel=("n_agents",)),
    Task("target_evasive", "target", world=_moving("evasive", 0.3), splits=("test",), novel=("target_kind",)),
    Task("target_fast", "target", world=_moving("constant", 0.5), splits=("test",), novel=("target_speed",)),
    Task("delay", "delay", world={"actuator_noise": {"delay": 1}}, splits=("test",), novel=("delay",)),
    Task("combined", "combined",
         world={"sensor_noise": _NOISE, **_moving("constant", 0.3), "actuator_noise": {"v": 0.1, "omega": 0.1}},
         splits=("test",), novel=("disturbances",)),
    Task("period_005", "control period", world={"dt": 0.05}, splits=("test",), novel=("dt",)),
)

_BY_NAME = {t.name: t for t in TASKS}


def task(name: str) -> Task:
    """The task called ``name``; ``ValueError`` naming the known ones otherwise."""
    if name not in _BY_NAME:
        raise ValueError(f"task={name!r} does not exist in {VERSION}: choose from {list(_BY_NAME)}")
    return _BY_NAME[name]


def tasks(split: str = "test", names: Sequence[str] | None = None) -> tuple[Task, ...]:
    """The tasks of ``split`` (all of them for "test"), optionally only ``names`` (in suite order)."""
    check_split(split)
    chosen = tuple(t for t in TASKS if split in t.splits)
    if names is None:
        return chosen
    wanted = [task(n) for n in names]
    missing = [t.name for t in wanted if t not in chosen]
    if missing:
        raise ValueError(f"task(s) {missing} are not in the {split!r} split of {VERSION}")
    return tuple(t for t in chosen if t in wanted)


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"split={split!r} is invalid: must be one of {SPLITS}")
    return split


def split_seed(split: str) -> tuple[int, str]:
    """The (root seed, stream split) the starts of ``split`` come from: the train tasks are
    evaluated on validation starts for "train" and "validation" alike (training draws its own
    "train" streams; an evaluation is always a held-out one)."""
    check_split(split)
    return (TEST_SEED, "test") if split == "test" else (VALIDATION_SEED, "validation")


def fingerprint() -> str:
    """SHA-256 of the canonical JSON of ``VERSION``'s tasks, base world, seeds and measures."""
    data = {"base": BASE, "tasks": [t.record() for t in TASKS], "measures": MEASURES,
            "seeds": {"test": TEST_SEED, "validation": VALIDATION_SEED}}
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------- novelty
def world_features(n_agents: int, dt: float, world: Mapping[str, Any]) -> dict[str, Any]:
    """The features ``Task.novel`` speaks of, for one world: team size, control period, target
    kind and speed, the largest sensor-noise σ, dropout, the largest actuator-noise σ, delay,
    failure mode, and the set of disturbance kinds present at once."""
    cfg = EnclosingConfig.from_kwargs(**{k: v for k, v in world.items() if k != "obs_extras"},
                                      n_agents=int(n_agents), dt=float(dt))
    tm, sn, an, fl = cfg.target_motion, cfg.sensor_noise, cfg.actuator_noise, cfg.failures
    kinds = {name for name, on in (("noise", max(sn.d, sn.alpha, sn.psi) > 0), ("dropout", sn.dropout > 0),
                                   ("target", tm.kind != "static"), ("actuators", max(an.v, an.omega) > 0),
                                   ("delay", an.delay > 0), ("failure", fl.mode != "none")) if on}
    return {"n_agents": cfg.n_agents, "dt": cfg.dt, "target_kind": tm.kind, "target_speed": tm.speed,
            "noise": max(sn.d, sn.alpha, sn.psi), "dropout": sn.dropout, "actuators": max(an.v, an.omega),
            "delay": an.delay, "failure": fl.mode, "disturbances": frozenset(kinds)}


def task_features(t: Task) -> dict[str, Any]:
    f = t.fields()
    return world_features(f["n_agents"], f["dt"], {k: v for k, v in f.items() if k in _WORLD_KEYS})


_WORLD_KEYS = ("target_motion", "sensor_noise", "actuator_noise", "failures")
#: Features whose novelty is a level beyond every training world's (stronger, not merely other).
_LEVELS = ("target_speed", "noise", "dropout", "actuators", "delay")


def novelty(t: Task, training: Iterable[Mapping[str, Any]]) -> list[str]:
    """Why test-only task ``t`` is *not* new against ``training`` (``world_features`` dicts):
    one line per feature of ``t.novel`` that some training world already has; [] if none.

    A categorical feature is new if no training world has its value; a level (``_LEVELS``) if it
    exceeds every training world's; ``disturbances`` if no training world has all of its kinds
    at once."""
    mine = task_features(t)
    worlds = list(training)
    out = []
    for feat in t.novel:
        if feat == "disturbances":
            hit = [w for w in worlds if mine["disturbances"] <= w["disturbances"]]
        elif feat in _LEVELS:
            hit = [w for w in worlds if w[feat] >= mine[feat]]
        else:
            hit = [w for w in worlds if w[feat] == mine[feat]]
        if hit:
            out.append(f"{t.name}: {feat}={mine[feat]!r} is in a training world ({_short(hit[0])})")
    return out


def _short(w: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={sorted(v) if isinstance(v, frozenset) else v}" for k, v in w.items())


def describe(split: str = "test") -> list[dict[str, Any]]:
    """One row per task of ``split``, for ``bench --list`` and docs/protocol.md."""
    seed, stream = split_seed(split)
    rows = []
    for t in tasks(split):
        world = "; ".join(f"{k}={json.dumps(_plain(v))}" for k, v in t.world.items()) or "—"
        rows.append({"task": t.name, "family": t.family, "n": t.n_agents, "world": world,
                     "dt": t.fields()["dt"], "horizon": BASE["max_time"], "episodes": t.episodes,
                     "splits": ",".join(t.splits), "novel": ",".join(t.novel) or "—",
                     "starts": f"{stream} streams, seed {seed}"})
    return rows
