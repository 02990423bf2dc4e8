//! File output that never leaves a half-written file: every writer here writes to a temporary
//! file beside the target and renames it into place. Also image readers for textures and
//! environment maps.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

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
        .par_iter()
        .flat_map_iter(|p| p.map(|c| (linear_to_srgb(c) * 255.0 + 0.5) as u8))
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
    /// zlib in blocks of 16 scan lines, deflated on all cores at level 1: the default. A 2048
    /// ODS frame's 12 channels take 0.55-0.65 s of CPU and 55.6 MB, about a quarter of
    /// `none`'s size.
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
        let written = if compression == ExrCompression::Zip {
            write_zip_exr(tmp, &image)
        } else {
            image.write().to_file(tmp)
        };
        written.map_err(|e| crate::error::Error::parse(tmp, e))
    })
}

/// Scan lines per ZIP block (the EXR format's `ZIP_COMPRESSION`, exr's `ZIP16`).
const ZIP_LINES: usize = 16;

/// Writes a one-layer scan-line image with ZIP compression, the blocks deflated on all cores
/// at zlib level 1 by zlib-rs. exr's own ZIP writer deflates at level 4 (with miniz_oxide):
/// on a 2048 ODS frame's 12 channels (201 MB raw) that took 2.2 s of CPU. Here the whole
/// write takes 0.55-0.65 s of CPU (0.68-0.83 s with miniz_oxide at level 1), for a file 7 %
/// larger (55.6 MB against 51.9 MB). The file layout (header, offset table, chunks) is exr's.
fn write_zip_exr(
    file: &Path,
    image: &exr::image::Image<exr::image::Layer<exr::image::AnyChannels<exr::image::FlatSamples>>>,
) -> exr::error::UnitResult {
    use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
    use exr::block::writer::ChunksWriter;
    use exr::prelude::{FlatSamples, WritableImage};

    let headers = image.write().infer_meta_data();
    let layer = &image.layer_data;
    let (width, height) = (layer.size.0, layer.size.1);
    // The samples in the header's channel order (exr sorts them by name).
    let channels: Vec<&FlatSamples> = headers[0]
        .channels
        .list
        .iter()
        .map(|d| {
            let c = layer.channel_data.list.iter().find(|c| c.name == d.name);
            &c.expect("the header lists the layer's channels")
                .sample_data
        })
        .collect();
    // One block per job, so that no core waits on another's run of blocks at the end.
    let blocks: Vec<Vec<u8>> = (0..height.div_ceil(ZIP_LINES))
        .into_par_iter()
        .with_max_len(1)
        .map(|b| {
            let rows = b * ZIP_LINES..((b + 1) * ZIP_LINES).min(height);
            let raw = || raw_block(&channels, rows.clone(), width);
            match split_32bit(&channels, rows.clone(), width) {
                Some(split) => pack_block(split, raw),
                None => zip_block(raw()),
            }
        })
        .collect();
    let y0 = headers[0].own_attributes.layer_position.y();
    let out = std::io::BufWriter::new(std::fs::File::create(file)?);
    exr::block::write(out, headers, true, |_, writer| {
        for (index, bytes) in blocks.into_iter().enumerate() {
            let block = CompressedScanLineBlock {
                y_coordinate: y0 + (index * ZIP_LINES) as i32,
                compressed_pixels_le: bytes,
            };
            let chunk = Chunk {
                layer_index: 0,
                compressed_block: CompressedBlock::ScanLine(block),
            };
            writer.write_chunk(index, chunk)?;
        }
        Ok(())
    })
}

/// The bytes of lines `rows` of `channels`, uncompressed: for each line, each channel's
/// samples of that line, little-endian.
fn raw_block(
    channels: &[&exr::prelude::FlatSamples],
    rows: std::ops::Range<usize>,
    width: usize,
) -> Vec<u8> {
    use exr::prelude::FlatSamples;
    let mut raw = Vec::with_capacity(rows.len() * width * 4 * channels.len());
    for y in rows {
        let line = y * width..(y + 1) * width;
        for samples in channels {
            match samples {
                FlatSamples::F16(v) => v[line.clone()]
                    .iter()
                    .for_each(|s| raw.extend(s.to_le_bytes())),
                FlatSamples::F32(v) => v[line.clone()]
                    .iter()
                    .for_each(|s| raw.extend(s.to_le_bytes())),
                FlatSamples::U32(v) => v[line.clone()]
                    .iter()
                    .for_each(|s| raw.extend(s.to_le_bytes())),
            }
        }
    }
    raw
}

