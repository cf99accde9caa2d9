//! `hemicam stitch`: seven frames in, one panorama out.

use crate::check;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use hemicam_stitch::{Projection, RemapTable, ViewAngles};

use hemicam_live::stitcher::{gpano_of, MixingChoice};
use hemicam_live::{FfmpegSink, ImageSequenceSink, Pipeline, Sink};

use crate::files::read_rig;

#[derive(Clone, Copy, ValueEnum)]
enum ProjectionKind {
    /// 360° × the rig's vertical FOV, row 0 the zenith.
    Equirect,
    /// A pinhole view (--yaw, --pitch, --roll, --fov-deg).
    Perspective,
    /// An equidistant fisheye whose height spans --fov-deg (the paper's Fig. 14 frontal
    /// view at 140°).
    Fisheye,
    /// The virtual truncated pyramid of paper §4 as a texture atlas, at native
    /// resolution: one tile per camera, unmirrored.
    Pyramid,
    /// A cube map as a 3 × 2 strip (+X −X +Y / −Y +Z −Z in glTF's Y-up frame).
    Cubemap,
    /// Central cylindrical, from the side cells' lowest elevation to --fov-deg's top
    /// (default 70°).
    Cylindrical,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct StitchArgs {
    /// The (calibrated) rig. Its cameras' photometric models (`calibrate photometric`),
    /// where they are not the ideal camera, are undone before stitching.
    #[arg(long)]
    rig: PathBuf,
    /// Folder with cam0.png … camN.png (one panorama).
    #[arg(long, required_unless_present = "video", conflicts_with = "video")]
    frames: Option<PathBuf>,
    /// Video in: a folder of frame folders (cam0/000000.png …), a folder of videos
    /// (cam0.mp4 …, read with the system ffmpeg), a source file of live cameras and
    /// streams (sources.toml: devices, rtsp://, udp://, srt://, http://, files, each
    /// read by ffmpeg and grouped by capture time; docs/video.md), or `sim:lobby`
    /// (the live simulator).
    /// --out is then a folder (numbered frames), a video file (.mp4, .mkv, .webm, …
    /// through ffmpeg; equirectangular ones carry the spherical metadata 360° players
    /// read, docs/video.md), http://127.0.0.1:8080 (the live server and viewer), or a
    /// streaming server to push H.264 to (rtmp://HOST/APP/KEY, srt://HOST:PORT, udp://,
    /// tcp://, rtsp://).
    #[arg(long, value_name = "SOURCE")]
    video: Option<String>,
    /// Video: frames per second of the source (frame folders and sim:) and the output.
    #[arg(long, default_value_t = 30.0, value_parser = check::positive(check::MAX_FPS))]
    fps: f64,
    /// Video: stop after this many frames (sim: sources never end by themselves).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    max_frames: Option<u64>,
    /// Video from a source file of live cameras: what a camera silent for the file's
    /// timeout does — `error` stops the run naming it, `black` shows its cell black
    /// with a warning until it comes back (overrides the file's on_loss).
    #[arg(long, value_enum)]
    on_camera_loss: Option<CameraLoss>,
    /// Video: the format of numbered output frames.
    #[arg(long, value_enum, default_value = "png")]
    format: FrameFormat,
    /// Video: play at --fps in real time (a live source's missed instants are skipped).
    #[arg(long)]
    realtime: bool,
    /// Video to http://…: width of the streamed panorama (0: the stitched width).
    #[arg(long, default_value_t = 2048, value_parser = clap::value_parser!(u32).range(0..=check::MAX_WIDTH as i64))]
    stream_width: u32,
    /// Output projection.
    #[arg(long, value_enum, default_value = "equirect")]
    projection: ProjectionKind,
    /// Output width (default: native, from the side cameras' angular resolution).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=check::MAX_WIDTH as i64))]
    width: Option<u32>,
    /// View azimuth (degrees).
    #[arg(long, default_value_t = 0.0, value_parser = check::real(-360.0, 360.0))]
    yaw: f64,
    /// View elevation (degrees; 90 looks straight up the axis, the default).
    #[arg(long, default_value_t = 90.0, value_parser = check::real(-90.0, 90.0))]
    pitch: f64,
    /// Roll about the view direction (degrees).
    #[arg(long, default_value_t = 0.0, value_parser = check::real(-360.0, 360.0))]
    roll: f64,
    /// Field of view: horizontal for perspective (default 90), top to bottom for
    /// fisheye (default: the rig's overall vertical FOV, 140° for the prototype).
    #[arg(long, value_parser = check::positive(360.0))]
    fov_deg: Option<f64>,
    /// Equirectangular: the whole sphere (2:1, as 360° viewers expect), the part no
    /// camera sees transparent in a PNG (black in a JPEG).
    #[arg(long)]
    full_sphere: bool,
    /// Mixing compensation near the mirror edges (paper §5): `paper` is eq. 15 (a
    /// window, α maps); `unmix` unmixes every band pixel from the rig's geometry (α and
    /// direct maps, `calibrate rig --alpha-mirror --alpha-direct`; docs/unmixing.md).
    #[arg(long, value_enum, default_value = "off")]
    mixing: Mixing,
    /// Window side for `--mixing paper` (odd).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=63))]
    window: u32,
    /// `--mixing unmix`: the scene's distance (mm) for the parallax of the light a
    /// camera sees past its mirror (default: far, as an environment).
    #[arg(long, value_parser = check::positive(1e12))]
    unmix_depth_mm: Option<f64>,
    /// Video: track each camera's exposure and white balance from frame to frame, from
    /// its own frames and the seams (cameras with auto-exposure), on top of the rig's
    /// photometric model.
    #[arg(long)]
    track_exposure: bool,
    #[command(flatten)]
    drift: DriftFlags,
    /// Output image: .png, .jpg (equirectangular JPEGs carry GPano XMP for 360°
    /// viewers) or .exr (linear).
    #[arg(long)]
    out: PathBuf,
}

/// Drift tracking's flags (`stitch --video`, `serve`).
#[derive(Args, Clone, Copy, Debug)]
pub struct DriftFlags {
    /// Video: estimate the cameras' drift in the background from the frames (their
    /// mirror edges and the seams' tears, docs/drift.md) and swap the updated rig in
    /// between frames; the estimates show in /api/stats and the run's summary.
    #[arg(long)]
    pub track_drift: bool,
    /// --track-drift: keep one frame in this many for the estimate.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
    pub drift_every: u64,
    /// --track-drift: frames per estimate.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub drift_frames: u64,
}

impl DriftFlags {
    /// The tracking these flags ask for, rebuilding the stitcher as `build` does.
    pub fn tracking(
        &self,
        rig: &hemicam_core::Rig,
        rebuild: hemicam_live::drift::Rebuild,
    ) -> Option<hemicam_live::drift::DriftTracking> {
        self.track_drift
            .then(|| hemicam_live::drift::DriftTracking {
                every: self.drift_every,
                frames: self.drift_frames as usize,
                rig: rig.clone(),
                rebuild,
                status: Default::default(),
            })
    }
}

/// The end of a run's drift tracking, for the summary.
pub fn report_drift(t: Option<&hemicam_live::drift::DriftTracking>) {
    let Some(t) = t else { return };
    let s = t.status.lock().expect("drift status");
    eprintln!("drift: {} estimate(s), {} applied", s.estimates, s.updates);
    if let Some(v) = &s.last {
        for c in v["cameras"].as_array().into_iter().flatten() {
            eprintln!(
                "{}: turned by {:.4}° since the start (95 % bound {:.4}°)",
                c["camera"].as_str().unwrap_or("?"),
                c["angle_deg"].as_f64().unwrap_or(f64::NAN),
                c["uncertainty_deg"].as_f64().unwrap_or(f64::NAN)
            );
        }
    }
    if let Some(r) = &s.refused {
        eprintln!("drift: the last estimate was refused: {r}");
    }
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FrameFormat {
    /// PNG, fast compression.
    Png,
    /// JPEG (4:2:0, quality 90; equirectangular frames carry GPano XMP).
    Jpg,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mixing {
    /// None: the bands stay mixed.
    Off,
    /// Eq. (15) of the paper over a window (`on` is its old name).
    #[value(alias = "on")]
    Paper,
    /// Per-pixel unmixing from the rig's geometry, α and direct maps.
    Unmix,
}

impl From<Mixing> for hemicam_live::stitcher::Mixing {
    fn from(m: Mixing) -> Self {
        match m {
            Mixing::Off => Self::Off,
            Mixing::Paper => Self::Paper,
            Mixing::Unmix => Self::Unmix,
        }
    }
}

/// The mixing compensation the flags ask for, checked.
pub fn mixing_choice(mode: Mixing, window: u32, depth_mm: Option<f64>) -> Result<MixingChoice> {
    MixingChoice::new(mode.into(), window, depth_mm)
}

/// Refuse outputs whose buffers would not fit in a sane amount of memory.
const MAX_OUTPUT_PIXELS: u64 = 100_000_000;
/// Peak memory of a stitch per output pixel: the tap table, its blocked copy, the image and
/// the encoder's buffers. Measured peak RSS over pixels is 57–58 B for equirectangular
/// outputs 8000 and 12000 px wide of the default rig (`/usr/bin/time -v`, with and without
/// `--mixing paper`, PNG and JPEG); 64 B bounds it.
const BYTES_PER_OUTPUT_PIXEL: u64 = 64;

pub fn run(a: StitchArgs) -> Result<()> {
    let rig = read_rig(&a.rig)?;
    let projection = projection_of(&a, &rig)?;
    if let Some(source) = &a.video {
        return run_video(&a, &rig, projection, source);
    }
    let ext = hemicam_io::extension_lowercase(&a.out);
    let glb = ext == "glb";
    if glb && !matches!(projection, Projection::Pyramid { .. }) {
        bail!(
            "{}: a .glb output is the textured pyramid: use --projection pyramid",
            a.out.display()
        );
    }
    if !glb && !["png", "jpg", "jpeg", "exr"].contains(&ext.as_str()) {
        bail!(
            "{}: unsupported output format (use .png, .jpg, .exr, or .glb with --projection pyramid)",
            a.out.display()
        );
    }
    let frames_dir = a
        .frames
        .as_ref()
        .expect("clap requires --frames or --video");
    // Every frame is checked before any work.
    let mut frames = crate::files::read_frames(&rig, frames_dir)?;
    if a.track_exposure {
        bail!("--track-exposure follows a video (--video); one set of frames has nothing to track");
    }
    if a.drift.track_drift {
        bail!("--track-drift follows a video (--video); for one set of frames use `hemicam calibrate drift`");
    }
    let table = RemapTable::build(&rig, &projection);
    let (w, h) = (table.width(), table.height());
    let choice = mixing_choice(a.mixing, a.window, a.unmix_depth_mm)?;
    let mut stitcher = hemicam_live::stitcher::build(&a.rig, &rig, choice, table, false, false)?;
    let mut out = vec![0u8; (w * h * 3) as usize];
    stitcher.stitch(&mut frames, &mut out);
    let table = stitcher.table();
    let img = hemicam_core::image::Image {
        width: w,
        height: h,
        data: out.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    let gpano = gpano_of(&projection);
    if let (
        true,
        Projection::Pyramid {
            tile_width,
            tile_height,
            ..
        },
    ) = (glb, &projection)
    {
        let bytes: Vec<u8> = img.data.iter().flatten().copied().collect();
        let png = hemicam_io::plot::png_from_rgb(&bytes, w, h).map_err(anyhow::Error::msg)?;
        let model =
            hemicam_io::rig_model::pyramid_glb(&rig, png, (w, h), (*tile_width, *tile_height));
        hemicam_io::atomic::write_atomic(&a.out, &model)?;
    } else if a.full_sphere && ext == "png" {
        let rgba = hemicam_core::image::Image {
            width: w,
            height: h,
            data: img
                .data
                .iter()
                .enumerate()
                .map(|(i, c)| [c[0], c[1], c[2], if table.covered(i) { 255 } else { 0 }])
                .collect(),
        };
        hemicam_io::images::write_png_rgba8(&a.out, &rgba)?;
    } else {
        hemicam_io::images::write_rgb8_by_extension(&a.out, &img, gpano)?;
    }
    eprintln!(
        "wrote {} ({w}×{h}; {:.3} % of it reached by no camera's cell pixels, filled from its neighbours)",
        a.out.display(),
        100.0 * table.blind_fraction()
    );
    Ok(())
}

/// The output projection the arguments ask for, checked.
fn projection_of(a: &StitchArgs, rig: &hemicam_core::Rig) -> Result<Projection> {
    let (fs, _) = rig.native_focal_lengths();
    let native = Projection::native_equirect_width(rig);
    let view = ViewAngles {
        yaw: a.yaw.to_radians(),
        pitch: a.pitch.to_radians(),
        roll: a.roll.to_radians(),
    };
    let projection = match a.projection {
        ProjectionKind::Equirect => {
            let width = a.width.unwrap_or(native);
            if a.full_sphere {
                Projection::equirect(width, -std::f64::consts::FRAC_PI_2)
            } else {
                Projection::rig_equirect(rig, width)
            }
        }
        ProjectionKind::Perspective => {
            let fov = a.fov_deg.unwrap_or(90.0);
            if !(fov > 0.0 && fov < 179.0) {
                bail!("--fov-deg {fov}: a perspective view needs 0 < FOV < 179°; use --projection fisheye for wider views");
            }
            // Native: the side cameras' pixels per radian at the view's centre.
            let width = a
                .width
                .unwrap_or_else(|| (2.0 * fs * (0.5 * fov.to_radians()).tan()).round() as u32);
            Projection::Perspective {
                width,
                height: (width as f64 * 0.75).round() as u32,
                hfov: fov.to_radians(),
                view,
            }
        }
        ProjectionKind::Pyramid => Projection::pyramid(rig),
        ProjectionKind::Cubemap => {
            // Native: a face spans 90°, at the side cameras' pixels per radian.
            Projection::Cubemap {
                size: a
                    .width
                    .map(|w| w / 3)
                    .unwrap_or_else(|| (2.0 * fs).round() as u32),
            }
        }
        ProjectionKind::Cylindrical => {
            let min_el = rig.design.min_elevation_deg().to_radians();
            let max_el = a.fov_deg.unwrap_or(70.0).to_radians();
            if !(max_el > min_el && max_el < 89f64.to_radians()) {
                bail!("--fov-deg {}: the cylinder's top elevation must lie between the cells' lowest elevation and 89°", max_el.to_degrees());
            }
            let width = a.width.unwrap_or(native);
            let f = width as f64 / std::f64::consts::TAU;
            let height = (f * (max_el.tan() - min_el.tan())).round().max(1.0) as u32;
            Projection::Cylindrical {
                width,
                height,
                max_elevation: max_el,
                min_elevation: min_el,
            }
        }
        ProjectionKind::Fisheye => {
            let fov = a.fov_deg.unwrap_or(rig.design.total_vfov_deg());
            let size = a
                .width
                .unwrap_or_else(|| (fs * fov.to_radians()).round() as u32);
            Projection::Fisheye {
                width: size,
                height: size,
                vfov: fov.to_radians(),
                view,
            }
        }
    };
    if a.full_sphere && !matches!(a.projection, ProjectionKind::Equirect) {
        bail!("--full-sphere applies to --projection equirect only");
    }
    let (w, h) = projection.size();
    if w == 0 || h == 0 {
        bail!("--width must be at least 1");
    }
    let pixels = w as u64 * h as u64;
    let need = pixels * BYTES_PER_OUTPUT_PIXEL;
    let available = check::available_memory().unwrap_or(u64::MAX);
    if pixels > MAX_OUTPUT_PIXELS || need > available {
        let limit = if pixels > MAX_OUTPUT_PIXELS {
            format!("the limit is {} Mpixel", MAX_OUTPUT_PIXELS / 1_000_000)
        } else {
            format!(
                "this machine has {:.1} GB available",
                available as f64 / 1e9
            )
        };
        bail!(
            "an output of {w}×{h} would need about {:.1} GB for the table and image; {limit}",
            need as f64 / 1e9
        );
    }
    Ok(projection)
}

/// `--on-camera-loss`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraLoss {
    /// Stop with an error naming the camera.
    Error,
    /// Its cell black, a warning, and go on.
    Black,
}

/// The live cameras' options of `--on-camera-loss`.
pub fn live_options(loss: Option<CameraLoss>) -> hemicam_live::live::LiveOptions {
    hemicam_live::live::LiveOptions {
        on_loss: loss.map(|l| match l {
            CameraLoss::Error => hemicam_live::live::OnLoss::Error,
            CameraLoss::Black => hemicam_live::live::OnLoss::Black,
        }),
    }
}

/// After a run of live cameras: the frame sync per camera and the glass-to-glass
/// latency.
pub fn report_sync(
    sync: Option<&hemicam_live::live::SyncStats>,
    report: &hemicam_live::PipelineReport,
) {
    if let Some(s) = sync {
        let l = report.latency_ms;
        let figures = s.json();
        eprintln!(
            "frame sync ({} instants, tolerance {:.0} ms); glass to glass {:.1} ms mean, {:.1} ms p95, {:.1} ms max:\n{}",
            figures["instants"],
            figures["tolerance_ms"].as_f64().unwrap_or(0.0),
            l.mean,
            l.p95,
            l.max,
            s.summary()
        );
    }
}

/// The kind of sink an --out names in video mode.
pub enum SinkKind {
    Server(String),
    /// A streaming server that ffmpeg pushes to (rtmp://, srt://, …).
    Push(String),
    Video(PathBuf),
    Frames(PathBuf),
}

pub fn sink_kind(out: &std::path::Path) -> Result<SinkKind> {
    let text = out.to_string_lossy();
    if hemicam_live::PUSH_SCHEMES
        .iter()
        .any(|(p, _)| text.starts_with(p))
    {
        return Ok(SinkKind::Push(text.into_owned()));
    }
    if let Some(addr) = text.strip_prefix("http://") {
        return Ok(SinkKind::Server(addr.trim_end_matches('/').to_string()));
    }
    let ext = hemicam_io::extension_lowercase(out);
    if hemicam_live::VIDEO_EXTENSIONS.contains(&ext.as_str()) {
        return Ok(SinkKind::Video(out.to_path_buf()));
    }
    if !ext.is_empty() && ["png", "jpg", "jpeg", "exr", "glb"].contains(&ext.as_str()) {
        bail!(
            "{}: with --video, --out is a folder for numbered frames (--format png|jpg), a video file (.mp4, .mkv, …), http://ADDR or a stream URL (rtmp://, srt://, …)",
            out.display()
        );
    }
    Ok(SinkKind::Frames(out.to_path_buf()))
}

fn run_video(
    a: &StitchArgs,
    rig: &hemicam_core::Rig,
    projection: Projection,
    source: &str,
) -> Result<()> {
    let kind = sink_kind(&a.out)?;
    let src = hemicam_live::open_source_with(source, rig, a.fps, live_options(a.on_camera_loss))?;
    if let Some(note) = src.note() {
        eprintln!("{note}");
    }
    let sync = src.sync_stats();
    let table = RemapTable::build(rig, &projection);
    let (w, h) = (table.width(), table.height());
    let wrap = matches!(projection, Projection::Equirect { .. });
    let choice = mixing_choice(a.mixing, a.window, a.unmix_depth_mm)?;
    let mut stitcher =
        hemicam_live::stitcher::build(&a.rig, rig, choice, table, a.track_exposure, wrap)?;
    let drift = a.drift.tracking(rig, {
        let (rig_path, projection, track) = (a.rig.clone(), projection.clone(), a.track_exposure);
        std::sync::Arc::new(move |r: &hemicam_core::Rig| {
            let table = RemapTable::build(r, &projection);
            hemicam_live::stitcher::build(&rig_path, r, choice, table, track, wrap)
        })
    });
    let gpano = gpano_of(&projection);
    let live = matches!(kind, SinkKind::Server(_) | SinkKind::Push(_));
    let sink: Box<dyn Sink> = match &kind {
        SinkKind::Frames(dir) => Box::new(ImageSequenceSink::create(
            dir,
            a.format == FrameFormat::Jpg,
            (w, h),
            gpano,
        )?),
        SinkKind::Video(path) => Box::new(FfmpegSink::create(
            path,
            (w, h),
            a.fps,
            gpano.map(|g| hemicam_io::spherical::EquiBounds::from_gpano(&g, h)),
        )?),
        SinkKind::Push(url) => Box::new(FfmpegSink::push(url, (w, h), a.fps)?),
        SinkKind::Server(addr) => {
            let min_el = match projection {
                Projection::Equirect { min_elevation, .. } => min_elevation,
                _ => bail!("http:// output streams the equirectangular panorama: use --projection equirect"),
            };
            let (bound, sink) =
                hemicam_live::server::start_live(addr, rig, (w, h), min_el, a.stream_width, 80)?;
            eprintln!("serving the live panorama at http://{bound}/ (Ctrl-C stops)");
            if let Some(s) = &sync {
                sink.hub().set_sync(s.clone());
            }
            if let Some(d) = &drift {
                sink.hub().set_drift(d.status.clone());
            }
            // The compressed stream too, where ffmpeg is there (serve sets its rate).
            let sink = if hemicam_live::has_ffmpeg() {
                sink.with_video(a.fps, 4_000_000)?
            } else {
                sink
            };
            Box::new(sink)
        }
    };
    eprintln!(
        "stitching {} → {} ({w}×{h})",
        src.describe(),
        a.out.display()
    );
    let mut pipeline = Pipeline::new(src, &mut stitcher, sink)
        .max_frames(a.max_frames)
        .realtime(a.realtime || live)
        .looping(live);
    if let Some(d) = &drift {
        pipeline = pipeline.track_drift(d);
    }
    let report = crate::progress::run_pipeline(pipeline, true)?;
    eprintln!(
        "{}{}: {:.1} frames/s (per frame: {})",
        report.output,
        if report.interrupted {
            " (stopped by Ctrl-C)"
        } else {
            ""
        },
        report.frames_per_s,
        report.stages("decode")
    );
    report_sync(sync.as_ref(), &report);
    report_drift(drift.as_ref());
    if let Some(gains) = stitcher.tracked_gains() {
        for (cam, g) in rig.cameras.iter().zip(gains) {
            eprintln!(
                "{}: tracked gains r {:.4} g {:.4} b {:.4}",
                cam.name, g[0], g[1], g[2]
            );
        }
    }
    Ok(())
}
