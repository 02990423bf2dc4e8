//! # `depth-reproject`: stitching through per-camera depth
//!
//! For each panorama pixel-centre ray (rig frame) it finds the surface point from the cameras'
//! depth maps, then blends the cameras that see that point unoccluded:
//!
//! 1. the *guide* camera is the one whose optical axis is closest to the ray direction among
//!    those that image the ray far away; the ray is marched at `steps` log-spaced distances from
//!    `near` to `far` metres, each point projected into the guide camera, until the point's
//!    distance from the camera exceeds the guide's depth there; bisection refines the
//!    crossing (surfaces seen by the guide);
//! 2. the point is projected into every camera; a camera sees it unoccluded when its depth at
//!    that pixel agrees with the point's distance within `tolerance` (relative) plus 1 cm;
//! 3. those cameras are blended with weights that fall to 0 over the outer `margin` of each
//!    image. The depth panorama is the distance along the ray found in step 1.
//!
//! With the true per-camera depth (`rigtrace capture` writes it) the result should come close
//! to the `rigtrace ods` truth: the check that camera models, panorama model and depth agree.
//!
//! | parameter | type | default | meaning |
//! |---|---|---|---|
//! | `near` | float | 0.2 | closest surface searched, metres |
//! | `far` | float | 100 | farthest surface searched, metres |
//! | `steps` | int | 192 | march steps between near and far |
//! | `tolerance` | float | 0.02 | relative depth agreement for a camera to count as seeing the point |
//! | `margin` | float | 0.1 | blend falloff at image edges, fraction of the smaller image side |

use glam::DVec3;
use rayon::prelude::*;
use rigtrace_renderer::io::RgbImage;
use rigtrace_renderer::plugin::{
    CaptureView, ParamKind, ParamSpec, Params, PluginInfo, StitchInput, StitchOutput, Stitcher,
    sampling,
};

/// The plugin.
pub struct DepthReproject;

/// Its description.
pub static INFO: PluginInfo = PluginInfo {
    name: "depth-reproject",
    description: "reprojects each panorama ray through per-camera depth and blends the cameras that see the surface",
    params: &[
        ParamSpec {
            name: "near",
            kind: ParamKind::Float,
            default: "0.2",
            doc: "closest surface searched, metres",
        },
        ParamSpec {
            name: "far",
            kind: ParamKind::Float,
            default: "100",
            doc: "farthest surface searched, metres",
        },
        ParamSpec {
            name: "steps",
            kind: ParamKind::Int,
            default: "192",
            doc: "march steps between near and far",
        },
        ParamSpec {
            name: "tolerance",
            kind: ParamKind::Float,
            default: "0.02",
            doc: "relative depth agreement for visibility",
        },
        ParamSpec {
            name: "margin",
            kind: ParamKind::Float,
            default: "0.1",
            doc: "blend falloff at image edges, fraction of the smaller side",
        },
    ],
};

/// The depth camera `v` recorded where it sees rig-frame point `p`, and the point's own
/// distance from that camera.
fn depth_at(v: &CaptureView, p: DVec3) -> Option<(f64, f64)> {
    let q = sampling::project_into(v, p)?;
    let (w, h) = v.camera.size();
    let d = sampling::nearest(v.distance.as_deref()?, w, h, q)? as f64;
    d.is_finite()
        .then(|| (d, (p - v.camera.position()).length()))
}

/// Finds the first surface along `o + t d` seen by `guide`: the distance t, or `None`.
fn march(
    guide: &CaptureView,
    o: DVec3,
    d: DVec3,
    near: f64,
    far: f64,
    steps: usize,
) -> Option<f64> {
    let ratio = (far / near).powf(1.0 / steps as f64);
    let behind = |t: f64| depth_at(guide, o + d * t).map(|(surface, own)| own > surface);
    let mut prev = near;
    let mut t = near;
    for _ in 0..=steps {
        if let Some(true) = behind(t) {
            if t == near {
                return Some(t);
            }
            let (mut lo, mut hi) = (prev, t);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                match behind(mid) {
                    Some(true) => hi = mid,
                    _ => lo = mid,
                }
            }
            return Some(0.5 * (lo + hi));
        }
        prev = t;
        t *= ratio;
    }
    None
}

impl Stitcher for DepthReproject {
    fn info(&self) -> &'static PluginInfo {
        &INFO
    }

    fn needs_depth(&self) -> bool {
        true
    }

    fn stitch(&self, input: &StitchInput, params: &Params) -> Result<StitchOutput, String> {
        let (near, far) = (params.float("near"), params.float("far"));
        let steps = params.int("steps");
        let (tol, margin) = (params.float("tolerance"), params.float("margin"));
        if !(near > 0.0 && far > near) {
            return Err(format!(
                "near/far: expected 0 < near < far, found {near} and {far}"
            ));
        }
        if !(1..=100_000).contains(&steps) {
            return Err(format!("steps: expected 1 to 100000, found {steps}"));
        }
        if tol.is_nan() || tol < 0.0 {
            return Err(format!(
                "tolerance: expected a relative depth agreement >= 0, found {tol}"
            ));
        }
        if !(margin > 0.0 && margin <= 0.5) {
            return Err(format!(
                "margin: expected a fraction in (0, 0.5], found {margin}"
            ));
        }
        if input.views.iter().any(|v| v.distance.is_none()) {
            return Err("needs per-camera depth (the `distance` pass of the capture)".into());
        }
        let pano = input.panorama;
        let (w, h) = pano.image_size();
        let axes: Vec<DVec3> = input
            .views
            .iter()
            .map(|v| v.camera.camera_from_world().transpose() * DVec3::Z)
            .collect();
        let results: Vec<([f32; 3], f32)> = (0..h)
            .into_par_iter()
            .flat_map_iter(|j| {
                let axes = &axes;
                (0..w).map(move |i| {
                    let ray = pano.ray(i as f64 + 0.5, j as f64 + 0.5);
                    // Guide cameras, best aligned first, among those that image the far point.
                    let far_point = ray.at(far.min(1e3));
                    let mut order: Vec<usize> = (0..input.views.len())
                        .filter(|&c| sampling::project_into(&input.views[c], far_point).is_some())
                        .collect();
                    order.sort_by(|&a, &b| {
                        axes[b]
                            .dot(ray.direction)
                            .total_cmp(&axes[a].dot(ray.direction))
                    });
                    for &g in order.iter().take(3) {
                        let Some(t) = march(
                            &input.views[g],
                            ray.origin,
                            ray.direction,
                            near,
                            far,
                            steps as usize,
                        ) else {
                            continue;
                        };
                        let p = ray.at(t);
                        let (c, total) = sampling::blend(input.views, p, margin, |v, _| {
                            depth_at(v, p).is_some_and(|(surface, own)| {
                                (own - surface).abs() <= tol * own + 0.01
                            })
                        });
                        if total > 0.0 {
                            return (c, t as f32);
                        }
                    }
                    ([0.0; 3], f32::INFINITY)
                })
            })
            .collect();
        let (pixels, depth): (Vec<[f32; 3]>, Vec<f32>) = results.into_iter().unzip();
        Ok(StitchOutput {
            color: RgbImage {
                width: w,
                height: h,
                pixels,
            },
            depth: Some(depth),
        })
    }
}
