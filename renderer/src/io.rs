//! File output that never leaves a half-written file: every writer here writes to a temporary
//! file beside the target and renames it into place. Also image readers for textures and
//! environment maps.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::error::{Error, Result};

/// A temporary path beside `path` (same directory, so the rename is atomic), unique within
/// the process: two writes of one target never share a temporary file.
fn temp_path(path: &Path) -> PathBuf {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{}.{n}.tmp", std::process::id()));
    path.with_file_name(name)
}

/// One staging [`OutputSet`]: its id, its directory (absolute), the files written under it
/// and not yet in place as (temporary, absolute target), and the targets to remove at commit.
struct StagedSet {
    id: u64,
    dir: PathBuf,
    files: Vec<(PathBuf, PathBuf)>,
    removals: Vec<PathBuf>,
}

/// Every live [`OutputSet`], oldest first.
static STAGED: std::sync::Mutex<Vec<StagedSet>> = std::sync::Mutex::new(Vec::new());

fn staged() -> std::sync::MutexGuard<'static, Vec<StagedSet>> {
    STAGED.lock().unwrap_or_else(|e| e.into_inner())
}

fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// The outputs of one command (or one frame of a render) in one directory, put in place
/// together rather than file by file. While the set lives, every file that
/// [`write_atomic_with`] writes under its directory, from any thread of the process, stays at
/// its temporary name; [`OutputSet::commit`] renames them all into place. Dropped with files
/// uncommitted (a write failed, the run stopped on an error), it removes them, so the
/// directory keeps the outputs it had. Where sets' directories nest, a file belongs to the
/// newest set whose directory holds it.
///
/// What it does not promise: a rename that fails midway through a commit (the disk vanished)
/// leaves the files renamed before it in place; and a process killed outright leaves the
/// temporary files of the uncommitted set behind (`<name>.<pid>.<n>.tmp`).
#[derive(Debug)]
pub struct OutputSet {
    id: u64,
}

impl OutputSet {
    /// Starts staging the outputs written under `dir`.
    pub fn begin(dir: &Path) -> OutputSet {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let id = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        staged().push(StagedSet {
            id,
            dir: absolute(dir),
            files: Vec::new(),
            removals: Vec::new(),
        });
        OutputSet { id }
    }

    /// Removes `path` at the next commit, if it is there: an optional output an earlier run
    /// wrote and this one does not (a stitch without depth after one with it).
    pub fn remove_at_commit(&self, path: &Path) {
        let mut sets = staged();
        if let Some(set) = sets.iter_mut().find(|s| s.id == self.id) {
            set.removals.push(absolute(path));
        }
    }

    /// Takes this set's staged files and removals out of the registry.
    fn take(&self) -> (Vec<(PathBuf, PathBuf)>, Vec<PathBuf>) {
        let mut sets = staged();
        sets.iter_mut()
            .find(|s| s.id == self.id)
            .map(|s| {
                (
                    std::mem::take(&mut s.files),
                    std::mem::take(&mut s.removals),
                )
            })
            .unwrap_or_default()
    }

    /// Renames every file staged since the last commit into place, in the order they were
    /// first written, then removes the targets of [`OutputSet::remove_at_commit`]. It first
    /// checks that no target is a directory, so that such a commit fails before it has
    /// replaced anything, and then removes the set's temporary files.
    pub fn commit(&self) -> Result<()> {
        let (files, removals) = self.take();
        let remove_all = |files: &[(PathBuf, PathBuf)]| {
            for (tmp, _) in files {
                let _ = std::fs::remove_file(tmp);
            }
        };
        if let Some((_, target)) = files.iter().find(|(_, t)| t.is_dir()) {
            remove_all(&files);
            return Err(Error::Invalid(format!(
                "{}: expected a file or nothing there, found a directory; none of the files \
                 written with it was put in place",
                target.display()
            )));
        }
        for (k, (tmp, target)) in files.iter().enumerate() {
            if let Err(e) = std::fs::rename(tmp, target) {
                remove_all(&files[k..]);
                return Err(Error::io(target, e));
            }
        }
        for path in removals.iter().filter(|p| p.is_file()) {
            std::fs::remove_file(path).map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    }

    /// Where an output written under a staging set can be read before the commit: its
    /// temporary file if `path` is staged, else `path` itself.
    pub fn readable(path: &Path) -> PathBuf {
        let abs = absolute(path);
        let sets = staged();
        sets.iter()
            .flat_map(|s| &s.files)
            .find(|(_, target)| *target == abs)
            .map_or_else(|| path.to_path_buf(), |(tmp, _)| tmp.clone())
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        let mut sets = staged();
        if let Some(k) = sets.iter().position(|s| s.id == self.id) {
            for (tmp, _) in sets.remove(k).files {
                let _ = std::fs::remove_file(tmp);
            }
        }
    }
}

/// If `path` lies under a staging [`OutputSet`], records `tmp` as its file there (replacing,
/// and removing, an earlier write of the same target) and returns true: the rename is left
/// to the set's commit.
fn stage(tmp: &Path, path: &Path) -> bool {
    let abs = absolute(path);
    let mut sets = staged();
    let Some(set) = sets.iter_mut().rev().find(|s| abs.starts_with(&s.dir)) else {
        return false;
    };
    match set.files.iter_mut().find(|(_, t)| *t == abs) {
        Some((old, _)) => {
            let _ = std::fs::remove_file(&*old);
            *old = tmp.to_path_buf();
        }
        None => set.files.push((tmp.to_path_buf(), abs)),
    }
    true
}

/// Runs `write` on a temporary file beside `path`, then renames it to `path` (or, under a
/// staging [`OutputSet`], leaves the rename to its commit). On failure the temporary file is
/// removed, `path` is untouched, and an error `write` gave about the temporary file names
/// `path` instead (the file the user asked for).
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| {
            // An output directory (or one above it) that is a file: say so, rather than
            // 'File exists' or 'Not a directory'.
            match dir.ancestors().find(|a| a.exists() && !a.is_dir()) {
                Some(file) => Error::Invalid(format!(
                    "{}: expected a directory for the output, found a file",
                    file.display()
                )),
                None => Error::io(dir, e),
            }
        })?;
    }
    let tmp = temp_path(path);
    let result = write(&tmp).and_then(|()| {
        if stage(&tmp, path) {
            return Ok(());
        }
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    });
    result.map_err(|mut e| {
        let _ = std::fs::remove_file(&tmp);
        if let Error::Io { path: p, .. } | Error::Parse { path: p, .. } = &mut e
            && *p == tmp
        {
            *p = path.to_path_buf();
        }
        e
    })
}

