"""Recording bouts for reports and videos: arrays line up step by step with the environment."""

from __future__ import annotations

import numpy as np
import pytest

from maaip.eval.rollout import collect_rollout
from maaip.sim.env import EnvConfig


def test_rollout_arrays_line_up_and_render() -> None:
    config = EnvConfig(max_steps=15)  # one time-limit reset inside the recording
    record = collect_rollout(lambda obs: np.zeros(obs.shape[:2] + (28,)), n_envs=2, steps=20, seed=1, config=config)
    assert record.qpos.shape == (20, 2, 2, 35) and record.obs.shape == (20, 2, 2, 274)
    np.testing.assert_allclose(record.root_pos, record.qpos[..., :3], atol=1e-9)  # pelvis = free joint
    cont = ~record.done[:-1]
    np.testing.assert_array_equal(record.obs[1:][cont], record.next_obs[:-1][cont])
    assert record.done.any() and not record.done[:-1].all()
    np.testing.assert_allclose(record.received.sum(axis=2), record.dealt.sum(axis=2), atol=1e-6)
    rollout = record.imitation_rollout()
    assert rollout.rate == 30.0 and rollout.blowup is record.blowup

    from maaip.eval.render import iter_frames

    frames = list(iter_frames(record.qpos[:2, 0], width=64, height=48, damage=record.received[:2, 0]))
    assert len(frames) == 2 and frames[0].std() > 5


def test_policy_with_wrong_action_shape_is_refused() -> None:
    with pytest.raises(ValueError, match="actions of shape"):
        collect_rollout(lambda obs: np.zeros((1, 28)), n_envs=1, steps=1)
