//! The `unmix` method against the simulator's truth, with α and β calibrated from
//! simulated controlled illumination (noisy, 8-bit), f/2 renders, the prototype rig.
//!
//! R = (PSNR_method − PSNR_off) / (PSNR_pinhole − PSNR_off) in the mixing bands: the
//! share of the loss to mixing a method wins back. Run with `--nocapture` for the table.

use std::path::PathBuf;

use hemicam_calib::mixing::estimate_alpha;
use hemicam_core::image::{linear_from_srgb, srgb8_from_linear, Image, Rgb};
use hemicam_core::{Rig, RigSpec};
use hemicam_sim::scene::{Illumination, Scene};
use hemicam_sim::{render_camera, truth_panorama_rows, Noise, RenderSettings, World};
use hemicam_stitch::mixing::{Compensator, MixingSettings};
use hemicam_stitch::quality::AgainstTruth;
use hemicam_stitch::unmix::{CameraMaps, UnmixSettings, Unmixer};
use hemicam_stitch::{Projection, RemapTable};

fn env_scene(name: &str) -> Scene {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../data/hdri/{name}.exr"));
    Scene::from_environment(hemicam_io::images::read_linear(&path).unwrap())
}

fn quantised(img: &Image<Rgb>) -> Image<Rgb> {
    img.map(|c| c.map(|v| linear_from_srgb(srgb8_from_linear(v) as f32 / 255.0)))
}

/// Every camera's α and β maps, from noisy 8-bit illumination frames.
type Maps = Vec<(Image<f32>, Option<Image<f32>>)>;

fn calibrated_maps(rig: &Rig) -> Maps {
    (0..rig.cameras.len())
        .map(|k| {
            let s = RenderSettings {
                samples: 16,
                noise: Some(Noise::default()),
                seed: 300 + k as u64,
                ..Default::default()
            };
            let frame = |ill, seed| {
                let s = RenderSettings { seed, ..s.clone() };
                quantised(&render_camera(rig, k, &World::Calibration(ill), &s).image)
            };
            let m = estimate_alpha(
                &frame(Illumination::AlphaMirror { level: 1.0 }, 300 + k as u64),
                Some(&frame(
                    Illumination::AlphaDirect { level: 1.0 },
                    400 + k as u64,
                )),
                None,
            )
            .unwrap();
            (m.alpha, m.direct)
        })
        .collect()
}

/// Band PSNR (dB) of each method and the whole panorama's WS-PSNR.
#[derive(Debug)]
struct Scores {
    pinhole: f64,
    off: f64,
    paper: f64,
    unmix: f64,
    unmix_true_alpha: f64,
    ws_off: f64,
    ws_paper: f64,
    ws_unmix: f64,
    /// Share of the band pixels that `unmix` leaves more than [`WORSE_CODES`] further
    /// from the truth than no compensation does (in any channel).
    worse: f64,
    /// The same with the simulator's true α.
    worse_true_alpha: f64,
    /// The share left worse than no compensation by more than the pinhole stitch's own
    /// error at the pixel too (the resampling of the scene's detail, which no
    /// compensation can undo) plus [`WORSE_CODES`].
    worse_beyond_pinhole: f64,
}

/// What counts as worse than no compensation: further from the truth by more than this
/// margin (codes) for the f/2 renders' own sampling noise (16 samples per pixel).
const WORSE_CODES: i32 = 6;

impl Scores {
    fn r(&self, method: f64) -> f64 {
        (method - self.off) / (self.pinhole - self.off)
    }

