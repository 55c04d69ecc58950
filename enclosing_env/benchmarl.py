"""A BenchMARL task over the native TorchRL env (optional extra ``benchmarl``).

BenchMARL's task registry (``benchmarl.environments.tasks``) is a fixed list, populated at import
from its own yaml files, so a task cannot be registered from outside; BenchMARL's Python API takes
any ``Task`` enum, though, and that is what this module provides: ``EnclosingTask.ENCLOSING``
(its ``TaskClass`` builds ``EnclosingTorchRLEnv`` with ``num_envs`` as the batch size, one group
``"robots"``, the global ``"state"`` for MAPPO's centralised critic).

One command runs MAPPO, IPPO or MASAC (``experiment``'s docstring has the off-policy settings)::

    # measured on one core (torch threads 1): MAPPO 1.3 s per 12,800-frame iteration with 4 epochs
    # of 1024-frame minibatches, 1.7 s with 6 epochs of 512 (2 M frames = 10 M agent-steps in about
    # 4.5 min); MASAC about 1 s per 800-frame iteration of 100 updates
    python -m enclosing_env.benchmarl --algorithm mappo --frames 320000 --n-envs 32 --seed 0 \
        --minibatch-iters 6 --minibatch-size 512 --algo-set scale_mapping=biased_softplus_0.5 \
        --algo-set lmbda=0.95 --checkpoint-every 64000 --out runs/benchmarl_mappo
    python -m enclosing_env.benchmarl --algorithm masac --frames 280000 --out runs/benchmarl_masac

Validation curves, selection and a model directory that needs no BenchMARL are
``enclosing_env.training.benchmarl_train``'s (same options, plus ``--validate-every``).
``--eval-episodes N`` scores the final policy on held-out *test* starts: that is for reporting,
never for choosing.

(``--set FIELD=VALUE`` sets an ``EnclosingConfig`` field; values are read as Python literals.)
From Python::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from enclosing_env.benchmarl import EnclosingTask

    task = EnclosingTask.ENCLOSING.get_task({"max_time": 20.0})   # EnclosingConfig fields
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()
"""

from __future__ import annotations

import argparse
import ast
import copy
from collections.abc import Callable
from typing import Any

import numpy as np
from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase

from .actions import ActionScaler
from .core.config import EnclosingConfig, RewardWeights
from .core.validation import int_at_least
from .torchrl import GROUP, EnclosingTorchRLEnv

#: The project's RL task (``enclosing_env.training.task.training_config()``: dt 0.1 s, 40 s episodes,
#: ``obs_mode="rl"``, mixed starts, shaped reward ``RewardWeights.rl()``), as task-config fields;
#: a test keeps the two equal.
RL_TASK: dict[str, Any] = {"dt": 0.1, "max_time": 40.0, "obs_mode": "rl", "action_mode": "normalized",
                           "action_scale": (3.0, 5.0), "init": "mixed", "reward_weights": RewardWeights.rl()}
#: Task-config keys that are not ``EnclosingConfig`` fields.
TASK_OPTIONS = ("split", "info", "reward_scale", "critic_state")


class EnclosingClass(TaskClass):
    """BenchMARL's view of ``EnclosingTorchRLEnv``; ``config`` holds ``EnclosingConfig`` fields
    (and optionally ``split``, ``info``, ``reward_scale``: rewards multiplied by it for the
    learner, through TorchRL's ``RewardScaling``, the logged returns being the scaled ones; and
    ``critic_state``: False hides the global ``"state"`` from BenchMARL, so that MAPPO's
    centralised critic reads every robot's local observation instead)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("the enclosing task has continuous actions only")
        config = copy.deepcopy(self.config)
        split = config.pop("split", "train")
        config.pop("reward_scale", None)
        config.pop("critic_state", None)
        return lambda: EnclosingTorchRLEnv(batch_size=num_envs, seed=seed, device=device, split=split, **config)

    def supports_continuous_actions(self) -> bool:
        return True

    def get_env_transforms(self, env: EnvBase) -> list[Any]:
        scale = self.config.get("reward_scale")
        if scale is None:
            return []
        from torchrl.envs import RewardScaling

        return [RewardScaling(loc=0.0, scale=float(scale), in_keys=[(GROUP, "reward")])]

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(env.config.n_steps)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {GROUP: [f"robot_{i}" for i in range(env.n)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite({GROUP: Composite({"observation": spec[GROUP, "observation"].clone()},
                                           shape=spec[GROUP].shape)})

    def info_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched
        if (GROUP, "info") not in spec.keys(True):
            return None
        return Composite({GROUP: Composite({"info": spec[GROUP, "info"].clone()}, shape=spec[GROUP].shape)})

    def state_spec(self, env: EnvBase) -> Composite | None:
        if not self.config.get("critic_state", True):
            return None
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def log_info(batch: Any) -> dict[str, float]:
        """The team's success at episode ends (formation holds at tol), as BenchMARL extra logs."""
        key = ("next", "info", "formation_holds")
        if key not in batch.keys(True):
            return {}
        done = batch.get(("next", "done"))[..., 0]
        if not done.any():
            return {}
        holds = batch.get(key)[done].float()
        return {"enclosing/success": float(holds.mean()),
                "enclosing/spacing_error": float(batch.get(("next", "info", "spacing_error"))[done].mean())}

    @staticmethod
    def env_name() -> str:
        return "enclosing"


