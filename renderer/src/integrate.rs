//! Shading: direct lighting with shadow rays from every light (point, directional, emissive
//! triangles, the environment), plus optional diffuse/glossy inter-reflection bounces (path
//! tracing with multiple importance sampling between light and BSDF samples), and the
//! point-sampled truth of a single ray.

use glam::{DVec3, Vec3};

use crate::bvh::{Bvh, Hit, Occluder};
use crate::camera::Ray64;
use crate::sampler::Rng;
use crate::scene::{Environment, Light, Material, Rgb, Scene};

/// Lights whose last occluder is remembered apart (see [`Integrator::occluded`]): the first
/// lights of the scene, then one slot shared by the rest, the emitter sample and the
/// environment sample.
const OCCLUDER_SLOTS: usize = 8;

thread_local! {
    static LAST_OCCLUDERS: std::cell::Cell<[Occluder; 2 * OCCLUDER_SLOTS]> =
        std::cell::Cell::new([Occluder::default(); 2 * OCCLUDER_SLOTS]);
}

/// Offset of secondary-ray origins, metres (obvhs culls nodes closer than 1e-4 anyway).
pub(crate) const RAY_EPSILON: f32 = 2e-4;

/// Emissive triangles with a CDF proportional to area times emitted luminance.
struct Emitters {
    triangles: Vec<u32>,
    cdf: Vec<f32>,
    /// Sum of area * luminance.
    total: f32,
    /// pdf (per unit area) of picking a point on triangle `i` of the scene, or 0.
    area_pdf: Vec<(u32, f32)>,
}

fn luminance(c: Rgb) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// The scene prepared for shading: BVH, emitter table, settings.
pub struct Integrator<'a> {
    scene: &'a Scene,
    bvh: &'a Bvh,
    emitters: Emitters,
    env_is_black: bool,
    /// Number of indirect bounces after the first hit (0 = direct lighting only).
    bounces: u32,
}

/// Ray counts of one evaluation, for throughput figures.
#[derive(Clone, Copy, Debug, Default)]
pub struct RayCount {
    /// Camera rays (colour samples and truth rays).
    pub primary: u64,
    /// Shadow rays.
    pub shadow: u64,
    /// Bounce rays.
    pub bounce: u64,
}

impl RayCount {
    /// All rays.
    pub fn total(&self) -> u64 {
        self.primary + self.shadow + self.bounce
    }
    /// Adds another count.
    pub fn add(&mut self, o: RayCount) {
        self.primary += o.primary;
        self.shadow += o.shadow;
        self.bounce += o.bounce;
    }
}

/// Point-sampled truth of one ray.
#[derive(Clone, Copy, Debug)]
pub struct Truth {
    /// Distance from the ray origin to the first hit, metres (+inf for no hit).
    pub distance: f64,
    /// World-space geometric normal of the surface hit, facing the ray (zero for no hit).
    pub normal: Vec3,
    /// Object id of the surface hit (0 for none).
    pub object: u32,
}

/// A shading frame and the BSDF at a surface point.
struct Bsdf {
    n: Vec3,
    albedo: Vec3,
    /// (GGX alpha, F0) of the glossy coat.
    coat: Option<(f32, f32)>,
}

fn to_v(c: Rgb) -> Vec3 {
    Vec3::from_array(c)
}

/// Orthonormal basis around unit `n` (Duff et al. 2017).
fn basis(n: Vec3) -> (Vec3, Vec3) {
    let s = 1.0f32.copysign(n.z);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x),
        Vec3::new(b, s + n.y * n.y * a, -n.y),
    )
}

/// A direction about unit `n` with density cos(theta) / pi, from two uniform numbers in [0, 1).
pub(crate) fn cosine_sample(n: Vec3, u1: f32, u2: f32) -> Vec3 {
    let r = u1.sqrt();
    let phi = std::f32::consts::TAU * u2;
    let (t, b) = basis(n);
    (t * (r * phi.cos()) + b * (r * phi.sin()) + n * (1.0 - u1).max(0.0).sqrt()).normalize()
}

impl Bsdf {
    fn spec_prob(&self) -> f32 {
        if self.coat.is_some() { 0.5 } else { 0.0 }
    }

