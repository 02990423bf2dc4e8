//! # `sweep`: depth from the images by a sphere sweep, then a stitch at that depth
//!
//! A depth-estimating stitcher that uses only the cameras' colour images (no depth truth):
//!
//! 1. **Sweep.** For each panorama pixel-centre ray `o + t d` (rig frame) it tries
//!    `candidates` distances `t`, log-spaced from `near` to `far` metres
//!    (`t_i = near (far / near)^(i / (candidates - 1))`). At each candidate point it takes every
//!    camera that images the point (inside its image and valid domain, with a non-zero edge
//!    weight) and samples a `patch x patch` luminance patch there (Rec. 709 luminance of the
//!    linear colour, bilinear). The patch lies on the plane through the point perpendicular to
//!    the ray: its samples are the points `p + t s (a e1 + b e2)` (`e1`, `e2` an orthonormal
//!    basis of that plane, `a`, `b` from `-patch/2` to `patch/2`), so every camera samples the
//!    same surface patch whatever its orientation and distortion. Each camera maps the plane
//!    through the affine approximation of its projection at the point (its exact derivative,
//!    [`Camera::project_with_jacobian`](rigtrace_renderer::camera::Camera::project_with_jacobian)). The sample spacing `s` is the larger of one panorama pixel (`2 pi / W`
//!    radians) and one camera pixel (`1 / focal length`, the coarsest camera), so that the
//!    patch neither collapses into one camera pixel at large `W` nor skips texture at small
//!    `W`. A camera whose patch leaves its image or its valid domain does not count.
//! 2. **Cost.** Photo-consistency at a candidate is the mean over every pair of cameras that see
//!    it of the sum of absolute luminance differences of their patches divided by the number
//!    of samples (SAD), each pair weighted by the product of the two cameras' edge weights
//!    ([`sampling::edge_weight`] with `margin`). A candidate seen by fewer than 2 cameras has
//!    no cost. (The cameras of a capture share one exposure, so a plain SAD is the sharpest
//!    cost; it also keeps colour: a depth where the cameras agree is a depth where the blend
//!    does not ghost.)
//! 3. **Aggregation and choice.** The costs of each candidate are smoothed along the panorama
//!    row with the triangular kernel `[1, 2, 3, 2, 1] / 9` (wrapping around, only over pixels
//!    where that candidate has a cost), which resolves flat patches from their textured
//!    neighbours. The winner (lowest cost) is refined to sub-candidate precision by a parabola
//!    through its cost and its two neighbours' (in the log-depth index), then the depth
//!    panorama gets a 3x3 median (within each eye, over finite depths, wrapping in x) that
//!    removes isolated outliers.
//! 4. **Colour.** The panorama colour is the edge-weighted blend ([`sampling::blend`]) of the
//!    cameras at the point at the chosen depth. Where no candidate was seen by 2 cameras the
//!    depth is +inf and the colour is the fixed-depth blend on the sphere of radius
//!    `fallback_depth` about the rig centre (as the `fixed-depth` stitcher).
//!
//! Occlusion is not modelled: every camera that images a candidate point is taken to see it
//! (right for convex scenes such as a room; in front of foreground objects the cost mixes in
//! cameras that see the object).
//!
//! | parameter | type | default | meaning |
//! |---|---|---|---|
//! | `near` | float | 0.3 | closest candidate distance along the ray, metres |
//! | `far` | float | 50 | farthest candidate distance along the ray, metres |
//! | `candidates` | int | 64 | number of candidate distances, log-spaced (2 to 4096) |
//! | `patch` | int | 3 | odd edge of the matching patch, samples (1 to 9) |
//! | `margin` | float | 0.1 | width of the blend falloff at image edges, fraction of the smaller image side |
//! | `fallback_depth` | float | 2 | radius of the sphere used for colour where no depth is found, metres |

use glam::{DVec2, DVec3};
use rayon::prelude::*;
use rigtrace_renderer::io::RgbImage;
use rigtrace_renderer::panorama::{Panorama, PanoramaKind};
use rigtrace_renderer::plugin::{
    CaptureView, ParamKind, ParamSpec, Params, PluginInfo, StitchInput, StitchOutput, Stitcher,
    sampling,
};

