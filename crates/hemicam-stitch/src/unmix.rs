//! Unmixing of the mixing bands from the rig's geometry (`--mixing unmix`), the
//! edge-preserving alternative to eq. (15) that the paper leaves to future work (§7).
//!
//! Near a mirror edge part of a pixel's aperture misses the camera's own face. What
//! that part sees is fixed by the rig: below a face's bottom edge and on the flat
//! transitions it is the matte body; past a vertical edge or over the top one it is the
//! scene itself, seen straight from the camera's own position (for the prototype a side
//! camera lies in the planes of its neighbouring faces, so past a vertical edge it looks
//! over the prism's corner). A band pixel therefore records
//!
//! I_a = α·I + β·D + m·M,  m = 1 − α − β,
//!
//! with I the light of its own direction via the mirror (what it would record with
//! α = 1), D the scene in the direction of the pixel's own ray, and M the body. α and β
//! come from controlled illumination (`calibrate rig --alpha-mirror --alpha-direct`):
//! α from the mirror-lit frame, β from the direct-lit frame. No window is assumed, so
//! edges that cross a band stay sharp:
//! - M is measured in every frame, as the mean of the camera's pixels that see only the
//!   body (α and β both near 0);
//! - D is predicted from the camera whose cell records that direction (the pixel's ray
//!   from O; a scene at `depth_mm` shifts it by the camera's offset from O), read from
//!   its raw frame with bilinear weights and its 1/ρ;
//! - I = (I_a − β·D − m·M) / α.
//!
//! Where no camera records the direction (below the field), D is taken equal to I:
//! I = (I_a − m·M) / (α + β). Every frame's values are computed from the raw frames
//! before any is written, so the result does not depend on the order of the cameras or
//! the number of threads.

// The solver's loops run over parallel per-pixel arrays and three channels at once;
// indices say that more plainly than zipped iterators.
#![allow(clippy::needless_range_loop)]

use hemicam_core::image::{linear_from_srgb8_table, Image};
use hemicam_core::rig::{CameraRole, Rig};
use nalgebra::{Point2, Vector3};
use rayon::prelude::*;

use crate::mixing::{encode_index, encode_table};

/// How to unmix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnmixSettings {
    /// Pixels with α below this are left alone (too little of their own light).
    pub alpha_min: f32,
    /// Pixels with α at or above this are left alone (nothing to undo).
    pub alpha_max: f32,
    /// Distance of the scene (mm) for the parallax between a camera and O when
    /// predicting the direct light; infinite: a far scene (an environment).
    pub depth_mm: f64,
    /// Pixels with α and β both below this see only the matte body: their mean is the
    /// body's radiance M in each frame.
    pub matte_max: f32,
    /// M where a camera has no such pixel (linear).
    pub matte_default: f32,
    /// Conjugate-gradient iterations of the coupled least-squares problem per round.
    pub iterations: u32,
    /// Rounds of the robust (reweighted) least squares per frame.
    pub rounds: u32,
    /// Weight of the smoothness between neighbouring pixels of a camera, relative to
    /// the data: it decides only what the data cannot (the pairs of seams that see
    /// each other past their edges).
    pub smoothness: f32,
    /// Weight of the agreement between cameras that record the same direction (the
    /// two sides of a seam see across it), relative to the data.
    pub cross: f32,
}

impl Default for UnmixSettings {
    fn default() -> Self {
        UnmixSettings {
            alpha_min: 0.1,
            alpha_max: 0.995,
            depth_mm: f64::INFINITY,
            matte_max: 0.02,
            matte_default: 0.0,
            iterations: 24,
            rounds: 2,
            smoothness: 0.02,
            cross: 0.0,
        }
    }
}

/// One camera's calibrated maps: α and, where the camera sees past its mirror, β.
#[derive(Clone, Copy, Debug)]
pub struct CameraMaps<'a> {
    /// The part of each pixel's aperture that sees via the camera's own optics.
    pub alpha: &'a Image<f32>,
    /// The part that sees the scene directly; `None`: none (the rest is the body).
    pub direct: Option<&'a Image<f32>>,
}

/// Most pixels a camera averages for its body radiance.
const MATTE_SAMPLES: usize = 4096;

/// A tap that reads a raw frame rather than another band pixel's estimate.
const RAW: u32 = 1 << 31;

/// The raw (not unmixed) pixels the unmixing reads, each given a place in one list
/// ([`Unmixer::raw_reads`]) when it is first read.
#[derive(Default)]
struct RawPlaces {
    place: std::collections::HashMap<(u8, u32), u32>,
    reads: Vec<(u8, u32)>,
}

impl RawPlaces {
    /// The place of pixel `i` of camera `k`.
    fn place(&mut self, k: usize, i: u32) -> u32 {
        *self.place.entry((k as u8, i)).or_insert_with(|| {
            self.reads.push((k as u8, i));
            self.reads.len() as u32 - 1
        })
    }

    /// The four bilinear taps of camera `j` from its pixel `base`: a band pixel's slot,
    /// or [`RAW`] | a raw pixel's place.
    fn taps(&mut self, slot: &[Vec<u32>], width: u32, j: usize, base: u32) -> [u32; 4] {
        [base, base + 1, base + width, base + width + 1].map(|t| match slot[j][t as usize] {
            u32::MAX => RAW | self.place(j, t),
            s => s,
        })
    }
}

#[derive(Clone, Copy, Debug)]
struct BandPixel {
    /// Camera and pixel index in its frame.
    camera: u8,
    index: u32,
    inv_alpha: f32,
    /// β and m.
    direct: f32,
    matte: f32,
    /// Whether the direct light has a prediction (else `inv_alpha` is 1 / (α + β)).
    predicted: bool,
    /// The prediction's four taps: a band pixel's slot, or [`RAW`] | a raw pixel's
    /// place in [`Unmixer::raw_reads`]; and their bilinear weights times the predicting
    /// camera's 1/ρ.
    taps: [u32; 4],
    weights: [f32; 4],
}

