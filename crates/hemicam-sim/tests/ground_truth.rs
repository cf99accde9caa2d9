//! Known-answer tests of the simulator (issue: simulator; optics §7).

use std::path::PathBuf;
use std::sync::Arc;

use hemicam_core::image::{equirect, Image, Rgb};
use hemicam_core::rig::Rig;
use hemicam_core::{Pose, RigSpec};
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_sim::render::{pixel_path, render_bare};
use hemicam_sim::scene::{lobby, Illumination, Scene};
use hemicam_sim::{render_camera, truth_panorama, Noise, RenderSettings, World};
use nalgebra::{Point2, Vector3};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(rel)
}

/// The simulator crate has no I/O; its tests read maps with hemicam-io.
fn env_scene(name: &str) -> Scene {
    Scene::from_environment(
        hemicam_io::images::read_linear(&data(&format!("hdri/{name}.exr"))).unwrap(),
    )
}

fn pinhole() -> RenderSettings {
    RenderSettings {
        samples: 1,
        thin_lens: false,
        ..Default::default()
    }
}

fn sample_truth(truth: &Image<Rgb>, d: &Vector3<f64>) -> Rgb {
    let (u, v) = equirect::uv_from_dir(d);
    truth.sample_bilinear(
        u * truth.width as f64 - 0.5,
        v * truth.height as f64 - 0.5,
        true,
    )
}

fn luma(c: Rgb) -> f64 {
    hemicam_core::image::luma(c) as f64
}

/// A small camera (a crop of the prototype's cam1 around its centre) to keep tests fast.
fn cropped(rig: &Rig, index: usize, w: u32, h: u32) -> Rig {
    let mut r = rig.clone();
    let k = &mut r.cameras[index].intrinsics;
    k.cx -= (k.width - w) as f64 / 2.0;
    k.cy -= (k.height - h) as f64 / 2.0;
    k.width = w;
    k.height = h;
    r
}

#[test]
fn a_pinhole_at_o_sees_the_environment_as_truth_does() {
    let scene = env_scene("interior");
    // At the map's own resolution with one sample at each pixel centre, truth.exr is
    // the map itself; at twice the resolution it is a resampling.
    for (width, spp, tol) in [(1024, 1, 1e-4), (2048, 2, 0.08)] {
        let truth = truth_panorama(&scene, width, spp);
        for index in [0, 1, 4] {
            let rig = RigSpec::prototype().build().unwrap();
            let virt = rig.ideal_virtual_pose(index);
            let k = rig.cameras[index].intrinsics;
            let img = render_bare(&k, virt, &scene, &pinhole());
            let mut err = 0.0;
            let mut total = 0.0;
            for y in (0..k.height).step_by(7) {
                for x in (0..k.width).step_by(7) {
                    let d = virt.transform_vector(
                        &k.ray_from_pixel(Point2::new(x as f64, y as f64)).unwrap(),
                    );
                    let want = luma(sample_truth(&truth, &d));
                    let got = luma(img.get(x, y));
                    err += (got - want).abs();
                    total += want;
                }
            }
            let rel = err / total;
            assert!(
                rel < tol,
                "width {width}, camera {index}: relative error {rel}"
            );
        }
    }
}

/// For every side pixel whose whole aperture reflects off its own face (α = 1), the
/// image is the truth seen along the pixel's *virtual* ray from O, times the mirror's
/// reflectance: the single-viewpoint property.
fn check_single_viewpoint(
    rig: &Rig,
    scene: &Scene,
    truth: &Image<Rgb>,
    exact_tol: f64,
    truth_tol: f64,
) {
    let world = World::Scene(scene.clone());
    let rho = rig.prism.reflectance as f32;
    let prepared = scene.prepare();
    for index in 1..rig.cameras.len() {
        let r = render_camera(rig, index, &world, &pinhole());
        let k = rig.cameras[index].intrinsics;
        let virt = rig.ideal_virtual_pose(index);
        let (mut n, mut exact, mut vs_truth, mut total) = (0, 0.0f64, 0.0f64, 0.0f64);
        for y in (0..k.height).step_by(5) {
            for x in (0..k.width).step_by(5) {
                if r.alpha.get(x, y) < 1.0 {
                    continue;
                }
                let m = k
                    .normalized_from_pixel(Point2::new(x as f64, y as f64))
                    .unwrap();
                // The physical image is the mirror image of the virtual camera's.
                let d = virt.transform_vector(&Vector3::new(-m.x, m.y, 1.0));
                let got = r.image.get(x, y);
                let want = prepared.radiance(&nalgebra::Point3::origin(), &d);
                let want = [want[0] * rho, want[1] * rho, want[2] * rho];
                exact = exact.max((luma(got) - luma(want)).abs());
                let t = sample_truth(truth, &d);
                vs_truth += (luma(got) - luma(t) * rho as f64).abs();
                total += luma(t) * rho as f64;
                n += 1;
            }
        }
        assert!(n > 1000, "camera {index}: only {n} pixels with α = 1");
        assert!(
            exact < exact_tol,
            "camera {index}: max error {exact} against the scene from O"
        );
        let rel = vs_truth / total;
        assert!(
            rel < truth_tol,
            "camera {index}: mean relative error {rel} against truth.exr"
        );
    }
}

