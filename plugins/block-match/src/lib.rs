//! # rigtrace-block-match
//!
//! A local stereo matcher: one matching cost per pixel and disparity, computed over a square
//! window, and the cheapest disparity wins.
//!
//! ## Algorithm
//! 1. Both images are converted to luminance, `Y = 0.2126 R + 0.7152 G + 0.0722 B` (linear).
//! 2. Matching cost of left pixel (x, y) at disparity d against right pixel (x - d, y), over a
//!    `window` x `window` neighbourhood, one of:
//!    - `census`: the census transform of each image over the window (one bit per window
//!      pixel other than the centre: "darker than the centre"), the Hamming distance between
//!      the strings of the two pixels, summed over the window (Zabih and Woodfill's census
//!      matching; the sum makes the cost curve smooth enough for the subpixel fit: the single
//!      pixel's Hamming distance alone gave a subpixel error of 0.27 px on a slanted plane).
//!      Robust to gain and offset differences between the eyes and to outliers.
//!    - `zncc`: `1 - ZNCC`, where ZNCC is the zero-mean normalised cross-correlation of the
//!      two windows (in [-1, 1]; the cost is in [0, 2]). Left pixels whose window is flat
//!      (luminance standard deviation below 1e-4) have no defined correlation and are invalid.
//! 3. Winner-take-all over `[min_disparity, max_disparity]` (ties go to the smaller disparity).
//! 4. Left-right check (`lr_check`): the right-to-left map is read from the same cost volume
//!    (right pixel x' is matched against left pixels x' + d) and a left pixel is invalidated
//!    when `|d_L(x) - d_R(x - d_L(x))| > lr_tolerance`. This removes occluded pixels (seen by
//!    the left eye only) and most mismatches.
//! 5. Subpixel refinement (`subpixel`): a parabola through the costs at d - 1, d, d + 1 moves
//!    the winner by at most half a pixel; winners at either end of the search range are not
//!    refined.
//!
//! ## Conventions
//! - A point at left-image pixel x is at right-image pixel x - d on the same row, d >= 0
//!   ([`StereoPair`]). The output is in the left image's pixel grid; `f32::INFINITY` marks an
//!   invalid pixel.
//! - Windows that reach past the top or bottom edge repeat the edge row; past the left or right
//!   edge they repeat the edge column, or, with `wrap`, continue on the other side.
//! - Without `wrap`, disparities whose match x - d would leave the image are not searched; a
//!   pixel with no disparity left in range is invalid, and so is a pixel whose winner is the
//!   largest disparity that still stays inside the image (the true minimum may lie outside).
//!   With `wrap` (the two eyes of an equirect panorama), x - d < 0 continues at the right edge
//!   and every disparity is searched.
//! - Disparities must satisfy `min_disparity <= max_disparity < width`.
//!
//! ## Parameters
//! | name | type | default | meaning |
//! |---|---|---|---|
//! | `window` | int | 7 | window edge in pixels, odd (census: 3..=15; zncc: 3..=63) |
//! | `cost` | text | `census` | `census` or `zncc` |
//! | `lr_check` | bool | true | left-right consistency check |
//! | `lr_tolerance` | float | 1.0 | largest accepted left-right disagreement, pixels |
//! | `subpixel` | bool | true | parabola-fit subpixel refinement |
//!
//! ## Cost
//! Time is O(W H D) Hamming distances and additions for census (running sums in both
//! directions; plus O(W H window^2) for the transform) and O(W H D window) multiply-adds for
//! ZNCC. Rows are processed in parallel (rayon), census in bands of 32 rows; the memory per
//! task is one row of the cost volume (`4 W D` bytes) and, for census, the Hamming distances
//! of the `window` rows in the vertical window (`2 window (W + window) D` bytes), besides
//! whole-image data for both eyes: the census strings (`16 W H` bytes per 64-bit word) or,
//! for ZNCC, the centred luminance and the window means and inverse deviations (`24 W H`
//! bytes).

// `!(x >= 0.0)` rejects NaN along with the out-of-range values (as in rigtrace-renderer).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use rayon::prelude::*;
use rigtrace_renderer::census::{
    Geometry, Selection, census_transform, hamming, luminance, pad_row, select_row,
};
use rigtrace_renderer::plugin::{
    DisparityMap, ParamKind, ParamSpec, Params, PluginInfo, StereoMatcher, StereoPair,
};

/// The plugin's name, description and parameters.
pub static INFO: PluginInfo = PluginInfo {
    name: "block-match",
    description: "Local block matching (census or ZNCC window cost, winner-take-all, left-right check, subpixel parabola)",
    params: &[
        ParamSpec {
            name: "window",
            kind: ParamKind::Int,
            default: "7",
            doc: "census/ZNCC window edge in pixels, odd (census 3..15, zncc 3..63)",
        },
        ParamSpec {
            name: "cost",
            kind: ParamKind::Text,
            default: "census",
            doc: "matching cost: census (Hamming distance of census transforms) or zncc",
        },
        Selection::PARAMS[0],
        Selection::PARAMS[1],
        Selection::PARAMS[2],
    ],
};