/// The prepared unmixing of every camera of a rig.
#[derive(Clone, Debug)]
pub struct Unmixer {
    /// Every band pixel that is unmixed: those the table reads, and those their
    /// predictions read.
    pixels: Vec<BandPixel>,
    /// Whether a pixel's unmixed value is written back (the table reads it).
    written: Vec<bool>,
    /// Whether a pixel's prediction or a cross row reads another band pixel's
    /// estimate (it is solved jointly with it).
    coupled: Vec<bool>,
    /// Whether a pixel's direct light is unknown (no camera records it): it cannot be
    /// unmixed in any frame.
    unknown: Vec<bool>,
    /// Every raw (not unmixed) pixel that a prediction, a tie or a cross row reads:
    /// camera and pixel index. [`RAW`] taps and [`Rhs::Tie`] refer to places here.
    raw_reads: Vec<(u8, u32)>,
    /// The system of frames in which nothing saturates.
    usual: Usual,
    /// Per camera: its first pixel in the concatenated frames (and the total), and
    /// its body pixels.
    frame_offsets: Vec<usize>,
    frame_pixels: usize,
    matte_pixels: Vec<Vec<u32>>,
    matte_default: f32,
    iterations: u32,
    rounds: u32,
    /// The least-squares rows (data and smoothness) and their coefficients.
    rows: Vec<Row>,
    entries: Vec<(u32, f32)>,
    /// The normal matrix AᵀWA + Λ (compressed rows over the band pixels): each row's
    /// first entry, its columns; for every ordered pair of entries of every row of A
    /// (row by row), the slot of N it adds to; each pixel's diagonal slot.
    normal_rows: Vec<u32>,
    normal_cols: Vec<u32>,
    pair_slots: Vec<u32>,
    diagonal_slots: Vec<u32>,
    /// The raw taps of the cross rows and their coefficients.
    cross_rows: Vec<CrossRaw>,
    lut: [f32; 256],
    encode: Box<[u8]>,
}

/// What the right-hand side of a least-squares row is, per frame.
#[derive(Clone, Copy, Debug)]
enum Rhs {
    /// A band pixel's reading less its body light and its raw-tap predictions.
    Data(u32),
    /// μ times the raw value of an interior neighbour (a place in
    /// [`Unmixer::raw_reads`]) of a band pixel (its slot).
    Tie(u32, u32),
    /// Zero: the smoothness between two band pixels (their slots).
    Zero(u32, u32),
    /// The raw taps of a cross row (an index into `cross_rows`): another camera's
    /// reading of the same direction.
    Cross(u32),
}

#[derive(Clone, Copy, Debug)]
struct Row {
    end: u32,
    rhs: Rhs,
}

/// Three channels and a fourth lane that is always 0, so that each per-channel step is
/// one 128-bit operation.
type Rgb4 = [f32; 4];

/// `v` with a 0 fourth lane.
fn rgb4(v: [f32; 3]) -> Rgb4 {
    [v[0], v[1], v[2], 0.0]
}

/// q = N·v for a matrix N in compressed rows (each row's first entry, the entries'
/// columns and values), and Σ v·q per channel, summed in order (the same sum on any
/// number of threads).
fn spmv_dot(rows: &[u32], cols: &[u32], vals: &[f32], v: &[Rgb4], q: &mut [Rgb4]) -> [f64; 4] {
    let mut s = [0.0f64; 4];
    for ((q, w), vi) in q.iter_mut().zip(rows.windows(2)).zip(v) {
        let (a, b) = (w[0] as usize, w[1] as usize);
        let mut t = [0.0f32; 4];
        for (&c, &n) in cols[a..b].iter().zip(&vals[a..b]) {
            let vc = v[c as usize];
            for ch in 0..4 {
                t[ch] += n * vc[ch];
            }
        }
        *q = t;
        for ch in 0..4 {
            s[ch] += vi[ch] as f64 * t[ch] as f64;
        }
    }
    s
}

/// The residual (linear) beyond which a row counts less in the robust rounds.
const ROBUST_SCALE: f32 = 0.03;

/// β above which a pixel whose direct light no camera records is left to its
/// neighbours.
const DIRECT_UNKNOWN: f32 = 0.02;

/// Per-frame working memory of [`Unmixer::apply_rgb8`].
#[derive(Clone, Debug, Default)]
pub struct UnmixScratch {
    work: Work,
    /// A frame's own coupling and N, where it is not the usual one.
    coupling: Coupling,
    normal: Normal,
}

/// A frame's values.
#[derive(Clone, Debug, Default)]
struct Work {
    /// Every raw pixel the unmixing reads, decoded, and whether it saturates.
    raw_values: Vec<[f32; 3]>,
    raw_saturated: Vec<bool>,
    /// Whether each band pixel's own reading saturates.
    own_saturated: Vec<bool>,
    raw: Vec<Rgb4>,
    x: Vec<Rgb4>,
    r: Vec<Rgb4>,
    p: Vec<Rgb4>,
    q: Vec<Rgb4>,
    g: Vec<Rgb4>,
    /// Each row's weight: one for all three channels (a row counts, or does not, for
    /// the pixel's colour as a whole).
    weight: Vec<f32>,
    /// The coupled pixels' solution and right-hand side.
    xl: Vec<Rgb4>,
    gl: Vec<Rgb4>,
    /// Band pixels whose reading does not count this frame (saturated).
    dropped: Vec<bool>,
    /// The row weights before the robust rounds.
    base: Vec<f32>,
    prior: Vec<f32>,
    /// The start and the prior's target: the direct light taken equal to the own.
    x0: Vec<Rgb4>,
    rhs: Vec<Rgb4>,
}

/// Which band pixels are solved together under a set of row weights (those that share
/// a counting row with another) and their part of N's pattern.
#[derive(Clone, Debug, Default)]
struct Coupling {
    involved: Vec<bool>,
    ilist: Vec<u32>,
    /// Their part of N in compressed rows over their places in `ilist`: each row's
    /// first entry, the entries' columns and the slot of N each comes from.
    local_rows: Vec<u32>,
    local_cols: Vec<u32>,
    local_slots: Vec<u32>,
}

/// N's values for one set of row weights: all of them, the coupled pixels' part, and
/// the inverse of its diagonal.
#[derive(Clone, Debug, Default)]
struct Normal {
    values: Vec<f32>,
    local_vals: Vec<f32>,
    inverse_diagonal: Vec<f32>,
}

/// The system of a frame in which every reading counts (nothing saturates): its row
/// weights and priors, coupling and N, made once with the unmixer. Most frames' first
/// round solves it.
#[derive(Clone, Debug, Default)]
struct Usual {
    weight: Vec<f32>,
    prior: Vec<f32>,
    coupling: Coupling,
    normal: Normal,
}

/// λ₀: the pull of every band pixel toward its estimate without a prediction (the
/// direct light taken equal to its own), which keeps the problem well posed.
const PRIOR: f32 = 1e-3;

/// The pixel of camera `index` that shows direction `d` from O through its virtual
/// camera, if it projects.
fn virtual_pixel(rig: &Rig, index: usize, d: &Vector3<f64>) -> Option<Point2<f64>> {
    let cam = &rig.cameras[index];
    let mut c = rig.virtual_pose(index).rotation.inverse() * d;
    if matches!(cam.role, CameraRole::Side { .. }) {
        c.x = -c.x;
    }
    if c.z <= 0.0 {
        return None;
    }
    cam.intrinsics.project(&c)
}

