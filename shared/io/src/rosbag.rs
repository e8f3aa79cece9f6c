//! ROS1 bag (format v2.0) reader and the message types a laser pipeline needs:
//! `sensor_msgs/LaserScan`, `nav_msgs/Odometry`, `geometry_msgs/PoseArray`.
//!
//! Pure Rust, streaming: records are read in file order (chunk by chunk), so memory stays at one
//! chunk and a bag cut off mid-write still yields every message before the cut ([`Bag::stopped`]
//! says where and why). Chunks must be uncompressed (`compression=none`, what `rosbag record`
//! writes by default and what the shipped recordings use); a bz2 or lz4 chunk is a clear error
//! (`rosbag decompress` converts such a bag).
//!
//! Format: after the magic `#ROSBAG V2.0\n` every record is `header_len:u32, header,
//! data_len:u32, data`, the header a list of `len:u32, "name=value"` fields with `op` the record
//! type. Messages (op 2) live inside chunks (op 5) next to the connection records (op 7) that
//! name their topic and type; index records (ops 4, 6) are skipped.
//!
//! [`LaserScan::to_drow`] converts a scan to the DROW convention (beam 0 rightmost = ROS
//! `angle_min` side, NaN/inf/out-of-range -> 29.96).

use drow_core::error::{Error, Result};
use drow_core::sensor::{is_no_return, NO_RETURN};
use drow_ipc::contract::SensorGeometry;
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// First bytes of every ROS1 bag v2.0.
pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

const OP_MESSAGE: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_CHUNK: u8 = 0x05;
const OP_CONNECTION: u8 = 0x07;

/// A topic recorded in the bag: its id and its type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Connection {
    /// Connection id that messages refer to.
    pub id: u32,
    /// Topic name, e.g. `/scan`.
    pub topic: String,
    /// Message type, e.g. `sensor_msgs/LaserScan`.
    pub msg_type: String,
    /// MD5 of the message definition.
    pub md5sum: String,
    /// Full message definition text.
    pub message_definition: String,
}

/// One serialized message as stored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawMessage {
    /// Connection id (see [`Connection`]).
    pub conn: u32,
    /// Record time (when it was recorded), ns since the Unix epoch.
    pub time_ns: u64,
    /// ROS1-serialized message.
    pub data: Vec<u8>,
    /// Byte offset of the record in the file (inside its chunk), for error messages.
    pub offset: u64,
}

/// Where and why reading stopped before the end of a bag.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BagStop {
    /// Byte offset in the file.
    pub offset: u64,
    /// What was wrong there.
    pub reason: String,
}

impl std::fmt::Display for BagStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stopped at byte {}: {}", self.offset, self.reason)
    }
}

/// Why the record stream cannot go on.
enum ReadFailure {
    /// Truncated or corrupt at this offset: keep what was read.
    Damaged(BagStop),
    /// The bag is fine but uses something this reader does not support.
    Unsupported(Error),
}

type ReadResult<T> = std::result::Result<T, ReadFailure>;

fn damaged<T>(offset: u64, reason: impl Into<String>) -> ReadResult<T> {
    Err(ReadFailure::Damaged(BagStop { offset, reason: reason.into() }))
}

/// Fields of a record header.
struct RecordHeader {
    fields: BTreeMap<String, Vec<u8>>,
    offset: u64,
}

impl RecordHeader {
    fn parse(bytes: &[u8], offset: u64) -> ReadResult<Self> {
        let mut fields = BTreeMap::new();
        let mut pos = 0;
        while pos < bytes.len() {
            let Some(len) = bytes.get(pos..pos + 4).map(le_u32) else {
                return damaged(offset, "record header field length cut off");
            };
            pos += 4;
            let Some(field) = bytes.get(pos..pos + len as usize) else {
                return damaged(offset, format!("record header field of {len} bytes runs past the header"));
            };
            pos += len as usize;
            let Some(eq) = field.iter().position(|&b| b == b'=') else {
                return damaged(offset, "record header field without '='");
            };
            fields.insert(String::from_utf8_lossy(&field[..eq]).into_owned(), field[eq + 1..].to_vec());
        }
        Ok(RecordHeader { fields, offset })
    }

    fn bytes(&self, name: &str) -> ReadResult<&[u8]> {
        match self.fields.get(name) {
            Some(v) => Ok(v),
            None => damaged(self.offset, format!("record header lacks field '{name}'")),
        }
    }

    fn op(&self) -> ReadResult<u8> {
        match self.bytes("op")? {
            [op] => Ok(*op),
            v => damaged(self.offset, format!("field 'op' has {} bytes (need 1)", v.len())),
        }
    }

    fn u32(&self, name: &str) -> ReadResult<u32> {
        let v = self.bytes(name)?;
        if v.len() != 4 {
            return damaged(self.offset, format!("field '{name}' has {} bytes (need 4)", v.len()));
        }
        Ok(le_u32(v))
    }

    fn u64(&self, name: &str) -> ReadResult<u64> {
        let v = self.bytes(name)?;
        if v.len() != 8 {
            return damaged(self.offset, format!("field '{name}' has {} bytes (need 8)", v.len()));
        }
        Ok(u64::from_le_bytes(v.try_into().expect("8 bytes")))
    }

    fn time_ns(&self, name: &str) -> ReadResult<u64> {
        let v = self.u64(name)?;
        Ok((v & 0xffff_ffff) * 1_000_000_000 + (v >> 32))
    }

    fn string(&self, name: &str) -> ReadResult<String> {
        Ok(String::from_utf8_lossy(self.bytes(name)?).into_owned())
    }
}

fn le_u32(b: &[u8]) -> u32 {
    u32::from_le_bytes(b[..4].try_into().expect("4 bytes"))
}

