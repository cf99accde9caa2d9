//! Camera placement from the images of the mirror edges (paper §3, optics §4).
//!
//! An image line l (in normalised, undistorted coordinates) back-projects to the plane
//! lᵀ·X = 0 in the camera frame. A mirror edge P + s·D (rig frame) lies in that plane
//! for every s exactly when lᵀ·R·D = 0 (eq. 9: the rotation alone) and
//! lᵀ·(R·P + S) = 0 (eq. 10: linear in the translation once R is known), with
//! cam_from_rig = [R | S]. A side camera sees its face's top and two side edges (and
//! here also the bottom one), the centre camera the N top edges: enough for the three
//! rotation angles and then the three translations. hemicam solves (9) by
//! Gauss–Newton from the ideal orientation, (10) by linear least squares, then refines
//! all six together on every edge point (distance to the projected edge), which is the
//! maximum-likelihood answer for the measured points.

use hemicam_core::image::Image;
use hemicam_core::rig::{CameraRole, MirrorEdge, Rig};
use hemicam_core::Pose;
use nalgebra::{DVector, Matrix3, Point2, Point3, Rotation3, Vector2, Vector3};

use crate::edges::{canny, EdgePoint};

use crate::lm;
use crate::CalibError;

/// A fitted mirror edge.
#[derive(Clone, Debug)]
pub struct FittedEdge {
    /// Which edge.
    pub edge: MirrorEdge,
    /// Its line in normalised, undistorted coordinates: a·x + b·y + c = 0, a² + b² = 1.
    pub line: Vector3<f64>,
    /// Edge points (normalised, undistorted) used.
    pub points: Vec<Point2<f64>>,
}

/// What the placement found.
#[derive(Clone, Debug)]
pub struct Placement {
    /// Camera index.
    pub camera: usize,
    /// The camera's estimated pose.
    pub rig_from_cam: Pose,
    /// The edges that were fitted.
    pub edges: Vec<FittedEdge>,
    /// RMS distance of the edge points from the projected edges (px).
    pub residual_px: f64,
    /// Reciprocal condition number of the final 6-parameter solve.
    pub rcond: f64,
    /// What the fit itself implies of its error, at 95 % confidence: the rotation angle
    /// from the truth that 95 % of placements stay within (degrees; [`fit_uncertainty`]).
    pub rotation_uncertainty_deg: f64,
    /// The same for the camera centre's distance from the truth (mm).
    pub position_uncertainty_mm: f64,
    /// The covariance behind the bounds, of a rotation vector and a translation applied
    /// to `cam_from_rig` (rad, mm), as [`fit_uncertainty`] takes it; `None` where the
    /// solve was singular.
    pub covariance: Option<nalgebra::Matrix6<f64>>,
}

/// Project a rig-frame point with a pose and intrinsics (distorted pixels).
fn project(rig: &Rig, index: usize, cam_from_rig: &Pose, p: &Point3<f64>) -> Option<Point2<f64>> {
    let pc = cam_from_rig.transform_point(p);
    rig.cameras[index].intrinsics.project(&pc.coords)
}

/// The edges a camera should see, with their 3-D segments.
fn candidate_edges(
    rig: &Rig,
    index: usize,
    pose: &Pose,
) -> Vec<(MirrorEdge, Point3<f64>, Point3<f64>)> {
    let mut r = rig.clone();
    r.cameras[index].rig_from_cam = *pose;
    r.visible_edges(index)
        .into_iter()
        .map(|e| {
            let (a, b) = r.seen_edge_segment(index, e);
            (e, a, b)
        })
        .collect()
}

/// Distance from a point to a segment.
fn seg_dist(p: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// Total-least-squares line through points.
fn fit_line(pts: &[Point2<f64>]) -> Vector3<f64> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = p.coords - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // Normal = eigenvector of the smaller eigenvalue of the scatter matrix.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let normal = Vector2::new(-theta.sin(), theta.cos());
    Vector3::new(normal.x, normal.y, -normal.dot(&c))
}