/// The plugin.
pub struct Sweep;

/// Its description.
pub static INFO: PluginInfo = PluginInfo {
    name: "sweep",
    description: "estimates depth from the images by a sphere sweep (patch SAD between cameras), then blends the cameras at that depth",
    params: &[
        ParamSpec {
            name: "near",
            kind: ParamKind::Float,
            default: "0.3",
            doc: "closest candidate distance along the ray, metres",
        },
        ParamSpec {
            name: "far",
            kind: ParamKind::Float,
            default: "50",
            doc: "farthest candidate distance along the ray, metres",
        },
        ParamSpec {
            name: "candidates",
            kind: ParamKind::Int,
            default: "64",
            doc: "number of candidate distances, log-spaced (2 to 4096)",
        },
        ParamSpec {
            name: "patch",
            kind: ParamKind::Int,
            default: "3",
            doc: "odd edge of the matching patch, samples (1 to 9)",
        },
        ParamSpec {
            name: "margin",
            kind: ParamKind::Float,
            default: "0.1",
            doc: "blend falloff at image edges, fraction of the smaller side",
        },
        ParamSpec {
            name: "fallback_depth",
            kind: ParamKind::Float,
            default: "2",
            doc: "sphere radius for colour where no depth is found, metres",
        },
    ],
};

/// The largest accepted `patch`.
pub const MAX_PATCH: i64 = 9;
/// The largest accepted `candidates`.
pub const MAX_CANDIDATES: i64 = 4096;
/// The row aggregation kernel (centre last): weights of offsets 0, ±1, ±2.
const AGGREGATION: [f32; 3] = [3.0, 2.0, 1.0];

/// Validated parameters.
#[derive(Clone, Copy, Debug)]
struct Config {
    near: f64,
    far: f64,
    candidates: usize,
    patch: usize,
    margin: f64,
    fallback_depth: f64,
}

impl Config {
    fn new(params: &Params) -> Result<Config, String> {
        let (near, far) = (params.float("near"), params.float("far"));
        let candidates = params.int("candidates");
        let patch = params.int("patch");
        let margin = params.float("margin");
        let fallback_depth = params.float("fallback_depth");
        if near <= 0.0 {
            return Err(format!(
                "near: expected a positive distance in metres, found {near}"
            ));
        }
        if far <= near {
            return Err(format!(
                "far: expected a distance beyond near ({near} m), found {far}"
            ));
        }
        if !(2..=MAX_CANDIDATES).contains(&candidates) {
            return Err(format!(
                "candidates: expected 2 to {MAX_CANDIDATES}, found {candidates}"
            ));
        }
        if !((1..=MAX_PATCH).contains(&patch) && patch % 2 == 1) {
            return Err(format!(
                "patch: expected an odd number of samples from 1 to {MAX_PATCH}, found {patch}"
            ));
        }
        if !(margin > 0.0 && margin <= 0.5) {
            return Err(format!(
                "margin: expected a fraction in (0, 0.5], found {margin}"
            ));
        }
        if fallback_depth <= 0.0 {
            return Err(format!(
                "fallback_depth: expected a positive distance in metres, found {fallback_depth}"
            ));
        }
        Ok(Config {
            near,
            far,
            candidates: candidates as usize,
            patch: patch as usize,
            margin,
            fallback_depth,
        })
    }
}

/// Distance along `o + t d` (unit d) to the sphere of radius `r` about the origin, from inside.
fn sphere_exit(o: DVec3, d: DVec3, r: f64) -> Option<f64> {
    let b = o.dot(d);
    let disc = b * b - (o.length_squared() - r * r);
    (disc >= 0.0).then(|| -b + disc.sqrt()).filter(|t| *t > 0.0)
}

/// Two unit vectors perpendicular to the unit vector `d` and to each other.
fn tangent_basis(d: DVec3) -> (DVec3, DVec3) {
    let a = DVec3::Y.cross(d);
    let e1 = if a.length_squared() > 1e-12 {
        a.normalize()
    } else {
        DVec3::X.cross(d).normalize()
    };
    (e1, d.cross(e1))
}

/// A camera image's luminance.
struct Luma {
    width: usize,
    height: usize,
    values: Vec<f32>,
}

