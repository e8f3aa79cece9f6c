//! DROW3: person, wheelchair and walker detection in 2D laser scans
//! (Beyer et al., "Deep Person Detection in 2D Range Data", RA-L 2018).
//!
//! This crate is the project's shared library: the data layout, the paper's pre- and
//! post-processing steps and evaluation. Services and the `drow` command are thin binaries
//! over it.

pub mod config;
pub mod contract;
pub mod cutout;
pub mod dataset;
pub mod detections;
pub mod detector;
pub mod error;
pub mod eval;
pub mod geometry;
pub mod ingest;
pub mod launch;
pub mod logging;
pub mod model;
pub mod npy;
pub mod onnx_props;
pub mod plot;
pub mod profile;
pub mod render;
pub mod rosbag;
pub mod runtime;
pub mod sensor;
pub mod shards;
pub mod sim;
pub mod stages;
pub mod targets;
pub mod transport;
pub mod tune;
pub mod voting;

pub use error::{Error, Result};
