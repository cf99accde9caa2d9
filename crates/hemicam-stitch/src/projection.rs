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

/// One face of the virtual truncated pyramid (paper §4): a virtual camera at O.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PyramidFace {
    /// world_from_camera rotation of the face's virtual camera.
    pub world_from_cam: Rotation3<f64>,
    /// Focal length (pixels): the face's distance from O.
    pub f: f64,
    /// Principal point.
    pub c: (f64, f64),
}

/// An output projection with its size.
#[derive(Clone, Debug, PartialEq)]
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
    /// A central cylindrical panorama: x ∝ azimuth, y ∝ tan(elevation), between two
    /// elevations (the paper's argument against it: rows near the zenith stretch).
    Cylindrical {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
        /// Elevation of the top edge (radians, below π/2).
        max_elevation: f64,
        /// Elevation of the bottom edge (radians).
        min_elevation: f64,
    },
    /// A cube map as a 3 × 2 strip of `size`² faces: +X, −X, +Y on top, −Y, +Z, −Z
    /// below, each oriented as OpenGL's cube-map faces in the Y-up glTF frame (rig
    /// (X, Y, Z) = glTF (X, Z, −Y)), which is what 3-D and 360° viewers read.
    Cubemap {
        /// Face side (pixels).
        size: u32,
    },
    /// The virtual truncated pyramid (paper §4) as a texture atlas: one tile per
    /// camera, 4 tiles a row (cam0's hexagon first), each the image of its virtual
    /// camera at the camera's native resolution, unmirrored.
    Pyramid {
        /// Tile width (pixels).
        tile_width: u32,
        /// Tile height (pixels).
        tile_height: u32,
        /// The faces, in camera order.
        faces: Vec<PyramidFace>,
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

    /// The native equirectangular width of a rig: 2π·f_s (even), the side cameras'
    /// pixels per radian all the way round.
    pub fn native_equirect_width(rig: &hemicam_core::Rig) -> u32 {
        let (fs, _) = rig.native_focal_lengths();
        ((std::f64::consts::TAU * fs / 2.0).round() as u32) * 2
    }

    /// The equirectangular projection of a rig's field: 360° × from the zenith down to
    /// the side cells' lowest elevation.
    pub fn rig_equirect(rig: &hemicam_core::Rig, width: u32) -> Self {
        Projection::equirect(width, rig.design.min_elevation_deg().to_radians())
    }

    /// The pyramid atlas of a rig: each camera's ideal virtual camera, at its focal
    /// length, on a tile of its sensor's size.
    pub fn pyramid(rig: &hemicam_core::Rig) -> Self {
        let k = rig.cameras[0].intrinsics;
        let faces = (0..rig.cameras.len())
            .map(|i| {
                let ki = rig.cameras[i].intrinsics;
                PyramidFace {
                    world_from_cam: rig.ideal_virtual_pose(i).rotation,
                    f: ki.fx,
                    c: (ki.cx, ki.cy),
                }
            })
            .collect();
        Projection::Pyramid {
            tile_width: k.width,
            tile_height: k.height,
            faces,
        }
    }

    /// Output size.
    pub fn size(&self) -> (u32, u32) {
        match *self {
            Projection::Equirect { width, height, .. }
            | Projection::Perspective { width, height, .. }
            | Projection::Cylindrical { width, height, .. }
            | Projection::Fisheye { width, height, .. } => (width, height),
            Projection::Cubemap { size } => (3 * size, 2 * size),
            Projection::Pyramid {
                tile_width,
                tile_height,
                ref faces,
            } => {
                let n = faces.len() as u32;
                (4 * tile_width, n.div_ceil(4) * tile_height)
            }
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
            Projection::Cylindrical {
                width,
                height,
                max_elevation,
                min_elevation,
            } => {
                let az = PI - TAU * (x + 0.5) / width as f64;
                let (t0, t1) = (max_elevation.tan(), min_elevation.tan());
                let t = t0 + (y + 0.5) / height as f64 * (t1 - t0);
                let el = t.atan();
                Some(Vector3::new(
                    el.cos() * az.cos(),
                    el.cos() * az.sin(),
                    el.sin(),
                ))
            }
            Projection::Cubemap { size } => {
                let (fx, fy) = (
                    (x / size as f64).floor() as i64,
                    (y / size as f64).floor() as i64,
                );
                let face = (fy * 3 + fx) as usize;
                let s = 2.0 * ((x - fx as f64 * size as f64) + 0.5) / size as f64 - 1.0;
                let t = 2.0 * ((y - fy as f64 * size as f64) + 0.5) / size as f64 - 1.0;
                // OpenGL cube-map face directions (s right, t down) in the Y-up frame.
                let gl = match face {
                    0 => Vector3::new(1.0, -t, -s),
                    1 => Vector3::new(-1.0, -t, s),
                    2 => Vector3::new(s, 1.0, t),
                    3 => Vector3::new(s, -1.0, -t),
                    4 => Vector3::new(s, -t, 1.0),
                    5 => Vector3::new(-s, -t, -1.0),
                    _ => return None,
                };
                Some(Vector3::new(gl.x, -gl.z, gl.y).normalize())
            }
            Projection::Pyramid {
                tile_width,
                tile_height,
                ref faces,
            } => {
                let (tx, ty) = (
                    (x / tile_width as f64).floor() as usize,
                    (y / tile_height as f64).floor() as usize,
                );
                let face = faces.get(ty * 4 + tx).copied()?;
                let (u, v) = (
                    x - (tx as u32 * tile_width) as f64,
                    y - (ty as u32 * tile_height) as f64,
                );
                let ray = Vector3::new((u - face.c.0) / face.f, (v - face.c.1) / face.f, 1.0);
                Some(face.world_from_cam * ray.normalize())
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

impl Projection {
    /// The pixel position (centres at integers) that shows the direction `dir` (any
    /// length), the inverse of [`Projection::dir`]; `None` where the projection does not
    /// show it (outside a view, behind a perspective camera, below an equirect's or a
    /// cylinder's lower edge). For the pyramid, the first tile whose face contains it.
    pub fn pixel(&self, dir: &Vector3<f64>) -> Option<(f64, f64)> {
        use hemicam_core::image::equirect::uv_from_dir;
        let d = dir.try_normalize(0.0)?;
        let inside = |x: f64, y: f64, w: u32, h: u32| {
            (x >= -0.5 && y >= -0.5 && x <= w as f64 - 0.5 && y <= h as f64 - 0.5).then_some((x, y))
        };
        match *self {
            Projection::Equirect {
                width,
                height,
                min_elevation,
            } => {
                // The full sphere's (u, v), its rows rescaled to the span shown.
                let (u, v) = uv_from_dir(&d);
                let y = v * PI / (FRAC_PI_2 - min_elevation) * height as f64 - 0.5;
                inside(u * width as f64 - 0.5, y, width, height)
            }
            Projection::Perspective {
                width,
                height,
                hfov,
                view,
            } => {
                let v = view.world_from_view().inverse() * d;
                if v.z <= 0.0 {
                    return None;
                }
                let f = 0.5 * width as f64 / (0.5 * hfov).tan();
                let x = f * v.x / v.z + 0.5 * (width as f64 - 1.0);
                let y = f * v.y / v.z + 0.5 * (height as f64 - 1.0);
                inside(x, y, width, height)
            }
            Projection::Cylindrical {
                width,
                height,
                max_elevation,
                min_elevation,
            } => {
                let (u, v) = uv_from_dir(&d);
                let el = FRAC_PI_2 - PI * v;
                let (t0, t1) = (max_elevation.tan(), min_elevation.tan());
                let y = (el.tan() - t0) / (t1 - t0) * height as f64 - 0.5;
                inside(u * width as f64 - 0.5, y, width, height)
            }
            Projection::Cubemap { size } => {
                // Back to glTF's Y-up frame, then the major axis picks the face.
                let gl = Vector3::new(d.x, d.z, -d.y);
                let a = gl.abs();
                let (face, s, t, m) = if a.x >= a.y && a.x >= a.z {
                    if gl.x > 0.0 {
                        (0, -gl.z, -gl.y, a.x)
                    } else {
                        (1, gl.z, -gl.y, a.x)
                    }
                } else if a.y >= a.z {
                    if gl.y > 0.0 {
                        (2, gl.x, gl.z, a.y)
                    } else {
                        (3, gl.x, -gl.z, a.y)
                    }
                } else if gl.z > 0.0 {
                    (4, gl.x, -gl.y, a.z)
                } else {
                    (5, -gl.x, -gl.y, a.z)
                };
                let n = size as f64;
                let x = (s / m + 1.0) * 0.5 * n - 0.5 + (face % 3) as f64 * n;
                let y = (t / m + 1.0) * 0.5 * n - 0.5 + (face / 3) as f64 * n;
                Some((x, y))
            }
            Projection::Pyramid {
                tile_width,
                tile_height,
                ref faces,
            } => faces.iter().enumerate().find_map(|(i, face)| {
                let v = face.world_from_cam.inverse() * d;
                if v.z <= 0.0 {
                    return None;
                }
                let (u, w) = (face.f * v.x / v.z + face.c.0, face.f * v.y / v.z + face.c.1);
                inside(u, w, tile_width, tile_height).map(|(u, w)| {
                    (
                        u + ((i % 4) as u32 * tile_width) as f64,
                        w + ((i / 4) as u32 * tile_height) as f64,
                    )
                })
            }),
            Projection::Fisheye {
                width,
                height,
                vfov,
                view,
            } => {
                let v = view.world_from_view().inverse() * d;
                let theta = v.z.clamp(-1.0, 1.0).acos();
                let f = height as f64 / vfov;
                let phi = v.y.atan2(v.x);
                let r = f * theta;
                let x = r * phi.cos() + 0.5 * (width as f64 - 1.0);
                let y = r * phi.sin() + 0.5 * (height as f64 - 1.0);
                inside(x, y, width, height)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_inverts_dir_for_every_projection() {
        let rig = hemicam_core::RigSpec::prototype().build().unwrap();
        let view = ViewAngles {
            yaw: 0.4,
            pitch: 0.3,
            roll: 0.2,
        };
        let projections = [
            Projection::rig_equirect(&rig, 720),
            Projection::equirect(512, -FRAC_PI_2),
            Projection::Perspective {
                width: 320,
                height: 240,
                hfov: 1.4,
                view,
            },
            Projection::Cylindrical {
                width: 600,
                height: 200,
                max_elevation: 1.2,
                min_elevation: -0.35,
            },
            Projection::Cubemap { size: 64 },
            Projection::pyramid(&rig),
            Projection::Fisheye {
                width: 300,
                height: 300,
                vfov: 2.44,
                view,
            },
        ];
        for p in &projections {
            let (w, h) = p.size();
            let mut checked = 0;
            for j in 0..17 {
                for i in 0..23 {
                    let (x, y) = (
                        (i as f64 + 0.37) * (w as f64 - 1.0) / 23.0,
                        (j as f64 + 0.61) * (h as f64 - 1.0) / 17.0,
                    );
                    // Tiled layouts: a position in the outer half pixel of a tile lies,
                    // by `dir`'s floor, in the neighbouring tile; skip that band.
                    let tile = match *p {
                        Projection::Cubemap { size } => Some((size, size)),
                        Projection::Pyramid {
                            tile_width,
                            tile_height,
                            ..
                        } => Some((tile_width, tile_height)),
                        _ => None,
                    };
                    if let Some((tw, th)) = tile {
                        let (u, v) = (x.rem_euclid(tw as f64), y.rem_euclid(th as f64));
                        if u < 1.0 || v < 1.0 || u > tw as f64 - 1.0 || v > th as f64 - 1.0 {
                            continue;
                        }
                    }
                    let Some(d) = p.dir(x, y) else { continue };
                    let (px, py) = p
                        .pixel(&(d * 3.0))
                        .unwrap_or_else(|| panic!("{p:?}: ({x}, {y}) has no pixel"));
                    // The pyramid's tiles and the cube's faces meet at their edges: any
                    // pixel showing d will do there.
                    let back = p.dir(px, py).unwrap();
                    assert!(
                        (back - d).norm() < 1e-9,
                        "{p:?}: ({x}, {y}) -> ({px}, {py})"
                    );
                    if !matches!(p, Projection::Pyramid { .. } | Projection::Cubemap { .. }) {
                        assert!(
                            (px - x).abs() < 1e-6 && (py - y).abs() < 1e-6,
                            "{p:?}: ({x}, {y}) -> ({px}, {py})"
                        );
                    }
                    checked += 1;
                }
            }
            assert!(checked > 100, "{p:?}: {checked}");
        }
        // Below the rig's field, an equirect of the field shows nothing.
        assert!(projections[0].pixel(&-Vector3::z()).is_none());
    }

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
    fn cube_faces_look_along_the_axes() {
        let p = Projection::Cubemap { size: 10 };
        // Face centres: +X, −X, +Y(gl) = +Z(rig), −Y(gl) = −Z(rig), +Z(gl) = −Y(rig), −Z(gl) = +Y(rig).
        let want = [
            Vector3::x(),
            -Vector3::x(),
            Vector3::z(),
            -Vector3::z(),
            -Vector3::y(),
            Vector3::y(),
        ];
        for (face, w) in want.iter().enumerate() {
            let (fx, fy) = ((face % 3) as f64 * 10.0, (face / 3) as f64 * 10.0);
            let d = p.dir(fx + 4.5, fy + 4.5).unwrap();
            assert!((d - w).norm() < 1e-12, "face {face}: {d:?}");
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