/// Splits `header_len, header, data_len, data` off `buf` at `pos`; `base` is the file offset of
/// `buf[0]`. Returns the parsed header, the data and the position after the record.
fn split_record(buf: &[u8], pos: usize, base: u64) -> ReadResult<(RecordHeader, &[u8], usize)> {
    let offset = base + pos as u64;
    let Some(header_len) = buf.get(pos..pos + 4).map(le_u32) else {
        return damaged(offset, "record cut off in its header length");
    };
    let header_end = pos + 4 + header_len as usize;
    let Some(header_bytes) = buf.get(pos + 4..header_end) else {
        return damaged(offset, format!("record header of {header_len} bytes cut off"));
    };
    let header = RecordHeader::parse(header_bytes, offset)?;
    let Some(data_len) = buf.get(header_end..header_end + 4).map(le_u32) else {
        return damaged(offset, "record cut off in its data length");
    };
    let data_end = header_end + 4 + data_len as usize;
    let Some(data) = buf.get(header_end + 4..data_end) else {
        return damaged(offset, format!("record data of {data_len} bytes cut off"));
    };
    Ok((header, data, data_end))
}

fn parse_connection(header: &RecordHeader, data: &[u8]) -> ReadResult<Connection> {
    let fields = RecordHeader::parse(data, header.offset)?;
    Ok(Connection {
        id: header.u32("conn")?,
        topic: header.string("topic")?,
        msg_type: fields.string("type")?,
        md5sum: fields.string("md5sum")?,
        message_definition: fields.string("message_definition").unwrap_or_default(),
    })
}

/// Streaming reader: messages in file order. It reads a file ([`BagReader::open`]) or any
/// seekable bytes ([`BagReader::from_source`], e.g. a `std::io::Cursor` over a bag in memory).
pub struct BagReader<R = std::io::BufReader<std::fs::File>> {
    path: PathBuf,
    file: R,
    file_len: u64,
    pos: u64,
    connections: BTreeMap<u32, Connection>,
    /// The chunk being read: its bytes, the next record in it and its file offset.
    chunk: Option<(Vec<u8>, usize, u64)>,
    /// A cut found in the chunk being drained, reported once its complete records are read.
    cut: Option<BagStop>,
    stopped: Option<BagStop>,
}

impl BagReader {
    /// Opens a bag and learns its connections (from the index at its end, or — for a bag whose
    /// index was never written — from a pass over the whole file).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        Self::from_source(std::io::BufReader::with_capacity(1 << 16, file), path)
    }
}

impl<R: Read + Seek> BagReader<R> {
    /// A reader of the bag in `source` (read from its start to its end), learning its
    /// connections as [`BagReader::open`] does; `path` names the bag in errors.
    pub fn from_source(mut source: R, path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file_len = source.seek(SeekFrom::End(0)).map_err(|e| Error::io(path, e))?;
        source.seek(SeekFrom::Start(0)).map_err(|e| Error::io(path, e))?;
        let mut magic = [0u8; MAGIC.len()];
        if source.read_exact(&mut magic).is_err() || magic != MAGIC {
            return Err(Error::format(path, "not a ROS1 bag v2.0 (missing '#ROSBAG V2.0' magic)"));
        }
        let mut reader = BagReader {
            path: path.to_path_buf(),
            file: source,
            file_len,
            pos: MAGIC.len() as u64,
            connections: BTreeMap::new(),
            chunk: None,
            cut: None,
            stopped: None,
        };
        if !reader.read_index_connections() {
            // No usable index: one pass over the records learns the connections, then the
            // reader starts over (keeping them).
            if reader.seek(MAGIC.len() as u64).is_err() {
                return Err(Error::format(path, "cannot seek back to the first record"));
            }
            reader.connections.clear();
            while let Ok(Some(_)) = reader.next_message() {}
            reader.seek(MAGIC.len() as u64).map_err(|e| Error::io(path, e))?;
            reader.chunk = None;
            reader.cut = None;
            reader.stopped = None;
        }
        Ok(reader)
    }

    /// Reads the connection records after the bag header's `index_pos`; false if there is no
    /// usable index (then the reader is left at the start anyway).
    fn read_index_connections(&mut self) -> bool {
        let Ok((header, _)) = self.read_top_record() else { return false };
        let Ok(index_pos) = header.u64("index_pos") else { return false };
        if header.op().ok() != Some(OP_BAG_HEADER) || index_pos == 0 || index_pos >= self.file_len {
            return false;
        }
        let resume = self.pos;
        if self.seek(index_pos).is_err() {
            return false;
        }
        let mut found = BTreeMap::new();
        while self.pos < self.file_len {
            let Ok((h, data)) = self.read_top_record() else { break };
            if h.op().ok() == Some(OP_CONNECTION) {
                match parse_connection(&h, &data) {
                    Ok(c) => found.insert(c.id, c),
                    Err(_) => return false,
                };
            }
        }
        let ok = !found.is_empty() && self.seek(resume).is_ok();
        self.connections = found;
        ok
    }

    fn seek(&mut self, pos: u64) -> std::io::Result<()> {
        self.file.seek(SeekFrom::Start(pos))?;
        self.pos = pos;
        Ok(())
    }

    /// Reads one top-level record (header and data) at the current position.
    fn read_top_record(&mut self) -> ReadResult<(RecordHeader, Vec<u8>)> {
        let offset = self.pos;
        let remaining = self.file_len.saturating_sub(offset);
        let mut len4 = [0u8; 4];
        let mut read_u32 = |file: &mut R, what: &str| -> ReadResult<u32> {
            match file.read_exact(&mut len4) {
                Ok(()) => Ok(u32::from_le_bytes(len4)),
                Err(_) => damaged(offset, format!("record cut off in its {what}")),
            }
        };
        let header_len = read_u32(&mut self.file, "header length")? as u64;
        if 4 + header_len > remaining {
            return damaged(offset, format!("record header of {header_len} bytes runs past the end of the file"));
        }
        let mut header_bytes = vec![0u8; header_len as usize];
        if self.file.read_exact(&mut header_bytes).is_err() {
            return damaged(offset, "record header cut off");
        }
        let header = RecordHeader::parse(&header_bytes, offset)?;
        let data_len = read_u32(&mut self.file, "data length")? as u64;
        let available = remaining - 8 - header_len;
        // A cut-off chunk is read as far as it goes: the messages in it before the cut count.
        let take = data_len.min(available);
        if take < data_len && header.op().ok() != Some(OP_CHUNK) {
            return damaged(offset, format!("record data of {data_len} bytes cut off after {take}"));
        }
        let mut data = vec![0u8; take as usize];
        if self.file.read_exact(&mut data).is_err() {
            return damaged(offset, "record data cut off");
        }
        self.pos = offset + 8 + header_len + take;
        Ok((header, data))
    }

