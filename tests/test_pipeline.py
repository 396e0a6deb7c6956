"""The bundled synthetic sample through ingest and retargeting, scored against its ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maaip.data.datasets import build_interaction
from maaip.data.ingest import ingest
from maaip.data.retarget import retarget_takes
from maaip.data.retarget.contact import penetration
from maaip.data.synth.take import read_truth
from maaip.data.takes import read_takes

SAMPLE = Path(__file__).resolve().parents[1] / "raw_mocap"


@pytest.fixture(scope="module")
def retargeted(tmp_path_factory):
    takes_path = tmp_path_factory.mktemp("pipeline") / "takes.h5"
    result = ingest([SAMPLE], takes_path)
    assert not result.errors
    single, pairs, report = retarget_takes(takes_path, also_single=True)
    return read_takes(takes_path), single, pairs, report


@pytest.mark.slow
def test_sparring_take_retargets_without_interpenetration(retargeted) -> None:
    _, _, pairs, _ = retargeted
    assert len(pairs) >= 1
    for a, b in pairs:
        assert (a.actor, b.actor) == ("A", "B")
        assert penetration(a.qpos, b.qpos).max() <= 0.02  # metres: the 2 cm
    assert build_interaction(pairs).n_transitions == sum(a.n_frames - 1 for a, _ in pairs)


@pytest.mark.slow
def test_retargeted_joint_angles_match_the_ground_truth(retargeted) -> None:
    takes, single, _, report = retargeted
    t0 = {t.name: [c.t0 for c in next(iter(t.actors.values())).clips] for t in takes}
    for clip in single:
        truth = read_truth(SAMPLE / f"{clip.take}.truth.npz")
        actor = truth.actors.index(clip.actor) if clip.actor in truth.actors else 0
        k = int(clip.name.split("/clip")[1].split("/")[0])
        index = np.rint((t0[clip.take][k] + np.arange(clip.n_frames) / clip.rate) * truth.rate).astype(int)
        true_hinges = truth.qpos[actor, index, 7:]
        error_deg = np.degrees(np.abs(clip.qpos[:, 7:] - true_hinges)).mean()
        # Corrupted markers (noise, gaps, flying and swapped markers) on top of the clean-data 5 deg.
        assert error_deg < 5.0, (clip.name, error_deg)
        assert clip.errors["marker_rmse_mm"] < 20.0
    assert {c["take"] for c in report["clips"]} == {"spar", "shadow"}
