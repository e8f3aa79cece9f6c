//! The loops of the services after scan-ingest, one module per paper step; the binaries
//! (`services/cutout-builder`, `services/inference-worker`, `services/voting-publisher`) only
//! parse arguments and call these.
//!
//! - [`cutouts`]: scans -> temporal cutouts (Sec. IV "Temporal cutouts"), written straight into
//!   a loaned shared-memory sample.
//! - [`inference`]: cutouts -> per-beam class probabilities and votes (Sec. III "Network
//!   Architecture"), sharded over replicas by `frame % replicas`.
//! - [`voting`]: predictions -> detections by joint voting (Sec. III "Voting"), with JSON-lines
//!   and UDP sinks.
//! - [`tracking`]: detections of one or more scanners -> tracks (`drow_core::track`).
//!
//! **End of stream.** Every stage forwards the end-of-stream marker. In lossless mode (an
//! evaluation replay) a stage exits after forwarding it, so a launched replay finishes as a
//! whole; in real-time mode stages keep running and follow the next stream (a restarted source).
//!
//! **Drops.** Each stage counts the frames its input never saw ([`drow_ipc::transport::InputStats`])
//! and the frames it refused (wrong shape, unknown scan); both are logged at `debug` level every
//! [`REPORT_EVERY`] and printed in the one-line summary at exit.

pub mod cutouts;
pub mod tracking;
pub mod voting;

use drow_core::error::{Error, Result};
use drow_ipc::contract::{FrameHeader, Mode, Stage, Topic};
use drow_ipc::transport::{Frame, Input, InputStats, Next, Output, TransportOptions};
use std::time::{Duration, Instant};

/// How often a stage logs its counters at `debug` level.
pub const REPORT_EVERY: Duration = Duration::from_secs(5);
/// Longest single wait for input; stages look at their other duties this often.
pub(crate) const POLL: Duration = Duration::from_millis(50);

/// Which share of the frames a replica of a stage takes: `frame % replicas == replica`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This replica, `0..replicas`.
    pub replica: usize,
    /// Number of replicas of the stage.
    pub replicas: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { replica: 0, replicas: 1 }
    }
}

impl Shard {
    /// A checked shard.
    pub fn new(replica: usize, replicas: usize) -> Result<Self> {
        if replicas == 0 || replica >= replicas {
            return Err(Error::Invalid(format!("replica {replica} of {replicas}: need 0 <= replica < replicas")));
        }
        Ok(Shard { replica, replicas })
    }

    /// From `DROW_REPLICA` / `DROW_REPLICAS` (set by the launcher); one replica when unset.
    pub fn from_env() -> Result<Self> {
        Self::new(env_number("DROW_REPLICA", 0)?, env_number("DROW_REPLICAS", 1)?)
    }

    /// True if this replica processes `frame`.
    pub fn takes(&self, frame: u64) -> bool {
        frame % self.replicas as u64 == self.replica as u64
    }
}

/// The arguments every stage binary takes first (the launcher's stage contract).
#[derive(Clone, Debug, clap::Args)]
pub struct StageArgs {
    /// Service prefix: services are drow/<prefix>/scans, .../cutouts, ...
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// realtime (latest frame wins) or lossless (nothing lost; evaluation replays). Every stage
    /// of a prefix must use the same.
    #[arg(long, default_value = "realtime")]
    pub mode: Mode,
    /// Lossless mode: subscribers of this stage's output to wait for before the first frame
    /// (e.g. the number of inference replicas, for the cutout builder).
    #[arg(long, default_value_t = 1)]
    pub min_subscribers: usize,
    /// Low-latency wait: poll the input for this many microseconds either side of the moment
    /// the next frame is due instead of sleeping (costs about 2 * spin / period of a core, up to
    /// 4 times that while frames come off their tick; 0 always sleeps)
    /// [default: $DROW_SPIN_US (the launch config's spin_us) or 0].
    #[arg(long, value_name = "US")]
    pub spin_us: Option<u64>,
}

/// The environment variable the launcher sets from the launch config's `spin_us`.
pub const SPIN_ENV: &str = "DROW_SPIN_US";
/// The environment variable in which the launcher tells a process how often it was restarted.
pub const RESTART_ENV: &str = "DROW_RESTART";

