//! Building blocks shared by the census-based stereo matchers (`block-match`, `sgm`):
//! luminance, row padding (clamped or wrapped), the census transform, the Hamming distance,
//! the search geometry and the winner-take-all selection with its left-right check.

use rayon::prelude::*;

use crate::io::RgbImage;
use crate::plugin::{ParamKind, ParamSpec, Params, StereoPair};

/// Linear luminance (Rec. 709 weights) of every pixel, row-major.
pub fn luminance(img: &RgbImage) -> Vec<f32> {
    img.pixels
        .iter()
        .map(|&[r, g, b]| 0.2126 * r + 0.7152 * g + 0.0722 * b)
        .collect()
}

/// Copies `src` (one image row of width `src.len()`: luminance, census strings) into `dst`,
/// so that `dst[k] = src[column(k - left)]`, where columns past either edge repeat the edge
/// value or, with `wrap`, continue on the other side.
pub fn pad_row<T: Copy>(src: &[T], left: usize, wrap: bool, dst: &mut [T]) {
    let w = src.len() as isize;
    for (k, v) in dst.iter_mut().enumerate() {
        let u = k as isize - left as isize;
        let u = if wrap {
            u.rem_euclid(w)
        } else {
            u.clamp(0, w - 1)
        };
        *v = src[u as usize];
    }
}

/// Census transform of a luminance image with a `window` x `window` window: bit k of a pixel's
/// string (k in row-major window order, centre skipped) is set when that neighbour is strictly
/// darker than the centre. Rows past the top or bottom repeat the edge row; columns past the
/// sides repeat the edge column or, with `wrap`, continue on the other side. `N` words must
/// hold `window^2 - 1` bits.
pub fn census_transform<const N: usize>(
    lum: &[f32],
    w: usize,
    h: usize,
    window: usize,
    wrap: bool,
) -> Vec<[u64; N]> {
    assert!(window % 2 == 1 && window * window - 1 <= 64 * N);
    assert_eq!(lum.len(), w * h);
    let r = window / 2;
    let pw = w + 2 * r;
    let mut out = vec![[0u64; N]; w * h];
    out.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0f32; window * pw],
        |pad, (y, row)| {
            for j in 0..window {
                let yy = (y + j).saturating_sub(r).min(h - 1);
                pad_row(
                    &lum[yy * w..(yy + 1) * w],
                    r,
                    wrap,
                    &mut pad[j * pw..(j + 1) * pw],
                );
            }
            for (x, bits_out) in row.iter_mut().enumerate() {
                let centre = pad[r * pw + x + r];
                let mut bits = [0u64; N];
                let mut k = 0;
                for j in 0..window {
                    let line = &pad[j * pw + x..j * pw + x + window];
                    for (i, &v) in line.iter().enumerate() {
                        if i == r && j == r {
                            continue;
                        }
                        if v < centre {
                            bits[k / 64] |= 1 << (k % 64);
                        }
                        k += 1;
                    }
                }
                *bits_out = bits;
            }
        },
    );
    out
}

/// Hamming distance between two census strings.
#[inline]
pub fn hamming<const N: usize>(a: &[u64; N], b: &[u64; N]) -> u32 {
    let mut s = 0;
    for i in 0..N {
        s += (a[i] ^ b[i]).count_ones();
    }
    s
}

/// Sizes and search range of a checked stereo pair.
#[derive(Clone, Copy, Debug)]
pub struct Geometry {
    /// Image width.
    pub w: usize,
    /// Image height.
    pub h: usize,
    /// Smallest disparity searched.
    pub dmin: usize,
    /// Number of disparities searched, `max - min + 1`.
    pub nd: usize,
    /// Whether rows wrap around.
    pub wrap: bool,
}

impl Geometry {
    /// Checks that the images are non-empty, of the same size, hold `width * height` pixels,
    /// and that `min_disparity <= max_disparity < width`.
    pub fn of(pair: &StereoPair) -> Result<Geometry, String> {
        let (l, r) = (&pair.left, &pair.right);
        if l.width != r.width || l.height != r.height {
            return Err(format!(
                "left image is {}x{}, right image is {}x{}: a rectified pair has one size",
                l.width, l.height, r.width, r.height
            ));
        }
        let (w, h) = (l.width as usize, l.height as usize);
        if w == 0 || h == 0 {
            return Err("the images are empty".into());
        }
        for (eye, img) in [("left", l), ("right", r)] {
            if img.pixels.len() != w * h {
                return Err(format!(
                    "{eye} image has {} pixels, expected {w}x{h}",
                    img.pixels.len()
                ));
            }
        }
        let (dmin, dmax) = (pair.min_disparity as usize, pair.max_disparity as usize);
        if dmin > dmax || dmax >= w {
            return Err(format!(
                "disparity range {dmin}..={dmax}: expected min <= max < image width {w}"
            ));
        }
        Ok(Geometry {
            w,
            h,
            dmin,
            nd: dmax - dmin + 1,
            wrap: pair.wrap,
        })
    }

    /// Largest disparity searched.
    pub fn dmax(&self) -> usize {
        self.dmin + self.nd - 1
    }

    /// How many disparity indices (from 0) left pixel `x` can search: all of them with wrap,
    /// else those whose match x - d stays inside the image.
    pub fn left_count(&self, x: usize) -> usize {
        if self.wrap {
            self.nd
        } else if x < self.dmin {
            0
        } else {
            self.nd.min(x - self.dmin + 1)
        }
    }

