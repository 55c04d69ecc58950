"""``enclosing-env train``'s algorithms: the names it accepts and the arguments it passes on."""

from __future__ import annotations

import pytest

sb3 = pytest.importorskip("stable_baselines3")

from enclosing_env.training.sb3 import (  # noqa: E402
    SB3_ALGORITHMS,  # noqa: E402
    check_algo_kwargs,
    train,
)
from enclosing_env.training.task import training_config  # noqa: E402


def test_the_known_algorithms_are_sb3s_for_continuous_actions() -> None:
    from stable_baselines3.common.base_class import BaseAlgorithm

    exported = {n for n in sb3.__all__ if isinstance(getattr(sb3, n), type) and issubclass(getattr(sb3, n),
                                                                                             BaseAlgorithm)}
    assert set(SB3_ALGORITHMS) == exported - {"DQN"}  # DQN acts in a discrete action space only


def test_algo_kwargs_are_checked_against_each_algorithms_own_constructor() -> None:
    check_algo_kwargs(sb3.SAC, {"buffer_size": 10, "learning_rate": 1e-3})
    check_algo_kwargs(sb3.PPO, {"n_epochs": 2})
    with pytest.raises(ValueError, match="PPO takes no argument 'buffer_size'"):
        check_algo_kwargs(sb3.PPO, {"buffer_size": 10})
    with pytest.raises(ValueError, match="train sets 'policy_kwargs' itself"):
        check_algo_kwargs(sb3.PPO, {"policy_kwargs": {}})


def test_a_bad_algo_kwarg_writes_nothing(tmp_path) -> None:
    with pytest.raises(ValueError, match="takes no argument 'warp'"):
        train(training_config(max_time=1.0, n_agents=2), tmp_path / "run", total_timesteps=10, algo="SAC",
              algo_kwargs={"warp": 1})
    assert not (tmp_path / "run").exists()


def test_the_progress_bar_is_labelled_with_the_algorithm(tmp_path, capsys) -> None:
    train(training_config(max_time=0.5, n_agents=2), tmp_path / "sac", total_timesteps=8, n_envs=1, algo="SAC",
          algo_kwargs={"learning_starts": 100, "buffer_size": 100}, eval_episodes=1, eval_freq=0,
          eval_max_time=0.5, checkpoint_freq=0, progress=True)
    err = capsys.readouterr().err
    assert "SAC:" in err and "PPO" not in err
