//! People and their mobility aids at leg height, and how they move.
//!
//! Persons are two legs with a walking gait (stride and cadence growing with speed), or one
//! wide blob in a long coat or dress; walker users push a rollator (four thin tubes ahead of
//! them); wheelchair users are two thin wheel arcs, caster tubes, footrest and their shins
//! between, optionally pushed. Agents follow waypoint routes with a social-force model
//! (goal attraction, repulsion from people, the robot, walls and furniture), pause and turn,
//! walk in groups, stand, or sit on chairs.
// Headings are drawn from -3.14..3.14, not -PI..PI: those draws made the simulated data the
// shipped models were trained and evaluated on, and PI would move every scene.
#![allow(clippy::approx_constant)]

use drow_core::dataset::Class;
use drow_core::pose::wrap_angle;
use rand::Rng;
use super::config::PeopleConfig;
use super::raycast::{Geometry, Shape, P2};
use super::world::{dist, World};

/// What the legs look like at scan height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Body {
    /// Two legs: semi-axes of each leg's cross-section (along, across the heading) and
    /// the lateral offset of each leg from the centre.
    Legs {
        /// Semi-axis along the heading.
        along: f64,
        /// Semi-axis across the heading.
        across: f64,
        /// Lateral offset of each leg.
        hip: f64,
    },
    /// A long coat or dress: one blob.
    Coat {
        /// Semi-axis along the heading.
        along: f64,
        /// Semi-axis across the heading.
        across: f64,
    },
}

/// Mobility aid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Aid {
    /// Walking unaided.
    None,
    /// Rollator or walking frame pushed ahead.
    Walker {
        /// Distance between left and right tubes.
        width: f64,
        /// Distance between rear and front tubes.
        depth: f64,
        /// Tube radius.
        tube: f64,
        /// Gap from the person's centre to the rear tubes.
        gap: f64,
        /// A basket or bag between the front tubes.
        basket: bool,
    },
    /// Wheelchair with its sitter (whose shins are part of it).
    Wheelchair {
        /// Half the visible chord of each big wheel.
        wheel_half: f64,
        /// Distance between the wheels.
        track: f64,
        /// Radius of the front frame tubes.
        tube: f64,
        /// A footrest plate cuts the scan plane.
        footrest: bool,
        /// The helper pushing it, if any.
        pusher: Option<Body>,
    },
}

/// How an agent moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// Walks its route.
    Route,
    /// Stands until `until`, turning towards `face`.
    Pause {
        /// End of the pause (s).
        until: f64,
        /// Heading to turn to.
        face: f64,
    },
    /// Walks beside agent `leader` at `offset` in the leader's frame (forward, left).
    Follow {
        /// Index of the leader.
        leader: usize,
        /// Offset in the leader's frame.
        offset: P2,
    },
    /// Stands or sits in place.
    Static,
}

/// One person, with their aid.
#[derive(Clone, Debug)]
pub struct Agent {
    /// Owner id of the person's shapes; an aid's shapes (walker frame, wheelchair pusher) use `id + 1`.
    pub id: u32,
    /// Centre between the legs (for a wheelchair: the chair's centre).
    pub pos: P2,
    /// Heading (radians).
    pub heading: f64,
    /// Velocity.
    pub vel: P2,
    /// Preferred speed (m/s).
    pub pref_speed: f64,
    /// Leg appearance.
    pub body: Body,
    /// Mobility aid.
    pub aid: Aid,
    /// Movement mode.
    pub motion: Motion,
    /// Sitting on a chair (shins ahead of the seat) instead of upright.
    pub seated: bool,
    speed: f64,
    phase: f64,
    stance: (f64, f64),
    route: Vec<usize>,
    next: usize,
    stuck: f64,
}

/// Cadence in steps per second as a function of walking speed.
fn cadence(speed: f64) -> f64 {
    1.25 + 0.55 * speed
}

