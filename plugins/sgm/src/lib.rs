//! # rigtrace-sgm
//!
//! Semi-global matching (H. Hirschmüller, "Stereo Processing by Semiglobal Matching and Mutual
//! Information", IEEE TPAMI 30(2), 2008) with a census matching cost.
//!
//! ## Algorithm
//! 1. Both images are converted to luminance, `Y = 0.2126 R + 0.7152 G + 0.0722 B` (linear).
//! 2. Census transform over a `window` x `window` window (one bit per window pixel other than
//!    the centre: "darker than the centre"). The matching cost C(p, d) of left pixel p = (x, y)
//!    at disparity d is the Hamming distance between its string and that of right pixel
//!    (x - d, y), in 0..=window^2 - 1.
//! 3. Aggregation along `paths` directions r (4: left, right, up, down; 8: also the four
//!    diagonals), each a 1-D dynamic programme
//!    `L_r(p, d) = C(p, d) + min(L_r(p-r, d), L_r(p-r, d±1) + P1, min_k L_r(p-r, k) + P2) -
//!    min_k L_r(p-r, k)`, started with `L_r(p, d) = C(p, d)` where the path enters the
//!    image; the sum `S(p, d) = sum_r L_r(p, d)` is the aggregated cost. P1 penalises
//!    disparity changes of one pixel between neighbours along a path (slanted surfaces), P2
//!    larger jumps (discontinuities). P2 is constant (not adapted to the image gradient).
//! 4. Winner-take-all on S over `[min_disparity, max_disparity]` (ties go to the smaller
//!    disparity).
//! 5. Left-right check (`lr_check`): the right-to-left map is read from the same aggregated
//!    volume along its diagonal (right pixel x' takes `argmin_d S((x' + d, y), d)`, section 3.3
//!    of the paper) and a left pixel is invalidated when
//!    `|d_L(x) - d_R(x - d_L(x))| > lr_tolerance`. This removes occluded pixels and most
//!    mismatches.
//! 6. Subpixel refinement (`subpixel`): a parabola through S at d - 1, d, d + 1 moves the
//!    winner by at most half a pixel; winners at either end of the search range are not refined.
//!
//! ## Conventions
//! - A point at left-image pixel x is at right-image pixel x - d on the same row, d >= 0
//!   ([`StereoPair`]). The output is in the left image's pixel grid; `f32::INFINITY` marks an
//!   invalid pixel.
//! - Census windows that reach past the top or bottom edge repeat the edge row; past the left or
//!   right edge they repeat the edge column, or, with `wrap`, continue on the other side.
//! - Without `wrap`, a disparity whose match x - d would leave the image does not exist at
//!   that pixel (the disparities that exist are a prefix of the range): paths leave it out,
//!   and where a path first reaches a pixel at which it exists (moving away from the left
//!   edge), its cost there starts afresh, `L_r = C` as at the start of a path. (A high cost
//!   for the missing disparities makes every path from the edge pay P2 to reach the true
//!   disparity where it appears, which spoils the left-right check next to the edge; a zero
//!   cost pulls the paths towards disparities that do not exist.) A missing disparity is
//!   never chosen: a pixel with no disparity left in range is
//!   invalid, and so is a pixel whose winner is the largest disparity that still stays inside
//!   the image (the true minimum may lie outside).
//! - With `wrap` (the two eyes of an equirect panorama) every row is a circle: x - d < 0
//!   continues at the right edge in the cost, the diagonal paths step across the seam from one
//!   edge to the other, and each horizontal path runs around its row twice, the first lap only
//!   warming up the path state, so that every pixel, the seam included, sees a path that has
//!   come around the whole row. Columns do not wrap (no path crosses the poles).
//! - Disparities must satisfy `min_disparity <= max_disparity < width`.
//!
//! ## Parameters
//! | name | type | default | meaning |
//! |---|---|---|---|
//! | `window` | int | 5 | census window edge in pixels, odd, 3..=15 |
//! | `p1` | float | 8 | penalty for a disparity change of 1 px along a path, census-Hamming units |
//! | `p2` | float | 32 | penalty for larger changes, census-Hamming units, >= p1 |
//! | `lr_check` | bool | true | left-right consistency check |
//! | `lr_tolerance` | float | 1.0 | largest accepted left-right disagreement, pixels |
//! | `subpixel` | bool | true | parabola-fit subpixel refinement |
//! | `paths` | int | 8 | aggregation directions, 4 or 8 |
//!
//! ## Numbers and memory
//! Costs are integers: the census cost C is a `u8` (window <= 15 gives at most 224) and the
//! path costs and their sum S are `u16` in fixed point, `scale` units per Hamming unit, with
//! `scale` the largest of 16, 8, 4, 2, 1 for which `paths * (scale * (window^2 - 1) +
//! scale * p2)` fits in 16 bits (every L_r is at most `C_max + P2`, so nothing overflows);
//! P1 and P2 are rounded to the nearest `1 / scale`. With the defaults scale = 16.
//!
//! Memory is the cost volume (1 byte per pixel and disparity) and the aggregated volume
//! (2 bytes), **3 W H D bytes** in all with D = max - min + 1 (a 1024 x 512 pair with
//! disparities 0..=64: 102 MB), plus `O(W D)` path state. Time is O(W H D paths).
//! The horizontal paths run one row per task, the others sweep the image row by row with each
//! row's pixels split across tasks (rayon).

