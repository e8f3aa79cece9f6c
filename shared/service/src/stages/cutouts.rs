//! The cutout-builder stage: scans in, temporal cutouts out (paper Sec. IV "Temporal cutouts",
//! built by [`drow_core::cutout::TemporalCutouts`]).
//!
//! The stage keeps the last T scans (and odometry headings) of the current stream and writes
//! each frame's `[N, T, samples]` tensor straight into a loaned shared-memory sample — the
//! tensor is never built anywhere else. A new stream (restarted source) starts a fresh history;
//! a scan whose geometry differs from its stream's first scan is refused and counted.
//!
//! **Lossless mode** gives exactly the offline detector's cutouts, so the history must be the
//! stream's: after a gap (this stage was restarted and its predecessor took the history with it)
//! a frame whose `T - 1` predecessors are missing is not published; a rewind (an exactly-once
//! source re-sending, [`crate::resend`]) starts the history over from the re-sent context frames,
//! which are pushed and passed on as empty markers.

use drow_core::cutout::{CutoutParams, TemporalCutouts};
use drow_core::error::Result;
use drow_ipc::contract::{Cutouts, Mode, Scans, SensorGeometry, Stage, TensorShape};
use drow_ipc::transport::{Input, Output};
use super::{drive_frames, reject, Flow, StageSummary};

/// The history of one stream.
struct StreamHistory {
    stream_id: u64,
    geometry: SensorGeometry,
    cutouts: TemporalCutouts,
    /// Lossless mode: the last frame pushed, and the first of the unbroken run of frames the
    /// history holds since its last reset.
    last: u64,
    since: u64,
}

impl StreamHistory {
    /// Lossless mode: starts the history over at `frame` unless it follows the last one (a
    /// re-send rewinds, a restart leaves a gap).
    fn follow(&mut self, frame: u64) {
        if frame != self.last.wrapping_add(1) {
            self.cutouts.reset();
            self.since = frame;
        }
        self.last = frame;
    }

    /// Lossless mode: true if the history holds what the offline detector's does at `frame`:
    /// the stream from its start, or the `T - 1` frames before it.
    fn complete_at(&self, frame: u64) -> bool {
        self.since == 0 || frame - self.since + 1 >= self.cutouts.params().time_steps as u64
    }
}

/// Runs the stage until a signal (or, in lossless mode, the end of the stream).
pub fn run(input: &mut Input<Scans>, output: &mut Output<Cutouts>, params: &CutoutParams, mode: Mode) -> Result<StageSummary> {
    params.validate()?;
    let mut summary = StageSummary::new(Stage::CutoutBuilder);
    let mut history: Option<StreamHistory> = None;
    let lossless = mode == Mode::Lossless;
    drive_frames(input, output, mode, &mut summary, |frame, output, summary| {
        let h = frame.header();
        let ranges = frame.payload();
        if h.sensor.n_beams as usize != ranges.len() {
            reject(summary, h, &format!("header says {} beams, the scan has {}", h.sensor.n_beams, ranges.len()));
            return Ok(Flow::Continue);
        }
        let fresh = history.as_ref().is_none_or(|s| s.stream_id != h.stream_id);
        if !fresh && history.as_ref().is_some_and(|s| s.geometry != h.sensor) {
            let first = history.as_ref().map(|s| s.geometry.n_beams).unwrap_or_default();
            reject(summary, h, &format!("{} beams, but the stream began with {first} (geometry changed mid-stream)", ranges.len()));
            return Ok(Flow::Continue);
        }
        if fresh {
            let sensor = h.sensor.to_profile(h.frame_id.as_str());
            let cutouts = match TemporalCutouts::new(params, &sensor) {
                Ok(c) => c,
                Err(e) => {
                    reject(summary, h, &e.to_string());
                    return Ok(Flow::Continue);
                }
            };
            tracing::info!(
                "stream {:x}: {} beams over {:.2} deg at {} Hz -> cutouts {:?}",
                h.stream_id,
                h.sensor.n_beams,
                h.sensor.fov_rad.to_degrees(),
                h.sensor.rate_hz,
                cutouts.shape()
            );
            history = Some(StreamHistory { stream_id: h.stream_id, geometry: h.sensor, cutouts, last: h.frame, since: h.frame });
        } else if lossless {
            history.as_mut().expect("not fresh").follow(h.frame);
        }
        let stream = history.as_mut().expect("set above");
        let _span = tracing::debug_span!("cutouts", frame = h.frame).entered();
        let heading = h.odom.heading().unwrap_or(0.0);
        if let Err(e) = stream.cutouts.push(ranges, heading) {
            reject(summary, h, &e.to_string());
            return Ok(Flow::Continue);
        }
        if h.is_context() {
            output.context(&frame.forward())?;
            return Ok(Flow::Continue);
        }
        if lossless && !stream.complete_at(h.frame) {
            // Lossless means equal to the offline detector: cutouts without the scans before
            // them would differ. An exactly-once source sends them again with their history.
            tracing::warn!("frame {}: the scans before it were lost (a stage restarted?); not published", h.frame);
            return Ok(Flow::Continue);
        }
        let mut header = frame.forward();
        let [n, t, s] = stream.cutouts.shape();
        header.shape = TensorShape::cutouts(n, t, s);
        // The tensor is written in place into the loaned sample; its length was fixed above,
        // so the only failure of `cutouts_into` (a wrong buffer length) cannot happen here.
        let mut written = Ok(());
        output.publish(&header, n * t * s, |out| written = stream.cutouts.cutouts_into(out))?;
        written?;
        summary.published += 1;
        Ok(Flow::Continue)
    })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use drow_core::cutout::Odometry;
    use drow_core::sensor::SensorProfile;

    fn history(t: usize, first: u64) -> StreamHistory {
        let sensor = SensorProfile::drow_s300();
        let cutouts = TemporalCutouts::new(&CutoutParams::temporal(t, Odometry::None), &sensor).unwrap();
        StreamHistory { stream_id: 1, geometry: SensorGeometry::from_profile(&sensor), cutouts, last: first, since: first }
    }

    #[test]
    fn lossless_history_is_complete_from_the_stream_start_or_after_t_minus_1_unbroken_frames() {
        let mut h = history(5, 0);
        for f in 1..8 {
            h.follow(f);
            assert!(h.complete_at(f), "frame {f}: the stream from its start");
        }
        // A restarted builder joins at frame 20: frames 20-23 lack their predecessors.
        let mut h = history(5, 20);
        assert!(!h.complete_at(20));
        for f in 21..24 {
            h.follow(f);
            assert!(!h.complete_at(f), "frame {f}");
        }
        h.follow(24);
        assert!(h.complete_at(24), "20..=24: five unbroken frames");
        // A re-send rewinds to its context: the history starts over there.
        h.follow(10);
        assert_eq!(h.since, 10);
        for f in 11..=14 {
            h.follow(f);
        }
        assert!(h.complete_at(14));
        h.follow(16);
        assert!(!h.complete_at(16), "a gap starts over");
        assert!(history(1, 20).complete_at(20), "T = 1 needs no history");
    }
}
