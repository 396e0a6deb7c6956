"""The OpenGL backend MuJoCo renders with (``MUJOCO_GL``), decided before mujoco is imported.

mujoco reads ``MUJOCO_GL`` once, at import, and a value it does not know ends that import in a
RuntimeError: so a typo broke every command that simulates, as a traceback. The CLI checks the
value first (:func:`setting_problem`); :mod:`maaip.eval.render` picks its backend here.
"""

from __future__ import annotations

import ctypes.util
import os
import platform

#: What mujoco's import takes on this system (its gl_context module), besides the empty string.
_OFF = ("disable", "disabled", "off", "false", "0")
_ON = ("enable", "enabled", "on", "true", "1", "glfw")
_PER_SYSTEM = {"Linux": ("glx", "egl", "osmesa"), "Windows": ("wgl",), "Darwin": ("cgl",)}


def setting_problem() -> str | None:
    """Why ``MUJOCO_GL`` as set would stop mujoco's import, in one line; None if it would not."""
    value = os.environ.get("MUJOCO_GL", "").strip().lower()
    valid = ("", *_OFF, *_ON, *_PER_SYSTEM.get(platform.system(), ()))
    if value in valid:
        return None
    return (f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not an OpenGL backend mujoco knows; "
            "set MUJOCO_GL=egl (or osmesa, software) for rendering without a display, or unset it")


def choose_backend() -> str:
    """The backend to render with: ``MUJOCO_GL`` when it names one, else EGL when libEGL is
    found, else OSMesa when libOSMesa is (EGL otherwise: it fails later with an install hint)."""
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested in ("egl", "osmesa", "glfw", "glx"):
        return "glfw" if requested == "glx" else requested
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    return "egl"
