//! Photometric correction: each camera's frame turned into what the ideal camera (sRGB,
//! exposure 1, white balance 1, no vignetting; [`hemicam_core::photometric`]) would
//! have recorded, before mixing compensation and the remap — so both keep working on
//! sRGB codes of the light that reached the lens, and the cells agree.
//!
//! Code Z of channel c at pixel p becomes the sRGB code of f⁻¹(Z) / (g_c · V(p)), g_c
//! = exposure · white balance_c · (a tracked per-frame gain, [`CameraCorrection::set_gains`]).
//! Per frame this costs a table look-up and a multiply per value, no powers (a second
//! look-up for the darkest values only): with x = f⁻¹(Z) / g_c, the sRGB curve's two
//! segments give
//! enc(x / V) = L(x) / V where that is below 10.31 (the linear segment, L(x) = 255 ·
//! 12.92 · x), else P(x) · V^(−1/2.4) − K (the power segment, P(x) = 255 · 1.055 ·
//! x^(1/2.4), K = 0.055 · 255). L and P are tables per channel over the codes Z, 1 / V and
//! V^(−1/2.4) maps over the pixels. [`CameraCorrection::apply_exact`] is the oracle in
//! `f64`; the per-frame loop agrees with it to one code (tested).
//!
//! Exposure tracking, from each camera's own frames and the seams, lives in
//! [`ExposureTracker`].

use hemicam_core::photometric::{vignetting_at, Photometric};
use hemicam_core::rig::{Camera, Rig};
use rayon::prelude::*;

use crate::kernel::Kernel;

/// The fixed-point unit of the per-pixel fall-off factor V^(−1/2.4) (which lies in
/// 1…4 for fall-offs down to 3 %).
const M_ONE: u32 = 1 << 14;
/// Its inverse.
const M_UNIT: f32 = 1.0 / M_ONE as f32;

/// The offset of the sRGB curve's power segment, in 8-bit codes.
const K: f32 = 0.055 * 255.0;
/// The sRGB code where the linear segment ends.
const LINEAR_END: f32 = 0.040_45 * 255.0;

/// sRGB code (0…255 scale, not clamped above) of a linear value ≥ 0.
fn srgb_code_unclamped(x: f64) -> f64 {
    if x <= 0.003_130_8 {
        255.0 * 12.92 * x.max(0.0)
    } else {
        255.0 * (1.055 * x.powf(1.0 / 2.4) - 0.055)
    }
}

/// The SIMD loops: the same arithmetic as [`CameraCorrection::vignetted_scalar`] in
/// the same order (separate multiply and subtract, no fused multiply-add), so the same
/// bytes.
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::{K, LINEAR_END, M_UNIT};
    use std::arch::x86_64::*;

    /// Corrects whole groups of eight pixels of one span; returns how many pixels it did
    /// (the rest, fewer than eight, are the caller's).
    ///
    /// # Safety
    /// AVX2 must be available; `vals` holds three values per pixel of `m` and `inv_v`
    /// (the same length).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn vignetted_avx2(
        lin: &[[f32; 256]; 3],
        pow: &[[f32; 256]; 3],
        vals: &mut [u8],
        m: &[u16],
        inv_v: &[f32],
    ) -> usize {
        let groups = m.len().min(inv_v.len()).min(vals.len() / 3) / 8;
        // The 24 values of eight pixels as three vectors of eight: value j is channel
        // j mod 3 of pixel j / 3.
        let chan = [
            _mm256_setr_epi32(0, 256, 512, 0, 256, 512, 0, 256),
            _mm256_setr_epi32(512, 0, 256, 512, 0, 256, 512, 0),
            _mm256_setr_epi32(256, 512, 0, 256, 512, 0, 256, 512),
        ];
        let spread = [
            _mm256_setr_epi32(0, 0, 0, 1, 1, 1, 2, 2),
            _mm256_setr_epi32(2, 3, 3, 3, 4, 4, 4, 5),
            _mm256_setr_epi32(5, 5, 6, 6, 6, 7, 7, 7),
        ];
        // The low byte of each 32-bit lane, gathered into the low 8 bytes.
        let low_bytes = _mm256_setr_epi8(
            0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 0, 4, 8, 12, -1, -1, -1,
            -1, -1, -1, -1, -1, -1, -1, -1, -1,
        );
        let join = _mm256_setr_epi32(0, 4, 1, 1, 1, 1, 1, 1);
        let unit = _mm256_set1_ps(M_UNIT);
        let (k, knee, top, half, zero) = (
            _mm256_set1_ps(K),
            _mm256_set1_ps(LINEAR_END),
            _mm256_set1_ps(255.0),
            _mm256_set1_ps(0.5),
            _mm256_setzero_ps(),
        );
        let (lin, pow) = (lin.as_ptr() as *const f32, pow.as_ptr() as *const f32);
        for g in 0..groups {
            // SAFETY: group g's 24 values and 8 factors lie inside the slices (groups
            // is bounded by all three lengths); the table indices are channel·256 + a
            // byte, inside the 3 × 256 tables.
            unsafe {
                let p = vals.as_mut_ptr().add(24 * g);
                let mi =
                    _mm256_cvtepu16_epi32(_mm_loadu_si128(m.as_ptr().add(8 * g) as *const __m128i));
                let mv = _mm256_mul_ps(_mm256_cvtepi32_ps(mi), unit);
                for (q, (c, s)) in chan.iter().zip(&spread).enumerate() {
                    let z = _mm256_cvtepu8_epi32(_mm_loadl_epi64(p.add(8 * q) as *const __m128i));
                    let idx = _mm256_add_epi32(z, *c);
                    let mq = _mm256_permutevar8x32_ps(mv, *s);
                    let mut o =
                        _mm256_sub_ps(_mm256_mul_ps(_mm256_i32gather_ps::<4>(pow, idx), mq), k);
                    let dark = _mm256_cmp_ps::<_CMP_LT_OQ>(o, knee);
                    if _mm256_movemask_ps(dark) != 0 {
                        let iv = _mm256_loadu_ps(inv_v.as_ptr().add(8 * g));
                        let iq = _mm256_permutevar8x32_ps(iv, *s);
                        let l = _mm256_mul_ps(_mm256_i32gather_ps::<4>(lin, idx), iq);
                        o = _mm256_blendv_ps(o, l, dark);
                    }
                    let o = _mm256_add_ps(_mm256_min_ps(_mm256_max_ps(o, zero), top), half);
                    let bytes = _mm256_shuffle_epi8(_mm256_cvttps_epi32(o), low_bytes);
                    let packed = _mm256_permutevar8x32_epi32(bytes, join);
                    _mm_storel_epi64(p.add(8 * q) as *mut __m128i, _mm256_castsi256_si128(packed));
                }
            }
        }
        8 * groups
    }
}

