//! Seeded world generation: a main area (corridor or hall) with side rooms, doorways and
//! alcoves, textured walls (steps, recesses, radiators, glass and dark panels), pillars,
//! furniture and clutter, and the navigation graph people and the robot move on.

use rand::Rng;
use std::collections::VecDeque;
use super::config::WorldConfig;
use super::furniture::{box_sides, transform, Kind, Template};
use super::raycast::{segment_distance, Geometry, Shape, Surface, P2};

/// Axis-aligned rectangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    /// Lower x.
    pub x0: f64,
    /// Lower y.
    pub y0: f64,
    /// Upper x.
    pub x1: f64,
    /// Upper y.
    pub y1: f64,
}

impl Rect {
    fn contains(&self, p: P2, margin: f64) -> bool {
        p.0 >= self.x0 + margin && p.0 <= self.x1 - margin && p.1 >= self.y0 + margin && p.1 <= self.y1 - margin
    }
    fn area(&self) -> f64 {
        (self.x1 - self.x0) * (self.y1 - self.y0)
    }
}

/// Something agents keep away from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Obstacle {
    /// A furniture footprint or pillar.
    Circle(P2, f64),
    /// A wall piece.
    Segment(P2, P2),
}

impl Obstacle {
    /// Distance from `p` to the obstacle's boundary (negative inside a circle) and the unit
    /// vector pointing from the obstacle to `p`.
    pub fn distance(&self, p: P2) -> (f64, P2) {
        let (closest, d) = match *self {
            Obstacle::Circle(c, r) => {
                let d = (p.0 - c.0).hypot(p.1 - c.1);
                return (d - r, if d > 1e-9 { ((p.0 - c.0) / d, (p.1 - c.1) / d) } else { (1.0, 0.0) });
            }
            Obstacle::Segment(a, b) => {
                let (ex, ey) = (b.0 - a.0, b.1 - a.1);
                let len2 = (ex * ex + ey * ey).max(1e-12);
                let u = (((p.0 - a.0) * ex + (p.1 - a.1) * ey) / len2).clamp(0.0, 1.0);
                let c = (a.0 + u * ex, a.1 + u * ey);
                (c, (p.0 - c.0).hypot(p.1 - c.1))
            }
        };
        (d, if d > 1e-9 { ((p.0 - closest.0) / d, (p.1 - closest.1) / d) } else { (1.0, 0.0) })
    }

    fn bounding_circle(&self) -> (P2, f64) {
        match *self {
            Obstacle::Circle(c, r) => (c, r),
            Obstacle::Segment(a, b) => (((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0), 0.5 * (b.0 - a.0).hypot(b.1 - a.1)),
        }
    }
}

/// Uniform grid of obstacle indices: each cell lists the obstacles within `reach` of it.
#[derive(Clone, Debug)]
pub struct ObstacleGrid {
    origin: P2,
    cell: f64,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<u32>>,
    /// Every obstacle.
    pub obstacles: Vec<Obstacle>,
}

impl ObstacleGrid {
    /// Indexes `obstacles` over `bounds` so that a query finds all within `reach` metres.
    pub fn new(obstacles: Vec<Obstacle>, bounds: Rect, reach: f64) -> Self {
        let cell = 1.0;
        let origin = (bounds.x0 - 1.0, bounds.y0 - 1.0);
        let nx = ((bounds.x1 - bounds.x0 + 2.0) / cell).ceil() as usize + 1;
        let ny = ((bounds.y1 - bounds.y0 + 2.0) / cell).ceil() as usize + 1;
        let mut cells = vec![Vec::new(); nx * ny];
        for (k, o) in obstacles.iter().enumerate() {
            let (c, r) = o.bounding_circle();
            let r = r + reach + cell;
            let (i0, i1) = (((c.0 - r - origin.0) / cell).floor().max(0.0) as usize, (((c.0 + r - origin.0) / cell) as usize).min(nx - 1));
            let (j0, j1) = (((c.1 - r - origin.1) / cell).floor().max(0.0) as usize, (((c.1 + r - origin.1) / cell) as usize).min(ny - 1));
            for j in j0..=j1 {
                for i in i0..=i1 {
                    // Keep the cell only if its centre is near enough the obstacle.
                    let centre = (origin.0 + (i as f64 + 0.5) * cell, origin.1 + (j as f64 + 0.5) * cell);
                    if o.distance(centre).0 <= reach + cell {
                        cells[j * nx + i].push(k as u32);
                    }
                }
            }
        }
        ObstacleGrid { origin, cell, nx, ny, cells, obstacles }
    }

