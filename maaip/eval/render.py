"""Headless rendering of fighters: dataset clips and sequences of simulated states.

    render_states(qpos, "bout.mp4", fps=30, damage=received)   # qpos (T, F, 35), damage (T, F) N
    render_source("duo.h5", "bout.mp4", clip="spar/clip000")

OpenGL without a display: MuJoCo's offscreen buffer through EGL (default when ``libEGL`` is
found) or OSMesa (software; chosen when only ``libOSMesa`` is found, or with
``MUJOCO_GL=osmesa``). The backend is fixed once per process, before mujoco is imported here;
since other maaip modules may import mujoco first, this module makes its own GL context from
the chosen backend instead of relying on ``mujoco.Renderer``'s import-time choice.

Camera: it tracks the fighters. Per frame, the look-at point is the mean pelvis position
(at 0.9 m height); for two or more fighters the view direction is perpendicular to the line
from fighter 0 to fighter 1 (a side view of the exchange), for one fighter a 3/4 front view
of its heading. The distance fits every pelvis plus a 0.7 m margin in the horizontal field
of view and 2.2 m of height in the vertical one. All three are smoothed over ``smoothing_s``
seconds (centred moving average), so the camera does not shake with the motion.

Damage flashes: given per-frame, per-fighter damage (N), a fighter whose damage exceeds
``flash_threshold`` is tinted towards red, at full strength on the frame of the hit and
fading linearly over ``flash_frames`` frames: colour = (1 - a) rgba + a FLASH_RGBA.

Shadows are off by default: with software OpenGL (Mesa llvmpipe) a frame renders about three
times faster without them (640 x 480 on this 2-core machine: ~40 ms vs ~110 ms per frame).

Output: ``*.mp4`` (H.264 via imageio-ffmpeg) or, for a path without suffix, a directory of
``frame_00000.png`` …; both appear atomically (temporary file or folder, then rename). A folder
that is there already is replaced only if it holds nothing but such frames.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from maaip.gl import choose_backend

GL_BACKEND = choose_backend()
os.environ.setdefault("MUJOCO_GL", GL_BACKEND)
if GL_BACKEND in ("egl", "osmesa"):
    # mujoco refuses a PYOPENGL_PLATFORM that names the other backend (e.g. one inherited from a
    # parent process that chose EGL), so it follows the backend chosen here.
    os.environ["PYOPENGL_PLATFORM"] = GL_BACKEND

import mujoco  # noqa: E402  (after MUJOCO_GL is set)
import numpy as np  # noqa: E402
from scipy.ndimage import uniform_filter1d  # noqa: E402

from maaip.data.takes import atomic_path, cannot_write, give_default_mode, make_folder  # noqa: E402
from maaip.errors import MaaipError, one_line  # noqa: E402
from maaip.sim.humanoid import QPOS_SIZE  # noqa: E402
from maaip.sim.scene import POLICY_HZ, Scene, build_scene  # noqa: E402

FLASH_RGBA = np.array([1.0, 0.12, 0.1, 1.0])
VIDEO_SUFFIXES = (".mp4",)
_FRAME_FILE = re.compile(r"frame_\d{5}\.png")  # the names _write_png_dir gives
_LOOK_HEIGHT = 0.9
_MARGIN = 0.7
_HALF_HEIGHT = 1.1
_MIN_DISTANCE = 2.5
_ELEVATION = -12.0


class RenderError(MaaipError):
    """Rendering cannot run (no OpenGL, bad sizes, bad output path or input arrays)."""


@dataclass(frozen=True)
class CameraTrack:
    """Per-frame free-camera parameters: lookat (T, 3) m, distance (T,) m, azimuth (T,) degrees."""

    lookat: np.ndarray
    distance: np.ndarray
    azimuth: np.ndarray
    elevation: float = _ELEVATION


def _yaw(quat_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(quat_wxyz, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    return uniform_filter1d(values, size=max(window, 1), axis=0, mode="nearest") if window > 1 else values


def camera_track(qpos: np.ndarray, fovy_deg: float, aspect: float, fps: float, smoothing_s: float = 0.6) -> CameraTrack:
    """A camera path keeping every fighter of qpos (T, F, 35) in frame (see the module doc)."""
    root = qpos[:, :, :3]
    centre = root[:, :, :2].mean(axis=1)
    if qpos.shape[1] >= 2:
        delta = root[:, 1, :2] - root[:, 0, :2]
        # The perpendicular is defined modulo 180 deg: unwrap the doubled angle for continuity.
        line = np.unwrap(2 * np.arctan2(delta[:, 1], delta[:, 0])) / 2
        azimuth = line + np.pi / 2
    else:
        azimuth = np.unwrap(_yaw(qpos[:, 0, 3:7])) + np.radians(135.0)
        smoothing_s *= 3  # one fighter turning on the spot should not spin the view
    spread = np.linalg.norm(root[:, :, :2] - centre[:, None], axis=-1).max(axis=1) + _MARGIN
    half_fovy = np.radians(fovy_deg) / 2
    half_fovx = np.arctan(np.tan(half_fovy) * aspect)
    # + _MARGIN: the fighters' near side is about that much closer than their pelvis.
    distance = np.maximum.reduce([spread / np.tan(half_fovx) + _MARGIN,
                                  np.full(len(qpos), _HALF_HEIGHT / np.tan(half_fovy) + _MARGIN),
                                  np.full(len(qpos), _MIN_DISTANCE)])
    window = int(round(smoothing_s * fps))
    lookat = np.column_stack([_smooth(centre, window), np.full(len(qpos), _LOOK_HEIGHT)])
    return CameraTrack(lookat, _smooth(distance, window), np.degrees(_smooth(azimuth, window)))


def flash_intensity(damage: np.ndarray, threshold: float = 10.0, frames: int = 5) -> np.ndarray:
    """(T, F) flash strength in [0, 1]: a(t) = max over k < frames of [damage(t - k) > threshold] (1 - k / frames)."""
    hit = np.asarray(damage, dtype=np.float64) > threshold
    out = np.zeros(hit.shape)
    for k in range(min(max(frames, 1), len(hit))):
        shifted = np.zeros_like(hit)
        shifted[k:] = hit[: len(hit) - k] if k else hit
        out = np.maximum(out, shifted * (1.0 - k / max(frames, 1)))
    return out


def _gl_context(width: int, height: int):  # noqa: ANN202  (a backend-specific class)
    try:
        if GL_BACKEND == "egl":
            from mujoco.egl import GLContext
        elif GL_BACKEND == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.glfw import GLContext
        with warnings.catch_warnings(record=True) as caught:  # GLFW warns (no display) where others raise
            warnings.simplefilter("always")
            context = GLContext(width, height)
            context.make_current()
        if GL_BACKEND == "glfw" and caught:
            raise RuntimeError(str(caught[0].message))
    except Exception as exc:  # noqa: BLE001  (any backend failure: one actionable line)
        detail = one_line(exc) or type(exc).__name__
        raise RenderError(
            f"offscreen OpenGL ({GL_BACKEND}) is not available: {detail}. Install libegl1 and libgl1-mesa-dri "
            "(EGL), or libosmesa6 and set MUJOCO_GL=osmesa") from None
    return context


#: Largest frame side: 8K video (7680 x 4320) fits; OpenGL drivers refuse framebuffers from about 16384.
MAX_FRAME_SIDE = 8192


def check_frame_size(width: int, height: int) -> None:
    """Frames must be even-sized (yuv420p video), at least 16 x 16 and at most ``MAX_FRAME_SIDE`` a side."""
    if width < 16 or height < 16 or width % 2 or height % 2 or max(width, height) > MAX_FRAME_SIDE:
        raise RenderError(f"frame size must be even, at least 16 x 16 and at most {MAX_FRAME_SIDE} x "
                          f"{MAX_FRAME_SIDE}, got {width} x {height}")


class OffscreenRenderer:
    """RGB frames of a model, offscreen; use as a context manager (it owns a GL context)."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, shadows: bool = False) -> None:
        check_frame_size(width, height)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.model = model
        self.width, self.height = width, height
        self._gl = _gl_context(width, height)
        try:
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except mujoco.FatalError as exc:  # e.g. MUJOCO_GL=glfw without a display: no GL was loaded
            self._gl.free()
            raise RenderError(f"OpenGL ({GL_BACKEND}) could not render: {one_line(exc)}. Without a "
                              "display set MUJOCO_GL=egl (or osmesa)") from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        # Shadows cost about 2/3 of a software-rendered (llvmpipe) frame.
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W, 3) uint8 image of ``data`` seen from ``self.camera``."""
        mujoco.mjv_updateScene(self.model, data, self._option, None, self.camera, mujoco.mjtCatBit.mjCAT_ALL,
                               self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return np.flipud(self._pixels).copy()

    def close(self) -> None:
        if self._context is not None:
            self._context.free()
            self._context = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _brighten(model: mujoco.MjModel) -> None:
    """A lighter look than MuJoCo's defaults: brighter headlight, grey-blue sky, light floor."""
    model.vis.headlight.ambient[:] = 0.35
    model.vis.headlight.diffuse[:] = 0.55
    model.vis.rgba.haze[:] = (0.75, 0.8, 0.85, 1.0)
    floor = model.geom("floor").id
    model.geom_rgba[floor] = (0.72, 0.74, 0.76, 1.0)


