//! ROS 2 bags (rosbag2): the directory `ros2 bag record` writes (`metadata.yaml` beside one or
//! more `.mcap` or `.db3` files), or one such file. Both storages hold CDR-encoded messages:
//! MCAP through Foxglove's `mcap` crate, sqlite3 through `rusqlite` (SQLite built in), and the
//! CDR of `sensor_msgs/msg/LaserScan` and `nav_msgs/msg/Odometry` through `cdr-encoding` into
//! the same [`LaserScan`] / [`Odometry`] the ROS1 reader gives, so the rest is shared.
//!
//! A bag is read in one pass (files in name order, messages by log time). A damaged MCAP file
//! keeps the messages before the damage: [`Bag2::stopped`] says where it stopped, as the ROS1
//! reader does for a truncated bag; a bag damaged before any message is an error naming the
//! file and the message.

use crate::rosbag::{LaserScan, Odometry, Pose, RosHeader};
use drow_core::error::{Error, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// ROS 2 type names as rosbag2 stores them.
pub const LASER_SCAN: &str = "sensor_msgs/msg/LaserScan";
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";

/// The storage plugin of a rosbag2 file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    Mcap,
    Sqlite3,
}

/// True if `path` looks like a rosbag2 bag (a directory with `.mcap`/`.db3` files, or one).
pub fn is_rosbag2(path: &Path) -> bool {
    storage_of(path).is_some() || (path.is_dir() && files(path).is_ok_and(|f| !f.is_empty()))
}

fn storage_of(path: &Path) -> Option<Storage> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("mcap") => Some(Storage::Mcap),
        Some("db3") => Some(Storage::Sqlite3),
        _ => None,
    }
}

/// The storage files of a bag, in name order (`bag_0.mcap`, `bag_1.mcap`, ...).
fn files(path: &Path) -> Result<Vec<(PathBuf, Storage)>> {
    if let Some(s) = storage_of(path) {
        return Ok(vec![(path.to_path_buf(), s)]);
    }
    let mut out: Vec<(PathBuf, Storage)> = std::fs::read_dir(path)
        .map_err(|e| Error::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| storage_of(&p).map(|s| (p, s)))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// A topic as the bag declares it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicInfo {
    pub name: String,
    pub msg_type: String,
    pub encoding: String,
}

/// The messages of one topic: `(log time ns, CDR bytes)`, in log-time order.
#[derive(Clone, Debug, Default)]
pub struct Bag2Topic {
    pub info: Option<TopicInfo>,
    pub messages: Vec<(u64, Vec<u8>)>,
}

/// What [`read`] took from a bag.
#[derive(Clone, Debug, Default)]
pub struct Bag2 {
    /// Every topic the bag declares, in the order met.
    pub topics: Vec<TopicInfo>,
    /// The messages of the topics of the types asked for, by topic name.
    pub read: std::collections::BTreeMap<String, Bag2Topic>,
    /// Where a damaged file stopped the reading, if it did (the messages before are kept).
    pub stopped: Option<String>,
}

impl Bag2 {
    /// The messages of topic `name` (with or without its leading `/`), which must be of
    /// `msg_type` and CDR-encoded; an error listing the topics present otherwise.
    pub fn topic(&self, path: &Path, name: &str, msg_type: &str) -> Result<&Bag2Topic> {
        let info = self.topics.iter().find(|t| same_topic(&t.name, name));
        let Some(info) = info else {
            let listed = self.topics.iter().map(|t| format!("{} ({})", t.name, t.msg_type)).collect::<Vec<_>>().join(", ");
            return Err(Error::Invalid(format!("{}: no topic {name}; topics: {}", path.display(), if listed.is_empty() { "none" } else { &listed })));
        };
        if info.msg_type != msg_type {
            return Err(Error::Invalid(format!("{}: topic {name} is {}, not {msg_type}", path.display(), info.msg_type)));
        }
        if info.encoding != "cdr" {
            return Err(Error::Invalid(format!("{}: topic {name} is encoded as {:?}, not CDR", path.display(), info.encoding)));
        }
        Ok(self.read.get(&info.name).expect("topics of the asked types are read"))
    }

