"""`maaip simulate` as a user runs it: JSON summary and clean errors."""

from __future__ import annotations

import json

import pytest

from typer.testing import CliRunner

from maaip.cli import app

runner = CliRunner()


def test_simulate_json_reports_speed_falls_and_damage_per_fighter() -> None:
    result = runner.invoke(app, ["simulate", "--envs", "2", "--seconds", "1", "--json", "--seed", "3"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["steps_per_s"] > 0
    assert summary["blowups"] >= 0
    for key in ("falls", "damage_received", "damage_dealt"):
        assert len(summary[key]) == 2, key
    # Fighters start 1.5 m apart; whatever one receives the other dealt.
    assert sum(summary["damage_received"]) == pytest.approx(sum(summary["damage_dealt"]))


def test_simulate_rejects_an_unknown_action_mode_with_one_line_and_exit_2() -> None:
    result = runner.invoke(app, ["simulate", "--envs", "1", "--seconds", "0.1", "--actions", "dance"])
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_simulate_names_the_value_out_of_range() -> None:
    for args, message in ((["--envs", "0"], "--envs must be >= 1, got 0"), (["--seconds", "0"], "--seconds must be > 0 and at most 3600, got 0"),
                          (["--threads", "-1"], "Invalid value for '--threads'"),  # was taken
                          (["--spacing", "nan"], "--spacing must be a distance in metres, 0.6 or more"),
                          # overlapping fighters read 395 kN of damage; an unbounded bout ran until killed
                          (["--spacing", "0"], "(closer, the fighters overlap at the start), got 0"),
                          (["--seconds", "1e9"], "--seconds must be > 0 and at most 3600, got 1e+09"),
                          (["--action-scale", "-1"], "Invalid value for '--action-scale'")):
        result = runner.invoke(app, ["simulate", "--envs", "1", "--seconds", "0.1", *args])
        assert result.exit_code == 2, (args, result.output)
        assert message in result.output and "Traceback" not in result.output


def test_the_closest_start_is_trainings() -> None:
    from maaip.rl.config import MIN_START_SEPARATION
    from maaip.sim.bout import MIN_SPACING

    assert MIN_SPACING == MIN_START_SEPARATION
