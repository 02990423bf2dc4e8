//! Scenes: triangles in world space (metres, +y down) with materials, lights and an
//! environment. Loaded from a scene TOML file ([`file`](mod@file), documented in `scenes/README.md`) or a
//! bare OBJ/glTF/GLB mesh, which gets the default setup of [`Scene::load`].
//!
//! Objects are numbered from 1 in the order they are added; object id 0 means "nothing".

pub mod animation;
pub mod file;
mod gltf_load;
mod obj_load;
pub mod shapes;

use std::path::{Path, PathBuf};

use std::ops::Range;

use glam::{DAffine3, DQuat, DVec3, Mat3, Mat4, Vec2, Vec3, Vec4};

use crate::error::{Error, Result};
use crate::io::RgbImage;
use animation::{Morph, Motion, Playback, Skin};

/// Linear RGB.
pub type Rgb = [f32; 3];

/// The farthest a vertex may lie from the world's origin along any axis, metres (a million
/// kilometres): a triangle's edges then stay under 3.5e9 m, and the squared length of their
/// cross product, which its normal and area take, under f32's 3.4e38. (f32's steps there are
/// 64 m: the bound catches overflow, not the loss of precision long before it.)
pub const FAR: f32 = 1e9;

/// Whether `p` lies within [`FAR`] along every axis (false at NaN, which glam's
/// `max_element` would pass over in x and y).
pub(crate) fn within_far(p: Vec3) -> bool {
    p.is_finite() && p.abs().max_element() <= FAR
}

/// The error of a vertex that [`Scene::add_local_triangles`] found beyond [`FAR`].
pub(crate) fn far_vertex(p: Vec3) -> String {
    format!(
        "a vertex lands at {p} in the world: expected every vertex within {FAR:e} m of the origin"
    )
}

/// One triangle with its shading attributes, world space.
#[derive(Clone, Copy, Debug)]
pub struct Triangle {
    /// Vertex positions, metres.
    pub p: [Vec3; 3],
    /// Unit shading normals at the vertices (the geometric normal where the asset has none).
    pub n: [Vec3; 3],
    /// Texture coordinates, (0, 0) at the top-left of a texture image.
    pub uv: [Vec2; 3],
    /// Index into [`Scene::materials`].
    pub material: u32,
    /// Object id (1-based index into [`Scene::objects`]).
    pub object: u32,
}

/// Where a material's base colour comes from.
#[derive(Clone, Debug)]
pub enum ColorSource {
    /// One colour.
    Constant(Rgb),
    /// An image texture looked up by UV, times a tint.
    Texture {
        /// The image and how it is looked up.
        map: TextureMap,
        /// Multiplies the texture.
        tint: Rgb,
    },
    /// A 3D checkerboard in world space with cubes of `scale` metres.
    Checker {
        /// Colour of even cells.
        a: Rgb,
        /// Colour of odd cells.
        b: Rgb,
        /// Cell size, metres.
        scale: f32,
    },
    /// 3D value noise in world space (features about `scale` metres), blending two colours:
    /// texture everywhere, for stereo matching.
    Noise {
        /// First colour.
        a: Rgb,
        /// Second colour.
        b: Rgb,
        /// Feature size, metres.
        scale: f32,
    },
}

/// A surface material: a Lambertian base, optionally a glossy coat, optionally emission.
#[derive(Clone, Debug)]
pub struct Material {
    /// Name (from the scene file or asset).
    pub name: String,
    /// Diffuse albedo.
    pub base: ColorSource,
    /// Emitted radiance (W / (sr m^2), linear RGB). Zero for non-emitters.
    pub emission: Rgb,
    /// An image that multiplies `emission`, looked up by UV (glTF's `emissiveTexture`). The
    /// emitters are picked for light samples by `emission` alone, and the image's light
    /// counted where it is sampled.
    pub emission_map: Option<TextureMap>,
    /// Glossy coat, if any.
    pub glossy: Option<Glossy>,
    /// Where the surface is cut away or semi-transparent (glTF's alpha modes MASK and
    /// BLEND), if anywhere.
    pub cutout: Option<Cutout>,
    /// A tangent-space normal map that tilts the shading normal (glTF's `normalTexture`).
    pub normal_map: Option<NormalMap>,
    /// glTF's `KHR_materials_unlit`: the surface reflects no light and shows its base colour
    /// (times its vertex colours) as radiance to every ray that meets it, camera or bounce.
    /// It is not a light: no light sample picks it, so it lights other surfaces only through
    /// the bounces that meet it. It still casts shadows.
    pub unlit: bool,
}

/// glTF's `normalTexture`: per texel, a unit normal in the surface's tangent frame, x toward
/// increasing u (the image's right), y toward decreasing v (the image's up, since v runs down
/// the image), z along the interpolated normal, stored as `(n + 1) / 2` in red, green and blue
/// (linear). It tilts the shading normal only; the truth passes keep the geometric normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalMap {
    /// The image (linear) and how it is looked up.
    pub map: TextureMap,
    /// Multiplies the decoded normal's x and y before it is renormalised (glTF's `scale`).
    pub scale: f32,
}

/// The window of a point light with `range` at distance `d` (both metres):
/// `clamp(1 - (d / range)^4, 0, 1)`, 1 at the light and 0 from `range` on, the falloff that
/// `KHR_lights_punctual` recommends on top of the inverse square law (and the glTF sample
/// viewer uses; the squared window of some engines is darker inside the range).
pub fn range_window(range: f32, d: f32) -> f32 {
    let r = d / range;
    (1.0 - r * r * r * r).clamp(0.0, 1.0)
}

/// The tangent frame of a triangle with corners `p` and texture coordinates `uv` about the unit
/// normal `n`: `(tangent, bitangent)`, unit and orthogonal to `n`, the tangent along increasing
/// u (`dp/du` with `n`'s part removed) and the bitangent along decreasing v (`-dp/dv`, made
/// orthogonal to `n` and the tangent). This is MikkTSpace's per-triangle tangent without its
/// averaging over the triangles that share a vertex. `None` where the texture coordinates are
/// degenerate (zero area in uv) or `dp/du` lies along `n`.
pub fn tangent_frame(p: &[Vec3; 3], uv: &[Vec2; 3], n: Vec3) -> Option<(Vec3, Vec3)> {
    let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
    let (d1, d2) = (uv[1] - uv[0], uv[2] - uv[0]);
    let det = d1.x * d2.y - d2.x * d1.y;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let dpdu = (e1 * d2.y - e2 * d1.y) / det;
    let dpdv = (e2 * d1.x - e1 * d2.x) / det;
    let tangent = (dpdu - n * n.dot(dpdu)).normalize_or_zero();
    let up = -dpdv;
    let bitangent = (up - n * n.dot(up) - tangent * tangent.dot(up)).normalize_or_zero();
    (tangent != Vec3::ZERO && bitangent != Vec3::ZERO).then_some((tangent, bitangent))
}

/// A surface that is partly not there, by its alpha (glTF's alpha modes MASK and BLEND):
/// where it is not, every ray (camera, truth, bounce and shadow rays) passes through it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cutout {
    /// The alpha, or the factor that multiplies `map`'s.
    pub alpha: f32,
    /// An image of alpha, looked up by UV (its `texture` an index into [`Scene::alpha_maps`]).
    pub map: Option<TextureMap>,
    /// How the alpha decides where the surface is.
    pub mode: AlphaMode,
}

/// How a [`Cutout`]'s alpha decides where its surface is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AlphaMode {
    /// glTF's MASK: not there where the alpha is below `cutoff`, there elsewhere.
    Mask {
        /// Alpha below this is cut away.
        cutoff: f32,
    },
    /// glTF's BLEND, rendered as stochastic transparency: a ray meets the surface with
    /// probability alpha (where its draw for the triangle is below the alpha), so that a
    /// pixel's samples average to the surface blended over what lies behind it, and shadows
    /// are transmitted by 1 - alpha. Truth rays see it where the alpha is above one half
    /// (see [`crate::bvh::Blend`]).
    Blend,
}

/// An image of alpha (opacity) in [0, 1], 8 bits a texel.
#[derive(Clone, Debug)]
pub struct AlphaImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` alphas, row by row, 0 to 255 for 0 to 1.
    pub pixels: Vec<u8>,
}

/// An image texture looked up by UV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextureMap {
    /// Index into [`Scene::textures`].
    pub texture: u32,
    /// How u and v outside [0, 1] map onto the image.
    pub wrap: [Wrap; 2],
    /// A transform of the texture coordinates before the lookup, if any.
    pub uv: Option<UvTransform>,
}

impl TextureMap {
    /// An image looked up by UV with these wrap modes, untransformed.
    pub fn new(texture: u32, wrap: [Wrap; 2]) -> Self {
        TextureMap {
            texture,
            wrap,
            uv: None,
        }
    }

    /// The coordinates in the image that texture coordinates `uv` look up.
    pub fn coords(&self, uv: Vec2) -> Vec2 {
        self.uv.map_or(uv, |t| t.apply(uv))
    }
}

/// glTF's `KHR_texture_transform`: texture coordinates scaled, rotated by `rotation` radians
/// and offset before the lookup, `u' = cos(r) sx u + sin(r) sy v + ox` and
/// `v' = -sin(r) sx u + cos(r) sy v + oy`. (This is the rotation of the extension's example and
/// of its implementations; its GLSL listing has the matrix transposed, KhronosGroup/glTF#1563.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvTransform {
    /// Added last.
    pub offset: Vec2,
    /// Radians.
    pub rotation: f32,
    /// Multiplies u and v first.
    pub scale: Vec2,
}