/// One ZIP block as the EXR format defines it: the bytes split into even- and odd-indexed
/// halves, each byte replaced by its difference to the previous one plus 128 (mod 256), then
/// zlib. A block that does not shrink is stored raw, which readers tell by its size.
fn zip_block(raw: Vec<u8>) -> Vec<u8> {
    let half = raw.len().div_ceil(2);
    let mut split = vec![0u8; raw.len()];
    let (even, odd) = split.split_at_mut(half);
    for (k, &byte) in raw.iter().enumerate() {
        if k % 2 == 0 {
            even[k / 2] = byte;
        } else {
            odd[k / 2] = byte;
        }
    }
    pack_block(split, || raw)
}

/// The split halves of [`zip_block`] for lines `rows` of `channels`, `None` unless every
/// channel has 4-byte samples. Each sample then starts at an even offset, so its bytes 0 and
/// 2 go to the even half and 1 and 3 to the odd one, without the raw bytes in between (a
/// 1920x1440 camera's EXR spent a quarter of its time building and splitting those).
fn split_32bit(
    channels: &[&exr::prelude::FlatSamples],
    rows: std::ops::Range<usize>,
    width: usize,
) -> Option<Vec<u8>> {
    use exr::prelude::FlatSamples;
    let n = rows.len() * width * 4 * channels.len();
    let mut split = vec![0u8; n];
    let (even, odd) = split.split_at_mut(n / 2);
    let mut halves = even
        .chunks_exact_mut(2 * width)
        .zip(odd.chunks_exact_mut(2 * width));
    for y in rows {
        let line = y * width..(y + 1) * width;
        for samples in channels {
            let (even, odd) = halves.next().expect("a line of a channel per chunk");
            fn put(even: &mut [u8], odd: &mut [u8], bits: impl Iterator<Item = u32>) {
                let pairs = even.chunks_exact_mut(2).zip(odd.chunks_exact_mut(2));
                for ((e, o), bits) in pairs.zip(bits) {
                    let [b0, b1, b2, b3] = bits.to_le_bytes();
                    (e[0], e[1], o[0], o[1]) = (b0, b2, b1, b3);
                }
            }
            match samples {
                FlatSamples::F32(v) => put(even, odd, v[line.clone()].iter().map(|s| s.to_bits())),
                FlatSamples::U32(v) => put(even, odd, v[line.clone()].iter().copied()),
                FlatSamples::F16(_) => return None,
            }
        }
    }
    Some(split)
}

/// The rest of [`zip_block`] on the split halves: the differences, then zlib, or `raw()`
/// when that does not shrink.
fn pack_block(mut split: Vec<u8>, raw: impl FnOnce() -> Vec<u8>) -> Vec<u8> {
    differences(&mut split);
    thread_local! {
        /// Room for the largest output zlib can make of a block, kept per thread: each block
        /// keeps only a copy of its own bytes (a buffer per block of that size held 70 MB
        /// more at the 2048 ODS frame's peak).
        static OUT: std::cell::Cell<Vec<u8>> = std::cell::Cell::default();
    }
    let mut out = OUT.take();
    out.resize(zlib_rs::compress_bound(split.len()), 0);
    let (packed, rc) = zlib_rs::compress_slice(&mut out, &split, zlib_rs::DeflateConfig::new(1));
    let packed =
        (rc == zlib_rs::ReturnCode::Ok && packed.len() < split.len()).then(|| packed.to_vec());
    OUT.set(out);
    packed.unwrap_or_else(raw)
}

