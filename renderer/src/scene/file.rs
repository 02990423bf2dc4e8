//! The scene TOML format (documented for users in `scenes/README.md`). Unknown keys are errors,
//! so a typo stops the load with the file, line and key. Paths resolve relative to the scene
//! file's directory. Coordinates are world coordinates: metres, +y down.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{EulerRot, Mat4, Quat, Vec3};
use serde::Deserialize;

use super::animation::{AnimationChoice, Playback};
use super::{
    AlphaMode, ColorSource, Cutout, Environment, Glossy, Key, Light, Material, NormalMap, Rgb,
    Scene, Spot, TextureMap, Track, Wrap, shapes, world_from_y_up,
};
use crate::error::{Error, Result};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    environment: Option<EnvSpec>,
    #[serde(default, rename = "material")]
    materials: Vec<MaterialSpec>,
    #[serde(default, rename = "object")]
    objects: Vec<ObjectSpec>,
    #[serde(default, rename = "light")]
    lights: Vec<LightSpec>,
    rig: Option<RigSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RigSpec {
    keyframes: Vec<KeySpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct KeySpec {
    time: f64,
    #[serde(default)]
    position: [f64; 3],
    #[serde(default)]
    rotation_deg: [f64; 3],
}

/// Rotation of `rotation_deg = [rx, ry, rz]`: about x, then y, then z (R = Rz Ry Rx).
fn euler_deg(r: [f64; 3]) -> glam::DQuat {
    let r = r.map(f64::to_radians);
    glam::DQuat::from_euler(EulerRot::ZYX, r[2], r[1], r[0])
}

fn track(path: &Path, loc: &str, keys: &[KeySpec]) -> Result<Track> {
    for (i, k) in keys.iter().enumerate() {
        let vals = [
            k.time,
            k.position[0],
            k.position[1],
            k.position[2],
            k.rotation_deg[0],
            k.rotation_deg[1],
            k.rotation_deg[2],
        ];
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(Error::field(
                path,
                format!("{loc} keyframe {i}"),
                format!("expected finite numbers, found {vals:?}"),
            ));
        }
        // The keys bound every position between them (linear interpolation, held before
        // the first and after the last).
        if k.position.iter().any(|v| v.abs() > f64::from(super::FAR)) {
            return Err(Error::field(
                path,
                format!("{loc} keyframe {i}: field `position`"),
                format!(
                    "expected a position within {:e} m of the origin along each axis, found {:?}",
                    super::FAR,
                    k.position
                ),
            ));
        }
    }
    Track::new(
        keys.iter()
            .map(|k| Key {
                time: k.time,
                position: glam::DVec3::from_array(k.position),
                rotation: euler_deg(k.rotation_deg),
            })
            .collect(),
    )
    .map_err(|m| Error::field(path, format!("{loc}: field `keyframes`"), m))
}

/// `[environment]`: `type` says which of the fields it takes (checked by [`check_fields`]).
/// A flat struct rather than an enum tagged by `type`: serde buffers a tagged enum's fields,
/// and its errors then lose the line and the key.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvSpec {
    #[serde(rename = "type")]
    kind: String,
    /// constant
    color: Option<Rgb>,
    /// sky
    zenith: Option<Rgb>,
    horizon: Option<Rgb>,
    ground: Option<Rgb>,
    /// map
    path: Option<String>,
    intensity: Option<f32>,
    rotation_deg: Option<f32>,
}

/// Checks the fields of a section tagged by `type` (`what`, e.g. "a sky environment"):
/// every name of `required` is present and no present field is outside `required` and
/// `optional`. `fields` lists each field the section may hold with whether it is present.
fn check_fields(
    path: &Path,
    loc: &dyn Fn(&str) -> String,
    what: &str,
    fields: &[(&str, bool)],
    required: &[&str],
    optional: &[&str],
) -> Result<()> {
    for (f, present) in fields {
        if *present && !required.contains(f) && !optional.contains(f) {
            return Err(Error::field(path, loc(f), format!("{what} takes no `{f}`")));
        }
        if !*present && required.contains(f) {
            return Err(Error::field(
                path,
                loc(f),
                format!("missing: {what} needs `{f}`"),
            ));
        }
    }
    Ok(())
}

