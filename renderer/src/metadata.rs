//! The Jump stitch-metadata file, v1.1 (spec section 6), read into a validated [`RigMetadata`]
//! and written back with every field, in the spec's order. Writing then reading gives the same
//! values bit for bit (floats are printed in their shortest round-trip form and parsed exactly).
//! Unknown extra fields are kept and written back.

use std::path::Path;

use glam::DVec3;
use serde_json::{Map, Value, json};

use crate::camera::{Camera, Intrinsics, projection_by_name};
use crate::error::{Error, Result};

/// Angular coverage bands of the panorama, degrees of elevation (spec 4.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coverage {
    /// `missing_bottom_coverage_in_degrees`
    pub missing_bottom: f64,
    /// `missing_top_coverage_in_degrees`
    pub missing_top: f64,
    /// `missing_bottom_depth_coverage_in_degrees`
    pub missing_bottom_depth: f64,
    /// `missing_top_depth_coverage_in_degrees`
    pub missing_top_depth: f64,
    /// `mono_top_coverage_in_degrees`
    pub mono_top: f64,
    /// `mono_bottom_coverage_in_degrees`
    pub mono_bottom: f64,
    /// `partial_stereo_top_coverage_in_degrees`
    pub partial_stereo_top: f64,
    /// `partial_stereo_bottom_coverage_in_degrees`
    pub partial_stereo_bottom: f64,
}

/// The coverage fields: (JSON name, accessor). The order is the spec's.
const COVERAGE_FIELDS: [&str; 8] = [
    "missing_bottom_coverage_in_degrees",
    "missing_top_coverage_in_degrees",
    "missing_bottom_depth_coverage_in_degrees",
    "missing_top_depth_coverage_in_degrees",
    "mono_top_coverage_in_degrees",
    "mono_bottom_coverage_in_degrees",
    "partial_stereo_top_coverage_in_degrees",
    "partial_stereo_bottom_coverage_in_degrees",
];

impl Coverage {
    fn to_array(self) -> [f64; 8] {
        [
            self.missing_bottom,
            self.missing_top,
            self.missing_bottom_depth,
            self.missing_top_depth,
            self.mono_top,
            self.mono_bottom,
            self.partial_stereo_top,
            self.partial_stereo_bottom,
        ]
    }

    fn from_array(a: [f64; 8]) -> Self {
        Coverage {
            missing_bottom: a[0],
            missing_top: a[1],
            missing_bottom_depth: a[2],
            missing_top_depth: a[3],
            mono_top: a[4],
            mono_bottom: a[5],
            partial_stereo_top: a[6],
            partial_stereo_bottom: a[7],
        }
    }

    /// Checks that every band is in [0, 180] degrees and that the bands do not overlap.
    /// Returns the offending field and what was expected.
    pub fn validate(&self) -> std::result::Result<(), (&'static str, String)> {
        for (name, v) in COVERAGE_FIELDS.iter().zip(self.to_array()) {
            if !(v.is_finite() && (0.0..=180.0).contains(&v)) {
                return Err((name, format!("expected degrees in [0, 180], found {v}")));
            }
        }
        let bottom = self.missing_bottom + self.mono_bottom + self.partial_stereo_bottom;
        let top = self.missing_top + self.mono_top + self.partial_stereo_top;
        if bottom + top > 180.0 {
            return Err((
                "coverage bands (the six missing_/mono_/partial_stereo_ top and bottom *_coverage_in_degrees)",
                format!(
                    "bands overlap: bottom bands (missing + mono + partial stereo = {bottom}) and top bands ({top}) add up to more than 180 degrees"
                ),
            ));
        }
        if self.missing_bottom_depth + self.missing_top_depth > 180.0 {
            return Err((
                "missing_top_depth_coverage_in_degrees",
                format!(
                    "depth bands overlap: missing bottom ({}) + missing top ({}) > 180 degrees",
                    self.missing_bottom_depth, self.missing_top_depth
                ),
            ));
        }
        Ok(())
    }
}

