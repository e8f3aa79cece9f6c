//! The service contract: what flows between the DROW services over iceoryx2 shared memory.
//!
//! The pipeline (paper Sec. "Deep Person Detection" end to end, split into processes, then a
//! tracker) is
//!
//! ```text
//! scan-ingest ──scans──▶ cutout-builder ──cutouts──▶ inference-worker(s) ──predictions──▶ voting-publisher ──detections──▶ tracker ──tracks──▶ you
//! ```
//!
//! Every hop is an iceoryx2 publish-subscribe service named `drow/<prefix>/<topic>` (one robot can
//! run several scanners, each under its own prefix) carrying a *slice* payload (`[f32]` or
//! `[DetectionRecord]`) and the same user header, [`FrameHeader`]. Beside each publish-subscribe
//! service lives an event service of the same name: publishers notify it after every sample so
//! that subscribers sleep instead of polling.
//!
//! | topic | published by | payload | [`TensorShape`] |
//! |---|---|---|---|
//! | `scans` | scan-ingest | `f32` ranges in metres, beam 0 rightmost, no-return = 29.96 | `[N]` |
//! | `cutouts` | cutout-builder | `f32` cutouts, row-major | `[N, T, samples]` |
//! | `predictions` | inference-worker | `f32`: `N*4` class probabilities `[bg, wc, wa, wp]`, then `N*2` votes `(dx, dy)` in the window frame | `[N, 4, 2]` |
//! | `detections` | voting-publisher | [`DetectionRecord`] | `[K]` |
//! | `tracks` | tracker | [`TrackedObject`] | `[K]` |
//!
//! **Tracks.** The tracker may fuse the detections of several scanners (prefixes) into one
//! odometry frame and publishes under its own prefix. Its `tracks` samples form a stream of its
//! own: `stream_id` is new whenever the tracker starts (a restart is visible to consumers as a new
//! stream) and `frame` counts its updates; `seq`, `stamp_ns`, `frame_id`, `sensor`, `odom` and
//! `stages[..4]` are those of the detections frame that caused the update, so the "sensor frame"
//! of a track is that scanner's frame.
//!
//! **Versioning.** [`CONTRACT_VERSION`] changes whenever a header or payload layout or meaning
//! changes. The creator of a service defines the attribute `drow.contract=<version>` (and
//! `drow.mode=realtime|lossless`, the QoS of the pipeline); openers require both, and every
//! received header's `contract_version` is checked again, so a peer from another build is refused
//! with an error naming both versions.
//!
//! **Clocks.** Per-stage timestamps ([`StageRecord`]) are `CLOCK_MONOTONIC` nanoseconds (all
//! processes run on one machine), so `published_ns - received_ns` is a stage's processing time
//! and the difference between a stage's `received_ns` and the previous stage's `published_ns` is
//! the transport latency of that hop. `stamp_ns` is the sensor's own time (ROS header stamp, or the
//! recording's time column), not comparable with the monotonic stamps.
//!
//! **Streams.** A publisher restart begins a new stream (`stream_id`); within one stream
//! `frame` counts 0, 1, 2, ... so a subscriber counts lost frames as gaps. `seq` is the source's own
//! scan number (the DROW `seq` column or the ROS header seq), which labels and detections refer to.
//! A replay ends with an *end-of-stream* sample ([`flags::END_OF_STREAM`], empty payload) whose
//! `frame` is the number of frames the stream carried, so a consumer knows how many to expect.
//!
//! Writing a consumer in Rust: `crate::transport::StageNode::new(Stage::External, prefix, options)?
//! .input::<Detections>()?` and then `input.next(timeout)` in a loop (see [`crate::transport`]).

use drow_core::dataset::Class;
use drow_core::geometry::drow_to_ros;
use drow_core::pose::{heading, pose, Pose};
use drow_core::sensor::SensorProfile;
use iceoryx2::prelude::ZeroCopySend;

/// Version of this contract; bump on any change of a header or payload layout or meaning.
pub const CONTRACT_VERSION: u32 = 2;
// Version 2: a fifth stage (tracker) in the header's `stages`, the `tracks` topic, and
// `DetectionRecord::flags` (was reserved).

/// Service attribute under which the creator records [`CONTRACT_VERSION`].
pub const CONTRACT_ATTRIBUTE: &str = "drow.contract";

/// Service attribute under which the creator records the pipeline's [`Mode`].
pub const MODE_ATTRIBUTE: &str = "drow.mode";

