//! Photometric calibration from flat fields: each camera's response curve, vignetting,
//! exposure and white balance ([`hemicam_core::photometric`]).
//!
//! HEM's cells do not overlap, so the usual way — Hugin's photometric optimiser and
//! OpenCV's exposure compensators match the overlaps of neighbouring images — has
//! nothing to work with. A flat field does: a uniform light (a light box, an overcast
//! sky, `builtin:uniform`) of known radiance L in every direction, recorded by every
//! camera, deep inside its cell (past the mixing bands, so the light is only that of
//! its own mirror face: ρL, or L for the centre camera).
//!
//! - **Response** (when an exposure series is given: the same flat at several known
//!   relative exposures): Debevec and Malik's method (SIGGRAPH 1997). With g = ln f⁻¹,
//!   every sample (a block of pixels in one channel, irradiance E) at exposure t gives
//!   g(Z) = ln E + ln t; the 256 values of g and every ln E are the least-squares
//!   solution with a smoothness term on g'' (hat-weighted: codes near 0 and 255 say
//!   little). Block means are fractional codes, interpolated between g's entries. The
//!   result is written as an inverse table normalised to 1 at code 255.
//! - **Vignetting, exposure and white balance**: the linearised flats divided by their
//!   exposure t and by the known ρL, per block at radius r² of the block's centre, are
//!   a_c·cos⁴·(1 + v₁r² + v₂r⁴): a linear least-squares fit of the polynomial per
//!   channel (v₃ stays 0: a cell spans too small a range of radii to fix a third term); exposure × white balance of channel c is its constant term (written
//!   as exposure = green's, white balance relative to it), the shape is the channels'
//!   mean.

use hemicam_core::image::Image;
use hemicam_core::photometric::{Photometric, Response, Vignetting};
use hemicam_core::rig::{CameraRole, Rig};
use nalgebra::{DMatrix, DVector};

use crate::CalibError;

/// One flat-field frame of a camera: 8-bit codes, and the exposure it was taken at
/// relative to the reference flat (1 for the reference itself).
#[derive(Clone, Copy, Debug)]
pub struct Flat<'a> {
    /// Relative exposure (shutter time ratio), > 0.
    pub exposure: f64,
    /// The frame.
    pub frame: &'a Image<[u8; 3]>,
}

/// How to calibrate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhotometricSettings {
    /// Radiance of the flat field at the reference exposure (linear, in the units where
    /// 1 is a camera's full scale at exposure 1).
    pub radiance: f64,
    /// Side of the square blocks averaged into one sample (px).
    pub block: u32,
    /// Pixels nearer than this to the edge of the camera's cell are not used; `None`:
    /// the defocus blur of the mirror edges at the camera's aperture, plus 3 px.
    pub margin_px: Option<f64>,
    /// Weight of the smoothness term of the response fit.
    pub smoothness: f64,
}

impl Default for PhotometricSettings {
    fn default() -> Self {
        PhotometricSettings {
            radiance: 0.5,
            block: 8,
            margin_px: None,
            smoothness: 1.0,
        }
    }
}

/// One camera's result.
#[derive(Clone, Debug)]
pub struct CameraPhotometric {
    /// The fitted model.
    pub model: Photometric,
    /// Blocks used.
    pub blocks: usize,
    /// RMS relative residual of the vignetting fit (%).
    pub rms_percent: f64,
    /// Whether the response was measured (an exposure series) or kept from the rig.
    pub response_measured: bool,
    /// The margin used (px).
    pub margin_px: f64,
}

/// The margin that keeps the samples out of the mixing bands: the radius of the blur
/// disc of a mirror edge (about one apothem from the lens) at the camera's aperture.
pub fn default_margin(rig: &Rig, index: usize) -> f64 {
    let cam = &rig.cameras[index];
    let d = rig.prism.apothem_mm.max(1.0);
    let blur = cam.intrinsics.fx * cam.lens.aperture_mm * (1.0 / d - 1.0 / cam.lens.focus_mm).abs();
    0.5 * blur + 3.0
}

