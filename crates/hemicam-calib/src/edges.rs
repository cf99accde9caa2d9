//! Canny edge detection with sub-pixel localisation, for the images of the mirror
//! edges (paper §3).

use hemicam_core::image::Image;
use nalgebra::{Point2, Vector2};

/// One edge point: sub-pixel position (distorted pixel coordinates) and the unit
/// gradient direction (from dark to bright).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgePoint {
    /// Position (px).
    pub pos: Point2<f64>,
    /// Unit gradient direction.
    pub normal: Vector2<f64>,
    /// Gradient magnitude.
    pub strength: f64,
}

fn gaussian_blur(img: &Image<f32>, sigma: f64) -> Image<f32> {
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    let (w, h) = (img.width as i64, img.height as i64);
    let pass = |src: &Image<f32>, horizontal: bool| {
        let mut out = src.clone();
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let o = j as i64 - r;
                    let (sx, sy) = if horizontal {
                        ((x + o).clamp(0, w - 1), y)
                    } else {
                        (x, (y + o).clamp(0, h - 1))
                    };
                    acc += kv * src.data[(sy * w + sx) as usize];
                }
                out.data[(y * w + x) as usize] = acc;
            }
        }
        out
    };
    pass(&pass(img, true), false)
}

/// Canny edges of an image (linear intensities): Gaussian smoothing of `sigma`,
/// Sobel gradients, non-maximum suppression with a parabolic sub-pixel fit across the
/// edge, and hysteresis between `low` and `high`, both fractions of the strongest
/// gradient.
pub fn canny(img: &Image<f32>, sigma: f64, low: f64, high: f64) -> Vec<EdgePoint> {
    let s = gaussian_blur(img, sigma);
    let (w, h) = (img.width as usize, img.height as usize);
    let at = |x: usize, y: usize| s.data[y * w + x] as f64;
    let mut gx = vec![0.0f64; w * h];
    let mut gy = vec![0.0f64; w * h];
    let mut mag = vec![0.0f64; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let dx = (at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1))
                - (at(x - 1, y - 1) + 2.0 * at(x - 1, y) + at(x - 1, y + 1));
            let dy = (at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1))
                - (at(x - 1, y - 1) + 2.0 * at(x, y - 1) + at(x + 1, y - 1));
            gx[y * w + x] = dx / 8.0;
            gy[y * w + x] = dy / 8.0;
            mag[y * w + x] = (dx * dx + dy * dy).sqrt() / 8.0;
        }
    }
    let max = mag.iter().copied().fold(0.0, f64::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let (lo, hi) = (low * max, high * max);
    let sample = |x: f64, y: f64| {
        let (x0, y0) = (
            x.floor().clamp(0.0, (w - 2) as f64),
            y.floor().clamp(0.0, (h - 2) as f64),
        );
        let (fx, fy) = (x - x0, y - y0);
        let (i, j) = (x0 as usize, y0 as usize);
        let m = |i: usize, j: usize| mag[j * w + i];
        (m(i, j) * (1.0 - fx) + m(i + 1, j) * fx) * (1.0 - fy)
            + (m(i, j + 1) * (1.0 - fx) + m(i + 1, j + 1) * fx) * fy
    };
    // Non-maximum suppression along the gradient, with a sub-pixel peak.
    let mut cand: Vec<Option<EdgePoint>> = vec![None; w * h];
    for y in 2..h - 2 {
        for x in 2..w - 2 {
            let m0 = mag[y * w + x];
            if m0 < lo {
                continue;
            }
            let n = Vector2::new(gx[y * w + x], gy[y * w + x]) / m0;
            let mp = sample(x as f64 + n.x, y as f64 + n.y);
            let mm = sample(x as f64 - n.x, y as f64 - n.y);
            if m0 < mp || m0 <= mm {
                continue;
            }
            let den = mp - 2.0 * m0 + mm;
            let off = if den.abs() > 1e-12 {
                (0.5 * (mm - mp) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            cand[y * w + x] = Some(EdgePoint {
                pos: Point2::new(x as f64 + off * n.x, y as f64 + off * n.y),
                normal: n,
                strength: m0,
            });
        }
    }
    // Hysteresis: keep weak edges connected to strong ones.
    let mut keep = vec![false; w * h];
    let mut stack: Vec<usize> = (0..w * h)
        .filter(|&i| cand[i].is_some_and(|c| c.strength >= hi))
        .collect();
    for &i in &stack {
        keep[i] = true;
    }
    while let Some(i) = stack.pop() {
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if !keep[j] && cand[j].is_some() {
                    keep[j] = true;
                    stack.push(j);
                }
            }
        }
    }
    (0..w * h)
        .filter(|&i| keep[i])
        .filter_map(|i| cand[i])
        .collect()
}

