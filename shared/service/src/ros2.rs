//! ROS 2 without a ROS installation, over RustDDS (`ros2-client`): the `ros2` source of
//! `scan-ingest` (`sensor_msgs/LaserScan`, odometry from `nav_msgs/Odometry`) and the messages of
//! the `ros2-bridge` service (detections and tracks as `geometry_msgs/PoseArray` and
//! `vision_msgs/Detection3DArray`: class scores in the hypotheses, track ids in `id`). Frames and
//! conventions per REP 103 / REP 105: positions in metres, x forward, y left; detections in the
//! scan's frame, tracks in the odometry frame. The DDS domain is `$ROS_DOMAIN_ID` (0 unset), as
//! for every ROS 2 node.

use crate::ingest::{scan_from_ros, ScanSource, Skipped, SourceScan};
use drow_core::dataset::Odom;
use drow_core::error::{Error, Result};
use drow_core::pose::pose;
use drow_io::ros2_msgs::{
    marker_action, marker_type, BoundingBox3D, ColorRGBA, Detection3D, Detection3DArray, Header, HumbleMarkerArray, LaserScan, Marker, MarkerArray, ObjectHypothesis,
    ObjectHypothesisWithPose, Odometry, Pose, PoseArray, PoseWithCovariance, TFMessage, Time, Vector3,
};
use drow_io::recording::Look;
use drow_ipc::contract::{DetectionRecord, FrameHeader, TrackedObject};
use drow_ipc::transport::shutdown_requested;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::{Context, ContextOptions, Node, Publisher, Subscription};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The DDS domain: `$ROS_DOMAIN_ID`, 0 when unset.
pub fn domain_id() -> Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => v
            .trim()
            .parse::<u16>()
            .ok()
            .filter(|d| *d <= 232)
            .ok_or_else(|| Error::Invalid(format!("ROS_DOMAIN_ID={v:?}: need a domain 0 to 232"))),
        _ => Ok(0),
    }
}

/// A ROS 2 node named `name` on `$ROS_DOMAIN_ID`.
pub fn node(name: &str) -> Result<Node> {
    let domain = domain_id()?;
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).map_err(|e| Error::Invalid(format!("ROS 2 (DDS domain {domain}): {e}")))?;
    let name = NodeName::new("/", name).map_err(|e| Error::Invalid(format!("ROS 2 node name {name:?}: {e:?}")))?;
    ctx.new_node(name, NodeOptions::new()).map_err(|e| Error::Invalid(format!("ROS 2 node (DDS domain {domain}): {e:?}")))
}

/// A topic name as ROS 2 takes it (`/scan`, `/robot/front/scan`; a relative name is in `/`).
pub fn topic_name(topic: &str) -> Result<Name> {
    Name::parse(topic).map_err(|e| Error::Invalid(format!("ROS 2 topic {topic:?}: {e:?}")))
}

/// The sensor-data profile of ROS 2 drivers (best effort, the last 5): a subscriber of it matches
/// reliable and best-effort publishers alike.
pub fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default().reliability_best_effort().history(History::KeepLast { depth: 5 }).durability(Durability::Volatile)
}

/// Reliable, the last 10: what the bridge publishes with (RViz's and `ros2 topic echo`'s
/// defaults match it).
pub fn reliable_qos() -> QosProfile {
    QosProfile::publisher_default().reliability_reliable(WhenFull::DEFAULT).history(History::KeepLast { depth: 10 }).durability(Durability::Volatile)
}

/// What `/tf` subscribers take: every transform, reliable or not, the last 100 (a robot's state
/// publisher sends many frames per tick on the same topic).
pub fn tf_qos() -> QosProfile {
    sensor_qos().history(History::KeepLast { depth: 100 })
}

