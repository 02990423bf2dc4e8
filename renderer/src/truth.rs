//! `truth.json`: the sidecar that states what every pass means, in which unit and frame, the
//! handedness and the pixel-centre convention, so nobody has to guess.

use std::path::Path;

use serde_json::{Value, json};

use glam::DQuat;

use crate::error::Result;
use crate::film::PassDoc;
use crate::metadata::RigMetadata;
use crate::render::RenderSettings;
use crate::scene::Scene;

/// The conventions every rigtrace output follows.
pub fn conventions() -> Value {
    json!({
        "units": "metres and radians (degrees only where a name says so)",
        "handedness": "right-handed",
        "world_frame": "+x right, +y down, +z forward (an unrotated camera at the origin looks down +z)",
        "camera_frame": "x_cam = R (p - c): c = the camera's `position`, R = Rodrigues rotation of its `orientation` (angle-axis, world to camera); +x right, +y down, +z along the optical axis",
        "pixel_convention": "(0, 0) is the top-left corner of the top-left pixel; pixel (i, j) covers [i, i + 1) x [j, j + 1) and its centre is (i + 0.5, j + 0.5); rows run top to bottom",
        "truth_sampling": "every truth pass is point-sampled with the exact ray through the pixel centre; only colour is antialiased",
        "assets": "OBJ and glTF assets are y-up and enter the world rotated 180 degrees about x: (x, y, z) -> (x, -y, -z)",
        "camera_models": "Jump stitch metadata v1.1 fisheye and perspective models with two-term radial distortion (shared/spec/jump-ods-math.md sections 2 and 3)",
    })
}

/// Pass descriptions as JSON.
pub fn passes(list: &[PassDoc]) -> Value {
    Value::Array(
        list.iter()
            .map(|p| {
                json!({
                    "channels": p.channels,
                    "meaning": p.meaning,
                    "unit": p.unit,
                    "frame": p.frame,
                    "sampling": p.sampling,
                })
            })
            .collect(),
    )
}

/// The object-id table: id 0 is nothing, then every scene object.
pub fn objects(scene: &Scene) -> Value {
    let mut v = vec![json!({"id": 0, "name": null, "meaning": "no surface"})];
    v.extend(
        scene
            .objects
            .iter()
            .enumerate()
            .map(|(i, n)| json!({"id": i + 1, "name": n})),
    );
    Value::Array(v)
}

/// A truth sidecar (`truth.json`): `format` names the output kind, `files` describes its
/// files; `render.frames` lists `frames` (see [`write_frames_done`]).
#[allow(clippy::too_many_arguments)]
pub fn truth_doc(
    format: &str,
    files: Value,
    pass_list: &[PassDoc],
    scene: &Scene,
    rig: &RigMetadata,
    settings: &RenderSettings,
    frames: &[u32],
) -> Value {
    json!({
        "format": format,
        "version": 1,
        "generator": concat!("rigtrace ", env!("CARGO_PKG_VERSION")),
        "conventions": conventions(),
        "files": files,
        "passes": passes(pass_list),
        "objects": objects(scene),
        "render": {
            "scene": scene.source.display().to_string(),
            "frames": frames,
            "frames_per_second": rig.frames_per_second(),
            "time_of_frame": "frame / frames_per_second seconds",
            "spp": settings.spp,
            "bounces": settings.bounces,
            "exr_compression": settings.exr_compression.name(),
            "random_numbers": "SplitMix64 streams keyed by (frame, image, pixel index, sample), the image of a camera by its name: identical output for any thread count, and a camera's for any --cameras selection",
        },
        "cameras": rig.cameras().iter().map(|c| c.name()).collect::<Vec<_>>(),
    })
}

/// `trajectory.json`: the rig pose (world from rig) of every frame of `frames`. The metadata's
/// camera positions and orientations are in the rig frame; a camera's world pose at a frame
/// is this pose composed with its metadata pose.
pub fn trajectory_doc(scene: &Scene, rig: &RigMetadata, frames: &[u32]) -> Value {
    let poses: Vec<Value> = frames
        .iter()
        .map(|&f| {
            let t = f as f64 / rig.frames_per_second();
            let m = scene.world_from_rig(t);
            let rot = m.matrix3;
            let q = DQuat::from_mat3(&rot);
            let (axis, angle) = q.to_axis_angle();
            json!({
                "frame": f,
                "time_seconds": t,
                "position": m.translation.to_array(),
                "rotation_angle_axis": (axis * angle).to_array(),
                "rotation_quaternion_xyzw": q.to_array(),
                "rotation_matrix_rows": [rot.row(0).to_array(), rot.row(1).to_array(), rot.row(2).to_array()],
            })
        })
        .collect();
    json!({
        "format": "rigtrace rig trajectory",
        "version": 1,
        "meaning": "world_from_rig per frame: p_world = rotation * p_rig + position (metres, right-handed, +y down); rig.json holds the cameras in the rig frame",
        "rig_moves": scene.rig_track.is_some(),
        "frames": poses,
    })
}

/// Writes `truth.json` and `trajectory.json` into `out` from [`truth_doc`] and
/// [`trajectory_doc`] of a whole run, listing only its first `done` frames: written with each
/// frame's files, so that after a run that fails they describe the frames it put in place.
pub fn write_frames_done(out: &Path, truth: &Value, trajectory: &Value, done: usize) -> Result<()> {
    let mut truth = truth.clone();
    if let Some(Value::Array(frames)) = truth.pointer_mut("/render/frames") {
        frames.truncate(done);
    }
    let mut trajectory = trajectory.clone();
    if let Some(Value::Array(frames)) = trajectory.pointer_mut("/frames") {
        frames.truncate(done);
    }
    crate::io::write_json(&out.join("truth.json"), &truth)?;
    crate::io::write_json(&out.join("trajectory.json"), &trajectory)
}