/// A validated Jump stitch-metadata file (v1.x).
#[derive(Clone, Debug)]
pub struct RigMetadata {
    minor_version: u32,
    ipd: f64,
    rig_type: String,
    rig_id: String,
    coverage: Coverage,
    minimum_encodable_depth: f64,
    distortion_delta: f64,
    frames_per_second: f64,
    cameras: Vec<Camera>,
    /// Unknown top-level fields, kept and written back.
    extra: Map<String, Value>,
    /// Unknown fields per camera, kept and written back.
    camera_extra: Vec<Map<String, Value>>,
}

/// Where a value sits, for error messages.
struct Loc<'a> {
    path: &'a Path,
    camera: Option<(usize, Option<String>)>,
}

impl Loc<'_> {
    fn err(&self, field: &str, message: impl Into<String>) -> Error {
        let location = match &self.camera {
            None => format!("field `{field}`"),
            Some((i, Some(name))) => format!("camera {i} (\"{name}\"): field `{field}`"),
            Some((i, None)) => format!("camera {i}: field `{field}`"),
        };
        Error::field(self.path, location, message)
    }

    fn get<'v>(&self, obj: &'v Map<String, Value>, field: &str) -> Result<&'v Value> {
        obj.get(field)
            .ok_or_else(|| self.err(field, "missing (every v1 field must be present)"))
    }

    fn number(&self, obj: &Map<String, Value>, field: &str) -> Result<f64> {
        let v = self.get(obj, field)?;
        self.as_number(v, field)
    }

    fn as_number(&self, v: &Value, field: &str) -> Result<f64> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            Some(x) => Err(self.err(field, format!("expected a finite number, found {x}"))),
            None => Err(self.err(field, format!("expected a number, found {}", type_name(v)))),
        }
    }

    fn array<const N: usize>(&self, obj: &Map<String, Value>, field: &str) -> Result<[f64; N]> {
        let v = self.get(obj, field)?;
        let items = v.as_array().filter(|a| a.len() == N).ok_or_else(|| {
            self.err(
                field,
                format!("expected an array of {N} numbers, found {}", type_name(v)),
            )
        })?;
        let mut out = [0.0; N];
        for (o, item) in out.iter_mut().zip(items) {
            *o = self.as_number(item, field)?;
        }
        Ok(out)
    }

    fn string(&self, obj: &Map<String, Value>, field: &str) -> Result<String> {
        let v = self.get(obj, field)?;
        v.as_str()
            .map(str::to_owned)
            .ok_or_else(|| self.err(field, format!("expected a string, found {}", type_name(v))))
    }

    fn integer(&self, v: &Value, field: &str) -> Result<u32> {
        let x = self.as_number(v, field)?;
        if x.fract() != 0.0 || !(0.0..=u32::MAX as f64).contains(&x) {
            return Err(self.err(field, format!("expected a non-negative integer, found {x}")));
        }
        Ok(x as u32)
    }
}

