//! Checkerboard poses as JSON (`board-truth.json`, `simulate --poses`):
//! `{"views": [{"cam_from_board": {"rotation": [[…]…], "translation_mm": […]}}…]}`.

use std::path::Path;

use hemicam_core::Pose;

use crate::IoError;

/// Reads the board poses of a JSON file; errors name the file and the view.
pub fn read(path: &Path) -> Result<Vec<Pose>, IoError> {
    let bad = |message: String| IoError::Format {
        path: path.to_path_buf(),
        message,
    };
    let bytes = crate::atomic::read(path)?;
    let v: serde_json::Value =
        serde_json::from_slice(&bytes).map_err(|e| bad(format!("not JSON ({e})")))?;
    let views = v["views"]
        .as_array()
        .ok_or_else(|| bad("no \"views\" array".into()))?;
    if views.is_empty() {
        return Err(bad("\"views\" is empty".into()));
    }
    views
        .iter()
        .enumerate()
        .map(|(i, view)| {
            let p = &view["cam_from_board"];
            let num = |x: &serde_json::Value, what: &str| {
                x.as_f64().filter(|f| f.is_finite()).ok_or_else(|| {
                    bad(format!(
                        "views[{i}].cam_from_board.{what} must be finite numbers"
                    ))
                })
            };
            let mut m = nalgebra::Matrix3::zeros();
            for r in 0..3 {
                for c in 0..3 {
                    m[(r, c)] = num(&p["rotation"][r][c], "rotation")?;
                }
            }
            if (m.transpose() * m - nalgebra::Matrix3::identity())
                .abs()
                .max()
                > 1e-6
                || m.determinant() < 0.0
            {
                return Err(bad(format!(
                    "views[{i}].cam_from_board.rotation is not a rotation"
                )));
            }
            let t = nalgebra::Vector3::new(
                num(&p["translation_mm"][0], "translation_mm")?,
                num(&p["translation_mm"][1], "translation_mm")?,
                num(&p["translation_mm"][2], "translation_mm")?,
            );
            Ok(Pose {
                rotation: nalgebra::Rotation3::from_matrix_unchecked(m),
                translation: t,
            })
        })
        .collect()
}
