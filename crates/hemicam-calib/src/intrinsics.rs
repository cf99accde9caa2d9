//! Camera intrinsics from checkerboard views (Zhang 2000, the method the paper cites
//! in §3): a homography per view, the closed-form intrinsics of the image of the
//! absolute conic, per-view poses from the homographies, then Levenberg–Marquardt over
//! fx, fy, cx, cy, k1, k2, p1, p2, k3 and every pose, minimising reprojection error —
//! the same model and objective as OpenCV's `calibrateCamera`.

use hemicam_core::camera::{Distortion, Intrinsics};
use hemicam_core::Pose;
use nalgebra::{DMatrix, DVector, Matrix3, Point2, Point3, Rotation3, Vector3};

use crate::lm;
use crate::CalibError;

pub use hemicam_core::board::Board;

/// The result of an intrinsic calibration.
#[derive(Clone, Debug)]
pub struct IntrinsicsCalibration {
    /// The calibrated camera.
    pub intrinsics: Intrinsics,
    /// RMS reprojection error over every used corner (px).
    pub rms_px: f64,
    /// Indices (into the views given) of the views used.
    pub views_used: Vec<usize>,
    /// RMS reprojection error of each used view (px).
    pub per_view_rms_px: Vec<f64>,
    /// `cam_from_board` of each used view.
    pub poses: Vec<Pose>,
    /// Views rejected as outliers, with the reason.
    pub rejected: Vec<(usize, String)>,
    /// Standard deviations of fx, fy, cx, cy, k1, k2, p1, p2, k3.
    pub std_devs: Option<[f64; 9]>,
}

/// The unit vector x minimising |M·x|: the eigenvector of MᵀM of the smallest
/// eigenvalue (the null space of a homogeneous least-squares problem).
fn smallest_eigenvector(m: &DMatrix<f64>) -> DVector<f64> {
    let e = (m.transpose() * m).symmetric_eigen();
    let (imin, _) = e
        .eigenvalues
        .iter()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |acc, (i, &v)| if v < acc.1 { (i, v) } else { acc },
        );
    e.eigenvectors.column(imin).into_owned()
}

/// Normalised DLT homography from board (x, y) to pixels.
fn homography(obj: &[Point3<f64>], img: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let norm = |pts: &[(f64, f64)]| {
        let n = pts.len() as f64;
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
        let d = pts
            .iter()
            .map(|p| ((p.0 - mx).powi(2) + (p.1 - my).powi(2)).sqrt())
            .sum::<f64>()
            / n;
        let s = std::f64::consts::SQRT_2 / d.max(1e-12);
        Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0)
    };
    let a: Vec<(f64, f64)> = obj.iter().map(|p| (p.x, p.y)).collect();
    let b: Vec<(f64, f64)> = img.iter().map(|p| (p.x, p.y)).collect();
    let (ta, tb) = (norm(&a), norm(&b));
    let mut m = DMatrix::zeros(2 * a.len(), 9);
    for (i, (p, q)) in a.iter().zip(&b).enumerate() {
        let pa = ta * Vector3::new(p.0, p.1, 1.0);
        let qb = tb * Vector3::new(q.0, q.1, 1.0);
        let (x, y, u, v) = (pa.x, pa.y, qb.x, qb.y);
        let r0 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let r1 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for k in 0..9 {
            m[(2 * i, k)] = r0[k];
            m[(2 * i + 1, k)] = r1[k];
        }
    }
    let h = smallest_eigenvector(&m);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let hm = tb.try_inverse()? * hn * ta;
    Some(hm / hm[(2, 2)])
}

