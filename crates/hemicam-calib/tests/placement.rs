//! Placement from mirror-light images of perturbed rigs, against the rig rendered.

use hemicam_calib::placement::{
    add_intrinsics_uncertainty, estimate_placement, move_and_measure, report, Mount, Placement,
};
use hemicam_calib::CalibError;
use hemicam_core::image::Image;
use hemicam_core::rig::Rig;
use hemicam_core::RigSpec;
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_sim::scene::Illumination;
use hemicam_sim::{render_camera, Noise, RenderSettings, World};

/// The green channel of a render: what the placement reads.
fn green(img: &Image<hemicam_core::image::Rgb>) -> Image<f32> {
    Image {
        width: img.width,
        height: img.height,
        data: img.data.iter().map(|c| c[1]).collect(),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// How many frames of the lit mirror a placement averages (as `calibrate rig` does with
/// a folder of frames per camera): each is noisy (16 samples of the f/2 aperture and
/// sensor noise), and one frame leaves the worst of 20 rigs 0.09° / 0.09 mm off.
const FRAMES: u64 = 8;

/// Renders `FRAMES` frames of camera `index` of `actual` under mirror light (16
/// samples, sensor noise, each its own seed), averages them and places the camera
/// against `ideal`.
fn place_from_render(ideal: &Rig, actual: &Rig, index: usize, seed: u64) -> Placement {
    let world = World::Calibration(Illumination::MirrorLight { level: 0.9 });
    let gray = hemicam_core::image::mean_image((0..FRAMES).map(|frame| {
        let settings = RenderSettings {
            samples: 16,
            noise: Some(Noise::default()),
            seed: seed * FRAMES + frame,
            ..Default::default()
        };
        green(&render_camera(actual, index, &world, &settings).image)
    }))
    .expect("frames");
    estimate_placement(ideal, index, &gray).unwrap_or_else(|e| panic!("seed {seed}: {e}"))
}

#[test]
fn perturbed_rigs_are_recovered_from_their_mirror_edges() {
    let ideal = RigSpec::prototype().build().unwrap();
    let rigs: usize = std::env::var("HEMICAM_PLACEMENT_RIGS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    for index in [1usize, 0] {
        let (mut rot, mut pos) = (Vec::new(), Vec::new());
        // How often the true error lies within the fit's own 95 % bounds.
        let (mut rot_within, mut pos_within) = (0usize, 0usize);
        let mut bounds = Vec::new();
        for seed in 0..rigs as u64 {
            let actual = perturb(
                &ideal,
                &Perturbation {
                    rot_deg: 1.0,
                    mm: 2.0,
                    seed: 100 + seed,
                },
            );
            let est = place_from_render(&ideal, &actual, index, seed);
            let truth = actual.cameras[index].rig_from_cam;
            rot.push(
                (truth.rotation.inverse() * est.rig_from_cam.rotation)
                    .angle()
                    .to_degrees(),
            );
            pos.push((truth.translation - est.rig_from_cam.translation).norm());
            bounds.push((est.rotation_uncertainty_deg, est.position_uncertainty_mm));
            rot_within += (*rot.last().unwrap() <= est.rotation_uncertainty_deg) as usize;
            pos_within += (*pos.last().unwrap() <= est.position_uncertainty_mm) as usize;
            let rep = report(&ideal, index, &est.rig_from_cam);
            assert!(
                rep.rotation_error_deg <= 1.2,
                "rig {seed}: reported {:?}",
                rep
            );
        }
        let (mr, mp) = (median(rot.clone()), median(pos.clone()));
        let max_r = rot.iter().copied().fold(0.0, f64::max);
        let max_p = pos.iter().copied().fold(0.0, f64::max);
        let spread = |v: Vec<f64>| {
            let (lo, hi) = v
                .iter()
                .fold((f64::MAX, 0.0f64), |(l, h), &x| (l.min(x), h.max(x)));
            format!("{lo:.3}–{hi:.3} (median {:.3})", median(v))
        };
        println!("cam{index}: {rigs} rigs, rotation error median {mr:.4}° max {max_r:.4}°, position error median {mp:.4} mm max {max_p:.4} mm; within the fit's 95 % bounds: rotation {rot_within}, position {pos_within} of {rigs}; bounds {}°, {} mm",
            spread(bounds.iter().map(|b| b.0).collect()), spread(bounds.iter().map(|b| b.1).collect()));
        // The true errors lie within the fit's 95 % bounds as often as stated (19 of 20
        // expected; 17 allowed for the binomial spread).
        let (want_r, want_p) = (0.85, 0.85);
        assert!(
            rot_within as f64 >= want_r * rigs as f64 && pos_within as f64 >= want_p * rigs as f64,
            "cam{index}: within the 95 % bounds: rotation {rot_within}, position {pos_within} of {rigs}"
        );
        // Every one of the 20 within 0.05° and 0.05 mm. (From one frame the worst were
        // 0.094° / 0.090 mm, the noise's; the centre camera was 0.22 mm off while its
        // edge model took the top edge where, off O, the taper's lower edge bounds its
        // view: `Prism::bounding_opening_edge`.)
        assert!(max_r <= 0.05, "cam{index}: worst rotation error {max_r}°");
        assert!(max_p <= 0.05, "cam{index}: worst position error {max_p} mm");
    }
}

/// Intrinsics that are off turn the placement with them, and the fit's own bounds cannot
/// see it: read with a principal point 0.6 px off, a clean render places the side
/// camera outside its fit's bounds; given that standard deviation, the widened bounds
/// hold the error, and grow by no more than the error's size warrants.
#[test]
fn bounds_take_in_the_error_of_the_intrinsics() {
    let ideal = RigSpec::prototype().build().unwrap();
    let actual = perturb(
        &ideal,
        &Perturbation {
            rot_deg: 0.5,
            mm: 0.5,
            seed: 3,
        },
    );
    let index = 1;
    let r = render_camera(
        &actual,
        index,
        &World::Calibration(Illumination::MirrorLight { level: 0.9 }),
        &RenderSettings {
            samples: 64,
            ..Default::default()
        },
    );
    let gray = green(&r.image);
    let mut off = ideal.clone();
    off.cameras[index].intrinsics.cx += 0.6;
    let mut p = estimate_placement(&off, index, &gray).unwrap();
    let truth = actual.cameras[index].rig_from_cam;
    let err = (truth.rotation.inverse() * p.rig_from_cam.rotation)
        .angle()
        .to_degrees();
    let fit_bound = p.rotation_uncertainty_deg;
    add_intrinsics_uncertainty(&off, &mut p, [0.0, 0.0, 0.6, 0.0]);
    println!(
        "rotation error {err:.4}°; the fit's bound {fit_bound:.4}°, with the intrinsics' {:.4}°",
        p.rotation_uncertainty_deg
    );
    assert!(
        err > fit_bound,
        "{err} within the fit's own bound {fit_bound}"
    );
    assert!(
        p.rotation_uncertainty_deg >= err,
        "{err} outside the widened bound {}",
        p.rotation_uncertainty_deg
    );
    assert!(
        p.rotation_uncertainty_deg < fit_bound + 4.0 * err,
        "the widened bound {} is out of proportion to the error {err}",
        p.rotation_uncertainty_deg
    );
    // A rig that records the standard deviations gets the widened bounds directly.
    off.cameras[index].intrinsics_sd_px = Some([0.0, 0.0, 0.6, 0.0]);
    let q = estimate_placement(&off, index, &gray).unwrap();
    assert_eq!(q.rig_from_cam, p.rig_from_cam);
    assert_eq!(q.rotation_uncertainty_deg, p.rotation_uncertainty_deg);
    assert_eq!(q.position_uncertainty_mm, p.position_uncertainty_mm);
}

/// The paper's procedure (Table 1): measure, move the camera by the reported offset,
/// measure again. The offset must shrink to the measurement's own error.
/// The simulated camera on its mount: mirror-light renders of one camera of a rig that
/// the loop moves.
struct SimulatedMount<'a> {
    actual: &'a mut Rig,
    index: usize,
}

impl Mount for SimulatedMount<'_> {
    fn picture(&mut self, round: u32) -> Result<Image<f32>, CalibError> {
        let world = World::Calibration(Illumination::MirrorLight { level: 0.9 });
        let settings = RenderSettings {
            samples: 16,
            noise: Some(Noise::default()),
            seed: round as u64,
            ..Default::default()
        };
        let r = render_camera(self.actual, self.index, &world, &settings);
        Ok(green(&r.image))
    }

    fn translate(&mut self, by: nalgebra::Vector3<f64>) {
        self.actual.cameras[self.index].rig_from_cam.translation += by;
    }
}

