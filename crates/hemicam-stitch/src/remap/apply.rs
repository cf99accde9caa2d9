//! Applying the table to a frame: the blocked loops, the exact reference, the fills.

use super::*;

impl RemapTable {
    /// What the per-pixel 8-bit paths do after their taps: the cells' last pixels from
    /// their planes ([`EdgePixel`]), then the fills across the gaps (which may read
    /// them). The blocked path does the first band by band ([`Self::edge_pixels`]).
    fn finish(&self, frames: &[&[u8]], out: &mut [u8]) {
        self.edge_pixels(frames, &self.edge, out, 0);
        self.fill_blind(out);
    }

    /// The cells' last pixels `edges` ([`EdgePixel`]) into `out`, which starts at output
    /// pixel `first`.
    fn edge_pixels(&self, frames: &[&[u8]], edges: &[EdgePixel], out: &mut [u8], first: usize) {
        for e in edges {
            let cam = e.camera as usize;
            let src = frames[cam];
            let v = e.value(|q, c| src[3 * q as usize + c] as f32);
            let o = 3 * (e.out as usize - first);
            for c in 0..3 {
                out[o + c] = self.luts[cam][(v[c].clamp(0.0, 255.0) + 0.5) as usize];
            }
        }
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

    /// The plain scalar version, on linear float frames: the test oracle. The cells'
    /// last pixels ([`EdgePixel`]) are fitted on the sRGB encoding of the light (with
    /// the camera's gain), as the 8-bit paths fit the codes.
    pub fn apply_f32(&self, frames: &[&Image<Rgb>]) -> Image<Rgb> {
        self.apply_f32_in(frames, true)
    }

    /// [`RemapTable::apply_f32`] on frames of sRGB codes as floats (0…255), blended as
    /// they are and each camera's gain left out: the oracle of the 8-bit paths' blends.
    #[doc(hidden)]
    pub fn apply_f32_codes(&self, frames: &[&Image<Rgb>]) -> Image<Rgb> {
        self.apply_f32_in(frames, false)
    }

    fn apply_f32_in(&self, frames: &[&Image<Rgb>], linear: bool) -> Image<Rgb> {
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
        for e in &self.edge {
            let src = frames[e.camera as usize];
            let gain = self.gains[e.camera as usize] as f32 / 256.0;
            type Map = fn(f32) -> f32;
            let (encode, decode): (Map, Map) = if linear {
                (
                    |x| 255.0 * hemicam_core::image::srgb_from_linear(x.clamp(0.0, 1.0)),
                    |z| hemicam_core::image::linear_from_srgb(z / 255.0),
                )
            } else {
                (|x| x, |z| z)
            };
            let v = e.value(|q, c| {
                let s = src.data[q as usize][c];
                encode(if linear { s * gain } else { s })
            });
            out.data[e.out as usize] = v.map(|z| decode(z.max(0.0)));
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

    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
    fn apply_blocks(&self, frames: &[&[u8]], background: [u8; 3], out: &mut [u8], kernel: Kernel) {
        self.check_frames(frames, out);
        let width = self.width as usize;
        let (luts, lines, identity) = (&self.luts[..], &self.lines[..], &self.identity[..]);
        let blocks = &self.blocks;
        out.par_chunks_mut(width * 3 * BLOCK as usize)
            .enumerate()
            .for_each(|(band, orows)| {
                let rows = orows.len() / (width * 3);
                let row_blocks = &blocks.blocks
                    [band * blocks.across as usize..(band + 1) * blocks.across as usize];
                for (bx, block) in row_blocks.iter().enumerate() {
                    // The frames are fresh from the decoder, in no cache of this core:
                    // the AVX2 loop asks for a smooth block's source rows a few blocks
                    // ahead (the AVX-512 one, whose loads are whole rows, does not).
                    #[cfg(target_arch = "x86_64")]
                    if kernel == Kernel::Avx2 {
                        if let Some(&Block::Smooth { camera, corners }) = row_blocks.get(bx + AHEAD)
                        {
                            let cam = camera as usize;
                            prefetch_block(frames[cam], self.sources[cam].0 as usize * 3, &corners);
                        }
                    }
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
                        #[cfg_attr(
                            not(target_arch = "x86_64"),
                            allow(unused_variables, unused_mut)
                        )]
                        Block::Exact {
                            start,
                            packed,
                            first,
                        } => {
                            // The pixels of each row left to the scalar loop (all of
                            // them where there is no SIMD kernel for packed rows).
                            let mut left = [((1u32 << cols) - 1) as u8; BLOCK as usize];
                            // The packed rows, one kernel call per camera: AVX-512
                            // stores them masked; AVX2 writes a row's 24 bytes (its own
                            // pixels' new, the others' as they were), so it needs the
                            // block's eight columns.
                            #[cfg(target_arch = "x86_64")]
                            if kernel == Kernel::Avx512
                                || (kernel == Kernel::Avx2 && cols == BLOCK as usize)
                            {
                                let rows = &blocks.packed[first as usize..][..packed as usize];
                                for group in rows.chunk_by(|a, b| a.camera == b.camera) {
                                    let cam = group[0].camera as usize;
                                    for r in group {
                                        left[r.row as usize] &= !r.pixels;
                                    }
                                    let gained = !identity[cam];
                                    let (src, stride) =
                                        (frames[cam], self.sources[cam].0 as usize * 3);
                                    let out = &mut orows[x0 * 3..];
                                    // SAFETY: the kernel is available (`Kernel::available`);
                                    // the build checked each packed row's window to lie in
                                    // its camera's image; orows holds the block's rows from
                                    // x0 (all eight columns of each for AVX2).
                                    unsafe {
                                        if kernel == Kernel::Avx512 {
                                            let lut = gained.then_some(&luts[cam]);
                                            simd::packed_rows_vbmi(
                                                src,
                                                stride,
                                                group,
                                                lut,
                                                out,
                                                width * 3,
                                            )
                                        } else {
                                            let gain = gained.then_some(&lines[cam]);
                                            simd::packed_rows_avx2(
                                                src,
                                                stride,
                                                group,
                                                gain,
                                                out,
                                                width * 3,
                                            )
                                        }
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
                            // The gain table, or none where it is the identity.
                            let gain = (!identity[cam]).then_some(lut);
                            let mut todo = (1u32 << rows) - 1;
                            #[cfg(target_arch = "x86_64")]
                            if kernel == Kernel::Avx512 && cols == BLOCK as usize {
                                // SAFETY: AVX-512 VBMI is present (`Kernel::available`);
                                // orows holds the block's rows from x0.
                                todo = unsafe {
                                    simd::smooth_block_vbmi(
                                        src,
                                        stride,
                                        &corners,
                                        rows,
                                        gain,
                                        &mut orows[x0 * 3..],
                                        width * 3,
                                    )
                                };
                            }
                            // The AVX2 loop: every row, or those the AVX-512 one left.
                            #[cfg(target_arch = "x86_64")]
                            if kernel != Kernel::Scalar && cols == BLOCK as usize && todo != 0 {
                                // SAFETY: AVX2 is present (`Kernel::available`: both
                                // SIMD kernels need it); the build checked every 2 × 2
                                // block the block reads to lie in the image; orows holds
                                // the block's rows from x0.
                                unsafe {
                                    simd::smooth_block_avx2(
                                        src,
                                        stride,
                                        &corners,
                                        todo,
                                        gain.map(|_| &lines[cam]),
                                        &mut orows[x0 * 3..],
                                        width * 3,
                                    )
                                };
                                todo = 0;
                            }
                            while todo != 0 {
                                let j = todo.trailing_zeros() as usize;
                                todo &= todo - 1;
                                let o = &mut orows[row(j)];
                                let (start, step) = row_start_step(&corners, j as u32);
                                if cols == BLOCK as usize {
                                    // SAFETY: the build checked every 2 × 2 block of a
                                    // smooth block to lie in the image; stride ≥ 3.
                                    unsafe {
                                        smooth_row_portable(src, stride, start, step, gain, o)
                                    };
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
                // The band's last pixels of cells, while the source rows its blocks
                // read are still in this core's cache.
                let first = band * width * BLOCK as usize;
                let edges = &self.edge;
                let (a, b) = (
                    edges.partition_point(|e| (e.out as usize) < first),
                    edges.partition_point(|e| (e.out as usize) < first + rows * width),
                );
                self.edge_pixels(frames, &edges[a..b], orows, first);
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
        self.finish(frames, out);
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
        self.finish(frames, out);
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
}

/// Blocks ahead whose source rows the AVX2 loop asks the cache for.
#[cfg(target_arch = "x86_64")]
const AHEAD: usize = 2;

/// Asks the cache for the source rows a smooth block reads (a hint: nothing is read).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn prefetch_block(src: &[u8], stride: usize, corners: &[[i32; 2]; 4]) {
    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
    let (xs, ys) = (corners.map(|c| c[0] >> FRAC), corners.map(|c| c[1] >> FRAC));
    let span = |v: [i32; 4]| {
        let (lo, hi) = v
            .iter()
            .fold((i32::MAX, i32::MIN), |(l, h), &x| (l.min(x), h.max(x)));
        (lo.max(0) as usize, hi.max(0) as usize)
    };
    let ((x0, x1), (y0, y1)) = (span(xs), span(ys));
    for y in y0..=y1 + 1 {
        let row = y * stride;
        let (mut b, end) = (row + 3 * x0, (row + 3 * x1 + 6).min(src.len()));
        while b < end {
            // SAFETY: a prefetch is a hint; the address lies inside `src`.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(src.as_ptr().add(b).cast()) };
            b += 64;
        }
    }
}
