//! The distorted omnidirectional-stereo (ODS) panorama of spec section 4, and the plain mono
//! equirect panorama.
//!
//! Each eye is an equirectangular image of `W x H`, `H = W / 2`; the file layout is over-under,
//! `W x 2H`, **left eye on top**. Continuous eye-image coordinates `(x, y)` (pixel (i, j) has
//! its centre at (i + 0.5, j + 0.5)) map to
//!
//! ```text
//! theta = 2 pi x / W        theta = 0 at the left edge, looking down +z
//! phi   = pi (1 - y / H)    phi = 0 at the bottom row, looking down (+y)
//! d     = (sin theta sin phi, cos phi, cos theta sin phi)
//! o_L   = k (delta sin theta - r cos theta, 0, delta cos theta + r sin theta)
//! o_R   = k (delta sin theta + r cos theta, 0, delta cos theta - r sin theta)
//! ```
//!
//! with `r = IPD / 2`, `delta` the distortion delta and `k(phi)` the pole factor (4.1). All in
//! the rig frame (metres, +y down), f64.

use glam::{DVec2, DVec3};

use crate::camera::Ray64;
use crate::metadata::Coverage;

/// One eye of a stereo panorama.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Eye {
    /// The left eye: the top half of an over-under image.
    Left,
    /// The right eye: the bottom half.
    Right,
}

impl Eye {
    /// +1 for the left eye, -1 for the right (the sign of `asin(k r / rho)` in theta).
    fn sign(self) -> f64 {
        match self {
            Eye::Left => 1.0,
            Eye::Right => -1.0,
        }
    }
}

/// The shape of the pole ramps of k(phi). **\[choice\]** (spec 4.1 leaves it open): smoothstep.
/// This is the one place the shape is named; another shape is another variant here.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RampShape {
    /// `s(t) = 3 t^2 - 2 t^3`.
    Smoothstep,
    /// `s(t) = t`.
    Linear,
}

/// The ramp shape rigtrace uses.
pub const RAMP_SHAPE: RampShape = RampShape::Smoothstep;

impl RampShape {
    /// The ramp at fraction `t` in [0, 1] of the way through it: 0 at t = 0, 1 at t = 1,
    /// monotonic.
    pub fn eval(self, t: f64) -> f64 {
        let t = t.clamp(0.0, 1.0);
        match self {
            RampShape::Smoothstep => t * t * (3.0 - 2.0 * t),
            RampShape::Linear => t,
        }
    }
}

/// The band edges of spec 4.1, degrees of elevation from the bottom (phi_d).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoleBands {
    /// Below: k = 0 (missing or mono). `missing_bottom + mono_bottom`.
    pub a: f64,
    /// Ramp up between a and b. `a + partial_stereo_bottom`.
    pub b: f64,
    /// Full stereo between b and c. `180 - (missing_top + mono_top + partial_stereo_top)`.
    pub c: f64,
    /// Ramp down between c and d; above, k = 0. `180 - (missing_top + mono_top)`.
    pub d: f64,
    /// Colour is missing below this elevation (`missing_bottom`).
    pub missing_bottom: f64,
    /// Colour is missing above this elevation (`180 - missing_top`).
    pub missing_top_from: f64,
    /// Depth is missing below this elevation.
    pub missing_bottom_depth: f64,
    /// Depth is missing above this elevation.
    pub missing_top_depth_from: f64,
}

impl PoleBands {
    /// The bands of a (validated) coverage.
    pub fn new(c: &Coverage) -> Self {
        let a = c.missing_bottom + c.mono_bottom;
        PoleBands {
            a,
            b: a + c.partial_stereo_bottom,
            c: 180.0 - (c.missing_top + c.mono_top + c.partial_stereo_top),
            d: 180.0 - (c.missing_top + c.mono_top),
            missing_bottom: c.missing_bottom,
            missing_top_from: 180.0 - c.missing_top,
            missing_bottom_depth: c.missing_bottom_depth,
            missing_top_depth_from: 180.0 - c.missing_top_depth,
        }
    }

    /// The pole factor k at elevation `phi` (radians from the bottom): 0, ramp up, 1, ramp
    /// down, 0. Zero-width ramps are steps.
    pub fn k(&self, phi: f64) -> f64 {
        let p = phi.to_degrees();
        if p < self.a {
            0.0
        } else if p < self.b {
            RAMP_SHAPE.eval((p - self.a) / (self.b - self.a))
        } else if p < self.c {
            1.0
        } else if p < self.d {
            1.0 - RAMP_SHAPE.eval((p - self.c) / (self.d - self.c))
        } else {
            0.0
        }
    }

    /// Whether colour is covered at elevation `phi` (outside the missing bands).
    pub fn covered(&self, phi: f64) -> bool {
        let p = phi.to_degrees();
        p >= self.missing_bottom && p <= self.missing_top_from
    }

