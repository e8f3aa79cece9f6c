//! Latency profiling of a running service set from the header stage timestamps
//! ([`drow_ipc::contract::StageRecord`], `CLOCK_MONOTONIC` on one machine): per stage processing
//! time, per hop transport latency, end to end latency, throughput per topic and drop counters;
//! optionally a Chrome/Perfetto trace (JSON trace events, one slice per stage per frame).
//!
//! [`spawn_collectors`] subscribes to topics of a prefix (one thread and node each, so that no
//! topic waits for another) and streams [`Observation`]s; [`Profiler`] turns them into a
//! [`Report`], from every topic or ([`Profiler::observing`]) from the outputs alone. `drow
//! profile`, `drow demo` and the pipeline bench use them.

use crossbeam::channel::{self, Receiver, Sender};
use drow_core::error::{Error, Result};
use drow_ipc::contract::{monotonic_ns, Cutouts, DetectionRecord, Detections, FrameHeader, Mode, Predictions, Scans, Stage, Topic, TrackedObject, Tracks, STAGE_COUNT};
use drow_ipc::transport::{Next, StageNode, TransportOptions};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// One sample seen on a topic.
#[derive(Clone, Debug)]
pub struct Observation {
    /// The stage that published it (which topic it came from).
    pub stage: Stage,
    /// Its header.
    pub header: FrameHeader,
    /// When the collector took it (`CLOCK_MONOTONIC` ns).
    pub received_ns: u64,
    /// The detections, for the `detections` topic (empty otherwise).
    pub detections: Vec<DetectionRecord>,
    /// The tracks, for the `tracks` topic (empty otherwise).
    pub tracks: Vec<TrackedObject>,
    /// The ranges, for the `scans` topic (empty otherwise).
    pub ranges: Vec<f32>,
}

/// Collector threads of one prefix; dropping it (or [`Collectors::stop`]) ends them.
pub struct Collectors {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<Result<()>>>,
}

impl Collectors {
    /// Stops the threads and reports the first error one of them hit.
    pub fn stop(mut self) -> Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        let mut first = Ok(());
        for t in self.threads.drain(..) {
            let r = t.join().map_err(|_| Error::Invalid("a collector thread panicked".into())).and_then(|r| r);
            if first.is_ok() {
                first = r;
            }
        }
        first
    }
}

impl Drop for Collectors {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Subscribes to `topics` (publishing stages) of `prefix` in `mode` as an outside consumer and
/// sends every sample's header to the returned channel (one sender per collector thread,
/// unbounded: a slow reader must not hold back a lossless pipeline). Returns once all are
/// subscribed.
pub fn spawn_collectors(prefix: &str, mode: Mode, topics: &[Stage]) -> Result<(Collectors, Receiver<Observation>)> {
    let (tx, rx) = channel::unbounded();
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();
    let (ready_tx, ready_rx) = channel::bounded::<Result<()>>(topics.len());
    for &stage in topics {
        let (tx, stop, ready, prefix) = (tx.clone(), stop.clone(), ready_tx.clone(), prefix.to_string());
        let thread = move || match stage {
            Stage::ScanIngest => collect::<Scans>(&prefix, mode, tx, stop, ready, |r| Payload { ranges: r.to_vec(), ..Payload::none(r) }),
            Stage::CutoutBuilder => collect::<Cutouts>(&prefix, mode, tx, stop, ready, Payload::none),
            Stage::InferenceWorker => collect::<Predictions>(&prefix, mode, tx, stop, ready, Payload::none),
            Stage::VotingPublisher | Stage::External => {
                collect::<Detections>(&prefix, mode, tx, stop, ready, |d| Payload { detections: d.to_vec(), ..Payload::none(d) })
            }
            Stage::Tracker => collect::<Tracks>(&prefix, mode, tx, stop, ready, |t| Payload { tracks: t.to_vec(), ..Payload::none(t) }),
        };
        threads.push(
            std::thread::Builder::new()
                .name(format!("collect-{}", stage.name()))
                .spawn(thread)
                .map_err(|e| Error::Invalid(format!("cannot start a collector thread: {e}")))?,
        );
    }
    drop(ready_tx);
    let collectors = Collectors { stop, threads };
    for _ in topics {
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(Error::Invalid("a collector thread died while subscribing".into())),
        }
    }
    Ok((collectors, rx))
}

