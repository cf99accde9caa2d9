//! Geometry, camera models, the HEM rig and its file format, and the optical design of
//! the hemispherical imaging camera of Gao, Hua and Ahuja (CVIU 2010).
//!
//! # Conventions
//! - Rig frame: origin at the shared viewpoint O; +Z is the prism axis, pointing into the
//!   scene (the centre camera's optical axis); X and Y span the base plane; face k's
//!   outward normal lies at azimuth k·Φ, Φ = 360°/N. Elevation is the angle above the
//!   base plane.
//! - Camera frame: OpenCV's, x right, y down, z forward; pixel centres at integer
//!   coordinates, origin at the top-left pixel's centre.
//! - Transforms are named `a_from_b` and compose left to right.
//! - Units: millimetres and radians in code; degrees at the user interface and in the
//!   rig file's `*_deg` fields. Geometry in `f64`.
//!
//! # Map to the paper
//! - [`design`]: §2, equations (1)–(6) and the feasibility analysis.
//! - [`rig`]: the prism and the cameras placed at the mirror images of O (§2, §6.1).
//! - [`rig_file`]: the versioned rig file.
//! - [`photometric`]: what each sensor records of the light that reaches it (response,
//!   exposure, white balance, vignetting).
//! - [`camera`]: the pinhole and Brown–Conrady model shared by simulation, calibration
//!   and stitching.
#![deny(missing_docs)]

pub mod board;
pub mod camera;
pub mod design;
pub mod geometry;
pub mod image;
pub mod photometric;
pub mod resolution;
pub mod rig;
pub mod rig_file;

pub use camera::{Distortion, Intrinsics};
pub use geometry::{Plane, Pose};
pub use rig::{Camera, CameraRole, Prism, Rig, RigDesign, RigSpec};

/// Errors of the core crate.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The rig file is not valid TOML or does not have the expected fields.
    #[error("{}{message}", line.map(|l| format!("line {l}: ")).unwrap_or_default())]
    Parse {
        /// 1-based line of the problem, where known.
        line: Option<usize>,
        /// What is wrong, on one line.
        message: String,
    },
    /// A field has a value hemicam cannot use.
    #[error("{field}: {reason}")]
    Invalid {
        /// The field, as written in the rig file (`cameras[2].fx`).
        field: String,
        /// Why it is refused.
        reason: String,
    },
}
