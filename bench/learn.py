"""Does the ``cpu`` preset learn? Train it for a wall-clock budget (default 20 min) on real
datasets (made from ``raw_mocap/`` by ``maaip ingest`` + ``maaip retarget``) and print, for
the first and the last iterations, mean episode length, fall rate, discriminator rewards
(D^M, D^I_0, D^I_1), mean distance between the fighters and the discriminators' accuracy on
agent samples. Imitation learning should lengthen episodes, lower the fall rate and raise
the discriminator rewards.

The discriminator rewards logged during training come from discriminators that train along:
at iteration 0 they are untrained (every sample scores about the same), later they are sharp,
so first-vs-last compares two different judges. The fair comparison is also printed: the
*final* discriminators score rollouts of the iteration-0 policy and of the final policy, in
the same seeded scenes (random starts, no reference states, sampled actions as in training),
with the policies' hand speed and punches thrown and landed per minute beside the interaction
data's, and D^I's reward on the steps where a hand reaches out against the guard steps.
The figure (last line) is the ratio of final to initial mean episode length.

    .venv/bin/python bench/learn.py --single ds.h5 --interaction duo.h5 [--minutes 20]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

from maaip.data.datasets import read_interaction
from maaip.eval.imitation import (
    PUNCH_REACH_M, dataset_landed_per_minute, dataset_punches_per_minute, hand_reach, landed_per_minute,
    mean_fighter_distance, mean_hand_speed, punches_per_minute,
)
from maaip.eval.rollout import collect_rollout
from maaip.rl.demos import SELF_SIZE
from maaip.rl.discriminator import disc_reward
from maaip.rl.inference import load_policy
from maaip.rl.launch import TrainOptions, build_trainer, format_progress
from maaip.rl.trainer import Trainer

KEYS = ("episode_length", "fall_rate", "return_mean", "dm_reward", "di0_reward", "di1_reward",
        "fighter_distance", "dm_acc_agent", "di0_acc_agent", "di1_acc_agent", "steps_per_s")


def mean_of(rows: list[dict], key: str) -> float:
    values = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
    return sum(values) / len(values) if values else float("nan")


@torch.no_grad()
def judged_by_final_discriminators(trainer: Trainer, policy_path: Path, n_envs: int, steps: int, seed: int) -> dict:
    """Rewards of the trainer's (final) D^M, D^I_0, D^I_1 on a rollout of the policy at
    ``policy_path``, with its episode length, fall rate and fighter distance."""
    policy = load_policy(policy_path)
    generator = torch.Generator().manual_seed(seed)
    record = collect_rollout(lambda obs: policy.act(obs, deterministic=False, generator=generator), n_envs, steps,
                             seed=seed)
    keep = ~record.blowup  # (T, E)
    obs, nxt = torch.from_numpy(record.obs[keep]), torch.from_numpy(record.next_obs[keep])  # (N, F, 274)
    motion = torch.cat([obs[..., :SELF_SIZE], nxt[..., :SELF_SIZE]], dim=-1)
    kind, scale = trainer.config.disc.loss, trainer.config.disc.reward_scale
    out = {"dm_reward": float(disc_reward(trainer.discs[0](motion), kind, scale).mean())}
    interaction = []
    for i in range(2):
        x = torch.cat([obs[:, i], nxt[:, i, :SELF_SIZE]], dim=-1)
        interaction.append(disc_reward(trainer.discs[1 + i](x), kind, scale).numpy())
        out[f"di{i}_reward"] = float(interaction[-1].mean())
    # Does D^I pay the policy's own punches? A collapsed guard-only policy shows reaching << guard.
    reaching = hand_reach(record.obs[keep]) > PUNCH_REACH_M  # (N, F)
    rewards = np.stack(interaction, axis=1)
    out["di_reward_reaching"] = float(rewards[reaching].mean()) if reaching.any() else float("nan")
    out["di_reward_guard"] = float(rewards[~reaching].mean())
    lengths = []  # of the episodes that ended within the rollout
    for e in range(n_envs):
        ends = np.flatnonzero(record.done[:, e])
        lengths.extend(ends - np.r_[0, ends[:-1] + 1] + 1)
    falls = (record.done & record.fallen.any(-1) & ~record.blowup).sum()
    out["ended_episode_length"] = float(np.mean(lengths)) if lengths else float("nan")
    out["fall_rate"] = float(falls / max(len(lengths), 1))
    out["falls_per_minute"] = float(falls / (record.done.size / record.rate / 60.0))
    out["fighter_distance"] = mean_fighter_distance(record.root_pos)
    out["hand_speed_m_s"] = float(mean_hand_speed(record.obs[keep]).mean())
    out["punches_per_minute"] = float(punches_per_minute(record.obs, record.rate, record.done).mean())
    out["landed_per_minute"] = float(landed_per_minute(record.qpos, record.rate, record.done).mean())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--single", required=True)
    parser.add_argument("--interaction", required=True)
    parser.add_argument("--minutes", type=float, default=20.0)
    parser.add_argument("--out", default=None, help="run folder (default: runs/learn-DATE-TIME)")
    parser.add_argument("--window", type=int, default=5, help="iterations averaged at each end")
    parser.add_argument("--config", default=None, help="TOML overrides of the cpu preset")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--judge-envs", type=int, default=16, help="scenes of each judged rollout")
    parser.add_argument("--judge-steps", type=int, default=300, help="policy steps of each judged rollout")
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
    initial = Path(out) / "initial.pt"  # the iteration-0 policy, to be judged at the end
    torch.save(trainer.state_dict(), initial)
    trainer.train()
    w = min(args.window, max(1, len(rows) // 2))
    first, last = rows[:w], rows[-w:]
    print(f"\n{len(rows)} iterations, {rows[-1]['agent_steps']:,.0f} agent steps; run folder {out}")
    print(f"{'metric':<18}{'first ' + str(w):>12}{'last ' + str(w):>12}")
    for key in KEYS:
        print(f"{key:<18}{mean_of(first, key):>12.3f}{mean_of(last, key):>12.3f}")
    judged = {name: judged_by_final_discriminators(trainer, path, args.judge_envs, args.judge_steps, seed=1234)
              for name, path in (("iteration 0", initial), ("final", Path(out)))}
    print(f"\nfinal discriminators on {args.judge_envs} scenes x {args.judge_steps} steps of each policy:")
    print(f"{'metric':<22}{'iteration 0':>12}{'final':>12}")
    for key in judged["final"]:
        print(f"{key:<22}{judged['iteration 0'][key]:>12.3f}{judged['final'][key]:>12.3f}")
    duo = read_interaction(args.interaction)
    print(f"the interaction data: hand_speed_m_s {mean_hand_speed(np.moveaxis(duo.obs, 0, 1)).mean():.3f}  "
          f"punches_per_minute {dataset_punches_per_minute(duo).mean():.3f}  "
          f"landed_per_minute {dataset_landed_per_minute(duo).mean():.3f}")
    print(f"episode length ratio last/first: {mean_of(last, 'episode_length') / mean_of(first, 'episode_length'):.2f}")


if __name__ == "__main__":
    main()