/// What a collector keeps of a sample's payload.
struct Payload {
    detections: Vec<DetectionRecord>,
    tracks: Vec<TrackedObject>,
    ranges: Vec<f32>,
}

impl Payload {
    fn none<I>(_: &[I]) -> Self {
        Payload { detections: Vec::new(), tracks: Vec::new(), ranges: Vec::new() }
    }
}

fn collect<T: Topic>(
    prefix: &str,
    mode: Mode,
    tx: Sender<Observation>,
    stop: Arc<AtomicBool>,
    ready: Sender<Result<()>>,
    keep: impl Fn(&[T::Item]) -> Payload,
) -> Result<()> {
    // Node and port live on this thread (iceoryx2 ports stay with their node's thread).
    let opened = StageNode::new(Stage::External, prefix, TransportOptions::with_mode(mode)).and_then(|n| Ok((n.input::<T>()?, n)));
    let (mut input, _node) = match opened {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            v
        }
        Err(e) => {
            let msg = e.to_string();
            let _ = ready.send(Err(e));
            return Err(Error::Invalid(msg));
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let obs = match input.next(Duration::from_millis(50))? {
            // Sent again by an exactly-once source: seen (or published) before.
            Next::Frame(f) if f.header().is_replayed() => continue,
            Next::Frame(f) => {
                let Payload { detections, tracks, ranges } = keep(f.payload());
                Observation { stage: T::PUBLISHER, header: *f.header(), received_ns: f.received_ns(), detections, tracks, ranges }
            }
            Next::EndOfStream(h) => {
                Observation { stage: T::PUBLISHER, header: h, received_ns: monotonic_ns(), detections: Vec::new(), tracks: Vec::new(), ranges: Vec::new() }
            }
            Next::Timeout => continue,
            Next::Shutdown => break,
        };
        if tx.send(obs).is_err() {
            break;
        }
    }
    Ok(())
}

/// Names of the measured intervals, in table order.
const HOPS: [&str; STAGE_COUNT] = [
    "  hop -> scan-ingest",
    "  hop scans -> cutout-builder",
    "  hop cutouts -> inference-worker",
    "  hop predictions -> voting-publisher",
    "  hop detections -> tracker",
];
const END_TO_END: &str = "end to end (scan read -> detections out)";
const END_TO_END_TRACKS: &str = "end to end (scan read -> tracks out)";
const DELIVERY: &str = "  hop detections -> this consumer";
const TRACK_DELIVERY: &str = "  hop tracks -> this consumer";

/// Latency percentiles of one interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// What was measured.
    pub name: String,
    /// Samples.
    pub count: usize,
    /// Median, 90th, 99th percentile and maximum, ns.
    pub p50_ns: u64,
    /// 90th percentile, ns.
    pub p90_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

/// Frames seen on one topic.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicRate {
    /// The publishing stage.
    pub stage: Stage,
    /// Frames seen (end-of-stream markers not counted).
    pub frames: u64,
    /// Frames per second between the first and the last.
    pub hz: f64,
}

/// What [`Profiler::report`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Per stage and per hop, then end to end.
    pub rows: Vec<Row>,
    /// Per topic.
    pub topics: Vec<TopicRate>,
    /// The latest drop counter of each stage (frames its input never saw, this stream).
    pub dropped: [u64; STAGE_COUNT],
}

impl Report {
    /// The row of a stage's processing time.
    pub fn stage(&self, stage: Stage) -> Option<&Row> {
        self.rows.iter().find(|r| r.name == stage.name())
    }
    /// The end-to-end row (scan read to detections out).
    pub fn end_to_end(&self) -> Option<&Row> {
        self.rows.iter().find(|r| r.name == END_TO_END)
    }
    /// The end-to-end row of the tracks (scan read to tracks out).
    pub fn end_to_end_tracks(&self) -> Option<&Row> {
        self.rows.iter().find(|r| r.name == END_TO_END_TRACKS)
    }
    /// The rows of the transport hops between stages.
    pub fn hops(&self) -> impl Iterator<Item = &Row> {
        self.rows.iter().filter(|r| r.name.starts_with("  hop"))
    }
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{:<42} {:>7} {:>10} {:>10} {:>10} {:>10}", "latency (ms)", "frames", "p50", "p90", "p99", "max")?;
        for r in &self.rows {
            writeln!(f, "{:<42} {:>7} {:>10.3} {:>10.3} {:>10.3} {:>10.3}", r.name, r.count, ms(r.p50_ns), ms(r.p90_ns), ms(r.p99_ns), ms(r.max_ns))?;
        }
        writeln!(f, "{:<42} {:>7} {:>10} {:>10}", "topic", "frames", "Hz", "dropped")?;
        for t in &self.topics {
            let dropped = t.stage.index().map_or(0, |i| self.dropped[i]);
            writeln!(f, "{:<42} {:>7} {:>10.2} {:>10}", format!("{} (by {})", topic_name(t.stage), t.stage.name()), t.frames, t.hz, dropped)?;
        }
        Ok(())
    }
}

