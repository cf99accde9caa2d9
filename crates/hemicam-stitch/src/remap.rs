//! The remap table: built once from a (calibrated) rig and a projection, applied to
//! every frame.
//!
//! For each output pixel the table holds the camera whose cell contains the pixel's
//! direction — decided by the rig's geometry ([`Rig::cell_of`]), since the cells do not
//! overlap — and the bilinear taps in that camera's image. The source position is eq.
//! (11): the direction is rotated into the camera's *virtual* frame (its actual pose
//! reflected in its face; a pure rotation, translation having been removed by
//! placement), mirrored for a side camera, then projected with its intrinsics and
//! distortion. Taps on source pixels outside the camera's own cell get no weight (the
//! remaining ones are renormalised), so a sample never mixes in another camera's
//! content or the direct view beside the mirror's trapezoid.

use hemicam_core::image::{Image, Rgb};
use hemicam_core::rig::{CameraRole, Rig};
use hemicam_core::Pose;
use nalgebra::{Point2, Vector3};
use rayon::prelude::*;

use crate::projection::Projection;

/// Weights are fixed-point with this sum.
pub const WEIGHT_ONE: u32 = 1 << 8;

/// No camera: the pixel is outside the field of view.
pub const NO_CAMERA: u8 = u8::MAX;

/// One output pixel's source.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tap {
    /// Camera index, or [`NO_CAMERA`].
    pub camera: u8,
    /// Index of the top-left source pixel (y0·width + x0).
    pub index: u32,
    /// Bilinear weights of (x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1),
    /// summing to [`WEIGHT_ONE`].
    pub weights: [u16; 4],
}

/// The table.
#[derive(Clone, Debug)]
pub struct RemapTable {
    /// Output width.
    pub width: u32,
    /// Output height.
    pub height: u32,
    /// Source image size of each camera.
    pub sources: Vec<(u32, u32)>,
    /// Per-camera radiometric gain (1/ρ for side cameras: the mirror's loss undone), as
    /// 8.8 fixed point.
    pub gains: Vec<u16>,
    /// One tap per output pixel, row by row.
    pub taps: Vec<Tap>,
}

/// Where a camera sees a direction: its virtual pose and whether its image is mirrored.
struct CameraView {
    cam_from_dir: nalgebra::Rotation3<f64>,
    mirrored: bool,
}

fn camera_view(rig: &Rig, index: usize) -> CameraView {
    let virt: Pose = rig.virtual_pose(index);
    CameraView {
        cam_from_dir: virt.rotation.inverse(),
        mirrored: matches!(rig.cameras[index].role, CameraRole::Side { .. }),
    }
}

/// Whether camera `index`, where it actually stands, receives the scene direction `d`
/// through its own optics: a side camera's ray toward the mirror image of `d` must meet
/// its face's mirror; the centre camera's ray must leave through the top opening. This
/// is where a camera's real cell ends when it is not exactly at the reflection of O.
fn physically_sees(rig: &Rig, index: usize, d: &Vector3<f64>) -> bool {
    let cam = &rig.cameras[index];
    let o = cam.rig_from_cam.origin();
    let p = &rig.prism;
    match cam.role {
        CameraRole::Side { face } => {
            let plane = p.face_plane(face);
            let ray = plane.reflect_vector(d);
            match plane.intersect(&o, &ray) {
                Some(t) if t > 0.0 => {
                    let hit = o + ray * t;
                    hit.z >= p.mirror_bottom_mm
                        && hit.z <= p.mirror_top_mm
                        && p.sector_of(&hit.coords) == face
                }
                _ => false,
            }
        }
        CameraRole::Centre => {
            if d.z <= 0.0 {
                return false;
            }
            let t = (p.mirror_top_mm - o.z) / d.z;
            let hit = o + d * t;
            let apothem = (0..p.faces)
                .map(|k| p.face_direction(k).dot(&Vector3::new(hit.x, hit.y, 0.0)))
                .fold(f64::NEG_INFINITY, f64::max);
            apothem <= p.inner_top_apothem()
        }
    }
}

/// Source pixel position of a direction in camera `index`, if it projects.
fn source_pixel(
    rig: &Rig,
    views: &[CameraView],
    index: usize,
    d: &Vector3<f64>,
) -> Option<Point2<f64>> {
    let v = &views[index];
    let mut c = v.cam_from_dir * d;
    if v.mirrored {
        c.x = -c.x;
    }
    rig.cameras[index].intrinsics.project(&c)
}

