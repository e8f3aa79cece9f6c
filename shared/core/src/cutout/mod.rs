//! Temporal cutouts: the network input (paper Sec. III "DROW Baseline", Eq. 1-2, and
//! Sec. IV "Temporal cutouts").
//!
//! For every beam `i` of the current scan `t`, a window of fixed real-world width `w` (1.66 m)
//! centred on the beam's return is cut out: it spans the angles `phi_i +- a` with
//! `a = atan(w / 2 / r_i)`, i.e. the beam indices
//! `round(i - a/inc - dphi/inc) ..= round(i + a/inc - dphi/inc)` (round half to even). Indices
//! outside the scan read the pad value (29.99). The window is resampled to 48 values (see
//! [`resample`], OpenCV-exact), clamped to `r_i +- d` (d = 1 m) and centred on `r_i`, so that
//! every value lies in `[-d, d]`.
//!
//! With `T > 1` the scans `t-T+1 ..= t` (oldest first; before the first scan the first scan
//! repeats) are cut at the *current* beam's location and depth ([`Variant::Fixed`]), optionally
//! shifted by the odometry rotation `dphi = phi_past - phi_now` ([`Odometry::Rotation`]).
//! [`Variant::Naive`] cuts each past scan independently, around its own range of beam `i`.
//!
//! No-return beams are not special: their range is the marker 29.96, so a no-return beam gets a
//! narrow window centred on 29.96, and no-returns inside a window read 29.96 (both as in the
//! reference code). Ranges that are not real returns (NaN, inf, <= 0, > 29.96) are normalised to
//! the marker first, as [`crate::dataset`] does when reading files.
//!
//! The output of one frame is a `(n_beams, T, samples)` float32 tensor, C order.
//!
//! - [`CutoutBuilder`]: T scans in, one tensor out, into a caller-provided buffer, without
//!   allocating (the cutout service writes straight into shared memory).
//! - [`TemporalCutouts`]: the streaming form for live scans, keeping the last T scans.
//! - [`sequence_cutouts`] / [`CutoutBuilder::sequence_row_into`]: offline, a csv row of a
//!   [`Sequence`].

pub mod resample;

use crate::dataset::Sequence;
use crate::error::{Error, Result};
use crate::sensor::{is_no_return, SensorProfile, NO_RETURN};
use resample::Resampler;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How the past scans of a temporal cutout are placed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// Every time step is cut at the current beam's window (angle span and depth of `r_i^t`):
    /// the paper's temporal cutouts.
    #[default]
    Fixed,
    /// Each time step is cut around its own range of the beam (`r_i^{t'}`), as if it were the
    /// current scan: the naive stacking the paper compares against.
    Naive,
}

/// Whether the past scans are shifted by the robot's motion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Odometry {
    /// No motion compensation.
    #[default]
    None,
    /// Shift each past window by the odometry rotation `dphi = phi_past - phi_now`.
    Rotation,
}

/// Most scans per cutout: far above the paper's T = 5 (and 10 in its ablation), and a bound on
/// what a model's metadata or a cutouts TOML can make the cutout builder allocate.
pub const MAX_TIME_STEPS: usize = 64;
/// Most values per window (the paper uses 48).
pub const MAX_SAMPLES: usize = 4096;

/// Cutout parameters. [`Default`] is the paper's setting with `T = 1`.
///
/// Serialises as `{"time_steps":1,"samples":48,"width_m":1.66,"depth_m":1.0,"pad_value":29.99,
/// "variant":"fixed","odometry":"none"}`; this object is embedded in training-shard manifests and
/// model metadata, so the field names are part of the format.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CutoutParams {
    /// Number of scans per cutout (T), oldest first.
    pub time_steps: usize,
    /// Values per window after resampling.
    pub samples: usize,
    /// Real-world width of the window in metres.
    pub width_m: f64,
    /// Depth clamp: values are clamped to `r_i +- depth_m` and centred on `r_i`.
    pub depth_m: f64,
    /// Value read for beam indices outside the scan.
    pub pad_value: f32,
    /// Placement of the past scans.
    pub variant: Variant,
    /// Motion compensation of the past scans.
    pub odometry: Odometry,
}