/// The direction from O of the scene point that pixel (x, y) of camera `index` sees
/// straight along its own ray (not via a mirror), for a scene at `depth_mm`.
fn direct_dir(rig: &Rig, index: usize, x: f64, y: f64, depth_mm: f64) -> Option<Vector3<f64>> {
    let cam = &rig.cameras[index];
    let n = cam.intrinsics.normalized_from_pixel(Point2::new(x, y))?;
    let d = (cam.rig_from_cam.rotation * Vector3::new(n.x, n.y, 1.0)).normalize();
    if depth_mm.is_finite() {
        Some((cam.rig_from_cam.origin().coords + d * depth_mm).normalize())
    } else {
        Some(d)
    }
}

/// A candidate prediction: camera, its top-left tap pixel, bilinear weights.
type Prediction = (usize, u32, [f32; 4]);

/// A cross row of a band pixel: the other camera's taps (slots or [`RAW`] pixels),
/// their weights and the pixel's own coefficient.
type CrossTie = ([u32; 4], [f32; 4], f32);

/// The raw taps of a cross row and their coefficients (0 for slot taps).
type CrossRaw = ([u32; 4], [f32; 4]);

/// The least-squares system: rows, their (column, coefficient) entries, the cross
/// rows' raw taps.
type System = (Vec<Row>, Vec<(u32, f32)>, Vec<CrossRaw>);

impl Unmixer {
    /// Prepares the unmixing of `rig`'s cameras from their maps, for the pixels
    /// `used[camera][index]` (those a remap table reads, [`crate::RemapTable::source_usage`];
    /// `None`: every band pixel).
    ///
    /// # Panics
    /// If there is not one map per camera, or a map's size is not its camera's.
    pub fn new(
        rig: &Rig,
        maps: &[CameraMaps<'_>],
        used: Option<&[Vec<bool>]>,
        s: &UnmixSettings,
    ) -> Self {
        assert_eq!(maps.len(), rig.cameras.len(), "one map per camera");
        for (cam, m) in rig.cameras.iter().zip(maps) {
            let k = cam.intrinsics;
            assert_eq!((m.alpha.width, m.alpha.height), (k.width, k.height));
            if let Some(d) = m.direct {
                assert_eq!((d.width, d.height), (k.width, k.height));
            }
        }
        let n = rig.cameras.len();
        let gain = |j: usize| 1.0 / rig.mirror_share(j) as f32;
        let beta_at = |k: usize, i: usize| maps[k].direct.map_or(0.0, |d| d.data[i]);
        let is_band = |k: usize, i: usize| {
            let a = maps[k].alpha.data[i];
            a >= s.alpha_min && a < s.alpha_max
        };
        // Where camera `j` records direction `d` through its virtual camera: its four
        // bilinear taps (all inside the image), their weights times its 1/ρ, and the
        // least α among them.
        let taps_of = |j: usize, d: &Vector3<f64>| -> Option<(Prediction, f32)> {
            let p = virtual_pixel(rig, j, d)?;
            let kj = rig.cameras[j].intrinsics;
            let (x0, y0) = (p.x.floor(), p.y.floor());
            if x0 < 0.0 || y0 < 0.0 || x0 > (kj.width - 2) as f64 || y0 > (kj.height - 2) as f64 {
                return None;
            }
            let w = kj.width;
            let base = y0 as u32 * w + x0 as u32;
            let least = [base, base + 1, base + w, base + w + 1]
                .iter()
                .map(|&t| maps[j].alpha.data[t as usize])
                .fold(f32::INFINITY, f32::min);
            let (ax, ay) = ((p.x - x0) as f32, (p.y - y0) as f32);
            let g = gain(j);
            let weights = [
                (1.0 - ax) * (1.0 - ay) * g,
                ax * (1.0 - ay) * g,
                (1.0 - ax) * ay * g,
                ax * ay * g,
            ];
            Some(((j, base, weights), least))
        };
        // The best prediction of a direction's light: the camera that records it with
        // the largest α at its taps (not `k` itself), all four taps inside its cell.
        let predict = |k: usize, d: &Vector3<f64>| -> Option<Prediction> {
            (0..n)
                .filter(|&j| j != k)
                .filter_map(|j| taps_of(j, d))
                .filter(|(_, least)| *least >= s.alpha_min.max(0.3))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(p, _)| p)
        };
        // The other cameras that record a band pixel's own direction (the neighbour
        // across a seam sees it with the rest of its aperture): all four taps inside
        // the band or the interior. The tie is as sure as the other camera's reading:
        // its weights carry α².
        let others = |k: usize, d: &Vector3<f64>| -> Vec<Prediction> {
            (0..n)
                .filter(|&j| j != k)
                .filter_map(|j| taps_of(j, d))
                .filter(|(_, least)| *least >= s.alpha_min)
                .map(|((j, base, w), least)| (j, base, w.map(|v| v * least * least)))
                .collect()
        };
        #[allow(clippy::type_complexity)]
        let per_camera: Vec<Vec<(u32, Option<Prediction>, Vec<Prediction>)>> = (0..n)
            .into_par_iter()
            .map(|k| {
                let w = maps[k].alpha.width;
                (0..maps[k].alpha.data.len())
                    .filter(|&i| is_band(k, i))
                    .map(|i| {
                        let (x, y) = ((i as u32 % w) as f64, (i as u32 / w) as f64);
                        let p = (beta_at(k, i) > 0.0)
                            .then(|| direct_dir(rig, k, x, y, s.depth_mm))
                            .flatten()
                            .and_then(|d| predict(k, &d));
                        let cross = if s.cross > 0.0 {
                            rig.pixel_dir(k, x, y)
                                .map(|d| others(k, &d.normalize()))
                                .unwrap_or_default()
                        } else {
                            Vec::new()
                        };
                        (i as u32, p, cross)
                    })
                    .collect()
            })
            .collect();
        // Slots: the band pixels the table reads, then (transitively) those their
        // predictions read.
        let mut slot: Vec<Vec<u32>> = maps
            .iter()
            .map(|m| vec![u32::MAX; m.alpha.data.len()])
            .collect();
        let mut position: Vec<Vec<u32>> = maps
            .iter()
            .map(|m| vec![u32::MAX; m.alpha.data.len()])
            .collect();
        for (k, list) in per_camera.iter().enumerate() {
            for (p, (i, _, _)) in list.iter().enumerate() {
                position[k][*i as usize] = p as u32;
            }
        }
        let mut order: Vec<(usize, u32)> = Vec::new();
        let mut written = Vec::new();
        for (k, list) in per_camera.iter().enumerate() {
            for (i, _, _) in list {
                if used.is_none_or(|u| u[k][*i as usize]) {
                    slot[k][*i as usize] = order.len() as u32;
                    order.push((k, *i));
                    written.push(true);
                }
            }
        }
        let mut next = 0;
        while next < order.len() {
            let (k, i) = order[next];
            next += 1;
            let entry = &per_camera[k][position[k][i as usize] as usize];
            for &(j, base, _) in entry.1.iter().chain(&entry.2) {
                let w = maps[j].alpha.width;
                for t in [base, base + 1, base + w, base + w + 1] {
                    if is_band(j, t as usize) && slot[j][t as usize] == u32::MAX {
                        slot[j][t as usize] = order.len() as u32;
                        order.push((j, t));
                        written.push(false);
                    }
                }
            }
        }
        let mut frame_offsets = Vec::with_capacity(n);
        let mut total = 0usize;
        for m in maps {
            frame_offsets.push(total);
            total += m.alpha.data.len();
        }
        // The raw pixels read get their places in the order first read: by the
        // predictions, the cross rows, then the ties.
        let mut raw = RawPlaces::default();
        let pixels: Vec<BandPixel> = order
            .iter()
            .map(|&(k, i)| {
                let alpha = maps[k].alpha.data[i as usize];
                let beta = beta_at(k, i as usize);
                let pred = per_camera[k][position[k][i as usize] as usize].1;
                let (predicted, taps, weights, inv_alpha) = match pred {
                    Some((j, base, weights)) => {
                        let taps = raw.taps(&slot, maps[j].alpha.width, j, base);
                        (true, taps, weights, 1.0 / alpha)
                    }
                    None => (false, [0; 4], [0.0; 4], 1.0 / (alpha + beta)),
                };
                BandPixel {
                    camera: k as u8,
                    index: i,
                    inv_alpha,
                    direct: beta,
                    matte: (1.0 - alpha - beta).max(0.0),
                    predicted,
                    taps,
                    weights,
                }
            })
            .collect();
        let matte_pixels = (0..n)
            .map(|k| {
                let body: Vec<u32> = (0..maps[k].alpha.data.len())
                    .filter(|&i| maps[k].alpha.data[i] < s.matte_max && beta_at(k, i) < s.matte_max)
                    .map(|i| i as u32)
                    .collect();
                let step = body.len().div_ceil(MATTE_SAMPLES).max(1);
                body.into_iter().step_by(step).collect()
            })
            .collect();
        let cross: Vec<Vec<CrossTie>> = order
            .iter()
            .map(|&(k, i)| {
                per_camera[k][position[k][i as usize] as usize]
                    .2
                    .iter()
                    .map(|&(j, base, w)| {
                        // The weights carry the tie's α² (they sum to it times 1/ρ_j).
                        let scale = w.iter().sum::<f32>() / gain(j);
                        (
                            raw.taps(&slot, maps[j].alpha.width, j, base),
                            w,
                            gain(k) * scale,
                        )
                    })
                    .collect()
            })
            .collect();
        let (rows, entries, cross_rows) = Self::system(maps, &pixels, &slot, &mut raw, &cross, s);
        let unknown: Vec<bool> = pixels
            .iter()
            .map(|p| !p.predicted && p.direct > DIRECT_UNKNOWN)
            .collect();
        let (normal_rows, normal_cols, pair_slots, diagonal_slots) =
            Self::normal_structure(pixels.len(), &rows, &entries);
        let mut coupled: Vec<bool> = pixels
            .iter()
            .map(|p| p.predicted && p.taps.iter().any(|&t| t & RAW == 0))
            .collect();
        for (c, x) in coupled.iter_mut().zip(&cross) {
            *c |= !x.is_empty();
        }
        let mut unmixer = Unmixer {
            coupled,
            unknown,
            raw_reads: raw.reads,
            usual: Usual::default(),
            frame_pixels: total,
            rows,
            entries,
            normal_rows,
            normal_cols,
            pair_slots,
            diagonal_slots,
            cross_rows,
            pixels,
            written,
            frame_offsets,
            matte_pixels,
            matte_default: s.matte_default,
            iterations: s.iterations,
            rounds: s.rounds.max(1),
            lut: linear_from_srgb8_table(),
            encode: encode_table(),
        };
        let mut usual = Usual::default();
        let none_saturated = vec![false; unmixer.raw_reads.len()];
        unmixer.weights(
            &unmixer.unknown,
            &none_saturated,
            &mut usual.weight,
            &mut usual.prior,
        );
        unmixer.couple(&usual.weight, &mut usual.coupling);
        unmixer.normal(
            &usual.weight,
            &usual.prior,
            &usual.coupling,
            &mut usual.normal,
        );
        unmixer.usual = usual;
        unmixer
    }

