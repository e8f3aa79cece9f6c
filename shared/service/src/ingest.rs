//! Scan sources and the replay loop of the `scan-ingest` service: the entry of the pipeline
//! (paper Sec. "Deep Person Detection": the network consumes one laser scan at a time).
//!
//! Sources: a DROW-format sequence ([`SequenceSource`]), a ROS1 bag ([`BagSource`],
//! `sensor_msgs/LaserScan` plus `nav_msgs/Odometry` when the bag has it), a ROS 2 bag
//! ([`Rosbag2Source`], MCAP or sqlite3 storage, the same messages in CDR), the live scan
//! simulator ([`SimSource`], endless, with its drifting odometry) and a live Hokuyo scanner
//! ([`crate::hokuyo::HokuyoSource`], SCIP 2.0 over TCP or serial). Recordings and the simulator
//! are replayed at their recorded pace — for the simulator, the sensor's rate — (optionally sped
//! up) or as fast as the pipeline takes it, and optionally loop; a live scanner is published as
//! its scans come.
//!
//! **Beam-count changes.** The first scan fixes the stream's geometry. A later scan with another
//! beam count (or a bag message that does not decode) is *skipped*: logged with where it was,
//! counted in [`IngestSummary::skipped`] and in the header's `stages[0].dropped`, never sent —
//! downstream tensors assume one geometry, and a live robot should not stop for one bad scan.

use drow_core::dataset::{interpolate_pose, Odom, Sequence};
use drow_core::error::{Error, Result};
use drow_core::pose::{pose, Pose};
use drow_core::sensor::SensorProfile;
use drow_io::rosbag::{check_type, decode_raw, BagReader, LaserScan, Odometry as RosOdometry, RosMessage};
use drow_ipc::contract::{FrameHeader, FrameId, Odometry, Scans, SensorGeometry, TensorShape};
use drow_ipc::transport::{shutdown_requested, sleep_unless_shutdown, Output};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One scan as a source produced it, before it is published.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceScan {
    /// The source's scan number (DROW `seq`, ROS header seq).
    pub seq: u64,
    /// Sensor time, seconds (recording time column or ROS stamp); paces replays.
    pub time_s: f64,
    /// The stamp exactly, ns, where the source has one (ROS stamps: an f64 of seconds since
    /// 1970 keeps only about 0.2 us); the header's stamp is `time_s` otherwise.
    pub stamp_ns: Option<u64>,
    /// Ranges in the DROW convention (beam 0 rightmost, no-return 29.96).
    pub ranges: Vec<f32>,
    /// Geometry of this scan.
    pub geometry: SensorGeometry,
    /// Pose at the scan's time, when the source has odometry.
    pub odom: Option<Pose>,
}

/// A source could not produce a usable scan here, but the stream can go on.
#[derive(Clone, Debug, PartialEq)]
pub struct Skipped {
    /// Where and what, e.g. "bag x.bag: LaserScan at byte 812: field ranges: ...".
    pub reason: String,
}

/// A stream of scans.
pub trait ScanSource {
    /// What is being replayed, for logs.
    fn describe(&self) -> String;
    /// The next scan; `Ok(None)` at the end; `Err(Skipped)` inside the `Ok` for a bad scan.
    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>>;
    /// Starts over from the first scan (for looping).
    fn rewind(&mut self) -> Result<()>;
    /// Scans the sensor produced that never arrived whole, so far (a live sensor's corrupt
    /// scans and outages); the replay leaves that many frame numbers out, so downstream counts
    /// them as drops.
    fn lost(&self) -> u64 {
        0
    }
}

/// Replays a DROW-format sequence (`PREFIX.csv` and its `.odom2`, `.sensor.json`).
pub struct SequenceSource {
    sequence: Sequence,
    geometry: SensorGeometry,
    row: usize,
}

impl SequenceSource {
    /// Loads the sequence; `sensor` is assumed when it has no `.sensor.json`.
    pub fn open(prefix: &Path, sensor: Option<&SensorProfile>) -> Result<Self> {
        let sequence = Sequence::load(prefix, sensor)?;
        let geometry = SensorGeometry::from_profile(&sequence.sensor);
        Ok(SequenceSource { sequence, geometry, row: 0 })
    }

    /// The loaded sequence.
    pub fn sequence(&self) -> &Sequence {
        &self.sequence
    }
}

impl ScanSource for SequenceSource {
    fn describe(&self) -> String {
        format!("sequence {} ({} scans)", self.sequence.prefix.display(), self.sequence.scans.len())
    }

    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>> {
        let Some(scan) = self.sequence.scans.get(self.row) else { return Ok(None) };
        let out = SourceScan {
            seq: scan.seq,
            time_s: scan.time,
            stamp_ns: None,
            ranges: scan.ranges.clone(),
            geometry: self.geometry,
            odom: self.sequence.pose_at(self.row),
        };
        self.row += 1;
        Ok(Some(Ok(out)))
    }

    fn rewind(&mut self) -> Result<()> {
        self.row = 0;
        Ok(())
    }
}

/// Replays the `LaserScan`s of one topic of a ROS1 bag, with odometry from a
/// `nav_msgs/Odometry` topic (named, or the bag's first such topic) interpolated at each scan.
pub struct BagSource {
    path: PathBuf,
    topic: String,
    reader: BagReader,
    conns: Vec<u32>,
    odom: Option<Vec<Odom>>,
    odom_topic: Option<String>,
    rate_hz: f64,
}

