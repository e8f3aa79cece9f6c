//! The five services launched together (`drow launch`) over real iceoryx2 shared memory: a
//! lossless replay gives exactly the offline detector's detections and `drow track`'s tracks, in
//! order, with one or two inference replicas, and with static-scene suppression; a killed
//! inference worker is restarted by the launcher while the others run on, the gap counted as
//! drops; a killed tracker is restarted and its consumers see a new stream; SIGKILLs of each
//! middle stage during a lossless replay lose and repeat nothing (exactly-once), and in real time
//! leave counted gaps and no stale or repeated frame.

use crate::common::*;
use drow_core::dataset::Sequence;
use drow_core::detections::{read_json_lines, read_jsonl, Detection};
use drow_core::track::{track_sequence, TrackRecord, TrackerParams};
use drow_core::voting::StaticSceneParams;
use drow_ipc::contract::{DetectionRecord, Detections, FrameHeader, Mode, Stage, TrackedObject, Tracks};
use drow_ipc::transport::{Next, StageNode, TransportOptions};
use drow_runtime::detector::Detector;
use drow_runtime::model::DrowModel;
use drow_runtime::runtime::RuntimeOptions;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Rows of leigh_pos1 replayed: inference takes ~0.2-0.4 s per 768-beam scan on a loaded machine.
pub const ROWS: usize = 20;

/// The first `rows` scans of leigh_pos1 saved as a sequence of the same name under `dir`.
fn leigh_slice(dir: &Path, rows: usize) -> Option<(Sequence, PathBuf)> {
    let leigh = leigh_dir("leigh_slice")?;
    let mut seq = Sequence::load(leigh.join("leigh_pos1"), None).expect("leigh_pos1 loads");
    seq.scans.truncate(rows);
    let last = seq.scans.last().expect("scans").seq;
    seq.labels.retain(|&s, _| s <= last);
    let prefix = dir.join("leigh_pos1");
    seq.save(&prefix).expect("slice saved");
    Some((Sequence::load(&prefix, None).expect("slice loads"), prefix))
}

