//! Shrinking the panorama to the stream's width.
//!
//! Written here rather than taken from a resampling crate: it is a fixed separable
//! triangle filter in 16-bit fixed point on interleaved RGB8, with the rows split over
//! the rayon pool, which is all the live stream needs (one size, every frame).

/// Separable resampling of RGB8 with a triangle filter as wide as the reduction (an
/// area-like average, no aliasing of the stripes), fixed-point weights summing to 4096.
pub struct Resizer {
    src: (usize, usize),
    dst: (usize, usize),
    xs: FlatTaps,
    ys: FlatTaps,
}

fn filter_taps(src: usize, dst: usize, one: i32) -> Vec<(usize, Vec<i32>)> {
    let scale = src as f64 / dst as f64;
    let support = scale.max(1.0);
    (0..dst)
        .map(|i| {
            let centre = (i as f64 + 0.5) * scale - 0.5;
            let lo = (centre - support).ceil().max(0.0) as usize;
            let hi = ((centre + support).floor().max(0.0) as usize).min(src - 1);
            let w: Vec<f64> = (lo..=hi)
                .map(|j| (1.0 - (j as f64 - centre).abs() / support).max(0.0))
                .collect();
            let sum: f64 = w.iter().sum();
            let mut q: Vec<i32> = w
                .iter()
                .map(|v| (v / sum * one as f64).round() as i32)
                .collect();
            // Exactly `one`, so flat areas stay flat.
            let err = one - q.iter().sum::<i32>();
            let big = (0..q.len()).max_by_key(|&k| q[k]).unwrap_or(0);
            q[big] += err;
            (lo, q)
        })
        .collect()
}

/// Taps of one axis laid out flat: `taps` weights per output position starting at
/// `lo[i]` (shifted left near the end so that every tap lies inside the source).
struct FlatTaps {
    taps: usize,
    lo: Vec<usize>,
    w: Vec<u32>,
}

fn flat_taps(src: usize, dst: usize, one: i32) -> FlatTaps {
    let list = filter_taps(src, dst, one);
    let taps = list.iter().map(|t| t.1.len()).max().unwrap_or(1).min(src);
    let mut lo = Vec::with_capacity(dst);
    let mut w = vec![0u32; dst * taps];
    for (i, (l, ws)) in list.iter().enumerate() {
        let start = (*l).min(src - taps);
        lo.push(start);
        for (k, &v) in ws.iter().enumerate() {
            w[i * taps + (l - start) + k] = v as u32;
        }
    }
    FlatTaps { taps, lo, w }
}

/// One output row from one vertically resampled row, `T` taps per pixel.
#[inline(always)]
fn horizontal<const T: usize>(xs: &FlatTaps, mid: &[u16], row: &mut [u8]) {
    let (lo, w) = (&xs.lo[..row.len() / 3], &xs.w[..row.len() / 3 * T]);
    for ((o, &l), w) in row.chunks_exact_mut(3).zip(lo).zip(w.chunks_exact(T)) {
        let px = &mid[l * 3..l * 3 + 3 * T];
        let (mut r, mut g, mut b) = (1u32 << 15, 1u32 << 15, 1u32 << 15);
        for t in 0..T {
            r += px[3 * t] as u32 * w[t];
            g += px[3 * t + 1] as u32 * w[t];
            b += px[3 * t + 2] as u32 * w[t];
        }
        o[0] = (r >> 16).min(255) as u8;
        o[1] = (g >> 16).min(255) as u8;
        o[2] = (b >> 16).min(255) as u8;
    }
}