    /// Whether depth is covered at elevation `phi`.
    pub fn depth_covered(&self, phi: f64) -> bool {
        let p = phi.to_degrees();
        p >= self.missing_bottom_depth && p <= self.missing_top_depth_from
    }
}

/// Which panorama.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PanoramaKind {
    /// Distorted ODS, both eyes, over-under.
    Ods,
    /// One equirect from the rig centre (every ray starts at the origin).
    Mono,
}

/// (theta, phi) of continuous eye-image coordinates of an eye `width` wide (spec 4).
#[inline]
fn angles_of(width: u32, x: f64, y: f64) -> (f64, f64) {
    let w = width as f64;
    let h = (width / 2) as f64;
    (
        std::f64::consts::TAU * x / w,
        std::f64::consts::PI * (1.0 - y / h),
    )
}

/// A panorama projection with its parameters.
#[derive(Clone, Debug)]
pub struct Panorama {
    kind: PanoramaKind,
    width: u32,
    r: f64,
    delta: f64,
    bands: PoleBands,
    /// (sin, cos) of theta at every column's pixel centre, for [`Panorama::centre_rays`].
    columns: std::sync::Arc<Vec<(f64, f64)>>,
}

/// The largest eye width: an ODS panorama of it has [`crate::io::MAX_IMAGE_PIXELS`] pixels.
pub const MAX_WIDTH: u32 = 16384;

impl Panorama {
    /// A panorama with eye images of `width x width / 2` (width even, 2 to [`MAX_WIDTH`]),
    /// interpupillary distance `ipd` and distortion delta `delta` (metres, both >= 0), and the
    /// pole bands of `coverage` (checked with [`Coverage::validate`]: the bisection of
    /// [`Panorama::project_angles`] needs k to rise, hold and fall in that order).
    pub fn new(
        kind: PanoramaKind,
        width: u32,
        ipd: f64,
        delta: f64,
        coverage: &Coverage,
    ) -> Result<Self, String> {
        if !(2..=MAX_WIDTH).contains(&width) || width % 2 != 0 {
            return Err(format!(
                "--width: expected an even number from 2 to {MAX_WIDTH}, found {width}"
            ));
        }
        if !(ipd.is_finite() && ipd >= 0.0) {
            return Err(format!(
                "--ipd: expected a non-negative distance in metres, found {ipd}"
            ));
        }
        if !(delta.is_finite() && delta >= 0.0) {
            return Err(format!(
                "--delta: expected a non-negative distance in metres, found {delta}"
            ));
        }
        coverage
            .validate()
            .map_err(|(field, expected)| format!("coverage field `{field}`: {expected}"))?;
        Ok(Panorama {
            kind,
            width,
            r: ipd / 2.0,
            delta,
            bands: PoleBands::new(coverage),
            columns: std::sync::Arc::new(
                (0..width)
                    .map(|i| {
                        let (theta, _) = angles_of(width, i as f64 + 0.5, 0.0);
                        theta.sin_cos()
                    })
                    .collect(),
            ),
        })
    }

    /// Mono or ODS.
    pub fn kind(&self) -> PanoramaKind {
        self.kind
    }
    /// Eye image width W.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Eye image height H = W / 2.
    pub fn eye_height(&self) -> u32 {
        self.width / 2
    }
    /// The whole file's size: W x 2H over-under for ODS, W x H for mono.
    pub fn image_size(&self) -> (u32, u32) {
        match self.kind {
            PanoramaKind::Ods => (self.width, self.width),
            PanoramaKind::Mono => (self.width, self.width / 2),
        }
    }
    /// Half the interpupillary distance, metres.
    pub fn r(&self) -> f64 {
        self.r
    }
    /// The distortion delta, metres.
    pub fn delta(&self) -> f64 {
        self.delta
    }
    /// The pole bands.
    pub fn bands(&self) -> &PoleBands {
        &self.bands
    }

    /// The pole factor at elevation `phi`: `k(phi)` for ODS, 0 for mono.
    pub fn k(&self, phi: f64) -> f64 {
        match self.kind {
            PanoramaKind::Ods => self.bands.k(phi),
            PanoramaKind::Mono => 0.0,
        }
    }

    /// (theta, phi) of continuous eye-image coordinates.
    pub fn angles(&self, x: f64, y: f64) -> (f64, f64) {
        angles_of(self.width, x, y)
    }

    /// The ray of `eye` at continuous eye-image coordinates (x, y), rig frame.
    pub fn eye_ray(&self, eye: Eye, x: f64, y: f64) -> Ray64 {
        let (theta, phi) = self.angles(x, y);
        self.eye_ray_at(eye, theta, phi, self.k(phi))
    }

