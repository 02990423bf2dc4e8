//! Shading: direct lighting with shadow rays from every light (point, directional, emissive
//! triangles, the environment), plus optional diffuse/glossy inter-reflection bounces (path
//! tracing with multiple importance sampling between light and BSDF samples), and the
//! point-sampled truth of a single ray. Unlit surfaces (glTF's `KHR_materials_unlit`) show
//! their base colour to every ray and reflect nothing.

use glam::{DVec3, Vec2, Vec3};

use crate::bsdf::{Albedo, Bsdf, Coat, CoatAlbedo, CoatAlbedos, MIN_ALPHA, cosine_sample};
use crate::bvh::{Blend, Bvh, Hit, Occluder, Segment};
use crate::camera::Ray64;
use crate::sampler::Rng;
use crate::scene::{Environment, Light, Material, Rgb, Scene};

/// Lights whose last occluder is remembered apart (see [`DeferredDirect::resolve`]): the first
/// lights of the scene, then one slot shared by the rest, the emitter sample and the
/// environment sample.
const OCCLUDER_SLOTS: usize = 8;

/// Offset of secondary-ray origins, metres (obvhs culls nodes closer than 1e-4 anyway).
pub(crate) const RAY_EPSILON: f32 = 2e-4;

/// Emissive triangles with a CDF proportional to area times emitted luminance.
struct Emitters {
    triangles: Vec<u32>,
    /// Running sums of the weights, in f64: in f32 a million emitters' intervals would be
    /// off by several per cent, and one a 1e-8 of the total would never be picked.
    cdf: Vec<f64>,
    /// Sum of area * luminance.
    total: f32,
    /// pdf (per unit area) of picking a point on triangle `i` of the scene, or 0.
    area_pdf: Vec<(u32, f32)>,
}

impl Emitters {
    /// The running sums of `weights` (each > 0).
    fn cdf(weights: impl IntoIterator<Item = f32>) -> Vec<f64> {
        let mut sum = 0.0f64;
        weights
            .into_iter()
            .map(|w| {
                sum += w as f64;
                sum
            })
            .collect()
    }

    /// The emitter (its index in `triangles`) that uniform `u` in [0, 1) picks: each with
    /// probability its weight over the total.
    fn pick(&self, u: f64) -> usize {
        let total = self.cdf.last().copied().unwrap_or(0.0);
        let x = u * total;
        self.cdf
            .partition_point(|&c| c <= x)
            .min(self.cdf.len() - 1)
    }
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
    /// Per material of the scene, the directional albedo of its glossy coat, if it has one
    /// of one roughness.
    coats: Vec<Option<CoatAlbedo>>,
    /// Tables for coats whose roughness a texture sets, if the scene has any.
    textured_coats: Option<CoatAlbedos>,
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

/// The coat albedo table of each material with a glossy coat of one roughness (no texture),
/// computed once per distinct roughness.
fn coat_albedos(materials: &[Material]) -> Vec<Option<CoatAlbedo>> {
    let mut known: Vec<(f32, CoatAlbedo)> = Vec::new();
    materials
        .iter()
        .map(|m| {
            let g = m.glossy.filter(|g| g.map.is_none())?;
            let alpha = g.roughness.max(MIN_ALPHA);
            if let Some((_, t)) = known.iter().find(|(a, _)| *a == alpha) {
                return Some(t.clone());
            }
            let t = CoatAlbedo::new(alpha);
            known.push((alpha, t.clone()));
            Some(t)
        })
        .collect()
}

fn to_v(c: Rgb) -> Vec3 {
    Vec3::from_array(c)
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
    /// Texture coordinates.
    uv: Vec2,
    material: &'s Material,
    bsdf: Bsdf<'s>,
}

/// A shadow ray of a direct-light sample, and which light it goes to (its slot among the
/// remembered occluders, see [`DeferredDirect::resolve`]).
struct ShadowRay {
    segment: Segment,
    slot: usize,
}

/// A vertex of [`Integrator::radiance_batch`] whose direct light waits for its shadow rays.
struct PendingVertex {
    path: usize,
    /// The path's throughput at the vertex.
    throughput: Vec3,
    /// Its light samples (indices into the batch's samples).
    samples: std::ops::Range<usize>,
}

/// The direct light of the vertices of one step of [`Integrator::radiance_batch`], waiting
/// for their shadow rays to be traced together.
#[derive(Default)]
struct DeferredDirect {
    vertices: Vec<PendingVertex>,
    /// The vertices' light samples in order: each one's contribution, and whether it has a
    /// shadow ray.
    samples: Vec<(Vec3, bool)>,
    /// The shadow rays, in the order of the samples that have one.
    rays: Vec<Segment>,
    /// Each one's light slot, below [`OCCLUDER_SLOTS`] (the lights beyond share the last).
    slots: Vec<u8>,
    /// Their answers.
    blocked: Vec<bool>,
}

impl DeferredDirect {
    /// Traces the shadow rays and adds each vertex's unblocked samples, in order, times its
    /// throughput, to its path's result; then empties the queue.
    ///
    /// `coherent`: the vertices are camera hits in order of neighbouring pixels, so each
    /// light's shadow rays are traced in packets ([`Bvh::occluded_packets`]), each packet
    /// first testing the triangle that blocked the last blocked ray of the same light slot
    /// before it. Only a speed-up: the answers should not depend on what is remembered. And
    /// since nothing is remembered beyond these rays (one [`Integrator::radiance_batch`]
    /// call's camera hits), even a disagreement in the last bit between a remembered
    /// triangle's direct test and the box tests that lead to it could not make an image
    /// depend on the thread count. Otherwise the rays scatter and are traced with
    /// [`Bvh::occluded_batch`].
    fn resolve(
        &mut self,
        (scene, bvh): (&Scene, &Bvh),
        paths: &mut [Path],
        count: &mut RayCount,
        coherent: bool,
    ) {
        if self.vertices.is_empty() {
            return;
        }
        count.shadow += self.rays.len() as u64;
        if coherent {
            self.trace_coherent(scene, bvh);
        } else {
            bvh.occluded_batch(scene, &self.rays, &mut self.blocked);
        }
        let mut answers = self.blocked.iter();
        for v in &self.vertices {
            let mut sum = Vec3::ZERO;
            for &(c, has_ray) in &self.samples[v.samples.clone()] {
                let blocked = has_ray && *answers.next().expect("an answer per ray");
                if !blocked {
                    sum += c;
                }
            }
            paths[v.path].result += v.throughput * sum;
        }
        self.vertices.clear();
        self.samples.clear();
        self.rays.clear();
        self.slots.clear();
    }

