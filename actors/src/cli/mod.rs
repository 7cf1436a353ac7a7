//! Subcommands of `colonav`. Each module turns its arguments into a validated
//! configuration in one step and calls the domain library to do the work.

/// `println!` for a command's own output, through [`write_stdout`]: a reader
/// that has gone (`| head`) drops the text instead of panicking, any other
/// write error returns from the enclosing function (which returns
/// `anyhow::Result`).
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(&format!("{}\n", format_args!($($arg)*)))?
    };
}

mod actor;
mod bench;
mod bench_depth;
mod bench_ppo;
mod colon;
mod datagen;
mod depth;
mod eval;
mod inspect;
mod log_recover;
mod model;
mod render;
mod report;
mod rollout_host;
mod soak;
mod sweep;
mod sweep_claim;
mod train;

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use colonav::config::{ExperimentConfig, Override};

/// Vision-based RL navigation for a follow-the-leader endoscope robot in a simulated colon.
#[derive(Debug, Parser)]
#[command(name = "colonav", version, about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Generate a synthetic RGB + depth data set from randomised views of a colon model.
    Datagen(datagen::DatagenArgs),
    /// Run one image through a DepthColNet / Depth Anything V2 checkpoint and write the depth as .npy.
    DepthPredict(depth::PredictArgs),
    /// Train DepthColNet (or the synthetic foundation) on `colonav datagen` sets.
    DepthTrain(depth::TrainArgs),
    /// Depth metrics (Abs.Rel, Sq.Rel, RMSE, RMSE log, δ1–3; median scaling) on held-out sets.
    DepthEval(depth::EvalArgs),
    /// Render one view (RGB and depth side by side) to a PNG file.
    Render(render::RenderArgs),
    /// Train the navigation policy with PPO.
    Train(train::TrainArgs),
    /// Evaluate a trained policy with the paper's metrics (D_geo, S_nav, J).
    Eval(eval::EvalArgs),
    /// Show what a checkpoint holds (format, counters, hashes).
    Inspect(inspect::InspectArgs),
    /// Rewrite the MCAP logs of a run that stopped without closing them
    /// (crash, kill -9, full disk) into complete, indexed files.
    LogRecover(log_recover::LogRecoverArgs),
    /// Show what a colon model is (length, radius, triangles, bounding box) and
    /// write a top-down PNG of its mesh and centerline.
    InspectModel(model::InspectModelArgs),
    /// Write a colon model's wall mesh to an OBJ, STL or PLY file.
    ExportModel(model::ExportModelArgs),
    /// Measure the runtime: bare simulator loop, synchronous trainer, actor
    /// pipeline with 1 and 2 env actors (threads, processes, crossbeam).
    Bench(bench::BenchArgs),
    /// DepthColNet inference throughput: the burn reference against the
    /// engine (f32, bf16, int16, int8) on 64×64 frames, batch split over threads.
    BenchDepth(bench_depth::BenchDepthArgs),
    /// One env actor process of a running `colonav train` (started by its supervisor).
    #[command(hide = true)]
    ActorEnv(actor::ActorEnvArgs),
    /// Run env actors of a `colonav train --listen` run on this machine (a rollout host).
    RolloutHost(rollout_host::RolloutHostArgs),
    /// Train and evaluate a grid of variants × seeds (resumable, one CSV row per cell).
    Sweep(sweep::SweepArgs),
    /// Tables (mean ± std) and PNG plots of a sweep's results.
    Report(report::ReportArgs),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Datagen(a) => datagen::run(a),
        Command::DepthPredict(a) => depth::predict(a),
        Command::DepthTrain(a) => depth::train(a),
        Command::DepthEval(a) => depth::eval(a),
        Command::Render(a) => render::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::LogRecover(a) => log_recover::run(a),
        Command::InspectModel(a) => model::inspect(a),
        Command::ExportModel(a) => model::export(a),
        Command::ActorEnv(a) => actor::run(a),
        Command::Bench(a) => bench::run(a),
        Command::BenchDepth(a) => bench_depth::run(a),
        Command::RolloutHost(a) => rollout_host::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Report(a) => report::run(a),
    }
}

/// `/proc/loadavg`'s 1, 5 and 15-minute load averages (`"?"` where unreadable),
/// printed beside every benchmark figure.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

/// `--set KEY=VALUE`, repeatable: config overrides applied to the TOML
/// before validation (`colonav::config::overrides`).
#[derive(Debug, Clone, Default, Args)]
pub struct SetArgs {
    /// Override a config value before validation, e.g. `--set ppo.gamma=0.98`
    /// or `--set colon.model=c1` (repeatable; the value is TOML, or a bare
    /// string). Errors name the dotted field as for the same value in the file.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_override)]
    pub set: Vec<Override>,
}

fn parse_override(s: &str) -> Result<Override, String> {
    s.parse()
}

/// The experiment config: the file if given, else the defaults, with the
/// `--set` overrides applied; validated.
fn load_config(path: Option<&Path>, sets: &[Override]) -> anyhow::Result<ExperimentConfig> {
    match path {
        Some(p) => Ok(ExperimentConfig::load_with(p, sets)?),
        None => Ok(ExperimentConfig::from_toml_str_with("", Path::new("(default config)"), sets)?),
    }
}

/// Applies command-line overrides of the camera resolution, validating the result.
fn override_resolution(cfg: &mut ExperimentConfig, width: Option<u32>, height: Option<u32>) -> anyhow::Result<()> {
    if let Some(w) = width {
        cfg.camera.width = w;
    }
    if let Some(h) = height {
        cfg.camera.height = h;
    }
    validate_flags(cfg)
}

/// Validates a config after command-line flags changed it (re-deriving
/// `ppo.num_minibatches`' minibatch size first).
fn validate_flags(cfg: &mut ExperimentConfig) -> anyhow::Result<()> {
    cfg.resolve_minibatch();
    cfg.validate().map_err(|(field, msg)| anyhow::anyhow!("command-line override: field `{field}`: {msg}"))
}

/// Creates the parent directory of an output file.
fn ensure_parent(path: &Path) -> anyhow::Result<PathBuf> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create directory {}", parent.display()))?;
    }
    Ok(path.to_path_buf())
}

/// Writes `text` to stdout: the one writer of the listings a user pipes into
/// another program (`sweep --list`, `inspect`, `eval`'s summary, and every
/// command's tables and messages through `outln!`). A reader
/// that has gone (`EPIPE`, e.g. `| head`) is not an error — `println!` would
/// panic on it — and any other write error names stdout.
pub(crate) fn write_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e).context("writing to stdout"),
        _ => Ok(()),
    }
}
