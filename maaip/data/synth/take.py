"""Synthetic takes: script -> motion -> markers -> corruption -> C3D + ground truth.

Files written per take ``<name>``:

* ``<name>.c3d``: the capture as QTM writes it (200 Hz, float storage, mm, residuals).
* ``<name>.truth.npz``: the ground truth (schema ``maaip.synth.truth`` version 1)::

      schema, version        "maaip.synth.truth", 1
      name, rate, seed        take name, Hz, generator seed
      labels (M,)            C3D point labels, in file order (``A_HeadL``...; no prefix when one actor)
      actors (F,)            actor prefixes ("A", "B"; "" for a single actor)
      actor_of_marker (M,)   index into actors
      marker_name (M,)       marker set name of each point (``HeadL``)
      marker_body (M,)       humanoid body it sits on; marker_offset (M, 3): its offset there (m)
      markerset              "qualisys_animation"
      qpos (F, T, 35)        each actor's humanoid pose per frame (float32; the markers were
                             placed from exactly these values)
      codes (T, M) uint8     why each sample is corrupted (0 = clean); reasons (K,) the names
      contact (T,) bool      frames where the fighters touch
      noise_std_m            sensor noise per axis; residual_quantum_m: residual step in the file
      config_json, events_json, bursts_json: corruption settings, the scripted actions
                             (punches with ``landed``), the injected contact-loss bursts

Markers follow from ``qpos`` by forward kinematics: :func:`clean_markers`.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maaip.data.c3d_writer import DEFAULT_RESIDUAL_QUANTUM_MM, residual_quantum_m, write_c3d
from maaip.data.synth import choreography as C
from maaip.data.synth import motion as Mo
from maaip.data.synth import poses as P
from maaip.data.synth.corruption import REASONS, CorruptionConfig, corrupt
from maaip.data.synth.ik import body_point_positions
from maaip.data.synth.markers import MARKERSET, SHADOW_OPTIONAL, SPAR_OPTIONAL, marker_layout, place_markers
from maaip.data.takes import atomic_path, cannot_write, check_writable, make_folder
from maaip.errors import MaaipError

TRUTH_SCHEMA = "maaip.synth.truth"
TRUTH_VERSION = 1
TRUTH_SUFFIX = ".truth.npz"


#: Longest take we generate (the whole take is built in memory).
MAX_SECONDS = 1800.0


class SynthError(MaaipError):
    """Bad synthesis settings, or an unreadable truth file."""


def _check_seconds(seconds: float, least: float, what: str) -> None:
    if not (np.isfinite(seconds) and least <= seconds <= MAX_SECONDS):
        raise SynthError(f"{what} must be between {least:g} and {MAX_SECONDS:g} s, got {seconds}")


@dataclass
class SynthTake:
    """One synthetic take in memory: what the file holds and the truth behind it."""

    name: str
    rate: float
    seed: int
    labels: list[str]
    actors: list[str]
    actor_of_marker: np.ndarray
    marker_name: list[str]
    marker_body: list[str]
    marker_offset: np.ndarray
    qpos: np.ndarray  # (F, T, 35) float64 holding float32 values
    clean: np.ndarray  # (T, M, 3) m, markers by FK
    observed: np.ndarray  # (T, M, 3) m, NaN = missing
    residuals: np.ndarray  # (T, M) m, NaN = missing
    codes: np.ndarray  # (T, M) uint8
    contact: np.ndarray  # (T,)
    config: CorruptionConfig
    events: list[dict] = field(default_factory=list)
    bursts: list[dict] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return int(self.clean.shape[0])

    def summary(self) -> dict:
        counts = {REASONS[k]: int((self.codes == k).sum()) for k in range(1, len(REASONS))}
        punches = [e for e in self.events if e.get("action") == "punch"]
        return {"name": self.name, "actors": len(self.actors), "markers": len(self.labels),
                "frames": self.n_frames, "seconds": round((self.n_frames - 1) / self.rate, 3),
                "rate": self.rate, "corrupted": counts,
                "corrupted_share": round(float((self.codes > 0).mean()), 4),
                "contact_frames": int(self.contact.sum()), "punches": len(punches),
                "punches_landed": sum(bool(p["landed"]) for p in punches)}


def _landed(script: C.Script, qpos: np.ndarray) -> None:
    """Mark punches whose glove touched the opponent's head or chest (sphere model, 5 mm slack)."""
    for punch in script.punches:
        if punch.opponent is None:
            continue
        k0, k1 = int(round(punch.t_start * script.rate)), int(round(punch.t_end * script.rate)) + 1
        side = P.PUNCHES[punch.kind]["hand"]
        glove = body_point_positions(qpos[punch.actor, k0:k1], f"{side}_hand", P.GLOVE_LOCAL)
        if punch.target == "head":
            centre, radius = body_point_positions(qpos[punch.opponent, k0:k1], "head", P.HEAD_LOCAL), P.HEAD_RADIUS
        else:
            centre, radius = body_point_positions(qpos[punch.opponent, k0:k1], "torso", P.CHEST_LOCAL), P.CHEST_RADIUS
        gap = np.linalg.norm(glove - centre, axis=1) - radius - P.GLOVE_RADIUS
        punch.landed = bool(gap.min() <= 0.005)