/// Longitudinal offset of a leg in the gait cycle `phase` in [0, 1): a stance phase
/// (60%, the foot moves back relative to the body) and a swing phase (40%, forward).
fn gait_offset(phase: f64, amplitude: f64) -> f64 {
    let p = phase.rem_euclid(1.0);
    if p < 0.6 {
        amplitude * (1.0 - 2.0 * p / 0.6)
    } else {
        let u = (p - 0.6) / 0.4;
        -amplitude + amplitude * (1.0 - (std::f64::consts::PI * u).cos())
    }
}

/// What a label is attached to: the class, the centre, the shapes' owner, and another
/// owner that must be seen too (a walker is only labelled with its user).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelSpec {
    /// Annotated class.
    pub class: Class,
    /// Centre in the world frame.
    pub centre: P2,
    /// Owner id of the shapes that make it visible.
    pub owner: u32,
    /// Owner that must be seen as well.
    pub needs: Option<u32>,
}

impl Agent {
    fn forward(&self) -> P2 {
        (self.heading.cos(), self.heading.sin())
    }

    fn at(&self, along: f64, left: f64) -> P2 {
        super::furniture::to_world(self.pos, self.heading, (along, left))
    }

    /// Collision circle: centre and radius.
    pub fn footprint(&self) -> (P2, f64) {
        match self.aid {
            Aid::None if self.seated => (self.at(0.2, 0.0), 0.35),
            Aid::None => (self.pos, if matches!(self.body, Body::Coat { .. }) { 0.3 } else { 0.25 }),
            Aid::Walker { depth, gap, .. } => (self.at((gap + depth) / 2.0, 0.0), 0.45),
            Aid::Wheelchair { pusher: Some(_), .. } => (self.at(-0.25, 0.0), 0.65),
            Aid::Wheelchair { .. } => (self.pos, 0.55),
        }
    }

    fn legs(&self, body: Body, centre_along: f64, phase: f64, owner: u32, out: &mut Vec<Shape>) {
        let step = self.speed / cadence(self.speed);
        // At shin height a leg swings about 70% as far as the foot.
        let amplitude = 0.5 * step * 0.7;
        let still = 1.0 - (self.speed / 0.3).min(1.0);
        match body {
            Body::Legs { along, across, hip } => {
                for (side, ph, stance) in [(1.0, phase, self.stance.0), (-1.0, phase + 0.5, self.stance.1)] {
                    let off = gait_offset(ph, amplitude) + still * stance;
                    let swinging = ph.rem_euclid(1.0) >= 0.6 && self.speed > 0.3;
                    let a = if swinging { along * 1.15 } else { along };
                    let centre = self.at(centre_along + off, side * hip);
                    out.push(Shape::solid(Geometry::Ellipse { centre, a, b: across, angle: self.heading }, owner));
                }
            }
            Body::Coat { along, across } => {
                let wobble = 0.35 * amplitude * (std::f64::consts::TAU * phase).sin().abs();
                let centre = self.at(centre_along, 0.0);
                out.push(Shape::solid(Geometry::Ellipse { centre, a: along + wobble, b: across, angle: self.heading }, owner));
            }
        }
    }

