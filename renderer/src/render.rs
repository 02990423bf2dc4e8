//! The image loop shared by every output: anything that maps continuous image coordinates to
//! world rays (a [`Sensor`]: a rig camera, a panorama) is rendered over 32 x 32 tiles with
//! rayon. Each pixel gets its colour (antialiased over the pixel with `spp` jittered rays) and
//! its point-sampled truth (the exact ray through its centre). Random numbers depend only on
//! (frame, stream, pixel, sample), so output is bit-identical whatever the thread count.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use glam::{DAffine3, DVec2, DVec3};
use rayon::prelude::*;

use crate::bvh::{Blend, Bvh, Hit};
use crate::camera::Ray64;
use crate::error::Result;
use crate::film::Film;
use crate::integrate::{Integrator, RayCount};
use crate::sampler::Rng;
use crate::scene::Scene;

/// Progress of a long render, reported after every tile.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Tiles finished so far, over all frames and images.
    pub tiles_done: usize,
    /// Tiles in all.
    pub tiles_total: usize,
    /// The frame being rendered.
    pub frame: u32,
    /// Index of the image (camera) being rendered.
    pub image: usize,
}

/// Counts finished tiles and reports [`Progress`].
pub struct TileCounter<'a> {
    done: AtomicUsize,
    total: usize,
    report: &'a (dyn Fn(Progress) + Sync),
}

impl<'a> TileCounter<'a> {
    /// A counter of `total` tiles that reports to `report`.
    pub fn new(total: usize, report: &'a (dyn Fn(Progress) + Sync)) -> Self {
        TileCounter {
            done: AtomicUsize::new(0),
            total,
            report,
        }
    }

    /// One more tile of image `image` of `frame` is done.
    pub fn tick(&self, frame: u32, image: usize) {
        let tiles_done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        (self.report)(Progress {
            tiles_done,
            tiles_total: self.total,
            frame,
            image,
        });
    }
}

/// What a render did.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stats {
    /// Pixels rendered.
    pub pixels: u64,
    /// Rays traced.
    pub rays: RayCount,
    /// Wall time of the whole command, files included.
    pub time: Duration,
    /// Time spent building BVHs.
    pub bvh_time: Duration,
}

/// Calls `each(frame, integrator, world_from_rig)` for every frame, with the scene posed at
/// time `frame / frames_per_second`: moving objects moved (and the BVH rebuilt), the rig
/// placed along its track. Without moving objects the BVH is built once.
///
/// # Errors
/// A frame whose motion puts a vertex or light beyond [`crate::scene::FAR`] (which
/// [`Scene::check_frames`] finds before anything is written), then whatever `each` returns.
pub fn for_each_frame(
    scene: &mut Scene,
    frames: &[u32],
    frames_per_second: f64,
    settings: &RenderSettings,
    stats: &mut Stats,
    mut each: impl FnMut(u32, &Integrator, DAffine3) -> Result<()>,
) -> Result<()> {
    let mut bvh: Option<Bvh> = None;
    for &frame in frames {
        let t = frame as f64 / frames_per_second;
        scene.set_time(t)?;
        if bvh.is_none() || !scene.animated.is_empty() {
            // The last frame's tree goes first, so that the two are never held at once (with
            // the 1M room rebuilt six times, the peak resident memory went from 341 MB to
            // 252-271 MB; the builds took as long).
            drop(bvh.take());
            let b = Bvh::build(scene);
            stats.bvh_time += b.build_time();
            bvh = Some(b);
        }
        let bvh = bvh.as_ref().expect("built above");
        let integrator = Integrator::new(scene, bvh, settings.bounces);
        each(frame, &integrator, scene.world_from_rig(t))?;
    }
    Ok(())
}

/// Tile edge in pixels.
pub const TILE: u32 = 32;

/// Camera rays whose paths a tile advances together (see [`Integrator::radiance_batch`]):
/// whole rows of the tile, as many as fit (at least one). At 1 spp a tile's 1024 samples fit
/// whole either way; at 16 spp (the 100 k room's 1024 ODS frame, 2 bounces, render only, two
/// runs each) 4096 took 12.0-12.6 s, 1024 took 13.2-13.3 s and 16384 (a whole tile) 15.3 s.
const BATCH: usize = 4096;

