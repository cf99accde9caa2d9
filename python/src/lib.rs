//! Python bindings of hemicam (module `hemicam._hemicam`, re-exported by the `hemicam`
//! package): rigs, the design table, the simulator, calibration, remap tables, mixing
//! compensation and the projections' direction ↔ pixel maps.
//!
//! Every function calls the same library code as the CLI, so the bindings' outputs equal
//! the CLI's files byte for byte (python/tests checks that). Images are numpy arrays:
//! frames `H × W × 3` `uint8` (sRGB codes, RGB order), maps `H × W` `float32`, linear
//! images `H × W × 3` `float32`. Long work releases the GIL. Errors are
//! `hemicam.HemicamError` (a `ValueError`) with the CLI's one-line message.

use std::path::PathBuf;

use hemicam_core::image::Image;
use hemicam_core::{rig_file, Pose};
use nalgebra::{Point3, Vector3};
use numpy::ndarray::{Array2, Array3};
use numpy::{
    IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

pyo3::create_exception!(
    _hemicam,
    HemicamError,
    pyo3::exceptions::PyValueError,
    "What hemicam refused, with the CLI's one-line message."
);

/// An error as the CLI prints it: the chain of causes on one line.
fn err(e: impl std::fmt::Display) -> PyErr {
    HemicamError::new_err(e.to_string())
}

fn anyhow_err(e: anyhow::Error) -> PyErr {
    HemicamError::new_err(format!("{e:#}"))
}

/// A JSON value as the Python object `json.loads` makes of it.
fn to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (v.to_string(),))
}

fn pose_matrix<'py>(py: Python<'py>, p: &Pose) -> Bound<'py, PyArray2<f64>> {
    let r = p.rotation.matrix();
    let t = p.translation;
    Array2::from_shape_fn((4, 4), |(i, j)| match (i, j) {
        (3, 3) => 1.0,
        (3, _) => 0.0,
        (_, 3) => t[i],
        _ => r[(i, j)],
    })
    .into_pyarray(py)
}

fn camera_matrix<'py>(py: Python<'py>, k: &hemicam_core::Intrinsics) -> Bound<'py, PyArray2<f64>> {
    let m = [[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]];
    Array2::from_shape_fn((3, 3), |(i, j)| m[i][j]).into_pyarray(py)
}

/// An `N × C` float array's rows.
fn rows<const C: usize>(a: &PyReadonlyArray2<f64>, what: &str) -> PyResult<Vec<[f64; C]>> {
    let s = a.shape();
    if s[1] != C {
        return Err(err(format!(
            "{what}: expected an N × {C} array, got {} × {}",
            s[0], s[1]
        )));
    }
    let v = a.as_array();
    Ok((0..s[0])
        .map(|i| std::array::from_fn(|j| v[(i, j)]))
        .collect())
}

/// Maps each row of an `N × C` float array through `f` into an `N × D` array, NaN where
/// `f` has no answer.
fn map_rows<'py, const C: usize, const D: usize>(
    py: Python<'py>,
    a: &PyReadonlyArray2<'py, f64>,
    what: &str,
    f: impl Fn([f64; C]) -> Option<[f64; D]>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let input = rows::<C>(a, what)?;
    let out: Vec<f64> = input
        .iter()
        .flat_map(|&r| f(r).unwrap_or([f64::NAN; D]))
        .collect();
    Ok(Array2::from_shape_vec((input.len(), D), out)
        .expect("N × D values")
        .into_pyarray(py))
}

/// The frames a rig's cameras gave, checked against their sensors: borrowed in place
/// where the array is C-contiguous `uint8`, copied otherwise.
fn frame_bytes<'a>(
    rig: &hemicam_core::Rig,
    frames: &'a [PyReadonlyArray3<'a, u8>],
) -> PyResult<Vec<std::borrow::Cow<'a, [u8]>>> {
    if frames.len() != rig.cameras.len() {
        return Err(err(format!(
            "frames: the rig has {} cameras, got {} frames",
            rig.cameras.len(),
            frames.len()
        )));
    }
    rig.cameras
        .iter()
        .zip(frames)
        .map(|(cam, f)| {
            let k = cam.intrinsics;
            let s = f.shape();
            if s != [k.height as usize, k.width as usize, 3] {
                return Err(err(format!(
                    "frame of {}: is {:?}, but {} is {}×{} (expected ({}, {}, 3) uint8)",
                    cam.name, s, cam.name, k.width, k.height, k.height, k.width
                )));
            }
            Ok(match f.as_slice() {
                Ok(s) => std::borrow::Cow::Borrowed(s),
                Err(_) => std::borrow::Cow::Owned(f.as_array().iter().copied().collect()),
            })
        })
        .collect()
}

