"""Config values that used to pass validation and crash in torch or mid-training, and a resumed
run's metrics.csv as a spreadsheet saves it."""

from __future__ import annotations

import re
import tomllib
from dataclasses import fields
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maaip.cli import app
from maaip.rl.config import ConfigError, cpu_preset, dumps_toml, from_dict, load_toml, paper_preset
from maaip.rl.logging import CSV_COLUMNS, MetricsError, RunLogger, read_metrics
from test_rl_data import make_datasets

#: The prober's five crashes: (TOML, the error's text after "c.toml: ").
CRASHES = [
    ('[policy]\nhidden = [64, "a"]\n', "policy.hidden must be a list of int, got [64, 'a']"),  # torch's TypeError
    ("[policy]\nsigma = -1.0\n", "policy.sigma must be > 0, got -1.0"),  # math domain error
    ("[policy]\nlr = -1.0\n", "policy.lr must be > 0, got -1.0"),  # torch: Invalid learning rate
    ("[ppo]\nlr_bounds = [1]\n", "ppo.lr_bounds must be two learning rates 0 < LO <= HI, got [1.0]"),  # mid-training
    ("[disc]\nreplay_size = 0\n", "disc.replay_size must be >= 1, got 0"),  # mid-training, in replay.py
]


CRASH_IDS = ["hidden", "sigma", "lr", "lr_bounds", "replay_size"]


@pytest.mark.parametrize(("text", "message"), CRASHES, ids=CRASH_IDS)
def test_values_that_crashed_training_are_named(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "c.toml").write_text(text)
    with pytest.raises(ConfigError) as info:
        load_toml(tmp_path / "c.toml", base=cpu_preset())
    assert str(info.value) == f"{tmp_path / 'c.toml'}: {message}"


@pytest.mark.parametrize(("section", "key", "value", "message"), [
    ("policy", "hidden", [64, True], "policy.hidden must be a list of int"),
    ("value", "hidden", [64, 1.5], "value.hidden must be a list of int"),
    ("disc", "hidden", [0], "disc.hidden must be layer widths >= 1, got [0]"),
    ("ppo", "lr_bounds", [1e-3, "x"], "ppo.lr_bounds must be a list of float"),
    ("ppo", "lr_bounds", [1e-3, 1e-5], "ppo.lr_bounds must be two learning rates 0 < LO <= HI"),
    ("ppo", "lr_bounds", [0, 1e-3], "ppo.lr_bounds must be two learning rates 0 < LO <= HI"),
    ("run", "start_separation", [1.0, "far"], "run.start_separation must be a list of float"),
    ("value", "lr", 0.0, "value.lr must be > 0, got 0.0"),
    ("disc", "lr", -1e-5, "disc.lr must be > 0"),
    ("disc", "reward_scale", 0.0, "disc.reward_scale must be > 0"),
    ("disc", "minibatch", 0, "disc.minibatch must be >= 1, got 0"),
    ("disc", "updates_per_iteration", -1, "disc.updates_per_iteration must be >= 0"),
    ("disc", "w_gp", -5.0, "disc.w_gp must be >= 0"),
    ("disc", "replay_fraction", 1.5, "disc.replay_fraction must be in [0, 1], got 1.5"),
    ("disc", "replay_keep_probability", -0.1, "disc.replay_keep_probability must be in [0, 1]"),
    ("ppo", "gamma", 1.01, "ppo.gamma must be in [0, 1]"),
    ("ppo", "lam", -0.5, "ppo.lam must be in [0, 1]"),
    ("ppo", "clip", 0.0, "ppo.clip must be > 0"),
    ("ppo", "max_grad_norm", -1.0, "ppo.max_grad_norm must be > 0"),
    ("ppo", "action_bound", 0.0, "ppo.action_bound must be > 0"),
    ("ppo", "kl_target", -0.01, "ppo.kl_target must be >= 0"),
    ("ppo", "value_coef", -1.0, "ppo.value_coef must be >= 0"),
    ("schedule", "control_ramp", -1, "schedule.control_ramp must be >= 0, got -1"),
    ("schedule", "interaction_start", -10, "schedule.interaction_start must be >= 0"),
    ("reward", "heading_resample_steps", 0, "reward.heading_resample_steps must be >= 1"),
    ("reward", "heading_error_scale", -0.25, "reward.heading_error_scale must be >= 0"),
    ("reward", "approach_error_scale", -4.0, "reward.approach_error_scale must be >= 0"),
    ("reward", "approach_reach", -1.0, "reward.approach_reach must be >= 0"),
], ids=lambda v: v if isinstance(v, str) and " " not in v else "")
def test_each_option_is_checked(section: str, key: str, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match="^" + re.escape(f"c.toml: {message}")):
        from_dict({section: {key: value}}, cpu_preset(), source="c.toml")


