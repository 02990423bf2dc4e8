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
    fn name(self) -> &'static str {
        match self {
            ParamKind::Float => "float",
            ParamKind::Int => "int",
            ParamKind::Bool => "bool",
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
            "--param {}={text}: expected a {} ({})",
            spec.name,
            spec.kind.name(),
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
    /// parameter and list the known ones.
    pub fn parse(info: &PluginInfo, assignments: &[String]) -> Result<Params, String> {
        let mut values = BTreeMap::new();
        for spec in info.params {
            let v = parse_value(spec, spec.default)
                .unwrap_or_else(|e| panic!("plugin {}: bad default: {e}", info.name));
            values.insert(spec.name, v);
        }
        for a in assignments {
            let (key, text) = a
                .split_once('=')
                .ok_or_else(|| format!("--param {a:?}: expected key=value"))?;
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
    }
}
