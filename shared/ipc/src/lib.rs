//! The DROW service contract and its transport: what a consumer of a running service set needs,
//! and nothing else (no ONNX Runtime, no plotting, no simulator).
//!
//! Every hop is an iceoryx2 publish-subscribe service `drow/<prefix>/<topic>` whose samples carry
//! a [`contract::FrameHeader`] and a `#[repr(C)]` slice payload ([`contract`]); [`transport`]
//! opens them for a stage or a consumer. [`logging`] is the process plumbing every participant
//! shares (tracing to stderr, one-line errors, SIGPIPE); [`cpu_latency`] keeps idle CPUs quick to
//! wake, for a set (or a consumer) whose hops must take microseconds.

pub mod contract;
pub mod cpu_latency;
pub mod logging;
pub mod transport;

pub use drow_core::{Error, Result};