    /// Band pixels unmixed per frame, per camera.
    pub fn band_pixels(&self) -> Vec<usize> {
        let mut count = vec![0; self.frame_offsets.len()];
        for p in &self.pixels {
            count[p.camera as usize] += 1;
        }
        count
    }

    /// The body's radiance M of camera `k` in a frame (linear, per channel).
    fn matte_level(&self, k: usize, frame: &[u8]) -> [f32; 3] {
        let px = &self.matte_pixels[k];
        if px.is_empty() {
            return [self.matte_default; 3];
        }
        let mut sum = [0.0f64; 3];
        for &i in px {
            let o = 3 * i as usize;
            for ch in 0..3 {
                sum[ch] += self.lut[frame[o + ch] as usize] as f64;
            }
        }
        sum.map(|v| (v / px.len() as f64) as f32)
    }

    /// The structure of the normal matrix of the rows `rows` (entries `entries`) over
    /// `m` pixels: its rows' first entries and columns (sorted), the slot each ordered
    /// pair of a row's entries adds to, and each pixel's diagonal slot.
    fn normal_structure(
        m: usize,
        rows: &[Row],
        entries: &[(u32, f32)],
    ) -> (Vec<u32>, Vec<u32>, Vec<u32>, Vec<u32>) {
        let mut pairs: Vec<(u32, u32)> = Vec::new();
        let mut start = 0usize;
        for r in rows {
            let e = &entries[start..r.end as usize];
            for &(a, _) in e {
                pairs.extend(e.iter().map(|&(b, _)| (a, b)));
            }
            start = r.end as usize;
        }
        pairs.extend((0..m as u32).map(|i| (i, i)));
        let mut unique = pairs.clone();
        unique.sort_unstable();
        unique.dedup();
        let mut normal_rows = vec![0u32; m + 1];
        for &(a, _) in &unique {
            normal_rows[a as usize + 1] += 1;
        }
        for i in 0..m {
            normal_rows[i + 1] += normal_rows[i];
        }
        let normal_cols: Vec<u32> = unique.iter().map(|&(_, b)| b).collect();
        let slot_of = |a: u32, b: u32| {
            let (lo, hi) = (
                normal_rows[a as usize] as usize,
                normal_rows[a as usize + 1] as usize,
            );
            (lo + normal_cols[lo..hi].partition_point(|&c| c < b)) as u32
        };
        let diagonal_slots = (0..m as u32).map(|i| slot_of(i, i)).collect();
        pairs.truncate(pairs.len() - m);
        let pair_slots = pairs.iter().map(|&(a, b)| slot_of(a, b)).collect();
        (normal_rows, normal_cols, pair_slots, diagonal_slots)
    }

