//! Criterion benchmark of the iceoryx2 transport (run: `cargo bench --bench transport`).
//!
//! - `publish+receive 768-beam scan`: one hop without waking anyone (publisher and subscriber
//!   in one thread): the cost of loaning, writing, sending and receiving a sample.
//! - Hop latency with wake-up: a publisher thread sends a scan every 500 us (on a schedule, as
//!   a sensor ticks, after the subscriber's attach grace, as a source waits), a subscriber
//!   thread sleeps in `Input::next` (event listener, no spinning); the latency is the
//!   subscriber's receive stamp minus the publisher's send stamp (both CLOCK_MONOTONIC).
//!   Printed as p50 / p99 / max after the first 3 frames; the target is p99 < 50 us per hop.
//! - The same at a sensor's period (80 ms, 400 frames, 20 under `cargo test`,
//!   `TRANSPORT_FRAMES=N` for others), sleeping and with the low-latency wait (`spin` 1 ms):
//!   what a stage of a real set sees, whose cores idle between frames; then with each frame
//!   0-3 ms after its tick, as the input of a stage behind an inference whose time varies (the
//!   low-latency window widens to cover it). With a window, the line counts the frames a poll
//!   received: the others paid a wake-up.
//! - The low-latency rows again with both threads pinned to one core, where a source and the
//!   stage polling for its scans often land on a 2-core machine: the subscriber takes the
//!   sample only once the publisher is off the core, so the publisher's notification (a socket
//!   write per listener) is in the hop, unless it yields first (`Output::yield_before_notify`,
//!   which `scan-ingest` turns on with the low-latency wait).
//!
//! `TRANSPORT_CPU_LATENCY_US=N` runs every row with idle CPUs held to wake within N us
//! ([`drow_ipc::cpu_latency::CpuLatencyRequest`]).

use criterion::Criterion;
use drow_core::sensor::SensorProfile;
use drow_ipc::contract::{monotonic_ns, FrameHeader, Mode, Scans, SensorGeometry, Stage, TensorShape};
use drow_ipc::cpu_latency::CpuLatencyRequest;
use drow_ipc::transport::{Next, StageNode, TransportOptions};
use std::time::{Duration, Instant};

const BEAMS: usize = 768;

/// Frames of each row left out of its figures.
const WARMUP: u64 = 3;

fn header(frame: u64) -> FrameHeader {
    let mut h = FrameHeader::new(1, frame, frame, 0, SensorGeometry::from_profile(&SensorProfile::load("hokuyo-leigh").unwrap()));
    h.shape = TensorShape::scan(BEAMS);
    h
}

/// Frames of each row at the sensor's period.
fn env_frames() -> u64 {
    // `cargo test` runs the bench once (without --bench) as a smoke test: a few frames do.
    let measuring = std::env::args().any(|a| a == "--bench");
    std::env::var("TRANSPORT_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(if measuring { 400 } else { 20 })
}

fn prefix(tag: &str) -> String {
    format!("bench-{tag}-{}-{}", std::process::id(), monotonic_ns())
}

fn same_thread(c: &mut Criterion) {
    let prefix = prefix("hop");
    let a = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::default()).unwrap();
    let b = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions::default()).unwrap();
    let mut input = b.input::<Scans>().unwrap();
    let mut output = a.output::<Scans>(BEAMS).unwrap();
    let ranges = vec![1.5f32; BEAMS];
    let mut frame = 0;
    c.bench_function("publish+receive 768-beam scan", |bench| {
        bench.iter(|| {
            output.publish_slice(&header(frame), &ranges).unwrap();
            frame += 1;
            match input.next(Duration::from_secs(1)).unwrap() {
                Next::Frame(f) => assert_eq!(f.payload().len(), BEAMS),
                _ => panic!("no frame"),
            }
        })
    });
}

/// Where the publisher and the subscriber thread run, and whether the publisher yields the core
/// before it notifies.
#[derive(Clone, Copy)]
enum Placement {
    /// Wherever the scheduler puts them.
    Free,
    /// Both pinned to one core; the publisher notifies right after sending.
    OneCore,
    /// Both pinned to one core; the publisher yields between sending and notifying.
    OneCoreYielding,
}

impl Placement {
    fn describe(self) -> &'static str {
        match self {
            Placement::Free => "",
            Placement::OneCore => ", both threads on one core",
            Placement::OneCoreYielding => ", both threads on one core, the publisher yielding before it notifies",
        }
    }

    /// Pins the calling thread to the first core it may run on (for the pinned placements);
    /// returns the affinity it had, to restore.
    fn pin(self) -> Option<libc::cpu_set_t> {
        if matches!(self, Placement::Free) {
            return None;
        }
        // SAFETY: cpu_set_t is plain data; both calls get its size and a valid pointer.
        unsafe {
            let mut old: libc::cpu_set_t = std::mem::zeroed();
            assert_eq!(libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut old), 0, "sched_getaffinity");
            let first = (0..libc::CPU_SETSIZE as usize).find(|&c| libc::CPU_ISSET(c, &old)).expect("a core to run on");
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(first, &mut one);
            assert_eq!(libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one), 0, "sched_setaffinity");
            Some(old)
        }
    }
}

