"""Table IV of the paper from experiments/depth_paper/results: mean +- std over
the training seeds of Abs.Rel, delta1 and the navigation-target error (fraction
of the half-diagonal) per held-out set, and the trainable share per row.

  python3 experiments/depth_paper/make_table.py RESULTS_DIR
"""
import json
import pathlib
import re
import statistics
import sys

res = pathlib.Path(sys.argv[1])
ROWS = [("base_zero_shot", "base (zero-shot)"), ("full", "full fine-tune"), ("decoder_only", "decoder only"),
        ("adapter_only", "adapter only"), ("cdeb_only", "CDEB only"), ("depthcolnet", "DepthColNet (adapter + CDEB)"),
        ("ours_extensions_decoder", "ours: DepthColNet + decoder")]
SETS = ["c0_val", "c0_val_wide", "c1_val", "c1_val_wide", "c2_val", "foreign_val"]


def load(f):
    d = json.loads(f.read_text())
    return d, {pathlib.Path(r["set"]).name: r for r in d["results"]}


def ms(v):
    if not v:
        return "-"
    if len(v) == 1:
        return f"{v[0]:.4f}"
    return f"{statistics.mean(v):.4f} ± {statistics.stdev(v):.4f}"


commits = set()
for size in ["full", "small"]:
    print(f"\n### C0 adaptation set: {size} ({'1,000' if size == 'full' else '200'} views)\n")
    print("| row | trainable | seeds | " + " | ".join(f"{s} Abs.Rel / δ1 / target err" for s in SETS) + " |")
    print("|---|---|---|" + "---|" * len(SETS))
    gates = []
    for key, label in ROWS:
        files = [res / "base_zero_shot.json"] if key == "base_zero_shot" else sorted(res.glob(f"{key}_{size}_s*.json"))
        files = [f for f in files if f.exists()]
        if not files:
            continue
        per = {s: ([], [], []) for s in SETS}
        gate = {s: [] for s in SETS}
        share = "0 %"
        for f in files:
            d, r = load(f)
            commits.add(d.get("commit", "?"))
            for s in SETS:
                if s in r:
                    per[s][0].append(r[s]["metrics"]["abs_rel"])
                    per[s][1].append(r[s]["metrics"]["delta1"])
                    per[s][2].append(r[s]["target"]["mean_error"])
                    gate[s].append(r[s]["target"]["gate_agreement"])
            t = f.with_suffix(".train.txt")
            if t.exists():
                m = re.search(r"(\d+) of (\d+) parameters trainable \(([\d.]+) %\)", t.read_text())
                if m:
                    share = f"{int(m.group(1)):,} ({m.group(3)} %)"
        cells = [f"{ms(a)} / {ms(b)} / {ms(c)}" for a, b, c in (per[s] for s in SETS)]
        print(f"| {label} | {share} | {len(files)} | " + " | ".join(cells) + " |")
        gates.append(f"| {label} | {len(files)} | " + " | ".join(f"{min(gate[s]):.3f}" if gate[s] else "-" for s in SETS) + " |")
    print(f"\nGate agreement with the true depth's target (lowest over the seeds), {size} set:\n")
    print("| row | seeds | " + " | ".join(SETS) + " |")
    print("|---|---|" + "---|" * len(SETS))
    print("\n".join(gates))
print(f"\ncommits of the result files: {', '.join(sorted(commits))}")