    fn print(&self, name: &str) {
        println!(
            "{name:<9} bands: pinhole {:.2}, off {:.2}, eq. 15 {:.2} (R {:+.2}), unmix {:.2} (R {:+.2}; true α {:.2}) dB; WS-PSNR off {:.2}, eq. 15 {:.2}, unmix {:.2} dB; {:.2} % of the band worse than off ({:.2} % with the true α; {:.2} % by more than the pinhole stitch's own error)",
            self.pinhole, self.off, self.paper, self.r(self.paper), self.unmix, self.r(self.unmix),
            self.unmix_true_alpha, self.ws_off, self.ws_paper, self.ws_unmix, 100.0 * self.worse, 100.0 * self.worse_true_alpha,
            100.0 * self.worse_beyond_pinhole
        );
    }
}

fn score(rig: &Rig, scene: &Scene, maps: &Maps, settings: &UnmixSettings) -> Scores {
    let world = World::Scene(scene.clone());
    let n = rig.cameras.len();
    let render = |k: usize, thin_lens: bool| {
        render_camera(
            rig,
            k,
            &world,
            &RenderSettings {
                samples: 16,
                thin_lens,
                seed: 40 + k as u64,
                ..Default::default()
            },
        )
    };
    let renders: Vec<_> = (0..n).map(|k| render(k, true)).collect();
    let pinhole: Vec<Vec<u8>> = (0..n)
        .map(|k| render(k, false).image.srgb8_interleaved())
        .collect();
    let frames: Vec<Vec<u8>> = renders
        .iter()
        .map(|r| r.image.srgb8_interleaved())
        .collect();
    let proj = Projection::rig_equirect(rig, Projection::native_equirect_width(rig) / 2);
    let table = RemapTable::build(rig, &proj);
    let (w, h) = proj.size();
    let used = table.source_usage();
    let stitch = |frames: &[Vec<u8>]| {
        let mut o = vec![0u8; (w * h * 3) as usize];
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        table.apply_into(&refs, [0, 0, 0], &mut o);
        o
    };
    let paper: Vec<Vec<u8>> = frames
        .iter()
        .zip(maps)
        .zip(&used)
        .map(|((f, (a, _)), u)| {
            let mut f = f.clone();
            Compensator::for_pixels(a, &MixingSettings::default(), u)
                .apply_rgb8(&mut f, &mut Default::default());
            f
        })
        .collect();
    let unmix_with = |alphas: &[&Image<f32>]| {
        let cm: Vec<CameraMaps> = alphas
            .iter()
            .zip(maps)
            .map(|(a, (_, d))| CameraMaps {
                alpha: a,
                direct: d.as_ref(),
            })
            .collect();
        let u = Unmixer::new(rig, &cm, Some(&used), settings);
        let mut f = frames.clone();
        u.apply_rgb8(&mut f, &mut Default::default());
        f
    };
    let calibrated: Vec<&Image<f32>> = maps.iter().map(|(a, _)| a).collect();
    let true_alpha: Vec<&Image<f32>> = renders.iter().map(|r| &r.alpha).collect();
    let truth = truth_panorama_rows(scene, w, h, 2).srgb8_interleaved();
    // The bands: output pixels whose source pixel has a true α inside (0.02, 0.98).
    let score = AgainstTruth::new(&table, &proj, &truth, &true_alpha, 4);
    let (off, paper, unmix, unmix_t, pin) = (
        stitch(&frames),
        stitch(&paper),
        stitch(&unmix_with(&calibrated)),
        stitch(&unmix_with(&true_alpha)),
        stitch(&pinhole),
    );
    let band = score.band_mask();
    let worse_than = |method: &[u8], beyond_pinhole: bool| {
        let n = score.band_pixels().max(1);
        let worse = (0..band.len())
            .filter(|&i| band[i])
            .filter(|&i| {
                (0..3).any(|c| {
                    let j = 3 * i + c;
                    let t = truth[j] as i32;
                    let floor = if beyond_pinhole {
                        (pin[j] as i32 - t).abs()
                    } else {
                        0
                    };
                    (method[j] as i32 - t).abs() > (off[j] as i32 - t).abs() + floor + WORSE_CODES
                })
            })
            .count();
        worse as f64 / n as f64
    };
    Scores {
        pinhole: score.band(&pin),
        off: score.band(&off),
        paper: score.band(&paper),
        unmix: score.band(&unmix),
        unmix_true_alpha: score.band(&unmix_t),
        ws_off: score.ws(&off),
        ws_paper: score.ws(&paper),
        ws_unmix: score.ws(&unmix),
        worse: worse_than(&unmix, false),
        worse_true_alpha: worse_than(&unmix_t, false),
        worse_beyond_pinhole: worse_than(&unmix, true),
    }
}

