//! Furniture at leg height: what a laser 35-40 cm above the floor sees of chairs, tables,
//! stools, bins, plants, trolleys and poles — mostly thin legs that look like human legs,
//! the distractors a detector must learn to reject.

use rand::Rng;
use super::config::FurnitureMix;
use super::raycast::{Geometry, P2};

/// Furniture kinds, in the order of [`FurnitureMix`]'s fields.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Four-legged chair.
    Chair,
    /// Upholstered armchair.
    Armchair,
    /// Four-legged table.
    Table,
    /// Table on one column.
    PedestalTable,
    /// Stool.
    Stool,
    /// Waste bin.
    Bin,
    /// Potted plant.
    Plant,
    /// Trolley or cart.
    Trolley,
    /// Thin pole.
    Pole,
    /// Cabinet, sofa, shelf.
    Cabinet,
    /// Desk with side panels.
    Desk,
    /// Swivel chair.
    OfficeChair,
    /// Leg-sized posts, alone or in twos and threes: stanchions, bollards, sign and speaker
    /// stands, thick bench legs. At scan height they look like human legs.
    Post,
}

impl Kind {
    /// Every kind once (a test checks it), in no meaningful order. A new variant fails
    /// `FurnitureMix::weight`'s exhaustive match: add it here too.
    pub(crate) const ALL: [Kind; 13] = [
        Kind::Chair,
        Kind::Armchair,
        Kind::Table,
        Kind::PedestalTable,
        Kind::Stool,
        Kind::Bin,
        Kind::Plant,
        Kind::Trolley,
        Kind::Pole,
        Kind::Cabinet,
        Kind::Desk,
        Kind::OfficeChair,
        Kind::Post,
    ];

    /// Draws a kind with the mix's relative frequencies.
    pub fn sample(mix: &FurnitureMix, rng: &mut impl Rng) -> Kind {
        let w = mix.weights();
        let mut u = rng.random::<f64>() * w.iter().sum::<f64>();
        for (k, wk) in Kind::ALL.into_iter().zip(w) {
            if u < wk {
                return k;
            }
            u -= wk;
        }
        // Only reached through rounding at the top end: the last kind with weight.
        Kind::ALL.into_iter().zip(w).rev().find(|&(_, wk)| wk > 0.0).map_or(Kind::Chair, |(k, _)| k)
    }

    /// Whether a person may sit on it.
    pub fn is_seat(self) -> bool {
        matches!(self, Kind::Chair | Kind::Armchair | Kind::OfficeChair | Kind::Stool)
    }
}

/// A furniture item in its own frame (x forward = the way a sitter faces, y left).
#[derive(Clone, Debug)]
pub struct Template {
    /// What it is.
    pub kind: Kind,
    /// Cross-sections at scan height.
    pub parts: Vec<Geometry>,
    /// Half extent along x and along y.
    pub half: (f64, f64),
}

/// `p` of a body at `c` turned by `angle`, in the world: the body's pose applied to it.
#[inline]
pub fn to_world(c: P2, angle: f64, p: P2) -> P2 {
    let q = drow_core::pose::pose(c.0, c.1, angle) * nalgebra::Point2::new(p.0, p.1);
    (q.x, q.y)
}

/// `g` rotated by `angle` and moved to `c`.
pub fn transform(g: &Geometry, c: P2, angle: f64) -> Geometry {
    match *g {
        Geometry::Circle { centre, radius } => Geometry::Circle { centre: to_world(c, angle, centre), radius },
        Geometry::Ellipse { centre, a, b, angle: e } => Geometry::Ellipse { centre: to_world(c, angle, centre), a, b, angle: e + angle },
        Geometry::Segment { p, q } => Geometry::Segment { p: to_world(c, angle, p), q: to_world(c, angle, q) },
    }
}

/// The four sides of a `len` x `depth` box centred on the origin (len along x).
pub fn box_sides(len: f64, depth: f64) -> [Geometry; 4] {
    let (a, b) = (len / 2.0, depth / 2.0);
    let c = [(a, b), (-a, b), (-a, -b), (a, -b)];
    [0, 1, 2, 3].map(|k| Geometry::Segment { p: c[k], q: c[(k + 1) % 4] })
}

fn circle(x: f64, y: f64, radius: f64) -> Geometry {
    Geometry::Circle { centre: (x, y), radius }
}

/// Legs at the corners of an `len` x `width` rectangle.
fn four_legs(len: f64, width: f64, r: f64) -> Vec<Geometry> {
    [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)].iter().map(|(sx, sy)| circle(sx * len / 2.0, sy * width / 2.0, r)).collect()
}

