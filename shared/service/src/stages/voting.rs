//! The voting-publisher stage: per-beam predictions in, detections out (paper Sec. III
//! "Voting": every beam votes for an object centre with its class distribution; votes are
//! accumulated on a grid, blurred, and local maxima become detections — [`drow_core::voting::Voter`]).
//!
//! Votes are window-frame offsets, so turning them into positions needs the scan's ranges: the
//! stage also subscribes to `scans` and keeps the recent scans ([`ScanHistory`]) keyed by
//! `(stream_id, frame)`. In lossless mode that subscription takes part in the back-pressure, so
//! `scan-ingest` must wait for both of its subscribers (`--min-subscribers 2`; the shipped
//! lossless launch configs do).
//!
//! **Order.** With several inference workers predictions arrive out of order. In lossless mode
//! the stage re-orders them: frames are processed strictly in `frame` order (a frame that never
//! comes — refused upstream — is skipped once the end of the stream is known, or when more than
//! [`REORDER_LIMIT`] later frames wait), and each frame's `dropped` stamp counts the frames given
//! up before it rather than the out-of-order gaps its input saw. In real-time mode frames are processed as they come
//! (at most `replicas - 1` frames out of order), which keeps latency minimal.
//!
//! With `--static-scene` the detections then pass [`drow_core::voting::static_scene`]: it keeps
//! the scans of the last few seconds, fed in the order frames are voted.
//!
//! Outputs: the `detections` topic ([`DetectionRecord`] slice, DROW and ROS positions), and
//! optionally JSON lines in `drow eval`'s format ([`drow_core::detections::Detection`], told the
//! sequence name) and a UDP datagram per frame ([`udp_datagram`]).

use drow_core::error::{Error, Result};
use drow_core::sensor::SensorProfile;
use drow_core::voting::{window_votes_to_xy, StaticScene, StaticSceneParams, VoteDetection, Voter};
use drow_ipc::contract::{flags, split_predictions, DetectionRecord, Detections, FrameHeader, Mode, Predictions, Scans, SensorGeometry, Stage, TensorShape};
use drow_ipc::transport::{shutdown_requested, Input, Next, Output, StageNode, TransportOptions, LOSSLESS_BUFFER, REALTIME_MAX_BUFFER};
use std::collections::{BTreeMap, HashSet, VecDeque};
use std::io::Write;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use super::{drive, reject, Event, Flow, StageSummary};

/// Scans kept for frames whose predictions are still on their way.
pub const SCAN_HISTORY: usize = 256;
/// Lossless mode: later frames that may wait for a missing one before it is given up.
pub const REORDER_LIMIT: usize = 64;
/// Lossless mode: how long to wait for a frame's scan, and for missing frames after the end.
const LOSSLESS_WAIT: Duration = Duration::from_secs(2);

/// One kept scan.
struct KeptScan {
    stream_id: u64,
    frame: u64,
    ranges: Vec<f32>,
}

/// Recent scans by `(stream_id, frame)`, filled by a receiving thread.
///
/// Real-time: the oldest scan makes room for a new one. Lossless: a full history stops
/// receiving (back-pressure) until processed frames free it.
pub struct ScanHistory {
    scans: VecDeque<KeptScan>,
    capacity: usize,
    lossless: bool,
}

impl ScanHistory {
    /// An empty history.
    pub fn new(capacity: usize, mode: Mode) -> Self {
        ScanHistory { scans: VecDeque::with_capacity(capacity), capacity: capacity.max(1), lossless: mode == Mode::Lossless }
    }

    /// Scans held.
    pub fn len(&self) -> usize {
        self.scans.len()
    }

    /// True if no scan is held.
    pub fn is_empty(&self) -> bool {
        self.scans.is_empty()
    }

    /// True if a lossless history must not take more now.
    fn blocked(&self) -> bool {
        self.lossless && self.scans.len() >= self.capacity
    }

    /// Keeps a scan (real-time: evicting the oldest when full).
    pub fn insert(&mut self, stream_id: u64, frame: u64, ranges: &[f32]) {
        let mut buf = if self.scans.len() >= self.capacity { self.scans.pop_front().map(|s| s.ranges).unwrap_or_default() } else { Vec::new() };
        buf.clear();
        buf.extend_from_slice(ranges);
        self.scans.push_back(KeptScan { stream_id, frame, ranges: buf });
    }

