//! Voting parameters: what `config/voting.toml` holds and what every exported model carries
//! (as JSON) in its metadata. Field names are those of the reference code's tuned parameters.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How votes become detections.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VotingMode {
    /// One class-agnostic grid of foreground votes; each detection carries the mean class
    /// distribution of its votes (the paper's default).
    #[default]
    Joint,
    /// One grid per foreground class; maxima of every class, then cross-class suppression of
    /// near-duplicates (see [`crate::voting::suppress_duplicates`]).
    Split,
}

/// Parameters of vote aggregation. Missing fields take their defaults (the paper's tuned
/// values, equal to `config/voting.toml`); unknown fields are an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VotingParams {
    /// Standard deviation of the Gaussian blur, in grid cells.
    pub blur_sigma: f64,
    /// Blur window (taps per axis), odd.
    pub blur_win: usize,
    /// Grid cell size, metres.
    pub bin_size: f64,
    /// A vote joins its nearest maximum only when strictly closer than this, metres.
    pub vote_collect_radius: f64,
    /// Votes whose class-weighted foreground sum is `<=` this are dropped.
    pub min_thresh: f64,
    /// Scale of the wheelchair, walker and person probabilities (background is unscaled).
    pub class_weights: [f64; 3],
    /// Vote support (not in the paper): a detection of `n` votes keeps `n / (n + support_votes)`
    /// of its foreground probabilities and the rest goes to the background, so that a
    /// maximum that few beams voted for (a thin post, a stray return) ranks below one many
    /// beams agree on. 0 (the default, the paper's voting): the plain mean of the votes.
    pub support_votes: f64,
    /// Joint (default) or split voting.
    pub mode: VotingMode,
    /// Split voting: a detection suppresses weaker ones (of any class) within this many metres.
    pub split_nms_radius: f64,
    /// Grid extent along DROW x, `[min, max)` metres.
    pub x_range: [f64; 2],
    /// Grid extent along DROW y, `[min, max)` metres.
    pub y_range: [f64; 2],
}

impl Default for VotingParams {
    /// The paper's tuned values (those of the golden `leigh_pos1_voting.json`).
    fn default() -> Self {
        VotingParams {
            blur_sigma: 2.23409276092903,
            blur_win: 11,
            bin_size: 0.04566379529562327,
            vote_collect_radius: 0.6351825665330302,
            min_thresh: 0.0027015322261551397,
            class_weights: [0.89740097838073, 0.3280190481521334, 0.4575675717820713],
            support_votes: 0.0,
            mode: VotingMode::Joint,
            split_nms_radius: 0.2,
            x_range: [-15.0, 15.0],
            y_range: [-5.0, 15.0],
        }
    }
}

/// Most taps of the blur window (the paper's tuned value is 11; the tuner searches 3 to 21).
pub const MAX_BLUR_WIN: usize = 255;
/// Most cells of the voting grid: the voter keeps three `f32` grids (48 MiB at this bound; the
/// paper's grid has 656 x 437, the tuner's finest bin 1500 x 1000).
pub const MAX_GRID_CELLS: usize = 1 << 22;

/// The shipped defaults file, embedded.
pub const DEFAULT_TOML: &str = include_str!("../../../../config/voting.toml");

impl VotingParams {
    /// The parameters for a network that evaluates every `stride`-th beam (the beam gate's
    /// stride): a detection then gets about `1 / stride` of the votes, so the vote support
    /// scales by the same factor and keeps the share it leaves each detection.
    pub fn for_stride(&self, stride: u32) -> VotingParams {
        VotingParams { support_votes: self.support_votes / f64::from(stride.max(1)), ..self.clone() }
    }

