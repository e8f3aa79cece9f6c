//! The services' overhead over the offline detector (`drow detect`) on the same model and
//! scans, measured side by side in one run, for the T=1 model (`models/drow3-t1.onnx`) and the
//! late-fusion T=5 model (`models/drow3-lf-t5.onnx`, odometry-rotated cutouts): a 450-beam
//! (SICK S300) simulated recording, with its odometry, through
//! (a) the in-process detector, timing cutouts / inference / voting per frame, and
//! (b) the four services launched lossless and paced slower than inference (so no frame waits
//!     for a busy stage: hops are pure transport), timed from the header stamps — once with the
//!     default wait (sleep on the event listener) and once with the low-latency wait
//!     (`spin_us`: poll around the due time of the next frame). Hops are shown as stamped and
//!     "stage ready" (without the time a frame waited for a stage busy with the previous one:
//!     inference time varies on a loaded machine). Below each low-latency section, the stages'
//!     exit summaries say how many frames their window caught by a poll (the others paid a
//!     wake-up).
//!
//! `cargo bench --bench pipeline` (needs the models and ONNX Runtime, e.g.
//! `ORT_DYLIB_PATH=.venv/libonnxruntime.so`; `PIPELINE_FRAMES=N` to change the 300 frames (enough
//! that a p99 is not the maximum; 10 when `cargo test` runs it as a smoke test), `PIPELINE_SPIN_US=N` the 1000 us low-latency window,
//! `PIPELINE_MODELS=drow3-t1` for fewer models, `PIPELINE_WATCH=all` to subscribe to every topic
//! as `drow profile` does instead of to the detections only, `PIPELINE_CPU_LATENCY_US=N` to hold
//! a CPU wake-up latency of N us through the whole bench, as `drow launch --cpu-latency-us N`
//! does: root or a udev rule). About 13 minutes on a 2-core machine.
//! The bench watches only the detections, whose headers carry every stage's stamps: a subscriber
//! on each topic is one more listener to wake on every publish, and on 2 cores those wake-ups
//! land in the hops being measured.
//! Goals: every IPC hop < 50 us at p99; end to end < 2 ms beyond the model's inference.

use drow_core::cutout::CutoutBuilder;
use drow_core::dataset::{Scan, Sequence};
use drow_core::sensor::SensorProfile;
use drow_core::voting::{window_votes_to_xy, Voter};
use drow_ipc::contract::{Mode, Stage};
use drow_runtime::model::DrowModel;
use drow_runtime::runtime::RuntimeOptions;
use drow_service::profile::{percentile, spawn_collectors, Profiler, Report};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

#[path = "../support/processes.rs"]
mod processes;
use processes::bin;
use std::time::{Duration, Instant};

/// Frames left out of the service figures.
const WARMUP: u64 = 3;
const MODELS: [&str; 2] = ["drow3-t1", "drow3-lf-t5"];

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn simulated_sequence(dir: &Path, frames: usize) -> (Sequence, PathBuf) {
    let sensor = SensorProfile::drow_s300();
    let mut sim = drow_sim::Simulator::new(&drow_sim::WorldConfig::care_home(), sensor.clone(), 11);
    let sim_frames: Vec<_> = (0..frames).map(|_| sim.step()).collect();
    let odom = Some(sim_frames.iter().map(|f| f.odom).collect());
    let scans = sim_frames.into_iter().map(|f| Scan { seq: f.seq, time: f.time, ranges: f.ranges }).collect();
    let prefix = dir.join("bench_s300");
    let seq = Sequence { name: "bench_s300".into(), prefix: prefix.clone(), sensor, scans, labels: Default::default(), odom };
    seq.save(&prefix).expect("sequence written");
    (seq, prefix)
}

fn sorted(mut v: Vec<u64>) -> Vec<u64> {
    v.sort_unstable();
    v
}