    /// The coherent case of [`DeferredDirect::resolve`]: each light slot's rays in packets,
    /// in order, into `blocked`.
    fn trace_coherent(&mut self, scene: &Scene, bvh: &Bvh) {
        let one = self.slots[..].first().copied().unwrap_or(0);
        if self.slots.iter().all(|&s| s == one) {
            bvh.occluded_packets(
                scene,
                &self.rays,
                &mut Occluder::default(),
                &mut self.blocked,
            );
            return;
        }
        self.blocked.clear();
        self.blocked.resize(self.rays.len(), false);
        let (mut rays, mut answers) = (Vec::new(), Vec::new());
        for slot in 0..OCCLUDER_SLOTS {
            let which = || {
                self.slots
                    .iter()
                    .enumerate()
                    .filter(|e| *e.1 as usize == slot)
            };
            rays.clear();
            rays.extend(which().map(|(i, _)| self.rays[i]));
            if rays.is_empty() {
                continue;
            }
            bvh.occluded_packets(scene, &rays, &mut Occluder::default(), &mut answers);
            for ((i, _), &a) in which().zip(&answers) {
                self.blocked[i] = a;
            }
        }
    }
}

/// The paths of one [`Integrator::radiance_batch`] call, between bounces.
struct Path {
    origin: DVec3,
    dir: Vec3,
    throughput: Vec3,
    result: Vec3,
    /// Solid-angle pdf of the BSDF sample that produced `dir` (None for camera rays).
    bsdf_pdf: Option<f32>,
    /// Shading normal of the vertex that sampled `dir` (for the environment sampler's pdf).
    prev_normal: Vec3,
    hit: Option<Hit>,
}

impl<'a> Integrator<'a> {
    /// Prepares shading of `scene` with `bounces` indirect bounces.
    pub fn new(scene: &'a Scene, bvh: &'a Bvh, bounces: u32) -> Self {
        let mut triangles = Vec::new();
        let mut weights = Vec::new();
        for i in scene.emissive_triangles() {
            let t = &scene.triangles[i as usize];
            let area = 0.5 * (t.p[1] - t.p[0]).cross(t.p[2] - t.p[0]).length();
            let w = area * luminance(scene.materials[t.material as usize].emission);
            if w > 0.0 {
                triangles.push(i);
                weights.push(w);
            }
        }
        let cdf = Emitters::cdf(weights);
        let total = cdf.last().copied().unwrap_or(0.0) as f32;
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
            coats: coat_albedos(&scene.materials),
            textured_coats: scene
                .materials
                .iter()
                .any(|m| m.glossy.is_some_and(|g| g.map.is_some()))
                .then(CoatAlbedos::new),
        }
    }

    /// The truth of a ray whose first hit is `hit` ([`Integrator::first_hit`] or
    /// [`Integrator::first_hits`]): the distance to it, its normal and object.
    pub fn truth_of_hit(&self, ray: &Ray64, hit: Option<Hit>) -> Truth {
        match hit {
            Some(hit) => {
                let t = &self.scene.triangles[hit.triangle as usize];
                let p = t.p.map(|v| v.as_dvec3());
                let mut n = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
                if n.dot(ray.direction) > 0.0 {
                    n = -n;
                }
                Truth {
                    distance: hit.t,
                    normal: n.as_vec3(),
                    object: t.object,
                }
            }
            None => Truth {
                distance: f64::INFINITY,
                normal: Vec3::ZERO,
                object: 0,
            },
        }
    }

