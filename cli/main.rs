//! `rigtrace`: ground truth for 360-degree stereo camera rigs.

mod composite;
mod eval;
mod plugins;
mod stereo;
mod stitch;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use rigtrace_renderer::{
    bench,
    bvh::{BuildPhases, Bvh},
    capture,
    io::ExrCompression,
    metadata::RigMetadata,
    ods,
    panorama::{Panorama, PanoramaKind},
    render::{Progress, RenderSettings, Sensor, Stats, tile_count},
    rigs,
    scene::Scene,
};

#[derive(Parser)]
#[command(
    name = "rigtrace",
    version,
    about = "Ground-truth ray tracer for 360-degree stereo camera rigs"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render what every camera of a rig records, with per-pixel truth (distance, Z, normals,
    /// object ids, valid mask) and the rig's metadata.
    Capture(CaptureArgs),
    /// Render the ground-truth panorama a perfect stitcher would make: distorted ODS
    /// over-under (left eye on top) or mono equirect, with depth, disparity and k.
    Ods(OdsArgs),
    /// Stitch a rig capture into a panorama with a stitcher plugin; writes the same files as
    /// `rigtrace ods`.
    Stitch(stitch::StitchArgs),
    /// Estimate disparity with a stereo plugin: a rectified pair, or the two eyes of an ODS
    /// panorama (then also depth).
    Stereo(stereo::StereoArgs),
    /// Score a result against the truth: PSNR, SSIM, WS-PSNR, depth and disparity errors,
    /// heatmaps and a self-contained report.html.
    Eval(eval::EvalArgs),
    /// Insert CG objects into a real stitched stereo panorama using its depth map: hidden behind
    /// nearer real things, lit by the panorama, casting shadows on the real scene.
    Composite(composite::CompositeArgs),
    /// List the plugins (stitchers, stereo matchers) and their parameters.
    Plugins,
    /// Measure BVH build time and ray throughput.
    Bench(BenchArgs),
    /// List the built-in rigs and camera projection types.
    Rigs,
}

#[derive(Args)]
struct SceneRig {
    /// Scene: a scene .toml file, a bare .obj/.gltf/.glb mesh, or room:N (the benchmark's
    /// generated room of about N triangles, at least about 5.3 k, e.g. room:100k) [default:
    /// the built-in room]
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Rig: a built-in name (odyssey, halo) or a Jump metadata .json file
    #[arg(long, default_value = rigs::DEFAULT_RIG)]
    rig: String,
}

#[derive(Args)]
struct RenderArgs {
    /// Output directory (created if missing)
    #[arg(long)]
    out: PathBuf,
    /// Colour samples per pixel
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..))]
    spp: u32,
    /// Indirect bounces (0 = direct lighting only)
    #[arg(long, default_value_t = 1)]
    bounces: u32,
    /// Frame number: time = frame / frames_per_second (names the files, seeds the sampler)
    #[arg(long, conflicts_with = "frames")]
    frame: Option<u32>,
    /// A frame range A..B (both included)
    #[arg(long)]
    frames: Option<String>,
    /// Worker threads [default: all cores]
    #[arg(long)]
    threads: Option<usize>,
    /// Compression of the EXR files, all lossless: zip is small; none writes fastest, at 3 to
    /// 4 times zip's size (a 2048 ODS frame: 201 MB instead of 56 MB)
    #[arg(long, value_enum, default_value_t = ExrCompressionArg::Zip)]
    exr_compression: ExrCompressionArg,
}

/// The CLI spelling of [`ExrCompression`].
#[derive(Clone, Copy, clap::ValueEnum)]
pub(crate) enum ExrCompressionArg {
    Zip,
    Piz,
    Rle,
    None,
}

impl From<ExrCompressionArg> for ExrCompression {
    fn from(a: ExrCompressionArg) -> Self {
        match a {
            ExrCompressionArg::Zip => ExrCompression::Zip,
            ExrCompressionArg::Piz => ExrCompression::Piz,
            ExrCompressionArg::Rle => ExrCompression::Rle,
            ExrCompressionArg::None => ExrCompression::None,
        }
    }
}

impl RenderArgs {
    fn settings(&self) -> RenderSettings {
        RenderSettings {
            spp: self.spp,
            bounces: self.bounces,
            exr_compression: self.exr_compression.into(),
        }
    }