    /// The bag's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Connections known so far (all of them after [`BagReader::open`] on an indexed bag).
    pub fn connections(&self) -> impl Iterator<Item = &Connection> {
        self.connections.values()
    }

    /// Topic names, sorted, without repeats.
    pub fn topics(&self) -> Vec<String> {
        let mut t: Vec<String> = self.connections.values().map(|c| c.topic.clone()).collect();
        t.sort();
        t.dedup();
        t
    }

    /// The connections of `topic`; an error listing the topics present if it has none.
    pub fn require_topic(&self, topic: &str) -> Result<Vec<&Connection>> {
        require_topic(&self.path, self.connections.values(), topic)
    }

    /// Where reading stopped early (truncated or corrupt), once [`BagReader::next_message`]
    /// returned `None` because of it.
    pub fn stopped(&self) -> Option<&BagStop> {
        self.stopped.as_ref()
    }

    /// The connection a message belongs to.
    pub fn connection(&self, id: u32) -> Option<&Connection> {
        self.connections.get(&id)
    }

    /// The next message in file order; `None` at the end or where the bag is damaged (see
    /// [`BagReader::stopped`]). An unsupported chunk compression is an error.
    pub fn next_message(&mut self) -> Result<Option<RawMessage>> {
        if self.stopped.is_some() {
            return Ok(None);
        }
        match self.next_message_inner() {
            Ok(m) => Ok(m),
            Err(ReadFailure::Damaged(stop)) => {
                self.stopped = Some(stop);
                Ok(None)
            }
            Err(ReadFailure::Unsupported(e)) => Err(e),
        }
    }

    fn next_message_inner(&mut self) -> ReadResult<Option<RawMessage>> {
        loop {
            if let Some((buf, pos, base)) = &mut self.chunk {
                if *pos >= buf.len() {
                    self.chunk = None;
                    if let Some(cut) = self.cut.take() {
                        return Err(ReadFailure::Damaged(cut));
                    }
                    continue;
                }
                let (header, data, next) = match split_record(buf, *pos, *base) {
                    Ok(r) => r,
                    // In a cut-off chunk the record at the cut is incomplete: report the cut.
                    Err(ReadFailure::Damaged(stop)) => return Err(ReadFailure::Damaged(self.cut.take().unwrap_or(stop))),
                    Err(e) => return Err(e),
                };
                *pos = next;
                match header.op()? {
                    OP_MESSAGE => return Ok(Some(message(&header, data.to_vec())?)),
                    OP_CONNECTION => {
                        let c = parse_connection(&header, data)?;
                        self.connections.insert(c.id, c);
                    }
                    _ => {}
                }
                continue;
            }
            if self.pos >= self.file_len {
                return Ok(None);
            }
            let (header, data) = self.read_top_record()?;
            match header.op()? {
                OP_CHUNK => {
                    let compression = header.string("compression")?;
                    if compression != "none" {
                        return Err(ReadFailure::Unsupported(Error::format(
                            &self.path,
                            format!(
                                "chunk at byte {} is {compression}-compressed; this reader reads uncompressed bags (convert with `rosbag decompress`)",
                                header.offset
                            ),
                        )));
                    }
                    let declared = header.u32("size")? as usize;
                    let base = self.pos - data.len() as u64;
                    if data.len() < declared {
                        self.cut = Some(BagStop {
                            offset: self.pos,
                            reason: format!(
                                "file ends inside the chunk at byte {}: {} of its {declared} bytes present",
                                header.offset,
                                data.len()
                            ),
                        });
                    }
                    self.chunk = Some((data, 0, base));
                }
                OP_MESSAGE => return Ok(Some(message(&header, data)?)),
                OP_CONNECTION => {
                    let c = parse_connection(&header, &data)?;
                    self.connections.insert(c.id, c);
                }
                _ => {}
            }
        }
    }
}

fn message(header: &RecordHeader, data: Vec<u8>) -> ReadResult<RawMessage> {
    Ok(RawMessage { conn: header.u32("conn")?, time_ns: header.time_ns("time")?, data, offset: header.offset })
}

fn require_topic<'a>(
    path: &Path,
    connections: impl Iterator<Item = &'a Connection> + Clone,
    topic: &str,
) -> Result<Vec<&'a Connection>> {
    let found: Vec<&Connection> = connections.clone().filter(|c| c.topic == topic).collect();
    if found.is_empty() {
        let mut present: Vec<String> = connections.map(|c| format!("{} ({})", c.topic, c.msg_type)).collect();
        present.sort();
        present.dedup();
        let list = if present.is_empty() { "none".to_string() } else { present.join(", ") };
        return Err(Error::format(path, format!("no topic '{topic}' in the bag; topics present: {list}")));
    }
    Ok(found)
}

/// A whole bag in memory: its connections and messages, and where reading stopped early.
#[derive(Clone, Debug)]
pub struct Bag {
    /// The file.
    pub path: PathBuf,
    /// Every connection, by id.
    pub connections: BTreeMap<u32, Connection>,
    /// Every message that could be read, in file order.
    pub messages: Vec<RawMessage>,
    /// `Some` if the bag is truncated or corrupt: the messages before that point are kept.
    pub stopped: Option<BagStop>,
}

/// A decoded message with its record time.
#[derive(Clone, Debug, PartialEq)]
pub struct Stamped<M> {
    /// When it was recorded, ns since the Unix epoch.
    pub time_ns: u64,
    /// The message.
    pub msg: M,
}

impl Bag {
    /// Reads every message. A truncated or corrupt bag is not an error: see [`Bag::stopped`].
    pub fn read(path: impl AsRef<Path>) -> Result<Bag> {
        Self::read_all(BagReader::open(path)?)
    }

