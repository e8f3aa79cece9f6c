//! Exactly-once delivery of a lossless replay while middle stages crash and are restarted
//! (`scan-ingest --exactly-once`; issue 25).
//!
//! A lossless pipeline never drops a sample, but a stage killed with SIGKILL takes the frames
//! it held (its input queue, the frame it was working on) with it. So the source keeps every
//! frame until it sees the voting publisher's detections of it on the `detections` topic (the
//! voting publisher publishes in frame order, so detections of frame `f` say that every frame
//! before `f` is done too). It keeps at most [`WINDOW`] frames unpublished; when none of them
//! is published for a while ([`Window::stall_after`], plus the time the pipeline needs for what
//! it was just sent again: the launcher is restarting a stage), it
//! sends them again, flagged [`flags::RESENT`], preceded by the [`CONTEXT`] frames before them,
//! flagged [`flags::CONTEXT`], so that a restarted cutout builder has its scan history back.
//! Every stage treats a re-sent frame as any other; the voting publisher publishes a frame only
//! once. A frame that is still not published after [`GIVE_UP_AFTER`] re-sends (a stage refuses
//! it every time) is given up, logged, and sent as context from then on, so that the voting
//! publisher moves past it.
//!
//! [`WINDOW`] is the lossless subscriber buffer: the source's subscription to `detections` then
//! never holds more unread detections than it has room for, so the voting publisher cannot
//! block on the source while the source blocks on the pipeline.

use drow_core::cutout::MAX_TIME_STEPS;
use drow_core::error::Result;
use drow_ipc::contract::{flags, Detections, FrameHeader, Scans};
use drow_ipc::transport::{Input, Next, Output, StageNode, LOSSLESS_BUFFER};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Most frames sent and not yet published.
pub const WINDOW: usize = LOSSLESS_BUFFER;
/// Published frames sent again ahead of a re-send: the longest scan history a cutout builder
/// may need.
pub const CONTEXT: usize = MAX_TIME_STEPS - 1;
/// Re-sends of the same oldest frame without any progress before it is given up.
pub const GIVE_UP_AFTER: u32 = 5;
/// Shortest silence of the voting publisher taken for a lost frame.
const MIN_STALL: Duration = Duration::from_secs(4);
/// A stall is this many times the usual time between two published frames.
const STALL_FACTOR: u32 = 4;

/// The bookkeeping of the frames kept for re-sending (no I/O: [`Resender`] does that).
#[derive(Debug)]
pub struct Window {
    /// Frames from `published - CONTEXT` on, oldest first.
    kept: VecDeque<(FrameHeader, Vec<f32>)>,
    /// Every frame below this one is published (or given up).
    published: u64,
    /// When the last frame was published (or re-sent), for the interval.
    last_progress: Instant,
    /// Unpublished frames after this instant mean a stall.
    deadline: Instant,
    /// Smoothed time between two published frames.
    interval: Option<Duration>,
    /// Re-sends since the last progress.
    rounds: u32,
    /// Re-sends done.
    pub resends: u64,
    /// Frames given up.
    pub given_up: u64,
}

impl Window {
    /// An empty window at `now`.
    pub fn new(now: Instant) -> Self {
        Window { kept: VecDeque::new(), published: 0, last_progress: now, deadline: now + MIN_STALL, interval: None, rounds: 0, resends: 0, given_up: 0 }
    }

    /// Frames sent and not yet published.
    pub fn unpublished(&self) -> usize {
        self.kept.iter().filter(|(h, _)| h.frame >= self.published).count()
    }

    /// Keeps a frame just sent.
    pub fn sent(&mut self, header: &FrameHeader, ranges: &[f32], now: Instant) {
        if self.unpublished() == 0 {
            // The silence before the first frame (or a slow source) is not the pipeline's.
            self.last_progress = now;
            self.deadline = now + self.stall_after();
        }
        self.kept.push_back((*header, ranges.to_vec()));
    }

    /// The voting publisher published `frame` at `now`.
    pub fn published(&mut self, frame: u64, now: Instant) {
        if frame < self.published {
            return;
        }
        let dt = now.saturating_duration_since(self.last_progress);
        // 1/4 smoothing: follows a slower model within a few frames.
        self.interval = Some(self.interval.map_or(dt, |i| (i * 3 + dt) / 4));
        self.published = frame + 1;
        self.last_progress = now;
        self.deadline = now + self.stall_after();
        self.rounds = 0;
        self.forget_old();
    }

    /// Drops what no re-send needs any more.
    fn forget_old(&mut self) {
        let oldest = self.published.saturating_sub(CONTEXT as u64);
        while self.kept.front().is_some_and(|(h, _)| h.frame < oldest) {
            self.kept.pop_front();
        }
    }