/// The block-matching stereo matcher (see the crate documentation).
#[derive(Clone, Copy, Debug, Default)]
pub struct BlockMatch;

impl StereoMatcher for BlockMatch {
    fn info(&self) -> &'static PluginInfo {
        &INFO
    }

    /// Matches `pair` with `params` (validated against [`INFO`]); errors name the offending
    /// parameter or pair property.
    fn match_pair(&self, pair: &StereoPair, params: &Params) -> Result<DisparityMap, String> {
        let settings = Settings::from_params(params)?;
        block_match(pair, &settings)
    }
}

/// The matching cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cost {
    /// Hamming distance between census transforms.
    Census,
    /// One minus the zero-mean normalised cross-correlation.
    Zncc,
}

/// Typed, checked parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Window edge in pixels (odd; census 3..=15, zncc 3..=63).
    pub window: usize,
    /// The matching cost.
    pub cost: Cost,
    /// How disparities are picked from the costs: the left-right check and subpixel
    /// refinement.
    pub selection: Selection,
}

impl Settings {
    /// Reads and checks the parameters declared in [`INFO`]. Errors for an even or
    /// out-of-range window, an unknown cost name or a negative tolerance.
    pub fn from_params(p: &Params) -> Result<Settings, String> {
        let cost = match p.text("cost") {
            "census" => Cost::Census,
            "zncc" => Cost::Zncc,
            other => {
                return Err(format!("--param cost={other}: expected census or zncc"));
            }
        };
        let window = p.int("window");
        let max_window = match cost {
            Cost::Census => 15,
            Cost::Zncc => 63,
        };
        if window < 3 || window > max_window || window % 2 == 0 {
            return Err(format!(
                "--param window={window}: expected an odd number of pixels in 3..={max_window} for cost {}",
                p.text("cost")
            ));
        }
        Ok(Settings {
            window: window as usize,
            cost,
            selection: Selection::from_params(p)?,
        })
    }
}

/// Runs block matching on a pair with checked `settings`. The map has the left image's size;
/// invalid pixels are `f32::INFINITY`, valid ones lie in `[min_disparity, max_disparity]`.
pub fn block_match(pair: &StereoPair, settings: &Settings) -> Result<DisparityMap, String> {
    let g = Geometry::of(pair)?;
    let left = luminance(&pair.left);
    let right = luminance(&pair.right);
    let disparity = match settings.cost {
        Cost::Census => match census_words(settings.window) {
            1 => census_match::<1>(&left, &right, g, settings),
            2 => census_match::<2>(&left, &right, g, settings),
            3 => census_match::<3>(&left, &right, g, settings),
            _ => census_match::<4>(&left, &right, g, settings),
        },
        Cost::Zncc => zncc_match(&left, &right, g, settings),
    };
    Ok(DisparityMap {
        width: pair.left.width,
        height: pair.left.height,
        disparity,
    })
}

/// Number of 64-bit words holding the census string of a `window` x `window` window
/// (`window^2 - 1` bits).
fn census_words(window: usize) -> usize {
    (window * window - 1).div_ceil(64)
}

/// Row `y + dy` clamped into the image.
fn clamp_row(y: usize, dy: isize, h: usize) -> usize {
    (y as isize + dy).clamp(0, h as isize - 1) as usize
}

/// Rows per parallel task of the census matcher (each task re-reads `window - 1` rows of
/// Hamming distances to fill its vertical window).
const BAND: usize = 32;