impl UvTransform {
    /// The transformed coordinates of `uv`.
    pub fn apply(&self, uv: Vec2) -> Vec2 {
        let (s, c) = self.rotation.sin_cos();
        let x = uv * self.scale;
        Vec2::new(c * x.x + s * x.y, -s * x.x + c * x.y) + self.offset
    }
}

/// A glossy (microfacet GGX) coat over the diffuse base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Glossy {
    /// GGX roughness (alpha), in (0, 1].
    pub roughness: f32,
    /// A dielectric coat's reflectance at normal incidence per channel, at least 0 (glTF's
    /// `((ior - 1) / (ior + 1))^2` times `KHR_materials_specular`'s colour factor): times
    /// [`Specular::color`]'s texel, then clamped to 1 ([`Scene::specular_at`]).
    pub specular: Rgb,
    /// `KHR_materials_specular`'s strength of a dielectric coat's whole Fresnel term, in
    /// [0, 1]: it scales the reflectance at normal incidence and sets it at grazing incidence
    /// (1 without the extension), times [`Specular::strength`]'s texel.
    pub specular_strength: f32,
    /// `KHR_materials_specular`'s textures, if any.
    pub specular_maps: Specular,
    /// Metalness, in [0, 1]: how far the coat's reflectance goes from the dielectric's (at
    /// normal and grazing incidence) to the base colour's and 1 (per channel), and the
    /// diffuse base from the base colour to black. 1 is a metal (glTF's metallic-roughness
    /// model).
    pub metallic: f32,
    /// glTF's `metallicRoughnessTexture`, linear: per texel, its green channel multiplies the
    /// perceptual roughness (so `roughness`, the alpha, by its square) and its blue channel
    /// `metallic` ([`Scene::glossy_at`]).
    pub map: Option<TextureMap>,
}

/// `KHR_materials_specular`'s textures of a [`Glossy`] coat.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Specular {
    /// `specularColorTexture` (sRGB decoded to linear): multiplies [`Glossy::specular`].
    pub color: Option<TextureMap>,
    /// `specularTexture`'s alpha, an image of [`Scene::alpha_maps`]: multiplies
    /// [`Glossy::specular_strength`].
    pub strength: Option<TextureMap>,
}

impl Glossy {
    /// A coat without `KHR_materials_specular`: dielectric reflectance `specular` at normal
    /// incidence (grey), full strength, no maps.
    pub fn new(roughness: f32, specular: f32, metallic: f32, map: Option<TextureMap>) -> Self {
        Glossy {
            roughness,
            specular: [specular; 3],
            specular_strength: 1.0,
            specular_maps: Specular::default(),
            metallic,
            map,
        }
    }
}

impl Material {
    /// A plain Lambertian material.
    pub fn diffuse(name: impl Into<String>, color: Rgb) -> Self {
        Material {
            name: name.into(),
            base: ColorSource::Constant(color),
            emission: [0.0; 3],
            emission_map: None,
            glossy: None,
            cutout: None,
            normal_map: None,
            unlit: false,
        }
    }

    /// Whether it emits light.
    pub fn is_emissive(&self) -> bool {
        self.emission.iter().any(|&e| e > 0.0)
    }
}

/// A light that is not geometry.
#[derive(Clone, Copy, Debug)]
pub enum Light {
    /// A point light: isotropic, or a spot light if it has a cone.
    Point {
        /// Position, metres, world.
        position: Vec3,
        /// Radiant intensity, W/sr per channel (of a spot light: inside its inner cone).
        intensity: Rgb,
        /// A spot light's cone; `None` for a light that shines the same in every direction.
        spot: Option<Spot>,
        /// Where the light ends, metres (glTF's `range`): its inverse-square falloff is
        /// windowed to reach zero there ([`range_window`]). `None`: it never ends.
        range: Option<f32>,
    },
    /// A distant light such as the sun.
    Directional {
        /// Unit direction the light travels in (world).
        direction: Vec3,
        /// Irradiance on a surface facing the light, W/m^2 per channel.
        irradiance: Rgb,
    },
}

/// A spot light's cone, with glTF's (`KHR_lights_punctual`) smooth edge: the intensity
/// leaving along a unit direction at angle `a` from the axis is the light's intensity times
/// `t * t`, with `t = (cos a - cos_outer) / max(cos_inner - cos_outer, 0.001)` clamped to
/// [0, 1]: full inside the inner cone, none outside the outer one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spot {
    /// Unit direction of the cone's axis, the way the light shines (world).
    pub axis: Vec3,
    /// Cosine of the inner cone's half-angle (where the edge begins).
    pub cos_inner: f32,
    /// Cosine of the outer cone's half-angle (where the light ends), at most `cos_inner`
    /// (equal: a hard edge).
    pub cos_outer: f32,
}

impl Spot {
    /// A cone about unit `axis` from half-angles in radians, `0 <= inner <= outer <= pi / 2`
    /// (checked by the loaders, which name the file and field).
    pub fn new(axis: Vec3, inner: f32, outer: f32) -> Self {
        Spot {
            axis,
            cos_inner: inner.cos(),
            cos_outer: outer.cos(),
        }
    }

    /// The share of the light's intensity that leaves along unit direction `dir`, in [0, 1].
    pub fn falloff(&self, dir: Vec3) -> f32 {
        let scale = 1.0 / (self.cos_inner - self.cos_outer).max(0.001);
        let t = ((self.axis.dot(dir) - self.cos_outer) * scale).clamp(0.0, 1.0);
        t * t
    }
}

/// What rays that leave the scene see.
#[derive(Clone, Debug)]
pub enum Environment {
    /// The same radiance in every direction.
    Constant(Rgb),
    /// A simple sky: `zenith` straight up (-y), `horizon` at the horizon, `ground` below.
    Sky {
        /// Radiance straight up.
        zenith: Rgb,
        /// Radiance at the horizon.
        horizon: Rgb,
        /// Radiance below the horizon.
        ground: Rgb,
    },
    /// An equirectangular map in the panorama convention (spec 4): column u = theta / 2 pi
    /// with theta = atan2(x, z) in [0, 2 pi), row v = 1 - phi / pi with phi = 0 looking down (+y).
    Map {
        /// The map, linear RGB.
        image: RgbImage,
        /// Multiplies the map.
        intensity: f32,
        /// Turns the map about the vertical axis, radians (added to theta).
        rotation: f32,
    },
}

impl Environment {
    /// Radiance arriving along `-dir`, i.e. seen looking in unit direction `dir`.
    pub fn radiance(&self, dir: Vec3) -> Rgb {
        match self {
            Environment::Constant(c) => *c,
            Environment::Sky {
                zenith,
                horizon,
                ground,
            } => {
                let up = -dir.y;
                if up < 0.0 {
                    let t = (-up).min(1.0).powf(0.5);
                    lerp3(*horizon, *ground, t.max(0.6))
                } else {
                    lerp3(*horizon, *zenith, up.powf(0.6))
                }
            }
            Environment::Map {
                image,
                intensity,
                rotation,
            } => {
                let theta = (dir.x.atan2(dir.z) + rotation).rem_euclid(std::f32::consts::TAU);
                let phi = dir.y.clamp(-1.0, 1.0).acos(); // 0 looking down (+y)
                let u = theta / std::f32::consts::TAU;
                let v = 1.0 - phi / std::f32::consts::PI;
                let c = sample_bilinear(image, u, v, Wrap::Repeat, Wrap::Clamp);
                c.map(|x| x * intensity)
            }
        }
    }
}

fn lerp3(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * t)
}

/// `x.floor()`, bit for bit for every number (signed zeros included; any NaN gives a NaN),
/// without the libm call that `f32::floor` is on x86-64's baseline (no SSE4.1): it was 1 %
/// of a 2048 ODS frame of the checkered benchmark room.
#[inline]
fn floor(x: f32) -> f32 {
    // From 2^23 up every f32 is an integer; NaN fails the test and is returned as it is.
    if x.abs() < 8_388_608.0 {
        // Truncation toward zero, with x's sign so that -0 stays -0; then one down where
        // that is above x, without a branch (it mispredicts on the scattered hits of a
        // bounce: 20 M random values took 223 ms with it, 55 ms without and 87 ms with
        // floorf).
        let t = (x as i32 as f32).copysign(x);
        t - f32::from(u8::from(t > x))
    } else {
        x
    }
}