/// Replaces each byte but the first by its difference to the original byte before it, plus
/// 128 (mod 256). Done from the end, so that each byte's predecessor is still the original,
/// in runs of 64 that compile to vector code: byte by byte, this took a quarter of the 2048
/// ODS frame's EXR time.
fn differences(bytes: &mut [u8]) {
    const RUN: usize = 64;
    let mut end = bytes.len();
    while end > RUN {
        let start = end - RUN;
        let mut before = [0u8; RUN + 1];
        before.copy_from_slice(&bytes[start - 1..end]);
        let run: &mut [u8; RUN] = (&mut bytes[start..end]).try_into().expect("RUN bytes");
        for i in 0..RUN {
            run[i] = before[i + 1].wrapping_sub(before[i]).wrapping_add(128);
        }
        end = start;
    }
    for k in (1..end).rev() {
        bytes[k] = bytes[k].wrapping_sub(bytes[k - 1]).wrapping_add(128);
    }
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
    let layer = read_exr_layer(path).map_err(|e| crate::error::Error::parse(path, e))?;
    let (w, h) = (layer.size.width() as u32, layer.size.height() as u32);
    let channels = layer
        .channel_data
        .list
        .into_iter()
        .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
        .collect();
    Ok((w, h, channels))
}

/// The first layer of an EXR file, every channel with its stored sample type.
fn read_exr_layer(
    path: &Path,
) -> exr::error::Result<exr::image::Layer<exr::image::AnyChannels<exr::image::FlatSamples>>> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)?;
    Ok(image.layer_data)
}