fn rgb_array<'py>(py: Python<'py>, w: u32, h: u32, data: Vec<u8>) -> Bound<'py, PyArray3<u8>> {
    Array3::from_shape_vec((h as usize, w as usize, 3), data)
        .expect("the buffer is h × w × 3")
        .into_pyarray(py)
}

fn image_rgb8<'py>(py: Python<'py>, img: &Image<[u8; 3]>) -> Bound<'py, PyArray3<u8>> {
    rgb_array(
        py,
        img.width,
        img.height,
        img.data.iter().flatten().copied().collect(),
    )
}

fn image_f32<'py>(py: Python<'py>, img: &Image<f32>) -> Bound<'py, PyArray2<f32>> {
    Array2::from_shape_vec((img.height as usize, img.width as usize), img.data.clone())
        .expect("the buffer is h × w")
        .into_pyarray(py)
}

fn image_linear<'py>(py: Python<'py>, img: &Image<[f32; 3]>) -> Bound<'py, PyArray3<f32>> {
    Array3::from_shape_vec(
        (img.height as usize, img.width as usize, 3),
        img.data.iter().flatten().copied().collect(),
    )
    .expect("the buffer is h × w × 3")
    .into_pyarray(py)
}

/// A HEM rig: the mirror prism and its N + 1 cameras (docs/rig-format.md).
#[pyclass(module = "hemicam", frozen)]
#[derive(Clone)]
struct Rig {
    inner: hemicam_core::Rig,
    /// The file it was read from: α and direct maps are found beside it.
    path: Option<PathBuf>,
}

#[pymethods]
impl Rig {
    /// Reads and validates a rig file (`hemicam-rig/4`, /3, /2 or /1).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let text =
            std::fs::read_to_string(&path).map_err(|e| err(format!("{}: {e}", path.display())))?;
        let inner =
            rig_file::rig_from_toml(&text).map_err(|e| err(format!("{}: {e}", path.display())))?;
        Ok(Rig {
            inner,
            path: Some(path),
        })
    }

    /// Parses a rig file's text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        let inner = rig_file::rig_from_toml(text).map_err(err)?;
        Ok(Rig { inner, path: None })
    }

    /// Writes the rig file (canonical TOML, as `hemicam rig --out` writes it), atomically.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        hemicam_io::atomic::write_rig(&path, &self.inner).map_err(err)
    }

    /// The rig file's text.
    fn to_toml(&self) -> String {
        rig_file::rig_to_toml(&self.inner)
    }

    /// A preset rig: "prototype" is the paper's §6.1 camera (`hemicam rig --preset
    /// prototype`).
    #[staticmethod]
    #[pyo3(signature = (name = "prototype"))]
    fn preset(name: &str) -> PyResult<Self> {
        match name {
            "prototype" => Ok(Rig {
                inner: hemicam_core::RigSpec::prototype().build().map_err(err)?,
                path: None,
            }),
            other => Err(err(format!(
                "preset {other:?}: the presets are \"prototype\""
            ))),
        }
    }

    /// The ideal rig of a new design, its cameras where they should be: `faces` mirror
    /// faces, tilt θ (`None`: the optimum of paper §2 for the sensor), side and centre
    /// fields of view and mirror slope (by default from eq. 1 and 2), as `hemicam rig
    /// --faces N (--tilt-deg T | --optimal)` builds it.
    #[staticmethod]
    #[pyo3(signature = (faces, *, tilt_deg = None, side_vfov_deg = None, centre_vfov_deg = None, slope_deg = None, sensor = (640, 480)))]
    fn ideal(
        faces: u32,
        tilt_deg: Option<f64>,
        side_vfov_deg: Option<f64>,
        centre_vfov_deg: Option<f64>,
        slope_deg: Option<f64>,
        sensor: (u32, u32),
    ) -> PyResult<Self> {
        if !(3..=64).contains(&faces) {
            return Err(err(format!("faces {faces}: must lie in 3…64")));
        }
        let spec = hemicam_core::RigSpec::for_angles(&hemicam_core::rig::DesignAngles {
            faces,
            tilt_deg,
            side_vfov_deg,
            centre_vfov_deg,
            slope_deg,
            sensor,
        })
        .map_err(err)?;
        Ok(Rig {
            inner: spec.build().map_err(err)?,
            path: None,
        })
    }

    /// The rig's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// N, the number of mirror faces.
    #[getter]
    fn faces(&self) -> u32 {
        self.inner.faces()
    }

    /// The cameras' names, cam0 (centre) … camN.
    #[getter]
    fn cameras(&self) -> Vec<String> {
        self.inner.cameras.iter().map(|c| c.name.clone()).collect()
    }

    /// The file the rig was read from, if any.
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.path.clone()
    }

    /// One camera: its name, role, sensor size, camera matrix `K`, distortion `dist` (k1
    /// k2 p1 p2 k3), `rig_from_cam` (4 × 4, mm), and its virtual camera at O
    /// (`virtual_K`, `virtual_dist`, `rig_from_virtual`; side frames mirrored).
    fn camera<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let cam = self.inner.cameras.get(index).ok_or_else(|| {
            err(format!(
                "camera {index}: the rig has cam0 … cam{}",
                self.inner.cameras.len() - 1
            ))
        })?;
        let d = PyDict::new(py);
        let k = cam.intrinsics;
        let v = self.inner.virtual_intrinsics(index);
        d.set_item("name", &cam.name)?;
        d.set_item(
            "role",
            match cam.role {
                hemicam_core::CameraRole::Centre => "centre",
                hemicam_core::CameraRole::Side { .. } => "side",
            },
        )?;
        d.set_item("width", k.width)?;
        d.set_item("height", k.height)?;
        d.set_item("K", camera_matrix(py, &k))?;
        d.set_item("dist", k.dist.to_array().to_vec().into_pyarray(py))?;
        d.set_item("rig_from_cam", pose_matrix(py, &cam.rig_from_cam))?;
        d.set_item("virtual_K", camera_matrix(py, &v))?;
        d.set_item("virtual_dist", v.dist.to_array().to_vec().into_pyarray(py))?;
        d.set_item(
            "rig_from_virtual",
            pose_matrix(py, &self.inner.virtual_pose(index)),
        )?;
        Ok(d)
    }

    /// Pixels (N × 2, distorted, centres at integers) where camera `index` sees rig
    /// points (N × 3, mm) directly, NaN where it does not (behind it).
    fn project<'py>(
        &self,
        py: Python<'py>,
        index: usize,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.check_index(index)?;
        map_rows(py, &points, "points", |p: [f64; 3]| {
            self.inner
                .project(index, &Point3::new(p[0], p[1], p[2]))
                .map(|px| [px.x, px.y])
        })
    }

    /// The unit directions from O (N × 3) that pixels (N × 2) of camera `index` show
    /// through its virtual camera (a side camera's reflected in its face), NaN where a
    /// pixel has none.
    fn pixel_dirs<'py>(
        &self,
        py: Python<'py>,
        index: usize,
        pixels: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.check_index(index)?;
        map_rows(py, &pixels, "pixels", |p: [f64; 2]| {
            self.inner.pixel_dir(index, p[0], p[1]).map(|d| {
                let d = d.normalize();
                [d.x, d.y, d.z]
            })
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Rig({:?}: {} faces, 360° × {:.1}°, {} cameras{})",
            self.inner.name,
            self.inner.faces(),
            self.inner.design.total_vfov_deg(),
            self.inner.cameras.len(),
            self.path
                .as_ref()
                .map(|p| format!(", from {}", p.display()))
                .unwrap_or_default()
        )
    }

    fn __eq__(&self, other: &Rig) -> bool {
        self.inner == other.inner
    }
}

