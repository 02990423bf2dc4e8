//! What the tests of every stereo matcher plugin share: synthetic pairs with known disparity
//! (a random texture shifted row by row: constant, a fronto-parallel step with an occluded
//! band, a slanted plane, a rotated panorama), their scoring, and the checks each matcher must
//! pass with its own parameters. Test support only (not published).

use rigtrace_renderer::io::RgbImage;
use rigtrace_renderer::plugin::{DisparityMap, Params, StereoMatcher, StereoPair};

/// splitmix64: a deterministic PRNG.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// A `w` x `h` texture: uniform noise in [0, 1], smoothed once by [1, 2, 1] / 4 in x and y
/// (so that linear interpolation between its samples is close to the true signal).
pub struct Texture {
    w: usize,
    h: usize,
    v: Vec<f32>,
}

impl Texture {
    pub fn new(w: usize, h: usize, seed: u64) -> Texture {
        let mut rng = Rng(seed);
        let raw: Vec<f32> = (0..w * h).map(|_| rng.unit()).collect();
        let at = |x: isize, y: isize| {
            raw[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
        };
        let mut v = vec![0.0; w * h];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut s = 0.0;
                for (dy, wy) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                    for (dx, wx) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                        s += wy * wx * at(x + dx, y + dy);
                    }
                }
                v[y as usize * w + x as usize] = s / 16.0;
            }
        }
        Texture { w, h, v }
    }

    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.v[y * self.w + x]
    }

    /// Linear interpolation along x at real column `x` (sample k sits at x = k).
    pub fn lerp(&self, x: f32, y: usize) -> f32 {
        let x0 = x.floor();
        let t = x - x0;
        let x0 = x0 as usize;
        assert!(x0 + 1 < self.w && y < self.h);
        self.at(x0, y) * (1.0 - t) + self.at(x0 + 1, y) * t
    }
}

/// A grey image from a function of (x, y).
pub fn image(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> RgbImage {
    let mut pixels = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let v = f(x, y);
            pixels.push([v, v, v]);
        }
    }
    RgbImage {
        width: w as u32,
        height: h as u32,
        pixels,
    }
}

pub fn pair(left: RgbImage, right: RgbImage, max_disparity: u32, wrap: bool) -> StereoPair {
    StereoPair {
        left,
        right,
        min_disparity: 0,
        max_disparity,
        wrap,
    }
}

/// Runs `matcher` on `p` with `params` (as on the command line: `name=value`), checking the
/// map's size.
pub fn run(matcher: &dyn StereoMatcher, p: &StereoPair, params: &[&str]) -> DisparityMap {
    let a: Vec<String> = params.iter().map(|s| s.to_string()).collect();
    let params = Params::parse(matcher.info(), &a).unwrap();
    let m = matcher.match_pair(p, &params).unwrap();
    assert_eq!((m.width, m.height), (p.left.width, p.left.height));
    assert_eq!(m.disparity.len(), p.left.pixels.len());
    m
}

pub const W: usize = 256;
pub const H: usize = 128;
/// Pixels this close to the top, bottom or right border are not scored.
pub const BORDER: usize = 6;

/// Fraction of scored pixels that are valid, fraction of valid ones within 0.5 px, mean
/// absolute error of valid ones.
#[derive(Debug)]
pub struct Score {
    pub valid: f64,
    pub within_half: f64,
    pub mae: f64,
}

pub fn score(
    m: &DisparityMap,
    truth: impl Fn(usize, usize) -> f32,
    scored: impl Fn(usize, usize) -> bool,
) -> Score {
    let (w, h) = (m.width as usize, m.height as usize);
    let (mut n, mut valid, mut good, mut err) = (0usize, 0usize, 0usize, 0.0f64);
    for y in 0..h {
        for x in 0..w {
            if !scored(x, y) {
                continue;
            }
            n += 1;
            let d = m.disparity[y * w + x];
            if d.is_finite() {
                valid += 1;
                let e = (d - truth(x, y)).abs();
                err += e as f64;
                if e <= 0.5 {
                    good += 1;
                }
            }
        }
    }
    assert!(n > 0);
    Score {
        valid: valid as f64 / n as f64,
        within_half: good as f64 / valid.max(1) as f64,
        mae: err / valid.max(1) as f64,
    }
}

pub fn interior(x: usize, y: usize, d: f32) -> bool {
    y >= BORDER && y + BORDER < H && x + BORDER < W && x as f32 >= d + BORDER as f32
}

/// (a) a constant disparity of 7 px.
pub fn constant_pair() -> StereoPair {
    let t = Texture::new(W + 16, H, 1);
    pair(
        image(W, H, |x, y| t.at(x, y)),
        image(W, H, |x, y| t.at(x + 7, y)),
        32,
        false,
    )
}

pub fn check_constant(matcher: &dyn StereoMatcher, params: &[&str]) -> Score {
    let m = run(matcher, &constant_pair(), params);
    let s = score(&m, |_, _| 7.0, |x, y| interior(x, y, 7.0));
    println!("constant d=7 {params:?}: {s:?}");
    assert!(
        s.valid >= 0.90 && s.within_half >= 0.95,
        "{params:?}: {s:?}"
    );
    s
}

