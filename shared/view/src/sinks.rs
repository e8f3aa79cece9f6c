//! Where a bridge's context sends its frames: Foxglove's live WebSocket server and MCAP files.

use drow_core::error::{Error, Result};
use foxglove::{Context, McapWriterHandle, WebSocketServerHandle};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

/// The default address of the viewer's WebSocket server (Foxglove's own default port).
pub const DEFAULT_WS: &str = "127.0.0.1:8765";

/// Starts Foxglove's WebSocket server on `listen` (`HOST:PORT`; port 0 picks a free one) for
/// `ctx`'s channels.
pub fn websocket(ctx: &Arc<Context>, listen: &str) -> Result<WebSocketServerHandle> {
    let bad = || Error::Invalid(format!("--ws {listen:?} is not HOST:PORT (e.g. {DEFAULT_WS}, or 0.0.0.0:8765 for other machines)"));
    let (host, port) = listen.rsplit_once(':').ok_or_else(bad)?;
    let port: u16 = port.parse().map_err(|_| bad())?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(bad());
    }
    ctx.websocket_server()
        .name("drow")
        .bind(host, port)
        .start_blocking()
        .map_err(|e| Error::Invalid(format!("cannot start the WebSocket server on {listen}: {e}")))
}

/// The URL a client on this machine connects to.
pub fn ws_url(server: &WebSocketServerHandle, listen: &str) -> String {
    let host = listen.rsplit_once(':').map_or("127.0.0.1", |(h, _)| h);
    let host = if host == "0.0.0.0" || host == "[::]" { "127.0.0.1" } else { host };
    format!("ws://{host}:{}", server.port())
}

/// Starts recording `ctx`'s channels to a new MCAP file (zstd chunks); an existing file is not
/// overwritten.
pub fn mcap(ctx: &Arc<Context>, path: &Path) -> Result<McapWriterHandle<BufWriter<File>>> {
    ctx.mcap_writer().create_new_buffered_file(path).map_err(|e| match e {
        foxglove::FoxgloveError::IoError(io) if io.kind() == std::io::ErrorKind::AlreadyExists => {
            Error::Invalid(format!("{}: exists already; record to a new file", path.display()))
        }
        e => Error::Invalid(format!("{}: cannot start the recording: {e}", path.display())),
    })
}

/// Ends a recording, flushing it; an error names the file.
pub fn close_mcap(handle: McapWriterHandle<BufWriter<File>>, path: &Path) -> Result<()> {
    use std::io::Write;
    let mut w = handle.close().map_err(|e| Error::Invalid(format!("{}: the recording could not be finished: {e}", path.display())))?;
    w.flush().map_err(|e| Error::io(path, e))
}
