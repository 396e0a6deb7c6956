"""Learning curves from a run's metrics.csv."""

from __future__ import annotations

import numpy as np
import pytest

from maaip.eval.curves import CurvesError, group_columns, plot_curves, read_metrics_csv


def _write_csv(path, rows: int = 12) -> None:
    lines = ["iteration,agent_steps,return_mean,reward_motion,episode_length,fall_rate,dm_acc_demo,"
             "policy_loss,damage_received,w_motion,empty"]
    for i in range(rows):
        missing = "" if i == 3 else f"{0.5 + 0.01 * i:.3f}"  # one iteration without the discriminator
        lines.append(f"{i},{1000 * i},{0.1 * i:.2f},{0.2:.2f},{30 + i},{0.5 / (i + 1):.3f},{missing},"
                     f"{1.0 / (i + 1):.3f},{5.0 * i:.1f},1,")
    path.write_text("\n".join(lines) + "\n")


def _png_size(path) -> tuple[int, int]:
    import imageio.v3 as iio

    image = iio.imread(path)
    assert image.std() > 5  # something drawn
    return image.shape[1], image.shape[0]


def test_default_groups_cover_the_trainer_kinds_of_columns(tmp_path) -> None:
    _write_csv(tmp_path / "metrics.csv")
    groups = dict(plot_curves(tmp_path, tmp_path / "curves.png"))
    assert groups == {
        "returns and rewards": ["return_mean", "reward_motion"],
        "episode length": ["episode_length"],
        "falls": ["fall_rate"],
        "discriminators": ["dm_acc_demo"],
        "losses": ["policy_loss"],
        "damage": ["damage_received"],
    }
    width, height = _png_size(tmp_path / "curves.png")
    assert (width, height) == (1320, 1056)  # 2 columns x 3 rows of 6 x 3.2 in at 110 dpi
    data = read_metrics_csv(tmp_path / "metrics.csv")
    assert np.isnan(data["dm_acc_demo"][3]) and data["iteration"][-1] == 11


def test_explicit_columns_and_errors(tmp_path) -> None:
    csv_path = tmp_path / "metrics.csv"
    _write_csv(csv_path)
    assert plot_curves(csv_path, tmp_path / "two.png", ["w_motion", "fall_rate"]) == [
        ("w_motion", ["w_motion"]), ("fall_rate", ["fall_rate"])]
    with pytest.raises(CurvesError, match="no column 'nope'"):
        plot_curves(tmp_path, tmp_path / "x.png", ["nope"])
    with pytest.raises(CurvesError, match="no such file"):
        plot_curves(tmp_path / "missing_run", tmp_path / "x.png")
    (tmp_path / "bad.csv").write_text("iteration,return_mean\n0,abc\n")
    with pytest.raises(CurvesError, match="line 2, column 'return_mean'"):
        plot_curves(tmp_path / "bad.csv", tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_group_columns_first_match_wins() -> None:
    groups = dict(group_columns(["iteration", "dm_reward", "dm_loss", "dm_acc_agent", "di0_logit_demo", "kl",
                                 "time_disc_reward", "time_disc_update", "time_env"]))
    assert groups == {"returns and rewards": ["dm_reward"], "discriminators": ["dm_acc_agent", "di0_logit_demo"],
                      "losses": ["dm_loss"],
                      "time per iteration (s)": ["time_disc_reward", "time_disc_update", "time_env"]}


def test_a_binary_file_is_not_a_metrics_csv(tmp_path) -> None:
    """``report curves ds.h5`` was a UnicodeDecodeError traceback."""
    (tmp_path / "ds.h5").write_bytes(b"\x89HDF\r\n\x1a\n\x00\x00\xff\xfe")
    with pytest.raises(CurvesError, match=r"ds\.h5: not a metrics CSV \(binary, not text\)"):
        plot_curves(tmp_path / "ds.h5", tmp_path / "c.png")
    assert not (tmp_path / "c.png").exists()


def test_a_spreadsheets_byte_order_mark_is_not_part_of_the_header(tmp_path) -> None:
    (tmp_path / "m.csv").write_bytes(b"\xef\xbb\xbfiteration,return_mean\n0,1.5\n1,2.5\n")
    assert read_metrics_csv(tmp_path / "m.csv")["iteration"].tolist() == [0, 1]