fn topic_name(stage: Stage) -> &'static str {
    match stage {
        Stage::ScanIngest => Scans::NAME,
        Stage::CutoutBuilder => Cutouts::NAME,
        Stage::InferenceWorker => Predictions::NAME,
        Stage::Tracker => Tracks::NAME,
        _ => Detections::NAME,
    }
}

/// Nearest-rank percentile of sorted values.
pub fn percentile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((q / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// Accumulates observations into latency series, rates and (optionally) trace slices.
pub struct Profiler {
    /// Per topic k, the first stage whose figures its samples give (k itself unless the topics
    /// below it are not watched: a header carries every upstream stage's stamps).
    accounted_from: [usize; STAGE_COUNT],
    series: BTreeMap<usize, (String, Vec<u64>)>,
    topics: BTreeMap<usize, (Stage, u64, u64, u64)>,
    dropped: [u64; STAGE_COUNT],
    trace: Option<Vec<TraceSlice>>,
    traced: HashSet<(u64, u64, usize)>,
}

/// One stage's work on one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TraceSlice {
    stage: usize,
    stream_id: u64,
    frame: u64,
    seq: u64,
    start_ns: u64,
    end_ns: u64,
}

impl Profiler {
    /// A profiler; `trace` keeps per-frame slices for [`Self::write_trace`].
    /// Assumes every stage's topic is watched ([`spawn_collectors`] with [`Stage::PIPELINE`]).
    pub fn new(trace: bool) -> Self {
        Self::observing(trace, &Stage::PIPELINE)
    }

    /// A profiler fed by collectors on `topics` only: a topic's samples also give the figures of
    /// the unwatched stages before it, from the stamps their headers carry. Watching only the
    /// last topic leaves the services one subscriber each, so the hops measured are the ones a
    /// set without a profiler has (each extra subscriber is one more wake-up on every publish);
    /// what it cannot give is the rate of the unwatched topics and the frames dropped after them.
    pub fn observing(trace: bool, topics: &[Stage]) -> Self {
        let mut from = [0; STAGE_COUNT];
        let mut next = 0;
        for k in 0..STAGE_COUNT {
            from[k] = next;
            if topics.iter().any(|s| s.index() == Some(k)) {
                next = k + 1;
            }
        }
        Profiler {
            accounted_from: from,
            series: BTreeMap::new(),
            topics: BTreeMap::new(),
            dropped: [0; STAGE_COUNT],
            trace: trace.then(Vec::new),
            traced: HashSet::new(),
        }
    }

    fn record(&mut self, order: usize, name: &str, value: u64) {
        self.series.entry(order).or_insert_with(|| (name.to_string(), Vec::new())).1.push(value);
    }

    /// Accounts one sample: on the topic of stage k, the hop into k and k's processing time;
    /// on `detections` also end to end and the delivery to this consumer.
    pub fn observe(&mut self, obs: &Observation) {
        let h = &obs.header;
        let Some(k) = obs.stage.index() else { return };
        if h.is_end_of_stream() {
            return;
        }
        let t = self.topics.entry(k).or_insert((obs.stage, 0, obs.received_ns, obs.received_ns));
        t.1 += 1;
        t.3 = obs.received_ns;
        for (j, rec) in h.stages.iter().enumerate().take(k + 1) {
            self.dropped[j] = rec.dropped;
        }
        let stamped = |j: usize| h.stages[j].received_ns != 0 && h.stages[j].published_ns >= h.stages[j].received_ns;
        if !stamped(k) {
            return;
        }
        for j in (self.accounted_from[k]..=k).filter(|&j| stamped(j)) {
            let rec = h.stages[j];
            if j > 0 {
                let prev = h.stages[j - 1].published_ns;
                if prev != 0 && rec.received_ns >= prev {
                    self.record(2 * j, HOPS[j], rec.received_ns - prev);
                }
            }
            self.record(2 * j + 1, Stage::PIPELINE[j].name(), rec.published_ns - rec.received_ns);
        }
        let rec = h.stages[k];
        let last_hops = match obs.stage {
            Stage::VotingPublisher => Some((0, END_TO_END, DELIVERY)),
            Stage::Tracker => Some((1, END_TO_END_TRACKS, TRACK_DELIVERY)),
            _ => None,
        };
        if let Some((i, end_to_end, delivery)) = last_hops {
            if let Some(e2e) = h.latency_to(obs.stage) {
                self.record(100 + i, end_to_end, e2e);
            }
            if obs.received_ns >= rec.published_ns {
                self.record(2 * STAGE_COUNT + i, delivery, obs.received_ns - rec.published_ns);
            }
        }
        if let Some(trace) = &mut self.trace {
            for (j, r) in h.stages.iter().enumerate().take(k + 1) {
                if r.received_ns != 0 && r.published_ns >= r.received_ns && self.traced.insert((h.stream_id, h.frame, j)) {
                    trace.push(TraceSlice { stage: j, stream_id: h.stream_id, frame: h.frame, seq: h.seq, start_ns: r.received_ns, end_ns: r.published_ns });
                }
            }
        }
    }

    /// The percentiles and rates so far.
    pub fn report(&self) -> Report {
        let rows = self
            .series
            .values()
            .map(|(name, values)| {
                let mut v = values.clone();
                v.sort_unstable();
                Row {
                    name: name.clone(),
                    count: v.len(),
                    p50_ns: percentile(&v, 50.0),
                    p90_ns: percentile(&v, 90.0),
                    p99_ns: percentile(&v, 99.0),
                    max_ns: v.last().copied().unwrap_or(0),
                }
            })
            .collect();
        let topics = self
            .topics
            .values()
            .map(|&(stage, frames, first, last)| {
                let secs = last.saturating_sub(first) as f64 * 1e-9;
                TopicRate { stage, frames, hz: if secs > 0.0 { (frames.saturating_sub(1)) as f64 / secs } else { 0.0 } }
            })
            .collect();
        Report { rows, topics, dropped: self.dropped }
    }

    /// Writes the Chrome/Perfetto trace (`chrome://tracing`, ui.perfetto.dev): one track per
    /// stage, one slice per frame, named by frame and carrying `seq` and the stream.
    pub fn write_trace(&self, path: &Path) -> Result<()> {
        let slices = self.trace.as_deref().unwrap_or_default();
        let origin = slices.iter().map(|s| s.start_ns).min().unwrap_or(0);
        let mut events: Vec<serde_json::Value> = Stage::PIPELINE
            .iter()
            .enumerate()
            .map(|(i, s)| serde_json::json!({"ph": "M", "name": "thread_name", "pid": 1, "tid": i + 1, "args": {"name": s.name()}}))
            .collect();
        events.push(serde_json::json!({"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "drow pipeline"}}));
        events.extend(slices.iter().map(|s| {
            serde_json::json!({
                "ph": "X",
                "name": format!("frame {}", s.frame),
                "cat": Stage::PIPELINE[s.stage].name(),
                "pid": 1,
                "tid": s.stage + 1,
                "ts": (s.start_ns - origin) as f64 / 1e3,
                "dur": (s.end_ns - s.start_ns) as f64 / 1e3,
                "args": {"frame": s.frame, "seq": s.seq, "stream_id": format!("{:x}", s.stream_id)},
            })
        }));
        let doc = serde_json::json!({"traceEvents": events, "displayTimeUnit": "ms"});
        std::fs::write(path, doc.to_string()).map_err(|e| Error::io(path, e))
    }
}

#[cfg(test)]
mod tests {
    use drow_core::sensor::SensorProfile;
    use drow_ipc::contract::SensorGeometry;
    use super::*;

    fn header(frame: u64, base: u64) -> FrameHeader {
        let mut h = FrameHeader::new(1, frame, frame, 0, SensorGeometry::from_profile(&SensorProfile::drow_s300()));
        // ingest 0..10 us, hop 5, cutouts 15..35, hop 5, inference 40..1040, hop 10, voting
        // 1050..1060, hop 20, tracker 1080..1100 (us)
        let stamps = [(0, 10), (15, 35), (40, 1040), (1050, 1060), (1080, 1100)];
        for (rec, (a, b)) in h.stages.iter_mut().zip(stamps) {
            rec.received_ns = base + a * 1000;
            rec.published_ns = base + b * 1000;
        }
        h.stages[2].dropped = 3;
        h
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!((percentile(&v, 50.0), percentile(&v, 90.0), percentile(&v, 99.0)), (50, 90, 99));
        assert_eq!(percentile(&[7], 99.0), 7);
        assert_eq!(percentile(&[], 50.0), 0);
    }

    #[test]
    fn stages_hops_and_end_to_end_come_from_the_stamps() {
        let mut p = Profiler::new(true);
        for f in 0..10u64 {
            let h = header(f, 1_000_000_000 + f * 100_000_000);
            let seen = |stage: Stage, after_ns: u64| Observation { stage, header: h, received_ns: after_ns, detections: vec![], tracks: vec![], ranges: vec![] };
            p.observe(&seen(Stage::ScanIngest, h.stages[0].published_ns + 2000));
            p.observe(&seen(Stage::VotingPublisher, h.stages[3].published_ns + 3000));
            p.observe(&seen(Stage::Tracker, h.stages[4].published_ns + 4000));
        }
        let r = p.report();
        assert_eq!(r.stage(Stage::ScanIngest).unwrap().p50_ns, 10_000);
        assert_eq!(r.stage(Stage::VotingPublisher).unwrap().max_ns, 10_000);
        assert_eq!(r.end_to_end().unwrap().p99_ns, 1_060_000);
        let hops: Vec<u64> = r.hops().map(|h| h.p50_ns).collect();
        assert_eq!(hops, [10_000, 20_000, 3000, 4000], "predictions -> voting, detections -> tracker, then the deliveries to the consumer");
        assert_eq!(r.stage(Stage::Tracker).unwrap().p50_ns, 20_000);
        assert_eq!(r.end_to_end_tracks().unwrap().max_ns, 1_100_000);
        assert_eq!(r.topics[0].frames, 10);
        assert!((r.topics[0].hz - 10.0).abs() < 1e-9);
        assert_eq!(r.dropped[2], 3);
        let text = r.to_string();
        assert!(text.contains("end to end") && text.contains("p99") && text.contains("scans (by scan-ingest)"), "{text}");

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.json");
        p.write_trace(&path).unwrap();
        let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let slices: Vec<&serde_json::Value> = doc["traceEvents"].as_array().unwrap().iter().filter(|e| e["ph"] == "X").collect();
        assert_eq!(slices.len(), 10 * 5, "one slice per stage per frame, none twice");
        assert_eq!(slices.iter().find(|s| s["cat"] == "inference-worker").unwrap()["dur"], 1000.0);
    }

    #[test]
    fn a_profiler_watching_fewer_topics_reads_the_others_from_the_headers() {
        let mut p = Profiler::observing(false, &[Stage::ScanIngest, Stage::VotingPublisher]);
        for f in 0..10u64 {
            let h = header(f, 1_000_000_000 + f * 100_000_000);
            let seen = |stage: Stage, after_ns: u64| Observation { stage, header: h, received_ns: after_ns, detections: vec![], tracks: vec![], ranges: vec![] };
            p.observe(&seen(Stage::ScanIngest, h.stages[0].published_ns + 2000));
            p.observe(&seen(Stage::VotingPublisher, h.stages[3].published_ns + 3000));
        }
        let r = p.report();
        let stage_ms = |s: Stage| r.stage(s).map(|row| (row.count, row.p50_ns));
        assert_eq!(stage_ms(Stage::ScanIngest), Some((10, 10_000)), "from its own topic, once per frame");
        assert_eq!(stage_ms(Stage::CutoutBuilder), Some((10, 20_000)), "from the detections' headers");
        assert_eq!(stage_ms(Stage::InferenceWorker), Some((10, 1_000_000)));
        assert_eq!(stage_ms(Stage::Tracker), None, "downstream of every watched topic");
        let hops: Vec<(usize, u64)> = r.hops().map(|h| (h.count, h.p50_ns)).collect();
        assert_eq!(hops, [(10, 5000), (10, 5000), (10, 10_000), (10, 3000)], "scans -> cutouts, cutouts -> inference, predictions -> voting, delivery");
        assert_eq!(r.topics.len(), 2, "rates only of the watched topics");
    }
}