impl Rig {
    fn check_index(&self, index: usize) -> PyResult<()> {
        if index >= self.inner.cameras.len() {
            return Err(err(format!(
                "camera {index}: the rig has cam0 … cam{}",
                self.inner.cameras.len() - 1
            )));
        }
        Ok(())
    }
}

/// The optimal designs of paper §2 for each face count, as `hemicam design --json`
/// lists them (a list of dicts: tilt, utilisation, fields of view, slope interval, or
/// why a count has none).
#[pyfunction]
#[pyo3(signature = (faces = None, aspect = 0.75))]
fn design_table<'py>(
    py: Python<'py>,
    faces: Option<Vec<u32>>,
    aspect: f64,
) -> PyResult<Bound<'py, PyAny>> {
    if !(aspect > 0.0 && aspect.is_finite()) {
        return Err(err(format!("aspect {aspect}: must be positive")));
    }
    let faces = faces.unwrap_or_else(|| (3..=9).collect());
    let designs: Vec<serde_json::Value> = faces
        .iter()
        .map(|&n| hemicam_io::design_json::optimal(n, aspect))
        .collect();
    to_py(py, &serde_json::Value::Array(designs))
}

/// Renders the rig's cameras (`hemicam simulate`): returns a dict with `frames` (the
/// recorded H × W × 3 uint8 frames, as the CLI's camK.png), `alpha` (each camera's true
/// mixing ratio, H × W float32), `truth` (the scene's equirectangular truth, linear
/// H × W × 3 float32, for scenes that have one and when asked) and `rig` (the rig that
/// was rendered, perturbed if asked: the CLI's rig-actual.toml).
#[pyfunction]
#[pyo3(signature = (rig, scene = "builtin:lobby", *, samples = 16, seed = 0, pinhole = false, perturb_rot_deg = 0.0, perturb_mm = 0.0, truth = false, truth_width = 2048))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    rig: &Rig,
    scene: &str,
    samples: u32,
    seed: u64,
    pinhole: bool,
    perturb_rot_deg: f64,
    perturb_mm: f64,
    truth: bool,
    truth_width: u32,
) -> PyResult<Bound<'py, PyDict>> {
    use hemicam_sim::render::{encode_camera, render_camera_with_progress, truth_panorama};
    if !(1..=4096).contains(&samples) {
        return Err(err(format!("samples {samples}: must lie in 1…4096")));
    }
    for (name, v) in [
        ("perturb_rot_deg", perturb_rot_deg),
        ("perturb_mm", perturb_mm),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(err(format!("{name} {v}: must be finite and not negative")));
        }
    }
    let world = match hemicam_live::scenes::load(scene).map_err(anyhow_err)? {
        hemicam_live::scenes::SceneSpec::World(w) => w,
        hemicam_live::scenes::SceneSpec::Checkerboard => {
            return Err(err("builtin:checkerboard renders board poses: use the CLI's simulate --scene builtin:checkerboard"))
        }
    };
    let actual = if perturb_rot_deg > 0.0 || perturb_mm > 0.0 {
        hemicam_sim::perturb::perturb(
            &rig.inner,
            &hemicam_sim::perturb::Perturbation {
                rot_deg: perturb_rot_deg,
                mm: perturb_mm,
                seed,
            },
        )
    } else {
        rig.inner.clone()
    };
    let settings = hemicam_sim::RenderSettings {
        samples,
        seed,
        thin_lens: !pinhole,
        exposure: 1.0,
        vignetting: false,
        noise: None,
        with_prism: true,
    };
    let (images, truth_img) = py.detach(|| {
        let images: Vec<_> = (0..actual.cameras.len())
            .map(|k| render_camera_with_progress(&actual, k, &world, &settings, &|_| {}))
            .collect();
        let t = match (&world, truth) {
            (hemicam_sim::World::Scene(s), true) => Some(truth_panorama(s, truth_width, 2)),
            _ => None,
        };
        (images, t)
    });
    let out = PyDict::new(py);
    let frames = PyList::empty(py);
    let alpha = PyList::empty(py);
    for (cam, img) in actual.cameras.iter().zip(&images) {
        frames.append(image_rgb8(py, &encode_camera(cam, &img.image)))?;
        alpha.append(image_f32(py, &img.alpha))?;
    }
    out.set_item("frames", frames)?;
    out.set_item("alpha", alpha)?;
    out.set_item("truth", truth_img.as_ref().map(|t| image_linear(py, t)))?;
    out.set_item(
        "rig",
        Rig {
            inner: actual,
            path: None,
        },
    )?;
    Ok(out)
}

