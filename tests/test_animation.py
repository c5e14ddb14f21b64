"""Animations: the frame count and timing, what a frame shows, file formats and errors."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image, ImageSequence

from formation_mpc import simulate
from formation_mpc.errors import InputError
from formation_mpc.outputs.animation import FormationAnimator, footprint, frame_indices, write_animation


@pytest.fixture(scope="module")
def run():
    return simulate(strategy="dual", path="turn", duration_s=2.0)




def test_gif_has_one_frame_per_tenth_of_a_second(run, tmp_path):
    dt = run.scenario.settings.mpc.dt
    sim_time = run.log.steps * dt
    assert sim_time == pytest.approx(2.0)
    path = tmp_path / "animation.gif"
    frames = write_animation(run.scenario, run.log, path)
    expected = int(np.floor(sim_time / 0.1 + 1e-9)) + 1  # t = 0, 0.1, ..., 2.0 s
    assert frames == expected == 21
    with Image.open(path) as gif:
        assert gif.n_frames == expected
        durations = [frame.info["duration"] for frame in ImageSequence.Iterator(gif)]
        assert durations == [100] * expected  # real-time playback
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).copy()
        gif.seek(expected - 1)
        last = np.asarray(gif.convert("RGB")).copy()
    assert first.shape == (420, 960, 3)
    assert np.mean(np.any(first != last, axis=-1)) > 0.005  # the robots moved and the clock ran
    assert not list(tmp_path.glob(".*tmp"))


def test_frame_stride_follows_the_requested_interval(run, tmp_path):
    frames = write_animation(run.scenario, run.log, tmp_path / "a.gif", frame_dt_s=0.2)
    assert frames == 11
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == 11
        assert gif.info["duration"] == 200
    np.testing.assert_array_equal(frame_indices(41, 0.05, 0.2), np.arange(0, 41, 4))


def test_a_frame_shows_the_logged_state_plan_and_reference(run):
    log, scenario = run.log, run.scenario
    animator = FormationAnimator(scenario, log)
    k = 30
    image = animator.render(k)
    assert image.shape == (420, 960, 3) and image.dtype == np.uint8
    for i in range(4):
        np.testing.assert_array_equal(animator.horizons[i].get_xydata(), log.predictions[k, i, :, :2])
        np.testing.assert_array_equal(animator.references[i].get_xydata()[0], log.references[k, i, :2])
        np.testing.assert_array_equal(animator.trails[i].get_xydata(), log.states[: k + 1, i, :2])
        x, y, theta = log.states[k, i, :3]
        nose = animator.footprints[i].get_xy()[2]
        half = 0.5 * animator.sizes_m[i][0]
        np.testing.assert_allclose(nose, [x + half * np.cos(theta), y + half * np.sin(theta)], atol=1e-12)
        # the body to scale around it: a disc of robot.radius_m
        assert animator.bodies[i].get_radius() == 0.15
        np.testing.assert_allclose(animator.bodies[i].get_center(), [x, y], atol=1e-12)
    corners = animator.payload.get_xy()[:4]
    assert {tuple(np.round(c, 9)) for c in corners} == {tuple(np.round(p, 9)) for p in log.states[k, :, :2]}
    # shading: the largest side-pair error, computed here from positions
    p = log.states[k, :, :2]
    spacing = scenario.settings.formation.spacing
    errors = [abs(np.hypot(*(p[i] - p[j])) - spacing) for i, j in scenario.formation.side_pairs]
    assert animator.deviation[k] == pytest.approx(max(errors), abs=1e-12)
    assert f"t = {log.t[k]:6.2f} s" in animator.clock.get_text()
    # the final state has no plan
    animator.render(log.steps)
    assert animator.horizons[0].get_xydata().size == 0


def test_footprint_is_centred_and_points_along_the_heading():
    corners = footprint(1.0, 2.0, np.pi / 2, 0.4, 0.2)
    np.testing.assert_allclose(corners[2], [1.0, 2.2], atol=1e-12)  # nose 0.2 m ahead, along +y
    np.testing.assert_allclose(corners[[0, 4]].mean(axis=0), [1.0, 1.8], atol=1e-12)  # rear edge centre
    assert np.ptp(corners[:, 0]) == pytest.approx(0.2)  # width across the heading


def test_bad_file_name_and_missing_ffmpeg_are_input_errors(run, tmp_path, monkeypatch):
    with pytest.raises(InputError, match=r"\.gif or \.mp4"):
        write_animation(run.scenario, run.log, tmp_path / "a.avi")
    monkeypatch.setattr("formation_mpc.outputs.animation.ffmpeg_executable", lambda: None)
    with pytest.raises(InputError, match="ffmpeg"):
        write_animation(run.scenario, run.log, tmp_path / "a.mp4")
    with pytest.raises(InputError, match="frame_dt_s"):
        write_animation(run.scenario, run.log, tmp_path / "a.gif", frame_dt_s=0.0)
    assert list(tmp_path.iterdir()) == []


def test_cli_animate_writes_a_gif_and_needs_out(cli, tmp_path):
    code, _, err = cli("run", "--animate", "--duration", "0.5")
    assert code == 2 and err.startswith("error: --animate")
    out = tmp_path / "run"
    code, _, err = cli("run", "--duration", "1", "--animate", "--out", str(out))
    assert code == 0, err
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 11


def test_mp4_has_the_same_frames_when_ffmpeg_is_found(run, tmp_path):
    import re
    import subprocess

    from formation_mpc.outputs.animation import ffmpeg_executable

    ffmpeg = ffmpeg_executable()
    if ffmpeg is None:
        pytest.skip("no ffmpeg executable (install ffmpeg or imageio-ffmpeg)")
    path = tmp_path / "animation.mp4"
    assert write_animation(run.scenario, run.log, path, frame_dt_s=0.2) == 11
    probe = subprocess.run(
        [ffmpeg, "-i", str(path), "-map", "0:v:0", "-c", "copy", "-f", "null", "-"],
        capture_output=True, text=True, check=True,
    )
    counted = [int(m) for m in re.findall(r"frame=\s*(\d+)", probe.stderr)]
    assert counted and counted[-1] == 11
    assert re.search(r"960x420", probe.stderr) and re.search(r"\b5 fps\b", probe.stderr)
