//! Camera models (sections 1-3 of `shared/spec/jump-ods-math.md`) checked against an
//! independent f64 reference written in this file straight from the spec's formulas.
//!
//! Expected values never come from the crate's own math: rotations, projections, the valid
//! domain `s_max` and the pixel -> ray inverse are all re-implemented below (the inverse by pure
//! bisection, `s_max` by scanning `g'` for a sign change, so that they share no algorithm with
//! the crate's Newton solver and closed-form quadratic).

use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::Mutex;

use glam::{DMat3, DVec2, DVec3};
use rigtrace_renderer::camera::{
    Camera, Intrinsics, PROJECTIONS, projection_by_name, rotation_from_angle_axis,
};

// ---------------------------------------------------------------------------------------------
// Independent reference (spec sections 2 and 3), plain arrays, f64
// ---------------------------------------------------------------------------------------------

type V3 = [f64; 3];
/// Row-major 3x3 matrix: `m[row][col]`.
type M3 = [[f64; 3]; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: V3, t: f64) -> V3 {
    [a[0] * t, a[1] * t, a[2] * t]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn mat_vec(m: &M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
/// `m^T v`.
fn mat_t_vec(m: &M3, v: V3) -> V3 {
    let mut out = [0.0; 3];
    for (i, row) in m.iter().enumerate() {
        for (j, o) in out.iter_mut().enumerate() {
            *o += row[j] * v[i];
        }
    }
    out
}
fn mat_mul(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, o) in row.iter_mut().enumerate() {
            *o = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}
fn transpose(m: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            out[j][i] = *v;
        }
    }
    out
}
fn det(m: &M3) -> f64 {
    dot(m[0], cross(m[1], m[2]))
}
fn v3(v: DVec3) -> V3 {
    v.to_array()
}
fn dv3(v: V3) -> DVec3 {
    DVec3::from_array(v)
}

/// Spec section 2: `theta = |a|, n = a / theta`,
/// `R = cos(theta) I + (1 - cos(theta)) n n^T + sin(theta) [n]x`, `R = I` for `theta = 0`.
fn ref_rotation(a: V3) -> M3 {
    let theta = norm(a);
    if theta == 0.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let n = scale(a, 1.0 / theta);
    let (c, s) = (theta.cos(), theta.sin());
    let nx: M3 = [[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, e) in row.iter_mut().enumerate() {
            let id = if i == j { 1.0 } else { 0.0 };
            *e = c * id + (1.0 - c) * n[i] * n[j] + s * nx[i][j];
        }
    }
    r
}

/// First positive root of `g'(s) = 1 + 3 r0 s^2 + 5 r1 s^4`, found by scanning `s` upward for a
/// sign change and bisecting, capped at `cap` (pi for fisheye, +inf for perspective).
fn ref_s_max(r0: f64, r1: f64, cap: f64) -> f64 {
    // Memoised: the scan is called for every pixel of the whole-image tests.
    static CACHE: Mutex<Vec<([u64; 3], f64)>> = Mutex::new(Vec::new());
    let key = [r0.to_bits(), r1.to_bits(), cap.to_bits()];
    if let Some(&(_, s)) = CACHE.lock().unwrap().iter().find(|(k, _)| *k == key) {
        return s;
    }
    let s = scan_s_max(r0, r1, cap);
    CACHE.lock().unwrap().push((key, s));
    s
}

