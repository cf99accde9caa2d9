//! Mixing-ratio maps from controlled illumination (paper §5, optics §6).
//!
//! With light that reaches the sensor only via the camera's own mirror face, a pixel
//! records A = D + ρL·α (D the dark frame); with light that reaches it only not via the
//! face, B = D + L·(1 − α − m), where m is the part of the aperture that sees the matte
//! body (below a face's bottom edge, the rim). The levels ρL and L are read off the
//! images themselves, where α = 1 (deep inside the face) and α = 0 (far outside it). Where
//! the two frames account for the whole aperture (a + b ≈ 1) their ratio a / (a + b)
//! cancels any per-pixel gain; elsewhere (at the rim) α = a.

use hemicam_core::image::{Image, Rgb};

use crate::CalibError;

fn luma(c: Rgb) -> f64 {
    0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64
}

/// The level of the brightest large region of an image: the median of the values
/// above 80 % of the 99th percentile.
fn plateau(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let p99 = v[((v.len() - 1) as f64 * 0.99) as usize];
    let top: Vec<f64> = v.into_iter().filter(|&x| x >= 0.8 * p99).collect();
    top[top.len() / 2]
}

/// The estimated map and the levels it used.
#[derive(Clone, Debug)]
pub struct MixingMap {
    /// α per pixel, 0…1.
    pub alpha: Image<f32>,
    /// ρL: the mirror-lit level where α = 1 (above the dark frame).
    pub mirror_level: f64,
    /// L: the direct-lit level where α = 0, if the direct-lit frame has light.
    pub direct_level: Option<f64>,
    /// β per pixel, 0…1: the part of the aperture that sees past the mirror to the
    /// scene (B / L), if the direct-lit frame has light. The rest, 1 − α − β, sees the
    /// matte body. The unmixing of stitcher's `unmix` method predicts that
    /// light from the cells that record its direction.
    pub direct: Option<Image<f32>>,
}

/// Estimates α from a mirror-lit frame, an optional direct-lit frame and an optional
/// dark frame (all linear, the same size).
pub fn estimate_alpha(
    mirror_lit: &Image<Rgb>,
    direct_lit: Option<&Image<Rgb>>,
    dark: Option<&Image<Rgb>>,
) -> Result<MixingMap, CalibError> {
    let (w, h) = (mirror_lit.width, mirror_lit.height);
    for (name, img) in [("direct-lit", direct_lit), ("dark", dark)] {
        if let Some(i) = img {
            if (i.width, i.height) != (w, h) {
                return Err(CalibError::Board(format!(
                    "the {name} frame is {}×{}, the mirror-lit frame {w}×{h}",
                    i.width, i.height
                )));
            }
        }
    }
    let d: Vec<f64> = match dark {
        Some(img) => img.data.iter().map(|&c| luma(c)).collect(),
        None => vec![0.0; (w * h) as usize],
    };
    let a: Vec<f64> = mirror_lit
        .data
        .iter()
        .zip(&d)
        .map(|(&c, d)| luma(c) - d)
        .collect();
    let mirror_level = plateau(&a);
    if mirror_level <= 0.0 {
        return Err(CalibError::IllConditioned(
            "the mirror-lit frame has no light above the dark frame".into(),
        ));
    }
    let b: Option<Vec<f64>> =
        direct_lit.map(|img| img.data.iter().zip(&d).map(|(&c, d)| luma(c) - d).collect());
    // A direct-lit frame without a lit region (the centre camera's, whose cell has no
    // "outside") carries no information: use the mirror-lit frame alone.
    let direct_level = b
        .as_ref()
        .map(|b| plateau(b))
        .filter(|&l| l > 0.05 * mirror_level);
    let alpha = a
        .iter()
        .enumerate()
        .map(|(i, &ai)| {
            let an = ai / mirror_level;
            let value = match (&b, direct_level) {
                (Some(b), Some(level)) => {
                    let bn = b[i] / level;
                    if an + bn > 0.9 && an + bn < 1.2 {
                        an / (an + bn)
                    } else {
                        an
                    }
                }
                _ => an,
            };
            value.clamp(0.0, 1.0) as f32
        })
        .collect();
    let direct = match (&b, direct_level) {
        (Some(b), Some(level)) => Some(Image {
            width: w,
            height: h,
            data: b
                .iter()
                .map(|&v| (v / level).clamp(0.0, 1.0) as f32)
                .collect(),
        }),
        _ => None,
    };
    Ok(MixingMap {
        alpha: Image {
            width: w,
            height: h,
            data: alpha,
        },
        mirror_level,
        direct_level,
        direct,
    })
}
