//! Per-camera image buffers (colour and truth passes) and their files: an 8-bit sRGB PNG of the
//! colour and one EXR with every pass. The channel names and their meaning are defined once,
//! in [`PASSES`], which also feeds `truth.json`.

use std::path::Path;

use crate::error::Result;
use crate::io::{ExrChannel, write_exr, write_png_srgb};

/// What one pass of the EXR holds.
pub struct PassDoc {
    /// EXR channel names.
    pub channels: &'static [&'static str],
    /// What the values mean.
    pub meaning: &'static str,
    /// Unit of the values.
    pub unit: &'static str,
    /// Coordinate frame, where it applies.
    pub frame: &'static str,
    /// How the pixel's value was sampled.
    pub sampling: &'static str,
}

const POINT: &str =
    "point-sampled with the single ray through the pixel centre (i + 0.5, j + 0.5); never filtered";

/// The passes of a capture EXR.
pub const PASSES: &[PassDoc] = &[
    PassDoc {
        channels: &["R", "G", "B"],
        meaning: "linear RGB radiance (the PNG holds the same, sRGB-encoded and clamped to [0, 1])",
        unit: "W / (sr m^2), linear",
        frame: "-",
        sampling: "antialiased: mean of spp rays jittered uniformly over the pixel area; rays a pixel cannot see contribute black",
    },
    PassDoc {
        channels: &["distance"],
        meaning: "distance from the camera centre (the metadata's position) to the first surface along the pixel-centre ray; +inf where the ray hits nothing, NaN where valid = 0",
        unit: "metres",
        frame: "world (a length)",
        sampling: POINT,
    },
    PassDoc {
        channels: &["Z"],
        meaning: "camera-space z of that surface point: z of R (p - c); for a fisheye it is negative behind the camera; +inf for no hit, NaN where valid = 0",
        unit: "metres",
        frame: "camera (x right, y down, z along the optical axis)",
        sampling: POINT,
    },
    PassDoc {
        channels: &["N.X", "N.Y", "N.Z"],
        meaning: "unit geometric normal of the triangle hit, flipped to face the camera; 0 for no hit",
        unit: "unitless",
        frame: "world (right-handed, +y down)",
        sampling: POINT,
    },
    PassDoc {
        channels: &["objectId"],
        meaning: "id of the object hit, as listed under `objects`; 0 for no hit or valid = 0 (32-bit unsigned integer channel)",
        unit: "id",
        frame: "-",
        sampling: POINT,
    },
    PassDoc {
        channels: &["valid"],
        meaning: "1 where the pixel centre lies inside the camera model's valid domain (the distortion polynomial is invertible there), else 0",
        unit: "0 or 1",
        frame: "-",
        sampling: POINT,
    },
];

/// The colour and truth of one camera image. All vectors are `width * height` long,
/// row-major, top row first.
#[derive(Clone, Debug)]
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Linear RGB.
    pub color: Vec<[f32; 3]>,
    /// Distance along the pixel-centre ray, metres.
    pub distance: Vec<f32>,
    /// Camera-space z, metres.
    pub z: Vec<f32>,
    /// World normal.
    pub normal: Vec<[f32; 3]>,
    /// Object id.
    pub object: Vec<u32>,
    /// 1 where the pixel centre sees something, else 0.
    pub valid: Vec<f32>,
}

impl Film {
    /// A black film with every pass at its "nothing" value.
    pub fn new(width: u32, height: u32) -> Self {
        let n = (width * height) as usize;
        Film {
            width,
            height,
            color: vec![[0.0; 3]; n],
            distance: vec![f32::NAN; n],
            z: vec![f32::NAN; n],
            normal: vec![[0.0; 3]; n],
            object: vec![0; n],
            valid: vec![0.0; n],
        }
    }

    /// Writes the colour as an 8-bit sRGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_png_srgb(path, self.width, self.height, &self.color)
    }

    /// Writes every pass to one EXR (channels as in [`PASSES`]).
    pub fn write_exr(&self, path: &Path) -> Result<()> {
        let ch = |i: usize| -> Vec<f32> { self.color.iter().map(|c| c[i]).collect() };
        let nr = |i: usize| -> Vec<f32> { self.normal.iter().map(|c| c[i]).collect() };
        write_exr(
            path,
            self.width,
            self.height,
            vec![
                ExrChannel::F32("R".into(), ch(0)),
                ExrChannel::F32("G".into(), ch(1)),
                ExrChannel::F32("B".into(), ch(2)),
                ExrChannel::F32("distance".into(), self.distance.clone()),
                ExrChannel::F32("Z".into(), self.z.clone()),
                ExrChannel::F32("N.X".into(), nr(0)),
                ExrChannel::F32("N.Y".into(), nr(1)),
                ExrChannel::F32("N.Z".into(), nr(2)),
                ExrChannel::U32("objectId".into(), self.object.clone()),
                ExrChannel::F32("valid".into(), self.valid.clone()),
            ],
        )
    }
}
