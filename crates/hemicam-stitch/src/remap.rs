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

use hemicam_core::image::{linear_from_srgb, srgb8_from_linear, Image, Rgb};
use hemicam_core::rig::{CameraRole, Rig};
use hemicam_core::Pose;
use nalgebra::{Point2, Vector3};
use rayon::prelude::*;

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
    /// The gains as tables on 8-bit sRGB values, and whether each is the identity (the
    /// centre camera's, skipped per frame).
    luts: Vec<[u8; 256]>,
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
    /// thin gap between two cells (the directions behind the flat transitions, a sliver
    /// of a misplaced rig) is filled from both sides. Empty: the nearest source pixel
    /// the tap already holds.
    blind: Vec<(u32, Vec<(u32, f32)>)>,
    /// Whether an output pixel is such a fill (one flag per pixel; empty: none).
    filled: Vec<bool>,
}

/// Bilinear blend of the 2 × 2 RGB8 pixels at byte offset `b` (rows `stride` bytes
/// apart) with weights summing to [`WEIGHT_ONE`], rounded to 8 bits. Two channels share
/// one multiply: red and blue as 16-bit lanes of a u32 (each weighted sum stays under
/// 2¹⁶), green alone.
///
/// # Safety
/// `b + stride + 6 <= src.len()`: the table's build checks that every 2 × 2 block it
/// reads lies inside the camera's image, and `check_frames` that the frame holds it.
#[inline(always)]
unsafe fn blend(src: &[u8], b: usize, stride: usize, w: [u32; 4]) -> [u8; 3] {
    // The right-hand pixels are loaded from one byte earlier and shifted, so that the
    // load never reads past the last pixel of the image.
    debug_assert!(b + stride + 6 <= src.len());
    // SAFETY: every offset used is below b + stride + 6, which the table's build checked
    // to lie inside the camera's image (and `check_frames` that the frame holds it).
    let byte = |o: usize| unsafe { *src.get_unchecked(o) };
    let left = |o: usize| u32::from_le_bytes([byte(o), byte(o + 1), byte(o + 2), 0]);
    let right =
        |o: usize| u32::from_le_bytes([byte(o + 2), byte(o + 3), byte(o + 4), byte(o + 5)]) >> 8;
    let p = [left(b), right(b), left(b + stride), right(b + stride)];
    let (mut rb, mut g) = (0u32, 0u32);
    for i in 0..4 {
        rb += (p[i] & 0x00ff_00ff) * w[i];
        g += ((p[i] >> 8) & 0xff) * w[i];
    }
    let rb = ((rb + 0x0080_0080) >> 8) & 0x00ff_00ff;
    let g = (g + 0x80) >> 8;
    [rb as u8, g as u8, (rb >> 16) as u8]
}

/// The top-left source pixel and the bilinear weights (summing to [`WEIGHT_ONE`]) of
/// a 16.16 fixed-point source position, with 8-bit sub-pixel fractions.
#[inline(always)]
fn fixed_tap(px: i32, py: i32) -> ((usize, usize), [u32; 4]) {
    let fx = ((px >> (FRAC - 8)) & 255) as u32;
    let fy = ((py >> (FRAC - 8)) & 255) as u32;
    let w11 = (fx * fy + 128) >> 8;
    (
        ((px >> FRAC) as usize, (py >> FRAC) as usize),
        [256 + w11 - fx - fy, fx - w11, fy - w11, w11],
    )
}

