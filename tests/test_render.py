"""Rendering: headless, fast, deterministic (render.py, layer 4)."""

from __future__ import annotations

import logging
import subprocess
import sys
import warnings

import numpy as np
import pytest

pytest.importorskip("matplotlib")
iio = pytest.importorskip("imageio.v2")

from quadformation import load_scenario  # noqa: E402
from quadformation.studies.render import TeamRenderer, thrust_axes, write_video  # noqa: E402


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


def _state(scenario, t: float, *, tilt: float = 0.0) -> np.ndarray:
    pos, _, _ = scenario.reference(np.asarray(t))
    x = np.zeros((scenario.n_agents, 12))
    x[:, 0:3] = pos + scenario.offsets + 0.2 * np.arange(scenario.n_agents)[:, None]
    x[:, 6] = tilt
    return x


def _frames(scenario, n: int, *, width: int = 160, height: int = 120) -> list[np.ndarray]:
    r = TeamRenderer(scenario, mode="rgb_array", width=width, height=height)
    out = []
    for k in range(n):
        r.update(_state(scenario, 0.5 * k), 0.5 * k)
        out.append(r.render())
    r.close()
    return out


def test_thrust_axes_level_and_rolled():
    np.testing.assert_allclose(thrust_axes(np.zeros(3)), [0.0, 0.0, 1.0])
    # (2) with φ = π/2, θ = ψ = 0: (0, −1, 0).
    np.testing.assert_allclose(thrust_axes([np.pi / 2, 0, 0]), [0.0, -1.0, 0.0], atol=1e-12)
    axes = thrust_axes(np.random.default_rng(0).uniform(-1, 1, (5, 4, 3)))
    np.testing.assert_allclose(np.linalg.norm(axes, axis=-1), 1.0)


def test_rgb_array_image(scenario):
    r = TeamRenderer(scenario, mode="rgb_array")
    r.update(_state(scenario, 1.0), 1.0)
    img = r.render()
    assert isinstance(img, np.ndarray)
    assert img.shape == (480, 640, 3)
    assert img.dtype == np.uint8
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 10
    r.close()


def test_render_before_update_and_after_reset(scenario):
    r = TeamRenderer(scenario, mode="rgb_array", width=200, height=150)
    assert r.render().shape == (150, 200, 3)
    r.update(_state(scenario, 2.0), 2.0)
    r.reset()
    assert r.render().shape == (150, 200, 3)
    r.close()


def test_different_states_give_different_images(scenario):
    r = TeamRenderer(scenario, mode="rgb_array", width=320, height=240)
    r.update(_state(scenario, 1.0), 1.0)
    a = r.render()
    r.update(_state(scenario, 1.0, tilt=0.5), 1.0)
    b = r.render()
    r.update(_state(scenario, 7.0), 7.0)
    c = r.render()
    assert not np.array_equal(a, b)
    assert not np.array_equal(a, c)
    r.close()


def test_deterministic(scenario):
    a = _frames(scenario, 3)
    b = _frames(scenario, 3)
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa, fb)


@pytest.mark.parametrize(("width", "height"), [(320, 200), (317, 241)])
def test_custom_size(scenario, width, height):
    r = TeamRenderer(scenario, mode="rgb_array", width=width, height=height)
    r.update(_state(scenario, 0.0), 0.0)
    assert r.render().shape == (height, width, 3)
    r.close()


def test_trail_keeps_last_updates(scenario):
    r = TeamRenderer(scenario, mode="rgb_array", trail_length=4)
    for k in range(10):
        r.update(_state(scenario, 0.1 * k), 0.1 * k)
    assert len(r._trail) == 4
    np.testing.assert_array_equal(r._trail[-1], _state(scenario, 0.9)[:, 0:3])
    r.reset()
    assert len(r._trail) == 0


def test_update_rejects_wrong_shape(scenario):
    r = TeamRenderer(scenario, mode="rgb_array")
    with pytest.raises(ValueError, match=r"\(3, 12\)"):
        r.update(np.zeros((2, 12)), 0.0)


