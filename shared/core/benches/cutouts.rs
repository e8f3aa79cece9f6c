//! Criterion benchmark: cutouts of one SICK S300 scan (450 beams, 224.5 degrees), single thread
//! (run: cargo bench --bench cutouts). The authors' Python takes 7.7 ms (T=1) and 36 ms (T=5);
//! the target is < 0.5 ms each.

use criterion::{criterion_group, criterion_main, Criterion};
use drow_core::cutout::{CutoutBuilder, CutoutParams, Odometry, TemporalCutouts};
use drow_core::geometry::rphi_to_xy;
use drow_core::sensor::{SensorProfile, NO_RETURN};
use std::hint::black_box;

/// A scan ray-cast in a 6 m x 10 m room with two people (four legs) and an open door, the
/// sensor 3 m from the back wall; turned by `yaw` radians.
fn room_scan(sensor: &SensorProfile, yaw: f64) -> Vec<f32> {
    let legs = [(-0.6, 1.8), (-0.35, 1.85), (1.2, 3.4), (1.45, 3.3)];
    (0..sensor.n_beams)
        .map(|i| {
            let (dx, dy) = rphi_to_xy(1.0, sensor.beam_angle(i) + yaw);
            let mut best = f64::INFINITY;
            let mut hit = |t: f64| {
                if t > 0.0 && t < best {
                    best = t;
                }
            };
            if dx != 0.0 {
                hit(3.0 / dx);
                // The left wall has a door from y = 2 to y = 3 (looking out to 30 m).
                let t = -3.0 / dx;
                let y = t * dy;
                hit(if (2.0..3.0).contains(&y) { f64::INFINITY } else { t });
            }
            if dy != 0.0 {
                hit(7.0 / dy);
                hit(-3.0 / dy);
            }
            for (cx, cy) in legs {
                // |t d - c| = 0.06 with |d| = 1.
                let b = dx * cx + dy * cy;
                let disc = b * b - (cx * cx + cy * cy - 0.06 * 0.06);
                if disc >= 0.0 {
                    hit(b - disc.sqrt());
                }
            }
            if best < NO_RETURN as f64 { best as f32 } else { NO_RETURN }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let sensor = SensorProfile::drow_s300();
    let scans: Vec<Vec<f32>> = (0..5).map(|k| room_scan(&sensor, 0.01 * k as f64)).collect();
    let refs: Vec<&[f32]> = scans.iter().map(Vec::as_slice).collect();
    let headings = [0.0, 0.01, 0.02, 0.03, 0.04];
    let mut group = c.benchmark_group("cutouts_s300");
    for (name, params) in [
        ("T1", CutoutParams::default()),
        ("T5_fixed", CutoutParams::temporal(5, Odometry::None)),
        ("T5_rotation", CutoutParams::temporal(5, Odometry::Rotation)),
    ] {
        let t = params.time_steps;
        let mut builder = CutoutBuilder::new(&params, &sensor).unwrap();
        let mut out = vec![0.0f32; builder.output_len()];
        group.bench_function(name, |b| {
            b.iter(|| builder.build_into(black_box(&refs[5 - t..]), black_box(&headings[5 - t..]), &mut out).unwrap())
        });
    }
    let params = CutoutParams::temporal(5, Odometry::Rotation);
    let mut stream = TemporalCutouts::new(&params, &sensor).unwrap();
    let mut out = vec![0.0f32; stream.output_len()];
    let mut k = 0;
    group.bench_function("T5_rotation_stream_push", |b| {
        b.iter(|| {
            k = (k + 1) % 5;
            stream.push_and_cut(black_box(&scans[k]), headings[k], &mut out).unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
