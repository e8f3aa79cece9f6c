//! Criterion benchmark: voting (run: cargo bench --bench voting).
fn main() {}