class EnclosingTask(Task):
    """The enclosing task for BenchMARL (``EnclosingTask.ENCLOSING.get_task(config_dict)``)."""

    ENCLOSING = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        return EnclosingClass

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        return self.associated_class()(name=self.name, config=dict(config or {}))


#: BenchMARL's off-policy ExperimentConfig fields for MASAC on this task, chosen for one CPU core
#: (docstring of ``experiment``); ``experiment``'s arguments override them.
OFF_POLICY_DEFAULTS: dict[str, Any] = dict(steps_per_batch=25, optimizer_steps=100, train_batch_size=256,
                                           memory_size=200_000, init_random_frames=3_200, lr=3e-4)
ALGORITHMS: tuple[str, ...] = ("mappo", "ippo", "masac")
ON_POLICY: tuple[str, ...] = ("mappo", "ippo")


def check_options(algorithm: str, **off_policy: Any) -> dict[str, Any]:
    """The off-policy settings (``OFF_POLICY_DEFAULTS`` with the given ones) after checking the
    algorithm's name and that off-policy options are not given to an on-policy algorithm."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm={algorithm!r} is invalid: must be one of {sorted(ALGORITHMS)}")
    given = {k: v for k, v in off_policy.items() if v is not None}
    unknown = sorted(set(given) - set(OFF_POLICY_DEFAULTS))
    if unknown:
        raise ValueError(f"{unknown} are not off-policy options (those are {sorted(OFF_POLICY_DEFAULTS)})")
    if algorithm in ON_POLICY and given:
        raise ValueError(f"{sorted(given)} are off-policy options; {algorithm} is on-policy (minibatch_iters, "
                         "minibatch_size)")
    return {**OFF_POLICY_DEFAULTS, **given}


def experiment(algorithm: str = "mappo", task_config: dict[str, Any] | None = None, *, frames: int = 1_000_000,
               n_envs: int = 32, frames_per_batch: int | None = None, seed: int = 0, out: str | None = None,
               evaluation_interval: int | None = None, evaluation_episodes: int = 32, lr: float | None = None,
               minibatch_iters: int = 4, minibatch_size: int = 1024, loggers: tuple[str, ...] = ("csv",),
               model_cells: tuple[int, ...] = (64, 64), checkpoint_interval: int = 0,
               algorithm_overrides: dict[str, Any] | None = None, optimizer_steps: int | None = None,
               train_batch_size: int | None = None, memory_size: int | None = None,
               init_random_frames: int | None = None, callbacks: list[Any] | None = None) -> Any:
    """A BenchMARL ``Experiment`` of MAPPO, IPPO or MASAC on the enclosing task (CPU).

    ``frames`` count environment steps × ``n_envs`` (BenchMARL's frames; × n robots for
    agent-steps). On-policy (MAPPO, IPPO): one batch is ``frames_per_batch`` (default
    ``n_envs`` × the episode's steps), trained ``minibatch_iters`` epochs in minibatches of
    ``minibatch_size`` frames; ``lr`` default 3e-4.

    Off-policy (MASAC; ``OFF_POLICY_DEFAULTS``): each iteration collects ``frames_per_batch``
    (default ``n_envs`` × 25 steps: 800 frames = 4,000 agent-steps, a quarter of an episode,
    so the replay data stays fresh while an iteration's update cost stays small) into a replay
    buffer of ``memory_size`` frames (200k: the last 6 episodes of all 32 environments, 1 M
    agent-steps), then runs ``optimizer_steps`` (100) gradient steps on ``train_batch_size``
    (256) frames drawn from it — one update per 8 frames (40 agent-steps), what one core
    sustains at about a third of the time in updates. ``init_random_frames`` (3,200) of uniform
    random actions prefill the buffer; ``lr`` default 3e-4, target networks soft-updated
    (BenchMARL's polyak τ 0.005).

    ``callbacks``: BenchMARL callbacks, e.g. ``ValidationCurve``.
    """
    from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    algos = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}
    off = check_options(algorithm, optimizer_steps=optimizer_steps, train_batch_size=train_batch_size,
                        memory_size=memory_size, init_random_frames=init_random_frames)
    on_policy = algorithm in ON_POLICY
    critic_state = (task_config or {}).get("critic_state", True)
    if not isinstance(critic_state, bool):
        raise ValueError(f"critic_state={critic_state!r} is invalid: must be True (MAPPO's critic reads the global "
                         "state) or False (it reads every robot's observation)")
    task = EnclosingTask.ENCLOSING.get_task(task_config or {})
    probe = EnclosingTorchRLEnv(batch_size=1, info=False, **{k: v for k, v in (task_config or {}).items()
                                                           if k not in TASK_OPTIONS})
    steps = int(probe.config.n_steps)
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_frames = int(frames)
    default_batch = n_envs * (steps if on_policy else min(steps, off["steps_per_batch"]))
    batch = int(frames_per_batch or default_batch)
    if on_policy:
        cfg.on_policy_n_envs_per_worker = int(n_envs)
        cfg.on_policy_collected_frames_per_batch = batch
        cfg.on_policy_n_minibatch_iters = int(minibatch_iters)
        cfg.on_policy_minibatch_size = int(min(minibatch_size, batch))
    else:
        cfg.off_policy_n_envs_per_worker = int(n_envs)
        cfg.off_policy_collected_frames_per_batch = batch
        cfg.off_policy_n_optimizer_steps = int(off["optimizer_steps"])
        cfg.off_policy_train_batch_size = int(off["train_batch_size"])
        cfg.off_policy_memory_size = int(off["memory_size"])
        cfg.off_policy_init_random_frames = int(off["init_random_frames"])
    if checkpoint_interval < 0 or checkpoint_interval % batch:  # BenchMARL's own check comes after out/ exists
        raise ValueError(f"checkpoint_interval={checkpoint_interval!r} is invalid: must be 0 (only at the end) or a "
                         f"multiple of the frames per batch, {batch} (frames_per_batch, by default n_envs x "
                         f"{steps if on_policy else off['steps_per_batch']} steps)")
    cfg.lr = float(lr if lr is not None else (3e-4 if on_policy else off["lr"]))
    cfg.evaluation_episodes = int(evaluation_episodes)
    cfg.evaluation_interval = int(evaluation_interval or batch * 10)
    cfg.render = False
    cfg.loggers = list(loggers)
    cfg.create_json = "csv" in loggers
    if out is not None:
        import os

        os.makedirs(out, exist_ok=True)
    cfg.save_folder = out
    cfg.checkpoint_at_end = out is not None
    cfg.checkpoint_interval = int(checkpoint_interval) if out is not None else 0
    cfg.keep_checkpoints_num = 100
    model = MlpConfig.get_from_yaml()
    model.num_cells = list(model_cells)
    algo = algos[algorithm].get_from_yaml()
    for key, value in (algorithm_overrides or {}).items():  # e.g. scale_mapping, lmbda, entropy_coef
        if not hasattr(algo, key):
            raise ValueError(f"{algorithm} has no option {key!r}")
        setattr(algo, key, value)
    return Experiment(task=task, algorithm_config=algo, model_config=model, critic_model_config=copy.deepcopy(model),
                      seed=seed, config=cfg, callbacks=callbacks)


class TorchPolicy:
    """A trained BenchMARL / TorchRL policy as a project ``Policy`` (``act(obs) -> physical (v, ω)``),
    deterministic (the distribution's mode), for ``enclosing_env.evaluation.evaluate``."""

    def __init__(self, module: Any, config: EnclosingConfig) -> None:
        self.module, self.config = module, config
        self._scaler = ActionScaler(config)

    def act(self, obs: np.ndarray) -> np.ndarray:
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        o = np.asarray(obs, dtype=np.float32)
        lead = o.shape[:-2]
        flat = torch.from_numpy(o.reshape(-1, *o.shape[-2:]))
        td = TensorDict({GROUP: TensorDict({"observation": flat}, batch_size=flat.shape[:2])},
                        batch_size=flat.shape[:1])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            a = self.module(td).get((GROUP, "action")).numpy().astype(np.float64)
        physical, _ = self._scaler.to_physical(a)
        return physical.reshape(*lead, *physical.shape[-2:])


def evaluate_experiment(exp: Any, episodes: int = 200, seed: int = 0, split: str = "test") -> dict[str, float]:
    """The project's evaluation (``evaluate`` + ``summarize``: success over the final window at tol
    and tol_fine, convergence, safety) of a BenchMARL experiment's policy on ``split`` starts
    (default: the held-out test starts, seed 0), in the task's configuration."""
    from .evaluation import evaluate, summarize

    train_cfg = train_config(exp)
    cfg = train_cfg.replace(max_time=60.0, init="in_range")  # the tables' episodes: 60 s, starts in D0
    policy = TorchPolicy(exp.policy, train_cfg)
    return summarize(evaluate(policy, cfg, episodes, seed=seed, split=split, batch_size=episodes))


def train_config(exp: Any) -> EnclosingConfig:
    """The ``EnclosingConfig`` an experiment trains in."""
    fields = {k: v for k, v in exp.task.config.items() if k not in TASK_OPTIONS}
    return EnclosingTorchRLEnv(batch_size=1, info=False, **fields).config


def actor_state(exp: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """(state dict of the actor MLP as a plain ``torch.nn.Sequential``, its ``"actor"`` record) of
    a BenchMARL experiment's policy, copied (``training.torch_actor`` rebuilds it without BenchMARL).
    ``ValueError`` for a policy that is not one shared MLP with a TanhNormal head."""
    import torch
    from torchrl.modules import TanhNormal

    state = {k: v for k, v in exp.policy.state_dict().items()  # (it also holds torch.Size metadata)
             if torch.is_tensor(v) and k.endswith((".weight", ".bias"))}
    prefixes = {k.rsplit(".params.", 1)[0] for k in state if ".params." in k}
    if len(prefixes) != 1:
        raise ValueError(f"the policy has {len(prefixes)} parameter sets ({sorted(prefixes)}); expected one shared "
                         "actor MLP")
    (prefix,) = prefixes
    net = {k[len(prefix) + len(".params."):]: v.detach().clone() for k, v in state.items()
           if k.startswith(prefix + ".params.")}
    if any(v.dim() != (2 if k.endswith("weight") else 1) for k, v in net.items()):
        raise ValueError("the actor's parameters have an agent axis: only a shared policy (share_policy_params) "
                         "is exported")
    heads = [m for m in exp.policy.modules() if getattr(m, "distribution_class", None) is not None]
    if len(heads) != 1 or heads[0].distribution_class is not TanhNormal:
        raise ValueError("the policy's head is not one TanhNormal (use_tanh_normal=True)")
    kw = heads[0].distribution_kwargs
    if kw.get("tanh_loc", False):
        raise ValueError("the policy's TanhNormal has tanh_loc=True, which the exported actor does not map")
    low, high = (torch.as_tensor(kw[k]).reshape(-1, 2)[0].tolist() for k in ("low", "high"))
    weights = sorted((k for k in net if k.endswith(".weight")), key=lambda k: int(k.split(".")[0]))
    activation = exp.model_config.activation_class.__name__.lower()
    record = {"obs_dim": int(net[weights[0]].shape[1]), "hidden": [int(net[k].shape[0]) for k in weights[:-1]],
              "activation": activation, "low": low, "high": high, "head": "tanh_normal"}
    return net, record


def _assignments(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


class _Parser(argparse.ArgumentParser):
    """Usage errors in one line, as ``enclosing-env``'s (the usage is in ``--help``)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parser(prog: str = "python -m enclosing_env.benchmarl") -> argparse.ArgumentParser:
    """The command's options (``training.benchmarl_train`` adds the validation and export ones)."""
    ap = _Parser(prog=prog, description="BenchMARL MAPPO / IPPO / MASAC on the enclosing task (native TorchRL env)")
    ap.add_argument("--algorithm", choices=ALGORITHMS, default="mappo")
    ap.add_argument("--frames", type=int, default=1_000_000, help="environment frames (env steps × B)")
    ap.add_argument("--n-envs", type=int, default=32, help="environments per collection batch (B)")
    ap.add_argument("--frames-per-batch", type=int, default=None,
                    help="default: n_envs × episode steps (on-policy), n_envs × 25 (off-policy)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=None, help="default 3e-4")
    ap.add_argument("--threads", type=int_at_least(1), default=1, help="torch threads")
    ap.add_argument("--out", type=str, default=None, help="BenchMARL's save folder (csv logs, checkpoint)")
    ap.add_argument("--task", choices=("default", "rl"), default="rl",
                    help="rl: the project's RL task (RL_TASK, as `enclosing-env train`); default: EnclosingConfig()")
    ap.add_argument("--reward-scale", type=float, default=0.1, help="rewards × this for the learner")
    ap.add_argument("--minibatch-iters", type=int, default=4, help="PPO epochs per collected batch")
    ap.add_argument("--minibatch-size", type=int, default=1024, help="PPO minibatch (frames)")
    ap.add_argument("--optimizer-steps", type=int_at_least(1), default=None, help="MASAC: updates per batch (100)")
    ap.add_argument("--train-batch-size", type=int_at_least(1), default=None, help="MASAC: frames per update (256)")
    ap.add_argument("--memory-size", type=int_at_least(1), default=None, help="MASAC: replay frames (200000)")
    ap.add_argument("--init-random-frames", type=int_at_least(0), default=None,
                    help="MASAC: random-action frames first (3200)")
    ap.add_argument("--model-cells", type=str, default="64,64", help="hidden layers of actor and critic, e.g. 64,64")
    ap.add_argument("--checkpoint-every", type=int_at_least(0), default=0,
                    help="frames between checkpoints, a multiple of the frames per batch (0: at the end)")
    ap.add_argument("--algo-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a BenchMARL algorithm option (repeatable), e.g. --algo-set lmbda=0.95")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="an EnclosingConfig field (repeatable), e.g. --set max_time=20")
    return ap


def task_and_options(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """(task config, ``experiment`` keyword arguments) of parsed options; sets torch's threads.
    ``ValueError`` for a bad ``--model-cells``."""
    import torch

    torch.set_num_threads(args.threads)
    fields: dict[str, Any] = dict(RL_TASK) if args.task == "rl" else {}
    fields["reward_scale"] = args.reward_scale
    fields.update(_assignments(args.set))
    try:
        cells = tuple(int(c) for c in args.model_cells.split(","))
    except ValueError:
        raise ValueError(f"--model-cells {args.model_cells!r} is invalid: must be integers, e.g. 64,64") from None
    kwargs = dict(n_envs=args.n_envs, frames_per_batch=args.frames_per_batch, lr=args.lr, model_cells=cells,
                  checkpoint_interval=args.checkpoint_every, minibatch_iters=args.minibatch_iters,
                  minibatch_size=args.minibatch_size, algorithm_overrides=_assignments(args.algo_set),
                  optimizer_steps=args.optimizer_steps, train_batch_size=args.train_batch_size,
                  memory_size=args.memory_size, init_random_frames=args.init_random_frames)
    return fields, kwargs


def main(argv: list[str] | None = None) -> None:
    ap = parser()
    ap.add_argument("--eval-episodes", type=int, default=0,
                    help="after training, evaluate on this many held-out test starts (seed 0) and print it")
    args = ap.parse_args(argv)
    try:  # a bad value is one line, as argparse's own errors, before anything is written
        fields, kwargs = task_and_options(args)
        exp = experiment(args.algorithm, fields, frames=args.frames, seed=args.seed, out=args.out, **kwargs)
    except ValueError as err:
        ap.exit(2, f"{ap.prog}: error: {err}\n")
    exp.run()
    if args.eval_episodes:
        summary = evaluate_experiment(exp, args.eval_episodes)
        print({k: summary[k] for k in ("success_rate", "success_rate_fine", "convergence_time_median")})


if __name__ == "__main__":
    # run the importable module's main, so that BenchMARL pickles (config.pkl) name
    # enclosing_env.benchmarl's classes, not __main__'s, and checkpoints reload anywhere
    from enclosing_env.benchmarl import main as _main

    _main()
