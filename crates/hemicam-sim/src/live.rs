//! The live simulator: a moving scene rendered at video rate.
//!
//! A moving scene (objects on [`Orbit`]s, such as `builtin:lobby`'s sphere) changes only
//! where a moving object can be seen. [`LiveScene`] renders everything once without the
//! moving objects, finds the pixels whose ray could ever meet one (by the elevation band
//! its orbit sweeps, widened by the object's size and by the parallax of ray origins on
//! the mirrors), sorts them by azimuth, and for each frame re-traces only those near the
//! objects' current azimuths. A frame is bit for bit what [`crate::render_camera`]
//! records at one pinhole sample per pixel of [`Scene::at_time`] (tested below), at a
//! small fraction of the cost.

use hemicam_core::image::srgb8_from_linear;
use hemicam_core::rig::Rig;
use rayon::prelude::*;

use crate::render::PinholePixels;
use crate::scene::{Orbit, Scene, Shape};
use crate::{RenderSettings, World};

/// Azimuth buckets per turn.
const BUCKETS: usize = 360;

/// A moving object's sweep: its orbit and the radius of a sphere that bounds it.
#[derive(Clone, Copy, Debug)]
struct Sweep {
    orbit: Orbit,
    bound: f64,
}

impl Sweep {
    /// Elevation of the orbit from O and the object's angular radius, widened by
    /// `parallax` (radians).
    fn band(&self, parallax: f64) -> (f64, f64) {
        let d = self.orbit.radius_mm.hypot(self.orbit.height_mm);
        let el = self.orbit.height_mm.atan2(self.orbit.radius_mm);
        let r = if self.bound >= d {
            std::f64::consts::PI
        } else {
            (self.bound / d).asin()
        };
        (el, r + parallax)
    }
}

/// One camera's candidate pixels, by azimuth bucket.
struct Candidates {
    /// Pixel indices, bucket after bucket.
    pixels: Vec<u32>,
    /// Distance to the still scene along each candidate's ray (∞: none).
    still_t: Vec<f64>,
    /// `starts[b]..starts[b + 1]` is bucket b's slice of `pixels`.
    starts: Vec<u32>,
}

/// A moving scene ready to render frame after frame (see the module docs).
pub struct LiveScene {
    rig: Rig,
    /// Only the moving objects.
    movers: Scene,
    exposure: f32,
    sweeps: Vec<Sweep>,
    /// Largest angle (radians) between a candidate ray and the same direction from O.
    parallax: f64,
    background: Vec<Vec<u8>>,
    candidates: Vec<Candidates>,
}