    /// Obstacles near `p` (a superset of those within `reach`).
    pub fn near(&self, p: P2) -> impl Iterator<Item = &Obstacle> {
        let i = ((p.0 - self.origin.0) / self.cell).floor();
        let j = ((p.1 - self.origin.1) / self.cell).floor();
        let list: &[u32] = if i >= 0.0 && j >= 0.0 && (i as usize) < self.nx && (j as usize) < self.ny {
            &self.cells[j as usize * self.nx + i as usize]
        } else {
            &[]
        };
        list.iter().map(|&k| &self.obstacles[k as usize])
    }

    /// Distance from `p` to the nearest obstacle (capped at the grid's reach).
    pub fn clearance(&self, p: P2) -> f64 {
        self.near(p).map(|o| o.distance(p).0).fold(f64::INFINITY, f64::min)
    }
}

/// Where a person can sit: the seat centre and the way they face.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seat {
    /// Seat centre.
    pub at: P2,
    /// Facing direction (radians).
    pub facing: f64,
}

/// Waypoints agents and the robot walk between.
#[derive(Clone, Debug, Default)]
pub struct NavGraph {
    /// Node positions.
    pub nodes: Vec<P2>,
    /// Area of each node (0: the main area, then the side rooms).
    pub area: Vec<usize>,
    /// Neighbours of each node.
    pub edges: Vec<Vec<u32>>,
}

impl NavGraph {
    /// Shortest path (fewest hops) from `a` to `b`, both included; `None` if unreachable.
    pub fn path(&self, a: usize, b: usize) -> Option<Vec<usize>> {
        let mut prev = vec![usize::MAX; self.nodes.len()];
        let mut queue = VecDeque::from([a]);
        prev[a] = a;
        while let Some(n) = queue.pop_front() {
            if n == b {
                let mut path = vec![b];
                let mut k = b;
                while k != a {
                    k = prev[k];
                    path.push(k);
                }
                path.reverse();
                return Some(path);
            }
            for &m in &self.edges[n] {
                if prev[m as usize] == usize::MAX {
                    prev[m as usize] = n;
                    queue.push_back(m as usize);
                }
            }
        }
        None
    }

    /// The node nearest to `p`.
    pub fn nearest(&self, p: P2) -> usize {
        (0..self.nodes.len())
            .min_by(|&i, &j| dist(self.nodes[i], p).total_cmp(&dist(self.nodes[j], p)))
            .unwrap_or(0)
    }
}

/// Euclidean distance.
#[inline]
pub fn dist(a: P2, b: P2) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// A generated world: static shapes for the scanner, obstacles and waypoints for motion.
#[derive(Clone, Debug)]
pub struct World {
    /// Preset name.
    pub preset: String,
    /// Static shapes the scanner sees (owner 0).
    pub shapes: Vec<Shape>,
    /// Walls and footprints, indexed for proximity queries.
    pub obstacles: ObstacleGrid,
    /// Waypoints.
    pub nav: NavGraph,
    /// Chairs people may sit on.
    pub seats: Vec<Seat>,
    /// The main area (corridor or hall).
    pub main: Rect,
    /// The side rooms and alcoves.
    pub rooms: Vec<Rect>,
}

/// A gap in a wall line: its centre coordinate along the wall and its half width.
#[derive(Clone, Copy, Debug)]
struct Opening {
    /// Wall line: y of a horizontal wall.
    wall_y: f64,
    x0: f64,
    x1: f64,
}

struct Builder<'a, R: Rng> {
    cfg: &'a WorldConfig,
    rng: &'a mut R,
    shapes: Vec<Shape>,
    obstacles: Vec<Obstacle>,
    seats: Vec<Seat>,
    footprints: Vec<(P2, f64)>,
}

