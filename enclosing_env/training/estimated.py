"""Training behind the onboard estimator: an SB3 ``VecEnvWrapper`` that puts
``policies.onboard.Estimator`` between the environment and the learner.

``EstimatedVecEnv(venv, config, params)`` wraps a parameter-sharing VecEnv (one slot per robot,
``vector.EnclosingVecEnv`` or ``training.mixture.MixtureVecEnv``) whose observations have
``config``'s layout and whose actions are normalised by ``config.action_scale``. The learner sees
what the estimator would show a controller, and its action is read as the estimator's inner
action: the wrapper turns it into the real command exactly as ``Estimator.act`` does at
evaluation, so a policy trained here and run as ``Estimator(policy, config, params)`` meets the
same observations.

* The dead reckoning moves by the command as the environment applies it: normalised actions are
  clipped to [−1, 1], so the estimator's ``bound`` is the environment's action scale here.
* ``command_scale``: the action scale of ``venv`` (its configuration's ``action_scale``) when it
  differs from the learner's (``config.action_scale``). The learner's action keeps its box, the
  real command may then leave it: the estimator's speed-up around a moving target commands about
  3.5× the orbit speed, which the learner's box (3 m/s for the committed policies) would clip.
* A slot whose episode ended restarts its estimates; its ``terminal_observation`` (SB3 bootstraps
  truncated episodes from it) is what the estimator would have shown at that instant.

The rest of the SB3 stack (``VecMonitor``, ``VecNormalize``) wraps this one.
"""

from __future__ import annotations

import copy

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvStepReturn, VecEnvWrapper

from ..core.config import EnclosingConfig, action_box
from ..policies.onboard import Estimator, EstimatorParams


class _NoInner:
    def act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - never called: the learner acts
        raise RuntimeError("EstimatedVecEnv's estimator has no inner controller")


class EstimatedVecEnv(VecEnvWrapper):
    """``venv`` seen through the estimator (module docstring)."""

    def __init__(self, venv: VecEnv, config: EnclosingConfig, params: EstimatorParams | None = None,
                 command_scale: tuple[float, float] | None = None) -> None:
        super().__init__(venv)
        self.estimator = Estimator(_NoInner(), config, params)
        scale = np.array(action_box(config), dtype=np.float64)
        self._scale = scale
        if command_scale is None:
            self._command = scale
        else:
            if config.action_mode != "normalized":
                raise ValueError(f"command_scale={command_scale!r} needs action_mode='normalized', not "
                                 f"{config.action_mode!r}")
            try:  # the configuration's own check of an action box (a pair within (0, v̄] × (0, ω̄])
                box = config.replace(action_scale=command_scale).action_scale
            except (TypeError, ValueError) as err:
                raise ValueError(f"command_scale={command_scale!r} is invalid ({err})") from None
            self._command = np.array(box, dtype=np.float64)
        inner = getattr(venv, "config", None)  # EnclosingVecEnv and MixtureVecEnv hold theirs
        if isinstance(inner, EnclosingConfig) and inner.action_mode == "normalized":
            box = action_box(inner)
            if box != tuple(self._command.tolist()):
                raise ValueError(f"the wrapped environment's action_scale={box!r} is not the command's "
                                 f"{tuple(self._command.tolist())!r} (give command_scale= the environment's)")
        if config.action_mode == "normalized":
            self.estimator.bound = self._command
        self._ctx: tuple[np.ndarray, ...] | None = None

    def _show(self, obs: np.ndarray) -> np.ndarray:
        shown, self._ctx = self.estimator.observe(obs)
        return shown.astype(np.float32)

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self.estimator.reset()
        return self._show(obs)

    def step_async(self, actions: np.ndarray) -> None:
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0) * self._scale
        real = self.estimator.command(a, self._ctx)
        self.venv.step_async(real / self._command)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rew, dones, infos = self.venv.step_wait()
        done = np.asarray(dones, dtype=bool)
        if done.any():
            last = np.array(obs, copy=True)
            for k in np.flatnonzero(done):
                last[k] = infos[k]["terminal_observation"]
            shown, _ = copy.deepcopy(self.estimator).observe(last)  # that instant, without committing it
            for k in np.flatnonzero(done):
                infos[k]["terminal_observation"] = shown[k].astype(np.float32)
            self.estimator.reset(done)
        return self._show(obs), rew, dones, infos

    def get_estimator(self) -> Estimator:
        return self.estimator