fn scan_s_max(r0: f64, r1: f64, cap: f64) -> f64 {
    let gp = |s: f64| 1.0 + 3.0 * r0 * s * s + 5.0 * r1 * s.powi(4);
    let limit = cap.min(1e4);
    let mut s = 0.0_f64;
    loop {
        let next = (s + 1e-3 * s.max(1.0)).min(limit);
        if gp(next) <= 0.0 {
            let (mut lo, mut hi) = (s, next);
            for _ in 0..300 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if gp(mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return (0.5 * (lo + hi)).min(cap);
        }
        if next >= limit {
            return cap;
        }
        s = next;
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Model {
    Fisheye,
    Perspective,
}

/// A camera as the spec describes it, with its own projection math.
#[derive(Clone, Copy, Debug)]
struct RefCam {
    model: Model,
    /// `position` c.
    c: V3,
    /// `orientation` a (angle-axis, world to camera).
    a: V3,
    size: [u32; 2],
    f: f64,
    pp: [f64; 2],
    r: [f64; 2],
}

impl RefCam {
    fn g(&self, s: f64) -> f64 {
        let [r0, r1] = self.r;
        s * (1.0 + r0 * s * s + r1 * s * s * s * s)
    }
    fn g_prime(&self, s: f64) -> f64 {
        let [r0, r1] = self.r;
        1.0 + 3.0 * r0 * s * s + 5.0 * r1 * s.powi(4)
    }
    fn cap(&self) -> f64 {
        match self.model {
            Model::Fisheye => PI,
            Model::Perspective => f64::INFINITY,
        }
    }
    fn s_max(&self) -> f64 {
        ref_s_max(self.r[0], self.r[1], self.cap())
    }
    fn m_max(&self) -> f64 {
        let s = self.s_max();
        if s.is_finite() {
            self.g(s)
        } else {
            f64::INFINITY
        }
    }
    fn rot(&self) -> M3 {
        ref_rotation(self.a)
    }
    /// `x_cam = R (p - c)`.
    fn camera_point(&self, p: V3) -> V3 {
        mat_vec(&self.rot(), sub(p, self.c))
    }
    /// Undistorted radius (alpha for fisheye, rho for perspective) of a camera-space point.
    fn radius(&self, x: V3) -> Option<f64> {
        let r = x[0].hypot(x[1]);
        match self.model {
            Model::Fisheye => Some(r.atan2(x[2])),
            Model::Perspective => (x[2] > 0.0).then(|| r / x[2]),
        }
    }
    /// Spec section 3 forward formulas, literally. `None` only where the formula is undefined
    /// (perspective z <= 0; fisheye at the optical centre or straight behind).
    fn project_camera(&self, p: V3) -> Option<[f64; 2]> {
        let [x, y, z] = p;
        let [r0, r1] = self.r;
        let [u0, v0] = self.pp;
        let f = self.f;
        match self.model {
            Model::Fisheye => {
                let r = (x * x + y * y).sqrt();
                if r == 0.0 {
                    return (z > 0.0).then_some([u0, v0]);
                }
                let alpha = r.atan2(z);
                let (xh, yh) = (alpha * x / r, alpha * y / r);
                let d = 1.0 + r0 * alpha.powi(2) + r1 * alpha.powi(4);
                Some([f * d * xh + u0, f * d * yh + v0])
            }
            Model::Perspective => {
                if z <= 0.0 {
                    return None;
                }
                let (xh, yh) = (x / z, y / z);
                let rho2 = xh * xh + yh * yh;
                let d = 1.0 + r0 * rho2 + r1 * rho2 * rho2;
                Some([f * d * xh + u0, f * d * yh + v0])
            }
        }
    }
    fn project(&self, p: V3) -> Option<[f64; 2]> {
        self.project_camera(self.camera_point(p))
    }
    /// Normalised distorted radius of a pixel, `m = |((u - u0)/f, (v - v0)/f)|`.
    fn m_of(&self, px: [f64; 2]) -> f64 {
        ((px[0] - self.pp[0]) / self.f).hypot((px[1] - self.pp[1]) / self.f)
    }
    /// Solves `g(s) = m` on `[0, s_max]` by pure bisection. `None` above `g(s_max)`.
    fn undistort(&self, m: f64) -> Option<f64> {
        let s_max = self.s_max();
        if m > self.m_max() {
            return None;
        }
        let mut hi = if s_max.is_finite() { s_max } else { 1.0 };
        while self.g(hi) < m {
            hi *= 2.0;
        }
        let mut lo = 0.0;
        for _ in 0..400 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if self.g(mid) < m {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(0.5 * (lo + hi))
    }
    /// Unit camera-space direction seen at pixel `px`.
    fn direction_camera(&self, px: [f64; 2]) -> Option<V3> {
        let (mx, my) = ((px[0] - self.pp[0]) / self.f, (px[1] - self.pp[1]) / self.f);
        let m = mx.hypot(my);
        let s = self.undistort(m)?;
        if m == 0.0 {
            return Some([0.0, 0.0, 1.0]);
        }
        let (rxy, z) = match self.model {
            Model::Fisheye => (s.sin(), s.cos()),
            Model::Perspective => (s / s.hypot(1.0), 1.0 / s.hypot(1.0)),
        };
        Some([rxy * mx / m, rxy * my / m, z])
    }
    /// World direction `R^T d_cam` of a pixel.
    fn direction_world(&self, px: [f64; 2]) -> Option<V3> {
        Some(mat_t_vec(&self.rot(), self.direction_camera(px)?))
    }
    fn name(&self) -> &'static str {
        match self.model {
            Model::Fisheye => "fisheye",
            Model::Perspective => "perspective",
        }
    }
    /// The crate's camera with the same parameters.
    fn build(&self) -> Camera {
        Camera::new(
            "test-camera",
            projection_by_name(self.name()).expect("known projection"),
            dv3(self.c),
            dv3(self.a),
            Intrinsics {
                image_size: self.size,
                focal_length: self.f,
                principal_point: self.pp,
                radial_distortion: self.r,
            },
        )
        .expect("valid camera")
    }
}

/// A tiny deterministic PRNG (splitmix64).
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }
    fn vec(&mut self, lo: f64, hi: f64) -> V3 {
        [
            self.uniform(lo, hi),
            self.uniform(lo, hi),
            self.uniform(lo, hi),
        ]
    }
}

fn px_dist(a: DVec2, b: [f64; 2]) -> f64 {
    (a.x - b[0]).hypot(a.y - b[1])
}

fn assert_px(got: Option<DVec2>, want: [f64; 2], tol: f64, what: &str) {
    let got = got.unwrap_or_else(|| panic!("{what}: expected pixel {want:?}, got None"));
    let d = px_dist(got, want);
    assert!(
        d <= tol,
        "{what}: got {got:?}, expected {want:?} (off by {d:e} px)"
    );
}

// ---------------------------------------------------------------------------------------------
// Test cameras: non-trivial position, orientation, principal point, r0 and r1
// ---------------------------------------------------------------------------------------------

fn fisheye_cam() -> RefCam {
    RefCam {
        model: Model::Fisheye,
        c: [0.12, -0.034, 0.071],
        a: [0.21, -1.13, 0.37],
        size: [640, 480],
        f: 300.0,
        pp: [322.7, 236.15],
        r: [-0.02, 0.001],
    }
}

/// Sees more than a hemisphere: the image corners are at alpha ~ 2.9 rad.
fn wide_fisheye_cam() -> RefCam {
    RefCam {
        f: 150.0,
        a: [-2.1, 0.4, 0.9],
        c: [-1.5, 0.75, 2.25],
        ..fisheye_cam()
    }
}

fn perspective_cam() -> RefCam {
    RefCam {
        model: Model::Perspective,
        c: [-0.5, 0.25, 1.5],
        a: [-0.4, 0.3, 2.2],
        size: [640, 480],
        f: 400.0,
        pp: [318.2, 243.9],
        r: [-0.05, 0.004],
    }
}

/// Fisheye whose g' has a root (s_max ~ 1.09 rad): the image corners see nothing.
fn limited_fisheye_cam() -> RefCam {
    RefCam {
        r: [-0.3, 0.01],
        ..fisheye_cam()
    }
}

/// Perspective whose g' has a root (r1 = 0: s_max = 1/sqrt(0.6)).
fn limited_perspective_cam() -> RefCam {
    RefCam {
        r: [-0.2, 0.0],
        f: 300.0,
        ..perspective_cam()
    }
}

fn all_cams() -> Vec<(&'static str, RefCam)> {
    vec![
        ("fisheye", fisheye_cam()),
        ("wide fisheye", wide_fisheye_cam()),
        ("perspective", perspective_cam()),
        ("limited fisheye", limited_fisheye_cam()),
        ("limited perspective", limited_perspective_cam()),
    ]
}

// ---------------------------------------------------------------------------------------------
// Registry and construction
// ---------------------------------------------------------------------------------------------

#[test]
fn projection_registry_has_both_spec_models() {
    let names: Vec<_> = PROJECTIONS.iter().map(|p| p.name()).collect();
    assert!(names.contains(&"fisheye"), "{names:?}");
    assert!(names.contains(&"perspective"), "{names:?}");
    assert_eq!(projection_by_name("fisheye").unwrap().name(), "fisheye");
    assert_eq!(
        projection_by_name("perspective").unwrap().name(),
        "perspective"
    );
    assert!(projection_by_name("equirectangular").is_none());
    assert!(projection_by_name("Fisheye").is_none());
}

/// Extreme inputs of a perspective camera without a critical radius (m_max = +inf): pixels at
/// infinite or NaN coordinates see nothing, points too far off the axis for a finite image
/// are not imaged, and huge finite radii give unit directions or none; never a NaN.
#[test]
fn perspective_extremes_give_none_or_finite_values() {
    let p = projection_by_name("perspective").unwrap();
    for r in [[0.0, 0.0], [0.1, 0.01], [0.0, 0.5]] {
        let cam = Camera::new(
            "c",
            p,
            DVec3::ZERO,
            DVec3::ZERO,
            Intrinsics {
                image_size: [640, 480],
                focal_length: 300.0,
                principal_point: [320.0, 240.0],
                radial_distortion: r,
            },
        )
        .unwrap();
        for px in [
            DVec2::new(f64::INFINITY, 0.0),
            DVec2::new(0.0, f64::NEG_INFINITY),
            DVec2::new(f64::NAN, 0.0),
        ] {
            assert!(cam.ray(px).is_none(), "{r:?} {px}");
            assert!(!cam.sees(px), "{r:?} {px}");
        }
        for px in [
            DVec2::new(1e300, 0.0),
            DVec2::new(-1e200, 3e200),
            DVec2::new(1e100, 0.0),
        ] {
            let ray = cam.ray(px);
            assert_eq!(ray.is_some(), cam.sees(px), "{r:?} {px}");
            if let Some(ray) = ray {
                let d = ray.direction;
                assert!(
                    d.is_finite() && (d.length() - 1.0).abs() < 1e-12,
                    "{r:?} {px}: {d}"
                );
            }
        }
        for q in [
            DVec3::new(1.0, 0.0, 1e-200),
            DVec3::new(0.0, 1.0, 1e-300),
            DVec3::new(1e200, 1e200, 1e-200),
        ] {
            let got = cam.project(q);
            assert!(got.is_none_or(|g| g.is_finite()), "{r:?} {q}: {got:?}");
        }
    }
}

#[test]
fn camera_new_rejects_bad_values_naming_the_field() {
    let p = projection_by_name("fisheye").unwrap();
    let good = Intrinsics {
        image_size: [640, 480],
        focal_length: 300.0,
        principal_point: [320.0, 240.0],
        radial_distortion: [0.0, 0.0],
    };
    let new = |pos: DVec3, ori: DVec3, i: Intrinsics| Camera::new("c", p, pos, ori, i);
    assert!(new(DVec3::ZERO, DVec3::ZERO, good).is_ok());
    let field = |r: Result<Camera, (&'static str, String)>| r.map(|_| ()).unwrap_err().0;
    assert_eq!(
        field(new(DVec3::new(0.0, f64::NAN, 0.0), DVec3::ZERO, good)),
        "position"
    );
    assert_eq!(
        field(new(DVec3::ZERO, DVec3::new(f64::INFINITY, 0.0, 0.0), good)),
        "orientation"
    );
    for f in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let bad = Intrinsics {
            focal_length: f,
            ..good
        };
        assert_eq!(
            field(new(DVec3::ZERO, DVec3::ZERO, bad)),
            "focal_length",
            "f = {f}"
        );
    }
    for size in [[0, 480], [640, 0]] {
        let bad = Intrinsics {
            image_size: size,
            ..good
        };
        assert_eq!(field(new(DVec3::ZERO, DVec3::ZERO, bad)), "image_size");
    }
    let bad = Intrinsics {
        principal_point: [f64::NAN, 1.0],
        ..good
    };
    assert_eq!(field(new(DVec3::ZERO, DVec3::ZERO, bad)), "principal_point");
    let bad = Intrinsics {
        radial_distortion: [0.0, f64::NEG_INFINITY],
        ..good
    };
    assert_eq!(
        field(new(DVec3::ZERO, DVec3::ZERO, bad)),
        "radial_distortion"
    );
}

// ---------------------------------------------------------------------------------------------
// Rotation (spec section 2)
// ---------------------------------------------------------------------------------------------

/// `(row, col)` element of a glam matrix.
fn el(m: &DMat3, row: usize, col: usize) -> f64 {
    m.col(col)[row]
}

fn assert_mat_close(got: &DMat3, want: &M3, tol: f64, what: &str) {
    for (i, row) in want.iter().enumerate() {
        for (j, w) in row.iter().enumerate() {
            let g = el(got, i, j);
            assert!(
                (g - w).abs() <= tol,
                "{what}: R[{i}][{j}] = {g}, expected {w}\n got {got:?}\n want {want:?}"
            );
        }
    }
}

#[test]
fn zero_orientation_is_identity() {
    let id: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    assert_eq!(ref_rotation([0.0; 3]), id);
    assert_mat_close(&rotation_from_angle_axis(DVec3::ZERO), &id, 0.0, "R(0)");
    // A camera with zero orientation only translates: x_cam = p - c.
    let cam = RefCam {
        a: [0.0; 3],
        ..fisheye_cam()
    };
    let camera = cam.build();
    let mut rng = Rng(1);
    for _ in 0..100 {
        let p = rng.vec(-3.0, 3.0);
        let got = v3(camera.to_camera(dv3(p)));
        let want = sub(p, cam.c);
        assert!(norm(sub(got, want)) <= 1e-15, "{got:?} vs {want:?}");
    }
    // And looks down +z: a point straight ahead lands on the principal point.
    assert_px(
        camera.project(dv3(add(cam.c, [0.0, 0.0, 2.0]))),
        cam.pp,
        1e-12,
        "on-axis point of an unrotated camera",
    );
}

#[test]
fn quarter_turns_about_the_axes() {
    // 90 degrees about y: R = [[0,0,1],[0,1,0],[-1,0,0]] (hand-evaluated Rodrigues).
    let ry: M3 = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]];
    // 90 degrees about x: R = [[1,0,0],[0,0,-1],[0,1,0]].
    let rx: M3 = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
    // 90 degrees about z: R = [[0,-1,0],[1,0,0],[0,0,1]].
    let rz: M3 = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    for (a, want) in [
        ([0.0, FRAC_PI_2, 0.0], ry),
        ([FRAC_PI_2, 0.0, 0.0], rx),
        ([0.0, 0.0, FRAC_PI_2], rz),
    ] {
        assert_mat_close_m3(&ref_rotation(a), &want, 1e-15);
        assert_mat_close(
            &rotation_from_angle_axis(dv3(a)),
            &want,
            1e-15,
            &format!("a={a:?}"),
        );
    }
    // Known vectors under 90 degrees about y: x -> -z, z -> x, y fixed.
    let r = rotation_from_angle_axis(DVec3::new(0.0, FRAC_PI_2, 0.0));
    let close = |a: DVec3, b: DVec3| (a - b).length() <= 1e-15;
    assert!(close(r * DVec3::X, DVec3::new(0.0, 0.0, -1.0)));
    assert!(close(r * DVec3::Z, DVec3::X));
    assert!(close(r * DVec3::Y, DVec3::Y));
    // The camera uses R as world -> camera (not R^T): with a = (0, pi/2, 0) the world +z
    // direction is the camera's +x.
    let cam = RefCam {
        a: [0.0, FRAC_PI_2, 0.0],
        c: [0.0; 3],
        ..fisheye_cam()
    };
    let x = cam.build().to_camera(DVec3::Z);
    assert!(close(x, DVec3::X), "to_camera(+z) = {x:?}");
}

