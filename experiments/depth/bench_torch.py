"""PyTorch + transformers side of `cargo bench --bench depth`.

Builds `DepthAnythingForDepthEstimation` with the same architecture as
colonav's depth configs (random weights; no adapters/CDEB, which transformers
does not have: compare with the Rust `*_base` rows), and times
64x64 uint8 frames -> normalise -> bilinear resize to the input size ->
forward -> bilinear resize back, like `DepthModel::predict_batch`.

Run with the parity venv:
  target/parity-venv/bin/python experiments/depth/bench_torch.py --threads 2
"""
import argparse
import json
import time

import torch
import torch.nn.functional as F
from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

CONFIGS = {
    # name: (dim, depth, heads, ffn, layers(1-based stages), features, out_channels, head_hidden, input)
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    rows = []
    for name, batches in [("cpu_base", [1, 8, 32]), ("design_192x12_112", [8])]:
        model, size = build(name)
        for b in batches:
            frames = torch.randint(0, 256, (b, 64, 64, 3), dtype=torch.uint8)

            def run():
                x = (frames.permute(0, 3, 1, 2).float() / 255.0 - mean) / std
                x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
                y = model(pixel_values=x).predicted_depth.unsqueeze(1)
                return F.interpolate(y, size=(64, 64), mode="bilinear", align_corners=False)

            with torch.inference_mode():
                for _ in range(3):
                    run()
                n, t0 = 0, time.perf_counter()
                while time.perf_counter() - t0 < args.seconds:
                    run()
                    n += 1
                dt = time.perf_counter() - t0
            rows.append({"config": name, "batch": b, "images_per_s": n * b / dt, "threads": args.threads})
            print(json.dumps(rows[-1]))


if __name__ == "__main__":
    main()
