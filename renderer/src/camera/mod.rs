//! The exact camera models of the Jump stitch-metadata format (spec sections 2 and 3).
//!
//! A [`Camera`] is one validated camera entry of a rig: extrinsics (position and angle-axis
//! orientation, world to camera) and intrinsics (a [`Projection`], focal length, principal
//! point and two-term radial distortion). It maps world points to pixels ([`Camera::project`])
//! and pixels to world rays ([`Camera::ray`]) in f64, with the pixel-centre convention of the
//! crate docs: pixel (i, j) is centred at (i + 0.5, j + 0.5).
//!
//! Adding a radially symmetric model touches one file (a unit struct implementing
//! [`Projection`]) and one line of [`PROJECTIONS`].

mod fisheye;
mod perspective;
pub mod radial;

pub use fisheye::Fisheye;
pub use perspective::Perspective;
use radial::Radial;

use glam::{DAffine3, DMat3, DVec2, DVec3};

/// A radially symmetric projection: how the angle of a camera-space direction to the optical
/// axis becomes the *undistorted radius* `s` that the distortion polynomial acts on.
pub trait Projection: Send + Sync + std::fmt::Debug {
    /// The `projection_type` string of the metadata.
    fn name(&self) -> &'static str;
    /// One line for `rigtrace` listings.
    fn doc(&self) -> &'static str;
    /// Upper limit of `s` imposed by the projection itself (pi for fisheye, +inf for perspective).
    fn radius_cap(&self) -> f64;
    /// Undistorted radius of a camera-space direction with `r_xy = |(x, y)|` and depth `z`,
    /// `None` if the projection cannot image it (behind a perspective camera).
    fn radius_of(&self, r_xy: f64, z: f64) -> Option<f64>;
    /// Inverse of `radius_of` for a unit direction: `(|(x, y)|, z)` of the direction with radius `s`.
    fn direction_of(&self, s: f64) -> (f64, f64);
    /// Partial derivatives `(ds/dr_xy, ds/dz)` of `radius_of` at a direction it images
    /// (`r_xy = 0` included).
    fn radius_gradient(&self, r_xy: f64, z: f64) -> (f64, f64);
}

/// Every known projection type. Add a model here.
pub const PROJECTIONS: &[&dyn Projection] = &[&Fisheye, &Perspective];

/// Looks a projection up by its metadata name.
pub fn projection_by_name(name: &str) -> Option<&'static dyn Projection> {
    PROJECTIONS.iter().copied().find(|p| p.name() == name)
}

/// Rotation matrix of an angle-axis vector (spec section 2): angle `|a|` about `a / |a|`,
/// Rodrigues' formula; the identity for `a = 0`.
pub fn rotation_from_angle_axis(a: DVec3) -> DMat3 {
    let theta = a.length();
    if theta == 0.0 {
        return DMat3::IDENTITY;
    }
    let n = a / theta;
    let (s, c) = theta.sin_cos();
    let k = DMat3::from_cols(
        DVec3::new(0.0, n.z, -n.y),
        DVec3::new(-n.z, 0.0, n.x),
        DVec3::new(n.y, -n.x, 0.0),
    );
    let nnt = DMat3::from_cols(n * n.x, n * n.y, n * n.z);
    DMat3::IDENTITY * c + nnt * (1.0 - c) + k * s
}

/// A ray in world space, f64: `origin + t * direction`, `direction` of unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray64 {
    /// Origin, metres, world frame.
    pub origin: DVec3,
    /// Unit direction, world frame.
    pub direction: DVec3,
}

impl Ray64 {
    /// The point at distance `t` (metres) along the ray.
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.direction * t
    }
}

/// Intrinsics as stored in the metadata (pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Image size `[width, height]` in pixels, both > 0.
    pub image_size: [u32; 2],
    /// Focal length in pixels, > 0.
    pub focal_length: f64,
    /// Principal point `(u0, v0)` in pixels (corner convention).
    pub principal_point: [f64; 2],
    /// Radial distortion `[r0, r1]`.
    pub radial_distortion: [f64; 2],
}

