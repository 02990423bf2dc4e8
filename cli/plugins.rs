//! The plugin registry: every built-in plugin, one line each.

use rigtrace_renderer::plugin::{PluginInfo, StereoMatcher, Stitcher};

/// Stitchers, by `--plugin` name.
pub const STITCHERS: &[&dyn Stitcher] = &[
    &rigtrace_fixed_depth::FixedDepth,
    &rigtrace_depth_reproject::DepthReproject,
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

/// The stitcher called `name`, or an error listing the known ones.
pub fn stitcher(name: &str) -> anyhow::Result<&'static dyn Stitcher> {
    find("stitcher", STITCHERS, |p| p.info(), name)
}

/// The stereo matcher called `name`, or an error listing the known ones.
pub fn stereo(name: &str) -> anyhow::Result<&'static dyn StereoMatcher> {
    find("stereo matcher", STEREO, |p| p.info(), name)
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