impl Default for CutoutParams {
    fn default() -> Self {
        CutoutParams {
            time_steps: 1,
            samples: 48,
            width_m: 1.66,
            depth_m: 1.0,
            pad_value: 29.99,
            variant: Variant::Fixed,
            odometry: Odometry::None,
        }
    }
}

impl CutoutParams {
    /// The paper's temporal setting: `T` scans, fixed windows, with or without rotation.
    pub fn temporal(time_steps: usize, odometry: Odometry) -> Self {
        CutoutParams { time_steps, odometry, ..Self::default() }
    }

    /// Checks that the parameters describe a computable cutout.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::Invalid(format!("cutout parameters: {msg}")));
        if !(1..=MAX_TIME_STEPS).contains(&self.time_steps) {
            return bad(format!("time_steps = {} (need 1 to {MAX_TIME_STEPS})", self.time_steps));
        }
        if !(1..=MAX_SAMPLES).contains(&self.samples) {
            return bad(format!("samples = {} (need 1 to {MAX_SAMPLES})", self.samples));
        }
        if !(self.width_m.is_finite() && self.width_m > 0.0) {
            return bad(format!("width_m = {} (need a positive width)", self.width_m));
        }
        if !(self.depth_m.is_finite() && self.depth_m >= 0.0) {
            return bad(format!("depth_m = {} (need a finite depth >= 0)", self.depth_m));
        }
        if !self.pad_value.is_finite() {
            return bad(format!("pad_value = {} (need a finite value)", self.pad_value));
        }
        Ok(())
    }

    /// Parses and validates a TOML table of these fields (missing fields keep their defaults).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let p: CutoutParams = toml::from_str(text).map_err(|e| Error::config(path, e.to_string()))?;
        p.validate().map_err(|e| Error::config(path, e.to_string()))?;
        Ok(p)
    }

    /// Reads a TOML file (see `config/cutouts.toml`).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// The JSON object embedded in shard manifests and model metadata.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("cutout parameters serialise")
    }

    /// Shape of one frame's tensor: `[n_beams, time_steps, samples]`.
    pub fn shape(&self, n_beams: usize) -> [usize; 3] {
        [n_beams, self.time_steps, self.samples]
    }

    /// Number of floats in one frame's tensor (saturating; [`CutoutParams::validate`] bounds
    /// `time_steps` and `samples`, so validated parameters never get there).
    pub fn len(&self, n_beams: usize) -> usize {
        n_beams.saturating_mul(self.time_steps).saturating_mul(self.samples)
    }
}

/// One scan prepared for cutting: normalised ranges between pad margins, plus its heading.
#[derive(Clone, Debug)]
struct PreparedScan {
    /// `margin` pad values, the `n_beams` ranges, `margin` pad values.
    padded: Vec<f32>,
    heading: f64,
}

/// Builds the cutouts of one frame from T scans, into a caller-provided buffer.
///
/// Construction precomputes the resampling kernels of every possible window length and sizes
/// all scratch space, so [`CutoutBuilder::build_into`] does not allocate.
#[derive(Clone, Debug)]
pub struct CutoutBuilder {
    params: CutoutParams,
    n_beams: usize,
    angle_increment: f64,
    /// Pad samples on each side of a prepared scan: windows that stay within them are read in
    /// place; the rest (large odometry shifts) are assembled in `window`.
    margin: usize,
    resampler: Resampler,
    /// T slots, used in order by `build_into` and as a ring by [`TemporalCutouts`].
    slots: Vec<PreparedScan>,
    /// Slot of each time step, oldest first.
    order: Vec<usize>,
    /// Half-window of each beam of the current scan, in beam increments (`a_i / inc`).
    half_spans: Vec<f64>,
    /// Odometry shift of each time step, in beam increments (`dphi / inc`).
    shifts: Vec<f64>,
    window: Vec<f32>,
}

