//! Photometric calibration against the simulator's truth: cameras with jittered
//! response, exposure, white balance and vignetting, calibrated from flat fields, then
//! a scene stitched with the calibrated models against the same scene rendered by ideal
//! cameras.

use std::path::PathBuf;

use hemicam_calib::photometric::{calibrate_cameras, PhotometricSettings};
use hemicam_core::image::Image;
use hemicam_core::photometric::Response;
use hemicam_core::rig::Rig;
use hemicam_core::RigSpec;
use hemicam_sim::photometric::{auto_exposure, jitter, Jitter};
use hemicam_sim::render::record_frames;
use hemicam_sim::scene::{lobby, Scene};
use hemicam_sim::{truth_panorama_rows, RenderSettings, World};
use hemicam_stitch::photometric::Correction;
use hemicam_stitch::quality::{equirect_ws_psnr, seam_delta_e, seam_delta_e_beyond};
use hemicam_stitch::{Projection, RemapTable, Stitcher};

fn env_scene(name: &str) -> Scene {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../data/hdri/{name}.exr"));
    Scene::from_environment(hemicam_io::images::read_linear(&path).unwrap())
}

/// What every camera of `rig` records of `scene` (pinhole), as 8-bit codes.
fn frames(rig: &Rig, scene: &Scene, samples: u32, exposure: f32) -> Vec<Image<[u8; 3]>> {
    let settings = RenderSettings {
        samples,
        thin_lens: false,
        exposure,
        ..Default::default()
    };
    record_frames(rig, &World::Scene(scene.clone()), &settings)
        .iter()
        .zip(&rig.cameras)
        .map(|(f, c)| Image {
            width: c.intrinsics.width,
            height: c.intrinsics.height,
            data: f.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
        })
        .collect()
}

/// The exposures of the flat-field series (the reference 1 among them).
const SERIES: [f64; 12] = [
    1.0 / 1024.0,
    1.0 / 512.0,
    1.0 / 256.0,
    1.0 / 128.0,
    1.0 / 64.0,
    1.0 / 32.0,
    1.0 / 16.0,
    0.125,
    0.25,
    0.5,
    1.0,
    2.0,
];

/// The ideal geometry with every camera's photometric model calibrated from flats of
/// `actual`.
fn calibrated(ideal: &Rig, actual: &Rig, series: &[f64]) -> Rig {
    let uniform = Scene::uniform(0.5);
    let shots: Vec<(f64, Vec<Image<[u8; 3]>>)> = series
        .iter()
        .map(|&t| (t, frames(actual, &uniform, 1, t as f32)))
        .collect();
    let mut rig = ideal.clone();
    let fits = calibrate_cameras(ideal, &shots, &PhotometricSettings::default()).unwrap();
    for (cam, fit) in rig.cameras.iter_mut().zip(fits) {
        cam.photometric = fit.model;
    }
    rig
}

fn stitch(stitcher: &mut Stitcher, frames: &[Image<[u8; 3]>]) -> Vec<u8> {
    let mut f: Vec<Vec<u8>> = frames
        .iter()
        .map(|i| i.data.iter().flatten().copied().collect())
        .collect();
    let mut out = vec![0u8; (stitcher.table().width() * stitcher.table().height() * 3) as usize];
    stitcher.stitch(&mut f, &mut out);
    out
}

struct Figures {
    corrected_db: f64,
    uncorrected_db: f64,
    seam_de: f64,
    seam_de_clean: f64,
    seam_de_uncorrected: f64,
    /// The seams' ΔE00 beyond what the scene's truth shows there, calibrated and with
    /// ideal cameras.
    seam_beyond: f64,
    seam_beyond_clean: f64,
}

fn measure(ideal: &Rig, actual: &Rig, cal: &Rig, scene: &Scene, exposure: f32) -> Figures {
    let proj = Projection::rig_equirect(ideal, Projection::native_equirect_width(ideal));
    let table = RemapTable::build(ideal, &proj);
    let clean = frames(ideal, scene, 4, exposure);
    let recorded = frames(actual, scene, 4, exposure);
    let mut plain = Stitcher::new(table.clone(), Vec::new());
    let want = stitch(&mut plain, &clean);
    let uncorrected = stitch(&mut plain, &recorded);
    let mut fixed = Stitcher::new(table.clone(), Vec::new()).with_photometric(Correction::new(cal));
    let got = stitch(&mut fixed, &recorded);
    let psnr = |a: &[u8]| equirect_ws_psnr(&table, &proj, a, &want);
    // The scene as a perfect camera at O would record it, on the panorama's grid.
    let mut truth = truth_panorama_rows(scene, table.width(), table.height(), 2);
    for c in truth.data.iter_mut().flatten() {
        *c *= exposure;
    }
    let truth = truth.srgb8_interleaved();
    Figures {
        corrected_db: psnr(&got),
        uncorrected_db: psnr(&uncorrected),
        seam_de: seam_delta_e(&table, &got, true).sides,
        seam_de_clean: seam_delta_e(&table, &want, true).sides,
        seam_de_uncorrected: seam_delta_e(&table, &uncorrected, true).sides,
        seam_beyond: seam_delta_e_beyond(&table, &got, &truth, true),
        seam_beyond_clean: seam_delta_e_beyond(&table, &want, &truth, true),
    }
}

