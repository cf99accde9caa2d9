//! `hemicam demo`: the whole HEM system on a built-in scene, in one command — design,
//! a misplaced rig, simulated calibration (intrinsics, placement with the paper's
//! move-and-measure loop, mixing ratios), a real-aperture render stitched without and
//! with mixing compensation, a resolution-uniformity comparison with the alternatives,
//! live video, photometric calibration of mismatched cameras, and `report.html`, each
//! stage measured against the simulator's truth. `hemicam demo` runs [`run`].
#![deny(missing_docs)]

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use hemicam_core::image::{Image, Rgb};
use hemicam_core::resolution::{self, Imager, ResolutionSummary};
use hemicam_core::{Rig, RigSpec};
use hemicam_sim::board::{Board, BoardScene};
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_sim::render::render_bare;
use hemicam_sim::scene::{Illumination, Scene};
use hemicam_sim::{render_camera, truth_panorama_rows, Noise, RenderSettings, World};
use hemicam_stitch::mixing::{Compensator, MixingSettings};
use hemicam_stitch::quality::AgainstTruth;
use hemicam_stitch::remap::NO_CAMERA;
use hemicam_stitch::unmix::{CameraMaps, UnmixSettings, Unmixer};
use hemicam_stitch::{Projection, RemapTable, ViewAngles};
use serde_json::json;
use std::fmt::Write as _;

use hemicam_io::atomic::write_rig;
use hemicam_io::outdir::OutputDir;

mod drift;
mod photometric;
mod report;

/// What to run the demo on.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Output folder (replaced as a whole when the demo completes).
    pub out: PathBuf,
    /// The scene seen through the rig: `builtin:lobby`, an environment map or a scene
    /// file ([`hemicam_live::scenes::load`]).
    pub scene: String,
    /// Fewer samples, views and pixels: the whole pipeline in well under a minute.
    pub quick: bool,
    /// Seed of the misplacement (and of every render).
    pub seed: u64,
    /// Largest misplacement rotation of a camera (degrees, 0…3).
    pub perturb_deg: f64,
    /// Largest misplacement displacement of a camera (mm, 0…3).
    pub perturb_mm: f64,
}