    /// The least-squares rows of the band pixels: one data row each, and the
    /// smoothness rows between neighbours (a band pixel and its right and lower band
    /// neighbours, a band pixel and any interior neighbour).
    fn system(
        maps: &[CameraMaps<'_>],
        pixels: &[BandPixel],
        slot: &[Vec<u32>],
        raw: &mut RawPlaces,
        cross: &[Vec<CrossTie>],
        s: &UnmixSettings,
    ) -> System {
        let nu = s.cross.max(0.0).sqrt();
        let mut cross_rows = Vec::new();
        let mu = s.smoothness.max(0.0).sqrt();
        let mut rows = Vec::new();
        let mut all = Vec::new();
        let mut push = |entries: &[(u32, f32)], rhs: Rhs, rows: &mut Vec<Row>| {
            all.extend_from_slice(entries);
            rows.push(Row {
                end: all.len() as u32,
                rhs,
            });
        };
        for (si, p) in pixels.iter().enumerate() {
            let si = si as u32;
            let mut e = Vec::with_capacity(5);
            if p.predicted {
                e.push((si, 1.0 / p.inv_alpha));
                for (&t, &w) in p.taps.iter().zip(&p.weights) {
                    if t & RAW == 0 {
                        e.push((t, p.direct * w));
                    }
                }
            } else {
                e.push((si, 1.0 / p.inv_alpha));
            }
            push(&e, Rhs::Data(si), &mut rows);
            // x·g_k = Σ w·x_t·g_j (g: 1/ρ): the same light through another camera.
            for (taps, w, gk) in &cross[si as usize] {
                let mut e = vec![(si, nu * gk)];
                let mut raw_w = [0.0f32; 4];
                for (i, (&t, &wt)) in taps.iter().zip(w).enumerate() {
                    if t & RAW == 0 {
                        e.push((t, -nu * wt));
                    } else {
                        raw_w[i] = nu * wt;
                    }
                }
                push(&e, Rhs::Cross(cross_rows.len() as u32), &mut rows);
                cross_rows.push((*taps, raw_w));
            }
            if mu == 0.0 {
                continue;
            }
            let k = p.camera as usize;
            let a = maps[k].alpha;
            let (w, h) = (a.width as i64, a.height as i64);
            let (x, y) = ((p.index as i64) % w, (p.index as i64) / w);
            for (dx, dy) in [(1, 0), (0, 1), (-1, 0), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let ni = (ny * w + nx) as usize;
                let forward = dx + dy > 0;
                match slot[k][ni] {
                    u32::MAX if a.data[ni] >= s.alpha_max => push(
                        &[(si, mu)],
                        Rhs::Tie(raw.place(k, ni as u32), si),
                        &mut rows,
                    ),
                    u32::MAX => {}
                    q if forward => push(&[(si, mu), (q, -mu)], Rhs::Zero(si, q), &mut rows),
                    _ => {}
                }
            }
        }
        (rows, all, cross_rows)
    }

    /// Unmixes every camera's band pixels of one set of 8-bit sRGB frames (RGB
    /// interleaved) in place.
    ///
    /// # Panics
    /// If there is not one frame per camera or a frame is smaller than its camera.
    pub fn apply_rgb8(&self, frames: &mut [Vec<u8>], scratch: &mut UnmixScratch) {
        assert_eq!(
            frames.len(),
            self.frame_offsets.len(),
            "one frame per camera"
        );
        let n = frames.len();
        for (k, f) in frames.iter().enumerate() {
            let end = self.frame_offsets.get(k + 1).copied();
            if let Some(end) = end {
                assert!(
                    f.len() >= 3 * (end - self.frame_offsets[k]),
                    "frame {k} too small"
                );
            }
        }
        let matte: Vec<[f32; 3]> = (0..n).map(|k| self.matte_level(k, &frames[k])).collect();
        let lut = &self.lut;
        let UnmixScratch {
            work: sc,
            coupling,
            normal,
        } = scratch;
        // Every raw pixel read, decoded once, and whether it saturates; the same for the
        // band pixels' own readings.
        let decode = |k: u8, i: u32| {
            let (o, f) = (3 * i as usize, &frames[k as usize]);
            let c = [f[o], f[o + 1], f[o + 2]];
            (
                [lut[c[0] as usize], lut[c[1] as usize], lut[c[2] as usize]],
                c.contains(&255),
            )
        };
        sc.raw_values.clear();
        sc.raw_saturated.clear();
        for &(k, i) in &self.raw_reads {
            let (v, sat) = decode(k, i);
            sc.raw_values.push(v);
            sc.raw_saturated.push(sat);
        }
        sc.own_saturated.clear();
        // Each band pixel's own reading less its body light and its predictions from
        // raw (interior) pixels.
        sc.raw.clear();
        for p in &self.pixels {
            let (own, sat) = decode(p.camera, p.index);
            sc.own_saturated.push(sat);
            let mm = matte[p.camera as usize];
            let mut v: [f32; 3] = std::array::from_fn(|ch| own[ch] - p.matte * mm[ch]);
            if p.predicted {
                for (&t, &w) in p.taps.iter().zip(&p.weights) {
                    if t & RAW != 0 {
                        let d = sc.raw_values[(t & !RAW) as usize];
                        for ch in 0..3 {
                            v[ch] -= p.direct * w * d[ch];
                        }
                    }
                }
            }
            sc.raw.push(rgb4(v));
        }
        // Start: the direct light taken equal to the pixel's own.
        sc.x.clear();
        sc.x.extend(self.pixels.iter().zip(&sc.raw).map(|(p, r)| {
            let own = 1.0 / p.inv_alpha;
            let a = if p.predicted { own + p.direct } else { own };
            r.map(|v| (v / a).max(0.0))
        }));
        // Which band pixels' readings do not count this frame: all channels or none,
        // so that a fill keeps its colour. A data row whose pixel or whose prediction's
        // raw taps are saturated says only "at least": it is left out, and the pixel
        // follows its neighbours (a fill from both sides where a whole band saturates).
        sc.dropped.clear();
        sc.dropped.extend(
            self.pixels
                .iter()
                .zip(&sc.own_saturated)
                .zip(&self.unknown)
                .map(|((p, &own), &unknown)| {
                    let mut sat = own;
                    if p.predicted {
                        for &t in &p.taps {
                            sat |= if t & RAW != 0 {
                                sc.raw_saturated[(t & !RAW) as usize]
                            } else {
                                sc.own_saturated[t as usize]
                            };
                        }
                    }
                    sat || unknown
                }),
        );
        self.weights(
            &sc.dropped,
            &sc.raw_saturated,
            &mut sc.weight,
            &mut sc.prior,
        );
        // Each row's right-hand side.
        sc.rhs.clear();
        let mut start = 0usize;
        for r in &self.rows {
            sc.rhs.push(match r.rhs {
                Rhs::Data(si) => sc.raw[si as usize],
                Rhs::Tie(px, _) => {
                    let c = self.entries[start].1;
                    rgb4(sc.raw_values[px as usize].map(|v| v * c))
                }
                Rhs::Zero(..) => [0.0; 4],
                Rhs::Cross(ci) => {
                    let (taps, w) = &self.cross_rows[ci as usize];
                    let mut b = [0.0f32; 3];
                    for (&t, &wt) in taps.iter().zip(w) {
                        if t & RAW != 0 {
                            let v = sc.raw_values[(t & !RAW) as usize];
                            for ch in 0..3 {
                                b[ch] += wt * v[ch];
                            }
                        }
                    }
                    rgb4(b)
                }
            });
            start = r.end as usize;
        }
        sc.x0.clear();
        sc.x0.extend_from_slice(&sc.x);
        sc.base.clear();
        sc.base.extend_from_slice(&sc.weight);
        // A frame in which every reading counts has the system made with the
        // unmixer; others make their own.
        let usual = sc.weight == self.usual.weight && sc.prior == self.usual.prior;
        let coupling: &Coupling = if usual {
            &self.usual.coupling
        } else {
            self.couple(&sc.weight, coupling);
            coupling
        };
        // Robust rounds (iteratively reweighted least squares): a row that disagrees
        // with the solution by much more than the noise (a near object's parallax in a
        // prediction, an α error at a strong edge) counts less in the next round.
        for round in 0..self.rounds {
            if round > 0 {
                self.reweight(sc);
            }
            let n: &Normal = if round == 0 && usual {
                &self.usual.normal
            } else {
                self.normal(&sc.weight, &sc.prior, coupling, normal);
                normal
            };
            self.solve(coupling, n, sc);
        }
        for ((p, v), &w) in self.pixels.iter().zip(&sc.x).zip(&self.written) {
            if w {
                let o = 3 * p.index as usize;
                let f = &mut frames[p.camera as usize];
                for ch in 0..3 {
                    f[o + ch] = self.encode[encode_index(v[ch])];
                }
            }
        }
    }

    /// Each row's weight and each pixel's prior pull, with the band pixels `dropped`
    /// left out and the raw pixels `raw_saturated` saturated.
    fn weights(
        &self,
        dropped: &[bool],
        raw_saturated: &[bool],
        weight: &mut Vec<f32>,
        prior: &mut Vec<f32>,
    ) {
        // The smoothness acts only where the data cannot decide alone: at pixels that
        // are left out, and at pixels coupled to another camera's band pixels.
        let smooth = |s: u32| dropped[s as usize] || self.coupled[s as usize];
        weight.clear();
        prior.clear();
        prior.resize(self.pixels.len(), PRIOR);
        let mut start = 0usize;
        for r in &self.rows {
            weight.push(match r.rhs {
                Rhs::Data(si) => {
                    let (w, l) = if dropped[si as usize] {
                        (0.0, PRIOR * 1e-3)
                    } else {
                        (1.0, PRIOR)
                    };
                    prior[si as usize] = l;
                    w
                }
                // A saturated neighbour only bounds the light from below.
                Rhs::Tie(px, si) => {
                    if smooth(si) && !raw_saturated[px as usize] {
                        1.0
                    } else {
                        0.0
                    }
                }
                Rhs::Zero(a, b) => {
                    if smooth(a) || smooth(b) {
                        1.0
                    } else {
                        0.0
                    }
                }
                Rhs::Cross(ci) => {
                    // A tie to a reading that does not count would carry a fill.
                    let (taps, _) = &self.cross_rows[ci as usize];
                    let mut sat = dropped[self.entries[start].0 as usize];
                    for &t in taps {
                        sat |= if t & RAW == 0 {
                            dropped[t as usize]
                        } else {
                            raw_saturated[(t & !RAW) as usize]
                        };
                    }
                    if sat {
                        0.0
                    } else {
                        1.0
                    }
                }
            });
            start = r.end as usize;
        }
    }
}

impl Unmixer {
    /// The residual of row `row` (its entries from `start`) at the current solution,
    /// per channel.
    fn residual(&self, sc: &Work, row: usize, start: usize) -> Rgb4 {
        let end = self.rows[row].end as usize;
        let mut t = [0.0f32; 4];
        for &(c, a) in &self.entries[start..end] {
            let xc = sc.x[c as usize];
            for ch in 0..4 {
                t[ch] += a * xc[ch];
            }
        }
        std::array::from_fn(|ch| t[ch] - sc.rhs[row][ch])
    }

