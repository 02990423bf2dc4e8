//! The distorted ODS panorama (sections 4, 4.1, 4.2, 4.3 and 5 of
//! `shared/spec/jump-ods-math.md`) checked against an independent f64 reference written in this
//! file straight from the spec's formulas.
//!
//! Expected values never come from the crate's own math: pixel -> angles, the ray directions and
//! both eyes' origins (with k), the pole factor k(phi) (corrected band order, smoothstep ramps),
//! the point -> (theta, phi) projection and the disparity formula are all re-implemented below.
//! The reference projection solves for k (bisection on `k - k(Phi(k))` over k in [0, 1]), not
//! for phi as the crate does, and accepts a solution only if it is self-consistent.

// `!(x > 0.0)` rejects NaN along with the out-of-range values, as in the crate.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use glam::DVec3;
use rigtrace_renderer::metadata::Coverage;
use rigtrace_renderer::panorama::{Eye, Panorama, PanoramaKind, RAMP_SHAPE, RampShape};

// ---------------------------------------------------------------------------------------------
// Small vector helpers, plain arrays
// ---------------------------------------------------------------------------------------------

type V3 = [f64; 3];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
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
fn v3(p: DVec3) -> V3 {
    [p.x, p.y, p.z]
}
fn dv(p: V3) -> DVec3 {
    DVec3::new(p[0], p[1], p[2])
}
fn max_abs_diff(a: V3, b: V3) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

/// `a - b` wrapped into (-pi, pi].
fn angle_diff(a: f64, b: f64) -> f64 {
    let mut d = (a - b) % TAU;
    if d > PI {
        d -= TAU;
    } else if d <= -PI {
        d += TAU;
    }
    d
}

/// `a - b` for horizontal pixel coordinates, wrapped into (-w/2, w/2].
fn px_diff(a: f64, b: f64, w: f64) -> f64 {
    let mut d = (a - b) % w;
    if d > w / 2.0 {
        d -= w;
    } else if d <= -w / 2.0 {
        d += w;
    }
    d
}

// ---------------------------------------------------------------------------------------------
// Deterministic PRNG (splitmix64)
// ---------------------------------------------------------------------------------------------

struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(seed)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }
    fn eye(&mut self) -> Eye {
        if self.next_u64() & 1 == 0 {
            Eye::Left
        } else {
            Eye::Right
        }
    }
    /// A unit vector, uniform on the sphere.
    fn direction(&mut self) -> V3 {
        let y = self.range(-1.0, 1.0);
        let a = self.range(0.0, TAU);
        let s = (1.0 - y * y).sqrt();
        [s * a.sin(), y, s * a.cos()]
    }
}

// ---------------------------------------------------------------------------------------------
// Coverages
// ---------------------------------------------------------------------------------------------

#[allow(clippy::too_many_arguments)]
fn coverage(
    missing_bottom: f64,
    missing_top: f64,
    mono_bottom: f64,
    mono_top: f64,
    partial_stereo_bottom: f64,
    partial_stereo_top: f64,
    missing_bottom_depth: f64,
    missing_top_depth: f64,
) -> Coverage {
    Coverage {
        missing_bottom,
        missing_top,
        missing_bottom_depth,
        missing_top_depth,
        mono_top,
        mono_bottom,
        partial_stereo_top,
        partial_stereo_bottom,
    }
}

