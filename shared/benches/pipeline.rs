//! The services' overhead over the offline detector (`drow detect`) on the same model and
//! scans, measured side by side in one run: a 450-beam (SICK S300) simulated recording through
//! (a) the in-process detector, timing cutouts / inference / voting per frame, and (b) the four
//! services launched lossless and paced slower than inference (so no frame waits for a busy
//! stage: hops are pure transport), timed from the header stamps.
//!
//! `cargo bench --bench pipeline` (needs models/drow3-t1.onnx and ONNX Runtime, e.g.
//! `ORT_DYLIB_PATH=.venv/libonnxruntime.so`; `PIPELINE_FRAMES=N` to change the 30 frames).
//! Goals: every IPC hop < 50 us at p99; end to end < 2 ms beyond the model's inference.

use drow::contract::{Mode, Stage};
use drow::cutout::CutoutBuilder;
use drow::dataset::{Scan, Sequence};
use drow::model::DrowModel;
use drow::profile::{percentile, spawn_collectors, Profiler};
use drow::runtime::RuntimeOptions;
use drow::sensor::SensorProfile;
use drow::voting::{window_votes_to_xy, Voter};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Frames left out of the service figures.
const WARMUP: u64 = 3;

fn simulated_sequence(dir: &Path, frames: usize) -> (Sequence, PathBuf) {
    let sensor = SensorProfile::drow_s300();
    let mut sim = drow::sim::Simulator::new(&drow::sim::WorldConfig::care_home(), sensor.clone(), 11);
    let scans = (0..frames).map(|_| sim.step()).map(|f| Scan { seq: f.seq, time: f.time, ranges: f.ranges }).collect();
    let prefix = dir.join("bench_s300");
    let seq = Sequence { name: "bench_s300".into(), prefix: prefix.clone(), sensor, scans, labels: Default::default(), odom: None };
    seq.save(&prefix).expect("sequence written");
    (seq, prefix)
}

fn row(name: &str, mut v: Vec<u64>) {
    v.sort_unstable();
    let us = |x: u64| x as f64 * 1e-3;
    println!(
        "{name:<48} {:>6} {:>10.1} {:>10.1} {:>10.1}",
        v.len(),
        us(percentile(&v, 50.0)),
        us(percentile(&v, 99.0)),
        us(v.last().copied().unwrap_or(0))
    );
}

