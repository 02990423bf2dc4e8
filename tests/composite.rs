//! `rigtrace composite`, closing the loop on synthetic data: a background render, a reference
//! render with one more object, and the object composited into the background using only the
//! background's colour and depth PNGs.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::common::{Exr, SpecOds, TempDir, data, ods_small_rig, rigtrace, temp_dir};

/// Eye width of the test panoramas.
const W: usize = 512;
const SPP: &str = "8";

/// A closed room of six planes, floor y = 1, ceiling y = -1, walls x = +-2, z = -2.5 and z = 3,
/// with the materials of the floor, ceiling, +x, -x, +z and -z walls.
fn room(m: [&str; 6]) -> String {
    let plane = |name: &str, size: [f64; 2], position: [f64; 3], rotation: [f64; 3], material| {
        format!(
            "[[object]]\nname = \"{name}\"\nshape = \"plane\"\nsize = {size:?}\nposition = {position:?}\nrotation_deg = {rotation:?}\nmaterial = \"{material}\"\n"
        )
    };
    [
        plane("floor", [4.0, 5.5], [0.0, 1.0, 0.25], [0.0, 0.0, 0.0], m[0]),
        plane(
            "ceiling",
            [4.0, 5.5],
            [0.0, -1.0, 0.25],
            [180.0, 0.0, 0.0],
            m[1],
        ),
        plane(
            "wall+x",
            [2.0, 5.5],
            [2.0, 0.0, 0.25],
            [0.0, 0.0, -90.0],
            m[2],
        ),
        plane(
            "wall-x",
            [2.0, 5.5],
            [-2.0, 0.0, 0.25],
            [0.0, 0.0, 90.0],
            m[3],
        ),
        plane(
            "wall+z",
            [4.0, 2.0],
            [0.0, 0.0, 3.0],
            [-90.0, 0.0, 0.0],
            m[4],
        ),
        plane(
            "wall-z",
            [4.0, 2.0],
            [0.0, 0.0, -2.5],
            [90.0, 0.0, 0.0],
            m[5],
        ),
    ]
    .concat()
}

/// The room with surfaces that only emit (black albedo, a different colour each) and an
/// emissive pillar in front of the rig: a background whose every pixel is exact, with no light
/// interaction to get wrong.
fn emissive_room() -> String {
    format!(
        "{EMISSIVE_MATERIALS}\n{}{PILLAR}",
        room(["warm", "pale", "cool", "warm", "cool", "pale"])
    )
}

const EMISSIVE_MATERIALS: &str = r#"
[[material]]
name = "warm"
type = "emissive"
color = [0.0, 0.0, 0.0]
emission = [0.55, 0.35, 0.2]
[[material]]
name = "cool"
type = "emissive"
color = [0.0, 0.0, 0.0]
emission = [0.15, 0.3, 0.5]
[[material]]
name = "pale"
type = "emissive"
color = [0.0, 0.0, 0.0]
emission = [0.4, 0.45, 0.4]
[[material]]
name = "pillar"
type = "emissive"
color = [0.0, 0.0, 0.0]
emission = [0.05, 0.5, 0.1]

"#;

const PILLAR: &str = r#"
[[object]]
name = "pillar"
shape = "box"
size = [0.12, 1.0, 0.12]
position = [0.28, 0.0, 1.1]
material = "pillar"
"#;

/// The inserted objects: "ball" half behind the pillar, "ball2" in the open, both emissive with
/// black albedo (unlit).
const BALLS: &str = r#"
[[material]]
name = "red"
type = "emissive"
color = [0.0, 0.0, 0.0]
emission = [0.9, 0.15, 0.1]
[[material]]
name = "blue"
type = "emissive"
color = [0.0, 0.0, 0.0]
emission = [0.1, 0.2, 0.95]
[[object]]
name = "ball"
shape = "sphere"
radius = 0.3
position = [0.45, 0.05, 1.9]
material = "red"
[[object]]
name = "ball2"
shape = "sphere"
radius = 0.25
position = [-0.9, -0.1, 1.3]
material = "blue"
"#;

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_owned()
}

fn ods(scene: &str, out: &Path, spp: &str, extra: &[&str]) {
    let w = W.to_string();
    let mut args = vec!["--width", &w, "--spp", spp];
    args.extend_from_slice(extra);
    ods_small_rig(scene, out, &args);
}

fn composite(bg: &Path, scene: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    composite_of(
        &bg.join("color_000000.png"),
        &bg.join("depth_000000.png"),
        scene,
        out,
        extra,
    )
}

/// `rigtrace composite` of the colour panorama `pano` with depth `depth`.
fn composite_of(
    pano: &Path,
    depth: &Path,
    scene: &str,
    out: &Path,
    extra: &[&str],
) -> std::process::Output {
    let rig = data("small_rig.json");
    let mut args = vec![
        "composite",
        "--pano",
        pano.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
        "--metadata",
        &rig,
        "--scene",
        scene,
        "--out",
        out.to_str().unwrap(),
    ];
    if !extra.contains(&"--spp") {
        args.extend_from_slice(&["--spp", SPP]);
    }
    args.extend_from_slice(extra);
    rigtrace(&args)
}