#[test]
fn the_placement_loop_brings_the_camera_into_place() {
    let ideal = RigSpec::prototype().build().unwrap();
    let mut actual = perturb(
        &ideal,
        &Perturbation {
            rot_deg: 0.3,
            mm: 2.0,
            seed: 77,
        },
    );
    let index = 2;
    let ideal_t = ideal.cameras[index].rig_from_cam.translation;
    let before = (actual.cameras[index].rig_from_cam.translation - ideal_t).norm();
    let run = move_and_measure(
        &ideal,
        index,
        &mut SimulatedMount {
            actual: &mut actual,
            index,
        },
    )
    .unwrap();
    let after = (actual.cameras[index].rig_from_cam.translation - ideal_t).norm();
    let rep = report(&ideal, index, &run.after.rig_from_cam);
    println!(
        "true offset {before:.4} → {after:.4} mm; measured after the move {:.4?} mm",
        rep.offset_mm
    );
    assert!(
        before > 0.5,
        "the perturbation should start the camera out of place"
    );
    assert!(after < 0.15, "{before} → {after} mm");
    // It moved by minus the offset it measured first, and the second measurement sees
    // the camera where it now is.
    let measured = run.before.rig_from_cam.translation - ideal_t;
    assert!((run.moved_by + measured).norm() < 1e-12);
    let seen = (run.after.rig_from_cam.translation - ideal_t).norm();
    assert!(
        (seen - after).abs() < 0.15,
        "measured {seen}, true {after} mm"
    );
}

#[test]
fn bad_images_are_refused_with_the_camera_named() {
    let ideal = RigSpec::prototype().build().unwrap();
    let dark = Image {
        width: 640,
        height: 480,
        data: vec![0.0f32; 640 * 480],
    };
    let e = estimate_placement(&ideal, 3, &dark)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cam3") && e.contains("edges"), "{e}");
    let small = Image {
        width: 320,
        height: 240,
        data: vec![0.5f32; 320 * 240],
    };
    let e = estimate_placement(&ideal, 1, &small)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cam1") && e.contains("320×240"), "{e}");
    // Only the top and bottom edges lit (a horizontal band): too few edges to place.
    let mut band = dark.clone();
    for y in 100..380 {
        for x in 0..640 {
            band.data[y * 640 + x] = 0.8;
        }
    }
    let e = estimate_placement(&ideal, 1, &band)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cam1"), "{e}");
}
