//! A Hugin project (`.pto`) of the rig's virtual cameras.
//!
//! Hugin (and its renderer `nona`) models a rectilinear lens with a radial polynomial
//! normalised to the image's half short side, which cannot hold Brown–Conrady's
//! tangential terms, and has no mirror. So each camera's frame is written beside the
//! project as the ideal pinhole image of its virtual camera ([`super::pinhole_frame`]:
//! mirrored, undistorted, square pixels, alpha opaque on the camera's own cell), and the
//! project gives each image its virtual camera's field of view, principal-point shift
//! and orientation:
//! - Hugin's yaw turns right (toward decreasing azimuth in the rig), its pitch up, and at
//!   yaw = pitch = roll = 0 an image looks at the panorama's centre, azimuth 0 of hemicam's
//!   equirectangular output, with +Z up; so yaw = −azimuth and pitch = elevation of the
//!   optical axis, and roll turns the image about it;
//! - `v` is the horizontal field of view of the image's full width, 2·atan(w / 2f);
//! - `d` and `e` shift the principal point from the image centre, in pixels.
//!
//! The panorama line asks for hemicam's own equirectangular layout: 360° wide, the full
//! sphere 2:1, azimuth π at the left edge, bilinear interpolation as hemicam samples.
//! Cameras keep no translation: the virtual cameras of a placed rig share O.

use hemicam_core::Rig;

use super::real;
use nalgebra::{Rotation3, Vector3};

/// Hugin's (yaw, pitch, roll) in degrees of a virtual camera's `rig_from_cam` rotation
/// (OpenCV camera axes).
pub fn yaw_pitch_roll(r: &Rotation3<f64>) -> (f64, f64, f64) {
    let f = r * Vector3::z();
    let yaw = -f.y.atan2(f.x);
    let pitch = f.z.clamp(-1.0, 1.0).asin();
    // What is left after yaw and pitch is a turn about the optical axis.
    let m = (aimed(yaw, pitch, 0.0).inverse() * r).into_inner();
    // In the camera frame a roll turns x toward y: m = Rz(roll).
    let roll = m[(1, 0)].atan2(m[(0, 0)]);
    (yaw.to_degrees(), pitch.to_degrees(), roll.to_degrees())
}

/// The `rig_from_cam` rotation of a camera at Hugin's (yaw, pitch, roll), radians:
/// looking at azimuth −yaw and elevation pitch with +Z up, turned by roll about its
/// axis.
pub fn aimed(yaw: f64, pitch: f64, roll: f64) -> Rotation3<f64> {
    // At zero: x (right) toward −Y, y (down) toward −Z, z (forward) toward +X.
    let base = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    Rotation3::from_axis_angle(&Vector3::z_axis(), -yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), -pitch)
        * base
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll)
}

/// The project text for an equirectangular panorama `width` wide (the full sphere,
/// `width / 2` high) from the images `names[i]` of the rig's cameras, as
/// [`super::pinhole_frame`] writes them.
pub fn project(rig: &Rig, names: &[String], width: u32) -> String {
    let mut s = String::from("# hugin project file\n#hugin_ptoversion 2\n");
    s += &format!(
        "# written by hemicam: the virtual cameras of rig \"{}\"\n",
        rig.name
    );
    s += &format!("p f2 w{width} h{} v360 E0 R0 n\"PNG\"\nm i5\n", width / 2);
    for (i, name) in names.iter().enumerate() {
        let k = super::pinhole_of(rig, i);
        let (w, h) = (k.width as f64, k.height as f64);
        let hfov = 2.0 * (0.5 * w / k.fx).atan();
        let (yaw, pitch, roll) = yaw_pitch_roll(&rig.virtual_pose(i).rotation);
        // Angles to 10⁻⁹°, far below a pixel, so round-off does not show as 1e-15.
        let (yaw, pitch, roll) = (nano(yaw), nano(pitch), nano(roll));
        let d = k.cx - 0.5 * (w - 1.0);
        let e = k.cy - 0.5 * (h - 1.0);
        s += &format!(
            "i w{} h{} f0 v{} Ra0 Rb0 Rc0 Rd0 Re0 Eev0 Er1 Eb1 r{} p{} y{} TrX0 TrY0 TrZ0 Tpy0 Tpp0 j0 a0 b0 c0 d{} e{} g0 t0 Va1 Vb0 Vc0 Vd0 Vx0 Vy0 Vm5 n\"{name}\"\n",
            k.width,
            k.height,
            real(hfov.to_degrees()),
            real(roll),
            real(pitch),
            real(yaw),
            real(d),
            real(e),
        );
    }
    s
}

fn nano(deg: f64) -> f64 {
    (deg * 1e9).round() / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_pitch_roll_rebuilds_the_rotation() {
        let rig = hemicam_core::RigSpec::prototype().build().unwrap();
        for i in 0..rig.cameras.len() {
            let r = rig.virtual_pose(i).rotation;
            let (y, p, ro) = yaw_pitch_roll(&r);
            let back = aimed(y.to_radians(), p.to_radians(), ro.to_radians());
            assert!(
                hemicam_core::geometry::rotation_angle_between(&r, &back) < 1e-7,
                "camera {i}"
            );
        }
        // Side camera k + 1 looks at azimuth k·60°, elevation 42.5°, upright.
        let (y, p, ro) = yaw_pitch_roll(&rig.virtual_pose(2).rotation);
        assert!((y + 60.0).abs() < 1e-9 && (p - 42.5).abs() < 1e-9 && ro.abs() < 1e-9);
    }
}
