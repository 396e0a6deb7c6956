"""Two processes under torchrun (gloo): both ranks train, parameters stay identical."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from maaip.rl.config import dumps_toml
from maaip.rl.inference import load_policy
from maaip.rl.logging import read_metrics
from test_rl_data import make_datasets
from test_rl_trainer import tiny_config


@pytest.mark.slow
def test_two_gloo_ranks_stay_in_sync(tmp_path: Path) -> None:
    ds, duo = make_datasets(tmp_path)
    config = tmp_path / "tiny.toml"
    config.write_text(dumps_toml(tiny_config(iterations=3)))
    run_dir = tmp_path / "run"
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [str(torchrun), "--standalone", "--nproc-per-node", "2", "-m", "maaip", "train", "--single", str(ds),
         "--interaction", str(duo), "--config", str(config), "--out", str(run_dir)],
        capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    rows = read_metrics(run_dir)
    assert [int(r["iteration"]) for r in rows] == [0, 1, 2]  # rank 0 alone logs
    # Checksums of all networks agree on both ranks after every update.
    assert all(r["rank_param_spread"] == 0.0 for r in rows)
    assert rows[-1]["agent_steps"] == 3 * 2 * 8 * 8 * 2  # both ranks' samples counted
    assert load_policy(run_dir).iteration == 3
