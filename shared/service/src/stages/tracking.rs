//! The tracker stage: the detections of one or more scanners in, tracks out
//! ([`drow_core::track::Tracker`], the code `drow track` runs offline).
//!
//! Each input is one scanner's `drow/<prefix>/detections` with the scanner's mounting pose on
//! the robot ([`ScannerInput`]). Frames are fed to the tracker in arrival order, each with its
//! header's odometry (the robot's pose; the sensor frame where the source has none), the
//! mounting pose and the scanner's field of view from the header's geometry; every update
//! publishes all tracks, tentative and confirmed, on `drow/<own prefix>/tracks`.
//!
//! **Streams.** The tracks form a stream of the tracker's own: a new `stream_id` each start (a
//! restart is visible to consumers, and identities start again), `frame` counting updates. In
//! lossless mode the stage ends, after forwarding an end-of-stream marker, once every input's
//! stream ended; in real-time mode it follows restarted sources.
//!
//! **Silence.** A scanner whose detections stop arriving for [`SILENCE`] is named in a warning
//! (once, and again when it comes back); its tracks coast and are deleted after `max_coast_s`
//! of the other scanners' time. With no input at all nothing is published: the tracks wait.

use crate::ingest::new_stream_id;
use drow_core::error::{Error, Result};
use drow_core::pose::{pose, Pose};
use drow_core::track::{FieldOfView, TrackInput, TrackRecord, Tracker, Viewpoint};
use drow_ipc::contract::{DetectionRecord, Detections, FrameHeader, Mode, Stage, TensorShape, TrackedObject, Tracks};
use drow_ipc::transport::{wait_any, Frame, Input, Next, Output};
use std::io::Write;
use std::time::{Duration, Instant};
use super::{StageSummary, POLL, REPORT_EVERY};

/// How long an input may stay silent, while the stage runs, before a warning names it.
pub const SILENCE: Duration = Duration::from_secs(2);

/// One scanner the tracker listens to: its prefix and where it sits on the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct ScannerInput {
    /// Service prefix of the scanner's pipeline.
    pub prefix: String,
    /// Mounting pose in the robot's base frame (ROS convention: x forward, y left, yaw CCW).
    pub mount: Pose,
}

/// A mounting pose `X,Y,YAW` (metres, radians; ROS convention: x forward, y left, yaw CCW).
pub fn parse_mount(numbers: &str) -> std::result::Result<Pose, String> {
    let values: Vec<f64> = numbers
        .split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|_| format!("'{v}' is not a number")))
        .collect::<std::result::Result<_, _>>()?;
    match values[..] {
        [x, y, yaw] if values.iter().all(|v| v.is_finite()) => Ok(pose(x, y, yaw)),
        _ => Err("the mounting pose is X,Y,YAW (metres, radians), three finite numbers".into()),
    }
}

impl std::str::FromStr for ScannerInput {
    type Err = String;

    /// `PREFIX` (mounted at the robot's origin) or `PREFIX@X,Y,YAW` (metres, radians).
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (prefix, mount) = match s.split_once('@') {
            None => (s, Pose::identity()),
            Some((prefix, numbers)) => (prefix, parse_mount(numbers).map_err(|e| format!("'{s}': {e}"))?),
        };
        drow_ipc::contract::validate_prefix(prefix).map_err(|e| e.to_string())?;
        Ok(ScannerInput { prefix: prefix.to_string(), mount })
    }
}

/// Where the tracks also go besides the `tracks` topic.
pub struct TrackSinks {
    /// JSON lines in `drow track`'s format ([`TrackRecord`]), with this sequence name.
    pub jsonl: Option<(Box<dyn Write + Send>, String)>,
}

/// State of one input besides its port.
struct InputState {
    mount: Pose,
    ended: bool,
    last_frame: Instant,
    silent: bool,
}

