//! Designs as JSON (`hemicam design --json`): the optimal design of N faces and a
//! general design's figures (optics §2), angles in degrees.

use hemicam_core::design::{self, GeneralDesign};
use serde_json::{json, Value};

/// The record of the optimal design of `faces` faces for sensor aspect `aspect`, or why
/// there is none.
pub fn optimal(faces: u32, aspect: f64) -> Value {
    match design::optimal(faces, aspect) {
        Ok(d) => json!({
            "faces": faces,
            "aspect": aspect,
            "feasible": true,
            "reason": null,
            "tilt_deg": d.tilt.to_degrees(),
            "utilization": d.utilization,
            "side_vfov_deg": d.side_vfov.to_degrees(),
            "total_vfov_deg": d.total_vfov.to_degrees(),
            "slope_min_deg": d.slope_min.to_degrees(),
            "slope_max_deg": d.slope_max.to_degrees(),
            "shapes": json!(d.shapes),
        }),
        Err(why) => json!({
            "faces": faces,
            "aspect": aspect,
            "feasible": false,
            "reason": why.to_string(),
            "tilt_deg": null,
            "utilization": null,
            "side_vfov_deg": null,
            "total_vfov_deg": null,
            "slope_min_deg": null,
            "slope_max_deg": null,
            "shapes": null,
        }),
    }
}

/// The figures of a general design `g` of `faces` faces (tilt and the two fields of
/// view as given, degrees).
pub fn general(
    g: &GeneralDesign,
    faces: u32,
    aspect: f64,
    tilt_deg: f64,
    side: f64,
    centre: f64,
) -> Value {
    json!({
        "faces": faces,
        "aspect": aspect,
        "tilt_deg": tilt_deg,
        "side_vfov_deg": side,
        "centre_vfov_deg": centre,
        "utilization": g.utilization,
        "trapezoid_width_fraction": g.trapezoid.width_fraction(aspect),
        "trapezoid_base_angle_deg": g.trapezoid.base_angle().to_degrees(),
        "total_vfov_deg": g.total_vfov.to_degrees(),
        "contiguity_gap_deg": g.contiguity_gap.to_degrees(),
        "resolution_ratio": g.resolution_ratio,
        "slope_min_deg": g.slope_min.to_degrees(),
        "slope_max_deg": g.slope_max.to_degrees(),
        "shapes": json!(g.shapes),
    })
}
