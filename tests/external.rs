//! Out-of-process plugins: the Python examples through the protocol, and the host's errors.

use std::path::Path;

use crate::common::{Exr, data, ods_small_rig, rigtrace, rigtrace_ok, temp_dir};

fn python_available() -> bool {
    let ok = std::process::Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!("SKIPPED: python3 is not installed, the external-plugin examples cannot run");
    }
    ok
}

fn example(rel: &str) -> String {
    format!("{}/plugins/examples/{rel}", env!("CARGO_MANIFEST_DIR"))
}

/// A random-texture pair, the right image the left shifted by `d` pixels (circularly).
fn write_pair(dir: &Path, w: u32, h: u32, d: u32) -> (String, String) {
    let mut s = 12345u64;
    let mut noise = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 33) % 256) as u8
    };
    let left: Vec<u8> = (0..w * h).map(|_| noise()).collect();
    let img =
        |f: &dyn Fn(u32, u32) -> u8| image::GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]));
    let l = img(&|x, y| left[(y * w + x) as usize]);
    let r = img(&|x, y| left[(y * w + (x + d) % w) as usize]);
    let (lp, rp) = (dir.join("left.png"), dir.join("right.png"));
    image::DynamicImage::ImageLuma8(l)
        .to_rgb8()
        .save(&lp)
        .unwrap();
    image::DynamicImage::ImageLuma8(r)
        .to_rgb8()
        .save(&rp)
        .unwrap();
    (
        lp.to_str().unwrap().to_owned(),
        rp.to_str().unwrap().to_owned(),
    )
}