fn horizontal_any(xs: &FlatTaps, mid: &[u16], row: &mut [u8]) {
    let taps = xs.taps;
    for (x, o) in row.chunks_exact_mut(3).enumerate() {
        let base = xs.lo[x] * 3;
        let w = &xs.w[x * taps..(x + 1) * taps];
        let (mut r, mut g, mut b) = (1u32 << 15, 1u32 << 15, 1u32 << 15);
        for (t, &wk) in w.iter().enumerate() {
            let p = base + t * 3;
            r += mid[p] as u32 * wk;
            g += mid[p + 1] as u32 * wk;
            b += mid[p + 2] as u32 * wk;
        }
        o[0] = (r >> 16).min(255) as u8;
        o[1] = (g >> 16).min(255) as u8;
        o[2] = (b >> 16).min(255) as u8;
    }
}

impl Resizer {
    /// A resizer from `src` to `dst` pixels (width, height).
    pub fn new(src: (u32, u32), dst: (u32, u32)) -> Self {
        let (sw, sh, dw, dh) = (
            src.0 as usize,
            src.1 as usize,
            dst.0 as usize,
            dst.1 as usize,
        );
        Resizer {
            src: (sw, sh),
            dst: (dw, dh),
            xs: flat_taps(sw, dw, 256),
            ys: flat_taps(sh, dh, 256),
        }
    }

    /// Resamples `src` (interleaved RGB8 of the source size) into `out`: vertically
    /// into one row of 16-bit values, then horizontally, eight output rows per task.
    pub fn resize(&self, src: &[u8], out: &mut Vec<u8>) {
        use rayon::prelude::*;
        let (sw, _) = self.src;
        let (dw, dh) = self.dst;
        let (srow, drow) = (sw * 3, dw * 3);
        out.resize(drow * dh, 0);
        let (xs, ys) = (&self.xs, &self.ys);
        out.par_chunks_mut(drow * 8)
            .enumerate()
            .for_each(|(band, rows)| {
                // Vertical weights sum to 256: 8-bit values accumulate exactly in u16
                // lanes (at most 255 × 256).
                let mut mid = vec![0u16; srow];
                for (j, row) in rows.chunks_mut(drow).enumerate() {
                    let y = band * 8 + j;
                    mid.fill(0);
                    for t in 0..ys.taps {
                        let wk = ys.w[y * ys.taps + t] as u16;
                        if wk == 0 {
                            continue;
                        }
                        let r = ys.lo[y] + t;
                        for (m, &v) in mid.iter_mut().zip(&src[r * srow..(r + 1) * srow]) {
                            *m = m.wrapping_add(v as u16 * wk);
                        }
                    }
                    match xs.taps {
                        1 => horizontal::<1>(xs, &mid, row),
                        2 => horizontal::<2>(xs, &mid, row),
                        3 => horizontal::<3>(xs, &mid, row),
                        4 => horizontal::<4>(xs, &mid, row),
                        5 => horizontal::<5>(xs, &mid, row),
                        _ => horizontal_any(xs, &mid, row),
                    }
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resizer_keeps_flat_areas_and_averages_stripes() {
        let (sw, sh, dw, dh) = (3396u32, 661u32, 2048u32, 399u32);
        let mut src = vec![0u8; (sw * sh * 3) as usize];
        // Left half flat grey 77; right half one-pixel black/white columns.
        for y in 0..sh as usize {
            for x in 0..sw as usize {
                let v = if x < sw as usize / 2 {
                    77
                } else if x % 2 == 0 {
                    0
                } else {
                    255
                };
                src[(y * sw as usize + x) * 3..][..3].fill(v);
            }
        }
        let r = Resizer::new((sw, sh), (dw, dh));
        let mut out = Vec::new();
        r.resize(&src, &mut out);
        assert_eq!(out.len(), (dw * dh * 3) as usize);
        for y in [0usize, 200, 398] {
            for x in [0usize, 500, 1000] {
                assert_eq!(out[(y * dw as usize + x) * 3], 77, "flat at ({x}, {y})");
            }
            // The stripes average to mid grey: no aliasing into bars of 0 or 255.
            for x in 1100..2040 {
                let v = out[(y * dw as usize + x) * 3];
                assert!((100..=155).contains(&v), "stripes at ({x}, {y}): {v}");
            }
        }
    }
}