fn main() {
    let model_path = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/models/drow3-t1.onnx"));
    if !model_path.exists() {
        println!("pipeline bench SKIPPED: {} is absent", model_path.display());
        return;
    }
    let frames: usize = std::env::var("PIPELINE_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(30);
    let dir = tempfile::tempdir().unwrap();
    let (seq, prefix_path) = simulated_sequence(dir.path(), frames);
    let opts = RuntimeOptions { threads: 1, ..Default::default() };

    // (a) In process: the offline detector's steps, timed separately.
    let mut model = DrowModel::load(&model_path, &opts).expect("model loads");
    let t = model.meta().cutout.time_steps;
    let mut builder = CutoutBuilder::new(&model.meta().cutout, &seq.sensor).unwrap();
    let mut voter = Voter::new(model.meta().voting.clone()).unwrap();
    let n = seq.sensor.n_beams;
    let (mut cut, mut probs, mut votes, mut xy) = (vec![0.0; builder.output_len()], vec![0.0; n * 4], vec![0.0; n * 2], Vec::new());
    let (mut t_cut, mut t_inf, mut t_vote, mut t_total) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for r in 0..seq.scans.len() {
        let t0 = Instant::now();
        builder.sequence_row_into(&seq, r, &mut cut).unwrap();
        let t1 = Instant::now();
        model.infer(&cut, n, &mut probs, &mut votes).unwrap();
        let t2 = Instant::now();
        window_votes_to_xy(&seq.scans[r].ranges, &seq.sensor, votes.as_chunks::<2>().0, &mut xy).unwrap();
        let dets = voter.vote(probs.as_chunks::<4>().0, &xy).unwrap();
        std::hint::black_box(dets);
        let t3 = Instant::now();
        t_cut.push((t1 - t0).as_nanos() as u64);
        t_inf.push((t2 - t1).as_nanos() as u64);
        t_vote.push((t3 - t2).as_nanos() as u64);
        t_total.push((t3 - t0).as_nanos() as u64);
    }
    let inference_p50 = { let mut v = t_inf.clone(); v.sort_unstable(); percentile(&v, 50.0) };
    drop(model);

    // (b) The services, lossless, paced at 1.5x the inference time so that no stage is busy.
    let period_s = (inference_p50 as f64 * 1e-9 * 1.5).max(0.08);
    let speed = (1.0 / seq.sensor.rate_hz) / period_s;
    let prefix = format!("bench-pipeline-{}", std::process::id());
    let config = dir.path().join("bench.toml");
    std::fs::write(
        &config,
        format!(
            r#"prefix = "{prefix}"
sensor = "sick-s300"
mode = "lossless"
model = "{}"
threads = 1
[source]
kind = "sequence"
path = "{}"
speed = {speed}
[restart]
when = "never"
[[stage]]
binary = "{}"
args = ["{{source}}", "--sensor", "{{sensor}}", "--min-subscribers", "2"]
[[stage]]
binary = "{}"
args = ["--model", "{{model}}"]
[[stage]]
binary = "{}"
args = ["--model", "{{model}}", "--threads", "{{threads}}"]
[[stage]]
binary = "{}"
args = ["--model", "{{model}}"]
"#,
            model_path.display(),
            prefix_path.display(),
            env!("CARGO_BIN_EXE_scan-ingest"),
            env!("CARGO_BIN_EXE_cutout-builder"),
            env!("CARGO_BIN_EXE_inference-worker"),
            env!("CARGO_BIN_EXE_voting-publisher"),
        ),
    )
    .unwrap();
    let (collectors, rx) = spawn_collectors(&prefix, Mode::Lossless, &Stage::PIPELINE).expect("subscribed");
    let mut launcher = Command::new(env!("CARGO_BIN_EXE_drow"))
        .args(["launch", "--config", config.to_str().unwrap()])
        .env("DROW_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("drow launch");
    let mut profiler = Profiler::new(false);
    let mut beyond_inference = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30 + (frames as f64 * period_s * 2.0) as u64);
    while Instant::now() < deadline {
        let Ok(obs) = rx.recv_timeout(Duration::from_millis(100)) else { continue };
        // The first frames pay for start-up (lossless attach grace, ONNX Runtime warm-up).
        if obs.header.frame < WARMUP && !obs.header.is_end_of_stream() {
            continue;
        }
        profiler.observe(&obs);
        if obs.stage == Stage::VotingPublisher {
            if obs.header.is_end_of_stream() {
                break;
            }
            let inf = obs.header.stages[Stage::InferenceWorker as usize];
            if let Some(e2e) = obs.header.latency_to(Stage::VotingPublisher) {
                beyond_inference.push(e2e.saturating_sub(inf.published_ns - inf.received_ns));
            }
        }
    }
    let _ = launcher.wait();
    collectors.stop().expect("collectors");
    let report = profiler.report();

    println!("\npipeline bench: {frames} frames of a {n}-beam scan (SICK S300, simulated), model {} (T={t}{})", model_path.display(), if t == 1 { "; no T=5 model shipped" } else { "" });
    println!("{:<48} {:>6} {:>10} {:>10} {:>10}", "microseconds", "frames", "p50", "p99", "max");
    println!("-- in process (drow detect's steps)");
    let detect_beyond: Vec<u64> = t_total.iter().zip(&t_inf).map(|(a, b)| a - b).collect();
    row("cutouts", t_cut);
    row("inference (model only)", t_inf);
    row("voting", t_vote);
    row("total per frame", t_total);
    row("total beyond inference", detect_beyond);
    println!("-- services (lossless, paced at {:.0} ms per frame, first {WARMUP} frames left out)", period_s * 1e3);
    for r in &report.rows {
        println!("{:<48} {:>6} {:>10.1} {:>10.1} {:>10.1}", r.name.trim(), r.count, r.p50_ns as f64 * 1e-3, r.p99_ns as f64 * 1e-3, r.max_ns as f64 * 1e-3);
    }
    row("end to end beyond inference", beyond_inference.clone());
    let worst_hop = report.hops().map(|h| h.p99_ns).max().unwrap_or(0);
    let mut b = beyond_inference;
    b.sort_unstable();
    println!(
        "goals: IPC hop p99 {:.1} us (< 50 us: {}), end to end beyond inference p99 {:.3} ms (< 2 ms: {})",
        worst_hop as f64 * 1e-3,
        if worst_hop < 50_000 { "met" } else { "NOT met" },
        percentile(&b, 99.0) as f64 * 1e-6,
        if percentile(&b, 99.0) < 2_000_000 { "met" } else { "NOT met" }
    );
}
