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

/// Per-pixel SSIM (Wang et al. 2004: 11 x 11 Gaussian window, sigma 1.5, K1 = 0.01,
/// K2 = 0.03, peak 1) of `result` against `truth`, averaged over the channels: one value per
/// pixel, row-major. The image is taken as horizontal bands of rows, `bands` (non-empty row
/// ranges that tile the height, top to bottom), and windows are clipped at each band's
/// edges and renormalised: so that no window mixes the two eyes of an over-under panorama, or
/// an eye's covered rows with its missing bands. With `wrap` the windows wrap around from the
/// last column to the first (an equirect's seam), else they are clipped at the sides too.
/// Every value is 1 for identical images.
///
/// # Panics
/// If the bands do not tile the height, or the planes differ in size.
pub fn ssim_map(
    truth: &[Plane],
    result: &[Plane],
    bands: &[std::ops::Range<usize>],
    wrap: bool,
) -> Vec<f64> {
    use rayon::prelude::*;
    let (w, h) = (truth[0].width, truth[0].height);
    let tiles = bands.first().is_some_and(|b| b.start == 0)
        && bands.last().is_some_and(|b| b.end == h)
        && bands.iter().all(|b| b.start < b.end)
        && bands.windows(2).all(|p| p[0].end == p[1].start);
    assert!(
        tiles,
        "ssim_map: bands {bands:?}; expected non-empty row ranges that tile 0..{h}"
    );
    // Each row's band.
    let band_of: Vec<std::ops::Range<usize>> = bands
        .iter()
        .flat_map(|b| std::iter::repeat_n(b.clone(), b.len()))
        .collect();
    assert!(
        truth.len() == result.len()
            && truth
                .iter()
                .chain(result)
                .all(|p| { (p.width, p.height) == (w, h) && p.values.len() == w * h }),
        "ssim_map: expected {} truth and result planes of {w}x{h} each, found {:?} and {:?}",
        truth.len(),
        truth
            .iter()
            .map(|p| (p.width, p.height))
            .collect::<Vec<_>>(),
        result
            .iter()
            .map(|p| (p.width, p.height))
            .collect::<Vec<_>>()
    );
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let g: [f64; 11] = std::array::from_fn(|o| {
        let i = o as f64 - 5.0;
        (-(i * i) / (2.0 * 1.5 * 1.5)).exp()
    });
    let mut map = vec![0.0; w * h];
    let mut horizontal = vec![[0.0f64; 5]; w * h];
    for (a, b) in truth.iter().zip(result) {
        // The window's weighted means of x, y, x^2, y^2 and xy, normalised over the part of
        // the window inside the band: first along rows (around the seam with `wrap`)...
        horizontal
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(j, out)| {
                let (x, y) = (&a.values[j * w..][..w], &b.values[j * w..][..w]);
                for (i, o) in out.iter_mut().enumerate() {
                    let (mut s, mut n) = ([0.0; 5], 0.0);
                    let taps = if wrap {
                        0..11
                    } else {
                        5usize.saturating_sub(i)..11.min(w + 5 - i)
                    };
                    // Only the windows that cross a side wrap (a division per tap).
                    let inside = i >= 5 && i + 5 < w;
                    for k in taps {
                        // Column i + k - 5, modulo w (5 w keeps it from going below 0).
                        let t = if inside {
                            i + k - 5
                        } else {
                            (i + k + 5 * w - 5) % w
                        };
                        let (gk, p, q) = (g[k], x[t], y[t]);
                        s[0] += gk * p;
                        s[1] += gk * q;
                        s[2] += gk * (p * p);
                        s[3] += gk * (q * q);
                        s[4] += gk * (p * q);
                        n += gk;
                    }
                    *o = s.map(|v| v / n);
                }
            });
        // ...then down columns, within the band, and the pixel's SSIM added to the map.
        let row_sums = || vec![[0.0f64; 5]; w];
        map.par_chunks_mut(w)
            .enumerate()
            .for_each_init(row_sums, |sums, (j, out)| {
                let band = &band_of[j];
                let window = j.saturating_sub(5).max(band.start)..(j + 6).min(band.end);
                sums.fill([0.0; 5]);
                let mut n = 0.0;
                for t in window {
                    let gk = g[t + 5 - j];
                    for (s, v) in sums.iter_mut().zip(&horizontal[t * w..][..w]) {
                        for c in 0..5 {
                            s[c] += gk * v[c];
                        }
                    }
                    n += gk;
                }
                for (o, s) in out.iter_mut().zip(sums.iter()) {
                    let [mx, my, sxx, syy, sxy] = s.map(|v| v / n);
                    let (vx, vy) = ((sxx - mx * mx).max(0.0), (syy - my * my).max(0.0));
                    let cov = sxy - mx * my;
                    *o += ((2.0 * mx * my + c1) * (2.0 * cov + c2))
                        / ((mx * mx + my * my + c1) * (vx + vy + c2));
                }
            });
    }
    let channels = truth.len() as f64;
    map.iter_mut().for_each(|v| *v /= channels);
    map
}