    /// Drops the frames of `stream_id` up to `frame` and every other stream's (lossless
    /// order: nothing older is voted any more).
    pub fn release_through(&mut self, stream_id: u64, frame: u64) {
        self.scans.retain(|s| s.stream_id == stream_id && s.frame > frame);
    }

    /// The ranges of a frame, if kept. In lossless mode the frame and everything older of its
    /// stream (and all of other streams) is released: frames are processed in order.
    pub fn take(&mut self, stream_id: u64, frame: u64) -> Option<Vec<f32>> {
        let pos = self.scans.iter().position(|s| s.stream_id == stream_id && s.frame == frame)?;
        let found = self.scans.remove(pos).map(|s| s.ranges);
        if self.lossless {
            self.release_through(stream_id, frame);
        }
        found
    }
}

type SharedHistory = Arc<(Mutex<ScanHistory>, Condvar)>;

/// Receives scans into the history until `stop` (or a signal).
fn receive_scans(mut scans: Input<Scans>, history: SharedHistory, stop: Arc<AtomicBool>) -> Result<()> {
    let (lock, cond) = &*history;
    while !stop.load(Ordering::Relaxed) {
        {
            let mut h = lock.lock().map_err(|_| Error::Invalid("scan history lock poisoned".into()))?;
            while h.blocked() && !stop.load(Ordering::Relaxed) {
                h = cond.wait_timeout(h, Duration::from_millis(50)).map_err(|_| Error::Invalid("scan history lock poisoned".into()))?.0;
            }
        }
        match scans.next(Duration::from_millis(50))? {
            Next::Frame(f) => {
                let (h, ranges) = (f.header(), f.payload());
                let mut hist = lock.lock().map_err(|_| Error::Invalid("scan history lock poisoned".into()))?;
                hist.insert(h.stream_id, h.frame, ranges);
                cond.notify_all();
            }
            Next::EndOfStream(_) | Next::Timeout => {}
            Next::Shutdown => break,
        }
    }
    Ok(())
}

/// Where detections go besides the `detections` topic.
#[derive(Default)]
pub struct Sinks {
    /// JSON lines in `drow eval`'s format, flushed after every frame.
    pub jsonl: Option<Box<dyn Write + Send>>,
    /// The sequence name written into JSON lines (the header has only `seq`).
    pub sequence_name: String,
    /// Lossless mode, a restarted voting publisher: the last scan `seq` its predecessor wrote
    /// to the JSON-lines file; frames up to it are not written again.
    pub written_through_seq: Option<u64>,
    /// One JSON datagram per frame.
    pub udp: Option<UdpSink>,
}

/// Sends one JSON datagram per frame to a fixed address.
pub struct UdpSink {
    socket: UdpSocket,
    target: SocketAddr,
    prefix: String,
    /// Datagrams that could not be sent (no listener on loopback, oversize).
    pub failed: u64,
}

impl UdpSink {
    /// A sink to `host:port`; `prefix` is written into every datagram.
    pub fn new(target: &str, prefix: &str) -> Result<Self> {
        let addr = target
            .to_socket_addrs()
            .map_err(|e| Error::Invalid(format!("UDP sink {target}: cannot resolve ({e}); use host:port")))?
            .next()
            .ok_or_else(|| Error::Invalid(format!("UDP sink {target}: no address")))?;
        let bind = if addr.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
        let socket = UdpSocket::bind(bind).map_err(|e| Error::Invalid(format!("UDP sink {target}: cannot open a socket: {e}")))?;
        Ok(UdpSink { socket, target: addr, prefix: prefix.to_string(), failed: 0 })
    }

    fn send(&mut self, header: &FrameHeader, records: &[DetectionRecord]) {
        let datagram = udp_datagram(&self.prefix, header, records);
        if let Err(e) = self.socket.send_to(datagram.as_bytes(), self.target) {
            self.failed += 1;
            tracing::debug!("UDP sink {}: {e}", self.target);
        }
    }
}

/// The UDP datagram of one frame: `{"prefix", "stream_id", "frame", "seq", "stamp_ns",
/// "frame_id", "detections": [{"x", "y", "x_ros", "y_ros", "probs", "confidence", "class",
/// "votes"}]}` (DROW x/y, ROS x/y in metres).
pub fn udp_datagram(prefix: &str, header: &FrameHeader, records: &[DetectionRecord]) -> String {
    let dets: Vec<serde_json::Value> = records
        .iter()
        .map(|r| {
            serde_json::json!({
                "x": r.x, "y": r.y, "x_ros": r.x_ros, "y_ros": r.y_ros,
                "probs": r.probs, "confidence": r.confidence, "class": r.class, "votes": r.votes,
            })
        })
        .collect();
    serde_json::json!({
        "prefix": prefix,
        "stream_id": header.stream_id,
        "frame": header.frame,
        "seq": header.seq,
        "stamp_ns": header.stamp_ns,
        "frame_id": header.frame_id.as_str(),
        "detections": dets,
    })
    .to_string()
}

