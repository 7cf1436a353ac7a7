"""Tables of the nav_cheap results: speed (bench-depth --json) and accuracy (depth-eval --json).
   python3 experiments/perf/nav_cheap/summarize.py RESULTS_DIR [BENCH_JSON] > RESULTS_DIR/table.md
RESULTS_DIR holds BENCH_JSON (default bench.json) and accuracy/<name>_<precision>_head<H>.json."""
import json, pathlib, sys

out = pathlib.Path(sys.argv[1])
bench_file = sys.argv[2] if len(sys.argv) > 2 else "bench.json"
bench = json.loads((out / bench_file).read_text())
NAMES = {  # bench model → accuracy name
    "models/depth_c0_depthcolnet_nav.safetensors": "nav",
    "models/depth_c0_depthcolnet_fast.safetensors": "fast",
}
def short(m):
    if m in NAMES: return NAMES[m]
    p = pathlib.Path(m)
    return p.parent.name.removeprefix("nav_cheap_") if p.name == "last.safetensors" else p.stem
speed = {}
for r in bench["rows"]:
    speed[(short(r["model"]), r["implementation"], r["head_size"])] = (r["frames_per_s"], min(r["rounds"]), max(r["rounds"]), r["multiply_adds"])
acc = {}
for f in sorted((out / "accuracy").glob("*.json")):
    d = json.loads(f.read_text())
    name, prec, head = f.stem.rsplit("_", 2)
    for r in d["results"]:
        acc[(name, prec, int(head.removeprefix("head")), pathlib.Path(r["set"]).name)] = (r["metrics"], r["target"])
models = list(dict.fromkeys(k[0] for k in speed))
heads = sorted({k[2] for k in speed}, reverse=True)
print(f"Speed: `{bench_file.removesuffix('.json')}.md` (one invocation, {len(bench['rows'][0]['rounds'])} rounds; load at the end {bench.get('load_average_end')}); maps/s = median over the rounds [min–max]; × nav = ratio to the navigation model's head-56 row of the same precision in the same invocation.\n")
print("| shape | head | MMAC/frame | int16 maps/s | int16 × nav (head 56) | bf16 maps/s | bf16 × nav (head 56) |")
print("|---|---|---|---|---|---|---|")
for m in models:
    for h in heads:
        cells = []
        for p in ("int16", "bf16"):
            v = speed.get((m, p, h))
            ref = speed.get(("nav", p, 56))
            cells += [f"{v[0]:,.0f} [{v[1]:,.0f}–{v[2]:,.0f}]" if v else "–", f"{v[0] / ref[0]:.2f}" if v and ref else "–"]
        mm = speed.get((m, "int16", h), speed.get((m, "bf16", h)))[3] / 1e6
        print(f"| {m} | {h} | {mm:.1f} | " + " | ".join(cells) + " |")
SETS = ("nav_c0_val", "nav_c0_val_wide", "c1_val", "c1_val_wide")
print("\nAccuracy: `accuracy/*.json` (depth-eval, 200 views per set); per set: Abs.Rel / δ1 / target error (fraction of the half-diagonal) / gate agreement.\n")
print("| model | precision | head | " + " | ".join(SETS) + " |")
print("|---|---|---|" + "---|" * len(SETS))
for (name, prec, head) in sorted({k[:3] for k in acc}, key=lambda k: (k[0] != "nav", k[0], k[1] != "bf16", -k[2])):
    cells = []
    for s in SETS:
        m, t = acc[(name, prec, head, s)]
        cells.append(f"{m['abs_rel']:.4f} / {m['delta1']:.3f} / {t['mean_error']:.4f} / {t['gate_agreement']:.3f}")
    print(f"| {name} | {prec} | {head} | " + " | ".join(cells) + " |")
