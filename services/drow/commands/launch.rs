//! `drow launch --config config/launch/NAME.toml`: start the service set and supervise it.

use anyhow::bail;
use drow_service::launch::{check_binaries, plan, sibling_dir, supervise, CpuLatencyArgs, LaunchConfig, StartWhen};
use std::path::PathBuf;

/// Start the DROW services of a launch config as child processes, restart the ones that die
/// and stop them all on SIGINT/SIGTERM.
#[derive(clap::Args)]
pub struct Args {
    /// Launch config (TOML), e.g. config/launch/drow-s300.toml.
    #[arg(long)]
    config: PathBuf,
    /// Directory of the service binaries (default: next to this `drow`).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Print the command lines and exit without starting anything.
    #[arg(long)]
    dry_run: bool,
    /// Low-latency wait of every stage's inputs, us (overrides the config's spin_us).
    #[arg(long, value_name = "US")]
    spin_us: Option<u64>,
    #[command(flatten)]
    cpu_latency: CpuLatencyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut config = LaunchConfig::load(&args.config)?;
    if let Some(us) = args.spin_us {
        config.spin_us = us;
    }
    args.cpu_latency.apply(&mut config);
    let bin_dir = match args.bin_dir {
        Some(d) => d,
        None => sibling_dir()?,
    };
    drow_ipc::transport::install_signal_handler();
    let plans = plan(&config, &args.config, &bin_dir)?;
    if args.dry_run {
        for p in &plans {
            let when = match p.start {
                StartWhen::AtOnce => "",
                StartWhen::WhenReady => " (once the others are ready)",
            };
            drow_ipc::logging::print_line(&format!("{}{when}: {}", p.label, p.command_line()));
        }
    }
    check_binaries(&plans, &args.config)?;
    if args.dry_run {
        return Ok(());
    }
    let _cpu_latency = config.hold_cpu_latency()?;
    let summary = supervise(plans, &config.restart, config.timeouts(), drow_ipc::transport::shutdown_requested)?;
    for (label, restarts, exit) in &summary.processes {
        drow_ipc::logging::eprint_line(&format!("drow launch: {label}: {} restart(s), last exit: {}", restarts, exit.as_deref().unwrap_or("still running")));
    }
    if summary.failed {
        bail!("a stage failed and was not restarted");
    }
    Ok(())
}
