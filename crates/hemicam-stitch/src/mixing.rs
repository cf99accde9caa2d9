//! Compensation of the mixing near mirror edges (paper §5, optics §6).
//!
//! A pixel records I_a = α·I + (1 − α)·I_n (eq. 12). Assuming I and I_n constant over a
//! small window w around the pixel, the least-squares estimate of Ĩ = [I, I_n] is
//! Ĩ = G⁻¹·B (eq. 15), with G = [[Σα², Σα(1 − α)], [Σα(1 − α), Σ(1 − α)²]] and
//! B = [Σα·I_a, Σ(1 − α)·I_a]. G depends on α alone, so its inverse is computed once per
//! band pixel when the compensator is built. Where G is near-singular (α almost constant
//! over the window, typically ≈ 1) the estimate falls back to I = I_a / α.
//!
//! Per frame, with the paper's 3 × 3 window, I = r0·T + r1·(S − T) where S = Σ I_a and
//! T = Σ α·I_a over the window (r0, r1: G⁻¹'s first row). Each pixel that some window
//! covers is linearised once and summed with its left and right neighbours, row by row;
//! a window's S and T are then three of those sums each. The other band pixels (at the
//! image's edge, the fallback, other window sizes) take the plain weighted sum.

use hemicam_core::image::{linear_from_srgb8_table, srgb8_from_linear, Image};

use crate::kernel::Kernel;

/// The largest window side a compensator takes.
pub const MAX_WINDOW: u32 = 15;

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

/// Entries of the linear → 8-bit sRGB table, evenly spaced in √v over [0, 1]: finest
/// where sRGB is steepest, so 4096 entries (4 KiB, in L1 beside the sums) place every
/// value within 0.045 codes of its exact encoding, as 65 536 evenly spaced in v would
/// within 0.025.
const ENCODE_STEPS: usize = 1 << 12;

/// The linear → 8-bit sRGB table that [`encode_index`] indexes.
pub(crate) fn encode_table() -> Box<[u8]> {
    (0..ENCODE_STEPS)
        .map(|i| srgb8_from_linear((i as f32 / (ENCODE_STEPS - 1) as f32).powi(2)))
        .collect()
}

/// A run of consecutive pixels in one row of a frame that the 3 × 3 windows cover.
#[derive(Clone, Copy, Debug)]
struct Run {
    /// Byte offset of its first pixel in the frame.
    src: u32,
    /// Offset of its first value in [`Compensator::run_alpha`].
    alpha: u32,
    /// Offset of its first value in the row sums (a ring of [`SLOTS`] rows).
    dst: u32,
    /// Length in values (three per pixel), the same in the frame and the buffers.
    len: u32,
}

/// Rows of sums kept: a window needs its three rows'.
const SLOTS: usize = 3;

/// One image row's work, in order: the runs of the row, then the windows centred on
/// the row above (whose three rows of sums are then ready).
#[derive(Clone, Copy, Debug)]
struct Step {
    runs_end: u32,
    windows_end: u32,
}

/// An interior band pixel with the paper's 3 × 3 window, read from the per-frame sums.
///
/// With S = Σ I_a,j and T = Σ α_j·I_a,j over the window, eq. (15) gives
/// I = r0·T + r1·(S − T) = k0·S + k1·T; S and T are sums of the three rows' horizontal
/// sums, which each frame computes once per covered pixel.
#[derive(Clone, Copy, Debug)]
struct Window3 {
    /// Offsets in the buffers of the window's centre column in its three rows.
    rows: [u32; 3],
    /// Byte offset of the pixel in the frame.
    out: u32,
    /// k0 = r1 and k1 = r0 − r1.
    k: [f32; 2],
}

