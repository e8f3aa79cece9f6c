//! Hokuyo's SCIP 2.0 protocol, the wire format of the URG/UST/UTM laser scanners over TCP
//! (Ethernet models, port 10940) and USB serial: the parts a range reader needs, as pure
//! functions over bytes so that the live source (`drow_service::hokuyo`) and the fuzzer share
//! them.
//!
//! A command is one ASCII line ending in LF. Its response is a *block*: the command echoed,
//! a status line (two characters and a checksum), data lines each ending in its checksum, and
//! an empty line. The checksum of a line is the sum of its bytes, lower 6 bits, plus 0x30.
//! Continuous scanning (`MD`) sends one block per scan: the echo, status `99`, a 4-character
//! timestamp (ms, 24 bits) and the ranges in 3-character groups (6 bits each, plus 0x30)
//! wrapped at 64 characters per line, a group possibly split across two lines.
//!
//! Written here rather than taken from a crate: no maintained Rust crate speaks SCIP 2.0
//! (the vendor's library is C, `urg_c`), and the subset is small.

use std::fmt;

/// A block longer than this is refused (a 1440-step UST scan is ~4.4 KB; the largest multi-echo
/// scans stay well below).
pub const MAX_BLOCK: usize = 64 * 1024;
/// Steps of the finest scanner (UST-30LX: 0.125 degree over 360) bound [`Params::steps`].
pub const MAX_STEPS: u32 = 8192;

/// Why a block could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ScipError {
    /// The block ended before its parts were complete.
    Truncated(String),
    /// A line's checksum character is wrong (line number within the block, 0 = echo).
    Checksum { line: usize, expected: u8, found: u8 },
    /// The sensor answered with a status other than the ones expected.
    Status { command: String, status: String },
    /// Anything else that does not follow the protocol.
    Malformed(String),
}

impl fmt::Display for ScipError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScipError::Truncated(what) => write!(f, "truncated SCIP block: {what}"),
            ScipError::Checksum { line, expected, found } => write!(
                f,
                "SCIP checksum mismatch on line {line} of the block: expected {:?}, found {:?}",
                *expected as char, *found as char
            ),
            ScipError::Status { command, status } => write!(f, "sensor answered {command:?} with status {status:?}"),
            ScipError::Malformed(what) => write!(f, "malformed SCIP block: {what}"),
        }
    }
}

impl std::error::Error for ScipError {}

/// The SCIP checksum of a line's content.
pub fn checksum(bytes: &[u8]) -> u8 {
    (bytes.iter().fold(0u8, |s, &b| s.wrapping_add(b)) & 0x3f) + 0x30
}

/// Decodes SCIP's character encoding (6 bits per character, offset 0x30), most significant first.
pub fn decode(chars: &[u8]) -> Result<u32, ScipError> {
    if chars.len() > 5 {
        return Err(ScipError::Malformed(format!("a {}-character value", chars.len())));
    }
    chars.iter().try_fold(0u32, |v, &c| match c.checked_sub(0x30) {
        Some(d) if d < 64 => Ok((v << 6) | d as u32),
        _ => Err(ScipError::Malformed(format!("byte 0x{c:02x} is not a SCIP-encoded character"))),
    })
}

/// One response block: the echo, the status and the data lines (checksums removed and checked).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Block {
    /// The command as echoed.
    pub echo: String,
    /// The two status characters ("00" ok, "99" a scan of a continuous measurement).
    pub status: String,
    /// Data lines without their checksum character.
    pub lines: Vec<Vec<u8>>,
}

