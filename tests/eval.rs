//! `rigtrace eval` on inputs whose answer is known: a truth render against itself, and a
//! disparity map with a constant offset; and results it must reject.

use std::path::Path;
use std::process::Output;

use crate::common::{Exr, data, ods_small_rig, render_scene, rigtrace, rigtrace_ok, temp_dir};

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Renders the small ODS box room at `width` per eye into `out`.
fn render_box_room(out: &std::path::Path, width: u32) {
    let width = width.to_string();
    let extra = ["--width", &width, "--spp", "1", "--bounces", "0"];
    ods_small_rig(&data("box_room.toml"), out, &extra);
}

/// Writes an EXR of `size` with float `channels` (name, values).
fn write_exr(path: &Path, size: (usize, usize), channels: Vec<(&str, Vec<f32>)>) {
    use exr::prelude::*;
    let channels = AnyChannels::sort(
        channels
            .into_iter()
            .map(|(name, v)| AnyChannel::new(name, FlatSamples::F32(v)))
            .collect(),
    );
    Image::from_channels(size, channels)
        .write()
        .to_file(path)
        .unwrap();
}

/// [`eval`], which must succeed; its `metrics.json`.
fn eval_ok(truth: &Path, result: &Path, out: &Path) -> serde_json::Value {
    let run = eval(truth, result, out);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    json(&out.join("metrics.json"))
}

