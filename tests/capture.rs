//! `rigtrace capture`: truth passes checked against geometry through the spec's formulas.

use std::path::Path;

use glam::DVec3;

use crate::common::{Exr, SpecCamera, TempDir, data, render_scene, rigtrace_ok, temp_dir};

/// The analytic room of tests/data/box_room.toml: (normal, offset) with n . p = offset.
const ROOM_PLANES: [(DVec3, f64); 6] = [
    (DVec3::Y, 1.0),
    (DVec3::Y, -1.0),
    (DVec3::X, 2.0),
    (DVec3::X, -2.0),
    (DVec3::Z, 3.0),
    (DVec3::Z, -2.5),
];

fn capture_box_room(name: &str, extra: &[&str]) -> TempDir {
    let out = temp_dir(name);
    let (scene, rig) = (data("box_room.toml"), data("small_rig.json"));
    render_scene("capture", &scene, &rig, &out, extra);
    out
}

fn point_of(cam: &SpecCamera, exr: &Exr, i: usize, j: usize) -> Option<DVec3> {
    let dist = exr.at("distance", i, j);
    if exr.at("valid", i, j) != 1.0 || !dist.is_finite() {
        return None;
    }
    let dir = cam.direction(i as f64 + 0.5, j as f64 + 0.5)?;
    Some(cam.c + dir * dist)
}