impl BagSource {
    /// Opens the bag; a missing topic (or odometry topic, when named) is an error listing the
    /// topics present. `rate_hz` is assumed for scans whose `scan_time` is 0.
    pub fn open(path: &Path, topic: &str, odom_topic: Option<&str>, rate_hz: f64) -> Result<Self> {
        let reader = BagReader::open(path)?;
        let conns = reader.require_topic(topic)?;
        for c in &conns {
            check_type::<LaserScan>(path, c)?;
        }
        let conns = conns.iter().map(|c| c.id).collect();
        let odom_topic = match odom_topic {
            Some(t) => {
                reader.require_topic(t)?;
                Some(t.to_string())
            }
            None => reader.connections().find(|c| c.msg_type == RosOdometry::TYPE).map(|c| c.topic.clone()),
        };
        let odom = odom_topic.as_deref().map(|t| read_odometry(path, t)).transpose()?;
        Ok(BagSource { path: path.to_path_buf(), topic: topic.to_string(), reader, conns, odom, odom_topic, rate_hz })
    }

    /// The odometry topic in use, if any.
    pub fn odom_topic(&self) -> Option<&str> {
        self.odom_topic.as_deref()
    }
}

/// Every pose of an odometry topic, by header stamp (record time when the stamp is 0).
fn read_odometry(path: &Path, topic: &str) -> Result<Vec<Odom>> {
    let mut reader = BagReader::open(path)?;
    let ids: Vec<u32> = reader.require_topic(topic)?.iter().map(|c| c.id).collect();
    for id in &ids {
        check_type::<RosOdometry>(path, reader.connection(*id).expect("listed"))?;
    }
    let mut out = Vec::new();
    while let Some(m) = reader.next_message()? {
        if !ids.contains(&m.conn) {
            continue;
        }
        let o = decode_raw::<RosOdometry>(path, topic, &m)?;
        out.push(odom_from_ros(&o.msg, o.msg.header.seq as u64, o.time_ns));
    }
    out.sort_by(|a, b| a.time.total_cmp(&b.time));
    Ok(out)
}

/// The header stamp, or the record time where the stamp is 0 (a driver that left it unset).
fn stamp_or(header: &drow_io::rosbag::RosHeader, record_ns: u64) -> u64 {
    if header.stamp_ns != 0 { header.stamp_ns } else { record_ns }
}

/// An odometry message (ROS1 or ROS 2) as a pose at its stamp.
fn odom_from_ros(o: &RosOdometry, seq: u64, record_ns: u64) -> Odom {
    let time = stamp_or(&o.header, record_ns) as f64 * 1e-9;
    Odom { seq, time, pose: pose(o.pose.position[0], o.pose.position[1], o.pose.yaw()) }
}

/// A `LaserScan` (ROS1 or ROS 2) as a source scan: DROW ranges and geometry, its stamp, and the
/// odometry interpolated there.
pub(crate) fn scan_from_ros(scan: &LaserScan, seq: u64, record_ns: u64, rate_hz: f64, odom: Option<&[Odom]>) -> SourceScan {
    let stamp_ns = stamp_or(&scan.header, record_ns);
    let time_s = stamp_ns as f64 * 1e-9;
    SourceScan {
        seq,
        time_s,
        stamp_ns: Some(stamp_ns),
        ranges: scan.to_drow(),
        geometry: scan.geometry(rate_hz),
        odom: odom.map(|o| interpolate_pose(o, time_s)),
    }
}

impl ScanSource for BagSource {
    fn describe(&self) -> String {
        let odom = self.odom_topic.as_deref().map(|t| format!(", odometry from {t}")).unwrap_or_default();
        format!("bag {} topic {}{odom}", self.path.display(), self.topic)
    }

    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>> {
        loop {
            let Some(m) = self.reader.next_message()? else {
                if let Some(stop) = self.reader.stopped() {
                    tracing::warn!("bag {} is damaged, replay ends early: {stop}", self.path.display());
                }
                return Ok(None);
            };
            if !self.conns.contains(&m.conn) {
                continue;
            }
            let scan = match decode_raw::<LaserScan>(&self.path, &self.topic, &m) {
                Ok(s) => s,
                Err(e) => return Ok(Some(Err(Skipped { reason: e.to_string() }))),
            };
            let seq = scan.msg.header.seq as u64;
            return Ok(Some(Ok(scan_from_ros(&scan.msg, seq, scan.time_ns, self.rate_hz, self.odom.as_deref()))));
        }
    }

    fn rewind(&mut self) -> Result<()> {
        self.reader = BagReader::open(&self.path)?;
        Ok(())
    }
}

/// Replays the `LaserScan`s of one topic of a ROS 2 bag ([`drow_io::rosbag2`]: a rosbag2
/// directory, or one `.mcap` / `.db3` file), with odometry from a `nav_msgs/msg/Odometry` topic
/// (named, or the bag's first) interpolated at each scan, as [`BagSource`] does for ROS1. The
/// scan topic's messages are read up front (like a DROW sequence); each decodes when it is sent.
pub struct Rosbag2Source {
    path: PathBuf,
    topic: String,
    scans: Vec<(u64, Vec<u8>)>,
    odom: Option<Vec<Odom>>,
    odom_topic: Option<String>,
    rate_hz: f64,
    row: usize,
}

impl Rosbag2Source {
    /// Reads the bag; a missing topic is an error listing the topics present, a damaged file
    /// keeps what came before the damage (and says so).
    pub fn open(path: &Path, topic: &str, odom_topic: Option<&str>, rate_hz: f64) -> Result<Self> {
        use drow_io::rosbag2::{decode_odometry, read, LASER_SCAN, ODOMETRY};
        let mut bag = read(path, &[LASER_SCAN, ODOMETRY])?;
        let scans = bag.take_topic(path, topic, LASER_SCAN)?;
        let odom_topic = match odom_topic {
            Some(t) => Some(bag.topic(path, t, ODOMETRY)?.info.as_ref().map_or_else(|| t.to_string(), |i| i.name.clone())),
            None => bag.first_of_type(ODOMETRY).map(|t| t.name.clone()),
        };
        let odom = match &odom_topic {
            None => None,
            Some(t) => {
                let mut poses = Vec::new();
                for (i, (log_ns, data)) in bag.topic(path, t, ODOMETRY)?.messages.iter().enumerate() {
                    let o = decode_odometry(data, i as u32).map_err(|e| Error::Invalid(format!("{}: {t} message {i}: {e}", path.display())))?;
                    poses.push(odom_from_ros(&o, i as u64, *log_ns));
                }
                poses.sort_by(|a, b| a.time.total_cmp(&b.time));
                Some(poses)
            }
        };
        if let Some(stop) = &bag.stopped {
            tracing::warn!("rosbag2 {} is damaged, replay ends early: {stop}", path.display());
        }
        Ok(Rosbag2Source { path: path.to_path_buf(), topic: topic.to_string(), scans, odom, odom_topic, rate_hz, row: 0 })
    }