/// A camera's intrinsics from checkerboard images (H × W uint8 grey, or H × W × 3 RGB),
/// as `hemicam calibrate intrinsics`: a dict with K, dist, rms_px, the views used and the
/// images rejected (index, reason).
#[pyfunction]
#[pyo3(signature = (images, *, board = (9, 6), square_mm = 25.0))]
fn calibrate_intrinsics<'py>(
    py: Python<'py>,
    images: Vec<Bound<'py, PyAny>>,
    board: (u32, u32),
    square_mm: f64,
) -> PyResult<Bound<'py, PyDict>> {
    if !(3..=100).contains(&board.0) || !(3..=100).contains(&board.1) {
        return Err(err(format!(
            "board {}x{}: needs 3 … 100 inner corners a side",
            board.0, board.1
        )));
    }
    if !(square_mm > 0.0 && square_mm.is_finite()) {
        return Err(err(format!("square_mm {square_mm}: must be positive")));
    }
    let lin = hemicam_core::image::linear_from_srgb8_table();
    let mut grays = Vec::new();
    for (i, a) in images.iter().enumerate() {
        let g = if let Ok(g) = a.extract::<PyReadonlyArray2<u8>>() {
            let s = g.shape();
            Image {
                width: s[1] as u32,
                height: s[0] as u32,
                data: g.as_array().iter().copied().collect(),
            }
        } else if let Ok(c) = a.extract::<PyReadonlyArray3<u8>>() {
            let s = c.shape();
            if s[2] != 3 {
                return Err(err(format!(
                    "images[{i}]: expected H × W or H × W × 3 uint8, got {s:?}"
                )));
            }
            let v: Vec<u8> = c.as_array().iter().copied().collect();
            let rgb = Image {
                width: s[1] as u32,
                height: s[0] as u32,
                data: v
                    .chunks_exact(3)
                    .map(|p| [lin[p[0] as usize], lin[p[1] as usize], lin[p[2] as usize]])
                    .collect(),
            };
            rgb.gray8()
        } else {
            return Err(err(format!(
                "images[{i}]: expected an H × W or H × W × 3 uint8 array"
            )));
        };
        if let Some(first) = grays.first() {
            let first: &Image<u8> = first;
            if (first.width, first.height) != (g.width, g.height) {
                return Err(err(format!(
                    "images[{i}]: is {}×{}, but images[0] is {}×{}: all views must come from one camera",
                    g.width, g.height, first.width, first.height
                )));
            }
        }
        grays.push(g);
    }
    let first = grays.first().ok_or_else(|| err("images: no image"))?;
    let (w, h) = (first.width, first.height);
    let board = hemicam_core::board::Board {
        cols: board.0,
        rows: board.1,
        square_mm,
    };
    let (cal, found, rejected) = py.detach(|| {
        let mut views = Vec::new();
        let mut found = Vec::new();
        let mut rejected = Vec::new();
        for (i, g) in grays.iter().enumerate() {
            match hemicam_calib::corners::find_chessboard(g, board.cols, board.rows) {
                Ok(c) => {
                    views.push(c);
                    found.push(i);
                }
                Err(e) => rejected.push((i, e.to_string())),
            }
        }
        (
            hemicam_calib::intrinsics::calibrate(w, h, &board, &views),
            found,
            rejected,
        )
    });
    let cal = cal.map_err(|e| {
        err(format!(
            "{} of {} views have a {}x{} board: {e}",
            found.len(),
            grays.len(),
            board.cols,
            board.rows
        ))
    })?;
    let k = cal.intrinsics;
    let mut rejected = rejected;
    rejected.extend(cal.rejected.iter().map(|(i, why)| (found[*i], why.clone())));
    let d = PyDict::new(py);
    d.set_item("width", k.width)?;
    d.set_item("height", k.height)?;
    d.set_item("K", camera_matrix(py, &k))?;
    d.set_item("dist", k.dist.to_array().to_vec().into_pyarray(py))?;
    d.set_item("rms_px", cal.rms_px)?;
    d.set_item(
        "views_used",
        cal.views_used.iter().map(|&i| found[i]).collect::<Vec<_>>(),
    )?;
    d.set_item("per_view_rms_px", cal.per_view_rms_px.clone())?;
    d.set_item("rejected", rejected)?;
    Ok(d)
}

