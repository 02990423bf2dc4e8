//! `rigtrace ods`: the panorama's truth against the spec's projection, written independently.

use glam::DVec3;

use crate::common::{Exr, SpecOds, TempDir, data, ods_small_rig, rigtrace, temp_dir};

fn ods(name: &str, scene: &str, extra: &[&str]) -> TempDir {
    let out = temp_dir(name);
    ods_small_rig(scene, &out, extra);
    out
}

/// Analytic coverage of a sphere in one eye: per pixel, the fraction of n x n sub-pixel rays
/// that hit it, and the depth of the hit of the pixel-centre ray.
fn sphere_coverage(s: &SpecOds, left: bool, centre: DVec3, radius: f64, n: usize) -> Vec<f64> {
    let (w, h) = (s.w as usize, s.w as usize / 2);
    let mut cov = vec![0.0; w * h];
    for j in 0..h {
        for i in 0..w {
            let mut hits = 0;
            for sj in 0..n {
                for si in 0..n {
                    let x = i as f64 + (si as f64 + 0.5) / n as f64;
                    let y = j as f64 + (sj as f64 + 0.5) / n as f64;
                    let (o, d) = s.ray(left, x, y);
                    let oc = o - centre;
                    let b = oc.dot(d);
                    let disc = b * b - (oc.length_squared() - radius * radius);
                    if disc >= 0.0 && -b - disc.sqrt() > 0.0 {
                        hits += 1;
                    }
                }
            }
            cov[j * w + i] = hits as f64 / (n * n) as f64;
        }
    }
    cov
}

/// Weighted centroid (x, y) of an eye image; x is unwrapped around `x_hint`.
fn centroid(w: usize, weights: &[f64], x_hint: f64) -> (f64, f64, f64) {
    let (mut sx, mut sy, mut s) = (0.0, 0.0, 0.0);
    for (k, &wt) in weights.iter().enumerate() {
        if wt == 0.0 {
            continue;
        }
        let (i, j) = (k % w, k / w);
        let mut x = i as f64 + 0.5;
        while x - x_hint > w as f64 / 2.0 {
            x -= w as f64;
        }
        while x_hint - x > w as f64 / 2.0 {
            x += w as f64;
        }
        sx += wt * x;
        sy += wt * (j as f64 + 0.5);
        s += wt;
    }
    (sx / s, sy / s, s)
}

