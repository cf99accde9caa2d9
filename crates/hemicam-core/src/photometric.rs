//! The photometric model of a camera: which 8-bit code its sensor records for the
//! radiance that reaches it (docs/rig-format.md, "The photometric model").
//!
//! A pixel at undistorted normalised position (x, y), r² = x² + y², records in
//! channel c
//!
//! ```text
//! code_c = 255 · f(E_c · exposure · wb_c · V(r²))      V(r²) = N(r²) · (1 + v₁r² + v₂r⁴ + v₃r⁶)
//! ```
//!
//! where E_c is the radiance arriving at the lens (after the mirror, for a side camera),
//! f the response curve (clamped to 0…1), and N(r²) = 1 / (1 + r²)² the natural cos⁴
//! fall-off of a lens, if the model has it. The ideal camera — sRGB response, exposure 1,
//! white balance 1, no vignetting — is what every stitched panorama is expressed in
//! ([`Photometric::is_identity`]). Hugin models the same four effects (its EMoR response,
//! radial vignetting polynomial, exposure value and white-balance factors); the radial
//! polynomial here is Hugin's and Adobe's in r² of the normalised image plane.

use crate::image::{linear_from_srgb, srgb_from_linear};
use crate::rig::Camera;

/// Number of basis functions of [`Response::Curve`].
pub const CURVE_TERMS: usize = 3;

/// How a camera turns linear exposure (0…1 full scale) into its output code (0…1).
#[derive(Clone, Debug, PartialEq)]
pub enum Response {
    /// code = x.
    Linear,
    /// The sRGB curve (IEC 61966-2-1), what most cameras approximate.
    Srgb,
    /// code = x^(1/γ).
    Gamma(f64),
    /// An EMoR-style curve: the sRGB curve plus a weighted sum of fixed smooth basis
    /// functions that vanish at 0 and 1, h_k(x) = sin(kπx) / (kπ), k = 1…3, as EMoR
    /// perturbs its mean curve with principal components. Must be increasing.
    Curve([f64; CURVE_TERMS]),
    /// A measured inverse response: the linear value of each code 0…255 (increasing,
    /// code 255 at 1), as `calibrate photometric` writes it from an exposure series.
    Table(Vec<f64>),
}

/// The command line's names of a response: `srgb`, `linear`, `gamma:G` or
/// `curve:C1,C2,C3` (checked); the error says what was wrong.
impl std::str::FromStr for Response {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let r = match s.split_once(':') {
            None if s == "srgb" => Response::Srgb,
            None if s == "linear" => Response::Linear,
            Some(("gamma", g)) => Response::Gamma(
                g.trim()
                    .parse()
                    .map_err(|_| format!("{g:?} is not a number"))?,
            ),
            Some(("curve", c)) => {
                let v: Vec<f64> = c
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| "the coefficients must be numbers".to_string())?;
                let n = v.len();
                Response::Curve(
                    v.try_into()
                        .map_err(|_| format!("a curve has {CURVE_TERMS} coefficients, got {n}"))?,
                )
            }
            _ => return Err("expected srgb, linear, gamma:G or curve:C1,C2,C3".into()),
        };
        r.check()?;
        Ok(r)
    }
}

impl Response {
    /// Output code (0…1) of a linear value, clamped to 0…1 first.
    pub fn encode(&self, x: f64) -> f64 {
        let x = x.clamp(0.0, 1.0);
        match self {
            Response::Linear => x,
            Response::Srgb => srgb_from_linear(x as f32) as f64,
            Response::Gamma(g) => x.powf(1.0 / g),
            Response::Curve(c) => curve(c, x),
            Response::Table(t) => {
                // The inverse of the piecewise-linear table.
                let i = t.partition_point(|&v| v < x).clamp(1, t.len() - 1);
                let (a, b) = (t[i - 1], t[i]);
                let f = if b > a { (x - a) / (b - a) } else { 0.0 };
                ((i - 1) as f64 + f.clamp(0.0, 1.0)) / (t.len() - 1) as f64
            }
        }
    }

    /// Linear value of an output code (0…1).
    pub fn decode(&self, v: f64) -> f64 {
        let v = v.clamp(0.0, 1.0);
        match self {
            Response::Linear => v,
            Response::Srgb => linear_from_srgb(v as f32) as f64,
            Response::Gamma(g) => v.powf(*g),
            Response::Curve(c) => {
                // Increasing (checked by validation): bisection.
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..50 {
                    let m = 0.5 * (lo + hi);
                    if curve(c, m) < v {
                        lo = m;
                    } else {
                        hi = m;
                    }
                }
                0.5 * (lo + hi)
            }
            Response::Table(t) => {
                let p = v * (t.len() - 1) as f64;
                let i = (p.floor() as usize).min(t.len() - 2);
                let f = p - i as f64;
                t[i] + (t[i + 1] - t[i]) * f
            }
        }
    }

