//! A rig in the formats of the tools people already trust: OpenCV's FileStorage YAML
//! ([`opencv`]), COLMAP's text model ([`colmap`]) and Hugin's project file ([`hugin`]);
//! and OpenCV's intrinsics read back in.
//!
//! All three describe ordinary pinhole cameras, so each camera is exported as the
//! *virtual* camera it is at O (docs/rig-format.md, "What is derived"): the centre camera
//! itself, a side camera's pose reflected in its face with its frame mirrored left–right
//! ([`hemicam_core::Rig::virtual_intrinsics`]). OpenCV's files also keep the physical
//! camera (its own intrinsics and `rig_from_cam`), since that is what a checkerboard
//! calibration of the real camera gives. The conventions each format takes are in
//! docs/exchange.md.

pub mod colmap;
pub mod hugin;
pub mod opencv;

use hemicam_core::image::{linear_from_srgb, srgb8_from_linear, Image};
use hemicam_core::{CameraRole, Rig};
use nalgebra::{Point2, Vector2};

/// The frame of camera `index` as its virtual camera sees it: mirrored left–right for a
/// side camera (an exact copy of the pixels), the centre camera's unchanged.
pub fn mirrored_frame(rig: &Rig, index: usize, frame: &Image<[u8; 3]>) -> Image<[u8; 3]> {
    match rig.cameras[index].role {
        CameraRole::Centre => frame.clone(),
        CameraRole::Side { .. } => {
            let w = frame.width as usize;
            let data = frame
                .data
                .chunks_exact(w)
                .flat_map(|row| row.iter().rev().copied())
                .collect();
            Image {
                width: frame.width,
                height: frame.height,
                data,
            }
        }
    }
}

/// The ideal pinhole the [`pinhole_frame`] of camera `index` is: the virtual camera's
/// size and principal point, square pixels of its fx, no distortion.
pub fn pinhole_of(rig: &Rig, index: usize) -> hemicam_core::Intrinsics {
    let k = rig.virtual_intrinsics(index);
    hemicam_core::Intrinsics {
        fy: k.fx,
        dist: hemicam_core::camera::Distortion::NONE,
        ..k
    }
}

/// The frame of camera `index` resampled (bilinear, on its codes, as the stitcher
/// samples) into the ideal pinhole [`pinhole_of`] at its virtual pose, for tools whose
/// lens model is not Brown–Conrady. Alpha is opaque where the pixel's direction lies in
/// the camera's own cell ([`Rig::cell_of`]) and inside the frame, transparent elsewhere,
/// so that a tool compositing the seven images takes each direction from the camera
/// hemicam takes it from. A side camera's codes are brightened by the mirror's loss,
/// 1 / `prism.reflectance` on the linear signal, as the stitcher does, so the image is
/// the scene as seen from O; the caller undoes a camera's photometric model first where
/// it has one. Without distortion, with square pixels and a perfect mirror the colours are
/// the mirrored frame's, exactly.
pub fn pinhole_frame(rig: &Rig, index: usize, frame: &Image<[u8; 3]>) -> Image<[u8; 4]> {
    let cam = &rig.cameras[index];
    let gain = 1.0 / rig.mirror_share(index) as f32;
    let lut: [u8; 256] = std::array::from_fn(|v| {
        srgb8_from_linear((linear_from_srgb(v as f32 / 255.0) * gain).min(1.0))
    });
    let k = cam.intrinsics;
    let p = pinhole_of(rig, index);
    let rot = rig.virtual_pose(index).rotation;
    let mirror = matches!(cam.role, CameraRole::Side { .. });
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let n = Vector2::new((x as f64 - p.cx) / p.fx, (y as f64 - p.cy) / p.fy);
            let dir = rot * nalgebra::Vector3::new(n.x, n.y, 1.0);
            let own = if mirror { Vector2::new(-n.x, n.y) } else { n };
            let src = k.pixel_from_normalized(own);
            let inside = k.contains(src) && rig.cell_of(&dir.normalize()) == Some(cam.role);
            let rgb = sample_rgb8(frame, src);
            let rgb = rgb.map(|c| lut[c as usize]);
            data.push([rgb[0], rgb[1], rgb[2], if inside { 255 } else { 0 }]);
        }
    }
    Image {
        width: frame.width,
        height: frame.height,
        data,
    }
}

/// Bilinear sample of 8-bit codes at a pixel position (centres at integers), clamped at
/// the borders and rounded to the nearest code.
fn sample_rgb8(img: &Image<[u8; 3]>, p: Point2<f64>) -> [u8; 3] {
    let (w, h) = (img.width as i64, img.height as i64);
    let (x0, y0) = (p.x.floor(), p.y.floor());
    let (fx, fy) = (p.x - x0, p.y - y0);
    let at = |x: i64, y: i64| img.data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    let (x0, y0) = (x0 as i64, y0 as i64);
    let (a, b, c, d) = (
        at(x0, y0),
        at(x0 + 1, y0),
        at(x0, y0 + 1),
        at(x0 + 1, y0 + 1),
    );
    std::array::from_fn(|ch| {
        let top = a[ch] as f64 * (1.0 - fx) + b[ch] as f64 * fx;
        let bottom = c[ch] as f64 * (1.0 - fx) + d[ch] as f64 * fx;
        (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8
    })
}

/// Shortest round-trip text of a number, always with a decimal point or exponent so that
/// every reader takes it as a real; −0 is written as 0.
pub(crate) fn real(v: f64) -> String {
    let v = if v == 0.0 { 0.0 } else { v };
    format!("{v:?}")
}
