//! The one logging setup of every DROW binary: `tracing` to stderr, filtered by `DROW_LOG`
//! (same syntax as `RUST_LOG`, e.g. `DROW_LOG=debug` or `DROW_LOG=info,drow_service::stages=debug`),
//! default `info,ort=warn,rustdds=warn,ros2_client=warn` (ONNX Runtime's session and DDS's
//! discovery chatter stay quiet).

/// Default filter when `DROW_LOG` is unset or invalid.
pub const DEFAULT_FILTER: &str = "info,ort=warn,rustdds=warn,ros2_client=warn";

/// Installs the stderr subscriber. Calling it twice (e.g. from tests) is harmless.
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("DROW_LOG").unwrap_or_else(|_| DEFAULT_FILTER.into());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colours only on a terminal: launcher-forwarded and captured logs stay plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        // tracing reports a failed write with `eprintln!`, which panics on a closed stderr
        // (`drow launch ... 2>&1 | head`): a log line that cannot be written is dropped instead.
        .log_internal_errors(false)
        .try_init();
}

/// Writes one line to stdout, dropping it when stdout is closed (a consumer such as `| head`
/// went away): a service's exit summary must not turn a clean stop into a panic.
/// Returns false when the line could not be written.
pub fn print_line(line: &str) -> bool {
    use std::io::Write;
    writeln!(std::io::stdout().lock(), "{line}").is_ok()
}

/// [`print_line`] for stderr.
pub fn eprint_line(line: &str) -> bool {
    use std::io::Write;
    writeln!(std::io::stderr().lock(), "{line}").is_ok()
}

/// A stage's one-line exit summary: on stdout, or on stderr when the stage's JSON lines go to
/// stdout (`--jsonl -`) and must stay machine-readable.
pub fn print_summary(summary: &str, data_on_stdout: bool) {
    if data_on_stdout {
        eprint_line(summary);
    } else {
        print_line(summary);
    }
}

/// Restores the default action of SIGPIPE, which Rust's runtime ignores: a one-shot command
/// whose reader went away (`drow sensors | head -1`) then ends as `cat` does, silently, instead
/// of panicking in `println!`. Not for long-running commands that must outlive their readers
/// (`drow launch`, `drow demo`).
pub fn default_sigpipe() {
    // SAFETY: signal(2) with SIG_DFL, before any thread that writes to a pipe starts.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
}

/// The exit of a binary: success, or the error (with its causes) on one stderr line
/// `BINARY: error: ...` and a failure code — never a panic trace.
pub fn exit<E: std::fmt::Display>(binary: &str, result: Result<(), E>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => fail(binary, e, std::process::ExitCode::FAILURE),
    }
}

/// The exit status of a service that failed before it could handle a frame (its model, its
/// library, its services could not be opened): sysexits' `EX_CONFIG`. The launcher restarts a
/// stage that exits so only while the error changes; the same error again stops the set.
pub const EXIT_STARTUP: u8 = 78;

/// The life of a service: `setup` opens what it needs (the model, the ports, the source) and
/// returns the loop, which then runs. A failure of `setup` exits with [`EXIT_STARTUP`], one of
/// the loop with 1; either is printed as in [`exit`]. A setup cut short by SIGINT/SIGTERM exits 0.
///
/// Between the two the service tells its manager that it is ready (`READY=1` on
/// `$NOTIFY_SOCKET`, the sd_notify protocol): the launcher starts a set's source only once the
/// stages behind it listen, and a systemd unit of a service can be `Type=notify`.
pub fn run_service<S, E1, E2>(binary: &str, setup: impl FnOnce() -> Result<S, E1>) -> std::process::ExitCode
where
    S: FnOnce() -> Result<(), E2>,
    E1: std::fmt::Display,
    E2: std::fmt::Display,
{
    match setup() {
        Ok(serve) => {
            notify_ready(binary);
            exit(binary, serve())
        }
        // Stopped while it waited for something (a live sensor that is not up yet): a clean stop.
        Err(_) if crate::transport::shutdown_requested() => {
            eprint_line(&format!("{binary}: stopped by a signal before it started"));
            std::process::ExitCode::SUCCESS
        }
        Err(e) => fail(binary, e, std::process::ExitCode::from(EXIT_STARTUP)),
    }
}

/// `READY=1` to the service manager, if one asked (`NOTIFY_SOCKET` set); a manager that cannot
/// be told is logged, not fatal: the service runs either way.
pub fn notify_ready(binary: &str) {
    if let Err(e) = sd_notify::notify(&[sd_notify::NotifyState::Ready]) {
        tracing::warn!("{binary}: cannot tell the service manager it is ready (NOTIFY_SOCKET): {e}");
    }
}

fn fail(binary: &str, e: impl std::fmt::Display, code: std::process::ExitCode) -> std::process::ExitCode {
    eprint_line(&format!("{binary}: error: {e:#}"));
    code
}
