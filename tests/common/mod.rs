//! Helpers for the end-to-end tests: running the binary, reading its EXRs, and an
//! independent implementation of the spec's camera formulas (shared/spec/jump-ods-math.md
//! sections 2 and 3), written from the spec and not from the renderer's code.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use glam::{DMat3, DVec3};
use serde_json::Value;

/// Runs `rigtrace` with `args`; returns its output (whatever the exit status).
pub fn rigtrace(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rigtrace"))
        .args(args)
        .output()
        .expect("run rigtrace")
}

/// Runs `rigtrace` and panics with its stderr unless it succeeds.
pub fn rigtrace_ok(args: &[&str]) -> Output {
    let out = rigtrace(args);
    assert!(
        out.status.success(),
        "rigtrace {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A fresh empty directory under the system temp dir, removed when dropped unless the
/// test is failing (a panicking test keeps its files for a look; the panic message
/// names nothing else, so the path is printed).
pub fn temp_dir(name: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("rigtrace-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    TempDir(dir)
}

/// A test's scratch directory (see [`temp_dir`]); derefs to its path.
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept the failing test's files in {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Path of a file in tests/data.
pub fn data(name: &str) -> String {
    format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// The channels of an EXR file by name.
pub struct Exr {
    pub width: usize,
    pub height: usize,
    /// The layer's compression as the exr crate names it (ZIP16, PIZ, RLE, Uncompressed).
    pub compression: String,
    channels: Vec<(String, Vec<f64>)>,
}

impl Exr {
    pub fn read(path: &Path) -> Exr {
        use exr::prelude::*;
        let image = read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .first_valid_layer()
            .all_attributes()
            .from_file(path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let layer = image.layer_data;
        let channels = layer
            .channel_data
            .list
            .iter()
            .map(|c| {
                let v: Vec<f64> = match &c.sample_data {
                    FlatSamples::F32(v) => v.iter().map(|&x| x as f64).collect(),
                    FlatSamples::U32(v) => v.iter().map(|&x| x as f64).collect(),
                    FlatSamples::F16(v) => v.iter().map(|x| x.to_f32() as f64).collect(),
                };
                (c.name.to_string(), v)
            })
            .collect();
        Exr {
            width: layer.size.width(),
            height: layer.size.height(),
            compression: format!("{:?}", layer.encoding.compression),
            channels,
        }
    }

    pub fn channel(&self, name: &str) -> &[f64] {
        &self
            .channels
            .iter()
            .find(|c| c.0 == name)
            .unwrap_or_else(|| panic!("no channel {name}"))
            .1
    }

    pub fn at(&self, name: &str, i: usize, j: usize) -> f64 {
        self.channel(name)[j * self.width + i]
    }

    pub fn names(&self) -> Vec<&str> {
        self.channels.iter().map(|c| c.0.as_str()).collect()
    }
}

/// A camera as the spec defines it, read from a metadata camera entry.
pub struct SpecCamera {
    pub name: String,
    pub c: DVec3,
    /// World to camera.
    pub r: DMat3,
    pub f: f64,
    pub u0: f64,
    pub v0: f64,
    pub r0: f64,
    pub r1: f64,
    pub fisheye: bool,
    pub width: u32,
    pub height: u32,
    /// End of the increasing part of g (found by a scan at construction).
    s_hi: f64,
}

fn vec3(v: &Value) -> DVec3 {
    DVec3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

/// Spec section 2: R = cos t I + (1 - cos t) n n^T + sin t [n]x, written out row by row.
pub fn rodrigues(a: DVec3) -> DMat3 {
    let t = a.length();
    if t == 0.0 {
        return DMat3::IDENTITY;
    }
    let n = a / t;
    let (s, c) = t.sin_cos();
    let k = 1.0 - c;
    // rows
    let r0 = [
        c + k * n.x * n.x,
        k * n.x * n.y - s * n.z,
        k * n.x * n.z + s * n.y,
    ];
    let r1 = [
        k * n.y * n.x + s * n.z,
        c + k * n.y * n.y,
        k * n.y * n.z - s * n.x,
    ];
    let r2 = [
        k * n.z * n.x - s * n.y,
        k * n.z * n.y + s * n.x,
        c + k * n.z * n.z,
    ];
    DMat3::from_cols_array(&[
        r0[0], r1[0], r2[0], r0[1], r1[1], r2[1], r0[2], r1[2], r2[2],
    ])
}

impl SpecCamera {
    pub fn from_json(cam: &Value) -> Self {
        let mut c = SpecCamera {
            name: cam["name"].as_str().unwrap().to_owned(),
            c: vec3(&cam["position"]),
            r: rodrigues(vec3(&cam["orientation"])),
            f: cam["focal_length"].as_f64().unwrap(),
            u0: cam["principal_point"][0].as_f64().unwrap(),
            v0: cam["principal_point"][1].as_f64().unwrap(),
            r0: cam["radial_distortion"][0].as_f64().unwrap(),
            r1: cam["radial_distortion"][1].as_f64().unwrap(),
            fisheye: cam["projection_type"] == "fisheye",
            width: cam["image_size"][0].as_u64().unwrap() as u32,
            height: cam["image_size"][1].as_u64().unwrap() as u32,
            s_hi: 0.0,
        };
        // Scan for the end of the increasing part of g, capped at pi for fisheye.
        let gp = |s: f64| 1.0 + 3.0 * c.r0 * s * s + 5.0 * c.r1 * s.powi(4);
        let cap = if c.fisheye {
            std::f64::consts::PI
        } else {
            50.0
        };
        let step = cap / 20000.0;
        while c.s_hi + step <= cap && gp(c.s_hi + step) > 0.0 {
            c.s_hi += step;
        }
        c
    }

    /// All cameras of a metadata file.
    pub fn all(rig_json: &Path) -> Vec<SpecCamera> {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(rig_json).unwrap()).unwrap();
        v["cameras"]
            .as_array()
            .unwrap()
            .iter()
            .map(Self::from_json)
            .collect()
    }

    /// Spec section 3, forward: world point -> continuous pixel coordinates.
    pub fn project(&self, p: DVec3) -> Option<(f64, f64)> {
        let x = self.r * (p - self.c);
        let rxy = (x.x * x.x + x.y * x.y).sqrt();
        let (xh, yh, d) = if self.fisheye {
            let alpha = rxy.atan2(x.z);
            let (xh, yh) = if rxy == 0.0 {
                (0.0, 0.0)
            } else {
                (alpha * x.x / rxy, alpha * x.y / rxy)
            };
            (
                xh,
                yh,
                1.0 + self.r0 * alpha.powi(2) + self.r1 * alpha.powi(4),
            )
        } else {
            if x.z <= 0.0 {
                return None;
            }
            let (xh, yh) = (x.x / x.z, x.y / x.z);
            let rho2 = xh * xh + yh * yh;
            (xh, yh, 1.0 + self.r0 * rho2 + self.r1 * rho2 * rho2)
        };
        Some((self.f * d * xh + self.u0, self.f * d * yh + self.v0))
    }

    /// Spec section 3, inverse: world unit direction seen at continuous pixel (u, v), by
    /// bisection on g(s) = s (1 + r0 s^2 + r1 s^4) (a different solver from the renderer's).
    pub fn direction(&self, u: f64, v: f64) -> Option<DVec3> {
        let (mx, my) = ((u - self.u0) / self.f, (v - self.v0) / self.f);
        let m = (mx * mx + my * my).sqrt();
        let g = |s: f64| s * (1.0 + self.r0 * s * s + self.r1 * s.powi(4));
        let mut hi = self.s_hi;
        if g(hi) < m {
            return None;
        }
        let mut lo = 0.0;
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if g(mid) < m { lo = mid } else { hi = mid }
        }
        let s = 0.5 * (lo + hi);
        let dir_cam = if m == 0.0 {
            DVec3::Z
        } else if self.fisheye {
            DVec3::new(s.sin() * mx / m, s.sin() * my / m, s.cos())
        } else {
            DVec3::new(s * mx / m, s * my / m, 1.0).normalize()
        };
        Some(self.r.transpose() * dir_cam)
    }
}

/// The distorted ODS projection of spec section 4, written from the spec: pole factor with
/// smoothstep ramps, ray origins and directions per eye.
pub struct SpecOds {
    pub w: f64,
    pub r: f64,
    pub delta: f64,
    /// Band edges a, b, c, d in degrees from the bottom.
    pub bands: [f64; 4],
}

impl SpecOds {
    /// From a metadata file's values, eye width `w`.
    pub fn from_rig(rig_json: &Path, w: u32) -> Self {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(rig_json).unwrap()).unwrap();
        let f = |k: &str| v[k].as_f64().unwrap();
        let a = f("missing_bottom_coverage_in_degrees") + f("mono_bottom_coverage_in_degrees");
        let b = a + f("partial_stereo_bottom_coverage_in_degrees");
        let c = 180.0
            - (f("missing_top_coverage_in_degrees")
                + f("mono_top_coverage_in_degrees")
                + f("partial_stereo_top_coverage_in_degrees"));
        let d = 180.0 - (f("missing_top_coverage_in_degrees") + f("mono_top_coverage_in_degrees"));
        SpecOds {
            w: w as f64,
            r: f("interpupillary_distance_in_meters") / 2.0,
            delta: f("distortion_delta_in_meters"),
            bands: [a, b, c, d],
        }
    }

    pub fn k(&self, phi: f64) -> f64 {
        let p = phi.to_degrees();
        let [a, b, c, d] = self.bands;
        let s = |t: f64| 3.0 * t * t - 2.0 * t * t * t;
        if p < a || p >= d {
            0.0
        } else if p < b {
            s((p - a) / (b - a))
        } else if p < c {
            1.0
        } else {
            1.0 - s((p - c) / (d - c))
        }
    }

    /// (theta, phi) at continuous eye-image coordinates.
    pub fn angles(&self, x: f64, y: f64) -> (f64, f64) {
        (
            2.0 * std::f64::consts::PI * x / self.w,
            std::f64::consts::PI * (1.0 - y / (self.w / 2.0)),
        )
    }

    /// Ray (origin, direction) of the left (`left = true`) or right eye at eye-image (x, y).
    pub fn ray(&self, left: bool, x: f64, y: f64) -> (DVec3, DVec3) {
        let (t, p) = self.angles(x, y);
        let k = self.k(p);
        let s = if left { 1.0 } else { -1.0 };
        let o = DVec3::new(
            k * (self.delta * t.sin() - s * self.r * t.cos()),
            0.0,
            k * (self.delta * t.cos() + s * self.r * t.sin()),
        );
        (o, DVec3::new(t.sin() * p.sin(), p.cos(), t.cos() * p.sin()))
    }

    /// Disparity in pixels, spec 4.3.
    pub fn disparity(&self, phi: f64, t: f64) -> f64 {
        let k = self.k(phi);
        if k == 0.0 {
            return 0.0;
        }
        self.w / std::f64::consts::PI * (k * self.r / (k * self.delta + t * phi.sin())).atan()
    }
}

/// Runs `rigtrace COMMAND --scene SCENE --rig RIG --out OUT` plus `extra` arguments (for
/// `capture` and `ods`), and checks that it succeeds.
pub fn render_scene(command: &str, scene: &str, rig: &str, out: &Path, extra: &[&str]) {
    let mut args = vec![
        command,
        "--scene",
        scene,
        "--rig",
        rig,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    rigtrace_ok(&args);
}

/// Runs `rigtrace ods` of `scene` with the small test rig into `out`, plus `extra` arguments,
/// and checks that it succeeds.
pub fn ods_small_rig(scene: &str, out: &Path, extra: &[&str]) {
    render_scene("ods", scene, &data("small_rig.json"), out, extra);
}
