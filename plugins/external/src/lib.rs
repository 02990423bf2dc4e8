//! # Out-of-process plugins
//!
//! Runs a stitcher or stereo matcher written in any language, following
//! `plugins/PROTOCOL.md`: rigtrace writes the inputs (PFM images) and a `request.json` into a
//! run directory, runs the command named in the plugin's manifest with the request's path as
//! its one argument, waits (killing it past the timeout), keeps its stdout and stderr in the
//! run directory, and checks the outputs it was asked for (present, PFM, right size and
//! channel count). [`ExternalStereo`] and [`ExternalStitcher`] implement the same traits as the
//! built-in plugins, so the rest of rigtrace cannot tell them apart.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rigtrace_renderer::io::RgbImage;
use rigtrace_renderer::panorama::PanoramaKind;
use rigtrace_renderer::pfm::{self, Pfm};
use rigtrace_renderer::plugin::{
    DisparityMap, ParamKind, ParamSpec, Params, PluginInfo, StereoMatcher, StitchInput,
    StitchOutput, Stitcher,
};
use serde_json::{Value, json};

/// The protocol version this host speaks.
pub const PROTOCOL: &str = "rigtrace-plugin/1";

/// What kind of plugin a manifest describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A stitcher.
    Stitcher,
    /// A stereo matcher.
    Stereo,
}

/// A parsed plugin manifest.
#[derive(Clone, Debug)]
pub struct Manifest {
    /// Where the manifest is (the command runs in this directory).
    pub dir: PathBuf,
    /// The command and its leading arguments; the request path is appended.
    pub command: Vec<String>,
    /// Stitcher or stereo matcher.
    pub kind: Kind,
    /// Whether a stitcher wants per-camera depth.
    pub needs_depth: bool,
    /// Name, description and parameters (leaked: they live as long as the process).
    pub info: &'static PluginInfo,
}

fn leak(s: &str) -> &'static str {
    Box::leak(s.to_owned().into_boxed_str())
}

/// The fields a manifest may have (PROTOCOL.md), and those of each of its `params`.
const FIELDS: [&str; 7] = [
    "protocol",
    "kind",
    "name",
    "description",
    "command",
    "needs_depth",
    "params",
];
const PARAM_FIELDS: [&str; 4] = ["name", "type", "default", "doc"];

/// Checks that `v` is an object whose fields are all in `allowed` (a misspelt optional field
/// would otherwise be silently ignored); the error names the first other one.
fn known_fields(v: &Value, allowed: &[&str]) -> Result<(), String> {
    let expected = || allowed.join(", ");
    let Some(fields) = v.as_object() else {
        return Err(format!(
            "expected a JSON object with the fields {} (see plugins/PROTOCOL.md)",
            expected()
        ));
    };
    match fields.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(k) => Err(format!(
            "field `{k}`: not a field of {PROTOCOL} here (expected one of {})",
            expected()
        )),
        None => Ok(()),
    }
}

