//! A live Hokuyo scanner as a source of `scan-ingest`: SCIP 2.0 ([`drow_io::scip`]) over TCP
//! (UST-10LX/20LX, UTM-30LX-EW; port 10940) or a serial port (URG-04LX, UTM-30LX over USB).
//!
//! **Handshake.** `SCIP2.0` (older firmware boots in SCIP 1.1), `QT` (a sensor still streaming
//! for a previous client stops), `PP` (the parameters become the stream's geometry: steps
//! `AMIN..=AMAX` are the beams, `AMIN` the rightmost, as DROW's beam 0), then `MD` over the whole
//! range without end. Scans are 3-character ranges in mm; error codes (below `DMIN`) and values
//! beyond `DMAX` become DROW's no-return.
//!
//! **Time.** The sensor stamps each scan with its 24-bit millisecond clock. The scan's time is
//! that clock, unwrapped, mapped onto the host's wall clock by the smallest host-minus-sensor
//! offset seen (the least delayed delivery), allowed to creep by 100 ppm for clock drift.
//!
//! **Faults.** A block with a bad checksum or of the wrong length is dropped; a link that fails,
//! closes or goes silent (no scan for [`SILENCE_PERIODS`] periods, at least 1 s) is closed and
//! reopened with back-off (0.2 s doubling to 5 s) until the sensor answers again — a cable pull
//! or a sensor reboot. Every scan the sensor produced but the stream did not get counts as lost
//! ([`ScanSource::lost`]): from the sensor's clock within a connection, from the host's across a
//! reconnection. A sensor that comes back with other parameters (another model plugged in) is an
//! error that no retry heals: the stream's geometry cannot change.

use crate::ingest::{ScanSource, Skipped, SourceScan};
use drow_core::error::{Error, Result};
use drow_core::sensor::NO_RETURN;
use drow_io::scip::{Block, BlockSplitter, MdScan, Params, ScipError};
use drow_ipc::contract::SensorGeometry;
use drow_ipc::transport::{shutdown_requested, sleep_unless_shutdown};
use std::io::{ErrorKind, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Scan periods without a scan after which the link counts as dead.
pub const SILENCE_PERIODS: f64 = 10.0;
/// Longest single blocking read, so that signals are seen promptly.
const READ_SLICE: Duration = Duration::from_millis(100);
/// How long a command's answer may take.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);
const BACKOFF_FIRST: Duration = Duration::from_millis(200);
const BACKOFF_MAX: Duration = Duration::from_secs(5);
/// Clock drift allowed between the sensor and the host, s/s.
const DRIFT: f64 = 1e-4;

/// Where the scanner is.
#[derive(Clone, Debug, PartialEq)]
pub enum Link {
    /// `HOST:PORT` of an Ethernet model.
    Tcp(String),
    /// A serial device (USB models enumerate as `/dev/ttyACM0`); the baud rate matters only
    /// for RS-232 models.
    Serial { path: PathBuf, baud: u32 },
}

impl std::fmt::Display for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Link::Tcp(a) => write!(f, "tcp {a}"),
            Link::Serial { path, baud } => write!(f, "serial {} at {baud} baud", path.display()),
        }
    }
}

trait Port: Read + Write + Send {}
impl<T: Read + Write + Send> Port for T {}

/// Why the link is down; `Fatal` cannot heal by reconnecting.
enum LinkError {
    Retry(String),
    Fatal(Error),
}

impl From<std::io::Error> for LinkError {
    fn from(e: std::io::Error) -> Self {
        LinkError::Retry(e.to_string())
    }
}

/// The live source.
pub struct HokuyoSource {
    link: Link,
    port: Option<Box<dyn Port>>,
    splitter: BlockSplitter,
    params: Params,
    geometry: SensorGeometry,
    clock: SensorClock,
    lost: u64,
    seq: u64,
    /// Host time of the last scan delivered, and whether it came on the current connection.
    last_scan: Option<(Instant, bool)>,
    corrupt: u64,
}

impl HokuyoSource {
    /// Connects and starts the measurement; retries with back-off until the sensor answers (a
    /// robot's PC may boot before its scanner) or a shutdown is requested.
    pub fn open(link: Link) -> Result<Self> {
        let (port, splitter, params) = connect_retrying(&link, None, BACKOFF_FIRST)?;
        let geometry = geometry(&params);
        tracing::info!(
            "{link}: {} ({} steps over {:.1} degrees, {:.1} Hz, {}..{} mm)",
            params.display_name(),
            params.steps(),
            geometry.fov_rad.to_degrees(),
            params.rate_hz(),
            params.dmin_mm,
            params.dmax_mm
        );
        Ok(HokuyoSource {
            link,
            port: Some(port),
            splitter,
            params,
            geometry,
            clock: SensorClock::default(),
            lost: 0,
            seq: 0,
            last_scan: None,
            corrupt: 0,
        })
    }

