//! The `drow` command end to end, as a user runs it: real files in, real files out.

mod common;
mod cutouts;
mod eval;
mod mot;
mod pipes;
mod sim;
mod track;
