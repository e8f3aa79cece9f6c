//! Tracks: the detections of successive scans joined into objects with identities and
//! velocities, in the odometry frame (where what never moves stays put while the robot drives).
//!
//! Per frame: every track's constant-velocity Kalman filter predicts to the frame's time; the
//! detections within `gate_m` of a prediction are assigned globally (Kuhn-Munkres on the
//! distances, `pathfinding`'s solver); a matched track is corrected and its class distribution
//! smoothed; an unmatched confident detection starts a tentative track; a track is confirmed once
//! `confirm_hits` of its last `confirm_window` frames supported it, and deleted after
//! `max_coast_s` without support.
//!
//! Each track's **score** grows with its support and with evidence of motion: the foreground
//! probability of its smoothed class distribution, times the share of supported frames in its
//! window, times a motion factor that is 1 once the track got `moved_m` from where it was born
//! and otherwise fades with the track's age (`still_fade_s`). On real rooms most false persons
//! sit on furniture, whose detections recur at the same place scan after scan; this is the
//! evidence a single scan cannot give.
//!
//! **Several scanners.** Each scan comes with its [`Viewpoint`]: the robot's odometry pose, the
//! scanner's mounting pose on the robot and its field of view. Scans of different scanners are
//! fed in arrival order; one up to `max_time_back_s` older than the newest is fused as if it were
//! simultaneous, and a track outside a scanner's field of view is neither supported nor refuted
//! by that scan (its M-of-N window does not move).
//!
//! Bad input: a detection with a non-finite position or distribution is skipped (counted); a
//! frame older than the last one by more than `max_time_back_s`, or odometry that jumps by more
//! than `max_odometry_jump_m`, resets the tracks (a warning, counted) instead of corrupting them.

use crate::assignment::assign_within;
use crate::config::{load_toml, parse_toml};
use crate::dataset::Sequence;
use crate::detections::Detection;
use crate::error::Result;
use crate::geometry::{drow_to_ros, ros_to_drow};
use crate::pose::Pose;
use nalgebra::{Matrix2, Matrix2x4, Matrix4, Point2, Vector2, Vector4};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The tracker's parameters (`config/tracker.toml`, embedded as the defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerParams {
    pub min_confidence: f64,
    pub gate_m: f64,
    pub accel_noise: f64,
    pub measurement_noise_m: f64,
    pub initial_speed_sigma: f64,
    pub confirm_hits: u32,
    pub confirm_window: u32,
    pub max_coast_s: f64,
    pub class_smoothing: f64,
    pub moved_m: f64,
    pub still_fade_s: f64,
    pub max_odometry_jump_m: f64,
    pub max_time_back_s: f64,
}

/// The shipped defaults file, embedded.
pub const DEFAULT_TRACKER_TOML: &str = include_str!("../../../config/tracker.toml");

impl Default for TrackerParams {
    fn default() -> Self {
        Self::from_toml(DEFAULT_TRACKER_TOML, Path::new("config/tracker.toml (embedded)")).expect("the embedded tracker defaults are valid")
    }
}

impl TrackerParams {
    /// Parses TOML (as in `config/tracker.toml`); `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        parse_toml(text, path, Self::validate)
    }

    /// Reads a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        load_toml(path, Self::validate)
    }

    /// Checks every field; the message names the field at fault.
    pub fn validate(&self) -> std::result::Result<(), String> {
        for (name, v) in [
            ("gate_m", self.gate_m),
            ("accel_noise", self.accel_noise),
            ("measurement_noise_m", self.measurement_noise_m),
            ("initial_speed_sigma", self.initial_speed_sigma),
            ("max_coast_s", self.max_coast_s),
            ("moved_m", self.moved_m),
            ("still_fade_s", self.still_fade_s),
            ("max_odometry_jump_m", self.max_odometry_jump_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} (need a finite value > 0)"));
            }
        }
        if !(self.max_time_back_s.is_finite() && self.max_time_back_s >= 0.0) {
            return Err(format!("max_time_back_s = {} (need a finite value >= 0)", self.max_time_back_s));
        }
        for (name, v) in [("min_confidence", self.min_confidence), ("class_smoothing", self.class_smoothing)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} = {v} (need a share in [0, 1])"));
            }
        }
        if self.confirm_window == 0 || self.confirm_window > 32 || self.confirm_hits == 0 || self.confirm_hits > self.confirm_window {
            return Err(format!(
                "confirm_hits = {}, confirm_window = {} (need 1 <= hits <= window <= 32)",
                self.confirm_hits, self.confirm_window
            ));
        }
        Ok(())
    }
}

