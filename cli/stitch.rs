//! `rigtrace stitch`: run a stitcher on a `rigtrace capture` directory and write the same files
//! as `rigtrace ods`, so that a stitch and a truth render compare directory to directory.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use rigtrace_renderer::{
    capture::read_capture,
    depth,
    io::{ExrChannel, write_exr, write_png_srgb},
    plugin::{Params, StitchInput},
};

#[derive(Args)]
pub struct StitchArgs {
    /// The stitcher: a built-in's name (`rigtrace plugins` lists them) or an external plugin's
    /// manifest (`path/to/plugin.json`, see plugins/PROTOCOL.md)
    #[arg(long)]
    plugin: String,
    /// A directory written by `rigtrace capture`
    #[arg(long)]
    capture: PathBuf,
    /// Output directory
    #[arg(long)]
    out: PathBuf,
    /// Frame of the capture to stitch
    #[arg(long, default_value_t = 0)]
    frame: u32,
    #[command(flatten)]
    panorama: crate::PanoramaArgs,
    /// Plugin parameters, key=value (repeatable)
    #[arg(long = "param")]
    params: Vec<String>,
    /// Seconds an external plugin may run before it is killed
    #[arg(long, default_value_t = 600.0)]
    timeout: f64,
}

pub fn run(a: StitchArgs) -> Result<()> {
    if let (Ok(out), Ok(capture)) = (a.out.canonicalize(), a.capture.canonicalize())
        && out == capture
    {
        bail!(
            "--out {}: that is the capture's directory, whose rig.json the stitch would replace; expected another directory",
            a.out.display()
        );
    }
    let run_dir = a.out.join("plugin-run");
    let plugin =
        crate::plugins::stitcher(&a.plugin, &run_dir, crate::plugins::timeout(a.timeout)?)?;
    let params = Params::parse(plugin.info(), &a.params).map_err(anyhow::Error::msg)?;
    let (rig, views) = read_capture(&a.capture, a.frame, plugin.needs_depth())?;
    let (rig, pano) = a.panorama.resolve(rig)?;
    let start = std::time::Instant::now();
    let result = plugin
        .stitch(
            &StitchInput {
                views: &views,
                panorama: &pano,
            },
            &params,
        )
        .map_err(|e| anyhow::anyhow!("plugin {}: {e}", plugin.info().name))?;
    let secs = start.elapsed().as_secs_f64();
    let (w, h) = pano.image_size();
    if (result.color.width, result.color.height) != (w, h)
        || result.color.pixels.len() != (w * h) as usize
    {
        bail!(
            "plugin {} returned a {}x{} panorama, {w}x{h} was requested",
            plugin.info().name,
            result.color.width,
            result.color.height
        );
    }
    if result
        .depth
        .as_ref()
        .is_some_and(|d| d.len() != (w * h) as usize)
    {
        bail!(
            "plugin {} returned a depth panorama of the wrong size",
            plugin.info().name
        );
    }
    let name = plugin.info().name;
    let at = |k: usize| (k % w as usize, k / w as usize);
    if let Some(k) = result
        .color
        .pixels
        .iter()
        .position(|c| !c.iter().all(|v| v.is_finite()))
    {
        bail!(
            "plugin {name} returned colour {:?} at pixel {:?}; expected finite linear RGB{}",
            result.color.pixels[k],
            at(k),
            plugin.files_note(&run_dir)
        );
    }
    if let Some((k, d)) = result.depth.iter().flatten().enumerate().find(|(_, d)| {
        // +inf (and NaN) mark unknown depth; anything else must be a distance.
        !(**d > 0.0 || d.is_nan())
    }) {
        bail!(
            "plugin {name} returned a depth of {d} at pixel {:?}; expected metres > 0, or +inf where unknown{}",
            at(k),
            plugin.files_note(&run_dir)
        );
    }
    let f = a.frame;
    // The outputs are put in place together once all are written (io::OutputSet).
    let outputs = rigtrace_renderer::io::OutputSet::begin(&a.out);
    rig.write(&a.out.join("rig.json"))?;
    write_png_srgb(
        &a.out.join(format!("color_{f:06}.png")),
        w,
        h,
        &result.color.pixels,
    )?;
    let mut channels = vec![
        ExrChannel::component("R", &result.color.pixels, 0),
        ExrChannel::component("G", &result.color.pixels, 1),
        ExrChannel::component("B", &result.color.pixels, 2),
    ];
    if result.depth.is_none() {
        // A depth PNG of an earlier stitch with depth would pass for this one's.
        outputs.remove_at_commit(&a.out.join(format!("depth_{f:06}.png")));
    }
    if let Some(d) = &result.depth {
        depth::write_png16(
            &a.out.join(format!("depth_{f:06}.png")),
            w,
            h,
            d,
            rig.minimum_encodable_depth(),
        )?;
        channels.push(ExrChannel::f32("depth", d));
    }
    write_exr(&a.out.join(format!("{f:06}.exr")), w, h, channels)?;
    outputs.commit()?;
    eprintln!(
        "{}: stitched {} cameras into a {w}x{h} {} panorama in {secs:.2} s{}; wrote {}",
        plugin.info().name,
        views.len(),
        a.panorama.projection,
        if result.depth.is_some() {
            " with depth"
        } else {
            ""
        },
        a.out.display()
    );
    Ok(())
}
