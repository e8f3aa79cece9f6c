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

use crate::ros2_msgs;
use crate::rosbag::{LaserScan, Odometry};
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
        self.topic_encoded(path, name, msg_type, "cdr")
    }

    /// The messages of topic `name`, which must be of `msg_type` in `encoding` (MCAP's message
    /// encoding: `cdr`, `protobuf`, `json`); an error listing the topics present otherwise.
    pub fn topic_encoded(&self, path: &Path, name: &str, msg_type: &str, encoding: &str) -> Result<&Bag2Topic> {
        let info = self.topics.iter().find(|t| same_topic(&t.name, name));
        let Some(info) = info else {
            let listed = self.topics.iter().map(|t| format!("{} ({})", t.name, t.msg_type)).collect::<Vec<_>>().join(", ");
            return Err(Error::Invalid(format!("{}: no topic {name}; topics: {}", path.display(), if listed.is_empty() { "none" } else { &listed })));
        };
        if info.msg_type != msg_type {
            return Err(Error::Invalid(format!("{}: topic {name} is {}, not {msg_type}", path.display(), info.msg_type)));
        }
        if info.encoding != encoding {
            return Err(Error::Invalid(format!("{}: topic {name} is encoded as {:?}, not {encoding:?}", path.display(), info.encoding)));
        }
        Ok(self.read.get(&info.name).expect("topics of the asked types are read"))
    }

    /// The messages of topic `name`, checked as [`Bag2::topic`] does, taken out of the bag.
    pub fn take_topic(&mut self, path: &Path, name: &str, msg_type: &str) -> Result<Vec<(u64, Vec<u8>)>> {
        let full = self.topic(path, name, msg_type)?.info.as_ref().map_or_else(|| name.to_string(), |i| i.name.clone());
        Ok(self.read.get_mut(&full).map(|t| std::mem::take(&mut t.messages)).unwrap_or_default())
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
    // The mcap crate allocates what a record's length fields say before it reads them; the
    // check stops the reading where a length cannot be true, as damage.
    let valid = check_mcap_lengths(map);
    let map = &map[..valid.end];
    if let Some(why) = &valid.damage {
        if valid.end <= MCAP_MAGIC.len() {
            return Err(Error::Invalid(format!("{}: not an MCAP file: {why}", file.display())));
        }
        bag.stopped = Some(format!("{}: damaged at byte {}: {why}", file.display(), valid.end));
    }
    let stream = mcap::MessageStream::new_with_options(map, enumset::enum_set!(mcap::read::Options::IgnoreEndMagic)).map_err(|e| Error::Invalid(format!("{}: not an MCAP file: {e}", file.display())))?;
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

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// A chunk that claims to inflate more than this (or 1000 times its compressed size) is damage.
const MAX_CHUNK: u64 = 1 << 30;

/// How much of an MCAP file has plausible record lengths.
struct McapCheck {
    /// Bytes from the start that hold whole, plausible records.
    end: usize,
    damage: Option<String>,
}

/// Walks the records of an MCAP file (and of its uncompressed chunks), checking every length
/// field of the records whose strings the reader allocates (schema, channel, chunk) against the
/// bytes the record has. Written here because the crate trusts those lengths. A file cut short
/// keeps its last, cut record when that is a chunk: the reader then yields the messages the cut
/// chunk still holds whole.
fn check_mcap_lengths(data: &[u8]) -> McapCheck {
    if !data.starts_with(MCAP_MAGIC) {
        return McapCheck { end: 0, damage: Some("no MCAP magic".into()) };
    }
    let mut pos = MCAP_MAGIC.len();
    while pos < data.len() {
        if data[pos..] == *MCAP_MAGIC {
            break; // the closing magic
        }
        // The data end record: what comes after (the summary) is not read.
        if data[pos] == 0x0F {
            return McapCheck { end: data.len().min(pos + 9 + 4), damage: None };
        }
        match check_record(&data[pos..], true) {
            Ok((n, false)) => pos += n,
            Ok((n, true)) => return McapCheck { end: pos + n, damage: Some("the file ends inside a chunk".into()) },
            Err(why) => return McapCheck { end: pos, damage: Some(why) },
        }
    }
    McapCheck { end: data.len(), damage: None }
}

/// The length of the record at the start of `data` if its lengths are plausible, and whether it
/// is cut by the end of `data` (allowed for an uncompressed chunk when `cut_ok`: the length is
/// then that of the chunk up to its last whole, plausible record).
fn check_record(data: &[u8], cut_ok: bool) -> std::result::Result<(usize, bool), String> {
    let (&op, rest) = data.split_first().ok_or("empty record")?;
    let len = rest.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))).ok_or("record cut in its length")?;
    let available = rest.len() as u64 - 8;
    let cut = len > available;
    if cut && !(cut_ok && op == 0x06) {
        return Err(format!("record 0x{op:02x} of {len} bytes runs past the end"));
    }
    let mut c = &rest[8..8 + len.min(available) as usize];
    let mut take = |n: u64, what: &str| -> std::result::Result<&[u8], String> {
        if n > c.len() as u64 {
            return Err(format!("record 0x{op:02x}: {what} of {n} bytes in {} left", c.len()));
        }
        let (a, b) = c.split_at(n as usize);
        c = b;
        Ok(a)
    };
    let u32_of = |b: &[u8]| u32::from_le_bytes(b.try_into().expect("4 bytes")) as u64;
    // The data section's records that hold length-prefixed fields: fixed bytes (n > 1), a u32
    // length and that many bytes (0: a string or an array), a map of strings (1: a u32 length,
    // then key and value strings within it), a u64 length and bytes (-8); the chunk below.
    let fields: &[i64] = match op {
        0x01 => &[0, 0],                 // header: profile, library
        0x03 => &[2, 0, 0, 0],           // schema: id, name, encoding, data
        0x04 => &[4, 0, 0, 1],           // channel: ids, topic, message encoding, metadata
        0x07 => &[2, 0],                 // message index: channel, records
        0x09 => &[16, 0, 0, -8, 4],      // attachment: times, name, media type, data (u64 length), crc
        0x0C => &[0, 1],                 // metadata: name, map
        // Summary records, which the reader parses wherever they stand before the data end.
        0x08 => &[32, 0, 8, 0, 16],      // chunk index: times, offsets, index map, length, compression, sizes
        0x0A => &[40, 0, 0],             // attachment index: offsets, times, size, name, media type
        0x0B => &[42, 0],                // statistics: counts and times, channel message counts
        0x0D => &[16, 0],                // metadata index: offset, length, name
        _ => &[],
    };
    for &f in fields {
        match f {
            0 => {
                let n = u32_of(take(4, "length")?);
                take(n, "field")?;
            }
            1 => {
                let n = u32_of(take(4, "map length")?);
                let mut map = take(n, "map")?;
                // Entries are key and value strings: both must lie inside the map.
                let mut strings = 0;
                while !map.is_empty() {
                    let len = map.get(..4).map(u32_of).ok_or(format!("record 0x{op:02x}: a map entry cut in its length"))?;
                    map = map.get(4..).and_then(|m| m.get(len as usize..)).ok_or(format!("record 0x{op:02x}: a map string of {len} bytes runs past its map"))?;
                    strings += 1;
                }
                if strings % 2 == 1 {
                    return Err(format!("record 0x{op:02x}: a map key without its value"));
                }
            }
            -8 => {
                let n = u64::from_le_bytes(take(8, "length")?.try_into().expect("8 bytes"));
                take(n, "field")?;
            }
            n => {
                take(n as u64, "fixed field")?;
            }
        }
    }
    match op {
        // Chunk: times, uncompressed size and CRC, compression, records (u64-prefixed).
        0x06 => {
            take(16, "times")?;
            let size = u64::from_le_bytes(take(8, "uncompressed size")?.try_into().expect("8 bytes"));
            take(4, "crc")?;
            let n = u32_of(take(4, "compression")?);
            let compression = take(n, "compression")?.to_vec();
            let n = u64::from_le_bytes(take(8, "records length")?.try_into().expect("8 bytes"));
            let records = if cut { &c[..c.len().min(usize::try_from(n).unwrap_or(usize::MAX))] } else { take(n, "records")? };
            if size > MAX_CHUNK || size > n.max(1024).saturating_mul(1000) {
                return Err(format!("chunk claims {size} bytes uncompressed from {n}"));
            }
            if cut && !compression.is_empty() {
                return Err("the file ends inside a compressed chunk".into());
            }
            if !compression.is_empty() {
                let inflated = inflate(&compression, records, size).map_err(|e| format!("chunk ({}): {e}", String::from_utf8_lossy(&compression)))?;
                let mut p = 0;
                while p < inflated.len() {
                    p += check_record(&inflated[p..], false)?.0;
                }
            } else {
                let mut p = 0;
                while p < records.len() {
                    let rest = &records[p..];
                    let runs_past = rest.get(1..9).is_none_or(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) > rest.len() as u64 - 9);
                    if cut && runs_past {
                        // The cut end: the reader sees the chunk up to its last whole record.
                        let header = 1 + 8 + (records.as_ptr() as usize - data[9..].as_ptr() as usize);
                        return Ok((header + p, true));
                    }
                    p += check_record(rest, false)?.0;
                }
            }
        }
        _ => {}
    }
    Ok((1 + 8 + len.min(available) as usize, cut))
}

