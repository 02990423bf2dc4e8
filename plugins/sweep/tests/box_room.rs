//! The sweep on a synthetic capture rendered in memory: the 8-camera test ring in the analytic
//! box room, compared with the truth ODS panorama rendered by the same library.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use glam::DAffine3;
use rigtrace_renderer::bvh::Bvh;
use rigtrace_renderer::film::Film;
use rigtrace_renderer::integrate::Integrator;
use rigtrace_renderer::io::{RgbImage, linear_to_srgb, srgb_to_linear};
use rigtrace_renderer::metadata::RigMetadata;
use rigtrace_renderer::ods::PanoramaSensor;
use rigtrace_renderer::panorama::{Panorama, PanoramaKind};
use rigtrace_renderer::plugin::{CaptureView, Params, StitchInput, StitchOutput, Stitcher};
use rigtrace_renderer::render::{RenderSettings, render};
use rigtrace_renderer::scene::Scene;
use rigtrace_sweep::{INFO, Sweep};

/// Eye width of the test panorama.
const W: u32 = 256;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name)
}

/// What an 8-bit sRGB PNG of `c` decodes to.
fn through_png(c: [f32; 3]) -> [f32; 3] {
    c.map(|v| srgb_to_linear((linear_to_srgb(v) * 255.0 + 0.5).floor() / 255.0))
}

struct Capture {
    views: Vec<CaptureView>,
    pano: Panorama,
    truth: Film,
}

/// The ring8 capture of the box room and its truth panorama, rendered once.
fn capture() -> &'static Capture {
    static CAPTURE: OnceLock<Capture> = OnceLock::new();
    CAPTURE.get_or_init(|| {
        let rig = RigMetadata::read(&data("ring8.json")).unwrap();
        let scene = Scene::load(&data("box_room.toml")).unwrap();
        let bvh = Bvh::build(&scene);
        let integrator = Integrator::new(&scene, &bvh, 0);
        let settings = RenderSettings {
            spp: 4,
            bounces: 0,
            exr_compression: Default::default(),
        };
        let views = rig
            .cameras()
            .iter()
            .enumerate()
            .map(|(c, camera)| {
                let (film, _) = render(&integrator, camera, 0, c as u32, &settings, &|| {});
                CaptureView {
                    camera: camera.clone(),
                    color: RgbImage {
                        width: film.width,
                        height: film.height,
                        pixels: film.color.iter().map(|&c| through_png(c)).collect(),
                    },
                    distance: None,
                }
            })
            .collect();
        let pano = Panorama::new(
            PanoramaKind::Ods,
            W,
            rig.ipd(),
            rig.distortion_delta(),
            rig.coverage(),
        )
        .unwrap();
        let sensor = PanoramaSensor {
            panorama: &pano,
            world_from_rig: DAffine3::IDENTITY,
        };
        let (truth, _) = render(&integrator, &sensor, 0, 0x0D5_0000, &settings, &|| {});
        Capture { views, pano, truth }
    })
}

fn stitch(s: &dyn Stitcher, views: &[CaptureView], pano: &Panorama, p: &[&str]) -> StitchOutput {
    let p: Vec<String> = p.iter().map(|s| s.to_string()).collect();
    let params = Params::parse(s.info(), &p).unwrap();
    s.stitch(
        &StitchInput {
            views,
            panorama: pano,
        },
        &params,
    )
    .unwrap()
}

/// The pixel indices of the full-stereo rows (k = 1).
fn full_stereo(pano: &Panorama) -> Vec<usize> {
    let (w, h) = pano.image_size();
    (0..h)
        .filter(|&j| {
            let (_, ey) = pano.split(j as f64 + 0.5);
            let (_, phi) = pano.angles(0.0, ey);
            pano.k(phi) == 1.0
        })
        .flat_map(|j| (0..w).map(move |i| (j * w + i) as usize))
        .collect()
}

/// Mean absolute difference of linear RGB over `pixels`.
fn colour_error(a: &[[f32; 3]], b: &[[f32; 3]], pixels: &[usize]) -> f64 {
    let sum: f64 = pixels
        .iter()
        .map(|&k| {
            (0..3)
                .map(|c| (a[k][c] - b[k][c]).abs() as f64)
                .sum::<f64>()
        })
        .sum();
    sum / (3 * pixels.len()) as f64
}