impl CutoutBuilder {
    /// A builder for scans of `sensor`'s geometry.
    pub fn new(params: &CutoutParams, sensor: &SensorProfile) -> Result<Self> {
        params.validate()?;
        let n_beams = sensor.n_beams;
        if n_beams == 0 {
            return Err(Error::Invalid(format!("sensor {}: no beams", sensor.name)));
        }
        let angle_increment = sensor.angle_increment();
        if !(angle_increment.is_finite() && angle_increment > 0.0) {
            return Err(Error::Invalid(format!("sensor {}: angle increment {angle_increment}", sensor.name)));
        }
        // a < pi/2 for every positive range, so no window is longer than pi/inc + 2 beams.
        let max_window = (std::f64::consts::PI / angle_increment).ceil() as usize + 3;
        let margin = max_window;
        let slot = PreparedScan { padded: vec![params.pad_value; n_beams + 2 * margin], heading: 0.0 };
        let t = params.time_steps;
        Ok(CutoutBuilder {
            params: params.clone(),
            n_beams,
            angle_increment,
            margin,
            resampler: Resampler::new(params.samples, max_window),
            slots: vec![slot; t],
            order: (0..t).collect(),
            half_spans: vec![0.0; n_beams],
            shifts: vec![0.0; t],
            window: Vec::with_capacity(max_window),
        })
    }

    /// The parameters this builder cuts with.
    pub fn params(&self) -> &CutoutParams {
        &self.params
    }

    /// Beams per scan.
    pub fn n_beams(&self) -> usize {
        self.n_beams
    }

    /// Shape of one frame's tensor: `[n_beams, time_steps, samples]`.
    pub fn shape(&self) -> [usize; 3] {
        self.params.shape(self.n_beams)
    }

    /// Number of floats [`Self::build_into`] writes.
    pub fn output_len(&self) -> usize {
        self.params.len(self.n_beams)
    }

    /// Writes the `(n_beams, T, samples)` cutouts of the newest of `scans` into `out`.
    ///
    /// `scans` holds exactly T scans, oldest first (repeat the first scan where history is
    /// short). `headings` (odometry yaw, radians, one per scan) is read only with
    /// [`Odometry::Rotation`]; pass `&[]` otherwise.
    pub fn build_into(&mut self, scans: &[&[f32]], headings: &[f64], out: &mut [f32]) -> Result<()> {
        let t = self.params.time_steps;
        if scans.len() != t {
            return Err(Error::Invalid(format!("cutouts: got {} scans for time_steps = {t}", scans.len())));
        }
        let rotation = self.params.odometry == Odometry::Rotation;
        if rotation && headings.len() != t {
            return Err(Error::Invalid(format!(
                "cutouts: odometry rotation needs one heading per scan, got {} for {t} scans",
                headings.len()
            )));
        }
        for (k, scan) in scans.iter().enumerate() {
            let heading = if rotation { headings[k] } else { 0.0 };
            self.prepare(k, scan, heading, || format!("scan {k} of {t}"))?;
        }
        for (k, slot) in self.order.iter_mut().enumerate() {
            *slot = k;
        }
        self.cut(out)
    }

    /// Cutouts of csv row `row` of `seq`, from its scans `row-T+1 ..= row` (the first scan
    /// repeating before the start) and, with [`Odometry::Rotation`], the headings of
    /// [`Sequence::pose_at`] (zero motion where the sequence has no odometry; set
    /// `seq.odom` to supply one).
    pub fn sequence_row_into(&mut self, seq: &Sequence, row: usize, out: &mut [f32]) -> Result<()> {
        if row >= seq.scans.len() {
            return Err(Error::Invalid(format!(
                "{}: row {row} is out of range (the sequence has {} scans, rows 0..={})",
                seq.name,
                seq.scans.len(),
                seq.scans.len().saturating_sub(1)
            )));
        }
        if seq.sensor.n_beams != self.n_beams || seq.sensor.angle_increment() != self.angle_increment {
            return Err(Error::Invalid(format!(
                "{}: scans have {} beams over {} degrees but the cutout builder was made for {} beams {} degrees apart",
                seq.name,
                seq.sensor.n_beams,
                seq.sensor.fov_deg,
                self.n_beams,
                self.angle_increment.to_degrees()
            )));
        }
        let t = self.params.time_steps;
        let rotation = self.params.odometry == Odometry::Rotation;
        for k in 0..t {
            let r = (row + k + 1).saturating_sub(t);
            let heading = if rotation { seq.pose_at(r).map_or(0.0, |p| crate::pose::heading(&p)) } else { 0.0 };
            self.prepare(k, &seq.scans[r].ranges, heading, || format!("{} row {r}", seq.name))?;
        }
        for (k, slot) in self.order.iter_mut().enumerate() {
            *slot = k;
        }
        self.cut(out)
    }