#[test]
fn emissive_spheres_appear_where_the_spec_puts_them_with_the_disparity_of_the_pass() {
    let dir = temp_dir("ods-spheres");
    // Small spheres around the rig, in full stereo (k = 1), one straddling theta = 0.
    let spheres = [
        (DVec3::new(0.0, -0.1, 2.0), 0.03),
        (DVec3::new(1.5, 0.2, 0.4), 0.03),
        (DVec3::new(-1.0, 0.1, -1.6), 0.035),
    ];
    let mut text = String::from(
        "[[material]]\nname = \"glow\"\ntype = \"emissive\"\nemission = [1.0, 1.0, 1.0]\n",
    );
    for (k, (c, r)) in spheres.iter().enumerate() {
        text += &format!(
            "\n[[object]]\nname = \"ball{k}\"\nshape = \"sphere\"\nradius = {r}\nsegments = 128\nposition = [{}, {}, {}]\nmaterial = \"glow\"\n",
            c.x, c.y, c.z
        );
    }
    let scene = dir.join("balls.toml");
    std::fs::write(&scene, text).unwrap();
    let w = 1024usize;
    let out = ods(
        "ods-spheres-out",
        scene.to_str().unwrap(),
        &["--width", "1024", "--spp", "64", "--bounces", "0"],
    );
    let s = SpecOds::from_rig(&out.join("rig.json"), w as u32);
    let exr = Exr::read(&out.join("000000.exr"));
    assert_eq!((exr.width, exr.height), (w, w));
    let h = w / 2;
    let eye = |channel: &str, left: bool| -> Vec<f64> {
        let c = exr.channel(channel);
        let off = if left { 0 } else { h * w };
        c[off..off + h * w].to_vec()
    };
    for (k, (c, r)) in spheres.iter().enumerate() {
        let id = (k + 1) as f64;
        let mut measured = Vec::new();
        for left in [true, false] {
            let ids: Vec<f64> = eye("objectId", left)
                .iter()
                .map(|&v| (v == id) as u8 as f64)
                .collect();
            let lum = eye("R", left);
            let expected = sphere_coverage(&s, left, *c, *r, 8);
            let hint = centroid(w, &ids, 0.0).0;
            let hint = if hint.is_finite() { hint } else { 0.0 };
            let (ex, ey, area) = centroid(w, &expected, hint);
            assert!(area > 10.0, "ball{k}: too small ({area} px)");
            // Restrict the measured colour to a window around the expected image.
            let windowed: Vec<f64> = lum
                .iter()
                .enumerate()
                .map(|(p, &v)| {
                    let (i, j) = ((p % w) as f64 + 0.5, (p / w) as f64 + 0.5);
                    let dx = ((i - ex + w as f64 * 1.5).rem_euclid(w as f64)) - w as f64 / 2.0;
                    if dx.abs() < 12.0 && (j - ey).abs() < 12.0 {
                        v
                    } else {
                        0.0
                    }
                })
                .collect();
            let (mx, my, _) = centroid(w, &windowed, ex);
            let err = ((mx - ex).powi(2) + (my - ey).powi(2)).sqrt();
            assert!(
                err < 0.2,
                "ball{k} {}: centroid ({mx:.3},{my:.3}) vs spec ({ex:.3},{ey:.3}): {err} px",
                if left { "left" } else { "right" }
            );
            measured.push((mx, my));
        }
        // Horizontal offset between the eyes, against the disparity pass at the left-eye
        // centroid's pixel (and against the spec's formula there).
        let mut offset = measured[0].0 - measured[1].0;
        if offset > w as f64 / 2.0 {
            offset -= w as f64;
        }
        if offset < -(w as f64) / 2.0 {
            offset += w as f64;
        }
        let (pi, pj) = (
            measured[0].0.rem_euclid(w as f64) as usize,
            measured[0].1 as usize,
        );
        let pass = exr.at("disparity", pi, pj);
        assert!(
            (offset - pass).abs() < 0.2,
            "ball{k}: offset {offset} px vs disparity pass {pass}"
        );
        let (_, phi) = s.angles(pi as f64 + 0.5, pj as f64 + 0.5);
        let formula = s.disparity(phi, exr.at("depth", pi, pj));
        assert!(
            (pass - formula).abs() < 1e-3,
            "ball{k}: pass {pass} vs spec formula {formula}"
        );
        assert!(
            offset > 1.0,
            "ball{k}: the left eye must see it further right ({offset})"
        );
    }
}

/// The analytic room of tests/data/box_room.toml.
const ROOM_PLANES: [(DVec3, f64); 6] = [
    (DVec3::Y, 1.0),
    (DVec3::Y, -1.0),
    (DVec3::X, 2.0),
    (DVec3::X, -2.0),
    (DVec3::Z, 3.0),
    (DVec3::Z, -2.5),
];