// `!(x >= 0.0)` rejects NaN along with the out-of-range values (as in rigtrace-renderer).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use rayon::prelude::*;
use rigtrace_renderer::census::{
    Geometry, Selection, census_transform, hamming, luminance, select_row,
};
use rigtrace_renderer::plugin::{
    DisparityMap, ParamKind, ParamSpec, Params, PluginInfo, StereoMatcher, StereoPair,
};

/// The plugin's name, description and parameters.
pub static INFO: PluginInfo = PluginInfo {
    name: "sgm",
    description: "Semi-global matching (Hirschmueller 2008): census cost, 4 or 8 path aggregation with P1/P2, left-right check, subpixel parabola",
    params: &[
        ParamSpec {
            name: "window",
            kind: ParamKind::Int,
            default: "5",
            doc: "census window edge in pixels, odd, 3..15",
        },
        ParamSpec {
            name: "p1",
            kind: ParamKind::Float,
            default: "8",
            doc: "penalty for a disparity change of 1 px along a path, census-Hamming units",
        },
        ParamSpec {
            name: "p2",
            kind: ParamKind::Float,
            default: "32",
            doc: "penalty for a disparity change of more than 1 px, census-Hamming units (>= p1)",
        },
        Selection::PARAMS[0],
        Selection::PARAMS[1],
        Selection::PARAMS[2],
        ParamSpec {
            name: "paths",
            kind: ParamKind::Int,
            default: "8",
            doc: "aggregation directions: 4 (horizontal, vertical) or 8 (and diagonals)",
        },
    ],
};

/// The semi-global matcher (see the crate documentation).
#[derive(Clone, Copy, Debug, Default)]
pub struct Sgm;

impl StereoMatcher for Sgm {
    fn info(&self) -> &'static PluginInfo {
        &INFO
    }

    /// Matches `pair` with `params` (validated against [`INFO`]); errors name the offending
    /// parameter or pair property.
    fn match_pair(&self, pair: &StereoPair, params: &Params) -> Result<DisparityMap, String> {
        let settings = Settings::from_params(params)?;
        sgm(pair, &settings)
    }
}

/// Typed, checked parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Census window edge in pixels (odd, 3..=15).
    pub window: usize,
    /// Penalty for a disparity change of 1 px, census-Hamming units (>= 0).
    pub p1: f64,
    /// Penalty for larger changes, census-Hamming units (>= p1).
    pub p2: f64,
    /// How disparities are picked from the costs: the left-right check and subpixel
    /// refinement.
    pub selection: Selection,
    /// Number of aggregation directions, 4 or 8.
    pub paths: usize,
}

