//! Wavefront OBJ (with MTL) through `tobj`. MTL `Kd` and `map_Kd` give the diffuse base, `Ke`
//! emission, `Ks`/`Ns` a glossy coat (roughness sqrt(2 / (Ns + 2))); the MTL files are read
//! by [`read_mtl`], which takes a colour of one number as grey and locates a bad line. OBJ
//! texture coordinates have v up; they are flipped to the crate's top-left convention. Faces
//! of more than three corners are triangulated here, by ear clipping ([`polygon_triangles`]).

use std::path::Path;

use glam::{Mat4, Vec2, Vec3};

use super::{ColorSource, Glossy, Material, Scene, TextureMap, Triangle, Wrap};
use crate::error::{Error, Result};
use crate::io::srgb_to_linear;

pub(super) fn load(
    scene: &mut Scene,
    path: &Path,
    object: u32,
    world_from_asset: Mat4,
    material_override: Option<u32>,
) -> Result<()> {
    // Faces as tobj reads them (it would fan them), triangulated by `triangles` below.
    let opts = tobj::LoadOptions {
        single_index: true,
        triangulate: false,
        ..Default::default()
    };
    if path.is_dir() {
        return Err(Error::parse(
            path,
            "expected an OBJ file, found a directory",
        ));
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let bytes = std::fs::read(path).map_err(|e| Error::parse(path, e))?;
    // The first MTL file that is there but does not parse, and why.
    let mtl_error = std::cell::RefCell::new(None);
    // Each material's MTL directory, which its texture paths are relative to.
    let mtl_dirs = std::cell::RefCell::new(std::collections::HashMap::new());
    let load_mtl = |mtl: &Path| match read_mtl(&dir.join(mtl)) {
        Ok(loaded) => {
            if let Ok((materials, _)) = &loaded {
                let mtl_dir = dir.join(mtl).parent().map(Path::to_path_buf);
                let mut dirs = mtl_dirs.borrow_mut();
                for m in materials {
                    dirs.entry(m.name.clone())
                        .or_insert_with(|| mtl_dir.clone());
                }
            }
            loaded
        }
        Err(None) => Err(tobj::LoadError::OpenFileFailed),
        Err(Some(e)) => {
            mtl_error.borrow_mut().get_or_insert(e);
            Err(tobj::LoadError::MaterialParseError)
        }
    };
    let (models, materials) =
        tobj::load_obj_buf(&mut &bytes[..], &opts, load_mtl).map_err(|e| {
            // tobj names the kind of error but not the line: find it.
            match std::str::from_utf8(&bytes)
                .ok()
                .and_then(|t| locate(t, load_mtl, &e))
            {
                Some((n, line)) => Error::parse(path, format!("line {n}: {e}: `{line}`")),
                None => Error::parse(path, e),
            }
        })?;
    if let Some(e) = mtl_error.into_inner() {
        return Err(e);
    }
    // A missing MTL file is not fatal: the mesh renders with the default material.
    let materials = materials.unwrap_or_default();
    let mut mat_ids = Vec::with_capacity(materials.len());
    for m in &materials {
        for (key, v) in [("Kd", m.diffuse), ("Ks", m.specular), ("Ke", m.emissive)] {
            if let Some(v) = v.filter(|v| !v.iter().all(|x| x.is_finite() && *x >= 0.0)) {
                return Err(Error::parse(
                    path,
                    format!(
                        "material '{}' of its MTL: {key} {v:?}; expected finite numbers >= 0",
                        m.name
                    ),
                ));
            }
        }
        let diffuse = m.diffuse.unwrap_or([0.7; 3]);
        let base = match &m.diffuse_texture {
            Some(tex) => {
                // Relative to its MTL file (as exporters write it), or else to the OBJ, where
                // the two differ and only the OBJ's has it.
                let tex = tex.replace('\\', "/");
                let mtl_dir = mtl_dirs.borrow().get(&m.name).cloned().flatten();
                let p = match mtl_dir.map(|d| d.join(&tex)) {
                    Some(p) if p.exists() || !dir.join(&tex).exists() => p,
                    _ => dir.join(&tex),
                };
                let texture = crate::io::read_ldr_as_linear(&p).map_err(|e| {
                    Error::parse(
                        path,
                        format!("material '{}': its map_Kd texture: {e}", m.name),
                    )
                })?;
                scene.textures.push(texture);
                ColorSource::Texture {
                    map: TextureMap::new((scene.textures.len() - 1) as u32, [Wrap::Repeat; 2]),
                    tint: [1.0; 3],
                }
            }
            None => ColorSource::Constant(diffuse),
        };
        let ks = m.specular.unwrap_or([0.0; 3]);
        let glossy = ks.iter().any(|&k| k > 0.0).then(|| Glossy {
            specular: ks.map(|k| k.clamp(0.0, 1.0)),
            ..Glossy::new(
                (2.0 / (m.shininess.unwrap_or(10.0).max(0.0) + 2.0))
                    .sqrt()
                    .clamp(0.02, 1.0),
                0.0,
                0.0,
                None,
            )
        });
        mat_ids.push(scene.add_material(Material {
            name: m.name.clone(),
            base,
            emission: m.emissive.unwrap_or([0.0; 3]),
            emission_map: None,
            glossy,
            cutout: None,
            normal_map: None,
            unlit: false,
        }));
    }
    let mut default = None;
    for model in &models {
        let mesh = &model.mesh;
        for (what, values, dims) in [
            ("vertex", &mesh.positions, 3),
            ("texture coordinate", &mesh.texcoords, 2),
        ] {
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err(Error::parse(
                    path,
                    format!(
                        "object '{}': {what} {} has a non-finite value ({}); expected finite numbers",
                        model.name,
                        k / dims,
                        values[k]
                    ),
                ));
            }
        }
        let material = match material_override {
            Some(m) => m,
            None => match mesh.material_id.and_then(|i| mat_ids.get(i)) {
                Some(&m) => m,
                None => *default.get_or_insert_with(|| {
                    scene.add_material(Material::diffuse("default", [0.7; 3]))
                }),
            },
        };
        let pos = |i: u32| {
            let i = i as usize * 3;
            Vec3::new(
                mesh.positions[i],
                mesh.positions[i + 1],
                mesh.positions[i + 2],
            )
        };
        let has_n = mesh.normals.len() == mesh.positions.len();
        // Vertex colours (`v x y z r g b`) multiply the file's own materials only. They are
        // taken as sRGB, as Blender's importer takes them, and decoded to linear.
        let has_color =
            material_override.is_none() && mesh.vertex_color.len() == mesh.positions.len();
        if has_color
            && let Some(k) = mesh
                .vertex_color
                .iter()
                .position(|c| !(c.is_finite() && *c >= 0.0))
        {
            return Err(Error::parse(
                path,
                format!(
                    "object '{}': vertex {} has the colour component {}; expected finite numbers >= 0",
                    model.name,
                    k / 3,
                    mesh.vertex_color[k]
                ),
            ));
        }
        let has_uv = mesh.texcoords.len() / 2 == mesh.positions.len() / 3;
        let m = &scene.materials[material as usize];
        if !has_uv && !mesh.indices.is_empty() && matches!(m.base, ColorSource::Texture { .. }) {
            return Err(Error::parse(
                path,
                format!(
                    "object '{}': its material '{}' has a texture, but its faces have no texture coordinates; expected faces with vt indices (f v/vt ...)",
                    model.name, m.name
                ),
            ));
        }
        let corners = triangles(&mesh.positions, &mesh.indices, &mesh.face_arities);
        let tris = corners.chunks_exact(3).map(|f| {
            let p = [pos(f[0]), pos(f[1]), pos(f[2])];
            let ng = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
            let n = if has_n {
                [f[0], f[1], f[2]].map(|i| {
                    let i = i as usize * 3;
                    Vec3::new(mesh.normals[i], mesh.normals[i + 1], mesh.normals[i + 2])
                })
            } else {
                [ng; 3]
            };
            let uv = if has_uv {
                [f[0], f[1], f[2]].map(|i| {
                    let i = i as usize * 2;
                    Vec2::new(mesh.texcoords[i], 1.0 - mesh.texcoords[i + 1])
                })
            } else {
                [Vec2::ZERO; 3]
            };
            let colors = has_color.then(|| {
                [f[0], f[1], f[2]].map(|i| {
                    let i = i as usize * 3;
                    [0, 1, 2].map(|c| srgb_to_linear(mesh.vertex_color[i + c]))
                })
            });
            let t = Triangle {
                p,
                n,
                uv,
                material,
                object,
            };
            let corners = super::Corners {
                colors,
                ..Default::default()
            };
            (t, corners)
        });
        let tris: Vec<_> = tris.collect();
        scene
            .add_local_triangles_with(tris, world_from_asset)
            .map_err(|p| {
                Error::parse(
                    path,
                    format!("object '{}': {}", model.name, super::far_vertex(p)),
                )
            })?;
    }
    Ok(())
}

