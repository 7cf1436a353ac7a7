"""Raw env throughput: `make_vec(...).step` from Python against the same
stepping in a Rust loop (`colonav._colonav.bench_rust_loop`: the env's own
`Core::step` on Rust buffers, no Python), back to back, alternating, on the
same worker threads and the same pre-drawn actions.

Python overhead = 1 − (Python env steps/s) / (Rust env steps/s). Both sides
check the actions and write every output (observations, rewards, flags,
infos, episode metrics); the Python side also returns gymnasium's copies
and info dicts (or SB3's infos for `colonav.sb3.VecEnv`).

    python bench_step.py --config config.toml --envs 1,4,16 --steps 400 --reps 5 --out bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

import colonav
from colonav import _colonav


def draw_actions(steps: int, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1.0, 1.0, size=(steps, n, 3)).astype(np.float32)
    a[..., 2] = rng.uniform(-0.2, 1.0, size=(steps, n))
    return a


def time_python(env, acts: np.ndarray, sb3: bool) -> float:
    if sb3:
        env.seed(0)
        env.reset()
    else:
        env.reset(seed=0)
    t0 = time.perf_counter()
    for a in acts:
        env.step(a)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--envs", default="1,4,16")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sb3", action="store_true", help="also time colonav.sb3.VecEnv")
    ap.add_argument("--out")
    a = ap.parse_args()
    rows = []
    for n in [int(x) for x in a.envs.split(",")]:
        threads = min(a.threads, n)
        acts = draw_actions(a.steps, n, n)
        py_env = colonav.make_vec(config=a.config, num_envs=n, threads=threads)
        sb3_env = None
        if a.sb3:
            from colonav import sb3

            sb3_env = sb3.VecEnv(config=a.config, num_envs=n, threads=threads)
        toml = py_env.config_toml
        # Warm-up (page faults, thread start) on both sides.
        time_python(py_env, acts[:20], False)
        _colonav.bench_rust_loop(toml, acts[:20], threads)
        t_py, t_rs, t_sb3 = [], [], []
        for _ in range(a.reps):
            t_rs.append(_colonav.bench_rust_loop(toml, acts, threads))
            t_py.append(time_python(py_env, acts, False))
            if sb3_env is not None:
                t_sb3.append(time_python(sb3_env, acts, True))
        steps = a.steps * n
        med = statistics.median
        row = {
            "envs": n,
            "threads": threads,
            "steps_per_rep": steps,
            "rust_steps_per_s": round(steps / med(t_rs), 1),
            "python_steps_per_s": round(steps / med(t_py), 1),
            "python_overhead": round(1 - med(t_rs) / med(t_py), 4),
            "rust_s": [round(x, 4) for x in t_rs],
            "python_s": [round(x, 4) for x in t_py],
        }
        if t_sb3:
            row["sb3_steps_per_s"] = round(steps / med(t_sb3), 1)
            row["sb3_overhead"] = round(1 - med(t_rs) / med(t_sb3), 4)
            row["sb3_s"] = [round(x, 4) for x in t_sb3]
        rows.append(row)
        print(json.dumps(row), flush=True)
    out = {"load_average": os.getloadavg(), "config": a.config, "steps": a.steps, "reps": a.reps, "rows": rows}
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
