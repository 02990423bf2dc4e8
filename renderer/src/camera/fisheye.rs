//! `fisheye`: the Jump equidistant fisheye (spec section 3). The undistorted radius is the angle
//! `alpha` between the ray and the optical axis, which may exceed pi/2 (up to pi). Identical to
//! OpenCV's `cv2.fisheye` with `D = [r0, r1, 0, 0]`.

use super::Projection;

/// The equidistant fisheye projection.
#[derive(Debug)]
pub struct Fisheye;

impl Projection for Fisheye {
    fn name(&self) -> &'static str {
        "fisheye"
    }

    fn doc(&self) -> &'static str {
        "equidistant fisheye: radius = f * g(alpha), alpha the angle to the optical axis (< pi)"
    }

    fn radius_cap(&self) -> f64 {
        std::f64::consts::PI
    }

    fn radius_of(&self, r_xy: f64, z: f64) -> Option<f64> {
        Some(r_xy.atan2(z))
    }

    fn direction_of(&self, s: f64) -> (f64, f64) {
        (s.sin(), s.cos())
    }

    fn radius_gradient(&self, r_xy: f64, z: f64) -> (f64, f64) {
        // d atan2(r, z) = (z dr - r dz) / (r^2 + z^2).
        let q = r_xy * r_xy + z * z;
        (z / q, -r_xy / q)
    }
}