/// How to render.
#[derive(Clone, Copy, Debug)]
pub struct RenderSettings {
    /// Colour samples per pixel (>= 1).
    pub spp: u32,
    /// Indirect bounces after the first hit (0 = direct lighting only).
    pub bounces: u32,
    /// Compression of the EXR files written.
    pub exr_compression: crate::io::ExrCompression,
}

/// Something that sees the world through an image.
pub trait Sensor: Sync {
    /// Image width and height in pixels.
    fn size(&self) -> (u32, u32);
    /// The world ray at continuous image coordinates (pixel (i, j) is centred at
    /// (i + 0.5, j + 0.5)), `None` where the sensor sees nothing.
    fn ray(&self, x: f64, y: f64) -> Option<Ray64>;
    /// The rays at the continuous image coordinates `points`, appended to `out`: exactly
    /// `ray(p.x, p.y)` for each (sensors override this to overlap the work of many rays).
    fn rays(&self, points: &[DVec2], out: &mut Vec<Option<Ray64>>) {
        out.extend(points.iter().map(|p| self.ray(p.x, p.y)));
    }
    /// The rays through the centres of pixels `i0..i1` of row `j`, appended to `out`: exactly
    /// `ray(i + 0.5, j + 0.5)` for each (sensors override this to share work along a row).
    fn centre_rays(&self, j: u32, i0: u32, i1: u32, out: &mut Vec<Option<Ray64>>) {
        let mut points = [DVec2::ZERO; TILE as usize];
        for start in (i0..i1).step_by(TILE as usize) {
            let n = (i1 - start).min(TILE) as usize;
            for (k, p) in points[..n].iter_mut().enumerate() {
                *p = DVec2::new((start + k as u32) as f64 + 0.5, j as f64 + 0.5);
            }
            self.rays(&points[..n], out);
        }
    }
    /// The world-space unit vector along which the sensor measures depth (a camera's optical
    /// axis), if it has one: then [`render`] fills [`Film::z`] with each centre hit's distance
    /// along it.
    fn depth_axis(&self) -> Option<DVec3> {
        None
    }
}

/// Number of tiles of an image.
pub fn tile_count(width: u32, height: u32) -> usize {
    (width.div_ceil(TILE) * height.div_ceil(TILE)) as usize
}

fn tiles(width: u32, height: u32) -> Vec<(u32, u32, u32, u32)> {
    let mut out = Vec::with_capacity(tile_count(width, height));
    for y in (0..height).step_by(TILE as usize) {
        for x in (0..width).step_by(TILE as usize) {
            out.push((x, y, (x + TILE).min(width), (y + TILE).min(height)));
        }
    }
    out
}

struct Pixel {
    color: [f32; 3],
    distance: f32,
    /// Distance along the sensor's depth axis (NaN where there is no axis or no centre ray).
    z: f32,
    normal: [f32; 3],
    object: u32,
    valid: f32,
}