/// The direction (from O) that source pixel (x, y) of camera `index` shows.
fn pixel_dir(
    rig: &Rig,
    views: &[CameraView],
    index: usize,
    x: f64,
    y: f64,
) -> Option<Vector3<f64>> {
    let n = rig.cameras[index]
        .intrinsics
        .normalized_from_pixel(Point2::new(x, y))?;
    let v = &views[index];
    let sx = if v.mirrored { -n.x } else { n.x };
    Some(v.cam_from_dir.inverse() * Vector3::new(sx, n.y, 1.0))
}

/// For every camera, which of its pixels show its own cell through its own optics.
fn cell_masks(rig: &Rig, views: &[CameraView]) -> Vec<Vec<bool>> {
    (0..rig.cameras.len())
        .map(|i| {
            let k = rig.cameras[i].intrinsics;
            (0..k.width * k.height)
                .into_par_iter()
                .map(|p| {
                    let (x, y) = ((p % k.width) as f64, (p / k.width) as f64);
                    // The whole pixel, not just its centre: a pixel straddling the
                    // mirror's edge integrates both sides.
                    [
                        (0.0, 0.0),
                        (-0.5, -0.5),
                        (0.5, -0.5),
                        (-0.5, 0.5),
                        (0.5, 0.5),
                    ]
                    .iter()
                    .all(|(dx, dy)| {
                        pixel_dir(rig, views, i, x + dx, y + dy)
                            .is_some_and(|d| physically_sees(rig, i, &d))
                    })
                })
                .collect()
        })
        .collect()
}

impl RemapTable {
    /// Builds the table for `rig` and `projection`.
    pub fn build(rig: &Rig, projection: &Projection) -> Self {
        let views: Vec<CameraView> = (0..rig.cameras.len())
            .map(|i| camera_view(rig, i))
            .collect();
        let masks = cell_masks(rig, &views);
        let (width, height) = projection.size();
        let taps: Vec<Tap> = (0..width * height)
            .into_par_iter()
            .map(|p| {
                let (x, y) = ((p % width) as f64, (p / width) as f64);
                let none = Tap {
                    camera: NO_CAMERA,
                    index: 0,
                    weights: [0; 4],
                };
                let Some(d) = projection.dir(x, y) else {
                    return none;
                };
                // A pyramid tile shows only its own camera's cell.
                if let Projection::Pyramid {
                    tile_width,
                    tile_height,
                    ..
                } = projection
                {
                    let tile = (y as u32 / tile_height) * 4 + x as u32 / tile_width;
                    if rig.cell_of(&d).map(|c| c.camera_index() as u32) != Some(tile) {
                        return none;
                    }
                }
                let Some(cell) = rig.cell_of(&d) else {
                    return none;
                };
                // The camera of the direction's cell by the design, unless — the cameras
                // standing where they actually stand — a neighbour really sees it and it
                // does not.
                let designed = cell.camera_index();
                let n = rig.faces() as usize;
                let neighbours = match designed {
                    0 => vec![],
                    k => vec![0, (k - 1 + n - 1) % n + 1, k % n + 1],
                };
                let cam = std::iter::once(designed)
                    .chain(neighbours)
                    .find(|&c| physically_sees(rig, c, &d))
                    .unwrap_or(designed);
                let Some(src) = source_pixel(rig, &views, cam, &d) else {
                    return none;
                };
                let k = rig.cameras[cam].intrinsics;
                let (w, h) = (k.width as i64, k.height as i64);
                let (fx, fy) = (src.x.floor(), src.y.floor());
                let (x0, y0) = ((fx as i64).clamp(0, w - 2), (fy as i64).clamp(0, h - 2));
                let (ax, ay) = (
                    (src.x - x0 as f64).clamp(0.0, 1.0),
                    (src.y - y0 as f64).clamp(0.0, 1.0),
                );
                let raw = [
                    (1.0 - ax) * (1.0 - ay),
                    ax * (1.0 - ay),
                    (1.0 - ax) * ay,
                    ax * ay,
                ];
                let offsets = [(0, 0), (1, 0), (0, 1), (1, 1)];
                let mask = &masks[cam];
                let mut wts = [0.0f64; 4];
                for (i, (dx, dy)) in offsets.iter().enumerate() {
                    if mask[((y0 + dy) * w + x0 + dx) as usize] {
                        wts[i] = raw[i];
                    }
                }
                let sum: f64 = wts.iter().sum();
                if sum <= 1e-9 {
                    // Every tap is outside the cell: a direction no camera sees, such as
                    // the 0.2° behind the flat transitions between the side and centre
                    // cells. Take the nearest source pixel that does show the cell.
                    let mut best: Option<(f64, i64, i64)> = None;
                    for dy in -4i64..=5 {
                        for dx in -4i64..=5 {
                            let (px, py) = (x0 + dx, y0 + dy);
                            if px < 0
                                || py < 0
                                || px >= w
                                || py >= h
                                || !mask[(py * w + px) as usize]
                            {
                                continue;
                            }
                            let d2 = (px as f64 - src.x).powi(2) + (py as f64 - src.y).powi(2);
                            if best.is_none_or(|b| d2 < b.0) {
                                best = Some((d2, px, py));
                            }
                        }
                    }
                    let Some((_, px, py)) = best else { return none };
                    let (bx, by) = (px.min(w - 2), py.min(h - 2));
                    let tap = (px - bx) as usize + 2 * (py - by) as usize;
                    let mut weights = [0u16; 4];
                    weights[tap] = WEIGHT_ONE as u16;
                    return Tap {
                        camera: cam as u8,
                        index: (by * w + bx) as u32,
                        weights,
                    };
                }
                let sum: f64 = wts.iter().sum();
                // Fixed point, the rounding error given to the largest weight.
                let mut q = wts.map(|v| (v / sum * WEIGHT_ONE as f64).round() as i32);
                let err = WEIGHT_ONE as i32 - q.iter().sum::<i32>();
                let big = (0..4).fold(0, |b, i| if q[i] > q[b] { i } else { b });
                q[big] += err;
                Tap {
                    camera: cam as u8,
                    index: (y0 * w + x0) as u32,
                    weights: q.map(|v| v.max(0) as u16),
                }
            })
            .collect();
        let gains = rig
            .cameras
            .iter()
            .map(|c| match c.role {
                CameraRole::Centre => 256,
                CameraRole::Side { .. } => (256.0 / rig.prism.reflectance.max(0.05)).round() as u16,
            })
            .collect();
        RemapTable {
            width,
            height,
            sources: rig
                .cameras
                .iter()
                .map(|c| (c.intrinsics.width, c.intrinsics.height))
                .collect(),
            gains,
            taps,
        }
    }