/// One detection handed to the tracker: its position in the sensor frame (ROS convention: x
/// forward, y left, metres) and its class distribution (background, wheelchair, walker, person).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackInput {
    pub x: f64,
    pub y: f64,
    pub probs: [f64; 4],
}

/// What a scanner can see, in its own frame (ROS convention): beams from `angle_min` to
/// `angle_max` (radians, counter-clockwise from straight ahead) out to `range_max` metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldOfView {
    pub angle_min: f64,
    pub angle_max: f64,
    pub range_max: f64,
}

impl FieldOfView {
    /// A field of view centred on straight ahead.
    pub fn centred(fov_rad: f64, range_max: f64) -> Self {
        FieldOfView { angle_min: -fov_rad / 2.0, angle_max: fov_rad / 2.0, range_max }
    }

    /// True if a point of the sensor frame lies inside.
    pub fn contains(&self, p: &Vector2<f64>) -> bool {
        let angle = p.y.atan2(p.x);
        p.norm() <= self.range_max && angle >= self.angle_min && angle <= self.angle_max
    }
}

/// Where and when one scan was taken: what the tracker needs besides its detections.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viewpoint {
    /// Time of the scan, seconds (any origin, the same for every scanner).
    pub stamp_s: f64,
    /// The robot's pose in the odometry frame (identity without odometry).
    pub odom: Pose,
    /// The scanner's mounting pose on the robot (identity: the scanner is the robot's origin).
    pub mount: Pose,
    /// What the scanner sees; `None`: tracks anywhere count as seen or missed.
    pub field_of_view: Option<FieldOfView>,
}

impl Viewpoint {
    /// A scan at `stamp_s` from a scanner at the robot's origin, the robot at `odom`.
    pub fn at(stamp_s: f64, odom: Pose) -> Self {
        Viewpoint { stamp_s, odom, mount: Pose::identity(), field_of_view: None }
    }

    /// The scanner's pose in the odometry frame.
    pub fn sensor_pose(&self) -> Pose {
        self.odom * self.mount
    }
}

/// A track's life stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackState {
    /// Too few supported frames yet.
    Tentative,
    /// `confirm_hits` of `confirm_window` frames supported it.
    Confirmed,
}

/// One tracked object.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Identity, unique over the tracker's life (also across resets).
    pub id: u64,
    pub state: TrackState,
    /// Kalman state in the odometry frame: x, y (m), vx, vy (m/s).
    state_vector: Vector4<f64>,
    covariance: Matrix4<f64>,
    /// Smoothed class distribution.
    pub probs: [f64; 4],
    /// Frames with a detection, in all.
    pub hits: u32,
    /// Which of the last frames had a detection (bit 0: the newest).
    support: u32,
    /// Time the track was born and last had a detection, seconds.
    pub born_s: f64,
    pub last_seen_s: f64,
    /// Where it was born, and the farthest its filtered position has been from there, metres.
    birth: Vector2<f64>,
    pub max_displacement_m: f64,
    /// Support and motion, see [the module](self).
    pub score: f64,
}

impl Track {
    /// Position in the odometry frame, metres.
    pub fn position(&self) -> Vector2<f64> {
        self.state_vector.fixed_rows::<2>(0).into()
    }

    /// Velocity in the odometry frame, m/s.
    pub fn velocity(&self) -> Vector2<f64> {
        self.state_vector.fixed_rows::<2>(2).into()
    }

    /// Covariance of the position, m^2.
    pub fn position_covariance(&self) -> Matrix2<f64> {
        self.covariance.fixed_view::<2, 2>(0, 0).into()
    }

    /// Covariance of the velocity, (m/s)^2.
    pub fn velocity_covariance(&self) -> Matrix2<f64> {
        self.covariance.fixed_view::<2, 2>(2, 2).into()
    }

