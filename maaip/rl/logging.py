"""Per-run metrics: one CSV row and one set of TensorBoard scalars per iteration.

CSV columns are fixed (``CSV_COLUMNS``, in that order) so runs can be compared and resumed
runs append to the same file; a metric missing in an iteration is written empty.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from maaip.data.takes import atomic_path, make_folder
from maaip.errors import MaaipError, one_line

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


class MetricsError(MaaipError):
    """A run's metrics.csv cannot be read (e.g. a spreadsheet saved it with a bad row)."""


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

        # A resumed run's CSV is read (and refused if unreadable) before anything is written.
        if self.csv_path.exists():
            self._migrate_columns()
        make_folder(self.run_dir)
        self._writer = SummaryWriter(log_dir=str(self.run_dir / "tb"))
        if not self.csv_path.exists():
            with self.csv_path.open("w", newline="") as fh:
                csv.writer(fh).writerow(CSV_COLUMNS)

    def _read_rows(self) -> tuple[list[str], list[tuple[float, list[str]]]]:
        """The CSV's header and its rows with their iterations; blank rows (empty lines, or only
        empty cells as a spreadsheet saves them) are left out. :class:`MetricsError` for a file
        that is not text or a CSV, or a row whose iteration is not a number."""
        try:
            # utf-8-sig: a spreadsheet's "CSV UTF-8" starts with a BOM, which would rename "iteration".
            with self.csv_path.open(newline="", encoding="utf-8-sig") as fh:
                reader = csv.reader(fh)
                header = next(reader, [])
                column = header.index("iteration") if "iteration" in header else 0
                rows = []
                for row in reader:
                    if not any(cell.strip() for cell in row):
                        continue
                    cell = row[column].strip() if column < len(row) else ""
                    try:
                        iteration = float(cell)
                    except ValueError:
                        iteration = math.nan
                    if not math.isfinite(iteration):
                        raise MetricsError(f"{self.csv_path}: line {reader.line_num}: iteration {cell!r} is not a "
                                           "number; fix or delete that row (nothing changed)")
                    rows.append((iteration, row))
        except UnicodeDecodeError:
            raise MetricsError(f"{self.csv_path}: not a metrics CSV (binary, not text); nothing changed") from None
        except csv.Error as exc:
            raise MetricsError(f"{self.csv_path}: not a metrics CSV ({one_line(exc)}); nothing changed") from None
        except OSError as exc:
            raise MetricsError(f"{self.csv_path}: cannot read ({exc.strerror or exc})") from None
        return header, rows

    def _write_rows(self, header: list[str] | tuple[str, ...], rows: list[list[str]]) -> None:
        with atomic_path(self.csv_path) as tmp, tmp.open("w", newline="") as fh:  # a crash here keeps the old file
            writer = csv.writer(fh)
            writer.writerow(header)
            writer.writerows(rows)

    def _migrate_columns(self) -> None:
        """Rewrite a resumed run's CSV under today's columns (by name; columns it lacked stay
        empty), so that rows appended now line up with the header. Columns that today's code no
        longer writes are kept, after today's, and stay empty from here on."""
        header, rows = self._read_rows()
        self.columns = CSV_COLUMNS + tuple(c for c in header if c not in CSV_COLUMNS)
        if tuple(header) == self.columns:
            return
        index = {c: i for i, c in enumerate(header)}
        self._write_rows(self.columns, [[row[index[c]] if index.get(c, len(row)) < len(row) else ""
                                         for c in self.columns] for _, row in rows])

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
        header, rows = self._read_rows()
        self._write_rows(header, [row for it, row in rows if it <= iteration])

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
