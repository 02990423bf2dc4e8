//! The surface BSDF: a Lambertian base, optionally under a glossy coat (a GGX microfacet lobe
//! with Smith's separable shadowing and Schlick's Fresnel term `F = f0 + (f90 - f0) (1 -
//! cos_h)^5`, glTF's, with its reflectance `f90` at grazing incidence 1 but where
//! `KHR_materials_specular` weakens the coat).
//!
//! Under a coat the base gets only the energy the coat does not reflect: its diffuse term is
//! scaled by `(1 - E(cos_o)) (1 - E(cos_i)) / (1 - E_avg)`, where `E(mu)` is the coat's
//! directional albedo (the share of light arriving at cosine `mu` that the lobe reflects) and
//! `E_avg = 2 * integral of E(mu) mu dmu` its hemispherical average (Kelemen and
//! Szirmay-Kalos, "A microfacet based coupled specular-matte BRDF model with importance
//! sampling", 2001). With a white base the BSDF then reflects all the light arriving from any
//! direction, none lost and none gained; with base colour `c` it reflects
//! `E + c (1 - E)`. The term is symmetric in the two directions, so the BSDF stays
//! reciprocal. `E` is tabulated per roughness ([`CoatAlbedo`]).

use glam::{DVec3, Vec3};

use crate::sampler::Rng;

/// Orthonormal basis around unit `n` (Duff et al. 2017).
pub(crate) fn basis(n: Vec3) -> (Vec3, Vec3) {
    let s = 1.0f32.copysign(n.z);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x),
        Vec3::new(b, s + n.y * n.y * a, -n.y),
    )
}

/// A direction about unit `n` with density cos(theta) / pi, from two uniform numbers in [0, 1).
pub(crate) fn cosine_sample(n: Vec3, u1: f32, u2: f32) -> Vec3 {
    let r = u1.sqrt();
    let phi = std::f32::consts::TAU * u2;
    let (t, b) = basis(n);
    (t * (r * phi.cos()) + b * (r * phi.sin()) + n * (1.0 - u1).max(0.0).sqrt()).normalize()
}

/// The smallest GGX alpha a coat takes (a smaller one is a mirror that sampling cannot hit).
pub(crate) const MIN_ALPHA: f32 = 0.02;

/// How many cosines [`CoatAlbedo`] tabulates, evenly from 0 to 1.
const ALBEDO_COSINES: usize = 32;

/// Samples per cosine (a square grid, stratified) with which [`CoatAlbedo::new`] integrates.
const ALBEDO_SAMPLES: usize = 64;

/// The directional albedo of a GGX coat of one roughness, without its base: at cosine
/// `mu_k = k / (ALBEDO_COSINES - 1)` of the incoming light to the normal, the integral over
/// the hemisphere of the lobe's BRDF times the outgoing cosine, for the two parts of Schlick's
/// Fresnel term `F = f0 + (f90 - f0) (1 - cos_h)^5`: F = 1 and F = (1 - cos_h)^5. The coat's
/// albedo for reflectances `f0` and `f90` is `f0 * one + (f90 - f0) * fifth`, which a GGX
/// lobe keeps below 1 (it loses the light its microfacets shadow).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct CoatAlbedo {
    one: [f32; ALBEDO_COSINES],
    fifth: [f32; ALBEDO_COSINES],
    /// `2 * integral of E(mu) mu dmu` for each part (trapezoids over the table).
    avg_one: f32,
    avg_fifth: f32,
}

