//! The scan simulator: the project's training data source, ground-truth fixture and live
//! demo source, standing in for the DROW dataset (Sec. IV) where it cannot be had.
//!
//! A seeded [`World`] (corridors, rooms, furniture whose legs look like human legs, glass and
//! dark surfaces, clutter) is populated by a [`Crowd`] of walking, standing and sitting
//! people, walker users and wheelchairs, and scanned from a standing or driving [`Robot`]
//! with exact ray casting and a realistic [`NoiseModel`]. Labels follow the DROW annotation
//! rules (Sec. IV): a walker's user is a person too, a wheelchair's sitter is not, and only
//! objects with returns are labelled, on the frames the annotation protocol picks.
//!
//! [`Simulator::step`] makes one scan per call (the live API; pacing is the caller's job);
//! [`dataset::write_dataset`] writes DROW v2 sequences with it.

pub mod agents;
pub mod config;
pub mod dataset;
pub mod furniture;
pub mod noise;
pub mod raycast;
pub mod robot;
pub mod stats;
pub mod world;

pub use agents::{Crowd, LabelSpec};
pub use config::{LabelPolicy, WorldConfig};
pub use noise::{NoiseModel, NO_OWNER};
pub use drow_core::pose::Pose;
pub use robot::Robot;
pub use world::World;

use drow_core::dataset::{FrameIds, FrameLabels, Odom};
use drow_core::geometry::rphi_to_xy;
use drow_core::pose::{heading, wrap_angle};
use drow_core::sensor::{is_no_return, SensorProfile};
use drow_core::targets::ClassRadii;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use raycast::{BeamFan, BeamHit, Shape};

/// One simulated scan with everything known about it.
#[derive(Clone, Debug, PartialEq)]
pub struct SimFrame {
    /// Frame number (the `.csv` seq column), from 0.
    pub seq: u64,
    /// Time of the scan in seconds from the start.
    pub time: f64,
    /// Measured ranges, beam 0 rightmost, no-returns as 29.96.
    pub ranges: Vec<f32>,
    /// The odometry reading (drifting, in the odometry frame).
    pub odom: Odom,
    /// The robot's true pose in the world.
    pub pose: Pose,
    /// Every object the scan sees, in the sensor frame, whether or not the frame is annotated.
    pub labels: FrameLabels,
    /// Their identities (the owner id of the body, the same in every frame), aligned with
    /// `labels`.
    pub ids: FrameIds,
    /// Whether the annotation protocol labels this frame.
    pub labelled: bool,
}

/// A running simulation of one world, one robot and one scanner.
pub struct Simulator {
    profile: SensorProfile,
    world_cfg: WorldConfig,
    noise: NoiseModel,
    fan: BeamFan,
    world: World,
    crowd: Crowd,
    robot: Robot,
    policy: LabelPolicy,
    motion_rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
    frame: u64,
    static_hits: Option<(Pose, Vec<BeamHit>)>,
    dynamic: Vec<Shape>,
    hits: Vec<BeamHit>,
    owners: Vec<u32>,
    specs: Vec<LabelSpec>,
}

/// Random streams of one seed: independent, so that changing one part keeps the others.
const WORLD_STREAM: u64 = 1;
const MOTION_STREAM: u64 = 2;
const NOISE_STREAM: u64 = 3;

fn stream(seed: u64, id: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(id);
    rng
}

impl Simulator {
    /// A new world generated from `seed`, scanned by `profile`, with the DROW label protocol.
    pub fn new(world: &WorldConfig, profile: SensorProfile, seed: u64) -> Self {
        let mut world_rng = stream(seed, WORLD_STREAM);
        let generated = World::generate(world, &mut world_rng);
        let robot = Robot::place(&generated, &world.robot, &mut world_rng);
        let mut crowd = Crowd::populate(&generated, &world.people, robot.position(), &mut world_rng);
        let mut motion_rng = stream(seed, MOTION_STREAM);
        crowd.start(&generated, &mut motion_rng);
        let fan = BeamFan::new(profile.n_beams, profile.beam_angle(0), profile.angle_increment());
        Simulator {
            noise: NoiseModel::from_profile(&profile),
            hits: vec![BeamHit::NONE; profile.n_beams],
            profile,
            world_cfg: world.clone(),
            fan,
            world: generated,
            crowd,
            robot,
            policy: LabelPolicy::default(),
            motion_rng,
            noise_rng: stream(seed, NOISE_STREAM),
            frame: 0,
            static_hits: None,
            dynamic: Vec::new(),
            owners: Vec::new(),
            specs: Vec::new(),
        }
    }

