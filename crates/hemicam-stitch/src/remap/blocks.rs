//! The blocked table: 8 × 8 output blocks, interpolated from their corners where that
//! reproduces the exact taps, packed rows of exact taps elsewhere.

use super::*;

/// Side of a block of the blocked table.
pub const BLOCK: u32 = 8;

/// Source positions are 16.16 fixed point in the blocked table.
pub(super) const FRAC: u32 = 16;

/// The largest difference, in source pixels, between a position interpolated from a
/// block's corners and the exact one, for the block to be interpolated.
pub const MAX_INTERPOLATION_ERROR: f64 = 1.0 / 32.0;

/// A pixel's exact source position, where its taps are plain bilinear.
#[derive(Clone, Copy, Debug)]
pub(super) struct Exact {
    pub(super) x: f64,
    pub(super) y: f64,
}

#[derive(Clone, Copy, Debug)]
pub(super) enum Block {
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
pub(super) enum Layout {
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
    pub(super) const ALL: [Layout; 4] = [Layout::Level, Layout::Wide, Layout::Narrow, Layout::Tall];

    /// The largest spans of the top-left taps, in pixels across and rows down.
    pub(super) fn spans(self) -> (i32, i32) {
        match self {
            Layout::Level => (8, 1),
            Layout::Wide => (19, 1),
            Layout::Narrow => (8, 2),
            Layout::Tall => (3, 6),
        }
    }

    /// Bytes per table row, as a shift.
    pub(super) fn shift(self) -> u32 {
        match self {
            Layout::Wide => 6,
            Layout::Level | Layout::Narrow => 5,
            Layout::Tall => 4,
        }
    }

    /// Bytes from the window's first byte to one past the last it loads.
    pub(super) fn end(self, stride: usize) -> usize {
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
// The packed rows feed the x86 SIMD kernels; elsewhere an exact block's pixels go one
// at a time through their taps, and the rows are built but not read.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) struct PackedRow {
    /// Pixel i's (w00, w01, w10, w11) at 4i.
    pub(super) weights: [u16; 32],
    /// Pixel i's top-left sample in the window: 2^shift bytes per row down, 3 per
    /// pixel across.
    pub(super) rel: [u8; 8],
    /// Byte offset of the window's top-left sample in the frame.
    pub(super) base: u32,
    /// The window's layout.
    pub(super) layout: Layout,
    /// The row in its block.
    pub(super) row: u8,
    /// The camera read.
    pub(super) camera: u8,
    /// The pixels of the row it writes (bit i: pixel i), those of its camera.
    pub(super) pixels: u8,
    /// The same as a mask of the row's 24 bytes.
    pub(super) store: u32,
}

impl PackedRow {
    /// The pixels `pixels` (bit i: pixel i) of row `row` of a block, whose taps all read
    /// `camera` (with `width` × `height` pixels), packed if they fit one of the two
    /// windows. The row's other taps get zero weights.
    pub(super) fn pack(
        taps: &[Tap],
        row: u8,
        pixels: u8,
        width: u32,
        height: u32,
    ) -> Option<PackedRow> {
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
pub(super) struct Blocks {
    pub(super) across: u32,
    pub(super) blocks: Vec<Block>,
    pub(super) taps: Vec<Tap>,
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(super) packed: Vec<PackedRow>,
}

/// Source position of pixel (i, j) of a block with `corners`: the corners lerped down
/// the block's left and right sides, then across the row. Integer arithmetic, shared by
/// the build (which checks it) and the per-frame loop (which steps it).
#[inline(always)]
pub(super) fn row_start_step(corners: &[[i32; 2]; 4], j: u32) -> ([i32; 2], [i32; 2]) {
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
    pub(super) fn build(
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
