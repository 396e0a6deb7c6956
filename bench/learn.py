"""Does the ``cpu`` preset learn? Train it for a wall-clock budget (default 20 min) on real
datasets (made from ``raw_mocap/`` by ``maaip ingest`` + ``maaip retarget``) and print, for
the first and the last iterations, mean episode length, fall rate, discriminator rewards
(D^M, D^I_0, D^I_1), mean distance between the fighters and the discriminators' accuracy on
agent samples. Imitation learning should lengthen episodes, lower the fall rate and raise
the discriminator rewards; the figure (last line) is the ratio of final to initial mean
episode length.

    .venv/bin/python bench/learn.py --single ds.h5 --interaction duo.h5 [--minutes 20]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from maaip.rl.launch import TrainOptions, build_trainer, format_progress

KEYS = ("episode_length", "fall_rate", "return_mean", "dm_reward", "di0_reward", "di1_reward",
        "fighter_distance", "dm_acc_agent", "di0_acc_agent", "di1_acc_agent", "steps_per_s")


def mean_of(rows: list[dict], key: str) -> float:
    values = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
    return sum(values) / len(values) if values else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--single", required=True)
    parser.add_argument("--interaction", required=True)
    parser.add_argument("--minutes", type=float, default=20.0)
    parser.add_argument("--out", default=None, help="run folder (default: runs/learn-DATE-TIME)")
    parser.add_argument("--window", type=int, default=5, help="iterations averaged at each end")
    parser.add_argument("--config", default=None, help="TOML overrides of the cpu preset")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()

    out = args.out or str(Path("runs") / time.strftime("learn-%Y%m%d-%H%M%S"))
    rows: list[dict] = []
    deadline = time.perf_counter() + 60.0 * args.minutes
    holder: dict = {}

    def progress(m: dict) -> None:
        rows.append(m)
        if not args.quiet:
            print(format_progress(m), flush=True)
        if time.perf_counter() > deadline:
            holder["trainer"].request_stop()

    opts = TrainOptions(single=args.single, interaction=args.interaction, preset="cpu", config=args.config,
                        out=out, iterations=10**9)
    trainer = build_trainer(opts, progress)
    holder["trainer"] = trainer
    trainer.train()
    w = min(args.window, max(1, len(rows) // 2))
    first, last = rows[:w], rows[-w:]
    print(f"\n{len(rows)} iterations, {rows[-1]['agent_steps']:,.0f} agent steps; run folder {out}")
    print(f"{'metric':<18}{'first ' + str(w):>12}{'last ' + str(w):>12}")
    for key in KEYS:
        print(f"{key:<18}{mean_of(first, key):>12.3f}{mean_of(last, key):>12.3f}")
    print(f"episode length ratio last/first: {mean_of(last, 'episode_length') / mean_of(first, 'episode_length'):.2f}")


if __name__ == "__main__":
    main()