    /// Uses `policy` for which frames are labelled and when an object counts as seen.
    pub fn with_label_policy(mut self, policy: LabelPolicy) -> Self {
        self.policy = policy;
        self
    }

    /// The scanner.
    pub fn sensor(&self) -> &SensorProfile {
        &self.profile
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The people.
    pub fn crowd(&self) -> &Crowd {
        &self.crowd
    }

    /// The robot.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Scans the current state, then advances the world by one scan period.
    pub fn step(&mut self) -> SimFrame {
        let pose = self.robot.pose;
        let origin = self.robot.position();
        let facing = heading(&pose);
        let max_range = self.profile.max_range_m;
        // The static world only needs casting again when the robot has moved.
        if self.static_hits.as_ref().is_none_or(|(p, _)| *p != pose) {
            let mut hits = vec![BeamHit::NONE; self.fan.len()];
            self.fan.cast(origin, facing, max_range, &self.world.shapes, &mut hits);
            self.static_hits = Some((pose, hits));
        }
        self.hits.clone_from(&self.static_hits.as_ref().expect("cast above").1);
        self.dynamic.clear();
        self.crowd.shapes(&mut self.dynamic);
        self.fan.cast(origin, facing, max_range, &self.dynamic, &mut self.hits);
        let mut ranges = Vec::with_capacity(self.fan.len());
        self.noise.measure(&self.hits, &mut self.noise_rng, &mut ranges, &mut self.owners);

        self.specs.clear();
        self.crowd.label_specs(&mut self.specs);
        let (labels, ids) = visible_labels(&self.specs, pose, &self.profile, &ranges, &self.owners, self.policy.min_returns);

        let time = self.frame as f64 / self.profile.rate_hz;
        let frame = SimFrame {
            seq: self.frame,
            time,
            ranges,
            odom: Odom { seq: self.frame, time, pose: self.robot.odom.pose },
            pose,
            labels,
            ids,
            labelled: self.policy.is_labelled(self.frame),
        };
        self.advance(1.0 / self.profile.rate_hz, time);
        self.frame += 1;
        frame
    }

    fn advance(&mut self, dt: f64, now: f64) {
        // Sub-steps keep the social-force integration stable for slow scanners.
        let n = (dt / 0.05).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for k in 0..n {
            let t = now + k as f64 * h;
            let people: Vec<_> = self.crowd.agents.iter().map(|a| a.pos).collect();
            self.robot.step(&self.world, &people, h, t, &mut self.motion_rng);
            self.crowd.step(&self.world, self.robot.position(), h, t, &self.world_cfg.people, &mut self.motion_rng);
        }
    }
}

/// The labels of the objects the scan sees: a label needs `min_returns` returns of its own
/// shapes within its class radius of its centre (and its companion seen, for walkers).
/// Positions are polar `(r, phi)` in the sensor frame of `pose`; beside them, each label's
/// identity (its owner id).
pub fn visible_labels(specs: &[LabelSpec], pose: Pose, sensor: &SensorProfile, ranges: &[f32], owners: &[u32], min_returns: usize) -> (FrameLabels, FrameIds) {
    let polar: Vec<(f64, f64)> = specs
        .iter()
        .map(|spec| {
            let p = pose.inverse_transform_point(&nalgebra::Point2::new(spec.centre.0, spec.centre.1));
            let (fwd, left) = (p.x, p.y);
            (fwd.hypot(left), left.atan2(fwd))
        })
        .collect();
    let seen: Vec<bool> = specs
        .iter()
        .zip(&polar)
        .map(|(spec, &(r, phi))| {
            // Margin against the millimetre rounding of the written ranges.
            let radius = ClassRadii::default().of(spec.class) - 0.002;
            if r <= radius {
                return false;
            }
            let (lx, ly) = rphi_to_xy(r, phi);
            let half = (radius / r).asin();
            let inc = sensor.angle_increment();
            let lo = ((wrap_angle(phi - half) - sensor.beam_angle(0)) / inc).floor().max(0.0) as usize;
            let hi = (((wrap_angle(phi + half) - sensor.beam_angle(0)) / inc).ceil().max(0.0) as usize).min(ranges.len() - 1);
            let beams: Box<dyn Iterator<Item = usize>> = if lo <= hi { Box::new(lo..=hi) } else { Box::new((0..=hi).chain(lo..ranges.len())) };
            let count = beams
                .filter(|&i| owners[i] == spec.owner && !is_no_return(ranges[i]))
                .filter(|&i| {
                    let (x, y) = rphi_to_xy(ranges[i] as f64, sensor.beam_angle(i));
                    (x - lx).hypot(y - ly) <= radius
                })
                .count();
            count >= min_returns
        })
        .collect();
    let (mut labels, mut ids) = (FrameLabels::default(), FrameIds::default());
    for ((spec, &ok), &p) in specs.iter().zip(&seen).zip(&polar) {
        let companion = spec.needs.is_none_or(|o| specs.iter().zip(&seen).any(|(s, &k)| s.owner == o && k));
        if ok && companion {
            labels.of_mut(spec.class).push(p);
            ids.of_mut(spec.class).push(u64::from(spec.owner));
        }
    }
    (labels, ids)
}

#[cfg(test)]
mod tests {
    use drow_core::dataset::Class;
    use super::*;