impl Block {
    /// Parses a block: `bytes` holds its lines each ending in LF (a CR before it is tolerated),
    /// the closing empty line included or not.
    pub fn parse(bytes: &[u8]) -> Result<Block, ScipError> {
        if bytes.len() > MAX_BLOCK {
            return Err(ScipError::Malformed(format!("block of {} bytes (limit {MAX_BLOCK})", bytes.len())));
        }
        let mut lines = bytes.split(|&b| b == b'\n').map(|l| l.strip_suffix(b"\r").unwrap_or(l));
        let echo = lines.next().filter(|l| !l.is_empty()).ok_or_else(|| ScipError::Truncated("no echo line".into()))?;
        let echo = String::from_utf8(echo.to_vec()).map_err(|_| ScipError::Malformed("echo line is not text".into()))?;
        let status = lines.next().filter(|l| !l.is_empty()).ok_or_else(|| ScipError::Truncated(format!("no status after {echo:?}")))?;
        let status = match status {
            // SCIP 1.1-style one-character status, and a status without checksum from old firmware.
            [a, b] => [*a, *b].to_vec(),
            [a, b, sum] => {
                let expected = checksum(&[*a, *b]);
                if *sum != expected {
                    return Err(ScipError::Checksum { line: 1, expected, found: *sum });
                }
                [*a, *b].to_vec()
            }
            other => return Err(ScipError::Malformed(format!("status line of {} bytes", other.len()))),
        };
        let status = String::from_utf8(status).map_err(|_| ScipError::Malformed("status is not text".into()))?;
        let parameters = ["PP", "VV", "II"].iter().any(|c| echo.starts_with(c));
        let mut data = Vec::new();
        for (i, line) in lines.enumerate() {
            if line.is_empty() {
                break;
            }
            let (content, sum) = line.split_at(line.len() - 1);
            let expected = checksum(content);
            // Parameter lines (`PP`, `VV`, `II`: "KEY:value;") sum the part before the `;` as
            // the specification says, some firmware sums it too; scan data is checked strictly.
            let without_semicolon = if parameters { content.strip_suffix(b";").map(checksum) } else { None };
            if sum[0] != expected && Some(sum[0]) != without_semicolon {
                return Err(ScipError::Checksum { line: i + 2, expected, found: sum[0] });
            }
            data.push(content.to_vec());
        }
        Ok(Block { echo, status, lines: data })
    }

    /// Refuses a status not in `ok`.
    pub fn expect_status(&self, ok: &[&str]) -> Result<(), ScipError> {
        if ok.contains(&self.status.as_str()) {
            Ok(())
        } else {
            Err(ScipError::Status { command: self.echo.clone(), status: self.status.clone() })
        }
    }
}

/// The sensor's parameters (`PP`).
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    /// `MODL`: the model string.
    pub model: String,
    /// `DMIN`, `DMAX`: valid ranges, mm; smaller values are error codes.
    pub dmin_mm: u32,
    pub dmax_mm: u32,
    /// `ARES`: steps per full turn.
    pub ares: u32,
    /// `AMIN`, `AMAX`: first and last measurable step; `AFRT`: the step straight ahead.
    pub amin: u32,
    pub amax: u32,
    pub afrt: u32,
    /// `SCAN`: motor speed, rpm (one scan per turn).
    pub scan_rpm: u32,
}

impl Params {
    /// Reads a `PP` block.
    pub fn from_block(block: &Block) -> Result<Params, ScipError> {
        block.expect_status(&["00"])?;
        let field = |key: &str| -> Result<String, ScipError> {
            block
                .lines
                .iter()
                .filter_map(|l| std::str::from_utf8(l).ok())
                .find_map(|l| l.strip_prefix(key).and_then(|v| v.strip_prefix(':')))
                .map(|v| v.trim_end_matches(';').to_string())
                .ok_or_else(|| ScipError::Malformed(format!("PP answer has no {key}")))
        };
        let number = |key: &str| -> Result<u32, ScipError> {
            let v = field(key)?;
            v.trim().parse().map_err(|_| ScipError::Malformed(format!("PP {key}:{v} is not a number")))
        };
        let p = Params {
            model: field("MODL").unwrap_or_default(),
            dmin_mm: number("DMIN")?,
            dmax_mm: number("DMAX")?,
            ares: number("ARES")?,
            amin: number("AMIN")?,
            amax: number("AMAX")?,
            afrt: number("AFRT")?,
            scan_rpm: number("SCAN")?,
        };
        p.validate()?;
        Ok(p)
    }

    fn validate(&self) -> Result<(), ScipError> {
        let bad = |why: String| Err(ScipError::Malformed(format!("PP parameters {why}")));
        if self.ares == 0 || self.ares > MAX_STEPS {
            return bad(format!("ARES {} (need 1..={MAX_STEPS})", self.ares));
        }
        if self.amin >= self.amax || self.amax >= self.ares || self.afrt >= self.ares {
            return bad(format!("AMIN {} AMAX {} AFRT {} for ARES {}", self.amin, self.amax, self.afrt, self.ares));
        }
        if self.dmax_mm <= self.dmin_mm {
            return bad(format!("DMIN {} >= DMAX {}", self.dmin_mm, self.dmax_mm));
        }
        if self.scan_rpm == 0 {
            return bad("SCAN 0 rpm".into());
        }
        Ok(())
    }