/// Runs `rigtrace eval --truth TRUTH --result RESULT --out OUT`.
fn eval(truth: &Path, result: &Path, out: &Path) -> Output {
    rigtrace(&[
        "eval",
        "--truth",
        truth.to_str().unwrap(),
        "--result",
        result.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn a_truth_render_scored_against_itself_is_perfect() {
    let dir = temp_dir("eval-self");
    let truth = dir.join("truth");
    render_box_room(&truth, 128);
    let out = dir.join("eval");
    let m = eval_ok(&truth, &truth, &out);
    for eye in ["left", "right"] {
        let e = &m["eyes"][eye];
        // serde_json writes +inf as null: PSNR of identical images.
        assert!(e["psnr_db"].is_null(), "{eye}: {}", e["psnr_db"]);
        assert!((e["ssim"].as_f64().unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(e["depth_m"]["mae"].as_f64().unwrap(), 0.0);
        assert_eq!(e["disparity_px"]["bad"]["0.5"].as_f64().unwrap(), 0.0);
        assert_eq!(e["depth_m"]["density"].as_f64().unwrap(), 1.0);
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    // Self-contained: plots inline, images as data URIs, nothing fetched.
    assert!(html.contains("<svg") && html.contains("data:image/png;base64,"));
    // Every image of a fresh --out, the heatmaps this run wrote included.
    for label in ["truth", "result", "colour error", "depth error"] {
        assert!(
            html.contains(&format!("<img alt='{label}'")),
            "the report lacks the {label} image"
        );
    }
    assert!(!html.contains("src='http") && !html.contains("href=") && !html.contains("<script"));
    assert!(out.join("color_error.png").exists() && out.join("depth_error.png").exists());
    // A result without depth into the same directory: its depth heatmap goes.
    let no_depth = dir.join("no-depth");
    std::fs::create_dir_all(&no_depth).unwrap();
    std::fs::copy(
        truth.join("color_000000.png"),
        no_depth.join("color_000000.png"),
    )
    .unwrap();
    assert!(eval(&truth, &no_depth, &out).status.success());
    assert!(out.join("color_error.png").exists() && !out.join("depth_error.png").exists());
    assert!(json(&out.join("metrics.json"))["eyes"]["left"]["depth_m"].is_null());
}

/// Disparity is scored over the pixels whose depth is scored, less the truth's misses and the
/// rows where k = 0: a truth scored against itself has every such pixel valid, and exactly
/// those pixels (counted here from the truth's own `depth`, `k` and `depthCoverage`).
#[test]
fn disparity_is_scored_where_the_truth_hits_something_in_stereo() {
    let dir = temp_dir("eval-open");
    // A box in front of the rig and a floor below it, nothing else: most rays miss.
    let scene = dir.join("open.toml");
    std::fs::write(
        &scene,
        r#"
[environment]
type = "constant"
color = [0.2, 0.2, 0.2]

[[material]]
name = "grey"
type = "diffuse"
color = [0.5, 0.5, 0.5]

[[object]]
name = "box"
shape = "box"
size = [3.0, 3.0, 1.0]
position = [0.0, 0.0, 2.0]
material = "grey"

[[object]]
name = "floor"
shape = "plane"
size = [4.0, 4.0]
position = [0.0, 1.0, 0.0]
material = "grey"
"#,
    )
    .unwrap();
    // The small rig with depth covered down to its coverage's edge, so that its mono rows
    // (k = 0) are depth-covered.
    let mut rig = json(Path::new(&data("small_rig.json")));
    rig["missing_bottom_depth_coverage_in_degrees"] = 20.0.into();
    rig["missing_top_depth_coverage_in_degrees"] = 20.0.into();
    let rig_path = dir.join("rig.json");
    std::fs::write(&rig_path, serde_json::to_string(&rig).unwrap()).unwrap();
    let truth = dir.join("truth");
    let extra = ["--width", "64", "--spp", "1", "--bounces", "0"];
    render_scene(
        "ods",
        scene.to_str().unwrap(),
        rig_path.to_str().unwrap(),
        &truth,
        &extra,
    );
    let out = dir.join("eval");
    let m = eval_ok(&truth, &truth, &out);
    let exr = Exr::read(&truth.join("000000.exr"));
    for (eye, rows) in [("left", 0..32), ("right", 32..64)] {
        let (mut depth_pixels, mut disparity_pixels, mut mono_hits) = (0, 0, 0);
        for j in rows {
            for i in 0..64 {
                let hit = exr.at("depth", i, j).is_finite();
                if exr.at("depthCoverage", i, j) > 0.0 && hit {
                    depth_pixels += 1;
                    if exr.at("k", i, j) > 0.0 {
                        disparity_pixels += 1;
                    } else {
                        mono_hits += 1;
                    }
                }
            }
        }
        assert!(mono_hits > 0 && disparity_pixels > 0, "{eye}: a weak test");
        let (depth, disparity) = (&m["eyes"][eye]["depth_m"], &m["eyes"][eye]["disparity_px"]);
        assert_eq!(depth["pixels"].as_u64().unwrap(), depth_pixels, "{eye}");
        assert_eq!(
            disparity["pixels"].as_u64().unwrap(),
            disparity_pixels,
            "{eye}: {disparity}"
        );
        assert_eq!(disparity["density"].as_f64().unwrap(), 1.0, "{eye}");
        // The truth's disparity against the one made from its f32 depth.
        assert!(
            disparity["mae"].as_f64().unwrap() < 1e-6,
            "{eye}: {disparity}"
        );
    }
}

/// A stitch that is the truth in the covered rows and black in the missing bands (as a stitch
/// is, where no camera sees) scores a covered SSIM of exactly 1: no window of a covered pixel
/// reaches into a missing band.
#[test]
fn missing_bands_do_not_reach_into_the_covered_ssim() {
    let dir = temp_dir("eval-bands");
    let truth = dir.join("truth");
    render_box_room(&truth, 64);
    let t = Exr::read(&truth.join("000000.exr"));
    let (w, h) = (t.width, t.height);
    let blacked = |name: &str| -> Vec<f32> {
        (0..w * h)
            .map(|k| {
                let covered = t.at("coverage", k % w, k / w) > 0.0;
                if covered {
                    t.channel(name)[k] as f32
                } else {
                    0.0
                }
            })
            .collect()
    };
    assert!((0..h).any(|j| t.at("coverage", 0, j) == 0.0), "a weak test");
    let result = dir.join("result");
    std::fs::create_dir_all(&result).unwrap();
    write_exr(
        &result.join("000000.exr"),
        (w, h),
        vec![
            ("R", blacked("R")),
            ("G", blacked("G")),
            ("B", blacked("B")),
        ],
    );
    let out = dir.join("eval");
    let m = eval_ok(&truth, &result, &out);
    for eye in ["left", "right"] {
        let e = &m["eyes"][eye];
        assert!(e["psnr_db"].is_null(), "{eye}: {}", e["psnr_db"]);
        let ssim = e["ssim"].as_f64().unwrap();
        assert!((ssim - 1.0).abs() < 1e-12, "{eye}: covered SSIM {ssim}");
    }
}

/// A result whose depth is negative in some pixels (a stitcher's sign error): those pixels are
/// invalid, with a warning naming the file and their count, and the rest score as they are.
#[test]
fn negative_depth_counts_as_invalid_with_a_warning() {
    let dir = temp_dir("eval-negative");
    let truth = dir.join("truth");
    render_box_room(&truth, 64);
    let t = Exr::read(&truth.join("000000.exr"));
    // The truth's own colour and depth, the depth negated in every 7th pixel.
    let f32s = |name: &str| -> Vec<f32> { t.channel(name).iter().map(|&v| v as f32).collect() };
    let mut depth = f32s("depth");
    let mut negated = 0;
    for d in depth.iter_mut().step_by(7) {
        if d.is_finite() {
            *d = -*d;
            negated += 1;
        }
    }
    let result = dir.join("result");
    std::fs::create_dir_all(&result).unwrap();
    write_exr(
        &result.join("000000.exr"),
        (t.width, t.height),
        vec![
            ("R", f32s("R")),
            ("G", f32s("G")),
            ("B", f32s("B")),
            ("depth", depth),
        ],
    );
    let out = dir.join("eval");
    let run = eval(&truth, &result, &out);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    let file = result.join("000000.exr").display().to_string();
    assert!(
        err.contains(&format!(
            "{file}: {negated} pixels of the result's depth are zero or negative"
        )),
        "{err}"
    );
    let m = json(&out.join("metrics.json"));
    for eye in ["left", "right"] {
        let d = &m["eyes"][eye]["depth_m"];
        // The other pixels are the truth's: no error, but not every pixel is valid.
        assert_eq!(d["mae"].as_f64().unwrap(), 0.0, "{eye}: {d}");
        let density = d["density"].as_f64().unwrap();
        assert!(density > 0.8 && density < 0.9, "{eye}: {d}");
    }
}

#[test]
fn a_constant_disparity_offset_is_measured_exactly() {
    let dir = temp_dir("eval-pair");
    let (w, h) = (40u32, 20u32);
    let write = |name: &str, f: &dyn Fn(u32, u32) -> f32| {
        let mut bytes = format!("Pf\n{w} {h}\n-1.0\n").into_bytes();
        for j in (0..h).rev() {
            for i in 0..w {
                bytes.extend_from_slice(&f(i, j).to_le_bytes());
            }
        }
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let truth = write("truth.pfm", &|i, j| 5.0 + 0.1 * i as f32 + 0.05 * j as f32);
    // 1.5 px too far everywhere, and invalid in the first column.
    let result = write("result.pfm", &|i, j| {
        if i == 0 {
            f32::INFINITY
        } else {
            6.5 + 0.1 * i as f32 + 0.05 * j as f32
        }
    });
    let out = dir.join("eval");
    rigtrace_ok(&[
        "eval",
        "--truth-disparity",
        truth.to_str().unwrap(),
        "--result",
        result.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let d = &json(&out.join("metrics.json"))["disparity_px"];
    assert!(
        (d["mae"].as_f64().unwrap() - 1.5).abs() < 1e-5
            && (d["rmse"].as_f64().unwrap() - 1.5).abs() < 1e-5
    );
    assert!((d["density"].as_f64().unwrap() - 39.0 / 40.0).abs() < 1e-12);
    assert_eq!(d["bad"]["1"].as_f64().unwrap(), 1.0);
    assert_eq!(d["bad"]["2"].as_f64().unwrap(), 0.0);
}

/// A result whose colour (EXR, or PNG) or depth PNG is not the truth's size is an error that
/// names the file, both sizes, and writes nothing.
#[test]
fn results_of_another_size_are_rejected_naming_the_file() {
    let dir = temp_dir("eval-size");
    let (truth, small) = (dir.join("truth"), dir.join("small"));
    render_box_room(&truth, 64);
    render_box_room(&small, 32);
    // Result directories made of copied files: (directory, file) pairs.
    let result_of = |name: &str, files: &[(&std::path::Path, &str)]| {
        let out = dir.join(name);
        std::fs::create_dir_all(&out).unwrap();
        for (from, file) in files {
            std::fs::copy(from.join(file), out.join(file)).unwrap();
        }
        out
    };
    // A PNG-only result: the truth's colour PNG with the small render's depth PNG; and the
    // small render's colour PNG alone.
    let mixed = result_of(
        "mixed",
        &[(&truth, "color_000000.png"), (&small, "depth_000000.png")],
    );
    let png_only = result_of("png-only", &[(&small, "color_000000.png")]);
    let cases = [
        (small.join("000000.exr"), &small, "the result is 32x32"),
        (
            png_only.join("color_000000.png"),
            &png_only,
            "the result is 32x32",
        ),
        (
            mixed.join("depth_000000.png"),
            &mixed,
            "the result's depth is 32x32",
        ),
    ];
    for (k, (file, result, what)) in cases.iter().enumerate() {
        let out = dir.join(format!("eval{k}"));
        let run = eval(&truth, result, &out);
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "case {k} was accepted");
        assert!(err.contains(&file.display().to_string()), "case {k}: {err}");
        assert!(
            err.contains(what) && err.contains("expected the truth's 64x64"),
            "{err}"
        );
        assert!(!out.join("metrics.json").exists(), "case {k} wrote metrics");
    }
}
