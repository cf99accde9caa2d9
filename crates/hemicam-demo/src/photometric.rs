//! The demo's photometric section: the placed rig given seven cameras that disagree
//! (jittered response, exposure, white balance, vignetting), calibrated from simulated
//! flat fields, the scene stitched before and after against the same scene recorded by
//! ideal cameras; then auto-exposure followed from the cameras' own frames and the
//! seams (docs/photometric.md).

use anyhow::Result;
use hemicam_calib::photometric::{calibrate_cameras, PhotometricSettings};
use hemicam_core::image::Image;
use hemicam_core::Rig;
use hemicam_sim::photometric::{auto_exposure, jitter, AutoExposure, Jitter};
use hemicam_sim::render::record_frames;
use hemicam_sim::scene::Scene;
use hemicam_sim::{render_camera, truth_panorama_rows, RenderSettings, World};
use hemicam_stitch::photometric::{Correction, ExposureTracker};
use hemicam_stitch::quality::{equirect_ws_psnr, seam_delta_e, seam_delta_e_beyond};
use hemicam_stitch::{Projection, RemapTable, Stitcher};
use serde_json::json;

use hemicam_io::outdir::OutputDir;

/// What the section measured.
pub struct PhotometricDemo {
    /// Per camera: name, true model, fitted model.
    pub cameras: Vec<(String, String, String)>,
    /// Flat-field exposures.
    pub flats: usize,
    pub exposure: f32,
    pub ws_before: f64,
    pub ws_after: f64,
    pub seam_before: f64,
    pub seam_after: f64,
    pub seam_ideal: f64,
    /// The seams' ΔE00 beyond the scene's own step there (against the simulator's
    /// truth), calibrated and with ideal cameras.
    pub seam_beyond_after: f64,
    pub seam_beyond_ideal: f64,
    pub tracking_frames: u64,
    pub tracking_worst_pct: f64,
    pub tracking_seam_tracked: f64,
    pub tracking_seam_untracked: f64,
}

/// A model in comparable terms (a measured response fixes f⁻¹ and the gains only
/// together): the response, the light at the lens that code 128 stands for in each
/// channel, f⁻¹(128) / gain, and the fall-off 15° and 25° off axis.
fn describe(p: &hemicam_core::photometric::Photometric) -> String {
    let at = |deg: f64| p.vignetting.factor(deg.to_radians().tan().powi(2));
    let mid = |ch: usize| p.response.decode(128.0 / 255.0) / p.gain(ch);
    format!(
        "{}; code 128 = {:.4} {:.4} {:.4}; fall-off {:.3} at 15°, {:.3} at 25°",
        p.response.describe(),
        mid(0),
        mid(1),
        mid(2),
        at(15.0),
        at(25.0)
    )
}

/// 8-bit frames of every camera of `rig` looking at `scene` (pinhole).
fn frames(rig: &Rig, scene: &Scene, samples: u32, exposure: f32, seed: u64) -> Vec<Vec<u8>> {
    let settings = RenderSettings {
        samples,
        seed,
        thin_lens: false,
        exposure,
        ..Default::default()
    };
    record_frames(rig, &World::Scene(scene.clone()), &settings)
}