impl Luma {
    fn new(img: &RgbImage) -> Luma {
        Luma {
            width: img.width as usize,
            height: img.height as usize,
            values: img
                .pixels
                .iter()
                .map(|c| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2])
                .collect(),
        }
    }

    /// Bilinear lookup at continuous pixel coordinates (corner convention, as
    /// [`sampling::bilinear`]), `None` outside the image.
    #[inline]
    fn at(&self, p: DVec2) -> Option<f32> {
        let (w, h) = (self.width as f64, self.height as f64);
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x < w && p.y < h) {
            return None;
        }
        let (x, y) = (
            (p.x - 0.5).clamp(0.0, w - 1.0),
            (p.y - 0.5).clamp(0.0, h - 1.0),
        );
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let v = &self.values;
        let (r0, r1) = (y0 * self.width, y1 * self.width);
        let top = v[r0 + x0] + (v[r0 + x1] - v[r0 + x0]) * fx;
        let bot = v[r1 + x0] + (v[r1 + x1] - v[r1 + x0]) * fx;
        Some(top + (bot - top) * fy)
    }
}

/// Per-worker buffers, reused from row to row.
struct Scratch {
    /// One patch per camera that sees the current candidate.
    patches: Vec<f32>,
    /// Their edge weights.
    weights: Vec<f64>,
    /// Raw costs of the row, `width x candidates` (NaN: fewer than 2 cameras).
    cost: Vec<f32>,
}

/// A cone that holds every direction (rig frame) a camera can image inside its picture: the
/// angle to the optical axis of the image corner farthest from the principal point (the
/// distortion is monotonic on its valid domain, so a point further off axis lands outside the
/// image). A cheap test that skips the full projection for cameras that cannot see a point.
#[derive(Clone, Copy, Debug)]
struct Cone {
    axis: DVec3,
    cos_limit: f64,
}

impl Cone {
    fn new(view: &CaptureView) -> Cone {
        let cam = &view.camera;
        let (w, h) = cam.size();
        let [u0, v0] = cam.intrinsics().principal_point;
        let corner = (u0.max(w as f64 - u0)).hypot(v0.max(h as f64 - v0));
        let radial = cam.radial();
        let s = radial
            .undistort(corner / cam.intrinsics().focal_length)
            .unwrap_or(radial.s_max());
        let cos = cam.projection().direction_of(s).1;
        Cone {
            axis: cam.camera_from_world().transpose() * DVec3::Z,
            // A little slack for rounding; no limit where the model gives none.
            cos_limit: if cos.is_finite() { cos - 1e-6 } else { -2.0 },
        }
    }

    /// Whether the direction `v` (any length) may be imaged.
    #[inline]
    fn may_see(&self, v: DVec3) -> bool {
        self.axis.dot(v) >= self.cos_limit * v.length()
    }
}

/// The sweep over one frame.
struct Matcher<'a> {
    views: &'a [CaptureView],
    cones: Vec<Cone>,
    luma: Vec<Luma>,
    /// Candidate distances, increasing.
    depths: Vec<f64>,
    /// Patch edge and half edge.
    patch: usize,
    half: isize,
    /// Angular spacing of patch samples, radians.
    step: f64,
    margin: f64,
}

