"""The training datasets: retargeted motion and its observation transitions (HDF5).

Two kinds, one layout style (schema ``maaip.single`` / ``maaip.interaction``, version 1)::

    /                        attrs: schema, schema_version, obs_spec_hash, maaip_version,
                                    sources (JSON), settings (JSON), extra attrs (JSON values)
    /clips/<k>               single: one actor's clip; attrs name, take, actor, rate, errors (JSON)
    /pairs/<k>/fighter<i>    interaction: the two synchronous clips of fighter 0 and 1
        qpos (T, 35)  qvel (T, 34)  body_pos (T, 15, 3)  body_quat (T, 15, 4)
        body_linvel (T, 15, 3)  body_angvel (T, 15, 3)
    /transitions             single:      obs (N, 223), next_obs (N, 223), clip_index (N,)
                             interaction: obs (2, N, 274), next_self_obs (2, N, 223),
                                          clip_index (N,), qpos (N, 2, 35), qvel (N, 2, 34)

Transitions are frames t -> t+1 inside a clip, never across clips. Observations come from
:mod:`maaip.sim.observations` applied to the simulator's own body states
(:func:`maaip.sim.kinematics.body_states_from_motion`), so a dataset frame put into the
environment observes exactly as stored. ``obs_spec_hash`` is ``FULL_SPEC.hash``: a file made
by code with other observation features is refused.
"""

from __future__ import annotations

import json
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from maaip import __version__
from maaip.data.takes import HDF5_SUFFIXES, atomic_path, check_writable
from maaip.errors import MaaipError, one_line, require_distinct, require_file, require_suffix
from maaip.sim.humanoid import QPOS_SIZE, QVEL_SIZE
from maaip.sim.kinematics import body_states_from_motion, motion_qvel
from maaip.sim.observations import FULL_SIZE, FULL_SPEC, SELF_SIZE, BodyStates, observe, observe_self
from maaip.sim.scene import POLICY_HZ

SCHEMA_SINGLE = "maaip.single"
SCHEMA_INTERACTION = "maaip.interaction"
SCHEMA_VERSION = 1
_BODY_FIELDS = ("pos", "quat", "linvel", "angvel")

__all__ = [
    "DatasetError", "MotionClip", "SingleDataset", "InteractionDataset", "build_single", "build_interaction",
    "write_single", "write_interaction", "read_single", "read_interaction", "motion_qvel", "require_policy_rate",
    "check_dataset_outputs",
]


class DatasetError(MaaipError):
    """A dataset file is missing, of the wrong kind, stale or corrupt."""


@dataclass
class MotionClip:
    """One actor's retargeted motion at ``rate`` Hz, in MuJoCo coordinates."""

    name: str
    take: str
    actor: str
    rate: float
    qpos: np.ndarray  # (T, 35): root position, root quaternion (w, x, y, z), 28 hinges
    qvel: np.ndarray | None = None  # (T, 34); None: computed by motion_qvel
    errors: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.qpos = np.asarray(self.qpos, dtype=np.float64)
        if self.qpos.ndim != 2 or self.qpos.shape[1] != QPOS_SIZE or len(self.qpos) < 2:
            raise DatasetError(f"clip {self.name}: qpos must be (T >= 2, {QPOS_SIZE}), got {self.qpos.shape}")
        if self.qvel is None:
            self.qvel = motion_qvel(self.qpos, self.rate)
        self.qvel = np.asarray(self.qvel, dtype=np.float64)
        if self.qvel.shape != (len(self.qpos), QVEL_SIZE):
            raise DatasetError(f"clip {self.name}: qvel must be ({len(self.qpos)}, {QVEL_SIZE}), got {self.qvel.shape}")

    @property
    def n_frames(self) -> int:
        return len(self.qpos)

    def body_states(self) -> BodyStates:
        return body_states_from_motion(self.qpos, self.qvel)


@dataclass
class SingleDataset:
    """Single-actor transitions (o_self_t, o_self_t+1) for the motion prior."""

    clips: list[MotionClip]
    obs: np.ndarray  # (N, 223) float32
    next_obs: np.ndarray  # (N, 223) float32
    clip_index: np.ndarray  # (N,) int32
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def n_transitions(self) -> int:
        return len(self.obs)


@dataclass
class InteractionDataset:
    """Two-actor transitions (o_t, o_self_t+1) per fighter, and the paired states."""

    pairs: list[tuple[MotionClip, MotionClip]]
    obs: np.ndarray  # (2, N, 274) float32
    next_self_obs: np.ndarray  # (2, N, 223) float32
    clip_index: np.ndarray  # (N,) int32
    qpos: np.ndarray  # (N, 2, 35) state of both fighters at frame t
    qvel: np.ndarray  # (N, 2, 34)
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def n_transitions(self) -> int:
        return self.obs.shape[1]


