//! CG objects inserted into a real stitched stereo panorama (`rigtrace composite`).
//!
//! The inputs are what a Jump-style pipeline delivers: an over-under colour panorama (left eye
//! on top), an over-under depth panorama (Jump inverse depth, spec 5, or metres in an EXR) and
//! the rig's metadata. Every pixel of each eye is seen through the same distorted-ODS rays as
//! `rigtrace ods` casts (spec 4: IPD, delta and pole bands from the metadata), so a CG object
//! lands in both eyes consistently:
//!
//! - **Visibility**: per sub-pixel sample, the CG surface hit by the sample's own ray is kept
//!   where it is nearer than the panorama's depth of that pixel along the ray; the pixel is the
//!   mean of its samples (CG radiance, or the real pixel). The sample positions are those of
//!   `rigtrace ods` for the same frame (same random stream), so a synthetic background and a
//!   synthetic reference compare like with like.
//! - **Lighting** of the CG objects: the CG scene's own lights and environment, plus (optional)
//!   the panorama's left eye as an equirect environment around the rig (image-based light).
//! - **Shadow catcher** (optional): the depth panorama gives each real pixel a surface point
//!   (and a normal from its neighbours). The real pixel is multiplied by the unblocked share of
//!   the irradiance that reaches that point from the light that lights the CG objects: the CG
//!   point, spot and directional lights; with image-based light, the brightest region of the
//!   panorama as small Lambertian emitters placed by the depth panorama (their normals from
//!   their neighbours); and the rest of the environment (the panorama, or the CG scene's own)
//!   as ambient light from infinity: its irradiance integrated once per normal, less what
//!   probes aimed at the CG objects find blocked. So a CG object casts a lamp's shadow and,
//!   close to real surfaces, an ambient-occlusion shadow, and a fully blocked lamp leaves the
//!   light the room's walls reflect.
//!   Nothing else of the real pixels changes: CG emitters do not brighten the real scene, real
//!   geometry does not shadow CG objects, and a light that real geometry already blocks (the
//!   real shadow is not known) still counts as reaching the point.
//! - Rows in the metadata's missing colour bands are left exactly as they are; in the missing
//!   depth bands the real depth is unknown, so CG is drawn over the real pixels and nothing is
//!   shadowed.
//!
//! Pixels that do not change are copied code for code from the inputs.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use glam::DVec3;
use rayon::prelude::*;

use crate::bvh::{Blend, Bvh, Segment};
use crate::error::{Error, Result};
use crate::integrate::{Integrator, RayCount};
use crate::io::{ExrChannel, RgbImage, linear_to_srgb, srgb_to_linear, srgb8};
use crate::metadata::RigMetadata;
use crate::panorama::{Eye, Panorama, PanoramaKind};
use crate::sampler::Rng;
use crate::scene::{Environment, Light, Scene};

/// How a colour panorama is stored; the composite is written the same way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorEncoding {
    /// 8-bit sRGB (PNG, or any 8-bit image the `image` crate reads; written as PNG).
    Srgb8,
    /// 16-bit sRGB PNG.
    Srgb16,
    /// Linear float RGB in an OpenEXR file.
    Exr,
}

/// A colour panorama as read.
#[derive(Clone, Debug)]
pub struct ColorPanorama {
    /// The file.
    pub path: PathBuf,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// How it was stored.
    pub encoding: ColorEncoding,
    /// The stored code values, three per pixel (8-bit codes widened), empty for EXR.
    codes: Vec<u16>,
    /// Linear RGB, row-major, top row first.
    pub linear: Vec<[f32; 3]>,
}

impl ColorPanorama {
    /// The pixels at the top code of an 8- or 16-bit image in some channel, whose light the
    /// file has clipped (0 for an EXR): the image-based light and the brightest region read
    /// them as 1, however bright the lamp or window was.
    pub fn clipped_pixels(&self) -> usize {
        let top = match self.encoding {
            ColorEncoding::Srgb8 => 255,
            ColorEncoding::Srgb16 => 65535,
            ColorEncoding::Exr => return 0,
        };
        self.codes
            .chunks_exact(3)
            .filter(|c| c.contains(&top))
            .count()
    }

    /// Reads an 8- or 16-bit colour image (sRGB; an alpha channel is ignored) or the R, G, B
    /// channels of an EXR (linear).
    pub fn read(path: &Path) -> Result<Self> {
        if extension(path) == "exr" {
            let img = crate::io::read_exr_rgb(path)?;
            return Ok(ColorPanorama {
                path: path.to_owned(),
                width: img.width,
                height: img.height,
                encoding: ColorEncoding::Exr,
                codes: Vec::new(),
                linear: img.pixels,
            });
        }
        use image::ColorType as C;
        let img = image::open(path).map_err(|e| Error::parse(path, e))?;
        let (encoding, codes, max_code) = match img.color() {
            C::L8 | C::La8 | C::Rgb8 | C::Rgba8 => (
                ColorEncoding::Srgb8,
                img.to_rgb8()
                    .into_raw()
                    .into_iter()
                    .map(u16::from)
                    .collect(),
                255.0,
            ),
            C::L16 | C::La16 | C::Rgb16 | C::Rgba16 => {
                (ColorEncoding::Srgb16, img.to_rgb16().into_raw(), 65535.0)
            }
            other => {
                return Err(Error::parse(
                    path,
                    format!(
                        "expected an 8- or 16-bit colour image or an EXR, found {other:?} samples"
                    ),
                ));
            }
        };
        let linear = codes
            .chunks_exact(3)
            .map(|c| [0, 1, 2].map(|k| srgb_to_linear(c[k] as f32 / max_code)))
            .collect();
        Ok(ColorPanorama {
            path: path.to_owned(),
            width: img.width(),
            height: img.height(),
            encoding,
            codes,
            linear,
        })
    }
}

/// How a depth panorama is stored; the updated depth is written the same way.
#[derive(Clone, Debug, PartialEq)]
pub enum DepthEncoding {
    /// Jump inverse depth in an 8- or 16-bit greyscale PNG.
    Png {
        /// 8 or 16.
        bits: u8,
    },
    /// Metres in an EXR channel (+inf for nothing).
    Exr {
        /// The channel read (`depth`, `Z`, or the file's only channel).
        channel: String,
        /// Its values as stored, which the pixels CG does not replace keep (0, negative or
        /// NaN included, though they read as nothing).
        stored: Vec<f32>,
    },
}

/// A depth panorama as read.
#[derive(Clone, Debug)]
pub struct DepthPanorama {
    /// The file.
    pub path: PathBuf,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// How it was stored.
    pub encoding: DepthEncoding,
    /// Metres along each pixel's ray from its origin; +inf where nothing is known to be near.
    pub depth: Vec<f64>,
}

impl DepthPanorama {
    /// Reads a Jump depth PNG (decoded with `minimum_encodable_depth` metres) or an EXR of
    /// metres (channel `depth`, else `Z`, else the only channel; values that are not positive
    /// and finite mean "nothing").
    pub fn read(path: &Path, minimum_encodable_depth: f64) -> Result<Self> {
        if extension(path) == "exr" {
            let (width, height, channels) = crate::io::read_exr_channels(path)?;
            let names: Vec<&str> = channels.iter().map(|c| c.0.as_str()).collect();
            let pick = ["depth", "Z"]
                .iter()
                .find_map(|n| names.iter().position(|c| c == n))
                .or((channels.len() == 1).then_some(0))
                .ok_or_else(|| {
                    Error::parse(
                        path,
                        format!(
                            "expected a depth channel named \"depth\" or \"Z\" (or a single channel), found {}",
                            names.join(", ")
                        ),
                    )
                })?;
            let (channel, stored) = channels.into_iter().nth(pick).expect("index found above");
            let depth = stored
                .iter()
                .map(|&v| {
                    if v > 0.0 && v.is_finite() {
                        v as f64
                    } else {
                        f64::INFINITY
                    }
                })
                .collect();
            return Ok(DepthPanorama {
                path: path.to_owned(),
                width,
                height,
                encoding: DepthEncoding::Exr { channel, stored },
                depth,
            });
        }
        let map = crate::depth::read_png(path, minimum_encodable_depth)?;
        Ok(DepthPanorama {
            path: path.to_owned(),
            width: map.width,
            height: map.height,
            encoding: DepthEncoding::Png { bits: map.bits },
            depth: map.depth,
        })
    }
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default()
}

