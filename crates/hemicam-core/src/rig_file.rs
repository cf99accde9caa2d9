//! The rig file, `format = "hemicam-rig/4"` (documented in `docs/rig-format.md`).
//!
//! TOML with one `[design]` table, one `[prism]` table and one `[[cameras]]` table per
//! camera (`cam0` the centre camera, then the side cameras of faces 0…N−1), each with its
//! `rig_from_cam` pose and, where it is not the ideal camera, its `photometric` model.
//! Version 1 files (no photometric models) are read as well. Reading refuses unknown and missing fields, non-finite and
//! out-of-range numbers, a camera count that does not match the faces and rotations that
//! are not orthonormal. Writing is canonical, so reading then writing a rig file gives the
//! same bytes.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{Distortion, Intrinsics};
use crate::geometry::Pose;
use crate::photometric::{Photometric, Response, Vignetting};
use crate::rig::{Camera, CameraRole, Lens, Prism, Rig, RigDesign};
use crate::RigError;

/// The format tag of the current rig file version (4 added `intrinsics_sd_px`).
pub const FORMAT: &str = "hemicam-rig/4";

/// The format tag of version 3, which had no `intrinsics_sd_px`; still read.
pub const FORMAT_V3: &str = "hemicam-rig/3";

/// The format tag of version 2, which had no `direct_map`; still read.
pub const FORMAT_V2: &str = "hemicam-rig/2";

