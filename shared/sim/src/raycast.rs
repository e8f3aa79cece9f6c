//! Exact 2D ray casting against circles, ellipses and segments (the scan plane at the
//! sensor's mount height), with per-shape angular culling so a scan costs O(shapes + hits).

use drow_core::pose::wrap_angle;
use std::f64::consts::{PI, TAU};

/// A 2D point or vector in the world frame (x east, y north, angles counter-clockwise).
pub type P2 = (f64, f64);

/// How a surface answers a laser beam.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Surface {
    /// Diffuse: returns at any range.
    Solid,
    /// Dark or absorbing (black leather, dark paint): returns only closer than `max_range`.
    Dark {
        /// Range beyond which the return is too weak to be measured.
        max_range: f64,
    },
    /// Glass: transparent except near normal incidence, where it mirrors the beam back.
    Glass,
}

/// Geometry of one cross-section in the scan plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Geometry {
    /// Circle of `radius` around `centre`.
    Circle {
        /// Centre.
        centre: P2,
        /// Radius.
        radius: f64,
    },
    /// Ellipse with semi-axes `a` (along `angle`) and `b`.
    Ellipse {
        /// Centre.
        centre: P2,
        /// Semi-axis along `angle`.
        a: f64,
        /// Semi-axis across `angle`.
        b: f64,
        /// Orientation of the `a` axis.
        angle: f64,
    },
    /// Line segment from `p` to `q`.
    Segment {
        /// First end.
        p: P2,
        /// Second end.
        q: P2,
    },
}

/// A shape the scanner can see: its geometry, surface and the object it belongs to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shape {
    /// Cross-section.
    pub geometry: Geometry,
    /// Optical behaviour.
    pub surface: Surface,
    /// Object id (0: static world) so labels can count their own returns.
    pub owner: u32,
}

impl Shape {
    /// A solid shape.
    pub fn solid(geometry: Geometry, owner: u32) -> Self {
        Shape { geometry, surface: Surface::Solid, owner }
    }
}

/// First intersection of a ray: distance along it and the cosine of the incidence angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance from the ray origin.
    pub t: f64,
    /// |cos| of the angle between the ray and the surface normal (1: head-on).
    pub cos_incidence: f64,
}

/// Smallest positive root of `a t^2 + 2 b t + c = 0` for a ray starting outside (`c > 0`).
#[inline]
fn entry_root(a: f64, b: f64, c: f64) -> Option<f64> {
    if c <= 0.0 {
        return None; // origin inside the shape: it cannot be seen from there
    }
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    (t > 0.0).then_some(t)
}

/// Exact first hit of the ray `o + t d` (`d` unit length) with `g`, if any.
#[inline]
pub fn intersect(g: &Geometry, o: P2, d: P2) -> Option<Hit> {
    match *g {
        Geometry::Circle { centre, radius } => {
            let (fx, fy) = (o.0 - centre.0, o.1 - centre.1);
            let b = fx * d.0 + fy * d.1;
            let t = entry_root(1.0, b, fx * fx + fy * fy - radius * radius)?;
            let (nx, ny) = ((fx + t * d.0) / radius, (fy + t * d.1) / radius);
            Some(Hit { t, cos_incidence: (nx * d.0 + ny * d.1).abs() })
        }
        Geometry::Ellipse { centre, a, b, angle } => {
            // In the ellipse's frame scaled to a unit circle the ray parameter is unchanged.
            let (s, c) = angle.sin_cos();
            let (fx, fy) = (o.0 - centre.0, o.1 - centre.1);
            let (ox, oy) = ((c * fx + s * fy) / a, (-s * fx + c * fy) / b);
            let (dx, dy) = ((c * d.0 + s * d.1) / a, (-s * d.0 + c * d.1) / b);
            let t = entry_root(dx * dx + dy * dy, ox * dx + oy * dy, ox * ox + oy * oy - 1.0)?;
            // Normal of x^2/a^2 + y^2/b^2 = 1 at the hit, back in the world frame.
            let (hx, hy) = ((ox + t * dx) / a, (oy + t * dy) / b);
            let (nx, ny) = (c * hx - s * hy, s * hx + c * hy);
            let n = (nx * nx + ny * ny).sqrt();
            Some(Hit { t, cos_incidence: ((nx * d.0 + ny * d.1) / n).abs() })
        }
        Geometry::Segment { p, q } => {
            let (ex, ey) = (q.0 - p.0, q.1 - p.1);
            let denom = d.0 * ey - d.1 * ex;
            if denom.abs() < 1e-12 {
                return None; // parallel: a grazing beam sees nothing
            }
            let (wx, wy) = (p.0 - o.0, p.1 - o.1);
            let t = (wx * ey - wy * ex) / denom;
            let u = (wx * d.1 - wy * d.0) / denom;
            if t <= 0.0 || !(0.0..=1.0).contains(&u) {
                return None;
            }
            let len = (ex * ex + ey * ey).sqrt();
            Some(Hit { t, cos_incidence: (denom / len).abs() })
        }
    }
}

