//! The seams' tears: where the scene's edges cross each seam, seen from either side.
//!
//! A seam is followed on an output grid of the rig's native resolution (azimuth and
//! elevation in steps of one side-camera pixel). Per grid line across it, the boundary
//! is found to 10⁻⁶ px by bisection on the rig's cells; the along-seam coordinate t is
//! the grid line, the across one n the signed distance from the boundary (negative on
//! the `neg` camera's side). Each side is sampled along two lines parallel to the seam,
//! [`GAP_PX`] and [`GAP_PX`] + [`SPAN_PX`] from it: clear of the mixing band of an f/2
//! lens (about 1° each side) and of what a drift of up to 0.5° moves there. An edge of
//! the scene that crosses the seam crosses both lines; its crossings (sub-pixel maxima
//! of the profile's gradient) give its line t(n) = t₀ + k·n on that side, extrapolated
//! to the boundary. The tear is t₀ on one side minus t₀ on the other for the same edge
//! (same polarity, nearest, similar slope, unambiguous).
//!
//! A camera turned by δω displays, at output direction d, the scene of a slightly other
//! direction d + Δ; its content there moves by −Δ, which is (along, across) = (a, b)
//! grid px for Δ = a·τ + b·ν (least squares), τ = ∂d/∂t and ν = ∂d/∂n. An edge
//! t = t₀ + k·n on that side then meets the boundary at t₀ − a + k·b: content that moves
//! across the seam tears every edge that crosses it at a slant. That is the Jacobian of
//! the tear, computed per crossing by finite differences of the projection alone (no
//! resampling).

use super::*;

/// Distance (grid px) from the boundary to a side's near line while the drift is still
/// unknown: beyond what 0.5° moves a cell's edge (about 5 px) plus an f/2 lens's mixing
/// band.
pub(super) const GAP_PX: f64 = 12.0;
/// Distance (grid px) from the near line to the far one.
pub(super) const SPAN_PX: f64 = 8.0;
/// Largest tear (px) matched: what a 0.5° drift on both sides, and the extrapolation's
/// error, can make.
const MAX_TEAR_PX: f64 = 10.0;

/// The output grid: continuous coordinates (gx, gy), gx along the azimuth, gy down from
/// the zenith, one step a side camera's pixel.
#[derive(Clone, Copy, Debug)]
pub(super) struct Grid {
    w: i64,
    h: i64,
    step: f64,
}

impl Grid {
    pub(super) fn new(rig: &Rig) -> Self {
        let fs = rig.native_focal_lengths().0;
        let w = (std::f64::consts::TAU * fs).round() as i64;
        let step = std::f64::consts::TAU / w as f64;
        let min_el = rig.design.min_elevation_deg().to_radians() - 2.0 * step;
        let h = ((std::f64::consts::FRAC_PI_2 - min_el) / step).ceil() as i64;
        Grid { w, h, step }
    }

    pub(super) fn dir(&self, gx: f64, gy: f64) -> Vector3<f64> {
        let az = gx * self.step;
        let el = std::f64::consts::FRAC_PI_2 - gy * self.step;
        Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
    }
}

/// One seam: the cameras on its negative and positive side, whether it is crossed
/// along x (a vertical seam between side cameras) or along y (a top seam), and per
/// grid line its along coordinate t and the boundary's across coordinate c.
#[derive(Clone, Debug)]
pub(super) struct SeamLine {
    pub(super) neg: usize,
    pub(super) pos: usize,
    across_x: bool,
    pts: Vec<(f64, f64)>,
}

impl SeamLine {
    /// Grid coordinates of (t, n) on this seam, c interpolated at t.
    fn grid(&self, t: f64, n: f64) -> Option<(f64, f64)> {
        let i = self.pts.partition_point(|p| p.0 < t);
        let c = if i == 0 || i == self.pts.len() {
            return None;
        } else {
            let (a, b) = (self.pts[i - 1], self.pts[i]);
            if b.0 - a.0 > 1.5 {
                return None;
            }
            a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)
        };
        Some(if self.across_x {
            (c + n, t)
        } else {
            (t, c + n)
        })
    }
}