/// missing 20/20, mono 10/10, partial 15/15: a, b, c, d = 30, 45, 135, 150.
fn banded() -> Coverage {
    coverage(20.0, 20.0, 10.0, 10.0, 15.0, 15.0, 40.0, 40.0)
}
/// Asymmetric, so that top and bottom cannot be swapped unnoticed: a, b, c, d = 17, 37, 142, 169.
fn asymmetric() -> Coverage {
    coverage(5.0, 8.0, 12.0, 3.0, 20.0, 27.0, 9.0, 11.0)
}
/// Full stereo everywhere (k = 1 except at phi = pi exactly).
fn full() -> Coverage {
    coverage(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
}
/// Zero-width ramps (steps): a = b = 30, c = d = 145.
fn steps() -> Coverage {
    coverage(10.0, 10.0, 20.0, 25.0, 0.0, 0.0, 10.0, 10.0)
}

const IPD: f64 = 0.064;
const DELTAS: [f64; 3] = [0.0, 0.03, 0.136];

fn ods(width: u32, delta: f64, c: &Coverage) -> (Panorama, Reference) {
    let pano = Panorama::new(PanoramaKind::Ods, width, IPD, delta, c).expect("valid panorama");
    (pano, Reference::new(false, width, IPD, delta, c))
}

// ---------------------------------------------------------------------------------------------
// Independent reference (spec section 4), f64
// ---------------------------------------------------------------------------------------------

/// Smoothstep, the spec's [choice] for the ramp shape (4.1): s(t) = 3 t^2 - 2 t^3.
fn smoothstep(t: f64) -> f64 {
    3.0 * t * t - 2.0 * t * t * t
}

#[derive(Clone, Copy, Debug)]
struct Reference {
    mono: bool,
    w: f64,
    r: f64,
    delta: f64,
    /// a, b, c, d of 4.1, degrees of elevation from the bottom.
    edges: [f64; 4],
}

impl Reference {
    fn new(mono: bool, width: u32, ipd: f64, delta: f64, c: &Coverage) -> Self {
        let a = c.missing_bottom + c.mono_bottom;
        let b = a + c.partial_stereo_bottom;
        let cc = 180.0 - (c.missing_top + c.mono_top + c.partial_stereo_top);
        let d = 180.0 - (c.missing_top + c.mono_top);
        Reference {
            mono,
            w: width as f64,
            r: ipd / 2.0,
            delta,
            edges: [a, b, cc, d],
        }
    }

    fn eye_height(&self) -> f64 {
        self.w / 2.0
    }

    /// theta = 2 pi x / W, phi = pi (1 - y / H).
    fn angles(&self, x: f64, y: f64) -> (f64, f64) {
        (2.0 * PI * x / self.w, PI * (1.0 - y / self.eye_height()))
    }

    /// k(phi) of 4.1 with the corrected band order; 0 everywhere for mono.
    fn k(&self, phi: f64) -> f64 {
        if self.mono {
            return 0.0;
        }
        let pd = phi * 180.0 / PI;
        let [a, b, c, d] = self.edges;
        if pd < a {
            0.0
        } else if pd < b {
            smoothstep((pd - a) / (b - a))
        } else if pd < c {
            1.0
        } else if pd < d {
            1.0 - smoothstep((pd - c) / (d - c))
        } else {
            0.0
        }
    }

    fn direction(theta: f64, phi: f64) -> V3 {
        [theta.sin() * phi.sin(), phi.cos(), theta.cos() * phi.sin()]
    }

    fn origin(&self, eye: Eye, theta: f64, phi: f64) -> V3 {
        let k = self.k(phi);
        let (r, dl) = (self.r, self.delta);
        let (s, c) = (theta.sin(), theta.cos());
        match eye {
            Eye::Left => [k * (dl * s - r * c), 0.0, k * (dl * c + r * s)],
            Eye::Right => [k * (dl * s + r * c), 0.0, k * (dl * c - r * s)],
        }
    }

    /// (origin, direction) at continuous eye-image coordinates.
    fn ray(&self, eye: Eye, x: f64, y: f64) -> (V3, V3) {
        let (theta, phi) = self.angles(x, y);
        (self.origin(eye, theta, phi), Self::direction(theta, phi))
    }

    /// Phi(k) = pi/2 - atan2(y, h), h = sqrt(rho^2 - k^2 r^2) - k delta; none where rho <= k r
    /// or h <= 0.
    fn elevation(&self, p: V3, rho: f64, k: f64) -> Option<f64> {
        let kr = k * self.r;
        if !(rho > kr) {
            return None;
        }
        let h = ((rho - kr) * (rho + kr)).sqrt() - k * self.delta;
        if !(h > 0.0) {
            return None;
        }
        Some(FRAC_PI_2 - p[1].atan2(h))
    }

    /// (phi, k solved, k(phi)) of a point: the k in [0, 1] with k = k(Phi(k)).
    /// `k - k(Phi(k))` is increasing in k, so bisect on k; undefined (h <= 0) counts as "k too
    /// large". The result must be self-consistent, else the point is seen by no ray. (Phi is
    /// not recomputed at k(phi): near the viewing circle Phi(k) is so steep that the ulp-level
    /// difference between the two k moves it by a lot.)
    fn solve(&self, p: V3) -> Option<(f64, f64, f64)> {
        if !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        let rho = p[0].hypot(p[2]);
        let f = |k: f64| self.elevation(p, rho, k).map(|phi| k - self.k(phi));
        let k = match f(0.0)? {
            f0 if f0 >= 0.0 => 0.0,
            _ => match f(1.0) {
                Some(f1) if f1 <= 0.0 => 1.0,
                _ => {
                    let (mut lo, mut hi) = (0.0f64, 1.0f64);
                    for _ in 0..2000 {
                        let mid = 0.5 * (lo + hi);
                        if mid <= lo || mid >= hi {
                            break;
                        }
                        match f(mid) {
                            Some(v) if v < 0.0 => lo = mid,
                            _ => hi = mid,
                        }
                    }
                    let flo = f(lo).map_or(f64::INFINITY, f64::abs);
                    match f(hi) {
                        Some(v) if v.abs() <= flo => hi,
                        _ => lo,
                    }
                }
            },
        };
        let phi = self.elevation(p, rho, k)?;
        let kf = self.k(phi);
        if (kf - k).abs() > 1e-9 {
            return None;
        }
        // The spec's visibility condition at the k of the ray that sees it: rho > k r, h > 0.
        self.elevation(p, rho, kf)?;
        Some((phi, k, kf))
    }

    /// (theta in [0, 2 pi), phi, k) of 4.2.
    fn project(&self, eye: Eye, p: V3) -> Option<(f64, f64, f64)> {
        let (phi, k_solved, k) = self.solve(p)?;
        let rho = p[0].hypot(p[2]);
        let base = p[0].atan2(p[2]);
        let off = (k_solved * self.r / rho).asin();
        let theta = match eye {
            Eye::Left => base + off,
            Eye::Right => base - off,
        };
        let mut theta = theta % TAU;
        if theta < 0.0 {
            theta += TAU;
        }
        if theta >= TAU {
            theta -= TAU;
        }
        Some((theta, phi, k))
    }

    /// 4.3: (W / pi) atan(k r / (k delta + t sin phi)); 0 where k = 0.
    fn disparity(&self, phi: f64, t: f64) -> f64 {
        let k = self.k(phi);
        if k == 0.0 {
            return 0.0;
        }
        (self.w / PI) * (k * self.r / (k * self.delta + t * phi.sin())).atan()
    }

    /// Whether (theta, phi, k) is a genuine projection of p: k = k(phi) (to 1e-6) and p lies on
    /// the ray (theta, phi) at a positive distance (to `miss_tol(p)` metres). Err with a
    /// description otherwise.
    fn check_genuine(&self, eye: Eye, p: V3, got: (f64, f64, f64)) -> Result<(), String> {
        let (theta, phi, k) = got;
        let kr = self.k(phi);
        if (k - kr).abs() > 1e-6 {
            return Err(format!("k = {k} but k(phi = {phi}) = {kr}"));
        }
        let o = self.origin(eye, theta, phi);
        let d = Self::direction(theta, phi);
        let t = dot(sub(p, o), d);
        let miss = norm(sub(sub(p, o), scale(d, t)));
        if !(t > 0.0) || miss > miss_tol(p) {
            return Err(format!(
                "the ray (theta {theta}, phi {phi}) from {o:?} misses the point by {miss:e} (t = {t})"
            ));
        }
        Ok(())
    }
}

/// Within this distance of the rig centre (1 cm) a point in a pole ramp, at tiny k, is almost
/// on its ray's viewing circle: Phi(k) is extremely steep and a range of phi nearly sees it.
const NEAR_CENTRE: f64 = 1e-2;

/// How far (metres) a genuine projection's ray may pass from the point: 1e-9 (1 + |p|), and
/// 10 nm near the centre (there the crate's h = sqrt(rho^2 - k^2 r^2) loses digits).
fn miss_tol(p: V3) -> f64 {
    if norm(p) < NEAR_CENTRE {
        1e-8
    } else {
        1e-9 * (1.0 + norm(p))
    }
}

/// Which band an elevation (degrees) falls in, for sampling.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Band {
    Zero,
    Ramp,
    One,
}

/// Samples an eye-image y: uniform, or inside a chosen band of k (never exactly at a pole).
fn sample_y(rng: &mut Rng, reference: &Reference, h: f64, band: Option<Band>) -> f64 {
    let [a, b, c, d] = reference.edges;
    // Degrees from the poles. Much closer, with k = 1 at a pole (the "full" coverage), the
    // projection is ill-conditioned: the point is within nanometres of the viewing circle and
    // asin(k r / rho) near 1 amplifies rounding to ~1e-9 rad.
    let eps = 1e-3;
    let phi_d = match band {
        None => return rng.range(1e-6, 1.0 - 1e-6) * h,
        Some(Band::Zero) => {
            if rng.below(2) == 0 && a > 0.0 {
                rng.range(eps, a)
            } else {
                rng.range(d.max(eps), 180.0 - eps)
            }
        }
        Some(Band::Ramp) => {
            if rng.below(2) == 0 {
                rng.range(a, b)
            } else {
                rng.range(c, d)
            }
        }
        Some(Band::One) => rng.range(b, c),
    };
    h * (1.0 - phi_d.clamp(eps, 180.0 - eps) / 180.0)
}

