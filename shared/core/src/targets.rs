//! Vote targets: what the network learns to predict for every beam (paper Sec. III "DROW
//! Baseline", Eq. 3 — classification and offset regression of the votes).
//!
//! A beam belongs to the closest annotation whose centre lies within that class's radius
//! (wheelchair 0.6 m, walker 0.4 m, person 0.35 m), "closest" meaning the smallest
//! `distance - radius`, with distances between the beam's return and the annotation centre in
//! x/y. Its class is the annotation's, its offset the annotation centre in the beam's window
//! frame ([`crate::geometry::global_to_win`]): `dx = sin(phi_obj - phi_i) * r_obj`,
//! `dy = cos(phi_obj - phi_i) * r_obj - r_i`. Other beams are background with offset (0, 0).
//! Where two annotations tie, the first in wheelchair, walker, person order (and file order
//! within a class) wins, as in the reference's `argmin`.

use crate::dataset::{Class, FrameLabels, Polar};
use crate::error::{Error, Result};
use crate::geometry::{global_to_win, rphi_to_xy};
use crate::sensor::SensorProfile;
use serde::{Deserialize, Serialize};

/// Radius around an annotation centre within which beams are assigned to it, per class.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassRadii {
    /// Wheelchair radius in metres (paper: 0.6).
    pub wheelchair_m: f64,
    /// Walker radius in metres (paper: 0.4).
    pub walker_m: f64,
    /// Person radius in metres (paper: 0.35).
    pub person_m: f64,
}

impl Default for ClassRadii {
    fn default() -> Self {
        ClassRadii { wheelchair_m: 0.6, walker_m: 0.4, person_m: 0.35 }
    }
}

impl ClassRadii {
    /// The radius of a foreground class (0 for background).
    pub fn of(&self, class: Class) -> f64 {
        match class {
            Class::Background => 0.0,
            Class::Wheelchair => self.wheelchair_m,
            Class::Walker => self.walker_m,
            Class::Person => self.person_m,
        }
    }
}

/// Per-beam training targets of one scan.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VoteTargets {
    /// Class of each beam.
    pub classes: Vec<Class>,
    /// Window-frame offset `(dx, dy)` of each beam's object centre; `(0, 0)` for background.
    pub offsets: Vec<[f32; 2]>,
}

impl VoteTargets {
    /// Number of beams assigned to a foreground class.
    pub fn foreground_count(&self) -> usize {
        self.classes.iter().filter(|c| **c != Class::Background).count()
    }
}

/// Vote targets of one scan with the paper's radii (see the module docs).
pub fn vote_targets(sensor: &SensorProfile, ranges: &[f32], labels: &FrameLabels) -> Result<VoteTargets> {
    vote_targets_with(sensor, ranges, labels, &ClassRadii::default())
}

