//! glTF 2.0 (`.gltf` with its buffers, or `.glb`) through the `gltf` crate: the default scene's
//! node hierarchy with its transforms, triangle primitives (lists, strips and fans; points and
//! lines are skipped), base colour factor and texture (through the texture coordinate set it
//! names, with its sampler's wrap modes and `KHR_texture_transform`; filters are bilinear), emissive factor (times `KHR_materials_emissive_strength`) and texture (through the same coordinate set), and a glossy coat for
//! smooth or metallic materials (roughness^2 as GGX alpha; reflectance 0.04 at normal incidence,
//! or `KHR_materials_ior`'s, coloured and weakened by `KHR_materials_specular`
//! ([`Ctx::specular`]), blended to the base colour, and the diffuse base to black, by
//! metalness), scaled per texel
//! by a `metallicRoughnessTexture` (green: roughness, blue: metalness; linear), alpha
//! modes MASK and BLEND as a [`Cutout`] (the base colour's alpha against `alphaCutoff`, or
//! as the chance that a ray meets the surface), a normal texture (with the mesh's `TANGENT`s
//! where it has them) and vertex colours (`COLOR_0`). A primitive without a material gets a grey Lambertian, albedo 0.7, as a bare
//! OBJ does. `KHR_lights_punctual` lights are placed by their nodes ([`Ctx::light`]).
//! Animations (translation, rotation and scale channels, [`Ctx::animations`]) move the
//! meshes and lights under the nodes they target ([`super::animation`]), skins bend their
//! meshes with their joints ([`Ctx::skinned_mesh`]), and morph targets move vertices by their
//! weights, fixed or animated ([`Ctx::targets`]). `KHR_materials_unlit` materials keep their
//! base colour alone ([`Material::unlit`]). Vertex attributes may be quantized
//! (`KHR_mesh_quantization`, [`Ctx::attribute_types`], [`Ctx::read_floats`]).

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use glam::{DAffine3, Mat3, Mat4, Vec2, Vec3, Vec4};
use gltf::accessor::{DataType, Dimensions, Item, Iter};

use super::animation::{
    AnimationChoice, Channel, Interpolation, Joint, Link, Morph, Motion, NodeMotion, NodeTrack,
    Playback, Skin,
};
use super::{
    AlphaImage, AlphaMode, Animated, AnimatedLight, ColorSource, Corners, Cutout, Glossy, Material,
    NormalMap, Rgb, Scene, Specular, TextureMap, Triangle, UvTransform, Wrap,
};
use crate::error::{Error, Result};
use crate::io::{RgbImage, srgb_to_linear};

pub(super) fn load(
    scene: &mut Scene,
    path: &Path,
    object: u32,
    world_from_asset: Mat4,
    material_override: Option<u32>,
    playback: &Playback,
) -> Result<()> {
    let Import {
        doc,
        buffers,
        images,
        quantized,
    } = import(path)?;
    for ext in doc.extensions_used().filter(|e| !REQUIRABLE.contains(e)) {
        scene.note(format!(
            "{}: uses the glTF extension {ext}, which rigtrace does not read; it renders as if \
             the file did not use it",
            path.display()
        ));
    }
    let gscene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| Error::parse(path, "the file has no scene"))?;
    let mut ctx = Ctx {
        scene,
        path,
        object,
        images: &images,
        buffers: &buffers,
        materials: HashMap::new(),
        textures: HashMap::new(),
        alpha_maps: HashMap::new(),
        material_override,
        tracks: HashMap::new(),
        weights: HashMap::new(),
        outer: world_from_asset,
        chains: doc.skins().next().map(|_| HashMap::new()),
        skinned: Vec::new(),
        quantized,
    };
    (ctx.tracks, ctx.weights) = ctx.animations(&doc, playback)?;
    for node in gscene.nodes() {
        ctx.node(&node, world_from_asset, &mut Vec::new(), &mut Vec::new())?;
    }
    // Skinned meshes once every joint's place in the hierarchy is known.
    for index in std::mem::take(&mut ctx.skinned) {
        if let Some(node) = doc.nodes().nth(index) {
            ctx.skinned_mesh(&node)?;
        }
    }
    Ok(())
}

/// The extension that widens the types of vertex attributes ([`Ctx::attribute_types`]).
const QUANTIZATION: &str = "KHR_mesh_quantization";

/// The extension that sets a material's index of refraction ([`Ctx::material`]).
const IOR: &str = "KHR_materials_ior";

/// The extension that makes a material shadeless ([`Material::unlit`]).
const UNLIT: &str = "KHR_materials_unlit";

/// The extension that colours and weakens a dielectric coat ([`Glossy::specular`]).
const SPECULAR: &str = "KHR_materials_specular";

/// The glTF extensions a file may list in `extensionsRequired`: those the loader reads (any
/// other in `extensionsUsed` is a [`Scene::notes`] entry).
const REQUIRABLE: [&str; 7] = [
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    IOR,
    SPECULAR,
    UNLIT,
    QUANTIZATION,
    "KHR_texture_transform",
];

/// A glTF file as read by [`import`].
struct Import {
    doc: gltf::Document,
    buffers: Vec<gltf::buffer::Data>,
    images: Vec<gltf::image::Data>,
    /// Whether the file lists `KHR_mesh_quantization` (in `extensionsUsed` or
    /// `extensionsRequired`).
    quantized: bool,
}

/// Reads the glTF or GLB file at `path` as `gltf::import` does (the document validated, its
/// buffers and images loaded from beside it), except that the file may require any extension
/// in [`REQUIRABLE`], some of which the gltf crate refuses (`KHR_mesh_quantization`, since
/// it does not read the types it allows; the material extensions it was not built to parse,
/// which the loader reads from their JSON). A required extension outside [`REQUIRABLE`] is
/// an error naming it; so is a buffer or image file that is missing, and a truncated GLB.
fn import(path: &Path) -> Result<Import> {
    // A missing file it refers to is named; a short GLB said only 'failed to fill whole
    // buffer'.
    let fail = |e: gltf::Error| {
        let why = missing_reference(path).or_else(|| truncated_glb(path));
        Error::parse(path, why.unwrap_or_else(|| e.to_string()))
    };
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_reader_without_validation(std::io::BufReader::new(file)).map_err(fail)?;
    let mut json = document.into_json();
    if let Some(ext) = json
        .extensions_required
        .iter()
        .find(|e| !REQUIRABLE.contains(&e.as_str()))
    {
        return Err(Error::parse(
            path,
            format!(
                "extensionsRequired lists {ext:?}, which rigtrace does not read; expected only {}",
                REQUIRABLE.join(", ")
            ),
        ));
    }
    let quantized = json
        .extensions_used
        .iter()
        .chain(&json.extensions_required)
        .any(|e| e == QUANTIZATION);
    // The gltf crate refuses required extensions it does not know; these the loader reads.
    json.extensions_required
        .retain(|e| !REQUIRABLE.contains(&e.as_str()));
    let doc = gltf::Document::from_json(json).map_err(fail)?;
    let base = path.parent().unwrap_or(Path::new("."));
    let buffers = gltf::import_buffers(&doc, Some(base), blob).map_err(fail)?;
    let images = gltf::import_images(&doc, Some(base), &buffers).map_err(fail)?;
    Ok(Import {
        doc,
        buffers,
        images,
        quantized,
    })
}

/// A vertex attribute that may be quantized ([`Ctx::attribute_types`]).
#[derive(Clone, Copy)]
enum Attribute {
    Position,
    Normal,
    Tangent,
    TexCoord,
    /// A morph target's position offsets.
    TargetPosition,
    /// A morph target's normal offsets.
    TargetNormal,
}

impl Attribute {
    /// The component types `KHR_mesh_quantization` allows for the attribute, and whether
    /// integers there must be normalized.
    fn quantized(self) -> (&'static [DataType], bool) {
        use DataType::{F32, I8, I16, U8, U16};
        match self {
            Attribute::Position | Attribute::TexCoord => (&[F32, I8, U8, I16, U16], false),
            Attribute::TargetPosition => (&[F32, I8, I16], false),
            Attribute::Normal | Attribute::Tangent | Attribute::TargetNormal => {
                (&[F32, I8, I16], true)
            }
        }
    }
}

/// `types` as "F32 or U8 or U16", for errors.
fn type_list(types: &[DataType]) -> String {
    types
        .iter()
        .map(|t| format!("{t:?}"))
        .collect::<Vec<_>>()
        .join(" or ")
}

/// Whether material `m` is unlit (`KHR_materials_unlit`, [`Material::unlit`]).
fn is_unlit(m: &gltf::Material) -> bool {
    m.extension_value(UNLIT).is_some()
}

/// Material `m`'s index of refraction (`KHR_materials_ior`; 1.5 without it): at least 1, or 0
/// (a Fresnel term of 1). The error says what is wrong, from the extension's name on.
fn ior_of(m: &gltf::Material) -> std::result::Result<f64, String> {
    let Some(v) = m.extension_value(IOR) else {
        return Ok(1.5);
    };
    if !v.is_object() {
        return Err(format!("{IOR} is {v}; expected an object"));
    }
    let Some(ior) = v.get("ior") else {
        return Ok(1.5);
    };
    ior.as_f64()
        .filter(|&ior| ior == 0.0 || (ior >= 1.0 && ior.is_finite()))
        .ok_or_else(|| {
            format!("{IOR}'s ior {ior}; expected a number >= 1, or 0 (a Fresnel term of 1)")
        })
}

/// Whether lit material `m` gets a coat, and then its dielectric reflectance at normal
/// incidence before the strength and its strength ([`Glossy::specular`],
/// [`Glossy::specular_strength`]): `((ior - 1) / (ior + 1))^2` (1 for an ior of 0, as
/// `KHR_materials_ior` asks) times `KHR_materials_specular`'s colour factor, and its
/// `specularFactor` (1 each without it). A smooth, metallic or textured material gets a coat;
/// a rough dielectric none (its 4 % is left to the base), unless its reflectance is above
/// 4 %; and a dielectric of strength 0 none at all (it has nothing to reflect). The error
/// says what is wrong, from the extension's name on.
fn coat_of(m: &gltf::Material) -> std::result::Result<Option<(Rgb, f32)>, String> {
    let pbr = m.pbr_metallic_roughness();
    let (metal, rough) = (pbr.metallic_factor(), pbr.roughness_factor());
    let ior = ior_of(m)?;
    let fresnel = ((ior - 1.0) / (ior + 1.0)).powi(2) as f32;
    let (color, strength, strong) = match m.specular() {
        None => ([1.0; 3], 1.0, ior == 0.0 || ior > 1.5),
        Some(ext) => {
            let (color, strength) = (ext.specular_color_factor(), ext.specular_factor());
            if !(0.0..=1.0).contains(&strength) {
                return Err(format!(
                    "{SPECULAR}'s specularFactor {strength}; expected a number in [0, 1]"
                ));
            }
            if !color.iter().all(|c| c.is_finite() && *c >= 0.0) {
                return Err(format!(
                    "{SPECULAR}'s specularColorFactor {color:?}; expected finite numbers >= 0"
                ));
            }
            let f0 = color.map(|c| (fresnel * c).min(1.0) * strength);
            (color, strength, f0.iter().any(|&c| c > 0.04 + 1e-6))
        }
    };
    let textured = pbr.metallic_roughness_texture().is_some();
    let coated = textured || rough < 0.6 || metal > 0.5 || strong;
    Ok((coated && (metal > 0.0 || strength > 0.0)).then(|| (color.map(|c| fresnel * c), strength)))
}

/// A sampler's interpolation.
fn interpolation_of(sampler: &gltf::animation::Sampler) -> Interpolation {
    match sampler.interpolation() {
        gltf::animation::Interpolation::Step => Interpolation::Step,
        gltf::animation::Interpolation::Linear => Interpolation::Linear,
        gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
    }
}

/// f64 from f32, for the animation's arithmetic.
fn to_f64(m: Mat4) -> DAffine3 {
    DAffine3::from_mat4(glam::DMat4::from_cols_array(
        &m.to_cols_array().map(f64::from),
    ))
}

type Tracks = HashMap<usize, Arc<NodeTrack>>;
/// A morph target's position offsets and, if it has them, normal offsets, per vertex.
type Target = (Vec<Vec3>, Option<Vec<Vec3>>);
type WeightTracks = HashMap<usize, Arc<Vec<Channel<f64>>>>;

/// How one instance of a mesh bends: by its skin, and by its morph targets' weights.
#[derive(Default)]
struct Bend {
    skin: Option<Skin>,
    /// The targets' weights where no animation moves them (the node's, else the mesh's;
    /// empty: all 0), applied as the mesh is loaded.
    fixed: Vec<f32>,
    /// The targets, where an animation moves their weights.
    morph: Option<Morph>,
}

struct Ctx<'a> {
    scene: &'a mut Scene,
    path: &'a Path,
    object: u32,
    images: &'a [gltf::image::Data],
    buffers: &'a [gltf::buffer::Data],
    materials: HashMap<Option<usize>, u32>,
    /// Scene texture of each (image, decoded from sRGB).
    textures: HashMap<(usize, bool), u32>,
    /// Scene alpha map of each image (`None`: its alpha is 1 everywhere).
    alpha_maps: HashMap<usize, Option<u32>>,
    material_override: Option<u32>,
    /// The animated nodes (by index) of the animations that play.
    tracks: Tracks,
    /// The nodes (by index) whose morph target weights they animate: a channel per target.
    weights: WeightTracks,
    /// World from asset.
    outer: Mat4,
    /// Each node's links from the root (its own last), if the file has skins.
    chains: Option<HashMap<usize, Vec<Link>>>,
    /// The nodes with a skinned mesh, loaded after the hierarchy ([`Ctx::skinned_mesh`]).
    skinned: Vec<usize>,
    /// Whether the file uses `KHR_mesh_quantization` ([`Ctx::attribute_types`]).
    quantized: bool,
}