    /// As [`Bag::read`], from the bytes of a bag in memory; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: impl AsRef<Path>) -> Result<Bag> {
        Self::read_all(BagReader::from_source(std::io::Cursor::new(bytes), path)?)
    }

    fn read_all<R: Read + Seek>(mut reader: BagReader<R>) -> Result<Bag> {
        let mut messages = Vec::new();
        while let Some(m) = reader.next_message()? {
            messages.push(m);
        }
        Ok(Bag {
            path: reader.path.clone(),
            connections: std::mem::take(&mut reader.connections),
            stopped: reader.stopped.take(),
            messages,
        })
    }

    /// Topic names, sorted.
    pub fn topics(&self) -> Vec<String> {
        let mut t: Vec<String> = self.connections.values().map(|c| c.topic.clone()).collect();
        t.sort();
        t.dedup();
        t
    }

    /// Every message on `topic` decoded as `M`; errors: topic missing (listing those present),
    /// a different type on the topic, or a message that does not decode (naming its offset).
    pub fn decode<M: RosMessage>(&self, topic: &str) -> Result<Vec<Stamped<M>>> {
        let conns = require_topic(&self.path, self.connections.values(), topic)?;
        for c in &conns {
            check_type::<M>(&self.path, c)?;
        }
        let ids: Vec<u32> = conns.iter().map(|c| c.id).collect();
        self.messages
            .iter()
            .filter(|m| ids.contains(&m.conn))
            .map(|m| decode_raw::<M>(&self.path, topic, m))
            .collect()
    }
}

/// Refuses a connection whose type is not `M` (by name and definition MD5).
pub fn check_type<M: RosMessage>(path: &Path, c: &Connection) -> Result<()> {
    if c.msg_type != M::TYPE || (c.md5sum != M::MD5SUM && c.md5sum != "*") {
        return Err(Error::format(
            path,
            format!(
                "topic '{}' carries {} (md5 {}), expected {} (md5 {})",
                c.topic,
                c.msg_type,
                c.md5sum,
                M::TYPE,
                M::MD5SUM
            ),
        ));
    }
    Ok(())
}

/// Decodes one raw message; the error names the bag, topic, offset and field.
pub fn decode_raw<M: RosMessage>(path: &Path, topic: &str, m: &RawMessage) -> Result<Stamped<M>> {
    let mut c = Cursor { data: &m.data, pos: 0 };
    let msg = M::decode(&mut c)
        .and_then(|msg| if c.pos == c.data.len() { Ok(msg) } else { Err(format!("{} trailing bytes", c.data.len() - c.pos)) })
        .map_err(|e| Error::format(path, format!("{} message on '{topic}' at byte {}: {e}", M::TYPE, m.offset)))?;
    Ok(Stamped { time_ns: m.time_ns, msg })
}

/// Reads ROS1 serialization (little endian; strings and arrays prefixed by a u32 length).
pub struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    /// A cursor at the start of `data`.
    pub fn new(data: &'a [u8]) -> Self {
        Cursor { data, pos: 0 }
    }

    fn take(&mut self, n: usize, field: &str) -> std::result::Result<&'a [u8], String> {
        let left = self.data.len() - self.pos;
        if n > left {
            return Err(format!("field {field}: needs {n} bytes at byte {}, {left} left", self.pos));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    /// A `uint32`.
    pub fn u32(&mut self, field: &str) -> std::result::Result<u32, String> {
        Ok(le_u32(self.take(4, field)?))
    }
    /// A `float32`.
    pub fn f32(&mut self, field: &str) -> std::result::Result<f32, String> {
        Ok(f32::from_le_bytes(self.take(4, field)?.try_into().expect("4 bytes")))
    }
    /// A `float64`.
    pub fn f64(&mut self, field: &str) -> std::result::Result<f64, String> {
        Ok(f64::from_le_bytes(self.take(8, field)?.try_into().expect("8 bytes")))
    }
    /// A `time` (sec, nsec) as ns.
    pub fn time_ns(&mut self, field: &str) -> std::result::Result<u64, String> {
        let sec = self.u32(field)? as u64;
        let nsec = self.u32(field)? as u64;
        Ok(sec * 1_000_000_000 + nsec)
    }
    /// A `string`.
    pub fn string(&mut self, field: &str) -> std::result::Result<String, String> {
        let n = self.u32(field)? as usize;
        Ok(String::from_utf8_lossy(self.take(n, field)?).into_owned())
    }
    /// A `float32[]`.
    pub fn f32_array(&mut self, field: &str) -> std::result::Result<Vec<f32>, String> {
        let n = self.u32(field)? as usize;
        let bytes = self.take(n.checked_mul(4).ok_or_else(|| format!("field {field}: length {n} overflows"))?, field)?;
        Ok(bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))).collect())
    }
    /// A fixed `float64[N]`.
    pub fn f64_fixed<const N: usize>(&mut self, field: &str) -> std::result::Result<[f64; N], String> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }
}

/// A ROS message type this module can decode.
pub trait RosMessage: Sized {
    /// Full type name, e.g. `sensor_msgs/LaserScan`.
    const TYPE: &'static str;
    /// MD5 of the message definition, as recorded in the bag's connection.
    const MD5SUM: &'static str;
    /// Decodes from ROS1 serialization.
    fn decode(c: &mut Cursor<'_>) -> std::result::Result<Self, String>;
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosHeader {
    /// Sequence number.
    pub seq: u32,
    /// Stamp, ns since the Unix epoch.
    pub stamp_ns: u64,
    /// Coordinate frame.
    pub frame_id: String,
}

impl RosHeader {
    fn decode(c: &mut Cursor<'_>) -> std::result::Result<Self, String> {
        Ok(RosHeader { seq: c.u32("header.seq")?, stamp_ns: c.time_ns("header.stamp")?, frame_id: c.string("header.frame_id")? })
    }
}

/// `sensor_msgs/LaserScan`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaserScan {
    /// Header.
    pub header: RosHeader,
    /// Angle of the first range, radians (ROS: counter-clockwise, 0 forward).
    pub angle_min: f32,
    /// Angle of the last range, radians.
    pub angle_max: f32,
    /// Angle step, radians.
    pub angle_increment: f32,
    /// Time between measurements, s.
    pub time_increment: f32,
    /// Time between scans, s.
    pub scan_time: f32,
    /// Smallest valid range, m.
    pub range_min: f32,
    /// Largest valid range, m.
    pub range_max: f32,
    /// Ranges, m.
    pub ranges: Vec<f32>,
    /// Intensities (device-specific units), possibly empty.
    pub intensities: Vec<f32>,
}

impl RosMessage for LaserScan {
    const TYPE: &'static str = "sensor_msgs/LaserScan";
    const MD5SUM: &'static str = "90c7ef2dc6895d81024acba2ac42f369";
    fn decode(c: &mut Cursor<'_>) -> std::result::Result<Self, String> {
        Ok(LaserScan {
            header: RosHeader::decode(c)?,
            angle_min: c.f32("angle_min")?,
            angle_max: c.f32("angle_max")?,
            angle_increment: c.f32("angle_increment")?,
            time_increment: c.f32("time_increment")?,
            scan_time: c.f32("scan_time")?,
            range_min: c.f32("range_min")?,
            range_max: c.f32("range_max")?,
            ranges: c.f32_array("ranges")?,
            intensities: c.f32_array("intensities")?,
        })
    }
}

impl LaserScan {
    /// A made-up scan for tests and examples: `n` beams over 2 rad at 10 Hz, ranges `1, 2, 3, ...`
    /// m, stamped `1 s + seq * 0.1 s`, in frame `laser`.
    pub fn ramp(seq: u32, n: usize) -> Self {
        let geometry = SensorGeometry::centred(n, 2.0, 10.0, 10.0);
        let header = RosHeader { seq, stamp_ns: 1_000_000_000 + seq as u64 * 100_000_000, frame_id: "laser".into() };
        let ranges: Vec<f32> = (0..n).map(|i| 1.0 + i as f32).collect();
        LaserScan { range_min: 0.1, ..LaserScan::from_drow(header, &geometry, &ranges) }
    }