#[test]
fn depth_lands_on_the_room_and_the_depth_png_decodes_to_it() {
    let w = 256usize;
    for (projection, delta) in [("ods", None), ("ods", Some("0")), ("mono", None)] {
        let mut extra = vec![
            "--width",
            "256",
            "--spp",
            "1",
            "--bounces",
            "0",
            "--projection",
            projection,
        ];
        if let Some(d) = delta {
            extra.extend_from_slice(&["--delta", d]);
        }
        let out = ods(
            &format!("ods-depth-{projection}-{delta:?}"),
            &data("box_room.toml"),
            &extra,
        );
        let rig: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("rig.json")).unwrap()).unwrap();
        if delta.is_some() {
            assert_eq!(
                rig["distortion_delta_in_meters"], 0.0,
                "rig.json records the delta used"
            );
        }
        let mut s = SpecOds::from_rig(&out.join("rig.json"), w as u32);
        if projection == "mono" {
            s.bands = [181.0, 181.0, 181.0, 181.0]; // k = 0 everywhere: one centre
        }
        let exr = Exr::read(&out.join("000000.exr"));
        let rows = if projection == "mono" { w / 2 } else { w };
        assert_eq!((exr.width, exr.height), (w, rows));
        let min_depth = rig["minimum_encodable_depth_in_meters"].as_f64().unwrap();
        let png = image::open(out.join("depth_000000.png"))
            .unwrap()
            .into_luma16();
        assert_eq!(png.dimensions(), (w as u32, rows as u32));
        let mut worst: f64 = 0.0;
        for j in 0..rows {
            for i in 0..w {
                let left = j < w / 2;
                let ey = if left { j } else { j - w / 2 };
                let (o, d) = s.ray(left, i as f64 + 0.5, ey as f64 + 0.5);
                let t = exr.at("depth", i, j);
                let p = o + d * t;
                let off = ROOM_PLANES
                    .iter()
                    .map(|(n, c)| (n.dot(p) - c).abs())
                    .fold(f64::INFINITY, f64::min);
                worst = worst.max(off);
                // The PNG: value = min / depth, 16-bit; decoding is within half a step.
                let v = png.get_pixel(i as u32, j as u32)[0] as f64 / 65535.0;
                let decoded = min_depth / v;
                let step = t * t / (min_depth * 65535.0);
                assert!(
                    (decoded - t).abs() <= 0.5 * step * 1.001 + 1e-12,
                    "({i},{j}): PNG {decoded} vs depth {t}"
                );
            }
        }
        assert!(
            worst < 1e-6,
            "{projection} {delta:?}: a depth point is {worst} m off the room"
        );
    }
}

#[test]
fn k_pass_ramps_over_exactly_the_metadata_bands() {
    let w = 512usize;
    let out = ods(
        "ods-k",
        &data("box_room.toml"),
        &["--width", "512", "--spp", "1", "--bounces", "0"],
    );
    let s = SpecOds::from_rig(&out.join("rig.json"), w as u32);
    let exr = Exr::read(&out.join("000000.exr"));
    let (mut zero, mut ramp, mut one) = (0, 0, 0);
    for j in 0..w {
        let ey = j % (w / 2);
        let (_, phi) = s.angles(0.5, ey as f64 + 0.5);
        let expected = s.k(phi);
        let deg = phi.to_degrees();
        for i in [0, w / 3, w - 1] {
            let k = exr.at("k", i, j);
            assert!(
                (k - expected).abs() < 1e-6,
                "row {j} ({deg:.2} deg): k {k}, expected {expected}"
            );
        }
        let [a, b, c, d] = s.bands;
        if deg < a || deg >= d {
            assert_eq!(exr.at("k", 0, j), 0.0);
            zero += 1;
        } else if deg >= b && deg < c {
            assert_eq!(exr.at("k", 0, j), 1.0);
            one += 1;
        } else {
            let k = exr.at("k", 0, j);
            assert!(
                k > 0.0 && k < 1.0,
                "row {j} ({deg:.2} deg) is in a ramp, k = {k}"
            );
            ramp += 1;
        }
        // Coverage: 0 in the missing bands (20 degrees at each pole in the test rig).
        let covered = exr.at("coverage", 0, j);
        assert_eq!(
            covered,
            if (20.0..=160.0).contains(&deg) {
                1.0
            } else {
                0.0
            },
            "row {j} ({deg:.2} deg)"
        );
    }
    assert!(zero > 0 && ramp > 0 && one > 0);
    // Disparity is 0 exactly where k is.
    for j in 0..w {
        if exr.at("k", 0, j) == 0.0 {
            assert_eq!(exr.at("disparity", 5, j), 0.0);
        }
    }
}

/// Frames 0 to 2 of `scene`, a 128 x 64 mono panorama at 1 spp without bounces.
fn three_mono_frames(name: &str, scene: &std::path::Path) -> TempDir {
    let args = [
        "--width",
        "128",
        "--spp",
        "1",
        "--bounces",
        "0",
        "--frames",
        "0..2",
    ];
    ods(
        name,
        scene.to_str().unwrap(),
        &[&args[..], &["--projection", "mono"]].concat(),
    )
}

