//! A rig described for people and scripts (`hemicam rig show`): its design, prism and
//! cameras as JSON.

use hemicam_core::geometry::rotation_angle_between;
use hemicam_core::rig::{CameraRole, EdgeSide, Rig};
use hemicam_core::rig_file;
use serde_json::{json, Value};

fn edge_name(side: EdgeSide) -> &'static str {
    match side {
        EdgeSide::Top => "top",
        EdgeSide::Bottom => "bottom",
        EdgeSide::Left => "left",
        EdgeSide::Right => "right",
    }
}

/// Azimuth and elevation of a direction (degrees).
fn az_el(v: &nalgebra::Vector3<f64>) -> (f64, f64) {
    let mut az = v.y.atan2(v.x).to_degrees().rem_euclid(360.0);
    if az > 360.0 - 1e-9 {
        az = 0.0; // −0.0000…1° is 0°, not 360°
    }
    let el = v.z.atan2((v.x * v.x + v.y * v.y).sqrt()).to_degrees();
    (az, el)
}

/// The rig as `rig show --json` gives it: the file's format, the design with its
/// figures, the prism, and every camera with its pose, the ideal and virtual poses,
/// its lens (and its intrinsics' standard deviations, where recorded), the mirror edges
/// it sees and its photometric model.
pub fn summary(rig: &Rig) -> Value {
    let k0 = &rig.cameras[0].intrinsics;
    let g = rig.design.evaluate(k0.height as f64 / k0.width as f64);
    let cameras: Vec<Value> = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let pose = c.rig_from_cam;
            let ideal = rig.ideal_pose(i);
            let virt = rig.virtual_pose(i);
            let (az, el) = az_el(&pose.axis(2));
            let (vaz, vel) = az_el(&virt.axis(2));
            let p = pose.origin();
            json!({
                "name": c.name,
                "role": match c.role { CameraRole::Centre => "centre", CameraRole::Side { .. } => "side" },
                "face": match c.role { CameraRole::Centre => Value::Null, CameraRole::Side { face } => json!(face) },
                "size": [c.intrinsics.width, c.intrinsics.height],
                "focal_mm": c.focal_mm(),
                "focal_px": c.intrinsics.fx,
                "f_number": c.f_number(),
                "hfov_deg": c.intrinsics.hfov().to_degrees(),
                "vfov_deg": c.intrinsics.vfov().to_degrees(),
                "position_mm": [p.x, p.y, p.z],
                "axis_azimuth_deg": az,
                "axis_elevation_deg": el,
                "virtual_position_mm": [virt.translation.x, virt.translation.y, virt.translation.z],
                "virtual_axis_azimuth_deg": vaz,
                "virtual_axis_elevation_deg": vel,
                "offset_from_ideal_mm": (pose.translation - ideal.translation).norm(),
                "rotation_from_ideal_deg": rotation_angle_between(&pose.rotation, &ideal.rotation).to_degrees(),
                "visible_edges": rig.visible_edges(i).iter().map(|e| match c.role {
                    CameraRole::Centre => format!("face {} top", e.face),
                    CameraRole::Side { .. } => edge_name(e.side).to_string(),
                }).collect::<Vec<_>>(),
                "intrinsics_sd_px": c.intrinsics_sd_px.map(|s| json!({"fx": s[0], "fy": s[1], "cx": s[2], "cy": s[3]})),
                "alpha_map": c.alpha_map,
                "photometric": (!c.photometric.is_identity()).then(|| {
                    let m = &c.photometric;
                    let fall = |deg: f64| m.vignetting.factor(deg.to_radians().tan().powi(2));
                    json!({
                        "response": m.response.describe(),
                        "exposure": m.exposure,
                        "white_balance": m.white_balance,
                        "vignetting_cos4": m.vignetting.cos4,
                        "vignetting_poly": m.vignetting.poly,
                        "falloff_at_20_deg": fall(20.0),
                    })
                }),
            })
        })
        .collect();
    let p = &rig.prism;
    json!({
        "format": rig_file::FORMAT,
        "name": rig.name,
        "faces": rig.faces(),
        "fov_deg": [360.0, rig.design.total_vfov_deg()],
        "design": {
            "tilt_deg": rig.design.tilt_deg,
            "side_vfov_deg": rig.design.side_vfov_deg,
            "centre_vfov_deg": rig.design.centre_vfov_deg,
            "utilization": g.utilization,
            "contiguity_gap_deg": g.contiguity_gap.to_degrees(),
            "resolution_ratio": g.resolution_ratio,
        },
        "prism": {
            "slope_deg": p.slope_deg,
            "across_flats_mm": 2.0 * p.apothem_mm,
            "height_mm": p.mirror_top_mm - p.body_bottom_mm,
            "mirror_bottom_mm": p.mirror_bottom_mm,
            "mirror_top_mm": p.mirror_top_mm,
            "transition_mm": p.transition_mm,
            "wall_mm": p.wall_mm,
        },
        "cameras": cameras,
    })
}
