//! Stitched panoramas against the simulator's ground truth.

mod common;

use std::path::PathBuf;

use hemicam_core::image::{Image, Rgb};
use hemicam_core::rig::Rig;
use hemicam_core::RigSpec;
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_sim::scene::{lobby, Scene};
use hemicam_sim::{render_camera, truth_panorama_rows, RenderSettings, World};
use hemicam_stitch::quality::equirect_ws_psnr;
use hemicam_stitch::{Projection, RemapTable};

fn env_scene(name: &str) -> Scene {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../data/hdri/{name}.exr"));
    Scene::from_environment(hemicam_io::images::read_linear(&path).unwrap())
}

/// The 8-bit stitch through `table` of pinhole renders of `scene` by `rig`, and the
/// truth on the same grid.
fn stitch_and_truth(rig: &Rig, table: &RemapTable, scene: &Scene) -> (Vec<u8>, Vec<u8>) {
    let world = World::Scene(scene.clone());
    let settings = RenderSettings {
        samples: 4,
        thin_lens: false,
        ..Default::default()
    };
    let frames: Vec<Image<Rgb>> = (0..rig.cameras.len())
        .map(|k| render_camera(rig, k, &world, &settings).image)
        .collect();
    let out = table.apply_f32(&frames.iter().collect::<Vec<_>>());
    let (w, h) = (table.width(), table.height());
    (
        out.srgb8_interleaved(),
        truth_panorama_rows(scene, w, h, 2).srgb8_interleaved(),
    )
}

/// WS-PSNR of the stitched equirect of `rendered_rig`'s frames, stitched with
/// `stitch_rig`, against the truth.
fn equirect_psnr(rendered_rig: &Rig, stitch_rig: &Rig, scene: &Scene, width: u32) -> f64 {
    let proj = Projection::rig_equirect(stitch_rig, width);
    let table = RemapTable::build(stitch_rig, &proj);
    let (out, truth) = stitch_and_truth(rendered_rig, &table, scene);
    equirect_ws_psnr(&table, &proj, &out, &truth)
}

#[test]
fn seams_are_invisible() {
    let rig = RigSpec::prototype().build().unwrap();
    let proj = Projection::equirect(3396, 20f64.to_radians());
    let table = RemapTable::build(&rig, &proj);
    let (out8, truth8) = stitch_and_truth(&rig, &table, &env_scene("city"));
    let seams = hemicam_stitch::quality::seam_mask(&table, 4);
    let n = seams.iter().filter(|&&s| s).count();
    let seam_db = hemicam_stitch::quality::psnr(&out8, &truth8, &|i| seams[i]);
    let rest_db = hemicam_stitch::quality::psnr(&out8, &truth8, &|i| table.covered(i) && !seams[i]);
    println!("seams: PSNR {seam_db:.2} dB in the ±4 px band around every cell boundary ({n} px), {rest_db:.2} dB elsewhere");
    assert!(n > 10_000);
    assert!(seam_db >= 33.0, "seam band {seam_db} dB");
}

