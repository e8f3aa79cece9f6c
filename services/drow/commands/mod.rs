//! One module per `drow` subcommand.
pub mod bench;
pub mod cutout_args;
pub mod cutouts;
pub mod dataset;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod launch;
pub mod profile;
pub mod render;
pub mod sensors;
pub mod set;
pub mod sim;
pub mod soak;
pub mod track;
pub mod tune_voting;
