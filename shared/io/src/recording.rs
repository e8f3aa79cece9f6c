//! drow's recordings: what the viewer streams live and `drow record` writes to MCAP, and reading
//! such an MCAP file back (`scan-ingest --kind mcap`, `drow eval --detections RUN.mcap`).
//!
//! Each scanner prefix `P` (a set's `drow/P/*` services) has these channels:
//!
//! | topic | schema | encoding | what |
//! |---|---|---|---|
//! | `/drow/P/scan` | `foxglove.LaserScan` | protobuf | the ranges, in the scan's own frame (`frame_id`) |
//! | `/drow/P/scan_info` | `drow.ScanInfo` | json | the rest of the scan's header: stream, frame, seq, stamp, geometry, odometry |
//! | `/drow/P/detections` | `foxglove.SceneUpdate` | protobuf | the detections, drawn (colour per class) |
//! | `/drow/P/detection_records` | `drow.Detections` | json | the detections as data (what `drow eval` scores) |
//! | `/drow/P/latency` | `drow.Latency` | json | per-stage processing time, hop latency and drops of each frame |
//! | `/drow/T/tracks` | `foxglove.SceneUpdate` | protobuf | the tracks (tracker prefix `T`), drawn, with velocity arrows |
//! | `/drow/T/track_records` | `drow.Tracks` | json | the tracks as data |
//! | `/tf` | `foxglove.FrameTransforms` | protobuf | `odom` -> `base_link` (the odometry), `base_link` -> the scan's frame (the mounting) |
//!
//! Every message of one frame carries the scan's sensor stamp as its log time. The JSON records
//! are drow's own (their JSON schemas come from the structs below), so that Foxglove plots their
//! fields, any MCAP reader gets them without protobuf, and `drow` reads them back as sent.

use crate::rosbag2::{read, Bag2};
use drow_core::error::{Error, Result};
use drow_core::sensor::NO_RETURN;
use drow_ipc::contract::{DetectionRecord, FrameHeader, SensorGeometry, Stage, TrackedObject};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Schema name of the scan channel (Foxglove's own message).
pub const SCAN_SCHEMA: &str = "foxglove.LaserScan";
/// Schema name of the scan header records.
pub const SCAN_INFO_SCHEMA: &str = "drow.ScanInfo";
/// Schema name of the detection records.
pub const DETECTIONS_SCHEMA: &str = "drow.Detections";
/// Schema name of the track records.
pub const TRACKS_SCHEMA: &str = "drow.Tracks";
/// Schema name of the latency records.
pub const LATENCY_SCHEMA: &str = "drow.Latency";
/// The transforms' topic.
pub const TF_TOPIC: &str = "/tf";
/// The odometry frame of the transforms and the tracks.
pub const ODOM_FRAME: &str = "odom";
/// The robot's frame, between the odometry and the scanner.
pub const BASE_FRAME: &str = "base_link";

/// The channel names of one prefix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topics {
    pub scan: String,
    pub scan_info: String,
    pub detections: String,
    pub detection_records: String,
    pub tracks: String,
    pub track_records: String,
    pub latency: String,
}

impl Topics {
    /// The channels of `prefix`.
    pub fn of(prefix: &str) -> Self {
        let t = |name: &str| format!("/drow/{prefix}/{name}");
        Topics {
            scan: t("scan"),
            scan_info: t("scan_info"),
            detections: t("detections"),
            detection_records: t("detection_records"),
            tracks: t("tracks"),
            track_records: t("track_records"),
            latency: t("latency"),
        }
    }
}

/// The prefix of a `/drow/P/<name>` topic.
pub fn prefix_of<'a>(topic: &'a str, name: &str) -> Option<&'a str> {
    topic.strip_prefix("/drow/")?.strip_suffix(name)?.strip_suffix('/').filter(|p| !p.is_empty() && !p.contains('/'))
}

/// A scanner's geometry as recorded.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GeometryRecord {
    pub n_beams: u32,
    pub fov_rad: f64,
    pub angle_min: f64,
    pub angle_increment: f64,
    pub rate_hz: f64,
    pub range_max: f64,
}

