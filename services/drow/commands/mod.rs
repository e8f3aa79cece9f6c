//! One module per `drow` subcommand.
pub mod sensors;
pub mod render;
pub mod sim;
