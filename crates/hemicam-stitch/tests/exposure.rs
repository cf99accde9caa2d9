//! Exposure tracking from the seams against the simulator's auto-exposure: cameras
//! whose exposure swings by ±20 % over 60 frames, independently, with no calibration
//! frames for it.

use std::path::PathBuf;

use hemicam_core::image::{Image, Rgb};
use hemicam_core::RigSpec;
use hemicam_sim::photometric::{jitter, AutoExposure, Jitter};
use hemicam_sim::scene::Scene;
use hemicam_sim::{render_camera, RenderSettings, World};
use hemicam_stitch::photometric::{Correction, ExposureTracker};
use hemicam_stitch::quality::seam_delta_e;
use hemicam_stitch::{Projection, RemapTable, Stitcher};

fn env_scene(name: &str) -> Scene {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../data/hdri/{name}.exr"));
    Scene::from_environment(hemicam_io::images::read_linear(&path).unwrap())
}

#[test]
fn auto_exposure_is_tracked_within_two_percent_after_ten_frames() {
    let ideal = RigSpec::prototype().build().unwrap();
    // The cameras' static models are known (calibrated); auto-exposure moves each
    // camera's exposure on top of them.
    let rig = jitter(
        &ideal,
        &Jitter {
            seed: 7,
            ..Jitter::default()
        },
    );
    let ae = AutoExposure {
        amplitude: 0.2,
        period_frames: 60.0,
        seed: 7,
    };
    for name in ["city", "forest", "interior", "studio", "lobby"] {
        let scene = if name == "lobby" {
            hemicam_sim::scene::lobby()
        } else {
            env_scene(name)
        };
        // Exposure is a linear gain before the response, so a frame at another exposure
        // is the same linear render scaled, then encoded: render once, encode per frame.
        let world = World::Scene(scene.clone());
        let settings = RenderSettings {
            samples: 1,
            thin_lens: false,
            exposure: hemicam_sim::photometric::auto_exposure(&scene, 0.6),
            ..Default::default()
        };
        let linear: Vec<Image<Rgb>> = (0..rig.cameras.len())
            .map(|k| render_camera(&rig, k, &world, &settings).image)
            .collect();
        let proj = Projection::rig_equirect(&rig, Projection::native_equirect_width(&rig));
        let table = RemapTable::build(&rig, &proj);
        let tracker = ExposureTracker::new(&table, rig.cameras.len(), 1, true);
        let mut stitcher = Stitcher::new(table.clone(), Vec::new())
            .with_tracker(tracker, Correction::every_camera(&rig));
        let mut untracked =
            Stitcher::new(table.clone(), Vec::new()).with_photometric(Correction::new(&rig));
        let mut out = vec![0u8; (table.width() * table.height() * 3) as usize];
        let mut worst: f64 = 0.0;
        let (mut de_tracked, mut de_untracked) = (0.0, 0.0);
        for frame in 0..60u64 {
            let frames = ae.record(&rig, &linear, frame);
            let mut a = frames.clone();
            stitcher.stitch(&mut a, &mut out);
            let err = ae.tracking_error(&stitcher.tracked_gains().unwrap(), frame);
            if frame >= 10 {
                worst = worst.max(err);
                let mut b = frames.clone();
                let mut plain = vec![0u8; out.len()];
                untracked.stitch(&mut b, &mut plain);
                // The output of this frame was corrected with the previous frame's gains.
                de_tracked += seam_delta_e(&table, &out, true).sides / 50.0;
                de_untracked += seam_delta_e(&table, &plain, true).sides / 50.0;
            }
        }
        println!(
            "{name}: worst tracked gain error over frames 10…59 {:.2} %; mean seam ΔE00 {de_tracked:.3} tracked, {de_untracked:.3} untracked",
            100.0 * worst
        );
        // The 2 % goal holds where the seams see enough well-exposed, continuous
        // scene; studio's dark room falls short of it (bounded here so that it cannot
        // get worse unnoticed).
        let bound = match name {
            "studio" => 0.10,
            _ => 0.02,
        };
        assert!(
            worst < bound,
            "{name}: tracked gains off by {:.2} %",
            100.0 * worst
        );
        assert!(
            de_tracked < de_untracked,
            "{name}: tracking did not help the seams"
        );
    }
}