/// Frames published every `period` on an absolute schedule (as a sensor ticks), each `late(frame)`
/// after its tick (an upstream stage whose time varies), to a subscriber that sleeps in `Input::next`.
fn wake_up_latency(mode: Mode, frames: u64, period: Duration, spin: Duration, late: (&str, fn(u64) -> Duration), placement: Placement) {
    let prefix = prefix("wake");
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let subscriber = {
        let prefix = prefix.clone();
        std::thread::spawn(move || {
            placement.pin();
            let node = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions { spin, ..TransportOptions::with_mode(mode) }).unwrap();
            let mut input = node.input::<Scans>().unwrap();
            ready_tx.send(()).unwrap();
            let mut latencies = Vec::with_capacity(frames as usize);
            let mut warm_polled = None;
            while (latencies.len() as u64) < frames - WARMUP {
                match input.next(Duration::from_secs(2)).unwrap() {
                    // The first frames come before the input knows the stream's period.
                    Next::Frame(f) if f.header().frame < WARMUP => warm_polled = input.stats().polled,
                    Next::Frame(f) => latencies.push(f.received_ns() - f.header().stages[0].published_ns),
                    Next::Timeout => break,
                    _ => {}
                }
            }
            (latencies, input.stats().polled.map(|n| n - warm_polled.unwrap_or_default()))
        })
    };
    ready_rx.recv().unwrap();
    let node = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::with_mode(mode)).unwrap();
    let mut output = node.output::<Scans>(BEAMS).unwrap();
    output.yield_before_notify(matches!(placement, Placement::OneCoreYielding));
    let unpinned = placement.pin();
    // As a source does before its first scan: the subscriber's attach grace is not the first
    // frame's (which would send the next few as a burst when the grace is over).
    output.prepare().unwrap();
    let ranges = vec![1.5f32; BEAMS];
    let start = Instant::now();
    for frame in 0..frames {
        let at = start + period * frame as u32 + (late.1)(frame);
        std::thread::sleep(at.saturating_duration_since(Instant::now()));
        output.publish_slice(&header(frame), &ranges).unwrap();
    }
    let (mut l, polled) = subscriber.join().unwrap();
    if let Some(old) = unpinned {
        // SAFETY: restores the mask read above.
        unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &old) };
    }
    l.sort_unstable();
    let pct = |p: f64| l[((l.len() - 1) as f64 * p) as usize] as f64 / 1000.0;
    println!(
        "hop latency with wake-up ({mode}, every {period:?}{}, spin {spin:?}{}, {} frames of {BEAMS} beams after the first {WARMUP}): p50 {:.1} us, p99 {:.1} us, max {:.1} us{}",
        late.0,
        placement.describe(),
        l.len(),
        pct(0.5),
        pct(0.99),
        pct(1.0),
        // Frames that a poll inside the low-latency window received: the rest paid a wake-up.
        polled.map_or(String::new(), |n| format!(", {n} received by a poll"))
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    // `TRANSPORT_CPU_LATENCY_US=N`: every row with idle CPUs held to wake within N us, as
    // `drow launch --cpu-latency-us N` does (root or a udev rule).
    let held = CpuLatencyRequest::hold_from_env("TRANSPORT_CPU_LATENCY_US").expect("TRANSPORT_CPU_LATENCY_US");
    if let Some((us, _)) = &held {
        println!("transport bench: CPU wake-up latency held at {us} us ({})", CpuLatencyRequest::DEVICE);
    }
    same_thread(&mut c);
    let fast = Duration::from_micros(500);
    let on_tick: (&str, fn(u64) -> Duration) = ("", |_| Duration::ZERO);
    // 0-3 ms after the tick, spread evenly (a stage behind an inference whose time varies).
    let varying: (&str, fn(u64) -> Duration) = (", each 0-3 ms late", |f| Duration::from_micros(f * 7919 % 31 * 100));
    let free = Placement::Free;
    wake_up_latency(Mode::Realtime, 2000, fast, Duration::ZERO, on_tick, free);
    wake_up_latency(Mode::Lossless, 2000, fast, Duration::ZERO, on_tick, free);
    let sensor = Duration::from_millis(80);
    let frames = env_frames();
    let spin = Duration::from_millis(1);
    wake_up_latency(Mode::Lossless, frames, sensor, Duration::ZERO, on_tick, free);
    wake_up_latency(Mode::Lossless, frames, sensor, spin, on_tick, free);
    wake_up_latency(Mode::Lossless, frames, sensor, Duration::ZERO, varying, free);
    wake_up_latency(Mode::Lossless, frames, sensor, spin, varying, free);
    wake_up_latency(Mode::Lossless, frames, sensor, spin, on_tick, Placement::OneCore);
    wake_up_latency(Mode::Lossless, frames, sensor, spin, on_tick, Placement::OneCoreYielding);
    c.final_summary();
}