    /// Copies `ranges` (normalised) and `heading` into slot `slot`; `what` names the scan in
    /// errors (built only on error: this runs once per scan in the hot path).
    fn prepare(&mut self, slot: usize, ranges: &[f32], heading: f64, what: impl FnOnce() -> String) -> Result<()> {
        if ranges.len() != self.n_beams {
            return Err(Error::Invalid(format!("cutouts: {} has {} beams, the sensor has {}", what(), ranges.len(), self.n_beams)));
        }
        if !heading.is_finite() {
            return Err(Error::Invalid(format!("cutouts: {} has heading {heading}", what())));
        }
        let (m, n) = (self.margin, self.n_beams);
        let s = &mut self.slots[slot];
        for (dst, &r) in s.padded[m..m + n].iter_mut().zip(ranges) {
            *dst = if is_no_return(r) { NO_RETURN } else { r };
        }
        s.heading = heading;
        Ok(())
    }

    /// The cutouts of the prepared slots, in `self.order`, into `out`.
    fn cut(&mut self, out: &mut [f32]) -> Result<()> {
        if out.len() != self.output_len() {
            return Err(Error::Invalid(format!(
                "cutouts: output buffer holds {} floats, the {:?} tensor needs {}",
                out.len(),
                self.shape(),
                self.output_len()
            )));
        }
        let (n, m, t) = (self.n_beams, self.margin, self.params.time_steps);
        let samples = self.params.samples;
        let half_width = 0.5 * self.params.width_m;
        let inc = self.angle_increment;
        let depth = self.params.depth_m as f32;
        let pad = self.params.pad_value;
        let naive = self.params.variant == Variant::Naive;
        let rotation = self.params.odometry == Odometry::Rotation;
        let now = &self.slots[self.order[t - 1]];
        let now_ranges = &now.padded[m..m + n];
        if !naive {
            for (half, &r) in self.half_spans.iter_mut().zip(now_ranges) {
                *half = half_span(half_width, r, inc);
            }
        }
        for (shift, &slot) in self.shifts.iter_mut().zip(&self.order) {
            // Wrapped: a yaw that crosses atan2's seam between two scans is a small turn.
            *shift = if rotation { crate::pose::heading_change(now.heading, self.slots[slot].heading) / inc } else { 0.0 };
        }
        // Beam-major, like the output: the T windows of a beam share their length in the fixed
        // variant, hence their resampling kernel.
        for i in 0..n {
            for (k, (&slot, &shift)) in self.order.iter().zip(&self.shifts).enumerate() {
                let scan = &self.slots[slot].padded;
                let (centre, half) = if naive {
                    let r = scan[m + i];
                    (r, half_span(half_width, r, inc))
                } else {
                    (now_ranges[i], self.half_spans[i])
                };
                let (start, end) = window_bounds(i, half, shift);
                let len = (end - start) as usize + 1;
                let dst = &mut out[(i * t + k) * samples..(i * t + k + 1) * samples];
                match usize::try_from(start + m as i64) {
                    Ok(first) if first + len <= scan.len() => self.resampler.resample(&scan[first..first + len], dst),
                    _ => {
                        fill_window(&mut self.window, &scan[m..m + n], start, len, pad);
                        self.resampler.resample(&self.window, dst);
                    }
                }
                let (lo, hi) = (centre - depth, centre + depth);
                for v in dst.iter_mut() {
                    *v = v.clamp(lo, hi) - centre;
                }
            }
        }
        Ok(())
    }
}

/// Half the window of a beam with range `r`, in beam increments: `atan(w/2 / r) / inc` (Eq. 1).
#[inline]
fn half_span(half_width: f64, r: f32, inc: f64) -> f64 {
    (half_width / r as f64).atan() / inc
}

/// First and last beam index of the window of beam `i` (both inclusive, possibly outside the
/// scan): `round(i - half - shift) ..= round(i + half - shift)`, evaluated left to right and
/// rounded half to even, exactly like the reference's Python.
#[inline]
fn window_bounds(i: usize, half: f64, shift: f64) -> (i64, i64) {
    let start = round_half_even((i as f64 - half) - shift);
    let end = round_half_even((i as f64 + half) - shift);
    (start as i64, end as i64)
}

