//! Shading against analytic answers: a Lambertian plane under a sun and a point light, the
//! furnace (a closed emissive box), an environment map's orientation and image textures.

use crate::common::{Exr, SpecCamera, data, render_scene, temp_dir};

/// A rig of the test rig's perspective camera at the origin, looking along `theta` (radians
/// about the vertical axis, 0 = +z, pi/2 = +x, as the panorama's theta).
fn centre_rig(dir: &std::path::Path, theta: f64) -> String {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("small_rig.json")).unwrap()).unwrap();
    let mut cam = v["cameras"][2].clone();
    cam["position"] = serde_json::json!([0.0, 0.0, 0.0]);
    cam["orientation"] = serde_json::json!([0.0, -theta, 0.0]);
    v["cameras"] = serde_json::Value::Array(vec![cam]);
    let p = dir.join("rig.json");
    std::fs::write(&p, v.to_string()).unwrap();
    p.to_str().unwrap().to_owned()
}

fn render(dir: &std::path::Path, scene_text: &str, theta: f64, extra: &[&str]) -> Exr {
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, scene_text).unwrap();
    let rig = centre_rig(dir, theta);
    let out = dir.join("out");
    render_scene("capture", scene.to_str().unwrap(), &rig, &out, extra);
    Exr::read(&out.join("persp").join("000000.exr"))
}

const WALL: &str = r#"
[[material]]
name = "grey"
type = "diffuse"
color = [0.5, 0.25, 0.125]

[[object]]
name = "wall"
shape = "plane"
size = [20.0, 20.0]
position = [0.0, 0.0, 2.0]
rotation_deg = [-90.0, 0.0, 0.0]
material = "grey"
"#;

#[test]
fn lambertian_plane_under_a_sun_has_radiance_albedo_times_irradiance_over_pi() {
    let dir = temp_dir("sun");
    let pi = std::f64::consts::PI;
    // Irradiance pi at normal incidence: radiance = albedo exactly.
    let text = format!(
        "{WALL}\n[[light]]\ntype = \"directional\"\ndirection = [0.0, 0.0, 1.0]\nirradiance = [{pi}, {pi}, {pi}]\n"
    );
    let exr = render(&dir, &text, 0.0, &["--spp", "4", "--bounces", "0"]);
    for (i, j) in [(10, 10), (64, 48), (120, 90)] {
        for (c, albedo) in [("R", 0.5), ("G", 0.25), ("B", 0.125)] {
            let v = exr.at(c, i, j);
            assert!(
                (v - albedo).abs() < 1e-5,
                "{c} at ({i},{j}) = {v}, expected {albedo}"
            );
        }
    }
}

/// Renders [`WALL`] lit by `light`, a `[[light]]` section for a light 1 m in front of the
/// wall (z = 1) on the camera's axis, of intensity 4 W/sr, and checks every pixel
/// against albedo / pi * 4 * falloff(cos) * cos / d^2: the wall point at distance d from the
/// light, whose rays meet the wall and leave the axis at the same angle (cosine cos).
/// `falloff` gives the share of the light's intensity along a cosine and the relative
/// tolerance there, or `None` to skip pixels too near a spot light's edge for one point to
/// stand for the pixel. Returns how many pixels had each of no light, part and all of it.
fn check_light_on_wall(
    name: &str,
    light: &str,
    spp: &str,
    falloff: impl Fn(f64) -> Option<(f64, f64)>,
) -> [usize; 3] {
    let dir = temp_dir(name);
    let text = format!("{WALL}\n[[light]]\n{light}\n");
    let exr = render(&dir, &text, 0.0, &["--spp", spp, "--bounces", "0"]);
    let mut checked = [0; 3];
    for j in 0..exr.height {
        for i in 0..exr.width {
            // The surface point from the truth passes (point-sampled at the pixel centre).
            let d = exr.at("distance", i, j);
            let z = exr.at("Z", i, j);
            if !d.is_finite() {
                continue;
            }
            // Camera at the origin looking down +z: the point is z = 2 on the wall.
            let s = d / z; // 1 / cos of the ray angle
            let r2 = (2.0 * s).powi(2) - 4.0; // x^2 + y^2 on the wall
            let dist2 = r2 + 1.0;
            let cos = 1.0 / dist2.sqrt();
            let Some((share, tolerance)) = falloff(cos) else {
                continue;
            };
            let expected = 0.5 / std::f64::consts::PI * 4.0 * share * cos / dist2;
            let v = exr.at("R", i, j);
            assert!(
                (v - expected).abs() <= tolerance * expected,
                "{name} ({i},{j}): {v} vs {expected}"
            );
            checked[if share == 0.0 {
                0
            } else if share < 1.0 {
                1
            } else {
                2
            }] += 1;
        }
    }
    checked
}

