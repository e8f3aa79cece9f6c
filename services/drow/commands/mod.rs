//! One module per `drow` subcommand.
pub mod eval;
pub mod sensors;