/// RANSAC, then least squares on the inliers (threshold in normalised units).
fn robust_line(pts: &[Point2<f64>], threshold: f64) -> Option<(Vector3<f64>, Vec<Point2<f64>>)> {
    if pts.len() < 10 {
        return None;
    }
    let mut best: Vec<usize> = Vec::new();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    for _ in 0..200 {
        let (i, j) = (next(pts.len()), next(pts.len()));
        if i == j || (pts[i] - pts[j]).norm() < 1e-9 {
            continue;
        }
        let l = fit_line(&[pts[i], pts[j]]);
        let inl: Vec<usize> = (0..pts.len())
            .filter(|&k| (l.x * pts[k].x + l.y * pts[k].y + l.z).abs() < threshold)
            .collect();
        if inl.len() > best.len() {
            best = inl;
        }
    }
    if best.len() < 10 {
        return None;
    }
    let mut inliers: Vec<Point2<f64>> = best.iter().map(|&k| pts[k]).collect();
    let mut l = fit_line(&inliers);
    for _ in 0..3 {
        inliers = pts
            .iter()
            .copied()
            .filter(|p| (l.x * p.x + l.y * p.y + l.z).abs() < threshold)
            .collect();
        if inliers.len() < 10 {
            return None;
        }
        l = fit_line(&inliers);
    }
    Some((l, inliers))
}

/// Associates edge points with the projected mirror edges and fits each edge's line.
pub(crate) fn fit_edges(
    rig: &Rig,
    index: usize,
    pose: &Pose,
    points: &[EdgePoint],
    radius_px: f64,
) -> Vec<FittedEdge> {
    let k = rig.cameras[index].intrinsics;
    let cam_from_rig = pose.inverse();
    let mut polylines = Vec::new();
    for (edge, a, b) in candidate_edges(rig, index, pose) {
        // Skip the ends: the corners, where two edges meet.
        let pts: Vec<Point2<f64>> = (0..=60)
            .map(|i| 0.06 + 0.88 * i as f64 / 60.0)
            .filter_map(|t| project(rig, index, &cam_from_rig, &(a + (b - a) * t)))
            .collect();
        if pts.len() > 2 {
            polylines.push((edge, pts));
        }
    }
    let mut assigned: Vec<Vec<Point2<f64>>> = vec![Vec::new(); polylines.len()];
    for p in points {
        let mut best = (f64::INFINITY, usize::MAX);
        for (i, (_, poly)) in polylines.iter().enumerate() {
            for w in poly.windows(2) {
                let d = seg_dist(&p.pos, &w[0], &w[1]);
                if d < best.0 {
                    let dir = (w[1] - w[0]).normalize();
                    // The gradient must be across the edge.
                    if (p.normal.x * dir.x + p.normal.y * dir.y).abs() < 0.34 {
                        best = (d, i);
                    }
                }
            }
        }
        if best.0 < radius_px {
            if let Some(n) = k.normalized_from_pixel(p.pos) {
                assigned[best.1].push(Point2::from(n));
            }
        }
    }
    let threshold = 1.5 / k.fx;
    polylines
        .iter()
        .zip(assigned)
        .filter_map(|((edge, _), pts)| {
            robust_line(&pts, threshold).and_then(|(line, inliers)| {
                (inliers.len() >= 30).then_some(FittedEdge {
                    edge: *edge,
                    line,
                    points: inliers,
                })
            })
        })
        .collect()
}

/// Eq. (9) by Gauss–Newton on the rotation, then eq. (10) for the translation.
fn solve_9_10(rig: &Rig, index: usize, edges: &[FittedEdge], start: &Pose) -> Pose {
    // The edges as seen from where the camera is estimated to stand (which edge of the
    // opening bounds the centre camera's view depends on it): line and ends, and the
    // edge's direction.
    let rig_from_cam = start.inverse();
    let segs: Vec<(Vector3<f64>, Point3<f64>, Point3<f64>)> = edges
        .iter()
        .map(|e| {
            let (a, b) = rig.seen_edge_segment_from(index, e.edge, &rig_from_cam);
            (e.line, a, b)
        })
        .collect();
    let dirs: Vec<Vector3<f64>> = segs.iter().map(|(_, a, b)| (b - a).normalize()).collect();
    let mut r = start.rotation;
    for _ in 0..20 {
        // Residual lᵀ·R·D; R = exp([ω]×)·R₀ gives ∂/∂ω = lᵀ·[ω × (R₀D)] = (R₀D × l)ᵀ·ω.
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for ((l, _, _), d) in segs.iter().zip(&dirs) {
            let rd = r * d;
            let res = l.dot(&rd);
            let j = rd.cross(l);
            jtj += j * j.transpose();
            jtr += j * res;
        }
        let Some(step) = jtj.try_inverse().map(|inv| -(inv * jtr)) else {
            break;
        };
        r = Rotation3::new(step) * r;
        if step.norm() < 1e-13 {
            break;
        }
    }
    // lᵀ·S = −lᵀ·R·P for both ends of each edge.
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (l, a, b) in &segs {
        for p in [a, b] {
            ata += l * l.transpose();
            atb += l * (-l.dot(&(r * p.coords)));
        }
    }
    let s = ata
        .try_inverse()
        .map(|inv| inv * atb)
        .unwrap_or(start.translation);
    Pose {
        rotation: r,
        translation: s,
    }
}