/// One camera's correction.
#[derive(Clone, Debug)]
pub struct CameraCorrection {
    model: Photometric,
    width: u32,
    height: u32,
    /// f⁻¹ of every code.
    decode: [f64; 256],
    /// Per channel and code Z, L(x) and P(x) of x = f⁻¹(Z) / g_c (module docs).
    lin: [[f32; 256]; 3],
    pow: [[f32; 256]; 3],
    /// Per channel, the output byte where there is no fall-off.
    bytes: [[u8; 256]; 3],
    /// Per pixel, 1 / V, and V^(−1/2.4) in units of 1 / [`M_ONE`] (half the memory
    /// to stream per frame: the loop is bound by it); empty without vignetting. 1 / V
    /// is read only for the darkest values.
    inv_v: Vec<f32>,
    m: Vec<u16>,
    /// The tracked gains on top of the model's (1 until tracked).
    gains: [f64; 3],
    /// Runs of pixels (first index, length) to correct; `None`: all.
    spans: Option<Vec<(u32, u32)>>,
}

impl CameraCorrection {
    /// The correction of a camera, `None` for the ideal camera.
    pub fn new(cam: &Camera) -> Option<Self> {
        (!cam.photometric.is_identity()).then(|| Self::build(cam))
    }

    /// The correction of a camera, the ideal one included (which does nothing until
    /// gains are set).
    pub fn build(cam: &Camera) -> Self {
        let k = cam.intrinsics;
        let (mut inv_v, mut m) = (Vec::new(), Vec::new());
        if !cam.photometric.vignetting.is_none() {
            inv_v.reserve((k.width * k.height) as usize);
            m.reserve((k.width * k.height) as usize);
            for y in 0..k.height {
                for x in 0..k.width {
                    let v = vignetting_at(cam, x as f64, y as f64);
                    inv_v.push((1.0 / v) as f32);
                    m.push(
                        (v.powf(-1.0 / 2.4) * M_ONE as f64)
                            .round()
                            .min(u16::MAX as f64) as u16,
                    );
                }
            }
        }
        let mut c = CameraCorrection {
            model: cam.photometric.clone(),
            width: k.width,
            height: k.height,
            decode: cam.photometric.response.decode8_table(),
            lin: [[0.0; 256]; 3],
            pow: [[0.0; 256]; 3],
            bytes: [[0; 256]; 3],
            inv_v,
            m,
            gains: [1.0; 3],
            spans: None,
        };
        c.set_gains([1.0; 3]);
        c
    }

    /// Sets per-channel gains on top of the model's (exposure and white balance as
    /// tracked from frame to frame); the frame is divided by them too.
    pub fn set_gains(&mut self, gains: [f64; 3]) {
        self.gains = gains;
        for (ch, extra) in gains.iter().enumerate() {
            let g = self.model.gain(ch) * extra;
            for z in 0..256 {
                let x = self.decode[z] / g;
                self.lin[ch][z] = (255.0 * 12.92 * x) as f32;
                self.pow[ch][z] = (255.0 * 1.055 * x.powf(1.0 / 2.4)) as f32;
                self.bytes[ch][z] = (srgb_code_unclamped(x).min(255.0) + 0.5) as u8;
            }
        }
    }

    /// The light that reached the lens at source pixel `pixel` (up to the model's and
    /// the tracked gains) where the camera recorded code `z`, and the size of one code
    /// step there: f⁻¹(z) / V(p), and half the span of the codes either side.
    fn linear(&self, z: u8, pixel: usize) -> (f64, f64) {
        let scale = self.inv_v.get(pixel).map_or(1.0, |&v| v as f64);
        (
            self.decode[z as usize] * scale,
            half_step(&self.decode, z as usize) * scale,
        )
    }

    /// The tracked gains on top of the model's.
    pub fn gains(&self) -> [f64; 3] {
        self.gains
    }

    /// The camera's model.
    pub fn model(&self) -> &Photometric {
        &self.model
    }

    /// Corrects an interleaved 8-bit RGB frame of the camera in place.
    ///
    /// # Panics
    /// If the frame is smaller than the camera's image.
    pub fn apply_rgb8(&self, frame: &mut [u8]) {
        self.apply_rgb8_kernel(Kernel::best(), frame);
    }

    /// [`CameraCorrection::apply_rgb8`] with a given inner loop (panics if the CPU lacks
    /// it): `scalar`, or `avx2` (eight pixels at a time, the tables read by gathers; the
    /// AVX-512 machines run it too). Every kernel gives the same bytes (tested).
    pub fn apply_rgb8_kernel(&self, kernel: Kernel, frame: &mut [u8]) {
        assert!(
            kernel.is_available(),
            "this CPU lacks the {} kernel",
            kernel.name()
        );
        let n = (self.width * self.height) as usize;
        let frame = &mut frame[..3 * n];
        let all = [(0u32, n as u32)];
        let spans: &[(u32, u32)] = self.spans.as_deref().unwrap_or(&all);
        for &(start, len) in spans {
            let (a, b) = (start as usize, (start + len) as usize);
            let vals = &mut frame[3 * a..3 * b];
            if self.m.is_empty() {
                for px in vals.chunks_exact_mut(3) {
                    for (ch, v) in px.iter_mut().enumerate() {
                        *v = self.bytes[ch][*v as usize];
                    }
                }
                continue;
            }
            let (m, inv_v) = (&self.m[a..b], &self.inv_v[a..b]);
            let done = match kernel {
                Kernel::Scalar => 0,
                #[cfg(target_arch = "x86_64")]
                // SAFETY: the kernel is available (asserted above); the slices are
                // one span's values and its pixels' factors, of matching lengths.
                Kernel::Avx2 | Kernel::Avx512 => unsafe {
                    simd::vignetted_avx2(&self.lin, &self.pow, vals, m, inv_v)
                },
                #[cfg(not(target_arch = "x86_64"))]
                _ => 0,
            };
            self.vignetted_scalar(&mut vals[3 * done..], &m[done..], &inv_v[done..]);
        }
    }

    /// The per-value loop with fall-off, pixel by pixel: the oracle of the SIMD loops.
    fn vignetted_scalar(&self, vals: &mut [u8], m: &[u16], inv_v: &[f32]) {
        for ((px, &m), &inv_v) in vals.chunks_exact_mut(3).zip(m).zip(inv_v) {
            let m = m as f32 * M_UNIT;
            for (ch, v) in px.iter_mut().enumerate() {
                let z = *v as usize;
                // The power segment's formula; below its start (x / V under the curve's
                // knee, the same test: the formula is increasing) the linear segment's.
                let mut o = self.pow[ch][z] * m - K;
                if o < LINEAR_END {
                    o = self.lin[ch][z] * inv_v;
                }
                *v = (o.min(255.0) + 0.5) as u8;
            }
        }
    }

