//! Criterion benchmark: one tracker frame with 50 tracks and 50 detections (walkers on a grid,
//! each a few centimetres on from the last frame), single thread (run: cargo bench --bench
//! track). Goal: <= 0.2 ms per frame.

use criterion::{criterion_group, criterion_main, Criterion};
use drow_core::pose::Pose;
use drow_core::track::{TrackInput, Tracker, TrackerParams, Viewpoint};
use std::hint::black_box;

fn walkers(frame: usize) -> Vec<TrackInput> {
    (0..50)
        .map(|k| {
            let (x, y) = ((k % 10) as f64 * 1.5 - 7.0, (k / 10) as f64 * 1.5 + 1.0);
            TrackInput { x: x + 0.1 * frame as f64 * 0.08, y, probs: [0.1, 0.0, 0.0, 0.9] }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut tracker = Tracker::new(TrackerParams::default()).unwrap();
    for frame in 0..10 {
        tracker.update(&Viewpoint::at(frame as f64 * 0.08, Pose::identity()), &walkers(frame));
    }
    println!("{} tracks", tracker.tracks().len());
    let mut frame = 10;
    c.bench_function("tracker frame, 50 tracks x 50 detections", |b| {
        b.iter(|| {
            let dets = walkers(frame);
            tracker.update(&Viewpoint::at(frame as f64 * 0.08, Pose::identity()), black_box(&dets));
            frame += 1;
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