/// The joint refinement: every edge point's distance to its projected edge line. Also
/// returns the edges' dispersion: Σₑ nₑ·r̄ₑ² / (E·σ̂²), the edges' mean residuals r̄ₑ
/// (over their nₑ points) against what independent point errors of the residual
/// variance σ̂² would leave (1 when they are independent; more when an edge's points
/// err together, as blur and mixing make them).
fn refine(
    rig: &Rig,
    index: usize,
    edges: &[FittedEdge],
    start: &Pose,
) -> (Pose, lm::LmResult, f64) {
    let rig_from_cam = start.inverse();
    let segs: Vec<(Point3<f64>, Point3<f64>)> = edges
        .iter()
        .map(|e| rig.seen_edge_segment_from(index, e.edge, &rig_from_cam))
        .collect();
    let unpack = |x: &DVector<f64>| Pose {
        rotation: Rotation3::new(Vector3::new(x[0], x[1], x[2])) * start.rotation,
        translation: start.translation + Vector3::new(x[3], x[4], x[5]),
    };
    let res = lm::minimize(
        DVector::zeros(6),
        &[1e-7, 1e-7, 1e-7, 1e-5, 1e-5, 1e-5],
        50,
        |x, out| {
            out.clear();
            let p = unpack(x);
            for (e, (a, b)) in edges.iter().zip(&segs) {
                let m = p
                    .transform_point(a)
                    .coords
                    .cross(&p.transform_point(b).coords);
                let n = (m.x * m.x + m.y * m.y).sqrt().max(1e-300);
                for q in &e.points {
                    out.push((m.x * q.x + m.y * q.y + m.z) / n);
                }
            }
        },
    );
    let dispersion = edge_dispersion(edges, &res);
    (unpack(&res.params), res, dispersion)
}

/// The edges' dispersion of a fit whose residuals are the edges' points in order:
/// Σₑ nₑ·r̄ₑ² / (E·σ̂²), see [`refine`].
pub(crate) fn edge_dispersion(edges: &[FittedEdge], res: &lm::LmResult) -> f64 {
    let r = &res.final_residuals;
    let mut at = 0;
    let mut excess = 0.0;
    for e in edges {
        let n = e.points.len();
        let mean = r[at..at + n].iter().sum::<f64>() / n.max(1) as f64;
        excess += n as f64 * mean * mean;
        at += n;
    }
    excess / (edges.len().max(1) as f64 * res.residual_variance().max(1e-300))
}

