"""Rendering: viewer (rgb_array / human without a display), lazy matplotlib, plots, GIF export,
policy specs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

import enclosing_env
from enclosing_env.cli import main as cli_main
from enclosing_env.core.config import EnclosingConfig
from enclosing_env.core.sim import BatchSim
from enclosing_env.policies.registry import RandomPolicy, ZeroPolicy, make_policy
from enclosing_env.render.recording import Recorder, Rollout, record_rollout
from enclosing_env.render.style import REGION_LABELS, robot_colors, wedges_vertices

NO_DISPLAY_WARNING = "cannot open a window"


@pytest.fixture
def headless(monkeypatch: pytest.MonkeyPatch) -> None:
    """Human mode must never open a window during the tests, even on a desktop."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def _run_py(code: str, env_update: dict[str, str | None], timeout: float = 90.0) -> subprocess.Popen:
    env = dict(os.environ)
    for k, v in env_update.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    env.pop("MPLBACKEND", None)
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 90.0) -> str:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("subprocess hung")
    assert proc.returncode == 0, f"stdout:\n{out}\nstderr:\n{err}"
    return out


# ---------------------------------------------------------------------- PettingZoo's render_test
@pytest.mark.filterwarnings(f"ignore:.*{NO_DISPLAY_WARNING}:UserWarning")
@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # pettingzoo.test imports its old API
def test_pettingzoo_render_test(headless: None) -> None:
    from pettingzoo.test import render_test

    render_test(lambda render_mode=None: enclosing_env.env(render_mode=render_mode, n_agents=3, max_cycles=40))


# ---------------------------------------------------------------------- rgb_array
def test_rgb_array_shape_dtype_and_pixels_follow_the_robots() -> None:
    env = enclosing_env.parallel_env(render_mode="rgb_array", n_agents=4)
    env.reset(seed=1)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3
    assert f0.shape == (640, 640, 3)
    assert np.array_equal(f0, env.render("ignored positional argument (RLlib)"))  # same state, same frame
    for _ in range(5):
        env.step({a: np.array([env.config.v_max, 0.0]) for a in env.agents})
    f1 = env.render()
    assert f1.shape == f0.shape
    assert (f1 != f0).any(axis=2).sum() > 200  # robots moved and left trails: many pixels changed
    env.close()
    env.close()  # idempotent


def test_viewer_size_labels_and_limits_hysteresis() -> None:
    from enclosing_env.render.viewer import Viewer

    cfg = EnclosingConfig(n_agents=5)
    sim = BatchSim(cfg)
    sim.reset(seed=0)
    v = Viewer(cfg, size=(320, 240), show_regions=True, show_psi=True)
    state = sim.state[0]
    plain = Viewer(cfg, size=(320, 240)).draw(state, sim.measurements, 0.0)
    img = v.draw(state, sim.measurements, 0.0, regions=np.array([0, 1, 2, 3, 5]))
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert (img != plain).any()  # labels drawn
    texts = [t.get_text() for t in v._labels if t.get_visible()]
    assert len(texts) == 5 and texts[0].startswith("S ") and texts[4].startswith("OUT")

    # Far robot: the view grows at once; a small move keeps the limits; coming back shrinks slowly.
    v2 = Viewer(cfg, size=(200, 200))
    far = state.copy()
    far[0, :2] = (40.0, 0.0)
    v2.draw(state, time=0.0)
    small = v2.ax.get_xlim()
    v2.draw(far, time=0.1)
    big = v2.ax.get_xlim()
    assert big[1] > 40.0 > small[1]
    far[0, 0] = 39.0
    v2.draw(far, time=0.2)
    assert v2.ax.get_xlim() == big
    v2.draw(state, time=0.3)
    assert small[1] < v2.ax.get_xlim()[1] < big[1] and v2.ax.get_xlim()[1] > 0.95 * big[1]
    for k in range(200):
        v2.draw(state, time=0.4 + 0.1 * k)
    assert v2.ax.get_xlim()[1] < 0.5 * big[1]
    # every robot stays in view, always
    xl, yl = v2.ax.get_xlim(), v2.ax.get_ylim()
    assert np.all((state[:, 0] > xl[0]) & (state[:, 0] < xl[1]) & (state[:, 1] > yl[0]) & (state[:, 1] < yl[1]))
    with pytest.raises(ValueError, match="state has shape"):
        v2.draw(state[:3], time=1e3)
    with pytest.raises(ValueError, match="mode"):
        Viewer(cfg, mode="ansi")