/// Every seam of the rig.
pub(super) fn seam_lines(rig: &Rig, grid: &Grid) -> Vec<SeamLine> {
    let cell = |gx: f64, gy: f64| -> Option<usize> {
        if gy < 0.0 || gy >= grid.h as f64 {
            return None;
        }
        rig.cell_of(&grid.dir(gx, gy)).map(|r| r.camera_index())
    };
    let cells: Vec<Option<usize>> = (0..grid.h)
        .flat_map(|y| (0..grid.w).map(move |x| (x, y)))
        .map(|(x, y)| cell(x as f64 + 0.5, y as f64 + 0.5))
        .collect();
    let at = |x: i64, y: i64| {
        if (0..grid.h).contains(&y) {
            cells[(y * grid.w + x.rem_euclid(grid.w)) as usize]
        } else {
            None
        }
    };
    // The boundary between two points of different cells, by bisection.
    let bisect = |p: (f64, f64), q: (f64, f64), c: Option<usize>| {
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..24 {
            let m = 0.5 * (lo + hi);
            let x = (p.0 + (q.0 - p.0) * m, p.1 + (q.1 - p.1) * m);
            if cell(x.0, x.1) == c {
                lo = m;
            } else {
                hi = m;
            }
        }
        0.5 * (lo + hi)
    };
    let mut seams: std::collections::BTreeMap<(usize, usize, bool), Vec<(f64, f64)>> =
        Default::default();
    for y in 0..grid.h {
        for x in 0..grid.w {
            let Some(c) = at(x, y) else { continue };
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            if let Some(o) = at(x + 1, y).filter(|&o| o != c) {
                let f = bisect((px, py), (px + 1.0, py), Some(c));
                seams.entry((c, o, true)).or_default().push((py, px + f));
            }
            if let Some(o) = at(x, y + 1).filter(|&o| o != c) {
                let f = bisect((px, py), (px, py + 1.0), Some(c));
                seams.entry((c, o, false)).or_default().push((px, py + f));
            }
        }
    }
    seams
        .into_iter()
        .filter(|(_, v)| v.len() >= 32)
        .map(|((neg, pos, across_x), mut pts)| {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            SeamLine {
                neg,
                pos,
                across_x,
                pts,
            }
        })
        .collect()
}

/// One edge crossing of a profile: position along the seam and polarity.
#[derive(Clone, Copy, Debug)]
struct Crossing {
    t: f64,
    up: bool,
}

/// The crossings of a profile sampled at `ts` (NaN where no sample).
fn crossings(ts: &[f64], p: &[f64]) -> Vec<Crossing> {
    let finite: Vec<f64> = p.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.len() < 8 {
        return Vec::new();
    }
    let mean = finite.iter().sum::<f64>() / finite.len() as f64;
    let thr = 0.04 * mean.abs().max(1e-6);
    let g: Vec<f64> = (0..p.len())
        .map(|j| {
            if j == 0 || j + 1 >= p.len() {
                f64::NAN
            } else {
                0.5 * (p[j + 1] - p[j - 1])
            }
        })
        .collect();
    let mut out = Vec::new();
    for j in 2..p.len().saturating_sub(2) {
        let (a, b, c) = (g[j - 1].abs(), g[j].abs(), g[j + 1].abs());
        if !(a.is_finite() && b.is_finite() && c.is_finite()) || b < thr || b < a || b <= c {
            continue;
        }
        // Contiguous samples only.
        if (ts[j + 2] - ts[j - 2] - 4.0).abs() > 1e-6 {
            continue;
        }
        // Where the profile crosses the middle of its levels 2 samples to either side
        // (exact for a blurred step, where the gradient's peak is not).
        if !(p[j - 2].is_finite() && p[j + 2].is_finite()) {
            continue;
        }
        let mid = 0.5 * (p[j - 2] + p[j + 2]);
        let mut d = None;
        for i in j - 1..=j {
            let (u, v) = (p[i], p[i + 1]);
            if (u - mid) * (v - mid) <= 0.0 && u != v {
                d = Some(i as f64 - j as f64 + (mid - u) / (v - u));
                break;
            }
        }
        let Some(d) = d else { continue };
        out.push(Crossing {
            t: ts[j] + d,
            up: g[j] > 0.0,
        });
    }
    out
}

/// The nearest crossing of the same polarity within `reach`, if no other lies within
/// 2 px of being as near.
fn nearest(cs: &[Crossing], t: f64, up: bool, reach: f64) -> Option<Crossing> {
    let mut best: Option<(f64, Crossing)> = None;
    let mut second = f64::INFINITY;
    for c in cs.iter().filter(|c| c.up == up) {
        let d = (c.t - t).abs();
        match best {
            Some((bd, _)) if d >= bd => second = second.min(d),
            _ => {
                if let Some((bd, _)) = best {
                    second = second.min(bd);
                }
                best = Some((d, *c));
            }
        }
    }
    best.filter(|(d, _)| *d <= reach && second - d > 2.0)
        .map(|(_, c)| c)
}

/// A tear: its seam, the edge's boundary position on each side, and its slope on each
/// side (dt/dn: how far along the seam it runs per px across).
#[derive(Clone, Copy, Debug)]
pub(super) struct Tear {
    pub(super) seam: usize,
    pub(super) t_neg: f64,
    pub(super) t_pos: f64,
    pub(super) k_neg: f64,
    pub(super) k_pos: f64,
}

