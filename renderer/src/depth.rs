//! Jump depth maps (spec section 5): greyscale images of inverse depth,
//! `value = minimum_encodable_depth / depth` clamped to [0, 1] (0 = infinitely far), over-under
//! like the colour stitches. 16-bit PNGs hold `round(value * 65535)`, 8-bit ones
//! `round(value * 255)`.

use std::path::Path;

use rayon::prelude::*;

use crate::error::{Error, Result};

/// Encodes a depth (metres; +inf allowed) as a 16-bit value.
pub fn encode16(depth: f32, minimum_encodable_depth: f64) -> u16 {
    encode(depth as f64, minimum_encodable_depth, 16)
}

/// Encodes a depth (metres; +inf allowed) as a `bits`-bit code (8 or 16):
/// `round(max_code * clamp(minimum_encodable_depth / depth, 0, 1))`; NaN encodes as 0, and a
/// negative depth (no distance; no caller passes one) as the nearest code, as 0 does.
pub fn encode(depth: f64, minimum_encodable_depth: f64, bits: u8) -> u16 {
    let max_code = if bits == 8 { 255.0 } else { 65535.0 };
    let v = if depth.is_nan() {
        0.0
    } else if depth <= 0.0 {
        1.0
    } else {
        (minimum_encodable_depth / depth).clamp(0.0, 1.0)
    };
    (v * max_code).round() as u16
}

/// Decodes an encoded value in [0, 1] to metres (+inf for 0).
pub fn decode(value: f64, minimum_encodable_depth: f64) -> f64 {
    if value <= 0.0 {
        f64::INFINITY
    } else {
        minimum_encodable_depth / value
    }
}

/// The largest depth error of 16-bit quantisation at `depth` metres: half a code step,
/// `d^2 / (2 * 65535 * min)` to first order (exact bound below).
pub fn quantisation_error16(depth: f64, minimum_encodable_depth: f64) -> f64 {
    let v = minimum_encodable_depth / depth;
    let step = 0.5 / 65535.0;
    if v <= step {
        return f64::INFINITY;
    }
    (minimum_encodable_depth / (v - step) - depth).max(depth - minimum_encodable_depth / (v + step))
}

/// Writes depths (metres, row-major, top row first) as a 16-bit Jump inverse-depth PNG.
pub fn write_png16(
    path: &Path,
    width: u32,
    height: u32,
    depth: &[f32],
    minimum_encodable_depth: f64,
) -> Result<()> {
    let values = depth
        .par_iter()
        .map(|&d| encode16(d, minimum_encodable_depth))
        .collect();
    crate::io::write_png_gray16(path, width, height, values)
}

/// A decoded depth map.
#[derive(Clone, Debug)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bits per sample of the file (8 or 16).
    pub bits: u8,
    /// Depth in metres (+inf where the value is 0), row-major, top row first.
    pub depth: Vec<f64>,
}

/// Reads an 8- or 16-bit greyscale Jump depth PNG and decodes it to metres. Colour images and
/// other formats are errors that say what was found.
pub fn read_png(path: &Path, minimum_encodable_depth: f64) -> Result<DepthMap> {
    let img = image::open(path).map_err(|e| Error::parse(path, e))?;
    let (width, height) = (img.width(), img.height());
    let (bits, values): (u8, Vec<f64>) = match img {
        image::DynamicImage::ImageLuma8(b) => (
            8,
            b.into_raw().into_iter().map(|v| v as f64 / 255.0).collect(),
        ),
        image::DynamicImage::ImageLuma16(b) => (
            16,
            b.into_raw()
                .into_iter()
                .map(|v| v as f64 / 65535.0)
                .collect(),
        ),
        other => {
            return Err(Error::parse(
                path,
                format!(
                    "expected an 8- or 16-bit greyscale depth image, found {:?}",
                    other.color()
                ),
            ));
        }
    };
    Ok(DepthMap {
        width,
        height,
        bits,
        depth: values
            .into_iter()
            .map(|v| decode(v, minimum_encodable_depth))
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_follows_spec_section_5() {
        // min / depth, clamped, times 65535, rounded.
        assert_eq!(encode16(0.3, 0.3), 65535);
        assert_eq!(encode16(0.1, 0.3), 65535);
        assert_eq!(encode16(0.75, 0.375), 32768); // 0.5 * 65535 = 32767.5 -> 32768
        assert_eq!(encode16(f32::INFINITY, 0.3), 0);
        assert_eq!(decode(0.0, 0.3), f64::INFINITY);
        assert!((decode(0.5, 0.3) - 0.6).abs() < 1e-15);
        let e = quantisation_error16(5.0, 0.3);
        let approx = 25.0 / (2.0 * 65535.0 * 0.3);
        assert!((e - approx).abs() < 0.01 * approx);
    }

    #[test]
    fn reads_8_and_16_bit_depth_pngs_and_rejects_colour() {
        let dir = crate::scratch::ScratchDir::new("depth");
        let p16 = dir.join("d16.png");
        // 0.5 m, 1 m, 2 m and infinity with a minimum encodable depth of 0.5 m.
        write_png16(&p16, 2, 2, &[0.5, 1.0, 2.0, f32::INFINITY], 0.5).unwrap();
        let m = read_png(&p16, 0.5).unwrap();
        assert_eq!((m.width, m.height, m.bits), (2, 2, 16));
        for (got, want) in m.depth.iter().zip([0.5, 1.0, 2.0]) {
            assert!(
                (got - want).abs() <= quantisation_error16(want, 0.5) + 1e-12,
                "{got} vs {want}"
            );
        }
        assert_eq!(m.depth[3], f64::INFINITY);
        let p8 = dir.join("d8.png");
        image::GrayImage::from_raw(2, 1, vec![255, 51])
            .unwrap()
            .save(&p8)
            .unwrap();
        let m = read_png(&p8, 0.3).unwrap();
        assert_eq!(m.bits, 8);
        assert!((m.depth[0] - 0.3).abs() < 1e-12 && (m.depth[1] - 0.3 * 5.0).abs() < 1e-12);
        let rgb = dir.join("rgb.png");
        image::RgbImage::new(2, 2).save(&rgb).unwrap();
        let err = read_png(&rgb, 0.3).unwrap_err().to_string();
        assert!(
            err.contains("rgb.png") && err.contains("greyscale"),
            "{err}"
        );
    }
}
