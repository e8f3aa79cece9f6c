//! Pseudo-labels of a site's unlabelled recording, for `drow adapt` (not part of the paper):
//! what never moves is scenery, what moves like a person is a person.
//!
//! - **Scenery.** Every return goes, through the odometry (zero motion without), into a grid
//!   of [`AdaptParams::cell_m`] cells in the odometry frame. A cell that returns were seen in is
//!   then checked in every frame by the beams that point into it: *hit* when a return reaches
//!   the cell, *missed* when they all went through to a farther return, otherwise *unseen*
//!   (occluded by a nearer return, or no return at all: that frame does not count). Dark or
//!   glossy furniture flickers between a return and none, and stays scenery. A cell hit in at least
//!   [`AdaptParams::scenery_share`] of the frames that observed it, and observed in at least
//!   [`AdaptParams::min_observed_share`] of all frames (or, observed less often, hit in at
//!   least [`AdaptParams::min_hit_tenths`] of the recording's ten equal parts: a dark wall
//!   that returns in a few frames only), is scenery: walls, table legs, posts.
//!   A person who walks through a cell leaves it missed most of the time; one who stands still
//!   for most of the recording becomes scenery (the price, as with the static-scene test).
//!   Beams whose return lies on scenery are the frame's background samples; no other beam is
//!   (it may be an unnoticed person).
//! - **Movers.** The source model's detections, tracked ([`crate::track`]): a confirmed track
//!   with at least [`AdaptParams::track_min_hits`] supported frames, that got at least
//!   [`AdaptParams::track_min_path_m`] away from where it was confirmed and whose class
//!   distribution is mostly person, is a person wherever it is confirmed.
//!
//! Every [`AdaptParams::label_every`]-th frame becomes a labelled frame: its movers as person
//! labels, its scenery beams as the only background. The shard exporter then builds the cutouts
//! and vote targets from them as from hand labels.

use crate::dataset::{FrameLabels, Sequence};
use crate::error::{Error, Result};
use crate::geometry::{drow_to_ros, ros_to_drow, rphi_to_xy, xy_to_rphi};
use crate::pose::Pose;
use crate::sensor::is_no_return;
use crate::track::{TrackRecord, TrackState};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

/// Parameters of the pseudo-labelling. Missing fields take their defaults (those of
/// `config/adapt.toml`); unknown fields are an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptParams {
    /// Side of the scenery map's cells, metres.
    pub cell_m: f64,
    /// Share of its observing frames in which a scenery cell is hit.
    pub scenery_share: f64,
    /// Share of all frames in which a scenery cell must have been observed ...
    pub min_observed_share: f64,
    /// ... unless it was hit in at least this many of the recording's tenths (1-10).
    pub min_hit_tenths: u32,
    /// Shortest recording that can tell scenery, seconds.
    pub min_duration_s: f64,
    /// Without odometry: the least share of returns on scenery of a robot that stood still.
    pub min_static_share_without_odometry: f64,
    /// Least supported frames of a mover's track.
    pub track_min_hits: u32,
    /// Least distance a mover's track got from where it was confirmed, metres.
    pub track_min_path_m: f64,
    /// Least share of a mover's foreground probability on persons.
    pub track_min_person_share: f64,
    /// Every this-many-th frame is pseudo-labelled.
    pub label_every: usize,
}

/// The shipped defaults file, embedded.
pub const DEFAULT_ADAPT_TOML: &str = include_str!("../../../config/adapt.toml");

impl Default for AdaptParams {
    fn default() -> Self {
        AdaptParams {
            cell_m: 0.1,
            scenery_share: 0.8,
            min_observed_share: 0.2,
            min_hit_tenths: 8,
            min_duration_s: 10.0,
            min_static_share_without_odometry: 0.7,
            track_min_hits: 10,
            track_min_path_m: 1.0,
            track_min_person_share: 0.5,
            label_every: 2,
        }
    }
}