    /// Ranges in the DROW convention: beam 0 is the rightmost (ROS `angle_min` side when the
    /// increment is positive; a negative increment — an upside-down scanner — is reversed), and
    /// NaN, inf, values outside `[range_min, range_max]` become [`NO_RETURN`].
    pub fn to_drow(&self) -> Vec<f32> {
        let valid = |r: f32| r.is_finite() && r >= self.range_min && r <= self.range_max && !is_no_return(r);
        let mut out: Vec<f32> = self.ranges.iter().map(|&r| if valid(r) { r } else { NO_RETURN }).collect();
        if self.angle_increment < 0.0 {
            out.reverse();
        }
        out
    }

    /// A scan from DROW-convention ranges and geometry (the inverse of [`LaserScan::to_drow`] and
    /// [`LaserScan::geometry`]): for converters that publish DROW data to ROS, and for fixtures.
    pub fn from_drow(header: RosHeader, geometry: &SensorGeometry, ranges: &[f32]) -> Self {
        LaserScan {
            header,
            angle_min: geometry.angle_min as f32,
            angle_max: (geometry.angle_min + geometry.fov_rad) as f32,
            angle_increment: geometry.angle_increment as f32,
            time_increment: 0.0,
            scan_time: if geometry.rate_hz > 0.0 { (1.0 / geometry.rate_hz) as f32 } else { 0.0 },
            range_min: 0.0,
            range_max: geometry.range_max as f32,
            ranges: ranges.to_vec(),
            intensities: Vec::new(),
        }
    }

    /// The scan's geometry in the DROW convention; `rate_hz` is used when `scan_time` is 0.
    pub fn geometry(&self, rate_hz: f64) -> SensorGeometry {
        let n = self.ranges.len();
        let inc = (self.angle_increment as f64).abs();
        let first = if self.angle_increment < 0.0 {
            self.angle_min as f64 + self.angle_increment as f64 * (n.max(1) - 1) as f64
        } else {
            self.angle_min as f64
        };
        SensorGeometry {
            n_beams: n as u32,
            reserved: 0,
            fov_rad: inc * (n.max(1) - 1) as f64,
            angle_min: first,
            angle_increment: inc,
            rate_hz: if self.scan_time > 0.0 { 1.0 / self.scan_time as f64 } else { rate_hz },
            range_max: (self.range_max as f64).min(NO_RETURN as f64),
        }
    }
}

/// `geometry_msgs/Pose`: position and orientation quaternion `(x, y, z, w)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Position `(x, y, z)`, m.
    pub position: [f64; 3],
    /// Orientation quaternion `(x, y, z, w)`.
    pub orientation: [f64; 4],
}

impl Pose {
    fn decode(c: &mut Cursor<'_>) -> std::result::Result<Self, String> {
        Ok(Pose { position: c.f64_fixed("pose.position")?, orientation: c.f64_fixed("pose.orientation")? })
    }

    /// Heading about z, radians.
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.orientation;
        drow_core::pose::yaw_of_quaternion(x, y, z, w)
    }
}

/// `nav_msgs/Odometry`.
#[derive(Clone, Debug, PartialEq)]
pub struct Odometry {
    /// Header (the odometry frame).
    pub header: RosHeader,
    /// Frame of the twist.
    pub child_frame_id: String,
    /// Pose in the header's frame.
    pub pose: Pose,
    /// Row-major 6x6 pose covariance.
    pub pose_covariance: [f64; 36],
    /// Linear velocity `(x, y, z)`, m/s.
    pub linear: [f64; 3],
    /// Angular velocity `(x, y, z)`, rad/s.
    pub angular: [f64; 3],
    /// Row-major 6x6 twist covariance.
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Odometry {
            header: RosHeader::default(),
            child_frame_id: String::new(),
            pose: Pose { position: [0.0; 3], orientation: [0.0, 0.0, 0.0, 1.0] },
            pose_covariance: [0.0; 36],
            linear: [0.0; 3],
            angular: [0.0; 3],
            twist_covariance: [0.0; 36],
        }
    }
}

impl RosMessage for Odometry {
    const TYPE: &'static str = "nav_msgs/Odometry";
    const MD5SUM: &'static str = "cd5e73d190d741a2f92e81eda573aca7";
    fn decode(c: &mut Cursor<'_>) -> std::result::Result<Self, String> {
        Ok(Odometry {
            header: RosHeader::decode(c)?,
            child_frame_id: c.string("child_frame_id")?,
            pose: Pose::decode(c)?,
            pose_covariance: c.f64_fixed("pose.covariance")?,
            linear: c.f64_fixed("twist.linear")?,
            angular: c.f64_fixed("twist.angular")?,
            twist_covariance: c.f64_fixed("twist.covariance")?,
        })
    }
}

/// `geometry_msgs/PoseArray`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseArray {
    /// Header.
    pub header: RosHeader,
    /// Poses.
    pub poses: Vec<Pose>,
}

