//! The self-describing DROW model (its description; `drow_runtime::model` runs it): an ONNX network whose metadata (`metadata_props["drow"]`,
//! JSON) says how its input was made — cutout parameters, fusion type — and how its output is
//! turned into detections (the tuned voting parameters). The runtime configures itself from the
//! file and refuses input made differently.
//!
//! Contract: input `cutouts` float32 `[N, T, samples]`; outputs `probs` float32 `[N, 4]`
//! (softmax over background, wheelchair, walker, person) and `votes` float32 `[N, 2]`
//! (window-frame offset of the object centre, metres). Paper: "Network Architecture".
//!
//! A DR-SPAAM model (fusion `spaam`, Jia et al. IROS 2020) runs one scan per call and carries
//! its temporal context in a per-beam feature memory ([`MemorySpec`]): inputs `cutouts`
//! `[N, 1, samples]`, `memory` `[N, channels, 1, memory samples]` and `valid` `[1]` (0 for the
//! first scan, which has no memory yet), outputs `probs`, `votes` and `memory_out`, the next
//! scan's `memory`.

use crate::cutout::CutoutParams;
use crate::dataset::Class;
use crate::error::{Error, Result};
use crate::gate::{BeamGate, ScreenSpec};
use crate::voting::VotingParams;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Metadata key holding the model description.
pub const METADATA_KEY: &str = "drow";
/// Version of the metadata format this code reads.
pub const METADATA_FORMAT: &str = "drow-model/1";
/// Output names.
pub const OUTPUT_PROBS: &str = "probs";
pub const OUTPUT_VOTES: &str = "votes";
/// A DR-SPAAM model's memory input and output, and its flag input.
pub const INPUT_CUTOUTS: &str = "cutouts";
pub const INPUT_MEMORY: &str = "memory";
pub const INPUT_MEMORY_VALID: &str = "valid";
pub const OUTPUT_MEMORY: &str = "memory_out";
const CLASSES: [&str; 4] = ["background", "wheelchair", "walker", "person"];

/// Temporal fusion of the network (paper: "Temporal fusion").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fusion {
    /// One scan (T = 1).
    None,
    /// T scans stacked as input channels.
    Early,
    /// Stage 1 shared over time (tied weights), summed before stage 2 (not in the paper: late
    /// fusion's per-scan features at 58% of its cost).
    Mid,
    /// Stages 1-2 shared over time (tied weights), summed before stage 3.
    Late,
    /// DR-SPAAM: one scan per call, the past in a per-beam feature memory fused by spatial
    /// attention ([`MemorySpec`]).
    Spaam,
}

impl Fusion {
    /// The metadata's name of the fusion.
    pub fn name(self) -> &'static str {
        match self {
            Fusion::None => "none",
            Fusion::Early => "early",
            Fusion::Mid => "mid",
            Fusion::Late => "late",
            Fusion::Spaam => "spaam",
        }
    }
}

/// A DR-SPAAM model's memory: `channels x 1 x samples` floats per beam, which the runtime
/// keeps from one scan to the next; the rest says how the network was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MemorySpec {
    pub channels: usize,
    pub samples: usize,
    /// Beams around each beam its attention looks at in the previous scan's memory.
    pub window: usize,
    /// The new features' share of the memory.
    pub alpha: f64,
    pub embedding: usize,
    /// Scans per training sequence.
    pub time_steps: usize,
}

impl MemorySpec {
    /// Floats of memory per beam.
    pub fn per_beam(&self) -> usize {
        self.channels * self.samples
    }
}

/// Everything the model file says about itself.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModelMeta {
    pub format: String,
    #[serde(default)]
    pub architecture: String,
    #[serde(default)]
    pub name: String,
    pub classes: Vec<String>,
    pub cutout: CutoutParams,
    pub fusion: Fusion,
    pub voting: VotingParams,
    #[serde(default)]
    pub quantization: Option<String>,
    #[serde(default)]
    pub trained_on: serde_json::Value,
    #[serde(default)]
    pub training: serde_json::Value,
    #[serde(default)]
    pub metrics: serde_json::Value,
    /// Per-class operating thresholds chosen on validation data (`drow eval --write-thresholds`);
    /// absent in models that were never given any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thresholds: Option<OperatingThresholds>,
    /// The beam gate chosen for the model ([`crate::gate`], `drow tune-gate`); absent: the
    /// network evaluates every beam.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate: Option<BeamGate>,
    /// The screening network chosen for the model ([`crate::gate::ScreenSpec`], `drow
    /// tune-gate --screen`); absent: the model's own network runs on every beam the gate passes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub screen: Option<ScreenSpec>,
    /// How the model was adapted to a site (`drow adapt`): its source model, the recordings
    /// and what was mined from them; absent in models trained on the simulator alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<serde_json::Value>,
    /// The memory of a DR-SPAAM model (fusion `spaam`); absent in every other.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory: Option<MemorySpec>,
}