impl LiveScene {
    /// Prepares `scene` for live rendering through `rig` at `exposure`: renders the
    /// still part (one pinhole sample per pixel) and finds every camera's candidate
    /// pixels.
    pub fn new(rig: &Rig, scene: &Scene, exposure: f32) -> LiveScene {
        let sweeps: Vec<Sweep> = scene
            .objects
            .iter()
            .filter_map(|o| {
                o.orbit.map(|orbit| Sweep {
                    orbit,
                    bound: match &o.shape {
                        Shape::Sphere { radius, .. } => *radius,
                        Shape::Cuboid { min, max } => 0.5 * (max - min).norm(),
                        Shape::Rect { size, .. } => 0.5 * size[0].hypot(size[1]),
                    },
                })
            })
            .collect();
        let still = Scene {
            objects: scene
                .objects
                .iter()
                .filter(|o| o.orbit.is_none())
                .cloned()
                .collect(),
            ..scene.clone()
        };
        let settings = RenderSettings {
            samples: 1,
            thin_lens: false,
            exposure,
            ..Default::default()
        };
        let still_prepared = still.prepare();
        let world = World::Scene(still.clone());
        let background: Vec<Vec<u8>> = (0..rig.cameras.len())
            .map(|k| {
                let image = crate::render_camera(rig, k, &world, &settings).image;
                crate::render::encode_camera_rgb8(&rig.cameras[k], &image)
            })
            .collect();
        // Ray origins lie on the mirrors or at the camera centres: the farthest of those
        // from O (the mirrors are convex polygons, so their corners bound them; a
        // thousandth of a millimetre covers the step off the mirror) bounds the
        // parallax against the nearest point an object can come to.
        let nearest = sweeps
            .iter()
            .map(|s| s.orbit.radius_mm.hypot(s.orbit.height_mm) - s.bound)
            .fold(f64::INFINITY, f64::min);
        let far = rig
            .cameras
            .iter()
            .map(|c| c.rig_from_cam.translation.norm())
            .chain(
                (0..rig.faces()).flat_map(|f| rig.prism.face_polygon(f).map(|p| p.coords.norm())),
            )
            .fold(0.0, f64::max)
            + 1e-3;
        let parallax = if !nearest.is_finite() {
            0.0
        } else if far >= nearest {
            std::f64::consts::PI
        } else {
            (far / nearest).asin()
        };
        let bands: Vec<(f64, f64)> = sweeps.iter().map(|s| s.band(parallax)).collect();
        let candidates = rig
            .cameras
            .iter()
            .map(|cam| {
                let px = PinholePixels::new(cam, rig, exposure);
                let (w, h) = (cam.intrinsics.width, cam.intrinsics.height);
                let rows: Vec<Vec<(u16, u32, f64)>> = (0..h)
                    .into_par_iter()
                    .map(|y| {
                        let mut row = Vec::new();
                        for x in 0..w {
                            let path = px.path(x, y);
                            if path.matte {
                                continue;
                            }
                            let d = path.dir.normalize();
                            let el = d.z.clamp(-1.0, 1.0).asin();
                            if bands.iter().any(|&(c, r)| (el - c).abs() <= r) {
                                let t = px.hit_distance(&still_prepared, &path);
                                row.push((bucket(d.y.atan2(d.x)), y * w + x, t));
                            }
                        }
                        row
                    })
                    .collect();
                let mut all: Vec<(u16, u32, f64)> = rows.into_iter().flatten().collect();
                all.sort_unstable_by_key(|c| (c.0, c.1));
                let mut starts = vec![0u32; BUCKETS + 1];
                for &(b, _, _) in &all {
                    starts[b as usize + 1] += 1;
                }
                for b in 0..BUCKETS {
                    starts[b + 1] += starts[b];
                }
                Candidates {
                    pixels: all.iter().map(|c| c.1).collect(),
                    still_t: all.iter().map(|c| c.2).collect(),
                    starts,
                }
            })
            .collect();
        drop(still_prepared);
        LiveScene {
            rig: rig.clone(),
            movers: Scene {
                objects: scene
                    .objects
                    .iter()
                    .filter(|o| o.orbit.is_some())
                    .cloned()
                    .collect(),
                ..scene.clone()
            },
            exposure,
            sweeps,
            parallax,
            background,
            candidates,
        }
    }

    /// How long until the scene repeats (s): the longest orbit period (1 s for a still
    /// scene).
    pub fn period_s(&self) -> f64 {
        self.sweeps
            .iter()
            .map(|s| s.orbit.period_s.abs())
            .fold(0.0, f64::max)
            .max(if self.sweeps.is_empty() { 1.0 } else { 0.0 })
    }

    /// Pixels that may be re-traced per frame, summed over cameras.
    pub fn candidate_pixels(&self) -> usize {
        self.candidates.iter().map(|c| c.pixels.len()).sum()
    }