/// Reads one float channel of an EXR file by name: (width, height, samples row-major).
pub fn read_exr_channel(path: &Path, name: &str) -> Result<(u32, u32, Vec<f32>)> {
    let (w, h, channels) = read_exr_channels(path)?;
    let channel = channels.into_iter().find(|c| c.0 == name).ok_or_else(|| {
        crate::error::Error::parse(path, format!("expected a channel named {name:?}"))
    })?;
    Ok((w, h, channel.1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use exr::prelude::FlatSamples;

    /// Reads a file back with exr's reader: (compression, channels by name).
    fn read_back(path: &Path) -> (exr::prelude::Compression, Vec<(String, FlatSamples)>) {
        let layer = read_exr_layer(path).unwrap();
        let compression = layer.encoding.compression;
        let channels = layer.channel_data.list;
        (
            compression,
            channels
                .into_iter()
                .map(|c| (c.name.to_string(), c.sample_data))
                .collect(),
        )
    }

    /// Every sample of every channel comes back bit for bit, on a size that is not a whole
    /// number of 16-line blocks, with a smooth channel (deflates well), a noise channel whose
    /// blocks do not shrink (stored raw), NaN and infinities, and u32 ids.
    #[test]
    fn zip_exr_reads_back_bit_exact() {
        let (w, h) = (37u32, 45u32);
        let n = (w * h) as usize;
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let smooth: Vec<f32> = (0..n)
            .map(|k| (k % 37) as f32 * 0.25 + (k / 37) as f32)
            .collect();
        let noise: Vec<f32> = (0..n)
            .map(|_| f32::from_bits(next() as u32 & 0x3fff_ffff))
            .collect();
        let mut special = smooth.clone();
        special[3] = f32::NAN;
        special[40] = f32::INFINITY;
        special[n - 1] = f32::NEG_INFINITY;
        let ids: Vec<u32> = (0..n).map(|k| (k / 100) as u32).collect();
        let noise_ids: Vec<u32> = (0..n).map(|_| next() as u32).collect();
        let dir = std::env::temp_dir().join(format!("rigtrace-zip-{}", std::process::id()));
        let path = dir.join("t.exr");
        let channels = vec![
            ExrChannel::F32("smooth".into(), smooth.clone()),
            ExrChannel::F32("noise".into(), noise.clone()),
            ExrChannel::F32("A".into(), special.clone()),
            ExrChannel::U32("objectId".into(), ids.clone()),
            ExrChannel::U32("noiseId".into(), noise_ids.clone()),
        ];
        write_exr(&path, w, h, channels).unwrap();
        let (compression, read) = read_back(&path);
        assert_eq!(compression, exr::prelude::Compression::ZIP16);
        let f32_bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let get = |name: &str| &read.iter().find(|c| c.0 == name).unwrap().1;
        for (name, want) in [("smooth", &smooth), ("noise", &noise), ("A", &special)] {
            let FlatSamples::F32(got) = get(name) else {
                panic!("{name} is not f32")
            };
            assert_eq!(f32_bits(got), f32_bits(want), "{name}");
        }
        for (name, want) in [("objectId", &ids), ("noiseId", &noise_ids)] {
            let FlatSamples::U32(got) = get(name) else {
                panic!("{name} is not u32")
            };
            assert_eq!(got, want, "{name}");
        }
        // Noise alone: no block shrinks, every one is stored raw.
        let raw = dir.join("raw.exr");
        write_exr(
            &raw,
            w,
            h,
            vec![ExrChannel::U32("n".into(), noise_ids.clone())],
        )
        .unwrap();
        let file_size = std::fs::metadata(&raw).unwrap().len() as usize;
        assert!(
            file_size > n * 4,
            "{file_size} bytes: the noise was not stored raw"
        );
        let FlatSamples::U32(got) = &read_back(&raw).1[0].1 else {
            panic!("n is not u32")
        };
        assert_eq!(got, &noise_ids);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `differences` against its definition, d[0] = b[0], d[k] = b[k] - b[k - 1] + 128, over
    /// lengths around its runs of 64.
    #[test]
    fn differences_are_the_format_s_predictor() {
        let mut state = 99u32;
        for len in [0, 1, 2, 63, 64, 65, 127, 128, 129, 1000] {
            let original: Vec<u8> = (0..len)
                .map(|_| {
                    state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    (state >> 16) as u8
                })
                .collect();
            let mut got = original.clone();
            differences(&mut got);
            for k in 0..len {
                let want = if k == 0 {
                    original[0]
                } else {
                    original[k].wrapping_sub(original[k - 1]).wrapping_add(128)
                };
                assert_eq!(got[k], want, "length {len}, byte {k}");
            }
        }
    }

    /// The 4-byte path builds the same block as the raw one: random F32 and U32 channels, a
    /// block of 3 lines of 5 pixels and one of 2 lines, compressible or not.
    #[test]
    fn split_32bit_blocks_are_the_raw_blocks() {
        use exr::prelude::FlatSamples;
        let mut state = 0x1234_5678_u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let width = 5;
        let noise = FlatSamples::F32((0..width * 5).map(|_| f32::from_bits(next())).collect());
        let smooth = FlatSamples::F32((0..width * 5).map(|k| k as f32 * 0.25).collect());
        let ids = FlatSamples::U32((0..width * 5).map(|_| next() % 3).collect());
        for channels in [vec![&noise, &ids], vec![&smooth, &ids, &smooth]] {
            for rows in [0..3, 3..5] {
                let raw = raw_block(&channels, rows.clone(), width);
                let split = split_32bit(&channels, rows, width).unwrap();
                assert_eq!(pack_block(split, || raw.clone()), zip_block(raw.clone()));
            }
        }
        let half = FlatSamples::F16(vec![exr::prelude::f16::ONE; 10]);
        assert!(split_32bit(&[&half], 0..1, 10).is_none());
    }

    /// The block transform is the format's: bytes split into even- and odd-indexed halves, then
    /// each replaced by its difference to the previous plus 128. Worked by hand for
    /// [10, 20, 30, 5] repeated 64 times: halves [10, 30, 10, 30, ... | 20, 5, 20, 5, ...];
    /// differences 10, 148, 108, 148, ... and at the seam (30 then 20) 118, then 113.
    #[test]
    fn zip_block_predictor_matches_the_format() {
        // Four bytes never shrink under zlib: stored raw.
        assert_eq!(zip_block(vec![10, 20, 30, 5]), vec![10, 20, 30, 5]);
        let long: Vec<u8> = [10u8, 20, 30, 5].repeat(64);
        let packed = zip_block(long.clone());
        assert!(packed.len() < long.len());
        let inflated = miniz_oxide::inflate::decompress_to_vec_zlib(&packed).unwrap();
        assert_eq!(&inflated[..4], &[10, 148, 108, 148]);
        assert_eq!(&inflated[127..130], &[148, 118, 113]);
    }
}