/// One validated camera of a rig. Construct it with [`Camera::new`].
#[derive(Clone, Debug)]
pub struct Camera {
    name: String,
    projection: &'static dyn Projection,
    position: DVec3,
    orientation: DVec3,
    intrinsics: Intrinsics,
    camera_from_world: DMat3,
    /// `R^T`, kept beside `R` for [`Camera::ray`].
    world_from_camera: DMat3,
    radial: Radial,
}

impl Camera {
    /// A camera from its metadata values. Fails (with the offending field's name and what was
    /// expected) on a non-finite number or a non-positive focal length or image size.
    pub fn new(
        name: impl Into<String>,
        projection: &'static dyn Projection,
        position: DVec3,
        orientation: DVec3,
        intrinsics: Intrinsics,
    ) -> Result<Self, (&'static str, String)> {
        let finite = |field, vals: &[f64]| {
            if vals.iter().all(|v| v.is_finite()) {
                Ok(())
            } else {
                Err((field, format!("expected finite numbers, found {vals:?}")))
            }
        };
        finite("position", &position.to_array())?;
        finite("orientation", &orientation.to_array())?;
        if !orientation.length().is_finite() {
            return Err((
                "orientation",
                format!("expected an angle-axis vector of finite length, found {orientation}"),
            ));
        }
        finite("principal_point", &intrinsics.principal_point)?;
        finite("radial_distortion", &intrinsics.radial_distortion)?;
        if !(intrinsics.focal_length.is_finite() && intrinsics.focal_length > 0.0) {
            return Err((
                "focal_length",
                format!(
                    "expected a positive number of pixels, found {}",
                    intrinsics.focal_length
                ),
            ));
        }
        let [w, h] = intrinsics.image_size;
        if w == 0 || h == 0 || w as u64 * h as u64 > crate::io::MAX_IMAGE_PIXELS {
            return Err((
                "image_size",
                format!(
                    "expected two positive integers with a product of at most {} pixels, found {:?}",
                    crate::io::MAX_IMAGE_PIXELS,
                    intrinsics.image_size
                ),
            ));
        }
        let [r0, r1] = intrinsics.radial_distortion;
        let camera_from_world = rotation_from_angle_axis(orientation);
        Ok(Camera {
            name: name.into(),
            projection,
            position,
            orientation,
            intrinsics,
            camera_from_world,
            world_from_camera: camera_from_world.transpose(),
            radial: Radial::new(r0, r1, projection.radius_cap()),
        })
    }

    /// This camera carried by a rig at pose `world_from_rig`: its metadata values are taken
    /// to be in the rig frame. [`Camera::orientation`] still reports the rig-frame value.
    pub fn posed(&self, world_from_rig: DAffine3) -> Camera {
        let mut c = self.clone();
        c.position = world_from_rig.transform_point3(self.position);
        c.camera_from_world = self.camera_from_world * world_from_rig.matrix3.transpose();
        c.world_from_camera = c.camera_from_world.transpose();
        c
    }

