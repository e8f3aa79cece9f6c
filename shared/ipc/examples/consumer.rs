//! A consumer of a running DROW service set: subscribes to `drow/<prefix>/tracks` and prints
//! every update's confirmed tracks, or with `--topic detections` every frame's detections that
//! reach the model's operating thresholds (ROS frame: x forward, y left); `--all` everything.
//!
//! `cargo run --example consumer -- --prefix demo-1234 [--topic tracks|detections] [--all] [--count N] [--timeout S]`
//!
//! This is the whole recipe of docs/services.md: a `StageNode` of `Stage::External`, an input of
//! a topic, and `next()` in a loop; the payload is read in place from shared memory.

use clap::Parser;
use drow_ipc::contract::{DetectionRecord, Detections, FrameHeader, Mode, Stage, Topic, TrackedObject, Tracks};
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
    /// What to print: `tracks` (the tracker's) or `detections` (the voting publisher's).
    #[arg(long, default_value = "tracks", value_parser = ["tracks", "detections"])]
    pub topic: String,
    /// Print everything: the tentative tracks too, or every detection, not only those that
    /// reach the model's operating thresholds.
    #[arg(long)]
    pub all: bool,
}

const CLASSES: [&str; 4] = ["background", "wheelchair", "walker", "person"];

/// Subscribes and prints until `count` frames arrived (or a signal).
pub fn run(args: Args) -> drow_core::Result<()> {
    if args.topic == "detections" {
        consume::<Detections>(&args, |h, dets| {
            let items: Vec<String> = dets
                .iter()
                .filter(|d| args.all || d.above_threshold())
                .take(5)
                .map(|d: &DetectionRecord| format!("{} ({:+.2}, {:+.2}) {:.2}", CLASSES[d.class as usize % 4], d.x_ros, d.y_ros, d.confidence))
                .collect();
            let e2e_ms = h.latency_to(Stage::VotingPublisher).unwrap_or(0) as f64 * 1e-6;
            format!("frame {} seq {} [{}] {} detections, {e2e_ms:.1} ms: {}", h.frame, h.seq, h.frame_id.as_str(), dets.len(), items.join("; "))
        })
    } else {
        consume::<Tracks>(&args, |h, tracks| {
            let items: Vec<String> = tracks
                .iter()
                .filter(|t: &&TrackedObject| args.all || t.is_confirmed())
                .map(|t| {
                    let state = if t.is_confirmed() { "" } else { " (tentative)" };
                    format!(
                        "#{} {}{state} odom ({:+.2}, {:+.2}) v ({:+.2}, {:+.2}) m/s score {:.2}",
                        t.id, CLASSES[t.class as usize % 4], t.x_odom, t.y_odom, t.vx_odom, t.vy_odom, t.score
                    )
                })
                .collect();
            let e2e_ms = h.latency_to(Stage::Tracker).unwrap_or(0) as f64 * 1e-6;
            format!("update {} seq {} [{}] {} tracks, {e2e_ms:.1} ms: {}", h.frame, h.seq, h.frame_id.as_str(), tracks.len(), items.join("; "))
        })
    }
}

/// The loop of one topic: `line` turns each frame into the printed line.
fn consume<T: Topic>(args: &Args, line: impl Fn(&FrameHeader, &[T::Item]) -> String) -> drow_core::Result<()> {
    let node = StageNode::new(Stage::External, &args.prefix, TransportOptions::with_mode(args.mode))?;
    let mut input = node.input::<T>()?;
    let mut frames = 0;
    let mut last = std::time::Instant::now();
    let mut stream = None;
    while args.count == 0 || frames < args.count {
        if args.timeout > 0.0 && last.elapsed().as_secs_f64() > args.timeout {
            return Err(drow_core::Error::Invalid(format!("no samples on {} for {} s", input.name(), args.timeout)));
        }
        match input.next(Duration::from_millis(200))? {
            Next::Frame(frame) => {
                let h = frame.header();
                if stream.replace(h.stream_id).is_some_and(|s| s != h.stream_id) {
                    println!("new stream {:x} (the publisher restarted)", h.stream_id);
                }
                println!("{}", line(h, frame.payload()));
                frames += 1;
                last = std::time::Instant::now();
            }
            Next::EndOfStream(h) => println!("end of stream after {} frames", h.frame),
            Next::Timeout => {}
            Next::Shutdown => break,
        }
    }
    let stats = input.stats();
    eprintln!("consumer: {} frames, {} dropped, {} upstream restarts", stats.received, stats.dropped, stats.restarts);
    Ok(())
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    drow_ipc::logging::exit("consumer", run(Args::parse()))
}
