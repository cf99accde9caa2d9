//! α maps from simulated controlled illumination, against the simulator's true α.

use hemicam_calib::mixing::estimate_alpha;
use hemicam_core::image::Image;
use hemicam_core::RigSpec;
use hemicam_sim::scene::Illumination;
use hemicam_sim::{render_camera, Noise, RenderSettings, World};

/// Round-trip through 8-bit sRGB, as PNG frames would be.
fn quantised(img: &Image<[f32; 3]>) -> Image<[f32; 3]> {
    use hemicam_core::image::{linear_from_srgb, srgb8_from_linear};
    img.map(|c| c.map(|v| linear_from_srgb(srgb8_from_linear(v) as f32 / 255.0)))
}

#[test]
fn alpha_maps_match_the_true_alpha_in_the_bands() {
    let rig = RigSpec::prototype().build().unwrap();
    for index in [0, 1, 4] {
        let settings = RenderSettings {
            samples: 64,
            noise: Some(Noise::default()),
            seed: 21,
            ..Default::default()
        };
        let lit = render_camera(
            &rig,
            index,
            &World::Calibration(Illumination::AlphaMirror { level: 0.9 }),
            &settings,
        );
        let direct = render_camera(
            &rig,
            index,
            &World::Calibration(Illumination::AlphaDirect { level: 0.9 }),
            &RenderSettings {
                seed: 22,
                ..settings.clone()
            },
        );
        let est = estimate_alpha(
            &quantised(&lit.image),
            Some(&quantised(&direct.image)),
            None,
        )
        .unwrap();
        let truth = &lit.alpha;
        let (mut n, mut err) = (0usize, 0.0f64);
        for (e, t) in est.alpha.data.iter().zip(&truth.data) {
            if *t > 0.02 && *t < 0.98 {
                n += 1;
                err += (e - t).abs() as f64;
            }
        }
        let mae = err / n as f64;
        println!("cam{index}: {n} band pixels, mean |α − α_true| = {mae:.4}");
        assert!(n > 2000, "cam{index}: only {n} band pixels");
        assert!(mae <= 0.02, "cam{index}: MAE {mae}");
    }
}
