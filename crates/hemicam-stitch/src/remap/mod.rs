//! The remap table: built once from a (calibrated) rig and a projection, applied to
//! every frame.
//!
//! For each output pixel the table holds the camera whose cell contains the pixel's
//! direction — decided by the rig's geometry ([`Rig::cell_of`]), since the cells do not
//! overlap — and the bilinear taps in that camera's image. The source position is eq.
//! (11): the direction is rotated into the camera's *virtual* frame (its actual pose
//! reflected in its face; a pure rotation, translation having been removed by
//! placement), mirrored for a side camera, then projected with its intrinsics and
//! distortion. Taps on source pixels outside the camera's own cell get no weight (the
//! remaining ones are renormalised), so a sample never mixes in another camera's
//! content or the direct view beside the mirror's trapezoid.

use hemicam_core::image::{Image, Rgb};
use hemicam_core::rig::{CameraRole, Rig};
use hemicam_core::Pose;
use nalgebra::{Point2, Vector3};
use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::projection::Projection;

/// Weights are fixed-point with this sum.
pub const WEIGHT_ONE: u32 = 1 << 8;

/// No camera: the pixel is outside the field of view.
pub const NO_CAMERA: u8 = u8::MAX;

/// One output pixel's source.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tap {
    /// Camera index, or [`NO_CAMERA`].
    pub camera: u8,
    /// Index of the top-left source pixel (y0·width + x0).
    pub index: u32,
    /// Bilinear weights of (x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1),
    /// summing to [`WEIGHT_ONE`].
    pub weights: [u16; 4],
}

/// The table.
#[derive(Clone, Debug)]
pub struct RemapTable {
    /// Output width.
    width: u32,
    /// Output height.
    height: u32,
    /// Source image size of each camera.
    sources: Vec<(u32, u32)>,
    /// Per-camera radiometric gain (1/ρ for side cameras: the mirror's loss undone), as
    /// 8.8 fixed point; see [`RemapTable::set_gains`].
    gains: Vec<u16>,
    /// The gains as tables on 8-bit sRGB values ([`GainLines::value`] of every code),
    /// their lines (which the AVX2 kernel evaluates instead of looking the table up),
    /// and whether each is the identity (the centre camera's, skipped per frame).
    luts: Vec<[u8; 256]>,
    lines: Vec<GainLines>,
    identity: Vec<bool>,
    /// One tap per output pixel, row by row: the exact table.
    taps: Vec<Tap>,
    /// The same table as applied per frame: blocks of [`BLOCK`] × [`BLOCK`] pixels,
    /// interpolated from their corners where that reproduces the exact taps (within
    /// 1/32 px: the sub-pixel precision of OpenCV's own fixed-point remap).
    blocks: Blocks,
    /// Output pixels inside the field that no camera's pixels showing its cell reach,
    /// and the output pixels (with weights summing to 1) they are filled from per frame:
    /// the nearest seen pixel in each of the four directions, by inverse distance, so a
    /// thin gap between two cells (the directions behind the flat transitions, beyond the
    /// centre camera's sensor, a sliver of a misplaced rig) is filled from both sides. Empty: the nearest source pixel
    /// the tap already holds.
    blind: Vec<(u32, Vec<(u32, f32)>)>,
    /// Whether an output pixel is such a fill (one flag per pixel; empty: none).
    filled: Vec<bool>,
    /// A cell's last output pixels: those whose bilinear block reaches past the pixels
    /// wholly inside the camera's cell. Each takes, instead of its renormalised taps,
    /// a plane fitted to the cell's pixels around its source position, read at that
    /// position ([`EdgePixel`]).
    edge: Vec<EdgePixel>,
}

/// One of a cell's last output pixels (docs/unmixing.md, "The cells' last pixels"): by
/// weighted least squares over the source pixels inside the cell in the 4 × 4
/// neighbourhood of its source position (weights exp(−d²/2σ²), σ = [`EDGE_SIGMA_PX`],
/// the gradient held faintly toward 0), a plane through their sRGB codes read at the
/// source position: signed weights that carry the cell's gradient up to its edge,
/// where the bilinear taps of the pixels inside would repeat the last one. The value is
/// held within the codes of the pixels within [`EDGE_CLAMP_PX`] of the position (no
/// overshoot past what the camera recorded there), then through the camera's gain.
#[derive(Clone, Debug)]
pub(crate) struct EdgePixel {
    /// Output pixel.
    out: u32,
    camera: u8,
    /// Source pixel, its weight, and whether it bounds the value.
    taps: Vec<(u32, f32, bool)>,
}

