//! `drow demo`: the whole service set on the live simulator and the shipped model, through the
//! launcher — no sensor, dataset or arguments needed. Prints one line per frame with the confident
//! persons' ROS x/y and the confirmed tracks (identity, position, speed) and, at the end, the
//! latency table (per stage and end to end), throughput and drops. `--all` shows every detection
//! and tentative track too.

use anyhow::Context;
use drow_core::model::resolve_model_path;
use drow_ipc::contract::{Mode, Stage};
use drow_ipc::logging::print_line;
use drow_ipc::transport::shutdown_requested;
use drow_service::launch::LaunchConfig;
use drow_service::profile::{spawn_collectors, Profiler};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The embedded service set (`config/demo.toml`).
const DEMO_CONFIG: &str = include_str!("../../../config/demo.toml");

#[derive(clap::Args)]
pub struct Args {
    /// How long to run, seconds from the first scan (Ctrl-C ends early).
    #[arg(long, default_value_t = 15.0)]
    duration: f64,
    /// Model instead of config/demo.toml's (the shipped drow3-lf-t5-int8, screened by
    /// drow3-t1-w25-int8 at 0.01); it runs with its own screen, if any, unless --screen is given.
    #[arg(long, value_name = "M.onnx")]
    model: Option<String>,
    /// Screening network of the model, for the inference worker: `M.onnx,MIN_FG` (a file or a
    /// shipped name), `off` (every beam through the model), or `model` (the model's own).
    #[arg(long, value_name = "M.onnx,MIN_FG|off", value_parser = parse_screen)]
    screen: Option<String>,
    /// ONNX Runtime threads of the inference worker (default: config/demo.toml's).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
    threads: Option<u16>,
    /// World preset of the simulator (care-home-aisle, office, open-hall).
    #[arg(long)]
    world: Option<String>,
    /// Show every detection (any class, any confidence) and the tentative tracks too, not only
    /// the detections that reach the model's operating thresholds and the confirmed tracks.
    #[arg(long)]
    all: bool,
    #[command(flatten)]
    cpu_latency: drow_service::launch::CpuLatencyArgs,
    /// Directory of the service binaries (default: next to this `drow`).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Also show it live: the viewer's Foxglove WebSocket server (--ws) and `drow view`'s page
    /// (--page), whose URL is printed.
    #[arg(long)]
    view: bool,
    /// With --view: the WebSocket server's address.
    #[arg(long, value_name = "HOST:PORT", default_value = drow_view::sinks::DEFAULT_WS, requires = "view")]
    ws: String,
    /// With --view: where to serve the page.
    #[arg(long, value_name = "HOST:PORT", default_value = "127.0.0.1:8080", requires = "view")]
    page: String,
}

/// `--screen` checked here, so that a malformed one is a usage error, not a failed service.
fn parse_screen(text: &str) -> Result<String, String> {
    text.parse::<drow_core::gate::ScreenChoice>().map(|_| text.to_string())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.duration.is_finite() && args.duration > 0.0, "--duration {}: need seconds > 0", args.duration);
    let mut config = LaunchConfig::from_toml(DEMO_CONFIG, Path::new("config/demo.toml (embedded)"))?;
    config.prefix = format!("demo-{}", std::process::id());
    if let Some(w) = &args.world {
        config.source.world = Some(w.clone());
    }
    if let Some(threads) = args.threads {
        config.threads = threads.into();
    }
    args.cpu_latency.apply(&mut config);
    // The config's screen is for its model: another model runs with its own unless --screen says.
    match (&args.screen, &args.model) {
        (Some(screen), _) => config.screen = screen.clone(),
        (None, Some(_)) => config.screen = "model".to_string(),
        (None, None) => {}
    }
    // The demo's model is the one config/demo.toml names, found among the shipped models by its
    // name so the demo runs from any directory.
    let shipped = config.model.as_deref().and_then(Path::file_stem).and_then(|s| s.to_str()).map(str::to_owned);
    let name = args.model.clone().or(shipped).context("config/demo.toml (embedded) names no model")?;
    let model = resolve_model_path(&name);
    let with_model = model.exists();
    if with_model {
        config.model = Some(model.clone());
    } else {
        // Without a model the demo still shows the live transport: the simulator's scans only.
        eprintln!(
            "drow demo: model {} not found (the trained models are committed under models/; or pass --model); \
             running the scan stage alone — no detections",
            model.display()
        );
        config.stages.retain(|s| s.binary == "scan-ingest");
    }
    let plans = super::set::prepare(&config, Path::new("config/demo.toml"), args.bin_dir.clone())?;
    let topics: &[Stage] = if with_model { &Stage::PIPELINE } else { &[Stage::ScanIngest] };
    let (collectors, rx) = spawn_collectors(&config.prefix, Mode::Realtime, topics)?;
    let mut viewer = match args.view {
        true => {
            let listen = drow_service::listen::ListenArgs { prefix: config.prefix.clone(), tracks_prefix: None, mode: Mode::Realtime, mount: None };
            Some(super::view::Viewer::start(&listen, &args.ws, &args.page)?)
        }
        false => None,
    };
    let set = super::set::start(plans, &config)?;
    // A closed stdout (`drow demo | head`) ends the demo as its end time would: the services
    // are stopped and the command succeeds.
    let mut reader_gone = !print_line(&format!(
        "drow demo: simulator ({}, {}) -> {} on drow/{}/*, for {:.0} s",
        config.source.world.as_deref().unwrap_or("care-home-aisle"),
        config.sensor,
        if with_model { model.display().to_string() } else { "no model".into() },
        config.prefix,
        args.duration
    ));
    if let Some(v) = &viewer {
        reader_gone = reader_gone || !print_line(&format!("drow demo: view it at {} (Foxglove: open connection {})", v.page.url, v.ws_url));
    }
    let mut profiler = Profiler::new(false);
    let mut lines = FrameLines::default();
    // The duration runs from the first scan: the source starts once the set is ready (a model
    // loaded), which takes up to the config's ready timeout.
    let duration = Duration::from_secs_f64(args.duration);
    let mut end = Instant::now() + config.timeouts().ready + duration;
    let mut first_frame = true;
    while !reader_gone && Instant::now() < end && !shutdown_requested() && !set.is_finished() {
        let Ok(obs) = rx.recv_timeout(Duration::from_millis(50)) else { continue };
        if std::mem::take(&mut first_frame) {
            end = Instant::now() + duration;
        }
        profiler.observe(&obs);
        if let Some(v) = &mut viewer {
            v.bridge.log(&obs);
        }
        let h = &obs.header;
        if h.is_end_of_stream() {
            continue;
        }
        let (seq, part) = match obs.stage {
            Stage::VotingPublisher => (h.seq, Part::Detections(detections_line(&obs, &args))),
            Stage::Tracker => {
                let e2e = h.latency_to(Stage::Tracker).map_or(0.0, |ns| ns as f64 * 1e-6);
                (h.seq, Part::Tracks(format!("{}  [{e2e:.0} ms]", tracks_text(&obs.tracks, args.all))))
            }
            Stage::ScanIngest if !with_model && h.frame % 10 == 0 => {
                reader_gone = !print_line(&format!("frame {:>4} seq {:>4}  scan of {} beams", h.frame, h.seq, h.sensor.n_beams));
                continue;
            }
            _ => continue,
        };
        for line in lines.add(seq, part) {
            reader_gone = reader_gone || !print_line(&line);
        }
    }
    let summary = set.finish("demo")?;
    collectors.stop()?;
    if let Some(v) = viewer {
        v.stop();
    }
    print_line(&format!("\n{}", profiler.report().to_string().trim_end()));
    for (label, restarts, _) in &summary.processes {
        if *restarts > 0 {
            print_line(&format!("{label}: restarted {restarts} time(s)"));
        }
    }
    Ok(())
}

