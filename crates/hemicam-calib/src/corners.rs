//! Checkerboard corners: ChESS detection and grid labelling by the `calib-targets`
//! crate, then hemicam's own sub-pixel refinement (the gradient-orthogonality method
//! of OpenCV's `cornerSubPix`: at a true corner every image gradient in the window is
//! orthogonal to the vector from the corner to its pixel).

use hemicam_core::image::Image;
use nalgebra::{Matrix2, Point2, Vector2};

use crate::CalibError;

#[inline]
fn sample(img: &Image<u8>, x: f64, y: f64) -> f64 {
    let (w, h) = (img.width as i64, img.height as i64);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (xi, yi) = (x0 as i64, y0 as i64);
    let at = |x: i64, y: i64| img.data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize] as f64;
    let top = at(xi, yi) * (1.0 - fx) + at(xi + 1, yi) * fx;
    let bottom = at(xi, yi + 1) * (1.0 - fx) + at(xi + 1, yi + 1) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Refines corner positions in a (2·half + 1)² window, OpenCV `cornerSubPix`-style,
/// for at most 40 iterations or until a step is below 0.001 px.
pub fn refine_corners(img: &Image<u8>, corners: &mut [Point2<f64>], half: i32) {
    let sigma2 = (half as f64).powi(2);
    for c in corners.iter_mut() {
        let start = *c;
        let mut q = *c;
        for _ in 0..40 {
            let mut g = Matrix2::zeros();
            let mut b = Vector2::zeros();
            for dy in -half..=half {
                for dx in -half..=half {
                    let (px, py) = (q.x + dx as f64, q.y + dy as f64);
                    let gx = 0.5 * (sample(img, px + 1.0, py) - sample(img, px - 1.0, py));
                    let gy = 0.5 * (sample(img, px, py + 1.0) - sample(img, px, py - 1.0));
                    let w = (-((dx * dx + dy * dy) as f64) / sigma2).exp();
                    let gg = Matrix2::new(gx * gx, gx * gy, gx * gy, gy * gy) * w;
                    g += gg;
                    b += gg * Vector2::new(px, py);
                }
            }
            let Some(inv) = g.try_inverse() else { break };
            let next = inv * b;
            let step = (next - q.coords).norm();
            q = Point2::from(next);
            if step < 1e-3 {
                break;
            }
        }
        // A refinement that runs away (no corner in the window) keeps the detection.
        if (q - start).norm() < half as f64 && q.x.is_finite() && q.y.is_finite() {
            *c = q;
        }
    }
}