/// Options of a composite.
#[derive(Clone, Copy, Debug)]
pub struct CompositeSettings {
    /// Samples per pixel (>= 1): antialiased edges, soft shadows, CG shading.
    pub spp: u32,
    /// Indirect bounces of the CG shading.
    pub bounces: u32,
    /// Darken real pixels where CG objects block the light.
    pub shadows: bool,
    /// Light the CG objects with the panorama (and let its brightest region cast shadows, and
    /// the rest of it give the shadow catcher's ambient light).
    pub env_light: bool,
    /// Frame number: seeds the samples (as `rigtrace ods --frame`) and poses moving CG objects
    /// at frame / frames_per_second.
    pub frame: u32,
}

/// Figures of a finished composite.
#[derive(Clone, Copy, Debug, Default)]
pub struct CompositeStats {
    /// Pixels with some CG coverage.
    pub cg_pixels: u64,
    /// Real pixels darkened by the shadow catcher.
    pub shadowed_pixels: u64,
    /// Rays traced (CG scene only).
    pub rays: RayCount,
    /// Wall time, reading and writing included.
    pub time: Duration,
}

/// Checks the inputs against each other and the metadata: both over-under panoramas of the
/// same W x W size (W even), and no band of empty (exactly black) rows at a pole that reaches
/// beyond the metadata's missing colour coverage by more than a row and half a degree (which
/// means the metadata belongs to another rig or stitch).
pub fn check_inputs(
    color: &ColorPanorama,
    depth: &DepthPanorama,
    rig: &RigMetadata,
    metadata_path: &Path,
) -> Result<()> {
    let (w, h) = (color.width, color.height);
    if w != h || w < 2 || w % 2 != 0 {
        return Err(Error::parse(
            &color.path,
            format!(
                "expected an over-under stereo panorama of W x W pixels with W even (two W x W/2 eyes, left on top), found {w} x {h}"
            ),
        ));
    }
    if (depth.width, depth.height) != (w, h) {
        return Err(Error::parse(
            &depth.path,
            format!(
                "expected a depth panorama of the colour panorama's size {w} x {h} ({}), found {} x {}",
                color.path.display(),
                depth.width,
                depth.height
            ),
        ));
    }
    let eye_h = (h / 2) as usize;
    let wu = w as usize;
    let empty_row = |ey: usize| {
        [ey, ey + eye_h].iter().all(|&j| {
            color.linear[j * wu..(j + 1) * wu]
                .iter()
                .all(|p| *p == [0.0; 3])
        })
    };
    let top = (0..eye_h).take_while(|&ey| empty_row(ey)).count();
    if top == eye_h {
        return Err(Error::parse(
            &color.path,
            "every pixel is black: expected a stitched colour panorama",
        ));
    }
    let bottom = (0..eye_h).rev().take_while(|&ey| empty_row(ey)).count();
    let row_deg = 180.0 / eye_h as f64;
    let cov = rig.coverage();
    for (rows, missing, field, pole) in [
        (
            top,
            cov.missing_top,
            "missing_top_coverage_in_degrees",
            "top",
        ),
        (
            bottom,
            cov.missing_bottom,
            "missing_bottom_coverage_in_degrees",
            "bottom",
        ),
    ] {
        let empty_deg = rows as f64 * row_deg;
        if empty_deg > missing + row_deg + 0.5 {
            return Err(Error::field(
                metadata_path,
                field,
                format!(
                    "the metadata says {missing} degrees are missing at the {pole}, but the colour panorama {} is empty (black) over its {pole} {empty_deg:.1} degrees in both eyes: expected the metadata of this panorama",
                    color.path.display()
                ),
            ));
        }
    }
    Ok(())
}

/// The brightest region of an equirect environment (panorama convention, spec 4) as a set of
/// cells to sample light directions from: the brightest cells of a coarse grid (at most 256 x
/// 128), each at least half as bright as the brightest, spanning at most
/// [`MAX_BRIGHT_SOLID_ANGLE`], and the ring of cells around them; directions are picked in
/// proportion to luminance times solid angle.
#[derive(Clone, Debug)]
pub struct BrightRegion {
    /// (column, row) of each selected cell, row 0 at the top (phi = pi).
    cells: Vec<(u32, u32)>,
    cdf: Vec<f64>,
    /// Sum over the cells of luminance times solid angle.
    total: f64,
    grid: (u32, u32),
    /// The environment image's size.
    size: (u32, u32),
    /// Per pixel of the environment image, row-major: whether its cell is selected.
    mask: Vec<bool>,
    /// Per cell, the index of its first pixel in [`BrightRegion::pixels`].
    first_pixel: Vec<usize>,
}

impl BrightRegion {
    /// The bright region of `env` (`None` if it is black).
    pub fn new(env: &RgbImage) -> Option<Self> {
        let gw = env.width.clamp(1, 256);
        let gh = env.height.clamp(1, 128);
        let mut lum = vec![0.0f64; (gw * gh) as usize];
        for gy in 0..gh {
            let (y0, y1) = span(gy, gh, env.height);
            for gx in 0..gw {
                let (x0, x1) = span(gx, gw, env.width);
                let mut s = 0.0;
                for y in y0..y1 {
                    for x in x0..x1 {
                        let p = env.pixels[(y * env.width + x) as usize];
                        s += luminance(p) as f64;
                    }
                }
                lum[(gy * gw + gx) as usize] = s / ((y1 - y0) * (x1 - x0)).max(1) as f64;
            }
        }
        let max = lum.iter().cloned().fold(0.0, f64::max);
        if !(max > 0.0) {
            return None;
        }
        // Candidates, brightest first (ties in grid order), until they span the region's
        // largest solid angle.
        let mut candidates: Vec<(f64, u32, u32, f64)> = Vec::new();
        for gy in 0..gh {
            let solid = cell_solid_angle(gy, gw, gh);
            for gx in 0..gw {
                let l = lum[(gy * gw + gx) as usize];
                if l >= 0.5 * max {
                    candidates.push((l, gx, gy, solid));
                }
            }
        }
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut chosen = vec![false; (gw * gh) as usize];
        let mut solid_sum = 0.0;
        for (_, gx, gy, solid) in candidates {
            if solid_sum >= MAX_BRIGHT_SOLID_ANGLE {
                break;
            }
            solid_sum += solid;
            chosen[(gy * gw + gx) as usize] = true;
        }
        // And the ring of cells around them, which an emitter's edge may cover in part: its
        // light would otherwise be left to the ambient term, which takes it from infinity.
        let core = chosen.clone();
        for gy in 0..gh as i64 {
            for gx in 0..gw as i64 {
                if !core[(gy * gw as i64 + gx) as usize] {
                    continue;
                }
                for (dx, dy) in (-1..=1).flat_map(|dx| (-1..=1).map(move |dy| (dx, dy))) {
                    let ny = gy + dy;
                    if (0..gh as i64).contains(&ny) {
                        let nx = (gx + dx).rem_euclid(gw as i64);
                        chosen[(ny * gw as i64 + nx) as usize] = true;
                    }
                }
            }
        }
        let (mut cells, mut cdf, mut total) = (Vec::new(), Vec::new(), 0.0);
        let mut first_pixel = Vec::new();
        let mut pixels = 0;
        let mut mask = vec![false; (env.width * env.height) as usize];
        for gy in 0..gh {
            let solid = cell_solid_angle(gy, gw, gh);
            for gx in 0..gw {
                if !chosen[(gy * gw + gx) as usize] {
                    continue;
                }
                total += lum[(gy * gw + gx) as usize] * solid;
                cells.push((gx, gy));
                cdf.push(total);
                let ((x0, x1), (y0, y1)) = (span(gx, gw, env.width), span(gy, gh, env.height));
                first_pixel.push(pixels);
                pixels += ((x1 - x0) * (y1 - y0)) as usize;
                for y in y0..y1 {
                    mask[(y * env.width + x0) as usize..(y * env.width + x1) as usize].fill(true);
                }
            }
        }
        Some(BrightRegion {
            cells,
            cdf,
            total,
            grid: (gw, gh),
            size: (env.width, env.height),
            mask,
            first_pixel,
        })
    }

    /// Whether pixel (column, row) of the environment image is in the region.
    fn contains(&self, px: u32, py: u32) -> bool {
        self.mask[(py * self.size.0 + px) as usize]
    }

