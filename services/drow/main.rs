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
}

#[derive(Subcommand)]
enum Command {
    /// List the built-in sensor profiles.
    Sensors(commands::sensors::Args),
    /// Start and supervise the service set of a launch config.
    Launch(commands::launch::Args),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_env("DROW_LOG").unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result: anyhow::Result<()> = match cli.command {
        Command::Sensors(a) => commands::sensors::run(a),
        Command::Launch(a) => commands::launch::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One clear line (with its causes), never a panic trace.
            eprintln!("drow: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
