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
//! Exposure tracking from the seams lives in [`ExposureTracker`].

use hemicam_core::photometric::{vignetting_at, Photometric};
use hemicam_core::rig::{Camera, Rig};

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

/// The darkest output code the tracker reads (the sums over many places average the
/// coarse steps of dark codes out; darker still is mostly noise).
const TRACK_MIN_CODE: u8 = 4;
/// How much a side may change over [`SLOPE_SPAN`] px (relative) and still count as
/// flat: steeper means an edge between the samples.
const FLAT_TOLERANCE: f64 = 0.1;

/// The brightest output code the tracker reads: a camera whose exposure runs 50 % over
/// the ideal one clips at full scale where the panorama shows about this code, and a
/// clipped value would read as a low gain.
const TRACK_MAX_CODE: u8 = 200;

/// How far beyond its near sample each side's far sample lies (px).
pub const SLOPE_SPAN: u32 = 3;

/// One boundary between two cameras' cells: camera a, camera b (a < b), and per place
/// along it the output pixel indices [a far, a near, b near, b far] on the line across
/// it ([`ExposureTracker::new`]).
type Seam = (u8, u8, Vec<[u32; 4]>);

/// Per-frame exposure and white-balance gains from the seams: both sides of a cell
/// boundary see (nearly) the same scene, so the ratio of their values there is the
/// ratio of the cameras' gains.
///
/// Samples across each boundary are collected once from the remap table: on each side
/// a near pixel `gap` px from the boundary and a far one [`SLOPE_SPAN`] px beyond it.
/// Per place along the seam and per channel, each side's linear value is extrapolated
/// to the boundary (so that the scene's own gradient across the seam does not read as a
/// gain ratio); over the places where all four samples are well exposed and no edge lies
/// between them, the middle half by ratio is kept and the seam's ratio is that of the
/// two sides' sums over it (a mean of log ratios would be biased by the coarser 8-bit
/// steps of the darker side). Each seam gives a brightness ratio (the channels summed)
/// and per channel a colour ratio relative to it; the cameras' log exposures and log
/// white balances are the least-squares solutions of "y_a − y_b = ratio" over all seams
/// with a faint pull toward no change, their mean over cameras then re-centred at 0 (the
/// seams fix ratios only, and auto-exposure loops swing about their set point); a
/// camera no seam measures in a frame keeps its estimate. Exposure goes through an α–β
/// filter per camera (it follows a ramping auto-exposure without lag and predicts the
/// next frame's), white balance through a slow running mean (auto white balance moves
/// slowly, and the per-channel ratios are the noisier). It measures on the output the
/// stitcher made with the predicted gains, so each update corrects what they left.
#[derive(Clone, Debug)]
pub struct ExposureTracker {
    cameras: usize,
    gap: u32,
    seams: Vec<Seam>,
    /// Per camera, its log exposure and its change per frame.
    exposure: Vec<ExposureState>,
    /// Per camera and channel, the log white balance relative to the exposure.
    balance: Vec<[f64; 3]>,
    /// Weight of a frame's exposure measurement in the estimate (α of the α–β filter).
    pub alpha: f64,
    /// Weight of it in the estimated change per frame (β).
    pub beta: f64,
    /// Weight of a frame's white-balance measurement (white balance drifts slowly;
    /// averaging over frames takes out the measurement's noise).
    pub balance_smoothing: f64,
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
        let mut map: std::collections::BTreeMap<(u8, u8), Vec<[u32; 4]>> = Default::default();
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
                    let i = |p: (i64, i64)| idx(p.0, p.1);
                    let (a, b, v) = if c < o {
                        (c, o, [i(cf), i(cn), i(on), i(of)])
                    } else {
                        (o, c, [i(of), i(on), i(cn), i(cf)])
                    };
                    map.entry((a, b)).or_default().push(v);
                }
            }
        }
        ExposureTracker {
            cameras,
            gap,
            seams: map
                .into_iter()
                .filter(|(_, v)| v.len() >= 16)
                .map(|((a, b), v)| (a, b, v))
                .collect(),
            exposure: vec![ExposureState::default(); cameras],
            balance: vec![[0.0; 3]; cameras],
            alpha: 0.8,
            beta: 0.3,
            balance_smoothing: 0.2,
            frames: 0,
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

    /// The gains to correct the next frame with: exposure predicted one frame on.
    pub fn next_gains(&self) -> Vec<[f64; 3]> {
        self.exposure
            .iter()
            .zip(&self.balance)
            .map(|(e, w)| w.map(|wc| (e.x + e.v + wc).exp()))
            .collect()
    }

    /// Measures the seams of a stitched frame (corrected with [`Self::next_gains`] of
    /// the previous frame) and updates the estimates; returns [`Self::next_gains`].
    pub fn update(&mut self, pano: &[u8]) -> Vec<[f64; 3]> {
        let lin = hemicam_core::image::linear_from_srgb8_table();
        let n = self.cameras;
        let reach = (self.gap as f64 + 0.5) / SLOPE_SPAN as f64;
        // Per seam: (a, b, weight, the sides' sums per channel over the kept places).
        let mut measured: Vec<Measured> = Vec::new();
        for (a, b, samples) in &self.seams {
            // Per place: both sides' linear values per channel, extrapolated to the
            // boundary.
            let mut places: Vec<(f64, [f64; 3], [f64; 3])> = samples
                .iter()
                .filter_map(|p| {
                    let (mut ea, mut eb) = ([0.0f64; 3], [0.0f64; 3]);
                    for ch in 0..3 {
                        let mut l = [0.0f64; 4];
                        for (li, &pi) in l.iter_mut().zip(p) {
                            let v = pano[3 * pi as usize + ch];
                            // Well exposed everywhere.
                            if !(TRACK_MIN_CODE..=TRACK_MAX_CODE).contains(&v) {
                                return None;
                            }
                            *li = lin[v as usize] as f64;
                        }
                        // No edge: each side nearly flat.
                        let (sa, sb) = (l[1] - l[0], l[2] - l[3]);
                        if sa.abs() > FLAT_TOLERANCE * l[1] || sb.abs() > FLAT_TOLERANCE * l[2] {
                            return None;
                        }
                        ea[ch] = l[1] + sa * reach;
                        eb[ch] = l[2] + sb * reach;
                        if ea[ch] <= 0.0 || eb[ch] <= 0.0 {
                            return None;
                        }
                    }
                    let r = (ea.iter().sum::<f64>() / eb.iter().sum::<f64>()).ln();
                    (r.abs() < 0.5).then_some((r, ea, eb))
                })
                .collect();
            if places.len() < 16 {
                continue;
            }
            // The middle half by ratio (robust to the scene's edges), then the ratio of
            // the sides' sums over it: a mean of logs would read the darker side's
            // coarser 8-bit steps as a lower gain (E ln(x + n) < ln x).
            places.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
            let q = places.len() / 4;
            let (mut sa, mut sb) = ([0.0f64; 3], [0.0f64; 3]);
            for p in &places[q..places.len() - q] {
                for ch in 0..3 {
                    sa[ch] += p.1[ch];
                    sb[ch] += p.2[ch];
                }
            }
            measured.push((
                *a as usize,
                *b as usize,
                (samples.len() as f64).sqrt(),
                sa,
                sb,
            ));
        }
        // The brightness ratio of each seam, and each channel's ratio relative to it.
        let lum: Vec<f64> = measured
            .iter()
            .map(|m| (m.3.iter().sum::<f64>() / m.4.iter().sum::<f64>()).ln())
            .collect();
        let exposure_r = solve_ratios(n, &measured, |i, _| lum[i]);
        let balance_r: Vec<Option<Vec<f64>>> = (0..3)
            .map(|ch| solve_ratios(n, &measured, |i, m| (m.3[ch] / m.4[ch]).ln() - lum[i]))
            .collect();
        // Cameras with a measured seam this frame.
        let mut seen = vec![false; n];
        for m in &measured {
            seen[m.0] = true;
            seen[m.1] = true;
        }
        for k in 0..n {
            // What remains of camera k's exposure after the gains it was corrected with
            // (its prediction x + v): the measurement is x + v + r. A camera no seam
            // measured this frame (too dark, clipped, all edges) keeps its estimate and
            // lets its change per frame die away, so it never drifts on its own.
            let e = &mut self.exposure[k];
            if !seen[k] {
                e.v *= 0.5;
                continue;
            }
            let innovation = exposure_r.as_ref().map_or(0.0, |r| r[k]);
            let predicted = e.x + e.v;
            e.x = (predicted + self.alpha * innovation).clamp(-MAX_LOG_GAIN, MAX_LOG_GAIN);
            e.v = (e.v + self.beta * innovation).clamp(-MAX_LOG_STEP, MAX_LOG_STEP);
            for (w, r) in self.balance[k].iter_mut().zip(&balance_r) {
                *w = (*w + self.balance_smoothing * r.as_ref().map_or(0.0, |r| r[k]))
                    .clamp(-MAX_LOG_GAIN, MAX_LOG_GAIN);
            }
        }
        // Keep the means at zero (the seams fix ratios only).
        let mean = self.exposure.iter().map(|e| e.x).sum::<f64>() / n as f64;
        let mean_v = self.exposure.iter().map(|e| e.v).sum::<f64>() / n as f64;
        for e in &mut self.exposure {
            e.x -= mean;
            e.v -= mean_v;
        }
        for ch in 0..3 {
            let mean = self.balance.iter().map(|w| w[ch]).sum::<f64>() / n as f64;
            for w in &mut self.balance {
                w[ch] -= mean;
            }
        }
        self.frames += 1;
        self.next_gains()
    }
}

/// The largest log gain the tracker reaches (a factor of 2 either way: beyond, a
/// camera is not auto-exposing but broken, and the seams say something else).
const MAX_LOG_GAIN: f64 = std::f64::consts::LN_2;
/// The largest change of log exposure per frame it follows (10 %).
const MAX_LOG_STEP: f64 = 0.1;

/// One seam as measured in a frame: cameras a and b, its weight, and the sides' sums
/// per channel over the places kept.
type Measured = (usize, usize, f64, [f64; 3], [f64; 3]);

/// One camera's log exposure estimate and its change per frame (an α–β filter: it
/// follows an exposure that ramps, as an auto-exposure loop's does, without lag).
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
    value: impl Fn(usize, &Measured) -> f64,
) -> Option<Vec<f64>> {
    if measured.is_empty() {
        return None;
    }
    let mut ata = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut atb = nalgebra::DVector::<f64>::zeros(n);
    for (i, m) in measured.iter().enumerate() {
        let (a, b, w) = (m.0, m.1, m.2);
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
