//! The table's geometry: which camera sees each output direction, where in its image
//! (eq. 11), and how the directions no camera sees are filled.

use super::*;

/// Where a camera sees a direction: its virtual pose and whether its image is mirrored.
pub(super) struct CameraView {
    pub(super) cam_from_dir: nalgebra::Rotation3<f64>,
    pub(super) mirrored: bool,
}

pub(super) fn camera_view(rig: &Rig, index: usize) -> CameraView {
    let virt: Pose = rig.virtual_pose(index);
    CameraView {
        cam_from_dir: virt.rotation.inverse(),
        mirrored: matches!(rig.cameras[index].role, CameraRole::Side { .. }),
    }
}

/// Source pixel position of a direction in camera `index`, if it projects.
pub(super) fn source_pixel(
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
pub(super) fn pixel_dir(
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
pub(super) fn cell_masks(rig: &Rig, views: &[CameraView]) -> Vec<Vec<bool>> {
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
                        pixel_dir(rig, views, i, x + dx, y + dy).is_some_and(|d| rig.sees(i, &d))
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
        let blind = std::sync::Mutex::new(Vec::<u32>::new());
        let edge = std::sync::Mutex::new(Vec::<EdgePixel>::new());
        let resolved: Vec<(Tap, Option<Exact>)> = (0..width * height)
            .into_par_iter()
            .map(|p| {
                let (x, y) = ((p % width) as f64, (p / width) as f64);
                let none = (
                    Tap {
                        camera: NO_CAMERA,
                        index: 0,
                        weights: [0; 4],
                    },
                    None,
                );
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
                    .find(|&c| rig.sees(c, &d))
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
                let mut inside = 0;
                for (i, (dx, dy)) in offsets.iter().enumerate() {
                    if mask[((y0 + dy) * w + x0 + dx) as usize] {
                        wts[i] = raw[i];
                        inside += 1;
                    }
                }
                let sum: f64 = wts.iter().sum();
                // A direction that projects beyond the sensor's last pixel is not seen
                // either, though the clamped block is inside the cell: where the centre
                // camera's sensor cuts the corners of its hexagon (254.7 px from the
                // centre against 240), clamping would smear the last row over a dash
                // the fill across should bridge.
                let off_sensor = src.x < -0.5
                    || src.y < -0.5
                    || src.x > w as f64 - 0.5
                    || src.y > h as f64 - 0.5;
                if sum <= 1e-9 || off_sensor {
                    blind.lock().expect("blind list").push(p);
                    // Every tap is outside the cell (or the sensor): a direction no camera
                    // sees, such as the 0.2° behind the flat transitions between the side
                    // and centre cells. Take the nearest source pixel that does show the
                    // cell.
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
                    return (
                        Tap {
                            camera: cam as u8,
                            index: (by * w + bx) as u32,
                            weights,
                        },
                        None,
                    );
                }
                let sum: f64 = wts.iter().sum();
                if inside < 4 {
                    if let Some(taps) = edge_taps(mask, w, h, src) {
                        edge.lock().expect("edge list").push(EdgePixel {
                            out: p,
                            camera: cam as u8,
                            taps,
                        });
                    }
                }
                // Fixed point, the rounding error given to the largest weight.
                let mut q = wts.map(|v| (v / sum * WEIGHT_ONE as f64).round() as i32);
                let err = WEIGHT_ONE as i32 - q.iter().sum::<i32>();
                let big = (0..4).fold(0, |b, i| if q[i] > q[b] { i } else { b });
                q[big] += err;
                let tap = Tap {
                    camera: cam as u8,
                    index: (y0 * w + x0) as u32,
                    weights: q.map(|v| v.max(0) as u16),
                };
                // Plain bilinear (every tap inside the cell, nothing clamped): the
                // blocked table may interpolate it.
                let plain = inside == 4
                    && src.x >= 0.0
                    && src.y >= 0.0
                    && fx as i64 <= w - 2
                    && fy as i64 <= h - 2;
                (tap, plain.then_some(Exact { x: src.x, y: src.y }))
            })
            .collect();
        let taps: Vec<Tap> = resolved.iter().map(|r| r.0).collect();
        let blocks = Blocks::build(rig, &views, &masks, projection, &resolved);
        let gains = (0..rig.cameras.len())
            .map(|i| (256.0 / rig.mirror_share(i)).round() as u16)
            .collect();
        let mut table = RemapTable {
            width,
            height,
            sources: rig
                .cameras
                .iter()
                .map(|c| (c.intrinsics.width, c.intrinsics.height))
                .collect(),
            gains: Vec::new(),
            luts: Vec::new(),
            lines: Vec::new(),
            identity: Vec::new(),
            taps,
            blocks,
            blind: Vec::new(),
            filled: Vec::new(),
            edge: {
                // In output order, whatever order the threads found them in.
                let mut e = edge.into_inner().expect("edge list");
                e.sort_unstable_by_key(|e| e.out);
                e
            },
        };
        let mut blind = blind.into_inner().expect("blind list");
        blind.sort_unstable();
        // Atlases (pyramid, cube map) are not continuous across their tiles: their blind
        // pixels keep the nearest pixel.
        if !matches!(
            projection,
            Projection::Pyramid { .. } | Projection::Cubemap { .. }
        ) {
            table.blind = table.fill_across(&blind);
            table.filled = vec![false; table.taps.len()];
            for (p, from) in &table.blind {
                table.filled[*p as usize] = !from.is_empty();
            }
        } else {
            table.blind = blind.iter().map(|&p| (p, Vec::new())).collect();
        }
        table.set_gains(gains);
        table
    }

    /// For each blind output pixel, the seen output pixels it is filled from.
    fn fill_across(&self, blind: &[u32]) -> Vec<(u32, Vec<(u32, f32)>)> {
        const REACH: i64 = 24;
        let (w, h) = (self.width as i64, self.height as i64);
        let mut is_blind = vec![false; self.taps.len()];
        for &p in blind {
            is_blind[p as usize] = true;
        }
        blind
            .iter()
            .map(|&p| {
                let (x, y) = (p as i64 % w, p as i64 / w);
                let mut from: Vec<(u32, f32)> = Vec::new();
                for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    for d in 1..=REACH {
                        let (qx, qy) = (x + dx * d, y + dy * d);
                        if qx < 0 || qy < 0 || qx >= w || qy >= h {
                            break;
                        }
                        let q = (qy * w + qx) as usize;
                        if self.taps[q].camera == NO_CAMERA {
                            break;
                        }
                        if !is_blind[q] {
                            from.push((q as u32, 1.0 / d as f32));
                            break;
                        }
                    }
                }
                let total: f32 = from.iter().map(|f| f.1).sum();
                for f in &mut from {
                    f.1 /= total;
                }
                (p, from)
            })
            .collect()
    }
}

