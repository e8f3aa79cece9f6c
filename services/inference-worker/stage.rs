//! The inference-worker stage: cutouts in, per-beam class probabilities and window-frame votes
//! out (paper Sec. III "Network Architecture", run by [`drow_runtime::model::DrowModel`]).
//!
//! The network reads its input straight from the cutout builder's shared memory. Before that,
//! the tensor's shape is checked against the model's metadata (`[N, T, samples]`, N matching
//! the header's beam count); a mismatch is refused, logged and counted, never fed to the model.
//!
//! **Replicas.** Several workers may run on one prefix for throughput; each takes the frames
//! with `frame % replicas == replica` ([`Shard`]) and leaves the rest (counted as
//! "left to other replicas", not as drops). Their outputs interleave on `predictions`; the
//! voting publisher re-orders them (lossless) or accepts them out of order (real-time). A
//! DR-SPAAM model, whose memory must see every scan, runs as one worker.

use drow_core::error::Result;
use drow_ipc::contract::{Cutouts, Mode, Predictions, Stage, TensorShape};
use drow_ipc::transport::{Input, Output};
use drow_runtime::model::DrowModel;
use drow_service::stages::{drive_frames, reject, Flow, Shard, StageSummary};

/// Runs the stage until a signal (or, in lossless mode, the end of the stream).
pub fn run(input: &mut Input<Cutouts>, output: &mut Output<Predictions>, model: &mut DrowModel, shard: Shard, mode: Mode) -> Result<StageSummary> {
    let mut summary = StageSummary::new(Stage::InferenceWorker);
    let (t, s) = (model.meta().cutout.time_steps, model.meta().cutout.samples);
    let (mut probs, mut votes) = (Vec::new(), Vec::new());
    let mut last_frame = None;
    drive_frames(input, output, mode, &mut summary, |frame, output, summary| {
        let h = frame.header();
        if !shard.takes(h.frame) {
            summary.other_shards += 1;
            return Ok(Flow::Continue);
        }
        if h.is_context() {
            // History only (an exactly-once re-send): nothing to infer, the voting publisher
            // only needs to hear of it.
            output.context(&frame.forward())?;
            return Ok(Flow::Continue);
        }
        let n = h.sensor.n_beams as usize;
        let expected = TensorShape::cutouts(n, t, s);
        if h.shape != expected {
            let why = format!(
                "cutouts of shape {:?}, but the model {} takes [N={n}, T={t}, samples={s}] (cutout builder configured for another model?)",
                h.shape.dims(),
                model.path().display()
            );
            reject(summary, h, &why);
            return Ok(Flow::Continue);
        }
        probs.resize(n * 4, 0.0);
        votes.resize(n * 2, 0.0);
        // A memory model (DR-SPAAM) must see the scans in order: a frame that does not follow
        // the last one (re-sent after a downstream restart) or that comes from another stream (a
        // restarted source) starts the memory afresh; a gap (scans dropped in real time) it
        // bridges, as the network does.
        let follows = |(stream, frame): (u64, u64)| stream == h.stream_id && h.frame > frame;
        if model.has_memory() && !last_frame.replace((h.stream_id, h.frame)).is_some_and(follows) {
            model.reset_memory();
        }
        {
            let _span = tracing::debug_span!("inference", frame = h.frame).entered();
            if let Err(e) = model.infer(frame.payload(), n, &mut probs, &mut votes) {
                reject(summary, h, &e.to_string());
                return Ok(Flow::Continue);
            }
        }
        let mut header = frame.forward();
        header.shape = TensorShape::predictions(n);
        // Outputs land in our buffers first so that a failed run never publishes garbage; the
        // copy into the sample is 6 floats per beam.
        output.publish(&header, n * 6, |out| {
            let (p, v) = out.split_at_mut(n * 4);
            p.copy_from_slice(&probs);
            v.copy_from_slice(&votes);
        })?;
        summary.published += 1;
        Ok(Flow::Continue)
    })?;
    Ok(summary)
}