    /// How long the voting publisher may stay silent with frames unpublished.
    pub fn stall_after(&self) -> Duration {
        self.interval.map_or(MIN_STALL, |i| (i * STALL_FACTOR).max(MIN_STALL))
    }

    /// True if frames are unpublished and nothing was published for [`Window::stall_after`]
    /// (after a re-send: plus the time the pipeline needs for what was sent again).
    pub fn stalled(&self, now: Instant) -> bool {
        self.unpublished() > 0 && now > self.deadline
    }

    /// A re-send of `frames` unpublished frames ended at `now`: the pipeline first works
    /// through them (some may be published already and come out as nothing), and only then is
    /// silence a stall again.
    pub fn resent(&mut self, frames: usize, now: Instant) {
        self.last_progress = now;
        self.deadline = now + self.stall_after() + self.interval.unwrap_or(Duration::ZERO) * frames as u32;
    }

    /// What to send again at `now`, in order: the context (flagged [`flags::CONTEXT`]) and the
    /// unpublished frames ([`flags::RESENT`]). After [`GIVE_UP_AFTER`] rounds without progress
    /// the oldest unpublished frame is given up (and travels as context).
    pub fn resend(&mut self, now: Instant) -> Vec<(FrameHeader, &[f32])> {
        self.rounds += 1;
        self.resends += 1;
        if self.rounds > GIVE_UP_AFTER {
            if let Some((h, _)) = self.kept.iter().find(|(h, _)| h.frame >= self.published) {
                tracing::error!(
                    "frame {} (seq {}) was not published after {GIVE_UP_AFTER} re-sends (a stage refuses it?); giving it up",
                    h.frame,
                    h.seq
                );
                self.published = h.frame + 1;
                self.given_up += 1;
                self.rounds = 0;
            }
        }
        self.resent(self.unpublished(), now);
        let published = self.published;
        self.kept
            .iter()
            .map(|(h, ranges)| {
                let mut h = *h;
                h.flags |= if h.frame < published { flags::CONTEXT } else { flags::RESENT };
                (h, ranges.as_slice())
            })
            .collect()
    }
}

/// The source's side of exactly-once delivery: the window, fed by its subscription to the
/// `detections` topic of its own stream.
pub struct Resender {
    acks: Input<Detections>,
    stream_id: u64,
    window: Window,
    /// The voting publisher ended the stream.
    ended: bool,
}

/// Longest wait for the voting publisher's end of the stream after the source's.
const END_WAIT: Duration = Duration::from_secs(60);

/// Longest single wait for detections while the window is full.
const POLL: Duration = Duration::from_millis(50);

impl Resender {
    /// Subscribes to `detections` on `node`'s prefix for the stream `stream_id`.
    pub fn new(node: &StageNode, stream_id: u64) -> Result<Self> {
        Ok(Resender { acks: node.input::<Detections>()?, stream_id, window: Window::new(Instant::now()), ended: false })
    }

    /// The bookkeeping so far.
    pub fn window(&self) -> &Window {
        &self.window
    }

    /// Reads the detections that arrived within `timeout`.
    fn read_acks(&mut self, timeout: Duration) -> Result<()> {
        let mut wait = timeout;
        loop {
            match self.acks.next(wait)? {
                Next::Frame(f) => {
                    let h = f.header();
                    if h.stream_id == self.stream_id && !h.is_replayed() {
                        self.window.published(h.frame, Instant::now());
                    }
                }
                Next::EndOfStream(h) => self.ended |= h.stream_id == self.stream_id,
                Next::Timeout => return Ok(()),
                Next::Shutdown => return Err(drow_core::Error::Shutdown),
            }
            wait = Duration::ZERO;
        }
    }

    /// Sends the kept frames again if the pipeline stalled.
    fn resend_if_stalled(&mut self, output: &mut Output<Scans>) -> Result<()> {
        let now = Instant::now();
        if !self.window.stalled(now) {
            return Ok(());
        }
        let silent = now.saturating_duration_since(self.window.last_progress);
        let batch = self.window.resend(now);
        let unpublished = batch.iter().filter(|(h, _)| h.flags & flags::RESENT != 0).count();
        tracing::warn!(
            "nothing published for {silent:?} (a stage restarted?): sending {unpublished} unpublished frame(s) again, after {} of context",
            batch.len() - unpublished
        );
        for (header, ranges) in batch {
            output.publish_slice(&header, ranges)?;
        }
        self.window.resent(unpublished, Instant::now());
        Ok(())
    }

    /// Before a new frame: reads the detections so far, and waits (re-sending when stalled)
    /// while [`WINDOW`] frames are unpublished.
    pub fn make_room(&mut self, output: &mut Output<Scans>) -> Result<()> {
        self.read_acks(Duration::ZERO)?;
        while self.window.unpublished() >= WINDOW {
            self.read_acks(POLL)?;
            self.resend_if_stalled(output)?;
        }
        Ok(())
    }