    /// BRDF value (not times the cosine) for outgoing `wo` and incoming `wi`, both unit and
    /// pointing away from the surface.
    fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        let (ci, co) = (self.n.dot(wi), self.n.dot(wo));
        if ci <= 0.0 || co <= 0.0 {
            return Vec3::ZERO;
        }
        let mut f = self.albedo * std::f32::consts::FRAC_1_PI;
        if let Some((alpha, f0)) = self.coat {
            f *= 1.0 - f0;
            let h = (wi + wo).normalize();
            let nh = self.n.dot(h).max(0.0);
            let a2 = alpha * alpha;
            let d = a2 / (std::f32::consts::PI * (nh * nh * (a2 - 1.0) + 1.0).powi(2));
            let g1 = |c: f32| 2.0 * c / (c + (a2 + (1.0 - a2) * c * c).sqrt());
            let fr = f0 + (1.0 - f0) * (1.0 - wi.dot(h).clamp(0.0, 1.0)).powi(5);
            f += Vec3::splat(d * g1(ci) * g1(co) * fr / (4.0 * ci * co));
        }
        f
    }

    /// Solid-angle pdf of [`Bsdf::sample`] returning `wi`.
    fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        let ci = self.n.dot(wi);
        if ci <= 0.0 || self.n.dot(wo) <= 0.0 {
            return 0.0;
        }
        let ps = self.spec_prob();
        let mut pdf = (1.0 - ps) * ci * std::f32::consts::FRAC_1_PI;
        if let Some((alpha, _)) = self.coat {
            let h = (wi + wo).normalize();
            let nh = self.n.dot(h).max(0.0);
            let a2 = alpha * alpha;
            let d = a2 / (std::f32::consts::PI * (nh * nh * (a2 - 1.0) + 1.0).powi(2));
            pdf += ps * d * nh / (4.0 * wo.dot(h).abs().max(1e-8));
        }
        pdf
    }

    /// Samples an incoming direction.
    fn sample(&self, wo: Vec3, rng: &mut Rng) -> Option<Vec3> {
        let (u0, u1, u2) = (rng.next_f32(), rng.next_f32(), rng.next_f32());
        let wi = match self.coat {
            Some((alpha, _)) if u0 < self.spec_prob() => {
                let a2 = alpha * alpha;
                let cos_t = ((1.0 - u1) / (1.0 + (a2 - 1.0) * u1)).max(0.0).sqrt();
                let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
                let phi = std::f32::consts::TAU * u2;
                let (t, b) = basis(self.n);
                let h = t * (sin_t * phi.cos()) + b * (sin_t * phi.sin()) + self.n * cos_t;
                2.0 * wo.dot(h) * h - wo
            }
            _ => cosine_sample(self.n, u1, u2),
        };
        (self.n.dot(wi) > 0.0).then_some(wi)
    }
}

fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 == 0.0 { 0.0 } else { a2 / (a2 + b2) }
}

/// The surface at a hit, as the integrator needs it.
struct Surface<'s> {
    p: Vec3,
    /// Geometric normal facing the incoming ray.
    ng: Vec3,
    material: &'s Material,
    bsdf: Bsdf,
    /// Hit by a camera ray: its shadow rays run alongside those of neighbouring pixels
    /// (coherent), where those of bounce hits scatter.
    camera_hit: bool,
}

impl<'a> Integrator<'a> {
    /// Prepares shading of `scene` with `bounces` indirect bounces.
    pub fn new(scene: &'a Scene, bvh: &'a Bvh, bounces: u32) -> Self {
        let mut triangles = Vec::new();
        let mut cdf = Vec::new();
        let mut total = 0.0f32;
        for i in scene.emissive_triangles() {
            let t = &scene.triangles[i as usize];
            let area = 0.5 * (t.p[1] - t.p[0]).cross(t.p[2] - t.p[0]).length();
            let w = area * luminance(scene.materials[t.material as usize].emission);
            if w > 0.0 {
                total += w;
                triangles.push(i);
                cdf.push(total);
            }
        }
        let mut area_pdf: Vec<(u32, f32)> = triangles
            .iter()
            .map(|&i| {
                let t = &scene.triangles[i as usize];
                let w = luminance(scene.materials[t.material as usize].emission);
                (i, w / total)
            })
            .collect();
        area_pdf.sort_unstable_by_key(|e| e.0);
        let env_is_black = matches!(scene.environment, Environment::Constant(c) if c == [0.0; 3]);
        Integrator {
            scene,
            bvh,
            emitters: Emitters {
                triangles,
                cdf,
                total,
                area_pdf,
            },
            env_is_black,
            bounces,
        }
    }