/// The `type` of a tagged section is one of `known`.
fn check_type(path: &Path, loc: String, kind: &str, known: &[&str]) -> Result<()> {
    if known.contains(&kind) {
        return Ok(());
    }
    Err(Error::field(
        path,
        loc,
        format!("expected one of {}, found {kind:?}", known.join(", ")),
    ))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PatternSpec {
    color2: Rgb,
    scale: f32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialSpec {
    name: String,
    #[serde(rename = "type")]
    kind: String,
    color: Option<Rgb>,
    texture: Option<String>,
    checker: Option<PatternSpec>,
    noise: Option<PatternSpec>,
    emission: Option<Rgb>,
    strength: Option<f32>,
    roughness: Option<f32>,
    specular: Option<f32>,
    metallic: Option<f32>,
    normal_map: Option<String>,
    normal_scale: Option<f32>,
    opacity: Option<f32>,
}

/// `scale`: one factor or three. (Untagged, serde's error for anything else would not say
/// what was expected; the value is read as TOML and converted by [`scale_of`].)
type Scale = toml::Value;

/// The factors of a `scale` value: a number, or an array of three numbers.
fn scale_of(v: &toml::Value) -> std::result::Result<Vec3, String> {
    let number = |v: &toml::Value| match v {
        toml::Value::Float(f) => Some(*f as f32),
        toml::Value::Integer(i) => Some(*i as f32),
        _ => None,
    };
    let found = || format!("expected a number or [sx, sy, sz], found {v}");
    match v {
        toml::Value::Array(a) if a.len() == 3 => {
            let f: Option<Vec<f32>> = a.iter().map(number).collect();
            f.map(|f| Vec3::new(f[0], f[1], f[2])).ok_or_else(found)
        }
        other => number(other).map(Vec3::splat).ok_or_else(found),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectSpec {
    name: String,
    shape: String,
    size: Option<Vec<f32>>,
    radius: Option<f32>,
    segments: Option<u32>,
    file: Option<String>,
    y_up: Option<bool>,
    material: Option<String>,
    #[serde(default)]
    position: [f32; 3],
    #[serde(default)]
    rotation_deg: [f32; 3],
    scale: Option<Scale>,
    keyframes: Option<Vec<KeySpec>>,
    animation: Option<AnimationSpec>,
    animation_loop: Option<bool>,
}

/// A glTF mesh's `animation`: `true` (all, the default), `false` (none), a name or an index.
#[derive(Deserialize)]
#[serde(untagged)]
enum AnimationSpec {
    Play(bool),
    Index(i64),
    Name(String),
}

/// `[[light]]`: `type` says which of the fields it takes, as for [`EnvSpec`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LightSpec {
    #[serde(rename = "type")]
    kind: String,
    /// point
    position: Option<[f32; 3]>,
    intensity: Option<Rgb>,
    /// directional (and a spot light's axis)
    direction: Option<[f32; 3]>,
    irradiance: Option<Rgb>,
    /// spot
    outer_cone_deg: Option<f32>,
    inner_cone_deg: Option<f32>,
}

/// Loads a scene TOML file; relative paths in it resolve against its directory.
pub fn load(path: &Path) -> Result<Scene> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    load_str(&text, path, Some(&dir))
}

/// Parses scene TOML text. `path` names the source in errors; `base_dir` resolves relative
/// asset paths (`None`: the scene may not reference files, as for the embedded default).
pub fn load_str(text: &str, path: &Path, base_dir: Option<&Path>) -> Result<Scene> {
    let spec: SceneFile = toml::from_str(text).map_err(|e| Error::parse(path, e))?;
    let mut scene = Scene::empty(path);
    let resolve = |field: &str, rel: &str| -> Result<PathBuf> {
        let dir = base_dir
            .ok_or_else(|| Error::field(path, field, "an embedded scene cannot reference files"))?;
        let p = dir.join(rel);
        if !p.exists() {
            return Err(Error::field(
                path,
                field,
                format!("expected an existing file, {} does not exist", p.display()),
            ));
        }
        Ok(p)
    };
    let finite = |field: String, vals: &[f32]| -> Result<()> {
        if vals.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(Error::field(
                path,
                field,
                format!("expected finite numbers, found {vals:?}"),
            ))
        }
    };
    let non_negative = |field: String, c: &Rgb| -> Result<()> {
        if c.iter().all(|v| v.is_finite() && *v >= 0.0) {
            Ok(())
        } else {
            Err(Error::field(
                path,
                field,
                format!("expected non-negative colour values, found {c:?}"),
            ))
        }
    };

    if let Some(env) = spec.environment {
        let loc = |f: &str| format!("[environment]: field `{f}`");
        check_type(path, loc("type"), &env.kind, &["constant", "sky", "map"])?;
        let what = format!("a {} environment", env.kind);
        let fields = [
            ("color", env.color.is_some()),
            ("zenith", env.zenith.is_some()),
            ("horizon", env.horizon.is_some()),
            ("ground", env.ground.is_some()),
            ("path", env.path.is_some()),
            ("intensity", env.intensity.is_some()),
            ("rotation_deg", env.rotation_deg.is_some()),
        ];
        let (required, optional): (&[&str], &[&str]) = match env.kind.as_str() {
            "constant" => (&["color"], &[]),
            "sky" => (&["zenith", "horizon", "ground"], &[]),
            _ => (&["path"], &["intensity", "rotation_deg"]),
        };
        check_fields(path, &loc, &what, &fields, required, optional)?;
        let checked = "checked by check_fields";
        scene.environment = match env.kind.as_str() {
            "constant" => {
                let color = env.color.expect(checked);
                non_negative(loc("color"), &color)?;
                Environment::Constant(color)
            }
            "sky" => {
                let (zenith, horizon, ground) = (
                    env.zenith.expect(checked),
                    env.horizon.expect(checked),
                    env.ground.expect(checked),
                );
                for (n, c) in [
                    ("zenith", &zenith),
                    ("horizon", &horizon),
                    ("ground", &ground),
                ] {
                    non_negative(loc(n), c)?;
                }
                Environment::Sky {
                    zenith,
                    horizon,
                    ground,
                }
            }
            _ => {
                let (intensity, rotation_deg) = (
                    env.intensity.unwrap_or(1.0),
                    env.rotation_deg.unwrap_or(0.0),
                );
                if !(intensity.is_finite() && intensity >= 0.0) {
                    return Err(Error::field(
                        path,
                        loc("intensity"),
                        format!("expected a non-negative factor, found {intensity}"),
                    ));
                }
                finite(loc("rotation_deg"), &[rotation_deg])?;
                let p = resolve(&loc("path"), env.path.as_deref().expect(checked))?;
                let image = crate::io::read_exr_rgb(&p).map_err(|e| {
                    Error::field(
                        path,
                        loc("path"),
                        format!("could not be read as an OpenEXR colour image: {e}"),
                    )
                })?;
                Environment::Map {
                    image,
                    intensity,
                    rotation: rotation_deg.to_radians(),
                }
            }
        };
    }

    let mut by_name: HashMap<String, u32> = HashMap::new();
    for (i, m) in spec.materials.iter().enumerate() {
        let loc = |f: &str| format!("material {i} (\"{}\"): field `{f}`", m.name);
        // The image that field `field` names, read by `read` into the scene's textures, as a
        // map that repeats.
        let image_map = |scene: &mut Scene,
                         field: &str,
                         file: &str,
                         read: fn(&Path) -> Result<crate::io::RgbImage>|
         -> Result<TextureMap> {
            let image = read(&resolve(&loc(field), file)?).map_err(|e| {
                Error::field(
                    path,
                    loc(field),
                    format!("could not be read as a PNG or JPEG image: {e}"),
                )
            })?;
            scene.textures.push(image);
            let index = (scene.textures.len() - 1) as u32;
            Ok(TextureMap::new(index, [Wrap::Repeat; 2]))
        };
        if by_name.contains_key(&m.name) {
            return Err(Error::field(
                path,
                loc("name"),
                "expected a unique material name",
            ));
        }
        let color = m.color.unwrap_or(if m.kind == "emissive" {
            [0.0; 3]
        } else {
            [0.8; 3]
        });
        non_negative(loc("color"), &color)?;
        let patterns = [
            ("texture", m.texture.is_some()),
            ("checker", m.checker.is_some()),
            ("noise", m.noise.is_some()),
        ];
        if let Some((second, _)) = patterns.iter().filter(|p| p.1).nth(1) {
            return Err(Error::field(
                path,
                loc(second),
                "expected at most one of `texture`, `checker` and `noise`",
            ));
        }
        let base = if let Some(tex) = &m.texture {
            ColorSource::Texture {
                map: image_map(&mut scene, "texture", tex, crate::io::read_ldr_as_linear)?,
                tint: m.color.unwrap_or([1.0; 3]),
            }
        } else if let Some(pat) = m.checker.as_ref().or(m.noise.as_ref()) {
            non_negative(loc("color2"), &pat.color2)?;
            if !(pat.scale > 0.0 && pat.scale.is_finite()) {
                return Err(Error::field(
                    path,
                    loc("scale"),
                    format!("expected a positive size in metres, found {}", pat.scale),
                ));
            }
            if m.checker.is_some() {
                ColorSource::Checker {
                    a: color,
                    b: pat.color2,
                    scale: pat.scale,
                }
            } else {
                ColorSource::Noise {
                    a: color,
                    b: pat.color2,
                    scale: pat.scale,
                }
            }
        } else {
            ColorSource::Constant(color)
        };
        let mut material = Material {
            name: m.name.clone(),
            base,
            emission: [0.0; 3],
            emission_map: None,
            glossy: None,
            cutout: None,
            normal_map: None,
            unlit: false,
        };
        match m.kind.as_str() {
            "diffuse" => {}
            "glossy" => {
                let roughness = m.roughness.unwrap_or(0.2);
                let specular = m.specular.unwrap_or(0.04);
                if !(roughness > 0.0 && roughness <= 1.0) {
                    return Err(Error::field(
                        path,
                        loc("roughness"),
                        format!("expected a number in (0, 1], found {roughness}"),
                    ));
                }
                if !(0.0..=1.0).contains(&specular) {
                    return Err(Error::field(
                        path,
                        loc("specular"),
                        format!("expected a number in [0, 1], found {specular}"),
                    ));
                }
                let metallic = m.metallic.unwrap_or(0.0);
                if !(0.0..=1.0).contains(&metallic) {
                    return Err(Error::field(
                        path,
                        loc("metallic"),
                        format!("expected a number in [0, 1], found {metallic}"),
                    ));
                }
                material.glossy = Some(Glossy::new(roughness, specular, metallic, None));
            }
            "emissive" => {
                let e = m.emission.ok_or_else(|| {
                    Error::field(
                        path,
                        loc("emission"),
                        "missing: an emissive material needs `emission = [r, g, b]`",
                    )
                })?;
                non_negative(loc("emission"), &e)?;
                let strength = m.strength.unwrap_or(1.0);
                if !(strength >= 0.0 && strength.is_finite()) {
                    return Err(Error::field(
                        path,
                        loc("strength"),
                        format!("expected a non-negative number, found {strength}"),
                    ));
                }
                material.emission = e.map(|x| x * strength);
            }
            "unlit" => {
                if m.normal_map.is_some() {
                    return Err(Error::field(
                        path,
                        loc("normal_map"),
                        "an \"unlit\" material reflects no light, so a normal map would do nothing",
                    ));
                }
                material.unlit = true;
            }
            other => {
                return Err(Error::field(
                    path,
                    loc("type"),
                    format!(
                        "expected \"diffuse\", \"glossy\", \"emissive\" or \"unlit\", found {other:?}"
                    ),
                ));
            }
        }
        if let Some(file) = &m.normal_map {
            let scale = m.normal_scale.unwrap_or(1.0);
            if !scale.is_finite() {
                return Err(Error::field(
                    path,
                    loc("normal_scale"),
                    format!("expected a finite number, found {scale}"),
                ));
            }
            material.normal_map = Some(NormalMap {
                map: image_map(&mut scene, "normal_map", file, crate::io::read_ldr_as_data)?,
                scale,
            });
        } else if m.normal_scale.is_some() {
            return Err(Error::field(
                path,
                loc("normal_scale"),
                "only a material with a `normal_map` takes it",
            ));
        }
        if let Some(alpha) = m.opacity {
            if !(0.0..=1.0).contains(&alpha) {
                return Err(Error::field(
                    path,
                    loc("opacity"),
                    format!("expected a number in [0, 1], found {alpha}"),
                ));
            }
            material.cutout = (alpha < 1.0).then_some(Cutout {
                alpha,
                map: None,
                mode: AlphaMode::Blend,
            });
        }
        // Fields that only one type of material takes.
        for (kind, takes, fields) in [
            (
                "glossy",
                "a \"glossy\" material takes `roughness`, `specular` and `metallic`",
                &[
                    ("roughness", m.roughness.is_some()),
                    ("specular", m.specular.is_some()),
                    ("metallic", m.metallic.is_some()),
                ][..],
            ),
            (
                "emissive",
                "an \"emissive\" material takes `emission` and `strength`",
                &[
                    ("emission", m.emission.is_some()),
                    ("strength", m.strength.is_some()),
                ],
            ),
        ] {
            if let Some((field, _)) = fields.iter().find(|f| f.1 && m.kind != kind) {
                return Err(Error::field(path, loc(field), format!("only {takes}")));
            }
        }
        let id = scene.add_material(material);
        by_name.insert(m.name.clone(), id);
    }

    let mut default_material = None;
    for (i, o) in spec.objects.iter().enumerate() {
        let loc = |f: &str| format!("object {i} (\"{}\"): field `{f}`", o.name);
        finite(loc("position"), &o.position)?;
        finite(loc("rotation_deg"), &o.rotation_deg)?;
        let scale = match &o.scale {
            None => Vec3::ONE,
            Some(v) => scale_of(v).map_err(|e| Error::field(path, loc("scale"), e))?,
        };
        if !scale.is_finite() || scale.min_element() <= 0.0 {
            return Err(Error::field(
                path,
                loc("scale"),
                format!("expected positive scale factors, found {scale}"),
            ));
        }
        let r = o.rotation_deg.map(f32::to_radians);
        let moving = match &o.keyframes {
            Some(keys) => {
                if o.position != [0.0; 3] || o.rotation_deg != [0.0; 3] {
                    return Err(Error::field(
                        path,
                        loc("keyframes"),
                        "expected either keyframes or position/rotation_deg, not both",
                    ));
                }
                Some(track(path, &format!("object {i} (\"{}\")", o.name), keys)?)
            }
            None => None,
        };
        let world_from_local = Mat4::from_scale_rotation_translation(
            scale,
            Quat::from_euler(EulerRot::ZYX, r[2], r[1], r[0]),
            Vec3::from_array(o.position),
        );
        let (first_triangle, first_light) = (scene.triangles.len(), scene.lights.len());
        // A shape that its size, scale and position put beyond `FAR`.
        let far = |field: String, p: Vec3| {
            Error::field(
                path,
                field,
                format!("{}, with its scale and position", super::far_vertex(p)),
            )
        };
        let material = match &o.material {
            Some(name) => Some(*by_name.get(name).ok_or_else(|| {
                let mut known: Vec<_> = by_name.keys().cloned().collect();
                known.sort();
                Error::field(
                    path,
                    loc("material"),
                    if known.is_empty() {
                        format!("found {name:?}, but the file declares no [[material]]")
                    } else {
                        format!(
                            "expected the name of a [[material]] ({}), found {name:?}",
                            known.join(", ")
                        )
                    },
                )
            })?),
            None => None,
        };
        let mut material_or_default = |scene: &mut Scene| {
            material.unwrap_or_else(|| {
                *default_material.get_or_insert_with(|| {
                    scene.add_material(Material::diffuse("default", [0.7; 3]))
                })
            })
        };
        let size = |n: usize| -> Result<Vec<f32>> {
            let s = o.size.clone().ok_or_else(|| {
                Error::field(
                    path,
                    loc("size"),
                    format!(
                        "missing: a {} needs `size` with {n} numbers (metres)",
                        o.shape
                    ),
                )
            })?;
            if s.len() != n || s.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(Error::field(
                    path,
                    loc("size"),
                    format!("expected {n} positive numbers (metres), found {s:?}"),
                ));
            }
            Ok(s)
        };
        let unexpected = |fields: &[(&str, bool)]| -> Result<()> {
            for (f, present) in fields {
                if *present {
                    return Err(Error::field(
                        path,
                        loc(f),
                        format!("a {} takes no `{f}`", o.shape),
                    ));
                }
            }
            Ok(())
        };
        match o.shape.as_str() {
            "plane" | "box" => {
                unexpected(&[
                    ("radius", o.radius.is_some()),
                    ("segments", o.segments.is_some()),
                    ("file", o.file.is_some()),
                    ("y_up", o.y_up.is_some()),
                    ("animation", o.animation.is_some()),
                    ("animation_loop", o.animation_loop.is_some()),
                ])?;
                let id = scene.add_object(&o.name);
                let m = material_or_default(&mut scene);
                let tris = if o.shape == "plane" {
                    let s = size(2)?;
                    shapes::plane([s[0], s[1]], m, id)
                } else {
                    let s = size(3)?;
                    shapes::cuboid([s[0], s[1], s[2]], m, id)
                };
                scene
                    .add_local_triangles(tris, world_from_local)
                    .map_err(|p| far(loc("size"), p))?;
            }
            "sphere" => {
                unexpected(&[
                    ("size", o.size.is_some()),
                    ("file", o.file.is_some()),
                    ("y_up", o.y_up.is_some()),
                    ("animation", o.animation.is_some()),
                    ("animation_loop", o.animation_loop.is_some()),
                ])?;
                let radius = o.radius.ok_or_else(|| {
                    Error::field(
                        path,
                        loc("radius"),
                        "missing: a sphere needs `radius` (metres)",
                    )
                })?;
                if !(radius > 0.0 && radius.is_finite()) {
                    return Err(Error::field(
                        path,
                        loc("radius"),
                        format!("expected a positive radius, found {radius}"),
                    ));
                }
                let segments = o.segments.unwrap_or(96);
                if !(8..=4096).contains(&segments) {
                    return Err(Error::field(
                        path,
                        loc("segments"),
                        format!("expected 8 to 4096 triangles around, found {segments}"),
                    ));
                }
                let id = scene.add_object(&o.name);
                let m = material_or_default(&mut scene);
                scene
                    .add_local_triangles(shapes::sphere(radius, segments, m, id), world_from_local)
                    .map_err(|p| far(loc("radius"), p))?;
            }
            "mesh" => {
                unexpected(&[
                    ("size", o.size.is_some()),
                    ("radius", o.radius.is_some()),
                    ("segments", o.segments.is_some()),
                ])?;
                let rel = o.file.as_ref().ok_or_else(|| {
                    Error::field(
                        path,
                        loc("file"),
                        "missing: a mesh needs `file` (an .obj, .gltf or .glb path)",
                    )
                })?;
                let ext = Path::new(rel)
                    .extension()
                    .and_then(|e| e.to_str())
                    .unwrap_or("");
                if !["obj", "gltf", "glb"].contains(&ext.to_ascii_lowercase().as_str()) {
                    return Err(Error::field(
                        path,
                        loc("file"),
                        format!("expected an .obj, .gltf or .glb file, found {rel:?}"),
                    ));
                }
                let p = resolve(&loc("file"), rel)?;
                let asset = if o.y_up.unwrap_or(true) {
                    world_from_y_up()
                } else {
                    Mat4::IDENTITY
                };
                if ext.eq_ignore_ascii_case("obj") {
                    for (field, given) in [
                        ("animation", o.animation.is_some()),
                        ("animation_loop", o.animation_loop.is_some()),
                    ] {
                        if given {
                            return Err(Error::field(
                                path,
                                loc(field),
                                format!(
                                    "{rel:?} is an OBJ file, which has no animations; expected a glTF file"
                                ),
                            ));
                        }
                    }
                }
                let animation = match &o.animation {
                    None => AnimationChoice::All,
                    Some(AnimationSpec::Play(true)) => AnimationChoice::All,
                    Some(AnimationSpec::Play(false)) => AnimationChoice::None,
                    Some(AnimationSpec::Name(n)) => AnimationChoice::Named(n.clone()),
                    Some(AnimationSpec::Index(i)) => match usize::try_from(*i) {
                        Ok(i) => AnimationChoice::Index(i),
                        Err(_) => {
                            return Err(Error::field(
                                path,
                                loc("animation"),
                                format!(
                                    "expected an animation's name, its index (from 0), true or false, found {i}"
                                ),
                            ));
                        }
                    },
                };
                let playback = Playback {
                    choice: animation,
                    looped: o.animation_loop.unwrap_or(false),
                };
                scene
                    .add_mesh_file(&p, &o.name, world_from_local * asset, material, &playback)
                    .map_err(|e| match e {
                        // The chosen animation is not in the file.
                        Error::Field {
                            path: mesh,
                            location,
                            message,
                        } if location == "animation" && mesh == p => {
                            Error::field(path, loc("animation"), message)
                        }
                        e => e,
                    })?;
            }
            other => {
                return Err(Error::field(
                    path,
                    loc("shape"),
                    format!("expected \"plane\", \"box\", \"sphere\" or \"mesh\", found {other:?}"),
                ));
            }
        }
        if let Some(track) = moving {
            scene.add_track(track, first_triangle, first_light, &o.name);
        }
    }
    if let Some(rig) = &spec.rig {
        scene.rig_track = Some(track(path, "rig", &rig.keyframes)?);
    }

    for (i, l) in spec.lights.iter().enumerate() {
        let loc = |f: &str| format!("light {i}: field `{f}`");
        check_type(
            path,
            loc("type"),
            &l.kind,
            &["point", "spot", "directional"],
        )?;
        let fields = [
            ("position", l.position.is_some()),
            ("intensity", l.intensity.is_some()),
            ("direction", l.direction.is_some()),
            ("irradiance", l.irradiance.is_some()),
            ("outer_cone_deg", l.outer_cone_deg.is_some()),
            ("inner_cone_deg", l.inner_cone_deg.is_some()),
        ];
        let (required, optional): (&[&str], &[&str]) = match l.kind.as_str() {
            "point" => (&["position", "intensity"], &[]),
            "spot" => (
                &["position", "intensity", "direction", "outer_cone_deg"],
                &["inner_cone_deg"],
            ),
            _ => (&["direction", "irradiance"], &[]),
        };
        let what = format!("a {} light", l.kind);
        check_fields(path, &loc, &what, &fields, required, optional)?;
        let checked = "checked by check_fields";
        let direction = || -> Result<Vec3> {
            let direction = l.direction.expect(checked);
            let d = Vec3::from_array(direction);
            if !(d.is_finite() && d.length() > 0.0) {
                return Err(Error::field(
                    path,
                    loc("direction"),
                    format!("expected a non-zero direction, found {direction:?}"),
                ));
            }
            Ok(d.normalize())
        };
        let light = match l.kind.as_str() {
            "point" | "spot" => {
                let (position, intensity) =
                    (l.position.expect(checked), l.intensity.expect(checked));
                finite(loc("position"), &position)?;
                non_negative(loc("intensity"), &intensity)?;
                let spot = match l.outer_cone_deg {
                    None => None,
                    Some(outer) => {
                        let inner = l.inner_cone_deg.unwrap_or(0.0);
                        if !(outer > 0.0 && outer <= 90.0) {
                            return Err(Error::field(
                                path,
                                loc("outer_cone_deg"),
                                format!("expected a half-angle in (0, 90] degrees, found {outer}"),
                            ));
                        }
                        if !(inner >= 0.0 && inner <= outer) {
                            return Err(Error::field(
                                path,
                                loc("inner_cone_deg"),
                                format!(
                                    "expected a half-angle in [0, outer_cone_deg = {outer}] \
                                     degrees, found {inner}"
                                ),
                            ));
                        }
                        Some(Spot::new(
                            direction()?,
                            inner.to_radians(),
                            outer.to_radians(),
                        ))
                    }
                };
                Light::Point {
                    position: Vec3::from_array(position),
                    intensity,
                    spot,
                    range: None,
                }
            }
            _ => {
                let irradiance = l.irradiance.expect(checked);
                let direction = direction()?;
                non_negative(loc("irradiance"), &irradiance)?;
                Light::Directional {
                    direction,
                    irradiance,
                }
            }
        };
        scene.lights.push(light);
    }
    scene.set_time(0.0)?;
    Ok(scene)
}