/// What turns a frame's predictions into its detections.
pub struct Voting {
    pub voter: Voter,
    /// Static-scene suppression after the voting, if asked for.
    pub static_scene: Option<StaticScene>,
    /// The model's operating thresholds, which flag the detections to show by default.
    pub thresholds: drow_core::model::OperatingThresholds,
}

/// The voting state between frames.
struct VotingState {
    voting: Voting,
    sinks: Sinks,
    history: SharedHistory,
    lossless: bool,
    sensor: Option<(SensorGeometry, SensorProfile)>,
    xy: Vec<[f64; 2]>,
    dets: Vec<VoteDetection>,
    records: Vec<DetectionRecord>,
    jsonl: Vec<drow_core::detections::Detection>,
}

impl VotingState {
    /// The scan of a frame; lossless mode waits for it a while.
    fn scan_of(&self, stream_id: u64, frame: u64) -> Result<Option<Vec<f32>>> {
        let (lock, cond) = &*self.history;
        let deadline = Instant::now() + if self.lossless { LOSSLESS_WAIT } else { Duration::ZERO };
        let mut h = lock.lock().map_err(|_| Error::Invalid("scan history lock poisoned".into()))?;
        loop {
            if let Some(r) = h.take(stream_id, frame) {
                cond.notify_all();
                return Ok(Some(r));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            h = cond.wait_timeout(h, deadline - now).map_err(|_| Error::Invalid("scan history lock poisoned".into()))?.0;
        }
    }

    /// Forgets the scans of `frame` and older (lossless: they will not be voted).
    fn release_scans(&self, stream_id: u64, frame: u64) -> Result<()> {
        let (lock, cond) = &*self.history;
        let mut h = lock.lock().map_err(|_| Error::Invalid("scan history lock poisoned".into()))?;
        h.release_through(stream_id, frame);
        cond.notify_all();
        Ok(())
    }

    /// Votes one frame and publishes its detections to the topic and the sinks. False (lossless
    /// mode only) if the frame's scan never came: the frame then counts as not arrived (a
    /// restarted voting publisher, whose predecessor took the scan with it; an exactly-once
    /// source sends both again).
    fn process(&mut self, mut header: FrameHeader, payload: &[f32], output: &mut Output<Detections>, summary: &mut StageSummary) -> Result<bool> {
        let _span = tracing::debug_span!("voting", frame = header.frame).entered();
        let n = header.sensor.n_beams as usize;
        let Some((probs, votes)) = split_predictions(payload, n) else {
            reject(summary, &header, &format!("{} prediction values for {n} beams (need {})", payload.len(), n * 6));
            return Ok(true);
        };
        let Some(ranges) = self.scan_of(header.stream_id, header.frame)? else {
            if self.lossless {
                tracing::warn!("frame {} (seq {}): its scan was not received; waiting for the frame to come again", header.frame, header.seq);
                return Ok(false);
            }
            reject(summary, &header, "its scan was not received (the scans subscription missed it)");
            return Ok(true);
        };
        if self.sensor.as_ref().is_none_or(|(g, _)| *g != header.sensor) {
            self.sensor = Some((header.sensor, header.sensor.to_profile(header.frame_id.as_str())));
        }
        let sensor = &self.sensor.as_ref().expect("set above").1;
        if let Err(e) = window_votes_to_xy(&ranges, sensor, votes.as_chunks::<2>().0, &mut self.xy) {
            reject(summary, &header, &e.to_string());
            return Ok(true);
        }
        if let Err(e) = self.voting.voter.vote_into(probs.as_chunks::<4>().0, &self.xy, &mut self.dets) {
            reject(summary, &header, &e.to_string());
            return Ok(true);
        }
        if let Some(scene) = self.voting.static_scene.as_mut() {
            if let Err(e) = scene.apply(sensor, header.stamp_ns as f64 * 1e-9, header.odom.pose(), &ranges, &mut self.dets) {
                reject(summary, &header, &e.to_string());
                return Ok(true);
            }
        }
        self.records.clear();
        let thresholds = &self.voting.thresholds;
        self.records.extend(self.dets.iter().map(|d| DetectionRecord::new(d.x, d.y, d.probs, d.votes).with_thresholds(thresholds)));
        header.shape = TensorShape::detections(self.records.len());
        // A re-sent frame's detections are published here for the first time.
        header.flags &= !flags::RESENT;
        // Lossless: the file first, so that a crash between the two leaves the frame
        // unpublished, and its re-send finds it written ([`Sinks::written_through_seq`]).
        if self.lossless {
            self.write_jsonl(&header)?;
        }
        output.publish_slice(&header, &self.records)?;
        summary.published += 1;
        if !self.lossless {
            self.write_jsonl(&header)?;
        }
        if let Some(udp) = self.sinks.udp.as_mut() {
            udp.send(&header, &self.records);
        }
        Ok(true)
    }

    /// Appends a frame's detections to the JSON-lines sink, if there is one.
    fn write_jsonl(&mut self, header: &FrameHeader) -> Result<()> {
        let Some(w) = self.sinks.jsonl.as_mut() else { return Ok(()) };
        if self.sinks.written_through_seq.is_some_and(|s| header.seq <= s) {
            return Ok(());
        }
        self.jsonl.clear();
        self.jsonl.extend(self.dets.iter().map(|d| d.to_detection(&self.sinks.sequence_name, header.seq)));
        drow_core::detections::write_jsonl(&mut *w, &self.jsonl)
            .and_then(|_| w.flush())
            .map_err(|e| Error::Invalid(format!("JSON-lines sink: {e}")))
    }
}

/// Lossless re-ordering of one stream's frames.
#[derive(Default)]
struct Reorder {
    stream_id: Option<u64>,
    next: u64,
    pending: BTreeMap<u64, (FrameHeader, Vec<f32>)>,
    end: Option<FrameHeader>,
    last_progress: Option<Instant>,
    /// Frames given up (never arrived) so far in this stream.
    skipped: u64,
}

impl Reorder {
    /// Votes frame `next` and moves on. Its drop count is stamped now, in frame order: the
    /// frames given up before it. (The input's own count at receipt would also include frames
    /// still on their way from another replica.)
    fn process_next(&mut self, mut header: FrameHeader, payload: &[f32], state: &mut VotingState, output: &mut Output<Detections>, summary: &mut StageSummary) -> Result<()> {
        if let Some(rec) = header.stage_mut(Stage::VotingPublisher) {
            rec.dropped = self.skipped;
        }
        if state.process(header, payload, output, summary)? {
            self.next += 1;
        }
        Ok(())
    }