/// Census block matching with `N`-word census strings: the Hamming distances between census
/// strings are summed over the window (Zabih and Woodfill's census matching), with running
/// sums in both directions, so each (pixel, disparity) costs one Hamming distance and a few
/// additions.
fn census_match<const N: usize>(
    left: &[f32],
    right: &[f32],
    g: Geometry,
    s: &Settings,
) -> Vec<f32> {
    let (w, h, nd, win) = (g.w, g.h, g.nd, s.window);
    let r = win / 2;
    let dmax = g.dmax();
    let cl = census_transform::<N>(left, w, h, win, g.wrap);
    let cr = census_transform::<N>(right, w, h, win, g.wrap);
    // Padded census rows: left columns -r..w+r, right columns -r-dmax..w+r.
    let (lw, rw) = (w + 2 * r, w + 2 * r + dmax);
    let mut out = vec![f32::INFINITY; w * h];
    out.par_chunks_mut(BAND * w).enumerate().for_each_init(
        || CensusScratch::<N> {
            pl: vec![[0; N]; lw],
            pr: vec![[0; N]; rw],
            ring: vec![0; win * lw * nd],
            colsum: vec![0; lw * nd],
            acc: vec![0; nd],
            cost: vec![0.0; w * nd],
            right: vec![0.0; w],
        },
        |sc, (band, rows)| {
            let y0 = (band * BAND) as isize;
            let r = r as isize;
            sc.colsum.fill(0);
            for t in y0 - r..y0 + r {
                sc.add_row(&cl, &cr, &g, win, t);
            }
            for (k, row) in rows.chunks_mut(w).enumerate() {
                let y = y0 + k as isize;
                sc.add_row(&cl, &cr, &g, win, y + r);
                // colsum now holds rows y - r ..= y + r: sum columns x - r ..= x + r.
                let (colsum, acc, cost) = (&sc.colsum, &mut sc.acc, &mut sc.cost);
                acc.fill(0);
                for c in colsum[..2 * r as usize * nd].chunks_exact(nd) {
                    for (a, &v) in acc.iter_mut().zip(c) {
                        *a += v;
                    }
                }
                for x in 0..w {
                    let enter = &colsum[(x + 2 * r as usize) * nd..][..nd];
                    let leave = &colsum[x * nd..][..nd];
                    let c = &mut cost[x * nd..(x + 1) * nd];
                    for (((a, ci), &e), &l) in
                        acc.iter_mut().zip(c.iter_mut()).zip(enter).zip(leave)
                    {
                        *a += e;
                        *ci = *a as f32;
                        *a -= l;
                    }
                    if !g.wrap && x < dmax {
                        for (i, ci) in c.iter_mut().enumerate() {
                            if g.dmin + i > x {
                                *ci = f32::INFINITY; // the match x - d would leave the image
                            }
                        }
                    }
                }
                select_row(cost, &g, &s.selection, &mut sc.right, row);
                sc.remove_row(win, y - r);
            }
        },
    );
    out
}

/// Per-task buffers of [`census_match`].
struct CensusScratch<const N: usize> {
    /// Padded census strings of one left row.
    pl: Vec<[u64; N]>,
    /// Padded census strings of one right row.
    pr: Vec<[u64; N]>,
    /// Hamming distances of the `window` rows in the vertical window, `[slot][column][i]`.
    ring: Vec<u16>,
    /// Vertical sums of the ring, `[column][i]`.
    colsum: Vec<u32>,
    /// Horizontal running sum, `[i]`.
    acc: Vec<u32>,
    /// One row of the cost volume, `[x][i]`.
    cost: Vec<f32>,
    /// Right-to-left disparities of one row.
    right: Vec<f32>,
}

impl<const N: usize> CensusScratch<N> {
    /// Computes the Hamming distances of image row `t` (clamped into the image) for every
    /// padded column and disparity into ring slot `t mod window`, and adds them to `colsum`.
    fn add_row(&mut self, cl: &[[u64; N]], cr: &[[u64; N]], g: &Geometry, win: usize, t: isize) {
        let (w, nd) = (g.w, g.nd);
        let r = win / 2;
        let dmax = g.dmax();
        let yy = t.clamp(0, g.h as isize - 1) as usize;
        pad_row(&cl[yy * w..(yy + 1) * w], r, g.wrap, &mut self.pl);
        pad_row(&cr[yy * w..(yy + 1) * w], r + dmax, g.wrap, &mut self.pr);
        let lw = self.pl.len();
        let slot = t.rem_euclid(win as isize) as usize;
        let ring = &mut self.ring[slot * lw * nd..(slot + 1) * lw * nd];
        for (k, (a, hrow)) in self.pl.iter().zip(ring.chunks_exact_mut(nd)).enumerate() {
            // Right column k - r - d sits at padded index k + dmax - d.
            for (i, hv) in hrow.iter_mut().enumerate() {
                *hv = hamming(a, &self.pr[k + dmax - g.dmin - i]) as u16;
            }
        }
        for (c, &v) in self.colsum.iter_mut().zip(ring.iter()) {
            *c += v as u32;
        }
    }

    /// Subtracts ring slot `t mod window` (row `t`) from `colsum`.
    fn remove_row(&mut self, win: usize, t: isize) {
        let n = self.colsum.len();
        let slot = t.rem_euclid(win as isize) as usize;
        for (c, &v) in self
            .colsum
            .iter_mut()
            .zip(&self.ring[slot * n..(slot + 1) * n])
        {
            *c -= v as u32;
        }
    }
}

/// Below this window standard deviation (linear luminance) a window is flat.
const FLAT_STD: f64 = 1e-4;