    /// Keeps a frame just sent.
    pub fn sent(&mut self, header: &FrameHeader, ranges: &[f32]) {
        self.window.sent(header, ranges, Instant::now());
    }

    /// After the last frame: waits (re-sending when stalled) until every frame is published.
    pub fn finish(&mut self, output: &mut Output<Scans>) -> Result<()> {
        while self.window.unpublished() > 0 {
            self.read_acks(POLL)?;
            self.resend_if_stalled(output)?;
        }
        Ok(())
    }

    /// After the end-of-stream marker: stays subscribed until the voting publisher has passed it
    /// on (a lossless publisher waits for all the subscribers it was started with, this one
    /// included), at most [`END_WAIT`].
    pub fn await_end(&mut self) -> Result<()> {
        let deadline = Instant::now() + END_WAIT;
        while !self.ended {
            if Instant::now() >= deadline {
                tracing::warn!("the voting publisher did not end the stream within {END_WAIT:?} of the source");
                break;
            }
            self.read_acks(POLL)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use drow_core::sensor::SensorProfile;
    use drow_ipc::contract::SensorGeometry;

    fn header(frame: u64) -> FrameHeader {
        FrameHeader::new(7, frame, 100 + frame, 0, SensorGeometry::from_profile(&SensorProfile::drow_s300()))
    }

    #[test]
    fn published_frames_leave_the_window_and_a_stall_resends_context_then_the_rest() {
        let t0 = Instant::now();
        let mut w = Window::new(t0);
        for f in 0..70 {
            w.sent(&header(f), &[f as f32], t0 + Duration::from_millis(100 * f));
            w.published(f, t0 + Duration::from_millis(100 * (f + 1)));
        }
        let t = t0 + Duration::from_secs(7);
        for f in 70..73 {
            w.sent(&header(f), &[f as f32], t);
        }
        assert_eq!(w.unpublished(), 3);
        assert_eq!(w.stall_after(), MIN_STALL, "fast frames: the floor");
        assert!(!w.stalled(t + Duration::from_secs(3)));
        assert!(w.stalled(t + Duration::from_secs(5)));
        let batch = w.resend(t + Duration::from_secs(5));
        assert_eq!(batch.len(), CONTEXT + 3, "the history a cutout builder needs, then the unpublished frames");
        assert_eq!(batch[0].0.frame, 70 - CONTEXT as u64);
        for (h, ranges) in &batch {
            let want = if h.frame < 70 { flags::CONTEXT } else { flags::RESENT };
            assert_eq!(h.flags, want, "frame {}", h.frame);
            assert_eq!(ranges[0], h.frame as f32, "the frame's own scan");
        }
        assert!(!w.stalled(t + Duration::from_secs(9)), "a re-send restarts the clock");
        assert!(w.stalled(t + Duration::from_millis(9400)), "4 s, plus 3 x 0.1 s for the frames sent again");
        w.published(72, t + Duration::from_secs(6));
        assert_eq!(w.unpublished(), 0, "detections of frame 72 say 70 and 71 are done too");
        assert_eq!((w.resends, w.given_up), (1, 0));
    }

    #[test]
    fn a_slow_model_stretches_the_stall_and_a_frame_refused_every_time_is_given_up() {
        let t0 = Instant::now();
        let mut w = Window::new(t0);
        for f in 0..4 {
            w.sent(&header(f), &[0.0], t0 + Duration::from_secs(2 * f));
            w.published(f, t0 + Duration::from_secs(2 * (f + 1)));
        }
        assert_eq!(w.stall_after(), Duration::from_secs(8), "4 x the 2 s between detections");
        w.sent(&header(4), &[0.0], t0 + Duration::from_secs(8));
        w.sent(&header(5), &[0.0], t0 + Duration::from_secs(8));
        let mut now = t0 + Duration::from_secs(20);
        for round in 1..=GIVE_UP_AFTER {
            assert!(w.resend(now).iter().any(|(h, _)| h.frame == 4 && h.flags == flags::RESENT), "round {round}");
            now += Duration::from_secs(10);
        }
        let batch: Vec<(u64, u32)> = w.resend(now).iter().map(|(h, _)| (h.frame, h.flags)).collect();
        assert_eq!(w.given_up, 1);
        assert!(batch.contains(&(4, flags::CONTEXT)), "given up: context from now on");
        assert!(batch.contains(&(5, flags::RESENT)));
        assert_eq!(w.unpublished(), 1);
        w.published(3, now);
        assert_eq!(w.unpublished(), 1, "an old detection changes nothing");
    }
}
