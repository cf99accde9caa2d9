//! Intrinsics from simulated checkerboard renders, against the intrinsics rendered.

use hemicam_calib::corners::find_chessboard;
use hemicam_calib::intrinsics::{calibrate, Board};
use hemicam_core::{Distortion, Pose, RigSpec};
use hemicam_sim::board::BoardScene;
use hemicam_sim::render::render_bare;
use hemicam_sim::{Noise, RenderSettings};

#[test]
fn simulated_boards_give_back_the_true_intrinsics() {
    let rig = RigSpec::prototype().build().unwrap();
    let mut k = rig.cameras[1].intrinsics;
    k.cx += 3.2;
    k.cy -= 2.1;
    k.fy *= 1.004;
    k.dist = Distortion {
        k1: -0.12,
        k2: 0.05,
        p1: 0.0008,
        p2: -0.0005,
        k3: 0.0,
    };
    let board = Board {
        cols: 9,
        rows: 6,
        square_mm: 25.0,
    };
    let poses = board.random_poses(&k, 20, 5);
    assert_eq!(poses.len(), 20);
    let settings = RenderSettings {
        samples: 16,
        noise: Some(Noise::default()),
        ..Default::default()
    };
    let views: Vec<_> = poses
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            let img = render_bare(
                &k,
                Pose::identity(),
                &board.scene(pose),
                &RenderSettings {
                    seed: i as u64,
                    ..settings.clone()
                },
            );
            let gray = img.gray8();
            let found = find_chessboard(&gray, 9, 6).unwrap_or_else(|e| panic!("view {i}: {e}"));
            // Against the true projections (up to the board's 180° symmetry).
            let truth: Vec<_> = board
                .object_points()
                .iter()
                .map(|p| k.project(&pose.transform_point(p).coords).unwrap())
                .collect();
            let fwd: f64 = found
                .iter()
                .zip(&truth)
                .map(|(a, b)| (a - b).norm())
                .sum::<f64>();
            let rev: f64 = found
                .iter()
                .rev()
                .zip(&truth)
                .map(|(a, b)| (a - b).norm())
                .sum::<f64>();
            let pairs: Vec<_> = if fwd < rev {
                found.iter().zip(truth.iter()).collect()
            } else {
                found.iter().rev().zip(truth.iter()).collect()
            };
            let n = pairs.len() as f64;
            let (dx, dy) = pairs.iter().fold((0.0, 0.0), |a, (f, t)| {
                (a.0 + (f.x - t.x) / n, a.1 + (f.y - t.y) / n)
            });
            let rms = (pairs
                .iter()
                .map(|(f, t)| (*f - *t).norm_squared())
                .sum::<f64>()
                / n)
                .sqrt();
            println!("view {i}: mean offset ({dx:.3}, {dy:.3}) px, rms {rms:.3} px");
            found
        })
        .collect();
    let cal = calibrate(
        640,
        480,
        &Board {
            cols: 9,
            rows: 6,
            square_mm: 25.0,
        },
        &views,
    )
    .unwrap();
    let got = cal.intrinsics;
    println!(
        "rms {:.4}: fx {:.3}/{:.3} fy {:.3}/{:.3} cx {:.3}/{:.3} cy {:.3}/{:.3} dist {:?}",
        cal.rms_px,
        got.fx,
        k.fx,
        got.fy,
        k.fy,
        got.cx,
        k.cx,
        got.cy,
        k.cy,
        got.dist.to_array()
    );
    assert_eq!(cal.views_used.len(), 20);
    for (name, g, t) in [
        ("fx", got.fx, k.fx),
        ("fy", got.fy, k.fy),
        ("cx", got.cx, k.cx),
        ("cy", got.cy, k.cy),
    ] {
        assert!((g / t - 1.0).abs() < 0.002, "{name}: {g} vs true {t}");
    }
    assert!((got.dist.k1 - k.dist.k1).abs() < 0.01, "k1 {}", got.dist.k1);
}