def _build(script: C.Script, optional: tuple[str, ...], prefixes: list[str], seed: int,
           config: CorruptionConfig) -> SynthTake:
    qpos = Mo.render(script).astype(np.float32).astype(np.float64)  # the truth is what we store
    _landed(script, qpos)
    layout = marker_layout(optional)
    clean = np.concatenate([place_markers(q, layout) for q in qpos], axis=1)
    n_actors = len(prefixes)
    labels = [f"{p}_{m.name}" if p else m.name for p in prefixes for m in layout]
    actor_of = np.repeat(np.arange(n_actors), len(layout)).astype(np.int8)
    names = [m.name for _ in prefixes for m in layout]
    bodies = [m.body for _ in prefixes for m in layout]
    touching = point = impact = None
    if n_actors == 2:
        contacts = Mo.contacts(qpos[0], qpos[1])
        touching, point = contacts.touching, contacts.point
        impact = contacts.speed * script.rate
    rng = np.random.default_rng([seed, 0x5EED, len(script.name)])
    quantum = residual_quantum_m(DEFAULT_RESIDUAL_QUANTUM_MM)
    bad = corrupt(clean, names, actor_of, bodies, script.rate, rng, config, touching, point, quantum, impact)
    events = list(script.events) + [{"action": "punch", **p.to_dict()} for p in script.punches]
    events.sort(key=lambda e: e.get("t", e.get("t_start", 0.0)))
    return SynthTake(
        name=script.name, rate=script.rate, seed=seed, labels=labels, actors=prefixes, actor_of_marker=actor_of,
        marker_name=names, marker_body=bodies, marker_offset=np.array([m.offset for _ in prefixes for m in layout]),
        qpos=qpos, clean=clean, observed=bad.observed, residuals=bad.residuals, codes=bad.codes,
        contact=np.zeros(script.n_frames, dtype=bool) if touching is None else touching, config=config,
        events=events, bursts=bad.bursts,
    )


def make_spar(seconds: float = 20.0, seed: int = 0, config: CorruptionConfig | None = None) -> SynthTake:
    """A two-fighter sparring take (actors ``A`` and ``B``, 44 markers each)."""
    _check_seconds(seconds, 6.0, "sparring take: --seconds")
    return _build(C.spar_script(seconds, seed), SPAR_OPTIONAL, ["A", "B"], seed, config or CorruptionConfig())


def make_shadow(seconds: float = 10.0, seed: int = 0, config: CorruptionConfig | None = None) -> SynthTake:
    """A single-actor shadow-boxing take (46 markers, no label prefix, no contacts)."""
    _check_seconds(seconds, 4.0, "shadow take: --shadow-seconds")
    return _build(C.shadow_script(seconds, seed), SHADOW_OPTIONAL, [""], seed, config or CorruptionConfig())


