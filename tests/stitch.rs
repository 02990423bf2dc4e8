//! `rigtrace stitch`: the built-in stitchers on a rendered capture, against the truth panorama.

use std::process::Output;

use crate::common::{Exr, data, render_scene, rigtrace, rigtrace_ok, temp_dir};

/// Runs `rigtrace stitch --plugin PLUGIN --capture CAP --out OUT --width WIDTH`.
fn stitch(plugin: &str, cap: &std::path::Path, out: &std::path::Path, width: u32) -> Output {
    let width = width.to_string();
    let (cap, out) = (cap.to_str().unwrap(), out.to_str().unwrap());
    rigtrace(&[
        "stitch",
        "--plugin",
        plugin,
        "--capture",
        cap,
        "--out",
        out,
        "--width",
        &width,
    ])
}

/// Mean absolute colour error and share of pixels with depth within 5 % over the rows with
/// full stereo (k = 1): (colour error, depth share or None).
fn score(truth: &Exr, result: &Exr) -> (f64, Option<f64>) {
    let (mut err, mut n, mut depth_ok) = (0.0, 0usize, 0usize);
    let has_depth = result.names().contains(&"depth");
    for j in 0..truth.height {
        if truth.at("k", 0, j) != 1.0 {
            continue;
        }
        for i in 0..truth.width {
            for c in ["R", "G", "B"] {
                err += (truth.at(c, i, j) - result.at(c, i, j)).abs() / 3.0;
            }
            if has_depth {
                let (t, r) = (truth.at("depth", i, j), result.at("depth", i, j));
                if (t - r).abs() <= 0.05 * t {
                    depth_ok += 1;
                }
            }
            n += 1;
        }
    }
    (
        err / n as f64,
        has_depth.then(|| depth_ok as f64 / n as f64),
    )
}

