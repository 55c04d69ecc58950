"""PPO (and any other SB3 algorithm) with one policy shared by all robots, through the project's
SB3 vector adapter; and the wrapper that turns a trained model back into a ``Policy``.

A run directory holds: ``model.zip``, ``vecnormalize.pkl`` (observation/reward statistics),
``config.json`` (the exact environment configuration and training arguments),
``learning_curve.csv`` / ``learning_curve.png``, ``checkpoints/`` and ``best/``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import EnclosingConfig, action_box, safe_repr
from ..policies.base import real_observation
from ..reporting import prepare_output_dir, write_rows_csv
from .task import EVAL_DEFAULTS, LEARNING_CURVE_COLUMNS, best_key, evaluation_config, learning_curve_row
from .torch_actor import ACTOR_FILE, check_actor_record, is_benchmarl

#: What a run directory holds (removed first when a run is repeated into the same directory).
RUN_FILES: tuple[str, ...] = ("model.zip", "vecnormalize.pkl", "config.json", "learning_curve.csv",
                              "learning_curve.png", "validation.csv", "checkpoints", "best")

#: Columns of ``validation.csv`` (a mixture's training-time evaluation, one row per condition).
VALIDATION_COLUMNS: tuple[str, ...] = ("timesteps", "condition", "episodes", "success", "success_fine",
                                       "median_convergence_time", "d0_exit_rate", "pair_below_5cm_rate")

#: PPO settings that learned in the prototype study (baselines/README.md).
PPO_DEFAULTS: dict[str, Any] = dict(
    n_steps=64, batch_size=2048, n_epochs=5, learning_rate=3e-4, gamma=0.99, gae_lambda=0.95,
    clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
)


# ---------------------------------------------------------------------- the learned Policy
@dataclass
class SB3Policy:
    """A trained SB3 model as a ``Policy``: observations in the training layout (any leading
    shape) → physical (v, ω). Observations are normalised with the saved VecNormalize
    statistics exactly as during training; the model's [−1, 1] output is scaled by the training
    ``action_scale`` (or the bounds). ``deterministic=True`` uses the distribution's mean."""

    model: Any
    obs_mean: np.ndarray
    obs_var: np.ndarray
    clip_obs: float
    epsilon: float
    action_scale: np.ndarray
    deterministic: bool = True
    _memory: Any = field(default=None, init=False, repr=False)
    _starts: np.ndarray | None = field(default=None, init=False, repr=False)

    @classmethod
    def from_model(cls, model: Any, vecnormalize: Any | None, config: EnclosingConfig,
                   deterministic: bool = True) -> SB3Policy:
        dim = model.observation_space.shape[0]
        if vecnormalize is not None and vecnormalize.norm_obs:
            rms = vecnormalize.obs_rms
            mean, var = np.array(rms.mean, np.float64), np.array(rms.var, np.float64)
            clip_obs, eps = float(vecnormalize.clip_obs), float(vecnormalize.epsilon)
        else:
            mean, var, clip_obs, eps = np.zeros(dim), np.ones(dim), math.inf, 0.0
        scale = np.array(action_box(config), np.float64)
        return cls(model, mean, var, clip_obs, eps, scale, deterministic)

    @classmethod
    def load(cls, run_dir: str | Path, model_file: str = "model.zip", deterministic: bool = True,
             device: str = "cpu") -> SB3Policy:
        """Load ``model.zip``, ``vecnormalize.pkl`` and ``config.json`` from a run directory (or its
        ``best/``, whose ``config.json`` is the run's, one level up). A config.json with
        ``"weights_from": DIR`` (relative to it) takes the network and normalisation from DIR: a
        controller that wraps another run's policy differently. ``ValueError`` if it is not one
        (``check_model_dir``, before SB3 is imported)."""
        import pickle

        meta = check_model_dir(run_dir, model_file)
        what = _not_a_model(run_dir)
        run_dir = _weights_dir(Path(run_dir), meta)
        algo = _algorithm_class(meta.get("algo", "PPO"))
        try:
            model = algo.load(run_dir / model_file, device=device)
            vn = None
            vn_path = run_dir / "vecnormalize.pkl"
            if vn_path.exists():
                with open(vn_path, "rb") as fh:
                    vn = pickle.load(fh)
        except Exception as err:  # noqa: BLE001 - a corrupt zip or pickle: the directory is not a model
            raise ValueError(f"{what}: {model_file} cannot be loaded ({type(err).__name__}: {err})") from None
        cfg = EnclosingConfig.from_dict(meta["env"])
        pol = cls.from_model(model, vn, cfg, deterministic)
        pol.vecnormalize = vn  # type: ignore[attr-defined]
        pol.train_config = cfg  # type: ignore[attr-defined]
        pol.run_meta = meta  # type: ignore[attr-defined]
        return pol

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        z = (np.asarray(obs, np.float64) - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Physical actions for ``obs`` (any leading shape). A recurrent model steps its memory
        once per call, per flattened robot; its memory restarts with ``reset`` or when the number
        of robots changes."""
        obs = real_observation(obs, self.obs_mean.shape[0], "observation (the model's training layout)")
        flat = obs.reshape(-1, obs.shape[-1])
        if self.recurrent:
            if self._memory is None or self._starts is None or self._starts.shape[0] != flat.shape[0]:
                self._memory, self._starts = None, np.ones(flat.shape[0], bool)
            a, self._memory = self.model.predict(self.normalize(flat), state=self._memory,
                                                 episode_start=self._starts, deterministic=self.deterministic)
            self._starts = np.zeros(flat.shape[0], bool)
        else:
            a, _ = self.model.predict(self.normalize(flat), deterministic=self.deterministic)
        phys = np.clip(np.asarray(a, np.float64), -1.0, 1.0) * self.action_scale
        return phys.reshape(obs.shape[:-1] + (2,))

    @property
    def recurrent(self) -> bool:
        """Whether the model keeps a memory between calls (sb3-contrib's recurrent policies)."""
        return hasattr(self.model.policy, "lstm_actor")

    def reset(self, rows: Any = None) -> None:
        """Clear the memory of every robot (``rows`` None) or of the flattened robots a boolean
        mask selects; a feed-forward model has none."""
        from ..policies._common import reset_mask

        robots = None if self._starts is None else int(self._starts.shape[0])
        mask = reset_mask(rows, robots, "SB3Policy")
        if mask is None or robots is None:
            self._memory, self._starts = None, None
        else:
            self._starts = self._starts | mask  # SB3 zeroes the memory of the slots marked as starts


#: The algorithms a run's ``"algo"`` may name: stable_baselines3's (its ``__all__``, 2.x), listed
#: so that a run directory is checked without importing SB3 (and torch).
SB3_ALGORITHMS: tuple[str, ...] = ("A2C", "DDPG", "PPO", "SAC", "TD3")  # continuous actions (not DQN)
#: sb3-contrib's algorithms a run may name (``RecurrentPPO``: an LSTM actor and critic).
CONTRIB_ALGORITHMS: tuple[str, ...] = ("RecurrentPPO",)
#: Every algorithm a run directory may name.
ALGORITHMS: tuple[str, ...] = SB3_ALGORITHMS + CONTRIB_ALGORITHMS
#: The wrappers a run's config.json may ask for, outermost last (see ``load_controller``).
WRAPPER_KEYS: tuple[str, ...] = ("safety_filter", "estimator")


def _not_a_model(run_dir: str | Path) -> str:
    return f"{str(run_dir)!r} is not a trained model (a run directory of `enclosing-env train`)"


def _config_file(run_dir: Path) -> Path:
    """The run's config.json: the directory's own, or its parent's for ``best/`` (which holds the
    model, the run the config)."""
    own = run_dir / "config.json"
    if not own.is_file() and (run_dir.parent / "config.json").is_file():
        return run_dir.parent / "config.json"
    return own


def _weights_dir(run_dir: Path, meta: dict[str, Any]) -> Path:
    """Where the network is: ``run_dir``, or ``"weights_from"`` relative to the config.json."""
    weights = meta.get("weights_from")  # a controller that reuses another run's network
    return run_dir if weights is None else (_config_file(run_dir).parent / weights).resolve()


def check_model_dir(run_dir: str | Path, model_file: str = "model.zip") -> dict[str, Any]:
    """The config.json of a trained-model directory, checked without importing SB3 or torch: a
    JSON object whose ``"env"`` is a valid ``EnclosingConfig`` record, ``"algo"`` (default PPO)
    one of ``SB3_ALGORITHMS``, ``"weights_from"`` (optional) a directory name, the wrappers'
    parameters (``WRAPPER_KEYS``) objects they accept, and ``model_file`` present where the
    network is. ``ValueError`` naming the directory and the offending field otherwise; the model
    file itself is only read by ``SB3Policy.load``."""
    what = _not_a_model(run_dir)
    if not Path(run_dir).is_dir():
        raise ValueError(f"{what}: no such directory")
    config_file = _config_file(Path(run_dir))
    if not config_file.is_file():
        raise ValueError(f"{what}: it has no config.json")
    try:
        meta = json.loads(config_file.read_text())
    except (OSError, ValueError) as err:  # unreadable, not UTF-8, not JSON
        raise ValueError(f"{what}: unreadable config.json ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{what}: config.json holds {type(meta).__name__}, expected an object")
    if "env" not in meta:
        raise ValueError(f"{what}: config.json has no \"env\" (the environment configuration)")
    env = meta["env"]
    if not isinstance(env, dict):
        raise ValueError(f"{what}: config.json has env={safe_repr(env)}, expected an object of EnclosingConfig "
                         "fields")
    try:
        cfg = EnclosingConfig.from_dict(env)
    except ValueError as err:
        raise ValueError(f"{what}: config.json has an invalid env ({err})") from None
    algo = meta.get("algo", "PPO")
    if is_benchmarl(algo):  # a BenchMARL actor (training.torch_actor): actor.pt, not model.zip
        check_actor_record(meta, what)
        model_file = ACTOR_FILE if model_file == "model.zip" else model_file
    elif not isinstance(algo, str) or algo not in ALGORITHMS:
        raise ValueError(f"{what}: config.json has algo={safe_repr(algo)}, expected one of {ALGORITHMS}")
    weights = meta.get("weights_from")
    if weights is not None and (not isinstance(weights, str) or not weights):
        raise ValueError(f"{what}: config.json has weights_from={safe_repr(weights)}, expected a directory name")
    model_dir = _weights_dir(Path(run_dir), meta)
    if not (model_dir / model_file).is_file():
        raise ValueError(f"{what}: {model_dir} has no {model_file}")
    _wrapped(_Unloaded(cfg), meta, str(run_dir))  # the wrappers' parameters, on a stand-in network
    return meta


class _Unloaded:
    """A stand-in for the network while the wrappers' parameters are checked (never asked to act)."""

    def __init__(self, config: EnclosingConfig) -> None:
        self.train_config = config

    def act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - check_model_dir never acts
        raise RuntimeError("the network is not loaded")


def _wrapped(ctrl: Any, meta: dict[str, Any], run_dir: str) -> Any:
    """``ctrl`` behind the wrappers ``meta`` asks for (``WRAPPER_KEYS``, innermost first), each with
    ``train_config`` and ``run_meta``. ``ValueError`` naming the directory for bad parameters."""
    from ..policies.onboard import Estimator, SafetyFilter

    builders = {"safety_filter": lambda inner, p: SafetyFilter(inner, inner.train_config, **p),
                "estimator": lambda inner, p: Estimator(inner, inner.train_config, **p)}
    for key in WRAPPER_KEYS:
        params = meta.get(key)
        if params is None:
            continue
        if not isinstance(params, dict):
            raise ValueError(f"{run_dir!r}: {key}={params!r} in config.json must be an object of "
                             "its parameters")
        try:
            wrapped = builders[key](ctrl, params)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{run_dir!r}: {key}={params!r} in config.json is invalid ({err})") from None
        wrapped.train_config = wrapped.config  # type: ignore[attr-defined]
        wrapped.run_meta = meta  # type: ignore[attr-defined]
        ctrl = wrapped
    return ctrl


def load_controller(run_dir: str | Path, deterministic: bool = True) -> Any:
    """The controller a run directory describes: its ``SB3Policy``, wrapped in the safety filter
    (``policies.onboard.SafetyFilter``) when its config.json has a ``"safety_filter"``
    object (the filter's parameters; ``{}`` for the defaults), and that in the onboard estimator
    (``policies.onboard.Estimator``, outermost) when it has an ``"estimator"`` object (the
    estimator's parameters). Either way the result has ``train_config`` (the configuration to
    evaluate it in: the filter's adds the nearest-robot group) and ``run_meta``. ``ValueError`` if
    it is not a trained model or the parameters are bad (``check_model_dir``: all of it is checked
    before SB3 is imported)."""
    pol = load_network(run_dir, deterministic=deterministic)
    return _wrapped(pol, pol.run_meta, str(run_dir))  # type: ignore[attr-defined]


def load_network(run_dir: str | Path, deterministic: bool = True) -> Any:
    """The bare network of a model directory: its ``SB3Policy``, or for a BenchMARL run
    (``"algo": "benchmarl:…"``) its ``training.torch_actor.TorchActorPolicy`` (deterministic only)."""
    if not is_benchmarl(check_model_dir(run_dir).get("algo")):
        return SB3Policy.load(run_dir, deterministic=deterministic)
    if not deterministic:
        raise ValueError(f"deterministic={deterministic!r} is invalid for {str(run_dir)!r}: a BenchMARL actor is "
                         "loaded with its deterministic action only")
    from .torch_actor import TorchActorPolicy

    return TorchActorPolicy.load(run_dir)


def check_held_out(meta: dict[str, Any], seed: int, what: str = "--seed") -> None:
    """Refuse test starts that a model's training or selection may have drawn.

    Runs made since the random streams have splits train on "train" and select on "validation",
    so any test seed is held out by construction. A model trained before (no ``train_split`` in
    its config.json) drew from the bare seeds — its training seed and evaluation seed index the
    very streams of the test split — so those seeds are refused for it.
    """
    if "train_split" in meta:
        return
    used = {int(meta[k]) for k in ("seed", "eval_seed") if isinstance(meta.get(k), int)}
    if int(seed) in used:
        raise ValueError(f"{what} {seed} is not held out for this model: it was trained before the random streams "
                         f"had splits, with seeds {sorted(used)}, whose episodes are the test episodes of the same "
                         "seeds; choose another seed")


def _algorithm_class(name: str) -> Any:
    if not isinstance(name, str) or name not in ALGORITHMS:  # "common" is a module of SB3, not an algorithm
        raise ValueError(f"algo={name!r} is not an SB3 algorithm (one of {', '.join(ALGORITHMS)})")
    if name in CONTRIB_ALGORITHMS:
        try:
            import sb3_contrib
        except ImportError:  # pragma: no cover - the rl extra installs it
            raise ValueError(f"algo={name!r} needs sb3-contrib (pip install -e .[rl])") from None
        return getattr(sb3_contrib, name)
    import stable_baselines3 as sb3

    return getattr(sb3, name)


def _is_recurrent(algo: str) -> bool:
    return algo == "RecurrentPPO"


# ---------------------------------------------------------------------- callbacks
def _callbacks(run_dir: Path, eval_cfgs: list[tuple[str, EnclosingConfig]], eval_episodes: int, eval_seed: int,
               eval_freq: int, checkpoint_freq: int, total: int, progress: bool, slots: int,
               estimator: Any = None, algo: str = "PPO") -> list[Any]:
    """``eval_cfgs``: (condition, configuration) pairs; with more than one, ``eval_episodes`` are
    shared among them (at least 10 each), the learning curve pools their episodes and
    ``validation.csv`` holds one row per condition. ``estimator``: ``EstimatorParams`` to evaluate
    the model behind (as it trains). ``algo``: the algorithm's name, the progress bar's label."""
    from stable_baselines3.common.callbacks import BaseCallback

    from ..evaluation import evaluate, summarize

    class LearningCurve(BaseCallback):
        """Every ``eval_freq`` steps: run the project's evaluation on a fixed seed (same starts
        every time), log success and convergence time, keep the best model by success."""

        def __init__(self) -> None:
            super().__init__()
            self.rows: list[dict[str, float]] = []
            self.val_rows: list[dict[str, Any]] = []
            self.best = (-1.0, -1.0, -math.inf)
            self.t0 = time.perf_counter()
            self.next_eval = 0

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _evaluate(self) -> None:
            vn = self.model.get_vec_normalize_env()
            pol: Any = SB3Policy.from_model(self.model, vn, self.training_env_config)
            if estimator is not None:
                from ..policies.onboard import Estimator
                pol = Estimator(pol, self.training_env_config, estimator)
            per = eval_episodes if len(eval_cfgs) == 1 else max(10, -(-eval_episodes // len(eval_cfgs)))
            pooled: dict[str, list[np.ndarray]] = {}
            for name, cfg in eval_cfgs:
                cols = evaluate(pol, cfg, per, seed=eval_seed, batch_size=per, split="validation").columns
                for k, v in cols.items():
                    pooled.setdefault(k, []).append(np.asarray(v))
                if len(eval_cfgs) > 1:
                    s = summarize(cols)
                    self.val_rows.append({
                        "timesteps": int(self.num_timesteps), "condition": name, "episodes": per,
                        "success": s["success_rate"], "success_fine": s["success_rate_fine"],
                        "median_convergence_time": s["convergence_time_median"],
                        "d0_exit_rate": s["d0_exit_rate"], "pair_below_5cm_rate": s.get("pair_below_5cm_rate", np.nan)})
            if self.val_rows:
                write_rows_csv(self.val_rows, run_dir / "validation.csv", VALIDATION_COLUMNS)
            buf = self.model.ep_info_buffer
            ep_rew = float(np.mean([e["r"] for e in buf])) if buf else float("nan")
            row = learning_curve_row(self.num_timesteps, time.perf_counter() - self.t0, ep_rew,
                                     summarize({k: np.concatenate(v) for k, v in pooled.items()}))
            self.rows.append(row)
            for k, v in row.items():
                self.logger.record(f"eval/{k}", v)
            write_rows_csv(self.rows, run_dir / "learning_curve.csv", LEARNING_CURVE_COLUMNS)
            key = best_key(row, coarse_first=len(eval_cfgs) > 1)
            if key > self.best:
                self.best = key
                (run_dir / "best").mkdir(exist_ok=True)
                self.model.save(run_dir / "best" / "model.zip")
                if vn is not None:
                    vn.save(str(run_dir / "best" / "vecnormalize.pkl"))

        def _on_step(self) -> bool:
            if eval_freq > 0 and self.num_timesteps >= self.next_eval:  # 0: only the final evaluation
                self.next_eval = self.num_timesteps + eval_freq
                self._evaluate()
            return True

        def _on_training_end(self) -> None:
            self._evaluate()

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit="step", unit_scale=True, desc=algo, smoothing=0.05)

        def _on_step(self) -> bool:
            self.bar.n = min(self.num_timesteps, total)
            self.bar.refresh() if self.n_calls % 50 == 0 else None
            return True

        def _on_training_end(self) -> None:
            self.bar.n = min(self.num_timesteps, total)
            self.bar.close()

    from stable_baselines3.common.callbacks import CheckpointCallback

    cbs: list[Any] = [LearningCurve()]
    if checkpoint_freq > 0:
        # SB3 counts a checkpoint period in vector steps (one per ``slots`` agent-steps)
        cbs.append(CheckpointCallback(save_freq=max(1, checkpoint_freq // slots),
                                      save_path=str(run_dir / "checkpoints"),
                                      name_prefix="model", save_vecnormalize=True))
    if progress:
        cbs.append(Progress())
    return cbs


# ---------------------------------------------------------------------- training
#: Constructor arguments that ``train`` sets itself (each has its own parameter or option).
_TRAIN_SETS = ("self", "policy", "env", "seed", "verbose", "device", "policy_kwargs", "tensorboard_log",
               "_init_setup_model")


def check_algo_kwargs(algo_cls: Any, algo_kwargs: dict[str, Any] | None) -> None:
    """Refuse ``algo_kwargs`` keys that ``algo_cls``'s constructor does not take (read from its
    signature: no model is built) or that ``train`` sets itself. ``ValueError`` naming them."""
    keys = list(algo_kwargs or {})
    own = [k for k in keys if k in _TRAIN_SETS]
    if own:
        raise ValueError(f"algo_kwargs={algo_kwargs!r} is invalid: train sets {', '.join(map(repr, own))} itself "
                         "(seed, tensorboard_log and the network have their own arguments)")
    import inspect

    params = inspect.signature(algo_cls.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    unknown = [k for k in keys if k not in params]
    if unknown:
        allowed = sorted(k for k in params if k not in _TRAIN_SETS)
        raise ValueError(f"algo_kwargs={algo_kwargs!r} is invalid: {algo_cls.__name__} takes no argument "
                         f"{', '.join(map(repr, unknown))} (its arguments: {', '.join(allowed)})")


def train(config: EnclosingConfig, out_dir: str | Path, *, total_timesteps: int, n_envs: int = 32,
          seed: int = 0, algo: str = "PPO", algo_kwargs: dict[str, Any] | None = None,
          eval_episodes: int = EVAL_DEFAULTS["eval_episodes"], eval_seed: int = EVAL_DEFAULTS["eval_seed"],
          eval_freq: int = EVAL_DEFAULTS["eval_freq"], eval_max_time: float = EVAL_DEFAULTS["eval_max_time"],
          checkpoint_freq: int = 2_000_000, tensorboard: str | None = None,
          progress: bool = True, torch_threads: int = 1, net_arch: tuple[int, ...] = (64, 64),
          log_std_init: float = -0.5, lr_schedule: str = "linear",
          conditions: Sequence[str] | str | None = None,
          eval_conditions: Sequence[str] | str | None = None, init_model: str | Path | None = None,
          estimator: dict[str, Any] | None = None, command_scale: tuple[float, float] | None = None,
          lstm_hidden: int = 64) -> Path:
    """Train an SB3 algorithm with parameter sharing; returns the run directory.

    ``total_timesteps`` counts agent-steps (one per robot per environment step), as SB3 counts
    slots. Evaluation during training uses seed ``eval_seed`` (disjoint from test seeds).
    ``conditions``: a mixture of world-model conditions (``training.mixture``: names, "a,b,c" or
    a mixture name) — the environments are split into one group per condition, and the
    training-time evaluation shares its episodes among ``eval_conditions`` (default: the same
    conditions; validation split). ``init_model``: a run directory whose weights and
    normalisation statistics start this run (fine-tuning; ``warm_start``). ``estimator``: the
    parameters of ``policies.onboard.Estimator`` (``{}``: its defaults) — the learner trains
    behind it (``training.estimated.EstimatedVecEnv``), its evaluations run behind it, and the
    run's config.json records them so that ``load_controller`` puts the model behind it too.
    ``command_scale`` (with ``estimator``): the environments' action box (v, ω) for the real
    command, when it must exceed the learner's ``config.action_scale`` (the estimator's speed-up
    around a moving target); the learner's actions keep ``config.action_scale``.
    ``algo="RecurrentPPO"`` (sb3-contrib): an LSTM of ``lstm_hidden`` units before the actor's and
    the critic's ``net_arch`` layers; it reads observations one instant at a time and keeps its own
    memory, so it can learn to filter noisy readings (the policy's ``reset`` clears the memory).
    """
    import torch
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from ..vector import EnclosingVecEnv
    from .mixture import MixtureVecEnv, condition_config, describe, mixture_config, parse_conditions

    torch.set_num_threads(torch_threads)
    conds = parse_conditions(conditions) if conditions is not None else None
    if conds is not None:
        if n_envs < len(conds):
            raise ValueError(f"n_envs={n_envs} is invalid: a mixture of {len(conds)} conditions needs at least "
                             f"{len(conds)} environments")
        config = mixture_config(config, conds)
    val = None if eval_conditions is None else parse_conditions(eval_conditions)
    if val is not None:
        if conds is None:
            raise ValueError("eval_conditions needs conditions (a mixture to train on)")
        config = mixture_config(config, conds + val)
    algo_cls = _algorithm_class(algo)  # before touching the run directory: a typo costs nothing
    check_algo_kwargs(algo_cls, algo_kwargs)
    est_params = None
    if estimator is not None:
        from dataclasses import asdict

        from ..policies.onboard import EstimatorParams
        est_params = EstimatorParams.of(estimator)
    if command_scale is not None:
        if est_params is None:
            raise ValueError(f"command_scale={command_scale!r} needs estimator (the command is the estimator's)")
        # the environments' configuration; a bad box fails here, before anything is written
        env_cfg = config.replace(action_scale=command_scale)
        command_scale = env_cfg.action_scale
    else:
        env_cfg = config
    if _is_recurrent(algo) and (isinstance(lstm_hidden, bool) or not isinstance(lstm_hidden, int) or lstm_hidden < 1):
        raise ValueError(f"lstm_hidden={lstm_hidden!r} is invalid: must be an integer >= 1")
    source = SB3Policy.load(init_model) if init_model is not None else None  # a bad directory fails here
    run_dir = prepare_output_dir(out_dir, RUN_FILES)
    kwargs = dict(PPO_DEFAULTS) if algo in ("PPO", "RecurrentPPO") else {}
    kwargs.update(algo_kwargs or {})
    lr = float(kwargs.pop("learning_rate", 3e-4))
    kwargs["learning_rate"] = (lambda p: lr * p) if lr_schedule == "linear" else lr
    policy_kwargs: dict[str, Any] = {"net_arch": list(net_arch)}
    if algo in ("PPO", "A2C", "RecurrentPPO"):
        policy_kwargs.update(activation_fn=torch.nn.Tanh, log_std_init=log_std_init)
    if _is_recurrent(algo):
        policy_kwargs.update(lstm_hidden_size=int(lstm_hidden), n_lstm_layers=1)
    meta = {
        "algo": algo, "env": config.to_dict(), "total_timesteps": total_timesteps, "n_envs": n_envs,
        "seed": seed, "algo_kwargs": {**kwargs, "learning_rate": lr, "lr_schedule": lr_schedule},
        "net_arch": list(net_arch), "log_std_init": log_std_init, "eval_seed": eval_seed,
        **({"lstm_hidden": int(lstm_hidden)} if _is_recurrent(algo) else {}),
        "eval_episodes": eval_episodes, "eval_max_time": eval_max_time,
        # the random-stream families (core.streams): no test seed can replay these episodes
        "train_split": "train", "eval_split": "validation",
    }
    if init_model is not None:
        meta["init_model"] = str(init_model)
    if est_params is not None:
        meta["estimator"] = asdict(est_params)
    if command_scale is not None:
        meta["command_scale"] = list(command_scale)
    if conds is not None:
        sizes = [len(a) for a in np.array_split(np.arange(n_envs), len(conds))]
        meta["conditions"] = describe(conds, sizes)
        meta["eval_conditions"] = list(dict.fromkeys(val or conds))
    (run_dir / "config.json").write_text(json.dumps(meta, indent=2, default=str))

    venv = (EnclosingVecEnv(env_cfg, num_envs=n_envs, seed=seed) if conds is None
            else MixtureVecEnv(env_cfg, conds, num_envs=n_envs, seed=seed))
    if est_params is not None:
        from .estimated import EstimatedVecEnv
        venv = EstimatedVecEnv(venv, config, est_params, command_scale)
    venv = VecMonitor(venv)
    venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=kwargs.get("gamma", 0.99))
    policy = "MlpLstmPolicy" if _is_recurrent(algo) else "MlpPolicy"
    model = algo_cls(policy, venv, seed=seed, verbose=0, device="cpu", policy_kwargs=policy_kwargs,
                     tensorboard_log=tensorboard, **kwargs)
    if source is not None:
        warm_start(model, venv, source, config)
    eval_cfg = evaluation_config(config, init="in_range", max_time=eval_max_time)
    eval_cfgs = ([("train", eval_cfg)] if conds is None else
                 [(c, condition_config(eval_cfg, c, config.obs_extras)) for c in dict.fromkeys(val or conds)])
    cbs = _callbacks(run_dir, eval_cfgs, eval_episodes, eval_seed, eval_freq, checkpoint_freq,
                     total_timesteps, progress, venv.num_envs, est_params, algo=algo)
    cbs[0].training_env_config = config
    model.learn(total_timesteps=total_timesteps, callback=cbs, tb_log_name=run_dir.name)
    model.save(run_dir / "model.zip")
    venv.save(str(run_dir / "vecnormalize.pkl"))
    plot_learning_curve(run_dir / "learning_curve.csv", run_dir / "learning_curve.png")
    venv.close()
    return run_dir


def warm_start(model: Any, venv: Any, source: SB3Policy, config: EnclosingConfig) -> None:
    """Start ``model`` (and the ``VecNormalize`` ``venv``) from a trained policy: its weights and
    observation/return statistics. The new observation layout may add fields to the source's
    (e.g. the rates and age of a world-model mixture): their first-layer weights start at 0, so
    the warm-started policy acts exactly as the source at first. ``ValueError`` when the source
    reads a field the new layout lacks, or the networks differ in shape."""
    import torch

    from ..core.observation import layout_for

    src_cfg = source.train_config  # type: ignore[attr-defined]
    old, new = layout_for(src_cfg), layout_for(config)
    missing = [f for f in old.fields if f not in new.fields]
    if missing:
        raise ValueError(f"init_model reads observation fields {missing} that this run's layout lacks")
    for name in ("dt", "action_scale", "action_mode"):
        if getattr(src_cfg, name) != getattr(config, name):
            raise ValueError(f"init_model was trained with {name}={getattr(src_cfg, name)!r}, this run has "
                             f"{getattr(config, name)!r}")
    idx = torch.as_tensor([new[f] for f in old.fields])
    src_state = source.model.policy.state_dict()
    state = model.policy.state_dict()
    for key, value in src_state.items():
        if key not in state:
            raise ValueError(f"init_model's network has {key!r}, which this run's network lacks")
        target = state[key]
        if key.endswith("net.0.weight") and value.shape[1] == old.dim and target.shape[1] == new.dim \
                and value.shape[0] == target.shape[0]:
            w = torch.zeros_like(target)
            w[:, idx] = value
            state[key] = w
        elif value.shape == target.shape:
            state[key] = value.clone()
        else:
            raise ValueError(f"init_model's {key} has shape {tuple(value.shape)}, this run's {tuple(target.shape)} "
                             "(give the same --net-arch)")
    model.policy.load_state_dict(state)
    rms = venv.obs_rms
    sel = idx.numpy()
    rms.mean[sel] = source.obs_mean
    rms.var[sel] = source.obs_var
    src_vn = getattr(source, "vecnormalize", None)
    if src_vn is not None:
        rms.count = float(src_vn.obs_rms.count)
        venv.ret_rms = src_vn.ret_rms


def plot_learning_curve(csv_path: str | Path, png_path: str | Path, title: str | None = None) -> Path:
    """Success (tol 0.05 and 0.01) and median convergence time against agent-steps."""
    from ..render.stats import plot_learning_curves

    return plot_learning_curves({title or Path(csv_path).parent.name: csv_path}, png_path)
