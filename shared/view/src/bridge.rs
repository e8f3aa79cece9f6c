//! The bridge from a set's topics to Foxglove channels on one [`foxglove::Context`]: whichever
//! sinks the context has (the live WebSocket server, an MCAP writer, both) get every frame.
//! The channels and their records are those of [`drow_io::recording`].

use drow_core::pose::{heading, Pose};
use drow_core::sensor::NO_RETURN;
use drow_io::recording::{
    Look,
    json_schema, DetectionsRecord, LatencyRecord, ScanInfo, Topics, TrackEntry, TracksRecord, BASE_FRAME, DETECTIONS_SCHEMA, LATENCY_SCHEMA,
    ODOM_FRAME, SCAN_INFO_SCHEMA, TF_TOPIC, TRACKS_SCHEMA,
};
use drow_ipc::contract::{DetectionRecord, FrameHeader, Stage, TrackedObject};
use drow_service::profile::Observation;
use foxglove::messages::{
    scene_entity_deletion, ArrowPrimitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms, KeyValuePair, LaserScan, Quaternion, SceneEntity,
    SceneEntityDeletion, SceneUpdate, TextPrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use std::sync::Arc;

/// How many frames of each kind went out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Logged {
    pub scans: u64,
    pub detections: u64,
    pub tracks: u64,
}

impl std::fmt::Display for Logged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} scans, {} detection frames, {} track updates", self.scans, self.detections, self.tracks)
    }
}

/// The channels of one scanner prefix (and its tracker's prefix) on a context.
pub struct Bridge {
    scan: Channel<LaserScan>,
    scan_info: Arc<RawChannel>,
    tf: Channel<FrameTransforms>,
    detections: Channel<SceneUpdate>,
    detection_records: Arc<RawChannel>,
    latency: Arc<RawChannel>,
    tracks: Channel<SceneUpdate>,
    track_records: Arc<RawChannel>,
    mount: Pose,
    logged: Logged,
}

fn json_channel(ctx: &Arc<Context>, topic: &str, schema: Schema) -> Arc<RawChannel> {
    ctx.channel_builder(topic).message_encoding("json").schema(schema).build_raw().expect("a message encoding is given")
}

/// Log times are the wall clock when the viewer took the frame (as `ros2 bag record` does); the
/// messages' own timestamps are the sensor's stamp.
fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn vec3(x: f64, y: f64, z: f64) -> Option<Vector3> {
    Some(Vector3 { x, y, z })
}

/// A rotation about z.
fn yaw(angle: f64) -> Option<Quaternion> {
    Some(Quaternion { x: 0.0, y: 0.0, z: (angle / 2.0).sin(), w: (angle / 2.0).cos() })
}

fn pose_at(x: f64, y: f64, z: f64, angle: f64) -> Option<foxglove::messages::Pose> {
    Some(foxglove::messages::Pose { position: vec3(x, y, z), orientation: yaw(angle) })
}

fn color(look: &Look, alpha: f64) -> Option<Color> {
    let [r, g, b] = look.rgb;
    Some(Color { r, g, b, a: alpha })
}

fn meta(pairs: &[(&str, String)]) -> Vec<KeyValuePair> {
    pairs.iter().map(|(k, v)| KeyValuePair { key: k.to_string(), value: v.clone() }).collect()
}

