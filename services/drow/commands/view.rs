//! `drow view`: the built-in page (one self-contained HTML file) that draws a running set's scan,
//! detections and tracks live, for machines without Foxglove. It runs the viewer itself (the
//! `viewer` service's Foxglove WebSocket server, which Foxglove can open too) unless `--attach`
//! points it at a viewer that already runs.

use drow_ipc::transport::{install_signal_handler, shutdown_requested, sleep_unless_shutdown};
use drow_service::listen::{ListenArgs, Listener};
use drow_view::page::PageServer;
use drow_view::sinks;
use std::time::Duration;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    listen: ListenArgs,
    /// Where to serve the page (0.0.0.0:8080 lets other machines open it).
    #[arg(long, value_name = "HOST:PORT", default_value = "127.0.0.1:8080")]
    page: String,
    /// The viewer's Foxglove WebSocket server: started here, or with --attach the running one's.
    #[arg(long, value_name = "HOST:PORT", default_value = sinks::DEFAULT_WS)]
    ws: String,
    /// Serve the page only, for a `viewer` service that already runs at --ws.
    #[arg(long)]
    attach: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    install_signal_handler();
    if args.attach {
        let port = args.ws.rsplit_once(':').and_then(|(_, p)| p.parse::<u16>().ok());
        let Some(port) = port else { anyhow::bail!("--ws {:?} is not HOST:PORT", args.ws) };
        let page = PageServer::start(&args.page, port)?;
        println!("drow view: open {} (the viewer at {})", page.url, args.ws);
        while sleep_unless_shutdown(Duration::from_millis(200)) {}
        return Ok(());
    }
    let viewer = Viewer::start(&args.listen, &args.ws, &args.page)?;
    println!("drow view: open {} (Foxglove: {})", viewer.page.url, viewer.ws_url);
    viewer.run(shutdown_requested)
}

/// The viewer in this process: listener, bridge, WebSocket server and page (`drow view`, and
/// `drow demo --view`, which feeds the bridge from its own collectors).
pub struct Viewer {
    /// The channels' context: dropping it would disconnect them from the server.
    _ctx: std::sync::Arc<foxglove::Context>,
    pub bridge: drow_view::bridge::Bridge,
    pub server: foxglove::WebSocketServerHandle,
    pub ws_url: String,
    pub page: PageServer,
    listen: ListenArgs,
}

impl Viewer {
    /// Starts the WebSocket server on `ws` and the page on `page`.
    pub fn start(listen: &ListenArgs, ws: &str, page: &str) -> anyhow::Result<Self> {
        let ctx = foxglove::Context::new();
        let bridge = drow_view::bridge::Bridge::for_args(&ctx, listen);
        let server = sinks::websocket(&ctx, ws)?;
        let ws_url = sinks::ws_url(&server, ws);
        let page = PageServer::start(page, server.port())?;
        Ok(Viewer { _ctx: ctx, bridge, server, ws_url, page, listen: listen.clone() })
    }

    /// Listens to the set and serves until `stop`.
    pub fn run(mut self, stop: impl Fn() -> bool) -> anyhow::Result<()> {
        let listener = Listener::start(&self.listen.sources())?;
        let bridge = &mut self.bridge;
        listener.pump(|obs| bridge.log(obs), stop);
        listener.stop()?;
        self.stop();
        Ok(())
    }

    /// Stops the servers.
    pub fn stop(self) {
        drop(self.page);
        self.server.stop().wait_blocking();
    }
}