impl<'a> Matcher<'a> {
    fn new(views: &'a [CaptureView], cfg: &Config, pano: &Panorama) -> Matcher<'a> {
        let n = cfg.candidates;
        let depths = (0..n)
            .map(|i| cfg.near * (cfg.far / cfg.near).powf(i as f64 / (n - 1) as f64))
            .collect();
        let camera_pixel = views
            .iter()
            .map(|v| 1.0 / v.camera.intrinsics().focal_length)
            .fold(0.0, f64::max);
        Matcher {
            views,
            cones: views.iter().map(Cone::new).collect(),
            luma: views.iter().map(|v| Luma::new(&v.color)).collect(),
            depths,
            patch: cfg.patch,
            half: (cfg.patch / 2) as isize,
            step: (std::f64::consts::TAU / pano.width() as f64).max(camera_pixel),
            margin: cfg.margin,
        }
    }

    fn scratch(&self, width: usize) -> Scratch {
        Scratch {
            patches: vec![0.0; self.views.len() * self.patch * self.patch],
            weights: vec![0.0; self.views.len()],
            cost: vec![f32::NAN; width * self.depths.len()],
        }
    }

    /// Samples camera `c`'s patch about rig-frame point `p` (patch axes `du`, `dv`: one sample
    /// step each) into `out`; its edge weight, or `None` where the camera does not see the
    /// whole patch.
    #[inline]
    fn sample(&self, c: usize, p: DVec3, du: DVec3, dv: DVec3, out: &mut [f32]) -> Option<f64> {
        let view = &self.views[c];
        if !self.cones[c].may_see(p - view.camera.position()) {
            return None;
        }
        let (q, [jx, jy]) = view.camera.project_with_jacobian(p)?;
        let (w, h) = view.camera.size();
        if !(q.x >= 0.0 && q.y >= 0.0 && q.x < w as f64 && q.y < h as f64 && view.camera.sees(q)) {
            return None;
        }
        let weight = sampling::edge_weight(view, q, self.margin);
        if weight <= 0.0 {
            return None;
        }
        let ja = DVec2::new(jx.dot(du), jy.dot(du));
        let jb = DVec2::new(jx.dot(dv), jy.dot(dv));
        // The valid domain is a disk about the principal point (distorted radius at most
        // m_max), so convex: with the patch's four corners in it, every sample is.
        let (ea, eb) = (ja * self.half as f64, jb * self.half as f64);
        if ![q + ea + eb, q + ea - eb, q - ea + eb, q - ea - eb]
            .into_iter()
            .all(|corner| view.camera.sees(corner))
        {
            return None;
        }
        let luma = &self.luma[c];
        let mut k = 0;
        for b in -self.half..=self.half {
            let row = q + jb * b as f64;
            for a in -self.half..=self.half {
                out[k] = luma.at(row + ja * a as f64)?;
                k += 1;
            }
        }
        Some(weight)
    }

    /// The photo-consistency cost at rig-frame point `p`: the edge-weighted mean over camera
    /// pairs of the mean absolute luminance difference of their patches; NaN where fewer than
    /// 2 cameras see it.
    fn cost(&self, p: DVec3, du: DVec3, dv: DVec3, s: &mut Scratch) -> f32 {
        let len = self.patch * self.patch;
        let mut n = 0;
        for c in 0..self.views.len() {
            let out = &mut s.patches[n * len..(n + 1) * len];
            if let Some(w) = self.sample(c, p, du, dv, out) {
                s.weights[n] = w;
                n += 1;
            }
        }
        if n < 2 {
            return f32::NAN;
        }
        let (mut sum, mut total) = (0.0f64, 0.0f64);
        for a in 0..n {
            let pa = &s.patches[a * len..(a + 1) * len];
            for b in a + 1..n {
                let pb = &s.patches[b * len..(b + 1) * len];
                let sad: f32 = pa.iter().zip(pb).map(|(x, y)| (x - y).abs()).sum();
                let w = s.weights[a] * s.weights[b];
                sum += w * sad as f64;
                total += w;
            }
        }
        (sum / (total * len as f64)) as f32
    }

    /// Sweeps row `j` of the panorama: the chosen depth of each pixel (+inf where no
    /// candidate is seen by 2 cameras), before the median.
    fn row(&self, pano: &Panorama, j: u32, s: &mut Scratch) -> Vec<f32> {
        let w = pano.image_size().0 as usize;
        let nc = self.depths.len();
        for i in 0..w {
            let ray = pano.ray(i as f64 + 0.5, j as f64 + 0.5);
            let (e1, e2) = tangent_basis(ray.direction);
            for (c, &t) in self.depths.iter().enumerate() {
                let p = ray.at(t);
                let (du, dv) = (e1 * (t * self.step), e2 * (t * self.step));
                let cost = self.cost(p, du, dv, s);
                s.cost[i * nc + c] = cost;
            }
        }
        let log_step = (self.depths[nc - 1] / self.depths[0]).ln() / (nc - 1) as f64;
        let radius = AGGREGATION.len() as isize - 1;
        (0..w)
            .map(|i| {
                // Aggregated cost of candidate c at pixel i.
                let aggregated = |c: usize| -> f32 {
                    if s.cost[i * nc + c].is_nan() {
                        return f32::NAN;
                    }
                    let (mut sum, mut total) = (0.0f32, 0.0f32);
                    for di in -radius..=radius {
                        let ii = (i as isize + di).rem_euclid(w as isize) as usize;
                        let v = s.cost[ii * nc + c];
                        if !v.is_nan() {
                            let k = AGGREGATION[di.unsigned_abs()];
                            sum += k * v;
                            total += k;
                        }
                    }
                    sum / total
                };
                let mut best: Option<(usize, f32)> = None;
                for c in 0..nc {
                    let v = aggregated(c);
                    if !v.is_nan() && best.is_none_or(|(_, b)| v < b) {
                        best = Some((c, v));
                    }
                }
                let Some((c, v)) = best else {
                    return f32::INFINITY;
                };
                let mut offset = 0.0;
                if c > 0 && c + 1 < nc {
                    let (lo, hi) = (aggregated(c - 1), aggregated(c + 1));
                    let curvature = lo - 2.0 * v + hi;
                    if curvature > 0.0 {
                        offset = (0.5 * (lo - hi) / curvature).clamp(-0.5, 0.5) as f64;
                    }
                }
                (self.depths[0] * ((c as f64 + offset) * log_step).exp()) as f32
            })
            .collect()
    }
}

/// 3x3 median of the finite depths around each pixel, within each eye and wrapping in x;
/// +inf stays +inf.
fn median3(pano: &Panorama, depth: &[f32]) -> Vec<f32> {
    let (w, h) = pano.image_size();
    let (w, h) = (w as usize, h as usize);
    let eye_rows = match pano.kind() {
        PanoramaKind::Ods => h / 2,
        PanoramaKind::Mono => h,
    };
    (0..h)
        .into_par_iter()
        .flat_map_iter(|j| {
            let eye_start = j / eye_rows * eye_rows;
            let rows = j.saturating_sub(1).max(eye_start)..(j + 2).min(eye_start + eye_rows);
            (0..w).map(move |i| {
                if !depth[j * w + i].is_finite() {
                    return f32::INFINITY;
                }
                let mut v = [0.0f32; 9];
                let mut n = 0;
                for jj in rows.clone() {
                    for di in [w - 1, 0, 1] {
                        let d = depth[jj * w + (i + di) % w];
                        if d.is_finite() {
                            v[n] = d;
                            n += 1;
                        }
                    }
                }
                let v = &mut v[..n];
                v.sort_unstable_by(f32::total_cmp);
                v[n / 2]
            })
        })
        .collect()
}

impl Stitcher for Sweep {
    fn info(&self) -> &'static PluginInfo {
        &INFO
    }

