//! One module per `drow` subcommand.
pub mod sensors;
