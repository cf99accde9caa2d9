//! Output projections: the direction each output pixel shows.
//!
//! Pixel centres are at integer coordinates. The equirectangular convention is
//! hemicam's ([`hemicam_core::image::equirect`]): row 0 the zenith, azimuth π − 2π·u, so
//! the panorama reads left to right as seen from inside, as 360° viewers expect.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Rotation3, Unit, Vector3};

/// Orientation of a perspective or fisheye view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewAngles {
    /// Azimuth of the view direction (radians, from +X toward +Y).
    pub yaw: f64,
    /// Elevation of the view direction (radians; π/2 looks straight up the axis).
    pub pitch: f64,
    /// Rotation about the view direction (radians).
    pub roll: f64,
}

impl ViewAngles {
    /// world_from_view: x right, y down, z forward. At yaw = pitch = roll = 0 the view
    /// looks at the horizon at azimuth 0 with +Z up; pitch tilts it up about its right
    /// axis, yaw turns it about +Z, roll turns the image about the view direction.
    pub fn world_from_view(&self) -> Rotation3<f64> {
        let r0 = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            -Vector3::y(),
            -Vector3::z(),
            Vector3::x(),
        ]));
        let pitch = Rotation3::from_axis_angle(&Unit::new_unchecked(-Vector3::y()), self.pitch);
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw);
        let roll = Rotation3::from_axis_angle(&Vector3::z_axis(), self.roll);
        yaw * pitch * r0 * roll
    }
}

/// An output projection with its size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// 360° of azimuth; rows from the zenith down to `min_elevation` (−π/2: the whole
    /// sphere).
    Equirect {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
        /// Elevation of the bottom edge of the last row (radians).
        min_elevation: f64,
    },
    /// A pinhole view.
    Perspective {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
        /// Horizontal field of view (radians).
        hfov: f64,
        /// Orientation.
        view: ViewAngles,
    },
    /// An equidistant fisheye (r = f·θ) whose image height spans `vfov`: the paper's
    /// frontal view of Fig. 14, 140° from top to bottom, which no perspective view can
    /// show.
    Fisheye {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
        /// Field of view from the top to the bottom of the image (radians).
        vfov: f64,
        /// Orientation.
        view: ViewAngles,
    },
}

impl Projection {
    /// A 360° equirectangular panorama `width` wide covering elevations from the zenith
    /// down to at least `min_elevation`, with square pixels (the row count is rounded
    /// up and the exact lower limit follows from it).
    pub fn equirect(width: u32, min_elevation: f64) -> Self {
        let span = FRAC_PI_2 - min_elevation;
        let height = ((width as f64) * span / TAU).ceil().max(1.0) as u32;
        Projection::Equirect {
            width,
            height,
            min_elevation: FRAC_PI_2 - TAU * height as f64 / width as f64,
        }
    }

    /// Output size.
    pub fn size(&self) -> (u32, u32) {
        match *self {
            Projection::Equirect { width, height, .. }
            | Projection::Perspective { width, height, .. }
            | Projection::Fisheye { width, height, .. } => (width, height),
        }
    }

    /// The unit direction pixel (x, y) shows, or `None` outside the projection.
    pub fn dir(&self, x: f64, y: f64) -> Option<Vector3<f64>> {
        match *self {
            Projection::Equirect {
                width,
                height,
                min_elevation,
            } => {
                let u = (x + 0.5) / width as f64;
                let el = FRAC_PI_2 - (y + 0.5) / height as f64 * (FRAC_PI_2 - min_elevation);
                let az = PI - TAU * u;
                Some(Vector3::new(
                    el.cos() * az.cos(),
                    el.cos() * az.sin(),
                    el.sin(),
                ))
            }
            Projection::Perspective {
                width,
                height,
                hfov,
                view,
            } => {
                let f = 0.5 * width as f64 / (0.5 * hfov).tan();
                let v = Vector3::new(
                    x - 0.5 * (width as f64 - 1.0),
                    y - 0.5 * (height as f64 - 1.0),
                    f,
                );
                Some(view.world_from_view() * v.normalize())
            }
            Projection::Fisheye {
                width,
                height,
                vfov,
                view,
            } => {
                let f = height as f64 / vfov;
                let (dx, dy) = (
                    x - 0.5 * (width as f64 - 1.0),
                    y - 0.5 * (height as f64 - 1.0),
                );
                let theta = (dx * dx + dy * dy).sqrt() / f;
                if theta > PI {
                    return None;
                }
                let phi = dy.atan2(dx);
                let v = Vector3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                );
                Some(view.world_from_view() * v)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_sphere_equirect_matches_the_core_convention() {
        let p = Projection::Equirect {
            width: 64,
            height: 32,
            min_elevation: -FRAC_PI_2,
        };
        for (x, y) in [(0.0, 0.0), (10.0, 5.0), (63.0, 31.0)] {
            let a = p.dir(x, y).unwrap();
            let b = hemicam_core::image::equirect::equirect_dir(x, y, 64, 32);
            assert!((a - b).norm() < 1e-12);
        }
    }

    #[test]
    fn views_look_where_they_are_told() {
        let up = ViewAngles {
            yaw: 0.3,
            pitch: FRAC_PI_2,
            roll: 0.0,
        };
        assert!((up.world_from_view() * Vector3::z() - Vector3::z()).norm() < 1e-12);
        let side = ViewAngles {
            yaw: FRAC_PI_2,
            pitch: 0.0,
            roll: 0.0,
        };
        let r = side.world_from_view();
        assert!((r * Vector3::z() - Vector3::y()).norm() < 1e-12);
        // Image up (−y) is +Z at the horizon.
        assert!((r * -Vector3::y() - Vector3::z()).norm() < 1e-12);
        let fish = Projection::Fisheye {
            width: 200,
            height: 200,
            vfov: 140f64.to_radians(),
            view: up,
        };
        let top = fish.dir(99.5, -0.5).unwrap();
        assert!((top.z.acos().to_degrees() - 70.0).abs() < 1e-9);
    }
}