/// Every camera's pose from images of its lit mirror faces (`simulate --scene
/// builtin:mirror-light`; paper §3), as `hemicam calibrate rig --images`: the placed rig
/// and one report per camera (edges used, residual).
#[pyfunction]
fn calibrate_placement<'py>(
    py: Python<'py>,
    rig: &Rig,
    frames: Vec<PyReadonlyArray3<'py, u8>>,
) -> PyResult<(Rig, Bound<'py, PyList>)> {
    let bytes = frame_bytes(&rig.inner, &frames)?;
    let lin = hemicam_core::image::linear_from_srgb8_table();
    let ideal = &rig.inner;
    let grays: Vec<Image<f32>> = ideal
        .cameras
        .iter()
        .zip(&bytes)
        .map(|(cam, b)| Image {
            width: cam.intrinsics.width,
            height: cam.intrinsics.height,
            data: b
                .chunks_exact(3)
                .map(|p| {
                    hemicam_core::image::luma([
                        lin[p[0] as usize],
                        lin[p[1] as usize],
                        lin[p[2] as usize],
                    ])
                })
                .collect(),
        })
        .collect();
    let placements = py.detach(|| {
        grays
            .iter()
            .enumerate()
            .map(|(i, g)| hemicam_calib::placement::estimate_placement(ideal, i, g))
            .collect::<Result<Vec<_>, _>>()
    });
    let placements = placements.map_err(err)?;
    let mut placed = ideal.clone();
    let reports = PyList::empty(py);
    for p in &placements {
        placed.cameras[p.camera].rig_from_cam = p.rig_from_cam;
        let d = PyDict::new(py);
        d.set_item("camera", &ideal.cameras[p.camera].name)?;
        d.set_item("rig_from_cam", pose_matrix(py, &p.rig_from_cam))?;
        d.set_item(
            "edges_used",
            p.edges
                .iter()
                .map(|e| e.edge.to_string())
                .collect::<Vec<_>>(),
        )?;
        d.set_item("residual_px", p.residual_px)?;
        d.set_item("rotation_uncertainty_deg", p.rotation_uncertainty_deg)?;
        d.set_item("position_uncertainty_mm", p.position_uncertainty_mm)?;
        reports.append(d)?;
    }
    // Named as `calibrate rig` names what it writes.
    placed.name = format!("{} (calibrated)", ideal.name);
    placed.validate().map_err(err)?;
    Ok((
        Rig {
            inner: placed,
            path: rig.path.clone(),
        },
        reports,
    ))
}