    /// The odometry topic in use, if any.
    pub fn odom_topic(&self) -> Option<&str> {
        self.odom_topic.as_deref()
    }
}

impl ScanSource for Rosbag2Source {
    fn describe(&self) -> String {
        let odom = self.odom_topic.as_deref().map(|t| format!(", odometry from {t}")).unwrap_or_default();
        format!("rosbag2 {} topic {} ({} scans){odom}", self.path.display(), self.topic, self.scans.len())
    }

    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>> {
        let Some((log_ns, data)) = self.scans.get(self.row) else { return Ok(None) };
        let row = self.row;
        self.row += 1;
        let scan = match drow_io::rosbag2::decode_laser_scan(data, row as u32) {
            Ok(s) => s,
            Err(e) => return Ok(Some(Err(Skipped { reason: format!("rosbag2 {}: {} message {row}: {e}", self.path.display(), self.topic) }))),
        };
        Ok(Some(Ok(scan_from_ros(&scan, row as u64, *log_ns, self.rate_hz, self.odom.as_deref()))))
    }

    fn rewind(&mut self) -> Result<()> {
        self.row = 0;
        Ok(())
    }
}

/// Replays the scans of a drow MCAP recording (`drow record`, the viewer's `--record`:
/// [`drow_io::recording`]) as they were published: ranges, geometry, seq, stamp and odometry.
pub struct McapSource {
    path: PathBuf,
    prefix: String,
    scans: Vec<drow_io::recording::RecordedScan>,
    row: usize,
}

impl McapSource {
    /// Reads the recording; `topic` (`/drow/PREFIX/scan`, or the prefix) picks one of several
    /// recorded scanners. A damaged or cut file keeps the scans before the damage (and says so).
    pub fn open(path: &Path, topic: Option<&str>) -> Result<Self> {
        let prefix = topic.map(|t| drow_io::recording::prefix_of(t, "scan").unwrap_or(t));
        let recorded = drow_io::recording::read_scans(path, prefix)?;
        if let Some(stop) = &recorded.stopped {
            tracing::warn!("recording {} is damaged, replay ends early: {stop}", path.display());
        }
        Ok(McapSource { path: path.to_path_buf(), prefix: recorded.prefix, scans: recorded.scans, row: 0 })
    }
}

impl ScanSource for McapSource {
    fn describe(&self) -> String {
        format!("recording {} scanner {} ({} scans)", self.path.display(), self.prefix, self.scans.len())
    }

    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>> {
        let Some(scan) = self.scans.get(self.row) else { return Ok(None) };
        self.row += 1;
        let info = &scan.info;
        Ok(Some(Ok(SourceScan {
            seq: info.frame.seq,
            time_s: info.frame.stamp_ns as f64 * 1e-9,
            stamp_ns: Some(info.frame.stamp_ns),
            ranges: scan.ranges.clone(),
            geometry: (&info.sensor).into(),
            odom: info.odom.map(|o| pose(o.x, o.y, o.phi)),
        })))
    }

    fn rewind(&mut self) -> Result<()> {
        self.row = 0;
        Ok(())
    }
}

/// The live scan simulator ([`drow_sim::Simulator`]) as an endless source; its scan times
/// advance by one sensor period per scan, so the recorded pacing runs it at the sensor's rate.
pub struct SimSource {
    world: drow_sim::WorldConfig,
    profile: SensorProfile,
    seed: u64,
    sim: drow_sim::Simulator,
    geometry: SensorGeometry,
}

impl SimSource {
    /// A simulation of `world` scanned by `profile`, seeded.
    pub fn new(world: drow_sim::WorldConfig, profile: SensorProfile, seed: u64) -> Self {
        let sim = drow_sim::Simulator::new(&world, profile.clone(), seed);
        let geometry = SensorGeometry::from_profile(&profile);
        SimSource { world, profile, seed, sim, geometry }
    }
}

impl ScanSource for SimSource {
    fn describe(&self) -> String {
        format!("simulator (world {}, sensor {}, seed {})", self.world.name, self.profile.name, self.seed)
    }

    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>> {
        let f = self.sim.step();
        Ok(Some(Ok(SourceScan {
            seq: f.seq,
            time_s: f.time,
            stamp_ns: None,
            ranges: f.ranges,
            geometry: self.geometry,
            odom: Some(f.odom.pose),
        })))
    }

    fn rewind(&mut self) -> Result<()> {
        self.sim = drow_sim::Simulator::new(&self.world, self.profile.clone(), self.seed);
        Ok(())
    }
}