    /// The truth of a ray: distance to the first hit, its normal and object.
    pub fn truth(&self, ray: &Ray64) -> (Option<Hit>, Truth) {
        match self.bvh.closest(self.scene, ray, 0.0) {
            Some(hit) => {
                let t = &self.scene.triangles[hit.triangle as usize];
                let p = t.p.map(|v| v.as_dvec3());
                let mut n = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
                if n.dot(ray.direction) > 0.0 {
                    n = -n;
                }
                (
                    Some(hit),
                    Truth {
                        distance: hit.t,
                        normal: n.as_vec3(),
                        object: t.object,
                    },
                )
            }
            None => (
                None,
                Truth {
                    distance: f64::INFINITY,
                    normal: Vec3::ZERO,
                    object: 0,
                },
            ),
        }
    }

    fn surface(&self, hit: &Hit, origin: DVec3, dir: Vec3, camera_hit: bool) -> Surface<'a> {
        let t = &self.scene.triangles[hit.triangle as usize];
        let (u, v) = (hit.u as f32, hit.v as f32);
        let w = 1.0 - u - v;
        // The hit point in f64 from the ray, so secondary rays start on the surface.
        let p = (origin + dir.as_dvec3() * hit.t).as_vec3();
        let mut ng = (t.p[1] - t.p[0]).cross(t.p[2] - t.p[0]).normalize();
        if ng.dot(dir) > 0.0 {
            ng = -ng;
        }
        let mut ns = (t.n[0] * w + t.n[1] * u + t.n[2] * v).normalize_or_zero();
        if ns == Vec3::ZERO {
            ns = ng;
        }
        if ns.dot(ng) < 0.0 {
            ns = -ns;
        }
        let uv = t.uv[0] * w + t.uv[1] * u + t.uv[2] * v;
        let material = &self.scene.materials[t.material as usize];
        let albedo = to_v(self.scene.base_color(material, p, uv));
        Surface {
            p,
            ng,
            material,
            bsdf: Bsdf {
                n: ns,
                albedo,
                coat: material.glossy.map(|g| (g.roughness.max(0.02), g.specular)),
            },
            camera_hit,
        }
    }

    /// Radiance arriving along `ray` (from the scene towards the ray origin), estimated with
    /// the random stream `rng`; `count` gets the rays traced.
    pub fn radiance(&self, ray: &Ray64, rng: &mut Rng, count: &mut RayCount) -> Rgb {
        let hit = self.bvh.closest(self.scene, ray, 0.0);
        self.radiance_from_hit(ray, hit, rng, count)
    }

    /// [`Integrator::radiance`] for a camera ray whose first hit `hit` (from
    /// [`Bvh::closest`] with tmin 0) is already known.
    pub fn radiance_from_hit(
        &self,
        ray: &Ray64,
        hit: Option<Hit>,
        rng: &mut Rng,
        count: &mut RayCount,
    ) -> Rgb {
        count.primary += 1;
        let mut hit = hit;
        let mut origin = ray.origin;
        let mut dir = ray.direction.as_vec3();
        let mut throughput = Vec3::ONE;
        let mut result = Vec3::ZERO;
        // Solid-angle pdf of the BSDF sample that produced `dir` (None for camera rays).
        let mut bsdf_pdf: Option<f32> = None;
        // Shading normal of the vertex that sampled `dir` (for the environment sampler's pdf).
        let mut prev_normal = Vec3::ZERO;
        for depth in 0..=self.bounces {
            let Some(h) = hit else {
                if !self.env_is_black {
                    let env = to_v(self.scene.environment.radiance(dir));
                    let w = match bsdf_pdf {
                        Some(pb) => power_heuristic(
                            pb,
                            prev_normal.dot(dir).max(0.0) * std::f32::consts::FRAC_1_PI,
                        ),
                        None => 1.0,
                    };
                    result += throughput * env * w;
                }
                break;
            };
            let s = self.surface(&h, origin, dir, depth == 0);
            let wo = -dir;
            // Emission seen along the ray.
            if s.material.is_emissive() {
                let e = to_v(s.material.emission);
                let w = match bsdf_pdf {
                    None => 1.0,
                    Some(pb) => {
                        let pl = self.emitter_pdf_solid(h.triangle, h.t as f32, s.ng, dir);
                        power_heuristic(pb, pl)
                    }
                };
                result += throughput * e * w;
            }
            let continues = depth < self.bounces;
            result += throughput * self.direct(&s, wo, rng, count, continues);
            if !continues {
                break;
            }
            let Some(wi) = s.bsdf.sample(wo, rng) else {
                break;
            };
            let pdf = s.bsdf.pdf(wo, wi);
            if !(pdf > 0.0) || s.ng.dot(wi) <= 0.0 {
                break;
            }
            throughput *= s.bsdf.eval(wo, wi) * s.bsdf.n.dot(wi) / pdf;
            if throughput.max_element() <= 0.0 || !throughput.is_finite() {
                break;
            }
            origin = s.p.as_dvec3();
            dir = wi;
            bsdf_pdf = Some(pdf);
            prev_normal = s.bsdf.n;
            count.bounce += 1;
            let next = Ray64 {
                origin,
                direction: dir.as_dvec3(),
            };
            hit = self.bvh.closest_scattered(self.scene, &next, RAY_EPSILON);
        }
        result.to_array()
    }

    /// Solid-angle pdf of sampling emitter triangle `tri` at distance `dist` in direction
    /// `dir`, where `ng` is its normal facing the ray.
    fn emitter_pdf_solid(&self, tri: u32, dist: f32, ng: Vec3, dir: Vec3) -> f32 {
        let Ok(k) = self.emitters.area_pdf.binary_search_by_key(&tri, |e| e.0) else {
            return 0.0;
        };
        let cos_l = ng.dot(-dir).abs();
        if cos_l <= 0.0 {
            return 0.0;
        }
        // Area pdf = (w_tri / total) / area_tri; w_tri = area * L, so pdf_area = L / total.
        self.emitters.area_pdf[k].1 * dist * dist / cos_l
    }

    /// Whether anything blocks the light arriving at `s` from direction `wi` (from infinitely
    /// far). `slot`: which light (see [`occluded`]).
    fn shadow(&self, s: &Surface, wi: Vec3, slot: usize, count: &mut RayCount) -> bool {
        count.shadow += 1;
        let o = s.p + s.ng * RAY_EPSILON;
        self.occluded(s, (o, wi), (RAY_EPSILON, f32::INFINITY), slot)
    }

    /// Whether anything blocks the segment from `s` to the light point `q`. The segment starts
    /// at the offset origin and stops a relative 1e-4 short of `q`, so that an emitter does
    /// not shadow itself.
    fn shadow_to(&self, s: &Surface, q: Vec3, slot: usize, count: &mut RayCount) -> bool {
        count.shadow += 1;
        let o = s.p + s.ng * RAY_EPSILON;
        let d = q - o;
        let len = d.length();
        len > 0.0 && self.occluded(s, (o, d / len), (RAY_EPSILON, len * (1.0 - 1e-4)), slot)
    }

    /// The shadow ray query, remembering per thread the last occluder of each light `slot`
    /// (lights beyond the first few share the last slots), separately for camera hits and
    /// bounce hits. Only a speed-up: the answer never depends on what is remembered, so the
    /// images stay the same for any thread count.
    fn occluded(&self, s: &Surface, ray: (Vec3, Vec3), range: (f32, f32), slot: usize) -> bool {
        let k = slot.min(OCCLUDER_SLOTS - 1) + if s.camera_hit { 0 } else { OCCLUDER_SLOTS };
        LAST_OCCLUDERS.with(|cell| {
            let mut last = cell.get();
            let blocked = self
                .bvh
                .occluded_remembering(ray, range, !s.camera_hit, &mut last[k]);
            cell.set(last);
            blocked
        })
    }

    /// Direct light at surface `s` towards `wo`. `mis`: whether a BSDF continuation will also
    /// be traced (then emitter and environment samples are MIS-weighted against it).
    fn direct(
        &self,
        s: &Surface,
        wo: Vec3,
        rng: &mut Rng,
        count: &mut RayCount,
        mis: bool,
    ) -> Vec3 {
        let mut sum = Vec3::ZERO;
        let n_lights = self.scene.lights.len();
        for (slot, light) in self.scene.lights.iter().enumerate() {
            let (wi, at, li) = match *light {
                Light::Point {
                    position,
                    intensity,
                } => {
                    let d = position - s.p;
                    let dist = d.length();
                    if dist <= 0.0 {
                        continue;
                    }
                    (d / dist, Some(position), to_v(intensity) / (dist * dist))
                }
                Light::Directional {
                    direction,
                    irradiance,
                } => (-direction, None, to_v(irradiance)),
            };
            let cos = s.bsdf.n.dot(wi);
            if cos <= 0.0 || s.ng.dot(wi) <= 0.0 {
                continue;
            }
            let f = s.bsdf.eval(wo, wi);
            let blocked = match at {
                Some(q) => self.shadow_to(s, q, slot, count),
                None => self.shadow(s, wi, slot, count),
            };
            if f == Vec3::ZERO || blocked {
                continue;
            }
            sum += f * li * cos;
        }
        // One sample on the emissive triangles.
        if self.emitters.total > 0.0 {
            let u = rng.next_f32() * self.emitters.total;
            let k = self
                .emitters
                .cdf
                .partition_point(|&c| c <= u)
                .min(self.emitters.cdf.len() - 1);
            let tri = &self.scene.triangles[self.emitters.triangles[k] as usize];
            let (mut b1, mut b2) = (rng.next_f32(), rng.next_f32());
            if b1 + b2 > 1.0 {
                b1 = 1.0 - b1;
                b2 = 1.0 - b2;
            }
            let q = tri.p[0] + (tri.p[1] - tri.p[0]) * b1 + (tri.p[2] - tri.p[0]) * b2;
            let d = q - s.p;
            let dist = d.length();
            if dist > 0.0 {
                let wi = d / dist;
                let nl = (tri.p[1] - tri.p[0]).cross(tri.p[2] - tri.p[0]).normalize();
                let cos = s.bsdf.n.dot(wi);
                let cos_l = nl.dot(wi).abs();
                if cos > 0.0 && s.ng.dot(wi) > 0.0 && cos_l > 0.0 {
                    let e = to_v(self.scene.materials[tri.material as usize].emission);
                    let pdf_l = luminance(e.to_array()) / self.emitters.total * dist * dist / cos_l;
                    let f = s.bsdf.eval(wo, wi);
                    if f != Vec3::ZERO && !self.shadow_to(s, q, n_lights, count) {
                        let w = if mis {
                            power_heuristic(pdf_l, s.bsdf.pdf(wo, wi))
                        } else {
                            1.0
                        };
                        sum += f * e * cos * w / pdf_l;
                    }
                }
            }
        }
        // One cosine-weighted sample of the environment.
        if !self.env_is_black {
            let wi = cosine_sample(s.bsdf.n, rng.next_f32(), rng.next_f32());
            let cos = s.bsdf.n.dot(wi);
            if cos > 0.0 && s.ng.dot(wi) > 0.0 {
                let pdf_l = cos * std::f32::consts::FRAC_1_PI;
                let f = s.bsdf.eval(wo, wi);
                if f != Vec3::ZERO && !self.shadow(s, wi, n_lights + 1, count) {
                    let w = if mis {
                        power_heuristic(pdf_l, s.bsdf.pdf(wo, wi))
                    } else {
                        1.0
                    };
                    sum += f * to_v(self.scene.environment.radiance(wi)) * cos * w / pdf_l;
                }
            }
        }
        sum
    }
}
