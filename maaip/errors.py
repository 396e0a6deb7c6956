"""Errors the CLI reports as one line with exit code 2 (bad input, not a bug)."""

from __future__ import annotations

import tomllib
from pathlib import Path


class MaaipError(Exception):
    """A problem with the user's input; the message names the file and the problem."""


class OutputError(MaaipError):
    """An output path cannot be written (a file where a folder should be, no permission...)."""


def read_toml(path: Path | str, what: str, error: type[MaaipError] = MaaipError) -> dict:
    """Parse a TOML file; a missing, unreadable or malformed file is ``error`` with one line
    ``"<path>: cannot read <what> (<reason>)"`` or ``"<path>: invalid TOML: <parser message>"``."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: invalid TOML: {' '.join(str(exc).split())}") from None


def require_file(path: Path | str, error: type[MaaipError] = MaaipError) -> Path:
    """``path`` if it is a file; else ``error`` saying it is missing or is a folder."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{path}: is a folder, not a file")
    if not path.is_file():
        raise error(f"{path}: no such file")
    return path
