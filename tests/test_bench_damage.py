"""bench/damage.py's reading of the paper's comparisons, on made-up per-episode sums.

The bench itself trains for an hour; what it concludes from its evaluation lies in
``direction`` (the four comparisons, their bootstrap P and damage-min's ceiling), tested here.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "damage.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_damage", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_damage"] = module
    spec.loader.exec_module(module)
    yield module
    del sys.modules["bench_damage"]


def result(control: str, received: np.ndarray, steps: np.ndarray | None = None):
    """A RunResult from per-episode received sums (E, 2); what one fighter receives the other dealt."""
    from maaip.eval.reports import RunResult

    received = np.asarray(received, dtype=float)
    dealt = received[:, ::-1]
    steps = np.full(len(received), 1200.0) if steps is None else np.asarray(steps, dtype=float)
    return RunResult(run=control, control=control, episodes=len(received), length=1200,
                     received=received.mean(0).tolist(), received_std=received.std(0).tolist(),
                     dealt=dealt.mean(0).tolist(), dealt_std=dealt.std(0).tolist(),
                     dealt_by_hands=[0.0, 0.0], falls=[0, 0], episodes_hit=(received > 0).sum(0).tolist(),
                     distance_m=2.0, closest_m=1.5, received_per_episode=received.tolist(),
                     dealt_per_episode=dealt.tolist(), steps_per_episode=steps.tolist())


def test_direction_holds_beyond_chance_only_where_the_imitation_twin_gets_hit(bench) -> None:
    episodes = 64
    twin = np.zeros((episodes, 2))
    twin[:3, 0] = 50.0  # fighter 0 of the twin is hit in 3 of 64 episodes, fighter 1 in all
    twin[:, 1] = 10.0
    never_hit = result("damage-min", np.zeros((episodes, 2)))
    hits_hard = result("damage-max", twin * 10 + 1.0)  # each fighter deals more in every episode
    checks = bench.direction([result("none", twin), never_hit, hits_hard])
    assert [c.held for c in checks] == [True, True, True, True]
    min_f0, max_f0, min_f1, max_f1 = checks
    # A damage-min never hit is below the twin exactly in the resamples that draw one of its hits.
    assert min_f0.p == min_f0.ceiling == pytest.approx(1 - (1 - 3 / episodes) ** episodes, abs=0.04)
    assert min_f0.p < 0.95 and min_f1.p == min_f1.ceiling == 1.0
    assert max_f0.ceiling is None and max_f0.p == max_f1.p == 1.0
    assert "damage-min received 0.0 < imitation 2.3" in min_f0.describe()


def test_per_minute_credits_no_run_for_falling_sooner(bench) -> None:
    episodes = 32
    twin = np.full((episodes, 2), 30.0)
    twin_steps = np.full(episodes, 300.0)  # falls after 10 s
    longer = result("damage-min", np.full((episodes, 2), 40.0), steps=np.full(episodes, 1200.0))
    runs = [result("none", twin, twin_steps), longer, result("damage-max", twin, twin_steps)]
    per_episode = bench.direction(runs)
    per_minute = bench.direction(runs, per_minute=True)
    # A third more per episode, but on its feet four times as long: a third as much per minute.
    assert not per_episode[0].held and per_episode[0].p == 0.0
    assert per_minute[0].held and per_minute[0].p == 1.0
    assert "60.0 < imitation 180.0 N/min" in per_minute[0].describe()  # 40 N in 40 s against 30 N in 10 s
    assert not per_minute[1].held and per_minute[1].p == 0.0  # damage-max dealt exactly as much: not more


def test_separation_option_takes_what_the_report_takes(bench) -> None:
    import argparse

    assert bench.separation("0.9,1.6") == (0.9, 1.6)
    with pytest.raises(argparse.ArgumentTypeError, match="0.6 <= LO <= HI"):
        bench.separation("0.2,1.0")


def test_training_samples_draw_their_own_streams_and_are_found_again(bench, tmp_path) -> None:
    assert bench.sample_seeds(None, 3) == [None, 1, 2]  # sample 0: the checkpoint's own streams
    assert bench.sample_seeds(5, 2) == [5, 6] and bench.sample_seeds(5, 1) == [5]
    assert bench.sample_folder(tmp_path, 0) == tmp_path and bench.sample_folder(tmp_path, 2) == tmp_path / "sample2"
    assert bench.saved_samples(tmp_path) == [[tmp_path / f"cont-{c}" for c in bench.CONTROLS]]  # named if missing
    for k in (1, 2):
        (tmp_path / f"sample{k}").mkdir()
    found = bench.saved_samples(tmp_path)
    assert [runs[0].parent for runs in found] == [tmp_path, tmp_path / "sample1", tmp_path / "sample2"]
    assert [run.name for run in found[2]] == ["cont-none", "cont-damage-min", "cont-damage-max"]
