#!/usr/bin/env bash
# The README's install command, checked end to end: `pip install "./python[sb3]"`
# into a fresh venv (a temporary directory, or $1), then a smoke test of what
# it installed — gymnasium's registered id, one step, SB3's PPO on
# colonav.sb3.VecEnv for one short rollout — run from outside the
# repository, so the installed package (not ./python) is imported.
# Prints the install's wall time and the load average beside it.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${1:-$(mktemp -d)/venv}"
python3 -m venv "$venv"
echo "commit $(git rev-parse --short=12 HEAD 2>/dev/null || echo '?') load $(cut -d' ' -f1-3 /proc/loadavg) venv $venv"
start=$(date +%s)
"$venv/bin/pip" install --quiet "./python[sb3]"
echo "pip install: $(( $(date +%s) - start )) s, load $(cut -d' ' -f1-3 /proc/loadavg)"
cd /
"$venv/bin/python" - <<'PY'
import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

import colonav
import colonav.sb3

assert "site-packages" in colonav.__file__, colonav.__file__
env = gym.make("colonav/C1-v0")
obs, _ = env.reset(seed=3)
assert env.observation_space.contains(obs), obs
obs, reward, terminated, truncated, info = env.step(np.zeros(3, np.float32))
assert {"r_dir", "r_dis", "r_penalty", "progress"} <= set(info), sorted(info)
vec = VecNormalize(colonav.sb3.VecEnv("c0", num_envs=4))
PPO("MlpPolicy", vec, n_steps=32, batch_size=128, n_epochs=1, seed=1, device="cpu").learn(total_timesteps=256)
print(f"ok: colonav {colonav.__file__}, one C1 step (reward {reward:.3f}), SB3 PPO on 4 envs")
PY