def write_take(take: SynthTake, out_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write ``<name>.c3d`` and ``<name>.truth.npz`` into ``out_dir`` (atomically each)."""
    out = Path(out_dir)
    c3d_path = out / f"{take.name}.c3d"
    truth_path = out / f"{take.name}{TRUTH_SUFFIX}"
    write_c3d(c3d_path, take.observed, take.labels, take.rate, take.residuals,
              residual_quantum_mm=DEFAULT_RESIDUAL_QUANTUM_MM)
    with atomic_path(truth_path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez_compressed(
                handle, schema=TRUTH_SCHEMA, version=TRUTH_VERSION, name=take.name, rate=take.rate, seed=take.seed,
                labels=np.array(take.labels), actors=np.array(take.actors), actor_of_marker=take.actor_of_marker,
                marker_name=np.array(take.marker_name), marker_body=np.array(take.marker_body),
                marker_offset=take.marker_offset, markerset=MARKERSET, qpos=take.qpos.astype(np.float32),
                codes=take.codes, reasons=np.array(REASONS), contact=take.contact,
                noise_std_m=take.config.noise_std, residual_quantum_m=residual_quantum_m(DEFAULT_RESIDUAL_QUANTUM_MM),
                config_json=json.dumps(take.config.to_dict()), events_json=json.dumps(take.events),
                bursts_json=json.dumps(take.bursts),
            )
    return c3d_path, truth_path


@dataclass
class Truth:
    """A loaded ``.truth.npz`` (fields as in the module docstring; JSON fields decoded)."""

    name: str
    rate: float
    seed: int
    labels: list[str]
    actors: list[str]
    actor_of_marker: np.ndarray
    marker_name: list[str]
    marker_body: list[str]
    marker_offset: np.ndarray
    qpos: np.ndarray
    codes: np.ndarray
    reasons: list[str]
    contact: np.ndarray
    noise_std_m: float
    residual_quantum_m: float
    config: dict
    events: list[dict]
    bursts: list[dict]


def read_truth(path: str | os.PathLike[str]) -> Truth:
    """Load a truth file written by :func:`write_take`; a bad file is a SynthError naming it."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["schema"]) != TRUTH_SCHEMA:
                raise SynthError(f"{path}: not a maaip synth truth file (schema {z['schema']!s})")
            if int(z["version"]) != TRUTH_VERSION:
                raise SynthError(f"{path}: truth version {int(z['version'])}, expected {TRUTH_VERSION}")
            return Truth(
                name=str(z["name"]), rate=float(z["rate"]), seed=int(z["seed"]), labels=[str(s) for s in z["labels"]],
                actors=[str(s) for s in z["actors"]], actor_of_marker=z["actor_of_marker"].astype(int),
                marker_name=[str(s) for s in z["marker_name"]], marker_body=[str(s) for s in z["marker_body"]],
                marker_offset=z["marker_offset"], qpos=z["qpos"].astype(np.float64), codes=z["codes"],
                reasons=[str(s) for s in z["reasons"]], contact=z["contact"], noise_std_m=float(z["noise_std_m"]),
                residual_quantum_m=float(z["residual_quantum_m"]), config=json.loads(str(z["config_json"])),
                events=json.loads(str(z["events_json"])), bursts=json.loads(str(z["bursts_json"])),
            )
    except SynthError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise SynthError(f"{path}: cannot read truth file: {type(exc).__name__}: {exc}") from None


def clean_markers(truth: Truth) -> np.ndarray:
    """(T, M, 3) noise-free marker positions of a truth file, by forward kinematics of its qpos."""
    from maaip.data.markersets import MarkerDef

    out = np.zeros((truth.qpos.shape[1], len(truth.labels), 3))
    for a in range(len(truth.actors)):
        cols = np.flatnonzero(truth.actor_of_marker == a)
        defs = [MarkerDef(truth.marker_name[c], truth.marker_body[c], truth.marker_body[c],
                          tuple(truth.marker_offset[c])) for c in cols]
        out[:, cols] = place_markers(truth.qpos[a], defs)
    return out


#: The takes :func:`synthesize` writes, by file stem.
TAKE_NAMES: tuple[str, ...] = ("spar", "shadow")


def synthesize(out_dir: str | os.PathLike[str], seconds: float = 20.0, shadow_seconds: float = 10.0,
               seed: int = 0, overwrite: bool = False) -> list[dict]:
    """Write the sparring and the shadow-boxing take with their truth; return one summary per take.

    Files already there are replaced only with ``overwrite``: the folder may hold the user's own
    captures (raw_mocap/ invites them), and one may be called ``spar.c3d``.
    """
    _check_seconds(seconds, 6.0, "sparring take: --seconds")
    _check_seconds(shadow_seconds, 4.0, "shadow take: --shadow-seconds")
    if not str(out_dir).strip():  # Path("") is the current folder: "-o $UNSET" wrote the takes there
        raise SynthError("-o: give a folder for the takes (it was empty)")
    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise SynthError(f"{folder}: exists and is not a folder")
    there = [p for name in TAKE_NAMES for p in (folder / f"{name}.c3d", folder / f"{name}{TRUTH_SUFFIX}")
             if p.exists()]
    if there and not overwrite:
        raise SynthError(f"{there[0]}: already exists; nothing written (--force replaces "
                         f"{', '.join(f'{n}.c3d' for n in TAKE_NAMES)} and their truth)")
    for name in TAKE_NAMES:
        for path in (folder / f"{name}.c3d", folder / f"{name}{TRUTH_SUFFIX}"):
            check_writable(path)
    takes = [make_spar(seconds, seed), make_shadow(shadow_seconds, seed)]  # both built before any write
    assert tuple(t.name for t in takes) == TAKE_NAMES
    # The four files are one set (a capture and the truth that describes it): all are written into
    # a staging folder first, so a failure or Ctrl-C leaves the folder as it was, not a new
    # spar.c3d beside an old truth.
    make_folder(folder)
    try:
        staging = Path(tempfile.mkdtemp(prefix=".synth.", suffix=".tmp", dir=folder))
    except OSError as exc:
        raise cannot_write(folder, exc, folder=True) from None
    out = []
    try:
        for take in takes:
            try:
                written = write_take(take, staging)
            except OSError as exc:
                raise SynthError(f"{exc.filename or folder}: cannot write: {exc.strerror or exc}") from None
            c3d_path, truth_path = (folder / p.name for p in written)
            out.append({**take.summary(), "c3d": str(c3d_path), "truth": str(truth_path),
                        "bytes": sum(p.stat().st_size for p in written)})
        for path in sorted(staging.iterdir()):
            os.replace(path, folder / path.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out
