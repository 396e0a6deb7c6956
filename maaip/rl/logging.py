"""Per-run metrics: one CSV row and one set of TensorBoard scalars per iteration.

CSV columns are fixed (``CSV_COLUMNS``, in that order) so runs can be compared and resumed
runs append to the same file; a metric missing in an iteration is written empty.
"""

from __future__ import annotations

import csv
from pathlib import Path

from maaip.data.takes import atomic_path, make_folder

DISC_TERMS = ("loss", "acc_demo", "acc_agent", "logit_demo", "logit_agent", "grad_penalty", "reward")

CSV_COLUMNS: tuple[str, ...] = (
    "iteration", "agent_steps", "steps_per_s",
    "reward_total", "reward_motion", "reward_interaction", "reward_control",
    "w_motion", "w_interaction", "w_control",
    "return_mean", "episode_length", "episodes", "fall_rate", "blowups",
    "damage_received", "damage_dealt", "damage_dealt_by_hands", "fighter_distance",
    *(f"dm_{t}" for t in DISC_TERMS), *(f"di0_{t}" for t in DISC_TERMS), *(f"di1_{t}" for t in DISC_TERMS),
    "policy_loss", "value_loss", "bound_loss", "kl", "clip_frac", "grad_norm_policy", "grad_norm_value",
    "policy_lr", "ppo_updates", "nan_skips", "rank_param_spread",
    "time_env", "time_policy", "time_disc_reward", "time_ppo", "time_disc_update", "time_total",
)


class RunLogger:
    """Writes ``metrics.csv`` and TensorBoard events under ``run_dir`` (rank 0 only)."""

    def __init__(self, run_dir: Path | str, enabled: bool = True) -> None:
        self.enabled = enabled
        self.run_dir = Path(run_dir)
        self.csv_path = self.run_dir / "metrics.csv"
        self._writer = None
        #: The CSV's header: today's columns, then any that a resumed run's older code wrote.
        self.columns: tuple[str, ...] = CSV_COLUMNS
        if not enabled:
            return
        from torch.utils.tensorboard import SummaryWriter

        make_folder(self.run_dir)
        self._writer = SummaryWriter(log_dir=str(self.run_dir / "tb"))
        if not self.csv_path.exists():
            with self.csv_path.open("w", newline="") as fh:
                csv.writer(fh).writerow(CSV_COLUMNS)
        else:
            self._migrate_columns()

    def _migrate_columns(self) -> None:
        """Rewrite a resumed run's CSV under today's columns (by name; columns it lacked stay
        empty), so that rows appended now line up with the header. Columns that today's code no
        longer writes are kept, after today's, and stay empty from here on."""
        with self.csv_path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            old = tuple(reader.fieldnames or ())
            self.columns = CSV_COLUMNS + tuple(c for c in old if c not in CSV_COLUMNS)
            if old == self.columns:
                return
            rows = list(reader)
        with atomic_path(self.csv_path) as tmp, tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(rows)

    def log(self, metrics: dict[str, float]) -> None:
        if not self.enabled:
            return
        step = int(metrics["iteration"])
        with self.csv_path.open("a", newline="") as fh:
            csv.writer(fh).writerow(["" if metrics.get(c) is None else f"{metrics[c]:.6g}" for c in self.columns])
        for key, value in metrics.items():
            if key != "iteration" and value is not None:
                self._writer.add_scalar(_tb_tag(key), value, step)
        self._writer.flush()

    def truncate_after(self, iteration: int) -> None:
        """Drop CSV rows beyond ``iteration`` (rows logged after the checkpoint a run resumes from)."""
        if not self.enabled or not self.csv_path.exists():
            return
        with self.csv_path.open(newline="") as fh:
            rows = list(csv.reader(fh))
        kept = [rows[0]] + [r for r in rows[1:] if r and float(r[0]) <= iteration]
        with atomic_path(self.csv_path) as tmp, tmp.open("w", newline="") as fh:  # a crash here keeps the old file
            csv.writer(fh).writerows(kept)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


def _tb_tag(key: str) -> str:
    for prefix, group in (("dm_", "motion_prior/"), ("di0_", "interaction_prior_0/"), ("di1_", "interaction_prior_1/"),
                          ("time_", "time/"), ("reward_", "reward/"), ("w_", "weight/")):
        if key.startswith(prefix):
            return group + key[len(prefix):]
    return "train/" + key


def read_metrics(run_dir: Path | str) -> list[dict[str, float]]:
    """The run's CSV as a list of rows (empty cells -> NaN)."""
    with (Path(run_dir) / "metrics.csv").open(newline="") as fh:
        return [{k: (float(v) if v != "" else float("nan")) for k, v in row.items()} for row in csv.DictReader(fh)]