/// The minor version of a manifest's `protocol` if it is [`PROTOCOL`] (0) or one of its minor
/// versions (`rigtrace-plugin/1.N`: N); `None` otherwise. The major version is what counts.
fn protocol_minor(protocol: &str) -> Option<u32> {
    match protocol.strip_prefix(PROTOCOL)? {
        "" => Some(0),
        minor => {
            let n = minor.strip_prefix('.')?;
            (!n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
                .then(|| n.parse().ok())
                .flatten()
        }
    }
}

/// Reads a manifest (`plugin.json`, see PROTOCOL.md). Errors name the file and the field; a
/// field the protocol does not have is an error too (a misspelt optional one would otherwise
/// be ignored).
pub fn load_manifest(path: &Path) -> Result<Manifest, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    if !v.is_object() {
        return Err(format!(
            "{}: expected a JSON object with the fields {} (see plugins/PROTOCOL.md)",
            path.display(),
            FIELDS.join(", ")
        ));
    }
    let field = |name: &str| -> Result<&Value, String> {
        v.get(name)
            .ok_or_else(|| format!("{}: field `{name}`: missing", path.display()))
    };
    let string = |name: &str| -> Result<String, String> {
        field(name)?
            .as_str()
            .map(str::to_owned)
            .ok_or_else(|| format!("{}: field `{name}`: expected a string", path.display()))
    };
    let protocol = string("protocol")?;
    let Some(minor) = protocol_minor(&protocol) else {
        return Err(format!(
            "{}: field `protocol`: expected {PROTOCOL:?} (or a minor version of it, such as \
             \"{PROTOCOL}.1\"), found {protocol:?}",
            path.display()
        ));
    };
    known_fields(&v, &FIELDS).map_err(|e| {
        // A later minor version may add fields: say so rather than suggest a typo only.
        let newer = if minor > 0 {
            format!(
                "; the manifest asks for {protocol}, and this rigtrace knows only {PROTOCOL}'s \
                 fields: a newer rigtrace may know this one"
            )
        } else {
            String::new()
        };
        format!("{}: {e}{newer}", path.display())
    })?;
    let kind = match string("kind")?.as_str() {
        "stitcher" => Kind::Stitcher,
        "stereo" => Kind::Stereo,
        k => {
            return Err(format!(
                "{}: field `kind`: expected \"stitcher\" or \"stereo\", found {k:?}",
                path.display()
            ));
        }
    };
    let command: Vec<String> = field("command")?
        .as_array()
        .filter(|a| !a.is_empty())
        .and_then(|a| a.iter().map(|s| s.as_str().map(str::to_owned)).collect())
        .ok_or_else(|| {
            format!(
                "{}: field `command`: expected a non-empty array of strings",
                path.display()
            )
        })?;
    let mut params = Vec::new();
    if let Some(list) = v.get("params") {
        let list = list
            .as_array()
            .ok_or_else(|| format!("{}: field `params`: expected an array", path.display()))?;
        for (i, p) in list.iter().enumerate() {
            known_fields(p, &PARAM_FIELDS)
                .map_err(|e| format!("{}: params[{i}]: {e}", path.display()))?;
            let get = |k: &str| {
                p.get(k).and_then(|x| x.as_str()).ok_or_else(|| {
                    format!(
                        "{}: params[{i}]: field `{k}`: expected a string",
                        path.display()
                    )
                })
            };
            let kind = match get("type")? {
                "float" => ParamKind::Float,
                "int" => ParamKind::Int,
                "bool" => ParamKind::Bool,
                "text" => ParamKind::Text,
                t => {
                    return Err(format!(
                        "{}: params[{i}]: field `type`: expected float, int, bool or text, found {t:?}",
                        path.display()
                    ));
                }
            };
            let name = get("name")?;
            if params.iter().any(|q: &ParamSpec| q.name == name) {
                return Err(format!(
                    "{}: params[{i}]: field `name`: {name:?} is declared twice",
                    path.display()
                ));
            }
            params.push(ParamSpec {
                name: leak(name),
                kind,
                default: leak(get("default")?),
                doc: leak(get("doc")?),
            });
        }
    }
    let info = Box::leak(Box::new(PluginInfo {
        name: leak(&string("name")?),
        description: leak(&string("description")?),
        params: Box::leak(params.into_boxed_slice()),
    }));
    // The defaults must parse as their declared types.
    Params::parse(info, &[]).map_err(|e| format!("{}: {e}", path.display()))?;
    let needs_depth = match v.get("needs_depth") {
        None => false,
        Some(b) => b.as_bool().ok_or_else(|| {
            format!(
                "{}: field `needs_depth`: expected true or false, found {b}",
                path.display()
            )
        })?,
    };
    if needs_depth && kind != Kind::Stitcher {
        return Err(format!(
            "{}: field `needs_depth`: only a stitcher's request carries depth, and this \
             manifest's `kind` is \"stereo\"",
            path.display()
        ));
    }
    // Absolute, so that a bare `plugin.json` (parent "") runs in the current directory.
    let absolute = std::path::absolute(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(Manifest {
        dir: absolute.parent().map(Path::to_path_buf).unwrap_or_default(),
        command,
        kind,
        needs_depth,
        info,
    })
}

/// How to run a plugin: where its files go and how long it may take.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The run directory: request, inputs, outputs, stdout and stderr are kept here.
    pub dir: PathBuf,
    /// The plugin is killed past this.
    pub timeout: Duration,
}