    /// The ray of `eye` at angles (theta, phi) with pole factor `k`, rig frame.
    fn eye_ray_at(&self, eye: Eye, theta: f64, phi: f64, k: f64) -> Ray64 {
        self.eye_ray_sc(eye, theta.sin_cos(), phi.sin_cos(), k)
    }

    /// [`Panorama::eye_ray_at`] from (sin, cos) of theta and of phi.
    #[inline]
    fn eye_ray_sc(&self, eye: Eye, (st, ct): (f64, f64), (sp, cp): (f64, f64), k: f64) -> Ray64 {
        let s = eye.sign();
        let (r, dl) = (self.r, self.delta);
        Ray64 {
            origin: DVec3::new(k * (dl * st - s * r * ct), 0.0, k * (dl * ct + s * r * st)),
            direction: DVec3::new(st * sp, cp, ct * sp),
        }
    }

    /// The eye and eye-image coordinates of whole-image coordinates (x, y) (over-under for
    /// ODS: the left eye on top).
    pub fn split(&self, y: f64) -> (Eye, f64) {
        let h = self.eye_height() as f64;
        match self.kind {
            PanoramaKind::Ods if y >= h => (Eye::Right, y - h),
            _ => (Eye::Left, y),
        }
    }

    /// The rays through the centres of pixels `i0..i1` of whole-image row `j`, rig frame:
    /// the same rays, bit for bit, as [`Panorama::ray`] at (i + 0.5, j + 0.5), with the
    /// trigonometry of the row and the columns computed once.
    pub fn centre_rays(&self, j: u32, i0: u32, i1: u32, out: &mut Vec<Ray64>) {
        let (eye, ey) = self.split(j as f64 + 0.5);
        let (_, phi) = self.angles(0.0, ey);
        let (k, sc_phi) = (self.k(phi), phi.sin_cos());
        out.extend(
            self.columns[i0 as usize..i1 as usize]
                .iter()
                .map(|&sc_theta| self.eye_ray_sc(eye, sc_theta, sc_phi, k)),
        );
    }

    /// The ray at whole-image coordinates (x, y), rig frame.
    pub fn ray(&self, x: f64, y: f64) -> Ray64 {
        let (eye, ey) = self.split(y);
        self.eye_ray(eye, x, ey)
    }

    /// Projects a rig-frame point into `eye`: (theta in [0, 2 pi), phi, k), solving k and phi
    /// together (spec 4.2). `None` where the point cannot be seen: inside the viewing circle
    /// (rho <= k r) or behind the ray origins (h <= 0).
    pub fn project_angles(&self, eye: Eye, p: DVec3) -> Option<(f64, f64, f64)> {
        if !p.is_finite() {
            return None;
        }
        // The projection is homogeneous in length: work at the point's scale so that huge
        // coordinates (1e200) neither overflow nor lose the radii.
        let scale = p.abs().max_element().max(1.0);
        let p = p / scale;
        let rho = p.x.hypot(p.z); // hypot: no underflow for 1e-300
        let (r, dl) = (self.r / scale, self.delta / scale);
        // h(k): horizontal distance of the point beyond the ray origin, continuous in k.
        let h_of = |k: f64| (rho - k * r).max(0.0).sqrt() * (rho + k * r).sqrt() - k * dl;
        let phi_of = |k: f64| std::f64::consts::FRAC_PI_2 - p.y.atan2(h_of(k));
        let (mut lo, mut hi) = (0.0f64, std::f64::consts::PI);
        let mut phi = 0.5 * (lo + hi);
        for _ in 0..200 {
            phi = 0.5 * (lo + hi);
            if phi == lo || phi == hi {
                break;
            }
            if phi - phi_of(self.k(phi)) < 0.0 {
                lo = phi;
            } else {
                hi = phi;
            }
        }
        let k = self.k(phi);
        if rho <= k * r || h_of(k) <= 0.0 {
            return None;
        }
        // The closed form at the solved k is exact where k is flat; keep the bisection's phi
        // where the closed form would leave k's band (at a band edge).
        let solved = phi_of(k);
        let phi = if self.k(solved) == k { solved } else { phi };
        let base = p.x.atan2(p.z);
        let theta = (base + eye.sign() * (k * r / rho).asin()).rem_euclid(std::f64::consts::TAU);
        // rem_euclid can return exactly TAU for tiny negative inputs.
        let theta = if theta >= std::f64::consts::TAU {
            0.0
        } else {
            theta
        };
        // Where g jumps instead of crossing zero (a step in k, or h changing sign at y = 0) the
        // bisection ends on the jump and no ray of the panorama passes through the point:
        // check that the ray found does.
        // (At the point's scale; a point on a ray's origin has no depth and is not seen.)
        let ray = self.eye_ray_at(eye, theta, phi, k);
        let v = p - ray.origin / scale;
        let t = v.dot(ray.direction);
        let miss = (v - ray.direction * t).length();
        if t <= 1e-9 || miss > 1e-9 {
            return None;
        }
        Some((theta, phi, k))
    }

