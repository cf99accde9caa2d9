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

/// The rows of smooth blocks and the packed rows of exact ones, eight pixels at once:
/// with AVX2 (8-byte loads of each pixel's 2 × 2 block, byte shuffles and `vpmaddwd`,
/// no gathers) or AVX-512 VBMI (byte permutes of the source rows under a row's span).
/// The same integer arithmetic as [`fixed_tap`], [`blend`] and [`put`], so the same
/// bytes (the blocked table's test compares every kernel with the taps bit for bit).
#[cfg(target_arch = "x86_64")]
pub(super) mod simd {
    use super::{GainLines, Layout};
    use std::arch::x86_64::*;

    /// Per-lane constants of [`blend8`]. A row's 24 values (channel v % 3 of pixel
    /// v / 3) are blended in three registers of eight 32-bit lanes, `8r..8r + 8` in
    /// register r; each 128-bit half holds four values, of at most two pixels, and is
    /// loaded with those two pixels' eight source bytes from the top and the bottom
    /// row of their 2 × 2 blocks (the bottom ones from two bytes earlier).
    struct Avx2Lanes {
        /// The `vpshufb` that spreads a half's top bytes into (left, right) 16-bit
        /// pairs, one pair per 32-bit lane, for `vpmaddwd`.
        top: [[u8; 32]; 3],
        /// The same for the bottom bytes.
        bottom: [[u8; 32]; 3],
        /// The pixel of each value, to spread the pixels' weights with `vpermd`.
        pixel: [[u32; 8]; 3],
    }

    static AVX2_LANES: Avx2Lanes = {
        let mut l = Avx2Lanes {
            top: [[0; 32]; 3],
            bottom: [[0; 32]; 3],
            pixel: [[0; 8]; 3],
        };
        let mut r = 0;
        while r < 3 {
            let mut half = 0;
            while half < 2 {
                let first = (8 * r + 4 * half) / 3;
                let mut i = 0;
                while i < 4 {
                    let v = 8 * r + 4 * half + i;
                    let (p, c) = (v / 3, v % 3);
                    // Which of the half's two pixels (8 bytes each), then the channel.
                    let at = (8 * (p - first) + c) as u8;
                    let b = 16 * half + 4 * i;
                    l.top[r][b] = at;
                    l.top[r][b + 1] = 0x80;
                    l.top[r][b + 2] = at + 3;
                    l.top[r][b + 3] = 0x80;
                    l.bottom[r][b] = at + 2;
                    l.bottom[r][b + 1] = 0x80;
                    l.bottom[r][b + 2] = at + 5;
                    l.bottom[r][b + 3] = 0x80;
                    l.pixel[r][4 * half + i] = p as u32;
                    i += 1;
                }
                half += 1;
            }
            r += 1;
        }
        l
    };