fn subscription<M: 'static + for<'de> serde::Deserialize<'de>>(node: &mut Node, topic: &str, package: &str, kind: &str, qos: &QosProfile) -> Result<Subscription<M>> {
    let t = node
        .create_topic(&topic_name(topic)?, MessageTypeName::new(package, kind), qos)
        .map_err(|e| Error::Invalid(format!("ROS 2 topic {topic} ({package}/{kind}): {e:?}")))?;
    node.create_subscription::<M>(&t, None).map_err(|e| Error::Invalid(format!("ROS 2 subscription to {topic}: {e:?}")))
}

/// A publisher of `package/kind` on `topic`.
pub fn publisher<M: serde::Serialize>(node: &mut Node, topic: &str, package: &str, kind: &str) -> Result<Publisher<M>> {
    let t = node
        .create_topic(&topic_name(topic)?, MessageTypeName::new(package, kind), &reliable_qos())
        .map_err(|e| Error::Invalid(format!("ROS 2 topic {topic} ({package}/{kind}): {e:?}")))?;
    node.create_publisher::<M>(&t, None).map_err(|e| Error::Invalid(format!("ROS 2 publisher on {topic}: {e:?}")))
}

/// How long odometry is kept to interpolate scans at.
const ODOM_WINDOW_S: f64 = 2.0;
/// Silence after which the source says so (once, until scans come again).
const SILENCE: Duration = Duration::from_secs(5);
/// The longest an idle source sleeps on its subscriptions' events before it looks at the
/// shutdown flag and the silence again (a scan or odometry sample wakes it at once).
const WAKE: Duration = Duration::from_millis(100);
const SCANS: Token = Token(0);
const ODOMETRY: Token = Token(1);

/// Where a ROS 2 source takes the robot's pose from.
#[derive(Clone, Debug, PartialEq)]
pub enum Ros2Odometry {
    /// No odometry: the temporal cutouts are not motion-corrected.
    None,
    /// A `nav_msgs/Odometry` topic.
    Topic(String),
    /// One transform of `/tf` (`tf2_msgs/TFMessage`): the pose of `child` (e.g. `base_link`) in
    /// `parent` (e.g. `odom`), REP 105's odometry. It must be published as one transform; a
    /// chain (`odom -> base_footprint -> base_link`) is not composed.
    Tf { parent: String, child: String },
}

impl Ros2Odometry {
    /// From `odom_topic` and `odom_frames` (`PARENT,CHILD`), which exclude each other.
    pub fn from_fields(odom_topic: Option<&str>, odom_frames: Option<&str>) -> Result<Self> {
        match (odom_topic, odom_frames) {
            (Some(_), Some(_)) => Err(Error::Invalid("source: odom_topic and odom_frames exclude each other (odometry from a topic, or from /tf)".into())),
            (Some(t), None) => Ok(Ros2Odometry::Topic(t.to_string())),
            (None, Some(frames)) => {
                let (parent, child) = frames
                    .split_once(',')
                    .map(|(p, c)| (p.trim().trim_start_matches('/'), c.trim().trim_start_matches('/')))
                    .filter(|(p, c)| !p.is_empty() && !c.is_empty() && !c.contains(',') && p != c)
                    .ok_or_else(|| Error::Invalid(format!("source: odom_frames = {frames:?}: need PARENT,CHILD, two frame ids such as odom,base_link")))?;
                Ok(Ros2Odometry::Tf { parent: parent.to_string(), child: child.to_string() })
            }
            (None, None) => Ok(Ros2Odometry::None),
        }
    }

    fn describe(&self) -> Option<String> {
        match self {
            Ros2Odometry::None => None,
            Ros2Odometry::Topic(t) => Some(t.clone()),
            Ros2Odometry::Tf { parent, child } => Some(format!("/tf {parent} -> {child}")),
        }
    }
}

/// The subscription odometry arrives on.
enum OdomSubscription {
    None,
    Topic(Subscription<Odometry>),
    Tf { sub: Subscription<TFMessage>, parent: String, child: String },
}