/// The taps of an [`EdgePixel`] at source position `src` of a camera whose pixels wholly
/// inside its cell are `mask` (`w` × `h`); `None` where fewer than three lie near.
fn edge_taps(mask: &[bool], w: i64, h: i64, src: Point2<f64>) -> Option<Vec<(u32, f32, bool)>> {
    let (x0, y0) = (src.x.floor() as i64, src.y.floor() as i64);
    let mut near: Vec<(u32, f64, f64, f64)> = Vec::new();
    for y in y0 - 1..=y0 + 2 {
        for x in x0 - 1..=x0 + 2 {
            if x < 0 || y < 0 || x >= w || y >= h || !mask[(y * w + x) as usize] {
                continue;
            }
            let (dx, dy) = (x as f64 - src.x, y as f64 - src.y);
            if dx.hypot(dy) > EDGE_REACH_PX {
                continue;
            }
            let wt = (-(dx * dx + dy * dy) / (2.0 * EDGE_SIGMA_PX * EDGE_SIGMA_PX)).exp();
            near.push(((y * w + x) as u32, dx, dy, wt));
        }
    }
    if near.len() < 3 {
        return None;
    }
    // The normal equations of v ≈ c₀ + c₁·dx + c₂·dy; the value is c₀, linear in the
    // pixels' codes with the weights of the first row of their inverse.
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    for &(_, dx, dy, wt) in &near {
        let f = Vector3::new(1.0, dx, dy);
        a += f * f.transpose() * wt;
    }
    let total: f64 = near.iter().map(|p| p.3).sum();
    a[(1, 1)] += EDGE_RIDGE * total;
    a[(2, 2)] += EDGE_RIDGE * total;
    let inv = a.try_inverse()?;
    let row = inv.row(0);
    Some(
        near.iter()
            .map(|&(i, dx, dy, wt)| {
                let weight = (row[0] + row[1] * dx + row[2] * dy) * wt;
                (i, weight as f32, dx.hypot(dy) <= EDGE_CLAMP_PX)
            })
            .collect(),
    )
}
