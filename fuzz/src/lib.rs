//! The bodies of the fuzz targets, one function per parser of outside data. Each
//! `fuzz_targets/<name>.rs` calls the function of that name; the stable replay suite
//! (`tests/fuzz_corpus/main.rs`) includes this file with `#[path]` and runs every corpus file
//! through the same functions, so a fuzz run and its replay execute the same code.
//!
//! A body parses the bytes the way the project reads that kind of file or sample, then does
//! with the result what its first consumer does (voting grid, tracker update, launch plan,
//! drop accounting, ...) and asserts what the parser promises. A parse error is fine; a panic,
//! a hang or an absurd allocation is a finding.
//!
//! This file must compile both inside the fuzz crate and as a module of the test crate: it
//! names only `drow_core`, `drow_io`, `drow_ipc`, `drow_service` and `std`.

use std::path::Path;
use std::sync::OnceLock;

use drow_core::dataset::{interpolate_pose, parse_labels, parse_odom, parse_scans};
use drow_core::sensor::{is_no_return, SensorProfile, MAX_BEAMS, NO_RETURN};

/// Every target's name and body, for the replay (`corpus/<name>/`).
pub const TARGETS: &[(&str, fn(&[u8]))] = &[
    ("dataset_scans", dataset_scans),
    ("dataset_labels", dataset_labels),
    ("dataset_odom", dataset_odom),
    ("sensor_json", sensor_json),
    ("sensor_toml", sensor_toml),
    ("rosbag", rosbag),
    ("onnx_metadata", onnx_metadata),
    ("model_meta_json", model_meta_json),
    ("voting_toml", voting_toml),
    ("tracker_toml", tracker_toml),
    ("launch_toml", launch_toml),
    ("frame_header", frame_header),
    ("scip", scip),
    ("rosbag2", rosbag2),
    ("recording", recording),
];

fn s300() -> &'static SensorProfile {
    static S300: OnceLock<SensorProfile> = OnceLock::new();
    S300.get_or_init(SensorProfile::drow_s300)
}

/// What every consumer of a profile relies on.
fn check_profile(p: &SensorProfile) {
    assert!((2..=MAX_BEAMS).contains(&p.n_beams), "validated beam count {}", p.n_beams);
    assert!(p.fov_deg > 0.0 && p.fov_deg <= 360.0 && p.rate_hz > 0.0);
    let angles = p.beam_angles();
    assert_eq!(angles.len(), p.n_beams);
    let _ = drow_ipc::contract::SensorGeometry::from_profile(p);
}

/// A `.csv` of scans, read with the S300's 450 beams and with the beam count of its first
/// line (so that short hand-made inputs reach every check).
pub fn dataset_scans(data: &[u8]) {
    let first = data.split(|&b| b == b'\n').next().unwrap_or_default();
    let fields = first.iter().filter(|&&b| b == b',').count() + 1;
    let mut own = s300().clone();
    own.n_beams = fields.saturating_sub(2).clamp(2, MAX_BEAMS);
    for sensor in [s300(), &own] {
        let Ok(scans) = parse_scans(data, Path::new("fuzz.csv"), sensor) else { continue };
        assert!(!scans.is_empty());
        for w in scans.windows(2) {
            assert!(w[0].seq < w[1].seq, "seq increases");
        }
        for s in &scans {
            assert_eq!(s.ranges.len(), sensor.n_beams);
            assert!(s.ranges.iter().all(|&r| r == NO_RETURN || !is_no_return(r)), "ranges are returns or the marker");
        }
    }
}

/// A `.wp/.wc/.wa` label file.
pub fn dataset_labels(data: &[u8]) {
    let Ok(rows) = parse_labels(data, Path::new("fuzz.wp")) else { return };
    for (_, objs) in rows {
        assert!(objs.iter().all(|(r, phi)| r.is_finite() && phi.is_finite() && *r >= 0.0));
    }
}