    /// The first topic of `msg_type`, if any.
    pub fn first_of_type(&self, msg_type: &str) -> Option<&TopicInfo> {
        self.topics.iter().find(|t| t.msg_type == msg_type)
    }
}

fn same_topic(a: &str, b: &str) -> bool {
    a.trim_start_matches('/') == b.trim_start_matches('/')
}

/// Reads the bag at `path`: every topic's declaration, and the messages of the topics whose
/// type is in `types`.
pub fn read(path: &Path, types: &[&str]) -> Result<Bag2> {
    let files = files(path)?;
    if files.is_empty() {
        return Err(Error::Invalid(format!("{}: no .mcap or .db3 file: not a rosbag2 bag", path.display())));
    }
    let mut bag = Bag2::default();
    for (file, storage) in &files {
        match storage {
            Storage::Mcap => read_mcap(file, types, &mut bag)?,
            Storage::Sqlite3 => read_sqlite(file, types, &mut bag)?,
        }
        if bag.stopped.is_some() {
            break;
        }
    }
    for t in bag.read.values_mut() {
        t.messages.sort_by_key(|m| m.0);
    }
    Ok(bag)
}

fn declare(bag: &mut Bag2, info: TopicInfo, types: &[&str]) {
    if !bag.topics.iter().any(|t| t.name == info.name) {
        if types.contains(&info.msg_type.as_str()) {
            bag.read.entry(info.name.clone()).or_default().info = Some(info.clone());
        }
        bag.topics.push(info);
    }
}

fn read_mcap(file: &Path, types: &[&str], bag: &mut Bag2) -> Result<()> {
    let f = std::fs::File::open(file).map_err(|e| Error::io(file, e))?;
    // SAFETY: the map is read-only and lives only inside this function; a bag that another
    // process truncates meanwhile can fault, as any reader of a changing file can.
    let map = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| Error::io(file, e))?;
    read_mcap_bytes(&map, file, types, bag)
}

/// [`read`]'s MCAP reading, on the file's bytes (`file` names it in errors).
pub fn read_mcap_bytes(map: &[u8], file: &Path, types: &[&str], bag: &mut Bag2) -> Result<()> {
    let stream = mcap::MessageStream::new(map).map_err(|e| Error::Invalid(format!("{}: not an MCAP file: {e}", file.display())))?;
    for (record, message) in stream.enumerate() {
        let m = match message {
            Ok(m) => m,
            Err(e) => {
                let why = format!("{}: damaged at message {record}: {e}", file.display());
                if bag.read.values().all(|t| t.messages.is_empty()) {
                    return Err(Error::Invalid(why));
                }
                bag.stopped = Some(why);
                return Ok(());
            }
        };
        let channel = &m.channel;
        let msg_type = channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        declare(bag, TopicInfo { name: channel.topic.clone(), msg_type, encoding: channel.message_encoding.clone() }, types);
        if let Some(t) = bag.read.get_mut(&channel.topic) {
            t.messages.push((m.log_time, m.data.into_owned()));
        }
    }
    Ok(())
}

fn read_sqlite(file: &Path, types: &[&str], bag: &mut Bag2) -> Result<()> {
    let db_err = |e: rusqlite::Error| Error::Invalid(format!("{}: not a readable rosbag2 sqlite3 file: {e}", file.display()));
    let db = rusqlite::Connection::open_with_flags(file, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(db_err)?;
    let mut stmt = db.prepare("SELECT id, name, type, serialization_format FROM topics").map_err(db_err)?;
    let rows = stmt
        .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?, r.get::<_, String>(2)?, r.get::<_, String>(3)?)))
        .map_err(db_err)?;
    let mut ids = Vec::new();
    for row in rows {
        let (id, name, msg_type, encoding) = row.map_err(db_err)?;
        if types.contains(&msg_type.as_str()) {
            ids.push((id, name.clone()));
        }
        declare(bag, TopicInfo { name, msg_type, encoding }, types);
    }
    let mut stmt = db.prepare("SELECT timestamp, data FROM messages WHERE topic_id = ?1 ORDER BY timestamp").map_err(db_err)?;
    for (id, name) in ids {
        let rows = stmt.query_map([id], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?))).map_err(db_err)?;
        let topic = bag.read.entry(name.clone()).or_default();
        for (record, row) in rows.enumerate() {
            let (t, data) = row.map_err(|e| Error::Invalid(format!("{}: message {record} of {name}: {e}", file.display())))?;
            topic.messages.push((t.max(0) as u64, data));
        }
    }
    Ok(())
}

