//! `hemicam serve`: the live hemispherical view in a browser.

use crate::check;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use hemicam_stitch::{Projection, RemapTable};

use crate::cmd_stitch::Mixing;

#[derive(Args)]
pub struct ServeArgs {
    /// The (calibrated) rig; default: the paper's prototype, ideally placed.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// What to show: `sim:lobby` (the live simulator, the default), a folder of frame
    /// folders (cam0/000000.png …, played in a loop), of videos (cam0.mp4 …, played
    /// once through ffmpeg), or a source file of live cameras and streams
    /// (sources.toml, docs/video.md).
    #[arg(long, default_value = "sim:lobby")]
    source: String,
    /// Where to listen. Loopback unless you say otherwise (0.0.0.0:8080 shows the
    /// camera to the whole network).
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: String,
    /// Frames per second of the source.
    #[arg(long, default_value_t = 30.0, value_parser = check::positive(240.0))]
    fps: f64,
    /// Width of the streamed panorama (the stitching runs at the native size; 0 streams
    /// that).
    #[arg(long, default_value_t = 2048, value_parser = clap::value_parser!(u32).range(0..=check::MAX_WIDTH as i64))]
    stream_width: u32,
    /// JPEG quality of the stream.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u8).range(1..=100))]
    quality: u8,
    /// The compressed stream beside the JPEG ones: `h264` (fragmented MP4 at
    /// /api/stream.mp4, which the viewer plays where the browser can, through ffmpeg)
    /// or `off`.
    #[arg(long, value_enum, default_value = "h264")]
    stream_codec: StreamCodec,
    /// Bit rate of the compressed stream, as 4M or 800k.
    #[arg(long, default_value = "4M", value_parser = check::bitrate)]
    stream_bitrate: u64,
    /// Also push the stream to a server: rtmp://HOST/APP/KEY, srt://HOST:PORT, udp://,
    /// tcp:// or rtsp:// (H.264 through ffmpeg).
    #[arg(long)]
    out: Option<String>,
    /// Mixing compensation near the mirror edges: `paper` (eq. 15) or `unmix` (the
    /// rig's geometry; needs α and direct maps), as for `stitch`.
    #[arg(long, value_enum, default_value = "off")]
    mixing: Mixing,
    /// `--mixing unmix`: the scene's distance (mm) for the parallax of the light a
    /// camera sees past its mirror (default: far).
    #[arg(long, value_parser = check::positive(1e12))]
    unmix_depth_mm: Option<f64>,
    /// Track each camera's exposure and white balance frame by frame, from its own
    /// frames and the seams (cameras with auto-exposure); the gains show in /api/stats.
    #[arg(long)]
    track_exposure: bool,
    #[command(flatten)]
    drift: crate::cmd_stitch::DriftFlags,
    /// Live cameras (a source file): what a camera silent for the file's timeout does
    /// — `error` stops, naming it; `black` shows its cell black with a warning.
    #[arg(long, value_enum)]
    on_camera_loss: Option<crate::cmd_stitch::CameraLoss>,
    /// Stop after this many frames (default: until Ctrl-C).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    max_frames: Option<u64>,
}

/// The compressed live stream's codec.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StreamCodec {
    H264,
    Off,
}

/// The rig of `--rig`, or the ideal prototype.
pub fn rig_or_prototype(path: Option<&PathBuf>) -> Result<(hemicam_core::Rig, PathBuf)> {
    Ok(match path {
        Some(p) => (crate::files::read_rig(p)?, p.clone()),
        None => (
            hemicam_core::RigSpec::prototype().build()?,
            PathBuf::from("prototype.toml"),
        ),
    })
}

pub fn run(a: ServeArgs) -> Result<()> {
    let (rig, rig_path) = rig_or_prototype(a.rig.as_ref())?;
    let projection = Projection::rig_equirect(&rig, Projection::native_equirect_width(&rig));
    let Projection::Equirect { min_elevation, .. } = projection else {
        unreachable!("rig_equirect is equirectangular")
    };
    let table = RemapTable::build(&rig, &projection);
    let pano = (table.width(), table.height());
    let choice = crate::cmd_stitch::mixing_choice(a.mixing, 3, a.unmix_depth_mm)?;
    let mut stitcher =
        hemicam_live::stitcher::build(&rig_path, &rig, choice, table, a.track_exposure, true)?;
    let drift = a.drift.tracking(&rig, {
        let (rig_path, projection, track) =
            (rig_path.clone(), projection.clone(), a.track_exposure);
        std::sync::Arc::new(move |r: &hemicam_core::Rig| {
            let table = RemapTable::build(r, &projection);
            hemicam_live::stitcher::build(&rig_path, r, choice, table, track, true)
        })
    });
    let (bound, sink) = hemicam_live::server::start_live(
        &a.addr,
        &rig,
        pano,
        min_elevation,
        a.stream_width,
        a.quality,
    )?;
    let stream = sink.stream_size();
    let sink = match a.stream_codec {
        StreamCodec::H264 if hemicam_live::has_ffmpeg() => {
            sink.with_video(a.fps, a.stream_bitrate)?
        }
        StreamCodec::H264 => {
            eprintln!("hemicam: note: ffmpeg is not installed, so the stream is JPEG only (no /api/stream.mp4)");
            sink
        }
        StreamCodec::Off => sink,
    };
    let sink = match &a.out {
        Some(url) => sink.with_push(url, a.fps)?,
        None => sink,
    };
    let source = hemicam_live::open_source_with(
        &a.source,
        &rig,
        a.fps,
        crate::cmd_stitch::live_options(a.on_camera_loss),
    )?;
    if let Some(note) = source.note() {
        eprintln!("{note}");
    }
    let sync = source.sync_stats();
    if let Some(s) = &sync {
        sink.hub().set_sync(s.clone());
    }
    if let Some(d) = &drift {
        sink.hub().set_drift(d.status.clone());
    }
    if !bound.ip().is_loopback() {
        eprintln!("hemicam: note: listening on {bound}, reachable from other machines");
    }
    eprintln!(
        "serving {} at http://{bound}/ — panorama {}×{} stitched ({} kernel), streamed {}×{} (Ctrl-C stops)",
        source.describe(),
        pano.0,
        pano.1,
        hemicam_stitch::Kernel::best().name(),
        stream.0,
        stream.1
    );
    let sink = Box::new(sink);
    let mut pipeline = hemicam_live::Pipeline::new(source, &mut stitcher, sink)
        .max_frames(a.max_frames)
        .realtime(true)
        .looping(true);
    if let Some(d) = &drift {
        pipeline = pipeline.track_drift(d);
    }
    let report = crate::progress::run_pipeline(pipeline, true)?;
    crate::cmd_stitch::report_drift(drift.as_ref());
    eprintln!(
        "{}: {:.1} frames/s (per frame: {})",
        report.output,
        report.frames_per_s,
        report.stages("source")
    );
    crate::cmd_stitch::report_sync(sync.as_ref(), &report);
    Ok(())
}