    /// Huber weights from the residuals: rows within [`ROBUST_SCALE`] keep their
    /// weight, others fall as 1/|r| (the largest channel's, so a row keeps its colour).
    fn reweight(&self, sc: &mut Work) {
        let mut start = 0usize;
        for ri in 0..self.rows.len() {
            let end = self.rows[ri].end as usize;
            if matches!(self.rows[ri].rhs, Rhs::Data(_) | Rhs::Cross(_)) {
                let r = self.residual(sc, ri, start);
                let big = r.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                let h = if big > ROBUST_SCALE {
                    ROBUST_SCALE / big
                } else {
                    1.0
                };
                sc.weight[ri] = sc.base[ri] * h;
            }
            start = end;
        }
    }

    /// Which pixels share a counting row with another under row weights `weight`
    /// (solved iteratively; the rest in closed form), and where their part of N lies in
    /// N. The robust rounds only rescale non-zero weights, so this holds for every round
    /// of a frame.
    fn couple(&self, weight: &[f32], c: &mut Coupling) {
        let m = self.pixels.len();
        c.involved.clear();
        c.involved.resize(m, false);
        let mut start = 0usize;
        for (ri, r) in self.rows.iter().enumerate() {
            let end = r.end as usize;
            if end - start >= 2 && weight[ri] > 0.0 {
                for &(p, _) in &self.entries[start..end] {
                    c.involved[p as usize] = true;
                }
            }
            start = end;
        }
        c.ilist.clear();
        c.ilist
            .extend((0..m as u32).filter(|&i| c.involved[i as usize]));
        // The coupled pixels' system on its own: N's rows of coupled pixels reach only
        // coupled pixels (a counting row that holds one holds only such). Its entries
        // are those of N's that some counting row fills.
        let mut filled = vec![false; self.normal_cols.len()];
        let (mut start, mut pair) = (0usize, 0usize);
        for (ri, r) in self.rows.iter().enumerate() {
            let len = r.end as usize - start;
            if weight[ri] != 0.0 {
                for &k in &self.pair_slots[pair..pair + len * len] {
                    filled[k as usize] = true;
                }
            }
            pair += len * len;
            start = r.end as usize;
        }
        let mut local = vec![u32::MAX; m];
        for (l, &i) in c.ilist.iter().enumerate() {
            local[i as usize] = l as u32;
        }
        c.local_rows.clear();
        c.local_cols.clear();
        c.local_slots.clear();
        c.local_rows.push(0);
        for &i in &c.ilist {
            let (a, b) = (
                self.normal_rows[i as usize] as usize,
                self.normal_rows[i as usize + 1] as usize,
            );
            for (k, &col) in (a..b).zip(&self.normal_cols[a..b]) {
                let l = local[col as usize];
                if filled[k] && l != u32::MAX {
                    c.local_cols.push(l);
                    c.local_slots.push(k as u32);
                }
            }
            c.local_rows.push(c.local_cols.len() as u32);
        }
    }

