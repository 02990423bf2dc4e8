//! # `fixed-depth`: the naive stitch
//!
//! Assumes every point of the scene lies on a sphere of radius `depth` around the rig centre.
//! For each panorama pixel it takes the pixel-centre ray of the requested panorama (rig frame),
//! intersects it with that sphere, projects the point into every camera through the exact
//! Jump camera model and blends the cameras that see it, with weights that fall smoothly to 0
//! over the outer `margin` of each image. Objects off the sphere get parallax errors (ghosting
//! and seams): this is the baseline that shows them.
//!
//! | parameter | type | default | meaning |
//! |---|---|---|---|
//! | `depth` | float | 2 | radius of the assumed sphere, metres |
//! | `margin` | float | 0.1 | width of the blend falloff at image edges, fraction of the smaller image side |

use glam::DVec3;
use rayon::prelude::*;
use rigtrace_renderer::io::RgbImage;
use rigtrace_renderer::plugin::{
    ParamKind, ParamSpec, Params, PluginInfo, StitchInput, StitchOutput, Stitcher, sampling,
};

/// The plugin.
pub struct FixedDepth;

/// Its description.
pub static INFO: PluginInfo = PluginInfo {
    name: "fixed-depth",
    description: "naive stitch assuming every point lies at one distance (shows parallax errors)",
    params: &[
        ParamSpec {
            name: "depth",
            kind: ParamKind::Float,
            default: "2",
            doc: "radius of the assumed sphere, metres",
        },
        ParamSpec {
            name: "margin",
            kind: ParamKind::Float,
            default: "0.1",
            doc: "blend falloff at image edges, fraction of the smaller side",
        },
    ],
};

/// Distance along `o + t d` (unit d) to the sphere of radius `r` about the origin, from inside.
pub fn sphere_exit(o: DVec3, d: DVec3, r: f64) -> Option<f64> {
    let b = o.dot(d);
    let disc = b * b - (o.length_squared() - r * r);
    (disc >= 0.0).then(|| -b + disc.sqrt()).filter(|t| *t > 0.0)
}

impl Stitcher for FixedDepth {
    fn info(&self) -> &'static PluginInfo {
        &INFO
    }

    fn stitch(&self, input: &StitchInput, params: &Params) -> Result<StitchOutput, String> {
        let depth = params.float("depth");
        let margin = params.float("margin");
        if !(depth.is_finite() && depth > 0.0) {
            return Err(format!(
                "depth: expected a positive distance in metres, found {depth}"
            ));
        }
        if !(margin > 0.0 && margin <= 0.5) {
            return Err(format!(
                "margin: expected a fraction in (0, 0.5], found {margin}"
            ));
        }
        let pano = input.panorama;
        let (w, h) = pano.image_size();
        let pixels: Vec<[f32; 3]> = (0..h)
            .into_par_iter()
            .flat_map_iter(|j| {
                (0..w).map(move |i| {
                    let ray = pano.ray(i as f64 + 0.5, j as f64 + 0.5);
                    match sphere_exit(ray.origin, ray.direction, depth) {
                        Some(t) => sampling::blend(input.views, ray.at(t), margin, |_, _| true).0,
                        None => [0.0; 3],
                    }
                })
            })
            .collect();
        Ok(StitchOutput {
            color: RgbImage {
                width: w,
                height: h,
                pixels,
            },
            depth: None,
        })
    }
}