/// Root of every service name: `drow/<prefix>/<topic>`.
pub const SERVICE_ROOT: &str = "drow";

/// Number of pipeline stages that stamp a [`StageRecord`] into the header.
pub const STAGE_COUNT: usize = 5;

/// Capacity of [`FrameId`] in bytes (including the terminating NUL).
pub const FRAME_ID_CAPACITY: usize = 32;

/// Bits of [`FrameHeader::flags`].
pub mod flags {
    /// The stream ended (a replay finished); the payload is empty and `frame` is the stream's
    /// frame count. Stages forward it downstream.
    pub const END_OF_STREAM: u32 = 1 << 0;
    /// Lossless exactly-once replays (`scan-ingest --exactly-once`): the source sends this frame
    /// again because a stage was restarted while the frame was on its way. Stages process it as
    /// any frame; the voting publisher publishes it unless it already has.
    pub const RESENT: u32 = 1 << 1;
    /// Lossless exactly-once replays: an already published frame sent again ahead of the
    /// re-sent ones, so that a restarted cutout builder gets its scan history back. The cutout
    /// builder takes the scan into its history; every stage passes it on as an empty marker
    /// ([`crate::transport::Output::context`]); nobody publishes detections for it.
    pub const CONTEXT: u32 = 1 << 2;
}

/// Quality of service of a pipeline, fixed when its services are created.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Live operation: a stage slower than the sensor sees only the newest frame (subscriber
    /// buffer 1, safe overflow); skipped frames are counted as drops. Nothing ever queues up.
    Realtime,
    /// Evaluation replays: no sample is ever lost; a publisher blocks until every subscriber has
    /// room (back-pressure reaches the source, which then waits for the pipeline).
    Lossless,
}

impl Mode {
    /// The attribute value and command-line spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lossless => "lossless",
        }
    }
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(Mode::Realtime),
            "lossless" => Ok(Mode::Lossless),
            _ => Err(format!("unknown mode '{s}' (realtime or lossless)")),
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The pipeline stages, in order. The discriminant indexes [`FrameHeader::stages`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Reads scans from a sensor, bag, recording or simulator; publishes `scans`.
    ScanIngest = 0,
    /// Turns scans into temporal cutouts; publishes `cutouts`.
    CutoutBuilder = 1,
    /// Runs the network; publishes `predictions`. Several replicas may run at once.
    InferenceWorker = 2,
    /// Joint voting into detections; publishes `detections`.
    VotingPublisher = 3,
    /// Joins detections (of one or more scanners) into tracks; publishes `tracks`.
    Tracker = 4,
    /// A consumer outside the pipeline (a user's node, a logger, a test): it stamps nothing.
    External = 255,
}

impl Stage {
    /// The stages that stamp the header, in pipeline order.
    pub const PIPELINE: [Stage; STAGE_COUNT] =
        [Stage::ScanIngest, Stage::CutoutBuilder, Stage::InferenceWorker, Stage::VotingPublisher, Stage::Tracker];

    /// Index into [`FrameHeader::stages`]; `None` for [`Stage::External`].
    pub fn index(self) -> Option<usize> {
        match self {
            Stage::External => None,
            s => Some(s as usize),
        }
    }

    /// The binary name of the stage's service.
    pub fn name(self) -> &'static str {
        match self {
            Stage::ScanIngest => "scan-ingest",
            Stage::CutoutBuilder => "cutout-builder",
            Stage::InferenceWorker => "inference-worker",
            Stage::VotingPublisher => "voting-publisher",
            Stage::Tracker => "tracker",
            Stage::External => "external",
        }
    }
}

/// A payload stream of the pipeline: its name under the prefix, element type and publisher.
pub trait Topic: 'static {
    /// Element of the slice payload.
    type Item: std::fmt::Debug + Copy + Default + ZeroCopySend + 'static;
    /// Last component of the service name, `drow/<prefix>/<NAME>`.
    const NAME: &'static str;
    /// The stage that publishes it.
    const PUBLISHER: Stage;
}

/// Laser ranges, `[N]`.
pub struct Scans;
/// Temporal cutouts, `[N, T, samples]`.
pub struct Cutouts;
/// Network outputs, `[N, 4, 2]`: probabilities block then votes block (see module docs).
pub struct Predictions;
/// Detections after joint voting, `[K]`.
pub struct Detections;
/// Tracks, tentative and confirmed, `[K]`.
pub struct Tracks;

