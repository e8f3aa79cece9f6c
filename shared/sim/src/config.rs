//! World presets (`config/worlds/*.toml`) and the annotation policy.

use drow_core::config::Presets;
use drow_core::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use super::furniture::Kind;

/// A closed range `[lo, hi]` to draw uniformly from.
pub type Span = [f64; 2];

/// How a world is generated. Every field has the care-home default; presets override some.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Preset name.
    pub name: String,
    /// Length of the main area (corridor or hall) in metres.
    pub length_m: Span,
    /// Width of the main area.
    pub width_m: Span,
    /// Spacing of doorways / side rooms along each long wall.
    pub room_width_m: Span,
    /// Depth of the side rooms.
    pub room_depth_m: Span,
    /// Probability that a stretch of long wall has a side room (else plain wall).
    pub room_prob: f64,
    /// Probability that a side room opens wide (lounge, alcove) instead of through a door.
    pub alcove_prob: f64,
    /// Door width.
    pub door_width_m: Span,
    /// Probability that a door stands open.
    pub door_open_prob: f64,
    /// Fraction of wall panels that are glass.
    pub glass_prob: f64,
    /// Fraction of wall panels and furniture that are dark (weak returns).
    pub dark_prob: f64,
    /// Pillars per 100 m^2 of main area.
    pub pillars_per_100m2: f64,
    /// Furniture items per metre of main-area wall.
    pub wall_furniture_per_m: f64,
    /// Free-standing furniture items per 100 m^2 of main area.
    pub open_furniture_per_100m2: f64,
    /// Furniture items per side room.
    pub room_furniture: Span,
    /// Small clutter (bags, boxes, shoes) per metre of wall.
    pub clutter_per_m: f64,
    /// Relative frequency of each furniture kind.
    pub furniture: FurnitureMix,
    /// Who is in the world.
    pub people: PeopleConfig,
    /// How the robot moves.
    pub robot: RobotConfig,
}

/// Relative frequencies of furniture kinds (need not sum to 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FurnitureMix {
    /// Four-legged chair.
    pub chair: f64,
    /// Upholstered armchair (a box to the floor).
    pub armchair: f64,
    /// Four-legged table.
    pub table: f64,
    /// Pedestal table: one central column.
    pub pedestal_table: f64,
    /// Three- or four-legged stool.
    pub stool: f64,
    /// Round or square waste bin.
    pub bin: f64,
    /// Potted plant (pot plus leaves).
    pub plant: f64,
    /// Trolley or cart: four thin posts.
    pub trolley: f64,
    /// Single thin pole (coat stand, IV drip stand, lamp).
    pub pole: f64,
    /// Cabinet, sofa or shelf: a box.
    pub cabinet: f64,
    /// Desk with two side panels.
    pub desk: f64,
    /// Office chair: a central column.
    pub office_chair: f64,
    /// Leg-sized posts (3-9 cm radius), one to three in a row. Off in the shipped presets: the
    /// shipped models were trained without them.
    pub post: f64,
}

/// People in the world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PeopleConfig {
    /// Walking persons at any time.
    pub walking: Span,
    /// Standing persons (alone or in groups).
    pub standing: Span,
    /// Persons sitting on chairs.
    pub sitting: Span,
    /// Persons pushing walkers.
    pub walkers: Span,
    /// Wheelchairs.
    pub wheelchairs: Span,
    /// Probability that a wheelchair is pushed by a helper.
    pub wheelchair_pushed_prob: f64,
    /// Probability that a person wears a long coat or dress (one blob, not two legs).
    pub coat_prob: f64,
    /// Probability that a person is a child.
    pub child_prob: f64,
    /// Probability that a walking or standing person is part of a group of 2-4.
    pub group_prob: f64,
    /// Preferred walking speed range (m/s).
    pub speed_mps: Span,
    /// Probability of pausing at a waypoint.
    pub pause_prob: f64,
}

/// Robot motion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Probability that the robot drives in a sequence (else it stands still).
    pub driving_prob: f64,
    /// Driving speed range (m/s).
    pub speed_mps: Span,
    /// Odometry error: translation noise per metre (1 sigma, fraction).
    pub odom_trans_noise: f64,
    /// Odometry error: rotation noise per radian turned.
    pub odom_rot_noise: f64,
    /// Odometry drift: heading drift (radians) per metre driven, 1 sigma of the per-sequence bias.
    pub odom_drift_rad_per_m: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            name: "care-home-aisle".into(),
            length_m: [24.0, 40.0],
            width_m: [2.2, 3.6],
            room_width_m: [2.8, 5.0],
            room_depth_m: [3.0, 5.0],
            room_prob: 0.7,
            alcove_prob: 0.2,
            door_width_m: [0.85, 1.3],
            door_open_prob: 0.7,
            glass_prob: 0.06,
            dark_prob: 0.08,
            pillars_per_100m2: 0.5,
            wall_furniture_per_m: 0.45,
            open_furniture_per_100m2: 3.0,
            room_furniture: [2.0, 7.0],
            clutter_per_m: 0.15,
            furniture: FurnitureMix::default(),
            people: PeopleConfig::default(),
            robot: RobotConfig::default(),
        }
    }
}