    /// Gives up the frames from `next` to `to` (exclusive).
    fn skip_to(&mut self, to: u64) {
        self.skipped += to.saturating_sub(self.next);
        self.next = self.next.max(to);
    }
}

/// Runs the stage until a signal (or, in lossless mode, the end of the stream). The scans are
/// received on a thread of their own with its own node on `prefix` (`scan_options`: the
/// pipeline's transport options).
pub fn run(
    predictions: &mut Input<Predictions>,
    prefix: &str,
    scan_options: TransportOptions,
    output: &mut Output<Detections>,
    voting: Voting,
    sinks: Sinks,
    mode: Mode,
) -> Result<StageSummary> {
    let lossless = mode == Mode::Lossless;
    let history: SharedHistory = Arc::new((Mutex::new(ScanHistory::new(SCAN_HISTORY, mode)), Condvar::new()));
    let stop = Arc::new(AtomicBool::new(false));
    let receiver = spawn_scan_receiver(prefix, scan_options, history.clone(), stop.clone())?;
    let mut state = VotingState {
        voting,
        sinks,
        history,
        lossless,
        sensor: None,
        xy: Vec::new(),
        dets: Vec::new(),
        records: Vec::new(),
        jsonl: Vec::new(),
    };
    let mut summary = StageSummary::new(Stage::VotingPublisher);
    let mut order = Reorder::default();
    let mut ended_streams: HashSet<u64> = HashSet::new();
    let result = drive(predictions, &mut summary, |event, summary| {
        if receiver.is_finished() {
            // The scan thread ends on its own only at a signal (its `Next::Shutdown`).
            return Err(if shutdown_requested() { Error::Shutdown } else { Error::Invalid("the scans subscription stopped".into()) });
        }
        if !lossless {
            match event {
                Event::Frame(f) => {
                    state.process(f.forward(), f.payload(), output, summary)?;
                }
                Event::End(h) => {
                    // Every replica forwards the marker; pass it on once per stream.
                    if ended_streams.insert(h.stream_id) {
                        output.end_of_stream(&h)?;
                    }
                }
                Event::Idle => output.attach_new_subscribers(),
            }
            return Ok(Flow::Continue);
        }
        match event {
            Event::Frame(f) => {
                let h = f.header();
                if order.stream_id != Some(h.stream_id) {
                    flush(&mut order, &mut state, output, summary)?;
                    order = Reorder { stream_id: Some(h.stream_id), ..Default::default() };
                }
                order.last_progress = Some(Instant::now());
                tracing::trace!("frame {} (flags {:#x}): next {}, {} pending", h.frame, h.flags, order.next, order.pending.len());
                if h.is_context() {
                    // Published before (by this process or the one it replaces): move past it.
                    if h.frame >= order.next {
                        order.pending.retain(|&k, _| k > h.frame);
                        order.next = h.frame + 1;
                    }
                    state.release_scans(h.stream_id, h.frame)?;
                } else if h.frame == order.next {
                    order.process_next(f.forward(), f.payload(), &mut state, output, summary)?;
                } else if h.frame > order.next {
                    order.pending.insert(h.frame, (f.forward(), f.payload().to_vec()));
                } else if h.is_replayed() {
                    tracing::debug!("frame {} was sent again but is published already", h.frame);
                } else {
                    reject(summary, h, &format!("arrived after frame {} was published (duplicate?)", order.next - 1));
                }
                drain_in_order(&mut order, &mut state, output, summary)?;
                if order.pending.len() > REORDER_LIMIT {
                    tracing::warn!("frame {} did not arrive while {} later frames waited; skipping it", order.next, order.pending.len());
                    skip_to_first_pending(&mut order, &mut state, output, summary)?;
                }
            }
            Event::End(h) => {
                if order.stream_id.is_some() && order.stream_id != Some(h.stream_id) {
                    return Ok(Flow::Continue); // the end of an older stream
                }
                order.end.get_or_insert(h);
                order.last_progress.get_or_insert_with(Instant::now);
            }
            Event::Idle => output.attach_new_subscribers(),
        }
        let Some(end) = order.end else { return Ok(Flow::Continue) };
        let stalled = order.last_progress.is_some_and(|t| t.elapsed() > LOSSLESS_WAIT);
        if order.next < end.frame && stalled {
            tracing::warn!("stream ended with frames {}..{} missing; finishing without them", order.next, end.frame);
            flush(&mut order, &mut state, output, summary)?;
            order.skip_to(end.frame);
        }
        if order.next >= end.frame && order.pending.is_empty() {
            let mut end = end;
            if let Some(rec) = end.stage_mut(Stage::VotingPublisher) {
                rec.dropped = order.skipped;
            }
            output.end_of_stream(&end)?;
            return Ok(Flow::Finish);
        }
        Ok(Flow::Continue)
    });
    stop.store(true, Ordering::Relaxed);
    let scans_result = receiver.join().map_err(|_| Error::Invalid("the scan receiver thread panicked".into()))?;
    result?;
    if let Err(e) = scans_result {
        if !matches!(e, Error::Shutdown) {
            return Err(e);
        }
    }
    if let Some(udp) = &state.sinks.udp {
        if udp.failed > 0 {
            tracing::warn!("UDP sink {}: {} datagram(s) could not be sent", udp.target, udp.failed);
        }
    }
    Ok(summary)
}

/// Starts the thread that subscribes to `scans` and fills the history; returns once the
/// subscription exists (or failed).
fn spawn_scan_receiver(prefix: &str, mut options: TransportOptions, history: SharedHistory, stop: Arc<AtomicBool>) -> Result<std::thread::JoinHandle<Result<()>>> {
    // Room for a few scans while the thread is busy; real-time services allow up to 4.
    options.buffer = Some(match options.mode {
        Mode::Realtime => REALTIME_MAX_BUFFER,
        Mode::Lossless => LOSSLESS_BUFFER,
    });
    // A scan is needed only when its predictions come, an inference later: polling for it in the
    // low-latency window would only take a core from the cutout builder polling for the same scan.
    options.spin = Duration::ZERO;
    let prefix = prefix.to_string();
    let (ready_tx, ready_rx) = crossbeam::channel::bounded::<Result<()>>(1);
    let handle = std::thread::Builder::new()
        .name("scans".into())
        .spawn(move || {
            // iceoryx2 ports stay on the thread of their node: both are made here.
            let opened = StageNode::new(Stage::VotingPublisher, &prefix, options).and_then(|node| Ok((node.input::<Scans>()?, node)));
            match opened {
                Ok((input, _node)) => {
                    let _ = ready_tx.send(Ok(()));
                    receive_scans(input, history, stop)
                }
                Err(e) => {
                    let msg = e.to_string();
                    let _ = ready_tx.send(Err(e));
                    Err(Error::Invalid(msg))
                }
            }
        })
        .map_err(|e| Error::Invalid(format!("cannot start the scan receiver thread: {e}")))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(e),
        Err(_) => Err(Error::Invalid("the scan receiver thread died while subscribing".into())),
    }
}