/// A frame's detections: those the voting publisher flagged as reaching the model's operating
/// thresholds (every detection with `--all`), with their class, ROS x/y and class probability.
fn detections_line(obs: &drow_service::profile::Observation, args: &Args) -> String {
    let h = &obs.header;
    let shown: Vec<String> = obs
        .detections
        .iter()
        .filter(|d| args.all || d.above_threshold())
        .map(|d| format!("{} ({:+.2}, {:+.2}) {:.2}", CLASS_NAMES[d.class as usize % 4], d.x_ros, d.y_ros, d.probs[d.class as usize % 4]))
        .collect();
    let shown = if shown.is_empty() { "-".into() } else { shown.join(" ") };
    let what = if args.all { "all" } else { "above the model's thresholds" };
    format!("frame {:>4} seq {:>4}  {:>3} detections, {what} (class ROS x, y m, p): {shown}", h.frame, h.seq, obs.detections.len())
}

/// One half of a frame's printed line.
enum Part {
    Detections(String),
    Tracks(String),
}

/// Joins each frame's detections and tracks (they arrive from two collector threads, in either
/// order) into one line; a half whose other half has not come within a few frames (a busy or
/// restarting tracker) is printed alone.
#[derive(Default)]
struct FrameLines {
    detections: std::collections::BTreeMap<u64, String>,
    tracks: std::collections::BTreeMap<u64, String>,
}

impl FrameLines {
    /// Halves older than this many pending frames are printed alone.
    const WAIT: usize = 3;

    fn add(&mut self, seq: u64, part: Part) -> Vec<String> {
        let mut out = Vec::new();
        match part {
            Part::Detections(d) => match self.tracks.remove(&seq) {
                Some(t) => out.push(format!("{d}; {t}")),
                None => drop(self.detections.insert(seq, d)),
            },
            Part::Tracks(t) => match self.detections.remove(&seq) {
                Some(d) => out.push(format!("{d}; {t}")),
                None => drop(self.tracks.insert(seq, t)),
            },
        }
        while self.detections.len() > Self::WAIT {
            out.push(self.detections.pop_first().expect("non-empty").1);
        }
        while self.tracks.len() > Self::WAIT {
            let (seq, t) = self.tracks.pop_first().expect("non-empty");
            out.push(format!("seq {seq:>4}; {t}"));
        }
        out
    }
}

/// Class names by index, as the contract numbers them.
const CLASS_NAMES: [&str; 4] = ["background", "wheelchair", "walker", "person"];

/// The confirmed tracks (and the tentative ones with `all`): identity, class, sensor-frame
/// position and speed.
fn tracks_text(tracks: &[drow_ipc::contract::TrackedObject], all: bool) -> String {
    let shown: Vec<String> = tracks
        .iter()
        .filter(|t| all || t.is_confirmed())
        .map(|t| {
            let speed = (t.vx * t.vx + t.vy * t.vy).sqrt();
            let mark = if t.is_confirmed() { "" } else { "?" };
            format!("#{}{mark} {} ({:+.2}, {:+.2}) {speed:.1} m/s", t.id, CLASS_NAMES[t.class as usize % 4], t.x, t.y)
        })
        .collect();
    format!("tracks: {}", if shown.is_empty() { "-".into() } else { shown.join(", ") })
}