/// The pixels of camera `index` that see its own cell with `margin` px to spare on
/// every side (and inside the image by as much).
pub fn interior_mask(rig: &Rig, index: usize, margin: f64) -> Vec<bool> {
    let k = rig.cameras[index].intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    let sees: Vec<bool> = (0..w * h)
        .map(|p| {
            rig.pixel_dir(index, (p % w) as f64, (p / w) as f64)
                .is_some_and(|d| rig.sees(index, &d))
        })
        .collect();
    // Eroded by a disc of radius `margin`, sampled on its rim (the cells are convex
    // and far larger than the margin, so the rim decides).
    let offsets: Vec<(i64, i64)> = (0..24)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / 24.0;
            (
                (margin * a.cos()).round() as i64,
                (margin * a.sin()).round() as i64,
            )
        })
        .collect();
    (0..w * h)
        .map(|p| {
            let (x, y) = (p % w, p / w);
            sees[p as usize]
                && offsets.iter().all(|&(dx, dy)| {
                    let (u, v) = (x + dx, y + dy);
                    u >= 0 && v >= 0 && u < w && v < h && sees[(v * w + u) as usize]
                })
        })
        .collect()
}

/// Block means of the codes of every flat: per block, its centre and, per flat, the
/// mean code per channel (`None` where any pixel of the block is clipped at 0 or 255 in
/// that channel).
struct Blocks {
    centres: Vec<(f64, f64)>,
    /// [block][flat][channel].
    codes: Vec<Vec<[Option<f64>; 3]>>,
}

fn blocks(mask: &[bool], width: u32, height: u32, flats: &[Flat], side: u32) -> Blocks {
    let (mut centres, mut codes) = (Vec::new(), Vec::new());
    let side = side.max(1);
    for by in 0..height / side {
        for bx in 0..width / side {
            let pixels: Vec<usize> = (0..side * side)
                .map(|i| ((by * side + i / side) * width + bx * side + i % side) as usize)
                .collect();
            if !pixels.iter().all(|&p| mask[p]) {
                continue;
            }
            centres.push((
                bx as f64 * side as f64 + 0.5 * (side - 1) as f64,
                by as f64 * side as f64 + 0.5 * (side - 1) as f64,
            ));
            codes.push(
                flats
                    .iter()
                    .map(|f| {
                        std::array::from_fn(|c| {
                            let mut sum = 0.0;
                            for &p in &pixels {
                                let v = f.frame.data[p][c];
                                if v == 0 || v == 255 {
                                    return None;
                                }
                                sum += v as f64;
                            }
                            Some(sum / pixels.len() as f64)
                        })
                    })
                    .collect(),
            );
        }
    }
    Blocks { centres, codes }
}

/// Debevec and Malik's weight of a code: a hat, 0 at the ends.
fn hat(z: f64) -> f64 {
    (z.min(255.0 - z) / 127.5).max(0.0)
}

/// The inverse response (256 values, 1 at code 255, increasing) from samples: per
/// sample, (ln t, code) of every exposure at which it is not clipped.
pub fn fit_response(samples: &[Vec<(f64, f64)>], smoothness: f64) -> Result<Vec<f64>, CalibError> {
    let used: Vec<&Vec<(f64, f64)>> = samples.iter().filter(|s| s.len() >= 2).collect();
    if used.len() < 8 {
        return Err(CalibError::IllConditioned(format!(
            "the exposure series gives {} samples seen at two or more exposures, at least 8 are needed",
            used.len()
        )));
    }
    let n = 256 + used.len();
    let mut ata = DMatrix::<f64>::zeros(n, n);
    let mut atb = DVector::<f64>::zeros(n);
    // Accumulates w·(Σ a_k x_k − b)².
    let mut add = |terms: &[(usize, f64)], b: f64, w: f64| {
        for &(i, ai) in terms {
            for &(j, aj) in terms {
                ata[(i, j)] += w * ai * aj;
            }
            atb[i] += w * ai * b;
        }
    };
    let mut rows = 0usize;
    let mut covered = [false; 256];
    for (s, obs) in used.iter().enumerate() {
        for &(ln_t, z) in obs.iter() {
            let w = hat(z);
            if w <= 0.0 {
                continue;
            }
            let z0 = (z.floor() as usize).min(254);
            let f = z - z0 as f64;
            covered[z0] = true;
            covered[z0 + 1] = true;
            add(&[(z0, 1.0 - f), (z0 + 1, f), (256 + s, -1.0)], ln_t, w * w);
            rows += 1;
        }
    }
    let lambda = smoothness * smoothness * (rows as f64 / 256.0).max(1.0);
    for z in 1..255 {
        add(&[(z - 1, 1.0), (z, -2.0), (z + 1, 1.0)], 0.0, lambda);
    }
    // g(128) = 0 fixes the scale (renormalised at the end).
    add(&[(128, 1.0)], 0.0, 1e3 * lambda);
    if covered.iter().filter(|&&c| c).count() < 32 {
        return Err(CalibError::IllConditioned(
            "the exposure series covers fewer than 32 codes: take flats over a wider range of exposures".into(),
        ));
    }
    let g = ata
        .cholesky()
        .map(|c| c.solve(&atb))
        .ok_or_else(|| CalibError::IllConditioned("the response fit is singular".into()))?;
    let mut h: Vec<f64> = (0..256).map(|z| g[z].exp()).collect();
    for z in 1..256 {
        h[z] = h[z].max(h[z - 1] * (1.0 + 1e-6));
    }
    let top = h[255];
    let mut h: Vec<f64> = h.iter().map(|v| v / top).collect();
    h[0] = 0.0;
    h[255] = 1.0;
    Ok(h)
}