fn row(name: &str, v: Vec<u64>) {
    let v = sorted(v);
    let us = |x: u64| x as f64 * 1e-3;
    println!("{name:<48} {:>6} {:>10.1} {:>10.1} {:>10.1}", v.len(), us(percentile(&v, 50.0)), us(percentile(&v, 99.0)), us(v.last().copied().unwrap_or(0)));
}

/// The offline detector's steps per frame, timed separately (ns).
struct InProcess {
    time_steps: usize,
    cutouts: Vec<u64>,
    inference: Vec<u64>,
    voting: Vec<u64>,
    total: Vec<u64>,
}

fn in_process(model_path: &Path, seq: &Sequence) -> InProcess {
    let mut model = DrowModel::load(model_path, &RuntimeOptions { threads: 1, ..Default::default() }).expect("model loads");
    let mut builder = CutoutBuilder::new(&model.meta().cutout, &seq.sensor).unwrap();
    let mut voter = Voter::new(model.meta().voting.clone()).unwrap();
    let n = seq.sensor.n_beams;
    let (mut cut, mut probs, mut votes, mut xy) = (vec![0.0; builder.output_len()], vec![0.0; n * 4], vec![0.0; n * 2], Vec::new());
    let mut r = InProcess { time_steps: model.meta().cutout.time_steps, cutouts: vec![], inference: vec![], voting: vec![], total: vec![] };
    for row in 0..seq.scans.len() {
        let t0 = Instant::now();
        builder.sequence_row_into(seq, row, &mut cut).unwrap();
        let t1 = Instant::now();
        model.infer(&cut, n, &mut probs, &mut votes).unwrap();
        let t2 = Instant::now();
        window_votes_to_xy(&seq.scans[row].ranges, &seq.sensor, votes.as_chunks::<2>().0, &mut xy).unwrap();
        std::hint::black_box(voter.vote(probs.as_chunks::<4>().0, &xy).unwrap());
        let t3 = Instant::now();
        r.cutouts.push((t1 - t0).as_nanos() as u64);
        r.inference.push((t2 - t1).as_nanos() as u64);
        r.voting.push((t3 - t2).as_nanos() as u64);
        r.total.push((t3 - t0).as_nanos() as u64);
    }
    r
}

/// What the launched services measured.
struct Services {
    report: Report,
    /// End to end minus the inference worker's own time, per frame (ns).
    beyond_inference: Vec<u64>,
    /// Per hop into stage 1..4: receipt minus the later of the upstream's publish and this
    /// stage's publish of the frame before (ns) — the transport and wake-up alone, without the
    /// time a frame waited for a stage still busy with the previous one.
    ready_hops: [Vec<u64>; 3],
    /// The stages' exit summaries that name their low-latency wait ("caught N of M by polling"):
    /// whether a hop's figure is a poll's or a wake-up's.
    polling_summaries: Vec<String>,
}

/// Launches the four services lossless on `seq_prefix` at `speed` times the recorded pace.
/// Collectors of the bench: on the detections only, or on every topic (`PIPELINE_WATCH=all`).
fn watched(watch_all: bool) -> &'static [Stage] {
    if watch_all {
        &Stage::PIPELINE
    } else {
        &[Stage::VotingPublisher]
    }
}