    fn frame_list(&self) -> Result<Vec<u32>> {
        match (&self.frames, self.frame) {
            (Some(r), _) => {
                let (a, b) = r
                    .split_once("..")
                    .with_context(|| format!("--frames {r:?}: expected A..B, e.g. 0..47"))?;
                let parse = |s: &str| -> Result<u32> {
                    s.trim()
                        .parse()
                        .with_context(|| format!("--frames {r:?}: {s:?} is not a frame number"))
                };
                let (a, b) = (parse(a)?, parse(b.trim_start_matches('='))?);
                if b < a {
                    bail!("--frames {r:?}: the last frame comes before the first");
                }
                // A typo such as 0..4000000000 would otherwise allocate gigabytes first.
                const MAX_FRAMES: u32 = 1_000_000;
                if b - a >= MAX_FRAMES {
                    bail!(
                        "--frames {r:?}: {} frames; expected at most {MAX_FRAMES} in one run",
                        u64::from(b - a) + 1
                    );
                }
                Ok((a..=b).collect())
            }
            (None, f) => Ok(vec![f.unwrap_or(0)]),
        }
    }
}

#[derive(Args)]
struct CaptureArgs {
    #[command(flatten)]
    input: SceneRig,
    #[command(flatten)]
    render: RenderArgs,
    /// Only these cameras (comma-separated names)
    #[arg(long, value_delimiter = ',')]
    cameras: Option<Vec<String>>,
}

#[derive(Args)]
struct OdsArgs {
    #[command(flatten)]
    input: SceneRig,
    #[command(flatten)]
    render: RenderArgs,
    #[command(flatten)]
    panorama: PanoramaArgs,
}

/// The panorama requested from `rigtrace ods` and `rigtrace stitch`.
#[derive(Args)]
pub struct PanoramaArgs {
    /// Eye width W: each eye is W x W/2, the over-under file W x W
    #[arg(long, default_value_t = 2048)]
    pub width: u32,
    /// ods (distorted omnidirectional stereo) or mono (one equirect from the rig centre)
    #[arg(long, default_value = "ods", value_parser = ["ods", "mono"])]
    pub projection: String,
    /// Interpupillary distance in metres [default: the rig's]
    #[arg(long)]
    pub ipd: Option<f64>,
    /// Distortion delta in metres, 0 for ideal ODS [default: the rig's]
    #[arg(long)]
    pub delta: Option<f64>,
}

impl PanoramaArgs {
    /// The rig with `--ipd`/`--delta` applied, and the panorama they and `--width` and
    /// `--projection` ask for.
    pub fn resolve(&self, rig: RigMetadata) -> Result<(RigMetadata, Panorama)> {
        let rig = rig.with_stereo(
            self.ipd.unwrap_or(rig.ipd()),
            self.delta.unwrap_or(rig.distortion_delta()),
        )?;
        let kind = if self.projection == "mono" {
            PanoramaKind::Mono
        } else {
            PanoramaKind::Ods
        };
        let panorama = Panorama::new(
            kind,
            self.width,
            rig.ipd(),
            rig.distortion_delta(),
            rig.coverage(),
        )
        .map_err(anyhow::Error::msg)?;
        Ok((rig, panorama))
    }
}

#[derive(Args)]
struct BenchArgs {
    /// Measure this scene (.toml, a bare mesh, or room:N) instead of the fixed suite
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Rays to measure: mono (equirect from the centre), ods (the over-under pair) or fisheye
    /// (every camera of --rig) [default: all three]
    #[arg(long, value_parser = ["mono", "ods", "fisheye"])]
    projection: Option<String>,
    /// Rig for the fisheye case and the ODS parameters
    #[arg(long, default_value = rigs::DEFAULT_RIG)]
    rig: String,
    /// Eye width of the mono and ODS cases (mono: W x W/2; ODS: W x W)
    #[arg(long, default_value_t = 4096)]
    width: u32,
    /// Worker threads [default: all cores]
    #[arg(long)]
    threads: Option<usize>,
    /// Samples per pixel of the full render
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    spp: u32,
    /// Bounces of the full render
    #[arg(long, default_value_t = 0)]
    bounces: u32,
    /// Repetitions per measurement (best and median are reported)
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    repeat: u32,
    /// Skip the full (shaded) render: traversal only
    #[arg(long)]
    no_render: bool,
    /// Print JSON instead of a table
    #[arg(long)]
    json: bool,
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Capture(a) => run_capture(a),
        Command::Ods(a) => run_ods(a),
        Command::Stitch(a) => stitch::run(a),
        Command::Stereo(a) => stereo::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Composite(a) => composite::run(a),
        Command::Plugins => {
            plugins::list();
            Ok(())
        }
        Command::Bench(a) => run_bench(a),
        Command::Rigs => run_rigs(),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

pub(crate) fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        if n == 0 {
            bail!("--threads: expected at least 1");
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("setting up the thread pool")?;
    }
    Ok(())
}