/// Zhang's closed-form intrinsics (zero skew) from homographies.
fn zhang_intrinsics(hs: &[Matrix3<f64>]) -> Option<Matrix3<f64>> {
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (hi, hj) = (h.column(i), h.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut m = DMatrix::zeros(2 * hs.len() + 1, 6);
    for (k, h) in hs.iter().enumerate() {
        let v12 = v(h, 0, 1);
        let v11 = v(h, 0, 0);
        let v22 = v(h, 1, 1);
        for c in 0..6 {
            m[(2 * k, c)] = v12[c];
            m[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    // Zero skew: B12 = 0.
    m[(2 * hs.len(), 1)] = 1.0;
    let b = smallest_eigenvector(&m);
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha = (lambda / b11).sqrt();
    let beta = (lambda * b11 / den).sqrt();
    let u0 = -b13 * alpha * alpha / lambda;
    let k = Matrix3::new(alpha, 0.0, u0, 0.0, beta, v0, 0.0, 0.0, 1.0);
    k.iter().all(|x| x.is_finite()).then_some(k)
}

/// `cam_from_board` from a homography and K.
fn pose_from_homography(h: &Matrix3<f64>, k: &Matrix3<f64>) -> Option<Pose> {
    let kinv = k.try_inverse()?;
    let mut h1 = kinv * h.column(0);
    let mut h2 = kinv * h.column(1);
    let mut h3 = kinv * h.column(2);
    let s = 1.0 / h1.norm();
    if h3.z * s < 0.0 {
        // The board must be in front of the camera.
        h1 = -h1;
        h2 = -h2;
        h3 = -h3;
    }
    let r1 = h1 * s;
    let r2 = h2 * s;
    let r3 = r1.cross(&r2);
    let m = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        r = -r;
    }
    Some(Pose {
        rotation: Rotation3::from_matrix_unchecked(r),
        translation: h3 * s,
    })
}

fn project(k: &Intrinsics, pose: &Pose, p: &Point3<f64>) -> Point2<f64> {
    let pc = pose.transform_point(p);
    let z = if pc.z.abs() < 1e-9 { 1e-9 } else { pc.z };
    k.pixel_from_normalized(nalgebra::Vector2::new(pc.x / z, pc.y / z))
}

const NI: usize = 9;

fn unpack(x: &DVector<f64>, width: u32, height: u32, views: usize) -> (Intrinsics, Vec<Pose>) {
    let k = Intrinsics {
        width,
        height,
        fx: x[0],
        fy: x[1],
        cx: x[2],
        cy: x[3],
        dist: Distortion::from_array([x[4], x[5], x[6], x[7], x[8]]),
    };
    let poses = (0..views)
        .map(|v| {
            let o = NI + 6 * v;
            Pose {
                rotation: Rotation3::new(Vector3::new(x[o], x[o + 1], x[o + 2])),
                translation: Vector3::new(x[o + 3], x[o + 4], x[o + 5]),
            }
        })
        .collect();
    (k, poses)
}

fn refine(
    k0: &Intrinsics,
    poses0: &[Pose],
    obj: &[Point3<f64>],
    views: &[&Vec<Point2<f64>>],
) -> (Intrinsics, Vec<Pose>, lm::LmResult) {
    let mut x = vec![k0.fx, k0.fy, k0.cx, k0.cy];
    x.extend_from_slice(&k0.dist.to_array());
    let mut steps = vec![1e-4, 1e-4, 1e-4, 1e-4, 1e-7, 1e-7, 1e-8, 1e-8, 1e-7];
    for p in poses0 {
        x.extend_from_slice(p.rotation.scaled_axis().as_slice());
        x.extend_from_slice(p.translation.as_slice());
        steps.extend_from_slice(&[1e-7, 1e-7, 1e-7, 1e-5, 1e-5, 1e-5]);
    }
    let (w, h) = (k0.width, k0.height);
    let n = views.len();
    let res = lm::minimize(DVector::from_vec(x), &steps, 100, |x, out| {
        out.clear();
        let (k, poses) = unpack(x, w, h, n);
        for (pose, pts) in poses.iter().zip(views) {
            for (p, q) in obj.iter().zip(pts.iter()) {
                let r = project(&k, pose, p) - q;
                out.push(r.x);
                out.push(r.y);
            }
        }
    });
    let (k, poses) = unpack(&res.params, w, h, n);
    (k, poses, res)
}

fn view_rms(k: &Intrinsics, pose: &Pose, obj: &[Point3<f64>], pts: &[Point2<f64>]) -> f64 {
    let s: f64 = obj
        .iter()
        .zip(pts)
        .map(|(p, q)| (project(k, pose, p) - q).norm_squared())
        .sum();
    (s / obj.len() as f64).sqrt()
}

/// Calibrates a camera of `width × height` pixels from the detected corners of each
/// view (row by row, as [`crate::corners::find_chessboard`] returns them). Views whose
/// reprojection error is an outlier (above 1 px and three times the median) are
/// rejected and the calibration is repeated without them.
pub fn calibrate(
    width: u32,
    height: u32,
    board: &Board,
    views: &[Vec<Point2<f64>>],
) -> Result<IntrinsicsCalibration, CalibError> {
    let obj = board.object_points();
    if let Some((i, v)) = views.iter().enumerate().find(|(_, v)| v.len() != obj.len()) {
        return Err(CalibError::Board(format!(
            "view {i} has {} corners, the board {}",
            v.len(),
            obj.len()
        )));
    }
    let mut used: Vec<usize> = (0..views.len()).collect();
    let mut rejected = Vec::new();
    loop {
        if used.len() < 3 {
            return Err(CalibError::TooFewViews {
                usable: used.len(),
                needed: 3,
            });
        }
        let vs: Vec<&Vec<Point2<f64>>> = used.iter().map(|&i| &views[i]).collect();
        let hs: Vec<Matrix3<f64>> = vs
            .iter()
            .map(|v| homography(&obj, v))
            .collect::<Option<_>>()
            .ok_or_else(|| CalibError::Board("a view's homography is degenerate".into()))?;
        let kz = zhang_intrinsics(&hs).ok_or(CalibError::IllConditioned(
            "the views do not determine the intrinsics (are all boards parallel to the sensor?)"
                .into(),
        ))?;
        let poses: Vec<Pose> = hs
            .iter()
            .map(|h| pose_from_homography(h, &kz))
            .collect::<Option<_>>()
            .ok_or_else(|| CalibError::IllConditioned("cannot recover a board pose".into()))?;
        let k0 = Intrinsics {
            width,
            height,
            fx: kz[(0, 0)],
            fy: kz[(1, 1)],
            cx: kz[(0, 2)],
            cy: kz[(1, 2)],
            dist: Distortion::NONE,
        };
        let (k, poses, res) = refine(&k0, &poses, &obj, &vs);
        let per_view: Vec<f64> = poses
            .iter()
            .zip(&vs)
            .map(|(p, v)| view_rms(&k, p, &obj, v))
            .collect();
        let mut sorted = per_view.clone();
        sorted.sort_by(|a, b| a.total_cmp(b));
        let median = sorted[sorted.len() / 2];
        let (worst, worst_err) =
            per_view.iter().enumerate().fold(
                (0, 0.0f64),
                |acc, (i, &e)| if e > acc.1 { (i, e) } else { acc },
            );
        if worst_err > 1.0 && worst_err > 3.0 * median {
            rejected.push((
                used[worst],
                format!("reprojection error {worst_err:.2} px, median {median:.2} px"),
            ));
            used.remove(worst);
            continue;
        }
        let rms = (res.cost / (obj.len() * vs.len()) as f64).sqrt();
        if res.rcond() < 1e-14 {
            return Err(CalibError::IllConditioned(format!(
                "the intrinsics are not determined by these views (reciprocal condition {:.1e})",
                res.rcond()
            )));
        }
        let std_devs = res.std_devs().map(|s| {
            let mut a = [0.0; 9];
            a.copy_from_slice(&s.as_slice()[..9]);
            a
        });
        return Ok(IntrinsicsCalibration {
            intrinsics: k,
            rms_px: rms,
            views_used: used,
            per_view_rms_px: per_view,
            poses,
            rejected,
            std_devs,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn views_at(poses: &[Pose], k: &Intrinsics, board: &Board) -> Vec<Vec<Point2<f64>>> {
        poses
            .iter()
            .map(|p| {
                board
                    .object_points()
                    .iter()
                    .map(|o| project(k, p, o))
                    .collect()
            })
            .collect()
    }

    #[test]
    fn exact_corners_give_exact_intrinsics() {
        let k = Intrinsics {
            dist: Distortion {
                k1: -0.2,
                k2: 0.05,
                p1: 0.001,
                p2: -0.0005,
                k3: 0.0,
            },
            ..Intrinsics::centred(640, 480, 540.0)
        };
        let board = Board {
            cols: 9,
            rows: 6,
            square_mm: 25.0,
        };
        let poses: Vec<Pose> = (0..8)
            .map(|i| {
                let a = i as f64 * 0.7;
                Pose {
                    rotation: Rotation3::from_euler_angles(0.4 * a.cos(), 0.4 * a.sin(), 0.1 * a),
                    translation: Vector3::new(
                        -100.0 + 10.0 * a.sin(),
                        -60.0,
                        420.0 + 20.0 * a.cos(),
                    ),
                }
            })
            .collect();
        let cal = calibrate(640, 480, &board, &views_at(&poses, &k, &board)).unwrap();
        let g = cal.intrinsics;
        assert!(cal.rms_px < 1e-6, "{}", cal.rms_px);
        assert!(
            (g.fx - k.fx).abs() < 1e-4
                && (g.cy - k.cy).abs() < 1e-4
                && (g.dist.k1 - k.dist.k1).abs() < 1e-6
        );
    }

    #[test]
    fn fronto_parallel_views_are_refused_as_poorly_conditioned() {
        // Boards parallel to the sensor, only translated: the focal length is not
        // determined (Zhang's degenerate case), and hemicam must say so.
        let k = Intrinsics::centred(640, 480, 540.0);
        let board = Board {
            cols: 9,
            rows: 6,
            square_mm: 25.0,
        };
        let poses: Vec<Pose> = (0..5)
            .map(|i| Pose {
                rotation: Rotation3::identity(),
                translation: Vector3::new(-100.0 + 5.0 * i as f64, -60.0 + 3.0 * i as f64, 450.0),
            })
            .collect();
        let e = calibrate(640, 480, &board, &views_at(&poses, &k, &board)).unwrap_err();
        assert!(matches!(e, CalibError::IllConditioned(_)), "{e}");
    }
}