    /// The sensor's parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    fn period_s(&self) -> f64 {
        1.0 / self.params.rate_hz()
    }

    /// Reads blocks until a good scan; `Err(Retry)` when the link is down.
    fn read_scan(&mut self) -> std::result::Result<MdScan, LinkError> {
        let silence = Duration::from_secs_f64((SILENCE_PERIODS * self.period_s()).max(1.0));
        let deadline = Instant::now() + silence;
        let steps = self.params.steps() as usize;
        loop {
            let port = self.port.as_mut().ok_or_else(|| LinkError::Retry("not connected".into()))?;
            let block = match read_block(port.as_mut(), &mut self.splitter, deadline) {
                Ok(b) => b,
                Err(ReadError::Shutdown) => return Err(LinkError::Fatal(Error::Shutdown)),
                Err(ReadError::Link(why)) => return Err(LinkError::Retry(why)),
                Err(ReadError::Scip(e)) => {
                    self.note_corrupt(&e);
                    continue;
                }
            };
            match Block::parse(&block).and_then(|b| MdScan::from_block(&b, steps)) {
                Ok(scan) => return Ok(scan),
                Err(e) => self.note_corrupt(&e),
            }
        }
    }

    /// A corrupt block is dropped (the scan counts as lost through the gap in the sensor's
    /// clock); the first few are logged, then every hundredth.
    fn note_corrupt(&mut self, e: &ScipError) {
        self.corrupt += 1;
        if self.corrupt <= 5 || self.corrupt % 100 == 0 {
            tracing::warn!("{}: dropped a scan ({} so far): {e}", self.link, self.corrupt);
        }
    }

    /// Closes the link and reconnects with back-off; the sensor must come back with the same
    /// parameters.
    fn reconnect(&mut self, why: &str) -> Result<()> {
        self.port = None;
        self.splitter.clear();
        tracing::warn!("{}: link lost ({why}); reconnecting", self.link);
        // A link that just failed is given the first back-off step before it is tried again.
        if !sleep_unless_shutdown(BACKOFF_FIRST) {
            return Err(Error::Shutdown);
        }
        let (port, splitter, _) = connect_retrying(&self.link, Some(&self.params), BACKOFF_FIRST * 2)?;
        tracing::info!("{}: reconnected", self.link);
        self.port = Some(port);
        self.splitter = splitter;
        // The sensor may have rebooted: its clock starts over.
        self.clock = SensorClock::default();
        if let Some((_, current)) = self.last_scan.as_mut() {
            *current = false;
        }
        Ok(())
    }
}

impl ScanSource for HokuyoSource {
    fn describe(&self) -> String {
        format!("{} on {} ({} beams, {:.1} Hz)", self.params.display_name(), self.link, self.params.steps(), self.params.rate_hz())
    }

    fn next_scan(&mut self) -> Result<Option<std::result::Result<SourceScan, Skipped>>> {
        loop {
            if shutdown_requested() {
                return Err(Error::Shutdown);
            }
            let scan = match self.read_scan() {
                Ok(s) => s,
                Err(LinkError::Fatal(e)) => return Err(e),
                Err(LinkError::Retry(why)) => {
                    self.reconnect(&why)?;
                    continue;
                }
            };
            let now = Instant::now();
            let wall_s = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
            let (sensor_s, sensor_gap_s) = self.clock.observe(scan.timestamp_ms);
            let gap_s = match self.last_scan {
                Some((_, true)) => sensor_gap_s,
                Some((at, false)) => Some((now - at).as_secs_f64()),
                None => None,
            };
            if let Some(gap) = gap_s {
                let missed = (gap / self.period_s()).round() - 1.0;
                if missed >= 1.0 {
                    self.lost = self.lost.saturating_add(missed as u64);
                }
            }
            self.last_scan = Some((now, true));
            let time_s = self.clock.to_host(sensor_s, wall_s);
            let ranges = scan.ranges_mm.iter().map(|&mm| drow_io::scip::range_m(mm, &self.params, NO_RETURN)).collect();
            self.seq += 1;
            return Ok(Some(Ok(SourceScan { seq: self.seq - 1, time_s, stamp_ns: None, ranges, geometry: self.geometry, odom: None })));
        }
    }

