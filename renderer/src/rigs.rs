//! The built-in rigs, shipped as metadata files under `scenes/rigs/` and embedded in the
//! binary, and the lookup of a `--rig NAME|FILE` argument.

use std::path::Path;

use crate::error::{Error, Result};
use crate::metadata::RigMetadata;

/// Built-in rigs: (name, metadata JSON). Their calibrations are synthetic, modelled on the real
/// rigs' layout (see `scenes/rigs/README.md`).
pub const BUILT_IN: &[(&str, &str)] = &[
    ("odyssey", include_str!("../../scenes/rigs/odyssey.json")),
    ("halo", include_str!("../../scenes/rigs/halo.json")),
];

/// The rig used when none is named.
pub const DEFAULT_RIG: &str = "odyssey";

/// Loads a built-in rig by name.
pub fn built_in(name: &str) -> Option<RigMetadata> {
    BUILT_IN.iter().find(|(n, _)| *n == name).map(|(n, json)| {
        RigMetadata::from_json_str(json, Path::new(&format!("<built-in rig {n}>")))
            .expect("built-in rigs are valid (checked by tests)")
    })
}

/// Resolves a `--rig` argument: a built-in name, or else a path to a metadata file.
pub fn load(arg: &str) -> Result<RigMetadata> {
    load_option("--rig", arg)
}

/// [`load`] for the command-line option `option` (named in the error), such as `composite
/// --metadata`.
pub fn load_option(option: &str, arg: &str) -> Result<RigMetadata> {
    if let Some(rig) = built_in(arg) {
        return Ok(rig);
    }
    let path = Path::new(arg);
    if !path.exists() {
        let names: Vec<_> = BUILT_IN.iter().map(|(n, _)| *n).collect();
        return Err(Error::Invalid(format!(
            "{option} {arg:?}: not a built-in rig ({}) and no such file",
            names.join(", ")
        )));
    }
    RigMetadata::read(path)
}
