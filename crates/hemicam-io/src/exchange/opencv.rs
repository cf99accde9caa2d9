//! OpenCV's FileStorage YAML: one `camK.yml` per camera, and intrinsics read back.
//!
//! The writer emits what `cv::FileStorage` writes for `fs << "camera_matrix" << K`
//! (`%YAML:1.0`, `!!opencv-matrix` maps with rows, cols, dt and data), under the key
//! names of OpenCV's own calibration sample (`image_width`, `image_height`,
//! `camera_matrix`, `distortion_coefficients`), so `cv2.FileStorage(path,
//! cv2.FILE_STORAGE_READ).getNode("camera_matrix").mat()` reads it.
//!
//! The reader takes the same subset of YAML back: top-level scalars and
//! `!!opencv-matrix` maps. It is written here because no crate reads OpenCV's dialect
//! (its `%YAML:1.0` directive and `!!opencv-matrix` tag are not YAML 1.2, which the
//! maintained YAML crates parse), and the subset is small.

use std::collections::BTreeMap;
use std::path::Path;

use hemicam_core::camera::Distortion;
use hemicam_core::geometry::Pose;
use hemicam_core::{CameraRole, Intrinsics, Rig};

use super::real;
use crate::IoError;

/// A row-major matrix in OpenCV's YAML notation.
fn matrix(name: &str, rows: usize, cols: usize, data: &[f64]) -> String {
    let values: Vec<String> = data.iter().map(|&v| real(v)).collect();
    format!(
        "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        values.join(", ")
    )
}

/// A pose as OpenCV's 4 × 4 homogeneous matrix (translation in mm).
#[rustfmt::skip]
fn pose_matrix(p: &Pose) -> [f64; 16] {
    let r = p.rotation.matrix();
    let t = p.translation;
    [
        r[(0, 0)], r[(0, 1)], r[(0, 2)], t.x,
        r[(1, 0)], r[(1, 1)], r[(1, 2)], t.y,
        r[(2, 0)], r[(2, 1)], r[(2, 2)], t.z,
        0.0, 0.0, 0.0, 1.0,
    ]
}

fn camera_matrix(k: &Intrinsics) -> [f64; 9] {
    [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]
}

/// The FileStorage YAML of camera `index`: the physical camera (image size, camera
/// matrix, distortion in OpenCV's order, `rig_from_cam`), then its virtual camera at O
/// (`virtual_camera_matrix`, `virtual_distortion_coefficients`, `rig_from_virtual`, and
/// `mirrored`: 1 where the virtual camera sees the frame mirrored left–right).
pub fn camera_yaml(rig: &Rig, index: usize) -> String {
    let cam = &rig.cameras[index];
    let k = cam.intrinsics;
    let v = rig.virtual_intrinsics(index);
    let mirrored = matches!(cam.role, CameraRole::Side { .. });
    let mut s = String::from("%YAML:1.0\n---\n");
    s += &format!("camera_name: \"{}\"\n", cam.name);
    s += &format!("image_width: {}\nimage_height: {}\n", k.width, k.height);
    s += &matrix("camera_matrix", 3, 3, &camera_matrix(&k));
    s += &matrix("distortion_coefficients", 1, 5, &k.dist.to_array());
    s += &matrix("rig_from_cam", 4, 4, &pose_matrix(&cam.rig_from_cam));
    s += &format!("mirrored: {}\n", u8::from(mirrored));
    s += &matrix("virtual_camera_matrix", 3, 3, &camera_matrix(&v));
    s += &matrix("virtual_distortion_coefficients", 1, 5, &v.dist.to_array());
    s += &matrix(
        "rig_from_virtual",
        4,
        4,
        &pose_matrix(&rig.virtual_pose(index)),
    );
    s
}

/// One value of a FileStorage file: a scalar's text or a matrix.
#[derive(Clone, Debug, PartialEq)]
pub enum Node {
    /// A scalar, as written (quotes removed).
    Scalar(String),
    /// An `!!opencv-matrix`: rows, cols and its data, row-major.
    Matrix {
        /// Row count.
        rows: usize,
        /// Column count.
        cols: usize,
        /// The values, row-major.
        data: Vec<f64>,
    },
}

