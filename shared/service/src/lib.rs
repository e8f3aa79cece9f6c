//! The service side of DROW: the stages' loops ([`stages`]), the scan sources of `scan-ingest`
//! ([`ingest`], the live Hokuyo in [`hokuyo`], ROS 2 in [`ros2`]; exactly-once re-sending in [`resend`]), the launcher that supervises a set ([`launch`]) and the profiler ([`profile`]).
//! The inference stage's loop lives in the `inference-worker` crate, the only service that links
//! ONNX Runtime.

pub mod hokuyo;
pub mod ingest;
pub mod launch;
pub mod listen;
pub mod profile;
pub mod resend;
pub mod ros2;
pub mod stages;
