"""``maaip ingest``: raw capture files -> ``takes.h5`` (read, split actors, clean, resample, write).

One take is one input file, or a group of files named by a ``captures.toml`` manifest
(:func:`maaip.data.manifest.discover_inputs`; two BVH files of one two-person recording form one
two-actor take of kind "joints"). Per take:

* markers (C3D, TSV): read -> :func:`~maaip.data.actors.split_actors` -> manifest time range ->
  :func:`~maaip.data.cleaning.clean_take` -> per clip and actor
  :func:`~maaip.data.resample.resample_positions`;
* joints (BVH): read each file (one actor per file, same rate, cut to the shortest) -> time range ->
  a converter's leading reference pose left out (:func:`~maaip.data.cleaning.leading_reference_frames`)
  -> gap cleaning only -> positions and orientations resampled per clip.

A take that cannot be read is reported as an error (``{"source", "error"}``) and skipped; the others
are written. A file met in a folder that holds other data than trajectories (QTM's 6D, analog or
force TSV exports, a C3D without points: :class:`~maaip.data.capture.NotMarkerData`) is skipped
(``IngestResult.skipped``), not an error. Nothing is written when no take could be read. The file is
written atomically.

Each take's ``report`` (JSON in takes.h5) holds: ``removed`` (frames per reason: ``contact_loss``,
``long_gap``, ``short_clip``, ``time_range``, ``reference_pose``), ``notes`` (what the readers and the
take assembly noticed, as the command prints them), ``flagged_samples`` (per detector), ``filled_samples``,
``frames_in`` / ``frames_kept`` and ``clips`` (``[start, stop)`` frame ranges at the source rate,
after the time range), ``thresholds`` (the :class:`~maaip.data.cleaning.CleaningConfig`),
``rate_out``, ``cutoff_fraction``, and for marker takes ``split`` (actors, marker sets, missing and
extra labels, objects that are not actors).

For scoring a detector against ground truth, :func:`sample_masks` returns the per-sample
``flagged`` and ``removed`` masks of one marker file in the file's own column order.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from maaip.data.actors import GENERIC, Actor, split_actors
from maaip.data.capture import NotMarkerData
from maaip.data.cleaning import CleaningConfig, CleaningResult, clean_take, leading_reference_frames
from maaip.data.manifest import CAPTURE_EXTENSIONS, TakeSpec, discover_inputs
from maaip.data.markersets import MarkerSet, load_markerset
from maaip.data.readers import MIN_CAPTURE_RATE, rate_problem
from maaip.data.resample import CUTOFF_FRACTION, resample_positions, resample_rotations
from maaip.data.takes import HDF5_SUFFIXES, ActorTake, Clip, Take, write_takes
from maaip.errors import MaaipError, counted, require_distinct, require_suffix


class IngestError(MaaipError, ValueError):
    """A take cannot be ingested; the message names the file(s)."""


@dataclass(frozen=True)
class IngestConfig:
    """Settings of one ingest run (recorded in takes.h5 as ``settings``)."""

    rate_out: float = 30.0
    markerset: str | None = None  # a built-in name or a TOML path; None = auto-detect per group
    cleaning: CleaningConfig = field(default_factory=CleaningConfig)
    cutoff_fraction: float = CUTOFF_FRACTION  # anti-alias cutoff, share of the output Nyquist
    null_string: str = "NULL"  # TSV missing-value token

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["cleaning"] = self.cleaning.to_dict()
        return d


#: Most an output rate may exceed a take's capture rate: interpolating further up invents the
#: motion, and --rate 1e6 ran for minutes.
MAX_UPSAMPLING = 10.0


def check_config(config: IngestConfig) -> None:
    """Refuse settings no take can be ingested with (IngestError, one line)."""
    rate = config.rate_out
    if not (math.isfinite(rate) and rate > 0):  # nan passed a plain `<= 0`
        raise IngestError(f"output rate must be positive, got {rate}")
    if rate < MIN_CAPTURE_RATE:  # --rate 1e-9 ended in a LinAlgError in the anti-alias filter
        raise IngestError(f"output rate {rate_problem(rate)}")
    if not (math.isfinite(config.cleaning.max_gap_s) and config.cleaning.max_gap_s >= 0):
        raise IngestError(f"the longest gap to fill must be a finite 0 ms or more, got {config.cleaning.max_gap_s * 1000:g} ms")


def _check_rates(rate_in: float, rate_out: float, source: str) -> None:
    """Refuse a capture rate below 1 Hz (a C3D's POINT:RATE too) and an output rate far above it."""
    if rate_in < MIN_CAPTURE_RATE:
        raise IngestError(f"{source}: capture rate {rate_problem(rate_in)}")
    if rate_out > MAX_UPSAMPLING * rate_in:
        raise IngestError(f"{source}: output rate {rate_out:g} Hz is over {MAX_UPSAMPLING:g} times the capture's "
                          f"{rate_in:g} Hz (interpolated that far up, the clips would be invented motion); give "
                          f"--rate {MAX_UPSAMPLING * rate_in:g} or less")


@dataclass
class TakeSummary:
    """The per-take line of the ingest report (the ``--json`` object's ``takes`` entries)."""

    name: str
    source: str
    format: str
    actors: list[str]
    rate_in: float
    rate_out: float
    frames_in: int
    frames_out: int
    clips: int
    removed: dict[str, int]  # frames each rule removed
    flagged: dict[str, int]  # samples (marker x frame) each detector flagged: filled, or gaps that cut clips
    filled: int  # samples filled (short gaps and flagged samples)
    unmapped: list[str]  # actors whose labels match no marker set (retarget cannot place them)
    notes: list[str] = field(default_factory=list)  # what the readers and the take assembly noticed

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class IngestedTake:
    take: Take
    summary: TakeSummary
    cleaning: CleaningResult


@dataclass
class IngestResult:
    takes: list[TakeSummary]
    errors: list[dict[str, str]]
    output: Path | None  # None when nothing was written
    #: files met in a folder that hold other data than trajectories (QTM's 6D, analog, force TSVs)
    skipped: list[dict[str, str]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"takes": [t.to_dict() for t in self.takes], "errors": list(self.errors),
                "skipped": list(self.skipped)}


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _crop(timestamps: np.ndarray, time_range: tuple[float, float] | None, source: str) -> slice:
    """Frames whose time lies in the manifest's [start, end] (seconds from the first sample)."""
    if time_range is None:
        return slice(0, len(timestamps))
    start, end = float(time_range[0]), float(time_range[1])
    s = int(np.searchsorted(timestamps, start - 1e-9, side="left"))
    e = int(np.searchsorted(timestamps, end + 1e-9, side="right"))
    if e <= s:
        raise IngestError(f"{source}: time range [{start}, {end}] s holds no frame "
                          f"(capture spans {timestamps[0]:.3f}-{timestamps[-1]:.3f} s)")
    return slice(s, e)


def _read(path: Path, spec: TakeSpec, config: IngestConfig):
    from maaip.data.readers import read_capture

    options = {"null_string": config.null_string} if path.suffix.lower() == ".tsv" else {}
    options.update(spec.reader_options())
    return read_capture(path, **options)


def _marker_actors(path: Path, spec: TakeSpec, markerset: MarkerSet | None, config: IngestConfig):
    """Read and split one marker file; the Capture is released on return (only actors stay)."""
    capture = _read(path, spec, config)
    # Residuals are not used downstream: not copying them keeps the peak memory down.
    split = split_actors(capture, markerset, [(a.name, a.prefix) for a in spec.actors] or None, residuals=False)
    notes = list(capture.metadata.get("notes", []))
    return split, capture.timestamps, capture.rate, capture.format, capture.n_frames, notes


def _joint_actors(files: list[Path], spec: TakeSpec, config: IngestConfig):
    by_file = {Path(a.file): a.name for a in spec.actors if a.file is not None}
    if spec.actors and len(by_file) != len(files):
        raise IngestError(f"{files[0]}: the manifest must name one actor per BVH file")
    if by_file:
        files = [f for f in files if f in by_file] or files
        names = [by_file[f] for f in files]
    elif len(spec.actors) == len(files):
        names = [a.name for a in spec.actors]
    else:
        names = ["actor"] if len(files) == 1 else [f.stem for f in files]
    captures = [_read(f, spec, config) for f in files]
    if len(set(names)) != len(names):
        raise IngestError(f"{files[0]}: duplicate actor names {names}")
    rate = captures[0].rate
    for c in captures[1:]:
        if abs(c.rate - rate) > 1e-6 * rate:
            raise IngestError(f"{c.source}: rate {c.rate:g} Hz differs from {rate:g} Hz of {captures[0].source}")
    n = min(c.n_frames for c in captures)
    actors, orientations, parents = [], [], []
    for name, c in zip(names, captures):
        actors.append(Actor(name=name, markerset=None, labels=list(c.labels), columns=list(range(c.n_points)),
                            positions=c.positions[:n].copy()))
        orientations.append(c.orientations[:n] if c.orientations is not None else None)
        parents.append(c.parents)
    notes = [f"{Path(c.source).name}: {note}" if len(captures) > 1 else note
             for c in captures for note in c.metadata.get("notes", [])]
    if any(c.n_frames != n for c in captures):
        notes.append(f"cut to the shortest file: {n} frames")
    return actors, orientations, parents, captures[0].timestamps[:n], rate, n, notes


def ingest_take(spec: TakeSpec, config: IngestConfig | None = None,
                markerset: MarkerSet | None = None) -> IngestedTake:
    """Ingest one take (module docstring). Raises MaaipError (naming the file) when it cannot."""
    config = config or IngestConfig()
    check_config(config)
    files = [Path(f) for f in spec.files]
    if not files:
        raise IngestError(f"take {spec.name!r}: no files")
    source = files[0].as_posix() if len(files) == 1 else " + ".join(f.as_posix() for f in files)
    suffixes = {f.suffix.lower() for f in files}
    if spec.markerset:
        markerset = load_markerset(spec.markerset)
    report: dict[str, Any] = {}
    if suffixes == {".bvh"}:
        actors, orientations, parents, timestamps, rate, frames_in, notes = _joint_actors(files, spec, config)
        fmt, kind, ms_name = "bvh", "joints", "joints"
        cleaning_cfg = replace(config.cleaning, detect=False, key_markers=None)
    elif len(files) == 1:
        split, timestamps, rate, fmt, frames_in, notes = _marker_actors(files[0], spec, markerset, config)
        actors, orientations, parents = split.actors, [None] * len(split.actors), [None] * len(split.actors)
        kind = "markers"
        ms_name = ",".join(dict.fromkeys(a.markerset_name for a in actors))
        cleaning_cfg = config.cleaning
        report["split"] = split.report()
        for actor in actors:
            if actor.markerset is not None and actor.extras:  # the user may have expected them used
                shown = ", ".join(actor.extras[:4]) + (", ..." if len(actor.extras) > 4 else "")
                verb = "are" if len(actor.extras) > 1 else "is"
                notes.append(f"{counted(len(actor.extras), 'label')} of {actor.name} {verb} not in marker set "
                             f"{actor.markerset.name} and {verb} left out ({shown})")
    else:
        raise IngestError(f"{source}: only BVH files can be grouped into one take (one file per marker take)")
    report["notes"] = notes
    _check_rates(float(rate), config.rate_out, source)

    crop = _crop(np.asarray(timestamps), spec.time_range, source)
    reference = 0
    if kind == "joints":
        reference, jump = leading_reference_frames([a.positions[crop] for a in actors])
        if reference:
            crop = slice(crop.start + reference, crop.stop)
            first = f"frame {crop.start}" if reference == 1 else f"frames {crop.start - reference + 1}-{crop.start}"
            notes.append(f"{first} of the motion {'is a' if reference == 1 else 'are a'} reference pose (a "
                         f"joint jumps {jump:.2f} m out of it in one frame, as after a converter's T-pose): left out")
    timestamps = np.asarray(timestamps)[crop]
    if crop != slice(0, frames_in):
        for a in actors:
            a.positions = a.positions[crop]
            a.flags = {k: v[crop] for k, v in a.flags.items()}
        orientations = [o[crop] if o is not None else None for o in orientations]
    cleaning = clean_take(actors, rate, cleaning_cfg)

    actor_takes: dict[str, ActorTake] = {}
    for a, ca, o, par in zip(actors, cleaning.actors, orientations, parents):
        clips = []
        for s, e in cleaning.clips:
            pos, times = resample_positions(ca.positions[s:e], timestamps[s:e], config.rate_out, rate,
                                            config.cutoff_fraction)
            rot = (resample_rotations(o[s:e], timestamps[s:e], config.rate_out, rate, config.cutoff_fraction)
                   if o is not None else None)
            clips.append(Clip(positions=pos, t0=float(times[0]), rate=config.rate_out, orientations=rot))
        actor_takes[a.name] = ActorTake(labels=list(a.labels), markerset=ms_name if kind == "joints"
                                        else a.markerset_name, clips=clips, parents=par,
                                        definition=None if kind == "joints" else a.markerset)

    removed = dict(cleaning.frames_removed)
    outside = frames_in - len(timestamps) - reference
    if outside:
        removed["time_range"] = int(outside)
    if reference:
        removed["reference_pose"] = int(reference)
    frames_out = sum(c.n_frames for c in next(iter(actor_takes.values())).clips) if actor_takes else 0
    unmapped = [n for n, a in actor_takes.items() if kind == "markers" and a.markerset == GENERIC]
    # What the user should know of the take, said once here: printed, in --json and in takes.h5.
    if not cleaning.clips:
        notes.append(f"kept no clip of its {frames_in} frames; retarget has nothing to fit in it")
    notes.extend(f"the labels of {name} match no marker set, so retarget cannot place them: ingest with "
                 "--markerset FILE.toml" for name in unmapped)
    if rate < config.rate_out:
        notes.append(f"was captured at {float(rate):g} Hz, below {config.rate_out:g} Hz: its clips are "
                     "interpolated up (no motion detail added)")
    report.update(cleaning.report())
    report["removed"] = removed
    report["thresholds"] = cleaning_cfg.to_dict()
    report["rate_out"] = config.rate_out
    report["cutoff_fraction"] = config.cutoff_fraction
    take = Take(name=spec.name, sources=[f.as_posix() for f in files], sha256=[sha256(f) for f in files],
                format=fmt, kind=kind, rate_in=float(rate), rate_out=float(config.rate_out), markerset=ms_name,
                actors=actor_takes, report=report)
    summary = TakeSummary(name=spec.name, source=source, format=fmt, actors=list(actor_takes), rate_in=float(rate),
                          rate_out=float(config.rate_out), frames_in=int(frames_in), frames_out=int(frames_out),
                          clips=len(cleaning.clips), removed=removed,
                          flagged={k: int(v) for k, v in cleaning.samples_flagged.items()},
                          filled=int(report["filled_samples"]), unmapped=unmapped, notes=list(notes))
    return IngestedTake(take, summary, cleaning)


def ingest(
    paths: Sequence[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    config: IngestConfig | None = None,
    on_start: Callable[[int, int, str], None] | None = None,
    on_done: Callable[[TakeSummary | None, dict[str, str] | None], None] | None = None,
) -> IngestResult:
    """Ingest every take found under ``paths`` into ``output`` (module docstring).

    ``on_start(index, total, name)`` is called before each take, ``on_done(summary, error)`` after it
    (one of the two is None). Raises MaaipError for problems with the run itself (no input found,
    bad ``--markerset``); per-take problems are collected in ``IngestResult.errors``.
    """
    config = config or IngestConfig()
    check_config(config)
    markerset = load_markerset(config.markerset) if config.markerset else None
    specs = discover_inputs([Path(p) for p in paths])
    if not specs:
        raise IngestError(f"{', '.join(str(p) for p in paths)}: no capture file ({', '.join(CAPTURE_EXTENSIONS)}) "
                          "in it; nothing written")
    require_distinct([output], [f for spec in specs for f in spec.files], IngestError)
    # An .h5 name also keeps the next ingest of its folder from reading it as a capture.
    require_suffix(output, HDF5_SUFFIXES, "the takes file is HDF5", IngestError)
    takes: list[Take] = []
    summaries: list[TakeSummary] = []
    errors: list[dict[str, str]] = []
    skipped: list[dict[str, str]] = []
    used: set[str] = set()
    for k, spec in enumerate(specs):
        if on_start:
            on_start(k, len(specs), spec.name)
        try:
            done = ingest_take(spec, config, markerset)
        except MaaipError as exc:
            source = " + ".join(Path(f).as_posix() for f in spec.files)
            # A QTM companion export met beside the 3D one is skipped; named by the user, an error.
            skip = isinstance(exc, NotMarkerData) and spec.found_in_folder
            (skipped if skip else errors).append({"source": source, ("why" if skip else "error"): str(exc)})
            if on_done:
                on_done(None, None if skip else errors[-1])
            continue
        name, n = done.take.name, 1
        while name in used:  # two files with one stem in different folders
            n += 1
            name = f"{done.take.name}_{n}"
        used.add(name)
        done.take.name = done.summary.name = name
        takes.append(done.take)
        summaries.append(done.summary)
        if on_done:
            on_done(done.summary, None)
    if skipped and not takes and not errors:
        names = ", ".join(Path(entry["source"]).name for entry in skipped)
        raise IngestError(f"{', '.join(str(p) for p in paths)}: no file there holds marker or joint trajectories; "
                          f"nothing written (skipped {names}: other data than trajectories)")
    out = None
    if takes:
        try:
            write_takes(output, takes, settings=config.to_dict())
        except OSError as exc:  # a folder, a read-only place...: a user problem, not a bug
            raise IngestError(f"{output}: cannot write the takes file ({exc.strerror or exc})") from None
        out = Path(output)
    return IngestResult(summaries, errors, out, skipped)


@dataclass
class SampleMasks:
    """Per-sample outcome of cleaning one marker file, in the file's point order (for scoring).

    ``flagged``: removed by a detector. ``removed``: not delivered as recorded (flagged, its frame
    dropped, or the point belongs to no actor). Both (T, M) over all frames of the file.
    """

    labels: list[str]
    flagged: np.ndarray
    removed: np.ndarray
    keep: np.ndarray  # (T,) frames kept in clips
    cleaning: CleaningResult
    actor_columns: dict[str, list[int]]


def sample_masks(path: str | os.PathLike[str], config: IngestConfig | None = None) -> SampleMasks:
    """Read, split and clean one C3D/TSV file and map the per-sample masks back to its columns."""
    from maaip.data.readers import read_capture

    config = config or IngestConfig()
    capture = read_capture(path, null_string=config.null_string)
    markerset = load_markerset(config.markerset) if config.markerset else None
    split = split_actors(capture, markerset)
    labels, (t, m), rate = list(capture.labels), capture.positions.shape[:2], capture.rate
    del capture
    cleaning = clean_take(split.actors, rate, config.cleaning)
    flagged = np.zeros((t, m), dtype=bool)
    removed = np.ones((t, m), dtype=bool)
    for k, a in enumerate(split.actors):
        flagged[:, a.columns] = cleaning.actors[k].flagged
        removed[:, a.columns] = cleaning.removed(k)
    return SampleMasks(labels, flagged, removed, cleaning.keep.copy(), cleaning,
                       {a.name: list(a.columns) for a in split.actors})