impl Settings {
    /// Reads and checks the parameters declared in [`INFO`]. Errors for an even or
    /// out-of-range window, negative penalties, `p2 < p1`, a negative tolerance or a path count
    /// other than 4 and 8.
    pub fn from_params(p: &Params) -> Result<Settings, String> {
        let window = p.int("window");
        if !(3..=15).contains(&window) || window % 2 == 0 {
            return Err(format!(
                "--param window={window}: expected an odd number of pixels in 3..=15"
            ));
        }
        let (p1, p2) = (p.float("p1"), p.float("p2"));
        if !(p1 >= 0.0) {
            return Err(format!("--param p1={p1}: expected a penalty >= 0"));
        }
        if !(p2 >= p1) {
            return Err(format!("--param p2={p2}: expected a penalty >= p1 ({p1})"));
        }
        let selection = Selection::from_params(p)?;
        let paths = p.int("paths");
        if paths != 4 && paths != 8 {
            return Err(format!("--param paths={paths}: expected 4 or 8"));
        }
        Ok(Settings {
            window: window as usize,
            p1,
            p2,
            selection,
            paths: paths as usize,
        })
    }
}

/// Path penalties in fixed point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Penalties {
    /// Fixed-point units per Hamming unit.
    scale: u16,
    /// P1 in fixed point.
    p1: u16,
    /// P2 in fixed point.
    p2: u16,
}

impl Penalties {
    /// The finest fixed point (scale 16, 8, 4, 2 or 1) in which the sum of `paths` path costs,
    /// each at most `scale * (cmax + p2)`, fits in a `u16`; an error when even scale 1 does not.
    fn new(s: &Settings, cmax: u32) -> Result<Penalties, String> {
        let mut scale = 16u32;
        loop {
            let p1 = (s.p1 * scale as f64).round();
            let p2 = (s.p2 * scale as f64).round();
            if s.paths as f64 * (scale as f64 * cmax as f64 + p2) <= u16::MAX as f64 {
                return Ok(Penalties {
                    scale: scale as u16,
                    p1: p1 as u16,
                    p2: p2 as u16,
                });
            }
            if scale == 1 {
                return Err(format!(
                    "--param p2={}: too large for 16-bit path costs (at most {} with window {} and {} paths)",
                    s.p2,
                    u16::MAX as u32 / s.paths as u32 - cmax,
                    s.window,
                    s.paths
                ));
            }
            scale /= 2;
        }
    }
}

/// Runs semi-global matching on a pair with checked `settings`. The map has the left image's
/// size; invalid pixels are `f32::INFINITY`, valid ones lie in
/// `[min_disparity, max_disparity]`.
pub fn sgm(pair: &StereoPair, settings: &Settings) -> Result<DisparityMap, String> {
    let g = Geometry::of(pair)?;
    let cmax = (settings.window * settings.window - 1) as u32;
    let pen = Penalties::new(settings, cmax)?;
    let left = luminance(&pair.left);
    let right = luminance(&pair.right);
    let cost = match (settings.window * settings.window - 1).div_ceil(64) {
        1 => cost_volume::<1>(&left, &right, &g, settings.window),
        2 => cost_volume::<2>(&left, &right, &g, settings.window),
        3 => cost_volume::<3>(&left, &right, &g, settings.window),
        _ => cost_volume::<4>(&left, &right, &g, settings.window),
    };
    drop((left, right));
    let total = aggregate(&cost, &g, &pen, settings.paths);
    drop(cost);
    let mut disparity = vec![f32::INFINITY; g.w * g.h];
    disparity
        .par_chunks_mut(g.w)
        .zip(total.par_chunks(g.w * g.nd))
        .for_each_init(
            || vec![0f32; g.w],
            |right, (row, s)| select_row(s, &g, &settings.selection, right, row),
        );
    Ok(DisparityMap {
        width: pair.left.width,
        height: pair.left.height,
        disparity,
    })
}