/// Live `sensor_msgs/LaserScan`s of a ROS 2 topic, each with the robot's pose interpolated from
/// a `nav_msgs/Odometry` topic or a `/tf` transform when one is named (the last 2 s are kept).
/// ROS 2 headers have no sequence number: scans are numbered as they arrive.
pub struct Ros2Source {
    topic: String,
    scans: Subscription<LaserScan>,
    /// Where odometry comes from, in words (`None`: no odometry).
    odom_from: Option<String>,
    odom: OdomSubscription,
    poses: VecDeque<Odom>,
    rate_hz: f64,
    domain: u16,
    seq: u64,
    last: Instant,
    said_silent: bool,
    /// Woken by the subscriptions' DDS readers: an idle source sleeps instead of polling.
    poll: Poll,
    events: Events,
    /// Dropped last: its entities leave the node first.
    _node: Node,
}

impl Ros2Source {
    /// Subscribes to `topic` (and the odometry) with the sensor-data QoS; `rate_hz` is assumed
    /// for scans without `scan_time`.
    pub fn open(topic: &str, odometry: &Ros2Odometry, rate_hz: f64) -> Result<Self> {
        let domain = domain_id()?;
        let mut node = node("drow_scan_ingest")?;
        let mut scans = subscription::<LaserScan>(&mut node, topic, "sensor_msgs", "LaserScan", &sensor_qos())?;
        let mut odom = match odometry {
            Ros2Odometry::None => OdomSubscription::None,
            Ros2Odometry::Topic(t) => OdomSubscription::Topic(subscription(&mut node, t, "nav_msgs", "Odometry", &sensor_qos())?),
            Ros2Odometry::Tf { parent, child } => OdomSubscription::Tf {
                sub: subscription(&mut node, "/tf", "tf2_msgs", "TFMessage", &tf_qos())?,
                parent: parent.clone(),
                child: child.clone(),
            },
        };
        let poll = Poll::new().map_err(|e| Error::Invalid(format!("ROS 2 source on {topic}: no event poll: {e}")))?;
        let register = |what: &str, r: std::io::Result<()>| r.map_err(|e| Error::Invalid(format!("ROS 2 source: cannot wait on {what}: {e}")));
        register(topic, poll.registry().register(&mut scans, SCANS, Interest::READABLE))?;
        match &mut odom {
            OdomSubscription::None => {}
            OdomSubscription::Topic(sub) => register("odometry", poll.registry().register(sub, ODOMETRY, Interest::READABLE))?,
            OdomSubscription::Tf { sub, .. } => register("/tf", poll.registry().register(sub, ODOMETRY, Interest::READABLE))?,
        }
        Ok(Ros2Source {
            topic: topic.to_string(),
            scans,
            odom_from: odometry.describe(),
            odom,
            poses: VecDeque::new(),
            rate_hz,
            domain,
            seq: 0,
            last: Instant::now(),
            said_silent: false,
            poll,
            events: Events::with_capacity(8),
            _node: node,
        })
    }

    fn take_odometry(&mut self) {
        let at = |stamp_ns: u64, x: f64, y: f64, yaw: f64| Odom { seq: 0, time: stamp_ns as f64 * 1e-9, pose: pose(x, y, yaw) };
        match &self.odom {
            OdomSubscription::None => return,
            OdomSubscription::Topic(sub) => {
                while let Ok(Some((o, _))) = sub.take() {
                    let o = o.to_ros1(0);
                    self.poses.push_back(at(o.header.stamp_ns, o.pose.position[0], o.pose.position[1], o.pose.yaw()));
                }
            }
            OdomSubscription::Tf { sub, parent, child } => {
                while let Ok(Some((msg, _))) = sub.take() {
                    for t in msg.transforms {
                        // tf2 frame ids carry no leading slash; older publishers' may.
                        if t.header.frame_id.trim_start_matches('/') == parent && t.child_frame_id.trim_start_matches('/') == child {
                            let (p, q) = (t.transform.translation, t.transform.rotation);
                            let yaw = drow_core::pose::yaw_of_quaternion(q.x, q.y, q.z, q.w);
                            // Out-of-order stamps (several publishers) would break the interpolation.
                            if self.poses.back().is_none_or(|last| last.time < t.header.stamp.to_ns() as f64 * 1e-9) {
                                self.poses.push_back(at(t.header.stamp.to_ns(), p.x, p.y, yaw));
                            }
                        }
                    }
                }
            }
        }
        let newest = self.poses.back().map_or(0.0, |p| p.time);
        while self.poses.front().is_some_and(|p| p.time < newest - ODOM_WINDOW_S) {
            self.poses.pop_front();
        }
    }
}