/// Writes an image as a PNG, atomically. The encoder writes through a buffer that is flushed
/// and checked before the rename, so that a full disk is an error, never a truncated file in
/// place of the old one (`image`'s `save_with_format` drops its buffer unflushed).
pub fn write_png<P, C>(path: &Path, img: &image::ImageBuffer<P, C>) -> Result<()>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    use std::io::Write;
    write_atomic_with(path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|e| Error::io(tmp, e))?;
        let mut out = std::io::BufWriter::new(file);
        img.write_with_encoder(image::codecs::png::PngEncoder::new(&mut out))
            .map_err(|e| match e {
                image::ImageError::IoError(e) => Error::io(tmp, e),
                e => Error::parse(tmp, e),
            })?;
        out.flush().map_err(|e| Error::io(tmp, e))
    })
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

/// The 8-bit sRGB code of a linear value, `(linear_to_srgb(x) * 255.0 + 0.5) as u8` exactly
/// (0 for NaN and below 0, 255 from 1 up), from a table rather than `powf`: two loads and a
/// comparison. The table is built once, from that formula, on first use.
#[inline]
pub fn srgb8(x: f32) -> u8 {
    static TABLE: std::sync::OnceLock<Srgb8> = std::sync::OnceLock::new();
    TABLE.get_or_init(Srgb8::new).code(x)
}

/// Where the 8-bit sRGB codes begin, for [`srgb8`].
struct Srgb8 {
    /// `first[c]`: the smallest f32 whose code is `c` or more, for `c` in 1..=255; `first[0]`
    /// is 0 and `first[256]` is +inf.
    first: [f32; 257],
    /// The code of the smallest value of each bucket of f32s from [`Srgb8::SMALL`] up to 1,
    /// the buckets being runs of 2^16 bit patterns (an exponent and the top 7 bits of the
    /// mantissa). No bucket spans more than two codes: the codes rise by at most 0.66 across one.
    start: Vec<u8>,
}

impl Srgb8 {
    /// Below this (2^-13) every value's code is 0.
    const SMALL: f32 = 1.0 / 8192.0;

    fn formula(x: f32) -> u8 {
        (linear_to_srgb(x) * 255.0 + 0.5) as u8
    }

    fn bucket(x: f32) -> usize {
        ((x.to_bits() >> 16) - (Self::SMALL.to_bits() >> 16)) as usize
    }

    fn new() -> Self {
        let mut first = [0.0; 257];
        first[256] = f32::INFINITY;
        // The codes do not decrease with the value, so each start is a binary search over the
        // bit patterns of [0, 1].
        for (c, first) in first.iter_mut().enumerate().take(256).skip(1) {
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if Self::formula(f32::from_bits(mid)) >= c as u8 {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            *first = f32::from_bits(lo);
        }
        let buckets = Self::bucket(1.0);
        let lowest = Self::SMALL.to_bits();
        let start: Vec<u8> = (0..buckets as u32)
            .map(|b| Self::formula(f32::from_bits(lowest + (b << 16))))
            .collect();
        assert!(first[1] >= Self::SMALL, "a code above 0 below 2^-13");
        for (b, &code) in start.iter().enumerate() {
            let last = f32::from_bits(lowest + ((b as u32 + 1) << 16) - 1);
            assert!(
                Self::formula(last) <= code.saturating_add(1),
                "bucket {b} spans three codes"
            );
        }
        Srgb8 { first, start }
    }

    #[inline]
    fn code(&self, x: f32) -> u8 {
        if !(x >= Self::SMALL) {
            return 0;
        }
        if x >= 1.0 {
            return 255;
        }
        let code = self.start[Self::bucket(x)];
        code + (x >= self.first[code as usize + 1]) as u8
    }
}

/// Writes linear RGB (row-major, top row first) as an 8-bit sRGB PNG, clamping to [0, 1].
pub fn write_png_srgb(path: &Path, width: u32, height: u32, rgb: &[[f32; 3]]) -> Result<()> {
    let bytes: Vec<u8> = rgb.par_iter().flat_map_iter(|p| p.map(srgb8)).collect();
    let img = image::RgbImage::from_raw(width, height, bytes).expect("buffer matches size");
    write_png(path, &img)
}

/// Writes a 16-bit greyscale PNG.
pub fn write_png_gray16(path: &Path, width: u32, height: u32, values: Vec<u16>) -> Result<()> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, values)
        .expect("buffer matches size");
    write_png(path, &img)
}