/// The tracker's loop over `inputs` (one per scanner), publishing on `output` until a signal
/// (or, lossless, the end of every input's stream).
pub fn run(
    inputs: &mut [Input<Detections>],
    scanners: &[ScannerInput],
    output: &mut Output<Tracks>,
    mut tracker: Tracker,
    mut sinks: TrackSinks,
    mode: Mode,
) -> Result<StageSummary> {
    assert_eq!(inputs.len(), scanners.len(), "one scanner per input");
    let start = Instant::now();
    let mut summary = StageSummary::new(Stage::Tracker);
    let mut states: Vec<InputState> =
        scanners.iter().map(|s| InputState { mount: s.mount, ended: false, last_frame: Instant::now(), silent: false }).collect();
    let stream_id = new_stream_id();
    let mut frame = 0u64;
    let mut last_header: Option<FrameHeader> = None;
    let mut last_report = Instant::now();
    let mut objects: Vec<TrackedObject> = Vec::new();
    let result = 'outer: loop {
        let mut got = false;
        for (input, state) in inputs.iter_mut().zip(&mut states) {
            input.drain_notifications();
            loop {
                match input.next(Duration::ZERO) {
                    Ok(Next::Frame(f)) => {
                        got = true;
                        state.last_frame = Instant::now();
                        if state.silent {
                            state.silent = false;
                            tracing::info!("{}: detections arrive again", input.name());
                        }
                        let t0 = Instant::now();
                        let (header, view) = update(&f, state.mount, &mut tracker, stream_id, frame, &mut objects);
                        if let Err(e) = output.publish_slice(&header, &objects) {
                            break 'outer Err(e);
                        }
                        if let Some((w, name)) = sinks.jsonl.as_mut() {
                            if let Err(e) = write_records(w, name, header.seq, &view, &tracker) {
                                break 'outer Err(Error::Invalid(format!("writing the tracks' JSON lines: {e}")));
                            }
                        }
                        frame += 1;
                        summary.published += 1;
                        summary.busy += t0.elapsed();
                        last_header = Some(header);
                    }
                    Ok(Next::EndOfStream(h)) => {
                        tracing::info!("{}: stream {:x} ended after {} frames", input.name(), h.stream_id, h.frame);
                        state.ended = true;
                    }
                    Ok(Next::Timeout) => break,
                    Ok(Next::Shutdown) => break 'outer Ok(()),
                    Err(e) => break 'outer Err(e),
                }
            }
        }
        if mode == Mode::Lossless && states.iter().all(|s| s.ended) {
            let mut eos = last_header.unwrap_or_default();
            eos.stream_id = stream_id;
            eos.frame = frame;
            if let Err(e) = output.end_of_stream(&eos) {
                break Err(e);
            }
            summary.completed = true;
            break Ok(());
        }
        for (input, state) in inputs.iter().zip(&mut states) {
            if !state.silent && !state.ended && state.last_frame.elapsed() >= SILENCE {
                state.silent = true;
                tracing::warn!("{}: no detections for {:.1} s; its tracks coast", input.name(), state.last_frame.elapsed().as_secs_f64());
            }
        }
        if last_report.elapsed() >= REPORT_EVERY {
            last_report = Instant::now();
            summary.input = total_stats(inputs);
            tracing::debug!("{summary}, {} track(s), {} reset(s)", tracker.tracks().len(), tracker.resets);
        }
        if !got {
            output.attach_new_subscribers();
            if let Err(e) = wait_any(inputs, POLL) {
                break Err(e);
            }
        }
    };
    if let Some((w, _)) = sinks.jsonl.as_mut() {
        w.flush().map_err(|e| Error::Invalid(format!("writing the tracks' JSON lines: {e}")))?;
    }
    summary.input = total_stats(inputs);
    summary.elapsed = start.elapsed();
    match result {
        Ok(()) | Err(Error::Shutdown) => Ok(summary),
        Err(e) => Err(e),
    }
}

/// The counters of all inputs together.
fn total_stats(inputs: &[Input<Detections>]) -> drow_ipc::transport::InputStats {
    let mut total = drow_ipc::transport::InputStats::default();
    for s in inputs.iter().map(Input::stats) {
        total.received += s.received;
        total.dropped += s.dropped;
        total.late += s.late;
        total.restarts += s.restarts;
        total.ended += s.ended;
    }
    total
}

/// Where and when the frame's scan was taken: its odometry (identity without), the scanner's
/// mounting pose and its field of view from the header's geometry.
pub fn viewpoint(header: &FrameHeader, mount: Pose) -> Viewpoint {
    let g = &header.sensor;
    let field_of_view = (g.n_beams > 0 && g.fov_rad > 0.0).then(|| FieldOfView {
        angle_min: g.angle_min,
        angle_max: g.angle_min + g.fov_rad,
        range_max: g.range_max,
    });
    Viewpoint {
        stamp_s: header.stamp_ns as f64 * 1e-9,
        odom: header.odom.pose().unwrap_or_else(Pose::identity),
        mount,
        field_of_view,
    }
}