/// `x.round_ties_even()` without a libm call on x86-64 baselines without SSE4.1: adding and
/// subtracting 1.5 * 2^52 rounds to an integer in the current (nearest-even) rounding mode.
#[inline]
fn round_half_even(x: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    if x.abs() < 2f64.powi(51) {
        (x + MAGIC) - MAGIC
    } else {
        x.round_ties_even()
    }
}

/// `window = scan[start .. start + len]`, reading `pad` outside the scan.
fn fill_window(window: &mut Vec<f32>, scan: &[f32], start: i64, len: usize, pad: f32) {
    window.clear();
    window.extend((0..len as i64).map(|j| {
        let idx = start + j;
        if idx >= 0 && (idx as usize) < scan.len() {
            scan[idx as usize]
        } else {
            pad
        }
    }));
}

/// Cutouts of a live scan stream: keeps the last T scans and their headings.
///
/// The first scan pushed fills the whole history ("before the first scan the first scan
/// repeats"), so every push yields a full tensor.
#[derive(Clone, Debug)]
pub struct TemporalCutouts {
    builder: CutoutBuilder,
    /// Slot the next scan goes to.
    next: usize,
    pushed: u64,
}

impl TemporalCutouts {
    /// An empty history for scans of `sensor`'s geometry.
    pub fn new(params: &CutoutParams, sensor: &SensorProfile) -> Result<Self> {
        Ok(TemporalCutouts { builder: CutoutBuilder::new(params, sensor)?, next: 0, pushed: 0 })
    }

    /// The parameters this stream cuts with.
    pub fn params(&self) -> &CutoutParams {
        self.builder.params()
    }

    /// Shape of one frame's tensor: `[n_beams, time_steps, samples]`.
    pub fn shape(&self) -> [usize; 3] {
        self.builder.shape()
    }

    /// Number of floats one frame's tensor holds.
    pub fn output_len(&self) -> usize {
        self.builder.output_len()
    }

    /// Scans pushed since creation or the last [`Self::reset`].
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Forgets the history (e.g. after a gap in the stream); the next scan repeats again.
    pub fn reset(&mut self) {
        self.next = 0;
        self.pushed = 0;
    }

    /// Adds the newest scan and its odometry heading (radians; ignored without
    /// [`Odometry::Rotation`]).
    pub fn push(&mut self, ranges: &[f32], heading: f64) -> Result<()> {
        let t = self.builder.params.time_steps;
        let pushed = self.pushed;
        self.builder.prepare(self.next, ranges, heading, || format!("scan {pushed}"))?;
        if self.pushed == 0 {
            let (first, rest) = self.builder.slots.split_at_mut(1);
            for slot in rest {
                slot.padded.copy_from_slice(&first[0].padded);
                slot.heading = first[0].heading;
            }
        }
        self.next = (self.next + 1) % t;
        self.pushed += 1;
        // Oldest first: the slot after the newest one.
        for (k, slot) in self.builder.order.iter_mut().enumerate() {
            *slot = (self.next + k) % t;
        }
        Ok(())
    }

    /// Writes the cutouts of the newest scan into `out`.
    pub fn cutouts_into(&mut self, out: &mut [f32]) -> Result<()> {
        if self.pushed == 0 {
            return Err(Error::Invalid("cutouts: no scan pushed yet".into()));
        }
        self.builder.cut(out)
    }

    /// [`Self::push`] then [`Self::cutouts_into`].
    pub fn push_and_cut(&mut self, ranges: &[f32], heading: f64, out: &mut [f32]) -> Result<()> {
        self.push(ranges, heading)?;
        self.cutouts_into(out)
    }
}

/// The `(n_beams, T, samples)` cutouts of csv row `row` of `seq` (see
/// [`CutoutBuilder::sequence_row_into`]). Builds a fresh builder; reuse one for many rows.
pub fn sequence_cutouts(seq: &Sequence, row: usize, params: &CutoutParams) -> Result<Vec<f32>> {
    let mut builder = CutoutBuilder::new(params, &seq.sensor)?;
    let mut out = vec![0.0; builder.output_len()];
    builder.sequence_row_into(seq, row, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests;
