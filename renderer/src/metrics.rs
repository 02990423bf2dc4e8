//! Image and depth metrics for scoring results against the truth: PSNR, WS-PSNR (the
//! latitude-weighted PSNR of equirect images), SSIM, and depth/disparity errors. Every metric
//! takes a mask (the pixels to score) so that missing-coverage bands and pole ramps can be
//! scored apart.
//!
//! Colour metrics work on display values: sRGB-encoded, clamped to [0, 1], peak 1.

use crate::io::linear_to_srgb;

/// A single-channel image of f64 values, row-major, top row first.
#[derive(Clone, Debug)]
pub struct Plane {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` values.
    pub values: Vec<f64>,
}

impl Plane {
    /// The sRGB-encoded channels of linear RGB pixels (three planes).
    pub fn srgb_channels(width: usize, height: usize, rgb: &[[f32; 3]]) -> [Plane; 3] {
        [0, 1, 2].map(|c| Plane {
            width,
            height,
            values: rgb.iter().map(|p| linear_to_srgb(p[c]) as f64).collect(),
        })
    }
}

/// Mean squared error of `a` against `b` over `mask`, with per-pixel `weight`.
fn weighted_mse(
    a: &[Plane],
    b: &[Plane],
    mask: &[bool],
    weight: impl Fn(usize) -> f64,
) -> Option<f64> {
    let (mut sum, mut wsum) = (0.0, 0.0);
    for (k, &m) in mask.iter().enumerate() {
        if !m {
            continue;
        }
        let w = weight(k);
        for (pa, pb) in a.iter().zip(b) {
            let e = pa.values[k] - pb.values[k];
            sum += w * e * e;
        }
        wsum += w * a.len() as f64;
    }
    (wsum > 0.0).then(|| sum / wsum)
}

fn psnr_of(mse: f64) -> f64 {
    if mse == 0.0 {
        f64::INFINITY
    } else {
        -10.0 * mse.log10()
    }
}

/// PSNR in dB (peak 1) of `result` against `truth` over `mask`; +inf for identical images,
/// `None` for an empty mask.
pub fn psnr(truth: &[Plane], result: &[Plane], mask: &[bool]) -> Option<f64> {
    weighted_mse(truth, result, mask, |_| 1.0).map(psnr_of)
}

/// WS-PSNR in dB of equirect images whose rows cover `[0, pi]` of elevation top to bottom
/// over `rows` rows (the rows of one eye; images may hold several eyes stacked): each pixel is
/// weighted by the cosine of its latitude, `cos((j + 0.5 - rows / 2) pi / rows)`.
pub fn ws_psnr(truth: &[Plane], result: &[Plane], mask: &[bool], rows: usize) -> Option<f64> {
    let w = truth[0].width;
    weighted_mse(truth, result, mask, |k| {
        let j = (k / w) % rows;
        ((j as f64 + 0.5 - rows as f64 / 2.0) * std::f64::consts::PI / rows as f64).cos()
    })
    .map(psnr_of)
}

/// Mean SSIM (Wang et al. 2004: 11 x 11 Gaussian window, sigma 1.5, K1 = 0.01, K2 = 0.03,
/// peak 1) over the pixels of `mask`, averaged over the channels. Windows are clipped at the
/// image border. 1 for identical images.
pub fn ssim(truth: &[Plane], result: &[Plane], mask: &[bool]) -> Option<f64> {
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let g: Vec<f64> = (-5..=5)
        .map(|i: i32| (-(i * i) as f64 / (2.0 * 1.5 * 1.5)).exp())
        .collect();
    let (w, h) = (truth[0].width, truth[0].height);
    let blur = |v: &[f64]| -> Vec<f64> {
        // Separable, normalised over the part of the window inside the image.
        let mut tmp = vec![0.0; v.len()];
        for j in 0..h {
            for i in 0..w {
                let (mut s, mut n) = (0.0, 0.0);
                for (o, gk) in g.iter().enumerate() {
                    let x = i as i64 + o as i64 - 5;
                    if x >= 0 && (x as usize) < w {
                        s += gk * v[j * w + x as usize];
                        n += gk;
                    }
                }
                tmp[j * w + i] = s / n;
            }
        }
        let mut out = vec![0.0; v.len()];
        for j in 0..h {
            for i in 0..w {
                let (mut s, mut n) = (0.0, 0.0);
                for (o, gk) in g.iter().enumerate() {
                    let y = j as i64 + o as i64 - 5;
                    if y >= 0 && (y as usize) < h {
                        s += gk * tmp[y as usize * w + i];
                        n += gk;
                    }
                }
                out[j * w + i] = s / n;
            }
        }
        out
    };
    let count = mask.iter().filter(|m| **m).count();
    if count == 0 {
        return None;
    }
    let mut total = 0.0;
    for (a, b) in truth.iter().zip(result) {
        let (x, y) = (&a.values, &b.values);
        let mx = blur(x);
        let my = blur(y);
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(y).map(|(p, q)| p * q).collect();
        let (sxx, syy, sxy) = (blur(&xx), blur(&yy), blur(&xy));
        let mut sum = 0.0;
        for k in (0..w * h).filter(|&k| mask[k]) {
            let (vx, vy) = (
                (sxx[k] - mx[k] * mx[k]).max(0.0),
                (syy[k] - my[k] * my[k]).max(0.0),
            );
            let cov = sxy[k] - mx[k] * my[k];
            sum += ((2.0 * mx[k] * my[k] + c1) * (2.0 * cov + c2))
                / ((mx[k] * mx[k] + my[k] * my[k] + c1) * (vx + vy + c2));
        }
        total += sum / count as f64;
    }
    Some(total / truth.len() as f64)
}

/// Errors of an estimated depth or disparity map against the truth, over a mask.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorStats {
    /// Pixels in the mask with a finite truth.
    pub pixels: usize,
    /// Share of those where the estimate is finite (valid).
    pub density: f64,
    /// Mean absolute error over valid pixels.
    pub mae: f64,
    /// Root-mean-square error over valid pixels.
    pub rmse: f64,
    /// Mean of |error| / truth over valid pixels.
    pub abs_rel: f64,
    /// Shares of valid pixels off by more than 0.5, 1, 2 and 4 (units of the map).
    pub bad: [f64; 4],
}

/// The thresholds of [`ErrorStats::bad`].
pub const BAD_THRESHOLDS: [f64; 4] = [0.5, 1.0, 2.0, 4.0];

/// Error statistics of `estimate` against `truth` over `mask` (non-finite truth pixels are
/// skipped; non-finite estimates count as invalid). `None` where no pixel qualifies.
pub fn error_stats(truth: &[f64], estimate: &[f64], mask: &[bool]) -> Option<ErrorStats> {
    let (mut pixels, mut valid) = (0usize, 0usize);
    let (mut abs, mut sq, mut rel) = (0.0, 0.0, 0.0);
    let mut bad = [0usize; 4];
    for k in 0..truth.len() {
        if !mask[k] || !truth[k].is_finite() {
            continue;
        }
        pixels += 1;
        if !estimate[k].is_finite() {
            continue;
        }
        valid += 1;
        let e = (estimate[k] - truth[k]).abs();
        abs += e;
        sq += e * e;
        if truth[k] != 0.0 {
            rel += e / truth[k].abs();
        }
        for (b, t) in bad.iter_mut().zip(BAD_THRESHOLDS) {
            if e > t {
                *b += 1;
            }
        }
    }
    if pixels == 0 {
        return None;
    }
    let v = valid.max(1) as f64;
    Some(ErrorStats {
        pixels,
        density: valid as f64 / pixels as f64,
        mae: abs / v,
        rmse: (sq / v).sqrt(),
        abs_rel: rel / v,
        bad: bad.map(|b| b as f64 / v),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(w: usize, h: usize, f: impl Fn(usize, usize) -> f64) -> Plane {
        Plane {
            width: w,
            height: h,
            values: (0..w * h).map(|k| f(k % w, k / w)).collect(),
        }
    }

    #[test]
    fn identical_images_score_infinite_psnr_and_ssim_one() {
        let a = plane(32, 16, |i, j| ((i * 7 + j * 13) % 17) as f64 / 16.0);
        let mask = vec![true; 32 * 16];
        let one = [a.clone()];
        assert_eq!(psnr(&one, &one, &mask), Some(f64::INFINITY));
        assert_eq!(ws_psnr(&one, &one, &mask, 16), Some(f64::INFINITY));
        assert!((ssim(&one, &one, &mask).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(psnr(&one, &one, &vec![false; 512]), None);
    }

    #[test]
    fn a_one_pixel_shift_of_stripes_is_worked_out_by_hand() {
        // Columns alternate 0 and 1; shifted by one pixel every value flips: MSE 1, PSNR 0 dB,
        // and the structure is anti-correlated (SSIM < 0).
        let a = [plane(16, 8, |i, _| (i % 2) as f64)];
        let b = [plane(16, 8, |i, _| ((i + 1) % 2) as f64)];
        let mask = vec![true; 128];
        assert!((psnr(&a, &b, &mask).unwrap() - 0.0).abs() < 1e-12);
        assert!(ssim(&a, &b, &mask).unwrap() < 0.0);
        // A constant error of 0.1: MSE 0.01, PSNR 20 dB, in WS-PSNR too.
        let c = [plane(16, 8, |i, _| (i % 2) as f64 * 0.8 + 0.1)];
        let d = [plane(16, 8, |i, _| (i % 2) as f64 * 0.8 + 0.2)];
        assert!((psnr(&c, &d, &mask).unwrap() - 20.0).abs() < 1e-9);
        assert!((ws_psnr(&c, &d, &mask, 8).unwrap() - 20.0).abs() < 1e-9);
    }

    #[test]
    fn ws_psnr_weights_the_equator() {
        // An error only in the top row counts for less than the same error at the equator.
        let t = [plane(8, 8, |_, _| 0.5)];
        let top = [plane(8, 8, |_, j| if j == 0 { 0.6 } else { 0.5 })];
        let mid = [plane(8, 8, |_, j| if j == 4 { 0.6 } else { 0.5 })];
        let mask = vec![true; 64];
        assert_eq!(psnr(&t, &top, &mask), psnr(&t, &mid, &mask));
        assert!(ws_psnr(&t, &top, &mask, 8).unwrap() > ws_psnr(&t, &mid, &mask, 8).unwrap());
    }

    #[test]
    fn a_constant_disparity_offset_is_worked_out_by_hand() {
        let truth: Vec<f64> = (0..100).map(|k| 2.0 + k as f64 * 0.1).collect();
        let mut est: Vec<f64> = truth.iter().map(|t| t + 1.5).collect();
        est[0] = f64::INFINITY; // one invalid pixel
        let mask = vec![true; 100];
        let s = error_stats(&truth, &est, &mask).unwrap();
        assert_eq!(s.pixels, 100);
        assert!((s.density - 0.99).abs() < 1e-12);
        assert!((s.mae - 1.5).abs() < 1e-12 && (s.rmse - 1.5).abs() < 1e-12);
        assert_eq!(s.bad, [1.0, 1.0, 0.0, 0.0]);
        let rel: f64 = (1..100).map(|k| 1.5 / truth[k]).sum::<f64>() / 99.0;
        assert!((s.abs_rel - rel).abs() < 1e-12);
    }
}
