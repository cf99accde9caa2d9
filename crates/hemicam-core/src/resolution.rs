//! How uniformly an omnidirectional imager spends its pixels: the angular resolution
//! (pixels per degree of arc, along azimuth and along elevation) over the field of view,
//! for HEM and for the alternatives the paper argues against (§1): a fisheye lens on
//! one sensor (equidistant and equisolid models), a parabolic catadioptric camera, and a
//! cluster of cameras without mirrors (the same resolution as HEM, but no common
//! viewpoint: parallax at the seams).
//!
//! Every imager looks up (+Z) and covers elevations from `min_elevation` to the zenith,
//! as the HEM prototype does (20° … 90°, 360° × 140° when seen as a frontal view).

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Point2, Point3, Vector3};

use crate::rig::{CameraRole, Rig};

/// An imager whose resolution is analysed.
#[derive(Clone, Debug)]
pub enum Imager<'a> {
    /// HEM: the rig's cells, each seen by its (virtual) camera.
    Hem(&'a Rig),
    /// A fisheye looking up with r = f·θ, its image circle (to `max_theta` from the
    /// axis) inscribed in a `width × height` sensor.
    FisheyeEquidistant {
        /// Sensor width (px).
        width: u32,
        /// Sensor height (px).
        height: u32,
        /// Largest angle from the axis imaged (rad).
        max_theta: f64,
    },
    /// A fisheye with r = 2f·sin(θ/2) (equal-area), inscribed the same way.
    FisheyeEquisolid {
        /// Sensor width (px).
        width: u32,
        /// Sensor height (px).
        height: u32,
        /// Largest angle from the axis imaged (rad).
        max_theta: f64,
    },
    /// An orthographic camera over a paraboloidal mirror (single viewpoint at the
    /// focus): r = h·tan(θ/2), inscribed the same way; the camera's own reflection hides
    /// the directions within `blind_theta` of the axis.
    Parabolic {
        /// Sensor width (px).
        width: u32,
        /// Sensor height (px).
        height: u32,
        /// Largest angle from the axis imaged (rad).
        max_theta: f64,
        /// Half-angle of the cone hidden by the camera itself (rad).
        blind_theta: f64,
    },
}

impl Imager<'_> {
    /// Where the imager records direction `d` (unit, rig frame): (camera, pixel).
    pub fn pixel_of(&self, d: &Vector3<f64>) -> Option<(usize, Point2<f64>)> {
        let theta = d.z.clamp(-1.0, 1.0).acos();
        let az = d.y.atan2(d.x);
        let radial = |width: u32, height: u32, r: f64| {
            let c = Point2::new(0.5 * width as f64, 0.5 * height as f64);
            (0, Point2::new(c.x + r * az.cos(), c.y + r * az.sin()))
        };
        match *self {
            Imager::Hem(rig) => {
                let i = rig.cell_of(d)?.camera_index();
                let mut c = rig.virtual_pose(i).rotation.inverse() * d;
                if matches!(rig.cameras[i].role, CameraRole::Side { .. }) {
                    c.x = -c.x;
                }
                let p = rig.cameras[i].intrinsics.project(&c)?;
                let k = rig.cameras[i].intrinsics;
                (p.x >= -0.5
                    && p.y >= -0.5
                    && p.x <= k.width as f64 - 0.5
                    && p.y <= k.height as f64 - 0.5)
                    .then_some((i, p))
            }
            Imager::FisheyeEquidistant {
                width,
                height,
                max_theta,
            } => {
                let f = 0.5 * width.min(height) as f64 / max_theta;
                (theta <= max_theta).then(|| radial(width, height, f * theta))
            }
            Imager::FisheyeEquisolid {
                width,
                height,
                max_theta,
            } => {
                let f = 0.5 * width.min(height) as f64 / (2.0 * (0.5 * max_theta).sin());
                (theta <= max_theta).then(|| radial(width, height, 2.0 * f * (0.5 * theta).sin()))
            }
            Imager::Parabolic {
                width,
                height,
                max_theta,
                blind_theta,
            } => {
                let h = 0.5 * width.min(height) as f64 / (0.5 * max_theta).tan();
                (theta <= max_theta && theta >= blind_theta)
                    .then(|| radial(width, height, h * (0.5 * theta).tan()))
            }
        }
    }

    /// Pixels per degree of arc at direction (azimuth, elevation) (rad), along the
    /// azimuth circle and along the elevation meridian; `None` where it is blind.
    /// Central differences over 0.01° of arc (one-sided where a cell boundary cuts in).
    pub fn pixels_per_degree(&self, az: f64, el: f64) -> Option<[f64; 2]> {
        let dir =
            |az: f64, el: f64| Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let (cam, p) = self.pixel_of(&dir(az, el))?;
        let h = 0.01f64.to_radians();
        let along = |da: f64, de: f64| -> Option<f64> {
            let mut best = None;
            for s in [1.0, -1.0] {
                if let Some((c, q)) = self.pixel_of(&dir(az + s * da, el + s * de)) {
                    if c == cam {
                        let v = (q - p).norm() / h.to_degrees();
                        best = Some(best.map_or(v, |b: f64| 0.5 * (b + v)));
                    }
                }
            }
            best
        };
        let cos_el = el.cos().max(1e-9);
        Some([along(h / cos_el, 0.0)?, along(0.0, h)?])
    }
}

