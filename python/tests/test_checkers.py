"""gymnasium's and Stable-Baselines3's own env checkers on the registered
built-in colons, an imported mesh and every observation kind."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import colonav
from conftest import REPO


@pytest.mark.parametrize("env_id", ["colonav/C0-v0", "colonav/C1-v0", "colonav/C2-v0"])
def test_builtin_colons_pass_both_checkers(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    gym_check_env(env.unwrapped)  # also re-makes the env in every declared render mode
    sb3_check_env(env.unwrapped, warn=True, skip_render_check=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    env.close()


def test_an_imported_mesh_passes_both_checkers():
    env = gym.make("colonav/Colon-v0", config=REPO / "configs/colon_mesh.toml")
    assert env.unwrapped._batch.colon_name == "c1_mesh"
    gym_check_env(env.unwrapped)
    sb3_check_env(env.unwrapped)
    # A mesh file as the model argument (mm, defaults of [colon.mesh]).
    direct = colonav.make(str(REPO / "configs/meshes/c1.ply"), overrides={"camera": {"width": 32, "height": 32}})
    assert direct._batch.colon_name == "c1"
    gym_check_env(direct)


@pytest.mark.parametrize("obs", ["rgb", "depth", ["vector", "rgb", "depth"]])
def test_image_and_dict_observations_pass_both_checkers(obs):
    env = gym.make("colonav/C0-v0", obs=obs, render_mode="depth_array")
    gym_check_env(env.unwrapped)
    with warnings.catch_warnings():
        # SB3 only recommends ≥ 36×36 uint8 images for its CnnPolicy; depth is float mm.
        warnings.simplefilter("ignore")
        sb3_check_env(env.unwrapped)
    o, _ = env.reset(seed=3)
    assert o in env.observation_space
    d = env.render()
    assert d.shape == (64, 64) and d.dtype == np.float32 and d.min() > 0


def test_spaces_follow_the_config():
    env = colonav.make("c0", overrides={"nav": {"literal_paper_delta": False}, "camera": {"width": 40, "height": 24}}, obs=["vector", "rgb"])
    assert env.observation_space["vector"] == gym.spaces.Box(-1, 1, (4,), np.float32)
    assert env.observation_space["rgb"].shape == (24, 40, 3)
    literal = colonav.make("c0")
    np.testing.assert_array_equal(literal.observation_space.low, [-1, -1, -2, -2])
    np.testing.assert_array_equal(literal.observation_space.high, [1, 1, 0, 0])
    assert literal.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)


def test_make_vec_through_gymnasium_uses_the_rust_vector_env():
    envs = gym.make_vec("colonav/C0-v0", num_envs=3, overrides={"camera": {"width": 32, "height": 32}})
    assert isinstance(envs.unwrapped, colonav.ColonavVectorEnv)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (3, 4) and obs in envs.observation_space
    obs, r, term, trunc, info = envs.step(envs.action_space.sample())
    assert r.shape == (3,) and term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert set(colonav.STEP_F32) - {"target_x", "target_y"} <= set(info)
