//! Ground-truth panoramas: the distorted ODS pair (or a mono equirect) that a perfect stitcher
//! would produce from the rig, in the layout and encoding of a Jump stitch, with depth,
//! disparity, k and coverage for both eyes.

use std::path::Path;
use std::time::Instant;

use glam::DAffine3;
use rayon::prelude::*;

use crate::camera::Ray64;
use crate::error::Result;
use crate::film::PANORAMA_PASSES;
use crate::io::{BackgroundWriter, ExrChannel};
use crate::metadata::RigMetadata;
use crate::panorama::{Panorama, PanoramaKind};
use crate::render::{
    Progress, RenderSettings, Sensor, Stats, TileCounter, for_each_frame, render, tile_count,
};
use crate::scene::Scene;

/// A panorama carried by the rig at a pose: the sensor of `render`.
pub struct PanoramaSensor<'a> {
    /// The projection, in the rig frame.
    pub panorama: &'a Panorama,
    /// Where the rig is.
    pub world_from_rig: DAffine3,
}

impl Sensor for PanoramaSensor<'_> {
    fn size(&self) -> (u32, u32) {
        self.panorama.image_size()
    }
    fn ray(&self, x: f64, y: f64) -> Option<Ray64> {
        Some(self.to_world(self.panorama.ray(x, y)))
    }
    fn centre_rays(&self, j: u32, i0: u32, i1: u32, out: &mut Vec<Option<Ray64>>) {
        let mut rig = Vec::with_capacity((i1 - i0) as usize);
        self.panorama.centre_rays(j, i0, i1, &mut rig);
        out.extend(rig.into_iter().map(|r| Some(self.to_world(r))));
    }
}

impl PanoramaSensor<'_> {
    #[inline]
    fn to_world(&self, r: Ray64) -> Ray64 {
        Ray64 {
            origin: self.world_from_rig.transform_point3(r.origin),
            direction: self.world_from_rig.transform_vector3(r.direction),
        }
    }
}

/// The random-number stream of panoramas (cameras use [`crate::sampler::camera_stream`]). `rigtrace composite`
/// uses it too, so that its sub-pixel samples fall where `rigtrace ods`'s do.
pub const PANORAMA_STREAM: u32 = 0x0D5_0000;

