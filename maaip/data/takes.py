"""``takes.h5``: cleaned, resampled captures, the hand-over from ingest to retargeting.

Layout (schema ``maaip.takes``, version 1)::

    /                      attrs: schema, schema_version, maaip_version, settings (JSON)
    /takes/<take>          attrs: sources (JSON list), sha256 (JSON list), format, kind,
                                  rate_in, rate_out, markerset, actors (JSON list), report (JSON)
    /takes/<take>/<actor>  attrs: labels (JSON list), markerset, parents (JSON, joints only)
    /takes/<take>/<actor>/<clip>/positions     (T, M, 3) float32 m, NaN = no data
    /takes/<take>/<actor>/<clip>/orientations  (T, M, 4) float32 (w, x, y, z), joints only
                           attrs: t0 (s, from the start of the take), rate (Hz)

Clips of the actors of one take are synchronous: clip ``k`` of every actor covers the
same frames. ``kind`` is "markers" (C3D, TSV) or "joints" (BVH joint positions).
Writing is atomic: a temporary file beside the target, renamed when complete.
"""

from __future__ import annotations

import json
import os
import signal
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import h5py
import numpy as np

from maaip import __version__
from maaip.errors import MaaipError, OutputError, one_line, require_file

if TYPE_CHECKING:  # markersets imports the humanoid (mujoco); takes.py is read by rl/ too, which must not
    from maaip.data.markersets import MarkerSet

SCHEMA = "maaip.takes"
SCHEMA_VERSION = 1
HDF5_SUFFIXES = (".h5", ".hdf5")  # what our HDF5 writers take as a name


@dataclass
class Clip:
    """One contiguous stretch of good frames of one actor, at the output rate."""

    positions: np.ndarray  # (T, M, 3) float32, metres
    t0: float
    rate: float
    orientations: np.ndarray | None = None  # (T, M, 4), joints only

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])


@dataclass
class ActorTake:
    """One actor of a take: its point labels and its clips."""

    labels: list[str]
    markerset: str
    clips: list[Clip]
    parents: list[int] | None = None  # joints only
    # Marker actors: the set they were ingested with. A user's TOML travels in the takes file,
    # so retarget needs neither the file nor its path, and uses the offsets that were detected.
    definition: MarkerSet | None = None


@dataclass
class Take:
    """One recording (or a manifest-defined group of files) after ingest."""

    name: str
    sources: list[str]
    sha256: list[str]
    format: str
    kind: str  # "markers" or "joints"
    rate_in: float
    rate_out: float
    markerset: str
    actors: dict[str, ActorTake]
    report: dict[str, Any] = field(default_factory=dict)


def group_name_problem(name: str) -> str | None:
    """Why ``name`` cannot be one HDF5 group name (takes.h5 stores each take and actor as one), or None."""
    if not name.strip():
        return "may not be empty"
    if name in (".", ".."):
        return f"may not be {name!r}"  # HDF5 reads it as a path: the group itself or its parent
    if "/" in name:
        return "may not contain '/'"
    if "\0" in name:
        return "may not contain a NUL character"  # HDF5 would cut the name there
    return None


def cannot_write(target: Path, exc: OSError, folder: bool = False) -> OutputError:
    """The one-line error for an unwritable ``target`` (a file, or a ``folder``), naming the file
    that stands where a folder should (the usual cause: ``--out ds.h5``)."""
    for parent in (target, *target.parents):
        if parent.exists():
            if parent == target and target.is_dir() != folder:
                return OutputError(f"{target}: cannot write: it is a "
                                   f"{'file, not a folder' if folder else 'folder, not a file'}")
            if not parent.is_dir():
                return OutputError(f"{target}: cannot write: {parent} is a file, not a folder")
            break
    return OutputError(f"{target}: cannot write ({exc.strerror or exc})")