/// Estimates camera `index`'s pose from an image of its lit mirror face (linear
/// intensities, the camera's own pixel grid), starting from its pose in `rig`. Where
/// the rig records the standard deviations of the camera's intrinsics
/// (`Camera::intrinsics_sd_px`), the 95 % bounds take them in
/// ([`add_intrinsics_uncertainty`]).
pub fn estimate_placement(
    rig: &Rig,
    index: usize,
    image: &Image<f32>,
) -> Result<Placement, CalibError> {
    let cam = &rig.cameras[index];
    let k = cam.intrinsics;
    if (image.width, image.height) != (k.width, k.height) {
        return Err(CalibError::Board(format!(
            "{}: the image is {}×{}, the camera {}×{}",
            cam.name, image.width, image.height, k.width, k.height
        )));
    }
    // Rough edges from Canny on a smoothed image, then each point moved to the mid
    // level between the lit mirror and the dark surround (α = ½, the geometric edge).
    let rough = canny(image, 2.0, 0.06, 0.15);
    let mut sorted: Vec<f64> = image.data.iter().map(|&v| v as f64).collect();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let dark = sorted[sorted.len() / 20];
    let p99 = sorted[(sorted.len() - 1) * 99 / 100];
    let bright_values: Vec<f64> = sorted.iter().copied().filter(|&v| v >= 0.8 * p99).collect();
    let bright = bright_values[bright_values.len() / 2];
    if bright - dark <= 0.0 {
        return Err(CalibError::TooFewEdges {
            camera: cam.name.clone(),
            found: 0,
            needed: 3,
        });
    }
    let points = crate::edges::refine_to_level(image, &rough, 0.5 * (bright + dark), 30.0);
    let needed = match cam.role {
        CameraRole::Centre => 3,
        CameraRole::Side { .. } => 3,
    };
    let mut cam_from_rig = cam.rig_from_cam.inverse();
    let mut edges = Vec::new();
    for radius in [45.0, 15.0, 6.0] {
        edges = fit_edges(rig, index, &cam_from_rig.inverse(), &points, radius);
        if edges.len() < needed {
            return Err(CalibError::TooFewEdges {
                camera: cam.name.clone(),
                found: edges.len(),
                needed,
            });
        }
        cam_from_rig = solve_9_10(rig, index, &edges, &cam_from_rig);
        let (p, _, _) = refine(rig, index, &edges, &cam_from_rig);
        cam_from_rig = p;
    }
    let (p, res, dispersion) = refine(rig, index, &edges, &cam_from_rig);
    let n_points: usize = edges.iter().map(|e| e.points.len()).sum();
    let residual_px = (res.cost / n_points as f64).sqrt() * k.fx;
    let rcond = res.rcond();
    if rcond < 1e-10 {
        return Err(CalibError::IllConditioned(format!(
            "{}: the {} edges found do not determine the pose (reciprocal condition {rcond:.1e})",
            cam.name,
            edges.len()
        )));
    }
    let covariance = res.covariance().map(|c| {
        let c6: nalgebra::Matrix6<f64> = c.fixed_view::<6, 6>(0, 0).into_owned();
        c6 * dispersion.max(1.0)
    });
    let mut placement = Placement {
        camera: index,
        rig_from_cam: p.inverse(),
        edges,
        residual_px,
        rcond,
        rotation_uncertainty_deg: f64::INFINITY,
        position_uncertainty_mm: f64::INFINITY,
        covariance,
    };
    add_edge_model_uncertainty(rig, &mut placement, EDGE_MODEL_SD_PX);
    if let Some(sd) = cam.intrinsics_sd_px {
        add_intrinsics_uncertainty(rig, &mut placement, sd);
    }
    Ok(placement)
}

/// How far (px, one standard deviation) the edge locator's level crossing lies from a
/// mirror edge's true image on noise-free renders: each edge's points err together
/// by up to 0.02 px (64-sample renders of the prototype through f/2 lenses, every edge
/// against the true pose), which no residual shows. Of the six parameters, the centre
/// camera's trade of translation against rotation takes it up most: without this
/// floor its true errors (up to 0.030° / 0.046 mm) lay within the fit's 95 % bounds
/// only 17 times of 20.
pub const EDGE_MODEL_SD_PX: f64 = 0.01;

/// Widens a placement's covariance by an error common to all the points of each edge:
/// each edge in turn has its points moved by `sd_px` along its normal, the pose is
/// refined from them, and the pose's shift δ adds δδᵀ (the edges' offsets taken as
/// independent). Used by [`estimate_placement`] with [`EDGE_MODEL_SD_PX`].
fn add_edge_model_uncertainty(rig: &Rig, placement: &mut Placement, sd_px: f64) {
    let Some(mut cov) = placement.covariance else {
        return;
    };
    let index = placement.camera;
    let shift = sd_px / rig.cameras[index].intrinsics.fx;
    let cam_from_rig = placement.rig_from_cam.inverse();
    for moved in 0..placement.edges.len() {
        let mut edges = placement.edges.clone();
        let e = &mut edges[moved];
        let normal = Vector2::new(e.line.x, e.line.y) * shift;
        for q in &mut e.points {
            *q += normal;
        }
        cov += pose_shift_outer(rig, index, &edges, &cam_from_rig);
    }
    placement.covariance = Some(cov);
    (
        placement.rotation_uncertainty_deg,
        placement.position_uncertainty_mm,
    ) = fit_uncertainty(Some(cov), &cam_from_rig);
}

/// δδᵀ for the shift δ (a rotation vector and a translation, as the covariance's) of
/// the pose refined from `edges` against `cam_from_rig`.
fn pose_shift_outer(
    rig: &Rig,
    index: usize,
    edges: &[FittedEdge],
    cam_from_rig: &Pose,
) -> nalgebra::Matrix6<f64> {
    let (shifted, _, _) = refine(rig, index, edges, cam_from_rig);
    let dr = (shifted.rotation * cam_from_rig.rotation.inverse()).scaled_axis();
    let dt = shifted.translation - cam_from_rig.translation;
    let d = nalgebra::Vector6::new(dr.x, dr.y, dr.z, dt.x, dt.y, dt.z);
    d * d.transpose()
}

