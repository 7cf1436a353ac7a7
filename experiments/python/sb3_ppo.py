"""Stable-Baselines3 PPO on colonav's Rust-stepped VecEnv, the side-by-side
partner of `colonav train` on the same config (experiments/python/README.md).

The config's `[ppo]` values are mapped to SB3's PPO where SB3 has them:
n_steps = ppo.horizon, batch_size = ppo.minibatch_size, n_epochs =
ppo.mini_epochs, learning_rate, gamma, gae_lambda, clip_range = ppo.clip_eps,
clip_range_vf = clip_eps (ppo.clip_value), ent_coef, max_grad_norm,
log_std_init, an MLP of ppo.hidden with ELU; ppo.normalize_input / value →
VecNormalize (observations, and rewards as SB3's nearest analogue of value
normalisation), clip_obs = ppo.obs_clip. What SB3 does not have stays at
its defaults: separate actor and critic MLPs (not D2RL's shared dense
net), a constant learning rate (not the KL-adaptive one), vf_coef 0.5, no
bounds loss.

After training, the deterministic policy (the Gaussian mean) runs the same
episodes as `colonav eval RUN --episodes K --seed S` (episode k starts from
task seed derive_seed(S, "eval", k)) on each --eval-model, and the paper's
metrics of every episode (computed in Rust, the same function as
`colonav eval`) are written as JSON lines.

    python sb3_ppo.py --config config.toml --seed 1 --out runs/sb3-1
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
import tomllib
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

import colonav
import colonav.sb3


class Progress(BaseCallback):
    """One metrics.csv row per PPO update, the window of the last 100
    episodes as `colonav train` writes it."""

    def __init__(self, path: Path, start: float):
        super().__init__()
        self.path, self.start = path, start
        self.file = open(path, "w", newline="")
        self.csv = csv.writer(self.file)
        self.csv.writerow(["update", "env_steps", "episodes", "wall_s", "mean_return", "mean_length", "success_rate", "progress"])
        self.updates = 0
        self.episodes = 0

    def _on_step(self) -> bool:
        self.episodes += sum(1 for i in self.locals["infos"] if "episode" in i)
        return True

    def _on_rollout_end(self) -> None:
        self.updates += 1
        eps = list(self.model.ep_info_buffer)
        mean = lambda k: float(np.mean([e[k] for e in eps])) if eps else 0.0  # noqa: E731
        self.csv.writerow(
            [self.updates, self.num_timesteps, self.episodes, f"{time.time() - self.start:.2f}", f"{mean('r'):.4f}", f"{mean('l'):.1f}", f"{mean('success'):.4f}", f"{mean('progress'):.4f}"]
        )
        self.file.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--total-steps", type=int, help="default: the config's train.total_steps")
    ap.add_argument("--threads", type=int, default=2, help="colonav worker threads (and torch threads)")
    ap.add_argument("--eval-models", default="c0,c1")
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=1000)
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(a.threads)

    venv = colonav.sb3.VecEnv(config=a.config, overrides={"seed": a.seed}, threads=a.threads)
    cfg = tomllib.loads(venv.config_toml)
    p, n = cfg["ppo"], venv.num_envs
    total = a.total_steps or cfg["train"]["total_steps"]
    env = VecNormalize(venv, norm_obs=p["normalize_input"], norm_reward=p["normalize_value"], clip_obs=p["obs_clip"], gamma=p["gamma"])
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=p["horizon"],
        batch_size=p["minibatch_size"],
        n_epochs=p["mini_epochs"],
        learning_rate=p["learning_rate"],
        gamma=p["gamma"],
        gae_lambda=p["gae_lambda"],
        clip_range=p["clip_eps"],
        clip_range_vf=p["clip_eps"] if p["clip_value"] else None,
        ent_coef=p["entropy_coef"],
        max_grad_norm=p["max_grad_norm"],
        normalize_advantage=p["normalize_advantage"],
        policy_kwargs=dict(net_arch=list(p["hidden"]), activation_fn=torch.nn.ELU, log_std_init=p["init_log_std"]),
        seed=a.seed,
        device="cpu",
        verbose=0,
    )
    start = time.time()
    cb = Progress(a.out / "metrics.csv", start)
    model.learn(total_timesteps=total, callback=cb)
    wall = time.time() - start
    model.save(a.out / "model.zip")
    env.save(str(a.out / "vecnormalize.pkl"))
    eps = list(model.ep_info_buffer)
    summary = {
        "method": "sb3_ppo",
        "seed": a.seed,
        "env_steps": int(model.num_timesteps),
        "updates": cb.updates,
        "wall_s": round(wall, 2),
        "steps_per_s": round(model.num_timesteps / wall, 1),
        "window_episodes": len(eps),
        "window_success": float(np.mean([e["success"] for e in eps])) if eps else 0.0,
        "window_progress": float(np.mean([e["progress"] for e in eps])) if eps else 0.0,
        "num_envs": n,
        "threads": a.threads,
        "sb3": __import__("stable_baselines3").__version__,
        "torch": torch.__version__,
    }
    (a.out / "train.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary))

    env.training = False
    for m in a.eval_models.split(","):
        single = colonav.make(m, config=a.config, overrides={"seed": a.seed})
        with open(a.out / f"eval_{m}.jsonl", "w") as f:
            for k in range(a.eval_episodes):
                obs, _ = single.reset(options={"task_seed": colonav.derive_seed(a.eval_seed, "eval", k)})
                while True:
                    act, _ = model.predict(env.normalize_obs(obs[None]), deterministic=True)
                    obs, _, term, trunc, info = single.step(act[0])
                    if term or trunc:
                        f.write(json.dumps(info["episode"]) + "\n")
                        break


if __name__ == "__main__":
    os.environ.setdefault("RAYON_NUM_THREADS", "2")
    main()
