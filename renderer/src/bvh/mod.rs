//! The one place that knows obvhs: a CWBVH over every triangle of a scene, closest hit and
//! any-hit (shadow) queries, one ray at a time, in batches of scattered rays (`stream.rs`)
//! or in packets of coherent ones (`packet.rs`). One BVH per scene, shared by all threads
//! (`&Bvh` is `Sync`; a ray's traversal allocates nothing, a batch or packet query allocates
//! its ray and answer buffers once per call).
//!
//! Hits are refined in f64: the BVH finds the triangle in f32, then the distance and
//! barycentrics are recomputed against that triangle with the f64 ray, so truth passes carry
//! the precision of the f64 camera rays rather than of the f32 traversal.

use std::time::{Duration, Instant};

use glam::{DVec3, Vec3, Vec3A};
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::node::Bvh2Node,
    cwbvh::{CwBvh, node::CwBvhNode},
    ray::Ray,
    rt_triangle::RtTriangle,
    triangle::Triangle as ObTriangle,
};
use rayon::prelude::*;

mod collapse;
mod packet;
mod ploc;
mod reinsert;
mod stream;

use crate::camera::Ray64;
use crate::scene::Scene;

/// A BVH over a scene's triangles.
pub struct Bvh {
    bvh: CwBvh,
    /// Triangles in BVH order: `tris[i]` is scene triangle `bvh.primitive_indices[i]`.
    tris: Vec<RtTriangle>,
    build_time: Duration,
    phases: BuildPhases,
    /// Whether the batch queries interleave their rays (see [`l2_cache_bytes`]).
    interleave: bool,
    /// Whether the scene has cut-away surfaces ([`crate::scene::Cutout`]): then the queries
    /// that take the scene pass through them.
    cutouts: bool,
}

/// How a query's rays pass surfaces whose alpha mode is BLEND
/// ([`crate::scene::AlphaMode::Blend`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blend {
    /// A ray meets such a surface with probability its alpha: its draw for a triangle is a
    /// hash of its f32 origin and direction and of the triangle (`blend_draw`), so the
    /// same ray decides the same way in every query, batch and thread. For the rays of
    /// samples, bounces and shadows.
    Sampled,
    /// A ray meets such a surface where its alpha is above one half (a draw of 0.5): one
    /// answer per pixel, without noise. For truth rays.
    Median,
}

/// Ray `s`'s draw for triangle `tri` under [`Blend::Sampled`], uniform in [0, 1).
fn blend_draw(s: &Segment, tri: u32) -> f32 {
    let bits = |a: f32, b: f32| (a.to_bits() as u64) << 32 | b.to_bits() as u64;
    let (o, d) = (s.origin, s.dir);
    crate::sampler::hashed_f32([bits(o.x, o.y), bits(o.z, d.x), bits(d.y, d.z), tri as u64])
}

/// Wall time of each step of a BVH build (see [`Bvh::build`]); they add up to nearly all of
/// [`Bvh::build_time`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BuildPhases {
    /// The binary tree: Morton order and PLOC's merge rounds.
    pub binary_tree: Duration,
    /// The reinsertion pass over the binary tree.
    pub reinsertion: Duration,
    /// The collapse to 8-wide nodes.
    pub collapse: Duration,
    /// The triangles converted for the traversal and put in BVH order.
    pub triangles: Duration,
}

/// The triangle that blocked a previous shadow ray (see [`Bvh::occluded_packets`]); the
/// default remembers none.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Occluder(u32);

impl Default for Occluder {
    fn default() -> Self {
        Occluder(u32::MAX)
    }
}

/// A closest hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index of the scene triangle.
    pub triangle: u32,
    /// Distance along the (unit) ray, metres, refined in f64.
    pub t: f64,
    /// Barycentric weight of vertex 1 (vertex 0 gets 1 - u - v).
    pub u: f64,
    /// Barycentric weight of vertex 2.
    pub v: f64,
}

/// The stretch of a ray that an f32 query searches: the points `origin + t * dir` for t in
/// [tmin, tmax], in world space (metres; `dir` is a unit vector, so t is a distance).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Where the ray starts, metres.
    pub origin: Vec3,
    /// Its direction, unit length.
    pub dir: Vec3,
    /// Where the segment starts along it, metres.
    pub tmin: f32,
    /// Where it ends (infinity: it does not).
    pub tmax: f32,
}

impl Segment {
    /// The segment from `origin + tmin * dir` to `origin + tmax * dir`.
    pub fn new(origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Self {
        Segment {
            origin,
            dir,
            tmin,
            tmax,
        }
    }

    /// The ray from `origin + tmin * dir` on, without end.
    pub fn ray(origin: Vec3, dir: Vec3, tmin: f32) -> Self {
        Segment::new(origin, dir, tmin, f32::INFINITY)
    }

    /// The f64 ray `ray` rounded to f32, from `tmin` on.
    pub fn of(ray: &Ray64, tmin: f32) -> Self {
        Segment::ray(ray.origin.as_vec3(), ray.direction.as_vec3(), tmin)
    }

    /// The segment as obvhs's ray. A direction component of -0.0 becomes +0.0: obvhs takes
    /// its inverse as negative (`signum(-0.0)` is -1) while the traversals take its sign from
    /// `direction < 0.0` (false), and the box tests with the two disagreeing missed every box,
    /// so that such a ray (a shadow ray towards a sun with a zero component, negated) went
    /// through everything.
    pub(super) fn to_ray(self) -> Ray {
        Ray::new(
            Vec3A::from(self.origin),
            // x + 0.0 is x, but for -0.0, which it makes +0.0.
            Vec3A::from(self.dir + Vec3::ZERO),
            self.tmin,
            self.tmax,
        )
    }
}

impl Bvh {
    /// Builds the BVH on all cores (see `build_cwbvh`); the tree depends on the scene only,
    /// not on the thread count. (obvhs's `fast_build` parameters: on the generated rooms its
    /// trees traversed as fast as `medium_build`'s and the pre-splitting presets', or faster,
    /// in 70 % of the build time.)
    pub fn build(scene: &Scene) -> Self {
        let start = Instant::now();
        let tri = |i: usize| {
            let p = &scene.triangles[i].p;
            ObTriangle {
                v0: p[0].into(),
                v1: p[1].into(),
                v2: p[2].into(),
            }
        };
        let (bvh, mut phases, binary_nodes) = build_cwbvh(scene.triangles.len(), |i| tri(i).aabb());
        let converting = Instant::now();
        let ordered = in_bvh_order(
            &bvh.primitive_indices,
            |i| RtTriangle::from(&tri(i)),
            binary_nodes,
        );
        phases.triangles = converting.elapsed();
        let mut bvh = Bvh {
            bvh,
            tris: ordered,
            build_time: start.elapsed(),
            phases,
            interleave: false,
            cutouts: scene.has_cutouts(),
        };
        bvh.interleave = bvh.memory_bytes() > 2 * l2_cache_bytes();
        bvh
    }

    /// Makes the batch queries interleave their rays or not, whatever the cache's size.
    #[cfg(test)]
    pub(crate) fn set_interleave(&mut self, on: bool) {
        self.interleave = on;
    }

    /// Wall time the build took.
    pub fn build_time(&self) -> Duration {
        self.build_time
    }

    /// Wall time of each step of the build.
    pub fn build_phases(&self) -> BuildPhases {
        self.phases
    }

    /// Bytes held by the BVH nodes, index array and BVH-ordered triangles.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of_val(&self.bvh.nodes[..])
            + std::mem::size_of_val(&self.bvh.primitive_indices[..])
            + std::mem::size_of_val(&self.tris[..])
    }

    /// Closest triangle hit in f32 on segment `s`: (scene triangle, t). Traversal only, tuned
    /// for coherent rays; used by the benchmark and by [`Bvh::closest`]. The f32 queries do
    /// not see the scene's materials: cut-away parts of surfaces ([`crate::scene::Cutout`])
    /// are hit like the rest; the queries that take the scene pass through them.
    #[inline]
    pub fn closest_f32(&self, s: Segment) -> Option<(u32, f32)> {
        self.closest_f32_as::<false>(s)
    }

    /// [`Bvh::closest_f32`] tuned for rays unrelated to the ones traced just before (such
    /// as bounces; the renderer traces those in batches, [`Bvh::closest_f32_batch`]); the
    /// same answers.
    #[inline]
    pub fn closest_f32_scattered(&self, s: Segment) -> Option<(u32, f32)> {
        self.closest_f32_as::<true>(s)
    }

    #[inline]
    fn closest_f32_as<const SCATTERED: bool>(&self, s: Segment) -> Option<(u32, f32)> {
        self.traverse::<false, SCATTERED>(&s.to_ray())
            .map(|(k, t)| (self.bvh.primitive_indices[k as usize], t))
    }

