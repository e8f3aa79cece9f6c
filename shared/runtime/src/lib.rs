//! The DROW network on ONNX Runtime: sessions ([`runtime`]), the self-describing model
//! ([`model`]), the offline detector (cutouts -> network -> voting, [`detector`]) and the search
//! of the voting parameters ([`tune`]). The only library crate that links ONNX Runtime.

pub mod cpu_level;
pub mod detector;
pub mod model;
pub mod runtime;
pub mod tune;