    /// Corrects only the pixels where `needed` is true (and their row neighbours up to
    /// `radius` px, e.g. a compensation window's): the pixels the remap and the mixing
    /// compensation read ([`crate::RemapTable::source_usage`]). The others are left as
    /// recorded.
    ///
    /// # Panics
    /// If `needed` is not one flag per pixel.
    pub fn restrict_to(&mut self, needed: &[bool], radius: u32) {
        let (w, h) = (self.width as usize, self.height as usize);
        assert_eq!(needed.len(), w * h, "one flag per pixel");
        let r = radius as usize;
        let mut wanted = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                if needed[y * w + x] {
                    for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                        let row = &mut wanted[yy * w..(yy + 1) * w];
                        row[x.saturating_sub(r)..(x + r + 1).min(w)].fill(true);
                    }
                }
            }
        }
        let mut spans = Vec::new();
        for y in 0..h {
            let mut x = 0;
            while x < w {
                if wanted[y * w + x] {
                    let start = x;
                    while x < w && wanted[y * w + x] {
                        x += 1;
                    }
                    spans.push(((y * w + start) as u32, (x - start) as u32));
                } else {
                    x += 1;
                }
            }
        }
        self.spans = Some(spans);
    }

    /// The oracle: the exact model in `f64`, sRGB code of f⁻¹(Z) / (g_c · V(p)).
    pub fn apply_exact(&self, frame: &[u8]) -> Vec<u8> {
        frame
            .chunks_exact(3)
            .take((self.width * self.height) as usize)
            .enumerate()
            .flat_map(|(i, px)| {
                let v = if self.inv_v.is_empty() {
                    1.0
                } else {
                    1.0 / self.inv_v[i] as f64
                };
                (0..3).map(move |ch| {
                    let x =
                        self.decode[px[ch] as usize] / (self.model.gain(ch) * self.gains[ch] * v);
                    (srgb_code_unclamped(x).min(255.0) + 0.5) as u8
                })
            })
            .collect()
    }
}

/// The corrections of a rig's cameras (`None` for ideal ones).
#[derive(Clone, Debug)]
pub struct Correction {
    /// One per camera.
    pub cameras: Vec<Option<CameraCorrection>>,
}

impl Correction {
    /// The rig's correction, `None` when every camera is ideal (nothing to do).
    pub fn new(rig: &Rig) -> Option<Self> {
        let cameras: Vec<_> = rig.cameras.iter().map(CameraCorrection::new).collect();
        cameras
            .iter()
            .any(Option::is_some)
            .then_some(Correction { cameras })
    }

    /// Restricts every camera's correction to the pixels a table (and the mixing
    /// compensation's windows, `radius` px around them) reads.
    pub fn restrict_to(&mut self, table: &crate::RemapTable, radius: u32) {
        self.restrict_to_pixels(&table.source_usage(), radius);
    }

    /// Restricts every camera's correction to the pixels `needed[camera]` flags and
    /// `radius` px around them.
    pub fn restrict_to_pixels(&mut self, needed: &[Vec<bool>], radius: u32) {
        for (c, used) in self.cameras.iter_mut().zip(needed) {
            if let Some(c) = c {
                c.restrict_to(used, radius);
            }
        }
    }

    /// A correction for every camera, ideal ones included (as exposure tracking needs:
    /// it sets gains on all of them).
    pub fn every_camera(rig: &Rig) -> Self {
        Correction {
            cameras: rig
                .cameras
                .iter()
                .map(|c| Some(CameraCorrection::build(c)))
                .collect(),
        }
    }
}

/// The darkest raw code the tracker reads: every code but black (which is clipped).
/// The seams' sums weigh a place by its light, so dark places count little, and
/// excluding them by a threshold would keep, at a dark and flat seam, the places
/// rounded up and drop those rounded down: a bias of several per cent (12 here gave
/// 13 % on the studio's centre camera, 4 gave 3.8 %).
const TRACK_MIN_CODE: u8 = 1;
/// How much a side may change over [`SLOPE_SPAN`] px (relative) and still count as
/// flat: steeper means an edge between the samples. Where one code step is coarser
/// than that (the darkest codes), the steps of its two samples are the bound instead.
const FLAT_TOLERANCE: f64 = 0.1;

/// The brightest raw code the tracker reads: below clipping, which would read as a low
/// gain.
const TRACK_MAX_CODE: u8 = 250;

/// How far beyond its near sample each side's far sample lies (px).
pub const SLOPE_SPAN: u32 = 3;

/// One boundary between two cameras' cells: camera a, camera b (a < b), and per place
/// along it the remap's taps of the output pixels [a far, a near, b near, b far] on the
/// line across it, with how far (in units of [`SLOPE_SPAN`]) the point midway between
/// the near pixels lies beyond each ([`ExposureTracker::new`]).
type Seam = (u8, u8, Vec<SeamPlace>);

/// One place of a [`Seam`]: its four taps and its reach.
type SeamPlace = ([crate::remap::Tap; 4], f32);

