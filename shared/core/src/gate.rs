//! The beam gate (issue 22; not in the paper): which beams' cutouts go through the network.
//!
//! Most beams of a scan fall on walls and open floor. Their windows are smooth: a wall is a
//! line through the centre, open floor (no return) is flat. A beam can only be on a person's
//! leg, a wheelchair or a walker if the surface it hits is narrow: every object the network
//! knows is narrower than the 1.66 m window, so a window centred on one reaches past its side
//! onto whatever is behind or in front. The gate passes a beam when the run of samples around
//! its current-scan window's centre without a depth step of `min_step_m` is narrower than
//! `max_width_m` (and, with a stride, only every `stride`-th such beam); the others get the
//! background class and no vote, which the voting drops anyway (a vote whose foreground is
//! `<= min_thresh` never enters the grid). (A first rule, any step anywhere in the window,
//! passed 98% of the beams of the simulator's worlds: almost every window holds an edge.) The network's output for a passed beam is exactly
//! what it would have been without the gate: the gate changes which beams are computed, never
//! how.
//!
//! The gate reads the cutouts themselves (after resampling and the depth clamp), so it needs
//! no scan, sensor or odometry and works the same in `drow detect` and in the inference worker.

use crate::cutout::CutoutParams;
use serde::{Deserialize, Serialize};

/// The output of a beam the gate did not pass: certain background, no vote.
pub const GATED_PROBS: [f32; 4] = [1.0, 0.0, 0.0, 0.0];

/// Gate parameters, stored in a model's metadata (`"gate"`) and overridable per run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeamGate {
    /// A depth step of at least this, in metres, between neighbouring samples of a window
    /// ends a surface.
    pub min_step_m: f32,
    /// A beam whose surface (the run of samples around the window's centre without such a
    /// step) is at least this wide, in metres, is not evaluated: a wall, open floor. The
    /// window's width passes every beam whose window holds any step.
    pub max_width_m: f32,
    /// Only every `stride`-th beam (indices `0, stride, 2 * stride, ...`) can pass; 1: every
    /// beam. The voting runs on the votes that are left.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub stride: u32,
}

fn one() -> u32 {
    1
}

fn is_one(v: &u32) -> bool {
    *v == 1
}

impl BeamGate {
    /// Steps must be finite, non-negative depths within the window's span (the cutout's values
    /// lie in `[-depth_m, depth_m]`, so no step exceeds `2 * depth_m`); the width positive.
    pub fn validate(&self, cutout: &CutoutParams) -> std::result::Result<(), String> {
        let s = self.min_step_m;
        if !s.is_finite() || s < 0.0 || f64::from(s) > 2.0 * cutout.depth_m {
            return Err(format!("gate min_step_m = {s} (need 0 to {} m, twice the cutout depth)", 2.0 * cutout.depth_m));
        }
        if !(self.max_width_m.is_finite() && self.max_width_m > 0.0) {
            return Err(format!("gate max_width_m = {} (need a width > 0 m)", self.max_width_m));
        }
        if !(1..=16).contains(&self.stride) {
            return Err(format!("gate stride = {} (need 1 to 16)", self.stride));
        }
        Ok(())
    }

    /// Whether one window (one time step of one beam, `samples` values spanning `width_m`)
    /// goes to the network. A window with a NaN (which the cutout builder never writes)
    /// passes: what the gate cannot judge is evaluated.
    pub fn passes(&self, window: &[f32], width_m: f64) -> bool {
        (surface_width(window, self.min_step_m, width_m) as f32) < self.max_width_m || window.iter().any(|v| v.is_nan())
    }

    /// Whether beam `index` with `window` goes to the network.
    pub fn passes_beam(&self, index: usize, window: &[f32], width_m: f64) -> bool {
        index % self.stride.max(1) as usize == 0 && self.passes(window, width_m)
    }

    /// Indices of the beams of a `[n, t, samples]` cutout tensor made with `cutout` that pass,
    /// read from each beam's current (last, as the scans are oldest first) time step, into
    /// `out`.
    pub fn select(&self, cutouts: &[f32], cutout: &CutoutParams, out: &mut Vec<usize>) {
        out.clear();
        let (t, s) = (cutout.time_steps, cutout.samples);
        if t * s == 0 {
            return;
        }
        for (i, beam) in cutouts.chunks_exact(t * s).enumerate() {
            if self.passes_beam(i, &beam[(t - 1) * s..], cutout.width_m) {
                out.push(i);
            }
        }
    }
}