fn assert_mat_close_m3(got: &M3, want: &M3, tol: f64) {
    for i in 0..3 {
        for j in 0..3 {
            assert!(
                (got[i][j] - want[i][j]).abs() <= tol,
                "reference R[{i}][{j}] = {}, expected {}",
                got[i][j],
                want[i][j]
            );
        }
    }
}

#[test]
fn rotation_matches_rodrigues_and_is_a_proper_rotation() {
    let mut rng = Rng(2);
    for k in 0..2000 {
        // Angles up to 3 pi, including tiny ones.
        let dir = rng.vec(-1.0, 1.0);
        if norm(dir) < 1e-3 {
            continue;
        }
        let theta = match k % 4 {
            0 => rng.uniform(0.0, 1e-6),
            1 => rng.uniform(PI - 1e-3, PI + 1e-3),
            _ => rng.uniform(0.0, 3.0 * PI),
        };
        let n = scale(dir, 1.0 / norm(dir));
        let a = scale(n, theta);
        let want = ref_rotation(a);
        let got = rotation_from_angle_axis(dv3(a));
        assert_mat_close(&got, &want, 1e-14, &format!("a = {a:?}"));
        // Orthonormal with det +1 (reference and crate).
        let g: M3 = std::array::from_fn(|i| std::array::from_fn(|j| el(&got, i, j)));
        for m in [&want, &g] {
            let rrt = mat_mul(m, &transpose(m));
            for (i, row) in rrt.iter().enumerate() {
                for (j, e) in row.iter().enumerate() {
                    let id = if i == j { 1.0 } else { 0.0 };
                    assert!((e - id).abs() <= 1e-14, "R R^T [{i}][{j}] = {e}");
                }
            }
            assert!((det(m) - 1.0).abs() <= 1e-14, "det R = {}", det(m));
        }
        // The axis is fixed, and a perpendicular vector v goes to cos v + sin (n x v):
        // a right-handed turn by theta (this pins the sign of [n]x).
        assert!(norm(sub(mat_vec(&g, n), n)) <= 1e-14);
        let mut v = cross(n, [0.3, -0.7, 0.2]);
        v = scale(v, 1.0 / norm(v));
        let turned = add(scale(v, theta.cos()), scale(cross(n, v), theta.sin()));
        assert!(norm(sub(mat_vec(&g, v), turned)) <= 1e-14, "a = {a:?}");
    }
}