/// (b) a fronto-parallel step: background (d = 4) on the left half of the left image,
/// foreground (d = 12, a different texture) on the right half. Left pixels
/// [W/2 - 8, W/2) are background hidden behind the foreground in the right eye.
pub fn step_pair() -> StereoPair {
    let bg = Texture::new(W + 16, H, 2);
    let fg = Texture::new(W + 16, H, 3);
    let half = W / 2;
    let left = image(
        W,
        H,
        |x, y| if x < half { bg.at(x, y) } else { fg.at(x, y) },
    );
    let right = image(W, H, |xr, y| {
        if xr + 12 >= half {
            fg.at(xr + 12, y)
        } else {
            bg.at(xr + 4, y)
        }
    });
    pair(left, right, 32, false)
}

pub fn step_truth(x: usize) -> f32 {
    if x < W / 2 { 4.0 } else { 12.0 }
}

pub fn check_step(matcher: &dyn StereoMatcher, params: &[&str]) {
    let m = run(matcher, &step_pair(), params);
    let half = W / 2;
    // Away from the step: windows straddling it (and the occluded band) are not scored.
    let away = |x: usize| x + 8 + 9 < half || x >= half + 9;
    let s = score(
        &m,
        |x, _| step_truth(x),
        |x, y| away(x) && interior(x, y, step_truth(x)),
    );
    println!("step 4|12 {params:?}: {s:?}");
    assert!(
        s.valid >= 0.90 && s.within_half >= 0.95,
        "{params:?}: {s:?}"
    );
    let (mut occluded, mut invalid) = (0, 0);
    for y in BORDER..H - BORDER {
        for x in half - 8..half {
            occluded += 1;
            if m.disparity[y * W + x] == f32::INFINITY {
                invalid += 1;
            }
        }
    }
    let frac = invalid as f64 / occluded as f64;
    println!("step 4|12 {params:?}: occluded band invalid {frac:.3}");
    assert!(
        frac > 0.5,
        "{params:?}: only {frac} of the occluded band is invalid"
    );
}

/// (c) a slanted plane d(x) = 3 + 0.05 x: right pixel x' shows the left image at
/// x = (x' + 3) / 0.95, by linear interpolation of the texture.
pub fn slanted_pair() -> StereoPair {
    let t = Texture::new(W * 11 / 10 + 8, H, 4);
    let left = image(W, H, |x, y| t.at(x, y));
    let right = image(W, H, |xr, y| t.lerp((xr as f32 + 3.0) / 0.95, y));
    pair(left, right, 32, false)
}

pub fn slanted_truth(x: usize) -> f32 {
    3.0 + 0.05 * x as f32
}

/// Subpixel refinement on the slanted plane: with `extra` parameters, MAE under 0.25 px with
/// `subpixel=true`, and clearly worse with `subpixel=false`.
pub fn check_slanted(matcher: &dyn StereoMatcher, extra: &[&str]) {
    let p = slanted_pair();
    let mut mae = [0.0; 2];
    for (k, sub) in ["subpixel=true", "subpixel=false"].into_iter().enumerate() {
        let mut params = extra.to_vec();
        params.push(sub);
        let m = run(matcher, &p, &params);
        let s = score(
            &m,
            |x, _| slanted_truth(x),
            |x, y| interior(x, y, slanted_truth(x)),
        );
        println!("slanted {params:?}: {s:?}");
        assert!(s.valid >= 0.85, "{params:?}: {s:?}");
        mae[k] = s.mae;
    }
    assert!(mae[0] < 0.25, "{extra:?}: subpixel MAE {}", mae[0]);
    assert!(
        mae[1] > 1.5 * mae[0] && mae[1] - mae[0] > 0.05,
        "{extra:?}: subpixel off MAE {} is not clearly worse than on {}",
        mae[1],
        mae[0]
    );
}

/// A 256-wide panorama pair: the right eye is the left rotated by 5 px.
pub fn rotated_pair(wrap: bool) -> StereoPair {
    const D: usize = 5;
    let (w, h) = (256, 64);
    let t = Texture::new(w, h, 5);
    pair(
        image(w, h, |x, y| t.at(x, y)),
        image(w, h, |xr, y| t.at((xr + D) % w, y)),
        32,
        wrap,
    )
}

/// Matches [`rotated_pair`] with `params`: with wrap, the columns at the seam (x < 5) match as
/// well as the rest; without it they are invalid, and the columns clear of the border still
/// match.
pub fn check_wrap_around(matcher: &dyn StereoMatcher, params: &[&str]) {
    let m = run(matcher, &rotated_pair(true), params);
    let seam = score(&m, |_, _| 5.0, |x, _| x < 5);
    let all = score(&m, |_, _| 5.0, |_, _| true);
    println!("wrap {params:?}: seam columns {seam:?}, all {all:?}");
    assert!(
        seam.valid > 0.9 && seam.within_half > 0.9,
        "{params:?}: {seam:?}"
    );
    assert!(
        all.valid > 0.9 && all.within_half > 0.95,
        "{params:?}: {all:?}"
    );

    let m = run(matcher, &rotated_pair(false), params);
    let seam = score(&m, |_, _| 5.0, |x, _| x < 5);
    println!("no wrap {params:?}: seam columns {seam:?}");
    assert_eq!(
        seam.valid, 0.0,
        "{params:?}: columns x < 5 must be invalid without wrap"
    );
    let inside = score(&m, |_, _| 5.0, |x, _| x >= 5 + BORDER);
    assert!(
        inside.valid > 0.9 && inside.within_half > 0.95,
        "{params:?}: {inside:?}"
    );
}

/// `img` rotated left by `k` columns (column x shows the old column (x + k) mod width).
pub fn rotate(img: &RgbImage, k: usize) -> RgbImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut out = img.clone();
    for y in 0..h {
        for x in 0..w {
            out.pixels[y * w + x] = img.pixels[y * w + (x + k) % w];
        }
    }
    out
}
