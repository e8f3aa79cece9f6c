//! Criterion benchmark of the iceoryx2 transport (run: `cargo bench --bench transport`).
//!
//! - `publish+receive 768-beam scan`: one hop without waking anyone (publisher and subscriber
//!   in one thread): the cost of loaning, writing, sending and receiving a sample.
//! - Hop latency with wake-up: a publisher thread sends a scan every 500 us, a subscriber
//!   thread sleeps in `Input::next` (event listener, no spinning); the latency is the
//!   subscriber's receive stamp minus the publisher's send stamp (both CLOCK_MONOTONIC).
//!   Printed as p50 / p99 / max; the target is p99 < 50 us per hop.
//! - The same at a sensor's period (80 ms, 150 frames), sleeping and with the low-latency wait
//!   (`spin` 1 ms): what a stage of a real set sees, whose cores idle between frames.

use criterion::Criterion;
use drow_core::sensor::SensorProfile;
use drow_ipc::contract::{monotonic_ns, FrameHeader, Mode, Scans, SensorGeometry, Stage, TensorShape};
use drow_ipc::transport::{Next, StageNode, TransportOptions};
use std::time::Duration;

const BEAMS: usize = 768;

fn header(frame: u64) -> FrameHeader {
    let mut h = FrameHeader::new(1, frame, frame, 0, SensorGeometry::from_profile(&SensorProfile::load("hokuyo-leigh").unwrap()));
    h.shape = TensorShape::scan(BEAMS);
    h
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

fn wake_up_latency(mode: Mode, frames: u64, period: Duration, spin: Duration) {
    let prefix = prefix("wake");
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let subscriber = {
        let prefix = prefix.clone();
        std::thread::spawn(move || {
            let node = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions { spin, ..TransportOptions::with_mode(mode) }).unwrap();
            let mut input = node.input::<Scans>().unwrap();
            ready_tx.send(()).unwrap();
            let mut latencies = Vec::with_capacity(frames as usize);
            while (latencies.len() as u64) < frames {
                match input.next(Duration::from_secs(2)).unwrap() {
                    Next::Frame(f) => latencies.push(f.received_ns() - f.header().stages[0].published_ns),
                    Next::Timeout => break,
                    _ => {}
                }
            }
            latencies
        })
    };
    ready_rx.recv().unwrap();
    let node = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::with_mode(mode)).unwrap();
    let mut output = node.output::<Scans>(BEAMS).unwrap();
    let ranges = vec![1.5f32; BEAMS];
    for frame in 0..frames {
        output.publish_slice(&header(frame), &ranges).unwrap();
        std::thread::sleep(period);
    }
    let mut l = subscriber.join().unwrap();
    l.sort_unstable();
    let pct = |p: f64| l[((l.len() - 1) as f64 * p) as usize] as f64 / 1000.0;
    println!(
        "hop latency with wake-up ({mode}, every {period:?}, spin {spin:?}, {} frames of {BEAMS} beams): p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        l.len(),
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    same_thread(&mut c);
    let fast = Duration::from_micros(500);
    wake_up_latency(Mode::Realtime, 2000, fast, Duration::ZERO);
    wake_up_latency(Mode::Lossless, 2000, fast, Duration::ZERO);
    let sensor = Duration::from_millis(80);
    wake_up_latency(Mode::Lossless, 150, sensor, Duration::ZERO);
    wake_up_latency(Mode::Lossless, 150, sensor, Duration::from_millis(1));
    c.final_summary();
}
