"""Writes experiments/depth/results/tables.md from the JSON files run_all.sh writes.

    python3 experiments/depth/make_tables.py [COMMIT]
"""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
RES = os.path.join(HERE, "results")
ROWS = [
    ("base_zero_shot", "Base (foundation, zero-shot)", "configs/depth_foundation.toml", "full (on the source set)"),
    ("c0_full", "Full fine-tune on C0", "configs/depth_c0_full.toml", "full"),
    ("c0_head_only", "Decoder only on C0", "configs/depth_c0_head_only.toml", "head_only"),
    ("c0_adapter_only", "w/ Adapter only", "configs/depth_c0_adapter_only.toml", "extensions_decoder"),
    ("c0_cdeb_only", "w/ CDEB only", "configs/depth_c0_cdeb_only.toml", "extensions_decoder"),
    ("c0_depthcolnet", "DepthColNet (Adapter + CDEB)", "configs/depth_c0_depthcolnet.toml", "extensions_decoder"),
    ("base_zero_shot_slim", "Base, slim DPT (speed candidate)", "configs/depth_foundation_slim.toml", "full (on the source set)"),
]


def load(name):
    p = os.path.join(RES, name + ".json")
    if not os.path.exists(p):
        return None
    with open(p) as f:
        return {os.path.basename(r["set"].rstrip("/")): r["metrics"] for r in json.load(f)["results"]}


def main():
    commit = sys.argv[1] if len(sys.argv) > 1 else "(uncommitted)"
    params = {}
    pp = os.path.join(RES, "params.json")
    if os.path.exists(pp):
        with open(pp) as f:
            params = json.load(f)
    out = ["# DepthColNet on synthetic colons: measured tables", "",
           f"Produced by `experiments/depth/run_all.sh` (training seed 0; data seeds in README.md) at commit `{commit}` "
           "(the JSON files beside this one record the binary's commit); "
           "64×64 views, per-image median scaling, RMSE in mm.", ""]
    for sets, title in [(["c1_test", "c2_test"], "Table A (paper's depth table): Abs.Rel / δ1 on C1 and C2"),
                        (["c0_val", "c1_test", "c2_test"], "Table B (paper's ablation): all metrics")]:
        out.append(f"## {title}")
        out.append("")
        if title.startswith("Table A"):
            out.append("| method | config | trainable params | " + " | ".join(f"{s} Abs.Rel | {s} δ1" for s in sets) + " |")
            out.append("|---|---|---|" + "---|---|" * len(sets))
            for key, label, cfg, _ in ROWS:
                r = load(key)
                if r is None:
                    continue
                cells = []
                for s in sets:
                    m = r.get(s)
                    cells += [f"{m['abs_rel']:.4f}", f"{m['delta1']:.4f}"] if m else ["–", "–"]
                out.append(f"| {label} | `{cfg}` | {params.get(key, '–')} | " + " | ".join(cells) + " |")
        else:
            out.append("| method | set | Abs.Rel | Sq.Rel | RMSE | RMSE log | δ1 | δ2 | δ3 |")
            out.append("|---|---|---|---|---|---|---|---|---|")
            for key, label, cfg, _ in ROWS:
                r = load(key)
                if r is None:
                    continue
                for s in sets:
                    m = r.get(s)
                    if m:
                        out.append(f"| {label} | {s} | {m['abs_rel']:.4f} | {m['sq_rel']:.4f} | {m['rmse']:.3f} | "
                                   f"{m['rmse_log']:.4f} | {m['delta1']:.4f} | {m['delta2']:.4f} | {m['delta3']:.4f} |")
        out.append("")
    with open(os.path.join(RES, "tables.md"), "w") as f:
        f.write("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
