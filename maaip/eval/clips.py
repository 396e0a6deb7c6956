"""Pick one clip (ds.h5) or one synchronous pair (duo.h5) out of a training dataset.

``--clip`` accepts a clip's name, its index in the file, or, for an interaction dataset, the
name of either fighter's clip or the pair's common name prefix (``spar/clip000`` for
``spar/clip000/A`` + ``spar/clip000/B``). Files are read with the validating readers of
:mod:`maaip.data.datasets`, so a stale or corrupt file is refused with their one-line error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from maaip.data.datasets import SCHEMA_INTERACTION, SCHEMA_SINGLE, DatasetError, read_interaction, read_single
from maaip.errors import one_line, require_file

_SHOWN_NAMES = 6


@dataclass(frozen=True)
class SelectedMotion:
    """The motion of one dataset entry, ready to render or export.

    qpos: (T, F, 35) states of its F fighters (1 for a ds.h5 clip, 2 for a duo.h5 pair).
    names: the F clip names, fighter order.
    """

    source: str
    kind: str  # "single" or "interaction"
    index: int
    names: tuple[str, ...]
    rate: float
    qpos: np.ndarray

    @property
    def label(self) -> str:
        return " + ".join(self.names)


def dataset_kind(path: Path | str) -> str:
    """"single" (ds.h5) or "interaction" (duo.h5), read from the file's schema attribute."""
    path = require_file(path, DatasetError)
    try:
        with h5py.File(path, "r") as h5:
            schema = h5.attrs.get("schema", "")
    except OSError as exc:
        raise DatasetError(f"{path}: not a readable HDF5 file ({one_line(exc)})") from None
    schema = schema.decode() if isinstance(schema, bytes) else str(schema)
    if schema == SCHEMA_SINGLE:
        return "single"
    if schema == SCHEMA_INTERACTION:
        return "interaction"
    raise DatasetError(f"{path}: is a {schema or 'non-maaip'!r} file, expected a ds.h5 ({SCHEMA_SINGLE}) "
                       f"or duo.h5 ({SCHEMA_INTERACTION}) dataset")


def _common_prefix(a: str, b: str) -> str:
    prefix = os.path.commonprefix([a, b])
    return prefix.rstrip("/_-. ") if prefix != a else a


def _find(path: Path | str, clip: str | None, candidates: list[list[str]]) -> int:
    """Index of the entry whose names (any of them) match ``clip``."""
    if not candidates:
        raise DatasetError(f"{path}: the dataset holds no clips")
    if clip is None:
        return 0
    text = clip.strip()
    if text.lstrip("-").isdigit():
        k = int(text)
        if not -len(candidates) <= k < len(candidates):
            raise DatasetError(f"{path}: clip index {k} is out of range (0..{len(candidates) - 1})")
        return k % len(candidates)
    for k, names in enumerate(candidates):
        if text in names:
            return k
    shown = ", ".join(names[0] for names in candidates[:_SHOWN_NAMES])
    more = f", … ({len(candidates)} in all)" if len(candidates) > _SHOWN_NAMES else ""
    raise DatasetError(f"{path}: no clip named {text!r} (clips: {shown}{more})")


def select_motion(path: Path | str, clip: str | None = None) -> SelectedMotion:
    """The clip (ds.h5) or pair (duo.h5) named or indexed by ``clip`` (the first one if None)."""
    kind = dataset_kind(path)
    if kind == "single":
        ds = read_single(path)
        k = _find(path, clip, [[c.name] for c in ds.clips])
        c = ds.clips[k]
        return SelectedMotion(str(path), kind, k, (c.name,), float(c.rate), c.qpos[:, None, :].copy())
    duo = read_interaction(path)
    k = _find(path, clip, [[_common_prefix(a.name, b.name), a.name, b.name] for a, b in duo.pairs])
    a, b = duo.pairs[k]
    return SelectedMotion(str(path), kind, k, (a.name, b.name), float(a.rate), np.stack([a.qpos, b.qpos], axis=1))


def fighter_of(motion: SelectedMotion, clip: str | None, fighter: int | None) -> int:
    """Which fighter of ``motion`` to use: ``fighter`` if given, else the one ``clip`` names, else 0."""
    n = motion.qpos.shape[1]
    named = motion.names.index(clip.strip()) if clip is not None and clip.strip() in motion.names else None
    if fighter is not None:
        if not 0 <= fighter < n:
            allowed = "0" if n == 1 else f"0..{n - 1}"
            raise DatasetError(f"{motion.source}: --fighter {fighter} is not in {allowed} "
                               f"({motion.kind} dataset, {n} fighter{'s' if n > 1 else ''} per clip)")
        if named is not None and named != fighter:  # it exported the other fighter without a word
            raise DatasetError(f"{motion.source}: --clip {clip.strip()} is fighter {named}, not --fighter {fighter} "
                               "(give one of the two)")
        return fighter
    return 0 if named is None else named
