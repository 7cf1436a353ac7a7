"""Parity fixture for colonav's burn DepthColNet against transformers.

Builds a tiny random-initialised `DepthAnythingForDepthEstimation` (seed 0),
saves it as a Hugging Face directory (config.json + model.safetensors), and for
two inputs (42x56, a non-square grid that needs the position embeddings
resized, and 28x28, the pretrained grid) saves the RGB image (`image_*.npy`,
[H, W, 3] float32 holding integers 0..255) and the reference output
(`depth_*.npy`, [H, W] float32) of `model(pixel_values).predicted_depth`, where
pixel_values = (rgb/255 - ImageNet mean)/std.
"""
import argparse
import json
import os

import numpy as np
import torch
from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def build():
    torch.manual_seed(0)
    backbone = Dinov2Config(
        hidden_size=32, num_hidden_layers=4, num_attention_heads=2, mlp_ratio=4,
        patch_size=14, image_size=28, out_indices=[1, 2, 3, 4],
        layerscale_value=1.0, reshape_hidden_states=False, apply_layernorm=True,
    )
    cfg = DepthAnythingConfig(
        backbone_config=backbone, reassemble_hidden_size=32, patch_size=14,
        neck_hidden_sizes=[8, 16, 16, 32], fusion_hidden_size=16, head_hidden_size=8,
        reassemble_factors=[4, 2, 1, 0.5], depth_estimation_type="relative",
    )
    model = DepthAnythingForDepthEstimation(cfg).eval()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for name, p in model.named_parameters():
            noise = torch.randn(p.shape, generator=g) * 0.2
            if name.endswith("norm1.weight") or name.endswith("norm2.weight") or "layernorm.weight" in name \
                    or "lambda1" in name:
                p.copy_(1.0 + noise)
            else:
                p.copy_(noise)
        # Keep the final ReLU mostly active so the comparison sees real values.
        model.head.conv3.bias.fill_(1.0)
    return model


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    torch.set_num_threads(1)
    model = build()
    model.save_pretrained(args.out, safe_serialization=True)
    rng = np.random.default_rng(0)
    summary = {}
    for tag, (h, w) in {"a": (42, 56), "b": (28, 28)}.items():
        img = rng.integers(0, 256, size=(h, w, 3)).astype(np.float32)
        x = ((img / 255.0 - MEAN) / STD).astype(np.float32).transpose(2, 0, 1)[None]
        with torch.no_grad():
            y = model(pixel_values=torch.from_numpy(np.ascontiguousarray(x))).predicted_depth[0].numpy()
        np.save(os.path.join(args.out, f"image_{tag}.npy"), img)
        np.save(os.path.join(args.out, f"depth_{tag}.npy"), y.astype(np.float32))
        summary[tag] = {"shape": [h, w], "mean": float(y.mean()), "frac_positive": float((y > 0).mean())}
    # Official DINOv2 / Depth Anything V2 position-embedding resize (interpolate_offset
    # 0.1, scale_factor form, no antialias) of this model's embeddings to two grids.
    pe = model.backbone.embeddings.position_embeddings.detach()[:, 1:]
    m = int(round(pe.shape[1] ** 0.5))
    grid = pe.reshape(1, m, m, -1).permute(0, 3, 1, 2)
    for h0, w0 in [(3, 4), (5, 7)]:
        r = torch.nn.functional.interpolate(grid, mode="bicubic", antialias=False,
                                            scale_factor=(float(h0 + 0.1) / m, float(w0 + 0.1) / m))
        assert tuple(r.shape[-2:]) == (h0, w0)
        np.save(os.path.join(args.out, f"pos_offset_{h0}x{w0}.npy"),
                r.permute(0, 2, 3, 1).reshape(h0 * w0, -1).numpy().astype(np.float32))
    import transformers
    summary["torch"] = torch.__version__
    summary["transformers"] = transformers.__version__
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
