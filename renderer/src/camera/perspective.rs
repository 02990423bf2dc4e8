//! `perspective`: the Jump pinhole with two-term radial distortion (spec section 3). The
//! undistorted radius is `rho = |(x, y)| / z`, defined only in front of the camera (z > 0).
//! Identical to OpenCV's `cv2.projectPoints` with `k1 = r0, k2 = r1, p1 = p2 = k3 = 0`.

use super::Projection;

/// The perspective (pinhole) projection.
#[derive(Debug)]
pub struct Perspective;

impl Projection for Perspective {
    fn name(&self) -> &'static str {
        "perspective"
    }

    fn doc(&self) -> &'static str {
        "pinhole: radius = f * g(rho), rho = |(x, y)| / z, only for z > 0"
    }

    fn radius_cap(&self) -> f64 {
        f64::INFINITY
    }

    fn radius_of(&self, r_xy: f64, z: f64) -> Option<f64> {
        (z > 0.0).then(|| r_xy / z)
    }

    fn direction_of(&self, s: f64) -> (f64, f64) {
        let n = (s * s + 1.0).sqrt();
        (s / n, 1.0 / n)
    }

    fn radius_gradient(&self, r_xy: f64, z: f64) -> (f64, f64) {
        (1.0 / z, -r_xy / (z * z))
    }
}