    /// The linear value of every 8-bit code.
    pub fn decode8_table(&self) -> [f64; 256] {
        std::array::from_fn(|i| self.decode(i as f64 / 255.0))
    }

    /// Output code 0…255 of a linear value (rounded).
    pub fn encode8(&self, x: f64) -> u8 {
        match self {
            // The one sRGB encoder of the whole code base, bit for bit.
            Response::Srgb => crate::image::srgb8_from_linear(x as f32),
            _ => (self.encode(x) * 255.0 + 0.5) as u8,
        }
    }

    /// Why this response cannot be used, if it cannot: a non-positive or non-finite
    /// γ, a curve that is not increasing, a table that is not 256 increasing values
    /// from ≥ 0 to 1.
    pub fn check(&self) -> Result<(), String> {
        match self {
            Response::Linear | Response::Srgb => Ok(()),
            Response::Gamma(g) if g.is_finite() && (0.1..=10.0).contains(g) => Ok(()),
            Response::Gamma(g) => Err(format!("gamma must be 0.1…10, got {g}")),
            Response::Curve(c) => {
                if c.iter().any(|v| !v.is_finite()) {
                    return Err("curve coefficients must be finite".into());
                }
                let mut prev = curve(c, 0.0);
                for i in 1..=1024 {
                    let v = curve(c, i as f64 / 1024.0);
                    if v <= prev {
                        return Err(format!(
                            "curve {c:?} is not increasing (at x = {:.3})",
                            i as f64 / 1024.0
                        ));
                    }
                    prev = v;
                }
                Ok(())
            }
            Response::Table(t) => {
                if t.len() != 256 {
                    return Err(format!(
                        "inverse must have 256 values (codes 0…255), got {}",
                        t.len()
                    ));
                }
                if let Some(i) = t.iter().position(|v| !v.is_finite()) {
                    return Err(format!("inverse[{i}] is not a finite number"));
                }
                if t[0] < 0.0 {
                    return Err(format!("inverse[0] must be ≥ 0, got {}", t[0]));
                }
                if (t[255] - 1.0).abs() > 1e-9 {
                    return Err(format!("inverse[255] must be 1, got {}", t[255]));
                }
                if let Some(i) = (1..256).find(|&i| t[i] <= t[i - 1]) {
                    return Err(format!(
                        "inverse must increase, but inverse[{i}] = {} ≤ inverse[{}] = {}",
                        t[i],
                        i - 1,
                        t[i - 1]
                    ));
                }
                Ok(())
            }
        }
    }

    /// A short name for reports: `srgb`, `linear`, `gamma 2.2`, `curve`, `table`.
    pub fn describe(&self) -> String {
        match self {
            Response::Linear => "linear".into(),
            Response::Srgb => "srgb".into(),
            Response::Gamma(g) => format!("gamma {g:.3}"),
            Response::Curve(_) => "curve".into(),
            Response::Table(_) => "table".into(),
        }
    }
}

/// The sRGB curve plus the EMoR-style basis.
fn curve(c: &[f64; CURVE_TERMS], x: f64) -> f64 {
    let mut v = srgb_from_linear(x as f32) as f64;
    for (k, ck) in c.iter().enumerate() {
        let kp = (k + 1) as f64 * std::f64::consts::PI;
        v += ck * (kp * x).sin() / kp;
    }
    v
}

/// Radial fall-off of the light a lens passes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vignetting {
    /// The natural cos⁴ fall-off, 1 / (1 + r²)².
    pub cos4: bool,
    /// v₁, v₂, v₃ of the factor 1 + v₁r² + v₂r⁴ + v₃r⁶ (mechanical vignetting, or
    /// what a measured fall-off adds to cos⁴).
    pub poly: [f64; 3],
}

impl Vignetting {
    /// No fall-off.
    pub const NONE: Vignetting = Vignetting {
        cos4: false,
        poly: [0.0; 3],
    };

    /// The natural cos⁴ fall-off alone.
    pub const COS4: Vignetting = Vignetting {
        cos4: true,
        poly: [0.0; 3],
    };

    /// The factor at r² (undistorted normalised image coordinates).
    #[inline]
    pub fn factor(&self, r2: f64) -> f64 {
        let n = if self.cos4 {
            1.0 / ((1.0 + r2) * (1.0 + r2))
        } else {
            1.0
        };
        let [a, b, c] = self.poly;
        n * (1.0 + r2 * (a + r2 * (b + r2 * c)))
    }

    /// Whether the factor is 1 everywhere.
    pub fn is_none(&self) -> bool {
        !self.cos4 && self.poly == [0.0; 3]
    }
}

