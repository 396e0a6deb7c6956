"""Tiny training datasets for the trainer tests (standing fighters with small sinusoidal joint
motions, observed by the real dataset builder), and the trainer's dataset reading."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from maaip.data.datasets import MotionClip, build_interaction, build_single, write_interaction, write_single
from maaip.errors import MaaipError
from maaip.rl.demos import load_demonstrations
from maaip.sim.humanoid import standing_qpos

RATE = 30.0


def swaying_clip(name: str, frames: int, x: float, yaw: float, phase: float, amplitude: float = 0.15) -> MotionClip:
    """The standing pose at (x, 0) facing ``yaw``, every hinge swinging a little."""
    t = np.arange(frames) / RATE
    qpos = np.tile(standing_qpos(), (frames, 1))
    qpos[:, 0] = x
    qpos[:, 3], qpos[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
    freq = 0.5 + 0.05 * np.arange(28)
    qpos[:, 7:] = amplitude * np.sin(2 * np.pi * freq * t[:, None] + phase + np.arange(28))
    return MotionClip(name=name, take=name.split("/")[0], actor=name.split("/")[-1], rate=RATE, qpos=qpos)


def make_datasets(folder: Path, frames: int = 30) -> tuple[Path, Path]:
    """Write ds.h5 (two single-actor clips) and duo.h5 (one pair, facing 1.5 m apart) to ``folder``."""
    single = build_single([swaying_clip("solo/A", frames, 0.0, 0.0, 0.0), swaying_clip("solo/B", frames, 0.0, 1.0, 1.0)])
    duo = build_interaction([(swaying_clip("spar/A", frames, 0.0, 0.0, 0.3), swaying_clip("spar/B", frames, 1.5, np.pi, 2.0))])
    ds_path, duo_path = folder / "ds.h5", folder / "duo.h5"
    write_single(ds_path, single)
    write_interaction(duo_path, duo)
    return ds_path, duo_path


def test_demonstrations_from_datasets(tmp_path: Path) -> None:
    ds, duo = make_datasets(tmp_path, frames=12)
    demos = load_demonstrations(ds, [duo])
    assert demos.single.shape == (2 * 11, 446)
    assert [d.shape for d in demos.interaction] == [(11, 497), (11, 497)]
    assert demos.ref_qpos.shape == (11, 2, 35)
    # Fighter 1 sees fighter 0 1.5 m straight ahead (opponent root in its heading frame).
    assert demos.interaction[1][0, 223:225].numpy() == pytest.approx([1.5, 0.0], abs=0.05)
    # Per-fighter datasets: each fighter learns from both perspectives of its own dataset.
    demos2 = load_demonstrations(ds, [duo, duo])
    assert [d.shape for d in demos2.interaction] == [(22, 497), (22, 497)]


def test_mismatched_observation_hash_is_refused(tmp_path: Path) -> None:
    ds, duo = make_datasets(tmp_path, frames=6)
    with h5py.File(duo, "r+") as h5:
        h5.attrs["obs_spec_hash"] = "0123456789abcdef"
    with pytest.raises(MaaipError, match=r"duo\.h5.*0123456789abcdef"):
        load_demonstrations(ds, [duo])