/// Renders `sensor`. `frame` and `stream` (a camera's [`crate::sampler::camera_stream`], or
/// a panorama's own number) key the random numbers; `on_tile` is called after each tile.
///
/// A tile is rendered a batch of whole rows at a time (`BATCH` samples or one row): first
/// their rays, the centre rays and every sample's jittered ray, with [`Sensor::centre_rays`]
/// and [`Sensor::rays`] (a camera computes those in stages, 2.7x faster than one by one); then
/// the samples' first hits and the centre rays' in packets of neighbours
/// ([`Integrator::first_hits`]), then all the paths together with
/// [`Integrator::radiance_batch`], then each pixel's truth from its centre ray's hit. Each
/// sample keeps its own random stream, so the images are those of one path at a time.
pub fn render(
    integrator: &Integrator,
    sensor: &dyn Sensor,
    frame: u32,
    stream: u32,
    settings: &RenderSettings,
    on_tile: &(dyn Fn() + Sync),
) -> (Film, RayCount) {
    let (w, h) = sensor.size();
    let axis = sensor.depth_axis();
    let mut film = Film::new(w, h);
    if axis.is_some() {
        film.z = vec![f32::NAN; film.color.len()];
    }
    // Each finished tile is copied into the film at once, under the lock. Collecting every
    // tile first and copying them after held up to 90 MB more at the 2048 ODS frame's peak
    // and cost 25 k more page faults (27 k in a 1920x1440 camera).
    let film = std::sync::Mutex::new(film);
    // One tile per job: rayon otherwise hands out runs of tiles that a thread renders
    // without offering any to steal, and the last run kept one core idle for 0.15 s of a
    // 1.8 s camera render.
    let total = tiles(w, h)
        .into_par_iter()
        .with_max_len(1)
        .map(|(x0, y0, x1, y1)| {
            let mut count = RayCount::default();
            let tw = (x1 - x0) as usize;
            let spp = settings.spp as usize;
            // Rows rendered together: their paths advance as one batch.
            let rows = (BATCH / (tw * spp.max(1))).max(1) as u32;
            let mut px = Vec::with_capacity(tw * (y1 - y0) as usize);
            let n = tw * rows as usize;
            let mut centres = Vec::with_capacity(n);
            let mut streams = Vec::with_capacity(n * spp);
            let mut points = Vec::with_capacity(n * spp);
            let mut samples = Vec::with_capacity(n * spp);
            let mut paths = Vec::with_capacity(n * spp);
            let mut traced = Vec::with_capacity(n * spp);
            let mut hits = Vec::with_capacity(n * spp);
            let mut colours = Vec::with_capacity(n * spp);
            let mut rngs = Vec::with_capacity(n * spp);
            for j0 in (y0..y1).step_by(rows as usize) {
                centres.clear();
                streams.clear();
                points.clear();
                samples.clear();
                for j in j0..(j0 + rows).min(y1) {
                    sensor.centre_rays(j, x0, x1, &mut centres);
                    // Every sample's random stream and jittered position.
                    for i in x0..x1 {
                        let index = j as u64 * w as u64 + i as u64;
                        for s in 0..settings.spp {
                            let mut rng = Rng::new(frame, stream, index, s);
                            let (jx, jy) = (rng.next_f64(), rng.next_f64());
                            points.push(DVec2::new(i as f64 + jx, j as f64 + jy));
                            streams.push(rng);
                        }
                    }
                }
                // Their rays at once, their first hits in packets of neighbours (coherent),
                // then their paths together.
                sensor.rays(&points, &mut samples);
                traced.clear();
                rngs.clear();
                for (ray, rng) in samples.iter().zip(streams.drain(..)) {
                    if let Some(ray) = ray {
                        traced.push(*ray);
                        rngs.push(rng);
                    }
                }
                integrator.first_hits(&traced, Blend::Sampled, &mut hits);
                paths.clear();
                paths.extend(traced.iter().copied().zip(hits.iter().copied()));
                // The pixel centres' first hits, for the truth passes.
                traced.clear();
                traced.extend(centres.iter().flatten());
                integrator.first_hits(&traced, Blend::Median, &mut hits);
                let mut centre_hits = hits.iter();
                colours.clear();
                colours.resize(paths.len(), [0.0; 3]);
                integrator.radiance_batch(&paths, &mut rngs, &mut colours, &mut count);
                let mut colour = colours.iter();
                for (k, centre) in centres.iter().enumerate() {
                    let mut sum = [0.0f64; 3];
                    for _ in samples[k * spp..(k + 1) * spp].iter().flatten() {
                        let c = colour.next().expect("a colour per sample ray");
                        for (s, &c) in sum.iter_mut().zip(c) {
                            *s += c as f64;
                        }
                    }
                    let centre = centre.as_ref().map(|ray| {
                        let hit = centre_hits.next().expect("a hit or none per centre ray");
                        (ray, *hit)
                    });
                    let mut p = truth_pixel(integrator, (centre, axis), &mut count);
                    p.color = sum.map(|v| (v / settings.spp as f64) as f32);
                    px.push(p);
                }
            }
            put_tile(
                &mut film.lock().expect("no tile panics holding the film"),
                (x0, y0, x1),
                &px,
            );
            on_tile();
            count
        })
        .reduce(RayCount::default, |mut a, b| {
            a.add(b);
            a
        });
    let film = film.into_inner().expect("no tile panics holding the film");
    (film, total)
}

