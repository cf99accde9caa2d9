//! `hemicam calibrate drift` on frames of a rig whose cameras turned after calibration,
//! against the rig the simulator rendered.

use std::path::Path;

mod common;
use common::{fails, hemicam, http, ok, serve};

fn rig_of(path: &Path) -> hemicam_core::Rig {
    hemicam_core::rig_file::rig_from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// An ideal rig in `d`, and `frames` frames of the lobby through it with every camera
/// turned by up to `rot_deg` (sharp lenses, sensor noise) in `d/seq`.
fn turned_sequence(d: &Path, rot_deg: &str, seed: &str, frames: &str) {
    ok(&hemicam(&["rig", "--out", "ideal.toml"], d));
    ok(&hemicam(
        &[
            "simulate",
            "--rig",
            "ideal.toml",
            "--scene",
            "builtin:lobby",
            "--perturb-rot-deg",
            rot_deg,
            "--seed",
            seed,
            "--pinhole",
            "--samples",
            "4",
            "--noise",
            "--frames",
            frames,
            "--no-truth",
            "--out",
            "seq",
        ],
        d,
    ));
}

#[test]
fn recovers_turned_cameras_from_a_frame_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Sharp lenses (the drift needs sharp mirror edges), sensor noise, three frames.
    turned_sequence(d, "0.4", "5", "3");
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
    // The same frames as a video: the estimate runs beside the stitch and is reported.
    let out = hemicam(
        &[
            "stitch",
            "--rig",
            "ideal.toml",
            "--video",
            "seq",
            "--track-drift",
            "--drift-every",
            "1",
            "--drift-frames",
            "3",
            "--out",
            "pano",
        ],
        d,
    );
    let text = ok(&out) + &String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("drift: 1 estimate(s)"), "{text}");
    assert!(text.contains("cam3: turned by"), "{text}");
}

#[test]
fn serve_tracks_drift_in_the_background_and_swaps_the_rig_in() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    turned_sequence(d, "0.3", "8", "2");
    // The frames loop; an estimate every two frames kept, one kept per frame.
    let server = serve(
        &[
            "--rig",
            "ideal.toml",
            "--source",
            "seq",
            "--stream-codec",
            "off",
            "--track-drift",
            "--drift-every",
            "1",
            "--drift-frames",
            "2",
        ],
        d,
    );
    let (actual, ideal) = (
        rig_of(&d.join("seq/rig-actual.toml")),
        rig_of(&d.join("ideal.toml")),
    );
    let start = std::time::Instant::now();
    let stats = loop {
        let (_, _, body) = http(server.addr, "GET", "/api/stats", None);
        let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
        if v["drift"]["updates"].as_u64().unwrap_or(0) >= 1 {
            break v;
        }
        assert!(
            start.elapsed().as_secs() < 120,
            "no drift update in 120 s: {v}"
        );
        std::thread::sleep(std::time::Duration::from_millis(250));
    };
    let last = &stats["drift"]["last"];
    for (k, (t, i)) in actual.cameras.iter().zip(&ideal.cameras).enumerate() {
        let turned = (i.rig_from_cam.rotation.inverse() * t.rig_from_cam.rotation)
            .angle()
            .to_degrees();
        let found = last["cameras"][k]["angle_deg"].as_f64().unwrap();
        assert!(
            (found - turned).abs() <= 0.05,
            "cam{k}: turned {turned:.4}°, found {found:.4}°"
        );
    }
    assert!(stats["drift"]["refused"].is_null(), "{stats}");
}