/// Widens a placement's 95 % bounds by the error of the intrinsics it was read with:
/// `sd` the standard deviations of fx, fy, cx, cy (px; from the checkerboard
/// calibration, [`crate::intrinsics::IntrinsicsCalibration::std_devs`]). Each is
/// propagated on its own (their correlations are not kept): the edge points are read
/// again with that parameter moved by one standard deviation, the pose refined from
/// them, and the pose's shift δ adds δδᵀ to the fit's covariance. A principal point
/// 0.5 px off turns a side camera by about 0.05°, more than its fit's own bound from
/// 8 frames, so without this the bounds hold only where the intrinsics are exact.
pub fn add_intrinsics_uncertainty(rig: &Rig, placement: &mut Placement, sd: [f64; 4]) {
    let Some(mut cov) = placement.covariance else {
        return;
    };
    let index = placement.camera;
    let k = rig.cameras[index].intrinsics;
    let cam_from_rig = placement.rig_from_cam.inverse();
    for (i, s) in sd.iter().enumerate() {
        if !s.is_finite() || *s == 0.0 {
            continue;
        }
        let mut moved = k;
        match i {
            0 => moved.fx += s,
            1 => moved.fy += s,
            2 => moved.cx += s,
            _ => moved.cy += s,
        }
        // The same pixels, read as normalised points with the moved intrinsics.
        let edges: Vec<FittedEdge> = placement
            .edges
            .iter()
            .map(|e| FittedEdge {
                points: e
                    .points
                    .iter()
                    .filter_map(|q| {
                        let px = k.project(&Vector3::new(q.x, q.y, 1.0))?;
                        let ray = moved.ray_from_pixel(px)?;
                        Some(Point2::new(ray.x / ray.z, ray.y / ray.z))
                    })
                    .collect(),
                ..e.clone()
            })
            .collect();
        cov += pose_shift_outer(rig, index, &edges, &cam_from_rig);
    }
    placement.covariance = Some(cov);
    (
        placement.rotation_uncertainty_deg,
        placement.position_uncertainty_mm,
    ) = fit_uncertainty(Some(cov), &cam_from_rig);
}

/// The 95 % bounds of the rotation angle (degrees) and of the camera centre's position
/// (mm) that a covariance of the six parameters (a rotation vector and a translation of
/// `cam_from_rig`) implies. The fit's own is C = σ̂²·(JᵀJ)⁻¹ from the refinement, σ̂²
/// the residual variance, scaled up by the edges' dispersion where it exceeds 1 (the
/// points of an edge that err together count as fewer measurements: a quasi-likelihood
/// dispersion at the level of the edges). The centre c = −Rᵀt moves by
/// −Rᵀ(δt + [t]ₓ·δr) to first order. Each bound is the radius holding 95 % of a 3-D
/// Gaussian with that covariance, taken for the conservative isotropic case of its
/// largest eigenvalue (χ²₃ at 95 %: 7.81).
fn fit_uncertainty(cov: Option<nalgebra::Matrix6<f64>>, cam_from_rig: &Pose) -> (f64, f64) {
    let Some(cov) = cov else {
        return (f64::INFINITY, f64::INFINITY);
    };
    let rot: nalgebra::Matrix3<f64> = cov.fixed_view::<3, 3>(0, 0).into_owned();
    let t = cam_from_rig.translation;
    let skew = t.cross_matrix();
    let rt = cam_from_rig.rotation.matrix().transpose();
    // ∂c/∂(δr, δt) = −Rᵀ·[ [t]ₓ  I ].
    let mut jc = nalgebra::Matrix3x6::<f64>::zeros();
    jc.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-rt * skew));
    jc.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rt));
    let pos = jc * cov * jc.transpose();
    (bound_95(&rot).to_degrees(), bound_95(&pos))
}

/// The radius holding 95 % of a 3-D Gaussian with covariance `cov`, taken for the
/// conservative isotropic case of its largest eigenvalue (χ²₃ at 95 %: 7.815).
pub(crate) fn bound_95(cov: &nalgebra::Matrix3<f64>) -> f64 {
    const CHI2_3_95: f64 = 7.815;
    let largest = cov
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .fold(0.0f64, f64::max);
    (CHI2_3_95 * largest).sqrt()
}