impl AdaptParams {
    /// Parses TOML (as in `config/adapt.toml`); `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        crate::config::parse_toml(text, path, Self::validate)
    }

    /// Reads a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        crate::config::load_toml(path, Self::validate)
    }

    /// Checks every field; the message names the field at fault.
    pub fn validate(&self) -> std::result::Result<(), String> {
        for (name, v) in [("cell_m", self.cell_m), ("min_duration_s", self.min_duration_s), ("track_min_path_m", self.track_min_path_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} (need a finite value > 0)"));
            }
        }
        for (name, v) in [
            ("scenery_share", self.scenery_share),
            ("min_observed_share", self.min_observed_share),
            ("min_static_share_without_odometry", self.min_static_share_without_odometry),
            ("track_min_person_share", self.track_min_person_share),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} = {v} (need a share in [0, 1])"));
            }
        }
        if !(1..=10).contains(&self.min_hit_tenths) {
            return Err(format!("min_hit_tenths = {} (need 1 to 10 of the recording's ten parts)", self.min_hit_tenths));
        }
        if self.label_every == 0 {
            return Err("label_every = 0 (need at least 1)".into());
        }
        Ok(())
    }
}

/// How much of each kind was mined from one recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MinedCounts {
    pub frames: usize,
    pub duration_s: f64,
    pub odometry: bool,
    pub labelled_frames: usize,
    pub scenery_cells: usize,
    /// Share of all returns that lie on scenery.
    pub static_share: f64,
    /// Background samples: scenery beams of the labelled frames.
    pub scenery_beams: usize,
    /// Confirmed tracks, and those kept as movers.
    pub tracks: usize,
    pub movers: usize,
    /// Person labels placed (one per mover and labelled frame it is confirmed in).
    pub person_labels: usize,
}

/// The pseudo-labels of one recording.
#[derive(Clone, Debug, Default)]
pub struct PseudoLabels {
    /// Per labelled frame (by scan `seq`): the movers as persons.
    pub labels: BTreeMap<u64, FrameLabels>,
    /// Per labelled frame (by row): which beams lie on scenery, the only background exported.
    pub scenery: BTreeMap<usize, Vec<bool>>,
    pub counts: MinedCounts,
}

type Cell = (i64, i64);

/// Where the scenery of a recording is.
pub struct SceneryMap {
    cell_m: f64,
    cells: HashSet<Cell>,
}

impl SceneryMap {
    fn cell_of(&self, p: &Point2<f64>) -> Cell {
        ((p.x / self.cell_m).floor() as i64, (p.y / self.cell_m).floor() as i64)
    }

    /// Whether `p` (odometry frame) lies on scenery.
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        self.cells.contains(&self.cell_of(p))
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The scenery of `seq` ([the module](self)).
    pub fn build(seq: &Sequence, params: &AdaptParams) -> SceneryMap {
        let mut map = SceneryMap { cell_m: params.cell_m, cells: HashSet::new() };
        let frames = Frames::of(seq);
        let n = frames.poses.len();
        let tenth = |f: usize| 1u16 << (10 * f / n.max(1));
        // Every cell any return fell in, with the frames it was hit in and the tenths of the
        // recording those fell in (a bit each).
        let mut hits: HashMap<Cell, (u32, u16)> = HashMap::new();
        let mut seen = HashSet::new();
        for f in 0..n {
            seen.clear();
            for p in frames.returns(seq, f) {
                seen.insert(map.cell_of(&p));
            }
            for c in &seen {
                let h = hits.entry(*c).or_default();
                (h.0, h.1) = (h.0 + 1, h.1 | tenth(f));
            }
        }
        let least_hits = (params.scenery_share * params.min_observed_share * n as f64).ceil() as u32;
        for (cell, (hit_count, tenths)) in hits {
            let all_along = tenths.count_ones() >= params.min_hit_tenths;
            if hit_count < least_hits.max(1) && !all_along {
                continue; // cannot reach either share, and came and went
            }
            let centre = Point2::new((cell.0 as f64 + 0.5) * map.cell_m, (cell.1 as f64 + 0.5) * map.cell_m);
            let (mut hit, mut observed, mut hit_tenths) = (0usize, 0usize, 0u16);
            for f in 0..n {
                match frames.look_at(seq, f, &centre, map.cell_m) {
                    Look::Hit => (hit, observed, hit_tenths) = (hit + 1, observed + 1, hit_tenths | tenth(f)),
                    Look::Missed => observed += 1,
                    Look::Unseen => {}
                }
            }
            let often_seen = observed as f64 >= params.min_observed_share * n as f64;
            let there_all_along = hit_tenths.count_ones() >= params.min_hit_tenths;
            if (often_seen || there_all_along) && hit as f64 >= params.scenery_share * observed as f64 {
                map.cells.insert(cell);
            }
        }
        map
    }
}

