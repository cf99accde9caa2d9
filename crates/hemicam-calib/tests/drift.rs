//! Drift from ordinary frames against the simulator: cameras turned by up to 0.5°
//! after calibration, recovered from frames of the lobby (their mirror edges, the
//! seams' tears as the check), and what it refuses.

use hemicam_calib::drift::{estimate_drift, Drift, DriftOptions};
use hemicam_calib::CalibError;
use hemicam_core::image::Image;
use hemicam_core::rig::Rig;
use hemicam_core::RigSpec;
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_sim::scene::Scene;
use hemicam_sim::{render_camera, Noise, RenderSettings, World};

/// `frames` frames of `scene` as `actual` records them through sharp lenses (linear
/// luminance), each with its own sensor noise.
fn record(actual: &Rig, scene: &Scene, frames: u64, thin_lens: bool) -> Vec<Vec<Image<f32>>> {
    let world = World::Scene(scene.clone());
    (0..frames)
        .map(|f| {
            (0..actual.cameras.len())
                .map(|k| {
                    let settings = RenderSettings {
                        samples: if thin_lens { 16 } else { 4 },
                        thin_lens,
                        noise: Some(Noise::default()),
                        seed: 1000 + f,
                        ..Default::default()
                    };
                    let r = render_camera(actual, k, &world, &settings);
                    Image {
                        width: r.image.width,
                        height: r.image.height,
                        data: r
                            .image
                            .data
                            .iter()
                            .map(|c| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2])
                            .collect(),
                    }
                })
                .collect()
        })
        .collect()
}

/// Per camera, the angle (degrees) between the estimated and the true rotation.
fn errors(est: &Drift, actual: &Rig) -> Vec<f64> {
    est.rig
        .cameras
        .iter()
        .zip(&actual.cameras)
        .map(|(e, t)| {
            (t.rig_from_cam.rotation.inverse() * e.rig_from_cam.rotation)
                .angle()
                .to_degrees()
        })
        .collect()
}

#[test]
fn turned_cameras_are_recovered_in_ordinary_frames() {
    let ideal = RigSpec::prototype().build().unwrap();
    for seed in [3u64, 4] {
        let actual = perturb(
            &ideal,
            &Perturbation {
                rot_deg: 0.5,
                mm: 0.0,
                seed,
            },
        );
        let frames = record(&actual, &hemicam_sim::scene::lobby(), 3, false);
        let est = estimate_drift(&ideal, &frames, &DriftOptions::default())
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let err = errors(&est, &actual);
        let turned: Vec<f64> = errors(
            &Drift {
                rig: ideal.clone(),
                ..est.clone()
            },
            &actual,
        );
        println!(
            "seed {seed}: turned by {turned:.3?}°, errors {err:.4?}°, bounds {:.4?}°, seams {:.4} -> {:.4}",
            est.cameras.iter().map(|c| c.uncertainty_deg).collect::<Vec<_>>(),
            est.seam_residual_before,
            est.seam_residual_after
        );
        for (k, e) in err.iter().enumerate() {
            assert!(
                *e <= 0.05,
                "seed {seed}, camera {k}: {e:.4}° from the truth"
            );
            assert_eq!(est.cameras[k].frames_used, 3);
        }
        // The seams' tears (px) shrink with the rotations found.
        assert!(est.seam_residual_after < 0.5 * est.seam_residual_before);
        assert!(est.absolute);
    }
}

#[test]
fn a_rig_that_has_not_drifted_stays_put() {
    let ideal = RigSpec::prototype().build().unwrap();
    let frames = record(&ideal, &hemicam_sim::scene::lobby(), 2, false);
    let est = estimate_drift(&ideal, &frames, &DriftOptions::default()).unwrap();
    let moved: Vec<f64> = est
        .cameras
        .iter()
        .map(|c| c.rotation.norm().to_degrees())
        .collect();
    println!("moved {moved:.4?}°");
    assert!(moved.iter().all(|&m| m <= 0.02), "{moved:.4?}");
}

#[test]
fn it_refuses_a_plain_scene_and_blurred_edges() {
    let ideal = RigSpec::prototype().build().unwrap();
    // A uniform scene: only the centre camera's opening shows (against the dark
    // flats); the side cameras' edges and the seams show nothing.
    let frames = record(&ideal, &Scene::uniform(0.5), 1, false);
    let e = estimate_drift(&ideal, &frames, &DriftOptions::default()).unwrap_err();
    println!("{e}");
    assert!(matches!(e, CalibError::IllConditioned(_)), "{e}");
    assert!(e.to_string().contains("cam1: too little structure across its seams (0 edge crossings) and no sharp mirror edges"), "{e}");
    // The prototype's f/2 lenses blur every edge into a mixing band, and the lobby's
    // stripes run along four of the six top seams: nothing fixes those cameras' yaw.
    let frames = record(&ideal, &hemicam_sim::scene::lobby(), 1, true);
    let e = estimate_drift(&ideal, &frames, &DriftOptions::default()).unwrap_err();
    println!("{e}");
    assert!(e.to_string().contains("no sharp mirror edges"), "{e}");
}

/// With no camera's edges used, the tears alone place the cameras relative to one
/// another (the rig's mean rotation held). A camera's turn moves its content along a
/// seam and across it; an edge that crosses the seam at a slant turns the second into a
/// tear too, and without that the solve could not reduce the tears at all (seed 3:
/// 2.22 -> 2.19 px, cameras up to 2.2° off relative to one another).
#[test]
fn the_tears_alone_place_the_cameras_relative_to_one_another() {
    let ideal = RigSpec::prototype().build().unwrap();
    let actual = perturb(
        &ideal,
        &Perturbation {
            rot_deg: 0.5,
            mm: 0.0,
            seed: 3,
        },
    );
    let frames = record(&actual, &hemicam_sim::scene::lobby(), 3, false);
    let opts = DriftOptions {
        max_uncertainty_deg: 1e3,
        max_edge_blur_px: 0.0,
    };
    let est = estimate_drift(&ideal, &frames, &opts).unwrap();
    assert!(!est.absolute, "no camera's edges were to be used");
    // The true turns and the estimates, each less its mean over the cameras.
    let truth: Vec<nalgebra::Vector3<f64>> = actual
        .cameras
        .iter()
        .zip(&ideal.cameras)
        .map(|(a, i)| (a.rig_from_cam.rotation * i.rig_from_cam.rotation.inverse()).scaled_axis())
        .collect();
    let n = truth.len() as f64;
    let truth_mean = truth.iter().sum::<nalgebra::Vector3<f64>>() / n;
    let est_mean = est
        .cameras
        .iter()
        .map(|c| c.rotation)
        .sum::<nalgebra::Vector3<f64>>()
        / n;
    let err: Vec<f64> = est
        .cameras
        .iter()
        .zip(&truth)
        .map(|(c, t)| {
            ((c.rotation - est_mean) - (t - truth_mean))
                .norm()
                .to_degrees()
        })
        .collect();
    println!(
        "relative errors {err:.3?}°, bounds {:.3?}°, seams {:.2} -> {:.2} px",
        est.cameras
            .iter()
            .map(|c| c.uncertainty_deg)
            .collect::<Vec<_>>(),
        est.seam_residual_before,
        est.seam_residual_after
    );
    assert!(
        est.seam_residual_after < 0.5 * est.seam_residual_before,
        "the tears went {} -> {} px",
        est.seam_residual_before,
        est.seam_residual_after
    );
    assert!(err.iter().all(|&e| e < 1.0), "relative errors {err:?}°");
}
