"""Control rewards, reward schedule, GAE, normaliser, replay buffer and configuration."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from maaip.rl.config import (ConfigError, RewardConfig, cpu_preset, dumps_toml, from_dict, load_toml,
                             paper_preset)
from maaip.rl.mappo import bootstrap_values, bound_loss, gae
from maaip.rl.networks import GaussianPolicy
from maaip.rl.normalizer import RunningNormalizer
from maaip.rl.replay import ReplayBuffer
from maaip.rl.rewards import (OPPONENT_XY, ROOT_HEIGHT, ROOT_VELOCITY_XY, HeadingTargets, approach_reward,
                              damage_max_control, damage_max_reward, damage_min_control, damage_min_reward, heading_in_local_frame,
                              heading_reward, keep_away_reward, retreat_reward, root_yaw)
from maaip.rl.schedule import RewardSchedule, ramp_factor


def test_damage_rewards() -> None:
    f = np.array([0.0, 100.0, -200.0])
    assert damage_min_reward(f, 0.01).tolist() == pytest.approx([1.0, math.exp(-1), math.exp(-2)])
    assert damage_max_reward(f, 0.01).tolist() == pytest.approx([0.0, 1 - math.exp(-1), 1 - math.exp(-2)])


def test_approach_reward_pays_for_closing_in_and_saturates_within_reach() -> None:
    opponent = np.array([[2.0, 0.0], [0.0, 3.0], [0.0, 3.0], [0.6, 0.6], [2.0, 0.0]])
    velocity = np.array([[0.5, 0.0], [0.0, 0.2], [0.0, -0.5], [-1.0, 0.0], [2.0, 2.0]])
    r = approach_reward(opponent, velocity, speed=0.5, error_scale=4.0, reach=1.0)
    # at speed; 0.3 m/s short; backing off at 0.5 m/s (1 m/s short); within reach, whatever it does;
    # faster than v* (and sideways) along the direction to the opponent.
    assert r.tolist() == pytest.approx([1.0, math.exp(-4 * 0.09), math.exp(-4), 1.0, 1.0])


def test_damage_max_control_with_and_without_the_approach_term() -> None:
    dealt = np.array([[200.0, 0.0]])
    next_obs = np.zeros((1, 2, 274))
    next_obs[..., OPPONENT_XY] = [[3.0, 0.0], [-3.0, 0.0]]  # 3 m apart, fighter 1 turned away
    next_obs[..., ROOT_VELOCITY_XY] = [[0.5, 0.0], [0.5, 0.0]]  # both walk forward: 0 closes in, 1 walks off
    paper = RewardConfig(control="damage-max", damage_scale=0.01)
    assert damage_max_control(paper, dealt, next_obs)[0].tolist() == pytest.approx([1 - math.exp(-2), 0.0])
    mixed = replace(paper, approach_weight=0.5)
    expected = [0.5 * (1 - math.exp(-2)) + 0.5, 0.5 * math.exp(-4.0)]
    assert damage_max_control(mixed, dealt, next_obs)[0].tolist() == pytest.approx(expected)


def test_keep_away_reward_falls_as_the_opponent_closes_in_and_is_1_beyond_reach() -> None:
    opponent = np.array([[3.0, 0.0], [0.0, -1.0], [0.6, 0.0], [0.0, 0.0], [-0.3, 0.4]])
    r = keep_away_reward(opponent, reach=1.0, error_scale=4.0)
    # far; at reach exactly; 0.4 m inside; on top of it; 0.5 m away behind (the direction does not matter).
    assert r.tolist() == pytest.approx([1.0, 1.0, math.exp(-4 * 0.16), math.exp(-4), math.exp(-4 * 0.25)])


def test_damage_min_control_with_and_without_the_keep_away_term() -> None:
    received = np.array([[0.0, 100.0]])
    next_obs = np.zeros((1, 2, 274))
    next_obs[..., OPPONENT_XY] = [[0.5, 0.0], [2.0, 0.0]]  # fighter 0 untouched but close, fighter 1 hit from afar
    paper = RewardConfig(control="damage-min", damage_scale=0.01)
    assert damage_min_control(paper, received, next_obs)[0].tolist() == pytest.approx([1.0, math.exp(-1)])
    mixed = replace(paper, keep_away_weight=0.5)
    expected = [0.5 + 0.5 * math.exp(-1.0), 0.5 * math.exp(-1) + 0.5]
    assert damage_min_control(mixed, received, next_obs)[0].tolist() == pytest.approx(expected)
    with pytest.raises(ConfigError, match="damage-min reward only"):
        replace(cpu_preset(), reward=replace(paper, control="damage-max", keep_away_weight=0.5)).validate()
    for bad in ({"keep_away_weight": 1.5}, {"keep_away_reach": 0.0}, {"keep_away_error_scale": float("nan")},
                {"keep_away_min_height": -0.1}):
        with pytest.raises(ConfigError, match="keep_away"):
            replace(cpu_preset(), reward=replace(paper, **bad)).validate()
    for bad_scale in (0.0, -0.01, float("inf")):
        with pytest.raises(ConfigError, match="damage_scale"):
            replace(cpu_preset(), reward=replace(paper, damage_scale=bad_scale)).validate()


def test_keep_away_term_pays_only_while_the_pelvis_is_up_with_a_min_height() -> None:
    received = np.zeros((1, 2))
    next_obs = np.zeros((1, 2, 274))
    next_obs[..., OPPONENT_XY] = [[2.0, 0.0], [2.0, 0.0]]  # both out of reach
    next_obs[..., ROOT_HEIGHT] = [0.9, 0.5]  # fighter 0 standing, fighter 1 going down
    keep = RewardConfig(control="damage-min", damage_scale=0.01, keep_away_weight=0.5)
    assert damage_min_control(keep, received, next_obs)[0].tolist() == pytest.approx([1.0, 1.0])
    upright = replace(keep, keep_away_min_height=0.8)
    assert damage_min_control(upright, received, next_obs)[0].tolist() == pytest.approx([1.0, 0.5])


def test_retreat_reward_pays_for_backing_off_within_reach_and_is_1_beyond_it() -> None:
    opponent = np.array([[0.5, 0.0], [0.5, 0.0], [0.5, 0.0], [0.0, 0.8], [2.0, 0.0]])
    velocity = np.array([[-0.5, 0.0], [0.0, 0.0], [0.5, 0.0], [0.0, -1.0], [0.5, 0.0]])
    r = retreat_reward(opponent, velocity, speed=0.5, error_scale=4.0, reach=1.0)
    # backing off at v*; standing; stepping in; backing off faster than v* (opponent to the left);
    # stepping in from beyond reach (not its business there).
    assert r.tolist() == pytest.approx([1.0, math.exp(-4 * 0.25), math.exp(-4.0), 1.0, 1.0])


def test_damage_min_control_with_the_retreat_term() -> None:
    received = np.array([[0.0, 100.0]])
    next_obs = np.zeros((1, 2, 274))
    next_obs[..., OPPONENT_XY] = [[0.5, 0.0], [2.0, 0.0]]  # fighter 0 close, fighter 1 hit from afar
    next_obs[..., ROOT_VELOCITY_XY] = [[0.0, 0.0], [0.0, 0.0]]  # both stand still
    retreat = RewardConfig(control="damage-min", damage_scale=0.01, retreat_weight=0.5)
    expected = [0.5 + 0.5 * math.exp(-1.0), 0.5 * math.exp(-1) + 0.5]
    assert damage_min_control(retreat, received, next_obs)[0].tolist() == pytest.approx(expected)
    both = replace(retreat, retreat_weight=0.25, keep_away_weight=0.25)  # the three shares add up to 1
    keep = math.exp(-4 * 0.25)
    expected = [0.5 + 0.25 * keep + 0.25 * math.exp(-1.0), 0.5 * math.exp(-1) + 0.5]
    assert damage_min_control(both, received, next_obs)[0].tolist() == pytest.approx(expected)
    paper = RewardConfig(control="damage-min", damage_scale=0.01)
    with pytest.raises(ConfigError, match="damage-min reward only"):
        replace(cpu_preset(), reward=replace(paper, control="damage-max", retreat_weight=0.5)).validate()
    for bad in ({"retreat_weight": 0.6, "keep_away_weight": 0.5}, {"retreat_weight": -0.1}, {"retreat_reach": 0.0},
                {"retreat_speed": float("nan")}, {"retreat_error_scale": -1.0}):
        with pytest.raises(ConfigError, match="retreat"):
            replace(cpu_preset(), reward=replace(paper, **bad)).validate()


def test_damage_min_penalty_form_is_the_reward_minus_1_and_0_while_untouched() -> None:
    received = np.array([[0.0, 100.0]])
    next_obs = np.zeros((1, 2, 274))
    next_obs[..., OPPONENT_XY] = [[0.5, 0.0], [2.0, 0.0]]  # fighter 0 close and backing off, fighter 1 hit from afar
    next_obs[..., ROOT_VELOCITY_XY] = [[-0.5, 0.0], [0.0, 0.0]]
    paper = RewardConfig(control="damage-min", damage_scale=0.01, retreat_weight=0.5)
    penalty = replace(paper, damage_min_penalty=True)
    assert damage_min_control(penalty, received, next_obs)[0].tolist() == pytest.approx([0.0, 0.5 * math.exp(-1) - 0.5])
    assert (damage_min_control(penalty, received, next_obs)
            == pytest.approx(damage_min_control(paper, received, next_obs) - 1.0))
    with pytest.raises(ConfigError, match="damage_min_penalty is part of the damage-min reward only"):
        replace(cpu_preset(), reward=replace(paper, control="damage-max", retreat_weight=0.0,
                                             damage_min_penalty=True)).validate()


def test_reward_recipe_holds_what_shapes_the_reward_and_nothing_inert() -> None:
    base = cpu_preset()
    imitation = base.reward_recipe()
    assert imitation == {"w_motion": base.reward.w_motion, "w_interaction": base.reward.w_interaction}
    # A damage-min run's recipe ignores damage-max's approach options and the imitation-only weights.
    def damage_min(**options):
        return replace(base, reward=replace(base.reward, control="damage-min", **options)).reward_recipe()

    paper = damage_min()
    assert paper["keep_away_weight"] == 0.0 and "keep_away_reach" not in paper and "approach_weight" not in paper
    assert paper["w_control"] == base.reward.w_control and paper["control_ramp"] == base.schedule.control_ramp
    assert damage_min(approach_weight=0.5, approach_speed=2.0, w_motion=0.9, keep_away_reach=3.0) == paper
    assert damage_min(damage_scale=0.05) != paper
    keep = damage_min(keep_away_weight=0.5, keep_away_min_height=0.8)
    assert keep["keep_away_min_height"] == 0.8 and keep["keep_away_reach"] == base.reward.keep_away_reach
    assert paper["retreat_weight"] == 0.0 and "retreat_reach" not in paper
    assert damage_min(retreat_speed=2.0) == paper
    assert "damage_min_penalty" not in paper  # the paper's form: recipes of runs from before the option
    assert damage_min(damage_min_penalty=True) == {**paper, "damage_min_penalty": 1.0}
    retreat = damage_min(retreat_weight=0.5)
    assert retreat["retreat_reach"] == base.reward.retreat_reach and retreat["retreat_speed"] == base.reward.retreat_speed
    ramp = replace(base, reward=replace(base.reward, control="damage-min"),
                   schedule=replace(base.schedule, control_ramp=7))
    assert ramp.reward_recipe() == {**paper, "control_ramp": 7}


def test_heading_reward_and_frames() -> None:
    d = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    v = np.array([[1.5, 0.0, 0.3], [0.5, 2.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 0.0]])
    r = heading_reward(d, v, speed=1.0, error_scale=0.25)
    assert r.tolist() == pytest.approx([1.0, math.exp(-0.25 * 0.25), math.exp(-0.25 * 4), math.exp(-0.25)])
    yaw = np.array([0.0, np.pi / 2, np.pi])
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)
    got = root_yaw(quat)
    assert np.cos(got) == pytest.approx(np.cos(yaw), abs=1e-9) and np.sin(got) == pytest.approx(np.sin(yaw), abs=1e-9)
    # World +x seen by a fighter facing +y is on its right (-y in its frame).
    local = heading_in_local_frame(np.array([[1.0, 0.0]] * 3), yaw)
    assert local == pytest.approx(np.array([[1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]]), abs=1e-9)


def test_heading_targets_redraw_on_done() -> None:
    t = HeadingTargets(64, 2, resample_steps=10**9, rng=np.random.default_rng(0))
    assert np.linalg.norm(t.directions, axis=-1) == pytest.approx(np.ones((64, 2)))
    before = t.directions.copy()
    done = np.zeros(64, dtype=bool)
    done[:5] = True
    t.step(done)
    assert not np.allclose(t.directions[:5], before[:5]) and np.array_equal(t.directions[5:], before[5:])


def test_schedule() -> None:
    assert [ramp_factor(i, 10, 4) for i in (0, 9, 10, 11, 13, 50)] == [0, 0, 0.25, 0.5, 1.0, 1.0]
    assert ramp_factor(5, 5, 0) == 1.0
    s = RewardSchedule(0.1, 0.4, 0.5, interaction_start=10, interaction_ramp=10, control_start=30, control_ramp=5)
    assert s.weights(0) == (0.1, 0.0, 0.0)
    assert s.weights(14) == pytest.approx((0.1, 0.2, 0.0))
    assert s.weights(31) == pytest.approx((0.1, 0.4, 0.2))
    assert s.weights(1000) == pytest.approx((0.1, 0.4, 0.5))
    c = cpu_preset()
    assert c.weights() == (0.2, 0.8, 0.0)
    assert replace(c, reward=replace(c.reward, control="heading")).weights() == (0.1, 0.4, 0.5)


def test_gae_by_hand() -> None:
    gamma, lam = 0.9, 0.5
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5]])
    # Episode ends (fall) after step 1: no bootstrap there; step 2 bootstraps with 2.0.
    next_v = torch.tensor([[1.0], [0.0], [2.0]])
    done = torch.tensor([[False], [True], [False]])
    adv, ret = gae(r, v, next_v, done, gamma, lam)
    d2 = 3 + 0.9 * 2.0 - 1.5
    d1 = 2 + 0 - 1.0
    d0 = 1 + 0.9 * 1.0 - 0.5
    assert adv.squeeze().tolist() == pytest.approx([d0 + gamma * lam * d1, d1, d2])
    assert ret.squeeze().tolist() == pytest.approx((adv + v).squeeze().tolist())


def test_only_the_fighter_that_fell_loses_its_future() -> None:
    """Steps (T = 4) of one scene: inside the episode, a time limit, fighter 1 falls, a blow-up."""
    next_v = torch.tensor([[[1.0, 2.0]], [[3.0, 4.0]], [[5.0, 6.0]], [[7.0, 8.0]]])
    terminal_v = -next_v
    truncated = torch.tensor([[False], [True], [False], [False]])
    terminated = torch.tensor([[False], [False], [True], [False]])
    blowup = torch.tensor([[False], [False], [False], [True]])
    fell = torch.zeros((4, 1, 2), dtype=torch.bool)
    fell[2, 0, 1] = True
    out = bootstrap_values(next_v, terminal_v, truncated, terminated, blowup, fell)
    assert out[:, 0].tolist() == [[1.0, 2.0], [-3.0, -4.0], [-5.0, 0.0], [0.0, 0.0]]
    both = bootstrap_values(next_v, terminal_v, truncated, terminated, blowup)  # the fall ends both
    assert both[:, 0].tolist() == [[1.0, 2.0], [-3.0, -4.0], [0.0, 0.0], [0.0, 0.0]]
    fell[2, 0, 0] = True  # both fell
    assert bootstrap_values(next_v, terminal_v, truncated, terminated, blowup, fell)[2, 0].tolist() == [0.0, 0.0]


def test_normalizer_matches_numpy_over_batches() -> None:
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(1000, 5))
    n = RunningNormalizer(5)
    for chunk in np.array_split(data, 7):
        n.update(torch.from_numpy(chunk))
    assert n.mean.numpy() == pytest.approx(data.mean(0))
    assert n.var.numpy() == pytest.approx(data.var(0))
    y = n(torch.from_numpy(data).float())
    assert y.mean(0).numpy() == pytest.approx(np.zeros(5), abs=1e-4)
    assert float(n(torch.full((1, 5), 1e6)).max()) == 5.0  # clipped
    restored = RunningNormalizer(5)
    restored.load_state_dict(n.state_dict())
    assert torch.equal(restored.mean, n.mean)


def test_replay_fills_then_keeps_a_few() -> None:
    g = torch.Generator().manual_seed(0)
    buf = ReplayBuffer(100, 3, keep_probability=0.1, device="cpu")
    buf.insert(torch.zeros(60, 3), g)
    assert len(buf) == 60
    buf.insert(torch.ones(1000, 3), g)
    assert len(buf) == 100
    ones = int((buf.data[:, 0] == 1).sum())
    assert 40 <= ones <= 100
    zeros_left = int((buf.data[:, 0] == 0).sum())
    assert zeros_left > 0  # only ~10 % of the 960 overflow samples replaced something
    assert buf.sample(7, g).shape == (7, 3)
    other = ReplayBuffer(100, 3, 0.1)
    other.load_state_dict(buf.state_dict())
    assert torch.equal(other.data, buf.data) and len(other) == 100


def test_policy_log_prob_and_bound_loss() -> None:
    torch.manual_seed(0)
    p = GaussianPolicy(6, [8], 3, sigma=0.5, action_scale=torch.tensor([1.0, 2.0, 3.0]))
    mu = torch.zeros(4, 3)
    u = torch.tensor([[0.5, 0.0, -0.5]] * 4)
    expected = sum(-0.5 * (x / 0.5) ** 2 - math.log(0.5) - 0.5 * math.log(2 * math.pi) for x in (0.5, 0.0, -0.5))
    assert p.log_prob(mu, u)[0].item() == pytest.approx(expected)
    assert p.to_action(torch.ones(3)).tolist() == [1.0, 2.0, 3.0]
    assert bound_loss(torch.tensor([[1.5, -3.0, 0.2]]), 1.0).item() == pytest.approx(0.25 + 4.0)
    mean = p.mean(torch.zeros(2, 6), torch.tensor([0, 1]))
    assert not torch.equal(mean[0], mean[1])  # the one-hot id changes the output


def test_config_toml_round_trip_and_errors(tmp_path) -> None:
    c = replace(paper_preset(), reward=replace(paper_preset().reward, control="damage-min"))
    path = tmp_path / "c.toml"
    path.write_text(dumps_toml(c))
    assert load_toml(path) == c
    assert paper_preset().policy.hidden == [1024, 1024, 512] and paper_preset().run.n_envs == 2048
    with pytest.raises(ConfigError, match=r"unknown key run.nenvs \(did you mean run.n_envs\?\)"):
        from_dict({"run": {"nenvs": 3}})
    with pytest.raises(ConfigError, match=r"unknown key ppo.n_envs \(it is run.n_envs\)"):
        from_dict({"ppo": {"n_envs": 3}})
    with pytest.raises(ConfigError, match=r"unknown section \[rewards\] \(did you mean \[reward\]\?\)"):
        from_dict({"rewards": {"control": "damage-min"}})
    with pytest.raises(ConfigError, match=r"unknown key ppo.colour$"):
        from_dict({"ppo": {"colour": 3}})
    with pytest.raises(ConfigError, match="reward.control"):
        from_dict({"reward": {"control": "dance"}})
    with pytest.raises(ConfigError, match="disc.interaction_statistics"):
        from_dict({"disc": {"interaction_statistics": "agents"}})
    with pytest.raises(ConfigError, match="disc.interaction_statistics_from"):
        from_dict({"disc": {"interaction_statistics_from": -1}})
    with pytest.raises(ConfigError, match="damage-max reward only"):
        from_dict({"reward": {"control": "damage-min", "approach_weight": 0.5}})
    with pytest.raises(ConfigError, match="approach_weight must be in"):
        from_dict({"reward": {"control": "damage-max", "approach_weight": 1.5}})
    with pytest.raises(ConfigError, match="only applies with"):  # it would do nothing under the mixture
        from_dict({"disc": {"interaction_statistics_from": 100}})
    assert from_dict({"disc": {"interaction_statistics": "demonstrations",
                               "interaction_statistics_from": 100}}).disc.interaction_statistics_from == 100
    with pytest.raises(ConfigError, match="keep_every must be 0 or a multiple of run.checkpoint_every"):
        from_dict({"run": {"checkpoint_every": 50, "keep_every": 60}})
    assert from_dict({"run": {"checkpoint_every": 50, "keep_every": 150}}).run.keep_every == 150
    with pytest.raises(ConfigError, match="must be int"):
        from_dict({"run": {"n_envs": "many"}})
    with pytest.raises(ConfigError, match=r"reward weights must be finite and >= 0, got reward.w_control = -1.0"):
        from_dict({"reward": {"w_control": -1}})
    with pytest.raises(ConfigError, match=r"reward.w_motion must be a finite number, got nan"):
        from_dict({"reward": {"w_motion": float("nan")}})
    (tmp_path / "nan.toml").write_text("[ppo]\ngamma = nan\n")  # TOML's own nan: it trained on, learning nothing
    with pytest.raises(ConfigError, match=r"nan.toml: ppo.gamma must be a finite number, got nan"):
        load_toml(tmp_path / "nan.toml")
    with pytest.raises(ConfigError, match=r"ppo.max_grad_norm must be a finite number, got inf"):
        from_dict({"ppo": {"max_grad_norm": float("inf")}})
    zero = from_dict({"reward": {"w_interaction": 0}}).reward.w_interaction
    assert zero == 0.0 and isinstance(zero, float)  # TOML integers in float fields are read as floats
    with pytest.raises(ConfigError, match=r"run.start_separation must be two finite distances 0.6 <= LO <= HI"):
        from_dict({"run": {"start_separation": [1.6, 0.9]}})
    for bad in ([1.0], [1.0, float("inf")], [0.5, 1.0], [True, 2.0]):
        with pytest.raises(ConfigError, match="run.start_separation"):
            from_dict({"run": {"start_separation": bad}})
    assert from_dict({"run": {"start_separation": [1, 2]}}).run.start_separation == [1.0, 2.0]
    with pytest.raises(ConfigError, match="run.update_threads must be >= 0"):
        from_dict({"run": {"update_threads": -2}})
    (tmp_path / "bad.toml").write_text("[run\n")
    with pytest.raises(ConfigError, match="bad.toml: invalid TOML"):
        load_toml(tmp_path / "bad.toml")


def test_rl_package_imports_without_mujoco() -> None:
    import subprocess
    import sys

    code = ("import sys, maaip.rl.trainer, maaip.rl.inference, maaip.rl.launch; "
            "sys.exit(1 if 'mujoco' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