impl Topic for Scans {
    type Item = f32;
    const NAME: &'static str = "scans";
    const PUBLISHER: Stage = Stage::ScanIngest;
}
impl Topic for Cutouts {
    type Item = f32;
    const NAME: &'static str = "cutouts";
    const PUBLISHER: Stage = Stage::CutoutBuilder;
}
impl Topic for Predictions {
    type Item = f32;
    const NAME: &'static str = "predictions";
    const PUBLISHER: Stage = Stage::InferenceWorker;
}
impl Topic for Detections {
    type Item = DetectionRecord;
    const NAME: &'static str = "detections";
    const PUBLISHER: Stage = Stage::VotingPublisher;
}
impl Topic for Tracks {
    type Item = TrackedObject;
    const NAME: &'static str = "tracks";
    const PUBLISHER: Stage = Stage::Tracker;
}

/// Checks a service prefix: non-empty ASCII letters, digits, `_ - .` and inner `/`.
pub fn validate_prefix(prefix: &str) -> drow_core::Result<()> {
    let ok_chars = prefix.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-./".contains(&b));
    if prefix.is_empty() || !ok_chars || prefix.starts_with('/') || prefix.ends_with('/') || prefix.contains("//") {
        return Err(drow_core::Error::Invalid(format!(
            "service prefix '{prefix}': use letters, digits, '_', '-', '.' and inner '/' (e.g. 'front' or 'robot1/front')"
        )));
    }
    Ok(())
}

/// The iceoryx2 service name of a topic under a prefix: `drow/<prefix>/<topic>`.
pub fn service_name<T: Topic>(prefix: &str) -> String {
    format!("{SERVICE_ROOT}/{prefix}/{}", T::NAME)
}

/// The frame a scan is expressed in, as a NUL-padded fixed-size string (ROS `frame_id`).
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("drow::FrameId")]
#[repr(C)]
pub struct FrameId {
    /// UTF-8 bytes, NUL-padded.
    pub bytes: [u8; FRAME_ID_CAPACITY],
}

impl FrameId {
    /// A frame id; longer than 31 bytes is an error.
    pub fn new(name: &str) -> drow_core::Result<Self> {
        if name.len() >= FRAME_ID_CAPACITY || name.contains('\0') {
            return Err(drow_core::Error::Invalid(format!(
                "frame id '{name}' is longer than {} bytes or contains NUL",
                FRAME_ID_CAPACITY - 1
            )));
        }
        let mut bytes = [0; FRAME_ID_CAPACITY];
        bytes[..name.len()].copy_from_slice(name.as_bytes());
        Ok(FrameId { bytes })
    }

    /// The name up to the first NUL (invalid UTF-8 is shown lossily by `Display`, empty here).
    pub fn as_str(&self) -> &str {
        let end = self.bytes.iter().position(|&b| b == 0).unwrap_or(FRAME_ID_CAPACITY);
        std::str::from_utf8(&self.bytes[..end]).unwrap_or("")
    }
}

impl Default for FrameId {
    fn default() -> Self {
        FrameId::new("laser").expect("short")
    }
}

impl std::fmt::Debug for FrameId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

/// Scanner geometry in the DROW convention: beam `i` at angle `angle_min + i * angle_increment`,
/// angles counter-clockwise (to the left), beam 0 the rightmost — the same as ROS `LaserScan`.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("drow::SensorGeometry")]
#[repr(C)]
pub struct SensorGeometry {
    /// Beams per scan.
    pub n_beams: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Field of view `(n_beams - 1) * angle_increment`, radians.
    pub fov_rad: f64,
    /// Angle of beam 0 (rightmost), radians; `-fov/2` for a centred scanner.
    pub angle_min: f64,
    /// Angle between neighbouring beams, radians.
    pub angle_increment: f64,
    /// Nominal scan rate, Hz.
    pub rate_hz: f64,
    /// Largest valid range, metres; no-returns are sent as 29.96.
    pub range_max: f64,
}

impl SensorGeometry {
    /// A scanner whose field of view is centred on straight ahead (`angle_min = -fov/2`).
    pub fn centred(n_beams: usize, fov_rad: f64, rate_hz: f64, range_max: f64) -> Self {
        SensorGeometry {
            n_beams: n_beams as u32,
            reserved: 0,
            fov_rad,
            angle_min: -fov_rad / 2.0,
            angle_increment: fov_rad / (n_beams.max(2) - 1) as f64,
            rate_hz,
            range_max,
        }
    }

