//! The plugin contract: stitchers and stereo matchers, with typed parameters.
//!
//! A plugin is one crate under `plugins/` that implements [`StereoMatcher`] or [`Stitcher`]
//! and describes itself with a [`PluginInfo`] (name, one-line description, parameters with
//! types and defaults). The `rigtrace` binary lists every plugin in one registry, one line per
//! plugin; users set parameters as `--param key=value`, checked against the declared types
//! before the plugin runs.

use std::collections::BTreeMap;

use crate::io::RgbImage;

/// The type of a plugin parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    /// A real number.
    Float,
    /// An integer.
    Int,
    /// `true` or `false`.
    Bool,
    /// Free text.
    Text,
}

impl ParamKind {
    /// What a value of this kind is, for messages.
    fn expected(self) -> &'static str {
        match self {
            ParamKind::Float => "a finite number",
            ParamKind::Int => "an integer",
            ParamKind::Bool => "true or false",
            ParamKind::Text => "text",
        }
    }
}

/// One declared parameter.
#[derive(Clone, Copy, Debug)]
pub struct ParamSpec {
    /// Name used in `--param name=value`.
    pub name: &'static str,
    /// Its type.
    pub kind: ParamKind,
    /// Its default, as it would be typed on the command line.
    pub default: &'static str,
    /// What it does (one line, with its unit).
    pub doc: &'static str,
}

/// A parameter value.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// A real number.
    Float(f64),
    /// An integer.
    Int(i64),
    /// A flag.
    Bool(bool),
    /// Text.
    Text(String),
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Float(v) => write!(f, "{v}"),
            ParamValue::Int(v) => write!(f, "{v}"),
            ParamValue::Bool(v) => write!(f, "{v}"),
            ParamValue::Text(v) => write!(f, "{v}"),
        }
    }
}

/// What a plugin says about itself.
#[derive(Clone, Copy, Debug)]
pub struct PluginInfo {
    /// Unique name, used with `--plugin`.
    pub name: &'static str,
    /// One line for `rigtrace plugins`.
    pub description: &'static str,
    /// Declared parameters.
    pub params: &'static [ParamSpec],
}

/// Validated parameter values: every declared parameter has a value of its declared type.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    values: BTreeMap<&'static str, ParamValue>,
}

fn parse_value(spec: &ParamSpec, text: &str) -> Result<ParamValue, String> {
    let bad = || {
        format!(
            "--param {}={text}: expected {} ({})",
            spec.name,
            spec.kind.expected(),
            spec.doc
        )
    };
    Ok(match spec.kind {
        ParamKind::Float => ParamValue::Float(
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(bad)?,
        ),
        ParamKind::Int => ParamValue::Int(text.parse().map_err(|_| bad())?),
        ParamKind::Bool => ParamValue::Bool(match text {
            "true" | "1" | "yes" | "on" => true,
            "false" | "0" | "no" | "off" => false,
            _ => return Err(bad()),
        }),
        ParamKind::Text => ParamValue::Text(text.to_owned()),
    })
}

impl Params {
    /// The defaults of `info`, overridden by `assignments` of the form `key=value`. Unknown
    /// keys, malformed assignments and values of the wrong type are errors that name the
    /// parameter and list the known ones; so is a default that does not parse as its type
    /// (an external plugin's manifest may declare one).
    pub fn parse(info: &PluginInfo, assignments: &[String]) -> Result<Params, String> {
        let mut values = BTreeMap::new();
        for spec in info.params {
            let v = parse_value(spec, spec.default).map_err(|_| {
                format!(
                    "plugin {}: parameter {}: its default {:?} is not {}",
                    info.name,
                    spec.name,
                    spec.default,
                    spec.kind.expected()
                )
            })?;
            values.insert(spec.name, v);
        }
        for (k, a) in assignments.iter().enumerate() {
            let (key, text) = a
                .split_once('=')
                .ok_or_else(|| format!("--param {a:?}: expected key=value"))?;
            if assignments[..k]
                .iter()
                .any(|b| b.split_once('=').is_some_and(|(other, _)| other == key))
            {
                return Err(format!(
                    "--param {key}: given twice; expected each parameter once"
                ));
            }
            let spec = info.params.iter().find(|p| p.name == key).ok_or_else(|| {
                let known: Vec<_> = info.params.iter().map(|p| p.name).collect();
                format!(
                    "--param {key}: plugin {} has no such parameter (it has: {})",
                    info.name,
                    if known.is_empty() {
                        "none".into()
                    } else {
                        known.join(", ")
                    }
                )
            })?;
            values.insert(spec.name, parse_value(spec, text)?);
        }
        Ok(Params { values })
    }

    fn get(&self, name: &str) -> &ParamValue {
        self.values
            .get(name)
            .unwrap_or_else(|| panic!("parameter {name} is not declared by the plugin"))
    }