/// The mean of `values` over the pixels of `mask`; `None` for an empty mask.
pub fn masked_mean(values: &[f64], mask: &[bool]) -> Option<f64> {
    assert_eq!(values.len(), mask.len(), "a mask value per pixel");
    let (sum, count) = values
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .fold((0.0, 0usize), |(s, n), (v, _)| (s + v, n + 1));
    (count > 0).then(|| sum / count as f64)
}

/// Mean SSIM ([`ssim_map`] of one image) over the pixels of `mask`; 1 for identical images,
/// `None` for an empty mask.
pub fn ssim(truth: &[Plane], result: &[Plane], mask: &[bool]) -> Option<f64> {
    let whole = 0..truth[0].height;
    masked_mean(
        &ssim_map(truth, result, std::slice::from_ref(&whole), false),
        mask,
    )
}

/// Errors of an estimated depth or disparity map against the truth, over a mask.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorStats {
    /// Pixels in the mask with a finite truth.
    pub pixels: usize,
    /// Share of those where the estimate is finite (valid).
    pub density: f64,
    /// The errors over the valid pixels; `None` where none is valid (an estimate of only
    /// NaN has no error to report, and must not read as a perfect one).
    pub errors: Option<Errors>,
}

/// Errors over the valid pixels of an [`ErrorStats`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Errors {
    /// Mean absolute error over valid pixels.
    pub mae: f64,
    /// Root-mean-square error over valid pixels.
    pub rmse: f64,
    /// Mean of |error| / |truth| over the valid pixels whose truth is not 0.
    pub abs_rel: f64,
    /// Shares of valid pixels off by more than 0.5, 1, 2 and 4 (units of the map).
    pub bad: [f64; 4],
}

/// The thresholds of [`Errors::bad`].
pub const BAD_THRESHOLDS: [f64; 4] = [0.5, 1.0, 2.0, 4.0];

