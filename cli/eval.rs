//! `rigtrace eval`: scores a stitch (or any panorama in the layout of `rigtrace ods`) against
//! the truth render, or a disparity map against a ground-truth disparity, and writes
//! `metrics.json`, error heatmaps and a self-contained `report.html`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use rigtrace_renderer::{
    depth, disparity,
    io::{
        ExrChannels, OutputSet, RgbImage, read_exr_channel, read_exr_channels, read_ldr_as_linear,
        write_json, write_png_srgb,
    },
    metadata::RigMetadata,
    metrics::{
        BAD_THRESHOLDS, ErrorStats, Plane, error_stats, masked_mean, psnr, ssim_map, ws_psnr,
    },
    panorama::{Panorama, PanoramaKind},
};
use serde_json::{Value, json};

#[derive(Args)]
pub struct EvalArgs {
    /// A `rigtrace ods` truth directory (or, with --truth-disparity, not needed)
    #[arg(long, required_unless_present = "truth_disparity")]
    truth: Option<PathBuf>,
    /// The result: a directory with the same file names as the truth (`rigtrace stitch`
    /// output), or with --truth-disparity a disparity map (PFM or EXR) or a `rigtrace stereo`
    /// output directory
    #[arg(long)]
    result: PathBuf,
    /// Ground-truth disparity (PFM or EXR) of an ordinary stereo pair
    #[arg(long, conflicts_with = "truth")]
    truth_disparity: Option<PathBuf>,
    /// Output directory
    #[arg(long)]
    out: PathBuf,
    /// Frame to compare
    #[arg(long, default_value_t = 0)]
    frame: u32,
}