def _base_attrs(schema: str, attrs: dict[str, Any] | None) -> dict[str, Any]:
    out = dict(attrs or {})
    out.update(schema=schema, schema_version=SCHEMA_VERSION, obs_spec_hash=FULL_SPEC.hash, maaip_version=__version__)
    return out


def build_single(clips: list[MotionClip], attrs: dict[str, Any] | None = None) -> SingleDataset:
    """Observe every clip with the simulator's features and pair consecutive frames."""
    obs, next_obs, index = [], [], []
    for k, clip in enumerate(clips):
        o_self = observe_self(clip.body_states())
        obs.append(o_self[:-1])
        next_obs.append(o_self[1:])
        index.append(np.full(clip.n_frames - 1, k, dtype=np.int32))
    return SingleDataset(
        clips=list(clips), obs=_concat(obs, SELF_SIZE), next_obs=_concat(next_obs, SELF_SIZE),
        clip_index=np.concatenate(index) if index else np.zeros(0, np.int32),
        attrs=_base_attrs(SCHEMA_SINGLE, attrs),
    )


def build_interaction(pairs: list[tuple[MotionClip, MotionClip]], attrs: dict[str, Any] | None = None) -> InteractionDataset:
    """Observe both fighters of each synchronous pair of clips, each against the other."""
    obs: list[list[np.ndarray]] = [[], []]
    next_self: list[list[np.ndarray]] = [[], []]
    qpos, qvel, index = [], [], []
    for k, (a, b) in enumerate(pairs):
        if a.n_frames != b.n_frames or a.rate != b.rate:
            raise DatasetError(f"pair {a.name} / {b.name}: clips must be synchronous "
                               f"({a.n_frames} vs {b.n_frames} frames at {a.rate} vs {b.rate} Hz)")
        states = (a.body_states(), b.body_states())
        for i in (0, 1):
            obs[i].append(observe(states[i], states[1 - i])[:-1])
            next_self[i].append(observe_self(states[i])[1:])
        qpos.append(np.stack([a.qpos[:-1], b.qpos[:-1]], axis=1))
        qvel.append(np.stack([a.qvel[:-1], b.qvel[:-1]], axis=1))
        index.append(np.full(a.n_frames - 1, k, dtype=np.int32))
    out_attrs = dict(attrs or {})
    out_attrs.setdefault("fighters", [[a.actor, b.actor] for a, b in pairs])
    return InteractionDataset(
        pairs=list(pairs),
        obs=np.stack([_concat(obs[i], FULL_SIZE) for i in (0, 1)]),
        next_self_obs=np.stack([_concat(next_self[i], SELF_SIZE) for i in (0, 1)]),
        clip_index=np.concatenate(index) if index else np.zeros(0, np.int32),
        qpos=np.concatenate(qpos) if qpos else np.zeros((0, 2, QPOS_SIZE)),
        qvel=np.concatenate(qvel) if qvel else np.zeros((0, 2, QVEL_SIZE)),
        attrs=_base_attrs(SCHEMA_INTERACTION, out_attrs),
    )


def require_policy_rate(path: Path | str, clips: list[MotionClip], error: type[MaaipError] = DatasetError) -> None:
    """Refuse a dataset for imitation unless its clips are at the fighters' policy rate.

    A dataset transition spans one frame of its clip, a simulated one one policy step
    (1 / ``POLICY_HZ`` s); at another rate the discriminators would tell the two apart by their
    speed alone. Rendering and BVH export take any rate.
    """
    rates = sorted({clip.rate for clip in clips if abs(clip.rate - POLICY_HZ) > 1e-6 * POLICY_HZ})
    if rates:
        raise error(f"{path}: its clips are at {', '.join(f'{r:g}' for r in rates)} Hz, but the fighters act at "
                    f"{POLICY_HZ} Hz (a transition is one policy step): ingest with --rate {POLICY_HZ} "
                    "(the default) and retarget again")


def _concat(parts: list[np.ndarray], width: int) -> np.ndarray:
    return np.concatenate(parts).astype(np.float32) if parts else np.zeros((0, width), np.float32)


# ---------------------------------------------------------------------------- writing
def _array(group: h5py.Group, name: str, data: np.ndarray, dtype: Any = None) -> None:
    data = np.asarray(data, dtype=dtype)
    group.create_dataset(name, data=data, compression="gzip", compression_opts=4, shuffle=True,
                         chunks=True if data.size else None)


