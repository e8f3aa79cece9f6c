//! Golden comparisons against the outputs of the paper authors' reference code
//! (`../shared/golden`, specified in its README). Skipped, with a message, where absent.

mod common;
mod cutouts;
mod eval;
mod targets;
mod voting;