fn drain_in_order(order: &mut Reorder, state: &mut VotingState, output: &mut Output<Detections>, summary: &mut StageSummary) -> Result<()> {
    while let Some((header, data)) = order.pending.remove(&order.next) {
        order.process_next(header, &data, state, output, summary)?;
    }
    Ok(())
}

fn skip_to_first_pending(order: &mut Reorder, state: &mut VotingState, output: &mut Output<Detections>, summary: &mut StageSummary) -> Result<()> {
    if let Some(&first) = order.pending.keys().next() {
        order.skip_to(first);
    }
    drain_in_order(order, state, output, summary)
}

/// Publishes every pending frame in order, skipping the gaps.
fn flush(order: &mut Reorder, state: &mut VotingState, output: &mut Output<Detections>, summary: &mut StageSummary) -> Result<()> {
    while !order.pending.is_empty() {
        skip_to_first_pending(order, state, output, summary)?;
    }
    Ok(())
}

/// The `--static-scene [FILE]` option of `drow detect` and `voting-publisher`.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct StaticSceneArgs {
    /// Suppress detections on returns that stayed in place for the last few seconds (furniture
    /// legs, posts; people standing still as long fade out too): parameters from FILE, or
    /// config/static-scene.toml's without one. Off by default (the paper's method).
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "")]
    pub static_scene: Option<String>,
}