/// When a return's spot was occupied over a recording: in how many of its ten equal parts the
/// beams pointing at that spot (odometry-corrected, as [`SceneryMap::build`] looks at a cell)
/// hit it. Walls and furniture are there in every part, a dark wall too (it returns in few
/// frames, but all along); the spot a person walked through, only in the one or two parts they
/// were there (a person who comes back fills a few more). `drow eval --unlabelled-movers` leaves
/// out the detections on such spots that no label explains.
pub struct Presence<'a> {
    seq: &'a Sequence,
    frames: Frames,
    cell_m: f64,
}

impl<'a> Presence<'a> {
    /// For `seq`, looking at cells of side `cell_m` around each return.
    pub fn new(seq: &'a Sequence, cell_m: f64) -> Self {
        Presence { seq, frames: Frames::of(seq), cell_m }
    }

    /// In how many tenths of the recording the spot of row `row`'s beam `beam` return is hit;
    /// `None` when that beam has no return.
    pub fn hit_tenths(&self, row: usize, beam: usize) -> Option<u32> {
        let p = self.frames.return_of(self.seq, row, beam)?;
        let n = self.frames.poses.len();
        let tenths = (0..n).filter(|&f| matches!(self.frames.look_at(self.seq, f, &p, self.cell_m), Look::Hit)).fold(0u16, |t, f| t | 1 << (10 * f / n));
        Some(tenths.count_ones())
    }
}

/// What a frame's beams say about a point.
enum Look {
    Hit,
    Missed,
    Unseen,
}

/// The poses and beam angles of a sequence's frames.
struct Frames {
    poses: Vec<Pose>,
    angles: Vec<f64>,
}

impl Frames {
    fn of(seq: &Sequence) -> Frames {
        let poses = (0..seq.scans.len()).map(|row| seq.pose_at(row).unwrap_or_else(Pose::identity)).collect();
        Frames { poses, angles: seq.sensor.beam_angles() }
    }

    /// The returns of frame `f` in the odometry frame.
    fn returns<'a>(&'a self, seq: &'a Sequence, f: usize) -> impl Iterator<Item = Point2<f64>> + 'a {
        let pose = self.poses[f];
        seq.scans[f].ranges.iter().zip(&self.angles).filter(|(r, _)| !is_no_return(**r)).map(move |(&r, &phi)| {
            let (x, y) = rphi_to_xy(r as f64, phi);
            let (fx, lx) = drow_to_ros(x, y);
            pose * Point2::new(fx, lx)
        })
    }

    /// The return of frame `f`'s beam `i` in the odometry frame, if it has one.
    fn return_of(&self, seq: &Sequence, f: usize, i: usize) -> Option<Point2<f64>> {
        let r = seq.scans[f].ranges[i];
        if is_no_return(r) {
            return None;
        }
        let (x, y) = rphi_to_xy(r as f64, self.angles[i]);
        let (fx, lx) = drow_to_ros(x, y);
        Some(self.poses[f] * Point2::new(fx, lx))
    }

    /// Whether frame `f` hit, missed or did not see the cell around `centre` (side `cell_m`),
    /// by the beams that point into it: a hit when one's return reaches the cell (not
    /// necessarily that very cell: a wall may cross it at a slant), a miss when all went through.
    fn look_at(&self, seq: &Sequence, f: usize, centre: &Point2<f64>, cell_m: f64) -> Look {
        let local = self.poses[f].inverse() * centre;
        let (x, y) = ros_to_drow(local.x, local.y);
        let (dist, phi) = xy_to_rphi(x, y);
        let half = 0.5 * cell_m * std::f64::consts::SQRT_2;
        let n = self.angles.len();
        let (first, last) = (self.angles[0], self.angles[n - 1]);
        let spread = (half / dist).atan();
        if dist <= half || phi + spread < first || phi - spread > last {
            return Look::Unseen;
        }
        let step = (last - first) / (n - 1).max(1) as f64;
        let beam = |a: f64| (((a - first) / step).round().max(0.0) as usize).min(n - 1);
        let (mut missed, mut occluded) = (false, false);
        for i in beam(phi - spread)..=beam(phi + spread) {
            let r = seq.scans[f].ranges[i];
            if is_no_return(r) {
                // Absorbed, mirrored or out of range: says nothing (a dark chair leg flickers
                // between a return and none).
                occluded = true;
            } else if (r as f64) > dist + half {
                missed = true;
            } else if (r as f64) < dist - half {
                occluded = true;
            } else {
                return Look::Hit;
            }
        }
        if missed && !occluded {
            Look::Missed
        } else {
            Look::Unseen
        }
    }
}

