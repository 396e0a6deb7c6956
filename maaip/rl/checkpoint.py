"""Checkpoints: the complete training state in one file, written atomically.

A run folder holds ``checkpoints/last.pt`` (always the newest, complete) and periodic
``checkpoints/iter_NNNNNN.pt`` snapshots without the replay buffers (the oldest pruned
beyond ``keep``). The state is a
plain dict of tensors and Python values (networks, optimisers, normalisers, replay buffers,
torch / numpy RNG states, environment states, iteration, config), loaded with
``weights_only=False`` because it carries numpy RNG states: load only checkpoints you trust.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from maaip.errors import MaaipError

LAST = "last.pt"


class CheckpointError(MaaipError):
    """A checkpoint is missing or unreadable."""


def checkpoint_dir(run_dir: Path | str) -> Path:
    return Path(run_dir) / "checkpoints"


def save_checkpoint(run_dir: Path | str, state: dict[str, Any], iteration: int, periodic: bool, keep: int = 0) -> Path:
    """Write ``last.pt`` (and ``iter_NNNNNN.pt`` when ``periodic``) atomically; returns last.pt's path."""
    from maaip.data.takes import atomic_path

    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    last = folder / LAST
    with atomic_path(last) as tmp:
        torch.save(state, tmp)
    if periodic:
        # Periodic snapshots leave the replay buffers out (they dominate the size); only
        # last.pt resumes exactly, a snapshot resumes with empty replays.
        with atomic_path(folder / f"iter_{iteration:06d}.pt") as tmp:
            torch.save({**state, "replays": None}, tmp)
        if keep > 0:
            for old in sorted(folder.glob("iter_*.pt"))[:-keep]:
                old.unlink()
    return last


def find_checkpoint(path: Path | str) -> Path:
    """A checkpoint file, or a run folder (its last.pt)."""
    path = Path(path)
    if path.is_dir():
        path = checkpoint_dir(path) / LAST
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint found")
    return path


def load_checkpoint(path: Path | str, map_location: str = "cpu") -> dict[str, Any]:
    path = find_checkpoint(path)
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise CheckpointError(f"{path}: unreadable checkpoint ({exc})") from None
