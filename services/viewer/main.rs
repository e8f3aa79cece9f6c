//! `viewer`: a sink of the DROW set for people. Subscribes to a scanner's scans and detections
//! and its tracker's tracks and serves them live over Foxglove's WebSocket protocol (open
//! Foxglove, "Open connection", `ws://HOST:8765`; or `drow view`'s page), optionally recording
//! the same channels to MCAP. The channels are listed in `drow_io::recording`.
//!
//! `viewer --prefix demo` (Foxglove WebSocket on 127.0.0.1:8765)
//! `viewer --prefix front --mount 0.3,0,0 --ws 0.0.0.0:8765 --page 0.0.0.0:8080` (other machines too, with the page)
//! `viewer --prefix front --record run.mcap`
//!
//! Exits on SIGINT/SIGTERM, printing what it sent.

use clap::Parser;
use drow_ipc::transport::{install_signal_handler, shutdown_requested};
use drow_service::listen::{ListenArgs, Listener};
use drow_view::page::PageServer;
use drow_view::sinks;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "viewer", version, about = "Scans, detections, tracks and latency of a running set over Foxglove's WebSocket protocol (and to MCAP)")]
struct Args {
    #[command(flatten)]
    listen: ListenArgs,
    /// The Foxglove WebSocket server's address (0.0.0.0:8765 lets other machines connect).
    #[arg(long, value_name = "HOST:PORT", default_value = sinks::DEFAULT_WS)]
    ws: String,
    /// Also record the channels to this new MCAP file.
    #[arg(long, value_name = "RUN.mcap")]
    record: Option<PathBuf>,
    /// Also serve `drow view`'s page here.
    #[arg(long, value_name = "HOST:PORT")]
    page: Option<String>,
}

fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    install_signal_handler();
    let ctx = foxglove::Context::new();
    let mut bridge = drow_view::bridge::Bridge::for_args(&ctx, &args.listen);
    let recording = args.record.as_deref().map(|p| sinks::mcap(&ctx, p)).transpose()?;
    let server = sinks::websocket(&ctx, &args.ws)?;
    let url = sinks::ws_url(&server, &args.ws);
    let page = args.page.as_deref().map(|listen| PageServer::start(listen, server.port())).transpose()?;
    let listener = Listener::start(&args.listen.sources())?;
    tracing::info!("drow/{}/* -> {url}", args.listen.prefix);
    drow_ipc::logging::eprint_line(&format!(
        "viewer: {url} (Foxglove: Open connection, Foxglove WebSocket){}",
        page.as_ref().map(|p| format!("; page {}", p.url)).unwrap_or_default()
    ));
    Ok(move || {
        // The channels' context: dropped, it would disconnect them from the sinks.
        let _ctx = ctx;
        listener.pump(|obs| bridge.log(obs), shutdown_requested);
        listener.stop()?;
        drop(page);
        server.stop().wait_blocking();
        if let (Some(handle), Some(path)) = (recording, &args.record) {
            sinks::close_mcap(handle, path)?;
        }
        drow_ipc::logging::eprint_line(&format!("viewer: sent {}", bridge.logged()));
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("viewer", || setup(args))
}