    fn surface(&self, hit: &Hit, origin: DVec3, dir: Vec3) -> Surface<'_> {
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
        let uv = t.uv[0] * w + t.uv[1] * u + t.uv[2] * v;
        let material = &self.scene.materials[t.material as usize];
        // The side is chosen by the interpolated normal; the mapped one is turned with it
        // (seen from behind, a tilt is mirrored through the surface as a whole), and left
        // out where it would face away from the ray's side of the surface or from the
        // viewer (who would see the surface black there).
        let flip = ns.dot(ng) < 0.0;
        if let Some(nm) = &material.normal_map {
            let mapped = self.scene.mapped_normal(nm, hit.triangle, ns, uv, (u, v));
            let oriented = if flip { -mapped } else { mapped };
            if oriented.dot(ng) > 0.0 && oriented.dot(dir) < 0.0 {
                ns = mapped;
            }
        }
        if flip {
            ns = -ns;
        }
        let mut albedo = to_v(self.scene.base_color(material, p, uv));
        if let Some(c) = self.scene.vertex_color(hit.triangle, u, v) {
            albedo *= to_v(c);
        }
        let coat = material.glossy.as_ref().map(|g| {
            let (alpha, metallic) = self.scene.glossy_at(g, uv);
            let alpha = alpha.max(MIN_ALPHA);
            let table = match &self.coats[t.material as usize] {
                Some(table) => Albedo::of(table),
                None => self
                    .textured_coats
                    .as_ref()
                    .expect("built for every textured coat")
                    .at(alpha),
            };
            // Metalness moves the base colour from the diffuse base into the coat, and its
            // reflectance at grazing incidence to 1. (Clamped: a scene file's colour may
            // exceed 1.)
            let (specular, f90) = self.scene.specular_at(g, uv);
            let f0 = to_v(specular)
                .lerp(albedo, metallic)
                .clamp(Vec3::ZERO, Vec3::ONE);
            albedo *= 1.0 - metallic;
            Coat {
                alpha,
                f0,
                f90: f90 + (1.0 - f90) * metallic,
                albedo: table,
            }
        });
        Surface {
            p,
            ng,
            uv,
            material,
            bsdf: Bsdf {
                n: ns,
                albedo,
                coat,
            },
        }
    }

    /// The first hit of a camera ray ([`Bvh::closest`] with tmin 0), passing semi-transparent
    /// surfaces as `blend` says ([`Blend::Sampled`] for the rays of samples, as
    /// [`Integrator::radiance_from_hit`] takes them; [`Blend::Median`] for truth rays).
    pub fn first_hit(&self, ray: &Ray64, blend: Blend) -> Option<Hit> {
        self.bvh.closest(self.scene, ray, 0.0, blend)
    }

    /// [`Integrator::first_hit`] of every ray of `rays` into `out` (cleared first), for
    /// neighbouring camera rays in order ([`Bvh::closest_packets`]: the same hits but for
    /// ties between triangles hit at the same distance).
    pub fn first_hits(&self, rays: &[Ray64], blend: Blend, out: &mut Vec<Option<Hit>>) {
        self.bvh.closest_packets(self.scene, rays, 0.0, blend, out);
    }

    /// Radiance arriving along `ray` (from the scene towards the ray origin), estimated with
    /// the random stream `rng`; `count` gets the rays traced.
    pub fn radiance(&self, ray: &Ray64, rng: &mut Rng, count: &mut RayCount) -> Rgb {
        let hit = self.first_hit(ray, Blend::Sampled);
        self.radiance_from_hit(ray, hit, rng, count)
    }

    /// [`Integrator::radiance`] for a camera ray whose first hit `hit` (from
    /// [`Bvh::closest`] with tmin 0 and [`Blend::Sampled`]) is already known.
    pub fn radiance_from_hit(
        &self,
        ray: &Ray64,
        hit: Option<Hit>,
        rng: &mut Rng,
        count: &mut RayCount,
    ) -> Rgb {
        let mut out = [[0.0; 3]];
        self.radiance_batch(&[(*ray, hit)], std::slice::from_mut(rng), &mut out, count);
        out[0]
    }

    /// [`Integrator::radiance_from_hit`] of many camera rays at once: `out[i]` gets the
    /// radiance along `rays[i].0` (whose first hit is `rays[i].1`), estimated with the random
    /// stream `rngs[i]`. Each value is the one tracing that path alone would give, bit for bit
    /// (`radiance_from_hit` is a batch of one): each path draws from its own stream in the
    /// same order, and its terms are added in the same order.
    ///
    /// The paths advance together, one vertex at a time: all are shaded, then all the shadow
    /// rays of their vertices are traced, then all their bounces, with
    /// [`Bvh::occluded_batch`] and [`Bvh::closest_batch`] (several rays in flight, so that
    /// each one's cache misses overlap the others' work). The shadow rays of camera hits are
    /// coherent and traced in packets, each packet first testing the triangle that blocked the
    /// last ray towards the same light ([`Bvh::occluded_packets`]).
    pub fn radiance_batch(
        &self,
        rays: &[(Ray64, Option<Hit>)],
        rngs: &mut [Rng],
        out: &mut [Rgb],
        count: &mut RayCount,
    ) {
        assert!(rays.len() == rngs.len() && rays.len() == out.len());
        count.primary += rays.len() as u64;
        let mut paths: Vec<Path> = rays
            .iter()
            .map(|(ray, hit)| Path {
                origin: ray.origin,
                dir: ray.direction.as_vec3(),
                throughput: Vec3::ONE,
                result: Vec3::ZERO,
                bsdf_pdf: None,
                prev_normal: Vec3::ZERO,
                hit: *hit,
            })
            .collect();
        let mut live: Vec<usize> = (0..paths.len()).collect();
        let mut next_live = Vec::with_capacity(live.len());
        let mut deferred = DeferredDirect::default();
        let mut bounce_rays = Vec::with_capacity(live.len());
        let mut bounce_hits = Vec::with_capacity(live.len());
        for depth in 0..=self.bounces {
            next_live.clear();
            bounce_rays.clear();
            for &i in &live {
                let p = &mut paths[i];
                if self.shade(p, depth, &mut rngs[i], (&mut deferred, i)) {
                    bounce_rays.push(Ray64 {
                        origin: p.origin,
                        direction: p.dir.as_dvec3(),
                    });
                    next_live.push(i);
                }
            }
            deferred.resolve((self.scene, self.bvh), &mut paths, count, depth == 0);
            if next_live.is_empty() {
                break;
            }
            count.bounce += bounce_rays.len() as u64;
            self.bvh
                .closest_batch(self.scene, &bounce_rays, RAY_EPSILON, &mut bounce_hits);
            for (&i, &h) in next_live.iter().zip(&bounce_hits) {
                paths[i].hit = h;
            }
            std::mem::swap(&mut live, &mut next_live);
        }
        for (o, p) in out.iter_mut().zip(&paths) {
            *o = p.result.to_array();
        }
    }

    /// One vertex of path `p` at `depth` (0: the camera ray's hit): adds what the
    /// environment or an emitter gives along its ray, and the direct light at its hit; then
    /// samples the BSDF for the next direction, into `p.origin` and `p.dir`. Returns whether
    /// the path goes on (a bounce ray to trace).
    ///
    /// The direct light's shadow rays are left in `queue` = (the batch's queue, `p`'s index)
    /// for [`DeferredDirect::resolve`] to trace with the rest of the batch's.
    ///
    /// Inlined into its one caller: as a call, it made the 100 k room's camera at 3 bounces
    /// take 6.7-6.9 s of CPU against 6.2-6.3 s.
    #[inline(always)]
    fn shade(
        &self,
        p: &mut Path,
        depth: u32,
        rng: &mut Rng,
        (queue, path): (&mut DeferredDirect, usize),
    ) -> bool {
        let Some(h) = p.hit else {
            if !self.env_is_black {
                let env = to_v(self.scene.environment.radiance(p.dir));
                let w = match p.bsdf_pdf {
                    Some(pb) => power_heuristic(
                        pb,
                        p.prev_normal.dot(p.dir).max(0.0) * std::f32::consts::FRAC_1_PI,
                    ),
                    None => 1.0,
                };
                p.result += p.throughput * env * w;
            }
            return false;
        };
        let s = self.surface(&h, p.origin, p.dir);
        if s.material.unlit {
            // Its base colour as radiance; it reflects nothing, and no light sample picks it.
            p.result += p.throughput * s.bsdf.albedo;
            return false;
        }
        let wo = -p.dir;
        // Emission seen along the ray.
        if s.material.is_emissive() {
            let e = to_v(self.scene.emission(s.material, s.uv));
            let w = match p.bsdf_pdf {
                None => 1.0,
                Some(pb) => {
                    let pl = self.emitter_pdf_solid(h.triangle, h.t as f32, s.ng, p.dir);
                    power_heuristic(pb, pl)
                }
            };
            p.result += p.throughput * e * w;
        }
        let continues = depth < self.bounces;
        let first = queue.samples.len();
        self.direct(&s, wo, rng, continues, |shadow, c| {
            queue.samples.push((c, shadow.is_some()));
            if let Some(r) = shadow {
                queue.rays.push(r.segment);
                queue.slots.push(r.slot.min(OCCLUDER_SLOTS - 1) as u8);
            }
        });
        queue.vertices.push(PendingVertex {
            path,
            throughput: p.throughput,
            samples: first..queue.samples.len(),
        });
        if !continues {
            return false;
        }
        let Some(wi) = s.bsdf.sample(wo, rng) else {
            return false;
        };
        let pdf = s.bsdf.pdf(wo, wi);
        if !(pdf > 0.0) || s.ng.dot(wi) <= 0.0 {
            return false;
        }
        p.throughput *= s.bsdf.eval(wo, wi) * s.bsdf.n.dot(wi) / pdf;
        if p.throughput.max_element() <= 0.0 || !p.throughput.is_finite() {
            return false;
        }
        p.origin = s.p.as_dvec3();
        p.dir = wi;
        p.bsdf_pdf = Some(pdf);
        p.prev_normal = s.bsdf.n;
        true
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

    /// The shadow ray towards the light from direction `wi` (infinitely far) for `slot`.
    fn shadow(s: &Surface, wi: Vec3, slot: usize) -> ShadowRay {
        let o = s.p + s.ng * RAY_EPSILON;
        ShadowRay {
            segment: Segment::ray(o, wi, RAY_EPSILON),
            slot,
        }
    }

    /// The shadow ray from `s` to the light point `q` for `slot`: from the offset origin to a
    /// relative 1e-4 short of `q`, so that an emitter does not shadow itself. None if `q` is
    /// the origin itself (nothing can block it).
    fn shadow_to(s: &Surface, q: Vec3, slot: usize) -> Option<ShadowRay> {
        let o = s.p + s.ng * RAY_EPSILON;
        let d = q - o;
        let len = d.length();
        (len > 0.0).then(|| ShadowRay {
            segment: Segment::new(o, d / len, RAY_EPSILON, len * (1.0 - 1e-4)),
            slot,
        })
    }

    /// The samples of direct light at surface `s` towards `wo`: `sample(shadow, c)` for each,
    /// in order, where the light adds `c` unless `shadow` (if any) is blocked. The direct
    /// light is the sum of the unblocked ones, in this order. `mis`: whether a BSDF
    /// continuation will also be traced (then emitter and environment samples are
    /// MIS-weighted against it). The random numbers it takes do not depend on the shadow rays.
    fn direct(
        &self,
        s: &Surface,
        wo: Vec3,
        rng: &mut Rng,
        mis: bool,
        mut sample: impl FnMut(Option<ShadowRay>, Vec3),
    ) {
        let n_lights = self.scene.lights.len();
        for (slot, light) in self.scene.lights.iter().enumerate() {
            let (wi, at, li) = match *light {
                Light::Point {
                    position,
                    intensity,
                    spot,
                    range,
                } => {
                    let d = position - s.p;
                    let dist = d.length();
                    if dist <= 0.0 {
                        continue;
                    }
                    let wi = d / dist;
                    let mut li = to_v(intensity) / (dist * dist);
                    if let Some(range) = range {
                        li *= crate::scene::range_window(range, dist);
                        if li == Vec3::ZERO {
                            continue;
                        }
                    }
                    if let Some(spot) = spot {
                        li *= spot.falloff(-wi);
                        if li == Vec3::ZERO {
                            continue;
                        }
                    }
                    (wi, Some(position), li)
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
            if f == Vec3::ZERO {
                continue;
            }
            let shadow = match at {
                Some(q) => Self::shadow_to(s, q, slot),
                None => Some(Self::shadow(s, wi, slot)),
            };
            sample(shadow, f * li * cos);
        }
        // One sample on the emissive triangles.
        if self.emitters.total > 0.0 {
            let k = self.emitters.pick(rng.next_f64());
            let index = self.emitters.triangles[k];
            let tri = &self.scene.triangles[index as usize];
            let (mut b1, mut b2) = (rng.next_f32(), rng.next_f32());
            if b1 + b2 > 1.0 {
                b1 = 1.0 - b1;
                b2 = 1.0 - b2;
            }
            let q = tri.p[0] + (tri.p[1] - tri.p[0]) * b1 + (tri.p[2] - tri.p[0]) * b2;
            let d = q - s.p;
            let dist = d.length();
            // A cut-away point emits nothing (camera and bounce rays pass through it), and a
            // semi-transparent one its opacity's share (the share of rays that meet it).
            let opacity = self.scene.opacity(index, b1, b2);
            if dist > 0.0 && opacity > 0.0 {
                let wi = d / dist;
                let nl = (tri.p[1] - tri.p[0]).cross(tri.p[2] - tri.p[0]).normalize();
                let cos = s.bsdf.n.dot(wi);
                let cos_l = nl.dot(wi).abs();
                if cos > 0.0 && s.ng.dot(wi) > 0.0 && cos_l > 0.0 {
                    // Picked by the material's emission, emitting its map's share of it at q.
                    let m = &self.scene.materials[tri.material as usize];
                    let uv =
                        tri.uv[0] + (tri.uv[1] - tri.uv[0]) * b1 + (tri.uv[2] - tri.uv[0]) * b2;
                    let e = to_v(self.scene.emission(m, uv)) * opacity;
                    let pdf_l = luminance(m.emission) / self.emitters.total * dist * dist / cos_l;
                    let f = s.bsdf.eval(wo, wi);
                    if f != Vec3::ZERO {
                        let w = if mis {
                            power_heuristic(pdf_l, s.bsdf.pdf(wo, wi))
                        } else {
                            1.0
                        };
                        sample(Self::shadow_to(s, q, n_lights), f * e * cos * w / pdf_l);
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
                if f != Vec3::ZERO {
                    let w = if mis {
                        power_heuristic(pdf_l, s.bsdf.pdf(wo, wi))
                    } else {
                        1.0
                    };
                    sample(
                        Some(Self::shadow(s, wi, n_lights + 1)),
                        f * to_v(self.scene.environment.radiance(wi)) * cos * w / pdf_l,
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::FRAC_1_PI;

    /// Camera rays from points about the default scene's room (two lights, an emitter, an
    /// environment, glossy and textured materials) in random directions: in batches of any
    /// size, with the batch queries interleaved and not, every path's colour is the one the
    /// path loop before batching (`one_path`) gives, bit for bit, with the same rays traced.
    #[test]
    fn batched_paths_are_the_paths_one_by_one() {
        let scene = Scene::default_scene().unwrap();
        let mut bvh = Bvh::build(&scene);
        for interleave in [false, true] {
            bvh.set_interleave(interleave);
            compare_batched_paths(&scene, &bvh);
        }
    }

    /// The emitters' intervals are their weights, for a million equal emitters (in f32 they
    /// were off by up to 25 %) and for one a 1e-9 of its neighbours (never picked in f32).
    /// An emissive panel cut away everywhere (alpha 0) lights nothing, at any bounce count:
    /// its light samples land on cut-away points, and bounce rays pass through it. With
    /// alpha 1 the same panel lights the wall.
    #[test]
    fn a_cut_away_emitter_emits_nothing() {
        use crate::scene::{AlphaMode, Cutout};
        for alpha in [0.0f32, 1.0] {
            let mut panel = Material::diffuse("panel", [0.0; 3]);
            panel.emission = [4.0; 3];
            panel.cutout = Some(Cutout {
                alpha,
                map: None,
                mode: AlphaMode::Mask { cutoff: 0.5 },
            });
            let scene = crate::bvh::fixtures::wall_and_quad(panel, 0.5);
            let bvh = Bvh::build(&scene);
            // From beside the panel, at the wall.
            let ray = Ray64 {
                origin: DVec3::new(-0.6, 0.0, 0.0),
                direction: DVec3::Z,
            };
            for bounces in [0, 2] {
                let integ = Integrator::new(&scene, &bvh, bounces);
                let mut sum = 0.0;
                for k in 0..64 {
                    let mut rng = Rng::new(0, 0, k, 0);
                    sum += integ.radiance(&ray, &mut rng, &mut RayCount::default())[0];
                }
                if alpha == 0.0 {
                    assert_eq!(sum, 0.0, "bounces {bounces}");
                } else {
                    assert!(sum > 1.0, "bounces {bounces}: {sum}");
                }
            }
        }
    }

    /// A semi-transparent emissive panel (BLEND, alpha 0.25, emission 4) lights the wall as
    /// an opaque one of emission 1 does: the same estimate exactly with light samples alone
    /// (each weighted by the opacity, from the same random numbers), and with bounces the
    /// same on average. There the two renders differ only where a bounce heads for the panel
    /// (which the blended one meets in a quarter of the cases, with four times the light),
    /// so the paired differences have mean zero; without the blend's draws the bounces would
    /// see the opaque panel's light four times over, or none of it.
    #[test]
    fn a_blended_emitter_lights_by_its_opacity() {
        use crate::scene::{AlphaMode, Cutout};
        let panel = |blend: bool| {
            let mut m = Material::diffuse("panel", [0.0; 3]);
            m.emission = [if blend { 4.0 } else { 1.0 }; 3];
            m.cutout = blend.then_some(Cutout {
                alpha: 0.25,
                map: None,
                mode: AlphaMode::Blend,
            });
            crate::bvh::fixtures::wall_and_quad(m, 0.5)
        };
        let (blended, opaque) = (panel(true), panel(false));
        let (bvh_b, bvh_o) = (Bvh::build(&blended), Bvh::build(&opaque));
        let ray = Ray64 {
            origin: DVec3::new(-0.6, 0.0, 0.0),
            direction: DVec3::Z,
        };
        for (bounces, n) in [(0, 64), (2, 20_000)] {
            let render = |scene: &Scene, bvh: &Bvh| -> Vec<f64> {
                let integ = Integrator::new(scene, bvh, bounces);
                (0..n)
                    .map(|k| {
                        let mut rng = Rng::new(0, 0, k, 0);
                        integ.radiance(&ray, &mut rng, &mut RayCount::default())[0] as f64
                    })
                    .collect()
            };
            let (vb, vo) = (render(&blended, &bvh_b), render(&opaque, &bvh_o));
            let mean_o = vo.iter().sum::<f64>() / n as f64;
            assert!(mean_o > 0.01, "the panel lights the wall: {mean_o}");
            if bounces == 0 {
                for (k, (b, o)) in vb.iter().zip(&vo).enumerate() {
                    assert!((b - o).abs() <= 1e-6 * o, "sample {k}: {b} vs {o}");
                }
                continue;
            }
            let d: Vec<f64> = vb.iter().zip(&vo).map(|(b, o)| b - o).collect();
            let differing = d.iter().filter(|x| x.abs() > 1e-6 * mean_o).count();
            assert!(
                differing > n as usize / 20,
                "{differing} bounces towards the panel"
            );
            let mean = d.iter().sum::<f64>() / n as f64;
            let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let se = (var / n as f64).sqrt();
            // The bounces' share of the light, as the opaque render has it: the part of each
            // differing sample that the blended one lacks where it passes the panel.
            let share: f64 = vb
                .iter()
                .zip(&vo)
                .filter(|(b, o)| *b < *o)
                .map(|(b, o)| o - b)
                .sum::<f64>()
                / n as f64;
            assert!(
                se < share / 4.0,
                "too noisy to tell: se {se}, bounce light {share}"
            );
            assert!(mean.abs() < 4.0 * se, "mean difference {mean} (se {se})");
        }
    }

    /// A Lambertian quad at z = 1, seen from the origin (x right, y down, the image unmirrored:
    /// u along +x, v along +y), under a normal map of one texel, lit by a directional light:
    /// the radiance is albedo / pi * E * cos against the normal the glTF convention gives
    /// (tangent x along +x, y, the image's up, along -y, z towards the viewer, -z), written
    /// out here from the map's texel. With u running the other way the tangent x is -x; with
    /// the map's coordinates turned a quarter (u' = v, v' = -u) its x runs along +y and its up
    /// along +x; seen from behind, the whole normal turns. A normal that would face away from
    /// the surface's side or from an oblique viewer, and a triangle without a uv frame, keep
    /// the interpolated normal. With vertex tangents (glTF's `TANGENT`) the frame is theirs,
    /// the bitangent n x t * w, unless the map's transform turns the texture.
    #[test]
    fn a_normal_map_tilts_the_shading_normal_by_the_gltf_convention() {
        use crate::scene::{NormalMap, TextureMap, Triangle, UvTransform, Wrap};
        use glam::Vec4;
        #[derive(Clone, Copy, PartialEq)]
        enum Uv {
            Plain,
            Mirrored,
            Turned,
            Degenerate,
        }
        #[derive(Clone, Copy, PartialEq)]
        enum View {
            Front,
            Behind,
            /// From the left (-x), 72 degrees from the normal.
            Oblique,
        }
        use View::*;
        let (s, c) = 30f32.to_radians().sin_cos();
        let (s60, c60) = 60f32.to_radians().sin_cos();
        let front = |x: f32, y: f32, z: f32| Vec3::new(x, -y, -z).normalize();
        struct Case {
            /// The map's tangent-space normal.
            m: Vec3,
            scale: f32,
            uv: Uv,
            view: View,
            /// The shading normal, world.
            want: Vec3,
            /// The vertex tangent of every corner, if any.
            tangent: Option<Vec4>,
        }
        let case = |m: Vec3, scale: f32, uv: Uv, view: View, want: Vec3| Case {
            m,
            scale,
            uv,
            view,
            want,
            tangent: None,
        };
        // With vertex tangents (x, y, z, w): the frame is the tangent made orthogonal to the
        // normal (-z) and n x tangent * w.
        let given = |tangent: [f32; 4], m: Vec3, uv: Uv, view: View, want: Vec3| Case {
            tangent: Some(Vec4::from_array(tangent)),
            ..case(m, 1.0, uv, view, want)
        };
        let cases = [
            case(Vec3::Z, 1.0, Uv::Plain, Front, Vec3::NEG_Z),
            case(
                Vec3::new(s, 0.0, c),
                1.0,
                Uv::Plain,
                Front,
                front(s, 0.0, c),
            ),
            case(
                Vec3::new(0.0, s, c),
                1.0,
                Uv::Plain,
                Front,
                front(0.0, s, c),
            ),
            case(
                Vec3::new(-s, 0.0, c),
                1.0,
                Uv::Plain,
                Front,
                front(-s, 0.0, c),
            ),
            case(
                Vec3::new(s, s, c),
                0.5,
                Uv::Plain,
                Front,
                front(s / 2.0, s / 2.0, c),
            ),
            case(
                Vec3::new(s, 0.0, c),
                1.0,
                Uv::Mirrored,
                Front,
                front(-s, 0.0, c),
            ),
            case(
                Vec3::new(s, 0.0, c),
                1.0,
                Uv::Turned,
                Front,
                Vec3::new(0.0, s, -c),
            ),
            case(
                Vec3::new(0.0, s, c),
                1.0,
                Uv::Turned,
                Front,
                Vec3::new(s, 0.0, -c),
            ),
            case(Vec3::new(s, s, c), 1.0, Uv::Plain, Behind, -front(s, s, c)),
            case(Vec3::new(c, 0.0, -s), 1.0, Uv::Plain, Front, Vec3::NEG_Z),
            case(
                Vec3::new(s, 0.0, c),
                1.0,
                Uv::Degenerate,
                Front,
                Vec3::NEG_Z,
            ),
            // Tilted away from the viewer on the left ((0.87, 0, -0.5) . wo < 0): not kept.
            case(
                Vec3::new(s60, 0.0, c60),
                1.0,
                Uv::Plain,
                Oblique,
                Vec3::NEG_Z,
            ),
            // Tilted towards them: kept.
            case(
                Vec3::new(-s, 0.0, c),
                1.0,
                Uv::Plain,
                Oblique,
                front(-s, 0.0, c),
            ),
            // Tangent +y: the bitangent -z x y = +x.
            given(
                [0.0, 1.0, 0.0, 1.0],
                Vec3::new(s, 0.0, c),
                Uv::Plain,
                Front,
                Vec3::new(0.0, s, -c),
            ),
            given(
                [0.0, 1.0, 0.0, 1.0],
                Vec3::new(0.0, s, c),
                Uv::Plain,
                Front,
                Vec3::new(s, 0.0, -c),
            ),
            // Tangent +x, left-handed: the bitangent -(-z x x) = +y.
            given(
                [1.0, 0.0, 0.0, -1.0],
                Vec3::new(0.0, s, c),
                Uv::Plain,
                Front,
                Vec3::new(0.0, s, -c),
            ),
            // Not unit, partly along the normal: made orthogonal to it.
            given(
                [2.0, 0.0, -2.0, 1.0],
                Vec3::new(s, 0.0, c),
                Uv::Plain,
                Front,
                front(s, 0.0, c),
            ),
            // Zero: the triangle's own frame.
            given(
                [0.0, 0.0, 0.0, 1.0],
                Vec3::new(s, 0.0, c),
                Uv::Plain,
                Front,
                front(s, 0.0, c),
            ),
            // A map turned by its transform: the triangle's own (turned) frame, not the tangents.
            given(
                [1.0, 0.0, 0.0, -1.0],
                Vec3::new(s, 0.0, c),
                Uv::Turned,
                Front,
                Vec3::new(0.0, s, -c),
            ),
            // From behind, the whole mapped normal turns.
            given(
                [0.0, 1.0, 0.0, 1.0],
                Vec3::new(s, s, c),
                Uv::Plain,
                Behind,
                -Vec3::new(s, s, -c).normalize(),
            ),
        ];
        for (
            k,
            Case {
                m,
                scale,
                uv,
                view,
                want,
                tangent,
            },
        ) in cases.into_iter().enumerate()
        {
            let mut scene = Scene::empty("<a normal-mapped quad>");
            scene.textures.push(crate::io::RgbImage {
                width: 1,
                height: 1,
                pixels: vec![((m.normalize() + 1.0) / 2.0).to_array()],
            });
            let mut map = TextureMap::new(0, [Wrap::Clamp; 2]);
            if uv == Uv::Turned {
                map.uv = Some(UvTransform {
                    offset: Vec2::ZERO,
                    rotation: std::f32::consts::FRAC_PI_2,
                    scale: Vec2::ONE,
                });
            }
            let mut bumpy = Material::diffuse("bumpy", [0.5; 3]);
            bumpy.normal_map = Some(NormalMap { map, scale });
            let material = scene.add_material(bumpy);
            let object = scene.add_object("quad");
            let p = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .map(|(x, y)| Vec3::new(x, y, 1.0));
            let coords = p.map(|q| match uv {
                Uv::Mirrored => Vec2::new((1.0 - q.x) / 2.0, (q.y + 1.0) / 2.0),
                Uv::Degenerate => Vec2::splat(0.5),
                _ => Vec2::new((q.x + 1.0) / 2.0, (q.y + 1.0) / 2.0),
            });
            let tri = |i: [usize; 3]| Triangle {
                p: i.map(|i| p[i]),
                n: [Vec3::NEG_Z; 3],
                uv: i.map(|i| coords[i]),
                material,
                object,
            };
            let corners = crate::scene::Corners {
                tangents: tangent.map(|t| [t; 3]),
                ..Default::default()
            };
            let tris = [(tri([0, 1, 2]), corners), (tri([0, 2, 3]), corners)];
            scene
                .add_local_triangles_with(tris, glam::Mat4::IDENTITY)
                .unwrap();
            // Towards the light: from the viewer's side, up and to the right.
            let side = if view == Behind { 1.0 } else { -1.0 };
            let l = Vec3::new(0.3, -0.5, side).normalize();
            scene.lights.push(Light::Directional {
                direction: -l,
                irradiance: [2.0; 3],
            });
            let bvh = Bvh::build(&scene);
            let integ = Integrator::new(&scene, &bvh, 0);
            // Every view looks at (0.1, 0.2) on the quad.
            let origin = match view {
                Front => DVec3::new(0.1, 0.2, 0.0),
                Behind => DVec3::new(0.1, 0.2, 2.0),
                Oblique => DVec3::new(0.1 - 3.0, 0.2, 0.0),
            };
            let ray = Ray64 {
                origin,
                direction: (DVec3::new(0.1, 0.2, 1.0) - origin).normalize(),
            };
            let got = integ.radiance(&ray, &mut Rng::new(0, 0, 0, 0), &mut RayCount::default());
            let expected = 0.5 * FRAC_1_PI * 2.0 * want.dot(l).max(0.0);
            assert!(
                (got[0] - expected).abs() < 1e-5,
                "case {k}: {got:?}, expected {expected} (normal {want})"
            );
        }
    }

    /// A point light's range windows its inverse-square light: a Lambertian quad at z = 1 lit
    /// head-on by a light 1 m before it, ranges 1.5 (the window 1 - (1 / 1.5)^4), 0.9
    /// (nothing) and none.
    #[test]
    fn a_point_lights_range_ends_its_light() {
        let mut scene = crate::bvh::fixtures::wall_and_quad(Material::diffuse("q", [0.5; 3]), 0.0);
        for (range, window) in [
            (Some(1.5f32), 1.0f32 - (1.0f32 / 1.5).powi(4)),
            (Some(0.9), 0.0),
            (None, 1.0),
        ] {
            scene.lights = vec![Light::Point {
                position: Vec3::new(0.1, 0.2, 0.0),
                intensity: [3.0; 3],
                spot: None,
                range,
            }];
            let bvh = Bvh::build(&scene);
            let integ = Integrator::new(&scene, &bvh, 0);
            let ray = Ray64 {
                origin: DVec3::new(0.1, 0.2, 0.0),
                direction: DVec3::Z,
            };
            let got = integ.radiance(&ray, &mut Rng::new(0, 0, 0, 0), &mut RayCount::default());
            let want = 0.5 * FRAC_1_PI * 3.0 * window;
            assert!((got[0] - want).abs() < 1e-5, "{range:?}: {got:?} vs {want}");
        }
    }

    /// Vertex colours multiply the base colour, interpolated by the hit's barycentrics: a
    /// triangle at z = 1 with red, green and blue corners, lit head-on, seen at known points.
    #[test]
    fn vertex_colours_multiply_the_base_colour() {
        use crate::scene::Triangle;
        let mut scene = Scene::empty("<a coloured triangle>");
        let material = scene.add_material(Material::diffuse("base", [0.8, 0.6, 0.4]));
        let object = scene.add_object("triangle");
        let t = Triangle {
            p: [
                Vec3::new(0.0, 0.0, 1.0),
                Vec3::new(1.0, 0.0, 1.0),
                Vec3::new(0.0, 1.0, 1.0),
            ],
            n: [Vec3::NEG_Z; 3],
            uv: [Vec2::ZERO; 3],
            material,
            object,
        };
        let corners = crate::scene::Corners {
            colors: Some([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
            ..Default::default()
        };
        scene
            .add_local_triangles_with([(t, corners)], glam::Mat4::IDENTITY)
            .unwrap();
        scene.lights.push(Light::Directional {
            direction: Vec3::Z,
            irradiance: [2.0; 3],
        });
        let bvh = Bvh::build(&scene);
        let integ = Integrator::new(&scene, &bvh, 0);
        for (x, y) in [(0.25, 0.5), (0.1, 0.1), (0.6, 0.3)] {
            let ray = Ray64 {
                origin: DVec3::new(x, y, 0.0),
                direction: DVec3::Z,
            };
            let got = integ.radiance(&ray, &mut Rng::new(0, 0, 0, 0), &mut RayCount::default());
            // At (x, y) the corners weigh 1 - x - y, x and y: red, green and blue.
            let weights = [1.0 - x - y, x, y].map(|w| w as f32);
            for c in 0..3 {
                let want = [0.8, 0.6, 0.4][c] * weights[c] * FRAC_1_PI * 2.0;
                assert!(
                    (got[c] - want).abs() < 1e-5,
                    "({x}, {y}) channel {c}: {got:?}, expected {want}"
                );
            }
        }
    }

    /// `KHR_materials_specular`'s strength reaches the shader: lit by a point light alone
    /// (no bounces), a dielectric coat of strength 0 leaves exactly the Lambertian base, and
    /// a metal's coat (f0 its base colour, f90 1) ignores the strength. The light stands off
    /// to the side, so that the views see its light turned far from the half vector's
    /// normal incidence, where the grazing reflectance f90 counts.
    #[test]
    fn a_coat_of_specular_strength_zero_leaves_the_bare_base() {
        use crate::scene::{Glossy, Triangle};
        let render = |glossy: Option<Glossy>| {
            let mut scene = Scene::empty("<a coated wall>");
            let mut m = Material::diffuse("wall", [0.6, 0.5, 0.4]);
            m.glossy = glossy;
            let material = scene.add_material(m);
            let object = scene.add_object("wall");
            let [a, b, c, d] = [(-20.0, -20.0), (20.0, -20.0), (20.0, 20.0), (-20.0, 20.0)]
                .map(|(x, y)| Vec3::new(x, y, 10.0));
            let tris = [[a, b, c], [a, c, d]].map(|p| Triangle {
                p,
                n: [Vec3::NEG_Z; 3],
                uv: [Vec2::ZERO; 3],
                material,
                object,
            });
            scene
                .add_local_triangles(tris, glam::Mat4::IDENTITY)
                .unwrap();
            scene.lights.push(Light::Point {
                position: Vec3::new(12.0, 0.0, 2.0),
                intensity: [50.0; 3],
                spot: None,
                range: None,
            });
            let bvh = Bvh::build(&scene);
            let integ = Integrator::new(&scene, &bvh, 0);
            [
                DVec3::Z,
                DVec3::new(0.8, -0.3, 1.0),
                DVec3::new(-1.5, 0.4, 1.0),
            ]
            .map(|dir| {
                let ray = Ray64 {
                    origin: DVec3::ZERO,
                    direction: dir.normalize(),
                };
                let mut rng = Rng::new(0, 0, 0, 0);
                integ.radiance(&ray, &mut rng, &mut RayCount::default())
            })
        };
        let coat = |alpha: f32, metallic: f32, strength: f32| Glossy {
            specular_strength: strength,
            ..Glossy::new(alpha, 0.04, metallic, None)
        };
        for alpha in [0.05, 1.0] {
            assert_eq!(render(Some(coat(alpha, 0.0, 0.0))), render(None), "{alpha}");
            // The coat itself shows at full strength.
            assert_ne!(render(Some(coat(alpha, 0.0, 1.0))), render(None));
            let weak = render(Some(coat(alpha, 1.0, 0.0)));
            let full = render(Some(coat(alpha, 1.0, 1.0)));
            for (w, f) in weak.iter().flatten().zip(full.iter().flatten()) {
                assert!((w - f).abs() <= 1e-6 * f.abs(), "{weak:?} against {full:?}");
            }
        }
    }

    /// Unlit surfaces show their base colour (times their vertex colours) whatever lights
    /// them, and bounces see that colour as radiance, unweighted, since no light sample picks
    /// them. Inside a box of side 20 whose back wall (z = 10) is white Lambertian of albedo
    /// 0.5 and whose five other walls are unlit of colour c (the +x wall with vertex colours
    /// of one half), with a point light at the centre: an unlit wall reads c (or c / 2); the
    /// back wall's centre the light's direct term, 0.5 / pi * I / 10^2, plus, with a bounce,
    /// 0.5 * (the colour its bounce meets): every bounce from it meets an unlit wall.
    #[test]
    fn unlit_surfaces_show_their_base_colour_to_every_ray() {
        use crate::scene::{Corners, Triangle};
        let c = [0.2f32, 0.4, 0.8];
        let mut scene = Scene::empty("<an unlit box>");
        let mut unlit = Material::diffuse("unlit", c);
        unlit.unlit = true;
        let unlit = scene.add_material(unlit);
        let back = scene.add_material(Material::diffuse("back", [0.5; 3]));
        let object = scene.add_object("box");
        // The wall at `axis` = `side` * 10, as two triangles.
        let mut wall = |axis: usize, side: f32, material: u32, shade: f32| {
            let corner = |a: f32, b: f32| {
                let mut p = [0.0; 3];
                p[axis] = side * 10.0;
                p[(axis + 2) % 3] = b * 10.0;
                p[(axis + 1) % 3] = a * 10.0;
                Vec3::from_array(p)
            };
            let [p00, p10, p11, p01] =
                [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(a, b)| corner(a, b));
            let n = -Vec3::from_array({
                let mut n = [0.0; 3];
                n[axis] = side;
                n
            });
            let tris = [[p00, p10, p11], [p00, p11, p01]].map(|p| {
                let t = Triangle {
                    p,
                    n: [n; 3],
                    uv: [Vec2::ZERO; 3],
                    material,
                    object,
                };
                let corners = Corners {
                    colors: Some([[shade; 3]; 3]),
                    ..Default::default()
                };
                (t, corners)
            });
            scene
                .add_local_triangles_with(tris, glam::Mat4::IDENTITY)
                .unwrap();
        };
        wall(2, 1.0, back, 1.0);
        wall(2, -1.0, unlit, 1.0);
        wall(0, 1.0, unlit, 0.5);
        wall(0, -1.0, unlit, 1.0);
        wall(1, 1.0, unlit, 1.0);
        wall(1, -1.0, unlit, 1.0);
        let intensity = 30.0f32;
        scene.lights.push(Light::Point {
            position: Vec3::ZERO,
            intensity: [intensity; 3],
            spot: None,
            range: None,
        });
        let bvh = Bvh::build(&scene);
        let look = |direction: DVec3| Ray64 {
            origin: DVec3::ZERO,
            direction,
        };
        let direct = 0.5 * FRAC_1_PI * intensity / 100.0;
        for bounces in [0, 1, 3] {
            let integ = Integrator::new(&scene, &bvh, bounces);
            assert!(integ.emitters.triangles.is_empty());
            for k in 0..32 {
                let radiance = |ray: Ray64| {
                    let mut rng = Rng::new(0, 0, k, 0);
                    integ.radiance(&ray, &mut rng, &mut RayCount::default())
                };
                let seen = [
                    (DVec3::NEG_Z, 1.0),
                    (DVec3::X, 0.5),
                    (DVec3::new(-1.0, 0.3, 0.2).normalize(), 1.0),
                ];
                for (dir, shade) in seen {
                    assert_eq!(
                        radiance(look(dir)),
                        c.map(|c| c * shade),
                        "{dir}, {bounces}"
                    );
                }
                let got = radiance(look(DVec3::Z));
                // The bounce meets an unlit wall, of colour c or c / 2.
                for ch in 0..3 {
                    let bounce = got[ch] - direct;
                    let ok = match bounces {
                        0 => bounce.abs() < 1e-6,
                        _ => [1.0, 0.5]
                            .iter()
                            .any(|shade| (bounce - 0.5 * c[ch] * shade).abs() < 1e-5),
                    };
                    assert!(
                        ok,
                        "bounces {bounces}, sample {k}: {got:?}, direct {direct}"
                    );
                }
            }
        }
    }

    #[test]
    fn emitters_are_picked_in_proportion_to_their_weight() {
        let n = 3_000_000;
        let cdf = Emitters::cdf(std::iter::repeat_n(1.0f32, n));
        for k in 1..n {
            assert_eq!(cdf[k] - cdf[k - 1], 1.0, "emitter {k}");
        }
        let e = Emitters {
            triangles: vec![0, 1, 2],
            cdf: Emitters::cdf([1e9, 1.0, 1e9]),
            total: 0.0,
            area_pdf: Vec::new(),
        };
        let total = 2e9 + 1.0;
        for (x, k) in [
            (0.0, 0),
            (1e9 - 1.0, 0),
            (1e9 + 0.25, 1),
            (1e9 + 0.75, 1),
            (1e9 + 1.5, 2),
        ] {
            assert_eq!(e.pick(x / total), k, "{x}");
        }
        assert_eq!(e.pick(0.999_999_999_999), 2);
    }

    /// The path loop as it was before paths were batched (commit 2282da2): one path, its
    /// shadow rays and bounces traced as they come.
    fn one_path(
        integ: &Integrator,
        ray: &Ray64,
        hit: Option<Hit>,
        rng: &mut Rng,
        count: &mut RayCount,
    ) -> Rgb {
        count.primary += 1;
        let (mut hit, mut origin, mut dir) = (hit, ray.origin, ray.direction.as_vec3());
        let (mut throughput, mut result) = (Vec3::ONE, Vec3::ZERO);
        let (mut bsdf_pdf, mut prev_normal): (Option<f32>, Vec3) = (None, Vec3::ZERO);
        for depth in 0..=integ.bounces {
            let Some(h) = hit else {
                if !integ.env_is_black {
                    let env = to_v(integ.scene.environment.radiance(dir));
                    let w = bsdf_pdf.map_or(1.0, |pb| {
                        power_heuristic(pb, prev_normal.dot(dir).max(0.0) * FRAC_1_PI)
                    });
                    result += throughput * env * w;
                }
                break;
            };
            let s = integ.surface(&h, origin, dir);
            if s.material.unlit {
                result += throughput * s.bsdf.albedo;
                break;
            }
            let wo = -dir;
            if s.material.is_emissive() {
                let e = to_v(integ.scene.emission(s.material, s.uv));
                let w = bsdf_pdf.map_or(1.0, |pb| {
                    let pl = integ.emitter_pdf_solid(h.triangle, h.t as f32, s.ng, dir);
                    power_heuristic(pb, pl)
                });
                result += throughput * e * w;
            }
            let continues = depth < integ.bounces;
            let mut sum = Vec3::ZERO;
            integ.direct(&s, wo, rng, continues, |shadow, c| {
                if let Some(r) = shadow {
                    count.shadow += 1;
                    if integ.bvh.occluded(integ.scene, r.segment) {
                        return;
                    }
                }
                sum += c;
            });
            result += throughput * sum;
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
            (origin, dir, bsdf_pdf, prev_normal) = (s.p.as_dvec3(), wi, Some(pdf), s.bsdf.n);
            count.bounce += 1;
            let next = Ray64 {
                origin,
                direction: dir.as_dvec3(),
            };
            hit = integ
                .bvh
                .closest(integ.scene, &next, RAY_EPSILON, Blend::Sampled);
        }
        result.to_array()
    }

    fn compare_batched_paths(scene: &Scene, bvh: &Bvh) {
        let integrator = Integrator::new(scene, bvh, 3);
        let mut dirs = Rng::new(9, 8, 7, 6);
        let rays: Vec<(Ray64, Option<Hit>)> = (0..600)
            .map(|k| {
                let mut u = || dirs.next_f64() * 2.0 - 1.0;
                let origin = DVec3::new(u(), 0.5 * u(), u());
                let d = DVec3::new(u(), u(), u()).normalize_or(DVec3::Z);
                let ray = Ray64 {
                    origin: origin * (k % 3) as f64,
                    direction: d,
                };
                (ray, integrator.first_hit(&ray, Blend::Sampled))
            })
            .collect();
        let rng = |k: usize| Rng::new(1, 2, k as u64, 0);
        let mut single = RayCount::default();
        let one_by_one: Vec<Rgb> = rays
            .iter()
            .enumerate()
            .map(|(k, (ray, hit))| one_path(&integrator, ray, *hit, &mut rng(k), &mut single))
            .collect();
        assert!(single.bounce > 1000 && single.shadow > 2000, "{single:?}");
        // Batches of several sizes, the last one partial.
        for size in [1, 7, 100, 600] {
            let mut batched = RayCount::default();
            let mut out = vec![[0.0; 3]; rays.len()];
            for (start, chunk) in (0..rays.len()).step_by(size).zip(rays.chunks(size)) {
                let mut rngs: Vec<Rng> = (start..start + chunk.len()).map(rng).collect();
                let o = &mut out[start..start + chunk.len()];
                integrator.radiance_batch(chunk, &mut rngs, o, &mut batched);
            }
            for (k, (a, b)) in one_by_one.iter().zip(&out).enumerate() {
                let bits = |c: &Rgb| c.map(f32::to_bits);
                assert_eq!(bits(a), bits(b), "path {k} in batches of {size}");
            }
            assert_eq!(
                (batched.primary, batched.shadow, batched.bounce),
                (single.primary, single.shadow, single.bounce)
            );
        }
    }
}
