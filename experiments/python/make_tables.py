"""Markdown tables of experiments/python/results: per method mean ± std over
seeds of wall-clock, training-window success / progress and the paper's
metrics of the evaluation episodes; then the step-throughput table.

    python make_tables.py results > results.md
"""

from __future__ import annotations

import csv
import json
import re
import statistics
import sys
from pathlib import Path

METHODS = [("colonav", "`colonav train` (actor runtime, D2RL PPO in burn)"), ("sb3", "SB3 PPO on `colonav.sb3.VecEnv`")]


def mean_std(xs: list[float], fmt: str = "{:.2f}") -> str:
    xs = [x for x in xs if x == x]  # drop NaN (undefined metrics)
    if not xs:
        return "—"
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{fmt.format(statistics.mean(xs))} ± {fmt.format(sd)}"


def last_row(path: Path) -> dict:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return rows[-1]


def eval_means(path: Path) -> dict:
    eps = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    num = lambda v: float("nan") if v is None else float(v)  # noqa: E731
    keys = ["success", "progress", "d_geo", "s_nav", "jerk_mm_s3", "collision_steps"]
    return {k: statistics.mean(num(e[k]) for e in eps) for k in keys}


def main(results: Path) -> None:
    commit = (results / "commit.txt").read_text().strip()
    seeds = sorted({p.name.split("-")[1] for p in results.glob("colonav-*")}, key=int)
    print(f"Commit `{commit}`, config `experiments/python/config.toml`, seeds {', '.join(seeds)}; ")
    print("evaluation: 20 deterministic episodes per seed on the starts of `colonav eval --seed 1000`.\n")
    print("| method | wall-clock s (process) | env steps/s (training) | train success (last 100 ep.) | train progress | C0 success | C0 progress | C0 D_geo | C0 S_nav | C0 J | C1 success | C1 progress | C1 D_geo | C1 S_nav | C1 J |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key, label in METHODS:
        cols: dict[str, list[float]] = {}
        add = lambda k, v: cols.setdefault(k, []).append(float(v))  # noqa: E731
        for s in seeds:
            d = results / f"{key}-{s}"
            add("wall", json.loads((d / "wall.json").read_text())["process_wall_s"])
            row = last_row(d / "metrics.csv")
            add("success", row["success_rate"])
            add("progress", row["progress"])
            if key == "sb3":
                t = json.loads((d / "train.json").read_text())
                add("sps", t["steps_per_s"])
            else:
                # `colonav train` prints "… M env steps in X s (Y steps/s); …".
                m = re.search(r"env steps in [\d.]+ s \(([\d.]+) steps/s\)", (d / "train.log").read_text())
                add("sps", m.group(1) if m else "nan")
            for m in ("c0", "c1"):
                e = eval_means(d / f"eval_{m}.jsonl")
                for k, v in e.items():
                    add(f"{m}_{k}", v)
        cells = [mean_std(cols["wall"], "{:.0f}"), mean_std(cols["sps"], "{:.0f}"), mean_std(cols["success"]), mean_std(cols["progress"])]
        for m in ("c0", "c1"):
            cells += [mean_std(cols[f"{m}_success"]), mean_std(cols[f"{m}_progress"]), mean_std(cols[f"{m}_d_geo"], "{:.3f}"), mean_std(cols[f"{m}_s_nav"]), mean_std(cols[f"{m}_jerk_mm_s3"], "{:.0f}")]
        print(f"| {label} | " + " | ".join(cells) + " |")
    bench = results / "bench.json"
    if bench.exists():
        b = json.loads(bench.read_text())
        la = ", ".join(f"{x:.2f}" for x in b["load_average"])
        print(f"\nStep throughput (`bench_step.py`, {b['steps']} steps × {b['reps']} alternating repetitions, medians; load average {la}):\n")
        print("| envs | threads | Rust loop env steps/s | `make_vec(...).step` env steps/s | Python overhead | `colonav.sb3.VecEnv.step` env steps/s | SB3 adapter overhead |")
        print("|---|---|---|---|---|---|---|")
        for r in b["rows"]:
            sb3 = (f"{r['sb3_steps_per_s']:.0f}", f"{100 * r['sb3_overhead']:.1f} %") if "sb3_steps_per_s" in r else ("—", "—")
            print(f"| {r['envs']} | {r['threads']} | {r['rust_steps_per_s']:.0f} | {r['python_steps_per_s']:.0f} | {100 * r['python_overhead']:.1f} % | {sb3[0]} | {sb3[1]} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