/// The format tag of version 1, which had no photometric models; still read.
pub const FORMAT_V1: &str = "hemicam-rig/1";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigFile {
    format: String,
    name: String,
    design: DesignFile,
    prism: PrismFile,
    cameras: Vec<CameraFile>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DesignFile {
    faces: u32,
    tilt_deg: f64,
    side_vfov_deg: f64,
    centre_vfov_deg: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PrismFile {
    slope_deg: f64,
    apothem_mm: f64,
    mirror_bottom_mm: f64,
    mirror_top_mm: f64,
    body_bottom_mm: f64,
    transition_mm: f64,
    wall_mm: f64,
    reflectance: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    name: String,
    role: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    face: Option<u32>,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    dist: [f64; 5],
    pixel_pitch_mm: f64,
    aperture_mm: f64,
    focus_mm: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    intrinsics_sd_px: Option<[f64; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    alpha_map: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    direct_map: Option<String>,
    rig_from_cam: PoseFile,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    photometric: Option<PhotometricFile>,
}

fn one() -> f64 {
    1.0
}

fn ones() -> [f64; 3] {
    [1.0; 3]
}

fn srgb() -> String {
    "srgb".into()
}

/// A camera's photometric model; every field defaults to the ideal camera's.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PhotometricFile {
    #[serde(default = "srgb")]
    response: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    gamma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    curve: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    inverse: Option<Vec<f64>>,
    #[serde(default = "one")]
    exposure: f64,
    #[serde(default = "ones")]
    white_balance: [f64; 3],
    #[serde(default)]
    vignetting_cos4: bool,
    #[serde(default)]
    vignetting_poly: [f64; 3],
}

impl PhotometricFile {
    fn of(p: &Photometric) -> Option<Self> {
        if p.is_identity() {
            return None;
        }
        let (response, gamma, curve, inverse) = match &p.response {
            Response::Linear => ("linear", None, None, None),
            Response::Srgb => ("srgb", None, None, None),
            Response::Gamma(g) => ("gamma", Some(*g), None, None),
            Response::Curve(c) => ("curve", None, Some(*c), None),
            Response::Table(t) => ("table", None, None, Some(t.clone())),
        };
        Some(PhotometricFile {
            response: response.into(),
            gamma,
            curve,
            inverse,
            exposure: p.exposure,
            white_balance: p.white_balance,
            vignetting_cos4: p.vignetting.cos4,
            vignetting_poly: p.vignetting.poly,
        })
    }

    /// The model as written; its numbers are checked with the rest of the camera by
    /// [`validate`].
    fn model(self, field: &dyn Fn(&str) -> String) -> Result<Photometric, RigError> {
        let extra = |name: &str, present: bool| -> Result<(), RigError> {
            if present {
                Err(invalid(
                    field(&format!("photometric.{name}")),
                    format!("does not belong to response = {:?}", self.response),
                ))
            } else {
                Ok(())
            }
        };
        let response = match self.response.as_str() {
            "linear" | "srgb" | "gamma" | "curve" | "table" => {
                extra("gamma", self.gamma.is_some() && self.response != "gamma")?;
                extra("curve", self.curve.is_some() && self.response != "curve")?;
                extra("inverse", self.inverse.is_some() && self.response != "table")?;
                match self.response.as_str() {
                    "linear" => Response::Linear,
                    "srgb" => Response::Srgb,
                    "gamma" => Response::Gamma(self.gamma.ok_or_else(|| {
                        invalid(field("photometric.gamma"), "response = \"gamma\" needs it")
                    })?),
                    "curve" => Response::Curve(self.curve.ok_or_else(|| {
                        invalid(field("photometric.curve"), "response = \"curve\" needs it")
                    })?),
                    _ => Response::Table(self.inverse.clone().ok_or_else(|| {
                        invalid(field("photometric.inverse"), "response = \"table\" needs it")
                    })?),
                }
            }
            other => {
                return Err(invalid(
                    field("photometric.response"),
                    format!("is {other:?}, expected \"linear\", \"srgb\", \"gamma\", \"curve\" or \"table\""),
                ))
            }
        };
        Ok(Photometric {
            response,
            exposure: self.exposure,
            white_balance: self.white_balance,
            vignetting: Vignetting {
                cos4: self.vignetting_cos4,
                poly: self.vignetting_poly,
            },
        })
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseFile {
    rotation: [[f64; 3]; 3],
    translation_mm: [f64; 3],
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> RigError {
    RigError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Parses and validates a rig file's text.
pub fn rig_from_toml(text: &str) -> Result<Rig, RigError> {
    let file: RigFile = toml::from_str(text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
        RigError::Parse {
            line,
            message: e.message().trim().to_string(),
        }
    })?;
    if ![FORMAT, FORMAT_V3, FORMAT_V2, FORMAT_V1].contains(&file.format.as_str()) {
        return Err(invalid(
            "format",
            format!(
                "is {:?}, this hemicam reads {FORMAT:?}, {FORMAT_V3:?}, {FORMAT_V2:?} and {FORMAT_V1:?}",
                file.format
            ),
        ));
    }
    let v1 = file.format == FORMAT_V1;
    let before_v3 = v1 || file.format == FORMAT_V2;
    let before_v4 = file.format != FORMAT;
    let design = RigDesign {
        faces: file.design.faces,
        tilt_deg: file.design.tilt_deg,
        side_vfov_deg: file.design.side_vfov_deg,
        centre_vfov_deg: file.design.centre_vfov_deg,
    };
    let p = &file.prism;
    let prism = Prism {
        faces: file.design.faces,
        slope_deg: p.slope_deg,
        apothem_mm: p.apothem_mm,
        mirror_bottom_mm: p.mirror_bottom_mm,
        mirror_top_mm: p.mirror_top_mm,
        body_bottom_mm: p.body_bottom_mm,
        transition_mm: p.transition_mm,
        wall_mm: p.wall_mm,
        reflectance: p.reflectance,
    };
    let mut cameras = Vec::with_capacity(file.cameras.len());
    for (i, c) in file.cameras.into_iter().enumerate() {
        let field = |f: &str| format!("cameras[{i}].{f}");
        let role = match (c.role.as_str(), c.face) {
            ("centre", None) => CameraRole::Centre,
            ("centre", Some(_)) => {
                return Err(invalid(field("face"), "a centre camera has no face"))
            }
            ("side", Some(face)) => CameraRole::Side { face },
            ("side", None) => {
                return Err(invalid(field("face"), "a side camera needs its face index"))
            }
            (other, _) => {
                return Err(invalid(
                    field("role"),
                    format!("is {other:?}, expected \"centre\" or \"side\""),
                ))
            }
        };
        let r = c.rig_from_cam.rotation;
        for (row, vals) in r.iter().enumerate() {
            for (col, v) in vals.iter().enumerate() {
                if !v.is_finite() {
                    return Err(invalid(
                        field(&format!("rig_from_cam.rotation[{row}][{col}]")),
                        "is not a finite number",
                    ));
                }
            }
        }
        let m = Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        );
        let t = c.rig_from_cam.translation_mm;
        let photometric = match c.photometric {
            None => Photometric::IDEAL,
            Some(_) if v1 => {
                return Err(invalid(
                    field("photometric"),
                    format!("needs format = {FORMAT:?} ({FORMAT_V1:?} has no photometric models)"),
                ))
            }
            Some(p) => p.model(&field)?,
        };
        if c.direct_map.is_some() && before_v3 {
            return Err(invalid(
                field("direct_map"),
                format!("needs format = {FORMAT:?} (versions before 3 have no direct maps)"),
            ));
        }
        if c.intrinsics_sd_px.is_some() && before_v4 {
            return Err(invalid(
                field("intrinsics_sd_px"),
                format!("needs format = {FORMAT:?} (versions before 4 have no intrinsics' standard deviations)"),
            ));
        }
        cameras.push(Camera {
            name: c.name,
            role,
            intrinsics: Intrinsics {
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                dist: Distortion::from_array(c.dist),
            },
            lens: Lens {
                pixel_pitch_mm: c.pixel_pitch_mm,
                aperture_mm: c.aperture_mm,
                focus_mm: c.focus_mm,
            },
            rig_from_cam: Pose {
                rotation: Rotation3::from_matrix_unchecked(m),
                translation: Vector3::new(t[0], t[1], t[2]),
            },
            intrinsics_sd_px: c.intrinsics_sd_px,
            alpha_map: c.alpha_map,
            direct_map: c.direct_map,
            photometric,
        });
    }
    let rig = Rig {
        name: file.name,
        design,
        prism,
        cameras,
    };
    validate(&rig)?;
    Ok(rig)
}

/// Writes a rig file's text (canonical: fixed field order, shortest round-trip floats).
pub fn rig_to_toml(rig: &Rig) -> String {
    let file = RigFile {
        format: FORMAT.to_string(),
        name: rig.name.clone(),
        design: DesignFile {
            faces: rig.design.faces,
            tilt_deg: rig.design.tilt_deg,
            side_vfov_deg: rig.design.side_vfov_deg,
            centre_vfov_deg: rig.design.centre_vfov_deg,
        },
        prism: PrismFile {
            slope_deg: rig.prism.slope_deg,
            apothem_mm: rig.prism.apothem_mm,
            mirror_bottom_mm: rig.prism.mirror_bottom_mm,
            mirror_top_mm: rig.prism.mirror_top_mm,
            body_bottom_mm: rig.prism.body_bottom_mm,
            transition_mm: rig.prism.transition_mm,
            wall_mm: rig.prism.wall_mm,
            reflectance: rig.prism.reflectance,
        },
        cameras: rig
            .cameras
            .iter()
            .map(|c| {
                let m = c.rig_from_cam.rotation.matrix();
                let k = &c.intrinsics;
                CameraFile {
                    name: c.name.clone(),
                    role: match c.role {
                        CameraRole::Centre => "centre".into(),
                        CameraRole::Side { .. } => "side".into(),
                    },
                    face: match c.role {
                        CameraRole::Centre => None,
                        CameraRole::Side { face } => Some(face),
                    },
                    width: k.width,
                    height: k.height,
                    fx: k.fx,
                    fy: k.fy,
                    cx: k.cx,
                    cy: k.cy,
                    dist: k.dist.to_array(),
                    pixel_pitch_mm: c.lens.pixel_pitch_mm,
                    aperture_mm: c.lens.aperture_mm,
                    focus_mm: c.lens.focus_mm,
                    intrinsics_sd_px: c.intrinsics_sd_px,
                    alpha_map: c.alpha_map.clone(),
                    direct_map: c.direct_map.clone(),
                    rig_from_cam: PoseFile {
                        rotation: [
                            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
                        ],
                        translation_mm: [
                            c.rig_from_cam.translation.x,
                            c.rig_from_cam.translation.y,
                            c.rig_from_cam.translation.z,
                        ],
                    },
                    photometric: PhotometricFile::of(&c.photometric),
                }
            })
            .collect(),
    };
    let body = toml::to_string(&file).unwrap_or_else(|e| format!("# serialisation failed: {e}\n"));
    format!("# hemicam rig file; format documented in docs/rig-format.md\n{body}")
}

fn finite(field: &str, v: f64) -> Result<f64, RigError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(field, format!("must be a finite number, got {v}")))
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), RigError> {
    finite(field, v)?;
    if v > lo && v < hi {
        Ok(())
    } else {
        Err(invalid(field, format!("must be {what}, got {v}")))
    }
}

/// Checks the invariants of a rig.
pub(crate) fn validate(rig: &Rig) -> Result<(), RigError> {
    let d = &rig.design;
    if !(3..=64).contains(&d.faces) {
        return Err(invalid(
            "design.faces",
            format!("must be between 3 and 64, got {}", d.faces),
        ));
    }
    in_range(
        "design.tilt_deg",
        d.tilt_deg,
        -90.0,
        90.0,
        "between -90 and 90 degrees",
    )?;
    in_range(
        "design.side_vfov_deg",
        d.side_vfov_deg,
        0.0,
        180.0,
        "between 0 and 180 degrees",
    )?;
    in_range(
        "design.centre_vfov_deg",
        d.centre_vfov_deg,
        0.0,
        180.0,
        "between 0 and 180 degrees",
    )?;
    let p = &rig.prism;
    in_range(
        "prism.slope_deg",
        p.slope_deg,
        0.0,
        180.0,
        "between 0 and 180 degrees",
    )?;
    in_range("prism.apothem_mm", p.apothem_mm, 0.0, 1e5, "positive")?;
    finite("prism.mirror_bottom_mm", p.mirror_bottom_mm)?;
    finite("prism.mirror_top_mm", p.mirror_top_mm)?;
    finite("prism.body_bottom_mm", p.body_bottom_mm)?;
    if p.mirror_top_mm <= p.mirror_bottom_mm {
        return Err(invalid(
            "prism.mirror_top_mm",
            format!(
                "must lie above prism.mirror_bottom_mm ({} ≤ {})",
                p.mirror_top_mm, p.mirror_bottom_mm
            ),
        ));
    }
    if p.body_bottom_mm > p.mirror_bottom_mm {
        return Err(invalid(
            "prism.body_bottom_mm",
            format!(
                "must not lie above prism.mirror_bottom_mm ({} > {})",
                p.body_bottom_mm, p.mirror_bottom_mm
            ),
        ));
    }
    if p.mirror_top_mm <= 0.0 {
        return Err(invalid(
            "prism.mirror_top_mm",
            "must lie above O (positive)",
        ));
    }
    in_range("prism.wall_mm", p.wall_mm, 0.0, 1e5, "positive")?;
    finite("prism.transition_mm", p.transition_mm)?;
    if p.transition_mm < 0.0 {
        return Err(invalid("prism.transition_mm", "must not be negative"));
    }
    finite("prism.reflectance", p.reflectance)?;
    if !(0.0..=1.0).contains(&p.reflectance) {
        return Err(invalid(
            "prism.reflectance",
            format!("must be in 0…1, got {}", p.reflectance),
        ));
    }
    for z in [p.body_bottom_mm, p.mirror_top_mm] {
        if p.apothem_at(z) <= 0.0 {
            return Err(invalid(
                "prism.slope_deg",
                format!("the faces meet the axis at height {z} mm"),
            ));
        }
    }
    if p.inner_top_apothem() <= 0.0 {
        return Err(invalid(
            "prism.transition_mm",
            "is wider than the top opening",
        ));
    }
    if p.inner_wall_apothem() <= 0.0 || p.taper_start_mm() >= p.mirror_top_mm {
        return Err(invalid(
            "prism.wall_mm",
            "leaves no room inside the body for the centre camera",
        ));
    }
    let want = d.faces as usize + 1;
    if rig.cameras.len() != want {
        return Err(invalid(
            "cameras",
            format!(
                "{} faces need {want} cameras (cam0 and one per face), found {}",
                d.faces,
                rig.cameras.len()
            ),
        ));
    }
    for (i, c) in rig.cameras.iter().enumerate() {
        let f = |name: &str| format!("cameras[{i}].{name}");
        if c.name != format!("cam{i}") {
            return Err(invalid(
                f("name"),
                format!("must be \"cam{i}\", got {:?}", c.name),
            ));
        }
        let expected_role = if i == 0 {
            CameraRole::Centre
        } else {
            CameraRole::Side { face: i as u32 - 1 }
        };
        if c.role != expected_role {
            let want = match expected_role {
                CameraRole::Centre => "role = \"centre\"".to_string(),
                CameraRole::Side { face } => format!("role = \"side\", face = {face}"),
            };
            return Err(invalid(f("role"), format!("{} must have {want}", c.name)));
        }
        let k = &c.intrinsics;
        for (name, v) in [("width", k.width), ("height", k.height)] {
            if v == 0 || v > 16384 {
                return Err(invalid(f(name), format!("must be 1…16384 pixels, got {v}")));
            }
        }
        in_range(&f("fx"), k.fx, 0.0, 1e6, "positive")?;
        in_range(&f("fy"), k.fy, 0.0, 1e6, "positive")?;
        let (w, h) = (k.width as f64, k.height as f64);
        in_range(
            &f("cx"),
            k.cx,
            -w,
            2.0 * w,
            "within a sensor width of the image",
        )?;
        in_range(
            &f("cy"),
            k.cy,
            -h,
            2.0 * h,
            "within a sensor height of the image",
        )?;
        for (j, v) in k.dist.to_array().iter().enumerate() {
            finite(&format!("cameras[{i}].dist[{j}]"), *v)?;
        }
        in_range(
            &f("pixel_pitch_mm"),
            c.lens.pixel_pitch_mm,
            0.0,
            1.0,
            "positive and below 1 mm",
        )?;
        finite(&f("aperture_mm"), c.lens.aperture_mm)?;
        if c.lens.aperture_mm < 0.0 {
            return Err(invalid(f("aperture_mm"), "must not be negative"));
        }
        in_range(
            &f("focus_mm"),
            c.lens.focus_mm,
            0.0,
            f64::INFINITY,
            "positive",
        )?;
        let m = c.rig_from_cam.rotation.matrix();
        let err = (m.transpose() * m - Matrix3::identity()).abs().max();
        if err > 1e-6 {
            return Err(invalid(
                f("rig_from_cam.rotation"),
                format!("is not orthonormal (|RᵀR − I| = {err:.2e})"),
            ));
        }
        if m.determinant() < 0.0 {
            return Err(invalid(
                f("rig_from_cam.rotation"),
                "is a reflection (determinant −1), not a rotation",
            ));
        }
        for (j, v) in c.rig_from_cam.translation.iter().enumerate() {
            finite(
                &format!("cameras[{i}].rig_from_cam.translation_mm[{j}]"),
                *v,
            )?;
        }
        if let Some(sd) = c.intrinsics_sd_px {
            for (j, v) in sd.iter().enumerate() {
                if !(v.is_finite() && *v >= 0.0) {
                    return Err(invalid(
                        format!("cameras[{i}].intrinsics_sd_px[{j}]"),
                        format!("must be a finite standard deviation ≥ 0, got {v}"),
                    ));
                }
            }
        }
        for (name, path) in [("alpha_map", &c.alpha_map), ("direct_map", &c.direct_map)] {
            if path.as_ref().is_some_and(|p| p.is_empty()) {
                return Err(invalid(f(name), "is empty"));
            }
        }
        if c.direct_map.is_some() && c.alpha_map.is_none() {
            return Err(invalid(f("direct_map"), "needs an alpha_map beside it"));
        }
        if let Err((name, why)) = c.photometric.check(c.intrinsics.corner_r2()) {
            return Err(invalid(f(&format!("photometric.{name}")), why));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::RigSpec;

    fn prototype_text() -> String {
        rig_to_toml(&RigSpec::prototype().build().unwrap())
    }

    #[test]
    fn read_then_write_gives_the_same_file() {
        let text = prototype_text();
        let rig = rig_from_toml(&text).unwrap();
        assert_eq!(rig_to_toml(&rig), text);
        assert_eq!(rig, RigSpec::prototype().build().unwrap());
    }

    fn expect_err(text: &str, needle: &str) {
        match rig_from_toml(text) {
            Ok(_) => panic!("accepted a bad rig; wanted an error containing {needle:?}"),
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(needle),
                    "error {msg:?} does not mention {needle:?}"
                );
                assert!(!msg.contains('\n'), "error is not one line: {msg:?}");
            }
        }
    }

    #[test]
    fn refuses_bad_files() {
        let good = prototype_text();
        expect_err(&good.replacen("fx = ", "focal = ", 1), "focal");
        expect_err(&good.replacen("slope_deg = 90.0\n", "", 1), "slope_deg");
        expect_err(&good.replacen("faces = 6", "faces = 5", 1), "cameras");
        expect_err(
            &good.replacen("apothem_mm = 34.77", "apothem_mm = nan", 1),
            "prism.apothem_mm",
        );
        expect_err(
            &good.replacen("apothem_mm = 34.77", "apothem_mm = -1.0", 1),
            "prism.apothem_mm",
        );
        expect_err(
            &good.replacen("hemicam-rig/4", "hemicam-rig/9", 1),
            "format",
        );
        expect_err(&good.replacen("fy = ", "fy = -", 1), "cameras[0].fy");
        expect_err(
            &good.replacen("rotation = [[1.0", "rotation = [[1.5", 1),
            "cameras[0].rig_from_cam.rotation",
        );
        expect_err(
            &good.replacen("rotation = [[1.0", "rotation = [[-1.0", 1),
            "reflection",
        );
        expect_err(
            &good.replacen("name = \"cam3\"", "name = \"cam9\"", 1),
            "cameras[3].name",
        );
        expect_err("format = ", "line 1");
    }

    /// The prototype with a photometric model on cam2.
    fn with_photometric(p: Photometric) -> String {
        let mut rig = RigSpec::prototype().build().unwrap();
        rig.cameras[2].photometric = p;
        rig_to_toml(&rig)
    }

    #[test]
    fn photometric_models_round_trip() {
        let table: Vec<f64> = (0..256).map(|i| (i as f64 / 255.0).powf(2.1)).collect();
        for response in [
            Response::Linear,
            Response::Gamma(2.4),
            Response::Curve([0.02, -0.01, 0.005]),
            Response::Table(table),
        ] {
            let p = Photometric {
                response,
                exposure: 1.17,
                white_balance: [0.93, 1.0, 1.08],
                vignetting: Vignetting {
                    cos4: true,
                    poly: [-0.2, 0.05, 0.0],
                },
            };
            let text = with_photometric(p.clone());
            let rig = rig_from_toml(&text).unwrap();
            assert_eq!(rig.cameras[2].photometric, p);
            assert!(rig.cameras[1].photometric.is_identity());
            assert_eq!(rig_to_toml(&rig), text);
        }
    }

    #[test]
    fn direct_maps_need_version_3_and_an_alpha_map() {
        let mut rig = RigSpec::prototype().build().unwrap();
        rig.cameras[1].alpha_map = Some("alpha/cam1.exr".into());
        rig.cameras[1].direct_map = Some("alpha/cam1-direct.exr".into());
        let text = rig_to_toml(&rig);
        assert_eq!(rig_from_toml(&text).unwrap(), rig);
        expect_err(
            &text.replacen("hemicam-rig/4", "hemicam-rig/2", 1),
            "cameras[1].direct_map",
        );
        expect_err(
            &text.replacen("alpha_map = \"alpha/cam1.exr\"\n", "", 1),
            "cameras[1].direct_map",
        );
        // Version 2 files without direct maps are still read.
        let v2 = prototype_text().replacen("hemicam-rig/4", "hemicam-rig/2", 1);
        assert!(rig_from_toml(&v2).is_ok());
        // So are version 3 files with them.
        assert_eq!(
            rig_from_toml(&text.replacen("hemicam-rig/4", "hemicam-rig/3", 1)).unwrap(),
            rig
        );
    }

    #[test]
    fn intrinsics_standard_deviations_need_version_4_and_are_checked() {
        let mut rig = RigSpec::prototype().build().unwrap();
        rig.cameras[3].intrinsics_sd_px = Some([0.81, 0.79, 0.15, 0.11]);
        let text = rig_to_toml(&rig);
        assert!(text.contains("intrinsics_sd_px = [0.81, 0.79, 0.15, 0.11]"));
        assert_eq!(rig_from_toml(&text).unwrap(), rig);
        assert_eq!(rig_to_toml(&rig_from_toml(&text).unwrap()), text);
        let sd = "[0.81, 0.79, 0.15, 0.11]";
        for (from, to, needle) in [
            (
                "hemicam-rig/4",
                "hemicam-rig/3",
                "cameras[3].intrinsics_sd_px",
            ),
            (
                sd,
                "[0.81, 0.79, -0.15, 0.11]",
                "cameras[3].intrinsics_sd_px[2]",
            ),
            (
                sd,
                "[0.81, nan, 0.15, 0.11]",
                "cameras[3].intrinsics_sd_px[1]",
            ),
            (sd, "[0.81, 0.79, 0.15]", "line"),
        ] {
            expect_err(&text.replacen(from, to, 1), needle);
        }
    }

    #[test]
    fn reads_version_1_and_refuses_bad_photometric_models() {
        let ideal = prototype_text();
        let v1 = ideal.replacen("hemicam-rig/4", "hemicam-rig/1", 1);
        assert_eq!(
            rig_from_toml(&v1).unwrap(),
            RigSpec::prototype().build().unwrap()
        );
        let good = with_photometric(Photometric {
            exposure: 1.2,
            ..Photometric::IDEAL
        });
        assert!(good.contains("[cameras.photometric]"));
        expect_err(
            &good.replacen("hemicam-rig/4", "hemicam-rig/1", 1),
            "cameras[2].photometric",
        );
        expect_err(
            &good.replacen("exposure = 1.2", "exposure = -1.0", 1),
            "cameras[2].photometric.exposure",
        );
        expect_err(
            &good.replacen("response = \"srgb\"", "response = \"gamma\"", 1),
            "cameras[2].photometric.gamma",
        );
        expect_err(
            &good.replacen("response = \"srgb\"", "response = \"log\"", 1),
            "cameras[2].photometric.response",
        );
        expect_err(
            &good.replacen(
                "response = \"srgb\"",
                "response = \"gamma\"\ngamma = nan",
                1,
            ),
            "cameras[2].photometric.gamma",
        );
        expect_err(
            &good.replacen(
                "white_balance = [1.0, 1.0, 1.0]",
                "white_balance = [1.0, inf, 1.0]",
                1,
            ),
            "cameras[2].photometric.white_balance[1]",
        );
        expect_err(
            &good.replacen(
                "vignetting_poly = [0.0, 0.0, 0.0]",
                "vignetting_poly = [-2.0, 0.0, 0.0]",
                1,
            ),
            "cameras[2].photometric.vignetting_poly",
        );
    }
}