#[test]
fn ideal_rig_is_single_viewpoint_for_an_environment_map() {
    let rig = RigSpec::prototype().build().unwrap();
    let scene = env_scene("city");
    let truth = truth_panorama(&scene, 2048, 2);
    check_single_viewpoint(&cropped(&rig, 1, 640, 480), &scene, &truth, 1e-4, 0.06);
}

#[test]
fn ideal_rig_is_single_viewpoint_for_the_lobby_at_finite_depth() {
    let rig = RigSpec::prototype().build().unwrap();
    let scene = lobby();
    let truth = truth_panorama(&scene, 2048, 2);
    // Exact against the scene seen from O (1e-4 allows texture edges hit within a
    // rounding error of the same point); within interpolation error against truth.exr,
    // whose sharp procedural edges make that error larger than for a photograph.
    check_single_viewpoint(&rig, &scene, &truth, 2e-3, 0.12);
}

#[test]
fn a_perturbed_rig_breaks_the_single_viewpoint_by_the_predicted_amount() {
    let ideal = RigSpec::prototype().build().unwrap();
    let p = Perturbation {
        rot_deg: 1.0,
        mm: 2.0,
        seed: 3,
    };
    let actual = perturb(&ideal, &p);
    for index in 1..ideal.cameras.len() {
        let k = ideal.cameras[index].intrinsics;
        let virt = ideal.ideal_virtual_pose(index);
        let delta = actual.cameras[index].rig_from_cam.rotation
            * ideal.cameras[index].rig_from_cam.rotation.inverse();
        let (axis, angle) = delta.axis_angle().unwrap();
        let mut worst = 0.0f64;
        for y in (20..k.height - 20).step_by(40) {
            for x in (120..k.width - 120).step_by(40) {
                let path = pixel_path(&actual, index, x as f64, y as f64);
                if path.mirror != Some(index as u32 - 1) {
                    continue;
                }
                let m = k
                    .normalized_from_pixel(Point2::new(x as f64, y as f64))
                    .unwrap();
                let ideal_dir = virt
                    .transform_vector(&Vector3::new(-m.x, m.y, 1.0))
                    .normalize();
                let measured = path.dir.angle(&ideal_dir);
                // A rotation δ of the camera turns the reflected ray by δ mirrored in the
                // face: the angle is that of rotating the ideal ray by the mirrored
                // rotation, |a′ × d|·δ for small δ, with a′ the mirrored axis.
                let n = ideal.prism.face_plane(index as u32 - 1).normal;
                let mirrored_axis = -(axis.into_inner() - n * (2.0 * n.dot(&axis)));
                let predicted = mirrored_axis.cross(&ideal_dir).norm() * angle;
                worst = worst.max((measured - predicted).abs() / angle);
            }
        }
        assert!(
            worst < 0.02,
            "camera {index}: the ray deviation differs from the prediction by {worst} of the angle"
        );
    }
    // And in the images: the perturbed render no longer equals the truth along the
    // ideal virtual rays; it does along the actual ones.
    let scene = env_scene("city");
    let truth = truth_panorama(&scene, 2048, 2);
    let world = World::Scene(scene.clone());
    let r = render_camera(&actual, 1, &world, &pinhole());
    let k = ideal.cameras[1].intrinsics;
    let virt_ideal = ideal.ideal_virtual_pose(1);
    let virt_actual = actual.virtual_pose(1);
    let (mut e_ideal, mut e_actual) = (0.0, 0.0);
    for y in (30..450).step_by(6) {
        for x in (150..490).step_by(6) {
            if r.alpha.get(x, y) < 1.0 {
                continue;
            }
            let m = k
                .normalized_from_pixel(Point2::new(x as f64, y as f64))
                .unwrap();
            let local = Vector3::new(-m.x, m.y, 1.0);
            let got = luma(r.image.get(x, y));
            e_ideal += (got
                - 0.95 * luma(sample_truth(&truth, &virt_ideal.transform_vector(&local))))
            .abs();
            e_actual += (got
                - 0.95 * luma(sample_truth(&truth, &virt_actual.transform_vector(&local))))
            .abs();
        }
    }
    assert!(
        e_ideal > 3.0 * e_actual,
        "ideal-ray error {e_ideal} vs actual-ray error {e_actual}"
    );
}