    /// N = AᵀWA + Λ for row weights `weight` and the prior `prior`, and the coupled
    /// pixels' part of it.
    fn normal(&self, weight: &[f32], prior: &[f32], c: &Coupling, v: &mut Normal) {
        v.values.clear();
        v.values.resize(self.normal_cols.len(), 0.0);
        let (mut start, mut pair) = (0usize, 0usize);
        for (ri, r) in self.rows.iter().enumerate() {
            let e = &self.entries[start..r.end as usize];
            let w = weight[ri];
            if w != 0.0 {
                let slots = &self.pair_slots[pair..pair + e.len() * e.len()];
                for (&(_, a), s) in e.iter().zip(slots.chunks_exact(e.len())) {
                    let wa = w * a;
                    for (&(_, b), &k) in e.iter().zip(s) {
                        v.values[k as usize] += wa * b;
                    }
                }
            }
            pair += e.len() * e.len();
            start = r.end as usize;
        }
        for (&k, &l) in self.diagonal_slots.iter().zip(prior) {
            v.values[k as usize] += l;
        }
        v.local_vals.clear();
        v.local_vals
            .extend(c.local_slots.iter().map(|&k| v.values[k as usize]));
        v.inverse_diagonal.clear();
        v.inverse_diagonal.extend(
            c.ilist
                .iter()
                .map(|&i| 1.0 / v.values[self.diagonal_slots[i as usize] as usize]),
        );
    }

    /// Preconditioned conjugate gradients on (AᵀWA + Λ)·x = AᵀWb + Λ·x₀ from the
    /// current x, with N (`normal`) made for the scratch's weights.
    fn solve(&self, c: &Coupling, normal: &Normal, sc: &mut Work) {
        let m = self.pixels.len();
        // g = AᵀWb + Λ·x₀.
        sc.g.clear();
        sc.g.extend(sc.x0.iter().zip(&sc.prior).map(|(x, &l)| x.map(|v| l * v)));
        let mut start = 0usize;
        for (ri, r) in self.rows.iter().enumerate() {
            let w = sc.weight[ri];
            if w != 0.0 {
                let wb = sc.rhs[ri].map(|v| w * v);
                for &(p, a) in &self.entries[start..r.end as usize] {
                    let g = &mut sc.g[p as usize];
                    for ch in 0..4 {
                        g[ch] += a * wb[ch];
                    }
                }
            }
            start = r.end as usize;
        }
        // Pixels that share no counting row with another are solved in closed form;
        // the rest (the coupled seams, the fills) by conjugate gradients on their part
        // of N.
        for i in 0..m {
            if !c.involved[i] {
                let d = normal.values[self.diagonal_slots[i] as usize];
                sc.x[i] = sc.g[i].map(|v| v / d);
            }
        }
        let n = c.ilist.len();
        sc.xl.clear();
        sc.xl.extend(c.ilist.iter().map(|&i| sc.x[i as usize]));
        sc.gl.clear();
        sc.gl.extend(c.ilist.iter().map(|&i| sc.g[i as usize]));
        for v in [&mut sc.r, &mut sc.p, &mut sc.q] {
            v.clear();
            v.resize(n, [0.0; 4]);
        }
        let (rows, cols, vals) = (&c.local_rows, &c.local_cols, &normal.local_vals);
        let inverse_diagonal = &normal.inverse_diagonal;
        // Jacobi-preconditioned: z = r·d, kept only as the sums and p need it.
        spmv_dot(rows, cols, vals, &sc.xl, &mut sc.q);
        let mut rz = [0.0f64; 4];
        let first =
            sc.r.iter_mut()
                .zip(&mut sc.p)
                .zip(sc.gl.iter().zip(&sc.q))
                .zip(inverse_diagonal);
        for (((r, p), (g, q)), &d) in first {
            for ch in 0..4 {
                r[ch] = g[ch] - q[ch];
                let z = r[ch] * d;
                p[ch] = z;
                rz[ch] += r[ch] as f64 * z as f64;
            }
        }
        for _ in 0..self.iterations {
            let pq = spmv_dot(rows, cols, vals, &sc.p, &mut sc.q);
            let step: [f32; 4] = std::array::from_fn(|ch| {
                if pq[ch] > 0.0 {
                    (rz[ch] / pq[ch]) as f32
                } else {
                    0.0
                }
            });
            let mut rz_next = [0.0f64; 4];
            let updates = sc
                .xl
                .iter_mut()
                .zip(&mut sc.r)
                .zip(sc.p.iter().zip(&sc.q))
                .zip(inverse_diagonal);
            for (((x, r), (p, q)), &d) in updates {
                for ch in 0..4 {
                    x[ch] += step[ch] * p[ch];
                    r[ch] -= step[ch] * q[ch];
                    rz_next[ch] += r[ch] as f64 * (r[ch] * d) as f64;
                }
            }
            let beta: [f32; 4] = std::array::from_fn(|ch| {
                if rz[ch] > 0.0 {
                    (rz_next[ch] / rz[ch]) as f32
                } else {
                    0.0
                }
            });
            for ((p, r), &d) in sc.p.iter_mut().zip(&sc.r).zip(inverse_diagonal) {
                for ch in 0..4 {
                    p[ch] = r[ch] * d + beta[ch] * p[ch];
                }
            }
            rz = rz_next;
        }
        for (&i, &v) in c.ilist.iter().zip(&sc.xl) {
            sc.x[i as usize] = v;
        }
    }