#[allow(clippy::too_many_arguments)]
fn services(dir: &Path, model_path: &Path, seq_prefix: &Path, speed: f64, spin_us: u64, frames: usize, period_s: f64, watch_all: bool) -> Services {
    let prefix = format!("bench-pipeline-{}-{}", std::process::id(), drow_ipc::contract::monotonic_ns());
    let config = dir.join(format!("{prefix}.toml"));
    let collector = usize::from(watch_all);
    // Every output waits for its subscribers (with PIPELINE_WATCH=all this bench's collector
    // among them): the scans go to the cutout builder and the voting publisher (its scan
    // history), the tensors to one stage.
    std::fs::write(
        &config,
        format!(
            r#"prefix = "{prefix}"
sensor = "sick-s300"
mode = "lossless"
model = "{}"
threads = 1
spin_us = {spin_us}
[source]
kind = "sequence"
path = "{}"
speed = {speed}
[restart]
when = "never"
[[stage]]
binary = "{}"
args = ["{{source}}", "--sensor", "{{sensor}}", "--min-subscribers", "{}"]
[[stage]]
binary = "{}"
args = ["--model", "{{model}}", "--min-subscribers", "{}"]
[[stage]]
binary = "{}"
args = ["--model", "{{model}}", "--threads", "{{threads}}", "--min-subscribers", "{}"]
[[stage]]
binary = "{}"
args = ["--model", "{{model}}"]
"#,
            model_path.display(),
            seq_prefix.display(),
            bin("scan-ingest").display(),
            2 + collector,
            bin("cutout-builder").display(),
            1 + collector,
            bin("inference-worker").display(),
            1 + collector,
            bin("voting-publisher").display(),
        ),
    )
    .unwrap();
    let watched = watched(watch_all);
    let (collectors, rx) = spawn_collectors(&prefix, Mode::Lossless, watched).expect("subscribed");
    let mut launcher = Command::new(bin("drow"))
        .args(["launch", "--config", config.to_str().unwrap()])
        .env("DROW_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .expect("drow launch");
    // The stages print their exit summaries on the launcher's stdout; read it all along so
    // that a full pipe never blocks a stage.
    let stdout = launcher.stdout.take().expect("piped stdout");
    let summaries = std::thread::spawn(move || {
        use std::io::BufRead;
        std::io::BufReader::new(stdout).lines().map_while(Result::ok).filter(|l| l.contains("by polling")).collect::<Vec<_>>()
    });
    let mut profiler = Profiler::observing(false, watched);
    let mut beyond_inference = Vec::new();
    let mut ready_hops: [Vec<u64>; 3] = Default::default();
    let mut previous: Option<drow_ipc::contract::FrameHeader> = None;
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
            let st = &obs.header.stages;
            for (s, hops) in ready_hops.iter_mut().enumerate().map(|(i, h)| (i + 1, h)) {
                let free = previous.as_ref().map_or(0, |p| p.stages[s].published_ns);
                hops.push(st[s].received_ns.saturating_sub(st[s - 1].published_ns.max(free)));
            }
            previous = Some(obs.header);
        }
    }
    let _ = launcher.wait();
    collectors.stop().expect("collectors");
    let polling_summaries = summaries.join().expect("stdout reader");
    Services { report: profiler.report(), beyond_inference, ready_hops, polling_summaries }
}

fn print_services(title: &str, s: &Services) {
    println!("-- {title}");
    for r in &s.report.rows {
        println!("{:<48} {:>6} {:>10.1} {:>10.1} {:>10.1}", r.name.trim(), r.count, r.p50_ns as f64 * 1e-3, r.p99_ns as f64 * 1e-3, r.max_ns as f64 * 1e-3);
    }
    row("end to end beyond inference", s.beyond_inference.clone());
    for (name, hops) in READY_HOPS.iter().zip(&s.ready_hops) {
        row(name, hops.clone());
    }
    for line in &s.polling_summaries {
        println!("  {line}");
    }
}

const READY_HOPS: [&str; 3] = ["hop scans -> cutouts, stage ready", "hop cutouts -> inference, stage ready", "hop predictions -> voting, stage ready"];

/// One line: worst hop p99 (as stamped, and with the stage ready) and end to end beyond
/// inference p99 against the goals.
fn goals(what: &str, s: &Services) -> String {
    let worst_hop = s.report.hops().map(|h| h.p99_ns).max().unwrap_or(0);
    let worst_ready = s.ready_hops.iter().map(|h| percentile(&sorted(h.clone()), 99.0)).max().unwrap_or(0);
    let beyond = percentile(&sorted(s.beyond_inference.clone()), 99.0);
    let met = |ok: bool| if ok { "met" } else { "NOT met" };
    format!(
        "{what:<34} worst hop p99 {:>9.1} us, stage ready {:>7.1} us (< 50 us: {}); end to end beyond inference p99 {:>7.3} ms (< 2 ms: {})",
        worst_hop as f64 * 1e-3,
        worst_ready as f64 * 1e-3,
        met(worst_ready < 50_000),
        beyond as f64 * 1e-6,
        met(beyond < 2_000_000)
    )
}

