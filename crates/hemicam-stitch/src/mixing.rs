//! Compensation of the mixing near mirror edges (paper §5, SPEC §7).
//!
//! A pixel records I_a = α·I + (1 − α)·I_n (eq. 12). Assuming I and I_n constant over a
//! small window w around the pixel, the least-squares estimate of Ĩ = [I, I_n] is
//! Ĩ = G⁻¹·B (eq. 15), with G = [[Σα², Σα(1 − α)], [Σα(1 − α), Σ(1 − α)²]] and
//! B = [Σα·I_a, Σ(1 − α)·I_a]. G depends on α alone, so its inverse is computed once per
//! band pixel when the compensator is built; each frame then costs two window sums per
//! band pixel and channel. Where G is near-singular (α almost constant over the window,
//! typically ≈ 1) the estimate falls back to I = I_a / α.

use hemicam_core::image::{linear_from_srgb8_table, srgb8_from_linear, Image};
use rayon::prelude::*;

/// How to compensate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixingSettings {
    /// Window side (odd; 3 in the paper).
    pub window: u32,
    /// Pixels with α below this are left alone (they show mostly something else).
    pub alpha_min: f32,
    /// Pixels with α above this are left alone (no mixing to undo).
    pub alpha_max: f32,
    /// Reciprocal condition number of G under which I_a / α is used instead.
    pub min_rcond: f32,
}