/// Each camera's rotation since the rig was calibrated, from ordinary frames (a list of
/// frames, each a list of the cameras' frames), as `hemicam calibrate drift`
/// (docs/drift.md): the updated rig and a report (per camera its rotation vector in
/// the rig frame, degrees, the 95 % bound and frames used; the seams' tears before and
/// after, px).
#[pyfunction]
#[pyo3(signature = (rig, frames, *, max_uncertainty_deg = None))]
fn calibrate_drift<'py>(
    py: Python<'py>,
    rig: &Rig,
    frames: Vec<Vec<PyReadonlyArray3<'py, u8>>>,
    max_uncertainty_deg: Option<f64>,
) -> PyResult<(Rig, Bound<'py, PyDict>)> {
    let mut bytes = Vec::with_capacity(frames.len());
    for (f, frame) in frames.iter().enumerate() {
        bytes.push(
            frame_bytes(&rig.inner, frame)
                .map_err(|e| err(format!("frame {f}: {e}")))?
                .into_iter()
                .map(|c| c.into_owned())
                .collect::<Vec<_>>(),
        );
    }
    let mut opts = hemicam_calib::drift::DriftOptions::default();
    if let Some(m) = max_uncertainty_deg {
        opts.max_uncertainty_deg = m;
    }
    let inner = &rig.inner;
    let d = py
        .detach(|| {
            let lum = hemicam_calib::drift::luminance_frames(inner, &bytes);
            hemicam_calib::drift::estimate_drift(inner, &lum, &opts)
        })
        .map_err(err)?;
    let report = PyDict::new(py);
    let cams = PyList::empty(py);
    for c in &d.cameras {
        let e = PyDict::new(py);
        e.set_item("camera", &inner.cameras[c.camera].name)?;
        e.set_item(
            "rotation_deg",
            [
                c.rotation.x.to_degrees(),
                c.rotation.y.to_degrees(),
                c.rotation.z.to_degrees(),
            ],
        )?;
        e.set_item("uncertainty_deg", c.uncertainty_deg)?;
        e.set_item("frames_used", c.frames_used)?;
        cams.append(e)?;
    }
    report.set_item("cameras", cams)?;
    report.set_item("seam_residual_before", d.seam_residual_before)?;
    report.set_item("seam_residual_after", d.seam_residual_after)?;
    report.set_item("absolute", d.absolute)?;
    Ok((
        Rig {
            inner: d.rig,
            path: rig.path.clone(),
        },
        report,
    ))
}

/// An output projection (docs/architecture.md): its size and the maps between its
/// pixels (centres at integers) and directions from O in the rig frame.
#[pyclass(module = "hemicam", frozen)]
#[derive(Clone)]
struct Projection {
    inner: hemicam_stitch::Projection,
}

fn view(yaw: f64, pitch: f64, roll: f64) -> hemicam_stitch::ViewAngles {
    hemicam_stitch::ViewAngles {
        yaw: yaw.to_radians(),
        pitch: pitch.to_radians(),
        roll: roll.to_radians(),
    }
}

#[pymethods]
impl Projection {
    /// 360° equirectangular, row 0 the zenith: of the rig's field (`rig` given, its
    /// native width by default, as `stitch --projection equirect`), or from the zenith
    /// down to `min_elevation_deg` (−90: the whole sphere, 2:1).
    #[staticmethod]
    #[pyo3(signature = (rig = None, width = None, min_elevation_deg = -90.0))]
    fn equirect(rig: Option<&Rig>, width: Option<u32>, min_elevation_deg: f64) -> PyResult<Self> {
        let inner = match (rig, width) {
            (Some(r), w) => {
                let w = w
                    .unwrap_or_else(|| hemicam_stitch::Projection::native_equirect_width(&r.inner));
                hemicam_stitch::Projection::rig_equirect(&r.inner, check_width(w)?)
            }
            (None, Some(w)) => {
                if !(-90.0..90.0).contains(&min_elevation_deg) {
                    return Err(err(format!(
                        "min_elevation_deg {min_elevation_deg}: must lie in −90…90"
                    )));
                }
                hemicam_stitch::Projection::equirect(
                    check_width(w)?,
                    min_elevation_deg.to_radians(),
                )
            }
            (None, None) => return Err(err("equirect: give a rig or a width")),
        };
        Ok(Projection { inner })
    }

    /// A pinhole view `width` × `height` with horizontal field `hfov_deg`, looking at
    /// azimuth `yaw_deg` and elevation `pitch_deg`, rolled by `roll_deg`.
    #[staticmethod]
    #[pyo3(signature = (width, height, hfov_deg = 90.0, yaw_deg = 0.0, pitch_deg = 90.0, roll_deg = 0.0))]
    fn perspective(
        width: u32,
        height: u32,
        hfov_deg: f64,
        yaw_deg: f64,
        pitch_deg: f64,
        roll_deg: f64,
    ) -> PyResult<Self> {
        if !(hfov_deg > 0.0 && hfov_deg < 179.0) {
            return Err(err(format!(
                "hfov_deg {hfov_deg}: a perspective view needs 0 < FOV < 179°"
            )));
        }
        Ok(Projection {
            inner: hemicam_stitch::Projection::Perspective {
                width: check_width(width)?,
                height: check_width(height)?,
                hfov: hfov_deg.to_radians(),
                view: view(yaw_deg, pitch_deg, roll_deg),
            },
        })
    }

