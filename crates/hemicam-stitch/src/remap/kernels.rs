//! The remap's inner loops: the scalar blend, and the AVX2 and AVX-512 rows of the
//! blocked table (the same integer arithmetic: the same bytes).

use super::*;

/// Bilinear blend of the 2 × 2 RGB8 pixels at byte offset `b` (rows `stride` bytes
/// apart) with weights summing to [`WEIGHT_ONE`], rounded to 8 bits. Two channels share
/// one multiply: red and blue as 16-bit lanes of a u32 (each weighted sum stays under
/// 2¹⁶), green alone.
///
/// # Safety
/// `b + stride + 6 <= src.len()`: the table's build checks that every 2 × 2 block it
/// reads lies inside the camera's image, and `check_frames` that the frame holds it.
#[inline(always)]
pub(super) unsafe fn blend(src: &[u8], b: usize, stride: usize, w: [u32; 4]) -> [u8; 3] {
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
pub(super) fn fixed_tap(px: i32, py: i32) -> ((usize, usize), [u32; 4]) {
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
pub(super) mod simd {
    use super::Layout;
    use std::arch::x86_64::*;

    /// Eight output pixels of a smooth block's row from 16.16 positions `start` +
    /// k·`step`.
    ///
    /// # Safety
    /// AVX2 must be available, `out` hold 24 bytes, and every pixel's 2 × 2 block lie
    /// in `src` with `b + stride + 6 <= src.len()` as for [`super::blend`].
    #[target_feature(enable = "avx2")]
    pub(in crate::remap) unsafe fn smooth_row8(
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
    pub(in crate::remap) unsafe fn packed_rows_vbmi(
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
    pub(in crate::remap) unsafe fn smooth_block_vbmi(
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

/// Writes a blended pixel through a camera's gain table.
#[inline(always)]
pub(super) fn put(o: &mut [u8], lut: &[u8; 256], v: [u8; 3]) {
    o[0] = lut[v[0] as usize];
    o[1] = lut[v[1] as usize];
    o[2] = lut[v[2] as usize];
}
