//! Rig captures: what every camera of a rig records of a scene, frame by frame, with exact
//! per-pixel truth, and the files that hold it.

use std::path::Path;
use std::time::Instant;

use crate::error::Result;
use crate::film::CAPTURE_PASSES;
use crate::io::{BackgroundWriter, ExrChannel};
use crate::metadata::RigMetadata;
use crate::render::{
    Progress, RenderSettings, Stats, TileCounter, for_each_frame, render, tile_count,
};
use crate::scene::Scene;

/// Renders every camera of `rig` for every frame of `frames` and writes `out/rig.json`,
/// `out/truth.json`, `out/trajectory.json` and per camera `out/<camera>/<frame>.png` and
/// `.exr` (frame as six digits). The scene is posed at time `frame / frames_per_second`
/// (moving objects, and the rig along its track). Files are written while the next image
/// renders, each to a temporary file; a frame's files (the first frame's with `rig.json`, and
/// each frame's with `truth.json` and `trajectory.json` listing the frames done) are renamed
/// into place once all of them are written ([`crate::io::OutputSet`]).
pub fn capture(
    scene: &mut Scene,
    rig: &RigMetadata,
    settings: &RenderSettings,
    frames: &[u32],
    out: &Path,
    on_progress: &(dyn Fn(Progress) + Sync),
) -> Result<Stats> {
    let start = Instant::now();
    scene.check_frames(frames, rig.frames_per_second())?;
    // The metadata and each frame's images replace the old ones together, frame by frame.
    let outputs = crate::io::OutputSet::begin(out);
    rig.write(&out.join("rig.json"))?;
    let truth = crate::truth::truth_doc(
        "rigtrace capture truth",
        serde_json::json!({
            "rig.json": "the Jump stitch metadata (v1.1) of the rig, cameras in the rig frame",
            "trajectory.json": "the rig pose (world from rig) of every frame",
            "<camera>/<frame>.png": "colour, 8-bit sRGB, frame number as six digits",
            "<camera>/<frame>.exr": "every pass below, 32-bit float channels (objectId: 32-bit unsigned), lossless (render.exr_compression)",
        }),
        CAPTURE_PASSES,
        scene,
        rig,
        settings,
        frames,
    );
    let trajectory = crate::truth::trajectory_doc(scene, rig, frames);
    // Frames put in place so far, which truth.json and trajectory.json list.
    let mut done = 0;
    let per_frame: usize = rig
        .cameras()
        .iter()
        .map(|c| tile_count(c.size().0, c.size().1))
        .sum();
    let counter = TileCounter::new(per_frame * frames.len(), on_progress);
    let mut stats = Stats::default();
    let fps = rig.frames_per_second();
    BackgroundWriter::run(|writer| {
        let mut rendered = Stats::default();
        for_each_frame(
            scene,
            frames,
            fps,
            settings,
            &mut stats,
            |frame, integrator, world_from_rig| {
                for (ci, rig_camera) in rig.cameras().iter().enumerate() {
                    let camera = rig_camera.posed(world_from_rig);
                    let on_tile = || counter.tick(frame, ci);
                    let stream = crate::sampler::camera_stream(camera.name());
                    let (mut film, count) =
                        render(integrator, &camera, frame, stream, settings, &on_tile);
                    // Camera-space z, from the pixel-centre rays of the render, and the
                    // other passes only the EXR adds, moved rather than copied.
                    let z = std::mem::take(&mut film.z);
                    let distance = std::mem::take(&mut film.distance);
                    let valid = std::mem::take(&mut film.valid);
                    rendered.rays.add(count);
                    rendered.pixels += film.color.len() as u64;
                    let dir = out.join(camera.name());
                    writer.submit(Box::new(move || {
                        let (film, dir) = (&film, &dir);
                        crate::io::write_in_parallel(vec![
                            Box::new(|| film.write_png(&dir.join(format!("{frame:06}.png")))),
                            Box::new(move || {
                                film.write_exr(
                                    &dir.join(format!("{frame:06}.exr")),
                                    vec![
                                        ExrChannel::f32("distance", distance),
                                        ExrChannel::f32("Z", z),
                                        ExrChannel::f32("valid", valid),
                                    ],
                                    settings.exr_compression,
                                )
                            }),
                        ])
                    }))?;
                }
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

/// Reads frame `frame` of a capture directory written by [`capture`]: the metadata and, per
/// camera, its colour PNG (decoded to linear RGB) and, with `with_depth`, the `distance` pass
/// of its EXR. The cameras are read in parallel; an error names the missing or mismatched
/// file (the first camera's, in the metadata's order, if several are bad).
pub fn read_capture(
    dir: &Path,
    frame: u32,
    with_depth: bool,
) -> Result<(RigMetadata, Vec<crate::plugin::CaptureView>)> {
    use rayon::prelude::*;
    let rig = RigMetadata::read(&dir.join("rig.json"))?;
    let read_view = |camera: &crate::camera::Camera| -> Result<crate::plugin::CaptureView> {
        let png = dir.join(camera.name()).join(format!("{frame:06}.png"));
        let color = crate::io::read_ldr_as_linear(&png)?;
        let (w, h) = camera.size();
        if (color.width, color.height) != (w, h) {
            return Err(crate::Error::parse(
                &png,
                format!(
                    "expected {w}x{h} as the metadata says, found {}x{}",
                    color.width, color.height
                ),
            ));
        }
        let distance = if with_depth {
            let exr = dir.join(camera.name()).join(format!("{frame:06}.exr"));
            let (ew, eh, d) = crate::io::read_exr_channel(&exr, "distance")?;
            if (ew, eh) != (w, h) {
                return Err(crate::Error::parse(
                    &exr,
                    format!("expected {w}x{h} as the metadata says, found {ew}x{eh}"),
                ));
            }
            Some(d)
        } else {
            None
        };
        Ok(crate::plugin::CaptureView {
            camera: camera.clone(),
            color,
            distance,
        })
    };
    let views: Vec<Result<_>> = rig.cameras().par_iter().map(read_view).collect();
    let views = views.into_iter().collect::<Result<Vec<_>>>()?;
    Ok((rig, views))
}