/// Bilinear sample of an image, `None` outside it.
pub(crate) fn bilinear(img: &Image<f32>, x: f64, y: f64) -> Option<f64> {
    let (w, h) = (img.width as f64, img.height as f64);
    if !(0.0..=w - 1.0).contains(&x) || !(0.0..=h - 1.0).contains(&y) {
        return None;
    }
    let (x0, y0) = (x.floor().min(w - 2.0), y.floor().min(h - 2.0));
    let (fx, fy) = (x - x0, y - y0);
    let (i, j) = (x0 as usize, y0 as usize);
    let at = |i: usize, j: usize| img.data[j * img.width as usize + i] as f64;
    Some(
        (at(i, j) * (1.0 - fx) + at(i + 1, j) * fx) * (1.0 - fy)
            + (at(i, j + 1) * (1.0 - fx) + at(i + 1, j + 1) * fx) * fy,
    )
}

/// [`refine_to_level`] with the level taken per point: the middle between the image
/// `reach` px to either side along its normal, for edges between a varying scene and a
/// dark surround (a mirror edge in an ordinary frame). Points whose two sides differ
/// by less than `min_contrast` (relative to the brighter one) are dropped: there the
/// scene behind the edge is too dark to show it.
pub fn refine_to_local_level(
    img: &Image<f32>,
    points: &[EdgePoint],
    reach: f64,
    min_contrast: f64,
) -> Vec<EdgePoint> {
    points
        .iter()
        .filter_map(|p| {
            let at = |s: f64| bilinear(img, p.pos.x + s * p.normal.x, p.pos.y + s * p.normal.y);
            let (dark, bright) = (at(-reach)?, at(reach)?);
            if bright - dark < min_contrast * bright.max(1e-9) {
                return None;
            }
            refine_to_level(img, std::slice::from_ref(p), 0.5 * (dark + bright), reach).pop()
        })
        .collect()
}

/// Moves each edge point along its normal to where the image crosses `level`
/// (linearly interpolated), searching ±`reach` px. For an edge blurred by a symmetric
/// kernel — a defocused straight mirror edge seen through a round aperture — that
/// crossing at the mid level is the geometric edge (α = ½), where the gradient maximum
/// of a wide, flat-topped blur is not. Points whose profile leaves the image or never
/// crosses the level are dropped.
pub fn refine_to_level(
    img: &Image<f32>,
    points: &[EdgePoint],
    level: f64,
    reach: f64,
) -> Vec<EdgePoint> {
    let sample = |x: f64, y: f64| bilinear(img, x, y);
    let steps = (4.0 * reach) as i64;
    points
        .iter()
        .filter_map(|p| {
            // Profile from dark (−n) to bright (+n), quarter-pixel steps.
            let at = |s: f64| sample(p.pos.x + s * p.normal.x, p.pos.y + s * p.normal.y);
            let mut best: Option<f64> = None;
            // The last sample (s, value); the profile stops at the image border.
            let mut prev: Option<(f64, f64)> = None;
            for i in 0..=2 * steps {
                let s = -reach + i as f64 * 0.25;
                let v = at(s);
                if let (Some((s0, v0)), Some(v1)) = (prev, v) {
                    if (v0 - level) * (v1 - level) <= 0.0 && v0 != v1 {
                        let t = s0 + (level - v0) / (v1 - v0) * (s - s0);
                        if best.is_none_or(|b| t.abs() < b.abs()) {
                            best = Some(t);
                        }
                    }
                }
                prev = v.map(|v| (s, v));
            }
            best.map(|t| EdgePoint {
                pos: Point2::new(p.pos.x + t * p.normal.x, p.pos.y + t * p.normal.y),
                ..*p
            })
        })
        .collect()
}