impl CoatAlbedo {
    /// Integrates the table for GGX `alpha` (at least [`MIN_ALPHA`]) in f64: half vectors
    /// drawn in proportion to D(h) cos(theta_h) on a stratified grid, each reflected
    /// direction weighted by `G1(cos_i) G1(cos_o) cos_h' / (cos_o cos_theta_h)` (the BRDF
    /// times the cosine over the sample's density, with `cos_h'` the cosine between the
    /// directions and the half vector). The grazing entry (mu = 0) is integrated at
    /// mu = 1e-3.
    pub(crate) fn new(alpha: f32) -> Self {
        let a2 = (alpha.max(MIN_ALPHA) as f64).powi(2);
        let g1 = |c: f64| 2.0 * c / (c + (a2 + (1.0 - a2) * c * c).sqrt());
        let mut one = [0.0f32; ALBEDO_COSINES];
        let mut fifth = [0.0f32; ALBEDO_COSINES];
        let s = ALBEDO_SAMPLES as f64;
        let azimuths: Vec<(f64, f64)> = (0..ALBEDO_SAMPLES)
            .map(|j| (std::f64::consts::TAU * (j as f64 + 0.5) / s).sin_cos())
            .collect();
        for k in 0..ALBEDO_COSINES {
            let mu = (k as f64 / (ALBEDO_COSINES - 1) as f64).max(1e-3);
            let wo = DVec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
            let (mut e1, mut e5) = (0.0, 0.0);
            for i in 0..ALBEDO_SAMPLES {
                let u1 = (i as f64 + 0.5) / s;
                let cos_t = ((1.0 - u1) / (1.0 + (a2 - 1.0) * u1)).sqrt();
                let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
                for &(sp, cp) in &azimuths {
                    let h = DVec3::new(sin_t * cp, sin_t * sp, cos_t);
                    let oh = wo.dot(h);
                    let ci = 2.0 * oh * h.z - mu;
                    if oh <= 0.0 || ci <= 0.0 {
                        continue;
                    }
                    let w = g1(ci) * g1(mu) * oh / (mu * cos_t);
                    e1 += w;
                    e5 += w * (1.0 - oh).powi(5);
                }
            }
            one[k] = (e1 / (s * s)) as f32;
            fifth[k] = (e5 / (s * s)) as f32;
        }
        let avg = |e: &[f32; ALBEDO_COSINES]| {
            let step = 1.0 / (ALBEDO_COSINES - 1) as f64;
            let mut sum = 0.0;
            for k in 0..ALBEDO_COSINES - 1 {
                let (m0, m1) = (k as f64 * step, (k + 1) as f64 * step);
                sum += 0.5 * step * (e[k] as f64 * m0 + e[k + 1] as f64 * m1);
            }
            (2.0 * sum) as f32
        };
        CoatAlbedo {
            avg_one: avg(&one),
            avg_fifth: avg(&fifth),
            one,
            fifth,
        }
    }

    /// The coat's directional albedo at cosine `mu` (clamped to [0, 1]) for reflectances `f0`
    /// (per channel) and `f90`, interpolated linearly between the table's cosines.
    fn at(&self, mu: f32, f0: Vec3, f90: f32) -> Vec3 {
        let x = mu.clamp(0.0, 1.0) * (ALBEDO_COSINES - 1) as f32;
        let k = (x as usize).min(ALBEDO_COSINES - 2);
        let t = x - k as f32;
        let lerp = |e: &[f32; ALBEDO_COSINES]| e[k] + (e[k + 1] - e[k]) * t;
        f0 * lerp(&self.one) + (f90 - f0) * lerp(&self.fifth)
    }

    /// The coat's hemispherical average albedo for reflectances `f0` (per channel) and `f90`.
    fn average(&self, f0: Vec3, f90: f32) -> Vec3 {
        f0 * self.avg_one + (f90 - f0) * self.avg_fifth
    }
}

/// How many roughnesses [`CoatAlbedos`] tabulates.
const ALBEDO_ROUGHNESSES: usize = 32;

/// Coat albedo tables on a grid of roughness, for coats whose roughness varies over a surface
/// (a texture): at perceptual roughness `r_k` evenly from `sqrt(MIN_ALPHA)` to 1, GGX alpha
/// `r_k^2`. 32 tables; building them takes about 28 ms of CPU (0.86 ms a table).
#[derive(Clone, Debug)]
pub(crate) struct CoatAlbedos {
    rows: Vec<CoatAlbedo>,
}

impl CoatAlbedos {
    /// Integrates every table ([`CoatAlbedo::new`]) on all cores.
    pub(crate) fn new() -> Self {
        use rayon::prelude::*;
        let rows = (0..ALBEDO_ROUGHNESSES)
            .into_par_iter()
            .map(|k| {
                let r = Self::roughness(k);
                CoatAlbedo::new(r * r)
            })
            .collect();
        CoatAlbedos { rows }
    }

    /// The perceptual roughness of row `k`.
    fn roughness(k: usize) -> f32 {
        let r0 = MIN_ALPHA.sqrt();
        r0 + (1.0 - r0) * k as f32 / (ALBEDO_ROUGHNESSES - 1) as f32
    }

