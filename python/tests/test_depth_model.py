"""Perception by a DepthColNet weights file (`nav.depth_source = "model"`):
the committed tiny Depth Anything fixture (experiments/depth/parity)."""

from __future__ import annotations

import numpy as np
from gymnasium.utils.env_checker import check_env

import colonav
from conftest import REPO

WEIGHTS = REPO / "experiments/depth/parity/fixture/model.safetensors"


def net(small):
    return {**small, "nav": {"depth_source": "model", "depth_weights": str(WEIGHTS)}}


def test_learned_depth_drives_the_target_and_is_deterministic(small):
    env = colonav.make("c0", config=net(small))
    assert env._batch.depth_source == "model"
    check_env(env)
    gt = colonav.make("c0", config=small)
    a = np.float32([0.2, -0.3, 0.8])
    o_net, _ = env.reset(seed=2)
    o_gt, _ = gt.reset(seed=2)
    differ = not np.array_equal(o_net, o_gt)
    for _ in range(10):
        o_net, r_net, *_ = env.step(a)
        o_gt, r_gt, *_ = gt.step(a)
        differ |= not np.array_equal(o_net, o_gt)
    assert differ, "an untrained network's targets must differ from the ground truth's"
    again = colonav.make("c0", config=net(small))
    o2, _ = again.reset(seed=2)
    for _ in range(10):
        o2, r2, *_ = again.step(a)
    assert np.array_equal(o2, o_net) and r2 == r_net


def test_learned_depth_vector_env_crosses_episode_ends(small):
    envs = colonav.make_vec("c0", num_envs=3, config=net(small))
    envs.reset(seed=0)
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(50):
        obs, _, term, trunc, infos = envs.step(rng.uniform(-1, 1, (3, 3)).astype(np.float32))
        assert obs in envs.observation_space
        ends += int((term | trunc).sum())
    assert ends >= 3
