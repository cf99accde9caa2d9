//! COLMAP's text model: `cameras.txt`, `images.txt` and an empty `points3D.txt`.
//!
//! One COLMAP camera and one image per rig camera, each the virtual camera at O: the
//! `OPENCV` model (fx, fy, cx, cy, k1, k2, p1, p2) with the mirrored frame's intrinsics
//! ([`hemicam_core::Rig::virtual_intrinsics`]), or `FULL_OPENCV` where k3 is not zero
//! (its rational terms zero). COLMAP's pixel coordinates put the top-left pixel's centre
//! at (0.5, 0.5), so the principal point moves by half a pixel. An image's pose is
//! COLMAP's `cam_from_world` (quaternion w x y z, then the translation), the rig frame
//! being the world and millimetres its unit. The image names are the frames the virtual
//! cameras see (`images/camK.png`, side frames mirrored), which the export writes when
//! it is given the frames.

use hemicam_core::Rig;
use nalgebra::UnitQuaternion;

use super::real;

/// The three files of the model, as (name, text).
pub fn model(rig: &Rig) -> [(&'static str, String); 3] {
    let mut cameras = String::from(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    );
    let mut images = String::from(
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    cameras += &format!("# Number of cameras: {}\n", rig.cameras.len());
    images += &format!(
        "# Number of images: {}, mean observations per image: 0\n",
        rig.cameras.len()
    );
    for (i, cam) in rig.cameras.iter().enumerate() {
        let id = i + 1;
        let k = rig.virtual_intrinsics(i);
        let d = k.dist;
        let (cx, cy) = (k.cx + 0.5, k.cy + 0.5);
        let mut params = vec![k.fx, k.fy, cx, cy, d.k1, d.k2, d.p1, d.p2];
        let model = if d.k3 == 0.0 {
            "OPENCV"
        } else {
            params.extend([d.k3, 0.0, 0.0, 0.0]);
            "FULL_OPENCV"
        };
        let params: Vec<String> = params.iter().map(|&v| real(v)).collect();
        cameras += &format!(
            "{id} {model} {} {} {}\n",
            k.width,
            k.height,
            params.join(" ")
        );
        let cam_from_rig = rig.virtual_pose(i).inverse();
        let q = UnitQuaternion::from_rotation_matrix(&cam_from_rig.rotation);
        // One sign of the quaternion, w ≥ 0, so the text is the same for the same pose.
        let q = if q.w < 0.0 {
            -q.into_inner()
        } else {
            q.into_inner()
        };
        let t = cam_from_rig.translation;
        images += &format!(
            "{id} {} {} {} {} {} {} {} {id} images/{}.png\n\n",
            real(q.w),
            real(q.i),
            real(q.j),
            real(q.k),
            real(t.x),
            real(t.y),
            real(t.z),
            cam.name
        );
    }
    let points = String::from(
        "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n# Number of points: 0, mean track length: 0\n",
    );
    [
        ("cameras.txt", cameras),
        ("images.txt", images),
        ("points3D.txt", points),
    ]
}
