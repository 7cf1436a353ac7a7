"""Tables of an `experiments/perf/run.sh` output directory: median over rounds
(min–max beside it) of every figure, the colonav / PyTorch (and burn / PyTorch)
ratio per row, and the load average each file recorded.

  python3 experiments/perf/summarize.py experiments/perf/results/<commit>
"""
import json
import pathlib
import statistics
import sys


def load(path):
    return json.loads(path.read_text())


def spread(xs):
    return f"{statistics.median(xs):,.0f} ({min(xs):,.0f}–{max(xs):,.0f})" if len(xs) > 1 else f"{xs[0]:,.0f}"


def main():
    out = pathlib.Path(sys.argv[1])
    print((out / "run.txt").read_text().strip().replace("\n", "  \n"))
    print()
    # 1. Depth: colonav rows (burn, f32, bf16) against torch (f32, bf16).
    ours, torch, loads = {}, {}, []
    for f in sorted(out.glob("depth_colonav_*.json")):
        d = load(f)
        loads.append(d.get("load_average_end", "?"))
        for r in d["rows"]:
            ours.setdefault((r["model"], r["implementation"], r["batch"]), []).append(r["frames_per_s"])
    for f in sorted(out.glob("depth_torch_*.json")):
        d = load(f)
        loads.append(d.get("load_average_end", "?"))
        for r in d["rows"]:
            torch.setdefault((r["model"], r["implementation"].removeprefix("torch-"), r["batch"]), []).append(r["frames_per_s"])
    if ours:
        print("## DepthColNet inference, 64×64 frames → depth maps (frames/s; median of rounds, min–max)")
        print()
        print("| model | batch | burn (reference) | PyTorch f32 | colonav f32 | ratio f32 | PyTorch bf16 | colonav bf16 | ratio bf16 |")
        print("|---|---|---|---|---|---|---|---|---|")
        for model, batch in sorted({(m, b) for (m, _, b) in ours}):
            def med(d, impl):
                xs = d.get((model, impl, batch))
                return (statistics.median(xs), xs) if xs else (None, None)
            burn, _ = med(ours, "burn")
            tf, tfx = med(torch, "f32")
            of, ofx = med(ours, "f32")
            tb, tbx = med(torch, "bf16")
            ob, obx = med(ours, "bf16")
            cell = lambda v, xs: spread(xs) if v is not None else "–"
            ratio = lambda a, b: f"{a / b:.2f}×" if a and b else "–"
            burn_cell = f"{burn:,.0f}" if burn else "–"
            print(f"| {model} | {batch} | {burn_cell} | {cell(tf, tfx)} | {cell(of, ofx)} | {ratio(of, tf)} | "
                  f"{cell(tb, tbx)} | {cell(ob, obx)} | {ratio(ob, tb)} |")
        print()
        print(f"Load average (1, 5, 15 min) at the end of each file: {'; '.join(loads)}")
        print()
    # 2. The navigation model.
    nav = [p for p in (out / "depth_nav.json", out / "depth_nav_head56.json") if p.exists()]
    if nav:
        print("## The navigation model (adapters + CDEB), frames/s")
        print()
        print("| implementation | head | batch | frames/s | load average |")
        print("|---|---|---|---|---|")
        for p in nav:
            d = load(p)
            head = "56" if "head56" in p.name else "70"
            for r in d["rows"]:
                print(f"| {r['implementation']} ({r['kernels']}) | {head} | {r['batch']} | {r['frames_per_s']:,.0f} | {d.get('load_average_end', '?')} |")
        print()
    # 3. PPO: the update (forward, loss, backward, clip, Adam, plus the per-update work),
    # per side: burn's autodiff, colonav's hand-written gradients, PyTorch.
    ppo, ppo_loads = {}, []
    for pattern in ("ppo_colonav_*.json", "ppo_torch_*.json"):
        for f in sorted(out.glob(pattern)):
            d = load(f)
            ppo_loads.append(f"{f.stem} {d.get('load_average_start', '?')} → {d.get('load_average_end', '?')}")
            for r in d.get("rows", []):
                if r.get("bench", "ppo_update") == "ppo_update":
                    side = {"rust": "colonav"}.get(r.get("side"), r.get("side", "colonav"))
                    ppo.setdefault(side, {}).setdefault(r["minibatch"], []).append(r["samples_per_s"])
    if ppo.get("pytorch") and (ppo.get("colonav") or ppo.get("burn")):
        pt = ppo["pytorch"]
        print("## PPO update ([128, 64] D2RL, one gradient step per minibatch), samples/s (median of rounds, min–max)")
        print()
        print("| minibatch | PyTorch | burn | burn / PyTorch | colonav | colonav / PyTorch |")
        print("|---|---|---|---|---|---|")
        for mb in sorted(pt):
            cells = []
            for side in ("burn", "colonav"):
                xs = ppo.get(side, {}).get(mb)
                if xs:
                    cells += [spread(xs), f"{statistics.median(xs) / statistics.median(pt[mb]):.2f}×"]
                else:
                    cells += ["–", "–"]
            print(f"| {mb:,} | {spread(pt[mb])} | " + " | ".join(cells) + " |")
        print()
        print(f"Load average (1, 5, 15 min) at the start → end of each file: {'; '.join(ppo_loads)}")
        print()
    # 4. End to end.
    e2e = out / "e2e.json"
    if e2e.exists():
        d = load(e2e)
        print(f"## End to end (colonav bench, {d.get('updates')} updates per actor variant; load average at end {d.get('load_average_end')})")
        print()
        print("| variant | envs | env steps/s |")
        print("|---|---|---|")
        for r in d["rows"]:
            print(f"| {r['variant']} | {r['envs']} | {r['steps_per_s']:,.0f} |")
        print()


if __name__ == "__main__":
    main()
