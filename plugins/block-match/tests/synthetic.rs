//! Block matching on synthetic pairs with known disparity: a random texture shifted row by row.

use rigtrace_block_match::{BlockMatch, INFO};
use rigtrace_renderer::plugin::{DisparityMap, Params, StereoMatcher, StereoPair};
use rigtrace_stereo_testkit::{
    self as testkit, Score, Texture, W, constant_pair, image, interior, pair, rotated_pair, score,
};

fn run(p: &StereoPair, params: &[&str]) -> DisparityMap {
    testkit::run(&BlockMatch, p, params)
}

fn check_constant(params: &[&str]) -> Score {
    testkit::check_constant(&BlockMatch, params)
}

fn check_step(params: &[&str]) {
    testkit::check_step(&BlockMatch, params)
}

#[test]
fn constant_disparity_census() {
    check_constant(&[]);
}

#[test]
fn constant_disparity_zncc() {
    check_constant(&["cost=zncc"]);
}

#[test]
fn constant_disparity_without_subpixel_or_check() {
    let s = check_constant(&["subpixel=false", "lr_check=false"]);
    // An integer shift: every integer winner is exact.
    assert!(s.mae < 0.05, "{s:?}");
}

#[test]
fn step_census() {
    check_step(&[]);
}

#[test]
fn step_zncc() {
    check_step(&["cost=zncc"]);
}

#[test]
fn slanted_plane_subpixel_census() {
    testkit::check_slanted(&BlockMatch, &["cost=census"]);
}

#[test]
fn slanted_plane_subpixel_zncc() {
    testkit::check_slanted(&BlockMatch, &["cost=zncc"]);
}

#[test]
fn wrap_around() {
    for cost in ["cost=census", "cost=zncc"] {
        testkit::check_wrap_around(&BlockMatch, &[cost]);
    }
}

/// With wrap every row is a circle, so rotating both eyes by k columns must rotate the
/// disparity map by k: windows and matches that cross the seam are handled like any other.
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
    for cost in ["cost=census", "cost=zncc"] {
        let a = run(&p, &[cost]);
        let b = run(&q, &[cost]);
        let mut differ = 0;
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (a.disparity[y * w + (x + k) % w], b.disparity[y * w + x]);
                if !(u == v || (u - v).abs() < 1e-3) {
                    differ += 1;
                }
            }
        }
        assert_eq!(differ, 0, "{cost}: {differ} pixels change under rotation");
    }
}

#[test]
fn parameters() {
    let p = Params::parse(&INFO, &[]).unwrap();
    assert_eq!(p.int("window"), 7);
    assert_eq!(p.text("cost"), "census");
    assert!(p.flag("lr_check") && p.flag("subpixel"));
    assert_eq!(p.float("lr_tolerance"), 1.0);
    // A larger census window (80 bits: two words) still matches.
    check_constant(&["window=9"]);
    check_constant(&["window=9", "cost=zncc"]);
    check_constant(&["window=15"]);
    let pair = constant_pair();
    for bad in [
        "window=8",
        "window=1",
        "window=17",
        "cost=sad",
        "lr_tolerance=-1",
    ] {
        let params = Params::parse(&INFO, &[bad.to_string()]).unwrap();
        let e = BlockMatch.match_pair(&pair, &params).unwrap_err();
        assert!(e.contains(bad.split('=').next().unwrap()), "{bad}: {e}");
    }
    let mut bad = pair.clone();
    bad.max_disparity = W as u32;
    let e = BlockMatch
        .match_pair(&bad, &Params::parse(&INFO, &[]).unwrap())
        .unwrap_err();
    assert!(e.contains("disparity"), "{e}");
    bad.max_disparity = 32;
    bad.right.width -= 1;
    assert!(
        BlockMatch
            .match_pair(&bad, &Params::parse(&INFO, &[]).unwrap())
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
/// rigtrace-block-match -- --ignored --nocapture`.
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
    for cost in ["census", "zncc"] {
        let param = format!("cost={cost}");
        let params = Params::parse(&INFO, &[param]).unwrap();
        BlockMatch.match_pair(&p, &params).unwrap();
        let start = std::time::Instant::now();
        let runs = 3;
        for _ in 0..runs {
            BlockMatch.match_pair(&p, &params).unwrap();
        }
        println!(
            "block-match {cost} 1024x512, d 0..=64: {:.3} s",
            start.elapsed().as_secs_f64() / runs as f64
        );
    }
}