/// The census cost volume, `cost[(y * w + x) * nd + i]` = Hamming distance between left pixel
/// (x, y) and right pixel (x - dmin - i, y) (wrapped with `wrap`); 0 where the match leaves
/// the image (such entries belong to no path, see [`path_step`]).
fn cost_volume<const N: usize>(
    left: &[f32],
    right: &[f32],
    g: &Geometry,
    window: usize,
) -> Vec<u8> {
    let (w, h, nd) = (g.w, g.h, g.nd);
    let cl = census_transform::<N>(left, w, h, window, g.wrap);
    let cr = census_transform::<N>(right, w, h, window, g.wrap);
    let mut cost = touched_zeros::<u8>(w * h * nd);
    cost.par_chunks_mut(w * nd)
        .enumerate()
        .for_each(|(y, row)| {
            let (lrow, rrow) = (&cl[y * w..(y + 1) * w], &cr[y * w..(y + 1) * w]);
            for ((x, a), c) in lrow.iter().enumerate().zip(row.chunks_exact_mut(nd)) {
                for (i, ci) in c.iter_mut().enumerate() {
                    let xr = x as isize - (g.dmin + i) as isize;
                    *ci = if xr >= 0 {
                        hamming(a, &rrow[xr as usize]) as u8
                    } else if g.wrap {
                        hamming(a, &rrow[(xr + w as isize) as usize]) as u8
                    } else {
                        0
                    };
                }
            }
        });
    cost
}

/// `n` zeros, with every page of the vector written once, from this thread. Fresh memory is
/// mapped by the OS page by page at first write; taking those faults from all the worker
/// threads in the middle of the aggregation was measured ten times slower (0.2 s for the
/// 68 MB volume of a 1024 x 512 pair with 65 disparities, on a 2-core VM) than touching each
/// page once up front (0.02 s).
fn touched_zeros<T: Copy + Default>(n: usize) -> Vec<T> {
    let mut v = vec![T::default(); n];
    let step = (4096 / std::mem::size_of::<T>()).max(1);
    for x in v.iter_mut().step_by(step) {
        *x = std::hint::black_box(T::default());
    }
    v
}

/// Starts a path at a pixel: `out[d] = C(d)` (in fixed point). Returns `min_d out[d]` (0 for
/// an empty range).
#[inline]
fn path_start(c: &[u8], pen: &Penalties, out: &mut [u16]) -> u16 {
    for (o, &ci) in out.iter_mut().zip(c) {
        *o = (ci as u16).wrapping_mul(pen.scale);
    }
    out.iter().copied().min().unwrap_or(0)
}

/// One step of a path onto a pixel whose disparities `0..c.len()` exist, from a predecessor
/// whose disparities `0..prev.len()` exist (without wrap, the disparities that exist at a
/// pixel are a prefix of the range: those whose match stays inside the image):
/// `out[d] = C(d) + min(prev[d], prev[d±1] + P1, prev_min + P2) - prev_min`, with terms for
/// disparities the predecessor lacks left out; a disparity the predecessor lacks altogether
/// starts afresh, `out[d] = C(d)`, as at the start of a path. `prev_min` must be the minimum
/// of `prev`. Returns `min_d out[d]` (0 for an empty range). No arithmetic overflows:
/// `out[d] <= C_max + P2`, which [`Penalties::new`] keeps far below `u16::MAX`.
#[inline]
fn path_step(c: &[u8], prev: &[u16], prev_min: u16, pen: &Penalties, out: &mut [u16]) -> u16 {
    let (n, np) = (c.len(), prev.len());
    if np == 0 || n == 0 {
        return path_start(c, pen, out);
    }
    let m = n.min(np);
    let jump = prev_min.saturating_add(pen.p2);
    let p1 = pen.p1;
    // Every candidate is >= prev_min, so the subtraction cannot wrap.
    let put = |v: u16, ci: u8| {
        (ci as u16)
            .wrapping_mul(pen.scale)
            .wrapping_add(v.wrapping_sub(prev_min))
    };
    // The two ends of 0..m, where a neighbour may be missing.
    let edge = |d: usize| {
        let mut v = prev[d].min(jump);
        if d > 0 {
            v = v.min(prev[d - 1].saturating_add(p1));
        }
        if d + 1 < np {
            v = v.min(prev[d + 1].saturating_add(p1));
        }
        put(v, c[d])
    };
    out[0] = edge(0);
    if m > 1 {
        out[m - 1] = edge(m - 1);
    }
    if m > 2 {
        for ((((o, &ci), &lo), &mid), &hi) in out[1..m - 1]
            .iter_mut()
            .zip(&c[1..m - 1])
            .zip(&prev[..m - 2])
            .zip(&prev[1..m - 1])
            .zip(&prev[2..m])
        {
            let v = mid
                .min(lo.saturating_add(p1))
                .min(hi.saturating_add(p1))
                .min(jump);
            *o = put(v, ci);
        }
    }
    path_start(&c[m..], pen, &mut out[m..]);
    out.iter().copied().min().unwrap_or(0)
}