fn ncc(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    sab / (saa * sbb).sqrt()
}

/// The seven pinhole views match an independent renderer's (optics §3): orientation,
/// trapezoids, hexagon. A left–right mirrored environment map must not match.
#[test]
fn seven_views_match_the_independent_reference() {
    let img = image::open(data("reference/seven-views-reference.png"))
        .unwrap()
        .into_rgb32f();
    let rig = RigSpec::prototype().build().unwrap();
    let scene = env_scene("interior");
    let mut mirrored = scene.clone();
    {
        let env = mirrored.environment.as_mut().unwrap();
        let src = env.image.clone();
        let mut flipped = (*src).clone();
        for y in 0..src.height {
            for x in 0..src.width {
                flipped.set(x, y, src.get(src.width - 1 - x, y));
            }
        }
        env.image = Arc::new(flipped);
    }
    let gray = |c: Rgb| luma(c).min(1.0);
    for index in 0..7 {
        let (tx, ty) = ((index % 4) as u32 * 320, (index / 4) as u32 * 240);
        // Skip the label in each tile's top-left corner.
        let reference: Vec<f64> = (24..240)
            .flat_map(|y| (0..320).map(move |x| (x, y)))
            .map(|(x, y)| {
                let p = img.get_pixel(tx + x, ty + y);
                luma([p[0], p[1], p[2]]).min(1.0)
            })
            .collect();
        let score = |s: &Scene| {
            let r = render_camera(&rig, index, &World::Scene(s.clone()), &pinhole());
            let ours: Vec<f64> = (24..240)
                .flat_map(|y| (0..320).map(move |x| (x, y)))
                .map(|(x, y)| {
                    // The reference is linear-to-sRGB encoded; compare in its encoding.
                    let c = r.image.get(2 * x, 2 * y);
                    let c = gray(c) as f32;
                    hemicam_core::image::srgb_from_linear(c) as f64
                })
                .collect();
            let reference_lin: Vec<f64> = reference.to_vec();
            ncc(&ours, &reference_lin)
        };
        let good = score(&scene);
        assert!(
            good > 0.95,
            "cam{index}: correlation with the reference {good}"
        );
        if index > 0 {
            let bad = score(&mirrored);
            assert!(
                bad < 0.8,
                "cam{index}: a mirrored map still correlates {bad}"
            );
        }
    }
}

/// Width (rows) of the mixing band along column x: rows with 0.02 < α < 0.98 in the
/// given half of the image.
fn band_width(alpha: &Image<f32>, x: u32, rows: std::ops::Range<u32>) -> u32 {
    rows.filter(|&y| {
        let a = alpha.get(x, y);
        a > 0.02 && a < 0.98
    })
    .count() as u32
}

/// Side camera 1 cropped to a strip `width` columns wide through the image centre,
/// extended 60 rows above and below the sensor so a whole mixing band is
/// measured, not just the part on the sensor.
fn centre_strip(rig: &Rig, width: u32) -> Rig {
    let mut strip = rig.clone();
    let k = &mut strip.cameras[1].intrinsics;
    k.cx -= (k.width - width).div_ceil(2) as f64;
    k.width = width;
    k.cy += 60.0;
    k.height = 600;
    strip
}

