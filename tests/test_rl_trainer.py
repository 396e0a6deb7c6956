"""The trainer end to end on tiny datasets: outputs of a run, exact resume, the CLI."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from maaip.cli import app
from maaip.rl.config import cpu_preset, dumps_toml, load_toml
from maaip.rl.demos import load_demonstrations
from maaip.rl.inference import load_policy
from maaip.rl.logging import CSV_COLUMNS, RunLogger, read_metrics
from maaip.rl.trainer import Trainer, resolve_resume
from maaip.threads import available_cores
from test_rl_data import make_datasets


def tiny_config(iterations: int = 3, **run):
    c = cpu_preset()
    return replace(
        c,
        run=replace(c.run, n_envs=8, horizon=8, iterations=iterations, checkpoint_every=2, torch_threads=1,
                    physics_threads=1, **run),
        policy=replace(c.policy, hidden=[32, 32]), value=replace(c.value, hidden=[32, 32]),
        disc=replace(c.disc, hidden=[32, 32], minibatch=64, updates_per_iteration=2, replay_size=500),
        schedule=replace(c.schedule, interaction_start=1, interaction_ramp=2, control_start=2, control_ramp=1),
        ppo=replace(c.ppo, epochs=2, minibatches=2),
    ).validate()


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> tuple[Path, Path]:
    return make_datasets(tmp_path_factory.mktemp("data"))


def test_a_config_error_is_printed_whole(datasets, tmp_path: Path) -> None:
    """'[foo]' in an error is the user's text, not rich markup (it used to read 'unknown section ')."""
    ds, duo = datasets
    config_path = tmp_path / "bad.toml"
    config_path.write_text("foo = 1\n")
    run_dir = tmp_path / "run"
    result = CliRunner().invoke(app, ["train", "--single", str(ds), "--interaction", str(duo), "--config",
                                      str(config_path), "--out", str(run_dir)])
    assert result.exit_code == 2 and "bad.toml: unknown section [foo]" in result.stderr
    assert not run_dir.exists()