    /// A declared float parameter (ints are accepted as floats).
    pub fn float(&self, name: &str) -> f64 {
        match self.get(name) {
            ParamValue::Float(v) => *v,
            ParamValue::Int(v) => *v as f64,
            other => panic!("parameter {name} is {other:?}, not a float"),
        }
    }

    /// A declared integer parameter.
    pub fn int(&self, name: &str) -> i64 {
        match self.get(name) {
            ParamValue::Int(v) => *v,
            other => panic!("parameter {name} is {other:?}, not an int"),
        }
    }

    /// A declared flag.
    pub fn flag(&self, name: &str) -> bool {
        match self.get(name) {
            ParamValue::Bool(v) => *v,
            other => panic!("parameter {name} is {other:?}, not a bool"),
        }
    }

    /// A declared text parameter.
    pub fn text(&self, name: &str) -> &str {
        match self.get(name) {
            ParamValue::Text(v) => v,
            other => panic!("parameter {name} is {other:?}, not text"),
        }
    }

    /// All values, by name.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &ParamValue)> {
        self.values.iter().map(|(k, v)| (*k, v))
    }
}

/// A rectified stereo pair: a point at left-image pixel x is at right-image pixel
/// x - disparity on the same row (disparity >= 0: it sits further right in the left eye, as in
/// an ODS pair and the Middlebury convention).
#[derive(Clone, Debug)]
pub struct StereoPair {
    /// Left image, linear RGB.
    pub left: RgbImage,
    /// Right image, same size.
    pub right: RgbImage,
    /// Smallest disparity to search, pixels (usually 0).
    pub min_disparity: u32,
    /// Largest disparity to search, pixels.
    pub max_disparity: u32,
    /// Whether rows wrap around horizontally (the eyes of an equirect panorama): x - d < 0
    /// continues at the right edge.
    pub wrap: bool,
}

/// A disparity map in the left image's pixel grid.
#[derive(Clone, Debug, PartialEq)]
pub struct DisparityMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Disparity in pixels, row-major, top row first; `f32::INFINITY` where invalid
    /// (occluded, failed a consistency check, or outside the search range).
    pub disparity: Vec<f32>,
}

/// Estimates disparity from a rectified pair.
pub trait StereoMatcher: Send + Sync {
    /// Name, description and parameters.
    fn info(&self) -> &'static PluginInfo;
    /// Matches the pair with validated `params`.
    fn match_pair(&self, pair: &StereoPair, params: &Params) -> Result<DisparityMap, String>;
}

#[cfg(test)]
mod tests {
    use super::*;

    const INFO: PluginInfo = PluginInfo {
        name: "test",
        description: "a test plugin",
        params: &[
            ParamSpec {
                name: "window",
                kind: ParamKind::Int,
                default: "5",
                doc: "window size, pixels",
            },
            ParamSpec {
                name: "depth",
                kind: ParamKind::Float,
                default: "2",
                doc: "metres",
            },
            ParamSpec {
                name: "check",
                kind: ParamKind::Bool,
                default: "true",
                doc: "left-right check",
            },
        ],
    };

    #[test]
    fn params_default_parse_and_reject() {
        let p = Params::parse(&INFO, &[]).unwrap();
        assert_eq!(
            (p.int("window"), p.float("depth"), p.flag("check")),
            (5, 2.0, true)
        );
        let p = Params::parse(
            &INFO,
            &["window=9".into(), "check=off".into(), "depth=0.5".into()],
        )
        .unwrap();
        assert_eq!(
            (p.int("window"), p.float("depth"), p.flag("check")),
            (9, 0.5, false)
        );
        let e = Params::parse(&INFO, &["windw=3".into()]).unwrap_err();
        assert!(
            e.contains("windw") && e.contains("window, depth, check"),
            "{e}"
        );
        let e = Params::parse(&INFO, &["window=3.5".into()]).unwrap_err();
        assert!(e.contains("window") && e.contains("int"), "{e}");
        assert!(Params::parse(&INFO, &["depth=nan".into()]).is_err());
        assert!(
            Params::parse(&INFO, &["depth".into()])
                .unwrap_err()
                .contains("key=value")
        );
        // The same parameter twice is an error (the last one silently won).
        let e = Params::parse(
            &INFO,
            &["window=5".into(), "check=on".into(), "window=7".into()],
        )
        .unwrap_err();
        assert!(e.contains("--param window: given twice"), "{e}");
    }
}

/// One camera of a capture as a stitcher sees it.
#[derive(Clone, Debug)]
pub struct CaptureView {
    /// The camera, as in the capture's metadata (rig frame).
    pub camera: crate::camera::Camera,
    /// What it recorded: linear RGB decoded from its 8-bit sRGB PNG.
    pub color: RgbImage,
    /// Its distance truth (metres from the camera centre along each pixel-centre ray; +inf for
    /// no hit, NaN where the pixel sees nothing), if the stitcher may use it.
    pub distance: Option<Vec<f32>>,
}

