//! Semi-global matching on synthetic pairs with known disparity: a random texture shifted
//! row by row.

use rigtrace_renderer::io::RgbImage;
use rigtrace_renderer::plugin::{DisparityMap, Params, StereoMatcher, StereoPair};
use rigtrace_sgm::{INFO, Sgm};

/// splitmix64: a deterministic PRNG.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// A `w` x `h` texture: uniform noise in [0, 1], smoothed once by [1, 2, 1] / 4 in x and y
/// (so that linear interpolation between its samples is close to the true signal).
struct Texture {
    w: usize,
    h: usize,
    v: Vec<f32>,
}

impl Texture {
    fn new(w: usize, h: usize, seed: u64) -> Texture {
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

    fn at(&self, x: usize, y: usize) -> f32 {
        self.v[y * self.w + x]
    }

    /// Linear interpolation along x at real column `x` (sample k sits at x = k).
    fn lerp(&self, x: f32, y: usize) -> f32 {
        let x0 = x.floor();
        let t = x - x0;
        let x0 = x0 as usize;
        assert!(x0 + 1 < self.w && y < self.h);
        self.at(x0, y) * (1.0 - t) + self.at(x0 + 1, y) * t
    }
}

/// A grey image from a function of (x, y).
fn image(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> RgbImage {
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

fn pair(left: RgbImage, right: RgbImage, max_disparity: u32, wrap: bool) -> StereoPair {
    StereoPair {
        left,
        right,
        min_disparity: 0,
        max_disparity,
        wrap,
    }
}

fn run(p: &StereoPair, params: &[&str]) -> DisparityMap {
    let a: Vec<String> = params.iter().map(|s| s.to_string()).collect();
    let params = Params::parse(&INFO, &a).unwrap();
    let m = Sgm.match_pair(p, &params).unwrap();
    assert_eq!((m.width, m.height), (p.left.width, p.left.height));
    assert_eq!(m.disparity.len(), p.left.pixels.len());
    m
}

const W: usize = 256;
const H: usize = 128;
/// Pixels this close to the top, bottom or right border are not scored.
const BORDER: usize = 6;

/// Fraction of scored pixels that are valid, fraction of valid ones within 0.5 px, mean
/// absolute error of valid ones.
#[derive(Debug)]
struct Score {
    valid: f64,
    within_half: f64,
    mae: f64,
}

fn score(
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

fn interior(x: usize, y: usize, d: f32) -> bool {
    y >= BORDER && y + BORDER < H && x + BORDER < W && x as f32 >= d + BORDER as f32
}

/// (a) a constant disparity of 7 px.
fn constant_pair() -> StereoPair {
    let t = Texture::new(W + 16, H, 1);
    pair(
        image(W, H, |x, y| t.at(x, y)),
        image(W, H, |x, y| t.at(x + 7, y)),
        32,
        false,
    )
}

fn check_constant(params: &[&str]) -> Score {
    let m = run(&constant_pair(), params);
    let s = score(&m, |_, _| 7.0, |x, y| interior(x, y, 7.0));
    println!("constant d=7 {params:?}: {s:?}");
    assert!(
        s.valid >= 0.90 && s.within_half >= 0.95,
        "{params:?}: {s:?}"
    );
    s
}

#[test]
fn constant_disparity() {
    check_constant(&[]);
}

#[test]
fn constant_disparity_four_paths() {
    check_constant(&["paths=4"]);
}

#[test]
fn constant_disparity_without_subpixel_or_check() {
    let s = check_constant(&["subpixel=false", "lr_check=false"]);
    // An integer shift: every integer winner is exact.
    assert!(s.mae < 0.05, "{s:?}");
}

/// (b) a fronto-parallel step: background (d = 4) on the left half of the left image,
/// foreground (d = 12, a different texture) on the right half. Left pixels
/// [W/2 - 8, W/2) are background hidden behind the foreground in the right eye.
fn step_pair() -> StereoPair {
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

fn step_truth(x: usize) -> f32 {
    if x < W / 2 { 4.0 } else { 12.0 }
}

fn check_step(params: &[&str]) {
    let m = run(&step_pair(), params);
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

#[test]
fn step() {
    check_step(&[]);
}

#[test]
fn step_four_paths() {
    check_step(&["paths=4"]);
}

/// (c) a slanted plane d(x) = 3 + 0.05 x: right pixel x' shows the left image at
/// x = (x' + 3) / 0.95, by linear interpolation of the texture.
fn slanted_pair() -> StereoPair {
    let t = Texture::new(W * 11 / 10 + 8, H, 4);
    let left = image(W, H, |x, y| t.at(x, y));
    let right = image(W, H, |xr, y| t.lerp((xr as f32 + 3.0) / 0.95, y));
    pair(left, right, 32, false)
}

fn slanted_truth(x: usize) -> f32 {
    3.0 + 0.05 * x as f32
}

fn check_slanted(extra: &[&str]) {
    let p = slanted_pair();
    let mut mae = [0.0; 2];
    for (k, sub) in ["subpixel=true", "subpixel=false"].into_iter().enumerate() {
        let mut params = extra.to_vec();
        params.push(sub);
        let m = run(&p, &params);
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

#[test]
fn slanted_plane_subpixel() {
    check_slanted(&[]);
}

#[test]
fn slanted_plane_subpixel_four_paths() {
    check_slanted(&["paths=4"]);
}

/// A 256-wide panorama pair: the right eye is the left rotated by 5 px.
fn rotated_pair(wrap: bool) -> StereoPair {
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

#[test]
fn wrap_around() {
    for paths in ["paths=8", "paths=4"] {
        let m = run(&rotated_pair(true), &[paths]);
        let seam = score(&m, |_, _| 5.0, |x, _| x < 5);
        let all = score(&m, |_, _| 5.0, |_, _| true);
        println!("wrap {paths}: seam columns {seam:?}, all {all:?}");
        assert!(
            seam.valid > 0.9 && seam.within_half > 0.9,
            "{paths}: {seam:?}"
        );
        assert!(
            all.valid > 0.9 && all.within_half > 0.95,
            "{paths}: {all:?}"
        );

        let m = run(&rotated_pair(false), &[paths]);
        let seam = score(&m, |_, _| 5.0, |x, _| x < 5);
        println!("no wrap {paths}: seam columns {seam:?}");
        assert_eq!(
            seam.valid, 0.0,
            "{paths}: columns x < 5 must be invalid without wrap"
        );
        let inside = score(&m, |_, _| 5.0, |x, _| x >= 5 + BORDER);
        assert!(
            inside.valid > 0.9 && inside.within_half > 0.95,
            "{paths}: {inside:?}"
        );
    }
}

/// With wrap every row is a circle, so rotating both eyes by k columns must rotate the
/// disparity map by k: no column is special, the seam included. (A horizontal path that just
/// started at the seam would give the pixels after it different costs.)
#[test]
fn wrap_is_rotation_invariant() {
    let p = rotated_pair(true);
    let (w, h) = (p.left.width as usize, p.left.height as usize);
    let k = 100;
    let rot = |img: &RgbImage| {
        let mut out = img.clone();
        for y in 0..h {
            for x in 0..w {
                out.pixels[y * w + x] = img.pixels[y * w + (x + k) % w];
            }
        }
        out
    };
    let q = StereoPair {
        left: rot(&p.left),
        right: rot(&p.right),
        ..p.clone()
    };
    for paths in ["paths=8", "paths=4"] {
        let a = run(&p, &[paths]);
        let b = run(&q, &[paths]);
        let same = |x: usize, y: usize| {
            let (u, v) = (a.disparity[y * w + (x + k) % w], b.disparity[y * w + x]);
            u == v || (u - v).abs() < 1e-4
        };
        let total = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| same(x, y))
            .count();
        // Near either seam: columns 0..16 and w-16..w of both maps.
        let near = |x: usize| x < 16 || x >= w - 16 || (x + k) % w < 16 || (x + k) % w >= w - 16;
        let (mut n, mut ok) = (0, 0);
        for y in 0..h {
            for x in (0..w).filter(|&x| near(x)) {
                n += 1;
                ok += same(x, y) as usize;
            }
        }
        println!(
            "rotation {paths}: {total} of {} equal, near the seams {ok} of {n}",
            w * h
        );
        assert!(
            ok as f64 >= 0.99 * n as f64 && total as f64 >= 0.99 * (w * h) as f64,
            "{paths}"
        );
    }
}

/// With wrap, a scene with a disparity step whose background (d = 4) crosses the seam: the
/// step pair rotated by the same amount in both eyes, which keeps every match (modulo the
/// width) except around the step pair's own left and right edges, which land mid-image.
#[test]
fn wrap_step_across_the_seam() {
    let p = step_pair();
    let s = W / 2 - 40; // the step lands at x = 40, the step pair's edges at x = W - s
    let rot = |img: &RgbImage| {
        let mut out = img.clone();
        for y in 0..H {
            for x in 0..W {
                out.pixels[y * W + x] = img.pixels[y * W + (x + s) % W];
            }
        }
        out
    };
    let rp = StereoPair {
        left: rot(&p.left),
        right: rot(&p.right),
        wrap: true,
        ..p
    };
    let m = run(&rp, &[]);
    let truth = |x: usize| step_truth((x + s) % W);
    let rows = |y: usize| y >= BORDER && y + BORDER < H;
    // Away from the step (occluded band 32..40, windows) and the step pair's old edges.
    let edge = W - s;
    let scored = |x: usize| {
        !(40 - 8 - 9..40 + 9).contains(&x) && !(edge - 12 - 9..edge + 4 + 9).contains(&x)
    };
    let all = score(&m, |x, _| truth(x), |x, y| scored(x) && rows(y));
    let seam = score(
        &m,
        |x, _| truth(x),
        |x, y| !(8..W - 8).contains(&x) && rows(y),
    );
    println!("wrapped step: all {all:?}, seam {seam:?}");
    assert!(all.valid > 0.9 && all.within_half > 0.95, "{all:?}");
    assert!(seam.valid > 0.9 && seam.within_half > 0.95, "{seam:?}");
}

/// Without wrap, the band just past the left edge, where the largest disparities do not exist
/// yet (x < max_disparity), is matched as well as the rest: paths entering from the edge must
/// not penalise or favour the disparities that only become possible there.
#[test]
fn left_edge_band() {
    for paths in ["paths=8", "paths=4"] {
        let m = run(&slanted_pair(), &[paths]);
        let band = score(
            &m,
            |x, _| slanted_truth(x),
            |x, y| (x as f32 >= slanted_truth(x) + 2.0 && x < 40) && y >= BORDER && y + BORDER < H,
        );
        println!("left edge band {paths}: {band:?}");
        assert!(
            band.valid > 0.9 && band.within_half > 0.95,
            "{paths}: {band:?}"
        );
    }
}

#[test]
fn parameters() {
    let p = Params::parse(&INFO, &[]).unwrap();
    assert_eq!(p.int("window"), 5);
    assert_eq!((p.float("p1"), p.float("p2")), (8.0, 32.0));
    assert!(p.flag("lr_check") && p.flag("subpixel"));
    assert_eq!(p.float("lr_tolerance"), 1.0);
    assert_eq!(p.int("paths"), 8);
    // A larger census window (80 bits: two words) still matches.
    check_constant(&["window=9"]);
    check_constant(&["window=15", "p1=4", "p2=64"]);
    let pair = constant_pair();
    for bad in [
        "window=8",
        "window=1",
        "window=17",
        "p1=-1",
        "p2=4",
        "paths=6",
        "lr_tolerance=-1",
        "p2=100000",
    ] {
        let params = Params::parse(&INFO, &[bad.to_string()]).unwrap();
        let e = Sgm.match_pair(&pair, &params).unwrap_err();
        assert!(e.contains(bad.split('=').next().unwrap()), "{bad}: {e}");
    }
    let mut bad = pair.clone();
    bad.max_disparity = W as u32;
    let e = Sgm
        .match_pair(&bad, &Params::parse(&INFO, &[]).unwrap())
        .unwrap_err();
    assert!(e.contains("disparity"), "{e}");
    bad.max_disparity = 32;
    bad.right.width -= 1;
    assert!(
        Sgm.match_pair(&bad, &Params::parse(&INFO, &[]).unwrap())
            .is_err()
    );
}

#[test]
fn disparity_range_offset() {
    // min_disparity > 0: the search starts there and results are reported in pixels.
    let mut p = constant_pair();
    p.min_disparity = 5;
    p.max_disparity = 20;
    let m = run(&p, &[]);
    let s = score(&m, |_, _| 7.0, |x, y| interior(x, y, 7.0));
    assert!(s.valid >= 0.9 && s.within_half >= 0.95, "{s:?}");
}

/// Timing of a 1024 x 512 pair with disparities 0..=64: `cargo test --release -p
/// rigtrace-sgm -- --ignored --nocapture`.
#[test]
#[ignore]
fn timing_1024x512() {
    let (w, h) = (1024, 512);
    let t = Texture::new(w + 64, h, 6);
    let p = pair(
        image(w, h, |x, y| t.at(x, y)),
        image(w, h, |x, y| t.at(x + 20, y)),
        64,
        false,
    );
    for paths in ["paths=8", "paths=4"] {
        let params = Params::parse(&INFO, &[paths.to_string()]).unwrap();
        Sgm.match_pair(&p, &params).unwrap();
        let start = std::time::Instant::now();
        let runs = 3;
        for _ in 0..runs {
            Sgm.match_pair(&p, &params).unwrap();
        }
        println!(
            "sgm {paths} 1024x512, d 0..=64: {:.3} s",
            start.elapsed().as_secs_f64() / runs as f64
        );
    }
}