    /// Projects a rig-frame point into `eye`: continuous eye-image coordinates (x in [0, W)).
    pub fn project(&self, eye: Eye, p: DVec3) -> Option<DVec2> {
        let (theta, phi, _) = self.project_angles(eye, p)?;
        let w = self.width as f64;
        let h = self.eye_height() as f64;
        // theta just below 2 pi can round up to x = W, which is column 0's left edge.
        let x = w * theta / std::f64::consts::TAU;
        Some(DVec2::new(
            if x >= w { x - w } else { x },
            h * (1.0 - phi / std::f64::consts::PI),
        ))
    }

    /// Disparity in pixels (spec 4.3) of a point at depth `t` metres along the ray at elevation
    /// `phi`: `(W / pi) atan(k r / (k delta + t sin phi))`, theta_left - theta_right in pixels.
    /// 0 where k = 0 and for mono; +inf depth gives 0.
    pub fn disparity(&self, phi: f64, t: f64) -> f64 {
        self.disparity_along(phi)(t)
    }

    /// [`Panorama::disparity`] at elevation `phi` as a function of the depth, with the row's
    /// terms computed once (a whole row of pixels shares them); the same values.
    pub fn disparity_along(&self, phi: f64) -> impl Fn(f64) -> f64 + use<> {
        let k = self.k(phi);
        let stereo = k != 0.0 && self.r != 0.0;
        let scale = self.width as f64 / std::f64::consts::PI;
        let (kr, kd, sin) = (k * self.r, k * self.delta, phi.sin());
        move |t| {
            if stereo {
                scale * (kr / (kd + t * sin)).atan()
            } else {
                0.0
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coverage() -> Coverage {
        Coverage {
            missing_bottom: 20.0,
            missing_top: 20.0,
            missing_bottom_depth: 40.0,
            missing_top_depth: 40.0,
            mono_top: 10.0,
            mono_bottom: 10.0,
            partial_stereo_top: 15.0,
            partial_stereo_bottom: 15.0,
        }
    }

    #[test]
    fn a_coverage_whose_bands_overlap_is_refused_naming_the_field() {
        // Partial stereo from both poles past the equator: k would not rise, hold and fall.
        let c = Coverage {
            partial_stereo_top: 80.0,
            partial_stereo_bottom: 80.0,
            ..coverage()
        };
        let err = Panorama::new(PanoramaKind::Ods, 64, 0.064, 0.0, &c).unwrap_err();
        assert!(err.contains("partial_stereo"), "{err}");
        assert!(Panorama::new(PanoramaKind::Ods, 64, 0.064, 0.0, &coverage()).is_ok());
    }

    #[test]
    fn ramp_shapes_are_monotonic_from_0_to_1() {
        for shape in [RampShape::Smoothstep, RampShape::Linear] {
            assert_eq!(shape.eval(0.0), 0.0);
            assert_eq!(shape.eval(1.0), 1.0);
            let mut prev = 0.0;
            for i in 1..=100 {
                let v = shape.eval(i as f64 / 100.0);
                assert!(v >= prev);
                prev = v;
            }
        }
    }

    #[test]
    fn bands_follow_the_corrected_order() {
        let b = PoleBands::new(&coverage());
        assert_eq!((b.a, b.b, b.c, b.d), (30.0, 45.0, 135.0, 150.0));
        assert_eq!(b.k(29.9f64.to_radians()), 0.0);
        assert_eq!(b.k(90f64.to_radians()), 1.0);
        assert!((b.k(37.5f64.to_radians()) - 0.5).abs() < 1e-12);
        assert_eq!(b.k(150.1f64.to_radians()), 0.0);
    }

    #[test]
    fn centre_rays_are_the_pixel_centre_rays_bit_for_bit() {
        // The renderer traces centre_rays for the truth passes and `ray` elsewhere (samples,
        // composite): they must agree exactly, over both eyes, ramps and the k = 0 bands.
        for kind in [PanoramaKind::Ods, PanoramaKind::Mono] {
            let p = Panorama::new(kind, 96, 0.064, 0.136, &coverage()).unwrap();
            let (w, h) = p.image_size();
            let mut row = Vec::new();
            for j in 0..h {
                row.clear();
                p.centre_rays(j, 3, w - 5, &mut row);
                assert_eq!(row.len() as u32, w - 8);
                for (i, r) in (3..w - 5).zip(&row) {
                    let want = p.ray(i as f64 + 0.5, j as f64 + 0.5);
                    assert_eq!((r.origin, r.direction), (want.origin, want.direction));
                }
            }
        }
    }
}
