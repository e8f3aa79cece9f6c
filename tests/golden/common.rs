//! Where the golden files and the real recordings live, and how a test skips without them.

#[path = "../support/shared_data.rs"]
mod shared_data;
pub use shared_data::*;