#[test]
fn depth_reproject_comes_close_to_the_truth_and_beats_fixed_depth() {
    let dir = temp_dir("stitch");
    // The analytic room plus two finely textured balls close to the rig, where a stitch that
    // ignores depth misplaces the texture.
    let near = "\n[[material]]\nname = \"speckle\"\ntype = \"diffuse\"\ncolor = [0.9, 0.8, 0.6]\nnoise = { color2 = [0.05, 0.1, 0.3], scale = 0.01 }\n\n[[object]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.25\nposition = [0.2, 0.1, 0.8]\nmaterial = \"speckle\"\n\n[[object]]\nname = \"ball2\"\nshape = \"sphere\"\nradius = 0.2\nposition = [-0.7, -0.1, -0.4]\nmaterial = \"speckle\"\n";
    let scene_path = dir.join("room.toml");
    std::fs::write(
        &scene_path,
        std::fs::read_to_string(data("box_room.toml")).unwrap() + near,
    )
    .unwrap();
    let (scene, rig) = (scene_path.to_str().unwrap().to_owned(), data("ring8.json"));
    let cap = dir.join("cap");
    let truth = dir.join("truth");
    rigtrace_ok(&[
        "capture",
        "--scene",
        &scene,
        "--rig",
        &rig,
        "--out",
        cap.to_str().unwrap(),
        "--spp",
        "8",
        "--bounces",
        "0",
    ]);
    rigtrace_ok(&[
        "ods",
        "--scene",
        &scene,
        "--rig",
        &rig,
        "--out",
        truth.to_str().unwrap(),
        "--width",
        "256",
        "--spp",
        "8",
        "--bounces",
        "0",
    ]);
    let truth_exr = Exr::read(&truth.join("000000.exr"));
    let mut errors = Vec::new();
    for plugin in ["fixed-depth", "depth-reproject"] {
        let out = dir.join(plugin);
        let run = stitch(plugin, &cap, &out, 256);
        assert!(
            run.status.success(),
            "{plugin}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        // The same file names as `rigtrace ods`.
        assert!(out.join("color_000000.png").exists() && out.join("rig.json").exists());
        let result = Exr::read(&out.join("000000.exr"));
        assert_eq!((result.width, result.height), (256, 256));
        let (err, depth) = score(&truth_exr, &result);
        if plugin == "depth-reproject" {
            assert!(out.join("depth_000000.png").exists());
            let share = depth.unwrap();
            assert!(
                share > 0.9,
                "depth-reproject: only {:.1} % of depths within 5 %",
                100.0 * share
            );
        }
        errors.push(err);
    }
    // Colour of the textured room is about 0.1-0.5 (linear); the reprojected stitch should be
    // within 8-bit and sampling noise, and clearly better than the parallax-blind one.
    assert!(
        errors[1] < 0.02,
        "depth-reproject: mean colour error {}",
        errors[1]
    );
    assert!(
        errors[1] < 0.7 * errors[0],
        "depth-reproject {} vs fixed-depth {}",
        errors[1],
        errors[0]
    );
    // A stitch without depth over one with it: the old depth PNG would pass for the new
    // colour's, so it goes.
    let out = dir.join("depth-reproject");
    assert!(stitch("fixed-depth", &cap, &out, 64).status.success());
    assert!(
        !out.join("depth_000000.png").exists(),
        "a stale depth PNG stayed"
    );
}

#[test]
fn stitch_inputs_are_checked() {
    let dir = temp_dir("stitch-bad");
    let o = rigtrace(&[
        "stitch",
        "--plugin",
        "nope",
        "--capture",
        dir.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("nope") && e.contains("depth-reproject"),
        "{e}"
    );
    let o = rigtrace(&[
        "stitch",
        "--plugin",
        "fixed-depth",
        "--capture",
        dir.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("rig.json"), "{e}");
    let o = rigtrace(&[
        "stitch",
        "--plugin",
        "fixed-depth",
        "--param",
        "depth=-1",
        "--capture",
        dir.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    // --out is the capture itself (spelled differently): refused before the capture's
    // rig.json could be replaced.
    let o = stitch("fixed-depth", &dir, &dir.join("."), 64);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("capture's directory"),
        "{e}"
    );
}

/// A capture with several bad cameras: the error names the first one's file in the metadata's
/// order (the cameras are read in parallel), and nothing is written. A reader that returned
/// whichever error came first in time would fail this only by chance.
#[test]
fn the_first_bad_camera_of_a_capture_is_named() {
    let dir = temp_dir("stitch-bad-cameras");
    let (scene, rig) = (data("box_room.toml"), data("ring8.json"));
    let cap = dir.join("cap");
    let quick = ["--spp", "1", "--bounces", "0"];
    render_scene("capture", &scene, &rig, &cap, &quick);
    // The cameras in the metadata's order.
    let metadata: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cap.join("rig.json")).unwrap()).unwrap();
    let cameras: Vec<String> = metadata["cameras"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap().to_owned())
        .collect();
    assert!(cameras.len() >= 4, "{cameras:?}");
    let rejected = |plugin: &str, out: &str| {
        let out = dir.join(out);
        let o = stitch(plugin, &cap, &out, 64);
        assert!(
            !o.status.success() && !out.exists(),
            "{plugin} accepted the capture"
        );
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    // The last camera's EXR is a valid EXR without a distance pass (a tiny ODS frame's):
    // depth-reproject names the file and the channel.
    let ods = dir.join("ods");
    render_scene(
        "ods",
        &scene,
        &rig,
        &ods,
        &[&quick[..], &["--width", "16"]].concat(),
    );
    let last = cap.join(&cameras[cameras.len() - 1]);
    let exr = last.join("000000.exr");
    std::fs::copy(ods.join("000000.exr"), &exr).unwrap();
    let e = rejected("depth-reproject", "o1");
    assert!(
        e.contains(&exr.display().to_string()) && e.contains("\"distance\""),
        "{e}"
    );
    // Then the third camera's PNG is the wrong size and the second's is missing: the
    // second is named, by either stitcher.
    let third = cap.join(&cameras[2]).join("000000.png");
    image::RgbImage::new(5, 3).save(&third).unwrap();
    let second = cap.join(&cameras[1]).join("000000.png");
    std::fs::remove_file(&second).unwrap();
    for (plugin, out) in [("fixed-depth", "o2"), ("depth-reproject", "o3")] {
        let e = rejected(plugin, out);
        assert!(e.contains(&second.display().to_string()), "{plugin}: {e}");
    }
    // With the second back, the third's size is the error.
    std::fs::copy(cap.join(&cameras[0]).join("000000.png"), &second).unwrap();
    let e = rejected("fixed-depth", "o4");
    assert!(
        e.contains(&third.display().to_string()) && e.contains("found 5x3"),
        "{e}"
    );
}
