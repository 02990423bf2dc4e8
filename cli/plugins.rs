//! The plugin registry: every built-in plugin, one line each, and external plugins by their
//! manifest (`--plugin path/to/plugin.json`, see plugins/PROTOCOL.md).

use std::ops::Deref;
use std::path::Path;
use std::time::Duration;

use rigtrace_external::{ExternalStereo, ExternalStitcher, Kind, RunOptions, load_manifest};

use rigtrace_renderer::plugin::{PluginInfo, StereoMatcher, Stitcher};

/// Stitchers, by `--plugin` name.
pub const STITCHERS: &[&dyn Stitcher] = &[
    &rigtrace_fixed_depth::FixedDepth,
    &rigtrace_depth_reproject::DepthReproject,
    &rigtrace_sweep::Sweep,
];

/// Stereo matchers, by `--plugin` name.
pub const STEREO: &[&dyn StereoMatcher] = &[&rigtrace_block_match::BlockMatch, &rigtrace_sgm::Sgm];

fn find<T: ?Sized>(
    kind: &str,
    list: &[&'static T],
    info: impl Fn(&T) -> &'static PluginInfo,
    name: &str,
) -> anyhow::Result<&'static T> {
    list.iter()
        .copied()
        .find(|p| info(p).name == name)
        .ok_or_else(|| {
            let known: Vec<_> = list.iter().map(|p| info(p).name).collect();
            anyhow::anyhow!(
                "--plugin {name:?}: no such {kind} (there are: {})",
                known.join(", ")
            )
        })
}

/// The stitcher called `name` (or described by the manifest `name`), or an error listing the
/// known ones. External plugins keep their files in `run_dir`.
pub fn stitcher(
    name: &str,
    run_dir: &Path,
    timeout: Duration,
) -> anyhow::Result<Found<dyn Stitcher>> {
    if is_manifest(name) {
        let (manifest, options) = external(name, Kind::Stitcher, run_dir, timeout)?;
        return Ok(Found::External(Box::new(ExternalStitcher {
            manifest,
            options,
        })));
    }
    find("stitcher", STITCHERS, |p| p.info(), name).map(Found::BuiltIn)
}

/// A plugin found by name: built in, or run out of process.
pub enum Found<T: ?Sized + 'static> {
    /// One of the registry's.
    BuiltIn(&'static T),
    /// An external plugin's adapter.
    External(Box<T>),
}

impl<T: ?Sized> Deref for Found<T> {
    type Target = T;
    fn deref(&self) -> &T {
        match self {
            Found::BuiltIn(p) => p,
            Found::External(p) => p,
        }
    }
}

impl<T: ?Sized> Found<T> {
    /// What ends an error about the plugin's results: for an external plugin, where its
    /// request, outputs and stderr are kept (`run_dir`); nothing for a built-in one.
    pub fn files_note(&self, run_dir: &Path) -> String {
        match self {
            Found::BuiltIn(_) => String::new(),
            Found::External(_) => format!(
                "; its request, outputs and stderr are in {}",
                run_dir.display()
            ),
        }
    }
}

/// The `--timeout` argument as a duration (a positive, finite number of seconds; one too
/// large for a `Duration` is the longest, in effect no limit).
pub fn timeout(secs: f64) -> anyhow::Result<Duration> {
    if !(secs.is_finite() && secs > 0.0) {
        anyhow::bail!("--timeout {secs}: expected a positive number of seconds");
    }
    Ok(Duration::try_from_secs_f64(secs).unwrap_or(Duration::MAX))
}

/// Whether a `--plugin` value names an external plugin's manifest.
fn is_manifest(name: &str) -> bool {
    name.ends_with(".json")
}

fn external(
    name: &str,
    want: Kind,
    run_dir: &Path,
    timeout: Duration,
) -> anyhow::Result<(rigtrace_external::Manifest, RunOptions)> {
    let m = load_manifest(Path::new(name)).map_err(anyhow::Error::msg)?;
    if m.kind != want {
        anyhow::bail!(
            "--plugin {name}: the manifest describes a {:?} plugin, this command runs a {want:?}",
            m.kind
        );
    }
    std::fs::create_dir_all(run_dir).map_err(|e| anyhow::anyhow!("{}: {e}", run_dir.display()))?;
    Ok((
        m,
        RunOptions {
            dir: run_dir.to_path_buf(),
            timeout,
        },
    ))
}

/// The stereo matcher called `name` (or described by the manifest `name`), or an error listing
/// the known ones. External plugins keep their files in `run_dir`.
pub fn stereo(
    name: &str,
    run_dir: &Path,
    timeout: Duration,
) -> anyhow::Result<Found<dyn StereoMatcher>> {
    if is_manifest(name) {
        let (manifest, options) = external(name, Kind::Stereo, run_dir, timeout)?;
        return Ok(Found::External(Box::new(ExternalStereo {
            manifest,
            options,
        })));
    }
    find("stereo matcher", STEREO, |p| p.info(), name).map(Found::BuiltIn)
}

fn print(info: &PluginInfo) {
    println!("  {:<16} {}", info.name, info.description);
    for s in info.params {
        println!(
            "      {:<14} {:<6} default {:<8} {}",
            s.name,
            format!("{:?}", s.kind).to_lowercase(),
            s.default,
            s.doc
        );
    }
}

/// Prints every plugin with its parameters (`rigtrace plugins`).
pub fn list() {
    println!("stitchers (rigtrace stitch --plugin NAME [--param key=value ...]):");
    for p in STITCHERS {
        print(p.info());
    }
    println!("stereo matchers (rigtrace stereo --plugin NAME [--param key=value ...]):");
    for p in STEREO {
        print(p.info());
    }
}