impl FurnitureMix {
    /// The relative frequency of one kind; the exhaustive match makes a new kind need a weight.
    pub fn weight(&self, kind: Kind) -> f64 {
        match kind {
            Kind::Chair => self.chair,
            Kind::Armchair => self.armchair,
            Kind::Table => self.table,
            Kind::PedestalTable => self.pedestal_table,
            Kind::Stool => self.stool,
            Kind::Bin => self.bin,
            Kind::Plant => self.plant,
            Kind::Trolley => self.trolley,
            Kind::Pole => self.pole,
            Kind::Cabinet => self.cabinet,
            Kind::Desk => self.desk,
            Kind::OfficeChair => self.office_chair,
            Kind::Post => self.post,
        }
    }

    /// Every kind's weight, in the order of `Kind::ALL`.
    pub fn weights(&self) -> [f64; 13] {
        Kind::ALL.map(|k| self.weight(k))
    }
}

impl Default for FurnitureMix {
    fn default() -> Self {
        FurnitureMix {
            chair: 4.0,
            armchair: 1.5,
            table: 2.0,
            pedestal_table: 1.0,
            stool: 0.8,
            bin: 1.0,
            plant: 1.0,
            trolley: 1.0,
            pole: 1.2,
            cabinet: 1.0,
            desk: 0.2,
            office_chair: 0.3,
            post: 0.0,
        }
    }
}

impl Default for PeopleConfig {
    fn default() -> Self {
        PeopleConfig {
            walking: [2.0, 7.0],
            standing: [0.0, 3.0],
            sitting: [0.0, 3.0],
            walkers: [0.0, 2.5],
            wheelchairs: [0.0, 2.5],
            wheelchair_pushed_prob: 0.35,
            coat_prob: 0.12,
            child_prob: 0.04,
            group_prob: 0.2,
            speed_mps: [0.3, 1.6],
            pause_prob: 0.15,
        }
    }
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            driving_prob: 0.5,
            speed_mps: [0.2, 0.7],
            odom_trans_noise: 0.02,
            odom_rot_noise: 0.03,
            odom_drift_rad_per_m: 0.005,
        }
    }
}

/// Presets shipped in `config/worlds/`, embedded so that no file is needed at run time.
const PRESETS: Presets = Presets {
    kind: "world preset",
    dir: "worlds",
    entries: &[
        ("care-home-aisle", include_str!("../../../config/worlds/care-home-aisle.toml")),
        ("office", include_str!("../../../config/worlds/office.toml")),
        ("open-hall", include_str!("../../../config/worlds/open-hall.toml")),
    ],
};

