//! `truth.json`: the sidecar that states what every pass means, in which unit and frame, the
//! handedness and the pixel-centre convention, so nobody has to guess.

use std::path::Path;

use serde_json::{Value, json};

use crate::capture::RenderSettings;
use crate::error::Result;
use crate::film::PASSES;
use crate::metadata::RigMetadata;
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

/// The pass descriptions of [`PASSES`] as JSON.
pub fn passes() -> Value {
    Value::Array(
        PASSES
            .iter()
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

/// Writes the truth sidecar of a capture.
pub fn write_capture_truth(
    path: &Path,
    scene: &Scene,
    rig: &RigMetadata,
    settings: &RenderSettings,
) -> Result<()> {
    let doc = json!({
        "format": "rigtrace capture truth",
        "version": 1,
        "generator": concat!("rigtrace ", env!("CARGO_PKG_VERSION")),
        "conventions": conventions(),
        "files": {
            "rig.json": "the Jump stitch metadata (v1.1) of the rig that was rendered",
            "<camera>/<frame>.png": "colour, 8-bit sRGB, frame number as six digits",
            "<camera>/<frame>.exr": "every pass below, 32-bit float channels (objectId: 32-bit unsigned), PIZ compressed (lossless)",
        },
        "passes": passes(),
        "objects": objects(scene),
        "render": {
            "scene": scene.source.display().to_string(),
            "frame": settings.frame,
            "time_seconds": settings.frame as f64 / rig.frames_per_second(),
            "spp": settings.spp,
            "bounces": settings.bounces,
            "random_numbers": "SplitMix64 streams keyed by (frame, camera index, pixel index, sample): identical output for any thread count",
        },
        "cameras": rig.cameras().iter().map(|c| c.name()).collect::<Vec<_>>(),
    });
    crate::io::write_json(path, &doc)
}