impl From<&SensorGeometry> for GeometryRecord {
    fn from(g: &SensorGeometry) -> Self {
        GeometryRecord { n_beams: g.n_beams, fov_rad: g.fov_rad, angle_min: g.angle_min, angle_increment: g.angle_increment, rate_hz: g.rate_hz, range_max: g.range_max }
    }
}

impl From<&GeometryRecord> for SensorGeometry {
    fn from(g: &GeometryRecord) -> Self {
        SensorGeometry {
            n_beams: g.n_beams,
            reserved: 0,
            fov_rad: g.fov_rad,
            angle_min: g.angle_min,
            angle_increment: g.angle_increment,
            rate_hz: g.rate_hz,
            range_max: g.range_max,
        }
    }
}

/// The robot's pose in the odometry frame (x, y metres, phi radians CCW).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PoseRecord {
    pub x: f64,
    pub y: f64,
    pub phi: f64,
}

/// Where a frame came from: the header fields every record of it repeats.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameRecord {
    /// The source's run (a restarted source starts a new stream).
    pub stream_id: u64,
    /// Frame counter within the stream.
    pub frame: u64,
    /// The source's scan number (DROW `seq`, ROS header seq): what labels refer to.
    pub seq: u64,
    /// Sensor time, ns.
    pub stamp_ns: u64,
    /// The scan's frame (ROS `frame_id`).
    pub frame_id: String,
}

impl From<&FrameHeader> for FrameRecord {
    fn from(h: &FrameHeader) -> Self {
        FrameRecord { stream_id: h.stream_id, frame: h.frame, seq: h.seq, stamp_ns: h.stamp_ns, frame_id: h.frame_id.as_str().to_string() }
    }
}

/// `drow.ScanInfo`: a scan's header beside its `foxglove.LaserScan`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ScanInfo {
    #[serde(flatten)]
    pub frame: FrameRecord,
    pub sensor: GeometryRecord,
    /// The robot's pose at the scan, as the source sent it; absent without odometry.
    pub odom: Option<PoseRecord>,
}

impl ScanInfo {
    /// The record of a scan's header.
    pub fn of(h: &FrameHeader) -> Self {
        ScanInfo { frame: h.into(), sensor: (&h.sensor).into(), odom: (h.odom.valid != 0).then_some(PoseRecord { x: h.odom.x, y: h.odom.y, phi: h.odom.phi }) }
    }
}

/// One detection of a `drow.Detections` record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DetectionEntry {
    /// ROS convention (x forward, y left), metres, in the scan's frame.
    pub x_ros: f32,
    pub y_ros: f32,
    /// DROW convention (x right, y forward), metres.
    pub x: f32,
    pub y: f32,
    /// `[background, wheelchair, walker, person]`.
    pub probs: [f32; 4],
    pub confidence: f32,
    pub votes: u32,
    /// Most probable foreground class, 1..=3, and its name.
    pub class: u32,
    pub class_name: String,
    /// Reaches the model's operating threshold for its class.
    pub above_threshold: bool,
}

impl From<&DetectionRecord> for DetectionEntry {
    fn from(d: &DetectionRecord) -> Self {
        DetectionEntry {
            x_ros: d.x_ros,
            y_ros: d.y_ros,
            x: d.x,
            y: d.y,
            probs: d.probs,
            confidence: d.confidence,
            votes: d.votes,
            class: d.class,
            class_name: class_name(d.class).to_string(),
            above_threshold: d.above_threshold(),
        }
    }
}

impl DetectionEntry {
    /// As a JSONL detection of `sequence`/`seq` (what `drow eval` reads).
    pub fn to_detection(&self, sequence: &str, seq: u64) -> drow_core::detections::Detection {
        drow_core::detections::Detection { sequence: sequence.to_string(), seq, x: self.x as f64, y: self.y as f64, probs: self.probs.map(f64::from), votes: Some(self.votes) }
    }
}

/// The name of a foreground class index (1..=3).
pub fn class_name(class: u32) -> &'static str {
    drow_core::dataset::Class::from_index(class as usize).map_or("unknown", |c| c.name())
}