impl WorldConfig {
    /// Names of the built-in presets; the first is the default.
    pub fn preset_names() -> impl Iterator<Item = &'static str> {
        PRESETS.names()
    }

    /// A built-in preset by name, or a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        PRESETS.load(name_or_path, Self::from_toml)
    }

    /// The default world: the DROW-like care-home aisle.
    pub fn care_home() -> Self {
        Self::load("care-home-aisle").expect("built-in preset parses")
    }

    /// Parses and validates a world TOML.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let w: WorldConfig = toml::from_str(text).map_err(|e| Error::config(path, e.to_string()))?;
        w.validate().map_err(|m| Error::config(path, m))?;
        Ok(w)
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let spans: [(&str, Span, f64); 13] = [
            ("length_m", self.length_m, 4.0),
            ("width_m", self.width_m, 1.5),
            ("room_width_m", self.room_width_m, 1.5),
            ("room_depth_m", self.room_depth_m, 1.5),
            ("door_width_m", self.door_width_m, 0.6),
            ("room_furniture", self.room_furniture, 0.0),
            ("people.walking", self.people.walking, 0.0),
            ("people.standing", self.people.standing, 0.0),
            ("people.sitting", self.people.sitting, 0.0),
            ("people.walkers", self.people.walkers, 0.0),
            ("people.wheelchairs", self.people.wheelchairs, 0.0),
            ("people.speed_mps", self.people.speed_mps, 0.05),
            ("robot.speed_mps", self.robot.speed_mps, 0.0),
        ];
        for (name, [lo, hi], min) in spans {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi && lo >= min) {
                return Err(format!("{name} = [{lo}, {hi}] (need {min} <= lo <= hi)"));
            }
        }
        if self.door_width_m[1] >= self.room_width_m[0] {
            return Err(format!("door_width_m {:?} must be narrower than room_width_m {:?}", self.door_width_m, self.room_width_m));
        }
        let probs = [
            ("room_prob", self.room_prob),
            ("alcove_prob", self.alcove_prob),
            ("door_open_prob", self.door_open_prob),
            ("glass_prob", self.glass_prob),
            ("dark_prob", self.dark_prob),
            ("people.wheelchair_pushed_prob", self.people.wheelchair_pushed_prob),
            ("people.coat_prob", self.people.coat_prob),
            ("people.child_prob", self.people.child_prob),
            ("people.group_prob", self.people.group_prob),
            ("people.pause_prob", self.people.pause_prob),
            ("robot.driving_prob", self.robot.driving_prob),
        ];
        for (name, p) in probs {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} = {p} (need a probability in [0, 1])"));
            }
        }
        let densities = [
            ("pillars_per_100m2", self.pillars_per_100m2),
            ("wall_furniture_per_m", self.wall_furniture_per_m),
            ("open_furniture_per_100m2", self.open_furniture_per_100m2),
            ("clutter_per_m", self.clutter_per_m),
            ("robot.odom_trans_noise", self.robot.odom_trans_noise),
            ("robot.odom_rot_noise", self.robot.odom_rot_noise),
            ("robot.odom_drift_rad_per_m", self.robot.odom_drift_rad_per_m),
        ];
        for (name, d) in densities {
            if !(d.is_finite() && d >= 0.0) {
                return Err(format!("{name} = {d} (need >= 0)"));
            }
        }
        let f = &self.furniture;
        let mix = f.weights();
        if mix.iter().any(|w| !(w.is_finite() && *w >= 0.0)) || mix.iter().sum::<f64>() <= 0.0 {
            return Err("furniture weights must be >= 0 with a positive sum".into());
        }
        Ok(())
    }
}

/// Which frames get labels and when an object counts as seen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LabelPolicy {
    /// Returns an object needs within its class radius to be labelled.
    pub min_returns: usize,
    /// Frames per annotation batch.
    pub batch: u64,
    /// Every how many batches one is labelled.
    pub batch_every: u64,
    /// Every how many frames inside a labelled batch one is labelled.
    pub frame_every: u64,
}

impl Default for LabelPolicy {
    /// The DROW protocol: batches of 100 frames, every 4th batch, every 5th frame (5%).
    fn default() -> Self {
        LabelPolicy { min_returns: 2, batch: 100, batch_every: 4, frame_every: 5 }
    }
}

impl LabelPolicy {
    /// Every `n`th frame of every batch (n = 1: every frame), for dense training labels.
    pub fn every(n: u64) -> Self {
        LabelPolicy { batch_every: 1, frame_every: n.max(1), ..Self::default() }
    }

    /// Whether frame `k` (0-based within its sequence) is labelled.
    pub fn is_labelled(&self, k: u64) -> bool {
        let batch = k / self.batch.max(1);
        batch % self.batch_every.max(1) == 0 && (k % self.batch.max(1)) % self.frame_every.max(1) == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_parse_and_default_is_care_home() {
        for n in WorldConfig::preset_names() {
            assert_eq!(WorldConfig::load(n).unwrap().name, n);
        }
        assert_eq!(WorldConfig::preset_names().next(), Some("care-home-aisle"));
        let e = WorldConfig::load("moon").unwrap_err().to_string();
        assert!(e.contains("office"), "{e}");
    }

    #[test]
    fn bad_world_field_is_named() {
        let e = WorldConfig::from_toml("width_m = [3.0, 1.0]", Path::new("w.toml")).unwrap_err().to_string();
        assert!(e.contains("w.toml") && e.contains("width_m"), "{e}");
        let e = WorldConfig::from_toml("[people]\ncoat_prob = 2.0", Path::new("w.toml")).unwrap_err().to_string();
        assert!(e.contains("people.coat_prob"), "{e}");
        let e = WorldConfig::from_toml("bogus = 1", Path::new("w.toml")).unwrap_err().to_string();
        assert!(e.contains("bogus"), "{e}");
    }

    #[test]
    fn drow_protocol_labels_five_percent() {
        let p = LabelPolicy::default();
        let labelled: Vec<u64> = (0..800).filter(|&k| p.is_labelled(k)).collect();
        assert_eq!(labelled.len(), 40);
        assert_eq!(&labelled[..3], &[0, 5, 10]);
        assert!(labelled.iter().all(|k| (k / 100) % 4 == 0));
        assert_eq!((0..100).filter(|&k| LabelPolicy::every(1).is_labelled(k)).count(), 100);
        assert_eq!((0..100).filter(|&k| LabelPolicy::every(2).is_labelled(k)).count(), 50);
    }
}
