//! One module per `drow` subcommand.
pub mod launch;
pub mod sensors;
