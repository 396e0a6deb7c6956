"""Benchmark of ``maaip ingest`` on a long two-actor capture against a bare py-c3d read.

Generates a 15-minute, 200 Hz, two-actor C3D (2 x 44 Qualisys Animation markers, prefixes ``A_``
and ``B_``) from plain numpy smooth random motion (each actor a rigid marker cloud on a smooth random
path with a smooth random heading, 0.5 mm noise, a few hundred short occlusion gaps) into a temporary
folder (never committed), then measures, each in a fresh subprocess:

* bare read: py-c3d's ``Reader.read_frames`` loop into one preallocated array (the baseline);
* full ingest: :func:`maaip.data.ingest.ingest` (read, split, clean, resample, write takes.h5).

Times are wall clock and CPU time of the subprocess (CPU time is steadier on a shared machine).
Peak memory is the subprocess's peak resident set (``VmHWM``) minus its resident set just before the
phase, compared with the size of the (T, M, 3) float64 marker array. Goals: ingest <= 2 x bare read
in time, peak memory <= 3 x the marker array. The ratios are printed last.

Usage: ``python bench/ingest.py [--minutes 15]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RATE = 200.0
QTM_44 = (
    "HeadL HeadTop HeadR HeadFront LShoulderTop LShoulderBack LArm LElbowOut LWristOut LWristIn LHandOut "
    "LHandIn RShoulderTop RShoulderBack RArm RElbowOut RWristOut RWristIn RHandOut RHandIn Chest SpineTop "
    "BackL BackR WaistLFront WaistLBack WaistRBack WaistRFront LThigh LKneeOut LShin LAnkleOut LHeelBack "
    "LForefootOut LToeTip LForefootIn RThigh RKneeOut RShin RAnkleOut RHeelBack RForefootOut RToeTip RForefootIn"
).split()


def _smooth_noise(rng: np.random.Generator, n: int, dims: int, knots_per_s: float = 1.0) -> np.ndarray:
    """(n, dims) smooth random signal: random knots linearly interpolated, then a moving average."""
    knots = max(2, int(n / RATE * knots_per_s) + 2)
    values = rng.normal(size=(knots, dims))
    x = np.linspace(0, knots - 1, n)
    out = np.stack([np.interp(x, np.arange(knots), values[:, d]) for d in range(dims)], axis=1)
    width = int(RATE / knots_per_s)
    kernel = np.ones(width) / width
    return np.stack([np.convolve(out[:, d], kernel, mode="same") for d in range(dims)], axis=1)


def generate(path: Path, minutes: float, seed: int = 0) -> tuple[int, int]:
    from maaip.data.c3d_writer import write_c3d

    rng = np.random.default_rng(seed)
    n = int(minutes * 60 * RATE)
    actors = []
    for k in range(2):
        cloud = rng.uniform([-0.15, -0.25, 0.0], [0.15, 0.25, 1.7], size=(44, 3))  # body-frame offsets
        path_xy = np.cumsum(_smooth_noise(rng, n, 2, 0.5), axis=0) * 0.002 + [k * 1.5, 0.0]
        heading = np.cumsum(_smooth_noise(rng, n, 1, 0.5)[:, 0]) * 0.002
        c, s = np.cos(heading), np.sin(heading)
        pts = np.empty((n, 44, 3))
        pts[..., 0] = c[:, None] * cloud[:, 0] - s[:, None] * cloud[:, 1] + path_xy[:, 0, None]
        pts[..., 1] = s[:, None] * cloud[:, 0] + c[:, None] * cloud[:, 1] + path_xy[:, 1, None]
        pts[..., 2] = cloud[:, 2]
        pts += rng.normal(scale=0.0005, size=pts.shape)
        actors.append(pts)
    positions = np.concatenate(actors, axis=1)
    del actors
    for _ in range(300):  # short occlusions (10-40 ms), filled by the cleaning stage
        t0, m = int(rng.integers(0, n - 10)), int(rng.integers(0, 88))
        positions[t0:t0 + int(rng.integers(2, 9)), m] = np.nan
    labels = [f"A_{name}" for name in QTM_44] + [f"B_{name}" for name in QTM_44]
    write_c3d(path, positions, labels, RATE, residuals=np.full(positions.shape[:2], 0.0008))
    return n, positions.shape[1]


def _rss_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def _phase(kind: str, c3d_path: str, out_path: str) -> None:
    """Run one measured phase in this (fresh) process and print its JSON result."""
    import c3d  # noqa: F401 - imports before the baseline RSS

    from maaip.data.ingest import ingest  # noqa: F401

    before = _rss_kib("VmRSS")
    start, cpu_start = time.perf_counter(), time.process_time()
    if kind == "read":
        import c3d as pyc3d

        with open(c3d_path, "rb") as handle:
            reader = pyc3d.Reader(handle)
            n = reader.last_frame - reader.first_frame + 1
            points = np.empty((n, reader.point_used, 4))
            for i, (_, frame, _) in enumerate(reader.read_frames(copy=False)):
                points[i] = frame[:, :4]
    else:
        from maaip.data.ingest import ingest

        result = ingest([c3d_path], out_path)
        if result.errors or not result.takes:
            raise SystemExit(f"ingest failed: {result.errors}")
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    peak = _rss_kib("VmHWM")
    print(json.dumps({"seconds": seconds, "cpu_seconds": cpu, "peak_extra_bytes": (peak - before) * 1024}))


def _run_phase(kind: str, c3d_path: Path, out_path: Path) -> dict:
    done = subprocess.run([sys.executable, __file__, "--phase", kind, str(c3d_path), str(out_path)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{kind} phase failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=15.0)
    parser.add_argument("--phase", nargs=3, metavar=("KIND", "C3D", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.phase:
        _phase(*args.phase)
        return
    with tempfile.TemporaryDirectory(prefix="maaip_bench_ingest_") as tmp:
        c3d_path, out_path = Path(tmp) / "two_actors.c3d", Path(tmp) / "takes.h5"
        t = time.perf_counter()
        frames, points = generate(c3d_path, args.minutes)
        print(f"generated {frames} frames x {points} markers ({c3d_path.stat().st_size / 1e6:.0f} MB C3D) "
              f"in {time.perf_counter() - t:.1f} s")
        read = _run_phase("read", c3d_path, out_path)
        full = _run_phase("ingest", c3d_path, out_path)
        marker_bytes = frames * points * 3 * 8
        print(f"bare py-c3d read: {read['seconds']:.2f} s wall, {read['cpu_seconds']:.2f} s CPU, "
              f"peak +{read['peak_extra_bytes'] / 1e6:.0f} MB")
        print(f"full ingest:      {full['seconds']:.2f} s wall, {full['cpu_seconds']:.2f} s CPU, "
              f"peak +{full['peak_extra_bytes'] / 1e6:.0f} MB (takes.h5 {out_path.stat().st_size / 1e6:.1f} MB)")
        print(f"marker array (T, M, 3) float64: {marker_bytes / 1e6:.0f} MB")
        print(f"ratio CPU time ingest / bare read: {full['cpu_seconds'] / read['cpu_seconds']:.2f} (goal <= 2)")
        print(f"ratio time ingest / bare read: {full['seconds'] / read['seconds']:.2f} (goal <= 2)")
        print(f"ratio peak memory / marker array: {full['peak_extra_bytes'] / marker_bytes:.2f} (goal <= 3)")


if __name__ == "__main__":
    main()