    fn needs_depth(&self) -> bool {
        false
    }

    fn stitch(&self, input: &StitchInput, params: &Params) -> Result<StitchOutput, String> {
        let cfg = Config::new(params)?;
        let pano = input.panorama;
        let (w, h) = pano.image_size();
        let matcher = Matcher::new(input.views, &cfg, pano);
        let rows: Vec<Vec<f32>> = (0..h)
            .into_par_iter()
            .map_init(
                || matcher.scratch(w as usize),
                |s, j| matcher.row(pano, j, s),
            )
            .collect();
        let depth = median3(pano, &rows.concat());
        let views = input.views;
        let pixels: Vec<[f32; 3]> = (0..h)
            .into_par_iter()
            .flat_map_iter(|j| {
                let depth = &depth;
                (0..w).map(move |i| {
                    let ray = pano.ray(i as f64 + 0.5, j as f64 + 0.5);
                    let t = depth[(j * w + i) as usize];
                    if t.is_finite() {
                        let (c, total) =
                            sampling::blend(views, ray.at(t as f64), cfg.margin, |_, _| true);
                        if total > 0.0 {
                            return c;
                        }
                    }
                    match sphere_exit(ray.origin, ray.direction, cfg.fallback_depth) {
                        Some(t) => sampling::blend(views, ray.at(t), cfg.margin, |_, _| true).0,
                        None => [0.0; 3],
                    }
                })
            })
            .collect();
        Ok(StitchOutput {
            color: RgbImage {
                width: w,
                height: h,
                pixels,
            },
            depth: Some(depth),
        })
    }
}