#[test]
fn the_seam_band_against_the_same_scene_away_from_the_seams() {
    // The ±4 px band around the cell boundaries sees other parts of a scene than the
    // rest of the panorama, so their PSNRs differ by what the scene holds there. Here
    // the same light is stitched twice: once as it is, and once with the environment
    // turned by 90° about the vertical axis (a whole number of the map's columns and of
    // the panorama's), which moves every side seam to the middle of a cell (the cells
    // are 60° wide). The band's pixels are compared with the same directions of the
    // turned stitch, where no seam is; the truths of the two agree exactly there.
    let rig = RigSpec::prototype().build().unwrap();
    let proj = Projection::equirect(3396, 20f64.to_radians());
    let table = RemapTable::build(&rig, &proj);
    let (w, h) = (table.width() as usize, table.height() as usize);
    let band = hemicam_stitch::quality::seam_mask(&table, 4);
    // A cell's last pixels: next to another cell or to a fill across a gap.
    let next_to_other = hemicam_stitch::quality::seam_mask(&table, 1);
    let blind = |i: usize| table.seen_camera(i) == hemicam_stitch::remap::NO_CAMERA;
    let ring: Vec<bool> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            next_to_other[i]
                || (-1i64..=1).any(|dy| {
                    (-1i64..=1).any(|dx| {
                        let yy = y + dy;
                        yy >= 0
                            && yy < h as i64
                            && blind((yy as usize) * w + (x + dx).rem_euclid(w as i64) as usize)
                    })
                })
        })
        .collect();
    // What the cells' last pixels lose against the same light away from the seams, per
    // map (dB).
    let mut last_loss = Vec::new();
    for name in ["city", "forest", "interior", "studio"] {
        let path =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../data/hdri/{name}.exr"));
        let map = hemicam_io::images::read_linear(&path).unwrap();
        assert!(map.width.is_multiple_of(4) && w.is_multiple_of(4));
        let mut turned = map.clone();
        for y in 0..map.height {
            for x in 0..map.width {
                turned.set((x + map.width / 4) % map.width, y, map.get(x, y));
            }
        }
        let (out, truth) = stitch_and_truth(&rig, &table, &Scene::from_environment(map));
        let (out_t, truth_t) = stitch_and_truth(&rig, &table, &Scene::from_environment(turned));
        // Where a direction lies in the turned panorama (the turn's sign as the map's
        // columns run: the truths tell).
        let moved =
            |i: usize, s: i64| (i / w) * w + ((i % w) as i64 + s).rem_euclid(w as i64) as usize;
        let shift = [w as i64 / 4, -(w as i64) / 4]
            .into_iter()
            .find(|&s| {
                (0..w * h).step_by(97).all(|i| {
                    truth[3 * i..3 * i + 3] == truth_t[3 * moved(i, s)..3 * moved(i, s) + 3]
                })
            })
            .expect("the turned truth is the truth moved by a quarter turn");
        // Per class of band pixel: the squared errors at the seam and away from it.
        let mut sums = [[0.0f64; 3]; 3];
        for i in (0..w * h).filter(|&i| band[i]) {
            let j = moved(i, shift);
            if band[j] || !table.covered(j) {
                continue; // parts of the top seams, which the turn moves little
            }
            assert_eq!(truth[3 * i..3 * i + 3], truth_t[3 * j..3 * j + 3]);
            let class = if blind(i) {
                2 // a fill across a gap no camera sees
            } else if ring[i] {
                1 // a cell's last pixel
            } else {
                0
            };
            for c in 0..3 {
                sums[class][0] += (out[3 * i + c] as f64 - truth[3 * i + c] as f64).powi(2);
                sums[class][1] += (out_t[3 * j + c] as f64 - truth_t[3 * j + c] as f64).powi(2);
            }
            sums[class][2] += 3.0;
        }
        let db = |e: f64, n: f64| 10.0 * (255.0f64.powi(2) / (e / n)).log10();
        let all = |k: usize| sums.iter().map(|s| s[k]).sum::<f64>();
        let (at, off) = (db(all(0), all(2)), db(all(1), all(2)));
        let seen = |k| db(sums[0][k] + sums[1][k], sums[0][2] + sums[1][2]);
        println!(
            "{name}: ±4 px band {at:.2} dB at the seams, {off:.2} dB for the same directions away from them; seen pixels {:.2} / {:.2} dB (cells' last pixels {:.2} / {:.2}, the rest {:.2} / {:.2}), fills across gaps {:.2} / {:.2} dB",
            seen(0), seen(1),
            db(sums[1][0], sums[1][2]), db(sums[1][1], sums[1][2]),
            db(sums[0][0], sums[0][2]), db(sums[0][1], sums[0][2]),
            db(sums[2][0], sums[2][2]), db(sums[2][1], sums[2][2]),
        );
        // Past a cell's last pixel the band does as well as the same light away from
        // the seams, to within how far the comparison itself scatters: the turned
        // stitch reads those directions through another camera at another sampling
        // phase, and on the studio single rings of pixels around the side seams score
        // 8 dB better at the seams than away on one ring and 13 dB worse on another.
        // The cells' last pixels (extrapolated from the pixels inside) and the fills
        // across the gaps no camera sees are what the seams still lose (printed above;
        // docs/unmixing.md, "What it does not do yet").
        assert!(
            db(sums[0][0], sums[0][2]) >= db(sums[0][1], sums[0][2]) - 2.0,
            "{name}: the band past the last pixels loses more than 2 dB"
        );
        last_loss.push(db(sums[1][1], sums[1][2]) - db(sums[1][0], sums[1][2]));
    }
    // The last pixels take a plane fitted to the cell's pixels near them (the cell's
    // gradient carried to its edge, held within what the nearest pixels recorded):
    // they lose 5.8 / 7.0 / 0.3 / −1.1 dB on the four maps, 3.0 dB on average. Their
    // renormalised bilinear taps, which repeat the cell's last sample, lost 7.7 / 8.2 /
    // 2.5 / 1.2 dB (4.9 dB).
    let mean_loss = last_loss.iter().sum::<f64>() / last_loss.len() as f64;
    assert!(
        mean_loss <= 3.5,
        "the cells' last pixels lose {mean_loss:.2} dB on average ({last_loss:.2?})"
    );
}

