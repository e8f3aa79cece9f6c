//! The cutout-builder stage: scans in, temporal cutouts out (paper Sec. IV "Temporal cutouts",
//! built by [`drow_core::cutout::TemporalCutouts`]).
//!
//! The stage keeps the last T scans (and odometry headings) of the current stream and writes
//! each frame's `[N, T, samples]` tensor straight into a loaned shared-memory sample — the
//! tensor is never built anywhere else. A new stream (restarted source) starts a fresh history;
//! a scan whose geometry differs from its stream's first scan is refused and counted.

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
}

/// Runs the stage until a signal (or, in lossless mode, the end of the stream).
pub fn run(input: &mut Input<Scans>, output: &mut Output<Cutouts>, params: &CutoutParams, mode: Mode) -> Result<StageSummary> {
    params.validate()?;
    let mut summary = StageSummary::new(Stage::CutoutBuilder);
    let mut history: Option<StreamHistory> = None;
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
            history = Some(StreamHistory { stream_id: h.stream_id, geometry: h.sensor, cutouts });
        }
        let stream = history.as_mut().expect("set above");
        let _span = tracing::debug_span!("cutouts", frame = h.frame).entered();
        let heading = h.odom.heading().unwrap_or(0.0);
        if let Err(e) = stream.cutouts.push(ranges, heading) {
            reject(summary, h, &e.to_string());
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
