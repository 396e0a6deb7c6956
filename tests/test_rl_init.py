"""Continuations: a new run initialised from another run's checkpoint with a new control reward."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from maaip.rl.config import ConfigError, cpu_preset
from maaip.rl.demos import load_demonstrations
from maaip.rl.launch import build_continuation, continuation_config
from maaip.rl.logging import read_metrics
from maaip.rl.trainer import Trainer, TrainError, resolve_resume
from test_rl_data import make_datasets
from test_rl_trainer import _params, tiny_config


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> tuple[Path, object]:
    """A 2-iteration imitation-only run on tiny datasets."""
    folder = tmp_path_factory.mktemp("init")
    ds, duo = make_datasets(folder)
    demos = load_demonstrations(ds, [duo])
    Trainer(tiny_config(iterations=2), demos, folder / "imitation").train()
    return folder / "imitation", demos


def test_continuation_config_changes_only_reward_and_schedule() -> None:
    base = cpu_preset()
    config = continuation_config(base, 120, "damage-min", 30, control_ramp=10)
    assert config.reward.control == "damage-min" and config.run.iterations == 150
    assert (config.schedule.control_start, config.schedule.control_ramp) == (120, 10)
    assert config.schedule.interaction_start == base.schedule.interaction_start
    assert config.policy == base.policy and config.disc == base.disc and config.ppo == base.ppo
    assert continuation_config(base, 5, "none", 0).schedule.control_ramp == base.schedule.control_ramp
    with pytest.raises(TrainError, match="heading"):
        continuation_config(base, 5, "heading", 1)
    options = continuation_config(base, 5, "damage-max", 1, reward_options={"approach_weight": 0.5})
    assert options.reward == replace(base.reward, control="damage-max", approach_weight=0.5)
    with pytest.raises(ConfigError, match="damage-max reward only"):  # validated like any config
        continuation_config(base, 5, "damage-min", 1, reward_options={"approach_weight": 0.5})
    kept = continuation_config(base, 5, "damage-max", 1, keep_every=150)
    assert kept.run == replace(base.run, iterations=6, keep_every=150)
    with pytest.raises(ConfigError, match="keep_every"):
        continuation_config(base, 5, "damage-max", 1, keep_every=30)  # snapshots come every 25


def test_continuation_starts_from_the_checkpoint_and_switches_the_control_on(source, tmp_path: Path) -> None:
    src, demos = source
    before = sorted(p.name for p in (src / "checkpoints").iterdir())
    trainer = build_continuation(src, tmp_path / "max", "damage-max", 2, control_ramp=2, demos=demos)
    # Same networks, normalisers and discriminators as the checkpoint.
    _, state = resolve_resume(src)
    assert trainer.iteration == 2
    for key, module in (("policy", trainer.policy), ("value", trainer.value), ("obs_normalizer", trainer.obs_normalizer)):
        for name, tensor in module.state_dict().items():
            assert torch.equal(tensor, state[key][name]), (key, name)
    for disc, saved in zip(trainer.discs, state["discs"]):
        for name, tensor in disc.state_dict().items():
            assert torch.equal(tensor, saved[name])
    trainer.train()
    rows = read_metrics(tmp_path / "max")
    assert [int(r["iteration"]) for r in rows] == [2, 3]
    # The control reward ramps in from the checkpoint's iteration, with the control weights.
    assert [r["w_control"] for r in rows] == pytest.approx([0.25, 0.5])
    assert rows[0]["w_motion"] == pytest.approx(0.1)
    assert resolve_resume(tmp_path / "max")[0].reward.control == "damage-max"
    # The source run is only read.
    assert sorted(p.name for p in (src / "checkpoints").iterdir()) == before
    assert resolve_resume(src)[1]["iteration"] == 2


def test_continuation_switches_the_interaction_statistics_to_the_data_at_its_first_iteration(source, tmp_path: Path) -> None:
    base = cpu_preset()
    config = continuation_config(base, 120, "none", 30, interaction_statistics="demonstrations")
    assert config.disc == replace(base.disc, interaction_statistics="demonstrations", interaction_statistics_from=120)
    back = continuation_config(config, 150, "none", 30, interaction_statistics="mixture")
    assert back.disc == base.disc  # the mixture again, and no switch iteration left (it would be refused)
    src, demos = source
    assert resolve_resume(src)[0].disc.interaction_statistics == "mixture"
    trainer = build_continuation(src, tmp_path / "data", "none", 1, interaction_statistics="demonstrations", demos=demos)
    mixture = [(d.normalizer.count.clone(), d.normalizer.mean.clone()) for d in trainer.discs[1:]]
    assert all(count > len(data) for (count, _), data in zip(mixture, trainer.demo_tensors[1:]))  # agents taken in
    trainer.train()
    for d, data in zip(trainer.discs[1:], trainer.demo_tensors[1:]):  # D^I_0, D^I_1: the data's statistics alone
        assert d.normalizer.count == len(data)
        assert torch.allclose(d.normalizer.mean, data.double().mean(0))
    assert resolve_resume(tmp_path / "data")[0].disc.interaction_statistics_from == 2


def test_continuation_can_train_on_longer_episodes(source, tmp_path: Path) -> None:
    base = cpu_preset()
    config = continuation_config(base, 120, "damage-min", 30, episode_steps=1200)
    assert config.run == replace(base.run, iterations=150, max_episode_steps=1200)  # nothing else of [run]
    with pytest.raises(ConfigError, match="max_episode_steps"):
        continuation_config(base, 120, "none", 30, episode_steps=0)
    src, demos = source
    trainer = build_continuation(src, tmp_path / "long", "none", 1, episode_steps=7, demos=demos)
    assert trainer.env.config.max_steps == 7  # the scenes' time limit, not only the saved config
    trainer.train()
    assert resolve_resume(tmp_path / "long")[0].run.max_episode_steps == 7


def test_continuation_can_train_from_starts_within_reach(source, tmp_path: Path) -> None:
    base = cpu_preset()
    config = continuation_config(base, 120, "damage-min", 30, start_separation=(0.9, 1.6))
    assert config.run == replace(base.run, iterations=150, start_separation=[0.9, 1.6])  # nothing else of [run]
    # another training condition than the default: not a sample of the default recipe
    assert config.reward_recipe() == {**continuation_config(base, 120, "damage-min", 30).reward_recipe(),
                                      "start_separation_lo": 0.9, "start_separation_hi": 1.6}
    with pytest.raises(ConfigError, match="start_separation"):
        continuation_config(base, 120, "none", 30, start_separation=(0.3, 1.6))  # default poses would touch
    src, demos = source
    trainer = build_continuation(src, tmp_path / "near", "none", 1, start_separation=(0.9, 1.2),
                                 demos=demos)
    assert trainer.env.config.separation == (0.9, 1.2)  # the scenes' resets, not only the saved config
    trainer.train()
    trainer.env.config = replace(trainer.env.config, reference_probability=0.0)  # random placements only
    trainer.env.reset()
    qpos, _ = trainer.env.fighter_states()
    apart = np.linalg.norm(qpos[:, 0, :2] - qpos[:, 1, :2], axis=-1)
    assert np.all((apart >= 0.9) & (apart <= 1.2))
    assert resolve_resume(tmp_path / "near")[0].run.start_separation == [0.9, 1.2]


def test_imitation_continuation_equals_resuming_the_source(source, tmp_path: Path) -> None:
    src, demos = source
    copy = tmp_path / "copy"
    shutil.copytree(src, copy)
    config, state = resolve_resume(copy)
    resumed = Trainer(replace(config, run=replace(config.run, iterations=3)), demos, copy, resume_state=state)
    resumed.train()
    cont = build_continuation(src, tmp_path / "none", "none", 1, demos=demos)
    cont.train()
    for x, y in zip(_params(resumed), _params(cont)):
        assert torch.equal(x, y)


def test_a_seeded_continuation_is_another_sample_and_repeats_under_its_seed(source, tmp_path: Path) -> None:
    src, demos = source
    _, state = resolve_resume(src)
    trained = {}
    for name, seed in (("exact", None), ("a", 7), ("b", 7), ("c", 8)):
        cont = build_continuation(src, tmp_path / name, "none", 1, demos=demos, seed=seed)
        if seed is not None:
            assert cont.config.run.seed == seed
            for name_, tensor in cont.policy.state_dict().items():  # the same starting point
                assert torch.equal(tensor, state["policy"][name_])
        cont.train()
        trained[name] = _params(cont)

    def same(x: str, y: str) -> bool:
        return all(torch.equal(p, q) for p, q in zip(trained[x], trained[y]))

    assert same("a", "b")
    assert not same("a", "c") and not same("a", "exact")


def test_continuation_refuses_its_own_or_a_used_folder(source, tmp_path: Path) -> None:
    src, demos = source
    with pytest.raises(TrainError, match="its own folder"):
        build_continuation(src, src, "damage-min", 1, demos=demos)
    used = tmp_path / "used"
    shutil.copytree(src, used)
    with pytest.raises(TrainError, match="already holds a run"):
        build_continuation(src, used, "damage-min", 1, demos=demos)