impl Template {
    /// A randomly sized item of `kind`.
    pub fn sample(kind: Kind, rng: &mut impl Rng) -> Template {
        let mut u = |lo: f64, hi: f64| rng.random_range(lo..hi);
        let (parts, half) = match kind {
            Kind::Chair => {
                let (d, w, r) = (u(0.38, 0.5), u(0.38, 0.5), u(0.01, 0.02));
                (four_legs(d, w, r), (d / 2.0 + r, w / 2.0 + r))
            }
            Kind::Armchair => {
                let (d, w) = (u(0.65, 0.85), u(0.65, 0.9));
                (box_sides(d, w).to_vec(), (d / 2.0, w / 2.0))
            }
            Kind::Table => {
                let (d, w, r) = (u(0.6, 0.9), u(0.6, 1.6), u(0.015, 0.035));
                (four_legs(d - 0.08, w - 0.08, r), (d / 2.0, w / 2.0))
            }
            Kind::PedestalTable => {
                let r = u(0.03, 0.07);
                (vec![circle(0.0, 0.0, r)], (0.4, 0.4))
            }
            Kind::Stool => {
                let (n, rr, r, a0) = (if u(0.0, 1.0) < 0.5 { 3 } else { 4 }, u(0.12, 0.2), u(0.01, 0.018), u(0.0, 1.0));
                let legs = (0..n)
                    .map(|k| {
                        let a = a0 + k as f64 * std::f64::consts::TAU / n as f64;
                        circle(rr * a.cos(), rr * a.sin(), r)
                    })
                    .collect();
                (legs, (rr + r, rr + r))
            }
            Kind::Bin => {
                if u(0.0, 1.0) < 0.6 {
                    let r = u(0.1, 0.2);
                    (vec![circle(0.0, 0.0, r)], (r, r))
                } else {
                    let s = u(0.22, 0.4);
                    (box_sides(s, s).to_vec(), (s / 2.0, s / 2.0))
                }
            }
            Kind::Plant => {
                let pot = u(0.1, 0.25);
                let mut parts = vec![circle(0.0, 0.0, pot)];
                if u(0.0, 1.0) < 0.6 {
                    // Leaves overhanging the pot: a scatter of small returns.
                    let n = u(3.0, 9.0) as usize;
                    for _ in 0..n {
                        let (a, rr) = (u(0.0, std::f64::consts::TAU), pot + u(0.02, 0.18));
                        parts.push(circle(rr * a.cos(), rr * a.sin(), u(0.008, 0.035)));
                    }
                }
                (parts, (pot + 0.2, pot + 0.2))
            }
            Kind::Trolley => {
                let (d, w, r) = (u(0.45, 0.9), u(0.4, 0.6), u(0.009, 0.016));
                let mut parts = four_legs(d, w, r);
                if u(0.0, 1.0) < 0.4 {
                    parts.push(Geometry::Segment { p: (-d / 2.0, w / 2.0), q: (d / 2.0, w / 2.0) });
                }
                (parts, (d / 2.0 + r, w / 2.0 + r))
            }
            Kind::Pole => {
                let r = u(0.01, 0.03);
                (vec![circle(0.0, 0.0, r)], (0.25, 0.25))
            }
            Kind::Cabinet => {
                let (d, w) = (u(0.3, 0.7), u(0.4, 1.8));
                (box_sides(d, w).to_vec(), (d / 2.0, w / 2.0))
            }
            Kind::Desk => {
                let (d, w) = (u(0.6, 0.8), u(1.1, 1.8));
                let mut parts = vec![
                    Geometry::Segment { p: (-d / 2.0, w / 2.0), q: (d / 2.0, w / 2.0) },
                    Geometry::Segment { p: (-d / 2.0, -w / 2.0), q: (d / 2.0, -w / 2.0) },
                ];
                if u(0.0, 1.0) < 0.5 {
                    parts.push(Geometry::Segment { p: (-d / 2.0 + 0.05, w / 2.0), q: (-d / 2.0 + 0.05, -w / 2.0) });
                }
                (parts, (d / 2.0, w / 2.0))
            }
            Kind::OfficeChair => {
                let r = u(0.025, 0.045);
                (vec![circle(0.0, 0.0, r)], (0.33, 0.33))
            }
            Kind::Post => {
                // The radius of an adult leg and below: the case a detector gets wrong on real
                // rooms is a lone leg-sized object, or two of them a stride apart.
                let n = [1, 1, 1, 2, 2, 3][(u(0.0, 6.0) as usize).min(5)];
                let (r, square, spacing) = (u(0.03, 0.09), u(0.0, 1.0) < 0.4, u(0.15, 0.6));
                let mut parts = Vec::new();
                for k in 0..n {
                    let x = (k as f64 - (n - 1) as f64 / 2.0) * spacing;
                    if square {
                        parts.extend(box_sides(2.0 * r, 2.0 * r).iter().map(|g| transform(g, (x, 0.0), 0.0)));
                    } else {
                        parts.push(circle(x, 0.0, r));
                    }
                }
                let reach = (n - 1) as f64 / 2.0 * spacing + if square { r * std::f64::consts::SQRT_2 } else { r };
                (parts, (reach, reach))
            }
        };
        Template { kind, parts, half }
    }