    /// The geometry of a sensor profile.
    pub fn from_profile(p: &SensorProfile) -> Self {
        Self::centred(p.n_beams, p.fov_rad(), p.rate_hz, p.max_range_m)
    }

    /// A sensor profile with this geometry (noise model zero), for code that takes profiles.
    pub fn to_profile(&self, name: &str) -> SensorProfile {
        let mut p = SensorProfile::drow_s300();
        p.name = name.to_string();
        p.n_beams = self.n_beams as usize;
        p.fov_deg = self.fov_rad.to_degrees();
        p.rate_hz = self.rate_hz;
        p.max_range_m = self.range_max;
        p.range_noise_m = 0.0;
        p.range_noise_per_m = 0.0;
        p.dropout = 0.0;
        p
    }
}

/// Robot pose in the odometry frame at the scan's time (x, y metres; phi radians, CCW).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("drow::Odometry")]
#[repr(C)]
pub struct Odometry {
    /// Position x, metres.
    pub x: f64,
    /// Position y, metres.
    pub y: f64,
    /// Heading, radians.
    pub phi: f64,
    /// 1 when the pose is known; 0 means "no odometry" (consumers assume zero motion).
    pub valid: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Odometry {
    /// A known pose.
    pub fn new(x: f64, y: f64, phi: f64) -> Self {
        Odometry { x, y, phi, valid: 1, reserved: 0 }
    }
    /// A known pose, as the header carries it.
    pub fn from_pose(pose: &Pose) -> Self {
        Self::new(pose.translation.x, pose.translation.y, heading(pose))
    }
    /// The heading if valid, as sent (the cutouts' odometry rotation uses it as it is, so that a
    /// replay through the services cuts what `drow detect` cuts, bit for bit).
    pub fn heading(&self) -> Option<f64> {
        (self.valid != 0).then_some(self.phi)
    }
    /// The pose if valid.
    pub fn pose(&self) -> Option<Pose> {
        (self.valid != 0).then(|| pose(self.x, self.y, self.phi))
    }
}

/// Shape of the payload tensor, row-major; unused trailing dimensions are 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("drow::TensorShape")]
#[repr(C)]
pub struct TensorShape {
    /// Dimensions; only the first `rank` are meaningful.
    pub dims: [u32; 4],
    /// Number of dimensions (1..=4; 0 for an end-of-stream sample).
    pub rank: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl TensorShape {
    /// A shape from up to four dimensions.
    pub fn new(dims: &[usize]) -> Self {
        assert!(dims.len() <= 4, "at most 4 dimensions");
        let mut d = [0; 4];
        for (slot, &v) in d.iter_mut().zip(dims) {
            *slot = v as u32;
        }
        TensorShape { dims: d, rank: dims.len() as u32, reserved: 0 }
    }
    /// Scans: `[N]`.
    pub fn scan(n_beams: usize) -> Self {
        Self::new(&[n_beams])
    }
    /// Cutouts: `[N, T, samples]`.
    pub fn cutouts(n_beams: usize, time_steps: usize, samples: usize) -> Self {
        Self::new(&[n_beams, time_steps, samples])
    }
    /// Predictions: `[N, 4, 2]` — `N*4` probabilities then `N*2` votes.
    pub fn predictions(n_beams: usize) -> Self {
        Self::new(&[n_beams, 4, 2])
    }
    /// Detections: `[K]`.
    pub fn detections(k: usize) -> Self {
        Self::new(&[k])
    }
    /// The meaningful dimensions.
    pub fn dims(&self) -> &[u32] {
        &self.dims[..(self.rank as usize).min(4)]
    }
    /// Number of payload elements the shape implies. Predictions `[N, 4, 2]` hold `N * 6`.
    /// A shape from a peer may claim more than any payload holds: a product beyond `usize`
    /// saturates at `usize::MAX`, which no payload length equals.
    pub fn element_count(&self) -> usize {
        match self.dims() {
            [] => 0,
            [n, 4, 2] => (*n as usize).saturating_mul(6),
            d => d.iter().try_fold(1usize, |acc, &v| acc.checked_mul(v as usize)).unwrap_or(usize::MAX),
        }
    }
}

/// What one stage did with a frame. Stamps are `CLOCK_MONOTONIC` ns; 0 = stage not passed yet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("drow::StageRecord")]
#[repr(C)]
pub struct StageRecord {
    /// When the stage took the frame from its input (ingest: when the scan was read).
    pub received_ns: u64,
    /// When the stage published its output for the frame.
    pub published_ns: u64,
    /// Frames this stage has dropped so far in this stream (input gaps it saw plus frames it
    /// skipped itself), as counted by the stage that published this sample or an earlier one.
    pub dropped: u64,
}

/// The user header of every sample on every topic.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("drow::FrameHeader")]
#[repr(C)]
pub struct FrameHeader {
    /// [`CONTRACT_VERSION`] of the publisher.
    pub contract_version: u32,
    /// Bits from [`flags`].
    pub flags: u32,
    /// Identifies one run of the source; a restarted source starts a new stream.
    pub stream_id: u64,
    /// Frame counter within the stream, 0, 1, 2, ... (never reset by looping replays).
    pub frame: u64,
    /// The source's scan number (DROW `seq` column, ROS header seq).
    pub seq: u64,
    /// Sensor time of the scan, ns (ROS stamp, or the recording's time column).
    pub stamp_ns: u64,
    /// Frame the ranges are measured in (ROS `frame_id`), e.g. "laser".
    pub frame_id: FrameId,
    /// Scanner geometry.
    pub sensor: SensorGeometry,
    /// Robot pose at the scan's time.
    pub odom: Odometry,
    /// Shape of this sample's payload.
    pub shape: TensorShape,
    /// Per-stage timing and drop counters, indexed by [`Stage::index`].
    pub stages: [StageRecord; STAGE_COUNT],
}

impl Default for FrameHeader {
    /// An empty header of this contract version (iceoryx2 initialises loaned samples with it).
    fn default() -> Self {
        FrameHeader::new(0, 0, 0, 0, SensorGeometry::default())
    }
}

impl FrameHeader {
    /// A fresh header for a scan entering the pipeline.
    pub fn new(stream_id: u64, frame: u64, seq: u64, stamp_ns: u64, sensor: SensorGeometry) -> Self {
        FrameHeader {
            contract_version: CONTRACT_VERSION,
            flags: 0,
            stream_id,
            frame,
            seq,
            stamp_ns,
            frame_id: FrameId::default(),
            sensor,
            odom: Odometry::default(),
            shape: TensorShape::scan(sensor.n_beams as usize),
            stages: [StageRecord::default(); STAGE_COUNT],
        }
    }