/// Error statistics of `estimate` against `truth` over `mask` (non-finite truth pixels are
/// skipped; non-finite estimates count as invalid). `None` where no pixel qualifies. AbsRel
/// is the mean over the valid pixels whose truth is not 0 (`NaN` if there are none).
pub fn error_stats(truth: &[f64], estimate: &[f64], mask: &[bool]) -> Option<ErrorStats> {
    let (mut pixels, mut valid, mut rel_pixels) = (0usize, 0usize, 0usize);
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
            rel_pixels += 1;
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
    let v = valid as f64;
    Some(ErrorStats {
        pixels,
        density: valid as f64 / pixels as f64,
        errors: (valid > 0).then(|| Errors {
            mae: abs / v,
            rmse: (sq / v).sqrt(),
            abs_rel: rel / rel_pixels as f64,
            bad: bad.map(|b| b as f64 / v),
        }),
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

    /// SSIM at pixel (i, j) written out from its definition: a 2-D Gaussian window (the
    /// product of two sigma-1.5 Gaussians of radius 5), cut to the rows `top..bottom` and the
    /// image's columns (or, with `wrap`, with columns at the shortest distance around the
    /// image, for images wider than the window) and renormalised, over the channels' means.
    fn ssim_by_definition(
        a: &[Plane],
        b: &[Plane],
        (i, j): (usize, usize),
        rows: (usize, usize),
        wrap: bool,
    ) -> f64 {
        let (w, c1, c2) = (a[0].width, 0.0001, 0.0009);
        let mut total = 0.0;
        for (pa, pb) in a.iter().zip(b) {
            let (mut m, mut wsum) = ([0.0; 5], 0.0);
            for y in rows.0..rows.1 {
                for x in 0..w {
                    let mut dx = x as f64 - i as f64;
                    if wrap && dx.abs() > w as f64 / 2.0 {
                        dx -= dx.signum() * w as f64;
                    }
                    let dy = y as f64 - j as f64;
                    if dx.abs() > 5.0 || dy.abs() > 5.0 {
                        continue;
                    }
                    let wt = (-(dx * dx + dy * dy) / 4.5).exp();
                    let (p, q) = (pa.values[y * w + x], pb.values[y * w + x]);
                    for (acc, v) in m.iter_mut().zip([p, q, p * p, q * q, p * q]) {
                        *acc += wt * v;
                    }
                    wsum += wt;
                }
            }
            let [mx, my, sxx, syy, sxy] = m.map(|v| v / wsum);
            let (vx, vy, cov) = (sxx - mx * mx, syy - my * my, sxy - mx * my);
            total += (2.0 * mx * my + c1) * (2.0 * cov + c2)
                / ((mx * mx + my * my + c1) * (vx + vy + c2));
        }
        total / a.len() as f64
    }

    #[test]
    fn ssim_matches_its_definition_inside_corners_and_at_the_seam_of_two_blocks() {
        // Two channels of 24 x 28 pixels, stacked as two blocks of 14 rows (taller than the
        // window); pseudo-random values, the result a noisy, scaled copy of the truth.
        let noise = |i: usize, j: usize, c: usize| {
            (((i * 73 + j * 151 + c * 37) * 2654435761usize) % 1000) as f64 / 1000.0
        };
        let a = [0, 1].map(|c| plane(24, 28, |i, j| noise(i, j, c)));
        let b = [0, 1].map(|c| plane(24, 28, |i, j| 0.8 * noise(i, j, c) + 0.1 * noise(j, i, 2)));
        let map = ssim_map(&a, &b, &[0..14, 14..28], false);
        // Unclipped interiors, corners, and the rows either side of the seam.
        let pixels = [
            (12, 6),
            (8, 21),
            (0, 0),
            (23, 27),
            (7, 13),
            (7, 14),
            (0, 14),
            (23, 13),
        ];
        for (i, j) in pixels {
            let block = if j < 14 { (0, 14) } else { (14, 28) };
            let want = ssim_by_definition(&a, &b, (i, j), block, false);
            let got = map[j * 24 + i];
            assert!(
                (got - want).abs() < 1e-12,
                "pixel ({i}, {j}): {got} against {want}"
            );
        }
        // Bands of unequal heights (an eye's missing bands about its covered rows), with the
        // columns wrapping around: the first and last columns' windows reach across the seam.
        let bands = [0..3, 3..20, 20..28];
        let wrapped = ssim_map(&a, &b, &bands, true);
        for (i, j) in [
            (0, 0),
            (23, 2),
            (0, 3),
            (23, 10),
            (2, 19),
            (21, 20),
            (12, 27),
        ] {
            let band = bands.iter().find(|r| r.contains(&j)).unwrap();
            let want = ssim_by_definition(&a, &b, (i, j), (band.start, band.end), true);
            let got = wrapped[j * 24 + i];
            assert!(
                (got - want).abs() < 1e-12,
                "wrapped pixel ({i}, {j}): {got} against {want}"
            );
        }
        assert!((wrapped[10 * 24] - map[10 * 24]).abs() > 1e-6);
        // As one block of 28 rows, the seam's windows reach across.
        let whole = ssim_map(&a, &b, std::slice::from_ref(&(0..28)), false);
        let want = ssim_by_definition(&a, &b, (7, 13), (0, 28), false);
        assert!((whole[13 * 24 + 7] - want).abs() < 1e-12);
        assert!((whole[13 * 24 + 7] - map[13 * 24 + 7]).abs() > 1e-6);
        // The mean over a mask is the mean of the map's values there.
        let mask: Vec<bool> = (0..672).map(|k| k % 3 == 0).collect();
        let mean = (0..672).filter(|k| k % 3 == 0).map(|k| map[k]).sum::<f64>() / 224.0;
        assert!((masked_mean(&map, &mask).unwrap() - mean).abs() < 1e-12);
        assert_eq!(masked_mean(&map, &[false; 672]), None);
    }

    #[test]
    fn ssim_of_two_constant_images_is_the_luminance_term() {
        // No variance, no covariance: SSIM = (2 a b + C1) / (a^2 + b^2 + C1), C1 = 0.01^2.
        let (a, b) = (0.3, 0.5);
        let x = [plane(16, 12, |_, _| a)];
        let y = [plane(16, 12, |_, _| b)];
        let want = (2.0 * a * b + 0.0001) / (a * a + b * b + 0.0001);
        for v in ssim_map(&x, &y, &[0..6, 6..12], true) {
            assert!((v - want).abs() < 1e-12, "{v} against {want}");
        }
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
        let e = s.errors.unwrap();
        assert!((e.mae - 1.5).abs() < 1e-12 && (e.rmse - 1.5).abs() < 1e-12);
        assert_eq!(e.bad, [1.0, 1.0, 0.0, 0.0]);
        let rel: f64 = (1..100).map(|k| 1.5 / truth[k]).sum::<f64>() / 99.0;
        assert!((e.abs_rel - rel).abs() < 1e-12);
    }

    #[test]
    fn abs_rel_leaves_out_zero_truths_from_its_mean() {
        // Truth 0 (a disparity at infinite depth) has no relative error; the mean is over
        // the other two pixels: (0.5 / 2 + 1 / 4) / 2.
        let s = error_stats(&[0.0, 2.0, 4.0], &[0.5, 2.5, 5.0], &[true; 3]).unwrap();
        let e = s.errors.unwrap();
        assert!((e.abs_rel - 0.25).abs() < 1e-12, "{e:?}");
        assert!((e.mae - (0.5 + 0.5 + 1.0) / 3.0).abs() < 1e-12);
    }

    #[test]
    fn an_estimate_of_only_nan_has_no_errors_rather_than_zero_ones() {
        let truth = vec![2.0; 10];
        let s = error_stats(&truth, &[f64::NAN; 10], &[true; 10]).unwrap();
        assert_eq!((s.pixels, s.density, s.errors), (10, 0.0, None));
        assert_eq!(error_stats(&truth, &[f64::NAN; 10], &[false; 10]), None);
    }
}