#[test]
fn a_moving_rig_and_object_follow_their_keyframes() {
    let dir = temp_dir("ods-motion");
    let base = std::fs::read_to_string(data("box_room.toml")).unwrap();
    // The rig moves 0.5 m along +x per frame (fps 30: times 0, 1/30, 2/30); a ball moves along
    // +z from (0, 0.5, -1) to (0, 0.5, 0.2) between t = 0 and t = 2/30 s.
    let text = format!(
        "{base}\n[rig]\nkeyframes = [{{ time = 0.0, position = [0.0, 0.0, 0.0] }}, {{ time = 0.0666666666666667, position = [1.0, 0.0, 0.0] }}]\n\n[[object]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.2\nmaterial = \"grey\"\nkeyframes = [{{ time = 0.0, position = [0.0, 0.5, -1.0] }}, {{ time = 0.0666666666666667, position = [0.0, 0.5, 0.2] }}]\n"
    );
    let scene = dir.join("moving.toml");
    std::fs::write(&scene, text).unwrap();
    let out = three_mono_frames("ods-motion-out", &scene);
    let traj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("trajectory.json")).unwrap())
            .unwrap();
    let frames = traj["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    for (f, x) in [(0, 0.0), (1, 0.5), (2, 1.0)] {
        let p = frames[f]["position"][0].as_f64().unwrap();
        assert!((p - x).abs() < 1e-9, "frame {f}: rig x {p}, expected {x}");
        let exr = Exr::read(&out.join(format!("{f:06}.exr")));
        // Looking along +x (theta = pi / 2, column W / 4) at the horizon: the wall x = 2.
        let (i, j) = (128 / 4, 32);
        let d = exr.at("depth", i, j);
        let theta = 2.0 * std::f64::consts::PI * (i as f64 + 0.5) / 128.0;
        let phi = std::f64::consts::PI * (1.0 - (j as f64 + 0.5) / 64.0);
        let expected = (2.0 - x) / (theta.sin() * phi.sin());
        assert!(
            (d - expected).abs() < 1e-5,
            "frame {f}: depth {d}, expected {expected}"
        );
        // The ball: straight below-ahead of the rig centre at frame 0 is at z = -1 (behind):
        // its id appears where the spec projects its interpolated position.
        let t = f as f64 / 30.0;
        let z = -1.0 + 1.2 * t / (2.0 / 30.0);
        let rel = DVec3::new(0.0, 0.5, z) - DVec3::new(x, 0.0, 0.0);
        let theta_b = rel.x.atan2(rel.z).rem_euclid(2.0 * std::f64::consts::PI);
        let phi_b =
            std::f64::consts::FRAC_PI_2 - rel.y.atan2((rel.x * rel.x + rel.z * rel.z).sqrt());
        let bi = (theta_b / (2.0 * std::f64::consts::PI) * 128.0) as usize;
        let bj = ((1.0 - phi_b / std::f64::consts::PI) * 64.0) as usize;
        assert_eq!(
            exr.at("objectId", bi % 128, bj),
            7.0,
            "frame {f}: the ball is not at ({bi},{bj})"
        );
    }
}

