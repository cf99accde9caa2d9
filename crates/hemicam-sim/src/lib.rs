//! The HEM simulator: a physically based ray tracer of the rig, the source of ground
//! truth for every other part of hemicam (optics §7).
//!
//! It renders what each sensor records through the mirror prism — finite mirror faces
//! with a reflectance, the matte flat transitions, rims and tapered interior, thin-lens
//! cameras with a real aperture (which mixes reflected and direct light near the mirror
//! edges, paper §5), Brown–Conrady distortion rendered physically, vignetting, sensor
//! noise, misplaced cameras — and writes beside every render the truth: the ideal
//! single-viewpoint panorama from O and the true mixing ratio α of every pixel.
//!
//! # Conventions
//! As in `hemicam-core`: rig frame with O at the origin and +Z the prism axis, OpenCV
//! camera frames, millimetres, radians; radiance is linear `f32` RGB. Deterministic: the
//! same inputs and seed give the same image whatever the thread count.
#![deny(missing_docs)]

pub mod board;
pub mod font;
pub mod live;
pub mod perturb;
pub mod photometric;
pub mod render;
pub mod rng;
pub mod scene;
pub mod trace;

pub use live::LiveScene;
pub use render::{
    render_camera, truth_panorama, truth_panorama_rows, CameraImage, Noise, RenderSettings,
};
pub use scene::{Illumination, Scene, World};

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A scene description is invalid.
    #[error("{0}")]
    Scene(String),
}