/// Per-frame exposure and white-balance gains of every camera, from two measurements
/// (docs/photometric.md, "Following auto-exposure"):
///
/// - **Each camera's own frames.** Most of a camera's view is the same scene from one
///   frame to the next, so the ratio of a pixel's light between them is the change of
///   the camera's gain: per channel, over a sparse grid of pixels well exposed in both
///   frames, the median log ratio, then the ratio of the sums of light over the pixels
///   near it ([`temporal_change`]; what moved differs by more and drops out). It is
///   precise (many pixels, bright ones among them) but says nothing of where a camera
///   started, and it adds up its small errors.
/// - **The seams.** Both sides of a cell boundary see (nearly) the same scene, so the
///   ratio of their light there is the ratio of the cameras' gains. Samples across each
///   boundary are collected once from the remap table: on each side a near pixel `gap`
///   px from the boundary and a far one [`SLOPE_SPAN`] px beyond it. Every frame they are
///   read from the raw frames through the remap's taps, decoded by each camera's model
///   (the codes rounded once, as recorded, not again by the correction). Per place and
///   channel each side is extrapolated to the point midway between the near samples (so
///   that the scene's gradient across the seam does not read as a gain); over the
///   places where no edge lies between the samples, the middle half by ratio is kept and
///   the seam's ratio is that of the sides' sums. Its variance is a floor plus what its
///   code steps leave uncertain (a dark, flat seam reads the same one-code step at every
///   place, and goes on reading it until its cameras' exposures move across a step, so
///   a frame adds only the share of a step they moved). Least squares over all seams,
///   weighted by those variances, gives each camera's brightness ratio and, per
///   channel, colour ratio, with a faint pull toward no change.
///
/// Per camera the estimate is carried forward by its own frames' change, then moved
/// toward what the seams say by a Kalman update (its variance against theirs): it
/// starts loose (auto-exposure may sit ±20 % off the calibrated exposure), converges
/// as the seams accumulate, and the frames' own change keeps it from lagging a ramping
/// exposure. The means over cameras are held at 0 (the seams fix ratios only, and
/// auto-exposure loops swing about their set point). A camera no seam measures in a
/// frame keeps its estimate; one whose own change cannot be read (a cut) goes on at its
/// recent change per frame, which dies away.
#[derive(Clone, Debug)]
pub struct ExposureTracker {
    cameras: usize,
    /// Per camera, the remap's gain (1/ρ for a side camera) and its image size.
    source_gain: Vec<f64>,
    sources: Vec<(u32, u32)>,
    seams: Vec<Seam>,
    /// Per camera, its log exposure and its change per frame.
    exposure: Vec<ExposureState>,
    /// Per camera and channel, the log white balance relative to the exposure.
    balance: Vec<[f64; 3]>,
    /// Per camera, the variance of its log exposure estimate and of its log white
    /// balances.
    var_exposure: Vec<f64>,
    var_balance: Vec<f64>,
    /// Per camera, its raw codes at the sampled pixels ([`TEMPORAL_STRIDE`]) in the
    /// previous frame.
    previous: Vec<Vec<u8>>,
    /// Frames tracked.
    pub frames: u64,
}

impl ExposureTracker {
    /// The seams of a table (an equirectangular one wraps around in x), compared `gap`
    /// px to either side of each boundary.
    pub fn new(table: &crate::RemapTable, cameras: usize, gap: u32, wrap: bool) -> Self {
        use crate::remap::NO_CAMERA;
        let (w, h) = (table.width() as i64, table.height() as i64);
        let g = gap as i64;
        let cam = |x: i64, y: i64| -> u8 {
            if y < 0 || y >= h || (!wrap && (x < 0 || x >= w)) {
                return NO_CAMERA;
            }
            table.taps()[(y * w + x.rem_euclid(w)) as usize].camera
        };
        // Whether a pixel is a fill across a gap no camera sees (not a reading).
        let filled = |x: i64, y: i64| {
            y >= 0
                && y < h
                && table.seen_camera((y * w + x.rem_euclid(w)) as usize) == NO_CAMERA
                && cam(x, y) != NO_CAMERA
        };
        let idx = |x: i64, y: i64| (y * w + x.rem_euclid(w)) as u32;
        let d = SLOPE_SPAN as i64;
        let mut map: std::collections::BTreeMap<(u8, u8), Vec<SeamPlace>> = Default::default();
        for y in 0..h {
            for x in 0..w {
                let c = cam(x, y);
                if c == NO_CAMERA {
                    continue;
                }
                // A boundary between (x, y) and its right or lower neighbour.
                for (dx, dy) in [(1i64, 0i64), (0, 1)] {
                    let o = cam(x + dx, y + dy);
                    if o == NO_CAMERA || o == c {
                        continue;
                    }
                    // `gap` (and `gap + d`) px back into c's cell and on into o's,
                    // past any fill of a gap no camera sees.
                    let at = |t: i64| (x + dx * t, y + dy * t);
                    let skip = |t: i64, step: i64| {
                        let mut t = t;
                        for _ in 0..4 {
                            let p = at(t);
                            if !filled(p.0, p.1) {
                                break;
                            }
                            t += step;
                        }
                        t
                    };
                    let (tn, to) = (skip(-g, -1), skip(1 + g, 1));
                    let (cn, cf, on, of) = (at(tn), at(tn - d), at(to), at(to + d));
                    if [cn, cf]
                        .iter()
                        .any(|p| cam(p.0, p.1) != c || filled(p.0, p.1))
                        || [on, of]
                            .iter()
                            .any(|p| cam(p.0, p.1) != o || filled(p.0, p.1))
                    {
                        continue;
                    }
                    let i = |p: (i64, i64)| table.taps()[idx(p.0, p.1) as usize];
                    let (a, b, v) = if c < o {
                        (c, o, [i(cf), i(cn), i(on), i(of)])
                    } else {
                        (o, c, [i(of), i(on), i(cn), i(cf)])
                    };
                    // Both sides are extrapolated to the point midway between their
                    // near samples (past a fill, that is not the boundary pixel).
                    let reach = (to - tn) as f32 / 2.0 / SLOPE_SPAN as f32;
                    map.entry((a, b)).or_default().push((v, reach));
                }
            }
        }
        ExposureTracker {
            cameras,
            source_gain: (0..cameras)
                .map(|k| table.gains().get(k).map_or(1.0, |&g| g as f64 / 256.0))
                .collect(),
            sources: table.sources().to_vec(),
            seams: map
                .into_iter()
                .filter(|(_, v)| v.len() >= 16)
                .map(|((a, b), v)| (a, b, v))
                .collect(),
            exposure: vec![ExposureState::default(); cameras],
            balance: vec![[0.0; 3]; cameras],
            var_exposure: vec![PRIOR_EXPOSURE_SD * PRIOR_EXPOSURE_SD; cameras],
            var_balance: vec![PRIOR_BALANCE_SD * PRIOR_BALANCE_SD; cameras],
            previous: vec![Vec::new(); cameras],
            frames: 0,
        }
    }

