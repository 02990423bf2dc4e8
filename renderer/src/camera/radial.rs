//! The two-term radial distortion polynomial shared by every Jump camera model (spec section 3):
//! `g(s) = s (1 + r0 s^2 + r1 s^4)`, where `s` is the undistorted radius of the model (the angle
//! to the optical axis for fisheye, `tan` of it for perspective) and `g(s)` the distorted radius
//! in focal-length units.

/// The distortion polynomial with its valid domain precomputed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Radial {
    r0: f64,
    r1: f64,
    /// Largest undistorted radius where the model is valid: the first root of g'(s), capped by
    /// the projection's own limit (pi for fisheye). May be +infinity.
    s_max: f64,
    /// g(s_max): distorted radii above it see nothing. May be +infinity.
    m_max: f64,
}

impl Radial {
    /// The polynomial with coefficients `(r0, r1)`, valid for `s <= min(first root of g', s_cap)`.
    pub fn new(r0: f64, r1: f64, s_cap: f64) -> Self {
        let s_max = first_critical_radius(r0, r1).min(s_cap);
        let mut radial = Radial {
            r0,
            r1,
            s_max,
            m_max: f64::INFINITY,
        };
        if s_max.is_finite() {
            radial.m_max = radial.distort(s_max);
        }
        radial
    }

    /// `g(s) = s (1 + r0 s^2 + r1 s^4)`.
    #[inline]
    pub fn distort(&self, s: f64) -> f64 {
        let s2 = s * s;
        s * (1.0 + s2 * (self.r0 + self.r1 * s2))
    }

    /// `g'(s) = 1 + 3 r0 s^2 + 5 r1 s^4`.
    #[inline]
    pub fn derivative(&self, s: f64) -> f64 {
        let s2 = s * s;
        1.0 + s2 * (3.0 * self.r0 + 5.0 * self.r1 * s2)
    }

    /// Largest valid undistorted radius (may be +infinity).
    pub fn s_max(&self) -> f64 {
        self.s_max
    }

    /// Largest distorted radius that sees anything (may be +infinity).
    pub fn m_max(&self) -> f64 {
        self.m_max
    }

    /// Whether distorted radius `m` sees anything: `0 <= m <= m_max` and finite (false for
    /// NaN, and for +inf where `m_max` is +inf). [`Radial::undistort`]'s domain.
    #[inline]
    pub fn in_domain(&self, m: f64) -> bool {
        m >= 0.0 && m <= self.m_max.min(f64::MAX)
    }

    /// Solves `g(s) = m` for `s` in `[0, s_max]`. `None` when `m` is negative, not finite or
    /// above `g(s_max)`.
    ///
    /// Newton's method, started at the series inverse of `g` to fifth order, `s0 = m - r0 m^3 +
    /// (3 r0^2 - r1) m^5`, and stopped once a step moves `s` by at most 4 ulp-sized units
    /// (`4 eps s`). The first three steps are taken without a branch, and their result is
    /// kept when the third step was such a step and stayed in `(0, s_max]`: with the rigs'
    /// mild distortion that is every pixel but a wide lens's corners, and a camera's pixels
    /// then overlap in the CPU instead of waiting on a mispredicted loop exit each. Otherwise
    /// Newton is rerun from `s0`, safeguarded by bisection on the bracket `[0, s_max]`.
    #[inline]
    pub fn undistort(&self, m: f64) -> Option<f64> {
        if !self.in_domain(m) {
            return None;
        }
        if m == 0.0 {
            return Some(0.0);
        }
        let m2 = m * m;
        let start = m * (1.0 - m2 * (self.r0 - m2 * (3.0 * self.r0 * self.r0 - self.r1)));
        let newton = |s: f64| s - (self.distort(s) - m) / self.derivative(s);
        let prev = newton(newton(start));
        let s = newton(prev);
        // Every comparison is false for NaN, which so goes to the safeguarded solve.
        if ((s - prev).abs() <= 4.0 * f64::EPSILON * prev) & (s > 0.0) & (s <= self.s_max) {
            return Some(s);
        }
        self.undistort_safeguarded(m, start)
    }

