"""SB3's PPO trains on colonav.sb3.VecEnv directly (a short run)."""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy

import colonav.sb3


def test_ppo_learns_on_the_adapter_and_logs_episodes(small):
    torch.set_num_threads(1)
    env = colonav.sb3.VecEnv("c0", num_envs=4, config=small, threads=2)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=1, device="cpu", verbose=0)
    model.learn(total_timesteps=4 * 64 * 2)
    assert model.num_timesteps == 512
    assert len(model.ep_info_buffer) >= 4 and all("r" in e and "l" in e for e in model.ep_info_buffer)
    mean, std = evaluate_policy(model, env, n_eval_episodes=4, warn=False)
    assert np.isfinite(mean) and np.isfinite(std)