    /// How many disparity indices (from 0) right pixel `xr` can search: all of them with wrap,
    /// else those whose left pixel xr + d stays inside the image.
    pub fn right_count(&self, xr: usize) -> usize {
        let room = self.w - 1 - xr;
        if self.wrap {
            self.nd
        } else if room < self.dmin {
            0
        } else {
            self.nd.min(room - self.dmin + 1)
        }
    }
}

/// Winner-take-all over the disparity indices `0..n` of one cost curve (`cost(i)`, infinite
/// where no match exists). Returns the winner and its refined position (winner plus the
/// parabola offset, in [-0.5, 0.5], when `subpixel` and the winner is not at either end of
/// `0..n` and both neighbours are finite). Returns `None` when `n == 0`, when every cost is
/// infinite, and when the winner is the last index while `n < full` (the search was cut short
/// by the image edge, so the true minimum may lie beyond it).
#[inline]
pub fn pick(
    cost: impl Fn(usize) -> f32,
    n: usize,
    full: usize,
    subpixel: bool,
) -> Option<(usize, f32)> {
    if n == 0 {
        return None;
    }
    let mut best = 0;
    let mut best_cost = cost(0);
    for i in 1..n {
        let c = cost(i);
        if c < best_cost {
            best_cost = c;
            best = i;
        }
    }
    if !best_cost.is_finite() || (best + 1 == n && n < full) {
        return None;
    }
    let mut pos = best as f32;
    if subpixel && best > 0 && best + 1 < n {
        let (cm, cp) = (cost(best - 1), cost(best + 1));
        let curvature = cm - 2.0 * best_cost + cp;
        if cm.is_finite() && cp.is_finite() && curvature > 0.0 {
            pos += (0.5 * (cm - cp) / curvature).clamp(-0.5, 0.5);
        }
    }
    Some((best, pos))
}

/// How a matcher turns costs into disparities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Selection {
    /// Whether to keep only disparities that the right-to-left map confirms.
    pub lr_check: bool,
    /// Largest left-right difference kept, pixels (>= 0).
    pub lr_tolerance: f32,
    /// Whether to refine disparities to subpixel precision.
    pub subpixel: bool,
}

impl Selection {
    /// The parameters a matcher declares for its selection (in its `PluginInfo`), which
    /// [`Selection::from_params`] reads.
    pub const PARAMS: [ParamSpec; 3] = [
        ParamSpec {
            name: "lr_check",
            kind: ParamKind::Bool,
            default: "true",
            doc: "invalidate pixels whose left and right disparities disagree",
        },
        ParamSpec {
            name: "lr_tolerance",
            kind: ParamKind::Float,
            default: "1.0",
            doc: "largest accepted left-right disagreement, pixels",
        },
        ParamSpec {
            name: "subpixel",
            kind: ParamKind::Bool,
            default: "true",
            doc: "refine disparities by a parabola through the costs at d-1, d, d+1",
        },
    ];

    /// Reads and checks [`Selection::PARAMS`] from `p`: an error for a negative tolerance.
    pub fn from_params(p: &Params) -> Result<Selection, String> {
        let lr_tolerance = p.float("lr_tolerance");
        if !(lr_tolerance >= 0.0) {
            return Err(format!(
                "--param lr_tolerance={lr_tolerance}: expected a tolerance >= 0 pixels"
            ));
        }
        Ok(Selection {
            lr_check: p.flag("lr_check"),
            lr_tolerance: lr_tolerance as f32,
            subpixel: p.flag("subpixel"),
        })
    }
}

/// Turns one row of a cost volume (`cost[x * nd + i]` is the cost of left pixel x at
/// disparity `dmin + i`, infinite where no match exists) into disparities: winner-take-all,
/// subpixel refinement and, when enabled, the left-right check against the right-to-left map
/// read from the same costs (along the volume's diagonal). `right` is scratch of the row's
/// width.
pub fn select_row<T: Copy + Into<f32>>(
    cost: &[T],
    g: &Geometry,
    s: &Selection,
    right: &mut [f32],
    out: &mut [f32],
) {
    let (w, nd) = (g.w, g.nd);
    if s.lr_check {
        for (xr, dr) in right.iter_mut().enumerate() {
            let at = |i: usize| {
                let mut x = xr + g.dmin + i;
                if x >= w {
                    x -= w; // only reached with wrap: right_count keeps x < w otherwise
                }
                cost[x * nd + i].into()
            };
            *dr = pick(at, g.right_count(xr), nd, s.subpixel).map_or(f32::INFINITY, |(_, p)| p);
        }
    }
    for (x, o) in out.iter_mut().enumerate() {
        let c = &cost[x * nd..(x + 1) * nd];
        *o = match pick(|i| c[i].into(), g.left_count(x), nd, s.subpixel) {
            None => f32::INFINITY,
            Some((i, pos)) => {
                let d = g.dmin + i;
                let consistent = !s.lr_check || {
                    let xr = (x + w - d) % w; // d < w; without wrap x >= d here
                    (pos - right[xr]).abs() <= s.lr_tolerance
                };
                if consistent {
                    g.dmin as f32 + pos
                } else {
                    f32::INFINITY
                }
            }
        };
    }
}