#[test]
fn lambertian_plane_under_a_point_light_falls_off_with_cosine_over_distance_squared() {
    let light = "type = \"point\"\nposition = [0.0, 0.0, 1.0]\nintensity = [4.0, 4.0, 4.0]";
    // 64 jittered rays average the falloff over the pixel to well under 1 %.
    let n = check_light_on_wall("point", light, "64", |_| Some((1.0, 0.01)));
    assert!(n[2] > 5000, "{n:?}");
}

/// A spot light (inner cone 20 degrees, outer 35) lights the wall as a point light inside
/// its inner cone, not at all outside its outer one, and between them by glTF's smooth edge:
/// the square of where the cosine lies between the cones' cosines. Pixels up to about a
/// pixel (0.75 degrees from the light) from either cone are skipped: across a cone the kink
/// makes a pixel's mean differ from its centre's value. Inside the edge the light changes by
/// 15 to 35 % from pixel to pixel, so the 256 jittered rays' means are up to 2 % off (in
/// 1041 pixels) and the tolerance there is 3 %; a half-pixel shift of the cone would be off
/// by 7 % or more. Outside the outer cone the wall is exactly black.
#[test]
fn a_spot_light_lights_its_cone_with_the_gltf_smooth_edge() {
    let (ci, co) = (20f64.to_radians().cos(), 35f64.to_radians().cos());
    let light = "type = \"spot\"\nposition = [0.0, 0.0, 1.0]\ndirection = [0.0, 0.0, 1.0]\n\
                 intensity = [4.0, 4.0, 4.0]\nouter_cone_deg = 35.0\ninner_cone_deg = 20.0";
    let n = check_light_on_wall("spot", light, "256", |cos| {
        let t = (cos - co) / (ci - co);
        match t {
            ..-0.1 => Some((0.0, 0.0)),
            0.4..0.9 => Some((t * t, 0.03)),
            1.1.. => Some((1.0, 0.01)),
            _ => None,
        }
    });
    assert!(
        n.iter().all(|&k| k > 500),
        "{n:?} pixels dark, at the edge and lit"
    );
}

/// Irradiance factor (the configuration factor F, E = pi L F) of a rectangle parallel to a
/// surface at height `h`, spanning [x1, x2] x [y1, y2] relative to the foot of the point.
fn rectangle_factor(h: f64, [x1, x2, y1, y2]: [f64; 4]) -> f64 {
    // A rectangle with one corner above the point, sides x and y (signed).
    let corner = |x: f64, y: f64| {
        let (a, b) = (x.abs() / h, y.abs() / h);
        let f = (a / (1.0 + a * a).sqrt() * (b / (1.0 + a * a).sqrt()).atan()
            + b / (1.0 + b * b).sqrt() * (a / (1.0 + b * b).sqrt()).atan())
            / (2.0 * std::f64::consts::PI);
        f * x.signum() * y.signum()
    };
    corner(x2, y2) - corner(x1, y2) - corner(x2, y1) + corner(x1, y1)
}