impl<R: Rng> Builder<'_, R> {
    fn u(&mut self, [lo, hi]: [f64; 2]) -> f64 {
        if hi > lo {
            self.rng.random_range(lo..hi)
        } else {
            lo
        }
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng.random::<f64>() < p
    }

    fn surface(&mut self, glass: bool) -> Surface {
        let u = self.rng.random::<f64>();
        if glass && u < self.cfg.glass_prob {
            Surface::Glass
        } else if u < self.cfg.glass_prob + self.cfg.dark_prob {
            Surface::Dark { max_range: self.rng.random_range(1.0..5.0) }
        } else {
            Surface::Solid
        }
    }

    /// A wall from `a` to `b` with `inward` the unit normal into the walkable side: split into
    /// panels with small steps, some glass or dark, some with a radiator or pilaster.
    fn wall(&mut self, a: P2, b: P2, inward: P2) {
        let len = dist(a, b);
        if len < 1e-6 {
            return;
        }
        let dir = ((b.0 - a.0) / len, (b.1 - a.1) / len);
        let mut s = 0.0;
        while s < len - 1e-6 {
            let piece = self.u([0.6, 3.0]).min(len - s);
            let off = self.u([-0.012, 0.012]);
            let p = (a.0 + dir.0 * s + inward.0 * off, a.1 + dir.1 * s + inward.1 * off);
            let q = (a.0 + dir.0 * (s + piece) + inward.0 * off, a.1 + dir.1 * (s + piece) + inward.1 * off);
            let surface = self.surface(true);
            self.shapes.push(Shape { geometry: Geometry::Segment { p, q }, surface, owner: 0 });
            self.obstacles.push(Obstacle::Segment(p, q));
            if piece > 0.8 && self.chance(0.25) {
                // Radiator, pilaster or skirting box standing out of the wall.
                let (w, d) = (self.u([0.3, piece.min(1.4)]), self.u([0.04, 0.16]));
                let along = s + self.u([0.0, piece - w]) + w / 2.0;
                let c = (a.0 + dir.0 * along + inward.0 * (off + d / 2.0), a.1 + dir.1 * along + inward.1 * (off + d / 2.0));
                let angle = dir.1.atan2(dir.0);
                let surface = self.surface(false);
                for g in box_sides(w, d) {
                    let g = transform(&g, c, angle);
                    self.shapes.push(Shape { geometry: g, surface, owner: 0 });
                    if let Geometry::Segment { p, q } = g {
                        self.obstacles.push(Obstacle::Segment(p, q));
                    }
                }
            }
            s += piece;
        }
    }

    fn free(&self, c: P2, r: f64) -> bool {
        self.footprints.iter().all(|(f, fr)| dist(*f, c) > fr + r)
    }

    /// Places an item if its footprint is free; returns whether it was placed.
    fn place(&mut self, t: &Template, c: P2, angle: f64) -> bool {
        let fp = t.footprint(c, angle);
        if !fp.iter().all(|(f, r)| self.free(*f, *r)) {
            return false;
        }
        let surface = self.surface(false);
        for g in &t.parts {
            self.shapes.push(Shape { geometry: transform(g, c, angle), surface, owner: 0 });
        }
        for (f, r) in &fp {
            self.obstacles.push(Obstacle::Circle(*f, *r * 0.8));
        }
        self.footprints.extend(fp);
        if t.kind.is_seat() {
            self.seats.push(Seat { at: c, facing: angle });
        }
        true
    }

    /// An item against the wall line of `area` at `along` (0..1 of its perimeter side).
    fn furnish_wall(&mut self, area: Rect, openings: &[Opening], count: usize) {
        for _ in 0..count {
            let t = Template::sample(Kind::sample(&self.cfg.furniture, self.rng), self.rng);
            // A side: 0 south, 1 north, 2 west, 3 east; long sides more often.
            let (w, h) = (area.x1 - area.x0, area.y1 - area.y0);
            let side = if self.rng.random::<f64>() < w / (w + h) { self.rng.random_range(0..2) } else { self.rng.random_range(2..4) };
            // Items face into the room; tables and cabinets lie with their long side on the wall.
            let depth = match t.kind {
                Kind::Chair | Kind::Armchair | Kind::OfficeChair => t.half.0,
                _ => t.half.0.min(t.half.1),
            };
            let lie = if matches!(t.kind, Kind::Chair | Kind::Armchair | Kind::OfficeChair) || t.half.0 <= t.half.1 { 0.0 } else { std::f64::consts::FRAC_PI_2 };
            let gap = self.u([0.02, 0.15]);
            let jitter = self.u([-0.15, 0.15]);
            let (c, facing) = match side {
                0 => ((self.u([area.x0 + 0.4, area.x1 - 0.4]), area.y0 + depth + gap), std::f64::consts::FRAC_PI_2),
                1 => ((self.u([area.x0 + 0.4, area.x1 - 0.4]), area.y1 - depth - gap), -std::f64::consts::FRAC_PI_2),
                2 => ((area.x0 + depth + gap, self.u([area.y0 + 0.4, area.y1 - 0.4])), 0.0),
                _ => ((area.x1 - depth - gap, self.u([area.y0 + 0.4, area.y1 - 0.4])), std::f64::consts::PI),
            };
            let in_doorway = openings.iter().any(|o| (c.1 - o.wall_y).abs() < 1.2 && c.0 > o.x0 - 0.5 && c.0 < o.x1 + 0.5);
            // Keep a walking lane free in narrow corridors.
            let narrow = (w.min(h) - 2.0 * (depth + gap)) < 1.3;
            if in_doorway || narrow {
                continue;
            }
            self.place(&t, c, facing + lie + jitter);
        }
    }

    /// Free-standing furniture: tables with chairs around them, singles, pillars.
    fn furnish_open(&mut self, area: Rect, count: usize) {
        for _ in 0..count {
            let c = (self.u([area.x0 + 1.0, area.x1 - 1.0]), self.u([area.y0 + 1.0, area.y1 - 1.0]));
            let kind = Kind::sample(&self.cfg.furniture, self.rng);
            let angle = self.u([-3.2, 3.2]);
            let t = Template::sample(kind, self.rng);
            if !self.place(&t, c, angle) {
                continue;
            }
            if matches!(kind, Kind::Table | Kind::PedestalTable) {
                // A few chairs around the table, facing it.
                let n = self.rng.random_range(1..=4);
                let a0 = self.u([0.0, 6.3]);
                for k in 0..n {
                    let a = a0 + k as f64 * std::f64::consts::TAU / n as f64 + self.u([-0.3, 0.3]);
                    let d = t.half.0.max(t.half.1).min(0.6) + self.u([0.25, 0.45]);
                    let chair = Template::sample(if self.chance(0.8) { Kind::Chair } else { Kind::Stool }, self.rng);
                    let at = (c.0 + d * a.cos(), c.1 + d * a.sin());
                    let facing = a + std::f64::consts::PI + self.u([-0.3, 0.3]);
                    self.place(&chair, at, facing);
                }
            }
        }
    }

    fn pillars(&mut self, area: Rect, count: usize) {
        for _ in 0..count {
            let c = (self.u([area.x0 + 1.0, area.x1 - 1.0]), self.u([area.y0 + 1.0, area.y1 - 1.0]));
            let r = self.u([0.15, 0.3]);
            if !self.free(c, r + 0.5) {
                continue;
            }
            let surface = self.surface(false);
            if self.chance(0.5) {
                self.shapes.push(Shape { geometry: Geometry::Circle { centre: c, radius: r }, surface, owner: 0 });
            } else {
                let angle = self.u([0.0, 0.2]);
                for g in box_sides(2.0 * r, 2.0 * r) {
                    self.shapes.push(Shape { geometry: transform(&g, c, angle), surface, owner: 0 });
                }
            }
            self.obstacles.push(Obstacle::Circle(c, r * 1.42));
            self.footprints.push((c, r * 1.42));
        }
    }

    /// Bags, boxes, shoes and the like along the walls of `area`.
    fn clutter(&mut self, area: Rect, count: usize) {
        for _ in 0..count {
            let along_x = self.chance(0.7);
            let gap = self.u([0.05, 0.4]);
            let c = if along_x {
                let y = if self.chance(0.5) { area.y0 + gap } else { area.y1 - gap };
                (self.u([area.x0 + 0.2, area.x1 - 0.2]), y)
            } else {
                let x = if self.chance(0.5) { area.x0 + gap } else { area.x1 - gap };
                (x, self.u([area.y0 + 0.2, area.y1 - 0.2]))
            };
            let g = match self.rng.random_range(0..3) {
                0 => Geometry::Circle { centre: c, radius: self.u([0.02, 0.12]) },
                1 => Geometry::Ellipse { centre: c, a: self.u([0.08, 0.25]), b: self.u([0.04, 0.12]), angle: self.u([0.0, 3.2]) },
                _ => {
                    let (l, d, a) = (self.u([0.1, 0.5]), self.u([0.1, 0.4]), self.u([0.0, 3.2]));
                    for s in box_sides(l, d) {
                        self.shapes.push(Shape::solid(transform(&s, c, a), 0));
                    }
                    self.obstacles.push(Obstacle::Circle(c, 0.5 * l.hypot(d)));
                    continue;
                }
            };
            let (bc, br) = g.bounding_circle();
            self.shapes.push(Shape::solid(g, 0));
            self.obstacles.push(Obstacle::Circle(bc, br));
        }
    }
}

