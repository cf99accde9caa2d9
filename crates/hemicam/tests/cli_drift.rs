//! `hemicam calibrate drift` on frames of a rig whose cameras turned after calibration,
//! against the rig the simulator rendered.

use std::path::Path;

mod common;
use common::{fails, hemicam, ok};

fn rig_of(path: &Path) -> hemicam_core::Rig {
    hemicam_core::rig_file::rig_from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn recovers_turned_cameras_from_a_frame_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "ideal.toml"], d));
    // Sharp lenses (the drift needs sharp mirror edges), sensor noise, three frames.
    ok(&hemicam(
        &[
            "simulate",
            "--rig",
            "ideal.toml",
            "--scene",
            "builtin:lobby",
            "--perturb-rot-deg",
            "0.4",
            "--seed",
            "5",
            "--pinhole",
            "--samples",
            "4",
            "--noise",
            "--frames",
            "3",
            "--no-truth",
            "--out",
            "seq",
        ],
        d,
    ));
    let out = ok(&hemicam(
        &[
            "calibrate",
            "drift",
            "--rig",
            "ideal.toml",
            "--video",
            "seq",
            "--out",
            "drifted.toml",
            "--json",
        ],
        d,
    ));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let (est, actual, ideal) = (
        rig_of(&d.join("drifted.toml")),
        rig_of(&d.join("seq/rig-actual.toml")),
        rig_of(&d.join("ideal.toml")),
    );
    for (k, ((e, t), i)) in est
        .cameras
        .iter()
        .zip(&actual.cameras)
        .zip(&ideal.cameras)
        .enumerate()
    {
        let err = (t.rig_from_cam.rotation.inverse() * e.rig_from_cam.rotation)
            .angle()
            .to_degrees();
        let turned = (t.rig_from_cam.rotation.inverse() * i.rig_from_cam.rotation)
            .angle()
            .to_degrees();
        println!("cam{k}: turned {turned:.3}°, recovered within {err:.4}°");
        assert!(err <= 0.05, "cam{k}: {err:.4}° from the truth");
        assert_eq!(v["cameras"][k]["frames_used"], 3);
        // Positions stay as calibrated.
        assert_eq!(e.rig_from_cam.translation, i.rig_from_cam.translation);
    }
    assert!(
        v["seam_residual_after"].as_f64().unwrap() < v["seam_residual_before"].as_f64().unwrap()
    );
    // A plain scene shows no side camera's edge and no tear: refused, naming the
    // camera.
    ok(&hemicam(
        &[
            "simulate",
            "--rig",
            "ideal.toml",
            "--scene",
            "builtin:uniform",
            "--pinhole",
            "--samples",
            "1",
            "--frames",
            "1",
            "--no-truth",
            "--out",
            "plain",
        ],
        d,
    ));
    fails(
        &hemicam(
            &[
                "calibrate",
                "drift",
                "--rig",
                "ideal.toml",
                "--video",
                "plain",
                "--out",
                "x.toml",
            ],
            d,
        ),
        &[
            "cam1",
            "too little structure across its seams",
            "no sharp mirror edges",
        ],
    );
    assert!(!d.join("x.toml").exists());
}