    /// The albedo of a coat of GGX `alpha` (clamped to [`MIN_ALPHA`, 1]), interpolated
    /// linearly in perceptual roughness between the two nearest tables.
    pub(crate) fn at(&self, alpha: f32) -> Albedo<'_> {
        let r0 = MIN_ALPHA.sqrt();
        let r = alpha.clamp(MIN_ALPHA, 1.0).sqrt();
        let x = ((r - r0) / (1.0 - r0)).clamp(0.0, 1.0) * (ALBEDO_ROUGHNESSES - 1) as f32;
        let k = (x as usize).min(ALBEDO_ROUGHNESSES - 2);
        Albedo {
            lo: &self.rows[k],
            hi: &self.rows[k + 1],
            t: x - k as f32,
        }
    }
}

/// A coat's directional albedo: one [`CoatAlbedo`] table, or two neighbouring tables of
/// [`CoatAlbedos`] and how far between them its roughness lies.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Albedo<'t> {
    lo: &'t CoatAlbedo,
    hi: &'t CoatAlbedo,
    /// 0 at `lo`, 1 at `hi`.
    t: f32,
}

impl<'t> Albedo<'t> {
    /// The albedo of a coat of exactly `table`'s roughness.
    pub(crate) fn of(table: &'t CoatAlbedo) -> Self {
        Albedo {
            lo: table,
            hi: table,
            t: 0.0,
        }
    }

    fn mix(&self, f: impl Fn(&CoatAlbedo) -> Vec3) -> Vec3 {
        let a = f(self.lo);
        if self.t == 0.0 {
            a
        } else {
            a + (f(self.hi) - a) * self.t
        }
    }

    /// [`CoatAlbedo::at`], interpolated.
    fn at(&self, mu: f32, f0: Vec3, f90: f32) -> Vec3 {
        self.mix(|e| e.at(mu, f0, f90))
    }

    /// [`CoatAlbedo::average`], interpolated.
    fn average(&self, f0: Vec3, f90: f32) -> Vec3 {
        self.mix(|e| e.average(f0, f90))
    }
}

/// A glossy coat at a surface point.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Coat<'t> {
    /// GGX alpha, at least [`MIN_ALPHA`].
    pub alpha: f32,
    /// Reflectance at normal incidence per channel, in [0, 1].
    pub f0: Vec3,
    /// Reflectance at grazing incidence, in [0, 1]: 1 but where `KHR_materials_specular`
    /// weakens a dielectric coat.
    pub f90: f32,
    /// The directional albedo of a coat of this alpha.
    pub albedo: Albedo<'t>,
}

/// A shading frame and the BSDF at a surface point.
pub(crate) struct Bsdf<'t> {
    /// Unit shading normal.
    pub n: Vec3,
    /// Base colour (diffuse albedo).
    pub albedo: Vec3,
    pub coat: Option<Coat<'t>>,
}