fn scene(name: &str) -> Scene {
    if name == "lobby" {
        hemicam_sim::scene::lobby()
    } else {
        env_scene(name)
    }
}

/// The bar on every scene: the whole panorama at least as good as with no
/// compensation and as with eq. (15), and the bands better than with neither.
#[test]
fn unmix_beats_off_and_eq15_on_the_lobby_and_every_hdri() {
    let rig = RigSpec::prototype().build().unwrap();
    let maps = calibrated_maps(&rig);
    for name in ["lobby", "city", "forest", "interior", "studio"] {
        let settings = UnmixSettings {
            // The lobby is a room a couple of metres across; the maps are far.
            depth_mm: if name == "lobby" {
                2000.0
            } else {
                f64::INFINITY
            },
            ..Default::default()
        };
        let s = score(&rig, &scene(name), &maps, &settings);
        s.print(name);
        assert!(
            s.ws_unmix >= s.ws_off && s.ws_unmix >= s.ws_paper,
            "{name}: {s:?}"
        );
        assert!(s.unmix > s.off + 1.0 && s.unmix > s.paper, "{name}: {s:?}");
    }
}

/// Sharp edges crossing every seam, where eq. (15)'s window assumption fails: a
/// checker of dark and bright across elevation 40° and every 20° of azimuth.
#[test]
fn sharp_edges_crossing_the_seams_stay_sharp() {
    let (w, h) = (1440u32, 720u32);
    let env = Image {
        width: w,
        height: h,
        data: (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let elevation = 90.0 - 180.0 * (y as f64 + 0.5) / h as f64;
                let azimuth = 360.0 * (x as f64 + 0.5) / w as f64;
                let bright = (elevation > 40.0) ^ ((azimuth / 20.0) as u32).is_multiple_of(2);
                if bright {
                    [0.7, 0.65, 0.6]
                } else {
                    [0.04, 0.05, 0.06]
                }
            })
            .collect(),
    };
    let rig = RigSpec::prototype().build().unwrap();
    let maps = calibrated_maps(&rig);
    let s = score(
        &rig,
        &Scene::from_environment(env),
        &maps,
        &UnmixSettings::default(),
    );
    s.print("checker");
    assert!(s.unmix >= s.off + 6.0, "{s:?}");
    assert!(s.unmix >= s.paper + 3.0, "{s:?}");
    assert!(s.ws_unmix >= s.ws_paper, "{s:?}");
}

/// α maps 0.03 off at random (a worse calibration than `calibrate rig` gives): the
/// unmixing still wins over doing nothing.
#[test]
fn a_noisy_alpha_map_does_not_undo_the_gain() {
    let rig = RigSpec::prototype().build().unwrap();
    let mut maps = calibrated_maps(&rig);
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    for (alpha, _) in &mut maps {
        for a in &mut alpha.data {
            if *a > 0.0 && *a < 1.0 {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (state >> 40) as f32 / (1u64 << 24) as f32;
                *a = (*a + 0.06 * (u - 0.5)).clamp(0.0, 1.0);
            }
        }
    }
    let s = score(
        &rig,
        &env_scene("interior"),
        &maps,
        &UnmixSettings::default(),
    );
    s.print("noisy α");
    assert!(s.unmix > s.off + 1.0, "{s:?}");
    assert!(s.ws_unmix >= s.ws_off, "{s:?}");
}
