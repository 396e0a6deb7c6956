"""What marker offsets that are off cost the retarget fit, on synthetic truth.

A user's own marker set (OptiTrack Motive's, a lab's) is a TOML file whose offsets they measured
by hand. Retarget calibrates each actor's offsets (by up to ``MAX_OFFSET_SHIFT``), but not
exactly. Here the markers of a ``maaip synth`` sparring take (the Qualisys Animation set's
nominal offsets, clean, 30 Hz, fighter A) are fitted once with the true offsets (the baseline) and
then with marker sets whose every offset is moved by ``--errors`` cm in a random direction, as a
user's TOML file would give them. Printed per set: the fit's own marker RMSE (what the retarget
table shows), the RMSE of the fitted pose's markers at the *true* offsets against the clean
markers, root error, the scale estimate, mean joint-angle error (deg) and its ratio to the
baseline in the same run; the last line is that ratio at the largest error.

Usage: ``python bench/retarget_offsets.py [--seconds 10] [--errors 1,2,3]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from retarget import RATE, markers, scores, truth_motion  # noqa: E402  (the same truth and scores)

from maaip.data.markersets import load_markerset  # noqa: E402
from maaip.data.retarget import retarget_take  # noqa: E402
from maaip.data.takes import ActorTake, Clip, Take  # noqa: E402


def shifted_set(path: Path, error_m: float, rng: np.random.Generator) -> None:
    """The Qualisys Animation set with each offset moved ``error_m`` in a random direction."""
    lines = [f'name = "offsets_off_{error_m * 100:g}cm"']
    for m in load_markerset("qualisys_animation").markers:
        direction = rng.normal(size=3)
        offset = np.asarray(m.offset) + error_m * direction / np.linalg.norm(direction)
        lines += ["[[marker]]", f'name = "{m.name}"', f'body = "{m.body}"', f'segment = "{m.segment}"',
                  f"offset = [{offset[0]:.5f}, {offset[1]:.5f}, {offset[2]:.5f}]",
                  f"optional = {'true' if m.optional else 'false'}"]
    path.write_text("\n".join(lines) + "\n")


def fit(positions: np.ndarray, names: list[str], markerset: str) -> tuple[np.ndarray, float, float]:
    """qpos, the fit's own marker RMSE (mm, at its calibrated offsets) and its scale estimate."""
    take = Take("bench", ["bench"], [""], "synthetic", "markers", RATE, RATE, markerset,
                {"A": ActorTake([f"A_{n}" for n in names], markerset, [Clip(positions.astype(np.float32), 0.0, RATE)])})
    result = retarget_take(take)
    clip = result.actors["A"][0]
    return clip.qpos, clip.errors["marker_rmse_mm"], result.scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--errors", default="1,2,3", help="offset errors to try, cm")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    truth = truth_motion(args.seconds, args.seed)[0]
    body, local, clean = markers(truth)
    names = load_markerset("qualisys_animation").names()
    rng = np.random.default_rng(args.seed)
    def row(label: str, markerset: str) -> tuple[str, dict]:
        qpos, own_rmse, scale = fit(clean, names, markerset)
        return label, {**scores(qpos, truth, body, local, clean), "own_rmse": own_rmse, "scale": scale}

    rows = [row("true offsets", "qualisys_animation")]
    with tempfile.TemporaryDirectory() as tmp:
        for error_cm in (float(e) for e in args.errors.split(",")):
            path = Path(tmp) / f"off_{error_cm:g}.toml"
            shifted_set(path, error_cm / 100.0, rng)
            rows.append(row(f"offsets {error_cm:g} cm off", str(path)))
    base = rows[0][1]
    print(f"fighter A of a {args.seconds:g} s synthetic sparring take, {len(truth)} frames at {RATE:g} Hz")
    print("fit RMSE: what the retarget table shows (its calibrated offsets); true RMSE: the fitted pose's")
    print("markers at the true offsets against the clean markers; root: pelvis position error")
    print(f"{'marker set':22s} {'fit RMSE':>9s} {'true RMSE':>10s} {'root mm':>8s} {'scale':>6s} {'joint deg':>10s} "
          f"{'joint / true':>13s}")
    for label, s in rows:
        print(f"{label:22s} {s['own_rmse']:9.1f} {s['rmse_mean']:10.1f} {s['root_mm']:8.1f} {s['scale']:6.3f} "
              f"{s['joint_deg']:10.2f} {s['joint_deg'] / base['joint_deg']:13.1f}")
    print(f"joint-angle error at {rows[-1][0]} / with the true offsets: {rows[-1][1]['joint_deg'] / base['joint_deg']:.1f}")


if __name__ == "__main__":
    main()
