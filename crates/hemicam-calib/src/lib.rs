//! Calibration of the HEM camera.
//!
//! - [`intrinsics`]: each camera's intrinsics from checkerboard views (Zhang's method,
//!   which the paper cites in §3), with OpenCV's model and objective.
//! - [`corners`]: checkerboard corner detection with sub-pixel refinement.
//! - [`placement`]: each camera's pose from the images of its mirror edges (§3).
//! - [`mixing`]: per-pixel mixing ratios from controlled illumination (§5).
//! - [`photometric`]: response, vignetting, exposure and white balance from flat fields.
//! - [`drift`]: small rotations of the cameras since calibration, from ordinary video.
//!
//! # Conventions
//! As in `hemicam-core`: OpenCV camera frames and distortion model, pixel centres at
//! integer coordinates, millimetres and radians. Calibration meets stitching only
//! through the [`hemicam_core::Rig`] it writes.
#![deny(missing_docs)]

pub mod corners;
pub mod drift;
pub mod edges;
pub mod intrinsics;
pub mod lm;
pub mod mixing;
pub mod photometric;
pub mod placement;

/// Errors of calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// A checkerboard could not be found or does not fit.
    #[error("{0}")]
    Board(String),
    /// Not enough usable input.
    #[error("only {usable} usable board views, at least {needed} are needed")]
    TooFewViews {
        /// Views that could be used.
        usable: usize,
        /// Views needed.
        needed: usize,
    },
    /// Too few mirror edges were found in a camera's image.
    #[error("{camera}: found {found} usable mirror edges, at least {needed} are needed")]
    TooFewEdges {
        /// Camera name.
        camera: String,
        /// Edges fitted.
        found: usize,
        /// Edges needed.
        needed: usize,
    },
    /// The problem does not determine the answer well enough to report one.
    #[error("poorly conditioned: {0}")]
    IllConditioned(String),
}