#[test]
fn equirect_of_an_hdri_matches_the_truth() {
    let rig = RigSpec::prototype().build().unwrap();
    let width = Projection::native_equirect_width(&rig);
    let scene = env_scene("city");
    let ideal = equirect_psnr(&rig, &rig, &scene, width);
    let lobby_db = equirect_psnr(&rig, &rig, &lobby(), width);
    // Eq. (11) is a pure rotation: placement (§3) has moved the cameras into place, to
    // the ~0.03–0.08 mm it measures. A rig still 2 mm off opens gaps between the cells
    // that no calibration can fill (37.7 dB here).
    let actual = perturb(
        &rig,
        &Perturbation {
            rot_deg: 1.0,
            mm: 0.1,
            seed: 5,
        },
    );
    let uncalibrated = equirect_psnr(&actual, &rig, &scene, width);
    let calibrated = equirect_psnr(&actual, &actual, &scene, width);
    println!("native width {width}: WS-PSNR city {ideal:.2} dB, lobby {lobby_db:.2} dB; perturbed rig: calibrated {calibrated:.2} dB, uncalibrated {uncalibrated:.2} dB");
    assert!(ideal >= 38.0, "city: {ideal} dB");
    assert!(
        calibrated >= ideal - 2.0,
        "calibrated rig: {calibrated} dB vs {ideal} dB"
    );
    assert!(
        uncalibrated < calibrated - 3.0,
        "uncalibrated {uncalibrated} dB vs calibrated {calibrated} dB"
    );
}

