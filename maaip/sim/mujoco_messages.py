"""MuJoCo's warnings, sent to Python logging instead of the user's working folder.

Left to itself MuJoCo prints each warning to stdout and appends it to ``MUJOCO_LOG.TXT`` in
the current folder, so a training run would litter the user's project with a log file and
its console with physics chatter. The bad-state warnings ("the simulation is unstable") are
already handled and counted by :class:`maaip.sim.env.FightEnv` as blow-ups, so they go to
DEBUG; any other warning (a full contact buffer, say) changes the physics silently, so it
goes to WARNING, once per distinct message.
"""

from __future__ import annotations

import logging
import re
import threading

import mujoco

LOGGER = logging.getLogger("maaip.sim.mujoco")

_UNSTABLE = "simulation is unstable"
# "Time = 0.0333." differs on every call; the rest of the text says what happened.
_TIME_SUFFIX = re.compile(r"\s*Time\s*=\s*[-+0-9.eE]+\.?\s*$")
_seen: set[str] = set()
_seen_lock = threading.Lock()  # MuJoCo's batch calls the handler from its worker threads


def log_mujoco_warning(message: str) -> None:
    """The handler MuJoCo calls for each warning (possibly from a worker thread)."""
    if _UNSTABLE in message:
        LOGGER.debug("%s", message)
        return
    key = _TIME_SUFFIX.sub("", message)
    with _seen_lock:
        if key in _seen:
            return
        _seen.add(key)
    LOGGER.warning("MuJoCo: %s", message)


def route_mujoco_warnings() -> None:
    """Install :func:`log_mujoco_warning`, unless the program already set its own handler."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(log_mujoco_warning)