#[test]
fn calibrated_cameras_stitch_as_ideal_ones_would() {
    let ideal = RigSpec::prototype().build().unwrap();
    let mut worst = f64::INFINITY;
    for seed in [3u64, 11] {
        let actual = jitter(
            &ideal,
            &Jitter {
                seed,
                ..Jitter::default()
            },
        );
        let cal = calibrated(&ideal, &actual, &SERIES);
        for (name, scene) in [
            ("city", env_scene("city")),
            ("forest", env_scene("forest")),
            ("interior", env_scene("interior")),
            ("studio", env_scene("studio")),
            ("lobby", lobby()),
        ] {
            // Exposed as a camera's auto-exposure would: at exposure 1 most of city's sky
            // is above full scale, and what an over-exposed camera clips is lost.
            let exposure = auto_exposure(&scene, 0.6);
            let f = measure(&ideal, &actual, &cal, &scene, exposure);
            println!(
                "seed {seed}, {name} (exposure {exposure:.3}): WS-PSNR {:.2} dB corrected, {:.2} dB uncorrected; seam ΔE00 {:.3} corrected, {:.3} uncorrected, {:.3} ideal cameras; beyond the truth {:.3} corrected, {:.3} ideal cameras",
                f.corrected_db, f.uncorrected_db, f.seam_de, f.seam_de_uncorrected, f.seam_de_clean,
                f.seam_beyond, f.seam_beyond_clean
            );
            // What the calibrated cameras add at the seams beyond the scene's own step
            // there is what ideal cameras add (the stitch's resampling of detail across
            // the top seams' gap), and no more.
            assert!(
                f.seam_beyond < f.seam_beyond_clean + 0.2,
                "{name}: seam ΔE00 beyond the truth {} (ideal cameras {})",
                f.seam_beyond,
                f.seam_beyond_clean
            );
            assert!(
                f.uncorrected_db < 35.0,
                "{name}: the jitter shows ({} dB)",
                f.uncorrected_db
            );
            // The lobby's cells differ in content across the seams (1.6 with ideal
            // cameras): there the cameras must add nothing to what the scene shows.
            assert!(
                f.seam_de < 1.0 || f.seam_de < f.seam_de_clean + 0.2,
                "{name}: seam ΔE00 {} (ideal cameras {})",
                f.seam_de,
                f.seam_de_clean
            );
            worst = worst.min(f.corrected_db);
        }
    }
    assert!(worst >= 45.0, "worst WS-PSNR {worst} dB");
}

#[test]
fn without_a_series_the_response_is_kept_and_the_rest_still_fitted() {
    // sRGB cameras (what the rig assumes without a series): one flat suffices.
    let ideal = RigSpec::prototype().build().unwrap();
    let actual = jitter(
        &ideal,
        &Jitter {
            response: Some(Response::Srgb),
            seed: 5,
            ..Jitter::default()
        },
    );
    let cal = calibrated(&ideal, &actual, &[1.0]);
    for (a, c) in actual.cameras.iter().zip(&cal.cameras) {
        let (pa, pc) = (&a.photometric, &c.photometric);
        assert_eq!(pc.response, Response::Srgb);
        for ch in 0..3 {
            let rel = pc.gain(ch) / pa.gain(ch) - 1.0;
            assert!(
                rel.abs() < 0.01,
                "{}: channel {ch} gain off by {:.2} %",
                a.name,
                100.0 * rel
            );
        }
        // The fall-off at the middle of the image's right edge.
        let k = a.intrinsics;
        let x = k.width - 1;
        let y = k.height / 2;
        let (va, vc) = (
            hemicam_core::photometric::vignetting_at(a, x as f64, y as f64),
            hemicam_core::photometric::vignetting_at(c, x as f64, y as f64),
        );
        assert!(
            (vc / va - 1.0).abs() < 0.02,
            "{}: fall-off {vc} vs {va}",
            a.name
        );
    }
}