    /// Appends the agent's cross-sections at scan height.
    pub fn shapes(&self, out: &mut Vec<Shape>) {
        if self.seated {
            // Shins below the knees, ahead of the seat.
            if let Body::Legs { along, across, hip } = self.body {
                for (side, off) in [(1.0, self.stance.0), (-1.0, self.stance.1)] {
                    let centre = self.at(0.42 + off, side * hip);
                    out.push(Shape::solid(Geometry::Ellipse { centre, a: along, b: across, angle: self.heading }, self.id));
                }
            } else {
                self.legs(self.body, 0.35, 0.0, self.id, out);
            }
            return;
        }
        match self.aid {
            Aid::None => self.legs(self.body, 0.0, self.phase, self.id, out),
            Aid::Walker { width, depth, tube, gap, basket } => {
                self.legs(self.body, 0.0, self.phase, self.id, out);
                for along in [gap, gap + depth] {
                    for side in [0.5, -0.5] {
                        out.push(Shape::solid(Geometry::Circle { centre: self.at(along, side * width), radius: tube }, self.id + 1));
                    }
                }
                if basket {
                    let (p, q) = (self.at(gap + depth - 0.02, 0.4 * width), self.at(gap + depth - 0.02, -0.4 * width));
                    out.push(Shape::solid(Geometry::Segment { p, q }, self.id + 1));
                }
            }
            Aid::Wheelchair { wheel_half, track, tube, footrest, pusher } => {
                for side in [0.5, -0.5] {
                    let centre = self.at(-0.12, side * track);
                    out.push(Shape::solid(Geometry::Ellipse { centre, a: wheel_half, b: 0.022, angle: self.heading }, self.id));
                    out.push(Shape::solid(Geometry::Circle { centre: self.at(0.27, side * (track - 0.12)), radius: tube }, self.id));
                }
                if let Body::Legs { along, across, .. } = self.body {
                    for side in [1.0, -1.0] {
                        let centre = self.at(0.36 + 0.5 * (self.stance.0 - self.stance.1) * side, side * 0.09);
                        out.push(Shape::solid(Geometry::Ellipse { centre, a: along, b: across, angle: self.heading }, self.id));
                    }
                } else {
                    self.legs(self.body, 0.3, 0.0, self.id, out);
                }
                if footrest {
                    let (p, q) = (self.at(0.47, 0.15), self.at(0.47, -0.15));
                    out.push(Shape::solid(Geometry::Segment { p, q }, self.id));
                }
                if let Some(body) = pusher {
                    self.legs(body, -0.85, self.phase, self.id + 1, out);
                }
            }
        }
    }

    /// The labels this agent would get if seen (DROW semantics: a walker's user is a person
    /// too; a wheelchair's sitter is not, its pusher is).
    pub fn label_specs(&self, out: &mut Vec<LabelSpec>) {
        let person = |centre, owner| LabelSpec { class: Class::Person, centre, owner, needs: None };
        match self.aid {
            Aid::None if self.seated => out.push(person(self.at(0.22, 0.0), self.id)),
            Aid::None => out.push(person(self.pos, self.id)),
            Aid::Walker { depth, gap, .. } => {
                out.push(person(self.pos, self.id));
                out.push(LabelSpec { class: Class::Walker, centre: self.at(gap + depth / 2.0, 0.0), owner: self.id + 1, needs: Some(self.id) });
            }
            Aid::Wheelchair { pusher, .. } => {
                out.push(LabelSpec { class: Class::Wheelchair, centre: self.at(0.05, 0.0), owner: self.id, needs: None });
                if pusher.is_some() {
                    out.push(person(self.at(-0.85, 0.0), self.id + 1));
                }
            }
        }
    }
}

/// Everyone in the world.
#[derive(Clone, Debug, Default)]
pub struct Crowd {
    /// The agents; followers refer to their leader by index.
    pub agents: Vec<Agent>,
}

fn sample_body(cfg: &PeopleConfig, rng: &mut impl Rng) -> (Body, bool) {
    let child = rng.random::<f64>() < cfg.child_prob;
    if !child && rng.random::<f64>() < cfg.coat_prob {
        return (Body::Coat { along: rng.random_range(0.13..0.22), across: rng.random_range(0.18..0.3) }, false);
    }
    let body = if child {
        Body::Legs { along: rng.random_range(0.035..0.05), across: rng.random_range(0.03..0.045), hip: rng.random_range(0.045..0.07) }
    } else {
        Body::Legs { along: rng.random_range(0.06..0.085), across: rng.random_range(0.06..0.08), hip: rng.random_range(0.08..0.13) }
    };
    (body, child)
}

