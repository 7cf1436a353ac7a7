//! DepthColNet inference throughput (images/s) on the flex CPU backend:
//! `DepthModel::predict_batch` on 64×64 RGB frames (the tip camera's size) at
//! batch 1, 8 and 32, for the CPU config the actors run (with and without
//! adapters/CDEB) and, for reference, the DESIGN's "192 dim, 12 blocks, DPT 32, 112²" row.
//!
//! `cargo bench --bench depth`; compare with `experiments/depth/bench_torch.py`.

use std::hint::black_box;
use std::time::Duration;

use burn::tensor::Device;
use colonav::depth::{DepthAnything, DepthModel, DepthModelConfig};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

/// The DESIGN's budget row: 192 dim, 12 blocks, 3 heads, DPT features 32, 112 px.
fn design_row() -> DepthModelConfig {
    let mut c = DepthModelConfig::cpu();
    c.embed_dim = 192;
    c.depth = 12;
    c.num_heads = 3;
    c.ffn_dim = 768;
    c.pos_grid = 8;
    c.intermediate_layers = [2, 5, 8, 11];
    c.features = 32;
    c.out_channels = [24, 48, 96, 192];
    c.head_hidden = 16;
    c.input_size = 112;
    c.adapter_bottleneck = 0;
    c.cdeb = false;
    c
}

/// The CPU config without adapters and CDEB (what transformers can build, for
/// the side-by-side with `experiments/depth/bench_torch.py`).
fn cpu_base() -> DepthModelConfig {
    let mut c = DepthModelConfig::cpu();
    c.adapter_bottleneck = 0;
    c.cdeb = false;
    c
}

/// `configs/depth_foundation_slim.toml`'s architecture: the CPU config with a
/// narrower DPT (features 16, out channels [16, 32, 64, 128], head 8).
fn cpu_slim() -> DepthModelConfig {
    let mut c = cpu_base();
    c.features = 16;
    c.out_channels = [16, 32, 64, 128];
    c.head_hidden = 8;
    c
}

fn bench(c: &mut Criterion) {
    let (w, h) = (64usize, 64usize);
    let frames: Vec<Vec<u8>> = (0..32).map(|k| (0..w * h * 3).map(|i| ((i * 7 + k * 13) % 251) as u8).collect()).collect();
    let runs = [
        ("cpu", DepthModelConfig::cpu(), vec![1, 8, 32]),
        ("cpu_base", cpu_base(), vec![1, 8, 32]),
        ("cpu_slim", cpu_slim(), vec![8]),
        ("design_192x12_112", design_row(), vec![8]),
    ];
    for (name, cfg, batches) in runs {
        let device = Device::flex();
        let model = DepthModel::new(DepthAnything::init(&cfg, 0, &device).expect("valid config"), device);
        let mut g = c.benchmark_group(format!("depth_predict/{name}"));
        g.sample_size(10).measurement_time(Duration::from_secs(4)).warm_up_time(Duration::from_secs(1));
        for b in batches {
            let refs: Vec<&[u8]> = frames[..b].iter().map(|f| f.as_slice()).collect();
            let mut out = vec![0.0f32; b * w * h];
            g.throughput(Throughput::Elements(b as u64));
            g.bench_with_input(BenchmarkId::from_parameter(b), &b, |bench, _| {
                bench.iter(|| {
                    model.predict_batch(black_box(&refs), w, h, &mut out);
                    black_box(out[0])
                })
            });
        }
        g.finish();
    }
}

/// Where the time goes at batch 8 (CPU config): the encoder alone (patch
/// embedding, blocks, norms), encoder + CDEB, and the whole forward pass on a
/// normalised `[8, 3, 70, 70]` input; the decoder is the difference.
fn stages(c: &mut Criterion) {
    use burn::tensor::{Tensor, TensorData};
    let device = Device::flex();
    let cfg = DepthModelConfig::cpu();
    let m = DepthAnything::init(&cfg, 0, &device).expect("valid config");
    let (b, s) = (8usize, cfg.input_size);
    let v: Vec<f32> = (0..b * 3 * s * s).map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
    let x = Tensor::<4>::from_data(TensorData::new(v, [b, 3, s, s]), &device);
    let mut g = c.benchmark_group("depth_stages/cpu/8");
    g.sample_size(10).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    g.throughput(Throughput::Elements(b as u64));
    let sync = |t: Tensor<4>| black_box(t.into_data());
    g.bench_function("encoder", |bench| {
        bench.iter(|| {
            let (f, _, _) = m.pretrained.intermediate_layers(x.clone(), &cfg.intermediate_layers);
            f.into_iter().map(sync).count()
        })
    });
    g.bench_function("encoder_cdeb", |bench| {
        bench.iter(|| {
            let (f, _, _) = m.pretrained.intermediate_layers(x.clone(), &cfg.intermediate_layers);
            f.into_iter().zip(&m.cdeb).map(|(t, c)| sync(c.forward(t))).count()
        })
    });
    g.bench_function("full", |bench| bench.iter(|| black_box(m.forward(x.clone()).into_data())));
    g.finish();
}

criterion_group!(benches, bench, stages);
criterion_main!(benches);