fn type_name(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("the boolean {b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => format!("the string {s:?}"),
        Value::Array(a) => format!("an array of {} items", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

const TOP_FIELDS: [&str; 8] = [
    "major_version_number",
    "minor_version_number",
    "interpupillary_distance_in_meters",
    "rig_type",
    "rig_id",
    "minimum_encodable_depth_in_meters",
    "distortion_delta_in_meters",
    "frames_per_second",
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

impl RigMetadata {
    /// Reads and validates a metadata file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json_str(&text, path)
    }

    /// Parses and validates metadata JSON; `path` is only used in error messages.
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self> {
        // serde_json is built with `arbitrary_precision`, so a number too large for f64
        // (1e400) parses and reaches the finite check below, which names its field.
        let value: Value = serde_json::from_str(text).map_err(|e| Error::parse(path, e))?;
        Self::from_json(&value, path)
    }

    /// Validates a parsed metadata JSON value; `path` is only used in error messages.
    pub fn from_json(value: &Value, path: &Path) -> Result<Self> {
        let top = Loc { path, camera: None };
        let obj = value
            .as_object()
            .ok_or_else(|| Error::parse(path, "expected a JSON object at the top level"))?;
        let major = top.integer(
            top.get(obj, "major_version_number")?,
            "major_version_number",
        )?;
        if major != 1 {
            return Err(top.err(
                "major_version_number",
                format!("expected 1 (this reader knows v1.x), found {major}"),
            ));
        }
        let minor = top.integer(
            top.get(obj, "minor_version_number")?,
            "minor_version_number",
        )?;
        let ipd = top.number(obj, "interpupillary_distance_in_meters")?;
        if ipd < 0.0 {
            return Err(top.err(
                "interpupillary_distance_in_meters",
                format!("expected a non-negative distance, found {ipd}"),
            ));
        }
        let rig_type = top.string(obj, "rig_type")?;
        let rig_id = top.string(obj, "rig_id")?;
        let mut cov = [0.0; 8];
        for (c, name) in cov.iter_mut().zip(COVERAGE_FIELDS) {
            *c = top.number(obj, name)?;
        }
        let coverage = Coverage::from_array(cov);
        coverage.validate().map_err(|(f, m)| top.err(f, m))?;
        let minimum_encodable_depth = top.number(obj, "minimum_encodable_depth_in_meters")?;
        if minimum_encodable_depth <= 0.0 {
            return Err(top.err(
                "minimum_encodable_depth_in_meters",
                format!("expected a positive distance, found {minimum_encodable_depth}"),
            ));
        }
        let distortion_delta = top.number(obj, "distortion_delta_in_meters")?;
        if distortion_delta < 0.0 {
            return Err(top.err(
                "distortion_delta_in_meters",
                format!("expected a non-negative distance, found {distortion_delta}"),
            ));
        }
        let frames_per_second = top.number(obj, "frames_per_second")?;
        if frames_per_second <= 0.0 {
            return Err(top.err(
                "frames_per_second",
                format!("expected a positive rate, found {frames_per_second}"),
            ));
        }
        let cams_value = top.get(obj, "cameras")?;
        let cams = cams_value.as_array().ok_or_else(|| {
            top.err(
                "cameras",
                format!(
                    "expected an array of cameras, found {}",
                    type_name(cams_value)
                ),
            )
        })?;
        if cams.is_empty() {
            return Err(top.err("cameras", "expected at least one camera, found none"));
        }
        let mut cameras = Vec::with_capacity(cams.len());
        let mut camera_extra = Vec::with_capacity(cams.len());
        for (i, cv) in cams.iter().enumerate() {
            let (camera, extra) = parse_camera(cv, i, path)?;
            if let Some(j) = cameras
                .iter()
                .position(|c: &Camera| c.name() == camera.name())
            {
                return Err(Loc {
                    path,
                    camera: Some((i, Some(camera.name().to_owned()))),
                }
                .err(
                    "name",
                    format!("expected a unique name, but camera {j} has it too"),
                ));
            }
            cameras.push(camera);
            camera_extra.push(extra);
        }
        let extra = obj
            .iter()
            .filter(|(k, _)| {
                !TOP_FIELDS.contains(&k.as_str())
                    && !COVERAGE_FIELDS.contains(&k.as_str())
                    && k.as_str() != "cameras"
            })
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        Ok(RigMetadata {
            minor_version: minor,
            ipd,
            rig_type,
            rig_id,
            coverage,
            minimum_encodable_depth,
            distortion_delta,
            frames_per_second,
            cameras,
            extra,
            camera_extra,
        })
    }

    /// The metadata as JSON, every field present, in the spec's order, unknown fields last.
    pub fn to_json(&self) -> Value {
        let mut obj = Map::new();
        obj.insert("major_version_number".into(), json!(1));
        obj.insert("minor_version_number".into(), json!(self.minor_version));
        obj.insert("interpupillary_distance_in_meters".into(), json!(self.ipd));
        obj.insert("rig_type".into(), json!(self.rig_type));
        obj.insert("rig_id".into(), json!(self.rig_id));
        for (name, v) in COVERAGE_FIELDS.iter().zip(self.coverage.to_array()) {
            obj.insert((*name).into(), json!(v));
        }
        obj.insert(
            "minimum_encodable_depth_in_meters".into(),
            json!(self.minimum_encodable_depth),
        );
        obj.insert(
            "distortion_delta_in_meters".into(),
            json!(self.distortion_delta),
        );
        obj.insert("frames_per_second".into(), json!(self.frames_per_second));
        let cams = self
            .cameras
            .iter()
            .zip(&self.camera_extra)
            .map(|(c, extra)| {
                let i = c.intrinsics();
                let mut m = Map::new();
                m.insert("name".into(), json!(c.name()));
                m.insert("position".into(), json!(c.position().to_array()));
                m.insert("orientation".into(), json!(c.orientation().to_array()));
                m.insert("projection_type".into(), json!(c.projection().name()));
                m.insert("image_size".into(), json!(i.image_size));
                m.insert("principal_point".into(), json!(i.principal_point));
                m.insert("radial_distortion".into(), json!(i.radial_distortion));
                m.insert("focal_length".into(), json!(i.focal_length));
                m.extend(extra.clone());
                Value::Object(m)
            })
            .collect();
        obj.insert("cameras".into(), Value::Array(cams));
        obj.extend(self.extra.clone());
        Value::Object(obj)
    }

    /// The metadata as pretty-printed JSON text (with a final newline).
    pub fn to_json_string(&self) -> String {
        let mut s = serde_json::to_string_pretty(&self.to_json()).expect("JSON of plain values");
        s.push('\n');
        s
    }

    /// Writes the metadata to `path` atomically (temporary file, then rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, self.to_json_string().as_bytes())
    }

    /// `minor_version_number` (the major version is always 1).
    pub fn minor_version(&self) -> u32 {
        self.minor_version
    }
    /// `interpupillary_distance_in_meters`.
    pub fn ipd(&self) -> f64 {
        self.ipd
    }
    /// `rig_type`.
    pub fn rig_type(&self) -> &str {
        &self.rig_type
    }
    /// `rig_id`.
    pub fn rig_id(&self) -> &str {
        &self.rig_id
    }
    /// The coverage bands.
    pub fn coverage(&self) -> &Coverage {
        &self.coverage
    }
    /// `minimum_encodable_depth_in_meters`.
    pub fn minimum_encodable_depth(&self) -> f64 {
        self.minimum_encodable_depth
    }
    /// `distortion_delta_in_meters`.
    pub fn distortion_delta(&self) -> f64 {
        self.distortion_delta
    }
    /// `frames_per_second`.
    pub fn frames_per_second(&self) -> f64 {
        self.frames_per_second
    }
    /// The cameras, in file order.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }
    /// Unknown top-level fields that were kept.
    pub fn extra_fields(&self) -> &Map<String, Value> {
        &self.extra
    }

    /// A copy with another interpupillary distance and distortion delta (metres, >= 0), as
    /// `--ipd` and `--delta` set them.
    pub fn with_stereo(&self, ipd: f64, delta: f64) -> Result<Self> {
        if !(ipd.is_finite() && ipd >= 0.0) {
            return Err(Error::Invalid(format!(
                "--ipd: expected a non-negative distance in metres, found {ipd}"
            )));
        }
        if !(delta.is_finite() && delta >= 0.0) {
            return Err(Error::Invalid(format!(
                "--delta: expected a non-negative distance in metres, found {delta}"
            )));
        }
        let mut out = self.clone();
        out.ipd = ipd;
        out.distortion_delta = delta;
        Ok(out)
    }

    /// A copy restricted to the named cameras (in the order given). Errors name the first
    /// unknown camera and list the known ones.
    pub fn select_cameras(&self, names: &[String]) -> Result<Self> {
        let mut out = self.clone();
        out.cameras.clear();
        out.camera_extra.clear();
        for (k, name) in names.iter().enumerate() {
            if names[..k].contains(name) {
                return Err(Error::Invalid(format!(
                    "--cameras: {name:?} is named twice; expected each camera once"
                )));
            }
            let i = self
                .cameras
                .iter()
                .position(|c| c.name() == name)
                .ok_or_else(|| {
                    let known: Vec<_> = self.cameras.iter().map(|c| c.name()).collect();
                    Error::Invalid(format!(
                        "--cameras: no camera named {name:?} in rig {:?}; it has {}",
                        self.rig_id,
                        known.join(", ")
                    ))
                })?;
            out.cameras.push(self.cameras[i].clone());
            out.camera_extra.push(self.camera_extra[i].clone());
        }
        Ok(out)
    }
}

/// A camera's name becomes its capture directory (and an external stitcher's input
/// directory), so it must be one plain path component.
fn check_camera_name(name: &str) -> std::result::Result<(), &'static str> {
    if name.is_empty() || name == "." || name == ".." {
        return Err("expected a non-empty name other than \".\" and \"..\"");
    }
    if name
        .chars()
        .any(|c| c == '/' || c == '\\' || c.is_control())
    {
        return Err(
            "expected a name without '/', '\\' or control characters (it names a directory)",
        );
    }
    if ["rig.json", "truth.json", "trajectory.json", "plugin-run"].contains(&name) {
        return Err("expected a name other than those of rigtrace's own files in --out");
    }
    if name.len() > 200 {
        return Err("expected a name of at most 200 bytes (it names a directory)");
    }
    Ok(())
}

fn parse_camera(v: &Value, index: usize, path: &Path) -> Result<(Camera, Map<String, Value>)> {
    let mut loc = Loc {
        path,
        camera: Some((index, None)),
    };
    let obj = v.as_object().ok_or_else(|| {
        loc.err(
            "cameras",
            format!("expected a camera object, found {}", type_name(v)),
        )
    })?;
    let name = loc.string(obj, "name")?;
    if let Err(why) = check_camera_name(&name) {
        return Err(loc.err("name", format!("{why}, found {name:?}")));
    }
    loc.camera = Some((index, Some(name.clone())));
    let position = loc.array::<3>(obj, "position")?;
    let orientation = loc.array::<3>(obj, "orientation")?;
    let ptype = loc.string(obj, "projection_type")?;
    let projection = projection_by_name(&ptype).ok_or_else(|| {
        let known: Vec<_> = crate::camera::PROJECTIONS
            .iter()
            .map(|p| p.name())
            .collect();
        loc.err(
            "projection_type",
            format!("expected one of {}, found {ptype:?}", known.join(", ")),
        )
    })?;
    let size_v = loc.get(obj, "image_size")?;
    let size_items = size_v.as_array().filter(|a| a.len() == 2).ok_or_else(|| {
        loc.err(
            "image_size",
            format!("expected [width, height], found {}", type_name(size_v)),
        )
    })?;
    let image_size = [
        loc.integer(&size_items[0], "image_size")?,
        loc.integer(&size_items[1], "image_size")?,
    ];
    let principal_point = loc.array::<2>(obj, "principal_point")?;
    let radial_distortion = loc.array::<2>(obj, "radial_distortion")?;
    let focal_length = loc.number(obj, "focal_length")?;
    let camera = Camera::new(
        name,
        projection,
        DVec3::from_array(position),
        DVec3::from_array(orientation),
        Intrinsics {
            image_size,
            focal_length,
            principal_point,
            radial_distortion,
        },
    )
    .map_err(|(field, msg)| loc.err(field, msg))?;
    let extra = obj
        .iter()
        .filter(|(k, _)| !CAMERA_FIELDS.contains(&k.as_str()))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    Ok((camera, extra))
}