impl ScanSource for Ros2Source {
    fn describe(&self) -> String {
        let odom = self.odom_from.as_deref().map(|t| format!(", odometry from {t}")).unwrap_or_default();
        format!("ROS 2 topic {} (DDS domain {}){odom}", self.topic, self.domain)
    }

    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>> {
        loop {
            if shutdown_requested() {
                return Ok(None);
            }
            self.take_odometry();
            match self.scans.take() {
                Ok(Some((scan, _))) => {
                    let seq = self.seq;
                    self.seq += 1;
                    self.last = Instant::now();
                    if self.said_silent {
                        tracing::info!("{}: scans again", self.topic);
                        self.said_silent = false;
                    }
                    let poses = self.odom_from.is_some().then(|| self.poses.make_contiguous() as &[Odom]).filter(|p| !p.is_empty());
                    if let (Some(from), None) = (&self.odom_from, poses) {
                        return Ok(Some(Err(Skipped { reason: format!("{}: scan {seq} before any odometry on {from}", self.topic) })));
                    }
                    let stamp = scan.header.stamp.to_ns();
                    return Ok(Some(Ok(scan_from_ros(&scan.to_ros1(seq as u32), seq, stamp, self.rate_hz, poses))));
                }
                Ok(None) => {}
                Err(e) => return Ok(Some(Err(Skipped { reason: format!("{}: a LaserScan that does not decode: {e:?}", self.topic) }))),
            }
            if !self.said_silent && self.last.elapsed() > SILENCE {
                tracing::warn!(
                    "{}: no LaserScan for {} s (is the driver running, on DDS domain {} (ROS_DOMAIN_ID)?)",
                    self.topic,
                    SILENCE.as_secs(),
                    self.domain
                );
                self.said_silent = true;
            }
            // Every sample already there was taken above, so an event means a new one.
            match self.poll.poll(&mut self.events, Some(WAKE)) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::Invalid(format!("ROS 2 source: waiting for scans on {}: {e}", self.topic))),
            }
        }
    }

    fn rewind(&mut self) -> Result<()> {
        Err(Error::Invalid("a live ROS 2 topic cannot be replayed from the start".into()))
    }
}

/// The ROS 2 header of a frame: its sensor stamp, in `frame_id`.
fn header(h: &FrameHeader, frame_id: &str) -> Header {
    Header { stamp: Time::from_ns(h.stamp_ns), frame_id: frame_id.to_string() }
}

/// The class ids of the hypotheses (`vision_msgs` leaves them to the detector).
pub const CLASS_IDS: [&str; 4] = ["background", "wheelchair", "walker", "person"];

fn hypotheses(probs: &[f32; 4], pose: Pose) -> Vec<ObjectHypothesisWithPose> {
    // Foreground classes, most likely first (background is `1 - sum` where voting did not
    // rescale it, and says nothing a consumer needs).
    let mut order: Vec<usize> = (1..4).collect();
    order.sort_by(|a, b| probs[*b].total_cmp(&probs[*a]));
    order
        .into_iter()
        .map(|c| ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis { class_id: CLASS_IDS[c].to_string(), score: probs[c] as f64 },
            pose: PoseWithCovariance { pose, ..Default::default() },
        })
        .collect()
}

