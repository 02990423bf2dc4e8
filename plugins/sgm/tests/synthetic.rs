//! Semi-global matching on synthetic pairs with known disparity: a random texture shifted
//! row by row.

use rigtrace_renderer::plugin::{DisparityMap, Params, StereoMatcher, StereoPair};
use rigtrace_sgm::{INFO, Sgm};
use rigtrace_stereo_testkit::{
    self as testkit, BORDER, H, Score, Texture, W, constant_pair, image, interior, pair,
    rotated_pair, score, slanted_pair, slanted_truth, step_pair, step_truth,
};

fn run(p: &StereoPair, params: &[&str]) -> DisparityMap {
    testkit::run(&Sgm, p, params)
}

fn check_constant(params: &[&str]) -> Score {
    testkit::check_constant(&Sgm, params)
}

fn check_step(params: &[&str]) {
    testkit::check_step(&Sgm, params)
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

#[test]
fn step() {
    check_step(&[]);
}

#[test]
fn step_four_paths() {
    check_step(&["paths=4"]);
}

#[test]
fn slanted_plane_subpixel() {
    testkit::check_slanted(&Sgm, &[]);
}

#[test]
fn slanted_plane_subpixel_four_paths() {
    testkit::check_slanted(&Sgm, &["paths=4"]);
}

#[test]
fn wrap_around() {
    for paths in ["paths=8", "paths=4"] {
        testkit::check_wrap_around(&Sgm, &[paths]);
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
    let q = StereoPair {
        left: testkit::rotate(&p.left, k),
        right: testkit::rotate(&p.right, k),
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
    let rp = StereoPair {
        left: testkit::rotate(&p.left, s),
        right: testkit::rotate(&p.right, s),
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
