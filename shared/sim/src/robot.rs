//! The robot carrying the scanner: standing still or driving the main area's waypoints, and
//! its wheel odometry with per-step noise and a per-sequence systematic drift.

use drow_core::pose::{heading, pose, wrap_angle, Pose};
use nalgebra::Vector2;
use rand::Rng;
use rand_distr::StandardNormal;
use super::config::RobotConfig;
use super::raycast::P2;
use super::world::{dist, World};

/// Dead-reckoning from noisy wheel increments.
#[derive(Clone, Debug)]
pub struct Odometry {
    /// The integrated (drifting) pose in the odometry frame, which starts at the origin.
    pub pose: Pose,
    scale_bias: f64,
    drift_per_m: f64,
    trans_noise: f64,
    rot_noise: f64,
}

impl Odometry {
    /// Odometry with biases drawn from `cfg`.
    pub fn new(cfg: &RobotConfig, rng: &mut impl Rng) -> Self {
        let n = |rng: &mut dyn rand::RngCore| -> f64 { rng.sample(StandardNormal) };
        Odometry {
            pose: Pose::identity(),
            scale_bias: 0.5 * cfg.odom_trans_noise * n(rng),
            drift_per_m: cfg.odom_drift_rad_per_m * n(rng),
            trans_noise: cfg.odom_trans_noise,
            rot_noise: cfg.odom_rot_noise,
        }
    }

    /// Integrates the true motion from `before` to `after`, measured with noise.
    /// A robot that does not move measures no motion (its wheels do not turn).
    pub fn integrate(&mut self, before: Pose, after: Pose, rng: &mut impl Rng) {
        // The true motion in the robot's frame before it: what the wheels measure.
        let step = before.inv_mul(&after);
        let (fwd, left) = (step.translation.x, step.translation.y);
        let dth = heading(&step);
        let trans = fwd.hypot(left);
        if trans == 0.0 && dth == 0.0 {
            return;
        }
        let n = |rng: &mut dyn rand::RngCore| -> f64 { rng.sample(StandardNormal) };
        let sigma_t = self.trans_noise * trans;
        let fwd = fwd * (1.0 + self.scale_bias) + sigma_t * n(rng);
        let left = left * (1.0 + self.scale_bias) + 0.3 * sigma_t * n(rng);
        let dth = dth + self.drift_per_m * trans + (self.rot_noise * dth.abs() + 0.2 * self.rot_noise * trans) * n(rng);
        self.pose *= pose(fwd, left, dth);
    }
}

/// The robot.
#[derive(Clone, Debug)]
pub struct Robot {
    /// True pose in the world.
    pub pose: Pose,
    /// Odometry.
    pub odom: Odometry,
    /// Drives (else stands still for the whole sequence).
    pub driving: bool,
    speed: f64,
    route: Vec<usize>,
    next: usize,
    pause_until: f64,
}

impl Robot {
    /// A robot at a random waypoint of the main area, heading roughly along or across it.
    pub fn place(world: &World, cfg: &RobotConfig, rng: &mut impl Rng) -> Robot {
        let main: Vec<usize> = (0..world.nav.nodes.len()).filter(|&n| world.nav.area[n] == 0).collect();
        let candidates: Vec<usize> = main.iter().copied().filter(|&n| world.obstacles.clearance(world.nav.nodes[n]) > 0.6).collect();
        let pool = if candidates.is_empty() { &main } else { &candidates };
        let at = if pool.is_empty() { ((world.main.x0 + world.main.x1) / 2.0, (world.main.y0 + world.main.y1) / 2.0) } else { world.nav.nodes[pool[rng.random_range(0..pool.len())]] };
        let heading = if rng.random::<f64>() < 0.7 {
            rng.random_range(0..4) as f64 * std::f64::consts::FRAC_PI_2 + rng.random_range(-0.35..0.35)
        } else {
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
        };
        let driving = rng.random::<f64>() < cfg.driving_prob;
        let speed = if cfg.speed_mps[1] > cfg.speed_mps[0] { rng.random_range(cfg.speed_mps[0]..cfg.speed_mps[1]) } else { cfg.speed_mps[0] };
        Robot { pose: pose(at.0, at.1, heading), odom: Odometry::new(cfg, rng), driving, speed, route: Vec::new(), next: 0, pause_until: 0.0 }
    }

    /// Position.
    pub fn position(&self) -> P2 {
        (self.pose.translation.x, self.pose.translation.y)
    }

    /// Drives for `dt` seconds (if driving), stopping for people within `people` ahead.
    pub fn step(&mut self, world: &World, people: &[P2], dt: f64, now: f64, rng: &mut impl Rng) {
        if !self.driving || now < self.pause_until {
            return;
        }
        if self.next >= self.route.len() {
            let from = world.nav.nearest(self.position());
            let main: Vec<usize> = (0..world.nav.nodes.len()).filter(|&n| world.nav.area[n] == 0).collect();
            if main.is_empty() {
                return;
            }
            let to = main[rng.random_range(0..main.len())];
            match world.nav.path(from, to) {
                Some(p) if p.iter().all(|&n| world.nav.area[n] == 0) && p.len() > 1 => {
                    self.route = p;
                    self.next = 1;
                }
                _ => {
                    self.pause_until = now + 1.0;
                    return;
                }
            }
        }
        let before = self.pose;
        let target = world.nav.nodes[self.route[self.next]];
        let (x, y) = self.position();
        let want = (target.1 - y).atan2(target.0 - x);
        let err = wrap_angle(want - heading(&self.pose));
        let max_turn = 0.8 * dt;
        let th = wrap_angle(heading(&self.pose) + err.clamp(-max_turn, max_turn));
        let (c, s) = (th.cos(), th.sin());
        let blocked = people.iter().any(|p| {
            let (dx, dy) = (p.0 - x, p.1 - y);
            let ahead = c * dx + s * dy;
            ahead > 0.0 && ahead < 1.0 && (-s * dx + c * dy).abs() < 0.45
        });
        let v = if blocked { 0.0 } else { self.speed * err.cos().max(0.0) };
        self.pose = pose(x, y, th) * nalgebra::Translation2::from(Vector2::new(v * dt, 0.0));
        if dist(self.position(), target) < 0.4 {
            self.next += 1;
            if self.next >= self.route.len() && rng.random::<f64>() < 0.5 {
                self.pause_until = now + rng.random_range(0.5..4.0);
            }
        }
        self.odom.integrate(before, self.pose, rng);
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use super::*;

    #[test]
    fn odometry_is_exact_at_rest_and_drifts_when_driving() {
        let cfg = RobotConfig::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut o = Odometry::new(&cfg, &mut rng);
        o.integrate(pose(1.0, 1.0, 0.3), pose(1.0, 1.0, 0.3), &mut rng);
        assert_eq!(o.pose, Pose::identity());
        // Drive 10 m straight in 0.1 m steps: close to (10, 0) but not exactly.
        let mut p = Pose::identity();
        for k in 1..=100 {
            let q = pose(0.1 * k as f64, 0.0, 0.0);
            o.integrate(p, q, &mut rng);
            p = q;
        }
        let err = (o.pose.translation.x - 10.0).hypot(o.pose.translation.y);
        assert!(err > 1e-4 && err < 1.0, "drift {err}, pose {:?}", o.pose);
    }
}