/// What a stitcher is given.
pub struct StitchInput<'a> {
    /// Every camera of the frame.
    pub views: &'a [CaptureView],
    /// The panorama requested: kind, width, IPD, delta, coverage (rig frame).
    pub panorama: &'a crate::panorama::Panorama,
}

/// What a stitcher returns: the panorama's colour, and its depth if it estimates one.
pub struct StitchOutput {
    /// Linear RGB of the whole panorama image ([`crate::panorama::Panorama::image_size`]).
    pub color: RgbImage,
    /// Depth along each panorama ray from its origin (metres, +inf where unknown), same size.
    pub depth: Option<Vec<f32>>,
}

/// Stitches a rig capture into a panorama.
pub trait Stitcher: Send + Sync {
    /// Name, description and parameters.
    fn info(&self) -> &'static PluginInfo;
    /// Whether it needs per-camera depth (`CaptureView::distance`).
    fn needs_depth(&self) -> bool {
        false
    }
    /// Stitches one frame with validated `params`.
    fn stitch(&self, input: &StitchInput, params: &Params) -> Result<StitchOutput, String>;
}

/// Helpers for stitchers: sampling and blending camera images.
pub mod sampling {
    use glam::{DVec2, DVec3};

    use super::CaptureView;
    use crate::io::RgbImage;

    /// Bilinear lookup of `img` at continuous pixel coordinates (corner convention), `None`
    /// outside the image.
    pub fn bilinear(img: &RgbImage, p: DVec2) -> Option<[f32; 3]> {
        let (w, h) = (img.width as f64, img.height as f64);
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x < w && p.y < h) {
            return None;
        }
        let (x, y) = (
            (p.x - 0.5).clamp(0.0, w - 1.0),
            (p.y - 0.5).clamp(0.0, h - 1.0),
        );
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = (
            (x0 + 1).min(img.width as usize - 1),
            (y0 + 1).min(img.height as usize - 1),
        );
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let px = |i: usize, j: usize| img.pixels[j * img.width as usize + i];
        let (a, b, c, d) = (px(x0, y0), px(x1, y0), px(x0, y1), px(x1, y1));
        Some([0, 1, 2].map(|k| {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bot = c[k] + (d[k] - c[k]) * fx;
            top + (bot - top) * fy
        }))
    }

    /// Nearest-pixel lookup of a per-pixel value at continuous pixel coordinates.
    pub fn nearest(values: &[f32], width: u32, height: u32, p: DVec2) -> Option<f32> {
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x < width as f64 && p.y < height as f64) {
            return None;
        }
        Some(values[p.y as usize * width as usize + p.x as usize])
    }

    /// Blend weight of a pixel position: 1 inside, falling smoothly to 0 over the outer
    /// `margin` (a fraction of the smaller image side) towards the image edge.
    pub fn edge_weight(view: &CaptureView, p: DVec2, margin: f64) -> f64 {
        let (w, h) = (view.color.width as f64, view.color.height as f64);
        let d = p.x.min(w - p.x).min(p.y).min(h - p.y);
        let m = margin * w.min(h);
        let t = (d / m).clamp(0.0, 1.0);
        t * t * (3.0 - 2.0 * t)
    }

    /// Weighted blend of what `views` see at rig-frame point `p` (each camera that images it
    /// in its valid domain and passes `visible`, weighted by [`edge_weight`] with `margin`):
    /// (linear colour, total weight); black and 0 where none does.
    pub fn blend(
        views: &[CaptureView],
        p: DVec3,
        margin: f64,
        visible: impl Fn(&CaptureView, DVec2) -> bool,
    ) -> ([f32; 3], f64) {
        let mut sum = [0.0f64; 3];
        let mut total = 0.0;
        for v in views {
            let Some(q) = project_into(v, p) else {
                continue;
            };
            if !v.camera.sees(q) || !visible(v, q) {
                continue;
            }
            let w = edge_weight(v, q, margin);
            if w <= 0.0 {
                continue;
            }
            if let Some(c) = bilinear(&v.color, q) {
                for k in 0..3 {
                    sum[k] += w * c[k] as f64;
                }
                total += w;
            }
        }
        if total > 0.0 {
            (sum.map(|s| (s / total) as f32), total)
        } else {
            ([0.0; 3], 0.0)
        }
    }

    /// Where `view` sees the rig-frame point `p`: continuous pixel coordinates inside its
    /// image and valid domain, or `None`.
    pub fn project_into(view: &CaptureView, p: DVec3) -> Option<DVec2> {
        let q = view.camera.project(p)?;
        let (w, h) = view.camera.size();
        (q.x >= 0.0 && q.y >= 0.0 && q.x < w as f64 && q.y < h as f64).then_some(q)
    }
}
