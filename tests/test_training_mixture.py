"""Training over the world models: the mixture VecEnv, the condition names, warm starts."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from enclosing_env.cli import main  # noqa: E402
from enclosing_env.core.config import PRESETS  # noqa: E402
from enclosing_env.core.observation import layout_for  # noqa: E402
from enclosing_env.training.mixture import (  # noqa: E402
    MIXTURES,
    TRAIN_CONDITIONS,
    MixtureVecEnv,
    condition_config,
    group_seed,
    parse_conditions,
)
from enclosing_env.training.sb3 import SB3Policy, train, warm_start  # noqa: E402
from enclosing_env.training.task import training_config  # noqa: E402

TINY = dict(max_time=3.0, n_agents=3)


def test_every_condition_preset_but_realistic_is_a_training_condition():
    for name in ("noisy", "dropout", "moving", "actuators", "failures", "stall"):
        assert TRAIN_CONDITIONS[name] == dict(PRESETS[name])
    assert "realistic" not in TRAIN_CONDITIONS  # its delay is test-only (experiments.protocol)
    for mix in MIXTURES.values():
        assert set(mix) <= set(TRAIN_CONDITIONS)


def test_parse_conditions_names_lists_and_errors():
    assert parse_conditions("noisy, moving") == ("noisy", "moving")
    assert parse_conditions("world") == MIXTURES["world"]
    assert parse_conditions(["ideal", "stall"]) == ("ideal", "stall")
    with pytest.raises(ValueError, match=r"'nosiy' is unknown.*'noisy'"):
        parse_conditions("ideal,nosiy")
    with pytest.raises(ValueError, match="invalid"):
        parse_conditions("ideal,,noisy")


def test_mixture_groups_layout_and_world_models():
    cfg = training_config(**TINY)
    v = MixtureVecEnv(cfg, ["ideal", "noisy_strong", "moving", "dropout"], num_envs=6, seed=3)
    assert v.group_sizes == (2, 2, 1, 1) and v.num_envs == 6 * 3
    assert v.config.obs_extras == ("rates", "age")  # the union, in the canonical order
    for e in v.envs:
        assert layout_for(e.config) == layout_for(v.config)
    assert v.envs[1].config.sensor_noise.d == 0.03
    assert v.envs[2].config.target_motion.kind == "constant"
    assert v.envs[0].config.ideal and not v.envs[3].config.ideal
    assert [v.group_of(k) for k in (0, 5, 6, 11, 12, 15, 17)] == [0, 0, 1, 1, 2, 3, 3]
    obs = v.reset()
    assert obs.shape == (18, layout_for(v.config).dim)


def test_groups_of_other_team_sizes_and_periods_have_their_own_slots_and_episode_lengths():
    cfg = training_config(**TINY)
    v = MixtureVecEnv(cfg, ["ideal", "team_4", "team_8", "period_012"], num_envs=4, seed=0)
    assert [e.config.n_agents for e in v.envs] == [3, 4, 8, 3]
    assert [e.config.dt for e in v.envs] == [0.1, 0.1, 0.1, 0.12]
    assert v.num_envs == 3 + 4 + 8 + 3 and [v.group_of(k) for k in (2, 3, 7, 15, 17)] == [0, 1, 2, 3, 3]
    v.reset()
    ends = np.zeros(v.num_envs, int)
    for k in range(1, 31):
        _, _, done, _ = v.step(np.zeros((v.num_envs, 2)))
        ends[done & (ends == 0)] = k
    # 3 s episodes: 30 steps at 0.1 s, 25 at 0.12 s
    assert set(ends[:15]) == {30} and set(ends[15:]) == {25}
    assert set(MIXTURES["protocol_train"]) <= set(MIXTURES["broad"])


def test_mixture_is_deterministic_and_groups_differ():
    cfg = training_config(**TINY)

    def roll(seed):
        v = MixtureVecEnv(cfg, ["ideal", "ideal"], num_envs=2, seed=seed)
        out = [v.reset()]
        a = np.full((v.num_envs, 2), 0.3, np.float32)
        for _ in range(40):  # past one episode end (auto-reset)
            o, r, d, _ = v.step(a)
            out += [o, r[:, None], d[:, None]]
        return np.concatenate([x.reshape(len(x), -1) for x in out], axis=1)

    a, b = roll(5), roll(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:3], a[3:])  # two groups of the same condition: different episodes
    assert not np.array_equal(roll(6), a)
    assert group_seed(5, 1) != group_seed(5, 0) != group_seed(6, 0)


def test_mixture_refuses_too_few_environments():
    with pytest.raises(ValueError, match="needs at least 3 environments"):
        MixtureVecEnv(training_config(**TINY), ["ideal", "noisy", "moving"], num_envs=2)


def test_failed_slots_end_and_the_rest_go_on():
    cfg = training_config(max_time=3.0, n_agents=3)  # shorter than the presets' 20-30 s failure time
    v = MixtureVecEnv(cfg, ["ideal", "failures"], num_envs=2, seed=0)
    assert v.envs[1].config.failures.time == (1.0, 1.5)  # moved into the episode
    v.reset()
    ended = np.zeros(v.num_envs, int)
    for _ in range(20):  # 2 s: the failure has happened, the time limit (3 s) not yet
        _, _, d, infos = v.step(np.zeros((v.num_envs, 2)))
        ended += d
        assert all(infos[k].get("failed") for k in np.flatnonzero(d))
    assert ended[:3].sum() == 0 and ended[3:].sum() == 1


def test_training_under_every_condition_runs_and_records_them(tmp_path):
    conds = list(TRAIN_CONDITIONS)  # every family at once: one group each
    cfg = training_config(n_agents=3, max_time=4.0)
    run = train(cfg, tmp_path / "mix", total_timesteps=2000, n_envs=len(conds), seed=0, conditions=conds,
                eval_conditions="ideal,noisy,failures", algo_kwargs={"n_steps": 16, "batch_size": 64, "n_epochs": 1},
                eval_episodes=2, eval_freq=0, eval_max_time=3.0, checkpoint_freq=0, progress=False)
    meta = json.loads((run / "config.json").read_text())
    assert [g["condition"] for g in meta["conditions"]] == conds
    assert sum(g["envs"] for g in meta["conditions"]) == len(conds)
    assert meta["eval_conditions"] == ["ideal", "noisy", "failures"]
    assert meta["train_split"] == "train" and meta["eval_split"] == "validation"
    assert set(meta["env"]["obs_extras"]) == {"rates", "age"}
    rows = (run / "validation.csv").read_text().splitlines()
    assert [r.split(",")[1] for r in rows[1:]] == ["ideal", "noisy", "failures"]
    pol = SB3Policy.load(run)
    assert pol.act(np.zeros((2, 3, layout_for(pol.train_config).dim))).shape == (2, 3, 2)


def test_warm_start_acts_as_the_source_with_new_fields(tmp_path):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    cfg = training_config(**TINY)
    src_run = train(cfg, tmp_path / "src", total_timesteps=600, n_envs=2, seed=0,
                    algo_kwargs={"n_steps": 16, "batch_size": 32, "n_epochs": 1}, eval_episodes=1, eval_freq=0,
                    eval_max_time=2.0, checkpoint_freq=0, progress=False)
    src = SB3Policy.load(src_run)
    v = MixtureVecEnv(cfg, ["moving", "dropout"], num_envs=2, seed=1)
    vn = VecNormalize(VecMonitor(v))
    m = PPO("MlpPolicy", vn, device="cpu", policy_kwargs=dict(net_arch=[64, 64], activation_fn=torch.nn.Tanh))
    warm_start(m, vn, src, v.config)
    new = SB3Policy.from_model(m, vn, v.config)
    obs = v.reset() + np.random.default_rng(0).normal(size=(6, layout_for(v.config).dim)).astype(np.float32)
    old, lay = layout_for(src.train_config), layout_for(v.config)
    np.testing.assert_allclose(new.act(obs), src.act(obs[:, [lay[f] for f in old.fields]]), atol=1e-5)
    with pytest.raises(ValueError, match="dt="):
        warm_start(m, vn, src, v.config.replace(dt=0.05))


def test_train_command_conditions_errors(tmp_path, capsys):
    assert main(["train", "--conditions", "noisy,bogus", "--out", str(tmp_path / "x")]) == 2
    assert "'bogus' is unknown" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["train", "--eval-conditions", "noisy", "--out", str(tmp_path / "y")]) == 2
    assert "needs --conditions" in capsys.readouterr().err
    assert main(["train", "--list-conditions"]) == 0
    out = capsys.readouterr().out
    assert "noisy_strong" in out and "mixture world" in out


def test_a_bad_action_in_a_later_group_steps_no_group():
    v = MixtureVecEnv(training_config(max_time=3.0, n_agents=3), ["ideal", "noisy"], num_envs=2, seed=0)
    v.reset()
    a = np.zeros((v.num_envs, 2))
    a[-1, 0] = np.nan  # slot 5: the second group's
    with pytest.raises(ValueError, match="slot 5"):
        v.step(a)
    assert [e.sim.steps for e in v.envs] == [0, 0]  # the first group did not step ahead
    with pytest.raises(ValueError, match="contains a boolean"):
        v.step([[0.0, 0.0]] * 5 + [[True, 0.0]])
    assert [e.sim.steps for e in v.envs] == [0, 0]


def test_a_failure_window_the_episode_only_partly_covers_is_moved_into_it():
    cfg = training_config(max_time=25.0, n_agents=3)  # the presets' 20-30 s window ends after the episode
    assert condition_config(cfg, "failures").failures.time == (25.0 / 3.0, 12.5)
    assert condition_config(training_config(max_time=40.0, n_agents=3), "failures").failures.time == (20.0, 30.0)