    /// Camera name from the metadata.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The projection model.
    pub fn projection(&self) -> &'static dyn Projection {
        self.projection
    }
    /// Optical centre `c`, metres, world frame.
    pub fn position(&self) -> DVec3 {
        self.position
    }
    /// Angle-axis orientation as in the metadata (world to camera).
    pub fn orientation(&self) -> DVec3 {
        self.orientation
    }
    /// Intrinsics as in the metadata.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }
    /// Image width and height in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.intrinsics.image_size[0], self.intrinsics.image_size[1])
    }
    /// `R`, mapping world directions to camera directions.
    pub fn camera_from_world(&self) -> DMat3 {
        self.camera_from_world
    }
    /// The distortion polynomial with its valid domain.
    pub fn radial(&self) -> &Radial {
        &self.radial
    }

    /// Camera-space coordinates of a world point: `R (p - c)`.
    pub fn to_camera(&self, world: DVec3) -> DVec3 {
        self.camera_from_world * (world - self.position)
    }

    /// Projects a world point to continuous pixel coordinates (corner convention). `None` when
    /// the model cannot image the point (behind a perspective camera, at the centre, or beyond
    /// the valid domain of the distortion). The result may lie outside the image.
    pub fn project(&self, world: DVec3) -> Option<DVec2> {
        self.project_camera(self.to_camera(world))
    }

    /// The radii of a camera-space point: `(r, s, g(s), k)`, `r = |(x, y)|`, `s` the model's
    /// undistorted radius, `g(s)` the distorted one and `k = f g(s) / r` the scale from
    /// `(x, y)` to the pixel's offset from the principal point (0 on the axis, where r = 0);
    /// `None` where the model cannot image the point. Shared by [`Camera::project_camera`]
    /// and [`Camera::project_with_jacobian`], so that both give the same pixel.
    #[inline]
    fn radii(&self, p: DVec3) -> Option<(f64, f64, f64, f64)> {
        let r = (p.x * p.x + p.y * p.y).sqrt(); // not hypot: libm's is slow, and no overflow here
        if r == 0.0 && p.z <= 0.0 {
            return None;
        }
        let s = self.projection.radius_of(r, p.z)?;
        if !(s <= self.radial.s_max()) {
            return None;
        }
        let m = self.radial.distort(s);
        let k = if r == 0.0 {
            0.0
        } else {
            self.intrinsics.focal_length * m / r
        };
        // A point so far off a perspective camera's axis (z / r below about 1e-150) that its
        // image radius or pixel overflows is not imaged, rather than at NaN.
        (m.is_finite() && k.is_finite()).then_some((r, s, m, k))
    }

    /// [`Camera::project`] for a point already in camera space.
    pub fn project_camera(&self, p: DVec3) -> Option<DVec2> {
        let (r, _, _, k) = self.radii(p)?;
        let [u0, v0] = self.intrinsics.principal_point;
        if r == 0.0 {
            return Some(DVec2::new(u0, v0));
        }
        Some(DVec2::new(k * p.x + u0, k * p.y + v0))
    }

    /// [`Camera::project`] together with the derivative of the pixel position with respect to
    /// the world point: `(q, [du/dp, dv/dp])`, the rows in pixels per metre along world axes,
    /// so that `q(p + e) = q + (du/dp . e, dv/dp . e)` to first order in `e`. `q` is the same
    /// value as `project(world)`'s.
    pub fn project_with_jacobian(&self, world: DVec3) -> Option<(DVec2, [DVec3; 2])> {
        let p = self.to_camera(world);
        let (r, s, m, k) = self.radii(p)?;
        let f = self.intrinsics.focal_length;
        let [u0, v0] = self.intrinsics.principal_point;
        let (s_r, s_z) = self.projection.radius_gradient(r, p.z);
        let (q, rows) = if r == 0.0 {
            // On the axis g(s) / r tends to g'(0) ds/dr = ds/dr, and the z derivative vanishes.
            (
                DVec2::new(u0, v0),
                [DVec3::X * (f * s_r), DVec3::Y * (f * s_r)],
            )
        } else {
            // q = k (x, y) + (u0, v0) with k(r, z) = f g(s(r, z)) / r: project_camera's
            // expression, so that q has its bits.
            let dm = self.radial.derivative(s);
            let q = DVec2::new(k * p.x + u0, k * p.y + v0);
            let k_r = f * (dm * s_r * r - m) / (r * r);
            let k_z = f * dm * s_z / r;
            let grad_k = DVec3::new(k_r * p.x / r, k_r * p.y / r, k_z);
            let rows = [
                DVec3::new(k, 0.0, 0.0) + grad_k * p.x,
                DVec3::new(0.0, k, 0.0) + grad_k * p.y,
            ];
            (q, rows)
        };
        // d q / d world = (d q / d camera) R, so each world row is R^T applied to its camera row.
        Some((q, rows.map(|row| self.world_from_camera * row)))
    }

    /// Unit camera-space direction seen at continuous pixel coordinates `pixel`, `None` where
    /// the distortion polynomial is not invertible (the pixel sees nothing).
    pub fn direction_camera(&self, pixel: DVec2) -> Option<DVec3> {
        let (mx, my, m) = self.distorted(pixel);
        let s = self.radial.undistort(m)?;
        Some(self.direction_at(mx, my, m, s))
    }

    /// Whether continuous pixel coordinates `pixel` see anything: their distorted radius
    /// `|(u - u0, v - v0)| / f` is at most [`Radial::m_max`]. True exactly where
    /// [`Camera::direction_camera`] gives a direction, without solving for it.
    #[inline]
    pub fn sees(&self, pixel: DVec2) -> bool {
        // `undistort`'s own domain test (the radius is never negative).
        self.radial.in_domain(self.distorted(pixel).2)
    }

    /// The distorted radius vector of a pixel, `((u - u0) / f, (v - v0) / f)`, and its length.
    #[inline]
    fn distorted(&self, pixel: DVec2) -> (f64, f64, f64) {
        let f = self.intrinsics.focal_length;
        let [u0, v0] = self.intrinsics.principal_point;
        let (mx, my) = ((pixel.x - u0) / f, (pixel.y - v0) / f);
        (mx, my, (mx * mx + my * my).sqrt())
    }

    /// The unit camera-space direction along `(mx, my)` whose undistorted radius is `s`.
    #[inline]
    fn direction_at(&self, mx: f64, my: f64, m: f64, s: f64) -> DVec3 {
        if m == 0.0 {
            return DVec3::Z;
        }
        let (rxy, z) = self.projection.direction_of(s);
        let k = rxy / m;
        DVec3::new(k * mx, k * my, z)
    }

    /// World ray through continuous pixel coordinates `pixel`: origin `c`, direction
    /// `R^T d_cam`, of unit length to rounding (`R` is a rotation, `d_cam` a unit vector).
    /// `None` where the pixel sees nothing.
    pub fn ray(&self, pixel: DVec2) -> Option<Ray64> {
        let d = self.direction_camera(pixel)?;
        Some(Ray64 {
            origin: self.position,
            direction: self.world_from_camera * d,
        })
    }

    /// The ray through the centre of pixel `(i, j)`, i.e. at `(i + 0.5, j + 0.5)`.
    pub fn pixel_center_ray(&self, i: u32, j: u32) -> Option<Ray64> {
        self.ray(DVec2::new(i as f64 + 0.5, j as f64 + 0.5))
    }
}