/// Which gate a run uses: the model's own, none, or one given on the command line
/// (`model`, `off`, `STEP_M,WIDTH_M[,STRIDE]`).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum GateChoice {
    #[default]
    Model,
    Off,
    Gate(BeamGate),
}

impl GateChoice {
    /// The gate in use for a model whose own is `model`.
    pub fn resolve(&self, model: Option<&BeamGate>) -> Option<BeamGate> {
        match self {
            GateChoice::Model => model.cloned(),
            GateChoice::Off => None,
            GateChoice::Gate(g) => Some(g.clone()),
        }
    }
}

impl std::str::FromStr for GateChoice {
    type Err = String;
    fn from_str(text: &str) -> std::result::Result<Self, String> {
        match text {
            "model" => Ok(GateChoice::Model),
            "off" => Ok(GateChoice::Off),
            fields => {
                let parts: Vec<&str> = fields.split(',').map(str::trim).collect();
                let gate = match parts[..] {
                    [s, w] => Some((s, w, "1")),
                    [s, w, k] => Some((s, w, k)),
                    _ => None,
                }
                .and_then(|(s, w, k)| Some(BeamGate { min_step_m: s.parse().ok()?, max_width_m: w.parse().ok()?, stride: k.parse().ok()? }));
                gate.map(GateChoice::Gate).ok_or_else(|| format!("'{text}': expected model, off, or STEP_M,WIDTH_M[,STRIDE] such as 0.1,1.0 or 0.1,1.0,2"))
            }
        }
    }
}

/// A screening network (issue 22's cascade, not in the paper): a cheaper model that runs first
/// on the beams the gate passes. A beam goes on to the model's own network only where the
/// screen's foreground probability (1 - background) reaches `min_foreground`; the others keep
/// the screen's outputs, so their weak votes still count. With a narrow screen, the walls and
/// open floor that make up most of a scan cost only its price, and the full network's work
/// falls with the share of beams that could hold an object. Stored in a model's metadata
/// (`"screen"`, `drow tune-gate --screen`), overridable per run (`--screen`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScreenSpec {
    /// The screening model's file: in a model's metadata relative to the model's own directory
    /// (or absolute); on the command line as given (a path or a shipped model's name).
    pub model: String,
    /// The screen's foreground probability at which a beam goes on to the full network.
    pub min_foreground: f32,
}

impl ScreenSpec {
    /// The threshold must be a probability.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(0.0..=1.0).contains(&self.min_foreground) {
            return Err(format!("screen min_foreground = {} (need a probability in [0, 1])", self.min_foreground));
        }
        if self.model.is_empty() {
            return Err("screen model: empty file name".into());
        }
        Ok(())
    }

    /// Whether a beam with the screen's output `probs` (`[bg, wc, wa, wp]`) goes on to the full
    /// network. A NaN goes on: what the screen cannot judge is evaluated.
    pub fn passes(&self, probs: &[f32]) -> bool {
        !(1.0 - probs[0] < self.min_foreground)
    }

    /// Whether a screen trained on `screen` cutouts can judge beams of a model trained on
    /// `main`: the same windows, and either one scan (the current one, the last time step of
    /// every beam's cutout) or the same scans made the same way.
    pub fn check_cutouts(main: &CutoutParams, screen: &CutoutParams) -> std::result::Result<(), String> {
        let window = |c: &CutoutParams| (c.samples, c.width_m, c.depth_m, c.pad_value);
        let same_scans = screen.time_steps == main.time_steps && screen.variant == main.variant && screen.odometry == main.odometry;
        if window(main) != window(screen) || !(screen.time_steps == 1 || same_scans) {
            return Err(format!(
                "the screen's cutouts {} do not fit the model's {} (need the same window, and T = 1 or the model's own scans)",
                screen.to_json(),
                main.to_json()
            ));
        }
        Ok(())
    }
}

/// Which screening network a run uses: the model's own, none, or one given on the command line
/// (`model`, `off`, `M.onnx,MIN_FG`).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum ScreenChoice {
    #[default]
    Model,
    Off,
    Screen(ScreenSpec),
}

