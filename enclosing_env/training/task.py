"""The RL task, whatever the learning library: the one definition both backends (SB3, RLlib) train
and are judged on.

* ``RL_ENV_DEFAULTS`` and ``REWARDS``: the environment a learner trains in (control period, episode
  length, starts, learner features, reward, action scaling);
* ``training_config``: that environment with overrides; reward-weight overrides apply on top of
  the *named* reward, the same for every backend;
* ``evaluation_config``: the environment in which a learned policy is evaluated;
* ``EVAL_DEFAULTS``, ``learning_curve_row`` and ``best_key``: the training-time evaluation, its
  row of ``learning_curve.csv`` and the rule that picks the "best" checkpoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from ..core.config import EnclosingConfig, RewardWeights

#: RL-friendly defaults (checked on this project's env; see baselines/README.md): control period
#: 0.1 s, 40 s episodes, learner features, actions scaled to v ∈ [−3, 3] m/s, ω ∈ [−5, 5] rad/s,
#: starts both in D0 and in a 30 m square. The reward is ``REWARDS[DEFAULT_REWARD]``.
RL_ENV_DEFAULTS: dict[str, Any] = dict(
    dt=0.1, max_time=40.0, obs_mode="rl", action_mode="normalized", action_scale=(3.0, 5.0),
    init="mixed",
)

#: Named rewards: "rl" (shaping for learners), "rl_safe" (plus proximity and Z0 penalties),
#: "default" (the environment's own weights).
REWARDS: dict[str, Callable[[], RewardWeights]] = {
    "rl": RewardWeights.rl, "rl_safe": RewardWeights.rl_safe, "default": RewardWeights,
}
DEFAULT_REWARD = "rl"

#: The training-time evaluation: episodes, seed (disjoint from test seeds), episode length (s),
#: period (agent-steps).
EVAL_DEFAULTS: dict[str, Any] = dict(eval_episodes=100, eval_seed=10_000, eval_max_time=60.0, eval_freq=500_000)

#: Columns of ``learning_curve.csv``, the same for every backend.
LEARNING_CURVE_COLUMNS: tuple[str, ...] = (
    "timesteps", "wall_s", "ep_rew_mean", "success", "success_fine", "median_convergence_time",
    "median_convergence_time_fine", "final_spacing_error", "d0_exit_rate",
)


def reward_weights(reward: str = DEFAULT_REWARD, overrides: Mapping[str, float] | None = None) -> RewardWeights:
    """The named reward's weights, with some weights changed (``overrides``: name → value)."""
    if reward not in REWARDS:
        raise ValueError(f"reward={reward!r} is invalid: must be one of {sorted(REWARDS)}")
    base = REWARDS[reward]()
    if not overrides:
        return base
    if not isinstance(overrides, Mapping):
        raise ValueError(f"reward weight overrides {overrides!r} are invalid: must be a dict name -> weight")
    return EnclosingConfig(reward_weights={**base.__dict__, **overrides}).reward_weights


def task_defaults(reward: str = DEFAULT_REWARD) -> dict[str, Any]:
    """``RL_ENV_DEFAULTS`` with the named reward: the fields a training command starts from."""
    return {**RL_ENV_DEFAULTS, "reward_weights": reward_weights(reward)}


def training_config(reward: str = DEFAULT_REWARD, **overrides: Any) -> EnclosingConfig:
    """The environment configuration for training: ``RL_ENV_DEFAULTS`` with overrides.

    ``reward`` names the base weights (``REWARDS``); a ``reward_weights`` override given as a dict
    changes only the weights it names, on top of that base; given as ``RewardWeights`` it
    replaces them.
    """
    rw = overrides.pop("reward_weights", None)
    weights = rw if isinstance(rw, RewardWeights) else reward_weights(reward, rw)
    return EnclosingConfig.from_kwargs(**{**RL_ENV_DEFAULTS, **overrides, "reward_weights": weights})


def evaluation_config(train_cfg: EnclosingConfig, **overrides: Any) -> EnclosingConfig:
    """The configuration in which a learned policy is evaluated: the training one with physical
    actions (a ``Policy`` returns physical (v, ω)); overrides for init, n_agents, max_time…"""
    base: dict[str, Any] = dict(action_mode="physical", action_scale=None)
    if "n_agents" in overrides and train_cfg.init in ("paper", "given"):
        base["init"] = "in_range"
    return train_cfg.replace(**{**base, **overrides})


def learning_curve_row(timesteps: int, wall_s: float, ep_rew_mean: float,
                       summary: Mapping[str, float]) -> dict[str, Any]:
    """One row of ``learning_curve.csv`` from a training-time evaluation's ``summarize`` result."""
    return {
        "timesteps": int(timesteps), "wall_s": round(float(wall_s), 2), "ep_rew_mean": float(ep_rew_mean),
        "success": summary["success_rate"], "success_fine": summary["success_rate_fine"],
        "median_convergence_time": summary["convergence_time_median"],
        "median_convergence_time_fine": summary["convergence_time_median_fine"],
        "final_spacing_error": summary["final_spacing_error_mean"],
        "d0_exit_rate": summary["d0_exit_rate"],
    }


def best_key(row: Mapping[str, Any], coarse_first: bool = False) -> tuple[float, float, float]:
    """Order of learning-curve rows for keeping the best model: highest success at the fine
    tolerance, then at the coarse one, then the fastest median convergence (fine).
    ``coarse_first`` (training over a mixture of world models, where noise and a moving target
    make the fine tolerance unreachable in some conditions): the coarse tolerance first."""
    conv = row["median_convergence_time_fine"]
    t = -(conv if not math.isnan(conv) else math.inf)
    if coarse_first:
        return (row["success"], row["success_fine"], t)
    return (row["success_fine"], row["success"], t)


def learned_summary(row: Mapping[str, Any]) -> str:
    """What training learned, in one line, from the last learning-curve row."""
    def f(v: float) -> str:
        return "–" if v is None or math.isnan(v) else f"{v:.3g} s"

    return (f"after {int(row['timesteps']):,} agent-steps: success {row['success']:.1%} at tol, "
            f"{row['success_fine']:.1%} at tol_fine; median convergence {f(row['median_convergence_time'])} / "
            f"{f(row['median_convergence_time_fine'])}; final spacing error {row['final_spacing_error']:.3g} rad; "
            f"episodes leaving D0 {row['d0_exit_rate']:.1%}")