    /// Every pixel of every camera that the unmixing reads (its band pixels, their
    /// predictions' taps, the interior neighbours it ties to and the body pixels):
    /// what a photometric correction before it must cover.
    pub fn reads(&self) -> Vec<Vec<bool>> {
        let n = self.frame_offsets.len();
        let sizes: Vec<usize> = (0..n)
            .map(|k| {
                self.frame_offsets
                    .get(k + 1)
                    .copied()
                    .unwrap_or(self.frame_pixels)
                    - self.frame_offsets[k]
            })
            .collect();
        let mut read: Vec<Vec<bool>> = sizes.iter().map(|&s| vec![false; s]).collect();
        // Every raw pixel is read by some prediction, tie or cross row.
        for &(k, i) in &self.raw_reads {
            read[k as usize][i as usize] = true;
        }
        for p in &self.pixels {
            read[p.camera as usize][p.index as usize] = true;
        }
        for (k, px) in self.matte_pixels.iter().enumerate() {
            for &i in px {
                read[k][i as usize] = true;
            }
        }
        read
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::image::{linear_from_srgb, srgb8_from_linear};
    use hemicam_core::RigSpec;

    /// A band that sees the dark body past its edge (the centre camera's rim): every
    /// pixel unmixed on its own, a sharp pattern kept sharp, the body's level read
    /// from the frame.
    #[test]
    fn a_band_past_a_dark_body_is_unmixed_pixel_by_pixel() {
        let rig = RigSpec::prototype().build().unwrap();
        let (w, h) = (640u32, 480u32);
        let body = 0.02f32;
        let own = |x: u32, y: u32| {
            if (x / 3 + y / 5).is_multiple_of(2) {
                0.8f32
            } else {
                0.05
            }
        };
        let alpha_at = |x: u32| match x {
            0..200 => 0.0,
            200..260 => 0.3 + 0.69 * (x - 200) as f32 / 60.0,
            _ => 1.0,
        };
        let ones = Image::filled(w, h, 1.0f32);
        let alpha = Image {
            width: w,
            height: h,
            data: (0..w * h).map(|i| alpha_at(i % w)).collect(),
        };
        let maps: Vec<CameraMaps> = (0..rig.cameras.len())
            .map(|k| CameraMaps {
                alpha: if k == 0 { &alpha } else { &ones },
                direct: None,
            })
            .collect();
        let u = Unmixer::new(&rig, &maps, None, &UnmixSettings::default());
        assert_eq!(u.band_pixels()[0], (60 * h) as usize);
        assert!(u.band_pixels()[1..].iter().all(|&n| n == 0));
        let mut frames: Vec<Vec<u8>> = vec![vec![0u8; (3 * w * h) as usize]; 7];
        for y in 0..h {
            for x in 0..w {
                let a = alpha_at(x);
                let v = srgb8_from_linear(a * own(x, y) + (1.0 - a) * body);
                let o = 3 * (y * w + x) as usize;
                frames[0][o..o + 3].fill(v);
            }
        }
        u.apply_rgb8(&mut frames, &mut UnmixScratch::default());
        let mut worst = 0.0f32;
        for y in 0..h {
            for x in 200..260 {
                let got = linear_from_srgb(frames[0][3 * (y * w + x) as usize] as f32 / 255.0);
                // 8-bit steps of the reading, divided by α.
                let tolerance = 0.006 / alpha_at(x) + 0.004;
                let err = (got - own(x, y)).abs();
                assert!(err <= tolerance, "({x}, {y}): {got} for {}", own(x, y));
                worst = worst.max(err);
            }
        }
        assert!(worst > 0.0, "nothing was compared");
    }

    /// An unmixer of the prototype whose every camera has α rising from 0 to 1 over its
    /// first 100 columns, the rest of the aperture 80 % direct light; and seven frames
    /// of scattered codes from `low` to `low + span - 1`.
    fn ramp_unmixer_and_frames(low: u32, span: u32) -> (Unmixer, Vec<Vec<u8>>) {
        let rig = RigSpec::prototype().build().unwrap();
        let (w, h) = (640u32, 480u32);
        let alpha = Image {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| ((i % w) as f32 / 100.0).min(1.0))
                .collect(),
        };
        let direct = alpha.map(|a| (1.0 - a) * 0.8);
        let maps: Vec<CameraMaps> = (0..rig.cameras.len())
            .map(|_| CameraMaps {
                alpha: &alpha,
                direct: Some(&direct),
            })
            .collect();
        let u = Unmixer::new(&rig, &maps, None, &UnmixSettings::default());
        let frames: Vec<Vec<u8>> = (0..7u32)
            .map(|k| {
                (0..3 * w * h)
                    .map(|i| {
                        (low + (i.wrapping_mul(2654435761) >> 13).wrapping_add(k * 31) % span) as u8
                    })
                    .collect()
            })
            .collect();
        (u, frames)
    }

    /// The same answer on one thread as on several (the sums run in a fixed order).
    #[test]
    fn the_result_does_not_depend_on_the_thread_count() {
        let (u, frames) = ramp_unmixer_and_frames(0, 256);
        let run = |threads: usize| {
            let mut f = frames.clone();
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| u.apply_rgb8(&mut f, &mut UnmixScratch::default()));
            f
        };
        assert!(run(1) == run(3));
    }

    /// A frame in which nothing saturates is solved with the system made once with the
    /// unmixer: the same bytes as making it for the frame.
    #[test]
    fn the_usual_system_is_the_frames_own() {
        let (u, frames) = ramp_unmixer_and_frames(20, 200);
        let mut usual = frames.clone();
        u.apply_rgb8(&mut usual, &mut UnmixScratch::default());
        // Without the usual system every frame makes its own.
        let mut own = frames.clone();
        let bare = Unmixer {
            usual: Usual::default(),
            ..u.clone()
        };
        bare.apply_rgb8(&mut own, &mut UnmixScratch::default());
        assert!(usual != frames, "nothing was unmixed");
        assert!(usual == own);
    }
}
