//! `colonav bench CONFIG --soak-minutes T`: a long run of the actor runtime
//! (2 env actor processes) with faults, then a check of what it left:
//!
//! 1. the supervisor `SIGKILL`s an env actor process every
//!    `--soak-kill-every-s` (default 300 s, in turn) and sends the run
//!    `SIGUSR1` — a checkpoint at the next rollout — every
//!    `--soak-checkpoint-every-s` (default 60 s); both are logged to
//!    `faults.csv`; the run drains (checkpoint, stop) after `T` minutes;
//! 2. memory of the supervisor process and of the env actor processes
//!    every 10 s to `memory.csv`, plotted as `memory.png`; flat means the
//!    median of the last 5 minutes is within 10 % + 16 MiB of minutes 5–10;
//! 3. checks: every update appears once in `metrics.csv` (none lost to a
//!    restart), every checkpoint kept passes `inspect`, `run.mcap` is
//!    complete and every message decodes; the outcome goes to
//!    `summary.txt` and stdout, and a failed check fails the command.

use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use colonav::checkpoint::{CheckpointDir, write_atomic};
use colonav::config::{ExperimentConfig, Isolation};
use colonav::nav::OBS_DIM;
use colonav::ppo::PpoLearner;
use colonav::train::{ACT_DIM, derive_seed};
use plotters::prelude::*;

use crate::runtime::RunPlan;
use crate::runtime::mcap_log;
use crate::runtime::supervisor::{self, Chaos, RunStart, SupervisorOptions};

/// How to soak.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// Length of the run, minutes.
    pub minutes: f64,
    /// Run directory (emptied first).
    pub dir: PathBuf,
    /// Envs per env actor.
    pub envs_per_actor: usize,
    /// Kill an env actor this often.
    pub kill_every: Option<Duration>,
    /// Ask for a checkpoint (SIGUSR1) this often.
    pub checkpoint_every: Option<Duration>,
}

/// Runs the soak and its checks; see the module docs.
pub fn run(base: &ExperimentConfig, o: &SoakOptions) -> anyhow::Result<()> {
    let mut cfg = base.clone();
    cfg.runtime.env_actors = 2;
    cfg.runtime.isolation = Isolation::Process;
    cfg.train.envs = 2 * o.envs_per_actor;
    // A restart per kill; never the reason the run stops (1000 is the config's maximum).
    cfg.runtime.max_restarts = 1000;
    super::bench::fix_minibatch(&mut cfg);
    let dir = &o.dir;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    write_atomic(&dir.join("config.toml"), cfg.to_toml_string().as_bytes())?;
    // Keep every checkpoint: each is checked at the end.
    let ckpts = CheckpointDir::new(dir.join("checkpoints"), usize::MAX)?;
    let learner = PpoLearner::new(&cfg.ppo, OBS_DIM, ACT_DIM, cfg.train.envs, derive_seed(cfg.seed, "learner", 0))?;
    let plan = RunPlan::new(cfg, dir.to_path_buf(), 0, u64::MAX / 2);
    let mem = dir.join("memory.csv");
    std::fs::write(&mem, "seconds,supervisor_rss_mib,env_actors_rss_mib\n")?;
    let faults = dir.join("faults.csv");
    std::fs::write(&faults, "seconds,event,detail\n")?;
    let opts = SupervisorOptions {
        quiet: true,
        stop_after: Some(Duration::from_secs_f64(o.minutes * 60.0)),
        memory_log: Some(mem.clone()),
        chaos: Some(Chaos { kill_env_every: o.kill_every, usr1_every: o.checkpoint_every, log: Some(faults.clone()) }),
        ..Default::default()
    };
    let load = |when: &str| format!("load average at {when}: {}", std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim());
    let load_start = load("start");
    let start = RunStart { learner, counters: Default::default(), recent: Default::default(), snapshots: None };
    let s = supervisor::run(plan, start, ckpts.clone(), opts)?;
    let load_end = load("end");

    let mut lines = vec![
        format!("commit {}, {}; {load_end}", super::train::current_commit(), load_start),
        format!(
            "soak: {:.1} min, {} updates, {} env steps, {:.0} steps/s; env actor restarts {}",
            s.wall_s / 60.0,
            s.outcome.updates,
            s.outcome.counters.env_steps,
            s.log.sps,
            s.restarts
        ),
    ];
    let mut failed = Vec::new();

    // Faults.
    let fault_text = std::fs::read_to_string(&faults)?;
    let kills = fault_text.lines().filter(|l| l.contains(",kill_env_actor,")).count();
    let usr1 = fault_text.lines().filter(|l| l.contains(",sigusr1,")).count();
    lines.push(format!("faults: {kills} env actors killed (SIGKILL), {usr1} SIGUSR1 checkpoints requested"));
    if (s.restarts as usize) < kills {
        failed.push(format!("{kills} kills but {} restarts", s.restarts));
    }

    // Every update once.
    let csv = std::fs::read_to_string(dir.join("metrics.csv"))?;
    let updates: Vec<u64> = csv.lines().skip(1).filter_map(|l| l.split(',').next()?.parse().ok()).collect();
    let contiguous = updates.iter().copied().eq(1..=s.outcome.updates);
    lines.push(format!("metrics.csv: {} rows, updates 1..={} each once: {}", updates.len(), s.outcome.updates, yes(contiguous)));
    if !contiguous {
        failed.push("metrics.csv does not hold every update exactly once".into());
    }

    // Every checkpoint passes inspect.
    let list = ckpts.list()?;
    let bad: Vec<String> = list.iter().filter_map(|(_, p)| colonav::checkpoint::inspect(p).err().map(|e| e.to_string())).collect();
    lines.push(format!("checkpoints: {} kept, all pass inspect: {}", list.len(), yes(bad.is_empty())));
    failed.extend(bad);
    if list.len() < usr1 {
        failed.push(format!("{usr1} checkpoints requested, {} written", list.len()));
    }

    // The MCAP log is complete and every message decodes.
    let log = dir.join("run.mcap");
    let complete = mcap_log::is_complete(&log)?;
    let mut messages = 0u64;
    for m in mcap::io::MessageReader::new(BufReader::new(std::fs::File::open(&log)?)) {
        match m {
            Ok(m) => {
                serde_json::from_slice::<serde_json::Value>(&m.data).with_context(|| format!("{}: message {messages} is not JSON", log.display()))?;
                messages += 1;
            }
            Err(e) => {
                failed.push(format!("{}: message {messages}: {e}", log.display()));
                break;
            }
        }
    }
    let mb = std::fs::metadata(&log)?.len() as f64 / 1e6;
    lines.push(format!("run.mcap: {mb:.1} MB, complete (indexed): {}, {messages} messages decode", yes(complete)));
    if !complete {
        failed.push("run.mcap is not complete".into());
    }

    // Memory: the last 5 minutes against the 5 after warm-up.
    // `memory.csv` rows: seconds, supervisor MiB, env actors MiB.
    let rows = super::report::read_xyz(&mem)?;
    plot_memory(&dir.join("memory.png"), &rows, &fault_text)?;
    for (k, who) in [(1, "supervisor"), (2, "env actors")] {
        let window = |from: f64, to: f64| -> Vec<f64> { rows.iter().filter(|r| r[0] >= from && r[0] < to).map(|r| r[k]).collect() };
        let end = rows.last().map_or(0.0, |r| r[0]);
        let (early, late) = (window(300.0, 600.0), window(end - 300.0, end + 1.0));
        if let (Some(e), Some(l)) = (median(&early), median(&late)) {
            // Flat: the last 5 minutes' median within 10 % + 16 MiB of minutes 5–10's.
            let flat = l <= 1.1 * e + 16.0;
            lines.push(format!("memory, {who}: median {e:.1} MiB in minutes 5–10, {l:.1} MiB in the last 5 ({:+.1} MiB), flat: {}", l - e, yes(flat)));
            if !flat {
                failed.push(format!("memory of the {who} grew from {e:.1} to {l:.1} MiB"));
            }
        }
    }
    lines.push(format!("files: {}", ["memory.csv", "memory.png", "faults.csv", "metrics.csv", "summary.txt"].join(", ")));
    let text = lines.join("\n") + "\n";
    write_atomic(&dir.join("summary.txt"), text.as_bytes())?;
    super::write_stdout(&text)?;
    if !failed.is_empty() {
        bail!("soak checks failed: {}", failed.join("; "));
    }
    Ok(())
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "NO" }
}