    /// Register `r` of [`blend8`]'s three: its eight values blended, from the pixels at
    /// byte offsets `o` (two per half).
    ///
    /// # Safety
    /// AVX2; each `o[k] + stride + 6 <= ` the frame's length, the frame at `p`.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn blend_values(
        p: *const u8,
        stride: usize,
        o: [usize; 4],
        top: __m256i,
        bottom: __m256i,
        lanes: &Avx2Lanes,
        r: usize,
    ) -> __m256i {
        // SAFETY: the caller's contract.
        unsafe {
            let t = _mm256_setr_m128i(load_pair(p, o[0], o[1]), load_pair(p, o[2], o[3]));
            let u = _mm256_setr_m128i(
                load_pair(p, o[0] + stride - 2, o[1] + stride - 2),
                load_pair(p, o[2] + stride - 2, o[3] + stride - 2),
            );
            let t = _mm256_shuffle_epi8(t, _mm256_loadu_si256(lanes.top[r].as_ptr().cast()));
            let u = _mm256_shuffle_epi8(u, _mm256_loadu_si256(lanes.bottom[r].as_ptr().cast()));
            let pixel = _mm256_loadu_si256(lanes.pixel[r].as_ptr().cast());
            let sum = _mm256_add_epi32(
                _mm256_madd_epi16(t, _mm256_permutevar8x32_epi32(top, pixel)),
                _mm256_madd_epi16(u, _mm256_permutevar8x32_epi32(bottom, pixel)),
            );
            _mm256_srli_epi32::<8>(_mm256_add_epi32(sum, _mm256_set1_epi32(128)))
        }
    }

    /// Eight bytes at `p + a` and eight at `p + b`, as one register.
    ///
    /// # Safety
    /// SSE2; both ranges readable.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn load_pair(p: *const u8, a: usize, b: usize) -> __m128i {
        // SAFETY: the caller's contract.
        unsafe {
            let lo = _mm_loadl_epi64(p.add(a).cast());
            _mm_castpd_si128(_mm_loadh_pd(_mm_castsi128_pd(lo), p.add(b).cast()))
        }
    }

    /// Eight output pixels blended from their 2 × 2 blocks without gathers: pixel i's
    /// top-left sample at byte `offs[i]` of `src`, its weights (w00, w01) as the two
    /// 16-bit halves of lane i of `top` and (w10, w11) of `bottom` — the same integer
    /// arithmetic as [`super::blend`] (each weighted sum is the same integer, rounded
    /// the same way), then through the camera's `gain` where there is one. Returns the
    /// 24 bytes in the low 24 bytes, for [`store24`].
    ///
    /// Each pixel's six top bytes (its sample and the one to the right) and six bottom
    /// ones are read with two 8-byte loads, the bottom one ending where the block's
    /// last byte does, so no load passes `offs[i] + stride + 6`.
    ///
    /// # Safety
    /// AVX2; `stride >= 2`; for every i, `offs[i] >= 0` and
    /// `offs[i] + stride + 6 <= src.len()`.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn blend8(
        src: &[u8],
        stride: usize,
        offs: &[i32; 8],
        top: __m256i,
        bottom: __m256i,
        gain: Option<&GainLines>,
    ) -> __m256i {
        debug_assert!(offs
            .iter()
            .all(|&o| o >= 0 && o as usize + stride + 6 <= src.len()));
        let p = src.as_ptr();
        let o = offs.map(|o| o as usize);
        let lanes = &AVX2_LANES;
        // SAFETY: offs[i] + 8 <= offs[i] + stride + 6 and offs[i] + stride − 2 + 8 =
        // offs[i] + stride + 6 lie in `src` (the caller's contract); the constants
        // are 32-byte arrays.
        let values = unsafe {
            [
                blend_values(p, stride, [o[0], o[1], o[1], o[2]], top, bottom, lanes, 0),
                blend_values(p, stride, [o[2], o[3], o[4], o[5]], top, bottom, lanes, 1),
                blend_values(p, stride, [o[5], o[6], o[6], o[7]], top, bottom, lanes, 2),
            ]
        };
        let values = match gain {
            Some(g) => values.map(|v| gain_lines8(v, g)),
            None => values,
        };
        // To bytes (clamped to 0..=255): each half's four values of the three
        // registers, then in order.
        let words = _mm256_packus_epi32(values[0], values[1]);
        let last = _mm256_packus_epi32(values[2], values[2]);
        let bytes = _mm256_packus_epi16(words, last);
        _mm256_permutevar8x32_epi32(bytes, _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7))
    }

    /// Stores the low 24 bytes of `v` at `out`.
    ///
    /// # Safety
    /// AVX2; `out` holds 24 bytes.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn store24(out: *mut u8, v: __m256i) {
        // SAFETY: the caller's contract.
        unsafe {
            _mm_storeu_si128(out.cast(), _mm256_castsi256_si128(v));
            _mm_storel_epi64(out.add(16).cast(), _mm256_extracti128_si256::<1>(v));
        }
    }

    /// The codes `v` (eight 32-bit lanes, each at most 255) through the camera's gain
    /// ([`GainLines::value`], before its clamp, which the packing to bytes does).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn gain_lines8(v: __m256i, g: &GainLines) -> __m256i {
        let p = _mm256_add_epi32(
            _mm256_mullo_epi32(v, _mm256_set1_epi32(g.slope)),
            _mm256_set1_epi32(g.offset),
        );
        let t = _mm256_mullo_epi32(v, _mm256_set1_epi32(g.toe));
        let q = if g.lower {
            _mm256_min_epi32(p, t)
        } else {
            _mm256_max_epi32(p, t)
        };
        _mm256_srai_epi32::<12>(_mm256_add_epi32(q, _mm256_set1_epi32(2048)))
    }

    /// The offsets and weights [`blend8`] takes for the eight pixels at 16.16
    /// positions `start` + k·`step`, as [`super::fixed_tap`] makes them.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn taps8(start: [i32; 2], step: [i32; 2], stride: usize) -> (__m256i, __m256i, __m256i) {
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
        let top = _mm256_or_si256(w00, _mm256_slli_epi32::<16>(w01));
        let bottom = _mm256_or_si256(w10, _mm256_slli_epi32::<16>(w11));
        let sx = _mm256_srai_epi32::<16>(px);
        let sy = _mm256_srai_epi32::<16>(py);
        let offs = _mm256_add_epi32(
            _mm256_mullo_epi32(sy, _mm256_set1_epi32(stride as i32)),
            _mm256_mullo_epi32(sx, _mm256_set1_epi32(3)),
        );
        (offs, top, bottom)
    }

    /// The rows `todo` (bit j: row j) of a smooth block (row j's source positions from
    /// [`super::row_start_step`]), eight pixels each through [`blend8`]. Every row's
    /// offsets and weights are worked out first, so that each row's loads wait on
    /// nothing but its own: a row's blend is a long chain of latencies (loads,
    /// shuffles, multiplies, the gain), and the core then overlaps the rows'
    /// chains instead of running them one after another. Row j goes to
    /// `out[j * row_bytes..][..24]`.
    ///
    /// # Safety
    /// AVX2; every pixel's 2 × 2 block lies in `src` with `b + stride + 6 <=
    /// src.len()` as for [`super::blend`] (the build checked it); `todo < 256`, and
    /// `out` holds the 24 bytes of each row in `todo`.
    #[target_feature(enable = "avx2")]
    pub(in crate::remap) unsafe fn smooth_block_avx2(
        src: &[u8],
        stride: usize,
        corners: &[[i32; 2]; 4],
        todo: u32,
        gain: Option<&GainLines>,
        out: &mut [u8],
        row_bytes: usize,
    ) {
        debug_assert!(
            todo < 256 && out.len() >= (31 - todo.leading_zeros() as usize) * row_bytes + 24
        );
        let mut offs = [[0i32; 8]; 8];
        let mut top = [_mm256_setzero_si256(); 8];
        let mut bottom = [_mm256_setzero_si256(); 8];
        let rows = || (0..8).filter(move |j| todo & (1 << j) != 0);
        for j in rows() {
            let (start, step) = super::row_start_step(corners, j as u32);
            let (o, t, b) = taps8(start, step, stride);
            // SAFETY: a 32-byte store into a 32-byte array.
            unsafe { _mm256_storeu_si256(offs[j].as_mut_ptr().cast(), o) };
            (top[j], bottom[j]) = (t, b);
        }
        let out = out.as_mut_ptr();
        for j in rows() {
            // SAFETY: the caller's contract (blend8's, and out holds row j).
            unsafe {
                let v = blend8(src, stride, &offs[j], top[j], bottom[j], gain);
                store24(out.add(j * row_bytes), v);
            }
        }
    }

    /// Packed rows of exact blocks, all of one camera (see [`super::PackedRow`]), with
    /// [`blend8`]: each pixel's offset and weights read from the row. Only the row's
    /// own pixels are written (the others keep their bytes). Row j of the block goes to
    /// `out[j * row_bytes..]`, three bytes each.
    ///
    /// # Safety
    /// AVX2; every row's window lies in `src` (the build checked them against the
    /// camera's image size) and `out` holds each row's eight pixels.
    #[target_feature(enable = "avx2")]
    pub(in crate::remap) unsafe fn packed_rows_avx2(
        src: &[u8],
        stride: usize,
        rows: &[super::PackedRow],
        gain: Option<&GainLines>,
        out: &mut [u8],
        row_bytes: usize,
    ) {
        // Byte k of a row's 24 takes bit k of its store mask.
        let spread = _mm256_setr_epi8(
            0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, //
            2, 2, 2, 2, 2, 2, 2, 2, 3, 3, 3, 3, 3, 3, 3, 3,
        );
        let bits = _mm256_set1_epi64x(0x8040_2010_0804_0201u64 as i64);
        for r in rows {
            let j = r.row as usize;
            let down = 1u32 << r.layout.shift();
            let mut offs = [0i32; 8];
            let (mut top, mut bottom) = ([0u32; 8], [0u32; 8]);
            for i in 0..8 {
                let rel = r.rel[i] as u32;
                offs[i] = (r.base + (rel >> r.layout.shift()) * stride as u32 + (rel & (down - 1)))
                    as i32;
                let w = &r.weights[4 * i..4 * i + 4];
                top[i] = w[0] as u32 | (w[1] as u32) << 16;
                bottom[i] = w[2] as u32 | (w[3] as u32) << 16;
            }
            debug_assert!(j * row_bytes + 24 <= out.len());
            // SAFETY: 32-byte loads of 32-byte arrays; the window (and so every pixel's
            // 2 × 2 block, pixels off the row reading the window's first) lies in
            // `src`; out holds the row's 24 bytes (the caller's contract).
            unsafe {
                let v = blend8(
                    src,
                    stride,
                    &offs,
                    _mm256_loadu_si256(top.as_ptr().cast()),
                    _mm256_loadu_si256(bottom.as_ptr().cast()),
                    gain,
                );
                let o = out.as_mut_ptr().add(j * row_bytes);
                let old = _mm256_inserti128_si256::<1>(
                    _mm256_castsi128_si256(_mm_loadu_si128(o.cast())),
                    _mm_loadl_epi64(o.add(16).cast()),
                );
                let mask = _mm256_shuffle_epi8(_mm256_set1_epi32(r.store as i32), spread);
                let mask = _mm256_cmpeq_epi8(_mm256_and_si256(mask, bits), bits);
                store24(o, _mm256_blendv_epi8(old, v, mask));
            }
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

/// Eight pixels of a smooth block's row, written for the compiler's vectoriser: the
/// portable kernel (SSE2 on any x86-64, NEON on ARM), with no `std::arch`.
///
/// Each pixel's 2 × 2 block is read as two 8-byte words (the top row's six bytes from
/// the block's corner, the bottom row's from two bytes earlier so that the word ends
/// at the block's last byte, as [`blend`]'s reads do), spread into 16-bit planes of
/// eight lanes, one plane per channel and corner, and blended lane by lane. Every
/// weighted sum stays under 2¹⁶ (the weights sum to [`WEIGHT_ONE`]), so the planes are
/// `u16` and one SSE2 or NEON register holds a whole plane. The arithmetic is
/// [`fixed_tap`] and [`blend`]'s, so the bytes are theirs.
///
/// # Safety
/// Every pixel's 2 × 2 block along the row (`start + i·step`, i < 8, 16.16 fixed
/// point) lies in the image: `b + stride + 6 <= src.len()` at each block's byte offset
/// `b`, as the table's build checks for a smooth block's every pixel; and `stride ≥ 2`.
#[inline(always)]
pub(super) unsafe fn smooth_row_portable(
    src: &[u8],
    stride: usize,
    start: [i32; 2],
    step: [i32; 2],
    lut: Option<&[u8; 256]>,
    out: &mut [u8],
) {
    const N: usize = BLOCK as usize;
    let (mut top, mut bottom) = ([0u64; N], [0u64; N]);
    let (mut fx, mut fy) = ([0u16; N], [0u16; N]);
    for i in 0..N {
        let (px, py) = (start[0] + step[0] * i as i32, start[1] + step[1] * i as i32);
        fx[i] = ((px >> (FRAC - 8)) & 255) as u16;
        fy[i] = ((py >> (FRAC - 8)) & 255) as u16;
        let b = (py >> FRAC) as usize * stride + (px >> FRAC) as usize * 3;
        debug_assert!(b + stride + 6 <= src.len());
        // SAFETY: b + 8 ≤ b + stride + 6 (stride ≥ 2) and b + stride + 6 ≤ src.len()
        // (the caller's contract), so both 8-byte reads lie in `src`.
        unsafe {
            let p = src.as_ptr().add(b);
            top[i] = u64::from_le_bytes(p.cast::<[u8; 8]>().read_unaligned());
            bottom[i] =
                u64::from_le_bytes(p.add(stride - 2).cast::<[u8; 8]>().read_unaligned()) >> 16;
        }
    }
    // The weights of `fixed_tap`, in 16 bits (fx·fy + 128 < 2¹⁶).
    let mut w = [[0u16; N]; 4];
    for i in 0..N {
        let w11 = (fx[i] * fy[i] + 128) >> 8;
        w[0][i] = 256 + w11 - fx[i] - fy[i];
        w[1][i] = fx[i] - w11;
        w[2][i] = fy[i] - w11;
        w[3][i] = w11;
    }
    // Channel c of the four corners: top left and right, bottom left and right.
    let mut v = [[0u8; N]; 3];
    for (c, v) in v.iter_mut().enumerate() {
        let plane = |words: &[u64; N], shift: usize| -> [u16; N] {
            std::array::from_fn(|i| ((words[i] >> shift) & 255) as u16)
        };
        let corners = [
            plane(&top, 8 * c),
            plane(&top, 8 * (c + 3)),
            plane(&bottom, 8 * c),
            plane(&bottom, 8 * (c + 3)),
        ];
        for i in 0..N {
            let sum = corners[0][i] * w[0][i]
                + corners[1][i] * w[1][i]
                + corners[2][i] * w[2][i]
                + corners[3][i] * w[3][i];
            v[i] = ((sum + 128) >> 8) as u8;
        }
    }
    let out = &mut out[..3 * N];
    match lut {
        Some(lut) => {
            for i in 0..N {
                for c in 0..3 {
                    out[3 * i + c] = lut[v[c][i] as usize];
                }
            }
        }
        None => {
            for i in 0..N {
                for c in 0..3 {
                    out[3 * i + c] = v[c][i];
                }
            }
        }
    }
}
