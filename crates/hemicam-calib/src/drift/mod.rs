//! Drift from ordinary video: the small rotations a camera takes from knocks and heat
//! after it was calibrated, estimated from the frames it records (beyond the paper,
//! which places the cameras with a lit mirror in the lab, §3). docs/drift.md explains
//! it.
//!
//! A camera that turns about its optical centre keeps its view of the scene's
//! directions through its mirror face (the cell's boundary in the panorama is where
//! the face's edge lies as seen from the camera's centre, which has not moved), but
//! maps them to other pixels. Two things show it:
//! - **The seams tear.** HEM's cells abut without overlap, so nothing can be matched
//!   between cameras, but an edge of the scene that crosses a seam must meet itself
//!   there. [`crossings`] finds such edges on both sides, outside the mixing bands, and
//!   measures how far apart their two halves reach the boundary. The tears fix the
//!   cameras relative to one another: a rotation of the whole rig leaves every seam
//!   intact.
//! - **The mirror edges move** in the camera's image by its rotation. In ordinary
//!   frames they show wherever the scene reflected inside the face and what lies
//!   beyond it differ (the dark flats around the centre camera's opening; the scene
//!   over the prism's corners and what lies below a side camera's face). Per camera
//!   and frame, Canny points moved to the middle level between their two sides are
//!   assigned to the edges as §3's placement does and pooled over the frames; the
//!   camera's rotation alone is fitted to them (with one common offset of all edges
//!   across themselves, which a rotation cannot make: it moves opposite edges the same
//!   way). That fixes each camera absolutely, where its edges are sharp: a wide
//!   aperture spreads them into mixing bands whose middle level is no longer the
//!   geometric edge ([`DriftOptions::max_edge_blur_px`]).
//!
//! Both are solved together by Gauss–Newton over the seven rotations (a rotation vector
//! ω per camera in the rig frame about its optical centre: rig_from_cam ←
//! exp(ω)·rig_from_cam, the convention of `simulate --perturb-rot-deg`). A camera with
//! sharp edges is pinned to what they say (the tears carry the scene's own small breaks,
//! 0.6–1.5 px RMS per seam on the lobby, the edges do not), and its bound is its edge
//! fit's; the others are placed by the tears (Huber weights) relative to them, each
//! held faintly (1°) to where it was so that what nothing measures shows as an
//! unbounded uncertainty. Where no camera's edges are sharp, the rig's mean rotation is
//! held as given and the answer says so ([`Drift::absolute`]). Still frames repeat one
//! measurement, so the tears count as one frame's worth however many frames there are.
//! A camera whose 95 % bound exceeds [`DriftOptions::max_uncertainty_deg`] is refused,
//! not returned.

mod crossings;

use hemicam_core::image::Image;
use hemicam_core::rig::{CameraRole, Rig};
use hemicam_core::Pose;
use nalgebra::{DVector, Point2, Rotation3, Vector3};

use crate::edges::{bilinear, canny, refine_to_local_level};
use crate::placement::{edge_dispersion, fit_edges, FittedEdge};
use crate::{lm, CalibError};

/// Margin (px) a sample keeps from its camera's image border.
const BORDER_PX: f64 = 3.0;
/// How much more a camera's sharp mirror edges weigh than their covariance says, in
/// the joint solve: they pin it.
const PIN: f64 = 1e6;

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
    /// Frames in which its mirror edges were found (0 where none shows: its seams
    /// alone place it).
    pub frames_used: usize,
}