/// Which source to replay and how — the `[source]` table of a launch config and, flag for field,
/// the source options of `scan-ingest` (`--kind bag --path x.bag --topic /scan --loop`): clap
/// derives the flags from this struct and [`SourceConfig::to_args`] writes them from its serde
/// fields, so the two cannot drift apart.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// `sequence` (a DROW-format recording), `bag` (ROS1 bag or rosbag2), `sim` (live simulator),
    /// `hokuyo` (a live Hokuyo scanner, SCIP 2.0), `mcap` (a `drow record` recording) or `ros2` (a
    /// live ROS 2 topic).
    #[arg(long, value_enum, default_value = "sequence")]
    pub kind: SourceKind,
    /// Sequence prefix (or its `.csv`) or bag file; relative to the working directory.
    /// Not used by `sim`.
    #[serde(default)]
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// Sim: world preset (care-home-aisle, office, open-hall) or world TOML (default care-home-aisle).
    #[serde(default)]
    #[arg(long)]
    pub world: Option<String>,
    /// Sim: sensor profile name or TOML file (default: the sensor).
    #[serde(default)]
    #[arg(long)]
    pub profile: Option<String>,
    /// Sim: seed (default 0).
    #[serde(default)]
    #[arg(long)]
    pub seed: Option<u64>,
    /// Bag and ros2: the `sensor_msgs/LaserScan` topic (ros2 default `/scan`). Mcap: the
    /// scanner's `/drow/PREFIX/scan` (default: the recording's only one).
    #[serde(default)]
    #[arg(long)]
    pub topic: Option<String>,
    /// Bag: the `nav_msgs/Odometry` topic (default: the bag's first, if any). Ros2: the
    /// `nav_msgs/Odometry` topic (default: none, no odometry).
    #[serde(default)]
    #[arg(long)]
    pub odom_topic: Option<String>,
    /// Ros2: odometry from `/tf` instead of a topic, as `PARENT,CHILD` (e.g. `odom,base_link`:
    /// the pose of CHILD in PARENT, published as one transform).
    #[serde(default)]
    #[arg(long, value_name = "PARENT,CHILD")]
    pub odom_frames: Option<String>,
    /// Replay speed factor over the recorded pace (default 1).
    #[serde(default)]
    #[arg(long)]
    pub speed: Option<f64>,
    /// Replay as fast as the pipeline takes it.
    #[serde(default)]
    #[arg(long)]
    pub fast: bool,
    /// Start over at the end.
    #[serde(default, rename = "loop")]
    #[arg(long = "loop")]
    pub looping: bool,
    /// Hokuyo over Ethernet: `HOST:PORT` (the sensors' default is 192.168.0.10:10940).
    #[serde(default)]
    #[arg(long, value_name = "HOST:PORT")]
    pub address: Option<String>,
    /// Hokuyo over USB or RS-232: the serial device, e.g. /dev/ttyACM0.
    #[serde(default)]
    #[arg(long, value_name = "DEVICE")]
    pub serial: Option<PathBuf>,
    /// Hokuyo serial: baud rate (default 115200; USB models ignore it).
    #[serde(default)]
    #[arg(long)]
    pub baud: Option<u32>,
}

/// Kinds of [`SourceConfig`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// A DROW-format sequence.
    #[default]
    Sequence,
    /// A ROS1 bag, or a ROS 2 bag (rosbag2 directory, `.mcap` or `.db3`).
    Bag,
    /// The live scan simulator.
    Sim,
    /// A live Hokuyo scanner (SCIP 2.0 over TCP or a serial port).
    Hokuyo,
    /// A drow MCAP recording (`drow record`).
    Mcap,
    /// A live ROS 2 `sensor_msgs/LaserScan` topic over DDS (no ROS installation needed).
    Ros2,
}

impl SourceConfig {
    /// A recording of `kind` at `path`, replayed as fast as it is read.
    pub fn replay(kind: SourceKind, path: &Path) -> Self {
        SourceConfig { kind, path: Some(path.to_path_buf()), fast: true, ..Default::default() }
    }

    /// Checks the combination of fields; `what` names the place (file) in errors.
    pub fn validate(&self, what: &Path) -> Result<()> {
        if self.kind == SourceKind::Bag && self.topic.is_none() {
            return Err(Error::config(what, "source: kind = \"bag\" needs topic = \"...\" (the LaserScan topic)"));
        }
        if self.kind == SourceKind::Sequence && (self.topic.is_some() || self.odom_topic.is_some()) {
            return Err(Error::config(what, "source: topic/odom_topic apply to kind = \"bag\" only"));
        }
        if self.kind == SourceKind::Mcap && self.odom_topic.is_some() {
            return Err(Error::config(what, "source: a drow recording has its odometry in its scan_info records: no odom_topic"));
        }
        let sim_only = self.world.is_some() || self.profile.is_some() || self.seed.is_some();
        if self.kind != SourceKind::Sim && sim_only {
            return Err(Error::config(what, "source: world/profile/seed apply to kind = \"sim\" only"));
        }
        if self.kind == SourceKind::Sim && (self.topic.is_some() || self.odom_topic.is_some() || self.looping) {
            return Err(Error::config(what, "source: kind = \"sim\" is endless and takes no topic, odom_topic or loop"));
        }
        let hokuyo_fields = self.address.is_some() || self.serial.is_some() || self.baud.is_some();
        if self.kind != SourceKind::Hokuyo && hokuyo_fields {
            return Err(Error::config(what, "source: address/serial/baud apply to kind = \"hokuyo\" only"));
        }
        if self.kind == SourceKind::Hokuyo {
            if self.address.is_some() == self.serial.is_some() {
                return Err(Error::config(what, "source: kind = \"hokuyo\" needs either address = \"HOST:PORT\" or serial = \"/dev/...\""));
            }
            if let Some(a) = &self.address {
                let port_ok = a.rsplit_once(':').is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
                if !port_ok {
                    return Err(Error::config(what, format!("source: hokuyo address {a:?} is not HOST:PORT (e.g. 192.168.0.10:10940)")));
                }
            }
            if self.address.is_some() && self.baud.is_some() {
                return Err(Error::config(what, "source: baud applies to a serial hokuyo only"));
            }
            let file_fields = self.path.is_some() || self.topic.is_some() || self.odom_topic.is_some();
            if file_fields || self.looping || self.speed.is_some() || self.fast {
                return Err(Error::config(what, "source: a live hokuyo takes no path, topic, odom_topic, loop, speed or fast"));
            }
            return Ok(());
        }
        if self.kind == SourceKind::Ros2 {
            if self.path.is_some() || self.looping || self.speed.is_some() || self.fast {
                return Err(Error::config(what, "source: a live ros2 topic takes no path, loop, speed or fast"));
            }
            crate::ros2::Ros2Odometry::from_fields(self.odom_topic.as_deref(), self.odom_frames.as_deref()).map_err(|e| Error::config(what, e.to_string()))?;
            return Ok(());
        }
        if self.odom_frames.is_some() {
            return Err(Error::config(what, "source: odom_frames (odometry from /tf) applies to kind = \"ros2\" only"));
        }
        if self.kind != SourceKind::Sim && self.path.as_deref().is_none_or(|p| p.as_os_str().is_empty()) {
            return Err(Error::config(what, "source: path = \"...\" is missing"));
        }
        if let Some(s) = self.speed {
            if !(s.is_finite() && s > 0.0) {
                return Err(Error::config(what, format!("source: speed = {s} (need > 0)")));
            }
        }
        Ok(())
    }