fn load_scene(path: Option<&Path>) -> Result<Scene> {
    Ok(match path {
        Some(p) => match generated_room(p)? {
            Some(scene) => scene,
            None => Scene::load(p)?,
        },
        None => Scene::default_scene()?,
    })
}

/// `room:N` (N triangles, with an optional k or M suffix, e.g. `room:100k`): the benchmark's
/// generated closed room instead of a file.
fn generated_room(path: &Path) -> Result<Option<Scene>> {
    let Some(spec) = path.to_str().and_then(|s| s.strip_prefix("room:")) else {
        return Ok(None);
    };
    let (digits, scale) = match spec.chars().last() {
        Some('k' | 'K') => (&spec[..spec.len() - 1], 1_000),
        Some('m' | 'M') => (&spec[..spec.len() - 1], 1_000_000),
        _ => (spec, 1),
    };
    const MAX: usize = 20_000_000;
    let n: usize = digits
        .parse()
        .ok()
        .and_then(|n: usize| n.checked_mul(scale))
        .filter(|n| (1..=MAX).contains(n))
        .with_context(|| {
            format!(
                "--scene room:{spec}: expected room:N with N from 1 to {MAX} triangles, e.g. room:100k or room:1M"
            )
        })?;
    Ok(Some(bench::generated_room(n)))
}

pub(crate) fn progress_bar(total: usize, unit: &str) -> ProgressBar {
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} [{{elapsed_precise}}] {{bar:40}} {{pos}}/{{len}} {unit}, {{msg}} (eta {{eta}})"
        ))
        .expect("valid template"),
    );
    bar
}

fn summary(what: &str, out: &Path, r: &RenderArgs, stats: &Stats) {
    let secs = stats.time.as_secs_f64();
    eprintln!(
        "{what} ({:.1} Mpx, {} spp, {} bounces) into {} in {:.2} s (BVH {:.2} s): {:.2} M rays/s ({:.1} M primary, {:.1} M shadow, {:.1} M bounce)",
        stats.pixels as f64 / 1e6,
        r.spp,
        r.bounces,
        out.display(),
        secs,
        stats.bvh_time.as_secs_f64(),
        stats.rays.total() as f64 / secs / 1e6,
        stats.rays.primary as f64 / 1e6,
        stats.rays.shadow as f64 / 1e6,
        stats.rays.bounce as f64 / 1e6,
    );
}

pub(crate) fn describe_scene(scene: &Scene) {
    eprintln!(
        "scene {}: {} triangles, {} objects{}",
        scene.source.display(),
        scene.triangles.len(),
        scene.objects.len(),
        if scene.is_animated() {
            ", animated"
        } else {
            ""
        }
    );
    for note in &scene.notes {
        eprintln!("note: {note}");
    }
}

fn run_capture(a: CaptureArgs) -> Result<()> {
    set_threads(a.render.threads)?;
    let frames = a.render.frame_list()?;
    let mut rig: RigMetadata = rigs::load(&a.input.rig)?;
    if let Some(names) = &a.cameras {
        rig = rig.select_cameras(names)?;
    }
    let mut scene = load_scene(a.input.scene.as_deref())?;
    describe_scene(&scene);
    let per_frame: usize = rig
        .cameras()
        .iter()
        .map(|c| tile_count(c.size().0, c.size().1))
        .sum();
    let bar = progress_bar(per_frame * frames.len(), "tiles");
    let names: Vec<String> = rig.cameras().iter().map(|c| c.name().to_owned()).collect();
    let n = names.len();
    let stats = capture::capture(
        &mut scene,
        &rig,
        &a.render.settings(),
        &frames,
        &a.render.out,
        &|p: Progress| {
            bar.set_position(p.tiles_done as u64);
            bar.set_message(format!(
                "frame {} camera {}/{n} {}",
                p.frame,
                p.image + 1,
                names[p.image]
            ));
        },
    )?;
    bar.finish_and_clear();
    let what = format!(
        "captured {} frame(s) of {n} cameras of rig {:?}",
        frames.len(),
        rig.rig_id()
    );
    summary(&what, &a.render.out, &a.render, &stats);
    Ok(())
}