/// One channel of an EXR file: a name and `width * height` samples, row-major, top row first.
/// The samples can be borrowed, so that ZIP (the default) writes a film's passes where they
/// lie rather than from copies (a 2048 ODS frame's copies were 184 MB). Per-row channels hold
/// one value per row in memory; the file has every pixel's, as for the others.
pub struct ExrChannel<'a> {
    name: String,
    samples: Samples<'a>,
}

/// Where an [`ExrChannel`]'s samples are.
enum Samples<'a> {
    F32(Cow<'a, [f32]>),
    U32(Cow<'a, [u32]>),
    /// Component `.1` (0, 1 or 2) of each triple.
    Component(&'a [[f32; 3]], usize),
    /// One value per row, the same across the row.
    PerRow(Cow<'a, [f32]>),
}

impl<'a> ExrChannel<'a> {
    /// 32-bit float samples, owned (`Vec<f32>`) or borrowed (`&[f32]`, `&Vec<f32>`).
    pub fn f32(name: &str, samples: impl Into<Cow<'a, [f32]>>) -> Self {
        Self::new(name, Samples::F32(samples.into()))
    }

    /// 32-bit unsigned integer samples, owned or borrowed.
    pub fn u32(name: &str, samples: impl Into<Cow<'a, [u32]>>) -> Self {
        Self::new(name, Samples::U32(samples.into()))
    }

    /// 32-bit float samples: component `index` (0, 1 or 2) of each of `triples`, as a film
    /// stores colour and normals. Panics unless `index < 3`.
    pub fn component(name: &str, triples: &'a [[f32; 3]], index: usize) -> Self {
        assert!(index < 3, "component {index} of a triple");
        Self::new(name, Samples::Component(triples, index))
    }

    /// 32-bit float samples with one value per row, `rows[y]` across all of row `y`.
    pub fn per_row(name: &str, rows: impl Into<Cow<'a, [f32]>>) -> Self {
        Self::new(name, Samples::PerRow(rows.into()))
    }

    fn new(name: &str, samples: Samples<'a>) -> Self {
        ExrChannel {
            name: name.to_owned(),
            samples,
        }
    }

    /// The image size this channel's samples cover at `width` (samples for per-pixel
    /// channels, rows times `width` for per-row ones).
    fn covered(&self, width: usize) -> usize {
        match &self.samples {
            Samples::F32(v) => v.len(),
            Samples::U32(v) => v.len(),
            Samples::Component(v, _) => v.len(),
            Samples::PerRow(v) => v.len() * width,
        }
    }

    fn sample_type(&self) -> exr::prelude::SampleType {
        match self.samples {
            Samples::U32(_) => exr::prelude::SampleType::U32,
            _ => exr::prelude::SampleType::F32,
        }
    }

    /// Hands `sink` the bit patterns of row `y`'s `width` samples, in order.
    fn row_bits(&self, y: usize, width: usize, sink: &mut impl RowSink) {
        let line = y * width..(y + 1) * width;
        match &self.samples {
            Samples::F32(v) => sink.take(v[line].iter().map(|s| s.to_bits())),
            Samples::U32(v) => sink.take(v[line].iter().copied()),
            Samples::Component(v, i) => sink.take(v[line].iter().map(|s| s[*i].to_bits())),
            Samples::PerRow(v) => sink.take(std::iter::repeat_n(v[y].to_bits(), width)),
        }
    }

    /// All samples, as exr's own writer takes them (owned ones moved, not copied).
    fn into_flat(self, width: usize) -> exr::prelude::FlatSamples {
        use exr::prelude::FlatSamples;
        match self.samples {
            Samples::F32(v) => FlatSamples::F32(v.into_owned()),
            Samples::U32(v) => FlatSamples::U32(v.into_owned()),
            Samples::Component(v, i) => FlatSamples::F32(v.iter().map(|s| s[i]).collect()),
            Samples::PerRow(v) => FlatSamples::F32(
                v.iter()
                    .flat_map(|&s| std::iter::repeat_n(s, width))
                    .collect(),
            ),
        }
    }
}

/// Takes one row of one channel's samples, as bit patterns (see [`ExrChannel::row_bits`]):
/// generic, so that each kind of channel gets its own loop.
trait RowSink {
    fn take(&mut self, bits: impl Iterator<Item = u32>);
}

/// The lossless compression of the EXR files rigtrace writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ExrCompression {
    /// zlib in blocks of 16 scan lines, deflated on all cores at level 1: the default. A 2048
    /// ODS frame's 12 channels take 0.43-0.59 s of CPU and 55.6 MB, about a quarter of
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

/// Writes one EXR layer with the given channels (see [`ExrChannel`]), ZIP-compressed
/// ([`ExrCompression::Zip`]), atomically.
pub fn write_exr(path: &Path, width: u32, height: u32, channels: Vec<ExrChannel>) -> Result<()> {
    write_exr_with(path, width, height, channels, ExrCompression::Zip)
}

/// [`write_exr`] with a chosen compression. A channel whose samples do not cover the image,
/// or two channels with the same name, are an error naming them, and nothing is written.
/// Only ZIP reads borrowed samples in place; the others go through exr's own writer, which
/// takes each channel as a vector of its own (owned ones are moved, borrowed ones copied).
pub fn write_exr_with(
    path: &Path,
    width: u32,
    height: u32,
    mut channels: Vec<ExrChannel>,
    compression: ExrCompression,
) -> Result<()> {
    use exr::prelude::{
        AnyChannel, AnyChannels, Compression, Encoding, FlatSamples, Image, Layer, LayerAttributes,
        SmallVec, WritableImage,
    };
    let (width, height) = (width as usize, height as usize);
    let invalid = |message: String| Error::Invalid(format!("{}: {message}", path.display()));
    for c in &channels {
        if c.covered(width) != width * height {
            let has = match &c.samples {
                Samples::PerRow(rows) => format!("{} rows", rows.len()),
                _ => format!("{} samples", c.covered(width)),
            };
            let message = format!(
                "EXR channel {} has {has}, expected {width}x{height}",
                c.name
            );
            return Err(invalid(message));
        }
    }
    // The file lists its channels sorted by name, and each block stores them in that order.
    channels.sort_by(|a, b| a.name.cmp(&b.name));
    if let Some(pair) = channels.windows(2).find(|p| p[0].name == p[1].name) {
        return Err(invalid(format!("two EXR channels named {}", pair[0].name)));
    }
    let compression = match compression {
        ExrCompression::Zip => {
            return write_atomic_with(path, |tmp| {
                write_zip_exr(tmp, width, height, &channels).map_err(|e| Error::parse(tmp, e))
            });
        }
        ExrCompression::Piz => Compression::PIZ,
        ExrCompression::Rle => Compression::RLE,
        ExrCompression::None => Compression::Uncompressed,
    };
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = channels
        .into_iter()
        .map(|c| {
            let name = c.name.clone();
            AnyChannel::new(name.as_str(), c.into_flat(width))
        })
        .collect();
    let encoding = Encoding {
        compression,
        ..Encoding::SMALL_LOSSLESS
    };
    let layer = Layer::new(
        (width, height),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(list),
    );
    let image = Image::from_layer(layer);
    write_atomic_with(path, |tmp| {
        image.write().to_file(tmp).map_err(|e| Error::parse(tmp, e))
    })
}

/// Scan lines per ZIP block (the EXR format's `ZIP_COMPRESSION`, exr's `ZIP16`).
const ZIP_LINES: usize = 16;

/// The header exr's own writer makes for a one-layer ZIP16 scan-line image of `channels`
/// (sorted by name) at (0, 0), with no name and no other attributes.
fn zip_header(width: usize, height: usize, channels: &[ExrChannel]) -> exr::meta::header::Header {
    use exr::meta::{BlockDescription, header::Header};
    use exr::prelude::*;
    let descriptions = channels
        .iter()
        .map(|c| ChannelDescription::named(c.name.as_str(), c.sample_type()))
        .collect();
    Header::new(Text::default(), (width, height), descriptions)
        .with_encoding(
            Compression::ZIP16,
            BlockDescription::ScanLines,
            LineOrder::Increasing,
        )
        .with_attributes(LayerAttributes::default())
}

/// Writes a one-layer scan-line image of `channels` (sorted by name, each covering the image)
/// with ZIP compression, the blocks deflated on all cores at zlib level 1 by zlib-rs, reading
/// the samples where they are. exr's own ZIP writer deflates at level 4 (with miniz_oxide):
/// on a 2048 ODS frame's 12 channels (201 MB raw) that took 2.2 s of CPU. Here the whole
/// write takes 0.43-0.59 s of CPU (0.56-0.78 s at df70cbf, which copied the film's passes
/// first, in the same hour; before that, 0.68-0.83 s with miniz_oxide at level 1), for a
/// file 7 % larger (55.6 MB against 51.9 MB). The header ([`zip_header`], checked against
/// exr's in a test) and the file layout (offset table, chunks) are exr's.
fn write_zip_exr(
    file: &Path,
    width: usize,
    height: usize,
    channels: &[ExrChannel],
) -> exr::error::UnitResult {
    use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
    use exr::block::writer::ChunksWriter;
    use exr::prelude::*;

    let header = zip_header(width, height, channels);
    let blocks = height.div_ceil(ZIP_LINES);
    let out = std::io::BufWriter::new(std::fs::File::create(file)?);
    exr::block::write(out, SmallVec::from_elem(header, 1), true, |_, writer| {
        // The blocks are packed GROUP at a time and written in order, so that only a group's
        // packed bytes are held at once (a 2048 ODS frame's 55 MB, all held, were 13 k page
        // faults). One block per job within a group, so that no core waits long on another's.
        const GROUP: usize = 32;
        for group in (0..blocks).step_by(GROUP) {
            let packed: Vec<Vec<u8>> = (group..(group + GROUP).min(blocks))
                .into_par_iter()
                .with_max_len(1)
                .map(|b| {
                    let rows = b * ZIP_LINES..((b + 1) * ZIP_LINES).min(height);
                    let split = split_block(channels, rows.clone(), width);
                    pack_block(split, || raw_block(channels, rows, width))
                })
                .collect();
            for (index, bytes) in (group..).zip(packed) {
                let block = CompressedScanLineBlock {
                    y_coordinate: (index * ZIP_LINES) as i32,
                    compressed_pixels_le: bytes,
                };
                let chunk = Chunk {
                    layer_index: 0,
                    compressed_block: CompressedBlock::ScanLine(block),
                };
                writer.write_chunk(index, chunk)?;
            }
        }
        Ok(())
    })
}

/// The bytes of lines `rows` of `channels`, uncompressed, as a ZIP block stores them when
/// deflating does not shrink them: for each line, each channel's samples of that line,
/// little-endian.
fn raw_block(channels: &[ExrChannel], rows: std::ops::Range<usize>, width: usize) -> Vec<u8> {
    struct Raw(Vec<u8>);
    impl RowSink for Raw {
        fn take(&mut self, bits: impl Iterator<Item = u32>) {
            bits.for_each(|b| self.0.extend(b.to_le_bytes()));
        }
    }
    let mut raw = Raw(Vec::with_capacity(rows.len() * width * 4 * channels.len()));
    for y in rows {
        for c in channels {
            c.row_bits(y, width, &mut raw);
        }
    }
    raw.0
}

/// [`raw_block`]'s bytes split into even- and odd-indexed halves, the first step of the
/// format's ZIP block transform (see the test module's `zip_block`). Every sample has 4
/// bytes and starts at an even offset, so its bytes 0 and 2 go to the even half and 1 and 3
/// to the odd one, without the raw bytes in between (a 1920x1440 camera's EXR spent a
/// quarter of its time building and splitting those).
fn split_block(channels: &[ExrChannel], rows: std::ops::Range<usize>, width: usize) -> Vec<u8> {
    struct Halves<'h>(&'h mut [u8], &'h mut [u8]);
    impl RowSink for Halves<'_> {
        fn take(&mut self, bits: impl Iterator<Item = u32>) {
            let pairs = self.0.chunks_exact_mut(2).zip(self.1.chunks_exact_mut(2));
            for ((e, o), bits) in pairs.zip(bits) {
                let [b0, b1, b2, b3] = bits.to_le_bytes();
                (e[0], e[1], o[0], o[1]) = (b0, b2, b1, b3);
            }
        }
    }
    let n = rows.len() * width * 4 * channels.len();
    let mut split = vec![0u8; n];
    let (even, odd) = split.split_at_mut(n / 2);
    let mut halves = even
        .chunks_exact_mut(2 * width)
        .zip(odd.chunks_exact_mut(2 * width));
    for y in rows {
        for c in channels {
            let (even, odd) = halves.next().expect("a line of a channel per chunk");
            c.row_bits(y, width, &mut Halves(even, odd));
        }
    }
    split
}

/// The rest of the ZIP block transform on [`split_block`]'s halves: each byte replaced by
/// its difference to the previous one plus 128 (mod 256), then zlib. A block that does not
/// shrink is stored as `raw()`, which readers tell by its size.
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

/// The most pixels rigtrace reads or renders in one image (2^28: a 16384 x 16384 panorama,
/// 1 GB per f32 channel). Panorama widths, camera image sizes and the headers of EXR and PFM
/// files are checked against it before their pixels are allocated; PNG and JPEG reads are
/// bounded by `image`'s own memory limit.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

/// An EXR file's header, checked against [`MAX_IMAGE_PIXELS`] before its pixels are read.
fn exr_header(path: &Path) -> Result<exr::meta::MetaData> {
    let meta =
        exr::meta::MetaData::read_from_file(path, false).map_err(|e| Error::parse(path, e))?;
    for header in &meta.headers {
        let size = header.layer_size;
        if size.area() as u64 > MAX_IMAGE_PIXELS {
            return Err(Error::parse(
                path,
                format!(
                    "a {}x{} image; expected at most {MAX_IMAGE_PIXELS} pixels",
                    size.width(),
                    size.height()
                ),
            ));
        }
    }
    Ok(meta)
}

/// The channel names of an EXR header's first layer.
fn exr_channel_names(meta: &exr::meta::MetaData) -> Vec<String> {
    meta.headers.first().map_or_else(Vec::new, |h| {
        h.channels.list.iter().map(|c| c.name.to_string()).collect()
    })
}

/// Checks that an EXR (`path`, for the message) whose channels are `names` has every channel
/// of `wanted`; the error lists what it has.
pub fn check_exr_channels<S: AsRef<str>>(path: &Path, names: &[S], wanted: &[&str]) -> Result<()> {
    if wanted
        .iter()
        .all(|w| names.iter().any(|n| n.as_ref() == *w))
    {
        return Ok(());
    }
    let found: Vec<&str> = names.iter().map(AsRef::as_ref).collect();
    let want = match wanted {
        [one] => format!("a channel named {one:?}"),
        many => format!("channels {}", many.join(", ")),
    };
    Err(Error::parse(
        path,
        format!(
            "expected {want}, found {}",
            if found.is_empty() {
                "none".to_owned()
            } else {
                found.join(", ")
            }
        ),
    ))
}

/// Reads the RGB channels of an EXR file (linear).
pub fn read_exr_rgb(path: &Path) -> Result<RgbImage> {
    use exr::prelude::*;
    check_exr_channels(
        path,
        &exr_channel_names(&exr_header(path)?),
        &["R", "G", "B"],
    )?;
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

/// Reads a PNG or JPEG image of data, not colours (a normal map): each code `c` of a channel
/// of `max` as `c / max`, with no sRGB decoding; grey images give three equal channels.
pub fn read_ldr_as_data(path: &Path) -> Result<RgbImage> {
    let img = image::open(path).map_err(|e| Error::parse(path, e))?;
    let rgb = img.to_rgb32f();
    Ok(RgbImage {
        width: rgb.width(),
        height: rgb.height(),
        pixels: rgb.pixels().map(|p| p.0).collect(),
    })
}

/// Converts a decoded image (sRGB encoded) to linear RGB. 8- and 16-bit RGB images, the
/// kinds rigtrace writes, go through a table (built once) of each code `c`'s
/// `srgb_to_linear(c as f32 / max as f32)`: exactly what `image`'s conversion to f32 and
/// [`srgb_to_linear`] give. Other layouts (grey, alpha) take `image`'s conversion to f32 RGB,
/// which is within an ulp of `c / max`, then [`srgb_to_linear`].
pub fn ldr_to_linear(img: image::DynamicImage) -> RgbImage {
    static TABLE_8: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    static TABLE_16: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    fn table(cell: &'static std::sync::OnceLock<Vec<f32>>, max: u16) -> &'static [f32] {
        cell.get_or_init(|| {
            (0..=max)
                .map(|c| srgb_to_linear(c as f32 / max as f32))
                .collect()
        })
    }
    fn lookup<T: Copy + Into<usize>>(samples: &[T], table: &[f32]) -> Vec<[f32; 3]> {
        samples
            .chunks_exact(3)
            .map(|p| [table[p[0].into()], table[p[1].into()], table[p[2].into()]])
            .collect()
    }
    let (width, height) = (img.width(), img.height());
    let pixels = match &img {
        image::DynamicImage::ImageRgb8(b) => lookup(b.as_raw(), table(&TABLE_8, 255)),
        image::DynamicImage::ImageRgb16(b) => lookup(b.as_raw(), table(&TABLE_16, 65535)),
        other => other
            .to_rgb32f()
            .pixels()
            .map(|p| p.0.map(srgb_to_linear))
            .collect(),
    };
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
    exr_header(path)?;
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

/// Reads one channel of the first layer of an EXR file by name, as floats: (width, height,
/// samples row-major, top row first). Only that channel's samples are kept in memory.
pub fn read_exr_channel(path: &Path, name: &str) -> Result<(u32, u32, Vec<f32>)> {
    use exr::prelude::*;
    let parse = |e| crate::error::Error::parse(path, e);
    // The header is read here and again by the reader below (a few hundred bytes): exr's
    // reader does not say which channel it missed, this check names the file's channels.
    check_exr_channels(path, &exr_channel_names(&exr_header(path)?), &[name])?;
    type Pixels = (Vec2<usize>, Vec<f32>);
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .specific_channels()
        .required(name)
        .collect_pixels(
            |size: Vec2<usize>, _| (size, vec![0.0f32; size.area()]),
            |(size, v): &mut Pixels, pos: Vec2<usize>, (x,): (f32,)| {
                v[pos.y() * size.width() + pos.x()] = x
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(parse)?;
    let (size, samples) = image.layer_data.channel_data.pixels;
    Ok((size.width() as u32, size.height() as u32, samples))
}

#[cfg(test)]
mod tests {
    use super::*;
    use exr::prelude::FlatSamples;

    /// Files written under a staging set stay out of place until its commit, can be read
    /// back before it, vanish if it is dropped, and belong to the newest of two sets on one
    /// directory; files elsewhere are written at once.
    #[test]
    fn output_sets_stage_commit_and_drop() {
        let root = crate::scratch::ScratchDir::new("outset");
        let (dir, other) = (root.join("out"), root.join("elsewhere"));
        let read = |p: &Path| std::fs::read_to_string(p).ok();
        let temporaries = |d: &Path| {
            std::fs::read_dir(d)
                .map(|r| {
                    r.flatten()
                        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
                        .count()
                })
                .unwrap_or(0)
        };
        let (x, y, old) = (dir.join("x.txt"), other.join("y.txt"), dir.join("old.txt"));
        write_atomic(&old, b"stale").unwrap();
        // Staged, readable, committed.
        let set = OutputSet::begin(&dir);
        write_atomic(&x, b"one").unwrap();
        write_atomic(&y, b"at once").unwrap();
        assert_eq!(read(&x), None, "x was put in place before the commit");
        assert_eq!(read(&OutputSet::readable(&x)).as_deref(), Some("one"));
        assert_eq!(
            read(&y).as_deref(),
            Some("at once"),
            "a file outside the set waited"
        );
        set.remove_at_commit(&old);
        set.commit().unwrap();
        assert_eq!(read(&x).as_deref(), Some("one"));
        assert_eq!(read(&old), None, "remove_at_commit left the file");
        drop(set);
        // Dropped uncommitted: the old file stays, no temporary file is left.
        let set = OutputSet::begin(&dir);
        write_atomic(&x, b"two").unwrap();
        write_atomic(&x, b"three").unwrap();
        drop(set);
        assert_eq!(read(&x).as_deref(), Some("one"));
        assert_eq!(temporaries(&dir), 0);
        // Two sets on one directory: a file goes to the newer, and dropping the older
        // leaves it staged.
        let (older, newer) = (OutputSet::begin(&dir), OutputSet::begin(&dir));
        write_atomic(&x, b"four").unwrap();
        drop(older);
        assert_eq!(read(&OutputSet::readable(&x)).as_deref(), Some("four"));
        newer.commit().unwrap();
        assert_eq!(read(&x).as_deref(), Some("four"));
        drop(newer);
        assert_eq!(temporaries(&dir), 0);
        let _ = std::fs::remove_dir_all(&root);
    }

    /// 8- and 16-bit RGB PNGs holding every code: each sample decodes to the sRGB formula's
    /// linear value of code / max (written out here), bit for bit, as through `image`'s f32
    /// conversion; a greyscale PNG (the general path) as through `image`'s conversion.
    #[test]
    fn ldr_images_decode_every_code_through_the_srgb_formula() {
        let dir = crate::scratch::ScratchDir::new("ldr");
        let formula = |v: f32| {
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        };
        let rgb8 = image::RgbImage::from_fn(256, 3, |x, y| {
            image::Rgb([x as u8, (x as u8).wrapping_add(y as u8), 255 - x as u8])
        });
        let rgb16 = image::ImageBuffer::<image::Rgb<u16>, _>::from_fn(256, 256, |x, y| {
            let c = (y * 256 + x) as u16;
            image::Rgb([c, c.wrapping_mul(7), 65535 - c])
        });
        let grey = image::GrayImage::from_fn(256, 1, |x, _| image::Luma([x as u8]));
        for (name, img, max) in [
            ("rgb8.png", image::DynamicImage::ImageRgb8(rgb8), 255.0),
            ("rgb16.png", image::DynamicImage::ImageRgb16(rgb16), 65535.0),
            ("grey.png", image::DynamicImage::ImageLuma8(grey), 255.0),
        ] {
            let path = dir.join(name);
            img.save(&path).unwrap();
            let got = read_ldr_as_linear(&path).unwrap();
            let codes = image::open(&path).unwrap().into_rgb16();
            assert_eq!((got.width, got.height), codes.dimensions());
            assert_eq!(got.pixels.len(), (got.width * got.height) as usize);
            let via_image = image::open(&path).unwrap().to_rgb32f();
            for ((p, c), f) in got
                .pixels
                .iter()
                .zip(codes.pixels())
                .zip(via_image.pixels())
            {
                for k in 0..3 {
                    let code = if max == 255.0 { c[k] / 257 } else { c[k] };
                    let want = formula(code as f32 / max);
                    if name == "grey.png" {
                        // image spreads grey to RGB in its own arithmetic (within an ulp).
                        assert!((p[k] - want).abs() <= 1e-6 * want.max(1e-3), "code {code}");
                    } else {
                        assert_eq!(p[k].to_bits(), want.to_bits(), "{name}: code {code}");
                        // The table path equals image's conversion, which the old path took.
                        assert_eq!(p[k].to_bits(), srgb_to_linear(f[k]).to_bits(), "{name}");
                    }
                }
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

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
        let dir = crate::scratch::ScratchDir::new("zip");
        let path = dir.join("t.exr");
        let channels = vec![
            ExrChannel::f32("smooth", &smooth),
            ExrChannel::f32("noise", noise.clone()),
            ExrChannel::f32("A", &special),
            ExrChannel::u32("objectId", &ids),
            ExrChannel::u32("noiseId", noise_ids.clone()),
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
        // One channel by name, as floats: the same bits, ids converted; a missing one named.
        let (rw, rh, got) = read_exr_channel(&path, "A").unwrap();
        assert_eq!((rw, rh, f32_bits(&got)), (w, h, f32_bits(&special)));
        let (_, _, got) = read_exr_channel(&path, "objectId").unwrap();
        assert_eq!(got.len(), n);
        assert!(got.iter().zip(&ids).all(|(g, &i)| *g == i as f32));
        let err = read_exr_channel(&path, "distance").unwrap_err().to_string();
        assert!(
            err.contains("t.exr") && err.contains("\"distance\""),
            "{err}"
        );
        assert!(
            err.contains("found A, noise, noiseId, objectId, smooth"),
            "{err}"
        );
        // Noise alone: no block shrinks, every one is stored raw.
        let raw = dir.join("raw.exr");
        write_exr(&raw, w, h, vec![ExrChannel::u32("n", &noise_ids)]).unwrap();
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

    /// `srgb8` against the sRGB transfer function (IEC 61966-2-1), written out here: every
    /// 251st f32 from 0 to 1.25, each code's first value and its neighbours, and the edges
    /// (negative, NaN, infinities). Every f32 was checked once, offline: no mismatch.
    #[test]
    fn srgb8_is_the_srgb_formula() {
        let want = |x: f32| -> u8 {
            let x = x.clamp(0.0, 1.0);
            let e = if x <= 0.003_130_8 {
                12.92 * x
            } else {
                1.055 * x.powf(1.0 / 2.4) - 0.055
            };
            (e * 255.0 + 0.5) as u8
        };
        let check = |bits: u32| {
            let x = f32::from_bits(bits);
            assert_eq!(srgb8(x), want(x), "{x:e} ({bits:#x})");
        };
        (0..1.25f32.to_bits()).step_by(251).for_each(check);
        // Each code's first value, by bisection on the formula, and its neighbours.
        for code in 1..=255u8 {
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                (lo, hi) = if want(f32::from_bits(mid)) >= code {
                    (lo, mid)
                } else {
                    (mid + 1, hi)
                };
            }
            assert_eq!(want(f32::from_bits(lo - 1)), code - 1);
            (lo - 2..=lo + 2).for_each(check);
        }
        for x in [
            -0.0,
            -1e-30,
            -1.0,
            f32::NEG_INFINITY,
            f32::INFINITY,
            f32::NAN,
            2.0,
        ] {
            assert_eq!(srgb8(x), want(x), "{x}");
        }
        assert_eq!((srgb8(0.5), srgb8(0.2140), srgb8(0.2159)), (188, 127, 128));
    }

    /// A channel that does not cover the image, or a name used twice, is an error that names
    /// the channel, and nothing is written: not even the directory is created.
    #[test]
    fn mismatched_exr_channels_are_errors() {
        let dir = crate::scratch::ScratchDir::new("exr-bad");
        let path = dir.join("out/bad.exr");
        for compression in [ExrCompression::Zip, ExrCompression::Piz] {
            let write = |channels| write_exr_with(&path, 4, 3, channels, compression);
            let short = ExrChannel::f32("depth", vec![1.0; 11]);
            let err = write(vec![short]).unwrap_err().to_string();
            assert!(err.contains("bad.exr"), "{err}");
            assert!(
                err.contains("channel depth has 11 samples, expected 4x3"),
                "{err}"
            );
            let rows = ExrChannel::per_row("k", vec![0.5; 2]);
            let err = write(vec![rows]).unwrap_err().to_string();
            assert!(err.contains("channel k has 2 rows, expected 4x3"), "{err}");
            let twice = vec![
                ExrChannel::f32("Z", vec![0.0; 12]),
                ExrChannel::u32("Z", vec![0; 12]),
            ];
            let err = write(twice).unwrap_err().to_string();
            assert!(err.contains("two EXR channels named Z"), "{err}");
            assert!(!dir.join("out").exists());
        }
    }

    /// The ZIP writer's own header is the one exr's writer infers for the same image.
    #[test]
    fn zip_header_is_exr_s() {
        use exr::prelude::*;
        let (w, h) = (7, 40);
        let mut ours = vec![
            ExrChannel::u32("objectId", vec![0; w * h]),
            ExrChannel::f32("B", vec![0.0; w * h]),
            ExrChannel::f32("N.X", vec![0.0; w * h]),
        ];
        ours.sort_by(|a, b| a.name.cmp(&b.name));
        let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::from_vec(vec![
            AnyChannel::new("objectId", FlatSamples::U32(vec![0; w * h])),
            AnyChannel::new("B", FlatSamples::F32(vec![0.0; w * h])),
            AnyChannel::new("N.X", FlatSamples::F32(vec![0.0; w * h])),
        ]);
        let layer = Layer::new(
            (w, h),
            LayerAttributes::default(),
            Encoding::SMALL_LOSSLESS,
            AnyChannels::sort(list),
        );
        let theirs = Image::from_layer(layer).write().infer_meta_data();
        assert_eq!(theirs.len(), 1);
        assert_eq!(zip_header(w, h, &ours), theirs[0]);
        assert_eq!(theirs[0].compression, Compression::ZIP16);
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

    /// The format's ZIP block transform, written from its definition on the raw bytes: split
    /// into even- and odd-indexed halves, differences, zlib (or the raw bytes when that does
    /// not shrink them).
    fn zip_block(raw: Vec<u8>) -> Vec<u8> {
        let half = raw.len().div_ceil(2);
        let mut split = vec![0u8; raw.len()];
        for (k, &byte) in raw.iter().enumerate() {
            split[if k % 2 == 0 { k / 2 } else { half + k / 2 }] = byte;
        }
        pack_block(split, || raw)
    }

    /// The split path builds the same block as the format's transform of the raw bytes, for
    /// every kind of channel (owned and borrowed f32 and u32, components of triples, per-row
    /// values): random and smooth samples, a block of 3 lines of 5 pixels and one of 2 lines,
    /// compressible or not. The raw bytes are checked against the samples by hand.
    #[test]
    fn split_blocks_are_the_raw_blocks() {
        let mut state = 0x1234_5678_u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let width = 5;
        let noise: Vec<f32> = (0..width * 5).map(|_| f32::from_bits(next())).collect();
        let smooth: Vec<f32> = (0..width * 5).map(|k| k as f32 * 0.25).collect();
        let ids: Vec<u32> = (0..width * 5).map(|_| next() % 3).collect();
        let triples: Vec<[f32; 3]> = (0..width * 5)
            .map(|_| [0; 3].map(|_| f32::from_bits(next())))
            .collect();
        let rows: Vec<f32> = (0..5).map(|y| y as f32 - 1.5).collect();
        let sets = [
            vec![
                ExrChannel::f32("n", noise.clone()),
                ExrChannel::u32("i", &ids),
            ],
            vec![
                ExrChannel::f32("s", &smooth),
                ExrChannel::u32("i", ids.clone()),
                ExrChannel::component("c", &triples, 1),
                ExrChannel::per_row("r", &rows),
            ],
        ];
        for channels in &sets {
            for rows_in_block in [0..3, 3..5] {
                let raw = raw_block(channels, rows_in_block.clone(), width);
                let split = split_block(channels, rows_in_block.clone(), width);
                assert_eq!(pack_block(split, || raw.clone()), zip_block(raw.clone()));
                // Line by line, channel by channel, little-endian.
                let mut want = Vec::new();
                for y in rows_in_block {
                    let line = y * width..(y + 1) * width;
                    if channels.len() == 2 {
                        noise[line.clone()]
                            .iter()
                            .for_each(|s| want.extend(s.to_le_bytes()));
                        ids[line].iter().for_each(|s| want.extend(s.to_le_bytes()));
                    } else {
                        smooth[line.clone()]
                            .iter()
                            .for_each(|s| want.extend(s.to_le_bytes()));
                        ids[line.clone()]
                            .iter()
                            .for_each(|s| want.extend(s.to_le_bytes()));
                        triples[line]
                            .iter()
                            .for_each(|s| want.extend(s[1].to_le_bytes()));
                        (0..width).for_each(|_| want.extend(rows[y].to_le_bytes()));
                    }
                }
                assert_eq!(raw, want);
            }
        }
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
