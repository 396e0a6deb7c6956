"""Errors the CLI reports as one line with exit code 2 (bad input, not a bug)."""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path


def counted(n: int, noun: str) -> str:
    """``n`` and ``noun``, plural unless ``n`` is 1: "1 take", "3 takes" (for messages)."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def one_line(message: object) -> str:
    """A (library's) message on one line, for quoting in ours, so errors never carry tracebacks or
    dumps (a KeyError's without the quotes its str() adds)."""
    text = message.args[0] if isinstance(message, KeyError) and message.args else message
    return " ".join(str(text).split())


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
        raise error(f"{path}: invalid TOML: {one_line(exc)}") from None


def require_file(path: Path | str, error: type[MaaipError] = MaaipError) -> Path:
    """``path`` if it is a file; else ``error`` saying it is missing or is a folder."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{path}: is a folder, not a file")
    if not path.is_file():
        raise error(f"{path}: no such file")
    return path


def require_distinct(outputs: Sequence[Path | str], inputs: Sequence[Path | str] = (),
                     error: type[MaaipError] = MaaipError) -> None:
    """Refuse an output path that is one of the command's inputs or another of its outputs: writing
    it would replace what the user gave (``-o spar.c3d``) or the output written just before."""
    given = {Path(p).resolve() for p in inputs}
    written: set[Path] = set()
    for output in outputs:
        key = Path(output).resolve()
        if key in given:
            raise error(f"{output}: is also an input of this command; nothing written (give another output path)")
        if key in written:
            raise error(f"{output}: is given for two outputs; nothing written (give each its own path)")
        written.add(key)


def require_suffix(output: Path | str, suffixes: str | tuple[str, ...], written_as: str,
                   error: type[MaaipError] = OutputError) -> Path:
    """``output`` if it ends in one of ``suffixes`` (any case); else ``error``. A writer that took
    any name would put its format under another one's (``export RUN -o ds.h5`` replaced a dataset
    with ONNX, ``ingest -o RUN/checkpoints/last.pt`` a checkpoint with takes)."""
    if str(output).endswith(("/", "\\")):  # Path() drops the slash: "-o fighter.onnx/" wrote a file
        raise error(f"{output}: ends in a slash, as a folder does; {written_as}: give a file name (nothing written)")
    output = Path(output)
    suffixes = (suffixes,) if isinstance(suffixes, str) else suffixes
    if output.suffix.lower() not in suffixes:
        raise error(f"{output}: {written_as}; name it *{suffixes[0]} (nothing written)")
    return output