/// The interpolated rows of smooth blocks, eight pixels at once with AVX2 gathers:
/// the same integer arithmetic as [`fixed_tap`], [`blend`] and [`put`], so the same
/// bytes (the blocked table's test compares the two bit for bit).
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::Layout;
    use std::arch::x86_64::*;

    /// Eight output pixels of a smooth block's row from 16.16 positions `start` +
    /// k·`step`.
    ///
    /// # Safety
    /// AVX2 must be available, `out` hold 24 bytes, and every pixel's 2 × 2 block lie
    /// in `src` with `b + stride + 6 <= src.len()` as for [`super::blend`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn smooth_row8(
        src: &[u8],
        stride: usize,
        start: [i32; 2],
        step: [i32; 2],
        lut: &[u8; 256],
        out: &mut [u8],
    ) {
        debug_assert!(out.len() == 24);
        let k = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let px = _mm256_add_epi32(
            _mm256_set1_epi32(start[0]),
            _mm256_mullo_epi32(k, _mm256_set1_epi32(step[0])),
        );
        let py = _mm256_add_epi32(
            _mm256_set1_epi32(start[1]),
            _mm256_mullo_epi32(k, _mm256_set1_epi32(step[1])),
        );
        let m255 = _mm256_set1_epi32(255);
        let fx = _mm256_and_si256(_mm256_srai_epi32::<8>(px), m255);
        let fy = _mm256_and_si256(_mm256_srai_epi32::<8>(py), m255);
        let w11 = _mm256_srli_epi32::<8>(_mm256_add_epi32(
            _mm256_mullo_epi32(fx, fy),
            _mm256_set1_epi32(128),
        ));
        let w00 = _mm256_sub_epi32(
            _mm256_add_epi32(_mm256_set1_epi32(256), w11),
            _mm256_add_epi32(fx, fy),
        );
        let w01 = _mm256_sub_epi32(fx, w11);
        let w10 = _mm256_sub_epi32(fy, w11);
        let sx = _mm256_srai_epi32::<16>(px);
        let sy = _mm256_srai_epi32::<16>(py);
        let b = _mm256_add_epi32(
            _mm256_mullo_epi32(sy, _mm256_set1_epi32(stride as i32)),
            _mm256_mullo_epi32(sx, _mm256_set1_epi32(3)),
        );
        let base = src.as_ptr() as *const i32;
        let two = _mm256_set1_epi32(2);
        let down = _mm256_set1_epi32(stride as i32);
        // Four bytes at each pixel's offset: the left pixels as they are, the right ones
        // loaded from one byte earlier and shifted (never past the image's last byte).
        // SAFETY: the caller guarantees every offset + 5 lies in `src`.
        let (p00, p01, p10, p11) = unsafe {
            (
                _mm256_i32gather_epi32::<1>(base, b),
                _mm256_srli_epi32::<8>(_mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(b, two))),
                _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(b, down)),
                _mm256_srli_epi32::<8>(_mm256_i32gather_epi32::<1>(
                    base,
                    _mm256_add_epi32(_mm256_add_epi32(b, down), two),
                )),
            )
        };
        let mrb = _mm256_set1_epi32(0x00ff_00ff);
        let mut rb = _mm256_setzero_si256();
        let mut g = _mm256_setzero_si256();
        for (p, w) in [(p00, w00), (p01, w01), (p10, w10), (p11, w11)] {
            rb = _mm256_add_epi32(rb, _mm256_mullo_epi32(_mm256_and_si256(p, mrb), w));
            g = _mm256_add_epi32(
                g,
                _mm256_mullo_epi32(_mm256_and_si256(_mm256_srli_epi32::<8>(p), m255), w),
            );
        }
        let rb = _mm256_and_si256(
            _mm256_srli_epi32::<8>(_mm256_add_epi32(rb, _mm256_set1_epi32(0x0080_0080))),
            mrb,
        );
        let g = _mm256_srli_epi32::<8>(_mm256_add_epi32(g, _mm256_set1_epi32(0x80)));
        let (mut rbs, mut gs) = ([0u32; 8], [0u32; 8]);
        // SAFETY: two 32-byte stores into 32-byte arrays.
        unsafe {
            _mm256_storeu_si256(rbs.as_mut_ptr().cast(), rb);
            _mm256_storeu_si256(gs.as_mut_ptr().cast(), g);
        }
        for ((o, &rb), &g) in out.chunks_exact_mut(3).zip(&rbs).zip(&gs) {
            o[0] = lut[(rb & 0xff) as usize];
            o[1] = lut[g as usize];
            o[2] = lut[(rb >> 16) as usize];
        }
    }

    /// Per-lane constants of [`smooth_block_vbmi`] (lane l of the 24 16-bit lanes used is
    /// channel l % 3 of pixel l / 3): byte selections from a row's eight 32-bit values.
    struct Lanes {
        /// Byte 0 (the low byte) of pixel l / 3's value, into the low byte of lane l.
        low: [u8; 64],
        /// Byte 1 (for a 16.16 position: its 8-bit fraction).
        fraction: [u8; 64],
        /// Lane l's channel.
        channel: [u16; 32],
        /// The even bytes, packed: lanes back to bytes.
        even: [u8; 64],
        /// The same for two rows' lanes (for `vpermi2b`): the first's into bytes 0..24,
        /// the second's into bytes 32..56.
        even_pair: [u8; 64],
        /// Byte l / 3 (pixel l / 3's byte of a row's eight), into the low byte of lane l.
        pixel: [u8; 64],
        /// Word 4·(l / 3) + k: weight k of pixel l / 3 of a packed row, into lane l.
        weight: [[u16; 32]; 4],
    }

    static LANES: Lanes = {
        let mut l = Lanes {
            low: [0; 64],
            fraction: [0; 64],
            channel: [0; 32],
            even: [0; 64],
            even_pair: [0; 64],
            pixel: [0; 64],
            weight: [[0; 32]; 4],
        };
        let mut i = 0;
        while i < 32 {
            let p = if i < 24 { i / 3 } else { 0 } as u8;
            l.low[2 * i] = 4 * p;
            l.fraction[2 * i] = 4 * p + 1;
            l.channel[i] = if i < 24 { i % 3 } else { 0 } as u16;
            l.even[i] = 2 * i as u8;
            if i < 24 {
                l.even_pair[i] = 2 * i as u8;
                l.even_pair[32 + i] = 64 + 2 * i as u8;
            }
            l.pixel[2 * i] = p;
            let mut k = 0;
            while k < 4 {
                l.weight[k][i] = 4 * p as u16 + k as u16;
                k += 1;
            }
            i += 1;
        }
        l
    };

    /// The mask of a register's even bytes (the low bytes of 16-bit lanes), for the
    /// zero-masked permutes that spread bytes into 16-bit lanes. Opaque to LLVM, which
    /// would otherwise turn each such permute into a plain one and an AND with a
    /// constant: one more vector instruction each, about ten per row.
    #[inline(always)]
    fn even_mask() -> __mmask64 {
        std::hint::black_box(0x5555_5555_5555_5555)
    }

    /// The blend shared by smooth and packed rows: the row's source bytes from the
    /// tables at `p` (as `layout` holds them, never [`Layout::Tall`]), each tap's 24
    /// bytes picked out at `idx` (16-bit lanes: byte offset of the top-left sample of
    /// the lane's pixel and channel) and blended with the
    /// taps' weights: the row's 24 values in 16-bit lanes, for [`finish`] or
    /// [`finish_pair`].
    ///
    /// # Safety
    /// AVX-512 F, BW, VL and VBMI; the tables at `p` lie in the frame.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    #[inline]
    unsafe fn blend_row(
        p: *const u8,
        stride: usize,
        layout: Layout,
        even_bytes: __mmask64,
        idx: __m512i,
        w: [__m512i; 4],
    ) -> __m512i {
        // SAFETY: the caller's contract.
        let load32 = |o: usize| unsafe { _mm256_loadu_si256(p.add(o).cast()) };
        let pair = |a, b| _mm512_inserti64x4::<1>(_mm512_castsi256_si512(a), b);
        let right = _mm512_add_epi16(idx, _mm512_set1_epi16(3));
        // Each tap's bytes in the even bytes of 16-bit lanes (odd ones zeroed).
        let taps = match layout {
            Layout::Level => {
                // One-table permutes (`vpermb`): on the CPU measured, `vpermi2b`
                // issues at most one per 2.4 cycles, `vpermb` one per cycle.
                let (top, bottom) = (
                    pair(load32(0), load32(stride)),
                    pair(load32(stride), load32(2 * stride)),
                );
                [
                    _mm512_maskz_permutexvar_epi8(even_bytes, idx, top),
                    _mm512_maskz_permutexvar_epi8(even_bytes, right, top),
                    _mm512_maskz_permutexvar_epi8(even_bytes, idx, bottom),
                    _mm512_maskz_permutexvar_epi8(even_bytes, right, bottom),
                ]
            }
            Layout::Wide => {
                // SAFETY: the caller's contract.
                let load64 = |o: usize| unsafe { _mm512_loadu_si512(p.add(o).cast()) };
                let (r0, r1, r2) = (load64(0), load64(stride), load64(2 * stride));
                [
                    _mm512_maskz_permutex2var_epi8(even_bytes, r0, idx, r1),
                    _mm512_maskz_permutex2var_epi8(even_bytes, r0, right, r1),
                    _mm512_maskz_permutex2var_epi8(even_bytes, r1, idx, r2),
                    _mm512_maskz_permutex2var_epi8(even_bytes, r1, right, r2),
                ]
            }
            _ => {
                debug_assert!(layout == Layout::Narrow, "tall rows go to blend_tall");
                let a = pair(load32(0), load32(stride));
                let b = pair(load32(2 * stride), load32(3 * stride));
                pair_taps(a, b, even_bytes, idx, 32)
            }
        };
        blend_words(taps, w)
    }

    /// [`blend_row`] for a tall layout (eight rows of 16 bytes): rare, so kept out of
    /// the smooth kernel's inlined rows.
    ///
    /// # Safety
    /// AVX-512 F, BW, VL and VBMI; the eight rows at `p` lie in the frame.
    #[inline(never)]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    unsafe fn blend_tall(
        p: *const u8,
        stride: usize,
        idx: __m512i,
        w: [__m512i; 4],
        luts: Option<[__m512i; 4]>,
    ) -> __m512i {
        // SAFETY: the caller's contract.
        let load16 = |o: usize| unsafe { _mm_loadu_si128(p.add(o).cast()) };
        let quad = |r: usize| {
            let v = _mm512_castsi128_si512(load16(r * stride));
            let v = _mm512_inserti32x4::<1>(v, load16((r + 1) * stride));
            let v = _mm512_inserti32x4::<2>(v, load16((r + 2) * stride));
            _mm512_inserti32x4::<3>(v, load16((r + 3) * stride))
        };
        // SAFETY: the features are enabled.
        unsafe {
            finish(
                blend_words(pair_taps(quad(0), quad(4), even_mask(), idx, 16), w),
                luts,
            )
        }
    }

    /// The four taps' bytes (in the even bytes of 16-bit lanes) out of one pair of
    /// tables whose rows are `below` bytes apart.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    #[inline]
    fn pair_taps(
        a: __m512i,
        b: __m512i,
        even_bytes: __mmask64,
        idx: __m512i,
        below: i16,
    ) -> [__m512i; 4] {
        let right = _mm512_add_epi16(idx, _mm512_set1_epi16(3));
        let below = _mm512_set1_epi16(below);
        [
            _mm512_maskz_permutex2var_epi8(even_bytes, a, idx, b),
            _mm512_maskz_permutex2var_epi8(even_bytes, a, right, b),
            _mm512_maskz_permutex2var_epi8(even_bytes, a, _mm512_add_epi16(idx, below), b),
            _mm512_maskz_permutex2var_epi8(even_bytes, a, _mm512_add_epi16(right, below), b),
        ]
    }

    /// The blend of the four taps: the row's 24 values in the low bytes of the 16-bit
    /// lanes.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    #[inline]
    fn blend_words(
        [s00, s01, s10, s11]: [__m512i; 4],
        [w00, w01, w10, w11]: [__m512i; 4],
    ) -> __m512i {
        let sum = _mm512_add_epi16(
            _mm512_add_epi16(_mm512_mullo_epi16(s00, w00), _mm512_mullo_epi16(s01, w01)),
            _mm512_add_epi16(_mm512_mullo_epi16(s10, w10), _mm512_mullo_epi16(s11, w11)),
        );
        _mm512_srli_epi16::<8>(_mm512_add_epi16(sum, _mm512_set1_epi16(128)))
    }

    /// The gain table on bytes.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    #[inline]
    fn gain(bytes: __m512i, luts: Option<[__m512i; 4]>) -> __m512i {
        match luts {
            Some([l0, l1, l2, l3]) => {
                let lo = _mm512_permutex2var_epi8(l0, bytes, l1);
                let hi = _mm512_permutex2var_epi8(l2, bytes, l3);
                _mm512_mask_blend_epi8(_mm512_movepi8_mask(bytes), lo, hi)
            }
            None => bytes,
        }
    }

    /// A row's blended values packed to bytes and through the gain table: its 24 bytes
    /// in the low bytes.
    ///
    /// # Safety
    /// AVX-512 F, BW and VBMI.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    #[inline]
    unsafe fn finish(v: __m512i, luts: Option<[__m512i; 4]>) -> __m512i {
        // SAFETY: a 64-byte constant table; the caller's contract.
        unsafe {
            let even = _mm512_loadu_si512(LANES.even.as_ptr().cast());
            gain(_mm512_permutexvar_epi8(even, v), luts)
        }
    }

    /// Two rows' values (of one camera) packed into one register and through the gain
    /// table once: the first row's 24 bytes in bytes 0..24, the second's in 32..56.
    ///
    /// # Safety
    /// AVX-512 F, BW and VBMI.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    #[inline]
    unsafe fn finish_pair(a: __m512i, b: __m512i, luts: Option<[__m512i; 4]>) -> __m512i {
        // SAFETY: a 64-byte constant table; the caller's contract.
        unsafe {
            let even = _mm512_loadu_si512(LANES.even_pair.as_ptr().cast());
            gain(_mm512_permutex2var_epi8(a, even, b), luts)
        }
    }

    /// A camera's gain table as four 64-byte registers.
    #[inline(always)]
    fn lut_registers(lut: Option<&[u8; 256]>) -> Option<[__m512i; 4]> {
        // SAFETY: 64-byte loads inside the 256-byte table.
        lut.map(|l| unsafe {
            [
                _mm512_loadu_si512(l.as_ptr().cast()),
                _mm512_loadu_si512(l[64..].as_ptr().cast()),
                _mm512_loadu_si512(l[128..].as_ptr().cast()),
                _mm512_loadu_si512(l[192..].as_ptr().cast()),
            ]
        })
    }

    /// Packed rows of exact blocks, all of one camera (see [`super::PackedRow`]): the
    /// same blend as [`smooth_block_vbmi`]'s, with each pixel's weights and source
    /// offset read from the row instead of stepped. A row's pixels (row j of the block) go to
    /// `out[j * row_bytes..]`, three bytes each.
    ///
    /// # Safety
    /// AVX-512 F, BW, VL and VBMI; every row's tables lie in `src` (the build checked
    /// them against the camera's image size) and `out` holds each row's pixels.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    pub(super) unsafe fn packed_rows_vbmi(
        src: &[u8],
        stride: usize,
        rows: &[super::PackedRow],
        lut: Option<&[u8; 256]>,
        out: &mut [u8],
        row_bytes: usize,
    ) {
        let even_bytes = even_mask();
        // SAFETY: 64-byte constant tables.
        let (pixel, channel) = unsafe {
            (
                _mm512_loadu_si512(LANES.pixel.as_ptr().cast()),
                _mm512_loadu_si512(LANES.channel.as_ptr().cast()),
            )
        };
        // SAFETY: each weight selector is a 64-byte constant array.
        let sel: [__m512i; 4] =
            std::array::from_fn(|k| unsafe { _mm512_loadu_si512(LANES.weight[k].as_ptr().cast()) });
        let luts = lut_registers(lut);
        for r in rows {
            let j = r.row as usize;
            let end = r.layout.end(stride);
            debug_assert!(r.base as usize + end <= src.len());
            // SAFETY: 64 bytes of weights; 8 bytes of offsets.
            let (wts, rel) = unsafe {
                (
                    _mm512_loadu_si512(r.weights.as_ptr().cast()),
                    _mm512_castsi128_si512(_mm_loadl_epi64(r.rel.as_ptr().cast())),
                )
            };
            let idx = _mm512_add_epi16(
                _mm512_maskz_permutexvar_epi8(even_bytes, pixel, rel),
                channel,
            );
            let w = sel.map(|s| _mm512_permutexvar_epi16(s, wts));
            let p = src.as_ptr().wrapping_add(r.base as usize);
            // SAFETY: the build checked the row's tables to lie in the camera's image.
            let bytes = unsafe {
                match r.layout {
                    Layout::Tall => blend_tall(p, stride, idx, w, luts),
                    l => finish(blend_row(p, stride, l, even_bytes, idx, w), luts),
                }
            };
            debug_assert!(j * row_bytes + 32 - r.store.leading_zeros() as usize <= out.len());
            // SAFETY: out holds the row's pixels (the caller's contract); the store
            // writes those only.
            unsafe {
                _mm512_mask_storeu_epi8(
                    out.as_mut_ptr().add(j * row_bytes).cast(),
                    r.store as u64,
                    bytes,
                )
            };
        }
    }

    /// The rows of a smooth block with AVX-512 byte permutes instead of gathers: a row's
    /// eight source positions span few pixels, so a few 64-byte loads (the source rows
    /// under the span) hold every byte it reads, and `vpermi2b` picks each tap's 24 bytes
    /// out of two of them. The blend is in 16-bit lanes — the same integer arithmetic as
    /// [`super::row_start_step`], [`super::fixed_tap`], [`super::blend`] and
    /// [`super::put`] (every weighted sum stays under 2¹⁶), so the same bytes. `lut` is
    /// the camera's gain table, `None` when it is the identity.
    ///
    /// The rows' positions and spans are worked out for all eight rows at once first,
    /// so that each row's blend depends on nothing but its loads (and the permute port,
    /// the bottleneck, is left to the blends).
    ///
    /// Row j goes to `out[j * row_bytes..][..24]`. Returns the rows left undone (bit j):
    /// those whose span is wider, or whose loads would pass the end of `src`.
    ///
    /// # Safety
    /// AVX-512 F, BW, VL and VBMI must be available; `out` must hold row `rows − 1`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
    pub(super) unsafe fn smooth_block_vbmi(
        src: &[u8],
        stride: usize,
        corners: &[[i32; 2]; 4],
        rows: usize,
        lut: Option<&[u8; 256]>,
        out: &mut [u8],
        row_bytes: usize,
    ) -> u32 {
        debug_assert!(rows <= 8 && out.len() >= (rows - 1) * row_bytes + 24);
        let all = (1u32 << rows) - 1;
        if src.len() > i32::MAX as usize / 2 {
            return all;
        }
        // Every row at once, one row per 32-bit lane: `row_start_step`, then the ends
        // of the span (positions are linear in the pixel, so the extremes are the ends).
        // Lane indices: the row (here), the pixel (below).
        let k = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let set = _mm256_set1_epi32;
        let lerp = |a: i32, b: i32| {
            _mm256_add_epi32(
                set(a),
                _mm256_srai_epi32::<3>(_mm256_mullo_epi32(set(b - a), k)),
            )
        };
        let side = |a: usize| {
            let l = lerp(corners[0][a], corners[2][a]);
            let r = lerp(corners[1][a], corners[3][a]);
            let step = _mm256_srai_epi32::<3>(_mm256_sub_epi32(r, l));
            let last = _mm256_add_epi32(l, _mm256_mullo_epi32(step, set(7)));
            let (first, last) = (_mm256_srai_epi32::<16>(l), _mm256_srai_epi32::<16>(last));
            let min = _mm256_min_epi32(first, last);
            (
                l,
                step,
                min,
                _mm256_sub_epi32(_mm256_max_epi32(first, last), min),
            )
        };
        let (sx, tx, xmin, xspan) = side(0);
        let (sy, ty, ymin, yspan) = side(1);
        // The three layouts of the bytes a row reads (see [`Layout`]), the first that
        // fits.
        let le = |a, b: i32| _mm256_cmpgt_epi32_mask(set(b + 1), a);
        let fits_layout = |l: Layout| {
            let (x, y) = l.spans();
            le(xspan, x) & le(yspan, y)
        };
        let level = fits_layout(Layout::Level);
        let wide = fits_layout(Layout::Wide) & !level;
        let narrow = fits_layout(Layout::Narrow) & !level & !wide;
        let tall = fits_layout(Layout::Tall) & !level & !wide & !narrow;
        let base = _mm256_add_epi32(
            _mm256_mullo_epi32(ymin, set(stride as i32)),
            _mm256_mullo_epi32(xmin, set(3)),
        );
        let by_layout = |[l, w, n, t]: [i32; 4]| {
            let v = _mm256_mask_blend_epi32(narrow, set(t), set(n));
            let v = _mm256_mask_blend_epi32(wide, v, set(w));
            _mm256_mask_blend_epi32(level, v, set(l))
        };
        let end = by_layout(Layout::ALL.map(|l| l.end(stride) as i32));
        let fits = le(_mm256_add_epi32(base, end), src.len() as i32);
        let positive = _mm256_cmpgt_epi32_mask(_mm256_or_si256(xmin, ymin), set(-1));
        let usable = fits & positive & all as u8;
        let (done, done_tall) = ((level | wide | narrow) & usable, tall & usable);
        // Per row: bytes per table row as a shift.
        let shift = by_layout(Layout::ALL.map(|l| l.shift() as i32));
        let mut v = [[0i32; 8]; 7];
        for (a, x) in v.iter_mut().zip([sx, tx, sy, ty, xmin, ymin, base]) {
            // SAFETY: a 32-byte store into a 32-byte array.
            unsafe { _mm256_storeu_si256(a.as_mut_ptr().cast(), x) };
        }
        let mut shifts = [0i32; 8];
        // SAFETY: as above.
        unsafe { _mm256_storeu_si256(shifts.as_mut_ptr().cast(), shift) };
        let [start_x, step_x, start_y, step_y, min_x, min_y, bases] = v;

        // SAFETY: the constant tables are 64-byte arrays.
        let (low, fraction, channel) = unsafe {
            (
                _mm512_loadu_si512(LANES.low.as_ptr().cast()),
                _mm512_loadu_si512(LANES.fraction.as_ptr().cast()),
                _mm512_loadu_si512(LANES.channel.as_ptr().cast()),
            )
        };
        let luts = lut_registers(lut);
        let even_bytes = even_mask();
        // Row j's source tables, lanes and weights.
        let taps = |j: usize| {
            let px = _mm256_add_epi32(set(start_x[j]), _mm256_mullo_epi32(k, set(step_x[j])));
            let py = _mm256_add_epi32(set(start_y[j]), _mm256_mullo_epi32(k, set(step_y[j])));
            let rx = _mm256_sub_epi32(_mm256_srai_epi32::<16>(px), set(min_x[j]));
            let ry = _mm256_sub_epi32(_mm256_srai_epi32::<16>(py), set(min_y[j]));
            // Byte offset in the tables: 64 or 32 per row down, 3 per pixel.
            let rel = _mm256_add_epi32(
                _mm256_sllv_epi32(ry, set(shifts[j])),
                _mm256_add_epi32(rx, _mm256_slli_epi32::<1>(rx)),
            );
            // Spread to the 24 (pixel, channel) lanes: the offset's low byte, and the
            // positions' fractions (their second bytes).
            let idx = _mm512_add_epi16(
                _mm512_maskz_permutexvar_epi8(even_bytes, low, _mm512_castsi256_si512(rel)),
                channel,
            );
            let fx =
                _mm512_maskz_permutexvar_epi8(even_bytes, fraction, _mm512_castsi256_si512(px));
            let fy =
                _mm512_maskz_permutexvar_epi8(even_bytes, fraction, _mm512_castsi256_si512(py));
            let w11 = _mm512_srli_epi16::<8>(_mm512_add_epi16(
                _mm512_mullo_epi16(fx, fy),
                _mm512_set1_epi16(128),
            ));
            let w01 = _mm512_sub_epi16(fx, w11);
            let w10 = _mm512_sub_epi16(fy, w11);
            let w00 = _mm512_sub_epi16(
                _mm512_add_epi16(_mm512_set1_epi16(256), w11),
                _mm512_add_epi16(fx, fy),
            );
            // SAFETY: base + end <= src.len(), checked above.
            (
                unsafe { src.as_ptr().add(bases[j] as usize) },
                idx,
                [w00, w01, w10, w11],
            )
        };
        // The level, wide and narrow rows' blend, inlined in each row of the loops
        // below (a macro: LLVM would not inline it as a closure, and every call then
        // spilled the registers).
        macro_rules! row {
            ($j:expr) => {{
                let j: usize = $j;
                let (p, idx, w) = taps(j);
                let layout = if level & (1 << j) != 0 {
                    Layout::Level
                } else if wide & (1 << j) != 0 {
                    Layout::Wide
                } else {
                    Layout::Narrow
                };
                // SAFETY: as above (the macro is used in unsafe blocks).
                blend_row(p, stride, layout, even_bytes, idx, w)
            }};
        }
        let out = out.as_mut_ptr();
        // SAFETY: out holds row j's 24 bytes (the caller's contract).
        let store = |j: usize, bytes| unsafe {
            _mm512_mask_storeu_epi8(out.add(j * row_bytes).cast(), 0x00ff_ffff, bytes)
        };
        // Rows j and j + 1 from one register (finish_pair's): the second's bytes are
        // stored from 32 bytes before its row, those bytes masked off.
        // SAFETY: out holds rows j and j + 1's 24 bytes (the caller's contract); the
        // masked-off bytes are not accessed.
        let store_pair = |j: usize, bytes| unsafe {
            let second = out.add((j + 1) * row_bytes).wrapping_sub(32);
            _mm512_mask_storeu_epi8(out.add(j * row_bytes).cast(), 0x00ff_ffff, bytes);
            _mm512_mask_storeu_epi8(second.cast(), 0x00ff_ffff << 32, bytes);
        };
        // All eight rows, two at a time (a pair shares the packing and the gain table;
        // the out-of-order core overlaps the pairs), where they are all done.
        if done == 0xff {
            // (`rows` is 8 here; a bound LLVM does not know keeps it from unrolling
            // the four pairs, which more than doubled the kernel and slowed it.)
            for j in (0..rows).step_by(2) {
                // SAFETY: the features are enabled.
                store_pair(j, unsafe { finish_pair(row!(j), row!(j + 1), luts) });
            }
        } else {
            let mut todo = done as u32;
            while todo != 0 {
                let j = todo.trailing_zeros() as usize;
                todo &= todo - 1;
                // SAFETY: the features are enabled.
                store(j, unsafe { finish(row!(j), luts) });
            }
        }
        // Tall rows (steep spans, about one in seventy), one at a time.
        let mut todo = done_tall as u32;
        while todo != 0 {
            let j = todo.trailing_zeros() as usize;
            todo &= todo - 1;
            let (p, idx, w) = taps(j);
            // SAFETY: as above.
            store(j, unsafe { blend_tall(p, stride, idx, w, luts) });
        }
        all & !((done | done_tall) as u32)
    }
}

