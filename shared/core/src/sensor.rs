//! Scanner geometry: beam angles in the DROW convention and the shipped sensor profiles.
//!
//! Beam 0 is the rightmost; `phi_i = -fov/2 + i * fov/(n-1)`, phi > 0 to the left.

use crate::config::Presets;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Range value that marks "no return" in DROW files.
pub const NO_RETURN: f32 = 29.96;

/// Most beams a profile may have: far above any 2D scanner (a UTM-30LX has 1081), and a bound
/// on what a `.sensor.json` or profile can make a reader allocate per scan (the contract's
/// header carries the count as a `u32`).
pub const MAX_BEAMS: usize = 1 << 16;

/// A scanner's geometry and (for the simulator) its noise model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorProfile {
    pub name: String,
    pub n_beams: usize,
    pub fov_deg: f64,
    pub rate_hz: f64,
    #[serde(default = "default_max_range")]
    pub max_range_m: f64,
    #[serde(default = "default_height")]
    pub mount_height_m: f64,
    #[serde(default)]
    pub range_noise_m: f64,
    #[serde(default)]
    pub range_noise_per_m: f64,
    #[serde(default)]
    pub range_resolution_m: f64,
    #[serde(default)]
    pub dropout: f64,
    /// Chance that a depth edge yields a mixed pixel (a return between both surfaces).
    #[serde(default = "default_mixed_pixel_prob")]
    pub mixed_pixel_prob: f64,
}

fn default_max_range() -> f64 {
    NO_RETURN as f64
}
fn default_height() -> f64 {
    0.37
}
fn default_mixed_pixel_prob() -> f64 {
    0.1
}

/// Profiles shipped in `config/sensors/`, embedded so that no file is needed at run time.
const BUILTIN: Presets = Presets {
    kind: "sensor profile",
    dir: "sensors",
    entries: &[
        ("sick-s300", include_str!("../../../config/sensors/sick-s300.toml")),
        ("hokuyo-leigh", include_str!("../../../config/sensors/hokuyo-leigh.toml")),
        ("hokuyo-utm30lx", include_str!("../../../config/sensors/hokuyo-utm30lx.toml")),
        ("generic-360", include_str!("../../../config/sensors/generic-360.toml")),
    ],
};

/// The `.sensor.json` written beside a DROW sequence.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SensorJson {
    pub n_points: usize,
    pub fov_deg: f64,
    pub rate_hz: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_range_m: Option<f64>,
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl SensorProfile {
    /// Names of the built-in profiles.
    pub fn builtin_names() -> impl Iterator<Item = &'static str> {
        BUILTIN.names()
    }

    /// A built-in profile by name, or a TOML file if `name_or_path` is a path.
    pub fn load(name_or_path: &str) -> Result<Self> {
        BUILTIN.load(name_or_path, Self::from_toml)
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let p: SensorProfile = toml::from_str(text).map_err(|e| Error::config(path, e.to_string()))?;
        p.validate().map_err(|m| Error::config(path, m))?;
        Ok(p)
    }

    fn validate(&self) -> std::result::Result<(), String> {
        if !(2..=MAX_BEAMS).contains(&self.n_beams) {
            return Err(format!("n_beams = {} (need 2 to {MAX_BEAMS})", self.n_beams));
        }
        if !(self.fov_deg > 0.0 && self.fov_deg <= 360.0) {
            return Err(format!("fov_deg = {} (need 0 < fov <= 360)", self.fov_deg));
        }
        if !(self.rate_hz > 0.0) {
            return Err(format!("rate_hz = {} (need > 0)", self.rate_hz));
        }
        Ok(())
    }

    /// The DROW dataset's SICK S300, the default geometry of a sequence without `.sensor.json`.
    pub fn drow_s300() -> Self {
        Self::load("sick-s300").expect("built-in profile parses")
    }

    /// Reads a sequence's `.sensor.json`; its geometry overrides the S300 defaults.
    pub fn from_sensor_json(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse_sensor_json(&text, path)
    }

    /// Parses the text of a `.sensor.json` (see [`SensorProfile::from_sensor_json`]); `path`
    /// names it in errors and, without a `name` field, gives the profile its name.
    pub fn parse_sensor_json(text: &str, path: &Path) -> Result<Self> {
        let j: SensorJson = serde_json::from_str(text).map_err(|e| Error::format(path, e.to_string()))?;
        let mut p = Self::drow_s300();
        p.name = j.name.unwrap_or_else(|| path.file_name().unwrap_or_default().to_string_lossy().into_owned());
        p.n_beams = j.n_points;
        p.fov_deg = j.fov_deg;
        p.rate_hz = j.rate_hz;
        if let Some(m) = j.max_range_m {
            p.max_range_m = m;
        }
        p.validate().map_err(|m| Error::format(path, m))?;
        Ok(p)
    }

    pub fn to_sensor_json(&self) -> SensorJson {
        SensorJson {
            n_points: self.n_beams,
            fov_deg: self.fov_deg,
            rate_hz: self.rate_hz,
            name: Some(self.name.clone()),
            max_range_m: Some(self.max_range_m),
            extra: Default::default(),
        }
    }

    pub fn fov_rad(&self) -> f64 {
        self.fov_deg.to_radians()
    }

    /// Angle between neighbouring beams, `fov / (n - 1)`.
    pub fn angle_increment(&self) -> f64 {
        self.fov_rad() / (self.n_beams - 1) as f64
    }

    /// Angle of beam `i`.
    #[inline]
    pub fn beam_angle(&self, i: usize) -> f64 {
        -self.fov_rad() / 2.0 + i as f64 * self.angle_increment()
    }

    /// Every beam's angle.
    pub fn beam_angles(&self) -> Vec<f64> {
        (0..self.n_beams).map(|i| self.beam_angle(i)).collect()
    }
}