impl EdgePixel {
    /// The plane's value per channel from `code(pixel, channel)` (the codes, or in the
    /// f32 oracle the encoded light), held within the codes of the pixels that bound
    /// it (unheld where none does).
    fn value(&self, code: impl Fn(u32, usize) -> f32) -> [f32; 3] {
        let mut v = [0.0f32; 3];
        let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
        for &(q, wt, bounds) in &self.taps {
            for c in 0..3 {
                let z = code(q, c);
                v[c] += wt * z;
                if bounds {
                    lo[c] = lo[c].min(z);
                    hi[c] = hi[c].max(z);
                }
            }
        }
        std::array::from_fn(|c| {
            if lo[c] <= hi[c] {
                v[c].clamp(lo[c], hi[c])
            } else {
                v[c]
            }
        })
    }
}

/// The fall-off (px) of the weights of [`EdgePixel`]'s plane fit.
const EDGE_SIGMA_PX: f64 = 0.6;
/// How strongly the fit's gradient is held toward 0 (relative to the weights' sum): it
/// keeps the fit defined where the pixels inside lie along a line.
const EDGE_RIDGE: f64 = 0.05;
/// The farthest pixels (px from the source position) the plane is fitted to: beyond,
/// their weights would be under 1 % of the nearest's, and each costs a multiply per
/// channel and frame.
const EDGE_REACH_PX: f64 = 1.8;
/// The pixels within this distance (px) of the source position bound the value.
const EDGE_CLAMP_PX: f64 = 1.25;

/// A linear gain on 8-bit sRGB codes as arithmetic: the lower (for gains of at least
/// one; the upper below one) of two lines in the code v, in 20.12 fixed point. sRGB's
/// curve is linear below code 10 (slope 12.92), and above it 1.055·x^(1/2.4) − 0.055,
/// on which a linear gain g is, exactly, the line g^(1/2.4)·v + 0.055·255·(g^(1/2.4) − 1);
/// the toe's line is g·v. Either line holds where it is the nearer one to the
/// identity, so the pair gives the decode–scale–encode of each code to within its
/// rounding for gains of 1–1.4 (0.55 codes: a mirror's 1/ρ for ρ above 0.7), and near
/// it for others, the knee between the two falling among the darkest codes (0.8 codes
/// for 0.5–2, 2.3 for 0.3–4; `gain_lines_follow_the_srgb_curve`). A table of these
/// values is what every kernel applies (the scalar and AVX-512 ones look it up, the
/// AVX2 one evaluates the lines: two multiplies where a look-up of 256 entries would
/// take sixteen shuffles and fifteen blends), so all give the same bytes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct GainLines {
    /// The power segment's slope, 20.12.
    slope: i32,
    /// Its offset, 20.12.
    offset: i32,
    /// The toe's slope, 20.12.
    toe: i32,
    /// Whether the lower line holds (gains of at least one), else the upper.
    lower: bool,
}

impl GainLines {
    /// The lines of the 8.8 gain `gain`.
    fn new(gain: u16) -> Self {
        let g = gain as f64 / 256.0;
        let a = g.powf(1.0 / 2.4);
        let fixed = |v: f64| (v * 4096.0).round() as i32;
        GainLines {
            slope: fixed(a),
            offset: fixed(0.055 * 255.0 * (a - 1.0)),
            toe: fixed(g),
            lower: gain >= 256,
        }
    }

    /// The gained code of `v` (0..=255).
    pub(crate) fn value(&self, v: i32) -> u8 {
        let (p, t) = (self.slope * v + self.offset, self.toe * v);
        let q = if self.lower { p.min(t) } else { p.max(t) };
        ((q + 2048) >> 12).clamp(0, 255) as u8
    }
}

mod apply;
mod blocks;
mod geometry;
mod kernels;

use blocks::*;
pub use blocks::{BLOCK, MAX_INTERPOLATION_ERROR};
use geometry::*;
use kernels::*;

impl RemapTable {
    /// Output width (pixels).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Output height (pixels).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Every source camera's image size, as the table reads it.
    pub fn sources(&self) -> &[(u32, u32)] {
        &self.sources
    }

    /// The exact table: one tap per output pixel, row by row.
    pub fn taps(&self) -> &[Tap] {
        &self.taps
    }

    /// Per-camera radiometric gain, 8.8 fixed point.
    pub fn gains(&self) -> &[u16] {
        &self.gains
    }

    /// Replaces the per-camera gains (8.8 fixed point; one per source camera).
    ///
    /// # Panics
    /// If there is not one gain per camera.
    pub fn set_gains(&mut self, gains: Vec<u16>) {
        assert_eq!(gains.len(), self.sources.len(), "one gain per camera");
        self.lines = gains.iter().map(|&g| GainLines::new(g)).collect();
        self.luts = self
            .lines
            .iter()
            .map(|l| std::array::from_fn(|v| l.value(v as i32)))
            .collect();
        self.identity = self
            .luts
            .iter()
            .map(|l| l.iter().enumerate().all(|(i, &v)| v as usize == i))
            .collect();
        self.gains = gains;
    }