/// The resolution over a grid of directions: azimuth 0…360° and elevation from the top
/// down, `step` degrees apart (cell centres).
#[derive(Clone, Debug)]
pub struct ResolutionMap {
    /// Columns (azimuth samples).
    pub width: usize,
    /// Rows (elevation samples, the first nearest the zenith).
    pub height: usize,
    /// Elevation of each row (degrees).
    pub elevation_deg: Vec<f64>,
    /// Pixels per degree along azimuth, row by row; `None` where blind.
    pub along_azimuth: Vec<Option<f64>>,
    /// Pixels per degree along elevation.
    pub along_elevation: Vec<Option<f64>>,
}

/// Samples `imager` over 360° × [min_elevation, 90°] every `step_deg`.
pub fn resolution_map(imager: &Imager, min_elevation_deg: f64, step_deg: f64) -> ResolutionMap {
    let width = (360.0 / step_deg).round() as usize;
    let height = ((90.0 - min_elevation_deg) / step_deg).round().max(1.0) as usize;
    let elevation_deg: Vec<f64> = (0..height)
        .map(|j| 90.0 - (j as f64 + 0.5) * step_deg)
        .collect();
    let mut along_azimuth = Vec::with_capacity(width * height);
    let mut along_elevation = Vec::with_capacity(width * height);
    for &el in &elevation_deg {
        for i in 0..width {
            let az = ((i as f64 + 0.5) * step_deg).to_radians();
            let r = imager.pixels_per_degree(az, el.to_radians());
            along_azimuth.push(r.map(|r| r[0]));
            along_elevation.push(r.map(|r| r[1]));
        }
    }
    ResolutionMap {
        width,
        height,
        elevation_deg,
        along_azimuth,
        along_elevation,
    }
}

/// The figures of a resolution map, weighted by solid angle (cos elevation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResolutionSummary {
    /// Smallest pixels per degree (either direction) over the seen field.
    pub min_ppd: f64,
    /// Largest.
    pub max_ppd: f64,
    /// min / max: 1 is perfectly uniform.
    pub uniformity: f64,
    /// Mean pixels per degree along azimuth.
    pub mean_azimuth: f64,
    /// Mean pixels per degree along elevation.
    pub mean_elevation: f64,
    /// Fraction of the field's solid angle not seen.
    pub blind_fraction: f64,
}

impl ResolutionMap {
    /// Summary figures.
    pub fn summary(&self) -> ResolutionSummary {
        let (mut min, mut max) = (f64::INFINITY, 0.0f64);
        let (mut wsum, mut blind, mut saz, mut sel) = (0.0, 0.0, 0.0, 0.0);
        let mut seen_w = 0.0;
        for j in 0..self.height {
            let w = self.elevation_deg[j].to_radians().cos();
            for i in 0..self.width {
                let k = j * self.width + i;
                wsum += w;
                match (self.along_azimuth[k], self.along_elevation[k]) {
                    (Some(a), Some(e)) => {
                        min = min.min(a.min(e));
                        max = max.max(a.max(e));
                        saz += w * a;
                        sel += w * e;
                        seen_w += w;
                    }
                    _ => blind += w,
                }
            }
        }
        let seen_w = f64::max(seen_w, 1e-300);
        ResolutionSummary {
            min_ppd: min,
            max_ppd: max,
            uniformity: if max > 0.0 { min / max } else { 0.0 },
            mean_azimuth: saz / seen_w,
            mean_elevation: sel / seen_w,
            blind_fraction: blind / wsum.max(1e-300),
        }
    }
}