/// Reads the MTL file `path` as tobj does (`Ok` holds what tobj's own loader returns, always
/// its `Ok`), but a colour given as one number (`Kd 0.5`, which the MTL format allows: g and
/// b are r) is read as three, where tobj would panic. `Err(None)` if the file is not there
/// (not fatal for the OBJ); `Err(Some(e))` if it cannot be read or does not parse, naming the
/// file and the line.
fn read_mtl(path: &Path) -> std::result::Result<tobj::MTLLoadResult, Option<Error>> {
    let text = std::fs::read_to_string(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => None,
        _ => Some(Error::parse(path, e)),
    })?;
    let mut lines = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let words: Vec<&str> = line.split_whitespace().collect();
        let colour = matches!(words.first(), Some(&("Ka" | "Kd" | "Ks" | "Ke")));
        if colour
            && !words
                .get(1)
                .is_some_and(|w| matches!(*w, "spectral" | "xyz"))
        {
            let values = &words[1..];
            if values.len() == 1 {
                lines.push(format!("{0} {1} {1} {1}", words[0], values[0]));
                continue;
            }
            if values.len() != 3 {
                return Err(Some(Error::parse(
                    path,
                    format!("line {}: `{line}`: expected one or three numbers", n + 1),
                )));
            }
        }
        lines.push(line.to_owned());
    }
    let parse = |k: usize| tobj::load_mtl_buf(&mut lines[..k].join("\n").as_bytes());
    match parse(lines.len()) {
        Ok(m) => Ok(Ok(m)),
        Err(e) => {
            // The first line at which the file stops parsing.
            let n = (1..=lines.len())
                .find(|&k| parse(k).is_err())
                .unwrap_or(lines.len());
            let line = text.lines().nth(n - 1).unwrap_or("");
            Err(Some(Error::parse(path, format!("line {n}: {e}: `{line}`"))))
        }
    }
}

