//! The one place that knows obvhs: a CWBVH over every triangle of a scene, closest hit and
//! any-hit (shadow) queries. One BVH per scene, shared by all threads (`&Bvh` is `Sync`;
//! traversal allocates nothing).
//!
//! Hits are refined in f64: the BVH finds the triangle in f32, then the distance and
//! barycentrics are recomputed against that triangle with the f64 ray, so truth passes carry
//! the precision of the f64 camera rays rather than of the f32 traversal.

use std::time::{Duration, Instant};

use glam::{DVec3, Vec3, Vec3A};
use obvhs::{
    BvhBuildParams,
    cwbvh::{CwBvh, builder::build_cwbvh_from_tris},
    ray::{Ray, RayHit},
    rt_triangle::RtTriangle,
    triangle::Triangle as ObTriangle,
};

use crate::camera::Ray64;
use crate::scene::Scene;

/// A BVH over a scene's triangles.
pub struct Bvh {
    bvh: CwBvh,
    /// Triangles in BVH order: `tris[i]` is scene triangle `bvh.primitive_indices[i]`.
    tris: Vec<RtTriangle>,
    build_time: Duration,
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

fn to_ray(origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Ray {
    Ray::new(Vec3A::from(origin), Vec3A::from(dir), tmin, tmax)
}

impl Bvh {
    /// Builds the BVH (obvhs `medium_build`, which gave the best traversal per build time).
    pub fn build(scene: &Scene) -> Self {
        let start = Instant::now();
        let tris: Vec<ObTriangle> = scene
            .triangles
            .iter()
            .map(|t| ObTriangle {
                v0: t.p[0].into(),
                v1: t.p[1].into(),
                v2: t.p[2].into(),
            })
            .collect();
        let bvh = build_cwbvh_from_tris(
            &tris,
            BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        let ordered = bvh
            .primitive_indices
            .iter()
            .map(|&i| RtTriangle::from(&tris[i as usize]))
            .collect();
        Bvh {
            bvh,
            tris: ordered,
            build_time: start.elapsed(),
        }
    }

    /// Wall time the build took.
    pub fn build_time(&self) -> Duration {
        self.build_time
    }

    /// Bytes held by the BVH nodes, index array and BVH-ordered triangles.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of_val(&self.bvh.nodes[..])
            + std::mem::size_of_val(&self.bvh.primitive_indices[..])
            + std::mem::size_of_val(&self.tris[..])
    }

    /// Closest triangle hit in f32 along `origin + t dir`, t in [tmin, tmax]: (scene triangle,
    /// t). Traversal only; used by the benchmark and by [`Bvh::closest`].
    #[inline]
    pub fn closest_f32(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Option<(u32, f32)> {
        let ray = to_ray(origin, dir, tmin, tmax);
        let mut hit = RayHit::none();
        if self
            .bvh
            .ray_traverse(ray, &mut hit, |r, id| self.tris[id].intersect(r))
        {
            Some((self.bvh.primitive_indices[hit.primitive_id as usize], hit.t))
        } else {
            None
        }
    }

    /// Closest hit of a world ray beyond `tmin` metres, refined in f64 against the scene's
    /// triangle.
    pub fn closest(&self, scene: &Scene, ray: &Ray64, tmin: f32) -> Option<Hit> {
        let (tri, t32) = self.closest_f32(
            ray.origin.as_vec3(),
            ray.direction.as_vec3(),
            tmin,
            f32::INFINITY,
        )?;
        let p = scene.triangles[tri as usize].p.map(|v| v.as_dvec3());
        Some(match refine(ray, p) {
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
        })
    }

    /// Whether anything lies along `origin + t dir` for t in (tmin, tmax) (any hit, early exit).
    #[inline]
    pub fn occluded(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> bool {
        !self
            .bvh
            .ray_traverse_miss(to_ray(origin, dir, tmin, tmax), |r, id| {
                self.tris[id].intersect(r)
            })
    }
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
