//! Shrinking the panorama to the stream's width, with `fast_image_resize` (a
//! convolution whose bilinear kernel widens with the reduction: an area-like average,
//! no aliasing of fine stripes), on the rayon pool.

use fast_image_resize as fir;

/// Resamples interleaved RGB8 frames of one size to another.
pub struct Resizer {
    src: (u32, u32),
    dst: (u32, u32),
    inner: fir::Resizer,
    options: fir::ResizeOptions,
}

impl Resizer {
    /// A resizer from `src` to `dst` pixels (width, height).
    pub fn new(src: (u32, u32), dst: (u32, u32)) -> Self {
        Resizer {
            src,
            dst,
            inner: fir::Resizer::new(),
            options: fir::ResizeOptions::new()
                .resize_alg(fir::ResizeAlg::Convolution(fir::FilterType::Bilinear)),
        }
    }

    /// Resamples `src` (interleaved RGB8 of the source size) into `out`.
    ///
    /// # Panics
    /// If `src` is not of the source size.
    pub fn resize(&mut self, src: &[u8], out: &mut Vec<u8>) {
        let ((sw, sh), (dw, dh)) = (self.src, self.dst);
        out.resize((dw * dh * 3) as usize, 0);
        let from = fir::images::ImageRef::new(sw, sh, src, fir::PixelType::U8x3)
            .expect("a frame of the source size");
        let mut to = fir::images::Image::from_slice_u8(dw, dh, out, fir::PixelType::U8x3)
            .expect("a buffer of the stream size");
        self.inner
            .resize(&from, &mut to, &self.options)
            .expect("RGB8 to RGB8");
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
        let mut r = Resizer::new((sw, sh), (dw, dh));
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