    /// The model, or "Hokuyo" when the sensor did not name it.
    pub fn display_name(&self) -> &str {
        if self.model.is_empty() { "Hokuyo" } else { &self.model }
    }

    /// Steps from `AMIN` to `AMAX`: the beams of a full-range scan.
    pub fn steps(&self) -> u32 {
        self.amax - self.amin + 1
    }

    /// Angle between steps, radians (steps turn counter-clockwise, seen from above).
    pub fn angle_increment(&self) -> f64 {
        std::f64::consts::TAU / self.ares as f64
    }

    /// Angle of `AMIN` (the rightmost beam, DROW's beam 0), radians from straight ahead.
    pub fn angle_min(&self) -> f64 {
        (self.amin as f64 - self.afrt as f64) * self.angle_increment()
    }

    /// Scans per second.
    pub fn rate_hz(&self) -> f64 {
        self.scan_rpm as f64 / 60.0
    }

    /// The command that streams full-range scans of 3-character ranges without end.
    pub fn md_command(&self) -> String {
        format!("MD{:04}{:04}00000\n", self.amin, self.amax)
    }
}

/// One scan of a continuous `MD` measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct MdScan {
    /// The sensor's clock, ms, 24 bits (wraps after 4.66 h).
    pub timestamp_ms: u32,
    /// Ranges per step, mm, as sent (values below `DMIN` are error codes).
    pub ranges_mm: Vec<u32>,
}

impl MdScan {
    /// Reads a scan block of `MD` with `steps` ranges.
    pub fn from_block(block: &Block, steps: usize) -> Result<MdScan, ScipError> {
        if !block.echo.starts_with("MD") {
            return Err(ScipError::Malformed(format!("expected a scan (MD...), got {:?}", block.echo)));
        }
        block.expect_status(&["99"])?;
        let (stamp, data) = block.lines.split_first().ok_or_else(|| ScipError::Truncated("scan without timestamp".into()))?;
        if stamp.len() != 4 {
            return Err(ScipError::Malformed(format!("timestamp of {} characters", stamp.len())));
        }
        let timestamp_ms = decode(stamp)?;
        let joined: Vec<u8> = data.concat();
        if joined.len() != steps * 3 {
            return Err(ScipError::Truncated(format!("{} range characters for {steps} steps (need {})", joined.len(), steps * 3)));
        }
        let ranges_mm = joined.chunks_exact(3).map(decode).collect::<Result<_, _>>()?;
        Ok(MdScan { timestamp_ms, ranges_mm })
    }
}

/// The DROW convention for a range: metres, and `no_return` for a SCIP error code (below
/// `DMIN`) or a value beyond `DMAX`.
pub fn range_m(mm: u32, params: &Params, no_return: f32) -> f32 {
    if mm < params.dmin_mm || mm > params.dmax_mm {
        no_return
    } else {
        mm as f32 * 1e-3
    }
}

/// Splits a byte stream into blocks at empty lines (LF LF): feed bytes, take whole blocks.
#[derive(Clone, Debug, Default)]
pub struct BlockSplitter {
    buf: Vec<u8>,
}

