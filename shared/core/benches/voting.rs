//! Criterion benchmark: voting (run: `cargo bench --bench voting`).
//!
//! Joint voting of one 450-beam SICK S300 scan, single thread, with the paper's parameters
//! (the reference Python takes about 5.2 ms; the target is < 0.5 ms). Also: the same scan
//! from window offsets (with the offsets-to-x/y step), split voting, a noisy 768-beam frame
//! of the golden set where present, static-scene suppression of a 768-beam scan's detections
//! against 2 s of history, and — for scale — one whole-grid blur, which is what the sparse
//! evaluation avoids.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use drow_core::geometry::global_to_win;
use drow_core::sensor::SensorProfile;
use drow_core::voting::blur::{blur_full, GaussianKernel, Shape};
use drow_core::voting::{window_votes_to_xy, StaticScene, StaticSceneParams, VoteDetection, Voter, VotingMode, VotingParams};
use rand::{Rng, SeedableRng};
use std::hint::black_box;

#[path = "../../../tests/support/shared_data.rs"]
#[allow(dead_code)]
mod shared_data;

/// A scan of a room (walls 4-9 m) with five people; the network output of each beam:
/// people's beams vote for the person's centre (5 cm noise) with p_person 0.6-0.95, the
/// others vote near their own return with a foreground mass of up to 5 % (pessimistic:
/// most of them pass `min_thresh`).
fn scene(sensor: &SensorProfile) -> (Vec<f32>, Vec<[f32; 4]>, Vec<[f32; 2]>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let n = sensor.n_beams;
    let people = [(2.0, -0.8), (3.5, -0.2), (3.6, 0.0), (5.0, 0.6), (7.0, 1.2)];
    let mut ranges = Vec::with_capacity(n);
    let mut probs = Vec::with_capacity(n);
    let mut offsets = Vec::with_capacity(n);
    for i in 0..n {
        let phi = sensor.beam_angle(i);
        let hit = people.iter().find(|(r, p)| ((phi - p) * r).abs() < 0.2);
        let (range, target) = match hit {
            Some(&(r, p)) => (r - 0.15, Some((r, p))),
            None => (4.0 + 5.0 * (0.5 + 0.5 * (3.0 * phi).sin()), None),
        };
        ranges.push(range as f32);
        match target {
            Some((r, p)) => {
                let fg = rng.random_range(0.6..0.95);
                probs.push([1.0 - fg, 0.0, 0.02, fg - 0.02]);
                let (dx, dy) = global_to_win(range, phi, r, p);
                offsets.push([(dx + rng.random_range(-0.05..0.05)) as f32, (dy + rng.random_range(-0.05..0.05)) as f32]);
            }
            None => {
                let fg: f32 = rng.random_range(0.0..0.05);
                probs.push([1.0 - fg, fg / 3.0, fg / 3.0, fg / 3.0]);
                offsets.push([rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)]);
            }
        }
    }
    (ranges, probs, offsets)
}

