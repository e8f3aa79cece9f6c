//! A consumer of a running DROW service set: subscribes to `drow/<prefix>/detections` and prints
//! every frame's detections (ROS frame: x forward, y left).
//!
//! `cargo run --example consumer -- --prefix demo-1234 [--mode realtime] [--count N] [--timeout S]`
//!
//! This is the whole recipe of docs/services.md: a `StageNode` of `Stage::External`, an input of
//! the `Detections` topic, and `next()` in a loop; the payload is read in place from shared memory.

use clap::Parser;
use drow_ipc::contract::{Detections, Mode, Stage};
use drow_ipc::transport::{Next, StageNode, TransportOptions};
use std::process::ExitCode;
use std::time::Duration;

/// Command-line options.
#[derive(Parser)]
pub struct Args {
    /// Service prefix of the running set.
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// The set's mode.
    #[arg(long, default_value = "realtime")]
    pub mode: Mode,
    /// Exit after this many frames (0: until Ctrl-C).
    #[arg(long, default_value_t = 0)]
    pub count: u64,
    /// Give up (an error) when no frame arrived for this long, seconds (0: wait for ever).
    #[arg(long, default_value_t = 0.0)]
    pub timeout: f64,
}

const CLASSES: [&str; 4] = ["background", "wheelchair", "walker", "person"];

/// Subscribes and prints until `count` frames arrived (or a signal).
pub fn run(args: Args) -> drow_core::Result<()> {
    let node = StageNode::new(Stage::External, &args.prefix, TransportOptions::with_mode(args.mode))?;
    let mut detections = node.input::<Detections>()?;
    let mut frames = 0;
    let mut last = std::time::Instant::now();
    while args.count == 0 || frames < args.count {
        if args.timeout > 0.0 && last.elapsed().as_secs_f64() > args.timeout {
            return Err(drow_core::Error::Invalid(format!("no detections on drow/{}/detections for {} s", args.prefix, args.timeout)));
        }
        match detections.next(Duration::from_millis(200))? {
            Next::Frame(frame) => {
                let h = frame.header();
                let items: Vec<String> = frame
                    .payload()
                    .iter()
                    .take(5)
                    .map(|d| format!("{} ({:+.2}, {:+.2}) {:.2}", CLASSES[d.class as usize % 4], d.x_ros, d.y_ros, d.confidence))
                    .collect();
                let e2e_ms = h.latency_to(Stage::VotingPublisher).unwrap_or(0) as f64 * 1e-6;
                println!("frame {} seq {} [{}] {} detections, {e2e_ms:.1} ms: {}", h.frame, h.seq, h.frame_id.as_str(), frame.payload().len(), items.join("; "));
                frames += 1;
                last = std::time::Instant::now();
            }
            Next::EndOfStream(h) => println!("end of stream after {} frames", h.frame),
            Next::Timeout => {}
            Next::Shutdown => break,
        }
    }
    let stats = detections.stats();
    eprintln!("consumer: {} frames, {} dropped, {} upstream restarts", stats.received, stats.dropped, stats.restarts);
    Ok(())
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    drow_ipc::logging::exit("consumer", run(Args::parse()))
}