/// True if the launcher restarted this process (`DROW_RESTART` > 0): its sinks append to what
/// its predecessor wrote instead of starting the files over.
pub fn restarted() -> Result<bool> {
    Ok(env_number::<u32>(RESTART_ENV, 0)? > 0)
}

/// A number from the environment (set by the launcher), `default` when unset.
fn env_number<N: std::str::FromStr>(name: &str, default: N) -> Result<N> {
    match std::env::var(name) {
        Ok(v) => v.trim().parse().map_err(|_| Error::Invalid(format!("environment {name}={v:?} is not a number"))),
        Err(_) => Ok(default),
    }
}

impl StageArgs {
    /// The transport options these arguments ask for; `--spin-us` falls back to
    /// `$DROW_SPIN_US`, which must then be a number.
    pub fn transport(&self) -> Result<TransportOptions> {
        let spin_us = match self.spin_us {
            Some(us) => us,
            None => env_number(SPIN_ENV, 0)?,
        };
        Ok(TransportOptions {
            min_subscribers: self.min_subscribers,
            spin: Duration::from_micros(spin_us),
            ..TransportOptions::with_mode(self.mode)
        })
    }
}

/// What a stage did, printed as its one-line exit summary.
#[derive(Clone, Debug, PartialEq)]
pub struct StageSummary {
    /// The stage.
    pub stage: Stage,
    /// Counters of its main input.
    pub input: InputStats,
    /// Frames published.
    pub published: u64,
    /// Frames refused (malformed or inconsistent input), each logged.
    pub rejected: u64,
    /// Frames left to other replicas.
    pub other_shards: u64,
    /// Total processing time (receive to publish), for the mean.
    pub busy: Duration,
    /// Wall time of the loop.
    pub elapsed: Duration,
    /// True if the loop ended at an end-of-stream marker (rather than a signal).
    pub completed: bool,
}

impl StageSummary {
    pub fn new(stage: Stage) -> Self {
        StageSummary {
            stage,
            input: InputStats::default(),
            published: 0,
            rejected: 0,
            other_shards: 0,
            busy: Duration::ZERO,
            elapsed: Duration::ZERO,
            completed: false,
        }
    }
}

impl std::fmt::Display for StageSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let secs = self.elapsed.as_secs_f64();
        let mean_ms = 1e3 * self.busy.as_secs_f64() / self.published.max(1) as f64;
        write!(
            f,
            "{}: received {}, published {} in {secs:.1} s ({:.1} Hz, {mean_ms:.2} ms/frame), dropped {} (input gaps), rejected {}, upstream restarts {}",
            self.stage.name(),
            self.input.received,
            self.published,
            if secs > 0.0 { self.published as f64 / secs } else { 0.0 },
            self.input.dropped,
            self.rejected,
            self.input.restarts,
        )?;
        if let Some(polled) = self.input.polled {
            write!(f, ", low-latency wait caught {polled} of {} by polling", self.input.received)?;
        }
        if self.other_shards > 0 {
            write!(f, ", left to other replicas {}", self.other_shards)?;
        }
        if self.completed {
            write!(f, ", stream ended")?;
        }
        Ok(())
    }
}

/// What a stage's handler wants after an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    /// Keep going.
    Continue,
    /// Leave the loop (the stream ended in lossless mode).
    Finish,
}

/// One thing the driver hands to a stage.
pub(crate) enum Event<'a, T: Topic> {
    Frame(&'a Frame<T>),
    End(FrameHeader),
    /// Nothing arrived within the poll interval.
    Idle,
}

/// [`drive`] for a stage with one output that only handles frames: an end-of-stream marker is
/// passed downstream (a lossless pipeline then finishes, a realtime one waits for the next
/// stream) and an idle poll lets new subscribers of the output attach.
pub fn drive_frames<T: Topic, U: Topic>(
    input: &mut Input<T>,
    output: &mut Output<U>,
    mode: Mode,
    summary: &mut StageSummary,
    mut frame: impl FnMut(&Frame<T>, &mut Output<U>, &mut StageSummary) -> Result<Flow>,
) -> Result<()> {
    drive(input, summary, |event, summary| match event {
        Event::Frame(f) => frame(f, output, summary),
        Event::End(h) => {
            output.end_of_stream(&h)?;
            Ok(if mode == Mode::Lossless { Flow::Finish } else { Flow::Continue })
        }
        Event::Idle => {
            output.attach_new_subscribers();
            Ok(Flow::Continue)
        }
    })
}