/// Vote targets of one scan with the given radii.
///
/// `ranges` must have the sensor's beam count and be finite (no-returns as 29.96, as the
/// dataset reader delivers them).
pub fn vote_targets_with(sensor: &SensorProfile, ranges: &[f32], labels: &FrameLabels, radii: &ClassRadii) -> Result<VoteTargets> {
    if ranges.len() != sensor.n_beams {
        return Err(Error::Invalid(format!(
            "vote targets: scan has {} beams, sensor {} has {}",
            ranges.len(),
            sensor.name,
            sensor.n_beams
        )));
    }
    if let Some(i) = ranges.iter().position(|r| !r.is_finite()) {
        return Err(Error::Invalid(format!("vote targets: beam {i} has range {}", ranges[i])));
    }
    // (class, polar centre, cartesian centre) of every annotation, in argmin order.
    let objects: Vec<(Class, Polar, (f64, f64))> =
        labels.iter().map(|(class, (r, phi))| (class, (r, phi), rphi_to_xy(r, phi))).collect();
    let mut targets = VoteTargets {
        classes: vec![Class::Background; ranges.len()],
        offsets: vec![[0.0; 2]; ranges.len()],
    };
    for (i, &r) in ranges.iter().enumerate() {
        let (r_i, phi_i) = (r as f64, sensor.beam_angle(i));
        let (x, y) = rphi_to_xy(r_i, phi_i);
        let mut best: Option<(f64, usize)> = None;
        for (k, (class, _, (ox, oy))) in objects.iter().enumerate() {
            let margin = (x - ox).hypot(y - oy) - radii.of(*class);
            if margin < 0.0 && best.is_none_or(|(b, _)| margin < b) {
                best = Some((margin, k));
            }
        }
        if let Some((_, k)) = best {
            let (class, (r_obj, phi_obj), _) = objects[k];
            let (dx, dy) = global_to_win(r_i, phi_i, r_obj, phi_obj);
            targets.classes[i] = class;
            targets.offsets[i] = [dx as f32, dy as f32];
        }
    }
    Ok(targets)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensor(n: usize, fov_deg: f64) -> SensorProfile {
        let mut s = SensorProfile::drow_s300();
        s.n_beams = n;
        s.fov_deg = fov_deg;
        s
    }

    #[test]
    fn beams_on_a_person_get_its_class_and_offset() {
        // 181 beams over 180 degrees: beam 90 looks straight ahead.
        let s = sensor(181, 180.0);
        let mut ranges = vec![10.0f32; 181];
        for r in &mut ranges[88..=92] {
            *r = 2.0;
        }
        let labels = FrameLabels { persons: vec![(2.1, 0.0)], ..Default::default() };
        let t = vote_targets(&s, &ranges, &labels).unwrap();
        for i in 0..181 {
            let expect = if (88..=92).contains(&i) { Class::Person } else { Class::Background };
            assert_eq!(t.classes[i], expect, "beam {i}");
        }
        // Straight ahead, the centre is 0.1 m behind the return.
        let [dx, dy] = t.offsets[90];
        assert!(dx.abs() < 1e-7 && (dy - 0.1).abs() < 1e-6, "{dx} {dy}");
        // Beam 91 is 1 degree left: the centre is to its right (dx < 0 in the window frame).
        let [dx, _] = t.offsets[91];
        let expect = (-(1f64.to_radians())).sin() * 2.1;
        assert!((dx as f64 - expect).abs() < 1e-6);
        assert_eq!(t.offsets[0], [0.0, 0.0]);
        assert_eq!(t.foreground_count(), 5);
    }

    #[test]
    fn closest_by_distance_minus_radius_wins() {
        let s = sensor(181, 180.0);
        let mut ranges = vec![10.0f32; 181];
        ranges[90] = 2.0;
        // Return at (0, 2). Wheelchair centre 0.5 m away (margin -0.1), person 0.3 m away
        // (margin -0.05): the wheelchair is "closer" although farther.
        let labels = FrameLabels {
            wheelchairs: vec![(2.5, 0.0)],
            persons: vec![(2.3, 0.0)],
            ..Default::default()
        };
        let t = vote_targets(&s, &ranges, &labels).unwrap();
        assert_eq!(t.classes[90], Class::Wheelchair);
        // With a smaller wheelchair radius the person wins.
        let radii = ClassRadii { wheelchair_m: 0.45, ..Default::default() };
        let t = vote_targets_with(&s, &ranges, &labels, &radii).unwrap();
        assert_eq!(t.classes[90], Class::Person);
        // Outside every radius: background.
        let far = FrameLabels { walkers: vec![(2.41, 0.0)], ..Default::default() };
        assert_eq!(vote_targets(&s, &ranges, &far).unwrap().classes[90], Class::Background);
    }

    #[test]
    fn bad_scans_are_refused() {
        let s = sensor(5, 90.0);
        let e = vote_targets(&s, &[1.0; 4], &FrameLabels::default()).unwrap_err().to_string();
        assert!(e.contains("4 beams") && e.contains("has 5"), "{e}");
        let e = vote_targets(&s, &[1.0, 1.0, f32::NAN, 1.0, 1.0], &FrameLabels::default()).unwrap_err().to_string();
        assert!(e.contains("beam 2") && e.contains("NaN"), "{e}");
    }
}