    /// Position and velocity in the sensor frame of `sensor_pose` (ROS convention).
    pub fn in_sensor_frame(&self, sensor_pose: &Pose) -> (Vector2<f64>, Vector2<f64>) {
        let p = sensor_pose.inverse_transform_point(&Point2::from(self.position()));
        (p.coords, sensor_pose.rotation.inverse_transform_vector(&self.velocity()))
    }

}

/// What one frame did, for logs and counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameReport {
    pub matched: usize,
    pub started: usize,
    pub deleted: usize,
    /// Detections skipped for a non-finite position or distribution.
    pub skipped: usize,
    /// The tracks were reset (time went back, or the odometry jumped).
    pub reset: bool,
}

/// The tracker of one odometry frame.
pub struct Tracker {
    params: TrackerParams,
    tracks: Vec<Track>,
    next_id: u64,
    last: Option<(f64, Pose)>,
    /// Resets since the start.
    pub resets: u64,
}

impl Tracker {
    pub fn new(params: TrackerParams) -> Result<Self> {
        params.validate().map_err(|m| crate::Error::Invalid(format!("tracker: {m}")))?;
        Ok(Tracker { params, tracks: Vec::new(), next_id: 1, last: None, resets: 0 })
    }

    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    /// The current tracks, tentative and confirmed.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Drops every track (identities keep counting up).
    pub fn reset(&mut self) {
        self.tracks.clear();
        self.last = None;
        self.resets += 1;
    }

    /// Advances to the scan taken at `view` with that scan's detections (sensor frame).
    pub fn update(&mut self, view: &Viewpoint, detections: &[TrackInput]) -> FrameReport {
        let mut report = FrameReport::default();
        let stamp_s = view.stamp_s;
        if let Some((t, odom)) = self.last {
            let jump = (view.odom.translation.vector - odom.translation.vector).norm();
            if !stamp_s.is_finite() || stamp_s < t - self.params.max_time_back_s || jump > self.params.max_odometry_jump_m {
                tracing::warn!(
                    "tracker: frame at {stamp_s} s after {t} s, odometry moved {jump:.2} m: resetting {} track(s)",
                    self.tracks.len()
                );
                self.reset();
                report.reset = true;
            }
        }
        if !stamp_s.is_finite() {
            return report;
        }
        // A scan slightly older than the newest (another scanner's) is fused as simultaneous.
        let (dt, now) = match self.last {
            Some((t, _)) => ((stamp_s - t).max(0.0), stamp_s.max(t)),
            None => (0.0, stamp_s),
        };
        self.last = Some((now, view.odom));
        let sensor_pose = view.sensor_pose();
        for track in &mut self.tracks {
            predict(track, dt, self.params.accel_noise);
            if view.field_of_view.is_none_or(|fov| fov.contains(&track.in_sensor_frame(&sensor_pose).0)) {
                track.support <<= 1;
            }
        }

        let mut points = Vec::with_capacity(detections.len());
        for d in detections {
            if !(d.x.is_finite() && d.y.is_finite() && d.probs.iter().all(|p| p.is_finite())) {
                report.skipped += 1;
                continue;
            }
            if 1.0 - d.probs[0] < self.params.min_confidence {
                continue;
            }
            points.push((sensor_pose.transform_point(&Point2::new(d.x, d.y)).coords, d.probs));
        }

        let assigned = self.assign(&points);
        let mut used = vec![false; points.len()];
        for (track, det) in self.tracks.iter_mut().zip(&assigned) {
            if let Some(j) = *det {
                used[j] = true;
                correct(track, &points[j].0, self.params.measurement_noise_m);
                smooth(&mut track.probs, &points[j].1, self.params.class_smoothing);
                track.support |= 1;
                track.hits += 1;
                track.last_seen_s = now;
                report.matched += 1;
            }
        }
        let before = self.tracks.len();
        let max_coast = self.params.max_coast_s;
        self.tracks.retain(|t| now - t.last_seen_s <= max_coast);
        report.deleted = before - self.tracks.len();
        for (j, (p, probs)) in points.iter().enumerate() {
            if !used[j] {
                let track = self.born(*p, *probs, now);
                self.tracks.push(track);
                report.started += 1;
            }
        }
        let window_mask = if self.params.confirm_window == 32 { u32::MAX } else { (1u32 << self.params.confirm_window) - 1 };
        for track in &mut self.tracks {
            let recent = (track.support & window_mask).count_ones();
            if recent >= self.params.confirm_hits {
                track.state = TrackState::Confirmed;
            }
            track.max_displacement_m = track.max_displacement_m.max((track.position() - track.birth).norm());
            let moved = (track.max_displacement_m / self.params.moved_m).min(1.0);
            let still = (-(now - track.born_s) / self.params.still_fade_s).exp();
            let motion = moved + (1.0 - moved) * still;
            let support = f64::from(recent) / f64::from(self.params.confirm_window);
            track.score = (1.0 - track.probs[0]) * support * motion;
        }
        report
    }

