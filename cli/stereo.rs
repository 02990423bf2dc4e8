//! `rigtrace stereo`: run a stereo matcher on a rectified pair, or on the two eyes of an ODS
//! panorama (which also gives depth).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use rigtrace_renderer::{
    depth, disparity,
    io::{RgbImage, read_exr_rgb, read_ldr_as_linear},
    metadata::RigMetadata,
    panorama::{Panorama, PanoramaKind},
    plugin::{DisparityMap, Params, StereoPair},
};

#[derive(Args)]
pub struct StereoArgs {
    /// The stereo matcher: a built-in's name (`rigtrace plugins` lists them) or an external
    /// plugin's manifest (`path/to/plugin.json`, see plugins/PROTOCOL.md)
    #[arg(long)]
    plugin: String,
    /// Left image (PNG or EXR)
    #[arg(long, requires = "right", conflicts_with = "ods")]
    left: Option<PathBuf>,
    /// Right image, the same size
    #[arg(long, requires = "left")]
    right: Option<PathBuf>,
    /// An over-under ODS panorama (left eye on top): its eyes are matched with wrap-around and
    /// the disparity is turned into depth
    #[arg(long)]
    ods: Option<PathBuf>,
    /// The panorama's metadata [default: rig.json beside --ods]
    #[arg(long, requires = "ods")]
    metadata: Option<PathBuf>,
    /// Output directory
    #[arg(long)]
    out: PathBuf,
    /// Largest disparity searched, pixels [default: 64; for --ods, the disparity of the
    /// metadata's minimum encodable depth]
    #[arg(long)]
    max_disparity: Option<u32>,
    /// Rows wrap around horizontally (always on for --ods)
    #[arg(long)]
    wrap: bool,
    /// Plugin parameters, key=value (repeatable)
    #[arg(long = "param")]
    params: Vec<String>,
    /// Seconds an external plugin may run before it is killed
    #[arg(long, default_value_t = 600.0)]
    timeout: f64,
}

fn read_image(path: &Path) -> Result<RgbImage> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    Ok(if ext == "exr" {
        read_exr_rgb(path)?
    } else {
        read_ldr_as_linear(path)?
    })
}

fn rows(img: &RgbImage, from: u32, count: u32) -> RgbImage {
    let w = img.width as usize;
    RgbImage {
        width: img.width,
        height: count,
        pixels: img.pixels[from as usize * w..(from + count) as usize * w].to_vec(),
    }
}