impl std::str::FromStr for ScreenChoice {
    type Err = String;
    fn from_str(text: &str) -> std::result::Result<Self, String> {
        match text {
            "model" => Ok(ScreenChoice::Model),
            "off" => Ok(ScreenChoice::Off),
            fields => {
                let expected = || format!("'{text}': expected model, off, or M.onnx,MIN_FG such as drow3-t1-int8,0.1");
                let (model, threshold) = fields.rsplit_once(',').ok_or_else(expected)?;
                let min_foreground = threshold.trim().parse().map_err(|_| expected())?;
                let spec = ScreenSpec { model: model.trim().to_string(), min_foreground };
                spec.validate()?;
                Ok(ScreenChoice::Screen(spec))
            }
        }
    }
}

/// The width, in metres, of the run of samples around the window's centre in which no two
/// neighbours differ by `min_step_m` or more (the window spans `width_m`).
pub fn surface_width(window: &[f32], min_step_m: f32, width_m: f64) -> f64 {
    let n = window.len();
    if n == 0 {
        return 0.0;
    }
    let smooth = |a: f32, b: f32| (b - a).abs() < min_step_m;
    let c = n / 2;
    let (mut l, mut r) = (c, c);
    while l > 0 && smooth(window[l - 1], window[l]) {
        l -= 1;
    }
    while r + 1 < n && smooth(window[r], window[r + 1]) {
        r += 1;
    }
    (r - l + 1) as f64 * width_m / n as f64
}

/// What a gate let through, summed over the scans it saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GateCount {
    pub beams: u64,
    /// Beams the model's own network ran on.
    pub evaluated: u64,
    /// Beams its screening network ([`ScreenSpec`]) ran on.
    pub screened: u64,
}

impl GateCount {
    /// The share of beams the network evaluated (1 before any scan).
    pub fn share(&self) -> f64 {
        Self::of_beams(self.evaluated, self.beams)
    }

    /// The share of beams the screening network ran on (1 before any scan).
    pub fn screened_share(&self) -> f64 {
        Self::of_beams(self.screened, self.beams)
    }