impl RosMessage for PoseArray {
    const TYPE: &'static str = "geometry_msgs/PoseArray";
    const MD5SUM: &'static str = "916c28c5764443f268b296bb671b9d97";
    fn decode(c: &mut Cursor<'_>) -> std::result::Result<Self, String> {
        let header = RosHeader::decode(c)?;
        let n = c.u32("poses")? as usize;
        // Each pose is 56 bytes: refuse absurd lengths before allocating.
        if n > c.data.len() / 56 + 1 {
            return Err(format!("field poses: length {n} exceeds the message"));
        }
        let poses = (0..n).map(|_| Pose::decode(c)).collect::<std::result::Result<_, _>>()?;
        Ok(PoseArray { header, poses })
    }
}

/// Writes ROS1 serialization (the inverse of [`Cursor`]).
#[derive(Default)]
pub struct Encoder {
    /// The bytes so far.
    pub bytes: Vec<u8>,
}

impl Encoder {
    /// A `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `float32`.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `time` from ns.
    pub fn time_ns(&mut self, ns: u64) -> &mut Self {
        self.u32((ns / 1_000_000_000) as u32).u32((ns % 1_000_000_000) as u32)
    }
    /// A `string`.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32);
        self.bytes.extend_from_slice(s.as_bytes());
        self
    }
    /// A `float32[]`.
    pub fn f32_array(&mut self, v: &[f32]) -> &mut Self {
        self.u32(v.len() as u32);
        for x in v {
            self.f32(*x);
        }
        self
    }
    /// A `std_msgs/Header`.
    pub fn header(&mut self, h: &RosHeader) -> &mut Self {
        self.u32(h.seq).time_ns(h.stamp_ns).string(&h.frame_id)
    }
    /// A `geometry_msgs/Pose`.
    pub fn pose(&mut self, p: &Pose) -> &mut Self {
        for v in p.position.iter().chain(&p.orientation) {
            self.f64(*v);
        }
        self
    }
}

impl LaserScan {
    /// ROS1 serialization of the scan.
    pub fn encode(&self) -> Vec<u8> {
        let mut e = Encoder::default();
        e.header(&self.header)
            .f32(self.angle_min)
            .f32(self.angle_max)
            .f32(self.angle_increment)
            .f32(self.time_increment)
            .f32(self.scan_time)
            .f32(self.range_min)
            .f32(self.range_max)
            .f32_array(&self.ranges)
            .f32_array(&self.intensities);
        e.bytes
    }
}

impl Odometry {
    /// ROS1 serialization of the odometry.
    pub fn encode(&self) -> Vec<u8> {
        let mut e = Encoder::default();
        e.header(&self.header).string(&self.child_frame_id).pose(&self.pose);
        for v in self.pose_covariance.iter().chain(&self.linear).chain(&self.angular).chain(&self.twist_covariance) {
            e.f64(*v);
        }
        e.bytes
    }
}

/// Writes an uncompressed ROS1 bag v2.0 (one chunk, with index), readable by `rosbag` tools —
/// for tests, fixtures and converters.
#[derive(Default)]
pub struct BagWriter {
    connections: Vec<Connection>,
    messages: Vec<(u32, u64, Vec<u8>)>,
}

fn field(out: &mut Vec<u8>, name: &str, value: &[u8]) {
    out.extend_from_slice(&((name.len() + 1 + value.len()) as u32).to_le_bytes());
    out.extend_from_slice(name.as_bytes());
    out.push(b'=');
    out.extend_from_slice(value);
}

fn record(out: &mut Vec<u8>, header: &[u8], data: &[u8]) {
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(header);
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
}

fn time_field(ns: u64) -> [u8; 8] {
    let v = (ns / 1_000_000_000) | ((ns % 1_000_000_000) << 32);
    v.to_le_bytes()
}

impl BagWriter {
    /// An empty bag.
    pub fn new() -> Self {
        Self::default()
    }

    /// Declares a topic of message type `M`; returns its connection id.
    pub fn connection<M: RosMessage>(&mut self, topic: &str) -> u32 {
        let id = self.connections.len() as u32;
        self.connections.push(Connection {
            id,
            topic: topic.to_string(),
            msg_type: M::TYPE.to_string(),
            md5sum: M::MD5SUM.to_string(),
            message_definition: String::new(),
        });
        id
    }

    /// Adds a serialized message recorded at `time_ns`.
    pub fn message(&mut self, conn: u32, time_ns: u64, data: Vec<u8>) {
        self.messages.push((conn, time_ns, data));
    }

    fn connection_record(out: &mut Vec<u8>, c: &Connection) {
        let mut h = Vec::new();
        field(&mut h, "op", &[OP_CONNECTION]);
        field(&mut h, "conn", &c.id.to_le_bytes());
        field(&mut h, "topic", c.topic.as_bytes());
        let mut d = Vec::new();
        field(&mut d, "topic", c.topic.as_bytes());
        field(&mut d, "type", c.msg_type.as_bytes());
        field(&mut d, "md5sum", c.md5sum.as_bytes());
        field(&mut d, "message_definition", c.message_definition.as_bytes());
        record(out, &h, &d);
    }