impl crate::render::Sensor for Camera {
    fn size(&self) -> (u32, u32) {
        Camera::size(self)
    }
    fn ray(&self, x: f64, y: f64) -> Option<Ray64> {
        Camera::ray(self, DVec2::new(x, y))
    }
    /// The same operations as [`Camera::ray`], in stages over runs of points, so that the
    /// points' long chains of dependent divisions and square roots overlap. On one core, the
    /// centre rays of the 17 Halo fisheyes took 24 ns a ray, against 47 ns one by one (and
    /// 67 ns before undistort's fast path and with a renormalisation).
    fn rays(&self, points: &[DVec2], out: &mut Vec<Option<Ray64>>) {
        const RUN: usize = 16;
        for points in points.chunks(RUN) {
            let mut radii = [(0.0, 0.0, 0.0); RUN];
            for (r, &p) in radii.iter_mut().zip(points) {
                *r = self.distorted(p);
            }
            let mut s = [None; RUN];
            for (s, &(_, _, m)) in s.iter_mut().zip(&radii[..points.len()]) {
                *s = self.radial.undistort(m);
            }
            out.extend(
                radii
                    .iter()
                    .zip(&s[..points.len()])
                    .map(|(&(mx, my, m), s)| {
                        s.map(|s| Ray64 {
                            origin: self.position,
                            direction: self.world_from_camera * self.direction_at(mx, my, m, s),
                        })
                    }),
            );
        }
    }
    /// The optical axis: camera-space z of a world direction d is `R d`'s third component.
    fn depth_axis(&self) -> Option<DVec3> {
        Some(self.camera_from_world.row(2))
    }
}