    /// Closest hit of a world ray beyond `tmin` metres, refined in f64 against the scene's
    /// triangle, passing semi-transparent surfaces as `blend` says. Tuned for coherent rays
    /// (camera rays traced along a row of pixels); for rays that scatter,
    /// [`Bvh::closest_scattered`] gives the same hit faster.
    pub fn closest(&self, scene: &Scene, ray: &Ray64, tmin: f32, blend: Blend) -> Option<Hit> {
        self.closest_as::<false>(scene, ray, tmin, blend)
    }

    /// [`Bvh::closest`] with [`Blend::Sampled`], tuned for rays unrelated to the ones traced
    /// just before (such as bounces; the renderer traces those in batches,
    /// [`Bvh::closest_batch`]).
    pub fn closest_scattered(&self, scene: &Scene, ray: &Ray64, tmin: f32) -> Option<Hit> {
        self.closest_as::<true>(scene, ray, tmin, Blend::Sampled)
    }

    fn closest_as<const SCATTERED: bool>(
        &self,
        scene: &Scene,
        ray: &Ray64,
        tmin: f32,
        blend: Blend,
    ) -> Option<Hit> {
        let found = self.closest_f32_as::<SCATTERED>(Segment::of(ray, tmin));
        self.through_cutouts(scene, ray, tmin, found, blend)
    }

    /// The hit `found` (scene triangle, f32 t) of `ray` from `tmin` on, refined in f64; where
    /// it lies on a cut-away part of a surface, the next one that does not ([`Bvh::walk`]).
    fn through_cutouts(
        &self,
        scene: &Scene,
        ray: &Ray64,
        tmin: f32,
        found: Option<(u32, f32)>,
        blend: Blend,
    ) -> Option<Hit> {
        self.walk(scene, ray, Segment::of(ray, tmin), found, blend)
    }

    /// Starting from `found` (the closest hit on segment `s` of `ray`: scene triangle, f32 t),
    /// the closest hit on `s`, refined in f64, that is not on a cut-away part of a surface
    /// ([`Scene::is_cut_out`]): the hits are taken nearest first, each next one searched from
    /// the float after the last. (A triangle at the very same f32 t as a cut-away hit is
    /// passed with it.) Semi-transparent surfaces are passed as `blend` says, with the draws
    /// of segment `s` as it was given. Without cutouts in the scene, `found` refined.
    fn walk(
        &self,
        scene: &Scene,
        ray: &Ray64,
        mut s: Segment,
        mut found: Option<(u32, f32)>,
        blend: Blend,
    ) -> Option<Hit> {
        let drawn = s;
        loop {
            let (tri, t32) = found?;
            let hit = refined(scene, ray, (tri, t32));
            let draw = || match blend {
                Blend::Sampled => blend_draw(&drawn, tri),
                Blend::Median => 0.5,
            };
            if !self.cutouts || !scene.is_cut_out(tri, hit.u as f32, hit.v as f32, draw) {
                return Some(hit);
            }
            s.tmin = t32.next_up().max(s.tmin);
            found = self.closest_f32_as::<true>(s);
        }
    }

    /// Whether segment `s` is blocked, given `found`, the first hit an any-hit traversal
    /// found on it (a BVH-ordered triangle): by it, unless it is on a surface with cutouts;
    /// then by the first hit of [`Bvh::walk`] along the whole segment.
    fn blocks(&self, scene: &Scene, s: Segment, found: Option<(u32, f32)>) -> bool {
        let Some((k, _)) = found else {
            return false;
        };
        if !self.cutouts {
            return true;
        }
        let tri = self.bvh.primitive_indices[k as usize];
        let material = scene.triangles[tri as usize].material as usize;
        if scene.materials[material].cutout.is_none() {
            return true;
        }
        let ray = Ray64 {
            origin: s.origin.as_dvec3(),
            direction: s.dir.as_dvec3(),
        };
        self.walk(
            scene,
            &ray,
            s,
            self.closest_f32_as::<true>(s),
            Blend::Sampled,
        )
        .is_some()
    }

    /// [`Bvh::closest`] of every ray of `rays`, into `out` (cleared first), for coherent rays
    /// (neighbouring camera rays, in order): traced in packets ([`Bvh::closest_f32_packets`]),
    /// then refined. The same hits as one by one but for ties (see the `packet` module).
    pub fn closest_packets(
        &self,
        scene: &Scene,
        rays: &[Ray64],
        tmin: f32,
        blend: Blend,
        out: &mut Vec<Option<Hit>>,
    ) {
        let segments: Vec<_> = rays.iter().map(|r| Segment::of(r, tmin)).collect();
        let mut found = Vec::with_capacity(rays.len());
        self.closest_f32_packets(&segments, &mut found);
        out.clear();
        out.extend(
            found
                .iter()
                .zip(rays)
                .map(|(&f, ray)| self.through_cutouts(scene, ray, tmin, f, blend)),
        );
    }

    /// [`Bvh::closest_scattered`] of every ray of `rays` (so with [`Blend::Sampled`]), into
    /// `out` (cleared first): several
    /// rays in flight at once, each one's cache misses overlapping the others' work (see
    /// the `stream` module). The same hits as one by one.
    pub fn closest_batch(
        &self,
        scene: &Scene,
        rays: &[Ray64],
        tmin: f32,
        out: &mut Vec<Option<Hit>>,
    ) {
        out.clear();
        if !self.interleave {
            out.extend(rays.iter().map(|r| self.closest_scattered(scene, r, tmin)));
            return;
        }
        let f32_rays: Vec<_> = rays.iter().map(|r| Segment::of(r, tmin)).collect();
        let mut found = Vec::with_capacity(rays.len());
        self.closest_f32_batch(&f32_rays, &mut found);
        // The refinement reads each hit's scene triangle, a cache miss for scattered rays:
        // they are prefetched a few hits ahead.
        const AHEAD: usize = 8;
        let prefetch = |f: &Option<(u32, f32)>| {
            if let Some((tri, _)) = f {
                stream::prefetch_all(&scene.triangles[*tri as usize]);
            }
        };
        found.iter().take(AHEAD).for_each(prefetch);
        out.extend(found.iter().zip(rays).enumerate().map(|(i, (f, ray))| {
            if let Some(ahead) = found.get(i + AHEAD) {
                prefetch(ahead);
            }
            self.through_cutouts(scene, ray, tmin, *f, Blend::Sampled)
        }));
    }

    /// [`Bvh::closest_f32`] of every segment of `rays`, into `out` (cleared first): (scene
    /// triangle, t). For coherent rays, such as a row of neighbouring camera rays: they are
    /// traced in packets of 8 (see the `packet` module). The same hits as one by one but for
    /// ties: where two triangles are hit at the same t, or within rounding of it, either
    /// may be answered.
    pub fn closest_f32_packets(&self, rays: &[Segment], out: &mut Vec<Option<(u32, f32)>>) {
        out.clear();
        out.resize(rays.len(), None);
        packet::closest(&self.bvh.nodes, &self.tris, rays, out);
        for f in out.iter_mut().flatten() {
            f.0 = self.bvh.primitive_indices[f.0 as usize];
        }
    }

    /// [`Bvh::closest_f32_scattered`] of every segment of `rays`, into `out` (cleared first):
    /// (scene triangle, t). Several rays in flight at once as in [`Bvh::closest_batch`]; the
    /// same answers as one by one.
    pub fn closest_f32_batch(&self, rays: &[Segment], out: &mut Vec<Option<(u32, f32)>>) {
        self.batch::<false>(rays, out);
        for f in out.iter_mut().flatten() {
            f.0 = self.bvh.primitive_indices[f.0 as usize];
        }
    }

    /// [`Bvh::occluded_scattered`] of every segment of `rays`, into `out` (cleared first),
    /// several in flight at once as in [`Bvh::closest_batch`].
    pub fn occluded_batch(&self, scene: &Scene, rays: &[Segment], out: &mut Vec<bool>) {
        let mut found = Vec::with_capacity(rays.len());
        self.batch::<true>(rays, &mut found);
        out.clear();
        out.extend(
            found
                .iter()
                .zip(rays)
                .map(|(&f, &s)| self.blocks(scene, s, f)),
        );
    }

    /// The traversal of the batch queries: each segment's closest (or, with `ANY`, first
    /// found) hit into `out` (cleared first), as (BVH-ordered triangle, t). Interleaved (see
    /// the `stream` module) where the BVH is large enough for it to pay, one by one otherwise.
    fn batch<const ANY: bool>(&self, rays: &[Segment], out: &mut Vec<Option<(u32, f32)>>) {
        out.clear();
        if !self.interleave {
            out.extend(rays.iter().map(|s| self.traverse::<ANY, true>(&s.to_ray())));
            return;
        }
        out.resize(rays.len(), None);
        stream::traverse::<ANY, true>(&self.bvh.nodes, &self.tris, rays, out);
    }

