//! File output that never leaves a half-written file: every writer here writes to a temporary
//! file beside the target and renames it into place. Also image readers for textures and
//! environment maps.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A temporary path beside `path` (same directory, so the rename is atomic).
fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{}.tmp", std::process::id()));
    path.with_file_name(name)
}

/// Runs `write` on a temporary file beside `path`, then renames it to `path`. On failure the
/// temporary file is removed and `path` is untouched.
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let tmp = temp_path(path);
    let result =
        write(&tmp).and_then(|()| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |tmp| {
        std::fs::write(tmp, bytes).map_err(|e| Error::io(tmp, e))
    })
}

/// Writes a JSON value, pretty-printed, atomically.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let mut s = serde_json::to_string_pretty(value).expect("JSON of plain values");
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// Linear to sRGB-encoded value in [0, 1].
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// sRGB-encoded value in [0, 1] to linear.
#[inline]
pub fn srgb_to_linear(x: f32) -> f32 {
    if x <= 0.040_45 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

/// Writes linear RGB (row-major, top row first) as an 8-bit sRGB PNG, clamping to [0, 1].
pub fn write_png_srgb(path: &Path, width: u32, height: u32, rgb: &[[f32; 3]]) -> Result<()> {
    let bytes: Vec<u8> = rgb
        .iter()
        .flat_map(|p| p.map(|c| (linear_to_srgb(c) * 255.0 + 0.5) as u8))
        .collect();
    let img = image::RgbImage::from_raw(width, height, bytes).expect("buffer matches size");
    write_atomic_with(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| crate::error::Error::parse(tmp, e))
    })
}

/// Writes a 16-bit greyscale PNG.
pub fn write_png_gray16(path: &Path, width: u32, height: u32, values: Vec<u16>) -> Result<()> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, values)
        .expect("buffer matches size");
    write_atomic_with(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| crate::error::Error::parse(tmp, e))
    })
}

/// One channel of an EXR file.
pub enum ExrChannel {
    /// 32-bit float samples.
    F32(String, Vec<f32>),
    /// 32-bit unsigned integer samples.
    U32(String, Vec<u32>),
}

/// The lossless compression of the EXR files rigtrace writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ExrCompression {
    /// zlib in blocks of 16 scan lines: the default. On a 2048 ODS frame it wrote in 2.0 s
    /// against PIZ's 2.8 s, at half PIZ's size (a 1920x1440 camera is about 20 % larger).
    #[default]
    Zip,
    /// Wavelet and Huffman coding in blocks of 32 lines: often the smallest for noisy images.
    Piz,
    /// Run-length: fast, but shrinks float passes little.
    Rle,
    /// No compression: the fastest to write (about 4 bytes per channel per pixel).
    None,
}

impl ExrCompression {
    /// The name used in the CLI and in truth.json.
    pub fn name(self) -> &'static str {
        match self {
            ExrCompression::Zip => "zip",
            ExrCompression::Piz => "piz",
            ExrCompression::Rle => "rle",
            ExrCompression::None => "none",
        }
    }
}

/// Writes one EXR layer with the given channels (each `width * height` samples, row-major,
/// top row first), ZIP-compressed ([`ExrCompression::Zip`]), atomically.
pub fn write_exr(path: &Path, width: u32, height: u32, channels: Vec<ExrChannel>) -> Result<()> {
    write_exr_with(path, width, height, channels, ExrCompression::Zip)
}

/// [`write_exr`] with a chosen compression.
pub fn write_exr_with(
    path: &Path,
    width: u32,
    height: u32,
    channels: Vec<ExrChannel>,
    compression: ExrCompression,
) -> Result<()> {
    use exr::prelude::*;
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = channels
        .into_iter()
        .map(|c| match c {
            ExrChannel::F32(name, v) => AnyChannel::new(name.as_str(), FlatSamples::F32(v)),
            ExrChannel::U32(name, v) => AnyChannel::new(name.as_str(), FlatSamples::U32(v)),
        })
        .collect();
    let encoding = Encoding {
        compression: match compression {
            ExrCompression::Zip => Compression::ZIP16,
            ExrCompression::Piz => Compression::PIZ,
            ExrCompression::Rle => Compression::RLE,
            ExrCompression::None => Compression::Uncompressed,
        },
        ..Encoding::SMALL_LOSSLESS
    };
    let layer = Layer::new(
        (width as usize, height as usize),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(list),
    );
    let image = Image::from_layer(layer);
    write_atomic_with(path, |tmp| {
        image
            .write()
            .to_file(tmp)
            .map_err(|e| crate::error::Error::parse(tmp, e))
    })
}