/// Mixing bands at a face's bottom and top edges (optics §6, §8). The independent
/// computation in optics §8 gives, for the prototype with a thin lens focused at 2 m,
/// 29 / 13 px at f/2, 20 / 10 at f/2.8 and 14 / 6 at f/4 (bottom / top).
#[test]
fn mixing_bands_appear_where_the_paper_saw_them() {
    let base = RigSpec::prototype();
    for (f_number, bottom_want, top_want) in [(2.0, 29, 13), (2.8, 20, 10), (4.0, 14, 6)] {
        let rig = RigSpec {
            f_number,
            ..base.clone()
        }
        .build()
        .unwrap();
        let strip = centre_strip(&rig, 9);
        let world = World::Calibration(Illumination::AlphaMirror { level: 1.0 });
        let settings = RenderSettings {
            samples: 256,
            ..Default::default()
        };
        let r = render_camera(&strip, 1, &world, &settings);
        let bottom = band_width(&r.alpha, 4, 300..600);
        let top = band_width(&r.alpha, 4, 0..300);
        println!("f/{f_number}: mixing band {bottom} px at the bottom edge, {top} px at the top edge (optics §8: {bottom_want} / {top_want}; paper ≈ 30 / 6–8)");
        assert!(
            (bottom as i32 - bottom_want).abs() <= 3,
            "f/{f_number}: bottom band {bottom} px, optics §8 {bottom_want}"
        );
        assert!(
            (top as i32 - top_want).abs() <= 3,
            "f/{f_number}: top band {top} px, optics §8 {top_want}"
        );
        assert!(bottom > 2 * top, "the bottom band is the wider one");
    }
}

/// Any sample count samples the whole aperture evenly. A partial strata grid (8 samples
/// on 3 × 3, 32 on 6 × 6) leaves a corner of the aperture unsampled and shifts every
/// defocused image toward it: at f/2 the bottom mixing band moved by 0.8 px at 8
/// samples, 1.5 px at 32 and 6.6 px at 2. The band's α summed down each column is the
/// band's position; it must match 256 samples' to within the sampling noise, and so must
/// its centre of mass across the columns.
#[test]
fn any_sample_count_samples_the_aperture_without_bias() {
    let strip = centre_strip(&RigSpec::prototype().build().unwrap(), 32);
    let world = World::Calibration(Illumination::AlphaMirror { level: 1.0 });
    let band = |samples: u32| {
        let r = render_camera(
            &strip,
            1,
            &world,
            &RenderSettings {
                samples,
                seed: 5,
                ..Default::default()
            },
        );
        // Rows 300… hold the bottom edge: below the band α is 0, above it 1, so the
        // count of lit rows per column moves with the band.
        let (mut sum, mut moment) = (0.0f64, 0.0f64);
        for y in 300..600u32 {
            for x in 0..32u32 {
                let a = r.alpha.get(x, y) as f64;
                sum += a;
                moment += a * x as f64;
            }
        }
        (sum / 32.0, moment / sum)
    };
    let (rows_ref, col_ref) = band(256);
    for samples in [2u32, 8, 12, 32, 48] {
        let (rows, col) = band(samples);
        println!(
            "{samples} samples: {rows:.3} lit rows a column (256 samples: {rows_ref:.3}), centre column {col:.4} ({col_ref:.4})"
        );
        assert!(
            (rows - rows_ref).abs() < 0.25,
            "{samples} samples: the band moved by {:.3} rows",
            rows - rows_ref
        );
        assert!(
            (col - col_ref).abs() < 0.05,
            "{samples} samples: the lit area moved by {:.4} columns",
            col - col_ref
        );
    }
}

/// A pixel's samples are stratified within the pixel too, so a sharp edge through it is
/// measured with far less noise than independent samples give: for a pixel a fraction c
/// of which is white, n independent samples err by √(c(1 − c)/n) of the contrast; a
/// √n × √n grid errs by about n^(−3/4). The checkerboards the intrinsics are calibrated
/// from depend on it (independent jitter left their corners 0.16 px RMS at 8 samples,
/// 0.11 px stratified).
#[test]
fn samples_are_stratified_within_the_pixel() {
    use hemicam_sim::board::BoardScene;
    let k = hemicam_core::Intrinsics::centred(320, 240, 270.0);
    let board = hemicam_core::board::Board {
        cols: 9,
        rows: 6,
        square_mm: 25.0,
    };
    let scene = board.scene(&board.random_poses(&k, 1, 3)[0]);
    let render = |samples: u32, seed: u64| {
        let s = RenderSettings {
            samples,
            seed,
            ..pinhole()
        };
        render_bare(&k, Pose::identity(), &scene, &s)
    };
    let reference = render(1024, 1);
    let (black, white) = (0.03f64, 0.9f64);
    for samples in [16u32, 12] {
        let img = render(samples, 2);
        let (mut measured, mut independent, mut pixels) = (0.0f64, 0.0f64, 0usize);
        for (i, (r, v)) in reference.data.iter().zip(&img.data).enumerate() {
            let (x, y) = (i as u32 % k.width, i as u32 / k.width);
            if x == 0 || y == 0 || x + 1 == k.width || y + 1 == k.height {
                continue;
            }
            // Pixels on an edge between a black and a white square (not the board's
            // white margin against the grey beyond it).
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for (dx, dy) in [
                (-1i32, 0i32),
                (1, 0),
                (0, -1),
                (0, 1),
                (-1, -1),
                (1, 1),
                (-1, 1),
                (1, -1),
            ] {
                let g = reference.get((x as i32 + dx) as u32, (y as i32 + dy) as u32)[1] as f64;
                (lo, hi) = (lo.min(g), hi.max(g));
            }
            let c = ((r[1] as f64 - black) / (white - black)).clamp(0.0, 1.0);
            if c > 0.1 && c < 0.9 && lo < black + 0.05 && hi > white - 0.05 {
                measured += (v[1] as f64 - r[1] as f64).powi(2);
                independent += c * (1.0 - c) * (white - black).powi(2) / samples as f64;
                pixels += 1;
            }
        }
        let ratio = measured / independent;
        println!(
            "{samples} samples, {pixels} edge pixels: variance {ratio:.3} of independent samples'"
        );
        assert!(pixels > 500, "{pixels} edge pixels");
        assert!(
            ratio < 0.5,
            "{samples} samples: variance {ratio:.3} of independent samples'"
        );
    }
}