/// [`floor`] of each component.
#[inline]
fn floor3(v: Vec3) -> Vec3 {
    Vec3::new(floor(v.x), floor(v.y), floor(v.z))
}

/// How texture coordinates outside [0, 1] map onto an image axis (glTF's sampler wrap modes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Wrap {
    /// The image tiles: u and u + 1 read the same.
    #[default]
    Repeat,
    /// The edge pixels extend outwards.
    Clamp,
    /// The image tiles, every other copy mirrored: u and -u, u and 2 - u read the same.
    Mirror,
}

impl Wrap {
    /// The pixel index `i` (any integer) maps to, on an axis of `n` pixels.
    fn index(self, i: i64, n: i64) -> i64 {
        match self {
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::Clamp => i.clamp(0, n - 1),
            Wrap::Mirror => {
                let m = i.rem_euclid(2 * n);
                if m < n { m } else { 2 * n - 1 - m }
            }
        }
    }
}

/// Bilinear lookup in an image at (u, v) in [0, 1] (pixel centres at (i + 0.5) / w), with the
/// u and v axes mapped outside [0, 1] as `wrap_u` and `wrap_v` say.
pub fn sample_bilinear(img: &RgbImage, u: f32, v: f32, wrap_u: Wrap, wrap_v: Wrap) -> Rgb {
    bilinear(
        (img.width, img.height),
        |i| img.pixels[i],
        [u, v],
        [wrap_u, wrap_v],
    )
}

/// [`sample_bilinear`] of an image of `size` whose pixel `i` (row by row) is `texel(i)`.
fn bilinear<const N: usize>(
    size: (u32, u32),
    texel: impl Fn(usize) -> [f32; N],
    [u, v]: [f32; 2],
    [wrap_u, wrap_v]: [Wrap; 2],
) -> [f32; N] {
    let (w, h) = (size.0 as i64, size.1 as i64);
    let x = u * w as f32 - 0.5;
    let y = v * h as f32 - 0.5;
    let (x0, y0) = (floor(x), floor(y));
    let (fx, fy) = (x - x0, y - y0);
    let px = |i: i64, j: i64| texel((wrap_v.index(j, h) * w + wrap_u.index(i, w)) as usize);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let (a, b, c, d) = (
        px(x0, y0),
        px(x0 + 1, y0),
        px(x0, y0 + 1),
        px(x0 + 1, y0 + 1),
    );
    std::array::from_fn(|k| {
        let top = a[k] + (b[k] - a[k]) * fx;
        let bot = c[k] + (d[k] - c[k]) * fx;
        top + (bot - top) * fy
    })
}

/// One keyframe of a rigid motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Key {
    /// Seconds (frame / frames_per_second).
    pub time: f64,
    /// Position, metres, world.
    pub position: DVec3,
    /// Rotation (unit quaternion), world from local.
    pub rotation: DQuat,
}

/// A keyframed rigid motion: positions interpolated linearly, rotations by slerp, held
/// constant before the first and after the last key.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    keys: Vec<Key>,
}

impl Track {
    /// A track from keys in strictly increasing time order (at least one).
    pub fn new(keys: Vec<Key>) -> Result<Self, String> {
        if keys.is_empty() {
            return Err("expected at least one keyframe".into());
        }
        for w in keys.windows(2) {
            if !(w[1].time > w[0].time) {
                return Err(format!(
                    "expected keyframe times in increasing order, found {} after {}",
                    w[1].time, w[0].time
                ));
            }
        }
        Ok(Track { keys })
    }

    /// The keys.
    pub fn keys(&self) -> &[Key] {
        &self.keys
    }

    /// The pose at time `t` seconds: world from local.
    pub fn at(&self, t: f64) -> DAffine3 {
        let k = &self.keys;
        let (p, q) = if t <= k[0].time {
            (k[0].position, k[0].rotation)
        } else if t >= k[k.len() - 1].time {
            (k[k.len() - 1].position, k[k.len() - 1].rotation)
        } else {
            let i = k.partition_point(|key| key.time <= t) - 1;
            let (a, b) = (&k[i], &k[i + 1]);
            let f = (t - a.time) / (b.time - a.time);
            (
                a.position.lerp(b.position, f),
                a.rotation.slerp(b.rotation, f),
            )
        };
        DAffine3::from_rotation_translation(q, p)
    }
}

/// Triangles that move: where they were loaded and how they move from there.
#[derive(Clone, Debug)]
pub struct Animated {
    /// The triangles in `Scene::triangles`.
    pub range: Range<usize>,
    /// The same triangles as loaded, before the motion: a scene file's moving object with its
    /// scale and asset rotation applied; a glTF mesh under animated nodes placed by the
    /// asset's outer transform alone, in its node's own frame (a skinned one in its mesh's).
    pub local: Vec<Triangle>,
    /// The motion.
    pub motion: Motion,
    /// The triangles' [`Scene::vertex_tangents`] as loaded, for a motion that is not rigid
    /// (which changes their components in the triangle's frame); empty otherwise or when the
    /// scene has none.
    pub local_tangents: Vec<[Vec4; 3]>,
    /// The joints that bend the triangles (a glTF skin), `skin.corners` parallel to `local`;
    /// `motion` then follows them (a scene file's keyframes alone).
    pub skin: Option<Skin>,
    /// Morph targets whose weights move (a glTF mesh's), applied to `local` first.
    pub morph: Option<Morph>,
}

/// A light that moves: as loaded and how it moves from there (with the mesh that brought it).
#[derive(Clone, Debug)]
pub struct AnimatedLight {
    /// The light in `Scene::lights`.
    pub index: usize,
    /// What it is to the user, for errors: `glTF light 0 ("sun") of lamp.gltf` (moved by the
    /// asset's animation), or `object "lamp"'s light loaded at [0, 1, 0]` (by its keyframes).
    pub label: String,
    /// The light as loaded.
    pub local: Light,
    /// The motion.
    pub motion: Motion,
}

/// A loaded scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// All triangles, world space.
    pub triangles: Vec<Triangle>,
    /// Materials referenced by the triangles.
    pub materials: Vec<Material>,
    /// Image textures referenced by materials.
    pub textures: Vec<RgbImage>,
    /// Alpha images of [`Cutout`]s.
    pub alpha_maps: Vec<AlphaImage>,
    /// Linear RGB at the corners of each triangle (glTF's `COLOR_0`), multiplying its base
    /// colour: empty while no triangle has any, else one entry per triangle, in the order of
    /// `triangles`, white for the triangles without ([`Scene::add_local_triangles_with`]).
    pub vertex_colors: Vec<[Rgb; 3]>,
    /// Tangents at the corners of each triangle (glTF's `TANGENT`), for its normal map, in
    /// the triangle's own frame so that they move with it ([`Scene::set_time`]): xyz the
    /// tangent's components along the triangle's first edge `u = (p1 - p0) / |p1 - p0|`,
    /// `ng x u` and its unit geometric normal `ng`, and w the bitangent's sign (`bitangent =
    /// n x tangent * w`). Empty while no triangle has any, else one entry per triangle, zero
    /// for the triangles without ([`Scene::add_local_triangles_with`]) and for a zero or
    /// non-finite tangent (those take the per-triangle frame, [`tangent_frame`]).
    pub vertex_tangents: Vec<[Vec4; 3]>,
    /// Alpha at the corners of each triangle (glTF's `COLOR_0` alpha), multiplying its
    /// [`Cutout`]'s (without a cutout it does nothing): empty while no triangle has any, else
    /// one entry per triangle, 1 for the triangles without.
    pub vertex_alphas: Vec<[f32; 3]>,
    /// Object names; object id `i + 1` is `objects[i]`.
    pub objects: Vec<String>,
    /// Point (and spot) and directional lights.
    pub lights: Vec<Light>,
    /// The environment.
    pub environment: Environment,
    /// Moving objects (posed by [`Scene::set_time`]).
    pub animated: Vec<Animated>,
    /// Moving lights (posed by [`Scene::set_time`]).
    pub animated_lights: Vec<AnimatedLight>,
    /// The rig's motion (world from rig); `None`: the rig stays at the origin.
    pub rig_track: Option<Track>,
    /// The file the scene came from (`<built-in default>` for the embedded default).
    pub source: PathBuf,
    /// What the loaders met in the files and did not read (each a sentence naming its file,
    /// without repeats), for the user: the render goes on without it.
    pub notes: Vec<String>,
}

/// The rotation that brings y-up assets into the y-down world (spec section 1):
/// 180 degrees about x, `(x, y, z) -> (x, -y, -z)`.
pub fn world_from_y_up() -> Mat4 {
    Mat4::from_rotation_x(std::f32::consts::PI)
}

/// Per-corner attributes a triangle may carry beyond [`Triangle`]'s own, in the mesh's
/// local frame, for [`Scene::add_local_triangles_with`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Corners {
    /// Linear RGB multiplying the base colour (glTF's `COLOR_0`, OBJ's vertex colours).
    pub colors: Option<[Rgb; 3]>,
    /// Tangents (glTF's `TANGENT`): xyz along increasing u, w the bitangent's sign.
    pub tangents: Option<[Vec4; 3]>,
    /// Alpha multiplying the material's [`Cutout`] alpha (glTF's `COLOR_0` alpha).
    pub alphas: Option<[f32; 3]>,
}