    fn rewind(&mut self) -> Result<()> {
        Err(Error::Invalid(format!("{}: a live scanner cannot start over", self.link)))
    }

    fn lost(&self) -> u64 {
        self.lost
    }
}

/// The stream geometry of a full-range scan.
fn geometry(p: &Params) -> SensorGeometry {
    let n = p.steps() as usize;
    let mut g = SensorGeometry::centred(n, (n - 1) as f64 * p.angle_increment(), p.rate_hz(), p.dmax_mm as f64 * 1e-3);
    g.angle_min = p.angle_min();
    g
}

/// The sensor's 24-bit millisecond clock, unwrapped, and its offset to the host's wall clock.
#[derive(Clone, Debug, Default)]
struct SensorClock {
    last_raw: Option<u32>,
    unwrapped_ms: u64,
    /// Smallest host-minus-sensor offset seen (s), and the sensor time it was last updated at.
    offset: Option<(f64, f64)>,
}

impl SensorClock {
    /// Sensor seconds of a raw stamp, and the sensor time since the previous stamp.
    fn observe(&mut self, raw: u32) -> (f64, Option<f64>) {
        let gap = self.last_raw.map(|last| {
            let d = raw.wrapping_sub(last) & 0x00ff_ffff;
            self.unwrapped_ms += d as u64;
            d as f64 * 1e-3
        });
        if self.last_raw.is_none() {
            self.unwrapped_ms = raw as u64;
        }
        self.last_raw = Some(raw);
        (self.unwrapped_ms as f64 * 1e-3, gap)
    }

    /// The host wall-clock time of sensor time `sensor_s`, received at `wall_s`.
    fn to_host(&mut self, sensor_s: f64, wall_s: f64) -> f64 {
        let sample = wall_s - sensor_s;
        let offset = match self.offset {
            None => sample,
            Some((o, at)) => (o + DRIFT * (sensor_s - at).max(0.0)).min(sample),
        };
        self.offset = Some((offset, sensor_s));
        sensor_s + offset
    }
}

enum ReadError {
    Link(String),
    Scip(ScipError),
    Shutdown,
}