def check_writable(target: Path | str, folder: bool = False) -> None:
    """Refuse, before any work, a ``target`` file (or ``folder``) that cannot be written: a folder
    (a file) stands there, or a file stands where one of its folders should (:class:`OutputError`,
    as :func:`atomic_path` or :func:`make_folder` would say at the end)."""
    target = Path(target)
    for parent in (target, *target.parents):
        if parent.exists():
            if parent.is_dir() != folder if parent == target else not parent.is_dir():
                raise cannot_write(target, OSError(), folder=folder)
            return


def make_folder(path: Path | str) -> Path:
    """``path`` as a folder, made with its parents if missing; :class:`OutputError` if it cannot be."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise cannot_write(path, exc, folder=True) from None
    return path


def give_default_mode(path: Path) -> None:
    """Give a ``tempfile.mkstemp`` file or ``mkdtemp`` folder (private: 0600 / 0700) the mode a
    plain ``open()`` or ``mkdir()`` would have, so what we rename into place is as shareable as
    anything else the user writes."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, (0o777 if path.is_dir() else 0o666) & ~umask)


#: SIGINT / SIGTERM received since the outermost :func:`atomic_path` block began.
_stop_signals: list[int] = []


def _stop(signum: int) -> BaseException:
    """What a stop signal raises: Ctrl-C as Python would, ``kill`` as exit 143 (so ``finally``
    blocks run and no temporary file is left; by default it ends the process on the spot)."""
    return KeyboardInterrupt() if signum == signal.SIGINT else SystemExit(128 + signum)


def _on_stop_signal(signum: int, frame: object) -> None:
    _stop_signals.append(signum)
    raise _stop(signum)


@contextmanager
def _stop_signals_noted() -> Iterator[None]:
    """Route SIGINT / SIGTERM through :func:`_on_stop_signal` while the block runs, unless someone
    else handles them (the trainer stops after its iteration) or an outer block does. Main thread only."""
    defaults = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
    previous = {}
    try:
        for signum, default in defaults.items():
            if signal.getsignal(signum) is default:
                previous[signum] = signal.signal(signum, _on_stop_signal)
    except ValueError:  # not the main thread
        pass
    if previous:
        _stop_signals.clear()
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if previous:
            _stop_signals.clear()