    /// The share of the covered output pixels that no camera's pixels showing its cell
    /// reach (the directions behind the flat transitions; the dashes where the centre
    /// camera's sensor cuts its hexagon's corners; slivers of a rig whose cameras are off
    /// the single viewpoint), filled from the pixels that do (across from both sides,
    /// except in atlases).
    pub fn blind_fraction(&self) -> f64 {
        let covered = self.taps.iter().filter(|t| t.camera != NO_CAMERA).count();
        self.blind.len() as f64 / covered.max(1) as f64
    }

    /// The camera whose reading output pixel i is: [`NO_CAMERA`] where it shows
    /// nothing or is a fill from both sides of a gap no camera sees.
    pub fn seen_camera(&self, i: usize) -> u8 {
        if self.filled.get(i).copied().unwrap_or(false) {
            NO_CAMERA
        } else {
            self.taps[i].camera
        }
    }

    /// Whether output pixel i shows anything.
    pub fn covered(&self, i: usize) -> bool {
        self.taps[i].camera != NO_CAMERA
    }

    /// Per camera, the gain as a table on 8-bit sRGB values: decoded, multiplied by the
    /// (linear) gain, encoded again, to within rounding ([`GainLines`]).
    pub fn gain_tables(&self) -> &[[u8; 256]] {
        &self.luts
    }

    /// Which pixels of each camera the table reads (with a non-zero weight, the cells'
    /// last pixels' planes included): the only ones mixing compensation needs to
    /// correct.
    pub fn source_usage(&self) -> Vec<Vec<bool>> {
        let mut used: Vec<Vec<bool>> = self
            .sources
            .iter()
            .map(|&(w, h)| vec![false; (w * h) as usize])
            .collect();
        for t in self.blocked_taps() {
            if t.camera == NO_CAMERA {
                continue;
            }
            let w = self.sources[t.camera as usize].0 as usize;
            let b = t.index as usize;
            for (k, o) in [0, 1, w, w + 1].into_iter().enumerate() {
                if t.weights[k] > 0 {
                    used[t.camera as usize][b + o] = true;
                }
            }
        }
        for e in &self.edge {
            for &(q, _, _) in &e.taps {
                used[e.camera as usize][q as usize] = true;
            }
        }
        used
    }

    /// Fraction of output pixels in interpolated (table-free) blocks.
    pub fn interpolated_fraction(&self) -> f64 {
        let n = self
            .blocks
            .blocks
            .iter()
            .filter(|b| matches!(b, Block::Smooth { .. }))
            .count();
        (n * (BLOCK * BLOCK) as usize) as f64 / (self.width * self.height) as f64
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::GainLines;
    use hemicam_core::image::{linear_from_srgb, srgb8_from_linear};

    /// sRGB's decode and encode in f64, unrounded, on codes 0…255 (the reference the
    /// crate's 8-bit tables are tested against).
    pub(crate) fn decode(v: f64) -> f64 {
        let c = v / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    }

    pub(crate) fn encode(x: f64) -> f64 {
        let x = x.clamp(0.0, 1.0);
        255.0
            * if x <= 0.0031308 {
                12.92 * x
            } else {
                1.055 * x.powf(1.0 / 2.4) - 0.055
            }
    }

    /// The lines against the decode–scale–encode they stand for, every code of every
    /// 8.8 gain: for gains 1–1.4 (a mirror's 1/ρ for ρ above 0.7) within 0.55 codes
    /// (rounding's 0.5 and the fixed point's); further out the curve's knee, which
    /// neither line follows, falls among the lowest codes: 0.65 for 0.5–1, 0.8 for
    /// 1.4–2, 1.1 for 0.3–0.5, 2.3 for 2–4. The identity exact, and at most one code
    /// from the 8-bit decode–scale–encode table they replaced.
    #[test]
    fn gain_lines_follow_the_srgb_curve() {
        for (gains, bound) in [
            (256..=358u16, 0.55),
            (128..=256, 0.65),
            (358..=512, 0.8),
            (77..=128, 1.1),
            (512..=1024, 2.3),
        ] {
            let mut worst = (0.0f64, 0u16, 0i32);
            for gain in gains {
                let lines = GainLines::new(gain);
                for v in 0..256 {
                    let exact = encode(gain as f64 / 256.0 * decode(v as f64));
                    let e = (lines.value(v) as f64 - exact).abs();
                    if e > worst.0 {
                        worst = (e, gain, v);
                    }
                }
            }
            let (e, gain, v) = worst;
            assert!(e <= bound, "gain {gain}/256, code {v}: off by {e:.3}");
        }
        let identity = GainLines::new(256);
        assert!((0..256).all(|v| identity.value(v) == v as u8));
        for gain in [200u16, 243, 269, 284, 301, 400] {
            let lines = GainLines::new(gain);
            for v in 0..256 {
                let old = srgb8_from_linear(
                    (linear_from_srgb(v as f32 / 255.0) * gain as f32 / 256.0).min(1.0),
                );
                assert!((lines.value(v) as i32 - old as i32).abs() <= 1);
            }
        }
    }
}