fn rgb8(path: &Path) -> Vec<[u8; 3]> {
    let img = image::open(path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (W as u32, W as u32), "{}", path.display());
    img.pixels().map(|p| p.0).collect()
}

/// The object id of `name` in a truth.json's object table.
fn object_id(truth: &Path, name: &str) -> u32 {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(truth).unwrap()).unwrap();
    let objects = v["objects"].as_array().unwrap();
    objects
        .iter()
        .find(|o| o["name"] == name)
        .unwrap_or_else(|| panic!("no object {name} in {objects:?}"))["id"]
        .as_u64()
        .unwrap() as u32
}

struct Loop {
    /// Owns the files below (removed when the test is done).
    _dir: TempDir,
    bg: PathBuf,
    reference: PathBuf,
    comp: PathBuf,
}

/// Background, reference (with the balls) and composite of the emissive room.
fn emissive_loop(name: &str) -> Loop {
    let dir = temp_dir(name);
    let room = write(&dir, "room.toml", &emissive_room());
    let with_balls = write(
        &dir,
        "reference.toml",
        &format!("{}\n{BALLS}", emissive_room()),
    );
    let balls = write(&dir, "balls.toml", BALLS);
    let (bg, reference, comp) = (dir.join("bg"), dir.join("ref"), dir.join("comp"));
    ods(&room, &bg, SPP, &[]);
    ods(&with_balls, &reference, SPP, &[]);
    let out = composite(
        &bg,
        &balls,
        &comp,
        &["--shadows", "off", "--env-light", "off"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Loop {
        _dir: dir,
        bg,
        reference,
        comp,
    }
}

#[test]
fn composited_objects_match_a_render_with_them_in_both_eyes() {
    let l = emissive_loop("composite-loop");
    let reference = rgb8(&l.reference.join("color_000000.png"));
    let bg = rgb8(&l.bg.join("color_000000.png"));
    let comp = rgb8(&l.comp.join("color.png"));
    let ref_exr = Exr::read(&l.reference.join("000000.exr"));
    let matte = Exr::read(&l.comp.join("matte.exr"));
    let truth = l.reference.join("truth.json");
    let ids = [object_id(&truth, "ball"), object_id(&truth, "ball2")];
    let ref_id = ref_exr.channel("objectId");
    let h = W / 2;
    for (eye, rows) in [("left", 0..h), ("right", h..W)] {
        let range = rows.start * W..rows.end * W;
        let n = range.len();
        let mut differ = 0;
        let mut ball_pixels = 0;
        for k in range {
            let d = (0..3)
                .map(|c| (comp[k][c] as i32 - reference[k][c] as i32).abs())
                .max()
                .unwrap();
            if d > 2 {
                differ += 1;
            }
            let is_ball = ids.contains(&(ref_id[k] as u32));
            ball_pixels += is_ball as usize;
            // The matte's point-sampled coverage is exactly the reference's object id.
            assert_eq!(
                matte.channel("center")[k] == 1.0,
                is_ball,
                "{eye} eye pixel ({}, {}): matte centre {} but reference object {}",
                k % W,
                k / W,
                matte.channel("center")[k],
                ref_id[k]
            );
            // Pixels without CG are the background's, byte for byte.
            if matte.channel("coverage")[k] == 0.0 {
                assert_eq!(comp[k], bg[k], "{eye} eye pixel {k}");
            }
        }
        assert!(
            ball_pixels > 700,
            "{eye}: the balls cover {ball_pixels} pixels"
        );
        assert!(
            differ as f64 <= 0.005 * n as f64,
            "{eye} eye: {differ} of {n} pixels differ from the reference by more than 2/255"
        );
        // The balls themselves: almost all of their pixels match (edges included).
        eprintln!("{eye}: {differ} pixels differ, balls cover {ball_pixels}");
    }
    // The pillar hides part of the ball in both eyes: some pixels of the ball's projection
    // without the pillar show the pillar instead.
    let pillar = object_id(&truth, "pillar");
    assert!(ref_id.iter().filter(|&&v| v as u32 == pillar).count() > 500);
}

#[test]
fn the_updated_depth_is_the_reference_depth_and_eyes_agree_on_disparity() {
    let l = emissive_loop("composite-depth");
    let rig = PathBuf::from(data("small_rig.json"));
    let min_depth = 0.3;
    let read16 = |p: &Path| -> Vec<u16> { image::open(p).unwrap().into_luma16().into_raw() };
    let ref_depth = read16(&l.reference.join("depth_000000.png"));
    let bg_depth = read16(&l.bg.join("depth_000000.png"));
    let comp_depth = read16(&l.comp.join("depth.png"));
    let matte = Exr::read(&l.comp.join("matte.exr"));
    let center = matte.channel("center");
    for k in 0..W * W {
        if center[k] == 1.0 {
            // The reference's depth at the same pixel centre, to within a code (the CG depth
            // is f64, the reference's passed through f32).
            assert!(
                (comp_depth[k] as i32 - ref_depth[k] as i32).abs() <= 1,
                "pixel {k}: {} vs {}",
                comp_depth[k],
                ref_depth[k]
            );
        } else {
            assert_eq!(comp_depth[k], bg_depth[k], "pixel {k}");
        }
    }
    // ball2 in the open: the offset of its centroid between the eyes is the spec 4.3
    // disparity of its centre (depth along the centre ray = front-surface depth + radius).
    let spec = SpecOds::from_rig(&rig, W as u32);
    let cg: Value =
        serde_json::from_str(&std::fs::read_to_string(l.comp.join("composite.json")).unwrap())
            .unwrap();
    let names = cg["objects"].as_array().unwrap();
    let id2 = (names.iter().position(|n| n == "ball2").unwrap() + 1) as f64;
    let ids = matte.channel("objectId");
    let coverage = matte.channel("coverage");
    let h = W / 2;
    let centroid = |row0: usize| -> (f64, f64) {
        // The bounding box of ball2's pixel centres, grown by 2 px, weighted by coverage.
        let (mut i0, mut i1, mut j0, mut j1) = (W, 0, W, 0);
        for j in 0..h {
            for i in 0..W {
                if ids[(row0 + j) * W + i] == id2 {
                    (i0, i1, j0, j1) = (i0.min(i), i1.max(i), j0.min(j), j1.max(j));
                }
            }
        }
        assert!(
            i1 > i0 + 10 && i0 > 4 && i1 + 4 < W,
            "ball2 at columns {i0}..{i1}"
        );
        let (mut sx, mut sy, mut s) = (0.0, 0.0, 0.0);
        for j in j0 - 2..=j1 + 2 {
            for i in i0 - 2..=i1 + 2 {
                let c = coverage[(row0 + j) * W + i];
                sx += c * (i as f64 + 0.5);
                sy += c * (j as f64 + 0.5);
                s += c;
            }
        }
        (sx / s, sy / s)
    };
    let (xl, yl) = centroid(0);
    let (xr, yr) = centroid(h);
    assert!((yl - yr).abs() < 0.05, "rows {yl} vs {yr}");
    let (_, phi) = spec.angles(xl, yl);
    let k = (yl as usize) * W + xl as usize;
    let front = min_depth * 65535.0 / comp_depth[k] as f64;
    let expected = spec.disparity(phi, front + 0.25);
    let measured = xl - xr;
    assert!(expected > 2.0, "disparity {expected}");
    assert!(
        (measured - expected).abs() < 0.1,
        "ball2: measured offset {measured} px, spec 4.3 gives {expected} px"
    );
}

/// The room in grey diffuse: lit by one point light, direct light only, the ball's shadow is
/// black.
fn lit_room() -> String {
    format!(
        "[[material]]\nname = \"grey\"\ntype = \"diffuse\"\ncolor = [0.7, 0.7, 0.7]\n{}",
        room(["grey"; 6])
    )
}

const LIGHT: &str = r#"
[[light]]
type = "point"
position = [0.3, -0.9, 0.4]
intensity = [6.0, 6.0, 6.0]
"#;

const SHADOW_BALL: &str = r#"
[[material]]
name = "white"
type = "diffuse"
color = [0.8, 0.8, 0.8]
[[object]]
name = "ball"
shape = "sphere"
radius = 0.3
position = [0.5, 0.3, 1.4]
material = "white"
"#;

const PANEL: &str = r#"
[[material]]
name = "panel"
type = "emissive"
color = [0.0, 0.0, 0.0]
emission = [6.0, 6.0, 6.0]
[[object]]
name = "panel"
shape = "plane"
size = [0.8, 0.8]
position = [0.3, -0.97, 1.2]
rotation_deg = [180.0, 0.0, 0.0]
material = "panel"
"#;

/// Shadow pixels of a reference render (darker than the background by 30 %, not the ball), the
/// composite's darkened pixels among them, those outside the region grown by two pixels, and
/// pixels where composite and reference differ by more than 3/255; and the mean share of the
/// background's light that reference and composite keep in their shadow.
struct ShadowCounts {
    kept: (f64, f64),
    shadow: usize,
    inside: usize,
    outside: usize,
    differ: usize,
}

/// A background render of `room`, a reference render of `room` with `added`, both at 32 spp
/// and `bounces`, and the composite of `cg` into the background with `args`, read from the
/// background's 8-bit PNGs or with `exr` its EXR of linear colour and depth (which does not clip
/// the light): their 8-bit colours and the reference's EXR and truth.json.
struct Renders {
    bg: Vec<[u8; 3]>,
    reference: Vec<[u8; 3]>,
    comp: Vec<[u8; 3]>,
    ref_exr: Exr,
    ref_truth: PathBuf,
    comp_dir: PathBuf,
    /// Owns `ref_truth` and `comp_dir` (removed when the test is done).
    _dir: TempDir,
}

fn render_with_and_composite(
    name: &str,
    room: &str,
    added: &str,
    bounces: &str,
    (cg, exr, args): (&str, bool, &[&str]),
) -> Renders {
    let dir = temp_dir(name);
    let room_file = write(&dir, "room.toml", room);
    let with_added = write(&dir, "reference.toml", &format!("{room}{added}"));
    let cg = write(&dir, "cg.toml", cg);
    let (bg, reference, comp) = (dir.join("bg"), dir.join("ref"), dir.join("comp"));
    ods(&room_file, &bg, "32", &["--bounces", bounces]);
    ods(&with_added, &reference, "32", &["--bounces", bounces]);
    let out = if exr {
        let inputs = bg.join("000000.exr");
        composite_of(&inputs, &inputs, &cg, &comp, args)
    } else {
        composite(&bg, &cg, &comp, args)
    };
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Renders {
        bg: rgb8(&bg.join("color_000000.png")),
        reference: rgb8(&reference.join("color_000000.png")),
        comp: rgb8(&comp.join("color.png")),
        ref_exr: Exr::read(&reference.join("000000.exr")),
        ref_truth: reference.join("truth.json"),
        comp_dir: comp,
        _dir: dir,
    }
}

/// [`render_with_and_composite`] with the ball added, counted.
fn shadow_loop(
    name: &str,
    room: &str,
    bounces: &str,
    exr: bool,
    cg: &str,
    args: &[&str],
) -> ShadowCounts {
    let r = render_with_and_composite(name, room, SHADOW_BALL, bounces, (cg, exr, args));
    let (bgc, refc, comp_c) = (&r.bg, &r.reference, &r.comp);
    let ball = object_id(&r.ref_truth, "ball") as f64;
    let ref_id = r.ref_exr.channel("objectId");
    let lum = |p: [u8; 3]| p.iter().map(|&v| v as f64).sum::<f64>();
    let shadow: Vec<bool> = (0..W * W)
        .map(|k| ref_id[k] != ball && lum(refc[k]) < 0.7 * lum(bgc[k]))
        .collect();
    let darkened: Vec<bool> = (0..W * W)
        .map(|k| ref_id[k] != ball && lum(comp_c[k]) < 0.7 * lum(bgc[k]))
        .collect();
    let near_shadow = |k: usize| {
        let (i, j) = ((k % W) as i64, (k / W) as i64);
        (-2..=2).any(|dj| {
            (-2..=2).any(|di| {
                let (ii, jj) = ((i + di).rem_euclid(W as i64), j + dj);
                jj >= 0 && jj < W as i64 && shadow[jj as usize * W + ii as usize]
            })
        })
    };
    // The light kept where reference and composite are darker than the background by 30 % on
    // average (a region neither selects for its own noise).
    let lin = |p: [u8; 3]| srgb_to_linear(p[1]);
    let both: Vec<usize> = (0..W * W)
        .filter(|&k| ref_id[k] != ball && lum(refc[k]) + lum(comp_c[k]) < 1.4 * lum(bgc[k]))
        .collect();
    let kept = |c: &[[u8; 3]]| {
        both.iter().map(|&k| lin(c[k]) / lin(bgc[k])).sum::<f64>() / both.len() as f64
    };
    let c = ShadowCounts {
        kept: (kept(refc), kept(comp_c)),
        shadow: shadow.iter().filter(|&&s| s).count(),
        inside: (0..W * W).filter(|&k| shadow[k] && darkened[k]).count(),
        outside: (0..W * W)
            .filter(|&k| darkened[k] && !near_shadow(k))
            .count(),
        differ: (0..W * W)
            .filter(|&k| (0..3).any(|c| (comp_c[k][c] as i32 - refc[k][c] as i32).abs() > 3))
            .count(),
    };
    eprintln!(
        "{name}: shadow {} px, darkened inside {}, outside {}, {} px differ; light kept in the shadow: reference {:.4}, composite {:.4}",
        c.shadow, c.inside, c.outside, c.differ, c.kept.0, c.kept.1
    );
    assert!(
        c.shadow > 1000,
        "the reference shadow covers {} pixels",
        c.shadow
    );
    c
}

#[test]
fn the_shadow_catcher_darkens_the_reference_shadow_of_a_cg_light() {
    // The CG scene carries the room's point light: a hard shadow, black without bounces.
    let c = shadow_loop(
        "composite-shadow",
        &format!("{}{LIGHT}", lit_room()),
        "0",
        false,
        &format!("{SHADOW_BALL}{LIGHT}"),
        &["--shadows", "on", "--env-light", "off", "--bounces", "0"],
    );
    assert!(c.inside as f64 >= 0.9 * c.shadow as f64);
    assert!(c.outside as f64 <= 0.01 * c.shadow as f64);
    assert!((c.kept.0 - c.kept.1).abs() < 0.02, "{:?}", c.kept);
    // And the composite is the reference: shadow and ball included.
    assert!(
        c.differ as f64 <= 0.01 * (W * W) as f64,
        "{} pixels differ",
        c.differ
    );
}

#[test]
fn the_shadow_catcher_darkens_the_reference_shadow_of_the_brightest_region() {
    // The room is lit by an emissive ceiling panel only; the CG scene has no light: the
    // panorama's brightest region (the panel, placed by the depth map) casts the soft shadow.
    // The composite reads the EXR: an 8-bit panorama clips the panel at 1, well below the
    // walls' light taken together.
    let c = shadow_loop(
        "composite-shadow-ibl",
        &format!("{}{PANEL}", lit_room()),
        "2",
        true,
        SHADOW_BALL,
        &["--shadows", "on", "--env-light", "on", "--bounces", "0"],
    );
    // The composite's 8 samples (one of the panel each) make its penumbra noisier than the
    // reference's 32: some of its pixels cross the 30 % line outside the reference's shadow.
    assert!(c.inside as f64 >= 0.7 * c.shadow as f64);
    assert!(c.outside as f64 <= 0.08 * c.shadow as f64);
    // The real scene's light reflected by its walls (two bounces) reaches the shadow: the
    // ambient term keeps that share, as the reference does.
    assert!((c.kept.0 - c.kept.1).abs() < 0.05, "{:?}", c.kept);
}

/// The linear value of an 8-bit sRGB code.
fn srgb_to_linear(code: u8) -> f64 {
    let c = code as f64 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// A furnace with a floor: walls and ceiling emit 0.5 (black albedo), the floor is grey diffuse
/// and there are no bounces, so a floor point's radiance is 0.7 x 0.5 times the unblocked
/// share of its cosine-weighted hemisphere. A black ball above the floor blocks the form factor
/// cos(beta) (r / d)^2 of it (a sphere wholly above a surface element, d to its centre at beta
/// from the normal). The shadow catcher, lit by the panorama alone, must darken the floor by
/// that share (ambient occlusion), as the reference render with the ball does; the brightest
/// region's share alone blacks out the floor right below the ball.
#[test]
fn the_shadow_catcher_darkens_by_the_blocked_share_of_ambient_light() {
    let materials = "[[material]]\nname = \"glow\"\ntype = \"emissive\"\ncolor = [0.0, 0.0, 0.0]\nemission = [0.5, 0.5, 0.5]\n[[material]]\nname = \"grey\"\ntype = \"diffuse\"\ncolor = [0.7, 0.7, 0.7]\n";
    let room = format!(
        "{materials}{}",
        room(["grey", "glow", "glow", "glow", "glow", "glow"])
    );
    let (centre, radius) = (glam::DVec3::new(0.4, 0.6, 1.3), 0.3);
    let ball = format!(
        "[[material]]\nname = \"black\"\ntype = \"diffuse\"\ncolor = [0.0, 0.0, 0.0]\n[[object]]\nname = \"ball\"\nshape = \"sphere\"\nradius = {radius:?}\nposition = {:?}\nmaterial = \"black\"\n",
        centre.to_array()
    );
    let r = render_with_and_composite(
        "composite-ambient",
        &room,
        &ball,
        "0",
        (
            &ball,
            false,
            &[
                "--shadows",
                "on",
                "--env-light",
                "on",
                "--bounces",
                "0",
                "--spp",
                "32",
            ],
        ),
    );
    let (bgc, refc, comp_c) = (&r.bg, &r.reference, &r.comp);
    let floor = object_id(&r.ref_truth, "floor") as f64;
    let (ref_id, depth_cov) = (
        r.ref_exr.channel("objectId"),
        r.ref_exr.channel("depthCoverage"),
    );
    // The share kept at the floor point of each pixel centre (spec 4 rays; floor y = 1).
    let ods = SpecOds::from_rig(Path::new(&data("small_rig.json")), W as u32);
    let kept = |k: usize| {
        let (i, j) = (k % W, k / W);
        let (o, d) = ods.ray(j < W / 2, i as f64 + 0.5, (j % (W / 2)) as f64 + 0.5);
        let to_c = centre - (o + d * ((1.0 - o.y) / d.y));
        let dist = to_c.length();
        1.0 - (-to_c.y / dist) * (radius / dist).powi(2)
    };
    // The floor where the panorama's depth is known (rows outside the metadata's missing depth
    // bands); in those bands nothing is shadowed.
    let floor_px: Vec<(usize, f64)> = (0..W * W)
        .filter(|&k| ref_id[k] == floor && depth_cov[k] == 1.0)
        .map(|k| (k, kept(k)))
        .collect();
    // Mean of image / background over the floor pixels keeping less than `under`, and the
    // analytic mean there.
    let lin = |p: [u8; 3]| srgb_to_linear(p[1]);
    let mean = |c: &[[u8; 3]], under: f64| {
        let set: Vec<_> = floor_px.iter().filter(|p| p.1 < under).collect();
        let n = set.len() as f64;
        (
            set.len(),
            set.iter()
                .map(|&&(k, _)| lin(c[k]) / lin(bgc[k]))
                .sum::<f64>()
                / n,
            set.iter().map(|p| p.1).sum::<f64>() / n,
        )
    };
    // Right below the ball (the umbra, keeping under 0.6) the composite's mean is noisy: over
    // frames 0 to 5 (the samples' seeds) it kept 0.509, 0.527, 0.524, 0.509, 0.520 and 0.522
    // (mean 0.518, spread 0.008), against the reference's 0.537 and the analytic 0.527. The
    // mean's remaining shortfall fits the ambient light's model (from infinity: the bright
    // region around the rig's zenith is a hole in it, and is placed on the ceiling instead,
    // where this floor sees it elsewhere). Frame 0, this test's, is among the lowest; the
    // allowance there is 3 %.
    for (under, allowed) in [(0.9, 0.02), (0.6, 0.03)] {
        let (n, reference, analytic) = mean(refc, under);
        let (_, composite, _) = mean(comp_c, under);
        eprintln!(
            "floor keeping under {under}: {n} px, share kept analytic {analytic:.4}, reference {reference:.4}, composite {composite:.4}"
        );
        assert!(n > 300, "{n} pixels");
        // The reference render checks the test; the composite must match both.
        assert!((reference - analytic).abs() < 0.02);
        assert!(
            (composite - analytic).abs() < allowed,
            "the composite keeps {composite:.4} of the light, the analytic share is {analytic:.4}"
        );
    }
    // The rows without depth are untouched, code for code, where the ball does not cover them.
    let coverage = Exr::read(&r.comp_dir.join("matte.exr"));
    let coverage = coverage.channel("coverage");
    for k in (0..W * W).filter(|&k| depth_cov[k] == 0.0 && coverage[k] == 0.0) {
        assert_eq!(comp_c[k], bgc[k], "pixel {k}");
    }
}

/// Every surface emits the same radiance: the panorama is a uniform environment, and a white
/// diffuse ball lit by it alone has radiance albedo times that (a furnace test).
#[test]
fn image_based_light_from_the_panorama_lights_the_object() {
    let dir = temp_dir("composite-furnace");
    let uniform = emissive_room()
        .replace("[0.55, 0.35, 0.2]", "[0.5, 0.5, 0.5]")
        .replace("[0.15, 0.3, 0.5]", "[0.5, 0.5, 0.5]")
        .replace("[0.4, 0.45, 0.4]", "[0.5, 0.5, 0.5]")
        .replace("[0.05, 0.5, 0.1]", "[0.5, 0.5, 0.5]");
    let room = write(&dir, "room.toml", &uniform);
    let cg = write(
        &dir,
        "cg.toml",
        "[[material]]\nname = \"white\"\ntype = \"diffuse\"\ncolor = [0.8, 0.8, 0.8]\n[[object]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.3\nposition = [-0.5, 0.3, 1.2]\nmaterial = \"white\"\n",
    );
    let bg = dir.join("bg");
    ods(&room, &bg, SPP, &[]);
    let bgc = rgb8(&bg.join("color_000000.png"));
    let code = bgc[W * W / 4 + 7][0];
    assert!(bgc.iter().all(|p| *p == [code; 3]), "uniform background");
    let linear = |c: f64| {
        let c = c / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    let srgb = |x: f64| {
        if x <= 0.0031308 {
            12.92 * x
        } else {
            1.055 * x.powf(1.0 / 2.4) - 0.055
        }
    };
    let expected = (srgb(0.8 * linear(code as f64)) * 255.0).round() as i32;
    for (name, env, shadows) in [("lit", "on", "on"), ("unlit", "off", "off")] {
        let comp = dir.join(name);
        let out = composite(&bg, &cg, &comp, &["--env-light", env, "--shadows", shadows]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let c = rgb8(&comp.join("color.png"));
        let matte = Exr::read(&comp.join("matte.exr"));
        let cov = matte.channel("coverage");
        // Pixels inside the ball (all neighbours covered too: at the grazing silhouette the
        // tessellated sphere's shading normals face away from some samples).
        let full: Vec<usize> = (W + 1..W * W - W - 1)
            .filter(|&k| {
                [0, 1, W - 1, W, W + 1]
                    .iter()
                    .all(|&d| cov[k + d] == 1.0 && cov[k - d] == 1.0)
            })
            .collect();
        assert!(full.len() > 2000, "{} ball pixels", full.len());
        // Radiance = albedo x the panorama's: all but a rare sample (a BSDF direction below a
        // facet of the tessellated sphere is lost) within one code, the mean within half.
        let want = if env == "on" { expected } else { 0 };
        let off = full
            .iter()
            .filter(|&&k| (c[k][0] as i32 - want).abs() > 1)
            .count();
        let mean = full.iter().map(|&k| c[k][0] as f64).sum::<f64>() / full.len() as f64;
        assert!(
            off * 100 <= full.len() && (mean - want as f64).abs() < 0.5,
            "{name}: {off} of {} ball pixels off, mean {mean}, expected {want}",
            full.len()
        );
        let shadow = matte.channel("shadow");
        if shadows == "on" {
            // The floor right under the ball is occluded (ambient occlusion). The walls at
            // the horizon are at least 1.5 m from the ball's centre, where it blocks at most
            // (0.3 / 1.5)^2 = 4 % of the light, which the ambient probes estimate (a few
            // probes per pixel, fewer where the ball covers some of its samples).
            let darkened = shadow.iter().filter(|&&s| s < 0.8).count();
            assert!(darkened > 200, "{darkened} pixels darkened");
            let row = (W / 4) * W..(W / 4 + 1) * W;
            let mean = shadow[row.clone()].iter().sum::<f64>() / W as f64;
            let open_min = row
                .filter(|&k| cov[k] == 0.0)
                .map(|k| shadow[k])
                .fold(1.0, f64::min);
            assert!(
                open_min >= 0.8 && mean > 0.98,
                "horizon shadow: mean {mean}, min {open_min} where the ball covers nothing"
            );
        } else {
            assert!(shadow.iter().all(|&s| s == 1.0));
        }
    }
}

#[test]
fn bad_inputs_name_the_file_and_write_nothing() {
    let dir = temp_dir("composite-errors");
    let room = write(&dir, "room.toml", &emissive_room());
    let balls = write(&dir, "balls.toml", BALLS);
    let bg = dir.join("bg");
    ods(&room, &bg, "1", &[]);
    let rig = data("small_rig.json");
    let pano = bg.join("color_000000.png");
    let depth = bg.join("depth_000000.png");
    let run = |pano: &Path, depth: &Path, rig: &str, out: &Path| {
        rigtrace(&[
            "composite",
            "--pano",
            pano.to_str().unwrap(),
            "--depth",
            depth.to_str().unwrap(),
            "--metadata",
            rig,
            "--scene",
            &balls,
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let expect_error = |out: &std::process::Output, dest: &Path, needles: &[&str]| {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "expected a failure");
        for n in needles {
            assert!(err.contains(n), "{n:?} not in: {err}");
        }
        assert!(!dest.exists(), "{} was written", dest.display());
    };
    // A metadata file that is not there: the error names the option given.
    let out_dir = dir.join("o0");
    expect_error(
        &run(&pano, &depth, "no-such-rig.json", &out_dir),
        &out_dir,
        &["--metadata \"no-such-rig.json\"", "no such file"],
    );
    // A depth map of the wrong size.
    let small = dir.join("small_depth.png");
    image::open(&depth)
        .unwrap()
        .resize_exact(256, 256, image::imageops::FilterType::Nearest)
        .save(&small)
        .unwrap();
    let out_dir = dir.join("o1");
    expect_error(
        &run(&pano, &small, &rig, &out_dir),
        &out_dir,
        &["small_depth.png", "512 x 512", "256 x 256"],
    );
    // A colour image as the depth map.
    let out_dir = dir.join("o2");
    expect_error(
        &run(&pano, &pano, &rig, &out_dir),
        &out_dir,
        &["color_000000.png", "greyscale"],
    );
    // A panorama that is not over-under.
    let wide = dir.join("wide.png");
    image::RgbImage::new(512, 256).save(&wide).unwrap();
    let out_dir = dir.join("o3");
    expect_error(
        &run(&wide, &depth, &rig, &out_dir),
        &out_dir,
        &["wide.png", "over-under"],
    );
    // Metadata whose coverage does not match: the panorama is black over the top 20 degrees
    // that small_rig.json says are missing; a rig that claims full coverage is refused, the
    // right one is accepted and the missing band stays as it was.
    let mut img = image::open(&pano).unwrap().to_rgb8();
    let band = W / 2 * 20 / 180;
    for eye0 in [0, W / 2] {
        for j in eye0..eye0 + band {
            for i in 0..W {
                img.put_pixel(i as u32, j as u32, image::Rgb([0, 0, 0]));
            }
        }
    }
    let banded = dir.join("banded.png");
    img.save(&banded).unwrap();
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&rig).unwrap()).unwrap();
    v["missing_top_coverage_in_degrees"] = 0.0.into();
    let full_rig = write(&dir, "full_coverage.json", &v.to_string());
    let out_dir = dir.join("o4");
    expect_error(
        &run(&banded, &depth, &full_rig, &out_dir),
        &out_dir,
        &[
            "full_coverage.json",
            "missing_top_coverage_in_degrees",
            "banded.png",
        ],
    );
    let out_dir = dir.join("o5");
    let ok = run(&banded, &depth, &rig, &out_dir);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let result = rgb8(&out_dir.join("color.png"));
    for eye0 in [0, W / 2] {
        assert!(
            result[eye0 * W..(eye0 + band) * W]
                .iter()
                .all(|p| *p == [0, 0, 0])
        );
    }
    // Every output is there.
    for f in [
        "color.png",
        "depth.png",
        "matte.png",
        "matte.exr",
        "rig.json",
        "composite.json",
    ] {
        assert!(out_dir.join(f).exists(), "{f}");
    }
    // EXR in (colour and depth in metres from the same file), EXR out: unchanged pixels keep
    // their float values, CG pixels take the CG depth.
    let exr = bg.join("000000.exr");
    let out_dir = dir.join("o6");
    let ok = run(&exr, &exr, &rig, &out_dir);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let input = Exr::read(&exr);
    let color = Exr::read(&out_dir.join("color.exr"));
    let depth = Exr::read(&out_dir.join("depth.exr"));
    let matte = Exr::read(&out_dir.join("matte.exr"));
    assert!(out_dir.join("color.png").exists() && !out_dir.join("depth.png").exists());
    let mut cg = 0;
    for k in 0..W * W {
        if matte.channel("coverage")[k] == 0.0 && matte.channel("shadow")[k] == 1.0 {
            assert_eq!(color.channel("G")[k], input.channel("G")[k], "pixel {k}");
        }
        if matte.channel("center")[k] == 1.0 {
            cg += 1;
            assert_eq!(depth.channel("depth")[k], matte.channel("cgDepth")[k]);
            assert!(depth.channel("depth")[k] < input.channel("depth")[k]);
        } else {
            assert_eq!(
                depth.channel("depth")[k],
                input.channel("depth")[k],
                "pixel {k}"
            );
        }
    }
    assert!(cg > 700, "{cg} CG pixels");
    // Depths that read as nothing (0, negative, NaN: "unknown" to many tools) are written back
    // as they were where CG does not replace them, not as +inf.
    let holes = dir.join("holes.exr");
    let marks = [0.0f32, -1.0, f32::NAN];
    let stored: Vec<f32> = (0..W * W)
        .map(|k| {
            if k % 50 == 0 {
                marks[k / 50 % 3]
            } else {
                input.channel("depth")[k] as f32
            }
        })
        .collect();
    {
        use exr::prelude::*;
        let channels = AnyChannels::sort(
            vec![AnyChannel::new("depth", FlatSamples::F32(stored.clone()))].into(),
        );
        Image::from_channels((W, W), channels)
            .write()
            .to_file(&holes)
            .unwrap();
    }
    let out_dir = dir.join("o7");
    let ok = run(&exr, &holes, &rig, &out_dir);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let depth = Exr::read(&out_dir.join("depth.exr"));
    let matte = Exr::read(&out_dir.join("matte.exr"));
    let mut kept_marks = 0;
    for (k, s) in stored.iter().enumerate() {
        let out = depth.channel("depth")[k] as f32;
        if matte.channel("center")[k] == 0.0 {
            assert_eq!(out.to_bits(), s.to_bits(), "pixel {k}");
            kept_marks += usize::from(k % 50 == 0);
        }
    }
    assert!(kept_marks > 5000, "{kept_marks} marked pixels kept");
    // PNG inputs into the same directory: the EXR run's EXRs go. With 12 pixels at the top
    // code, a warning says the PNG clips the light (the EXR runs gave none).
    assert!(!String::from_utf8_lossy(&ok.stderr).contains("clipped"));
    let mut img = image::open(&pano).unwrap().to_rgb8();
    for k in 0..12 {
        img.put_pixel(100 + k, 40, image::Rgb([255, 250, 240]));
    }
    let bright = dir.join("bright.png");
    img.save(&bright).unwrap();
    let png_run = run(&bright, &bg.join("depth_000000.png"), &rig, &out_dir);
    assert!(png_run.status.success());
    let err = String::from_utf8_lossy(&png_run.stderr);
    assert!(
        err.contains("bright.png: 12 pixels are at the top code, clipped"),
        "{err}"
    );
    assert!(out_dir.join("depth.png").exists() && out_dir.join("matte.exr").exists());
    for stale in ["color.exr", "depth.exr"] {
        assert!(!out_dir.join(stale).exists(), "{stale} was left");
    }
}
