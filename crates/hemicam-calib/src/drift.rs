//! Drift from ordinary video: the small rotations a camera takes from knocks and heat
//! after it was calibrated, estimated from the frames it records (beyond the paper,
//! which places the cameras with a lit mirror in the lab, §3). docs/drift.md explains
//! it and what it does not do yet.
//!
//! A camera that turns about its optical centre keeps its view of the scene's
//! directions through its mirror face (the cell's boundary in the panorama is where
//! the face's edge lies as seen from the camera's centre, which has not moved), but
//! maps them to other pixels; so the stitch tears at every seam. The face's edges move
//! in its image by the same rotation. In ordinary frames those edges show wherever the
//! scene reflected inside the face and what lies beyond it (the dark flats above the
//! centre camera's opening; over the corner and below the face for a side camera)
//! differ. Per camera, hemicam finds them in every frame (Canny, each point moved to
//! the middle level between its two sides), pools the points over the frames, and
//! fits the camera's rotation alone (its position stays as calibrated) to them as the
//! placement of §3 does: each point's distance to its projected edge, by
//! Levenberg–Marquardt. The rotation is a rotation vector ω in the rig frame about the
//! camera's optical centre (rig_from_cam ← exp(ω)·rig_from_cam, the convention of
//! `simulate --perturb-rot-deg`). Each camera's 95 % bound comes from the fit's
//! covariance, inflated by the edges' dispersion as in the placement.
//!
//! It refuses rather than guesses: a camera with fewer than three edges found (a scene
//! too dark or too plain where its edges lie), with edges blurred wider than
//! [`DriftOptions::max_edge_blur_px`] (a wide aperture's mixing band, where the middle
//! level is no longer the geometric edge), or with a bound above
//! [`DriftOptions::max_uncertainty_deg`].
//!
//! The seams report the effect: per place along every seam, each side's value 2 px
//! inside its cell (where the camera still records its own cell, and a far sample 3 px
//! further in does too), and the RMS difference of the two sides over all places and frames (after each seam's mean
//! gain ratio, relative to its level), with the rig as given and as estimated. They
//! are not fitted yet: docs/drift.md says why.

use hemicam_core::image::Image;
use hemicam_core::rig::{CameraRole, Rig};
use hemicam_core::Pose;
use nalgebra::{DVector, Point2, Rotation3, Vector3};

use crate::edges::{bilinear, canny, refine_to_local_level};
use crate::placement::{fit_edges, FittedEdge};
use crate::{lm, CalibError};

/// Grid steps between a place's near and far sample on each side.
const SPAN: i64 = 3;
/// Margin (px) a sample keeps from its camera's image border.
const BORDER_PX: f64 = 3.0;
/// Grid steps from a seam to the samples that [`Drift`]'s seam residuals compare
/// (clear of the last pixels, where a camera's view meets its mirror's edge).
const SEAM_GAP_PX: i64 = 2;
/// χ² of three degrees of freedom at 95 %.
const CHI2_3_95: f64 = 7.815;

/// How [`estimate_drift`] works.
#[derive(Clone, Debug)]
pub struct DriftOptions {
    /// The largest 95 % bound (degrees) an estimate may have; a camera beyond it is
    /// refused.
    pub max_uncertainty_deg: f64,
    /// The widest 10–90 % rise (px, median over a camera's edge points) the edges may
    /// have.
    pub max_edge_blur_px: f64,
}

impl Default for DriftOptions {
    fn default() -> Self {
        DriftOptions {
            max_uncertainty_deg: 0.25,
            max_edge_blur_px: 4.0,
        }
    }
}

/// One camera's estimated drift.
#[derive(Clone, Debug)]
pub struct CameraDrift {
    /// Camera index.
    pub camera: usize,
    /// Its rotation relative to the rig it was given: a rotation vector (radians) in
    /// the rig frame about the camera's optical centre.
    pub rotation: Vector3<f64>,
    /// The 95 % bound of the rotation's error (degrees).
    pub uncertainty_deg: f64,
    /// Frames in which its mirror edges were found.
    pub frames_used: usize,
}