impl Geometry {
    /// Centre and radius of a circle enclosing the shape.
    pub fn bounding_circle(&self) -> (P2, f64) {
        match *self {
            Geometry::Circle { centre, radius } => (centre, radius),
            Geometry::Ellipse { centre, a, b, .. } => (centre, a.max(b)),
            Geometry::Segment { p, q } => {
                let c = ((p.0 + q.0) / 2.0, (p.1 + q.1) / 2.0);
                (c, 0.5 * ((q.0 - p.0).hypot(q.1 - p.1)))
            }
        }
    }

    /// Distance from `o` to the nearest point of the shape.
    pub fn distance_from(&self, o: P2) -> f64 {
        match *self {
            Geometry::Segment { p, q } => segment_distance(o, p, q),
            Geometry::Circle { centre, radius } => ((o.0 - centre.0).hypot(o.1 - centre.1) - radius).max(0.0),
            Geometry::Ellipse { centre, a, b, .. } => ((o.0 - centre.0).hypot(o.1 - centre.1) - a.max(b)).max(0.0),
        }
    }

    /// The bearing interval `(start, width)` under which the shape is seen from `o`
    /// (start in [-pi, pi), width < pi), or `None` when it is farther than `max_range`
    /// or encloses `o`.
    fn bearing_interval(&self, o: P2, max_range: f64) -> Option<(f64, f64)> {
        match *self {
            Geometry::Segment { p, q } => {
                let (ax, ay) = (p.0 - o.0, p.1 - o.1);
                let (bx, by) = (q.0 - o.0, q.1 - o.1);
                if segment_distance(o, p, q) > max_range {
                    return None;
                }
                let (a, b) = (ay.atan2(ax), by.atan2(bx));
                let mut w = b - a;
                if w > PI {
                    w -= TAU;
                } else if w < -PI {
                    w += TAU;
                }
                let start = if w >= 0.0 { a } else { b };
                Some((wrap_angle(start), w.abs()))
            }
            _ => {
                let (c, r) = self.bounding_circle();
                let (dx, dy) = (c.0 - o.0, c.1 - o.1);
                let dist = dx.hypot(dy);
                if dist <= r || dist - r > max_range {
                    return None;
                }
                let half = (r / dist).asin();
                Some((wrap_angle(dy.atan2(dx) - half), 2.0 * half))
            }
        }
    }
}