/// Runs the section: `actual` is the rig as it stands (ideal cameras), `calibrated` its
/// calibrated geometry.
pub fn run(
    scene: &Scene,
    actual: &Rig,
    calibrated: &Rig,
    quick: bool,
    seed: u64,
    out: &OutputDir,
    bars: &dyn crate::Bars,
) -> Result<PhotometricDemo> {
    let mismatched = jitter(
        actual,
        &Jitter {
            seed,
            ..Jitter::default()
        },
    );
    // Flat fields: builtin:uniform at an exposure series, the reference at 1.
    let uniform = Scene::uniform(hemicam_live::scenes::UNIFORM_RADIANCE as f32);
    let series: Vec<f64> = if quick {
        vec![
            1.0 / 1024.0,
            1.0 / 256.0,
            1.0 / 64.0,
            1.0 / 16.0,
            0.25,
            1.0,
            2.0,
        ]
    } else {
        (-10..=1).map(|e| 2f64.powi(e)).collect()
    };
    let progress = bars.start("rendering flat fields", series.len() as u64);
    let shots: Vec<(f64, Vec<Image<[u8; 3]>>)> = series
        .iter()
        .map(|&t| {
            let f = frames(&mismatched, &uniform, 1, t as f32, seed)
                .iter()
                .zip(&mismatched.cameras)
                .map(|(f, c)| crate::rgb8(c.intrinsics.width, c.intrinsics.height, f))
                .collect();
            progress.inc(1);
            (t, f)
        })
        .collect();
    progress.finish();
    let fits = calibrate_cameras(calibrated, &shots, &PhotometricSettings::default())?;
    let mut fitted = calibrated.clone();
    let mut cameras = Vec::new();
    for ((cam, truth), fit) in fitted.cameras.iter_mut().zip(&mismatched.cameras).zip(fits) {
        cameras.push((
            cam.name.clone(),
            describe(&truth.photometric),
            describe(&fit.model),
        ));
        cam.photometric = fit.model;
    }
    fitted.validate()?;

    // The scene, exposed as an auto-exposure would, recorded by the mismatched cameras
    // and by ideal ones; stitched with the calibrated geometry.
    let exposure = auto_exposure(scene, 0.6);
    let samples = if quick { 1 } else { 4 };
    let ideal_frames = frames(actual, scene, samples, exposure, seed ^ 0x5a);
    let recorded = frames(&mismatched, scene, samples, exposure, seed ^ 0x5a);
    let proj = Projection::rig_equirect(calibrated, Projection::native_equirect_width(calibrated));
    let table = RemapTable::build(calibrated, &proj);
    let (w, h) = (table.width(), table.height());
    let stitch = |s: &mut Stitcher, f: &[Vec<u8>]| {
        let mut f = f.to_vec();
        let mut o = vec![0u8; (w * h * 3) as usize];
        s.stitch(&mut f, &mut o);
        o
    };
    let mut plain = Stitcher::new(table.clone(), Vec::new());
    let want = stitch(&mut plain, &ideal_frames);
    let before = stitch(&mut plain, &recorded);
    let mut corrected =
        Stitcher::new(table.clone(), Vec::new()).with_photometric(Correction::new(&fitted));
    let after = stitch(&mut corrected, &recorded);
    let psnr = |a: &[u8]| equirect_ws_psnr(&table, &proj, a, &want);
    // The scene as a perfect camera at O records it, on the panorama's grid.
    let mut truth = truth_panorama_rows(scene, w, h, 2);
    for c in truth.data.iter_mut().flatten() {
        *c *= exposure;
    }
    let truth = truth.srgb8_interleaved();
    std::fs::create_dir_all(out.path("photometric")?)?;
    for (name, px) in [("ideal", &want), ("before", &before), ("after", &after)] {
        hemicam_io::images::write_png_rgb8(
            &out.path(format!("photometric/{name}.png"))?,
            &crate::rgb8(w, h, px),
        )?;
    }

    // Auto-exposure: ±20 % per camera over 60 frames, on top of the calibrated models,
    // followed from the cameras' own frames and the seams. Exposure is a linear gain
    // before the response, so each frame is the same linear render scaled, then
    // encoded.
    let world = World::Scene(scene.clone());
    let settings = RenderSettings {
        samples: 1,
        thin_lens: false,
        exposure,
        seed,
        ..Default::default()
    };
    let linear: Vec<_> = (0..mismatched.cameras.len())
        .map(|k| render_camera(&mismatched, k, &world, &settings).image)
        .collect();
    let ae = AutoExposure {
        amplitude: 0.2,
        period_frames: 60.0,
        seed,
    };
    let tracker = ExposureTracker::new(
        &table,
        fitted.cameras.len(),
        hemicam_live::stitcher::TRACKER_GAP_PX,
        true,
    );
    let mut tracked = Stitcher::new(table.clone(), Vec::new())
        .with_tracker(tracker, Correction::every_camera(&fitted));
    let frames_n: u64 = if quick { 20 } else { 60 };
    let (mut worst, mut seam_t, mut seam_u, mut counted) = (0.0f64, 0.0, 0.0, 0u32);
    for frame in 0..frames_n {
        let fr = ae.record(&mismatched, &linear, frame);
        let o = stitch(&mut tracked, &fr);
        if frame >= 10 {
            let gains = tracked.tracked_gains().unwrap_or_default();
            worst = worst.max(ae.tracking_error(&gains, frame));
            let u = stitch(&mut corrected, &fr);
            seam_t += seam_delta_e(&table, &o, true).sides;
            seam_u += seam_delta_e(&table, &u, true).sides;
            counted += 1;
        }
    }
    let demo = PhotometricDemo {
        cameras,
        flats: series.len(),
        exposure,
        ws_before: psnr(&before),
        ws_after: psnr(&after),
        seam_before: seam_delta_e(&table, &before, true).sides,
        seam_after: seam_delta_e(&table, &after, true).sides,
        seam_ideal: seam_delta_e(&table, &want, true).sides,
        seam_beyond_after: seam_delta_e_beyond(&table, &after, &truth, true),
        seam_beyond_ideal: seam_delta_e_beyond(&table, &want, &truth, true),
        tracking_frames: frames_n,
        tracking_worst_pct: 100.0 * worst,
        tracking_seam_tracked: seam_t / counted.max(1) as f64,
        tracking_seam_untracked: seam_u / counted.max(1) as f64,
    };
    Ok(demo)
}

impl PhotometricDemo {
    pub fn json(&self) -> serde_json::Value {
        json!({
            "scene_exposure": self.exposure,
            "flat_exposures": self.flats,
            "ws_psnr_db_uncorrected": self.ws_before,
            "ws_psnr_db_corrected": self.ws_after,
            "seam_delta_e_uncorrected": self.seam_before,
            "seam_delta_e_corrected": self.seam_after,
            "seam_delta_e_ideal_cameras": self.seam_ideal,
            "seam_delta_e_beyond_truth_corrected": self.seam_beyond_after,
            "seam_delta_e_beyond_truth_ideal_cameras": self.seam_beyond_ideal,
            "auto_exposure": {
                "frames": self.tracking_frames,
                "worst_gain_error_pct_after_10_frames": self.tracking_worst_pct,
                "seam_delta_e_tracked": self.tracking_seam_tracked,
                "seam_delta_e_untracked": self.tracking_seam_untracked,
            },
            "cameras": self.cameras.iter().map(|(n, t, f)| json!({"camera": n, "truth": t, "fitted": f})).collect::<Vec<_>>(),
        })
    }
}