#[test]
fn an_emissive_panel_close_to_a_wall_lights_it_by_its_configuration_factor() {
    let dir = temp_dir("panel");
    // A 0.5 m square panel of radiance 2, parallel to the wall and 0.5 m in front of it,
    // centred at (0.4, 0, 1.5). (Emitters closer than 2 m once shadowed themselves.)
    let text = format!(
        "{WALL}\n[[material]]\nname = \"panel\"\ntype = \"emissive\"\ncolor = [0.0, 0.0, 0.0]\nemission = [2.0, 2.0, 2.0]\n[[object]]\nname = \"panel\"\nshape = \"plane\"\nsize = [0.5, 0.5]\nposition = [0.4, 0.0, 1.5]\nrotation_deg = [-90.0, 0.0, 0.0]\nmaterial = \"panel\"\n"
    );
    let exr = render(&dir, &text, 0.0, &["--spp", "64", "--bounces", "0"]);
    let cam = &SpecCamera::all(&dir.join("rig.json"))[0];
    let (mut measured, mut expected, mut n) = (0.0, 0.0, 0);
    for j in 0..exr.height {
        for i in 0..exr.width {
            let (d, z) = (exr.at("distance", i, j), exr.at("Z", i, j));
            if !d.is_finite() || (z - 2.0).abs() > 1e-3 {
                continue; // the panel, or nothing
            }
            // The wall point: the pixel-centre ray (the spec's camera model) at z = 2.
            let ray = cam.direction(i as f64 + 0.5, j as f64 + 0.5).unwrap();
            let p = ray * (2.0 / ray.z);
            let p = (p.x, p.y);
            n += 1;
            measured += exr.at("R", i, j);
            let f = rectangle_factor(0.5, [0.15 - p.0, 0.65 - p.0, -0.25 - p.1, 0.25 - p.1]);
            expected += 0.5 * 2.0 * f;
        }
    }
    assert!(n > 5000, "{n} wall pixels");
    assert!(
        (measured / expected - 1.0).abs() < 0.01,
        "mean wall radiance {} vs the configuration factor's {}",
        measured / n as f64,
        expected / n as f64
    );
}