impl Default for MixingSettings {
    fn default() -> Self {
        MixingSettings {
            window: 3,
            alpha_min: 0.2,
            alpha_max: 0.98,
            min_rcond: 1e-3,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct BandPixel {
    index: u32,
    /// First row of G⁻¹ (the row that gives I), or `None`: use I_a / α.
    ginv: Option<[f32; 2]>,
    alpha: f32,
    /// Index of the window's top-left pixel, or [`BORDER`] where the window leaves the
    /// image (and its pixels are clamped to the edge).
    corner: u32,
}

/// The window of a band pixel at the image's edge.
const BORDER: u32 = u32::MAX;

/// Entries of the linear → 8-bit sRGB table (over [0, 1]).
const ENCODE_STEPS: usize = 1 << 16;

/// The prepared compensation of one camera.
#[derive(Clone, Debug)]
pub struct Compensator {
    width: u32,
    height: u32,
    alpha: Vec<f32>,
    band: Vec<BandPixel>,
    /// Per band pixel, window² weights c_j with I = Σ c_j·I_a,j: eq. (15)'s first row
    /// folded with the α of the window, r0·α_j + r1·(1 − α_j) (or 1/α at the centre
    /// for the fallback).
    coefs: Vec<f32>,
    half: i64,
    lut: [f32; 256],
    encode: Box<[u8]>,
}

impl Compensator {
    /// Prepares the compensation for a camera with mixing-ratio map `alpha`.
    pub fn new(alpha: &Image<f32>, s: &MixingSettings) -> Self {
        Self::prepare(alpha, s, None)
    }

    /// The compensation of only the band pixels with `used[index]` (those a remap
    /// table reads; see [`crate::RemapTable::source_usage`]): the others never reach the
    /// panorama, so they are neither prepared nor corrected per frame.
    pub fn for_pixels(alpha: &Image<f32>, s: &MixingSettings, used: &[bool]) -> Self {
        Self::prepare(alpha, s, Some(used))
    }

    fn prepare(alpha: &Image<f32>, s: &MixingSettings, used: Option<&[bool]>) -> Self {
        let (w, h) = (alpha.width as i64, alpha.height as i64);
        let half = (s.window.max(1) / 2) as i64;
        let at = |x: i64, y: i64| alpha.data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
        let mut band = Vec::new();
        let mut coefs = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let index = (y * w + x) as usize;
                let a = alpha.data[index];
                let wanted = used.is_none_or(|u| u.get(index).copied().unwrap_or(false));
                if !(wanted && a >= s.alpha_min && a < s.alpha_max) {
                    continue;
                }
                let (mut g00, mut g01, mut g11) = (0.0f64, 0.0f64, 0.0f64);
                for dy in -half..=half {
                    for dx in -half..=half {
                        let aj = at(x + dx, y + dy) as f64;
                        g00 += aj * aj;
                        g01 += aj * (1.0 - aj);
                        g11 += (1.0 - aj) * (1.0 - aj);
                    }
                }
                let det = g00 * g11 - g01 * g01;
                let trace = g00 + g11;
                // For a symmetric 2 × 2 matrix, λmin·λmax = det and λmin + λmax = trace.
                let disc = (0.25 * trace * trace - det).max(0.0).sqrt();
                let (lmin, lmax) = (0.5 * trace - disc, 0.5 * trace + disc);
                let ginv = (lmax > 0.0 && lmin / lmax >= s.min_rcond as f64)
                    .then(|| [(g11 / det) as f32, (-g01 / det) as f32]);
                for dy in -half..=half {
                    for dx in -half..=half {
                        coefs.push(match ginv {
                            Some([r0, r1]) => {
                                let aj = at(x + dx, y + dy);
                                r0 * aj + r1 * (1.0 - aj)
                            }
                            None if dx == 0 && dy == 0 => 1.0 / a,
                            None => 0.0,
                        });
                    }
                }
                let interior = x >= half && y >= half && x < w - half && y < h - half;
                band.push(BandPixel {
                    index: index as u32,
                    ginv,
                    alpha: a,
                    corner: if interior {
                        ((y - half) * w + x - half) as u32
                    } else {
                        BORDER
                    },
                });
            }
        }
        Compensator {
            width: alpha.width,
            height: alpha.height,
            alpha: alpha.data.clone(),
            band,
            coefs,
            half,
            lut: linear_from_srgb8_table(),
            encode: (0..ENCODE_STEPS)
                .map(|i| srgb8_from_linear(i as f32 / (ENCODE_STEPS - 1) as f32))
                .collect(),
        }
    }

    /// Number of pixels compensated per frame.
    pub fn band_pixels(&self) -> usize {
        self.band.len()
    }

    /// Compensates an 8-bit sRGB RGB frame in place (the arithmetic is on linear
    /// radiance). `scratch` must hold `band_pixels() × 3` values; nothing is allocated.
    pub fn apply_rgb8(&self, frame: &mut [u8], scratch: &mut Vec<u8>) {
        let (w, h) = (self.width as i64, self.height as i64);
        let half = self.half;
        let n = (2 * half + 1).pow(2) as usize;
        let row_bytes = 3 * w as usize;
        let encode = |v: f32| {
            self.encode[((v * (ENCODE_STEPS - 1) as f32 + 0.5) as usize).min(ENCODE_STEPS - 1)]
        };
        // Band pixels in parallel chunks (each reads the frame, writes its own part of
        // `scratch`); then the results go into the frame.
        const CHUNK: usize = 4096;
        scratch.resize(self.band.len() * 3, 0);
        let frame_in: &[u8] = frame;
        scratch
            .par_chunks_mut(CHUNK * 3)
            .zip(self.band.par_chunks(CHUNK))
            .zip(self.coefs.par_chunks(CHUNK * n))
            .for_each(|((out, band), coefs)| {
                for ((b, coefs), o) in band
                    .iter()
                    .zip(coefs.chunks_exact(n))
                    .zip(out.chunks_exact_mut(3))
                {
                    let mut acc = [0.0f32; 3];
                    if b.corner != BORDER && half == 1 {
                        // The paper's 3 × 3 window inside the image: three rows of
                        // nine bytes.
                        let c: &[f32; 9] = coefs.try_into().expect("3 × 3 coefficients");
                        let top = 3 * b.corner as usize;
                        for dy in 0..3 {
                            let r: &[u8; 9] = frame_in[top + dy * row_bytes..][..9]
                                .try_into()
                                .expect("nine bytes");
                            for dx in 0..3 {
                                let k = c[3 * dy + dx];
                                for ch in 0..3 {
                                    acc[ch] += k * self.lut[r[3 * dx + ch] as usize];
                                }
                            }
                        }
                    } else {
                        let (x, y) = ((b.index as i64) % w, (b.index as i64) / w);
                        let mut k = 0;
                        for dy in -half..=half {
                            for dx in -half..=half {
                                let j = ((y + dy).clamp(0, h - 1) * w + (x + dx).clamp(0, w - 1))
                                    as usize;
                                let c = coefs[k];
                                k += 1;
                                let px = &frame_in[3 * j..3 * j + 3];
                                for ch in 0..3 {
                                    acc[ch] += c * self.lut[px[ch] as usize];
                                }
                            }
                        }
                    }
                    for ch in 0..3 {
                        o[ch] = encode(acc[ch].max(0.0));
                    }
                }
            });
        for (b, v) in self.band.iter().zip(scratch.chunks_exact(3)) {
            frame[3 * b.index as usize..3 * b.index as usize + 3].copy_from_slice(v);
        }
    }

    /// Compensates a linear float frame (the scalar reference).
    pub fn apply_linear(&self, frame: &Image<[f32; 3]>) -> Image<[f32; 3]> {
        let (w, h) = (self.width as i64, self.height as i64);
        let mut out = frame.clone();
        for b in &self.band {
            let (x, y) = ((b.index as i64) % w, (b.index as i64) / w);
            let mut v = [0.0f32; 3];
            for (c, vc) in v.iter_mut().enumerate() {
                *vc = match b.ginv {
                    Some([r0, r1]) => {
                        let (mut b0, mut b1) = (0.0f32, 0.0f32);
                        for dy in -self.half..=self.half {
                            for dx in -self.half..=self.half {
                                let j = ((y + dy).clamp(0, h - 1) * w + (x + dx).clamp(0, w - 1))
                                    as usize;
                                let aj = self.alpha[j];
                                b0 += aj * frame.data[j][c];
                                b1 += (1.0 - aj) * frame.data[j][c];
                            }
                        }
                        (r0 * b0 + r1 * b1).max(0.0)
                    }
                    None => frame.data[b.index as usize][c] / b.alpha,
                };
            }
            out.data[b.index as usize] = v;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::image::linear_from_srgb;

    #[test]
    fn eight_bit_path_matches_the_linear_reference() {
        // A vertical edge with a ramp of α across it, and textured I and I_n.
        let (w, h) = (40u32, 30u32);
        let alpha = Image {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| ((i % w) as f32 / (w - 1) as f32).powf(0.7))
                .collect(),
        };
        let frame8: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let (x, y) = (i % w, i / w);
                [
                    ((x * 5 + y * 3) % 200 + 30) as u8,
                    ((x * 7) % 180 + 40) as u8,
                    ((y * 11) % 160 + 50) as u8,
                ]
            })
            .collect();
        let lin = Image {
            width: w,
            height: h,
            data: frame8
                .chunks(3)
                .map(|c| {
                    [
                        linear_from_srgb(c[0] as f32 / 255.0),
                        linear_from_srgb(c[1] as f32 / 255.0),
                        linear_from_srgb(c[2] as f32 / 255.0),
                    ]
                })
                .collect(),
        };
        let comp = Compensator::new(&alpha, &MixingSettings::default());
        assert!(comp.band_pixels() > 100);
        let reference = comp.apply_linear(&lin);
        let mut fast = frame8.clone();
        let mut scratch = Vec::new();
        comp.apply_rgb8(&mut fast, &mut scratch);
        for (i, px) in reference.data.iter().enumerate() {
            for c in 0..3 {
                let want = srgb8_from_linear(px[c]) as i32;
                assert!(
                    (fast[3 * i + c] as i32 - want).abs() <= 1,
                    "pixel {i} channel {c}: {} vs {want}",
                    fast[3 * i + c]
                );
            }
        }
    }
}