/// A launch config of the five services, with `replicas` inference workers; the tracker writes
/// its JSON lines to `dir/tracks.jsonl`.
pub fn launch_config(dir: &Path, prefix: &str, mode: Mode, source: &str, voting_args: &str, replicas: usize) -> PathBuf {
    let path = dir.join("pipeline.toml");
    // Lossless: each publisher waits for all its subscribers (scans: cutout builder and voting
    // publisher; cutouts: every replica; detections: the tracker, the test's consumer and
    // scan-ingest, which reads them to know what is published; tracks: the test's consumer)
    // before the first frame.
    // Exactly-once: scan-ingest keeps each frame until the voting publisher published it.
    let (ingest_extra, cutout_extra, voting_extra) = match mode {
        Mode::Lossless => (
            r#", "--min-subscribers", "2", "--exactly-once""#.to_string(),
            format!(r#", "--min-subscribers", "{replicas}""#),
            r#", "--min-subscribers", "3""#.to_string(),
        ),
        Mode::Realtime => (String::new(), String::new(), String::new()),
    };
    let tracks = dir.join("tracks.jsonl");
    std::fs::write(
        &path,
        format!(
            r#"prefix = "{prefix}"
sensor = "hokuyo-leigh"
mode = "{mode}"
model = "{model}"
threads = 1
stop_timeout_ms = 3000
[source]
{source}
[restart]
initial_backoff_ms = 100
max_backoff_ms = 1000
when = "on-failure"
[[stage]]
binary = "scan-ingest"
args = ["{{source}}", "--sensor", "{{sensor}}"{ingest_extra}]
[[stage]]
binary = "cutout-builder"
args = ["--model", "{{model}}"{cutout_extra}]
[[stage]]
binary = "inference-worker"
args = ["--model", "{{model}}", "--threads", "{{threads}}"]
replicas = {replicas}
[[stage]]
binary = "voting-publisher"
args = ["--model", "{{model}}"{voting_extra}{voting_args}]
[[stage]]
binary = "tracker"
args = ["--jsonl", "{tracks}", "--sequence-name", "leigh_pos1"]
"#,
            model = model_path().unwrap().display(),
            tracks = tracks.display()
        ),
    )
    .unwrap();
    path
}

/// What a lossless launched replay of the first [`ROWS`] scans of leigh_pos1 gave, beside
/// `drow detect --all-frames` on the same rows.
pub struct LosslessRun {
    pub prefix: String,
    pub seq: Sequence,
    /// The detections topic as an outside consumer saw it.
    pub frames: Vec<(FrameHeader, Vec<DetectionRecord>)>,
    pub end: Option<FrameHeader>,
    /// The tracks topic, likewise.
    pub track_frames: Vec<(FrameHeader, Vec<TrackedObject>)>,
    pub tracks_end: Option<FrameHeader>,
    /// The tracker's JSON-lines sink.
    pub tracks_jsonl: Vec<TrackRecord>,
    /// The voting publisher's JSON-lines sink.
    pub jsonl: Vec<Detection>,
    /// `drow detect`'s detections.
    pub expected: Vec<Detection>,
    /// The launcher's stdout (the stages' exit summaries).
    pub stdout: String,
}

/// Launches the set losslessly (`replicas` inference workers, `voting_args` added to the voting
/// publisher's, `--static-scene` too with `static_scene`, and so in the offline detector) on the
/// leigh_pos1 slice; `None` where the model or the recording is absent.
pub fn lossless_replay(tag: &str, replicas: usize, voting_args: &str, static_scene: bool) -> Option<LosslessRun> {
    lossless_replay_with(tag, replicas, voting_args, static_scene, ROWS, &mut Chaos::none())
}

/// SIGKILLs of middle stages during a lossless replay: each stage of `victims` once, in that
/// order, the first once `first_after` detection frames were consumed and each next one once
/// the previous victim was restarted and `every` more frames came.
pub struct Chaos {
    victims: Vec<&'static str>,
    first_after: usize,
    every: usize,
    /// Label -> pid of the launched processes, from the launcher's log.
    pids: std::collections::HashMap<String, u32>,
    /// (victim, frames consumed when it was killed, its pid).
    killed: Vec<(&'static str, usize, u32)>,
    /// The launcher's log.
    pub log: Vec<String>,
}

impl Chaos {
    fn none() -> Self {
        Chaos::new(Vec::new(), 0, 0)
    }

    pub fn new(victims: Vec<&'static str>, first_after: usize, every: usize) -> Self {
        Chaos { victims, first_after, every, pids: Default::default(), killed: Vec::new(), log: Vec::new() }
    }

    fn is_none(&self) -> bool {
        self.victims.is_empty()
    }

    /// Reads the launcher's log so far; kills the next victim when its time has come.
    fn step(&mut self, lines: &std::sync::mpsc::Receiver<String>, consumed: usize) {
        for line in lines.try_iter() {
            if let (Some(at), false) = (line.find("started ").filter(|_| line.contains(" (pid ")), line.starts_with('[')) {
                let label = line[at + 8..].split(' ').next().unwrap_or_default().to_string();
                self.pids.insert(label, pid_in(&line));
            }
            self.log.push(line);
        }
        let Some(&victim) = self.victims.get(self.killed.len()) else { return };
        let due = match self.killed.last() {
            None => consumed >= self.first_after,
            // The previous victim is back (a new pid) and frames flowed since.
            Some(&(prev, at, pid)) => self.pids.get(prev).is_some_and(|&p| p != pid) && consumed >= at + self.every,
        };
        if let (true, Some(&pid)) = (due, self.pids.get(victim)) {
            eprintln!("chaos: SIGKILL {victim} (pid {pid}) after {consumed} frames");
            signal(pid, libc::SIGKILL);
            self.killed.push((victim, consumed, pid));
        }
    }
}

/// [`lossless_replay`] of the first `rows` scans, with `chaos` done meanwhile.
pub fn lossless_replay_with(tag: &str, replicas: usize, voting_args: &str, static_scene: bool, rows: usize, chaos: &mut Chaos) -> Option<LosslessRun> {
    let model = model_path()?;
    let dir = tempfile::tempdir().unwrap();
    let (seq, seq_prefix) = leigh_slice(dir.path(), rows)?;
    let prefix = unique_prefix(tag);
    let jsonl = dir.path().join("dets.jsonl");
    let config = launch_config(
        dir.path(),
        &prefix,
        Mode::Lossless,
        &format!("kind = \"sequence\"\npath = \"{}\"\nfast = true", seq_prefix.display()),
        &format!(
            r#", "--jsonl", "{}", "--sequence-name", "leigh_pos1"{voting_args}{}"#,
            jsonl.display(),
            if static_scene { r#", "--static-scene""# } else { "" }
        ),
        replicas,
    );
    // An outside consumer of the detections topic sees every frame, in order, with all stamps.
    let node = StageNode::new(Stage::External, &prefix, TransportOptions::with_mode(Mode::Lossless)).unwrap();
    let mut detections = node.input::<Detections>().unwrap();
    let mut tracks = node.input::<Tracks>().unwrap();
    let mut launcher = Command::new(bin("drow"))
        .args(["launch", "--config", config.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(if chaos.is_none() { Stdio::inherit() } else { Stdio::piped() })
        .spawn()
        .unwrap();
    let stdout = launcher.stdout.take().unwrap();
    let stdout = std::thread::spawn(move || std::io::read_to_string(stdout).unwrap_or_default());
    let log = (!chaos.is_none()).then(|| stderr_lines(&mut launcher));

    // `drow detect --all-frames` on the same rows, meanwhile (the consumer must keep polling:
    // iceoryx2 holds a lossless publisher only for subscribers that are receiving).
    let offline = {
        let seq = seq.clone();
        std::thread::spawn(move || {
            let model = DrowModel::load(&model, &RuntimeOptions { threads: 1, ..Default::default() }).unwrap();
            let mut detector = Detector::new(model, None).unwrap();
            if static_scene {
                detector = detector.with_static_scene(StaticSceneParams::default()).unwrap();
            }
            detector.detect_rows(&seq, &(0..rows).collect::<Vec<_>>()).unwrap()
        })
    };

    // Each kill costs a re-send after 4 s or more of silence (4 x the time per frame, which is
    // seconds on a loaded 2-core machine), the re-sent frames and a model load. Only a hang
    // should reach this.
    let deadline = Instant::now() + Duration::from_secs(60 + 60 * chaos.victims.len() as u64);
    let (mut frames, mut end, mut track_frames, mut tracks_end) = (Vec::new(), None, Vec::new(), None);
    while (end.is_none() || tracks_end.is_none()) && Instant::now() < deadline {
        if let Some(log) = &log {
            chaos.step(log, frames.len());
        }
        match detections.next(Duration::from_millis(20)).unwrap() {
            Next::Frame(f) => frames.push((*f.header(), f.payload().to_vec())),
            Next::EndOfStream(h) => end = Some(h),
            _ => {}
        }
        match tracks.next(Duration::from_millis(20)).unwrap() {
            Next::Frame(f) => track_frames.push((*f.header(), f.payload().to_vec())),
            Next::EndOfStream(h) => tracks_end = Some(h),
            _ => {}
        }
    }
    let expected = offline.join().unwrap();
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(10)).expect("the launched set finishes with the replay");
    if let Some(log) = &log {
        chaos.log.extend(log.try_iter());
    }
    assert!(status.success(), "drow launch failed");
    let jsonl = read_jsonl(&jsonl).unwrap();
    let tracks_jsonl = read_json_lines(&dir.path().join("tracks.jsonl"), "tracks", |_: &TrackRecord| Ok(())).unwrap();
    Some(LosslessRun { prefix, seq, frames, end, track_frames, tracks_end, tracks_jsonl, jsonl, expected, stdout: stdout.join().unwrap() })
}

/// Every frame in order, nothing dropped, every stage stamped, and the detections of the topic
/// and of the JSON-lines sink equal to `drow detect`'s (order and values).
fn assert_same_as_drow_detect(run: &LosslessRun) {
    assert_published_exactly_once(run, false)
}

/// [`assert_same_as_drow_detect`]; `restarted`: stages were killed and restarted, whose own
/// input counters saw the frames their predecessors took as gaps, so only the voting publisher's
/// count (frames given up) must be 0.
fn assert_published_exactly_once(run: &LosslessRun, restarted: bool) {
    let rows = run.seq.scans.len();
    let meta = drow_io::onnx_props::read_model_meta(&model_path().unwrap()).unwrap();
    let thresholds = meta.thresholds.unwrap_or_else(drow_core::model::OperatingThresholds::fallback);
    let end = run.end.expect("end-of-stream reaches the consumer");
    assert_eq!(end.frame, rows as u64);
    assert_eq!(run.frames.len(), rows, "one detections sample per frame");
    for (k, (h, records)) in run.frames.iter().enumerate() {
        assert_eq!((h.frame, h.seq), (k as u64, run.seq.scans[k].seq), "in order");
        assert_eq!(h.flags, 0, "frame {k}: published as itself, not as a re-send");
        if restarted {
            assert_eq!(h.stage(Stage::VotingPublisher).unwrap().dropped, 0, "frame {k}: nothing given up");
        } else {
            assert_eq!(h.total_dropped(), 0, "lossless: nothing dropped anywhere");
        }
        for stage in &Stage::PIPELINE[..Stage::Tracker as usize] {
            let r = h.stage(*stage).unwrap();
            assert!(r.received_ns > 0 && r.published_ns >= r.received_ns, "{stage:?} stamped: {r:?}");
        }
        let of_frame: Vec<&Detection> = run.expected.iter().filter(|d| d.seq == h.seq).collect();
        assert_eq!(records.len(), of_frame.len(), "frame {k}: detection count");
        for (r, d) in records.iter().zip(&of_frame) {
            assert!((r.x as f64 - d.x).abs() < 1e-5 && (r.y as f64 - d.y).abs() < 1e-5, "frame {k}: {r:?} vs {d:?}");
            assert!((r.x_ros - r.y).abs() < 1e-6 && (r.y_ros + r.x).abs() < 1e-6, "ROS frame");
            assert_eq!(r.above_threshold(), thresholds.accepts(&r.probs.map(f64::from)), "flagged by the model's thresholds: {r:?}");
        }
    }
    assert!(!run.expected.is_empty(), "the model detects something on leigh_pos1");
    assert_eq!(run.jsonl.len(), run.expected.len(), "JSON-lines sink: same detections as drow detect");
    for (g, e) in run.jsonl.iter().zip(&run.expected) {
        assert_eq!((g.sequence.as_str(), g.seq, g.votes), (e.sequence.as_str(), e.seq, e.votes));
        assert!((g.x - e.x).abs() < 1e-6 && (g.y - e.y).abs() < 1e-6, "{g:?} vs {e:?}");
        for c in 0..4 {
            assert!((g.probs[c] - e.probs[c]).abs() < 1e-6, "{g:?} vs {e:?}");
        }
    }
}

/// The tracks topic has one update per frame, stamped by every stage, and the tracker's JSON
/// lines equal `drow track` on the offline detections.
fn assert_same_as_drow_track(run: &LosslessRun) {
    let rows = run.seq.scans.len() as u64;
    let end = run.tracks_end.expect("end-of-stream reaches the tracks' consumer");
    assert_eq!(end.frame, rows);
    assert_eq!(run.track_frames.len() as u64, rows, "one tracks sample per frame");
    let stream = run.track_frames[0].0.stream_id;
    for (k, (h, objects)) in run.track_frames.iter().enumerate() {
        assert_eq!((h.frame, h.seq, h.stream_id), (k as u64, run.seq.scans[k].seq, stream), "the tracker's own stream, in order");
        assert_ne!(h.stream_id, run.frames[k].0.stream_id, "a stream of its own, not the scans'");
        for stage in Stage::PIPELINE {
            let r = h.stage(stage).unwrap();
            assert!(r.received_ns > 0 && r.published_ns >= r.received_ns, "{stage:?} stamped: {r:?}");
        }
        let of_frame: Vec<&TrackRecord> = run.tracks_jsonl.iter().filter(|t| t.seq == h.seq).collect();
        assert_eq!(objects.len(), of_frame.len(), "frame {k}: topic and JSON lines hold the same tracks");
        for (o, t) in objects.iter().zip(&of_frame) {
            assert_eq!(o.id, t.id);
            assert!((o.x_odom - t.x_odom).abs() < 1e-9 && (o.x - t.y as f32).abs() < 1e-4 && (o.y + t.x as f32).abs() < 1e-4, "{o:?} vs {t:?}");
        }
    }
    let refs: Vec<&Detection> = run.expected.iter().collect();
    let (offline, _) = track_sequence(&run.seq, &refs, &TrackerParams::default()).unwrap();
    assert!(!offline.is_empty(), "the tracker tracks something on leigh_pos1");
    assert_eq!(run.tracks_jsonl.len(), offline.len(), "JSON-lines sink: the same tracks as drow track");
    for (g, e) in run.tracks_jsonl.iter().zip(&offline) {
        assert_eq!((g.sequence.as_str(), g.seq, g.id, g.state, g.hits), (e.sequence.as_str(), e.seq, e.id, e.state, e.hits));
        for (a, b) in [(g.x, e.x), (g.y, e.y), (g.vx, e.vx), (g.vy, e.vy), (g.score, e.score), (g.age_s, e.age_s)] {
            assert!((a - b).abs() < 1e-5, "{g:?} vs {e:?}");
        }
    }
}

#[test]
fn a_lossless_launched_replay_detects_and_tracks_exactly_what_drow_detect_and_drow_track_do() {
    let Some(run) = lossless_replay("pipeline", 1, "", false) else { return };
    assert_same_as_drow_detect(&run);
    assert_same_as_drow_track(&run);
}

#[test]
fn two_inference_replicas_lossless_detect_exactly_what_drow_detect_does_in_order() {
    let Some(run) = lossless_replay("replicas", 2, "", false) else { return };
    assert_same_as_drow_detect(&run);
    // Each replica inferred its half (the workers' exit summaries, on the launcher's stdout).
    let workers: Vec<&str> = run.stdout.lines().filter(|l| l.starts_with("inference-worker: ")).collect();
    assert_eq!(workers.len(), 2, "{}", run.stdout);
    let half = format!("published {}", ROWS / 2);
    assert!(workers.iter().all(|l| l.contains(&half) && l.contains(&format!("left to other replicas {}", ROWS / 2))), "{workers:#?}");
}

#[test]
fn static_scene_suppression_in_the_voting_publisher_equals_drow_detect_static_scene() {
    let Some(run) = lossless_replay("static", 1, "", true) else { return };
    assert_same_as_drow_detect(&run);
    // It did something: with the 2 s horizon covered after 15 of the 20 scans, the room's
    // furniture lost foreground probability in the last frames, and nothing before.
    let model = DrowModel::load(&model_path().unwrap(), &RuntimeOptions { threads: 1, ..Default::default() }).unwrap();
    let plain = Detector::new(model, None).unwrap().detect_rows(&run.seq, &(0..ROWS).collect::<Vec<_>>()).unwrap();
    assert_eq!(plain.len(), run.jsonl.len(), "suppression scales detections, it does not drop them");
    let horizon_end = run.seq.scans[0].time + StaticSceneParams::default().horizon_s;
    let mut suppressed = 0;
    for (p, s) in plain.iter().zip(&run.jsonl) {
        let time = run.seq.scans.iter().find(|scan| scan.seq == p.seq).unwrap().time;
        if (p.probs[3] - s.probs[3]).abs() > 1e-9 {
            assert!(time >= horizon_end && s.probs[3] < p.probs[3], "{p:?} -> {s:?}");
            suppressed += 1;
        }
    }
    assert!(suppressed > 0, "no detection of the last frames was suppressed");
}

/// Rows of the chaos replay: enough frames for three kills and their restarts (the kills come
/// after about 3, 7 and 11 frames).
const CHAOS_ROWS: usize = 30;

#[test]
fn sigkills_of_the_middle_stages_during_a_lossless_replay_lose_and_duplicate_nothing() {
    // Every middle stage once, in an order that changes from run to run (printed).
    let mut victims = vec!["cutout-builder.0", "inference-worker.0", "voting-publisher.0"];
    let seed = drow_ipc::contract::monotonic_ns();
    for i in (1..victims.len()).rev() {
        victims.swap(i, (seed >> (8 * i)) as usize % (i + 1));
    }
    eprintln!("chaos order (seed {seed}): {victims:?}");
    let mut chaos = Chaos::new(victims.clone(), 3, 4);
    let Some(run) = lossless_replay_with("chaos", 1, "", false, CHAOS_ROWS, &mut chaos) else { return };
    assert_eq!(chaos.killed.len(), 3, "every victim was killed: {:?}\n{:#?}", chaos.killed, chaos.log);
    let restarts: Vec<&String> = chaos.log.iter().filter(|l| l.contains("exited (signal 9); restarting")).collect();
    assert_eq!(restarts.len(), 3, "{restarts:#?}");
    for v in &victims {
        assert!(restarts.iter().any(|l| l.contains(&format!("{v} exited"))), "{v} restarted: {restarts:#?}");
    }
    // The topic and both JSON-lines sinks hold every frame once, equal to the offline tools.
    assert_published_exactly_once(&run, true);
    assert_same_as_drow_track(&run);
    let ingest = run.stdout.lines().find(|l| l.starts_with("scan-ingest: ")).expect("scan-ingest's summary");
    assert!(ingest.contains(&format!("sent {CHAOS_ROWS} frames")) && ingest.contains("given up 0"), "{ingest}");
    assert!(ingest.contains("re-sends"), "what the killed stages held was sent again: {ingest}");
}

#[test]
fn realtime_sigkills_of_the_middle_stages_leave_counted_gaps_and_no_stale_or_repeated_frame() {
    let name = "realtime_sigkills_of_the_middle_stages_leave_counted_gaps_and_no_stale_or_repeated_frame";
    let Some(mut set) = LoopingSet::start(name, "rtchaos", "voting-publisher.0") else { return };
    let node = StageNode::new(Stage::External, &set.prefix, TransportOptions::default()).unwrap();
    let mut detections = node.input::<Detections>().unwrap();
    let mut seen: Vec<FrameHeader> = Vec::new();
    let follow = |detections: &mut drow_ipc::transport::Input<Detections>, n: usize, seen: &mut Vec<FrameHeader>| {
        for _ in 0..n {
            seen.push(next_detections(detections, Duration::from_secs(20)).expect("detections flow"));
        }
    };
    follow(&mut detections, 3, &mut seen);
    for victim in ["cutout-builder.0", "inference-worker.0", "voting-publisher.0"] {
        let mut pid = None;
        for line in set.lines.try_iter() {
            set.log.push(line);
        }
        for line in &set.log {
            if line.contains(&format!("started {victim} (pid ")) {
                pid = Some(pid_in(line));
            }
        }
        let pid = pid.expect("the victim's pid in the launcher's log");
        signal(pid, libc::SIGKILL);
        // Until the restarted victim's frames arrive (the launcher logs its new pid).
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            assert!(Instant::now() < deadline, "{victim} was not restarted: {:#?}", set.log);
            if let Ok(line) = set.lines.recv_timeout(Duration::from_millis(20)) {
                let back = line.contains(&format!("started {victim} (pid "));
                set.log.push(line);
                if back {
                    break;
                }
            }
            if let Some(h) = next_detections(&mut detections, Duration::from_millis(20)) {
                seen.push(h);
            }
        }
        follow(&mut detections, 3, &mut seen);
    }
    let stats = detections.stats();
    let log = set.stop();
    let stream = seen[0].stream_id;
    for w in seen.windows(2) {
        assert_eq!(w[1].stream_id, stream, "scan-ingest was not restarted: one stream");
        assert!(w[1].frame > w[0].frame, "frame {} after frame {}: stale or repeated", w[1].frame, w[0].frame);
        assert_eq!(w[1].flags, 0);
    }
    let gaps: u64 = seen.windows(2).map(|w| w[1].frame - w[0].frame - 1).sum();
    assert!(gaps > 0, "the kills lost frames");
    // The consumer counts every gap as drops (its count also has the frames before it subscribed).
    assert_eq!((stats.dropped, stats.late), (seen[0].frame + gaps, 0), "{stats:?}, gaps {gaps}");
    assert_eq!(stats.received, seen.len() as u64);
    let restarts = log.iter().filter(|l| l.contains("exited (signal 9); restarting")).count();
    assert_eq!(restarts, 3, "{log:#?}");
}

fn pid_in(line: &str) -> u32 {
    let at = line.find("(pid ").expect("pid in line") + 5;
    line[at..].split(')').next().unwrap().parse().expect("pid")
}

/// The next detections header within `timeout`.
fn next_detections(input: &mut drow_ipc::transport::Input<Detections>, timeout: Duration) -> Option<drow_ipc::contract::FrameHeader> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Next::Frame(f) = input.next(Duration::from_millis(50)).unwrap() {
            return Some(*f.header());
        }
    }
    None
}

/// A real-time set of the five services replaying leigh_pos1 in a loop, followed until the
/// launcher started `stage` (e.g. "inference-worker.0"); `None` without the model or the data.
struct LoopingSet {
    _dir: tempfile::TempDir,
    prefix: String,
    launcher: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    /// The launcher's log so far.
    log: Vec<String>,
    /// The pid of `stage`.
    pid: u32,
}

impl LoopingSet {
    fn start(test: &str, tag: &str, stage: &str) -> Option<Self> {
        model_path()?;
        let leigh = leigh_dir(test)?;
        let dir = tempfile::tempdir().unwrap();
        let prefix = unique_prefix(tag);
        let source = format!("kind = \"sequence\"\npath = \"{}\"\nloop = true", leigh.join("leigh_pos1").display());
        let config = launch_config(dir.path(), &prefix, Mode::Realtime, &source, "", 1);
        let mut launcher =
            Command::new(bin("drow")).args(["launch", "--config", config.to_str().unwrap()]).stderr(Stdio::piped()).spawn().unwrap();
        let lines = stderr_lines(&mut launcher);
        let mut log = Vec::new();
        let started = loop {
            let line = lines.recv_timeout(Duration::from_secs(10)).expect("launcher output");
            log.push(line.clone());
            if line.contains(&format!("started {stage} (pid ")) {
                break line;
            }
        };
        Some(LoopingSet { _dir: dir, prefix, launcher, lines, log, pid: pid_in(&started) })
    }

    /// Stops the set (SIGTERM to the launcher, which must exit 0) and returns its whole log.
    fn stop(mut self) -> Vec<String> {
        signal(self.launcher.id(), libc::SIGTERM);
        let status = wait_with_timeout(&mut self.launcher, Duration::from_secs(8)).expect("the launcher stops on SIGTERM");
        assert!(status.success());
        self.log.extend(self.lines.try_iter());
        self.log
    }
}

#[test]
fn a_killed_inference_worker_is_restarted_alone_and_the_gap_is_counted_as_drops() {
    let name = "a_killed_inference_worker_is_restarted_alone_and_the_gap_is_counted_as_drops";
    let Some(set) = LoopingSet::start(name, "kill", "inference-worker.0") else { return };
    let node = StageNode::new(Stage::External, &set.prefix, TransportOptions::default()).unwrap();
    let mut detections = node.input::<Detections>().unwrap();
    let worker = set.pid;
    let mut before = next_detections(&mut detections, Duration::from_secs(15)).expect("detections flow");
    for _ in 0..2 {
        before = next_detections(&mut detections, Duration::from_secs(5)).expect("detections keep flowing");
    }

    let killed_ns = drow_ipc::contract::monotonic_ns();
    signal(worker, libc::SIGKILL);
    let killed_at = Instant::now();
    let after = loop {
        let h = next_detections(&mut detections, Duration::from_secs(15)).expect("detections resume after the restart");
        // A frame the new worker took (the old one took nothing after its death).
        if h.stages[Stage::InferenceWorker as usize].received_ns > killed_ns {
            break h;
        }
        before = h;
    };
    let outage = killed_at.elapsed().as_secs_f64();
    let log = set.stop();

    assert_eq!(after.stream_id, before.stream_id, "scan-ingest was not restarted: same stream");
    let gap = after.frame - before.frame - 1;
    let voting = Stage::VotingPublisher as usize;
    assert_eq!(after.stages[voting].dropped - before.stages[voting].dropped, gap, "every frame of the gap is a counted drop");
    assert!(gap as f64 >= 0.5 * 7.5 * outage.min(1.0), "gap of {gap} frames over {outage:.1} s at 7.5 Hz");
    let restarts: Vec<&String> = log.iter().filter(|l| l.contains("exited") && l.contains("restarting")).collect();
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert!(restarts[0].contains("inference-worker.0 exited (signal 9)"), "{restarts:?}");
    assert_eq!(log.iter().filter(|l| l.contains("started ")).count(), 6, "five starts and one restart: {log:#?}");
}

#[test]
fn a_killed_tracker_is_restarted_and_its_consumers_see_a_new_stream() {
    let name = "a_killed_tracker_is_restarted_and_its_consumers_see_a_new_stream";
    let Some(set) = LoopingSet::start(name, "killtrack", "tracker.0") else { return };
    let node = StageNode::new(Stage::External, &set.prefix, TransportOptions::default()).unwrap();
    let mut tracks = node.input::<Tracks>().unwrap();
    let mut next_update = |timeout: Duration| {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Next::Frame(f) = tracks.next(Duration::from_millis(50)).unwrap() {
                return Some(*f.header());
            }
        }
        None
    };
    let before = next_update(Duration::from_secs(20)).expect("tracks flow");
    signal(set.pid, libc::SIGKILL);
    let after = loop {
        let h = next_update(Duration::from_secs(15)).expect("tracks resume after the restart");
        if h.stream_id != before.stream_id {
            break h;
        }
    };
    let log = set.stop();
    assert!(after.frame < 10, "the restarted tracker counts its updates from 0: {after:?}");
    assert_eq!(tracks.stats().restarts, 1, "the consumer counted the new stream as a restart");
    let restarts: Vec<&String> = log.iter().filter(|l| l.contains("exited") && l.contains("restarting")).collect();
    assert!(restarts.len() == 1 && restarts[0].contains("tracker.0 exited (signal 9)"), "{restarts:?}");
}