def test_wedges_point_along_heading() -> None:
    s = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, np.pi / 2]])
    w = wedges_vertices(s, 1.0)
    assert w.shape == (2, 4, 2)
    np.testing.assert_allclose(w[0, 0], [2.0, 2.0])          # tip ahead along +x
    np.testing.assert_allclose(w[1, 0], [0.0, 1.0], atol=1e-12)  # tip ahead along +y
    assert len(set(robot_colors(12))) == 12 and robot_colors(3) == robot_colors(5)[:3]


# ---------------------------------------------------------------------- human mode, lazy import
def test_human_without_display_warns_once_and_never_hangs() -> None:
    code = """
        import warnings, numpy as np
        warnings.simplefilter("always")
        import enclosing_env
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            for _ in range(2):
                env = enclosing_env.parallel_env(render_mode="human", n_agents=3, max_cycles=5)
                env.reset(seed=0)
                assert env.render() is None
                while env.agents:
                    env.step({a: np.array([1.0, 0.5]) for a in env.agents})
                env.close()
        msgs = [str(x.message) for x in w if issubclass(x.category, UserWarning) and "{msg}" in str(x.message)]
        print(len(msgs))
        print(msgs[0] if msgs else "")
    """.replace("{msg}", NO_DISPLAY_WARNING)
    # No display at all, and a display that cannot be reached (Tk fails to connect): both fall back.
    procs = [_run_py(code, {"DISPLAY": None, "WAYLAND_DISPLAY": None}),
             _run_py(code, {"DISPLAY": ":987", "WAYLAND_DISPLAY": None})]
    for p in procs:
        lines = _finish(p).splitlines()
        assert lines[0] == "1", lines
        assert "rgb_array" in lines[1]  # the warning says what to do instead


def test_render_mode_none_never_imports_matplotlib() -> None:
    code = """
        import sys, numpy as np
        import enclosing_env
        from enclosing_env import render, cli
        from enclosing_env.render import recording, style
        from enclosing_env.policies import registry
        cli.build_parser()  # every subcommand module, including `render`, is imported here
        env = enclosing_env.parallel_env(n_agents=3)
        env.reset(seed=0)
        for _ in range(5):
            env.step({a: np.array([1.0, 0.1]) for a in env.agents})
        recording.record_rollout(registry.make_policy("random", env.config), env.config, max_time=0.5)
        env.close()
        print(sorted(m for m in sys.modules if m.split(".")[0] == "matplotlib"))
    """
    assert _finish(_run_py(code, {})).strip() == "[]"


# ---------------------------------------------------------------------- recording and plots
def _synthetic(T: int = 60, n: int = 3) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 6.0, T)
    ang = -0.5 * t[:, None] + 2 * np.pi * np.arange(n) / n
    states = np.stack([3 * np.cos(ang), 3 * np.sin(ang), ang - np.pi / 2], axis=-1)
    return dict(
        times=t, states=states, y_e=np.exp(-t)[:, None] * rng.normal(size=(1, n)),
        theta_e=((3 * t[:, None] + np.arange(n)) % (2 * np.pi)) - np.pi,
        psi_minus=np.full((T, n), 2 * np.pi / n) + 0.1 * np.exp(-t)[:, None],
        actions=rng.normal(size=(T, n, 2)), regions=np.clip(rng.integers(-1, 6, size=(T, n)), -1, 5),
    )


