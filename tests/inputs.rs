//! Scene and rig inputs: bare meshes, and clear errors for bad files that write nothing.

use crate::common::{Exr, data, rigtrace, rigtrace_ok, temp_dir};

fn stderr_of(args: &[&str]) -> String {
    let out = rigtrace(args);
    assert!(
        !out.status.success(),
        "rigtrace {args:?} should have failed"
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The error of `rigtrace capture` of `scene` with the small test rig into `out`, which must
/// fail.
fn capture_error(scene: &std::path::Path, out: &std::path::Path) -> String {
    stderr_of(&[
        "capture",
        "--scene",
        scene.to_str().unwrap(),
        "--rig",
        &data("small_rig.json"),
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn bad_rig_files_name_the_field_and_write_nothing() {
    let dir = temp_dir("badrig");
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("small_rig.json")).unwrap()).unwrap();
    type Mutation = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(Mutation, Vec<&str>)> = vec![
        (
            Box::new(|v| v["cameras"][1]["focal_length"] = (-3.0).into()),
            vec!["camera 1", "fish1", "focal_length"],
        ),
        (
            Box::new(|v| {
                v["cameras"][2]
                    .as_object_mut()
                    .unwrap()
                    .remove("principal_point");
            }),
            vec!["camera 2", "principal_point", "missing"],
        ),
        (
            Box::new(|v| v["cameras"][0]["projection_type"] = "equirect".into()),
            vec!["projection_type", "equirect", "fisheye"],
        ),
        (
            Box::new(|v| v["major_version_number"] = 2.into()),
            vec!["major_version_number"],
        ),
        (
            Box::new(|v| v["interpupillary_distance_in_meters"] = "6.4cm".into()),
            vec!["interpupillary_distance_in_meters", "number"],
        ),
        (
            Box::new(|v| v["mono_top_coverage_in_degrees"] = 120.0.into()),
            vec!["overlap"],
        ),
        // Camera names become directories: none may leave --out or be empty.
        (
            Box::new(|v| v["cameras"][1]["name"] = "../escaped".into()),
            vec!["camera 1", "name", "'/'", "../escaped"],
        ),
        (
            Box::new(|v| v["cameras"][0]["name"] = "".into()),
            vec!["camera 0", "name", "non-empty"],
        ),
        (
            Box::new(|v| v["cameras"][2]["name"] = "rig.json".into()),
            vec!["camera 2", "name", "rigtrace's own files"],
        ),
        // Sizes are refused before anything is allocated (62.5 GB here).
        (
            Box::new(|v| v["cameras"][0]["image_size"] = serde_json::json!([2000000, 2000000])),
            vec!["camera 0", "image_size", "at most 268435456 pixels"],
        ),
    ];
    for (k, (mutate, needles)) in cases.iter().enumerate() {
        let mut v = good.clone();
        mutate(&mut v);
        let rig = dir.join(format!("rig{k}.json"));
        std::fs::write(&rig, serde_json::to_string(&v).unwrap()).unwrap();
        let out = dir.join(format!("out{k}"));
        let err = stderr_of(&[
            "capture",
            "--scene",
            &data("box_room.toml"),
            "--rig",
            rig.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            err.contains(rig.to_str().unwrap()),
            "case {k}: error does not name the file: {err}"
        );
        for n in needles {
            assert!(err.contains(n), "case {k}: error lacks {n:?}: {err}");
        }
        assert!(
            !out.exists(),
            "case {k}: a failed run wrote {}",
            out.display()
        );
    }
}

#[test]
fn bad_scene_files_name_the_problem() {
    let dir = temp_dir("badscene");
    let cases = [
        (
            "[[object]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1.0\ncolour = [1, 0, 0]\n",
            vec!["colour"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"cone\"\n",
            vec!["object 0", "shape", "cone"],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"diffuse\"\nstrength = -7.0\n",
            vec!["material 0", "strength", "only an \"emissive\" material"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"box\"\nsize = [1.0, 2.0]\n",
            vec!["size", "3 positive numbers"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"mesh\"\nfile = \"missing.obj\"\n",
            vec!["file", "missing.obj"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1.0\nmaterial = \"nope\"\n",
            vec!["material", "nope"],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"emissive\"\n",
            vec!["emission", "missing"],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"metal\"\n",
            vec![
                "material 0",
                "type",
                "\"emissive\" or \"unlit\"",
                "\"metal\"",
            ],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"unlit\"\nnormal_map = \"n.png\"\n",
            vec!["material 0", "normal_map", "reflects no light"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1.0\nsegments = 100000000\n",
            vec!["object 0", "segments", "8 to 4096", "100000000"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1.0\nanimation_loop = true\n",
            vec!["object 0", "`animation_loop`", "a sphere takes no"],
        ),
        // [environment] and [[light]]: the line and the key of a bad value, the light's index
        // for a missing field (they were lost to serde's buffering of tagged enums).
        (
            "[environment]\ntype = \"sky\"\nzenith = [1, 1, 1]\nhorizon = [1, 1, 1]\nground = \"brown\"\n",
            vec!["line 5", "ground = \"brown\"", "array"],
        ),
        (
            "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\nintensity = [1, 1, 1]\n\n[[light]]\ntype = \"point\"\nintensity = [1, 1, 1]\n",
            vec!["light 1", "position", "missing"],
        ),
        (
            "[[light]]\ntype = \"directional\"\ndirection = [0, 1, 0]\nirradiance = [1, 1, 1]\nposition = [0, 0, 0]\n",
            vec!["light 0", "position", "a directional light takes no"],
        ),
        (
            "[[light]]\ntype = \"spot\"\nposition = [0, 0, 0]\nintensity = [1, 1, 1]\ndirection = [0, 0, 1]\n",
            vec!["light 0", "outer_cone_deg", "missing: a spot light needs"],
        ),
        (
            "[[light]]\ntype = \"spot\"\nposition = [0, 0, 0]\nintensity = [1, 1, 1]\ndirection = [0, 0, 1]\nouter_cone_deg = 30\ninner_cone_deg = 31\n",
            vec![
                "light 0",
                "inner_cone_deg",
                "[0, outer_cone_deg = 30]",
                "31",
            ],
        ),
        (
            "[[light]]\ntype = \"spot\"\nposition = [0, 0, 0]\nintensity = [1, 1, 1]\ndirection = [0, 0, 1]\nouter_cone_deg = 100\n",
            vec!["light 0", "outer_cone_deg", "(0, 90]", "100"],
        ),
        (
            "[[light]]\ntype = \"spot\"\nposition = [0, 0, 0]\nintensity = [1, 1, 1]\ndirection = [0, 0, 0]\nouter_cone_deg = 30\n",
            vec!["light 0", "direction", "non-zero"],
        ),
        (
            "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\nintensity = [1, 1, 1]\nouter_cone_deg = 30\n",
            vec!["light 0", "outer_cone_deg", "a point light takes no"],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"diffuse\"\ntexture = \"notimage.png\"\n",
            vec![
                "material 0",
                "texture",
                "could not be read as a PNG or JPEG image",
            ],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"diffuse\"\nnormal_map = \"notimage.png\"\n",
            vec![
                "material 0",
                "normal_map",
                "could not be read as a PNG or JPEG image",
            ],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"diffuse\"\nnormal_scale = 2.0\n",
            vec![
                "material 0",
                "normal_scale",
                "only a material with a `normal_map`",
            ],
        ),
        (
            "[environment]\ntype = \"map\"\npath = \"missing.exr\"\nintensity = -1.0\n",
            vec!["[environment]", "intensity", "non-negative", "-1"],
        ),
        // The field at fault, not its neighbour's.
        (
            "[[material]]\nname = \"m\"\ntype = \"diffuse\"\nspecular = 0.5\n",
            vec![
                "material 0",
                "field `specular`",
                "only a \"glossy\" material",
            ],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"diffuse\"\nchecker = { color2 = [0, 0, 0], scale = 1.0 }\nnoise = { color2 = [0, 0, 0], scale = 1.0 }\n",
            vec!["material 0", "field `noise`", "at most one of"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1.0\nscale = [1.0, 2.0]\n",
            vec!["object 0", "field `scale`", "a number or [sx, sy, sz]"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"mesh\"\nfile = \"chair.fbx\"\n",
            vec![
                "object 0",
                "field `file`",
                "chair.fbx",
                "expected an .obj, .gltf or .glb",
            ],
        ),
        // Sizes whose triangles overflow f32: at 1e20 their normals were NaN and their area
        // infinite; at 1e11 their squared area overflows, and the normal came out zero.
        (
            "[[object]]\nname = \"a\"\nshape = \"plane\"\nsize = [1e20, 1e20]\n",
            vec!["object 0", "field `size`", "a vertex lands at", "1e9 m"],
        ),
        (
            "[[object]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1e11\n",
            vec!["object 0", "field `radius`", "a vertex lands at", "1e9 m"],
        ),
        // Keyframes beyond the same bound (a rig at 1e300 m saw only NaN).
        (
            "[[object]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1.0\nkeyframes = [{ time = 0.0 }, { time = 1.0, position = [0, 0, 3e38] }]\n",
            vec![
                "object 0 (\"a\") keyframe 1",
                "field `position`",
                "within 1e9 m",
                "3e38",
            ],
        ),
        (
            "[rig]\nkeyframes = [{ time = 0.0 }, { time = 1.0, position = [-1e300, 0, 0] }]\n",
            vec![
                "rig keyframe 1",
                "field `position`",
                "within 1e9 m",
                "-1e300",
            ],
        ),
    ];
    std::fs::write(dir.join("notimage.png"), "not a PNG").unwrap();
    for (k, (text, needles)) in cases.iter().enumerate() {
        let scene = dir.join(format!("s{k}.toml"));
        std::fs::write(&scene, text).unwrap();
        let out = dir.join(format!("out{k}"));
        let err = capture_error(&scene, &out);
        assert!(
            err.contains(&format!("s{k}.toml")),
            "case {k}: error does not name the file: {err}"
        );
        for n in needles {
            assert!(err.contains(n), "case {k}: error lacks {n:?}: {err}");
        }
        assert!(!out.exists(), "case {k}: a failed run wrote output");
    }
    // Flags of `rigtrace capture`: an unknown rig lists the known ones, an unknown camera
    // the rig's, and a camera named twice is refused.
    for (flag, value, needles) in [
        (
            "--rig",
            "nonexistent-rig",
            vec!["odyssey", "nonexistent-rig"],
        ),
        ("--cameras", "cam99", vec!["cam99", "cam00"]),
        (
            "--cameras",
            "cam00,cam01,cam00",
            vec!["\"cam00\" is named twice"],
        ),
        (
            "--frames",
            "0..4000000000",
            vec!["4000000001 frames", "at most 1000000"],
        ),
    ] {
        let out = dir.join("x");
        let err = stderr_of(&["capture", flag, value, "--out", out.to_str().unwrap()]);
        for n in needles {
            assert!(err.contains(n), "{flag} {value}: error lacks {n:?}: {err}");
        }
    }
    // --out is a file, or below one.
    let file = dir.join("a-file");
    std::fs::write(&file, "keep").unwrap();
    for out in [file.clone(), file.join("sub")] {
        let err = stderr_of(&["ods", "--width", "16", "--out", out.to_str().unwrap()]);
        assert!(
            err.contains(&format!("{}: expected a directory", file.display())),
            "{err}"
        );
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    // Meshes: one without a face of non-zero area, and a glTF whose buffer is missing.
    let faceless = dir.join("faceless.obj");
    std::fs::write(&faceless, "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n").unwrap();
    let gltf = dir.join("nobin.gltf");
    std::fs::write(
        &gltf,
        r#"{"asset": {"version": "2.0"}, "buffers": [{"uri": "gone.bin", "byteLength": 36}]}"#,
    )
    .unwrap();
    let badface = dir.join("badface.obj");
    std::fs::write(
        &badface,
        "v 0 0 0\nv 1 0 0\n# a comment\nv 0 1 0\nf 1 2 3\nf 1 2 7\n",
    )
    .unwrap();
    let nan_uv = dir.join("nanuv.obj");
    std::fs::write(
        &nan_uv,
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt nan 0\nf 1/1 2/2 3/1\n",
    )
    .unwrap();
    let untextured = dir.join("nouv.obj");
    std::fs::write(
        &untextured,
        "mtllib nouv.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl wood\nf 1 2 3\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("nouv.mtl"),
        "newmtl wood\nKd 1 1 1\nmap_Kd wood.png\n",
    )
    .unwrap();
    image::RgbImage::from_pixel(2, 2, image::Rgb([120, 80, 40]))
        .save(dir.join("wood.png"))
        .unwrap();
    let glb = dir.join("short.glb");
    std::fs::write(&glb, b"glTF\x02\x00\x00\x00\xff\x00\x00\x00").unwrap();
    for (mesh, needles) in [
        (&faceless, vec!["faceless.obj", "no triangles"]),
        (
            &untextured,
            vec!["nouv.obj", "'wood' has a texture", "no texture coordinates"],
        ),
        (
            &nan_uv,
            vec!["nanuv.obj", "texture coordinate 1", "non-finite", "NaN"],
        ),
        (
            &badface,
            vec!["badface.obj", "line 6", "out of bounds", "`f 1 2 7`"],
        ),
        (
            &glb,
            vec!["short.glb", "truncated GLB", "255 bytes", "has 12"],
        ),
        (&gltf, vec!["nobin.gltf", "\"gone.bin\"", "does not exist"]),
    ] {
        let err = stderr_of(&[
            "ods",
            "--scene",
            mesh.to_str().unwrap(),
            "--width",
            "16",
            "--out",
            dir.join("m").to_str().unwrap(),
        ]);
        for n in needles {
            assert!(err.contains(n), "error lacks {n:?}: {err}");
        }
    }
    for (flag, value, needle) in [
        ("--width", "1000000", "2 to 16384"),
        ("--scene", "room:100000000000", "1 to 20000000"),
    ] {
        let err = stderr_of(&["ods", flag, value, "--out", dir.join("z").to_str().unwrap()]);
        assert!(err.contains(flag) && err.contains(needle), "{err}");
    }
}

/// A quad in a y-up asset: above the origin (y in [0, 1]) at z = -2. After the y-up -> y-down
/// rotation of spec section 1 it lies at world z = +2 and y in [-1, 0]: in front of an
/// unrotated camera at the origin, in the upper half of its image.
const QUAD: [[f32; 3]; 4] = [
    [-1.0, 0.0, -2.0],
    [1.0, 0.0, -2.0],
    [1.0, 1.0, -2.0],
    [-1.0, 1.0, -2.0],
];

fn centre_camera_rig(dir: &std::path::Path) -> String {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("small_rig.json")).unwrap()).unwrap();
    let cam = &mut v["cameras"][2];
    cam["position"] = serde_json::json!([0.0, 0.0, 0.0]);
    cam["orientation"] = serde_json::json!([0.0, 0.0, 0.0]);
    let cams = vec![cam.clone()];
    v["cameras"] = serde_json::Value::Array(cams);
    let p = dir.join("centre.json");
    std::fs::write(&p, v.to_string()).unwrap();
    p.to_str().unwrap().to_owned()
}

/// `rigtrace capture` of `scene` with `rig` into `out`, with `extra` arguments.
fn capture_with(
    scene: &std::path::Path,
    rig: &str,
    out: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "capture",
        "--scene",
        scene.to_str().unwrap(),
        "--rig",
        rig,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    rigtrace_ok(&args)
}

fn check_quad_render(out: &std::path::Path, expect_red: bool) {
    let exr = Exr::read(&out.join("persp").join("000000.exr"));
    let (w, h) = (exr.width, exr.height);
    // Upper half: the quad, at camera z = 2; lower half: nothing (the sky).
    let (ci, cj) = (w / 2, h / 4);
    assert!(
        (exr.at("Z", ci, cj) - 2.0).abs() < 1e-4,
        "Z {}",
        exr.at("Z", ci, cj)
    );
    assert_eq!(exr.at("objectId", ci, cj), 1.0);
    assert_eq!(
        exr.at("objectId", ci, 3 * h / 4),
        0.0,
        "the quad is mirrored into the lower half"
    );
    assert_eq!(exr.at("distance", ci, 3 * h / 4), f64::INFINITY);
    let (r, g) = (exr.at("R", ci, cj), exr.at("G", ci, cj));
    assert!(r > 0.0, "the quad is lit");
    if expect_red {
        assert!(r > 3.0 * g, "MTL/base colour red expected, got r={r} g={g}");
    }
}

#[test]
fn a_mesh_with_a_nan_vertex_is_refused_by_name() {
    let dir = temp_dir("nanobj");
    let obj = dir.join("bad.obj");
    std::fs::write(&obj, "o wedge\nv 0 0 0\nv 1 0 0\nv 0 nan 1\nf 1 2 3\n").unwrap();
    let out = dir.join("out");
    let err = capture_error(&obj, &out);
    for needle in ["bad.obj", "wedge", "vertex 2", "non-finite"] {
        assert!(err.contains(needle), "{needle:?} missing from: {err}");
    }
    assert!(!out.exists(), "nothing may be written");
}

#[test]
fn bare_obj_renders_with_its_mtl_and_the_default_lighting() {
    let dir = temp_dir("obj");
    let mut obj = String::from("mtllib quad.mtl\no quad\n");
    for p in QUAD {
        obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    obj += "vn 0 0 1\nusemtl red\nf 1//1 2//1 3//1 4//1\n";
    std::fs::write(dir.join("quad.obj"), obj).unwrap();
    std::fs::write(dir.join("quad.mtl"), "newmtl red\nKd 0.8 0.1 0.05\n").unwrap();
    let rig = centre_camera_rig(&dir);
    let out = dir.join("out");
    capture_with(&dir.join("quad.obj"), &rig, &out, &["--spp", "2"]);
    check_quad_render(&out, true);
}

fn base64(bytes: &[u8]) -> String {
    const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[test]
fn bare_gltf_renders_with_node_transforms_and_base_colour() {
    let dir = temp_dir("gltf");
    // The quad's vertices, shifted by -1 in z; a node translation of +1 z puts it back.
    let mut buf = Vec::new();
    for p in QUAD {
        for (k, c) in p.iter().enumerate() {
            buf.extend_from_slice(&(if k == 2 { c - 1.0 } else { *c }).to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        buf.extend_from_slice(&i.to_le_bytes());
    }
    let gltf = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"children": [1], "translation": [0.0, 0.0, 0.5]}, {"mesh": 0, "translation": [0.0, 0.0, 0.5]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.1, 0.05, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "buffers": [{"byteLength": buf.len(), "uri": format!("data:application/octet-stream;base64,{}", base64(&buf))}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-1.0, 0.0, -3.0], "max": [1.0, 1.0, -3.0]},
            {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    std::fs::write(dir.join("quad.gltf"), gltf.to_string()).unwrap();
    let rig = centre_camera_rig(&dir);
    let out = dir.join("out");
    capture_with(&dir.join("quad.gltf"), &rig, &out, &["--spp", "2"]);
    check_quad_render(&out, true);
}

/// A GLB of the quad (its vertices shifted by -1 in z, put back by its node's translation):
/// positions as floats, or as shorts (KHR_mesh_quantization, required) in millimetres
/// that a child node's scale of 0.001 dequantizes, as gltfpack writes them.
fn quad_glb(quantized: bool) -> Vec<u8> {
    let mut bin = Vec::new();
    for p in QUAD {
        for (k, c) in p.iter().enumerate() {
            let c = if k == 2 { c - 1.0 } else { *c };
            if quantized {
                bin.extend_from_slice(&((c * 1000.0).round() as i16).to_le_bytes());
            } else {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        if quantized {
            bin.extend_from_slice(&[0, 0]); // to the 8-byte stride
        }
    }
    let positions = bin.len();
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let (ty, stride, min, max, scale) = if quantized {
        (5122, 8, [-1000, 0, -3000], [1000, 1000, -3000], 0.001)
    } else {
        (5126, 12, [-1, 0, -3], [1, 1, -3], 1.0)
    };
    let mut json = serde_json::json!({
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0]}],
        "nodes": [{"children": [1], "translation": [0.0, 0.0, 1.0]}, {"mesh": 0, "scale": [scale, scale, scale]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.1, 0.05, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": positions, "byteStride": stride},
            {"buffer": 0, "byteOffset": positions, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": ty, "count": 4, "type": "VEC3", "min": min, "max": max},
            {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    if quantized {
        json["extensionsUsed"] = serde_json::json!(["KHR_mesh_quantization"]);
        json["extensionsRequired"] = serde_json::json!(["KHR_mesh_quantization"]);
    } else {
        json["extensionsUsed"] = serde_json::json!(["KHR_materials_clearcoat"]);
    }
    let mut text = json.to_string().into_bytes();
    while text.len() % 4 != 0 {
        text.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let mut glb = b"glTF".to_vec();
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&((12 + 8 + text.len() + 8 + bin.len()) as u32).to_le_bytes());
    glb.extend_from_slice(&(text.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&text);
    glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"BIN\0");
    glb.extend_from_slice(&bin);
    glb
}

/// A GLB whose positions are quantized shorts renders as its float twin does: every pixel's
/// distance within 1e-5 (but at the quad's edges, where a pixel may fall either side). The
/// twin uses an extension that rigtrace does not read, which is noted.
#[test]
fn a_quantized_glb_renders_as_its_float_twin() {
    let dir = temp_dir("quantized");
    let rig = centre_camera_rig(&dir);
    let render = |quantized: bool| {
        let name = if quantized { "quantized" } else { "float" };
        let glb = dir.join(format!("{name}.glb"));
        std::fs::write(&glb, quad_glb(quantized)).unwrap();
        let out = dir.join(name);
        let o = capture_with(&glb, &rig, &out, &["--spp", "1"]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        let noted = stderr.lines().any(|l| {
            l.starts_with("note: ")
                && l.contains("float.glb")
                && l.contains("KHR_materials_clearcoat")
        });
        assert_eq!(noted, !quantized, "{stderr}");
        check_quad_render(&out, true);
        Exr::read(&out.join("persp").join("000000.exr"))
    };
    let (float, quantized) = (render(false), render(true));
    let (a, b) = (float.channel("distance"), quantized.channel("distance"));
    let differ = a
        .iter()
        .zip(b)
        .filter(|(a, b)| !(a == b || (*a - *b).abs() < 1e-5))
        .count();
    let hits = a.iter().filter(|d| d.is_finite()).count();
    assert!(hits > a.len() / 4, "the quad fills the upper half: {hits}");
    assert!(differ <= float.width * 2, "{differ} pixels differ");
}

/// An unlit box in front of the camera reads its colour exactly, whatever the scene's sun
/// and sky would make of a lit one (checked against the same box diffuse).
#[test]
fn an_unlit_scene_material_shows_its_colour() {
    let dir = temp_dir("unlit");
    let rig = centre_camera_rig(&dir);
    let render = |kind: &str| {
        let toml = format!(
            "[environment]\ntype = \"constant\"\ncolor = [0.5, 0.5, 0.5]\n\n\
             [[light]]\ntype = \"directional\"\ndirection = [0, 0, 1]\nirradiance = [3, 3, 3]\n\n\
             [[material]]\nname = \"plate\"\ntype = \"{kind}\"\ncolor = [0.25, 0.5, 0.75]\n\n\
             [[object]]\nname = \"box\"\nshape = \"box\"\nsize = [4.0, 4.0, 0.1]\n\
             position = [0.0, 0.0, 2.0]\nmaterial = \"plate\"\n"
        );
        let scene = dir.join(format!("{kind}.toml"));
        std::fs::write(&scene, toml).unwrap();
        let out = dir.join(kind);
        capture_with(&scene, &rig, &out, &["--spp", "2", "--bounces", "2"]);
        let exr = Exr::read(&out.join("persp").join("000000.exr"));
        let (i, j) = (exr.width / 2, exr.height / 2);
        assert!(
            (exr.at("Z", i, j) - 1.95).abs() < 1e-4,
            "Z {}",
            exr.at("Z", i, j)
        );
        ["R", "G", "B"].map(|c| exr.at(c, i, j))
    };
    assert_eq!(render("unlit"), [0.25, 0.5, 0.75]);
    let lit = render("diffuse");
    assert!(
        lit.iter()
            .zip([0.25, 0.5, 0.75])
            .all(|(l, u)| (l - u).abs() > 0.05),
        "{lit:?}"
    );
}

#[test]
fn default_scene_and_rig_render() {
    let out = temp_dir("default");
    let o = rigtrace_ok(&[
        "capture",
        "--out",
        out.to_str().unwrap(),
        "--cameras",
        "cam03",
        "--spp",
        "1",
        "--bounces",
        "0",
    ]);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(msg.contains("rays/s"), "no summary line: {msg}");
    let exr = Exr::read(&out.join("cam03").join("000000.exr"));
    assert_eq!((exr.width, exr.height), (1920, 1440));
    // Inside the closed room every valid pixel hits something within 10 m.
    let d = exr.channel("distance");
    let valid = exr.channel("valid");
    let hits = d
        .iter()
        .zip(valid)
        .filter(|(d, v)| **v == 1.0 && d.is_finite() && **d < 10.0)
        .count();
    let n_valid = valid.iter().filter(|v| **v == 1.0).count();
    assert!(n_valid > 1920 * 1440 * 9 / 10);
    assert_eq!(hits, n_valid);
}

/// `rigtrace bench --json` of the box room with the small rig at eye width `width`, one
/// repetition: its JSON.
fn bench_box_room(width: u32) -> serde_json::Value {
    let o = rigtrace_ok(&[
        "bench",
        "--scene",
        &data("box_room.toml"),
        "--rig",
        &data("small_rig.json"),
        "--width",
        &width.to_string(),
        "--repeat",
        "1",
        "--json",
    ]);
    serde_json::from_slice(&o.stdout).expect("bench --json prints JSON")
}

#[test]
fn bench_reports_every_figure_as_json() {
    let v = bench_box_room(64);
    let cases = v["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 3, "mono, ods and fisheye cases");
    for c in cases {
        assert_eq!(c["triangles"], 12);
        for key in [
            "bvh_build_ms",
            "bvh_bytes_per_triangle",
            "primary_mrays_per_s_best",
            "bounce_mrays_per_s_best",
            "shadow_mrays_per_s_best",
            "render_seconds",
            "render_mrays_per_s",
        ] {
            assert!(
                c[key].as_f64().is_some_and(|x| x > 0.0),
                "{key} missing in {c}"
            );
        }
        // The build's steps, each timed, within the whole build's time.
        let steps = ["binary_tree", "reinsertion", "collapse", "triangles"]
            .map(|k| c["bvh_build_phases_ms"][k].as_f64());
        assert!(steps.iter().all(|s| s.is_some_and(|x| x > 0.0)), "{c}");
        let sum: f64 = steps.iter().flatten().sum();
        assert!(sum <= c["bvh_build_ms"].as_f64().unwrap(), "{c}");
    }
    // mono 64x32, ods 64x64, and the rig's three cameras (160x120, 160x120, 128x96).
    assert_eq!(cases[0]["primary_rays"], 64 * 32);
    assert_eq!(cases[1]["primary_rays"], 64 * 64);
    assert!(cases[2]["primary_rays"].as_u64().unwrap() <= 160 * 120 * 2 + 128 * 96);
    // Few pixels: a bounce ray from the first hit of every pixel centre (the box room is
    // closed, so every centre ray of the panoramas hits).
    assert_eq!(cases[0]["bounce_rays"], 64 * 32);
    for c in cases {
        let (b, s) = (
            c["bounce_rays"].as_u64().unwrap(),
            c["shadow_rays"].as_u64().unwrap(),
        );
        assert!(s > 0 && s <= b, "{s} shadow rays for {b} bounces");
    }
}

/// Each case's peak memory is its own: the small rig's three small cameras come after an ODS
/// frame of 1024 x 1024 (a film of 1 M pixels, tens of MB) and must peak well below it, which a
/// peak carried over from the earlier case would not.
#[cfg(target_os = "linux")]
#[test]
fn bench_measures_each_cases_peak_memory_apart() {
    let v = bench_box_room(1024);
    let cases = v["cases"].as_array().unwrap();
    if cases[0]["peak_rss_bytes"].is_null() {
        eprintln!("skipped: this kernel does not let a process reset its peak memory");
        return;
    }
    let peak = |c: &serde_json::Value, key: &str| {
        c[key]
            .as_u64()
            .unwrap_or_else(|| panic!("{key} missing in {c}"))
    };
    let [mono, ods, fisheye] = [0, 1, 2].map(|i| peak(&cases[i], "peak_rss_bytes"));
    let build = peak(&cases[0], "scene_and_bvh_build_peak_rss_bytes");
    // The ODS film alone: 1 M pixels of colour (3 x f32) at the least.
    assert!(ods > fisheye + 12_000_000, "ods {ods}, fisheye {fisheye}");
    assert!(ods > mono, "ods {ods}, mono {mono} (half the pixels)");
    let all = peak(&v, "peak_rss_bytes");
    assert!([mono, ods, fisheye, build].iter().all(|&p| p <= all), "{v}");
}

/// `rigtrace ods` of the box room with the small test rig into `out`, plus `extra`; its
/// output, whatever the exit status.
fn box_room_ods(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let (scene, rig) = (data("box_room.toml"), data("small_rig.json"));
    let mut args = vec![
        "ods",
        "--scene",
        &scene,
        "--rig",
        &rig,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    rigtrace(&args)
}

/// A run that fails after writing some of its files replaces none of the old ones: the
/// outputs of one frame (and the metadata) are renamed into place together, after all of
/// them are written. Here the second run's depth PNG cannot replace a directory.
#[test]
fn a_failed_run_keeps_the_old_outputs_whole() {
    let dir = temp_dir("keep-old");
    let out = dir.join("out");
    let run = |width: &str| box_room_ods(&out, &["--width", width, "--spp", "1", "--bounces", "0"]);
    assert!(run("16").status.success());
    let read = |name: &str| std::fs::read(out.join(name)).unwrap();
    let kept = ["rig.json", "truth.json", "color_000000.png", "000000.exr"];
    let before: Vec<Vec<u8>> = kept.iter().map(|n| read(n)).collect();
    let depth = out.join("depth_000000.png");
    std::fs::remove_file(&depth).unwrap();
    std::fs::create_dir(&depth).unwrap();
    std::fs::write(depth.join("occupant"), "x").unwrap();
    let o = run("32");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the second run should fail");
    assert!(
        err.contains("depth_000000.png")
            && err.contains("none of the files written with it was put in place"),
        "{err}"
    );
    for (name, old) in kept.iter().zip(&before) {
        assert!(read(name) == *old, "{name} was replaced by the failed run");
    }
    let left: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

/// A multi-frame run that fails in its second frame leaves truth.json and trajectory.json
/// describing what it put in place: its first frame, with its settings.
#[test]
fn a_failed_run_lists_only_the_frames_it_put_in_place() {
    let dir = temp_dir("frames-done");
    let out = dir.join("out");
    let run = |spp: &str| {
        let extra = [
            "--width",
            "16",
            "--spp",
            spp,
            "--bounces",
            "0",
            "--frames",
            "0..2",
        ];
        box_room_ods(&out, &extra)
    };
    let json = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(name)).unwrap()).unwrap()
    };
    let frames_of = |v: &serde_json::Value| v.as_array().unwrap().len();
    assert!(run("1").status.success());
    assert_eq!(
        json("truth.json")["render"]["frames"],
        serde_json::json!([0, 1, 2])
    );
    assert_eq!(frames_of(&json("trajectory.json")["frames"]), 3);
    // Frame 1's depth cannot be put in place.
    let depth = out.join("depth_000001.png");
    std::fs::remove_file(&depth).unwrap();
    std::fs::create_dir(&depth).unwrap();
    std::fs::write(depth.join("occupant"), "x").unwrap();
    assert!(!run("2").status.success(), "the second run should fail");
    let truth = json("truth.json");
    assert_eq!(truth["render"]["frames"], serde_json::json!([0]));
    assert_eq!(truth["render"]["spp"], 2);
    let trajectory = json("trajectory.json");
    assert_eq!(frames_of(&trajectory["frames"]), 1);
    assert_eq!(trajectory["frames"][0]["frame"], 0);
}
