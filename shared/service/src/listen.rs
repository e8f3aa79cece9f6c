//! Subscribing to a set's results from outside it: the scans and detections of a scanner prefix
//! and the tracks of its tracker's prefix (the profiler's collectors: one thread per topic, so a
//! slow topic holds back no other). The viewer, `drow record` and the ROS 2 bridge listen so.

use crate::profile::{spawn_collectors, Collectors, Observation};
use crossbeam::channel::{Receiver, Select};
use drow_core::error::Result;
use drow_ipc::contract::{Mode, Stage};
use std::time::{Duration, Instant};

/// What to listen to.
#[derive(Clone, Debug)]
pub struct Sources {
    /// The scanner's prefix (`drow/<prefix>/scans`, `.../detections`).
    pub prefix: String,
    /// The tracker's prefix (`drow/<tracks_prefix>/tracks`); the scanner's in a one-scanner set.
    pub tracks_prefix: String,
    /// The set's mode.
    pub mode: Mode,
}

/// The subscriptions, until [`Listener::stop`].
pub struct Listener {
    collectors: Vec<Collectors>,
    receivers: Vec<Receiver<Observation>>,
    stages: Vec<Stage>,
}

impl Listener {
    /// Subscribes to the scans, detections and tracks of `sources`.
    pub fn start(sources: &Sources) -> Result<Self> {
        Self::start_with(sources, &[Stage::ScanIngest, Stage::VotingPublisher])
    }

    /// Subscribes to `scanner_topics` of the scanner's prefix (published by those stages) and to
    /// the tracks of `sources`.
    pub fn start_with(sources: &Sources, scanner_topics: &[Stage]) -> Result<Self> {
        let mut groups = vec![(sources.prefix.as_str(), scanner_topics.to_vec())];
        if sources.tracks_prefix == sources.prefix {
            groups[0].1.push(Stage::Tracker);
        } else {
            groups.push((sources.tracks_prefix.as_str(), vec![Stage::Tracker]));
        }
        let (mut collectors, mut receivers) = (Vec::new(), Vec::new());
        let all = groups.iter().flat_map(|g| g.1.iter().copied()).collect();
        for (prefix, stages) in groups {
            let (c, rx) = spawn_collectors(prefix, sources.mode, &stages)?;
            collectors.push(c);
            receivers.push(rx);
        }
        Ok(Listener { collectors, receivers, stages: all })
    }

    /// The next observation of any topic, if one comes within `timeout`.
    pub fn next(&self, timeout: Duration) -> Option<Observation> {
        let mut select = Select::new();
        for rx in &self.receivers {
            select.recv(rx);
        }
        let op = select.select_timeout(timeout).ok()?;
        let index = op.index();
        op.recv(&self.receivers[index]).ok()
    }

    /// Hands every observation to `sink` until `stop` says so (checked at least every 50 ms).
    pub fn pump(&self, sink: impl FnMut(&Observation), stop: impl Fn() -> bool) {
        self.pump_for(sink, None, false, stop);
    }

    /// Hands every observation to `sink` for `duration` (or until `stop`); with `until_end`, only
    /// until every topic listened to has ended its stream (a lossless replay's end). True if
    /// that end came.
    pub fn pump_for(&self, mut sink: impl FnMut(&Observation), duration: Option<Duration>, until_end: bool, stop: impl Fn() -> bool) -> bool {
        let end = duration.map(|d| Instant::now() + d);
        let mut ended = std::collections::HashSet::new();
        while !stop() && end.is_none_or(|e| Instant::now() < e) {
            let Some(obs) = self.next(Duration::from_millis(50)) else { continue };
            if obs.header.is_end_of_stream() {
                ended.insert(obs.stage);
                if until_end && self.stages.iter().all(|s| ended.contains(s)) {
                    return true;
                }
            }
            sink(&obs);
        }
        false
    }

    /// Ends the subscriptions, reporting the first error a collector hit.
    pub fn stop(self) -> Result<()> {
        let mut first = Ok(());
        for c in self.collectors {
            let r = c.stop();
            if first.is_ok() {
                first = r;
            }
        }
        first
    }
}

/// The options every outside listener shares: what to listen to and where the scanner sits.
#[derive(Clone, Debug, clap::Args)]
pub struct ListenArgs {
    /// The scanner's service prefix (drow/<prefix>/scans, .../detections).
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// The tracker's prefix [default: the scanner's].
    #[arg(long)]
    pub tracks_prefix: Option<String>,
    /// The set's mode (realtime or lossless); opening the other is refused.
    #[arg(long, default_value = "realtime")]
    pub mode: Mode,
    /// Where the scanner sits on the robot (base_link), X,Y,YAW in metres and radians, for the
    /// transforms [default: 0,0,0].
    #[arg(long, value_name = "X,Y,YAW", value_parser = crate::stages::tracking::parse_mount)]
    pub mount: Option<drow_core::pose::Pose>,
}

impl ListenArgs {
    /// The topics to listen to.
    pub fn sources(&self) -> Sources {
        Sources { prefix: self.prefix.clone(), tracks_prefix: self.tracks_prefix.clone().unwrap_or_else(|| self.prefix.clone()), mode: self.mode }
    }

}
