//! Image buffers (colour and the truth every sensor shares) and their files: an 8-bit sRGB
//! PNG of the colour and one EXR with every pass. The channel names and their meaning are
//! defined once, in [`CAPTURE_PASSES`] and [`PANORAMA_PASSES`], which also feed `truth.json`.

use std::path::Path;

use crate::error::Result;
use crate::io::{ExrChannel, ExrCompression, write_exr_with, write_png_srgb};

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

const COLOR: PassDoc = PassDoc {
    channels: &["R", "G", "B"],
    meaning: "linear RGB radiance (the PNG holds the same, sRGB-encoded and clamped to [0, 1])",
    unit: "W / (sr m^2), linear",
    frame: "-",
    sampling: "antialiased: mean of spp rays jittered uniformly over the pixel area; rays a pixel cannot see contribute black",
};
const NORMAL: PassDoc = PassDoc {
    channels: &["N.X", "N.Y", "N.Z"],
    meaning: "unit geometric normal of the triangle hit, flipped to face the ray; 0 for no hit",
    unit: "unitless",
    frame: "world (right-handed, +y down)",
    sampling: POINT,
};
const OBJECT: PassDoc = PassDoc {
    channels: &["objectId"],
    meaning: "id of the object hit, as listed under `objects`; 0 for no hit (32-bit unsigned integer channel)",
    unit: "id",
    frame: "-",
    sampling: POINT,
};

/// The passes of a capture EXR (one per camera and frame).
pub const CAPTURE_PASSES: &[PassDoc] = &[
    COLOR,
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
    NORMAL,
    OBJECT,
    PassDoc {
        channels: &["valid"],
        meaning: "1 where the pixel centre lies inside the camera model's valid domain (the distortion polynomial is invertible there), else 0",
        unit: "0 or 1",
        frame: "-",
        sampling: POINT,
    },
];

/// The passes of a panorama EXR (over-under for ODS: left eye on top).
pub const PANORAMA_PASSES: &[PassDoc] = &[
    COLOR,
    PassDoc {
        channels: &["depth"],
        meaning: "distance along the pixel-centre ray from its origin (on the viewing circle for ODS, the rig centre for mono) to the first surface; +inf for no hit",
        unit: "metres",
        frame: "world (a length)",
        sampling: POINT,
    },
    PassDoc {
        channels: &["disparity"],
        meaning: "ODS disparity of that surface point, spec 4.3: (W / pi) atan(k r / (k delta + depth sin phi)) = theta_left - theta_right in pixels (a point sits further right in the left eye); 0 where k = 0, for no hit, and for mono",
        unit: "pixels of the eye image width W",
        frame: "-",
        sampling: POINT,
    },
    PassDoc {
        channels: &["k"],
        meaning: "pole factor k(phi) of the pixel row (spec 4.1): 0, smoothstep ramp, 1, ramp, 0 from bottom to top; 0 everywhere for mono",
        unit: "0 to 1",
        frame: "-",
        sampling: "exact, per row",
    },
    NORMAL,
    OBJECT,
    PassDoc {
        channels: &["coverage"],
        meaning: "0 in the missing colour bands of the metadata (missing_bottom / missing_top_coverage_in_degrees), 1 elsewhere; those bands are rendered anyway",
        unit: "0 or 1",
        frame: "-",
        sampling: "exact, per row",
    },
    PassDoc {
        channels: &["depthCoverage"],
        meaning: "0 in the missing depth bands (missing_*_depth_coverage_in_degrees), 1 elsewhere",
        unit: "0 or 1",
        frame: "-",
        sampling: "exact, per row",
    },
];

/// The colour and truth of one camera image. All vectors (`z` may be empty) are `width * height` long,
/// row-major, top row first.
#[derive(Clone, Debug)]
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Linear RGB.
    pub color: Vec<[f32; 3]>,
    /// Distance from the ray origin along the pixel-centre ray, metres (+inf: no hit; NaN:
    /// the pixel sees nothing).
    pub distance: Vec<f32>,
    /// World normal.
    pub normal: Vec<[f32; 3]>,
    /// Object id.
    pub object: Vec<u32>,
    /// 1 where the pixel centre sees something, else 0.
    pub valid: Vec<f32>,
    /// For sensors with a depth axis (cameras; see [`crate::render::Sensor::depth_axis`]):
    /// the centre hit's distance along it, metres (camera-space z; +inf: no hit; NaN: the
    /// pixel sees nothing). Empty for the others.
    pub z: Vec<f32>,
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
            normal: vec![[0.0; 3]; n],
            object: vec![0; n],
            valid: vec![0.0; n],
            z: Vec::new(),
        }
    }

    /// Writes the colour as an 8-bit sRGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_png_srgb(path, self.width, self.height, &self.color)
    }

    /// The colour and the shared truth channels (R, G, B, N.X, N.Y, N.Z, objectId) for
    /// [`Film::write_exr`], read from the film in place; each output adds its own.
    pub fn common_channels(&self) -> Vec<ExrChannel<'_>> {
        let (color, normal) = (&self.color, &self.normal);
        vec![
            ExrChannel::component("R", color, 0),
            ExrChannel::component("G", color, 1),
            ExrChannel::component("B", color, 2),
            ExrChannel::component("N.X", normal, 0),
            ExrChannel::component("N.Y", normal, 1),
            ExrChannel::component("N.Z", normal, 2),
            ExrChannel::u32("objectId", &self.object),
        ]
    }

    /// Writes the common channels plus `extra` to one EXR.
    pub fn write_exr(
        &self,
        path: &Path,
        extra: Vec<ExrChannel<'_>>,
        compression: ExrCompression,
    ) -> Result<()> {
        let mut channels = self.common_channels();
        channels.extend(extra);
        write_exr_with(path, self.width, self.height, channels, compression)
    }
}