    /// For each track, the detection it is assigned (globally cheapest, within the gate).
    fn assign(&self, points: &[(Vector2<f64>, [f64; 4])]) -> Vec<Option<usize>> {
        let positions: Vec<Vector2<f64>> = self.tracks.iter().map(Track::position).collect();
        assign_within(positions.len(), points.len(), self.params.gate_m, |i, j| (positions[i] - points[j].0).norm())
    }

    fn born(&mut self, p: Vector2<f64>, probs: [f64; 4], stamp_s: f64) -> Track {
        let id = self.next_id;
        self.next_id += 1;
        let (r2, v2) = (self.params.measurement_noise_m.powi(2), self.params.initial_speed_sigma.powi(2));
        Track {
            id,
            state: TrackState::Tentative,
            state_vector: Vector4::new(p.x, p.y, 0.0, 0.0),
            covariance: Matrix4::from_diagonal(&Vector4::new(r2, r2, v2, v2)),
            probs,
            hits: 1,
            support: 1,
            born_s: stamp_s,
            last_seen_s: stamp_s,
            birth: p,
            max_displacement_m: 0.0,
            score: 0.0,
        }
    }
}

/// One track in one frame, as `drow track` writes it (JSON lines).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackRecord {
    /// Sequence file name without extension, and the scan's `seq`.
    pub sequence: String,
    pub seq: u64,
    pub id: u64,
    pub state: TrackState,
    /// Position in the sensor frame, DROW convention (x right, y forward), metres.
    pub x: f64,
    pub y: f64,
    /// Position (m) and velocity (m/s) in the odometry frame.
    pub x_odom: f64,
    pub y_odom: f64,
    pub vx: f64,
    pub vy: f64,
    /// Smoothed class distribution, and the score ([the module](self)).
    pub probs: [f64; 4],
    pub score: f64,
    /// Supported frames, and seconds since the track was born.
    pub hits: u32,
    pub age_s: f64,
}

impl TrackRecord {
    /// A track at `now_s` as seen from the scanner at `sensor_pose` in frame `seq` of `sequence`.
    pub fn from_track(sequence: &str, seq: u64, track: &Track, sensor_pose: &Pose, now_s: f64) -> Self {
        let (p, _) = track.in_sensor_frame(sensor_pose);
        let (x, y) = ros_to_drow(p.x, p.y);
        let (po, v) = (track.position(), track.velocity());
        TrackRecord {
            sequence: sequence.to_string(),
            seq,
            id: track.id,
            state: track.state,
            x,
            y,
            x_odom: po.x,
            y_odom: po.y,
            vx: v.x,
            vy: v.y,
            probs: track.probs,
            score: track.score,
            hits: track.hits,
            age_s: now_s - track.born_s,
        }
    }

    /// The track as a detection that `drow eval` scores: its position, and its smoothed class
    /// distribution with the foreground scaled by support and motion (so each class's score is
    /// its probability times the evidence), the rest on the background.
    pub fn as_detection(&self) -> Detection {
        let foreground = 1.0 - self.probs[0];
        let evidence = if foreground > 0.0 { self.score / foreground } else { 0.0 };
        let mut probs = self.probs.map(|p| p * evidence);
        probs[0] = 1.0 - probs[1..].iter().sum::<f64>();
        Detection { sequence: self.sequence.clone(), seq: self.seq, x: self.x, y: self.y, probs, votes: None }
    }
}