    /// Whether anything of `scene` (the scene the BVH was built from) lies on segment `s`
    /// (any hit, early exit; cut-away parts of surfaces do not count, semi-transparent ones
    /// as [`Blend::Sampled`] draws). Tuned for rays related
    /// to the ones traced just before (the composite's shadow rays towards a light from
    /// neighbouring points; the renderer traces such rays in packets, [`Bvh::occluded_packets`]).
    #[inline]
    pub fn occluded(&self, scene: &Scene, s: Segment) -> bool {
        self.blocks(scene, s, self.traverse::<true, false>(&s.to_ray()))
    }

    /// [`Bvh::occluded`] tuned for rays unrelated to the ones traced just before (such as the
    /// shadow rays of bounces; the renderer traces those in batches, [`Bvh::occluded_batch`]).
    #[inline]
    pub fn occluded_scattered(&self, scene: &Scene, s: Segment) -> bool {
        self.blocks(scene, s, self.traverse::<true, true>(&s.to_ray()))
    }

    /// [`Bvh::occluded`] of every segment of `rays`, into `out` (cleared first), for coherent
    /// rays (the shadow rays of neighbouring camera hits towards one light, in order): traced
    /// in packets of 8 (see the `packet` module). Each packet first tests the occluder `last`
    /// remembers on all its rays, then `last` remembers the one that blocked its last blocked
    /// ray: shadow rays towards the same light from neighbouring points are often blocked by
    /// the same triangle, and then one triangle test answers. The same answers as one by one;
    /// they never depend on `last`.
    pub fn occluded_packets(
        &self,
        scene: &Scene,
        rays: &[Segment],
        last: &mut Occluder,
        out: &mut Vec<bool>,
    ) {
        out.clear();
        // A packet at a time, so that nothing is allocated for the answers.
        let mut found = [None; packet::WIDTH];
        for chunk in rays.chunks(packet::WIDTH) {
            let found = &mut found[..chunk.len()];
            packet::any(&self.bvh.nodes, &self.tris, chunk, &mut last.0, found);
            out.extend(
                found
                    .iter()
                    .zip(chunk)
                    .map(|(&f, &s)| self.blocks(scene, s, f)),
            );
        }
    }

    /// Closest (or, with `ANY`, the first found) hit of `ray`: (index into the BVH-ordered
    /// triangles, t). Dispatches to an AVX2 build of the same traversal where the CPU has it
    /// (the same arithmetic in the same order, without fused multiply-adds, so the same
    /// answers).
    #[inline]
    fn traverse<const ANY: bool, const SCATTERED: bool>(&self, ray: &Ray) -> Option<(u32, f32)> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { traverse_avx2::<ANY, SCATTERED>(&self.bvh.nodes, &self.tris, ray) };
        }
        traverse_portable::<ANY, SCATTERED>(&self.bvh.nodes, &self.tris, ray)
    }
}

/// The size of the CPU's L2 cache (Linux sysfs; 1 MiB where it cannot be read). A BVH of
/// less than twice that is traced one ray at a time even in batches: its nodes and
/// triangles are rarely missed, and interleaving costs more than it hides. Measured with the
/// benchmark's bounce and shadow rays (2048 mono view, this machine's 2 MB L2 per core, runs
/// alternated), interleaved against one by one: the default scene (2.1 MB) 12 and 16 M/s
/// against 16.5 and 19.5 M/s; rooms of 33 k and 52 k triangles (2.5 and 4.4 MB) within noise
/// overall (bounces 5-10 % slower, shadow rays up to 15 % faster); the 100 k room (6.8 MB)
/// and the 1M room faster (the `stream` module gives the figures).
fn l2_cache_bytes() -> usize {
    static BYTES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *BYTES.get_or_init(|| {
        let read =
            |f: &str| std::fs::read_to_string(format!("/sys/devices/system/cpu/cpu0/cache/{f}"));
        (0..8)
            .find_map(|i| {
                let level = read(&format!("index{i}/level")).ok()?;
                let kind = read(&format!("index{i}/type")).ok()?;
                if level.trim() != "2" || kind.trim() == "Instruction" {
                    return None;
                }
                let size = read(&format!("index{i}/size")).ok()?;
                let size = size.trim();
                let (digits, unit) = match size.strip_suffix('K') {
                    Some(d) => (d, 1 << 10),
                    None => match size.strip_suffix('M') {
                        Some(d) => (d, 1 << 20),
                        None => (size, 1),
                    },
                };
                digits.parse::<usize>().ok().map(|n| n * unit)
            })
            .unwrap_or(1 << 20)
    })
}

/// The hit of `ray` on scene triangle `tri`, found in f32 at `t32`, refined in f64.
fn refined(scene: &Scene, ray: &Ray64, (tri, t32): (u32, f32)) -> Hit {
    let p = scene.triangles[tri as usize].p.map(|v| v.as_dvec3());
    match refine(ray, p) {
        Some((t, u, v)) => Hit {
            triangle: tri,
            t,
            u,
            v,
        },
        // Grazing hits where the f64 test disagrees: keep the f32 answer, clamped.
        None => {
            let (t, u, v) = project_barycentric(ray, p, t32 as f64);
            Hit {
                triangle: tri,
                t,
                u,
                v,
            }
        }
    }
}

/// Builds the CWBVH of the `n` triangles whose boxes `aabb` gives, in one piece: the binary
/// tree by [`ploc::build`], obvhs's reinsertion pass over it with its search on all cores
/// ([`reinsert::reinsert`], `fast_build`'s batch ratio; without it the 1M room's SAH cost is
/// 5 % higher), then [`collapse::collapse`] to 8-wide nodes of up to 3 triangles per leaf.
/// Returns the tree and the time of each step (but the triangles').
///
/// Building the 1M room as two halves on both cores, joined under a new root, took 60 % of
/// the time (0.34 against 0.57 s) but cost every ray the halves' roots: 18 against 21 M
/// primary rays/s, with the large triangles (walls) moved into the new root; 15 M with them
/// as a third part.
///
/// Also returns the binary tree's node array, for [`in_bvh_order`] to reuse.
fn build_cwbvh(
    n: usize,
    aabb: impl Fn(usize) -> Aabb + Sync,
) -> (CwBvh, BuildPhases, Vec<Bvh2Node>) {
    let params = BvhBuildParams::fast_build();
    let mut phases = BuildPhases::default();
    let mut step = Instant::now();
    let mut lap = |into: &mut Duration| {
        *into = step.elapsed();
        step = Instant::now();
    };
    let mut bvh2 = ploc::build(n, aabb);
    lap(&mut phases.binary_tree);
    reinsert::reinsert(&mut bvh2, params.reinsertion_batch_ratio);
    lap(&mut phases.reinsertion);
    let cwbvh = collapse::collapse(&bvh2, params.max_prims_per_leaf);
    lap(&mut phases.collapse);
    (cwbvh, phases, bvh2.nodes)
}

/// The traversal's triangles: `tri(order[k])` at k. They are written into `reuse`'s memory
/// when it holds a whole number of them and at least `order.len()` (the binary tree's nodes,
/// 48 bytes each, allocated in fours for this), and the rest of it is then given back: the
/// tree is no longer needed, and its pages are already mapped. New memory cost the 1M room's
/// build 15 k page faults here. Otherwise they go into a new allocation.
fn in_bvh_order(
    order: &[u32],
    tri: impl Fn(usize) -> RtTriangle + Sync,
    reuse: Vec<Bvh2Node>,
) -> Vec<RtTriangle> {
    const { assert!(align_of::<Bvh2Node>() == align_of::<RtTriangle>()) };
    let n = order.len();
    let bytes = reuse.capacity() * size_of::<Bvh2Node>();
    let fits = bytes % size_of::<RtTriangle>() == 0 && bytes / size_of::<RtTriangle>() >= n;
    let mut tris = if n > 0 && fits {
        let mut reuse = std::mem::ManuallyDrop::new(reuse);
        // SAFETY: `reuse`'s buffer came from the global allocator with RtTriangle's alignment
        // (asserted above) and `bytes` bytes, a whole number of triangles, so a vector with
        // that capacity may own it; it is forgotten above, so it is freed once. Its length
        // is 0: no value of the old type is read as a triangle.
        unsafe {
            Vec::from_raw_parts(
                reuse.as_mut_ptr().cast::<RtTriangle>(),
                0,
                bytes / size_of::<RtTriangle>(),
            )
        }
    } else {
        Vec::with_capacity(n)
    };
    tris.spare_capacity_mut()[..n]
        .par_iter_mut()
        .zip(order)
        .for_each(|(slot, &i)| {
            slot.write(tri(i as usize));
        });
    // SAFETY: the capacity is at least n, and the first n slots were all written just above.
    unsafe { tris.set_len(n) };
    // A large buffer is its own mapping, so glibc shrinks it in place.
    tris.shrink_to_fit();
    tris
}

/// Entries of the traversal stack: up to 7 per level, so 512 covers trees 70 levels deep
/// (CWBVHs of millions of triangles are about 10 deep).
const STACK: usize = 512;