    /// Whether output pixel i shows anything.
    pub fn covered(&self, i: usize) -> bool {
        self.taps[i].camera != NO_CAMERA
    }

    /// The plain scalar version, on linear float frames: the test oracle.
    pub fn apply_f32(&self, frames: &[&Image<Rgb>]) -> Image<Rgb> {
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
        out
    }

    /// Applies the table to 8-bit RGB frames (interleaved, one slice per camera) into a
    /// caller-owned RGB buffer: fixed-point bilinear, rows in parallel, no allocation.
    /// Uncovered pixels get `background`. The gains act on the sRGB-encoded values as
    /// gain^(1/2.4), close to the linear gain for the encoding's power-law part.
    pub fn apply_into(&self, frames: &[&[u8]], background: [u8; 3], out: &mut [u8]) {
        let row = self.width as usize * 3;
        let gains8: Vec<u32> = self
            .gains
            .iter()
            .map(|&g| (256.0 * (g as f64 / 256.0).powf(1.0 / 2.4)).round() as u32)
            .collect();
        out.par_chunks_mut(row)
            .zip(self.taps.par_chunks(self.width as usize))
            .for_each(|(orow, taps)| {
                for (o, t) in orow.chunks_exact_mut(3).zip(taps) {
                    if t.camera == NO_CAMERA {
                        o.copy_from_slice(&background);
                        continue;
                    }
                    let src = frames[t.camera as usize];
                    let w = self.sources[t.camera as usize].0 as usize * 3;
                    let b = t.index as usize * 3;
                    let [w0, w1, w2, w3] = t.weights.map(|v| v as u32);
                    let g = gains8[t.camera as usize];
                    for c in 0..3 {
                        let v = w0 * src[b + c] as u32
                            + w1 * src[b + 3 + c] as u32
                            + w2 * src[b + w + c] as u32
                            + w3 * src[b + w + 3 + c] as u32;
                        // v is 8.8 fixed point; times the 8.8 gain: 16 fractional bits.
                        o[c] = ((v * g + (1 << 15)) >> 16).min(255) as u8;
                    }
                }
            });
    }
}