/// Adds one path's costs at a pixel into the aggregated costs.
#[inline]
fn accumulate(total: &mut [u16], path: &[u16]) {
    for (t, &l) in total.iter_mut().zip(path) {
        *t = t.saturating_add(l);
    }
}

/// The aggregated volume S (same layout as the cost volume): the sum of the path costs along
/// the 4 or 8 directions. Entries for disparities that do not exist at a pixel (see
/// [`path_step`]) are unspecified.
fn aggregate(cost: &[u8], g: &Geometry, pen: &Penalties, paths: usize) -> Vec<u16> {
    let mut total = touched_zeros::<u16>(cost.len());
    aggregate_horizontal(cost, &mut total, g, pen);
    let dxs: &[isize] = if paths == 8 { &[-1, 0, 1] } else { &[0] };
    aggregate_sweep(cost, &mut total, g, pen, dxs, true);
    aggregate_sweep(cost, &mut total, g, pen, dxs, false);
    total
}

/// Adds the two horizontal paths (left to right and right to left) into `total`, one row per
/// task. With wrap each path goes around its row twice and only the second lap is added.
fn aggregate_horizontal(cost: &[u8], total: &mut [u16], g: &Geometry, pen: &Penalties) {
    let (w, nd) = (g.w, g.nd);
    let laps = if g.wrap { 2 } else { 1 };
    total
        .par_chunks_mut(w * nd)
        .zip(cost.par_chunks(w * nd))
        .for_each_init(
            || (vec![0u16; nd], vec![0u16; nd]),
            |(prev, cur), (trow, crow)| {
                for forward in [true, false] {
                    let (mut prev_min, mut prev_n) = (0, 0);
                    for lap in 0..laps {
                        for step in 0..w {
                            let x = if forward { step } else { w - 1 - step };
                            let n = g.left_count(x);
                            let c = &crow[x * nd..x * nd + n];
                            prev_min = path_step(c, &prev[..prev_n], prev_min, pen, &mut cur[..n]);
                            prev_n = n;
                            if lap + 1 == laps {
                                accumulate(&mut trow[x * nd..x * nd + n], &cur[..n]);
                            }
                            std::mem::swap(prev, cur);
                        }
                    }
                }
            },
        );
}

/// Pixels per task in [`aggregate_sweep`].
const SWEEP_BLOCK: usize = 64;

