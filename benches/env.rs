//! Env step throughput: FTL kinematics + rapier contacts + centerline tracking
//! alone, and with the tip camera at 64×64 (the per-step cost of the rollout
//! loop before depth inference and the policy).
//!
//! Before the timed groups, the split of an env step by stage is printed
//! (FTL kinematics + contacts — rapier shape casts, rapier point queries,
//! the analytic bound — tip tracking, and the camera's cull / transform /
//! raster / shade), from the env's own stage timers over 3,000 steps.
//!
//! `cargo bench -p colonav --bench env`

use std::hint::black_box;
use std::sync::Arc;

use colonav::config::{ColonModelName, ExperimentConfig};
use colonav::sim::colon::ColonModel;
use colonav::sim::env::ColonEnv;
use colonav::sim::world::wall_shape;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn env(name: ColonModelName) -> ColonEnv {
    let cfg = ExperimentConfig::default();
    let model = Arc::new(ColonModel::builtin(name));
    let wall = wall_shape(&model).unwrap();
    ColonEnv::new(&cfg, model, wall, 1)
}

/// A steering pattern that keeps the tip moving along the lumen with wall contacts now and then.
fn action(k: u64) -> [f32; 3] {
    let t = k as f32;
    [(t * 0.11).sin() * 0.6, (t * 0.07).cos() * 0.6, 0.0]
}

/// Prints where an env step's time goes (µs per step, wall time) and how many
/// contact queries reach rapier.
fn print_stage_split() {
    println!("env step split, µs per step (3,000 steps, the bench's steering pattern, 64×64 camera):");
    println!("| model | robot | of which rapier casts | rapier point queries | analytic bound | locate | render | cull | transform | raster | shade | casts/step | skipped sweeps/step | point queries/step | skipped tests/step |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for name in [ColonModelName::C0, ColonModelName::C1] {
        let mut e = env(name);
        let (w, h) = (e.camera().width as usize, e.camera().height as usize);
        let (mut rgb, mut depth) = (vec![0u8; 3 * w * h], vec![0f32; w * h]);
        let before = e.stage_times();
        let n = 3000u64;
        for k in 1..=n {
            if k % 300 == 0 {
                e.reset();
            }
            e.step(action(k), true);
            e.render(&mut rgb, &mut depth).unwrap();
        }
        let t = e.stage_times();
        let us = |a: std::time::Duration, b: std::time::Duration| (a - b).as_secs_f64() * 1e6 / n as f64;
        let per = |a: u64, b: u64| (a - b) as f64 / n as f64;
        let (c, c0, r, r0) = (t.contacts, before.contacts, t.render_stages, before.render_stages);
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {:.2} |",
            us(t.robot, before.robot),
            us(c.sweep_time, c0.sweep_time),
            us(c.touch_time, c0.touch_time),
            us(c.bound_time, c0.bound_time),
            us(t.locate, before.locate),
            us(t.render, before.render),
            us(r.cull, r0.cull),
            us(r.transform, r0.transform),
            us(r.raster, r0.raster),
            us(r.shade, r0.shade),
            per(c.sweeps_exact, c0.sweeps_exact),
            per(c.sweeps_skipped, c0.sweeps_skipped),
            per(c.touches_exact, c0.touches_exact),
            per(c.touches_skipped, c0.touches_skipped),
        );
    }
}

fn bench(c: &mut Criterion) {
    print_stage_split();
    let mut g = c.benchmark_group("env_step");
    g.sample_size(20).measurement_time(std::time::Duration::from_secs(3)).throughput(Throughput::Elements(1));
    for name in [ColonModelName::C0, ColonModelName::C1] {
        let mut e = env(name);
        let mut k = 0u64;
        g.bench_function(format!("{name}_physics"), |b| {
            b.iter(|| {
                k += 1;
                if k % 300 == 0 {
                    e.reset();
                }
                black_box(e.step(action(k), true))
            })
        });
        let mut e = env(name);
        let (w, h) = (e.camera().width as usize, e.camera().height as usize);
        let (mut rgb, mut depth) = (vec![0u8; 3 * w * h], vec![0f32; w * h]);
        let mut k = 0u64;
        g.bench_function(format!("{name}_physics_render_{w}x{h}"), |b| {
            b.iter(|| {
                k += 1;
                if k % 300 == 0 {
                    e.reset();
                }
                e.step(action(k), true);
                e.render(&mut rgb, &mut depth).unwrap();
                black_box(depth[0])
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