/// Progress of the long stages, for a progress bar (or nothing).
pub trait Bars: Sync {
    /// A stage of `total` steps begins.
    fn start(&self, label: &'static str, total: u64) -> Box<dyn Bar + '_>;
}

/// One stage's progress.
pub trait Bar: Sync {
    /// `n` more steps are done.
    fn inc(&self, n: u64);
    /// The stage is over.
    fn finish(&self);
}

/// No progress shown.
pub struct Quiet;

impl Bars for Quiet {
    fn start(&self, _label: &'static str, _total: u64) -> Box<dyn Bar + '_> {
        Box::new(Quiet)
    }
}

impl Bar for Quiet {
    fn inc(&self, _n: u64) {}
    fn finish(&self) {}
}

/// What a run made.
pub struct Demo {
    /// Every figure (`summary.json`).
    pub summary: serde_json::Value,
    /// The summary for people, one line a stage.
    pub text: String,
    /// The output folder, complete.
    pub dir: PathBuf,
}

/// Work sizes of a run, and where its progress goes.
struct Budget<'a> {
    bars: &'a dyn Bars,
    board_views: usize,
    board_samples: u32,
    calib_samples: u32,
    /// Samples of each mirror-light frame, and the frames averaged for each camera's
    /// final placement.
    placement_samples: u32,
    placement_frames: u32,
    scene_samples: u32,
    /// Output width divisor (1: native).
    shrink: u32,
    resolution_step_deg: f64,
}

/// Wall time of each stage.
#[derive(Default)]
struct Timings(Vec<(&'static str, f64)>);

impl Timings {
    fn time<T>(&mut self, name: &'static str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let t = Instant::now();
        let r = f()?;
        self.0.push((name, t.elapsed().as_secs_f64()));
        Ok(r)
    }
}

fn rgb8(w: u32, h: u32, bytes: &[u8]) -> Image<[u8; 3]> {
    Image {
        width: w,
        height: h,
        data: bytes.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    }
}

fn green(img: &Image<Rgb>) -> Image<f32> {
    Image {
        width: img.width,
        height: img.height,
        data: img.data.iter().map(|c| c[1]).collect(),
    }
}

/// Runs the whole demo: design, a misplaced rig, calibration, panoramas, uniformity,
/// live video and photometry, each measured against the simulator's truth; writes the
/// output folder with `report.html` and `summary.json`.
pub fn run(a: &DemoOptions, bars: &dyn Bars) -> Result<Demo> {
    let t_all = Instant::now();
    let scene = match hemicam_live::scenes::load(&a.scene)? {
        hemicam_live::scenes::SceneSpec::World(World::Scene(s)) => s,
        _ => bail!(
            "--scene {}: the demo needs a scene to look at (builtin:lobby, an environment map or a scene file), not a calibration target",
            a.scene
        ),
    };
    if !(a.perturb_deg >= 0.0 && a.perturb_deg <= 3.0 && a.perturb_mm >= 0.0 && a.perturb_mm <= 3.0)
    {
        bail!(
            "--perturb-deg and --perturb-mm must lie in 0…3 (placement starts from the ideal pose)"
        );
    }
    let budget = if a.quick {
        Budget {
            bars,
            board_views: 40,
            board_samples: 4,
            calib_samples: 4,
            placement_samples: 16,
            placement_frames: 4,
            scene_samples: 8,
            shrink: 2,
            resolution_step_deg: 2.0,
        }
    } else {
        Budget {
            bars,
            board_views: 40,
            board_samples: 8,
            calib_samples: 16,
            placement_samples: 16,
            placement_frames: 8,
            scene_samples: 48,
            shrink: 1,
            resolution_step_deg: 0.5,
        }
    };
    let out = OutputDir::create(&a.out)?;
    let mut t = Timings::default();
    let mut report = Report::default();

    // 1. Design (§2).
    let design = t.time("design", || {
        let dir = out.path("design")?;
        std::fs::create_dir_all(&dir)?;
        for fig in hemicam_io::plot::Figure::ALL {
            hemicam_io::plot::write_figure(fig, &dir, hemicam_core::design::LANDSCAPE_4_3)?;
            report.figures.push((
                format!("design/{}.png", fig.stem()),
                fig.caption().to_string(),
            ));
        }
        hemicam_core::design::optimal(6, hemicam_core::design::LANDSCAPE_4_3)
            .map_err(|e| anyhow::anyhow!("{e}"))
    })?;

    // 2. The ideal rig and a misplaced one.
    let ideal = RigSpec::prototype().build()?;
    let mut actual = perturb(
        &ideal,
        &Perturbation {
            rot_deg: a.perturb_deg,
            mm: a.perturb_mm,
            seed: a.seed,
        },
    );
    actual.name = format!("{} (misplaced, seed {})", ideal.name, a.seed);
    write_rig(&out.path("rig-ideal.toml")?, &ideal)?;
    write_rig(&out.path("rig-actual.toml")?, &actual)?;

    // 3a. Intrinsics from simulated checkerboards, for each lens of the rig.
    let intrinsics = t.time("intrinsic calibration", || {
        calibrate_intrinsics(&actual, &budget, a.seed)
    })?;
    let mut calibrated = ideal.clone();
    for (i, cam) in calibrated.cameras.iter_mut().enumerate() {
        let lens = lens_of(&intrinsics, i);
        cam.intrinsics = lens.calibrated;
        cam.intrinsics_sd_px = Some(lens.sd);
    }

    // 3b. Placement from mirror-light images, and the loop that moves every camera by
    // its reported offset and measures again (paper §3, Table 1).
    let placement = t.time("placement", || {
        place_cameras(&calibrated, &mut actual, &budget, a.seed)
    })?;
    for (i, cam) in calibrated.cameras.iter_mut().enumerate() {
        cam.rig_from_cam = placement.rows[i].final_estimate;
    }

    // 3c. Mixing ratios from controlled illumination (paper §5).
    let alpha = t.time("α calibration", || {
        estimate_alphas(&actual, &budget, a.seed)
    })?;
    let alpha_dir = out.path("alpha")?;
    std::fs::create_dir_all(&alpha_dir)?;
    for ((cam, (est, _)), direct) in calibrated
        .cameras
        .iter_mut()
        .zip(&alpha.maps)
        .zip(&alpha.directs)
    {
        let rel = format!("alpha/{}.exr", cam.name);
        hemicam_io::images::write_exr_gray(&out.path(&rel)?, est)?;
        cam.alpha_map = Some(rel);
        if let Some(d) = direct {
            let rel = format!("alpha/{}-direct.exr", cam.name);
            hemicam_io::images::write_exr_gray(&out.path(&rel)?, d)?;
            cam.direct_map = Some(rel);
        }
    }
    calibrated.name = format!("{} (calibrated)", ideal.name);
    calibrated.validate()?;
    write_rig(&out.path("rig-calibrated.toml")?, &calibrated)?;

    // 4. The scene through the placed rig, with real apertures; stitched without and
    // with mixing compensation.
    let stitched = t.time("render + stitch", || {
        stitch_scene(&scene, &actual, &calibrated, &alpha, &budget, a.seed, &out)
    })?;

    // 5. Beyond the paper: how uniformly each imager spends its pixels.
    let uniformity = t.time("resolution analysis", || {
        resolution_analysis(&calibrated, &placement, &budget, &out)
    })?;

    // 6. Live video: the moving scene through the placed rig, stitched frame after
    // frame by the video pipeline with the calibrated rig.
    let video = t.time("live video", || {
        live_video(&scene, &actual, &calibrated, &budget, &out)
    })?;

    // 7. Photometry: cameras that disagree, calibrated from flat fields; auto-exposure
    // followed from the cameras' own frames and the seams.
    let photometric = t.time("photometry", || {
        crate::photometric::run(&scene, &actual, &calibrated, a.quick, a.seed, &out, bars)
    })?;

    // 8. Drift: the rig knocked after calibration, its cameras' new rotations estimated
    // from ordinary frames.
    let drift = t.time("drift", || {
        crate::drift::run(&scene, &actual, &calibrated, a.quick, a.seed, &out)
    })?;

    let total_s = t_all.elapsed().as_secs_f64();
    let summary = json!({
        "scene": a.scene,
        "quick": a.quick,
        "seed": a.seed,
        "design": {"faces": 6, "tilt_deg": design.tilt.to_degrees(), "utilization": design.utilization, "total_vfov_deg": design.total_vfov.to_degrees()},
        "intrinsics": intrinsics.iter().map(|l| {
            let (k, truth) = (&l.calibrated, &l.truth);
            json!({
                "camera": l.camera, "views": budget.board_views, "rms_px": l.rms_px,
                "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
                "std_devs": {"fx": l.sd[0], "fy": l.sd[1], "cx": l.sd[2], "cy": l.sd[3]},
                "fx_error_pct": 100.0 * (k.fx - truth.fx) / truth.fx,
                "cy_error_px": k.cy - truth.cy,
            })
        }).collect::<Vec<_>>(),
        "placement": {
            "before_mm_max": placement.worst(|r| r.true_offset_before_mm),
            "after_mm_max": placement.worst(|r| r.true_offset_after_mm),
            "rotation_error_deg_max": placement.worst(|r| r.final_rotation_error_deg),
            "position_error_mm_max": placement.worst(|r| r.final_position_error_mm),
            // The cameras whose true final error lies within their 95 % bounds (the
            // fit's, widened by the intrinsics' error and the edge locator's).
            "within_bounds": placement.rows.iter().filter(|r| {
                r.final_rotation_error_deg <= r.rotation_uncertainty_deg
                    && r.final_position_error_mm <= r.position_uncertainty_mm
            }).count(),
        },
        "alpha_mae_in_bands": alpha.maps.iter().map(|(_, m)| *m).collect::<Vec<_>>(),
        "panorama": {
            "width": stitched.width, "height": stitched.height,
            "ws_psnr_db_mixing_off": stitched.ws_off, "ws_psnr_db_mixing_on": stitched.ws_on,
            "band_psnr_db_mixing_off": stitched.band_off, "band_psnr_db_mixing_on": stitched.band_on,
            "seam_psnr_db": stitched.seam_on,
            "band_psnr_db_true_alpha": stitched.band_on_true_alpha,
            "ws_psnr_db_pinhole": stitched.ws_geometry,
            "seam_psnr_db_pinhole": stitched.seam_geometry,
            "ws_psnr_db_unmix": stitched.ws_unmix,
            "bands": {
                "pinhole": stitched.band_pinhole, "off": stitched.band_off,
                "paper": stitched.band_on, "unmix": stitched.band_unmix,
                "paper_true_alpha": stitched.band_on_true_alpha,
                "unmix_true_alpha": stitched.band_unmix_true_alpha,
            },
            "recovered": {"paper": stitched.recovered(stitched.band_on), "unmix": stitched.recovered(stitched.band_unmix)},
            "unmix_depth_mm": if stitched.unmix_depth_mm.is_finite() { json!(stitched.unmix_depth_mm) } else { json!(null) },
            "unmix_ms": stitched.unmix_ms,
            "blind_fraction": stitched.blind_fraction,
        },
        "uniformity": uniformity.rows.iter().map(|r| json!({
            "imager": r.name, "min_ppd": r.s.min_ppd, "max_ppd": r.s.max_ppd, "uniformity": r.s.uniformity,
            "blind_fraction": r.s.blind_fraction, "seam_parallax_px_1m": r.parallax.map(|p| p[0]), "seam_parallax_px_3m": r.parallax.map(|p| p[1]),
        })).collect::<Vec<_>>(),
        "video": {
            "frames": video.report.frames, "width": video.width, "height": video.height,
            "frames_per_s": video.report.frames_per_s, "ms_per_frame": video.report.ms_per_frame,
            "moving": video.moving,
        },
        "photometric": photometric.json(),
        "drift": drift.json(),
        "timings_s": t.0.iter().map(|(n, s)| json!({"stage": n, "seconds": s})).collect::<Vec<_>>(),
        "total_s": total_s,
        "report": a.out.join("report.html"),
    });
    let figures = |list: &[(String, String)]| -> Vec<serde_json::Value> {
        list.iter()
            .map(|(src, caption)| json!({"src": src, "caption": caption}))
            .collect()
    };
    let pose = |r: &hemicam_calib::placement::PlacementReport| json!({"orientation_deg": r.orientation_deg, "offset_mm": r.offset_mm});
    let st = &stitched;
    let context = json!({
        "run": {"scene": a.scene, "seed": a.seed, "perturb_deg": a.perturb_deg, "perturb_mm": a.perturb_mm, "quick": a.quick},
        "total_s": total_s,
        "design": {
            "tilt_deg": design.tilt.to_degrees(), "utilization": design.utilization,
            "total_vfov_deg": design.total_vfov.to_degrees(), "figures": figures(&report.figures),
        },
        "intrinsics": intrinsics.iter().map(|l| {
            let (k, tr) = (&l.calibrated, &l.truth);
            json!({
                "camera": l.camera, "views": budget.board_views, "rms_px": l.rms_px,
                "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
                "truth": {"fx": tr.fx, "fy": tr.fy, "cx": tr.cx, "cy": tr.cy},
            })
        }).collect::<Vec<_>>(),
        "placement": {
            "final_frames": budget.placement_frames,
            "position_error_mm_max": placement.worst(|r| r.final_position_error_mm),
            "residual_px_max": placement.worst(|r| r.residual_px),
            "rows": placement.rows.iter().map(|r| json!({
                "camera": r.camera,
                "measured_before": pose(&r.measured_before), "truth_before": pose(&r.truth_before),
                "measured_after": pose(&r.measured_after), "truth_after": pose(&r.truth_after),
                "true_offset_before_mm": r.true_offset_before_mm, "true_offset_after_mm": r.true_offset_after_mm,
                "final_rotation_error_deg": r.final_rotation_error_deg, "final_position_error_mm": r.final_position_error_mm,
                "rotation_uncertainty_deg": r.rotation_uncertainty_deg, "position_uncertainty_mm": r.position_uncertainty_mm,
            })).collect::<Vec<_>>(),
        },
        "alpha_mae": alpha.maps.iter().map(|(_, m)| *m).collect::<Vec<_>>(),
        "st": {
            "width": st.width, "height": st.height, "samples": st.samples, "band_pixels": st.band_pixels,
            "ws_off": st.ws_off, "ws_on": st.ws_on, "ws_unmix": st.ws_unmix, "ws_geometry": st.ws_geometry,
            "band_off": st.band_off, "band_on": st.band_on, "band_unmix": st.band_unmix, "band_pinhole": st.band_pinhole,
            "band_on_true_alpha": st.band_on_true_alpha, "band_unmix_true_alpha": st.band_unmix_true_alpha,
            "seam_on": st.seam_on, "seam_geometry": st.seam_geometry, "stitch_ms": st.stitch_ms,
            "recovered_paper": st.recovered(st.band_on), "recovered_unmix": st.recovered(st.band_unmix),
            "unmix_depth_mm": st.unmix_depth_mm.is_finite().then_some(st.unmix_depth_mm),
            "unmix_ms": st.unmix_ms, "blind_fraction": st.blind_fraction,
        },
        "uniformity": {
            "min_elevation_deg": uniformity.min_elevation_deg, "blind_deg": uniformity.blind_deg,
            "body_radius_mm": uniformity.body_radius_mm, "range_max": uniformity.range.1,
            "rows": uniformity.rows.iter().map(|r| json!({
                "name": r.name, "sensors": r.sensors, "min_ppd": r.s.min_ppd, "max_ppd": r.s.max_ppd,
                "uniformity": r.s.uniformity, "mean_azimuth": r.s.mean_azimuth, "mean_elevation": r.s.mean_elevation,
                "blind_fraction": r.s.blind_fraction, "parallax": r.parallax, "maps": r.maps,
            })).collect::<Vec<_>>(),
        },
        "video": {
            "frames": video.report.frames, "moving": video.moving, "width": video.width, "height": video.height,
            "frames_per_s": video.report.frames_per_s, "stages": video.report.stages("render"),
            "shown": figures(&video.shown),
        },
        "ph": photometric.json(),
        "dr": drift.json(),
        "timings": t.0.iter().map(|(n, s)| json!({"stage": n, "seconds": s})).collect::<Vec<_>>(),
    });
    let html = report::render(&context)?;
    hemicam_io::atomic::write_atomic(&out.path("report.html")?, html.as_bytes())?;
    hemicam_io::atomic::write_atomic(
        &out.path("summary.json")?,
        serde_json::to_vec_pretty(&summary)?.as_slice(),
    )?;
    let dir = out.commit()?;
    let mut text = String::new();
    let _ = writeln!(text, "HEM demo — {} ({:.0} s)", a.scene, total_s);
    let _ = writeln!(
        text,
        "  design      N = 6: tilt {:.3}°, sensor utilisation {:.2} %, 360° × {:.1}°",
        design.tilt.to_degrees(),
        100.0 * design.utilization,
        design.total_vfov.to_degrees()
    );
    for l in &intrinsics {
        let (c, k, rms, truth) = (&l.camera, &l.calibrated, l.rms_px, &l.truth);
        let _ = writeln!(
        text,
            "  intrinsics  {c}: RMS {rms:.3} px, fx {:.2} (truth {:.2}), cx {:.2} ({:.2}), cy {:.2} ({:.2})",
            k.fx, truth.fx, k.cx, truth.cx, k.cy, truth.cy
        );
    }
    let _ = writeln!(
        text,
        "  placement   offsets from the ideal {:.3} mm → {:.3} mm after one move; final estimate within {:.3}° / {:.3} mm of the truth",
        placement.worst(|r| r.true_offset_before_mm),
        placement.worst(|r| r.true_offset_after_mm),
        placement.worst(|r| r.final_rotation_error_deg),
        placement.worst(|r| r.final_position_error_mm),
    );
    let _ = writeln!(
        text,
        "  α maps      mean |error| in the bands {:.4} (worst camera)",
        alpha.maps.iter().map(|m| m.1).fold(0.0, f64::max)
    );
    let _ = writeln!(
        text,
        "  geometry    {}×{} equirect of pinhole renders: WS-PSNR {:.2} dB, ±4 px around the seams {:.2} dB",
        stitched.width, stitched.height, stitched.ws_geometry, stitched.seam_geometry
    );
    let _ = writeln!(
        text,
        "  mixing      f/2 renders: WS-PSNR {:.2} dB off, {:.2} dB eq. 15, {:.2} dB unmix; in the bands {:.2} dB off, {:.2} dB eq. 15 (R {:.2}), {:.2} dB unmix (R {:.2}), pinhole {:.2} dB; blind {:.3} %",
        stitched.ws_off,
        stitched.ws_on,
        stitched.ws_unmix,
        stitched.band_off,
        stitched.band_on,
        stitched.recovered(stitched.band_on),
        stitched.band_unmix,
        stitched.recovered(stitched.band_unmix),
        stitched.band_pinhole,
        100.0 * stitched.blind_fraction
    );
    for r in &uniformity.rows {
        let _ = writeln!(
            text,
            "  uniformity  {:<34} min/max {:.2}, {:.1}–{:.1} px/°, blind {:.1} %",
            r.name,
            r.s.uniformity,
            r.s.min_ppd,
            r.s.max_ppd,
            100.0 * r.s.blind_fraction
        );
    }
    let _ = writeln!(
        text,
        "  live video  {} frames of {}×{} at {:.1} frames/s ({} per frame); watch live: hemicam serve",
        video.report.frames,
        video.width,
        video.height,
        video.report.frames_per_s,
        video.report.stages("render")
    );
    let _ = writeln!(
        text,
        "  photometry  mismatched cameras: WS-PSNR {:.2} dB uncorrected → {:.2} dB calibrated from flats; seam ΔE00 {:.2} → {:.2} (ideal cameras {:.2}; beyond the scene's own step {:.2}, ideal cameras {:.2}); auto-exposure tracked within {:.2} %",
        photometric.ws_before,
        photometric.ws_after,
        photometric.seam_before,
        photometric.seam_after,
        photometric.seam_ideal,
        photometric.seam_beyond_after,
        photometric.seam_beyond_ideal,
        photometric.tracking_worst_pct
    );
    let _ = writeln!(
        text,
        "  drift       cameras turned by up to {:.1}° after calibration, found from {} frames (sharp lenses): each turn within {:.3}°, each rotation within {:.3}° of the truth; seams' tears {:.2} → {:.2} px, WS-PSNR against the turned rig's own stitch {:.2} → {:.2} dB",
        0.3,
        drift.frames,
        drift.worst_error_deg(),
        drift.worst_absolute_error_deg(),
        drift.tears_before_px,
        drift.tears_after_px,
        drift.ws_before,
        drift.ws_after
    );
    let _ = writeln!(text, "  report      {}", dir.join("report.html").display());
    Ok(Demo { summary, text, dir })
}

/// What the live-video stage measured.
struct LiveVideo {
    report: hemicam_live::PipelineReport,
    width: u32,
    height: u32,
    moving: bool,
    /// Frames shown in the report: (path, caption).
    shown: Vec<(String, String)>,
}

/// The moving scene through the placed rig, `video/NNNNNN.jpg` at the demo's panorama
/// width, by the video pipeline.
fn live_video(
    scene: &Scene,
    actual: &Rig,
    calibrated: &Rig,
    budget: &Budget,
    out: &OutputDir,
) -> Result<LiveVideo> {
    let frames: u64 = if budget.shrink > 1 { 30 } else { 90 };
    let fps = 30.0;
    let width = Projection::native_equirect_width(calibrated) / budget.shrink;
    let projection = Projection::rig_equirect(calibrated, width);
    let table = RemapTable::build(calibrated, &projection);
    let (w, h) = (table.width(), table.height());
    let mut stitcher = hemicam_live::Stitcher::new(table, Vec::new());
    let source = Box::new(hemicam_live::SimSource::from_scene(actual, scene, fps));
    let dir = out.path("video")?;
    let gpano = hemicam_live::stitcher::gpano_of(&projection);
    let sink = Box::new(hemicam_live::ImageSequenceSink::create(
        &dir,
        true,
        (w, h),
        gpano,
    )?);
    let pipeline =
        hemicam_live::Pipeline::new(source, &mut stitcher, sink).max_frames(Some(frames));
    let report = pipeline.run()?;
    let shown = [0, frames / 3, 2 * frames / 3]
        .iter()
        .map(|&k| {
            (
                format!("video/{k:06}.jpg"),
                format!("frame {k} (t = {:.2} s)", k as f64 / fps),
            )
        })
        .collect();
    Ok(LiveVideo {
        report,
        width: w,
        height: h,
        moving: scene.is_animated(),
        shown,
    })
}

/// One lens calibrated from simulated checkerboard views.
struct LensCalibration {
    camera: String,
    calibrated: hemicam_core::Intrinsics,
    rms_px: f64,
    truth: hemicam_core::Intrinsics,
    /// Standard deviations of fx, fy, cx, cy (px).
    sd: [f64; 4],
}

/// Camera `index`'s lens among [`calibrate_intrinsics`]'s: the centre camera's, or the
/// side cameras' (one lens design, calibrated on camera 1).
fn lens_of(lenses: &[LensCalibration], index: usize) -> &LensCalibration {
    &lenses[if index == 0 { 0 } else { 1 }]
}

/// Calibrates each distinct lens of the rig (the centre camera's, a side camera's) from
/// simulated checkerboard views.
fn calibrate_intrinsics(rig: &Rig, budget: &Budget, seed: u64) -> Result<Vec<LensCalibration>> {
    let board = Board {
        cols: 9,
        rows: 6,
        square_mm: 25.0,
    };
    let mut out = Vec::new();
    for index in [0usize, 1] {
        let cam = &rig.cameras[index];
        let k = cam.intrinsics;
        let poses = board.random_poses(&k, budget.board_views, seed.wrapping_add(index as u64));
        let progress = budget.bars.start("checkerboards", poses.len() as u64);
        let mut views = Vec::new();
        for (i, pose) in poses.iter().enumerate() {
            let s = RenderSettings {
                samples: budget.board_samples,
                seed: seed.wrapping_add(1000 + i as u64),
                noise: Some(Noise::default()),
                ..Default::default()
            };
            let img = render_bare(&k, hemicam_core::Pose::identity(), &board.scene(pose), &s);
            let gray = img.gray8();
            if let Ok(c) = hemicam_calib::corners::find_chessboard(&gray, board.cols, board.rows) {
                views.push(c);
            }
            progress.inc(1);
        }
        progress.finish();
        let cal = hemicam_calib::intrinsics::calibrate(k.width, k.height, &board, &views)
            .with_context(|| format!("{}: intrinsic calibration", cam.name))?;
        let sd = cal.std_devs.unwrap_or([f64::NAN; 9]);
        out.push(LensCalibration {
            camera: cam.name.clone(),
            calibrated: cal.intrinsics,
            rms_px: cal.rms_px,
            truth: k,
            sd: [sd[0], sd[1], sd[2], sd[3]],
        });
    }
    Ok(out)
}

struct PlacementRow {
    camera: String,
    truth_before: hemicam_calib::placement::PlacementReport,
    measured_before: hemicam_calib::placement::PlacementReport,
    truth_after: hemicam_calib::placement::PlacementReport,
    measured_after: hemicam_calib::placement::PlacementReport,
    true_offset_before_mm: f64,
    true_offset_after_mm: f64,
    final_estimate: hemicam_core::Pose,
    final_rotation_error_deg: f64,
    final_position_error_mm: f64,
    residual_px: f64,
    /// The final fit's own 95 % bounds (degrees, mm).
    rotation_uncertainty_deg: f64,
    position_uncertainty_mm: f64,
}

struct PlacementResult {
    rows: Vec<PlacementRow>,
}

impl PlacementResult {
    /// The largest value of `f` over the cameras.
    fn worst(&self, f: impl Fn(&PlacementRow) -> f64) -> f64 {
        self.rows.iter().map(f).fold(0.0, f64::max)
    }
}

/// The simulated camera on its mount: mirror-light renders of camera `index` of the
/// actual rig, which the loop moves.
struct SimulatedMount<'a> {
    actual: &'a mut Rig,
    index: usize,
    samples: u32,
    /// Frames averaged for the final measurement.
    final_frames: u32,
    seed: u64,
    progress: &'a dyn Bar,
}

impl hemicam_calib::placement::Mount for SimulatedMount<'_> {
    fn picture(&mut self, round: u32) -> Result<Image<f32>, hemicam_calib::CalibError> {
        // The first picture only decides the move; the last is the placement reported,
        // so it averages `final_frames` frames (as `calibrate placement --image DIR`).
        let frames = if round == 0 { 1 } else { self.final_frames };
        let world = World::Calibration(Illumination::MirrorLight { level: 0.9 });
        let mean = hemicam_core::image::mean_image((0..frames).map(|frame| {
            let s = RenderSettings {
                samples: self.samples,
                noise: Some(Noise::default()),
                seed: self.seed.wrapping_add(
                    2000 + 10 * self.index as u64 + round as u64 + 1_000_000 * frame as u64,
                ),
                ..Default::default()
            };
            green(&render_camera(self.actual, self.index, &world, &s).image)
        }))
        .expect("at least one frame");
        self.progress.inc(1);
        Ok(mean)
    }

    fn translate(&mut self, by: nalgebra::Vector3<f64>) {
        self.actual.cameras[self.index].rig_from_cam.translation += by;
    }
}

/// Runs the paper's move-and-measure loop on every camera of `actual` (which is
/// moved), with the truth beside each measurement; the placements' bounds take in the
/// error of the intrinsics they were read with (`calibrated` records their standard
/// deviations).
fn place_cameras(
    calibrated: &Rig,
    actual: &mut Rig,
    budget: &Budget,
    seed: u64,
) -> Result<PlacementResult> {
    let n = actual.cameras.len();
    let progress = budget.bars.start("placement", 2 * n as u64);
    let report = hemicam_calib::placement::report;
    let mut rows = Vec::new();
    for i in 0..n {
        let ideal_t = calibrated.ideal_pose(i).translation;
        let truth_before = report(calibrated, i, &actual.cameras[i].rig_from_cam);
        let true_offset_before_mm = (actual.cameras[i].rig_from_cam.translation - ideal_t).norm();
        let run = hemicam_calib::placement::move_and_measure(
            calibrated,
            i,
            &mut SimulatedMount {
                actual,
                index: i,
                samples: budget.placement_samples,
                final_frames: budget.placement_frames,
                seed,
                progress: progress.as_ref(),
            },
        )?;
        let truth = actual.cameras[i].rig_from_cam;
        // Its bounds take in the intrinsics' standard deviations, which `calibrated`
        // records.
        let second = run.after;
        rows.push(PlacementRow {
            camera: actual.cameras[i].name.clone(),
            truth_before,
            measured_before: report(calibrated, i, &run.before.rig_from_cam),
            truth_after: report(calibrated, i, &truth),
            measured_after: report(calibrated, i, &second.rig_from_cam),
            true_offset_before_mm,
            true_offset_after_mm: (truth.translation - ideal_t).norm(),
            final_estimate: second.rig_from_cam,
            final_rotation_error_deg: (truth.rotation.inverse() * second.rig_from_cam.rotation)
                .angle()
                .to_degrees(),
            final_position_error_mm: (truth.translation - second.rig_from_cam.translation).norm(),
            residual_px: second.residual_px,
            rotation_uncertainty_deg: second.rotation_uncertainty_deg,
            position_uncertainty_mm: second.position_uncertainty_mm,
        });
    }
    progress.finish();
    Ok(PlacementResult { rows })
}

struct AlphaResult {
    /// Per camera: the estimated map and its mean |error| inside the true bands.
    maps: Vec<(Image<f32>, f64)>,
    /// Per camera: the estimated direct share β, where the camera sees past its mirror.
    directs: Vec<Option<Image<f32>>>,
}

fn estimate_alphas(rig: &Rig, budget: &Budget, seed: u64) -> Result<AlphaResult> {
    let n = rig.cameras.len();
    let progress = budget.bars.start("α calibration", n as u64);
    let mut maps = Vec::new();
    let mut directs = Vec::new();
    for i in 0..n {
        let s = RenderSettings {
            samples: 4 * budget.calib_samples,
            noise: Some(Noise::default()),
            seed: seed.wrapping_add(3000 + i as u64),
            ..Default::default()
        };
        let lit = render_camera(
            rig,
            i,
            &World::Calibration(Illumination::AlphaMirror { level: 1.0 }),
            &s,
        );
        let direct = render_camera(
            rig,
            i,
            &World::Calibration(Illumination::AlphaDirect { level: 1.0 }),
            &s,
        );
        let est = hemicam_calib::mixing::estimate_alpha(&lit.image, Some(&direct.image), None)
            .with_context(|| rig.cameras[i].name.clone())?;
        let (mut sum, mut count) = (0.0f64, 0usize);
        for (e, t) in est.alpha.data.iter().zip(&lit.alpha.data) {
            if *t > 0.02 && *t < 0.98 {
                sum += (e - t).abs() as f64;
                count += 1;
            }
        }
        maps.push((est.alpha, sum / count.max(1) as f64));
        directs.push(est.direct);
        progress.inc(1);
    }
    progress.finish();
    Ok(AlphaResult { maps, directs })
}

struct Stitched {
    width: u32,
    height: u32,
    ws_off: f64,
    ws_on: f64,
    band_off: f64,
    band_on: f64,
    seam_on: f64,
    band_pixels: usize,
    stitch_ms: f64,
    samples: u32,
    /// Band PSNR with the simulator's true α: the method's own limit on this scene.
    band_on_true_alpha: f64,
    /// WS-PSNR of pinhole renders: geometry alone.
    ws_geometry: f64,
    seam_geometry: f64,
    /// Band PSNR of the pinhole renders (nothing mixes), of `unmix` with the
    /// calibrated and the true α, and WS-PSNR with `unmix`.
    band_pinhole: f64,
    band_unmix: f64,
    band_unmix_true_alpha: f64,
    ws_unmix: f64,
    /// The scene distance `unmix` assumed (mm; infinite: far).
    unmix_depth_mm: f64,
    unmix_ms: f64,
    /// Share of the covered panorama that no camera's cell pixels reach.
    blind_fraction: f64,
}

impl Stitched {
    /// R = (PSNR_method − PSNR_off) / (PSNR_pinhole − PSNR_off) in the bands: the share
    /// of the loss to mixing a method wins back.
    fn recovered(&self, method: f64) -> f64 {
        hemicam_stitch::quality::recovered(method, self.band_off, self.band_pinhole)
    }
}

/// Renders the scene through `actual`, stitches it with `calibrated` into the
/// equirect (off and on), the fisheye frontal view, the pyramid atlas and its glTF,
/// and measures the equirect against the truth.
fn stitch_scene(
    scene: &Scene,
    actual: &Rig,
    calibrated: &Rig,
    alpha: &AlphaResult,
    budget: &Budget,
    seed: u64,
    out: &OutputDir,
) -> Result<Stitched> {
    let world = World::Scene(scene.clone());
    let n = actual.cameras.len();
    let progress = budget.bars.start("rendering the scene", n as u64);
    let renders: Vec<_> = (0..n)
        .map(|k| {
            let s = RenderSettings {
                samples: budget.scene_samples,
                seed: seed.wrapping_add(4000 + k as u64),
                ..Default::default()
            };
            let r = render_camera(actual, k, &world, &s);
            progress.inc(1);
            r
        })
        .collect();
    progress.finish();
    let frames8: Vec<Vec<u8>> = renders
        .iter()
        .map(|r| r.image.srgb8_interleaved())
        .collect();
    // Pinhole renders of the same scene through the same rig: the geometry alone
    // (calibration and stitching), without the apertures' blur and mixing.
    let pinhole8: Vec<Vec<u8>> = (0..n)
        .map(|k| {
            let s = RenderSettings {
                samples: 4,
                thin_lens: false,
                seed: seed.wrapping_add(5000 + k as u64),
                ..Default::default()
            };
            render_camera(actual, k, &world, &s)
                .image
                .srgb8_interleaved()
        })
        .collect();
    let frames_dir = out.path("frames")?;
    std::fs::create_dir_all(&frames_dir)?;
    for (cam, f) in actual.cameras.iter().zip(&frames8) {
        let k = cam.intrinsics;
        hemicam_io::images::write_png_rgb8(
            &out.path(format!("frames/{}.png", cam.name))?,
            &rgb8(k.width, k.height, f),
        )?;
    }
    let settings = MixingSettings::default();
    // Every frame compensated once per projection's table (only the pixels it reads).
    let estimated: Vec<&Image<f32>> = alpha.maps.iter().map(|(a, _)| a).collect();
    let true_alpha: Vec<&Image<f32>> = renders.iter().map(|r| &r.alpha).collect();
    let compensate_with = |table: &RemapTable, alphas: &[&Image<f32>]| -> Vec<Vec<u8>> {
        let used = table.source_usage();
        frames8
            .iter()
            .zip(alphas)
            .zip(&used)
            .map(|((f, a), u)| {
                let c = Compensator::for_pixels(a, &settings, u);
                let mut f = f.clone();
                c.apply_rgb8(&mut f, &mut Default::default());
                f
            })
            .collect()
    };
    let compensate = |table: &RemapTable| compensate_with(table, &estimated);
    // The unmixing assumes the scene at the lenses' focus distance when it has objects
    // (a room), far when it is only an environment.
    let depth_mm = if scene.objects.is_empty() {
        f64::INFINITY
    } else {
        calibrated.cameras[1].lens.focus_mm
    };
    let unmix_with = |table: &RemapTable, alphas: &[&Image<f32>]| -> (Vec<Vec<u8>>, f64) {
        let maps: Vec<CameraMaps> = alphas
            .iter()
            .zip(&alpha.directs)
            .map(|(a, d)| CameraMaps {
                alpha: a,
                direct: d.as_ref(),
            })
            .collect();
        let settings = UnmixSettings {
            depth_mm,
            ..Default::default()
        };
        let u = Unmixer::new(calibrated, &maps, Some(&table.source_usage()), &settings);
        let mut f = frames8.clone();
        let t = Instant::now();
        u.apply_rgb8(&mut f, &mut Default::default());
        (f, t.elapsed().as_secs_f64() * 1e3)
    };
    let apply = |table: &RemapTable, frames: &[Vec<u8>]| -> Vec<u8> {
        let mut o = vec![0u8; (table.width() * table.height() * 3) as usize];
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        table.apply_into(&refs, [0, 0, 0], &mut o);
        o
    };
    let (fs, _) = calibrated.native_focal_lengths();
    let width = Projection::native_equirect_width(calibrated) / budget.shrink;
    let proj = Projection::rig_equirect(calibrated, width);
    let table = RemapTable::build(calibrated, &proj);
    let (w, h) = proj.size();
    let off = apply(&table, &frames8);
    let comp = compensate(&table);
    let t = Instant::now();
    let on = apply(&table, &comp);
    let stitch_ms = t.elapsed().as_secs_f64() * 1e3;
    let on_true = apply(&table, &compensate_with(&table, &true_alpha));
    let (unmixed, unmix_ms) = unmix_with(&table, &estimated);
    let unmix = apply(&table, &unmixed);
    let unmix_true = apply(&table, &unmix_with(&table, &true_alpha).0);
    let geometry = apply(&table, &pinhole8);
    let truth = truth_panorama_rows(scene, w, h, 2).srgb8_interleaved();
    let score = AgainstTruth::new(&table, &proj, &truth, &true_alpha, 4);
    let result = Stitched {
        width: w,
        height: h,
        ws_off: score.ws(&off),
        ws_on: score.ws(&on),
        band_off: score.band(&off),
        band_on: score.band(&on),
        band_on_true_alpha: score.band(&on_true),
        seam_on: score.seam(&on),
        ws_geometry: score.ws(&geometry),
        seam_geometry: score.seam(&geometry),
        band_pixels: score.band_pixels(),
        stitch_ms,
        samples: budget.scene_samples,
        band_pinhole: score.band(&geometry),
        band_unmix: score.band(&unmix),
        band_unmix_true_alpha: score.band(&unmix_true),
        ws_unmix: score.ws(&unmix),
        unmix_depth_mm: depth_mm,
        unmix_ms,
        blind_fraction: table.blind_fraction(),
    };
    let pano = out.path("panorama")?;
    std::fs::create_dir_all(&pano)?;
    let save = |name: &str, w: u32, h: u32, bytes: &[u8]| -> Result<()> {
        hemicam_io::images::write_png_rgb8(
            &out.path(format!("panorama/{name}"))?,
            &rgb8(w, h, bytes),
        )?;
        Ok(())
    };
    save("equirect-mixing-off.png", w, h, &off)?;
    save("equirect-pinhole.png", w, h, &geometry)?;
    save("equirect-mixing-on.png", w, h, &on)?;
    save("equirect-unmix.png", w, h, &unmix)?;
    save("equirect-truth.png", w, h, &truth)?;
    let gpano = hemicam_io::images::GPano {
        full_width: w,
        full_height: w / 2,
        top: 0,
    };
    let jpg = hemicam_io::images::jpeg_from_rgb8(&rgb8(w, h, &on), 90, Some(gpano))
        .map_err(anyhow::Error::msg)?;
    hemicam_io::atomic::write_atomic(&out.path("panorama/equirect.jpg")?, &jpg)?;
    // Error maps, ×4.
    for (name, img) in [
        ("error-mixing-off.png", &off),
        ("error-mixing-on.png", &on),
        ("error-unmix.png", &unmix),
    ] {
        let e: Vec<u8> = img
            .iter()
            .zip(&truth)
            .map(|(a, b)| ((*a as i32 - *b as i32).unsigned_abs() * 4).min(255) as u8)
            .collect();
        save(name, w, h, &e)?;
    }
    // Before/after crops around the centre cell's edge (as the paper's Fig. 13d).
    let xc = (w as f64 * 0.30) as u32;
    let yb = (0..h)
        .find(|&y| {
            let c = table.taps()[(y * w + xc) as usize].camera;
            c != 0 && c != NO_CAMERA
        })
        .unwrap_or(h / 3);
    let (cw, ch) = (240u32.min(w), 120u32.min(h));
    let (x0, y0) = (
        xc.saturating_sub(cw / 2),
        yb.saturating_sub(ch / 2).min(h - ch),
    );
    for (name, img) in [
        ("crop-mixing-off.png", &off),
        ("crop-mixing-on.png", &on),
        ("crop-unmix.png", &unmix),
        ("crop-truth.png", &truth),
    ] {
        let mut c = Vec::with_capacity((4 * cw * ch * 3) as usize);
        for y in 0..2 * ch {
            for x in 0..2 * cw {
                let i = (((y0 + y / 2) * w + x0 + x / 2) * 3) as usize;
                c.extend_from_slice(&img[i..i + 3]);
            }
        }
        save(name, 2 * cw, 2 * ch, &c)?;
    }
    // The fisheye frontal view (Fig. 14) and the pyramid.
    let vfov = calibrated.design.total_vfov_deg().to_radians();
    let size = ((fs * vfov) as u32 / budget.shrink).max(16);
    let fish = Projection::Fisheye {
        width: size,
        height: size,
        vfov,
        view: ViewAngles {
            yaw: 0.0,
            pitch: std::f64::consts::FRAC_PI_2,
            roll: 0.0,
        },
    };
    let ft = RemapTable::build(calibrated, &fish);
    save("fisheye-mixing-off.png", size, size, &apply(&ft, &frames8))?;
    save(
        "fisheye-mixing-on.png",
        size,
        size,
        &apply(&ft, &compensate(&ft)),
    )?;
    save(
        "fisheye-unmix.png",
        size,
        size,
        &apply(&ft, &unmix_with(&ft, &estimated).0),
    )?;
    let pyr = Projection::pyramid(calibrated);
    let pt = RemapTable::build(calibrated, &pyr);
    let (pw, ph) = pyr.size();
    let atlas = apply(&pt, &compensate(&pt));
    save("pyramid-atlas.png", pw, ph, &atlas)?;
    if let Projection::Pyramid {
        tile_width,
        tile_height,
        ..
    } = pyr
    {
        let png = hemicam_io::plot::png_from_rgb(&atlas, pw, ph).map_err(anyhow::Error::msg)?;
        let glb = hemicam_io::rig_model::pyramid_glb(
            calibrated,
            png,
            (pw, ph),
            (tile_width, tile_height),
        );
        hemicam_io::atomic::write_atomic(&out.path("panorama/pyramid.glb")?, &glb)?;
    }
    Ok(result)
}

struct UniformityRow {
    name: String,
    sensors: String,
    s: ResolutionSummary,
    /// Seam parallax at 1 m and 3 m (px); `None`: one sensor, no seams.
    parallax: Option<[f64; 2]>,
    maps: [String; 2],
}

struct Uniformity {
    rows: Vec<UniformityRow>,
    range: (f64, f64),
    body_radius_mm: f64,
    blind_deg: f64,
    min_elevation_deg: f64,
}

/// Angular resolution of HEM and of the alternatives over the same 360° × 140° field,
/// as maps and a table.
fn resolution_analysis(
    rig: &Rig,
    placement: &PlacementResult,
    budget: &Budget,
    out: &OutputDir,
) -> Result<Uniformity> {
    let min_el = rig.design.min_elevation_deg();
    let max_theta = resolution::rig_max_theta(rig);
    let blind_deg = 10.0f64;
    let body_radius_mm = 15.0;
    let (w, h) = (640, 480);
    let imagers: Vec<(String, String, Imager)> = vec![
        (
            "HEM (this rig)".into(),
            "7 × 640 × 480".into(),
            Imager::Hem(rig),
        ),
        (
            "fisheye, equidistant".into(),
            "1 × 640 × 480".into(),
            Imager::FisheyeEquidistant {
                width: w,
                height: h,
                max_theta,
            },
        ),
        (
            "fisheye, equisolid".into(),
            "1 × 640 × 480".into(),
            Imager::FisheyeEquisolid {
                width: w,
                height: h,
                max_theta,
            },
        ),
        (
            "fisheye, equidistant, HEM's pixel count".into(),
            "1 × 1693 × 1270".into(),
            Imager::FisheyeEquidistant {
                width: 1693,
                height: 1270,
                max_theta,
            },
        ),
        (
            "parabolic catadioptric".into(),
            "1 × 640 × 480".into(),
            Imager::Parabolic {
                width: w,
                height: h,
                max_theta,
                blind_theta: blind_deg.to_radians(),
            },
        ),
    ];
    let maps: Vec<_> = imagers
        .iter()
        .map(|(_, _, im)| resolution::resolution_map(im, min_el, budget.resolution_step_deg))
        .collect();
    let hi = maps
        .iter()
        .flat_map(|m| m.along_azimuth.iter().chain(&m.along_elevation))
        .flatten()
        .fold(0.0f64, |a, &b| a.max(b));
    let range = (0.0, (hi * 1.05).ceil());
    let dir = out.path("uniformity")?;
    std::fs::create_dir_all(&dir)?;
    // Seam parallax. HEM: the placement's residual viewpoint error; the cluster: the
    // same cameras pushed out of O by their bodies.
    let residual_mm = placement.worst(|r| r.final_position_error_mm);
    let hem_parallax =
        [1000.0, 3000.0].map(|d| resolution::residual_parallax_px(rig, residual_mm, d));
    let seams = [
        (1usize, 2usize, {
            let a = 30f64.to_radians();
            nalgebra::Vector3::new(a.cos(), a.sin(), 0.7)
        }),
        (1, 0, nalgebra::Vector3::new(1.0, 0.0, 1.9)),
    ];
    let cluster = [1000.0, 3000.0].map(|d| {
        seams
            .iter()
            .map(|(a, b, s)| {
                resolution::cluster_seam_parallax_px(rig, *a, *b, s, body_radius_mm, d)
            })
            .fold(0.0, f64::max)
    });
    let mut rows = Vec::new();
    for (k, ((name, sensors, _), map)) in imagers.iter().zip(&maps).enumerate() {
        let mut files = Vec::new();
        for (axis, values) in [
            ("azimuth", &map.along_azimuth),
            ("elevation", &map.along_elevation),
        ] {
            let file = format!("uniformity/{k}-{axis}.png");
            hemicam_io::plot::write_heatmap(
                &out.path(&file)?,
                &hemicam_io::plot::Heatmap {
                    title: &format!("{name} ({sensors}): pixels per degree along {axis}"),
                    width: map.width,
                    height: map.height,
                    min_elevation_deg: min_el,
                    values,
                    range,
                },
            )?;
            files.push(file);
        }
        let parallax = (k == 0).then_some(hem_parallax);
        rows.push(UniformityRow {
            name: name.clone(),
            sensors: sensors.clone(),
            s: map.summary(),
            parallax,
            maps: [files[0].clone(), files[1].clone()],
        });
    }
    // The mirror-less cluster: HEM's cameras and resolution, HEM's maps, but parallax.
    let hem = &rows[0];
    rows.push(UniformityRow {
        name: "7-camera cluster, no mirrors".into(),
        sensors: "7 × 640 × 480".into(),
        s: hem.s,
        parallax: Some(cluster),
        maps: hem.maps.clone(),
    });
    Ok(Uniformity {
        rows,
        range,
        body_radius_mm,
        blind_deg,
        min_elevation_deg: min_el,
    })
}

/// The report's figures (besides those placed by each section).
#[derive(Default)]
struct Report {
    figures: Vec<(String, String)>,
}
