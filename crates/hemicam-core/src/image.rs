//! In-memory images and the colour and panorama conventions shared by the simulator,
//! calibration and stitching.
//!
//! Pixels are stored row-major from the top-left; linear radiance in `f32`, display
//! values in `u8` sRGB.

use nalgebra::Vector3;

/// A row-major image of `T` pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width × height` pixels, row by row from the top.
    pub data: Vec<T>,
}

/// Linear RGB radiance.
pub type Rgb = [f32; 3];

impl<T: Clone> Image<T> {
    /// An image filled with one value.
    pub fn filled(width: u32, height: u32, value: T) -> Self {
        Image {
            width,
            height,
            data: vec![value; width as usize * height as usize],
        }
    }
}

impl<T: Copy> Image<T> {
    /// The pixel at (x, y).
    #[inline]
    pub fn get(&self, x: u32, y: u32) -> T {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Sets the pixel at (x, y).
    #[inline]
    pub fn set(&mut self, x: u32, y: u32, v: T) {
        let w = self.width as usize;
        self.data[y as usize * w + x as usize] = v;
    }

    /// Applies `f` to every pixel.
    pub fn map<U>(&self, f: impl Fn(T) -> U) -> Image<U> {
        Image {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&p| f(p)).collect(),
        }
    }
}

/// The pixel-by-pixel mean of still frames of one size (`None` for no frames), as a
/// camera averages several frames of a still scene to divide its noise's variance by
/// their number: summed in order, then divided by the count.
///
/// # Panics
/// If the frames differ in size.
pub fn mean_image(frames: impl IntoIterator<Item = Image<f32>>) -> Option<Image<f32>> {
    let mut frames = frames.into_iter();
    let mut sum = frames.next()?;
    let mut n = 1usize;
    for f in frames {
        assert_eq!(
            (f.width, f.height),
            (sum.width, sum.height),
            "frames of one size"
        );
        for (s, v) in sum.data.iter_mut().zip(&f.data) {
            *s += v;
        }
        n += 1;
    }
    let n = n as f32;
    sum.data.iter_mut().for_each(|v| *v /= n);
    Some(sum)
}

/// Rec. 709 luminance of linear RGB.
#[inline]
pub fn luma(c: Rgb) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

impl Image<Rgb> {
    /// The image as interleaved 8-bit sRGB bytes (clamped to 0…1 first), the layout of
    /// the stitcher's frames and of PNG encoders.
    pub fn srgb8_interleaved(&self) -> Vec<u8> {
        self.data
            .iter()
            .flat_map(|c| c.map(srgb8_from_linear))
            .collect()
    }

    /// Luminance as 8-bit sRGB: what a monochrome camera would record.
    pub fn gray8(&self) -> Image<u8> {
        self.map(|c| srgb8_from_linear(luma(c)))
    }

    /// Bilinear sample at continuous pixel coordinates (pixel centres at integers),
    /// clamped at the borders, with the x coordinate wrapping when `wrap_x`.
    pub fn sample_bilinear(&self, x: f64, y: f64, wrap_x: bool) -> Rgb {
        let (w, h) = (self.width as i64, self.height as i64);
        let x0f = x.floor();
        let y0f = y.floor();
        let fx = (x - x0f) as f32;
        let fy = (y - y0f) as f32;
        let (x0, y0) = (x0f as i64, y0f as i64);
        let cx = |x: i64| {
            if wrap_x {
                x.rem_euclid(w)
            } else {
                x.clamp(0, w - 1)
            }
        };
        let cy = |y: i64| y.clamp(0, h - 1);
        let at = |x: i64, y: i64| self.data[(cy(y) * w + cx(x)) as usize];
        let (a, b, c, d) = (
            at(x0, y0),
            at(x0 + 1, y0),
            at(x0, y0 + 1),
            at(x0 + 1, y0 + 1),
        );
        let mut out = [0.0; 3];
        for i in 0..3 {
            let top = a[i] + (b[i] - a[i]) * fx;
            let bottom = c[i] + (d[i] - c[i]) * fx;
            out[i] = top + (bottom - top) * fy;
        }
        out
    }
}

/// sRGB encoding of a linear value in 0…1.
#[inline]
pub fn srgb_from_linear(v: f32) -> f32 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// Linear value of an sRGB-encoded value in 0…1.
#[inline]
pub fn linear_from_srgb(v: f32) -> f32 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// 8-bit sRGB of linear radiance (clamped to 0…1).
#[inline]
pub fn srgb8_from_linear(v: f32) -> u8 {
    (srgb_from_linear(v) * 255.0 + 0.5) as u8
}