    /// True for the end-of-stream marker.
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & flags::END_OF_STREAM != 0
    }

    /// True for a history-only frame of a re-send ([`flags::CONTEXT`]).
    pub fn is_context(&self) -> bool {
        self.flags & flags::CONTEXT != 0
    }

    /// True for a frame sent again ([`flags::RESENT`] or [`flags::CONTEXT`]): consumers that
    /// count or record frames skip it, they have seen it before.
    pub fn is_replayed(&self) -> bool {
        self.flags & (flags::RESENT | flags::CONTEXT) != 0
    }

    /// The record of a pipeline stage (`None` for [`Stage::External`]).
    pub fn stage(&self, stage: Stage) -> Option<&StageRecord> {
        stage.index().map(|i| &self.stages[i])
    }

    /// Mutable record of a pipeline stage.
    pub fn stage_mut(&mut self, stage: Stage) -> Option<&mut StageRecord> {
        stage.index().map(|i| &mut self.stages[i])
    }

    /// Sum of the drop counters of all stages (saturating: the counters come from peers).
    pub fn total_dropped(&self) -> u64 {
        self.stages.iter().fold(0u64, |sum, s| sum.saturating_add(s.dropped))
    }

    /// Latency from the scan entering the pipeline to `stage` publishing it, ns.
    pub fn latency_to(&self, stage: Stage) -> Option<u64> {
        let start = self.stages[0].received_ns;
        let end = self.stage(stage)?.published_ns;
        (start != 0 && end >= start).then(|| end - start)
    }
}

/// One detection after joint voting (paper Sec. "Voting"), in the scanner's frame.
///
/// `confidence` is the *foreground sum* `wc + wa + wp` of the class distribution, i.e. how
/// likely something of interest is there. Voting scales the foreground classes by the model's
/// class weights, so `probs` need not sum to 1 and `confidence` is not `1 - bg`; it is what
/// agnostic thresholds compare. `class` is the most probable foreground class (1 wheelchair,
/// 2 walker, 3 person), so `probs[class]` is that class's own score. [`DETECTION_ABOVE_THRESHOLD`]
/// in `flags` marks the detections that reach the model's per-class operating thresholds
/// (chosen on validation data, in the model's metadata): what to show by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("drow::DetectionRecord")]
#[repr(C)]
pub struct DetectionRecord {
    /// DROW convention: x to the right, metres.
    pub x: f32,
    /// DROW convention: y forward, metres.
    pub y: f32,
    /// ROS convention (REP 103): x forward, metres.
    pub x_ros: f32,
    /// ROS convention (REP 103): y to the left, metres.
    pub y_ros: f32,
    /// Class distribution `[background, wheelchair, walker, person]`.
    pub probs: [f32; 4],
    /// Foreground sum `probs[1] + probs[2] + probs[3]`.
    pub confidence: f32,
    /// Number of votes that formed the detection.
    pub votes: u32,
    /// Most probable foreground class index (1..=3).
    pub class: u32,
    /// Bits: [`DETECTION_ABOVE_THRESHOLD`].
    pub flags: u32,
}

/// [`DetectionRecord::flags`] bit: some foreground class's probability reaches the model's
/// operating threshold for that class.
pub const DETECTION_ABOVE_THRESHOLD: u32 = 1 << 0;

impl DetectionRecord {
    /// A record from a DROW-frame position, class distribution and vote count; derives the ROS
    /// position, confidence and class.
    pub fn new(x: f64, y: f64, probs: [f64; 4], votes: u32) -> Self {
        let (x_ros, y_ros) = drow_to_ros(x, y);
        let class = Class::likeliest_foreground(&probs).index();
        DetectionRecord {
            x: x as f32,
            y: y as f32,
            x_ros: x_ros as f32,
            y_ros: y_ros as f32,
            probs: probs.map(|p| p as f32),
            confidence: (probs[1] + probs[2] + probs[3]) as f32,
            votes,
            class: class as u32,
            flags: 0,
        }
    }