#[test]
fn the_python_stereo_example_runs_through_the_protocol() {
    if !python_available() {
        return;
    }
    let dir = temp_dir("ext-stereo");
    write_pair(&dir, 48, 24, 3);
    let out = dir.join("out");
    // Relative --left, --right and --out: the plugin runs in its manifest's directory, so the
    // request must give it absolute paths.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rigtrace"))
        .current_dir(&dir)
        .args([
            "stereo",
            "--plugin",
            &example("stereo/plugin.json"),
            "--left",
            "left.png",
            "--right",
            "right.png",
            "--out",
            "out",
            "--max-disparity",
            "6",
            "--wrap",
            "--param",
            "radius=1",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let d = Exr::read(&out.join("disparity.exr"));
    let right = d.channel("disparity").iter().filter(|&&v| v == 3.0).count();
    assert!(
        right as f64 > 0.9 * (48 * 24) as f64,
        "only {right} pixels at disparity 3"
    );
    let run = out.join("plugin-run");
    for f in [
        "request.json",
        "stdout.txt",
        "stderr.txt",
        "left.pfm",
        "disparity.pfm",
    ] {
        assert!(run.join(f).exists(), "the run directory lacks {f}");
    }
    let req: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("request.json")).unwrap()).unwrap();
    assert_eq!(req["params"]["radius"], 1);
    assert_eq!(req["wrap"], true);
    assert!(
        std::fs::read_to_string(run.join("stderr.txt"))
            .unwrap()
            .contains("example-sad")
    );
    // Run from the plugin's own directory with a bare manifest name (the manifest's
    // directory was "" and the plugin could not start).
    let out2 = dir.join("out2");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rigtrace"))
        .current_dir(example("stereo"))
        .args(["stereo", "--plugin", "plugin.json", "--left"])
        .arg(dir.join("left.png"))
        .arg("--right")
        .arg(dir.join("right.png"))
        .arg("--out")
        .arg(&out2)
        .args(["--max-disparity", "6", "--wrap", "--param", "radius=1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        std::fs::read(out2.join("disparity.pfm")).unwrap()
            == std::fs::read(out.join("disparity.pfm")).unwrap()
    );
}

#[test]
fn the_python_stitcher_example_runs_through_the_protocol() {
    if !python_available() {
        return;
    }
    let dir = temp_dir("ext-stitch");
    let cap = dir.join("cap");
    rigtrace_ok(&[
        "capture",
        "--scene",
        &data("box_room.toml"),
        "--rig",
        &data("ring8.json"),
        "--out",
        cap.to_str().unwrap(),
        "--spp",
        "2",
        "--bounces",
        "0",
    ]);
    // `rigtrace stitch` of the capture at width 48 with `plugin` into `out`, then `extra`.
    let stitch = |plugin: &str, out: &Path, extra: &[&str]| {
        let mut args = vec![
            "stitch",
            "--plugin",
            plugin,
            "--capture",
            cap.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--width",
            "48",
        ];
        args.extend_from_slice(extra);
        rigtrace(&args)
    };
    let (ext, builtin) = (dir.join("ext"), dir.join("builtin"));
    for (plugin, out) in [
        (example("stitcher/plugin.json"), &ext),
        ("fixed-depth".into(), &builtin),
    ] {
        let o = stitch(&plugin, out, &["--param", "depth=2.5"]);
        assert!(
            o.status.success(),
            "{plugin}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    // The same files as a built-in stitcher; and the same picture as the built-in fixed-depth
    // stitch (its blend differs: nearest pixels, other weights), within a loose tolerance.
    assert!(ext.join("color_000000.png").exists() && ext.join("rig.json").exists());
    let (a, b) = (
        Exr::read(&ext.join("000000.exr")),
        Exr::read(&builtin.join("000000.exr")),
    );
    assert_eq!((a.width, a.height), (48, 48));
    let n = 48 * 48;
    let diff: f64 = (0..n)
        .map(|k| (a.channel("G")[k] - b.channel("G")[k]).abs())
        .sum::<f64>()
        / n as f64;
    let mean: f64 = b.channel("G").iter().sum::<f64>() / n as f64;
    assert!(
        diff < 0.25 * mean,
        "external vs built-in fixed-depth differ by {diff} (mean {mean})"
    );
    // The same capture with two cameras named like the stitcher's outputs: their inputs
    // live apart from those (they were deleted before the plugin ran), and the stitch is the
    // same.
    let renamed = dir.join("cap-renamed");
    std::fs::create_dir_all(&renamed).unwrap();
    let mut rig: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cap.join("rig.json")).unwrap()).unwrap();
    for entry in std::fs::read_dir(&cap).unwrap() {
        let entry = entry.unwrap();
        if entry.path().is_file() && entry.file_name() != "rig.json" {
            std::fs::copy(entry.path(), renamed.join(entry.file_name())).unwrap();
        }
    }
    let cameras = rig["cameras"].as_array_mut().unwrap();
    for (k, cam) in cameras.iter_mut().enumerate() {
        let old = cam["name"].as_str().unwrap().to_owned();
        let new = match k {
            0 => "color".to_owned(),
            1 => "depth".to_owned(),
            _ => old.clone(),
        };
        std::fs::create_dir_all(renamed.join(&new)).unwrap();
        std::fs::copy(
            cap.join(&old).join("000000.png"),
            renamed.join(&new).join("000000.png"),
        )
        .unwrap();
        cam["name"] = new.into();
    }
    std::fs::write(renamed.join("rig.json"), rig.to_string()).unwrap();
    let ext2 = dir.join("ext-renamed");
    let o = rigtrace(&[
        "stitch",
        "--plugin",
        &example("stitcher/plugin.json"),
        "--capture",
        renamed.to_str().unwrap(),
        "--out",
        ext2.to_str().unwrap(),
        "--width",
        "48",
        "--param",
        "depth=2.5",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        std::fs::read(ext2.join("color_000000.png")).unwrap()
            == std::fs::read(ext.join("color_000000.png")).unwrap()
    );
    // A stitcher whose depth is negative at one pixel, or whose colour is NaN at one: an error
    // naming the value and the pixel, and no output.
    for (name, depth, color, needles) in [
        ("negdepth", "-1.0", "0.5", vec!["depth of -1", "(47, 0)"]),
        (
            "nancolor",
            "2.0",
            "float('nan')",
            vec!["colour", "NaN", "(47, 0)"],
        ),
    ] {
        let code = format!(
            "import json, struct, sys\nreq = json.load(open(sys.argv[1]))\nw, h = req['panorama']['width'], req['panorama']['height']\nopen(req['outputs']['color'], 'wb').write(b'PF\\n%d %d\\n-1.0\\n' % (w, h) + struct.pack('<%df' % (3 * w * h), *([0.5] * (3 * w * h - 1) + [{color}])))\nopen(req['outputs']['depth'], 'wb').write(b'Pf\\n%d %d\\n-1.0\\n' % (w, h) + struct.pack('<%df' % (w * h), *([2.0] * (w * h - 1) + [{depth}])))\n"
        );
        let m = manifest(&dir, name, "stitcher", &code);
        let out = dir.join(name);
        let o = stitch(&m, &out, &[]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name} accepted");
        for n in needles {
            assert!(e.contains(n), "{name}: error lacks {n:?}: {e}");
        }
        assert!(!out.join("rig.json").exists(), "{name}: outputs written");
    }
}

fn manifest(dir: &Path, name: &str, kind: &str, code: &str) -> String {
    let script = dir.join(format!("{name}.py"));
    std::fs::write(&script, code).unwrap();
    let m = dir.join(format!("{name}.json"));
    std::fs::write(
        &m,
        serde_json::json!({"protocol": "rigtrace-plugin/1", "kind": kind, "name": name, "description": "test", "command": ["python3", script.to_str().unwrap()]}).to_string(),
    )
    .unwrap();
    m.to_str().unwrap().to_owned()
}

#[test]
fn failing_slow_and_wrong_plugins_get_clear_errors_and_keep_their_files() {
    if !python_available() {
        return;
    }
    let dir = temp_dir("ext-bad");
    let (l, r) = write_pair(&dir, 16, 8, 1);
    // `rigtrace stereo` of the pair with `manifest` into `out`, then `extra`.
    let stereo = |manifest: &str, out: &Path, extra: &[&str]| {
        let mut args = vec![
            "stereo",
            "--plugin",
            manifest,
            "--left",
            &l,
            "--right",
            &r,
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        rigtrace(&args)
    };
    let cases = [
        (
            "crash",
            "import sys\nprint('boom: bad input', file=sys.stderr)\nsys.exit(3)\n",
            vec!["exit", "3", "stderr.txt", "boom: bad input"],
            "10",
        ),
        (
            "slow",
            "import time\ntime.sleep(30)\n",
            vec!["timeout"],
            "1",
        ),
        ("lazy", "pass\n", vec!["did not write", "stderr.txt"], "10"),
        (
            "wrong",
            "import json, sys\nsys.path.insert(0, sys.argv[0].rsplit('/', 1)[0])\nreq = json.load(open(sys.argv[1]))\nopen(req['outputs']['disparity'], 'wb').write(b'Pf\\n2 2\\n-1.0\\n' + bytes(16))\n",
            vec!["2x2", "16x8", "stderr.txt"],
            "10",
        ),
        (
            "negative",
            "import json, struct, sys\nreq = json.load(open(sys.argv[1]))\nopen(req['outputs']['disparity'], 'wb').write(b'Pf\\n16 8\\n-1.0\\n' + struct.pack('<128f', *([2.0] * 127 + [-5.0])))\n",
            vec![
                "disparity of -5",
                "(15, 0)",
                "0 to 4",
                "out-negative/plugin-run",
            ],
            "10",
        ),
    ];
    for (name, code, needles, timeout) in cases {
        let m = manifest(&dir, name, "stereo", code);
        let out = dir.join(format!("out-{name}"));
        let start = std::time::Instant::now();
        let o = stereo(&m, &out, &["--max-disparity", "4", "--timeout", timeout]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name} should fail");
        for n in needles {
            assert!(e.contains(n), "{name}: error lacks {n:?}: {e}");
        }
        assert!(start.elapsed().as_secs() < 20, "{name} took too long");
        // The run directory is kept for debugging.
        assert!(
            out.join("plugin-run").join("request.json").exists(),
            "{name}: request not kept"
        );
        assert!(
            out.join("plugin-run").join("stderr.txt").exists(),
            "{name}: stderr not kept"
        );
    }
    // A plugin that runs its work as a child process: the timeout kills the child too
    // (`Child::kill` alone left it running, orphaned).
    #[cfg(target_os = "linux")]
    {
        let pid_file = dir.join("grandchild.pid");
        let code = format!(
            "import subprocess\np = subprocess.Popen(['sleep', '30'])\nopen({:?}, 'w').write(str(p.pid))\np.wait()\n",
            pid_file.to_str().unwrap()
        );
        let m = manifest(&dir, "parent", "stereo", &code);
        let o = stereo(
            &m,
            &dir.join("out-parent"),
            &["--max-disparity", "4", "--timeout", "2"],
        );
        assert!(String::from_utf8_lossy(&o.stderr).contains("timeout"));
        let pid = std::fs::read_to_string(&pid_file).expect("the plugin started its child");
        // Killed, then reaped by init: gone, or at worst a zombie for a moment.
        let alive = |pid: &str| {
            std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
                !s.rsplit_once(')')
                    .is_some_and(|(_, r)| r.trim_start().starts_with('Z'))
            })
        };
        let start = std::time::Instant::now();
        while alive(&pid) && start.elapsed().as_secs() < 5 {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        assert!(
            !alive(&pid),
            "the plugin's child {pid} outlived the timeout"
        );
    }
    // NaN (no match) everywhere, under a timeout too long for a Duration (it panicked): the
    // outputs hold +inf, the Middlebury mark they promise.
    let m = manifest(
        &dir,
        "nan",
        "stereo",
        "import json, struct, sys\nreq = json.load(open(sys.argv[1]))\nopen(req['outputs']['disparity'], 'wb').write(b'Pf\\n16 8\\n-1.0\\n' + struct.pack('<128f', *([float('nan')] * 128)))\n",
    );
    let out = dir.join("out-nan");
    let o = stereo(&m, &out, &["--max-disparity", "4", "--timeout", "1e30"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pfm = std::fs::read(out.join("disparity.pfm")).unwrap();
    let values: Vec<f32> = pfm[pfm.len() - 4 * 128..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    assert!(values.iter().all(|&v| v == f32::INFINITY), "{values:?}");
    let exr = Exr::read(&out.join("disparity.exr"));
    assert!(exr.channel("disparity").iter().all(|&v| v == f64::INFINITY));
    // A stitcher manifest given to `rigtrace stereo` is refused.
    let m = manifest(&dir, "stitchy", "stitcher", "pass\n");
    let o = stereo(&m, &dir.join("x"), &[]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("Stitcher"));
    // A manifest whose default does not parse as its type is an error naming the file and
    // the parameter (it was a panic), as is a parameter declared twice.
    let param = |name: &str, default: &str| serde_json::json!({"name": name, "type": "int", "default": default, "doc": "d"});
    for (file, params, needles) in [
        (
            "baddefault.json",
            vec![param("radius", "abc")],
            vec!["radius", "\"abc\"", "an integer"],
        ),
        (
            "twice.json",
            vec![param("radius", "1"), param("radius", "2")],
            vec!["params[1]", "radius", "twice"],
        ),
    ] {
        let m = dir.join(file);
        std::fs::write(
            &m,
            serde_json::json!({"protocol": "rigtrace-plugin/1", "kind": "stereo", "name": "p", "description": "test", "command": ["true"], "params": params}).to_string(),
        )
        .unwrap();
        let o = stereo(m.to_str().unwrap(), &dir.join("y"), &[]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{file}: {e}");
        assert!(e.contains(m.to_str().unwrap()), "{file}: {e}");
        for n in needles {
            assert!(e.contains(n), "{file}: error lacks {n:?}: {e}");
        }
    }
}

/// `stereo --ods` turns a plugin's disparity of at most 0 (a subpixel estimate just below 0)
/// into +inf depth where there is stereo, and writes NaN (no estimate) on the rows with k = 0.
#[test]
fn ods_disparities_at_most_zero_are_infinitely_far() {
    if !python_available() {
        return;
    }
    let dir = temp_dir("ext-ods-negative");
    let pano = dir.join("pano");
    let extra = ["--width", "32", "--spp", "1", "--bounces", "0"];
    ods_small_rig(&data("box_room.toml"), &pano, &extra);
    // -0.5 px everywhere (within the pixel of slack below min_disparity 0).
    let m = manifest(
        &dir,
        "below-zero",
        "stereo",
        "import json, struct, sys\nreq = json.load(open(sys.argv[1]))\nw, h = req['width'], req['height']\nopen(req['outputs']['disparity'], 'wb').write(b'Pf\\n%d %d\\n-1.0\\n' % (w, h) + struct.pack('<%df' % (w * h), *([-0.5] * (w * h))))\n",
    );
    let out = dir.join("out");
    rigtrace_ok(&[
        "stereo",
        "--plugin",
        &m,
        "--ods",
        pano.join("color_000000.png").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let truth = Exr::read(&pano.join("000000.exr"));
    let depth = Exr::read(&out.join("depth.exr"));
    let (mut stereo, mut mono) = (0, 0);
    for j in 0..depth.height {
        let k = truth.at("k", 0, j);
        for i in 0..depth.width {
            let d = depth.at("depth", i, j);
            if k > 0.0 {
                stereo += 1;
                assert_eq!(d, f64::INFINITY, "({i}, {j}), k {k}");
            } else {
                mono += 1;
                assert!(d.is_nan(), "({i}, {j}): {d} on a row with k = 0");
            }
        }
    }
    assert!(stereo > 0 && mono > 0, "a weak test");
}