/// A `.odom2`, then poses interpolated at and between its samples (what a cutout builder does).
pub fn dataset_odom(data: &[u8]) {
    let Ok(odom) = parse_odom(data, Path::new("fuzz.odom2")) else { return };
    assert!(odom.windows(2).all(|w| w[0].time <= w[1].time), "time never goes back");
    let mut times: Vec<f64> = odom.iter().map(|o| o.time).collect();
    times.extend(odom.windows(2).map(|w| 0.5 * w[0].time + 0.5 * w[1].time));
    times.extend([f64::NEG_INFINITY, f64::INFINITY, f64::NAN, 0.0]);
    for t in times.into_iter().take(64) {
        let _ = interpolate_pose(&odom, t);
    }
}

/// A sequence's `.sensor.json`.
pub fn sensor_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(p) = SensorProfile::parse_sensor_json(text, Path::new("fuzz.sensor.json")) {
        check_profile(&p);
    }
}

/// A sensor profile TOML (`config/sensors/*.toml`, `--sensor FILE`).
pub fn sensor_toml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(p) = SensorProfile::from_toml(text, Path::new("fuzz.toml")) {
        check_profile(&p);
    }
}

/// A ROS1 bag: every message read (streaming, as scan-ingest does), then every topic decoded
/// as the message type its connection names, scans converted to the DROW convention.
pub fn rosbag(data: &[u8]) {
    use drow_io::rosbag::{Bag, LaserScan, Odometry, PoseArray, RosMessage};
    let Ok(bag) = Bag::from_bytes(data, "fuzz.bag") else { return };
    let _ = bag.stopped.as_ref().map(ToString::to_string);
    for topic in bag.topics() {
        let Some(c) = bag.connections.values().find(|c| c.topic == topic) else { continue };
        match c.msg_type.as_str() {
            LaserScan::TYPE => {
                if let Ok(scans) = bag.decode::<LaserScan>(&topic) {
                    for s in scans {
                        let ranges = s.msg.to_drow();
                        assert_eq!(ranges.len(), s.msg.ranges.len());
                        let g = s.msg.geometry(10.0);
                        assert_eq!(g.n_beams as usize, ranges.len().min(u32::MAX as usize));
                    }
                }
            }
            Odometry::TYPE => {
                if let Ok(odom) = bag.decode::<Odometry>(&topic) {
                    for o in odom {
                        let _ = o.msg.pose.yaw();
                    }
                }
            }
            PoseArray::TYPE => {
                let _ = bag.decode::<PoseArray>(&topic);
            }
            _ => {}
        }
    }
}

/// An ONNX model's `metadata_props` (read without ONNX Runtime), its `drow` description, and a
/// rewrite of that entry, which must read back as the same entries with the one replaced.
pub fn onnx_metadata(data: &[u8]) {
    use drow_io::onnx_props::{metadata_from_bytes, with_metadata};
    let path = Path::new("fuzz.onnx");
    let Ok(props) = metadata_from_bytes(data, path) else { return };
    if let Some((_, v)) = props.iter().find(|(k, _)| k == drow_core::model::METADATA_KEY) {
        model_meta_json(v.as_bytes());
    }
    let key = drow_core::model::METADATA_KEY;
    let new = with_metadata(data, path, key, Some("{}")).expect("a model that parses can be rewritten");
    let mut expected = Vec::new();
    let mut written = false;
    for (k, v) in props {
        if k == key {
            if !written {
                expected.push((k, "{}".to_string()));
                written = true;
            }
        } else {
            expected.push((k, v));
        }
    }
    if !written {
        expected.push((key.to_string(), "{}".to_string()));
    }
    assert_eq!(metadata_from_bytes(&new, path).expect("the rewrite parses"), expected);
}

/// A model description (`metadata_props["drow"]`), then what the services build from it: the
/// cutout tensor size for an S300 scan and the voting grid.
pub fn model_meta_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(meta) = drow_core::model::ModelMeta::from_json(text, Path::new("fuzz.onnx")) else { return };
    let _ = meta.cutout.len(s300().n_beams);
    let _ = meta.cutout.shape(s300().n_beams);
    let _ = meta.check_cutouts(&drow_core::cutout::CutoutParams::default(), Path::new("fuzz.onnx"));
    vote_once(meta.voting);
}