impl World {
    /// Generates a world from `cfg` with `rng` (the same stream gives the same world).
    pub fn generate(cfg: &WorldConfig, rng: &mut impl Rng) -> World {
        let mut b = Builder { cfg, rng, shapes: Vec::new(), obstacles: Vec::new(), seats: Vec::new(), footprints: Vec::new() };
        let (len, width) = (b.u(cfg.length_m), b.u(cfg.width_m));
        let main = Rect { x0: 0.0, y0: 0.0, x1: len, y1: width };
        let mut rooms = Vec::new();
        let mut openings = Vec::new();
        // Long walls: south (y = 0, rooms below) and north (y = width, rooms above).
        for (wall_y, out) in [(0.0, -1.0), (width, 1.0)] {
            let inward = (0.0, -out);
            let mut x = 0.0;
            while x < len - 1e-6 {
                let mut w = b.u(cfg.room_width_m);
                if len - x - w < cfg.room_width_m[0] {
                    w = len - x;
                }
                let has_room = w >= cfg.room_width_m[0] && b.chance(cfg.room_prob);
                if !has_room {
                    b.wall((x, wall_y), (x + w, wall_y), inward);
                    x += w;
                    continue;
                }
                let depth = b.u(cfg.room_depth_m);
                let alcove = b.chance(cfg.alcove_prob);
                let (o0, o1) = if alcove {
                    let m = b.u([0.0, 0.6]);
                    (x + m, x + w - b.u([0.0, 0.6]))
                } else {
                    let dw = b.u(cfg.door_width_m);
                    let at = b.u([x + 0.3, x + w - 0.3 - dw]);
                    (at, at + dw)
                };
                b.wall((x, wall_y), (o0, wall_y), inward);
                b.wall((o1, wall_y), (x + w, wall_y), inward);
                let far = wall_y + out * depth;
                let room = Rect { x0: x, x1: x + w, y0: wall_y.min(far), y1: wall_y.max(far) };
                b.wall((x, far), (x + w, far), (0.0, -out));
                b.wall((x, wall_y), (x, far), (1.0, 0.0));
                b.wall((x + w, wall_y), (x + w, far), (-1.0, 0.0));
                let open = alcove || b.chance(cfg.door_open_prob);
                if open {
                    if !alcove {
                        // The door leaf stands open into the room, hinged at one side.
                        let (hinge, sign) = if b.chance(0.5) { (o0, 1.0) } else { (o1, -1.0) };
                        let psi = b.u([0.0, 1.3]);
                        let dw = o1 - o0;
                        let start = (hinge, wall_y + out * 0.03);
                        let end = (hinge - sign * dw * psi.sin(), start.1 + out * dw * psi.cos());
                        let leaf = Geometry::Segment { p: start, q: end };
                        b.shapes.push(Shape::solid(leaf, 0));
                        if let Geometry::Segment { p, q } = leaf {
                            b.obstacles.push(Obstacle::Segment(p, q));
                        }
                    }
                    openings.push(Opening { wall_y, x0: o0, x1: o1 });
                    rooms.push(room);
                } else {
                    // Closed door, slightly recessed.
                    let y = wall_y + out * 0.06;
                    let surface = b.surface(false);
                    b.shapes.push(Shape { geometry: Geometry::Segment { p: (o0, y), q: (o1, y) }, surface, owner: 0 });
                    b.obstacles.push(Obstacle::Segment((o0, wall_y), (o1, wall_y)));
                }
                x += w;
            }
        }
        b.wall((0.0, 0.0), (0.0, width), (1.0, 0.0));
        b.wall((len, 0.0), (len, width), (-1.0, 0.0));

        let wall_len = 2.0 * (len + width);
        b.pillars(main, (cfg.pillars_per_100m2 * main.area() / 100.0).round() as usize);
        let n_wall = (cfg.wall_furniture_per_m * wall_len).round() as usize;
        b.furnish_wall(main, &openings, n_wall);
        if width >= 4.0 {
            b.furnish_open(main, (cfg.open_furniture_per_100m2 * main.area() / 100.0).round() as usize);
        }
        for room in &rooms {
            let n = b.u(cfg.room_furniture).round() as usize;
            let room_openings: Vec<Opening> = openings.iter().filter(|o| o.x0 >= room.x0 - 1e-9 && o.x1 <= room.x1 + 1e-9).copied().collect();
            let n_open = n / 3;
            b.furnish_wall(*room, &room_openings, n - n_open);
            if room.x1 - room.x0 >= 3.0 && room.y1 - room.y0 >= 3.0 {
                b.furnish_open(*room, n_open);
            }
        }
        b.clutter(main, (cfg.clutter_per_m * wall_len).round() as usize);

        let bounds = Rect { x0: -1.0, y0: -cfg.room_depth_m[1] - 1.0, x1: len + 1.0, y1: width + cfg.room_depth_m[1] + 1.0 };
        let obstacles = ObstacleGrid::new(b.obstacles, bounds, 1.5);
        let seats = b.seats;
        let nav = build_nav(main, &rooms, &openings, &obstacles);
        World { preset: cfg.name.clone(), shapes: b.shapes, obstacles, nav, seats, main, rooms }
    }