#[test]
fn to_camera_is_r_times_p_minus_c() {
    let mut rng = Rng(3);
    for (name, cam) in all_cams() {
        let camera = cam.build();
        assert_mat_close(&camera.camera_from_world(), &cam.rot(), 1e-14, name);
        for _ in 0..500 {
            let p = rng.vec(-5.0, 5.0);
            let got = v3(camera.to_camera(dv3(p)));
            let want = cam.camera_point(p);
            assert!(norm(sub(got, want)) <= 1e-13, "{name}: {got:?} vs {want:?}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Forward projection (spec section 3)
// ---------------------------------------------------------------------------------------------

#[test]
fn fisheye_known_points() {
    // a = (0, pi/2, 0): R = [[0,0,1],[0,1,0],[-1,0,0]], so with w = p - c the camera point is
    // (w.z, w.y, -w.x).
    let cam = RefCam {
        a: [0.0, FRAC_PI_2, 0.0],
        c: [0.3, -0.2, 1.0],
        pp: [321.3, 238.7],
        ..fisheye_cam()
    };
    let camera = cam.build();
    let [u0, v0] = cam.pp;
    let f = cam.f;
    let [r0, r1] = cam.r;
    let g = |s: f64| s * (1.0 + r0 * s * s + r1 * s.powi(4));
    let at = |w: V3| camera.project(dv3(add(cam.c, w)));

    // On the optical axis (camera (0, 0, 2)).
    assert_px(at([-2.0, 0.0, 0.0]), [u0, v0], 1e-12, "on axis");
    // 90 degrees off axis at azimuth 0 (camera (3, 0, 0)): u = u0 + f g(pi/2), v = v0.
    assert_px(
        at([0.0, 0.0, 3.0]),
        [u0 + f * g(FRAC_PI_2), v0],
        1e-9,
        "90 deg, +x",
    );
    // 90 degrees off axis towards +y (camera (0, 3, 0)), i.e. down in the image.
    assert_px(
        at([0.0, 3.0, 0.0]),
        [u0, v0 + f * g(FRAC_PI_2)],
        1e-9,
        "90 deg, +y",
    );
    // 90 degrees towards -x (camera (-1, 0, 0)).
    assert_px(
        at([0.0, 0.0, -1.0]),
        [u0 - f * g(FRAC_PI_2), v0],
        1e-9,
        "90 deg, -x",
    );
    // Beyond 90 degrees: camera (1, 0, -1) is at alpha = 3 pi / 4.
    assert_px(
        at([1.0, 0.0, 1.0]),
        [u0 + f * g(0.75 * PI), v0],
        1e-9,
        "135 deg",
    );
    // 45 degrees at azimuth 45 degrees: camera (1, 1, sqrt 2).
    let k = f * g(0.25 * PI) / 2f64.sqrt();
    assert_px(
        at([-(2f64.sqrt()), 1.0, 1.0]),
        [u0 + k, v0 + k],
        1e-9,
        "45 deg at azimuth 45 deg",
    );
    // Straight behind (camera (0, 0, -2)) and the centre itself have no defined pixel. (In
    // camera space: through the rotation, cos(pi/2) = 6e-17 leaves the point a hair off axis.)
    assert!(
        camera.project_camera(DVec3::new(0.0, 0.0, -2.0)).is_none(),
        "straight behind"
    );
    assert!(at([0.0, 0.0, 0.0]).is_none(), "optical centre");
    // The reference agrees on all of these.
    for w in [[0.0, 0.0, 3.0], [1.0, 0.0, 1.0], [-(2f64.sqrt()), 1.0, 1.0]] {
        assert_px(
            at(w),
            cam.project(add(cam.c, w)).unwrap(),
            1e-9,
            "reference",
        );
    }
}

#[test]
fn perspective_known_points() {
    let cam = RefCam {
        model: Model::Perspective,
        c: [0.0; 3],
        a: [0.0; 3],
        size: [640, 480],
        f: 500.0,
        pp: [320.25, 240.75],
        r: [-0.1, 0.02],
    };
    // (0.1, 0.2, 1): rho2 = 0.05, d = 1 - 0.1 * 0.05 + 0.02 * 0.0025 = 0.99505,
    // u = 500 * 0.99505 * 0.1 + 320.25 = 370.0025, v = 500 * 0.99505 * 0.2 + 240.75 = 340.255.
    let want = [370.0025, 340.255];
    assert_px(
        cam.build().project(DVec3::new(0.1, 0.2, 1.0)),
        want,
        1e-9,
        "(0.1, 0.2, 1)",
    );
    // The same camera-space point seen by a moved and rotated camera (a = (0, pi/2, 0): camera
    // point (w.z, w.y, -w.x)), and scaled along the ray (perspective is depth-invariant).
    let moved = RefCam {
        c: [0.4, -1.1, 2.5],
        a: [0.0, FRAC_PI_2, 0.0],
        ..cam
    };
    for t in [0.5, 1.0, 7.0] {
        let w = scale([-1.0, 0.2, 0.1], t);
        assert_px(
            moved.build().project(dv3(add(moved.c, w))),
            want,
            1e-9,
            "moved camera",
        );
    }
    // On the axis: the principal point.
    assert_px(
        cam.build().project(DVec3::new(0.0, 0.0, 3.0)),
        cam.pp,
        1e-12,
        "on axis",
    );
    assert_px(
        moved.build().project(dv3(add(moved.c, [-3.0, 0.0, 0.0]))),
        cam.pp,
        1e-12,
        "on axis, moved",
    );
}

#[test]
fn perspective_points_behind_the_camera_do_not_project() {
    let cam = perspective_cam();
    let camera = cam.build();
    let rot = cam.rot();
    let world = |x: V3| dv3(add(cam.c, mat_t_vec(&rot, x)));
    for x in [
        [0.3, 0.2, 0.0],
        [0.0, 0.0, -1.0],
        [0.1, -0.2, -1e-9],
        [5.0, 5.0, -0.1],
        [0.0, 0.0, 0.0],
    ] {
        assert!(
            camera.project_camera(dv3(x)).is_none(),
            "camera-space {x:?} is not in front"
        );
    }
    assert!(camera.project(dv3(cam.c)).is_none(), "the optical centre");
    let mut rng = Rng(4);
    let mut behind = 0;
    for _ in 0..5000 {
        let x = rng.vec(-5.0, 5.0);
        let p = world(x);
        let zc = camera.to_camera(p).z;
        if zc < -1e-9 {
            behind += 1;
            assert!(camera.project(p).is_none(), "camera-space {x:?} is behind");
        } else if zc > 1e-9 && x[0].hypot(x[1]) / x[2] < 1.0 {
            assert!(
                camera.project(p).is_some(),
                "camera-space {x:?} is in front"
            );
        }
    }
    assert!(behind > 1000);
    // A fisheye, in contrast, images points behind its image plane.
    let fish = fisheye_cam();
    let p = dv3(add(fish.c, mat_t_vec(&fish.rot(), [1.0, 0.5, -0.3])));
    assert_px(
        fish.build().project(p),
        fish.project(v3(p)).unwrap(),
        1e-9,
        "fisheye, z < 0",
    );
}

#[test]
fn project_matches_reference_on_random_points() {
    let mut rng = Rng(5);
    for (name, cam) in all_cams() {
        let camera = cam.build();
        let s_max = cam.s_max();
        let (mut compared, mut outside) = (0, 0);
        for _ in 0..12_000 {
            let p = add(cam.c, rng.vec(-5.0, 5.0));
            let x = cam.camera_point(p);
            let r = x[0].hypot(x[1]);
            if norm(x) < 0.05 || r < 1e-3 * norm(x) {
                continue; // too close to the centre or to the axis to be well conditioned
            }
            let got = camera.project(dv3(p));
            match (cam.radius(x), cam.project_camera(x)) {
                (Some(s), Some(want)) if s < s_max * (1.0 - 1e-9) => {
                    if cam.model == Model::Perspective && s > 3.0 {
                        // Far off axis (z nearly 0, huge pixel coordinates): ill-conditioned,
                        // only check that it is imaged.
                        assert!(got.is_some(), "{name}: {x:?} gave None");
                    } else {
                        assert_px(got, want, 1e-9, &format!("{name}: camera-space {x:?}"));
                        compared += 1;
                    }
                }
                (Some(s), _) if s > s_max * (1.0 + 1e-9) => {
                    outside += 1;
                    assert!(
                        got.is_none(),
                        "{name}: {x:?} has s = {s} > s_max = {s_max} but projected to {got:?}"
                    );
                }
                (None, _) => assert!(got.is_none(), "{name}: {x:?} is not imaged"),
                _ => {}
            }
        }
        assert!(compared > 2000, "{name}: only {compared} points compared");
        if s_max < 1.5 {
            assert!(outside > 100, "{name}: only {outside} points beyond s_max");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Valid domain (spec section 3, inverse)
// ---------------------------------------------------------------------------------------------

#[test]
fn s_max_is_the_first_root_of_g_prime_capped_at_pi_for_fisheye() {
    let coefficient_pairs = [
        (-0.3, 0.01),
        (-0.2, 0.0),
        (-0.02, 0.001),
        (-0.05, -0.02),
        (0.1, -0.01),
        (0.0, -0.001),
        (0.0, 0.0),
        (0.05, 0.01),
        (-0.01377, 0.0010445),
        (-0.5, 0.05),
        (-0.05, 0.0),
    ];
    for (r0, r1) in coefficient_pairs {
        for model in [Model::Fisheye, Model::Perspective] {
            let cam = RefCam {
                model,
                r: [r0, r1],
                ..fisheye_cam()
            };
            let camera = cam.build();
            let radial = camera.radial();
            let (want, got) = (cam.s_max(), radial.s_max());
            let what = format!("{model:?} r0={r0} r1={r1}");
            if want.is_infinite() {
                assert_eq!(got, f64::INFINITY, "{what}");
                assert_eq!(radial.m_max(), f64::INFINITY, "{what}");
            } else {
                assert!(
                    (got - want).abs() <= 1e-12 * want,
                    "{what}: s_max {got} vs {want}"
                );
                if want < cam.cap() {
                    assert!(cam.g_prime(want).abs() < 1e-9, "{what}");
                }
                let m_want = cam.g(want);
                assert!(
                    (radial.m_max() - m_want).abs() <= 1e-12 * m_want,
                    "{what}: m_max {} vs {m_want}",
                    radial.m_max()
                );
                assert!(radial.undistort(m_want * (1.0 + 1e-9)).is_none(), "{what}");
            }
            // distort is g, undistort inverts it where the inverse is well conditioned.
            let top = if want.is_finite() { want } else { 3.0 };
            for k in 0..=200 {
                let s = top * k as f64 / 200.0;
                let g = cam.g(s);
                assert!(
                    (radial.distort(s) - g).abs() <= 1e-14 * g.max(1.0),
                    "{what}"
                );
                if cam.g_prime(s) > 1e-2 {
                    let back = radial.undistort(g).unwrap();
                    let tol = 1e-13 / cam.g_prime(s);
                    assert!(
                        (back - s).abs() <= tol,
                        "{what}: undistort(g({s})) = {back}"
                    );
                }
            }
        }
    }
    // A fisheye without a root is capped at pi exactly.
    let cam = fisheye_cam();
    assert_eq!(cam.s_max(), PI);
    assert_eq!(cam.build().radial().s_max(), PI);
}

/// The reference's pixel as a glam vector.
fn opt(px: Option<[f64; 2]>) -> Option<DVec2> {
    px.map(DVec2::from_array)
}

/// `ray(px)` then a point at distance `t` along it then `project` must give `px` back to
/// 1e-9 px, through the crate's `project` and through the reference projection. Within 1e-3 rad
/// of alpha = pi (fisheye looking straight back) the world-space round trip is ill-conditioned
/// in f64 (the lateral offset of the world point is ~t sin(alpha) while its rounding error is
/// ~1e-16 t, so the azimuth is lost), so there the round trip is done in camera space, with
/// `direction_camera` and `project_camera`.
fn check_round_trip(cam: &RefCam, camera: &Camera, px: [f64; 2], t: f64) {
    let pixel = DVec2::from_array(px);
    let ray = camera
        .ray(pixel)
        .unwrap_or_else(|| panic!("pixel {px:?} (m = {}) gave None", cam.m_of(px)));
    assert_eq!(ray.origin, dv3(cam.c), "ray origin is the position");
    let dir = ray.direction;
    assert!(
        (dir.length() - 1.0).abs() <= 1e-14,
        "|dir| = {}",
        dir.length()
    );
    let m = cam.m_of(px);
    let s = cam.undistort(m).unwrap();
    if cam.model == Model::Fisheye && s.sin() < 1e-3 {
        let d = camera.direction_camera(pixel).unwrap();
        assert!((d.length() - 1.0).abs() <= 1e-14);
        assert_px(
            camera.project_camera(d),
            px,
            1e-9,
            "crate, camera space, near pi",
        );
        assert_px(
            opt(cam.project_camera(v3(d))),
            px,
            1e-9,
            "reference, camera space",
        );
        assert!(norm(sub(v3(camera.camera_from_world() * dir), v3(d))) <= 1e-14);
    } else {
        let p = ray.at(t);
        assert!((p - (ray.origin + dir * t)).length() <= 1e-14 * t);
        assert_px(camera.project(p), px, 1e-9, "crate project(ray(px))");
        assert_px(
            opt(cam.project(v3(p))),
            px,
            1e-9,
            "reference project(ray(px))",
        );
    }
    // Where the inverse is well conditioned, the direction itself matches the reference.
    if cam.g_prime(s) > 1e-3 {
        let want = cam.direction_world(px).unwrap();
        let err = norm(sub(v3(dir), want));
        assert!(
            err <= 1e-11,
            "pixel {px:?}: dir {dir:?} vs reference {want:?}"
        );
    }
}

/// Checks every pixel centre of `cam` (plus random continuous positions and the image
/// corners): valid ones round-trip ([`check_round_trip`]), invalid ones (m > g(s_max)) give
/// `None`. Returns the (valid, invalid) counts.
fn check_whole_image(cam: &RefCam, seed: u64) -> (usize, usize) {
    let camera = cam.build();
    let m_max = cam.m_max();
    let mut rng = Rng(seed);
    let (mut valid, mut invalid) = (0, 0);
    let [w, h] = cam.size;
    let mut pixels: Vec<[f64; 2]> = (0..h)
        .flat_map(|j| (0..w).map(move |i| [i as f64 + 0.5, j as f64 + 0.5]))
        .collect();
    for _ in 0..5000 {
        pixels.push([rng.uniform(0.0, w as f64), rng.uniform(0.0, h as f64)]);
    }
    pixels.extend([
        [0.0, 0.0],
        [w as f64, 0.0],
        [0.0, h as f64],
        [w as f64, h as f64],
    ]);
    for px in pixels {
        let m = cam.m_of(px);
        if m > m_max * (1.0 + 1e-9) {
            let ray = camera.ray(DVec2::from_array(px));
            assert!(
                ray.is_none(),
                "pixel {px:?} (m = {m} > {m_max}) gave {ray:?}"
            );
            assert!(!camera.sees(DVec2::from_array(px)), "pixel {px:?} seen");
            invalid += 1;
        } else if m < m_max * (1.0 - 1e-9) {
            assert!(camera.sees(DVec2::from_array(px)), "pixel {px:?} not seen");
            check_round_trip(cam, &camera, px, rng.uniform(0.05, 50.0));
            valid += 1;
        }
    }
    (valid, invalid)
}

#[test]
fn round_trip_every_pixel_fisheye() {
    let (valid, invalid) = check_whole_image(&fisheye_cam(), 10);
    assert_eq!(
        invalid, 0,
        "g has no critical point and the corners are below g(pi)"
    );
    assert!(valid >= 640 * 480);
}

#[test]
fn round_trip_every_pixel_wide_fisheye_beyond_90_degrees() {
    let cam = wide_fisheye_cam();
    let (valid, invalid) = check_whole_image(&cam, 11);
    assert_eq!(invalid, 0);
    assert!(valid >= 640 * 480);
    // The corners really look backwards (alpha > pi/2, camera-space z < 0).
    let camera = cam.build();
    let d = camera.pixel_center_ray(0, 0).unwrap().direction;
    let z_cam = v3(camera.camera_from_world() * d)[2];
    assert!(z_cam < -0.5, "corner camera-space z = {z_cam}");
}

#[test]
fn round_trip_every_pixel_perspective() {
    let (valid, invalid) = check_whole_image(&perspective_cam(), 12);
    assert_eq!(invalid, 0);
    assert!(valid >= 640 * 480);
}

#[test]
fn valid_domain_fisheye_with_critical_point() {
    let cam = limited_fisheye_cam();
    let s_max = cam.s_max();
    assert!(s_max < 1.1 && s_max > 1.0, "s_max = {s_max}");
    let (valid, invalid) = check_whole_image(&cam, 13);
    assert!(
        valid > 10_000 && invalid > 10_000,
        "{valid} valid, {invalid} invalid"
    );
    check_boundary(&cam);
}

#[test]
fn valid_domain_perspective_with_critical_point() {
    let cam = limited_perspective_cam();
    // r1 = 0: g'(s) = 1 - 0.6 s^2, s_max = 1/sqrt(0.6), g(s_max) = (2/3) s_max.
    let s_max = 1.0 / 0.6f64.sqrt();
    assert!((cam.s_max() - s_max).abs() < 1e-12);
    assert!((cam.m_max() - 2.0 / 3.0 * s_max).abs() < 1e-12);
    let (valid, invalid) = check_whole_image(&cam, 14);
    assert!(
        valid > 10_000 && invalid > 10_000,
        "{valid} valid, {invalid} invalid"
    );
    check_boundary(&cam);
}

#[test]
fn valid_domain_fisheye_capped_at_pi() {
    // No critical point, but f so small that the corners are beyond g(pi): they see nothing.
    let cam = RefCam {
        f: 100.0,
        ..fisheye_cam()
    };
    assert_eq!(cam.s_max(), PI);
    let (valid, invalid) = check_whole_image(&cam, 15);
    assert!(
        valid > 10_000 && invalid > 1_000,
        "{valid} valid, {invalid} invalid"
    );
    check_boundary(&cam);
}

/// Just inside g(s_max) a pixel has a ray (that round-trips); just outside it has none.
fn check_boundary(cam: &RefCam) {
    let camera = cam.build();
    let m_max = cam.m_max();
    for k in 0..32 {
        let phi = 2.0 * PI * k as f64 / 32.0;
        let at = |m: f64| {
            [
                cam.pp[0] + cam.f * m * phi.cos(),
                cam.pp[1] + cam.f * m * phi.sin(),
            ]
        };
        let inside = at(m_max * (1.0 - 1e-6));
        let outside = at(m_max * (1.0 + 1e-6));
        check_round_trip(cam, &camera, inside, 2.0);
        assert!(
            camera.sees(DVec2::from_array(inside)),
            "{inside:?} not seen"
        );
        assert!(
            camera.ray(DVec2::from_array(outside)).is_none(),
            "just outside at {outside:?} gave a ray"
        );
        assert!(!camera.sees(DVec2::from_array(outside)), "{outside:?} seen");
    }
}

// ---------------------------------------------------------------------------------------------
// Pixel-centre convention (spec section 1)
// ---------------------------------------------------------------------------------------------

#[test]
fn pixel_center_ray_is_at_i_plus_half() {
    for cam in [
        RefCam {
            size: [64, 48],
            pp: [31.7, 24.2],
            f: 30.0,
            ..fisheye_cam()
        },
        RefCam {
            size: [64, 48],
            pp: [33.1, 22.9],
            f: 40.0,
            ..perspective_cam()
        },
    ] {
        let camera = cam.build();
        for j in 0..cam.size[1] {
            for i in 0..cam.size[0] {
                let centre = [i as f64 + 0.5, j as f64 + 0.5];
                let a = camera.pixel_center_ray(i, j).expect("valid pixel");
                let b = camera.ray(DVec2::from_array(centre)).unwrap();
                assert_eq!(a, b, "pixel ({i}, {j})");
                // The reference puts the ray's points at (i + 0.5, j + 0.5) ...
                let p = v3(a.at(3.0));
                let back = cam.project(p).unwrap();
                let d = (back[0] - centre[0]).hypot(back[1] - centre[1]);
                assert!(d <= 1e-9, "pixel ({i}, {j}): reference pixel {back:?}");
                // ... which a corner convention (i, j) or any half-pixel shift would miss by
                // at least half a pixel on each axis.
                assert!((back[0] - i as f64).abs() >= 0.5 - 1e-9);
                assert!((back[1] - j as f64).abs() >= 0.5 - 1e-9);
                // The other way round: a world point the reference places at the centre of
                // pixel (i, j) is projected there by the crate.
                let d_ref = cam.direction_world(centre).unwrap();
                let q = dv3(add(cam.c, scale(d_ref, 2.5)));
                assert_px(
                    camera.project(q),
                    centre,
                    1e-9,
                    "crate project(reference ray)",
                );
            }
        }
        // The top-left pixel's centre is not the image corner.
        let corner = camera.ray(DVec2::ZERO).unwrap().direction;
        let first = camera.pixel_center_ray(0, 0).unwrap().direction;
        assert!(corner.angle_between(first) > 1e-3);
    }
}

#[test]
fn central_pixels_are_mirror_images_about_the_axis() {
    for base in [fisheye_cam(), perspective_cam()] {
        let cam = RefCam {
            size: [640, 480],
            pp: [320.0, 240.0],
            ..base
        };
        let camera = cam.build();
        let rot = cam.rot();
        let (hw, hh) = (cam.size[0] / 2, cam.size[1] / 2);
        let cam_dir =
            |i: u32, j: u32| mat_vec(&rot, v3(camera.pixel_center_ray(i, j).unwrap().direction));
        for (p, q) in [
            ((hw - 1, hh - 1), (hw, hh)),
            ((hw - 1, hh), (hw, hh - 1)),
            ((hw - 5, hh - 3), (hw + 4, hh + 2)),
        ] {
            let (a, b) = (cam_dir(p.0, p.1), cam_dir(q.0, q.1));
            assert!(
                (a[0] + b[0]).abs() <= 1e-12 && (a[1] + b[1]).abs() <= 1e-12,
                "{p:?} {a:?} and {q:?} {b:?} are not mirrored about the axis"
            );
            assert!((a[2] - b[2]).abs() <= 1e-12);
            assert!(a[0] < 0.0 || p.0 >= hw, "left pixel looks left");
        }
        // The optical axis hits the corner shared by the four central pixels.
        let axis = add(cam.c, mat_t_vec(&rot, [0.0, 0.0, 2.0]));
        assert_px(camera.project(dv3(axis)), [320.0, 240.0], 1e-12, "axis");
        // And the four central rays average to the axis.
        let sum = [(hw - 1, hh - 1), (hw, hh), (hw - 1, hh), (hw, hh - 1)]
            .iter()
            .fold([0.0; 3], |acc, &(i, j)| add(acc, cam_dir(i, j)));
        assert!(sum[0].abs() <= 1e-12 && sum[1].abs() <= 1e-12 && sum[2] > 3.9);
    }
}

/// The renderer traces `Sensor::centre_rays` for a camera's truth passes and `Sensor::rays`
/// for its jittered samples; both compute in stages over runs of points and must give the
/// rays of `Camera::ray` bit for bit, `None` included. Over every test camera (both solver
/// paths: the wide fisheye's and the limited models' edges take the safeguarded one), runs
/// that do not start or end on a multiple of the stage length, and every row.
#[test]
fn staged_rays_are_the_single_rays_bit_for_bit() {
    use rigtrace_renderer::render::Sensor;
    for (what, cam) in all_cams() {
        let camera = cam.build();
        let (w, h) = (cam.size[0], cam.size[1]);
        let mut row = Vec::new();
        let (mut some, mut none) = (0, 0);
        let bits = |r: Option<rigtrace_renderer::camera::Ray64>| {
            r.map(|r| {
                (
                    r.origin.to_array(),
                    r.direction.to_array().map(f64::to_bits),
                )
            })
        };
        for j in 0..h {
            for (i0, i1) in [(0, w), (3, w - 5), (17, 18), (40, 40)] {
                row.clear();
                camera.centre_rays(j, i0, i1, &mut row);
                assert_eq!(row.len() as u32, i1 - i0, "{what}");
                for (i, got) in (i0..i1).zip(&row) {
                    let want = camera.pixel_center_ray(i, j);
                    assert_eq!(bits(*got), bits(want), "{what}: pixel ({i}, {j})");
                    if want.is_some() { some += 1 } else { none += 1 }
                }
            }
        }
        // And `rays` at arbitrary points, as the renderer's jittered samples use it.
        let mut rng = Rng(7);
        let points: Vec<DVec2> = (0..1000)
            .map(|_| {
                let x = rng.uniform(-2.0, w as f64 + 2.0);
                DVec2::new(x, rng.uniform(-2.0, h as f64 + 2.0))
            })
            .collect();
        row.clear();
        camera.rays(&points, &mut row);
        assert_eq!(row.len(), points.len(), "{what}");
        for (p, got) in points.iter().zip(&row) {
            assert_eq!(bits(*got), bits(camera.ray(*p)), "{what}: point {p}");
        }
        assert!(some > 0, "{what}");
        if what.starts_with("limited") {
            assert!(none > 0, "{what}: expected pixels that see nothing");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The projection's derivative
// ---------------------------------------------------------------------------------------------

/// Checks `project_with_jacobian` at `p`: its point is `project`'s, and each row agrees with
/// central differences of the reference projection (step `h` metres) to `tol` of its length.
fn check_jacobian(cam: &RefCam, camera: &Camera, p: DVec3, h: f64, tol: f64, what: &str) {
    let (q, rows) = camera
        .project_with_jacobian(p)
        .unwrap_or_else(|| panic!("{what}: {p} not projected"));
    assert_eq!(Some(q), camera.project(p), "{what}: the point is project's");
    for (k, row) in rows.iter().enumerate() {
        let mut want = [0.0; 3];
        for (axis, w) in want.iter_mut().enumerate() {
            let mut e = [0.0; 3];
            e[axis] = h;
            let plus = cam.project(add(v3(p), e)).unwrap()[k];
            let minus = cam.project(sub(v3(p), e)).unwrap()[k];
            *w = (plus - minus) / (2.0 * h);
        }
        let err = norm(sub(v3(*row), want));
        assert!(
            err <= tol * norm(want),
            "{what}: row {k} {row} against central differences {want:?}"
        );
    }
}

#[test]
fn jacobian_matches_central_differences_of_the_reference() {
    for (what, cam) in all_cams() {
        let camera = cam.build();
        let m_max = cam.m_max();
        let [w, h] = cam.size;
        let mut checked = 0;
        for j in (0..h).step_by(37) {
            for i in (0..w).step_by(41) {
                let px = [i as f64 + 0.5, j as f64 + 0.5];
                if cam.m_of(px) >= 0.99 * m_max {
                    continue;
                }
                let ray = camera.ray(DVec2::from_array(px)).unwrap();
                for t in [0.3, 2.0, 20.0] {
                    check_jacobian(&cam, &camera, ray.at(t), 1e-5 * t, 1e-6, what);
                    checked += 1;
                }
            }
        }
        assert!(checked > 200, "{what}: only {checked} points");
    }
}

#[test]
fn jacobian_on_the_optical_axis() {
    // Camera frame = world frame, so (0, 0, z) has r = 0 exactly; there du/dp = (f / z) x.
    for model in [Model::Fisheye, Model::Perspective] {
        let cam = RefCam {
            model,
            c: [0.0; 3],
            a: [0.0; 3],
            ..fisheye_cam()
        };
        let camera = cam.build();
        let (q, [du, dv]) = camera
            .project_with_jacobian(DVec3::new(0.0, 0.0, 2.5))
            .unwrap();
        assert_eq!(q, DVec2::from_array(cam.pp));
        let k = cam.f / 2.5;
        assert!(
            (du - DVec3::new(k, 0.0, 0.0)).length() <= 1e-12 * k,
            "{model:?}: {du}"
        );
        assert!(
            (dv - DVec3::new(0.0, k, 0.0)).length() <= 1e-12 * k,
            "{model:?}: {dv}"
        );
        check_jacobian(&cam, &camera, DVec3::new(0.0, 0.0, 2.5), 1e-5, 1e-6, "axis");
    }
}