    /// Newton's method from `start`, safeguarded by bisection: for `m` in `(0, m_max]`.
    #[inline(never)]
    fn undistort_safeguarded(&self, m: f64, start: f64) -> Option<f64> {
        // Bracket [lo, hi] with g(lo) <= m <= g(hi); g is increasing on [0, s_max].
        let (lo0, mut hi) = (0.0, self.s_max);
        if !hi.is_finite() {
            hi = m.max(1.0);
            while self.distort(hi) < m {
                hi *= 2.0;
            }
        }
        let mut lo = lo0;
        let mut s = if start.is_finite() {
            start.clamp(lo, hi)
        } else {
            m.clamp(lo, hi)
        };
        for _ in 0..200 {
            let err = self.distort(s) - m;
            if err == 0.0 {
                return Some(s);
            }
            if err < 0.0 {
                lo = s;
            } else {
                hi = s;
            }
            let d = self.derivative(s);
            let mut next = s - err / d;
            if !(next > lo && next < hi && next.is_finite()) {
                next = 0.5 * (lo + hi);
            }
            if (next - s).abs() <= 4.0 * f64::EPSILON * s.max(1e-300)
                || hi - lo <= f64::EPSILON * hi
            {
                return Some(next);
            }
            s = next;
        }
        Some(s)
    }
}

/// The first positive root of `g'(s) = 1 + 3 r0 s^2 + 5 r1 s^4`, or +infinity if there is none.
fn first_critical_radius(r0: f64, r1: f64) -> f64 {
    // In u = s^2: 5 r1 u^2 + 3 r0 u + 1 = 0.
    let (a, b, c) = (5.0 * r1, 3.0 * r0, 1.0);
    let smallest_positive = |roots: &[f64]| {
        roots
            .iter()
            .copied()
            .filter(|u| *u > 0.0 && u.is_finite())
            .fold(f64::INFINITY, f64::min)
    };
    let u = if a == 0.0 {
        if b < 0.0 { -c / b } else { f64::INFINITY }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            f64::INFINITY
        } else {
            // Numerically stable quadratic roots.
            let q = -0.5 * (b + b.signum() * disc.sqrt());
            if q == 0.0 {
                f64::INFINITY
            } else {
                smallest_positive(&[q / a, c / q])
            }
        }
    };
    u.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn critical_radius_is_a_root_of_the_derivative() {
        for (r0, r1) in [(-0.3, 0.01), (-0.05, -0.02), (0.1, -0.01), (-0.2, 0.0)] {
            let s = first_critical_radius(r0, r1);
            assert!(s.is_finite());
            let d = 1.0 + 3.0 * r0 * s * s + 5.0 * r1 * s.powi(4);
            assert!(d.abs() < 1e-12, "g'({s}) = {d} for r0={r0} r1={r1}");
            // Increasing just below it.
            let s2 = (0.999 * s).powi(2);
            assert!(1.0 + 3.0 * r0 * s2 + 5.0 * r1 * s2 * s2 > 0.0);
        }
        assert_eq!(first_critical_radius(0.1, 0.01), f64::INFINITY);
        assert_eq!(first_critical_radius(0.0, 0.0), f64::INFINITY);
    }

    #[test]
    fn undistort_inverts_distort_and_rejects_outside() {
        let r = Radial::new(-0.3, 0.01, std::f64::consts::PI);
        for i in 0..=1000 {
            let s = r.s_max() * i as f64 / 1000.0;
            let m = r.distort(s);
            let back = r.undistort(m).unwrap();
            assert!((r.distort(back) - m).abs() < 1e-14, "s={s}");
        }
        assert!(r.undistort(r.m_max() * (1.0 + 1e-9)).is_none());
        assert!(r.undistort(-1.0).is_none());
        assert!(r.undistort(f64::NAN).is_none());
    }

    #[test]
    fn fast_path_agrees_with_the_safeguarded_solve_from_s_equals_m() {
        // The fast path keeps three unguarded Newton steps when the third moved s by at most
        // 4 eps s; the safeguarded solve, started at s = m as before the fast path existed,
        // must land within rounding of it, on both sides of every switch between the paths.
        let cases = [
            (-0.01377, 0.0010445, std::f64::consts::PI),
            (-0.02, 0.001, std::f64::consts::PI),
            (-0.3, 0.01, std::f64::consts::PI),
            (-0.2, 0.0, f64::INFINITY),
            (0.1, 0.01, f64::INFINITY),
            (-0.05, 0.004, f64::INFINITY),
        ];
        for (r0, r1, cap) in cases {
            let r = Radial::new(r0, r1, cap);
            let top = if r.m_max().is_finite() {
                r.m_max()
            } else {
                20.0
            };
            for i in 1..=5000 {
                let m = top * i as f64 / 5000.0;
                let fast = r.undistort(m).unwrap();
                let slow = r.undistort_safeguarded(m, m).unwrap();
                // Where g' is small, g's rounding leaves s uncertain by about eps m / g'(s).
                let tol = 8.0 * f64::EPSILON * (slow + m / r.derivative(slow));
                assert!(
                    (fast - slow).abs() <= tol,
                    "r0={r0} r1={r1} m={m}: {fast} vs {slow}"
                );
            }
        }
    }
}