    /// An equidistant fisheye `size` × `size` whose height spans `vfov_deg`.
    #[staticmethod]
    #[pyo3(signature = (size, vfov_deg = 140.0, yaw_deg = 0.0, pitch_deg = 90.0, roll_deg = 0.0))]
    fn fisheye(
        size: u32,
        vfov_deg: f64,
        yaw_deg: f64,
        pitch_deg: f64,
        roll_deg: f64,
    ) -> PyResult<Self> {
        if !(vfov_deg > 0.0 && vfov_deg <= 360.0) {
            return Err(err(format!("vfov_deg {vfov_deg}: must lie in 0…360")));
        }
        Ok(Projection {
            inner: hemicam_stitch::Projection::Fisheye {
                width: check_width(size)?,
                height: size,
                vfov: vfov_deg.to_radians(),
                view: view(yaw_deg, pitch_deg, roll_deg),
            },
        })
    }

    /// A cube map as a 3 × 2 strip of `size`² faces (+X −X +Y / −Y +Z −Z, glTF's Y-up
    /// frame).
    #[staticmethod]
    fn cubemap(size: u32) -> PyResult<Self> {
        Ok(Projection {
            inner: hemicam_stitch::Projection::Cubemap {
                size: check_width(size)?,
            },
        })
    }

    /// The virtual truncated pyramid of paper §4 as a texture atlas (one tile per
    /// camera).
    #[staticmethod]
    fn pyramid(rig: &Rig) -> Self {
        Projection {
            inner: hemicam_stitch::Projection::pyramid(&rig.inner),
        }
    }

    /// (width, height) in pixels.
    #[getter]
    fn size(&self) -> (u32, u32) {
        self.inner.size()
    }

    /// Unit directions (N × 3) that pixel positions (N × 2: x, y) show; NaN outside.
    fn dirs<'py>(
        &self,
        py: Python<'py>,
        pixels: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        map_rows(py, &pixels, "pixels", |p: [f64; 2]| {
            self.inner.dir(p[0], p[1]).map(|d| [d.x, d.y, d.z])
        })
    }

    /// Pixel positions (N × 2) that show directions (N × 3, any length); NaN where the
    /// projection does not show one.
    fn pixels<'py>(
        &self,
        py: Python<'py>,
        dirs: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        map_rows(py, &dirs, "dirs", |d: [f64; 3]| {
            self.inner
                .pixel(&Vector3::new(d[0], d[1], d[2]))
                .map(|(x, y)| [x, y])
        })
    }

    fn __repr__(&self) -> String {
        let (w, h) = self.inner.size();
        let kind = match self.inner {
            hemicam_stitch::Projection::Equirect { .. } => "equirect",
            hemicam_stitch::Projection::Perspective { .. } => "perspective",
            hemicam_stitch::Projection::Cylindrical { .. } => "cylindrical",
            hemicam_stitch::Projection::Cubemap { .. } => "cubemap",
            hemicam_stitch::Projection::Pyramid { .. } => "pyramid",
            hemicam_stitch::Projection::Fisheye { .. } => "fisheye",
        };
        format!("Projection.{kind}({w}×{h})")
    }
}

fn check_width(w: u32) -> PyResult<u32> {
    if !(1..=65536).contains(&w) {
        return Err(err(format!("size {w}: must lie in 1…65536 pixels")));
    }
    Ok(w)
}

/// The remap table of a rig and a projection, with the per-frame work the CLI's
/// `stitch` does: the cameras' photometric correction (where a camera's model is not the
/// ideal camera's) and the mixing compensation chosen (`"off"`, `"paper"`: eq. 15 over a
/// `window`, `"unmix"`: per-pixel unmixing; both read the α and direct maps beside the
/// rig's file).
#[pyclass(module = "hemicam")]
struct RemapTable {
    rig: hemicam_core::Rig,
    stitcher: hemicam_stitch::Stitcher,
}

