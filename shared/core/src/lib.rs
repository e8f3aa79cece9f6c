//! DROW3: person, wheelchair and walker detection in 2D laser scans
//! (Beyer et al., "Deep Person Detection in 2D Range Data", RA-L 2018).
//!
//! The core of the workspace: the data layout, the paper's pre- and post-processing steps
//! (cutouts, vote targets, joint voting), evaluation, poses, tracks and the model description. It knows
//! no IPC, no ONNX Runtime and no plotting, so that every other crate (and a user's) can build
//! on it alone.

pub mod adapt;
pub mod assignment;
pub mod config;
pub mod cutout;
pub mod dataset;
pub mod detections;
pub mod error;
pub mod eval;
pub mod gate;
pub mod geometry;
pub mod model;
pub mod pose;
pub mod sensor;
pub mod targets;
pub mod track;
pub mod voting;

pub use error::{Error, Result};