#[test]
fn truth_reprojects_to_pixel_centres_and_lies_on_the_room() {
    let out = capture_box_room("reproject", &["--spp", "1", "--bounces", "0"]);
    let cams = SpecCamera::all(&out.join("rig.json"));
    assert_eq!(cams.len(), 3);
    let mut checked = 0;
    for cam in &cams {
        let exr = Exr::read(&out.join(&cam.name).join("000000.exr"));
        assert_eq!(
            (exr.width, exr.height),
            (cam.width as usize, cam.height as usize)
        );
        for j in (0..exr.height).step_by(3) {
            for i in (0..exr.width).step_by(3) {
                let Some(p) = point_of(cam, &exr, i, j) else {
                    continue;
                };
                // On one of the room's planes, to 1e-4 m (f32 storage of ~3 m distances).
                let off = ROOM_PLANES
                    .iter()
                    .map(|(n, d)| (n.dot(p) - d).abs())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    off < 1e-4,
                    "{} ({i},{j}): point {p} is {off} m off the room",
                    cam.name
                );
                // Re-projects to the pixel centre.
                let (u, v) = cam.project(p).unwrap();
                let err = ((u - i as f64 - 0.5).powi(2) + (v - j as f64 - 0.5).powi(2)).sqrt();
                assert!(
                    err < 1e-4,
                    "{} ({i},{j}): reprojects to ({u},{v}), {err} px off",
                    cam.name
                );
                // Z is the camera-space z of the point.
                let z = (cam.r * (p - cam.c)).z;
                assert!((exr.at("Z", i, j) - z).abs() < 1e-4 * z.abs().max(1.0));
                // The normal is the plane's, facing the camera.
                let n = DVec3::new(
                    exr.at("N.X", i, j),
                    exr.at("N.Y", i, j),
                    exr.at("N.Z", i, j),
                );
                let plane = ROOM_PLANES
                    .iter()
                    .min_by(|a, b| {
                        (a.0.dot(p) - a.1)
                            .abs()
                            .total_cmp(&(b.0.dot(p) - b.1).abs())
                    })
                    .unwrap();
                let expected = if plane.0.dot(cam.c - p) > 0.0 {
                    plane.0
                } else {
                    -plane.0
                };
                assert!(
                    (n - expected).length() < 1e-5,
                    "{} ({i},{j}): normal {n}",
                    cam.name
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 3000, "only {checked} pixels checked");
}

#[test]
fn valid_mask_matches_the_spec_domain() {
    let out = capture_box_room("mask", &["--spp", "1", "--bounces", "0"]);
    for cam in SpecCamera::all(&out.join("rig.json")) {
        let exr = Exr::read(&out.join(&cam.name).join("000000.exr"));
        let mut disagree = 0;
        for j in 0..exr.height {
            for i in 0..exr.width {
                let spec = cam.direction(i as f64 + 0.5, j as f64 + 0.5).is_some();
                if spec != (exr.at("valid", i, j) == 1.0) {
                    disagree += 1;
                }
            }
        }
        // The reference scans g' in steps, so it may differ in a hairline at the rim.
        assert!(
            disagree <= 2,
            "{}: {disagree} pixels disagree on validity",
            cam.name
        );
    }
}

#[test]
fn two_cameras_agree_on_world_positions() {
    let out = capture_box_room("agree", &["--spp", "1", "--bounces", "0"]);
    let cams = SpecCamera::all(&out.join("rig.json"));
    let exrs: Vec<Exr> = cams
        .iter()
        .map(|c| Exr::read(&out.join(&c.name).join("000000.exr")))
        .collect();
    let mut compared = 0;
    for (a, b) in [(0, 1), (1, 0), (0, 2), (2, 1)] {
        let (ca, cb) = (&cams[a], &cams[b]);
        for j in (2..exrs[a].height - 2).step_by(5) {
            for i in (2..exrs[a].width - 2).step_by(5) {
                let Some(pa) = point_of(ca, &exrs[a], i, j) else {
                    continue;
                };
                let Some((u, v)) = cb.project(pa) else {
                    continue;
                };
                let (bi, bj) = (u.floor() as i64, v.floor() as i64);
                if bi < 1 || bj < 1 || bi + 2 >= cb.width as i64 || bj + 2 >= cb.height as i64 {
                    continue;
                }
                let (bi, bj) = (bi as usize, bj as usize);
                // Three pixel centres of B around the point, all on the same object as A's.
                let id = exrs[a].at("objectId", i, j);
                let nb = [(bi, bj), (bi + 1, bj), (bi, bj + 1)];
                if nb.iter().any(|&(x, y)| exrs[b].at("objectId", x, y) != id) {
                    continue;
                }
                let Some(pts) = nb
                    .iter()
                    .map(|&(x, y)| point_of(cb, &exrs[b], x, y))
                    .collect::<Option<Vec<_>>>()
                else {
                    continue;
                };
                // The plane through B's points, intersected with A's ray.
                let n = (pts[1] - pts[0]).cross(pts[2] - pts[0]).normalize();
                let da = ca.direction(i as f64 + 0.5, j as f64 + 0.5).unwrap();
                let t = n.dot(pts[0] - ca.c) / n.dot(da);
                let pb = ca.c + da * t;
                let gap = (pb - pa).length();
                assert!(
                    gap < 2e-4,
                    "{} ({i},{j}) vs {}: {gap} m apart ({pa} / {pb})",
                    ca.name,
                    cb.name
                );
                compared += 1;
            }
        }
    }
    assert!(compared > 300, "only {compared} points compared");
}

/// Analytic coverage of a sphere seen by `cam`: per pixel, the fraction of an n x n grid of
/// sub-pixel rays that hit it.
fn sphere_coverage(cam: &SpecCamera, centre: DVec3, radius: f64, n: usize) -> Vec<f64> {
    let mut cov = vec![0.0; (cam.width * cam.height) as usize];
    // Only pixels near the projected centre can see the sphere.
    let (pu, pv) = cam.project(centre).unwrap();
    let reach = 3.0 * cam.f * radius / (centre - cam.c).length() + 3.0;
    let range =
        |p: f64, n: u32| (p - reach).max(0.0) as usize..((p + reach) as usize + 1).min(n as usize);
    for j in range(pv, cam.height) {
        for i in range(pu, cam.width) {
            let mut hits = 0;
            for sj in 0..n {
                for si in 0..n {
                    let u = i as f64 + (si as f64 + 0.5) / n as f64;
                    let v = j as f64 + (sj as f64 + 0.5) / n as f64;
                    let Some(d) = cam.direction(u, v) else {
                        continue;
                    };
                    let oc = cam.c - centre;
                    let b = oc.dot(d);
                    let disc = b * b - (oc.length_squared() - radius * radius);
                    if disc >= 0.0 && -b - disc.sqrt() > 0.0 {
                        hits += 1;
                    }
                }
            }
            cov[j * cam.width as usize + i] = hits as f64 / (n * n) as f64;
        }
    }
    cov
}

fn centroid(w: usize, weights: &[f64]) -> (f64, f64, f64) {
    let (mut sx, mut sy, mut s) = (0.0, 0.0, 0.0);
    for (k, &wt) in weights.iter().enumerate() {
        let (i, j) = (k % w, k / w);
        sx += wt * (i as f64 + 0.5);
        sy += wt * (j as f64 + 0.5);
        s += wt;
    }
    (sx / s, sy / s, s)
}

#[test]
fn emissive_sphere_appears_where_the_spec_puts_it() {
    let dir = temp_dir("sphere");
    let centre = DVec3::new(0.25, -0.15, 1.6);
    let radius = 0.12;
    let scene = dir.join("sphere.toml");
    std::fs::write(
        &scene,
        format!(
            r#"
[[material]]
name = "glow"
type = "emissive"
emission = [1.0, 1.0, 1.0]

[[object]]
name = "ball"
shape = "sphere"
radius = {radius}
segments = 256
position = [{}, {}, {}]
material = "glow"
"#,
            centre.x, centre.y, centre.z
        ),
    )
    .unwrap();
    let out = dir.join("out");
    rigtrace_ok(&[
        "capture",
        "--scene",
        scene.to_str().unwrap(),
        "--rig",
        &data("small_rig.json"),
        "--out",
        out.to_str().unwrap(),
        "--spp",
        "64",
        "--cameras",
        "fish0,persp",
    ]);
    for cam in SpecCamera::all(&out.join("rig.json")) {
        let exr = Exr::read(&out.join(&cam.name).join("000000.exr"));
        let w = exr.width;
        // Colour: antialiased coverage; compare with the analytic area coverage.
        let lum: Vec<f64> = (0..w * exr.height)
            .map(|k| (exr.channel("R")[k] + exr.channel("G")[k] + exr.channel("B")[k]) / 3.0)
            .collect();
        let expected = sphere_coverage(&cam, centre, radius, 16);
        let (ex, ey, area) = centroid(w, &expected);
        assert!(area > 30.0, "{}: sphere too small ({area} px)", cam.name);
        let (mx, my, _) = centroid(w, &lum);
        let err = ((mx - ex).powi(2) + (my - ey).powi(2)).sqrt();
        assert!(
            err < 0.1,
            "{}: colour centroid ({mx},{my}) vs spec ({ex},{ey}): {err} px",
            cam.name
        );
        // Object ids: point-sampled at pixel centres; compare with centre-ray hits.
        let ids: Vec<f64> = exr
            .channel("objectId")
            .iter()
            .map(|&v| (v == 1.0) as u8 as f64)
            .collect();
        let centres = sphere_coverage(&cam, centre, radius, 1);
        let (ix, iy, _) = centroid(w, &ids);
        let (cx, cy, _) = centroid(w, &centres);
        let differ = ids.iter().zip(&centres).filter(|(a, b)| a != b).count();
        assert!(
            differ <= 2,
            "{}: {differ} pixels differ in the id pass",
            cam.name
        );
        let err = ((ix - cx).powi(2) + (iy - cy).powi(2)).sqrt();
        assert!(err < 0.1, "{}: id centroid off by {err} px", cam.name);
        // And the sphere's image is centred near the projection of its centre.
        let (pu, pv) = cam.project(centre).unwrap();
        assert!(((pu - ex).powi(2) + (pv - ey).powi(2)).sqrt() < 1.0);
    }
}

#[test]
fn output_is_identical_for_any_thread_count() {
    let a = capture_box_room(
        "threads1",
        &["--spp", "2", "--threads", "1", "--cameras", "fish0"],
    );
    let b = capture_box_room(
        "threads2",
        &["--spp", "2", "--threads", "2", "--cameras", "fish0"],
    );
    for f in ["fish0/000000.exr", "fish0/000000.png"] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(x == y, "{f} differs between 1 and 2 threads");
    }
}

/// A camera's files do not depend on which other cameras are rendered with it, nor in what
/// order (its random numbers are keyed by its name).
#[test]
fn a_camera_renders_the_same_in_any_selection() {
    let both = capture_box_room("select-both", &["--spp", "2", "--cameras", "fish0,fish1"]);
    let one = capture_box_room("select-one", &["--spp", "2", "--cameras", "fish1"]);
    for f in ["fish1/000000.exr", "fish1/000000.png"] {
        let (x, y) = (
            std::fs::read(both.join(f)).unwrap(),
            std::fs::read(one.join(f)).unwrap(),
        );
        assert!(x == y, "{f} differs between the two selections");
    }
}

#[test]
fn capture_writes_metadata_truth_and_documented_channels() {
    let out = capture_box_room(
        "files",
        &["--spp", "1", "--frame", "7", "--cameras", "persp,fish1"],
    );
    let rig: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("rig.json")).unwrap()).unwrap();
    let names: Vec<_> = rig["cameras"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["persp", "fish1"]);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["render"]["frames"], serde_json::json!([7]));
    assert!(
        truth["conventions"]["pixel_convention"]
            .as_str()
            .unwrap()
            .contains("i + 0.5")
    );
    let documented: Vec<String> = truth["passes"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|p| {
            p["channels"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_str().unwrap().to_owned())
        })
        .collect();
    let exr = Exr::read(&out.join("persp").join("000007.exr"));
    let mut present: Vec<String> = exr.names().iter().map(|s| s.to_string()).collect();
    present.sort();
    let mut documented_sorted = documented.clone();
    documented_sorted.sort();
    assert_eq!(present, documented_sorted);
    assert!(Path::new(&out.join("fish1").join("000007.png")).exists());
    let objects = truth["objects"].as_array().unwrap();
    assert_eq!(objects[1]["name"], "floor");
}
