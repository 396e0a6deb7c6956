"""Describe and validate any HDF5 file maaip writes (takes, single, interaction datasets)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from maaip.data import datasets, takes
from maaip.data.datasets import DatasetError
from maaip.errors import require_file
from maaip.sim.observations import FULL_SPEC


_RUN_HINT = ("inspect reads takes.h5, ds.h5 and duo.h5; a run's settings are in its config.toml, its "
             "progress in its metrics.csv (maaip report curves RUN)")


def _kind(path: Path) -> str:
    if (path.is_dir() and (path / "checkpoints").is_dir()) or (path.is_file() and path.suffix.lower() == ".pt"):
        what = "a training run" if path.is_dir() else "a training checkpoint"
        raise DatasetError(f"{path}: {what}, not a data file; {_RUN_HINT}")
    require_file(path, DatasetError)
    try:
        with h5py.File(path, "r") as h5:
            schema = h5.attrs.get("schema")
    except OSError:
        raise DatasetError(f"{path}: not a readable HDF5 file") from None
    schema = schema.decode() if isinstance(schema, bytes) else schema
    kinds = {takes.SCHEMA: "takes", datasets.SCHEMA_SINGLE: "single", datasets.SCHEMA_INTERACTION: "interaction"}
    if schema not in kinds:
        raise DatasetError(f"{path}: not a maaip file (schema attribute {schema!r})")
    return kinds[schema]


def _error_stats(clips: list[datasets.MotionClip]) -> dict[str, dict[str, float]]:
    keys = sorted({k for c in clips for k in c.errors})
    out = {}
    for key in keys:
        values = np.array([c.errors[key] for c in clips if key in c.errors])
        out[key] = {"mean": float(values.mean()), "max": float(values.max())}
    return out


def inspect_file(path: Path | str) -> dict[str, Any]:
    """Summary of a maaip file; raises DatasetError (one line) if it is invalid or stale."""
    path = Path(path)
    kind = _kind(path)
    if kind == "takes":
        all_takes = takes.read_takes(path)
        # A take's actors share its clips (cut at the same frames): count recorded time once, not per actor.
        clips = [c for t in all_takes if t.actors for c in next(iter(t.actors.values())).clips]
        return {
            "file": str(path), "kind": kind, "schema_version": takes.SCHEMA_VERSION,
            "takes": [{"name": t.name, "format": t.format, "actors": list(t.actors), "rate": t.rate_out,
                       "clips": len(next(iter(t.actors.values())).clips) if t.actors else 0} for t in all_takes],
            "clips": len(clips), "frames": int(sum(c.n_frames for c in clips)),
            "seconds": float(sum(c.n_frames / c.rate for c in clips)),
        }
    if kind == "single":
        ds = datasets.read_single(path)
        motion = ds.clips
        n_clips, transitions = len(ds.clips), ds.n_transitions
    else:
        duo = datasets.read_interaction(path)
        motion = [c for pair in duo.pairs for c in pair]
        n_clips, transitions = len(duo.pairs), duo.n_transitions
        ds = duo  # type: ignore[assignment]
    recorded = motion if kind == "single" else [pair[0] for pair in duo.pairs]  # a pair's time once
    return {
        "file": str(path), "kind": kind, "schema_version": datasets.SCHEMA_VERSION,
        "obs_spec_hash": ds.attrs["obs_spec_hash"], "obs_spec_matches": ds.attrs["obs_spec_hash"] == FULL_SPEC.hash,
        "clips": n_clips, "rate": sorted({float(c.rate) for c in motion}),
        "frames": int(sum(c.n_frames for c in recorded)),
        "seconds": float(sum(c.n_frames / c.rate for c in recorded)), "transitions": int(transitions),
        "fit_errors": _error_stats(motion), "maaip_version": ds.attrs.get("maaip_version"),
    }
