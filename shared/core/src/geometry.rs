//! Coordinate conventions of the DROW dataset.
//!
//! Polar `(r, phi)` with phi > 0 to the left; cartesian `x = -r sin(phi)`, `y = r cos(phi)`
//! (x to the right, y forward). The ROS sensor frame (x forward, y left) is `(y, -x)`.
//! The *window frame* of beam i is the frame rotated so that the beam points along +y and
//! shifted to its return: offsets in it are what the network's votes predict.

/// Polar -> DROW cartesian.
#[inline]
pub fn rphi_to_xy(r: f64, phi: f64) -> (f64, f64) {
    (-r * phi.sin(), r * phi.cos())
}

/// DROW cartesian -> polar.
#[inline]
pub fn xy_to_rphi(x: f64, y: f64) -> (f64, f64) {
    ((x * x + y * y).sqrt(), (-x).atan2(y))
}

/// DROW cartesian -> ROS sensor frame (x forward, y left).
#[inline]
pub fn drow_to_ros(x: f64, y: f64) -> (f64, f64) {
    (y, -x)
}

/// ROS sensor frame (x forward, y left) -> DROW cartesian (x right, y forward).
#[inline]
pub fn ros_to_drow(x: f64, y: f64) -> (f64, f64) {
    (-y, x)
}

/// Offset of a target at `(r_obj, phi_obj)` in the window frame of a beam at `(r_i, phi_i)`.
#[inline]
pub fn global_to_win(r_i: f64, phi_i: f64, r_obj: f64, phi_obj: f64) -> (f64, f64) {
    let dphi = phi_obj - phi_i;
    (dphi.sin() * r_obj, dphi.cos() * r_obj - r_i)
}

/// Inverse of [`global_to_win`]: the polar position a window offset points at.
#[inline]
pub fn win_to_global(r_i: f64, phi_i: f64, dx: f64, dy: f64) -> (f64, f64) {
    let y = dy + r_i;
    let r = (dx * dx + y * y).sqrt();
    (r, phi_i + dx.atan2(y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_frame_round_trip() {
        let (r_i, phi_i) = (3.0, 0.4);
        let (dx, dy) = global_to_win(r_i, phi_i, 3.2, 0.45);
        let (r, phi) = win_to_global(r_i, phi_i, dx, dy);
        assert!((r - 3.2).abs() < 1e-12 && (phi - 0.45).abs() < 1e-12);
    }

    #[test]
    fn conventions() {
        // A point straight ahead is at +y; one to the left (phi > 0) has x < 0.
        let (x, y) = rphi_to_xy(2.0, 0.0);
        assert!(x.abs() < 1e-12 && (y - 2.0).abs() < 1e-12);
        let (x, _) = rphi_to_xy(2.0, 0.5);
        assert!(x < 0.0);
        let (r, phi) = xy_to_rphi(-1.0, 1.0);
        assert!((r - 2f64.sqrt()).abs() < 1e-12 && (phi - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert_eq!(drow_to_ros(-1.0, 2.0), (2.0, 1.0));
    }
}
