//! Benchmark building blocks: generated scenes of a chosen size and traversal-only ray
//! throughput, of camera rays and of the bounce and shadow rays that follow them. The `rigtrace bench` command assembles them into its table.

use std::time::{Duration, Instant};

use glam::{Mat4, Vec3};
use rayon::prelude::*;

use crate::bvh::{Bvh, Segment};
use crate::integrate::{Integrator, RayCount};
use crate::render::Sensor;
use crate::sampler::Rng;
use crate::scene::{ColorSource, Light, Material, Scene, shapes};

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
        emission_map: None,
        glossy: None,
        cutout: None,
        normal_map: None,
        unlit: false,
    });
    let ball = scene.add_material(Material::diffuse("ball", [0.6, 0.3, 0.2]));
    let room = scene.add_object("room");
    let mut tris = shapes::cuboid([10.0, 3.0, 13.5], wall, room);
    // Normals pointing inward do not matter: shading is two-sided.
    for t in &mut tris {
        t.n = t.n.map(|n| -n);
    }
    scene
        .add_local_triangles(tris, Mat4::from_translation(Vec3::new(0.5, 0.1, 0.75)))
        .expect("the room lies within FAR");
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
                scene
                    .add_local_triangles(
                        shapes::sphere(0.3, segments, ball, obj),
                        Mat4::from_translation(p),
                    )
                    .expect("the room lies within FAR");
            }
        }
    }
    scene.lights.push(crate::scene::Light::Point {
        position: Vec3::new(0.5, -1.0, 0.5),
        intensity: [5.0; 3],
        spot: None,
        range: None,
    });
    scene
}

