//! `rigtrace stereo` and `rigtrace plugins`: the built-in matchers on a rendered ODS pair,
//! scored against the renderer's own disparity truth.

use crate::common::{Exr, data, ods_small_rig, rigtrace, rigtrace_ok, temp_dir};

#[test]
fn plugins_are_listed_with_their_parameters() {
    let out = rigtrace_ok(&["plugins"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in ["block-match", "sgm", "window", "lr_check", "p2"] {
        assert!(
            text.contains(needle),
            "`rigtrace plugins` lacks {needle}:\n{text}"
        );
    }
}

#[test]
fn matchers_recover_the_ods_disparity_and_depth_of_a_rendered_room() {
    // A textured room rendered as an ODS pair; the matchers see only the colour PNG.
    let dir = temp_dir("stereo-ods");
    let pano = dir.join("pano");
    let extra = ["--width", "512", "--spp", "4", "--bounces", "0"];
    ods_small_rig(&data("box_room.toml"), &pano, &extra);
    let truth = Exr::read(&pano.join("000000.exr"));
    let (w, h) = (512usize, 256usize);
    for plugin in ["block-match", "sgm"] {
        let out = dir.join(plugin);
        rigtrace_ok(&[
            "stereo",
            "--plugin",
            plugin,
            "--ods",
            pano.join("color_000000.png").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let est = Exr::read(&out.join("disparity.exr"));
        assert_eq!((est.width, est.height), (w, h));
        let depth = Exr::read(&out.join("depth.exr"));
        // No estimate (no match, or a row without stereo) is NaN depth, not +inf, which
        // spec 5 keeps for "infinitely far".
        let mut mono_rows = 0;
        for j in 0..h {
            let mono = truth.at("k", 0, j) == 0.0;
            mono_rows += usize::from(mono);
            for i in 0..w {
                if mono || !est.at("disparity", i, j).is_finite() {
                    let d = depth.at("depth", i, j);
                    assert!(
                        d.is_nan(),
                        "{plugin}: depth {d} at ({i}, {j}) with no estimate"
                    );
                }
            }
        }
        assert!(mono_rows > 0, "a weak test");
        let (mut n, mut good, mut valid, mut depth_good) = (0, 0, 0, 0);
        for j in 0..h {
            if truth.at("k", 0, j) != 1.0 {
                continue;
            }
            for i in 0..w {
                n += 1;
                let d = est.at("disparity", i, j);
                if !d.is_finite() {
                    continue;
                }
                valid += 1;
                let t = truth.at("disparity", i, j);
                if (d - t).abs() <= 1.0 {
                    good += 1;
                }
                let (td, ed) = (truth.at("depth", i, j), depth.at("depth", i, j));
                if (ed - td).abs() <= 0.25 * td {
                    depth_good += 1;
                }
            }
        }
        let (valid_share, good_share) = (valid as f64 / n as f64, good as f64 / valid as f64);
        eprintln!(
            "{plugin}: {:.1} % valid, {:.1} % within 1 px, {:.1} % of depths within 25 %",
            100.0 * valid_share,
            100.0 * good_share,
            100.0 * depth_good as f64 / valid as f64
        );
        assert!(
            valid_share > 0.7,
            "{plugin}: only {:.1} % of the stereo band is valid",
            100.0 * valid_share
        );
        assert!(
            good_share > 0.85,
            "{plugin}: only {:.1} % of valid pixels within 1 px of the truth",
            100.0 * good_share
        );
        assert!(
            depth_good as f64 / valid as f64 > 0.8,
            "{plugin}: depth from disparity is off"
        );
        assert!(
            out.join("disparity.pfm").exists()
                && out.join("disparity.png").exists()
                && out.join("depth.png").exists()
        );
    }
}

#[test]
fn stereo_inputs_are_checked() {
    let dir = temp_dir("stereo-bad");
    let err = |args: &[&str]| {
        let o = rigtrace(args);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let e = err(&[
        "stereo",
        "--plugin",
        "nope",
        "--left",
        "a.png",
        "--right",
        "b.png",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(e.contains("nope") && e.contains("block-match"), "{e}");
    let e = err(&[
        "stereo",
        "--plugin",
        "sgm",
        "--param",
        "p9=1",
        "--left",
        "a.png",
        "--right",
        "b.png",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(e.contains("p9") && e.contains("p1"), "{e}");
    let a = dir.join("a.png");
    let b = dir.join("b.png");
    image::RgbImage::new(32, 16).save(&a).unwrap();
    image::RgbImage::new(30, 16).save(&b).unwrap();
    let e = err(&[
        "stereo",
        "--plugin",
        "sgm",
        "--left",
        a.to_str().unwrap(),
        "--right",
        b.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(e.contains("32x16") && e.contains("30x16"), "{e}");
}
