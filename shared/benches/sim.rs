//! Criterion benchmark: sim (run: cargo bench --bench sim).
fn main() {}
