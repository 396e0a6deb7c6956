"""Retargeting BVH joint data: how close the fit comes, with and without the multi-start warm start.

BVH gives one point per body (joint centres), which leaves the warm start more room to go wrong
than a marker set does (several markers per body). Two kinds of input:

* a round trip with known truth: a ``maaip synth`` shadow-boxing take's joint angles, written
  with ``maaip export-bvh``'s writer, read back by ``maaip ingest`` and retargeted; the error is
  the distance of every body origin from the truth's (mm), and the hinge-angle error (deg);
* the real BVH files in ``../shared/data/bvh`` (when present): the fit's own residual (RMSE and
  max over joints and frames, mm), as ``maaip retarget`` prints it.

Each is fitted twice in the same run: the pipeline as it is (``batched``), and the baseline
``rest start`` (``keyframe_step = 0``: every frame from the Kabsch root and the rest pose, no
keyframe multi-start). Printed per input and solver: the mean (round trip) or RMSE (real files)
and the max error, and the fit time; the last line is the round trip's max body error, with the
baseline's and their ratio.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from maaip.data.fk import forward_kinematics_qpos
from maaip.data.ingest import ingest
from maaip.data.retarget import RetargetSettings, retarget_take
from maaip.data.synth.take import make_shadow
from maaip.data.takes import Take, read_takes
from maaip.eval.bvh_export import write_bvh

RATE = 30.0
SHARED_BVH = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bvh"
SOLVERS = {"batched": RetargetSettings(), "rest start": RetargetSettings(keyframe_step=0)}


def ingested(paths: list[Path], folder: Path) -> list[Take]:
    out = folder / "takes.h5"
    result = ingest(paths, out)
    if result.errors:
        raise SystemExit(f"ingest failed: {result.errors}")
    return read_takes(out)


def round_trip(seconds: float, seed: int, folder: Path) -> tuple[np.ndarray, Take]:
    synth = make_shadow(seconds, seed=seed)
    qpos = synth.qpos[0, :: int(round(synth.rate / RATE))].astype(float)
    write_bvh(folder / "shadow.bvh", qpos, RATE)
    (take,) = ingested([folder / "shadow.bvh"], folder)
    return qpos, take


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the round-trip take")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        truth, take = round_trip(args.seconds, args.seed, Path(tmp))
        real = sorted(SHARED_BVH.glob("*.bvh")) if SHARED_BVH.is_dir() else []
        real_takes = ingested(real, Path(tmp) / "real") if real else []
    expected = forward_kinematics_qpos(truth).pos.numpy()

    print(f"round trip: synthetic shadow boxing, {len(truth)} frames at {RATE:g} Hz (seed {args.seed}); "
          f"real: {len(real_takes)} BVH files in {SHARED_BVH}")
    print(f"{'input':28s} {'solver':11s} {'mean|rms':>8s} {'max mm':>8s} {'hinge deg':>9s} {'s':>5s}")
    worst = {}
    for name, settings in SOLVERS.items():
        t0 = time.perf_counter()
        (clip,) = retarget_take(take, settings).actors["actor"]
        seconds = time.perf_counter() - t0
        error = np.linalg.norm(forward_kinematics_qpos(clip.qpos).pos.numpy() - expected, axis=-1) * 1000
        hinge = np.degrees(np.abs(clip.qpos[:, 7:] - truth[:, 7:])).mean()
        worst[name] = float(error.max())
        print(f"{'round trip (body origins)':28s} {name:11s} {error.mean():8.1f} {error.max():8.1f} "
              f"{hinge:9.2f} {seconds:5.1f}")
    for real_take in real_takes:
        for name, settings in SOLVERS.items():
            t0 = time.perf_counter()
            fits = [c for clips in retarget_take(real_take, settings).actors.values() for c in clips]
            seconds = time.perf_counter() - t0
            rmse = max(c.errors["marker_rmse_mm"] for c in fits)
            top = max(c.errors["max_error_mm"] for c in fits)
            print(f"{real_take.name[:28]:28s} {name:11s} {rmse:8.1f} {top:8.1f} {'-':>9s} {seconds:5.1f}")
    print(f"round trip max body error: {worst['batched']:.1f} mm batched, {worst['rest start']:.1f} mm from rest "
          f"(rest / batched: {worst['rest start'] / worst['batched']:.1f})")


if __name__ == "__main__":
    main()