impl StaticSceneArgs {
    /// The parameters asked for, if any.
    pub fn params(&self) -> drow_core::Result<Option<StaticSceneParams>> {
        match self.static_scene.as_deref() {
            None => Ok(None),
            Some("") => Ok(Some(StaticSceneParams::default())),
            Some(file) => StaticSceneParams::load(std::path::Path::new(file)).map(Some),
        }
    }
}

#[cfg(test)]
mod tests {
    use drow_ipc::contract::SensorGeometry;
    use super::*;

    #[test]
    fn realtime_history_evicts_the_oldest_and_lossless_releases_processed_frames() {
        let mut h = ScanHistory::new(2, Mode::Realtime);
        for f in 0..3 {
            h.insert(1, f, &[f as f32]);
        }
        assert_eq!(h.len(), 2);
        assert!(h.take(1, 0).is_none(), "evicted");
        assert_eq!(h.take(1, 2), Some(vec![2.0]));
        assert_eq!(h.take(1, 1), Some(vec![1.0]), "real-time keeps older frames for late replicas");

        let mut h = ScanHistory::new(3, Mode::Lossless);
        for f in 0..3 {
            h.insert(1, f, &[f as f32]);
        }
        assert!(h.blocked(), "a full lossless history holds back the source");
        assert_eq!(h.take(1, 1), Some(vec![1.0]));
        assert_eq!(h.len(), 1, "frame 0 released with frame 1");
        assert!(!h.blocked());
        assert!(h.take(2, 0).is_none());
    }

    #[test]
    fn udp_datagram_carries_both_frames_and_the_frame_identity() {
        let g = SensorGeometry::from_profile(&SensorProfile::drow_s300());
        let h = FrameHeader::new(9, 3, 17, 42, g);
        let d = DetectionRecord::new(-1.0, 2.0, [0.2, 0.1, 0.1, 0.6], 5);
        let v: serde_json::Value = serde_json::from_str(&udp_datagram("front", &h, &[d])).unwrap();
        assert_eq!(v["prefix"], "front");
        assert_eq!((v["frame"].as_u64(), v["seq"].as_u64(), v["stamp_ns"].as_u64()), (Some(3), Some(17), Some(42)));
        let det = &v["detections"][0];
        assert_eq!((det["x_ros"].as_f64(), det["y_ros"].as_f64()), (Some(2.0), Some(1.0)));
        assert_eq!(det["class"], 3);
    }
}