/// Renders the panorama for every frame of `frames` and writes, in `out`: `rig.json` (the
/// metadata with the IPD, delta and coverage used), `truth.json`, `trajectory.json`, and per
/// frame `color_<frame>.png` (8-bit sRGB), `<frame>.exr` (every pass) and `depth_<frame>.png`
/// (16-bit Jump inverse depth), frames as six digits. A frame's files (the first frame's with
/// `rig.json`, and each frame's with `truth.json` and `trajectory.json` listing the frames
/// done) are renamed into place once all of them are written ([`crate::io::OutputSet`]).
pub fn render_panorama(
    scene: &mut Scene,
    rig: &RigMetadata,
    panorama: &Panorama,
    settings: &RenderSettings,
    frames: &[u32],
    out: &Path,
    on_progress: &(dyn Fn(Progress) + Sync),
) -> Result<Stats> {
    let start = Instant::now();
    scene.check_frames(frames, rig.frames_per_second())?;
    // The metadata and each frame's files replace the old ones together, frame by frame.
    let outputs = crate::io::OutputSet::begin(out);
    rig.write(&out.join("rig.json"))?;
    let layout = match panorama.kind() {
        PanoramaKind::Ods => {
            "distorted ODS, over-under: W x W, the left eye (W x W/2) on top, the right eye below"
        }
        PanoramaKind::Mono => "mono equirect from the rig centre: W x W/2",
    };
    let truth = crate::truth::truth_doc(
        "rigtrace panorama truth",
        serde_json::json!({
            "layout": layout,
            "projection": "shared/spec/jump-ods-math.md section 4: theta = 2 pi (i + 0.5) / W from +z towards +x, phi = pi (1 - (j + 0.5) / H) from straight down; ray origins on the viewing circle shifted by k delta",
            "ipd_m": 2.0 * panorama.r(),
            "delta_m": panorama.delta(),
            "pole_ramp": format!("{:?}", crate::panorama::RAMP_SHAPE),
            "rig.json": "the Jump stitch metadata with the IPD, delta and coverage used",
            "trajectory.json": "the rig pose (world from rig) of every frame; the panorama is centred on the rig",
            "color_<frame>.png": "colour, 8-bit sRGB",
            "<frame>.exr": "every pass below, 32-bit float (objectId: 32-bit unsigned), lossless (render.exr_compression)",
            "depth_<frame>.png": "Jump inverse depth (spec 5), 16-bit greyscale: round(65535 * min(1, minimum_encodable_depth_in_meters / depth)), 0 = infinitely far",
        }),
        PANORAMA_PASSES,
        scene,
        rig,
        settings,
        frames,
    );
    let trajectory = crate::truth::trajectory_doc(scene, rig, frames);
    // Frames put in place so far, which truth.json and trajectory.json list.
    let mut done = 0;
    let (w, h) = panorama.image_size();
    let counter = TileCounter::new(tile_count(w, h) * frames.len(), on_progress);
    let mut stats = Stats::default();
    // Per-row quantities: k, coverage, depth coverage (rows of the whole image).
    let rows: Vec<(f64, f64, f32, f32)> = (0..h)
        .map(|j| {
            let (_, ey) = panorama.split(j as f64 + 0.5);
            let (_, phi) = panorama.angles(0.0, ey);
            let b = panorama.bands();
            (
                phi,
                panorama.k(phi),
                b.covered(phi) as u8 as f32,
                b.depth_covered(phi) as u8 as f32,
            )
        })
        .collect();
    let min_depth = rig.minimum_encodable_depth();
    let exr_compression = settings.exr_compression;
    BackgroundWriter::run(|writer| {
        let mut rendered = Stats::default();
        let fps = rig.frames_per_second();
        for_each_frame(
            scene,
            frames,
            fps,
            settings,
            &mut stats,
            |frame, integrator, world_from_rig| {
                let sensor = PanoramaSensor {
                    panorama,
                    world_from_rig,
                };
                let on_tile = || counter.tick(frame, 0);
                let (film, count) = render(
                    integrator,
                    &sensor,
                    frame,
                    PANORAMA_STREAM,
                    settings,
                    &on_tile,
                );
                rendered.rays.add(count);
                rendered.pixels += film.color.len() as u64;
                let rows = rows.clone();
                let panorama = panorama.clone();
                writer.submit(Box::new(move || {
                    let wu = w as usize;
                    let mut disparity = vec![0.0f32; film.color.len()];
                    disparity
                        .par_chunks_mut(wu)
                        .zip(film.distance.par_chunks(wu))
                        .zip(&rows)
                        .for_each(|((out, depth), row)| {
                            let at = panorama.disparity_along(row.0);
                            for (o, &d) in out.iter_mut().zip(depth) {
                                *o = at(d as f64) as f32;
                            }
                        });
                    let per_row = |f: fn(&(f64, f64, f32, f32)) -> f32| -> Vec<f32> {
                        rows.iter().map(f).collect()
                    };
                    let kpass = per_row(|r| r.1 as f32);
                    let coverage = per_row(|r| r.2);
                    let depth_coverage = per_row(|r| r.3);
                    let film = &film;
                    crate::io::write_in_parallel(vec![
                        Box::new(|| film.write_png(&out.join(format!("color_{frame:06}.png")))),
                        Box::new(|| {
                            let path = out.join(format!("depth_{frame:06}.png"));
                            crate::depth::write_png16(&path, w, h, &film.distance, min_depth)
                        }),
                        Box::new(move || {
                            film.write_exr(
                                &out.join(format!("{frame:06}.exr")),
                                vec![
                                    ExrChannel::f32("depth", &film.distance),
                                    ExrChannel::f32("disparity", disparity),
                                    ExrChannel::per_row("k", kpass),
                                    ExrChannel::per_row("coverage", coverage),
                                    ExrChannel::per_row("depthCoverage", depth_coverage),
                                ],
                                exr_compression,
                            )
                        }),
                    ])
                }))?;
                done += 1;
                let (truth, trajectory, outputs) = (&truth, &trajectory, &outputs);
                writer.submit(Box::new(move || {
                    crate::truth::write_frames_done(out, truth, trajectory, done)?;
                    outputs.commit()
                }))
            },
        )?;
        stats.rays = rendered.rays;
        stats.pixels = rendered.pixels;
        Ok(())
    })?;
    stats.time = start.elapsed();
    Ok(stats)
}
