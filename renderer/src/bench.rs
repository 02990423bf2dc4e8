//! Benchmark building blocks: generated scenes of a chosen size and traversal-only ray
//! throughput. The `rigtrace bench` command assembles them into its table.

use std::time::{Duration, Instant};

use glam::{DVec2, Mat4, Vec3};
use rayon::prelude::*;

use crate::bvh::Bvh;
use crate::camera::Camera;
use crate::scene::{ColorSource, Material, Scene, shapes};

/// A closed room (10 x 3 x 13.5 m, as in the default scene) filled with a grid of spheres
/// until it holds about `target_triangles` triangles. Deterministic.
pub fn generated_room(target_triangles: usize) -> Scene {
    let mut scene = Scene::empty(format!("<generated room, ~{target_triangles} triangles>"));
    let wall = scene.add_material(Material {
        name: "wall".into(),
        base: ColorSource::Checker {
            a: [0.8; 3],
            b: [0.4; 3],
            scale: 0.5,
        },
        emission: [0.0; 3],
        glossy: None,
    });
    let ball = scene.add_material(Material::diffuse("ball", [0.6, 0.3, 0.2]));
    let room = scene.add_object("room");
    let mut tris = shapes::cuboid([10.0, 3.0, 13.5], wall, room);
    // Normals pointing inward do not matter: shading is two-sided.
    for t in &mut tris {
        t.n = t.n.map(|n| -n);
    }
    scene.add_local_triangles(tris, Mat4::from_translation(Vec3::new(0.5, 0.1, 0.75)));
    // Spheres on a 3D grid, leaving the centre free.
    let remaining = target_triangles.saturating_sub(12);
    let per_axis = 6usize;
    let count = per_axis * per_axis * 3;
    let per_sphere = (remaining / count).max(32);
    // A UV sphere with s segments has about s^2 triangles.
    let segments = ((per_sphere as f64).sqrt().round() as u32).max(8);
    let obj = scene.add_object("balls");
    for iy in 0..3 {
        for iz in 0..per_axis {
            for ix in 0..per_axis {
                let p = Vec3::new(
                    -3.5 + ix as f32 * 1.6,
                    -0.9 + iy as f32 * 1.0,
                    -5.0 + iz as f32 * 2.3,
                );
                if p.length() < 1.0 {
                    continue;
                }
                scene.add_local_triangles(
                    shapes::sphere(0.3, segments, ball, obj),
                    Mat4::from_translation(p),
                );
            }
        }
    }
    scene.lights.push(crate::scene::Light::Point {
        position: Vec3::new(0.5, -1.0, 0.5),
        intensity: [5.0; 3],
    });
    scene
}

/// Traversal-only throughput: closest-hit rays through every pixel centre of `camera`,
/// no shading. Returns (rays, hits, wall time).
pub fn camera_primary_rays(bvh: &Bvh, camera: &Camera) -> (u64, u64, Duration) {
    let (w, h) = camera.size();
    let start = Instant::now();
    let (rays, hits) = (0..h)
        .into_par_iter()
        .map(|j| {
            let (mut rays, mut hits) = (0u64, 0u64);
            for i in 0..w {
                if let Some(r) = camera.ray(DVec2::new(i as f64 + 0.5, j as f64 + 0.5)) {
                    rays += 1;
                    let o = r.origin.as_vec3();
                    let d = r.direction.as_vec3();
                    hits += bvh.closest_f32(o, d, 0.0, f32::INFINITY).is_some() as u64;
                }
            }
            (rays, hits)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    (rays, hits, start.elapsed())
}

/// Traversal-only throughput of a mono equirectangular panorama of `width x width / 2` from
/// the origin (panorama convention of spec section 4). Returns (rays, hits, wall time).
pub fn equirect_primary_rays(bvh: &Bvh, width: u32) -> (u64, u64, Duration) {
    let height = width / 2;
    let start = Instant::now();
    let (rays, hits) = (0..height)
        .into_par_iter()
        .map(|j| {
            let phi = std::f64::consts::PI * (1.0 - (j as f64 + 0.5) / height as f64);
            let (sp, cp) = phi.sin_cos();
            let mut hits = 0u64;
            for i in 0..width {
                let theta = std::f64::consts::TAU * (i as f64 + 0.5) / width as f64;
                let (st, ct) = theta.sin_cos();
                let d = Vec3::new((st * sp) as f32, cp as f32, (ct * sp) as f32);
                hits += bvh.closest_f32(Vec3::ZERO, d, 0.0, f32::INFINITY).is_some() as u64;
            }
            (width as u64, hits)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    (rays, hits, start.elapsed())
}