fn main() {
    let models = std::env::var("PIPELINE_MODELS").unwrap_or_else(|_| MODELS.join(","));
    let paths: Vec<PathBuf> = models.split(',').map(|m| PathBuf::from(format!("{}/models/{m}.onnx", env!("CARGO_MANIFEST_DIR")))).collect();
    if let Some(missing) = paths.iter().find(|p| !p.exists()) {
        println!("pipeline bench SKIPPED: {} is absent", missing.display());
        return;
    }
    // `cargo bench` passes --bench; `cargo test --all-targets` runs this once as a smoke test.
    let measuring = std::env::args().any(|a| a == "--bench");
    let frames: usize = env_or("PIPELINE_FRAMES", if measuring { 300 } else { 10 });
    let spin_us: u64 = env_or("PIPELINE_SPIN_US", 1000);
    let watch_all = env_or("PIPELINE_WATCH", String::new()) == "all";
    let cpu_latency = drow_service::launch::CpuLatencyRequest::hold_from_env("PIPELINE_CPU_LATENCY_US").expect("PIPELINE_CPU_LATENCY_US");
    let held = cpu_latency.as_ref().map_or(String::new(), |(us, _)| format!(", CPU wake-up latency held at {us} us"));
    let dir = tempfile::tempdir().unwrap();
    let (seq, seq_prefix) = simulated_sequence(dir.path(), frames);
    let n = seq.sensor.n_beams;
    let mut summary = Vec::new();
    for path in &paths {
        let offline = in_process(path, &seq);
        // Paced at 1.5x the inference time (at least the sensor's 80 ms) so that no stage is busy.
        let inference_p50 = percentile(&sorted(offline.inference.clone()), 50.0);
        let period_s = (inference_p50 as f64 * 1e-9 * 1.5).max(1.0 / seq.sensor.rate_hz);
        let speed = (1.0 / seq.sensor.rate_hz) / period_s;
        let sleeping = services(dir.path(), path, &seq_prefix, speed, 0, frames, period_s, watch_all);
        let polling = services(dir.path(), path, &seq_prefix, speed, spin_us, frames, period_s, watch_all);

        let t = offline.time_steps;
        println!("\npipeline bench: {frames} frames of a {n}-beam scan (SICK S300, simulated, with odometry), model {} (T={t}){held}", path.display());
        println!("{:<48} {:>6} {:>10} {:>10} {:>10}", "microseconds", "frames", "p50", "p99", "max");
        println!("-- in process (drow detect's steps)");
        let detect_beyond: Vec<u64> = offline.total.iter().zip(&offline.inference).map(|(a, b)| a - b).collect();
        row("cutouts", offline.cutouts);
        row("inference (model only)", offline.inference);
        row("voting", offline.voting);
        row("total per frame", offline.total);
        row("total beyond inference", detect_beyond);
        let topics = if watch_all { "every topic" } else { "the detections" };
        let paced = format!("lossless, paced at {:.0} ms per frame, first {WARMUP} frames left out, watching {topics}", period_s * 1e3);
        print_services(&format!("services, default wait (sleep on the event listener; {paced})"), &sleeping);
        print_services(&format!("services, low-latency wait (spin_us = {spin_us}; {paced})"), &polling);
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        summary.push(goals(&format!("{name} T={t}, default wait:"), &sleeping));
        summary.push(goals(&format!("{name} T={t}, spin_us = {spin_us}:"), &polling));
    }
    println!("\ngoals");
    for line in summary {
        println!("{line}");
    }
}
