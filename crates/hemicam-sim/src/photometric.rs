//! Cameras that disagree in brightness and colour, as seven real ones do: a seeded random
//! photometric model per camera (exposure, white balance, vignetting, response), and
//! auto-exposure that changes a camera's exposure from frame to frame. The models are
//! recorded in the rendered rig (`rig-actual.toml`), so calibration can be tested
//! against them.

use hemicam_core::photometric::{Photometric, Response, Vignetting};
use hemicam_core::rig::Rig;

use crate::rng::Rng;

/// Bounds of a photometric jitter.
#[derive(Clone, Debug, PartialEq)]
pub struct Jitter {
    /// Exposure uniform in [1 − e, 1 + e].
    pub exposure: f64,
    /// Each white-balance gain uniform in [1 − w, 1 + w].
    pub white_balance: f64,
    /// Natural cos⁴ fall-off plus a random radial polynomial (v₁ in [−0.3, 0], v₂ in
    /// [0, 0.1]).
    pub vignetting: bool,
    /// Every camera's response; `None`: per camera, sRGB or a gamma in [1.8, 2.6] at
    /// random.
    pub response: Option<Response>,
    /// Seed.
    pub seed: u64,
}

impl Default for Jitter {
    /// Exposure ±20 %, white balance ±10 %, vignetting on, random sRGB or gamma.
    fn default() -> Self {
        Jitter {
            exposure: 0.2,
            white_balance: 0.1,
            vignetting: true,
            response: None,
            seed: 0,
        }
    }
}

/// One camera's random model.
pub fn jittered_model(j: &Jitter, camera: usize) -> Photometric {
    let mut rng = Rng::new(j.seed, 0x0070_686f_746f, camera as u64);
    let exposure = rng.range(1.0 - j.exposure, 1.0 + j.exposure);
    let white_balance = [0; 3].map(|_| rng.range(1.0 - j.white_balance, 1.0 + j.white_balance));
    let (v1, v2) = (rng.range(-0.3, 0.0), rng.range(0.0, 0.1));
    let pick = rng.uniform();
    let gamma = rng.range(1.8, 2.6);
    let response = match &j.response {
        Some(r) => r.clone(),
        None if pick < 0.5 => Response::Srgb,
        None => Response::Gamma(gamma),
    };
    Photometric {
        response,
        exposure,
        white_balance,
        vignetting: if j.vignetting {
            Vignetting {
                cos4: true,
                poly: [v1, v2, 0.0],
            }
        } else {
            Vignetting::NONE
        },
    }
}

/// The rig with every camera given a random photometric model.
pub fn jitter(rig: &Rig, j: &Jitter) -> Rig {
    let mut out = rig.clone();
    for (i, cam) in out.cameras.iter_mut().enumerate() {
        cam.photometric = jittered_model(j, i);
    }
    out
}

/// Auto-exposure: each camera's exposure follows its own slow sine, as independent
/// exposure loops chasing their own cells' brightness would.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoExposure {
    /// Relative amplitude (0.2: ±20 %).
    pub amplitude: f64,
    /// Frames of one period.
    pub period_frames: f64,
    /// Seed of the cameras' phases.
    pub seed: u64,
}

impl AutoExposure {
    /// The factor on camera `camera`'s exposure at frame `frame`.
    pub fn factor(&self, camera: usize, frame: u64) -> f64 {
        let mut rng = Rng::new(self.seed, 0x0061_7574_6f65, camera as u64);
        let phase = rng.range(0.0, std::f64::consts::TAU);
        1.0 + self.amplitude
            * (std::f64::consts::TAU * frame as f64 / self.period_frames + phase).sin()
    }

    /// Frame `frame` of a still scene as the rig records it under auto-exposure, from
    /// each camera's linear render at the base exposure (exposure is a linear gain
    /// before the response, so that is the render scaled, then encoded): interleaved
    /// RGB8 per camera.
    pub fn record(
        &self,
        rig: &Rig,
        linear: &[hemicam_core::image::Image<hemicam_core::image::Rgb>],
        frame: u64,
    ) -> Vec<Vec<u8>> {
        linear
            .iter()
            .enumerate()
            .map(|(k, img)| {
                let f = self.factor(k, frame) as f32;
                let scaled = img.map(|c| [c[0] * f, c[1] * f, c[2] * f]);
                crate::render::encode_camera_rgb8(&rig.cameras[k], &scaled)
            })
            .collect()
    }

    /// How far tracked gains (per camera and channel) are from the truth at frame
    /// `frame`: the largest relative error against each camera's factor divided by the
    /// cameras' geometric mean (seams fix the ratios only, so that is what they can
    /// recover).
    pub fn tracking_error(&self, gains: &[[f64; 3]], frame: u64) -> f64 {
        let factors: Vec<f64> = (0..gains.len()).map(|k| self.factor(k, frame)).collect();
        let mean = (factors.iter().map(|f| f.ln()).sum::<f64>() / factors.len() as f64).exp();
        gains
            .iter()
            .zip(&factors)
            .flat_map(|(g, f)| g.iter().map(move |gc| (gc / (f / mean) - 1.0).abs()))
            .fold(0.0, f64::max)
    }

    /// The rig as it records frame `frame`: every camera's exposure times its factor.
    pub fn at_frame(&self, rig: &Rig, frame: u64) -> Rig {
        let mut out = rig.clone();
        for (i, cam) in out.cameras.iter_mut().enumerate() {
            cam.photometric.exposure *= self.factor(i, frame);
        }
        out
    }
}

/// The exposure that puts the 99th percentile of a scene's brightest channel (over the
/// sphere seen from O) at `level` of full scale, as a camera's auto-exposure would:
/// `level` 0.6 leaves the headroom a camera with +20 % exposure and +10 % white balance
/// needs (what it clips, no calibration brings back).
pub fn auto_exposure(scene: &crate::Scene, level: f64) -> f32 {
    let truth = crate::truth_panorama(scene, 256, 1);
    let mut v: Vec<f32> = truth
        .data
        .iter()
        .map(|c| c[0].max(c[1]).max(c[2]))
        .collect();
    v.sort_by(|a, b| a.total_cmp(b));
    let p99 = v[v.len() * 99 / 100].max(1e-6) as f64;
    (level / p99).clamp(1.0 / 64.0, 64.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::RigSpec;

    #[test]
    fn jitter_stays_in_bounds_and_depends_on_the_seed() {
        let rig = RigSpec::prototype().build().unwrap();
        let a = jitter(&rig, &Jitter::default());
        let b = jitter(
            &rig,
            &Jitter {
                seed: 1,
                ..Jitter::default()
            },
        );
        assert_ne!(a, b);
        for cam in &a.cameras {
            let p = &cam.photometric;
            p.check(1.0).unwrap();
            assert!((0.8..=1.2).contains(&p.exposure));
            assert!(p.white_balance.iter().all(|g| (0.9..=1.1).contains(g)));
            assert!(p.vignetting.cos4);
        }
        a.validate().unwrap();
    }

    #[test]
    fn auto_exposure_swings_by_its_amplitude() {
        let ae = AutoExposure {
            amplitude: 0.2,
            period_frames: 60.0,
            seed: 3,
        };
        let f: Vec<f64> = (0..60).map(|t| ae.factor(2, t)).collect();
        let (lo, hi) = f
            .iter()
            .fold((9.0f64, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(lo >= 0.8 - 1e-12 && hi <= 1.2 + 1e-12);
        assert!(hi - lo > 0.35, "{lo}…{hi}");
        assert_ne!(ae.factor(1, 0), ae.factor(2, 0));
    }
}