/// The first line (1-based, and its text) of `text` that gives tobj's `error`, read by
/// tobj's rules: a `v` line needs 3 numbers, then nothing more, a non-zero w, or 3 colour
/// values; a `vn` line needs 3 numbers and a `vt` line 2 (more are ignored); a face or line
/// element needs an index, each index must parse (at most 3 parts) and name an element, and
/// once any vertex has a colour, each vertex a face names must have one; `usemtl` needs a
/// name after a space. `None` for other errors (tobj's reading and option errors, which have
/// no line).
///
/// A negative index counts back from the elements before its line. Indices (and colours) are
/// checked, as tobj does, when the face's model is closed: at the next `o` or `g` line, the
/// next `usemtl` that changes the material, or the end of the file, against the elements read
/// by then; texture coordinates, normals and colours only if some were read by then. Whether a
/// `usemtl` changes the material depends on the names its `mtllib` files define, so those are
/// read through `load_mtl` (a material loader as tobj takes it).
fn locate(
    text: &str,
    load_mtl: impl Fn(&Path) -> tobj::MTLLoadResult,
    error: &tobj::LoadError,
) -> Option<(usize, String)> {
    use tobj::LoadError as E;
    let numbers = |rest: &[&str], n: usize| {
        rest.len() >= n && rest[..n].iter().all(|t| t.parse::<f32>().is_ok())
    };
    let tag_of = |raw: &str| raw.split_whitespace().next().unwrap_or("").to_owned();
    // What tobj has read when it closes each model: positions, texture coordinates, normals
    // and colour components (a `v` line with 3 colour values adds those that parse, up to
    // the first that does not); and the model each line's faces go to.
    let mut read = [0i64; 4];
    let mut closed: Vec<[i64; 4]> = Vec::new();
    let mut model_of_line = Vec::new();
    let (mut has_faces, mut material) = (false, None);
    let mut names = std::collections::HashMap::new();
    let mut materials = 0;
    for raw in text.lines() {
        let tag = tag_of(raw);
        let rest = || raw.split_once(' ').map_or("", |(_, rest)| rest.trim());
        let mut close = false;
        match tag.as_str() {
            "v" => {
                read[0] += 1;
                let values: Vec<&str> = raw.split_whitespace().skip(1).collect();
                if values.len() == 6 {
                    read[3] += values[3..]
                        .iter()
                        .take_while(|c| c.parse::<f32>().is_ok())
                        .count() as i64;
                }
            }
            "vt" => read[1] += 1,
            "vn" => read[2] += 1,
            "f" | "l" => has_faces = true,
            "o" | "g" => close = has_faces,
            "mtllib" => {
                if let Ok((loaded, map)) = load_mtl(Path::new(rest())) {
                    names.extend(map.into_iter().map(|(name, i)| (name, i + materials)));
                    materials += loaded.len();
                }
            }
            "usemtl" if !rest().is_empty() => {
                let new = names.get(rest()).copied();
                close = has_faces && new != material;
                material = new;
            }
            _ => {}
        }
        if close {
            closed.push(read);
            has_faces = false;
        }
        model_of_line.push(closed.len());
    }
    closed.push(read);
    // Which part of a face's index is out of bounds, and whether against the colours.
    let slot = match error {
        E::FaceVertexOutOfBounds => Some((0, false)),
        E::FaceTexCoordOutOfBounds => Some((1, false)),
        E::FaceNormalOutOfBounds => Some((2, false)),
        E::FaceColorOutOfBounds => Some((0, true)),
        _ => None,
    };
    let mut before = [0i64; 3];
    for (k, raw) in text.lines().enumerate() {
        let tokens: Vec<&str> = raw.split_whitespace().collect();
        let Some((&tag, rest)) = tokens.split_first() else {
            continue;
        };
        let element = tag == "f" || tag == "l";
        let w = || rest.get(3).map(|w| w.parse::<f32>());
        let bad = match (tag, error) {
            ("v", E::PositionParseError) => {
                !numbers(rest, 3) || (rest.len() == 4 && w().is_some_and(|w| w.is_err()))
            }
            ("v", E::ScalingByZeroError) => rest.len() == 4 && w() == Some(Ok(0.0)),
            ("v", E::ColorParseError) => rest.len() == 5 || rest.len() > 6,
            ("usemtl", E::MaterialParseError) => raw
                .split_once(' ')
                .map_or("", |(_, name)| name.trim())
                .is_empty(),
            (_, E::InvalidPolygon) => element && rest.is_empty(),
            ("vn", E::NormalParseError) => !numbers(rest, 3),
            ("vt", E::TexcoordParseError) => !numbers(rest, 2),
            (_, E::FaceParseError) if element => rest.iter().any(|v| {
                v.split('/').count() > 3
                    || v.split('/')
                        .filter(|i| !i.is_empty())
                        .any(|i| i.parse::<i64>().is_err())
            }),
            _ if element && slot.is_some() => {
                let (s, colour) = slot.unwrap_or((0, false));
                rest.iter().any(|v| {
                    v.split('/')
                        .nth(s)
                        .filter(|i| !i.is_empty())
                        .and_then(|i| i.parse::<i64>().ok())
                        .is_some_and(|i| {
                            // The element's 0-based index as tobj makes it (-1, which
                            // `0` gives too, is its mark for a missing texture coordinate
                            // or normal), and what tobj has read when it checks it. It
                            // checks texture coordinates, normals and colours only when the
                            // model has some.
                            let e = if i < 0 { before[s] + i } else { i - 1 };
                            let read = closed[model_of_line[k]];
                            if colour {
                                read[3] > 0 && e >= 0 && e * 3 + 2 >= read[3]
                            } else if s == 0 {
                                e < 0 || e >= read[0]
                            } else {
                                read[s] > 0 && e != -1 && (e < 0 || e >= read[s])
                            }
                        })
                })
            }
            _ => false,
        };
        if bad {
            return Some((k + 1, raw.trim().to_owned()));
        }
        match tag {
            "v" => before[0] += 1,
            "vt" => before[1] += 1,
            "vn" => before[2] += 1,
            _ => {}
        }
    }
    None
}