/// The class colours of every drow view (the Foxglove scene, the ROS 2 markers, the README's
/// pictures): wheelchair blue, walker green, person orange (index 0, background, grey). The
/// built-in page (`shared/view/src/page.html`) repeats them in its script.
pub const CLASS_RGB: [[f64; 3]; 4] = [[0.6, 0.6, 0.6], [0.2, 0.5, 1.0], [0.2, 0.8, 0.3], [1.0, 0.45, 0.1]];

/// Slower tracks get no velocity arrow.
pub const MIN_ARROW_SPEED: f64 = 0.05;

/// How every drow view draws one detection or track, so that the Foxglove scene and the ROS 2
/// markers show the same thing.
#[derive(Clone, Debug, PartialEq)]
pub struct Look {
    /// The class colour, red-green-blue in [0, 1].
    pub rgb: [f64; 3],
    /// The body's opacity: solid above the operating threshold (detections) or once confirmed
    /// (tracks), faint otherwise.
    pub alpha: f64,
    /// `person 0.83` for a detection, `#12 person 1.1 m/s` for a track.
    pub label: String,
    /// A track's velocity where it is fast enough to draw (an arrow of one second of travel).
    pub velocity: Option<(f64, f64)>,
}

impl Look {
    fn rgb(class: u32) -> [f64; 3] {
        CLASS_RGB.get(class as usize).copied().unwrap_or(CLASS_RGB[0])
    }

    pub fn of_detection(d: &DetectionRecord) -> Look {
        let p = d.probs.get(d.class as usize).copied().unwrap_or(0.0);
        Look {
            rgb: Self::rgb(d.class),
            alpha: if d.above_threshold() { 0.85 } else { 0.25 },
            label: format!("{} {p:.2}", class_name(d.class)),
            velocity: None,
        }
    }

    pub fn of_track(t: &TrackedObject) -> Look {
        let (vx, vy) = (t.vx_odom as f64, t.vy_odom as f64);
        let speed = vx.hypot(vy);
        Look {
            rgb: Self::rgb(t.class),
            alpha: if t.is_confirmed() { 0.6 } else { 0.2 },
            label: format!("#{} {} {speed:.1} m/s", t.id, class_name(t.class)),
            velocity: (speed > MIN_ARROW_SPEED).then_some((vx, vy)),
        }
    }
}

/// `drow.Detections`: one frame's detections.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DetectionsRecord {
    #[serde(flatten)]
    pub frame: FrameRecord,
    pub detections: Vec<DetectionEntry>,
}

/// One track of a `drow.Tracks` record (ROS convention).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TrackEntry {
    pub id: u64,
    pub confirmed: bool,
    pub class: u32,
    pub class_name: String,
    /// In the odometry frame (`odom_frame` of the record), metres and m/s.
    pub x_odom: f64,
    pub y_odom: f64,
    pub vx_odom: f32,
    pub vy_odom: f32,
    /// In the scan's frame, metres and m/s: for drawing on that scan.
    pub x: f32,
    pub y: f32,
    pub vx: f32,
    pub vy: f32,
    pub probs: [f32; 4],
    pub score: f32,
    pub age_s: f32,
    pub hits: u32,
}

impl From<&TrackedObject> for TrackEntry {
    fn from(t: &TrackedObject) -> Self {
        TrackEntry {
            id: t.id,
            confirmed: t.is_confirmed(),
            class: t.class,
            class_name: class_name(t.class).to_string(),
            x_odom: t.x_odom,
            y_odom: t.y_odom,
            vx_odom: t.vx_odom,
            vy_odom: t.vy_odom,
            x: t.x,
            y: t.y,
            vx: t.vx,
            vy: t.vy,
            probs: t.probs,
            score: t.score,
            age_s: t.age_s,
            hits: t.hits,
        }
    }
}

/// `drow.Tracks`: the tracker's state after one update.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TracksRecord {
    #[serde(flatten)]
    pub frame: FrameRecord,
    /// The frame of the `*_odom` fields: `odom`, or the scan's own frame without odometry.
    pub odom_frame: String,
    /// From the scan's read to the tracker's publish, ms.
    pub e2e_ms: f64,
    pub tracks: Vec<TrackEntry>,
}

