"""The Python envs step the domain's NavTask exactly: for the same seed and
actions their trajectories equal `NavTask::step`'s in a plain Rust loop
(`colonav._colonav.reference_rollout`) bit for bit, across episode ends."""

from __future__ import annotations

import numpy as np
import pytest

import colonav
from colonav import _colonav

T = 240


def actions(seed: int, t: int, n: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    shape = (t, 3) if n is None else (t, n, 3)
    a = rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)
    a[..., 2] = rng.uniform(-0.2, 1.0, size=shape[:-1])  # mostly forward
    return a


def bits(x) -> np.ndarray:
    x = np.asarray(x)
    return x.view(np.uint32 if x.dtype == np.float32 else np.uint64)


def reference(env, task_seed: int, acts: np.ndarray) -> dict:
    return _colonav.reference_rollout(env.config_toml, task_seed, acts)


def test_single_env_equals_navtask_bitwise(small):
    env = colonav.make("c0", config=small)
    acts = actions(1, T)
    ref = reference(env, colonav.derive_seed(7, "env", 0), acts)
    assert ref["episode_length"].size >= 3, "the test must cross episode ends"
    obs, _ = env.reset(seed=7)
    assert np.array_equal(bits(obs), bits(ref["obs0"]))
    ends = 0
    for t in range(T):
        obs, r, term, trunc, info = env.step(acts[t])
        assert np.array_equal(bits(obs), bits(ref["final_obs"][t])), t
        assert np.float64(r).view(np.uint64) == bits(ref["reward"][t]), t
        assert (term, trunc) == (bool(ref["terminated"][t]), bool(ref["truncated"][t])), t
        terms = [info[k] for k in ("r_dis", "r_dir", "r_succ", "r_step", "r_penalty", "r_rate")]
        assert np.array_equal(bits(np.float32(terms)), bits(ref["terms"][t, :6])), t
        assert info["tip_contact"] == bool(ref["tip_contact"][t]) and info["body_contacts"] == ref["body_contacts"][t]
        if term or trunc:
            assert info["episode"]["r"] == ref["episode_return"][ends]
            assert info["episode"]["l"] == ref["episode_length"][ends]
            ends += 1
            obs, _ = env.reset()  # the next start of the stream, as the domain's own reset
            assert np.array_equal(bits(obs), bits(ref["obs"][t])), t
    assert ends == ref["episode_length"].size


@pytest.mark.parametrize("threads", [1, 2])
def test_vector_env_equals_navtask_per_env_bitwise(small, threads):
    n = 3
    envs = colonav.make_vec("c0", num_envs=n, config=small, threads=threads)
    acts = actions(2, T, n)
    refs = [reference(envs, colonav.derive_seed(11, "env", i), acts[:, i]) for i in range(n)]
    obs, _ = envs.reset(seed=11)
    for i in range(n):
        assert np.array_equal(bits(obs[i]), bits(refs[i]["obs0"]))
    ends = 0
    for t in range(T):
        obs, r, term, trunc, info = envs.step(acts[t])
        for i, ref in enumerate(refs):
            assert np.array_equal(bits(obs[i]), bits(ref["obs"][t])), (t, i)
            assert bits(r[i]) == bits(ref["reward"][t]), (t, i)
            assert (term[i], trunc[i]) == (ref["terminated"][t], ref["truncated"][t]), (t, i)
            if term[i] or trunc[i]:
                ends += 1
                assert info["_final_obs"][i] and info["_episode"][i]
                assert np.array_equal(bits(info["final_obs"][i]), bits(ref["final_obs"][t])), (t, i)
            else:
                assert np.array_equal(bits(obs[i]), bits(ref["final_obs"][t])), (t, i)
    assert ends >= 6


def test_list_seeds_give_each_env_the_stream_of_a_single_env(small):
    envs = colonav.make_vec("c1", num_envs=2, config=small)
    singles = [colonav.make("c1", config=small) for _ in range(2)]
    acts = actions(3, 60, 2)
    obs, _ = envs.reset(seed=[5, 9])
    for i, (env, s) in enumerate(zip(singles, [5, 9])):
        o, _ = env.reset(seed=s)
        assert np.array_equal(bits(o), bits(obs[i]))
    for t in range(60):
        obs, r, term, trunc, _ = envs.step(acts[t])
        for i, env in enumerate(singles):
            o, ri, te, tr, _ = env.step(acts[t, i])
            if te or tr:
                o, _ = env.reset()
            assert np.array_equal(bits(o), bits(obs[i])) and ri == r[i], (t, i)


def test_sb3_adapter_steps_like_the_vector_env(small):
    from colonav.sb3 import VecEnv

    n = 3
    a = VecEnv("c0", num_envs=n, config=small, threads=2)
    b = colonav.make_vec("c0", num_envs=n, config=small, threads=1)
    a.seed(21)
    obs_a = a.reset()
    obs_b, _ = b.reset(seed=21)
    assert np.array_equal(bits(obs_a), bits(obs_b))
    acts = actions(4, 120, n)
    ends = 0
    for t in range(120):
        obs_a, r_a, done, infos = a.step(acts[t])
        obs_b, r_b, term, trunc, info_b = b.step(acts[t])
        assert np.array_equal(bits(obs_a), bits(obs_b)) and np.array_equal(r_a, r_b.astype(np.float32))
        assert np.array_equal(done, term | trunc)
        for i in np.flatnonzero(done):
            ends += 1
            assert np.array_equal(bits(infos[i]["terminal_observation"]), bits(info_b["final_obs"][i]))
            assert infos[i]["TimeLimit.truncated"] == bool(trunc[i] and not term[i])
            assert infos[i]["episode"]["l"] == info_b["episode"]["l"][i]
    assert ends >= 3


def test_task_seed_option_starts_episode_k_of_colonav_eval(small):
    """`colonav eval --seed s` starts episode k from task seed derive_seed(s, "eval", k)."""
    env = colonav.make("c2", config=small)
    acts = actions(6, 30)
    for k in range(2):
        seed = colonav.derive_seed(1000, "eval", k)
        ref = reference(env, seed, acts)
        obs, _ = env.reset(options={"task_seed": seed})
        assert np.array_equal(bits(obs), bits(ref["obs0"]))
        for t in range(30):
            obs, r, term, trunc, _ = env.step(acts[t])
            assert np.array_equal(bits(obs), bits(ref["final_obs"][t])) and r == ref["reward"][t]
            if term or trunc:
                break