    /// A pixel (column, row) of the environment image in the region: a cell picked in
    /// proportion to luminance times solid angle, then a pixel of it uniformly. Light from
    /// the pixel's direction (or its surface point), weighted by `total`, estimates the
    /// irradiance of the whole region.
    ///
    /// Also returns the pixel's index in [`BrightRegion::pixels`].
    fn sample(&self, rng: &mut Rng) -> (u32, u32, usize) {
        let u = rng.next_f64() * self.total;
        let k = self
            .cdf
            .partition_point(|&c| c <= u)
            .min(self.cells.len() - 1);
        let ((x0, x1), (y0, y1)) = self.cell_span(k);
        let pick = |a: u32, b: u32, u: f64| (a + ((b - a) as f64 * u) as u32).min(b - 1);
        let (x, y) = (pick(x0, x1, rng.next_f64()), pick(y0, y1, rng.next_f64()));
        let index = self.first_pixel[k] + ((y - y0) * (x1 - x0) + (x - x0)) as usize;
        (x, y, index)
    }

    /// The pixel ranges (columns, rows) of the `k`-th cell.
    fn cell_span(&self, k: usize) -> ((u32, u32), (u32, u32)) {
        let (gx, gy) = self.cells[k];
        (
            span(gx, self.grid.0, self.size.0),
            span(gy, self.grid.1, self.size.1),
        )
    }

    /// The mean luminance of each cell of an [`AMBIENT_TEXELS`] grid of `env` (the image the
    /// region was found in), the region's pixels taken as black: each pixel weighted by its
    /// solid angle, so that the mean times the cell's solid angle is the cell's light.
    fn texels_outside(&self, env: &[[f32; 3]]) -> Vec<f64> {
        let (w, h) = self.size;
        let (gw, gh) = AMBIENT_TEXELS;
        let mut texels = vec![0.0; (gw * gh) as usize];
        for ty in 0..gh {
            let (y0, y1) = span(ty, gh, h);
            for tx in 0..gw {
                let (x0, x1) = span(tx, gw, w);
                let (mut sum, mut solid) = (0.0, 0.0);
                for y in y0..y1 {
                    let pixel = cell_solid_angle(y, w, h);
                    solid += pixel * (x1 - x0) as f64;
                    for x in x0..x1 {
                        let k = (y * w + x) as usize;
                        if !self.mask[k] {
                            sum += pixel * (luminance(env[k]) as f64).max(0.0);
                        }
                    }
                }
                texels[(ty * gw + tx) as usize] = sum / solid;
            }
        }
        texels
    }

    /// Per pixel of [`BrightRegion::pixels`] of `env` (the image the region was found in):
    /// its luminance x solid angle x its cell's pixel count over its cell's mean luminance x
    /// solid angle, which turns a pixel picked by [`BrightRegion::sample`] into an estimate
    /// of the pixel's own light.
    fn pixel_gains(&self, env: &[[f32; 3]]) -> Vec<f64> {
        let (w, h) = self.size;
        let mut gains = Vec::new();
        for k in 0..self.cells.len() {
            let cell = self.cdf[k] - if k == 0 { 0.0 } else { self.cdf[k - 1] };
            let ((x0, x1), (y0, y1)) = self.cell_span(k);
            let n = ((x1 - x0) * (y1 - y0)) as f64;
            for y in y0..y1 {
                let solid = cell_solid_angle(y, w, h);
                for x in x0..x1 {
                    let l = (luminance(env[(y * w + x) as usize]) as f64).max(0.0);
                    gains.push(if cell > 0.0 {
                        l * solid * n / cell
                    } else {
                        0.0
                    });
                }
            }
        }
        gains
    }

    /// The region's pixels (column, row), cell by cell, each cell's row by row.
    fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        (0..self.cells.len()).flat_map(move |k| {
            let ((x0, x1), (y0, y1)) = self.cell_span(k);
            (y0..y1).flat_map(move |y| (x0..x1).map(move |x| (x, y)))
        })
    }
}

/// The largest solid angle of the bright region's chosen cells, steradians (2 % of the
/// sphere): the light sources of a room (lamps, windows, the sun), not its walls. The ring
/// around them adds to it.
pub const MAX_BRIGHT_SOLID_ANGLE: f64 = 0.02 * 4.0 * std::f64::consts::PI;

/// The pixel range of cell `c` of `cells` over `n` pixels.
fn span(c: u32, cells: u32, n: u32) -> (u32, u32) {
    let a = (c as u64 * n as u64 / cells as u64) as u32;
    let b = ((c as u64 + 1) * n as u64 / cells as u64) as u32;
    (a, b.max(a + 1).min(n))
}

/// The solid angle of a cell of grid row `gy` of a `gw` x `gh` equirect grid (row 0 at
/// phi = pi), steradians.
fn cell_solid_angle(gy: u32, gw: u32, gh: u32) -> f64 {
    let phi = |r: f64| std::f64::consts::PI * (1.0 - r / gh as f64);
    std::f64::consts::TAU / gw as f64 * (phi(gy as f64).cos() - phi(gy as f64 + 1.0).cos()).abs()
}

fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// The result of one pixel.
#[derive(Clone, Copy, Debug)]
struct PixelOut {
    /// Linear colour of the composite.
    color: [f32; 3],
    /// Share of the samples that see CG.
    coverage: f32,
    /// Whether the pixel-centre ray sees CG nearer than the real depth.
    center: bool,
    /// Distance to the CG surface along the pixel-centre ray (+inf for none).
    cg_depth: f32,
    /// CG object id at the pixel centre (0 for none).
    object: u32,
    /// Factor applied to the real colour by the shadow catcher (1 = unchanged).
    shadow: f32,
}

impl PixelOut {
    fn changed(&self) -> bool {
        self.coverage > 0.0 || self.shadow < 1.0
    }
}

/// Everything one pixel needs.
struct Context<'a> {
    panorama: &'a Panorama,
    scene: &'a Scene,
    bvh: &'a Bvh,
    integrator: Integrator<'a>,
    real: &'a ColorPanorama,
    depth: &'a DepthPanorama,
    settings: CompositeSettings,
    bright: Option<BrightRegion>,
    /// The bright region's pixels as lights, in [`BrightRegion::pixels`]'s order.
    patches: Vec<Patch>,
    /// The ambient light of the shadow catcher, where the environment that lights the CG
    /// objects has any.
    ambient: Option<AmbientIrradiance>,
    /// The CG scene's bounding sphere (centre, radius), rig frame.
    sphere: (DVec3, f64),
    /// Per eye row: (colour covered, depth covered).
    rows: Vec<(bool, bool)>,
    /// The CG scene's bounding box: most rays of a panorama miss it.
    bounds: Bounds,
}

/// An axis-aligned box, rig frame.
struct Bounds {
    min: DVec3,
    max: DVec3,
}

impl Bounds {
    fn of(scene: &Scene) -> Self {
        let (mut min, mut max) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        for t in &scene.triangles {
            for p in t.p {
                min = min.min(p.as_dvec3());
                max = max.max(p.as_dvec3());
            }
        }
        // Grown a little so that f32 triangles on its faces stay inside.
        let pad = DVec3::splat(1e-4) + (max - min).abs() * 1e-6;
        Bounds {
            min: min - pad,
            max: max + pad,
        }
    }

    /// The sphere through the box's corners: (centre, radius).
    fn sphere(&self) -> (DVec3, f64) {
        (
            (self.min + self.max) / 2.0,
            (self.max - self.min).length() / 2.0,
        )
    }

    /// Whether the segment `o + t d`, t in [0, tmax], meets the box (slab test).
    fn meets(&self, o: DVec3, d: DVec3, tmax: f64) -> bool {
        let inv = d.recip();
        let t0 = (self.min - o) * inv;
        let t1 = (self.max - o) * inv;
        let near = t0.min(t1).max_element().max(0.0);
        let far = t0.max(t1).min_element().min(tmax);
        // NaN (a zero direction component with o on a slab plane) counts as a hit.
        !(near > far)
    }
}

/// Probes of the ambient light per sample of a real pixel (`ambient_probes`).
pub const AMBIENT_PROBES: u32 = 1;

/// The share of a real point's cosine-weighted hemisphere (solid angle) below which the CG
/// scene's bounding sphere is probed only now and then ([`ambient_probes`]): about
/// the most that the noise of one such probe can darken a pixel by, under light of even
/// luminance.
const MIN_PROBED_SHARE: f64 = 0.01;

/// Offset of shadow-ray origins along the real surface normal, relative to the depth.
const SHADOW_OFFSET: f64 = 1e-4;