fn vote_once(params: drow_core::voting::VotingParams) {
    let mut voter = drow_core::voting::Voter::new(params).expect("validated parameters make a voter");
    let probs = [[0.1, 0.2, 0.3, 0.4]; 3];
    let xy = [[0.0, 3.0], [0.05, 3.0], [1e9, -1e9]];
    let _ = voter.vote(&probs, &xy);
}

/// A voting TOML (`config/voting.toml`, `--voting FILE`), then one scan voted with it.
pub fn voting_toml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(p) = drow_core::voting::VotingParams::from_toml(text, Path::new("fuzz.toml")) {
        vote_once(p);
    }
}

/// A tracker TOML (`config/tracker.toml`), then a few tracker updates.
pub fn tracker_toml(data: &[u8]) {
    use drow_core::track::{TrackInput, Tracker, TrackerParams, Viewpoint};
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(p) = TrackerParams::from_toml(text, Path::new("fuzz.toml")) else { return };
    let mut tracker = Tracker::new(p).expect("validated parameters make a tracker");
    let det = |x: f64| TrackInput { x, y: 0.5, probs: [0.1, 0.0, 0.0, 0.9] };
    for (k, t) in [0.0, 0.1, 0.2, 0.15, 5.0, f64::NAN, 5.1].into_iter().enumerate() {
        let view = Viewpoint::at(t, drow_core::pose::pose(0.01 * k as f64, 0.0, 0.0));
        let _ = tracker.update(&view, &[det(2.0 + 0.05 * k as f64), det(4.0)]);
    }
}

/// A launch TOML (`config/launch/*.toml`), then the processes it would start.
pub fn launch_toml(data: &[u8]) {
    use drow_service::launch::{plan, LaunchConfig};
    let Ok(text) = std::str::from_utf8(data) else { return };
    let path = Path::new("fuzz.toml");
    let Ok(config) = LaunchConfig::from_toml(text, path) else { return };
    let Ok(plans) = plan(&config, path, Path::new("/nonexistent-drow-bin")) else { return };
    for p in &plans {
        let _ = p.command_line();
    }
}

/// Contract headers as a consumer reads them from shared memory: the input is a sequence of
/// records `FrameHeader bytes, u64 receive time` followed by a payload of `f32`s. Each header
/// goes through the checks of `Input::next` (version, shape against the payload, drop
/// accounting) and the header's own accessors.
pub fn frame_header(data: &[u8]) {
    use drow_ipc::contract::{split_predictions, FrameHeader, Stage, CONTRACT_VERSION};
    use drow_ipc::transport::{check_header, GapTracker};
    const HEADER: usize = std::mem::size_of::<FrameHeader>();
    const RECORD: usize = HEADER + 8;
    let n_records = (data.len() / RECORD).min(64);
    let (records, rest) = data.split_at(n_records * RECORD);
    let payload: Vec<f32> = rest.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))).collect();
    let mut gaps = GapTracker::default();
    for record in records.chunks_exact(RECORD) {
        // SAFETY: FrameHeader is `#[repr(C)]`, `Copy` and made of integers, floats and byte
        // arrays only, without padding (the contract's layout test), so every bit pattern is a
        // valid value; `read_unaligned` copies it out of the unaligned input, as a consumer
        // reads it from a publisher's shared memory.
        let h: FrameHeader = unsafe { std::ptr::read_unaligned(record.as_ptr().cast::<FrameHeader>()) };
        let rx_ns = u64::from_le_bytes(record[HEADER..].try_into().expect("8 bytes"));
        let _ = check_header("fuzz", &h, CONTRACT_VERSION);
        let _ = check_header("fuzz", &h, h.contract_version);
        gaps.observe(&h, rx_ns);
        let _ = h.is_end_of_stream();
        assert!(h.shape.dims().len() <= 4);
        let expected = h.shape.element_count();
        let _ = payload.len() == expected;
        for n in [h.sensor.n_beams as usize, expected] {
            if let Some((probs, votes)) = split_predictions(&payload, n) {
                assert_eq!((probs.len(), votes.len()), (n * 4, n * 2));
            }
        }
        let _ = h.total_dropped();
        for s in Stage::PIPELINE.into_iter().chain([Stage::External]) {
            let _ = h.latency_to(s);
            let _ = h.stage(s);
        }
        let _ = format!("{:?} {:?}", h.frame_id, h.shape.dims());
        let _ = (h.odom.pose(), h.odom.heading());
    }
    let _ = gaps.stats();
}

