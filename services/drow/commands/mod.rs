//! One module per `drow` subcommand.
pub mod cutouts;
pub mod sensors;