// The ROS 2 message layouts, as CDR lays them out (serde field order is wire order).

#[derive(Deserialize)]
struct Time {
    sec: i32,
    nanosec: u32,
}

#[derive(Deserialize)]
struct Header {
    stamp: Time,
    frame_id: String,
}

impl Header {
    fn to_ros(&self, seq: u32) -> RosHeader {
        let ns = self.stamp.sec.max(0) as u64 * 1_000_000_000 + self.stamp.nanosec as u64;
        RosHeader { seq, stamp_ns: ns, frame_id: self.frame_id.clone() }
    }
}

#[derive(Deserialize)]
struct LaserScan2 {
    header: Header,
    angle_min: f32,
    angle_max: f32,
    angle_increment: f32,
    time_increment: f32,
    scan_time: f32,
    range_min: f32,
    range_max: f32,
    ranges: Vec<f32>,
    intensities: Vec<f32>,
}

#[derive(Deserialize)]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Deserialize)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Deserialize)]
struct Pose2 {
    position: Vector3,
    orientation: Quaternion,
}

/// A 6x6 covariance: serde derives fixed arrays up to 32 elements, so 32 + 4 (CDR lays out a
/// tuple's fields one after the other, like the 36 doubles).
type Covariance = ([f64; 32], [f64; 4]);

#[derive(Deserialize)]
struct Odometry2 {
    header: Header,
    child_frame_id: String,
    pose: Pose2,
    pose_covariance: Covariance,
    linear: Vector3,
    angular: Vector3,
    twist_covariance: Covariance,
}

/// Decodes a CDR message: the 4-byte encapsulation header says the byte order; alignment counts
/// from after it.
fn decode_cdr<T: for<'de> Deserialize<'de>>(data: &[u8], what: &str) -> std::result::Result<T, String> {
    let (header, body) = data.split_first_chunk::<4>().ok_or_else(|| format!("{what}: {} bytes, shorter than the CDR header", data.len()))?;
    let decoded = match header[1] {
        0x01 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0x00 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        other => return Err(format!("{what}: CDR encapsulation 0x{:02x}{other:02x} (need plain CDR)", header[0])),
    };
    decoded.map(|(v, _)| v).map_err(|e| format!("{what}: {e}"))
}

/// A `sensor_msgs/msg/LaserScan` (ROS 2 has no header sequence number: `seq` is the index).
pub fn decode_laser_scan(data: &[u8], seq: u32) -> std::result::Result<LaserScan, String> {
    let m: LaserScan2 = decode_cdr(data, LASER_SCAN)?;
    Ok(LaserScan {
        header: m.header.to_ros(seq),
        angle_min: m.angle_min,
        angle_max: m.angle_max,
        angle_increment: m.angle_increment,
        time_increment: m.time_increment,
        scan_time: m.scan_time,
        range_min: m.range_min,
        range_max: m.range_max,
        ranges: m.ranges,
        intensities: m.intensities,
    })
}

/// A `nav_msgs/msg/Odometry`.
pub fn decode_odometry(data: &[u8], seq: u32) -> std::result::Result<Odometry, String> {
    let m: Odometry2 = decode_cdr(data, ODOMETRY)?;
    let full = |(a, b): &Covariance| {
        let mut c = [0.0; 36];
        c[..32].copy_from_slice(a);
        c[32..].copy_from_slice(b);
        c
    };
    let (p, q) = (&m.pose.position, &m.pose.orientation);
    Ok(Odometry {
        header: m.header.to_ros(seq),
        child_frame_id: m.child_frame_id,
        pose: Pose { position: [p.x, p.y, p.z], orientation: [q.x, q.y, q.z, q.w] },
        pose_covariance: full(&m.pose_covariance),
        linear: [m.linear.x, m.linear.y, m.linear.z],
        angular: [m.angular.x, m.angular.y, m.angular.z],
        twist_covariance: full(&m.twist_covariance),
    })
}