/// Writes `panel.gltf` (with `panel.bin`): a square in the x-y plane, x and y in
/// [-half, half], facing -z (towards a camera at the origin once placed at z > 0), of
/// `material`, whose texture 0 is `image` (a file in `dir`) with clamped edges, mapped with
/// u = (x + half) / (2 half) and v = (half - y) / (2 half).
fn write_panel(dir: &std::path::Path, half: f32, material: serde_json::Value, image: &str) {
    let corners = [[-half, -half], [half, -half], [half, half], [-half, half]];
    let mut bin: Vec<u8> = Vec::new();
    for c in corners {
        for v in [c[0], c[1], 0.0] {
            bin.extend(v.to_le_bytes());
        }
    }
    for c in corners {
        for v in [(c[0] + half) / (2.0 * half), (half - c[1]) / (2.0 * half)] {
            bin.extend(v.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend(i.to_le_bytes());
    }
    std::fs::write(dir.join("panel.bin"), &bin).unwrap();
    let uses_emissive_strength = material
        .to_string()
        .contains("KHR_materials_emissive_strength");
    let mut gltf = serde_json::json!({
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
        "materials": [material],
        "textures": [{"source": 0, "sampler": 0}],
        "samplers": [{"wrapS": 33071, "wrapT": 33071}],
        "images": [{"uri": image}],
        "buffers": [{"uri": "panel.bin", "byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 32},
            {"buffer": 0, "byteOffset": 80, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-half, -half, 0.0], "max": [half, half, 0.0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    if uses_emissive_strength {
        gltf["extensionsUsed"] = serde_json::json!(["KHR_materials_emissive_strength"]);
    }
    std::fs::write(dir.join("panel.gltf"), gltf.to_string()).unwrap();
}

/// The same panel from a glTF file whose emissive texture is white on its left half and
/// black on its right: the wall gets the configuration factor of the left half alone, and the
/// camera sees the panel's left half at radiance 2 and its right half black (before, glTF
/// emissive textures were ignored and the whole panel glowed).
#[test]
fn a_gltf_emissive_texture_lights_only_where_it_is_bright() {
    let dir = temp_dir("panel-texture");
    image::RgbImage::from_fn(64, 2, |x, _| image::Rgb([if x < 32 { 255 } else { 0 }; 3]))
        .save(dir.join("half.png"))
        .unwrap();
    let material = serde_json::json!({"pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 0.0, 1.0]}, "emissiveFactor": [1.0, 1.0, 1.0], "emissiveTexture": {"index": 0}, "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 2.0}}});
    write_panel(&dir, 0.25, material, "half.png");
    let text = format!(
        "{WALL}\n[[object]]\nname = \"panel\"\nshape = \"mesh\"\nfile = \"panel.gltf\"\ny_up = false\nposition = [0.4, 0.0, 1.5]\n"
    );
    let exr = render(&dir, &text, 0.0, &["--spp", "64", "--bounces", "0"]);
    let cam = &SpecCamera::all(&dir.join("rig.json"))[0];
    let (mut measured, mut expected, mut n) = (0.0, 0.0, 0);
    let (mut lit, mut dark) = (0, 0);
    for j in 0..exr.height {
        for i in 0..exr.width {
            let (d, z) = (exr.at("distance", i, j), exr.at("Z", i, j));
            let ray = cam.direction(i as f64 + 0.5, j as f64 + 0.5).unwrap();
            if (z - 1.5).abs() < 1e-3 {
                // The panel: away from its middle and edges, 2 on the left, 0 on the right.
                let x = ray.x * (1.5 / ray.z) - 0.4;
                let y = ray.y * (1.5 / ray.z);
                if x.abs() > 0.03 && x.abs() < 0.22 && y.abs() < 0.22 {
                    let want = if x < 0.0 { 2.0 } else { 0.0 };
                    assert!(
                        (exr.at("R", i, j) - want).abs() < 1e-4,
                        "panel at x {x}: {}",
                        exr.at("R", i, j)
                    );
                    *(if x < 0.0 { &mut lit } else { &mut dark }) += 1;
                }
                continue;
            }
            if !d.is_finite() || (z - 2.0).abs() > 1e-3 {
                continue;
            }
            let p = ray * (2.0 / ray.z);
            n += 1;
            measured += exr.at("R", i, j);
            // The left half, x in [0.15, 0.4].
            let f = rectangle_factor(0.5, [0.15 - p.x, 0.4 - p.x, -0.25 - p.y, 0.25 - p.y]);
            expected += 0.5 * 2.0 * f;
        }
    }
    assert!(
        n > 5000 && lit > 100 && dark > 100,
        "{n} wall, {lit} lit and {dark} dark panel pixels"
    );
    assert!(
        (measured / expected - 1.0).abs() < 0.01,
        "mean wall radiance {} vs the lit half's configuration factor's {}",
        measured / n as f64,
        expected / n as f64
    );
}

/// A glTF panel in front of the wall whose alpha MASK texture cuts away its left half
/// (alpha 0; the right half 1), under a sun slanting to -x (direction (-0.5, 0, 1)): the
/// camera sees the wall through the cut half (the truth's Z is the wall's), and on the wall
/// behind it the shadow of the opaque half alone, shifted 0.25 m to -x: black where that
/// shadow falls, lit as by the sun alone (albedo times the sun's cosine) where the cut
/// half's would. Before, alpha was ignored and the whole panel was opaque.
#[test]
fn an_alpha_mask_cuts_away_a_surface_for_every_ray() {
    let dir = temp_dir("cutout");
    image::RgbaImage::from_fn(64, 2, |x, _| {
        image::Rgba([255, 255, 255, if x < 32 { 0 } else { 255 }])
    })
    .save(dir.join("mask.png"))
    .unwrap();
    let material = serde_json::json!({"alphaMode": "MASK", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}});
    write_panel(&dir, 0.25, material, "mask.png");
    let pi = std::f64::consts::PI;
    let text = format!(
        "{WALL}\n[[object]]\nname = \"panel\"\nshape = \"mesh\"\nfile = \"panel.gltf\"\ny_up = false\nposition = [0.0, 0.0, 1.5]\n\n[[light]]\ntype = \"directional\"\ndirection = [-0.5, 0.0, 1.0]\nirradiance = [{pi}, {pi}, {pi}]\n"
    );
    let exr = render(&dir, &text, 0.0, &["--spp", "4", "--bounces", "0"]);
    let cam = &SpecCamera::all(&dir.join("rig.json"))[0];
    let lit = 0.5 / 1.25f64.sqrt();
    let (mut through, mut opaque, mut shadowed, mut sunny) = (0, 0, 0, 0);
    for j in 0..exr.height {
        for i in 0..exr.width {
            let ray = cam.direction(i as f64 + 0.5, j as f64 + 0.5).unwrap();
            // Where the pixel's ray crosses the panel's plane, and the wall's.
            let (px, py) = (ray.x * 1.5 / ray.z, ray.y * 1.5 / ray.z);
            let (wx, wy) = (ray.x * 2.0 / ray.z, ray.y * 2.0 / ray.z);
            let (z, r) = (exr.at("Z", i, j), exr.at("R", i, j));
            if py.abs() < 0.22 && (0.03..0.22).contains(&px.abs()) {
                if px < 0.0 {
                    assert!(
                        (z - 2.0).abs() < 1e-3,
                        "({i},{j}) through the cut half: Z {z}"
                    );
                    through += 1;
                } else {
                    assert!(
                        (z - 1.5).abs() < 1e-3,
                        "({i},{j}) on the opaque half: Z {z}"
                    );
                    opaque += 1;
                }
            }
            if (z - 2.0).abs() > 1e-3 || wy.abs() > 0.2 {
                continue;
            }
            if (-0.22..-0.03).contains(&wx) {
                assert_eq!(r, 0.0, "({i},{j}) in the opaque half's shadow at x {wx}");
                shadowed += 1;
            } else if (-0.47..-0.28).contains(&wx) {
                assert!(
                    (r - lit).abs() < 1e-4,
                    "({i},{j}) where the cut half's shadow would be: {r}, expected {lit}"
                );
                sunny += 1;
            }
        }
    }
    assert!(
        [through, opaque, shadowed, sunny].iter().all(|&n| n > 100),
        "{through} pixels through, {opaque} opaque, {shadowed} shadowed, {sunny} sunny"
    );
}

#[test]
fn furnace_box_sums_the_bounces() {
    // Inside a closed box whose walls emit 1 and reflect 0.5: with B bounces the radiance is
    // 1 + 0.5 + ... + 0.5^(B+1) (emission, then B + 1 orders of reflection).
    let dir = temp_dir("furnace");
    let text = r#"
[[material]]
name = "glow"
type = "emissive"
color = [0.5, 0.5, 0.5]
emission = [1.0, 1.0, 1.0]

[[object]]
name = "box"
shape = "box"
size = [4.0, 3.0, 5.0]
position = [0.3, -0.2, 0.4]
material = "glow"
"#;
    for (bounces, expected) in [("0", 1.5), ("2", 1.875)] {
        let exr = render(&dir, text, 0.7, &["--spp", "16", "--bounces", bounces]);
        let r = exr.channel("R");
        let mean = r.iter().sum::<f64>() / r.len() as f64;
        assert!(
            (mean - expected).abs() < 0.01 * expected,
            "bounces {bounces}: mean {mean}, expected {expected}"
        );
    }
}

/// A ball of radius 0.8 at z = 2 made of `material` (a `[[material]]` named "ball"), in a
/// uniform environment of radiance 0.5, seen by the centred camera at 64 spp and one bounce;
/// with, per pixel, the cosine between the ball's normal n there and the direction from its
/// point, 2 z + 0.8 n, to the camera (0 off the ball).
fn ball_in_uniform_light(name: &str, material: &str) -> (Exr, Vec<f64>) {
    let dir = temp_dir(name);
    let text = format!(
        "[environment]\ntype = \"constant\"\ncolor = [0.5, 0.5, 0.5]\n\n{material}\n[[object]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.8\nposition = [0.0, 0.0, 2.0]\nmaterial = \"ball\"\n"
    );
    let exr = render(&dir, &text, 0.0, &["--spp", "64", "--bounces", "1"]);
    let [nx, ny, nz] = ["N.X", "N.Y", "N.Z"].map(|c| exr.channel(c));
    let cos = (0..nx.len())
        .map(|k| {
            let n = glam::DVec3::new(nx[k], ny[k], nz[k]);
            let p = glam::DVec3::new(0.0, 0.0, 2.0) + 0.8 * n;
            if n == glam::DVec3::ZERO {
                0.0
            } else {
                n.dot(-p.normalize())
            }
        })
        .collect();
    (exr, cos)
}

/// A white glossy ball (base colour 1 under a coat) in a uniform environment reflects all the
/// light it gets, no more: with one bounce every pixel, the ball's rim included, has the
/// environment's radiance (a furnace test). Before the coat's energy coupling the ball's mean
/// came out 9 % dark: its base took a fixed 1 - f0 of the light, which left out what the coat
/// loses to its microfacets' shadowing.
#[test]
fn a_white_glossy_ball_in_a_uniform_environment_disappears() {
    let (exr, cos) = ball_in_uniform_light(
        "glossy-furnace",
        "[[material]]\nname = \"ball\"\ntype = \"glossy\"\ncolor = [1.0, 1.0, 1.0]\nroughness = 0.3\nspecular = 0.6\n",
    );
    let r = exr.channel("R");
    let mean = |keep: &dyn Fn(f64) -> bool| {
        let v: Vec<f64> = (0..r.len())
            .filter(|&k| keep(cos[k]))
            .map(|k| r[k])
            .collect();
        (v.len(), v.iter().sum::<f64>() / v.len() as f64)
    };
    // The ball's pixels, and among them the rim, seen at more than 70 degrees.
    for (name, keep, allowed) in [
        ("ball", &(|c: f64| c > 0.0) as &dyn Fn(f64) -> bool, 0.01),
        ("rim", &|c: f64| c > 0.0 && c < 0.34, 0.02),
    ] {
        let (n, m) = mean(keep);
        eprintln!("{name}: {n} pixels, mean radiance {m:.4}");
        assert!(n > 200, "{name}: {n} pixels");
        assert!(
            (m - 0.5).abs() < allowed * 0.5,
            "{name}: mean radiance {m} over {n} pixels, the environment's is 0.5"
        );
    }
}

/// A rough red metal ball (metallic 1, roughness 1: GGX alpha 1) in a uniform environment
/// L = 0.5 with one bounce: red reflects F0 = 1, which at alpha = 1 is the closed form
/// L 2 (1 - ln 2) / (1 + cos) at the angle cos between normal and view, and green (F0 = 0, no
/// diffuse base left) only Schlick's grazing term, on average under 0.02 L.
#[test]
fn a_rough_metal_ball_reflects_the_closed_form_albedo_in_its_colour() {
    let (exr, cos) = ball_in_uniform_light(
        "metal-ball",
        "[[material]]\nname = \"ball\"\ntype = \"glossy\"\ncolor = [1.0, 0.0, 0.0]\nroughness = 1.0\nspecular = 0.04\nmetallic = 1.0\n",
    );
    let [r, g] = ["R", "G"].map(|c| exr.channel(c));
    let k = 2.0 * (1.0 - std::f64::consts::LN_2);
    let (mut measured, mut expected, mut green, mut n) = (0.0, 0.0, 0.0, 0);
    // Away from the silhouette, where a pixel mixes angles.
    for i in (0..r.len()).filter(|&i| cos[i] >= 0.2) {
        n += 1;
        measured += r[i];
        expected += 0.5 * k / (1.0 + cos[i]);
        green += g[i];
    }
    assert!(n > 2000, "{n} pixels");
    assert!(green / (n as f64) < 0.01, "mean green {}", green / n as f64);
    assert!(
        (measured / expected - 1.0).abs() < 0.01,
        "mean red {} against the closed form's {}",
        measured / n as f64,
        expected / n as f64
    );
}

/// A white glTF panel whose `metallicRoughnessTexture` has four columns, in a uniform
/// environment L = 0.5 at one bounce, with factors roughness 1 and metallic 1:
/// - green and blue 1, a rough white metal (alpha 1, F0 = 1): the closed form
///   L 2 (1 - ln 2) / (1 + cos) at the angle cos between normal and view;
/// - green 1, blue 0, a rough white dielectric: all the light, L (the coat's energy coupling);
/// - green 0, blue 1, a smooth white metal (alpha at its least, 0.02): a mirror, L;
/// - green 0.5, blue 0, a white dielectric of alpha 0.25 (between the grid's rows): L.
///
/// Without the texture every column would be the first; with green and blue swapped the last
/// would be a half-metal mirror, 0.38 L.
#[test]
fn a_metallic_roughness_texture_sets_metal_and_roughness_per_texel() {
    let dir = temp_dir("mr-panel");
    let columns = [
        [255u8, 255, 255],
        [255, 255, 0],
        [255, 0, 255],
        [255, 128, 0],
    ];
    image::RgbImage::from_fn(128, 2, |x, _| image::Rgb(columns[x as usize / 32]))
        .save(dir.join("mr.png"))
        .unwrap();
    let material =
        serde_json::json!({"pbrMetallicRoughness": {"metallicRoughnessTexture": {"index": 0}}});
    write_panel(&dir, 0.6, material, "mr.png");
    let text = "[environment]\ntype = \"constant\"\ncolor = [0.5, 0.5, 0.5]\n\n[[object]]\nname = \"panel\"\nshape = \"mesh\"\nfile = \"panel.gltf\"\ny_up = false\nposition = [0.0, 0.0, 2.0]\n";
    let exr = render(&dir, text, 0.0, &["--spp", "64", "--bounces", "1"]);
    let cam = &SpecCamera::all(&dir.join("rig.json"))[0];
    let k = 2.0 * (1.0 - std::f64::consts::LN_2);
    // Per column: the measured and expected sums, and the pixel count.
    let mut sums = [[0.0f64; 2]; 4];
    let mut counts = [0usize; 4];
    for j in 0..exr.height {
        for i in 0..exr.width {
            let (d, z) = (exr.at("distance", i, j), exr.at("Z", i, j));
            if !d.is_finite() {
                continue;
            }
            let ray = cam.direction(i as f64 + 0.5, j as f64 + 0.5).unwrap();
            let (x, y) = (ray.x * (2.0 / ray.z), ray.y * (2.0 / ray.z));
            // u = (x + 0.6) / 1.2: columns 0.3 m wide from x = -0.6; away from their
            // edges and the panel's.
            let c = ((x + 0.6) / 0.3).floor() as usize;
            let inside = (x + 0.6) - 0.3 * c as f64;
            if c > 3 || !(0.03..0.27).contains(&inside) || y.abs() > 0.57 {
                continue;
            }
            let cos = z / d;
            let expected = if c == 0 { 0.5 * k / (1.0 + cos) } else { 0.5 };
            sums[c][0] += exr.at("R", i, j);
            sums[c][1] += expected;
            counts[c] += 1;
        }
    }
    for c in 0..4 {
        let [measured, expected] = sums[c].map(|v| v / counts[c] as f64);
        assert!(counts[c] > 300, "column {c}: {} pixels", counts[c]);
        assert!(
            (measured / expected - 1.0).abs() < 0.015,
            "column {c}: mean {measured}, expected {expected}"
        );
    }
}

#[test]
fn environment_map_is_in_the_panorama_convention() {
    // A 64 x 32 map: four columns bands in u (red, green, blue, white); the top half bright,
    // the bottom half a tenth as bright. theta = 2 pi u, theta = 0 looking down +z.
    let dir = temp_dir("envmap");
    let (w, h) = (64usize, 32usize);
    let colors = [
        [1.0f32, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 1.0],
    ];
    let px = |x: usize, y: usize| {
        let c = colors[x * 4 / w];
        let k = if y < h / 2 { 1.0 } else { 0.1 };
        c.map(|v| v * k)
    };
    exr::prelude::write_rgb_file(dir.join("env.exr"), w, h, |x, y| {
        let c = px(x, y);
        (c[0], c[1], c[2])
    })
    .unwrap();
    let text = "[environment]\ntype = \"map\"\npath = \"env.exr\"\n";
    // Look along u = 0.1875 (inside the red band) and u = 0.6875 (inside the blue band).
    for (theta, band) in [
        (0.1875 * std::f64::consts::TAU, 0usize),
        (0.6875 * std::f64::consts::TAU, 2),
    ] {
        let exr = render(&dir, text, theta, &["--spp", "1", "--bounces", "0"]);
        let (i, top, bottom) = (exr.width / 2, 5, exr.height - 5);
        let c = |j: usize| [exr.at("R", i, j), exr.at("G", i, j), exr.at("B", i, j)];
        let want = colors[band].map(|v| v as f64);
        for (j, k) in [(top, 1.0), (bottom, 0.1)] {
            let got = c(j);
            for ch in 0..3 {
                assert!(
                    (got[ch] - want[ch] * k).abs() < 1e-3,
                    "theta {theta}: row {j} {got:?}, expected {want:?} x {k}"
                );
            }
        }
    }
}

#[test]
fn obj_textures_are_looked_up_with_the_right_orientation() {
    // A 2 x 2 texture (top-left red, top-right green, bottom-left blue, bottom-right white) on
    // a y-up quad whose OBJ UVs have v up: the rendered quad shows red at its top left.
    let dir = temp_dir("texture");
    let tex = image::RgbImage::from_fn(2, 2, |x, y| match (x, y) {
        (0, 0) => image::Rgb([255, 0, 0]),
        (1, 0) => image::Rgb([0, 255, 0]),
        (0, 1) => image::Rgb([0, 0, 255]),
        _ => image::Rgb([255, 255, 255]),
    });
    tex.save(dir.join("tex.png")).unwrap();
    std::fs::write(dir.join("quad.mtl"), "newmtl t\nKd 1 1 1\nmap_Kd tex.png\n").unwrap();
    // In asset space (y up) the quad is at z = -2 facing +z, spanning x, y in [-1, 1].
    std::fs::write(
        dir.join("quad.obj"),
        "mtllib quad.mtl\nv -1 -1 -2\nv 1 -1 -2\nv 1 1 -2\nv -1 1 -2\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl t\nf 1/1 2/2 3/3 4/4\n",
    )
    .unwrap();
    let text = "[[object]]\nname = \"quad\"\nshape = \"mesh\"\nfile = \"quad.obj\"\n\n[environment]\ntype = \"constant\"\ncolor = [1.0, 1.0, 1.0]\n";
    let exr = render(&dir, text, 0.0, &["--spp", "4", "--bounces", "0"]);
    // Pixels a quarter in from each corner of the image look at the quad's quadrants.
    let (w, h) = (exr.width, exr.height);
    let c = |i: usize, j: usize| [exr.at("R", i, j), exr.at("G", i, j), exr.at("B", i, j)];
    let dominant = |p: [f64; 3]| {
        if p.iter().all(|&v| v > 0.3) {
            3
        } else {
            (0..3).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap()
        }
    };
    assert_eq!(
        dominant(c(w / 2 - 15, h / 2 - 15)),
        0,
        "top left should be red: {:?}",
        c(w / 2 - 15, h / 2 - 15)
    );
    assert_eq!(
        dominant(c(w / 2 + 15, h / 2 - 15)),
        1,
        "top right should be green"
    );
    assert_eq!(
        dominant(c(w / 2 - 15, h / 2 + 15)),
        2,
        "bottom left should be blue"
    );
    assert_eq!(
        dominant(c(w / 2 + 15, h / 2 + 15)),
        3,
        "bottom right should be white"
    );
}
