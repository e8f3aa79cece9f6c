//! Poses in the plane — the robot's odometry, the simulator's bodies — as nalgebra isometries,
//! so that composing, inverting and interpolating them is written once, and a heading
//! difference is wrapped by construction.
//!
//! Conventions: the odometry frame of the recordings (`.odom2`, ROS `odom`): x forward, y left,
//! heading counter-clockwise from x, radians. A heading read from a [`Pose`] lies in (-pi, pi].

use nalgebra::{Isometry2, Quaternion, UnitComplex, UnitQuaternion, Vector2};
use std::f64::consts::{PI, TAU};

/// A rigid motion in the plane: translation `(x, y)` and a rotation (the heading).
pub type Pose = Isometry2<f64>;

/// The pose at `(x, y)` with `heading` (radians, counter-clockwise).
pub fn pose(x: f64, y: f64, heading: f64) -> Pose {
    Isometry2::new(Vector2::new(x, y), heading)
}

/// The heading of `p`, in (-pi, pi].
pub fn heading(p: &Pose) -> f64 {
    p.rotation.angle()
}

/// `angle` wrapped into (-pi, pi]. An angle already inside is returned unchanged (bit for bit),
/// so the golden-tested window geometry sees the same numbers as before for small turns.
pub fn wrap_angle(angle: f64) -> f64 {
    if angle > -PI && angle <= PI {
        return angle;
    }
    let wrapped = angle - TAU * (angle / TAU).round();
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

/// How far the heading turned going from `from` to `to` (radians, the shorter way round): a yaw
/// that jumps from +pi to -pi (atan2's seam) is a small turn, not a full one.
pub fn heading_change(from: f64, to: f64) -> f64 {
    wrap_angle(to - from)
}

/// The pose a share `w` (0 at `a`, 1 at `b`) of the way from `a` to `b`: the position
/// linearly, the heading along the shorter arc.
pub fn interpolate(a: &Pose, b: &Pose, w: f64) -> Pose {
    let t = a.translation.vector.lerp(&b.translation.vector, w);
    let turn = a.rotation.angle_to(&b.rotation);
    Isometry2::from_parts(t.into(), a.rotation * UnitComplex::new(w * turn))
}

/// The yaw (rotation about z) of a unit quaternion `(x, y, z, w)`, as ROS messages carry it.
pub fn yaw_of_quaternion(x: f64, y: f64, z: f64, w: f64) -> f64 {
    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).euler_angles().2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrapping_keeps_inner_angles_and_folds_the_rest() {
        for a in [0.0, 0.1, -3.0, PI, -PI + 1e-12] {
            assert_eq!(wrap_angle(a).to_bits(), a.to_bits(), "{a}");
        }
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI + 0.25) - (-PI + 0.25)).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + TAU)).abs() < 1e-12);
        assert!((wrap_angle(100.0) - (100.0 - 16.0 * TAU)).abs() < 1e-9);
    }

    #[test]
    fn a_turn_through_the_seam_is_small() {
        // atan2 jumps from +pi to -pi: 0.04 rad of turn, not 2 pi - 0.04.
        let (from, to) = (PI - 0.02, -PI + 0.02);
        assert!((heading_change(from, to) - 0.04).abs() < 1e-12);
        assert!((heading_change(to, from) + 0.04).abs() < 1e-12);
    }

    #[test]
    fn interpolation_takes_the_shorter_arc() {
        let a = pose(0.0, 0.0, PI - 0.1);
        let b = pose(2.0, -4.0, -PI + 0.1);
        let m = interpolate(&a, &b, 0.5);
        assert!((m.translation.x - 1.0).abs() < 1e-12 && (m.translation.y + 2.0).abs() < 1e-12);
        assert!((heading(&m).abs() - PI).abs() < 1e-12, "{}", heading(&m));
        let q = interpolate(&a, &b, 0.25);
        assert!((heading_change(heading(&a), heading(&q)) - 0.05).abs() < 1e-12);
    }

    #[test]
    fn quaternion_yaw() {
        let h: f64 = 2.5;
        assert!((yaw_of_quaternion(0.0, 0.0, (h / 2.0).sin(), (h / 2.0).cos()) - h).abs() < 1e-12);
    }
}