/// Pushes `value` (or `default` without one) onto `list`, a per-triangle list that is
/// empty until some triangle has a value: then it is filled with `default` for the `len`
/// triangles before, and kept parallel to them after.
fn push_parallel<T: Copy>(list: &mut Vec<T>, len: usize, value: Option<T>, default: T) {
    match value {
        Some(v) => {
            list.resize(len, default);
            list.push(v);
        }
        None if !list.is_empty() => list.push(default),
        None => {}
    }
}

/// An orthonormal frame fixed to the triangle with corners `p` (of non-zero area), as the
/// columns of a rotation: its first edge's direction `u`, `ng x u` and its unit geometric
/// normal `ng`. A rigid motion of the triangle moves the frame with it.
fn triangle_frame(p: &[Vec3; 3]) -> Mat3 {
    let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
    let ng = e1.cross(e2).normalize();
    let u = e1.normalize();
    Mat3::from_cols(u, ng.cross(u), ng)
}

/// Whether the triangle with corners `p` has an area ([`Scene::add_local_triangles`] drops
/// those without).
pub(crate) fn has_area(p: &[Vec3; 3]) -> bool {
    (p[1] - p[0]).cross(p[2] - p[0]).length_squared() != 0.0
}

/// f32 from f64, for posing.
fn to_f32(m: DAffine3) -> Mat4 {
    Mat4::from_cols_array(&glam::DMat4::from(m).to_cols_array().map(|v| v as f32))
}

/// Poses the moving triangles `a` (in `triangles`, and their tangents in `tangents`, the
/// scene's lists) at time `t` seconds.
fn pose(a: &Animated, t: f64, triangles: &mut [Triangle], tangents: &mut [[Vec4; 3]]) {
    // The loaded triangles with their morph targets applied (their tangents stay the loaded
    // ones, kept in the loaded triangles' frames).
    let morphed = a.morph.as_ref().map(|m| m.apply(&a.local, t));
    let moved = triangles[a.range.clone()]
        .iter_mut()
        .zip(morphed.as_deref().unwrap_or(&a.local))
        .zip(&a.local)
        .map(|((dst, src), loaded)| (dst, src, loaded));
    let tangents = (!a.local_tangents.is_empty()).then(|| &mut tangents[a.range.clone()]);
    let mut tangents = tangents.map(|t| t.iter_mut().zip(&a.local_tangents));
    let m = a.motion.at(t);
    match &a.skin {
        Some(skin) => {
            let poses: Vec<Pose> = skin
                .vertex_motions(t, m)
                .into_iter()
                .map(|m| Pose::new(to_f32(m)))
                .collect();
            for (((dst, src, loaded), corners), &flat) in moved.zip(&skin.corners).zip(&skin.flat) {
                let t = tangents.as_mut().and_then(|it| it.next());
                deform(dst, src, &loaded.p, t, corners.map(|v| &poses[v as usize]));
                // A flat triangle's corners, each posed by its own joints, would part: they
                // take the posed triangle's normal, on their side.
                if flat {
                    let ng = (dst.p[1] - dst.p[0])
                        .cross(dst.p[2] - dst.p[0])
                        .normalize_or_zero();
                    let side = dst.n.iter().sum::<Vec3>().dot(ng);
                    if ng != Vec3::ZERO {
                        dst.n = [if side < 0.0 { -ng } else { ng }; 3];
                    }
                }
            }
        }
        None if a.motion.is_rigid() => {
            let m = to_f32(m);
            let normal_m = Mat3::from_mat4(m);
            for (dst, src, _) in moved {
                dst.p = src.p.map(|v| m.transform_point3(v));
                dst.n = src.n.map(|n| (normal_m * n).normalize_or_zero());
            }
        }
        None => {
            let pose = Pose::new(to_f32(m));
            for (dst, src, loaded) in moved {
                let t = tangents.as_mut().and_then(|it| it.next());
                deform(dst, src, &loaded.p, t, [&pose; 3]);
            }
        }
    }
}

/// A motion as [`deform`] applies it: points by `m`; normals by its cofactor matrix, det(M)
/// times the inverse transpose, defined (if zero) where a scale of zero leaves no inverse and
/// turned by the determinant's sign so that a mirror keeps them as the inverse transpose
/// would; tangents by its linear part, their handedness turned by a mirror.
struct Pose {
    m: Mat4,
    linear: Mat3,
    normal: Mat3,
    sign: f32,
}

impl Pose {
    fn new(m: Mat4) -> Self {
        let linear = Mat3::from_mat4(m);
        let sign = if linear.determinant() < 0.0 {
            -1.0
        } else {
            1.0
        };
        let [c0, c1, c2] = [linear.x_axis, linear.y_axis, linear.z_axis];
        let normal = Mat3::from_cols(c1.cross(c2), c2.cross(c0), c0.cross(c1)) * sign;
        Pose {
            m,
            linear,
            normal,
            sign,
        }
    }
}

/// Poses triangle `dst` from `src` (as loaded, morphed), each corner by its own pose, and
/// its tangents, kept in the triangle's frame ([`Scene::vertex_tangents`]), from the loaded
/// ones, kept in the frame of the loaded corners `loaded`.
fn deform(
    dst: &mut Triangle,
    src: &Triangle,
    loaded: &[Vec3; 3],
    tangents: Option<(&mut [Vec4; 3], &[Vec4; 3])>,
    poses: [&Pose; 3],
) {
    for (k, pose) in poses.iter().enumerate() {
        dst.p[k] = pose.m.transform_point3(src.p[k]);
        let moved = (pose.normal * src.n[k]).normalize_or_zero();
        dst.n[k] = if moved == Vec3::ZERO { src.n[k] } else { moved };
    }
    let Some((dst_t, src_t)) = tangents else {
        return;
    };
    // The tangents as directions: out of the loaded triangle's frame, through the motion,
    // into the moved triangle's frame (zero where it has none, as for a triangle that the
    // motion squashed flat).
    let (from, into) = (triangle_frame(loaded), triangle_frame(&dst.p).transpose());
    for ((dst_t, &t), pose) in dst_t.iter_mut().zip(src_t).zip(poses) {
        *dst_t = if t == Vec4::ZERO {
            t
        } else {
            let moved = into * (pose.linear * (from * t.truncate()));
            if moved.is_finite() {
                moved.extend(t.w * pose.sign)
            } else {
                Vec4::ZERO
            }
        };
    }
}

impl Scene {
    /// An empty scene with a black environment.
    pub fn empty(source: impl Into<PathBuf>) -> Self {
        Scene {
            triangles: Vec::new(),
            materials: Vec::new(),
            textures: Vec::new(),
            alpha_maps: Vec::new(),
            vertex_colors: Vec::new(),
            vertex_tangents: Vec::new(),
            vertex_alphas: Vec::new(),
            objects: Vec::new(),
            lights: Vec::new(),
            environment: Environment::Constant([0.0; 3]),
            animated: Vec::new(),
            animated_lights: Vec::new(),
            rig_track: None,
            source: source.into(),
            notes: Vec::new(),
        }
    }

    /// Adds `note` to [`Scene::notes`] unless it is there already.
    pub(crate) fn note(&mut self, note: String) {
        if !self.notes.contains(&note) {
            self.notes.push(note);
        }
    }

    /// The embedded default scene (`scenes/default.toml`).
    pub fn default_scene() -> Result<Self> {
        file::load_str(
            include_str!("../../../scenes/default.toml"),
            Path::new("<built-in default scene>"),
            None,
        )
    }