impl Crowd {
    /// Places people in `world` as `cfg` asks, away from `keep_clear` (the robot).
    pub fn populate(world: &World, cfg: &PeopleConfig, keep_clear: P2, rng: &mut impl Rng) -> Crowd {
        let mut crowd = Crowd::default();
        if world.nav.nodes.is_empty() {
            return crowd;
        }
        let count = |span: [f64; 2], rng: &mut dyn rand::RngCore| -> usize {
            let x = if span[1] > span[0] { rng.random_range(span[0]..span[1]) } else { span[0] };
            x.floor() as usize + usize::from(rng.random::<f64>() < x.fract())
        };
        let speed = |rng: &mut dyn rand::RngCore, max: f64| rng.random_range(cfg.speed_mps[0]..=cfg.speed_mps[1].max(cfg.speed_mps[0])).min(max);
        let mut used_nodes: Vec<usize> = Vec::new();
        // A waypoint away from the robot and others with `clear` metres to the nearest obstacle.
        let mut free_node = |rng: &mut dyn rand::RngCore, crowd: &Crowd, clear: f64| -> Option<usize> {
            for _ in 0..40 {
                let n = rng.random_range(0..world.nav.nodes.len());
                let p = world.nav.nodes[n];
                let ok = dist(p, keep_clear) > 1.2 && !used_nodes.contains(&n) && world.obstacles.clearance(p) >= clear;
                if ok && crowd.agents.iter().all(|a| dist(a.pos, p) > 0.9) {
                    used_nodes.push(n);
                    return Some(n);
                }
            }
            None
        };
        let add = |crowd: &mut Crowd, pos: P2, heading: f64, body: Body, aid: Aid, motion: Motion, pref: f64, rng: &mut dyn rand::RngCore| {
            let id = 1 + 2 * crowd.agents.len() as u32;
            let stance = (rng.random_range(-0.08..0.08), rng.random_range(-0.08..0.08));
            crowd.agents.push(Agent {
                id,
                pos,
                heading,
                vel: (0.0, 0.0),
                pref_speed: pref,
                body,
                aid,
                motion,
                seated: false,
                speed: 0.0,
                phase: rng.random::<f64>(),
                stance,
                route: Vec::new(),
                next: 0,
                stuck: 0.0,
            });
            crowd.agents.len() - 1
        };
        // Walking people, some in groups.
        for _ in 0..count(cfg.walking, rng) {
            let Some(n) = free_node(rng, &crowd, 0.3) else { break };
            let (body, child) = sample_body(cfg, rng);
            let pref = speed(rng, if child { 1.4 } else { 1.6 });
            let heading = rng.random_range(-3.14..3.14);
            let leader = add(&mut crowd, world.nav.nodes[n], heading, body, Aid::None, Motion::Route, pref, rng);
            if rng.random::<f64>() < cfg.group_prob {
                for k in 0..rng.random_range(1..=2) {
                    let offset = (rng.random_range(-0.3..0.1), if k == 0 { 0.7 } else { -0.7 });
                    let at = crowd.agents[leader].at(offset.0, offset.1);
                    if world.obstacles.clearance(at) > 0.3 {
                        let (body, _) = sample_body(cfg, rng);
                        add(&mut crowd, at, heading, body, Aid::None, Motion::Follow { leader, offset }, pref, rng);
                    }
                }
            }
        }
        // Standing people, alone or chatting in a circle.
        for _ in 0..count(cfg.standing, rng) {
            let Some(n) = free_node(rng, &crowd, 0.3) else { break };
            let c = world.nav.nodes[n];
            let size = if rng.random::<f64>() < cfg.group_prob { rng.random_range(2..=4) } else { 1 };
            let a0 = rng.random_range(0.0..std::f64::consts::TAU);
            for k in 0..size {
                let a = a0 + k as f64 * std::f64::consts::TAU / size as f64 + rng.random_range(-0.3..0.3);
                let r = if size == 1 { 0.0 } else { rng.random_range(0.4..0.6) };
                let at = (c.0 + r * a.cos(), c.1 + r * a.sin());
                if world.obstacles.clearance(at) < 0.25 {
                    continue;
                }
                let (body, _) = sample_body(cfg, rng);
                let face = if size == 1 { rng.random_range(-3.14..3.14) } else { a + std::f64::consts::PI };
                add(&mut crowd, at, face, body, Aid::None, Motion::Static, 1.0, rng);
            }
        }
        // People sitting on chairs.
        let mut seats: Vec<usize> = (0..world.seats.len()).collect();
        for _ in 0..count(cfg.sitting, rng) {
            if seats.is_empty() {
                break;
            }
            let s = seats.swap_remove(rng.random_range(0..seats.len()));
            let seat = world.seats[s];
            let (body, _) = sample_body(cfg, rng);
            let k = add(&mut crowd, seat.at, seat.facing, body, Aid::None, Motion::Static, 1.0, rng);
            crowd.agents[k].seated = true;
        }
        // Walker users.
        for _ in 0..count(cfg.walkers, rng) {
            let Some(n) = free_node(rng, &crowd, 0.65) else { break };
            let (body, _) = sample_body(cfg, rng);
            let aid = Aid::Walker {
                width: rng.random_range(0.45..0.62),
                depth: rng.random_range(0.45..0.65),
                tube: rng.random_range(0.011..0.02),
                gap: rng.random_range(0.18..0.32),
                basket: rng.random::<f64>() < 0.35,
            };
            let pref = speed(rng, 0.9).max(0.25);
            add(&mut crowd, world.nav.nodes[n], rng.random_range(-3.14..3.14), body, aid, Motion::Route, pref, rng);
        }
        // Wheelchairs, some pushed.
        for _ in 0..count(cfg.wheelchairs, rng) {
            let Some(n) = free_node(rng, &crowd, 0.75) else { break };
            let (body, _) = sample_body(cfg, rng);
            let body = match body {
                Body::Legs { .. } => body,
                Body::Coat { .. } => Body::Legs { along: 0.07, across: 0.06, hip: 0.09 }, // a coat drapes over the knees
            };
            let pusher = (rng.random::<f64>() < cfg.wheelchair_pushed_prob).then(|| sample_body(cfg, rng).0);
            let aid = Aid::Wheelchair {
                wheel_half: rng.random_range(0.2..0.29),
                track: rng.random_range(0.55..0.68),
                tube: rng.random_range(0.011..0.02),
                footrest: rng.random::<f64>() < 0.4,
                pusher,
            };
            let pref = speed(rng, 1.1).max(0.25);
            add(&mut crowd, world.nav.nodes[n], rng.random_range(-3.14..3.14), body, aid, Motion::Route, pref, rng);
        }
        crowd
    }