/// Adds the paths with directions (dx, dy) for every dx in `dxs` and dy = +1 (`down`: the path
/// enters at the top row and each pixel follows (x - dx, y - 1)) or dy = -1 (enters at the
/// bottom) into `total`, one row at a time with the row's pixels split across tasks. A
/// predecessor column outside the image wraps with wrap and starts a new path without.
fn aggregate_sweep(
    cost: &[u8],
    total: &mut [u16],
    g: &Geometry,
    pen: &Penalties,
    dxs: &[isize],
    down: bool,
) {
    let (w, h, nd, k) = (g.w, g.h, g.nd, dxs.len());
    // Path state of the previous and the current row, [x][path][d] and [x][path].
    let (mut prev, mut cur) = (vec![0u16; w * k * nd], vec![0u16; w * k * nd]);
    let (mut prev_min, mut cur_min) = (vec![0u16; w * k], vec![0u16; w * k]);
    for step in 0..h {
        let y = if down { step } else { h - 1 - step };
        let crow = &cost[y * w * nd..(y + 1) * w * nd];
        let trow = &mut total[y * w * nd..(y + 1) * w * nd];
        let (prev_row, prev_row_min) = (&prev, &prev_min);
        trow.par_chunks_mut(SWEEP_BLOCK * nd)
            .zip(cur.par_chunks_mut(SWEEP_BLOCK * k * nd))
            .zip(cur_min.par_chunks_mut(SWEEP_BLOCK * k))
            .enumerate()
            .for_each(|(b, ((tblock, lblock), mblock))| {
                for (xi, t) in tblock.chunks_exact_mut(nd).enumerate() {
                    let x = b * SWEEP_BLOCK + xi;
                    let n = g.left_count(x);
                    let c = &crow[x * nd..x * nd + n];
                    for (p, &dx) in dxs.iter().enumerate() {
                        let out = &mut lblock[(xi * k + p) * nd..(xi * k + p) * nd + n];
                        let px = x as isize - dx;
                        let pred = if step == 0 {
                            None
                        } else if (0..w as isize).contains(&px) {
                            Some(px as usize)
                        } else if g.wrap {
                            Some(px.rem_euclid(w as isize) as usize)
                        } else {
                            None
                        };
                        mblock[xi * k + p] = match pred {
                            None => path_start(c, pen, out),
                            Some(px) => path_step(
                                c,
                                &prev_row[(px * k + p) * nd..(px * k + p) * nd + g.left_count(px)],
                                prev_row_min[px * k + p],
                                pen,
                                out,
                            ),
                        };
                        accumulate(&mut t[..n], out);
                    }
                }
            });
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The path recurrence against a direct evaluation of the formula.
    #[test]
    fn path_step_matches_the_formula() {
        let pen = Penalties {
            scale: 1,
            p1: 3,
            p2: 10,
        };
        let prev = [20u16, 5, 9, 30, 7, 40];
        let c = [1u8, 2, 3, 4, 5, 6];
        let m = *prev.iter().min().unwrap();
        let mut out = [0u16; 6];
        let got_min = path_step(&c, &prev, m, &pen, &mut out);
        for d in 0..6 {
            let mut best = prev[d] as i32;
            if d > 0 {
                best = best.min(prev[d - 1] as i32 + 3);
            }
            if d + 1 < 6 {
                best = best.min(prev[d + 1] as i32 + 3);
            }
            best = best.min(m as i32 + 10);
            assert_eq!(out[d] as i32, c[d] as i32 + best - m as i32, "d = {d}");
        }
        assert_eq!(got_min, *out.iter().min().unwrap());
        let mut one = [0u16; 1];
        assert_eq!(path_step(&[4], &[9], 9, &pen, &mut one), 4);

        // Fewer disparities exist at the predecessor (moving away from the left edge): the
        // new ones start afresh at C.
        let mut out = [0u16; 6];
        let m = 5;
        path_step(&c, &prev[..3], m, &pen, &mut out);
        assert_eq!(&out[3..], &[4, 5, 6]);
        // C + min(prev[2] = 9, prev[1] + P1 = 8, min + P2 = 15) - min: no d = 3 neighbour.
        assert_eq!(out[2], 3 + 8 - 5);
        // More exist at the predecessor: its d = n neighbour still counts.
        let mut out = [0u16; 2];
        path_step(&c[..2], &prev, 5, &pen, &mut out);
        assert_eq!(out[1] as i32, 2 + 5 - 5);
        let mut out = [0u16; 3];
        path_step(&c[..3], &[20, 30, 40, 1], 1, &pen, &mut out);
        assert_eq!(out[2] as i32, 3 + (1 + 3) - 1);
        // Nothing exists at the pixel.
        assert_eq!(path_step(&[], &prev, m, &pen, &mut []), 0);
    }

    #[test]
    fn fixed_point_scale() {
        let p = Params::parse(&INFO, &[]).unwrap();
        let s = Settings::from_params(&p).unwrap();
        let pen = Penalties::new(&s, 24).unwrap();
        assert_eq!(
            pen,
            Penalties {
                scale: 16,
                p1: 128,
                p2: 512
            }
        );
        let s = Settings { p2: 5000.0, ..s };
        let pen = Penalties::new(&s, 24).unwrap();
        assert_eq!(pen.scale, 1);
        assert!(8 * (24 + pen.p2 as u32) <= u16::MAX as u32);
        assert!(Penalties::new(&Settings { p2: 9000.0, ..s }, 24).is_err());
    }
}
