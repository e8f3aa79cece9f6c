//! Static-scene suppression (opt-in, not part of the paper's method): a detection whose
//! supporting returns have stayed in place for the last few seconds is scenery — a table leg,
//! a post, a bin — and its foreground probabilities are scaled down by the share of them that
//! did.
//!
//! One scan cannot tell a round post from a leg, and a five-scan temporal window (0.4-0.7 s)
//! cannot tell it from a person standing still; a few seconds of history can, at a price that
//! this module makes explicit: a person who stands perfectly still for longer than
//! [`StaticSceneParams::horizon_s`] fades out too. Leigh et al.'s joint leg tracker, one of the
//! paper's baselines, makes the same trade with its occupancy grid.
//!
//! The test, per detection at `(x, y)` of the scan at time `t`:
//! - its *support* is the scan's returns within [`StaticSceneParams::radius`] of `(x, y)`;
//! - a supporting return is *in place* in an earlier scan when that scan has a return within
//!   [`StaticSceneParams::range_tolerance`] of it, looked up along the beam it falls on and its
//!   two neighbours, after moving it into that scan's frame with the odometry (zero motion
//!   without odometry);
//! - it is *static* when it was in place in at least [`StaticSceneParams::min_share`] of the
//!   scans of `[t - horizon_s, t)`; until the history covers the whole horizon (at the start,
//!   after a gap or a jump back in time, after a sensor change) nothing is static;
//! - with `s` the static share of the support, the foreground probabilities are scaled by
//!   `1 - s` and the mass taken from them is added to the background.
//!
//! [`StaticScene`] keeps the history; `drow detect --static-scene` and
//! `voting-publisher --static-scene` feed it every scan in time order, so both run this code.

use crate::error::{Error, Result};
use crate::pose::Pose;
use crate::sensor::{is_no_return, SensorProfile};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::Path;
use super::VoteDetection;

/// Parameters of the static-scene test. Missing fields take their defaults (those of
/// `config/static-scene.toml`); unknown fields are an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StaticSceneParams {
    /// How long a return must have stayed in place to count as scenery, seconds.
    pub horizon_s: f64,
    /// How far an earlier return may lie from it and still count as the same, metres.
    pub range_tolerance: f64,
    /// Share of the horizon's scans in which a return must have been in place.
    pub min_share: f64,
    /// Returns within this distance of a detection are its support, metres.
    pub radius: f64,
    /// Most scans kept (bounds memory on fast scanners; a horizon they do not cover disables
    /// the suppression, with a warning).
    pub max_scans: usize,
}

impl Default for StaticSceneParams {
    fn default() -> Self {
        StaticSceneParams { horizon_s: 2.0, range_tolerance: 0.05, min_share: 0.9, radius: 0.3, max_scans: 512 }
    }
}

/// The shipped defaults file, embedded.
pub const DEFAULT_STATIC_SCENE_TOML: &str = include_str!("../../../../config/static-scene.toml");

impl StaticSceneParams {
    /// Parses TOML (as in `config/static-scene.toml`); `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        crate::config::parse_toml(text, path, Self::validate)
    }

    /// Reads a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        crate::config::load_toml(path, Self::validate)
    }

    /// Checks every field; the message names the field at fault.
    pub fn validate(&self) -> std::result::Result<(), String> {
        for (name, v) in [("horizon_s", self.horizon_s), ("range_tolerance", self.range_tolerance), ("radius", self.radius)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} (need a finite value > 0)"));
            }
        }
        if !(self.min_share > 0.0 && self.min_share <= 1.0) {
            return Err(format!("min_share = {} (need a share in (0, 1])", self.min_share));
        }
        if self.max_scans < 2 {
            return Err(format!("max_scans = {} (need at least 2)", self.max_scans));
        }
        Ok(())
    }
}

/// One remembered scan.
struct PastScan {
    stamp_s: f64,
    pose: Pose,
    ranges: Vec<f32>,
}

/// Fewer earlier scans than this in the horizon decide nothing.
const MIN_SCANS: usize = 3;