/// The triangles (three indices each) of faces of `arities` vertices (empty: all triangles)
/// over `indices` into `positions` (xyz triples): triangles as they are, polygons by
/// [`polygon_triangles`]; points and lines give none.
fn triangles(positions: &[f32], indices: &[u32], arities: &[u32]) -> Vec<u32> {
    if arities.is_empty() {
        return indices.to_vec();
    }
    let point = |i: u32| {
        let k = i as usize * 3;
        Vec3::new(positions[k], positions[k + 1], positions[k + 2])
    };
    let mut out = Vec::with_capacity(indices.len());
    let mut start = 0;
    for &n in arities {
        let face = &indices[start..start + n as usize];
        start += n as usize;
        match face.len() {
            0..=2 => {}
            3 => out.extend_from_slice(face),
            _ => {
                let points: Vec<Vec3> = face.iter().map(|&i| point(i)).collect();
                for t in polygon_triangles(&points) {
                    out.extend(t.map(|k| face[k]));
                }
            }
        }
    }
    out
}

/// Triangles (corner indices into `points`, in the polygon's winding) covering a simple
/// polygon, convex or not, by ear clipping in the plane of its Newell normal. A polygon with
/// no ear left (self-intersecting or degenerate) has the rest fanned, as tobj would.
fn polygon_triangles(points: &[Vec3]) -> Vec<[usize; 3]> {
    let n = points.len();
    // Newell's normal, and the plane's two axes that it leaves, ordered so that the polygon
    // runs counter-clockwise in them.
    let mut normal = Vec3::ZERO;
    for i in 0..n {
        let (a, b) = (points[i], points[(i + 1) % n]);
        normal += Vec3::new(
            (a.y - b.y) * (a.z + b.z),
            (a.z - b.z) * (a.x + b.x),
            (a.x - b.x) * (a.y + b.y),
        );
    }
    let axis = normal.abs().max_position();
    let (u, v) = match axis {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let (u, v) = if normal[axis] < 0.0 { (v, u) } else { (u, v) };
    let p: Vec<glam::DVec2> = points
        .iter()
        .map(|q| glam::DVec2::new(q[u] as f64, q[v] as f64))
        .collect();
    let cross = |o: usize, a: usize, b: usize| (p[a] - p[o]).perp_dot(p[b] - p[o]);
    let mut left: Vec<usize> = (0..n).collect();
    let mut out = Vec::with_capacity(n - 2);
    while left.len() > 3 {
        let m = left.len();
        // From the second corner on, so that a convex polygon comes out as tobj's fan.
        let ear = (1..m).chain(0..1).find(|&k| {
            let (a, b, c) = (left[(k + m - 1) % m], left[k], left[(k + 1) % m]);
            cross(a, b, c) > 0.0
                && left.iter().all(|&q| {
                    q == a
                        || q == b
                        || q == c
                        || p[q] == p[a]
                        || p[q] == p[b]
                        || p[q] == p[c]
                        || cross(a, b, q) < 0.0
                        || cross(b, c, q) < 0.0
                        || cross(c, a, q) < 0.0
                })
        });
        let Some(k) = ear else { break };
        out.push([left[(k + m - 1) % m], left[k], left[(k + 1) % m]]);
        left.remove(k);
    }
    for k in 1..left.len() - 1 {
        out.push([left[0], left[k], left[k + 1]]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Loads `tri.obj` (one red triangle, material `red` from `tri.mtl`) with `mtl` as the
    /// MTL file's text (None: no MTL file) from a fresh directory.
    fn load_with_mtl(name: &str, mtl: Option<&str>) -> Result<Scene> {
        let dir = crate::scratch::ScratchDir::new(&format!("mtl-{name}"));
        let obj = "mtllib tri.mtl\nv 0 0 2\nv 1 0 2\nv 0 1 2\nusemtl red\nf 1 2 3\n";
        std::fs::write(dir.join("tri.obj"), obj).unwrap();
        if let Some(mtl) = mtl {
            std::fs::write(dir.join("tri.mtl"), mtl).unwrap();
        }
        Scene::load(&dir.join("tri.obj"))
    }

    #[test]
    fn mtl_colours_of_one_number_are_grey_and_broken_mtls_are_errors() {
        let colour = |s: &Scene| match s.materials[s.triangles[0].material as usize].base {
            ColorSource::Constant(c) => c,
            _ => panic!("not a constant colour"),
        };
        // `Kd 0.5` means 0.5 0.5 0.5 (tobj panicked on it).
        let s = load_with_mtl("one", Some("newmtl red\nKd 0.5\n")).unwrap();
        assert_eq!(colour(&s), [0.5; 3]);
        let s = load_with_mtl("three", Some("newmtl red\nKd 0.9 0.1 0.1\n")).unwrap();
        assert_eq!(colour(&s), [0.9, 0.1, 0.1]);
        // No MTL: the default grey.
        let s = load_with_mtl("none", None).unwrap();
        assert_eq!(colour(&s), [0.7; 3]);
        // Broken: an error naming the MTL file and its line (it was dropped in silence), or,
        // for a value tobj reads, the OBJ and the material.
        for (name, mtl, file, needle) in [
            (
                "ns",
                "newmtl red\nKd 0.9 0.1 0.1\nNs abc\n",
                "tri.mtl",
                "line 3",
            ),
            (
                "two",
                "newmtl red\nKs 0.5 0.5\n",
                "tri.mtl",
                "line 2: `Ks 0.5 0.5`: expected one or three",
            ),
            (
                "neg",
                "newmtl red\nKd -5 0.1 0.1\n",
                "tri.obj",
                "material 'red' of its MTL: Kd [-5.0, 0.1, 0.1]",
            ),
        ] {
            let e = load_with_mtl(name, Some(mtl)).unwrap_err().to_string();
            assert!(e.contains(file) && e.contains(needle), "{name}: {e}");
        }
    }

    /// Concave polygons are cut into triangles that cover them exactly once (tobj's fan
    /// covered an L-shaped hexagon of area 3 with triangles summing to 5), convex ones too,
    /// in the polygon's winding.
    #[test]
    fn polygons_are_triangulated_by_their_ears() {
        let area = |t: [Vec3; 3]| (t[1] - t[0]).cross(t[2] - t[0]) / 2.0;
        for (name, pts, want) in [
            (
                "L",
                vec![
                    [2.0, 0.0],
                    [2.0, 1.0],
                    [1.0, 1.0],
                    [1.0, 2.0],
                    [0.0, 2.0],
                    [0.0, 0.0],
                ],
                3.0,
            ),
            (
                "square",
                vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
                1.0,
            ),
            // A concave quad (an arrowhead) whose fan from its first corner falls outside.
            (
                "arrow",
                vec![[1.0, 1.0], [0.0, 0.0], [2.0, 1.0], [0.0, 2.0]],
                1.0,
            ),
            // A comb, clockwise (its normal is -z).
            (
                "comb",
                vec![
                    [0.0, 0.0],
                    [0.0, 2.0],
                    [1.0, 2.0],
                    [1.0, 1.0],
                    [2.0, 1.0],
                    [2.0, 2.0],
                    [3.0, 2.0],
                    [3.0, 0.0],
                ],
                5.0,
            ),
        ] {
            // In a tilted plane, to exercise the projection.
            let tilt = glam::Mat3::from_rotation_x(0.4) * glam::Mat3::from_rotation_y(0.3);
            let points: Vec<Vec3> = pts
                .iter()
                .map(|q| tilt * Vec3::new(q[0], q[1], 0.0))
                .collect();
            let tris = polygon_triangles(&points);
            assert_eq!(tris.len(), points.len() - 2, "{name}");
            if name == "square" {
                // Convex: the fan from the first corner, as tobj cut it.
                assert_eq!(tris, [[0, 1, 2], [0, 2, 3]]);
            }
            let normal = tilt * Vec3::Z;
            let sign = if name == "comb" { -1.0 } else { 1.0 };
            let mut total = 0.0;
            for t in &tris {
                let a = area(t.map(|k| points[k])).dot(normal) * sign;
                assert!(a > 0.0, "{name}: {t:?} wound against the polygon");
                total += a;
            }
            assert!(
                (total - want).abs() < 1e-5,
                "{name}: area {total}, expected {want}"
            );
        }
    }

    /// Vertex colours (`v x y z r g b`) are decoded from sRGB per corner; a negative one is
    /// refused naming its object and vertex; a file without them leaves the scene without.
    #[test]
    fn vertex_colours_are_decoded_from_srgb() {
        let dir = crate::scratch::ScratchDir::new("obj-colours");
        let path = dir.join("c.obj");
        let obj = "o tri\nv 0 0 2 1 0 0\nv 1 0 2 0 0.5 0\nv 0 1 2 0 0 0.2\nf 1 2 3\n";
        std::fs::write(&path, obj).unwrap();
        let scene = Scene::load(&path).unwrap();
        // The sRGB decoding, ((c + 0.055) / 1.055)^2.4 above 0.04045.
        let decoded = |c: f32| ((c + 0.055) / 1.055f32).powf(2.4);
        let want = [
            [1.0, 0.0, 0.0],
            [0.0, decoded(0.5), 0.0],
            [0.0, 0.0, decoded(0.2)],
        ];
        crate::scene::assert_one_triangles_colors(&scene, want);
        std::fs::write(&path, obj.replace("0 0.5 0", "0 -0.5 0")).unwrap();
        let e = Scene::load(&path).unwrap_err().to_string();
        for want in ["c.obj", "object 'tri'", "vertex 1", "-0.5", ">= 0"] {
            assert!(e.contains(want), "{e} (wanted {want})");
        }
        std::fs::write(&path, "v 0 0 2\nv 1 0 2\nv 0 1 2\nf 1 2 3\n").unwrap();
        assert!(Scene::load(&path).unwrap().vertex_colors.is_empty());
    }

    /// Through the loader: the L-shaped hexagon, a quad and a triangle of one file keep
    /// their areas (3, 1 and 0.5), and a line gives no triangle.
    #[test]
    fn an_obj_of_polygons_keeps_its_area() {
        let dir = crate::scratch::ScratchDir::new("obj-poly");
        let path = dir.join("poly.obj");
        std::fs::write(
            &path,
            "v 2 0 0\nv 2 1 0\nv 1 1 0\nv 1 2 0\nv 0 2 0\nv 0 0 0\nf 1 2 3 4 5 6\n\
             v 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nf 7 8 9 10\nf 7 8 9\nl 1 2\n",
        )
        .unwrap();
        let scene = Scene::load(&path).unwrap();
        let area: f32 = scene
            .triangles
            .iter()
            .map(|t| (t.p[1] - t.p[0]).cross(t.p[2] - t.p[0]).length() / 2.0)
            .sum();
        assert_eq!(scene.triangles.len(), 4 + 2 + 1);
        assert!((area - 4.5).abs() < 1e-5, "{area}");
    }

    /// A texture path in an MTL file is relative to that file: an MTL in a subdirectory finds
    /// its texture beside it (before, it was looked for beside the OBJ and not found).
    #[test]
    fn textures_are_found_beside_their_mtl() {
        let dir = crate::scratch::ScratchDir::new("obj-mtldir");
        std::fs::create_dir_all(dir.join("mats")).unwrap();
        std::fs::write(
            dir.join("box.obj"),
            "mtllib mats/m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl wood\nf 1/1 2/1 3/1\n",
        )
        .unwrap();
        std::fs::write(dir.join("mats/m.mtl"), "newmtl wood\nmap_Kd wood.png\n").unwrap();
        image::RgbImage::from_pixel(1, 1, image::Rgb([255, 255, 255]))
            .save(dir.join("mats/wood.png"))
            .unwrap();
        let scene = Scene::load(&dir.join("box.obj")).unwrap();
        let m = &scene.materials[scene.triangles[0].material as usize];
        assert!(matches!(m.base, ColorSource::Texture { .. }), "{m:?}");
        assert_eq!(scene.textures.last().unwrap().pixels[0], [1.0; 3]);
    }

    /// Each bad OBJ gets tobj's own error, and `locate` finds the line that gave it.
    #[test]
    fn every_error_of_an_obj_line_is_located() {
        let v = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        // An MTL of two materials, and two of one each.
        let m = "mtllib m.mtl\n";
        let mtl = |p: &Path| {
            let text = match p.to_str() {
                Some("m.mtl") => "newmtl red\nnewmtl blue\n",
                Some("red.mtl") => "newmtl red\n",
                Some("blue.mtl") => "newmtl blue\n",
                _ => return Err(tobj::LoadError::OpenFileFailed),
            };
            tobj::load_mtl_buf(&mut text.as_bytes())
        };
        let load = |text: &str| {
            let opts = tobj::LoadOptions {
                single_index: true,
                triangulate: true,
                ..Default::default()
            };
            tobj::load_obj_buf(&mut text.as_bytes(), &opts, mtl)
        };
        for (text, line) in [
            (format!("{v}v 1 2\n"), 4),
            (format!("{v}v 1 2 3 w\n"), 4),
            (format!("{v}v 1 2 3 0\n"), 4),
            (format!("{v}v 1 2 3 0.5 0.5\n"), 4),
            (format!("{v}v 1 2 3 0.5 0.5 0.5 1\n"), 4),
            (format!("{v}vn 0 1\n"), 4),
            (format!("{v}vt 0.5\n"), 4),
            (format!("{v}f 1 2 3\nf 1 x 3\n"), 5),
            (format!("{v}f 1 2 3\nf 1 2 9\n"), 5),
            (format!("{v}f 1 2 -4\n"), 4),
            (format!("{v}vt 0 0\nf 1/1 2/2 3/1\n"), 5),
            (format!("{v}vn 0 0 1\nf 1//1 2//1 3//2\n"), 5),
            (format!("{v}f\nf 1 2 3\n"), 4),
            (format!("{v}usemtl\nf 1 2 3\n"), 4),
            (format!("{v}f 1 2 3/1/1/1\n"), 4),
            // Colours on some vertices only, or cut short by one that does not parse.
            (
                format!("v 0 0 1 1 0 0\nv 1 0 1 0 1 0\n{v}f 1 2 1\nf 1 2 5\n"),
                7,
            ),
            (format!("v 0 0 1 1 0 0\nv 1 0 1 0 x 0\n{v}f 1 3 2\n"), 6),
            // A vertex defined after the face's model is closed: by `o`, or by a change to a
            // material the MTL defines (also when the two come from two MTL files).
            (format!("{v}f 1 2 3\nf 1 2 4\no b\nv 1 1 1\nf 1 2 4\n"), 5),
            (
                format!("{m}{v}usemtl red\nf 1 2 4\nusemtl blue\nv 1 1 1\n"),
                6,
            ),
            (
                format!(
                    "mtllib red.mtl\nmtllib blue.mtl\n{v}usemtl red\nf 1 2 4\nusemtl blue\nv 1 1 1\n"
                ),
                7,
            ),
            // Texture coordinates and colours are checked only in a model that has some.
            (format!("{v}f 1/1 2/1 3/1\no b\nvt 0 0\nf 1/1 2/1 3/2\n"), 7),
            (format!("{v}f 1 2 3\no b\nv 0 0 1 1 0 0\nf 1 2 4\n"), 7),
            // Index 0 names no vertex.
            (format!("{v}f 1 2 3\nf 0 2 3\n"), 5),
        ] {
            let err = load(&text)
                .err()
                .unwrap_or_else(|| panic!("tobj loaded {text:?}"));
            let found = locate(&text, mtl, &err);
            let want = text.lines().nth(line - 1).unwrap().trim().to_owned();
            assert_eq!(found, Some((line, want)), "{text:?}: {err}");
        }
        // No error in the first lines, which tobj loads: a vertex defined after its face but
        // before the model is closed, `usemtl` of names the MTL lacks (the material stays
        // none) or of the same name, a texture coordinate index 0 or one counting back to
        // -1 (tobj's mark for none). So a bad last line is the one located.
        let bad = "f 1 2 9\n";
        for text in [
            format!("{v}f 1 2 4\nv 1 1 1\no b\n"),
            format!("{m}{v}usemtl x\nf 1 2 4\nusemtl y\nv 1 1 1\n"),
            format!("{m}{v}usemtl red\nf 1 2 4\nusemtl red\nv 1 1 1\n"),
            format!("{v}vt 0 0\nf 1/0 2/1 3/1\nf 1/-2 2/1 3/1\n"),
        ] {
            assert!(load(&text).is_ok(), "{text:?}");
            let text = format!("{text}{bad}");
            let err = load(&text).expect_err(&text);
            let last = text.lines().count();
            assert_eq!(
                locate(&text, mtl, &err),
                Some((last, bad.trim().to_owned())),
                "{text:?}: {err}"
            );
        }
    }
}