    /// The record flagged when `thresholds` accept its class distribution.
    pub fn with_thresholds(mut self, thresholds: &drow_core::model::OperatingThresholds) -> Self {
        if thresholds.accepts(&self.probs.map(f64::from)) {
            self.flags |= DETECTION_ABOVE_THRESHOLD;
        }
        self
    }

    /// True if it reaches the model's operating threshold (see [`DETECTION_ABOVE_THRESHOLD`]).
    pub fn above_threshold(&self) -> bool {
        self.flags & DETECTION_ABOVE_THRESHOLD != 0
    }

    /// As a JSONL [`drow_core::detections::Detection`] of `sequence`/`seq`.
    pub fn to_detection(&self, sequence: &str, seq: u64) -> drow_core::detections::Detection {
        drow_core::detections::Detection {
            sequence: sequence.to_string(),
            seq,
            x: self.x as f64,
            y: self.y as f64,
            probs: self.probs.map(|p| p as f64),
            votes: Some(self.votes),
        }
    }
}

/// [`TrackedObject::state`] of a track that is not confirmed yet.
pub const TRACK_TENTATIVE: u32 = 0;
/// [`TrackedObject::state`] of a confirmed track (M-of-N frames supported it).
pub const TRACK_CONFIRMED: u32 = 1;

/// One track after the tracker's update (`drow_core::track`), ROS convention (REP 103: x forward,
/// y left, angles counter-clockwise) in both frames.
///
/// The odometry frame is the header's (`odom`; the sensor frame of the first scanner where the
/// source has no odometry). The sensor frame is the header's `frame_id`: the scanner whose
/// detections caused this update. Navigation should use the odometry-frame state; the sensor
/// frame is for drawing on that scan.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("drow::TrackedObject")]
#[repr(C)]
pub struct TrackedObject {
    /// Identity, unique over the tracker's life (a restarted tracker starts again at 1: see
    /// the header's `stream_id`).
    pub id: u64,
    /// [`TRACK_TENTATIVE`] or [`TRACK_CONFIRMED`].
    pub state: u32,
    /// Most probable foreground class of the smoothed distribution (1..=3, as in detections).
    pub class: u32,
    /// Position in the odometry frame, metres (f64: odometry coordinates grow large).
    pub x_odom: f64,
    /// Position in the odometry frame, metres.
    pub y_odom: f64,
    /// Velocity in the odometry frame, m/s.
    pub vx_odom: f32,
    /// Velocity in the odometry frame, m/s.
    pub vy_odom: f32,
    /// Position in the sensor frame, metres.
    pub x: f32,
    /// Position in the sensor frame, metres.
    pub y: f32,
    /// Velocity in the sensor frame (rotated, not relative to the moving robot), m/s.
    pub vx: f32,
    /// Velocity in the sensor frame, m/s.
    pub vy: f32,
    /// Position covariance in the odometry frame, row-major 2x2, m^2.
    pub position_covariance: [f32; 4],
    /// Velocity covariance in the odometry frame, row-major 2x2, (m/s)^2.
    pub velocity_covariance: [f32; 4],
    /// Smoothed class distribution `[background, wheelchair, walker, person]`.
    pub probs: [f32; 4],
    /// Support and motion evidence, 0..1: what thresholds compare (see `drow_core::track`).
    pub score: f32,
    /// Seconds since the track was born.
    pub age_s: f32,
    /// Frames that had a detection for it, in all.
    pub hits: u32,
    /// Seconds since its last detection (0 when this update had one).
    pub coast_s: f32,
}

impl TrackedObject {
    /// A track as the tracker publishes it at `now_s`, its sensor frame at `sensor_pose` (the
    /// scanner's pose in the odometry frame).
    pub fn from_track(track: &drow_core::track::Track, sensor_pose: &Pose, now_s: f64) -> Self {
        let (p, v) = (track.position(), track.velocity());
        let (ps, vs) = track.in_sensor_frame(sensor_pose);
        // nalgebra stores column-major; the contract is row-major.
        let flat = |m: &[f64]| [m[0], m[2], m[1], m[3]].map(|x| x as f32);
        TrackedObject {
            id: track.id,
            state: match track.state {
                drow_core::track::TrackState::Tentative => TRACK_TENTATIVE,
                drow_core::track::TrackState::Confirmed => TRACK_CONFIRMED,
            },
            class: Class::likeliest_foreground(&track.probs).index() as u32,
            x_odom: p.x,
            y_odom: p.y,
            vx_odom: v.x as f32,
            vy_odom: v.y as f32,
            x: ps.x as f32,
            y: ps.y as f32,
            vx: vs.x as f32,
            vy: vs.y as f32,
            position_covariance: flat(track.position_covariance().as_slice()),
            velocity_covariance: flat(track.velocity_covariance().as_slice()),
            probs: track.probs.map(|p| p as f32),
            score: track.score as f32,
            age_s: (now_s - track.born_s).max(0.0) as f32,
            hits: track.hits,
            coast_s: (now_s - track.last_seen_s).max(0.0) as f32,
        }
    }