/// The history of recent scans of one sensor, and the test of [the module](self).
pub struct StaticScene {
    params: StaticSceneParams,
    sensor: Option<SensorProfile>,
    past: VecDeque<PastScan>,
    /// Start of the current unbroken stretch of history.
    since_s: Option<f64>,
    warned_capacity: bool,
    /// The current scan's returns in the ROS sensor frame (x forward, y left), NaN for none.
    points: Vec<(f64, f64)>,
    /// Beam geometry of the current scan.
    beams: Beams,
    /// Per scan of the window: the current sensor frame in its frame, `None` where the robot
    /// has not moved since.
    transforms: Vec<Option<Pose>>,
}

impl StaticScene {
    pub fn new(params: StaticSceneParams) -> Result<Self> {
        params.validate().map_err(|m| Error::Invalid(format!("static scene: {m}")))?;
        Ok(StaticScene {
            params,
            sensor: None,
            past: VecDeque::new(),
            since_s: None,
            warned_capacity: false,
            points: Vec::new(),
            beams: Beams::default(),
            transforms: Vec::new(),
        })
    }

    /// Scales the detections of the scan `ranges` (time `stamp_s`, odometry `pose`, `None`
    /// for zero motion) by how static their support is, then remembers the scan.
    pub fn apply(&mut self, sensor: &SensorProfile, stamp_s: f64, pose: Option<Pose>, ranges: &[f32], dets: &mut [VoteDetection]) -> Result<()> {
        if ranges.len() != sensor.n_beams {
            return Err(Error::Invalid(format!("static scene: {} ranges, but sensor {} has {} beams", ranges.len(), sensor.name, sensor.n_beams)));
        }
        if !stamp_s.is_finite() {
            return Err(Error::Invalid(format!("static scene: scan time {stamp_s} is not finite")));
        }
        self.restart_if_broken(sensor, stamp_s);
        let pose = pose.unwrap_or_else(Pose::identity);
        let window = self.window(stamp_s);
        if window.len() >= MIN_SCANS && !dets.is_empty() {
            self.prepare(sensor, pose, ranges, window.clone());
            for d in dets.iter_mut() {
                let s = self.static_share(ranges, window.clone(), d.x, d.y);
                if s > 0.0 {
                    super::move_to_background(&mut d.probs, s);
                }
            }
        }
        self.remember(sensor, stamp_s, pose, ranges);
        Ok(())
    }

    /// Indices of the remembered scans in `[stamp_s - horizon_s, stamp_s)`; empty until the
    /// history covers the horizon.
    fn window(&self, stamp_s: f64) -> std::ops::Range<usize> {
        let start = stamp_s - self.params.horizon_s;
        if self.since_s.is_none_or(|t| t > start) {
            return 0..0;
        }
        self.past.partition_point(|p| p.stamp_s < start)..self.past.partition_point(|p| p.stamp_s < stamp_s)
    }

    /// The current scan's points and, per scan of the window, where the current sensor frame
    /// lies in that scan's frame (odometry x forward, y left, phi CCW).
    fn prepare(&mut self, sensor: &SensorProfile, pose: Pose, ranges: &[f32], window: std::ops::Range<usize>) {
        self.beams = Beams::of(sensor);
        self.points.clear();
        self.points.extend(ranges.iter().enumerate().map(|(i, &r)| {
            if is_no_return(r) {
                (f64::NAN, f64::NAN)
            } else {
                let phi = sensor.beam_angle(i);
                (r as f64 * phi.cos(), r as f64 * phi.sin())
            }
        }));
        self.transforms.clear();
        self.transforms.extend(self.past.range(window).map(|p| (p.pose != pose).then(|| p.pose.inv_mul(&pose))));
    }