#[pymethods]
impl RemapTable {
    #[new]
    #[pyo3(signature = (rig, projection = None, *, mixing = "off", window = 3, unmix_depth_mm = None))]
    fn new(
        py: Python<'_>,
        rig: &Rig,
        projection: Option<&Projection>,
        mixing: &str,
        window: u32,
        unmix_depth_mm: Option<f64>,
    ) -> PyResult<Self> {
        use hemicam_live::stitcher::{Mixing, MixingChoice};
        let mode = match mixing {
            "off" => Mixing::Off,
            "paper" => Mixing::Paper,
            "unmix" => Mixing::Unmix,
            other => {
                return Err(err(format!(
                    "mixing {other:?}: one of \"off\", \"paper\", \"unmix\""
                )))
            }
        };
        if mode != Mixing::Off && rig.path.is_none() {
            return Err(err(
                "mixing: the α maps are read beside the rig's file: load the rig with Rig.load",
            ));
        }
        let choice = MixingChoice::new(mode, window, unmix_depth_mm).map_err(anyhow_err)?;
        let projection = match projection {
            Some(p) => p.inner.clone(),
            None => hemicam_stitch::Projection::rig_equirect(
                &rig.inner,
                hemicam_stitch::Projection::native_equirect_width(&rig.inner),
            ),
        };
        let inner = rig.inner.clone();
        let path = rig.path.clone().unwrap_or_default();
        let stitcher = py
            .detach(|| {
                let table = hemicam_stitch::RemapTable::build(&inner, &projection);
                hemicam_live::stitcher::build(&path, &inner, choice, table, false, false)
            })
            .map_err(anyhow_err)?;
        Ok(RemapTable {
            rig: inner,
            stitcher,
        })
    }

    /// (width, height) of the panoramas it makes.
    #[getter]
    fn size(&self) -> (u32, u32) {
        let t = self.stitcher.table();
        (t.width(), t.height())
    }

    /// The share of the output that no camera's cell pixels reach (filled from the
    /// nearest).
    #[getter]
    fn blind_fraction(&self) -> f64 {
        self.stitcher.table().blind_fraction()
    }

    /// Per output pixel, whether some camera covers it (H × W bool).
    fn coverage<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        let t = self.stitcher.table();
        let (w, h) = (t.width() as usize, t.height() as usize);
        Array2::from_shape_fn((h, w), |(y, x)| t.covered(y * w + x)).into_pyarray(py)
    }

    /// The panorama (H × W × 3 uint8) of one set of frames, one H × W × 3 uint8 array per
    /// camera: byte for byte what `hemicam stitch` writes. The frames are read in place
    /// (no copy) where they are C-contiguous and nothing changes them first (no
    /// photometric correction or mixing compensation); the GIL is released meanwhile.
    fn apply<'py>(
        &mut self,
        py: Python<'py>,
        frames: Vec<PyReadonlyArray3<'py, u8>>,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let bytes = frame_bytes(&self.rig, &frames)?;
        let (w, h) = self.size();
        let stitcher = &mut self.stitcher;
        let out = py.detach(|| {
            let mut out = vec![0u8; w as usize * h as usize * 3];
            if stitcher.passes_frames_through() {
                let refs: Vec<&[u8]> = bytes.iter().map(|b| b.as_ref()).collect();
                stitcher.table().apply_into(&refs, [0, 0, 0], &mut out);
            } else {
                let mut owned: Vec<Vec<u8>> = bytes.iter().map(|b| b.to_vec()).collect();
                stitcher.stitch(&mut owned, &mut out);
            }
            out
        });
        Ok(rgb_array(py, w, h, out))
    }

    fn __repr__(&self) -> String {
        let (w, h) = self.size();
        format!("RemapTable({w}×{h}, {} cameras)", self.rig.cameras.len())
    }
}

/// The frame of camera `index` as its virtual camera sees it (side frames mirrored
/// left–right), as `rig export --colmap` writes it.
#[pyfunction]
fn mirrored_frame<'py>(
    py: Python<'py>,
    rig: &Rig,
    index: usize,
    frame: PyReadonlyArray3<'py, u8>,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    rig.check_index(index)?;
    let k = rig.inner.cameras[index].intrinsics;
    let s = frame.shape();
    if s != [k.height as usize, k.width as usize, 3] {
        return Err(err(format!(
            "frame: is {s:?}, the camera is {}×{}",
            k.width, k.height
        )));
    }
    let v: Vec<u8> = frame.as_array().iter().copied().collect();
    let img = Image {
        width: k.width,
        height: k.height,
        data: v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
    };
    Ok(image_rgb8(
        py,
        &hemicam_io::exchange::mirrored_frame(&rig.inner, index, &img),
    ))
}

/// The module.
#[pymodule]
fn _hemicam(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("HemicamError", m.py().get_type::<HemicamError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Rig>()?;
    m.add_class::<Projection>()?;
    m.add_class::<RemapTable>()?;
    m.add_function(wrap_pyfunction!(design_table, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_intrinsics, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_placement, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_drift, m)?)?;
    m.add_function(wrap_pyfunction!(mirrored_frame, m)?)?;
    Ok(())
}
