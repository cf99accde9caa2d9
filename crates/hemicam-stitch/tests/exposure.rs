//! Exposure tracking against the simulator's auto-exposure: cameras whose exposure
//! swings by ±20 % over 60 frames, independently, with no calibration frames for it.

use std::path::PathBuf;

use hemicam_core::image::{Image, Rgb};
use hemicam_core::RigSpec;
use hemicam_sim::photometric::{jitter, AutoExposure, Jitter};
use hemicam_sim::scene::Scene;
use hemicam_sim::{render_camera, RenderSettings, World};
use hemicam_stitch::photometric::{Correction, ExposureTracker};
use hemicam_stitch::quality::seam_delta_e;
use hemicam_stitch::{Projection, RemapTable, Stitcher};

fn scene(name: &str) -> Scene {
    if name == "lobby" {
        return hemicam_sim::scene::lobby();
    }
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../data/hdri/{name}.exr"));
    Scene::from_environment(hemicam_io::images::read_linear(&path).unwrap())
}

/// What tracking did on one scene: the worst per-channel gain error over frames 10…59
/// (relative to the cameras' geometric mean, which seams cannot see), and the seams'
/// mean ΔE00 tracked and with the static calibration alone.
struct Tracked {
    worst: f64,
    seam_tracked: f64,
    seam_untracked: f64,
}

/// Tracks 60 frames of `name` through the prototype with jittered cameras (seed
/// `seed`) whose exposures swing under auto-exposure (seed `seed`).
fn track(name: &str, seed: u64) -> Tracked {
    let ideal = RigSpec::prototype().build().unwrap();
    // The cameras' static models are known (calibrated); auto-exposure moves each
    // camera's exposure on top of them.
    let rig = jitter(
        &ideal,
        &Jitter {
            seed,
            ..Jitter::default()
        },
    );
    let ae = AutoExposure {
        amplitude: 0.2,
        period_frames: 60.0,
        seed,
    };
    let scene = scene(name);
    // Exposure is a linear gain before the response, so a frame at another exposure is
    // the same linear render scaled, then encoded: render once, encode per frame.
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
    let mut t = Tracked {
        worst: 0.0,
        seam_tracked: 0.0,
        seam_untracked: 0.0,
    };
    for frame in 0..60u64 {
        let frames = ae.record(&rig, &linear, frame);
        let mut a = frames.clone();
        stitcher.stitch(&mut a, &mut out);
        let err = ae.tracking_error(&stitcher.tracked_gains().unwrap(), frame);
        if frame >= 10 {
            t.worst = t.worst.max(err);
            let mut b = frames.clone();
            let mut plain = vec![0u8; out.len()];
            untracked.stitch(&mut b, &mut plain);
            t.seam_tracked += seam_delta_e(&table, &out, true).sides / 50.0;
            t.seam_untracked += seam_delta_e(&table, &plain, true).sides / 50.0;
        }
    }
    println!(
        "{name}, seed {seed}: worst tracked gain error over frames 10…59 {:.2} %; mean seam ΔE00 {:.3} tracked, {:.3} untracked",
        100.0 * t.worst,
        t.seam_tracked,
        t.seam_untracked
    );
    t
}

#[test]
fn auto_exposure_is_tracked_within_two_percent_after_ten_frames() {
    for name in ["city", "forest", "interior", "studio", "lobby"] {
        let t = track(name, 7);
        assert!(
            t.worst < 0.02,
            "{name}: tracked gains off by {:.2} %",
            100.0 * t.worst
        );
        assert!(
            t.seam_tracked < t.seam_untracked,
            "{name}: tracking did not help the seams"
        );
    }
}

#[test]
fn other_rigs_and_exposure_swings_are_tracked_too() {
    // The hardest scenes with other cameras and other auto-exposure phases. The
    // studio's seams run through a dark room (codes 6…12, where one 8-bit step is 8–
    // 15 % of the value); on seed 5 it was 2.2 % off before the tracker counted a dark
    // seam's frames at a nearly constant exposure as one reading (docs/photometric.md).
    for seed in [3, 5, 11] {
        for name in ["forest", "studio"] {
            let t = track(name, seed);
            assert!(
                t.worst < 0.02,
                "{name}, seed {seed}: tracked gains off by {:.2} %",
                100.0 * t.worst
            );
        }
    }
}
