"""PyTorch + transformers side of `colonav bench-depth`.

Builds `DepthAnythingForDepthEstimation` with the same architectures as
`colonav bench-depth --models cpu_base,design_192x12_112` (random weights;
transformers has no adapters/CDEB, so only the base architectures compare)
and times what `DepthEngine::predict` does per call: 64x64 uint8 frames ->
normalise -> bilinear resize to the input size -> forward -> bilinear resize
back to 64x64. Like the Rust side: one warm-up call, then calls until
`--seconds` have passed, the median of `--repeats` windows, frames/s.

  python experiments/perf/bench_depth_torch.py --threads 2 --json OUT.json

`--precision bf16` runs the forward under `torch.autocast("cpu", torch.bfloat16)`
(oneDNN uses AMX where the CPU has it) — the like-for-like partner of the
engine's bf16 rows.
"""
import argparse
import json
import os
import statistics
import time

import torch
import torch.nn.functional as F
from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

CONFIGS = {
    # name: (dim, depth, heads, ffn, out_indices (1-based), features, out_channels, head_hidden, input)
    "cpu_base": (128, 4, 2, 512, [1, 2, 3, 4], 32, [32, 64, 96, 128], 16, 70),
    "design_192x12_112": (192, 12, 3, 768, [3, 6, 9, 12], 32, [24, 48, 96, 192], 16, 112),
}


def build(name):
    d, depth, heads, ffn, stages, feat, outc, hh, size = CONFIGS[name]
    bb = Dinov2Config(hidden_size=d, num_hidden_layers=depth, num_attention_heads=heads, mlp_ratio=ffn // d,
                      patch_size=14, image_size=size, out_indices=stages, reshape_hidden_states=False,
                      apply_layernorm=True)
    cfg = DepthAnythingConfig(backbone_config=bb, reassemble_hidden_size=d, patch_size=14,
                              neck_hidden_sizes=outc, fusion_hidden_size=feat, head_hidden_size=hh,
                              reassemble_factors=[4, 2, 1, 0.5], depth_estimation_type="relative")
    return DepthAnythingForDepthEstimation(cfg).eval(), size


def commit():
    try:
        import subprocess
        return subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except Exception:
        return "unknown"


def load_average():
    try:
        return " ".join(open("/proc/loadavg").read().split()[:3])
    except OSError:
        return "?"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batches", default="1,8,32")
    ap.add_argument("--models", default="cpu_base,design_192x12_112")
    ap.add_argument("--precision", default="f32,bf16")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"load average: {load_average()}  torch {torch.__version__}  threads {torch.get_num_threads()}")
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    rows = []
    for name in args.models.split(","):
        model, size = build(name)
        for precision in args.precision.split(","):
            for b in [int(x) for x in args.batches.split(",")]:
                frames = torch.randint(0, 256, (b, 64, 64, 3), dtype=torch.uint8)

                def run():
                    x = (frames.permute(0, 3, 1, 2).float() / 255.0 - mean) / std
                    x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
                    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                        y = model(pixel_values=x).predicted_depth
                    y = y.float().unsqueeze(1)
                    return F.interpolate(y, size=(64, 64), mode="bilinear", align_corners=False)

                with torch.inference_mode():
                    run()
                    rates = []
                    for _ in range(max(1, args.repeats)):
                        n, t0 = 0, time.perf_counter()
                        while time.perf_counter() - t0 < args.seconds:
                            run()
                            n += 1
                        rates.append(n * b / (time.perf_counter() - t0))
                rate = statistics.median(rates)
                rows.append({"model": name, "implementation": f"torch-{precision}", "batch": b,
                             "threads": args.threads, "frames_per_s": rate})
                print(f"| {name} | torch {precision} | {b} | {args.threads} | {rate:.1f} |")
    print(f"load average: {load_average()}")
    if args.json:
        tmp = args.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"commit": commit(), "load_average_end": load_average(), "threads": args.threads, "torch": torch.__version__,
                       "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "rows": rows}, f, indent=2)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