def test_plots_from_synthetic_arrays(tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    from enclosing_env.render import plots

    d = _synthetic()
    cfg = EnclosingConfig(n_agents=3)
    figs = [
        plots.plot_y_e(d["times"], d["y_e"]),
        plots.plot_theta_e(d["times"], d["theta_e"]),
        plots.plot_psi_minus(d["times"], d["psi_minus"], valid=d["psi_minus"] > 0),
        plots.plot_inputs(d["times"], d["actions"], config=cfg),
        plots.plot_regions(d["times"], d["regions"]),
        plots.plot_trajectories(d["states"], times=d["times"], t=3.0, config=cfg),
    ]
    assert all(isinstance(f, Figure) for f in figs)
    # 2π/n reference line is drawn on the ψ⁻ plot
    assert any(np.allclose(line.get_ydata(), 2 * np.pi / 3) for line in figs[2].axes[0].get_lines())
    # side by side: two snapshots in one figure, drawn into given axes
    fig, axs = plots.new_figure(1, 2, figsize=(7, 3.5))
    assert plots.plot_trajectories(d["states"], times=d["times"], t=1.0, config=cfg, ax=axs[0]) is fig
    plots.plot_trajectories(d["states"], times=d["times"], t=5.0, config=cfg, ax=axs[1], legend=False)
    assert axs[0].get_xlim() == axs[1].get_xlim()  # shared scale by default
    paths = plots.save_figures({"y_e": figs[0], "pair": fig}, tmp_path)
    assert all(p.stat().st_size > 1000 for p in paths)
    with pytest.raises(ValueError, match="y_e has shape"):
        plots.plot_y_e(d["times"][:-1], d["y_e"])


def test_record_rollout_and_paper_figures(tmp_path: Path) -> None:
    from enclosing_env.render import plots

    cfg = EnclosingConfig(n_agents=3, max_cycles=20, action_mode="normalized")
    policy = RandomPolicy(cfg, seed=3)
    policy.modes = lambda obs: np.zeros(obs.shape[:-1], dtype=int)  # type: ignore[attr-defined]
    r = record_rollout(policy, cfg, seed=5, every=3)
    assert len(r) == 20 // 3 + 2 and r.times[-1] == pytest.approx(20 * cfg.dt)  # 0, 3, …, 18, 20
    assert r.states.shape == (len(r), 3, 3) and r.actions.shape == (len(r), 3, 2)
    assert np.abs(r.actions[..., 0]).max() > 1.0  # physical units even in a normalized config
    assert r.regions is not None and (r.regions == 0).all()
    full = record_rollout(ZeroPolicy(cfg), cfg, seed=5, regions=False)
    assert len(full) == 21 and full.regions is None
    np.testing.assert_allclose(full.states, full.states[:1].repeat(21, axis=0))  # zero policy: nothing moves
    r.save(tmp_path / "r.npz")
    back = Rollout.load(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.states, r.states)
    assert back.config == r.config
    figs = plots.paper_figures(r, snapshot_times=(0.3, 1.0))
    assert set(figs) == {"trajectories", "y_e", "theta_e", "psi_minus", "inputs", "regions"}
    with pytest.raises(ValueError):
        Recorder().rollout()


# ---------------------------------------------------------------------- animation and CLI
def test_cli_writes_gif_with_expected_frames(tmp_path: Path) -> None:
    from PIL import Image

    out, still = tmp_path / "run.gif", tmp_path / "last.png"
    # default config: dt = 0.05, 1 s = 20 steps; every 3 → steps 0, 3, …, 18 and the last, 20
    rc = cli_main(["render", "--policy", "random", "--n-agents", "3", "--max-time", "1", "--every", "3",
                   "--size", "128", "--fps", "10", "--out", str(out), "--still", str(still), "--quiet", "--psi"])
    assert rc == 0
    with Image.open(out) as im:
        assert im.n_frames == 8 and im.size == (128, 128)
        assert im.info["duration"] == 100
    with Image.open(still) as im:
        assert im.size == (128, 128)


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not on PATH")
def test_cli_writes_mp4_when_ffmpeg_exists(tmp_path: Path) -> None:
    out = tmp_path / "run.mp4"
    assert cli_main(["render", "--policy", "zero", "--n-agents", "2", "--max-time", "0.5", "--every", "2",
                     "--size", "96", "--out", str(out), "--quiet"]) == 0
    assert out.stat().st_size > 1000
    if shutil.which("ffprobe"):
        probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
                                "stream=nb_read_frames", "-of", "csv=p=0", str(out)], capture_output=True, text=True)
        assert probe.stdout.strip() == "6"  # steps 0, 2, …, 10