/// The PoseArray and the Detection3DArray of `items` (pose, class distribution, id), each in a
/// box of `size`.
fn messages(head: Header, items: impl Iterator<Item = (Pose, [f32; 4], String)>, size: Vector3) -> (PoseArray, Detection3DArray) {
    let (mut poses, mut detections) = (Vec::new(), Vec::new());
    for (pose, probs, id) in items {
        poses.push(pose);
        detections.push(Detection3D { header: head.clone(), results: hypotheses(&probs, pose), bbox: BoundingBox3D { center: pose, size }, id });
    }
    (PoseArray { header: head.clone(), poses }, Detection3DArray { header: head, detections })
}

/// A frame's detections: their positions (PoseArray) and their class scores (Detection3DArray,
/// a 0.5 m box each, `id` empty), in the scan's frame.
pub fn detection_messages(h: &FrameHeader, detections: &[DetectionRecord]) -> (PoseArray, Detection3DArray) {
    let items = detections.iter().map(|d| (Pose::planar(d.x_ros as f64, d.y_ros as f64, 0.0), d.probs, String::new()));
    messages(header(h, h.frame_id.as_str()), items, Vector3 { x: 0.5, y: 0.5, z: 1.0 })
}

/// A tracker update's tracks: positions with the heading of their velocity (PoseArray) and
/// their class scores with the track id in `id` (Detection3DArray), in `odom_frame`.
pub fn track_messages(h: &FrameHeader, tracks: &[TrackedObject], odom_frame: &str) -> (PoseArray, Detection3DArray) {
    let items = tracks.iter().map(|t| (Pose::planar(t.x_odom, t.y_odom, (t.vy_odom as f64).atan2(t.vx_odom as f64)), t.probs, t.id.to_string()));
    messages(header(h, odom_frame), items, Vector3 { x: 0.6, y: 0.6, z: 1.0 })
}

fn color(look: &Look, a: f64) -> ColorRGBA {
    let [r, g, b] = look.rgb.map(|c| c as f32);
    ColorRGBA { r, g, b, a: a as f32 }
}