/// The inner loop that applies smooth blocks: plain Rust, AVX2 gathers, or AVX-512
/// byte permutes (which also need VBMI). All give the same bytes.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    Scalar,
    Avx2,
    Avx512,
}

impl Kernel {
    /// Every kernel, plainest first.
    pub const ALL: [Kernel; 3] = [Kernel::Scalar, Kernel::Avx2, Kernel::Avx512];

    /// Its name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512 => "avx512",
        }
    }

    /// Whether this CPU runs it (the answer is cached; nothing is allocated).
    pub fn is_available(self) -> bool {
        match self {
            Kernel::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => {
                use std::arch::is_x86_feature_detected as has;
                has!("avx2")
                    && has!("avx512f")
                    && has!("avx512bw")
                    && has!("avx512vl")
                    && has!("avx512vbmi")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The kernels this CPU runs, plainest first.
    pub fn available() -> Vec<Kernel> {
        Kernel::ALL
            .into_iter()
            .filter(|k| k.is_available())
            .collect()
    }

    /// The fastest available.
    pub fn best() -> Kernel {
        Kernel::ALL
            .into_iter()
            .rev()
            .find(|k| k.is_available())
            .unwrap_or(Kernel::Scalar)
    }
}

/// Writes a blended pixel through a camera's gain table.
#[inline(always)]
fn put(o: &mut [u8], lut: &[u8; 256], v: [u8; 3]) {
    o[0] = lut[v[0] as usize];
    o[1] = lut[v[1] as usize];
    o[2] = lut[v[2] as usize];
}

/// Side of a block of the blocked table.
pub const BLOCK: u32 = 8;

/// Source positions are 16.16 fixed point in the blocked table.
const FRAC: u32 = 16;

/// The largest difference, in source pixels, between a position interpolated from a
/// block's corners and the exact one, for the block to be interpolated.
pub const MAX_INTERPOLATION_ERROR: f64 = 1.0 / 32.0;

/// A pixel's exact source position, where its taps are plain bilinear.
#[derive(Clone, Copy, Debug)]
struct Exact {
    x: f64,
    y: f64,
}

#[derive(Clone, Copy, Debug)]
enum Block {
    /// No pixel shows anything.
    Empty,
    /// One camera; source positions interpolated from the corners (16.16 fixed point,
    /// top-left, top-right, bottom-left, bottom-right, the right and bottom corners
    /// being those of the next block).
    Smooth { camera: u8, corners: [[i32; 2]; 4] },
    /// Exact taps, from `start` in `Blocks::taps`, row-major within the block; `packed`
    /// of its rows also as [`PackedRow`]s from `Blocks::packed[first]`, grouped by
    /// camera.
    Exact { start: u32, packed: u8, first: u32 },
}

/// How the AVX-512 kernel holds the source bytes a row of eight pixels reads: 64-byte
/// tables for `vpermb` or pairs of them for `vpermi2b`, as rows of the source under the
/// row's span. The first that fits is used (`ALL`'s order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    /// A level span: ≤ 8 pixels across, ≤ 1 row down; two tables of two rows of 32
    /// bytes (the top taps in the first, the bottom ones in the second, one row lower),
    /// each read with the one-table `vpermb`. 81 % of the native equirect's smooth rows.
    Level,
    /// A long one: ≤ 19 pixels across, ≤ 1 row down; three rows of 64 bytes (the
    /// bottom taps in the second and third).
    Wide,
    /// A slanting one: ≤ 8 across, ≤ 2 down; four rows of 32 bytes.
    Narrow,
    /// A steep one: ≤ 3 across, ≤ 6 down; eight rows of 16 bytes.
    Tall,
}

impl Layout {
    /// In the order they are tried.
    const ALL: [Layout; 4] = [Layout::Level, Layout::Wide, Layout::Narrow, Layout::Tall];

    /// The largest spans of the top-left taps, in pixels across and rows down.
    fn spans(self) -> (i32, i32) {
        match self {
            Layout::Level => (8, 1),
            Layout::Wide => (19, 1),
            Layout::Narrow => (8, 2),
            Layout::Tall => (3, 6),
        }
    }

    /// Bytes per table row, as a shift.
    fn shift(self) -> u32 {
        match self {
            Layout::Wide => 6,
            Layout::Level | Layout::Narrow => 5,
            Layout::Tall => 4,
        }
    }

    /// Bytes from the window's first byte to one past the last it loads.
    fn end(self, stride: usize) -> usize {
        match self {
            Layout::Level => 2 * stride + 32,
            Layout::Wide => 2 * stride + 64,
            Layout::Narrow => 3 * stride + 32,
            Layout::Tall => 7 * stride + 16,
        }
    }
}

/// A full row of an exact block whose eight taps read one camera within a small
/// window, packed for the AVX-512 kernel: the same taps, as the byte offset of the
/// window in the camera's frame and each pixel's offset and weights inside it.
#[derive(Clone, Copy, Debug)]
struct PackedRow {
    /// Pixel i's (w00, w01, w10, w11) at 4i.
    weights: [u16; 32],
    /// Pixel i's top-left sample in the window: 2^shift bytes per row down, 3 per
    /// pixel across.
    rel: [u8; 8],
    /// Byte offset of the window's top-left sample in the frame.
    base: u32,
    /// The window's layout.
    layout: Layout,
    /// The row in its block.
    row: u8,
    /// The camera read.
    camera: u8,
    /// The pixels of the row it writes (bit i: pixel i), those of its camera.
    pixels: u8,
    /// The same as a mask of the row's 24 bytes.
    store: u32,
}

impl PackedRow {
    /// The pixels `pixels` (bit i: pixel i) of row `row` of a block, whose taps all read
    /// `camera` (with `width` × `height` pixels), packed if they fit one of the two
    /// windows. The row's other taps get zero weights.
    fn pack(taps: &[Tap], row: u8, pixels: u8, width: u32, height: u32) -> Option<PackedRow> {
        let chosen: Vec<usize> = (0..taps.len().min(8))
            .filter(|&i| pixels & (1 << i) != 0)
            .collect();
        let camera = taps[*chosen.first()?].camera;
        if camera == NO_CAMERA || chosen.iter().any(|&i| taps[i].camera != camera) {
            return None;
        }
        let xy = |t: &Tap| ((t.index % width) as i64, (t.index / width) as i64);
        let (xs, ys): (Vec<i64>, Vec<i64>) = chosen.iter().map(|&i| xy(&taps[i])).unzip();
        let (xmin, ymin) = (*xs.iter().min()?, *ys.iter().min()?);
        let (xspan, yspan) = (xs.iter().max()? - xmin, ys.iter().max()? - ymin);
        let layout = Layout::ALL.into_iter().find(|l| {
            let (x, y) = l.spans();
            xspan <= x as i64 && yspan <= y as i64
        })?;
        let stride = 3 * width as i64;
        let base = ymin * stride + 3 * xmin;
        if base + layout.end(stride as usize) as i64 > stride * height as i64 {
            return None;
        }
        let down = 1 << layout.shift();
        let mut packed = PackedRow {
            weights: [0; 32],
            rel: [0; 8],
            base: base as u32,
            layout,
            row,
            camera,
            pixels,
            store: chosen.iter().map(|&i| 0b111 << (3 * i)).sum(),
        };
        for (k, &i) in chosen.iter().enumerate() {
            packed.weights[4 * i..4 * i + 4].copy_from_slice(&taps[i].weights);
            packed.rel[i] = ((ys[k] - ymin) * down + 3 * (xs[k] - xmin)) as u8;
        }
        Some(packed)
    }
}

/// The blocked table.
#[derive(Clone, Debug)]
struct Blocks {
    across: u32,
    blocks: Vec<Block>,
    taps: Vec<Tap>,
    packed: Vec<PackedRow>,
}

/// Source position of pixel (i, j) of a block with `corners`: the corners lerped down
/// the block's left and right sides, then across the row. Integer arithmetic, shared by
/// the build (which checks it) and the per-frame loop (which steps it).
#[inline(always)]
fn row_start_step(corners: &[[i32; 2]; 4], j: u32) -> ([i32; 2], [i32; 2]) {
    let j = j as i32;
    let shift = BLOCK.trailing_zeros();
    let mut start = [0; 2];
    let mut step = [0; 2];
    for a in 0..2 {
        let l = corners[0][a] + (((corners[2][a] - corners[0][a]) * j) >> shift);
        let r = corners[1][a] + (((corners[3][a] - corners[1][a]) * j) >> shift);
        start[a] = l;
        step[a] = (r - l) >> shift;
    }
    (start, step)
}

impl Blocks {
    fn build(
        rig: &Rig,
        views: &[CameraView],
        masks: &[Vec<bool>],
        projection: &Projection,
        resolved: &[(Tap, Option<Exact>)],
    ) -> Self {
        let (width, height) = projection.size();
        let across = width.div_ceil(BLOCK);
        let down = height.div_ceil(BLOCK);
        let one = (1u32 << FRAC) as f64;
        let fixed = |v: f64| (v * one).round() as i32;
        let kinds: Vec<Block> = (0..across * down)
            .into_par_iter()
            .map(|b| {
                let (bx, by) = ((b % across) * BLOCK, (b / across) * BLOCK);
                let pixels = || {
                    (by..(by + BLOCK).min(height))
                        .flat_map(move |y| (bx..(bx + BLOCK).min(width)).map(move |x| (x, y)))
                };
                let at = |x: u32, y: u32| &resolved[(y * width + x) as usize];
                if pixels().all(|(x, y)| at(x, y).0.camera == NO_CAMERA) {
                    return Block::Empty;
                }
                let exact = Block::Exact {
                    start: 0,
                    packed: 0,
                    first: 0,
                };
                if bx + BLOCK > width || by + BLOCK > height {
                    return exact;
                }
                let camera = at(bx, by).0.camera;
                if !pixels().all(|(x, y)| at(x, y).0.camera == camera && at(x, y).1.is_some()) {
                    return exact;
                }
                // The corners: the exact source positions of the pixel centres at the
                // block's corners, in the block's camera.
                let mut corners = [[0i32; 2]; 4];
                for (c, (dx, dy)) in [(0, 0), (BLOCK, 0), (0, BLOCK), (BLOCK, BLOCK)]
                    .into_iter()
                    .enumerate()
                {
                    let Some(d) = projection.dir((bx + dx) as f64, (by + dy) as f64) else {
                        return exact;
                    };
                    let Some(p) = source_pixel(rig, views, camera as usize, &d) else {
                        return exact;
                    };
                    // Far outside any image (a direction nearly behind the camera):
                    // not a block to interpolate, and the fixed point must not overflow.
                    if !(p.x.abs() < 16384.0 && p.y.abs() < 16384.0) {
                        return exact;
                    }
                    corners[c] = [fixed(p.x), fixed(p.y)];
                }
                // Corners of a smooth block lie a few pixels apart; this also keeps
                // every product in `row_start_step` inside i32.
                let near =
                    |a: [i32; 2], b: [i32; 2]| (0..2).all(|k| (a[k] - b[k]).abs() < (64 << FRAC));
                if !(near(corners[0], corners[1])
                    && near(corners[0], corners[2])
                    && near(corners[1], corners[3])
                    && near(corners[2], corners[3]))
                {
                    return exact;
                }
                for j in 0..BLOCK {
                    let (start, step) = row_start_step(&corners, j);
                    for i in 0..BLOCK {
                        let e = at(bx + i, by + j).1.expect("checked above");
                        let p = [start[0] + step[0] * i as i32, start[1] + step[1] * i as i32];
                        let (px, py) = (p[0] as f64 / one, p[1] as f64 / one);
                        // The four source pixels read: inside the image and the cell.
                        let k = rig.cameras[camera as usize].intrinsics;
                        let (sx, sy) = ((p[0] >> FRAC) as i64, (p[1] >> FRAC) as i64);
                        let (w, h) = (k.width as i64, k.height as i64);
                        let mask = &masks[camera as usize];
                        let readable = p[0] >= 0
                            && p[1] >= 0
                            && sx <= w - 2
                            && sy <= h - 2
                            && [(0, 0), (1, 0), (0, 1), (1, 1)]
                                .iter()
                                .all(|(dx, dy)| mask[((sy + dy) * w + sx + dx) as usize]);
                        if !readable
                            || (px - e.x).abs() > MAX_INTERPOLATION_ERROR
                            || (py - e.y).abs() > MAX_INTERPOLATION_ERROR
                        {
                            return exact;
                        }
                    }
                }
                Block::Smooth { camera, corners }
            })
            .collect();
        // Exact blocks' taps, contiguous per block, and the rows that pack.
        let mut taps = Vec::new();
        let mut packed = Vec::new();
        let blocks = kinds
            .into_iter()
            .enumerate()
            .map(|(b, kind)| match kind {
                Block::Exact { .. } => {
                    let (bx, by) = ((b as u32 % across) * BLOCK, (b as u32 / across) * BLOCK);
                    let start = taps.len() as u32;
                    let first = packed.len();
                    for (j, y) in (by..(by + BLOCK).min(height)).enumerate() {
                        let row = taps.len();
                        for x in bx..(bx + BLOCK).min(width) {
                            taps.push(resolved[(y * width + x) as usize].0);
                        }
                        // One packed row per camera the row reads (cell boundaries
                        // cross exact blocks), where its pixels fit a window.
                        let row_taps = &taps[row..];
                        let mut cameras: Vec<u8> = row_taps.iter().map(|t| t.camera).collect();
                        cameras.sort_unstable();
                        cameras.dedup();
                        for k in cameras {
                            let Some(c) = rig.cameras.get(k as usize) else {
                                continue;
                            };
                            let pixels = (0..row_taps.len())
                                .filter(|&i| row_taps[i].camera == k)
                                .fold(0u8, |m, i| m | 1 << i);
                            let (w, h) = (c.intrinsics.width, c.intrinsics.height);
                            if let Some(p) = PackedRow::pack(row_taps, j as u8, pixels, w, h) {
                                packed.push(p);
                            }
                        }
                    }
                    // One kernel call per camera.
                    packed[first..].sort_by_key(|p| p.camera);
                    let rows = (packed.len() - first) as u8;
                    let first = first as u32;
                    Block::Exact {
                        start,
                        packed: rows,
                        first,
                    }
                }
                other => other,
            })
            .collect();
        Blocks {
            across,
            blocks,
            taps,
            packed,
        }
    }
}

/// Where a camera sees a direction: its virtual pose and whether its image is mirrored.
struct CameraView {
    cam_from_dir: nalgebra::Rotation3<f64>,
    mirrored: bool,
}

fn camera_view(rig: &Rig, index: usize) -> CameraView {
    let virt: Pose = rig.virtual_pose(index);
    CameraView {
        cam_from_dir: virt.rotation.inverse(),
        mirrored: matches!(rig.cameras[index].role, CameraRole::Side { .. }),
    }
}

/// Source pixel position of a direction in camera `index`, if it projects.
fn source_pixel(
    rig: &Rig,
    views: &[CameraView],
    index: usize,
    d: &Vector3<f64>,
) -> Option<Point2<f64>> {
    let v = &views[index];
    let mut c = v.cam_from_dir * d;
    if v.mirrored {
        c.x = -c.x;
    }
    rig.cameras[index].intrinsics.project(&c)
}

/// The direction (from O) that source pixel (x, y) of camera `index` shows.
fn pixel_dir(
    rig: &Rig,
    views: &[CameraView],
    index: usize,
    x: f64,
    y: f64,
) -> Option<Vector3<f64>> {
    let n = rig.cameras[index]
        .intrinsics
        .normalized_from_pixel(Point2::new(x, y))?;
    let v = &views[index];
    let sx = if v.mirrored { -n.x } else { n.x };
    Some(v.cam_from_dir.inverse() * Vector3::new(sx, n.y, 1.0))
}

/// For every camera, which of its pixels show its own cell through its own optics.
fn cell_masks(rig: &Rig, views: &[CameraView]) -> Vec<Vec<bool>> {
    (0..rig.cameras.len())
        .map(|i| {
            let k = rig.cameras[i].intrinsics;
            (0..k.width * k.height)
                .into_par_iter()
                .map(|p| {
                    let (x, y) = ((p % k.width) as f64, (p / k.width) as f64);
                    // The whole pixel, not just its centre: a pixel straddling the
                    // mirror's edge integrates both sides.
                    [
                        (0.0, 0.0),
                        (-0.5, -0.5),
                        (0.5, -0.5),
                        (-0.5, 0.5),
                        (0.5, 0.5),
                    ]
                    .iter()
                    .all(|(dx, dy)| {
                        pixel_dir(rig, views, i, x + dx, y + dy).is_some_and(|d| rig.sees(i, &d))
                    })
                })
                .collect()
        })
        .collect()
}

impl RemapTable {
    /// Builds the table for `rig` and `projection`.
    pub fn build(rig: &Rig, projection: &Projection) -> Self {
        let views: Vec<CameraView> = (0..rig.cameras.len())
            .map(|i| camera_view(rig, i))
            .collect();
        let masks = cell_masks(rig, &views);
        let (width, height) = projection.size();
        let blind = std::sync::Mutex::new(Vec::<u32>::new());
        let resolved: Vec<(Tap, Option<Exact>)> = (0..width * height)
            .into_par_iter()
            .map(|p| {
                let (x, y) = ((p % width) as f64, (p / width) as f64);
                let none = (
                    Tap {
                        camera: NO_CAMERA,
                        index: 0,
                        weights: [0; 4],
                    },
                    None,
                );
                let Some(d) = projection.dir(x, y) else {
                    return none;
                };
                // A pyramid tile shows only its own camera's cell.
                if let Projection::Pyramid {
                    tile_width,
                    tile_height,
                    ..
                } = projection
                {
                    let tile = (y as u32 / tile_height) * 4 + x as u32 / tile_width;
                    if rig.cell_of(&d).map(|c| c.camera_index() as u32) != Some(tile) {
                        return none;
                    }
                }
                let Some(cell) = rig.cell_of(&d) else {
                    return none;
                };
                // The camera of the direction's cell by the design, unless — the cameras
                // standing where they actually stand — a neighbour really sees it and it
                // does not.
                let designed = cell.camera_index();
                let n = rig.faces() as usize;
                let neighbours = match designed {
                    0 => vec![],
                    k => vec![0, (k - 1 + n - 1) % n + 1, k % n + 1],
                };
                let cam = std::iter::once(designed)
                    .chain(neighbours)
                    .find(|&c| rig.sees(c, &d))
                    .unwrap_or(designed);
                let Some(src) = source_pixel(rig, &views, cam, &d) else {
                    return none;
                };
                let k = rig.cameras[cam].intrinsics;
                let (w, h) = (k.width as i64, k.height as i64);
                let (fx, fy) = (src.x.floor(), src.y.floor());
                let (x0, y0) = ((fx as i64).clamp(0, w - 2), (fy as i64).clamp(0, h - 2));
                let (ax, ay) = (
                    (src.x - x0 as f64).clamp(0.0, 1.0),
                    (src.y - y0 as f64).clamp(0.0, 1.0),
                );
                let raw = [
                    (1.0 - ax) * (1.0 - ay),
                    ax * (1.0 - ay),
                    (1.0 - ax) * ay,
                    ax * ay,
                ];
                let offsets = [(0, 0), (1, 0), (0, 1), (1, 1)];
                let mask = &masks[cam];
                let mut wts = [0.0f64; 4];
                let mut inside = 0;
                for (i, (dx, dy)) in offsets.iter().enumerate() {
                    if mask[((y0 + dy) * w + x0 + dx) as usize] {
                        wts[i] = raw[i];
                        inside += 1;
                    }
                }
                let sum: f64 = wts.iter().sum();
                if sum <= 1e-9 {
                    blind.lock().expect("blind list").push(p);
                    // Every tap is outside the cell: a direction no camera sees, such as
                    // the 0.2° behind the flat transitions between the side and centre
                    // cells. Take the nearest source pixel that does show the cell.
                    let mut best: Option<(f64, i64, i64)> = None;
                    for dy in -4i64..=5 {
                        for dx in -4i64..=5 {
                            let (px, py) = (x0 + dx, y0 + dy);
                            if px < 0
                                || py < 0
                                || px >= w
                                || py >= h
                                || !mask[(py * w + px) as usize]
                            {
                                continue;
                            }
                            let d2 = (px as f64 - src.x).powi(2) + (py as f64 - src.y).powi(2);
                            if best.is_none_or(|b| d2 < b.0) {
                                best = Some((d2, px, py));
                            }
                        }
                    }
                    let Some((_, px, py)) = best else { return none };
                    let (bx, by) = (px.min(w - 2), py.min(h - 2));
                    let tap = (px - bx) as usize + 2 * (py - by) as usize;
                    let mut weights = [0u16; 4];
                    weights[tap] = WEIGHT_ONE as u16;
                    return (
                        Tap {
                            camera: cam as u8,
                            index: (by * w + bx) as u32,
                            weights,
                        },
                        None,
                    );
                }
                let sum: f64 = wts.iter().sum();
                // Fixed point, the rounding error given to the largest weight.
                let mut q = wts.map(|v| (v / sum * WEIGHT_ONE as f64).round() as i32);
                let err = WEIGHT_ONE as i32 - q.iter().sum::<i32>();
                let big = (0..4).fold(0, |b, i| if q[i] > q[b] { i } else { b });
                q[big] += err;
                let tap = Tap {
                    camera: cam as u8,
                    index: (y0 * w + x0) as u32,
                    weights: q.map(|v| v.max(0) as u16),
                };
                // Plain bilinear (every tap inside the cell, nothing clamped): the
                // blocked table may interpolate it.
                let plain = inside == 4
                    && src.x >= 0.0
                    && src.y >= 0.0
                    && fx as i64 <= w - 2
                    && fy as i64 <= h - 2;
                (tap, plain.then_some(Exact { x: src.x, y: src.y }))
            })
            .collect();
        let taps: Vec<Tap> = resolved.iter().map(|r| r.0).collect();
        let blocks = Blocks::build(rig, &views, &masks, projection, &resolved);
        let gains = rig
            .cameras
            .iter()
            .map(|c| match c.role {
                CameraRole::Centre => 256,
                CameraRole::Side { .. } => (256.0 / rig.prism.reflectance.max(0.05)).round() as u16,
            })
            .collect();
        let mut table = RemapTable {
            width,
            height,
            sources: rig
                .cameras
                .iter()
                .map(|c| (c.intrinsics.width, c.intrinsics.height))
                .collect(),
            gains: Vec::new(),
            luts: Vec::new(),
            identity: Vec::new(),
            taps,
            blocks,
            blind: Vec::new(),
            filled: Vec::new(),
        };
        let mut blind = blind.into_inner().expect("blind list");
        blind.sort_unstable();
        // Atlases (pyramid, cube map) are not continuous across their tiles: their blind
        // pixels keep the nearest pixel.
        if !matches!(
            projection,
            Projection::Pyramid { .. } | Projection::Cubemap { .. }
        ) {
            table.blind = table.fill_across(&blind);
            table.filled = vec![false; table.taps.len()];
            for (p, from) in &table.blind {
                table.filled[*p as usize] = !from.is_empty();
            }
        } else {
            table.blind = blind.iter().map(|&p| (p, Vec::new())).collect();
        }
        table.set_gains(gains);
        table
    }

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
        self.luts = gains
            .iter()
            .map(|&g| {
                let g = g as f32 / 256.0;
                std::array::from_fn(|v| {
                    srgb8_from_linear((linear_from_srgb(v as f32 / 255.0) * g).min(1.0))
                })
            })
            .collect();
        self.identity = self
            .luts
            .iter()
            .map(|l| l.iter().enumerate().all(|(i, &v)| v as usize == i))
            .collect();
        self.gains = gains;
    }

    /// The share of the covered output pixels that no camera's pixels showing its cell
    /// reach (the directions behind the flat transitions; slivers of a rig whose
    /// cameras are off the single viewpoint), filled from the nearest pixel that does.
    pub fn blind_fraction(&self) -> f64 {
        let covered = self.taps.iter().filter(|t| t.camera != NO_CAMERA).count();
        self.blind.len() as f64 / covered.max(1) as f64
    }

    /// For each blind output pixel, the seen output pixels it is filled from.
    fn fill_across(&self, blind: &[u32]) -> Vec<(u32, Vec<(u32, f32)>)> {
        const REACH: i64 = 24;
        let (w, h) = (self.width as i64, self.height as i64);
        let mut is_blind = vec![false; self.taps.len()];
        for &p in blind {
            is_blind[p as usize] = true;
        }
        blind
            .iter()
            .map(|&p| {
                let (x, y) = (p as i64 % w, p as i64 / w);
                let mut from: Vec<(u32, f32)> = Vec::new();
                for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    for d in 1..=REACH {
                        let (qx, qy) = (x + dx * d, y + dy * d);
                        if qx < 0 || qy < 0 || qx >= w || qy >= h {
                            break;
                        }
                        let q = (qy * w + qx) as usize;
                        if self.taps[q].camera == NO_CAMERA {
                            break;
                        }
                        if !is_blind[q] {
                            from.push((q as u32, 1.0 / d as f32));
                            break;
                        }
                    }
                }
                let total: f32 = from.iter().map(|f| f.1).sum();
                for f in &mut from {
                    f.1 /= total;
                }
                (p, from)
            })
            .collect()
    }

    /// Fills the blind output pixels of an 8-bit output from their seen neighbours.
    fn fill_blind(&self, out: &mut [u8]) {
        for (p, from) in &self.blind {
            if from.is_empty() {
                continue;
            }
            let mut acc = [0.0f32; 3];
            for &(q, wt) in from {
                let o = 3 * q as usize;
                for (c, a) in acc.iter_mut().enumerate() {
                    *a += wt * out[o + c] as f32;
                }
            }
            let o = 3 * *p as usize;
            for (c, a) in acc.iter().enumerate() {
                out[o + c] = a.round().clamp(0.0, 255.0) as u8;
            }
        }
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

    /// The plain scalar version, on linear float frames: the test oracle.
    pub fn apply_f32(&self, frames: &[&Image<Rgb>]) -> Image<Rgb> {
        let mut out = Image::filled(self.width, self.height, [0.0f32; 3]);
        for (o, t) in out.data.iter_mut().zip(&self.taps) {
            if t.camera == NO_CAMERA {
                continue;
            }
            let src = frames[t.camera as usize];
            let w = src.width as usize;
            let base = t.index as usize;
            let idx = [base, base + 1, base + w, base + w + 1];
            let gain = self.gains[t.camera as usize] as f32 / 256.0;
            for (c, oc) in o.iter_mut().enumerate() {
                let acc: f32 = idx
                    .iter()
                    .zip(&t.weights)
                    .map(|(&i, &w)| w as f32 / WEIGHT_ONE as f32 * src.data[i][c])
                    .sum();
                *oc = acc * gain;
            }
        }
        for (p, from) in &self.blind {
            if !from.is_empty() {
                let v = from.iter().fold([0.0f32; 3], |a, &(q, wt)| {
                    let s = out.data[q as usize];
                    [a[0] + wt * s[0], a[1] + wt * s[1], a[2] + wt * s[2]]
                });
                out.data[*p as usize] = v;
            }
        }
        out
    }

    /// Per camera, the gain as a table on 8-bit sRGB values: decoded, multiplied by the
    /// (linear) gain, encoded again.
    pub fn gain_tables(&self) -> &[[u8; 256]] {
        &self.luts
    }

    /// Applies the table to 8-bit RGB frames (interleaved, one slice per camera) into a
    /// caller-owned RGB buffer: fixed-point bilinear on the encoded values, then the
    /// camera's gain table; bands of [`BLOCK`] rows in parallel; no allocation. Blocks
    /// whose source positions interpolate from their corners (within
    /// [`MAX_INTERPOLATION_ERROR`] of the exact table, reading only pixels of the
    /// camera's cell) are stepped without reading a table; the others read their exact
    /// taps. Uncovered pixels get `background`.
    ///
    /// # Panics
    /// If a frame is smaller than its camera's image.
    pub fn apply_into(&self, frames: &[&[u8]], background: [u8; 3], out: &mut [u8]) {
        self.apply_blocked(frames, background, out, Kernel::best());
    }

    /// The blocked remap, then the fill of the blind pixels.
    fn apply_blocked(&self, frames: &[&[u8]], background: [u8; 3], out: &mut [u8], kernel: Kernel) {
        self.apply_blocks(frames, background, out, kernel);
        self.fill_blind(out);
    }

    /// [`RemapTable::apply_into`] with a given inner loop (panics if the CPU lacks
    /// it): what other CPUs run, for the tests to compare.
    #[doc(hidden)]
    pub fn apply_into_kernel(
        &self,
        kernel: Kernel,
        frames: &[&[u8]],
        background: [u8; 3],
        out: &mut [u8],
    ) {
        assert!(
            kernel.is_available(),
            "the {} kernel is not available on this CPU",
            kernel.name()
        );
        self.apply_blocked(frames, background, out, kernel);
    }

    fn apply_blocks(&self, frames: &[&[u8]], background: [u8; 3], out: &mut [u8], kernel: Kernel) {
        self.check_frames(frames, out);
        let width = self.width as usize;
        let (luts, identity) = (&self.luts[..], &self.identity[..]);
        let blocks = &self.blocks;
        out.par_chunks_mut(width * 3 * BLOCK as usize)
            .enumerate()
            .for_each(|(band, orows)| {
                let rows = orows.len() / (width * 3);
                let row_blocks = &blocks.blocks
                    [band * blocks.across as usize..(band + 1) * blocks.across as usize];
                for (bx, block) in row_blocks.iter().enumerate() {
                    let x0 = bx * BLOCK as usize;
                    let cols = (width - x0).min(BLOCK as usize);
                    let row = |j: usize| (j * width + x0) * 3..(j * width + x0 + cols) * 3;
                    match *block {
                        Block::Empty => {
                            for j in 0..rows {
                                for px in orows[row(j)].chunks_exact_mut(3) {
                                    px.copy_from_slice(&background);
                                }
                            }
                        }
                        Block::Exact {
                            start,
                            packed,
                            first,
                        } => {
                            // The pixels of each row left to the scalar loop.
                            let mut left = [((1u32 << cols) - 1) as u8; BLOCK as usize];
                            #[cfg(target_arch = "x86_64")]
                            if kernel == Kernel::Avx512 {
                                let rows = &blocks.packed[first as usize..][..packed as usize];
                                for group in rows.chunk_by(|a, b| a.camera == b.camera) {
                                    let cam = group[0].camera as usize;
                                    for r in group {
                                        left[r.row as usize] &= !r.pixels;
                                    }
                                    let lut = (!identity[cam]).then_some(&luts[cam]);
                                    // SAFETY: AVX-512 VBMI is present (`Kernel::available`);
                                    // the build checked each packed row's window to lie in
                                    // its camera's image; orows holds the block's rows
                                    // from x0.
                                    unsafe {
                                        simd::packed_rows_vbmi(
                                            frames[cam],
                                            self.sources[cam].0 as usize * 3,
                                            group,
                                            lut,
                                            &mut orows[x0 * 3..],
                                            width * 3,
                                        )
                                    };
                                }
                            }
                            for (j, &left) in left.iter().enumerate().take(rows) {
                                if left == 0 {
                                    continue;
                                }
                                let taps = &blocks.taps[start as usize + j * cols..][..cols];
                                let pixels = orows[row(j)].chunks_exact_mut(3).zip(taps);
                                for (i, (px, t)) in pixels.enumerate() {
                                    if left & (1 << i) != 0 {
                                        self.tap_pixel(frames, luts, t, background, px);
                                    }
                                }
                            }
                        }
                        Block::Smooth { camera, corners } => {
                            let cam = camera as usize;
                            let src = frames[cam];
                            let stride = self.sources[cam].0 as usize * 3;
                            let lut = &luts[cam];
                            let mut todo = (1u32 << rows) - 1;
                            #[cfg(target_arch = "x86_64")]
                            if kernel == Kernel::Avx512 && cols == BLOCK as usize {
                                let lut = (!identity[cam]).then_some(lut);
                                // SAFETY: AVX-512 VBMI is present (`Kernel::available`);
                                // orows holds the block's rows from x0.
                                todo = unsafe {
                                    simd::smooth_block_vbmi(
                                        src,
                                        stride,
                                        &corners,
                                        rows,
                                        lut,
                                        &mut orows[x0 * 3..],
                                        width * 3,
                                    )
                                };
                            }
                            while todo != 0 {
                                let j = todo.trailing_zeros() as usize;
                                todo &= todo - 1;
                                let o = &mut orows[row(j)];
                                let (start, step) = row_start_step(&corners, j as u32);
                                #[cfg(target_arch = "x86_64")]
                                if kernel != Kernel::Scalar && cols == BLOCK as usize {
                                    // SAFETY: AVX2 is present; the build checked every
                                    // 2 × 2 block this row reads to lie in the image.
                                    unsafe { simd::smooth_row8(src, stride, start, step, lut, o) };
                                    continue;
                                }
                                let (mut px, mut py) = (start[0], start[1]);
                                for out_px in o.chunks_exact_mut(3) {
                                    let ((sx, sy), w) = fixed_tap(px, py);
                                    // SAFETY: the build checked this 2 × 2 block to lie in
                                    // the image (`readable`).
                                    let v = unsafe { blend(src, sy * stride + sx * 3, stride, w) };
                                    put(out_px, lut, v);
                                    px += step[0];
                                    py += step[1];
                                }
                            }
                        }
                    }
                }
            });
    }

    fn check_frames(&self, frames: &[&[u8]], out: &[u8]) {
        assert_eq!(frames.len(), self.sources.len(), "one frame per camera");
        for (k, (f, (w, h))) in frames.iter().zip(&self.sources).enumerate() {
            assert!(
                f.len() >= (w * h * 3) as usize,
                "frame of camera {k} too small"
            );
        }
        assert_eq!(
            out.len(),
            (self.width * self.height * 3) as usize,
            "output size"
        );
    }

    /// One output pixel from its exact tap.
    #[inline(always)]
    fn tap_pixel(
        &self,
        frames: &[&[u8]],
        luts: &[[u8; 256]],
        t: &Tap,
        background: [u8; 3],
        o: &mut [u8],
    ) {
        if t.camera == NO_CAMERA {
            o.copy_from_slice(&background);
            return;
        }
        let cam = t.camera as usize;
        // SAFETY: the build clamps every tap's 2 × 2 block into the image.
        let v = unsafe {
            blend(
                frames[cam],
                t.index as usize * 3,
                self.sources[cam].0 as usize * 3,
                t.weights.map(|v| v as u32),
            )
        };
        put(o, &luts[cam], v);
    }

    /// Applies the exact per-pixel table (no blocks) to 8-bit frames: the reference the
    /// blocked [`RemapTable::apply_into`] is tested against.
    pub fn apply_taps_into(&self, frames: &[&[u8]], background: [u8; 3], out: &mut [u8]) {
        self.check_frames(frames, out);
        for (o, t) in out.chunks_exact_mut(3).zip(&self.taps) {
            self.tap_pixel(frames, &self.luts, t, background, o);
        }
        self.fill_blind(out);
    }

    /// [`RemapTable::apply_taps_into`] with another list of taps in place of the exact
    /// table (the blocked table's test applies [`RemapTable::blocked_taps`] this way).
    ///
    /// # Panics
    /// If `taps` is not one per output pixel, or a tap names a camera the table does not
    /// have or reads outside its image.
    #[doc(hidden)]
    pub fn apply_tap_list_into(
        &self,
        taps: &[Tap],
        frames: &[&[u8]],
        background: [u8; 3],
        out: &mut [u8],
    ) {
        assert_eq!(taps.len(), self.taps.len(), "one tap per output pixel");
        for t in taps.iter().filter(|t| t.camera != NO_CAMERA) {
            let &(w, h) = self
                .sources
                .get(t.camera as usize)
                .expect("a tap names a camera of the table");
            let (x, y) = (t.index % w, t.index / w);
            assert!(
                x + 1 < w && y + 1 < h,
                "a tap reads outside its camera's image"
            );
        }
        self.check_frames(frames, out);
        for (o, t) in out.chunks_exact_mut(3).zip(taps) {
            self.tap_pixel(frames, &self.luts, t, background, o);
        }
        self.fill_blind(out);
    }

    /// The taps as the blocked table applies them, one per output pixel: the exact taps
    /// in exact blocks, the stepped positions' taps in interpolated ones.
    pub fn blocked_taps(&self) -> Vec<Tap> {
        let (width, height) = (self.width as usize, self.height as usize);
        let none = Tap {
            camera: NO_CAMERA,
            index: 0,
            weights: [0; 4],
        };
        let mut taps = vec![none; width * height];
        let b = &self.blocks;
        for (i, block) in b.blocks.iter().enumerate() {
            let x0 = (i % b.across as usize) * BLOCK as usize;
            let y0 = (i / b.across as usize) * BLOCK as usize;
            let cols = (width - x0).min(BLOCK as usize);
            for j in 0..(height - y0).min(BLOCK as usize) {
                let row = &mut taps[(y0 + j) * width + x0..][..cols];
                match *block {
                    Block::Empty => {}
                    Block::Exact { start, .. } => {
                        row.copy_from_slice(&b.taps[start as usize + j * cols..][..cols])
                    }
                    Block::Smooth { camera, corners } => {
                        let w = self.sources[camera as usize].0;
                        let (start, step) = row_start_step(&corners, j as u32);
                        for (i, t) in row.iter_mut().enumerate() {
                            let ((sx, sy), weights) = fixed_tap(
                                start[0] + step[0] * i as i32,
                                start[1] + step[1] * i as i32,
                            );
                            *t = Tap {
                                camera,
                                index: sy as u32 * w + sx as u32,
                                weights: weights.map(|v| v as u16),
                            };
                        }
                    }
                }
            }
        }
        taps
    }

    /// Which pixels of each camera the table reads (with a non-zero weight): the only
    /// ones mixing compensation needs to correct.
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