#[test]
fn sweep_recovers_the_room_depth_and_beats_a_wrong_fixed_depth() {
    let cap = capture();
    let start = std::time::Instant::now();
    let out = stitch(&Sweep, &cap.views, &cap.pano, &[]);
    println!(
        "sweep of a {W}x{W} panorama: {:.2} s",
        start.elapsed().as_secs_f64()
    );
    let (w, h) = cap.pano.image_size();
    assert_eq!((out.color.width, out.color.height), (w, h));
    assert_eq!(out.color.pixels.len(), (w * h) as usize);
    let depth = out.depth.expect("the sweep returns a depth panorama");
    assert_eq!(depth.len(), (w * h) as usize);

    let rows = full_stereo(&cap.pano);
    assert!(!rows.is_empty());
    let finite = rows.iter().filter(|&&k| depth[k].is_finite()).count();
    let density = finite as f64 / rows.len() as f64;
    let (mut compared, mut good) = (0usize, 0usize);
    for &k in &rows {
        let (d, t) = (depth[k], cap.truth.distance[k]);
        if t.is_finite() && d.is_finite() {
            compared += 1;
            if (d - t).abs() <= 0.1 * t {
                good += 1;
            }
        }
    }
    let accurate = good as f64 / compared.max(1) as f64;

    let fixed = stitch(
        &rigtrace_fixed_depth::FixedDepth,
        &cap.views,
        &cap.pano,
        &["depth=8"],
    );
    let sweep_err = colour_error(&out.color.pixels, &cap.truth.color, &rows);
    let fixed_err = colour_error(&fixed.color.pixels, &cap.truth.color, &rows);
    println!(
        "full-stereo rows: density {:.1} %, depth within 10 %: {:.1} % of {compared}, \
         colour error sweep {sweep_err:.4} vs fixed-depth(8 m) {fixed_err:.4}",
        100.0 * density,
        100.0 * accurate
    );
    assert!(density >= 0.8, "density {density}");
    assert!(accurate >= 0.8, "share within 10 %: {accurate}");
    assert!(
        sweep_err < fixed_err,
        "colour error {sweep_err} is not below fixed-depth's {fixed_err}"
    );
}

/// A grey test image of a camera's size.
fn flat_view(camera: &rigtrace_renderer::camera::Camera, v: f32) -> CaptureView {
    let (w, h) = camera.size();
    CaptureView {
        camera: camera.clone(),
        color: RgbImage {
            width: w,
            height: h,
            pixels: (0..w * h)
                .map(|k| [v, 0.5 * v, (k % 7) as f32 / 7.0])
                .collect(),
        },
        distance: None,
    }
}

#[test]
fn one_camera_gives_no_depth_and_the_fallback_blend() {
    let rig = RigMetadata::read(&data("ring8.json")).unwrap();
    let views = vec![flat_view(&rig.cameras()[0], 0.6)];
    let pano = Panorama::new(
        PanoramaKind::Ods,
        32,
        rig.ipd(),
        rig.distortion_delta(),
        rig.coverage(),
    )
    .unwrap();
    let out = stitch(&Sweep, &views, &pano, &["fallback_depth=3"]);
    let depth = out.depth.unwrap();
    assert!(depth.iter().all(|d| *d == f32::INFINITY));
    let fixed = stitch(
        &rigtrace_fixed_depth::FixedDepth,
        &views,
        &pano,
        &["depth=3"],
    );
    assert_eq!(out.color.pixels, fixed.color.pixels);
    // The camera sees part of the panorama: the fallback is not all black.
    assert!(out.color.pixels.iter().any(|c| c[0] > 0.0));
}

#[test]
fn bad_parameters_are_rejected_by_name() {
    let rig = RigMetadata::read(&data("ring8.json")).unwrap();
    let pano = Panorama::new(PanoramaKind::Mono, 8, 0.064, 0.0, rig.coverage()).unwrap();
    for (assignment, name) in [
        ("near=0", "near"),
        ("far=0.2", "far"),
        ("candidates=1", "candidates"),
        ("candidates=100000", "candidates"),
        ("patch=4", "patch"),
        ("patch=11", "patch"),
        ("margin=0", "margin"),
        ("fallback_depth=-1", "fallback_depth"),
    ] {
        let params = Params::parse(&INFO, &[assignment.to_string()]).unwrap();
        let err = Sweep
            .stitch(
                &StitchInput {
                    views: &[],
                    panorama: &pano,
                },
                &params,
            )
            .err()
            .unwrap_or_else(|| panic!("{assignment} was accepted"));
        assert!(err.starts_with(name), "{assignment}: {err}");
    }
    assert!(!Sweep.needs_depth());
    assert_eq!(INFO.name, "sweep");
}
