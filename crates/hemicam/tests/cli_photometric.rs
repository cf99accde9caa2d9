//! The photometric workflow as a user runs it: mismatched cameras simulated, calibrated
//! from flat fields with `calibrate photometric`, stitched; auto-exposure sequences;
//! the errors.

use std::path::Path;

mod common;
use common::{fails, hemicam, ok};

/// `hemicam simulate --rig rig.toml --pinhole --samples 1 --no-truth EXTRA…` in `d`.
fn simulate(d: &Path, extra: &[&str]) {
    let mut args = vec![
        "simulate",
        "--rig",
        "rig.toml",
        "--pinhole",
        "--samples",
        "1",
        "--no-truth",
    ];
    args.extend_from_slice(extra);
    ok(&hemicam(&args, d));
}

#[test]
fn flats_calibrate_mismatched_cameras() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    let jitter = ["--photometric-jitter", "--seed", "4"];
    simulate(
        d,
        &[
            &jitter[..],
            &["--scene", "builtin:uniform", "--out", "flat"],
        ]
        .concat(),
    );
    for t in [
        "0.0009765625",
        "0.00390625",
        "0.015625",
        "0.0625",
        "0.25",
        "2",
    ] {
        let out = format!("series/{t}");
        simulate(
            d,
            &[
                &jitter[..],
                &["--scene", "builtin:uniform", "--exposure", t, "--out", &out],
            ]
            .concat(),
        );
    }
    // The truth the simulator used, and what calibration finds.
    let actual = std::fs::read_to_string(d.join("flat/rig-actual.toml")).unwrap();
    assert!(actual.contains("[cameras.photometric]"), "{actual}");
    let v: serde_json::Value = serde_json::from_str(&ok(&hemicam(
        &[
            "calibrate",
            "photometric",
            "--rig",
            "rig.toml",
            "--flat",
            "flat",
            "--exposures",
            "series",
            "--out",
            "calibrated.toml",
            "--json",
        ],
        d,
    )))
    .unwrap();
    let truth = hemicam_core::rig_file::rig_from_toml(&actual).unwrap();
    let cal = hemicam_core::rig_file::rig_from_toml(
        &std::fs::read_to_string(d.join("calibrated.toml")).unwrap(),
    )
    .unwrap();
    assert_eq!(v["cameras"].as_array().unwrap().len(), 7);
    for (t, c) in truth.cameras.iter().zip(&cal.cameras) {
        assert_eq!(c.photometric.response.describe(), "table");
        // The light at the lens that a code stands for, f⁻¹(Z) / gain (a measured
        // response fixes f⁻¹ and the gains only together).
        for ch in 0..3 {
            for z in [40.0, 128.0, 220.0] {
                let light = |p: &hemicam_core::photometric::Photometric| {
                    p.response.decode(z / 255.0) / p.gain(ch)
                };
                let (lt, lc) = (light(&t.photometric), light(&c.photometric));
                assert!(
                    (lc / lt - 1.0).abs() < 0.03,
                    "{}: code {z} channel {ch} reads {lc}, truth {lt}",
                    t.name
                );
            }
        }
    }
    // A frame of the same flat field stitched with the calibrated rig is flat: the
    // cells agree.
    ok(&hemicam(
        &[
            "stitch",
            "--rig",
            "calibrated.toml",
            "--frames",
            "flat",
            "--out",
            "flat.png",
        ],
        d,
    ));
    ok(&hemicam(
        &[
            "stitch", "--rig", "rig.toml", "--frames", "flat", "--out", "raw.png",
        ],
        d,
    ));
    let spread = |name: &str| {
        let img = image::open(d.join(name)).unwrap().to_rgb8();
        // The middle rows (the side cells, away from the top and bottom rims).
        let h = img.height();
        let vals: Vec<f64> = (h / 3..2 * h / 3)
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .map(|(x, y)| img.get_pixel(x, y)[1] as f64)
            .collect();
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64).sqrt()
    };
    let (raw, flat) = (spread("raw.png"), spread("flat.png"));
    assert!(
        flat < 1.5 && flat < raw / 4.0,
        "flat field spread {flat} codes calibrated, {raw} raw"
    );

    fails(
        &hemicam(
            &[
                "calibrate",
                "photometric",
                "--rig",
                "rig.toml",
                "--flat",
                "nowhere",
                "--out",
                "x.toml",
            ],
            d,
        ),
        &["nowhere"],
    );
    std::fs::create_dir_all(d.join("bad-series/bright")).unwrap();
    fails(
        &hemicam(
            &[
                "calibrate",
                "photometric",
                "--rig",
                "rig.toml",
                "--flat",
                "flat",
                "--exposures",
                "bad-series",
                "--out",
                "x.toml",
            ],
            d,
        ),
        &["bad-series", "bright"],
    );
    fails(
        &hemicam(
            &[
                "calibrate",
                "photometric",
                "--rig",
                "rig.toml",
                "--flat",
                "flat",
                "--flat-radiance",
                "nan",
                "--out",
                "x.toml",
            ],
            d,
        ),
        &["--flat-radiance"],
    );
    assert!(!d.join("x.toml").exists());
}

#[test]
fn simulate_refuses_bad_photometric_flags() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    let run = |extra: &[&str]| {
        let mut args = vec![
            "simulate",
            "--rig",
            "rig.toml",
            "--out",
            "o",
            "--samples",
            "1",
        ];
        args.extend_from_slice(extra);
        hemicam(&args, d)
    };
    fails(&run(&["--response", "log"]), &["--response log"]);
    fails(
        &run(&["--response", "gamma:nan"]),
        &["--response gamma:nan"],
    );
    fails(&run(&["--response", "curve:2,0,0"]), &["not increasing"]);
    fails(&run(&["--auto-exposure", "0.2"]), &["--frames"]);
    fails(
        &run(&["--auto-exposure", "inf", "--frames", "2"]),
        &["--auto-exposure"],
    );
    assert!(!d.join("o").exists());
}

#[test]
fn auto_exposure_sequences_record_their_factors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    simulate(
        d,
        &[
            "--scene",
            "builtin:uniform",
            "--frames",
            "3",
            "--auto-exposure",
            "0.2",
            "--cameras",
            "0,1",
            "--out",
            "seq",
        ],
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("seq/exposures.json")).unwrap())
            .unwrap();
    let f = v["factors"].as_array().unwrap();
    assert_eq!(f.len(), 3);
    // Brighter frames where the factor is larger (cam1 sees the flat field via its
    // mirror, with no fall-off).
    let level = |frame: usize| {
        let img = image::open(d.join(format!("seq/cam1/{frame:06}.png")))
            .unwrap()
            .to_rgb8();
        img.get_pixel(320, 240)[1]
    };
    let (f0, f2) = (f[0][1].as_f64().unwrap(), f[2][1].as_f64().unwrap());
    assert_ne!(f0, f2);
    assert_eq!(level(0) < level(2), f0 < f2, "factors {f0} {f2}");
}