    fn new_route(agent: &mut Agent, world: &World, rng: &mut impl Rng) {
        let from = world.nav.nearest(agent.pos);
        // Most walks go along the corridor or hall; residents with aids rarely enter rooms.
        let main_share = if matches!(agent.aid, Aid::None) { 0.75 } else { 0.92 };
        let main: Vec<usize> = (0..world.nav.nodes.len()).filter(|&n| world.nav.area[n] == 0).collect();
        for _ in 0..8 {
            let to = if !main.is_empty() && rng.random::<f64>() < main_share {
                main[rng.random_range(0..main.len())]
            } else {
                rng.random_range(0..world.nav.nodes.len())
            };
            if let Some(path) = world.nav.path(from, to) {
                if path.len() >= 3 {
                    agent.route = path;
                    agent.next = 1;
                    return;
                }
            }
        }
        agent.route.clear();
    }

    /// Advances everyone by `dt` seconds at time `now`; `robot` is the robot's position.
    pub fn step(&mut self, world: &World, robot: P2, dt: f64, now: f64, cfg: &PeopleConfig, rng: &mut impl Rng) {
        let n = self.agents.len();
        let prints: Vec<(P2, f64)> = self.agents.iter().map(|a| a.footprint()).collect();
        let leaders: Vec<Option<usize>> =
            self.agents.iter().map(|a| if let Motion::Follow { leader, .. } = a.motion { Some(leader) } else { None }).collect();
        for i in 0..n {
            let (desired, pref) = {
                let a = &self.agents[i];
                match a.motion {
                    Motion::Static | Motion::Pause { .. } => ((0.0, 0.0), a.pref_speed),
                    Motion::Follow { leader, offset } => {
                        let l = &self.agents[leader];
                        let target = l.at(offset.0, offset.1);
                        let (dx, dy) = (target.0 - a.pos.0, target.1 - a.pos.1);
                        let gain = 1.2;
                        let v = (l.vel.0 + gain * dx, l.vel.1 + gain * dy);
                        let s = v.0.hypot(v.1);
                        let cap = 1.3 * a.pref_speed.max(0.5);
                        (if s > cap { (v.0 / s * cap, v.1 / s * cap) } else { v }, a.pref_speed)
                    }
                    Motion::Route => match a.route.get(a.next) {
                        Some(&node) => {
                            let t = world.nav.nodes[node];
                            let d = dist(t, a.pos).max(1e-9);
                            let s = a.pref_speed.min(d / 0.5 + 0.2);
                            (((t.0 - a.pos.0) / d * s, (t.1 - a.pos.1) / d * s), a.pref_speed)
                        }
                        None => ((0.0, 0.0), a.pref_speed),
                    },
                }
            };
            let a = &mut self.agents[i];
            if matches!(a.motion, Motion::Static) {
                a.speed = 0.0;
                continue;
            }
            let (centre, radius) = prints[i];
            let relax = 0.5;
            let mut f = ((desired.0 - a.vel.0) / relax, (desired.1 - a.vel.1) / relax);
            let heading_dir = a.forward();
            let mut push = |other: P2, r_other: f64, strength: f64| {
                let d = dist(centre, other);
                if d > 3.0 || d < 1e-9 {
                    return;
                }
                let n = ((centre.0 - other.0) / d, (centre.1 - other.1) / d);
                // People react more to what is ahead of them.
                let ahead = -(n.0 * heading_dir.0 + n.1 * heading_dir.1);
                let w = strength * (-(d - radius - r_other) / 0.3).exp() * (0.6 + 0.4 * ahead.max(0.0));
                f.0 += w * n.0;
                f.1 += w * n.1;
            };
            for (j, &(c, r)) in prints.iter().enumerate() {
                // Group members keep their formation by following, not by pushing.
                let related = leaders[i] == Some(j) || leaders[j] == Some(i);
                if j != i && !related {
                    push(c, r, 2.0);
                }
            }
            push(robot, 0.35, 3.0);
            for o in world.obstacles.near(centre) {
                let (d, n) = o.distance(centre);
                let d = d - radius;
                if d < 1.0 {
                    let w = 4.0 * (-d.max(-0.2) / 0.12).exp();
                    f.0 += w * n.0;
                    f.1 += w * n.1;
                }
            }
            a.vel.0 += f.0 * dt;
            a.vel.1 += f.1 * dt;
            let s = a.vel.0.hypot(a.vel.1);
            let cap = 1.3 * pref;
            if s > cap {
                a.vel = (a.vel.0 / s * cap, a.vel.1 / s * cap);
            }
            if matches!(a.motion, Motion::Pause { .. }) {
                a.vel = (a.vel.0 * 0.5, a.vel.1 * 0.5);
            }
            let new_pos = (a.pos.0 + a.vel.0 * dt, a.pos.1 + a.vel.1 * dt);
            // Never step into a wall or furniture (a step that gets clear again is allowed).
            let hard = match a.aid {
                Aid::None if matches!(a.body, Body::Coat { .. }) => 0.2,
                Aid::None => 0.12,
                Aid::Walker { .. } => 0.35,
                Aid::Wheelchair { .. } => 0.45,
            };
            let moved = (centre.0 + a.vel.0 * dt, centre.1 + a.vel.1 * dt);
            // The robot's body (about 0.3 m radius) is an obstacle too.
            let clearance = |p: P2| world.obstacles.clearance(p).min(dist(p, robot) - 0.3);
            let (now_clear, new_clear) = (clearance(centre), clearance(moved));
            let blocked = new_clear < hard && new_clear < now_clear;
            if blocked {
                a.vel = (0.0, 0.0);
            } else {
                a.pos = new_pos;
            }
            let s = a.vel.0.hypot(a.vel.1);
            a.speed += (s - a.speed) * (dt / 0.3).min(1.0);
            let turn_rate = if matches!(a.aid, Aid::None) { 4.0 } else { 1.8 };
            let want = match a.motion {
                Motion::Pause { face, .. } => Some(face),
                _ if s > 0.12 => Some(a.vel.1.atan2(a.vel.0)),
                _ => None,
            };
            if let Some(want) = want {
                let e = wrap_angle(want - a.heading);
                a.heading = wrap_angle(a.heading + e.clamp(-turn_rate * dt, turn_rate * dt));
            }
            a.phase = (a.phase + dt * cadence(a.speed) / 2.0).rem_euclid(1.0);
            // Waypoints, pauses and new routes.
            match a.motion {
                Motion::Route => {
                    let reach = if matches!(a.aid, Aid::None) { 0.45 } else { 0.65 };
                    // Someone blocked (by the robot standing on a waypoint, by a crowd)
                    // gives up after a while and goes elsewhere.
                    a.stuck = if a.speed < 0.1 { a.stuck + dt } else { 0.0 };
                    if a.stuck > 2.5 {
                        a.stuck = 0.0;
                        a.next = a.route.len();
                    }
                    if let Some(&node) = a.route.get(a.next) {
                        let target = world.nav.nodes[node];
                        if dist(target, a.pos) < reach || dist(target, robot) < 0.75 {
                            a.next += 1;
                            if a.next < a.route.len() && rng.random::<f64>() < cfg.pause_prob * 0.15 {
                                a.motion = Motion::Pause { until: now + rng.random_range(0.5..3.0), face: a.heading + rng.random_range(-1.5..1.5) };
                            }
                        }
                    }
                    if a.next >= a.route.len() {
                        if rng.random::<f64>() < cfg.pause_prob {
                            a.motion = Motion::Pause { until: now + rng.random_range(1.0..6.0), face: rng.random_range(-3.14..3.14) };
                        }
                        Self::new_route(a, world, rng);
                    }
                }
                Motion::Pause { until, .. } if now >= until => a.motion = Motion::Route,
                _ => {}
            }
        }
    }