/// One stage's share of a frame's latency.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StageLatency {
    /// Processing time (received to published), ms.
    pub ms: f64,
    /// Transport from the previous stage's publish to this stage's receive, ms (0 for the source).
    pub hop_ms: f64,
    /// Frames this stage has dropped so far in the stream.
    pub dropped: u64,
}

/// `drow.Latency`: where a frame's time went, per stage (keys `scan_ingest`, `cutout_builder`,
/// `inference_worker`, `voting_publisher`, `tracker`: plot `stages.inference_worker.ms`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LatencyRecord {
    #[serde(flatten)]
    pub frame: FrameRecord,
    /// From the scan's read to the last stage's publish, ms.
    pub e2e_ms: f64,
    /// Frames dropped so far, all stages.
    pub dropped: u64,
    pub stages: BTreeMap<String, StageLatency>,
}

impl LatencyRecord {
    /// The record of a frame's header, over the stages it passed.
    pub fn of(h: &FrameHeader) -> Self {
        let ms = |ns: u64| ns as f64 * 1e-6;
        let mut stages = BTreeMap::new();
        let mut previous_publish = None;
        let mut last = None;
        for stage in Stage::PIPELINE {
            let Some(r) = h.stage(stage) else { continue };
            if r.published_ns == 0 {
                continue;
            }
            let hop_ns = previous_publish.map_or(0, |p| r.received_ns.saturating_sub(p));
            stages.insert(stage.name().replace('-', "_"), StageLatency { ms: ms(r.published_ns.saturating_sub(r.received_ns)), hop_ms: ms(hop_ns), dropped: r.dropped });
            previous_publish = Some(r.published_ns);
            last = Some(stage);
        }
        let e2e_ms = last.and_then(|s| h.latency_to(s)).map_or(0.0, ms);
        LatencyRecord { frame: h.into(), e2e_ms, dropped: h.total_dropped(), stages }
    }
}

/// The JSON schema (JSON Schema document, as MCAP's `jsonschema` encoding wants) of a record.
pub fn json_schema<T: JsonSchema>() -> Vec<u8> {
    serde_json::to_vec(&schemars::schema_for!(T)).expect("a schema serialises")
}

/// A scan read back from a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedScan {
    pub info: ScanInfo,
    /// Ranges as the scan carried them (DROW convention, no-return 29.96: the recording's
    /// `LaserScan` has them as +inf, which viewers leave out).
    pub ranges: Vec<f32>,
}

/// What [`read_scans`] found.
#[derive(Clone, Debug)]
pub struct RecordedScans {
    /// The prefix replayed.
    pub prefix: String,
    pub scans: Vec<RecordedScan>,
    /// Where a damaged or cut file stopped the reading (the scans before are kept).
    pub stopped: Option<String>,
}

/// The prefixes with a channel `/drow/P/<name>` of `schema` in a recording.
fn prefixes(bag: &Bag2, name: &str, schema: &str) -> Vec<String> {
    bag.topics.iter().filter(|t| t.msg_type == schema).filter_map(|t| prefix_of(&t.name, name)).map(str::to_owned).collect()
}

/// The one prefix to read: `wanted`, or the recording's only one.
fn choose_prefix(path: &Path, bag: &Bag2, name: &str, schema: &str, wanted: Option<&str>) -> Result<String> {
    let found = prefixes(bag, name, schema);
    match wanted {
        Some(p) if found.iter().any(|f| f == p) => Ok(p.to_string()),
        Some(p) => Err(Error::Invalid(format!("{}: no /drow/{p}/{name} channel ({schema}); recorded prefixes: {}", path.display(), list(&found)))),
        None => match found.as_slice() {
            [one] => Ok(one.clone()),
            [] => {
                let topics: Vec<String> = bag.topics.iter().map(|t| format!("{} ({})", t.name, t.msg_type)).collect();
                Err(Error::Invalid(format!("{}: not a drow recording: no /drow/<prefix>/{name} channel of {schema}; topics: {}", path.display(), list(&topics))))
            }
            _ => Err(Error::Invalid(format!("{}: several prefixes recorded ({}): name one", path.display(), found.join(", ")))),
        },
    }
}