    /// True if `p` is inside the main area or a room.
    pub fn is_inside(&self, p: P2) -> bool {
        self.main.contains(p, 0.0) || self.rooms.iter().any(|r| r.contains(p, 0.0))
    }
}

/// Grid waypoints in every area, linked within an area where the way is clear and across
/// openings.
fn build_nav(main: Rect, rooms: &[Rect], openings: &[Opening], obstacles: &ObstacleGrid) -> NavGraph {
    let mut nav = NavGraph::default();
    let spacing = 0.9;
    let inset = 0.4;
    for (area_id, area) in std::iter::once(&main).chain(rooms).enumerate() {
        let (w, h) = (area.x1 - area.x0 - 2.0 * inset, area.y1 - area.y0 - 2.0 * inset);
        if w < 0.0 || h < 0.0 {
            continue;
        }
        let (nx, ny) = ((w / spacing).ceil() as usize + 1, (h / spacing).ceil() as usize + 1);
        for j in 0..ny {
            for i in 0..nx {
                let x = area.x0 + inset + if nx > 1 { w * i as f64 / (nx - 1) as f64 } else { w / 2.0 };
                let y = area.y0 + inset + if ny > 1 { h * j as f64 / (ny - 1) as f64 } else { h / 2.0 };
                if obstacles.clearance((x, y)) > 0.35 {
                    nav.nodes.push((x, y));
                    nav.area.push(area_id);
                }
            }
        }
    }
    nav.edges = vec![Vec::new(); nav.nodes.len()];
    let clear = |a: P2, b: P2| {
        let n = (dist(a, b) / 0.15).ceil() as usize;
        (0..=n).all(|k| {
            let t = k as f64 / n.max(1) as f64;
            obstacles.clearance((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))) > 0.3
        })
    };
    for i in 0..nav.nodes.len() {
        for j in i + 1..nav.nodes.len() {
            let (a, b) = (nav.nodes[i], nav.nodes[j]);
            let d = dist(a, b);
            if d > 2.0 * spacing || d < 1e-9 {
                continue;
            }
            let linked = if nav.area[i] == nav.area[j] {
                d <= spacing * 1.5
            } else {
                // Across an opening: the segment must cross the wall line inside it.
                openings.iter().any(|o| {
                    if (a.1 - o.wall_y) * (b.1 - o.wall_y) >= 0.0 {
                        return false;
                    }
                    let t = (o.wall_y - a.1) / (b.1 - a.1);
                    let x = a.0 + t * (b.0 - a.0);
                    x > o.x0 + 0.3 && x < o.x1 - 0.3
                })
            };
            if linked && clear(a, b) {
                nav.edges[i].push(j as u32);
                nav.edges[j].push(i as u32);
            }
        }
    }
    largest_component(&nav)
}