    /// Tracks one set of frames, before they are corrected, and returns the gains to
    /// correct them with (per camera and channel, on top of each camera's model).
    ///
    /// First each camera's change since its previous frame, measured on its own
    /// pixels ([`temporal_change`]), is added to its estimate; a camera whose change
    /// cannot be measured (its first frame, a cut, a view that moved too much) goes on
    /// at its estimated change per frame. Then the seams are measured on the raw
    /// frames, decoded with each camera's model (so the 8-bit codes are rounded once,
    /// as recorded, not again by the correction), and each camera's estimate moves
    /// toward what they say by the weight of their information against its own (a
    /// Kalman update).
    pub fn track(&mut self, frames: &[Vec<u8>], correction: &Correction) -> Vec<[f64; 3]> {
        let cams: Vec<Option<&CameraCorrection>> =
            correction.cameras.iter().map(Option::as_ref).collect();
        // Each camera's change since its previous frame, the cameras in parallel.
        let changes: Vec<Option<[f64; 3]>> = self
            .previous
            .par_iter_mut()
            .zip(frames.par_iter())
            .zip(cams.par_iter())
            .map(|((previous, frame), cam)| {
                let cam = (*cam)?;
                let current: Vec<u8> = frame
                    .chunks_exact(3)
                    .step_by(TEMPORAL_STRIDE)
                    .flatten()
                    .copied()
                    .collect();
                let change = (previous.len() == current.len())
                    .then(|| temporal_change(previous, &current, &cam.decode))
                    .flatten();
                *previous = current;
                change
            })
            .collect();
        for (k, change) in changes.iter().enumerate() {
            if cams.get(k).copied().flatten().is_none() {
                continue;
            }
            let e = &mut self.exposure[k];
            match change {
                Some(d) => {
                    let lum = (d[0] + d[1] + d[2]) / 3.0;
                    e.x = (e.x + lum).clamp(-MAX_LOG_GAIN, MAX_LOG_GAIN);
                    e.v = 0.5 * e.v + 0.5 * lum;
                    for (w, dc) in self.balance[k].iter_mut().zip(d) {
                        *w = (*w + dc - lum).clamp(-MAX_LOG_GAIN, MAX_LOG_GAIN);
                    }
                    self.var_exposure[k] += TEMPORAL_SD * TEMPORAL_SD;
                    self.var_balance[k] += TEMPORAL_SD * TEMPORAL_SD;
                }
                None => {
                    e.x = (e.x + e.v).clamp(-MAX_LOG_GAIN, MAX_LOG_GAIN);
                    e.v *= 0.5;
                    self.var_exposure[k] += DRIFT_SD * DRIFT_SD;
                    self.var_balance[k] += 0.25 * DRIFT_SD * DRIFT_SD;
                }
            }
        }
        self.recentre();
        let measured = self.measure_seams(frames, &cams, &changes);
        let temporal: Vec<bool> = changes.iter().map(Option::is_some).collect();
        self.correct(&measured, &temporal);
        self.recentre();
        self.frames += 1;
        self.gains()
    }

    /// The seams of a set of raw frames: per seam, the sides' light per channel summed
    /// over the places kept, divided by the gains estimated so far, and how uncertain
    /// the codes leave its ratios.
    fn measure_seams(
        &self,
        frames: &[Vec<u8>],
        cams: &[Option<&CameraCorrection>],
        changes: &[Option<[f64; 3]>],
    ) -> Vec<Measured> {
        let gains = self.gains();
        let one = crate::remap::WEIGHT_ONE as f64;
        // Per camera and channel, what a tap's weighted sum is multiplied by: the
        // remap's gain over the weights' unit, the model's gain and the gains so far.
        let scales: Vec<[f64; 3]> = (0..self.cameras)
            .map(|k| {
                std::array::from_fn(|ch| {
                    let model = cams
                        .get(k)
                        .copied()
                        .flatten()
                        .map_or(1.0, |c| c.model.gain(ch));
                    self.source_gain[k] / (one * gains[k][ch] * model)
                })
            })
            .collect();
        // A tap's light and code step in channel ch (divided by the gains so far), or
        // `None` where a code it reads is black or near clipping.
        let read = |t: &crate::remap::Tap, ch: usize| -> Option<(f64, f64)> {
            let k = t.camera as usize;
            let (cam, frame) = (cams.get(k).copied().flatten()?, frames.get(k)?);
            let w = self.sources[k].0 as usize;
            let (mut v, mut st) = (0.0, 0.0);
            for (j, &wt) in t.weights.iter().enumerate() {
                if wt == 0 {
                    continue;
                }
                let px = t.index as usize + (j & 1) + (j >> 1) * w;
                let z = *frame.get(3 * px + ch)?;
                if !(TRACK_MIN_CODE..=TRACK_MAX_CODE).contains(&z) {
                    return None;
                }
                let (l, s) = cam.linear(z, px);
                v += wt as f64 * l;
                st += wt as f64 * s;
            }
            let scale = scales[k][ch];
            Some((v * scale, st * scale))
        };
        // Whether a side changes little enough from its far sample to its near one to
        // count as flat: by 10 %, or where the codes are coarser than that (the dark),
        // by their steps.
        let flat = |d: f64, v: f64, s_far: f64, s_near: f64| {
            d.abs() <= (FLAT_TOLERANCE * v).max(s_far + s_near)
        };
        // The seams in parallel (each summed in order: the same result on any number of
        // threads).
        self.seams
            .par_iter()
            .filter_map(|(a, b, samples)| {
                // Per place: both sides' light per channel, extrapolated to the boundary.
                let mut places: Vec<Place> = samples
                    .iter()
                    .filter_map(|(p, reach)| {
                        let reach = *reach as f64;
                        let (mut ea, mut eb) = ([0.0f64; 3], [0.0f64; 3]);
                        let mut steps = [[0.0f64; 3]; 2];
                        for ch in 0..3 {
                            let (mut l, mut st) = ([0.0f64; 4], [0.0f64; 4]);
                            for ((li, si), t) in l.iter_mut().zip(&mut st).zip(p) {
                                (*li, *si) = read(t, ch)?;
                            }
                            // No edge: each side nearly flat.
                            let (sa, sb) = (l[1] - l[0], l[2] - l[3]);
                            if !flat(sa, l[1], st[0], st[1]) || !flat(sb, l[2], st[3], st[2]) {
                                return None;
                            }
                            ea[ch] = l[1] + sa * reach;
                            eb[ch] = l[2] + sb * reach;
                            if ea[ch] <= 0.0 || eb[ch] <= 0.0 {
                                return None;
                            }
                            steps[0][ch] = st[1];
                            steps[1][ch] = st[2];
                        }
                        let r = (ea.iter().sum::<f64>() / eb.iter().sum::<f64>()).ln();
                        (r.abs() < 0.5).then_some(Place {
                            ratio: r,
                            a: ea,
                            b: eb,
                            steps,
                        })
                    })
                    .collect();
                if places.len() < 16 {
                    return None;
                }
                // The middle half by ratio (robust to the scene's edges), then the ratio of
                // the sides' sums over it: a mean of logs would read the darker side's
                // coarser 8-bit steps as a lower gain (E ln(x + n) < ln x).
                places.sort_unstable_by(|x, y| x.ratio.total_cmp(&y.ratio));
                let q = places.len() / 4;
                let (mut sa, mut sb) = ([0.0f64; 3], [0.0f64; 3]);
                let mut steps = [[0.0f64; 3]; 2];
                for p in &places[q..places.len() - q] {
                    for ch in 0..3 {
                        sa[ch] += p.a[ch];
                        sb[ch] += p.b[ch];
                        steps[0][ch] += p.steps[0][ch];
                        steps[1][ch] += p.steps[1][ch];
                    }
                }
                // How far the seam's 8-bit codes alone leave its ratios uncertain: a seam
                // across a flat, dark region reads the same one-code step at every place,
                // so many places do not average it out (uniform within ± half a step: a
                // variance of step² / 12 per side), per channel and for their sum.
                //
                // That error is the same from frame to frame until the side's light has
                // moved across its code steps: a frame adds, of it, only the share of a
                // step its camera's exposure moved since the previous frame (all of it
                // where that change is unknown), so the frames of a dark seam read at a
                // nearly constant exposure count as one reading, not as many.
                let floor = SEAM_SD * SEAM_SD / (places.len() as f64 / 64.0).max(1.0);
                let moved = |k: u8, ch: Option<usize>, rel: f64| -> f64 {
                    let change = changes.get(k as usize).copied().flatten();
                    change.map_or(1.0, |d| {
                        let d = ch.map_or((d[0] + d[1] + d[2]) / 3.0, |c| d[c]);
                        (d.abs() / rel.max(1e-9)).clamp(MIN_STEP_MOVED, 1.0)
                    })
                };
                let coded = |num: [f64; 2], den: [f64; 2], ch: Option<usize>| {
                    let rel = [num[0] / den[0], num[1] / den[1]];
                    floor
                        + rel[0] * rel[0] / (12.0 * moved(*a, ch, rel[0]))
                        + rel[1] * rel[1] / (12.0 * moved(*b, ch, rel[1]))
                };
                let total = |x: &[f64; 3]| x.iter().sum::<f64>();
                let variance = coded(
                    [total(&steps[0]), total(&steps[1])],
                    [total(&sa), total(&sb)],
                    None,
                );
                let channel = [0, 1, 2].map(|ch| {
                    coded([steps[0][ch], steps[1][ch]], [sa[ch], sb[ch]], Some(ch)) + variance
                });
                Some(Measured {
                    a: *a as usize,
                    b: *b as usize,
                    weight: 1.0 / variance,
                    channel_weight: channel.map(|v| 1.0 / v),
                    a_sums: sa,
                    b_sums: sb,
                })
            })
            .collect()
    }

