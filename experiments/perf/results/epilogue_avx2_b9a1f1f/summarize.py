"""Per row, each build's frames/s over the rounds of one run.out (min / median / max)."""
import re, statistics, sys
cur = None; rows = {}
for l in open(sys.argv[1]):
    m = re.match(r'=== round (\d+): (\S+) ', l)
    if m:
        cur = m.group(2).split('-')[-1]; continue
    m = re.match(r'\| models/depth_c0_depthcolnet_(\w+)\.safetensors \| (\w+) \| avx2 \| 56 \| 16 \| 2 \| [\d.]+ \| ([\d.]+) \|', l)
    if m and cur:
        rows.setdefault((m.group(1), m.group(2)), {}).setdefault(cur, []).append(float(m.group(3)))
print("| model | impl | " + " | ".join(f"{b} min / median / max" for b in next(iter(rows.values()))) + " | median ratio |")
print("|---|---|" + "---|" * (len(next(iter(rows.values()))) + 1))
for (model, impl), v in rows.items():
    cells = [f"{min(x):.0f} / {statistics.median(x):.0f} / {max(x):.0f}" for x in v.values()]
    meds = [statistics.median(x) for x in v.values()]
    print(f"| {model} | {impl} | " + " | ".join(cells) + f" | {meds[-1] / meds[0]:.2f}× |")