fn run_ods(a: OdsArgs) -> Result<()> {
    set_threads(a.render.threads)?;
    let frames = a.render.frame_list()?;
    let (rig, panorama) = a.panorama.resolve(rigs::load(&a.input.rig)?)?;
    let mut scene = load_scene(a.input.scene.as_deref())?;
    describe_scene(&scene);
    let (w, h) = panorama.image_size();
    let bar = progress_bar(tile_count(w, h) * frames.len(), "tiles");
    let stats = ods::render_panorama(
        &mut scene,
        &rig,
        &panorama,
        &a.render.settings(),
        &frames,
        &a.render.out,
        &|p: Progress| {
            bar.set_position(p.tiles_done as u64);
            bar.set_message(format!("frame {}", p.frame));
        },
    )?;
    bar.finish_and_clear();
    let what = format!(
        "rendered {} frame(s) of a {}x{} {} panorama",
        frames.len(),
        w,
        h,
        a.panorama.projection
    );
    summary(&what, &a.render.out, &a.render, &stats);
    Ok(())
}

fn run_rigs() -> Result<()> {
    println!("built-in rigs (--rig NAME, or --rig FILE.json for any Jump metadata file):");
    for (name, _) in rigs::BUILT_IN {
        let rig = rigs::built_in(name).expect("listed");
        let c = &rig.cameras()[0];
        let (w, h) = c.size();
        println!(
            "  {name:<8} {:<8} {} cameras ({} {w}x{h}), IPD {} m, delta {:.4} m",
            rig.rig_type(),
            rig.cameras().len(),
            c.projection().name(),
            rig.ipd(),
            rig.distortion_delta()
        );
    }
    println!("camera projection types:");
    for p in rigtrace_renderer::camera::PROJECTIONS {
        println!("  {:<12} {}", p.name(), p.doc());
    }
    Ok(())
}

struct BenchRow {
    /// The scene's name (the build steps are printed once per scene).
    scene: String,
    /// The scene's name and the kind of rays.
    case: String,
    triangles: usize,
    build_ms: f64,
    /// The steps of the fastest build.
    phases: BuildPhases,
    bvh_bytes_per_triangle: f64,
    rays: u64,
    best_mrays: f64,
    median_mrays: f64,
    /// Bounce and shadow rays, traversal only: (rays, best M/s, median M/s), shadow rays
    /// absent when the scene has no light.
    bounce: (u64, f64, f64),
    shadow: Option<(u64, f64, f64)>,
    render: Option<(f64, f64)>,
    /// Peak resident memory of the case's measurements, with its scene and BVH resident.
    peak: Option<u64>,
    /// Peak resident memory of the process while the case's scene was made and its BVHs
    /// built.
    build_peak: Option<u64>,
}

/// Best and median of `repeat` runs of `f` (which returns rays and time): (rays, best M/s,
/// median M/s).
fn measure(repeat: u32, mut f: impl FnMut() -> (u64, Duration)) -> (u64, f64, f64) {
    let mut rates: Vec<f64> = Vec::new();
    let mut rays = 0;
    for _ in 0..repeat {
        let (r, t) = f();
        rays = r;
        rates.push(r as f64 / t.as_secs_f64() / 1e6);
    }
    rates.sort_by(|a, b| b.total_cmp(a));
    (rays, rates[0], rates[rates.len() / 2])
}