/// Window mean and inverse standard deviation (0 for a flat window) of every pixel of a
/// luminance image, with the crate's edge handling.
fn window_stats(
    lum: &[f32],
    w: usize,
    h: usize,
    window: usize,
    wrap: bool,
) -> (Vec<f32>, Vec<f32>) {
    let r = window / 2;
    let pw = w + 2 * r;
    let n = (window * window) as f64;
    let mut mean = vec![0f32; w * h];
    let mut inv_std = vec![0f32; w * h];
    mean.par_chunks_mut(w)
        .zip(inv_std.par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            || (vec![0f32; pw], vec![0f64; pw], vec![0f64; pw]),
            |(pad, sum, sq), (y, (mrow, srow))| {
                sum.fill(0.0);
                sq.fill(0.0);
                for j in 0..window {
                    let yy = clamp_row(y, j as isize - r as isize, h);
                    pad_row(&lum[yy * w..(yy + 1) * w], r, wrap, pad);
                    for k in 0..pw {
                        let v = pad[k] as f64;
                        sum[k] += v;
                        sq[k] += v * v;
                    }
                }
                for x in 0..w {
                    let s1: f64 = sum[x..x + window].iter().sum();
                    let s2: f64 = sq[x..x + window].iter().sum();
                    let m = s1 / n;
                    let sd = (s2 / n - m * m).max(0.0).sqrt();
                    mrow[x] = m as f32;
                    srow[x] = if sd > FLAT_STD {
                        (1.0 / sd) as f32
                    } else {
                        0.0
                    };
                }
            },
        );
    (mean, inv_std)
}

/// `lum` minus its mean (ZNCC is offset-invariant; centring keeps f32 products accurate).
fn centred(lum: &[f32]) -> Vec<f32> {
    let m = (lum.iter().map(|&v| v as f64).sum::<f64>() / lum.len() as f64) as f32;
    lum.iter().map(|&v| v - m).collect()
}

/// ZNCC block matching.
fn zncc_match(left: &[f32], right: &[f32], g: Geometry, s: &Settings) -> Vec<f32> {
    let (w, h, nd, win) = (g.w, g.h, g.nd, s.window);
    let r = win / 2;
    let dmax = g.dmax();
    let (left, right) = (centred(left), centred(right));
    let (mean_l, isd_l) = window_stats(&left, w, h, win, g.wrap);
    let (mean_r, isd_r) = window_stats(&right, w, h, win, g.wrap);
    let inv_n = 1.0 / (win * win) as f32;
    // Left lines hold columns -r..w+r, right lines columns -r-dmax..w+r.
    let (lw, rw) = (w + 2 * r, w + 2 * r + dmax);
    let mut out = vec![f32::INFINITY; w * h];
    out.par_chunks_mut(w).enumerate().for_each_init(
        || {
            (
                vec![0f32; w * nd],
                vec![0f32; w],
                vec![0f32; win * lw],
                vec![0f32; win * rw],
                vec![0f32; lw],
            )
        },
        |(cost, rscratch, pl, pr, colsum), (y, row)| {
            for j in 0..win {
                let yy = clamp_row(y, j as isize - r as isize, h);
                let line = yy * w..(yy + 1) * w;
                pad_row(
                    &left[line.clone()],
                    r,
                    g.wrap,
                    &mut pl[j * lw..(j + 1) * lw],
                );
                pad_row(
                    &right[line],
                    r + dmax,
                    g.wrap,
                    &mut pr[j * rw..(j + 1) * rw],
                );
            }
            let (ml, il) = (&mean_l[y * w..(y + 1) * w], &isd_l[y * w..(y + 1) * w]);
            let (mr, ir) = (&mean_r[y * w..(y + 1) * w], &isd_r[y * w..(y + 1) * w]);
            for i in 0..nd {
                let d = g.dmin + i;
                // colsum[k] = sum over window rows of L(k - r) * R(k - r - d).
                colsum.fill(0.0);
                for j in 0..win {
                    let a = &pl[j * lw..(j + 1) * lw];
                    let b = &pr[j * rw + dmax - d..j * rw + dmax - d + lw];
                    for ((c, &u), &v) in colsum.iter_mut().zip(a).zip(b) {
                        *c += u * v;
                    }
                }
                for x in 0..w {
                    let xr = x as isize - d as isize;
                    cost[x * nd + i] = if xr < 0 && !g.wrap {
                        f32::INFINITY
                    } else {
                        let xr = xr.rem_euclid(w as isize) as usize;
                        let sum: f32 = colsum[x..x + win].iter().sum();
                        let cov = sum * inv_n - ml[x] * mr[xr];
                        1.0 - cov * il[x] * ir[xr]
                    };
                }
            }
            select_row(cost, &g, &s.selection, rscratch, row);
            for (o, &i) in row.iter_mut().zip(il) {
                if i == 0.0 {
                    *o = f32::INFINITY; // flat window: no defined correlation
                }
            }
        },
    );
    out
}