/// Writes the pixels of the tile from `(x0, y0)` to column `x1` (row by row, as [`render`]
/// makes them) into `film`; its Z pass too, if the film has one.
fn put_tile(film: &mut Film, (x0, y0, x1): (u32, u32, u32), px: &[Pixel]) {
    let (w, tw) = (film.width as usize, (x1 - x0) as usize);
    for (r, row) in px.chunks(tw).enumerate() {
        let start = (y0 as usize + r) * w + x0 as usize;
        for (k, p) in (start..start + tw).zip(row) {
            film.color[k] = p.color;
            film.distance[k] = p.distance;
            film.normal[k] = p.normal;
            film.object[k] = p.object;
            film.valid[k] = p.valid;
            if let Some(z) = film.z.get_mut(k) {
                *z = p.z;
            }
        }
    }
}

/// A pixel's truth from its centre ray and that ray's first hit (`None`: the sensor sees
/// nothing there); its colour is left black.
fn truth_pixel(
    integrator: &Integrator,
    (centre, axis): (Option<(&Ray64, Option<Hit>)>, Option<DVec3>),
    count: &mut RayCount,
) -> Pixel {
    let mut out = Pixel {
        color: [0.0; 3],
        distance: f32::NAN,
        z: f32::NAN,
        normal: [0.0; 3],
        object: 0,
        valid: 0.0,
    };
    if let Some((ray, hit)) = centre {
        count.primary += 1;
        let truth = integrator.truth_of_hit(ray, hit);
        out.valid = 1.0;
        out.distance = truth.distance as f32;
        if let Some(a) = axis {
            out.z = if truth.distance.is_finite() {
                (truth.distance * a.dot(ray.direction)) as f32
            } else {
                f32::INFINITY
            };
        }
        out.normal = truth.normal.to_array();
        out.object = truth.object;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Material, shapes};
    use glam::{Mat4, Vec3};

    /// Five pixels in a row, rays from the origin: pixel 0 sees nothing, the others look
    /// along the directions below. `axis`: the depth axis, if any.
    struct Row(Option<DVec3>);

    const DIRS: [[f64; 3]; 4] = [
        [0.0, 1.0, 0.0],  // straight down to the floor, 1 m
        [0.3, 1.0, 0.2],  // down and aside, onto the floor
        [0.0, -1.0, 0.0], // up: nothing
        [1.0, 0.1, 0.0],  // meets the floor's plane 10 m away, beyond its edge
    ];

    impl Sensor for Row {
        fn size(&self) -> (u32, u32) {
            (5, 1)
        }
        fn ray(&self, x: f64, _y: f64) -> Option<Ray64> {
            let i = x.floor() as usize;
            (i >= 1).then(|| Ray64 {
                origin: DVec3::ZERO,
                direction: DVec3::from_array(DIRS[i - 1]).normalize(),
            })
        }
        fn depth_axis(&self) -> Option<DVec3> {
            self.0
        }
    }

    /// An 8 x 8 view from the origin into a cone of about 0.2 rad around +z.
    struct Grid;

    impl Sensor for Grid {
        fn size(&self) -> (u32, u32) {
            (8, 8)
        }
        fn ray(&self, x: f64, y: f64) -> Option<Ray64> {
            Some(Ray64 {
                origin: DVec3::ZERO,
                direction: DVec3::new(0.05 * x - 0.2, 0.05 * y - 0.2, 1.0).normalize(),
            })
        }
    }

    /// A semi-transparent emissive quad (BLEND, alpha a, emission 4, at z = 1) over an
    /// emissive wall (emission 1, at z = 2), both black otherwise: each pixel's samples
    /// average to 4 a + (1 - a), the pixels differing by their noise, while the truth is
    /// one answer everywhere: the wall for a = 0.25, the quad for a = 0.75.
    #[test]
    fn a_blended_surface_averages_over_samples_and_is_seen_by_truth_past_half_alpha() {
        use crate::scene::{AlphaMode, Cutout};
        for alpha in [0.25f32, 0.75] {
            let mut quad = Material::diffuse("quad", [0.0; 3]);
            quad.emission = [4.0; 3];
            quad.cutout = Some(Cutout {
                alpha,
                map: None,
                mode: AlphaMode::Blend,
            });
            let mut scene = crate::bvh::fixtures::wall_and_quad(quad, 0.0);
            scene.materials[0] = Material::diffuse("wall", [0.0; 3]);
            scene.materials[0].emission = [1.0; 3];
            let bvh = Bvh::build(&scene);
            let integrator = Integrator::new(&scene, &bvh, 0);
            let settings = RenderSettings {
                spp: 64,
                bounces: 0,
                exr_compression: Default::default(),
            };
            let (film, _) = render(&integrator, &Grid, 0, 0, &settings, &|| {});
            let want = 4.0 * alpha as f64 + (1.0 - alpha as f64);
            let colours: Vec<f64> = film.color.iter().map(|c| c[0] as f64).collect();
            let mean = colours.iter().sum::<f64>() / colours.len() as f64;
            // Per sample the variance is 9 a (1 - a); 4096 samples in all.
            let sigma = (9.0 * (alpha * (1.0 - alpha)) as f64 / 4096.0).sqrt();
            assert!(
                (mean - want).abs() < 4.0 * sigma,
                "alpha {alpha}: {mean} for {want}"
            );
            assert!(colours.iter().any(|&c| (c - colours[0]).abs() > 0.1));
            let z = if alpha > 0.5 { 1.0 } else { 2.0 };
            for (k, &d) in film.distance.iter().enumerate() {
                let ray = Grid
                    .ray((k % 8) as f64 + 0.5, (k / 8) as f64 + 0.5)
                    .unwrap();
                let want = z / ray.direction.z;
                assert!(
                    (d as f64 - want).abs() < 1e-5,
                    "alpha {alpha}, pixel {k}: {d}"
                );
            }
        }
    }

    #[test]
    fn z_is_the_distance_along_the_depth_axis_inf_for_no_hit_nan_for_no_ray() {
        let mut scene = Scene::empty("<floor>");
        let m = scene.add_material(Material::diffuse("m", [0.5; 3]));
        let o = scene.add_object("floor");
        // The floor: y = 1 (1 m below the origin in the y-down world), 4 m x 4 m.
        scene
            .add_local_triangles(
                shapes::plane([4.0, 4.0], m, o),
                Mat4::from_translation(Vec3::new(0.0, 1.0, 0.0)),
            )
            .unwrap();
        let bvh = Bvh::build(&scene);
        let integrator = Integrator::new(&scene, &bvh, 0);
        let settings = RenderSettings {
            spp: 1,
            bounces: 0,
            exr_compression: Default::default(),
        };
        let axis = DVec3::new(0.3, 0.2, 1.0).normalize();
        let (film, _) = render(&integrator, &Row(Some(axis)), 0, 0, &settings, &|| {});
        assert!(film.z[0].is_nan() && film.valid[0] == 0.0);
        // Hits on the floor: p = t d with t = 1 / d.y; z = p . axis.
        for i in [1, 2] {
            let d = DVec3::from_array(DIRS[i - 1]).normalize();
            let z = (d / d.y).dot(axis);
            assert!(
                (film.z[i] as f64 - z).abs() < 1e-6,
                "pixel {i}: {} vs {z}",
                film.z[i]
            );
        }
        assert_eq!(film.z[3], f32::INFINITY);
        assert_eq!(film.z[4], f32::INFINITY);
        // No depth axis: no Z pass.
        let (film, _) = render(&integrator, &Row(None), 0, 0, &settings, &|| {});
        assert!(film.z.is_empty());
    }
}