    /// The bag's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut chunk = Vec::new();
        let mut offsets = Vec::new();
        for c in &self.connections {
            Self::connection_record(&mut chunk, c);
        }
        for (conn, t, data) in &self.messages {
            offsets.push(chunk.len() as u32);
            let mut h = Vec::new();
            field(&mut h, "op", &[OP_MESSAGE]);
            field(&mut h, "conn", &conn.to_le_bytes());
            field(&mut h, "time", &time_field(*t));
            record(&mut chunk, &h, data);
        }
        let (start, end) = (
            self.messages.iter().map(|m| m.1).min().unwrap_or(0),
            self.messages.iter().map(|m| m.1).max().unwrap_or(0),
        );
        let mut out = MAGIC.to_vec();
        let bag_header_at = out.len();
        out.resize(bag_header_at + 4096 + 8, 0); // patched below; rosbag pads its header to 4096
        let chunk_pos = out.len() as u64;
        let mut h = Vec::new();
        field(&mut h, "op", &[OP_CHUNK]);
        field(&mut h, "compression", b"none");
        field(&mut h, "size", &(chunk.len() as u32).to_le_bytes());
        record(&mut out, &h, &chunk);
        for c in &self.connections {
            let mine: Vec<usize> = (0..self.messages.len()).filter(|&i| self.messages[i].0 == c.id).collect();
            let mut h = Vec::new();
            field(&mut h, "op", &[0x04]);
            field(&mut h, "ver", &1u32.to_le_bytes());
            field(&mut h, "conn", &c.id.to_le_bytes());
            field(&mut h, "count", &(mine.len() as u32).to_le_bytes());
            let mut d = Vec::new();
            for i in mine {
                d.extend_from_slice(&time_field(self.messages[i].1));
                d.extend_from_slice(&offsets[i].to_le_bytes());
            }
            record(&mut out, &h, &d);
        }
        let index_pos = out.len() as u64;
        for c in &self.connections {
            Self::connection_record(&mut out, c);
        }
        let mut h = Vec::new();
        field(&mut h, "op", &[0x06]);
        field(&mut h, "ver", &1u32.to_le_bytes());
        field(&mut h, "chunk_pos", &chunk_pos.to_le_bytes());
        field(&mut h, "start_time", &time_field(start));
        field(&mut h, "end_time", &time_field(end));
        field(&mut h, "count", &(self.connections.len() as u32).to_le_bytes());
        let mut d = Vec::new();
        for c in &self.connections {
            d.extend_from_slice(&c.id.to_le_bytes());
            d.extend_from_slice(&(self.messages.iter().filter(|m| m.0 == c.id).count() as u32).to_le_bytes());
        }
        record(&mut out, &h, &d);

        let mut h = Vec::new();
        field(&mut h, "op", &[OP_BAG_HEADER]);
        field(&mut h, "index_pos", &index_pos.to_le_bytes());
        field(&mut h, "conn_count", &(self.connections.len() as u32).to_le_bytes());
        field(&mut h, "chunk_count", &1u32.to_le_bytes());
        let mut header_record = Vec::new();
        record(&mut header_record, &h, &vec![b' '; 4096 - h.len()]);
        out[bag_header_at..bag_header_at + header_record.len()].copy_from_slice(&header_record);
        out
    }

    /// Writes the bag to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_bytes()).map_err(|e| Error::io(path, e))
    }
}