impl Ctx<'_> {
    /// Adds `node`'s meshes and lights and its children's, `ancestors` the nodes above it (a
    /// cycle is an error, not a stack overflow) and `links` their transforms from the root.
    /// Meshes and lights under an animated node are loaded at the asset's outer transform
    /// alone and move by [`NodeMotion`] ([`Scene::animated`], [`Scene::animated_lights`]).
    fn node(
        &mut self,
        node: &gltf::Node,
        parent: Mat4,
        ancestors: &mut Vec<usize>,
        links: &mut Vec<Link>,
    ) -> Result<()> {
        if ancestors.contains(&node.index()) {
            return Err(Error::parse(
                self.path,
                format!(
                    "node {} is among its own ancestors (its `children` form a cycle); expected \
                     the nodes to form trees",
                    node.index()
                ),
            ));
        }
        let local = self.local_transform(node)?;
        let world = parent * local;
        links.push(match self.tracks.get(&node.index()) {
            Some(track) => Link::Node(track.clone()),
            None => Link::Fixed(to_f64(local)),
        });
        if let Some(chains) = &mut self.chains {
            chains.insert(node.index(), links.clone());
        }
        let motion = links
            .iter()
            .any(|l| matches!(l, Link::Node(_)))
            .then(|| Motion {
                track: None,
                nodes: Some(NodeMotion::new(to_f64(self.outer), links.clone())),
            });
        let placed = if motion.is_some() { self.outer } else { world };
        let (first_triangle, first_light) = (self.scene.triangles.len(), self.scene.lights.len());
        if let Some(light) = node.light() {
            self.light(&light, node, placed)?;
        }
        let mut morph = None;
        match node.mesh() {
            Some(_) if node.skin().is_some() => self.skinned.push(node.index()),
            Some(mesh) => {
                let mut bend = self.bend(node, &mesh, None);
                self.mesh(&mesh, placed, &mut bend)?;
                morph = bend.morph;
            }
            None => {}
        }
        // Triangles whose morph target weights move, if nothing else, move by them alone.
        let motion = match (motion, &morph) {
            (None, Some(_)) => Some(Motion {
                track: None,
                nodes: None,
            }),
            (motion, _) => motion,
        };
        let has_nodes = motion.as_ref().is_some_and(|m| m.nodes.is_some());
        if let Some(motion) = motion {
            let scene = &mut *self.scene;
            let file = self.path.file_name().map(|f| f.to_string_lossy());
            for index in (first_light..scene.lights.len()).filter(|_| has_nodes) {
                let light = node.light().expect("the node's light, added above");
                scene.animated_lights.push(AnimatedLight {
                    index,
                    label: format!(
                        "glTF light {} ({:?}) of {}",
                        light.index(),
                        light.name().unwrap_or(""),
                        file.as_deref().unwrap_or_default()
                    ),
                    local: scene.lights[index],
                    motion: motion.clone(),
                });
            }
            let range = first_triangle..scene.triangles.len();
            if !range.is_empty() {
                scene.animated.push(Animated {
                    local: scene.triangles[range.clone()].to_vec(),
                    local_tangents: scene
                        .vertex_tangents
                        .get(range.clone())
                        .map_or_else(Vec::new, <[_]>::to_vec),
                    range,
                    motion,
                    skin: None,
                    morph,
                });
            }
        }
        ancestors.push(node.index());
        for child in node.children() {
            self.node(&child, world, ancestors, links)?;
        }
        ancestors.pop();
        links.pop();
        Ok(())
    }

    /// How `node`'s instance of `mesh` bends: by `skin`, and by its morph target weights
    /// (animated, or the node's, else the mesh's).
    fn bend(&self, node: &gltf::Node, mesh: &gltf::Mesh, skin: Option<Skin>) -> Bend {
        match self.weights.get(&node.index()) {
            Some(channels) => Bend {
                skin,
                fixed: Vec::new(),
                morph: Some(Morph::new(channels.to_vec())),
            },
            None => Bend {
                skin,
                fixed: node.weights().or(mesh.weights()).unwrap_or(&[]).to_vec(),
                morph: None,
            },
        }
    }

    /// Adds `mesh`'s triangle primitives (lists, strips and fans) placed by `world`, bent by
    /// `bend`.
    fn mesh(&mut self, mesh: &gltf::Mesh, world: Mat4, bend: &mut Bend) -> Result<()> {
        use gltf::mesh::Mode;
        for prim in mesh.primitives() {
            if matches!(
                prim.mode(),
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
            ) {
                let at = format!(
                    "mesh {} ({:?}) primitive {}",
                    mesh.index(),
                    mesh.name().unwrap_or(""),
                    prim.index()
                );
                self.primitive(&prim, world, &at, bend)?;
            }
        }
        Ok(())
    }

    /// Adds the mesh of `node`, bent by its skin: each vertex moves with the sum of its
    /// joints' transforms from the asset's root, each times its inverse bind matrix
    /// (identity where the skin has none), weighted by its weights. As glTF asks, the node's
    /// own transform is ignored. A skin whose joints no animation moves poses the mesh once;
    /// otherwise it is posed per frame ([`Scene::animated`]). Checked: the inverse bind
    /// matrices (one finite MAT4 per joint) and that every joint is a node of the scene.
    fn skinned_mesh(&mut self, node: &gltf::Node) -> Result<()> {
        let (Some(skin), Some(mesh)) = (node.skin(), node.mesh()) else {
            return Ok(());
        };
        let at = format!(
            "skin {} ({:?}), of node {}",
            skin.index(),
            skin.name().unwrap_or(""),
            node.index()
        );
        let path = self.path;
        let fail = |why: String| Err(Error::parse(path, format!("{at}: {why}")));
        let joints: Vec<gltf::Node> = skin.joints().collect();
        if joints.is_empty() {
            return fail("has no joints; expected at least one".into());
        }
        let binds: Vec<Mat4> = match skin.inverse_bind_matrices() {
            Some(acc) => {
                let mat4 = (Dimensions::Mat4, &[DataType::F32][..]);
                let count = Some((joints.len(), "one per joint"));
                self.check_accessor(&acc, &at, "inverseBindMatrices", mat4, count)?;
                let reader = skin.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
                let binds: Vec<Mat4> = reader
                    .read_inverse_bind_matrices()
                    .into_iter()
                    .flatten()
                    .map(|m| Mat4::from_cols_array_2d(&m))
                    .collect();
                if let Some(k) = binds.iter().position(|m| !m.is_finite()) {
                    return fail(format!(
                        "inverse bind matrix {k} is {:?}; expected finite numbers",
                        binds[k].to_cols_array()
                    ));
                }
                let last_row = |m: &Mat4| Vec4::new(m.x_axis.w, m.y_axis.w, m.z_axis.w, m.w_axis.w);
                if let Some(k) = binds
                    .iter()
                    .position(|m| !last_row(m).abs_diff_eq(Vec4::W, 1e-5))
                {
                    return fail(format!(
                        "inverse bind matrix {k} has the last row {:?}; expected an affine \
                         matrix, its last row [0, 0, 0, 1]",
                        last_row(&binds[k]).to_array()
                    ));
                }
                binds
            }
            None => vec![Mat4::IDENTITY; joints.len()],
        };
        let outer = to_f64(self.outer);
        let outer_inverse = outer.inverse();
        let mut list = Vec::with_capacity(joints.len());
        for (k, (joint, bind)) in joints.iter().zip(binds).enumerate() {
            let Some(chain) = self.chains.as_ref().and_then(|c| c.get(&joint.index())) else {
                return fail(format!(
                    "joint {k} is node {}, which is not in the scene loaded; expected joints \
                     among its nodes",
                    joint.index()
                ));
            };
            list.push(Joint {
                nodes: NodeMotion::new(outer, chain.clone()),
                bind: outer * to_f64(bind) * outer_inverse,
            });
        }
        let mut bend = self.bend(node, &mesh, Some(Skin::new(list)));
        let first = self.scene.triangles.len();
        self.mesh(&mesh, self.outer, &mut bend)?;
        let range = first..self.scene.triangles.len();
        if range.is_empty() {
            return Ok(());
        }
        let scene = &mut *self.scene;
        let animated = Animated {
            local: scene.triangles[range.clone()].to_vec(),
            local_tangents: scene
                .vertex_tangents
                .get(range.clone())
                .map_or_else(Vec::new, <[_]>::to_vec),
            range: range.clone(),
            motion: Motion {
                track: None,
                nodes: None,
            },
            skin: bend.skin,
            morph: bend.morph,
        };
        let still = animated.morph.is_none() && animated.skin.as_ref().is_some_and(Skin::is_static);
        if !still {
            scene.animated.push(animated);
            return Ok(());
        }
        scene.pose_once(&animated, 0.0);
        let posed = scene.triangles[range].iter().flat_map(|t| t.p);
        if let Some(p) = posed.into_iter().find(|v| !super::within_far(*v)) {
            return fail(format!("poses {}", super::far_vertex(p)));
        }
        Ok(())
    }

    /// Primitive `prim`'s morph targets (at `at`), each as its position offsets (zero where
    /// it has none) and its normal offsets if it has them, one per vertex of its `vertices`:
    /// checked VEC3 floats (or `KHR_mesh_quantization`'s integers, [`Ctx::attribute_types`]),
    /// finite. Tangent offsets are not read.
    fn targets(&self, prim: &gltf::Primitive, at: &str, vertices: usize) -> Result<Vec<Target>> {
        let count = Some((vertices, "one per vertex"));
        let mut out = Vec::new();
        for (j, target) in prim.morph_targets().enumerate() {
            let read = |what: &str, acc: Option<gltf::Accessor>, attr| -> Result<_> {
                let Some(acc) = acc else { return Ok(None) };
                let name = format!("morph target {j}'s {what}");
                self.check_attribute(&acc, at, &name, attr, count)?;
                let offsets: Option<Vec<Vec3>> = self
                    .read_floats(&acc)
                    .map(|d| d.into_iter().map(Vec3::from_array).collect());
                if let Some(offsets) = &offsets {
                    let finite = (|p: &Vec3| p.is_finite(), "finite numbers");
                    let what = format!("a non-finite morph target {j} {what} offset");
                    self.check_vertices(at, &what, offsets, finite)?;
                }
                Ok(offsets)
            };
            let positions = read("POSITION", target.positions(), Attribute::TargetPosition)?;
            let normals = read("NORMAL", target.normals(), Attribute::TargetNormal)?;
            out.push((
                positions.unwrap_or_else(|| vec![Vec3::ZERO; vertices]),
                normals,
            ));
        }
        Ok(out)
    }

    /// Each of primitive `prim`'s vertices' (joint, weight) pairs, from its `JOINTS_n` and
    /// `WEIGHTS_n` sets, for a skin of `joints` joints; `used` says which vertices its
    /// triangles use. Checked: each set has both or neither, set 0 is there and the sets are
    /// numbered without gaps, joints are unsigned bytes or shorts and weights floats or
    /// normalized unsigned bytes or shorts, one per vertex; for the vertices used, weights are
    /// finite and not negative, the joints of weights other than 0 are below `joints`, and the
    /// weights sum to 1 within 1 % (they are then scaled to sum to 1). Pairs of weight 0, and
    /// the unused vertices' pairs, are dropped.
    fn influences(
        &self,
        prim: &gltf::Primitive,
        at: &str,
        used: &[bool],
        joints: usize,
    ) -> Result<Vec<Vec<(u32, f64)>>> {
        let vertices = used.len();
        use gltf::Semantic;
        let fail = |why: String| Err(Error::parse(self.path, format!("{at}: {why}")));
        let mut out = vec![Vec::new(); vertices];
        let mut set = 0;
        loop {
            let (j, w) = match (
                prim.get(&Semantic::Joints(set)),
                prim.get(&Semantic::Weights(set)),
            ) {
                (None, None) => break,
                (Some(j), Some(w)) => (j, w),
                (j, _) => {
                    let (has, lacks) = if j.is_some() {
                        ("JOINTS", "WEIGHTS")
                    } else {
                        ("WEIGHTS", "JOINTS")
                    };
                    return fail(format!(
                        "has {has}_{set} but no {lacks}_{set}; expected both"
                    ));
                }
            };
            let count = Some((vertices, "one per vertex"));
            let ints = [DataType::U8, DataType::U16];
            let (jname, wname) = (format!("JOINTS_{set}"), format!("WEIGHTS_{set}"));
            self.check_accessor(&j, at, &jname, (Dimensions::Vec4, &ints), count)?;
            let floats = [DataType::F32, DataType::U8, DataType::U16];
            self.check_accessor(&w, at, &wname, (Dimensions::Vec4, &floats), count)?;
            self.check_normalized(&w, at, &wname)?;
            let reader = prim.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
            let js: Vec<[u16; 4]> = reader
                .read_joints(set)
                .map(|r| r.into_u16().collect())
                .unwrap_or_default();
            let mut ws: Vec<[f32; 4]> = reader
                .read_weights(set)
                .map(|r| r.into_f32().collect())
                .unwrap_or_default();
            for (w, _) in ws.iter_mut().zip(used).filter(|(_, used)| !**used) {
                *w = [0.0; 4];
            }
            let ok = |w: &[f32; 4]| w.iter().all(|x| x.is_finite() && *x >= 0.0);
            self.check_vertices(at, &wname, &ws, (ok, "finite numbers >= 0"))?;
            for (v, (j, w)) in js.iter().zip(&ws).enumerate() {
                for (&joint, &weight) in j.iter().zip(w).filter(|(_, w)| **w != 0.0) {
                    if usize::from(joint) >= joints {
                        return fail(format!(
                            "vertex {v} has {jname} {j:?} with {wname} {w:?}; expected joints \
                             below the skin's {joints} where the weight is not 0"
                        ));
                    }
                    out[v].push((u32::from(joint), f64::from(weight)));
                }
            }
            set += 1;
        }
        if set == 0 {
            return fail("is skinned but has no JOINTS_0 and WEIGHTS_0; expected both".into());
        }
        let beyond = prim.attributes().find_map(|(semantic, _)| match semantic {
            gltf::Semantic::Joints(k) | gltf::Semantic::Weights(k) if k > set => Some(k),
            _ => None,
        });
        if let Some(k) = beyond {
            return fail(format!(
                "has JOINTS_{k} or WEIGHTS_{k} but no JOINTS_{set} and WEIGHTS_{set}; expected \
                 sets numbered from 0 without gaps"
            ));
        }
        for (v, pairs) in out.iter_mut().enumerate().filter(|(v, _)| used[*v]) {
            let sum: f64 = pairs.iter().map(|p| p.1).sum();
            if !((sum - 1.0).abs() <= 0.01) {
                return fail(format!(
                    "vertex {v}'s weights sum to {sum}; expected 1 (within 1 %)"
                ));
            }
            for pair in pairs.iter_mut() {
                pair.1 /= sum;
            }
        }
        Ok(out)
    }

    /// The animated nodes of the animations that `choice` plays (a choice of none there is
    /// an [`Error::Field`] at `animation`, for the scene file to name its own field), checked: each channel's
    /// times and values (translation and scale VEC3 floats; rotations VEC4 floats or
    /// normalized integers, unit quaternions within 1 %), at most one channel per node
    /// property among them, and no animated node with a `matrix`; and the morph target
    /// weights they animate, by node ([`Ctx::weight_channels`]). With `playback.looped`, each
    /// animation's channels repeat over its length, its channels' last key time.
    fn animations(
        &self,
        doc: &gltf::Document,
        playback: &Playback,
    ) -> Result<(Tracks, WeightTracks)> {
        let choice = &playback.choice;
        use gltf::animation::Property;
        use gltf::animation::util::ReadOutputs;
        let all: Vec<gltf::Animation> = doc.animations().collect();
        let describe =
            |a: &gltf::Animation| format!("animation {} ({:?})", a.index(), a.name().unwrap_or(""));
        let names = || all.iter().map(describe).collect::<Vec<_>>().join(", ");
        let playing: Vec<&gltf::Animation> = match choice {
            AnimationChoice::All => all.iter().collect(),
            AnimationChoice::None => Vec::new(),
            AnimationChoice::Named(name) => {
                let found: Vec<_> = all
                    .iter()
                    .filter(|a| a.name() == Some(name.as_str()))
                    .collect();
                if found.len() != 1 {
                    let among = if all.is_empty() {
                        "(the file has none)".to_owned()
                    } else {
                        names()
                    };
                    let why = format!(
                        "{} has {} animations named {name:?}; expected one among: {among}",
                        self.path.display(),
                        found.len(),
                    );
                    return Err(Error::field(self.path, "animation", why));
                }
                found
            }
            AnimationChoice::Index(i) => match all.get(*i) {
                Some(a) => vec![a],
                None => {
                    let why = format!(
                        "{} has {} animations, so no animation {i}; expected an index below {}",
                        self.path.display(),
                        all.len(),
                        all.len()
                    );
                    return Err(Error::field(self.path, "animation", why));
                }
            },
        };
        let mut owner: HashMap<(usize, u8), String> = HashMap::new();
        let mut tracks: HashMap<usize, NodeTrack> = HashMap::new();
        let mut weights = HashMap::new();
        for anim in playing {
            // The animation's length, for a loop (0: it does not loop).
            let mut period: f64 = 0.0;
            for ch in anim.channels().filter(|_| playback.looped) {
                let at = format!("{} channel {}", describe(anim), ch.index());
                let times = self.key_times(&ch, &at)?;
                period = period.max(times.last().copied().unwrap_or(0.0));
            }
            for ch in anim.channels() {
                let at = format!("{} channel {}", describe(anim), ch.index());
                let fail = |why: String| Err(Error::parse(self.path, format!("{at}: {why}")));
                let (target, property) = (ch.target().node(), ch.target().property());
                let slot = match property {
                    Property::Translation => 0,
                    Property::Rotation => 1,
                    Property::Scale => 2,
                    Property::MorphTargetWeights => 3,
                };
                if let Some(other) = owner.insert((target.index(), slot), at.clone()) {
                    return fail(format!(
                        "animates the {property:?} of node {} as {other} does; expected one \
                         animation per node property: choose one with `animation = \"name\"` \
                         (or its index) on the scene file's object",
                        target.index()
                    ));
                }
                if property == Property::MorphTargetWeights {
                    let channels = self.weight_channels(&ch, &at, period)?;
                    weights.insert(target.index(), Arc::new(channels));
                    continue;
                }
                let (translation, rotation, scale) = match target.transform() {
                    gltf::scene::Transform::Decomposed {
                        translation,
                        rotation,
                        scale,
                    } => (translation, rotation, scale),
                    gltf::scene::Transform::Matrix { .. } => {
                        return fail(format!(
                            "animates node {}, which has a `matrix`; expected an animated node \
                             to have translation, rotation and scale",
                            target.index()
                        ));
                    }
                };
                let sampler = ch.sampler();
                let interpolation = interpolation_of(&sampler);
                let (input, output) = (sampler.input(), sampler.output());
                let times = self.key_times(&ch, &at)?;
                let (per, count) = match interpolation {
                    Interpolation::CubicSpline => ("three per keyframe", 3 * input.count()),
                    _ => ("one per keyframe", input.count()),
                };
                let types: &[DataType] = match property {
                    Property::Rotation => &[
                        DataType::F32,
                        DataType::I8,
                        DataType::U8,
                        DataType::I16,
                        DataType::U16,
                    ],
                    _ => &[DataType::F32],
                };
                let dims = if property == Property::Rotation {
                    Dimensions::Vec4
                } else {
                    Dimensions::Vec3
                };
                self.check_accessor(&output, &at, "output", (dims, types), Some((count, per)))?;
                if property == Property::Rotation {
                    self.check_normalized(&output, &at, "output")?;
                }
                let reader = ch.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
                let values: Vec<[f32; 4]> = match reader.read_outputs() {
                    Some(ReadOutputs::Translations(v)) | Some(ReadOutputs::Scales(v)) => {
                        v.map(|[x, y, z]| [x, y, z, 0.0]).collect()
                    }
                    Some(ReadOutputs::Rotations(r)) => r.into_f32().collect(),
                    _ => Vec::new(),
                };
                let keyed = |k: usize| interpolation != Interpolation::CubicSpline || k % 3 == 1;
                if let Some(k) = values.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
                    return fail(format!(
                        "output {k} is {:?}; expected finite numbers",
                        values[k]
                    ));
                }
                let track = tracks.entry(target.index()).or_insert_with(|| NodeTrack {
                    rest: (
                        Vec3::from_array(translation).as_dvec3(),
                        glam::Quat::from_array(rotation).as_dquat().normalize(),
                        Vec3::from_array(scale).as_dvec3(),
                    ),
                    translation: None,
                    rotation: None,
                    scale: None,
                });
                let why = |e: String| Error::parse(self.path, format!("{at}: its sampler {e}"));
                let vec3 = |v: &[f32; 4]| glam::DVec3::new(v[0].into(), v[1].into(), v[2].into());
                match property {
                    Property::Rotation => {
                        let mut quats = Vec::with_capacity(values.len());
                        for (k, v) in values.iter().enumerate() {
                            let q = glam::Quat::from_array(*v).as_dquat();
                            if keyed(k) {
                                let length = q.length();
                                if !((length - 1.0).abs() <= 0.01) {
                                    return fail(format!(
                                        "output {k} is {v:?}, of length {length}; expected a unit quaternion"
                                    ));
                                }
                                quats.push(q.normalize());
                            } else {
                                quats.push(q);
                            }
                        }
                        track.rotation = Some(
                            Channel::new(times, quats, interpolation)
                                .map_err(why)?
                                .looped(period),
                        );
                    }
                    Property::Translation => {
                        let v = values.iter().map(vec3).collect();
                        track.translation = Some(
                            Channel::new(times, v, interpolation)
                                .map_err(why)?
                                .looped(period),
                        );
                    }
                    _ => {
                        let v = values.iter().map(vec3).collect();
                        track.scale = Some(
                            Channel::new(times, v, interpolation)
                                .map_err(why)?
                                .looped(period),
                        );
                    }
                }
            }
        }
        let tracks = tracks.into_iter().map(|(k, v)| (k, Arc::new(v))).collect();
        Ok((tracks, weights))
    }

    /// The key times of channel `ch` (at `at`), seconds, its `input` checked as one float
    /// per key, the first not below 0 (glTF asks `time[0] >= 0`).
    fn key_times(&self, ch: &gltf::animation::Channel, at: &str) -> Result<Vec<f64>> {
        let input = ch.sampler().input();
        let scalar = (Dimensions::Scalar, &[DataType::F32][..]);
        self.check_accessor(&input, at, "input", scalar, None)?;
        let reader = ch.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
        let times: Vec<f64> = reader
            .read_inputs()
            .into_iter()
            .flatten()
            .map(f64::from)
            .collect();
        // (Finite and increasing are checked with the values, by `Channel::new`.)
        if let Some(&first) = times.first().filter(|&&t| t < 0.0) {
            return Err(Error::parse(
                self.path,
                format!(
                    "{at}: its sampler has time {first} at key 0; expected times from 0 on \
                     (glTF's time[0] >= 0)"
                ),
            ));
        }
        Ok(times)
    }

    /// The morph target weights that channel `ch` (at `at`) animates, one channel per target,
    /// checked: its node has a mesh with morph targets, its times as any channel's, its
    /// values floats or normalized integers, finite, as many as the keys times the targets
    /// (three times that for CUBICSPLINE); looped over `period` seconds if positive.
    fn weight_channels(
        &self,
        ch: &gltf::animation::Channel,
        at: &str,
        period: f64,
    ) -> Result<Vec<Channel<f64>>> {
        let fail = |why: String| Err(Error::parse(self.path, format!("{at}: {why}")));
        let node = ch.target().node();
        let targets = node
            .mesh()
            .and_then(|m| m.primitives().next())
            .map_or(0, |p| p.morph_targets().len());
        if targets == 0 {
            return fail(format!(
                "animates the morph target weights of node {}, which has no mesh with morph \
                 targets; expected a node with one",
                node.index()
            ));
        }
        let sampler = ch.sampler();
        let interpolation = interpolation_of(&sampler);
        let (input, output) = (sampler.input(), sampler.output());
        let times = self.key_times(ch, at)?;
        let per = if interpolation == Interpolation::CubicSpline {
            3
        } else {
            1
        };
        let count = per * input.count() * targets;
        let why = format!(
            "{} per keyframe for {targets} targets",
            if per == 3 { "three" } else { "one" }
        );
        let types = [
            DataType::F32,
            DataType::I8,
            DataType::U8,
            DataType::I16,
            DataType::U16,
        ];
        self.check_accessor(
            &output,
            at,
            "output",
            (Dimensions::Scalar, &types),
            Some((count, &why)),
        )?;
        self.check_normalized(&output, at, "output")?;
        let reader = ch.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
        let values: Vec<f64> = match reader.read_outputs() {
            Some(gltf::animation::util::ReadOutputs::MorphTargetWeights(w)) => {
                w.into_f32().map(f64::from).collect()
            }
            _ => Vec::new(),
        };
        if let Some(k) = values.iter().position(|v| !v.is_finite()) {
            return fail(format!(
                "output {k} is {}; expected finite numbers",
                values[k]
            ));
        }
        // The output holds, per key (and per in-tangent, value and out-tangent of a cubic
        // spline), one value per target.
        (0..targets)
            .map(|j| {
                let v = values.iter().skip(j).step_by(targets).copied().collect();
                Channel::new(times.clone(), v, interpolation)
                    .map(|c| c.looped(period))
                    .map_err(|e| Error::parse(self.path, format!("{at}: its sampler {e}")))
            })
            .collect()
    }

    /// Adds a `KHR_lights_punctual` light placed by its node's `world` transform: at the node's
    /// origin, shining along its -z axis. Candela (point and spot) are taken as W/sr and lux
    /// (directional) as W/m^2, one to one, as glTF viewers do; `range` is not read (the light
    /// falls off with the inverse square of the distance everywhere).
    fn light(
        &mut self,
        light: &gltf::khr_lights_punctual::Light,
        node: &gltf::Node,
        world: Mat4,
    ) -> Result<()> {
        use gltf::khr_lights_punctual::Kind;
        let fail = |what: String| {
            Err(Error::parse(
                self.path,
                format!(
                    "light {} ({:?}), on node {}: {what}",
                    light.index(),
                    light.name().unwrap_or(""),
                    node.index()
                ),
            ))
        };
        let (color, intensity) = (light.color(), light.intensity());
        if !color.iter().all(|c| c.is_finite() && *c >= 0.0) {
            return fail(format!("`color` {color:?}; expected non-negative numbers"));
        }
        if !(intensity.is_finite() && intensity >= 0.0) {
            return fail(format!(
                "`intensity` {intensity}; expected a non-negative number"
            ));
        }
        let rgb = color.map(|c| c * intensity);
        let position = world.transform_point3(Vec3::ZERO);
        let axis = world.transform_vector3(Vec3::NEG_Z).normalize_or_zero();
        if !super::within_far(position) {
            return fail(format!(
                "its node puts it at {position}; expected a position within {:e} m of the origin",
                super::FAR
            ));
        }
        if !matches!(light.kind(), Kind::Point) && (axis == Vec3::ZERO || !axis.is_finite()) {
            return fail("its node's transform has no -z direction (a zero scale)".into());
        }
        let spot = match light.kind() {
            Kind::Directional => {
                self.scene.lights.push(super::Light::Directional {
                    direction: axis,
                    irradiance: rgb,
                });
                return Ok(());
            }
            Kind::Point => None,
            Kind::Spot {
                inner_cone_angle: inner,
                outer_cone_angle: outer,
            } => {
                if !(outer > 0.0 && outer <= std::f32::consts::FRAC_PI_2 * 1.0001) {
                    return fail(format!(
                        "`spot.outerConeAngle` {outer}; expected a half-angle in (0, pi/2] radians"
                    ));
                }
                if !(inner >= 0.0 && inner <= outer) {
                    return fail(format!(
                        "`spot.innerConeAngle` {inner}; expected a half-angle in [0, \
                         outerConeAngle = {outer}] radians"
                    ));
                }
                Some(super::Spot::new(
                    axis,
                    inner,
                    outer.min(std::f32::consts::FRAC_PI_2),
                ))
            }
        };
        let range = light.range();
        if let Some(r) = range
            && !(r > 0.0 && r.is_finite())
        {
            return fail(format!("`range` {r}; expected a positive distance"));
        }
        self.scene.lights.push(super::Light::Point {
            position,
            intensity: rgb,
            spot,
            range,
        });
        Ok(())
    }

    /// A node's own transform, checked: finite, and a rotation quaternion of unit length
    /// (within 1 %, then normalised; glTF requires unit quaternions).
    fn local_transform(&self, node: &gltf::Node) -> Result<Mat4> {
        let fail = |field: &str, why: String| {
            Err(Error::parse(
                self.path,
                format!(
                    "node {} ({:?}): `{field}` {why}",
                    node.index(),
                    node.name().unwrap_or("")
                ),
            ))
        };
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        let transform = node.transform();
        match transform.clone() {
            gltf::scene::Transform::Matrix { matrix } => {
                if !finite(matrix.as_flattened()) {
                    return fail("matrix", format!("{matrix:?}; expected finite numbers"));
                }
            }
            gltf::scene::Transform::Decomposed {
                translation,
                rotation,
                scale,
            } => {
                for (field, v) in [("translation", &translation[..]), ("scale", &scale[..])] {
                    if !finite(v) {
                        return fail(field, format!("{v:?}; expected finite numbers"));
                    }
                }
                let q = glam::Quat::from_array(rotation);
                let length = q.length();
                if !((length - 1.0).abs() <= 0.01) {
                    return fail(
                        "rotation",
                        format!("{rotation:?} has length {length}; expected a unit quaternion"),
                    );
                }
                if (length - 1.0).abs() > 1e-6 {
                    return Ok(Mat4::from_scale_rotation_translation(
                        Vec3::from_array(scale),
                        q.normalize(),
                        Vec3::from_array(translation),
                    ));
                }
            }
        }
        Ok(Mat4::from_cols_array_2d(&transform.matrix()))
    }

    /// Checks accessor `acc`, the `what` of primitive `at`, before it is read: of `dims` and
    /// one of `types`, with `count` elements where given (with what they are per, "one per
    /// vertex"; else at least one), its elements (and a
    /// sparse accessor's indices and values) inside their buffer views at a stride no shorter
    /// than an element, and the views inside their buffers. (The reader would read another type's
    /// bytes as this one's, panic, or skip data out of range without a word.)
    fn check_accessor(
        &self,
        acc: &gltf::Accessor,
        at: &str,
        what: &str,
        (dims, types): (Dimensions, &[DataType]),
        count: Option<(usize, &str)>,
    ) -> Result<()> {
        let fail = |why: String| {
            Err(Error::parse(
                self.path,
                format!("{at}: {what} (accessor {}) {why}", acc.index()),
            ))
        };
        if acc.dimensions() != dims || !types.contains(&acc.data_type()) {
            return fail(format!(
                "holds {:?} of {:?}; expected {dims:?} of {}",
                acc.dimensions(),
                acc.data_type(),
                type_list(types)
            ));
        }
        if acc.count() == 0 || count.is_some_and(|(n, _)| acc.count() != n) {
            return fail(format!(
                "has {} elements; expected {}",
                acc.count(),
                count.map_or("at least one".to_owned(), |(n, per)| format!("{n}, {per}"))
            ));
        }
        let size = acc.size();
        if let Some(view) = acc.view() {
            self.check_view(&view, acc.offset(), acc.count(), size)
                .or_else(fail)?;
        }
        if let Some(sparse) = acc.sparse() {
            let (indices, values) = (sparse.indices(), sparse.values());
            let index_size = match indices.index_type() {
                gltf::accessor::sparse::IndexType::U8 => 1,
                gltf::accessor::sparse::IndexType::U16 => 2,
                gltf::accessor::sparse::IndexType::U32 => 4,
            };
            self.check_view(
                &indices.view(),
                indices.offset(),
                sparse.count(),
                index_size,
            )
            .map_err(|why| format!("sparse indices {why}"))
            .or_else(fail)?;
            self.check_view(&values.view(), values.offset(), sparse.count(), size)
                .map_err(|why| format!("sparse values {why}"))
                .or_else(fail)?;
        }
        Ok(())
    }

    /// Whether `count` elements of `size` bytes from byte `offset` of `view` (at its stride,
    /// at least `size`) lie inside the view, and the view inside its buffer; why not if not.
    fn check_view(
        &self,
        view: &gltf::buffer::View,
        offset: usize,
        count: usize,
        size: usize,
    ) -> std::result::Result<(), String> {
        let stride = view.stride().unwrap_or(size);
        if stride < size {
            return Err(format!(
                "has elements of {size} bytes in buffer view {}, whose byteStride is {stride}",
                view.index()
            ));
        }
        let end = count
            .checked_sub(1)
            .and_then(|n| n.checked_mul(stride))
            .and_then(|n| n.checked_add(offset + size))
            .unwrap_or(if count == 0 { 0 } else { usize::MAX });
        if end > view.length() {
            return Err(format!(
                "reaches byte {end} of buffer view {}, which has {} bytes",
                view.index(),
                view.length()
            ));
        }
        let buffer = self
            .buffers
            .get(view.buffer().index())
            .map_or(0, |b| b.0.len());
        if view.offset().saturating_add(view.length()) > buffer {
            return Err(format!(
                "lies in buffer view {}, which ends at byte {} of a buffer of {buffer} bytes",
                view.index(),
                view.offset().saturating_add(view.length())
            ));
        }
        Ok(())
    }

    /// An error naming the first of a primitive's vertex `values` (at `at`) that `ok`
    /// refuses: "vertex k has {what} (its value); expected {expected}".
    fn check_vertices<T: std::fmt::Debug>(
        &self,
        at: &str,
        what: &str,
        values: &[T],
        (ok, expected): (impl Fn(&T) -> bool, &str),
    ) -> Result<()> {
        match values.iter().position(|v| !ok(v)) {
            None => Ok(()),
            Some(k) => Err(Error::parse(
                self.path,
                format!(
                    "{at}: vertex {k} has {what} {:?}; expected {expected}",
                    values[k]
                ),
            )),
        }
    }

    /// An error where accessor `a` (attribute `what` at `at`) holds integers that are not
    /// normalized: glTF allows only floats or normalized integers there.
    fn check_normalized(&self, a: &gltf::Accessor, at: &str, what: &str) -> Result<()> {
        if a.data_type() == DataType::F32 || a.normalized() {
            return Ok(());
        }
        Err(Error::parse(
            self.path,
            format!(
                "{at}: {what} (accessor {}) holds integers that are not normalized; expected floats or normalized integers",
                a.index()
            ),
        ))
    }

    /// Checks accessor `acc` of vertex attribute `attr` (named `what` at `at`, for errors) as
    /// [`Ctx::check_accessor`] does, one element per vertex where `count` says so, for the
    /// types [`Ctx::attribute_types`] allows; a type only `KHR_mesh_quantization` allows, in a
    /// file that does not list it, is an error that says so.
    fn check_attribute(
        &self,
        acc: &gltf::Accessor,
        at: &str,
        what: &str,
        attr: Attribute,
        count: Option<(usize, &str)>,
    ) -> Result<()> {
        let (dims, types, normalized) = self.attribute_types(attr);
        if !self.quantized
            && acc.dimensions() == dims
            && !types.contains(&acc.data_type())
            && attr.quantized().0.contains(&acc.data_type())
        {
            return Err(Error::parse(
                self.path,
                format!(
                    "{at}: {what} (accessor {}) holds {:?} of {:?}, which only {QUANTIZATION} \
                     allows, and the file does not list that extension in extensionsUsed or \
                     extensionsRequired; expected {dims:?} of {}",
                    acc.index(),
                    acc.dimensions(),
                    acc.data_type(),
                    type_list(types)
                ),
            ));
        }
        self.check_accessor(acc, at, what, (dims, types), count)?;
        if normalized {
            self.check_normalized(acc, at, what)?;
        }
        Ok(())
    }

    /// The element type glTF allows for vertex attribute `attr`, its component types, and
    /// whether integers there must be normalized: the core types, or `KHR_mesh_quantization`'s
    /// where the file uses it.
    fn attribute_types(&self, attr: Attribute) -> (Dimensions, &'static [DataType], bool) {
        use DataType::{F32, U8, U16};
        let dims = match attr {
            Attribute::Tangent => Dimensions::Vec4,
            Attribute::TexCoord => Dimensions::Vec2,
            _ => Dimensions::Vec3,
        };
        let (types, normalized) = match (self.quantized, attr) {
            (true, _) => attr.quantized(),
            (false, Attribute::TexCoord) => (&[F32, U8, U16][..], true),
            (false, _) => (&[F32][..], false),
        };
        (dims, types, normalized)
    }

    /// Accessor `acc`'s elements (checked by [`Ctx::check_accessor`]) as floats: floats as
    /// they are, normalized integers by glTF's formulas (`c / 255`, `c / 65535`,
    /// `max(c / 127, -1)`, `max(c / 32767, -1)`), other integers as their values. `None`
    /// where the accessor has no data (no buffer view and not sparse).
    fn read_floats<const N: usize>(&self, acc: &gltf::Accessor) -> Option<Vec<[f32; N]>>
    where
        [f32; N]: Item,
        [i8; N]: Item,
        [u8; N]: Item,
        [i16; N]: Item,
        [u16; N]: Item,
    {
        let data = |b: gltf::Buffer| self.buffers.get(b.index()).map(|d| &d.0[..]);
        let n = acc.normalized();
        fn each<T: Copy, const N: usize>(
            it: Iter<'_, [T; N]>,
            f: impl Fn(T) -> f32,
        ) -> Vec<[f32; N]>
        where
            [T; N]: Item,
        {
            it.map(|e| e.map(&f)).collect()
        }
        // glTF's int-to-float: normalized, c / the type's largest value (and at least -1);
        // otherwise the integer's value.
        let scale = |c: f32, largest: f32| if n { (c / largest).max(-1.0) } else { c };
        Some(match acc.data_type() {
            DataType::F32 => Iter::<[f32; N]>::new(acc.clone(), data)?.collect(),
            DataType::I8 => each(Iter::new(acc.clone(), data)?, |c: i8| {
                scale(c.into(), 127.0)
            }),
            DataType::U8 => each(Iter::new(acc.clone(), data)?, |c: u8| {
                scale(c.into(), 255.0)
            }),
            DataType::I16 => each(Iter::new(acc.clone(), data)?, |c: i16| {
                scale(c.into(), 32767.0)
            }),
            DataType::U16 => each(Iter::new(acc.clone(), data)?, |c: u16| {
                scale(c.into(), 65535.0)
            }),
            DataType::U32 => return None,
        })
    }

    /// Adds primitive `prim` (at `at`, for errors) placed by `world`, bent by `bend`: its
    /// morph targets ([`Ctx::targets`]) moved by fixed weights as it is loaded, or added to
    /// `bend.morph` per triangle; its vertices, with their `JOINTS_n` and `WEIGHTS_n`
    /// ([`Ctx::influences`]), and the corners of its triangles added to `bend.skin`.
    fn primitive(
        &mut self,
        prim: &gltf::Primitive,
        world: Mat4,
        at: &str,
        bend: &mut Bend,
    ) -> Result<()> {
        use gltf::Semantic;
        let Some(position) = prim.get(&Semantic::Positions) else {
            return Ok(());
        };
        self.check_attribute(&position, at, "POSITION", Attribute::Position, None)?;
        let vertices = position.count();
        let per_vertex = Some((vertices, "one per vertex"));
        let normal = prim.get(&Semantic::Normals);
        if let Some(normal) = &normal {
            self.check_attribute(normal, at, "NORMAL", Attribute::Normal, per_vertex)?;
        }
        // The set the base colour, emissive, metallic-roughness, normal and specular textures read, if
        // the primitive's own material has them (triangles carry one set).
        // (An unlit material reads its base colour texture alone.)
        let unlit = is_unlit(&prim.material());
        let textured = match self.material_override {
            Some(_) => None,
            None => {
                let m = prim.material();
                let pbr = m.pbr_metallic_roughness();
                let lit = |set: Option<u32>| set.filter(|_| !unlit);
                // Specular textures count where a coat reads them (a bad factor counts too:
                // the material's load refuses it).
                let has_coat = !unlit && coat_of(&m).map_or(true, |c| c.is_some());
                let spec = m.specular();
                let coated = |info: Option<gltf::texture::Info>| {
                    info.filter(|_| has_coat).map(|t| set_of(&t))
                };
                let sets = [
                    ("base colour", pbr.base_color_texture().map(|t| set_of(&t))),
                    ("emissive", lit(m.emissive_texture().map(|t| set_of(&t)))),
                    (
                        "metallic-roughness",
                        lit(pbr.metallic_roughness_texture().map(|t| set_of(&t))),
                    ),
                    ("normal", lit(m.normal_texture().map(|t| normal_set(&t)))),
                    (
                        "specular",
                        coated(spec.as_ref().and_then(|x| x.specular_texture())),
                    ),
                    (
                        "specular colour",
                        coated(spec.as_ref().and_then(|x| x.specular_color_texture())),
                    ),
                ];
                let used: Vec<(&str, u32)> =
                    sets.iter().filter_map(|&(n, s)| Some((n, s?))).collect();
                if let Some(&(other, e)) = used.iter().find(|&&(_, s)| s != used[0].1) {
                    let (first, b) = used[0];
                    return Err(Error::parse(
                        self.path,
                        format!(
                            "{at}: its material reads its {first} texture through TEXCOORD_{b} and its {other} texture through TEXCOORD_{e}; expected one set for all"
                        ),
                    ));
                }
                used.first().map(|&(_, s)| s)
            }
        };
        let set = textured.unwrap_or(0);
        let uv = prim.get(&Semantic::TexCoords(set));
        if let Some(uv) = &uv {
            let what = format!("TEXCOORD_{set}");
            self.check_attribute(uv, at, &what, Attribute::TexCoord, per_vertex)?;
        }
        // Tangents orient the primitive's own material's normal map only.
        let tangent = prim.get(&Semantic::Tangents).filter(|_| {
            self.material_override.is_none() && !unlit && prim.material().normal_texture().is_some()
        });
        if let Some(tangent) = &tangent {
            self.check_attribute(tangent, at, "TANGENT", Attribute::Tangent, per_vertex)?;
        }
        // Vertex colours multiply the primitive's own material's base colour only.
        let color = prim
            .get(&Semantic::Colors(0))
            .filter(|_| self.material_override.is_none());
        if let Some(color) = &color {
            let dims = match color.dimensions() {
                Dimensions::Vec4 => Dimensions::Vec4,
                _ => Dimensions::Vec3,
            };
            let types = [DataType::F32, DataType::U8, DataType::U16];
            self.check_accessor(
                color,
                at,
                "COLOR_0",
                (dims, &types),
                Some((vertices, "one per vertex")),
            )?;
            self.check_normalized(color, at, "COLOR_0")?;
        }
        if let Some(indices) = prim.indices() {
            let types = [DataType::U8, DataType::U16, DataType::U32];
            self.check_accessor(&indices, at, "indices", (Dimensions::Scalar, &types), None)?;
            if prim.mode() == gltf::mesh::Mode::Triangles && indices.count() % 3 != 0 {
                return Err(Error::parse(
                    self.path,
                    format!(
                        "{at}: {} indices; expected a multiple of 3 for a list of triangles",
                        indices.count()
                    ),
                ));
            }
        }
        let reader = prim.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
        let Some(positions) = self.read_floats(&position) else {
            return Ok(());
        };
        let mut positions: Vec<Vec3> = positions.into_iter().map(Vec3::from_array).collect();
        let finite = (|p: &Vec3| p.is_finite(), "finite numbers");
        self.check_vertices(at, "a non-finite position", &positions, finite)?;
        let mut normals: Option<Vec<Vec3>> = normal
            .and_then(|n| self.read_floats(&n))
            .map(|n| n.into_iter().map(Vec3::from_array).collect());
        let targets = self.targets(prim, at, positions.len())?;
        if tangent.is_some() && prim.morph_targets().any(|t| t.tangents().is_some()) {
            let note = format!(
                "{}: morph targets' TANGENT offsets are not read; normal maps keep their \
                 tangents as loaded",
                self.path.display()
            );
            self.scene.note(note);
        }
        let weights = bend
            .morph
            .as_ref()
            .map_or(bend.fixed.len(), Morph::target_count);
        if (weights != 0 || bend.morph.is_some()) && weights != targets.len() {
            let whose = if bend.morph.is_some() {
                "the animation of its node's weights animates"
            } else {
                "its node or mesh has"
            };
            return Err(Error::parse(
                self.path,
                format!(
                    "{at}: has {} morph targets, and {whose} {weights} weights; expected one \
                     weight per target",
                    targets.len()
                ),
            ));
        }
        if bend.morph.is_none() {
            for ((dp, dn), &w) in targets.iter().zip(&bend.fixed).filter(|(_, w)| **w != 0.0) {
                for (p, d) in positions.iter_mut().zip(dp) {
                    *p += *d * w;
                }
                if let (Some(normals), Some(dn)) = (&mut normals, dn) {
                    for (n, d) in normals.iter_mut().zip(dn) {
                        *n += *d * w;
                    }
                }
            }
        }
        let uvs: Option<Vec<Vec2>> = uv
            .and_then(|t| self.read_floats(&t))
            .map(|t| t.into_iter().map(Vec2::from_array).collect());
        if uvs.is_none() && textured.is_some() {
            return Err(Error::parse(
                self.path,
                format!(
                    "{at}: its material reads its textures through TEXCOORD_{set}, which the primitive does not have"
                ),
            ));
        }
        if let Some(uvs) = &uvs {
            let what = format!("a non-finite TEXCOORD_{set}");
            self.check_vertices(at, &what, uvs, (|uv| uv.is_finite(), "finite numbers"))?;
        }
        let rgba: Option<Vec<[f32; 4]>> = match color {
            Some(_) => reader.read_colors(0).map(|c| c.into_rgba_f32().collect()),
            None => None,
        };
        if let Some(rgba) = &rgba {
            let ok = |c: &[f32; 4]| c.iter().all(|x| x.is_finite() && *x >= 0.0);
            self.check_vertices(at, "COLOR_0", rgba, (ok, "finite numbers >= 0"))?;
        }
        let colors: Option<Vec<[f32; 3]>> = rgba
            .as_ref()
            .map(|c| c.iter().map(|c| [c[0], c[1], c[2]]).collect());
        // The alpha multiplies the material's where its alpha mode reads alpha at all.
        let alpha_mode = self.cutout_mode(&prim.material());
        let alphas: Option<Vec<f32>> = rgba
            .filter(|c| alpha_mode.is_some() && c.iter().any(|c| c[3] < 1.0))
            .map(|c| c.iter().map(|c| c[3]).collect());
        // Tangents only matter to a normal map; their handedness is w's sign.
        let tangents: Option<Vec<Vec4>> = tangent
            .and_then(|t| self.read_floats(&t))
            .map(|t| t.into_iter().map(Vec4::from_array).collect());
        if let Some(tangents) = &tangents {
            let finite = (|t: &Vec4| t.is_finite(), "finite numbers");
            self.check_vertices(at, "a non-finite TANGENT", tangents, finite)?;
        }
        let listed: Vec<u32> = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..positions.len() as u32).collect(),
        };
        // Strips and fans as lists of triangles, in the winding glTF gives them.
        let indices: Vec<u32> = match prim.mode() {
            gltf::mesh::Mode::TriangleStrip => (0..listed.len().saturating_sub(2))
                .flat_map(|k| {
                    let (a, b) = if k % 2 == 0 { (k, k + 1) } else { (k + 1, k) };
                    [listed[a], listed[b], listed[k + 2]]
                })
                .collect(),
            gltf::mesh::Mode::TriangleFan => (1..listed.len().saturating_sub(1))
                .flat_map(|k| [listed[0], listed[k], listed[k + 1]])
                .collect(),
            _ => listed,
        };
        if let Some(&i) = indices.iter().find(|&&i| i as usize >= positions.len()) {
            return Err(Error::parse(
                self.path,
                format!(
                    "{at}: index {i} is out of range; expected an index below its {} vertices",
                    positions.len()
                ),
            ));
        }
        let material = match self.material_override {
            Some(m) => m,
            None => self.material(&prim.material())?,
        };
        // A material whose own alpha leaves all of it there still cuts or blends by the
        // vertices' alpha.
        if let (Some(mode), Some(_)) = (alpha_mode, &alphas) {
            let m = &mut self.scene.materials[material as usize];
            if m.cutout.is_none() {
                m.cutout = Some(Cutout {
                    alpha: prim.material().pbr_metallic_roughness().base_color_factor()[3],
                    map: None,
                    mode,
                });
            }
        }
        let object = self.object;
        let mut faces: Vec<&[u32]> = indices.chunks_exact(3).collect();
        // A bent primitive's triangles are the ones `add_local_triangles_with` keeps, those
        // of non-zero area where `world` places them, with what bends their corners.
        if bend.skin.is_some() || bend.morph.is_some() {
            faces.retain(|f| {
                let p = [0, 1, 2].map(|k| world.transform_point3(positions[f[k] as usize]));
                super::has_area(&p)
            });
        }
        if let Some(skin) = &mut bend.skin {
            let base = skin.vertex_count() as u32;
            let mut used = vec![false; positions.len()];
            for f in &faces {
                for &v in f.iter() {
                    used[v as usize] = true;
                }
            }
            for influences in self.influences(prim, at, &used, skin.joint_count())? {
                skin.add_vertex(influences);
            }
            skin.corners.extend(
                faces
                    .iter()
                    .map(|f| [f[0] + base, f[1] + base, f[2] + base]),
            );
            skin.flat.extend(faces.iter().map(|_| normals.is_none()));
        }
        if let Some(morph) = &mut bend.morph {
            // The offsets placed as `add_local_triangles_with` places the triangles: positions
            // by `world`'s linear part, normals by its inverse transpose.
            let linear = Mat3::from_mat4(world);
            let normal_m = linear.inverse().transpose();
            for f in &faces {
                let corner = |k: usize| f[k] as usize;
                let base = match &normals {
                    Some(n) => [0, 1, 2].map(|k| normal_m * n[corner(k)]),
                    None => [Vec3::ZERO; 3],
                };
                morph.add_triangle(base, |j| {
                    let (dp, dn) = &targets[j];
                    [0, 1, 2].map(|k| {
                        let dn = match (&normals, dn) {
                            (Some(_), Some(dn)) => normal_m * dn[corner(k)],
                            _ => Vec3::ZERO,
                        };
                        (linear * dp[corner(k)], dn)
                    })
                });
            }
        }
        let tris: Vec<(Triangle, Corners)> = faces
            .into_iter()
            .map(|f| {
                let p = [0, 1, 2].map(|k| positions[f[k] as usize]);
                let ng = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
                let n = match &normals {
                    Some(n) => [0, 1, 2].map(|k| n[f[k] as usize]),
                    None => [ng; 3],
                };
                let uv = match &uvs {
                    Some(t) => [0, 1, 2].map(|k| t[f[k] as usize]),
                    None => [Vec2::ZERO; 3],
                };
                let corners = Corners {
                    colors: colors.as_ref().map(|c| [0, 1, 2].map(|k| c[f[k] as usize])),
                    tangents: tangents
                        .as_ref()
                        .map(|t| [0, 1, 2].map(|k| t[f[k] as usize])),
                    alphas: alphas.as_ref().map(|a| [0, 1, 2].map(|k| a[f[k] as usize])),
                };
                let t = Triangle {
                    p,
                    n,
                    uv,
                    material,
                    object,
                };
                (t, corners)
            })
            .collect();
        self.scene
            .add_local_triangles_with(tris, world)
            .map_err(|p| Error::parse(self.path, format!("{at}: {}", super::far_vertex(p))))?;
        Ok(())
    }

    fn material(&mut self, m: &gltf::Material) -> Result<u32> {
        if let Some(&id) = self.materials.get(&m.index()) {
            return Ok(id);
        }
        if m.index().is_none() {
            // glTF's own default (white, fully metallic) is not what a mesh without materials
            // gets here.
            let id = self
                .scene
                .add_material(Material::diffuse("default", [0.7; 3]));
            self.materials.insert(None, id);
            return Ok(id);
        }
        let name = m.name().map_or_else(
            || format!("material {}", m.index().expect("not the default")),
            str::to_owned,
        );
        let check = |field: &str, v: &[f32]| -> Result<()> {
            if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                Ok(())
            } else {
                Err(Error::parse(
                    self.path,
                    format!("{name:?}: {field} {v:?}; expected finite numbers >= 0"),
                ))
            }
        };
        // Unlit, the base colour and alpha are all there is: the emissive, metallic-roughness,
        // normal and specular textures, the ior and the specular factors, the fallback for
        // viewers that do not read the extension, are not loaded (the core factors are still
        // checked).
        let unlit = is_unlit(m);
        let pbr = m.pbr_metallic_roughness();
        let f = pbr.base_color_factor();
        check("baseColorFactor", &f)?;
        check("emissiveFactor", &m.emissive_factor())?;
        check(
            "KHR_materials_emissive_strength",
            &[m.emissive_strength().unwrap_or(1.0)],
        )?;
        let cutoff = m.alpha_cutoff().unwrap_or(0.5);
        check("alphaCutoff", &[cutoff])?;
        let tint = [f[0], f[1], f[2]];
        let base = match pbr.base_color_texture() {
            Some(info) => ColorSource::Texture {
                map: self.texture_map(&info, true)?,
                tint,
            },
            None => ColorSource::Constant(tint),
        };
        let emission_map = match m.emissive_texture().filter(|_| !unlit) {
            Some(info) => Some(self.texture_map(&info, true)?),
            None => None,
        };
        let strength = m.emissive_strength().unwrap_or(1.0);
        let emission = m.emissive_factor().map(|e| e * strength);
        let (metal, rough) = (pbr.metallic_factor(), pbr.roughness_factor());
        let map = match pbr.metallic_roughness_texture().filter(|_| !unlit) {
            Some(info) => Some(self.texture_map(&info, false)?),
            None => None,
        };
        let coat = match unlit {
            true => None,
            false => {
                coat_of(m).map_err(|why| Error::parse(self.path, format!("{name:?}: {why}")))?
            }
        };
        let glossy = match coat {
            None => None,
            Some((specular, specular_strength)) => Some(Glossy {
                specular,
                specular_strength,
                specular_maps: self.specular_maps(m)?,
                ..Glossy::new(
                    (rough * rough).clamp(0.02, 1.0),
                    0.0,
                    metal.clamp(0.0, 1.0),
                    map,
                )
            }),
        };
        let cutout = self.cutout_mode(m).and_then(|mode| {
            let map = pbr
                .base_color_texture()
                .and_then(|info| self.alpha_map(&info));
            // Without one the alpha is one number: then there is a cutout only if it leaves
            // something out (all of a MASK surface, or a share of the rays for BLEND).
            let cuts = match mode {
                AlphaMode::Mask { cutoff } => f[3] < cutoff,
                AlphaMode::Blend => f[3] < 1.0,
            };
            (map.is_some() || cuts).then_some(Cutout {
                alpha: f[3],
                map,
                mode,
            })
        });
        let normal_map = match m.normal_texture().filter(|_| !unlit) {
            Some(nt) => Some(self.normal_map(&nt, &name)?),
            None => None,
        };
        let id = self.scene.add_material(Material {
            name,
            base,
            emission: if unlit { [0.0; 3] } else { emission },
            emission_map,
            glossy: glossy.filter(|_| !unlit),
            cutout,
            normal_map,
            unlit,
        });
        self.materials.insert(m.index(), id);
        Ok(id)
    }

    /// Material `m`'s `KHR_materials_specular` textures, as maps (none without the extension):
    /// the colour texture decoded from sRGB, the strength texture's alpha.
    fn specular_maps(&mut self, m: &gltf::Material) -> Result<Specular> {
        let Some(ext) = m.specular() else {
            return Ok(Specular::default());
        };
        let color = match ext.specular_color_texture() {
            Some(info) => Some(self.texture_map(&info, true)?),
            None => None,
        };
        // The document was validated, so that its textures' images are there to read.
        let strength = ext
            .specular_texture()
            .and_then(|info| self.alpha_map(&info));
        Ok(Specular { color, strength })
    }

    /// How a material's alpha mode cuts or blends ([`Cutout`]); `None` for OPAQUE, and for a
    /// primitive whose material the scene file overrides.
    fn cutout_mode(&self, m: &gltf::Material) -> Option<AlphaMode> {
        if self.material_override.is_some() {
            return None;
        }
        match m.alpha_mode() {
            gltf::material::AlphaMode::Opaque => None,
            gltf::material::AlphaMode::Mask => Some(AlphaMode::Mask {
                cutoff: m.alpha_cutoff().unwrap_or(0.5),
            }),
            gltf::material::AlphaMode::Blend => Some(AlphaMode::Blend),
        }
    }

    /// The alpha channel of a texture's image (read once per image) as a map into
    /// [`Scene::alpha_maps`], with its sampler's wrap modes and its `KHR_texture_transform`;
    /// `None` where the alpha is 1 everywhere (or the image has none), which leaves the
    /// material's factor alone. The texture's image was read by [`Ctx::texture_map`] first.
    fn alpha_map(&mut self, info: &gltf::texture::Info) -> Option<TextureMap> {
        let t = info.texture();
        let img = t.source().index();
        let index = match self.alpha_maps.get(&img) {
            Some(&a) => a,
            None => {
                let alpha = alpha_of(&self.images[img]);
                let a = alpha.pixels.iter().any(|&a| a < 255).then(|| {
                    self.scene.alpha_maps.push(alpha);
                    (self.scene.alpha_maps.len() - 1) as u32
                });
                self.alpha_maps.insert(img, a);
                a
            }
        };
        Some(TextureMap {
            texture: index?,
            wrap: wraps(&t.sampler()),
            uv: Self::uv_transform(info),
        })
    }

    /// A texture reference's `KHR_texture_transform`; `None` without one. (Its numbers are
    /// finite: JSON has no others, and the parser refuses those beyond f32.)
    fn uv_transform(info: &gltf::texture::Info) -> Option<UvTransform> {
        info.texture_transform().map(|t| UvTransform {
            offset: Vec2::from_array(t.offset()),
            rotation: t.rotation(),
            scale: Vec2::from_array(t.scale()),
        })
    }

    /// A texture's image (decoded once per image and decoding, from sRGB to linear if `srgb`),
    /// its sampler's wrap modes and its `KHR_texture_transform`.
    fn texture_map(&mut self, info: &gltf::texture::Info, srgb: bool) -> Result<TextureMap> {
        self.image_map(&info.texture(), Self::uv_transform(info), srgb)
    }

    /// [`Ctx::texture_map`] of a texture and its transform.
    fn image_map(
        &mut self,
        t: &gltf::Texture,
        uv: Option<UvTransform>,
        srgb: bool,
    ) -> Result<TextureMap> {
        let img = t.source().index();
        let texture = match self.textures.get(&(img, srgb)) {
            Some(&t) => t,
            None => {
                let data = self.images.get(img).ok_or_else(|| {
                    Error::parse(self.path, format!("texture image {img} is missing"))
                })?;
                self.scene.textures.push(convert_image(data, srgb));
                let t = (self.scene.textures.len() - 1) as u32;
                self.textures.insert((img, srgb), t);
                t
            }
        };
        Ok(TextureMap {
            texture,
            wrap: wraps(&t.sampler()),
            uv,
        })
    }

    /// A material's normal texture as a [`NormalMap`] (its image read linear).
    fn normal_map(&mut self, nt: &gltf::material::NormalTexture, name: &str) -> Result<NormalMap> {
        let transform = normal_transform(nt).map_err(|e| {
            Error::parse(
                self.path,
                format!("{name:?}: normalTexture's KHR_texture_transform: {e}"),
            )
        })?;
        let uv = transform.as_ref().map(|t| UvTransform {
            offset: Vec2::from_array(t.offset.0),
            rotation: t.rotation.0,
            scale: Vec2::from_array(t.scale.0),
        });
        Ok(NormalMap {
            map: self.image_map(&nt.texture(), uv, false)?,
            scale: nt.scale(),
        })
    }
}