fn bench(c: &mut Criterion) {
    let sensor = SensorProfile::drow_s300();
    let (ranges, probs, offsets) = scene(&sensor);
    let mut xy = Vec::new();
    window_votes_to_xy(&ranges, &sensor, &offsets, &mut xy).unwrap();
    let mut voter = Voter::new(VotingParams::default()).unwrap();
    let mut out = Vec::new();
    voter.vote_into(&probs, &xy, &mut out).unwrap();
    println!("450-beam scene: {} detections, grid {:?}", out.len(), voter.grid_shape());

    c.bench_function("joint voting, 450-beam scan", |b| b.iter(|| voter.vote_into(black_box(&probs), black_box(&xy), &mut out).unwrap()));
    c.bench_function("offsets to x/y + joint voting, 450-beam scan", |b| {
        b.iter(|| {
            window_votes_to_xy(black_box(&ranges), &sensor, black_box(&offsets), &mut xy).unwrap();
            voter.vote_into(&probs, &xy, &mut out).unwrap()
        })
    });
    let mut split = Voter::new(VotingParams { mode: VotingMode::Split, ..VotingParams::default() }).unwrap();
    c.bench_function("split voting, 450-beam scan", |b| b.iter(|| split.vote_into(black_box(&probs), black_box(&xy), &mut out).unwrap()));

    let golden = shared_data::shared_dir().join("golden");
    match (drow_io::npy::read(golden.join("leigh_pos1_vote_probas.npy")), drow_io::npy::read(golden.join("leigh_pos1_vote_xy.npy"))) {
        (Ok(p), Ok(v)) => {
            let n = p.shape[1];
            let gp: Vec<[f32; 4]> = p.data[..n * 4].chunks_exact(4).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32, c[3] as f32]).collect();
            let gxy: Vec<[f64; 2]> = v.data[..n * 2].chunks_exact(2).map(|c| [c[0], c[1]]).collect();
            voter.vote_into(&gp, &gxy, &mut out).unwrap();
            println!("golden frame: {n} beams, {} detections", out.len());
            c.bench_function("joint voting, golden noisy 768-beam frame", |b| b.iter(|| voter.vote_into(black_box(&gp), black_box(&gxy), &mut out).unwrap()));
        }
        _ => println!("SKIPPED golden frame bench: {} is absent", golden.display()),
    }

    // Static-scene suppression at 7.5 Hz: a full 2 s history of the same 768-beam room (so
    // every supporting return is in place in every kept scan, the worst case), 20 detections;
    // standing still (same beam, same range) and creeping 1 mm per scan (every lookup through
    // the odometry, still in place).
    let leigh = SensorProfile::load("hokuyo-leigh").unwrap();
    let (room, _, _) = scene(&leigh);
    let dets: Vec<VoteDetection> = (0..20)
        .map(|k| {
            let i = k * leigh.n_beams / 20;
            let (x, y) = drow_core::geometry::rphi_to_xy(room[i] as f64 + 0.1, leigh.beam_angle(i));
            VoteDetection { x, y, probs: [0.4, 0.1, 0.1, 0.4], votes: 10 }
        })
        .collect();
    for (name, speed) in [("standing", 0.0), ("driving", 1e-3)] {
        let params = StaticSceneParams::default();
        let mut static_scene = StaticScene::new(params.clone()).unwrap();
        let period = 1.0 / leigh.rate_hz;
        let pose = |k: usize| Some(drow_core::pose::pose(speed * k as f64, 0.0, 0.0));
        let kept = (params.horizon_s * leigh.rate_hz) as usize + 2;
        for k in 0..kept {
            static_scene.apply(&leigh, k as f64 * period, pose(k), &room, &mut []).unwrap();
        }
        let mut probe = dets.clone();
        static_scene.apply(&leigh, kept as f64 * period, pose(kept), &room, &mut probe).unwrap();
        assert!(probe.iter().all(|d| d.probs[3] < 0.4), "{name}: the room is static");
        let mut k = kept + 1;
        c.bench_function(&format!("static-scene suppression, 768 beams, 20 detections, 2 s history, {name}"), |b| {
            b.iter_batched(
                || dets.clone(),
                |mut d| {
                    static_scene.apply(&leigh, k as f64 * period, pose(k), black_box(&room), &mut d).unwrap();
                    k += 1;
                    d
                },
                BatchSize::SmallInput,
            )
        });
    }

    let p = VotingParams::default();
    let (nx, ny) = p.grid_shape();
    let kernel = GaussianKernel::new(p.blur_win, p.blur_sigma).unwrap();
    c.bench_function("whole-grid blur (for scale, not used)", |b| {
        b.iter_batched(|| vec![0f32; nx * ny], |g| blur_full(&g, Shape { nx, ny }, &kernel).unwrap(), BatchSize::LargeInput)
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