/// Finds the `cols × rows` inner corners of a checkerboard, ordered row by row as
/// OpenCV orders them (up to the board's symmetry), refined to sub-pixel accuracy.
pub fn find_chessboard(
    img: &Image<u8>,
    cols: u32,
    rows: u32,
) -> Result<Vec<Point2<f64>>, CalibError> {
    use calib_targets_chessboard::{
        default_chess_config, detect_corner_frame, ChessboardDetector, ChessboardParams,
        GrayImageView,
    };
    let view = GrayImageView {
        width: img.width as usize,
        height: img.height as usize,
        data: &img.data,
    };
    let frame = detect_corner_frame(&view, &default_chess_config());
    let detector = ChessboardDetector::new(ChessboardParams::default())
        .map_err(|e| CalibError::Board(format!("detector configuration: {e:?}")))?;
    let det = detector
        .detect(&frame.corners)
        .ok_or_else(|| CalibError::Board("no checkerboard found".into()))?;
    let grid: std::collections::HashMap<(i64, i64), Point2<f64>> = det
        .corners
        .iter()
        .map(|c| {
            (
                (c.grid.u as i64, c.grid.v as i64),
                Point2::new(c.position.x as f64, c.position.y as f64),
            )
        })
        .collect();
    let (umin, umax) = grid
        .keys()
        .fold((i64::MAX, i64::MIN), |(a, b), k| (a.min(k.0), b.max(k.0)));
    let (vmin, vmax) = grid
        .keys()
        .fold((i64::MAX, i64::MIN), |(a, b), k| (a.min(k.1), b.max(k.1)));
    // The cols × rows window (either orientation of the labels) with the most labelled
    // corners; up to three missing ones are predicted from their neighbours.
    const MAX_MISSING: usize = 3;
    let total = (cols * rows) as usize;
    let mut best: Vec<(usize, Vec<Option<Point2<f64>>>)> = Vec::new();
    for transposed in [false, true] {
        let (cw, ch) = if transposed {
            (rows as i64, cols as i64)
        } else {
            (cols as i64, rows as i64)
        };
        for v0 in (vmin - 1)..=(vmax - ch + 2) {
            for u0 in (umin - 1)..=(umax - cw + 2) {
                let pts: Vec<Option<Point2<f64>>> = (0..rows as i64)
                    .flat_map(|j| (0..cols as i64).map(move |i| (i, j)))
                    .map(|(i, j)| {
                        let key = if transposed {
                            (u0 + j, v0 + i)
                        } else {
                            (u0 + i, v0 + j)
                        };
                        grid.get(&key).copied()
                    })
                    .collect();
                let present = pts.iter().filter(|p| p.is_some()).count();
                if present + MAX_MISSING < total {
                    continue;
                }
                match best.first() {
                    Some((n, _)) if present < *n => {}
                    Some((n, _)) if present == *n => best.push((present, pts)),
                    _ => best = vec![(present, pts)],
                }
            }
        }
    }
    match best.len() {
        0 => Err(CalibError::Board(format!(
            "found {} corners but no {cols} × {rows} grid with at most {MAX_MISSING} missing among them",
            grid.len()
        ))),
        1 => {
            let (_, mut pts) = best.pop().unwrap_or_default();
            fill_missing(&mut pts, cols as usize, rows as usize)?;
            let mut pts: Vec<Point2<f64>> = pts.into_iter().flatten().collect();
            refine_corners(img, &mut pts, 5);
            Ok(pts)
        }
        n => Err(CalibError::Board(format!(
            "{n} different {cols} × {rows} grids fit the {} corners found equally well: is the board size right?",
            grid.len()
        ))),
    }
}

/// Predicts missing corners of a row-major grid from neighbours: the fourth corner of a
/// parallelogram of three present ones, or a straight continuation of a row or column.
fn fill_missing(
    pts: &mut [Option<Point2<f64>>],
    cols: usize,
    rows: usize,
) -> Result<(), CalibError> {
    let at = |pts: &[Option<Point2<f64>>], i: i64, j: i64| -> Option<Point2<f64>> {
        (i >= 0 && j >= 0 && (i as usize) < cols && (j as usize) < rows)
            .then(|| pts[j as usize * cols + i as usize])
            .flatten()
    };
    for _ in 0..4 {
        let mut changed = false;
        for j in 0..rows as i64 {
            for i in 0..cols as i64 {
                if at(pts, i, j).is_some() {
                    continue;
                }
                let mut guess = None;
                for (di, dj) in [(-1, -1), (1, -1), (-1, 1), (1, 1)] {
                    if let (Some(a), Some(b), Some(c)) = (
                        at(pts, i + di, j),
                        at(pts, i, j + dj),
                        at(pts, i + di, j + dj),
                    ) {
                        guess = Some(Point2::from(a.coords + b.coords - c.coords));
                        break;
                    }
                }
                if guess.is_none() {
                    for (di, dj) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
                        if let (Some(a), Some(b)) =
                            (at(pts, i + di, j + dj), at(pts, i + 2 * di, j + 2 * dj))
                        {
                            guess = Some(Point2::from(2.0 * a.coords - b.coords));
                            break;
                        }
                    }
                }
                if let Some(g) = guess {
                    pts[j as usize * cols + i as usize] = Some(g);
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    if pts.iter().any(|p| p.is_none()) {
        return Err(CalibError::Board(
            "corners are missing where none of their neighbours were found".into(),
        ));
    }
    Ok(())
}
