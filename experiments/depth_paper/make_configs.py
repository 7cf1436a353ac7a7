"""Writes the depth-train configs of the paper's Table IV comparison
(issue 13) into OUT: one per (row, data size, seed), all from one template so
every row has the same data, schedule and seeds.

Rows (mode, adapters, CDEB): full fine-tune (full), decoder only (head_only),
adapter only (extensions, k = 16, no CDEB), CDEB only (extensions, CDEB, no
adapters), DepthColNet (extensions, both: the paper's freezing), and ours
(extensions_decoder: DepthColNet whose DPT decoder trains too).
Schedule: AdamW, SILog lambda 0.85, lr 2e-4 with 50 warm-up steps then cosine,
batch 8, 500 steps for both data sizes (full C0: 1,000 views x 4 epochs;
small: 200 views x 20 epochs).

  python3 experiments/depth_paper/make_configs.py OUT_DIR ROOT
"""
import pathlib
import sys

out, root = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]).resolve()
MODEL = """embed_dim = 64
depth = 12
num_heads = 2
ffn_dim = 256
patch_size = 14
pos_grid = 5
pos_resize = "offset"
ln_eps = 1e-6
layer_scale_init = 1.0
intermediate_layers = [2, 4, 7, 10]
features = 32
out_channels = [32, 64, 64, 64]
head_hidden = 16
cdeb_reduction = 8
input_size = 70
output = "depth"
"""
ROWS = {
    "full": ("full", 0, False),
    "decoder_only": ("head_only", 0, False),
    "adapter_only": ("extensions", 16, False),
    "cdeb_only": ("extensions", 0, True),
    "depthcolnet": ("extensions", 16, True),
    "ours_extensions_decoder": ("extensions_decoder", 16, True),
}
SIZES = {"full": ("c0_train", 4), "small": ("c0_train_small", 20)}
SEEDS = [0, 1, 2]
out.mkdir(parents=True, exist_ok=True)
for row, (mode, k, cdeb) in ROWS.items():
    for size, (data, epochs) in SIZES.items():
        for seed in SEEDS:
            name = f"{row}_{size}_s{seed}"
            (out / f"{name}.toml").write_text(f"""# experiments/depth_paper/make_configs.py: {row}, {size} C0 set, seed {seed}
seed = {seed}

[model]
{MODEL}adapter_bottleneck = {k}
cdeb = {str(cdeb).lower()}

[data]
train = ["{root}/data/depth/{data}"]
val = "{root}/data/depth/c0_val"

[train]
mode = "{mode}"
init_weights = "{root}/runs/depth/depth_foundation_broad/last.safetensors"
epochs = {epochs}
batch_size = 8
lr = 2e-4
weight_decay = 0.01
warmup_steps = 50
silog_lambda = 0.85
depth_unit_mm = 50.0
checkpoint_every = 0
hflip = true
out_dir = "{root}/runs/depth_paper/{name}"
""")
print(len(ROWS) * len(SIZES) * len(SEEDS))