fn list(items: &[String]) -> String {
    if items.is_empty() { "none".into() } else { items.join(", ") }
}

/// The JSON records of one topic, each naming its message in errors.
fn json_records<T: for<'de> Deserialize<'de>>(path: &Path, bag: &Bag2, topic: &str, schema: &str) -> Result<Vec<(u64, T)>> {
    let messages = &bag.topic_encoded(path, topic, schema, "json")?.messages;
    messages
        .iter()
        .enumerate()
        .map(|(i, (t, data))| {
            serde_json::from_slice(data).map(|r| (*t, r)).map_err(|e| Error::Invalid(format!("{}: {topic} message {i}: not a {schema} record: {e}", path.display())))
        })
        .collect()
}

/// Reads the scans of `prefix` (or of the recording's only prefix) from a drow MCAP recording:
/// each `foxglove.LaserScan` with the `drow.ScanInfo` of the same log time. A scan without its
/// record (a cut file) ends the reading there, as damage does.
pub fn read_scans(path: &Path, prefix: Option<&str>) -> Result<RecordedScans> {
    scans_of(path, &read(path, &[SCAN_SCHEMA, SCAN_INFO_SCHEMA])?, prefix)
}

/// The channels every reader of a recording reads ([`read_bytes`]).
pub const SCHEMAS: [&str; 4] = [SCAN_SCHEMA, SCAN_INFO_SCHEMA, DETECTIONS_SCHEMA, TRACKS_SCHEMA];

/// A recording held in memory (`path` names it in errors), with the channels of [`SCHEMAS`],
/// for [`scans_of`], [`detections_of`] and [`tracks_of`] (the fuzzer reads recordings so).
pub fn read_bytes(data: &[u8], path: &Path) -> Result<Bag2> {
    let mut bag = Bag2::default();
    crate::rosbag2::read_mcap_bytes(data, path, &SCHEMAS, &mut bag)?;
    Ok(bag)
}

/// [`read_scans`] of a recording read already.
pub fn scans_of(path: &Path, bag: &Bag2, prefix: Option<&str>) -> Result<RecordedScans> {
    use foxglove::Decode;
    let prefix = choose_prefix(path, bag, "scan", SCAN_SCHEMA, prefix)?;
    let topics = Topics::of(&prefix);
    let infos: Vec<(u64, ScanInfo)> = json_records(path, bag, &topics.scan_info, SCAN_INFO_SCHEMA)?;
    let raw = &bag.topic_encoded(path, &topics.scan, SCAN_SCHEMA, "protobuf")?.messages;
    let mut stopped = bag.stopped.clone();
    let mut scans = Vec::with_capacity(raw.len());
    let mut infos = infos.into_iter().peekable();
    for (i, (log_ns, data)) in raw.iter().enumerate() {
        let scan = foxglove::messages::LaserScan::decode(data.as_slice()).map_err(|e| Error::Invalid(format!("{}: {} message {i}: not a LaserScan: {e}", path.display(), topics.scan)))?;
        // Records whose scan is missing (a cut file) are skipped up to this scan's time.
        while infos.peek().is_some_and(|(t, _)| t < log_ns) {
            infos.next();
        }
        let Some((_, info)) = infos.next_if(|(t, _)| t == log_ns) else {
            stopped.get_or_insert_with(|| format!("{}: {} message {i} has no {} record of its time: the recording ends there", path.display(), topics.scan, topics.scan_info));
            break;
        };
        if scan.ranges.len() != info.sensor.n_beams as usize {
            return Err(Error::Invalid(format!(
                "{}: {} message {i} has {} ranges but its {} record says {} beams",
                path.display(),
                topics.scan,
                scan.ranges.len(),
                topics.scan_info,
                info.sensor.n_beams
            )));
        }
        // A finite f64 beyond f32's range is infinite as f32: no return too.
        scans.push(RecordedScan { info, ranges: scan.ranges.iter().map(|&r| Some(r as f32).filter(|r| r.is_finite()).unwrap_or(NO_RETURN)).collect() });
    }
    Ok(RecordedScans { prefix, scans, stopped })
}