pub fn run(a: StereoArgs) -> Result<()> {
    let run_dir = a.out.join("plugin-run");
    let plugin = crate::plugins::stereo(&a.plugin, &run_dir, crate::plugins::timeout(a.timeout)?)?;
    let params = Params::parse(plugin.info(), &a.params).map_err(anyhow::Error::msg)?;
    let (pair, panorama) = match (&a.left, &a.right, &a.ods) {
        (Some(l), Some(r), None) => {
            let (left, right) = (read_image(l)?, read_image(r)?);
            if (left.width, left.height) != (right.width, right.height) {
                bail!(
                    "--left {} is {}x{} but --right {} is {}x{}: a rectified pair has one size",
                    l.display(),
                    left.width,
                    left.height,
                    r.display(),
                    right.width,
                    right.height
                );
            }
            let max = a.max_disparity.unwrap_or(64);
            (
                StereoPair {
                    left,
                    right,
                    min_disparity: 0,
                    max_disparity: max,
                    wrap: a.wrap,
                },
                None,
            )
        }
        (None, None, Some(p)) => {
            let img = read_image(p)?;
            if img.height != img.width || img.width % 2 != 0 {
                bail!(
                    "--ods {}: expected an over-under panorama of W x W with W even (two W x W/2 eyes), found {}x{}",
                    p.display(),
                    img.width,
                    img.height
                );
            }
            let meta_path = a
                .metadata
                .clone()
                .unwrap_or_else(|| p.with_file_name("rig.json"));
            let rig = RigMetadata::read(&meta_path)
                .context("reading the panorama's metadata (set it with --metadata)")?;
            let pano = Panorama::new(
                PanoramaKind::Ods,
                img.width,
                rig.ipd(),
                rig.distortion_delta(),
                rig.coverage(),
            )
            .map_err(anyhow::Error::msg)?;
            let h = img.width / 2;
            let max = a.max_disparity.unwrap_or_else(|| {
                (pano
                    .disparity(std::f64::consts::FRAC_PI_2, rig.minimum_encodable_depth())
                    .ceil() as u32
                    + 2)
                .max(4)
            });
            let pair = StereoPair {
                left: rows(&img, 0, h),
                right: rows(&img, h, h),
                min_disparity: 0,
                max_disparity: max,
                wrap: true,
            };
            (pair, Some((pano, rig)))
        }
        _ => bail!("give either --left and --right, or --ods"),
    };
    if pair.max_disparity >= pair.left.width {
        bail!(
            "--max-disparity {}{}: expected less than the image width {}",
            pair.max_disparity,
            if a.max_disparity.is_none() {
                " (the default; set it with --max-disparity)"
            } else {
                ""
            },
            pair.left.width
        );
    }
    let start = std::time::Instant::now();
    let mut map: DisparityMap = plugin
        .match_pair(&pair, &params)
        .map_err(|e| anyhow::anyhow!("plugin {}: {e}", plugin.info().name))?;
    let secs = start.elapsed().as_secs_f64();
    if (map.width, map.height) != (pair.left.width, pair.left.height)
        || map.disparity.len() != (map.width * map.height) as usize
    {
        bail!(
            "plugin {} returned a {}x{} map for a {}x{} pair",
            plugin.info().name,
            map.width,
            map.height,
            pair.left.width,
            pair.left.height
        );
    }
    // Finite values are disparities in the searched range (with a pixel of slack for
    // subpixel refinement); +inf and NaN mark no match.
    let (lo, hi) = (
        pair.min_disparity as f32 - 1.0,
        pair.max_disparity as f32 + 1.0,
    );
    if let Some((k, d)) = map
        .disparity
        .iter()
        .enumerate()
        .find(|(_, d)| (d.is_finite() && !(lo..=hi).contains(*d)) || **d == f32::NEG_INFINITY)
    {
        bail!(
            "plugin {} returned a disparity of {d} at pixel ({}, {}); expected {} to {} pixels (give or take one), or +inf or NaN where there is no match{}",
            plugin.info().name,
            k % map.width as usize,
            k / map.width as usize,
            pair.min_disparity,
            pair.max_disparity,
            plugin.files_note(&run_dir)
        );
    }
    // NaN is written as +inf, the Middlebury mark of no match that the outputs promise.
    for d in &mut map.disparity {
        if d.is_nan() {
            *d = f32::INFINITY;
        }
    }
    let out = &a.out;
    // The outputs are put in place together once all are written (io::OutputSet).
    let outputs = rigtrace_renderer::io::OutputSet::begin(out);
    disparity::write_pfm(&out.join("disparity.pfm"), &map)?;
    disparity::write_exr_map(&out.join("disparity.exr"), &map)?;
    disparity::write_color_png(
        &out.join("disparity.png"),
        &map,
        pair.min_disparity as f32,
        pair.max_disparity as f32,
    )?;
    let valid = map.disparity.iter().filter(|d| d.is_finite()).count();
    if panorama.is_none() {
        // Depth of an earlier --ods run would pass for this pair's.
        for name in ["depth.exr", "depth.png"] {
            outputs.remove_at_commit(&out.join(name));
        }
    }
    if let Some((pano, rig)) = panorama {
        // Depth of the left eye from the inverse of spec 4.3: +inf (spec 5: infinitely far)
        // for a disparity of at most 0 where there is stereo (a matcher's subpixel estimate
        // may fall just below 0), NaN where there is no estimate (no match, or a row with
        // k = 0, where every depth has disparity 0).
        let w = map.width as usize;
        let depth_m: Vec<f32> = map
            .disparity
            .iter()
            .enumerate()
            .map(|(k, &d)| {
                let (_, phi) = pano.angles(0.0, (k / w) as f64 + 0.5);
                match disparity::ods_depth(&pano, phi, d as f64) {
                    Some(t) => t as f32,
                    None if d <= 0.0 && pano.k(phi) > 0.0 => f32::INFINITY,
                    None => f32::NAN,
                }
            })
            .collect();
        rigtrace_renderer::io::write_exr(
            &out.join("depth.exr"),
            map.width,
            map.height,
            vec![rigtrace_renderer::io::ExrChannel::f32("depth", &depth_m)],
        )?;
        depth::write_png16(
            &out.join("depth.png"),
            map.width,
            map.height,
            &depth_m,
            rig.minimum_encodable_depth(),
        )?;
    }
    outputs.commit()?;
    eprintln!(
        "{}: {}x{} pair, disparities {}..{}, {:.1} % valid, in {:.2} s; wrote {}",
        plugin.info().name,
        map.width,
        map.height,
        pair.min_disparity,
        pair.max_disparity,
        100.0 * valid as f64 / map.disparity.len() as f64,
        secs,
        out.display()
    );
    Ok(())
}