/// The tracks that move like people: their ids.
fn movers(records: &[TrackRecord], params: &AdaptParams) -> (usize, HashSet<u64>) {
    struct Life {
        first: (f64, f64),
        farthest: f64,
        hits: u32,
        person: f64,
        foreground: f64,
    }
    let mut lives: BTreeMap<u64, Life> = BTreeMap::new();
    for r in records.iter().filter(|r| r.state == TrackState::Confirmed) {
        let life = lives.entry(r.id).or_insert(Life { first: (r.x_odom, r.y_odom), farthest: 0.0, hits: 0, person: 0.0, foreground: 0.0 });
        life.farthest = life.farthest.max((r.x_odom - life.first.0).hypot(r.y_odom - life.first.1));
        life.hits = life.hits.max(r.hits);
        life.person += r.probs[3];
        life.foreground += r.probs[1] + r.probs[2] + r.probs[3];
    }
    let kept = lives
        .iter()
        .filter(|(_, l)| {
            l.hits >= params.track_min_hits && l.farthest >= params.track_min_path_m && l.person >= params.track_min_person_share * l.foreground && l.foreground > 0.0
        })
        .map(|(id, _)| *id)
        .collect();
    (lives.len(), kept)
}

/// The pseudo-labels of `seq` from its scans and the tracks of the source model's detections
/// on every frame ([the module](self)). Refuses a recording too short to tell scenery, and one
/// without odometry whose scenery says the robot moved.
pub fn pseudo_labels(seq: &Sequence, records: &[TrackRecord], params: &AdaptParams) -> Result<PseudoLabels> {
    params.validate().map_err(|m| Error::Invalid(format!("adapt parameters: {m}")))?;
    let duration_s = match (seq.scans.first(), seq.scans.last()) {
        (Some(a), Some(b)) => b.time - a.time,
        _ => 0.0,
    };
    if !(duration_s >= params.min_duration_s) {
        return Err(Error::Invalid(format!(
            "{}: {} scans over {duration_s:.1} s; telling scenery from people needs at least {} s of recording",
            seq.name,
            seq.scans.len(),
            params.min_duration_s
        )));
    }
    let map = SceneryMap::build(seq, params);
    let frames = Frames::of(seq);
    let n_beams = seq.sensor.n_beams;
    let (mut returns, mut on_scenery) = (0usize, 0usize);
    let mut out = PseudoLabels::default();
    for f in 0..seq.scans.len() {
        let mask: Vec<bool> = (0..n_beams).map(|i| frames.return_of(seq, f, i).is_some_and(|p| map.contains(&p))).collect();
        returns += seq.scans[f].ranges.iter().filter(|r| !is_no_return(**r)).count();
        on_scenery += mask.iter().filter(|&&s| s).count();
        if f % params.label_every == 0 {
            out.counts.scenery_beams += mask.iter().filter(|&&s| s).count();
            out.scenery.insert(f, mask);
            out.labels.insert(seq.scans[f].seq, FrameLabels::default());
        }
    }
    let static_share = on_scenery as f64 / returns.max(1) as f64;
    if seq.odom.is_none() && static_share < params.min_static_share_without_odometry {
        return Err(Error::Invalid(format!(
            "{}: no odometry, and only {:.0}% of the returns stay in place (a robot that stood still shows at least {:.0}%): \
             the robot moved, so its recording needs odometry (a .odom2 file, or the bag's odometry topic)",
            seq.name,
            100.0 * static_share,
            100.0 * params.min_static_share_without_odometry
        )));
    }
    let (tracks, kept) = movers(records, params);
    for r in records.iter().filter(|r| r.state == TrackState::Confirmed && kept.contains(&r.id)) {
        if let Some(labels) = out.labels.get_mut(&r.seq) {
            labels.persons.push(xy_to_rphi(r.x, r.y));
            out.counts.person_labels += 1;
        }
    }
    out.counts = MinedCounts {
        frames: seq.scans.len(),
        duration_s,
        odometry: seq.odom.is_some(),
        labelled_frames: out.labels.len(),
        scenery_cells: map.len(),
        static_share,
        tracks,
        movers: kept.len(),
        ..out.counts
    };
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{Odom, Scan};
    use crate::sensor::SensorProfile;

    fn sensor() -> SensorProfile {
        let mut s = SensorProfile::drow_s300();
        s.n_beams = 181;
        s.fov_deg = 180.0;
        s
    }

    /// The range along a ray from `o` in direction `d` (unit) to a circle, if it meets it.
    fn to_circle(o: (f64, f64), d: (f64, f64), c: (f64, f64), radius: f64) -> Option<f64> {
        let (px, py) = (c.0 - o.0, c.1 - o.1);
        let along = px * d.0 + py * d.1;
        let off2 = px * px + py * py - along * along;
        (along > 0.0 && off2 < radius * radius).then(|| along - (radius * radius - off2).sqrt())
    }

    /// A robot in a box (walls 4 m ahead and 3 m to each side, ROS frame), a post of 5 cm at
    /// (2, -1.15) and a person (a 15 cm disc) crossing at 3 m from left to right; `motion`
    /// drives the robot forward at that speed (m/s), with odometry or without.
    fn recording(frames: usize, motion: f64, with_odom: bool) -> Sequence {
        let sensor = sensor();
        let angles = sensor.beam_angles();
        let scans = (0..frames)
            .map(|k| {
                let t = k as f64 * 0.1;
                let o = (motion * t, 0.0);
                let person = (3.0, 2.0 - 4.0 * k as f64 / frames as f64);
                let ranges = angles
                    .iter()
                    .map(|&phi| {
                        let d = (phi.cos(), phi.sin());
                        let walls = [(4.0 - o.0) / d.0, 3.0 / d.1, -3.0 / d.1];
                        let wall = walls.into_iter().filter(|r| *r > 0.0).fold(f64::INFINITY, f64::min);
                        let post = to_circle(o, d, (2.0, -1.15), 0.025).unwrap_or(f64::INFINITY);
                        let legs = to_circle(o, d, person, 0.15).unwrap_or(f64::INFINITY);
                        wall.min(post).min(legs) as f32
                    })
                    .collect();
                Scan { seq: k as u64, time: t, ranges }
            })
            .collect();
        let odom = with_odom.then(|| (0..frames).map(|k| Odom { seq: k as u64, time: k as f64 * 0.1, pose: crate::pose::pose(motion * k as f64 * 0.1, 0.0, 0.0) }).collect());
        Sequence { name: "site".into(), prefix: "site".into(), sensor, scans, labels: BTreeMap::new(), odom }
    }

    /// The beam nearest the direction of ROS point `(x, y)` seen from `(ox, 0)`.
    fn beam_towards(x: f64, y: f64, ox: f64) -> usize {
        ((y.atan2(x - ox).to_degrees() + 90.0).round()) as usize
    }

    #[test]
    fn defaults_match_the_shipped_file() {
        assert_eq!(AdaptParams::from_toml(DEFAULT_ADAPT_TOML, Path::new("config/adapt.toml")).unwrap(), AdaptParams::default());
    }

    #[test]
    fn walls_and_posts_are_scenery_and_a_passer_by_is_not() {
        let seq = recording(150, 0.0, false);
        let p = pseudo_labels(&seq, &[], &AdaptParams::default()).unwrap();
        assert_eq!(p.counts.labelled_frames, 75);
        let mask = &p.scenery[&100];
        let (post, wall, side) = (beam_towards(2.0, -1.15, 0.0), beam_towards(4.0, 1.0, 0.0), beam_towards(1.0, 3.0, 0.0));
        assert!(mask[post] && mask[wall] && mask[side], "the post (beam {post}) and the walls (beams {wall}, {side})");
        let person = beam_towards(3.0, 2.0 - 4.0 * 100.0 / 150.0, 0.0);
        assert!(!mask[person - 1] && !mask[person] && !mask[person + 1], "the passer-by at beam {person}");
        assert!(p.counts.static_share > 0.9, "{:?}", p.counts);
    }

    #[test]
    fn a_dark_post_that_flickers_between_a_return_and_none_is_scenery() {
        let mut seq = recording(150, 0.0, false);
        let post = beam_towards(2.0, -1.15, 0.0);
        for (k, scan) in seq.scans.iter_mut().enumerate() {
            if k % 3 != 0 {
                scan.ranges[post - 2..=post + 2].iter_mut().filter(|r| **r < 2.5).for_each(|r| *r = crate::sensor::NO_RETURN);
            }
        }
        let p = pseudo_labels(&seq, &[], &AdaptParams::default()).unwrap();
        assert!(p.scenery[&0][post], "the post's return at beam {post}, seen in a third of the frames");
    }

    #[test]
    fn a_dark_wall_that_returns_in_few_frames_is_scenery_and_a_person_who_stood_in_a_doorway_is_not() {
        let mut seq = recording(200, 0.0, false);
        // The wall ahead returns in one frame of 25 per beam, staggered over the recording (a
        // cell, seen by about three beams, in an eighth of the frames); through a doorway on the right nothing returns but a person who stands in
        // it for 30 frames (15% of the recording, two of its tenths).
        let (wall, door) = (beam_towards(4.0, 1.0, 0.0), beam_towards(4.0, -1.0, 0.0));
        for (k, scan) in seq.scans.iter_mut().enumerate() {
            for i in wall - 4..=wall + 4 {
                if (7 * k + i) % 25 != 0 {
                    scan.ranges[i] = crate::sensor::NO_RETURN;
                }
            }
            let standing = (40..70).contains(&k);
            scan.ranges[door - 2..=door + 2].iter_mut().for_each(|r| *r = if standing { 3.0 } else { crate::sensor::NO_RETURN });
        }
        let p = pseudo_labels(&seq, &[], &AdaptParams::default()).unwrap();
        let lit = (0..200).step_by(2).filter(|&k| seq.scans[k].ranges[wall] < 10.0).collect::<Vec<_>>();
        assert!(lit.len() >= 3 && lit.iter().all(|k| p.scenery[k][wall]), "the dark wall at beam {wall} in frames {lit:?}");
        assert!(!p.scenery[&50][door], "the person standing in the doorway at beam {door}");
    }

    #[test]
    fn a_driving_robot_with_odometry_still_finds_its_scenery() {
        let seq = recording(150, 0.1, true);
        let p = pseudo_labels(&seq, &[], &AdaptParams::default()).unwrap();
        let mask = &p.scenery[&100];
        let (post, wall) = (beam_towards(2.0, -1.15, 1.0), beam_towards(4.0, 1.0, 1.0));
        assert!(mask[post] && mask[wall], "the post (beam {post}) and the wall ahead (beam {wall}), through the odometry");
        assert!(p.counts.static_share > 0.8, "{:?}", p.counts);
    }

    #[test]
    fn bad_recordings_are_refused_by_name() {
        let refused = |seq: &Sequence, params: &AdaptParams| match pseudo_labels(seq, &[], params) {
            Ok(p) => panic!("{} accepted: {:?}", seq.name, p.counts),
            Err(e) => e.to_string(),
        };
        let e = refused(&recording(50, 0.0, false), &AdaptParams::default());
        assert!(e.contains("site: 50 scans over 4.9 s") && e.contains("at least 10 s"), "{e}");
        // Driving along the side walls without odometry: only they look still.
        let e = refused(&recording(150, 0.1, false), &AdaptParams::default());
        assert!(e.contains("no odometry") && e.contains("needs odometry"), "{e}");
        let e = refused(&recording(150, 0.0, false), &AdaptParams { label_every: 0, ..Default::default() });
        assert!(e.contains("label_every"), "{e}");
    }

    fn record(id: u64, seq: u64, x: f64, y: f64, probs: [f64; 4], hits: u32) -> TrackRecord {
        TrackRecord {
            sequence: "site".into(),
            seq,
            id,
            state: TrackState::Confirmed,
            x,
            y,
            x_odom: y,
            y_odom: -x,
            vx: 0.0,
            vy: 0.0,
            probs,
            score: 0.9,
            hits,
            age_s: 1.0,
        }
    }

    #[test]
    fn movers_are_confirmed_person_tracks_that_travelled() {
        let seq = recording(150, 0.0, false);
        let person = [0.2, 0.0, 0.1, 0.7];
        let mut records = Vec::new();
        for k in 0..40u64 {
            records.push(record(1, k, -1.0 + 0.05 * k as f64, 3.0, person, k as u32 + 1)); // walks 2 m
            records.push(record(2, k, 1.0, 2.0, person, k as u32 + 1)); // stands still
            records.push(record(3, k, 0.05 * k as f64, 2.5, [0.2, 0.7, 0.0, 0.1], k as u32 + 1)); // a wheelchair
        }
        records.push(record(4, 0, 0.0, 1.0, person, 3)); // too short
        let p = pseudo_labels(&seq, &records, &AdaptParams::default()).unwrap();
        assert_eq!((p.counts.tracks, p.counts.movers, p.counts.person_labels), (4, 1, 20));
        let (r, phi) = p.labels[&10].persons[0];
        let (x, y) = rphi_to_xy(r, phi);
        assert!((x - -0.5).abs() < 1e-9 && (y - 3.0).abs() < 1e-9);
        assert!(!p.labels.contains_key(&11), "every second frame is labelled");
    }

    #[test]
    fn the_spot_a_person_walked_through_was_occupied_for_a_while_and_a_post_or_a_wall_all_along() {
        let seq = recording(150, 0.0, false);
        let presence = Presence::new(&seq, AdaptParams::default().cell_m);
        let tenths = |x, y| presence.hit_tenths(100, beam_towards(x, y, 0.0)).expect("a return");
        let (post, wall, person) = (tenths(2.0, -1.15), tenths(4.0, 1.0), tenths(3.0, 2.0 - 4.0 * 100.0 / 150.0));
        assert_eq!((post, wall), (10, 10));
        assert!((1..=2).contains(&person), "person {person}");
    }

    #[test]
    fn evaluation_leaves_out_an_unlabelled_passer_by_but_not_the_post_or_a_detection_near_a_label() {
        use crate::detections::Detection;
        use crate::eval::leave_out_unlabelled_movers;
        let mut seq = recording(150, 0.0, false);
        seq.labels.insert(100, FrameLabels::default());
        // A dark post: it returns in one frame of three (frame 100 among them), all along.
        let post_beam = beam_towards(2.0, -1.15, 0.0);
        for (_, scan) in seq.scans.iter_mut().enumerate().filter(|(k, _)| k % 3 != 1) {
            scan.ranges[post_beam - 2..=post_beam + 2].iter_mut().filter(|r| **r < 2.5).for_each(|r| *r = crate::sensor::NO_RETURN);
        }
        // DROW frame (x right, y forward) of the ROS points: the passer-by at frame 100, the
        // post, and open floor with no return within reach.
        let (person, post, floor) = ((0.667, 3.0), (1.15, 2.0), (-1.5, 1.0));
        let det = |(x, y): (f64, f64), seq: u64| Detection { sequence: "site".into(), seq, x, y, probs: [0.1, 0.0, 0.0, 0.9], votes: None };
        let all = vec![det(person, 100), det(post, 100), det(floor, 100), det(person, 99)];
        let mut kept = all.clone();
        assert_eq!(leave_out_unlabelled_movers(std::slice::from_ref(&seq), &mut kept, 1.0, 0.1), 1);
        assert_eq!(kept, all[1..].to_vec(), "only the passer-by on the labelled frame 100 goes, not the dark post; frame 99 is not labelled");
        // A label 0.8 m from the passer-by: the detection might be a second one on that person.
        seq.labels.get_mut(&100).unwrap().persons.push(xy_to_rphi(person.0, person.1 - 0.8));
        let mut kept = all.clone();
        assert_eq!(leave_out_unlabelled_movers(std::slice::from_ref(&seq), &mut kept, 1.0, 0.1), 0);
    }
}