impl Bsdf<'_> {
    fn spec_prob(&self) -> f32 {
        if self.coat.is_some() { 0.5 } else { 0.0 }
    }

    /// BRDF value (not times the cosine) for outgoing `wo` and incoming `wi`, both unit and
    /// pointing away from the surface.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        let (ci, co) = (self.n.dot(wi), self.n.dot(wo));
        if ci <= 0.0 || co <= 0.0 {
            return Vec3::ZERO;
        }
        let mut f = self.albedo * std::f32::consts::FRAC_1_PI;
        if let Some(Coat {
            alpha,
            f0,
            f90,
            albedo,
        }) = self.coat
        {
            // The base gets what the coat leaves (the module's doc); nothing where the coat
            // reflects (nearly) everything.
            let rest = 1.0 - albedo.average(f0, f90);
            let left = (1.0 - albedo.at(co, f0, f90)).max(Vec3::ZERO)
                * (1.0 - albedo.at(ci, f0, f90)).max(Vec3::ZERO);
            f *= Vec3::select(rest.cmpgt(Vec3::splat(1e-6)), left / rest, Vec3::ZERO);
            let h = (wi + wo).normalize();
            let nh = self.n.dot(h).max(0.0);
            let a2 = alpha * alpha;
            let d = a2 / (std::f32::consts::PI * (nh * nh * (a2 - 1.0) + 1.0).powi(2));
            let g1 = |c: f32| 2.0 * c / (c + (a2 + (1.0 - a2) * c * c).sqrt());
            let fr = f0 + (f90 - f0) * (1.0 - wi.dot(h).clamp(0.0, 1.0)).powi(5);
            f += fr * (d * g1(ci) * g1(co) / (4.0 * ci * co));
        }
        f
    }

    /// Solid-angle pdf of [`Bsdf::sample`] returning `wi`.
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        let ci = self.n.dot(wi);
        if ci <= 0.0 || self.n.dot(wo) <= 0.0 {
            return 0.0;
        }
        let ps = self.spec_prob();
        let mut pdf = (1.0 - ps) * ci * std::f32::consts::FRAC_1_PI;
        if let Some(Coat { alpha, .. }) = self.coat {
            let h = (wi + wo).normalize();
            let nh = self.n.dot(h).max(0.0);
            let a2 = alpha * alpha;
            let d = a2 / (std::f32::consts::PI * (nh * nh * (a2 - 1.0) + 1.0).powi(2));
            pdf += ps * d * nh / (4.0 * wo.dot(h).abs().max(1e-8));
        }
        pdf
    }

    /// Samples an incoming direction: with a coat, half the time from its GGX lobe (half
    /// vectors in proportion to D(h) cos(theta_h)), otherwise cosine-weighted. `None` where the
    /// sample falls below the surface.
    pub fn sample(&self, wo: Vec3, rng: &mut Rng) -> Option<Vec3> {
        let (u0, u1, u2) = (rng.next_f32(), rng.next_f32(), rng.next_f32());
        let wi = match self.coat {
            Some(Coat { alpha, .. }) if u0 < self.spec_prob() => {
                let a2 = alpha * alpha;
                let cos_t = ((1.0 - u1) / (1.0 + (a2 - 1.0) * u1)).max(0.0).sqrt();
                let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
                let phi = std::f32::consts::TAU * u2;
                let (t, b) = basis(self.n);
                let h = t * (sin_t * phi.cos()) + b * (sin_t * phi.sin()) + self.n * cos_t;
                2.0 * wo.dot(h) * h - wo
            }
            _ => cosine_sample(self.n, u1, u2),
        };
        (self.n.dot(wi) > 0.0).then_some(wi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The integral over the hemisphere of `bsdf.eval(wo, wi) * cos_i`, on a midpoint grid in
    /// (cos_i, azimuth), written apart from the table's integration.
    fn reflected(bsdf: &Bsdf, wo: Vec3, steps: usize) -> f64 {
        reflected_rgb(bsdf, wo, steps).x
    }

    /// [`reflected`] for each channel.
    fn reflected_rgb(bsdf: &Bsdf, wo: Vec3, steps: usize) -> DVec3 {
        let mut sum = DVec3::ZERO;
        for a in 0..steps {
            let c = (a as f64 + 0.5) / steps as f64;
            let s = (1.0 - c * c).sqrt();
            for b in 0..steps {
                let phi = std::f64::consts::TAU * (b as f64 + 0.5) / steps as f64;
                let wi = Vec3::new((s * phi.cos()) as f32, (s * phi.sin()) as f32, c as f32);
                sum += bsdf.eval(wo, wi).as_dvec3() * c;
            }
        }
        // d(omega) = dc dphi; the grid's cell is (1 / steps) x (2 pi / steps).
        sum * std::f64::consts::TAU / (steps * steps) as f64
    }

    fn bsdf(albedo: f32, coat: Option<(f32, f32, &CoatAlbedo)>) -> Bsdf<'_> {
        Bsdf {
            n: Vec3::Z,
            albedo: Vec3::splat(albedo),
            coat: coat.map(|(alpha, f0, albedo)| Coat {
                alpha,
                f0: Vec3::splat(f0),
                f90: 1.0,
                albedo: Albedo::of(albedo),
            }),
        }
    }

    fn toward(cos_o: f32) -> Vec3 {
        Vec3::new((1.0 - cos_o * cos_o).sqrt(), 0.0, cos_o)
    }

    /// A white glossy surface reflects all the light arriving from any direction, to 1.5 %,
    /// at normal, oblique and grazing incidence, as a bare Lambertian does. (With the base's
    /// share fixed at 1 - f0, before the coupling, the same cases reflected 0.58 to 1.09.)
    #[test]
    fn a_white_coated_surface_reflects_all_the_light_and_no_more() {
        for alpha in [0.3f32, 0.6, 1.0] {
            let table = CoatAlbedo::new(alpha);
            for f0 in [0.04f32, 0.6] {
                for cos_o in [1.0f32, 0.5, 0.087] {
                    let white =
                        reflected(&bsdf(1.0, Some((alpha, f0, &table))), toward(cos_o), 800);
                    assert!(
                        (white - 1.0).abs() < 0.015,
                        "alpha {alpha}, f0 {f0}, cos_o {cos_o}: white albedo {white}"
                    );
                }
            }
        }
        let bare = reflected(&bsdf(1.0, None), toward(0.5), 400);
        assert!((bare - 1.0).abs() < 1e-3, "{bare}");
    }

    /// The coat alone (black base) reflects the table's albedo, as the grid integrates it; a
    /// base of colour c adds c times what the coat leaves.
    #[test]
    fn the_coat_reflects_its_tabulated_albedo_and_the_base_the_rest() {
        let (alpha, f0) = (0.5f32, 0.3f32);
        let table = CoatAlbedo::new(alpha);
        for cos_o in [0.95f32, 0.6, 0.25] {
            let coat = reflected(&bsdf(0.0, Some((alpha, f0, &table))), toward(cos_o), 800);
            let e = table.at(cos_o, Vec3::splat(f0), 1.0).x as f64;
            assert!((coat - e).abs() < 0.01, "cos_o {cos_o}: {coat} against {e}");
            assert!(coat > 0.1 && coat < 1.0, "{coat}");
            let grey = reflected(&bsdf(0.5, Some((alpha, f0, &table))), toward(cos_o), 800);
            let expected = coat + 0.5 * (1.0 - coat);
            assert!((grey - expected).abs() < 0.01, "{grey} against {expected}");
        }
    }

    /// A coloured coat (a metal's reflectance at normal incidence differs by channel)
    /// reflects, in each channel, what a grey coat of that channel's reflectance does, and a
    /// white base under it takes the rest, channel by channel.
    #[test]
    fn a_coloured_coat_reflects_each_channel_as_a_grey_one_would() {
        let (alpha, f0) = (0.4f32, Vec3::new(0.04, 0.6, 1.0));
        let table = CoatAlbedo::new(alpha);
        for (base, cos_o) in [(0.0f32, 0.9f32), (0.0, 0.3), (1.0, 0.6)] {
            let b = Bsdf {
                n: Vec3::Z,
                albedo: Vec3::splat(base),
                coat: Some(Coat {
                    alpha,
                    f0,
                    f90: 1.0,
                    albedo: Albedo::of(&table),
                }),
            };
            let rgb = reflected_rgb(&b, toward(cos_o), 800);
            for c in 0..3 {
                let grey = reflected(
                    &bsdf(base, Some((alpha, f0[c], &table))),
                    toward(cos_o),
                    800,
                );
                assert!(
                    (rgb[c] - grey).abs() < 1e-6,
                    "channel {c}: {} against {grey}",
                    rgb[c]
                );
            }
            if base == 1.0 {
                assert!((rgb - DVec3::ONE).abs().max_element() < 0.015, "{rgb}");
            } else {
                assert!(rgb.x < rgb.y && rgb.y < rgb.z, "{rgb}");
            }
        }
    }

    /// A coat weakened by `KHR_materials_specular` (reflectance `f90 = s` at grazing
    /// incidence, `s * a` at normal incidence) reflects `s` times what the full coat of
    /// reflectance `a` does, as the grid integrates it; a white base under it still takes all
    /// the rest of the light; and a coat of strength 0 leaves a bare Lambertian, to the bit.
    #[test]
    fn a_weakened_coat_reflects_its_share_and_the_base_the_rest() {
        let alpha = 0.5f32;
        let table = CoatAlbedo::new(alpha);
        let weak = |base: f32, f0: f32, f90: f32| Bsdf {
            n: Vec3::Z,
            albedo: Vec3::splat(base),
            coat: Some(Coat {
                alpha,
                f0: Vec3::splat(f0),
                f90,
                albedo: Albedo::of(&table),
            }),
        };
        for (s, a) in [(0.5f32, 0.04f32), (0.2, 0.6)] {
            for cos_o in [0.95f32, 0.5, 0.15] {
                let coat = reflected(&weak(0.0, s * a, s), toward(cos_o), 800);
                let full = reflected(&weak(0.0, a, 1.0), toward(cos_o), 800);
                let e = s as f64 * table.at(cos_o, Vec3::splat(a), 1.0).x as f64;
                assert!(
                    (coat - e).abs() < 0.01 * s as f64,
                    "s {s}: {coat} against {e}"
                );
                assert!(
                    (coat - s as f64 * full).abs() < 1e-5,
                    "s {s}: {coat}, {full}"
                );
                let white = reflected(&weak(1.0, s * a, s), toward(cos_o), 800);
                assert!((white - 1.0).abs() < 0.015, "s {s}, cos_o {cos_o}: {white}");
            }
        }
        let (bare, none) = (bsdf(0.7, None), weak(0.7, 0.0, 0.0));
        for (wo, wi) in [(toward(0.9), toward(0.4)), (toward(0.2), Vec3::Z)] {
            assert_eq!(none.eval(wo, wi), bare.eval(wo, wi));
        }
    }

    /// Between the grid's roughnesses, the interpolated albedo is the albedo integrated for
    /// that roughness, to 0.5 % of the light; at a grid roughness it is that table's.
    #[test]
    fn the_roughness_grid_interpolates_the_albedo_between_its_tables() {
        let grid = CoatAlbedos::new();
        let mut worst = 0.0f32;
        for k in 0..ALBEDO_ROUGHNESSES - 1 {
            let r = 0.5 * (CoatAlbedos::roughness(k) + CoatAlbedos::roughness(k + 1));
            let exact = CoatAlbedo::new(r * r);
            let between = grid.at(r * r);
            for f0 in [0.04f32, 1.0] {
                let f0 = Vec3::splat(f0);
                for mu in [0.05f32, 0.3, 0.7, 1.0] {
                    worst = worst.max((between.at(mu, f0, 1.0) - exact.at(mu, f0, 1.0)).x.abs());
                }
                worst = worst.max((between.average(f0, 1.0) - exact.average(f0, 1.0)).x.abs());
            }
        }
        assert!(worst < 0.005, "worst difference {worst}");
        let on = CoatAlbedos::roughness(7);
        assert_eq!(grid.at(on * on).lo, &CoatAlbedo::new(on * on));
        // Clamped at both ends.
        assert_eq!(grid.at(0.0).t, 0.0);
        assert_eq!(grid.at(2.0).t, 1.0);
        // A white surface with an interpolated coat reflects all the light, as with its own.
        let r = 0.5 * (CoatAlbedos::roughness(10) + CoatAlbedos::roughness(11));
        for cos_o in [1.0f32, 0.3] {
            let b = Bsdf {
                n: Vec3::Z,
                albedo: Vec3::ONE,
                coat: Some(Coat {
                    alpha: r * r,
                    f0: Vec3::splat(0.04),
                    f90: 1.0,
                    albedo: grid.at(r * r),
                }),
            };
            let white = reflected(&b, toward(cos_o), 800);
            assert!((white - 1.0).abs() < 0.015, "cos_o {cos_o}: {white}");
        }
    }

    /// Reciprocity: swapping the two directions leaves the value unchanged.
    #[test]
    fn the_coated_bsdf_is_reciprocal() {
        let table = CoatAlbedo::new(0.2);
        let b = bsdf(0.8, Some((0.2, 0.04, &table)));
        let mut rng = Rng::new(0, 0, 0, 0);
        for _ in 0..200 {
            let a = cosine_sample(Vec3::Z, rng.next_f32(), rng.next_f32());
            let c = cosine_sample(Vec3::Z, rng.next_f32(), rng.next_f32());
            let (ac, ca) = (b.eval(a, c).x, b.eval(c, a).x);
            assert!((ac - ca).abs() <= 1e-5 * ac.abs().max(1.0), "{ac} {ca}");
        }
    }

    /// Known values. At alpha = 1 the GGX distribution is uniform (D = 1 / pi) and
    /// G1(c) = 2c / (1 + c), so the lobe with F = 1 is 1 / (pi (1 + cos_i) (1 + cos_o)) and
    /// reflects E(mu) = 2 (1 - ln 2) / (1 + mu), on average 4 (1 - ln 2)^2. A smooth coat with
    /// f0 = 1 reflects nearly all the light at normal incidence, and there Schlick's
    /// fifth-power part vanishes (cos_h = 1).
    #[test]
    fn coat_albedo_known_values() {
        let rough = CoatAlbedo::new(1.0);
        let k = 2.0 * (1.0 - std::f32::consts::LN_2);
        for mu in [0.0f32, 0.1, 0.37, 0.5, 0.8, 1.0] {
            let e = rough.at(mu, Vec3::ONE, 1.0).x;
            assert!(
                (e - k / (1.0 + mu)).abs() < 2.5e-3,
                "mu {mu}: {e}, {}",
                k / (1.0 + mu)
            );
        }
        let average = rough.average(Vec3::ONE, 1.0).x;
        assert!((average - k * k).abs() < 2e-3, "{average}");
        let smooth = CoatAlbedo::new(0.05);
        let e = smooth.at(1.0, Vec3::new(1.0, 0.0, 0.5), 1.0);
        assert!(e.x > 0.999 && e.y < 1e-4 && (e.z - 0.5).abs() < 1e-3, "{e}");
    }
}