/// The prepared compensation of one camera.
#[derive(Clone, Debug)]
pub struct Compensator {
    width: u32,
    height: u32,
    alpha: Vec<f32>,
    band: Vec<BandPixel>,
    half: i64,
    lut: [f32; 256],
    encode: Box<[u8]>,
    /// The band pixels with a 3 × 3 window inside the image (and a well-conditioned G):
    /// each frame, the pixels these windows cover are linearised once ([`Self::runs`])
    /// and summed across rows of three, so a pixel shared by several windows costs once.
    windows: Vec<Window3>,
    runs: Vec<Run>,
    steps: Vec<Step>,
    /// α of each value of the runs, in order (padded).
    run_alpha: Vec<f32>,
    /// Values per slot of the row sums (the most any row has).
    row_values: usize,
    /// Longest run, in values.
    longest_run: usize,
    /// Indices into `band` of the other band pixels (at the edge, other windows, or
    /// the I_a / α fallback), and their window² weights c_j with I = Σ c_j·I_a,j:
    /// eq. (15)'s first row folded with the α of the window, r0·α_j + r1·(1 − α_j)
    /// (or 1/α at the centre for the fallback).
    general: Vec<u32>,
    general_coefs: Vec<f32>,
}

/// Values the SIMD loops may read past a run or buffer.
const PAD: usize = 64;

/// Per-frame working memory of [`Compensator::apply_rgb8`], reused between frames.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    bytes: Vec<u8>,
    sums: Sums,
}

/// The buffers of step 2 of [`Compensator::apply_rgb8_kernel`], shared by its loops.
#[derive(Clone, Debug, Default)]
struct Sums {
    /// Horizontal sums of three of I_a and of α·I_a, at the covered pixels of the last
    /// [`SLOTS`] rows.
    sum: Vec<f32>,
    alpha_sum: Vec<f32>,
    /// One run's I_a and α·I_a.
    run: Vec<f32>,
    alpha_run: Vec<f32>,
}

impl Sums {
    /// Sized for `c`: [`SLOTS`] rows of sums and the longest run, each plus [`PAD`]
    /// values for the SIMD loops to read past.
    fn size_for(&mut self, c: &Compensator) {
        for b in [&mut self.sum, &mut self.alpha_sum] {
            b.resize(SLOTS * c.row_values + PAD, 0.0);
        }
        for b in [&mut self.run, &mut self.alpha_run] {
            b.resize(c.longest_run + PAD, 0.0);
        }
    }