def _fighter_geoms(scene: Scene) -> list[np.ndarray]:
    body_of = scene.model.geom_bodyid
    return [np.flatnonzero(np.isin(body_of, scene.body_ids[f])) for f in range(scene.n_fighters)]


def _checked_states(qpos: np.ndarray, damage: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim == 2:
        qpos = qpos[:, None]
    if qpos.ndim != 3 or qpos.shape[2] != QPOS_SIZE or len(qpos) == 0 or qpos.shape[1] < 1:
        raise RenderError(f"states must be qpos (T >= 1, F, {QPOS_SIZE}), got {qpos.shape}")
    if not np.isfinite(qpos).all():
        raise RenderError("states contain NaN or infinite values")
    if damage is not None:
        damage = np.asarray(damage, dtype=np.float64)
        if damage.shape != qpos.shape[:2]:
            raise RenderError(f"damage must be (T, F) = {qpos.shape[:2]}, got {damage.shape}")
    return qpos, damage


def iter_frames(
    qpos: np.ndarray,
    *,
    fps: float = POLICY_HZ,
    width: int = 640,
    height: int = 480,
    damage: np.ndarray | None = None,
    flash_threshold: float = 10.0,
    flash_frames: int = 5,
    shadows: bool = False,
) -> Iterator[np.ndarray]:
    """Yield (H, W, 3) uint8 frames of the fighter states qpos (T, F, 35), one per row."""
    qpos, damage = _checked_states(qpos, damage)
    n_frames, n_fighters = qpos.shape[:2]
    scene = build_scene(n_fighters)
    model = scene.model
    data = mujoco.MjData(model)
    geoms = _fighter_geoms(scene)
    _brighten(model)
    base_rgba = model.geom_rgba.copy()
    flash = flash_intensity(damage, flash_threshold, flash_frames) if damage is not None else None
    track = camera_track(qpos, float(model.vis.global_.fovy), width / height, fps)
    with OffscreenRenderer(model, width, height, shadows) as renderer:
        renderer.camera.elevation = track.elevation
        for t in range(n_frames):
            for f in range(n_fighters):
                data.qpos[scene.qpos_index[f]] = qpos[t, f]
            mujoco.mj_kinematics(model, data)
            if flash is not None:
                for f in range(n_fighters):
                    a = flash[t, f]
                    model.geom_rgba[geoms[f]] = (1 - a) * base_rgba[geoms[f]] + a * FLASH_RGBA
            renderer.camera.lookat[:] = track.lookat[t]
            renderer.camera.distance = float(track.distance[t])
            renderer.camera.azimuth = float(track.azimuth[t])
            yield renderer.render(data)


def write_frames(frames: Iterable[np.ndarray], output: Path | str, fps: float = POLICY_HZ) -> Path:
    """Write frames as an mp4 (``*.mp4``) or as PNGs in a directory (a path without suffix), atomically."""
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        _write_mp4(frames, output, fps)
    elif suffix == "":
        _write_png_dir(frames, output)
    else:
        raise RenderError(f"{output}: unsupported output; use a .mp4 file or a directory (no suffix) for PNG frames")
    return output


def _write_mp4(frames: Iterable[np.ndarray], output: Path, fps: float) -> None:
    import imageio_ffmpeg

    with atomic_path(output) as tmp:
        writer = None
        count = 0
        try:
            for frame in frames:
                if writer is None:
                    writer = imageio_ffmpeg.write_frames(
                        str(tmp), (frame.shape[1], frame.shape[0]), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                        pix_fmt_out="yuv420p", macro_block_size=1, quality=7, ffmpeg_log_level="error",
                        output_params=["-f", "mp4"])
                    writer.send(None)
                writer.send(np.ascontiguousarray(frame))
                count += 1
        finally:
            if writer is not None:
                writer.close()
        if count == 0:
            raise RenderError(f"{output}: no frames to write")


def _refuse_replacing_other_files(output: Path) -> None:
    """A PNG folder replaces one that holds only frames (an earlier render); any other folder is
    the user's (``-o runs/demo``), and replacing it would delete what it holds."""
    if not output.is_dir():
        return
    here = Path.cwd().resolve()
    if output.resolve() == here or output.resolve() in here.parents:
        raise RenderError(f"{output}: is the folder this command runs in (or holds it), which the frames "
                          "would replace; nothing written (give a new folder)")
    others = sorted(p.name for p in output.iterdir() if not (p.is_file() and _FRAME_FILE.fullmatch(p.name)))
    if others:
        raise RenderError(f"{output}: is a folder that holds other files than rendered frames ({others[0]}"
                          f"{' …' if len(others) > 1 else ''}); nothing written (give a new or empty folder)")


def _write_png_dir(frames: Iterable[np.ndarray], output: Path) -> None:
    import imageio.v3 as iio

    output = Path(os.path.abspath(output))  # "-o ../sub/" named its temporary folder after "" and ".."
    if output.exists() and not output.is_dir():
        raise RenderError(f"{output}: exists and is not a directory")
    _refuse_replacing_other_files(output)
    make_folder(output.parent)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{output.name}.", suffix=".tmp", dir=output.parent))
    except OSError as exc:  # e.g. a read-only folder: the user's path, not a bug
        raise cannot_write(output, exc, folder=True) from None
    give_default_mode(tmp)
    try:
        count = 0
        for k, frame in enumerate(frames):
            iio.imwrite(tmp / f"frame_{k:05d}.png", frame)
            count += 1
        if count == 0:
            raise RenderError(f"{output}: no frames to write")
        if output.exists():  # swap the old folder out, then drop it
            old = Path(tempfile.mkdtemp(prefix=f".{output.name}.", suffix=".old", dir=output.parent))
            os.replace(output, old / output.name)
            os.replace(tmp, output)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, output)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def render_states(
    qpos: np.ndarray,
    output: Path | str,
    fps: float = POLICY_HZ,
    *,
    width: int = 640,
    height: int = 480,
    damage: np.ndarray | None = None,
    flash_threshold: float = 10.0,
    flash_frames: int = 5,
    shadows: bool = False,
) -> Path:
    """Render fighter states qpos (T, F, 35) (a rollout: one row per policy step) to ``output``.

    ``damage`` (T, F): damage received by each fighter per frame (N), shown as red flashes.
    """
    _check_output(output)
    frames = iter_frames(qpos, fps=fps, width=width, height=height, damage=damage,
                         flash_threshold=flash_threshold, flash_frames=flash_frames, shadows=shadows)
    return write_frames(frames, output, fps)


