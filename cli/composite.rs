//! `rigtrace composite`: CG objects inserted into a real stitched stereo panorama, correct in
//! both eyes (see `rigtrace_renderer::composite`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use rigtrace_renderer::{
    composite::{self, ColorPanorama, CompositeSettings, DepthPanorama},
    rigs,
    scene::Scene,
};

#[derive(Args)]
pub struct CompositeArgs {
    /// The colour panorama: over-under (left eye on top), 8- or 16-bit PNG or EXR
    #[arg(long)]
    pano: PathBuf,
    /// The depth panorama: Jump inverse depth (8- or 16-bit greyscale PNG) or EXR metres
    #[arg(long)]
    depth: PathBuf,
    /// The rig's Jump metadata file (IPD, distortion delta, coverage, minimum encodable
    /// depth), or a built-in rig's name
    #[arg(long)]
    metadata: String,
    /// The CG objects: a scene .toml or a bare .obj/.gltf/.glb (rig frame: y down, metres)
    #[arg(long)]
    scene: PathBuf,
    /// Output directory (created if missing)
    #[arg(long)]
    out: PathBuf,
    /// Samples per pixel (antialiasing, soft shadows, CG shading)
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..))]
    spp: u32,
    /// Indirect bounces of the CG shading
    #[arg(long, default_value_t = 1)]
    bounces: u32,
    /// Darken the real scene where CG objects block the light (shadow catcher)
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    shadows: String,
    /// Light CG objects with the panorama itself (image-based light)
    #[arg(long = "env-light", default_value = "on", value_parser = ["on", "off"])]
    env_light: String,
    /// Frame number: seeds the samples like `rigtrace ods --frame` and poses moving CG objects
    #[arg(long, default_value_t = 0)]
    frame: u32,
    /// Worker threads [default: all cores]
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(a: CompositeArgs) -> Result<()> {
    crate::set_threads(a.threads)?;
    let rig = rigs::load_option("--metadata", &a.metadata)?;
    let color = ColorPanorama::read(&a.pano)?;
    let depth = DepthPanorama::read(&a.depth, rig.minimum_encodable_depth())?;
    composite::check_inputs(&color, &depth, &rig, std::path::Path::new(&a.metadata))?;
    let clipped = color.clipped_pixels();
    // The panorama lights CG, and its brightest region casts shadows, only with --env-light.
    if clipped > 0 && a.env_light == "on" {
        eprintln!(
            "warning: {}: {clipped} pixels are at the top code, clipped: the image-based light (and with --shadows the shadow catcher's light) takes them as 1 however bright they were; an EXR of linear colour (`rigtrace ods` writes one) keeps them",
            a.pano.display()
        );
    }
    let scene = Scene::load_with(&a.scene, false)?;
    crate::describe_scene(&scene);
    let settings = CompositeSettings {
        spp: a.spp,
        bounces: a.bounces,
        shadows: a.shadows == "on",
        env_light: a.env_light == "on",
        frame: a.frame,
    };
    let rows = color.height as usize;
    let bar = crate::progress_bar(rows, "rows");
    bar.set_message("composite".to_string());
    let stats = composite::composite(&rig, &color, &depth, scene, &settings, &a.out, &|done| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    let secs = stats.time.as_secs_f64();
    eprintln!(
        "composited {}x{} ({} spp) into {} in {:.2} s: {} pixels with CG, {} darkened by CG shadows, {:.1} M rays ({:.1} M/s)",
        color.width,
        color.height,
        a.spp,
        a.out.display(),
        secs,
        stats.cg_pixels,
        stats.shadowed_pixels,
        stats.rays.total() as f64 / 1e6,
        stats.rays.total() as f64 / secs / 1e6
    );
    Ok(())
}
