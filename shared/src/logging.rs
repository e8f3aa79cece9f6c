//! The one logging setup of every DROW binary: `tracing` to stderr, filtered by `DROW_LOG`
//! (same syntax as `RUST_LOG`, e.g. `DROW_LOG=debug` or `DROW_LOG=info,drow::stages=debug`),
//! default `info,ort=warn` (ONNX Runtime's session chatter stays quiet).

/// Default filter when `DROW_LOG` is unset or invalid.
pub const DEFAULT_FILTER: &str = "info,ort=warn";

/// Installs the stderr subscriber. Calling it twice (e.g. from tests) is harmless.
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("DROW_LOG").unwrap_or_else(|_| DEFAULT_FILTER.into());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colours only on a terminal: launcher-forwarded and captured logs stay plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// The exit of a binary: success, or the error (with its causes) on one stderr line
/// `BINARY: error: ...` and a failure code — never a panic trace.
pub fn exit<E: std::fmt::Display>(binary: &str, result: Result<(), E>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{binary}: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