/// A camera cluster without mirrors: the rig's seven (virtual) cameras with the same
/// orientations, but their optical centres pushed out from O along their axes by
/// `body_radius_mm` (cameras cannot share a point without mirrors). Returns, for a
/// point at `depth_mm` on the seam between camera `a` and `b` (along the direction
/// `seam`), the angle between the two cameras' rays to it, in pixels of camera `a`:
/// the double image (or gap) the seam shows.
pub fn cluster_seam_parallax_px(
    rig: &Rig,
    a: usize,
    b: usize,
    seam: &Vector3<f64>,
    body_radius_mm: f64,
    depth_mm: f64,
) -> f64 {
    let centre = |i: usize| -> Point3<f64> {
        let v = rig.ideal_virtual_pose(i);
        Point3::from(v.axis(2) * body_radius_mm)
    };
    let p = Point3::from(seam.normalize() * depth_mm);
    let (ra, rb) = ((p - centre(a)).normalize(), (p - centre(b)).normalize());
    let angle = ra.dot(&rb).clamp(-1.0, 1.0).acos();
    angle * rig.cameras[a].intrinsics.fx
}

/// The parallax at a seam of a single-viewpoint rig whose cameras' viewpoints are off
/// by `offset_mm` (the residual of placement), for a point at `depth_mm`, in pixels.
pub fn residual_parallax_px(rig: &Rig, offset_mm: f64, depth_mm: f64) -> f64 {
    let (fs, _) = rig.native_focal_lengths();
    (offset_mm / depth_mm).atan() * fs
}

/// Angle from the axis (rad) that corresponds to the rig's lowest elevation: the
/// `max_theta` to give the single-sensor alternatives for the same field.
pub fn rig_max_theta(rig: &Rig) -> f64 {
    FRAC_PI_2 - rig.design.min_elevation_deg().to_radians()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RigSpec;

    #[test]
    fn equidistant_fisheye_is_uniform_radially_and_known_tangentially() {
        let theta_max = 70f64.to_radians();
        let fe = Imager::FisheyeEquidistant {
            width: 640,
            height: 480,
            max_theta: theta_max,
        };
        let f = 240.0 / theta_max; // px per rad
        for el in [25.0f64, 45.0, 80.0] {
            let r = fe.pixels_per_degree(1.0, el.to_radians()).unwrap();
            let theta = (90.0 - el).to_radians();
            // Along elevation: f px/rad; along azimuth: f·θ/sin θ px/rad.
            assert!((r[1] - f.to_radians() * 1.0).abs() < 1e-3 * r[1], "{r:?}");
            let want = (f * theta / theta.sin()).to_radians();
            assert!((r[0] - want).abs() < 1e-3 * want, "{r:?} vs {want}");
        }
        assert!(fe.pixels_per_degree(0.0, 10f64.to_radians()).is_none());
    }

    #[test]
    fn parabolic_is_conformal_and_blind_at_the_centre() {
        let p = Imager::Parabolic {
            width: 640,
            height: 480,
            max_theta: 70f64.to_radians(),
            blind_theta: 10f64.to_radians(),
        };
        let r = p.pixels_per_degree(2.0, 40f64.to_radians()).unwrap();
        assert!((r[0] - r[1]).abs() < 1e-3 * r[0], "{r:?}");
        assert!(p.pixels_per_degree(2.0, 85f64.to_radians()).is_none());
    }

    #[test]
    fn hem_is_near_uniform_and_seamless() {
        let rig = RigSpec::prototype().build().unwrap();
        let map = resolution_map(&Imager::Hem(&rig), 20.0, 2.0);
        let s = map.summary();
        // Every direction of the 360° × 70° field is seen, at about f_s px/rad.
        assert!(s.blind_fraction < 0.01, "{s:?}");
        let (fs, _) = rig.native_focal_lengths();
        let ppd = fs.to_radians();
        assert!(
            s.min_ppd > 0.6 * ppd && s.max_ppd < 1.6 * ppd,
            "{s:?} vs {ppd}"
        );
        // A single-viewpoint rig has no seam parallax; a mirror-less cluster does, and
        // it falls with depth.
        let seam = Vector3::new(1.0, 0.0, 0.5);
        let near = cluster_seam_parallax_px(&rig, 1, 2, &seam, 15.0, 1000.0);
        let far = cluster_seam_parallax_px(&rig, 1, 2, &seam, 15.0, 3000.0);
        assert!(near > 2.5 * far && far > 0.5, "{near} {far}");
    }
}
