//! Quality figures against a ground truth: WS-PSNR for equirectangular images (each
//! row weighted by the cosine of its latitude, so the stretched polar rows count for
//! what they cover) and plain PSNR for other pixel sets.

/// WS-PSNR (dB) between two 8-bit RGB equirectangular images of `width × height`
/// covering elevations from `top` to `bottom` (radians), over the pixels where
/// `mask` is true.
pub fn ws_psnr(
    a: &[u8],
    b: &[u8],
    width: u32,
    height: u32,
    top: f64,
    bottom: f64,
    mask: &dyn Fn(usize) -> bool,
) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for y in 0..height as usize {
        let el = top - (y as f64 + 0.5) / height as f64 * (top - bottom);
        let w = el.cos().max(0.0);
        for x in 0..width as usize {
            let i = y * width as usize + x;
            if !mask(i) {
                continue;
            }
            for c in 0..3 {
                let d = a[3 * i + c] as f64 - b[3 * i + c] as f64;
                num += w * d * d;
                den += w;
            }
        }
    }
    psnr_from_mse(num / den.max(1e-300))
}

/// PSNR (dB) over the pixels where `mask` is true.
pub fn psnr(a: &[u8], b: &[u8], mask: &dyn Fn(usize) -> bool) -> f64 {
    let (mut num, mut n) = (0.0f64, 0usize);
    for i in 0..a.len() / 3 {
        if !mask(i) {
            continue;
        }
        for c in 0..3 {
            let d = a[3 * i + c] as f64 - b[3 * i + c] as f64;
            num += d * d;
            n += 1;
        }
    }
    psnr_from_mse(num / n.max(1) as f64)
}

fn psnr_from_mse(mse: f64) -> f64 {
    if mse <= 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0 * 255.0 / mse).log10()
    }
}

/// Output pixels of `table` within `r` px of a boundary between two cameras' cells
/// (equirectangular tables wrap around in x).
pub fn seam_mask(table: &crate::RemapTable, r: i64) -> Vec<bool> {
    use crate::remap::NO_CAMERA;
    let (w, h) = (table.width as i64, table.height as i64);
    let cam = |x: i64, y: i64| table.taps[(y * w + x.rem_euclid(w)) as usize].camera;
    (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let c = cam(x, y);
            c != NO_CAMERA
                && (-r..=r).any(|dy| {
                    (-r..=r).any(|dx| {
                        let yy = y + dy;
                        yy >= 0 && yy < h && {
                            let o = cam(x + dx, yy);
                            o != c && o != NO_CAMERA
                        }
                    })
                })
        })
        .collect()
}

/// Output pixels of `table` whose main source pixel has a mixing ratio strictly between
/// 0.02 and 0.98 in its camera's map: the mixing bands, as the panorama shows them.
pub fn band_mask(
    table: &crate::RemapTable,
    alphas: &[&hemicam_core::image::Image<f32>],
) -> Vec<bool> {
    table
        .taps
        .iter()
        .map(|t| {
            t.camera != crate::remap::NO_CAMERA && {
                let a = alphas[t.camera as usize].data[t.index as usize];
                a > 0.02 && a < 0.98
            }
        })
        .collect()
}