/// Distance from `o` to the segment `p q`.
pub fn segment_distance(o: P2, p: P2, q: P2) -> f64 {
    let (ex, ey) = (q.0 - p.0, q.1 - p.1);
    let len2 = ex * ex + ey * ey;
    let u = if len2 > 0.0 { (((o.0 - p.0) * ex + (o.1 - p.1) * ey) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (o.0 - p.0 - u * ex).hypot(o.1 - p.1 - u * ey)
}

/// What one beam saw: the nearest return, or nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamHit {
    /// Range in metres (`f64::INFINITY` for no return).
    pub range: f64,
    /// |cos| of the incidence angle.
    pub cos_incidence: f64,
    /// Owner of the shape that returned (meaningless without a return).
    pub owner: u32,
}

impl BeamHit {
    /// No return.
    pub const NONE: BeamHit = BeamHit { range: f64::INFINITY, cos_incidence: 0.0, owner: 0 };
    /// True when the beam returned.
    pub fn is_return(&self) -> bool {
        self.range.is_finite()
    }
}

/// Beam geometry of a scanner: angles relative to its heading (DROW: beam 0 rightmost).
#[derive(Clone, Debug)]
pub struct BeamFan {
    first: f64,
    increment: f64,
    directions: Vec<P2>,
}

impl BeamFan {
    /// A fan of `n` beams from `first` (radians, relative to heading) in steps of `increment`.
    pub fn new(n: usize, first: f64, increment: f64) -> Self {
        let directions = (0..n).map(|i| (first + i as f64 * increment).sin_cos()).map(|(s, c)| (c, s)).collect();
        BeamFan { first, increment, directions }
    }

    /// Number of beams.
    pub fn len(&self) -> usize {
        self.directions.len()
    }

    /// True for a fan without beams.
    pub fn is_empty(&self) -> bool {
        self.directions.is_empty()
    }

    /// Casts every beam from `origin` with heading `heading` against `shapes`, keeping the
    /// nearest hit per beam in `hits` (which must hold `len()` entries, e.g. from an earlier
    /// cast or [`BeamHit::NONE`]): casting several shape sets in turn composes.
    pub fn cast(&self, origin: P2, heading: f64, max_range: f64, shapes: &[Shape], hits: &mut [BeamHit]) {
        assert_eq!(hits.len(), self.len(), "one hit slot per beam");
        let (sh, ch) = heading.sin_cos();
        let n = self.len() as isize;
        // Nearest shapes first, so that farther ones are skipped on beams already hit closer.
        let mut order: Vec<(f64, usize, f64, f64)> = shapes
            .iter()
            .enumerate()
            .filter_map(|(k, s)| s.geometry.bearing_interval(origin, max_range).map(|(a, w)| (s.geometry.distance_from(origin), k, a, w)))
            .collect();
        order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(nearest, k, start, width) in &order {
            let shape = &shapes[k];
            // Beams whose world bearing heading + first + i*inc lies in [start, start + width],
            // trying the interval and its copy one turn lower (the fan may cross +-pi).
            let rel = wrap_angle(start - heading);
            for shift in [rel, rel - TAU] {
                let lo = ((shift - self.first) / self.increment).ceil() as isize - 1;
                let hi = ((shift + width - self.first) / self.increment).floor() as isize + 1;
                let (lo, hi) = (lo.max(0), hi.min(n - 1));
                for i in lo..=hi {
                    let i = i as usize;
                    if hits[i].range <= nearest {
                        continue;
                    }
                    let (dc, ds) = self.directions[i];
                    let d = (ch * dc - sh * ds, sh * dc + ch * ds);
                    let Some(hit) = intersect(&shape.geometry, origin, d) else { continue };
                    if hit.t >= hits[i].range {
                        continue;
                    }
                    let returned = match shape.surface {
                        Surface::Solid => true,
                        Surface::Dark { .. } => true, // decides below, but still blocks the beam
                        Surface::Glass => hit.cos_incidence > GLASS_SPECULAR_COS,
                    };
                    if !returned {
                        continue;
                    }
                    hits[i] = match shape.surface {
                        Surface::Dark { max_range } if hit.t > max_range => {
                            // The beam ends here without a return: mark it as blocked.
                            BeamHit { range: hit.t, cos_incidence: BLOCKED, owner: shape.owner }
                        }
                        _ => BeamHit { range: hit.t, cos_incidence: hit.cos_incidence, owner: shape.owner },
                    };
                }
            }
        }
    }
}

/// Glass returns only within about 6 degrees of normal incidence.
const GLASS_SPECULAR_COS: f64 = 0.9945;

/// Marker in [`BeamHit::cos_incidence`] of a beam absorbed by a dark surface.
pub const BLOCKED: f64 = -1.0;

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-12;

    #[test]
    fn circle_exact_hit() {
        let g = Geometry::Circle { centre: (5.0, 0.0), radius: 1.0 };
        let h = intersect(&g, (0.0, 0.0), (1.0, 0.0)).unwrap();
        assert!((h.t - 4.0).abs() < EPS && (h.cos_incidence - 1.0).abs() < EPS);
        // Tangent-ish ray through y = 0.6: t = 5 - sqrt(1 - 0.36) = 4.2.
        let (o, d) = ((0.0, 0.6), (1.0, 0.0));
        let h = intersect(&g, o, d).unwrap();
        assert!((h.t - 4.2).abs() < EPS && (h.cos_incidence - 0.8).abs() < EPS);
        assert!(intersect(&g, (0.0, 1.01), (1.0, 0.0)).is_none());
        assert!(intersect(&g, (0.0, 0.0), (-1.0, 0.0)).is_none(), "behind the origin");
        assert!(intersect(&g, (5.0, 0.2), (1.0, 0.0)).is_none(), "from inside");
    }

    #[test]
    fn ellipse_exact_hit() {
        // a = 2 along 90 degrees (north), b = 0.5: seen from the east along -x, hit at x = 0.5.
        let g = Geometry::Ellipse { centre: (0.0, 0.0), a: 2.0, b: 0.5, angle: std::f64::consts::FRAC_PI_2 };
        let h = intersect(&g, (3.0, 0.0), (-1.0, 0.0)).unwrap();
        assert!((h.t - 2.5).abs() < EPS && (h.cos_incidence - 1.0).abs() < EPS);
        let h = intersect(&g, (0.0, -5.0), (0.0, 1.0)).unwrap();
        assert!((h.t - 3.0).abs() < EPS);
        // Off-axis: x = 0.25 hits at y = -2 sqrt(1 - 0.25) from below.
        let h = intersect(&g, (0.25, -5.0), (0.0, 1.0)).unwrap();
        assert!((h.t - (5.0 - 2.0 * 0.75f64.sqrt())).abs() < 1e-12);
        assert!(intersect(&g, (0.51, -5.0), (0.0, 1.0)).is_none());
    }

    #[test]
    fn segment_exact_hit() {
        let g = Geometry::Segment { p: (2.0, -2.0), q: (2.0, 2.0) };
        let d = (0.8, 0.6);
        let h = intersect(&g, (0.0, 0.0), d).unwrap();
        assert!((h.t - 2.5).abs() < EPS && (h.cos_incidence - 0.8).abs() < EPS);
        assert!(intersect(&g, (0.0, 0.0), (0.6, 0.8)).is_none(), "passes above the end");
        assert!(intersect(&g, (0.0, 0.0), (0.0, 1.0)).is_none(), "parallel");
        assert!(intersect(&g, (3.0, 0.0), (1.0, 0.0)).is_none(), "behind");
    }

    /// Brute force: every beam against every shape, nearest solid hit.
    fn brute(fan: &BeamFan, o: P2, heading: f64, shapes: &[Shape]) -> Vec<f64> {
        (0..fan.len())
            .map(|i| {
                let a = heading + fan.first + i as f64 * fan.increment;
                let d = (a.cos(), a.sin());
                shapes.iter().filter_map(|s| intersect(&s.geometry, o, d)).map(|h| h.t).fold(f64::INFINITY, f64::min)
            })
            .collect()
    }

    #[test]
    fn culled_fan_cast_equals_brute_force_also_across_pi() {
        let shapes: Vec<Shape> = vec![
            Shape::solid(Geometry::Circle { centre: (-3.0, 0.1), radius: 0.3 }, 1), // straddles +-pi
            Shape::solid(Geometry::Segment { p: (-4.0, -2.0), q: (-4.0, 2.0) }, 2),
            Shape::solid(Geometry::Ellipse { centre: (1.0, 2.0), a: 0.4, b: 0.1, angle: 0.3 }, 3),
            Shape::solid(Geometry::Segment { p: (5.0, 5.0), q: (5.0, -5.0) }, 4),
            Shape::solid(Geometry::Circle { centre: (0.0, -2.0), radius: 0.05 }, 5),
        ];
        for (fov, heading) in [(359.5f64, 0.0), (359.5, 1.0), (224.5, 2.9), (270.0, -0.7)] {
            let n = 719;
            let first = -fov.to_radians() / 2.0;
            let fan = BeamFan::new(n, first, fov.to_radians() / (n - 1) as f64);
            let mut hits = vec![BeamHit::NONE; n];
            fan.cast((0.0, 0.0), heading, 30.0, &shapes, &mut hits);
            let want = brute(&fan, (0.0, 0.0), heading, &shapes);
            for (i, (h, w)) in hits.iter().zip(&want).enumerate() {
                assert!(h.range == *w || (h.range - w).abs() < 1e-9, "fov {fov} heading {heading} beam {i}: {} vs {w}", h.range);
            }
            assert!(hits.iter().any(|h| h.owner == 1) || fov < 300.0);
        }
    }

    #[test]
    fn glass_is_transparent_except_head_on_and_dark_absorbs_far() {
        let fan = BeamFan::new(3, -0.3, 0.3);
        let glass = Shape { geometry: Geometry::Segment { p: (1.0, -5.0), q: (1.0, 5.0) }, surface: Surface::Glass, owner: 1 };
        let wall = Shape::solid(Geometry::Segment { p: (3.0, -5.0), q: (3.0, 5.0) }, 2);
        let mut hits = vec![BeamHit::NONE; 3];
        fan.cast((0.0, 0.0), 0.0, 30.0, &[glass, wall], &mut hits);
        assert_eq!(hits.iter().map(|h| h.owner).collect::<Vec<_>>(), vec![2, 1, 2]);
        let dark = Shape { geometry: Geometry::Segment { p: (2.0, -5.0), q: (2.0, 5.0) }, surface: Surface::Dark { max_range: 1.5 }, owner: 3 };
        let mut hits = vec![BeamHit::NONE; 3];
        fan.cast((0.0, 0.0), 0.0, 30.0, &[wall, dark], &mut hits);
        assert!(hits.iter().all(|h| h.owner == 3 && h.cos_incidence == BLOCKED));
    }
}