    /// True for a confirmed track.
    pub fn is_confirmed(&self) -> bool {
        self.state == TRACK_CONFIRMED
    }
}

/// Splits a predictions payload `[N, 4, 2]` into its probabilities (`N*4`) and votes (`N*2`);
/// `None` unless it holds exactly `N*6` values (a beam count from a header may be anything).
pub fn split_predictions(payload: &[f32], n_beams: usize) -> Option<(&[f32], &[f32])> {
    (n_beams.checked_mul(6) == Some(payload.len())).then(|| payload.split_at(n_beams * 4))
}

/// `CLOCK_MONOTONIC` now, ns — the clock of every [`StageRecord`].
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_fixed_and_padding_free() {
        // Consumers in other languages mirror these structs; sizes change only with the version.
        assert_eq!(std::mem::size_of::<SensorGeometry>(), 48);
        assert_eq!(std::mem::size_of::<Odometry>(), 32);
        assert_eq!(std::mem::size_of::<TensorShape>(), 24);
        assert_eq!(std::mem::size_of::<StageRecord>(), 24);
        assert_eq!(std::mem::size_of::<FrameHeader>(), 8 + 32 + 32 + 48 + 32 + 24 + 5 * 24);
        assert_eq!(std::mem::size_of::<DetectionRecord>(), 48);
        assert_eq!(std::mem::size_of::<TrackedObject>(), 120);
        assert_eq!(std::mem::align_of::<TrackedObject>(), 8);
        assert_eq!(std::mem::align_of::<FrameHeader>(), 8);
    }

    #[test]
    fn frame_id_round_trip_and_limits() {
        assert_eq!(FrameId::new("base_laser").unwrap().as_str(), "base_laser");
        assert_eq!(FrameId::default().as_str(), "laser");
        assert!(FrameId::new(&"x".repeat(32)).is_err());
        assert!(FrameId::new(&"x".repeat(31)).is_ok());
    }