def test_the_presets_and_their_saved_form_pass() -> None:
    for config in (cpu_preset(), paper_preset()):
        assert from_dict(tomllib.loads(dumps_toml(config))) == config
    # Integers are floats where the list holds floats.
    config = from_dict({"ppo": {"lr_bounds": [1, 2]}, "run": {"start_separation": [1, 2]}}, cpu_preset())
    assert config.ppo.lr_bounds == [1.0, 2.0] and all(type(v) is float for v in config.ppo.lr_bounds)
    assert config.run.start_separation == [1.0, 2.0]
    # Every list option has an element type to check against.
    assert {f"{s.name}.{o.name}" for s in fields(config) for o in fields(getattr(config, s.name))
            if isinstance(getattr(getattr(config, s.name), o.name), list)} == {
        "run.start_separation", "policy.hidden", "value.hidden", "disc.hidden", "ppo.lr_bounds"}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> tuple[Path, Path]:
    return make_datasets(tmp_path_factory.mktemp("data"), frames=8)


@pytest.mark.parametrize(("text", "message"), CRASHES, ids=CRASH_IDS)
def test_the_cli_refuses_them_before_writing_the_run(datasets, tmp_path: Path, text: str, message: str) -> None:
    ds, duo = datasets
    (tmp_path / "c.toml").write_text(text)
    run_dir = tmp_path / "X"
    result = CliRunner().invoke(app, ["train", "--single", str(ds), "--interaction", str(duo), "--out", str(run_dir),
                                      "--iterations", "1", "--config", str(tmp_path / "c.toml")])
    assert result.exit_code == 2, result.output
    assert f"c.toml: {message}" in result.stderr and "Traceback" not in result.output
    assert not run_dir.exists()


def _logged_run(folder: Path, iterations: int = 4) -> Path:
    logger = RunLogger(folder)
    for i in range(iterations):
        logger.log({"iteration": i, "reward_total": 0.5})
    logger.close()
    return folder / "metrics.csv"


def test_blank_rows_of_a_resumed_runs_csv_are_dropped(tmp_path: Path) -> None:
    csv_path = _logged_run(tmp_path)
    with csv_path.open("a") as fh:  # as a spreadsheet saves it
        fh.write("\n,,,\n" + "," * (len(CSV_COLUMNS) - 1) + "\n")
    logger = RunLogger(tmp_path)
    logger.truncate_after(2)
    logger.close()
    assert [row["iteration"] for row in read_metrics(tmp_path)] == [0, 1, 2]
    assert len(csv_path.read_text().splitlines()) == 4


def test_a_spreadsheets_byte_order_mark_keeps_the_iteration_column(tmp_path: Path) -> None:
    csv_path = _logged_run(tmp_path)
    csv_path.write_bytes(b"\xef\xbb\xbf" + csv_path.read_bytes().replace(b"\r\n", b"\n"))
    logger = RunLogger(tmp_path)
    logger.truncate_after(1)
    logger.close()
    assert logger.columns == CSV_COLUMNS
    assert [row["iteration"] for row in read_metrics(tmp_path)] == [0, 1]


@pytest.mark.parametrize("cell", ["abc", "", "nan"])
def test_a_row_without_an_iteration_is_named_and_the_run_is_left_alone(tmp_path: Path, cell: str) -> None:
    csv_path = _logged_run(tmp_path)
    with csv_path.open("a") as fh:
        fh.write(f"{cell},100,7\n")
    before = csv_path.read_bytes()
    events = sorted((tmp_path / "tb").iterdir())
    with pytest.raises(MetricsError, match="^" + re.escape(f"{csv_path}: line 6: iteration '{cell}' is not a number")):
        RunLogger(tmp_path)
    assert csv_path.read_bytes() == before and sorted((tmp_path / "tb").iterdir()) == events
    # truncate_after checks the rows itself too.
    logger = RunLogger(tmp_path, enabled=False)
    logger.enabled = True
    with pytest.raises(MetricsError, match="line 6"):
        logger.truncate_after(2)
    assert csv_path.read_bytes() == before


def test_a_binary_metrics_csv_is_named(tmp_path: Path) -> None:
    (tmp_path / "metrics.csv").write_bytes(b"\x89HDF\r\n\x1a\n\x00\x00\xff")
    with pytest.raises(MetricsError, match="^" + re.escape(f"{tmp_path / 'metrics.csv'}: not a metrics CSV")):
        RunLogger(tmp_path)
    assert not (tmp_path / "tb").exists()
