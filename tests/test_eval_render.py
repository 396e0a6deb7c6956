"""Headless rendering: frames are not blank, both fighters are in view, hits flash, outputs are atomic."""

from __future__ import annotations

import ctypes.util
import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from maaip.eval.render import RenderError, camera_track, flash_intensity, iter_frames, render_states
from maaip.sim.scene import build_scene

W, H = 192, 144


def _pixels(frame: np.ndarray) -> dict[str, np.ndarray]:
    """Masks of the two fighters' tints (blue, orange) and of the red gloves / damage flash."""
    r, g, b = (frame[..., k].astype(int) for k in range(3))
    return {
        "blue": (b > r + 40) & (b > g + 20),
        "orange": (r > b + 60) & (g > b + 30),
        "red": (r > g + 90) & (r > b + 90),
    }


def _two_fighters(frames: int, offset=(0.0, 0.0), spacing: float = 1.5) -> np.ndarray:
    scene = build_scene(2, spacing)
    qpos = np.repeat(scene.default_qpos()[scene.qpos_index][None], frames, axis=0)
    qpos[:, :, 0] += offset[0]
    qpos[:, :, 1] += offset[1]
    return qpos


def test_two_fighters_appear_in_distinct_colours_wherever_they_stand() -> None:
    # Far from the origin and 4 m apart: only a camera that tracks them keeps both in frame.
    qpos = _two_fighters(2, offset=(6.0, -4.0), spacing=4.0)
    frame = list(iter_frames(qpos, width=W, height=H))[-1]
    assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    assert frame.std() > 20, "frame is blank"
    masks = _pixels(frame)
    assert masks["blue"].sum() > 150 and masks["orange"].sum() > 150, {k: int(v.sum()) for k, v in masks.items()}
    cols = {k: np.nonzero(masks[k])[1].mean() for k in ("blue", "orange")}
    assert abs(cols["blue"] - cols["orange"]) > W / 4, cols  # side by side, not overlapping


def test_damage_flash_colours_only_the_hit_fighter_then_fades() -> None:
    qpos = _two_fighters(8)
    damage = np.zeros((8, 2))
    damage[2, 0] = 300.0  # fighter 0 is hit at frame 2
    frames = list(iter_frames(qpos, width=W, height=H, damage=damage, flash_frames=3))
    before, hit, after = (_pixels(frames[k]) for k in (1, 2, 7))
    assert hit["blue"].sum() < 0.2 * before["blue"].sum()
    assert hit["red"].sum() > before["red"].sum() + 100
    assert abs(int(hit["orange"].sum()) - int(before["orange"].sum())) < 0.1 * before["orange"].sum()
    assert abs(int(after["blue"].sum()) - int(before["blue"].sum())) < 0.1 * before["blue"].sum()
    strength = flash_intensity(damage, frames=3)
    np.testing.assert_allclose(strength[:, 0], [0, 0, 1, 2 / 3, 1 / 3, 0, 0, 0])
    assert not strength[:, 1].any()


def test_camera_distance_grows_with_separation_and_looks_across_the_fighters() -> None:
    near = camera_track(_two_fighters(1, spacing=1.0), 45.0, 4 / 3, 30.0)
    far = camera_track(_two_fighters(1, spacing=5.0), 45.0, 4 / 3, 30.0)
    assert far.distance[0] > near.distance[0] + 2.0
    # Fighters stand on the x axis: the camera looks along +-y.
    assert abs(np.sin(np.radians(far.azimuth[0]))) == pytest.approx(1.0, abs=1e-6)


def test_png_frames_and_mp4_are_written_and_readable(tmp_path) -> None:
    import imageio.v3 as iio
    import imageio_ffmpeg

    qpos = _two_fighters(3)
    folder = render_states(qpos, tmp_path / "frames", width=W, height=H)
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]
    assert iio.imread(folder / names[0]).shape == (H, W, 3)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~umask  # as mkdir makes it, not mkdtemp's 0700
    video = render_states(qpos, tmp_path / "bout.mp4", width=W, height=H)
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    assert tuple(meta["size"]) == (W, H)
    assert sum(1 for _ in reader) == 3
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left behind


def test_bad_inputs_are_one_line_errors(tmp_path) -> None:
    with pytest.raises(RenderError, match="states must be qpos"):
        render_states(np.zeros((3, 2, 30)), tmp_path / "x.mp4")
    with pytest.raises(RenderError, match="unsupported output"):
        render_states(_two_fighters(1), tmp_path / "x.avi")
    with pytest.raises(RenderError, match="even"):
        render_states(_two_fighters(1), tmp_path / "x.mp4", width=101)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not ctypes.util.find_library("OSMesa"),
                    reason="libOSMesa is not installed (make setup installs libosmesa6 where it may)")
def test_osmesa_software_fallback_renders_both_fighters(tmp_path) -> None:
    # The GL backend is fixed per process, so the fallback runs in a fresh interpreter.
    script = (
        "import numpy as np, maaip.eval.render as r\n"
        "from maaip.sim.scene import build_scene\n"
        "assert r.GL_BACKEND == 'osmesa', r.GL_BACKEND\n"
        "s = build_scene(2, 1.5)\n"
        "q = np.repeat(s.default_qpos()[s.qpos_index][None], 2, axis=0)\n"
        f"np.save({str(tmp_path / 'frame.npy')!r}, list(r.iter_frames(q, width={W}, height={H}))[-1])\n"
    )
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    frame = np.load(tmp_path / "frame.npy")
    assert frame.std() > 20, "frame is blank"
    masks = _pixels(frame)
    assert masks["blue"].sum() > 150 and masks["orange"].sum() > 150


def test_a_mujoco_gl_that_cannot_render_here_is_one_line(tmp_path) -> None:
    """MUJOCO_GL=bogus stopped mujoco's import (a RuntimeError traceback, in simulate too), and
    MUJOCO_GL=glfw without a display ended in mujoco.FatalError: each is one line, exit 2."""
    from typer.testing import CliRunner

    from maaip.cli import app

    bogus = CliRunner().invoke(app, ["simulate", "--seconds", "0.1"], env={"MUJOCO_GL": "bogus"})
    assert bogus.exit_code == 2 and bogus.stderr.splitlines() == [
        "error: MUJOCO_GL='bogus' is not an OpenGL backend mujoco knows; set MUJOCO_GL=egl (or osmesa, "
        "software) for rendering without a display, or unset it"]
    (tmp_path / "metrics.csv").write_text("iteration,return_mean\n0,1.0\n1,2.0\n")
    curves = CliRunner().invoke(app, ["report", "curves", str(tmp_path / "metrics.csv"), "-o",
                                      str(tmp_path / "c.png")], env={"MUJOCO_GL": "bogus"})
    assert curves.exit_code == 0, curves.output  # it needs no mujoco, so the setting does not stop it
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        pytest.skip("a display is there: GLFW can render")
    scene = build_scene(2, 1.5)
    np.save(tmp_path / "q.npy", np.repeat(scene.default_qpos()[scene.qpos_index][None], 2, axis=0))
    script = ("import numpy as np, maaip.eval.render as r\n"
              f"r.render_states(np.load({str(tmp_path / 'q.npy')!r}), {str(tmp_path / 'frames')!r}, "
              f"width={W}, height={H})\n")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env={**env, "MUJOCO_GL": "glfw"}, timeout=120)
    assert proc.returncode == 1 and "RenderError: offscreen OpenGL (glfw) is not available" in proc.stderr
    assert "GLFWError" not in proc.stderr and not (tmp_path / "frames").exists()