/// The next block from the port, or why there is none by `deadline`.
fn read_block(port: &mut dyn Port, splitter: &mut BlockSplitter, deadline: Instant) -> std::result::Result<Vec<u8>, ReadError> {
    let mut buf = [0u8; 4096];
    loop {
        match splitter.next_block() {
            Ok(Some(b)) => return Ok(b),
            Ok(None) => {}
            Err(e) => return Err(ReadError::Scip(e)),
        }
        if shutdown_requested() {
            return Err(ReadError::Shutdown);
        }
        if Instant::now() >= deadline {
            return Err(ReadError::Link("no data from the sensor".into()));
        }
        match port.read(&mut buf) {
            Ok(0) => return Err(ReadError::Link("the sensor closed the connection".into())),
            Ok(n) => splitter.feed(&buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
            Err(e) => return Err(ReadError::Link(e.to_string())),
        }
    }
}

/// Sends `command` and returns its answer, skipping the scans still streaming before it.
fn command(port: &mut dyn Port, splitter: &mut BlockSplitter, command: &str) -> std::result::Result<Block, LinkError> {
    port.write_all(command.as_bytes())?;
    port.flush()?;
    let echo = command.trim_end();
    let deadline = Instant::now() + ANSWER_TIMEOUT;
    loop {
        let raw = match read_block(port, splitter, deadline) {
            Ok(b) => b,
            Err(ReadError::Shutdown) => return Err(LinkError::Fatal(Error::Shutdown)),
            Err(ReadError::Link(why)) => return Err(LinkError::Retry(format!("no answer to {echo}: {why}"))),
            Err(ReadError::Scip(_)) => continue,
        };
        match Block::parse(&raw) {
            Ok(b) if b.echo == echo => return Ok(b),
            // A scan of an earlier measurement, or a corrupt block: not the answer.
            _ => continue,
        }
    }
}

fn open_port(link: &Link) -> std::result::Result<Box<dyn Port>, LinkError> {
    match link {
        Link::Tcp(address) => {
            let addrs: Vec<_> = address
                .to_socket_addrs()
                .map_err(|e| LinkError::Fatal(Error::Invalid(format!("hokuyo address {address:?}: {e} (expected HOST:PORT)"))))?
                .collect();
            let mut last = None;
            for a in &addrs {
                match TcpStream::connect_timeout(a, ANSWER_TIMEOUT) {
                    Ok(s) => {
                        s.set_read_timeout(Some(READ_SLICE))?;
                        s.set_nodelay(true)?;
                        return Ok(Box::new(s));
                    }
                    Err(e) => last = Some(e),
                }
            }
            Err(LinkError::Retry(format!("cannot connect: {}", last.map_or("no address".into(), |e| e.to_string()))))
        }
        Link::Serial { path, baud } => {
            let path_str = path.to_string_lossy();
            let port = serialport::new(path_str.as_ref(), *baud)
                .timeout(READ_SLICE)
                .open_native()
                .map_err(|e| LinkError::Retry(format!("cannot open {}: {e}", path.display())))?;
            Ok(Box::new(port))
        }
    }
}

/// [`connect`] until it succeeds, a fatal error or a shutdown: after each failure it logs and
/// waits `backoff`, which doubles up to [`BACKOFF_MAX`].
fn connect_retrying(link: &Link, expected: Option<&Params>, mut backoff: Duration) -> Result<(Box<dyn Port>, BlockSplitter, Params)> {
    loop {
        match connect(link, expected) {
            Ok(connected) => return Ok(connected),
            Err(LinkError::Fatal(e)) => return Err(e),
            Err(LinkError::Retry(why)) => {
                tracing::warn!("{link}: {why}; retrying in {:.1} s", backoff.as_secs_f64());
                if !sleep_unless_shutdown(backoff) {
                    return Err(Error::Shutdown);
                }
                backoff = (backoff * 2).min(BACKOFF_MAX);
            }
        }
    }
}

/// Opens the link and runs the handshake; `expected` are the parameters of the stream so far.
fn connect(link: &Link, expected: Option<&Params>) -> std::result::Result<(Box<dyn Port>, BlockSplitter, Params), LinkError> {
    let mut port = open_port(link)?;
    let mut splitter = BlockSplitter::default();
    // "0E": already in SCIP 2.0 — both are fine; so is an old sensor that answers nothing useful.
    let _ = command(port.as_mut(), &mut splitter, "SCIP2.0\n")?;
    let qt = command(port.as_mut(), &mut splitter, "QT\n")?;
    qt.expect_status(&["00"]).map_err(|e| LinkError::Retry(e.to_string()))?;
    let pp = command(port.as_mut(), &mut splitter, "PP\n")?;
    let params = Params::from_block(&pp).map_err(|e| LinkError::Fatal(Error::Invalid(format!("{link}: {e}"))))?;
    if let Some(old) = expected {
        if old != &params {
            return Err(LinkError::Fatal(Error::Invalid(format!(
                "{link}: the sensor came back with other parameters ({} steps {}..{} of {}, {} rpm; the stream has {} steps {}..{} of {}, {} rpm): restart scan-ingest for another sensor",
                params.steps(), params.amin, params.amax, params.ares, params.scan_rpm,
                old.steps(), old.amin, old.amax, old.ares, old.scan_rpm
            ))));
        }
    }
    let md = command(port.as_mut(), &mut splitter, &params.md_command())?;
    md.expect_status(&["00"]).map_err(|e| LinkError::Fatal(Error::Invalid(format!("{link}: {e}"))))?;
    Ok((port, splitter, params))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sensor_clock_unwraps_and_follows_the_least_delayed_delivery() {
        let mut c = SensorClock::default();
        let (t0, gap) = c.observe(0x00ff_ffe0);
        assert_eq!(gap, None);
        let (t1, gap) = c.observe(0x0000_0010);
        assert!((gap.unwrap() - 0.048).abs() < 1e-9, "the 24-bit clock wrapped: 48 ms later");
        assert!((t1 - t0 - 0.048).abs() < 1e-9);
        // Delivered 30 ms late, then 5 ms late: the host time follows the earlier delivery.
        assert!((c.to_host(10.0, 1000.030) - 1000.030).abs() < 1e-9);
        assert!((c.to_host(10.1, 1000.105) - 1000.105).abs() < 1e-9);
        let late = c.to_host(10.2, 1000.300);
        assert!((late - 1000.205).abs() < 1e-4, "a late delivery keeps the earlier offset (plus the drift allowance): {late}");
    }
}
