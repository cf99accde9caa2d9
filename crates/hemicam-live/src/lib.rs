//! Live video for the HEM camera: seven streams in, panoramas out.
//!
//! - [`Source`]s: frame folders, per-camera videos (through the system's ffmpeg), live
//!   cameras and streams named in a source file ([`live`], grouped by capture time) and
//!   the live simulator ([`open_source`] picks one from a name);
//! - [`Sink`]s: numbered frames, a video file, and the live web server
//!   ([`server::start_live`]);
//! - the bounded [`Pipeline`] between them, with a [`Cancel`] token;
//! - [`stitcher::build`]: the per-frame stitcher of a rig file with its calibrated maps;
//! - [`scenes::load`]: the scenes a name resolves to (for the simulator and `sim:`);
//! - [`load`]: the live system's throughput benchmarks.
//!
//! The command-line tool is a thin layer over this crate; docs/architecture.md shows
//! where it sits.
#![deny(missing_docs)]

pub mod drift;
pub mod live;
pub mod load;
mod pipeline;
mod resize;
pub mod scenes;
pub mod server;
mod sink;
mod source;
pub mod stitcher;
pub mod video;

pub use hemicam_stitch::Stitcher;
pub use pipeline::{Cancel, Latency, Pipeline, PipelineReport, StageSeconds};
pub use resize::Resizer;
pub use sink::{FfmpegSink, ImageSequenceSink, Sink, PUSH_SCHEMES};
pub use source::{
    has_ffmpeg, open_source, open_source_with, read_frame_into, FfmpegSource, ImageSequence,
    SimSource, Source, VIDEO_EXTENSIONS,
};