/// A compressed chunk's records, inflated (at most `size` bytes, what the chunk claims), so that
/// their lengths are checked before the reader trusts them.
fn inflate(compression: &[u8], records: &[u8], size: u64) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    let mut out = Vec::new();
    match compression {
        b"zstd" => out = zstd::bulk::decompress(records, size as usize).map_err(|e| e.to_string())?,
        b"lz4" => {
            let decoder = lz4::Decoder::new(records).map_err(|e| e.to_string())?;
            decoder.take(size + 1).read_to_end(&mut out).map_err(|e| e.to_string())?;
        }
        other => return Err(format!("unknown compression {:?}", String::from_utf8_lossy(other))),
    }
    if out.len() as u64 != size {
        return Err(format!("inflates to {} bytes, not the {size} it claims", out.len()));
    }
    Ok(out)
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
    decode_cdr::<ros2_msgs::LaserScan>(data, LASER_SCAN).map(|m| m.to_ros1(seq))
}

/// A `nav_msgs/msg/Odometry`.
pub fn decode_odometry(data: &[u8], seq: u32) -> std::result::Result<Odometry, String> {
    decode_cdr::<ros2_msgs::Odometry>(data, ODOMETRY).map(|m| m.to_ros1(seq))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fuzz find (`fuzz/corpus/rosbag2/crash-oom-mcap-channel-topic-length-08641145`): a channel
    /// record whose topic claims 3.3 GB made the mcap crate allocate that much.
    #[test]
    fn an_mcap_length_that_cannot_be_true_is_damage_not_an_allocation() {
        let data = include_bytes!("../../../fuzz/corpus/rosbag2/crash-oom-mcap-channel-topic-length-08641145");
        let check = check_mcap_lengths(data);
        assert!(check.damage.is_some(), "the damaged record is found");
        let mut bag = Bag2::default();
        let e = read_mcap_bytes(data, Path::new("x.mcap"), &[LASER_SCAN], &mut bag);
        assert!(e.is_err() || bag.stopped.is_some());
    }

    /// Fuzz find (`crash-oom-mcap-header-string-length-d1ce4156`): the header record's profile
    /// string claimed 4.3 GB.
    #[test]
    fn every_data_record_with_a_length_prefixed_field_is_checked() {
        let data = include_bytes!("../../../fuzz/corpus/rosbag2/crash-oom-mcap-header-string-length-d1ce4156");
        assert!(check_mcap_lengths(data).damage.is_some());
        // And `crash-oom-mcap-map-string-length-12463e20`: a string inside a channel's metadata
        // map; `crash-oom-mcap-metadata-index-name-b84c3a13`: a metadata index's name.
        let map = include_bytes!("../../../fuzz/corpus/rosbag2/crash-oom-mcap-map-string-length-12463e20");
        assert!(check_mcap_lengths(map).damage.is_some());
        let index = include_bytes!("../../../fuzz/corpus/rosbag2/crash-oom-mcap-metadata-index-name-b84c3a13");
        assert!(check_mcap_lengths(index).damage.is_some());
        // `crash-oom-mcap-cut-chunk-channel-ffbd4c4a`: the same inside a chunk cut short.
        let zipped = include_bytes!("../../../fuzz/corpus/rosbag2/crash-oom-mcap-cut-chunk-channel-ffbd4c4a");
        assert!(check_mcap_lengths(zipped).damage.is_some());
        let mut f = MCAP_MAGIC.to_vec();
        f.push(0x01); // header: profile "ros2", library of 4 GB
        let body = [&4u32.to_le_bytes()[..], b"ros2", &u32::MAX.to_le_bytes()].concat();
        f.extend((body.len() as u64).to_le_bytes());
        f.extend(&body);
        assert!(check_mcap_lengths(&f).damage.unwrap().contains("record 0x01"));
    }

    /// `ros2 bag record`'s MCAP storage compresses chunks with zstd by default: the check inflates
    /// them (zstd and lz4) and the reader still gets every message.
    #[test]
    fn compressed_chunks_are_checked_and_read() {
        for compression in [mcap::Compression::Zstd, mcap::Compression::Lz4] {
            let mut buf = std::io::Cursor::new(Vec::new());
            let mut w = mcap::WriteOptions::new().compression(Some(compression)).create(&mut buf).unwrap();
            let schema = w.add_schema(LASER_SCAN, "ros2msg", b"float32[] ranges").unwrap();
            let meta = std::collections::BTreeMap::from([("offered_qos_profiles".to_string(), String::new())]);
            let channel = w.add_channel(schema, "/scan", "cdr", &meta).unwrap();
            for i in 0..50u32 {
                let header = mcap::records::MessageHeader { channel_id: channel, sequence: i, log_time: i as u64, publish_time: i as u64 };
                w.write_to_known_channel(&header, &vec![i as u8; 300]).unwrap();
            }
            w.finish().unwrap();
            drop(w);
            let bytes = buf.into_inner();
            assert_eq!(check_mcap_lengths(&bytes).damage, None, "{compression:?}");
            let mut bag = Bag2::default();
            read_mcap_bytes(&bytes, Path::new("z.mcap"), &[LASER_SCAN], &mut bag).unwrap();
            assert_eq!(bag.read["/scan"].messages.len(), 50, "{compression:?}");
            assert_eq!(bag.read["/scan"].messages[7].1, vec![7u8; 300]);
        }
    }

    #[test]
    fn records_are_walked_and_bounded() {
        let mut f = MCAP_MAGIC.to_vec();
        // A channel: id 1, schema 0, topic "/s", encoding "cdr", empty metadata.
        let mut body = vec![1, 0, 0, 0];
        for s in [&b"/s"[..], b"cdr", b""] {
            body.extend((s.len() as u32).to_le_bytes());
            body.extend(s);
        }
        f.push(0x04);
        f.extend((body.len() as u64).to_le_bytes());
        f.extend(&body);
        assert_eq!(check_mcap_lengths(&f).damage, None);
        let good = f.len();
        f.extend([0x04, 200, 0, 0, 0, 0, 0, 0, 0]);
        let c = check_mcap_lengths(&f);
        assert_eq!(c.end, good, "stops at the record that runs past the end");
        assert!(c.damage.unwrap().contains("runs past the end"));
        assert!(check_mcap_lengths(b"not an mcap").damage.is_some());
    }
}
