//! `rigtrace stitch`: the built-in stitchers on a rendered capture, against the truth panorama.

use crate::common::{Exr, data, rigtrace, rigtrace_ok, temp_dir};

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
        rigtrace_ok(&[
            "stitch",
            "--plugin",
            plugin,
            "--capture",
            cap.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--width",
            "256",
        ]);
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
}
