//! Criterion benchmark of the scan simulator (run: `cargo bench --bench sim`).
//!
//! Throughput is one scan per iteration, so criterion's `thrpt` line reads in scans/s; the
//! target is at least 5,000 scans/s for the S300 profile on one core.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use drow_core::sensor::SensorProfile;
use drow_sim::{Simulator, WorldConfig};
use std::hint::black_box;

fn simulator(profile: &str, driving: bool) -> Simulator {
    let mut world = WorldConfig::care_home();
    world.robot.driving_prob = if driving { 1.0 } else { 0.0 };
    Simulator::new(&world, SensorProfile::load(profile).expect("built-in profile"), 1)
}

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim_step");
    group.throughput(Throughput::Elements(1));
    for (profile, driving) in [("sick-s300", false), ("sick-s300", true), ("hokuyo-leigh", true), ("hokuyo-utm30lx", true), ("generic-360", true)] {
        let mut sim = simulator(profile, driving);
        let name = format!("{profile}/{}", if driving { "driving" } else { "stationary" });
        group.bench_function(name, |b| b.iter(|| black_box(sim.step())));
    }
    group.finish();
}

fn bench_world(c: &mut Criterion) {
    let world = WorldConfig::care_home();
    let profile = SensorProfile::drow_s300();
    let mut seed = 0;
    c.bench_function("sim_new_world/care-home-aisle", |b| {
        b.iter(|| {
            seed += 1;
            black_box(Simulator::new(&world, profile.clone(), seed))
        })
    });
}

criterion_group!(benches, bench_step, bench_world);
criterion_main!(benches);