impl Context<'_> {
    /// The closest CG hit of a ray (tmin 0), passing semi-transparent CG as `blend` says,
    /// skipping the BVH for rays that miss its box.
    fn closest(&self, ray: &crate::camera::Ray64, blend: Blend) -> Option<crate::bvh::Hit> {
        if !self.bounds.meets(ray.origin, ray.direction, f64::INFINITY) {
            return None;
        }
        self.bvh.closest(self.scene, ray, 0.0, blend)
    }

    fn eye_index(&self, eye: Eye, i: u32, ey: u32) -> usize {
        let h = self.panorama.eye_height();
        let j = match eye {
            Eye::Left => ey,
            Eye::Right => ey + h,
        };
        (j * self.panorama.width() + i) as usize
    }

    /// The real depth of an eye pixel (+inf where unknown).
    fn real_depth(&self, eye: Eye, i: u32, ey: u32) -> f64 {
        if self.rows[ey as usize].1 {
            self.depth.depth[self.eye_index(eye, i, ey)]
        } else {
            f64::INFINITY
        }
    }

    /// The real surface point seen by the centre of an eye pixel, rig frame.
    fn real_point(&self, eye: Eye, i: u32, ey: u32) -> Option<DVec3> {
        let t = self.real_depth(eye, i, ey);
        t.is_finite().then(|| {
            let r = self.panorama.eye_ray(eye, i as f64 + 0.5, ey as f64 + 0.5);
            r.origin + r.direction * t
        })
    }

    /// The real surface normal at eye pixel (i, ey) with point `p` seen along `dir`: the cross
    /// product of the shorter of the forward and backward differences to the neighbours in x
    /// (wrapping) and in y, facing the viewer; `-dir` where the neighbours are unknown.
    fn real_normal(&self, eye: Eye, i: u32, ey: u32, p: DVec3, dir: DVec3) -> DVec3 {
        let w = self.panorama.width() as i64;
        let h = self.panorama.eye_height() as i64;
        let at = |di: i64, dj: i64| -> Option<DVec3> {
            let jj = ey as i64 + dj;
            if jj < 0 || jj >= h {
                return None;
            }
            self.real_point(eye, (i as i64 + di).rem_euclid(w) as u32, jj as u32)
        };
        let shorter = |a: Option<DVec3>, b: Option<DVec3>| match (a, b) {
            (Some(a), Some(b)) => Some(if a.length_squared() <= b.length_squared() {
                a
            } else {
                b
            }),
            (a, b) => a.or(b),
        };
        let tx = shorter(at(1, 0).map(|q| q - p), at(-1, 0).map(|q| p - q));
        let ty = shorter(at(0, 1).map(|q| q - p), at(0, -1).map(|q| p - q));
        let n = match (tx, ty) {
            (Some(a), Some(b)) => a.cross(b).normalize_or_zero(),
            _ => DVec3::ZERO,
        };
        if n == DVec3::ZERO {
            -dir
        } else if n.dot(dir) > 0.0 {
            -n
        } else {
            n
        }
    }

    /// The bright region's pixels as lights, in [`BrightRegion::pixels`]'s order.
    fn bright_patches(&self) -> Vec<Patch> {
        let Some(bright) = &self.bright.as_ref().filter(|_| self.settings.shadows) else {
            return Vec::new();
        };
        let (w, h) = (self.panorama.width(), self.panorama.eye_height());
        let pixels: Vec<((u32, u32), f64)> = bright
            .pixels()
            .zip(bright.pixel_gains(&self.real.linear[..(w * h) as usize]))
            .collect();
        pixels
            .par_iter()
            .map(|&((px, py), gain)| {
                let ray = self
                    .panorama
                    .eye_ray(Eye::Left, px as f64 + 0.5, py as f64 + 0.5);
                let t = self.real_depth(Eye::Left, px, py);
                if !t.is_finite() {
                    return Patch::Distant {
                        dir: ray.direction,
                        gain,
                    };
                }
                let point = ray.origin + ray.direction * t;
                let normal = self.real_normal(Eye::Left, px, py, point, ray.direction);
                let cos = (-normal.dot(ray.direction)).max(MIN_PATCH_COS);
                Patch::Placed {
                    point,
                    normal,
                    area: gain * t * t / cos,
                    size: t * t * cell_solid_angle(py, w, h) / cos,
                }
            })
            .collect()
    }

    fn pixel(&self, i: u32, j: u32, count: &mut RayCount) -> PixelOut {
        let (eye, ey_f) = self.panorama.split(j as f64 + 0.5);
        let ey = ey_f as u32;
        let idx = (j * self.panorama.width() + i) as usize;
        let unchanged = PixelOut {
            color: self.real.linear[idx],
            coverage: 0.0,
            center: false,
            cg_depth: f32::INFINITY,
            object: 0,
            shadow: 1.0,
        };
        if !self.rows[ey as usize].0 {
            return unchanged;
        }
        let real_t = self.real_depth(eye, i, ey);
        let mut out = unchanged;
        // The point-sampled truth at the pixel centre, as `rigtrace ods` samples it.
        let centre = self.panorama.ray(i as f64 + 0.5, j as f64 + 0.5);
        count.primary += 1;
        if let Some(hit) = self.closest(&centre, Blend::Median) {
            out.cg_depth = hit.t as f32;
            if hit.t < real_t {
                out.center = true;
                out.object = self.scene.triangles[hit.triangle as usize].object;
            }
        }
        // The real surface and its normal, for the shadow catcher.
        let shadow_lights = self.settings.shadows
            && real_t.is_finite()
            && (!self.scene.lights.is_empty() || self.bright.is_some() || self.ambient.is_some());
        let normal = shadow_lights.then(|| {
            let p = centre.origin + centre.direction * real_t;
            self.real_normal(eye, i, ey, p, centre.direction)
        });
        let spp = self.settings.spp;
        // The samples that hit CG before the real surface, and their random streams: their
        // paths are traced together below (each as it would be alone).
        let mut cg_paths = Vec::new();
        let mut cg_rngs = Vec::new();
        let mut light_rays = Vec::new();
        for s in 0..spp {
            let mut rng = Rng::new(
                self.settings.frame,
                crate::ods::PANORAMA_STREAM,
                idx as u64,
                s,
            );
            let (jx, jy) = (rng.next_f64(), rng.next_f64());
            let ray = self.panorama.ray(i as f64 + jx, j as f64 + jy);
            let hit = self.closest(&ray, Blend::Sampled);
            if let Some(h) = hit.filter(|h| h.t < real_t) {
                cg_paths.push((ray, Some(h)));
                cg_rngs.push(rng);
                continue;
            }
            count.primary += 1;
            let Some(n) = normal else { continue };
            let p = ray.origin + ray.direction * real_t;
            let o = p + n * (SHADOW_OFFSET * real_t.max(1.0));
            self.light_rays(o, n, &mut rng, &mut light_rays);
        }
        let mut colours = vec![[0.0f32; 3]; cg_paths.len()];
        self.integrator
            .radiance_batch(&cg_paths, &mut cg_rngs, &mut colours, count);
        let mut cg_sum = [0.0f64; 3];
        for c in &colours {
            for k in 0..3 {
                cg_sum[k] += c[k] as f64;
            }
        }
        let n_cg = cg_paths.len() as u32;
        let n_bg = spp - n_cg;
        if let (Some(n), true) = (normal, n_bg > 0) {
            let ambient = self.ambient.as_ref().map_or(0.0, |a| a.irradiance(n));
            out.shadow = self.unblocked_share(&light_rays, ambient * n_bg as f64, count) as f32;
        }
        out.coverage = n_cg as f32 / spp as f32;
        if out.changed() {
            let real = self.real.linear[idx];
            let bg = n_bg as f32 / spp as f32 * out.shadow;
            out.color = [0, 1, 2].map(|k| (cg_sum[k] / spp as f64) as f32 + real[k] * bg);
        }
        out
    }

    /// The rays of one sample of the light reaching real surface point `o` (already offset)
    /// with normal `n`, appended to `rays`: one to each of the CG scene's point, spot and directional
    /// lights (exact), one to a [`Patch`] of the panorama's bright region, and
    /// probes of the ambient light (the rest of the environment, from infinity, as it lights
    /// the CG objects).
    fn light_rays(&self, o: DVec3, n: DVec3, rng: &mut Rng, rays: &mut Vec<LightRay>) {
        let mut add = |dir: DVec3, dist: f64, e: f64| {
            let cos = n.dot(dir);
            if cos > 0.0 && e > 0.0 {
                rays.push(LightRay {
                    origin: o,
                    dir,
                    dist,
                    light: Carries::Irradiance(e * cos),
                });
            }
        };
        for light in &self.scene.lights {
            match *light {
                Light::Point {
                    position,
                    intensity,
                    spot,
                    range,
                } => {
                    let d = position.as_dvec3() - o;
                    let dist = d.length();
                    if dist > 0.0 {
                        let mut e = luminance(intensity) as f64 / (dist * dist);
                        if let Some(range) = range {
                            e *= crate::scene::range_window(range, dist as f32) as f64;
                        }
                        if let Some(spot) = spot {
                            e *= spot.falloff(-(d / dist).as_vec3()) as f64;
                        }
                        add(d / dist, dist * (1.0 - 1e-4), e);
                    }
                }
                Light::Directional {
                    direction,
                    irradiance,
                } => add(
                    -direction.as_dvec3().normalize(),
                    f64::INFINITY,
                    luminance(irradiance) as f64,
                ),
            }
        }
        if let Some(b) = &self.bright {
            // A pixel of the bright region: light from its patch, or from infinity.
            let (_, _, index) = b.sample(rng);
            match self.patches[index] {
                Patch::Placed {
                    point,
                    normal,
                    area,
                    size,
                } => {
                    let d = point - o;
                    let dist = d.length();
                    let cos_e = -normal.dot(d) / dist;
                    if dist > 0.0 && cos_e > 0.0 {
                        // No nearer than the patch is wide: a point beside it does not see
                        // it as a point.
                        let d2 = (dist * dist).max(size);
                        add(d / dist, dist, b.total * area * cos_e / d2);
                    }
                }
                Patch::Distant { dir, gain } => add(dir, f64::INFINITY, b.total * gain),
            }
        }
        if self.ambient.is_some() {
            ambient_probes(o, n, self.sphere, rng, rays);
        }
    }

    /// Whether a CG surface crosses `ray` within `dist` of its origin.
    fn blocked(&self, ray: &LightRay, dist: f64, count: &mut RayCount) -> bool {
        count.shadow += 1;
        self.bounds.meets(ray.origin, ray.dir, dist)
            && self.bvh.occluded(
                self.scene,
                Segment::new(ray.origin.as_vec3(), ray.dir.as_vec3(), 0.0, dist as f32),
            )
    }

    /// The unblocked share, in [0, 1], of the irradiance (luminance) that `rays` carry plus
    /// `ambient` (the ambient irradiance, less what the blocked probes among `rays` estimate
    /// blocked); 1 where no CG surface blocks any of them, and then without looking up any
    /// light.
    fn unblocked_share(&self, rays: &[LightRay], ambient: f64, count: &mut RayCount) -> f64 {
        let Some(first) = rays.iter().position(|r| self.blocked(r, r.dist, count)) else {
            return 1.0;
        };
        let (mut visible, mut total) = (ambient, ambient);
        for (i, r) in rays.iter().enumerate() {
            let b = i == first || (i > first && self.blocked(r, r.dist, count));
            match r.light {
                Carries::Irradiance(e) => {
                    total += e;
                    if !b {
                        visible += e;
                    }
                }
                Carries::Probe(weight) => {
                    if b {
                        visible -= weight * self.ambient_light(r.dir).unwrap_or(0.0);
                    }
                }
            }
        }
        // (An infinite light, from an infinite pixel, leaves the pixel as it is.)
        let share = visible / total;
        if total > 0.0 && share.is_finite() {
            share.clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// The ambient light (luminance) arriving from unit direction `dir`: the environment that
    /// lights the CG objects, at infinity. With image-based light that is the left eye's pixel
    /// in that direction, and `None` where the pixel belongs to the bright region, whose light
    /// the bright-region sample carries.
    fn ambient_light(&self, dir: DVec3) -> Option<f64> {
        let Some(bright) = &self.bright else {
            let l = luminance(self.scene.environment.radiance(dir.as_vec3())) as f64;
            return Some(l.max(0.0));
        };
        let (w, h) = (self.panorama.width(), self.panorama.eye_height());
        let (px, py) = equirect_pixel(dir, w, h);
        (!bright.contains(px, py))
            .then(|| (luminance(self.real.linear[(py * w + px) as usize]) as f64).max(0.0))
    }
}

/// The grid (columns, rows) of the ambient light's luminance, panorama convention.
const AMBIENT_TEXELS: (u32, u32) = (64, 32);

/// The grid of normals at which [`AmbientIrradiance`] integrates: column m at theta =
/// 2 pi m / columns, row k at phi = pi k / (rows - 1) (both poles included).
const IRRADIANCE_NORMALS: (u32, u32) = (64, 33);

/// The direction of continuous coordinates (x, y) of a `w` x `h` equirect grid, panorama
/// convention (spec 4): theta = 2 pi x / w from +z towards +x, phi = pi (1 - y / h) from +y.
fn equirect_dir(x: f64, y: f64, w: u32, h: u32) -> DVec3 {
    let theta = std::f64::consts::TAU * x / w as f64;
    let phi = std::f64::consts::PI * (1.0 - y / h as f64);
    DVec3::new(theta.sin() * phi.sin(), phi.cos(), theta.cos() * phi.sin())
}

/// Directions per side of an [`AMBIENT_TEXELS`] cell that [`ambient_texels`] averages: a
/// cell of a 4096 x 2048 map is 64 x 64 pixels, so a small sun may still fall between them.
const TEXEL_DIRECTIONS: u32 = 16;

/// The mean luminance (negative taken as 0) over each cell of an [`AMBIENT_TEXELS`] grid of
/// an environment given by direction: [`TEXEL_DIRECTIONS`]^2 directions per cell, on a grid
/// in the cell's angles, each weighted by the sine of its polar angle (the solid angle it
/// stands for).
fn ambient_texels(luminance_at: impl Fn(DVec3) -> f64 + Sync) -> Vec<f64> {
    let (gw, gh) = AMBIENT_TEXELS;
    let n = TEXEL_DIRECTIONS;
    let cells: Vec<(u32, u32)> = (0..gh)
        .flat_map(|ty| (0..gw).map(move |tx| (tx, ty)))
        .collect();
    cells
        .par_iter()
        .map(|&(tx, ty)| {
            let (mut sum, mut weights) = (0.0, 0.0);
            for sy in 0..n {
                let y = ty as f64 + (sy as f64 + 0.5) / n as f64;
                let weight = (std::f64::consts::PI * y / gh as f64).sin();
                weights += weight * n as f64;
                for sx in 0..n {
                    let x = tx as f64 + (sx as f64 + 0.5) / n as f64;
                    sum += weight * luminance_at(equirect_dir(x, y, gw, gh)).max(0.0);
                }
            }
            sum / weights
        })
        .collect()
}

/// The irradiance (luminance) that ambient light from infinity gives a surface, by its unit
/// normal: the light's mean luminance per cell of an [`AMBIENT_TEXELS`] grid, times the cell's
/// solid angle and the cosine to its centre (0 below the surface), summed at each normal of
/// [`IRRADIANCE_NORMALS`] and interpolated between them.
#[derive(Clone, Debug)]
struct AmbientIrradiance {
    /// Irradiance at the grid's normals, row-major.
    table: Vec<f64>,
}

impl AmbientIrradiance {
    /// From the luminance per cell, row-major (`None` if it is all black).
    fn new(texels: &[f64]) -> Option<Self> {
        if !texels.iter().any(|&l| l > 0.0) {
            return None;
        }
        let (gw, gh) = AMBIENT_TEXELS;
        let cells: Vec<(DVec3, f64)> = (0..gh)
            .flat_map(|ty| (0..gw).map(move |tx| (tx, ty)))
            .zip(texels)
            .filter(|(_, l)| **l > 0.0)
            .map(|((tx, ty), &l)| {
                (
                    equirect_dir(tx as f64 + 0.5, ty as f64 + 0.5, gw, gh),
                    l * cell_solid_angle(ty, gw, gh),
                )
            })
            .collect();
        let (nw, nh) = IRRADIANCE_NORMALS;
        let table = (0..nh)
            .flat_map(|k| (0..nw).map(move |m| (m, k)))
            .map(|(m, k)| {
                let n = normal_at(m, k);
                cells.iter().map(|(d, e)| e * n.dot(*d).max(0.0)).sum()
            })
            .collect();
        Some(AmbientIrradiance { table })
    }

    /// The irradiance on a surface of unit normal `n` (rig frame).
    fn irradiance(&self, n: DVec3) -> f64 {
        let (nw, nh) = IRRADIANCE_NORMALS;
        let theta = n.x.atan2(n.z).rem_euclid(std::f64::consts::TAU);
        let phi = n.y.clamp(-1.0, 1.0).acos();
        let fm = theta / std::f64::consts::TAU * nw as f64;
        let fk = phi / std::f64::consts::PI * (nh - 1) as f64;
        let (m0, k0) = ((fm as u32).min(nw - 1), (fk as u32).min(nh - 2));
        let (a, b) = (fm - m0 as f64, fk - k0 as f64);
        let at = |m: u32, k: u32| self.table[(k * nw + m % nw) as usize];
        (1.0 - b) * ((1.0 - a) * at(m0, k0) + a * at(m0 + 1, k0))
            + b * ((1.0 - a) * at(m0, k0 + 1) + a * at(m0 + 1, k0 + 1))
    }
}

/// The normal at column `m`, row `k` of [`IRRADIANCE_NORMALS`].
fn normal_at(m: u32, k: u32) -> DVec3 {
    let (nw, nh) = IRRADIANCE_NORMALS;
    let theta = std::f64::consts::TAU * m as f64 / nw as f64;
    let phi = std::f64::consts::PI * k as f64 / (nh - 1) as f64;
    DVec3::new(theta.sin() * phi.sin(), phi.cos(), theta.cos() * phi.sin())
}

/// A pixel of the bright region as a light: a small Lambertian emitter placed by the depth
/// panorama, with the radiance the rig sees. `gain` is the pixel's luminance x solid angle x
/// its cell's pixels over its cell's (what a pixel picked uniformly in its cell stands for).
#[derive(Clone, Copy, Debug)]
enum Patch {
    /// The surface seen by the pixel's left-eye ray: `point` (rig frame), unit `normal`
    /// (facing the rig), `area` = gain x depth^2 / cos (the cosine at least
    /// [`MIN_PATCH_COS`]), and `size`, the pixel's area on the surface (m^2).
    Placed {
        point: DVec3,
        normal: DVec3,
        area: f64,
        size: f64,
    },
    /// The pixel's depth is unknown: light from infinity, along unit `dir`.
    Distant { dir: DVec3, gain: f64 },
}

/// The smallest cosine between a bright patch's normal and the rig's view of it that
/// [`Patch::Placed`] takes: a surface seen edge-on (its normal uncertain) spans at most 5
/// times its apparent area.
const MIN_PATCH_COS: f64 = 0.2;

/// The probes of the ambient light that CG objects may block at `o` (normal `n`), appended
/// to `rays`: [`AMBIENT_PROBES`] directions uniform in the cone of the CG scene's bounding
/// sphere `(centre, radius)` (cosine-weighted over the hemisphere from inside it), each
/// weighted so that the sum over the blocked ones of weight x luminance estimates the blocked
/// irradiance. Where the sphere could block less than [`MIN_PROBED_SHARE`] of the light, the
/// probes are taken with probability share / that (weights divided by it).
fn ambient_probes(
    o: DVec3,
    n: DVec3,
    (centre, radius): (DVec3, f64),
    rng: &mut Rng,
    rays: &mut Vec<LightRay>,
) {
    let to_c = centre - o;
    let d2 = to_c.length_squared();
    let mut probe = |dir: DVec3, weight: f64| {
        rays.push(LightRay {
            origin: o,
            dir,
            dist: f64::INFINITY,
            light: Carries::Probe(weight),
        })
    };
    if d2 <= radius * radius {
        // Inside the sphere: directions of density cos / pi carry pi L each.
        let weight = std::f64::consts::PI / AMBIENT_PROBES as f64;
        for _ in 0..AMBIENT_PROBES {
            let (u1, u2) = (rng.next_f32(), rng.next_f32());
            probe(
                crate::bsdf::cosine_sample(n.as_vec3(), u1, u2).as_dvec3(),
                weight,
            );
        }
        return;
    }
    let dist = d2.sqrt();
    let axis = to_c / dist;
    let sin_a = radius / dist;
    let cos_a = (1.0 - sin_a * sin_a).sqrt();
    // The cone's solid angle, and a bound on the share of the cosine-weighted hemisphere
    // in it (a loose one where its axis is below the horizon).
    let solid = std::f64::consts::TAU * (1.0 - cos_a);
    let elevation = n.dot(axis) + sin_a;
    if !(elevation > 0.0) {
        return;
    }
    let share = solid * elevation.min(1.0) / std::f64::consts::PI;
    let keep = (share / MIN_PROBED_SHARE).min(1.0);
    if keep < 1.0 && rng.next_f64() >= keep {
        return;
    }
    let (t, b) = axis.any_orthonormal_pair();
    for _ in 0..AMBIENT_PROBES {
        let (u1, u2) = (rng.next_f64(), rng.next_f64());
        let cos_t = 1.0 - u1 * (1.0 - cos_a);
        let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        let dir = (t * (sin_t * c) + b * (sin_t * s) + axis * cos_t).normalize();
        let cos = n.dot(dir);
        if cos > 0.0 {
            probe(dir, solid * cos / (AMBIENT_PROBES as f64 * keep));
        }
    }
}

/// A shadow-catcher ray from a real surface point toward some light, rig frame.
struct LightRay {
    origin: DVec3,
    /// Unit direction.
    dir: DVec3,
    /// How far a CG surface blocks it, metres.
    dist: f64,
    light: Carries,
}

/// What a [`LightRay`] carries.
enum Carries {
    /// This irradiance (luminance, cosine included).
    Irradiance(f64),
    /// A probe of the ambient light: where blocked, it takes this weight times the luminance
    /// from its direction off the ambient irradiance.
    Probe(f64),
}

/// The pixel (column, row) of a `w` x `h` equirect image (panorama convention, spec 4: row 0
/// at phi = pi, straight up) seen from the rig centre in direction `d` (any length > 0).
fn equirect_pixel(d: DVec3, w: u32, h: u32) -> (u32, u32) {
    let theta = d.x.atan2(d.z).rem_euclid(std::f64::consts::TAU);
    let phi = (d.y / d.length()).clamp(-1.0, 1.0).acos();
    let px = ((theta / std::f64::consts::TAU * w as f64) as u32).min(w - 1);
    let py = (((1.0 - phi / std::f64::consts::PI) * h as f64) as u32).min(h - 1);
    (px, py)
}

/// Inserts the objects of `scene` (rig frame) into the real panorama `color` with depth
/// `depth` seen through the rig `rig`, and writes in `out`: `color.png` (the composite, at the
/// input's bit depth; plus `color.exr` for an EXR input), `depth.png` or `depth.exr` (the
/// input's encoding, nearer CG replacing the real depth at pixel centres), `matte.png` (16-bit
/// CG coverage per pixel, over-under like the input), `matte.exr` (`coverage`, `center`,
/// `shadow`, `cgDepth`, `objectId`), `rig.json` (a copy of the metadata) and
/// `composite.json` (inputs, settings, figures). Call [`check_inputs`] first. `on_row` is
/// called with the number of rows done.
pub fn composite(
    rig: &RigMetadata,
    color: &ColorPanorama,
    depth: &DepthPanorama,
    mut scene: Scene,
    settings: &CompositeSettings,
    out: &Path,
    on_row: &(dyn Fn(usize) + Sync),
) -> Result<CompositeStats> {
    let start = Instant::now();
    if scene.rig_track.is_some() {
        return Err(Error::field(
            &scene.source,
            "rig",
            "a composite places CG objects in the rig frame of the panorama: expected no [rig] pose",
        ));
    }
    if scene.triangles.is_empty() {
        return Err(Error::parse(
            &scene.source,
            "expected at least one object to insert, found none",
        ));
    }
    let w = color.width;
    let panorama = Panorama::new(
        PanoramaKind::Ods,
        w,
        rig.ipd(),
        rig.distortion_delta(),
        rig.coverage(),
    )
    .map_err(Error::Invalid)?;
    // Posed at the frame's time (an error there names the frame).
    scene.check_frames(&[settings.frame], rig.frames_per_second())?;
    let eye_h = panorama.eye_height();
    let left_eye = RgbImage {
        width: w,
        height: eye_h,
        pixels: color.linear[..(w * eye_h) as usize].to_vec(),
    };
    let bright = if settings.env_light {
        let b = BrightRegion::new(&left_eye);
        scene.environment = Environment::Map {
            image: left_eye,
            intensity: 1.0,
            rotation: 0.0,
        };
        b
    } else {
        None
    };
    // The ambient light: the panorama less its bright region, or the CG scene's environment.
    let ambient = AmbientIrradiance::new(&match &bright {
        Some(b) => b.texels_outside(&color.linear[..(w * eye_h) as usize]),
        None => ambient_texels(|d| luminance(scene.environment.radiance(d.as_vec3())) as f64),
    });
    let bvh = Bvh::build(&scene);
    let bounds = Bounds::of(&scene);
    let rows = (0..eye_h)
        .map(|ey| {
            let (_, phi) = panorama.angles(0.0, ey as f64 + 0.5);
            (
                panorama.bands().covered(phi),
                panorama.bands().depth_covered(phi),
            )
        })
        .collect();
    let mut ctx = Context {
        panorama: &panorama,
        scene: &scene,
        bvh: &bvh,
        integrator: Integrator::new(&scene, &bvh, settings.bounces),
        real: color,
        depth,
        settings: *settings,
        bright,
        patches: Vec::new(),
        ambient,
        sphere: bounds.sphere(),
        rows,
        bounds,
    };
    ctx.patches = ctx.bright_patches();
    let done = AtomicUsize::new(0);
    let mut pixels = vec![
        PixelOut {
            color: [0.0; 3],
            coverage: 0.0,
            center: false,
            cg_depth: f32::INFINITY,
            object: 0,
            shadow: 1.0,
        };
        (w * w) as usize
    ];
    let counts: Vec<RayCount> = pixels
        .par_chunks_mut(w as usize)
        .enumerate()
        .map(|(j, row)| {
            let mut count = RayCount::default();
            for (i, px) in row.iter_mut().enumerate() {
                *px = ctx.pixel(i as u32, j as u32, &mut count);
            }
            on_row(done.fetch_add(1, Ordering::Relaxed) + 1);
            count
        })
        .collect();
    let mut stats = CompositeStats::default();
    for count in counts {
        stats.rays.add(count);
    }
    stats.cg_pixels = pixels.iter().filter(|p| p.coverage > 0.0).count() as u64;
    stats.shadowed_pixels = pixels.iter().filter(|p| p.shadow < 1.0).count() as u64;
    // The outputs are put in place together once all are written (io::OutputSet).
    let outputs = crate::io::OutputSet::begin(out);
    write_outputs(rig, color, depth, &pixels, out)?;
    // The encodings' other files, which an earlier run into `out` may have left.
    if color.encoding != ColorEncoding::Exr {
        outputs.remove_at_commit(&out.join("color.exr"));
    }
    outputs.remove_at_commit(&out.join(match depth.encoding {
        DepthEncoding::Png { .. } => "depth.exr",
        DepthEncoding::Exr { .. } => "depth.png",
    }));
    stats.time = start.elapsed();
    crate::io::write_json(
        &out.join("composite.json"),
        &serde_json::json!({
            "generator": "rigtrace composite",
            "color": color.path.display().to_string(),
            "color_encoding": format!("{:?}", color.encoding),
            "depth": depth.path.display().to_string(),
            "depth_encoding": match &depth.encoding {
                DepthEncoding::Png { bits } => format!("Png {{ bits: {bits} }}"),
                DepthEncoding::Exr { channel, .. } => format!("Exr {{ channel: {channel:?} }}"),
            },
            "cg_scene": scene.source.display().to_string(),
            "size": [w, w],
            "layout": "over-under, the left eye (W x W/2) on top; rays of shared/spec/jump-ods-math.md section 4 with the IPD, delta and pole bands of rig.json",
            "spp": settings.spp,
            "bounces": settings.bounces,
            "shadows": settings.shadows,
            "env_light": settings.env_light,
            "frame": settings.frame,
            "cg_pixels": stats.cg_pixels,
            "shadowed_pixels": stats.shadowed_pixels,
            "rays": stats.rays.total(),
            "seconds": stats.time.as_secs_f64(),
            "matte.exr": {
                "coverage": "share of the pixel's samples that see CG nearer than the real depth",
                "center": "1 where the pixel-centre ray sees CG nearer than the real depth",
                "shadow": "factor the real colour was multiplied by (1 = unchanged)",
                "cgDepth": "distance to the CG surface along the pixel-centre ray, metres (+inf: none)",
                "objectId": "CG object id at the pixel centre where it is in front (0: none), see the CG scene's objects in order",
            },
            "objects": scene.objects,
        }),
    )?;
    outputs.commit()?;
    Ok(stats)
}

fn write_outputs(
    rig: &RigMetadata,
    color: &ColorPanorama,
    depth: &DepthPanorama,
    pixels: &[PixelOut],
    out: &Path,
) -> Result<()> {
    let (w, h) = (color.width, color.height);
    let min_depth = rig.minimum_encodable_depth();
    // The linear colour of an EXR-encoded panorama, which its EXR and its PNG both read.
    let rgb: Vec<[f32; 3]>;
    let mut jobs: Vec<crate::io::WriteJob> = Vec::new();
    // Colour: unchanged pixels keep their codes.
    let encode = |code: fn(f32) -> u16| -> Vec<u16> {
        pixels
            .iter()
            .enumerate()
            .flat_map(|(k, p)| {
                if p.changed() {
                    p.color.map(code)
                } else {
                    [0, 1, 2].map(|c| color.codes[3 * k + c])
                }
            })
            .collect()
    };
    let color_png = out.join("color.png");
    match color.encoding {
        ColorEncoding::Srgb8 => {
            let bytes: Vec<u8> = encode(|c| srgb8(c).into())
                .into_iter()
                .map(|v| v as u8)
                .collect();
            jobs.push(Box::new(move || {
                let img = image::RgbImage::from_raw(w, h, bytes).expect("buffer matches size");
                crate::io::write_png(&color_png, &img)
            }));
        }
        ColorEncoding::Srgb16 => {
            let values = encode(|c| (linear_to_srgb(c) * 65535.0 + 0.5).floor() as u16);
            jobs.push(Box::new(move || {
                let img = image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w, h, values)
                    .expect("buffer matches size");
                crate::io::write_png(&color_png, &img)
            }));
        }
        ColorEncoding::Exr => {
            rgb = pixels.iter().map(|p| p.color).collect();
            let rgb = &rgb;
            let exr = out.join("color.exr");
            let channels = ["R", "G", "B"]
                .iter()
                .enumerate()
                .map(|(c, name)| ExrChannel::component(name, rgb, c))
                .collect();
            jobs.push(Box::new(move || crate::io::write_exr(&exr, w, h, channels)));
            jobs.push(Box::new(move || {
                crate::io::write_png_srgb(&color_png, w, h, rgb)
            }));
        }
    }
    // Depth: nearer CG replaces the real depth where the pixel-centre ray sees CG; the other
    // pixels keep their stored values (a PNG's codes come back from their decoded depth).
    match &depth.encoding {
        DepthEncoding::Png { bits } => {
            let bits = *bits;
            let codes: Vec<u16> = pixels
                .iter()
                .zip(&depth.depth)
                .map(|(p, &d)| {
                    let d = if p.center { p.cg_depth as f64 } else { d };
                    crate::depth::encode(d, min_depth, bits)
                })
                .collect();
            let path = out.join("depth.png");
            jobs.push(Box::new(move || {
                if bits == 8 {
                    let bytes = codes.into_iter().map(|v| v as u8).collect();
                    crate::io::write_png(
                        &path,
                        &image::GrayImage::from_raw(w, h, bytes).expect("buffer matches size"),
                    )
                } else {
                    crate::io::write_png_gray16(&path, w, h, codes)
                }
            }));
        }
        DepthEncoding::Exr { channel, stored } => {
            let values: Vec<f32> = pixels
                .iter()
                .zip(stored)
                .map(|(p, &d)| if p.center { p.cg_depth } else { d })
                .collect();
            let path = out.join("depth.exr");
            let channel = channel.clone();
            jobs.push(Box::new(move || {
                crate::io::write_exr(&path, w, h, vec![ExrChannel::f32(&channel, values)])
            }));
        }
    }
    // Matte.
    let coverage: Vec<f32> = pixels.iter().map(|p| p.coverage).collect();
    let matte_png = out.join("matte.png");
    let codes = coverage
        .iter()
        .map(|&c| (c * 65535.0).round() as u16)
        .collect();
    jobs.push(Box::new(move || {
        crate::io::write_png_gray16(&matte_png, w, h, codes)
    }));
    let matte_exr = out.join("matte.exr");
    let channels = vec![
        ExrChannel::f32("coverage", coverage),
        ExrChannel::f32(
            "center",
            pixels
                .iter()
                .map(|p| p.center as u8 as f32)
                .collect::<Vec<_>>(),
        ),
        ExrChannel::f32(
            "shadow",
            pixels.iter().map(|p| p.shadow).collect::<Vec<_>>(),
        ),
        ExrChannel::f32(
            "cgDepth",
            pixels.iter().map(|p| p.cg_depth).collect::<Vec<_>>(),
        ),
        ExrChannel::u32(
            "objectId",
            pixels.iter().map(|p| p.object).collect::<Vec<_>>(),
        ),
    ];
    jobs.push(Box::new(move || {
        crate::io::write_exr(&matte_exr, w, h, channels)
    }));
    let rig_path = out.join("rig.json");
    jobs.push(Box::new(move || rig.write(&rig_path)));
    crate::io::write_in_parallel(jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ambient_probes_weigh_the_cosine_integral_over_the_sphere() {
        // Under light of luminance 1, a sphere wholly above a surface blocks pi sin^2(a)
        // cos(b) of its irradiance (a: its angular radius, b: its centre from the normal);
        // every probe points at the sphere, so their weights must sum to that on average, near
        // (every sample probed) and far (probed now and then), and to pi from inside.
        let n = DVec3::NEG_Y;
        let pi = std::f64::consts::PI;
        for (centre, radius, want) in [
            (DVec3::new(0.0, -0.5, 0.0), 0.3, pi * 0.36),
            (DVec3::new(0.6, -0.8, 0.0), 0.1, pi * 0.01 * 0.8),
            (DVec3::new(3.0, -4.0, 0.0), 0.1, pi * 0.0004 * 0.8),
            (DVec3::new(0.0, -0.1, 0.0), 0.3, pi),
        ] {
            let mut rng = Rng::new(1, 2, 3, 4);
            let (mut sum, mut rays) = (0.0, Vec::new());
            let trials = 1_000_000;
            for _ in 0..trials {
                rays.clear();
                ambient_probes(DVec3::ZERO, n, (centre, radius), &mut rng, &mut rays);
                for r in &rays {
                    let Carries::Probe(w) = r.light else {
                        panic!("not a probe")
                    };
                    sum += w;
                }
            }
            let mean = sum / trials as f64;
            assert!(
                (mean - want).abs() < 0.02 * want,
                "{centre}, {radius}: {mean}, expected {want}"
            );
        }
    }

    #[test]
    fn ambient_irradiance_is_the_cosine_integral_of_the_light() {
        let (gw, gh) = AMBIENT_TEXELS;
        // A uniform environment gives pi L on any surface.
        let uniform = AmbientIrradiance::new(&vec![0.5; (gw * gh) as usize]).unwrap();
        // The sky only (upper half, -y): pi L facing up, 0 facing down, pi L / 2 on a wall.
        let sky: Vec<f64> = (0..gh)
            .flat_map(|ty| (0..gw).map(move |_| if ty < gh / 2 { 0.5 } else { 0.0 }))
            .collect();
        let sky = AmbientIrradiance::new(&sky).unwrap();
        let pi = std::f64::consts::PI;
        let mut rng = Rng::new(0, 0, 0, 0);
        for _ in 0..200 {
            let n = crate::bsdf::cosine_sample(
                glam::Vec3::new(0.3, -0.5, 0.8).normalize(),
                rng.next_f32(),
                rng.next_f32(),
            )
            .as_dvec3();
            let e = uniform.irradiance(n);
            assert!((e - 0.5 * pi).abs() < 0.01 * 0.5 * pi, "{n}: {e}");
            // A half-space light: 0.5 pi L (1 + cos of the normal to straight up) / 2.
            let want = 0.5 * pi * (1.0 - n.y) / 2.0;
            let e = sky.irradiance(n);
            assert!(
                (e - want).abs() < 0.01 * 0.5 * pi,
                "{n}: {e}, expected {want}"
            );
        }
        for (n, want) in [
            (DVec3::NEG_Y, 0.5 * pi),
            (DVec3::Y, 0.0),
            (DVec3::X, 0.25 * pi),
        ] {
            assert!(
                (sky.irradiance(n) - want).abs() < 0.01,
                "{n}: {}",
                sky.irradiance(n)
            );
        }
        assert!(AmbientIrradiance::new(&vec![0.0; (gw * gh) as usize]).is_none());
    }

    /// The ambient light's cells weigh their pixels (or directions) by solid angle: light in
    /// the top quarter of the top cells' rows, around straight up, is a sixteenth of those
    /// cells' solid angle, (1 - cos(pi / 128)) / (1 - cos(pi / 32)), not a quarter.
    #[test]
    fn ambient_cells_weigh_their_pixels_by_solid_angle() {
        let (gw, gh) = AMBIENT_TEXELS;
        let pi = std::f64::consts::PI;
        let want = (1.0 - (pi / 128.0).cos()) / (1.0 - (pi / 32.0).cos());
        // A 256 x 128 image (cells of 4 x 4 pixels): its top row lit at 1, and a bright patch
        // on the horizon for the region.
        let (w, h) = (4 * gw, 4 * gh);
        let mut pixels = vec![[0.0f32; 3]; (w * h) as usize];
        for p in pixels.iter_mut().take(w as usize) {
            *p = [1.0; 3];
        }
        for y in 60..64 {
            for x in 0..8 {
                pixels[(y * w + x) as usize] = [50.0; 3];
            }
        }
        let image = RgbImage {
            width: w,
            height: h,
            pixels,
        };
        let region = BrightRegion::new(&image).unwrap();
        assert!(!region.contains(10, 0) && region.contains(2, 61));
        let texels = region.texels_outside(&image.pixels);
        for tx in 0..gw {
            let t = texels[tx as usize];
            assert!(
                (t - want).abs() < 1e-9,
                "cell ({tx}, 0): {t}, expected {want}"
            );
            assert_eq!(texels[(gw + tx) as usize], 0.0);
        }
        // The same light given by direction (dir.y = -1 straight up).
        let texels = ambient_texels(|d| if -d.y > (pi / 128.0).cos() { 1.0 } else { 0.0 });
        for tx in 0..gw {
            let t = texels[tx as usize];
            assert!(
                (t - want).abs() < 0.01 * want,
                "cell ({tx}, 0): {t}, expected {want}"
            );
        }
    }

    #[test]
    fn bright_region_picks_the_bright_patch_and_its_irradiance() {
        // A dim map with one bright patch straight up (top rows).
        let (w, h) = (64u32, 32u32);
        let mut pixels = vec![[0.1f32; 3]; (w * h) as usize];
        for p in pixels.iter_mut().take((w * 2) as usize) {
            *p = [10.0; 3];
        }
        let b = BrightRegion::new(&RgbImage {
            width: w,
            height: h,
            pixels,
        })
        .unwrap();
        // The top n rows of 32 span phi in [pi (1 - n/32), pi]: a cap of solid angle
        // 2 pi (1 - cos(n pi/32)). The region is the top two rows and the ring around them,
        // the third row (at 0.1).
        let cap = |n: f64| std::f64::consts::TAU * (1.0 - (n * std::f64::consts::PI / 32.0).cos());
        let (bright, ring) = (10.0 * cap(2.0), 0.1 * (cap(3.0) - cap(2.0)));
        assert!(
            (b.total - bright - ring).abs() < 1e-6 * b.total,
            "{}",
            b.total
        );
        let mut rng = Rng::new(0, 0, 0, 0);
        let mut in_ring = 0;
        for _ in 0..10000 {
            let (x, y, index) = b.sample(&mut rng);
            assert!(x < w && y < 3, "({x}, {y})");
            assert_eq!(b.pixels().nth(index), Some((x, y)));
            in_ring += (y == 2) as u32;
        }
        // Picked in proportion to luminance x solid angle.
        let want = 10000.0 * ring / (bright + ring);
        assert!(
            (in_ring as f64 - want).abs() < 4.0 * want.sqrt() + 1.0,
            "{in_ring} in the ring, expected {want}"
        );
        // The mask is the same pixels.
        assert!(b.contains(5, 2) && !b.contains(5, 3) && b.contains(63, 0));
    }
}