/// The graph restricted to its largest connected component: pockets walled in by furniture
/// are no place to start a walk.
fn largest_component(nav: &NavGraph) -> NavGraph {
    let n = nav.nodes.len();
    let mut comp = vec![usize::MAX; n];
    let mut sizes = Vec::new();
    for start in 0..n {
        if comp[start] != usize::MAX {
            continue;
        }
        let id = sizes.len();
        let mut stack = vec![start];
        comp[start] = id;
        let mut size = 0;
        while let Some(k) = stack.pop() {
            size += 1;
            for &m in &nav.edges[k] {
                if comp[m as usize] == usize::MAX {
                    comp[m as usize] = id;
                    stack.push(m as usize);
                }
            }
        }
        sizes.push(size);
    }
    let Some(best) = (0..sizes.len()).max_by_key(|&c| (sizes[c], usize::MAX - c)) else { return nav.clone() };
    let mut remap = vec![u32::MAX; n];
    let mut out = NavGraph::default();
    for k in (0..n).filter(|&k| comp[k] == best) {
        remap[k] = out.nodes.len() as u32;
        out.nodes.push(nav.nodes[k]);
        out.area.push(nav.area[k]);
    }
    out.edges = (0..n).filter(|&k| comp[k] == best).map(|k| nav.edges[k].iter().map(|&m| remap[m as usize]).collect()).collect();
    out
}