    /// Moves the estimates toward what the measured seams say; `temporal[k]`: whether
    /// camera k's change was read from its own frames this frame.
    fn correct(&mut self, measured: &[Measured], temporal: &[bool]) {
        let n = self.cameras;
        // The brightness ratio of each seam, and each channel's ratio relative to it.
        let lum: Vec<f64> = measured
            .iter()
            .map(|m| (m.a_sums.iter().sum::<f64>() / m.b_sums.iter().sum::<f64>()).ln())
            .collect();
        let exposure_r = solve_ratios(n, measured, |_, m| m.weight, |i, _| lum[i]);
        let balance_r: Vec<Option<Vec<f64>>> = (0..3)
            .map(|ch| {
                solve_ratios(
                    n,
                    measured,
                    |_, m| m.channel_weight[ch],
                    |i, m| (m.a_sums[ch] / m.b_sums[ch]).ln() - lum[i],
                )
            })
            .collect();
        // Per camera, the information the seams measured this frame carry about it
        // (the sum of its seams' weights), for the brightness and per channel.
        let mut information = vec![0.0f64; n];
        let mut channel_information = vec![[0.0f64; 3]; n];
        for m in measured {
            for k in [m.a, m.b] {
                information[k] += m.weight;
                for (ci, cw) in channel_information[k].iter_mut().zip(m.channel_weight) {
                    *ci += cw;
                }
            }
        }
        for k in 0..n {
            // What remains of camera k's exposure after the gains it was corrected with
            // (this frame's prediction): the measurement is the prediction plus r,
            // weighed against the prediction by their variances (a Kalman update). A
            // camera no seam measured this frame keeps its prediction.
            if information[k] <= 0.0 {
                continue;
            }
            let noise = 1.0 / information[k];
            let gain = self.var_exposure[k] / (self.var_exposure[k] + noise);
            let innovation = exposure_r.as_ref().map_or(0.0, |r| r[k]);
            let e = &mut self.exposure[k];
            e.x = (e.x + gain * innovation).clamp(-MAX_LOG_GAIN, MAX_LOG_GAIN);
            if !temporal[k] {
                // Without the camera's own frames, the seams also tell its change per
                // frame.
                e.v = (e.v + 0.3 * gain * innovation).clamp(-MAX_LOG_STEP, MAX_LOG_STEP);
            }
            self.var_exposure[k] *= 1.0 - gain;
            // Per channel, weighed by how finely that channel's codes resolve it.
            let mut shrink = 0.0;
            for (ch, (w, r)) in self.balance[k].iter_mut().zip(&balance_r).enumerate() {
                let noise = 1.0 / channel_information[k][ch];
                let gain = self.var_balance[k] / (self.var_balance[k] + noise);
                *w = (*w + gain * r.as_ref().map_or(0.0, |r| r[k]))
                    .clamp(-MAX_LOG_GAIN, MAX_LOG_GAIN);
                shrink += gain / 3.0;
            }
            self.var_balance[k] *= 1.0 - shrink;
        }
    }

    /// Keeps the means over cameras at zero (the seams fix ratios only).
    fn recentre(&mut self) {
        let n = self.cameras as f64;
        let mean = self.exposure.iter().map(|e| e.x).sum::<f64>() / n;
        let mean_v = self.exposure.iter().map(|e| e.v).sum::<f64>() / n;
        for e in &mut self.exposure {
            e.x -= mean;
            e.v -= mean_v;
        }
        for ch in 0..3 {
            let mean = self.balance.iter().map(|w| w[ch]).sum::<f64>() / n;
            for w in &mut self.balance {
                w[ch] -= mean;
            }
        }
    }

    /// Number of seams (pairs of cameras) it measures.
    pub fn seams(&self) -> usize {
        self.seams.len()
    }

    /// The gains per camera and channel of the frame last measured (geometric mean 1
    /// over cameras, per channel).
    pub fn gains(&self) -> Vec<[f64; 3]> {
        self.exposure
            .iter()
            .zip(&self.balance)
            .map(|(e, w)| w.map(|wc| (e.x + wc).exp()))
            .collect()
    }
}

/// One place along a seam: the log ratio of the sides' brightness, their light per
/// channel extrapolated to the boundary, and per side and channel the size of one code
/// step at the near sample.
struct Place {
    ratio: f64,
    a: [f64; 3],
    b: [f64; 3],
    steps: [[f64; 3]; 2],
}