#[test]
fn fast_apply_matches_the_scalar_oracle() {
    let rig = RigSpec::prototype().build().unwrap();
    let scene = env_scene("studio");
    let world = World::Scene(scene);
    let settings = RenderSettings {
        samples: 1,
        thin_lens: false,
        ..Default::default()
    };
    let frames: Vec<Image<Rgb>> = (0..7)
        .map(|k| render_camera(&rig, k, &world, &settings).image)
        .collect();
    let frames8: Vec<Vec<u8>> = frames.iter().map(|f| f.srgb8_interleaved()).collect();
    let table = RemapTable::build(&rig, &Projection::equirect(1024, 20f64.to_radians()));
    let mut fast = vec![0u8; (table.width() * table.height() * 3) as usize];
    let refs8: Vec<&[u8]> = frames8.iter().map(|f| f.as_slice()).collect();
    table.apply_into(&refs8, [0, 0, 0], &mut fast);
    // The oracle on the same 8-bit values (as floats), gains applied the same way.
    let as_f: Vec<Image<Rgb>> = frames8
        .iter()
        .zip(&frames)
        .map(|(f, img)| Image {
            width: img.width,
            height: img.height,
            data: f
                .chunks(3)
                .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
                .collect(),
        })
        .collect();
    // The oracle blends the encoded values with gain 1; the fast path then applies each
    // camera's gain as a table on the rounded value.
    let mut t1 = table.clone();
    t1.set_gains(vec![256; t1.gains().len()]);
    let oracle = t1.apply_f32_codes(&as_f.iter().collect::<Vec<_>>());
    let luts = table.gain_tables();
    let mut worst = 0i32;
    for (i, o) in oracle.data.iter().enumerate() {
        let cam = table.taps()[i].camera;
        if cam == hemicam_stitch::remap::NO_CAMERA {
            continue;
        }
        for c in 0..3 {
            let want = luts[cam as usize][o[c].round().clamp(0.0, 255.0) as usize] as i32;
            worst = worst.max((want - fast[3 * i + c] as i32).abs());
        }
    }
    assert!(worst <= 1, "fixed point differs from the oracle by {worst}");
}

/// The blocked table (positions interpolated from block corners) against the exact
/// per-pixel table: on several projections, a misplaced rig and lens distortion, every
/// pixel's source position within the documented bound, the same camera, and the
/// per-frame loop giving exactly what its own taps give.
#[test]
fn blocked_table_stays_within_its_bound_of_the_exact_table() {
    use hemicam_stitch::remap::{MAX_INTERPOLATION_ERROR, NO_CAMERA};
    use hemicam_stitch::ViewAngles;
    let ideal = RigSpec::prototype().build().unwrap();
    let distorted = common::misplaced_and_distorted(&ideal);
    let view = ViewAngles {
        yaw: 0.3,
        pitch: 0.5,
        roll: 0.1,
    };
    let projections = [
        Projection::equirect(3396, 20f64.to_radians()),
        Projection::Perspective {
            width: 640,
            height: 480,
            hfov: 100f64.to_radians(),
            view,
        },
        Projection::Fisheye {
            width: 600,
            height: 600,
            vfov: 140f64.to_radians(),
            view: ViewAngles {
                yaw: 0.0,
                pitch: std::f64::consts::FRAC_PI_2,
                roll: 0.0,
            },
        },
        Projection::Cubemap { size: 256 },
        Projection::pyramid(&ideal),
    ];
    let frames = common::noise_frames(640, 480);
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    common::report_kernels();
    for rig in [&ideal, &distorted] {
        for proj in &projections {
            let table = RemapTable::build(rig, proj);
            let blocked = table.blocked_taps();
            let pos = |t: &hemicam_stitch::remap::Tap| {
                let (i, j) = ((t.index % 640) as f64, (t.index / 640) as f64);
                let f = t.weights.map(|v| v as f64 / 256.0);
                (i + f[1] + f[3], j + f[2] + f[3])
            };
            let mut worst = 0.0f64;
            for (e, b) in table.taps().iter().zip(&blocked) {
                assert_eq!(e.camera, b.camera, "{proj:?}: camera differs");
                if e.camera == NO_CAMERA {
                    continue;
                }
                let (pe, pb) = (pos(e), pos(b));
                worst = worst.max((pe.0 - pb.0).abs()).max((pe.1 - pb.1).abs());
            }
            // Both quantise weights to 1/256 (each position rounds by up to 1/256).
            assert!(
                worst <= MAX_INTERPOLATION_ERROR + 2.0 / 256.0,
                "{proj:?}: blocked position off by {worst} px"
            );
            let (w, h) = proj.size();
            let mut fast = vec![0u8; (w * h * 3) as usize];
            table.apply_into(&refs, [7, 8, 9], &mut fast);
            let mut slow = vec![0u8; fast.len()];
            table.apply_tap_list_into(&blocked, &refs, [7, 8, 9], &mut slow);
            assert!(
                fast == slow,
                "{proj:?}: the blocked loop differs from its taps"
            );
            // Every inner loop this CPU has (what other CPUs run) gives the same bytes.
            common::assert_every_kernel_gives(&table, &refs, &slow, &format!("{proj:?}"));
            println!(
                "{:?}…: {:.1} % interpolated, worst position {worst:.4} px",
                format!("{proj:?}").chars().take(20).collect::<String>(),
                100.0 * table.interpolated_fraction()
            );
        }
    }
}