/// Per-class operating thresholds on a detection's class probability (`probs[class]`, the score
/// `drow eval` ranks that class by): what a user shows by default. Chosen on validation data at
/// each class's peak F1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatingThresholds {
    pub wheelchair: f64,
    pub walker: f64,
    pub person: f64,
    /// How they were chosen, e.g. "peak-F1 at 0.5 m".
    pub chosen_by: String,
    /// On which data (the sequences' names, or a description).
    pub chosen_on: String,
}

impl OperatingThresholds {
    /// The fallback for a model without thresholds: 0.5 for every class.
    pub fn fallback() -> Self {
        OperatingThresholds { wheelchair: 0.5, walker: 0.5, person: 0.5, chosen_by: "fallback (the model has none)".into(), chosen_on: String::new() }
    }

    /// The threshold of a foreground class (background: never shown, 1.0 would still pass 1.0).
    pub fn of(&self, class: Class) -> f64 {
        match class {
            Class::Wheelchair => self.wheelchair,
            Class::Walker => self.walker,
            Class::Person => self.person,
            Class::Background => f64::INFINITY,
        }
    }

    /// True if some foreground class's probability reaches its threshold.
    pub fn accepts(&self, probs: &[f64; 4]) -> bool {
        Class::FOREGROUND.iter().any(|&c| probs[c.index()] >= self.of(c))
    }

    /// Each threshold a probability in [0, 1].
    pub fn validate(&self) -> std::result::Result<(), String> {
        for c in Class::FOREGROUND {
            let t = self.of(c);
            if !(0.0..=1.0).contains(&t) {
                return Err(format!("{} threshold {t} (need a probability in [0, 1])", c.name()));
            }
        }
        Ok(())
    }
}

impl ModelMeta {
    /// The description stored under [`METADATA_KEY`] in the model file `path` (`None`: the file
    /// has no such entry, so it is no DROW model).
    pub fn from_metadata(value: Option<&str>, path: &Path) -> Result<Self> {
        let text = value.ok_or_else(|| Error::format(path, format!("not a DROW model: no '{METADATA_KEY}' metadata")))?;
        Self::from_json(text, path)
    }

    /// Parses and checks the metadata JSON of `path`.
    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        let meta: ModelMeta = serde_json::from_str(text)
            .map_err(|e| Error::format(path, format!("metadata '{METADATA_KEY}' is not a valid DROW model description: {e}")))?;
        if meta.format != METADATA_FORMAT {
            return Err(Error::format(path, format!("metadata format '{}', this runtime reads '{METADATA_FORMAT}'", meta.format)));
        }
        if meta.classes != CLASSES {
            return Err(Error::format(path, format!("classes {:?}, expected {CLASSES:?}", meta.classes)));
        }
        meta.cutout.validate().map_err(|e| Error::format(path, e.to_string()))?;
        meta.voting.validate().map_err(|e| Error::format(path, format!("voting parameters: {e}")))?;
        if let Some(t) = &meta.thresholds {
            t.validate().map_err(|e| Error::format(path, format!("operating thresholds: {e}")))?;
        }
        if let Some(g) = &meta.gate {
            g.validate(&meta.cutout).map_err(|e| Error::format(path, e))?;
        }
        if matches!(meta.fusion, Fusion::None | Fusion::Spaam) && meta.cutout.time_steps != 1 {
            return Err(Error::format(path, format!("fusion '{}' with time_steps = {} (it takes one scan per call)", meta.fusion.name(), meta.cutout.time_steps)));
        }
        match (&meta.memory, meta.fusion) {
            (None, Fusion::Spaam) => return Err(Error::format(path, "a DR-SPAAM model (fusion 'spaam') needs the metadata's 'memory'")),
            (Some(_), f) if f != Fusion::Spaam => return Err(Error::format(path, format!("metadata 'memory' belongs to DR-SPAAM models, not fusion '{}'", f.name()))),
            (Some(m), _) if m.channels == 0 || m.samples == 0 || m.window % 2 == 0 || !(m.alpha > 0.0 && m.alpha <= 1.0) => {
                return Err(Error::format(path, format!("metadata 'memory' {m:?}: need channels and samples >= 1, an odd window, alpha in (0, 1]")))
            }
            _ => {}
        }
        if meta.memory.is_some() && meta.gate.is_some() {
            return Err(Error::format(path, "a DR-SPAAM model keeps every beam's memory, so it cannot have a beam gate"));
        }
        if let Some(s) = &meta.screen {
            s.validate().map_err(|e| Error::format(path, e))?;
            if meta.memory.is_some() {
                return Err(Error::format(path, "a DR-SPAAM model keeps every beam's memory, so it cannot have a screening network"));
            }
        }
        Ok(meta)
    }

    /// Refuses cutouts made with other parameters than the model was trained on.
    pub fn check_cutouts(&self, configured: &CutoutParams, path: &Path) -> Result<()> {
        if *configured != self.cutout {
            return Err(Error::format(
                path,
                format!(
                    "model was trained on cutouts {} but the configured cutouts are {}",
                    self.cutout.to_json(),
                    configured.to_json()
                ),
            ));
        }
        Ok(())
    }
}