    /// The pacing it asks for.
    pub fn pacing(&self) -> Pacing {
        // A live scanner paces itself: each scan goes out as it arrives.
        if self.fast || matches!(self.kind, SourceKind::Hokuyo | SourceKind::Ros2) {
            Pacing::Fast
        } else {
            Pacing::Recorded { speed: self.speed.unwrap_or(1.0) }
        }
    }

    /// The `scan-ingest` arguments that select this source: each set field as its flag.
    pub fn to_args(&self) -> Vec<String> {
        let serde_json::Value::Object(fields) = serde_json::to_value(self).expect("a struct of plain fields") else {
            unreachable!("a struct serialises to an object")
        };
        let mut args = Vec::new();
        for (name, value) in fields {
            let flag = format!("--{}", name.replace('_', "-"));
            match value {
                serde_json::Value::Null | serde_json::Value::Bool(false) => {}
                serde_json::Value::Bool(true) => args.push(flag),
                serde_json::Value::String(s) => args.extend([flag, s]),
                other => args.extend([flag, other.to_string()]),
            }
        }
        args
    }

    /// Opens the source; `sensor` is the geometry of a sequence without `.sensor.json`, the
    /// rate assumed for bag scans without `scan_time`, and the simulated scanner unless
    /// `profile` names another.
    pub fn open(&self, sensor: &SensorProfile) -> Result<Box<dyn ScanSource>> {
        let path = || self.path.as_deref().ok_or_else(|| Error::Invalid("source: no path".into()));
        Ok(match self.kind {
            SourceKind::Sequence => Box::new(SequenceSource::open(path()?, Some(sensor))?),
            SourceKind::Bag if drow_io::rosbag2::is_rosbag2(path()?) => Box::new(Rosbag2Source::open(
                path()?,
                self.topic.as_deref().unwrap_or_default(),
                self.odom_topic.as_deref(),
                sensor.rate_hz,
            )?),
            SourceKind::Bag => Box::new(BagSource::open(
                path()?,
                self.topic.as_deref().unwrap_or_default(),
                self.odom_topic.as_deref(),
                sensor.rate_hz,
            )?),
            SourceKind::Mcap => Box::new(McapSource::open(path()?, self.topic.as_deref())?),
            SourceKind::Ros2 => {
                let odometry = crate::ros2::Ros2Odometry::from_fields(self.odom_topic.as_deref(), self.odom_frames.as_deref())?;
                Box::new(crate::ros2::Ros2Source::open(self.topic.as_deref().unwrap_or("/scan"), &odometry, sensor.rate_hz)?)
            }
            SourceKind::Sim => {
                let world = drow_sim::WorldConfig::load(self.world.as_deref().unwrap_or("care-home-aisle"))?;
                let profile = match &self.profile {
                    Some(p) => SensorProfile::load(p)?,
                    None => sensor.clone(),
                };
                Box::new(SimSource::new(world, profile, self.seed.unwrap_or(0)))
            }
            SourceKind::Hokuyo => {
                let link = match (&self.address, &self.serial) {
                    (Some(a), _) => crate::hokuyo::Link::Tcp(a.clone()),
                    (None, Some(p)) => crate::hokuyo::Link::Serial { path: p.clone(), baud: self.baud.unwrap_or(115_200) },
                    (None, None) => return Err(Error::Invalid("source: hokuyo without address or serial".into())),
                };
                Box::new(crate::hokuyo::HokuyoSource::open(link)?)
            }
        })
    }
}

/// True for what `drow detect` reads as a recording rather than a DROW sequence: a ROS1 bag, a
/// rosbag2 (directory, `.mcap`, `.db3`) or a `drow record` MCAP file.
pub fn is_recording(path: &Path) -> bool {
    matches!(path.extension().and_then(|e| e.to_str()), Some("bag" | "mcap" | "db3")) || (path.is_dir() && drow_io::rosbag2::is_rosbag2(path))
}

/// What the offline tools (`drow detect`, `drow adapt`) read from `paths`: the DROW sequences
/// (and directories of them) among them, with `sensor` where they have no `.sensor.json`, then
/// each recording ([`is_recording`]) through [`sequence_of_recording`], whose size and odometry
/// `tool` reports on stderr.
pub fn load_inputs(tool: &str, paths: &[PathBuf], sensor: Option<&SensorProfile>, topic: Option<&str>, odom_topic: Option<&str>) -> Result<Vec<Sequence>> {
    let (recordings, datasets): (Vec<PathBuf>, Vec<PathBuf>) = paths.iter().cloned().partition(|p| is_recording(p));
    let mut sequences = if datasets.is_empty() { Vec::new() } else { drow_core::dataset::load_sequences(&datasets, sensor)? };
    let assumed = sensor.cloned().unwrap_or_else(SensorProfile::drow_s300);
    for path in &recordings {
        let seq = sequence_of_recording(path, topic, odom_topic, &assumed)?;
        eprintln!("{tool}: {}: {} scans of {} beams{}", path.display(), seq.scans.len(), seq.sensor.n_beams, if seq.odom.is_some() { ", with odometry" } else { "" });
        sequences.push(seq);
    }
    Ok(sequences)
}