/// A byte stream from a Hokuyo scanner (SCIP 2.0), as the live source reads it: split into
/// blocks in reads of varying size, each block parsed, the first `PP` answer taken as the
/// parameters and every later block read as an `MD` scan of that many steps.
pub fn scip(data: &[u8]) {
    use drow_io::scip::{range_m, Block, BlockSplitter, MdScan, Params, MAX_BLOCK};
    let mut splitter = BlockSplitter::default();
    let mut params: Option<Params> = None;
    // The first byte sets the read size, so that blocks straddle reads; the rest is the stream.
    let Some((&size, stream)) = data.split_first() else { return };
    let step = 1 + size as usize;
    for chunk in stream.chunks(step) {
        splitter.feed(chunk);
        while let Ok(Some(raw)) = splitter.next_block() {
            assert!(raw.len() <= MAX_BLOCK + step, "a block of {} bytes got through", raw.len());
            let Ok(block) = Block::parse(&raw) else { continue };
            match &params {
                None => params = Params::from_block(&block).ok(),
                Some(p) => {
                    assert!(p.steps() <= drow_io::scip::MAX_STEPS && p.amin < p.amax && p.dmin_mm < p.dmax_mm);
                    assert!(p.rate_hz() > 0.0 && p.angle_increment() > 0.0 && p.angle_min().is_finite());
                    if let Ok(scan) = MdScan::from_block(&block, p.steps() as usize) {
                        assert_eq!(scan.ranges_mm.len(), p.steps() as usize);
                        assert!(scan.timestamp_ms < 1 << 24);
                        for &mm in &scan.ranges_mm {
                            let r = range_m(mm, p, NO_RETURN);
                            assert!(r.is_finite() && r > 0.0);
                        }
                    }
                }
            }
        }
    }
}

/// A ROS 2 bag's parts: the bytes as one CDR `LaserScan` and one `Odometry` (what a rosbag2
/// message holds), then as an MCAP file whose scans and odometry are decoded and converted as
/// the rosbag2 source does.
pub fn rosbag2(data: &[u8]) {
    use drow_io::rosbag2::{decode_laser_scan, decode_odometry, read_mcap_bytes, Bag2, LASER_SCAN, ODOMETRY};
    let check_scan = |bytes: &[u8]| {
        if let Ok(scan) = decode_laser_scan(bytes, 0) {
            let ranges = scan.to_drow();
            assert_eq!(ranges.len(), scan.ranges.len());
            assert!(ranges.iter().all(|r| r.is_finite()));
            let _ = scan.geometry(10.0);
        }
    };
    check_scan(data);
    if let Ok(o) = decode_odometry(data, 0) {
        let _ = o.pose.yaw();
    }
    let mut bag = Bag2::default();
    if read_mcap_bytes(data, Path::new("fuzz.mcap"), &[LASER_SCAN, ODOMETRY], &mut bag).is_ok() {
        for topic in bag.read.values() {
            for (_, msg) in &topic.messages {
                check_scan(msg);
                let _ = decode_odometry(msg, 0);
            }
        }
    }
}

/// A `drow record` MCAP file, as `scan-ingest --kind mcap`, `drow eval` and `drow detect` read
/// it: its scans (each with its `drow.ScanInfo` record), detections and tracks.
pub fn recording(data: &[u8]) {
    use drow_io::recording::{detections_of, read_bytes, scans_of, tracks_of};
    let path = Path::new("fuzz.mcap");
    let Ok(bag) = read_bytes(data, path) else { return };
    if let Ok(scans) = scans_of(path, &bag, None) {
        for s in &scans.scans {
            assert_eq!(s.ranges.len(), s.info.sensor.n_beams as usize, "ranges as many as the record's beams");
            assert!(s.ranges.iter().all(|r| r.is_finite()), "no NaN or infinity reaches a scan");
        }
    }
    let _ = detections_of(path, &bag, None);
    let _ = tracks_of(path, &bag, None);
}