impl RunOptions {
    /// The run directory as an absolute path. The plugin runs in its manifest's directory, so
    /// every path it is given must be absolute (PROTOCOL.md), whatever `dir` is relative to.
    fn absolute_dir(&self) -> Result<PathBuf, String> {
        std::path::absolute(&self.dir).map_err(|e| format!("{}: {e}", self.dir.display()))
    }
}

fn params_json(params: &Params) -> Value {
    Value::Object(
        params
            .iter()
            .map(|(k, v)| {
                let j = match v {
                    rigtrace_renderer::plugin::ParamValue::Float(x) => json!(x),
                    rigtrace_renderer::plugin::ParamValue::Int(x) => json!(x),
                    rigtrace_renderer::plugin::ParamValue::Bool(x) => json!(x),
                    rigtrace_renderer::plugin::ParamValue::Text(x) => json!(x),
                };
                (k.to_owned(), j)
            })
            .collect(),
    )
}

/// The last 10 lines of a plugin's stderr, and at most their last 4000 bytes.
fn tail(path: &Path) -> String {
    const MAX: usize = 4000;
    let bytes = std::fs::read(path).unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes);
    let lines: Vec<&str> = text.lines().collect();
    let tail = lines[lines.len().saturating_sub(10)..].join("\n");
    if tail.len() <= MAX {
        return tail;
    }
    let mut start = tail.len() - MAX;
    while !tail.is_char_boundary(start) {
        start += 1;
    }
    format!("[...] {}", &tail[start..])
}