fn run_bench(a: BenchArgs) -> Result<()> {
    set_threads(a.threads)?;
    let rig = rigs::load(&a.rig)?;
    // Each scene is made only when its turn comes, so that its cases' peak memory holds it
    // alone.
    type MakeScene<'a> = Box<dyn Fn() -> Result<Scene> + 'a>;
    let cases: Vec<(String, MakeScene)> = match &a.scene {
        Some(p) => vec![(
            p.display().to_string(),
            Box::new(|| load_scene(Some(p.as_path()))),
        )],
        None => vec![
            (
                "default scene".into(),
                Box::new(|| Ok(Scene::default_scene()?)),
            ),
            (
                "room 100k".into(),
                Box::new(|| Ok(bench::generated_room(100_000))),
            ),
            (
                "room 1M".into(),
                Box::new(|| Ok(bench::generated_room(1_000_000))),
            ),
        ],
    };
    let projections: Vec<&str> = match &a.projection {
        Some(p) => vec![p.as_str()],
        None => vec!["mono", "ods", "fisheye"],
    };
    let settings = RenderSettings {
        spp: a.spp,
        bounces: a.bounces,
        exr_compression: Default::default(),
    };
    let mono = Panorama::new(
        PanoramaKind::Mono,
        a.width,
        rig.ipd(),
        rig.distortion_delta(),
        rig.coverage(),
    )
    .map_err(anyhow::Error::msg)?;
    let ods_pano = Panorama::new(
        PanoramaKind::Ods,
        a.width,
        rig.ipd(),
        rig.distortion_delta(),
        rig.coverage(),
    )
    .map_err(anyhow::Error::msg)?;
    let mut rows = Vec::new();
    // The peak of what `reset_peak_rss` last reset, if it could.
    let peak_since = |reset: bool| if reset { bench::peak_rss_bytes() } else { None };
    for (name, make_scene) in &cases {
        let reset = bench::reset_peak_rss();
        let scene = &make_scene()?;
        let mut builds = Vec::new();
        let mut bvh = None;
        for _ in 0..a.repeat {
            let b = Bvh::build(scene);
            builds.push((b.build_time().as_secs_f64() * 1e3, b.build_phases()));
            bvh = Some(b);
        }
        let bvh = bvh.expect("repeat >= 1");
        builds.sort_by(|x, y| x.0.total_cmp(&y.0));
        let build_peak = peak_since(reset);
        let bpt = bvh.memory_bytes() as f64 / scene.triangles.len().max(1) as f64;
        for &proj in &projections {
            let reset = bench::reset_peak_rss();
            let sensors: Vec<Box<dyn Sensor + '_>> = match proj {
                "mono" => vec![Box::new(ods::PanoramaSensor {
                    panorama: &mono,
                    world_from_rig: Default::default(),
                })],
                "ods" => vec![Box::new(ods::PanoramaSensor {
                    panorama: &ods_pano,
                    world_from_rig: Default::default(),
                })],
                _ => rig
                    .cameras()
                    .iter()
                    .map(|c| Box::new(c.clone()) as Box<dyn Sensor>)
                    .collect(),
            };
            let label = match proj {
                "mono" => format!("mono {}x{}", a.width, a.width / 2),
                "ods" => format!("ods {}x{}", a.width, a.width),
                _ => format!(
                    "fisheye {} x {}x{}",
                    sensors.len(),
                    rig.cameras()[0].size().0,
                    rig.cameras()[0].size().1
                ),
            };
            let (rays, best, median) = measure(a.repeat, || {
                let mut total = (0u64, Duration::ZERO);
                for s in &sensors {
                    let (r, _, t) = bench::primary_rays(&bvh, s.as_ref());
                    total.0 += r;
                    total.1 += t;
                }
                total
            });
            // Bounce and shadow rays from about 2 M first hits of the case (every stride-th
            // pixel in each direction), prepared untimed.
            let pixels: u64 = sensors
                .iter()
                .map(|s| s.size().0 as u64 * s.size().1 as u64)
                .sum();
            let stride = (pixels as f64 / 2e6).sqrt().ceil().max(1.0) as u32;
            let secondary: Vec<_> = sensors
                .iter()
                .map(|s| bench::SecondaryRays::prepare(&bvh, scene, s.as_ref(), stride))
                .collect();
            let timed = |trace: &dyn Fn(&bench::SecondaryRays) -> bench::Traced| {
                measure(a.repeat, || {
                    secondary.iter().fold((0, Duration::ZERO), |acc, rays| {
                        let (n, _, t) = trace(rays);
                        (acc.0 + n, acc.1 + t)
                    })
                })
            };
            let bounce = timed(&|r| r.trace_bounces(&bvh));
            let shadow = Some(timed(&|r| r.trace_shadows(scene, &bvh))).filter(|s| s.0 > 0);
            drop(secondary);
            let render = (!a.no_render).then(|| {
                let mut best = f64::INFINITY;
                let mut rays = 0;
                for _ in 0..a.repeat {
                    let mut secs = 0.0;
                    rays = 0;
                    for s in &sensors {
                        let (count, t) = bench::full_render(scene, &bvh, s.as_ref(), &settings);
                        secs += t.as_secs_f64();
                        rays += count.total();
                    }
                    best = best.min(secs);
                }
                (best, rays as f64 / best / 1e6)
            });
            rows.push(BenchRow {
                scene: name.clone(),
                case: format!("{name}: {label}"),
                triangles: scene.triangles.len(),
                build_ms: builds[0].0,
                phases: builds[0].1,
                bvh_bytes_per_triangle: bpt,
                rays,
                best_mrays: best,
                median_mrays: median,
                bounce,
                shadow,
                render,
                peak: peak_since(reset),
                build_peak,
            });
        }
    }
    let threads = rayon::current_num_threads();
    // The process's peak: the largest of the pieces' peaks where they were measured apart.
    let peak = rows
        .iter()
        .flat_map(|r| [r.peak, r.build_peak])
        .flatten()
        .max()
        .or_else(bench::peak_rss_bytes);
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let mb = |bytes: u64| format!("{:.0}", bytes as f64 / 1e6);
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|r| {
                serde_json::json!({
                    "case": r.case, "triangles": r.triangles, "bvh_build_ms": r.build_ms,
                    "bvh_build_phases_ms": {
                        "binary_tree": ms(r.phases.binary_tree), "reinsertion": ms(r.phases.reinsertion),
                        "collapse": ms(r.phases.collapse), "triangles": ms(r.phases.triangles),
                    },
                    "bvh_bytes_per_triangle": r.bvh_bytes_per_triangle, "primary_rays": r.rays,
                    "primary_mrays_per_s_best": r.best_mrays, "primary_mrays_per_s_median": r.median_mrays,
                    "bounce_rays": r.bounce.0, "bounce_mrays_per_s_best": r.bounce.1,
                    "bounce_mrays_per_s_median": r.bounce.2,
                    "shadow_rays": r.shadow.map(|x| x.0), "shadow_mrays_per_s_best": r.shadow.map(|x| x.1),
                    "shadow_mrays_per_s_median": r.shadow.map(|x| x.2),
                    "render_seconds": r.render.map(|x| x.0), "render_mrays_per_s": r.render.map(|x| x.1),
                    "peak_rss_bytes": r.peak, "scene_and_bvh_build_peak_rss_bytes": r.build_peak,
                })
            })
            .collect();
        let doc = serde_json::json!({"threads": threads, "spp": a.spp, "bounces": a.bounces, "repeat": a.repeat, "peak_rss_bytes": peak, "cases": v});
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "{threads} threads, best/median of {}; primary = closest hit of the pixel centres, traversal only; \
             bounce/shadow = traversal only of a cosine bounce from ~2 M first hits (closest hit) and of a shadow \
             ray from its hit to the first light (any hit), in batches of 1024 with the renderer's batch queries, best M/s; render = {} spp, {} bounces, shading and \
             shadow rays, no files; peak MB = peak resident memory of the case, its scene and BVH included",
            a.repeat, a.spp, a.bounces
        );
        println!(
            "{:<40} {:>9} {:>9} {:>6} {:>10} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
            "case",
            "triangles",
            "build ms",
            "B/tri",
            "rays",
            "best M/s",
            "med M/s",
            "bounce",
            "shadow",
            "render s",
            "rnd M/s",
            "peak MB"
        );
        for r in &rows {
            let (rs, rm) = r.render.map_or(("-".into(), "-".into()), |(s, m)| {
                (format!("{s:.2}"), format!("{m:.2}"))
            });
            let shadow = r.shadow.map_or("-".into(), |s| format!("{:.2}", s.1));
            let peak = r.peak.map_or("-".into(), mb);
            println!(
                "{:<40} {:>9} {:>9.1} {:>6.1} {:>10} {:>9.2} {:>9.2} {:>9.2} {:>9} {:>9} {:>9} {:>8}",
                r.case,
                r.triangles,
                r.build_ms,
                r.bvh_bytes_per_triangle,
                r.rays,
                r.best_mrays,
                r.median_mrays,
                r.bounce.1,
                shadow,
                rs,
                rm,
                peak
            );
        }
        println!("BVH build steps (the fastest build):");
        let mut scenes: Vec<&BenchRow> = Vec::new();
        for r in &rows {
            if scenes.last().is_none_or(|s| s.scene != r.scene) {
                scenes.push(r);
            }
        }
        for r in scenes {
            let p = r.phases;
            let build_peak = r.build_peak.map_or(String::new(), |b| {
                format!("; scene and builds peak {} MB", mb(b))
            });
            println!(
                "  {}: binary tree {:.1} ms, reinsertion {:.1} ms, collapse {:.1} ms, triangles {:.1} ms{build_peak}",
                r.scene,
                ms(p.binary_tree),
                ms(p.reinsertion),
                ms(p.collapse),
                ms(p.triangles)
            );
        }
        if let Some(p) = peak {
            println!("peak resident memory: {} MB", mb(p));
        }
    }
    Ok(())
}
