//! Rig captures: what every camera of a rig records of a scene, with exact per-pixel truth.
//! Parallel over 32 x 32 tiles with rayon; each pixel's random numbers depend only on
//! (frame, camera, pixel, sample), so output is bit-identical whatever the thread count.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use glam::DVec2;
use rayon::prelude::*;

use crate::bvh::Bvh;
use crate::camera::Camera;
use crate::error::Result;
use crate::film::Film;
use crate::integrate::{Integrator, RayCount};
use crate::metadata::RigMetadata;
use crate::sampler::Rng;
use crate::scene::Scene;

/// Tile edge in pixels.
pub const TILE: u32 = 32;

/// How to render.
#[derive(Clone, Copy, Debug)]
pub struct RenderSettings {
    /// Colour samples per pixel (>= 1).
    pub spp: u32,
    /// Indirect bounces after the first hit (0 = direct lighting only).
    pub bounces: u32,
    /// Frame number (seeds the random numbers; time = frame / frames_per_second).
    pub frame: u32,
}

/// Progress of a capture, reported after every tile.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Tiles finished over all cameras.
    pub tiles_done: usize,
    /// Tiles over all cameras.
    pub tiles_total: usize,
    /// Index of the camera being rendered.
    pub camera: usize,
}

/// What a capture did.
#[derive(Clone, Copy, Debug, Default)]
pub struct CaptureStats {
    /// Pixels rendered.
    pub pixels: u64,
    /// Rays traced.
    pub rays: RayCount,
    /// Wall time of rendering and writing.
    pub time: Duration,
}

fn tiles(width: u32, height: u32) -> Vec<(u32, u32, u32, u32)> {
    let mut out = Vec::new();
    for y in (0..height).step_by(TILE as usize) {
        for x in (0..width).step_by(TILE as usize) {
            out.push((x, y, (x + TILE).min(width), (y + TILE).min(height)));
        }
    }
    out
}

/// Renders one camera of a rig. `camera_index` seeds its random numbers; `on_tile` is called
/// after each tile.
pub fn render_camera(
    integrator: &Integrator,
    camera: &Camera,
    camera_index: u32,
    settings: &RenderSettings,
    on_tile: &(dyn Fn() + Sync),
) -> (Film, RayCount) {
    let (w, h) = camera.size();
    let rendered: Vec<_> = tiles(w, h)
        .into_par_iter()
        .map(|(x0, y0, x1, y1)| {
            let mut count = RayCount::default();
            let mut px = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
            for j in y0..y1 {
                for i in x0..x1 {
                    px.push(render_pixel(
                        integrator,
                        camera,
                        camera_index,
                        settings,
                        i,
                        j,
                        &mut count,
                    ));
                }
            }
            on_tile();
            ((x0, y0, x1, y1), px, count)
        })
        .collect();
    let mut film = Film::new(w, h);
    let mut total = RayCount::default();
    for ((x0, y0, x1, y1), px, count) in rendered {
        total.add(count);
        let mut k = 0;
        for j in y0..y1 {
            for i in x0..x1 {
                let idx = (j * w + i) as usize;
                let p: &Pixel = &px[k];
                k += 1;
                film.color[idx] = p.color;
                film.distance[idx] = p.distance;
                film.z[idx] = p.z;
                film.normal[idx] = p.normal;
                film.object[idx] = p.object;
                film.valid[idx] = p.valid;
            }
        }
    }
    (film, total)
}

struct Pixel {
    color: [f32; 3],
    distance: f32,
    z: f32,
    normal: [f32; 3],
    object: u32,
    valid: f32,
}

fn render_pixel(
    integrator: &Integrator,
    camera: &Camera,
    camera_index: u32,
    settings: &RenderSettings,
    i: u32,
    j: u32,
    count: &mut RayCount,
) -> Pixel {
    let (w, _) = camera.size();
    let pixel_index = j as u64 * w as u64 + i as u64;
    let mut out = Pixel {
        color: [0.0; 3],
        distance: f32::NAN,
        z: f32::NAN,
        normal: [0.0; 3],
        object: 0,
        valid: 0.0,
    };
    if let Some(ray) = camera.pixel_center_ray(i, j) {
        count.primary += 1;
        let (_, truth) = integrator.truth(&ray);
        out.valid = 1.0;
        out.distance = truth.distance as f32;
        out.z = if truth.distance.is_finite() {
            camera.to_camera(ray.at(truth.distance)).z as f32
        } else {
            f32::INFINITY
        };
        out.normal = truth.normal.to_array();
        out.object = truth.object;
    }
    let mut sum = [0.0f64; 3];
    for s in 0..settings.spp {
        let mut rng = Rng::new(settings.frame, camera_index, pixel_index, s);
        let jitter = DVec2::new(rng.next_f64(), rng.next_f64());
        let Some(ray) = camera.ray(DVec2::new(i as f64, j as f64) + jitter) else {
            continue;
        };
        let c = integrator.radiance(&ray, None, &mut rng, count);
        for k in 0..3 {
            sum[k] += c[k] as f64;
        }
    }
    out.color = sum.map(|v| (v / settings.spp as f64) as f32);
    out
}

/// Renders every camera of `rig` and writes `out/rig.json`, `out/truth.json` and, per camera,
/// `out/<camera>/<frame>.png` and `.exr` (frame as six digits). Files are written while the
/// next camera renders; each is written to a temporary file first and renamed.
pub fn capture(
    scene: &Scene,
    bvh: &Bvh,
    rig: &RigMetadata,
    settings: &RenderSettings,
    out: &Path,
    on_progress: &(dyn Fn(Progress) + Sync),
) -> Result<CaptureStats> {
    let start = Instant::now();
    let integrator = Integrator::new(scene, bvh, settings.bounces);
    rig.write(&out.join("rig.json"))?;
    crate::truth::write_capture_truth(&out.join("truth.json"), scene, rig, settings)?;
    let tiles_total: usize = rig
        .cameras()
        .iter()
        .map(|c| {
            let (w, h) = c.size();
            tiles(w, h).len()
        })
        .sum();
    let done = AtomicUsize::new(0);
    let mut stats = CaptureStats::default();
    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<(String, Film)>(1);
        let frame = settings.frame;
        let writer = scope.spawn(move || -> Result<()> {
            for (name, film) in rx {
                let dir = out.join(&name);
                film.write_png(&dir.join(format!("{frame:06}.png")))?;
                film.write_exr(&dir.join(format!("{frame:06}.exr")))?;
            }
            Ok(())
        });
        for (ci, camera) in rig.cameras().iter().enumerate() {
            let on_tile = || {
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                on_progress(Progress {
                    tiles_done: d,
                    tiles_total,
                    camera: ci,
                });
            };
            let (film, count) = render_camera(&integrator, camera, ci as u32, settings, &on_tile);
            stats.rays.add(count);
            stats.pixels += film.color.len() as u64;
            if tx.send((camera.name().to_owned(), film)).is_err() {
                break; // the writer failed; its error is reported below
            }
        }
        drop(tx);
        writer.join().expect("writer thread panicked")
    })?;
    stats.time = start.elapsed();
    Ok(stats)
}