def _check_output(output: Path | str) -> None:
    suffix = Path(output).suffix.lower()
    if suffix not in VIDEO_SUFFIXES and suffix != "":
        raise RenderError(f"{output}: unsupported output; use a .mp4 file or a directory (no suffix) for PNG frames")
    if suffix == "":
        _refuse_replacing_other_files(Path(output))


@dataclass(frozen=True)
class RenderSummary:
    output: str
    label: str
    frames: int
    fps: float
    fighters: int


def retime(qpos: np.ndarray, rate: float, fps: float) -> np.ndarray:
    """Frames of qpos (T, ...) sampled at ``rate`` Hz, shown at ``fps``: frame k is the sample nearest k / fps s,
    so playback stays real-time (no interpolation: a repeated or skipped frame at most)."""
    if abs(rate - fps) < 1e-9:
        return qpos
    n_out = max(int(np.floor((len(qpos) - 1) / rate * fps)) + 1, 1)
    index = np.minimum(np.rint(np.arange(n_out) * rate / fps).astype(np.int64), len(qpos) - 1)
    return qpos[index]


def render_source(
    source: Path | str,
    output: Path | str,
    *,
    clip: str | None = None,
    fps: float | None = None,
    width: int = 640,
    height: int = 480,
    max_frames: int | None = None,
    shadows: bool = False,
) -> RenderSummary:
    """Render a dataset clip (ds.h5: one fighter; duo.h5: the pair), or a bout of a run's policy (a run folder)."""
    from maaip.eval.clips import select_motion

    source = Path(source)
    _check_output(output)  # before any rollout: a wrong request fails at once
    check_frame_size(width, height)
    if max_frames is not None and max_frames < 1:
        raise RenderError(f"--frames must be at least 1, got {max_frames}")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise RenderError(f"--fps must be a positive number, got {fps:g}")
    if source.is_dir():
        if clip is not None:
            raise RenderError(f"{source}: a run folder has no clips (--clip picks one of a ds.h5 or duo.h5); "
                              "leave --clip out to render a bout of its policy")
        return _render_run(source, output, fps=fps, width=width, height=height, max_frames=max_frames,
                           shadows=shadows)
    motion = select_motion(source, clip)
    rate = float(fps) if fps is not None else motion.rate
    qpos = retime(motion.qpos, motion.rate, rate)
    if max_frames is not None:
        qpos = qpos[: int(max_frames)]
    render_states(qpos, output, rate, width=width, height=height, shadows=shadows)
    return RenderSummary(str(output), motion.label, len(qpos), rate, qpos.shape[1])


def _render_run(run: Path, output: Path | str, *, fps: float | None, width: int, height: int,
                max_frames: int | None, shadows: bool) -> RenderSummary:
    """One seeded bout of the run's policy (deterministic means), damage flashes on."""
    from maaip.eval.reports import rollout_run

    steps = int(max_frames) if max_frames is not None else 300
    record = rollout_run(run, n_envs=1, steps=steps, seed=0)
    rate = float(fps) if fps is not None else record.rate
    qpos = retime(record.qpos[:, 0], record.rate, rate)
    damage = retime(record.received[:, 0], record.rate, rate)
    render_states(qpos, output, rate, width=width, height=height, damage=damage, shadows=shadows)
    return RenderSummary(str(output), f"{run.name} policy bout", len(qpos), rate, qpos.shape[1])