/// What [`estimate_drift`] found.
#[derive(Clone, Debug)]
pub struct Drift {
    /// Per camera.
    pub cameras: Vec<CameraDrift>,
    /// RMS tear across the seams (px along them) with the rig as given.
    pub seam_residual_before: f64,
    /// The same with the estimated rotations.
    pub seam_residual_after: f64,
    /// Edge crossings of the seams measured (over all frames) at the end.
    pub tears: usize,
    /// Mirror-edge points used, over all cameras and frames.
    pub edge_points: usize,
    /// Whether some camera's sharp mirror edges fixed the rig's rotation as a whole;
    /// `false`: it is held as given, and the rotations are relative.
    pub absolute: bool,
    /// The cameras whose edges were too blurred to use, with their rise widths.
    pub blurred: Vec<String>,
    /// The rig with the rotations applied.
    pub rig: Rig,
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

/// Where direction `d` (from O) lands in camera k's image (its sensor plane, unbounded),
/// with its virtual camera's rotation `virt`.
fn project_dir(
    rig: &Rig,
    k: usize,
    virt: &Rotation3<f64>,
    d: &Vector3<f64>,
) -> Option<Point2<f64>> {
    let v = virt.inverse() * d;
    if v.z <= 0.0 {
        return None;
    }
    let v = match rig.cameras[k].role {
        CameraRole::Side { .. } => Vector3::new(-v.x, v.y, v.z),
        CameraRole::Centre => v,
    };
    rig.cameras[k].intrinsics.project(&v)
}

/// [`project_dir`], `None` off the image (with a margin).
fn pixel_of(rig: &Rig, k: usize, virt: &Rotation3<f64>, d: &Vector3<f64>) -> Option<Point2<f64>> {
    let i = &rig.cameras[k].intrinsics;
    let m = BORDER_PX;
    project_dir(rig, k, virt, d).filter(|p| {
        p.x >= m && p.y >= m && p.x <= i.width as f64 - 1.0 - m && p.y <= i.height as f64 - 1.0 - m
    })
}

/// How far (px) to either side of an edge point its two levels are read when it is
/// moved to their middle: just past a sharp edge's rise, so that the scene a little
/// further on (a pattern next to a mirror edge) does not set the level.
const LEVEL_REACH_PX: f64 = 5.0;
/// How far (px) to either side the levels of its rise width are read: past the
/// widest mixing band.
const EDGE_REACH_PX: f64 = 12.0;

/// Camera k's mirror edges in one frame (linear luminance), as [`fit_edges`] associates
/// its edge points with the rig's projected edges, with the 10–90 % rise width (px) of
/// each point's profile.
fn frame_edges(rig: &Rig, image: &Image<f32>, k: usize) -> (Vec<FittedEdge>, Vec<f64>) {
    let rough = canny(image, 1.5, 0.04, 0.1);
    let points = refine_to_local_level(image, &rough, LEVEL_REACH_PX, 0.5);
    let edges = fit_edges(rig, k, &rig.cameras[k].rig_from_cam, &points, 10.0);
    let k_px = &rig.cameras[k].intrinsics;
    // The edge points by pixel, to find the one each fitted point came from.
    let cell = |p: Point2<f64>| (p.x.floor() as i64, p.y.floor() as i64);
    let mut by_pixel: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (i, pt) in points.iter().enumerate() {
        by_pixel.entry(cell(pt.pos)).or_default().push(i);
    }
    let widths = edges
        .iter()
        .flat_map(|e| &e.points)
        .filter_map(|q| {
            let p = k_px.pixel_from_normalized(q.coords);
            let (cx, cy) = cell(p);
            let pt = (-1..=1)
                .flat_map(|dy| (-1..=1).map(move |dx| (cx + dx, cy + dy)))
                .filter_map(|c| by_pixel.get(&c))
                .flatten()
                .map(|&i| &points[i])
                .min_by(|a, b| {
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
    let n: usize = edges.iter().map(|e| e.points.len()).sum();
    let mut weights = vec![1.0f64; n];
    let mut x = DVector::zeros(4);
    let mut fit = None;
    // Tukey's biweight, re-estimated: scene edges that run next to a mirror edge
    // (within the line fit's 1.5 px) would pull it.
    for _ in 0..4 {
        let res = lm::minimize(x.clone(), &[2e-5, 2e-5, 2e-5, 1e-3], 50, |x, out| {
            out.clear();
            edge_residuals_k(rig, k, edges, &Vector3::new(x[0], x[1], x[2]), out);
            for (r, w) in out.iter_mut().zip(&weights) {
                *r = (*r - x[3]) * w;
            }
        });
        x = res.params.clone();
        let mut raw = Vec::with_capacity(n);
        edge_residuals_k(rig, k, edges, &Vector3::new(x[0], x[1], x[2]), &mut raw);
        let mut abs: Vec<f64> = raw.iter().map(|r| (r - x[3]).abs()).collect();
        abs.sort_unstable_by(f64::total_cmp);
        let c = 4.685 * (1.4826 * abs[abs.len() / 2]).max(0.05);
        for (w, r) in weights.iter_mut().zip(&raw) {
            let u = (r - x[3]) / c;
            *w = if u.abs() < 1.0 { 1.0 - u * u } else { 0.0 };
        }
        fit = Some(res);
    }
    let res = fit.expect("four rounds ran");
    let dispersion = edge_dispersion(edges, &res);
    (
        Vector3::new(res.params[0], res.params[1], res.params[2]),
        res,
        dispersion,
    )
}

/// Frames as cameras record them (per frame, every camera's interleaved 8-bit RGB on
/// its own pixel grid) as [`estimate_drift`] reads them: linear luminance (Rec. 709),
/// each camera's codes decoded through its own response.
pub fn luminance_frames(rig: &Rig, frames: &[Vec<Vec<u8>>]) -> Vec<Vec<Image<f32>>> {
    let tables: Vec<[f64; 256]> = rig
        .cameras
        .iter()
        .map(|c| c.photometric.response.decode8_table())
        .collect();
    frames
        .iter()
        .map(|frame| {
            frame
                .iter()
                .zip(&rig.cameras)
                .zip(&tables)
                .map(|((b, cam), t)| Image {
                    width: cam.intrinsics.width,
                    height: cam.intrinsics.height,
                    data: b
                        .chunks_exact(3)
                        .map(|p| {
                            (0.2126 * t[p[0] as usize]
                                + 0.7152 * t[p[1] as usize]
                                + 0.0722 * t[p[2] as usize]) as f32
                        })
                        .collect(),
                })
                .collect()
        })
        .collect()
}

/// The tears' RMS (px).
fn rms_tear(tears: &[crossings::Tear]) -> f64 {
    (tears
        .iter()
        .map(|t| (t.t_neg - t.t_pos).powi(2))
        .sum::<f64>()
        / tears.len().max(1) as f64)
        .sqrt()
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
    let nf = frames.len();
    // Each camera's own edges: a prior (its rotation and the inverse of its
    // covariance) where they are sharp.
    let mut x = DVector::zeros(3 * n);
    let mut priors: Vec<Option<nalgebra::Matrix3<f64>>> = vec![None; n];
    let mut frames_used = vec![0usize; n];
    let mut edge_points = 0;
    let mut blurred = Vec::new();
    // The widest edge blur: how far the mixing bands reach from the seams.
    let mut blur_px: f64 = 0.0;
    for k in 0..n {
        let (edges, used, blur) = camera_edges(rig, frames, k);
        frames_used[k] = used;
        blur_px = blur_px.max(blur.unwrap_or(0.0));
        if edges.len() < 3 {
            continue;
        }
        if let Some(b) = blur.filter(|&b| b > opts.max_edge_blur_px) {
            blurred.push(format!("{} {b:.1} px", rig.cameras[k].name));
            continue;
        }
        let (w, res, dispersion) = fit_rotation(rig, k, &edges);
        let Some(cov) = res.covariance() else {
            continue;
        };
        let c: nalgebra::Matrix3<f64> =
            cov.fixed_view::<3, 3>(0, 0).into_owned() * dispersion.max(1.0);
        let Some(info) = c.try_inverse() else {
            continue;
        };
        edge_points += edges.iter().map(|e| e.points.len()).sum::<usize>();
        x.fixed_rows_mut::<3>(3 * k).copy_from(&w);
        priors[k] = Some(info);
    }
    let start = x.clone();
    let absolute = priors.iter().any(|p| p.is_some());
    let all_pinned = priors.iter().all(|p| p.is_some());
    let grid = crossings::Grid::new(rig);
    let seams = crossings::seam_lines(rig, &grid);
    // Coarse to fine: the lines first well clear of what the drift moves, then as
    // near the boundary as the mixing bands allow. The tears before and after are
    // both measured on the fine lines, so that the two figures compare alike.
    let fine_gap = (blur_px.ceil() + 2.0).clamp(4.0, crossings::GAP_PX);
    let before = crossings::tears(rig, &grid, &seams, frames, &DVector::zeros(3 * n), fine_gap);
    let mut normal = nalgebra::DMatrix::<f64>::zeros(3 * n, 3 * n);
    let mut tear_count = vec![0usize; n];
    for iteration in 0..12 {
        let gap = if iteration < 4 {
            crossings::GAP_PX
        } else {
            fine_gap
        };
        let tears = crossings::tears(rig, &grid, &seams, frames, &x, gap);
        let rows: Vec<(f64, [f64; 6], usize, usize)> = tears
            .iter()
            .filter_map(|t| {
                let seam = &seams[t.seam];
                let j = crossings::tear_jacobian(rig, &grid, seam, t, &x)?;
                Some((t.t_neg - t.t_pos, j, seam.neg, seam.pos))
            })
            .collect();
        // A robust scale of the tears, then Huber weights; still frames repeat one
        // measurement, so the tears count as one frame's worth.
        let mut abs: Vec<f64> = rows.iter().map(|r| r.0.abs()).collect();
        abs.sort_unstable_by(f64::total_cmp);
        let sigma = abs.get(abs.len() / 2).map_or(1.0, |m| 1.4826 * m).max(0.05);
        let mut a = nalgebra::DMatrix::<f64>::zeros(3 * n, 3 * n);
        let mut b = DVector::<f64>::zeros(3 * n);
        tear_count = vec![0; n];
        for (r, j, neg, pos) in &rows {
            let w = (2.0 * sigma / r.abs().max(1e-12)).min(1.0) / (sigma * sigma * nf as f64);
            let idx = [
                3 * neg,
                3 * neg + 1,
                3 * neg + 2,
                3 * pos,
                3 * pos + 1,
                3 * pos + 2,
            ];
            for p in 0..6 {
                b[idx[p]] -= w * j[p] * r;
                for q in 0..6 {
                    a[(idx[p], idx[q])] += w * j[p] * j[q];
                }
            }
            tear_count[*neg] += 1;
            tear_count[*pos] += 1;
        }
        for (k, p) in priors.iter().enumerate() {
            // A camera with sharp edges keeps what they say (the seams' tears carry
            // the scene's own small breaks; the edges do not); every camera is held
            // faintly (1°) to where it was, so that what nothing measures shows as an
            // unbounded uncertainty rather than a singular solve.
            let info = p.map_or(nalgebra::Matrix3::zeros(), |i| i * PIN)
                + nalgebra::Matrix3::identity() / 1f64.to_radians().powi(2);
            let d = x.fixed_rows::<3>(3 * k) - start.fixed_rows::<3>(3 * k);
            let g = info * d;
            for p in 0..3 {
                b[3 * k + p] -= g[p];
                for q in 0..3 {
                    a[(3 * k + p, 3 * k + q)] += info[(p, q)];
                }
            }
        }
        let scale = (0..3 * n)
            .map(|i| a[(i, i)])
            .fold(0.0f64, f64::max)
            .max(1e-12);
        if !absolute {
            // Hold the rig's mean rotation (the seams cannot see it).
            let lambda = 1e3 * scale;
            let mean: Vector3<f64> = (0..n)
                .map(|k| x.fixed_rows::<3>(3 * k).into_owned())
                .sum::<Vector3<f64>>()
                / n as f64;
            for k in 0..n {
                for l in 0..n {
                    for p in 0..3 {
                        a[(3 * k + p, 3 * l + p)] += lambda / (n * n) as f64;
                    }
                }
                for p in 0..3 {
                    b[3 * k + p] -= lambda / n as f64 * mean[p];
                }
            }
        }
        normal = a.clone();
        let Some(chol) = a.cholesky() else {
            return Err(CalibError::IllConditioned(format!(
                "the seams' tears and the mirror edges do not determine every camera's rotation (edge crossings per camera {tear_count:?}; sharp mirror edges on {})",
                priors.iter().filter(|p| p.is_some()).count()
            )));
        };
        let step = chol.solve(&b);
        x += &step;
        // Every camera pinned to its edges: the tears measure, they do not move them.
        if all_pinned || (iteration >= 4 && step.amax() < 1e-8) {
            break;
        }
    }
    let after = crossings::tears(rig, &grid, &seams, frames, &x, fine_gap);
    let cov = normal.try_inverse().ok_or_else(|| {
        CalibError::IllConditioned(
            "the seams' tears and the mirror edges do not determine every camera's rotation".into(),
        )
    })?;
    let mut cameras = Vec::with_capacity(n);
    for k in 0..n {
        // A pinned camera's bound is its edges'; the others' the solve's.
        let c: nalgebra::Matrix3<f64> = match priors[k].and_then(|i| i.try_inverse()) {
            Some(c) => c,
            None => cov.fixed_view::<3, 3>(3 * k, 3 * k).into_owned(),
        };
        let bound = crate::placement::bound_95(&c).to_degrees();
        if bound.is_nan() || bound > opts.max_uncertainty_deg {
            return Err(CalibError::IllConditioned(format!(
                "{}: too little structure across its seams ({} edge crossings) and {} to tell its rotation (95 % bound {bound:.3}°, more than {}°)",
                rig.cameras[k].name,
                tear_count[k],
                if priors[k].is_some() { "its mirror edges" } else { "no sharp mirror edges" },
                opts.max_uncertainty_deg
            )));
        }
        cameras.push(CameraDrift {
            camera: k,
            rotation: Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]),
            uncertainty_deg: bound,
            frames_used: frames_used[k],
        });
    }
    Ok(Drift {
        cameras,
        seam_residual_before: rms_tear(&before),
        seam_residual_after: rms_tear(&after),
        tears: after.len(),
        edge_points,
        absolute,
        blurred,
        rig: rotated(rig, &x),
    })
}