/// A normal texture's `KHR_texture_transform` (the gltf crate reads it for other textures
/// only), if it has one.
fn normal_transform(
    nt: &gltf::material::NormalTexture,
) -> std::result::Result<Option<gltf::json::extensions::texture::TextureTransform>, String> {
    nt.extension_value("KHR_texture_transform")
        .map(|v| serde_json::from_value(v.clone()).map_err(|e| e.to_string()))
        .transpose()
}

/// The texture coordinate set a normal texture reads: its own, or its transform's.
fn normal_set(nt: &gltf::material::NormalTexture) -> u32 {
    normal_transform(nt)
        .ok()
        .flatten()
        .and_then(|t| t.tex_coord)
        .unwrap_or(nt.tex_coord())
}

/// The texture coordinate set a texture reference reads: its own, or its
/// `KHR_texture_transform`'s.
fn set_of(info: &gltf::texture::Info) -> u32 {
    info.texture_transform()
        .and_then(|t| t.tex_coord())
        .unwrap_or(info.tex_coord())
}

/// A sampler's wrap modes in u and v.
fn wraps(sampler: &gltf::texture::Sampler) -> [Wrap; 2] {
    [sampler.wrap_s(), sampler.wrap_t()].map(|m| match m {
        gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
        gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
        gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
    })
}

/// A decoded glTF image's channels per pixel and bytes per channel.
fn layout(d: &gltf::image::Data) -> (usize, usize) {
    use gltf::image::Format::*;
    match d.format {
        R8 => (1, 1),
        R8G8 => (2, 1),
        R8G8B8 => (3, 1),
        R8G8B8A8 => (4, 1),
        R16 => (1, 2),
        R16G16 => (2, 2),
        R16G16B16 => (3, 2),
        R16G16B16A16 => (4, 2),
        R32G32B32FLOAT => (3, 4),
        R32G32B32A32FLOAT => (4, 4),
    }
}

/// Channel `c` of pixel `i` of a decoded glTF image of `layout`: 8 and 16-bit integers
/// mapped to [0, 1], floats as they are.
fn channel(
    d: &gltf::image::Data,
    (channels, bytes_per): (usize, usize),
    i: usize,
    c: usize,
) -> f32 {
    let o = (i * channels + c) * bytes_per;
    let p = &d.pixels;
    match bytes_per {
        1 => p[o] as f32 / 255.0,
        2 => u16::from_le_bytes([p[o], p[o + 1]]) as f32 / 65535.0,
        _ => f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]),
    }
}

/// A decoded glTF image's alpha channel (the last of two or four; 1 for one or three) in
/// 8 bits.
fn alpha_of(d: &gltf::image::Data) -> AlphaImage {
    let n = (d.width * d.height) as usize;
    let layout = layout(d);
    let channels = layout.0;
    let alpha =
        |i: usize| (channel(d, layout, i, channels - 1).clamp(0.0, 1.0) * 255.0).round() as u8;
    AlphaImage {
        width: d.width,
        height: d.height,
        pixels: if channels % 2 == 0 {
            (0..n).map(alpha).collect()
        } else {
            vec![255; n]
        },
    }
}

/// A decoded glTF image (8/16-bit sRGB if `srgb`, else linear; floats linear) as linear RGB.
fn convert_image(d: &gltf::image::Data, srgb: bool) -> RgbImage {
    let n = (d.width * d.height) as usize;
    let layout = layout(d);
    let (channels, bytes_per) = layout;
    let sample = |i: usize, c: usize| -> f32 {
        let v = channel(d, layout, i, if channels < 3 { 0 } else { c });
        if srgb && bytes_per < 4 {
            srgb_to_linear(v)
        } else {
            v
        }
    };
    RgbImage {
        width: d.width,
        height: d.height,
        pixels: (0..n)
            .map(|i| [sample(i, 0), sample(i, 1), sample(i, 2)])
            .collect(),
    }
}

/// Which external buffer or image a glTF file refers to that does not exist beside it, as a
/// message; `None` if every plain (not percent-encoded, not data:) reference exists.
fn missing_reference(path: &Path) -> Option<String> {
    // Read from the JSON as written: unvalidated, it may hold references out of range.
    let file = std::fs::File::open(path).ok()?;
    let doc = gltf::Gltf::from_reader_without_validation(std::io::BufReader::new(file)).ok()?;
    let json = doc.as_json();
    let dir = path.parent().unwrap_or(Path::new("."));
    let buffers = json
        .buffers
        .iter()
        .filter_map(|b| Some(("buffer", b.uri.as_deref()?)));
    let images = json
        .images
        .iter()
        .filter_map(|i| Some(("image", i.uri.as_deref()?)));
    buffers
        .chain(images)
        .filter(|(_, uri)| !uri.starts_with("data:") && !uri.contains('%'))
        .find(|(_, uri)| !dir.join(uri).is_file())
        .map(|(what, uri)| {
            format!(
                "its {what} {uri:?} ({}) does not exist; expected it beside the glTF file",
                dir.join(uri).display()
            )
        })
}

