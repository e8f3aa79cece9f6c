//! `drow record`: record a running set's scans, detections, tracks, transforms and latency to an
//! MCAP file (the viewer's channels, `drow_io::recording`), readable by Foxglove, by the `mcap`
//! Python package, by `scan-ingest --kind mcap` (replay) and `drow eval --detections RUN.mcap`.

use drow_ipc::transport::{install_signal_handler, shutdown_requested};
use drow_service::listen::{ListenArgs, Listener};
use drow_view::sinks;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    listen: ListenArgs,
    /// The MCAP file to write (a new file: an existing one is not overwritten).
    #[arg(long, value_name = "RUN.mcap")]
    out: PathBuf,
    /// How long to record, seconds [default: until Ctrl-C].
    #[arg(long)]
    duration: Option<f64>,
    /// Stop when the set's streams end (a lossless replay: scans, detections and tracks each
    /// send their end of stream).
    #[arg(long)]
    until_end: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let duration = match args.duration {
        Some(d) if d.is_finite() && d > 0.0 => Some(Duration::from_secs_f64(d)),
        Some(d) => anyhow::bail!("--duration {d}: need seconds > 0"),
        None => None,
    };
    install_signal_handler();
    let ctx = foxglove::Context::new();
    let mut bridge = drow_view::bridge::Bridge::for_args(&ctx, &args.listen);
    let listener = Listener::start(&args.listen.sources())?;
    let recording = sinks::mcap(&ctx, &args.out)?;
    eprintln!("drow record: drow/{}/* -> {}{}", args.listen.prefix, args.out.display(), match (args.until_end, duration) {
        (true, _) => " until the streams end",
        (false, None) => " until Ctrl-C",
        (false, Some(_)) => "",
    });
    let ended = listener.pump_for(|obs| bridge.log(obs), duration, args.until_end, shutdown_requested);
    listener.stop()?;
    sinks::close_mcap(recording, &args.out)?;
    let logged = bridge.logged();
    anyhow::ensure!(
        logged.scans + logged.detections + logged.tracks > 0,
        "{}: nothing arrived on drow/{}/* (an empty recording was written): is the set running, with this prefix and mode?",
        args.out.display(),
        args.listen.prefix
    );
    println!("drow record: {}: {logged}{}", args.out.display(), if ended { " (the streams ended)" } else { "" });
    Ok(())
}