def test_human_headless_returns_none_without_warning(scenario, caplog):
    import matplotlib

    if matplotlib.get_backend().lower() != "agg":
        pytest.skip("needs the headless Agg backend")
    r = TeamRenderer(scenario, mode="human", width=160, height=120)
    r.update(_state(scenario, 0.0), 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with caplog.at_level(logging.INFO, logger="quadformation.studies.render"):
            assert r.render() is None
            assert r.render() is None
    msgs = [rec for rec in caplog.records if rec.name == "quadformation.studies.render"]
    assert len(msgs) == 1
    assert "display" in msgs[0].getMessage()
    r.close()


def test_bad_mode_and_arguments(scenario):
    with pytest.raises(ValueError, match="rgb_array"):
        TeamRenderer(scenario, mode="ansi")
    with pytest.raises(ValueError, match="width"):
        TeamRenderer(scenario, mode="rgb_array", width=0)
    with pytest.raises(ValueError, match="trail_length"):
        TeamRenderer(scenario, mode="rgb_array", trail_length=-1)


def test_close_twice(scenario):
    r = TeamRenderer(scenario, mode="rgb_array", width=160, height=120)
    r.render()
    r.close()
    r.close()
    TeamRenderer(scenario, mode="human").close()


def test_write_gif(scenario, tmp_path):
    frames = _frames(scenario, 4)
    path = write_video(frames, tmp_path / "sub" / "team.gif", fps=10)
    assert path == tmp_path / "sub" / "team.gif"
    assert path.stat().st_size > 0
    back = iio.mimread(path)
    assert len(back) == len(frames)
    assert back[0].shape[:2] == frames[0].shape[:2]


def test_write_mp4_odd_size(scenario, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    frames = _frames(scenario, 5, width=161, height=121)
    path = write_video(iter(frames), str(tmp_path / "team.mp4"), fps=10)
    assert path.stat().st_size > 0
    # Read back in a child process: imageio's ffmpeg readers leave pipes for the
    # garbage collector, and that ResourceWarning would fail this run under
    # filterwarnings = error at a random later point.
    probe = (
        "import sys, imageio.v2 as iio\n"
        "r = iio.get_reader(sys.argv[1], format='FFMPEG')\n"
        "n = r.count_frames()\n"
        "print(n, *r.get_data(0).shape)\n"
        "r.close()\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe, str(path)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    n, h, w, c = (int(v) for v in out.stdout.split())
    assert n == len(frames)
    assert (h, w, c) == (122, 162, 3)  # padded to even sizes


def test_write_video_rejects_bad_input(scenario, tmp_path):
    frames = _frames(scenario, 1)
    with pytest.raises(ValueError, match=r"\.gif"):
        write_video(frames, tmp_path / "team.avi")
    with pytest.raises(ValueError, match="at least one frame"):
        write_video([], tmp_path / "empty.gif")
    with pytest.raises(ValueError, match="uint8"):
        write_video([np.zeros((8, 8, 3))], tmp_path / "float.gif")
    with pytest.raises(ValueError, match="fps"):
        write_video(frames, tmp_path / "team.gif", fps=0)


def test_plotting_is_imported_lazily():
    import subprocess
    import sys

    code = (
        "import sys, quadformation.studies.render; "
        "bad = [m for m in ('matplotlib', 'imageio') if m in sys.modules]; "
        "sys.exit(str(bad) if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_missing_viz_extra_message(scenario, monkeypatch, tmp_path):
    import sys

    r = TeamRenderer(scenario, mode="rgb_array")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    with pytest.raises(ImportError, match=r"quadformation\[viz\]"):
        r.render()
    with pytest.raises(ImportError, match=r"quadformation\[viz\]"):
        write_video(_blank_frames(), tmp_path / "x.gif")


def _blank_frames() -> list[np.ndarray]:
    return [np.zeros((8, 8, 3), dtype=np.uint8)]


# ------------------------------------------------- fixed axes, legend, the CLI
def _rollout(scenario, steps: int = 6) -> tuple[np.ndarray, np.ndarray]:
    times = 2.0 * np.arange(steps)
    return np.stack([_state(scenario, t) for t in times]), times


def test_view_limits_hold_the_whole_rollout(scenario):
    from quadformation.studies.render import view_limits

    states, times = _rollout(scenario)
    lo, hi = view_limits(scenario, states[:, :, 0:3], times)
    pos = states[:, :, 0:3].reshape(-1, 3)
    ref = scenario.reference(times)[0]
    assert np.all(pos >= lo) and np.all(pos <= hi)
    assert np.all(ref >= lo) and np.all(ref <= hi)
    assert np.all(hi - lo >= 4.0)


def test_fixed_limits_do_not_rescale(scenario):
    from quadformation.studies.render import view_limits

    states, times = _rollout(scenario)
    lo, hi = view_limits(scenario, states[:, :, 0:3], times)
    r = TeamRenderer(scenario, mode="rgb_array", width=200, height=150, limits=(lo, hi))
    seen = set()
    for x, t in zip(states, times, strict=True):
        r.update(x, t)
        r.render()
        ax = r._artists["ax"]
        seen.add((ax.get_xlim(), ax.get_ylim(), ax.get_zlim()))
    r.close()
    assert len(seen) == 1
    (xlim, ylim, zlim) = seen.pop()
    np.testing.assert_allclose([xlim, ylim, zlim], np.stack([lo, hi], axis=1))


def test_legend_names_agents_centroid_and_reference(scenario):
    r = TeamRenderer(scenario, mode="rgb_array", width=320, height=240)
    r.update(_state(scenario, 1.0), 1.0)
    r.render()
    labels = [t.get_text() for leg in r._fig.legends for t in leg.get_texts()]
    r.close()
    assert labels[: scenario.n_agents] == scenario.agents
    assert {"team centroid", "leader reference", "formation slot"} <= set(labels)


def test_large_team_legend_has_one_drone_entry():
    sc = load_scenario("random_50")
    r = TeamRenderer(sc, mode="rgb_array", width=200, height=150)
    r.render()
    labels = [t.get_text() for leg in r._fig.legends for t in leg.get_texts()]
    r.close()
    assert not any(lbl.startswith("drone_") for lbl in labels)
    assert any("n = 50" in lbl for lbl in labels)


def test_render_frames_and_bad_limits(scenario):
    from quadformation.studies.render import render_frames

    states, times = _rollout(scenario, steps=5)
    frames = render_frames(scenario, states, times, every=2, width=160, height=120)
    assert len(frames) == 3 and frames[0].shape == (120, 160, 3)
    with pytest.raises(ValueError, match="states"):
        render_frames(scenario, states[:, :2], times)
    with pytest.raises(ValueError, match="limits"):
        TeamRenderer(scenario, mode="rgb_array", limits=([0, 0, 0], [1, -1, 1]))


def test_cli_render_takes_benchmark_policies(tmp_path, capsys):
    from quadformation.cli import main

    out = tmp_path / "hover.gif"
    argv = ["render", "--seconds", "0.2", "--fps", "10", "--out", str(out)]
    assert main([*argv, "--policy", "hover"]) == 0
    assert out.stat().st_size > 0
    # A model path goes through the benchmark's resolver, which checks the file.
    assert main([*argv, "--policy", str(tmp_path / "missing.zip")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_render_learned_policy(tmp_path):
    pytest.importorskip("stable_baselines3")
    from quadformation.cli import main
    from quadformation.studies.benchmark import weights_path

    try:
        weights_path("residual-ppo")
    except FileNotFoundError:
        pytest.skip("shipped weights not present")
    out = tmp_path / "residual.gif"
    argv = ["render", "--policy", "residual-ppo", "--seconds", "0.2", "--fps", "10"]
    assert main([*argv, "--out", str(out)]) == 0
    assert out.stat().st_size > 0


def test_thrust_axes_are_the_kernels_thrust_direction() -> None:
    from numba import njit

    from quadformation.sim.dynamics import thrust_direction

    kernels = njit(lambda a, b, c: thrust_direction(a, b, c))  # the helper, compiled
    att = np.random.default_rng(1).uniform(-3, 3, (20, 3))
    want = np.array([kernels(*a) for a in att])
    np.testing.assert_allclose(thrust_axes(att), want, rtol=0, atol=1e-15)
