//! Typed errors that name the file, line and field at fault.

use std::path::{Path, PathBuf};

/// Everything the library can refuse, each variant saying *what* and *where*.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    // The OS error is part of the message, not a `source`, so that a chain printer
    // (`{:#}`) does not say it twice.
    #[error("{}: {err}", path.display())]
    Io { path: PathBuf, err: std::io::Error },
    #[error("{}:{line}: field {field}: {msg}", path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        field: String,
        msg: String,
    },
    #[error("{}:{line}: scan has {got} beams but the sensor ({sensor}) has {expected}", path.display())]
    BeamCount {
        path: PathBuf,
        line: usize,
        sensor: String,
        expected: usize,
        got: usize,
    },
    #[error("{}: {msg}", path.display())]
    Format { path: PathBuf, msg: String },
    #[error("config {}: {msg}", path.display())]
    Config { path: PathBuf, msg: String },
    #[error("{0}")]
    Invalid(String),
    /// An iceoryx2 service could not be opened or used.
    #[error("service {service}: {msg}")]
    Transport { service: String, msg: String },
    /// A peer speaks another version of the service contract (`drow_ipc::contract`).
    #[error("service {service}: peer speaks DROW contract version {theirs}, this process speaks version {ours}; run binaries of one build")]
    ContractMismatch { service: String, ours: u32, theirs: String },
    /// A termination signal (SIGINT/SIGTERM) arrived while waiting.
    #[error("interrupted by a termination signal")]
    Shutdown,
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), err: source }
    }
    pub fn parse(path: impl AsRef<Path>, line: usize, field: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Parse { path: path.as_ref().to_path_buf(), line, field: field.into(), msg: msg.into() }
    }
    pub fn format(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        Error::Format { path: path.as_ref().to_path_buf(), msg: msg.into() }
    }
    pub fn config(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        Error::Config { path: path.as_ref().to_path_buf(), msg: msg.into() }
    }
}
