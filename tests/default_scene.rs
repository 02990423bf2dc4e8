//! The plugins on the default scene, scored against the truth: the checks that the camera
//! models, the panorama model and depth all agree, and that the stereo matchers work on a real
//! ODS pair. (A quarter-resolution Odyssey keeps the capture small.)

use crate::common::{Exr, data, rigtrace_ok, temp_dir};

fn metrics(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

#[test]
fn depth_reproject_reaches_35_db_on_the_default_scene_and_fixed_depth_does_not() {
    let dir = temp_dir("default-stitch");
    let rig = data("odyssey_quarter.json");
    let (cap, truth) = (dir.join("cap"), dir.join("truth"));
    rigtrace_ok(&[
        "capture",
        "--rig",
        &rig,
        "--out",
        cap.to_str().unwrap(),
        "--spp",
        "16",
        "--bounces",
        "0",
    ]);
    rigtrace_ok(&[
        "ods",
        "--rig",
        &rig,
        "--out",
        truth.to_str().unwrap(),
        "--width",
        "512",
        "--spp",
        "64",
        "--bounces",
        "0",
    ]);
    let mut psnr = Vec::new();
    for plugin in ["fixed-depth", "depth-reproject"] {
        let (out, eval) = (dir.join(plugin), dir.join(format!("eval-{plugin}")));
        rigtrace_ok(&[
            "stitch",
            "--plugin",
            plugin,
            "--capture",
            cap.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--width",
            "512",
        ]);
        rigtrace_ok(&[
            "eval",
            "--truth",
            truth.to_str().unwrap(),
            "--result",
            out.to_str().unwrap(),
            "--out",
            eval.to_str().unwrap(),
        ]);
        let m = metrics(&eval);
        let p: Vec<f64> = ["left", "right"]
            .iter()
            .map(|e| {
                m["eyes"][e]["bands"]["full stereo"]["psnr_db"]
                    .as_f64()
                    .unwrap()
            })
            .collect();
        eprintln!(
            "{plugin}: full-stereo PSNR left {:.2} dB, right {:.2} dB",
            p[0], p[1]
        );
        psnr.push(p);
    }
    for (fixed, reproject) in psnr[0].iter().zip(&psnr[1]) {
        assert!(*reproject >= 35.0, "depth-reproject: {reproject} dB");
        assert!(
            *fixed < reproject - 2.0,
            "fixed-depth {fixed} dB is not clearly below {reproject}"
        );
    }
}

#[test]
fn sgm_matches_a_default_scene_ods_pair_and_beats_block_match() {
    let dir = temp_dir("default-stereo");
    let pano = dir.join("pano");
    rigtrace_ok(&[
        "ods",
        "--out",
        pano.to_str().unwrap(),
        "--width",
        "1024",
        "--spp",
        "16",
        "--bounces",
        "0",
    ]);
    let truth = Exr::read(&pano.join("000000.exr"));
    let (w, h) = (1024usize, 512usize);
    let mut bad2 = Vec::new();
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
        let (mut n, mut bad) = (0usize, 0usize);
        for j in 0..h {
            if truth.at("k", 0, j) != 1.0 {
                continue;
            }
            for i in 0..w {
                n += 1;
                // Invalid pixels count as wrong: the share of all pixels of the band.
                let d = est.at("disparity", i, j);
                if !d.is_finite() || (d - truth.at("disparity", i, j)).abs() > 2.0 {
                    bad += 1;
                }
            }
        }
        let share = bad as f64 / n as f64;
        eprintln!(
            "{plugin}: {:.2} % of the full-stereo band off by more than 2 px or invalid",
            100.0 * share
        );
        bad2.push(share);
    }
    // (12.5 % measured: the wall beside the ceiling panel is clipped to white, textureless.)
    assert!(bad2[1] < 0.14, "sgm: {:.1} % bad", 100.0 * bad2[1]);
    assert!(
        bad2[0] > bad2[1],
        "block-match {:.2} % should do worse than sgm {:.2} %",
        100.0 * bad2[0],
        100.0 * bad2[1]
    );
}
