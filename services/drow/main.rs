//! `drow`: the command-line front door — offline tools over the shared library, and
//! (later) the launcher of the service set.
//!
//! Each subcommand lives in its own file under `commands/`; this file only dispatches.

mod commands;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "drow", version, about = "DROW3 person, wheelchair and walker detection in 2D laser scans")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Show ONNX Runtime a smaller CPU than this one, for this command and every service it
    /// starts: x86-64-v3 (AVX2 without AVX-512 or VNNI), x86-64-v3+avxvnni, x86-64-v4 (AVX-512
    /// without VNNI). The same as DROW_CPU_LEVEL=LEVEL in the environment (README, "Speed").
    #[arg(long, global = true, value_name = "LEVEL", value_parser = cpu_level)]
    cpu_level: Option<drow_runtime::cpu_level::CpuLevel>,
}

fn cpu_level(value: &str) -> Result<drow_runtime::cpu_level::CpuLevel, String> {
    drow_runtime::cpu_level::CpuLevel::parse(value).map_err(|_| "expected x86-64-v3, x86-64-v3+avxvnni or x86-64-v4".to_string())
}

#[derive(Subcommand)]
enum Command {
    /// List the built-in sensor profiles.
    Sensors(commands::sensors::Args),
    /// Write the temporal cutouts (network input) of one scan of a recording as .npy.
    Cutouts(commands::cutouts::Args),
    /// Training data: export shards of Rust-built cutouts and vote targets.
    Dataset(commands::dataset::Args),
    /// Run a model over recordings (cutouts -> ONNX Runtime -> voting), writing JSON lines.
    Detect(commands::detect::Args),
    /// Score detections against labelled sequences: per-class and agnostic AUC, peak-F1, EER.
    Eval(commands::eval::Args),
    /// Track detections of every frame over time (identities, velocities); tracks as detections.
    Track(commands::track::Args),
    /// Tune a model's voting parameters on validation data and write them into its metadata.
    TuneVoting(commands::tune_voting::Args),
    /// Fine-tune a model to a site from its unlabelled recordings (scenery and movers as
    /// pseudo-labels) and optional hand labels.
    Adapt(commands::adapt::Args),
    /// Choose a model's beam gate (which beams the network evaluates) on validation data and write it into its metadata.
    TuneGate(commands::tune_gate::Args),
    /// Simulate DROW datasets (or print a dataset's statistics with --stats).
    Sim(commands::sim::Args),
    /// Draw a frame (PNG) or frames (animated GIF): scan, labels, detections, tracks.
    Render(commands::render::Args),
    /// Start and supervise the service set of a launch config.
    Launch(commands::launch::Args),
    /// Run the whole service set on the live simulator and the shipped model, printing detections and tracks.
    Demo(commands::demo::Args),
    /// Measure a running service set: per stage and end to end latency, throughput, drops.
    Profile(commands::profile::Args),
    /// Time every shipped model (fp32, int8) at 1 and 2 threads on the same simulated scans.
    Bench(commands::bench::Args),
    /// Run the whole set in real time for a while; fail if memory, descriptors or latency grow.
    Soak(commands::soak::Args),
    /// Record a running set's scans, detections, tracks and latency to MCAP (Foxglove's format).
    Record(commands::record::Args),
    /// Open a running set in the browser: the built-in live page (and a Foxglove WebSocket).
    View(commands::view::Args),
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let cli = Cli::parse();
    if let Some(level) = cli.cpu_level {
        // Before any thread: ONNX Runtime reads it where it is loaded, the services inherit it.
        std::env::set_var(drow_runtime::cpu_level::ENV_VAR, level.name());
    }
    // The long-running commands handle a closed output themselves (they must stop their
    // services cleanly); every other command ends silently when its reader goes away.
    if !matches!(cli.command, Command::Launch(_) | Command::Demo(_) | Command::Soak(_) | Command::View(_) | Command::Record(_)) {
        drow_ipc::logging::default_sigpipe();
    }
    let result: anyhow::Result<()> = match cli.command {
        Command::Sensors(a) => commands::sensors::run(a),
        Command::Cutouts(a) => commands::cutouts::run(a),
        Command::Dataset(a) => commands::dataset::run(a),
        Command::Detect(a) => commands::detect::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Track(a) => commands::track::run(a),
        Command::TuneVoting(a) => commands::tune_voting::run(a),
        Command::Adapt(a) => commands::adapt::run(a),
        Command::TuneGate(a) => commands::tune_gate::run(a),
        Command::Sim(a) => commands::sim::run(a),
        Command::Render(a) => commands::render::run(a),
        Command::Launch(a) => commands::launch::run(a),
        Command::Demo(a) => commands::demo::run(a),
        Command::Profile(a) => commands::profile::run(a),
        Command::Bench(a) => commands::bench::run(a),
        Command::Soak(a) => commands::soak::run(a),
        Command::Record(a) => commands::record::run(a),
        Command::View(a) => commands::view::run(a),
    };
    // One clear line (with its causes), never a panic trace.
    drow_ipc::logging::exit("drow", result)
}