@contextmanager
def atomic_path(target: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    On any exception the temporary file is removed and ``target`` is left untouched; a path
    that cannot be written (a file where its folder should be, a folder at ``target``) is an
    :class:`~maaip.errors.OutputError`. A Ctrl-C or ``kill`` while the block runs never ends in a
    rename: Python drops an exception raised inside a weakref callback ("Exception ignored in"),
    where h5py often is when the signal comes, so the write went on and replaced the user's file.
    """
    target = Path(target)
    make_folder(target.parent)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:  # e.g. a read-only folder: the user's path, not a bug
        raise cannot_write(target, exc) from None
    os.close(fd)
    tmp = Path(tmp_name)
    give_default_mode(tmp)
    try:
        with _stop_signals_noted():
            yield tmp
            if _stop_signals:  # a signal came, and its exception was swallowed
                raise _stop(_stop_signals[-1])
        try:
            os.replace(tmp, target)
        except OSError as exc:  # e.g. a folder already at ``target``
            raise cannot_write(target, exc) from None
    finally:
        if tmp.exists():
            tmp.unlink()


def write_takes(path: Path | str, takes: list[Take], settings: dict[str, Any] | None = None) -> None:
    """Write ``takes`` to ``path`` atomically."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["schema"] = SCHEMA
        h5.attrs["schema_version"] = SCHEMA_VERSION
        h5.attrs["maaip_version"] = __version__
        h5.attrs["settings"] = json.dumps(settings or {})
        root = h5.create_group("takes")
        for take in takes:
            g = root.create_group(take.name)
            g.attrs.update(
                sources=json.dumps(take.sources), sha256=json.dumps(take.sha256), format=take.format,
                kind=take.kind, rate_in=float(take.rate_in), rate_out=float(take.rate_out),
                markerset=take.markerset, actors=json.dumps(list(take.actors)), report=json.dumps(take.report),
            )
            for actor_name, actor in take.actors.items():
                a = g.create_group(actor_name)
                a.attrs["labels"] = json.dumps(actor.labels)
                a.attrs["markerset"] = actor.markerset
                if actor.parents is not None:
                    a.attrs["parents"] = json.dumps(actor.parents)
                if actor.definition is not None:
                    a.attrs["markerset_definition"] = json.dumps(actor.definition.to_document())
                for k, clip in enumerate(actor.clips):
                    c = a.create_group(f"clip_{k:03d}")
                    c.attrs["t0"] = float(clip.t0)
                    c.attrs["rate"] = float(clip.rate)
                    _dataset(c, "positions", clip.positions)
                    if clip.orientations is not None:
                        _dataset(c, "orientations", clip.orientations)


def _dataset(group: h5py.Group, name: str, array: np.ndarray) -> None:
    array = np.asarray(array, dtype=np.float32)
    chunks = (min(len(array), 256), *array.shape[1:]) if len(array) else None
    group.create_dataset(name, data=array, compression="gzip", compression_opts=1, chunks=chunks)


def read_takes(path: Path | str) -> list[Take]:
    """Read every take of a ``takes.h5``; a file of another kind, or a damaged one, is a MaaipError."""
    path = require_file(path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise MaaipError(f"{path}: not a readable HDF5 file ({one_line(exc)})") from None
    with h5:
        if h5.attrs.get("schema") != SCHEMA:
            raise MaaipError(f"{path}: not a maaip takes file (schema {h5.attrs.get('schema')!r})")
        if str(h5.attrs.get("schema_version", -1)) != str(SCHEMA_VERSION):
            raise MaaipError(f"{path}: takes schema version {h5.attrs.get('schema_version')} is not {SCHEMA_VERSION}")
        try:
            return [_read_take(name, g) for name, g in h5["takes"].items()]
        except MaaipError as exc:
            raise MaaipError(f"{path}: {exc}") from None
        # h5py says KeyError for a missing group or attribute, OSError for a chunk it cannot
        # decode; json and float() say ValueError: each means a damaged (or hand-edited) file.
        except (KeyError, OSError, ValueError, TypeError) as exc:
            raise MaaipError(f"{path}: damaged takes file ({one_line(exc)})") from None


def _read_take(name: str, g: h5py.Group) -> Take:
    from maaip.data.markersets import markerset_from_document

    actors = {}
    for actor_name in json.loads(g.attrs["actors"]):
        a = g[actor_name]
        labels = json.loads(a.attrs["labels"])
        clips = []
        for clip_name in sorted(a.keys()):
            c = a[clip_name]
            clip = Clip(positions=c["positions"][()], t0=float(c.attrs["t0"]), rate=float(c.attrs["rate"]),
                        orientations=c["orientations"][()] if "orientations" in c else None)
            where = f"take {name} actor {actor_name} {clip_name}"
            if clip.positions.ndim != 3 or clip.positions.shape[1:] != (len(labels), 3):
                raise MaaipError(f"{where}: positions {clip.positions.shape} do not match {len(labels)} labels")
            if not (np.isfinite(clip.rate) and clip.rate > 0):
                raise MaaipError(f"{where}: rate {clip.rate} is not a positive number of frames a second")
            clips.append(clip)
        parents = json.loads(a.attrs["parents"]) if "parents" in a.attrs else None
        definition = (markerset_from_document(json.loads(a.attrs["markerset_definition"]),
                                              f"take {name} actor {actor_name}")
                      if "markerset_definition" in a.attrs else None)  # files before it: the set's name only
        actors[actor_name] = ActorTake(labels, str(a.attrs["markerset"]), clips, parents, definition)
    return Take(
        name=name, sources=json.loads(g.attrs["sources"]), sha256=json.loads(g.attrs["sha256"]),
        format=str(g.attrs["format"]), kind=str(g.attrs["kind"]), rate_in=float(g.attrs["rate_in"]),
        rate_out=float(g.attrs["rate_out"]), markerset=str(g.attrs["markerset"]), actors=actors,
        report=json.loads(g.attrs["report"]),
    )