fn probs_meta(probs: &[f32; 4]) -> impl Iterator<Item = (&'static str, String)> + '_ {
    ["p_background", "p_wheelchair", "p_walker", "p_person"].into_iter().zip(probs.iter().map(|p| format!("{p:.3}")))
}

/// Replaces every entity of the topic: the scene shows this frame only.
fn replace_all(ts: Timestamp) -> Vec<SceneEntityDeletion> {
    vec![SceneEntityDeletion { timestamp: Some(ts), r#type: scene_entity_deletion::Type::All as i32, id: String::new() }]
}

impl Bridge {
    /// The channels of scanner `prefix` and tracker `tracks_prefix` on `ctx`; the scanner sits at
    /// `mount` in the robot's frame (`base_link`).
    pub fn new(ctx: &Arc<Context>, prefix: &str, tracks_prefix: &str, mount: Pose) -> Self {
        let (t, tt) = (Topics::of(prefix), Topics::of(tracks_prefix));
        Bridge {
            scan: ctx.channel_builder(&t.scan).build(),
            scan_info: json_channel(ctx, &t.scan_info, Schema::new(SCAN_INFO_SCHEMA, "jsonschema", json_schema::<ScanInfo>())),
            tf: ctx.channel_builder(TF_TOPIC).build(),
            detections: ctx.channel_builder(&t.detections).build(),
            detection_records: json_channel(ctx, &t.detection_records, Schema::new(DETECTIONS_SCHEMA, "jsonschema", json_schema::<DetectionsRecord>())),
            latency: json_channel(ctx, &t.latency, Schema::new(LATENCY_SCHEMA, "jsonschema", json_schema::<LatencyRecord>())),
            tracks: ctx.channel_builder(&tt.tracks).build(),
            track_records: json_channel(ctx, &tt.track_records, Schema::new(TRACKS_SCHEMA, "jsonschema", json_schema::<TracksRecord>())),
            mount,
            logged: Logged::default(),
        }
    }

    /// The bridge of what `args` listens to, on `ctx`.
    pub fn for_args(ctx: &Arc<Context>, args: &drow_service::listen::ListenArgs) -> Self {
        let s = args.sources();
        Bridge::new(ctx, &s.prefix, &s.tracks_prefix, args.mount.unwrap_or_else(Pose::identity))
    }

    /// What went out so far.
    pub fn logged(&self) -> Logged {
        self.logged
    }

    /// Sends what a collector saw (scans, detections and tracks; other topics and end-of-stream
    /// samples are ignored).
    pub fn log(&mut self, obs: &Observation) {
        let h = &obs.header;
        if h.is_end_of_stream() {
            return;
        }
        let now = wall_ns();
        match obs.stage {
            Stage::ScanIngest => self.log_scan(h, &obs.ranges, now),
            Stage::VotingPublisher => self.log_detections(h, &obs.detections, now),
            Stage::Tracker => self.log_tracks(h, &obs.tracks, now),
            _ => {}
        }
    }

    fn log_json(channel: &RawChannel, record: &impl serde::Serialize, now: u64) {
        let bytes = serde_json::to_vec(record).expect("records serialise");
        channel.log_with_meta(&bytes, PartialMetadata { log_time: Some(now) });
    }

    fn log_scan(&mut self, h: &FrameHeader, ranges: &[f32], now: u64) {
        let ts = stamp(h.stamp_ns);
        let g = &h.sensor;
        let frame_id = h.frame_id.as_str().to_string();
        // No-returns as +inf, which viewers leave out (DROW's 29.96 marker would draw an arc of
        // points); the recording's reader turns them back into the marker.
        let to_range = |r: f32| if r == NO_RETURN { f64::INFINITY } else { r as f64 };
        let scan = LaserScan {
            timestamp: Some(ts),
            frame_id: frame_id.clone(),
            pose: pose_at(0.0, 0.0, 0.0, 0.0),
            start_angle: g.angle_min,
            end_angle: g.angle_min + g.angle_increment * (ranges.len().max(1) - 1) as f64,
            ranges: ranges.iter().map(|&r| to_range(r)).collect(),
            intensities: Vec::new(),
        };
        self.scan.log_with_time(&scan, now);
        Self::log_json(&self.scan_info, &ScanInfo::of(h), now);
        let mut transforms = vec![FrameTransform {
            timestamp: Some(ts),
            parent_frame_id: BASE_FRAME.into(),
            child_frame_id: frame_id,
            translation: vec3(self.mount.translation.x, self.mount.translation.y, 0.0),
            rotation: yaw(heading(&self.mount)),
        }];
        if h.odom.valid != 0 {
            transforms.insert(
                0,
                FrameTransform { timestamp: Some(ts), parent_frame_id: ODOM_FRAME.into(), child_frame_id: BASE_FRAME.into(), translation: vec3(h.odom.x, h.odom.y, 0.0), rotation: yaw(h.odom.phi) },
            );
        }
        self.tf.log_with_time(&FrameTransforms { transforms }, now);
        self.logged.scans += 1;
    }

    fn log_detections(&mut self, h: &FrameHeader, detections: &[DetectionRecord], now: u64) {
        let ts = stamp(h.stamp_ns);
        let entities = detections.iter().enumerate().map(|(i, d)| detection_entity(h, i, d, ts)).collect();
        self.detections.log_with_time(&SceneUpdate { deletions: replace_all(ts), entities }, now);
        let record = DetectionsRecord { frame: h.into(), detections: detections.iter().map(Into::into).collect() };
        Self::log_json(&self.detection_records, &record, now);
        Self::log_json(&self.latency, &LatencyRecord::of(h), now);
        self.logged.detections += 1;
    }

    fn log_tracks(&mut self, h: &FrameHeader, tracks: &[TrackedObject], now: u64) {
        let ts = stamp(h.stamp_ns);
        // Tracks live in the odometry frame; without odometry the tracker's frame is the scan's.
        let odom_frame = if h.odom.valid != 0 { ODOM_FRAME.to_string() } else { h.frame_id.as_str().to_string() };
        let entities = tracks.iter().map(|t| track_entity(t, &odom_frame, ts)).collect();
        self.tracks.log_with_time(&SceneUpdate { deletions: replace_all(ts), entities }, now);
        let record = TracksRecord {
            frame: h.into(),
            odom_frame,
            e2e_ms: h.latency_to(Stage::Tracker).map_or(0.0, |ns| ns as f64 * 1e-6),
            tracks: tracks.iter().map(TrackEntry::from).collect(),
        };
        Self::log_json(&self.track_records, &record, now);
        self.logged.tracks += 1;
    }
}

/// A detection as a leg-height cylinder in its class colour (faint below the model's operating
/// threshold) with its class and probability above it.
fn detection_entity(h: &FrameHeader, i: usize, d: &DetectionRecord, ts: Timestamp) -> SceneEntity {
    let (x, y) = (d.x_ros as f64, d.y_ros as f64);
    let look = Look::of_detection(d);
    let name = drow_io::recording::class_name(d.class);
    let mut pairs = vec![("class", name.to_string()), ("votes", d.votes.to_string()), ("above_threshold", d.above_threshold().to_string()), ("seq", h.seq.to_string())];
    pairs.extend(probs_meta(&d.probs));
    SceneEntity {
        timestamp: Some(ts),
        frame_id: h.frame_id.as_str().to_string(),
        id: format!("detection-{i}"),
        metadata: meta(&pairs),
        cylinders: vec![CylinderPrimitive { pose: pose_at(x, y, 0.4, 0.0), size: vec3(0.3, 0.3, 0.8), bottom_scale: 1.0, top_scale: 1.0, color: color(&look, look.alpha) }],
        texts: vec![TextPrimitive { pose: pose_at(x, y, 1.0, 0.0), billboard: true, font_size: 14.0, scale_invariant: true, color: color(&look, 1.0), text: look.label.clone() }],
        ..Default::default()
    }
}

/// A track as a ring in its class colour, an arrow along its velocity (one second of travel)
/// and its identity; tentative tracks faint.
fn track_entity(t: &TrackedObject, frame: &str, ts: Timestamp) -> SceneEntity {
    let (x, y) = (t.x_odom, t.y_odom);
    let look = Look::of_track(t);
    let speed = (t.vx_odom as f64).hypot(t.vy_odom as f64);
    let name = drow_io::recording::class_name(t.class);
    let mut pairs = vec![
        ("id", t.id.to_string()),
        ("state", if t.is_confirmed() { "confirmed" } else { "tentative" }.to_string()),
        ("class", name.to_string()),
        ("score", format!("{:.3}", t.score)),
        ("speed_mps", format!("{speed:.2}")),
        ("age_s", format!("{:.1}", t.age_s)),
        ("hits", t.hits.to_string()),
    ];
    pairs.extend(probs_meta(&t.probs));
    let arrows = look
        .velocity
        .map(|(vx, vy)| ArrowPrimitive {
            pose: pose_at(x, y, 0.9, vy.atan2(vx)),
            shaft_length: vx.hypot(vy),
            shaft_diameter: 0.04,
            head_length: 0.15,
            head_diameter: 0.12,
            color: color(&look, 1.0),
        })
        .into_iter()
        .collect();
    SceneEntity {
        timestamp: Some(ts),
        frame_id: frame.to_string(),
        id: format!("track-{}", t.id),
        metadata: meta(&pairs),
        cylinders: vec![CylinderPrimitive { pose: pose_at(x, y, 0.9, 0.0), size: vec3(0.6, 0.6, 0.05), bottom_scale: 1.0, top_scale: 1.0, color: color(&look, look.alpha) }],
        arrows,
        texts: vec![TextPrimitive { pose: pose_at(x, y, 1.3, 0.0), billboard: true, font_size: 14.0, scale_invariant: true, color: color(&look, 1.0), text: look.label.clone() }],
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use drow_ipc::contract::{Odometry, SensorGeometry};

    fn observation(stage: Stage, frame: u64) -> Observation {
        let mut header = FrameHeader::new(7, frame, 100 + frame, 1_000_000_000 + frame * 80_000_000, SensorGeometry::centred(5, 1.0, 12.5, 29.96));
        header.odom = Odometry::new(0.1 * frame as f64, -0.2, 0.3 + 0.01 * frame as f64);
        let mut obs = Observation { stage, header, received_ns: 0, detections: Vec::new(), tracks: Vec::new(), ranges: Vec::new() };
        match stage {
            Stage::ScanIngest => obs.ranges = vec![1.0, 2.5, NO_RETURN, 3.25 + frame as f32, 0.5],
            Stage::VotingPublisher => obs.detections = vec![DetectionRecord::new(0.5, 2.0, [0.2, 0.1, 0.1, 0.6], 4)],
            Stage::Tracker => obs.tracks = vec![TrackedObject { id: 3, class: 3, x_odom: 1.0, vx_odom: 0.8, ..Default::default() }],
            _ => {}
        }
        obs
    }

    /// A recording of `frames` frames of every kind, as bytes.
    fn recording(dir: &std::path::Path, frames: u64) -> (std::path::PathBuf, Vec<Observation>) {
        let path = dir.join("run.mcap");
        let ctx = Context::new();
        let mut bridge = Bridge::new(&ctx, "front", "front", drow_core::pose::pose(0.3, 0.0, 0.0));
        let writer = ctx.mcap_writer().create_new_buffered_file(&path).unwrap();
        let mut scans = Vec::new();
        for frame in 0..frames {
            for stage in [Stage::ScanIngest, Stage::VotingPublisher, Stage::Tracker] {
                let obs = observation(stage, frame);
                bridge.log(&obs);
                if stage == Stage::ScanIngest {
                    scans.push(obs);
                }
            }
        }
        assert_eq!(bridge.logged(), Logged { scans: frames, detections: frames, tracks: frames });
        writer.close().unwrap();
        (path, scans)
    }

    #[test]
    fn a_recording_reads_back_as_it_was_sent() {
        let dir = tempfile::tempdir().unwrap();
        let (path, sent) = recording(dir.path(), 6);
        let read = drow_io::recording::read_scans(&path, None).unwrap();
        assert_eq!((read.prefix.as_str(), read.scans.len(), read.stopped.is_none()), ("front", 6, true));
        for (scan, obs) in read.scans.iter().zip(&sent) {
            assert_eq!(scan.ranges, obs.ranges, "no-returns come back as DROW's marker");
            assert_eq!(scan.info, ScanInfo::of(&obs.header));
        }
        let (_, detections, _) = drow_io::recording::read_detections(&path, Some("front")).unwrap();
        assert_eq!(detections.len(), 6);
        assert_eq!(detections[2].detections[0].class_name, "person");
        let (_, tracks, _) = drow_io::recording::read_tracks(&path, None).unwrap();
        assert_eq!((tracks[0].odom_frame.as_str(), tracks[0].tracks[0].id), ("odom", 3));
        let e = drow_io::recording::read_scans(&path, Some("rear")).unwrap_err().to_string();
        assert!(e.contains("recorded prefixes: front"), "{e}");
    }

    #[test]
    fn a_cut_recording_keeps_the_scans_before_the_cut_and_never_panics() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = recording(dir.path(), 40);
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        for len in (0..bytes.len()).step_by(bytes.len() / 97 + 1) {
            std::fs::write(&cut, &bytes[..len]).unwrap();
            match drow_io::recording::read_scans(&cut, None) {
                Ok(r) => {
                    assert!(r.scans.len() <= 40);
                    assert!(r.stopped.is_some() || r.scans.len() == 40, "a cut file says so ({len} bytes)");
                }
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        // Without its closing magic (a recorder killed while it finished), every frame is there.
        std::fs::write(&cut, &bytes[..bytes.len() - 8]).unwrap();
        assert_eq!(drow_io::recording::read_scans(&cut, None).unwrap().scans.len(), 40);
    }
}
