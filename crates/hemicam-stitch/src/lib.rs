//! Panorama generation for the HEM camera (paper §4, §6.3).
//!
//! A [`remap::RemapTable`] is built once from a (calibrated) rig and an output
//! [`projection::Projection`]; applying it to the seven frames is a gather with
//! fixed-point bilinear weights. The cells of the cameras do not overlap, so each output
//! pixel comes from exactly one camera, chosen by the rig's geometry.
//!
//! # Conventions
//! As in `hemicam-core`: rig frame with O at the origin and +Z the prism axis, OpenCV
//! camera frames, pixel centres at integer coordinates; equirectangular row 0 is the
//! zenith.
#![deny(missing_docs)]
// Every unsafe operation sits in its own block with the reason it is sound.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

pub mod kernel;
pub mod mixing;
pub mod photometric;
pub mod projection;
pub mod quality;
pub mod remap;
pub mod stitcher;
pub mod unmix;

pub use kernel::Kernel;
pub use projection::{Projection, ViewAngles};
pub use remap::RemapTable;
pub use stitcher::Stitcher;
