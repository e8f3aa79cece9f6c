//! One module per `drow` subcommand.
pub mod cutouts;
pub mod eval;
pub mod render;
pub mod sensors;
pub mod sim;