    /// Renders the frame at time `t` (s) into one interleaved sRGB8 buffer per camera
    /// (each resized to the camera's image). Returns the number of pixels re-traced.
    pub fn render_into(&self, t: f64, frames: &mut [Vec<u8>]) -> usize {
        let at = self.movers.at_time(t);
        let prepared = at.prepare();
        // The azimuth buckets each moving object can be seen in now.
        let mut wanted = vec![false; BUCKETS];
        for s in &self.sweeps {
            let p = s.orbit.position(t);
            let (el, r) = s.band(self.parallax);
            // The widest azimuth span of a cone of half-angle r about elevation el.
            let half = if r >= std::f64::consts::FRAC_PI_2 || r.sin() >= el.cos() {
                std::f64::consts::PI
            } else {
                (r.sin() / el.cos()).asin()
            };
            let centre = p.y.atan2(p.x);
            let steps = (half / std::f64::consts::TAU * BUCKETS as f64).ceil() as i64 + 1;
            let b0 = bucket(centre) as i64;
            for k in -steps..=steps {
                wanted[(b0 + k).rem_euclid(BUCKETS as i64) as usize] = true;
            }
        }
        let mut traced = 0;
        for (k, ((frame, cand), cam)) in frames
            .iter_mut()
            .zip(&self.candidates)
            .zip(&self.rig.cameras)
            .enumerate()
        {
            frame.clear();
            frame.extend_from_slice(&self.background[k]);
            let px = PinholePixels::new(cam, &self.rig, self.exposure);
            let w = cam.intrinsics.width;
            // The camera's photometric model, as the renderer applies it.
            let photo = &cam.photometric;
            let ideal = photo.is_identity();
            let gains = [photo.gain(0), photo.gain(1), photo.gain(2)];
            for b in (0..BUCKETS).filter(|&b| wanted[b]) {
                let range = cand.starts[b] as usize..cand.starts[b + 1] as usize;
                traced += range.len();
                for (&i, &limit) in cand.pixels[range.clone()].iter().zip(&cand.still_t[range]) {
                    let path = px.path(i % w, i / w);
                    // Nothing moving in front of the still scene: the background stands.
                    let Some(c) = px.radiance_if_nearer(&prepared, &path, limit) else {
                        continue;
                    };
                    let o = i as usize * 3;
                    if ideal {
                        frame[o] = srgb8_from_linear(c[0]);
                        frame[o + 1] = srgb8_from_linear(c[1]);
                        frame[o + 2] = srgb8_from_linear(c[2]);
                    } else {
                        let v = hemicam_core::photometric::vignetting_at(
                            cam,
                            (i % w) as f64,
                            (i / w) as f64,
                        );
                        for ch in 0..3 {
                            let x = (c[ch] as f64 * v * gains[ch]) as f32;
                            frame[o + ch] = photo.response.encode8(x as f64);
                        }
                    }
                }
            }
        }
        traced
    }
}

/// Azimuth bucket of an angle in radians.
fn bucket(az: f64) -> u16 {
    let u = az.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU;
    ((u * BUCKETS as f64) as usize).min(BUCKETS - 1) as u16
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::RigSpec;

    #[test]
    fn live_frames_equal_full_pinhole_renders() {
        let rig = RigSpec::prototype().build().unwrap();
        let scene = crate::scene::lobby();
        let live = LiveScene::new(&rig, &scene, 1.0);
        let settings = RenderSettings {
            samples: 1,
            thin_lens: false,
            ..Default::default()
        };
        let mut frames = vec![Vec::new(); rig.cameras.len()];
        let mut moved = 0usize;
        for &t in &[0.0, 1.3, 2.9] {
            let traced = live.render_into(t, &mut frames);
            // Only a small part of the image is re-traced per frame.
            let total: usize = rig
                .cameras
                .iter()
                .map(|c| (c.intrinsics.width * c.intrinsics.height) as usize)
                .sum();
            assert!(traced > 0 && traced < total / 5, "{traced} of {total}");
            let world = World::Scene(scene.at_time(t));
            for (k, frame) in frames.iter().enumerate() {
                let full = crate::render_camera(&rig, k, &world, &settings)
                    .image
                    .srgb8_interleaved();
                let diff = full.iter().zip(frame).filter(|(a, b)| a != b).count();
                assert_eq!(diff, 0, "camera {k} at t = {t}: {diff} bytes differ");
                moved += full
                    .iter()
                    .zip(&live.background[k])
                    .filter(|(a, b)| a != b)
                    .count();
            }
        }
        // The sphere is actually seen (the test would pass trivially without it).
        assert!(moved > 10_000, "{moved}");
    }
}