def test_resume_finds_the_datasets_from_another_folder_or_says_they_moved(datasets, tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Trained with relative paths, the checkpoint kept them relative: --resume from another
    folder said "ds.h5: no such file". It keeps them absolute now; a dataset that moved is named
    with the flags that give its new place."""
    import shutil

    work = tmp_path / "project"
    work.mkdir()
    for path in datasets:
        shutil.copy(path, work / path.name)
    (work / "tiny.toml").write_text(dumps_toml(tiny_config(iterations=1)))
    monkeypatch.chdir(work)
    ds, duo = datasets[0].name, datasets[1].name
    trained = CliRunner().invoke(app, ["train", "--single", ds, "--interaction", duo, "--config", "tiny.toml",
                                       "--out", "run"])
    assert trained.exit_code == 0, trained.output
    monkeypatch.chdir(tmp_path)
    resumed = CliRunner().invoke(app, ["train", "--resume", "project/run", "--iterations", "2"])
    assert resumed.exit_code == 0 and "2 iterations (done)" in resumed.output, resumed.output
    (work / duo).rename(tmp_path / duo)
    moved = CliRunner().invoke(app, ["train", "--resume", "project/run", "--iterations", "3"])
    assert moved.exit_code == 2
    assert (f"{work / duo}: no such file (a dataset project/run was trained on); if it moved, pass --single / "
            "--interaction where it is now") in " ".join(moved.stderr.split())
    again = CliRunner().invoke(app, ["train", "--resume", "project/run", "--iterations", "3", "--interaction", duo])
    assert again.exit_code == 0 and "3 iterations (done)" in again.output, again.output


def test_tiny_run_through_the_cli(datasets, tmp_path: Path) -> None:
    ds, duo = datasets
    config_path = tmp_path / "tiny.toml"
    config_path.write_text(dumps_toml(tiny_config(iterations=3)))
    run_dir = tmp_path / "run"
    result = CliRunner().invoke(app, ["train", "--single", str(ds), "--interaction", str(duo), "--config",
                                      str(config_path), "--control", "damage-max", "--out", str(run_dir)])
    assert result.exit_code == 0, result.output
    assert result.output.count("steps/s") == 3 and "3 iterations (done)" in result.output

    rows = read_metrics(run_dir)
    assert [int(r["iteration"]) for r in rows] == [0, 1, 2]
    assert list(rows[0]) == list(CSV_COLUMNS)
    for r in rows:
        for key in ("reward_motion", "reward_interaction", "reward_control", "dm_acc_demo", "di1_acc_agent",
                    "dm_grad_penalty", "value_loss", "kl", "clip_frac", "steps_per_s", "time_ppo"):
            assert np.isfinite(r[key]), key
        assert r["agent_steps"] == (r["iteration"] + 1) * 8 * 8 * 2
    # The schedule: interaction reward switched on at iteration 1 (ramp 2), control at 2.
    assert [r["w_interaction"] for r in rows] == pytest.approx([0.0, 0.2, 0.4])
    assert [r["w_control"] for r in rows] == pytest.approx([0.0, 0.0, 0.5])
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    assert (run_dir / "checkpoints" / "last.pt").is_file() and (run_dir / "checkpoints" / "iter_000002.pt").is_file()
    saved = load_toml(run_dir / "config.toml")
    assert saved.reward.control == "damage-max" and saved.policy.hidden == [32, 32]

    policy = load_policy(run_dir)
    assert policy.iteration == 3 and policy.mlp[0].in_features == 274 + 2
    obs = np.random.default_rng(0).normal(size=(5, 2, 274)).astype(np.float32)
    a = policy.act(obs, np.array([[0, 1]] * 5), deterministic=True)
    assert a.shape == (5, 2, 28) and np.isfinite(a).all()
    assert np.array_equal(a, policy.act(obs, None, deterministic=True))
    assert not np.array_equal(a, policy.act(obs, None, deterministic=False, generator=torch.Generator().manual_seed(0)))
    assert policy.normalizer.count > 0

    # --resume continues the same run folder from its datasets and config, up to the new total.
    again = CliRunner().invoke(app, ["train", "--single", str(ds), "--interaction", str(duo), "--out", str(run_dir)])
    assert again.exit_code == 2 and "already holds a run" in again.output
    # a flag that would change the resumed run's settings is refused, not silently ignored
    changed = CliRunner().invoke(app, ["train", "--resume", str(run_dir), "--iterations", "4", "--control",
                                       "damage-min", "--preset", "paper"])
    assert changed.exit_code == 2, changed.output
    assert (f"--preset, --control with --resume {run_dir}: a resumed run keeps the settings in its config.toml"
            in " ".join(changed.stderr.split()))
    assert [int(r["iteration"]) for r in read_metrics(run_dir)] == [0, 1, 2]
    # --iterations 1 meant as "one more": it trained nothing, said "done" and wrote 1 into config.toml
    config_before = (run_dir / "config.toml").read_text()
    fewer = CliRunner().invoke(app, ["train", "--resume", str(run_dir), "--iterations", "1"])
    assert fewer.exit_code == 2, fewer.output
    assert (f"{run_dir}: the run is at iteration 3, and --iterations is the new total, not a count to add: give "
            "more than 3 (--iterations 4 trains 1 more); nothing changed") in " ".join(fewer.stderr.split())
    assert (run_dir / "config.toml").read_text() == config_before
    resumed = CliRunner().invoke(app, ["train", "--resume", str(run_dir), "--iterations", "4"])
    assert resumed.exit_code == 0, resumed.output
    assert "4 iterations (done)" in resumed.output
    assert [int(r["iteration"]) for r in read_metrics(run_dir)] == [0, 1, 2, 3]
    assert load_policy(run_dir).iteration == 4

    # A resume killed before its first checkpoint left config.toml saying its --iterations, which the
    # next --resume took for the user's edit: the file is written with the checkpoints now.
    unedited = (run_dir / "config.toml").read_text()
    from maaip.rl.launch import TrainOptions, build_trainer

    build_trainer(TrainOptions(resume=str(run_dir), iterations=50)).logger.close()  # then killed
    assert (run_dir / "config.toml").read_text() == unedited

    # config.toml edited by hand was ignored on --resume, then overwritten with the checkpoint's settings.
    for edit, message in ((unedited.replace("iterations = 4", "iterations = 6"),
                           "run.iterations = 6 (the checkpoint's: 4); a resumed run keeps its checkpoint's settings"),
                          (unedited.replace("[policy]", "[policy"), "config.toml: invalid TOML")):
        (run_dir / "config.toml").write_text(edit)
        refused = CliRunner().invoke(app, ["train", "--resume", str(run_dir), "--iterations", "5"])
        assert refused.exit_code == 2 and message in " ".join(refused.stderr.split()), refused.output
        assert (run_dir / "config.toml").read_text() == edit and load_policy(run_dir).iteration == 4
    (run_dir / "config.toml").write_text(unedited)

    # A last.pt cut short names the newest snapshot, and --resume goes on from a snapshot (it took
    # the file for a run folder: "iter_000002.pt: cannot write: it is a file, not a folder").
    early = run_dir / "checkpoints" / "iter_000002.pt"
    ahead = CliRunner().invoke(app, ["train", "--resume", str(early), "--iterations", "5"])
    assert ahead.exit_code == 2 and (f"{early}: the run's last.pt is at iteration 4, past this snapshot's 2; going "
                                     "on from the snapshot would drop iterations 3-4") in " ".join(ahead.stderr.split())
    assert load_policy(run_dir).iteration == 4  # nothing changed
    with open(run_dir / "checkpoints" / "last.pt", "r+b") as handle:
        handle.truncate(4096)
    snapshot = run_dir / "checkpoints" / "iter_000004.pt"
    cut = CliRunner().invoke(app, ["train", "--resume", str(run_dir), "--iterations", "5"])
    assert cut.exit_code == 2 and f"maaip train --resume {snapshot} goes on from it" in " ".join(cut.stderr.split())
    back = CliRunner().invoke(app, ["train", "--resume", str(run_dir / "checkpoints" / "iter_000002.pt"),
                                    "--iterations", "5"])
    assert back.exit_code == 0 and "5 iterations (done)" in back.output, back.output
    assert [int(r["iteration"]) for r in read_metrics(run_dir)] == [0, 1, 2, 3, 4]
    assert load_policy(run_dir).iteration == 5

    # A run stopped before its first checkpoint: a new one into its folder appended to its metrics.csv.
    (run_dir / "checkpoints" / "last.pt").unlink()
    metrics_before = (run_dir / "metrics.csv").read_text()
    fresh = CliRunner().invoke(app, ["train", "--single", str(ds), "--interaction", str(duo), "--config",
                                     str(config_path), "--out", str(run_dir)])
    assert fresh.exit_code == 2, fresh.output
    assert (f"{run_dir}: holds config.toml, metrics.csv, checkpoints, tb of another run"
            in " ".join(fresh.stderr.split()))
    assert (run_dir / "metrics.csv").read_text() == metrics_before


def _params(trainer: Trainer) -> list[torch.Tensor]:
    modules = [trainer.policy, trainer.value, *trainer.discs, trainer.obs_normalizer, trainer.value_normalizer]
    return [t.detach().clone() for m in modules for t in m.state_dict().values()]


def test_resume_continues_exactly(datasets, tmp_path: Path) -> None:
    demos = load_demonstrations(*[datasets[0]], [datasets[1]])
    straight = Trainer(tiny_config(iterations=4), demos, tmp_path / "a")
    straight.train()
    first = Trainer(tiny_config(iterations=2), demos, tmp_path / "b")
    first.train()
    config, state = resolve_resume(tmp_path / "b")
    resumed = Trainer(replace(config, run=replace(config.run, iterations=4)), demos, tmp_path / "b", resume_state=state)
    assert resumed.iteration == 2
    resumed.train()
    for x, y in zip(_params(straight), _params(resumed)):
        assert torch.equal(x, y)
    assert len(resumed.replays[1]) == len(straight.replays[1])
    assert [r["iteration"] for r in read_metrics(tmp_path / "b")] == [0, 1, 2, 3]
    # The runs really trained: parameters moved away from their start.
    fresh = Trainer(tiny_config(iterations=0), demos, tmp_path / "c")
    assert not torch.equal(fresh.policy.net[0].weight, straight.policy.net[0].weight)
    assert not torch.equal(fresh.discs[0].net[0].weight, straight.discs[0].net[0].weight)


def test_updates_take_the_cores_the_physics_leaves_idle(datasets, tmp_path: Path) -> None:
    demos = load_demonstrations(datasets[0], [datasets[1]])
    trainer = Trainer(tiny_config(iterations=2, update_threads=2), demos, tmp_path / "run")
    seen: dict[str, set[int]] = {"physics": set(), "disc": set(), "ppo": set()}

    def counted(name, function):
        def call(*args, **kwargs):
            seen[name].add(torch.get_num_threads())
            return function(*args, **kwargs)
        return call

    trainer.env.step = counted("physics", trainer.env.step)
    trainer._update_discriminators = counted("disc", trainer._update_discriminators)
    trainer.ppo.update = counted("ppo", trainer.ppo.update)
    trainer.train()
    assert seen == {"physics": {1}, "disc": {2}, "ppo": {2}}  # run.torch_threads = 1 in the rollouts
    assert torch.get_num_threads() == 1
    # 0: this process's share of the cores.
    assert Trainer(tiny_config(iterations=0), demos, tmp_path / "auto").update_threads == available_cores()


def test_snapshots_at_multiples_of_keep_every_outlive_the_pruning(datasets, tmp_path: Path) -> None:
    demos = load_demonstrations(datasets[0], [datasets[1]])
    # Snapshots every 2 iterations; the newest one is kept, and those at multiples of 4.
    Trainer(tiny_config(iterations=10, keep_checkpoints=1, keep_every=4), demos, tmp_path / "run").train()
    kept = sorted(p.name for p in (tmp_path / "run" / "checkpoints").glob("iter_*.pt"))
    assert kept == ["iter_000004.pt", "iter_000008.pt", "iter_000010.pt"]
    Trainer(tiny_config(iterations=4, keep_checkpoints=1), demos, tmp_path / "plain").train()
    assert sorted(p.name for p in (tmp_path / "plain" / "checkpoints").glob("iter_*.pt")) == ["iter_000004.pt"]


def test_cli_refuses_a_stale_dataset(datasets, tmp_path: Path) -> None:
    ds, duo = datasets
    stale = tmp_path / "stale.h5"
    stale.write_bytes(ds.read_bytes())
    with h5py.File(stale, "r+") as h5:
        h5.attrs["obs_spec_hash"] = "ffffffffffffffff"
    result = CliRunner().invoke(app, ["train", "--single", str(stale), "--interaction", str(duo),
                                      "--out", str(tmp_path / "run")])
    assert result.exit_code == 2
    assert "error:" in result.output and "stale.h5" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "run").exists()


def test_cli_names_a_bad_option_value(datasets, tmp_path: Path) -> None:
    ds, duo = datasets
    cases = [(["--device", "tpu"], "run.device must be cpu, cuda or cuda:N, got 'tpu'"),  # was torch's traceback
             (["--envs", "0"], "run.n_envs must be >= 1, got 0"),
             (["--iterations", "-3"], "run.iterations must be >= 0, got -3"),
             (["--seed", "-1"], "Invalid value for '--seed'"),  # was numpy's traceback
             # it said "--interaction-0 and --interaction-1 go together", where -1 was not the mistake
             (["--interaction-0", str(duo)], "give either --interaction or --interaction-0/--interaction-1, not both")]
    for args, message in cases:
        result = CliRunner().invoke(app, ["train", "--single", str(ds), "--interaction", str(duo), *args,
                                          "--out", str(tmp_path / "run")])
        assert result.exit_code == 2, result.output
        assert message in result.stderr and "Traceback" not in result.output
        assert not (tmp_path / "run").exists()


def test_sigterm_saves_a_checkpoint_and_stops(datasets, tmp_path: Path) -> None:
    import os
    import signal

    demos = load_demonstrations(datasets[0], [datasets[1]])
    trainer = Trainer(tiny_config(iterations=50), demos, tmp_path / "run",
                      progress=lambda m: os.kill(os.getpid(), signal.SIGTERM) if m["iteration"] == 0 else None)
    summary = trainer.train()
    assert summary.interrupted and summary.iterations == 1
    _, state = resolve_resume(tmp_path / "run")
    assert state["iteration"] == 1
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored


def test_nan_guard_skips_updates_and_goes_on(datasets, tmp_path: Path) -> None:
    demos = load_demonstrations(datasets[0], [datasets[1]])
    trainer = Trainer(tiny_config(iterations=2), demos, tmp_path / "run")
    with torch.no_grad():
        trainer.discs[0].net[0].weight[0, 0] = float("nan")  # motion rewards and D^M loss become NaN
    before = trainer.policy.net[0].weight.clone()
    summary = trainer.train()
    assert summary.iterations == 2
    rows = read_metrics(tmp_path / "run")
    assert rows[-1]["nan_skips"] >= 2 * (2 * 2 + 2)  # every PPO minibatch and D^M step of both iterations
    assert torch.equal(trainer.policy.net[0].weight, before)  # no NaN update reached the policy
    assert torch.isfinite(trainer.discs[1].net[0].weight).all()  # the other priors kept training


def test_heading_task_with_lsgan_and_bf16(datasets, tmp_path: Path) -> None:
    demos = load_demonstrations(datasets[0], [datasets[1]])
    c = tiny_config(iterations=2, bf16=True)
    c = replace(c, reward=replace(c.reward, control="heading", heading_resample_steps=4),
                disc=replace(c.disc, loss="lsgan"), schedule=replace(c.schedule, control_start=0, control_ramp=0))
    trainer = Trainer(c, demos, tmp_path / "run")
    start_dirs = trainer.targets.directions.copy()
    trainer.train()
    rows = read_metrics(tmp_path / "run")
    assert all(0.0 <= r["reward_control"] <= 1.0 for r in rows)
    assert all(0.0 <= r["reward_motion"] <= 2.0 for r in rows)  # LSGAN rewards are bounded by the scale
    assert not np.allclose(trainer.targets.directions, start_dirs)  # targets were redrawn
    policy = load_policy(tmp_path / "run")
    assert policy.heading and policy.mlp[0].in_features == 274 + 2 + 2
    obs = np.zeros((3, 2, 274), dtype=np.float32)
    with pytest.raises(ValueError, match="heading"):
        policy.act(obs)
    assert policy.act(obs, heading=np.tile([1.0, 0.0], (3, 2, 1))).shape == (3, 2, 28)


def test_the_approach_term_reaches_the_control_reward(datasets, tmp_path: Path) -> None:
    demos = load_demonstrations(datasets[0], [datasets[1]])
    c = tiny_config(iterations=2)
    c = replace(c, schedule=replace(c.schedule, control_start=0, control_ramp=0))
    # approach weight 1 with a zero error scale: r^C is the approach term alone, 1 on every step.
    approach_only = replace(c, reward=replace(c.reward, control="damage-max",
                                              approach_weight=1.0, approach_error_scale=0.0))
    metrics: list[dict] = []
    Trainer(approach_only, demos, tmp_path / "run", progress=metrics.append).train()
    for m in metrics:
        assert m["reward_control"] == pytest.approx(1.0)
        assert 0.0 <= m["damage_dealt_by_hands"] <= m["damage_dealt"]


@pytest.mark.parametrize("statistics", ["mixture", "demonstrations"])
def test_interaction_statistics_from_demonstrations_stay_fixed(datasets, tmp_path: Path, statistics: str) -> None:
    demos = load_demonstrations(datasets[0], [datasets[1]])
    c = tiny_config(iterations=2)
    trainer = Trainer(replace(c, disc=replace(c.disc, interaction_statistics=statistics)), demos, tmp_path / "run")
    start = [(d.normalizer.count.clone(), d.normalizer.mean.clone()) for d in trainer.discs]
    for d, data in zip(trainer.discs, trainer.demo_tensors):  # every discriminator starts on its own data
        assert torch.allclose(d.normalizer.mean, data.double().mean(0))
    trainer.train()
    moved = [not torch.equal(d.normalizer.mean, mean) or d.normalizer.count != count
             for d, (count, mean) in zip(trainer.discs, start)]
    # D^M always takes the agents in; D^I_0 and D^I_1 only under the mixture.
    assert moved == [True, statistics == "mixture", statistics == "mixture"]


def test_interaction_statistics_switch_to_the_data_at_an_iteration_and_resume_exactly(datasets, tmp_path: Path) -> None:
    demos = load_demonstrations(datasets[0], [datasets[1]])

    def config(iterations: int):
        c = tiny_config(iterations=iterations)
        return replace(c, disc=replace(c.disc, interaction_statistics="demonstrations", interaction_statistics_from=1))

    before = Trainer(config(1), demos, tmp_path / "before")
    before.train()  # iteration 0 comes before the switch: the mixture took agents in
    assert all(d.normalizer.count > len(data) for d, data in zip(before.discs[1:], before.demo_tensors[1:]))
    straight = Trainer(config(4), demos, tmp_path / "a")
    straight.train()
    for d, data in zip(straight.discs[1:], straight.demo_tensors[1:]):  # from iteration 1: the data's alone
        assert d.normalizer.count == len(data)
        assert torch.allclose(d.normalizer.mean, data.double().mean(0))
    assert straight.discs[0].normalizer.count > len(straight.demo_tensors[0])  # D^M keeps the mixture
    first = Trainer(config(2), demos, tmp_path / "b")
    first.train()
    resumed_config, state = resolve_resume(tmp_path / "b")
    resumed = Trainer(replace(resumed_config, run=replace(resumed_config.run, iterations=4)), demos, tmp_path / "b",
                      resume_state=state)
    resumed.train()  # sets the data statistics again on its first iteration: the same values
    for x, y in zip(_params(straight), _params(resumed)):
        assert torch.equal(x, y)


def test_a_resumed_runs_csv_is_rewritten_under_todays_columns(tmp_path: Path) -> None:
    """A run logged by code with fewer columns gets them by name, so appended rows line up; a
    column that today's code no longer writes keeps its values."""
    old_columns = [c for c in CSV_COLUMNS if c != "damage_dealt_by_hands"] + ["retired_metric"]
    (tmp_path / "metrics.csv").write_text(",".join(old_columns) + "\n" + ",".join(map(str, range(len(old_columns)))) + "\n")
    logger = RunLogger(tmp_path)
    logger.log({"iteration": 7, "damage_dealt": 2.5, "damage_dealt_by_hands": 0.5, "fighter_distance": 1.25})
    logger.close()
    old, new = read_metrics(tmp_path)
    assert all(old[c] == i for i, c in enumerate(old_columns)) and np.isnan(old["damage_dealt_by_hands"])
    assert (new["iteration"], new["damage_dealt"], new["damage_dealt_by_hands"], new["fighter_distance"]) == (7, 2.5, 0.5, 1.25)
    assert np.isnan(new["retired_metric"])
    header = (tmp_path / "metrics.csv").read_text().splitlines()[0].split(",")
    assert header == [*CSV_COLUMNS, "retired_metric"]
    again = RunLogger(tmp_path)  # a second resume leaves the file as it is
    again.log({"iteration": 8})
    again.close()
    assert [row["iteration"] for row in read_metrics(tmp_path)] == [0, 7, 8]