    /// Circles covering the item's footprint, for path planning and collision avoidance.
    pub fn footprint(&self, c: P2, angle: f64) -> Vec<(P2, f64)> {
        let (hx, hy) = self.half;
        let (long, short, along_x) = if hx >= hy { (hx, hy, true) } else { (hy, hx, false) };
        let n = (long / short.max(0.1)).ceil().clamp(1.0, 4.0) as usize;
        let r = (short * short + (long / n as f64).powi(2)).sqrt();
        (0..n)
            .map(|k| {
                let off = -long + long / n as f64 * (2 * k + 1) as f64;
                let local = if along_x { (off, 0.0) } else { (0.0, off) };
                (to_world(c, angle, local), r)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use super::*;

    #[test]
    fn all_lists_every_kind_once() {
        for (i, a) in Kind::ALL.iter().enumerate() {
            assert!(!Kind::ALL[i + 1..].contains(a), "{a:?} twice in Kind::ALL");
        }
    }

    #[test]
    fn sampling_follows_the_weights() {
        let mix = FurnitureMix { chair: 0.0, post: 1.0, ..FurnitureMix::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 20_000;
        let mut posts = 0;
        for _ in 0..n {
            match Kind::sample(&mix, &mut rng) {
                Kind::Chair => panic!("a chair drawn with weight 0"),
                Kind::Post => posts += 1,
                _ => (),
            }
        }
        let total: f64 = mix.weights().iter().sum();
        let share = posts as f64 / n as f64;
        assert!((share - 1.0 / total).abs() < 0.01, "posts {share:.3}, expected {:.3}", 1.0 / total);
    }

    #[test]
    fn every_kind_samples_inside_its_footprint() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for kind in Kind::ALL {
            for _ in 0..20 {
                let t = Template::sample(kind, &mut rng);
                let fp = t.footprint((1.0, 2.0), 0.7);
                for g in &t.parts {
                    let points: Vec<(P2, f64)> = match transform(g, (1.0, 2.0), 0.7) {
                        Geometry::Segment { p, q } => vec![(p, 0.0), (q, 0.0), (((p.0 + q.0) / 2.0, (p.1 + q.1) / 2.0), 0.0)],
                        other => vec![other.bounding_circle()],
                    };
                    for (c, r) in points {
                        let inside = fp.iter().any(|(f, fr)| (c.0 - f.0).hypot(c.1 - f.1) + r <= fr + 1e-9);
                        assert!(inside, "{kind:?} part {g:?} outside {fp:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn posts_are_leg_sized_and_a_stride_apart() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut counts = [0usize; 4];
        for _ in 0..300 {
            let t = Template::sample(Kind::Post, &mut rng);
            let mut centres = Vec::new();
            let mut square_sides = Vec::new();
            for g in &t.parts {
                match *g {
                    Geometry::Circle { centre, radius } => {
                        assert!((0.03..0.09).contains(&radius), "post radius {radius}");
                        centres.push(centre.0);
                    }
                    Geometry::Segment { p, q } => square_sides.push((p.0 - q.0).hypot(p.1 - q.1)),
                    ref other => panic!("unexpected post part {other:?}"),
                }
            }
            for side in &square_sides {
                assert!((0.06..0.18).contains(side), "square post side {side}");
            }
            let n = if square_sides.is_empty() { centres.len() } else { square_sides.len() / 4 };
            counts[n] += 1;
            centres.sort_by(f64::total_cmp);
            for w in centres.windows(2) {
                assert!((0.15..0.6).contains(&(w[1] - w[0])), "post spacing {}", w[1] - w[0]);
            }
        }
        // Mostly single posts, but pairs and rows of three too.
        assert!(counts[1] > counts[2] && counts[2] > counts[3] && counts[3] > 0, "{counts:?}");
    }

    #[test]
    fn transform_rotates_about_the_item() {
        let g = transform(&Geometry::Segment { p: (1.0, 0.0), q: (0.0, 1.0) }, (10.0, 0.0), std::f64::consts::FRAC_PI_2);
        let Geometry::Segment { p, q } = g else { panic!() };
        assert!((p.0 - 10.0).abs() < 1e-12 && (p.1 - 1.0).abs() < 1e-12);
        assert!((q.0 - 9.0).abs() < 1e-12 && q.1.abs() < 1e-12);
    }
}