def _write_attrs(h5: h5py.File, attrs: dict[str, Any]) -> None:
    for key, value in attrs.items():
        h5.attrs[key] = value if isinstance(value, (str, int, float, np.integer, np.floating)) else json.dumps(value)


def _write_clip(group: h5py.Group, clip: MotionClip) -> None:
    group.attrs.update(name=clip.name, take=clip.take, actor=clip.actor, rate=float(clip.rate),
                       errors=json.dumps({k: float(v) for k, v in clip.errors.items()}))
    _array(group, "qpos", clip.qpos, np.float64)
    _array(group, "qvel", clip.qvel, np.float64)
    states = clip.body_states()
    for name in _BODY_FIELDS:
        _array(group, f"body_{name}", getattr(states, name), np.float32)


def check_dataset_outputs(single: Path | str, interaction: Path | str, takes: Path | str) -> None:
    """Refuse, before minutes of fitting, dataset paths that would replace the takes file, each
    other, or a file of another format (``--single RUN/checkpoints/last.pt``), or that cannot be
    written (a folder there, a file where a folder should be)."""
    for path in (single, interaction):
        require_suffix(path, HDF5_SUFFIXES, "a dataset is HDF5", DatasetError)
        check_writable(path)
    require_distinct([single, interaction], [takes], DatasetError)


def _fill_single(h5: h5py.File, ds: SingleDataset) -> None:
    _write_attrs(h5, ds.attrs)
    clips = h5.create_group("clips")
    for k, clip in enumerate(ds.clips):
        _write_clip(clips.create_group(f"{k:04d}"), clip)
    tr = h5.create_group("transitions")
    _array(tr, "obs", ds.obs, np.float32)
    _array(tr, "next_obs", ds.next_obs, np.float32)
    _array(tr, "clip_index", ds.clip_index, np.int32)


def _fill_interaction(h5: h5py.File, ds: InteractionDataset) -> None:
    _write_attrs(h5, ds.attrs)
    pairs = h5.create_group("pairs")
    for k, pair in enumerate(ds.pairs):
        g = pairs.create_group(f"{k:04d}")
        for i, clip in enumerate(pair):
            _write_clip(g.create_group(f"fighter{i}"), clip)
    tr = h5.create_group("transitions")
    _array(tr, "obs", ds.obs, np.float32)
    _array(tr, "next_self_obs", ds.next_self_obs, np.float32)
    _array(tr, "clip_index", ds.clip_index, np.int32)
    _array(tr, "qpos", ds.qpos, np.float64)
    _array(tr, "qvel", ds.qvel, np.float64)


def write_single(path: Path | str, ds: SingleDataset) -> None:
    """Write a single-actor dataset atomically (nothing appears under ``path`` on failure)."""
    write_datasets(single=(path, ds))


def write_interaction(path: Path | str, ds: InteractionDataset) -> None:
    """Write an interaction dataset atomically."""
    write_datasets(interaction=(path, ds))


def write_datasets(single: tuple[Path | str, SingleDataset] | None = None,
                   interaction: tuple[Path | str, InteractionDataset] | None = None) -> None:
    """Write the datasets of one retarget together: both files are written in full beside their
    targets before either is renamed into place, so a failure (or Ctrl-C) while writing leaves
    the user's earlier ``ds.h5`` and ``duo.h5`` as they were, not a new one beside an old one."""
    with ExitStack() as stack:
        for item, fill in ((single, _fill_single), (interaction, _fill_interaction)):
            if item is not None:
                tmp = stack.enter_context(atomic_path(item[0]))
                with h5py.File(tmp, "w") as h5:
                    fill(h5, item[1])


# ---------------------------------------------------------------------------- reading
def _read_attrs(h5: h5py.File) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in h5.attrs.items():
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, str) and key not in ("schema", "obs_spec_hash", "maaip_version"):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                pass
        out[key] = value.item() if isinstance(value, np.generic) else value
    return out


def _open(path: Path | str, schema: str) -> tuple[h5py.File, dict[str, Any]]:
    path = require_file(path, DatasetError)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{path}: not a readable HDF5 file ({one_line(exc)})") from None
    attrs = _read_attrs(h5)
    problem = None
    if attrs.get("schema") != schema:
        problem = f"is a {attrs.get('schema', 'non-maaip')!r} file, expected {schema!r}"
    elif attrs.get("schema_version") != SCHEMA_VERSION:
        problem = f"schema version {attrs.get('schema_version')} is not {SCHEMA_VERSION}"
    elif attrs.get("obs_spec_hash") != FULL_SPEC.hash:
        problem = (f"observation spec {attrs.get('obs_spec_hash')} does not match this code's {FULL_SPEC.hash} "
                   "(made by another version of maaip: rebuild it with `maaip retarget`)")
    if problem:
        h5.close()
        raise DatasetError(f"{path}: {problem}")
    return h5, attrs


