//! `builtin:checkerboard`: a planar checkerboard at known poses in front of one bare
//! camera (no prism), for intrinsic calibration with ground truth.

use hemicam_core::camera::Intrinsics;
use hemicam_core::Pose;
use nalgebra::{Point3, Rotation3, Vector3};

use crate::rng::Rng;
use crate::scene::{Object, Pattern, Scene, Shape, Texture};

pub use hemicam_core::board::Board;

/// Rendering a [`Board`]: the scene it makes and poses to put it in.
pub trait BoardScene {
    /// The board as a scene seen by a camera at the origin, `cam_from_board` placing it.
    fn scene(&self, cam_from_board: &Pose) -> Scene;
    /// `count` random poses that keep every inner corner at least 30 px inside the image
    /// of `k`, tilted up to 40° and turned up to 20° about the board's normal.
    fn random_poses(&self, k: &Intrinsics, count: usize, seed: u64) -> Vec<Pose>;
}

impl BoardScene for Board {
    fn scene(&self, cam_from_board: &Pose) -> Scene {
        let s = self.square_mm;
        let margin = s;
        let (w, h) = (
            (self.cols + 1) as f64 * s + 2.0 * margin,
            (self.rows + 1) as f64 * s + 2.0 * margin,
        );
        let corner = Point3::new(-s - margin, -s - margin, 0.0);
        let white = [0.9f32; 3];
        let black = [0.03f32; 3];
        let texture = Texture {
            base: Pattern::Solid(white),
            overlays: vec![crate::scene::Overlay::Panel {
                u0: margin,
                v0: margin,
                u1: w - margin,
                v1: h - margin,
                pattern: Pattern::Checker {
                    size: s,
                    a: black,
                    b: white,
                },
            }],
        };
        Scene {
            objects: vec![Object {
                name: "checkerboard".into(),
                shape: Shape::Rect {
                    origin: cam_from_board.transform_point(&corner),
                    u: cam_from_board.transform_vector(&Vector3::x()),
                    v: cam_from_board.transform_vector(&Vector3::y()),
                    size: [w, h],
                },
                texture,
                orbit: None,
            }],
            environment: None,
            background: [0.25, 0.25, 0.27],
        }
    }

    fn random_poses(&self, k: &Intrinsics, count: usize, seed: u64) -> Vec<Pose> {
        let s = self.square_mm;
        let (bw, bh) = ((self.cols - 1) as f64 * s, (self.rows - 1) as f64 * s);
        let centre = Vector3::new(0.5 * bw, 0.5 * bh, 0.0);
        let mut poses = Vec::with_capacity(count);
        let mut attempt = 0u64;
        while poses.len() < count && attempt < 100_000 {
            attempt += 1;
            let mut rng = Rng::new(seed, 0x0062_6f61_7264, attempt);
            let rot = Rotation3::from_euler_angles(
                rng.range(-40.0, 40.0f64).to_radians(),
                rng.range(-40.0, 40.0f64).to_radians(),
                rng.range(-20.0, 20.0f64).to_radians(),
            );
            // Distance for the board to fill 45–80 % of the image width.
            let fill = rng.range(0.45, 0.8);
            let dist =
                k.fx * bw.max(bh * k.width as f64 / k.height as f64) / (fill * k.width as f64);
            let lateral = Vector3::new(
                rng.range(-0.25, 0.25) * dist,
                rng.range(-0.2, 0.2) * dist,
                dist,
            );
            let pose = Pose {
                rotation: rot,
                translation: lateral - rot * centre,
            };
            let inside = self.object_points().iter().all(|p| {
                let pc = pose.transform_point(p);
                k.project(&pc.coords).is_some_and(|px| {
                    px.x > 30.0
                        && px.y > 30.0
                        && px.x < k.width as f64 - 31.0
                        && px.y < k.height as f64 - 31.0
                })
            });
            // The camera must see the board's front (its z axis points away).
            let facing = (pose.rotation * Vector3::z()).dot(&pose.translation) > 0.0;
            if inside && facing {
                poses.push(pose);
            }
        }
        poses
    }
}