/// One frame's markers: a DELETEALL that clears the last frame, then per object a cylinder in its
/// class colour, a label above it and, where it moves, an arrow of one second of travel (the
/// same [`Look`] as the Foxglove scene's).
fn markers(head: &Header, ns: &str, items: impl Iterator<Item = (Pose, Look)>) -> MarkerArray {
    let base = Marker { header: head.clone(), ns: ns.to_string(), action: marker_action::ADD, ..Default::default() };
    let mut out = vec![Marker { action: marker_action::DELETEALL, ..base.clone() }];
    for (i, (pose, look)) in items.enumerate() {
        let id = 3 * i as i32;
        let at = |z: f64| Pose { position: Vector3 { z, ..pose.position }, ..pose };
        out.push(Marker { id, r#type: marker_type::CYLINDER, pose: at(0.4), scale: Vector3 { x: 0.3, y: 0.3, z: 0.8 }, color: color(&look, look.alpha), ..base.clone() });
        let label = Marker { id: id + 1, r#type: marker_type::TEXT_VIEW_FACING, pose: at(1.0), scale: Vector3 { x: 0.0, y: 0.0, z: 0.2 }, color: color(&look, 1.0), ..base.clone() };
        out.push(Marker { text: look.label.clone(), ..label });
        if let Some((vx, vy)) = look.velocity {
            let arrow = Pose::planar(pose.position.x, pose.position.y, vy.atan2(vx));
            let arrow = Pose { position: Vector3 { z: 0.9, ..arrow.position }, ..arrow };
            out.push(Marker { id: id + 2, r#type: marker_type::ARROW, pose: arrow, scale: Vector3 { x: vx.hypot(vy), y: 0.05, z: 0.05 }, color: color(&look, 1.0), ..base.clone() });
        }
    }
    MarkerArray { markers: out }
}

/// A frame's detections as markers, in the scan's frame (faint below the operating threshold).
pub fn detection_markers(h: &FrameHeader, detections: &[DetectionRecord]) -> MarkerArray {
    let items = detections.iter().map(|d| (Pose::planar(d.x_ros as f64, d.y_ros as f64, 0.0), Look::of_detection(d)));
    markers(&header(h, h.frame_id.as_str()), "drow_detections", items)
}

/// A tracker update's tracks as markers, in `odom_frame` (faint while tentative).
pub fn track_markers(h: &FrameHeader, tracks: &[TrackedObject], odom_frame: &str) -> MarkerArray {
    let items = tracks.iter().map(|t| (Pose::planar(t.x_odom, t.y_odom, 0.0), Look::of_track(t)));
    markers(&header(h, odom_frame), "drow_tracks", items)
}

/// Where the bridge publishes, and what.
#[derive(Clone, Debug, clap::Args)]
pub struct BridgeTopics {
    /// The detections' positions (`geometry_msgs/PoseArray`, in the scan's frame).
    #[arg(long, default_value = "/drow/detections")]
    pub detections_topic: String,
    /// The detections with their class scores (`vision_msgs/Detection3DArray`).
    #[arg(long, default_value = "/drow/detection_array")]
    pub detection_array_topic: String,
    /// The tracks' positions, heading along their velocity (`geometry_msgs/PoseArray`, in the
    /// fixed frame).
    #[arg(long, default_value = "/drow/tracks")]
    pub tracks_topic: String,
    /// The tracks with their class scores and ids (`vision_msgs/Detection3DArray`, `id` = track id).
    #[arg(long, default_value = "/drow/track_array")]
    pub track_array_topic: String,
    /// The detections as `visualization_msgs/MarkerArray` (for RViz).
    #[arg(long, default_value = "/drow/detection_markers")]
    pub detection_markers_topic: String,
    /// The tracks as `visualization_msgs/MarkerArray`, with velocity arrows and ids.
    #[arg(long, default_value = "/drow/track_markers")]
    pub track_markers_topic: String,
    /// The `Marker` layout of the robot's ROS 2: `iron` (Iron, Jazzy, Kilted and later) or
    /// `humble` (Humble, without the texture and mesh-file fields Iron added).
    #[arg(long, value_enum, default_value_t = MarkerLayout::Iron)]
    pub marker_layout: MarkerLayout,
    /// The odometry frame of the tracks (REP 105), as the peers' `fixed_frame`; a source without
    /// odometry puts the tracks in the scan's frame instead.
    #[arg(long, default_value = "odom")]
    pub fixed_frame: String,
    /// Publish every detection and tentative track, not only those that reach the model's
    /// operating thresholds and the confirmed tracks.
    #[arg(long)]
    pub all: bool,
}

/// Which `visualization_msgs/Marker` the subscribers' ROS 2 has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MarkerLayout {
    Iron,
    Humble,
}

/// A marker publisher in one of the layouts.
enum MarkerPublisher {
    Iron(Publisher<MarkerArray>),
    Humble(Publisher<HumbleMarkerArray>),
}

impl MarkerPublisher {
    fn open(node: &mut Node, topic: &str, layout: MarkerLayout) -> Result<Self> {
        Ok(match layout {
            MarkerLayout::Iron => MarkerPublisher::Iron(publisher(node, topic, "visualization_msgs", "MarkerArray")?),
            MarkerLayout::Humble => MarkerPublisher::Humble(publisher(node, topic, "visualization_msgs", "MarkerArray")?),
        })
    }

    fn publish(&self, markers: MarkerArray) -> std::result::Result<(), String> {
        match self {
            MarkerPublisher::Iron(p) => p.publish(markers).map_err(|e| format!("{e:?}")),
            MarkerPublisher::Humble(p) => p.publish(markers.into()).map_err(|e| format!("{e:?}")),
        }
    }
}

/// The ROS 2 publishers of a set's detections and tracks.
pub struct Bridge {
    detections: Publisher<PoseArray>,
    detection_array: Publisher<Detection3DArray>,
    tracks: Publisher<PoseArray>,
    track_array: Publisher<Detection3DArray>,
    detection_markers: MarkerPublisher,
    track_markers: MarkerPublisher,
    topics: BridgeTopics,
    /// Frames published: detections, tracks.
    pub published: (u64, u64),
    /// Dropped last: its entities leave the node first.
    _node: Node,
}

impl Bridge {
    /// A node with the four publishers.
    pub fn open(topics: BridgeTopics) -> Result<Self> {
        let mut node = node("drow_bridge")?;
        Ok(Bridge {
            detections: publisher(&mut node, &topics.detections_topic, "geometry_msgs", "PoseArray")?,
            detection_array: publisher(&mut node, &topics.detection_array_topic, "vision_msgs", "Detection3DArray")?,
            tracks: publisher(&mut node, &topics.tracks_topic, "geometry_msgs", "PoseArray")?,
            track_array: publisher(&mut node, &topics.track_array_topic, "vision_msgs", "Detection3DArray")?,
            detection_markers: MarkerPublisher::open(&mut node, &topics.detection_markers_topic, topics.marker_layout)?,
            track_markers: MarkerPublisher::open(&mut node, &topics.track_markers_topic, topics.marker_layout)?,
            _node: node,
            topics,
            published: (0, 0),
        })
    }

    /// Publishes what a listener saw (detections and tracks; end-of-stream samples are not sent).
    pub fn publish(&mut self, obs: &crate::profile::Observation) -> Result<()> {
        let h = &obs.header;
        if h.is_end_of_stream() {
            return Ok(());
        }
        let failed = |topic: &str, e: String| Error::Invalid(format!("ROS 2 publish on {topic}: {e}"));
        match obs.stage {
            drow_ipc::contract::Stage::VotingPublisher => {
                let shown: Vec<DetectionRecord> = obs.detections.iter().filter(|d| self.topics.all || d.above_threshold()).copied().collect();
                let (poses, array) = detection_messages(h, &shown);
                self.detections.publish(poses).map_err(|e| failed(&self.topics.detections_topic, format!("{e:?}")))?;
                self.detection_array.publish(array).map_err(|e| failed(&self.topics.detection_array_topic, format!("{e:?}")))?;
                let marks = detection_markers(h, &shown);
                self.detection_markers.publish(marks).map_err(|e| failed(&self.topics.detection_markers_topic, e))?;
                self.published.0 += 1;
            }
            drow_ipc::contract::Stage::Tracker => {
                let shown: Vec<TrackedObject> = obs.tracks.iter().filter(|t| self.topics.all || t.is_confirmed()).copied().collect();
                let frame = if h.odom.valid != 0 { self.topics.fixed_frame.as_str() } else { h.frame_id.as_str() };
                let (poses, array) = track_messages(h, &shown, frame);
                self.tracks.publish(poses).map_err(|e| failed(&self.topics.tracks_topic, format!("{e:?}")))?;
                self.track_array.publish(array).map_err(|e| failed(&self.topics.track_array_topic, format!("{e:?}")))?;
                let marks = track_markers(h, &shown, frame);
                self.track_markers.publish(marks).map_err(|e| failed(&self.topics.track_markers_topic, e))?;
                self.published.1 += 1;
            }
            _ => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_parse_and_bad_ones_are_refused() {
        for topic in ["/scan", "/robot/front/scan"] {
            assert_eq!(topic_name(topic).unwrap().to_string(), topic);
        }
        assert!(topic_name("").is_err() && topic_name("/bad name").is_err());
    }

    #[test]
    fn hypotheses_are_the_foreground_classes_most_likely_first() {
        let h = hypotheses(&[0.5, 0.1, 0.3, 0.2], Pose::default());
        let ids: Vec<&str> = h.iter().map(|o| o.hypothesis.class_id.as_str()).collect();
        assert_eq!(ids, ["walker", "person", "wheelchair"]);
        assert!((h[0].hypothesis.score - 0.3).abs() < 1e-6);
    }
}
