"""Reports, ONNX export, run rendering and the imitation report on tiny trained runs."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from maaip.cli import app
from maaip.rl.demos import load_demonstrations
from maaip.rl.trainer import Trainer
from test_rl_data import make_datasets
from test_rl_trainer import tiny_config

runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("runs")
    ds, duo = make_datasets(folder)
    demos = load_demonstrations(ds, [duo])
    out = {"ds": ds, "duo": duo}
    for control in ("none", "heading", "damage-min"):
        config = tiny_config(iterations=2)
        config = replace(config, reward=replace(config.reward, control=control)).validate()
        Trainer(config, demos, folder / control).train()
        out[control] = folder / control
    return out


def test_damage_report_is_seeded_consistent_and_written_four_ways(runs, tmp_path) -> None:
    args = ["report", "damage", str(runs["none"]), "--episodes", "3", "--length", "25", "--out", str(tmp_path), "--json"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    report = json.loads(first.stdout)
    (run,) = report["runs"]
    assert (run["control"], run["episodes"], run["length"]) == ("none", 3, 25)
    assert len(run["received"]) == len(run["dealt"]) == len(run["falls"]) == 2
    # Whatever fighter 0 received, fighter 1 dealt (same episodes, same contacts).
    assert run["received"][0] == pytest.approx(run["dealt"][1]) and run["received"][1] == pytest.approx(run["dealt"][0])
    assert min(run["received"]) >= 0
    assert all(0.0 <= h <= d + 1e-9 for h, d in zip(run["dealt_by_hands"], run["dealt"]))
    # The per-episode sums behind the means, and the episodes with any hit.
    per_episode = np.array(run["received_per_episode"])
    assert per_episode.shape == (3, 2)
    np.testing.assert_allclose(per_episode.mean(0), run["received"])
    np.testing.assert_allclose(np.array(run["dealt_per_episode"]), per_episode[:, ::-1])
    assert run["episodes_hit"] == (per_episode > 0).sum(0).tolist()
    again = json.loads(runner.invoke(app, args).stdout)
    assert again == report  # same seeded starts, deterministic means
    for suffix in ("csv", "md", "json", "png"):
        assert (tmp_path / f"damage.{suffix}").stat().st_size > 0
    assert "none" in (tmp_path / "damage.md").read_text()
    # The file is the report --json prints (it held the table's rows: no "runs", episodes or length).
    assert json.loads((tmp_path / "damage.json").read_text()) == report


def test_the_printed_table_tells_runs_apart_in_80_columns(tmp_path, monkeypatch) -> None:
    """Two runs both called "run" (a/run, b/run) read "run" twice, and at 80 columns damages in
    the thousands squeezed the run column away and cut the falls to "f0 / …"."""
    import maaip.eval.reports as reports
    from test_bench_damage import result

    heavy = np.array([[1659.4, 1676.0], [1234.5, 987.6]])
    results = [result("none", heavy), result("damage-max", heavy * 2)]
    for r, folder in zip(results, ("a/run", "b/run")):
        r.run = str(tmp_path / folder)
    monkeypatch.setattr(reports, "evaluate_runs", lambda runs, **kwargs: results)
    out = runner.invoke(app, ["report", "damage", "a/run", "b/run", "--out", str(tmp_path / "rep")],
                        env={"COLUMNS": "80"})
    assert out.exit_code == 0, out.output
    rows = [line.split() for line in out.stdout.splitlines() if line.split()[:1] in (["a/run"], ["b/run"])]
    assert [row[:2] for row in rows] == [["a/run", "none"], ["b/run", "damage-max"]]
    assert rows[0][2:5] == ["1447", "/", "1332"] and "…" not in out.stdout
    assert "a/run: fighters 2.00 m apart" in out.stdout


def test_episodes_start_from_the_interaction_datasets_paired_states(runs) -> None:
    from maaip.eval.reports import Starts, evaluation_env

    starts = Starts.from_interaction(runs["duo"])
    assert starts.qpos.shape == (29, 2, 35) and starts.source == str(runs["duo"])
    qpos, qvel = evaluation_env(6, 10, seed=3, starts=starts).fighter_states()
    # Every scene holds one recorded frame of both fighters, poses and velocities together.
    for scene_qpos, scene_qvel in zip(qpos, qvel):
        (frame,) = np.flatnonzero(np.all(starts.qpos == scene_qpos, axis=(1, 2)))
        np.testing.assert_array_equal(starts.qvel[frame], scene_qvel)
    again, _ = evaluation_env(6, 10, seed=3, starts=starts).fighter_states()
    np.testing.assert_array_equal(again, qpos)  # seeded: every run gets the same frames
    placed, _ = evaluation_env(6, 10, seed=3).fighter_states()
    assert not any(np.all(starts.qpos == scene, axis=(1, 2)).any() for scene in placed)


def test_damage_report_from_dataset_starts_names_them(runs, tmp_path) -> None:
    args = ["report", "damage", str(runs["none"]), "--episodes", "2", "--length", "8", "--out", str(tmp_path)]
    (run,) = json.loads(runner.invoke(app, [*args, "--starts-from", str(runs["duo"]), "--json"]).stdout)["runs"]
    assert run["starts"] == str(runs["duo"])
    assert f"from {runs['duo']}" in (tmp_path / "damage.md").read_text()
    (plain,) = json.loads(runner.invoke(app, [*args, "--json"]).stdout)["runs"]
    assert plain["starts"] == "random placements"
    missing = tmp_path / "nowhere.h5"
    bad = runner.invoke(app, [*args, "--starts-from", str(missing)])
    assert bad.exit_code == 2 and str(missing) in bad.output and "Traceback" not in bad.output
    assert len(bad.output.strip().splitlines()) == 1


def test_paired_bootstrap_counts_resamples_with_the_lower_mean() -> None:
    from maaip.eval.reports import ReportError, paired_bootstrap_below

    below = np.arange(32.0)
    assert paired_bootstrap_below(below, below + 1) == 1.0
    assert paired_bootstrap_below(below, below) == 0.0  # ties are not below
    assert paired_bootstrap_below(np.zeros(32), np.zeros(32)) == 0.0
    # One heavy episode: mean(a) < mean(b) = 1 only in resamples that skip it, (31/32)^32 = 0.362.
    heavy = np.r_[np.zeros(31), 100.0]
    assert paired_bootstrap_below(heavy, np.ones(32), resamples=4000) == pytest.approx((31 / 32) ** 32, abs=0.03)
    with pytest.raises(ReportError, match="equal-length"):
        paired_bootstrap_below(np.zeros(3), np.zeros(4))
    # Per step on its feet: a receives more per episode than b but stays up twice as long, so its
    # rate is lower in every resample (2 N per step against 3), though its mean sum is higher.
    a, b = np.full(32, 40.0), np.full(32, 30.0)
    assert paired_bootstrap_below(a, b) == 0.0
    assert paired_bootstrap_below(a, b, a_steps=np.full(32, 20.0), b_steps=np.full(32, 10.0)) == 1.0
    with pytest.raises(ReportError, match="both"):
        paired_bootstrap_below(a, b, a_steps=np.ones(32))
    with pytest.raises(ReportError, match="positive"):
        paired_bootstrap_below(a, b, a_steps=np.zeros(32), b_steps=np.ones(32))


def test_damage_report_compares_control_runs_with_the_imitation_run(runs, tmp_path) -> None:
    args = ["report", "damage", str(runs["none"]), str(runs["damage-min"]), "--episodes", "3", "--length", "30",
            "--out", str(tmp_path)]
    report = json.loads(runner.invoke(app, [*args, "--json"]).stdout)
    base, low = report["runs"]
    comparisons = report["comparisons"]
    assert [(c["control"], c["fighter"], c["measure"]) for c in comparisons] == [
        ("damage-min", 0, "received"), ("damage-min", 1, "received")]
    for c in comparisons:
        assert (c["value"], c["baseline"]) == (low["received"][c["fighter"]], base["received"][c["fighter"]])
        assert c["baseline_run"] == str(runs["none"]) and c["held"] == (c["value"] < c["baseline"])
        assert 0.0 <= c["p"] <= c["ceiling"] <= 1.0
    table = runner.invoke(app, args)
    assert table.exit_code == 0, table.output
    assert f"against the imitation-only run {runs['none']}" in " ".join(table.output.split())
    assert f"fighter 1: damage-min received {low['received'][1]:.1f} < imitation" in table.output
    # The per-episode sums behind the table, one row per run and episode.
    lines = (tmp_path / "damage_episodes.csv").read_text().splitlines()
    assert lines[0] == "run,control,episode,steps,received_f0,received_f1,dealt_f0,dealt_f1"
    assert len(lines) == 1 + 2 * 3
    rows = [line.split(",") for line in lines[1:]]
    assert [(r[1], int(r[2])) for r in rows] == [(c, k) for c in ("none", "damage-min") for k in range(3)]
    np.testing.assert_allclose([float(r[5]) for r in rows[3:]], np.array(low["received_per_episode"])[:, 1],
                               rtol=1e-5)
    alone = json.loads(runner.invoke(app, ["report", "damage", str(runs["damage-min"]), "--episodes", "1",
                                           "--length", "5", "--out", str(tmp_path), "--json"]).stdout)
    assert "comparisons" not in alone  # no imitation-only run to compare with


def test_comparisons_pair_the_episodes_and_read_damage_max_the_other_way() -> None:
    from maaip.eval.reports import compare_to_imitation
    from test_bench_damage import result

    twin = np.zeros((40, 2))
    twin[:, 0] = 5.0
    more = result("damage-max", twin * 3)  # deals (what the opponent receives) 15 where the twin deals 5
    less = result("damage-min", twin / 5)
    checks = compare_to_imitation([less, result("none", twin), more])
    assert [(c.fighter, c.control) for c in checks] == [(0, "damage-min"), (0, "damage-max"),
                                                       (1, "damage-min"), (1, "damage-max")]
    min_f0, max_f0, min_f1, max_f1 = checks
    assert min_f0.held and min_f0.p == 1.0 and (min_f0.value, min_f0.baseline) == (1.0, 5.0)
    assert max_f1.measure == "dealt" and max_f1.held and max_f1.p == 1.0 and max_f1.ceiling is None
    assert not max_f0.held and max_f0.p == 0.0  # fighter 0 deals nothing in either run
    assert not min_f1.held and min_f1.ceiling == 0.0  # a twin never hit: nothing can be below it
    assert compare_to_imitation([less, more]) == []


def test_damage_report_with_two_imitation_runs_compares_with_both_and_pools(runs, tmp_path) -> None:
    import shutil

    twin = shutil.copytree(runs["none"], tmp_path / "twin")
    args = ["report", "damage", str(runs["none"]), str(twin), str(runs["damage-min"]), "--episodes", "2",
            "--length", "20", "--out", str(tmp_path / "out")]
    report = json.loads(runner.invoke(app, [*args, "--json"]).stdout)
    assert [(c["fighter"], c["baseline_run"]) for c in report["comparisons"]] == [
        (f, str(base)) for f in (0, 1) for base in (runs["none"], twin)]
    (f0, f1) = report["pooled"]
    assert (f0["control"], f0["runs"], f0["baseline_runs"]) == ("damage-min", [str(runs["damage-min"])],
                                                                [str(runs["none"]), str(twin)])
    assert f1["value"] == report["runs"][2]["received"][1] and 0.0 <= f1["p"] <= 1.0
    assert report["runs"][2]["recipe"] == f1["recipe"] and f1["recipe"]["damage_scale"] > 0.0
    assert report["runs"][0]["recipe"] == report["runs"][1]["recipe"] == f1["baseline_recipe"]
    table = runner.invoke(app, args)
    assert table.exit_code == 0, table.output
    text = " ".join(table.output.split())
    assert "against the imitation-only runs" in text and "vs twin, P" in text
    assert "pooled over training samples" in text and "(1 run vs 2)" in text


def test_every_control_run_is_compared_with_every_imitation_run() -> None:
    from maaip.eval.reports import compare_to_imitation
    from test_bench_damage import result

    low, high = np.full((40, 2), 1.0), np.full((40, 2), 9.0)
    twin_a, twin_b = result("none", np.full((40, 2), 5.0)), result("none", np.full((40, 2), 0.5))
    twin_b = replace(twin_b, run="twin-b")
    checks = compare_to_imitation([twin_a, result("damage-min", low), twin_b, result("damage-max", high)])
    assert [(c.fighter, c.control, c.baseline_run) for c in checks] == [
        (f, control, twin) for f in (0, 1) for control in ("damage-min", "damage-max") for twin in ("none", "twin-b")]
    min_vs_a, min_vs_b = checks[:2]
    assert min_vs_a.held and min_vs_a.p == 1.0 and not min_vs_b.held and min_vs_b.p == 0.0


def test_pooled_bootstrap_resamples_training_samples_as_well_as_episodes() -> None:
    from maaip.eval.reports import ReportError, pooled_bootstrap_below

    b = [np.full(50, 5.0)]
    assert pooled_bootstrap_below([np.full(50, 1.0), np.full(50, 2.0)], b) == 1.0
    # One sample well below the baseline, one above it: each pairing alone is certain, the group
    # is not; it is below only where the resample draws the low sample twice (1 in 4).
    split = [np.full(50, 1.0), np.full(50, 10.0)]
    assert pooled_bootstrap_below(split, b, resamples=8000) == pytest.approx(0.25, abs=0.03)
    with pytest.raises(ReportError, match="same episodes"):
        pooled_bootstrap_below([np.zeros(4)], [np.zeros(5)])


def test_pooled_comparisons_group_the_runs_by_control_reward() -> None:
    from maaip.eval.reports import compare_pooled
    from test_bench_damage import result

    def named(control: str, name: str, value: float):
        return replace(result(control, np.full((20, 2), value)), run=name)

    twins = [named("none", "twin-a", 4.0), named("none", "twin-b", 6.0)]
    mins = [named("damage-min", "min-a", 1.0), named("damage-min", "min-b", 7.0)]
    pooled = compare_pooled([*twins, *mins, named("damage-max", "max-a", 8.0)])
    assert [(c.fighter, c.control) for c in pooled] == [(f, c) for f in (0, 1) for c in ("damage-min", "damage-max")]
    low, high = pooled[0], pooled[1]
    assert (low.value, low.baseline, low.runs, low.baseline_runs) == (4.0, 5.0, ["min-a", "min-b"], ["twin-a", "twin-b"])
    assert low.held and 0.0 < low.p < 1.0  # min-b above both twins: not beyond which samples were drawn
    assert high.measure == "dealt" and high.held and high.p == 1.0 and high.describe().endswith("(1 run vs 2)")
    assert compare_pooled([twins[0], mins[0]]) == []  # one of each: that is compare_to_imitation's pair


def test_pooled_comparisons_never_pool_two_recipes_of_one_reward() -> None:
    from maaip.eval.reports import compare_pooled
    from test_bench_damage import result

    def run(control: str, name: str, value: float, **recipe: float):
        return replace(result(control, np.full((20, 2), value)), run=name, recipe=recipe)

    twins = [run("none", f"twin-{k}", 5.0, w_motion=0.2) for k in "ab"]
    steep = [run("damage-min", f"steep-{k}", 1.0, damage_scale=0.05) for k in "ab"]
    soft = run("damage-min", "soft", 9.0, damage_scale=0.005)
    pooled = [c for c in compare_pooled([*twins, steep[0], soft, steep[1]]) if c.fighter == 0]
    assert [(c.runs, c.distinction) for c in pooled] == [(["steep-a", "steep-b"], "damage_scale 0.05"),
                                                        (["soft"], "damage_scale 0.005")]
    assert pooled[0].held and pooled[0].p == 1.0 and not pooled[1].held  # pooled together: 3.7, "below"
    assert pooled[0].recipe == {"damage_scale": 0.05} and pooled[0].baseline_distinction == ""
    assert pooled[0].describe().startswith("fighter 0: damage-min [damage_scale 0.05] received 1.0 < imitation 5.0")
    # Imitation-only runs of two recipes are two baselines; a setting one recipe lacks reads "-".
    other = run("none", "twin-c", 5.0, w_motion=0.5, w_interaction=0.5)
    groups = [(c.baseline_runs, c.baseline_distinction) for c in compare_pooled([*twins, other, *steep])
              if c.fighter == 0]
    assert groups == [(["twin-a", "twin-b"], "w_interaction -, w_motion 0.2"),
                      (["twin-c"], "w_interaction 0.5, w_motion 0.5")]


def test_damage_table_says_when_no_fighter_touched_the_other(runs, tmp_path) -> None:
    args = ["report", "damage", str(runs["none"]), "--episodes", "2", "--length", "6", "--out", str(tmp_path)]
    (run,) = json.loads(runner.invoke(app, [*args, "--json"]).stdout)["runs"]
    table = runner.invoke(app, args)
    assert table.exit_code == 0, table.output
    assert ("do not engage" in table.output) == (max(run["received"]) == 0.0)
    # One cell per quantity holds both fighters' figures, as the JSON has them, in column order.
    share = [h / d if d > 0 else 0.0 for h, d in zip(run["dealt_by_hands"], run["dealt"])]
    cells = [f"{x[0]:.2f} / {x[1]:.2f}" for x in (run["received"], run["dealt"], share)]
    cells += [f"{run[k][0]} / {run[k][1]}" for k in ("episodes_hit", "falls")]
    row = r"\s+".join(re.escape(c) for c in ["none", *cells])
    assert re.search(row, table.output), table.output
    assert "hit: episodes in which the fighter received any damage" in table.output
    apart = (f"fighters {run['distance_m']:.2f} m apart on average, {run['closest_m']:.2f} m at the closest; "
             f"bouts of {run['bout_steps']:.0f} steps")
    assert apart in " ".join(table.output.split()), table.output
    assert max(run["received"]) == 0.0  # 6 steps from >= 1 m apart: nobody is reached


def test_damage_report_measures_how_far_apart_the_fighters_stay(runs) -> None:
    from maaip.eval.reports import evaluate_runs, evaluation_env

    qpos, _ = evaluation_env(4, 1, seed=5).fighter_states()
    start = np.linalg.norm(qpos[:, 0, :2] - qpos[:, 1, :2], axis=-1)  # the pelvis roots
    assert np.all((start >= 1.0) & (start <= 3.0))  # the random placements' separation
    (one_step,) = evaluate_runs([runs["none"]], episodes=4, length=1, seed=5)
    assert one_step.distance_m == pytest.approx(start.mean()) and one_step.closest_m == pytest.approx(start.mean())
    (longer,) = evaluate_runs([runs["none"]], episodes=4, length=40, seed=5)
    # The closest approach includes the start, and no mean is below its episode's minimum.
    assert longer.closest_m <= start.mean() + 1e-9 and longer.closest_m <= longer.distance_m
    assert longer.distance_m != pytest.approx(start.mean())  # the fighters moved
    assert one_step.bout_steps == 1.0 and 1.0 <= longer.bout_steps <= 40.0
    assert one_step.steps_per_episode == [1.0] * 4 and np.mean(longer.steps_per_episode) == pytest.approx(longer.bout_steps)


def test_random_placements_can_start_the_fighters_within_reach(runs, tmp_path) -> None:
    from maaip.eval.reports import MIN_SEPARATION, evaluation_env
    from maaip.sim.humanoid import N_ACTUATED

    env = evaluation_env(64, 1, seed=5, separation=(0.9, 1.6))
    qpos, _ = env.fighter_states()
    start = np.linalg.norm(qpos[:, 0, :2] - qpos[:, 1, :2], axis=-1)
    assert np.all((start >= 0.9) & (start <= 1.6)) and env.config.separation == (0.9, 1.6)  # restarts too
    # At the closest range allowed, randomly turned default poses do not touch yet.
    closest = evaluation_env(256, 1, seed=0, separation=(MIN_SEPARATION, MIN_SEPARATION))
    assert closest.step(np.zeros((256, 2, N_ACTUATED))).damage.received.max() == 0.0

    args = ["report", "damage", str(runs["none"]), "--episodes", "2", "--length", "4", "--out", str(tmp_path)]
    (run,) = json.loads(runner.invoke(app, [*args, "--separation", "0.9,1.6", "--json"]).stdout)["runs"]
    assert run["starts"] == "random placements 0.9-1.6 m apart"
    assert "from random placements 0.9-1.6 m apart" in (tmp_path / "damage.md").read_text()
    (default,) = json.loads(runner.invoke(app, [*args, "--separation", "1,3", "--json"]).stdout)["runs"]
    assert default["starts"] == "random placements"  # training's range goes unnamed, as without the option
    for bad in ("0.3,1", "1.6,0.9", "1", "x,y", "1,nan"):
        result = runner.invoke(app, [*args, "--separation", bad])
        assert result.exit_code == 2 and "--separation" in result.output, (bad, result.output)
        assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
    both = runner.invoke(app, [*args, "--separation", "0.9,1.6", "--starts-from", str(runs["duo"])])
    assert both.exit_code == 2 and str(runs["duo"]) in both.output


def test_heading_report_scores_in_unit_range(runs, tmp_path) -> None:
    result = runner.invoke(app, ["report", "heading", str(runs["heading"]), str(runs["none"]), "--episodes", "2",
                                 "--length", "20", "--out", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    heading_run, plain_run = json.loads(result.stdout)["runs"]
    assert heading_run["control"] == "heading" and plain_run["control"] == "none"
    for run in (heading_run, plain_run):
        assert all(0.0 <= v <= 1.0 for v in run["heading_return"])
    # The table says how far apart the fighters went (the task should keep the interaction), as the CSV does.
    table = runner.invoke(app, ["report", "heading", str(runs["heading"]), "--episodes", "2", "--length", "20",
                                "--out", str(tmp_path)])
    assert table.exit_code == 0, table.output
    assert f"{heading_run['distance_m']:.2f} m apart on average" in table.output
    assert "not on the heading task" not in table.stderr
    # A run trained without the task is scored too, as a baseline, and the note says so.
    plain = runner.invoke(app, ["report", "heading", str(runs["none"]), "--episodes", "2", "--length", "20",
                                "--out", str(tmp_path / "plain")])
    assert plain.exit_code == 0, plain.output
    assert (f"note: {runs['none']} was trained with control 'none', not on the heading task"
            in " ".join(plain.stderr.split()))
    header, row = (tmp_path / "heading.csv").read_text().splitlines()[:2]
    assert "distance_m" in header and "closest_m" in header and "bout_steps" in header
    # A heading-conditioned policy cannot be scored on damage without its targets.
    # It is named (among several runs, "this run" said which not), before any run is evaluated.
    bad = runner.invoke(app, ["report", "damage", str(runs["none"]), str(runs["heading"]), "--episodes", "1",
                              "--length", "5", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and (f"error: {runs['heading']}: trained on the heading task: evaluate it with "
                                   "`maaip report heading`") in " ".join(bad.stderr.split())


def test_onnx_export_matches_torch(runs, tmp_path) -> None:
    import onnxruntime

    from maaip.eval.onnx_export import torch_reference

    for name in ("none", "heading"):
        path = tmp_path / f"{name}.onnx"
        result = runner.invoke(app, ["export", str(runs[name]), "-o", str(path)])
        assert result.exit_code == 0, result.output
        inputs = "obs (N, 274), fighter (N,)" + (", heading (N, 2)" if name == "heading" else "")
        assert f"inputs {inputs}; output action (N, 28) radians" in result.stdout
        rng = np.random.default_rng(1)
        obs = rng.normal(size=(7, 274)).astype(np.float32) * 3
        fighter = np.array([0, 1, 0, 1, 1, 0, 0], dtype=np.int64)
        feeds = {"obs": obs, "fighter": fighter}
        heading = None
        if name == "heading":
            angle = rng.uniform(-np.pi, np.pi, 7)
            heading = np.stack([np.cos(angle), np.sin(angle)], axis=1).astype(np.float32)
            feeds["heading"] = heading
        (onnx_actions,) = onnxruntime.InferenceSession(str(path)).run(None, feeds)
        np.testing.assert_allclose(onnx_actions, torch_reference(runs[name], obs, fighter, heading), atol=1e-4)


def test_export_refuses_a_name_that_is_not_onnx(runs) -> None:
    # `-o` naming the run's own checkpoint (or a dataset) used to replace it with ONNX.
    checkpoint = runs["none"] / "checkpoints" / "last.pt"
    before = checkpoint.read_bytes()
    result = runner.invoke(app, ["export", str(runs["none"]), "-o", str(checkpoint)])
    assert result.exit_code == 2, result.output
    assert "last.pt: the policy is exported as ONNX; name it *.onnx (nothing written)" in " ".join(result.stderr.split())
    assert checkpoint.read_bytes() == before and "Traceback" not in result.output


def test_render_and_imitation_of_a_run(runs, tmp_path) -> None:
    frames = tmp_path / "frames"
    result = runner.invoke(app, ["render", str(runs["none"]), "-o", str(frames), "--frames", "3", "--width", "160",
                                 "--height", "120"])
    assert result.exit_code == 0, result.output
    assert len(list(frames.glob("*.png"))) == 3

    from maaip.eval.imitation import report_imitation_run

    report = report_imitation_run(runs["none"], runs["ds"], runs["duo"], envs=2, steps=40).to_dict()
    assert json.dumps(report)  # serialisable for --json
    assert (report["envs"], report["steps"]) == (2, 40)
    assert report["single"] is not None and report["interaction"] is not None
    assert len(report["falls_per_minute"]) == 2 and report["mean_distance_m"] > 0

    result = runner.invoke(app, ["report", "imitation", str(runs["none"]), "--single", str(runs["ds"]),
                                 "--interaction", str(runs["duo"]), "--envs", "2", "--steps", "40"])
    assert result.exit_code == 0, result.output
    assert "2 scenes x 40 steps" in result.stdout and "gloves on target / min" in result.stdout
    assert f"{report['interaction']['nearest_neighbour']['ratio']:.2f}" in result.stdout  # the same seeded scenes
    # Without the flags: the datasets the run was trained on (the flags were required).
    plain = runner.invoke(app, ["report", "imitation", str(runs["none"]), "--envs", "2", "--steps", "40", "--json"])
    assert plain.exit_code == 0, plain.output
    assert json.loads(plain.stdout) == json.loads(json.dumps(report))
    swapped = runner.invoke(app, ["report", "imitation", str(runs["none"]), "--interaction", str(runs["ds"])])
    assert swapped.exit_code == 2 and f"{runs['ds']}: is a single dataset, expected the interaction one" in " ".join(
        swapped.stderr.split())  # it read "is an single dataset"


def test_a_fall_can_restart_the_scene_so_that_every_episode_lasts_its_length(runs, tmp_path) -> None:
    from maaip.eval.reports import Starts, evaluate_runs

    # Half the starts are the recorded bout, half both fighters lying 4 m apart: those fall as
    # soon as falls count (after the 5 settling steps), whatever the policy does.
    duo = Starts.from_interaction(runs["duo"])
    lying = duo.qpos.copy()
    lying[:, :, 0], lying[:, :, 1], lying[:, :, 2] = [-2.0, 2.0], 0.0, 0.2
    lying[:, :, 3:7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]
    starts = Starts(np.concatenate([duo.qpos, lying]), np.concatenate([duo.qvel, np.zeros_like(duo.qvel)]), "mixed")
    (ended,) = evaluate_runs([runs["none"]], episodes=8, length=40, seed=2, starts=starts)
    (restarted,) = evaluate_runs([runs["none"]], episodes=8, length=40, seed=2, starts=starts, on_fall="restart")
    assert (ended.on_fall, restarted.on_fall) == ("end", "restart")
    steps = np.array(ended.steps_per_episode)
    fell = steps < 40
    assert np.any(steps == 6)  # some started lying down
    assert max(ended.falls) <= 8  # where a fall ends the episode, once per episode at most
    assert restarted.steps_per_episode == [40.0] * 8 and restarted.bout_steps == 40.0
    assert sum(restarted.falls) > sum(ended.falls)  # restarted lying, they fell again
    # Up to its first fall an episode is the same bout either way; only the restarted one goes on.
    ended_received, restarted_received = np.array(ended.received_per_episode), np.array(restarted.received_per_episode)
    np.testing.assert_array_equal(restarted_received[~fell], ended_received[~fell])
    assert np.all(restarted_received >= ended_received)

    args = ["report", "damage", str(runs["none"]), "--episodes", "2", "--length", "8", "--out", str(tmp_path)]
    result = runner.invoke(app, [*args, "--on-fall", "restart"])
    assert result.exit_code == 0, result.output
    assert "a fall restarts the scene, every episode lasts 8 steps" in (tmp_path / "damage.md").read_text()
    assert "how often the fighter fell (each restarts the scene)" in " ".join(result.output.split())
    bad = runner.invoke(app, [*args, "--on-fall", "sideways"])
    assert bad.exit_code == 2 and "sideways" in bad.output and "Traceback" not in bad.output
    assert len(bad.output.strip().splitlines()) == 1
    negative_seed = runner.invoke(app, [*args, "--seed", "-5"])  # was numpy's traceback
    assert negative_seed.exit_code == 2 and "Invalid value for '--seed'" in negative_seed.output
    assert "Traceback" not in negative_seed.output


def test_an_output_path_that_cannot_be_written_is_one_line_exit_2(runs, tmp_path) -> None:
    """A file where a folder goes (``--out ds.h5``) or a folder where a file goes: each command
    says which, exit 2, no traceback, and the file in the way is untouched."""
    in_the_way = tmp_path / "ds.h5"
    in_the_way.write_bytes(b"the user's data")
    folder = tmp_path / "fighter.onnx"  # a folder under the name export writes
    folder.mkdir()
    run = str(runs["none"])
    cases = [
        (["report", "damage", run, "--episodes", "1", "--length", "5", "--out", str(in_the_way)],
         f"{in_the_way}: cannot write: it is a file, not a folder"),
        (["report", "curves", run, "-o", str(in_the_way / "c.png")], f"{in_the_way}: cannot write: it is a file"),
        (["render", run, "--frames", "2", "--width", "64", "--height", "48", "-o", str(in_the_way / "frames")],
         f"{in_the_way}: cannot write: it is a file, not a folder"),
        (["export", run, "-o", str(folder)], f"{folder}: cannot write: it is a folder, not a file"),
        # a slash at the end names a folder: it wrote a file called new.onnx
        (["export", run, "-o", f"{tmp_path / 'new.onnx'}/"], f"{tmp_path / 'new.onnx'}/: ends in a slash"),
        (["train", "--single", str(runs["ds"]), "--interaction", str(runs["duo"]), "--iterations", "1",
          "--out", str(in_the_way / "run")],
         f"{in_the_way / 'run'}: cannot write: {in_the_way} is a file, not a folder"),
    ]
    for args, message in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert message in " ".join(result.stderr.split()), (args, result.stderr)
        assert "Traceback" not in result.output
    assert in_the_way.read_bytes() == b"the user's data" and list(folder.iterdir()) == []
    assert not (tmp_path / "new.onnx").exists()


def test_a_run_given_twice_is_refused_before_any_episode(runs, tmp_path) -> None:
    run = runs["none"]
    result = runner.invoke(app, ["report", "damage", str(run), f"{run}/", "--out", str(tmp_path / "rep")])
    assert result.exit_code == 2, result.output
    assert f"{run}/: given twice (as {run} too); give each run once" in " ".join(result.stderr.split())
    assert not (tmp_path / "rep").exists()