/// Traversal-only throughput: one closest-hit ray through every pixel centre of `sensor`, no
/// shading, rows in parallel, each row's rays in packets as the renderer traces its camera
/// rays ([`Bvh::closest_f32_packets`]). Returns (rays, hits, wall time).
pub fn primary_rays(bvh: &Bvh, sensor: &dyn Sensor) -> (u64, u64, Duration) {
    let (w, h) = sensor.size();
    let start = Instant::now();
    let (rays, hits) = (0..h)
        .into_par_iter()
        .map(|j| {
            let mut row = Vec::with_capacity(w as usize);
            sensor.centre_rays(j, 0, w, &mut row);
            let segs: Vec<_> = row.iter().flatten().map(|r| Segment::of(r, 0.0)).collect();
            let mut found = Vec::with_capacity(segs.len());
            bvh.closest_f32_packets(&segs, &mut found);
            (segs.len() as u64, found.iter().flatten().count() as u64)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    (rays, hits, start.elapsed())
}

/// Rays of the kinds a path tracer traces after the first hit, prepared from a sensor's view
/// of a scene (see [`SecondaryRays::prepare`]) so that their traversal can be timed alone.
pub struct SecondaryRays {
    /// Bounce rays, traced to the closest hit.
    bounce: Vec<Segment>,
    /// Shadow rays, traced for any hit.
    shadow: Vec<Segment>,
}

/// What a timed batch of rays found: (rays, hits, wall time).
pub type Traced = (u64, u64, Duration);

impl SecondaryRays {
    /// From the first hit of every `stride`-th pixel centre of `sensor` in each direction, a
    /// bounce ray in a cosine-distributed direction about the surface's normal (random numbers
    /// keyed by the pixel, so the set is the same on every run); from each bounce's hit, a
    /// shadow ray to the scene's first light (a point: the segment stopping a relative 1e-4
    /// short of it; a directional light: an infinite ray), unless the light is behind that
    /// surface. Origins are offset along the normal as the integrator offsets them. No light:
    /// no shadow rays.
    pub fn prepare(bvh: &Bvh, scene: &Scene, sensor: &dyn Sensor, stride: u32) -> Self {
        let eps = crate::integrate::RAY_EPSILON;
        let stride = stride.max(1);
        let (w, h) = sensor.size();
        // Offset origin and normal facing `dir` at the closest hit along (o, dir), if any.
        let surface = |o: Vec3, dir: Vec3, hit: Option<(u32, f32)>| {
            let (tri, t) = hit?;
            let p = &scene.triangles[tri as usize].p;
            let mut n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
            if n.dot(dir) > 0.0 {
                n = -n;
            }
            Some((o + dir * t + n * eps, n))
        };
        let bounce: Vec<Segment> = (0..h)
            .step_by(stride as usize)
            .collect::<Vec<_>>()
            .into_par_iter()
            .flat_map_iter(|j| {
                let mut row = Vec::with_capacity(w as usize);
                sensor.centre_rays(j, 0, w, &mut row);
                let mut out = Vec::new();
                for (i, r) in row.iter().enumerate().step_by(stride as usize) {
                    let Some(r) = r else { continue };
                    let (o, d) = (r.origin.as_vec3(), r.direction.as_vec3());
                    let Some((p, n)) = surface(o, d, bvh.closest_f32(Segment::of(r, 0.0))) else {
                        continue;
                    };
                    let mut rng = Rng::new(0, 0xbe9c, j as u64 * w as u64 + i as u64, 0);
                    let wi = crate::bsdf::cosine_sample(n, rng.next_f32(), rng.next_f32());
                    out.push(Segment::ray(p, wi, eps));
                }
                out
            })
            .collect();
        let light = scene.lights.first().copied();
        let shadow = match light {
            None => Vec::new(),
            Some(light) => bounce
                .par_iter()
                .filter_map(|&b| {
                    let (p, n) = surface(b.origin, b.dir, bvh.closest_f32_scattered(b))?;
                    // Towards the light (a spot light's cone is not looked at: these rays
                    // measure traversal, as do the f32 queries, which take cut-away
                    // surfaces for solid).
                    let (wi, len) = match light {
                        Light::Point { position, .. } => {
                            let v = position - p;
                            let len = v.length();
                            (v / len, len * (1.0 - 1e-4))
                        }
                        Light::Directional { direction, .. } => (-direction, f32::INFINITY),
                    };
                    (n.dot(wi) > 0.0).then_some(Segment::new(p, wi, eps, len))
                })
                .collect(),
        };
        SecondaryRays { bounce, shadow }
    }

    /// Traces the bounce rays (closest hit, no shading) on all cores, in batches of 1024 with
    /// [`Bvh::closest_f32_batch`], the query the renderer traces bounces with (but for their
    /// f64 refinement).
    pub fn trace_bounces(&self, bvh: &Bvh) -> Traced {
        count_in_batches(&self.bounce, |chunk| {
            let mut hits = Vec::with_capacity(chunk.len());
            bvh.closest_f32_batch(chunk, &mut hits);
            hits.iter().filter(|h| h.is_some()).count()
        })
    }

    /// Traces the shadow rays (any hit) on all cores, in batches of 1024 with
    /// [`Bvh::occluded_batch`], the query the renderer traces those of bounce hits with; hits
    /// are blocked rays.
    pub fn trace_shadows(&self, scene: &Scene, bvh: &Bvh) -> Traced {
        count_in_batches(&self.shadow, |chunk| {
            let mut blocked = Vec::with_capacity(chunk.len());
            bvh.occluded_batch(scene, chunk, &mut blocked);
            blocked.iter().filter(|&&b| b).count()
        })
    }
}

/// Runs `hits` over batches of 1024 of `rays` on all cores, timed: (rays, how many hit, wall
/// time).
fn count_in_batches(rays: &[Segment], hits: impl Fn(&[Segment]) -> usize + Sync) -> Traced {
    let start = Instant::now();
    let n: u64 = rays.par_chunks(1024).map(|c| hits(c) as u64).sum();
    (rays.len() as u64, n, start.elapsed())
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

/// Peak resident memory of this process in bytes (Linux `VmHWM`), if known: since the start,
/// or since the last [`reset_peak_rss`] that succeeded.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Starts a new peak for [`peak_rss_bytes`], so that it measures one piece of work: first
/// hands the allocator's free memory back to the system (glibc's `malloc_trim`), so that what
/// earlier work freed does not count, then resets the peak to the memory resident now
/// (Linux 4.0 and later, `/proc/self/clear_refs`). Returns whether the peak was reset; where
/// it was not, [`peak_rss_bytes`] goes on reporting the process's peak.
pub fn reset_peak_rss() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free memory to the system; it takes no pointers.
    unsafe {
        libc::malloc_trim(0);
    }
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Ray64;
    use glam::DVec3;

    /// Equirect rays from one point: longitude across, latitude down.
    struct FromPoint(DVec3, u32);

    impl Sensor for FromPoint {
        fn size(&self) -> (u32, u32) {
            (2 * self.1, self.1)
        }
        fn ray(&self, x: f64, y: f64) -> Option<Ray64> {
            let lon = x / (2 * self.1) as f64 * std::f64::consts::TAU;
            let lat = (y / self.1 as f64 - 0.5) * std::f64::consts::PI;
            Some(Ray64 {
                origin: self.0,
                direction: DVec3::new(lat.cos() * lon.sin(), lat.sin(), lat.cos() * lon.cos()),
            })
        }
    }

    fn closed_box() -> Scene {
        let mut scene = Scene::empty("<box>");
        let m = scene.add_material(Material::diffuse("m", [0.5; 3]));
        let o = scene.add_object("box");
        scene
            .add_local_triangles(shapes::cuboid([4.0, 3.0, 5.0], m, o), Mat4::IDENTITY)
            .unwrap();
        scene.lights.push(Light::Point {
            position: Vec3::new(1.0, -1.0, 1.5),
            intensity: [1.0; 3],
            spot: None,
            range: None,
        });
        scene
    }

    #[test]
    fn in_a_closed_convex_box_every_bounce_hits_and_no_shadow_ray_is_blocked() {
        let scene = closed_box();
        let bvh = Bvh::build(&scene);
        let rays = SecondaryRays::prepare(&bvh, &scene, &FromPoint(DVec3::ZERO, 100), 1);
        // Every pixel sees a wall; the light is inside, in front of every wall.
        assert_eq!(rays.bounce.len(), 200 * 100);
        assert_eq!(rays.shadow.len(), rays.bounce.len());
        let (n, hits, _) = rays.trace_bounces(&bvh);
        assert_eq!((n, hits), (20_000, 20_000));
        let (n, blocked, _) = rays.trace_shadows(&scene, &bvh);
        assert_eq!((n, blocked), (20_000, 0));
        // Shadow rays end just short of the light.
        for s in &rays.shadow {
            let end = s.origin + s.dir * s.tmax;
            assert!((end - Vec3::new(1.0, -1.0, 1.5)).length() < 1e-3, "{end}");
        }
    }

    #[test]
    fn bounce_directions_are_cosine_distributed_about_the_surface() {
        let scene = closed_box();
        let bvh = Bvh::build(&scene);
        let rays = SecondaryRays::prepare(&bvh, &scene, &FromPoint(DVec3::ZERO, 200), 1);
        // Each origin lies on a wall (offset inward by 2e-4 m); the inward normal there is the
        // axis of the wall it is nearest to. Under the density cos/pi, E[cos] = 2/3 and
        // E[cos^2] = 1/2.
        let half = Vec3::new(2.0, 1.5, 2.5);
        let (mut c1, mut c2, mut k) = (0.0f64, 0.0f64, 0usize);
        for &Segment {
            origin: o, dir: d, ..
        } in &rays.bounce
        {
            let gap = half - o.abs();
            // Points within a millimetre of an edge could belong to either wall.
            if gap.cmplt(Vec3::splat(1e-3)).bitmask().count_ones() != 1 {
                continue;
            }
            let axis = gap.min_position();
            assert!(gap[axis] > 1e-4 && gap[axis] < 3e-4, "{o}");
            let mut n = Vec3::ZERO;
            n[axis] = -o[axis].signum();
            let c = n.dot(d) as f64;
            assert!(c > 0.0, "{d} leaves the room at {o}");
            c1 += c;
            c2 += c * c;
            k += 1;
        }
        assert!(
            k > rays.bounce.len() * 99 / 100,
            "{k} of {}",
            rays.bounce.len()
        );
        let k = k as f64;
        assert!((c1 / k - 2.0 / 3.0).abs() < 0.005, "E[cos] = {}", c1 / k);
        assert!((c2 / k - 0.5).abs() < 0.005, "E[cos^2] = {}", c2 / k);
    }

    #[test]
    fn spheres_between_walls_and_light_block_some_shadow_rays() {
        let scene = generated_room(5_000);
        let bvh = Bvh::build(&scene);
        let rays = SecondaryRays::prepare(&bvh, &scene, &FromPoint(DVec3::ZERO, 64), 2);
        let (n, hits, _) = rays.trace_bounces(&bvh);
        assert_eq!(hits, n, "the room is closed");
        let (n, blocked, _) = rays.trace_shadows(&scene, &bvh);
        assert!(blocked > n / 20 && blocked < n, "{blocked} of {n} blocked");
    }
}