/// A shipped model under `models/` by name (e.g. `drow3-t1`), or a path as given.
pub fn resolve_model_path(name_or_path: &str) -> PathBuf {
    let p = PathBuf::from(name_or_path);
    if p.exists() || name_or_path.contains('/') || name_or_path.ends_with(".onnx") {
        return p;
    }
    let shipped = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models")).join(format!("{name_or_path}.onnx"));
    if shipped.exists() {
        shipped
    } else {
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta_json(t: usize, fusion: &str) -> String {
        let cut = CutoutParams { time_steps: t, ..Default::default() };
        format!(
            r#"{{"format":"drow-model/1","architecture":"drow3","name":"x","classes":["background","wheelchair","walker","person"],
               "cutout":{},"fusion":"{fusion}","voting":{}}}"#,
            cut.to_json(),
            VotingParams::default().to_json()
        )
    }

    #[test]
    fn metadata_parses_and_checks() {
        let p = Path::new("m.onnx");
        let m = ModelMeta::from_json(&meta_json(5, "late"), p).unwrap();
        assert_eq!(m.fusion, Fusion::Late);
        assert_eq!(m.cutout.time_steps, 5);
        for fusion in [Fusion::Early, Fusion::Mid] {
            assert_eq!(ModelMeta::from_json(&meta_json(5, fusion.name()), p).unwrap().fusion, fusion);
        }
        let e = ModelMeta::from_json(&meta_json(5, "none"), p).unwrap_err().to_string();
        assert!(e.contains("fusion 'none'"), "{e}");
        let e = ModelMeta::from_json("{}", p).unwrap_err().to_string();
        assert!(e.contains("m.onnx") && e.contains("not a valid DROW model"), "{e}");
    }

    #[test]
    fn a_dr_spaam_model_needs_its_memory_and_nothing_else_has_one() {
        let p = Path::new("m.onnx");
        let memory = r#""memory":{"channels":256,"samples":12,"window":7,"alpha":0.5,"embedding":128,"time_steps":5}"#;
        let with = |json: String, extra: &str| json.strip_suffix('}').unwrap().to_string() + "," + extra + "}";
        let m = ModelMeta::from_json(&with(meta_json(1, "spaam"), memory), p).unwrap();
        assert_eq!(m.fusion, Fusion::Spaam);
        assert_eq!(m.memory.as_ref().map(MemorySpec::per_beam), Some(256 * 12));
        let e = ModelMeta::from_json(&meta_json(1, "spaam"), p).unwrap_err().to_string();
        assert!(e.contains("needs the metadata's 'memory'"), "{e}");
        let e = ModelMeta::from_json(&with(meta_json(1, "none"), memory), p).unwrap_err().to_string();
        assert!(e.contains("not fusion 'none'"), "{e}");
        let e = ModelMeta::from_json(&with(meta_json(5, "spaam"), memory), p).unwrap_err().to_string();
        assert!(e.contains("fusion 'spaam' with time_steps = 5"), "{e}");
        let even = memory.replace("\"window\":7", "\"window\":6");
        let e = ModelMeta::from_json(&with(meta_json(1, "spaam"), &even), p).unwrap_err().to_string();
        assert!(e.contains("an odd window"), "{e}");
    }

    #[test]
    fn operating_thresholds_are_optional_checked_and_accept_per_class() {
        let p = Path::new("m.onnx");
        assert!(ModelMeta::from_json(&meta_json(1, "none"), p).unwrap().thresholds.is_none(), "older models have none");
        let with = |t: &str| meta_json(1, "none").strip_suffix('}').unwrap().to_string() + &format!(r#","thresholds":{t}}}"#);
        let m = ModelMeta::from_json(&with(r#"{"wheelchair":0.4,"walker":0.2,"person":0.6,"chosen_by":"peak-F1 at 0.5 m","chosen_on":"val"}"#), p).unwrap();
        let t = m.thresholds.unwrap();
        assert!(t.accepts(&[0.5, 0.0, 0.25, 0.25]), "walker 0.25 >= 0.2");
        assert!(!t.accepts(&[0.3, 0.1, 0.1, 0.5]), "person 0.5 < 0.6 and nothing else reaches its own");
        assert!(t.accepts(&[0.4, 0.0, 0.0, 0.6]));
        let e = ModelMeta::from_json(&with(r#"{"wheelchair":1.4,"walker":0.2,"person":0.6,"chosen_by":"x","chosen_on":"y"}"#), p).unwrap_err().to_string();
        assert!(e.contains("m.onnx") && e.contains("wheelchair threshold 1.4"), "{e}");
        assert!(OperatingThresholds::fallback().accepts(&[0.5, 0.0, 0.0, 0.5]));
    }

    #[test]
    fn mismatched_cutouts_are_refused() {
        let p = Path::new("m.onnx");
        let m = ModelMeta::from_json(&meta_json(1, "none"), p).unwrap();
        assert!(m.check_cutouts(&CutoutParams::default(), p).is_ok());
        let other = CutoutParams { time_steps: 5, ..Default::default() };
        let e = m.check_cutouts(&other, p).unwrap_err().to_string();
        assert!(e.contains("trained on cutouts") && e.contains("\"time_steps\":5"), "{e}");
    }
}
