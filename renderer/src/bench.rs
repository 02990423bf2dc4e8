//! Benchmark building blocks: generated scenes of a chosen size and traversal-only ray
//! throughput. The `rigtrace bench` command assembles them into its table.

use std::time::{Duration, Instant};

use glam::{Mat4, Vec3};
use rayon::prelude::*;

use crate::bvh::Bvh;
use crate::integrate::{Integrator, RayCount};
use crate::render::Sensor;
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

/// Traversal-only throughput: one closest-hit ray through every pixel centre of `sensor`, no
/// shading, rows in parallel. Returns (rays, hits, wall time).
pub fn primary_rays(bvh: &Bvh, sensor: &dyn Sensor) -> (u64, u64, Duration) {
    let (w, h) = sensor.size();
    let start = Instant::now();
    let (rays, hits) = (0..h)
        .into_par_iter()
        .map(|j| {
            let (mut rays, mut hits) = (0u64, 0u64);
            let mut row = Vec::with_capacity(w as usize);
            sensor.centre_rays(j, 0, w, &mut row);
            for r in row.iter().flatten() {
                rays += 1;
                let (o, d) = (r.origin.as_vec3(), r.direction.as_vec3());
                hits += bvh.closest_f32(o, d, 0.0, f32::INFINITY).is_some() as u64;
            }
            (rays, hits)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    (rays, hits, start.elapsed())
}

/// A full render of `sensor` (shading, shadow rays, bounces; no files). Returns the rays traced
/// and the wall time.
pub fn full_render(
    scene: &crate::scene::Scene,
    bvh: &Bvh,
    sensor: &dyn Sensor,
    settings: &crate::render::RenderSettings,
) -> (RayCount, Duration) {
    let integrator = Integrator::new(scene, bvh, settings.bounces);
    let start = Instant::now();
    let (_, count) = crate::render::render(&integrator, sensor, 0, 0, settings, &|| {});
    (count, start.elapsed())
}

/// Peak resident memory of this process in bytes (Linux `VmHWM`), if known.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}