/// Whether `path` is a GLB shorter than its header says, as a message.
fn truncated_glb(path: &Path) -> Option<String> {
    let bytes = std::fs::read(path).ok()?;
    if bytes.len() < 12 || &bytes[..4] != b"glTF" {
        return None;
    }
    let declared = u32::from_le_bytes(bytes[8..12].try_into().ok()?) as usize;
    (declared > bytes.len()).then(|| {
        format!(
            "a truncated GLB: its header gives {declared} bytes, the file has {}",
            bytes.len()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Ray64;
    use crate::scene::Light;
    use glam::DVec3;

    /// [`load_gltf_in`] a fresh directory, removed afterwards.
    fn load_gltf(name: &str, buffer: &[u8], json: serde_json::Value) -> Result<Scene> {
        let dir = crate::scratch::ScratchDir::new(&format!("gltf-{name}"));
        load_gltf_in(&dir, name, buffer, json)
    }

    /// Writes `name.gltf` in `dir` with `buffer` as `name.bin`, a 1 x 1 PNG `tex.png`, and
    /// the given glTF JSON (its `buffers` and `images` filled in, and `textures` unless
    /// given); loads it as a bare mesh.
    fn load_gltf_in(
        dir: &Path,
        name: &str,
        buffer: &[u8],
        mut json: serde_json::Value,
    ) -> Result<Scene> {
        std::fs::write(dir.join(format!("{name}.bin")), buffer).unwrap();
        image::RgbImage::from_pixel(1, 1, image::Rgb([200, 100, 50]))
            .save(dir.join("tex.png"))
            .unwrap();
        json["asset"] = serde_json::json!({"version": "2.0"});
        json["buffers"] =
            serde_json::json!([{"byteLength": buffer.len(), "uri": format!("{name}.bin")}]);
        if json.get("images").is_none() {
            json["images"] = serde_json::json!([{"uri": "tex.png"}]);
        }
        if json.get("textures").is_none() {
            json["textures"] = serde_json::json!([{"source": 0}]);
        }
        let path = dir.join(format!("{name}.gltf"));
        std::fs::write(&path, json.to_string()).unwrap();
        Scene::load(&path)
    }

    /// Four vertices on the unit square at z = 2 (glTF's y up), as f32 bytes, then `extra`.
    fn square(extra: &[f32]) -> Vec<u8> {
        let p = [
            [0.0f32, 0.0, 2.0],
            [1.0, 0.0, 2.0],
            [0.0, 1.0, 2.0],
            [1.0, 1.0, 2.0],
        ];
        p.iter()
            .flatten()
            .chain(extra)
            .flat_map(|v| v.to_le_bytes())
            .collect()
    }

    fn one_mesh(primitive: serde_json::Value, accessors: serde_json::Value) -> serde_json::Value {
        serde_json::json!({
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [primitive]}],
            "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 32}],
            "accessors": accessors,
        })
    }

    /// [`one_mesh`] of a primitive with `attributes` whose material 0 has a base colour
    /// texture.
    fn textured(attributes: serde_json::Value, accessors: serde_json::Value) -> serde_json::Value {
        let mut json = one_mesh(
            serde_json::json!({"attributes": attributes, "material": 0}),
            accessors,
        );
        json["materials"] =
            serde_json::json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
        json
    }

    fn positions() -> serde_json::Value {
        serde_json::json!({"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0.0, 0.0, 2.0], "max": [1.0, 1.0, 2.0]})
    }

    /// The scene's triangles as glTF vertex positions (the loader turns y up into y down:
    /// (x, y, z) -> (x, -y, -z)).
    fn asset_triangles(scene: &Scene) -> Vec<[[f32; 3]; 3]> {
        let r = |v: f32| (v * 1e4).round() / 1e4 + 0.0;
        scene
            .triangles
            .iter()
            .map(|t| t.p.map(|p| [r(p.x), r(-p.y), r(-p.z)]))
            .collect()
    }

    #[test]
    fn strips_and_fans_become_triangles_in_their_winding() {
        let (a, b, c, d) = (
            [0.0, 0.0, 2.0],
            [1.0, 0.0, 2.0],
            [0.0, 1.0, 2.0],
            [1.0, 1.0, 2.0],
        );
        for (mode, want) in [(5, [[a, b, c], [c, b, d]]), (6, [[a, b, c], [a, c, d]])] {
            let json = one_mesh(
                serde_json::json!({"attributes": {"POSITION": 0}, "mode": mode}),
                serde_json::json!([positions()]),
            );
            let scene = load_gltf(&format!("mode{mode}"), &square(&[0.0; 8]), json).unwrap();
            assert_eq!(asset_triangles(&scene), want, "mode {mode}");
        }
    }

    #[test]
    fn a_primitive_without_a_material_is_grey_lambertian() {
        let json = one_mesh(
            serde_json::json!({"attributes": {"POSITION": 0}}),
            serde_json::json!([positions()]),
        );
        let scene = load_gltf("nomat", &square(&[0.0; 8]), json).unwrap();
        let m = &scene.materials[scene.triangles[0].material as usize];
        assert!(
            matches!(m.base, ColorSource::Constant(c) if c == [0.7; 3]),
            "{m:?}"
        );
        assert!(m.glossy.is_none() && !m.is_emissive(), "{m:?}");
    }

    #[test]
    fn the_base_colour_texture_reads_the_coordinate_set_it_names() {
        // TEXCOORD_1 (the second bufferView) holds (0.25, 0.5) at every vertex; TEXCOORD_0
        // is not there.
        let uv1 = [0.25f32, 0.5].repeat(4);
        let material = serde_json::json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0, "texCoord": 1}}}]);
        let accessors = serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]);
        let mut json = one_mesh(
            serde_json::json!({"attributes": {"POSITION": 0, "TEXCOORD_1": 1}, "material": 0}),
            accessors.clone(),
        );
        json["materials"] = material.clone();
        let scene = load_gltf("uv1", &square(&uv1), json).unwrap();
        for t in &scene.triangles {
            assert_eq!(t.uv, [Vec2::new(0.25, 0.5); 3]);
        }
        // Named but missing: an error naming the set.
        let mut json = one_mesh(
            serde_json::json!({"attributes": {"POSITION": 0}, "material": 0}),
            accessors,
        );
        json["materials"] = material;
        let e = load_gltf("uv1-missing", &square(&uv1), json)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("TEXCOORD_1") && e.contains("uv1-missing.gltf"),
            "{e}"
        );
    }

    #[test]
    fn the_base_colour_texture_keeps_its_samplers_wrap_modes() {
        // CLAMP_TO_EDGE (33071) in s, MIRRORED_REPEAT (33648) in t; no sampler repeats both.
        for (name, sampler, want) in [
            ("wrap", true, [Wrap::Clamp, Wrap::Mirror]),
            ("nowrap", false, [Wrap::Repeat; 2]),
        ] {
            let mut json = textured(
                serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1}),
                serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]),
            );
            if sampler {
                json["samplers"] = serde_json::json!([{"wrapS": 33071, "wrapT": 33648}]);
                json["textures"] = serde_json::json!([{"source": 0, "sampler": 0}]);
            }
            let scene = load_gltf(name, &square(&[0.5; 8]), json).unwrap();
            match &scene.materials[0].base {
                ColorSource::Texture { map, .. } => assert_eq!(map.wrap, want, "{name}"),
                other => panic!("{name}: {other:?}"),
            }
        }
    }

    /// Malformed files: each an error naming the file, where in it and what was expected,
    /// where before they overflowed the stack, panicked, dropped data without a word or read
    /// another type's bytes.
    #[test]
    fn malformed_files_are_refused_by_name() {
        let prim = |attrs: serde_json::Value| serde_json::json!({"attributes": attrs});
        let normals = |count: usize| serde_json::json!({"bufferView": 1, "componentType": 5126, "count": count, "type": "VEC3"});
        let mut cases: Vec<(&str, serde_json::Value, Vec<f32>, Vec<&str>)> = Vec::new();
        // A node that is its own child.
        let mut json = one_mesh(
            prim(serde_json::json!({"POSITION": 0})),
            serde_json::json!([positions()]),
        );
        json["nodes"] = serde_json::json!([{"mesh": 0, "children": [0]}]);
        cases.push(("cycle", json, vec![0.0; 8], vec!["node 0", "cycle"]));
        // Two normals for four vertices.
        let json = one_mesh(
            prim(serde_json::json!({"POSITION": 0, "NORMAL": 1})),
            serde_json::json!([positions(), normals(2)]),
        );
        cases.push((
            "short",
            json,
            vec![0.0; 8],
            vec![
                "mesh 0",
                "primitive 0",
                "NORMAL",
                "2 elements",
                "expected 4",
            ],
        ));
        // Float indices.
        let mut json = one_mesh(
            prim(serde_json::json!({"POSITION": 0})),
            serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 3, "type": "SCALAR"}]),
        );
        json["meshes"][0]["primitives"][0]["indices"] = serde_json::json!(1);
        cases.push((
            "floatindex",
            json,
            vec![0.0; 8],
            vec![
                "indices",
                "accessor 1",
                "F32",
                "expected Scalar of U8 or U16 or U32",
            ],
        ));
        // Positions reaching past their buffer view (four vertices in a 36-byte view).
        let mut json = one_mesh(
            prim(serde_json::json!({"POSITION": 0})),
            serde_json::json!([positions()]),
        );
        json["bufferViews"][0]["byteLength"] = serde_json::json!(36);
        cases.push((
            "pastview",
            json,
            vec![0.0; 8],
            vec!["POSITION", "byte 48", "buffer view 0", "36 bytes"],
        ));
        // A byteStride shorter than the element (12 bytes).
        let mut json = one_mesh(
            prim(serde_json::json!({"POSITION": 0})),
            serde_json::json!([positions()]),
        );
        json["bufferViews"][0]["byteStride"] = serde_json::json!(8);
        cases.push((
            "stride",
            json,
            vec![0.0; 8],
            vec!["POSITION", "12 bytes", "byteStride is 8"],
        ));
        // Unsigned-byte texture coordinates without `normalized`.
        let json = textured(
            serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1}),
            serde_json::json!([positions(), {"bufferView": 1, "componentType": 5121, "count": 4, "type": "VEC2"}]),
        );
        cases.push((
            "u8uv",
            json,
            vec![0.0; 8],
            vec!["TEXCOORD_0", "not normalized"],
        ));
        // A textured material on a primitive without TEXCOORD_0.
        let json = textured(
            serde_json::json!({"POSITION": 0}),
            serde_json::json!([positions()]),
        );
        cases.push((
            "nouv",
            json,
            vec![0.0; 8],
            vec!["TEXCOORD_0", "does not have"],
        ));
        // A non-finite texture coordinate.
        let json = textured(
            serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1}),
            serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]),
        );
        let mut uv = vec![0.5f32; 8];
        uv[2] = f32::NAN;
        cases.push(("nanuv", json, uv, vec!["vertex 1", "non-finite TEXCOORD_0"]));
        // A rotation of length sqrt(2), and a translation beyond f32.
        for (name, field, value, needles) in [
            (
                "rot",
                "rotation",
                serde_json::json!([0.0, 1.0, 0.0, 1.0]),
                vec!["node 0", "`rotation`", "unit quaternion"],
            ),
            (
                // (JSON's parser refuses 1e39 itself; 3e38 is a finite f32.)
                "far",
                "translation",
                serde_json::json!([3e38, 0.0, 0.0]),
                vec!["mesh 0", "primitive 0", "a vertex lands at", "1e9 m"],
            ),
        ] {
            let mut json = one_mesh(
                prim(serde_json::json!({"POSITION": 0})),
                serde_json::json!([positions()]),
            );
            json["nodes"][0][field] = value;
            cases.push((name, json, vec![0.0; 8], needles));
        }
        for (name, json, extra, needles) in cases {
            let e = match load_gltf(name, &square(&extra), json) {
                Ok(_) => panic!("{name}: loaded"),
                Err(e) => e.to_string(),
            };
            assert!(e.contains(&format!("{name}.gltf")), "{name}: {e}");
            for n in needles {
                assert!(e.contains(n), "{name}: lacks {n:?}: {e}");
            }
        }
        // A rotation a little off unit length is normalised: a quarter turn about y.
        let mut json = one_mesh(
            prim(serde_json::json!({"POSITION": 0})),
            serde_json::json!([positions()]),
        );
        let h = std::f32::consts::FRAC_1_SQRT_2 * 1.005;
        json["nodes"][0]["rotation"] = serde_json::json!([0.0, h, 0.0, h]);
        let scene = load_gltf("nearunit", &square(&[0.0; 8]), json).unwrap();
        // (0, 0, 2) turned a quarter about y is (2, 0, 0).
        assert!(
            asset_triangles(&scene)
                .iter()
                .flatten()
                .any(|p| *p == [2.0, 0.0, 0.0])
        );
    }

    /// glTF's metallic-roughness model: metalness moves the base colour into the coat.
    #[test]
    fn metals_keep_their_metalness_for_a_tinted_coat() {
        for (name, metal, rough, want) in [
            ("gold", 1.0f32, 0.5f32, Some((0.25, 1.0))),
            ("plastic", 0.0, 0.3, Some((0.09, 0.0))),
            ("matte", 0.0, 0.9, None),
        ] {
            let mut json = one_mesh(
                serde_json::json!({"attributes": {"POSITION": 0}, "material": 0}),
                serde_json::json!([positions()]),
            );
            json["materials"] = serde_json::json!([{"pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.8, 0.3, 1.0], "metallicFactor": metal, "roughnessFactor": rough}}]);
            let scene = load_gltf(name, &square(&[0.0; 8]), json).unwrap();
            let g = scene.materials[0].glossy;
            let got = g.map(|g| (g.roughness, g.metallic));
            assert_eq!(
                got.map(|g| ((g.0 * 100.0).round() / 100.0, g.1)),
                want,
                "{name}"
            );
            assert!(g.is_none_or(|g| g.specular == [0.04; 3]), "{name}: {g:?}");
        }
    }

    /// `KHR_materials_ior` sets the coat's reflectance at normal incidence to
    /// ((ior - 1) / (ior + 1))^2 (1 for an ior of 0, the extension's Fresnel term of 1), and
    /// keeps the coat on a rough material where that is above 4 %; an ior below 1 (but 0), or
    /// not a number, is refused by name.
    #[test]
    fn the_index_of_refraction_sets_the_coats_reflectance() {
        let load = |rough: f32, ior: serde_json::Value| {
            let mut json = one_mesh(
                serde_json::json!({"attributes": {"POSITION": 0}, "material": 0}),
                serde_json::json!([positions()]),
            );
            json["extensionsUsed"] = serde_json::json!([IOR]);
            json["extensionsRequired"] = serde_json::json!([IOR]);
            json["materials"] = serde_json::json!([{"name": "glaze",
                "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": rough},
                "extensions": {IOR: ior}}]);
            load_gltf("ior", &square(&[0.0; 8]), json)
        };
        for (rough, ior, want) in [
            (0.3, serde_json::json!({"ior": 1.33}), Some(0.02006)),
            (0.3, serde_json::json!({"ior": 1.5}), Some(0.04)),
            (0.3, serde_json::json!({}), Some(0.04)),
            (0.3, serde_json::json!({"ior": 0}), Some(1.0)),
            (0.9, serde_json::json!({"ior": 2.42}), Some(0.1724)),
            (0.9, serde_json::json!({"ior": 0.0}), Some(1.0)),
            (0.9, serde_json::json!({"ior": 1.2}), None),
            (0.9, serde_json::json!({"ior": 1.5}), None),
        ] {
            let scene = load(rough, ior.clone()).unwrap();
            let got = scene.materials[0].glossy.map(|g| g.specular);
            let near = match (got, want) {
                (Some(g), Some(w)) => g.iter().all(|g| (g - w).abs() < 5e-5),
                (g, w) => g.is_none() && w.is_none(),
            };
            assert!(near, "roughness {rough}, {ior}: {got:?} against {want:?}");
            assert!(scene.notes.is_empty(), "{:?}", scene.notes);
        }
        let e = load(0.3, serde_json::json!(5)).unwrap_err().to_string();
        assert!(
            e.contains("KHR_materials_ior is 5; expected an object"),
            "{e}"
        );
        for ior in [
            serde_json::json!(0.5),
            serde_json::json!("glass"),
            serde_json::json!(-1),
        ] {
            let e = load(0.3, serde_json::json!({"ior": ior}))
                .unwrap_err()
                .to_string();
            for want in [
                "ior.gltf",
                "\"glaze\"",
                IOR,
                &ior.to_string(),
                "expected a number >= 1",
            ] {
                assert!(e.contains(want), "{e} (wanted {want})");
            }
        }
    }

    /// `KHR_materials_specular` colours and weakens a dielectric coat, as its definition
    /// asks: reflectance `min(F0(ior) * colour factor * colour texel, 1) * s` at normal
    /// incidence and `s` at grazing incidence, `s` the factor times the texture's alpha. It
    /// keeps a rough coat where it raises the reflectance above 4 %, drops a dielectric coat
    /// of strength 0, and refuses bad factors by name.
    #[test]
    fn the_specular_extension_colours_and_weakens_the_coat() {
        let load = |name: &str, material: serde_json::Value| {
            let dir = crate::scratch::ScratchDir::new(&format!("gltf-{name}"));
            // Colour (200, 100, 50) in sRGB, alpha 128.
            image::RgbaImage::from_pixel(1, 1, image::Rgba([200, 100, 50, 128]))
                .save(dir.join("spec.png"))
                .unwrap();
            let accessors = serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]);
            let mut json = one_mesh(
                serde_json::json!({"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "material": 0}),
                accessors,
            );
            json["images"] = serde_json::json!([{"uri": "spec.png"}]);
            json["extensionsUsed"] = serde_json::json!([SPECULAR]);
            json["extensionsRequired"] = serde_json::json!([SPECULAR]);
            json["materials"] = serde_json::json!([material]);
            load_gltf_in(&dir, name, &square(&[0.5; 8]), json)
        };
        let paint = |metal: f32, rough: f32, ext: serde_json::Value| {
            serde_json::json!({"name": "paint",
                "pbrMetallicRoughness": {"metallicFactor": metal, "roughnessFactor": rough},
                "extensions": {SPECULAR: ext}})
        };
        let uv = Vec2::new(0.5, 0.5);
        let near = |a: f32, b: f32| (a - b).abs() < 1e-6;
        // Factors alone: F0(1.5) = 0.04.
        let ext =
            serde_json::json!({"specularFactor": 0.5, "specularColorFactor": [2.0, 1.0, 0.5]});
        let scene = load("spec-factors", paint(0.0, 0.3, ext)).unwrap();
        assert!(scene.notes.is_empty(), "{:?}", scene.notes);
        let g = scene.materials[0].glossy.expect("a smooth coat");
        let (f0, f90) = scene.specular_at(&g, uv);
        for (got, want) in f0.iter().zip([0.04, 0.02, 0.01]) {
            assert!(near(*got, want), "{f0:?}");
        }
        assert_eq!(f90, 0.5);
        // Both textures: the colour decoded from sRGB, the strength the alpha; the clamp
        // after the colour texel (channel 0: 0.04 * 50 * 0.578 > 1).
        let ext = serde_json::json!({"specularFactor": 0.8, "specularColorFactor": [50.0, 2.0, 1.0],
            "specularTexture": {"index": 0}, "specularColorTexture": {"index": 0}});
        let scene = load("spec-textures", paint(0.0, 0.3, ext.clone())).unwrap();
        let g = scene.materials[0].glossy.expect("a smooth coat");
        let (f0, f90) = scene.specular_at(&g, uv);
        let linear = |c: f32| ((c / 255.0 + 0.055) / 1.055).powf(2.4);
        let s = 0.8 * 128.0 / 255.0;
        let want = [
            1.0 * s,
            0.04 * 2.0 * linear(100.0) * s,
            0.04 * linear(50.0) * s,
        ];
        for (got, want) in f0.iter().zip(want) {
            assert!((got - want).abs() < 2e-4 * want, "{f0:?} against {want}");
        }
        assert!(near(f90, s), "{f90}");
        // Its textures read the base colour's set.
        let mut set = ext.clone();
        set["specularTexture"]["texCoord"] = serde_json::json!(1);
        let mut m = paint(0.0, 0.3, set);
        m["pbrMetallicRoughness"]["baseColorTexture"] = serde_json::json!({"index": 0});
        let e = load("spec-set", m).unwrap_err().to_string();
        assert!(e.contains("specular texture through TEXCOORD_1"), "{e}");
        // Which materials keep a coat.
        for (metal, rough, ext, coat) in [
            (0.0, 0.9, serde_json::json!({}), false),
            (
                0.0,
                0.9,
                serde_json::json!({"specularColorFactor": [3.0, 1.0, 1.0]}),
                true,
            ),
            (
                0.0,
                0.9,
                serde_json::json!({"specularColorFactor": [3.0, 1.0, 1.0], "specularFactor": 0.2}),
                false,
            ),
            (0.0, 0.3, serde_json::json!({"specularFactor": 0.0}), false),
            (1.0, 0.3, serde_json::json!({"specularFactor": 0.0}), true),
        ] {
            let scene = load("spec-coat", paint(metal, rough, ext.clone())).unwrap();
            let got = scene.materials[0].glossy.is_some();
            assert_eq!(got, coat, "metal {metal}, rough {rough}, {ext}");
        }
        for (ext, want) in [
            (
                serde_json::json!({"specularFactor": 1.5}),
                "specularFactor 1.5; expected a number in [0, 1]",
            ),
            (
                serde_json::json!({"specularFactor": -0.5}),
                "specularFactor -0.5; expected a number in [0, 1]",
            ),
            (
                serde_json::json!({"specularColorFactor": [-1.0, 0.0, 0.0]}),
                "specularColorFactor [-1.0, 0.0, 0.0]; expected finite numbers >= 0",
            ),
        ] {
            let e = load("spec-bad", paint(0.0, 0.3, ext.clone()))
                .unwrap_err()
                .to_string();
            let want = format!("spec-bad.gltf: \"paint\": {SPECULAR}'s {want}");
            assert!(e.contains(&want), "{ext}: {e} (wanted {want})");
        }
        // With the ior's help (F0(2) = 1/9), weakened or not.
        for (strength, coat) in [(1.0, true), (0.05, false)] {
            let mut m = paint(0.0, 0.9, serde_json::json!({"specularFactor": strength}));
            m["extensions"][IOR] = serde_json::json!({"ior": 2.0});
            let scene = load("spec-ior", m).unwrap();
            assert_eq!(scene.materials[0].glossy.is_some(), coat, "{strength}");
        }
        // Unread where no coat reads them: a rough dielectric's textures on another set.
        let mut m = paint(
            0.0,
            0.9,
            serde_json::json!({"specularTexture": {"index": 0, "texCoord": 1}}),
        );
        m["pbrMetallicRoughness"]["baseColorTexture"] = serde_json::json!({"index": 0});
        let scene = load("spec-unread", m).unwrap();
        assert!(scene.materials[0].glossy.is_none());
        // A coat's maps keep their KHR_texture_transform.
        let t = serde_json::json!({"index": 0, "extensions": {"KHR_texture_transform": {"offset": [0.5, 0.0]}}});
        let ext = serde_json::json!({"specularTexture": t, "specularColorTexture": t});
        let scene = load("spec-transform", paint(0.0, 0.3, ext)).unwrap();
        let maps = scene.materials[0]
            .glossy
            .expect("a smooth coat")
            .specular_maps;
        for map in [maps.color, maps.strength] {
            let uv = map.expect("both maps").uv.expect("the transform");
            assert_eq!(uv.offset, Vec2::new(0.5, 0.0));
        }
    }

    /// `KHR_materials_unlit` keeps the base colour, alpha and vertex colours and drops the
    /// rest (emission, coat and normal map, the fallback for viewers without the extension),
    /// required or not; without it the same material has them all. The fallback's parts are
    /// not even read: a normal texture through another coordinate set, tangents of the wrong
    /// type and a bad ior load unlit, and each is an error lit.
    #[test]
    fn unlit_materials_keep_their_base_colour_alone() {
        let colours = [0.5f32, 0.25, 1.0].repeat(4);
        let buffer = square(&[[0.5; 8].as_slice(), &colours].concat());
        let file = |unlit: bool, edit: &dyn Fn(&mut serde_json::Value)| {
            let mut json = one_mesh(
                serde_json::json!({"material": 0,
                    "attributes": {"POSITION": 0, "TEXCOORD_0": 1, "COLOR_0": 2}}),
                serde_json::json!([positions(),
                    {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
                    {"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC3"}]),
            );
            json["bufferViews"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!({"buffer": 0, "byteOffset": 80, "byteLength": 48}));
            json["materials"] = serde_json::json!([{
                "pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.5, 0.1, 0.4],
                    "roughnessFactor": 0.1},
                "emissiveFactor": [1.0, 1.0, 1.0],
                "normalTexture": {"index": 0},
                "alphaMode": "MASK"}]);
            if unlit {
                json["extensionsUsed"] = serde_json::json!([UNLIT]);
                json["extensionsRequired"] = serde_json::json!([UNLIT]);
                json["materials"][0]["extensions"] = serde_json::json!({UNLIT: {}});
            }
            edit(&mut json);
            load_gltf("unlit", &buffer, json)
        };
        for unlit in [true, false] {
            let scene = file(unlit, &|_| {}).unwrap();
            let m = &scene.materials[0];
            assert_eq!(m.unlit, unlit);
            assert!(matches!(m.base, ColorSource::Constant(c) if c == [0.9, 0.5, 0.1]));
            assert_eq!(m.cutout.map(|c| c.alpha), Some(0.4), "{unlit}");
            assert_eq!(m.is_emissive(), !unlit);
            assert_eq!(m.glossy.is_some(), !unlit);
            assert_eq!(m.normal_map.is_some(), !unlit);
            assert_eq!(scene.vertex_colors, vec![[[0.5, 0.25, 1.0]; 3]], "{unlit}");
            assert!(scene.notes.is_empty(), "{:?}", scene.notes);
        }
        let fallbacks: [(&str, &dyn Fn(&mut serde_json::Value)); 3] = [
            ("TEXCOORD_1", &|j| {
                j["materials"][0]["normalTexture"]["texCoord"] = 1.into()
            }),
            ("TANGENT", &|j| {
                j["meshes"][0]["primitives"][0]["attributes"]["TANGENT"] = 2.into()
            }),
            ("ior 0.5", &|j| {
                j["materials"][0]["extensions"][IOR] = serde_json::json!({"ior": 0.5})
            }),
        ];
        for (want, edit) in fallbacks {
            file(true, edit).unwrap_or_else(|e| panic!("{want}: {e}"));
            let e = file(false, edit).map(|_| ()).unwrap_err().to_string();
            assert!(e.contains(want), "{e} (wanted {want})");
        }
    }

    #[test]
    fn negative_or_non_finite_material_values_are_refused_by_name() {
        for (name, material) in [
            (
                "neg",
                serde_json::json!({"name": "paint", "pbrMetallicRoughness": {"baseColorFactor": [-2.0, 0.5, 0.5, 1.0]}}),
            ),
            (
                "emit",
                serde_json::json!({"name": "lamp", "emissiveFactor": [1.0, -1.0, 0.0]}),
            ),
        ] {
            let mut json = one_mesh(
                serde_json::json!({"attributes": {"POSITION": 0}, "material": 0}),
                serde_json::json!([positions()]),
            );
            json["materials"] = serde_json::json!([material]);
            let e = load_gltf(name, &square(&[0.0; 8]), json)
                .unwrap_err()
                .to_string();
            let (field, material) = if name == "neg" {
                ("baseColorFactor", "\"paint\"")
            } else {
                ("emissiveFactor", "\"lamp\"")
            };
            assert!(
                e.contains(field) && e.contains(material) && e.contains(">= 0"),
                "{e}"
            );
        }
    }

    /// A `metallicRoughnessTexture` is read linear (not as sRGB) and scales the factors per
    /// texel: the green channel the perceptual roughness, the blue channel the metalness. Its
    /// material gets a coat even where its factors alone would not, and its texture
    /// coordinates must be the base colour's.
    #[test]
    fn the_metallic_roughness_texture_scales_the_factors_per_texel() {
        // The helper's texture is one texel (200, 100, 50).
        let accessors = serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]);
        let mut json = textured(
            serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1}),
            accessors,
        );
        json["materials"] = serde_json::json!([{"pbrMetallicRoughness": {
            "baseColorTexture": {"index": 0},
            "roughnessFactor": 0.9, "metallicFactor": 0.4,
            "metallicRoughnessTexture": {"index": 0}
        }}]);
        let scene = load_gltf("mr", &square(&[0.5; 8]), json.clone()).unwrap();
        let g = scene.materials[0]
            .glossy
            .expect("a coat, though roughness 0.9 >= 0.6");
        let map = g.map.expect("the texture");
        let (alpha, metallic) = scene.glossy_at(&g, Vec2::new(0.5, 0.5));
        let (green, blue) = (100.0f32 / 255.0, 50.0f32 / 255.0);
        assert!((alpha - (0.9 * green).powi(2)).abs() < 1e-6, "{alpha}");
        assert!((metallic - 0.4 * blue).abs() < 1e-6, "{metallic}");
        // Its own image, linear; the base colour's is decoded from sRGB.
        let ColorSource::Texture { map: base, .. } = scene.materials[0].base else {
            panic!("a base colour texture")
        };
        assert_ne!(base.texture, map.texture);
        assert!((scene.textures[base.texture as usize].pixels[0][1] - 0.1270).abs() < 1e-3);
        // Another set than the base colour's.
        json["materials"][0]["pbrMetallicRoughness"]["metallicRoughnessTexture"]["texCoord"] =
            serde_json::json!(1);
        let e = load_gltf("mr-set", &square(&[0.5; 8]), json)
            .unwrap_err()
            .to_string();
        for want in [
            "base colour texture through TEXCOORD_0",
            "metallic-roughness texture through TEXCOORD_1",
        ] {
            assert!(e.contains(want), "{e}");
        }
    }

    /// The normal texture: read linear (its own copy beside the base colour's sRGB one), with
    /// its scale and its `KHR_texture_transform` (which the gltf crate does not read for it),
    /// and on the base colour's coordinate set.
    #[test]
    fn the_normal_texture_is_read_linear_with_its_scale_and_transform() {
        let accessors = serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]);
        let mut json = textured(
            serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1}),
            accessors,
        );
        json["materials"][0]["normalTexture"] = serde_json::json!({"index": 0, "scale": 0.25,
            "extensions": {"KHR_texture_transform": {"offset": [0.5, 0.0], "rotation": 0.5, "scale": [2.0, 3.0]}}});
        let scene = load_gltf("normal", &square(&[0.5; 8]), json.clone()).unwrap();
        let nm = scene.materials[0].normal_map.expect("a normal map");
        assert_eq!(nm.scale, 0.25);
        assert_eq!(
            nm.map.uv,
            Some(UvTransform {
                offset: Vec2::new(0.5, 0.0),
                rotation: 0.5,
                scale: Vec2::new(2.0, 3.0)
            })
        );
        let texel = scene.textures[nm.map.texture as usize].pixels[0];
        assert_eq!(texel, [200.0 / 255.0, 100.0 / 255.0, 50.0 / 255.0]);
        // Without a transform or scale: none, and glTF's scale 1.
        json["materials"][0]["normalTexture"] = serde_json::json!({"index": 0});
        let scene = load_gltf("normal-plain", &square(&[0.5; 8]), json.clone()).unwrap();
        let nm = scene.materials[0].normal_map.expect("a normal map");
        assert_eq!((nm.scale, nm.map.uv), (1.0, None));
        // Another set than the base colour's, by its own texCoord or its transform's.
        for (name, texture) in [
            ("normal-set", serde_json::json!({"index": 0, "texCoord": 1})),
            (
                "normal-set-ext",
                serde_json::json!({"index": 0, "extensions": {"KHR_texture_transform": {"texCoord": 1}}}),
            ),
        ] {
            json["materials"][0]["normalTexture"] = texture;
            let e = load_gltf(name, &square(&[0.5; 8]), json.clone())
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("normal texture through TEXCOORD_1"),
                "{name}: {e}"
            );
        }
        // A malformed transform names the material, the texture and the extension.
        json["materials"][0]["normalTexture"] = serde_json::json!({"index": 0,
            "extensions": {"KHR_texture_transform": {"scale": "big"}}});
        let e = load_gltf("normal-bad", &square(&[0.5; 8]), json)
            .unwrap_err()
            .to_string();
        for want in [
            "normal-bad.gltf",
            "material 0",
            "normalTexture",
            "KHR_texture_transform",
        ] {
            assert!(e.contains(want), "{e} (wanted {want})");
        }
    }

    /// `TANGENT` (VEC4 floats) is read for a primitive whose material has a normal texture:
    /// carried into the world as a direction (glTF's y up turned into y down), its
    /// handedness w turned by a mirroring node; it is not read without a normal texture, and
    /// a non-finite or mistyped one is refused.
    #[test]
    fn tangents_are_read_for_normal_maps() {
        let dir = crate::scratch::ScratchDir::new("gltf-tangents");
        // Vertex 1's tangent along asset +y, left-handed; the others' along +x.
        let mut tangents = [1.0f32, 0.0, 0.0, 1.0].repeat(4);
        tangents[4..8].copy_from_slice(&[0.0, 1.0, 0.0, -1.0]);
        let mut extra = vec![0.5; 8];
        extra.extend(&tangents);
        let json = |normal: bool, scale: [f32; 3], kind: &str| {
            let accessors = serde_json::json!([positions(),
                {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
                {"bufferView": 2, "componentType": 5126, "count": 4, "type": kind}]);
            let mut json = textured(
                serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1, "TANGENT": 2}),
                accessors,
            );
            json["bufferViews"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!({"buffer": 0, "byteOffset": 80, "byteLength": 64}));
            json["nodes"][0]["scale"] = serde_json::json!(scale);
            if normal {
                json["materials"][0]["normalTexture"] = serde_json::json!({"index": 0});
            }
            json
        };
        // The world tangent of a corner of the first triangle (its components along the
        // first edge's direction, the normal x it and the normal), and its handedness.
        let tangent = |scene: &Scene, corner: usize| {
            let t = &scene.triangles[0];
            let k = scene.vertex_tangents[0][corner];
            let (e1, e2) = (t.p[1] - t.p[0], t.p[2] - t.p[0]);
            let (u, ng) = (e1.normalize(), e1.cross(e2).normalize());
            (u * k.x + ng.cross(u) * k.y + ng * k.z, k.w)
        };
        // Asset +y is world -y, +x stays +x (and turns with the mirror).
        for (scale, x, w) in [([1.0, 1.0, 1.0], 1.0, 1.0), ([-1.0, 1.0, 1.0], -1.0, -1.0)] {
            let scene =
                load_gltf_in(&dir, "t", &square(&extra), json(true, scale, "VEC4")).unwrap();
            assert_eq!(scene.vertex_tangents.len(), scene.triangles.len());
            for (corner, want, w) in [(0, Vec3::new(x, 0.0, 0.0), w), (1, Vec3::NEG_Y, -w)] {
                let (world, handedness) = tangent(&scene, corner);
                assert!(
                    (world - want).length() < 1e-6,
                    "{scale:?} {corner}: {world}"
                );
                assert_eq!(handedness, w, "{scale:?} {corner}");
            }
        }
        let scene =
            load_gltf_in(&dir, "t", &square(&extra), json(false, [1.0; 3], "VEC4")).unwrap();
        assert!(scene.vertex_tangents.is_empty());
        let e = load_gltf_in(&dir, "t", &square(&extra), json(true, [1.0; 3], "VEC3"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("TANGENT"), "{e}");
        extra[8 + 5] = f32::NAN;
        let e = load_gltf_in(&dir, "t", &square(&extra), json(true, [1.0; 3], "VEC4"))
            .unwrap_err()
            .to_string();
        for want in ["t.gltf", "vertex 1", "TANGENT", "finite"] {
            assert!(e.contains(want), "{e} (wanted {want})");
        }
    }

    /// glTF's int-to-float formula for component type `ty` (5120 byte, 5121 unsigned byte,
    /// 5122 short, 5123 unsigned short), as the `KHR_mesh_quantization` text gives it.
    fn dequantized(ty: u32, normalized: bool, c: i32) -> f32 {
        let c = c as f32;
        match (normalized, ty) {
            (false, _) => c,
            (true, 5120) => (c / 127.0).max(-1.0),
            (true, 5121) => c / 255.0,
            (true, 5122) => (c / 32767.0).max(-1.0),
            (true, 5123) => c / 65535.0,
            _ => unreachable!("component type {ty}"),
        }
    }

    /// The component types (each with whether it is normalized; 5126 for floats) of
    /// [`quantized_triangle`]'s attributes.
    #[derive(Clone, Copy)]
    struct Types {
        position: (u32, bool),
        normal: (u32, bool),
        uv: (u32, bool),
        tangent: (u32, bool),
        /// The morph target's POSITION offsets.
        target: (u32, bool),
    }

    /// The integers [`quantized_triangle`] writes, per vertex.
    struct QuantizedValues {
        positions: Vec<Vec<i32>>,
        normals: Vec<Vec<i32>>,
        uvs: Vec<Vec<i32>>,
        tangents: Vec<Vec<i32>>,
        /// Vertex 0's alone.
        target_positions: Vec<Vec<i32>>,
        target_normals: Vec<Vec<i32>>,
    }

    /// A glTF file of one triangle whose attributes are of component types `types`, listing
    /// `KHR_mesh_quantization` in `extensionsUsed` and `extensionsRequired`: POSITION (the
    /// type's lowest and highest values), NORMAL, TEXCOORD_0, TANGENT (values for normalized
    /// shorts) and a morph target of weight 0.5 whose POSITION offsets are sparse (vertex 0
    /// alone) and whose NORMAL offsets are normalized shorts; the material has a base colour
    /// and a normal texture. Returns the buffer, the JSON and the attributes' integers.
    fn quantized_triangle(types: Types) -> (Vec<u8>, serde_json::Value, QuantizedValues) {
        let range = |ty: u32| match ty {
            5120 => (-128, 127),
            5121 => (0, 255),
            5122 => (-32768, 32767),
            5123 => (0, 65535),
            _ => (-1, 1),
        };
        let (lo, hi) = range(types.position.0);
        let (ulo, uhi) = range(types.uv.0);
        let values = QuantizedValues {
            positions: vec![vec![lo, 0, hi], vec![hi, 0, hi], vec![0, hi, 3]],
            normals: match types.normal.0 {
                5120 => vec![vec![-128, 0, 127], vec![0, 0, 127], vec![90, 0, 90]],
                5122 => vec![
                    vec![-32768, 0, 32767],
                    vec![0, 0, 32767],
                    vec![23170, 0, 23170],
                ],
                _ => vec![vec![0, 0, 127], vec![0, 0, 127], vec![90, 0, 90]],
            },
            uvs: vec![vec![ulo, uhi], vec![3, 0], vec![uhi, ulo]],
            tangents: vec![
                vec![32767, 0, 0, -32768],
                vec![32767, 0, 0, 32767],
                vec![0, -32767, 16384, -32767],
            ],
            target_positions: vec![vec![127, -128, 0]],
            target_normals: vec![vec![0, 0, 0], vec![0, 0, 0], vec![0, 0, 32767]],
        };
        let mut buffer: Vec<u8> = Vec::new();
        let mut views = Vec::new();
        // Each element padded to 4 bytes (the stride glTF asks of vertex attributes), or
        // packed (sparse values).
        let mut view = |ty: u32, elements: &[Vec<i32>], padded: bool| {
            while buffer.len() % 4 != 0 {
                buffer.push(0);
            }
            let start = buffer.len();
            for e in elements {
                for &c in e {
                    match ty {
                        5120 => buffer.push(c as i8 as u8),
                        5121 => buffer.push(c as u8),
                        5122 => buffer.extend((c as i16).to_le_bytes()),
                        5123 => buffer.extend((c as u16).to_le_bytes()),
                        _ => buffer.extend((c as f32).to_le_bytes()),
                    }
                }
                while padded && (buffer.len() - start) % 4 != 0 {
                    buffer.push(0);
                }
            }
            let length = buffer.len() - start;
            let mut v = serde_json::json!({"buffer": 0, "byteOffset": start, "byteLength": length});
            if padded {
                v["byteStride"] = serde_json::json!(length / elements.len());
            }
            views.push(v);
            views.len() - 1
        };
        let accessor = |view: usize, (ty, normalized): (u32, bool), kind: &str| {
            serde_json::json!({"bufferView": view, "componentType": ty,
                "normalized": normalized, "count": 3, "type": kind})
        };
        let mut accessors = vec![
            accessor(
                view(types.position.0, &values.positions, true),
                types.position,
                "VEC3",
            ),
            accessor(
                view(types.normal.0, &values.normals, true),
                types.normal,
                "VEC3",
            ),
            accessor(view(types.uv.0, &values.uvs, true), types.uv, "VEC2"),
            accessor(
                view(types.tangent.0, &values.tangents, true),
                types.tangent,
                "VEC4",
            ),
            accessor(
                view(5122, &values.target_normals, true),
                (5122, true),
                "VEC3",
            ),
        ];
        accessors[0]["min"] = serde_json::json!([lo, 0, 3]);
        accessors[0]["max"] = serde_json::json!([hi, hi, hi]);
        let indices = view(5121, &[vec![0]], false);
        let sparse_values = view(types.target.0, &values.target_positions, false);
        accessors.push(
            serde_json::json!({"componentType": types.target.0, "normalized": types.target.1,
            "count": 3, "type": "VEC3", "sparse": {"count": 1,
                "indices": {"bufferView": indices, "componentType": 5121},
                "values": {"bufferView": sparse_values}}}),
        );
        let primitive = serde_json::json!({"material": 0,
            "attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2, "TANGENT": 3},
            "targets": [{"POSITION": 5, "NORMAL": 4}]});
        let json = serde_json::json!({
            "extensionsUsed": [QUANTIZATION],
            "extensionsRequired": [QUANTIZATION],
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [primitive], "weights": [0.5]}],
            "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}},
                "normalTexture": {"index": 0}}],
            "bufferViews": views,
            "accessors": accessors,
        });
        (buffer, json, values)
    }

    /// Under `KHR_mesh_quantization`, positions and texture coordinates of every integer type
    /// (normalized or not), normals and tangents of normalized bytes or shorts, and morph
    /// offsets (sparse among them) read as the extension's int-to-float formulas give them,
    /// -128 and -32768 clamped to -1 where normalized.
    #[test]
    fn quantized_attributes_read_by_the_extensions_formulas() {
        let dir = crate::scratch::ScratchDir::new("gltf-quantized");
        let f = dequantized;
        let vec3 = |(ty, n): (u32, bool), c: &[i32]| {
            Vec3::new(f(ty, n, c[0]), f(ty, n, c[1]), f(ty, n, c[2]))
        };
        // glTF's y up as the scene's y down.
        let world = |v: Vec3| Vec3::new(v.x, -v.y, -v.z);
        let close =
            |a: Vec3, b: Vec3| (a - b).abs().max_element() <= 1e-6 * b.abs().max_element().max(1.0);
        let i16n = (5122, true);
        for ty in [5120, 5121, 5122, 5123] {
            for (normalized, normal) in [(false, 5120), (true, 5120), (false, 5122), (true, 5122)] {
                let types = Types {
                    position: (ty, normalized),
                    normal: (normal, true),
                    uv: (ty, normalized),
                    tangent: i16n,
                    target: (normal, normalized),
                };
                let (buffer, json, v) = quantized_triangle(types);
                let case = format!("type {ty}, normalized {normalized}, normals {normal}");
                let scene = load_gltf_in(&dir, "q", &buffer, json)
                    .unwrap_or_else(|e| panic!("{case}: {e}"));
                assert_eq!(scene.triangles.len(), 1, "{case}");
                let t = &scene.triangles[0];
                for k in 0..3 {
                    let offset = match k {
                        0 => vec3(types.target, &v.target_positions[0]) * 0.5,
                        _ => Vec3::ZERO,
                    };
                    let p = world(vec3(types.position, &v.positions[k]) + offset);
                    assert!(
                        close(t.p[k], p),
                        "{case}: corner {k} at {} against {p}",
                        t.p[k]
                    );
                    let moved =
                        vec3(types.normal, &v.normals[k]) + vec3(i16n, &v.target_normals[k]) * 0.5;
                    let n = world(moved.normalize());
                    assert!(
                        (t.n[k] - n).length() < 1e-6,
                        "{case}: normal {k} {}, {n}",
                        t.n[k]
                    );
                    let uv = Vec2::new(
                        f(ty, normalized, v.uvs[k][0]),
                        f(ty, normalized, v.uvs[k][1]),
                    );
                    assert_eq!(t.uv[k], uv, "{case}: corner {k}'s uv");
                    // The tangent, out of the triangle's frame.
                    let c = scene.vertex_tangents[0][k];
                    let (e1, e2) = (t.p[1] - t.p[0], t.p[2] - t.p[0]);
                    let (u, ng) = (e1.normalize(), e1.cross(e2).normalize());
                    let got = u * c.x + ng.cross(u) * c.y + ng * c.z;
                    let want = world(vec3(i16n, &v.tangents[k][..3]));
                    assert!(
                        (got - want).length() < 1e-5,
                        "{case}: tangent {k} {got}, {want}"
                    );
                    let w = f(5122, true, v.tangents[k][3]);
                    assert_eq!(c.w, w.signum(), "{case}: handedness {k}");
                }
            }
        }
    }

    /// Extensions the file uses and the loader does not read, and morph targets' tangent
    /// offsets under a normal map, are noted once each, naming the file; extensions it reads
    /// are not.
    #[test]
    fn what_is_not_read_is_noted() {
        let dir = crate::scratch::ScratchDir::new("gltf-notes");
        let i16n = (5122, true);
        let types = Types {
            position: (5122, false),
            normal: i16n,
            uv: i16n,
            tangent: i16n,
            target: (5122, true),
        };
        let (buffer, mut json, _) = quantized_triangle(types);
        json["extensionsUsed"] = serde_json::json!([
            QUANTIZATION,
            "KHR_materials_transmission",
            "KHR_texture_transform",
            "KHR_materials_clearcoat"
        ]);
        let scene = load_gltf_in(&dir, "q", &buffer, json.clone()).unwrap();
        assert_eq!(scene.notes.len(), 2, "{:?}", scene.notes);
        for (note, ext) in scene.notes.iter().zip(["transmission", "clearcoat"]) {
            for want in ["q.gltf", &format!("KHR_materials_{ext}"), "does not read"] {
                assert!(note.contains(want), "{note} (wanted {want})");
            }
        }
        // Two primitives whose targets have tangent offsets: one note.
        json["meshes"][0]["primitives"][0]["targets"][0]["TANGENT"] = serde_json::json!(4);
        let primitive = json["meshes"][0]["primitives"][0].clone();
        json["meshes"][0]["primitives"] = serde_json::json!([primitive.clone(), primitive]);
        json["extensionsUsed"] = serde_json::json!([QUANTIZATION]);
        let scene = load_gltf_in(&dir, "q", &buffer, json.clone()).unwrap();
        assert_eq!(scene.triangles.len(), 2);
        assert_eq!(scene.notes.len(), 1, "{:?}", scene.notes);
        assert!(
            scene.notes[0].contains("TANGENT offsets"),
            "{:?}",
            scene.notes
        );
        // Without a normal map the tangents are not read, and nothing is lost.
        json["materials"][0]
            .as_object_mut()
            .unwrap()
            .remove("normalTexture");
        let scene = load_gltf_in(&dir, "q", &buffer, json).unwrap();
        assert!(scene.notes.is_empty(), "{:?}", scene.notes);
    }

    /// Integer attributes in a file that does not list `KHR_mesh_quantization` are refused,
    /// naming the extension; so are types the extension does not allow, and a file that
    /// requires an extension the loader does not read.
    #[test]
    fn quantized_types_are_refused_where_nothing_allows_them() {
        let dir = crate::scratch::ScratchDir::new("gltf-quantized-bad");
        let float = (5126, false);
        let floats = Types {
            position: float,
            normal: float,
            uv: float,
            tangent: float,
            target: (5126, false),
        };
        let (i16, i16n) = ((5122, false), (5122, true));
        let unsigned = "expected Vec3 of F32 or I8 or I16";
        let cases: [(&str, Types, bool, &[&str]); 9] = [
            (
                "position",
                Types {
                    position: i16,
                    ..floats
                },
                false,
                &[
                    "POSITION (accessor 0)",
                    "I16",
                    QUANTIZATION,
                    "extensionsRequired",
                ],
            ),
            (
                "normal",
                Types {
                    normal: i16n,
                    ..floats
                },
                false,
                &["NORMAL (accessor 1)", QUANTIZATION],
            ),
            (
                "uv",
                Types { uv: i16n, ..floats },
                false,
                &["TEXCOORD_0 (accessor 2)", QUANTIZATION],
            ),
            (
                "core uv",
                Types {
                    uv: (5123, false),
                    ..floats
                },
                false,
                &["TEXCOORD_0 (accessor 2)", "not normalized"],
            ),
            (
                "tangent",
                Types {
                    tangent: i16n,
                    ..floats
                },
                false,
                &["TANGENT (accessor 3)", QUANTIZATION],
            ),
            (
                "target",
                Types {
                    target: (5122, true),
                    ..floats
                },
                false,
                &["morph target 0's POSITION (accessor 5)", QUANTIZATION],
            ),
            (
                "unsigned normal",
                Types {
                    normal: (5121, true),
                    ..floats
                },
                true,
                &["NORMAL (accessor 1)", "U8", unsigned],
            ),
            (
                "raw normal",
                Types {
                    normal: (5120, false),
                    ..floats
                },
                true,
                &["NORMAL (accessor 1)", "not normalized"],
            ),
            (
                "unsigned target",
                Types {
                    target: (5123, true),
                    ..floats
                },
                true,
                &["morph target 0's POSITION (accessor 5)", "U16", unsigned],
            ),
        ];
        for (name, types, declared, wants) in cases {
            let (buffer, mut json, _) = quantized_triangle(types);
            if !declared {
                let root = json.as_object_mut().unwrap();
                root.remove("extensionsUsed");
                root.remove("extensionsRequired");
            }
            let e = load_gltf_in(&dir, "q", &buffer, json)
                .map(|_| ())
                .unwrap_err()
                .to_string();
            for want in wants.iter().chain(&["q.gltf"]) {
                assert!(e.contains(want), "{name}: {e} (wanted {want})");
            }
        }
        // The morph target's NORMAL offsets (normalized shorts) with float positions: read
        // only under the extension.
        let (buffer, mut json, _) = quantized_triangle(floats);
        json.as_object_mut().unwrap().remove("extensionsRequired");
        load_gltf_in(&dir, "q", &buffer, json.clone()).unwrap();
        json.as_object_mut().unwrap().remove("extensionsUsed");
        let e = load_gltf_in(&dir, "q", &buffer, json)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("morph target 0's NORMAL (accessor 4)"), "{e}");
        let (buffer, mut json, _) = quantized_triangle(floats);
        json["extensionsRequired"] =
            serde_json::json!([QUANTIZATION, "KHR_draco_mesh_compression"]);
        let e = load_gltf_in(&dir, "q", &buffer, json)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        for want in [
            "q.gltf",
            "extensionsRequired",
            "\"KHR_draco_mesh_compression\"",
            "does not read",
        ] {
            assert!(e.contains(want), "{e} (wanted {want})");
        }
    }

    /// `COLOR_0`, as floats (VEC4, its alpha dropped) or normalized bytes (VEC3, 4-byte
    /// stride), gives each triangle's corner colours; a scene's triangles without colours read
    /// white; a TOML object's own material drops them; integers not normalized and negative
    /// colours are refused.
    #[test]
    fn vertex_colours_are_read_per_corner() {
        let dir = crate::scratch::ScratchDir::new("gltf-colours");
        let rgba = [
            1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.5, 0.2, 0.2, 0.2, 1.0,
        ];
        let colored = |acc: serde_json::Value, view: serde_json::Value| {
            let mut json = one_mesh(
                serde_json::json!({"attributes": {"POSITION": 0, "COLOR_0": 1}}),
                serde_json::json!([positions(), acc]),
            );
            json["bufferViews"][1] = view;
            json
        };
        let floats = colored(
            serde_json::json!({"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC4"}),
            serde_json::json!({"buffer": 0, "byteOffset": 48, "byteLength": 64}),
        );
        let scene = load_gltf_in(&dir, "rgba", &square(&rgba), floats.clone()).unwrap();
        assert_eq!(
            scene.vertex_colors,
            vec![[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]]
        );
        assert_eq!(scene.vertex_color(0, 0.25, 0.5), Some([0.25, 0.25, 0.5]));
        let mut bytes = square(&[]);
        bytes.extend([255, 0, 0, 0, 0, 51, 0, 0, 0, 0, 102, 0, 0, 0, 0, 0]);
        let u8s = |normalized: bool| {
            colored(
                serde_json::json!({"bufferView": 1, "componentType": 5121, "count": 4, "type": "VEC3", "normalized": normalized}),
                serde_json::json!({"buffer": 0, "byteOffset": 48, "byteLength": 16, "byteStride": 4}),
            )
        };
        let scene = load_gltf_in(&dir, "rgb8", &bytes, u8s(true)).unwrap();
        let want = [[1.0, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.4]];
        crate::scene::assert_one_triangles_colors(&scene, want);
        let e = load_gltf_in(&dir, "rgb8-raw", &bytes, u8s(false))
            .unwrap_err()
            .to_string();
        assert!(e.contains("COLOR_0") && e.contains("not normalized"), "{e}");
        let mut negative = rgba;
        negative[4] = -0.5;
        let e = load_gltf_in(&dir, "negative", &square(&negative), floats)
            .unwrap_err()
            .to_string();
        for want in ["negative.gltf", "vertex 1", "COLOR_0", ">= 0"] {
            assert!(e.contains(want), "{e} (wanted {want})");
        }
        // Beside a plain quad, and under a TOML material.
        let toml = dir.join("scene.toml");
        let object = |name: &str, file: &str, material: &str| {
            format!(
                "[[object]]\nname = \"{name}\"\nshape = \"mesh\"\nfile = \"{file}\"\n{material}"
            )
        };
        let plain = "[[object]]\nname = \"plain\"\nshape = \"plane\"\nsize = [1.0, 1.0]\n";
        std::fs::write(&toml, format!("{plain}{}", object("c", "rgba.gltf", ""))).unwrap();
        let scene = Scene::load_with(&toml, false).unwrap();
        assert_eq!(scene.vertex_colors.len(), scene.triangles.len());
        assert_eq!(&scene.vertex_colors[..2], &[[[1.0; 3]; 3]; 2]);
        assert_eq!(scene.vertex_colors[2][1], [0.0, 1.0, 0.0]);
        // And before one.
        std::fs::write(&toml, format!("{}{plain}", object("c", "rgba.gltf", ""))).unwrap();
        let scene = Scene::load_with(&toml, false).unwrap();
        assert_eq!(scene.vertex_colors.len(), 3);
        assert_eq!(scene.vertex_colors[0][2], [0.0, 0.0, 1.0]);
        assert_eq!(&scene.vertex_colors[1..], &[[[1.0; 3]; 3]; 2]);
        let own = "material = \"grey\"\n[[material]]\nname = \"grey\"\ntype = \"diffuse\"\ncolor = [0.5, 0.5, 0.5]\n";
        std::fs::write(&toml, object("c", "rgba.gltf", own)).unwrap();
        let scene = Scene::load_with(&toml, false).unwrap();
        assert!(scene.vertex_colors.is_empty());
    }

    /// `COLOR_0`'s alpha multiplies the material's alpha where its mode is MASK or BLEND,
    /// interpolated across the triangle, and makes a cutout of a material whose own alpha
    /// leaves it all there; OPAQUE and colours without alpha keep none.
    #[test]
    fn vertex_alpha_multiplies_the_materials() {
        let dir = crate::scratch::ScratchDir::new("gltf-vertex-alpha");
        // One triangle (vertices 0, 1, 2) with alphas 1, 0 and 1.
        let rgba = [
            1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
        ];
        let json = |material: serde_json::Value, kind: &str| {
            let mut json = one_mesh(
                serde_json::json!({"attributes": {"POSITION": 0, "COLOR_0": 1}, "material": 0}),
                serde_json::json!([positions(),
                    {"bufferView": 1, "componentType": 5126, "count": 4, "type": kind}]),
            );
            json["bufferViews"][1] = serde_json::json!({"buffer": 0, "byteOffset": 48, "byteLength": 64, "byteStride": 16});
            json["materials"] = serde_json::json!([material]);
            json
        };
        let load = |material: serde_json::Value, kind: &str| {
            load_gltf_in(&dir, "a", &square(&rgba), json(material, kind)).unwrap()
        };
        let blend = load(serde_json::json!({"alphaMode": "BLEND"}), "VEC4");
        assert_eq!(blend.vertex_alphas, vec![[1.0, 0.0, 1.0]]);
        let cutout = blend.materials[0].cutout.expect("a cutout");
        assert_eq!((cutout.alpha, cutout.mode), (1.0, AlphaMode::Blend));
        // At corner 1 (alpha 0), at corner 0 (1), halfway between them (0.5).
        for (b1, draw, cut) in [
            (1.0, 0.0, true),
            (0.0, 0.99, false),
            (0.5, 0.4, false),
            (0.5, 0.6, true),
        ] {
            assert_eq!(
                blend.is_cut_out(0, b1, 0.0, || draw),
                cut,
                "b1 {b1}, draw {draw}"
            );
        }
        // MASK against 0.5, with the factor 1 and 0.8: alpha (1 - b1) times it.
        for (factor, b1, cut) in [
            (1.0, 0.25, false),
            (1.0, 0.75, true),
            (0.8, 0.25, false),
            (0.8, 0.5, true),
        ] {
            let mask = load(
                serde_json::json!({"alphaMode": "MASK",
                "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, factor]}}),
                "VEC4",
            );
            assert_eq!(
                mask.is_cut_out(0, b1, 0.0, || 0.0),
                cut,
                "factor {factor}, b1 {b1}"
            );
        }
        for (material, kind) in [
            (serde_json::json!({"alphaMode": "OPAQUE"}), "VEC4"),
            (serde_json::json!({"alphaMode": "BLEND"}), "VEC3"),
        ] {
            let scene = load(material.clone(), kind);
            assert!(scene.vertex_alphas.is_empty(), "{material} {kind}");
            assert!(!scene.has_cutouts(), "{material} {kind}");
        }
    }

    /// Alpha modes: the alpha is the base colour factor's times the base colour texture's
    /// alpha channel; MASK cuts away below `alphaCutoff` (0.5 if not given), whatever the
    /// ray's draw; BLEND is there for a draw below the alpha; OPAQUE cuts nothing away. A
    /// texture without alpha leaves the factor alone.
    #[test]
    fn alpha_modes_cut_away_or_blend_by_the_alpha() {
        let name = "mask";
        let dir = crate::scratch::ScratchDir::new(&format!("gltf-{name}"));
        // Alpha 0 on the left texel, 1 on the right.
        image::RgbaImage::from_fn(2, 1, |x, _| image::Rgba([255, 255, 255, 255 * x as u8]))
            .save(dir.join("alpha.png"))
            .unwrap();
        let accessors = serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]);
        let mut json = textured(
            serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1}),
            accessors,
        );
        json["images"] = serde_json::json!([{"uri": "alpha.png"}]);
        let material = |mode: &str, cutoff: Option<f32>| {
            let mut m = serde_json::json!({"alphaMode": mode, "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 0}, "baseColorFactor": [1.0, 1.0, 1.0, 0.8]}});
            if let Some(c) = cutoff {
                m["alphaCutoff"] = serde_json::json!(c);
            }
            serde_json::json!([m])
        };
        json["materials"] = material("MASK", Some(0.7));
        let mut scene = load_gltf_in(&dir, name, &square(&[0.5; 8]), json.clone()).unwrap();
        let cutout = scene.materials[0].cutout.expect("a cutout");
        assert_eq!(
            (cutout.alpha, cutout.mode),
            (0.8, AlphaMode::Mask { cutoff: 0.7 })
        );
        assert_eq!(
            scene.alpha_maps[cutout.map.expect("the texture's alpha").texture as usize].pixels,
            vec![0, 255]
        );
        // At u = 0.25 the left texel (alpha 0), at 0.75 the right (0.8 >= 0.7), at 0.6 the
        // two mixed: 0.8 * 0.7 = 0.56 < 0.7.
        // The draw does not matter to a mask.
        for (u, cut) in [(0.25, true), (0.75, false), (0.6, true)] {
            scene.triangles[0].uv = [Vec2::new(u, 0.5); 3];
            for draw in [0.0, 0.99] {
                assert_eq!(scene.is_cut_out(0, 0.2, 0.3, || draw), cut, "u {u}");
            }
        }
        json["materials"] = material("MASK", None);
        let scene = load_gltf_in(&dir, name, &square(&[0.5; 8]), json.clone()).unwrap();
        let cutout = scene.materials[0].cutout.expect("a cutout");
        assert_eq!(cutout.mode, AlphaMode::Mask { cutoff: 0.5 });
        json["materials"] = material("OPAQUE", Some(0.7));
        let scene = load_gltf_in(&dir, name, &square(&[0.5; 8]), json.clone()).unwrap();
        assert_eq!(scene.materials[0].cutout, None);
        assert!(!scene.has_cutouts());
        // BLEND: the surface is there for a draw below the alpha (0.8 at u = 0.75, 0 at 0.25),
        // whatever the cutoff.
        json["materials"] = material("BLEND", Some(0.7));
        let mut scene = load_gltf_in(&dir, name, &square(&[0.5; 8]), json.clone()).unwrap();
        let cutout = scene.materials[0].cutout.expect("a cutout");
        assert_eq!((cutout.alpha, cutout.mode), (0.8, AlphaMode::Blend));
        for (u, draw, cut) in [(0.75, 0.79, false), (0.75, 0.81, true), (0.25, 0.0, true)] {
            scene.triangles[0].uv = [Vec2::new(u, 0.5); 3];
            assert_eq!(
                scene.is_cut_out(0, 0.2, 0.3, || draw),
                cut,
                "u {u}, draw {draw}"
            );
        }
        // A texture without alpha leaves the factor: a BLEND of 1 is opaque, of 0.4 is not.
        image::RgbImage::from_pixel(2, 1, image::Rgb([255, 255, 255]))
            .save(dir.join("rgb.png"))
            .unwrap();
        json["images"] = serde_json::json!([{"uri": "rgb.png"}]);
        for (factor, cut) in [(1.0, None), (0.4, Some(0.4))] {
            json["materials"] = serde_json::json!([{"alphaMode": "BLEND", "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 0}, "baseColorFactor": [1.0, 1.0, 1.0, factor]}}]);
            let scene = load_gltf_in(&dir, name, &square(&[0.5; 8]), json.clone()).unwrap();
            let cutout = scene.materials[0].cutout;
            assert_eq!(
                cutout.map(|c| (c.alpha, c.map, c.mode)),
                cut.map(|a| (a, None, AlphaMode::Blend))
            );
        }
        json["images"] = serde_json::json!([{"uri": "alpha.png"}]);
        // Without a texture the alpha is one number: a cutout only if it is below the cutoff.
        for (factor, cut) in [(0.8, false), (0.3, true)] {
            json["materials"] = serde_json::json!([{"alphaMode": "MASK", "alphaCutoff": 0.5,
                "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, factor]}}]);
            let scene = load_gltf_in(&dir, name, &square(&[0.5; 8]), json.clone()).unwrap();
            assert_eq!(scene.has_cutouts(), cut, "alpha {factor}");
        }
        json["materials"] = material("MASK", Some(-1.0));
        let e = load_gltf_in(&dir, name, &square(&[0.5; 8]), json)
            .unwrap_err()
            .to_string();
        assert!(e.contains("alphaCutoff") && e.contains(">= 0"), "{e}");
    }

    /// A texture's `KHR_texture_transform` moves its lookup, per texture, and its `texCoord`
    /// overrides the texture's set.
    #[test]
    fn a_texture_transform_moves_the_lookup() {
        let name = "transform";
        let dir = crate::scratch::ScratchDir::new(&format!("gltf-{name}"));
        // Left texel red, right texel blue.
        image::RgbImage::from_fn(2, 1, |x, _| {
            image::Rgb(if x == 0 { [255, 0, 0] } else { [0, 0, 255] })
        })
        .save(dir.join("two.png"))
        .unwrap();
        let accessors = serde_json::json!([positions(), {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"}]);
        let mut json = textured(
            serde_json::json!({"POSITION": 0, "TEXCOORD_0": 1}),
            accessors,
        );
        json["images"] = serde_json::json!([{"uri": "two.png"}]);
        json["extensionsUsed"] = serde_json::json!(["KHR_texture_transform"]);
        json["samplers"] = serde_json::json!([{"wrapS": 33071, "wrapT": 33071}]);
        json["textures"] = serde_json::json!([{"source": 0, "sampler": 0}]);
        let with = |transform: serde_json::Value| {
            serde_json::json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0,
                "extensions": {"KHR_texture_transform": transform}}}}])
        };
        // Every vertex at u = 0.25 (the red texel); moved by 0.5 it reads the blue one.
        json["materials"] = with(serde_json::json!({"offset": [0.5, 0.0]}));
        let scene = load_gltf_in(&dir, name, &square(&[0.25; 8]), json.clone()).unwrap();
        let m = &scene.materials[0];
        let c = scene.base_color(m, Vec3::ZERO, Vec2::new(0.25, 0.5));
        assert!(c[2] > 0.99 && c[0] < 0.01, "{c:?}");
        // texCoord 1 in the transform: the primitive has no TEXCOORD_1.
        json["materials"] = with(serde_json::json!({"offset": [0.5, 0.0], "texCoord": 1}));
        let e = load_gltf_in(&dir, name, &square(&[0.25; 8]), json)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("TEXCOORD_1") && e.contains("does not have"),
            "{e}"
        );
    }

    /// A mesh and `lights` (KHR_lights_punctual) on nodes 1 to 3: a point light at
    /// (1, 2, 3); a spot light at (0, 1, 0) turned -90 degrees about x (its -z axis pointing
    /// down, -y); a directional light turned 180 degrees about y (its -z axis now +z), under a
    /// parent node moved to (5, 0, 0) and scaled 2.
    fn with_lights(lights: serde_json::Value) -> serde_json::Value {
        let mut json = one_mesh(
            serde_json::json!({"attributes": {"POSITION": 0}}),
            serde_json::json!([positions()]),
        );
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let on = |light: usize| serde_json::json!({"KHR_lights_punctual": {"light": light}});
        json["nodes"] = serde_json::json!([
            {"mesh": 0},
            {"translation": [1.0, 2.0, 3.0], "extensions": on(0)},
            {"translation": [0.0, 1.0, 0.0], "rotation": [-h, 0.0, 0.0, h], "extensions": on(1)},
            {"rotation": [0.0, 1.0, 0.0, 0.0], "extensions": on(2)},
            {"translation": [5.0, 0.0, 0.0], "scale": [2.0, 2.0, 2.0], "children": [3]}
        ]);
        json["scenes"] = serde_json::json!([{"nodes": [0, 1, 2, 4]}]);
        json["extensionsUsed"] = serde_json::json!(["KHR_lights_punctual"]);
        json["extensions"] = serde_json::json!({"KHR_lights_punctual": {"lights": lights}});
        json
    }

    #[test]
    fn punctual_lights_are_placed_by_their_nodes_and_replace_the_default_sun() {
        let json = with_lights(serde_json::json!([
            {"type": "point", "color": [1.0, 0.5, 0.25], "intensity": 8.0},
            {"type": "spot", "intensity": 2.0, "range": 7.5, "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.5}},
            {"type": "directional", "intensity": 3.0}
        ]));
        let scene = load_gltf("lights", &square(&[0.0; 8]), json).unwrap();
        // glTF's y up is the world's y down: (x, y, z) -> (x, -y, -z).
        let near = |a: Vec3, b: [f32; 3]| (a - Vec3::from_array(b)).length() < 1e-6;
        assert_eq!(scene.lights.len(), 3, "{:?}", scene.lights);
        match scene.lights[0] {
            super::super::Light::Point {
                position,
                intensity,
                spot: None,
                range: None,
            } => {
                assert!(near(position, [1.0, -2.0, -3.0]), "{position}");
                assert_eq!(intensity, [8.0, 4.0, 2.0]);
            }
            ref other => panic!("light 0: {other:?}"),
        }
        match scene.lights[1] {
            super::super::Light::Point {
                position,
                intensity,
                spot: Some(spot),
                range: Some(7.5),
            } => {
                assert!(near(position, [0.0, -1.0, 0.0]), "{position}");
                assert_eq!(intensity, [2.0; 3]);
                // Pointing down in glTF: +y in the world.
                assert!(near(spot.axis, [0.0, 1.0, 0.0]), "{}", spot.axis);
                assert!((spot.cos_inner - 0.2f32.cos()).abs() < 1e-7);
                assert!((spot.cos_outer - 0.5f32.cos()).abs() < 1e-7);
            }
            ref other => panic!("light 1: {other:?}"),
        }
        match scene.lights[2] {
            super::super::Light::Directional {
                direction,
                irradiance,
            } => {
                assert!(near(direction, [0.0, 0.0, -1.0]), "{direction}");
                assert_eq!(irradiance, [3.0; 3]);
            }
            ref other => panic!("light 2: {other:?}"),
        }
        // The bare file keeps the default sky but gets no sun beside its own lights.
        assert!(matches!(
            scene.environment,
            super::super::Environment::Sky { .. }
        ));
        // A point light's node may be scaled to nothing (a spot's may not: it has no axis).
        let mut json = with_lights(serde_json::json!([
            {"type": "point"}, {"type": "spot", "spot": {}}, {"type": "directional"}
        ]));
        json["nodes"][1]["scale"] = serde_json::json!([0.0, 0.0, 0.0]);
        let scene = load_gltf("lights-flat", &square(&[0.0; 8]), json.clone()).unwrap();
        assert_eq!(scene.lights.len(), 3);
        json["nodes"][2]["scale"] = serde_json::json!([0.0, 0.0, 0.0]);
        let e = load_gltf("lights-flat", &square(&[0.0; 8]), json)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("light 1") && e.contains("no -z direction"),
            "{e}"
        );
        // Without lights it gets the sun.
        let plain = one_mesh(
            serde_json::json!({"attributes": {"POSITION": 0}}),
            serde_json::json!([positions()]),
        );
        let scene = load_gltf("no-lights", &square(&[0.0; 8]), plain).unwrap();
        assert_eq!(scene.lights.len(), 1);
    }

    #[test]
    fn bad_punctual_lights_are_refused_by_name() {
        for (name, light, want) in [
            (
                "light-neg",
                serde_json::json!({"type": "point", "intensity": -1.0, "name": "bulb"}),
                vec![
                    "light 0 (\"bulb\")",
                    "node 1",
                    "`intensity` -1",
                    "non-negative",
                ],
            ),
            (
                "light-colour",
                serde_json::json!({"type": "point", "color": [1.0, -0.5, 0.0]}),
                vec!["light 0", "`color`", "non-negative"],
            ),
            (
                "light-inner",
                serde_json::json!({"type": "spot", "spot": {"innerConeAngle": 0.6, "outerConeAngle": 0.5}}),
                vec![
                    "light 0",
                    "`spot.innerConeAngle` 0.6",
                    "[0, outerConeAngle = 0.5]",
                ],
            ),
            (
                "light-outer",
                serde_json::json!({"type": "spot", "spot": {"outerConeAngle": 2.0}}),
                vec!["light 0", "`spot.outerConeAngle` 2", "(0, pi/2]"],
            ),
            (
                "light-range",
                serde_json::json!({"type": "point", "range": 0.0}),
                vec!["light 0", "`range` 0", "positive distance"],
            ),
        ] {
            let ok = serde_json::json!({"type": "point"});
            let json = with_lights(serde_json::json!([light, ok, ok]));
            let e = load_gltf(name, &square(&[0.0; 8]), json)
                .unwrap_err()
                .to_string();
            for w in want {
                assert!(
                    e.contains(w) && e.contains(&format!("{name}.gltf")),
                    "{name}: {e} (wanted {w})"
                );
            }
        }
    }

    /// A glTF of a unit square at z = 2 (glTF's y up) with the normal (1, 0, 1) / sqrt 2 at
    /// every vertex, on node 1 (moved 1 along z), a child of node 0; node 1 also carries a
    /// point light and its child node 3 a directional light, and node 2, node 0's other
    /// child, a spot light (lights shine along their node's -z). Its buffer holds, after the mesh, keyframe times 0
    /// and 1 s (accessor 3), translations (0, 0, 0) and (2, 0, 0) (accessor 4), rotations
    /// identity and 90 degrees about y (accessor 5), scales `scales` (accessor 6), a cubic
    /// spline translation (accessor 7) and the rotations as normalized 16-bit integers
    /// (accessor 8), for the given `animations`.
    fn animated_square(
        scales: [[f32; 3]; 2],
        animations: serde_json::Value,
    ) -> (Vec<u8>, serde_json::Value) {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let mut floats = square(&[h, 0.0, h, h, 0.0, h, h, 0.0, h, h, 0.0, h]);
        let indices = [0u32, 1, 2, 2, 1, 3];
        floats.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
        let keys: [f32; 22] = [
            0.0,
            1.0, // times
            0.0,
            0.0,
            0.0,
            2.0,
            0.0,
            0.0, // translations
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            h,
            0.0,
            h, // rotations
            scales[0][0],
            scales[0][1],
            scales[0][2],
            scales[1][0],
            scales[1][1],
            scales[1][2],
        ];
        floats.extend(keys.iter().flat_map(|v| v.to_le_bytes()));
        // Bytes 208 to 280: a cubic-spline translation (in-tangent, value, out-tangent per
        // key): value 0 with out-tangent (2, 0, 0) per second, then value (1, 0, 0).
        let spline: [f32; 18] = [
            9.0, 9.0, 9.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 9.0, 9.0,
            9.0,
        ];
        floats.extend(spline.iter().flat_map(|v| v.to_le_bytes()));
        // Bytes 280 to 296: the rotations as normalized 16-bit integers.
        let r = 23170i16; // 0.70711 of 32767
        let quantized: [i16; 8] = [0, 0, 0, 32767, 0, r, 0, r];
        floats.extend(quantized.iter().flat_map(|v| v.to_le_bytes()));
        let view = |offset: usize, length: usize| serde_json::json!({"buffer": 0, "byteOffset": offset, "byteLength": length});
        let acc = |view: usize, ty: &str, count: usize, component: u32| serde_json::json!({"bufferView": view, "componentType": component, "count": count, "type": ty});
        let mut quantized = acc(8, "VEC4", 2, 5122);
        quantized["normalized"] = serde_json::json!(true);
        let mut times = acc(3, "SCALAR", 2, 5126);
        times["min"] = serde_json::json!([0.0]);
        times["max"] = serde_json::json!([1.0]);
        let light = |l: usize| serde_json::json!({"KHR_lights_punctual": {"light": l}});
        let json = serde_json::json!({
            "scenes": [{"nodes": [0]}],
            "nodes": [
                {"children": [1, 2]},
                {"mesh": 0, "translation": [0.0, 0.0, 1.0], "extensions": light(0), "children": [3]},
                {"extensions": light(1), "translation": [0.0, 0.0, 0.0]},
                {"extensions": light(2)},
            ],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2}]}],
            "bufferViews": [view(0, 48), view(48, 48), view(96, 24), view(120, 8), view(128, 24), view(152, 32), view(184, 24), view(208, 72), view(280, 16)],
            "accessors": [positions(), acc(1, "VEC3", 4, 5126), acc(2, "SCALAR", 6, 5125), times, acc(4, "VEC3", 2, 5126), acc(5, "VEC4", 2, 5126), acc(6, "VEC3", 2, 5126), acc(7, "VEC3", 6, 5126), quantized],
            "animations": animations,
            "extensionsUsed": ["KHR_lights_punctual"],
            "extensions": {"KHR_lights_punctual": {"lights": [
                {"type": "point"},
                {"type": "spot", "spot": {"outerConeAngle": 0.5}},
                {"type": "directional"},
            ]}},
        });
        (floats, json)
    }

    /// One animation named `name` with a channel per (node, path, accessor, interpolation).
    fn animation(name: &str, channels: &[(usize, &str, usize, &str)]) -> serde_json::Value {
        let (channels, samplers): (Vec<_>, Vec<_>) = channels
            .iter()
            .enumerate()
            .map(|(k, (node, path, output, interpolation))| {
                (
                    serde_json::json!({"sampler": k, "target": {"node": node, "path": path}}),
                    serde_json::json!({"input": 3, "output": output, "interpolation": interpolation}),
                )
            })
            .unzip();
        serde_json::json!({"name": name, "channels": channels, "samplers": samplers})
    }

    /// glTF coordinates of a world point or direction (undoing the y-up turn).
    fn asset(v: Vec3) -> Vec3 {
        Vec3::new(v.x, -v.y, -v.z)
    }

    fn near(a: Vec3, b: Vec3) -> bool {
        (a - b).length() < 1e-5
    }

    /// Node 0 slides along x (linear) while node 1 turns 90 degrees about y (step): the
    /// square's corners, normals and lights follow, worked by hand in glTF's coordinates.
    #[test]
    fn node_animations_move_meshes_and_lights() {
        let anim = animation(
            "move",
            &[(0, "translation", 4, "LINEAR"), (1, "rotation", 5, "STEP")],
        );
        let (buffer, json) = animated_square([[1.0; 3]; 2], serde_json::json!([anim]));
        let mut scene = load_gltf("animated", &buffer, json).unwrap();
        assert!(scene.is_animated());
        let rest = asset_triangles(&scene);
        let h = std::f32::consts::FRAC_1_SQRT_2;
        // The rotation about y: (x, y, z) -> (z, y, -x).
        let turn = |v: Vec3| Vec3::new(v.z, v.y, -v.x);
        for (t, slide, turned) in [
            (0.0, 0.0, false),
            (0.5, 1.0, false),
            (1.0, 2.0, true),
            (3.0, 2.0, true),
        ] {
            scene.set_time(t).unwrap();
            // Node 1's own translation, which no channel replaces, after its turn (T R S).
            let pose =
                |v: Vec3| (if turned { turn(v) } else { v }) + Vec3::Z + Vec3::new(slide, 0.0, 0.0);
            for (tri, at_rest) in scene.triangles.iter().zip(&rest) {
                for (p, r) in tri.p.iter().zip(at_rest) {
                    let want = pose(Vec3::from_array(*r) - Vec3::Z);
                    assert!(
                        near(asset(*p), want),
                        "t = {t}: {} against {want}",
                        asset(*p)
                    );
                }
                let n = Vec3::new(h, 0.0, h);
                let want = if turned { turn(n) } else { n };
                for n in tri.n {
                    assert!(near(asset(n), want), "t = {t}: normal {}", asset(n));
                }
            }
            let Light::Point { position, .. } = scene.lights[0] else {
                panic!()
            };
            assert!(
                near(asset(position), pose(Vec3::ZERO)),
                "t = {t}: {position}"
            );
            // Node 3 turns with its parent.
            let Light::Directional { direction, .. } = scene.lights[1] else {
                panic!()
            };
            let want = if turned {
                turn(Vec3::NEG_Z)
            } else {
                Vec3::NEG_Z
            };
            assert!(near(asset(direction), want), "t = {t}: {direction}");
            // Node 2 is not animated but its parent is: the spot moves, and does not turn.
            let Light::Point {
                position,
                spot: Some(spot),
                ..
            } = scene.lights[2]
            else {
                panic!()
            };
            assert!(
                near(asset(position), Vec3::new(slide, 0.0, 0.0)),
                "t = {t}: {position}"
            );
            assert!(
                near(asset(spot.axis), Vec3::NEG_Z),
                "t = {t}: {}",
                spot.axis
            );
        }
    }

    /// A cubic-spline translation read in glTF's order (in-tangent, value, out-tangent) and
    /// rotations stored as normalized 16-bit integers, against the values worked by hand.
    #[test]
    fn cubic_splines_and_quantized_rotations_are_read() {
        let anim = animation(
            "spline",
            &[
                (0, "translation", 7, "CUBICSPLINE"),
                (1, "rotation", 8, "LINEAR"),
            ],
        );
        let (buffer, json) = animated_square([[1.0; 3]; 2], serde_json::json!([anim]));
        let mut scene = load_gltf("spline", &buffer, json).unwrap();
        let rest = asset_triangles(&scene);
        // At s = 1/2 of the 1 s span: the Hermite weights 1/2, 1/8, 1/2 and -1/8, so x =
        // 1/8 * 2 + 1/2 * 1 = 0.75; the rotation halfway, 45 degrees about y.
        for (t, x, deg) in [(0.5f64, 0.75f32, 45.0f32), (1.0, 1.0, 90.0)] {
            scene.set_time(t).unwrap();
            let (sin, cos) = deg.to_radians().sin_cos();
            for (tri, at_rest) in scene.triangles.iter().zip(&rest) {
                for (p, r) in tri.p.iter().zip(at_rest) {
                    let v = Vec3::from_array(*r) - Vec3::Z;
                    let turned = Vec3::new(v.x * cos + v.z * sin, v.y, -v.x * sin + v.z * cos);
                    let want = turned + Vec3::Z + Vec3::new(x, 0.0, 0.0);
                    // The integers' rounding: 23170 / 32767 is 0.70711 against 0.707107.
                    assert!(
                        (asset(*p) - want).length() < 1e-4,
                        "t = {t}: {} against {want}",
                        asset(*p)
                    );
                }
            }
        }
    }

    /// A non-uniform animated scale turns normals by the inverse transpose; a scale of zero
    /// squashes the square flat, with finite normals and nothing for a ray to hit, and a
    /// negative one mirrors it, its normals kept as the inverse transpose turns them.
    #[test]
    fn animated_scales_stretch_squash_and_mirror() {
        let ray = Ray64 {
            origin: DVec3::new(0.25, -0.25, 0.0),
            direction: DVec3::NEG_Z,
        };
        let h = std::f32::consts::FRAC_1_SQRT_2;
        for (end, normal) in [
            ([2.0, 1.0, 1.0], Some(Vec3::new(0.5, 0.0, 1.0).normalize())),
            ([0.0, 0.0, 0.0], None),
            ([-1.0, 1.0, 1.0], Some(Vec3::new(-h, 0.0, h))),
        ] {
            let anim = animation("scale", &[(1, "scale", 6, "LINEAR")]);
            let (buffer, json) = animated_square([[1.0; 3], end], serde_json::json!([anim]));
            let mut scene = load_gltf("scaled", &buffer, json).unwrap();
            let rest = asset_triangles(&scene);
            scene.set_time(1.0).unwrap();
            for (tri, at_rest) in scene.triangles.iter().zip(&rest) {
                for (p, r) in tri.p.iter().zip(at_rest) {
                    // Scaled in node 1's frame, then moved 1 along z.
                    let want = (Vec3::from_array(*r) - Vec3::Z) * Vec3::from_array(end) + Vec3::Z;
                    assert!(
                        near(asset(*p), want),
                        "{end:?}: {} against {want}",
                        asset(*p)
                    );
                }
                for n in tri.n {
                    assert!(n.is_finite(), "{end:?}: {n}");
                    if let Some(want) = normal {
                        assert!(near(asset(n), want), "{end:?}: normal {}", asset(n));
                    }
                }
            }
            let bvh = crate::bvh::Bvh::build(&scene);
            let hit = bvh.closest(&scene, &ray, 0.0, crate::bvh::Blend::Median);
            // The square spans x 0..1 (0..2 stretched; -1..0 mirrored) at glTF z = 3.
            assert_eq!(hit.is_some(), end[0] > 0.0, "{end:?}: {hit:?}");
        }
    }

    /// Under an animated non-uniform scale and a mirror, a normal map's vertex tangents turn
    /// as directions (and the mirror turns their handedness), read back through the moved
    /// triangle's frame.
    #[test]
    fn vertex_tangents_follow_animated_scales() {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        for (end, want, w) in [
            ([2.0, 1.0, 1.0], Vec3::new(2.0, 0.0, -1.0).normalize(), 1.0),
            ([-1.0, 1.0, 1.0], Vec3::new(-h, 0.0, -h), -1.0),
        ] {
            let anim = animation("scale", &[(1, "scale", 6, "LINEAR")]);
            let (mut buffer, mut json) =
                animated_square([[1.0; 3], end], serde_json::json!([anim]));
            // The tangent (1, 0, -1) / sqrt 2, across the normal, at every vertex.
            let tangents = [h, 0.0, -h, 1.0].repeat(4);
            buffer.extend(tangents.iter().flat_map(|v| v.to_le_bytes()));
            json["bufferViews"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!({"buffer": 0, "byteOffset": 296, "byteLength": 64}));
            json["accessors"].as_array_mut().unwrap().push(serde_json::json!({"bufferView": 9, "componentType": 5126, "count": 4, "type": "VEC4"}));
            // Texture coordinates for the normal map: the first 8 floats, the positions' x
            // and y where the square's corners lie in its plane.
            json["bufferViews"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!({"buffer": 0, "byteOffset": 0, "byteLength": 48, "byteStride": 12}));
            json["accessors"].as_array_mut().unwrap().push(serde_json::json!({"bufferView": 10, "componentType": 5126, "count": 4, "type": "VEC2"}));
            let prim = &mut json["meshes"][0]["primitives"][0];
            prim["attributes"]["TANGENT"] = serde_json::json!(9);
            prim["attributes"]["TEXCOORD_0"] = serde_json::json!(10);
            prim["material"] = serde_json::json!(0);
            json["materials"] = serde_json::json!([{"normalTexture": {"index": 0}}]);
            let mut scene = load_gltf("tangents", &buffer, json).unwrap();
            scene.set_time(1.0).unwrap();
            assert_eq!(scene.vertex_tangents.len(), scene.triangles.len());
            for (tri, tangents) in scene.triangles.iter().zip(&scene.vertex_tangents) {
                let (e1, e2) = (tri.p[1] - tri.p[0], tri.p[2] - tri.p[0]);
                let (u, ng) = (e1.normalize(), e1.cross(e2).normalize());
                for t in tangents {
                    let world = u * t.x + ng.cross(u) * t.y + ng * t.z;
                    assert!(
                        near(asset(world.normalize()), want),
                        "{end:?}: {}",
                        asset(world.normalize())
                    );
                    assert_eq!(t.w, w, "{end:?}");
                }
            }
        }
    }

    /// Which animations play: all by default (two on one node property refused, naming
    /// both), one by a scene file's name or index, or none.
    #[test]
    fn scene_files_choose_the_animation_and_bad_choices_are_refused() {
        let slide = animation("slide", &[(0, "translation", 4, "LINEAR")]);
        let turn = animation(
            "turn",
            &[(1, "rotation", 5, "LINEAR"), (0, "translation", 4, "STEP")],
        );
        let (buffer, json) = animated_square([[1.0; 3]; 2], serde_json::json!([slide, turn]));
        let dir = crate::scratch::ScratchDir::new("gltf-animation-choice");
        let e = load_gltf_in(&dir, "two", &buffer, json)
            .unwrap_err()
            .to_string();
        for want in [
            "two.gltf",
            "animation 1 (\"turn\") channel 1",
            "Translation of node 0",
            "animation 0 (\"slide\") channel 0",
            "animation = ",
        ] {
            assert!(e.contains(want), "{e} (wanted {want})");
        }
        let load = |choice: &str| {
            let toml = dir.join("scene.toml");
            std::fs::write(
                &toml,
                format!(
                    "[[object]]\nname = \"sq\"\nshape = \"mesh\"\nfile = \"two.gltf\"\n{choice}\n"
                ),
            )
            .unwrap();
            Scene::load(&toml)
        };
        let x_at = |scene: &mut Scene, t: f64| {
            scene.set_time(t).unwrap();
            scene.triangles[0].p[0].x
        };
        let mut slide = load("animation = \"slide\"").unwrap();
        assert!((x_at(&mut slide, 0.5) - 1.0).abs() < 1e-6);
        // Held after its 1 s, or from its start again.
        assert!((x_at(&mut slide, 1.5) - 2.0).abs() < 1e-6);
        let mut looped = load("animation = \"slide\"\nanimation_loop = true").unwrap();
        for (t, x) in [(0.5, 1.0), (1.5, 1.0), (2.25, 0.5), (3.0, 0.0)] {
            let got = x_at(&mut looped, t);
            assert!((got - x).abs() < 1e-5, "t = {t}: x {got}, expected {x}");
        }
        let mut turn = load("animation = 1").unwrap();
        // STEP: the first key's translation until 1 s; the turn moves the corner (0, 0, 2).
        let want = 2.0 * (0.999 * std::f32::consts::FRAC_PI_2).sin();
        assert!((x_at(&mut turn, 0.999) - want).abs() < 1e-4);
        let mut none = load("animation = false").unwrap();
        assert!(!none.is_animated() && x_at(&mut none, 0.5) == 0.0);
        for (choice, wants) in [
            (
                "animation = \"walk\"",
                &[
                    "scene.toml",
                    "field `animation`",
                    "two.gltf has 0 animations named \"walk\"",
                    "animation 0 (\"slide\"), animation 1 (\"turn\")",
                ][..],
            ),
            (
                "animation = 2",
                &["scene.toml", "two.gltf has 2 animations, so no animation 2"],
            ),
            (
                "animation = -1",
                &["scene.toml", "object 0", "`animation`", "found -1"],
            ),
        ] {
            let e = load(choice).unwrap_err().to_string();
            for want in wants {
                assert!(e.contains(want), "{choice}: {e} (wanted {want})");
            }
        }
    }

    #[test]
    fn bad_animations_are_refused_by_name() {
        let anim =
            |channels: &[(usize, &str, usize, &str)]| serde_json::json!([animation("a", channels)]);
        let cases: Vec<(
            serde_json::Value,
            Box<dyn Fn(&mut serde_json::Value)>,
            &[&str],
        )> = vec![
            (
                anim(&[(0, "rotation", 4, "LINEAR")]),
                Box::new(|_| {}),
                &[
                    "animation 0 (\"a\") channel 0",
                    "output (accessor 4) holds Vec3",
                    "expected Vec4",
                ],
            ),
            (
                anim(&[(0, "translation", 4, "CUBICSPLINE")]),
                Box::new(|_| {}),
                &["output (accessor 4) has 2 elements; expected 6, three per keyframe"],
            ),
            (
                anim(&[(0, "translation", 4, "LINEAR")]),
                Box::new(|j| {
                    j["nodes"][0]["matrix"] =
                        serde_json::json!([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])
                }),
                &["animates node 0, which has a `matrix`"],
            ),
            (
                anim(&[(0, "translation", 4, "LINEAR")]),
                Box::new(|j| j["accessors"][3]["byteOffset"] = serde_json::json!(4)),
                &["input (accessor 3) reaches byte 12 of buffer view 3, which has 8 bytes"],
            ),
            (
                anim(&[(1, "rotation", 7, "LINEAR")]),
                Box::new(|j| {
                    // The spline's 18 floats read as rotations: two of them, the first the
                    // in-tangent (9, 9, 9) and the value's x, 0.
                    j["accessors"][7]["type"] = serde_json::json!("VEC4");
                    j["accessors"][7]["count"] = serde_json::json!(2);
                }),
                &[
                    "output 0 is [9.0, 9.0, 9.0, 0.0]",
                    // sqrt(3 * 81)
                    "of length 15.588",
                    "expected a unit quaternion",
                ],
            ),
        ];
        for (k, (animations, edit, wants)) in cases.into_iter().enumerate() {
            let (buffer, mut json) = animated_square([[1.0; 3]; 2], animations);
            edit(&mut json);
            let e = load_gltf(&format!("bad-animation-{k}"), &buffer, json)
                .unwrap_err()
                .to_string();
            for want in wants {
                assert!(e.contains(want), "case {k}: {e} (wanted {want})");
            }
        }
        // Keyframe times out of order.
        let (mut buffer, json) =
            animated_square([[1.0; 3]; 2], anim(&[(0, "translation", 4, "LINEAR")]));
        buffer[124..128].copy_from_slice(&(-1.0f32).to_le_bytes());
        let e = load_gltf("bad-times", &buffer, json)
            .unwrap_err()
            .to_string();
        assert!(e.contains("channel 0: its sampler has time -1 at key 1 after 0 at key 0; expected strictly increasing"), "{e}");
        // A first key before 0.
        let (mut buffer, json) =
            animated_square([[1.0; 3]; 2], anim(&[(0, "translation", 4, "LINEAR")]));
        buffer[120..124].copy_from_slice(&(-0.5f32).to_le_bytes());
        let e = load_gltf("bad-times", &buffer, json)
            .unwrap_err()
            .to_string();
        for want in [
            "channel 0",
            "time -0.5 at key 0",
            "expected times from 0 on",
        ] {
            assert!(e.contains(want), "{e} (wanted {want})");
        }
    }

    /// A scene file's keyframes apply after the asset's own animation, and move the lights
    /// a mesh brings.
    #[test]
    fn keyframes_move_an_animated_mesh_and_its_lights() {
        let anim = animation("move", &[(0, "translation", 4, "LINEAR")]);
        let (buffer, mut json) = animated_square([[1.0; 3]; 2], serde_json::json!([anim]));
        // A third light on a node outside the animated tree: only the keyframes move it.
        json["nodes"] = serde_json::json!([
            {"children": [1, 2]},
            {"mesh": 0, "extensions": {"KHR_lights_punctual": {"light": 0}}},
            {"extensions": {"KHR_lights_punctual": {"light": 1}}},
            {"extensions": {"KHR_lights_punctual": {"light": 0}}, "translation": [0.0, 0.0, 5.0]},
        ]);
        json["scenes"] = serde_json::json!([{"nodes": [0, 3]}]);
        let dir = crate::scratch::ScratchDir::new("gltf-keyframed-animation");
        load_gltf_in(&dir, "keyed", &buffer, json).unwrap();
        let toml = dir.join("scene.toml");
        std::fs::write(
            &toml,
            "[[object]]\nname = \"lamp\"\nshape = \"mesh\"\nfile = \"keyed.gltf\"\n\
             keyframes = [{ time = 0.0, position = [0.0, 0.0, 0.0] }, { time = 1.0, position = [0.0, 0.0, 10.0], rotation_deg = [0, 90, 0] }]\n",
        )
        .unwrap();
        let mut scene = Scene::load(&toml).unwrap();
        let rest: Vec<[Vec3; 3]> = scene.triangles.iter().map(|t| t.p).collect();
        scene.set_time(1.0).unwrap();
        // World: the slide by 2 along glTF x is +x in the world; then the keyframes' turn of
        // 90 degrees about the world's y, (x, y, z) -> (z, y, -x), and the move to z = 10.
        let key = |v: Vec3| Vec3::new(v.z, v.y, -v.x) + Vec3::new(0.0, 0.0, 10.0);
        for (tri, at_rest) in scene.triangles.iter().zip(&rest) {
            for (p, r) in tri.p.iter().zip(at_rest) {
                let want = key(*r + Vec3::new(2.0, 0.0, 0.0));
                assert!(near(*p, want), "{p} against {want}");
            }
        }
        let positions: Vec<Vec3> = scene
            .lights
            .iter()
            .map(|l| match l {
                Light::Point { position, .. } => *position,
                Light::Directional { .. } => panic!(),
            })
            .collect();
        // glTF (0, 0, 5) is the world's (0, 0, -5).
        for (got, want) in positions.iter().zip([
            key(Vec3::new(2.0, 0.0, 0.0)),
            key(Vec3::new(2.0, 0.0, 0.0)),
            key(Vec3::new(0.0, 0.0, -5.0)),
        ]) {
            assert!(near(*got, want), "{got} against {want}");
        }
        let Light::Point {
            spot: Some(spot), ..
        } = scene.lights[1]
        else {
            panic!()
        };
        // The spot's -z (the world's +z) turned by the keyframes: +x.
        assert!(near(spot.axis, Vec3::X), "{}", spot.axis);
    }

    /// A motion that carries a vertex or a point light beyond `FAR` is an error at the time
    /// it gets there, naming what it carries: node 0 grows from scale 1 to 2e9 in a second,
    /// taking the square (1 m from it along glTF z) and its point light to 2e9 m.
    #[test]
    fn a_motion_beyond_far_is_refused_where_it_gets_there() {
        let refused = |scene: &mut Scene, wants: &[&str]| {
            let e = scene.set_time(1.0).unwrap_err().to_string();
            for want in wants {
                assert!(e.contains(want), "{e} (wanted {want})");
            }
        };
        let anim = animation("grow", &[(0, "scale", 6, "LINEAR")]);
        let (buffer, json) = animated_square([[1.0; 3], [2e9; 3]], serde_json::json!([anim]));
        let mut scene = load_gltf("grow", &buffer, json.clone()).unwrap();
        scene.set_time(0.0).unwrap();
        refused(
            &mut scene,
            &[
                "grow.gltf: object \"grow\": at 1.0000 s, a vertex lands at",
                "expected every vertex within 1e9 m",
            ],
        );
        // With the mesh on a root node of its own, the light is what goes too far.
        let mut json = json;
        json["nodes"][1].as_object_mut().unwrap().remove("mesh");
        json["nodes"]
            .as_array_mut()
            .unwrap()
            .push(serde_json::json!({"mesh": 0}));
        json["scenes"][0]["nodes"] = serde_json::json!([0, 4]);
        let mut scene = load_gltf("grow-light", &buffer, json).unwrap();
        scene.set_time(0.0).unwrap();
        refused(
            &mut scene,
            &[
                "grow-light.gltf: glTF light 0 (\"\") of grow-light.gltf: at 1.0000 s",
                "its motion carries it to",
                "expected a position within 1e9 m",
            ],
        );
        // A light that a scene file's keyframes carry too far: 100 m beyond the mesh along
        // glTF z, the world's -z, where the keys go to -1e9 (the mesh, 1 m off, stays within).
        let (buffer, mut json) = animated_square([[1.0; 3]; 2], serde_json::json!([]));
        json["nodes"][2]["translation"] = serde_json::json!([0.0, 0.0, 100.0]);
        let dir = crate::scratch::ScratchDir::new("gltf-keyed-far");
        load_gltf_in(&dir, "lamp", &buffer, json).unwrap();
        let toml = dir.join("scene.toml");
        std::fs::write(
            &toml,
            "[[object]]\nname = \"lamp\"\nshape = \"mesh\"\nfile = \"lamp.gltf\"\n\
             keyframes = [{ time = 0.0 }, { time = 1.0, position = [0.0, 0.0, -1e9] }]\n",
        )
        .unwrap();
        let mut scene = Scene::load(&toml).unwrap();
        refused(
            &mut scene,
            &[
                "scene.toml: object \"lamp\"'s light loaded at [0, ",
                "-100]: at 1.0000 s",
                "its motion carries it to",
            ],
        );
        // glam's max_element passes over a NaN in x.
        assert!(!super::super::within_far(Vec3::new(f32::NAN, 0.0, 0.0)));
        assert!(super::super::within_far(Vec3::splat(-1e9)));
    }

    /// A strip of six vertices at z = 3 (glTF's y up), x = 0, 1, 2 and y = 0, 0.5, with shading
    /// normals (0, 1, 1) / sqrt 2 (off the strip's own, to tell an inverse transpose from the
    /// plain matrix), as two
    /// joints bend it: x = 0 follows joint 0 (node 1), x = 1 both by half, x = 2 joint 1
    /// (node 2, one metre along x from joint 0). Node 0, their root, stands at z = 3, and the
    /// inverse bind matrices undo where the joints stand, so that at rest the strip is where
    /// its vertices put it. The mesh's node 3 stands at x = 10, which a skinned mesh ignores.
    /// Node 2's `rotation` is `turn` (a quaternion); animation `animations` may read keyframe
    /// times 0 and 1 s (accessor 6) and rotations identity and 90 degrees about y (accessor
    /// 7). `weights` are the six vertices' WEIGHTS_0 (accessor 4) and `joints` their JOINTS_0
    /// (accessor 3). The mesh's second primitive, on the same vertices, has a triangle of no
    /// area (0, 0, 1), which is dropped, and a copy of the last (3, 4, 5), its indices
    /// accessor 8.
    fn skinned_strip(
        turn: [f32; 4],
        joints: [[u8; 4]; 6],
        weights: [[f32; 4]; 6],
        animations: serde_json::Value,
    ) -> (Vec<u8>, serde_json::Value) {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let mut floats: Vec<f32> = Vec::new();
        for x in [0.0, 1.0, 2.0] {
            for y in [0.0, 0.5] {
                floats.extend([x, y, 3.0]);
            }
        }
        floats.extend([0.0, h, h].repeat(6));
        let mut bytes: Vec<u8> = floats.iter().flat_map(|v| v.to_le_bytes()).collect();
        let indices = [0u32, 2, 1, 1, 2, 3, 2, 4, 3, 3, 4, 5];
        bytes.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
        bytes.extend(joints.as_flattened());
        let translate = |x: f32, z: f32| {
            [
                1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, x, 0.0, z, 1.0,
            ]
        };
        let rest: Vec<f32> = weights
            .as_flattened()
            .iter()
            .copied()
            .chain(translate(0.0, -3.0))
            .chain(translate(-1.0, -3.0))
            .chain([0.0, 1.0])
            .chain([0.0, 0.0, 0.0, 1.0, 0.0, h, 0.0, h])
            .collect();
        bytes.extend(rest.iter().flat_map(|v| v.to_le_bytes()));
        bytes.extend([0u32, 0, 1, 3, 4, 5].iter().flat_map(|i| i.to_le_bytes()));
        assert_eq!(bytes.len(), 504);
        let view = |offset: usize, length: usize| serde_json::json!({"buffer": 0, "byteOffset": offset, "byteLength": length});
        let acc = |view: usize, ty: &str, count: usize, component: u32| serde_json::json!({"bufferView": view, "componentType": component, "count": count, "type": ty});
        let mut positions = acc(0, "VEC3", 6, 5126);
        positions["min"] = serde_json::json!([0.0, 0.0, 3.0]);
        positions["max"] = serde_json::json!([2.0, 0.5, 3.0]);
        let mut times = acc(6, "SCALAR", 2, 5126);
        times["min"] = serde_json::json!([0.0]);
        times["max"] = serde_json::json!([1.0]);
        let json = serde_json::json!({
            "scenes": [{"nodes": [0, 3]}],
            "nodes": [
                {"translation": [0.0, 0.0, 3.0], "children": [1]},
                {"children": [2]},
                {"translation": [1.0, 0.0, 0.0], "rotation": turn},
                {"mesh": 0, "skin": 0, "translation": [10.0, 0.0, 0.0]},
            ],
            "skins": [{"joints": [1, 2], "inverseBindMatrices": 5}],
            "meshes": [{"primitives": [
                {"attributes": {"POSITION": 0, "NORMAL": 1, "JOINTS_0": 3, "WEIGHTS_0": 4}, "indices": 2},
                {"attributes": {"POSITION": 0, "NORMAL": 1, "JOINTS_0": 3, "WEIGHTS_0": 4}, "indices": 8},
            ]}],
            "bufferViews": [view(0, 72), view(72, 72), view(144, 48), view(192, 24), view(216, 96), view(312, 128), view(440, 8), view(448, 32), view(480, 24)],
            "accessors": [positions, acc(1, "VEC3", 6, 5126), acc(2, "SCALAR", 12, 5125), acc(3, "VEC4", 6, 5121), acc(4, "VEC4", 6, 5126), acc(5, "MAT4", 2, 5126), times, acc(7, "VEC4", 2, 5126), acc(8, "SCALAR", 6, 5125)],
            "animations": animations,
        });
        (bytes, json)
    }

    /// [`skinned_strip`]'s joints and weights: x = 0 on joint 0, x = 1 half on each, x = 2
    /// on joint 1.
    const STRIP_JOINTS: [[u8; 4]; 6] = [
        [0, 0, 0, 0],
        [0, 0, 0, 0],
        [0, 1, 0, 0],
        [0, 1, 0, 0],
        [1, 0, 0, 0],
        [1, 0, 0, 0],
    ];
    const STRIP_WEIGHTS: [[f32; 4]; 6] = [
        [1.0, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.5, 0.5, 0.0, 0.0],
        [0.5, 0.5, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
    ];
    /// The triangles of both of [`skinned_strip`]'s primitives, as loaded.
    const STRIP_FACES: [[usize; 3]; 5] = [[0, 2, 1], [1, 2, 3], [2, 4, 3], [3, 4, 5], [3, 4, 5]];

    /// The strip's vertices and normals (glTF coordinates) with joint 1 turned by `angle`
    /// about y around its place (1, 0, 3), worked by hand: the x = 2 vertices turn with it,
    /// (x, y, z) -> (x cos + z sin, y, z cos - x sin) about the pivot; the x = 1 vertices
    /// take the mean of staying and turning, which for a turn about y through them is
    /// staying. The normals turn with joint 1 at x = 2; at x = 1 they go through the inverse
    /// transpose of the mean of the identity and the turn, which is the turn by half the angle
    /// after a scale by cos(angle / 2) across y: (0, 1, 1) becomes (tan(angle / 2), 1, 1), up
    /// to length.
    fn strip_pose(angle: f32) -> ([Vec3; 6], Option<[Vec3; 6]>) {
        let (sin, cos) = angle.sin_cos();
        let turned = |y: f32| Vec3::new(1.0 + cos, y, 3.0 - sin);
        let p = [
            Vec3::new(0.0, 0.0, 3.0),
            Vec3::new(0.0, 0.5, 3.0),
            Vec3::new(1.0, 0.0, 3.0),
            Vec3::new(1.0, 0.5, 3.0),
            turned(0.0),
            turned(0.5),
        ];
        let rest = Vec3::new(0.0, 1.0, 1.0).normalize();
        let half = Vec3::new((angle / 2.0).tan(), 1.0, 1.0).normalize();
        let end = Vec3::new(sin, 1.0, cos).normalize();
        (p, Some([rest, rest, half, half, end, end]))
    }

    /// Asserts the strip's triangles are at `p` with normals `n` (`None`: each triangle's
    /// own, worked from `p`).
    fn assert_strip(scene: &Scene, (p, n): ([Vec3; 6], Option<[Vec3; 6]>), when: &str) {
        assert_eq!(scene.triangles.len(), STRIP_FACES.len());
        for (tri, face) in scene.triangles.iter().zip(STRIP_FACES) {
            let flat = (p[face[1]] - p[face[0]])
                .cross(p[face[2]] - p[face[0]])
                .normalize();
            let n = n.unwrap_or([flat; 6]);
            for (k, &v) in face.iter().enumerate() {
                let (got_p, got_n) = (asset(tri.p[k]), asset(tri.n[k]));
                assert!(
                    near(got_p, p[v]),
                    "{when}: vertex {v} at {got_p}, not {}",
                    p[v]
                );
                assert!(
                    near(got_n, n[v]),
                    "{when}: vertex {v}'s normal {got_n}, not {}",
                    n[v]
                );
            }
        }
    }

    /// An animated joint bends the strip frame by frame, as worked by hand; a scene file's
    /// keyframes move it afterwards.
    #[test]
    fn skins_bend_meshes_with_their_joints() {
        let anim = serde_json::json!([{
            "channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}],
            "samplers": [{"input": 6, "output": 7, "interpolation": "LINEAR"}],
        }]);
        let (buffer, json) = skinned_strip([0.0, 0.0, 0.0, 1.0], STRIP_JOINTS, STRIP_WEIGHTS, anim);
        let dir = crate::scratch::ScratchDir::new("gltf-skinned");
        let mut scene = load_gltf_in(&dir, "skinned", &buffer, json).unwrap();
        assert!(scene.is_animated());
        let quarter = std::f32::consts::FRAC_PI_2;
        for (t, angle) in [
            (0.0, 0.0),
            (0.5, quarter / 2.0),
            (1.0, quarter),
            (3.0, quarter),
        ] {
            scene.set_time(t).unwrap();
            assert_strip(&scene, strip_pose(angle), &format!("t = {t}"));
        }
        let toml = dir.join("scene.toml");
        std::fs::write(
            &toml,
            "[[object]]\nname = \"strip\"\nshape = \"mesh\"\nfile = \"skinned.gltf\"\n\
             scale = [2.0, 1.0, 1.0]\n\
             keyframes = [{ time = 0.0, position = [0.0, 0.0, 0.0] }, { time = 1.0, position = [0.0, 0.0, 10.0] }]\n",
        )
        .unwrap();
        let mut keyed = Scene::load(&toml).unwrap();
        keyed.set_time(1.0).unwrap();
        let (p, _) = strip_pose(quarter);
        for (tri, face) in keyed.triangles.iter().zip(STRIP_FACES) {
            for (k, &v) in face.iter().enumerate() {
                // glTF's y and z are the world's -y and -z; then the object's scale along x
                // and its keyframes.
                let want = asset(p[v]) * Vec3::new(2.0, 1.0, 1.0) + Vec3::new(0.0, 0.0, 10.0);
                assert!(
                    near(tri.p[k], want),
                    "vertex {v} at {}, not {want}",
                    tri.p[k]
                );
            }
        }
    }

    /// Morph targets apply before the skin: a target that moves the x = 2 vertices 0.5
    /// further along x, its weight animated from 0 to 1 as joint 1 turns, puts them 1.5 from
    /// the joint's pivot, turned with it.
    #[test]
    fn morph_targets_apply_before_the_skin() {
        let anim = serde_json::json!([{
            "channels": [
                {"sampler": 0, "target": {"node": 2, "path": "rotation"}},
                {"sampler": 1, "target": {"node": 3, "path": "weights"}},
            ],
            "samplers": [
                {"input": 6, "output": 7, "interpolation": "LINEAR"},
                {"input": 6, "output": 10, "interpolation": "LINEAR"},
            ],
        }]);
        let (mut buffer, mut json) =
            skinned_strip([0.0, 0.0, 0.0, 1.0], STRIP_JOINTS, STRIP_WEIGHTS, anim);
        let mut extra = [0.0f32; 18];
        (extra[12], extra[15]) = (0.5, 0.5);
        let floats = extra.iter().chain(&[0.0, 1.0]);
        buffer.extend(floats.flat_map(|v| v.to_le_bytes()));
        let views = json["bufferViews"].as_array_mut().unwrap();
        views.push(serde_json::json!({"buffer": 0, "byteOffset": 504, "byteLength": 72}));
        views.push(serde_json::json!({"buffer": 0, "byteOffset": 576, "byteLength": 8}));
        let accessors = json["accessors"].as_array_mut().unwrap();
        accessors.push(serde_json::json!({"bufferView": 9, "componentType": 5126, "count": 6, "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [0.5, 0.0, 0.0]}));
        accessors.push(serde_json::json!({"bufferView": 10, "componentType": 5126, "count": 2, "type": "SCALAR"}));
        for prim in 0..2 {
            json["meshes"][0]["primitives"][prim]["targets"] = serde_json::json!([{"POSITION": 9}]);
        }
        let mut scene = load_gltf("skinned-morph", &buffer, json).unwrap();
        for (t, w) in [(0.0, 0.0), (0.5, 0.5), (1.0, 1.0)] {
            scene.set_time(t).unwrap();
            let angle = std::f32::consts::FRAC_PI_2 * w;
            let (mut p, n) = strip_pose(angle);
            // 1 + w / 2 from the pivot (1, 0, 3) instead of 1.
            let (sin, cos) = angle.sin_cos();
            for v in [4, 5] {
                p[v] = Vec3::new(1.0, p[v].y, 3.0) + Vec3::new(cos, 0.0, -sin) * (1.0 + w / 2.0);
            }
            assert_strip(&scene, (p, n), &format!("t = {t}"));
        }
    }

    /// A skinned mesh without normals keeps each triangle flat: its corners, posed by
    /// different joints, take the posed triangle's normal.
    #[test]
    fn a_skinned_mesh_without_normals_stays_flat() {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let (buffer, mut json) = skinned_strip(
            [0.0, h, 0.0, h],
            STRIP_JOINTS,
            STRIP_WEIGHTS,
            serde_json::json!([]),
        );
        for prim in 0..2 {
            let attributes = &mut json["meshes"][0]["primitives"][prim]["attributes"];
            attributes.as_object_mut().unwrap().remove("NORMAL");
        }
        let scene = load_gltf("skinned-flat", &buffer, json).unwrap();
        let (p, _) = strip_pose(std::f32::consts::FRAC_PI_2);
        assert_strip(&scene, (p, None), "as loaded");
    }

    /// A skin whose joints no animation moves poses its mesh once, as loaded.
    #[test]
    fn a_still_skin_poses_its_mesh_once() {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let (buffer, json) = skinned_strip(
            [0.0, h, 0.0, h],
            STRIP_JOINTS,
            STRIP_WEIGHTS,
            serde_json::json!([]),
        );
        let scene = load_gltf("skinned-still", &buffer, json).unwrap();
        assert!(!scene.is_animated());
        assert_strip(&scene, strip_pose(std::f32::consts::FRAC_PI_2), "as loaded");
    }

    #[test]
    fn bad_skins_are_refused_by_name() {
        let none = serde_json::json!([]);
        let identity = [0.0, 0.0, 0.0, 1.0];
        let load = |name: &str, joints, weights, edit: &dyn Fn(&mut serde_json::Value)| {
            let (buffer, mut json) = skinned_strip(identity, joints, weights, none.clone());
            edit(&mut json);
            load_gltf(name, &buffer, json).unwrap_err().to_string()
        };
        let keep = |_: &mut serde_json::Value| {};
        let mut w = STRIP_WEIGHTS;
        w[0] = [0.5, 0.0, 0.0, 0.0];
        let e = load("skin-sum", STRIP_JOINTS, w, &keep);
        assert!(
            e.contains(
                "mesh 0 (\"\") primitive 0: vertex 0's weights sum to 0.5; expected 1 (within 1 %)"
            ),
            "{e}"
        );
        w[0] = [1.5, -0.5, 0.0, 0.0];
        let e = load("skin-negative", STRIP_JOINTS, w, &keep);
        assert!(
            e.contains(
                "vertex 0 has WEIGHTS_0 [1.5, -0.5, 0.0, 0.0]; expected finite numbers >= 0"
            ),
            "{e}"
        );
        let mut j = STRIP_JOINTS;
        j[4] = [2, 0, 0, 0];
        let e = load("skin-joint", j, STRIP_WEIGHTS, &keep);
        assert!(e.contains("vertex 4 has JOINTS_0 [2, 0, 0, 0] with WEIGHTS_0 [1.0, 0.0, 0.0, 0.0]; expected joints below the skin's 2"), "{e}");
        // A joint out of range where its weight is 0 does nothing, and is let through.
        j[4] = [1, 7, 0, 0];
        let (buffer, json) = skinned_strip(identity, j, STRIP_WEIGHTS, none.clone());
        load_gltf("skin-unused-joint", &buffer, json).unwrap();
        let e = load("skin-no-weights", STRIP_JOINTS, STRIP_WEIGHTS, &|j| {
            j["meshes"][0]["primitives"][0]["attributes"]
                .as_object_mut()
                .unwrap()
                .remove("WEIGHTS_0");
        });
        assert!(
            e.contains("primitive 0: has JOINTS_0 but no WEIGHTS_0; expected both"),
            "{e}"
        );
        let e = load("skin-no-joints", STRIP_JOINTS, STRIP_WEIGHTS, &|j| {
            let attributes = j["meshes"][0]["primitives"][0]["attributes"]
                .as_object_mut()
                .unwrap();
            attributes.remove("WEIGHTS_0");
            attributes.remove("JOINTS_0");
        });
        assert!(
            e.contains("primitive 0: is skinned but has no JOINTS_0 and WEIGHTS_0; expected both"),
            "{e}"
        );
        let e = load("skin-binds", STRIP_JOINTS, STRIP_WEIGHTS, &|j| {
            j["accessors"][5]["count"] = serde_json::json!(1);
        });
        assert!(e.contains("skin 0 (\"\"), of node 3: inverseBindMatrices (accessor 5) has 1 elements; expected 2, one per joint"), "{e}");
        let e = load("skin-joint-type", STRIP_JOINTS, STRIP_WEIGHTS, &|j| {
            j["accessors"][3]["componentType"] = serde_json::json!(5120);
        });
        assert!(
            e.contains("JOINTS_0 (accessor 3) holds Vec4 of I8; expected Vec4 of U8 or U16"),
            "{e}"
        );
        let e = load("skin-outside", STRIP_JOINTS, STRIP_WEIGHTS, &|j| {
            j["scenes"] = serde_json::json!([{"nodes": [3]}]);
        });
        assert!(
            e.contains(
                "skin 0 (\"\"), of node 3: joint 0 is node 1, which is not in the scene loaded"
            ),
            "{e}"
        );
        let (mut buffer, json) = skinned_strip(identity, STRIP_JOINTS, STRIP_WEIGHTS, none.clone());
        buffer[312..316].copy_from_slice(&f32::NAN.to_le_bytes());
        let e = load_gltf("skin-nan", &buffer, json)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("of node 3: inverse bind matrix 0 is [NaN, 0.0,"),
            "{e}"
        );
        let (mut buffer, json) = skinned_strip(identity, STRIP_JOINTS, STRIP_WEIGHTS, none.clone());
        buffer[312 + 4 * 7..312 + 4 * 8].copy_from_slice(&0.5f32.to_le_bytes());
        let e = load_gltf("skin-projective", &buffer, json)
            .unwrap_err()
            .to_string();
        assert!(e.contains("of node 3: inverse bind matrix 0 has the last row [0.0, 0.5, 0.0, 1.0]; expected an affine matrix"), "{e}");
        let e = load("skin-gap", STRIP_JOINTS, STRIP_WEIGHTS, &|j| {
            j["meshes"][0]["primitives"][1]["attributes"]["JOINTS_2"] = serde_json::json!(3);
            j["meshes"][0]["primitives"][1]["attributes"]["WEIGHTS_2"] = serde_json::json!(4);
        });
        assert!(e.contains("primitive 1: has JOINTS_2 or WEIGHTS_2 but no JOINTS_1 and WEIGHTS_1; expected sets numbered from 0 without gaps"), "{e}");
        // A vertex no triangle uses may have any weights (vertex 0's are negative here).
        let (buffer, mut json) = skinned_strip(identity, STRIP_JOINTS, w, none.clone());
        for prim in 0..2 {
            json["meshes"][0]["primitives"][prim]["indices"] = serde_json::json!(8);
        }
        json["accessors"][8]["byteOffset"] = serde_json::json!(12);
        json["accessors"][8]["count"] = serde_json::json!(3);
        let scene = load_gltf("skin-unused-vertex", &buffer, json).unwrap();
        assert_eq!(scene.triangles.len(), 2);
    }

    /// The square of [`square`] (normals +z) with two morph targets: target 0 lifts every
    /// vertex by 2 along z and adds (1, 0, 0) to its normal, target 1 moves vertex 3 by 1
    /// along x. Node 0, the mesh's, is turned 90 degrees about y and scaled by (-2, 1, 1). Accessor 6 holds keyframe
    /// times 0 and 1 s and accessor 7 the weights (0, 0.5) then (1, 0), for `animations`;
    /// `mesh_weights` and `node_weights` are the mesh's and the node's `weights`.
    fn morphing_square(
        mesh_weights: serde_json::Value,
        node_weights: serde_json::Value,
        animations: serde_json::Value,
    ) -> (Vec<u8>, serde_json::Value) {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let mut bytes = square(&[0.0, 0.0, 1.0].repeat(4));
        bytes.extend([0u32, 1, 2, 2, 1, 3].iter().flat_map(|i| i.to_le_bytes()));
        let mut rest: Vec<f32> = [0.0, 0.0, 2.0].repeat(4);
        rest.extend([1.0, 0.0, 0.0].repeat(4));
        rest.extend([0.0; 9]);
        rest.extend([1.0, 0.0, 0.0]);
        rest.extend([0.0, 1.0, 0.0, 0.5, 1.0, 0.0]);
        bytes.extend(rest.iter().flat_map(|v| v.to_le_bytes()));
        assert_eq!(bytes.len(), 288);
        let view = |offset: usize, length: usize| serde_json::json!({"buffer": 0, "byteOffset": offset, "byteLength": length});
        // Floats, but for the indices (view 2).
        let acc = |view: usize, ty: &str, count: usize| {
            let component = if view == 2 { 5125 } else { 5126 };
            serde_json::json!({"bufferView": view, "componentType": component, "count": count, "type": ty})
        };
        let mut lift = acc(3, "VEC3", 4);
        lift["min"] = serde_json::json!([0.0, 0.0, 2.0]);
        lift["max"] = serde_json::json!([0.0, 0.0, 2.0]);
        let mut shift = acc(5, "VEC3", 4);
        shift["min"] = serde_json::json!([0.0, 0.0, 0.0]);
        shift["max"] = serde_json::json!([1.0, 0.0, 0.0]);
        let mut times = acc(6, "SCALAR", 2);
        times["min"] = serde_json::json!([0.0]);
        times["max"] = serde_json::json!([1.0]);
        let mut mesh = serde_json::json!({"primitives": [{
            "attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2,
            "targets": [{"POSITION": 3, "NORMAL": 4}, {"POSITION": 5}],
        }]});
        if !mesh_weights.is_null() {
            mesh["weights"] = mesh_weights;
        }
        let mut node =
            serde_json::json!({"mesh": 0, "rotation": [0.0, h, 0.0, h], "scale": [-2.0, 1.0, 1.0]});
        if !node_weights.is_null() {
            node["weights"] = node_weights;
        }
        let json = serde_json::json!({
            "scenes": [{"nodes": [0]}],
            "nodes": [node],
            "meshes": [mesh],
            "bufferViews": [view(0, 48), view(48, 48), view(96, 24), view(120, 48), view(168, 48), view(216, 48), view(264, 8), view(272, 16)],
            "accessors": [positions(), acc(1, "VEC3", 4), acc(2, "SCALAR", 6), lift, acc(4, "VEC3", 4), shift, times, acc(7, "SCALAR", 4)],
            "animations": animations,
        });
        (bytes, json)
    }

    /// The morphing square's corners and normals (glTF coordinates) at weights `w`, worked
    /// by hand: base plus `w[0]` times the lift plus `w[1]` times vertex 3's shift, the
    /// normal (w[0], 0, 1), all placed by the node: positions mirrored and stretched by its
    /// scale (-2, 1, 1), normals by the scale's inverse (-1/2, 1, 1), and both turned by
    /// its rotation, (x, y, z) -> (z, y, -x).
    fn assert_morphed(scene: &Scene, w: [f32; 2], when: &str) {
        let turn = |v: Vec3| Vec3::new(v.z, v.y, -v.x);
        let scale = Vec3::new(-2.0, 1.0, 1.0);
        let base = [
            Vec3::new(0.0, 0.0, 2.0),
            Vec3::new(1.0, 0.0, 2.0),
            Vec3::new(0.0, 1.0, 2.0),
            Vec3::new(1.0, 1.0, 2.0),
        ];
        let normal = turn((Vec3::new(w[0], 0.0, 1.0) / scale).normalize());
        assert_eq!(scene.triangles.len(), 2);
        for (tri, face) in scene.triangles.iter().zip([[0, 1, 2], [2, 1, 3]]) {
            for (k, v) in face.into_iter().enumerate() {
                let shift = if v == 3 { w[1] } else { 0.0 };
                let want = turn(scale * (base[v] + Vec3::new(shift, 0.0, 2.0 * w[0])));
                let got = asset(tri.p[k]);
                assert!(near(got, want), "{when}: vertex {v} at {got}, not {want}");
                let got = asset(tri.n[k]);
                assert!(
                    near(got, normal),
                    "{when}: vertex {v}'s normal {got}, not {normal}"
                );
            }
        }
    }

    /// Fixed weights (the node's over the mesh's) morph the mesh as loaded; animated ones
    /// frame by frame, before the node's transform.
    #[test]
    fn morph_targets_move_vertices_by_their_weights() {
        let none = serde_json::json!([]);
        let null = serde_json::Value::Null;
        let (buffer, json) = morphing_square(null.clone(), null.clone(), none.clone());
        let scene = load_gltf("morph-none", &buffer, json).unwrap();
        assert!(!scene.is_animated());
        assert_morphed(&scene, [0.0, 0.0], "no weights");
        let (buffer, json) =
            morphing_square(serde_json::json!([0.5, 1.0]), null.clone(), none.clone());
        assert_morphed(
            &load_gltf("morph-mesh", &buffer, json).unwrap(),
            [0.5, 1.0],
            "the mesh's",
        );
        let (buffer, json) = morphing_square(
            serde_json::json!([0.5, 1.0]),
            serde_json::json!([0.25, 0.0]),
            none,
        );
        assert_morphed(
            &load_gltf("morph-node", &buffer, json).unwrap(),
            [0.25, 0.0],
            "the node's",
        );
        let anim = serde_json::json!([{
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            "samplers": [{"input": 6, "output": 7, "interpolation": "LINEAR"}],
        }]);
        let (buffer, json) = morphing_square(serde_json::json!([0.5, 1.0]), null.clone(), anim);
        let mut scene = load_gltf("morph-animated", &buffer, json).unwrap();
        assert!(scene.is_animated());
        let play = |scene: &mut Scene, times: &[(f64, [f32; 2])], what: &str| {
            for &(t, w) in times {
                scene.set_time(t).unwrap();
                assert_morphed(scene, w, &format!("{what}, t = {t}"));
            }
        };
        let linear = [
            (0.0, [0.0, 0.5]),
            (0.25, [0.25, 0.375]),
            (1.0, [1.0, 0.0]),
            (2.0, [1.0, 0.0]),
        ];
        play(&mut scene, &linear, "linear");
        // A cubic spline: per key the targets' in-tangents, values, then out-tangents. The
        // tangents that count are 0 (the 9s lie outside the span), so the weights run as
        // (2s^3 - 3s^2 + 1) (0, 0.5) + (3s^2 - 2s^3) (1, 0).
        let anim = serde_json::json!([{
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            "samplers": [{"input": 6, "output": 8, "interpolation": "CUBICSPLINE"}],
        }]);
        let (mut buffer, mut json) = morphing_square(null.clone(), null, anim);
        let spline: [f32; 12] = [9.0, 9.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 9.0, 9.0];
        buffer.extend(spline.iter().flat_map(|v| v.to_le_bytes()));
        let views = json["bufferViews"].as_array_mut().unwrap();
        views.push(serde_json::json!({"buffer": 0, "byteOffset": 288, "byteLength": 48}));
        let accessors = json["accessors"].as_array_mut().unwrap();
        accessors.push(serde_json::json!({"bufferView": 8, "componentType": 5126, "count": 12, "type": "SCALAR"}));
        let mut scene = load_gltf("morph-spline", &buffer, json).unwrap();
        let spline = [
            (0.0, [0.0, 0.5]),
            (0.25, [0.15625, 0.421875]),
            (0.5, [0.5, 0.25]),
            (1.0, [1.0, 0.0]),
        ];
        play(&mut scene, &spline, "spline");
    }

    #[test]
    fn bad_morph_targets_are_refused_by_name() {
        let null = serde_json::Value::Null;
        let load = |name: &str,
                    mesh_weights: serde_json::Value,
                    anim: serde_json::Value,
                    edit: &dyn Fn(&mut serde_json::Value)| {
            let (buffer, mut json) = morphing_square(mesh_weights, serde_json::Value::Null, anim);
            edit(&mut json);
            load_gltf(name, &buffer, json).unwrap_err().to_string()
        };
        let keep = |_: &mut serde_json::Value| {};
        let none = serde_json::json!([]);
        let e = load("morph-count", serde_json::json!([1.0]), none.clone(), &keep);
        assert!(e.contains("mesh 0 (\"\") primitive 0: has 2 morph targets, and its node or mesh has 1 weights; expected one weight per target"), "{e}");
        let e = load("morph-type", null.clone(), none.clone(), &|j| {
            j["accessors"][4]["type"] = serde_json::json!("VEC4");
            j["accessors"][4]["count"] = serde_json::json!(3);
        });
        assert!(e.contains("primitive 0: morph target 0's NORMAL (accessor 4) holds Vec4 of F32; expected Vec3 of F32"), "{e}");
        let channel = |output: usize, node: usize| {
            serde_json::json!([{
                "channels": [{"sampler": 0, "target": {"node": node, "path": "weights"}}],
                "samplers": [{"input": 6, "output": output, "interpolation": "LINEAR"}],
            }])
        };
        let e = load("morph-output", null.clone(), channel(6, 0), &keep);
        assert!(e.contains("animation 0 (\"\") channel 0: output (accessor 6) has 2 elements; expected 4, one per keyframe for 2 targets"), "{e}");
        let e = load("morph-no-targets", null.clone(), channel(7, 1), &|j| {
            j["nodes"] = serde_json::json!([{"mesh": 0}, {}]);
            j["scenes"] = serde_json::json!([{"nodes": [0, 1]}]);
        });
        assert!(e.contains("channel 0: animates the morph target weights of node 1, which has no mesh with morph targets"), "{e}");
        let (mut buffer, json) = morphing_square(null.clone(), null, serde_json::json!([]));
        buffer[216..220].copy_from_slice(&f32::INFINITY.to_le_bytes());
        let e = load_gltf("morph-inf", &buffer, json)
            .unwrap_err()
            .to_string();
        assert!(e.contains("primitive 0: vertex 0 has a non-finite morph target 1 POSITION offset Vec3(inf, 0.0, 0.0)"), "{e}");
    }
}