#[cfg(test)]
#[path = "../../../tests/support/shared_data.rs"]
#[allow(dead_code)]
mod shared_data;

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn scan(seq: u32, n: usize) -> LaserScan {
        LaserScan::ramp(seq, n)
    }
    use drow_core::dataset::Sequence;

    fn bags_dir(test: &str) -> Option<PathBuf> {
        let dir = super::shared_data::shared_dir().join("data/leigh/bags");
        if dir.join("positive_1.bag").exists() {
            Some(dir)
        } else {
            eprintln!("SKIPPED {test}: {} is absent (real ROS bags)", dir.display());
            None
        }
    }


    fn small_bag(n_scans: u32) -> Vec<u8> {
        let mut w = BagWriter::new();
        let c = w.connection::<LaserScan>("/scan");
        let o = w.connection::<Odometry>("/odom");
        for s in 0..n_scans {
            w.message(c, 5 + s as u64, scan(s, 4).encode());
            let mut odom = Odometry::default();
            odom.pose.position = [s as f64, 0.0, 0.0];
            odom.pose.orientation = [0.0, 0.0, (0.25f64).sin(), (0.25f64).cos()];
            w.message(o, 6 + s as u64, odom.encode());
        }
        w.to_bytes()
    }

    #[test]
    fn written_bags_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bag");
        std::fs::write(&p, small_bag(3)).unwrap();
        let bag = Bag::read(&p).unwrap();
        assert!(bag.stopped.is_none());
        assert_eq!(bag.topics(), vec!["/odom", "/scan"]);
        let scans = bag.decode::<LaserScan>("/scan").unwrap();
        assert_eq!(scans.len(), 3);
        assert_eq!(scans[2].msg, scan(2, 4));
        let g = scans[2].msg.geometry(1.0);
        assert_eq!(LaserScan { range_min: 0.1, ..LaserScan::from_drow(scans[2].msg.header.clone(), &g, &scans[2].msg.to_drow()) }, scans[2].msg);
        assert_eq!(scans[2].time_ns, 7);
        let odom = bag.decode::<Odometry>("/odom").unwrap();
        assert!((odom[1].msg.pose.yaw() - 0.5).abs() < 1e-12);
        let e = bag.decode::<Odometry>("/scan").unwrap_err().to_string();
        assert!(e.contains("carries sensor_msgs/LaserScan") && e.contains("nav_msgs/Odometry"), "{e}");
    }

    /// The bytes of a bag read in memory (the fuzz target's entry point) give what the file
    /// gives, for an indexed bag and for a cut one whose connections need the full pass.
    #[test]
    fn bags_in_memory_read_as_files_do() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bag");
        for bytes in [small_bag(3), small_bag(10)[..MAGIC.len() + 4096 + 8 + 1500].to_vec()] {
            std::fs::write(&p, &bytes).unwrap();
            let (file, mem) = (Bag::read(&p).unwrap(), Bag::from_bytes(&bytes, &p).unwrap());
            assert_eq!((file.connections, file.messages, file.stopped), (mem.connections, mem.messages, mem.stopped));
            let mut r = BagReader::from_source(std::io::Cursor::new(&bytes), "mem.bag").unwrap();
            assert_eq!(r.topics(), vec!["/odom", "/scan"], "connections known before the first message");
            assert!(r.next_message().unwrap().is_some(), "the reader starts over after learning them");
        }
        let e = Bag::from_bytes(b"#ROSBAG V1.2\n", "old.bag").unwrap_err().to_string();
        assert!(e.contains("old.bag") && e.contains("not a ROS1 bag"), "{e}");
    }

    #[test]
    fn missing_topic_lists_the_topics_present() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bag");
        std::fs::write(&p, small_bag(1)).unwrap();
        let e = Bag::read(&p).unwrap().decode::<LaserScan>("/front_scan").unwrap_err().to_string();
        assert!(e.contains("a.bag") && e.contains("'/front_scan'"), "{e}");
        assert!(e.contains("/scan (sensor_msgs/LaserScan)") && e.contains("/odom (nav_msgs/Odometry)"), "{e}");
        let r = BagReader::open(&p).unwrap();
        assert!(r.require_topic("/nope").is_err() && r.require_topic("/odom").is_ok());
    }

    #[test]
    fn truncated_bags_keep_what_was_read_and_say_where_they_stopped() {
        let dir = tempfile::tempdir().unwrap();
        let full = small_bag(10);
        let p = dir.path().join("cut.bag");
        // Cut in the middle of the chunk: the index is gone and the chunk is incomplete.
        let first_msg_end = MAGIC.len() + 4096 + 8 + 1500;
        std::fs::write(&p, &full[..first_msg_end]).unwrap();
        let bag = Bag::read(&p).unwrap();
        let stop = bag.stopped.clone().expect("reported");
        assert!(stop.reason.contains("inside the chunk"), "{stop}");
        let n = bag.decode::<LaserScan>("/scan").unwrap().len();
        assert!(n > 0 && n < 10, "kept {n} complete scans");
        assert!(stop.offset <= first_msg_end as u64);
        // Cut right after the magic: no messages, a clear stop.
        std::fs::write(&p, &full[..MAGIC.len() + 2]).unwrap();
        let bag = Bag::read(&p).unwrap();
        assert!(bag.messages.is_empty());
        assert!(bag.stopped.unwrap().reason.contains("cut off"));
        // Not a bag at all.
        std::fs::write(&p, b"hello").unwrap();
        assert!(Bag::read(&p).unwrap_err().to_string().contains("not a ROS1 bag"));
    }

    #[test]
    fn corrupt_records_and_messages_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.bag");
        let mut w = BagWriter::new();
        let c = w.connection::<LaserScan>("/scan");
        let mut short = scan(0, 4).encode();
        short.truncate(short.len() - 6);
        w.message(c, 1, short);
        w.write(&p).unwrap();
        let e = Bag::read(&p).unwrap().decode::<LaserScan>("/scan").unwrap_err().to_string();
        assert!(e.contains("field") && e.contains("at byte"), "{e}");

        let mut bytes = small_bag(2);
        let chunk_header = MAGIC.len() + 4096 + 8;
        // Corrupt the length of the chunk's first inner record so that it runs past the chunk.
        let inner = chunk_header + 4 + le_u32(&bytes[chunk_header..]) as usize + 4;
        bytes[inner..inner + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        std::fs::write(&p, bytes).unwrap();
        let bag = Bag::read(&p).unwrap();
        assert!(bag.stopped.is_some(), "a corrupt record stops reading");
    }

    #[test]
    fn compressed_chunks_are_refused_clearly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bz.bag");
        let mut bytes = small_bag(1);
        let at = bytes.windows(15).position(|w| w == b"compression=non").unwrap();
        bytes[at + 12..at + 16].copy_from_slice(b"bz2\0");
        // Keep the field length consistent: "compression=bz2\0" is as long as "...=none".
        std::fs::write(&p, bytes).unwrap();
        let e = Bag::read(&p).unwrap_err().to_string();
        assert!(e.contains("bz2") && e.contains("compressed"), "{e}");
    }

    #[test]
    fn drow_conversion_handles_invalid_ranges_and_reversed_scanners() {
        let mut s = scan(0, 5);
        s.ranges = vec![f32::NAN, 0.05, 3.0, f32::INFINITY, 11.0];
        s.range_max = 10.0;
        assert_eq!(s.to_drow(), vec![NO_RETURN, NO_RETURN, 3.0, NO_RETURN, NO_RETURN]);
        let g = s.geometry(7.5);
        assert_eq!(g.n_beams, 5);
        assert!((g.rate_hz - 10.0).abs() < 1e-4 && (g.fov_rad - 2.0).abs() < 1e-6);
        s.ranges = vec![1.0, 2.0, 3.0, 4.0, 5.0];
        s.angle_min = 1.0;
        s.angle_increment = -0.5;
        assert_eq!(s.to_drow(), vec![5.0, 4.0, 3.0, 2.0, 1.0], "beam 0 must be the rightmost");
        assert!((s.geometry(1.0).angle_min + 1.0).abs() < 1e-6);
    }

    #[test]
    fn real_bags_have_the_documented_topics() {
        let Some(dir) = bags_dir("real_bags_have_the_documented_topics") else { return };
        let bag = Bag::read(dir.join("positive_1_extracted.bag")).unwrap();
        assert!(bag.stopped.is_none());
        assert_eq!(bag.topics(), vec!["/leg_cluster_positions", "/training_scan", "/visualization_marker_array"]);
        let legs = bag.decode::<PoseArray>("/leg_cluster_positions").unwrap();
        assert!(!legs.is_empty() && legs.iter().any(|p| !p.msg.poses.is_empty()));
        let demo = Bag::read(dir.join("demo_stationary_simple_environment.bag")).unwrap();
        let scans = demo.decode::<LaserScan>("/scan").unwrap();
        assert_eq!(scans.len(), 1265, "the demo recording has 1265 scans");
        assert_eq!(scans[0].msg.ranges.len(), 512);
    }

    #[test]
    fn positive_1_matches_the_converted_csv() {
        let Some(dir) = bags_dir("positive_1_matches_the_converted_csv") else { return };
        let bag = Bag::read(dir.join("positive_1.bag")).unwrap();
        let scans = bag.decode::<LaserScan>("right_scan").unwrap();
        let seq = Sequence::load(dir.join("../leigh_pos1"), None).unwrap();
        assert_eq!(scans.len(), seq.scans.len());
        let g = scans[0].msg.geometry(7.5);
        assert_eq!(g.n_beams as usize, seq.sensor.n_beams);
        assert!((g.fov_rad.to_degrees() - seq.sensor.fov_deg).abs() < 1e-3, "{}", g.fov_rad.to_degrees());
        for (row, (bag_scan, csv_scan)) in scans.iter().zip(&seq.scans).enumerate() {
            let drow = bag_scan.msg.to_drow();
            for (i, (a, b)) in drow.iter().zip(&csv_scan.ranges).enumerate() {
                assert!((a - b).abs() < 6e-4, "row {row} beam {i}: bag {a} vs csv {b}");
            }
        }
    }
}
