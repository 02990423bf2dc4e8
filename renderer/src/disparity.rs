//! Disparity maps on disk and in ODS terms: PFM (the Middlebury convention), EXR, a
//! colour-mapped PNG to look at, and the inverse of spec 4.3 (ODS disparity to depth).

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::{ExrChannel, write_exr, write_png_srgb};
use crate::panorama::Panorama;
use crate::plugin::DisparityMap;

/// Writes a disparity map as a single-channel PFM (Middlebury: +inf where invalid).
pub fn write_pfm(path: &Path, map: &DisparityMap) -> Result<()> {
    crate::pfm::write(
        path,
        &crate::pfm::Pfm {
            width: map.width,
            height: map.height,
            channels: 1,
            data: map.disparity.clone(),
        },
    )
}

/// Reads a single-channel PFM as a disparity map.
pub fn read_pfm(path: &Path) -> Result<DisparityMap> {
    let p = crate::pfm::read(path)?;
    if p.channels != 1 {
        return Err(Error::parse(
            path,
            "expected a single-channel (Pf) disparity map, found three channels (PF)",
        ));
    }
    Ok(DisparityMap {
        width: p.width,
        height: p.height,
        disparity: p.data,
    })
}

/// Writes the map as a one-channel EXR (`disparity`, +inf where invalid).
pub fn write_exr_map(path: &Path, map: &DisparityMap) -> Result<()> {
    write_exr(
        path,
        map.width,
        map.height,
        vec![ExrChannel::f32("disparity", &map.disparity)],
    )
}

/// A perceptual-ish colour ramp from dark blue (0) through cyan, green and yellow to red (1).
fn ramp(t: f32) -> [f32; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.05, 0.03, 0.35],
        [0.0, 0.6, 0.9],
        [0.2, 0.85, 0.2],
        [1.0, 0.85, 0.0],
        [0.85, 0.05, 0.05],
    ];
    let x = t.clamp(0.0, 1.0) * 4.0;
    let i = (x.floor() as usize).min(3);
    let f = x - i as f32;
    [0, 1, 2].map(|c| STOPS[i][c] + (STOPS[i + 1][c] - STOPS[i][c]) * f)
}

/// Writes a colour-mapped PNG: `lo` maps to dark blue, `hi` to red, invalid pixels black.
/// The ramp is applied in display space (the values are written as sRGB).
pub fn write_color_png(path: &Path, map: &DisparityMap, lo: f32, hi: f32) -> Result<()> {
    let span = (hi - lo).max(1e-6);
    let rgb: Vec<[f32; 3]> = map
        .disparity
        .iter()
        .map(|&d| {
            if d.is_finite() {
                ramp((d - lo) / span).map(crate::io::srgb_to_linear)
            } else {
                [0.0; 3]
            }
        })
        .collect();
    write_png_srgb(path, map.width, map.height, &rgb)
}

/// Depth (metres along the ray from its origin) of an ODS disparity `d` pixels at elevation
/// `phi`: the inverse of spec 4.3, `t = (k r / tan(d pi / W) - k delta) / sin(phi)`. `None` where
/// k = 0 (no stereo), the disparity is not positive and finite, or the result is not positive.
pub fn ods_depth(panorama: &Panorama, phi: f64, d: f64) -> Option<f64> {
    let k = panorama.k(phi);
    if k == 0.0 || !(d > 0.0 && d.is_finite()) || panorama.r() == 0.0 {
        return None;
    }
    let a = d * std::f64::consts::PI / panorama.width() as f64;
    if a >= std::f64::consts::FRAC_PI_2 {
        return None;
    }
    let t = (k * panorama.r() / a.tan() - k * panorama.delta()) / phi.sin();
    (t > 0.0 && t.is_finite()).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metadata::Coverage;
    use crate::panorama::PanoramaKind;

    #[test]
    fn pfm_round_trips_with_rows_flipped_on_disk() {
        let dir = crate::scratch::ScratchDir::new("disparity-pfm");
        let map = DisparityMap {
            width: 3,
            height: 2,
            disparity: vec![1.0, 2.0, 3.0, 4.5, f32::INFINITY, -0.0],
        };
        let p = dir.join("d.pfm");
        write_pfm(&p, &map).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert!(bytes.starts_with(b"Pf\n3 2\n-1.0\n"));
        // The first row on disk is the image's bottom row.
        let first = f32::from_le_bytes(bytes[12..16].try_into().unwrap());
        assert_eq!(first, 4.5);
        let back = read_pfm(&p).unwrap();
        assert_eq!(back.width, 3);
        assert_eq!(back.disparity[..4], map.disparity[..4]);
        assert_eq!(back.disparity[4], f32::INFINITY);
    }

    #[test]
    fn ods_depth_inverts_the_disparity_formula() {
        let cov = Coverage {
            missing_bottom: 20.0,
            missing_top: 20.0,
            missing_bottom_depth: 40.0,
            missing_top_depth: 40.0,
            mono_top: 10.0,
            mono_bottom: 10.0,
            partial_stereo_top: 15.0,
            partial_stereo_bottom: 15.0,
        };
        let pano = Panorama::new(PanoramaKind::Ods, 2048, 0.064, 0.136, &cov).unwrap();
        for phi_deg in [40.0f64, 60.0, 90.0, 130.0] {
            let phi = phi_deg.to_radians();
            for t in [0.3, 1.0, 7.5, 40.0] {
                let d = pano.disparity(phi, t);
                let back = ods_depth(&pano, phi, d).unwrap();
                assert!(
                    (back - t).abs() < 1e-9 * t.max(1.0),
                    "phi {phi_deg} t {t}: {back}"
                );
            }
        }
        assert!(ods_depth(&pano, 10f64.to_radians(), 3.0).is_none());
        assert!(ods_depth(&pano, 1.5, f64::INFINITY).is_none());
    }
}