impl BlockSplitter {
    /// Appends received bytes.
    pub fn feed(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete block (without its closing empty line), if one is buffered; an error
    /// (and the buffer dropped) if more than [`MAX_BLOCK`] bytes came without one.
    pub fn next_block(&mut self) -> Result<Option<Vec<u8>>, ScipError> {
        // A block ends at an empty line; CRs before the LFs are tolerated.
        let mut line_start = 0;
        for i in 0..self.buf.len() {
            if self.buf[i] != b'\n' {
                continue;
            }
            let line = &self.buf[line_start..i];
            let empty = line.is_empty() || line == b"\r";
            if empty && line_start > 0 {
                let block = self.buf[..line_start].to_vec();
                self.buf.drain(..=i);
                return Ok(Some(block));
            }
            if empty {
                // A stray empty line before a block (after a reconnect): skip it.
                self.buf.drain(..=i);
                return self.next_block();
            }
            line_start = i + 1;
        }
        if self.buf.len() > MAX_BLOCK {
            let n = self.buf.len();
            self.buf.clear();
            return Err(ScipError::Malformed(format!("{n} bytes without the empty line that ends a block")));
        }
        Ok(None)
    }

    /// Forgets what is buffered (after a reconnect).
    pub fn clear(&mut self) {
        self.buf.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(content: &str) -> String {
        format!("{content}{}\n", checksum(content.as_bytes()) as char)
    }

    /// The encoding examples of the SCIP 2.0 specification: "1Dh" is 5432, "CB" is 1234.
    #[test]
    fn decoding_matches_the_specification_examples() {
        assert_eq!(decode(b"1Dh").unwrap(), 5432);
        assert_eq!(decode(b"CB").unwrap(), 1234);
        assert_eq!(checksum(b"00"), b'P');
        assert_eq!(checksum(b"99"), b'b');
        assert!(decode(b"\x10").is_err());
    }

    fn pp_block() -> String {
        let mut b = String::from("PP\n00P\n");
        for kv in ["MODL:UST-10LX(Hokuyo Automatic Co.,Ltd.)", "DMIN:20", "DMAX:30000", "ARES:1440", "AMIN:0", "AMAX:1080", "AFRT:540", "SCAN:2400"] {
            // The specification's parameter lines: the checksum covers the part before ';'.
            b.push_str(&format!("{kv};{}\n", checksum(kv.as_bytes()) as char));
        }
        b + "\n"
    }

    #[test]
    fn parameters_map_onto_the_scan_geometry() {
        let p = Params::from_block(&Block::parse(pp_block().as_bytes()).unwrap()).unwrap();
        assert_eq!((p.steps(), p.dmax_mm, p.rate_hz()), (1081, 30000, 40.0));
        assert!((p.angle_min() + 135f64.to_radians()).abs() < 1e-12, "AMIN is 135 degrees right of AFRT");
        assert!((p.angle_increment() - 0.25f64.to_radians()).abs() < 1e-12);
        assert_eq!(p.md_command(), "MD0000108000000\n");
        let missing = pp_block().replace("SCAN:2400", "SCNX:2400");
        let e = Block::parse(missing.as_bytes()).and_then(|b| Params::from_block(&b));
        assert!(matches!(e, Err(ScipError::Checksum { .. }) | Err(ScipError::Malformed(_))), "{e:?}");
    }

    #[test]
    fn a_scan_split_across_lines_decodes_and_a_flipped_byte_is_a_checksum_error() {
        let ranges: Vec<u32> = (0..30).map(|i| 1000 + 37 * i).collect();
        let enc: String = ranges.iter().flat_map(|&r| [(r >> 12) & 63, (r >> 6) & 63, r & 63]).map(|d| (d as u8 + 0x30) as char).collect();
        let mut block = String::from("MD0000002900000\n99b\n");
        block += &line("0;ab");
        for chunk in enc.as_bytes().chunks(64) {
            block += &line(std::str::from_utf8(chunk).unwrap());
        }
        let b = Block::parse(block.as_bytes()).unwrap();
        let scan = MdScan::from_block(&b, 30).unwrap();
        assert_eq!(scan.ranges_mm, ranges);
        assert_eq!(scan.timestamp_ms, decode(b"0;ab").unwrap());
        assert!(matches!(MdScan::from_block(&b, 31), Err(ScipError::Truncated(_))));
        let mut bad = block.into_bytes();
        let i = bad.len() - 10;
        bad[i] = if bad[i] == b'0' { b'1' } else { b'0' };
        assert!(matches!(Block::parse(&bad), Err(ScipError::Checksum { .. })));
    }

    #[test]
    fn the_splitter_finds_blocks_across_reads_and_bounds_garbage() {
        let mut s = BlockSplitter::default();
        s.feed(b"QT\n00P\n");
        assert_eq!(s.next_block().unwrap(), None);
        s.feed(b"\nPP\n00");
        assert_eq!(s.next_block().unwrap().as_deref(), Some(&b"QT\n00P\n"[..]));
        assert_eq!(s.next_block().unwrap(), None);
        s.feed(&vec![b'x'; MAX_BLOCK + 1]);
        assert!(s.next_block().is_err());
        assert_eq!(s.next_block().unwrap(), None, "the garbage was dropped");
    }
}
