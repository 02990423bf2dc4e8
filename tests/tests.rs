//! End-to-end tests of the `rigtrace` binary (one test binary; modules by topic).

mod common;

mod capture;
mod composite;
mod default_scene;
mod eval;
mod external;
mod inputs;
mod ods;
mod shading;
mod stereo;
mod stitch;