/// Writes `request`, runs the plugin on it and waits; errors say how it failed and where its
/// stderr is.
fn run(manifest: &Manifest, opts: &RunOptions, request: &Value) -> Result<(), String> {
    let dir = opts.absolute_dir()?;
    let req_path = dir.join("request.json");
    let text = serde_json::to_string_pretty(request).expect("plain JSON");
    rigtrace_renderer::io::write_atomic(&req_path, text.as_bytes()).map_err(|e| e.to_string())?;
    let (out_path, err_path) = (dir.join("stdout.txt"), dir.join("stderr.txt"));
    let open = |p: &Path| std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()));
    let mut child = Command::new(&manifest.command[0])
        .args(&manifest.command[1..])
        .arg(&req_path)
        .current_dir(&manifest.dir)
        .stdin(Stdio::null())
        .stdout(open(&out_path)?)
        .stderr(open(&err_path)?)
        .spawn()
        .map_err(|e| {
            format!(
                "cannot run {:?} (in {}): {e}",
                manifest.command,
                manifest.dir.display()
            )
        })?;
    // No deadline if the timeout reaches past what an Instant can hold.
    let deadline = Instant::now().checked_add(opts.timeout);
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) => {}
            Err(e) => {
                kill_tree(&mut child);
                return Err(format!("cannot wait for it: {e}; killed it"));
            }
        }
        if deadline.is_some_and(|d| Instant::now() >= d) {
            kill_tree(&mut child);
            return Err(format!(
                "killed after the timeout of {:.1} s; its stderr is kept in {}",
                opts.timeout.as_secs_f64(),
                err_path.display()
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    if !status.success() {
        return Err(with_stderr(format!("exited with {status}"), &dir));
    }
    Ok(())
}

/// `problem`, then where the plugin's stderr is kept (in run directory `dir`) and its tail.
fn with_stderr(problem: String, dir: &Path) -> String {
    let err_path = dir.join("stderr.txt");
    format!(
        "{problem}; its stderr is kept in {}:\n{}",
        err_path.display(),
        tail(&err_path)
    )
}

/// Kills a timed-out plugin and, on Linux, every process descended from it (a plugin that is
/// a shell script runs its program as a grandchild, which `Child::kill` does not reach). A
/// process that left the tree (a double fork re-parents it to init) is not found.
fn kill_tree(child: &mut std::process::Child) {
    #[cfg(target_os = "linux")]
    {
        let signal = |pid: u32, sig: libc::c_int| {
            // SAFETY: kill(2) takes plain integers and touches no memory of ours; a pid that
            // has already exited gives ESRCH, which is ignored.
            unsafe {
                libc::kill(pid as libc::pid_t, sig);
            }
        };
        // Stop the tree first, rescanning until no new process appears, so that none can
        // start another between the scan and the kill.
        let mut stopped = vec![child.id()];
        signal(child.id(), libc::SIGSTOP);
        loop {
            let new: Vec<u32> = descendants(child.id())
                .into_iter()
                .filter(|p| !stopped.contains(p))
                .collect();
            if new.is_empty() {
                break;
            }
            for &pid in &new {
                signal(pid, libc::SIGSTOP);
            }
            stopped.extend(new);
        }
        for &pid in stopped.iter().rev() {
            signal(pid, libc::SIGKILL);
        }
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Every process below `root` in the parent tree of /proc, children before grandchildren.
#[cfg(target_os = "linux")]
fn descendants(root: u32) -> Vec<u32> {
    let mut parent_of = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // "pid (comm) state ppid ...": comm may hold spaces and parentheses, so the fields
        // are counted from the last ')'.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if let Some(ppid) = ppid {
            parent_of.push((pid, ppid));
        }
    }
    let mut found = vec![root];
    let mut k = 0;
    while k < found.len() {
        let p = found[k];
        found.extend(parent_of.iter().filter(|(_, pp)| *pp == p).map(|(c, _)| *c));
        k += 1;
    }
    found.split_off(1)
}

/// Reads an output the plugin was asked to write into the run directory `dir` and checks its
/// size and channels; an error points at the plugin's stderr.
fn read_output(
    what: &str,
    dir: &Path,
    path: &Path,
    (w, h, channels): (u32, u32, u32),
) -> Result<Pfm, String> {
    let read = || {
        if !path.exists() {
            return Err(format!(
                "exited 0 but did not write its {what} ({})",
                path.display()
            ));
        }
        let img = pfm::read(path).map_err(|e| format!("its {what}: {e}"))?;
        if (img.width, img.height, img.channels) != (w, h, channels) {
            return Err(format!(
                "its {what} {} is {}x{} with {} channel(s), expected {w}x{h} with {channels}",
                path.display(),
                img.width,
                img.height,
                img.channels
            ));
        }
        Ok(img)
    };
    read().map_err(|e| with_stderr(e, dir))
}

fn rgb_pfm(img: &RgbImage) -> Pfm {
    Pfm {
        width: img.width,
        height: img.height,
        channels: 3,
        data: img.pixels.iter().flatten().copied().collect(),
    }
}

/// An external stereo matcher.
pub struct ExternalStereo {
    /// Its manifest.
    pub manifest: Manifest,
    /// How to run it.
    pub options: RunOptions,
}

impl StereoMatcher for ExternalStereo {
    fn info(&self) -> &'static PluginInfo {
        self.manifest.info
    }

    fn match_pair(
        &self,
        pair: &rigtrace_renderer::plugin::StereoPair,
        params: &Params,
    ) -> Result<DisparityMap, String> {
        let d = &self.options.absolute_dir()?;
        let (left, right, out) = (
            d.join("left.pfm"),
            d.join("right.pfm"),
            d.join("disparity.pfm"),
        );
        let _ = std::fs::remove_file(&out);
        pfm::write(&left, &rgb_pfm(&pair.left)).map_err(|e| e.to_string())?;
        pfm::write(&right, &rgb_pfm(&pair.right)).map_err(|e| e.to_string())?;
        let (w, h) = (pair.left.width, pair.left.height);
        let request = json!({
            "protocol": PROTOCOL,
            "kind": "stereo",
            "params": params_json(params),
            "left": left, "right": right,
            "width": w, "height": h,
            "min_disparity": pair.min_disparity, "max_disparity": pair.max_disparity,
            "wrap": pair.wrap,
            "outputs": {"disparity": out},
        });
        run(&self.manifest, &self.options, &request)?;
        let img = read_output("disparity", d, &out, (w, h, 1))?;
        Ok(DisparityMap {
            width: w,
            height: h,
            disparity: img.data,
        })
    }
}

/// An external stitcher.
pub struct ExternalStitcher {
    /// Its manifest.
    pub manifest: Manifest,
    /// How to run it.
    pub options: RunOptions,
}

impl Stitcher for ExternalStitcher {
    fn info(&self) -> &'static PluginInfo {
        self.manifest.info
    }

    fn needs_depth(&self) -> bool {
        self.manifest.needs_depth
    }

    fn stitch(&self, input: &StitchInput, params: &Params) -> Result<StitchOutput, String> {
        let d = &self.options.absolute_dir()?;
        let mut cameras = Vec::new();
        for v in input.views {
            let c = v.camera.intrinsics();
            // A directory per camera, so that no camera name can meet another's files or the
            // run's own (a camera named `color`).
            let cam_dir = d.join("cameras").join(v.camera.name());
            std::fs::create_dir_all(&cam_dir).map_err(|e| format!("{}: {e}", cam_dir.display()))?;
            let color = cam_dir.join("color.pfm");
            pfm::write(&color, &rgb_pfm(&v.color)).map_err(|e| e.to_string())?;
            let distance = match &v.distance {
                Some(dist) => {
                    let p = cam_dir.join("distance.pfm");
                    pfm::write(
                        &p,
                        &Pfm {
                            width: v.color.width,
                            height: v.color.height,
                            channels: 1,
                            data: dist.clone(),
                        },
                    )
                    .map_err(|e| e.to_string())?;
                    json!(p)
                }
                None => Value::Null,
            };
            cameras.push(json!({
                "name": v.camera.name(),
                "position": v.camera.position().to_array(),
                "orientation": v.camera.orientation().to_array(),
                "projection_type": v.camera.projection().name(),
                "image_size": c.image_size,
                "principal_point": c.principal_point,
                "radial_distortion": c.radial_distortion,
                "focal_length": c.focal_length,
                "color": color,
                "distance": distance,
            }));
        }
        let p = input.panorama;
        let (w, h) = p.image_size();
        let b = p.bands();
        let (color_out, depth_out) = (d.join("color.pfm"), d.join("depth.pfm"));
        let _ = std::fs::remove_file(&color_out);
        let _ = std::fs::remove_file(&depth_out);
        let request = json!({
            "protocol": PROTOCOL,
            "kind": "stitcher",
            "params": params_json(params),
            "cameras": cameras,
            "panorama": {
                "projection": if p.kind() == PanoramaKind::Ods { "ods" } else { "mono" },
                "width": w, "height": h, "eye_width": p.width(), "eye_height": p.eye_height(),
                "ipd_m": 2.0 * p.r(), "delta_m": p.delta(),
                "pole_bands_deg": {"a": b.a, "b": b.b, "c": b.c, "d": b.d},
                "pole_ramp": format!("{:?}", rigtrace_renderer::panorama::RAMP_SHAPE).to_lowercase(),
            },
            "outputs": {"color": color_out, "depth": depth_out},
        });
        run(&self.manifest, &self.options, &request)?;
        let color = read_output("colour panorama", d, &color_out, (w, h, 3))?;
        let depth = if depth_out.exists() {
            Some(read_output("depth panorama", d, &depth_out, (w, h, 1))?.data)
        } else {
            None
        };
        let pixels = color
            .data
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        Ok(StitchOutput {
            color: RgbImage {
                width: w,
                height: h,
                pixels,
            },
            depth,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes `json` as a manifest in a fresh directory and loads it.
    fn load(name: &str, json: &str) -> (String, Result<Manifest, String>) {
        let dir =
            std::env::temp_dir().join(format!("rigtrace-manifest-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("plugin.json");
        std::fs::write(&path, json).unwrap();
        let loaded = load_manifest(&path);
        std::fs::remove_dir_all(&dir).unwrap();
        (path.display().to_string(), loaded)
    }

    fn manifest(extra: &str) -> String {
        format!(
            r#"{{"protocol": "rigtrace-plugin/1", "kind": "stitcher", "name": "n",
                "description": "d", "command": ["true"]{extra}}}"#
        )
    }

    #[test]
    fn a_manifest_with_every_field_loads() {
        let json = manifest(
            r#", "needs_depth": true,
               "params": [{"name": "r", "type": "int", "default": "2", "doc": "radius"}]"#,
        );
        let (_, m) = load("full", &json);
        let m = m.unwrap();
        assert_eq!((m.kind, m.needs_depth), (Kind::Stitcher, true));
        assert_eq!(m.command, vec!["true".to_string()]);
        assert_eq!(m.info.params.len(), 1);
        assert_eq!(
            (m.info.params[0].name, m.info.params[0].default),
            ("r", "2")
        );
    }

    /// Each bad manifest is refused with an error that names the file and what is wrong.
    #[test]
    fn unknown_fields_and_wrong_versions_are_refused() {
        let stereo = manifest("").replace("stitcher", "stereo");
        let cases = [
            (
                "typo",
                manifest(r#", "needs_dpeth": true"#),
                "field `needs_dpeth`",
            ),
            (
                "param-typo",
                manifest(
                    r#", "params": [{"name": "r", "type": "int", "default": "2", "docs": "x"}]"#,
                ),
                "params[0]: field `docs`",
            ),
            (
                "param-not-object",
                manifest(r#", "params": ["r"]"#),
                "params[0]: expected a JSON object",
            ),
            ("not-object", "[1, 2]".to_string(), "expected a JSON object"),
            (
                "major-10",
                manifest("").replace("rigtrace-plugin/1", "rigtrace-plugin/10"),
                "\"rigtrace-plugin/10\"",
            ),
            (
                "major-2",
                manifest("").replace("rigtrace-plugin/1", "rigtrace-plugin/2.0"),
                "\"rigtrace-plugin/2.0\"",
            ),
            (
                "trailing-dot",
                manifest("").replace("rigtrace-plugin/1", "rigtrace-plugin/1."),
                "\"rigtrace-plugin/1.\"",
            ),
            (
                "stereo-depth",
                stereo.replace("[\"true\"]", "[\"true\"], \"needs_depth\": true"),
                "field `needs_depth`",
            ),
        ];
        for (name, json, needle) in cases {
            let (path, m) = load(name, &json);
            let e = m.err().unwrap_or_else(|| panic!("{name}: accepted"));
            assert!(e.starts_with(&path), "{name}: {e}");
            assert!(e.contains(needle), "{name}: {e} lacks {needle:?}");
        }
    }

    #[test]
    fn minor_versions_of_the_protocol_are_spoken() {
        for (protocol, ok) in [
            ("rigtrace-plugin/1", Some(0)),
            ("rigtrace-plugin/1.0", Some(0)),
            ("rigtrace-plugin/1.12", Some(12)),
            ("rigtrace-plugin/1.2.3", None),
            ("rigtrace-plugin/10", None),
            ("rigtrace-plugin/1a", None),
            ("rigtrace-plugin/1.x", None),
            ("rigtrace-plugin/1.", None),
            ("rigtrace-plugin/", None),
            ("rigtrace/1", None),
        ] {
            assert_eq!(protocol_minor(protocol), ok, "{protocol}");
        }
        let (_, m) = load("minor", &manifest("").replace("plugin/1", "plugin/1.3"));
        assert!(m.is_ok(), "{m:?}");
        // A field this rigtrace does not know, in a manifest of a later minor version: the
        // error says that a newer rigtrace may know it.
        let json = manifest(r#", "needs_normals": true"#).replace("plugin/1", "plugin/1.3");
        let (path, m) = load("minor-field", &json);
        let e = m.unwrap_err();
        assert!(e.starts_with(&path), "{e}");
        assert!(
            e.contains("field `needs_normals`") && e.contains("a newer rigtrace may know"),
            "{e}"
        );
    }
}