def test_cli_mp4_without_ffmpeg_says_what_to_do(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))  # no ffmpeg on an empty PATH
    rc = cli_main(["render", "--policy", "zero", "--out", str(tmp_path / "x.mp4"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "ffmpeg" in err and ".gif" in err
    assert not (tmp_path / "x.mp4").exists()
    assert cli_main(["render", "--policy", "zero", "--out", str(tmp_path / "x.avi")]) == 2
    assert cli_main(["render", "--policy", "nope", "--out", str(tmp_path / "x.gif")]) == 2
    assert "unknown" in capsys.readouterr().err


# ---------------------------------------------------------------------- policy specs
def test_make_policy_specs() -> None:
    cfg = EnclosingConfig(n_agents=4)
    obs = np.zeros((4, BatchSim(cfg).layout.dim), dtype=np.float32)
    assert np.array_equal(make_policy("zero", cfg).act(obs), np.zeros((4, 2)))
    a1, a2 = make_policy("random", cfg, seed=7).act(obs), make_policy("random", cfg, seed=7).act(obs[None])
    assert a1.shape == (4, 2) and a2.shape == (1, 4, 2) and np.array_equal(a1, a2[0])
    assert np.all(np.abs(a1) <= [cfg.v_max, cfg.omega_max])
    custom = make_policy("enclosing_env.policies.registry:ZeroPolicy", cfg)
    assert isinstance(custom, ZeroPolicy)
    for bad, msg in [("", "invalid"), ("nope", "unknown"), ("no_such_module_xyz:f", "cannot import"),
                     ("enclosing_env.policies.registry:Nope", "no attribute"),
                     ("enclosing_env.policies.registry:BUILTIN_POLICIES", "not callable"),
                     ("enclosing_env.core.config:EnclosingConfig.from_kwargs", "no act")]:
        with pytest.raises(ValueError, match=msg):
            make_policy(bad, cfg)


def test_hybrid_spec_and_region_codes_match_the_policy() -> None:
    hybrid = pytest.importorskip("enclosing_env.policies.hybrid")
    assert [r.name for r in sorted(hybrid.Region)] == list(REGION_LABELS)
    cfg = EnclosingConfig.preset("paper", max_time=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the paper's k1 over its bound is documented, not warned about
        policy = make_policy("hybrid", cfg)
    r = record_rollout(policy, cfg)
    assert r.regions is not None and set(np.unique(r.regions)) <= set(range(len(REGION_LABELS)))


# ---------------------------------------------------------------------- readability of the figures
def test_chattering_inputs_are_drawn_as_envelopes_with_labelled_bounds() -> None:
    from enclosing_env.render.plots import ENVELOPE_POINTS, plot_inputs

    t = np.arange(6001) * 0.01
    a = np.zeros((t.size, 3, 2))
    a[:, :, 0] = 9.0 + 0.5 * (-1.0) ** np.arange(t.size)[:, None]  # a relay flipping every step
    fig = plot_inputs(t, a, config=EnclosingConfig(n_agents=3))
    ax_v, ax_w = fig.axes[:2]
    robot_lines = [ln for ln in ax_v.get_lines() if ln.get_label().startswith("robot")]
    assert len(robot_lines) == 3 and all(len(ln.get_xdata()) <= ENVELOPE_POINTS for ln in robot_lines)
    np.testing.assert_allclose(robot_lines[0].get_ydata(), 9.0, atol=0.03)  # the mean (odd last bin), not the band
    assert len(ax_v.collections) == 3  # one shaded min–max envelope per robot
    labels = ax_v.get_legend().get_texts()
    assert any("12" in x.get_text() for x in labels)  # the ±v̄ bound is named in the legend
    short = plot_inputs(t[:100], a[:100], config=EnclosingConfig(n_agents=3))
    assert all(len(ln.get_xdata()) == 100 for ln in short.axes[0].get_lines()[:3])


def test_legends_are_beside_the_data() -> None:
    from enclosing_env.render.plots import plot_psi_minus, plot_y_e

    t = np.linspace(0.0, 10.0, 50)
    for fig in (plot_y_e(t, np.random.default_rng(0).normal(size=(50, 5))),
                plot_psi_minus(t, np.full((50, 5), 1.2), n_agents=5)):
        fig.canvas.draw()
        ax = fig.axes[0]
        box, axbox = ax.get_legend().get_window_extent(), ax.get_window_extent()
        assert box.x0 >= axbox.x1  # right of the axes: it covers nothing
    assert any("circle" in t.get_text() for t in plot_y_e(t, np.zeros((50, 2))).axes[0].texts)  # y_e = 0 named


def test_animation_view_is_fixed_and_holds_every_robot() -> None:
    from enclosing_env.render.animation import draw_sample
    from enclosing_env.render.viewer import Viewer

    cfg = EnclosingConfig(n_agents=3, max_time=2.0, dt=0.1, init="square", square_size=60.0)
    ro = record_rollout(RandomPolicy(cfg, seed=1), cfg, seed=0)
    viewer = Viewer(cfg, mode="rgb_array")
    try:
        viewer.fix_view(ro.states)
        limits = set()
        for k in range(len(ro)):
            draw_sample(viewer, ro, k)
            xl, yl = viewer.ax.get_xlim(), viewer.ax.get_ylim()
            limits.add((xl, yl))
            xy = ro.states[k, :, :2]
            assert (xl[0] < xy[:, 0]).all() and (xy[:, 0] < xl[1]).all()
            assert (yl[0] < xy[:, 1]).all() and (xy[:, 1] < yl[1]).all()
        assert len(limits) == 1  # no zoom mid-animation
    finally:
        viewer.close()


def _adapters():
    from enclosing_env.env import parallel_env
    from enclosing_env.gym_vector import EnclosingVectorEnv
    from enclosing_env.vector import EnclosingVecEnv

    def pz():
        env = parallel_env(render_mode="rgb_array", n_agents=3)
        env.reset(seed=0)
        return env

    def sb3():
        env = EnclosingVecEnv(batch_size=2, seed=0, render_mode="rgb_array", n_agents=3)
        env.reset()
        return env

    def gym():
        env = EnclosingVectorEnv(batch_size=2, render_mode="rgb_array", n_agents=3)
        env.reset(seed=0)
        return env

    return [pz, sb3, gym]


@pytest.mark.parametrize("make", _adapters(), ids=["parallel_env", "EnclosingVecEnv", "EnclosingVectorEnv"])
def test_the_adapters_share_one_viewer_that_copies_drop_and_close_ends(make, headless) -> None:
    import pickle

    from enclosing_env.render.mixin import ViewerMixin

    env = make()
    assert isinstance(env, ViewerMixin) and "__getstate__" not in type(env).__dict__  # the one copy rule
    frame = env.render()
    assert frame is not None and frame.ndim == 3 and env._viewer is not None
    copy = pickle.loads(pickle.dumps(env))
    assert copy._viewer is None  # a figure is not copied: the copy opens its own
    np.testing.assert_array_equal(copy.render(), frame)
    for e in (env, copy):
        e.close()
        assert e._viewer is None