#[test]
fn renders_are_the_same_on_any_thread_count() {
    let rig = cropped(&RigSpec::prototype().build().unwrap(), 2, 64, 48);
    let world = World::Scene(lobby());
    let settings = RenderSettings {
        samples: 8,
        noise: Some(Noise::default()),
        seed: 11,
        ..Default::default()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let a = one.install(|| render_camera(&rig, 2, &world, &settings));
    let b = three.install(|| render_camera(&rig, 2, &world, &settings));
    assert_eq!(a.image, b.image);
    assert_eq!(a.alpha, b.alpha);
    let c = render_camera(
        &rig,
        2,
        &world,
        &RenderSettings {
            seed: 12,
            ..settings
        },
    );
    assert_ne!(a.image, c.image, "the seed must matter");
}

#[test]
fn sensor_noise_has_the_predicted_spread() {
    let rig = cropped(&RigSpec::prototype().build().unwrap(), 1, 40, 40);
    let noise = Noise::default();
    let settings = RenderSettings {
        samples: 1,
        thin_lens: false,
        noise: Some(noise),
        ..Default::default()
    };
    let r = render_camera(
        &rig,
        1,
        &World::Calibration(Illumination::MirrorLight { level: 0.9 }),
        &settings,
    );
    let v: Vec<f64> = r.image.data.iter().map(|c| c[1] as f64).collect();
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
    let signal = 0.9 * 0.95;
    let want = (signal * noise.full_well_e as f64 + (noise.read_noise_e as f64).powi(2)).sqrt()
        / noise.full_well_e as f64;
    assert!((mean - signal).abs() < 3.0 * want, "mean {mean}");
    assert!((sd / want - 1.0).abs() < 0.1, "sd {sd}, predicted {want}");
}

#[test]
fn distortion_is_rendered_as_the_rig_declares() {
    // A distorting camera at O: each pixel shows the environment along the undistorted
    // ray of its position, the same ray `Intrinsics::ray_from_pixel` gives.
    let scene = env_scene("studio");
    let mut k = hemicam_core::Intrinsics::centred(160, 120, 120.0);
    k.dist = hemicam_core::Distortion {
        k1: -0.25,
        k2: 0.05,
        p1: 0.001,
        p2: -0.0005,
        k3: 0.0,
    };
    let img = render_bare(&k, Pose::identity(), &scene, &pinhole());
    let env = scene.environment.as_ref().unwrap();
    let mut plain = k;
    plain.dist = hemicam_core::Distortion::NONE;
    let undistorted = render_bare(&plain, Pose::identity(), &scene, &pinhole());
    let mut max_err = 0.0f64;
    for y in 0..k.height {
        for x in 0..k.width {
            let d = k.ray_from_pixel(Point2::new(x as f64, y as f64)).unwrap();
            max_err = max_err.max(
                (luma(img.get(x, y)) - luma(env.radiance(&d))).abs()
                    / (1.0 + luma(env.radiance(&d))),
            );
        }
    }
    assert!(max_err < 0.02, "max relative error {max_err}");
    assert_ne!(img, undistorted);
}