    /// Share of the current returns within `radius` of `(x, y)` (DROW frame) that are static.
    fn static_share(&self, ranges: &[f32], window: std::ops::Range<usize>, x: f64, y: f64) -> f64 {
        let (fx, fy) = crate::geometry::drow_to_ros(x, y);
        let r2 = self.params.radius * self.params.radius;
        let scans = window.len();
        let needed = (self.params.min_share * scans as f64 - 1e-9).ceil() as usize;
        let (mut support, mut still) = (0usize, 0usize);
        for (i, &(px, py)) in self.points.iter().enumerate() {
            let d2 = (px - fx).powi(2) + (py - fy).powi(2);
            if d2.is_nan() || d2 >= r2 {
                continue; // no return, or too far
            }
            support += 1;
            let (mut seen, mut missed) = (0usize, 0usize);
            for (scan, t) in self.past.range(window.clone()).zip(&self.transforms) {
                let found = match t {
                    // No motion since that scan: the same beam, the same range.
                    None => self.beams.has_return_near(&scan.ranges, i as i64, ranges[i] as f64, self.params.range_tolerance),
                    Some(t) => {
                        let q = t.transform_point(&Point2::new(px, py));
                        let beam = ((q.y.atan2(q.x) - self.beams.first) / self.beams.increment).round() as i64;
                        self.beams.has_return_near(&scan.ranges, beam, q.coords.norm(), self.params.range_tolerance)
                    }
                };
                if found {
                    seen += 1;
                    if seen >= needed {
                        break;
                    }
                } else {
                    missed += 1;
                    if missed > scans - needed {
                        break;
                    }
                }
            }
            if seen >= needed {
                still += 1;
            }
        }
        if support == 0 { 0.0 } else { still as f64 / support as f64 }
    }

    /// Starts the history over after a sensor change, a jump back in time or a gap.
    fn restart_if_broken(&mut self, sensor: &SensorProfile, stamp_s: f64) {
        let same_sensor = self.sensor.as_ref().is_some_and(|s| s.n_beams == sensor.n_beams && s.fov_deg == sensor.fov_deg);
        let newest = self.past.back().map(|p| p.stamp_s);
        let broken = !same_sensor || newest.is_none_or(|t| stamp_s < t - self.params.horizon_s || stamp_s - t > max_gap_s(sensor));
        if broken {
            self.past.clear();
            self.sensor = Some(sensor.clone());
            self.since_s = Some(stamp_s);
        }
    }

    /// Keeps the scan, in time order (real-time voting may see frames slightly out of order),
    /// and forgets what the horizon no longer needs.
    fn remember(&mut self, sensor: &SensorProfile, stamp_s: f64, pose: Pose, ranges: &[f32]) {
        let mut scan = if self.past.len() >= self.params.max_scans {
            if !self.warned_capacity && self.past.front().is_some_and(|p| p.stamp_s > stamp_s - self.params.horizon_s) {
                tracing::warn!(
                    "static scene: {} scans cover less than the {} s horizon; raise max_scans or shorten the horizon",
                    self.params.max_scans,
                    self.params.horizon_s
                );
                self.warned_capacity = true;
            }
            // The oldest scan leaves; the stretch of history now starts after it.
            let old = self.past.pop_front().expect("full");
            let front = self.past.front().map_or(stamp_s, |p| p.stamp_s);
            self.since_s = Some(self.since_s.map_or(front, |t| t.max(front)));
            old
        } else {
            PastScan { stamp_s, pose, ranges: Vec::with_capacity(ranges.len()) }
        };
        scan.stamp_s = stamp_s;
        scan.pose = pose;
        scan.ranges.clear();
        scan.ranges.extend_from_slice(ranges);
        let at = self.past.partition_point(|p| p.stamp_s <= stamp_s);
        self.past.insert(at, scan);
        let newest = self.past.back().map_or(stamp_s, |p| p.stamp_s);
        let keep_from = newest - self.params.horizon_s - max_gap_s(sensor);
        while self.past.front().is_some_and(|p| p.stamp_s < keep_from) {
            self.past.pop_front();
        }
    }
}