/// What [`estimate_drift`] found.
#[derive(Clone, Debug)]
pub struct Drift {
    /// Per camera.
    pub cameras: Vec<CameraDrift>,
    /// RMS difference across the seams with the rig as given, relative to the seams'
    /// mean level.
    pub seam_residual_before: f64,
    /// The same with the estimated rotations.
    pub seam_residual_after: f64,
    /// Places along the seams measured per frame.
    pub places: usize,
    /// Edge points used, over all cameras and frames.
    pub edge_points: usize,
    /// The rig with the rotations applied.
    pub rig: Rig,
}

/// One place along a seam: cameras a and b, the directions of its four samples
/// [a far, a near, b near, b far] (the far ones only make sure that the near ones lie
/// well inside their cells), and its seam's index.
#[derive(Clone, Debug)]
struct Place {
    a: usize,
    b: usize,
    dirs: [Vector3<f64>; 4],
    seam: usize,
}

/// The rig with camera k turned by `w[3k..3k+3]`.
fn rotated(rig: &Rig, w: &DVector<f64>) -> Rig {
    let mut out = rig.clone();
    for (k, cam) in out.cameras.iter_mut().enumerate() {
        let r = Rotation3::new(Vector3::new(w[3 * k], w[3 * k + 1], w[3 * k + 2]));
        cam.rig_from_cam.rotation = r * cam.rig_from_cam.rotation;
    }
    out
}

/// Where direction `d` (from O) lands in camera k's image, with its virtual camera's
/// rotation `virt`; `None` off the image (with a margin).
fn pixel_of(rig: &Rig, k: usize, virt: &Rotation3<f64>, d: &Vector3<f64>) -> Option<Point2<f64>> {
    let v = virt.inverse() * d;
    if v.z <= 0.0 {
        return None;
    }
    let v = match rig.cameras[k].role {
        CameraRole::Side { .. } => Vector3::new(-v.x, v.y, v.z),
        CameraRole::Centre => v,
    };
    let i = &rig.cameras[k].intrinsics;
    let p = i.project(&v)?;
    let m = BORDER_PX;
    (p.x >= m && p.y >= m && p.x <= i.width as f64 - 1.0 - m && p.y <= i.height as f64 - 1.0 - m)
        .then_some(p)
}

/// The places along every seam, on an output grid of the rig's native resolution, the
/// near samples `gap` px from the boundary.
fn seam_places(rig: &Rig, gap: i64) -> Vec<Place> {
    let fs = rig.native_focal_lengths().0;
    let w = (std::f64::consts::TAU * fs).round() as i64;
    let step = std::f64::consts::TAU / w as f64;
    let min_el = rig.design.min_elevation_deg().to_radians() - 2.0 * step;
    let h = ((std::f64::consts::FRAC_PI_2 - min_el) / step).ceil() as i64;
    let dir = |x: i64, y: i64| {
        let az = (x.rem_euclid(w) as f64 + 0.5) * step;
        let el = std::f64::consts::FRAC_PI_2 - (y as f64 + 0.5) * step;
        Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
    };
    let virt: Vec<Rotation3<f64>> = (0..rig.cameras.len())
        .map(|k| rig.virtual_pose(k).rotation)
        .collect();
    let cell = |x: i64, y: i64| -> Option<usize> {
        if !(0..h).contains(&y) {
            return None;
        }
        rig.cell_of(&dir(x, y)).map(|r| r.camera_index())
    };
    // Whether camera k records grid point (x, y) of its own cell.
    let seen = |k: usize, x: i64, y: i64| {
        let d = dir(x, y);
        cell(x, y) == Some(k) && rig.sees(k, &d) && pixel_of(rig, k, &virt[k], &d).is_some()
    };
    let cells: Vec<Option<usize>> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| cell(x, y))
        .collect();
    let at_cell = |x: i64, y: i64| {
        if (0..h).contains(&y) {
            cells[(y * w + x.rem_euclid(w)) as usize]
        } else {
            None
        }
    };
    let mut seams: std::collections::BTreeMap<(usize, usize), Vec<Place>> = Default::default();
    for y in 0..h {
        for x in 0..w {
            let Some(c) = at_cell(x, y) else { continue };
            for (dx, dy) in [(1i64, 0i64), (0, 1)] {
                let Some(o) = at_cell(x + dx, y + dy) else {
                    continue;
                };
                if o == c {
                    continue;
                }
                let at = |t: i64| (x + dx * t, y + dy * t);
                // The first recorded sample from `gap` on, outward (past a gap that no
                // camera sees).
                let first = |k: usize, t0: i64, s: i64| {
                    (0..6).map(|i| t0 + s * i).find(|&t| {
                        let p = at(t);
                        seen(k, p.0, p.1)
                    })
                };
                let (Some(tn), Some(to)) = (first(c, -gap, -1), first(o, 1 + gap, 1)) else {
                    continue;
                };
                let (cf, of) = (at(tn - SPAN), at(to + SPAN));
                if !seen(c, cf.0, cf.1) || !seen(o, of.0, of.1) {
                    continue;
                }
                let d = |p: (i64, i64)| dir(p.0, p.1);
                let (cn, on) = (at(tn), at(to));
                let (a, b, dirs) = if c < o {
                    (c, o, [d(cf), d(cn), d(on), d(of)])
                } else {
                    (o, c, [d(of), d(on), d(cn), d(cf)])
                };
                seams.entry((a, b)).or_default().push(Place {
                    a,
                    b,
                    dirs,
                    seam: 0,
                });
            }
        }
    }
    seams
        .into_values()
        .filter(|v| v.len() >= 16)
        .enumerate()
        .flat_map(|(s, v)| {
            v.into_iter().map(move |mut p| {
                p.seam = s;
                p
            })
        })
        .collect()
}

