//! File formats for hemicam: atomic writes, plots of the design (paper Figs. 6–7),
//! glTF 2.0 (`.glb`) and STL export of the rig, and the formats of OpenCV, COLMAP and
//! Hugin ([`exchange`]).
//!
//! # Conventions
//! Everything written goes to a temporary file beside its destination and is renamed
//! into place once complete, so an interrupted run never leaves a half-written file.
//! glTF is Y-up and in metres: a rig point (X, Y, Z) in mm becomes (X, Z, −Y)/1000.
#![deny(missing_docs)]

pub mod atomic;
pub mod board_poses;
pub mod design_json;
pub mod exchange;
pub mod glb;
pub mod images;
pub mod outdir;
pub mod plot;
pub mod rig_model;
pub mod rig_summary;
pub mod spherical;
pub mod stale;
pub mod stl;

use std::path::{Path, PathBuf};

/// A path's extension in lower case (`""` when it has none), for choosing a format by
/// the file name.
pub fn extension_lowercase(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Errors of the io crate.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A plot could not be drawn.
    #[error("{}: cannot draw the plot: {message}", path.display())]
    Plot {
        /// The file being drawn.
        path: PathBuf,
        /// The cause.
        message: String,
    },
    /// An image is not of the size it must have.
    #[error("{}: is {}×{}, expected {}×{}", path.display(), found.0, found.1, expected.0, expected.1)]
    Size {
        /// The file.
        path: PathBuf,
        /// The size its header gives (width, height).
        found: (u32, u32),
        /// The size it must have.
        expected: (u32, u32),
    },
    /// A file's content is not what its format says.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where in the file.
        message: String,
    },
    /// An image could not be encoded or decoded.
    #[error("{}: {message}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        message: String,
    },
}