/// The spread of a camera's log exposure the tracker starts from (auto-exposure moves
/// it by some ±20 % about the calibrated exposure).
const PRIOR_EXPOSURE_SD: f64 = 0.2;
/// The spread of its log white balance (calibrated; auto white balance moves it a
/// little).
const PRIOR_BALANCE_SD: f64 = 0.03;
/// How much a frame-to-frame change measured on a camera's own pixels may be off (log).
/// Measured against the simulator's auto-exposure (studio and forest, seeds 3, 5, 7) it
/// is off by under 1e-5 a frame on average and adds up to at most 0.3 % over 60
/// frames; this leaves room for noise and motion, and still lets the seams' readings
/// average over some tens of frames.
const TEMPORAL_SD: f64 = 0.001;
/// How much a camera's exposure may change unmeasured in a frame (log).
const DRIFT_SD: f64 = 0.03;
/// The spread of a seam's brightness ratio from all but its codes' steps (the scene's
/// own change across the boundary, the cameras' different blur), for 64 places kept.
const SEAM_SD: f64 = 0.01;

/// The least share of a code step a camera's change in a frame counts as having moved
/// a seam's rounding by (a frame never adds nothing).
const MIN_STEP_MOVED: f64 = 0.1;

/// Every how many pixels a camera's frame is sampled for its change from frame to frame.
const TEMPORAL_STRIDE: usize = 29;
/// The raw codes the frame-to-frame change reads: all but black and the code above it
/// (clipped light) and near clipping. Dark codes weigh little in a ratio of sums, but a
/// cut through the bulk of a dark view's codes biases it: pixels just above the cut
/// are more often ones that rounded up. With the cut at 16 the studio's centre camera,
/// whose ceiling lies at codes 10…19, drifted by 0.3 % a frame; from code 2 on, its
/// change adds up to under 0.1 % over 60 frames.
const TEMPORAL_CODES: std::ops::RangeInclusive<u8> = 2..=250;

/// Half the span of a table's values at the codes either side of code `z` (clamped at
/// the ends): the size of one code step there.
fn half_step(table: &[f64; 256], z: usize) -> f64 {
    (table[(z + 1).min(255)] - table[z.saturating_sub(1)]) / 2.0
}

/// The change of a camera's log gain per channel from one frame to the next, from its
/// raw codes at the same pixels (`previous`, `current`: interleaved RGB) and its f⁻¹
/// per code: per channel, over the pixels well exposed in both frames, the median of
/// the log ratios, then the ratio of the sums of light over the pixels whose ratio lies
/// within [`TEMPORAL_INLIER`] (plus their codes' steps) of it — moving objects, which
/// differ by more, drop out, and a ratio of sums does not let each pixel's rounding
/// weigh itself, as a mean of logs weighted by the codes' precision would (that drifted
/// by 0.2 % a frame). `None` where too few pixels agree (a cut, a large motion, a dark
/// view).
pub fn temporal_change(previous: &[u8], current: &[u8], decode: &[f64; 256]) -> Option<[f64; 3]> {
    let ln_decode = decode.map(|v| v.max(1e-12).ln());
    // Per code: whether it is read, its log light, and half its step's span in logs.
    let usable: [bool; 256] = std::array::from_fn(|z| TEMPORAL_CODES.contains(&(z as u8)));
    let step: [f64; 256] = std::array::from_fn(|z| half_step(&ln_decode, z));
    // The median is read from a histogram of the log ratios (bins of 1/400 over ±1):
    // its precision is far inside the inlier window, and it costs a pass, not a sort.
    const BINS: usize = 800;
    const PER_UNIT: f64 = BINS as f64 / 2.0;
    let mut histogram = vec![[0u32; 3]; BINS];
    let mut total = [0usize; 3];
    let pixels = || previous.chunks_exact(3).zip(current.chunks_exact(3));
    for (p, c) in pixels() {
        for ch in 0..3 {
            let (zp, zc) = (p[ch] as usize, c[ch] as usize);
            if usable[zp] && usable[zc] {
                let r = ln_decode[zc] - ln_decode[zp];
                histogram[((r + 1.0) * PER_UNIT).clamp(0.0, (BINS - 1) as f64) as usize][ch] += 1;
                total[ch] += 1;
            }
        }
    }
    if total.iter().any(|&t| t < TEMPORAL_MIN_PIXELS) {
        return None;
    }
    let median: [f64; 3] = std::array::from_fn(|ch| {
        let mut seen = 0usize;
        let bin = histogram
            .iter()
            .position(|n| {
                seen += n[ch] as usize;
                2 * seen > total[ch]
            })
            .unwrap_or(BINS / 2);
        (bin as f64 + 0.5) / PER_UNIT - 1.0
    });
    // The ratio of the sums of the light over the inliers: a mean of logs would weigh
    // each pixel's rounding into its own weight.
    let (mut sp, mut sc, mut kept) = ([0.0f64; 3], [0.0f64; 3], [0usize; 3]);
    for (p, c) in pixels() {
        for ch in 0..3 {
            let (zp, zc) = (p[ch] as usize, c[ch] as usize);
            if usable[zp] && usable[zc] {
                let r = ln_decode[zc] - ln_decode[zp];
                if (r - median[ch]).abs() <= TEMPORAL_INLIER + step[zp] + step[zc] {
                    sp[ch] += decode[zp];
                    sc[ch] += decode[zc];
                    kept[ch] += 1;
                }
            }
        }
    }
    if (0..3).any(|ch| 2 * kept[ch] < total[ch]) {
        return None;
    }
    Some(std::array::from_fn(|ch| (sc[ch] / sp[ch]).ln()))
}

/// How far a pixel's log change may lie from the median and count as the camera's
/// (beyond: the scene moved there).
const TEMPORAL_INLIER: f64 = 0.05;
/// The fewest well-exposed pixels (per channel) the frame-to-frame change is read from.
const TEMPORAL_MIN_PIXELS: usize = 200;

/// The largest log gain the tracker reaches (a factor of 2 either way: beyond, a
/// camera is not auto-exposing but broken, and the seams say something else).
const MAX_LOG_GAIN: f64 = std::f64::consts::LN_2;
/// The largest change of log exposure per frame it follows (10 %).
const MAX_LOG_STEP: f64 = 0.1;

/// One seam as measured in a frame.
struct Measured {
    /// Its cameras.
    a: usize,
    b: usize,
    /// The inverse variance of its brightness ratio (log), and of each channel's ratio.
    weight: f64,
    channel_weight: [f64; 3],
    /// The sides' sums per channel over the places kept.
    a_sums: [f64; 3],
    b_sums: [f64; 3],
}

/// One camera's log exposure estimate and its recent change per frame (what carries it
/// forward through frames whose own change cannot be read).
#[derive(Clone, Copy, Debug, Default)]
struct ExposureState {
    x: f64,
    v: f64,
}