/// Per place and frame, the two sides' near values, with the
/// cameras turned by `w`; `None` where a sample falls off its image.
fn side_values(
    rig: &Rig,
    places: &[Place],
    frames: &[Vec<Image<f32>>],
    w: &DVector<f64>,
    out: &mut Vec<Option<(f64, f64)>>,
) {
    let turned = rotated(rig, w);
    let virt: Vec<Rotation3<f64>> = (0..rig.cameras.len())
        .map(|k| turned.virtual_pose(k).rotation)
        .collect();
    out.clear();
    for p in places {
        let cams = [p.a, p.a, p.b, p.b];
        let px: Option<Vec<Point2<f64>>> = (0..4)
            .map(|i| pixel_of(rig, cams[i], &virt[cams[i]], &p.dirs[i]))
            .collect();
        for f in frames {
            let v = px.as_ref().and_then(|px| {
                let v: Option<Vec<f64>> = (0..4)
                    .map(|i| bilinear(&f[cams[i]], px[i].x, px[i].y))
                    .collect();
                v
            });
            out.push(v.map(|v| (v[1], v[2])));
        }
    }
}

/// The seams' gain ratios (the a sides' sum over the b sides') and mean levels.
fn seam_gains(places: &[Place], frames: usize, values: &[Option<(f64, f64)>]) -> Vec<(f64, f64)> {
    let n = places.iter().map(|p| p.seam + 1).max().unwrap_or(0);
    let mut sums = vec![(0.0f64, 0.0f64, 0usize); n];
    for (i, p) in places.iter().enumerate() {
        for v in values[i * frames..(i + 1) * frames].iter().flatten() {
            let s = &mut sums[p.seam];
            s.0 += v.0;
            s.1 += v.1;
            s.2 += 1;
        }
    }
    sums.iter()
        .map(|&(a, b, c)| {
            let k = if b > 0.0 { a / b } else { 1.0 };
            (k, 0.5 * (a + k * b) / c.max(1) as f64)
        })
        .collect()
}