/// Longest gap between scans that keeps the history unbroken, seconds: a few periods without
/// scans (dropped frames) keep it, a longer gap does not.
fn max_gap_s(sensor: &SensorProfile) -> f64 {
    if sensor.rate_hz > 0.0 { 5.0 / sensor.rate_hz } else { 1.0 }
}

/// The beam geometry the lookups need.
#[derive(Clone, Copy, Debug, Default)]
struct Beams {
    n: i64,
    first: f64,
    increment: f64,
    full_circle: bool,
}

impl Beams {
    fn of(sensor: &SensorProfile) -> Self {
        let increment = sensor.angle_increment();
        Beams {
            n: sensor.n_beams as i64,
            first: sensor.beam_angle(0),
            increment,
            full_circle: sensor.fov_rad() >= std::f64::consts::TAU - 1.5 * increment,
        }
    }

    /// True when `ranges` has a return within `tolerance` of `range` on beam `beam` or a
    /// neighbour (beams past the ends wrap on a full-circle scanner and are absent otherwise).
    fn has_return_near(&self, ranges: &[f32], beam: i64, range: f64, tolerance: f64) -> bool {
        (beam - 1..=beam + 1).any(|j| {
            let j = if self.full_circle { j.rem_euclid(self.n) } else { j };
            (0..self.n).contains(&j) && {
                let rj = ranges[j as usize];
                !is_no_return(rj) && (rj as f64 - range).abs() < tolerance
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f64, y: f64) -> VoteDetection {
        VoteDetection { x, y, probs: [0.2, 0.1, 0.1, 0.6], votes: 5 }
    }

    /// A wall at 6 m and a round object of radius 0.08 m whose centre is at `(x, y)` (DROW).
    fn scan(sensor: &SensorProfile, x: f64, y: f64) -> Vec<f32> {
        (0..sensor.n_beams)
            .map(|i| {
                let phi = sensor.beam_angle(i);
                let (ux, uy) = (-phi.sin(), phi.cos());
                let along = ux * x + uy * y;
                let off2 = x * x + y * y - along * along;
                let r = 0.08f64;
                if along > 0.0 && off2 < r * r { (along - (r * r - off2).sqrt()) as f32 } else { 6.0 }
            })
            .collect()
    }

    fn leigh() -> SensorProfile {
        SensorProfile::load("hokuyo-leigh").unwrap()
    }

    #[test]
    fn an_object_that_stays_put_fades_once_the_horizon_is_covered() {
        let sensor = leigh();
        let mut scene = StaticScene::new(StaticSceneParams::default()).unwrap();
        let ranges = scan(&sensor, 0.5, 2.0);
        let dt = 1.0 / sensor.rate_hz;
        let mut person = Vec::new();
        for k in 0..30 {
            let mut d = [det(0.5, 2.05)];
            scene.apply(&sensor, k as f64 * dt, None, &ranges, &mut d).unwrap();
            person.push(d[0].probs[3]);
            let sum: f64 = d[0].probs.iter().sum();
            assert!((sum - 1.0).abs() < 1e-12, "mass moves to the background, {sum}");
        }
        let covered = (2.0 * sensor.rate_hz).ceil() as usize;
        assert!(person[..covered].iter().all(|&p| p == 0.6), "not before the horizon is covered: {person:?}");
        assert!(person[covered + 1..].iter().all(|&p| p < 1e-12), "then suppressed: {person:?}");
    }

    #[test]
    fn a_walking_leg_is_left_alone() {
        let sensor = leigh();
        let mut scene = StaticScene::new(StaticSceneParams::default()).unwrap();
        let dt = 1.0 / sensor.rate_hz;
        for k in 0..40 {
            let x = -1.0 + 0.1 * k as f64; // 0.75 m/s across the view
            let mut d = [det(x, 2.0)];
            scene.apply(&sensor, k as f64 * dt, None, &scan(&sensor, x, 2.0), &mut d).unwrap();
            assert_eq!(d[0].probs, [0.2, 0.1, 0.1, 0.6], "frame {k}");
        }
    }

    #[test]
    fn odometry_keeps_scenery_in_place_while_the_robot_drives() {
        let sensor = leigh();
        let mut scene = StaticScene::new(StaticSceneParams::default()).unwrap();
        let mut without = StaticScene::new(StaticSceneParams::default()).unwrap();
        let dt = 1.0 / sensor.rate_hz;
        // A post at odometry (3, 0.5); the robot drives along x at 0.5 m/s, turning slowly.
        let (post_x, post_y) = (3.0, 0.5);
        let mut last = [0.0; 4];
        for k in 0..30 {
            let t = k as f64 * dt;
            let pose = crate::pose::pose(0.5 * t, 0.0, 0.05 * t);
            let seen = pose.inverse_transform_point(&Point2::new(post_x, post_y));
            let (fx, fy) = (seen.x, seen.y);
            let (x, y) = (-fy, fx); // ROS -> DROW
            let ranges = scan(&sensor, x, y);
            let mut d = [det(x, y)];
            scene.apply(&sensor, t, Some(pose), &ranges, &mut d).unwrap();
            last = d[0].probs;
            // The same scans without odometry: the post seems to move, so it is never static.
            let mut d = [det(x, y)];
            without.apply(&sensor, t, None, &ranges, &mut d).unwrap();
            assert_eq!(d[0].probs[3], 0.6, "frame {k}");
        }
        assert!(last[3] < 1e-12, "{last:?}");
    }

    #[test]
    fn gaps_jumps_and_sensor_changes_restart_the_history() {
        let sensor = leigh();
        let mut scene = StaticScene::new(StaticSceneParams::default()).unwrap();
        let ranges = scan(&sensor, 0.5, 2.0);
        let dt = 1.0 / sensor.rate_hz;
        let run = |scene: &mut StaticScene, t0: f64, frames: usize| -> f64 {
            let mut d = [det(0.5, 2.05)];
            for k in 0..frames {
                d = [det(0.5, 2.05)];
                scene.apply(&sensor, t0 + k as f64 * dt, None, &ranges, &mut d).unwrap();
            }
            d[0].probs[3]
        };
        assert!(run(&mut scene, 0.0, 30) < 1e-12);
        assert_eq!(run(&mut scene, 100.0, 5), 0.6, "after a gap");
        assert!(run(&mut scene, 100.0 + 5.0 * dt, 25) < 1e-12);
        assert_eq!(run(&mut scene, 10.0, 5), 0.6, "after a jump back (a looping replay)");
        let other = SensorProfile::drow_s300();
        let mut d = [det(0.5, 2.05)];
        scene.apply(&other, 20.0, None, &scan(&other, 0.5, 2.0), &mut d).unwrap();
        assert_eq!(d[0].probs[3], 0.6, "after a sensor change");
    }

    #[test]
    fn bad_input_and_parameters_are_named() {
        let sensor = leigh();
        let mut scene = StaticScene::new(StaticSceneParams::default()).unwrap();
        let e = scene.apply(&sensor, 0.0, None, &[1.0; 10], &mut []).unwrap_err().to_string();
        assert!(e.contains("10 ranges") && e.contains("768"), "{e}");
        let e = scene.apply(&sensor, f64::NAN, None, &vec![1.0; 768], &mut []).unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
        let e = StaticSceneParams::from_toml("min_share = 1.5", Path::new("s.toml")).unwrap_err().to_string();
        assert!(e.contains("s.toml") && e.contains("min_share"), "{e}");
        let e = StaticSceneParams::from_toml("horizon = 2", Path::new("s.toml")).unwrap_err().to_string();
        assert!(e.contains("horizon"), "{e}");
        assert!(StaticScene::new(StaticSceneParams { radius: -1.0, ..Default::default() }).is_err());
    }

    #[test]
    fn defaults_equal_the_shipped_config() {
        let file = StaticSceneParams::from_toml(DEFAULT_STATIC_SCENE_TOML, Path::new("config/static-scene.toml")).unwrap();
        assert_eq!(file, StaticSceneParams::default());
    }
}