/// A motion that leaves the world at one frame stops the command before any frame is
/// written, naming the frame: the keys of a 2 km box lie within 1e9 m, but at frame 30 (1 s at
/// 30 fps) its far corners reach 1e9 + 1000 m.
#[test]
fn a_motion_beyond_far_stops_before_the_first_frame() {
    let dir = temp_dir("ods-far");
    let scene = dir.join("far.toml");
    std::fs::write(
        &scene,
        "[[object]]\nname = \"crate\"\nshape = \"box\"\nsize = [2000.0, 2000.0, 2000.0]\n\
         keyframes = [{ time = 0.0, position = [0.0, 0.0, 5000.0] }, { time = 1.0, position = [0.0, 0.0, 1e9] }]\n",
    )
    .unwrap();
    let out = dir.join("out");
    let run = |command: &str, frames: &str| {
        let size: &[&str] = match command {
            "ods" => &["--width", "16"],
            _ => &["--cameras", "cam00"],
        };
        let scene = scene.to_str().unwrap();
        let (out, spp) = (out.to_str().unwrap(), "1");
        let args = [
            "--scene", scene, "--spp", spp, "--frames", frames, "--out", out,
        ];
        rigtrace(&[&[command], size, &args[..]].concat())
    };
    for command in ["ods", "capture"] {
        let failed = run(command, "0..40");
        let err = String::from_utf8_lossy(&failed.stderr);
        assert!(!failed.status.success(), "{command}");
        for want in [
            "far.toml",
            "frame 30",
            "object \"crate\"",
            "at 1.0000 s",
            "a vertex lands at",
        ] {
            assert!(err.contains(want), "{command}: {err} (wanted {want})");
        }
        assert!(!out.exists(), "a failed {command} wrote {out:?}");
    }
    // Up to frame 29 the box stays within the bound.
    assert!(run("ods", "0..29").status.success());
}

/// A glTF asset's own animation moves its mesh from frame to frame: a square facing the rig
/// slides away along the view axis by a LINEAR translation channel, of its own node or (as a
/// skinned mesh) of the joint that bears all its weight, and the depth at the panorama's
/// centre follows it.
#[test]
fn a_gltf_animation_moves_its_mesh_across_frames() {
    for skinned in [false, true] {
        let name = if skinned {
            "ods-gltf-skin"
        } else {
            "ods-gltf-animation"
        };
        let dir = temp_dir(name);
        // The square x, y in [-0.3, 0.3] at glTF z = -0.5 (the world's +z, in front of the
        // rig), moved along glTF -z by 0 at t = 0 and 0.6 m at t = 2/30 s.
        let floats: [f32; 12] = [
            -0.3, -0.3, -0.5, 0.3, -0.3, -0.5, -0.3, 0.3, -0.5, 0.3, 0.3, -0.5,
        ];
        let mut buffer: Vec<u8> = floats.iter().flat_map(|v| v.to_le_bytes()).collect();
        buffer.extend([0u16, 1, 2, 2, 1, 3].iter().flat_map(|i| i.to_le_bytes()));
        let keys: [f32; 8] = [0.0, 2.0 / 30.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.6];
        buffer.extend(keys.iter().flat_map(|v| v.to_le_bytes()));
        // Bytes 92 to 108: every vertex's JOINTS_0 (joint 0), 108 to 172 its WEIGHTS_0.
        buffer.extend([0u8; 16]);
        let weights = [1.0f32, 0.0, 0.0, 0.0].repeat(4);
        buffer.extend(weights.iter().flat_map(|v| v.to_le_bytes()));
        std::fs::write(dir.join("slide.bin"), &buffer).unwrap();
        let view = |offset: usize, length: usize| serde_json::json!({"buffer": 0, "byteOffset": offset, "byteLength": length});
        let mut gltf = serde_json::json!({
            "asset": {"version": "2.0"},
            "buffers": [{"byteLength": buffer.len(), "uri": "slide.bin"}],
            "bufferViews": [view(0, 48), view(48, 12), view(60, 8), view(68, 24), view(92, 16), view(108, 64)],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-0.3, -0.3, -0.5], "max": [0.3, 0.3, -0.5]},
                {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"},
                {"bufferView": 2, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0.0], "max": [2.0 / 30.0]},
                {"bufferView": 3, "componentType": 5126, "count": 2, "type": "VEC3"},
                {"bufferView": 4, "componentType": 5121, "count": 4, "type": "VEC4"},
                {"bufferView": 5, "componentType": 5126, "count": 4, "type": "VEC4"},
            ],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
            "nodes": [{"mesh": 0}],
            "scenes": [{"nodes": [0]}],
            "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                            "samplers": [{"input": 2, "output": 3}]}],
        });
        if skinned {
            // Node 0 is now the joint; the mesh's node 1 stands 5 m aside, which a skinned
            // mesh ignores.
            gltf["meshes"][0]["primitives"][0]["attributes"] =
                serde_json::json!({"POSITION": 0, "JOINTS_0": 4, "WEIGHTS_0": 5});
            gltf["nodes"] =
                serde_json::json!([{}, {"mesh": 0, "skin": 0, "translation": [5.0, 0.0, 0.0]}]);
            gltf["skins"] = serde_json::json!([{"joints": [0]}]);
            gltf["scenes"] = serde_json::json!([{"nodes": [0, 1]}]);
        }
        std::fs::write(dir.join("slide.gltf"), gltf.to_string()).unwrap();
        let base = std::fs::read_to_string(data("box_room.toml")).unwrap();
        let scene = dir.join("animated.toml");
        let object = "[[object]]\nname = \"square\"\nshape = \"mesh\"\nfile = \"slide.gltf\"\n";
        std::fs::write(&scene, format!("{base}\n{object}")).unwrap();
        let out = three_mono_frames(&format!("{name}-out"), &scene);
        for (f, z) in [(0, 0.5), (1, 0.8), (2, 1.1)] {
            let exr = Exr::read(&out.join(format!("{f:06}.exr")));
            // The pixel nearest theta = 0 (the +z axis) on the horizon row below the centre.
            let (i, j) = (0, 32);
            let theta = 2.0 * std::f64::consts::PI * (i as f64 + 0.5) / 128.0;
            let phi = std::f64::consts::PI * (1.0 - (j as f64 + 0.5) / 64.0);
            let expected = z / (theta.cos() * phi.sin());
            let d = exr.at("depth", i, j);
            assert!(
                (d - expected).abs() < 1e-5,
                "{name}: frame {f}: depth {d}, expected {expected}"
            );
        }
    }
}