    /// Loads a scene TOML file, or a bare `.obj`, `.gltf` or `.glb` mesh. A bare mesh keeps its
    /// own materials (a grey Lambertian where it has none) and its own lights (glTF's
    /// `KHR_lights_punctual`), and gets the default setup: a sky-like environment and, if it
    /// brings no lights, one sun from above, in front and to the right
    /// ([`Scene::add_default_lighting`]).
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, true)
    }

    /// [`Scene::load`], with the default lighting of a bare mesh only if `default_lighting`
    /// (objects to be inserted into a real panorama are lit by its own light instead).
    pub fn load_with(path: &Path, default_lighting: bool) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        match ext.as_str() {
            "toml" => file::load(path),
            "obj" | "gltf" | "glb" => {
                if !path.exists() {
                    return Err(Error::io(
                        path,
                        std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
                    ));
                }
                let mut scene = Scene::empty(path);
                let name = path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "mesh".into());
                scene.add_mesh_file(path, &name, world_from_y_up(), None, &Playback::default())?;
                if default_lighting {
                    scene.add_default_lighting();
                }
                scene.set_time(0.0)?;
                Ok(scene)
            }
            _ => Err(Error::Invalid(format!(
                "--scene {}: expected a scene .toml file or an .obj, .gltf or .glb mesh",
                path.display()
            ))),
        }
    }

    /// The setup a bare mesh gets: a sky (zenith 0.35/0.5/0.9, horizon 0.9/0.95/1.0, ground
    /// 0.25/0.22/0.2) and, if the scene has no lights yet, a sun of irradiance 3 travelling
    /// along normalize(-0.4, 1, -0.3) (from above, in front and to the right).
    pub fn add_default_lighting(&mut self) {
        self.environment = Environment::Sky {
            zenith: [0.35, 0.5, 0.9],
            horizon: [0.9, 0.95, 1.0],
            ground: [0.25, 0.22, 0.2],
        };
        if !self.lights.is_empty() {
            return;
        }
        self.lights.push(Light::Directional {
            direction: Vec3::new(-0.4, 1.0, -0.3).normalize(),
            irradiance: [3.0, 2.9, 2.7],
        });
    }

    /// Poses every moving object and light at time `t` seconds.
    ///
    /// # Errors
    /// A motion that puts a vertex or a point light beyond [`FAR`] (or at NaN) at `t`,
    /// naming the object (or light) and the time: the scene is then not fit to render.
    pub fn set_time(&mut self, t: f64) -> Result<()> {
        for a in &self.animated {
            pose(a, t, &mut self.triangles, &mut self.vertex_tangents);
        }
        self.pose_lights(t);
        for a in &self.animated {
            let posed = &self.triangles[a.range.clone()];
            if let Some((tri, p)) = posed.iter().find_map(|tri| {
                tri.p
                    .into_iter()
                    .find(|v| !within_far(*v))
                    .map(|p| (tri, p))
            }) {
                let name = &self.objects[tri.object as usize - 1];
                return Err(Error::field(
                    &self.source,
                    format!("object {name:?}"),
                    format!("at {t:.4} s, {}", far_vertex(p)),
                ));
            }
        }
        for l in &self.animated_lights {
            if let Light::Point { position, .. } = self.lights[l.index]
                && !within_far(position)
            {
                return Err(Error::field(
                    &self.source,
                    &l.label,
                    format!(
                        "at {t:.4} s, its motion carries it to {position}: expected a position within {FAR:e} m of the origin along each axis"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Poses the scene at the time of each of `frames` (`frame / frames_per_second`), so
    /// that a command can refuse a motion that goes wrong at its last frame before it writes
    /// its first; the scene is left posed at the last.
    ///
    /// # Errors
    /// The first frame at which [`Scene::set_time`] fails, its error naming the frame.
    pub fn check_frames(&mut self, frames: &[u32], frames_per_second: f64) -> Result<()> {
        if self.animated.is_empty() && self.animated_lights.is_empty() {
            return Ok(());
        }
        for &frame in frames {
            self.set_time(frame as f64 / frames_per_second)
                .map_err(|e| match e {
                    Error::Field {
                        path,
                        location,
                        message,
                    } => Error::Field {
                        path,
                        location: format!("frame {frame}: {location}"),
                        message,
                    },
                    e => e,
                })?;
        }
        Ok(())
    }

    /// Poses every moving light at time `t` seconds.
    fn pose_lights(&mut self, t: f64) {
        for l in &self.animated_lights {
            let m = to_f32(l.motion.at(t));
            // A direction through the motion; the loaded one where it squashes it to nothing.
            let turn = |d: Vec3| {
                let moved = m.transform_vector3(d).normalize_or_zero();
                if moved.is_finite() && moved != Vec3::ZERO {
                    moved
                } else {
                    d
                }
            };
            self.lights[l.index] = match l.local {
                Light::Point {
                    position,
                    intensity,
                    spot,
                    range,
                } => Light::Point {
                    position: m.transform_point3(position),
                    intensity,
                    spot: spot.map(|s| Spot {
                        axis: turn(s.axis),
                        ..s
                    }),
                    range,
                },
                Light::Directional {
                    direction,
                    irradiance,
                } => Light::Directional {
                    direction: turn(direction),
                    irradiance,
                },
            };
        }
    }

    /// Moves everything added since triangle `first_triangle` and light `first_light` (one
    /// object of a scene file) along `track`, after any motion of its own (a glTF asset's
    /// animation).
    /// `name` is the object's, for [`AnimatedLight::label`].
    pub(crate) fn add_track(
        &mut self,
        track: Track,
        first_triangle: usize,
        first_light: usize,
        name: &str,
    ) {
        let mut gaps = Vec::new();
        let mut covered = first_triangle;
        for a in self
            .animated
            .iter_mut()
            .filter(|a| a.range.start >= first_triangle)
        {
            if a.range.start > covered {
                gaps.push(covered..a.range.start);
            }
            covered = a.range.end;
            a.motion.track = Some(track.clone());
        }
        if self.triangles.len() > covered {
            gaps.push(covered..self.triangles.len());
        }
        let rigid = Motion {
            track: Some(track),
            nodes: None,
        };
        for range in gaps {
            self.animated.push(Animated {
                local: self.triangles[range.clone()].to_vec(),
                range,
                motion: rigid.clone(),
                local_tangents: Vec::new(),
                skin: None,
                morph: None,
            });
        }
        self.animated.sort_by_key(|a| a.range.start);
        for l in self
            .animated_lights
            .iter_mut()
            .filter(|l| l.index >= first_light)
        {
            l.motion.track = rigid.track.clone();
        }
        for index in first_light..self.lights.len() {
            if !self.animated_lights.iter().any(|l| l.index == index) {
                self.animated_lights.push(AnimatedLight {
                    index,
                    label: match self.lights[index] {
                        Light::Point { position, .. } => {
                            format!("object {name:?}'s light loaded at {position}")
                        }
                        Light::Directional { .. } => format!("object {name:?}'s directional light"),
                    },
                    local: self.lights[index],
                    motion: rigid.clone(),
                });
            }
        }
    }

    /// Poses the triangles of `a` at time `t` seconds once, without adding it to the moving
    /// objects (a skin whose joints do not move).
    pub(crate) fn pose_once(&mut self, a: &Animated, t: f64) {
        pose(a, t, &mut self.triangles, &mut self.vertex_tangents);
    }

    /// World from rig at time `t` seconds (identity without a rig track).
    pub fn world_from_rig(&self, t: f64) -> DAffine3 {
        self.rig_track
            .as_ref()
            .map_or(DAffine3::IDENTITY, |tr| tr.at(t))
    }

    /// Whether anything moves (objects or the rig).
    pub fn is_animated(&self) -> bool {
        !self.animated.is_empty() || !self.animated_lights.is_empty() || self.rig_track.is_some()
    }

    /// Registers an object name and returns its id (1-based).
    pub fn add_object(&mut self, name: &str) -> u32 {
        self.objects.push(name.to_owned());
        self.objects.len() as u32
    }

    /// Adds a material and returns its index.
    pub fn add_material(&mut self, m: Material) -> u32 {
        self.materials.push(m);
        (self.materials.len() - 1) as u32
    }

    /// Adds the triangles of a mesh given in local coordinates, transformed by
    /// `world_from_local`. Triangles with zero area are dropped. Normals are transformed by the
    /// inverse transpose; missing normals become the geometric normal. A vertex that lands
    /// beyond [`FAR`] (or at NaN) stops it: the triangles before it are kept, and the vertex
    /// is the error, for the caller to report with its file and field.
    pub fn add_local_triangles(
        &mut self,
        local: impl IntoIterator<Item = Triangle>,
        world_from_local: Mat4,
    ) -> std::result::Result<(), Vec3> {
        let plain = local.into_iter().map(|t| (t, Corners::default()));
        self.add_local_triangles_with(plain, world_from_local)
    }

    /// [`Scene::add_local_triangles`] with each triangle's [`Corners`]: its colours go into
    /// [`Scene::vertex_colors`], its tangents (transformed as directions, their handedness
    /// turned by a mirroring transform) into [`Scene::vertex_tangents`], its alphas into
    /// [`Scene::vertex_alphas`].
    pub fn add_local_triangles_with(
        &mut self,
        local: impl IntoIterator<Item = (Triangle, Corners)>,
        world_from_local: Mat4,
    ) -> std::result::Result<(), Vec3> {
        let linear = Mat3::from_mat4(world_from_local);
        let normal_m = linear.inverse().transpose();
        let handedness = linear.determinant().signum();
        for (t, corners) in local {
            let p = t.p.map(|v| world_from_local.transform_point3(v));
            if let Some(far) = p.into_iter().find(|v| !within_far(*v)) {
                return Err(far);
            }
            if !has_area(&p) {
                continue;
            }
            let ng = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
            let n = t.n.map(|n| {
                let m = (normal_m * n).normalize_or_zero();
                if m == Vec3::ZERO { ng } else { m }
            });
            let tangents = corners.tangents.map(|tangents| {
                let into_frame = triangle_frame(&p).transpose();
                tangents.map(|t| {
                    let world = linear * t.truncate();
                    let w = if t.w < 0.0 { -handedness } else { handedness };
                    if world.is_finite() && world != Vec3::ZERO {
                        (into_frame * world).extend(w)
                    } else {
                        Vec4::ZERO
                    }
                })
            });
            let len = self.triangles.len();
            push_parallel(&mut self.vertex_colors, len, corners.colors, [[1.0; 3]; 3]);
            push_parallel(&mut self.vertex_tangents, len, tangents, [Vec4::ZERO; 3]);
            push_parallel(&mut self.vertex_alphas, len, corners.alphas, [1.0; 3]);
            self.triangles.push(Triangle { p, n, ..t });
        }
        Ok(())
    }

    /// The vertex colour of triangle `tri` at barycentric coordinates `(b1, b2)` (the weights
    /// of its second and third corners), linear RGB; `None` if the scene has none.
    pub fn vertex_color(&self, tri: u32, b1: f32, b2: f32) -> Option<Rgb> {
        let c = self.vertex_colors.get(tri as usize)?;
        let b0 = 1.0 - b1 - b2;
        Some([0, 1, 2].map(|i| c[0][i] * b0 + c[1][i] * b1 + c[2][i] * b2))
    }

    /// Loads an OBJ, glTF or GLB file as one object named `name`. `world_from_asset` places
    /// the asset's coordinates in the world (include [`world_from_y_up`] for y-up assets).
    /// `material` overrides the asset's own materials. `playback` chooses which of a glTF
    /// file's animations move its meshes and lights ([`Scene::animated`]), and whether they
    /// loop: those are left as loaded, in their nodes' own frames, until [`Scene::set_time`]
    /// poses them.
    pub fn add_mesh_file(
        &mut self,
        path: &Path,
        name: &str,
        world_from_asset: Mat4,
        material: Option<u32>,
        playback: &Playback,
    ) -> Result<()> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        let object = self.add_object(name);
        let before = self.triangles.len();
        match ext.as_str() {
            "obj" => obj_load::load(self, path, object, world_from_asset, material)?,
            "gltf" | "glb" => {
                gltf_load::load(self, path, object, world_from_asset, material, playback)?
            }
            _ => {
                return Err(Error::Invalid(format!(
                    "{}: expected an .obj, .gltf or .glb mesh",
                    path.display()
                )));
            }
        }
        if self.triangles.len() == before {
            return Err(Error::parse(
                path,
                "no triangles: expected a mesh with at least one face of non-zero area",
            ));
        }
        Ok(())
    }

    /// The emissive triangles (indices into `triangles`).
    pub fn emissive_triangles(&self) -> Vec<u32> {
        (0..self.triangles.len() as u32)
            .filter(|&i| self.materials[self.triangles[i as usize].material as usize].is_emissive())
            .collect()
    }

    /// The radiance `m` emits at texture coordinates `uv` (W / (sr m^2), linear RGB): its
    /// emission, times its emission map there.
    pub fn emission(&self, m: &Material, uv: Vec2) -> Rgb {
        match m.emission_map {
            None => m.emission,
            Some(map) => {
                let c = self.texel(&map, uv);
                [0, 1, 2].map(|i| c[i] * m.emission[i])
            }
        }
    }

    /// Triangle `tri`'s [`Cutout`] alpha at barycentric coordinates `(b1, b2)` (the weights
    /// of its second and third corners), with its mode; `None` where its material has none.
    fn alpha_at(&self, tri: u32, b1: f32, b2: f32) -> Option<(f32, AlphaMode)> {
        let t = &self.triangles[tri as usize];
        let c = self.materials[t.material as usize].cutout?;
        let alpha = match c.map {
            None => c.alpha,
            Some(map) => {
                let uv = map.coords(t.uv[0] * (1.0 - b1 - b2) + t.uv[1] * b1 + t.uv[2] * b2);
                c.alpha * self.alpha_texel(&map, uv)
            }
        };
        let vertex = match self.vertex_alphas.get(tri as usize) {
            Some(a) => a[0] * (1.0 - b1 - b2) + a[1] * b1 + a[2] * b2,
            None => 1.0,
        };
        Some((alpha * vertex, c.mode))
    }

    /// Alpha map `map`'s value (in [0, 1], bilinear) at `uv`, coordinates its transform has
    /// already moved ([`TextureMap::coords`]).
    fn alpha_texel(&self, map: &TextureMap, uv: Vec2) -> f32 {
        let img = &self.alpha_maps[map.texture as usize];
        let texel = |i: usize| [img.pixels[i] as f32 / 255.0];
        bilinear((img.width, img.height), texel, uv.to_array(), map.wrap)[0]
    }

    /// Whether triangle `tri` is cut away ([`Cutout`]) at barycentric coordinates `(b1, b2)`
    /// for a ray whose draw for this triangle is `draw()` (in [0, 1); asked for on BLEND
    /// surfaces only): a MASK surface where its alpha is below its cutoff; a BLEND one where
    /// the draw is not below its alpha.
    pub fn is_cut_out(&self, tri: u32, b1: f32, b2: f32, draw: impl FnOnce() -> f32) -> bool {
        match self.alpha_at(tri, b1, b2) {
            None => false,
            Some((alpha, AlphaMode::Mask { cutoff })) => alpha < cutoff,
            Some((alpha, AlphaMode::Blend)) => !(draw() < alpha),
        }
    }

    /// How much of triangle `tri` is there at barycentric coordinates `(b1, b2)`, in [0, 1]:
    /// 0 where a MASK cuts it away, a BLEND surface's alpha, 1 elsewhere. What a light sample
    /// on an emissive triangle weights its emission by: on average, what rays that meet the
    /// point see of it.
    pub fn opacity(&self, tri: u32, b1: f32, b2: f32) -> f32 {
        match self.alpha_at(tri, b1, b2) {
            None => 1.0,
            Some((alpha, AlphaMode::Mask { cutoff })) => !(alpha < cutoff) as u8 as f32,
            Some((alpha, AlphaMode::Blend)) => alpha.clamp(0.0, 1.0),
        }
    }

    /// Whether any material has a [`Cutout`].
    pub fn has_cutouts(&self) -> bool {
        self.materials.iter().any(|m| m.cutout.is_some())
    }

    /// A glossy coat's GGX alpha and metalness at texture coordinates `uv`: `g`'s own, or
    /// scaled by its map's texel there ([`Glossy::map`]).
    pub fn glossy_at(&self, g: &Glossy, uv: Vec2) -> (f32, f32) {
        match g.map {
            None => (g.roughness, g.metallic),
            Some(map) => {
                let c = self.texel(&map, uv);
                let (rough, metal) = (c[1].clamp(0.0, 1.0), c[2].clamp(0.0, 1.0));
                (g.roughness * rough * rough, g.metallic * metal)
            }
        }
    }

    /// A coat's dielectric reflectance at normal incidence (per channel, in [0, 1]) and at
    /// grazing incidence at texture coordinates `uv`, as `KHR_materials_specular` defines
    /// them: `min(specular * color texel, 1) * s` and `s`, where `s` is the strength times
    /// its texel ([`Glossy::specular`], [`Specular`]).
    pub fn specular_at(&self, g: &Glossy, uv: Vec2) -> (Rgb, f32) {
        let mut f0 = g.specular;
        if let Some(map) = g.specular_maps.color {
            let c = self.texel(&map, uv);
            f0 = [0, 1, 2].map(|i| f0[i] * c[i]);
        }
        let strength = match g.specular_maps.strength {
            Some(map) => g.specular_strength * self.alpha_texel(&map, map.coords(uv)),
            None => g.specular_strength,
        };
        (f0.map(|c| c.min(1.0) * strength), strength)
    }

    /// The shading normal of triangle `tri` at barycentric coordinates `(b1, b2)` (texture
    /// coordinates `uv` there) under normal map `nm`: the map's normal there (x and y times
    /// its scale) carried from the tangent frame about `n` (the unit interpolated normal)
    /// into the world, unit. The frame is the triangle's interpolated vertex tangents
    /// ([`Scene::vertex_tangents`]) where it has them and the map's texture transform turns
    /// and mirrors nothing (the tangents were made for the coordinates as they are); else its
    /// [`tangent_frame`], built from the coordinates the map looks up (after its
    /// `KHR_texture_transform`), as the glTF sample viewer builds it without tangents. `n`
    /// itself where the frame or the texel is degenerate.
    pub fn mapped_normal(
        &self,
        nm: &NormalMap,
        tri: u32,
        n: Vec3,
        uv: Vec2,
        b: (f32, f32),
    ) -> Vec3 {
        let t = &self.triangles[tri as usize];
        let upright = nm
            .map
            .uv
            .is_none_or(|x| x.rotation == 0.0 && x.scale.cmpgt(Vec2::ZERO).all());
        let given = upright
            .then(|| self.vertex_tangent_frame(tri, n, b))
            .flatten();
        let frame = given.or_else(|| tangent_frame(&t.p, &t.uv.map(|q| nm.map.coords(q)), n));
        let Some((tangent, bitangent)) = frame else {
            return n;
        };
        let c = self.texel(&nm.map, uv);
        let m = Vec3::new(
            (2.0 * c[0] - 1.0) * nm.scale,
            (2.0 * c[1] - 1.0) * nm.scale,
            2.0 * c[2] - 1.0,
        );
        let world = (tangent * m.x + bitangent * m.y + n * m.z).normalize_or_zero();
        if world == Vec3::ZERO { n } else { world }
    }

    /// The tangent frame about the unit normal `n` from triangle `tri`'s vertex tangents at
    /// barycentric coordinates `(b1, b2)`: the interpolated tangent made orthogonal to `n`,
    /// and `n x tangent` times its handedness (glTF's bitangent). `None` where the triangle has
    /// no tangents or the interpolated one lies along `n`.
    fn vertex_tangent_frame(
        &self,
        tri: u32,
        n: Vec3,
        (b1, b2): (f32, f32),
    ) -> Option<(Vec3, Vec3)> {
        let c = self.vertex_tangents.get(tri as usize)?;
        let k = c[0] * (1.0 - b1 - b2) + c[1] * b1 + c[2] * b2;
        let along = triangle_frame(&self.triangles[tri as usize].p) * k.truncate();
        let tangent = (along - n * n.dot(along)).normalize_or_zero();
        if tangent == Vec3::ZERO {
            return None;
        }
        let w = if k.w < 0.0 { -1.0 } else { 1.0 };
        Some((tangent, n.cross(tangent) * w))
    }

    /// The texel of `map` (into [`Scene::textures`]) at texture coordinates `uv`, bilinear.
    fn texel(&self, map: &TextureMap, uv: Vec2) -> Rgb {
        let uv = map.coords(uv);
        let image = &self.textures[map.texture as usize];
        sample_bilinear(image, uv.x, uv.y, map.wrap[0], map.wrap[1])
    }

    /// Base colour of material `m` at world point `p` with texture coordinates `uv`.
    pub fn base_color(&self, m: &Material, p: Vec3, uv: Vec2) -> Rgb {
        match &m.base {
            ColorSource::Constant(c) => *c,
            ColorSource::Texture { map, tint } => {
                let c = self.texel(map, uv);
                [0, 1, 2].map(|i| c[i] * tint[i])
            }
            ColorSource::Checker { a, b, scale } => {
                let q = floor3(p / *scale);
                if (q.x as i64 + q.y as i64 + q.z as i64).rem_euclid(2) == 0 {
                    *a
                } else {
                    *b
                }
            }
            ColorSource::Noise { a, b, scale } => {
                let q = p / *scale;
                let t = 0.5 * value_noise(q)
                    + 0.3 * value_noise(q * 2.03 + 7.1)
                    + 0.2 * value_noise(q * 4.1 + 3.3);
                lerp3(*a, *b, t.clamp(0.0, 1.0))
            }
        }
    }
}

/// Smooth 3D value noise in [0, 1] from a lattice hash.
fn value_noise(p: Vec3) -> f32 {
    let i = floor3(p);
    let f = p - i;
    let s = f * f * (Vec3::splat(3.0) - 2.0 * f);
    let h = |dx: i32, dy: i32, dz: i32| {
        let mut x = (i.x as i32 + dx) as u32;
        x = x.wrapping_mul(0x9E37_79B1) ^ ((i.y as i32 + dy) as u32).wrapping_mul(0x85EB_CA77);
        x ^= ((i.z as i32 + dz) as u32).wrapping_mul(0xC2B2_AE3D);
        x ^= x >> 15;
        x = x.wrapping_mul(0x2C1B_3C6D);
        x ^= x >> 12;
        (x & 0xFFFF) as f32 / 65535.0
    };
    let l = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = l(h(0, 0, 0), h(1, 0, 0), s.x);
    let x10 = l(h(0, 1, 0), h(1, 1, 0), s.x);
    let x01 = l(h(0, 0, 1), h(1, 0, 1), s.x);
    let x11 = l(h(0, 1, 1), h(1, 1, 1), s.x);
    l(l(x00, x10, s.y), l(x01, x11, s.y), s.z)
}

/// The triangle (0, 0, 0), (1, 0, 0), (0, 1, 0) with normals +z, material 0, object 1.
#[cfg(test)]
pub(crate) fn unit_triangle() -> Triangle {
    Triangle {
        p: [Vec3::ZERO, Vec3::X, Vec3::Y],
        n: [Vec3::Z; 3],
        uv: [Vec2::ZERO; 3],
        material: 0,
        object: 1,
    }
}

/// Asserts that `scene` has one triangle's vertex colours, `want` within 1e-6.
#[cfg(test)]
pub(crate) fn assert_one_triangles_colors(scene: &Scene, want: [Rgb; 3]) {
    assert_eq!(scene.vertex_colors.len(), 1, "{:?}", scene.vertex_colors);
    let got = scene.vertex_colors[0].iter().flatten();
    for (got, want) in got.zip(want.iter().flatten()) {
        assert!((got - want).abs() < 1e-6, "{:?}", scene.vertex_colors);
    }
}

#[cfg(test)]
mod tests {
    /// A tangent kept in the loaded triangle's frame stays the same direction when morph
    /// targets reshape the triangle: here +x, the loaded first edge, seen from the morphed
    /// triangle's frame, whose first edge runs along (1, 1, 0).
    #[test]
    fn tangents_keep_their_direction_through_a_morph() {
        use super::*;
        let loaded = unit_triangle();
        let morphed = Triangle {
            p: [
                Vec3::ZERO,
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(-1.0, 1.0, 0.0),
            ],
            ..loaded
        };
        let mut dst = morphed;
        let mut tangents = [Vec4::ZERO; 3];
        let kept = [Vec4::new(1.0, 0.0, 0.0, 1.0); 3];
        let pose = Pose::new(Mat4::IDENTITY);
        deform(
            &mut dst,
            &morphed,
            &loaded.p,
            Some((&mut tangents, &kept)),
            [&pose; 3],
        );
        let h = std::f32::consts::FRAC_1_SQRT_2;
        for t in tangents {
            assert!((t - Vec4::new(h, -h, 0.0, 1.0)).length() < 1e-6, "{t}");
        }
    }

    /// The range window at known distances: 1 at the light, 1 - 1/16 at half the range,
    /// 1 - 0.8^4 at 0.8 of it, 0 at and beyond it.
    #[test]
    fn a_lights_range_windows_its_falloff() {
        for (d, want) in [
            (0.0, 1.0),
            (1.0, 15.0 / 16.0),
            (1.6, 0.5904),
            (2.0, 0.0),
            (3.0, 0.0),
        ] {
            let got = super::range_window(2.0, d);
            assert!((got - want).abs() < 1e-7, "{d}: {got} vs {want}");
        }
    }

    /// A scene file's `normal_map` is read as data (codes over 255, no sRGB decoding) with its
    /// `normal_scale` (1 if not given), on the material's own textures.
    #[test]
    fn a_scene_files_normal_map_is_read_as_data() {
        let dir = crate::scratch::ScratchDir::new("toml-normal");
        image::RgbImage::from_pixel(1, 1, image::Rgb([200, 100, 255]))
            .save(dir.join("bumps.png"))
            .unwrap();
        let toml = dir.join("scene.toml");
        let material =
            "[[material]]\nname = \"m\"\ntype = \"diffuse\"\nnormal_map = \"bumps.png\"\n";
        for (extra, scale) in [("", 1.0), ("normal_scale = -0.5\n", -0.5)] {
            std::fs::write(&toml, format!("{material}{extra}")).unwrap();
            let scene = super::Scene::load_with(&toml, false).unwrap();
            let nm = scene.materials[0].normal_map.expect("a normal map");
            assert_eq!(nm.scale, scale);
            assert_eq!(
                scene.textures[nm.map.texture as usize].pixels,
                vec![[200.0 / 255.0, 100.0 / 255.0, 1.0]]
            );
        }
    }

    /// Vertex tangents are kept in the triangle's own terms: under a rotation, with a mirror
    /// or without, the frame is the unmoved one carried by the rotation (a mirror turning the
    /// handedness with it); stretched, the tangent stretches as a direction; and a triangle
    /// moved afterwards, as [`Scene::set_time`] moves it, takes its frame along. The unmoved
    /// frame is the tangent (1, 0.5, 0) normalized and z x t, for the normal +z.
    #[test]
    fn vertex_tangents_follow_mirrors_and_motion() {
        use super::{Corners, Material, Scene, unit_triangle};
        use glam::{Mat3, Mat4, Vec3, Vec4};
        let tri = unit_triangle();
        let corners = Corners {
            tangents: Some([Vec4::new(1.0, 0.5, 0.0, 1.0); 3]),
            ..Default::default()
        };
        let placed = |m: Mat4| {
            let mut scene = Scene::empty("<a triangle>");
            scene.add_material(Material::diffuse("m", [0.5; 3]));
            scene.add_object("o");
            scene.add_local_triangles_with([(tri, corners)], m).unwrap();
            scene
        };
        let frame = |scene: &Scene| {
            let n = scene.triangles[0].n[0];
            scene
                .vertex_tangent_frame(0, n, (0.2, 0.3))
                .expect("a frame")
        };
        let close = |a: Vec3, b: Vec3, what: &str| {
            assert!((a - b).length() < 1e-5, "{what}: {a} vs {b}");
        };
        let t0 = Vec3::new(1.0, 0.5, 0.0).normalize();
        let (t, b) = frame(&placed(Mat4::IDENTITY));
        close(t, t0, "tangent");
        close(b, Vec3::Z.cross(t0), "bitangent");
        let turn = Mat4::from_axis_angle(Vec3::new(0.3, -0.8, 0.5).normalize(), 1.1);
        for (name, m) in [
            ("turned", turn),
            (
                "mirrored",
                turn * Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)),
            ),
            ("mirrored in z", Mat4::from_scale(Vec3::new(1.0, 1.0, -1.0))),
        ] {
            let l = Mat3::from_mat4(m);
            let (t, b) = frame(&placed(m));
            close(t, l * t0, name);
            close(b, l * Vec3::Z.cross(t0), name);
        }
        // Stretched: the tangent is a direction (stretched with the triangle), not a normal.
        let (t, b) = frame(&placed(Mat4::from_scale(Vec3::new(2.0, 1.0, 1.0))));
        let stretched = Vec3::new(2.0, 0.5, 0.0).normalize();
        close(t, stretched, "stretched");
        close(b, Vec3::Z.cross(stretched), "stretched");
        let mut scene = placed(Mat4::IDENTITY);
        let l = Mat3::from_mat4(turn);
        let moved = &mut scene.triangles[0];
        moved.p = moved
            .p
            .map(|p| turn.transform_point3(p) + Vec3::new(1.0, 2.0, 3.0));
        moved.n = moved.n.map(|n| l * n);
        let (t, b) = frame(&scene);
        close(t, l * t0, "moved");
        close(b, l * Vec3::Z.cross(t0), "moved");
    }

    /// A scene file's `opacity` below 1 makes the material BLEND with that alpha; 1 leaves it
    /// opaque, and a number outside [0, 1] is refused with the file, material and field named.
    #[test]
    fn a_scene_files_opacity_blends() {
        use super::{AlphaMode, Cutout};
        let dir = crate::scratch::ScratchDir::new("toml-opacity");
        let toml = dir.join("scene.toml");
        let load = |opacity: &str| {
            let text = format!("[[material]]\nname = \"glass\"\ntype = \"glossy\"\n{opacity}");
            std::fs::write(&toml, text).unwrap();
            super::Scene::load_with(&toml, false)
        };
        let cutout = |o: &str| load(o).unwrap().materials[0].cutout;
        let blend = Cutout {
            alpha: 0.3,
            map: None,
            mode: AlphaMode::Blend,
        };
        assert_eq!(cutout("opacity = 0.3"), Some(blend));
        assert_eq!(cutout("opacity = 1.0"), None);
        assert_eq!(cutout(""), None);
        for bad in ["1.5", "-0.1", "nan"] {
            let e = load(&format!("opacity = {bad}")).unwrap_err().to_string();
            assert!(
                e.contains("scene.toml") && e.contains("\"glass\"") && e.contains("`opacity`"),
                "{e}"
            );
            assert!(e.contains("expected a number in [0, 1]"), "{e}");
        }
    }

    /// KHR_texture_transform's two examples: offset (0, 1), rotation pi/2 and scale 0.5 map
    /// the unit square onto "the lower left quadrant of the source image, rotated clockwise
    /// 90 degrees" (u in [0, 0.5], v in [0.5, 1], v down); offset (0, 1) and scale (1, -1)
    /// turn v upside down.
    #[test]
    fn texture_transforms_map_the_extensions_examples() {
        use glam::Vec2;
        let quadrant = super::UvTransform {
            offset: Vec2::new(0.0, 1.0),
            rotation: std::f32::consts::FRAC_PI_2,
            scale: Vec2::splat(0.5),
        };
        // The image's top left corner (0, 0) of the square goes to the quadrant's bottom left,
        // its top right (1, 0) to the quadrant's top left: turned clockwise.
        for (uv, want) in [
            ([0.0, 0.0], [0.0, 1.0]),
            ([1.0, 0.0], [0.0, 0.5]),
            ([0.0, 1.0], [0.5, 1.0]),
            ([1.0, 1.0], [0.5, 0.5]),
        ] {
            let got = quadrant.apply(Vec2::from_array(uv));
            assert!(
                (got - Vec2::from_array(want)).length() < 1e-6,
                "{uv:?}: {got}"
            );
        }
        let flip = super::UvTransform {
            offset: Vec2::new(0.0, 1.0),
            rotation: 0.0,
            scale: Vec2::new(1.0, -1.0),
        };
        assert_eq!(flip.apply(Vec2::new(0.25, 0.125)), Vec2::new(0.25, 0.875));
    }

    /// glTF's smooth spot edge at known angles: full inside the inner cone (20 degrees),
    /// nothing outside the outer one (40 degrees), and between them the square of where the
    /// cosine lies between the two cones' cosines.
    #[test]
    fn a_spot_light_falls_off_between_its_cones_as_gltf_does() {
        let axis = glam::Vec3::new(0.0, 1.0, 0.0);
        let spot = super::Spot::new(axis, 20f32.to_radians(), 40f32.to_radians());
        let at = |deg: f32| {
            let a = deg.to_radians();
            // Tilted away from the axis about z.
            spot.falloff(glam::Vec3::new(a.sin(), a.cos(), 0.0))
        };
        let (ci, co) = (20f64.to_radians().cos(), 40f64.to_radians().cos());
        for deg in [0.0, 10.0, 19.9] {
            assert!((at(deg) - 1.0).abs() < 1e-6, "{deg} degrees: {}", at(deg));
        }
        for deg in [40.1, 60.0, 90.0, 180.0] {
            assert_eq!(at(deg), 0.0, "{deg} degrees");
        }
        for deg in [25.0f64, 30.0, 35.0] {
            let t = (deg.to_radians().cos() - co) / (ci - co);
            let want = t * t;
            let got = at(deg as f32) as f64;
            assert!(
                (got - want).abs() < 1e-5,
                "{deg} degrees: {got}, expected {want}"
            );
        }
        // The cosine halfway between the cones: a quarter.
        let half = ((ci + co) / 2.0).acos().to_degrees() as f32;
        assert!((at(half) - 0.25).abs() < 1e-4, "{}", at(half));
        // Equal cones make a hard edge, not a division by zero.
        let hard = super::Spot::new(axis, 0.5, 0.5);
        assert_eq!(hard.falloff(axis), 1.0);
        assert_eq!(
            hard.falloff(glam::Vec3::new(0.6f32.sin(), 0.6f32.cos(), 0.0)),
            0.0
        );
    }

    #[test]
    fn texture_wrap_modes_map_coordinates_outside_the_image() {
        // A 2 x 1 image: pixel 0 covers u in [0, 0.5), pixel 1 [0.5, 1).
        let (a, b) = ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let img = super::RgbImage {
            width: 2,
            height: 1,
            pixels: vec![a, b],
        };
        use super::Wrap::*;
        // u = 1.25 repeats 0.25 (pixel 0), mirrors 0.75 (pixel 1), clamps to pixel 1;
        // u = 1.75 repeats 0.75, mirrors 0.25, clamps to pixel 1; u = -0.25 repeats 0.75,
        // mirrors 0.25, clamps to pixel 0.
        for (wrap, want) in [(Repeat, [a, b, b]), (Mirror, [b, a, a]), (Clamp, [b, b, a])] {
            for (u, want) in [1.25, 1.75, -0.25].into_iter().zip(want) {
                assert_eq!(
                    super::sample_bilinear(&img, u, 0.5, wrap, Clamp),
                    want,
                    "{wrap:?} at u = {u}"
                );
            }
        }
    }

    /// `floor` against `f32::floor`, bit for bit: every 509th f32 bit pattern, the values
    /// around each integer from -70 to 70, around 2^23 and 2^31, signed zeros, infinities
    /// and NaN. Every f32 was checked once, offline: no mismatch.
    #[test]
    fn floor_is_f32_floor() {
        let check = |x: f32| {
            let (got, want) = (super::floor(x), x.floor());
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "floor({x:e}) = {got:e}, expected {want:e}"
            );
        };
        (0..=u32::MAX)
            .step_by(509)
            .map(f32::from_bits)
            .for_each(check);
        let near = |x: f32| {
            let b = x.to_bits();
            [b - 2, b - 1, b, b + 1, b + 2].map(f32::from_bits)
        };
        for i in (-70..=70).filter(|&i| i != 0) {
            near(i as f32).into_iter().for_each(check);
        }
        for x in [8_388_608.0f32, 2_147_483_648.0, 0.5, 1e-40] {
            near(x).into_iter().for_each(check);
            near(-x).into_iter().for_each(check);
        }
        for x in [
            0.0,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ] {
            check(x);
        }
        assert_eq!(super::floor(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(super::floor(-0.25), -1.0);
    }
}