/// Distance from `p` to the nearest static wall piece (for tests and placement checks).
pub fn wall_distance(world: &World, p: P2) -> f64 {
    world
        .shapes
        .iter()
        .filter_map(|s| match s.geometry {
            Geometry::Segment { p: a, q } => Some(segment_distance(p, a, q)),
            _ => None,
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use super::*;

    fn world(seed: u64, preset: &str) -> World {
        let cfg = WorldConfig::load(preset).unwrap();
        World::generate(&cfg, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed))
    }

    #[test]
    fn worlds_are_seeded_and_walkable() {
        for preset in WorldConfig::preset_names() {
            let a = world(3, preset);
            let b = world(3, preset);
            assert_eq!(a.shapes, b.shapes, "{preset}: same seed, same world");
            assert_ne!(a.shapes, world(4, preset).shapes);
            assert!(a.shapes.len() > 50, "{preset}: {} shapes", a.shapes.len());
            let main_nodes: Vec<usize> = (0..a.nav.nodes.len()).filter(|&i| a.nav.area[i] == 0).collect();
            assert!(main_nodes.len() >= 10, "{preset}: {} main nodes", main_nodes.len());
            // The main area is one connected walkable region.
            let reachable = main_nodes.iter().filter(|&&n| a.nav.path(main_nodes[0], n).is_some()).count();
            assert_eq!(reachable, main_nodes.len(), "{preset}");
            let area = (a.main.x1 - a.main.x0) * (a.main.y1 - a.main.y0);
            assert!(main_nodes.len() as f64 > 0.3 * area / 0.81, "{preset}: most of the main area is walkable");
            for &n in &main_nodes {
                assert!(a.obstacles.clearance(a.nav.nodes[n]) > 0.35);
            }
            let legs = a.shapes.iter().filter(|s| matches!(s.geometry, Geometry::Circle { radius, .. } if radius < 0.08)).count();
            assert!(legs >= 10, "{preset}: only {legs} leg-like distractors");
        }
    }

    #[test]
    fn posts_appear_only_when_their_weight_is_set() {
        let leg_sized = |w: &World| w.shapes.iter().filter(|s| matches!(s.geometry, Geometry::Circle { radius, .. } if (0.07..0.09).contains(&radius))).count();
        let mut cfg = WorldConfig::load("open-hall").unwrap();
        assert_eq!(cfg.furniture.post, 0.0, "the shipped presets leave posts off");
        let without = World::generate(&cfg, &mut rand_chacha::ChaCha8Rng::seed_from_u64(2));
        cfg.furniture.post = 20.0;
        let with = World::generate(&cfg, &mut rand_chacha::ChaCha8Rng::seed_from_u64(2));
        // Otherwise only the odd piece of clutter is a 7-9 cm circle.
        assert!(leg_sized(&with) >= leg_sized(&without) + 5, "{} vs {} thick circles", leg_sized(&with), leg_sized(&without));
    }

    #[test]
    fn nav_path_is_connected_steps() {
        let w = world(9, "care-home-aisle");
        let p = w.nav.path(0, w.nav.nearest((w.main.x1, w.main.y1))).expect("corridor end reachable");
        for pair in p.windows(2) {
            assert!(w.nav.edges[pair[0]].contains(&(pair[1] as u32)));
        }
    }
}