fn band_of(k: f64) -> Band {
    if k == 0.0 {
        Band::Zero
    } else if k == 1.0 {
        Band::One
    } else {
        Band::Ramp
    }
}

// ---------------------------------------------------------------------------------------------
// 1. Round trip pixel -> ray -> point -> projection
// ---------------------------------------------------------------------------------------------

#[test]
fn round_trip_pixel_ray_point_projection_both_eyes() {
    let mut rng = Rng::new(1);
    for width in [4096u32, 64] {
        for delta in DELTAS {
            for (name, cov) in [("banded", banded()), ("asymmetric", asymmetric())] {
                let (pano, reference) = ods(width, delta, &cov);
                let (w, h) = (width as f64, width as f64 / 2.0);
                let mut counts = [0usize; 3];
                for n in 0..600 {
                    let eye = rng.eye();
                    let (x, y) = match n % 5 {
                        // Pixel centres.
                        0 => (
                            rng.below(width as u64) as f64 + 0.5,
                            rng.below(width as u64 / 2) as f64 + 0.5,
                        ),
                        1 => (rng.range(0.0, w), sample_y(&mut rng, &reference, h, None)),
                        2 => (
                            rng.range(0.0, w),
                            sample_y(&mut rng, &reference, h, Some(Band::Zero)),
                        ),
                        3 => (
                            rng.range(0.0, w),
                            sample_y(&mut rng, &reference, h, Some(Band::Ramp)),
                        ),
                        _ => (
                            rng.range(0.0, w),
                            sample_y(&mut rng, &reference, h, Some(Band::One)),
                        ),
                    };
                    let ctx = format!("{name} W {width} delta {delta} {eye:?} ({x}, {y})");
                    let (theta, phi) = reference.angles(x, y);
                    let k = reference.k(phi);
                    counts[band_of(k) as usize] += 1;
                    let (o, d) = reference.ray(eye, x, y);

                    let ray = pano.eye_ray(eye, x, y);
                    assert!(
                        max_abs_diff(v3(ray.origin), o) <= 1e-12,
                        "{ctx}: origin {:?}, expected {o:?}",
                        ray.origin
                    );
                    assert!(
                        max_abs_diff(v3(ray.direction), d) <= 1e-12,
                        "{ctx}: direction {:?}, expected {d:?}",
                        ray.direction
                    );
                    // Section 5: depth is distance along a unit direction.
                    assert!((norm(v3(ray.direction)) - 1.0).abs() <= 1e-12, "{ctx}");

                    let ts = [rng.range(0.3, 100.0), rng.range(0.3, 100.0), 1e4];
                    for t in ts {
                        let p = add(o, scale(d, t));
                        let ctx = format!("{ctx} t {t}");
                        // The reference itself round-trips (sanity of the reference).
                        let (rt, rp, rk) = reference
                            .project(eye, p)
                            .unwrap_or_else(|| panic!("{ctx}: reference rejects its own ray"));
                        assert!(angle_diff(rt, theta).abs() <= 1e-9, "{ctx}: ref theta {rt}");
                        assert!((rp - phi).abs() <= 1e-9, "{ctx}: ref phi {rp}");
                        assert!((rk - k).abs() <= 1e-9, "{ctx}: ref k {rk}");

                        let (gt, gp, gk) = pano
                            .project_angles(eye, dv(p))
                            .unwrap_or_else(|| panic!("{ctx}: project_angles gave None"));
                        assert!(
                            (0.0..TAU).contains(&gt),
                            "{ctx}: theta {gt} not in [0, 2pi)"
                        );
                        assert!(
                            angle_diff(gt, theta).abs() <= 1e-9,
                            "{ctx}: theta {gt}, expected {theta}"
                        );
                        assert!((gp - phi).abs() <= 1e-9, "{ctx}: phi {gp}, expected {phi}");
                        assert!((gk - k).abs() <= 1e-9, "{ctx}: k {gk}, expected {k}");

                        let q = pano
                            .project(eye, dv(p))
                            .unwrap_or_else(|| panic!("{ctx}: project gave None"));
                        assert!((0.0..w).contains(&q.x), "{ctx}: x {} not in [0, W)", q.x);
                        assert!(px_diff(q.x, x, w).abs() <= 1e-6, "{ctx}: x {}", q.x);
                        assert!((q.y - y).abs() <= 1e-6, "{ctx}: y {}", q.y);
                    }
                }
                for (band, count) in ["k = 0", "ramp", "k = 1"].iter().zip(counts) {
                    assert!(
                        count >= 50,
                        "{name} W {width}: only {count} samples with {band}"
                    );
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 2. Disparity
// ---------------------------------------------------------------------------------------------

#[test]
fn disparity_matches_formula_and_theta_difference() {
    let mut rng = Rng::new(2);
    for width in [4096u32, 64] {
        for delta in DELTAS {
            for (name, cov) in [
                ("banded", banded()),
                ("asymmetric", asymmetric()),
                ("full", full()),
            ] {
                let (pano, reference) = ods(width, delta, &cov);
                let (w, h) = (width as f64, width as f64 / 2.0);
                let mut nonzero = 0;
                for n in 0..600 {
                    let band = [None, Some(Band::Zero), Some(Band::Ramp), Some(Band::One)][n % 4];
                    let x = rng.range(0.0, w);
                    let y = sample_y(&mut rng, &reference, h, band);
                    let (theta, phi) = reference.angles(x, y);
                    let k = reference.k(phi);
                    for t in [rng.range(0.3, 100.0), rng.range(0.3, 3.0), 1e4] {
                        let ctx = format!("{name} W {width} delta {delta} ({x}, {y}) t {t}");
                        let expected = reference.disparity(phi, t);
                        let got = pano.disparity(phi, t);
                        assert!(
                            (got - expected).abs() <= 1e-6,
                            "{ctx}: disparity {got}, expected {expected}"
                        );
                        if k == 0.0 {
                            assert_eq!(got, 0.0, "{ctx}: disparity where k = 0");
                            assert_eq!(expected, 0.0);
                        } else {
                            assert!(expected > 0.0, "{ctx}");
                            nonzero += 1;
                        }

                        let (o, d) = reference.ray(Eye::Left, x, y);
                        let p = dv(add(o, scale(d, t)));
                        let (tl, pl, _) = pano.project_angles(Eye::Left, p).expect("left");
                        let (tr, pr, _) = pano.project_angles(Eye::Right, p).expect("right");
                        assert!(
                            angle_diff(tl, theta).abs() <= 1e-9,
                            "{ctx}: left theta {tl}"
                        );
                        // Rectified: both eyes see the point at the same phi.
                        assert!((pl - phi).abs() <= 1e-9, "{ctx}: left phi {pl}");
                        assert!((pr - phi).abs() <= 1e-9, "{ctx}: right phi {pr}");
                        let from_thetas = angle_diff(tl, tr) * w / TAU;
                        assert!(
                            (from_thetas - expected).abs() <= 1e-6,
                            "{ctx}: theta_left - theta_right = {from_thetas} px, expected {expected}"
                        );
                    }
                }
                assert!(nonzero > 500, "{name}: too few samples with k > 0");
            }
        }
    }
    // Infinitely far: no disparity.
    let (pano, reference) = ods(4096, 0.03, &banded());
    assert_eq!(reference.disparity(FRAC_PI_2, f64::INFINITY), 0.0);
    assert_eq!(pano.disparity(FRAC_PI_2, f64::INFINITY), 0.0);
    // Mono: no disparity anywhere, and both eyes project alike.
    for delta in DELTAS {
        let mono = Panorama::new(PanoramaKind::Mono, 4096, IPD, delta, &banded()).unwrap();
        for _ in 0..500 {
            let phi = rng.range(0.0, PI);
            let t = rng.range(0.3, 100.0);
            assert_eq!(mono.disparity(phi, t), 0.0, "mono disparity at phi {phi}");
            let p = dv(scale(rng.direction(), t));
            let (tl, pl, kl) = mono.project_angles(Eye::Left, p).unwrap();
            let (tr, pr, kr) = mono.project_angles(Eye::Right, p).unwrap();
            assert_eq!((tl, pl, kl), (tr, pr, kr), "mono eyes differ at {p:?}");
            assert_eq!(kl, 0.0);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 3. Rejection and no NaN
// ---------------------------------------------------------------------------------------------

/// Checks that neither the reference nor the crate projects p; failures are collected.
fn check_rejected(
    pano: &Panorama,
    reference: &Reference,
    p: V3,
    what: &str,
    failures: &mut Vec<String>,
) {
    for eye in [Eye::Left, Eye::Right] {
        assert_eq!(
            reference.project(eye, p),
            None,
            "reference: {what} {p:?} {eye:?}"
        );
        if let Some(got) = pano.project_angles(eye, dv(p)) {
            let why = reference
                .check_genuine(eye, p, got)
                .err()
                .unwrap_or_default();
            failures.push(format!(
                "{what}: project_angles({eye:?}, {p:?}) = {got:?}, expected None: {why}"
            ));
        }
        if let Some(got) = pano.project(eye, dv(p)) {
            failures.push(format!(
                "{what}: project({eye:?}, {p:?}) = {got:?}, expected None"
            ));
        }
    }
}

#[test]
fn points_inside_the_viewing_circle_are_rejected() {
    let mut failures = Vec::new();
    for (name, cov) in [
        ("banded", banded()),
        ("asymmetric", asymmetric()),
        ("full", full()),
        ("steps", steps()),
    ] {
        let (pano, reference) = ods(4096, 0.0, &cov);
        let what = format!("{name}: inside the viewing circle");
        for p in [
            [0.01, 0.0, 0.01],
            [0.0, 0.0, 0.02],
            [0.02, 0.0, -0.02],
            [-0.031, 0.0, 0.0],
            [0.0, 0.0, 0.0],
        ] {
            check_rejected(&pano, &reference, p, &what, &mut failures);
        }
        // Slightly off the horizon the point is still inside the circle of every ray with
        // k = 1 and, with steps or no ramps at all, seen by no ray. (With smooth ramps a ray of
        // small enough k in a ramp does see it: that case is left to the random comparison.)
        if name == "full" || name == "steps" {
            for p in [[0.01, 0.001, 0.01], [0.01, -0.001, 0.01]] {
                check_rejected(&pano, &reference, p, &what, &mut failures);
            }
        }
    }
    report(failures);
}

#[test]
fn points_behind_the_ray_origins_are_rejected() {
    let r = IPD / 2.0;
    let mut failures = Vec::new();
    for delta in [0.03, 0.136] {
        let camera_circle = (r * r + delta * delta).sqrt();
        for (name, cov) in [
            ("full", full()),
            ("banded", banded()),
            ("asymmetric", asymmetric()),
            ("steps", steps()),
        ] {
            let (pano, reference) = ods(4096, delta, &cov);
            let what = format!("{name} delta {delta}: behind the origins");
            for i in 1..10 {
                let rho = r + (camera_circle - r) * i as f64 / 10.0;
                for j in 0..8 {
                    let a = TAU * j as f64 / 8.0 + 0.1;
                    let p = [rho * a.sin(), 0.0, rho * a.cos()];
                    check_rejected(&pano, &reference, p, &what, &mut failures);
                }
            }
        }
    }
    report(failures);
}

#[test]
fn non_finite_points_are_rejected() {
    let (pano, _) = ods(4096, 0.03, &banded());
    let mono = Panorama::new(PanoramaKind::Mono, 4096, IPD, 0.03, &banded()).unwrap();
    for p in [
        [f64::NAN, 0.0, 1.0],
        [0.0, f64::NAN, 1.0],
        [0.0, 0.0, f64::NAN],
        [f64::INFINITY, 0.0, 1.0],
        [0.0, f64::NEG_INFINITY, 1.0],
        [0.0, 0.0, f64::INFINITY],
        [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    ] {
        for pn in [&pano, &mono] {
            for eye in [Eye::Left, Eye::Right] {
                assert_eq!(pn.project_angles(eye, dv(p)), None, "{p:?}");
                assert_eq!(pn.project(eye, dv(p)), None, "{p:?}");
            }
        }
    }
}

/// Points anywhere off the horizon plane, at many scales, including near the poles, the origin
/// and the circles.
fn wild_points(rng: &mut Rng, n: usize) -> Vec<V3> {
    let r = IPD / 2.0;
    let mut out = vec![
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [1e-300, 1.0, 0.0],
        [0.0, 1.0, -1e-300],
        [5e-324, -1.0, 5e-324],
        [r, 1e-3, 0.0],
        // (1e150: the reference squares coordinates; the crate also handles 1e200.)
        [1e150, 1e150, 1e150],
        [1.0, 1e300, 0.0],
    ];
    for i in 0..n {
        let dir = rng.direction();
        let p = match i % 4 {
            // Log-uniform distances.
            0 => scale(dir, 10f64.powf(rng.range(-8.0, 4.0))),
            // Near the poles: tiny horizontal offset.
            1 => {
                let s = 10f64.powf(rng.range(-15.0, -3.0));
                [
                    s * dir[0],
                    dir[1].signum() * rng.range(0.01, 100.0),
                    s * dir[2],
                ]
            }
            // Near the viewing / camera circles.
            2 => {
                let rho = r * rng.range(0.5, 5.0);
                let a = rng.range(0.0, TAU);
                [rho * a.sin(), rng.range(-0.2, 0.2), rho * a.cos()]
            }
            // Scene scale.
            _ => scale(dir, rng.range(0.2, 30.0)),
        };
        out.push(p);
    }
    out
}

/// Points on the horizon plane exactly (y = +0 or -0), where Phi(k) = pi/2 jumps to -pi/2 (or
/// 3 pi/2) as h(k) crosses 0.
fn horizon_points(rng: &mut Rng, n: usize) -> Vec<V3> {
    let r = IPD / 2.0;
    let mut out = vec![
        [0.0, 0.0, 0.0],
        [0.0, -0.0, 0.0],
        [r, 0.0, 0.0],
        [0.0, 0.0, -r],
        [-1e300, 0.0, 1e300],
        [0.0, 0.0, 1.0],
        [0.0, -0.0, -1.0],
    ];
    for i in 0..n {
        let rho = match i % 2 {
            0 => 10f64.powf(rng.range(-3.0, 2.0)),
            // Between the viewing circle and the largest camera circle.
            _ => r * rng.range(0.5, 5.0),
        };
        let a = rng.range(0.0, TAU);
        let y = if rng.below(2) == 0 { 0.0 } else { -0.0 };
        out.push([rho * a.sin(), y, rho * a.cos()]);
    }
    out
}

#[test]
fn no_projection_output_is_nan() {
    let mut rng = Rng::new(3);
    let mut points = wild_points(&mut rng, 4000);
    points.extend(horizon_points(&mut rng, 1000));
    points.push([0.0, 0.0, 0.0]);
    for delta in DELTAS {
        for (name, cov) in [
            ("banded", banded()),
            ("asymmetric", asymmetric()),
            ("full", full()),
            ("steps", steps()),
        ] {
            for kind in [PanoramaKind::Ods, PanoramaKind::Mono] {
                let pano = Panorama::new(kind, 4096, IPD, delta, &cov).unwrap();
                let (w, h) = (4096.0, 2048.0);
                for &p in &points {
                    for eye in [Eye::Left, Eye::Right] {
                        let ctx = format!("{name} {kind:?} delta {delta} {eye:?} {p:?}");
                        if let Some((t, ph, k)) = pano.project_angles(eye, dv(p)) {
                            assert!((0.0..TAU).contains(&t), "{ctx}: theta {t}");
                            assert!((0.0..=PI).contains(&ph), "{ctx}: phi {ph}");
                            assert!((0.0..=1.0).contains(&k), "{ctx}: k {k}");
                        }
                        if let Some(q) = pano.project(eye, dv(p)) {
                            assert!((0.0..w).contains(&q.x), "{ctx}: x {}", q.x);
                            assert!((0.0..=h).contains(&q.y), "{ctx}: y {}", q.y);
                        }
                    }
                }
                // And the ray side: no NaN anywhere on the image, edges included.
                for _ in 0..2000 {
                    let x = rng.range(0.0, w);
                    let y = [0.0, h, rng.range(0.0, h)][rng.below(3) as usize];
                    let ray = pano.eye_ray(rng.eye(), x, y);
                    assert!(
                        ray.origin.is_finite() && ray.direction.is_finite(),
                        "({x}, {y})"
                    );
                    let t = pano.disparity(reference_phi(y, h), rng.range(0.0, 100.0));
                    assert!(t.is_finite() && t >= 0.0, "disparity at y {y}: {t}");
                }
            }
        }
    }
}

fn reference_phi(y: f64, h: f64) -> f64 {
    PI * (1.0 - y / h)
}

/// The crate's projection of random points agrees with the reference's wherever the reference
/// finds one, and is never reported where the reference finds none.
fn compare_with_reference(cov: &Coverage, name: &str, points: &[V3]) -> Vec<String> {
    let mut failures = Vec::new();
    for delta in DELTAS {
        for mono in [false, true] {
            let kind = if mono {
                PanoramaKind::Mono
            } else {
                PanoramaKind::Ods
            };
            let pano = Panorama::new(kind, 4096, IPD, delta, cov).unwrap();
            let reference = Reference::new(mono, 4096, IPD, delta, cov);
            let (mut agreed, mut ill_conditioned) = (0, 0);
            for &p in points {
                for eye in [Eye::Left, Eye::Right] {
                    let ctx = format!("{name} {kind:?} delta {delta} {eye:?} p = {p:?}");
                    let want = reference.project(eye, p);
                    if let Some(w) = want {
                        // The reference's own answers are genuine.
                        if let Err(e) = reference.check_genuine(eye, p, w) {
                            panic!("{ctx}: reference answer {w:?} is not genuine: {e}");
                        }
                    }
                    let got = pano.project_angles(eye, dv(p));
                    match (want, got) {
                        (Some((wt, wp, wk)), Some((gt, gp, gk))) => {
                            if angle_diff(gt, wt).abs() <= 1e-9
                                && (gp - wp).abs() <= 1e-9
                                && (gk - wk).abs() <= 1e-9
                            {
                                agreed += 1;
                            } else if let Err(why) = reference.check_genuine(eye, p, (gt, gp, gk)) {
                                failures.push(format!(
                                    "{ctx}: got {:?}, expected {:?}: {why}",
                                    (gt, gp, gk),
                                    (wt, wp, wk)
                                ));
                            } else if norm(p) < NEAR_CENTRE || wp.sin().abs() < 1e-9 {
                                // Ill-conditioned (see NEAR_CENTRE), or at a pole where
                                // theta is arbitrary: any genuine answer.
                                ill_conditioned += 1;
                            } else {
                                failures.push(format!(
                                    "{ctx}: got {:?}, expected {:?} (genuine but imprecise)",
                                    (gt, gp, gk),
                                    (wt, wp, wk)
                                ));
                            }
                        }
                        // Within a micrometre of the centre the crate's ray check may refuse
                        // an answer whose ray misses by more than a nanometre.
                        (Some(_), None) if norm(p) < 1e-6 => ill_conditioned += 1,
                        (Some(w), None) => {
                            failures.push(format!("{ctx}: got None, expected {w:?}"))
                        }
                        (None, Some(g)) => {
                            let why = match reference.check_genuine(eye, p, g) {
                                // Ill-conditioned at the visibility boundary (see above).
                                Ok(()) if norm(p) < NEAR_CENTRE || g.1.sin().abs() < 1e-9 => {
                                    ill_conditioned += 1;
                                    continue;
                                }
                                Ok(()) => "yet it is genuine (reference too strict?)".to_string(),
                                Err(e) => e,
                            };
                            failures.push(format!(
                                "{ctx}: got {g:?}, expected None (no ray sees it): {why}"
                            ));
                        }
                        (None, None) => {}
                    }
                }
            }
            // (With stereo up to the poles, points within ~1e-7 of the axis are seen only by
            // the k = 0 ray at the pole itself, whose theta is arbitrary: up to a fifth.)
            if agreed < points.len() / 2 || ill_conditioned > points.len() / 5 {
                failures.push(format!(
                    "{name} {kind:?} delta {delta}: {agreed} projections agreed, \
                     {ill_conditioned} only genuine (ill-conditioned)"
                ));
            }
        }
    }
    failures
}

fn report(failures: Vec<String>) {
    if !failures.is_empty() {
        let shown: Vec<_> = failures.iter().take(8).cloned().collect();
        panic!(
            "{} mismatches, first:\n{}",
            failures.len(),
            shown.join("\n")
        );
    }
}

#[test]
fn projection_of_random_points_matches_the_reference() {
    let mut failures = Vec::new();
    for (i, (name, cov)) in [("banded", banded()), ("asymmetric", asymmetric())]
        .into_iter()
        .enumerate()
    {
        let points = wild_points(&mut Rng::new(10 + i as u64), 3000);
        failures.extend(compare_with_reference(&cov, name, &points));
    }
    report(failures);
}

/// Exactly on the horizon plane (a point's Phi(k) is discontinuous there where h(k) crosses 0).
#[test]
fn projection_on_the_horizon_plane_matches_the_reference() {
    let mut failures = Vec::new();
    for (i, (name, cov)) in [
        ("banded", banded()),
        ("asymmetric", asymmetric()),
        ("full", full()),
        ("steps", steps()),
    ]
    .into_iter()
    .enumerate()
    {
        let points = horizon_points(&mut Rng::new(30 + i as u64), 2000);
        failures.extend(compare_with_reference(&cov, name, &points));
    }
    report(failures);
}

/// Full stereo up to the poles (all bands 0): k = 1 for 0 <= phi < pi, so points within r of
/// the vertical axis are inside every ray's viewing circle there.
#[test]
fn projection_with_full_stereo_to_the_poles_matches_the_reference() {
    let points = wild_points(&mut Rng::new(40), 3000);
    report(compare_with_reference(&full(), "full", &points));
}

/// Zero-width ramps: k jumps from 0 to 1 at a = b (and back at c = d), so a wedge of space
/// next to each step is seen by no ray at all.
#[test]
fn projection_with_zero_width_ramps_matches_the_reference() {
    let points = wild_points(&mut Rng::new(20), 3000);
    report(compare_with_reference(&steps(), "steps", &points));
}

// ---------------------------------------------------------------------------------------------
// 4. Wrap-around at theta = 0 / 2 pi
// ---------------------------------------------------------------------------------------------

#[test]
fn theta_wraps_around_at_plus_z() {
    // Just left of +z, theta is (or rounds to) 2 pi; x must still be below W at every width
    // (at 46, 66, 74, ... the last theta below 2 pi rounded up to x = W).
    for width in (2u32..=256).step_by(2) {
        let w = width as f64;
        let mono = Panorama::new(PanoramaKind::Mono, width, IPD, 0.0, &banded()).unwrap();
        for x in [-1e-15, -7e-16, -5e-16, -1e-16, -1e-300] {
            let q = mono.project(Eye::Left, DVec3::new(x, 0.0, 1.0)).unwrap();
            assert!(
                (0.0..w).contains(&q.x),
                "width {width}, point x {x}: image x {}",
                q.x
            );
        }
    }
    for width in [4096u32, 64, 4000, 6, 2] {
        let w = width as f64;
        let mono = Panorama::new(PanoramaKind::Mono, width, IPD, 0.0, &banded()).unwrap();
        let (t, _, _) = mono
            .project_angles(Eye::Left, DVec3::new(1e-9, 0.0, 1.0))
            .unwrap();
        assert!(
            t > 0.0 && (t - 1e-9).abs() <= 1e-15,
            "just right of +z: theta {t}"
        );
        let (t, _, _) = mono
            .project_angles(Eye::Left, DVec3::new(-1e-9, 0.0, 1.0))
            .unwrap();
        assert!(
            t < TAU && (t - (TAU - 1e-9)).abs() <= 1e-12,
            "just left of +z: theta {t}"
        );
        let q = mono
            .project(Eye::Left, DVec3::new(-1e-9, 0.0, 1.0))
            .unwrap();
        assert!(
            q.x < w && (q.x - (w - w * 1e-9 / TAU)).abs() <= 1e-9,
            "x {}",
            q.x
        );
        let q = mono.project(Eye::Left, DVec3::new(1e-9, 0.0, 1.0)).unwrap();
        assert!(
            q.x >= 0.0 && (q.x - w * 1e-9 / TAU).abs() <= 1e-9,
            "x {}",
            q.x
        );
        // Ever closer to the seam from the left: theta stays in [0, 2 pi), x in [0, W).
        let mut s = 1e-9;
        while s > 1e-320 {
            for x in [-s, s, -0.0, 0.0] {
                for eye in [Eye::Left, Eye::Right] {
                    let p = DVec3::new(x, 0.0, 1.0);
                    let (t, _, _) = mono.project_angles(eye, p).unwrap();
                    assert!((0.0..TAU).contains(&t), "W {width} x {x}: theta {t}");
                    assert!(
                        angle_diff(t, 0.0).abs() <= 2.0 * s,
                        "W {width} x {x}: theta {t}"
                    );
                    let q = mono.project(eye, p).unwrap();
                    assert!(
                        (0.0..w).contains(&q.x),
                        "W {width} x {x}: project x {}",
                        q.x
                    );
                }
            }
            s *= 0.7;
        }
    }
    // ODS straight ahead: theta_left = asin(k r / rho), theta_right = 2 pi - asin(k r / rho).
    let r = IPD / 2.0;
    for delta in DELTAS {
        for (name, cov) in [("banded", banded()), ("full", full())] {
            let (pano, reference) = ods(4096, delta, &cov);
            // Beyond the camera circle (radius sqrt(r^2 + delta^2) < 0.15).
            for dist in [0.15, 0.2, 1.0, 3.7, 100.0, 1e4] {
                let p = DVec3::new(0.0, 0.0, dist);
                let ctx = format!("{name} delta {delta} distance {dist}");
                let expected = (r / dist).asin(); // k = 1 on the horizon
                let (tl, pl, kl) = pano.project_angles(Eye::Left, p).expect("left");
                let (tr, pr, kr) = pano.project_angles(Eye::Right, p).expect("right");
                assert_eq!((kl, kr), (1.0, 1.0), "{ctx}");
                assert!((pl - FRAC_PI_2).abs() <= 1e-12 && (pr - FRAC_PI_2).abs() <= 1e-12);
                assert!(
                    tl > 0.0 && (tl - expected).abs() <= 1e-12,
                    "{ctx}: left {tl}"
                );
                assert!(
                    tr < TAU && (tr - (TAU - expected)).abs() <= 1e-12,
                    "{ctx}: right {tr}, expected {}",
                    TAU - expected
                );
                let (rl, _, _) = reference.project(Eye::Left, v3(p)).unwrap();
                assert!((rl - expected).abs() <= 1e-12);
                let q = pano.project(Eye::Right, p).unwrap();
                assert!(q.x < 4096.0 && q.x > 2048.0, "{ctx}: right x {}", q.x);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 5. k(phi)
// ---------------------------------------------------------------------------------------------

/// A phi (radians) whose conversion to degrees gives exactly `deg`, both as phi * 180 / pi and
/// as `to_degrees`, so that a band edge can be hit exactly whichever way the crate converts.
fn exact_phi(deg: f64) -> Option<f64> {
    let base = deg * PI / 180.0;
    (-8i64..=8)
        .map(|i| f64::from_bits((base.to_bits() as i64 + i) as u64))
        .find(|phi| phi * 180.0 / PI == deg && phi.to_degrees() == deg)
}

#[test]
fn pole_factor_follows_the_corrected_bands_with_smoothstep_ramps() {
    assert_eq!(
        RAMP_SHAPE,
        RampShape::Smoothstep,
        "the spec's [choice] is smoothstep"
    );
    for t in [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0] {
        assert!((RampShape::Smoothstep.eval(t) - smoothstep(t)).abs() <= 1e-15);
    }
    let mut rng = Rng::new(5);
    let mut exact_edges = 0;
    for (name, cov, edges) in [
        ("banded", banded(), [30.0, 45.0, 135.0, 150.0]),
        ("asymmetric", asymmetric(), [17.0, 37.0, 142.0, 169.0]),
        ("steps", steps(), [30.0, 30.0, 145.0, 145.0]),
        ("full", full(), [0.0, 0.0, 180.0, 180.0]),
    ] {
        let (pano, reference) = ods(4096, 0.03, &cov);
        assert_eq!(reference.edges, edges, "{name}: reference edges");
        let b = pano.bands();
        assert_eq!([b.a, b.b, b.c, b.d], edges, "{name}: bands()");
        let [a, bb, c, d] = edges;

        // Random elevations plus a dense sweep.
        let mut phis: Vec<f64> = (0..=18000).map(|i| PI * i as f64 / 18000.0).collect();
        phis.extend((0..5000).map(|_| rng.range(0.0, PI)));
        for &phi in &phis {
            let want = reference.k(phi);
            let got = pano.k(phi);
            assert!(
                (got - want).abs() <= 1e-12,
                "{name}: k({phi}) = {got}, expected {want}"
            );
            assert_eq!(b.k(phi), got, "{name}: bands().k vs Panorama::k");
        }
        // Monotonic: up to the middle of the full band, down after.
        let mid = 0.5 * (bb + c);
        let mut prev = 0.0;
        for i in 0..=9000 {
            let phi_d = 180.0 * i as f64 / 9000.0;
            let k = pano.k(phi_d.to_radians());
            if phi_d <= mid {
                assert!(k >= prev, "{name}: k decreases at {phi_d} deg");
            } else {
                assert!(k <= prev, "{name}: k increases at {phi_d} deg");
            }
            prev = k;
        }
        // Well inside each band.
        let deg = |d: f64| pano.k(d * PI / 180.0);
        if a > 0.0 {
            assert_eq!(deg(a - 1e-6), 0.0, "{name}: below a");
            assert_eq!(deg(0.5 * a), 0.0, "{name}: below a");
        }
        assert_eq!(deg(mid), 1.0, "{name}: full band");
        if d < 180.0 {
            assert_eq!(deg(d + 1e-6), 0.0, "{name}: above d");
            assert_eq!(deg(0.5 * (d + 180.0)), 0.0, "{name}: above d");
        }
        assert_eq!(deg(bb + 1e-6), 1.0, "{name}: above b");
        assert_eq!(deg(c - 1e-6), 1.0, "{name}: below c");
        if bb > a {
            // The ramp up: s(1/4) = 0.15625, s(1/2) = 1/2, s(3/4) = 0.84375.
            for (f, s) in [(0.25, 0.15625), (0.5, 0.5), (0.75, 0.84375)] {
                let got = deg(a + f * (bb - a));
                assert!((got - s).abs() <= 1e-9, "{name}: ramp up at {f}: {got}");
                let got = deg(c + f * (d - c));
                assert!(
                    (got - (1.0 - s)).abs() <= 1e-9,
                    "{name}: ramp down at {f}: {got}"
                );
            }
        } else {
            // Zero-width ramps are steps.
            assert_eq!(deg(a - 1e-9), 0.0, "{name}: step up, below");
            assert_eq!(deg(a + 1e-9), 1.0, "{name}: step up, above");
            if c < 180.0 {
                assert_eq!(deg(c - 1e-9), 1.0, "{name}: step down, below");
                assert_eq!(deg(c + 1e-9), 0.0, "{name}: step down, above");
            }
        }
        // Exactly at the edges: a <= phi_d < b is the ramp (k = s(0) = 0), b <= phi_d < c is 1,
        // c <= phi_d < d is 1 - s(0) = 1, d <= phi_d is 0; with a = b (c = d) the edge belongs
        // to the band above.
        for edge in edges {
            let Some(phi) = exact_phi(edge) else { continue };
            exact_edges += 1;
            let want = reference.k(phi);
            let spec = if edge == d || (edge == a && a < bb) {
                0.0
            } else {
                1.0
            };
            assert_eq!(want, spec, "{name}: reference at edge {edge}");
            assert_eq!(pano.k(phi), spec, "{name}: k at edge {edge} deg");
        }
        // Mono: k = 0 everywhere.
        let mono = Panorama::new(PanoramaKind::Mono, 4096, IPD, 0.03, &cov).unwrap();
        for &phi in phis.iter().step_by(7) {
            assert_eq!(mono.k(phi), 0.0);
        }
    }
    assert!(
        exact_edges >= 10,
        "only {exact_edges} band edges hit exactly"
    );
}

#[test]
fn coverage_masks_follow_the_missing_bands() {
    let (pano, _) = ods(4096, 0.0, &asymmetric());
    let b = pano.bands();
    // Colour missing below 5 deg and above 180 - 8; depth missing below 9 and above 180 - 11.
    for (deg, colour, depth) in [
        (1.0, false, false),
        (6.0, true, false),
        (10.0, true, true),
        (90.0, true, true),
        (170.0, true, false),
        (173.0, false, false),
        (179.5, false, false),
    ] {
        let phi = deg * PI / 180.0;
        assert_eq!(b.covered(phi), colour, "colour at {deg} deg");
        assert_eq!(b.depth_covered(phi), depth, "depth at {deg} deg");
    }
}

// ---------------------------------------------------------------------------------------------
// 6. Conventions
// ---------------------------------------------------------------------------------------------

#[test]
fn pixel_and_axis_conventions() {
    let r = IPD / 2.0;
    for width in [4096u32, 64] {
        let (w, h) = (width as f64, width as f64 / 2.0);
        for delta in DELTAS {
            let (pano, reference) = ods(width, delta, &banded());
            assert_eq!(pano.image_size(), (width, width), "over-under W x 2H");
            // Top-left pixel centre: theta = 2 pi 0.5 / W, phi = pi (1 - 0.5 / H): looks up.
            let ray = pano.eye_ray(Eye::Left, 0.5, 0.5);
            let (theta, phi) = (TAU * 0.5 / w, PI * (1.0 - 0.5 / h));
            let d = Reference::direction(theta, phi);
            assert!(
                max_abs_diff(v3(ray.direction), d) <= 1e-12,
                "{:?}",
                ray.direction
            );
            assert!(ray.direction.y < -0.99, "top row looks up (-y)");
            assert!((ray.direction.y - phi.cos()).abs() <= 1e-15);
            // Bottom row looks down (+y).
            let ray = pano.eye_ray(Eye::Left, 0.5, h - 0.5);
            assert!(ray.direction.y > 0.99, "bottom row looks down (+y)");
            // The horizon: x = 0 looks down +z, W/4 down +x, W/2 down -z, 3W/4 down -x.
            for (x, want) in [
                (0.0, [0.0, 0.0, 1.0]),
                (w / 4.0, [1.0, 0.0, 0.0]),
                (w / 2.0, [0.0, 0.0, -1.0]),
                (3.0 * w / 4.0, [-1.0, 0.0, 0.0]),
            ] {
                for eye in [Eye::Left, Eye::Right] {
                    let ray = pano.eye_ray(eye, x, h / 2.0);
                    assert!(
                        max_abs_diff(v3(ray.direction), want) <= 1e-15,
                        "x {x}: {:?}",
                        ray.direction
                    );
                }
            }
            // Tangent points at theta = 0 on the horizon (k = 1): left at -x, right at +x.
            let o = pano.eye_ray(Eye::Left, 0.0, h / 2.0).origin;
            assert!(
                max_abs_diff(v3(o), [-r, 0.0, delta]) <= 1e-15,
                "left origin {o:?}"
            );
            let o = pano.eye_ray(Eye::Right, 0.0, h / 2.0).origin;
            assert!(
                max_abs_diff(v3(o), [r, 0.0, delta]) <= 1e-15,
                "right origin {o:?}"
            );
            // Facing +x (theta = pi/2) the left eye sits at +z (to the left of +x).
            let o = pano.eye_ray(Eye::Left, w / 4.0, h / 2.0).origin;
            assert!(
                max_abs_diff(v3(o), [delta, 0.0, r]) <= 1e-15,
                "left origin {o:?}"
            );
            // Origins on the horizon lie on the camera circle, perpendicular offset r.
            let mut rng = Rng::new(6 + width as u64);
            for _ in 0..200 {
                let x = rng.range(0.0, w);
                let eye = rng.eye();
                let ray = pano.eye_ray(eye, x, h / 2.0);
                let rho = ray.origin.length();
                assert!((rho - (r * r + delta * delta).sqrt()).abs() <= 1e-15);
                assert_eq!(ray.origin.y, 0.0);
            }
            // Over-under: rows H..2H are the right eye, rows 0..H the left.
            for _ in 0..500 {
                let x = rng.range(0.0, w);
                let y = rng.range(0.0, 2.0 * h);
                let ray = pano.ray(x, y);
                let (eye, ey) = if y >= h {
                    (Eye::Right, y - h)
                } else {
                    (Eye::Left, y)
                };
                let (o, d) = reference.ray(eye, x, ey);
                assert!(
                    max_abs_diff(v3(ray.origin), o) <= 1e-12,
                    "ray({x}, {y}) origin"
                );
                assert!(
                    max_abs_diff(v3(ray.direction), d) <= 1e-12,
                    "ray({x}, {y}) dir"
                );
                assert_eq!(ray, pano.eye_ray(eye, x, ey), "ray({x}, {y})");
            }
            assert_eq!(pano.ray(3.5, h), pano.eye_ray(Eye::Right, 3.5, 0.0));
            assert_eq!(
                pano.ray(3.5, h - 1e-9),
                pano.eye_ray(Eye::Left, 3.5, h - 1e-9)
            );
        }
    }
    // Mono: every origin is the rig centre; the image is W x H.
    for delta in DELTAS {
        let mono = Panorama::new(PanoramaKind::Mono, 256, IPD, delta, &full()).unwrap();
        assert_eq!(mono.image_size(), (256, 128));
        let reference = Reference::new(true, 256, IPD, delta, &full());
        let mut rng = Rng::new(7);
        for _ in 0..500 {
            let (x, y) = (rng.range(0.0, 256.0), rng.range(0.0, 128.0));
            for ray in [
                mono.eye_ray(Eye::Left, x, y),
                mono.eye_ray(Eye::Right, x, y),
                mono.ray(x, y),
            ] {
                assert_eq!(ray.origin, DVec3::ZERO, "mono origin at ({x}, {y})");
                let (_, d) = reference.ray(Eye::Left, x, y);
                assert!(max_abs_diff(v3(ray.direction), d) <= 1e-12);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 7. Constructor validation
// ---------------------------------------------------------------------------------------------

#[test]
fn new_rejects_bad_parameters_naming_the_flag() {
    let cov = banded();
    for kind in [PanoramaKind::Ods, PanoramaKind::Mono] {
        for width in [0u32, 1, 3, 4095] {
            let err = Panorama::new(kind, width, IPD, 0.0, &cov).unwrap_err();
            assert!(err.contains("--width"), "width {width}: {err}");
        }
        for ipd in [-0.064, -1e-12, f64::NAN] {
            let err = Panorama::new(kind, 64, ipd, 0.0, &cov).unwrap_err();
            assert!(err.contains("--ipd"), "ipd {ipd}: {err}");
        }
        for delta in [-0.03, -1e-12, f64::NAN] {
            let err = Panorama::new(kind, 64, IPD, delta, &cov).unwrap_err();
            assert!(err.contains("--delta"), "delta {delta}: {err}");
        }
        // The valid boundary cases are accepted.
        assert!(Panorama::new(kind, 2, 0.0, 0.0, &cov).is_ok());
        assert!(Panorama::new(kind, 4096, IPD, 0.136, &cov).is_ok());
    }
}