#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// The slab test of a ray against the 8 quantised child boxes of a CWBVH node: (bit i set if
/// child i is hit within [ray.tmin, tmax], entry distances). Written as one loop over the 8
/// children so that it compiles to 8-wide (AVX2) or 2 x 4-wide (SSE) code.
///
/// `SCATTERED` picks how the mask is formed; both give the same mask. For rays that scatter
/// (bounce and most shadow rays) it is formed on the 8 bytes at once, branch-free: a test per
/// child would be a data-dependent branch each, mispredicted about as often as not (11 % faster
/// on such rays). Coherent rays (camera rays, rows of them through neighbouring pixels) keep
/// the test per child: its branches are predicted, and the CPU runs ahead of the box test
/// instead of waiting for it (20 % faster there than branch-free).
#[inline(always)]
fn intersect_children<const SCATTERED: bool>(
    n: &CwBvhNode,
    ray: &Ray,
    neg: [bool; 3],
    tmax: f32,
) -> (u32, [f32; 8]) {
    let ext = |k: usize| f32::from_bits((n.e[k] as u32) << 23);
    let inv = ray.inv_direction;
    let (o, p) = (ray.origin, n.p);
    let scale = [ext(0) * inv.x, ext(1) * inv.y, ext(2) * inv.z];
    let offset = [
        (p.x - o.x) * inv.x,
        (p.y - o.y) * inv.y,
        (p.z - o.z) * inv.z,
    ];
    let pick = |neg: bool, lo: &[u8; 8], hi: &[u8; 8]| if neg { (*hi, *lo) } else { (*lo, *hi) };
    let (nx, fx) = pick(neg[0], &n.child_min_x, &n.child_max_x);
    let (ny, fy) = pick(neg[1], &n.child_min_y, &n.child_max_y);
    let (nz, fz) = pick(neg[2], &n.child_min_z, &n.child_max_z);
    let mut tnear = [0.0f32; 8];
    let mut hit = [0u8; 8];
    for i in 0..8 {
        let t0 = fmax(
            fmax(
                nx[i] as f32 * scale[0] + offset[0],
                ny[i] as f32 * scale[1] + offset[1],
            ),
            fmax(nz[i] as f32 * scale[2] + offset[2], ray.tmin),
        );
        let t1 = fmin(
            fmin(
                fx[i] as f32 * scale[0] + offset[0],
                fy[i] as f32 * scale[1] + offset[1],
            ),
            fmin(fz[i] as f32 * scale[2] + offset[2], tmax),
        );
        tnear[i] = t0;
        hit[i] = (t0 <= t1) as u8;
    }
    // Bit i of the mask: child i is hit and its slot is not empty (meta != 0).
    if !SCATTERED {
        let mut mask = 0u32;
        for (i, (&h, &meta)) in hit.iter().zip(&n.child_meta).enumerate() {
            mask |= ((h != 0 && meta != 0) as u32) << i;
        }
        return (mask, tnear);
    }
    let hit = u64::from_le_bytes(hit);
    let meta = u64::from_le_bytes(n.child_meta);
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    let nonzero = ((((meta & LOW7) + LOW7) | meta) >> 7) & 0x0101_0101_0101_0101;
    // Gathers the low bit of each byte into the top byte, byte i to bit 56 + i.
    let mask = ((hit & nonzero).wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32;
    (mask, tnear)
}

/// Where `ray` hits `tri` within its [tmin, tmax], or infinity: obvhs's
/// `RtTriangle::intersect` (Moller-Trumbore) operation for operation, but for its inside
/// test, which took a barycentric of -0.0 as outside. A ray exactly on the edge two triangles
/// share, from the side where both computed -0.0 there, then passed between them; here 0.0
/// and -0.0 are inside, so it hits both (at the same distance).
#[inline(always)]
pub(crate) fn hit_distance(tri: &RtTriangle, ray: &Ray) -> f32 {
    let c = tri.v0 - ray.origin;
    let r = ray.direction.cross(c);
    let inv_det = 1.0 / tri.ng.dot(ray.direction);
    let u = r.dot(tri.e2) * inv_det;
    let v = r.dot(tri.e1) * inv_det;
    let w = 1.0 - u - v;
    if inv_det != 0.0 && u >= 0.0 && v >= 0.0 && w >= 0.0 {
        let t = tri.ng.dot(c) * inv_det;
        if t >= ray.tmin && t <= ray.tmax {
            return t;
        }
    }
    f32::INFINITY
}

/// Leaf slot `i` of node `n`: its BVH-ordered triangles.
#[inline(always)]
fn leaf(n: &CwBvhNode, i: usize) -> std::ops::Range<u32> {
    let meta = n.child_meta[i];
    let first = n.primitive_base_idx + (meta & 0b1_1111) as u32;
    first..first + (meta >> 5).count_ones()
}

/// The internal children of node `n` hit in `mask` (entry distances `tnear`) that start
/// before `tmax`, into the first entries of `children` (entry distance, node index), nearest
/// first (in slot order with `ANY`: an any-hit query takes whichever blocker it meets
/// first); returns how many.
#[inline(always)]
fn inner_children<const ANY: bool>(
    n: &CwBvhNode,
    mask: u32,
    tnear: &[f32; 8],
    tmax: f32,
    children: &mut [(f32, u32); 8],
) -> usize {
    let mut inner = mask & n.imask as u32;
    let mut count = 0;
    while inner != 0 {
        let i = inner.trailing_zeros();
        inner &= inner - 1;
        if tnear[i as usize] < tmax {
            let below = (n.imask as u32) & ((1u32 << i) - 1);
            children[count] = (tnear[i as usize], n.child_base_idx + below.count_ones());
            count += 1;
        }
    }
    if !ANY {
        nearest_first(&mut children[..count], |c| c.0);
    }
    count
}

/// Sorts a node's children (at most 8) by their entry distance `key`, nearest first, in
/// place; equal distances keep their order (an insertion sort).
#[inline(always)]
fn nearest_first<T: Copy>(children: &mut [T], key: impl Fn(&T) -> f32) {
    for a in 1..children.len() {
        let c = children[a];
        let mut b = a;
        while b > 0 && key(&children[b - 1]) > key(&c) {
            children[b] = children[b - 1];
            b -= 1;
        }
        children[b] = c;
    }
}

/// Closest-hit (or any-hit) traversal of obvhs's CWBVH nodes, nearest child first: leaves of a
/// node are tested as soon as the node is, its hit internal children are visited in order of
/// entry distance, and a popped child is skipped when it starts beyond the closest hit found.
macro_rules! traverse_nodes {
    ($any:ident, $scattered:ident, $nodes:expr, $tris:expr, $ray:expr) => {{
        let (nodes, tris, ray): (&[CwBvhNode], &[RtTriangle], &Ray) = ($nodes, $tris, $ray);
        if nodes.is_empty() {
            return None;
        }
        let neg = [
            ray.direction.x < 0.0,
            ray.direction.y < 0.0,
            ray.direction.z < 0.0,
        ];
        // Uninitialised: only entries below `sp` are ever read.
        let mut stack = [const { std::mem::MaybeUninit::<(u32, f32)>::uninit() }; STACK];
        let mut sp = 0usize;
        let mut test = *ray;
        let mut best = u32::MAX;
        let mut node = 0u32;
        'nodes: loop {
            let n = &nodes[node as usize];
            let (mask, tnear) = intersect_children::<$scattered>(n, &test, neg, test.tmax);
            // Leaves first: they can shorten the ray before the children are ordered.
            let mut leaves = mask & !(n.imask as u32);
            while leaves != 0 {
                let i = leaves.trailing_zeros() as usize;
                leaves &= leaves - 1;
                for k in leaf(n, i) {
                    let t = hit_distance(&tris[k as usize], &test);
                    if t < test.tmax {
                        test.tmax = t;
                        best = k;
                        if $any {
                            return Some((best, t));
                        }
                    }
                }
            }
            let mut children = [(0.0f32, 0u32); 8];
            let count = inner_children::<$any>(n, mask, &tnear, test.tmax, &mut children);
            if count > 0 {
                for &(t, idx) in children[1..count].iter().rev() {
                    assert!(sp < STACK, "BVH deeper than the traversal stack");
                    stack[sp].write((idx, t));
                    sp += 1;
                }
                node = children[0].1;
                continue;
            }
            // Pop the next child that still starts before the closest hit.
            loop {
                if sp == 0 {
                    break 'nodes (best != u32::MAX).then_some((best, test.tmax));
                }
                sp -= 1;
                // SAFETY: entries below `sp` were written by the push above.
                let (idx, t) = unsafe { stack[sp].assume_init() };
                if t < test.tmax {
                    node = idx;
                    break;
                }
            }
        }
    }};
}