    /// Parses TOML (as in `config/voting.toml`); `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        crate::config::parse_toml(text, path, Self::validate)
    }

    /// Reads a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        crate::config::load_toml(path, Self::validate)
    }

    /// Parses the JSON form (model metadata); `source` names it in errors.
    pub fn from_json(text: &str, source: &str) -> Result<Self> {
        let p: VotingParams = serde_json::from_str(text).map_err(|e| Error::config(source, e.to_string()))?;
        p.validate().map_err(|m| Error::config(source, m))?;
        Ok(p)
    }

    /// The JSON form embedded in model metadata.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("plain data serialises")
    }

    /// Grid size `(nx, ny)`: whole cells only, as the reference (`int(extent / bin_size)`).
    pub fn grid_shape(&self) -> (usize, usize) {
        let cells = |r: [f64; 2]| ((r[1] - r[0]) / self.bin_size) as usize;
        (cells(self.x_range), cells(self.y_range))
    }

    /// Checks every field; the message names the field at fault.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v} (need a finite value > 0)"))
            }
        };
        positive("blur_sigma", self.blur_sigma)?;
        positive("bin_size", self.bin_size)?;
        positive("vote_collect_radius", self.vote_collect_radius)?;
        positive("split_nms_radius", self.split_nms_radius)?;
        if self.blur_win == 0 || self.blur_win.is_multiple_of(2) || self.blur_win > MAX_BLUR_WIN {
            return Err(format!("blur_win = {} (need an odd number of taps, at most {MAX_BLUR_WIN})", self.blur_win));
        }
        if !(self.min_thresh.is_finite() && self.min_thresh >= 0.0) {
            return Err(format!("min_thresh = {} (need a finite value >= 0)", self.min_thresh));
        }
        if !(self.support_votes.is_finite() && self.support_votes >= 0.0) {
            return Err(format!("support_votes = {} (need a finite value >= 0)", self.support_votes));
        }
        if let Some(w) = self.class_weights.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            return Err(format!("class_weights contains {w} (need finite values >= 0)"));
        }
        for (name, r) in [("x_range", self.x_range), ("y_range", self.y_range)] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]) {
                return Err(format!("{name} = {r:?} (need finite [min, max] with min < max)"));
            }
        }
        let (nx, ny) = self.grid_shape();
        if nx < 2 || ny < 2 {
            return Err(format!("grid of {nx} x {ny} cells (bin_size {} too large for the ranges)", self.bin_size));
        }
        if nx.max(ny) > 1 << 14 || nx * ny > MAX_GRID_CELLS {
            return Err(format!(
                "grid of {nx} x {ny} cells is too large (at most {} per side and {MAX_GRID_CELLS} in all; bin_size {} too small)",
                1 << 14,
                self.bin_size
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_stride_scales_the_vote_support() {
        let p = VotingParams { support_votes: 3.0, ..VotingParams::default() };
        assert_eq!(p.for_stride(3).support_votes, 1.0);
        assert_eq!(p.for_stride(1), p);
        assert_eq!(p.for_stride(0), p, "0 is taken as 1");
    }

    use super::*;

    #[test]
    fn defaults_equal_the_shipped_config() {
        let file = VotingParams::from_toml(DEFAULT_TOML, Path::new("config/voting.toml")).unwrap();
        assert_eq!(file, VotingParams::default());
        assert_eq!(VotingParams::default().grid_shape(), (656, 437));
    }

    #[test]
    fn json_round_trip_keeps_golden_names() {
        let p = VotingParams::default();
        let j = p.to_json();
        for name in ["blur_sigma", "blur_win", "bin_size", "vote_collect_radius", "min_thresh", "class_weights"] {
            assert!(j.contains(&format!("\"{name}\"")), "{j}");
        }
        assert_eq!(VotingParams::from_json(&j, "meta").unwrap(), p);
        // The reference's parameter block alone parses (all extra fields default).
        let golden = r#"{"blur_sigma": 2.0, "blur_win": 5, "bin_size": 0.1, "vote_collect_radius": 0.3,
                         "min_thresh": 0.001, "class_weights": [1.0, 1.0, 1.0]}"#;
        let g = VotingParams::from_json(golden, "golden").unwrap();
        assert_eq!((g.blur_win, g.mode), (5, VotingMode::Joint));
    }

    #[test]
    fn bad_fields_are_named() {
        let e = VotingParams::from_toml("blur_win = 10", Path::new("v.toml")).unwrap_err().to_string();
        assert!(e.contains("v.toml") && e.contains("blur_win"), "{e}");
        let e = VotingParams::from_toml("bogus = 1", Path::new("v.toml")).unwrap_err().to_string();
        assert!(e.contains("bogus"), "{e}");
        let e = VotingParams::from_toml("mode = \"both\"", Path::new("v.toml")).unwrap_err().to_string();
        assert!(e.contains("both"), "{e}");
        let e = VotingParams::from_json(r#"{"bin_size": -1}"#, "model.onnx").unwrap_err().to_string();
        assert!(e.contains("model.onnx") && e.contains("bin_size"), "{e}");
        let e = VotingParams::from_json(r#"{"class_weights": [1, 0, -2]}"#, "m").unwrap_err().to_string();
        assert!(e.contains("class_weights"), "{e}");
        let e = VotingParams::from_json(r#"{"bin_size": 20}"#, "m").unwrap_err().to_string();
        assert!(e.contains("grid"), "{e}");
    }

    /// `blur_win = 999999999999` made the voter allocate a 4 TB kernel, and a 16000 x 16000
    /// grid (bin 1 mm) 3 GB of grids (`fuzz/corpus/voting_toml/review-*.toml`).
    #[test]
    fn absurd_windows_and_grids_are_refused() {
        let e = VotingParams::from_toml("blur_win = 999999999999", Path::new("v.toml")).unwrap_err().to_string();
        assert!(e.contains("blur_win") && e.contains("255"), "{e}");
        let e = VotingParams::from_toml("bin_size = 0.001\nx_range = [-8.0, 8.0]\ny_range = [-8.0, 8.0]", Path::new("v.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("too large"), "{e}");
        let finest_tuned = VotingParams { bin_size: 0.02, blur_win: 21, ..Default::default() };
        finest_tuned.validate().unwrap();
        assert!(crate::voting::Voter::new(VotingParams { blur_win: MAX_BLUR_WIN, ..Default::default() }).is_ok());
    }
}