/// Calibrates camera `index` from its flats (one of them the reference at exposure 1;
/// the others, if any, an exposure series that measures the response; without them the
/// rig's response is kept).
pub fn calibrate_camera(
    rig: &Rig,
    index: usize,
    flats: &[Flat],
    s: &PhotometricSettings,
) -> Result<CameraPhotometric, CalibError> {
    let cam = &rig.cameras[index];
    let k = cam.intrinsics;
    if !(s.radiance.is_finite() && s.radiance > 0.0) {
        return Err(CalibError::Board(format!(
            "the flat-field radiance must be positive, got {}",
            s.radiance
        )));
    }
    for f in flats {
        if (f.frame.width, f.frame.height) != (k.width, k.height) {
            return Err(CalibError::Board(format!(
                "{}: a flat is {}×{}, the camera {}×{}",
                cam.name, f.frame.width, f.frame.height, k.width, k.height
            )));
        }
        if !(f.exposure.is_finite() && f.exposure > 0.0) {
            return Err(CalibError::Board(format!(
                "{}: exposure {} of a flat must be positive",
                cam.name, f.exposure
            )));
        }
    }
    if !flats.iter().any(|f| (f.exposure - 1.0).abs() < 1e-9) {
        return Err(CalibError::Board(format!(
            "{}: no reference flat (exposure 1)",
            cam.name
        )));
    }
    let margin = s.margin_px.unwrap_or_else(|| default_margin(rig, index));
    let mask = interior_mask(rig, index, margin);
    let b = blocks(&mask, k.width, k.height, flats, s.block);
    if b.centres.len() < 16 {
        return Err(CalibError::IllConditioned(format!(
            "{}: only {} blocks of {} px lie {margin:.0} px inside the cell, at least 16 are needed",
            cam.name,
            b.centres.len(),
            s.block
        )));
    }
    let series = flats.len() > 1;
    let response = if series {
        // At most ~100 blocks, spread over the cell, × 3 channels.
        let step = (b.centres.len() / 100).max(1);
        let samples: Vec<Vec<(f64, f64)>> = (0..b.centres.len())
            .step_by(step)
            .flat_map(|bi| {
                let codes = &b.codes[bi];
                (0..3).map(move |c| {
                    flats
                        .iter()
                        .zip(codes)
                        .filter_map(|(f, z)| z[c].map(|z| (f.exposure.ln(), z)))
                        .collect()
                })
            })
            .collect();
        Response::Table(fit_response(&samples, s.smoothness).map_err(|e| match e {
            CalibError::IllConditioned(m) => {
                CalibError::IllConditioned(format!("{}: {m}", cam.name))
            }
            other => other,
        })?)
    } else {
        cam.photometric.response.clone()
    };
    let decode = |z: f64| response.decode(z / 255.0);
    let level = s.radiance
        * match cam.role {
            CameraRole::Side { .. } => rig.prism.reflectance,
            CameraRole::Centre => 1.0,
        };
    // Per block: r², and per channel the hat-weighted mean of f⁻¹(Z) / t over the flats.
    let mut rows: Vec<(f64, [Option<f64>; 3])> = Vec::new();
    for (bi, &(x, y)) in b.centres.iter().enumerate() {
        let r2 = k.r2_at(x, y);
        let cos4 = Vignetting::COS4.factor(r2);
        let y: [Option<f64>; 3] = std::array::from_fn(|c| {
            let (mut sw, mut sy) = (0.0, 0.0);
            for (f, z) in flats.iter().zip(&b.codes[bi]) {
                if let Some(z) = z[c] {
                    // Without a measured response only the reference counts.
                    if !series && (f.exposure - 1.0).abs() > 1e-9 {
                        continue;
                    }
                    let w = hat(z).max(1e-3);
                    sw += w;
                    sy += w * decode(z) / f.exposure;
                }
            }
            (sw > 0.0).then(|| sy / sw / (level * cos4))
        });
        rows.push((r2, y));
    }
    // Degree 2 in r² (v₃ = 0): a third term overfits the radii a cell spans and
    // extrapolates badly to its corners.
    const TERMS: usize = 3;
    let mut coeffs = [[0.0f64; 4]; 3];
    let mut rms = 0.0;
    let mut count = 0usize;
    for c in 0..3 {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|(r2, y)| y[c].map(|v| (*r2, v)))
            .collect();
        if pts.len() < 16 {
            return Err(CalibError::IllConditioned(format!(
                "{}: channel {c} is clipped (at code 0 or 255) in all but {} blocks: expose the reference flat to read mid-grey",
                cam.name,
                pts.len()
            )));
        }
        let a = DMatrix::from_fn(pts.len(), TERMS, |i, j| pts[i].0.powi(j as i32));
        let yv = DVector::from_iterator(pts.len(), pts.iter().map(|p| p.1));
        let sol = (a.transpose() * &a)
            .cholesky()
            .map(|ch| ch.solve(&(a.transpose() * &yv)))
            .ok_or_else(|| {
                CalibError::IllConditioned(format!(
                    "{}: the blocks span too small a range of radii to fit the vignetting",
                    cam.name
                ))
            })?;
        coeffs[c][..TERMS].copy_from_slice(sol.as_slice());
        let fit = &a * &sol;
        for (f, y) in fit.iter().zip(yv.iter()) {
            rms += ((y - f) / f).powi(2);
            count += 1;
        }
    }
    let gains: [f64; 3] = std::array::from_fn(|c| coeffs[c][0]);
    if gains.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
        return Err(CalibError::IllConditioned(format!(
            "{}: the flats give no positive level (is the light on?)",
            cam.name
        )));
    }
    let poly: [f64; 3] =
        std::array::from_fn(|j| (0..3).map(|c| coeffs[c][j + 1] / coeffs[c][0]).sum::<f64>() / 3.0);
    let exposure = gains[1];
    let model = Photometric {
        response,
        exposure,
        white_balance: gains.map(|g| g / exposure),
        vignetting: Vignetting { cos4: true, poly },
    };
    model.check(k.corner_r2()).map_err(|(field, why)| {
        CalibError::IllConditioned(format!("{}: the fitted {field} {why}", cam.name))
    })?;
    Ok(CameraPhotometric {
        model,
        blocks: b.centres.len(),
        rms_percent: 100.0 * (rms / count.max(1) as f64).sqrt(),
        response_measured: series,
        margin_px: margin,
    })
}