/// The tears of every seam in every frame, the cameras turned by `x`.
pub(super) fn tears(
    rig: &Rig,
    grid: &Grid,
    seams: &[SeamLine],
    frames: &[Vec<Image<f32>>],
    x: &DVector<f64>,
    gap: f64,
) -> Vec<Tear> {
    let turned = rotated(rig, x);
    let virt: Vec<Rotation3<f64>> = (0..rig.cameras.len())
        .map(|k| turned.virtual_pose(k).rotation)
        .collect();
    let mut out = Vec::new();
    for (s, seam) in seams.iter().enumerate() {
        let ts: Vec<f64> = seam.pts.iter().map(|p| p.0).collect();
        // Per line (n), the pixel of every sample in its camera, if it has one.
        let lines = [-gap, -gap - SPAN_PX, gap, gap + SPAN_PX];
        let pixels: Vec<Vec<Option<Point2<f64>>>> = lines
            .iter()
            .map(|&n| {
                let k = if n < 0.0 { seam.neg } else { seam.pos };
                ts.iter()
                    .map(|&t| {
                        let (gx, gy) = seam.grid(t, n)?;
                        let d = grid.dir(gx, gy);
                        if rig.cell_of(&d).map(|r| r.camera_index()) != Some(k) || !rig.sees(k, &d)
                        {
                            return None;
                        }
                        pixel_of(rig, k, &virt[k], &d)
                    })
                    .collect()
            })
            .collect();
        for f in frames {
            let found: Vec<Vec<Crossing>> = lines
                .iter()
                .zip(&pixels)
                .map(|(&n, px)| {
                    let k = if n < 0.0 { seam.neg } else { seam.pos };
                    let p: Vec<f64> = px
                        .iter()
                        .map(|q| {
                            q.and_then(|q| bilinear(&f[k], q.x, q.y))
                                .unwrap_or(f64::NAN)
                        })
                        .collect();
                    crossings(&ts, &p)
                })
                .collect();
            // Each side's edges, extrapolated to the boundary: (t₀, slope, polarity).
            let side = |near: &[Crossing], far: &[Crossing], sign: f64| -> Vec<(f64, f64, bool)> {
                near.iter()
                    .filter_map(|c| {
                        let o = nearest(far, c.t, c.up, 1.5 * SPAN_PX)?;
                        // t(n) = t₀ + k·n, near at n = sign·GAP, far at sign·(GAP+SPAN).
                        let k = (o.t - c.t) / (sign * SPAN_PX);
                        Some((c.t - k * sign * gap, k, c.up))
                    })
                    .collect()
            };
            let neg = side(&found[0], &found[1], -1.0);
            let pos = side(&found[2], &found[3], 1.0);
            let pos_c: Vec<Crossing> = pos.iter().map(|p| Crossing { t: p.0, up: p.2 }).collect();
            for &(t0, k, up) in &neg {
                let Some(m) = nearest(&pos_c, t0, up, MAX_TEAR_PX) else {
                    continue;
                };
                let kp = pos.iter().find(|p| p.0 == m.t).map_or(f64::NAN, |p| p.1);
                if (k - kp).abs() > 0.2 + 0.2 * k.abs() {
                    continue;
                }
                out.push(Tear {
                    seam: s,
                    t_neg: t0,
                    t_pos: m.t,
                    k_neg: k,
                    k_pos: kp,
                });
            }
        }
    }
    out
}

/// Per tear, ∂(t_neg − t_pos)/∂x for the six parameters of its two cameras (neg's
/// three, then pos's), with the cameras turned by `x`.
pub(super) fn tear_jacobian(
    rig: &Rig,
    grid: &Grid,
    seam: &SeamLine,
    tear: &Tear,
    x: &DVector<f64>,
) -> Option<[f64; 6]> {
    let t = 0.5 * (tear.t_neg + tear.t_pos);
    let at = |t: f64, n: f64| seam.grid(t, n).map(|(gx, gy)| grid.dir(gx, gy));
    let (d0, tau) = (at(t, 0.0)?, at(t + 0.5, 0.0)? - at(t - 0.5, 0.0)?);
    let nu = at(t, 0.5)? - at(t, -0.5)?;
    // A change Δ of the direction a pixel shows, as (along, across) grid px: least
    // squares on τ and ν.
    let (tt, tn, nn) = (tau.dot(&tau), tau.dot(&nu), nu.dot(&nu));
    let det = tt * nn - tn * tn;
    if det <= 0.0 {
        return None;
    }
    let turned = rotated(rig, x);
    let h = 1e-5;
    let mut out = [0.0; 6];
    for (side, k) in [seam.neg, seam.pos].into_iter().enumerate() {
        for j in 0..3 {
            let mut xp = x.clone();
            xp[3 * k + j] += h;
            let moved = rotated(rig, &xp);
            let u = project_dir(rig, k, &moved.virtual_pose(k).rotation, &d0)?;
            let shown = turned.pixel_dir(k, u.x, u.y)?.normalize();
            let delta = shown - d0;
            let (dtau, dnu) = (delta.dot(&tau), delta.dot(&nu));
            let along = (nn * dtau - tn * dnu) / det;
            let across = (tt * dnu - tn * dtau) / det;
            // The content moves by (−along, −across); an edge t = t₀ + k·n then meets the
            // boundary at t₀ − along + k·across.
            let k = if side == 0 { tear.k_neg } else { tear.k_pos };
            let dt = (-along + k * across) / h;
            out[3 * side + j] = if side == 0 { dt } else { -dt };
        }
    }
    Some(out)
}