def _checked(path: Path | str, group: h5py.Group, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    if name not in group:
        raise DatasetError(f"{path}: missing {group.name}/{name}")
    try:
        data = group[name][()]
    except OSError as exc:  # a chunk h5py cannot decode: bytes overwritten, or a copy gone wrong
        raise DatasetError(f"{path}: {group.name}/{name} cannot be read, the file is damaged "
                           f"({one_line(exc)})") from None
    if data.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, data.shape)):
        raise DatasetError(f"{path}: {group.name}/{name} has shape {data.shape}, expected {shape}")
    if data.dtype.kind == "f" and not np.isfinite(data).all():
        raise DatasetError(f"{path}: {group.name}/{name} contains NaN or infinite values")
    return data


def _read_clip(path: Path | str, g: h5py.Group) -> MotionClip:
    qpos = _checked(path, g, "qpos", (None, QPOS_SIZE))
    qvel = _checked(path, g, "qvel", (len(qpos), QVEL_SIZE))
    a = _read_attrs(g)  # type: ignore[arg-type]
    for key in ("name", "take", "actor", "rate"):
        if key not in a:
            raise DatasetError(f"{path}: {g.name} has no {key!r} attribute")
    try:
        rate = float(a["rate"])
    except (TypeError, ValueError):
        rate = float("nan")
    if not (np.isfinite(rate) and rate > 0):
        raise DatasetError(f"{path}: {g.name} has rate {a['rate']!r}, not a positive number of frames a second")
    try:
        return MotionClip(name=str(a["name"]), take=str(a["take"]), actor=str(a["actor"]), rate=rate,
                          qpos=qpos, qvel=qvel, errors=dict(a.get("errors") or {}))
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None


def read_single(path: Path | str) -> SingleDataset:
    """Read and validate a single-actor dataset; any problem is a one-line DatasetError."""
    h5, attrs = _open(path, SCHEMA_SINGLE)
    with h5:
        try:
            clips = [_read_clip(path, h5["clips"][k]) for k in sorted(h5["clips"])]
            tr = h5["transitions"]
            obs = _checked(path, tr, "obs", (None, SELF_SIZE))
            next_obs = _checked(path, tr, "next_obs", (len(obs), SELF_SIZE))
            index = _checked(path, tr, "clip_index", (len(obs),))
        except KeyError as exc:
            raise DatasetError(f"{path}: damaged dataset ({one_line(exc)})") from None
    _check_index(path, index, len(clips))
    return SingleDataset(clips, obs, next_obs, index.astype(np.int32), attrs)


def read_interaction(path: Path | str) -> InteractionDataset:
    """Read and validate an interaction dataset; any problem is a one-line DatasetError."""
    h5, attrs = _open(path, SCHEMA_INTERACTION)
    with h5:
        try:
            pairs = []
            for k in sorted(h5["pairs"]):
                a, b = (_read_clip(path, h5["pairs"][k][f"fighter{i}"]) for i in (0, 1))
                if a.n_frames != b.n_frames:
                    raise DatasetError(f"{path}: pair {k}: fighter0 has {a.n_frames} frames, fighter1 {b.n_frames}")
                pairs.append((a, b))
            tr = h5["transitions"]
            obs = _checked(path, tr, "obs", (2, None, FULL_SIZE))
            n = obs.shape[1]
            next_self = _checked(path, tr, "next_self_obs", (2, n, SELF_SIZE))
            index = _checked(path, tr, "clip_index", (n,))
            qpos = _checked(path, tr, "qpos", (n, 2, QPOS_SIZE))
            qvel = _checked(path, tr, "qvel", (n, 2, QVEL_SIZE))
        except KeyError as exc:
            raise DatasetError(f"{path}: damaged dataset ({one_line(exc)})") from None
    _check_index(path, index, len(pairs))
    return InteractionDataset(pairs, obs, next_self, index.astype(np.int32), qpos, qvel, attrs)


def _check_index(path: Path | str, index: np.ndarray, n_clips: int) -> None:
    if len(index) and (index.min() < 0 or index.max() >= n_clips):
        raise DatasetError(f"{path}: clip_index refers to clips outside 0..{n_clips - 1}")
