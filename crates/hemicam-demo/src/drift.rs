//! The demo's drift section: the placed rig knocked after calibration (every camera
//! turned by up to 0.3°), a few ordinary frames of the scene through sharp lenses, and
//! `calibrate drift`'s estimate from them against the truth; the scene stitched with
//! the rig as calibrated and as updated (docs/drift.md).

use anyhow::Result;
use hemicam_calib::drift::{estimate_drift, luminance_frames, DriftOptions};
use hemicam_core::Rig;
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_sim::render::record_frames;
use hemicam_sim::scene::Scene;
use hemicam_sim::{Noise, RenderSettings, World};
use hemicam_stitch::quality::equirect_ws_psnr;
use hemicam_stitch::{Projection, RemapTable, Stitcher};
use serde_json::json;

use hemicam_io::outdir::OutputDir;

/// The largest turn of the knock (degrees).
const KNOCK_DEG: f64 = 0.3;

/// What the section measured.
pub struct DriftDemo {
    pub frames: usize,
    /// Per camera: how far it turned; how far the turn found is from it; how far the
    /// rotation found is from the truth (which the calibrated rig's own errors, the
    /// intrinsics and positions the edges are read with, count in); the estimate's 95 %
    /// bound (degrees).
    pub cameras: Vec<(String, f64, f64, f64, f64)>,
    pub tears_before_px: f64,
    pub tears_after_px: f64,
    /// The stitched scene against the drifted rig's own (a rig that knew the knock):
    /// WS-PSNR with the calibrated rig and with the updated one.
    pub ws_before: f64,
    pub ws_after: f64,
}

impl DriftDemo {
    pub fn worst_error_deg(&self) -> f64 {
        self.cameras.iter().map(|c| c.2).fold(0.0, f64::max)
    }

    pub fn worst_absolute_error_deg(&self) -> f64 {
        self.cameras.iter().map(|c| c.3).fold(0.0, f64::max)
    }

    pub fn json(&self) -> serde_json::Value {
        json!({
            "frames": self.frames,
            "knock_deg_max": KNOCK_DEG,
            "cameras": self.cameras.iter().map(|(n, t, e, a, u)| json!({"camera": n, "turned_deg": t, "turn_error_deg": e, "rotation_error_deg": a, "uncertainty_deg": u})).collect::<Vec<_>>(),
            "turn_error_deg_max": self.worst_error_deg(),
            "rotation_error_deg_max": self.worst_absolute_error_deg(),
            "seam_tears_px_before": self.tears_before_px,
            "seam_tears_px_after": self.tears_after_px,
            "ws_psnr_db_calibrated_rig": self.ws_before,
            "ws_psnr_db_updated_rig": self.ws_after,
        })
    }
}

/// Runs the section: `actual` is the rig as it stands after placement, `calibrated` its
/// calibrated geometry, which the estimate starts from.
pub fn run(
    scene: &Scene,
    actual: &Rig,
    calibrated: &Rig,
    quick: bool,
    seed: u64,
    out: &OutputDir,
) -> Result<DriftDemo> {
    let knocked = perturb(
        actual,
        &Perturbation {
            rot_deg: KNOCK_DEG,
            mm: 0.0,
            seed: seed ^ 0x6472,
        },
    );
    // Sharp lenses (pinhole renders): the drift needs sharp mirror edges, which the
    // prototype's f/2 lenses blur into mixing bands (docs/drift.md).
    let n_frames = if quick { 2 } else { 5 };
    let recorded: Vec<Vec<Vec<u8>>> = (0..n_frames)
        .map(|f| {
            let settings = RenderSettings {
                samples: 4,
                thin_lens: false,
                noise: Some(Noise::default()),
                seed: seed ^ (0x100 + f as u64),
                ..Default::default()
            };
            record_frames(&knocked, &World::Scene(scene.clone()), &settings)
        })
        .collect();
    let luminance = luminance_frames(calibrated, &recorded);
    let est = estimate_drift(calibrated, &luminance, &DriftOptions::default())?;
    let angle = |a: &hemicam_core::rig::Camera, b: &hemicam_core::rig::Camera| {
        (a.rig_from_cam.rotation.inverse() * b.rig_from_cam.rotation)
            .angle()
            .to_degrees()
    };
    let cameras = est
        .cameras
        .iter()
        .map(|c| {
            let k = c.camera;
            // The knock as found (the turn from the calibrated rig) against the knock
            // as it was (the turn from the rig as it stood).
            let found = est.rig.cameras[k].rig_from_cam.rotation
                * calibrated.cameras[k].rig_from_cam.rotation.inverse();
            let knock = knocked.cameras[k].rig_from_cam.rotation
                * actual.cameras[k].rig_from_cam.rotation.inverse();
            (
                knocked.cameras[k].name.clone(),
                angle(&actual.cameras[k], &knocked.cameras[k]),
                (knock.inverse() * found).angle().to_degrees(),
                angle(&knocked.cameras[k], &est.rig.cameras[k]),
                c.uncertainty_deg,
            )
        })
        .collect();

    // The first frame stitched with the calibrated rig and with the updated one, against
    // the stitch of the rig that knew the knock.
    let proj = Projection::rig_equirect(calibrated, Projection::native_equirect_width(calibrated));
    let stitch = |rig: &Rig| {
        let table = RemapTable::build(rig, &proj);
        let (w, h) = (table.width(), table.height());
        let mut s = Stitcher::new(table.clone(), Vec::new());
        let mut f = recorded[0].clone();
        let mut o = vec![0u8; (w * h * 3) as usize];
        s.stitch(&mut f, &mut o);
        (table, o)
    };
    let (table, want) = stitch(&knocked);
    let (_, before) = stitch(calibrated);
    let (_, after) = stitch(&est.rig);
    std::fs::create_dir_all(out.path("drift")?)?;
    let (w, h) = (table.width(), table.height());
    // A crop around the seam between cam1 and cam2 (azimuth 30°), above the horizon.
    let (cw, ch) = (w / 8, h / 3);
    let (x0, y0) = ((w as f64 * (30.0 / 360.0)) as u32 - cw / 2, h / 4);
    for (name, px) in [("before", &before), ("after", &after)] {
        let mut crop = Vec::with_capacity((cw * ch * 3) as usize);
        for y in y0..y0 + ch {
            let row = ((y * w + x0) * 3) as usize;
            crop.extend_from_slice(&px[row..row + (cw * 3) as usize]);
        }
        hemicam_io::images::write_png_rgb8(
            &out.path(format!("drift/{name}.png"))?,
            &crate::rgb8(cw, ch, &crop),
        )?;
    }
    Ok(DriftDemo {
        frames: n_frames,
        cameras,
        tears_before_px: est.seam_residual_before,
        tears_after_px: est.seam_residual_after,
        ws_before: equirect_ws_psnr(&table, &proj, &before, &want),
        ws_after: equirect_ws_psnr(&table, &proj, &after, &want),
    })
}