    #[test]
    fn geometry_from_profile_is_centred() {
        let g = SensorGeometry::from_profile(&SensorProfile::drow_s300());
        assert_eq!(g.n_beams, 450);
        assert!((g.angle_min + g.fov_rad / 2.0).abs() < 1e-12);
        assert!((g.angle_increment.to_degrees() - 0.5).abs() < 1e-12);
        let p = g.to_profile("x");
        assert_eq!(p.n_beams, 450);
        assert!((p.fov_deg - 224.5).abs() < 1e-9);
    }

    #[test]
    fn shapes_count_elements() {
        assert_eq!(TensorShape::scan(450).element_count(), 450);
        assert_eq!(TensorShape::cutouts(450, 5, 48).element_count(), 450 * 5 * 48);
        assert_eq!(TensorShape::predictions(450).element_count(), 450 * 6);
        assert_eq!(TensorShape::default().element_count(), 0);
        let p: Vec<f32> = (0..12).map(|v| v as f32).collect();
        let (probs, votes) = split_predictions(&p, 2).unwrap();
        assert_eq!((probs.len(), votes[0]), (8, 8.0));
        assert!(split_predictions(&p, 3).is_none());
    }

    /// Fuzz finds (`fuzz/corpus/frame_header/crash-*`): a peer's header with dims whose
    /// product overflows `usize`, a beam count whose `* 6` overflows, or drop counters whose
    /// sum overflows made a consumer panic (debug) or wrap (release).
    #[test]
    fn headers_from_peers_never_overflow() {
        let huge = TensorShape { dims: [u32::MAX; 4], rank: 4, reserved: 0 };
        assert_eq!(huge.element_count(), usize::MAX, "saturates: no payload has that many elements");
        let over = TensorShape { dims: [u32::MAX, u32::MAX, u32::MAX, 0], rank: 3, reserved: 0 };
        assert_eq!(over.element_count(), usize::MAX);
        let five = TensorShape { dims: [7, 7, 7, 7], rank: 9, reserved: 0 };
        assert_eq!(five.element_count(), 7 * 7 * 7 * 7, "rank beyond 4 reads 4 dimensions");
        assert!(split_predictions(&[0.0; 12], usize::MAX).is_none());
        assert!(split_predictions(&[], usize::MAX / 3).is_none(), "N * 6 wraps to 0 in release");
        let mut h = FrameHeader::default();
        h.stages[0].dropped = u64::MAX;
        h.stages[3].dropped = 2;
        assert_eq!(h.total_dropped(), u64::MAX);
    }

    #[test]
    fn detection_record_derives_ros_frame_confidence_and_class() {
        let d = DetectionRecord::new(-1.0, 2.0, [0.2, 0.1, 0.3, 0.4], 7);
        assert_eq!((d.x_ros, d.y_ros), (2.0, 1.0), "ROS x forward = DROW y, ROS y left = -DROW x");
        assert!((d.confidence - 0.8).abs() < 1e-6);
        assert_eq!(d.class, 3);
        let d = DetectionRecord::new(0.0, 1.0, [0.1, 0.6, 0.2, 0.1], 1);
        assert_eq!(d.class, 1);
        assert_eq!(d.to_detection("s", 4).votes, Some(1));
    }

    #[test]
    fn prefixes_are_checked() {
        for ok in ["front", "robot1/front", "a.b-c_d"] {
            validate_prefix(ok).unwrap();
        }
        for bad in ["", "/x", "x/", "a//b", "sp ace", "ü"] {
            assert!(validate_prefix(bad).is_err(), "{bad}");
        }
        assert_eq!(service_name::<Cutouts>("front"), "drow/front/cutouts");
    }

    #[test]
    fn header_helpers() {
        let g = SensorGeometry::from_profile(&SensorProfile::drow_s300());
        let mut h = FrameHeader::new(1, 2, 3, 4, g);
        assert_eq!(h.shape, TensorShape::scan(450));
        assert!(!h.is_end_of_stream());
        h.stages[0].received_ns = 100;
        h.stage_mut(Stage::CutoutBuilder).unwrap().published_ns = 350;
        h.stages[1].dropped = 2;
        h.stages[3].dropped = 1;
        assert_eq!(h.latency_to(Stage::CutoutBuilder), Some(250));
        assert_eq!(h.latency_to(Stage::VotingPublisher), None);
        assert_eq!(h.total_dropped(), 3);
        assert!(h.stage(Stage::External).is_none());
        assert_eq!("lossless".parse::<Mode>().unwrap(), Mode::Lossless);
        assert!("fast".parse::<Mode>().is_err());
    }
}