/// Every camera of `rig` from flats that all its cameras took together: `shots` holds,
/// per exposure (one of them the reference, 1), one frame per camera in camera order.
pub fn calibrate_cameras(
    rig: &Rig,
    shots: &[(f64, Vec<Image<[u8; 3]>>)],
    s: &PhotometricSettings,
) -> Result<Vec<CameraPhotometric>, CalibError> {
    let n = rig.cameras.len();
    if let Some((t, f)) = shots.iter().find(|(_, f)| f.len() != n) {
        return Err(CalibError::Board(format!(
            "the flats at exposure {t} have {} frames, the rig {n} cameras",
            f.len()
        )));
    }
    (0..n)
        .map(|k| {
            let flats: Vec<Flat> = shots
                .iter()
                .map(|(t, f)| Flat {
                    exposure: *t,
                    frame: &f[k],
                })
                .collect();
            calibrate_camera(rig, k, &flats, s)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn debevec_recovers_a_gamma_curve() {
        // Samples of irradiances spread over two decades at eight exposures, coded with
        // gamma 2.2 and rounded to codes, as block means would be.
        let gamma = Response::Gamma(2.2);
        let samples: Vec<Vec<(f64, f64)>> = (0..60)
            .map(|i| {
                let e = 0.01 * 100f64.powf(i as f64 / 59.0);
                (0..8)
                    .filter_map(|j| {
                        let t = 2f64.powi(j - 4);
                        let z = gamma.encode(e * t) * 255.0;
                        (z > 1.0 && z < 254.0).then_some((t.ln(), z))
                    })
                    .collect()
            })
            .collect();
        let h = fit_response(&samples, 1.0).unwrap();
        Response::Table(h.clone()).check().unwrap();
        for z in [20usize, 50, 100, 150, 200, 240] {
            let want = (z as f64 / 255.0).powf(2.2);
            assert!(
                (h[z] / want - 1.0).abs() < 0.02,
                "code {z}: {} vs {want}",
                h[z]
            );
        }
    }
}