    fn of_beams(count: u64, beams: u64) -> f64 {
        if beams == 0 {
            1.0
        } else {
            count as f64 / beams as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(samples: usize, slope: f32) -> Vec<f32> {
        (0..samples).map(|j| slope * (j as f32 - samples as f32 / 2.0)).collect()
    }

    const W: f64 = 1.66;

    #[test]
    fn walls_and_open_floor_are_gated_and_small_objects_pass() {
        let gate = BeamGate { min_step_m: 0.1, max_width_m: 1.0, stride: 1 };
        assert!(!gate.passes(&wall(48, 0.01), W), "a wall seen head-on");
        assert!(!gate.passes(&[0.0; 48], W), "open floor: every sample a no-return");
        let mut leg = vec![1.0; 48];
        leg[20..28].iter_mut().for_each(|v| *v = 0.0);
        assert!(gate.passes(&leg, W), "a leg in front of what is behind it");
        let mut corner = wall(48, 0.01);
        corner[40..].iter_mut().for_each(|v| *v = 1.0);
        assert!(!gate.passes(&corner, W), "an edge far off the centre leaves a wide surface");
        assert!(BeamGate { min_step_m: 0.1, max_width_m: 1.7, stride: 1 }.passes(&corner, W), "the window's width passes any step");
        let mut nan = wall(48, 0.0);
        nan[30] = f32::NAN;
        assert!(BeamGate { min_step_m: 0.1, max_width_m: 0.3, stride: 1 }.passes(&nan, W), "what the gate cannot judge goes to the network");
        assert!((surface_width(&leg, 0.1, W) - 8.0 * W / 48.0).abs() < 1e-9);
    }

    #[test]
    fn select_reads_the_current_time_step_only() {
        let gate = BeamGate { min_step_m: 0.5, max_width_m: 0.5, stride: 1 };
        let cutout = CutoutParams { time_steps: 2, samples: 4, width_m: 1.0, ..Default::default() };
        // Beam 0: a narrow surface in the past scan only; beam 1: in the current one; beam 2: none.
        let beams = [[0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0], [0.0; 8]];
        let flat: Vec<f32> = beams.concat();
        let mut out = Vec::new();
        gate.select(&flat, &cutout, &mut out);
        assert_eq!(out, vec![1]);
        let every_other = BeamGate { min_step_m: 0.0, max_width_m: 9.0, stride: 2 };
        every_other.select(&[flat.clone(), flat.clone()].concat(), &cutout, &mut out);
        assert_eq!(out, vec![0, 2, 4], "step 0 ends every surface; the stride keeps every other beam");
    }

    #[test]
    fn a_gate_is_chosen_on_the_command_line() {
        let own = BeamGate { min_step_m: 0.2, max_width_m: 1.0, stride: 1 };
        assert_eq!("model".parse::<GateChoice>().unwrap().resolve(Some(&own)), Some(own.clone()));
        assert_eq!("off".parse::<GateChoice>().unwrap().resolve(Some(&own)), None);
        let given = BeamGate { min_step_m: 0.1, max_width_m: 1.2, stride: 2 };
        assert_eq!("0.1, 1.2, 2".parse::<GateChoice>().unwrap().resolve(Some(&own)), Some(given));
        assert_eq!("0.1,1.2".parse::<GateChoice>().unwrap().resolve(None).map(|g| g.stride), Some(1));
        for bad in ["0.1", "a,b", "0.1,1,2,3", ""] {
            assert!(bad.parse::<GateChoice>().unwrap_err().contains("STEP_M,WIDTH_M"), "{bad}");
        }
    }

    #[test]
    fn a_screen_passes_what_may_be_foreground_and_fits_only_its_own_windows() {
        let screen = ScreenSpec { model: "s.onnx".into(), min_foreground: 0.2 };
        assert!(screen.passes(&[0.7, 0.1, 0.0, 0.2]) && !screen.passes(&[0.9, 0.05, 0.0, 0.05]));
        assert!(screen.passes(&[f32::NAN, 0.0, 0.0, 0.0]), "what the screen cannot judge goes on");
        let t5 = CutoutParams { time_steps: 5, ..Default::default() };
        let t1 = CutoutParams::default();
        ScreenSpec::check_cutouts(&t5, &t1).unwrap();
        ScreenSpec::check_cutouts(&t5, &t5).unwrap();
        assert!(ScreenSpec::check_cutouts(&t1, &t5).is_err(), "a T=5 screen has no past scans in T=1 cutouts");
        assert!(ScreenSpec::check_cutouts(&t5, &CutoutParams { time_steps: 3, ..Default::default() }).is_err());
        assert!(ScreenSpec::check_cutouts(&t1, &CutoutParams { samples: 32, ..Default::default() }).unwrap_err().contains("same window"));
        assert_eq!("drow3-t1-int8, 0.1".parse::<ScreenChoice>().unwrap(), ScreenChoice::Screen(ScreenSpec { model: "drow3-t1-int8".into(), min_foreground: 0.1 }));
        assert_eq!("off".parse::<ScreenChoice>().unwrap(), ScreenChoice::Off);
        for (bad, why) in [("s.onnx", "M.onnx,MIN_FG"), ("s.onnx,x", "M.onnx,MIN_FG"), ("s.onnx,1.5", "min_foreground"), (",0.1", "empty")] {
            assert!(bad.parse::<ScreenChoice>().unwrap_err().contains(why), "{bad}");
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        let c = CutoutParams::default();
        for s in [f32::NAN, -0.1, 2.5, f32::INFINITY] {
            let e = BeamGate { min_step_m: s, max_width_m: 1.0, stride: 1 }.validate(&c).unwrap_err();
            assert!(e.contains("min_step_m"), "{e}");
        }
        for w in [0.0, -1.0, f32::NAN] {
            let e = BeamGate { min_step_m: 0.1, max_width_m: w, stride: 1 }.validate(&c).unwrap_err();
            assert!(e.contains("max_width_m"), "{e}");
        }
        assert!(BeamGate { min_step_m: 0.1, max_width_m: 1.0, stride: 0 }.validate(&c).unwrap_err().contains("stride"));
        BeamGate { min_step_m: 2.0, max_width_m: 9.0, stride: 16 }.validate(&c).unwrap();
        let g: BeamGate = serde_json::from_str(r#"{"min_step_m":0.1,"max_width_m":1.0}"#).unwrap();
        assert_eq!(g.stride, 1, "older metadata has no stride");
        assert_eq!(serde_json::to_string(&g).unwrap(), r#"{"min_step_m":0.1,"max_width_m":1.0}"#);
    }
}