    /// `sum`, `alpha_sum`, `run` and `alpha_run` as pointers, for the SIMD loops.
    #[cfg(target_arch = "x86_64")]
    fn pointers(&mut self) -> [*mut f32; 4] {
        [
            self.sum.as_mut_ptr(),
            self.alpha_sum.as_mut_ptr(),
            self.run.as_mut_ptr(),
            self.alpha_run.as_mut_ptr(),
        ]
    }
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
        // The 3 × 3 windows inside the image read per-frame sums at the pixels they
        // cover, row by row, as runs of consecutive pixels.
        let n = (2 * half + 1).pow(2) as usize;
        let fast = |b: &BandPixel| half == 1 && b.corner != BORDER && b.ginv.is_some();
        let mut covered = vec![false; (w * h) as usize];
        for b in band.iter().filter(|b| fast(b)) {
            for dy in 0..3 {
                let row = b.corner as usize + dy * w as usize;
                covered[row..row + 3].fill(true);
            }
        }
        let per_row: Vec<usize> = covered
            .chunks(w as usize)
            .map(|r| 3 * r.iter().filter(|&&c| c).count())
            .collect();
        let row_values = per_row.iter().copied().max().unwrap_or(0);
        let mut position = vec![u32::MAX; (w * h) as usize];
        let (mut runs, mut run_alpha) = (Vec::new(), Vec::new());
        let mut runs_end = Vec::with_capacity(h as usize);
        for y in 0..h as usize {
            let row = &covered[y * w as usize..(y + 1) * w as usize];
            let mut dst = (y % SLOTS) * row_values;
            let mut x = 0;
            while x < row.len() {
                if !row[x] {
                    x += 1;
                    continue;
                }
                let (x0, start) = (x, (run_alpha.len(), dst));
                while x < row.len() && row[x] {
                    let i = y * w as usize + x;
                    position[i] = dst as u32;
                    run_alpha.extend([alpha.data[i]; 3]);
                    dst += 3;
                    x += 1;
                }
                runs.push(Run {
                    src: 3 * (y * w as usize + x0) as u32,
                    alpha: start.0 as u32,
                    dst: start.1 as u32,
                    len: 3 * (x - x0) as u32,
                });
            }
            runs_end.push(runs.len() as u32);
        }
        run_alpha.resize(run_alpha.len() + PAD, 0.0);
        let (mut windows, mut general, mut general_coefs) = (Vec::new(), Vec::new(), Vec::new());
        let mut centre_rows = Vec::new();
        for (i, b) in band.iter().enumerate() {
            match b.ginv {
                Some([r0, r1]) if fast(b) => {
                    windows.push(Window3 {
                        rows: [0, 1, 2].map(|dy| position[b.corner as usize + dy * w as usize + 1]),
                        out: 3 * b.index,
                        k: [r1, (r0 as f64 - r1 as f64) as f32],
                    });
                    centre_rows.push(b.index / w as u32);
                }
                _ => {
                    general.push(i as u32);
                    general_coefs.extend_from_slice(&coefs[i * n..(i + 1) * n]);
                }
            }
        }
        // Windows come in raster order: those centred on row y − 1 follow row y's runs.
        let steps = (0..h as u32)
            .map(|y| Step {
                runs_end: runs_end[y as usize],
                windows_end: centre_rows.partition_point(|&r| r < y) as u32,
            })
            .collect();
        Compensator {
            width: alpha.width,
            height: alpha.height,
            alpha: alpha.data.clone(),
            band,
            half,
            lut: linear_from_srgb8_table(),
            encode: encode_table(),
            windows,
            longest_run: runs.iter().map(|r| r.len as usize).max().unwrap_or(0),
            runs,
            steps,
            run_alpha,
            row_values,
            general,
            general_coefs,
        }
    }

    /// Number of pixels compensated per frame.
    pub fn band_pixels(&self) -> usize {
        self.band.len()
    }

    /// Compensates an 8-bit sRGB RGB frame in place (the arithmetic is on linear
    /// radiance), with the fastest kernel this CPU has. Nothing is allocated once
    /// `scratch` has grown to this compensator's size.
    ///
    /// # Panics
    /// If `frame` is not `width × height × 3` bytes.
    pub fn apply_rgb8(&self, frame: &mut [u8], scratch: &mut Scratch) {
        self.apply_rgb8_kernel(Kernel::best(), frame, scratch)
    }

    /// [`Self::apply_rgb8`] with the given kernel; for tests and benchmarks.
    ///
    /// # Panics
    /// If `frame` is not `width × height × 3` bytes, or the CPU lacks the kernel.
    #[doc(hidden)]
    pub fn apply_rgb8_kernel(&self, kernel: Kernel, frame: &mut [u8], scratch: &mut Scratch) {
        let (w, h) = (self.width as usize, self.height as usize);
        assert_eq!(frame.len(), w * h * 3, "frame of {w} × {h} RGB8 expected");
        assert!(
            kernel.is_available(),
            "the {} kernel is not available on this CPU",
            kernel.name()
        );
        let simd = cfg!(target_arch = "x86_64") && kernel != Kernel::Scalar;
        // 1. The other band pixels, from the frame as it came, into `bytes`.
        let Scratch { bytes, sums } = scratch;
        self.general_into(frame, bytes);
        // 2. Row by row: the horizontal sums of three of I_a and α·I_a at the row's
        // covered pixels, then the windows centred on the row above, from the sums
        // straight into the frame (no window reads the frame; no later row's run reads
        // a row already written).
        sums.size_for(self);
        if simd {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the kernel is available (checked above); every run and window
            // output lies inside the frame (whose size is checked above), every run's
            // values and every window's rows inside the buffers (sized above).
            unsafe {
                if kernel == Kernel::Avx512 {
                    simd::compensate(self, frame, sums)
                } else {
                    simd::compensate_avx2(self, frame, sums)
                }
            };
        } else {
            let Sums {
                sum,
                alpha_sum,
                run,
                alpha_run,
            } = sums;
            for (runs, windows) in self.rows() {
                for run_ in &self.runs[runs] {
                    let (src, len) = (run_.src as usize, run_.len as usize);
                    let (a, dst) = (run_.alpha as usize, run_.dst as usize);
                    let (lin, alin) = (&mut run[..len], &mut alpha_run[..len]);
                    let pixels = frame[src..src + len]
                        .iter()
                        .zip(&self.run_alpha[a..a + len]);
                    for ((l, al), (&v, &alpha)) in lin.iter_mut().zip(alin.iter_mut()).zip(pixels) {
                        *l = self.lut[v as usize];
                        *al = alpha * *l;
                    }
                    // Sums of three pixels at every pixel but the first and last.
                    let n = len.saturating_sub(6);
                    let three = |out: &mut [f32], v: &[f32]| {
                        let (l, c, r) = (&v[..n], &v[3..n + 3], &v[6..n + 6]);
                        for (o, ((l, c), r)) in out[..n].iter_mut().zip(l.iter().zip(c).zip(r)) {
                            *o = (l + c) + r;
                        }
                    };
                    three(&mut sum[dst + 3..], lin);
                    three(&mut alpha_sum[dst + 3..], alin);
                }
                for win in windows {
                    let v = window_value(win, sum, alpha_sum);
                    let o = win.out as usize;
                    frame[o..o + 3].copy_from_slice(&v.map(|v| self.encode[encode_index(v)]));
                }
            }
        }
        // 3. The other band pixels into the frame.
        for (&i, v) in self.general.iter().zip(bytes.chunks_exact(3)) {
            let o = 3 * self.band[i as usize].index as usize;
            frame[o..o + 3].copy_from_slice(v);
        }
    }

    /// Step 2's order, one image row at a time: the indices of the row's runs, then the
    /// windows centred on the row above.
    fn rows(&self) -> impl Iterator<Item = (std::ops::Range<usize>, &[Window3])> + '_ {
        let mut start = (0, 0);
        self.steps.iter().map(move |step| {
            let end = (step.runs_end as usize, step.windows_end as usize);
            let row = (start.0..end.0, &self.windows[start.1..end.1]);
            start = end;
            row
        })
    }

    /// The band pixels the row sums' windows leave out, read from `frame` with the
    /// clamped window, into `out` (three bytes each, in `general`'s order).
    fn general_into(&self, frame: &[u8], out: &mut Vec<u8>) {
        let (w, h) = (self.width as i64, self.height as i64);
        let half = self.half;
        let n = (2 * half + 1).pow(2) as usize;
        out.resize(self.general.len() * 3, 0);
        let pixels = self.general.iter().zip(self.general_coefs.chunks_exact(n));
        for ((&i, coefs), o) in pixels.zip(out.chunks_exact_mut(3)) {
            let b = &self.band[i as usize];
            let (x, y) = ((b.index as i64) % w, (b.index as i64) / w);
            let mut acc = [0.0f32; 3];
            let mut k = 0;
            for dy in -half..=half {
                for dx in -half..=half {
                    let j = ((y + dy).clamp(0, h - 1) * w + (x + dx).clamp(0, w - 1)) as usize;
                    let c = coefs[k];
                    k += 1;
                    let px = &frame[3 * j..3 * j + 3];
                    for ch in 0..3 {
                        acc[ch] += c * self.lut[px[ch] as usize];
                    }
                }
            }
            for ch in 0..3 {
                o[ch] = self.encode[encode_index(acc[ch])];
            }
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

/// The compensated linear RGB of a 3 × 3 window: S and T as the three rows' sums
/// added in order, then k0·S + k1·T; the AVX-512 kernel does the same operations.
#[inline(always)]
fn window_value(win: &Window3, sum: &[f32], alpha_sum: &[f32]) -> [f32; 3] {
    let [a, b, c] = win.rows.map(|r| r as usize);
    let three = |v: &[f32], o: usize| -> [f32; 3] { v[o..o + 3].try_into().expect("three") };
    let (sa, sb, sc) = (three(sum, a), three(sum, b), three(sum, c));
    let (ta, tb, tc) = (
        three(alpha_sum, a),
        three(alpha_sum, b),
        three(alpha_sum, c),
    );
    std::array::from_fn(|ch| {
        let s = (sa[ch] + sb[ch]) + sc[ch];
        let t = (ta[ch] + tb[ch]) + tc[ch];
        win.k[0] * s + win.k[1] * t
    })
}

/// Index into the linear → sRGB8 table ([`encode_table`]) of a linear value
/// (negative ones are 0).
#[inline(always)]
pub(crate) fn encode_index(v: f32) -> usize {
    ((v.max(0.0).sqrt() * (ENCODE_STEPS - 1) as f32 + 0.5) as usize).min(ENCODE_STEPS - 1)
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use super::{Compensator, Sums, ENCODE_STEPS};
    use std::arch::x86_64::*;

    /// Step 2 of [`Compensator::apply_rgb8_kernel`], the same operations in the same
    /// order as its scalar loop. The sRGB → linear table is four byte planes, each
    /// looked up 64 values at a time with two 128-entry byte permutes.
    ///
    /// # Safety
    /// AVX-512 F/BW/VL/VBMI; `frame` the compensator's size; `sums` sized for it
    /// ([`Sums::size_for`]).
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    pub(super) unsafe fn compensate(c: &Compensator, frame: &mut [u8], sums: &mut Sums) {
        // planes[k][v]: byte k of the linear value of v.
        let planes: [[u8; 256]; 4] =
            std::array::from_fn(|k| std::array::from_fn(|v| (c.lut[v].to_bits() >> (8 * k)) as u8));
        // SAFETY: q < 4, so each load reads the 64 bytes planes[k][64q..64q + 64].
        let table = |k: usize, q: usize| unsafe {
            _mm512_loadu_si512(planes[k][64 * q..].as_ptr() as *const _)
        };
        let t: [[__m512i; 4]; 4] = std::array::from_fn(|k| std::array::from_fn(|q| table(k, q)));
        // The bytes are reordered so that, after the unpacks that assemble the four
        // planes into 32-bit values (which work within 128-bit lanes), value
        // 16·q + 4·j + m lands in vector q, lane 4·j + m.
        let order: [u8; 64] = std::array::from_fn(|p| {
            let (j, q, m) = (p / 16, (p / 4) % 4, p % 4);
            (16 * q + 4 * j + m) as u8
        });
        // SAFETY: `order` holds exactly the 64 bytes loaded.
        let order = unsafe { _mm512_loadu_si512(order.as_ptr() as *const _) };
        let zero = _mm512_setzero_ps();
        // One raw pointer for the reads and the writes (a byte is written only after its
        // last read).
        let out = frame.as_mut_ptr();
        let src = out as *const u8;
        let [sums, alpha_sums, lin, alin] = sums.pointers();
        let alpha = c.run_alpha.as_ptr();
        // The runs are in rows far apart: their bytes are fetched some runs ahead.
        const AHEAD: usize = 12;
        for (runs, windows_above) in c.rows() {
            for k in runs {
                let run = &c.runs[k];
                if let Some(a) = c.runs.get(k + AHEAD) {
                    // SAFETY: a prefetch never faults; the addresses are those of a
                    // later run's bytes, inside the frame.
                    unsafe {
                        let p = src.add(a.src as usize) as *const i8;
                        _mm_prefetch::<_MM_HINT_T0>(p);
                        _mm_prefetch::<_MM_HINT_T0>(p.add((a.len as usize - 1).min(63)));
                    }
                }
                // SAFETY: a run's bytes lie inside the frame and its α values inside
                // `run_alpha` (the compensator's build; the frame's size is checked by
                // the caller).
                let (s, a) = unsafe { (src.add(run.src as usize), alpha.add(run.alpha as usize)) };
                let (len, dst) = (run.len as usize, run.dst as usize);
                let mut i = 0;
                while i < len {
                    let m: u64 = if len - i >= 64 {
                        u64::MAX
                    } else {
                        (1u64 << (len - i)) - 1
                    };
                    // SAFETY: the mask `m` covers only the run's remaining len − i bytes.
                    let x = _mm512_permutexvar_epi8(order, unsafe {
                        _mm512_maskz_loadu_epi8(m, s.add(i) as *const i8)
                    });
                    let high = _mm512_movepi8_mask(x);
                    let p: [__m512i; 4] = std::array::from_fn(|k| {
                        let lo = _mm512_permutex2var_epi8(t[k][0], x, t[k][1]);
                        let hi = _mm512_permutex2var_epi8(t[k][2], x, t[k][3]);
                        _mm512_mask_blend_epi8(high, lo, hi)
                    });
                    let (l01, h01) = (
                        _mm512_unpacklo_epi8(p[0], p[1]),
                        _mm512_unpackhi_epi8(p[0], p[1]),
                    );
                    let (l23, h23) = (
                        _mm512_unpacklo_epi8(p[2], p[3]),
                        _mm512_unpackhi_epi8(p[2], p[3]),
                    );
                    let v = [
                        _mm512_unpacklo_epi16(l01, l23),
                        _mm512_unpackhi_epi16(l01, l23),
                        _mm512_unpacklo_epi16(h01, h23),
                        _mm512_unpackhi_epi16(h01, h23),
                    ];
                    for (q, v) in v.into_iter().enumerate() {
                        let o = i + 16 * q;
                        let v = _mm512_castsi512_ps(v);
                        // SAFETY: the run buffers hold a run's length rounded up to 64
                        // values plus a vector ([`Sums::size_for`]), and `run_alpha` is
                        // padded likewise.
                        unsafe {
                            _mm512_storeu_ps(lin.add(o), v);
                            _mm512_storeu_ps(
                                alin.add(o),
                                _mm512_mul_ps(_mm512_loadu_ps(a.add(o)), v),
                            );
                        }
                    }
                    i += 64;
                }
                // Sums of three pixels, at every pixel but the run's first and last.
                // Each vector is loaded back from where it was stored (so the loads
                // forward from the stores) and its neighbours' values are shifted in.
                let mut q = 0;
                while 16 * q + 3 < len {
                    let (lo, hi) = (3usize.saturating_sub(16 * q), (len - 3 - 16 * q).min(16));
                    let m = (((1u32 << hi) - 1) & !((1u32 << lo) - 1)) as u16;
                    // SAFETY: vectors q − 1, q and q + 1 of a run buffer, all inside it
                    // (16q + 3 < len, and the buffer is padded by a vector).
                    let three = |b: *const f32| unsafe {
                        let u = _mm512_loadu_ps(b.add(16 * q));
                        let prev = if q == 0 {
                            zero
                        } else {
                            _mm512_loadu_ps(b.add(16 * q - 16))
                        };
                        let next = _mm512_loadu_ps(b.add(16 * q + 16));
                        let before = _mm512_castsi512_ps(_mm512_alignr_epi32::<13>(
                            _mm512_castps_si512(u),
                            _mm512_castps_si512(prev),
                        ));
                        let after = _mm512_castsi512_ps(_mm512_alignr_epi32::<3>(
                            _mm512_castps_si512(next),
                            _mm512_castps_si512(u),
                        ));
                        _mm512_add_ps(_mm512_add_ps(before, u), after)
                    };
                    // SAFETY: the masked lanes are the run's pixels dst + 3 … dst + len − 4,
                    // inside the sums ([`Sums::size_for`]).
                    unsafe {
                        _mm512_mask_storeu_ps(sums.add(dst + 16 * q), m, three(lin));
                        _mm512_mask_storeu_ps(alpha_sums.add(dst + 16 * q), m, three(alin));
                    }
                    q += 1;
                }
            }
            // The windows centred on the row above.
            // SAFETY: SSE4.1 is part of AVX-512; the windows' rows and outputs were
            // checked by the compensator's build against the sums and the frame.
            unsafe { windows(windows_above, sums, alpha_sums, out, &c.encode) };
        }
    }

    /// Windows into the frame: [`super::window_value`] and [`super::encode_index`], in
    /// the same operations and order (SSE4.1 is enough).
    ///
    /// # Safety
    /// SSE4.1; every window's rows (plus one value) inside the sums, its output inside
    /// the frame at `out`.
    #[target_feature(enable = "sse4.1")]
    unsafe fn windows(
        windows: &[super::Window3],
        sums: *const f32,
        alpha_sums: *const f32,
        out: *mut u8,
        encode: &[u8],
    ) {
        // The largest index into the encoding table, also its scale.
        let top = _mm_set1_ps((ENCODE_STEPS - 1) as f32);
        let half = _mm_set1_ps(0.5);
        for win in windows {
            let [a, b, d] = win.rows.map(|r| r as usize);
            // SAFETY: a window's three rows, plus the three values loaded past each,
            // lie inside the sums (the caller's contract).
            let three = |p: *const f32| unsafe {
                _mm_add_ps(
                    _mm_add_ps(_mm_loadu_ps(p.add(a)), _mm_loadu_ps(p.add(b))),
                    _mm_loadu_ps(p.add(d)),
                )
            };
            let v = _mm_add_ps(
                _mm_mul_ps(_mm_set1_ps(win.k[0]), three(sums)),
                _mm_mul_ps(_mm_set1_ps(win.k[1]), three(alpha_sums)),
            );
            let v = _mm_sqrt_ps(_mm_max_ps(v, _mm_setzero_ps()));
            let v = _mm_min_ps(_mm_add_ps(_mm_mul_ps(v, top), half), top);
            let idx = _mm_cvttps_epi32(v);
            // The indices are clamped to 0 … ENCODE_STEPS − 1, the table's length.
            let e = |lane: i32| encode[lane as usize];
            let rgb = [
                e(_mm_cvtsi128_si32(idx)),
                e(_mm_extract_epi32::<1>(idx)),
                e(_mm_extract_epi32::<2>(idx)),
            ];
            // SAFETY: the window's output pixel (three bytes) lies inside the frame (the
            // caller's contract).
            unsafe {
                let o = out.add(win.out as usize);
                std::ptr::copy_nonoverlapping(rgb.as_ptr(), o, 3);
            }
        }
    }

    /// Runs ahead whose frame bytes [`compensate_avx2`] asks the cache for.
    const PREFETCH_RUNS: usize = 24;

    /// [`compensate`] for AVX2 CPUs: the table looked up one value at a time, the sums
    /// and windows in vectors; the scalar loop's operations in its order.
    ///
    /// # Safety
    /// AVX2; as for [`compensate`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn compensate_avx2(c: &Compensator, frame: &mut [u8], sums: &mut Sums) {
        // One raw pointer for the reads and the writes (a byte is written only after its
        // last read).
        let out = frame.as_mut_ptr();
        let src = out as *const u8;
        let [sums, alpha_sums, lin, alin] = sums.pointers();
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        for (runs, windows_above) in c.rows() {
            let first = runs.start;
            for (g, run) in c.runs[runs].iter().enumerate() {
                let len = run.len as usize;
                let dst = run.dst as usize;
                // The frame's bytes are fresh from the decoder, in no cache of this core:
                // the bytes of a run some rows ahead are asked for now, so that its loads
                // do not wait for memory one short run at a time.
                if let Some(ahead) = c.runs.get(first + g + PREFETCH_RUNS) {
                    let (a, b) = (ahead.src as usize, (ahead.src + ahead.len) as usize);
                    // SAFETY: a prefetch is only a hint; both ends lie inside the frame
                    // (the compensator's build).
                    unsafe {
                        _mm_prefetch::<_MM_HINT_T0>(src.add(a).cast());
                        _mm_prefetch::<_MM_HINT_T0>(src.add(b - 1).cast());
                    }
                }
                // SAFETY: a run's bytes lie inside the frame and its α values inside
                // `run_alpha` (the compensator's build); the run buffers hold at least
                // `len` values ([`Sums::size_for`]).
                unsafe {
                    let s = src.add(run.src as usize);
                    let a = c.run_alpha.as_ptr().add(run.alpha as usize);
                    for i in 0..len {
                        let l = c.lut[*s.add(i) as usize];
                        *lin.add(i) = l;
                        *alin.add(i) = *a.add(i) * l;
                    }
                }
                // Sums of three pixels at every pixel but the first and last, 8 at a time
                // (the last ones masked).
                let mut i = 3;
                while i + 3 < len {
                    let m = _mm256_cmpgt_epi32(_mm256_set1_epi32((len - 3 - i) as i32), lanes);
                    // SAFETY: values i − 3 … i + 10 of a run buffer, inside it (i + 3 < len
                    // and the buffer is padded by a vector).
                    let three = |b: *const f32| unsafe {
                        _mm256_add_ps(
                            _mm256_add_ps(_mm256_loadu_ps(b.add(i - 3)), _mm256_loadu_ps(b.add(i))),
                            _mm256_loadu_ps(b.add(i + 3)),
                        )
                    };
                    // SAFETY: the masked lanes are the run's pixels below dst + len − 3,
                    // inside the sums ([`Sums::size_for`]).
                    unsafe {
                        _mm256_maskstore_ps(sums.add(dst + i), m, three(lin));
                        _mm256_maskstore_ps(alpha_sums.add(dst + i), m, three(alin));
                    }
                    i += 8;
                }
            }
            // SAFETY: SSE4.1 is part of AVX2; the windows' rows and outputs were checked
            // by the compensator's build against the sums and the frame.
            unsafe { windows(windows_above, sums, alpha_sums, out, &c.encode) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::image::linear_from_srgb;

    /// A w × h α map with α(x, y) = `f(x, y)`.
    fn alpha_map(w: u32, h: u32, f: impl Fn(f32, f32) -> f32) -> Image<f32> {
        Image {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| f((i % w) as f32, (i / w) as f32))
                .collect(),
        }
    }

    /// The √v-spaced table against sRGB's exact encoding (f64): every value's code is
    /// the correctly rounded one except where the exact code lies within 0.045 of a
    /// rounding boundary (the table's spacing), over values evenly spaced in v and in √v.
    #[test]
    fn encode_table_rounds_within_its_spacing() {
        let table = encode_table();
        let exact = crate::remap::tests::encode;
        let n = 200_000;
        let mut checked = 0;
        for i in 0..=n {
            let f = i as f64 / n as f64;
            for v in [f, f * f] {
                let c = exact(v);
                if (c.fract() - 0.5).abs() <= 0.045 {
                    continue;
                }
                let got = table[encode_index(v as f32)];
                assert_eq!(got as f64, c.round(), "v = {v}: code {got}, exact {c:.4}");
                checked += 1;
            }
        }
        assert!(checked > 2 * n * 9 / 10);
    }

    #[test]
    fn eight_bit_path_matches_the_linear_reference() {
        // A vertical edge with a ramp of α across it, and textured I and I_n.
        let (w, h) = (40u32, 30u32);
        let alpha = alpha_map(w, h, |x, _| (x / (w - 1) as f32).powf(0.7));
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
        let mut scratch = Scratch::default();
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

    #[test]
    fn every_kernel_gives_the_same_bytes() {
        // A trapezoid's slanted edges and a circle's: short runs of covered pixels, many
        // per row, and long ones along the top; texture with every byte value.
        let (w, h) = (131u32, 77u32);
        let alpha = alpha_map(w, h, |x, y| {
            let edge = (x - 20.0 - 0.4 * y).min(110.0 - 0.3 * y - x).min(y - 8.0);
            let ring = ((x - 90.0).hypot(y - 50.0) - 15.0).abs();
            (0.5 + 0.25 * edge)
                .clamp(0.0, 1.0)
                .min((0.3 + 0.2 * ring).min(1.0))
        });
        let frame: Vec<u8> = (0..w * h * 3)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect();
        for window in [3, 5] {
            let s = MixingSettings {
                window,
                ..Default::default()
            };
            let comp = Compensator::new(&alpha, &s);
            assert!(
                comp.band_pixels() > 1000,
                "{} band pixels",
                comp.band_pixels()
            );
            let mut scalar = frame.clone();
            let mut reference = Scratch::default();
            comp.apply_rgb8_kernel(Kernel::Scalar, &mut scalar, &mut reference);
            assert!(scalar != frame);
            let skipped: Vec<&str> = Kernel::ALL
                .into_iter()
                .filter(|k| !k.is_available())
                .map(Kernel::name)
                .collect();
            println!("window {window}: skipped, not on this CPU: {skipped:?}");
            for kernel in Kernel::available() {
                let mut out = frame.clone();
                let mut scratch = Scratch::default();
                // Twice with the same scratch: nothing left from a frame changes the next.
                comp.apply_rgb8_kernel(kernel, &mut out, &mut scratch);
                let mut again = frame.clone();
                comp.apply_rgb8_kernel(kernel, &mut again, &mut scratch);
                assert!(out == scalar, "{} kernel, window {window}", kernel.name());
                // The sums the windows read, bit for bit (the bytes alone would hide a
                // different rounding).
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert!(
                    bits(&scratch.sums.sum) == bits(&reference.sums.sum),
                    "{}",
                    kernel.name()
                );
                assert!(bits(&scratch.sums.alpha_sum) == bits(&reference.sums.alpha_sum));
                assert!(again == scalar, "{} kernel, second frame", kernel.name());
            }
        }
    }
}