/// Eq. (15) on thin-lens renders: inside the mixing bands the panorama gets closer to
/// the truth with compensation on.
#[test]
fn mixing_compensation_recovers_the_bands() {
    use hemicam_stitch::mixing::{Compensator, MixingSettings};
    use hemicam_stitch::quality::psnr;
    let rig = RigSpec::prototype().build().unwrap();
    let scene = env_scene("city");
    let world = World::Scene(scene.clone());
    let settings = RenderSettings {
        samples: 32,
        ..Default::default()
    };
    let renders: Vec<_> = (0..7)
        .map(|k| render_camera(&rig, k, &world, &settings))
        .collect();
    let plain: Vec<Image<Rgb>> = renders.iter().map(|r| r.image.clone()).collect();
    let compensated: Vec<Image<Rgb>> = renders
        .iter()
        .map(|r| Compensator::new(&r.alpha, &MixingSettings::default()).apply_linear(&r.image))
        .collect();
    let proj = Projection::equirect(1698, 20f64.to_radians());
    let table = RemapTable::build(&rig, &proj);
    let off = table.apply_f32(&plain.iter().collect::<Vec<_>>());
    let on = table.apply_f32(&compensated.iter().collect::<Vec<_>>());
    let (w, h) = proj.size();
    let truth8 = truth_panorama_rows(&scene, w, h, 2).srgb8_interleaved();
    let (off8, on8) = (off.srgb8_interleaved(), on.srgb8_interleaved());
    // Output pixels whose main source tap has a true α inside the band.
    let alphas: Vec<&Image<f32>> = renders.iter().map(|r| &r.alpha).collect();
    let band = hemicam_stitch::quality::band_mask(&table, &alphas);
    let in_band = |i: usize| band[i];
    let n = band.iter().filter(|&&b| b).count();
    let p_off = psnr(&off8, &truth8, &in_band);
    let p_on = psnr(&on8, &truth8, &in_band);
    let all_off = psnr(&off8, &truth8, &|i| table.covered(i));
    let all_on = psnr(&on8, &truth8, &|i| table.covered(i));
    println!("mixing bands ({n} px): PSNR {p_off:.2} dB off, {p_on:.2} dB on; whole panorama {all_off:.2} / {all_on:.2} dB");
    assert!(n > 5000, "{n} band pixels");
    assert!(
        p_on >= p_off + 3.0,
        "compensation on {p_on} dB vs off {p_off} dB"
    );
}