/// Least squares of "y_a − y_b = value(seam)" over the measured seams, with a faint
/// pull of every y toward 0; `None` when no seam was measured.
fn solve_ratios(
    n: usize,
    measured: &[Measured],
    weight: impl Fn(usize, &Measured) -> f64,
    value: impl Fn(usize, &Measured) -> f64,
) -> Option<Vec<f64>> {
    if measured.is_empty() {
        return None;
    }
    let mut ata = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut atb = nalgebra::DVector::<f64>::zeros(n);
    for (i, m) in measured.iter().enumerate() {
        let (a, b, w) = (m.a, m.b, weight(i, m));
        let r = value(i, m);
        ata[(a, a)] += w;
        ata[(b, b)] += w;
        ata[(a, b)] -= w;
        ata[(b, a)] -= w;
        atb[a] += w * r;
        atb[b] -= w * r;
    }
    // A faint pull of every camera toward no change makes it regular: it fixes the
    // common shift the seams cannot see (the means are re-centred afterwards) and
    // leaves a camera without a measured seam where it is.
    let scale = ata.diagonal().max().max(1.0);
    for i in 0..n {
        ata[(i, i)] += 1e-3 * scale;
    }
    ata.lu().solve(&atb).map(|x| x.iter().copied().collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::photometric::{Response, Vignetting};
    use hemicam_core::RigSpec;

    #[test]
    fn the_per_frame_loop_agrees_with_the_exact_model() {
        let rig = RigSpec::prototype().build().unwrap();
        for (i, response) in [Response::Srgb, Response::Gamma(2.2), Response::Linear]
            .into_iter()
            .enumerate()
        {
            let mut cam = rig.cameras[i].clone();
            cam.photometric = Photometric {
                response,
                exposure: 1.15,
                white_balance: [0.92, 1.0, 1.07],
                vignetting: Vignetting {
                    cos4: true,
                    poly: [-0.2, 0.05, 0.0],
                },
            };
            let mut c = CameraCorrection::new(&cam).unwrap();
            c.set_gains([1.02, 0.99, 1.0]);
            let n = (cam.intrinsics.width * cam.intrinsics.height) as usize;
            let frame: Vec<u8> = (0..3 * n).map(|i| ((i * 7919) % 256) as u8).collect();
            let want = c.apply_exact(&frame);
            let mut got = frame.clone();
            c.apply_rgb8(&mut got);
            let worst = got
                .iter()
                .zip(&want)
                .map(|(&a, &b)| (a as i32 - b as i32).abs())
                .max()
                .unwrap();
            assert!(worst <= 1, "camera {i}: off by {worst} codes");
            // And it does correct: a mid-grey at the corner is brightened.
            assert!(got[3 * (n - 1)] != frame[3 * (n - 1)]);
        }
    }

    #[test]
    fn every_kernel_gives_the_same_bytes() {
        let rig = RigSpec::prototype().build().unwrap();
        let mut cam = rig.cameras[1].clone();
        cam.photometric = Photometric {
            response: Response::Gamma(2.4),
            exposure: 0.83,
            white_balance: [1.08, 1.0, 0.93],
            vignetting: Vignetting {
                cos4: true,
                poly: [-0.25, 0.08, 0.0],
            },
        };
        let mut c = CameraCorrection::new(&cam).unwrap();
        c.set_gains([0.97, 1.02, 1.01]);
        // Spans of every length mod 8, so the SIMD loops' tails are exercised.
        let n = (cam.intrinsics.width * cam.intrinsics.height) as usize;
        let needed: Vec<bool> = (0..n).map(|i| (i * 31 / 17) % 11 != 0).collect();
        c.restrict_to(&needed, 0);
        let frame: Vec<u8> = (0..3 * n)
            .map(|i| ((i * 7919 + i / 5) % 256) as u8)
            .collect();
        let mut want = frame.clone();
        c.apply_rgb8_kernel(Kernel::Scalar, &mut want);
        assert_ne!(want, frame);
        let mut ran = Vec::new();
        for kernel in Kernel::available() {
            let mut got = frame.clone();
            c.apply_rgb8_kernel(kernel, &mut got);
            assert!(
                got == want,
                "{} differs from the scalar loop",
                kernel.name()
            );
            ran.push(kernel.name());
        }
        let skipped: Vec<&str> = Kernel::ALL
            .iter()
            .filter(|k| !k.is_available())
            .map(|k| k.name())
            .collect();
        println!("photometric kernels compared: {ran:?}; not on this CPU: {skipped:?}");
    }

    #[test]
    fn a_cameras_change_is_read_from_its_own_frames_past_what_moved() {
        // A textured view (smooth shading plus fine detail, dark to bright), recorded
        // in sRGB at one exposure and then at 7 % more, with a block of the view
        // replaced by something else (an object that moved in) in the second frame.
        let (w, h) = (400usize, 300usize);
        let mut rng = hemicam_sim::rng::Rng::new(5, 1, 2);
        let light: Vec<[f32; 3]> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let base = 0.02 + 0.5 * (0.5 + 0.5 * (x / 37.0).sin() * (y / 23.0).cos());
                [0.9, 1.0, 0.7].map(|c| (c * base * (0.8 + 0.4 * rng.uniform())) as f32)
            })
            .collect();
        let record = |gain: f32, moved: bool| -> Vec<u8> {
            light
                .iter()
                .enumerate()
                .flat_map(|(i, l)| {
                    let inside = moved && (i % w) < w / 3 && (i / w) < h / 2;
                    l.map(|v| {
                        let v = if inside { 0.9 - v } else { v };
                        hemicam_core::image::srgb8_from_linear(v * gain)
                    })
                })
                .collect()
        };
        let decode = Response::Srgb.decode8_table();
        let truth = 1.07f64.ln();
        let d = temporal_change(&record(1.0, false), &record(1.07, true), &decode)
            .expect("most of the view is the same scene");
        for (ch, dc) in d.iter().enumerate() {
            assert!(
                (dc - truth).abs() < 0.002,
                "channel {ch}: {dc:.4} against {truth:.4}"
            );
        }
        // Where every pixel changed (a cut), it says nothing rather than something wrong.
        let other: Vec<u8> = record(1.0, false)
            .iter()
            .map(|&v| v.wrapping_mul(37).wrapping_add(11))
            .collect();
        assert_eq!(temporal_change(&record(1.0, false), &other, &decode), None);
    }

    #[test]
    fn the_ideal_camera_needs_no_correction() {
        let rig = RigSpec::prototype().build().unwrap();
        assert!(Correction::new(&rig).is_none());
        let every = Correction::every_camera(&rig);
        let c = every.cameras[1].as_ref().unwrap();
        let frame: Vec<u8> = (0..3 * 640 * 480).map(|i| (i % 256) as u8).collect();
        let mut got = frame.clone();
        c.apply_rgb8(&mut got);
        assert_eq!(got, frame);
    }
}
