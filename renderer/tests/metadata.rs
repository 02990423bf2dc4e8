//! The Jump stitch-metadata file (section 6 of `shared/spec/jump-ods-math.md`) and the built-in
//! rigs. Geometry expectations (optical axes, fields of view) come from an independent f64
//! re-implementation of spec sections 2 and 3 in this file, not from the crate's math.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use glam::DVec3;
use rigtrace_renderer::camera::Camera;
use rigtrace_renderer::metadata::RigMetadata;
use rigtrace_renderer::rigs;
use serde_json::{Value, json};

// ---------------------------------------------------------------------------------------------
// Independent reference: rotation (spec 2), distortion polynomial and its inverse (spec 3)
// ---------------------------------------------------------------------------------------------

type V3 = [f64; 3];
type M3 = [[f64; 3]; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn angle(a: V3, b: V3) -> f64 {
    (dot(a, b) / (norm(a) * norm(b))).clamp(-1.0, 1.0).acos()
}
fn mat_t_vec(m: &M3, v: V3) -> V3 {
    let mut out = [0.0; 3];
    for (i, row) in m.iter().enumerate() {
        for (j, o) in out.iter_mut().enumerate() {
            *o += row[j] * v[i];
        }
    }
    out
}

/// Rodrigues, spec section 2 (world -> camera).
fn ref_rotation(a: V3) -> M3 {
    let theta = norm(a);
    if theta == 0.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let n = [a[0] / theta, a[1] / theta, a[2] / theta];
    let (c, s) = (theta.cos(), theta.sin());
    let nx: M3 = [[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, e) in row.iter_mut().enumerate() {
            let id = if i == j { 1.0 } else { 0.0 };
            *e = c * id + (1.0 - c) * n[i] * n[j] + s * nx[i][j];
        }
    }
    r
}

/// World direction of the optical axis, `R^T (0, 0, 1)`.
fn optical_axis(cam: &Camera) -> V3 {
    mat_t_vec(&ref_rotation(cam.orientation().to_array()), [0.0, 0.0, 1.0])
}

/// Angle to the optical axis (fisheye: alpha) seen at pixel `(u, v)`: solves
/// `g(s) = s (1 + r0 s^2 + r1 s^4) = m` by bisection on `[0, min(first root of g', pi)]`.
fn ref_fisheye_alpha(cam: &Camera, u: f64, v: f64) -> f64 {
    let i = cam.intrinsics();
    let [r0, r1] = i.radial_distortion;
    let [u0, v0] = i.principal_point;
    let f = i.focal_length;
    let m = ((u - u0) / f).hypot((v - v0) / f);
    let g = |s: f64| s * (1.0 + r0 * s * s + r1 * s.powi(4));
    let gp = |s: f64| 1.0 + 3.0 * r0 * s * s + 5.0 * r1 * s.powi(4);
    let mut s_max = PI;
    let mut s = 0.0;
    while s < PI {
        if gp(s) <= 0.0 {
            s_max = s;
            break;
        }
        s += 1e-4;
    }
    assert!(g(s_max) > m, "pixel ({u}, {v}) is outside the valid domain");
    let (mut lo, mut hi) = (0.0, s_max);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if g(mid) < m {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

// ---------------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------------

const TOP_FIELDS: [&str; 17] = [
    "major_version_number",
    "minor_version_number",
    "interpupillary_distance_in_meters",
    "rig_type",
    "rig_id",
    "missing_bottom_coverage_in_degrees",
    "missing_top_coverage_in_degrees",
    "missing_bottom_depth_coverage_in_degrees",
    "missing_top_depth_coverage_in_degrees",
    "mono_top_coverage_in_degrees",
    "mono_bottom_coverage_in_degrees",
    "partial_stereo_top_coverage_in_degrees",
    "partial_stereo_bottom_coverage_in_degrees",
    "minimum_encodable_depth_in_meters",
    "distortion_delta_in_meters",
    "frames_per_second",
    "cameras",
];

const CAMERA_FIELDS: [&str; 8] = [
    "name",
    "position",
    "orientation",
    "projection_type",
    "image_size",
    "principal_point",
    "radial_distortion",
    "focal_length",
];

const FILE: &str = "test-rig.json";

/// A small valid v1.1 metadata file: three cameras on a 0.14 m ring, the last a perspective one.
fn valid() -> Value {
    let cam = |name: &str, yaw: f64, proj: &str| {
        json!({
            "name": name,
            "position": [0.14 * yaw.sin(), 0.0, 0.14 * yaw.cos()],
            "orientation": [0.0, -yaw, 0.0],
            "projection_type": proj,
            "image_size": [640, 480],
            "principal_point": [321.5, 238.25],
            "radial_distortion": [-0.02, 0.001],
            "focal_length": 300.0
        })
    };
    json!({
        "major_version_number": 1,
        "minor_version_number": 1,
        "interpupillary_distance_in_meters": 0.064,
        "rig_type": "Odyssey",
        "rig_id": "test-rig",
        "missing_bottom_coverage_in_degrees": 20.0,
        "missing_top_coverage_in_degrees": 20.0,
        "missing_bottom_depth_coverage_in_degrees": 40.0,
        "missing_top_depth_coverage_in_degrees": 40.0,
        "mono_top_coverage_in_degrees": 10.0,
        "mono_bottom_coverage_in_degrees": 10.0,
        "partial_stereo_top_coverage_in_degrees": 15.0,
        "partial_stereo_bottom_coverage_in_degrees": 15.0,
        "minimum_encodable_depth_in_meters": 0.3,
        "distortion_delta_in_meters": 0.136,
        "frames_per_second": 30.0,
        "cameras": [
            cam("cam_a", 0.0, "fisheye"),
            cam("cam_b", 2.0 * PI / 3.0, "fisheye"),
            cam("cam_c", -2.0 * PI / 3.0, "perspective"),
        ]
    })
}

fn parse(v: &Value) -> rigtrace_renderer::Result<RigMetadata> {
    RigMetadata::from_json_str(&v.to_string(), Path::new(FILE))
}

fn camera_mut(v: &mut Value, i: usize) -> &mut serde_json::Map<String, Value> {
    v["cameras"][i].as_object_mut().unwrap()
}

/// Parses `text`, expects an error, checks that its message names the file and contains every
/// one of `needles`, and returns the message.
fn expect_error_text(text: &str, needles: &[&str]) -> String {
    let msg = match RigMetadata::from_json_str(text, Path::new(FILE)) {
        Ok(_) => panic!("accepted a bad file (expected an error about {needles:?}):\n{text}"),
        Err(e) => e.to_string(),
    };
    assert!(msg.contains(FILE), "error does not name the file: {msg}");
    for n in needles {
        assert!(msg.contains(n), "error does not mention {n:?}: {msg}");
    }
    msg
}

fn expect_error(v: &Value, needles: &[&str]) -> String {
    expect_error_text(&v.to_string(), needles)
}

fn tmp(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("metadata-test-{name}.json"))
}

fn bits3(v: DVec3) -> [u64; 3] {
    v.to_array().map(f64::to_bits)
}
fn bits2(v: [f64; 2]) -> [u64; 2] {
    v.map(f64::to_bits)
}

/// Every field of the two files is identical, floats bit for bit.
fn assert_identical(a: &RigMetadata, b: &RigMetadata) {
    assert_eq!(a.minor_version(), b.minor_version());
    assert_eq!(a.ipd().to_bits(), b.ipd().to_bits());
    assert_eq!(a.rig_type(), b.rig_type());
    assert_eq!(a.rig_id(), b.rig_id());
    let (ca, cb) = (a.coverage(), b.coverage());
    for (x, y) in [
        (ca.missing_bottom, cb.missing_bottom),
        (ca.missing_top, cb.missing_top),
        (ca.missing_bottom_depth, cb.missing_bottom_depth),
        (ca.missing_top_depth, cb.missing_top_depth),
        (ca.mono_top, cb.mono_top),
        (ca.mono_bottom, cb.mono_bottom),
        (ca.partial_stereo_top, cb.partial_stereo_top),
        (ca.partial_stereo_bottom, cb.partial_stereo_bottom),
    ] {
        assert_eq!(x.to_bits(), y.to_bits());
    }
    assert_eq!(
        a.minimum_encodable_depth().to_bits(),
        b.minimum_encodable_depth().to_bits()
    );
    assert_eq!(
        a.distortion_delta().to_bits(),
        b.distortion_delta().to_bits()
    );
    assert_eq!(
        a.frames_per_second().to_bits(),
        b.frames_per_second().to_bits()
    );
    assert_eq!(a.extra_fields(), b.extra_fields());
    assert_eq!(a.cameras().len(), b.cameras().len());
    for (x, y) in a.cameras().iter().zip(b.cameras()) {
        assert_eq!(x.name(), y.name());
        assert_eq!(x.projection().name(), y.projection().name());
        assert_eq!(bits3(x.position()), bits3(y.position()), "{}", x.name());
        assert_eq!(
            bits3(x.orientation()),
            bits3(y.orientation()),
            "{}",
            x.name()
        );
        let (i, j) = (x.intrinsics(), y.intrinsics());
        assert_eq!(i.image_size, j.image_size);
        assert_eq!(i.focal_length.to_bits(), j.focal_length.to_bits());
        assert_eq!(bits2(i.principal_point), bits2(j.principal_point));
        assert_eq!(bits2(i.radial_distortion), bits2(j.radial_distortion));
    }
}

/// Every value of `m` is, bit for bit, the number in the JSON `v` (parsed independently here).
fn assert_matches_json(m: &RigMetadata, v: &Value) {
    let num = |x: &Value| x.as_f64().unwrap().to_bits();
    let arr = |x: &Value| -> Vec<u64> { x.as_array().unwrap().iter().map(num).collect() };
    assert_eq!(v["major_version_number"], json!(1));
    assert_eq!(json!(m.minor_version()), v["minor_version_number"]);
    assert_eq!(
        m.ipd().to_bits(),
        num(&v["interpupillary_distance_in_meters"])
    );
    assert_eq!(m.rig_type(), v["rig_type"].as_str().unwrap());
    assert_eq!(m.rig_id(), v["rig_id"].as_str().unwrap());
    let c = m.coverage();
    for (got, field) in [
        (c.missing_bottom, "missing_bottom_coverage_in_degrees"),
        (c.missing_top, "missing_top_coverage_in_degrees"),
        (
            c.missing_bottom_depth,
            "missing_bottom_depth_coverage_in_degrees",
        ),
        (c.missing_top_depth, "missing_top_depth_coverage_in_degrees"),
        (c.mono_top, "mono_top_coverage_in_degrees"),
        (c.mono_bottom, "mono_bottom_coverage_in_degrees"),
        (
            c.partial_stereo_top,
            "partial_stereo_top_coverage_in_degrees",
        ),
        (
            c.partial_stereo_bottom,
            "partial_stereo_bottom_coverage_in_degrees",
        ),
        (
            m.minimum_encodable_depth(),
            "minimum_encodable_depth_in_meters",
        ),
        (m.distortion_delta(), "distortion_delta_in_meters"),
        (m.frames_per_second(), "frames_per_second"),
    ] {
        assert_eq!(got.to_bits(), num(&v[field]), "{field}");
    }
    let cams = v["cameras"].as_array().unwrap();
    assert_eq!(m.cameras().len(), cams.len());
    for (cam, cv) in m.cameras().iter().zip(cams) {
        let i = cam.intrinsics();
        assert_eq!(cam.name(), cv["name"].as_str().unwrap());
        assert_eq!(
            cam.projection().name(),
            cv["projection_type"].as_str().unwrap()
        );
        assert_eq!(bits3(cam.position()).to_vec(), arr(&cv["position"]));
        assert_eq!(bits3(cam.orientation()).to_vec(), arr(&cv["orientation"]));
        assert_eq!(json!(i.image_size), cv["image_size"]);
        assert_eq!(
            bits2(i.principal_point).to_vec(),
            arr(&cv["principal_point"])
        );
        assert_eq!(
            bits2(i.radial_distortion).to_vec(),
            arr(&cv["radial_distortion"])
        );
        assert_eq!(i.focal_length.to_bits(), num(&cv["focal_length"]));
    }
}

// ---------------------------------------------------------------------------------------------
// Built-in rigs
// ---------------------------------------------------------------------------------------------

#[test]
fn built_in_rigs_load_and_match_their_files() {
    let names: Vec<_> = rigs::BUILT_IN.iter().map(|(n, _)| *n).collect();
    assert!(
        names.contains(&"odyssey") && names.contains(&"halo"),
        "{names:?}"
    );
    for (name, text) in rigs::BUILT_IN {
        let rig = rigs::built_in(name).unwrap_or_else(|| panic!("{name} missing"));
        let source: Value = serde_json::from_str(text).unwrap();
        assert_matches_json(&rig, &source);
        // The shipped file itself has every spec field.
        for f in TOP_FIELDS {
            assert!(source.get(f).is_some(), "{name}: {f} missing from the file");
        }
        for cam in source["cameras"].as_array().unwrap() {
            for f in CAMERA_FIELDS {
                assert!(cam.get(f).is_some(), "{name}: camera field {f} missing");
            }
        }
        assert_eq!(source["major_version_number"], json!(1));
        assert_eq!(source["minor_version_number"], json!(1));
        let loaded = rigs::load(name).unwrap();
        assert_identical(&rig, &loaded);
    }
    assert!(rigs::built_in("no-such-rig").is_none());
}

/// Checks a 16-camera horizontal ring of outward-looking fisheyes with overlapping views.
fn check_ring(rig_name: &str, cams: &[Camera]) {
    assert_eq!(cams.len(), 16, "{rig_name}");
    let mut by_azimuth: Vec<(f64, &Camera)> = Vec::new();
    for cam in cams {
        let what = format!("{rig_name} {}", cam.name());
        assert_eq!(cam.projection().name(), "fisheye", "{what}");
        assert_eq!(cam.intrinsics().image_size, [1920, 1440], "{what}");
        let p = cam.position().to_array();
        let radius = p[0].hypot(p[2]);
        assert!(
            (radius - 0.14).abs() <= 1e-3,
            "{what}: ring radius {radius}"
        );
        assert!(p[1].abs() <= 1e-3, "{what}: y = {}", p[1]);
        // Looking outward: the optical axis is along the radial direction of the position.
        let axis = optical_axis(cam);
        let radial = [p[0] / radius, 0.0, p[2] / radius];
        let off = angle(axis, radial).to_degrees();
        assert!(
            off <= 1.0,
            "{what}: axis {axis:?} is {off} deg off radial {radial:?}"
        );
        by_azimuth.push((p[0].atan2(p[2]), cam));
    }
    by_azimuth.sort_by(|a, b| a.0.total_cmp(&b.0));
    for k in 0..16 {
        let (az, cam) = by_azimuth[k];
        let (az_next, next) = by_azimuth[(k + 1) % 16];
        let step = (az_next - az).rem_euclid(2.0 * PI).to_degrees();
        assert!(
            (step - 22.5).abs() <= 1.0,
            "{rig_name}: {} -> {}: {step} deg",
            cam.name(),
            next.name()
        );
        let spacing = angle(optical_axis(cam), optical_axis(next)).to_degrees();
        assert!(
            (spacing - 22.5).abs() <= 1.0,
            "{rig_name}: axes {spacing} deg apart"
        );
        // Horizontal field of view from the model: the rays through the middle row's left and
        // right edge pixel centres.
        let (w, h) = cam.size();
        let v = (h / 2) as f64 + 0.5;
        let left = ref_fisheye_alpha(cam, 0.5, v);
        let right = ref_fisheye_alpha(cam, w as f64 - 0.5, v);
        let fov = (left + right).to_degrees();
        let overlap = fov - spacing.max(22.5);
        assert!(
            overlap >= fov / 3.0,
            "{rig_name} {}: FOV {fov} deg, neighbour overlap {overlap} deg",
            cam.name()
        );
        // The crate's rays through those pixels make the same angles with the optical axis.
        let axis = optical_axis(cam);
        for (i, want) in [(0, left), (w - 1, right)] {
            let ray = cam.pixel_center_ray(i, h / 2).expect("edge pixel is valid");
            let got = angle(ray.direction.to_array(), axis);
            assert!(
                (got - want).abs() <= 1e-9,
                "{}: edge pixel {i}: {got} vs {want}",
                cam.name()
            );
        }
    }
}

fn check_common_calibration(rig: &RigMetadata) {
    let name = rig.rig_type();
    assert_eq!(rig.ipd(), 0.064, "{name}");
    let r: f64 = 0.14;
    let want = (r * r - (0.064f64 / 2.0).powi(2)).sqrt();
    assert!(
        (rig.distortion_delta() - want).abs() <= 1e-9,
        "{name}: {}",
        rig.distortion_delta()
    );
    for cam in rig.cameras() {
        let i = cam.intrinsics();
        let [r0, r1] = i.radial_distortion;
        assert!(r0 != 0.0 && r0.abs() < 0.1, "{}: r0 = {r0}", cam.name());
        assert!(r1 != 0.0 && r1.abs() < 0.01, "{}: r1 = {r1}", cam.name());
        let (w, h) = cam.size();
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let [u0, v0] = i.principal_point;
        let off = (u0 - cx).hypot(v0 - cy);
        assert!(
            off < 10.0,
            "{}: principal point {off} px from the centre",
            cam.name()
        );
        assert!(
            u0 != cx && v0 != cy,
            "{}: principal point exactly central",
            cam.name()
        );
        assert!(i.focal_length > 0.0);
    }
    // Coverage bands do not overlap (spec 6): bottom bands + top bands <= 180.
    let c = rig.coverage();
    let bottom = c.missing_bottom + c.mono_bottom + c.partial_stereo_bottom;
    let top = c.missing_top + c.mono_top + c.partial_stereo_top;
    assert!(bottom + top <= 180.0, "{name}: {bottom} + {top}");
    assert_eq!(rig.minor_version(), 1);
}

#[test]
fn odyssey_layout() {
    let rig = rigs::built_in("odyssey").unwrap();
    assert_eq!(rig.rig_type(), "Odyssey");
    assert_eq!(rig.cameras().len(), 16);
    check_ring("odyssey", rig.cameras());
    check_common_calibration(&rig);
    let c = rig.coverage();
    assert!(c.missing_top > 0.0 && c.missing_bottom > 0.0, "{c:?}");
}

#[test]
fn halo_layout() {
    let rig = rigs::built_in("halo").unwrap();
    assert_eq!(rig.rig_type(), "Halo");
    assert_eq!(rig.cameras().len(), 17);
    check_ring("halo", &rig.cameras()[..16]);
    check_common_calibration(&rig);
    let top = &rig.cameras()[16];
    assert_eq!(top.projection().name(), "fisheye");
    let up = [0.0, -1.0, 0.0]; // +y is down
    let off = angle(optical_axis(top), up).to_degrees();
    assert!(
        off <= 1.0,
        "{}: optical axis {off} deg from straight up",
        top.name()
    );
    assert!(top.position().y < 0.0, "the top camera sits above the ring");
    let c = rig.coverage();
    assert_eq!(c.missing_top, 0.0, "halo sees the zenith");
    assert!(c.missing_bottom > 0.0);
}

#[test]
fn rig_lookup_by_name_or_file() {
    let path = tmp("lookup");
    rigs::built_in("halo").unwrap().write(&path).unwrap();
    let from_file = rigs::load(path.to_str().unwrap()).unwrap();
    assert_identical(&from_file, &rigs::built_in("halo").unwrap());
    let err = rigs::load("no-such-rig-or-file").map(|_| ()).unwrap_err();
    assert!(err.to_string().contains("no-such-rig-or-file"), "{err}");
    let missing = tmp("does-not-exist");
    let err = RigMetadata::read(&missing).map(|_| ()).unwrap_err();
    assert!(err.to_string().contains(missing.to_str().unwrap()), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Round trips
// ---------------------------------------------------------------------------------------------

#[test]
fn built_in_rigs_round_trip_bit_for_bit() {
    for (name, _) in rigs::BUILT_IN {
        let rig = rigs::built_in(name).unwrap();
        let text1 = rig.to_json_string();
        let again = RigMetadata::from_json_str(&text1, Path::new("first-write.json")).unwrap();
        assert_identical(&rig, &again);
        let text2 = again.to_json_string();
        assert_eq!(text1, text2, "{name}: second write differs");
        // Through files too.
        let path = tmp(&format!("round-trip-{name}"));
        rig.write(&path).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text1);
        let read = RigMetadata::read(&path).unwrap();
        assert_identical(&rig, &read);
        assert_eq!(read.to_json_string(), text1);
        // The output is JSON with every spec field, in the spec's order.
        let out: Value = serde_json::from_str(&text1).unwrap();
        let keys: Vec<_> = out.as_object().unwrap().keys().cloned().collect();
        assert_eq!(keys, TOP_FIELDS, "{name}: top-level fields");
        for cam in out["cameras"].as_array().unwrap() {
            let keys: Vec<_> = cam.as_object().unwrap().keys().cloned().collect();
            assert_eq!(keys, CAMERA_FIELDS, "{name}: camera fields");
        }
        assert_matches_json(&read, &out);
    }
}

/// A hand-written file with floats that a lossy writer or reader would change.
const AWKWARD: &str = r#"{
  "major_version_number": 1,
  "minor_version_number": 1,
  "interpupillary_distance_in_meters": 1e-300,
  "rig_type": "Halo",
  "rig_id": "awkward \"quoted\" \u00e9",
  "missing_bottom_coverage_in_degrees": 0.30000000000000004,
  "missing_top_coverage_in_degrees": 0.1,
  "missing_bottom_depth_coverage_in_degrees": 123.456789012345678,
  "missing_top_depth_coverage_in_degrees": 0,
  "mono_top_coverage_in_degrees": 1e-7,
  "mono_bottom_coverage_in_degrees": 2.5e-320,
  "partial_stereo_top_coverage_in_degrees": 33.333333333333336,
  "partial_stereo_bottom_coverage_in_degrees": 1E1,
  "minimum_encodable_depth_in_meters": 5e-324,
  "distortion_delta_in_meters": 0.13629380029920657,
  "frames_per_second": 29.97002997002997,
  "cameras": [
    {
      "name": "c0",
      "position": [1e-300, -0.0, 123456.789012345678],
      "orientation": [0.30000000000000004, -2.2250738585072014e-308, 3.141592653589793],
      "projection_type": "fisheye",
      "image_size": [1920, 1440],
      "principal_point": [959.9999999999999, 720.0000000000001],
      "radial_distortion": [-1.0000000000000002e-2, 4.9406564584124654e-324],
      "focal_length": 123456.789012345678
    },
    {
      "name": "c1",
      "position": [-0.0, 0, 1e22],
      "orientation": [0, 0, 0],
      "projection_type": "perspective",
      "image_size": [1, 268435456],
      "principal_point": [-0.0, 1e-15],
      "radial_distortion": [0.1, 0.2],
      "focal_length": 1.7976931348623157e308
    }
  ]
}"#;

#[test]
fn awkward_floats_are_read_exactly_and_round_trip_bit_for_bit() {
    let rig = RigMetadata::from_json_str(AWKWARD, Path::new("awkward.json")).unwrap();
    // Read exactly: each value is the correctly rounded double of its literal (Rust's own
    // parser, independent of serde_json).
    let lit = |s: &str| s.parse::<f64>().unwrap().to_bits();
    assert_eq!(0.1 + 0.2, f64::from_bits(lit("0.30000000000000004")));
    let c = rig.coverage();
    for (got, text) in [
        (rig.ipd(), "1e-300"),
        (c.missing_bottom, "0.30000000000000004"),
        (c.missing_top, "0.1"),
        (c.missing_bottom_depth, "123.456789012345678"),
        (c.missing_top_depth, "0"),
        (c.mono_top, "1e-7"),
        (c.mono_bottom, "2.5e-320"),
        (c.partial_stereo_top, "33.333333333333336"),
        (c.partial_stereo_bottom, "1E1"),
        (rig.minimum_encodable_depth(), "5e-324"),
        (rig.distortion_delta(), "0.13629380029920657"),
        (rig.frames_per_second(), "29.97002997002997"),
    ] {
        assert_eq!(got.to_bits(), lit(text), "{text}: read {got:e}");
    }
    assert_eq!(rig.rig_id(), "awkward \"quoted\" \u{e9}");
    let [c0, c1] = rig.cameras() else {
        panic!("two cameras")
    };
    let lits = |xs: &[&str]| -> Vec<u64> { xs.iter().map(|s| lit(s)).collect() };
    assert_eq!(
        bits3(c0.position()).to_vec(),
        lits(&["1e-300", "-0.0", "123456.789012345678"])
    );
    assert_eq!(
        bits3(c0.orientation()).to_vec(),
        lits(&[
            "0.30000000000000004",
            "-2.2250738585072014e-308",
            "3.141592653589793"
        ])
    );
    let i0 = c0.intrinsics();
    assert_eq!(
        bits2(i0.principal_point).to_vec(),
        lits(&["959.9999999999999", "720.0000000000001"])
    );
    assert_eq!(
        bits2(i0.radial_distortion).to_vec(),
        lits(&["-1.0000000000000002e-2", "4.9406564584124654e-324"])
    );
    assert_eq!(i0.focal_length.to_bits(), lit("123456.789012345678"));
    assert_eq!(bits3(c1.position()).to_vec(), lits(&["-0.0", "0", "1e22"]));
    assert_eq!(
        c1.position().x.to_bits(),
        (-0.0f64).to_bits(),
        "sign of -0.0 kept"
    );
    assert_eq!(c1.intrinsics().image_size, [1, 1 << 28]);
    assert_eq!(
        bits2(c1.intrinsics().principal_point).to_vec(),
        lits(&["-0.0", "1e-15"])
    );
    assert_eq!(c1.intrinsics().focal_length, f64::MAX);

    // Round trip: write, read, write.
    let text1 = rig.to_json_string();
    let again = RigMetadata::from_json_str(&text1, Path::new("awkward-1.json")).unwrap();
    assert_identical(&rig, &again);
    let text2 = again.to_json_string();
    assert_eq!(text1, text2);
    let path = tmp("awkward");
    again.write(&path).unwrap();
    let read = RigMetadata::read(&path).unwrap();
    assert_identical(&rig, &read);
    assert_eq!(read.to_json_string(), text1);
}

#[test]
fn unknown_extra_fields_are_accepted_and_kept() {
    let mut v = valid();
    v["x_vendor_calibration"] = json!({"date": "2016-05-01", "residuals": [0.1, 0.25, 3]});
    v["comment"] = json!("a field of a future minor version");
    v["minor_version_number"] = json!(7);
    camera_mut(&mut v, 1).insert("serial_number".into(), json!("SN-0042"));
    camera_mut(&mut v, 1).insert("exposure_offset".into(), json!(-0.5));
    let rig = parse(&v).unwrap();
    assert_eq!(rig.minor_version(), 7);
    let extra = rig.extra_fields();
    assert_eq!(extra.len(), 2, "{extra:?}");
    assert_eq!(extra["x_vendor_calibration"], v["x_vendor_calibration"]);
    assert_eq!(extra["comment"], v["comment"]);
    for out in [
        rig.to_json(),
        serde_json::from_str::<Value>(&rig.to_json_string()).unwrap(),
    ] {
        assert_eq!(out["x_vendor_calibration"], v["x_vendor_calibration"]);
        assert_eq!(out["comment"], v["comment"]);
        assert_eq!(out["minor_version_number"], json!(7));
        let cams = out["cameras"].as_array().unwrap();
        assert_eq!(cams[1]["serial_number"], json!("SN-0042"));
        assert_eq!(cams[1]["exposure_offset"], json!(-0.5));
        for k in [0, 2] {
            assert!(
                cams[k].get("serial_number").is_none(),
                "camera {k} got camera 1's field"
            );
        }
    }
    // Kept through a second round trip as well.
    let again = RigMetadata::from_json_str(&rig.to_json_string(), Path::new("x.json")).unwrap();
    assert_identical(&rig, &again);
    assert_eq!(again.to_json_string(), rig.to_json_string());
}

// ---------------------------------------------------------------------------------------------
// Bad files
// ---------------------------------------------------------------------------------------------

#[test]
fn the_test_file_is_valid() {
    let rig = parse(&valid()).unwrap();
    assert_eq!(rig.cameras().len(), 3);
    assert_matches_json(&rig, &valid());
}

#[test]
fn missing_fields_are_named() {
    for field in TOP_FIELDS {
        let mut v = valid();
        v.as_object_mut().unwrap().remove(field);
        expect_error(&v, &[field]);
    }
    for field in CAMERA_FIELDS {
        let mut v = valid();
        camera_mut(&mut v, 2).remove(field);
        let msg = expect_error(&v, &[field, "camera 2"]);
        if field != "name" {
            assert!(msg.contains("cam_c"), "camera name not in: {msg}");
        }
    }
    // The example of the brief, spelled out.
    let mut v = valid();
    camera_mut(&mut v, 2).remove("focal_length");
    let msg = expect_error(&v, &["focal_length", "camera 2", "cam_c"]);
    assert!(
        !msg.contains("camera 0") && !msg.contains("camera 1"),
        "{msg}"
    );
}

/// A change to the valid test file.
type Mutation = Box<dyn Fn(&mut Value)>;

#[test]
fn wrong_types_are_named() {
    let cases: Vec<(Mutation, Vec<&str>)> = vec![
        (
            Box::new(|v| v["interpupillary_distance_in_meters"] = json!("0.064")),
            vec!["interpupillary_distance_in_meters"],
        ),
        (Box::new(|v| v["rig_type"] = json!(5)), vec!["rig_type"]),
        (Box::new(|v| v["rig_id"] = json!(null)), vec!["rig_id"]),
        (
            Box::new(|v| v["major_version_number"] = json!("1")),
            vec!["major_version_number"],
        ),
        (
            Box::new(|v| v["minor_version_number"] = json!(1.5)),
            vec!["minor_version_number"],
        ),
        (
            Box::new(|v| v["frames_per_second"] = json!(true)),
            vec!["frames_per_second"],
        ),
        (
            Box::new(|v| v["mono_top_coverage_in_degrees"] = json!([10.0])),
            vec!["mono_top_coverage_in_degrees"],
        ),
        (Box::new(|v| v["cameras"] = json!({})), vec!["cameras"]),
        (
            Box::new(|v| v["cameras"][1] = json!("not a camera")),
            vec!["camera 1"],
        ),
        (
            Box::new(|v| v["cameras"][1]["position"] = json!("0, 0, 0")),
            vec!["camera 1", "cam_b", "position"],
        ),
        (
            Box::new(|v| v["cameras"][1]["position"] = json!([0.0, "x", 0.0])),
            vec!["camera 1", "cam_b", "position"],
        ),
        (
            Box::new(|v| v["cameras"][1]["orientation"] = json!([0.0, 0.0])),
            vec!["camera 1", "cam_b", "orientation"],
        ),
        (
            Box::new(|v| v["cameras"][0]["image_size"] = json!([640.5, 480])),
            vec!["camera 0", "cam_a", "image_size"],
        ),
        (
            Box::new(|v| v["cameras"][0]["image_size"] = json!("640x480")),
            vec!["camera 0", "cam_a", "image_size"],
        ),
        (
            Box::new(|v| v["cameras"][2]["focal_length"] = json!("300")),
            vec!["camera 2", "cam_c", "focal_length"],
        ),
        (
            Box::new(|v| v["cameras"][2]["radial_distortion"] = json!([0.1])),
            vec!["camera 2", "cam_c", "radial_distortion"],
        ),
        (
            Box::new(|v| v["cameras"][2]["principal_point"] = json!(null)),
            vec!["camera 2", "cam_c", "principal_point"],
        ),
        (
            Box::new(|v| v["cameras"][1]["name"] = json!(7)),
            vec!["camera 1", "name"],
        ),
        (
            Box::new(|v| v["cameras"][1]["projection_type"] = json!(3)),
            vec!["camera 1", "cam_b", "projection_type"],
        ),
    ];
    for (mutate, needles) in cases {
        let mut v = valid();
        mutate(&mut v);
        expect_error(&v, &needles);
    }
}

/// `valid()` as text with the value of one field replaced by raw JSON text.
fn with_raw(field_sentinel: f64, raw: &str, mutate: impl Fn(&mut Value, Value)) -> String {
    let mut v = valid();
    mutate(&mut v, json!(field_sentinel));
    let text = v.to_string();
    let sentinel = field_sentinel.to_string();
    assert_eq!(
        text.matches(&sentinel).count(),
        1,
        "sentinel {sentinel} not unique"
    );
    text.replace(&sentinel, raw)
}

#[test]
fn non_finite_numbers_are_rejected() {
    // JSON has no NaN or infinity literals; 1e400 overflows f64 to infinity.
    for raw in ["1e400", "-1e400"] {
        let text = with_raw(0.987654321, raw, |v, x| {
            v["interpupillary_distance_in_meters"] = x
        });
        expect_error_text(&text, &[]);
        let text = with_raw(0.987654321, raw, |v, x| v["cameras"][2]["focal_length"] = x);
        expect_error_text(&text, &[]);
        let text = with_raw(0.987654321, raw, |v, x| v["cameras"][1]["position"][1] = x);
        expect_error_text(&text, &[]);
    }
    // NaN is not JSON at all.
    let text = valid().to_string().replace("0.064", "NaN");
    expect_error_text(&text, &[]);
}

/// Spec 6: a non-finite number is rejected "with an error that names the field (and the
/// camera, by index and name)". serde_json refuses 1e400 while parsing ("number out of range")
/// and the reader passes that message on, which names only the line and column.
#[test]
fn non_finite_numbers_are_rejected_naming_the_field() {
    let text = with_raw(0.987654321, "1e400", |v, x| {
        v["interpupillary_distance_in_meters"] = x
    });
    expect_error_text(&text, &["interpupillary_distance_in_meters"]);
    let text = with_raw(0.987654321, "1e400", |v, x| {
        v["cameras"][2]["focal_length"] = x
    });
    expect_error_text(&text, &["focal_length", "camera 2", "cam_c"]);
    let text = with_raw(0.987654321, "-1e400", |v, x| {
        v["cameras"][1]["position"][1] = x
    });
    expect_error_text(&text, &["position", "camera 1", "cam_b"]);
}

#[test]
fn unknown_projection_type_is_named() {
    let mut v = valid();
    v["cameras"][1]["projection_type"] = json!("equirectangular");
    expect_error(
        &v,
        &["projection_type", "equirectangular", "camera 1", "cam_b"],
    );
    // Names are case-sensitive, as in the spec.
    v["cameras"][1]["projection_type"] = json!("Fisheye");
    expect_error(&v, &["projection_type", "Fisheye"]);
}

#[test]
fn non_positive_focal_length_is_named() {
    for f in [json!(0.0), json!(-300.0), json!(0), json!(-1e-300)] {
        let mut v = valid();
        v["cameras"][1]["focal_length"] = f;
        expect_error(&v, &["focal_length", "camera 1", "cam_b"]);
    }
    // The smallest positive focal length is fine.
    let mut v = valid();
    v["cameras"][1]["focal_length"] = json!(5e-324);
    parse(&v).unwrap();
}

#[test]
fn non_positive_image_size_is_named() {
    for size in [
        json!([0, 480]),
        json!([640, 0]),
        json!([0, 0]),
        json!([-640, 480]),
    ] {
        let mut v = valid();
        v["cameras"][2]["image_size"] = size.clone();
        expect_error(&v, &["image_size", "camera 2", "cam_c"]);
    }
    let mut v = valid();
    v["cameras"][2]["image_size"] = json!([1, 1]);
    parse(&v).unwrap();
}

#[test]
fn overlapping_coverage_bands_are_rejected() {
    let zero_bands = |v: &mut Value| {
        for f in [
            "missing_bottom_coverage_in_degrees",
            "missing_top_coverage_in_degrees",
            "mono_top_coverage_in_degrees",
            "mono_bottom_coverage_in_degrees",
            "partial_stereo_top_coverage_in_degrees",
            "partial_stereo_bottom_coverage_in_degrees",
        ] {
            v[f] = json!(0.0);
        }
    };
    // (field, value) sets; the first two sum to more than 180 degrees, the others to at most.
    let overlapping: [&[(&str, f64)]; 3] = [
        &[
            ("missing_bottom_coverage_in_degrees", 100.0),
            ("missing_top_coverage_in_degrees", 81.0),
        ],
        &[
            ("mono_bottom_coverage_in_degrees", 60.0),
            ("partial_stereo_bottom_coverage_in_degrees", 30.0),
            ("missing_top_coverage_in_degrees", 45.0),
            ("mono_top_coverage_in_degrees", 30.0),
            ("partial_stereo_top_coverage_in_degrees", 16.0),
        ],
        &[
            ("partial_stereo_bottom_coverage_in_degrees", 90.0),
            ("partial_stereo_top_coverage_in_degrees", 90.5),
        ],
    ];
    for bands in overlapping {
        let mut v = valid();
        zero_bands(&mut v);
        for (f, x) in bands {
            v[*f] = json!(x);
        }
        expect_error(&v, &["coverage", "overlap"]);
    }
    let fine: [&[(&str, f64)]; 2] = [
        &[
            ("missing_bottom_coverage_in_degrees", 60.0),
            ("mono_bottom_coverage_in_degrees", 60.0),
            ("missing_top_coverage_in_degrees", 60.0),
        ],
        &[
            ("partial_stereo_bottom_coverage_in_degrees", 90.0),
            ("partial_stereo_top_coverage_in_degrees", 90.0),
        ],
    ];
    for bands in fine {
        let mut v = valid();
        zero_bands(&mut v);
        for (f, x) in bands {
            v[*f] = json!(x);
        }
        parse(&v).unwrap_or_else(|e| panic!("bands summing to 180 rejected: {e}"));
    }
}

#[test]
fn other_major_versions_are_rejected() {
    for major in [json!(2), json!(0), json!(10)] {
        let mut v = valid();
        v["major_version_number"] = major.clone();
        expect_error(&v, &["major_version_number", &major.to_string()]);
    }
    // Minor versions are accepted (they only add fields).
    let mut v = valid();
    v["minor_version_number"] = json!(0);
    assert_eq!(parse(&v).unwrap().minor_version(), 0);
}

#[test]
fn unparseable_files_name_the_file() {
    expect_error_text("{ \"major_version_number\": 1, ", &[]);
    expect_error_text("[1, 2, 3]", &[]);
    expect_error_text("", &[]);
}