/// A whole recording read into a sequence without labels, for the offline tools: a bag's
/// `topic` (ROS1 or rosbag2, odometry from `odom_topic` or the bag's first), or, with no topic,
/// a `drow record` MCAP file. Scans a source skips are left out (with a warning); the sequence
/// has odometry when every scan had it.
pub fn sequence_of_recording(path: &Path, topic: Option<&str>, odom_topic: Option<&str>, sensor: &SensorProfile) -> Result<Sequence> {
    let is_mcap = path.extension().is_some_and(|e| e == "mcap");
    let kind = if topic.is_none() && is_mcap { SourceKind::Mcap } else { SourceKind::Bag };
    if kind == SourceKind::Bag && topic.is_none() {
        return Err(Error::Invalid(format!("{}: a bag needs --topic (its sensor_msgs/LaserScan topic)", path.display())));
    }
    let config = SourceConfig { topic: topic.map(str::to_owned), odom_topic: odom_topic.map(str::to_owned), ..SourceConfig::replay(kind, path) };
    config.validate(path)?;
    let mut source = config.open(sensor)?;
    let (mut scans, mut odom, mut geometry) = (Vec::new(), Vec::new(), None);
    while let Some(next) = source.next_scan()? {
        let scan = match next {
            Ok(s) => s,
            Err(skipped) => {
                tracing::warn!("{}: skipped: {}", path.display(), skipped.reason);
                continue;
            }
        };
        if let Some(pose) = scan.odom {
            odom.push(Odom { seq: scan.seq, time: scan.time_s, pose });
        }
        geometry.get_or_insert(scan.geometry);
        scans.push(drow_core::dataset::Scan { seq: scan.seq, time: scan.time_s, ranges: scan.ranges });
    }
    let geometry = geometry.ok_or_else(|| Error::Invalid(format!("{}: no scan in {}", path.display(), source.describe())))?;
    let name = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let odom = (odom.len() == scans.len()).then_some(odom);
    Ok(Sequence { sensor: geometry.to_profile(&name), name, prefix: path.to_path_buf(), scans, labels: Default::default(), odom })
}

/// How fast a recording is replayed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pacing {
    /// At the pace of the scan times, `speed` times faster.
    Recorded {
        /// Speed factor (> 0).
        speed: f64,
    },
    /// As fast as the pipeline takes it (with lossless mode: exactly as fast as the slowest stage).
    Fast,
}

/// Options of [`run`].
#[derive(Clone, Debug)]
pub struct IngestOptions {
    /// Replay pace.
    pub pacing: Pacing,
    /// Start over at the end of the source.
    pub looping: bool,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
    /// Frame id put into every header.
    pub frame_id: FrameId,
    /// Identifies this run's stream (a restart must use another).
    pub stream_id: u64,
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions {
            pacing: Pacing::Recorded { speed: 1.0 },
            looping: false,
            max_frames: None,
            frame_id: FrameId::default(),
            stream_id: new_stream_id(),
        }
    }
}

/// A stream id unlikely to repeat: wall-clock ns mixed with the process id.
pub fn new_stream_id() -> u64 {
    let ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
    ns ^ ((std::process::id() as u64) << 40)
}

/// What a replay did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IngestSummary {
    /// Frames published.
    pub sent: u64,
    /// Scans not published (beam count changed, undecodable message).
    pub skipped: u64,
    /// Scans a live sensor produced that never arrived whole (corrupt, or during an outage).
    pub lost: u64,
    /// Times the source was started over.
    pub loops: u64,
    /// True if the source ended (an end-of-stream marker was sent); false on a signal or limit.
    pub completed: bool,
    /// Wall time of the replay.
    pub elapsed: Duration,
    /// Lossless mode: times a stalled subscriber was skipped.
    pub stalls: u64,
    /// Exactly-once: times the unpublished frames were sent again.
    pub resends: u64,
    /// Exactly-once: frames never published despite every re-send.
    pub given_up: u64,
}

impl std::fmt::Display for IngestSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let secs = self.elapsed.as_secs_f64();
        write!(
            f,
            "sent {} frames in {secs:.2} s ({:.1} Hz), dropped {} (skipped scans), lost {} (sensor), loops {}, stalled subscribers {}",
            self.sent,
            if secs > 0.0 { self.sent as f64 / secs } else { 0.0 },
            self.skipped,
            self.lost,
            self.loops,
            self.stalls,
        )?;
        if self.resends > 0 || self.given_up > 0 {
            write!(f, ", re-sends {}, given up {}", self.resends, self.given_up)?;
        }
        if self.completed {
            write!(f, ", source finished")?;
        }
        Ok(())
    }
}