/// True for a range that is not a real return (29.96 marker, NaN, inf, <= 0).
#[inline]
pub fn is_no_return(r: f32) -> bool {
    !r.is_finite() || r <= 0.0 || (r - NO_RETURN).abs() < 1e-4 || r > NO_RETURN
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_profiles_parse() {
        for n in SensorProfile::builtin_names() {
            let p = SensorProfile::load(n).unwrap();
            assert_eq!(p.name, n);
        }
        let s = SensorProfile::drow_s300();
        assert_eq!(s.n_beams, 450);
        assert!((s.angle_increment().to_degrees() - 0.5).abs() < 1e-12);
        assert!((s.beam_angle(0) + s.beam_angle(449)).abs() < 1e-12);
        assert!(s.beam_angle(0) < 0.0, "beam 0 is the rightmost");
    }

    #[test]
    fn unknown_profile_names_the_choices() {
        let e = SensorProfile::load("nope").unwrap_err().to_string();
        assert!(e.contains("sick-s300"), "{e}");
    }

    #[test]
    fn bad_profile_field_is_named() {
        let e = SensorProfile::from_toml("name='x'\nn_beams=1\nfov_deg=90\nrate_hz=1", Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("n_beams"), "{e}");
        let e = SensorProfile::from_toml("name='x'\nn_beams=10\nfov_deg=90\nrate_hz=1\nbogus=2", Path::new("y.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bogus"), "{e}");
    }

    /// A `.sensor.json` claiming 10^15 beams passed validation and made the scan reader reserve
    /// 4 PB per line (`fuzz/corpus/sensor_json/review-n-points-1e15.sensor.json`).
    #[test]
    fn absurd_beam_counts_are_refused() {
        let json = r#"{"n_points": 1000000000000000, "fov_deg": 270, "rate_hz": 40}"#;
        let e = SensorProfile::parse_sensor_json(json, Path::new("a.sensor.json")).unwrap_err().to_string();
        assert!(e.contains("a.sensor.json") && e.contains("n_beams"), "{e}");
        let p = SensorProfile::parse_sensor_json(r#"{"n_points": 1081, "fov_deg": 270, "rate_hz": 40}"#, Path::new("b.sensor.json")).unwrap();
        assert_eq!((p.n_beams, p.name.as_str()), (1081, "b.sensor.json"));
        let e = SensorProfile::from_toml("name='x'\nn_beams=65537\nfov_deg=90\nrate_hz=1", Path::new("x.toml")).unwrap_err().to_string();
        assert!(e.contains("n_beams"), "{e}");
    }
}
