//! Seeing a running set: its scans, detections, tracks and latency as Foxglove channels (the
//! formats of [`drow_io::recording`]) on a live WebSocket server and in MCAP recordings, and the
//! built-in page for machines without Foxglove.
//!
//! The `viewer` service, `drow record`, `drow view` and `drow demo --view` are thin shells around
//! [`drow_service::listen::Listener`] (the set's topics, as an outside consumer) feeding a
//! [`bridge::Bridge`].

pub mod bridge;
pub mod page;
pub mod sinks;