/// Replays `source` into `output` until it ends (then sends end-of-stream), a limit is reached
/// or a termination signal arrives.
///
/// With `resender` (lossless mode, `--exactly-once`) each frame is kept until the voting
/// publisher published it, and sent again when a restarted stage lost it ([`crate::resend`]);
/// the end-of-stream marker follows once every frame is published.
pub fn run(
    source: &mut dyn ScanSource,
    output: &mut Output<Scans>,
    options: &IngestOptions,
    mut resender: Option<&mut crate::resend::Resender>,
) -> Result<IngestSummary> {
    // Lossless: the subscribers' wait is over before the first scan is read and stamped.
    match output.prepare() {
        Ok(()) => {}
        Err(Error::Shutdown) => return Ok(IngestSummary::default()),
        Err(e) => return Err(e),
    }
    let start = Instant::now();
    let mut summary = IngestSummary::default();
    let mut geometry: Option<SensorGeometry> = None;
    // Recording time that maps to `start`; advanced by one recording length per loop.
    let mut time_origin: Option<f64> = None;
    let (mut loop_offset, mut first_time, mut last_time) = (0.0f64, None::<f64>, 0.0f64);
    let mut last_header: Option<FrameHeader> = None;
    // Frame numbers leave out the scans the source lost, so downstream counts them as drops.
    let mut next_frame = 0u64;
    loop {
        if shutdown_requested() || options.max_frames.is_some_and(|m| summary.sent >= m) {
            break;
        }
        let next = match source.next_scan() {
            Err(Error::Shutdown) => break,
            other => other?,
        };
        let scan = match next {
            Some(Ok(s)) => s,
            Some(Err(skipped)) => {
                summary.skipped += 1;
                tracing::error!("skipped a scan: {}", skipped.reason);
                continue;
            }
            None if options.looping && summary.sent > 0 => {
                source.rewind()?;
                summary.loops += 1;
                let period = geometry.map_or(0.1, |g| 1.0 / g.rate_hz.max(1e-3));
                loop_offset += last_time - first_time.unwrap_or(last_time) + period;
                continue;
            }
            None => {
                summary.completed = true;
                break;
            }
        };
        let g = *geometry.get_or_insert(scan.geometry);
        if scan.ranges.len() != g.n_beams as usize {
            summary.skipped += 1;
            tracing::error!(
                "{}: scan seq {} has {} beams but the stream has {}; skipped",
                source.describe(),
                scan.seq,
                scan.ranges.len(),
                g.n_beams
            );
            continue;
        }
        first_time.get_or_insert(scan.time_s);
        last_time = scan.time_s;
        if let Pacing::Recorded { speed } = options.pacing {
            let t = scan.time_s + loop_offset;
            let origin = *time_origin.get_or_insert(t);
            let due = Duration::from_secs_f64(((t - origin) / speed).max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                if !sleep_unless_shutdown(wait) {
                    break;
                }
            }
        }
        next_frame = next_frame.saturating_add(source.lost().saturating_sub(summary.lost));
        summary.lost = source.lost();
        let mut header = FrameHeader::new(
            options.stream_id,
            next_frame,
            scan.seq,
            scan.stamp_ns.unwrap_or((scan.time_s.max(0.0) * 1e9) as u64),
            g,
        );
        header.frame_id = options.frame_id;
        header.shape = TensorShape::scan(scan.ranges.len());
        if let Some(pose) = scan.odom {
            header.odom = Odometry::from_pose(&pose);
        }
        header.stages[0].received_ns = drow_ipc::contract::monotonic_ns();
        header.stages[0].dropped = summary.skipped.saturating_add(summary.lost);
        let published = match resender.as_deref_mut() {
            Some(r) => r.make_room(output).and_then(|_| output.publish_slice(&header, &scan.ranges)),
            None => output.publish_slice(&header, &scan.ranges),
        };
        match published {
            Ok(_) => {}
            Err(Error::Shutdown) => break,
            Err(e) => return Err(e),
        }
        if let Some(r) = resender.as_deref_mut() {
            r.sent(&header, &scan.ranges);
        }
        summary.sent += 1;
        next_frame += 1;
        last_header = Some(header);
    }
    if let Some(r) = resender.as_deref_mut().filter(|_| summary.completed) {
        match r.finish(output) {
            Ok(()) => {}
            Err(Error::Shutdown) => summary.completed = false,
            Err(e) => return Err(e),
        }
        summary.resends = r.window().resends;
        summary.given_up = r.window().given_up;
    }
    if summary.completed {
        let mut eos = last_header.unwrap_or_else(|| FrameHeader::new(options.stream_id, 0, 0, 0, geometry.unwrap_or_default()));
        eos.frame = next_frame;
        eos.stages[0].dropped = summary.skipped.saturating_add(summary.lost);
        match output.end_of_stream(&eos).and_then(|_| resender.map_or(Ok(()), |r| r.await_end())) {
            Ok(_) | Err(Error::Shutdown) => {}
            Err(e) => return Err(e),
        }
    }
    summary.elapsed = start.elapsed();
    summary.stalls = output.stalls();
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use drow_io::rosbag::BagWriter;
    use super::*;


    #[test]
    fn bag_source_reads_scans_with_interpolated_odometry() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("o.bag");
        let mut w = BagWriter::new();
        let s = w.connection::<LaserScan>("/scan");
        let o = w.connection::<RosOdometry>("/odom");
        for i in 0..3u32 {
            let mut odom = RosOdometry::default();
            odom.header.stamp_ns = 1_000_000_000 + i as u64 * 200_000_000;
            odom.pose.position = [i as f64 * 2.0, 0.0, 0.0];
            w.message(o, odom.header.stamp_ns, odom.encode());
        }
        for i in 0..3u32 {
            w.message(s, 1_000_000_000 + i as u64 * 100_000_000, LaserScan::ramp(i, 5).encode());
        }
        w.write(&p).unwrap();
        let mut src = BagSource::open(&p, "/scan", None, 10.0).unwrap();
        assert_eq!(src.odom_topic(), Some("/odom"), "the bag's odometry topic is found");
        let mut got = Vec::new();
        while let Some(s) = src.next_scan().unwrap() {
            got.push(s.unwrap());
        }
        assert_eq!(got.len(), 3);
        assert_eq!(got[1].seq, 1);
        let x = got[1].odom.unwrap().translation.x;
        assert!((x - 1.0).abs() < 1e-9, "pose interpolated at the scan time: {x}");
        src.rewind().unwrap();
        assert_eq!(src.next_scan().unwrap().unwrap().unwrap().seq, 0);
        let e = BagSource::open(&p, "/scan", Some("/wheel_odom"), 10.0).err().unwrap().to_string();
        assert!(e.contains("/wheel_odom") && e.contains("/odom (nav_msgs/Odometry)"), "{e}");
        let e = BagSource::open(&p, "/odom", None, 10.0).err().unwrap().to_string();
        assert!(e.contains("expected sensor_msgs/LaserScan"), "{e}");
    }

    /// `args` parsed as `scan-ingest` parses its source options.
    fn parsed(args: &[String]) -> SourceConfig {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            source: SourceConfig,
        }
        <Cli as clap::Parser>::parse_from(std::iter::once("scan-ingest".to_string()).chain(args.iter().cloned())).source
    }

    #[test]
    fn source_config_validates_and_renders_arguments() {
        let c: SourceConfig = toml::from_str("kind = \"bag\"\npath = \"x.bag\"\ntopic = \"/scan\"\nloop = true\nspeed = 2.0").unwrap();
        c.validate(Path::new("l.toml")).unwrap();
        assert_eq!(c.to_args(), ["--kind", "bag", "--loop", "--path", "x.bag", "--speed", "2.0", "--topic", "/scan"]);
        assert_eq!(parsed(&c.to_args()), c, "the flags parse back into the same source");
        assert_eq!(c.pacing(), Pacing::Recorded { speed: 2.0 });
        let c: SourceConfig = toml::from_str("kind = \"bag\"\npath = \"x.bag\"").unwrap();
        assert!(c.validate(Path::new("l.toml")).unwrap_err().to_string().contains("needs topic"));
        let e = toml::from_str::<SourceConfig>("kind = \"sequence\"\npath = \"x\"\nbogus = 1").unwrap_err().to_string();
        assert!(e.contains("bogus"), "{e}");
        let c: SourceConfig = toml::from_str("kind = \"sim\"\nworld = \"office\"\nseed = 3").unwrap();
        c.validate(Path::new("l.toml")).unwrap();
        assert_eq!(c.to_args(), ["--kind", "sim", "--seed", "3", "--world", "office"]);
        assert_eq!(parsed(&c.to_args()), c);
        let c: SourceConfig = toml::from_str("kind = \"sim\"\nloop = true").unwrap();
        assert!(c.validate(Path::new("l.toml")).unwrap_err().to_string().contains("endless"));
        let c: SourceConfig = toml::from_str("kind = \"sequence\"\nseed = 1\npath = \"x\"").unwrap();
        assert!(c.validate(Path::new("l.toml")).unwrap_err().to_string().contains("sim"));
        let c: SourceConfig = toml::from_str("kind = \"hokuyo\"\nserial = \"/dev/ttyACM0\"\nbaud = 19200").unwrap();
        c.validate(Path::new("l.toml")).unwrap();
        assert_eq!(c.to_args(), ["--baud", "19200", "--kind", "hokuyo", "--serial", "/dev/ttyACM0"]);
        assert_eq!(parsed(&c.to_args()), c);
        assert_eq!(c.pacing(), Pacing::Fast, "a live scanner paces itself");
        let c: SourceConfig = toml::from_str("kind = \"ros2\"\ntopic = \"/front/scan\"\nodom_frames = \"/odom, base_link\"").unwrap();
        c.validate(Path::new("l.toml")).unwrap();
        assert_eq!(parsed(&c.to_args()), c);
        let odometry = crate::ros2::Ros2Odometry::from_fields(None, c.odom_frames.as_deref()).unwrap();
        assert_eq!(odometry, crate::ros2::Ros2Odometry::Tf { parent: "odom".into(), child: "base_link".into() }, "tf2 ids carry no slash");
        assert_eq!(SourceConfig::replay(SourceKind::Mcap, Path::new("r.mcap")).to_args(), ["--fast", "--kind", "mcap", "--path", "r.mcap"]);
        for (bad, why) in [
            ("kind = \"hokuyo\"", "either address"),
            ("kind = \"hokuyo\"\naddress = \"10.0.0.1:10940\"\nserial = \"/dev/x\"", "either address"),
            ("kind = \"hokuyo\"\naddress = \"10.0.0.1\"", "not HOST:PORT"),
            ("kind = \"hokuyo\"\naddress = \"10.0.0.1:10940\"\nbaud = 9600", "serial hokuyo only"),
            ("kind = \"hokuyo\"\naddress = \"10.0.0.1:10940\"\nloop = true", "no path"),
            ("kind = \"sim\"\naddress = \"10.0.0.1:10940\"", "hokuyo\" only"),
            ("kind = \"ros2\"\nodom_topic = \"/odom\"\nodom_frames = \"odom,base_link\"", "exclude each other"),
            ("kind = \"ros2\"\nodom_frames = \"odom\"", "PARENT,CHILD"),
            ("kind = \"ros2\"\nodom_frames = \"odom,odom\"", "PARENT,CHILD"),
            ("kind = \"ros2\"\nodom_frames = \"a,b,c\"", "PARENT,CHILD"),
            ("kind = \"bag\"\npath = \"x.bag\"\ntopic = \"/scan\"\nodom_frames = \"odom,base_link\"", "ros2\" only"),
        ] {
            let c: SourceConfig = toml::from_str(bad).unwrap();
            let e = c.validate(Path::new("l.toml")).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn sim_source_is_endless_with_odometry_and_sensor_time() {
        let c: SourceConfig = toml::from_str("kind = \"sim\"\nprofile = \"sick-s300\"").unwrap();
        let mut src = c.open(&SensorProfile::load("hokuyo-leigh").unwrap()).unwrap();
        assert!(src.describe().contains("sick-s300"), "{}", src.describe());
        let a = src.next_scan().unwrap().unwrap().unwrap();
        let b = src.next_scan().unwrap().unwrap().unwrap();
        assert_eq!((a.ranges.len(), a.geometry.n_beams), (450, 450));
        assert!(a.odom.is_some());
        assert!((b.time_s - a.time_s - 1.0 / 12.5).abs() < 1e-9, "one sensor period apart");
        src.rewind().unwrap();
        assert_eq!(src.next_scan().unwrap().unwrap().unwrap(), a, "seeded: a rewind repeats the scans");
    }
}