/// A camera on its mount, for [`move_and_measure`]: it takes pictures of its lit mirror
/// face and can be moved (a translation stage, or the simulator's rig).
pub trait Mount {
    /// An image of the lit mirror face (linear intensities, the camera's pixel grid);
    /// `round` counts the pictures taken (0 before the move).
    fn picture(&mut self, round: u32) -> Result<Image<f32>, CalibError>;
    /// Moves the camera by `by` (rig frame, mm).
    fn translate(&mut self, by: Vector3<f64>);
}

/// What one camera's move-and-measure loop found.
#[derive(Clone, Debug)]
pub struct MoveAndMeasure {
    /// The pose measured before the move.
    pub before: Placement,
    /// How the camera was moved (rig frame, mm): minus the measured offset from its
    /// ideal position.
    pub moved_by: Vector3<f64>,
    /// The pose measured after it.
    pub after: Placement,
}

/// The paper's placement loop (§3, Table 1) for camera `index` of the calibrated `rig`:
/// measure the pose from the mirror's edges, move the camera by the measured offset
/// from its ideal position (positions only: the orientation is left as mounted, as in
/// the paper), and measure again.
pub fn move_and_measure(
    rig: &Rig,
    index: usize,
    mount: &mut impl Mount,
) -> Result<MoveAndMeasure, CalibError> {
    let before = estimate_placement(rig, index, &mount.picture(0)?)?;
    let moved_by = -(before.rig_from_cam.translation - rig.ideal_pose(index).translation);
    mount.translate(moved_by);
    let after = estimate_placement(rig, index, &mount.picture(1)?)?;
    Ok(MoveAndMeasure {
        before,
        moved_by,
        after,
    })
}

/// The Table 1 layout: orientation angles and position offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacementReport {
    /// Side cameras: (tilt, pan, roll) of the virtual camera — the tilt of its axis above
    /// the base plane, the azimuth of the axis from the face's, the roll about the axis
    /// from "image up toward +Z" (ideal: (θ, 0, 0)). Centre camera: rotation about the
    /// rig's X, Y, Z from the ideal orientation (ideal: (0, 0, 0)). Degrees.
    pub orientation_deg: [f64; 3],
    /// Position minus ideal position, mm: side cameras along (the face's outward normal,
    /// the face's horizontal tangent Z × n, Z); the centre camera along (X, Y, Z).
    pub offset_mm: [f64; 3],
    /// Rotation angle from the ideal orientation (degrees).
    pub rotation_error_deg: f64,
}

/// Expresses a pose of camera `index` in the layout of the paper's Table 1.
pub fn report(rig: &Rig, index: usize, rig_from_cam: &Pose) -> PlacementReport {
    let ideal = rig.ideal_pose(index);
    let d = rig_from_cam.translation - ideal.translation;
    let rotation_error_deg = (ideal.rotation.inverse() * rig_from_cam.rotation)
        .angle()
        .to_degrees();
    match rig.cameras[index].role {
        CameraRole::Centre => {
            let w = (rig_from_cam.rotation * ideal.rotation.inverse()).scaled_axis();
            PlacementReport {
                orientation_deg: [w.x.to_degrees(), w.y.to_degrees(), w.z.to_degrees()],
                offset_mm: [d.x, d.y, d.z],
                rotation_error_deg,
            }
        }
        CameraRole::Side { face } => {
            let plane = rig.prism.face_plane(face);
            let virt = plane.reflect_camera(rig_from_cam);
            let ideal_virt = rig.ideal_virtual_pose(index);
            let z = virt.axis(2);
            let tilt = z.z.clamp(-1.0, 1.0).asin().to_degrees();
            let u = rig.prism.face_direction(face);
            let pan = (u.x * z.y - u.y * z.x)
                .atan2(u.x * z.x + u.y * z.y)
                .to_degrees();
            let rel = ideal_virt.rotation.inverse() * virt.rotation;
            let m = rel.matrix();
            let roll = m[(1, 0)].atan2(m[(0, 0)]).to_degrees();
            let n = plane.normal;
            let t = Vector3::z().cross(&n).normalize();
            PlacementReport {
                orientation_deg: [tilt, pan, roll],
                offset_mm: [d.dot(&n), d.dot(&t), d.z],
                rotation_error_deg,
            }
        }
    }
}
