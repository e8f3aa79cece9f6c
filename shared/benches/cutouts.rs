//! Criterion benchmark: cutouts (run: cargo bench --bench cutouts).
fn main() {}