/// A camera's modelled fall-off at pixel (x, y), at the pixel's undistorted normalised
/// position.
pub fn vignetting_at(cam: &Camera, x: f64, y: f64) -> f64 {
    cam.photometric
        .vignetting
        .factor(cam.intrinsics.r2_at(x, y))
}

/// A camera's photometric model (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Photometric {
    /// The response curve.
    pub response: Response,
    /// Gain on the linear signal: shutter time × sensor gain, relative to the ideal
    /// camera's.
    pub exposure: f64,
    /// Per-channel gains (red, green, blue) on the linear signal.
    pub white_balance: [f64; 3],
    /// Radial fall-off.
    pub vignetting: Vignetting,
}

impl Default for Photometric {
    fn default() -> Self {
        Photometric::IDEAL
    }
}

impl Photometric {
    /// The ideal camera every panorama is expressed in: sRGB, exposure 1, white balance
    /// 1, no vignetting.
    pub const IDEAL: Photometric = Photometric {
        response: Response::Srgb,
        exposure: 1.0,
        white_balance: [1.0; 3],
        vignetting: Vignetting::NONE,
    };

    /// Whether this is the ideal camera (nothing to correct).
    pub fn is_identity(&self) -> bool {
        *self == Photometric::IDEAL
    }

    /// The linear gain of channel c before the response: exposure × white balance.
    pub fn gain(&self, c: usize) -> f64 {
        self.exposure * self.white_balance[c]
    }

    /// Checks the numbers, naming the field as the rig file does (`gamma`, `curve`,
    /// `inverse`, `exposure`, `white_balance[1]`, …) of the first that is wrong; the
    /// fall-off must stay positive out to r² = `r2_max` (the image's corners).
    pub fn check(&self, r2_max: f64) -> Result<(), (String, String)> {
        self.response.check().map_err(|e| {
            let field = match self.response {
                Response::Gamma(_) => "gamma",
                Response::Curve(_) => "curve",
                Response::Table(_) => "inverse",
                Response::Linear | Response::Srgb => "response",
            };
            (field.to_string(), e)
        })?;
        if !(self.exposure.is_finite() && self.exposure > 0.0 && self.exposure < 1e6) {
            return Err((
                "exposure".into(),
                format!("must be positive and finite, got {}", self.exposure),
            ));
        }
        for (i, g) in self.white_balance.iter().enumerate() {
            if !(g.is_finite() && *g > 0.0 && *g < 1e6) {
                return Err((
                    format!("white_balance[{i}]"),
                    format!("must be positive and finite, got {g}"),
                ));
            }
        }
        for (i, v) in self.vignetting.poly.iter().enumerate() {
            if !(v.is_finite() && v.abs() < 1e3) {
                return Err((
                    format!("vignetting_poly[{i}]"),
                    format!("must be a finite number below 1000 in size, got {v}"),
                ));
            }
        }
        for i in 0..=400 {
            let r2 = r2_max.max(0.0) * i as f64 / 400.0;
            if self.vignetting.factor(r2) <= 0.0 {
                return Err((
                    "vignetting_poly".into(),
                    format!(
                        "makes the fall-off zero or negative at r = {:.2}",
                        r2.sqrt()
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn responses_invert() {
        let mut table: Vec<f64> = (0..256).map(|i| (i as f64 / 255.0).powf(2.0)).collect();
        table[255] = 1.0;
        for r in [
            Response::Linear,
            Response::Srgb,
            Response::Gamma(2.2),
            Response::Curve([0.05, -0.03, 0.01]),
            Response::Table(table),
        ] {
            r.check().unwrap();
            for i in 0..=100 {
                let x = i as f64 / 100.0;
                let back = r.decode(r.encode(x));
                assert!((back - x).abs() < 2e-4, "{r:?}: {x} -> {back}");
            }
        }
    }

    #[test]
    fn checks_refuse_bad_models() {
        assert!(Response::Gamma(f64::NAN).check().is_err());
        assert!(Response::Curve([2.0, 0.0, 0.0]).check().is_err());
        assert!(Response::Table(vec![0.0; 256]).check().is_err());
        let mut p = Photometric::IDEAL;
        p.vignetting.poly = [-1.0, 0.0, 0.0];
        assert_eq!(p.check(1.0).unwrap_err().0, "vignetting_poly");
        p.vignetting.poly = [0.0; 3];
        p.white_balance[2] = 0.0;
        assert_eq!(p.check(1.0).unwrap_err().0, "white_balance[2]");
    }

    #[test]
    fn cos4_is_the_natural_fall_off() {
        let v = Vignetting::COS4;
        // 30° off axis: r = tan 30°, cos⁴ 30° = 0.5625.
        let r2 = (30f64.to_radians().tan()).powi(2);
        assert!((v.factor(r2) - 0.5625).abs() < 1e-12);
    }
}