/// How [`track_sequence`] went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SequenceReport {
    pub frames: usize,
    /// Frames of the sequence that had detections in the input.
    pub frames_with_detections: usize,
    pub tracks: u64,
    pub resets: u64,
    pub skipped: usize,
}

/// Tracks every scan of `seq` (its time stamps, and its odometry where it has one) through the
/// detections of its frames (`detections`: DROW-frame positions, any order, frames without one
/// are frames with nothing seen); one record per track and frame.
pub fn track_sequence(seq: &Sequence, detections: &[&Detection], params: &TrackerParams) -> Result<(Vec<TrackRecord>, SequenceReport)> {
    let mut by_row: Vec<Vec<TrackInput>> = vec![Vec::new(); seq.scans.len()];
    for d in detections {
        let row = seq
            .row_of_seq(d.seq)
            .ok_or_else(|| crate::Error::Invalid(format!("{}: a detection of seq {} names no scan of the sequence", seq.name, d.seq)))?;
        let (x, y) = drow_to_ros(d.x, d.y);
        by_row[row].push(TrackInput { x, y, probs: d.probs });
    }
    let mut tracker = Tracker::new(params.clone())?;
    let mut report = SequenceReport { frames: seq.scans.len(), ..Default::default() };
    let mut out = Vec::new();
    let field_of_view = Some(FieldOfView::centred(seq.sensor.fov_rad(), seq.sensor.max_range_m));
    for (row, dets) in by_row.iter().enumerate() {
        let scan = &seq.scans[row];
        let view = Viewpoint { field_of_view, ..Viewpoint::at(scan.time, seq.pose_at(row).unwrap_or_else(Pose::identity)) };
        report.frames_with_detections += usize::from(!dets.is_empty());
        report.skipped += tracker.update(&view, dets).skipped;
        let pose = view.sensor_pose();
        out.extend(tracker.tracks().iter().map(|t| TrackRecord::from_track(&seq.name, scan.seq, t, &pose, scan.time)));
    }
    report.tracks = tracker.next_id - 1;
    report.resets = tracker.resets;
    Ok((out, report))
}

/// Constant-velocity prediction over `dt` seconds with white-noise acceleration `q` (m/s^2).
fn predict(track: &mut Track, dt: f64, q: f64) {
    if dt <= 0.0 {
        return;
    }
    let mut f = Matrix4::identity();
    f[(0, 2)] = dt;
    f[(1, 3)] = dt;
    let (a, b, c) = (dt.powi(4) / 4.0, dt.powi(3) / 2.0, dt * dt);
    let noise = q * q
        * Matrix4::new(
            a, 0.0, b, 0.0, //
            0.0, a, 0.0, b, //
            b, 0.0, c, 0.0, //
            0.0, b, 0.0, c,
        );
    track.state_vector = f * track.state_vector;
    track.covariance = f * track.covariance * f.transpose() + noise;
}

/// Kalman correction with a position measurement `z` of noise `r` (1 sigma, m).
fn correct(track: &mut Track, z: &Vector2<f64>, r: f64) {
    let h = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
    let s = h * track.covariance * h.transpose() + Matrix2::identity() * (r * r);
    let Some(s_inv) = s.try_inverse() else { return };
    let gain = track.covariance * h.transpose() * s_inv;
    track.state_vector += gain * (z - h * track.state_vector);
    // Joseph form: stays symmetric positive definite under rounding.
    let i_kh = Matrix4::identity() - gain * h;
    track.covariance = i_kh * track.covariance * i_kh.transpose() + gain * (Matrix2::identity() * (r * r)) * gain.transpose();
}

