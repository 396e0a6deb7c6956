"""Checkpoints: the complete training state in one file, written atomically.

A run folder holds ``checkpoints/last.pt`` (always the newest, complete) and periodic
``checkpoints/iter_NNNNNN.pt`` snapshots without the replay buffers (the oldest pruned
beyond ``keep``, except those at multiples of ``keep_every``). Under torchrun every rank
r > 0 also writes ``checkpoints/last.rank<r>.pt``, its own random streams, scenes and
replay buffers (they differ between ranks), so that a
resume with the same number of ranks continues exactly; on several machines each one keeps
the shards of its own ranks in its run folder. The state is a
plain dict of tensors and Python values (networks, optimisers, normalisers, replay buffers,
torch / numpy RNG states, environment states, iteration, config), loaded with
``weights_only=False`` because it carries numpy RNG states: load only checkpoints you trust.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from maaip.errors import MaaipError, one_line

LAST = "last.pt"


class CheckpointError(MaaipError):
    """A checkpoint is missing or unreadable."""


def checkpoint_dir(run_dir: Path | str) -> Path:
    return Path(run_dir) / "checkpoints"


def save_checkpoint(run_dir: Path | str, state: dict[str, Any], iteration: int, periodic: bool, keep: int = 0,
                    keep_every: int = 0) -> Path:
    """Write ``last.pt`` (and ``iter_NNNNNN.pt`` when ``periodic``) atomically; returns last.pt's path.

    Beyond the newest ``keep`` snapshots (0: all), only those of iterations that are multiples
    of ``keep_every`` (0: none) are kept.
    """
    from maaip.data.takes import atomic_path

    folder = checkpoint_dir(run_dir)  # atomic_path makes it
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
                if not (keep_every and snapshot_iteration(old) % keep_every == 0):
                    old.unlink()
    return last


def snapshot_iteration(path: Path | str) -> int:
    """The iteration in a periodic snapshot's name (``iter_NNNNNN.pt``)."""
    return int(Path(path).stem.removeprefix("iter_"))


def find_checkpoint(path: Path | str) -> Path:
    """A checkpoint file, or a run folder (its last.pt)."""
    path = Path(path)
    if path.is_dir():
        path = checkpoint_dir(path) / LAST
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint found")
    return path


FORMAT = "maaip-train-checkpoint"


def load_checkpoint(path: Path | str, map_location: str = "cpu", mmap: bool = False) -> dict[str, Any]:
    """The state dict that :func:`save_checkpoint` wrote; CheckpointError names what else the file is.

    ``mmap``: tensors are mapped, not read, for a caller that wants the small entries only
    (a paper-scale checkpoint's networks and replay buffers are hundreds of MB).
    """
    path = find_checkpoint(path)
    try:
        state = torch.load(path, map_location=map_location, weights_only=False, mmap=mmap)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise CheckpointError(f"{path}: {_unreadable(path, exc)}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path}: a torch file, but not a checkpoint that maaip train wrote "
                              "(give a run folder or its checkpoints/*.pt)")
    return state


def _unreadable(path: Path, exc: Exception) -> str:
    """Why torch could not load ``path``, in the user's terms (torch's own words are about zip
    records and pickle opcodes)."""
    with open(path, "rb") as handle:
        head = handle.read(8)
    size = path.stat().st_size
    if head.startswith(b"PK\x03\x04"):  # torch's zip container, cut short or damaged
        snapshots = sorted(path.parent.glob("iter_*.pt"))
        fallback = (f"; its newest snapshot {snapshots[-1]} may still load (maaip train --resume "
                    f"{snapshots[-1]} goes on from it)") if snapshots else ""
        return f"the checkpoint is truncated or corrupt ({size} bytes; a copy cut short?){fallback}"
    if head.startswith(b"\x89HDF"):
        return "an HDF5 file (a dataset?), not a checkpoint (give a run folder or its checkpoints/*.pt)"
    return f"not a maaip checkpoint (give a run folder or its checkpoints/*.pt; torch: {one_line(exc)})"


def require_trained_datasets(paths: list[str], run_dir: Path | str, flags: str) -> None:
    """The datasets a checkpoint names must still be where they were; else say how to give them."""
    for path in paths:
        if not Path(path).is_file():
            raise CheckpointError(f"{path}: no such file (a dataset {run_dir} was trained on); if it moved, "
                                  f"pass {flags}")


def rank_state_path(run_dir: Path | str, rank: int) -> Path:
    return checkpoint_dir(run_dir) / f"last.rank{rank}.pt"


def write_rank_state(run_dir: Path | str, rank: int, iteration: int, state: dict[str, Any]) -> None:
    """Atomically write rank ``rank``'s own state at ``iteration``."""
    from maaip.data.takes import atomic_path

    path = rank_state_path(run_dir, rank)
    with atomic_path(path) as tmp:
        torch.save({"format": "maaip-rank-state", "rank": rank, "iteration": iteration, **state}, tmp)


def read_rank_state(run_dir: Path | str, rank: int, iteration: int) -> dict[str, Any] | None:
    """Rank ``rank``'s shard if it exists and was written at ``iteration``, else None."""
    path = rank_state_path(run_dir, rank)
    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # noqa: BLE001 - an unreadable shard only costs exactness
        return None
    if state.get("format") != "maaip-rank-state" or state.get("iteration") != iteration or state.get("rank") != rank:
        return None
    return state