#[test]
fn every_exr_compression_stores_the_same_passes() {
    let mut reference: Option<Exr> = None;
    let mut sizes = Vec::new();
    for (option, stored) in [
        ("zip", "ZIP16"),
        ("piz", "PIZ"),
        ("rle", "RLE"),
        ("none", "Uncompressed"),
    ] {
        let out = ods(
            &format!("ods_exr_{option}"),
            &data("box_room.toml"),
            &[
                "--width",
                "64",
                "--spp",
                "1",
                "--bounces",
                "0",
                "--exr-compression",
                option,
            ],
        );
        let path = out.join("000000.exr");
        let exr = Exr::read(&path);
        assert_eq!(exr.compression, stored, "{option}");
        let truth: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap())
                .unwrap();
        assert_eq!(truth["render"]["exr_compression"], option);
        sizes.push(std::fs::metadata(&path).unwrap().len());
        match &reference {
            None => reference = Some(exr),
            Some(r) => {
                assert_eq!(r.names(), exr.names(), "{option}");
                for name in r.names() {
                    let (a, b) = (r.channel(name), exr.channel(name));
                    assert!(
                        a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{option}: channel {name} differs"
                    );
                }
            }
        }
    }
    // 12 channels of 4 bytes for 64 x 64 pixels, uncompressed; ZIP stores much less.
    assert!(sizes[3] >= 12 * 4 * 64 * 64, "{sizes:?}");
    assert!(sizes[0] * 2 < sizes[3], "{sizes:?}");
}

/// The panorama's files are the same bytes for any thread count, in a room whose furniture
/// blocks some shadow rays and where paths bounce twice: the 64 tiles reach the threads in
/// another order each time, so nothing a thread carries from one tile to the next (such as a
/// remembered occluder) may reach a pixel.
#[test]
fn output_is_identical_for_any_thread_count() {
    let run = |threads: &str| {
        ods(
            &format!("ods_threads{threads}"),
            "room:3000",
            &[
                "--width",
                "256",
                "--spp",
                "2",
                "--bounces",
                "2",
                "--threads",
                threads,
            ],
        )
    };
    let one = run("1");
    for threads in ["2", "3"] {
        let other = run(threads);
        for f in ["000000.exr", "color_000000.png", "depth_000000.png"] {
            let (a, b) = (
                std::fs::read(one.join(f)).unwrap(),
                std::fs::read(other.join(f)).unwrap(),
            );
            assert!(a == b, "{f} differs between 1 and {threads} threads");
        }
    }
}