/// `probs` moved a share `alpha` towards `new`.
fn smooth(probs: &mut [f64; 4], new: &[f64; 4], alpha: f64) {
    for (p, n) in probs.iter_mut().zip(new) {
        *p += alpha * (n - *p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::pose;

    fn person(x: f64, y: f64) -> TrackInput {
        TrackInput { x, y, probs: [0.1, 0.0, 0.0, 0.9] }
    }

    fn params() -> TrackerParams {
        TrackerParams::default()
    }

    #[test]
    fn defaults_are_the_shipped_file_and_bad_values_are_named() {
        let p = params();
        assert_eq!((p.confirm_hits, p.confirm_window), (3, 5));
        let e = TrackerParams::from_toml(&DEFAULT_TRACKER_TOML.replace("gate_m = 0.6", "gate_m = -1"), Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("t.toml") && e.contains("gate_m = -1"), "{e}");
        let e = TrackerParams::from_toml(&DEFAULT_TRACKER_TOML.replace("confirm_hits = 3", "confirm_hits = 9"), Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("confirm_hits = 9"), "{e}");
    }

    #[test]
    fn a_walker_keeps_one_identity_and_its_velocity_is_estimated() {
        let mut t = Tracker::new(params()).unwrap();
        let dt = 0.08;
        for k in 0..40 {
            let time = k as f64 * dt;
            // 1.2 m/s along y, and a second person standing still 3 m to the side.
            t.update(&Viewpoint::at(time, Pose::identity()), &[person(1.0, 1.2 * time), person(-2.0, 2.0)]);
        }
        assert_eq!(t.tracks().len(), 2, "{:?}", t.tracks());
        let walker = t.tracks().iter().find(|tr| tr.position().x > 0.0).unwrap();
        assert_eq!(walker.id, 1);
        assert_eq!(walker.state, TrackState::Confirmed);
        let v = walker.velocity();
        assert!((v.y - 1.2).abs() < 0.1 && v.x.abs() < 0.1, "velocity {v:?}");
        let still = t.tracks().iter().find(|tr| tr.position().x < 0.0).unwrap();
        assert!(walker.score > 0.8, "a walking person keeps a high score: {}", walker.score);
        assert!(still.score < 0.6 * walker.score, "a blob that stays put fades: {} vs {}", still.score, walker.score);
    }

    #[test]
    fn a_person_who_stops_after_walking_keeps_the_score_a_static_blob_loses() {
        let mut t = Tracker::new(params()).unwrap();
        let dt = 0.1;
        for k in 0..100 {
            let time = k as f64 * dt;
            let y = (time.min(2.0)) * 1.0; // walks 2 m, then stands for 8 s
            t.update(&Viewpoint::at(time, Pose::identity()), &[person(0.5, y), person(3.0, 3.0)]);
        }
        let (stopped, blob) = (&t.tracks()[0], &t.tracks()[1]);
        assert!(stopped.max_displacement_m > 1.5);
        assert!(stopped.score > 0.8 && blob.score < 0.1, "stopped {} blob {}", stopped.score, blob.score);
    }

    #[test]
    fn tracks_live_in_the_odometry_frame_while_the_robot_drives() {
        let mut t = Tracker::new(params()).unwrap();
        // A post at odometry (4, 1); the robot drives along x and turns: the post's sensor-frame
        // position changes every scan, its track must not move.
        for k in 0..30 {
            let time = k as f64 * 0.1;
            let robot = pose(0.3 * time, 0.0, 0.1 * time);
            let seen = robot.inverse_transform_point(&Point2::new(4.0, 1.0));
            t.update(&Viewpoint::at(time, robot), &[person(seen.x, seen.y)]);
        }
        assert_eq!(t.tracks().len(), 1);
        let track = &t.tracks()[0];
        assert!((track.position() - Vector2::new(4.0, 1.0)).norm() < 1e-6 && track.velocity().norm() < 1e-6, "{track:?}");
        let robot = pose(0.9, 0.0, 0.3);
        let (p, _) = track.in_sensor_frame(&robot);
        assert!((p - robot.inverse_transform_point(&Point2::new(4.0, 1.0)).coords).norm() < 1e-6);
    }

    #[test]
    fn assignment_is_global_and_gated() {
        let mut t = Tracker::new(params()).unwrap();
        t.update(&Viewpoint::at(0.0, Pose::identity()), &[person(0.0, 0.0), person(0.5, 0.0)]);
        // Both move 0.3 m right. Greedy, closest pair first, would give track 2 the detection at
        // 0.3 (0.2 away) and leave track 1 none within the gate; the global optimum keeps both.
        let r = t.update(&Viewpoint::at(0.1, Pose::identity()), &[person(0.3, 0.0), person(0.8, 0.0)]);
        assert_eq!((r.matched, r.started), (2, 0));
        let ids: Vec<u64> = t.tracks().iter().map(|tr| tr.id).collect();
        assert_eq!(ids, [1, 2]);
        // A detection far outside every gate starts a track of its own.
        let r = t.update(&Viewpoint::at(0.2, Pose::identity()), &[person(0.6, 0.0), person(1.1, 0.0), person(9.0, 9.0)]);
        assert_eq!((r.matched, r.started), (2, 1));
    }

    #[test]
    fn tracks_coast_then_die_and_confirmation_needs_m_of_n() {
        let mut t = Tracker::new(params()).unwrap();
        for k in 0..2 {
            t.update(&Viewpoint::at(k as f64 * 0.1, Pose::identity()), &[person(1.0, 1.0)]);
        }
        assert_eq!(t.tracks()[0].state, TrackState::Tentative, "2 of 5 frames");
        t.update(&Viewpoint::at(0.2, Pose::identity()), &[person(1.0, 1.0)]);
        assert_eq!(t.tracks()[0].state, TrackState::Confirmed, "3 of 5 frames");
        // The detections stop: the track coasts for max_coast_s, then it is gone.
        let r = t.update(&Viewpoint::at(0.9, Pose::identity()), &[]);
        assert_eq!((t.tracks().len(), r.deleted), (1, 0));
        let r = t.update(&Viewpoint::at(1.3, Pose::identity()), &[]);
        assert_eq!((t.tracks().len(), r.deleted), (0, 1));
    }

    #[test]
    fn bad_input_is_skipped_or_resets_never_panics() {
        let mut t = Tracker::new(params()).unwrap();
        t.update(&Viewpoint::at(0.0, Pose::identity()), &[person(1.0, 1.0)]);
        let nan = TrackInput { x: f64::NAN, y: 1.0, probs: [0.1, 0.0, 0.0, 0.9] };
        let inf = TrackInput { probs: [f64::INFINITY, 0.0, 0.0, 0.0], ..person(1.0, 1.0) };
        let r = t.update(&Viewpoint::at(0.1, Pose::identity()), &[nan, inf, person(1.0, 1.0)]);
        assert_eq!((r.skipped, r.matched, r.reset), (2, 1, false));
        // A scan a little older than the last (another scanner's) is fused, not a reset.
        let r = t.update(&Viewpoint::at(0.05, Pose::identity()), &[person(1.0, 1.0)]);
        assert!(!r.reset && r.matched == 1);
        // Time goes back by more than max_time_back_s: reset, and new identities afterwards.
        let r = t.update(&Viewpoint::at(-1.0, Pose::identity()), &[person(1.0, 1.0)]);
        assert!(r.reset && t.resets == 1);
        assert_eq!(t.tracks().iter().map(|tr| tr.id).collect::<Vec<_>>(), [2]);
        // Odometry jumps 5 m in one scan: reset.
        let r = t.update(&Viewpoint::at(-0.9, pose(5.0, 0.0, 0.0)), &[person(1.0, 1.0)]);
        assert!(r.reset && t.resets == 2);
        let r = t.update(&Viewpoint::at(f64::NAN, Pose::identity()), &[person(1.0, 1.0)]);
        assert!(r.reset && t.tracks().is_empty());
        // Background-only detections start nothing.
        let r = t.update(&Viewpoint::at(1.0, Pose::identity()), &[TrackInput { x: 1.0, y: 1.0, probs: [0.95, 0.0, 0.0, 0.05] }]);
        assert_eq!(r.started, 0);
    }

    #[test]
    fn two_scanners_fuse_into_one_track_and_an_unseen_track_keeps_its_window() {
        // Front scanner 0.3 m ahead looking forward, rear 0.3 m behind looking back, both 180°.
        let fov = FieldOfView { angle_min: -1.6, angle_max: 1.6, range_max: 10.0 };
        let front = |time: f64| Viewpoint { stamp_s: time, odom: Pose::identity(), mount: pose(0.3, 0.0, 0.0), field_of_view: Some(fov) };
        let rear = |time: f64| Viewpoint { stamp_s: time, odom: Pose::identity(), mount: pose(-0.3, 0.0, std::f64::consts::PI), field_of_view: Some(fov) };
        let mut t = Tracker::new(params()).unwrap();
        for k in 0..10 {
            let time = k as f64 * 0.1;
            // A person at robot (2, 1), seen by the front scanner at (1.7, 1) and by the rear one
            // (its x backwards) at (-2.3, -1) -- nothing, it is behind the rear scanner; a second
            // person at robot (-3, 0) only the rear one sees, at (2.7, 0). The rear scan comes
            // 30 ms later but is stamped 10 ms earlier (out of order within max_time_back_s).
            t.update(&front(time), &[person(1.7, 1.0)]);
            t.update(&rear(time - 0.01), &[person(2.7, 0.0)]);
        }
        assert_eq!(t.resets, 0);
        assert_eq!(t.tracks().len(), 2, "{:?}", t.tracks());
        for track in t.tracks() {
            assert_eq!(track.state, TrackState::Confirmed);
            // Each is seen in every scan that can see it: a full window, not half of one.
            assert_eq!((track.support & 0b11111).count_ones(), 5, "{track:?}");
        }
        let ahead = t.tracks().iter().find(|tr| tr.position().x > 0.0).unwrap();
        assert!((ahead.position() - Vector2::new(2.0, 1.0)).norm() < 1e-6, "{ahead:?}");
        let behind = t.tracks().iter().find(|tr| tr.position().x < 0.0).unwrap();
        assert!((behind.position() - Vector2::new(-3.0, 0.0)).norm() < 1e-6, "{behind:?}");
        assert!(!fov.contains(&Vector2::new(-1.0, 0.0)) && fov.contains(&Vector2::new(1.0, 0.5)));
    }

    #[test]
    fn a_sequence_is_tracked_frame_by_frame_and_confirmed_tracks_read_as_detections() {
        use crate::dataset::Scan;
        let sensor = crate::sensor::SensorProfile::drow_s300();
        let scans: Vec<Scan> = (0..20).map(|k| Scan { seq: 100 + k, time: k as f64 * 0.08, ranges: vec![5.0; sensor.n_beams] }).collect();
        let seq = Sequence { name: "walk".into(), prefix: "walk".into(), sensor, scans, labels: Default::default(), odom: None };
        // A person walking to the right (DROW x) 2 m ahead; frames 5 and 6 saw nothing.
        let dets: Vec<Detection> = (0..20u64)
            .filter(|k| !(5..7).contains(k))
            .map(|k| Detection { sequence: "walk".into(), seq: 100 + k, x: 0.1 * k as f64, y: 2.0, probs: [0.2, 0.0, 0.0, 0.8], votes: None })
            .collect();
        let refs: Vec<&Detection> = dets.iter().collect();
        let (records, report) = track_sequence(&seq, &refs, &params()).unwrap();
        assert_eq!((report.frames, report.frames_with_detections, report.tracks, report.resets), (20, 18, 1, 0));
        assert_eq!(records.len(), 20, "one track in every frame, coasting through the gap");
        let last = records.last().unwrap();
        assert_eq!((last.seq, last.id, last.state), (119, 1, TrackState::Confirmed));
        assert!((last.x - 1.9).abs() < 0.05 && (last.y - 2.0).abs() < 0.05, "{last:?}");
        // DROW x right is odometry -y here (no odometry: the sensor frame, ROS convention).
        assert!((last.vy + 1.25).abs() < 0.15 && last.vx.abs() < 0.15, "{last:?}");
        let d = last.as_detection();
        assert!((d.probs.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((d.probs[3] - last.score * last.probs[3] / (1.0 - last.probs[0])).abs() < 1e-12);
        let bad = [Detection { seq: 7, ..dets[0].clone() }];
        let e = track_sequence(&seq, &[&bad[0]], &params()).unwrap_err().to_string();
        assert!(e.contains("walk") && e.contains("seq 7"), "{e}");
    }

}