fn read_disparity(path: &Path) -> Result<(u32, u32, Vec<f64>)> {
    let path = if path.is_dir() {
        path.join("disparity.pfm")
    } else {
        path.to_path_buf()
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext == "exr" {
        let (w, h, v) = read_exr_channel(&path, "disparity")?;
        Ok((w, h, v.into_iter().map(f64::from).collect()))
    } else {
        let m = disparity::read_pfm(&path)?;
        Ok((
            m.width,
            m.height,
            m.disparity.into_iter().map(f64::from).collect(),
        ))
    }
}

fn stats_json(s: &Option<ErrorStats>) -> Value {
    match s {
        None => Value::Null,
        // No valid pixel: the errors are null, not zero.
        Some(s) => json!({
            "pixels": s.pixels, "density": s.density,
            "mae": s.errors.map(|e| e.mae), "rmse": s.errors.map(|e| e.rmse),
            "abs_rel": s.errors.map(|e| e.abs_rel),
            "bad": BAD_THRESHOLDS.iter().enumerate().map(|(k, t)| (format!("{t}"), json!(s.errors.map(|e| e.bad[k])))).collect::<serde_json::Map<_, _>>(),
        }),
    }
}

/// An image this run wrote (staged, not yet in place), inline for the report.
fn png_data_uri(path: &Path) -> Result<String> {
    let bytes = std::fs::read(rigtrace_renderer::io::OutputSet::readable(path))
        .with_context(|| format!("reading {}", path.display()))?;
    Ok(format!("data:image/png;base64,{}", base64(&bytes)))
}

fn base64(bytes: &[u8]) -> String {
    const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len() * 4 / 3 + 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            s.push(if k <= c.len() {
                A[(n >> (18 - 6 * k) & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    s
}

/// A heatmap PNG of per-pixel errors: black 0, through red, to white at `hi`; NaN blue.
fn write_heatmap(path: &Path, w: u32, h: u32, err: &[f64], hi: f64) -> Result<()> {
    let px: Vec<[f32; 3]> = err
        .iter()
        .map(|&e| {
            if e.is_nan() {
                return [0.0, 0.0, 0.2];
            }
            let t = (e / hi).clamp(0.0, 1.0) as f32;
            [
                (2.0 * t).min(1.0),
                (2.0 * t - 1.0).max(0.0),
                (2.0 * t - 1.0).max(0.0) * 0.8,
            ]
        })
        .collect();
    Ok(write_png_srgb(path, w, h, &px)?)
}

/// An SVG line plot: x values, series of (label, colour, y values).
fn svg_plot(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    x: &[f64],
    series: &[(&str, &str, Vec<f64>)],
    log_x: bool,
) -> String {
    let (w, h, m) = (560.0, 300.0, 48.0);
    let fx = |v: f64| if log_x { v.max(1e-3).ln() } else { v };
    let (x0, x1) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(fx(v)), b.max(fx(v)))
        });
    // The scale follows the first (measured) series; reference curves are clipped to it.
    let finite_max = |ys: &[f64]| {
        ys.iter()
            .filter(|v| v.is_finite())
            .fold(0.0f64, |a, &b| a.max(b))
    };
    let first = series.first().map_or(0.0, |s| finite_max(&s.2));
    let ymax = if first > 0.0 {
        first
    } else {
        series.iter().map(|s| finite_max(&s.2)).fold(0.0, f64::max)
    }
    .max(1e-9)
        * 1.1;
    let px = |v: f64| m + (fx(v) - x0) / (x1 - x0).max(1e-12) * (w - 2.0 * m);
    let py = |v: f64| h - m - v.min(ymax) / ymax * (h - 2.0 * m);
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' style='background:#fff;border:1px solid #ccc'>"
    );
    let _ = write!(
        s,
        "<text x='{}' y='18' font-size='14' text-anchor='middle'>{title}</text>",
        w / 2.0
    );
    let _ = write!(
        s,
        "<line x1='{m}' y1='{}' x2='{}' y2='{}' stroke='#000'/><line x1='{m}' y1='{m}' x2='{m}' y2='{}' stroke='#000'/>",
        h - m,
        w - m,
        h - m,
        h - m
    );
    let _ = write!(
        s,
        "<text x='{}' y='{}' font-size='12' text-anchor='middle'>{xlabel}</text>",
        w / 2.0,
        h - 10.0
    );
    let _ = write!(
        s,
        "<text x='14' y='{}' font-size='12' transform='rotate(-90 14 {})' text-anchor='middle'>{ylabel}</text>",
        h / 2.0,
        h / 2.0
    );
    let _ = write!(
        s,
        "<text x='{}' y='{}' font-size='10' text-anchor='end'>{ymax:.3}</text>",
        m - 4.0,
        m + 4.0
    );
    for (k, (label, colour, ys)) in series.iter().enumerate() {
        let pts: Vec<String> = x
            .iter()
            .zip(ys)
            .filter(|(_, y)| y.is_finite())
            .map(|(&xv, &yv)| format!("{:.1},{:.1}", px(xv), py(yv)))
            .collect();
        let _ = write!(
            s,
            "<polyline fill='none' stroke='{colour}' stroke-width='2' points='{}'/>",
            pts.join(" ")
        );
        let _ = write!(
            s,
            "<text x='{}' y='{}' font-size='11' fill='{colour}'>{label}</text>",
            w - m - 150.0,
            m + 14.0 * (k as f64 + 1.0)
        );
    }
    for &xv in x.iter().step_by((x.len() / 6).max(1)) {
        let _ = write!(
            s,
            "<text x='{:.1}' y='{}' font-size='10' text-anchor='middle'>{}</text>",
            px(xv),
            h - m + 14.0,
            if xv >= 10.0 {
                format!("{xv:.0}")
            } else {
                format!("{xv:.2}")
            }
        );
    }
    s.push_str("</svg>");
    s
}

fn table(rows: &[(String, Vec<String>)], header: &[&str]) -> String {
    let mut s = String::from("<table><tr>");
    for hd in header {
        let _ = write!(s, "<th>{hd}</th>");
    }
    s.push_str("</tr>");
    for (name, cells) in rows {
        let _ = write!(s, "<tr><td>{name}</td>");
        for c in cells {
            let _ = write!(s, "<td>{c}</td>");
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>");
    s
}

/// A result's depth channel (read from `path`) as metres, with the values that are no depth
/// (zero or negative: the protocol's depth is a positive distance along each ray, +inf where
/// unknown) turned into NaN, so that they count as invalid pixels as NaN does, with a warning
/// that says how many there were. Scored as they are, a stitcher's sign error would read as
/// a large but plausible error.
fn positive_depth(path: &Path, depth: Vec<f32>) -> Vec<f64> {
    let bad = depth.iter().filter(|&&d| d <= 0.0).count();
    if bad > 0 {
        eprintln!(
            "warning: {}: {bad} pixels of the result's depth are zero or negative (expected metres > 0, or +inf where unknown); they count as invalid, as NaN does",
            path.display()
        );
    }
    depth
        .into_iter()
        .map(|d| if d <= 0.0 { f64::NAN } else { f64::from(d) })
        .collect()
}

fn fmt_db(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_infinite() => "inf".into(),
        Some(x) => format!("{x:.2}"),
        None => "-".into(),
    }
}

fn stats_cells(s: &Option<ErrorStats>) -> Vec<String> {
    match s {
        None => vec!["-".into(); 8],
        Some(s) => {
            let mut v = vec![
                format!("{}", s.pixels),
                format!("{:.1} %", 100.0 * s.density),
            ];
            match s.errors {
                Some(e) => {
                    v.extend([e.mae, e.rmse, e.abs_rel].map(|x| format!("{x:.4}")));
                    v.extend(e.bad[1..].iter().map(|b| format!("{:.1} %", 100.0 * b)));
                }
                // MAE, RMSE, AbsRel and the shares of the headers.
                None => v.extend(std::iter::repeat_n(
                    "-".to_owned(),
                    3 + BAD_THRESHOLDS.len() - 1,
                )),
            }
            v
        }
    }
}

/// Takes the samples of channel `name` out of `channels` (read from the EXR at `path`),
/// leaving its name; if it has none, an error names the file, the channel and the channels
/// the file has.
fn take_channel(path: &Path, channels: &mut ExrChannels, name: &str) -> Result<Vec<f32>> {
    let names: Vec<&str> = channels.iter().map(|c| c.0.as_str()).collect();
    rigtrace_renderer::io::check_exr_channels(path, &names, &[name])?;
    let i = channels.iter().position(|c| c.0 == name).expect("checked");
    Ok(std::mem::take(&mut channels[i].1))
}

/// Pixels from three channels of equal length.
fn rgb_of(r: Vec<f32>, g: Vec<f32>, b: Vec<f32>) -> Vec<[f32; 3]> {
    r.iter()
        .zip(&g)
        .zip(&b)
        .map(|((&r, &g), &b)| [r, g, b])
        .collect()
}

pub fn run(a: EvalArgs) -> Result<()> {
    // The outputs are put in place together once all are written (io::OutputSet).
    let outputs = OutputSet::begin(&a.out);
    match &a.truth_disparity {
        Some(td) => run_pair(td, &a.result, &a.out, &outputs)?,
        None => run_panorama(&a, &outputs)?,
    }
    outputs.commit()?;
    Ok(())
}

/// Scores a panorama result directory against a `rigtrace ods` truth.
/// `outputs` gets the removal of the heatmaps this run does not write (an earlier run's into
/// the same directory).
fn run_panorama(a: &EvalArgs, outputs: &OutputSet) -> Result<()> {
    let truth = a
        .truth
        .as_ref()
        .expect("clap requires --truth without --truth-disparity");
    let f = a.frame;
    let rig = RigMetadata::read(&truth.join("rig.json"))?;
    let exr = truth.join(format!("{f:06}.exr"));
    // The truth's EXR, decoded once.
    let (w, h, mut truth_channels) = read_exr_channels(&exr)?;
    let mut ch = |name: &str| take_channel(&exr, &mut truth_channels, name);
    let truth_rgb = rgb_of(ch("R")?, ch("G")?, ch("B")?);
    let mut ch64 =
        |name: &str| -> Result<Vec<f64>> { Ok(ch(name)?.into_iter().map(f64::from).collect()) };
    let (truth_depth, truth_disp) = (ch64("depth")?, ch64("disparity")?);
    drop(truth_channels);
    let kind = if h == w {
        PanoramaKind::Ods
    } else if h * 2 == w {
        PanoramaKind::Mono
    } else {
        bail!(
            "{}: {w}x{h} is neither an over-under (W x W) nor a mono (W x W/2) panorama",
            exr.display()
        )
    };
    if w % 2 != 0 {
        bail!(
            "{}: a {w}x{h} panorama; expected an even width",
            exr.display()
        );
    }
    let pano =
        Panorama::new(kind, w, rig.ipd(), rig.distortion_delta(), rig.coverage()).map_err(|e| {
            anyhow::anyhow!(
                "{} with {}: {e}",
                exr.display(),
                truth.join("rig.json").display()
            )
        })?;
    // The result's colour: its EXR if it has one (read once, with its depth channel if it
    // has one), else its PNG.
    let rexr = a.result.join(format!("{f:06}.exr"));
    let mut result_exr_depth = None;
    let (result_rgb, result_rgb_path): (RgbImage, PathBuf) = if rexr.exists() {
        let (rw, rh, mut channels) = read_exr_channels(&rexr)?;
        let mut take = |name: &str| take_channel(&rexr, &mut channels, name);
        let pixels = rgb_of(take("R")?, take("G")?, take("B")?);
        result_exr_depth = take("depth").ok();
        let image = RgbImage {
            width: rw,
            height: rh,
            pixels,
        };
        (image, rexr.clone())
    } else {
        let png = a.result.join(format!("color_{f:06}.png"));
        (read_ldr_as_linear(&png)?, png)
    };
    if (result_rgb.width, result_rgb.height) != (w, h)
        || result_rgb.pixels.len() != (w * h) as usize
    {
        bail!(
            "{}: the result is {}x{}, expected the truth's {w}x{h}",
            result_rgb_path.display(),
            result_rgb.width,
            result_rgb.height
        );
    }
    let not_finite = result_rgb
        .pixels
        .iter()
        .filter(|c| !c.iter().all(|v| v.is_finite()))
        .count();
    if not_finite > 0 {
        eprintln!(
            "warning: {}: {not_finite} pixels of the result's colour are NaN or infinite; the PSNR and SSIM of any region holding one are null",
            result_rgb_path.display()
        );
    }
    let (wu, hu) = (w as usize, h as usize);
    let eye_rows = pano.eye_height() as usize;
    let phi_of_row = |j: usize| pano.angles(0.0, (j % eye_rows) as f64 + 0.5).1;
    let coverage: Vec<bool> = (0..wu * hu)
        .map(|k| pano.bands().covered(phi_of_row(k / wu)))
        .collect();
    let truth_planes = Plane::srgb_channels(wu, hu, &truth_rgb);
    let result_planes = Plane::srgb_channels(wu, hu, &result_rgb.pixels);
    // Result depth: its EXR's depth channel, else its Jump depth PNG, of the truth's size.
    let result_depth: Option<Vec<f64>> = match result_exr_depth {
        Some(d) => Some(positive_depth(&rexr, d)),
        None => {
            let p = a.result.join(format!("depth_{f:06}.png"));
            if p.exists() {
                let map = depth::read_png(&p, rig.minimum_encodable_depth())?;
                if (map.width, map.height) != (w, h) {
                    bail!(
                        "{}: the result's depth is {}x{}, expected the truth's {w}x{h}",
                        p.display(),
                        map.width,
                        map.height
                    );
                }
                Some(map.depth)
            } else {
                None
            }
        }
    };
    let eyes: Vec<(&str, usize)> = match kind {
        PanoramaKind::Ods => vec![("left", 0), ("right", eye_rows)],
        PanoramaKind::Mono => vec![("mono", 0)],
    };
    // Elevation bands (degrees from the bottom).
    let b = *pano.bands();
    let bands: Vec<(&str, f64, f64)> = vec![
        ("bottom pole (k = 0)", 0.0, b.a),
        ("bottom ramp", b.a, b.b),
        ("full stereo", b.b, b.c),
        ("top ramp", b.c, b.d),
        ("top pole (k = 0)", b.d, 180.0 + 1e-9),
    ];
    let depth_bins = [
        (0.0, 1.0),
        (1.0, 2.0),
        (2.0, 4.0),
        (4.0, 8.0),
        (8.0, f64::INFINITY),
    ];
    // SSIM per pixel, once, its windows within the runs of rows of one eye that are all
    // covered or all in a missing band (where a stitch is black by design and the truth is
    // rendered anyway), wrapping around the seam; every mask below averages it over its
    // pixels.
    let covered_row = |j: usize| coverage[j * wu];
    let mut ssim_bands = Vec::new();
    let mut start = 0;
    for j in 1..=hu {
        if j == hu || j % eye_rows == 0 || covered_row(j) != covered_row(j - 1) {
            ssim_bands.push(start..j);
            start = j;
        }
    }
    let ssim = ssim_map(&truth_planes, &result_planes, &ssim_bands, true);
    let mut eye_json = serde_json::Map::new();
    let mut color_rows = Vec::new();
    let mut depth_rows = Vec::new();
    for &(name, row0) in &eyes {
        let in_eye = |k: usize| (row0..row0 + eye_rows).contains(&(k / wu));
        let mask: Vec<bool> = (0..wu * hu).map(|k| in_eye(k) && coverage[k]).collect();
        let (p, s, wp) = (
            psnr(&truth_planes, &result_planes, &mask),
            masked_mean(&ssim, &mask),
            ws_psnr(&truth_planes, &result_planes, &mask, eye_rows),
        );
        color_rows.push((
            format!("{name}, covered"),
            vec![
                fmt_db(p),
                s.map_or("-".into(), |v| format!("{v:.4}")),
                fmt_db(wp),
            ],
        ));
        let mut band_json = serde_json::Map::new();
        for &(bn, lo, hi) in &bands {
            let m: Vec<bool> = (0..wu * hu)
                .map(|k| {
                    mask[k] && {
                        let d = phi_of_row(k / wu).to_degrees();
                        d >= lo && d < hi
                    }
                })
                .collect();
            let (bp, bs, bw) = (
                psnr(&truth_planes, &result_planes, &m),
                masked_mean(&ssim, &m),
                ws_psnr(&truth_planes, &result_planes, &m, eye_rows),
            );
            color_rows.push((
                format!("{name}, {bn}"),
                vec![
                    fmt_db(bp),
                    bs.map_or("-".into(), |v| format!("{v:.4}")),
                    fmt_db(bw),
                ],
            ));
            let mut bj = json!({"psnr_db": bp, "ssim": bs, "ws_psnr_db": bw});
            if let Some(rd) = &result_depth {
                let dm: Vec<bool> = (0..wu * hu)
                    .map(|k| m[k] && pano.bands().depth_covered(phi_of_row(k / wu)))
                    .collect();
                bj["depth_m"] = stats_json(&error_stats(&truth_depth, rd, &dm));
            }
            band_json.insert(bn.into(), bj);
        }
        // Colour by the truth's depth range.
        let mut color_by_depth = serde_json::Map::new();
        for (lo, hi) in depth_bins {
            let m: Vec<bool> = (0..wu * hu)
                .map(|k| mask[k] && truth_depth[k] >= lo && truth_depth[k] < hi)
                .collect();
            let (bp, bs) = (
                psnr(&truth_planes, &result_planes, &m),
                masked_mean(&ssim, &m),
            );
            color_rows.push((
                format!("{name}, depth {lo}-{hi} m"),
                vec![
                    fmt_db(bp),
                    bs.map_or("-".into(), |v| format!("{v:.4}")),
                    "-".into(),
                ],
            ));
            color_by_depth.insert(format!("{lo}-{hi}"), json!({"psnr_db": bp, "ssim": bs}));
        }
        let mut ej = json!({"psnr_db": p, "ssim": s, "ws_psnr_db": wp, "bands": band_json, "color_by_depth_range": color_by_depth});
        if let Some(rd) = &result_depth {
            let dm: Vec<bool> = (0..wu * hu)
                .map(|k| mask[k] && pano.bands().depth_covered(phi_of_row(k / wu)))
                .collect();
            let ds = error_stats(&truth_depth, rd, &dm);
            let result_disp: Vec<f64> = rd
                .chunks(wu)
                .enumerate()
                .flat_map(|(y, row)| {
                    let disparity = pano.disparity_along(phi_of_row(y));
                    row.iter().map(move |&d| {
                        if d.is_finite() {
                            disparity(d)
                        } else {
                            f64::INFINITY
                        }
                    })
                })
                .collect();
            // Disparity is scored where the depth is, but for the truth's misses (its
            // disparity there is 0 only because nothing was hit) and the rows with k = 0
            // (every depth gives 0 there, so they would score as perfect whatever the result).
            let stereo_row: Vec<bool> = (0..hu).map(|j| pano.k(phi_of_row(j)) > 0.0).collect();
            let disp_mask: Vec<bool> = (0..wu * hu)
                .map(|k| dm[k] && truth_depth[k].is_finite() && stereo_row[k / wu])
                .collect();
            let ps = error_stats(&truth_disp, &result_disp, &disp_mask);
            depth_rows.push((format!("{name}: depth (m)"), stats_cells(&ds)));
            depth_rows.push((format!("{name}: disparity (px)"), stats_cells(&ps)));
            let mut by_depth = serde_json::Map::new();
            for (lo, hi) in depth_bins {
                let m: Vec<bool> = (0..wu * hu)
                    .map(|k| dm[k] && truth_depth[k] >= lo && truth_depth[k] < hi)
                    .collect();
                let s = error_stats(&truth_depth, rd, &m);
                depth_rows.push((format!("{name}: depth {lo}-{hi} m"), stats_cells(&s)));
                by_depth.insert(format!("{lo}-{hi}"), stats_json(&s));
            }
            ej["depth_m"] = stats_json(&ds);
            ej["disparity_px"] = stats_json(&ps);
            ej["depth_by_range"] = Value::Object(by_depth);
        }
        eye_json.insert(name.into(), ej);
    }
    // Heatmaps.
    let color_err: Vec<f64> = (0..wu * hu)
        .map(|k| {
            if coverage[k] {
                (0..3)
                    .map(|c| (truth_planes[c].values[k] - result_planes[c].values[k]).abs())
                    .sum::<f64>()
                    / 3.0
            } else {
                f64::NAN
            }
        })
        .collect();
    write_heatmap(&a.out.join("color_error.png"), w, h, &color_err, 0.25)?;
    let depth_err: Option<Vec<f64>> = result_depth.as_ref().map(|rd| {
        (0..wu * hu)
            .map(|k| {
                if truth_depth[k].is_finite() && rd[k].is_finite() {
                    (rd[k] - truth_depth[k]).abs() / truth_depth[k]
                } else {
                    f64::NAN
                }
            })
            .collect()
    });
    match &depth_err {
        Some(e) => write_heatmap(&a.out.join("depth_error.png"), w, h, e, 0.2)?,
        None => outputs.remove_at_commit(&a.out.join("depth_error.png")),
    }
    outputs.remove_at_commit(&a.out.join("disparity_error.png"));
    // Error against elevation (per row, both eyes together) and against depth.
    let mut elev = vec![(0.0, 0usize, 0.0, 0usize); eye_rows];
    for k in 0..wu * hu {
        let j = (k / wu) % eye_rows;
        if color_err[k].is_finite() {
            elev[j].0 += color_err[k];
            elev[j].1 += 1;
        }
        if let Some(e) = &depth_err {
            if e[k].is_finite() {
                elev[j].2 += e[k];
                elev[j].3 += 1;
            }
        }
    }
    let elev_x: Vec<f64> = (0..eye_rows).map(|j| phi_of_row(j).to_degrees()).collect();
    let elev_color: Vec<f64> = elev
        .iter()
        .map(|e| if e.1 > 0 { e.0 / e.1 as f64 } else { f64::NAN })
        .collect();
    let elev_depth: Vec<f64> = elev
        .iter()
        .map(|e| if e.3 > 0 { e.2 / e.3 as f64 } else { f64::NAN })
        .collect();
    let mut plots = svg_plot(
        "mean colour error against elevation",
        "elevation from the bottom (degrees)",
        "mean |error| (sRGB)",
        &elev_x,
        &[("colour", "#c03", elev_color)],
        false,
    );
    if let Some(rd) = &result_depth {
        plots.push_str(&svg_plot(
            "mean relative depth error against elevation",
            "elevation from the bottom (degrees)",
            "mean |error| / depth",
            &elev_x,
            &[("depth", "#06c", elev_depth)],
            false,
        ));
        // Against depth, in log-spaced bins, with the ODS error of one pixel of disparity:
        // dt = ((k delta + t)^2 + (k r)^2) pi / (W k r) at the equator (k = 1).
        let edges: Vec<f64> = (0..=24)
            .map(|i| 0.3 * (100.0f64 / 0.3).powf(i as f64 / 24.0))
            .collect();
        let mut sums = vec![(0.0, 0usize); 24];
        for k in 0..wu * hu {
            let t = truth_depth[k];
            if !(t.is_finite()
                && rd[k].is_finite()
                && coverage[k]
                && pano.k(phi_of_row(k / wu)) == 1.0)
            {
                continue;
            }
            if let Some(i) = edges.windows(2).position(|e| t >= e[0] && t < e[1]) {
                sums[i].0 += (rd[k] - t).abs();
                sums[i].1 += 1;
            }
        }
        let xs: Vec<f64> = edges.windows(2).map(|e| (e[0] * e[1]).sqrt()).collect();
        let measured: Vec<f64> = sums
            .iter()
            .map(|s| if s.1 > 0 { s.0 / s.1 as f64 } else { f64::NAN })
            .collect();
        let (r, dl) = (pano.r(), pano.delta());
        let theory: Vec<f64> = xs
            .iter()
            .map(|&t| ((dl + t).powi(2) + r * r) * std::f64::consts::PI / (w as f64 * r.max(1e-12)))
            .collect();
        plots.push_str(&svg_plot(
            "mean depth error against depth (full-stereo band)",
            "depth (m, log scale)",
            "mean |error| (m)",
            &xs,
            &[
                ("measured", "#06c", measured),
                ("ODS, 1 px disparity error", "#999", theory),
            ],
            true,
        ));
    }
    let metrics = json!({
        "format": "rigtrace eval metrics",
        "version": 1,
        "truth": truth.display().to_string(),
        "result": a.result.display().to_string(),
        "frame": f,
        "panorama": {"width": w, "kind": format!("{kind:?}"), "ipd_m": 2.0 * pano.r(), "delta_m": pano.delta()},
        "color_space": "sRGB-encoded values in [0, 1], peak 1; restricted to the coverage mask",
        "eyes": eye_json,
    });
    write_json(&a.out.join("metrics.json"), &metrics)?;
    // The report: one self-contained page.
    let mut html = String::from(
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>rigtrace eval</title><style>body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}td:first-child{text-align:left}img{max-width:32%;margin:0.3%;border:1px solid #ccc}</style></head><body>",
    );
    let _ = write!(
        html,
        "<h1>rigtrace eval</h1><p>truth <code>{}</code>, result <code>{}</code>, frame {f}; {w}x{h} {kind:?} panorama, IPD {:.4} m, delta {:.4} m.</p>",
        truth.display(),
        a.result.display(),
        2.0 * pano.r(),
        pano.delta()
    );
    html.push_str("<h2>Images</h2><div>");
    let truth_png = truth.join(format!("color_{f:06}.png"));
    let result_png = a.result.join(format!("color_{f:06}.png"));
    for (label, p) in [
        ("truth", &truth_png),
        ("result", &result_png),
        ("colour error", &a.out.join("color_error.png")),
    ] {
        // This run's heatmap is staged, not yet at its name.
        if rigtrace_renderer::io::OutputSet::readable(p).exists() {
            let _ = write!(
                html,
                "<img alt='{label}' title='{label}' src='{}'>",
                png_data_uri(p)?
            );
        }
    }
    if depth_err.is_some() {
        let _ = write!(
            html,
            "<img alt='depth error' title='relative depth error' src='{}'>",
            png_data_uri(&a.out.join("depth_error.png"))?
        );
    }
    html.push_str("</div><p>Heatmaps: black = no error, red to white = large (colour: 0.25, depth: 20 %); dark blue = not scored.</p>");
    html.push_str("<h2>Colour</h2>");
    html.push_str(&table(
        &color_rows,
        &["region", "PSNR (dB)", "SSIM", "WS-PSNR (dB)"],
    ));
    if !depth_rows.is_empty() {
        html.push_str("<h2>Depth and disparity</h2>");
        html.push_str(&table(
            &depth_rows,
            &[
                "region", "pixels", "density", "MAE", "RMSE", "AbsRel", "> 1", "> 2", "> 4",
            ],
        ));
    }
    html.push_str("<h2>Plots</h2>");
    html.push_str(&plots);
    html.push_str("</body></html>");
    rigtrace_renderer::io::write_atomic(&a.out.join("report.html"), html.as_bytes())?;
    eprintln!(
        "scored {} against {}: wrote {}",
        a.result.display(),
        truth.display(),
        a.out.join("report.html").display()
    );
    Ok(())
}

/// Scores a disparity map of an ordinary pair against a ground-truth disparity; `outputs`
/// as in [`run_panorama`].
fn run_pair(truth: &Path, result: &Path, out: &Path, outputs: &OutputSet) -> Result<()> {
    for name in ["color_error.png", "depth_error.png"] {
        outputs.remove_at_commit(&out.join(name));
    }
    let (tw, th, t) = read_disparity(truth)?;
    let (rw, rh, r) = read_disparity(result)?;
    if (tw, th) != (rw, rh) {
        bail!(
            "{}: {rw}x{rh}, but the truth {} is {tw}x{th}",
            result.display(),
            truth.display()
        );
    }
    let mask = vec![true; t.len()];
    let s = error_stats(&t, &r, &mask);
    let err: Vec<f64> = t
        .iter()
        .zip(&r)
        .map(|(a, b)| {
            if a.is_finite() && b.is_finite() {
                (a - b).abs()
            } else {
                f64::NAN
            }
        })
        .collect();
    write_heatmap(&out.join("disparity_error.png"), tw, th, &err, 4.0)?;
    write_json(
        &out.join("metrics.json"),
        &json!({"format": "rigtrace eval metrics", "version": 1, "truth": truth.display().to_string(), "result": result.display().to_string(), "disparity_px": stats_json(&s)}),
    )?;
    let mut html = String::from(
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>rigtrace eval</title><style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}</style></head><body><h1>rigtrace eval: disparity</h1>",
    );
    html.push_str(&table(
        &[("disparity (px)".into(), stats_cells(&s))],
        &[
            "", "pixels", "density", "MAE", "RMSE", "AbsRel", "> 1", "> 2", "> 4",
        ],
    ));
    let _ = write!(
        html,
        "<img src='{}'></body></html>",
        png_data_uri(&out.join("disparity_error.png"))?
    );
    rigtrace_renderer::io::write_atomic(&out.join("report.html"), html.as_bytes())?;
    eprintln!(
        "scored {} against {}: wrote {}",
        result.display(),
        truth.display(),
        out.join("report.html").display()
    );
    Ok(())
}
