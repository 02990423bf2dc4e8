//! # rigtrace-renderer
//!
//! The core of rigtrace: scenes, the BVH, the exact camera models of the Jump stitch-metadata
//! format, the integrator, the output files and the rig metadata.
//!
//! ## Conventions (stated once, here; see `shared/spec/jump-ods-math.md`)
//! - **Units**: metres and radians. Degrees appear only in metadata fields whose names say so
//!   and in scene-file fields ending in `_deg`.
//! - **World and camera space** are right-handed. An unrotated camera at the origin looks down
//!   +z, +x points right and **+y points down**. Mesh assets (OBJ, glTF) are y-up and enter the
//!   world through a rotation of 180 degrees about x, `(x, y, z) -> (x, -y, -z)`.
//! - **Pixels**: the top-left corner of the top-left pixel is (0, 0); pixel (i, j) has its centre
//!   at (i + 0.5, j + 0.5). Every truth pass is sampled at exactly that centre.
//! - **Transforms** are named `a_from_b`; camera rotations from the metadata map world to camera
//!   (`camera_from_world`).
//! - Projection math is f64 throughout; pixel values are f32.

// `!(x > 0.0)` is how this crate rejects NaN along with the out-of-range values; keep it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bench;
mod bsdf;
pub mod bvh;
pub mod camera;
pub mod capture;
pub mod census;
pub mod composite;
pub mod depth;
pub mod disparity;
pub mod error;
pub mod film;
pub mod integrate;
pub mod io;
pub mod metadata;
pub mod metrics;
pub mod ods;
pub mod panorama;
pub mod pfm;
pub mod plugin;
pub mod render;
pub mod rigs;
pub mod sampler;
pub mod scene;
#[cfg(test)]
mod scratch;
pub mod truth;

pub use error::{Error, Result};