/// The common stage loop: waits on `input`, hands every event to `handle`, logs counters
/// periodically, stops on a signal (or when `handle` says so) and fills `summary`.
pub(crate) fn drive<T: Topic>(
    input: &mut Input<T>,
    summary: &mut StageSummary,
    mut handle: impl FnMut(Event<'_, T>, &mut StageSummary) -> Result<Flow>,
) -> Result<()> {
    let start = Instant::now();
    let mut last_report = Instant::now();
    let result = loop {
        if last_report.elapsed() >= REPORT_EVERY {
            last_report = Instant::now();
            summary.input = input.stats();
            tracing::debug!("{summary}");
        }
        let flow = match input.next(POLL) {
            Ok(Next::Frame(frame)) => {
                let t0 = Instant::now();
                let published = summary.published;
                let flow = handle(Event::Frame(&frame), summary);
                if summary.published > published {
                    summary.busy += t0.elapsed();
                }
                flow
            }
            Ok(Next::EndOfStream(h)) => handle(Event::End(h), summary),
            Ok(Next::Timeout) => handle(Event::Idle, summary),
            Ok(Next::Shutdown) => break Ok(()),
            Err(e) => Err(e),
        };
        match flow {
            Ok(Flow::Continue) => {}
            Ok(Flow::Finish) => {
                summary.completed = true;
                break Ok(());
            }
            Err(Error::Shutdown) => break Ok(()),
            Err(e) => break Err(e),
        }
    };
    summary.input = input.stats();
    summary.elapsed = start.elapsed();
    result
}

/// Opens a JSON-lines sink: `-` is stdout (the returned flag says so, so that the stage's
/// summary goes to stderr instead), anything else a file whose directory is created. A
/// [`restarted`] process appends to the file (after cutting off a line its predecessor was
/// killed in the middle of); otherwise the file starts over.
pub fn open_jsonl(path: &std::path::Path) -> Result<(Box<dyn std::io::Write + Send>, bool)> {
    if path.as_os_str() == "-" {
        return Ok((Box::new(std::io::stdout()), true));
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let file = if restarted()? && path.is_file() {
        let whole = complete_lines_len(path)?;
        let file = std::fs::OpenOptions::new().append(true).open(path).map_err(|e| Error::io(path, e))?;
        file.set_len(whole).map_err(|e| Error::io(path, e))?;
        file
    } else {
        std::fs::File::create(path).map_err(|e| Error::io(path, e))?
    };
    Ok((Box::new(std::io::BufWriter::new(file)), false))
}

/// The `seq` of the last complete line of a JSON-lines sink, if the file has one.
pub fn last_jsonl_seq(path: &std::path::Path) -> Result<Option<u64>> {
    if !path.is_file() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let whole = &bytes[..complete_lines_len(path)? as usize];
    let Some(last) = whole.split(|&b| b == b'\n').rev().find(|l| !l.is_empty()) else { return Ok(None) };
    let value: serde_json::Value = serde_json::from_slice(last).map_err(|e| Error::Invalid(format!("{}: last line: {e}", path.display())))?;
    Ok(value.get("seq").and_then(|s| s.as_u64()))
}

/// The length of `path` up to and including its last newline.
fn complete_lines_len(path: &std::path::Path) -> Result<u64> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i as u64 + 1))
}

/// Logs a refused frame: the first few at `error`, the rest at `debug` (a misconfigured peer
/// must not flood the log), and counts it.
pub fn reject(summary: &mut StageSummary, header: &FrameHeader, why: &str) {
    summary.rejected += 1;
    if summary.rejected <= 5 {
        tracing::error!("{}: refused frame {} (seq {}): {why}", summary.stage.name(), header.frame, header.seq);
    } else {
        tracing::debug!("{}: refused frame {} (seq {}): {why}", summary.stage.name(), header.frame, header.seq);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_frames() {
        let shards: Vec<Shard> = (0..3).map(|r| Shard::new(r, 3).unwrap()).collect();
        for frame in 0..30u64 {
            assert_eq!(shards.iter().filter(|s| s.takes(frame)).count(), 1, "frame {frame} taken exactly once");
        }
        assert!(Shard::default().takes(7));
        assert!(Shard::new(3, 3).is_err());
        assert!(Shard::new(0, 0).is_err());
    }
}