/// The directions no camera sees (behind the flat transitions) are filled from both
/// sides of the gap: on a scene that changes steadily across it, much closer to the
/// truth than the nearest seen pixel of one side, which the tap alone would give.
#[test]
fn gaps_no_camera_sees_are_filled_from_both_sides() {
    let rig = RigSpec::prototype().build().unwrap();
    // Brightness rising steadily with elevation, and with azimuth a little.
    let (ew, eh) = (2048u32, 1024u32);
    let env = Image {
        width: ew,
        height: eh,
        data: (0..ew * eh)
            .map(|i| {
                let (x, y) = ((i % ew) as f32 / ew as f32, (i / ew) as f32 / eh as f32);
                let v = 0.05 + 0.9 * (1.0 - y) * (1.0 - y) + 0.05 * x;
                [v, 0.8 * v, 0.6 * v]
            })
            .collect(),
    };
    let scene = Scene::from_environment(env);
    let world = World::Scene(scene.clone());
    let frames: Vec<Image<Rgb>> = (0..rig.cameras.len())
        .map(|k| {
            let s = RenderSettings {
                samples: 4,
                thin_lens: false,
                ..Default::default()
            };
            render_camera(&rig, k, &world, &s).image
        })
        .collect();
    let proj = Projection::rig_equirect(&rig, Projection::native_equirect_width(&rig));
    let table = RemapTable::build(&rig, &proj);
    let (w, h) = proj.size();
    let refs: Vec<&Image<Rgb>> = frames.iter().collect();
    let out = table.apply_f32(&refs);
    let truth = truth_panorama_rows(&scene, w, h, 2);
    let (mut n, mut fill_err, mut tap_err) = (0usize, 0.0f64, 0.0f64);
    let gain = |c: u8| table.gains()[c as usize] as f32 / 256.0;
    for (i, t) in table.taps().iter().enumerate() {
        if !table.covered(i) || table.seen_camera(i) != hemicam_stitch::remap::NO_CAMERA {
            continue;
        }
        // The tap alone: the nearest seen source pixel.
        let src = &frames[t.camera as usize];
        let sw = src.width as usize;
        let b = t.index as usize;
        let tap: f32 = [b, b + 1, b + sw, b + sw + 1]
            .iter()
            .zip(&t.weights)
            .map(|(&j, &wt)| wt as f32 / hemicam_stitch::remap::WEIGHT_ONE as f32 * src.data[j][1])
            .sum::<f32>()
            * gain(t.camera);
        n += 1;
        fill_err += (out.data[i][1] - truth.data[i][1]).abs() as f64;
        tap_err += (tap - truth.data[i][1]).abs() as f64;
    }
    let (fill_err, tap_err) = (fill_err / n as f64, tap_err / n as f64);
    println!("{n} filled pixels: mean |error| {fill_err:.5} filled, {tap_err:.5} nearest");
    assert!(n > 1000, "{n} filled pixels");
    assert!(fill_err < 0.6 * tap_err, "{fill_err} vs {tap_err}");
}

/// A rig whose cameras are 1° and 1 mm off the single viewpoint, stitched with its own
/// (calibrated) geometry: the neighbour takes what the assigned camera does not see, the
/// slivers no camera sees are filled from both sides.
#[test]
fn a_rig_off_the_viewpoint_stitched_with_its_geometry() {
    let rig = RigSpec::prototype().build().unwrap();
    let width = Projection::native_equirect_width(&rig) / 2;
    // Every camera exactly 1° and 1 mm off, in directions spread over the cameras.
    let mut actual = rig.clone();
    for (k, cam) in actual.cameras.iter_mut().enumerate() {
        let a = 2.399 * k as f64; // the golden angle: directions that do not repeat
        let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(
            a.cos(),
            a.sin(),
            0.5 - (k % 2) as f64,
        ));
        let dir =
            nalgebra::Vector3::new((a + 1.0).sin(), (a + 1.0).cos(), (a * 0.7).sin()).normalize();
        let pose = &mut cam.rig_from_cam;
        pose.rotation =
            nalgebra::Rotation3::from_axis_angle(&axis, 1f64.to_radians()) * pose.rotation;
        pose.translation += dir;
    }
    let proj = Projection::rig_equirect(&actual, width);
    let blind = RemapTable::build(&actual, &proj).blind_fraction();
    assert!(blind > 0.01 && blind < 0.03, "{blind}");
    for name in ["city", "forest", "interior", "studio"] {
        let scene = env_scene(name);
        let placed = equirect_psnr(&rig, &rig, &scene, width);
        let off = equirect_psnr(&actual, &actual, &scene, width);
        println!(
            "{name}: WS-PSNR {off:.2} dB off the viewpoint ({:.2} % blind), {placed:.2} dB placed",
            100.0 * blind
        );
        assert!(off >= 35.0, "{name}: {off} dB");
    }
}
