//! Tip-camera throughput: frames per second of [`Renderer::render`] at 64×64
//! and 128×128 on C0 and C1, at poses on the centerline at 20 %, 50 % and
//! 80 % of its length looking down the lumen (one element = one frame).
//!
//! Two groups: `camera_cpu` measures the benchmark thread's on-CPU time (from
//! `/proc/thread-self/schedstat`, falling back to wall time where that file
//! does not exist), i.e. frames per second *per core* even on a loaded
//! machine; `camera_wall` is criterion's usual wall-clock time.
//!
//! A third group, `camera_levels`, renders C1 64×64 pose 0 with each SIMD
//! level this CPU runs (thread CPU time; every level gives bitwise the same
//! frame), and before the groups the per-stage split of the renderer's time
//! (cull, transform, rasterize, shade) is printed for every pose.
//!
//! Run: `cargo bench -p colonav --bench camera`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use colonav::config::{CameraConfig, ColonModelName};
use colonav::sim::camera::SimdLevel;
use colonav::sim::{CameraPose, ColonModel, Renderer};
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BenchmarkGroup, Criterion, Throughput, criterion_group, criterion_main};

/// Thread CPU time as a criterion measurement.
struct CpuTime {
    wall: WallTime,
    epoch: Instant,
}

impl CpuTime {
    fn new() -> Self {
        Self { wall: WallTime, epoch: Instant::now() }
    }

    /// Nanoseconds this thread has run on a CPU (or wall time since `epoch`).
    fn now_ns(&self) -> u64 {
        std::fs::read_to_string("/proc/thread-self/schedstat")
            .ok()
            .and_then(|s| s.split_whitespace().next()?.parse().ok())
            .unwrap_or_else(|| self.epoch.elapsed().as_nanos() as u64)
    }
}

impl Measurement for CpuTime {
    type Intermediate = u64;
    type Value = Duration;

    fn start(&self) -> u64 {
        self.now_ns()
    }
    fn end(&self, start: u64) -> Duration {
        Duration::from_nanos(self.now_ns().saturating_sub(start))
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        self.wall.formatter()
    }
}

/// Poses on the centerline at 20 %, 50 % and 80 % of the length, looking along it.
fn poses(model: &ColonModel) -> Vec<CameraPose> {
    [0.2, 0.5, 0.8]
        .iter()
        .map(|f| {
            let fr = model.frame_at(f * model.length());
            CameraPose::looking(fr.pos, fr.tangent, fr.normal)
        })
        .collect()
}

/// One benchmark per model × image size × pose.
fn render_all<M: Measurement>(group: &mut BenchmarkGroup<M>, models: &[ColonModel]) {
    group.sample_size(20).warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_millis(1500));
    group.throughput(Throughput::Elements(1));
    for model in models {
        for size in [64u32, 128] {
            let cam = CameraConfig { width: size, height: size, ..CameraConfig::default() };
            let n = (size * size) as usize;
            let (mut rgb, mut depth) = (vec![0u8; 3 * n], vec![0f32; n]);
            let mut renderer = Renderer::with_capacity(size as usize, size as usize);
            for (k, pose) in poses(model).iter().enumerate() {
                group.bench_function(format!("{}/{size}x{size}/pose{k}", model.name), |b| {
                    b.iter(|| renderer.render(black_box(model), black_box(pose), &cam, &mut rgb, &mut depth).unwrap())
                });
            }
        }
    }
}

fn models() -> Vec<ColonModel> {
    [ColonModelName::C0, ColonModelName::C1].into_iter().map(ColonModel::builtin).collect()
}

/// Prints the per-stage split of 2,000 frames per model × size × pose.
fn print_stage_split(models: &[ColonModel]) {
    println!("renderer stage split (µs per frame, wall time, SIMD level {:?}):", SimdLevel::detect());
    println!("| model | size | pose | cull | transform | raster | shade | total |");
    println!("|---|---|---|---|---|---|---|---|");
    for model in models {
        for size in [64u32, 128] {
            let cam = CameraConfig { width: size, height: size, ..CameraConfig::default() };
            let n = (size * size) as usize;
            let (mut rgb, mut depth) = (vec![0u8; 3 * n], vec![0f32; n]);
            for (k, pose) in poses(model).iter().enumerate() {
                let mut r = Renderer::with_capacity(size as usize, size as usize);
                r.render(model, pose, &cam, &mut rgb, &mut depth).unwrap();
                let before = r.stage_times();
                for _ in 0..2000 {
                    r.render(model, pose, &cam, &mut rgb, &mut depth).unwrap();
                }
                let t = r.stage_times();
                let us = |a: Duration, b: Duration| (a - b).as_secs_f64() * 1e6 / 2000.0;
                println!(
                    "| {} | {size} | {k} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                    model.name,
                    us(t.cull, before.cull),
                    us(t.transform, before.transform),
                    us(t.raster, before.raster),
                    us(t.shade, before.shade),
                    us(t.total(), before.total())
                );
            }
        }
    }
}

fn bench_levels(c: &mut Criterion<CpuTime>) {
    let model = ColonModel::builtin(ColonModelName::C1);
    let cam = CameraConfig { width: 64, height: 64, ..CameraConfig::default() };
    let pose = poses(&model)[0];
    let (mut rgb, mut depth) = (vec![0u8; 3 * 64 * 64], vec![0f32; 64 * 64]);
    let mut group = c.benchmark_group("camera_levels");
    group.sample_size(20).warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_millis(1500));
    group.throughput(Throughput::Elements(1));
    for level in SimdLevel::available() {
        let mut r = Renderer::with_capacity(64, 64);
        assert!(r.set_simd(level));
        group.bench_function(format!("c1/64x64/pose0/{level:?}"), |b| b.iter(|| r.render(black_box(&model), black_box(&pose), &cam, &mut rgb, &mut depth).unwrap()));
    }
    group.finish();
}

fn bench_cpu(c: &mut Criterion<CpuTime>) {
    let models = models();
    print_stage_split(&models);
    let mut group = c.benchmark_group("camera_cpu");
    render_all(&mut group, &models);
    group.finish();
}

fn bench_wall(c: &mut Criterion) {
    let models = models();
    let mut group = c.benchmark_group("camera_wall");
    render_all(&mut group, &models);
    group.finish();
}

criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(CpuTime::new());
    targets = bench_cpu, bench_levels
}
criterion_group!(wall, bench_wall);
criterion_main!(cpu, wall);
