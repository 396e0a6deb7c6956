"""Two processes under torchrun (gloo): both ranks train, parameters stay identical."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from maaip.rl.checkpoint import load_checkpoint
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


def _torchrun(args: list[str], cwd: Path) -> None:
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([str(torchrun), "--standalone", "--nproc-per-node", "2", "-m", "maaip", "train", *args],
                          capture_output=True, text=True, timeout=240, env=env, cwd=cwd)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _shared_tensors(state: dict) -> list[torch.Tensor]:
    out = []
    for key in ("policy", "value", "obs_normalizer", "value_normalizer"):
        out.extend(state[key].values())
    for disc in state["discs"]:
        out.extend(disc.values())
    return out


@pytest.mark.slow
def test_two_rank_resume_continues_exactly(tmp_path: Path) -> None:
    ds, duo = make_datasets(tmp_path)
    data = ["--single", str(ds), "--interaction", str(duo)]
    for name, iterations in (("straight", 4), ("split", 2)):
        config = tmp_path / f"{name}.toml"
        config.write_text(dumps_toml(tiny_config(iterations=iterations)))
        _torchrun([*data, "--config", str(config), "--out", str(tmp_path / name)], tmp_path)
    assert (tmp_path / "split" / "checkpoints" / "last.rank1.pt").is_file()
    _torchrun(["--resume", str(tmp_path / "split"), "--iterations", "4"], tmp_path)
    straight, split = (load_checkpoint(tmp_path / n) for n in ("straight", "split"))
    assert straight["iteration"] == split["iteration"] == 4
    for x, y in zip(_shared_tensors(straight), _shared_tensors(split)):
        assert torch.equal(x, y)
    # rank 1's own state (its scenes, replay buffers) continued exactly too
    shard_a, shard_b = (torch.load(tmp_path / n / "checkpoints" / "last.rank1.pt", weights_only=False)
                        for n in ("straight", "split"))
    np.testing.assert_array_equal(shard_a["env"]["qpos"], shard_b["env"]["qpos"])
    for a, b in zip(shard_a["replays"], shard_b["replays"]):
        assert all(torch.equal(a[k], b[k]) if isinstance(a[k], torch.Tensor) else a[k] == b[k] for k in a)