fn median(v: &[f64]) -> Option<f64> {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    (!v.is_empty()).then(|| v[v.len() / 2])
}

/// The memory curves against minutes, with the env actor kills marked.
fn plot_memory(path: &Path, rows: &[[f64; 3]], faults: &str) -> anyhow::Result<()> {
    use super::report::pe;
    super::report::load_font(None)?;
    let (w, h) = (1000u32, 520u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let x_max = rows.last().map_or(1.0, |r| r[0] / 60.0).max(1.0);
    let y_max = rows.iter().map(|r| r[1].max(r[2])).fold(10.0, f64::max) * 1.15;
    let kills: Vec<f64> = faults
        .lines()
        .filter(|l| l.contains(",kill_env_actor,"))
        .filter_map(|l| l.split(',').next()?.parse::<f64>().ok())
        .map(|s| s / 60.0)
        .collect();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Soak: resident memory over the run", ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .right_y_label_area_size(10)
            .build_cartesian_2d(0f64..x_max, 0f64..y_max)
            .map_err(pe)?;
        chart.configure_mesh().x_desc("minutes").y_desc("RSS, MiB").label_style(("sans-serif", 14)).draw().map_err(pe)?;
        let grey = RGBColor(150, 150, 150);
        for (i, &k) in kills.iter().enumerate() {
            let s = chart.draw_series(std::iter::once(PathElement::new(vec![(k, 0.0), (k, y_max)], grey.stroke_width(1)))).map_err(pe)?;
            if i == 0 {
                s.label("env actor killed (SIGKILL)").legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2)));
            }
        }
        for (k, label, color) in [(1, "supervisor (inference, learner, logger)", RGBColor(31, 119, 180)), (2, "env actor processes (sum)", RGBColor(214, 39, 40))] {
            chart
                .draw_series(LineSeries::new(rows.iter().map(|r| (r[0] / 60.0, r[k])), color.stroke_width(2)))
                .map_err(pe)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(pe)?;
        root.present().map_err(pe)?;
    }
    super::report::save_png(path, &buf, w, h)
}