/// The top-level keys of an OpenCV FileStorage YAML text (see the module for the subset
/// read). Errors name the line.
pub fn parse(text: &str) -> Result<BTreeMap<String, Node>, String> {
    let mut out = BTreeMap::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut i = 0;
    if !lines
        .first()
        .is_some_and(|l| l.trim_start().starts_with("%YAML"))
    {
        return Err("is not OpenCV FileStorage YAML (no %YAML:1.0 header on line 1)".into());
    }
    while i < lines.len() {
        let line = strip_comment(lines[i]);
        i += 1;
        let t = line.trim();
        if t.is_empty() || t.starts_with('%') || t == "---" || t == "..." {
            continue;
        }
        if line.starts_with([' ', '\t']) {
            return Err(format!(
                "line {i}: unexpected indentation (only top-level keys and matrices are read)"
            ));
        }
        let (key, value) = t
            .split_once(':')
            .ok_or_else(|| format!("line {i}: expected `key: value`, got {t:?}"))?;
        let (key, value) = (key.trim().to_string(), value.trim());
        if value.starts_with("!!opencv-matrix") {
            let start = i;
            let mut fields: BTreeMap<String, String> = BTreeMap::new();
            while i < lines.len() && lines[i].starts_with([' ', '\t']) {
                let l = strip_comment(lines[i]).trim().to_string();
                i += 1;
                if l.is_empty() {
                    continue;
                }
                let (k, v) = l
                    .split_once(':')
                    .ok_or_else(|| format!("line {i}: expected `field: value` in matrix {key}"))?;
                let mut v = v.trim().to_string();
                if k.trim() == "data" {
                    while !v.contains(']') && i < lines.len() {
                        v.push(' ');
                        v += strip_comment(lines[i]).trim();
                        i += 1;
                    }
                }
                fields.insert(k.trim().to_string(), v);
            }
            out.insert(key.clone(), matrix_node(&key, start, &fields)?);
        } else if value.is_empty() || value.starts_with('{') || value.starts_with('[') {
            // Sequences and nested maps are not needed for intrinsics: keep the key so a
            // caller can say what it found.
            out.insert(key, Node::Scalar(value.to_string()));
            while i < lines.len() && lines[i].starts_with([' ', '\t']) {
                i += 1;
            }
        } else {
            out.insert(key, Node::Scalar(value.trim_matches('"').to_string()));
        }
    }
    Ok(out)
}

fn strip_comment(line: &str) -> &str {
    // OpenCV never writes '#' inside values other than quoted strings.
    match line.find('#') {
        Some(at) if !line[..at].contains('"') => &line[..at],
        _ => line,
    }
}

fn matrix_node(key: &str, line: usize, f: &BTreeMap<String, String>) -> Result<Node, String> {
    let get = |name: &str| {
        f.get(name)
            .ok_or_else(|| format!("line {line}: matrix {key} has no `{name}`"))
    };
    let rows: usize = get("rows")?
        .parse()
        .map_err(|_| format!("line {line}: matrix {key}: rows is not a count"))?;
    let cols: usize = get("cols")?
        .parse()
        .map_err(|_| format!("line {line}: matrix {key}: cols is not a count"))?;
    let dt = get("dt")?;
    if !["d", "f", "i", "u", "s", "w", "c"].contains(&dt.as_str()) {
        return Err(format!(
            "line {line}: matrix {key}: dt {dt:?} is not a single-channel type"
        ));
    }
    let data = get("data")?;
    let inner = data
        .trim()
        .strip_prefix('[')
        .and_then(|d| d.strip_suffix(']'))
        .ok_or_else(|| format!("line {line}: matrix {key}: data is not a [ … ] list"))?;
    let data: Vec<f64> = inner
        .split(',')
        .map(str::trim)
        .filter(|v| !v.is_empty())
        .map(|v| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("line {line}: matrix {key}: {v:?} is not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(format!(
            "line {line}: matrix {key}: {rows}×{cols} needs {} values, data has {}",
            rows * cols,
            data.len()
        ));
    }
    Ok(Node::Matrix { rows, cols, data })
}

