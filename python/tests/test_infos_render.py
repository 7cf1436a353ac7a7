"""Infos, terminal observations and frames carry what the domain computed."""

from __future__ import annotations

import numpy as np

import colonav
from colonav import EPISODE

TERMS = ("r_dis", "r_dir", "r_succ", "r_step", "r_penalty", "r_rate")


def run_until_end(env, seed, max_steps=400):
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(max_steps):
        out = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        if out[2] or out[3]:
            return out
    raise AssertionError("no episode end")


def test_single_env_infos_and_episode_metrics(small):
    env = colonav.make("c0", config=small)
    obs, reward, term, trunc, info = run_until_end(env, 3)
    assert abs(sum(info[k] for k in TERMS) - reward) < 1e-4
    assert 0.0 <= info["progress"] <= 1.0
    assert abs(info["s_mm"] - info["progress"] * env.colon_length_mm) < 1e-3
    assert info["termination"] in ("horizon", "too_many_collisions", "reached_end")
    assert trunc == (info["termination"] == "horizon") and term == (info["termination"] != "horizon")
    ep = info["episode"]
    assert set(EPISODE) <= set(ep) and ep["l"] == ep["length"] >= 1
    assert ep["success"] == (info["termination"] == "reached_end") == info["is_success"]
    assert 0.0 <= ep["d_geo"] and ep["collision_steps"] <= ep["length"]
    if info["termination"] == "too_many_collisions":
        assert ep["collision_steps"] == small["reward"]["max_collisions"]
    else:
        assert ep["length"] == small["reward"]["horizon_steps"]


def test_terminal_frames_are_the_state_reached_not_the_next_start(small):
    env = colonav.make("c0", config=small, obs=["vector", "rgb", "depth"], render_mode="rgb_array")
    obs, *_ = run_until_end(env, 5)
    last = env.render()
    assert np.array_equal(last, obs["rgb"])
    start, _ = env.reset()
    assert not np.array_equal(start["rgb"], obs["rgb"])
    assert np.array_equal(env.render(), start["rgb"])
    assert start["depth"].shape == (32, 32, 1) and np.all(start["depth"] > 0)


def test_vector_infos_follow_gymnasium_same_step_conventions(small):
    n = 4
    envs = colonav.make_vec("c0", num_envs=n, config=small, obs=["vector", "rgb"], render_mode="rgb_array")
    envs.reset(seed=8)
    rng = np.random.default_rng(0)
    seen_end = False
    for _ in range(120):
        obs, rew, term, trunc, infos = envs.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
        total = sum(infos[k] for k in TERMS)
        np.testing.assert_allclose(total, rew, atol=1e-4)
        assert all(infos["_" + k].all() for k in TERMS)
        assert np.array_equal(envs.render(), obs["rgb"])
        done = term | trunc
        if done.any():
            seen_end = True
            assert np.array_equal(infos["_final_obs"], done) and np.array_equal(infos["_episode"], done)
            for i in range(n):
                if done[i]:
                    f = infos["final_obs"][i]
                    assert set(f) == {"vector", "rgb"} and not np.array_equal(f["rgb"], obs["rgb"][i])
                    assert infos["episode"]["l"][i] >= 1
                else:
                    assert infos["final_obs"][i] is None
            assert infos["final_info"]["episode"] is infos["episode"]
    assert seen_end


def test_copy_false_returns_the_envs_own_arrays(small):
    envs = colonav.make_vec("c0", num_envs=2, config=small, copy=False)
    o1, _ = envs.reset(seed=1)
    o2, *_ = envs.step(np.zeros((2, 3), np.float32))
    assert o1 is o2  # the env's buffer, overwritten in place
    copied = colonav.make_vec("c0", num_envs=2, config=small)
    c1, _ = copied.reset(seed=1)
    c2, *_ = copied.step(np.zeros((2, 3), np.float32))
    assert not np.shares_memory(c1, c2)
