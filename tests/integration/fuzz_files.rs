//! Hostile user files: every parser of a file a user hands colonav is fed
//! mutated copies of valid files — truncations, bit flips, byte runs,
//! huge declared lengths and counts, NaN/inf and out-of-range numbers,
//! values of the wrong type — and must answer each with an error naming the
//! file: never a panic, an abort or an allocation beyond the file's size
//! times a small factor (measured per case by a counting allocator).
//!
//! Fixed seeds and a fixed number of cases per parser (`CASES`, fewer for the
//! slow whole-mesh import), so every machine runs — and finds — the same
//! cases; `COLONAV_FUZZ_CASES=N` runs N per parser instead (a longer hunt).
//! Each test prints its case count, time and the largest allocation ratio it
//! saw (`cargo test --test fuzz_files -- --nocapture`).



use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::Vec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::mutate::Mutation;

/// Counts the bytes this thread has allocated and their high-water mark.
struct CountingAlloc;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn note_alloc(size: usize) {
    let _ = LIVE.try_with(|l| {
        let v = l.get() + size as isize;
        l.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

fn note_free(size: usize) {
    let _ = LIVE.try_with(|l| l.set(l.get() - size as isize));
}

// SAFETY: forwards to `System`; the counters are const-initialised thread
// locals without destructors, so touching them never allocates.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_alloc(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_alloc(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note_free(layout.size());
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_free(layout.size());
        note_alloc(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Runs `f`, returning its result and the most it had allocated at once
/// beyond what was live before (this thread).
fn measured<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(base));
    let out = f();
    (out, (PEAK.with(Cell::get) - base).max(0) as usize)
}

/// Cases per campaign by default.
const CASES: usize = 2_000;

/// The number of cases a campaign whose default is `default` runs:
/// `COLONAV_FUZZ_CASES` when set, else `default`.
fn case_count(default: usize) -> usize {
    std::env::var("COLONAV_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("colonav-fuzz-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One parser's campaign.
struct Campaign<'a> {
    /// Shown in the report.
    name: &'a str,
    /// Fixed seed of the mutations.
    seed: u64,
    /// Valid files to start from.
    seeds: Vec<Vec<u8>>,
    /// Mutated cases to run (see `case_count`).
    cases: usize,
    /// How to mutate.
    mutation: Mutation,
    /// Allowed allocation per case: `factor × file bytes + 2 × (the seeds'
    /// peak) + base`.
    factor: usize,
    base: usize,
}

/// What a campaign saw.
#[derive(Debug, Default)]
struct Report {
    cases: usize,
    accepted: usize,
    rejected: usize,
    max_alloc: usize,
    max_ratio: f64,
}

impl Campaign<'_> {
    /// Writes each case to `file` and runs `parse(file)`; `Err(message)` must
    /// contain `names` (the file, or the directory of a data set).
    fn run(&self, file: &Path, names: &str, mut parse: impl FnMut(&Path) -> Result<(), String>) -> Report {
        let max_cases = case_count(self.cases);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut r = Report::default();
        let start = Instant::now();
        let mut failures = Vec::new();
        // The valid seeds first: they must parse. What the largest of them
        // allocates is the baseline every case is allowed on top of
        // `factor × its size` (a parser's fixed costs: defaults, tables).
        let mut seed_peak = 0usize;
        for (i, s) in self.seeds.iter().enumerate() {
            std::fs::write(file, s).unwrap();
            let (out, alloc) = measured(|| parse(file));
            if let Err(e) = out {
                panic!("{}: seed {i} does not parse: {e}", self.name);
            }
            seed_peak = seed_peak.max(alloc);
        }
        while r.cases < max_cases {
            let seed = &self.seeds[r.cases % self.seeds.len()];
            let bytes = self.mutation.apply(&mut rng, seed);
            std::fs::write(file, &bytes).unwrap();
            let (out, alloc) = measured(|| std::panic::catch_unwind(AssertUnwindSafe(|| parse(file))));
            r.cases += 1;
            let limit = self.factor * bytes.len() + 2 * seed_peak + self.base;
            r.max_alloc = r.max_alloc.max(alloc);
            r.max_ratio = r.max_ratio.max(alloc as f64 / bytes.len().max(1) as f64);
            let keep = |failures: &mut Vec<String>, what: String, bytes: &[u8]| {
                if failures.len() < 5 {
                    let p = file.with_extension(format!("fail{}.{}", failures.len(), file.extension().unwrap_or_default().to_string_lossy()));
                    std::fs::write(&p, bytes).unwrap();
                    failures.push(format!("{what} (case kept as {})", p.display()));
                }
            };
            match out {
                Err(p) => {
                    let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
                    keep(&mut failures, format!("panic: {msg}"), &bytes);
                }
                Ok(Ok(())) => r.accepted += 1,
                Ok(Err(e)) => {
                    r.rejected += 1;
                    if !e.contains(names) {
                        keep(&mut failures, format!("error does not name {names}: {e}"), &bytes);
                    }
                }
            }
            if alloc > limit {
                keep(&mut failures, format!("allocated {alloc} bytes for a {}-byte file (limit {limit})", bytes.len()), &bytes);
            }
        }
        eprintln!(
            "fuzz {}: {} cases in {:.1} s ({} accepted, {} rejected); largest allocation {} kB, {:.1}× the file (seed parse {} kB)",
            self.name,
            r.cases,
            start.elapsed().as_secs_f64(),
            r.accepted,
            r.rejected,
            r.max_alloc / 1024,
            r.max_ratio,
            seed_peak / 1024
        );
        assert!(failures.is_empty(), "{}: {} failures, e.g.\n{}", self.name, failures.len(), failures.join("\n"));
        r
    }
}

// ---------------------------------------------------------------- seeds

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn files_in(dir: &str, ext: &str) -> Vec<Vec<u8>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(repo(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    v.sort();
    v.into_iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// A small closed-end tube: `rings × around` vertices on a gently bent
/// centerline (radius 15 mm, 8 mm ring spacing), the far end capped by a fan.
fn tube(rings: usize, around: usize) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    for i in 0..rings {
        let z = i as f32 * 8.0;
        let c = Vec3::new(0.002 * z * z, 0.0, z);
        for j in 0..around {
            let a = j as f32 * std::f32::consts::TAU / around as f32;
            v.push(c + 15.0 * Vec3::new(a.cos(), a.sin(), 0.0));
        }
    }
    let tip = v.len() as u32;
    let zl = (rings - 1) as f32 * 8.0;
    v.push(Vec3::new(0.002 * zl * zl, 0.0, zl));
    let mut t = Vec::new();
    let id = |i: usize, j: usize| (i * around + j % around) as u32;
    for i in 0..rings - 1 {
        for j in 0..around {
            t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    for j in 0..around {
        t.push([id(rings - 1, j), tip, id(rings - 1, j + 1)]);
    }
    (v, t)
}

fn mesh_bytes(ext: &str) -> Vec<u8> {
    let d = scratch(&format!("meshseed-{ext}"));
    let p = d.join(format!("tube.{ext}"));
    let (v, t) = tube(12, 10);
    colonav::sim::import::write_mesh_file(&v, &t, &p).unwrap();
    std::fs::read(&p).unwrap()
}

fn ascii_stl() -> Vec<u8> {
    let (v, t) = tube(6, 8);
    let mut s = String::from("solid tube\n");
    for tri in t {
        s.push_str("facet normal 0 0 0\nouter loop\n");
        for k in tri {
            let p = v[k as usize];
            s.push_str(&format!("vertex {} {} {}\n", p.x, p.y, p.z));
        }
        s.push_str("endloop\nendfacet\n");
    }
    s.push_str("endsolid tube\n");
    s.into_bytes()
}

fn ascii_ply() -> Vec<u8> {
    let (v, t) = tube(6, 8);
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        v.len(),
        t.len()
    );
    for p in &v {
        s.push_str(&format!("{} {} {}\n", p.x, p.y, p.z));
    }
    for tri in &t {
        s.push_str(&format!("3 {} {} {}\n", tri[0], tri[1], tri[2]));
    }
    s.into_bytes()
}

fn err_string(e: impl std::fmt::Display) -> String {
    e.to_string()
}

// ---------------------------------------------------------------- parsers

#[test]
fn fuzz_experiment_configs() {
    let d = scratch("config");
    let file = d.join("hostile.toml");
    let mut seeds = files_in("configs", "toml");
    seeds.retain(|s| !String::from_utf8_lossy(s).contains("[data]")); // depth-train configs have their own parser
    seeds.extend(files_in("configs/baselines", "toml"));
    for (mutation, seed) in [(Mutation::Toml, 1), (Mutation::Text, 2), (Mutation::Bytes, 3)] {
        Campaign { name: &format!("experiment config ({mutation:?})"), seed, seeds: seeds.clone(), cases: CASES, mutation, factor: 64, base: 64 << 10 }
            .run(&file, "hostile.toml", |p| colonav::config::ExperimentConfig::load(p).map(drop).map_err(err_string));
    }
}

#[test]
fn fuzz_depth_train_configs() {
    let d = scratch("depthcfg");
    let file = d.join("hostile.toml");
    let seeds: Vec<Vec<u8>> = files_in("configs", "toml").into_iter().filter(|s| String::from_utf8_lossy(s).contains("[data]")).collect();
    for (mutation, seed) in [(Mutation::Toml, 11), (Mutation::Text, 12)] {
        Campaign { name: &format!("depth-train config ({mutation:?})"), seed, seeds: seeds.clone(), cases: CASES, mutation, factor: 64, base: 64 << 10 }
            .run(&file, "hostile.toml", |p| colonav::depth::train_config::DepthTrainConfig::load(p).map(drop).map_err(err_string));
    }
}

fn small_checkpoint() -> Vec<u8> {
    use colonav::checkpoint::{Checkpoint, Counters};
    use colonav::ppo::{PpoConfig, PpoLearner, RngState};
    let cfg = PpoConfig { hidden: vec![8, 8], horizon: 4, minibatch_size: 8, ..PpoConfig::default() };
    let learner = PpoLearner::new(&cfg, 4, 3, 2, 1).unwrap();
    let rng = ChaCha8Rng::seed_from_u64(3);
    let mut recent = colonav::train::RecentEpisodes::default();
    recent.push(1.5, 30, false, 0.25);
    recent.push(f64::NAN, 7, true, 1.0);
    Checkpoint {
        config_toml: "name = \"fuzz\"\n[ppo]\nhidden = [8, 8]\n".into(),
        counters: Counters { env_steps: 128, episodes: 2 },
        learner: learner.state(),
        rngs: vec![("actions".into(), RngState::capture(&rng))],
        blobs: vec![
            ("tasks".into(), b"[]".to_vec()),
            (colonav::train::RecentEpisodes::BLOB.into(), recent.to_blob()),
        ],
    }
    .to_bytes()
}

/// Recomputes a mutated checkpoint's length and checksum fields, so the
/// mutation reaches the payload decoder (a forged file).
fn refresh_checksum(b: &mut [u8]) {
    if b.len() >= 32 {
        let len = (b.len() - 32) as u64;
        b[16..24].copy_from_slice(&len.to_le_bytes());
        let sum = colonav::ppo::codec::fnv1a64(&b[32..]);
        b[24..32].copy_from_slice(&sum.to_le_bytes());
    }
}

#[test]
fn fuzz_checkpoints() {
    use colonav::checkpoint::Checkpoint;
    let d = scratch("ckpt");
    let file = d.join("hostile.cnav");
    let shape = colonav::ppo::NetShape::from_config(&colonav::ppo::PpoConfig { hidden: vec![8, 8], ..Default::default() }, 4, 3);
    let parse = |p: &Path| -> Result<(), String> {
        let c = Checkpoint::load_compatible(p, &shape).map_err(err_string)?;
        colonav::train::RecentEpisodes::from_checkpoint(&c).map_err(|e| format!("{}: {e}", p.display()))?;
        Ok(())
    };
    let seeds = vec![small_checkpoint()];
    Campaign { name: "checkpoint (bytes)", seed: 21, seeds: seeds.clone(), cases: CASES, mutation: Mutation::Bytes, factor: 16, base: 64 << 10 }
        .run(&file, "hostile.cnav", parse);
    Campaign { name: "checkpoint (forged checksum)", seed: 22, seeds, cases: CASES, mutation: Mutation::BytesThen(refresh_checksum), factor: 16, base: 64 << 10 }
        .run(&file, "hostile.cnav", parse);
}

#[test]
fn fuzz_mesh_files() {
    use colonav::sim::import::{read_mesh_file, validate_tube};
    let d = scratch("mesh");
    let cases: [(&str, Vec<Vec<u8>>, Mutation, u64); 5] = [
        ("obj", vec![mesh_bytes("obj")], Mutation::Text, 31),
        ("stl", vec![mesh_bytes("stl")], Mutation::Bytes, 32),
        ("stl", vec![ascii_stl()], Mutation::Text, 33),
        ("ply", vec![mesh_bytes("ply")], Mutation::Bytes, 34),
        ("ply", vec![ascii_ply()], Mutation::Text, 35),
    ];
    for (ext, seeds, mutation, seed) in cases {
        let file = d.join(format!("hostile.{ext}"));
        // base 256 KiB: the PLY reader allocates ~260 kB on a face whose list
        // count is out of its type's range (e.g. 2³² for a `uchar`), whatever
        // the file's size — bounded, so allowed.
        Campaign { name: &format!("mesh .{ext} ({mutation:?})"), seed, seeds, cases: CASES, mutation, factor: 64, base: 256 << 10 }.run(&file, "hostile.", |p| {
            let m = read_mesh_file(p, 1.0).map_err(err_string)?;
            validate_tube(&m, p).map(drop).map_err(err_string)
        });
    }
}

#[test]
fn fuzz_mesh_import() {
    use colonav::config::MeshColon;
    let d = scratch("import");
    let file = d.join("hostile.obj");
    // The whole import (validation, traced centerline, ray-cast radii, ring
    // mesh): slow per case, so fewer cases; the ring mesh's size follows the
    // traced length, not the file, hence the larger base.
    let spec = MeshColon { path: file.clone(), ..MeshColon::new(&file) };
    Campaign { name: "mesh import (OBJ)", seed: 36, seeds: vec![mesh_bytes("obj")], cases: CASES / 20, mutation: Mutation::Text, factor: 64, base: 64 << 20 }
        .run(&file, "hostile.obj", |_| colonav::sim::import::import_model(&spec, &d).map(drop).map_err(err_string));
}

#[test]
fn fuzz_centerline_csv() {
    let d = scratch("csv");
    let file = d.join("hostile.csv");
    let mut s = String::from("# centerline, mm\nx,y,z\n");
    for i in 0..40 {
        let z = i as f32 * 5.0;
        s.push_str(&format!("{},{},{}\n", 0.01 * z * z, 0.5 * i as f32, z));
    }
    Campaign { name: "centerline CSV", seed: 41, seeds: vec![s.into_bytes()], cases: CASES, mutation: Mutation::Text, factor: 64, base: 64 << 10 }
        .run(&file, "hostile.csv", |p| colonav::sim::import::read_centerline_csv(p, 1.0).map(drop).map_err(err_string));
}

fn tiny_weights() -> Vec<u8> {
    use colonav::depth::{DepthAnything, DepthModelConfig};
    let device = burn::tensor::Device::flex();
    let model = DepthAnything::init(&DepthModelConfig::tiny(), 3, &device).unwrap();
    colonav::depth::weights::encode_model(&model, Default::default(), Default::default())
}

#[test]
fn fuzz_safetensors_weights() {
    use colonav::depth::weights::{Tensors, encode_safetensors, load_model, read_safetensors};
    let d = scratch("weights");
    let file = d.join("hostile.safetensors");
    let mut small = Tensors::new();
    small.insert("a".into(), (vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    small.insert("b".into(), (vec![4], vec![0.5; 4]));
    let small = encode_safetensors(&small, &HashMap::from([("note".to_string(), "fuzz".to_string())]));
    Campaign { name: "safetensors (read)", seed: 51, seeds: vec![small], cases: CASES, mutation: Mutation::Bytes, factor: 16, base: 64 << 10 }
        .run(&file, "hostile.safetensors", |p| read_safetensors(p).map(drop).map_err(err_string));
    // A whole model file: header, our config in the metadata, every tensor
    // checked against the architecture it describes.
    let device = burn::tensor::Device::flex();
    Campaign { name: "safetensors (model)", seed: 52, seeds: vec![tiny_weights()], cases: CASES, mutation: Mutation::Bytes, factor: 16, base: 256 << 10 }
        .run(&file, "hostile.safetensors", |p| load_model(p, &device).map(drop).map_err(err_string));
    Campaign { name: "safetensors (model metadata)", seed: 53, seeds: vec![tiny_weights()], cases: CASES, mutation: Mutation::Text, factor: 16, base: 256 << 10 }
        .run(&file, "hostile.safetensors", |p| load_model(p, &device).map(drop).map_err(err_string));
}

#[test]
fn fuzz_hugging_face_configs() {
    let d = scratch("hf");
    let file = d.join("config.json");
    let seed = r#"{"architectures": ["DepthAnythingForDepthEstimation"], "backbone_config": {"hidden_size": 384, "num_hidden_layers": 12,
      "num_attention_heads": 6, "mlp_ratio": 4, "patch_size": 14, "image_size": 518, "layer_norm_eps": 1e-6,
      "out_indices": [9, 10, 11, 12], "layerscale_value": 1.0, "use_swiglu_ffn": false},
      "neck_hidden_sizes": [48, 96, 192, 384], "fusion_hidden_size": 64, "reassemble_factors": [4, 2, 1, 0.5],
      "head_hidden_size": 32, "depth_estimation_type": "relative"}"#;
    Campaign { name: "Hugging Face config.json", seed: 54, seeds: vec![seed.as_bytes().to_vec()], cases: CASES, mutation: Mutation::Text, factor: 64, base: 64 << 10 }
        .run(&file, "config.json", |p| colonav::depth::weights::hf_config(p).map(drop).map_err(err_string));
}

#[test]
fn fuzz_npy() {
    use colonav::depth::npy::{encode_f32, read_f32};
    let d = scratch("npy");
    let file = d.join("hostile.npy");
    let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.25).collect();
    let mut f8 = encode_f32(&[3, 8], &data);
    // The same header as `<f8`, with 8-byte data.
    let pos = f8.windows(3).position(|w| w == b"<f4").unwrap();
    f8[pos + 2] = b'8';
    let hlen = u16::from_le_bytes([f8[8], f8[9]]) as usize;
    f8.truncate(10 + hlen);
    f8.extend(data.iter().flat_map(|&x| (x as f64).to_le_bytes()));
    let seeds = vec![encode_f32(&[2, 3, 4], &data), encode_f32(&[24], &data), f8];
    for (mutation, seed) in [(Mutation::Bytes, 61), (Mutation::Text, 62)] {
        Campaign { name: &format!(".npy ({mutation:?})"), seed, seeds: seeds.clone(), cases: CASES, mutation, factor: 16, base: 64 << 10 }
            .run(&file, "hostile.npy", |p| read_f32(p).map(drop).map_err(err_string));
    }
}

/// CRC-32 (IEEE, as PNG uses) of `data`.
fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// Recomputes the CRC of every PNG chunk that lies wholly in the file (a
/// forged file: the mutation reaches the decoder).
fn fix_png_crcs(b: &mut [u8]) {
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= b.len()) else { break };
        let crc = crc32(&b[at + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

/// A real two-sample data set (16×16) written by the datagen code.
fn tiny_dataset(dir: &Path) {
    use colonav::datagen::{DATASET_FORMAT, DEPTH_SCALE_MM, DatasetHeader, DatasetWriter, render_sample};
    use colonav::sim::colon::ColonModel;
    let mut cam = colonav::config::ExperimentConfig::default().camera;
    (cam.width, cam.height) = (16, 16);
    let header = DatasetHeader {
        format: DATASET_FORMAT,
        model: "c0".into(),
        count: 2,
        seed: 1,
        width: 16,
        height: 16,
        depth_scale_mm: DEPTH_SCALE_MM,
        camera: cam,
        datagen: Default::default(),
    };
    let model = ColonModel::builtin(colonav::config::ColonModelName::C0);
    let mut w = DatasetWriter::open(dir, header.clone()).unwrap();
    let mut renderer = colonav::sim::camera::Renderer::new();
    let (mut rgb, mut depth) = (vec![0u8; 3 * 256], vec![0f32; 256]);
    for i in 0..2 {
        let rec = render_sample(&model, "c0", &header, &mut renderer, i, &mut rgb, &mut depth).unwrap();
        DatasetWriter::write_images(dir, &header, &rec, &rgb, &depth).unwrap();
        w.append(&rec).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn fuzz_data_sets() {
    use colonav::depth::dataset::DepthSet;
    let d = scratch("dataset");
    let set = d.join("set");
    tiny_dataset(&set);
    let dir_name = set.display().to_string();
    let open_all = |dir: &Path| -> Result<(), String> {
        let s = DepthSet::open(dir).map_err(err_string)?;
        for i in 0..s.len() {
            s.load(i).map_err(err_string)?;
        }
        Ok(())
    };
    for (name, mutation, seed, factor) in [
        ("manifest.jsonl", Mutation::Text, 71, 64),
        ("dataset.json", Mutation::Text, 72, 64),
        ("rgb/000000.png", Mutation::Bytes, 73, 2100),
        ("depth/000001.png", Mutation::Bytes, 74, 2100),
        // Forged: every chunk's CRC recomputed, so huge widths, heights and
        // chunk lengths reach the decoder instead of failing the checksum.
        ("rgb/000001.png", Mutation::BytesThen(fix_png_crcs), 76, 2100),
        ("depth/000000.png", Mutation::BytesThen(fix_png_crcs), 77, 2100),
    ] {
        let file = set.join(name);
        let original = std::fs::read(&file).unwrap();
        // PNG is deflate-compressed: decoded data may be up to ~1032× its
        // compressed size (deflate's limit), so the factor is that, not 64.
        Campaign { name: &format!("data set {name}"), seed, seeds: vec![original.clone()], cases: CASES, mutation, factor, base: 64 << 10 }.run(&file, &dir_name, |_| open_all(&set));
        std::fs::write(&file, original).unwrap();
    }
    // The datagen resume path reads the same files leniently.
    let header = colonav::datagen::read_header(&set).unwrap();
    let file = set.join("manifest.jsonl");
    let original = std::fs::read(&file).unwrap();
    Campaign { name: "data set resume (manifest.jsonl)", seed: 75, seeds: vec![original], cases: CASES, mutation: Mutation::Text, factor: 64, base: 64 << 10 }
        .run(&file, &dir_name, |_| colonav::datagen::DatasetWriter::open(&set, header.clone()).map(drop).map_err(err_string));
}

#[test]
fn the_png_crc_is_the_standard_one() {
    // Every PNG ends in the same IEND chunk: CRC AE 42 60 82.
    assert_eq!(crc32(b"IEND"), 0xAE42_6082);
    let mut png = b"\x89PNG\r\n\x1a\n\0\0\0\0IEND\0\0\0\0".to_vec();
    fix_png_crcs(&mut png);
    assert_eq!(&png[16..], &[0xAE, 0x42, 0x60, 0x82]);
}