/// Intrinsics read from an OpenCV calibration file: the camera matrix (`camera_matrix`,
/// or `cameraMatrix`, `K`), the distortion coefficients (`distortion_coefficients`, or
/// `dist_coeffs`, `distCoeffs`, `D`: 4, 5, 8, 12 or 14 of them, where those past k3 must
/// be zero, hemicam's model being OpenCV's five-term one) and the image size
/// (`image_width`/`image_height`, or the caller's `size` where the file has none).
pub fn read_intrinsics(path: &Path, size: Option<(u32, u32)>) -> Result<Intrinsics, IoError> {
    let err = |message: String| IoError::Format {
        path: path.to_path_buf(),
        message,
    };
    let bytes = crate::atomic::read(path)?;
    let text = std::str::from_utf8(&bytes).map_err(|_| err("is not UTF-8 text".into()))?;
    let nodes = parse(text).map_err(err)?;
    let find = |names: &[&'static str]| -> Option<(&'static str, &Node)> {
        names.iter().find_map(|&n| nodes.get(n).map(|v| (n, v)))
    };
    let (kname, k) = find(&["camera_matrix", "cameraMatrix", "K"])
        .ok_or_else(|| err("has no camera_matrix (nor cameraMatrix, K)".into()))?;
    let k = match k {
        Node::Matrix {
            rows: 3,
            cols: 3,
            data,
        } => data.clone(),
        _ => return Err(err(format!("{kname}: must be a 3×3 !!opencv-matrix"))),
    };
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(err(format!(
            "{kname}: must be [fx 0 cx; 0 fy cy; 0 0 1] (skew and other entries are not modelled)"
        )));
    }
    if !(k[0] > 0.0 && k[4] > 0.0) {
        return Err(err(format!(
            "{kname}: fx and fy must be positive, got {} and {}",
            k[0], k[4]
        )));
    }
    let dist = match find(&["distortion_coefficients", "dist_coeffs", "distCoeffs", "D"]) {
        None => Distortion::NONE,
        Some((dname, Node::Matrix { rows, cols, data })) if *rows == 1 || *cols == 1 => {
            if ![4, 5, 8, 12, 14].contains(&data.len()) {
                return Err(err(format!(
                    "{dname}: has {} coefficients; OpenCV's models have 4, 5, 8, 12 or 14",
                    data.len()
                )));
            }
            if let Some(i) = data.iter().skip(5).position(|&c| c != 0.0) {
                return Err(err(format!(
                    "{dname}: coefficient {} is {} but hemicam's lens model is OpenCV's five-term one (k1 k2 p1 p2 k3): recalibrate without the rational, thin-prism or tilt terms",
                    i + 5,
                    data[i + 5]
                )));
            }
            let mut a = [0.0; 5];
            a[..data.len().min(5)].copy_from_slice(&data[..data.len().min(5)]);
            Distortion::from_array(a)
        }
        Some((dname, _)) => {
            return Err(err(format!(
                "{dname}: must be a 1×N or N×1 !!opencv-matrix"
            )))
        }
    };
    let dim = |name: &str| -> Result<Option<u32>, IoError> {
        match nodes.get(name) {
            None => Ok(None),
            Some(Node::Scalar(s)) => s
                .parse::<u32>()
                .ok()
                .filter(|&v| v > 0)
                .map(Some)
                .ok_or_else(|| err(format!("{name}: {s:?} is not a positive pixel count"))),
            Some(_) => Err(err(format!("{name}: must be a number"))),
        }
    };
    let (width, height) = match (dim("image_width")?, dim("image_height")?, size) {
        (Some(w), Some(h), Some((sw, sh))) if (w, h) != (sw, sh) => {
            return Err(err(format!(
                "image size {w}×{h} differs from the camera's {sw}×{sh}"
            )))
        }
        (Some(w), Some(h), _) => (w, h),
        (None, None, Some(s)) => s,
        _ => return Err(err("has no image_width and image_height".into())),
    };
    Ok(Intrinsics {
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        dist,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_written_reads_back() {
        let rig = hemicam_core::RigSpec::prototype().build().unwrap();
        let mut rig = rig;
        rig.cameras[3].intrinsics.dist = Distortion::from_array([-0.2, 0.05, 1e-3, -2e-4, 0.01]);
        let text = camera_yaml(&rig, 3);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cam3.yml");
        std::fs::write(&path, &text).unwrap();
        assert_eq!(
            read_intrinsics(&path, None).unwrap(),
            rig.cameras[3].intrinsics
        );
        let nodes = parse(&text).unwrap();
        assert_eq!(nodes["mirrored"], Node::Scalar("1".into()));
    }

    #[test]
    fn refuses_what_it_cannot_model_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("k.yml");
        let case = |body: &str| {
            std::fs::write(
                &path,
                format!("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n{body}"),
            )
            .unwrap();
            read_intrinsics(&path, None).unwrap_err().to_string()
        };
        let k = "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n";
        assert!(case("").contains("no camera_matrix"));
        assert!(case(&k.replace("rows: 3", "rows: 2")).contains("needs 6 values"));
        assert!(case(&k.replace("500., 0., 320.", "500., 1., 320.")).contains("skew"));
        let rational = format!("{k}distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 8\n   dt: d\n   data: [ 0.1, 0., 0., 0., 0., 0.3, 0., 0. ]\n");
        assert!(case(&rational).contains("coefficient 5 is 0.3"));
        assert!(case(&k.replace("500., 0., 320.", "nan, 0., 320.")).contains("not a finite number"));
    }
}