    /// Appends every agent's shapes.
    pub fn shapes(&self, out: &mut Vec<Shape>) {
        for a in &self.agents {
            a.shapes(out);
        }
    }

    /// Appends every agent's label candidates.
    pub fn label_specs(&self, out: &mut Vec<LabelSpec>) {
        for a in &self.agents {
            a.label_specs(out);
        }
    }

    /// Starts every route-following agent on a route.
    pub fn start(&mut self, world: &World, rng: &mut impl Rng) {
        for a in &mut self.agents {
            if a.motion == Motion::Route {
                Self::new_route(a, world, rng);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gait_is_continuous_and_legs_alternate() {
        let amp = 0.2;
        let mut prev = gait_offset(0.0, amp);
        for k in 1..=1000 {
            let x = gait_offset(k as f64 / 1000.0, amp);
            assert!((x - prev).abs() < 0.01, "jump at {k}");
            assert!(x.abs() <= amp + 1e-12);
            prev = x;
        }
        assert!((gait_offset(0.0, amp) - amp).abs() < 1e-12);
        assert!((gait_offset(0.5, amp) + gait_offset(0.0, amp)).abs() < 0.1);
    }

    #[test]
    fn stride_grows_with_speed() {
        let step = |v: f64| v / cadence(v);
        assert!(step(0.3) < step(1.0) && step(1.0) < step(1.6));
        assert!(cadence(0.3) < cadence(1.6));
        assert!((0.55..0.8).contains(&step(1.3)), "{}", step(1.3));
    }
}