    #[test]
    fn same_seed_same_frames() {
        let world = WorldConfig::care_home();
        let run = |seed| {
            let mut sim = Simulator::new(&world, SensorProfile::drow_s300(), seed);
            (0..30).map(|_| sim.step()).collect::<Vec<_>>()
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }

    #[test]
    fn labels_have_their_own_returns_and_walkers_bring_persons() {
        let world = WorldConfig::care_home();
        let sensor = SensorProfile::drow_s300();
        let mut by_class = [0usize; 4];
        for seed in 0..6 {
            let mut sim = Simulator::new(&world, sensor.clone(), seed);
            for _ in 0..60 {
                let f = sim.step();
                for (class, (r, phi)) in f.labels.iter() {
                    by_class[class.index()] += 1;
                    let (lx, ly) = rphi_to_xy(r, phi);
                    let near = (0..sensor.n_beams)
                        .filter(|&i| !is_no_return(f.ranges[i]))
                        .filter(|&i| {
                            let (x, y) = rphi_to_xy(f.ranges[i] as f64, sensor.beam_angle(i));
                            (x - lx).hypot(y - ly) <= ClassRadii::default().of(class)
                        })
                        .count();
                    assert!(near >= 2, "{class:?} at ({r}, {phi}) has {near} returns");
                }
                for &(r, phi) in &f.labels.walkers {
                    let (wx, wy) = rphi_to_xy(r, phi);
                    let user = f.labels.persons.iter().any(|&(pr, pp)| {
                        let (x, y) = rphi_to_xy(pr, pp);
                        (x - wx).hypot(y - wy) < 1.2
                    });
                    assert!(user, "walker without its user");
                }
            }
        }
        assert!(by_class[Class::Person.index()] > 50, "{by_class:?}");
        assert!(by_class[Class::Walker.index()] > 0 && by_class[Class::Wheelchair.index()] > 0, "{by_class:?}");
    }

    #[test]
    fn wheelchair_sitter_is_not_a_person() {
        // One wheelchair alone in front of the robot: a wheelchair label and no person.
        use agents::{Aid, Motion};
        let world = WorldConfig::care_home();
        let (mut sim, mut wc) = (0..50)
            .find_map(|seed| {
                let sim = Simulator::new(&world, SensorProfile::drow_s300(), seed);
                let wc = sim.crowd.agents.iter().find(|a| matches!(a.aid, Aid::Wheelchair { pusher: None, .. })).cloned()?;
                Some((sim, wc))
            })
            .expect("the care-home preset has unpushed wheelchairs");
        let ((x, y), th) = (sim.robot.position(), heading(&sim.robot.pose));
        wc.pos = (x + 2.5 * th.cos(), y + 2.5 * th.sin());
        wc.heading = th + 1.2;
        wc.motion = Motion::Static;
        sim.crowd.agents = vec![wc];
        sim.world.shapes.clear();
        let f = sim.step();
        assert_eq!(f.labels.wheelchairs.len(), 1, "{:?}", f.labels);
        assert!(f.labels.persons.is_empty(), "sitter labelled as person: {:?}", f.labels);
    }
}