/// Reads the detection records of `prefix` (or of the recording's only prefix), in frame order.
pub fn read_detections(path: &Path, prefix: Option<&str>) -> Result<(String, Vec<DetectionsRecord>, Option<String>)> {
    detections_of(path, &read(path, &[DETECTIONS_SCHEMA])?, prefix)
}

/// [`read_detections`] of a recording read already.
pub fn detections_of(path: &Path, bag: &Bag2, prefix: Option<&str>) -> Result<(String, Vec<DetectionsRecord>, Option<String>)> {
    let prefix = choose_prefix(path, bag, "detection_records", DETECTIONS_SCHEMA, prefix)?;
    let records = json_records(path, bag, &Topics::of(&prefix).detection_records, DETECTIONS_SCHEMA)?;
    Ok((prefix, records.into_iter().map(|(_, r)| r).collect(), bag.stopped.clone()))
}

/// Reads the track records of tracker prefix `prefix` (or of the recording's only one).
pub fn read_tracks(path: &Path, prefix: Option<&str>) -> Result<(String, Vec<TracksRecord>, Option<String>)> {
    tracks_of(path, &read(path, &[TRACKS_SCHEMA])?, prefix)
}

/// [`read_tracks`] of a recording read already.
pub fn tracks_of(path: &Path, bag: &Bag2, prefix: Option<&str>) -> Result<(String, Vec<TracksRecord>, Option<String>)> {
    let prefix = choose_prefix(path, bag, "track_records", TRACKS_SCHEMA, prefix)?;
    let records = json_records(path, bag, &Topics::of(&prefix).track_records, TRACKS_SCHEMA)?;
    Ok((prefix, records.into_iter().map(|(_, r)| r).collect(), bag.stopped.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_prefixes_are_found_and_nothing_else() {
        assert_eq!(prefix_of("/drow/front/scan", "scan"), Some("front"));
        assert_eq!(prefix_of("/drow/front/scan_info", "scan"), None);
        assert_eq!(prefix_of("/drow//scan", "scan"), None);
        assert_eq!(prefix_of("/drow/a/b/scan", "scan"), None);
        assert_eq!(prefix_of("/scan", "scan"), None);
        assert_eq!(Topics::of("x").detection_records, "/drow/x/detection_records");
    }

    #[test]
    fn latency_records_split_a_header_into_stages_and_hops() {
        let mut h = FrameHeader::new(1, 2, 3, 4, SensorGeometry::default());
        let stamps = [(1_000_000, 2_000_000), (2_500_000, 4_000_000), (4_000_000, 0)];
        for (stage, (rx, tx)) in Stage::PIPELINE.iter().zip(stamps) {
            let r = h.stage_mut(*stage).unwrap();
            r.received_ns = rx;
            r.published_ns = tx;
        }
        let l = LatencyRecord::of(&h);
        assert_eq!(l.stages.keys().collect::<Vec<_>>(), ["cutout_builder", "scan_ingest"]);
        assert!((l.stages["cutout_builder"].ms - 1.5).abs() < 1e-9 && (l.stages["cutout_builder"].hop_ms - 0.5).abs() < 1e-9);
        assert!((l.e2e_ms - 3.0).abs() < 1e-9, "{}", l.e2e_ms);
    }

    #[test]
    fn records_serialise_flat_and_their_schemas_name_their_fields() {
        let info = ScanInfo::of(&FrameHeader::new(1, 2, 3, 4, SensorGeometry::centred(3, 1.0, 10.0, 30.0)));
        let v = serde_json::to_value(&info).unwrap();
        assert_eq!(v["seq"], 3);
        assert_eq!(v["odom"], serde_json::Value::Null);
        assert_eq!(serde_json::from_value::<ScanInfo>(v).unwrap(), info);
        let schema: serde_json::Value = serde_json::from_slice(&json_schema::<ScanInfo>()).unwrap();
        assert!(schema.to_string().contains("\"stamp_ns\""), "{schema}");
    }
}