/// A lookup table from 8-bit sRGB to linear.
pub fn linear_from_srgb8_table() -> [f32; 256] {
    let mut t = [0.0; 256];
    for (i, v) in t.iter_mut().enumerate() {
        *v = linear_from_srgb(i as f32 / 255.0);
    }
    t
}

/// The equirectangular panorama convention of hemicam (and of the environment maps in
/// `data/hdri`, whose zenith is +Z): row 0 is the zenith, the last row the nadir;
/// column u looks at azimuth 2π·(u + ½)/W measured from +X toward +Y… mirrored so that
/// the panorama reads left to right as seen from inside, like every 360° viewer:
/// azimuth = π − 2π·(u + ½)/W, so the centre column looks along −X… see
/// [`equirect::equirect_dir`] for the exact formula.
pub mod equirect {
    use super::*;
    use std::f64::consts::{PI, TAU};

    /// Unit direction of a continuous equirectangular position (pixel centres at
    /// integers plus ½ of the pixel grid, i.e. pixel (i, j) has centre (i + ½, j + ½)
    /// in the `u, v` passed here divided by the width and height).
    #[inline]
    pub fn dir_from_uv(u: f64, v: f64) -> Vector3<f64> {
        dir_from_trig(azimuth_trig(u), elevation_trig(v))
    }

    /// (cos, sin) of the azimuth of column position `u` (0…1 over the width): the
    /// part of [`dir_from_uv`] that depends on `u` only, for callers that sweep a
    /// grid and keep it per column.
    #[inline]
    pub fn azimuth_trig(u: f64) -> (f64, f64) {
        let az = PI - TAU * u;
        (az.cos(), az.sin())
    }

    /// (cos, sin) of the elevation of row position `v` (0…1 over the height).
    #[inline]
    pub fn elevation_trig(v: f64) -> (f64, f64) {
        let el = 0.5 * PI - PI * v;
        (el.cos(), el.sin())
    }

    /// The direction of [`azimuth_trig`] and [`elevation_trig`]: the same bits as
    /// [`dir_from_uv`] of their `u` and `v`.
    #[inline]
    pub fn dir_from_trig(az: (f64, f64), el: (f64, f64)) -> Vector3<f64> {
        Vector3::new(el.0 * az.0, el.0 * az.1, el.1)
    }

    /// The inverse of [`dir_from_uv`]: (u, v) in 0…1 of a direction.
    #[inline]
    pub fn uv_from_dir(d: &Vector3<f64>) -> (f64, f64) {
        let az = d.y.atan2(d.x);
        let el = (d.z / d.norm()).clamp(-1.0, 1.0).asin();
        let u = ((PI - az) / TAU).rem_euclid(1.0);
        let v = (0.5 * PI - el) / PI;
        (u, v)
    }

    /// Direction of pixel (x, y) of a W × H panorama, at the pixel's centre.
    #[inline]
    pub fn equirect_dir(x: f64, y: f64, width: u32, height: u32) -> Vector3<f64> {
        dir_from_uv((x + 0.5) / width as f64, (y + 0.5) / height as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::equirect::*;
    use super::*;

    #[test]
    fn equirect_round_trip() {
        for (u, v) in [(0.1, 0.2), (0.5, 0.5), (0.9, 0.95), (0.25, 0.01)] {
            let d = dir_from_uv(u, v);
            let (u2, v2) = uv_from_dir(&d);
            assert!((u - u2).abs() < 1e-12 && (v - v2).abs() < 1e-12);
        }
        assert!((dir_from_uv(0.3, 0.0) - Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn srgb_round_trip() {
        for i in 0..=255u8 {
            let lin = linear_from_srgb(i as f32 / 255.0);
            assert_eq!(srgb8_from_linear(lin), i);
        }
    }

    #[test]
    fn the_mean_of_frames_is_taken_pixel_by_pixel() {
        let frame = |a: f32, b: f32| Image {
            width: 2,
            height: 1,
            data: vec![a, b],
        };
        let mean = mean_image([frame(1.0, 3.0), frame(3.0, 9.0), frame(2.0, 0.0)]).unwrap();
        assert_eq!(mean.data, vec![2.0, 4.0]);
        assert!(mean_image(std::iter::empty()).is_none());
    }
}