/// The traversal for CPUs without AVX2: out of line, so that inlining it (a cold path on
/// most machines) does not change how its callers are compiled.
#[inline(never)]
fn traverse_portable<const ANY: bool, const SCATTERED: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    ray: &Ray,
) -> Option<(u32, f32)> {
    traverse_nodes!(ANY, SCATTERED, nodes, tris, ray)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn traverse_avx2<const ANY: bool, const SCATTERED: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    ray: &Ray,
) -> Option<(u32, f32)> {
    traverse_nodes!(ANY, SCATTERED, nodes, tris, ray)
}

/// Möller-Trumbore in f64: (t, u, v) if the ray's line meets the triangle.
fn refine(ray: &Ray64, p: [DVec3; 3]) -> Option<(f64, f64, f64)> {
    let e1 = p[1] - p[0];
    let e2 = p[2] - p[0];
    let pv = ray.direction.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = ray.origin - p[0];
    let u = s.dot(pv) * inv;
    let q = s.cross(e1);
    let v = ray.direction.dot(q) * inv;
    let t = e2.dot(q) * inv;
    let eps = 1e-7;
    (u >= -eps && v >= -eps && u + v <= 1.0 + eps && t > 0.0).then_some((t, u, v))
}

/// Barycentrics of the point at `t` on the ray, clamped into the triangle.
fn project_barycentric(ray: &Ray64, p: [DVec3; 3], t: f64) -> (f64, f64, f64) {
    let x = ray.at(t) - p[0];
    let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
    let (d11, d12, d22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let (b1, b2) = (x.dot(e1), x.dot(e2));
    let den = d11 * d22 - d12 * d12;
    let u = ((d22 * b1 - d12 * b2) / den).clamp(0.0, 1.0);
    let v = ((d11 * b2 - d12 * b1) / den).clamp(0.0, 1.0 - u);
    (t, u, v)
}

/// Triangle sets and scenes shared by the BVH tests (and the integrator's).
#[cfg(test)]
pub(crate) mod fixtures {
    use obvhs::triangle::Triangle;

    /// A grey wall 20 m wide at z = 2 and a 1 m quad of material `quad` at z = 1, both
    /// facing -z and centred on x = `x`, y = 0.
    pub fn wall_and_quad(quad: crate::scene::Material, x: f32) -> crate::scene::Scene {
        use crate::scene::{Material, Scene, shapes};
        use glam::{Mat4, Vec3};
        let mut scene = Scene::empty("<a wall and a quad>");
        let wall = scene.add_material(Material::diffuse("wall", [0.5; 3]));
        let quad = scene.add_material(quad);
        let o = scene.add_object("things");
        let facing = Mat4::from_rotation_x(-std::f32::consts::FRAC_PI_2);
        for (m, size, z) in [(wall, 20.0, 2.0), (quad, 1.0, 1.0)] {
            let place = Mat4::from_translation(Vec3::new(x, 0.0, z)) * facing;
            scene
                .add_local_triangles(shapes::plane([size, size], m, o), place)
                .unwrap();
        }
        scene
    }

    /// The scene's triangles as obvhs triangles, in scene order.
    pub fn obvhs_triangles(scene: &crate::scene::Scene) -> Vec<Triangle> {
        scene
            .triangles
            .iter()
            .map(|t| Triangle {
                v0: t.p[0].into(),
                v1: t.p[1].into(),
                v2: t.p[2].into(),
            })
            .collect()
    }

    /// The generated closed room of about `n` triangles.
    pub fn room(n: usize) -> Vec<Triangle> {
        obvhs_triangles(&crate::bench::generated_room(n))
    }

    /// `n` triangles of random sizes scattered in a 20 m box, some tiny, some long and thin.
    pub fn soup(n: usize, seed: u32) -> Vec<Triangle> {
        let mut rng = crate::sampler::Rng::new(seed, 3, 5, 7);
        let mut u = || rng.next_f32();
        (0..n)
            .map(|_| {
                let c = glam::Vec3::new(u(), u(), u()) * 20.0 - 10.0;
                let s = 10f32.powf(3.0 * u() - 2.5);
                let mut v = || glam::Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5) * s;
                Triangle {
                    v0: (c + v()).into(),
                    v1: (c + v()).into(),
                    v2: (c + v()).into(),
                }
            })
            .collect()
    }

    /// Runs `f` on a thread pool of its own with `threads` threads.
    pub fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use obvhs::ray::RayHit;

    /// The reference: obvhs's own closest-hit and any-hit traversals over the same BVH.
    fn obvhs_closest(b: &Bvh, ray: &Ray) -> Option<(u32, f32)> {
        let mut hit = RayHit::none();
        b.bvh
            .ray_traverse(*ray, &mut hit, |r, id| b.tris[id].intersect(r))
            .then_some((hit.primitive_id, hit.t))
    }

    /// The batch queries against the single-ray ones, bit for bit, on rays from inside and
    /// outside the room in every direction, finite and infinite, in batches of sizes that
    /// leave lanes empty or refill them many times.
    #[test]
    fn batch_queries_answer_as_single_rays_do() {
        let scene = crate::bench::generated_room(20_000);
        let mut b = Bvh::build(&scene);
        let mut rng = crate::sampler::Rng::new(5, 6, 7, 8);
        let mut u = || rng.next_f32() * 2.0 - 1.0;
        let rays: Vec<Segment> = (0..5000)
            .map(|k| {
                let o = Vec3::new(u(), u(), u()) * if k % 5 == 0 { 20.0 } else { 4.0 };
                let d = Vec3::new(u(), u(), u()).normalize_or(Vec3::X);
                let tmax = if k % 2 == 0 {
                    f32::INFINITY
                } else {
                    3.0 * (u() + 1.0)
                };
                Segment::new(o, d, if k % 3 == 0 { 0.0 } else { 1e-3 }, tmax)
            })
            .collect();
        let rays64: Vec<Ray64> = rays
            .iter()
            .map(|s| Ray64 {
                origin: s.origin.as_dvec3(),
                direction: s.dir.as_dvec3(),
            })
            .collect();
        let (mut hits, mut blocked) = (0, 0);
        // Both ways of answering a batch, whatever this machine's cache.
        for (interleave, size) in [false, true]
            .into_iter()
            .flat_map(|i| [1, 3, 17, 1000, 5000].map(|s| (i, s)))
        {
            b.interleave = interleave;
            let (mut closest, mut occluded) = (Vec::new(), Vec::new());
            for start in (0..rays.len()).step_by(size) {
                let end = (start + size).min(rays.len());
                b.closest_batch(&scene, &rays64[start..end], 1e-3, &mut closest);
                b.occluded_batch(&scene, &rays[start..end], &mut occluded);
                assert_eq!((closest.len(), occluded.len()), (end - start, end - start));
                for k in start..end {
                    let single = b.closest_scattered(&scene, &rays64[k], 1e-3);
                    assert_eq!(closest[k - start], single, "closest hit of ray {k}");
                    let any = b.occluded_scattered(&scene, rays[k]);
                    assert_eq!(occluded[k - start], any, "any hit of ray {k}");
                    hits += single.is_some() as u32;
                    blocked += any as u32;
                }
            }
        }
        // Both answers occur often.
        assert!(hits > 20_000 && hits < 48_000, "{hits}");
        assert!(blocked > 10_000 && blocked < 48_000, "{blocked}");
        // No rays, and a BVH of no triangles.
        let (mut closest, mut occluded) = (vec![None], vec![true]);
        b.closest_batch(&scene, &[], 0.0, &mut closest);
        b.occluded_batch(&scene, &[], &mut occluded);
        assert!(closest.is_empty() && occluded.is_empty());
        let empty = Scene::empty("<empty>");
        let mut e = Bvh::build(&empty);
        e.interleave = true;
        e.closest_batch(&empty, &rays64[..5], 0.0, &mut closest);
        e.occluded_batch(&empty, &rays[..5], &mut occluded);
        assert_eq!((closest, occluded), (vec![None; 5], vec![false; 5]));
    }

    /// The 20 k room, its BVH, and its triangles as obvhs tests them, in scene order.
    fn room_20k() -> (Scene, Bvh, Vec<RtTriangle>) {
        let scene = crate::bench::generated_room(20_000);
        let all = fixtures::obvhs_triangles(&scene)
            .iter()
            .map(RtTriangle::from)
            .collect();
        let b = Bvh::build(&scene);
        (scene, b, all)
    }

    /// Row `y` of a 203 x 61 equirect from `o`, pixel centres, as segments from `tmin` to
    /// `tmax`: a row's directions change sign within packets.
    fn equirect_row(o: Vec3, y: u32, tmin: f32, tmax: f32) -> Vec<Segment> {
        let (w, h) = (203, 61);
        (0..w)
            .map(|x| {
                let lon = (x as f32 + 0.5) / w as f32 * std::f32::consts::TAU;
                let lat = (0.5 - (y as f32 + 0.5) / h as f32) * std::f32::consts::PI;
                let d = Vec3::new(lat.cos() * lon.sin(), lat.sin(), lat.cos() * lon.cos());
                Segment::new(o, d, tmin, tmax)
            })
            .collect()
    }

    /// `count` unrelated segments (a packet of them is as incoherent as it gets) from random
    /// stream `seed`: origins in and around the room, directions all over the sphere, a third
    /// of them finite, tmin 0 or 1e-4.
    fn random_segments(seed: u32, count: usize) -> Vec<Segment> {
        let mut rng = crate::sampler::Rng::new(seed, 1, 4, 1);
        let mut u = || rng.next_f32() * 2.0 - 1.0;
        (0..count)
            .map(|k| {
                let o = Vec3::new(5.0 * u(), 1.5 * u(), 6.5 * u());
                let d = Vec3::new(u(), u(), u()).normalize_or(Vec3::Y);
                let tmax = if k % 3 == 0 {
                    4.0 * (u() + 1.0)
                } else {
                    f32::INFINITY
                };
                Segment::new(o, d, if k % 2 == 0 { 0.0 } else { 1e-4 }, tmax)
            })
            .collect()
    }

    /// The packet query against single rays: the same t, bit for bit, and the same triangle
    /// or one hit at exactly that t. Rows of an equirect (coherent, their directions' signs
    /// changing within packets) from points inside and outside the room, finite and infinite,
    /// with tmin 0 and above; random rays (a packet of unrelated rays); rows whose length is
    /// no multiple of 8; and brute force over every triangle for some of them.
    #[test]
    fn packets_answer_as_single_rays_do() {
        let (_, b, all) = room_20k();
        let mut rows: Vec<Vec<Segment>> = Vec::new();
        for (o, tmin, tmax) in [
            (Vec3::new(0.0, 0.1, 0.0), 0.0, f32::INFINITY),
            (Vec3::new(1.3, -0.4, 2.2), 1e-3, f32::INFINITY),
            (Vec3::new(-2.0, 0.5, -3.1), 0.0, 2.5),
            (Vec3::new(0.0, 0.0, 30.0), 0.0, f32::INFINITY),
        ] {
            rows.extend((0..61).map(|y| equirect_row(o, y, tmin, tmax)));
        }
        rows.push(random_segments(3, 4001));
        let (mut hits, mut rays, mut ties) = (0, 0, 0);
        let mut found = vec![Some((0, 0.0))];
        for (r, row) in rows.iter().enumerate() {
            b.closest_f32_packets(row, &mut found);
            assert_eq!(found.len(), row.len());
            for (k, (s, packet)) in row.iter().zip(&found).enumerate() {
                let single = b.closest_f32(*s);
                rays += 1;
                match (packet, single) {
                    (Some((tri, t)), Some((tri1, t1))) => {
                        assert_eq!(t.to_bits(), t1.to_bits(), "row {r} ray {k}");
                        if *tri != tri1 {
                            // A tie: the packet's triangle is hit at the same t.
                            assert_eq!(
                                hit_distance(&all[*tri as usize], &s.to_ray()),
                                *t,
                                "row {r} ray {k}"
                            );
                            ties += 1;
                        }
                        hits += 1;
                    }
                    (None, None) => {}
                    _ => panic!("row {r} ray {k}: {packet:?} against {single:?}"),
                }
                if k % 97 == 0 {
                    let ray = s.to_ray();
                    let brute = all
                        .iter()
                        .map(|t| hit_distance(t, &ray))
                        .fold(f32::INFINITY, f32::min);
                    let want = (brute < ray.tmax).then_some(brute);
                    assert_eq!(packet.map(|p| p.1), want, "row {r} ray {k}, brute force");
                }
            }
        }
        assert!(hits > rays / 2 && hits < rays, "{hits} hits of {rays}");
        assert!(ties < rays / 1000, "{ties} ties");
        // No rays, and a BVH of no triangles.
        b.closest_f32_packets(&[], &mut found);
        assert!(found.is_empty());
        let empty = Bvh::build(&Scene::empty("<empty>"));
        empty.closest_f32_packets(&rows[0][..11], &mut found);
        assert_eq!(found, vec![None; 11]);
    }

    /// Any-hit packets against one ray at a time and brute force: shadow rays from the hits of
    /// rows of an equirect towards a light (coherent, about one in ten blocked), and random
    /// segments (unrelated rays in a packet); remembering no occluder, the last one found, and
    /// a stale one.
    #[test]
    fn occlusion_packets_answer_as_single_rays_do() {
        let (scene, b, all) = room_20k();
        let mut rows: Vec<Vec<Segment>> = Vec::new();
        let (o, light) = (Vec3::new(0.0, 0.1, 0.0), Vec3::new(0.5, -1.0, 0.5));
        let mut found = Vec::new();
        for y in 0..61 {
            let row = equirect_row(o, y, 0.0, f32::INFINITY);
            b.closest_f32_packets(&row, &mut found);
            rows.push(
                row.iter()
                    .zip(&found)
                    .map(|(s, f)| {
                        let p = s.origin + s.dir * (f.expect("a closed room").1 - 1e-3);
                        let d = light - p;
                        Segment::new(p, d.normalize(), 2e-4, d.length() * (1.0 - 1e-4))
                    })
                    .collect(),
            );
        }
        rows.push(random_segments(5, 4001));
        let (mut rays, mut blocked) = (0, 0);
        let mut answers = vec![true; 3];
        let mut last = Occluder::default();
        for (r, row) in rows.iter().enumerate() {
            let single: Vec<bool> = row.iter().map(|s| b.occluded(&scene, *s)).collect();
            // No occluder remembered, the last row's last one, and one from another row.
            let stale = Occluder((r as u32 * 7919) % all.len() as u32);
            for mut remember in [Occluder::default(), last, stale] {
                b.occluded_packets(&scene, row, &mut remember, &mut answers);
                assert_eq!(answers, single, "row {r}, remembering {remember:?}");
            }
            b.occluded_packets(&scene, row, &mut last, &mut answers);
            if answers.contains(&true) {
                // A blocked ray leaves its blocker remembered.
                assert_ne!(last, Occluder::default(), "row {r}");
            }
            for (k, s) in row.iter().enumerate().step_by(97) {
                let ray = s.to_ray();
                let brute = all.iter().any(|t| hit_distance(t, &ray) < ray.tmax);
                assert_eq!(answers[k], brute, "row {r} ray {k}, brute force");
            }
            rays += row.len();
            blocked += single.iter().filter(|&&x| x).count();
        }
        assert!(
            blocked > rays / 20 && blocked < rays / 2,
            "{blocked} blocked of {rays}"
        );
        // No rays, and a BVH of no triangles.
        b.occluded_packets(&scene, &[], &mut last, &mut answers);
        assert!(answers.is_empty());
        let none = Scene::empty("<empty>");
        let empty = Bvh::build(&none);
        empty.occluded_packets(
            &none,
            &rows[0][..11],
            &mut Occluder::default(),
            &mut answers,
        );
        assert_eq!(answers, vec![false; 11]);
    }

    /// Rays with a direction component of -0.0 get the answers of the same rays with +0.0,
    /// from every query, and those hit what brute force over the triangles hits. (Before,
    /// obvhs's inverse direction and the traversals' octant disagreed on the sign of -0.0
    /// and such rays missed every box: a sun's shadow rays with a zero component passed
    /// through everything.)
    #[test]
    fn a_direction_component_of_negative_zero_counts_as_zero() {
        let (scene, b, all) = room_20k();
        let (mut pos, mut neg) = (Vec::new(), Vec::new());
        for (k, s) in random_segments(11, 3000).into_iter().enumerate() {
            let axis = k % 3;
            let mut d = s.dir;
            d[axis] = 0.0;
            let Some(d) = d.try_normalize() else {
                continue;
            };
            let mut minus = d;
            minus[axis] = -0.0;
            pos.push(Segment { dir: d, ..s });
            neg.push(Segment { dir: minus, ..s });
        }
        let mut hits = 0;
        for (k, (&p, &n)) in pos.iter().zip(&neg).enumerate() {
            let want = b.closest_f32(p);
            assert_eq!(b.closest_f32(n), want, "ray {k}");
            assert_eq!(b.closest_f32_scattered(n), want, "ray {k}");
            assert_eq!(b.occluded(&scene, n), want.is_some(), "ray {k}");
            assert_eq!(b.occluded_scattered(&scene, n), want.is_some(), "ray {k}");
            let ray = n.to_ray();
            let brute = all
                .iter()
                .map(|t| hit_distance(t, &ray))
                .fold(f32::INFINITY, f32::min);
            assert_eq!(
                want.map(|w| w.1),
                (brute < ray.tmax).then_some(brute),
                "ray {k}"
            );
            hits += want.is_some() as usize;
        }
        assert!(hits > pos.len() / 2, "{hits} of {}", pos.len());
        let (mut a, mut c) = (Vec::new(), Vec::new());
        b.closest_f32_packets(&pos, &mut a);
        b.closest_f32_packets(&neg, &mut c);
        assert_eq!(
            a.iter().map(|h| h.map(|h| h.1)).collect::<Vec<_>>(),
            c.iter().map(|h| h.map(|h| h.1)).collect::<Vec<_>>()
        );
        b.closest_f32_batch(&pos, &mut a);
        b.closest_f32_batch(&neg, &mut c);
        assert_eq!(a, c);
        let (mut x, mut y) = (Vec::new(), Vec::new());
        b.occluded_batch(&scene, &pos, &mut x);
        b.occluded_batch(&scene, &neg, &mut y);
        assert_eq!(x, y);
        b.occluded_packets(&scene, &pos, &mut Occluder::default(), &mut x);
        b.occluded_packets(&scene, &neg, &mut Occluder::default(), &mut y);
        assert_eq!(x, y);
    }

    /// Every closest-hit query's answer for each of `rays` from tmin 0: packets, one by one,
    /// scattered (in that order), after checking that the batches (interleaved and not)
    /// answer as the packets do.
    fn every_closest(b: &mut Bvh, scene: &Scene, rays: &[Ray64]) -> Vec<[Option<Hit>; 3]> {
        let mut packets = Vec::new();
        b.closest_packets(scene, rays, 0.0, Blend::Sampled, &mut packets);
        assert_eq!(packets.len(), rays.len());
        for interleave in [false, true] {
            b.interleave = interleave;
            let mut batch = Vec::new();
            b.closest_batch(scene, rays, 0.0, &mut batch);
            assert_eq!(batch, packets, "interleave {interleave}");
        }
        rays.iter()
            .zip(packets)
            .map(|(ray, p)| {
                [
                    p,
                    b.closest(scene, ray, 0.0, Blend::Sampled),
                    b.closest_scattered(scene, ray, 0.0),
                ]
            })
            .collect()
    }

    /// Every any-hit query's answer for each of `segments`: batch, packets, one by one,
    /// scattered.
    fn every_occluded(b: &Bvh, scene: &Scene, segments: &[Segment]) -> Vec<[bool; 4]> {
        let (mut batch, mut packets) = (Vec::new(), Vec::new());
        b.occluded_batch(scene, segments, &mut batch);
        b.occluded_packets(scene, segments, &mut Occluder::default(), &mut packets);
        (0..segments.len())
            .map(|k| {
                [
                    batch[k],
                    packets[k],
                    b.occluded(scene, segments[k]),
                    b.occluded_scattered(scene, segments[k]),
                ]
            })
            .collect()
    }

    /// Rays exactly through a quad's diagonals (the shared edge of its two triangles, and the
    /// other one), along the axis, from in front and from behind, hit the quad in every query.
    /// (Before, a ray on the shared edge from the side where both triangles computed a
    /// barycentric of -0.0 passed between them and saw the wall, or nothing.)
    #[test]
    fn rays_along_a_shared_edge_hit_one_of_its_triangles() {
        let scene = fixtures::wall_and_quad(crate::scene::Material::diffuse("q", [0.5; 3]), 0.0);
        let mut b = Bvh::build(&scene);
        let mut rays = Vec::new();
        for s in [-0.25, 0.0, 0.125, 0.375] {
            for (x, y) in [(s, s), (s, -s)] {
                rays.push(Ray64 {
                    origin: DVec3::new(x, y, 0.0),
                    direction: DVec3::Z,
                });
                rays.push(Ray64 {
                    origin: DVec3::new(x, y, 1.5),
                    direction: DVec3::NEG_Z,
                });
            }
        }
        let t_quad = |r: &Ray64| if r.origin.z == 0.0 { 1.0 } else { 0.5 };
        for (k, (ray, hits)) in rays
            .iter()
            .zip(every_closest(&mut b, &scene, &rays))
            .enumerate()
        {
            for h in hits {
                assert_eq!(h.map(|h| h.t), Some(t_quad(ray)), "ray {k} {ray:?}");
            }
        }
        // Shadow rays to 0.75 m past the quad's distance, blocked by the quad alone.
        let segments: Vec<Segment> = rays
            .iter()
            .map(|r| Segment {
                tmax: t_quad(r) as f32 + 0.25,
                ..Segment::of(r, 0.0)
            })
            .collect();
        for (k, answers) in every_occluded(&b, &scene, &segments)
            .into_iter()
            .enumerate()
        {
            assert_eq!(answers, [true; 4], "ray {k}");
        }
    }

    /// A quad (plane at z = 1) in front of a wall (z = 2) whose material is cut away
    /// everywhere (alpha 0 under a cutoff of 0.5) is not there for any query: every ray
    /// through it hits the wall or, as a shadow ray, is blocked by the wall alone; with alpha
    /// 1 the same rays hit the quad.
    #[test]
    fn every_query_passes_through_cut_away_surfaces() {
        use crate::scene::{AlphaMode, Cutout, Material};
        for alpha in [0.0f32, 1.0] {
            let mut quad = Material::diffuse("quad", [0.5; 3]);
            quad.cutout = Some(Cutout {
                alpha,
                map: None,
                mode: AlphaMode::Mask { cutoff: 0.5 },
            });
            let scene = fixtures::wall_and_quad(quad, 0.0);
            let mut b = Bvh::build(&scene);
            // Rays from the origin through the quad, and segments that end before the wall.
            let rays: Vec<Ray64> = (0..40)
                .map(|k| Ray64 {
                    origin: DVec3::ZERO,
                    direction: DVec3::new(0.01 * k as f64 - 0.2, 0.3 - 0.013 * k as f64, 1.0)
                        .normalize(),
                })
                .collect();
            let want_z = if alpha == 0.0 { 2.0 } else { 1.0 };
            let z_of = |h: Option<Hit>, k: usize| {
                let h = h.expect("a hit");
                h.t * rays[k].direction.z
            };
            for (k, hits) in every_closest(&mut b, &scene, &rays).into_iter().enumerate() {
                for h in hits {
                    let z = z_of(h, k);
                    assert!((z - want_z).abs() < 1e-6, "alpha {alpha}, ray {k}: z {z}");
                }
            }
            // Shadow rays: to z = 1.5 (blocked by the quad only if it is there) and to z = 3
            // (blocked by the wall either way).
            for (end, blocked) in [(1.5, alpha == 1.0), (3.0, true)] {
                let segments: Vec<Segment> = rays
                    .iter()
                    .map(|r| {
                        let s = Segment::of(r, 0.0);
                        Segment {
                            tmax: (end / r.direction.z) as f32,
                            ..s
                        }
                    })
                    .collect();
                let answers = every_occluded(&b, &scene, &segments);
                for (k, answers) in answers.into_iter().enumerate() {
                    assert_eq!(answers, [blocked; 4], "alpha {alpha}, to z {end}, ray {k}");
                }
            }
        }
    }

    /// Two semi-transparent quads (BLEND, alpha a, at z = 1 and z = 1.5) in front of the
    /// wall (z = 2): a ray meets the first with probability a, the second with (1 - a) a and
    /// the wall with (1 - a)^2 (independent draws per triangle), every query of a ray giving
    /// the same answer; a shadow ray to z = 1.8 is blocked with probability 1 - (1 - a)^2.
    /// Truth rays ([`Blend::Median`]) meet the quads only where a > 0.5, with no noise.
    #[test]
    fn rays_meet_a_blended_surface_with_probability_its_alpha() {
        use crate::scene::{AlphaMode, Cutout, Material, shapes};
        use glam::Mat4;
        const N: usize = 4000;
        for alpha in [0.3f32, 0.7] {
            let mut quad = Material::diffuse("quad", [0.5; 3]);
            quad.cutout = Some(Cutout {
                alpha,
                map: None,
                mode: AlphaMode::Blend,
            });
            let mut scene = fixtures::wall_and_quad(quad, 0.0);
            let second = Mat4::from_translation(Vec3::new(0.0, 0.0, 1.5))
                * Mat4::from_rotation_x(-std::f32::consts::FRAC_PI_2);
            scene
                .add_local_triangles(shapes::plane([1.0, 1.0], 1, 0), second)
                .unwrap();
            let mut b = Bvh::build(&scene);
            // Rays from spread origins through the middle of the quads, both triangles.
            let rays: Vec<Ray64> = (0..N)
                .map(|k| {
                    let (i, j) = ((k % 63) as f64 / 63.0, (k / 63) as f64 / 64.0);
                    Ray64 {
                        origin: DVec3::new(0.4 * i - 0.2, 0.4 * j - 0.2, 0.0),
                        direction: DVec3::new(0.1 * j - 0.05, 0.05 - 0.1 * i, 1.0).normalize(),
                    }
                })
                .collect();
            let z_of = |h: Option<Hit>, r: &Ray64| h.expect("a hit").t * r.direction.z;
            let mut met = [0usize; 3];
            for (k, hits) in every_closest(&mut b, &scene, &rays).into_iter().enumerate() {
                assert!(hits.iter().all(|h| *h == hits[0]), "alpha {alpha}, ray {k}");
                let z = z_of(hits[0], &rays[k]);
                let layer = [1.0, 1.5, 2.0].iter().position(|l| (z - l).abs() < 1e-6);
                met[layer.unwrap_or_else(|| panic!("ray {k} at z {z}"))] += 1;
            }
            let a = alpha as f64;
            let want = [a, (1.0 - a) * a, (1.0 - a) * (1.0 - a)];
            for (layer, (&m, p)) in met.iter().zip(want).enumerate() {
                let (share, sigma) = (m as f64 / N as f64, (p * (1.0 - p) / N as f64).sqrt());
                assert!(
                    (share - p).abs() < 4.0 * sigma,
                    "alpha {alpha}, layer {layer}: {share} for {p}"
                );
            }
            // Truth rays: one answer, the quad where its alpha is above one half.
            let want_z = if alpha > 0.5 { 1.0 } else { 2.0 };
            let mut packets = Vec::new();
            b.closest_packets(&scene, &rays, 0.0, Blend::Median, &mut packets);
            for (k, (ray, p)) in rays.iter().zip(packets).enumerate() {
                assert_eq!(p, b.closest(&scene, ray, 0.0, Blend::Median), "ray {k}");
                assert!(
                    (z_of(p, ray) - want_z).abs() < 1e-6,
                    "alpha {alpha}, ray {k}"
                );
            }
            // Shadow rays to z = 1.8.
            let segments: Vec<Segment> = rays
                .iter()
                .map(|r| Segment {
                    tmax: (1.8 / r.direction.z) as f32,
                    ..Segment::of(r, 0.0)
                })
                .collect();
            let mut blocked = 0;
            for (k, answers) in every_occluded(&b, &scene, &segments)
                .into_iter()
                .enumerate()
            {
                assert!(answers.iter().all(|&x| x == answers[0]), "ray {k}");
                blocked += answers[0] as usize;
            }
            let p = 1.0 - want[2];
            let share = blocked as f64 / N as f64;
            let sigma = (p * (1.0 - p) / N as f64).sqrt();
            assert!(
                (share - p).abs() < 4.0 * sigma,
                "alpha {alpha}: blocked {share} for {p}"
            );
        }
    }

    #[test]
    fn traversal_agrees_with_obvhs_on_random_rays() {
        let scene = crate::bench::generated_room(20_000);
        let b = Bvh::build(&scene);
        let (mut hits, mut blocked) = (0, 0);
        for (k, segment) in random_segments(7, 20_000).into_iter().enumerate() {
            let ray = segment.to_ray();
            let ours = b.traverse::<false, false>(&ray);
            assert_eq!(b.traverse::<false, true>(&ray), ours, "ray {k}");
            let theirs = obvhs_closest(&b, &ray);
            match (ours, theirs) {
                (Some((_, t)), Some((_, t2))) => {
                    // The same distance (ties between triangles may pick either).
                    assert_eq!(t, t2, "ray {k}: {ours:?} vs {theirs:?}");
                    hits += 1;
                }
                (None, None) => {}
                _ => panic!("ray {k}, {segment:?}: {ours:?} vs obvhs {theirs:?}"),
            }
            let occluded = b.occluded(&scene, segment);
            assert_eq!(b.occluded_scattered(&scene, segment), occluded, "ray {k}");
            let reference = !b
                .bvh
                .ray_traverse_miss(ray, |r, id| b.tris[id].intersect(r));
            assert_eq!(occluded, reference, "ray {k}");
            blocked += occluded as u32;
        }
        assert!(
            hits > 10_000 && blocked > 5_000,
            "{hits} hits, {blocked} blocked"
        );
    }

    #[test]
    fn triangles_in_bvh_order_reuse_the_binary_trees_memory_when_it_fits() {
        let tris = fixtures::soup(301, 4);
        // A reversed order, and every triangle once.
        let order: Vec<u32> = (0..tris.len() as u32).rev().collect();
        let tri = |i: usize| RtTriangle::from(&tris[i]);
        let check = |out: &[RtTriangle]| {
            assert_eq!(out.len(), tris.len());
            for (k, t) in out.iter().enumerate() {
                assert!(*t == tri(tris.len() - 1 - k), "triangle {k}");
            }
        };
        // 404 nodes of 48 bytes are 303 triangles of 64: the same buffer, shrunk to 301.
        let nodes: Vec<Bvh2Node> = vec![Bvh2Node::default(); 404];
        let buffer = nodes.as_ptr() as usize;
        let out = in_bvh_order(&order, tri, nodes);
        check(&out);
        assert_eq!(out.as_ptr() as usize, buffer, "the buffer was not reused");
        assert_eq!(out.capacity(), tris.len());
        // 403 nodes are not a whole number of triangles, 400 too few: new buffers.
        for count in [403, 400] {
            let nodes: Vec<Bvh2Node> = vec![Bvh2Node::default(); count];
            let buffer = nodes.as_ptr() as usize;
            let out = in_bvh_order(&order, tri, nodes);
            check(&out);
            assert_ne!(out.as_ptr() as usize, buffer, "{count} nodes");
        }
    }

    #[test]
    fn the_closest_hit_is_the_brute_force_one() {
        let scene = crate::bench::generated_room(60_000);
        let b = Bvh::build(&scene);
        assert_eq!(b.bvh.primitive_indices.len(), scene.triangles.len());
        let all: Vec<RtTriangle> = scene
            .triangles
            .iter()
            .map(|t| RtTriangle::new(t.p[0].into(), t.p[1].into(), t.p[2].into()))
            .collect();
        let mut rng = crate::sampler::Rng::new(5, 6, 7, 8);
        let mut u = || rng.next_f32() * 2.0 - 1.0;
        for k in 0..200 {
            let o = Vec3::new(4.5 * u(), 1.2 * u(), 6.0 * u());
            let d = Vec3::new(u(), u(), u()).normalize_or(Vec3::Z);
            let segment = Segment::ray(o, d, 1e-4);
            let ray = segment.to_ray();
            let brute = all
                .iter()
                .map(|t| hit_distance(t, &ray))
                .fold(f32::INFINITY, f32::min);
            let ours = b.closest_f32(segment);
            assert_eq!(ours.map(|h| h.1), Some(brute), "ray {k}");
            // The triangle reported is one at that distance.
            let (tri, t) = ours.unwrap();
            assert_eq!(hit_distance(&all[tri as usize], &ray), t, "ray {k}");
        }
    }

    /// Triangle tests obvhs's closest-hit traversal makes over `bvh` for camera rays from the
    /// room's centre (a 256 x 128 equirect) and 4,000 rays between random points.
    fn triangle_tests(bvh: &CwBvh, tris: &[ObTriangle]) -> usize {
        let ordered: Vec<RtTriangle> = bvh
            .primitive_indices
            .iter()
            .map(|&i| RtTriangle::from(&tris[i as usize]))
            .collect();
        let mut tests = 0;
        let mut trace = |o: Vec3, d: Vec3| {
            let mut hit = RayHit::none();
            bvh.ray_traverse(Segment::ray(o, d, 1e-4).to_ray(), &mut hit, |r, id| {
                tests += 1;
                ordered[id].intersect(r)
            });
        };
        for y in 0..128 {
            for x in 0..256 {
                let (lon, lat) = (
                    (x as f32 + 0.5) / 256.0 * std::f32::consts::TAU,
                    (0.5 - (y as f32 + 0.5) / 128.0) * std::f32::consts::PI,
                );
                let d = Vec3::new(lat.cos() * lon.sin(), lat.sin(), lat.cos() * lon.cos());
                trace(Vec3::new(0.0, 0.1, 0.0), d);
            }
        }
        let mut rng = crate::sampler::Rng::new(9, 8, 7, 6);
        let mut u = || rng.next_f32() * 2.0 - 1.0;
        for _ in 0..4000 {
            let o = Vec3::new(4.5 * u(), 1.2 * u(), 6.0 * u());
            trace(o, Vec3::new(u(), u(), u()).normalize_or(Vec3::Z));
        }
        tests
    }

    #[test]
    fn the_build_traces_as_fast_as_obvhs_fast_build() {
        // The work a tree costs rays, counted (triangle tests, the same traversal for both):
        // rigtrace's build against obvhs's whole `fast_build` pipeline on the same room.
        // Here ours made 0.8 % more tests; x instead of z in the Morton code's top bit made
        // 2.3 % more, searching one neighbour in every PLOC round 3 % more.
        let tris = fixtures::room(80_000);
        let (ours, ..) = build_cwbvh(tris.len(), |i| tris[i].aabb());
        let theirs = obvhs::cwbvh::builder::build_cwbvh_from_tris(
            &tris,
            BvhBuildParams::fast_build(),
            &mut Duration::default(),
        );
        let (a, b) = (triangle_tests(&ours, &tris), triangle_tests(&theirs, &tris));
        assert!(
            a as f64 <= 1.02 * b as f64,
            "{a} triangle tests against obvhs's {b}"
        );
    }
}