/// Feeds one detections frame to the tracker; fills `objects` and returns the tracks' header
/// and the frame's viewpoint.
fn update(
    f: &Frame<Detections>,
    mount: Pose,
    tracker: &mut Tracker,
    stream_id: u64,
    frame: u64,
    objects: &mut Vec<TrackedObject>,
) -> (FrameHeader, Viewpoint) {
    let h = f.header();
    let view = viewpoint(h, mount);
    let inputs: Vec<TrackInput> = f.payload().iter().map(track_input).collect();
    let report = tracker.update(&view, &inputs);
    if report.skipped > 0 {
        tracing::warn!("frame {} (seq {}): skipped {} detection(s) with a non-finite position or distribution", h.frame, h.seq, report.skipped);
    }
    let sensor_pose = view.sensor_pose();
    let now = view.stamp_s;
    objects.clear();
    objects.extend(tracker.tracks().iter().map(|t| TrackedObject::from_track(t, &sensor_pose, now)));
    let mut header = f.forward();
    header.stream_id = stream_id;
    header.frame = frame;
    header.shape = TensorShape::detections(objects.len());
    (header, view)
}

/// A detection as the tracker takes it (ROS convention, sensor frame).
fn track_input(d: &DetectionRecord) -> TrackInput {
    TrackInput { x: f64::from(d.x_ros), y: f64::from(d.y_ros), probs: d.probs.map(f64::from) }
}

/// The tracks of this update as `drow track` writes them.
fn write_records(w: &mut Box<dyn Write + Send>, sequence: &str, seq: u64, view: &Viewpoint, tracker: &Tracker) -> std::io::Result<()> {
    let pose = view.sensor_pose();
    let records: Vec<TrackRecord> = tracker.tracks().iter().map(|t| TrackRecord::from_track(sequence, seq, t, &pose, view.stamp_s)).collect();
    drow_core::detections::write_json_lines(&mut *w, &records)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scanner_inputs_parse_with_and_without_a_mounting_pose() {
        let s: ScannerInput = "front".parse().unwrap();
        assert_eq!((s.prefix.as_str(), s.mount), ("front", Pose::identity()));
        let s: ScannerInput = "robot1/rear@-0.3,0,3.14159".parse().unwrap();
        assert_eq!(s.prefix, "robot1/rear");
        assert!((s.mount.translation.x + 0.3).abs() < 1e-12 && (s.mount.rotation.angle() - 3.14159).abs() < 1e-9);
        for bad in ["rear@1,2", "rear@1,2,x", "rear@1,2,inf", "/bad@0,0,0", ""] {
            let e = bad.parse::<ScannerInput>().unwrap_err();
            assert!(!e.is_empty(), "{bad}");
        }
        assert!("rear@1,2".parse::<ScannerInput>().unwrap_err().contains("X,Y,YAW"));
    }

    #[test]
    fn the_viewpoint_comes_from_the_header() {
        use drow_ipc::contract::{Odometry, SensorGeometry};
        let mut h = FrameHeader::new(1, 0, 0, 2_500_000_000, SensorGeometry::centred(450, 3.9, 12.5, 29.0));
        let v = viewpoint(&h, Pose::identity());
        assert_eq!((v.stamp_s, v.odom), (2.5, Pose::identity()), "no odometry: the sensor frame");
        let fov = v.field_of_view.unwrap();
        assert!((fov.angle_min + 1.95).abs() < 1e-12 && (fov.angle_max - 1.95).abs() < 1e-12 && fov.range_max == 29.0);
        h.odom = Odometry::new(1.0, 2.0, 0.5);
        let v = viewpoint(&h, pose(0.2, 0.0, 0.0));
        let t = v.sensor_pose().translation;
        assert!((t.x - 1.0 - 0.2 * 0.5f64.cos()).abs() < 1e-12 && (t.y - 2.0 - 0.2 * 0.5f64.sin()).abs() < 1e-12);
    }
}