/// The RMS difference across the seams relative to their mean level.
fn relative_residual(places: &[Place], frames: usize, values: &[Option<(f64, f64)>]) -> f64 {
    let gains = seam_gains(places, frames, values);
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, p) in places.iter().enumerate() {
        let (k, level) = gains[p.seam];
        for v in values[i * frames..(i + 1) * frames].iter().flatten() {
            let r = (v.0 - k * v.1) / level.max(1e-12);
            sum += r * r;
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

/// How far (px) to either side of an edge point its two levels are read.
const EDGE_REACH_PX: f64 = 12.0;

/// Camera k's mirror edges in one frame (linear luminance), as [`fit_edges`] associates
/// its edge points with the rig's projected edges, with the 10–90 % rise width (px) of
/// each point's profile.
fn frame_edges(rig: &Rig, image: &Image<f32>, k: usize) -> (Vec<FittedEdge>, Vec<f64>) {
    let rough = canny(image, 1.5, 0.04, 0.1);
    let points = refine_to_local_level(image, &rough, EDGE_REACH_PX, 0.5);
    let edges = fit_edges(rig, k, &rig.cameras[k].rig_from_cam, &points, 10.0);
    let k_px = &rig.cameras[k].intrinsics;
    let widths = edges
        .iter()
        .flat_map(|e| &e.points)
        .filter_map(|q| {
            let p = k_px.pixel_from_normalized(q.coords);
            let pt = points.iter().min_by(|a, b| {
                (a.pos - p)
                    .norm_squared()
                    .total_cmp(&(b.pos - p).norm_squared())
            })?;
            rise_width(image, pt)
        })
        .collect();
    (edges, widths)
}

/// The 10–90 % rise width (px) of the profile across an edge point, between its levels
/// [`EDGE_REACH_PX`] to either side.
fn rise_width(image: &Image<f32>, p: &crate::edges::EdgePoint) -> Option<f64> {
    let at = |s: f64| bilinear(image, p.pos.x + s * p.normal.x, p.pos.y + s * p.normal.y);
    let (dark, bright) = (at(-EDGE_REACH_PX)?, at(EDGE_REACH_PX)?);
    let level = |f: f64| dark + f * (bright - dark);
    // The first crossing of a level from the point outward (toward the bright side
    // for `dir` +1), from quarter-pixel samples.
    let crossing = |l: f64, dir: f64| {
        let mut prev = at(0.0)?;
        for i in 1..=(4.0 * EDGE_REACH_PX) as i64 {
            let s = dir * i as f64 * 0.25;
            let v = at(s)?;
            if (prev - l) * (v - l) <= 0.0 && prev != v {
                return Some(s - dir * 0.25 * (1.0 - (l - prev) / (v - prev)));
            }
            prev = v;
        }
        None
    };
    Some(crossing(level(0.9), 1.0)? - crossing(level(0.1), -1.0)?)
}

/// Camera k's mirror edges pooled over `frames`: per edge, the points of every frame in
/// which it was found; with the frames that gave any and the median rise width.
pub fn camera_edges(
    rig: &Rig,
    frames: &[Vec<Image<f32>>],
    k: usize,
) -> (Vec<FittedEdge>, usize, Option<f64>) {
    let mut pooled: Vec<FittedEdge> = Vec::new();
    let mut widths = Vec::new();
    let mut used = 0;
    for f in frames {
        let (edges, w) = frame_edges(rig, &f[k], k);
        used += !edges.is_empty() as usize;
        widths.extend(w);
        for e in edges {
            match pooled.iter_mut().find(|p| p.edge == e.edge) {
                Some(p) => p.points.extend(e.points),
                None => pooled.push(e),
            }
        }
    }
    widths.sort_unstable_by(f64::total_cmp);
    (pooled, used, widths.get(widths.len() / 2).copied())
}

/// Camera k's edge residuals (px) with it turned by `w0`.
pub fn edge_residuals_k(
    rig: &Rig,
    k: usize,
    edges: &[FittedEdge],
    w0: &Vector3<f64>,
    out: &mut Vec<f64>,
) {
    let cam = &rig.cameras[k];
    let pose = Pose {
        rotation: Rotation3::new(*w0) * cam.rig_from_cam.rotation,
        translation: cam.rig_from_cam.translation,
    };
    let cam_from_rig = pose.inverse();
    for e in edges {
        let (a, b) = rig.seen_edge_segment(k, e.edge);
        let m = cam_from_rig
            .transform_point(&a)
            .coords
            .cross(&cam_from_rig.transform_point(&b).coords);
        let n = (m.x * m.x + m.y * m.y).sqrt().max(1e-300);
        for q in &e.points {
            out.push((m.x * q.x + m.y * q.y + m.z) / n * cam.intrinsics.fx);
        }
    }
}

/// One camera's rotation from its pooled edges: the rotation vector, the fit, and the
/// edges' dispersion (as [`crate::placement`] computes it). A fourth parameter, one
/// offset (px) of every edge across itself, takes up what moves all edges alike
/// outward or inward (where the edge points sit relative to the geometric edge: a
/// rotation moves opposite edges the same way, this moves them apart).
fn fit_rotation(rig: &Rig, k: usize, edges: &[FittedEdge]) -> (Vector3<f64>, lm::LmResult, f64) {
    let res = lm::minimize(
        DVector::zeros(4),
        &[2e-5, 2e-5, 2e-5, 1e-3],
        50,
        |x, out| {
            out.clear();
            edge_residuals_k(rig, k, edges, &Vector3::new(x[0], x[1], x[2]), out);
            for r in out.iter_mut() {
                *r -= x[3];
            }
        },
    );
    let r = &res.final_residuals;
    let (mut at, mut excess) = (0, 0.0);
    for e in edges {
        let n = e.points.len();
        let mean = r[at..at + n].iter().sum::<f64>() / n.max(1) as f64;
        excess += n as f64 * mean * mean;
        at += n;
    }
    let dispersion = excess / (edges.len().max(1) as f64 * res.residual_variance().max(1e-300));
    (
        Vector3::new(res.params[0], res.params[1], res.params[2]),
        res,
        dispersion,
    )
}

/// Estimates each camera's rotation relative to `rig` from `frames` (per frame, every
/// camera's image as linear luminance on its own pixel grid).
pub fn estimate_drift(
    rig: &Rig,
    frames: &[Vec<Image<f32>>],
    opts: &DriftOptions,
) -> Result<Drift, CalibError> {
    let n = rig.cameras.len();
    if frames.is_empty() {
        return Err(CalibError::Board(
            "no frames to measure the drift on".into(),
        ));
    }
    for (f, frame) in frames.iter().enumerate() {
        if frame.len() != n {
            return Err(CalibError::Board(format!(
                "frame {f} has {} cameras, the rig {n}",
                frame.len()
            )));
        }
        for (img, cam) in frame.iter().zip(&rig.cameras) {
            let i = &cam.intrinsics;
            if (img.width, img.height) != (i.width, i.height) {
                return Err(CalibError::Board(format!(
                    "{}: frame {f} is {}×{}, the rig says {}×{}",
                    cam.name, img.width, img.height, i.width, i.height
                )));
            }
        }
    }
    let mut cameras = Vec::with_capacity(n);
    let mut x = DVector::zeros(3 * n);
    let mut edge_points = 0;
    for k in 0..n {
        let name = &rig.cameras[k].name;
        let (edges, frames_used, blur) = camera_edges(rig, frames, k);
        if edges.len() < 3 {
            return Err(CalibError::TooFewEdges {
                camera: format!(
                    "{name} (its mirror edges in the frames: the scene where they lie is too dark or too plain)"
                ),
                found: edges.len(),
                needed: 3,
            });
        }
        if let Some(b) = blur.filter(|&b| b > opts.max_edge_blur_px) {
            return Err(CalibError::IllConditioned(format!(
                "{name}: its mirror edges are blurred over {b:.1} px (more than {} px: a wide aperture's mixing band), where their middle level is not the geometric edge; drift from frames needs sharper edges (a smaller aperture)",
                opts.max_edge_blur_px
            )));
        }
        let (w, res, dispersion) = fit_rotation(rig, k, &edges);
        let bound = res.covariance().map_or(f64::INFINITY, |c| {
            let c: nalgebra::Matrix3<f64> =
                c.fixed_view::<3, 3>(0, 0).into_owned() * dispersion.max(1.0);
            let largest = c
                .symmetric_eigenvalues()
                .iter()
                .copied()
                .fold(0.0f64, f64::max);
            (CHI2_3_95 * largest).sqrt().to_degrees()
        });
        if bound.is_nan() || bound > opts.max_uncertainty_deg {
            return Err(CalibError::IllConditioned(format!(
                "{name}: its mirror edges in the frames leave its rotation uncertain (95 % bound {bound:.3}°, more than {}°)",
                opts.max_uncertainty_deg
            )));
        }
        edge_points += edges.iter().map(|e| e.points.len()).sum::<usize>();
        x.fixed_rows_mut::<3>(3 * k).copy_from(&w);
        cameras.push(CameraDrift {
            camera: k,
            rotation: w,
            uncertainty_deg: bound,
            frames_used,
        });
    }
    let places = seam_places(rig, SEAM_GAP_PX);
    let nf = frames.len();
    let mut values = Vec::new();
    side_values(rig, &places, frames, &DVector::zeros(3 * n), &mut values);
    let before = relative_residual(&places, nf, &values);
    side_values(rig, &places, frames, &x, &mut values);
    let after = relative_residual(&places, nf, &values);
    Ok(Drift {
        cameras,
        seam_residual_before: before,
        seam_residual_after: after,
        places: places.len(),
        edge_points,
        rig: rotated(rig, &x),
    })
}