/// An RGB float image, linear, row-major, top row first.
#[derive(Clone, Debug)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` linear RGB values.
    pub pixels: Vec<[f32; 3]>,
}

/// Reads the RGB channels of an EXR file (linear).
pub fn read_exr_rgb(path: &Path) -> Result<RgbImage> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| RgbImage {
            width: res.width() as u32,
            height: res.height() as u32,
            pixels: vec![[0.0; 3]; res.width() * res.height()],
        },
        |img: &mut RgbImage, pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            img.pixels[pos.y() * img.width as usize + pos.x()] = [r, g, b];
        },
    )
    .map_err(|e| crate::error::Error::parse(path, e))?;
    Ok(image.layer_data.channel_data.pixels)
}

/// Reads an 8- or 16-bit image file (PNG, JPEG) as linear RGB, decoding sRGB.
pub fn read_ldr_as_linear(path: &Path) -> Result<RgbImage> {
    let img = image::open(path).map_err(|e| Error::parse(path, e))?;
    Ok(ldr_to_linear(img))
}

/// Converts a decoded image (sRGB encoded) to linear RGB.
pub fn ldr_to_linear(img: image::DynamicImage) -> RgbImage {
    let rgb = img.to_rgb32f();
    let (width, height) = rgb.dimensions();
    let pixels = rgb
        .pixels()
        .map(|p| {
            [
                srgb_to_linear(p[0]),
                srgb_to_linear(p[1]),
                srgb_to_linear(p[2]),
            ]
        })
        .collect();
    RgbImage {
        width,
        height,
        pixels,
    }
}

/// A job for [`BackgroundWriter`].
pub type WriteJob<'a> = Box<dyn FnOnce() -> Result<()> + Send + 'a>;

/// Writes files on a second thread while rendering goes on; at most one job waits.
pub struct BackgroundWriter<'a> {
    tx: std::sync::mpsc::SyncSender<WriteJob<'a>>,
}

impl<'a> BackgroundWriter<'a> {
    /// Runs `body` with a writer; returns the first error of `body` or of any job, after
    /// every submitted job has finished.
    pub fn run<T>(body: impl FnOnce(&BackgroundWriter<'a>) -> Result<T>) -> Result<T> {
        std::thread::scope(|scope| {
            let (tx, rx) = std::sync::mpsc::sync_channel::<WriteJob<'a>>(1);
            let worker = scope.spawn(move || -> Result<()> {
                for job in rx {
                    job()?;
                }
                Ok(())
            });
            let writer = BackgroundWriter { tx };
            let result = body(&writer);
            drop(writer);
            match (result, worker.join().expect("writer thread panicked")) {
                // A failed job is the root cause of a failed submit: report it.
                (_, Err(e)) => Err(e),
                (r, Ok(())) => r,
            }
        })
    }

    /// Queues a job (blocks while another one waits). Fails if the writer has stopped on an
    /// error, which [`BackgroundWriter::run`] then reports.
    pub fn submit(&self, job: WriteJob<'a>) -> Result<()> {
        self.tx
            .send(job)
            .map_err(|_| Error::Invalid("a file could not be written (see the next error)".into()))
    }
}

/// Runs independent file writers at the same time (one thread each); returns the first error.
pub fn write_in_parallel(jobs: Vec<WriteJob<'_>>) -> Result<()> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = jobs.into_iter().map(|job| scope.spawn(job)).collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("writer thread panicked"))
            .collect::<Result<Vec<()>>>()
            .map(|_| ())
    })
}

/// Named channels of an EXR layer: (name, samples row-major, top row first).
pub type ExrChannels = Vec<(String, Vec<f32>)>;

/// Reads every channel of the first layer of an EXR file as floats: (width, height,
/// channels).
pub fn read_exr_channels(path: &Path) -> Result<(u32, u32, ExrChannels)> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| crate::error::Error::parse(path, e))?;
    let layer = image.layer_data;
    let (w, h) = (layer.size.width() as u32, layer.size.height() as u32);
    let channels = layer
        .channel_data
        .list
        .into_iter()
        .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
        .collect();
    Ok((w, h, channels))
}

/// Reads one float channel of an EXR file by name: (width, height, samples row-major).
pub fn read_exr_channel(path: &Path, name: &str) -> Result<(u32, u32, Vec<f32>)> {
    let (w, h, channels) = read_exr_channels(path)?;
    let channel = channels.into_iter().find(|c| c.0 == name).ok_or_else(|| {
        crate::error::Error::parse(path, format!("expected a channel named {name:?}"))
    })?;
    Ok((w, h, channel.1))
}
