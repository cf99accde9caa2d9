//! `hemicam calibrate intrinsics` on the real photographs, and its errors.

use std::path::{Path, PathBuf};

mod common;
use common::{fails, hemicam, ok};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/chessboard")
}

#[test]
fn calibrates_the_real_photos_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let glob = format!("{}/*.jpg", data().display());
    let out = hemicam(
        &[
            "calibrate",
            "intrinsics",
            "--images",
            &glob,
            "--board",
            "9x6",
            "--square-mm",
            "25",
            "--json",
            "--out",
            "cam.toml",
        ],
        d,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["views_used"], 13);
    assert!(v["rms_px"].as_f64().unwrap() <= 0.42);
    for key in ["fx", "fy", "cx", "cy"] {
        assert!(v[key].as_f64().unwrap().is_finite());
    }
    assert_eq!(v["dist"].as_array().unwrap().len(), 5);
    let toml = std::fs::read_to_string(d.join("cam.toml")).unwrap();
    assert!(toml.contains("format = \"hemicam-intrinsics/1\""));

    // Into a rig: the camera's intrinsics and their standard deviations, which placement
    // takes into its bounds.
    ok(&hemicam(&["rig", "--out", "ideal.toml"], d));
    let into_rig = ok(&hemicam(
        &[
            "calibrate",
            "intrinsics",
            "--images",
            &glob,
            "--rig",
            "ideal.toml",
            "--camera",
            "cam1",
            "--out",
            "with-lens.toml",
            "--json",
        ],
        d,
    ));
    let v: serde_json::Value = serde_json::from_str(&into_rig).unwrap();
    let rig: toml::Value =
        toml::from_str(&std::fs::read_to_string(d.join("with-lens.toml")).unwrap()).unwrap();
    let cam1 = &rig["cameras"][1];
    assert!((cam1["fx"].as_float().unwrap() - v["fx"].as_f64().unwrap()).abs() < 1e-9);
    let sd: Vec<f64> = cam1["intrinsics_sd_px"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_float().unwrap())
        .collect();
    let expected: Vec<f64> = ["fx", "fy", "cx", "cy"]
        .iter()
        .map(|k| v["std_devs"][k].as_f64().unwrap())
        .collect();
    // (serde_json reads floats to within an ulp.)
    for (a, b) in sd.iter().zip(&expected) {
        assert!(
            (a - b).abs() <= 1e-12 * b.abs(),
            "{sd:?} against {expected:?}"
        );
    }
    assert!(sd.iter().all(|&s| s > 0.0 && s < 5.0), "{sd:?}");
    assert!(rig["cameras"][2].get("intrinsics_sd_px").is_none());
    // `rig show` gives them.
    let show: serde_json::Value = serde_json::from_str(&ok(&hemicam(
        &["rig", "show", "with-lens.toml", "--json"],
        d,
    )))
    .unwrap();
    let cams = &show["cameras"];
    assert!((cams[1]["intrinsics_sd_px"]["cy"].as_f64().unwrap() - expected[3]).abs() < 1e-9);
    assert!(cams[2]["intrinsics_sd_px"].is_null());
    let human = ok(&hemicam(&["rig", "show", "with-lens.toml"], d));
    assert!(
        human.contains(&format!("cam1  intrinsics known to ± {:.3}", expected[0])),
        "{human}"
    );

    fails(
        &hemicam(&["calibrate", "intrinsics", "--images", "nothing/*.jpg"], d),
        &["nothing"],
    );
    fails(
        &hemicam(
            &[
                "calibrate",
                "intrinsics",
                "--images",
                &format!("{}/*.png", data().display()),
            ],
            d,
        ),
        &["no file matches"],
    );
    // Too few views with a board: three photos and a wrong board size.
    std::fs::create_dir(d.join("few")).unwrap();
    for f in ["left01.jpg", "left02.jpg"] {
        std::fs::copy(data().join(f), d.join("few").join(f)).unwrap();
    }
    fails(
        &hemicam(&["calibrate", "intrinsics", "--images", "few"], d),
        &["usable board views"],
    );
    fails(
        &hemicam(
            &[
                "calibrate",
                "intrinsics",
                "--images",
                &glob,
                "--board",
                "12x9",
            ],
            d,
        ),
        &["usable board views"],
    );
    // A board too large to be real is refused before any work (it used to take 3 GB).
    fails(
        &hemicam(
            &[
                "calibrate",
                "intrinsics",
                "--images",
                &glob,
                "--board",
                "1000000x1000000",
            ],
            d,
        ),
        &["--board 1000000x1000000", "at most 100"],
    );
    // An unreadable image and one of another size are named.
    std::fs::write(d.join("few/left03.jpg"), b"broken").unwrap();
    fails(
        &hemicam(&["calibrate", "intrinsics", "--images", "few"], d),
        &["left03.jpg"],
    );
    std::fs::remove_file(d.join("few/left03.jpg")).unwrap();
    image::RgbImage::new(320, 240)
        .save(d.join("few/small.png"))
        .unwrap();
    fails(
        &hemicam(&["calibrate", "intrinsics", "--images", "few"], d),
        &["small.png", "320×240"],
    );
    assert!(!d.join("few/cam.toml").exists());
}

#[test]
fn calibrate_rig_recovers_a_perturbed_rig_with_alpha_maps() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = |args: &[&str]| {
        let out = hemicam(args, d);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    };
    run(&["rig", "--out", "ideal.toml"]);
    // Every render goes through the same misplaced rig.
    let simulate = |scene: &str, extra: &[&str], out: &str| {
        let mut args = vec![
            "simulate",
            "--rig",
            "ideal.toml",
            "--scene",
            scene,
            "--perturb-rot-deg",
            "0.8",
            "--perturb-mm",
            "1.5",
            "--seed",
            "31",
            "--out",
            out,
        ];
        args.extend_from_slice(extra);
        run(&args);
    };
    for (scene, out) in [
        ("builtin:mirror-light", "ml"),
        ("builtin:alpha-mirror", "am"),
        ("builtin:alpha-direct", "ad"),
    ] {
        simulate(scene, &["--samples", "16", "--noise"], out);
    }
    // A flat field through the same misplaced rig, its lenses vignetting (cos⁴).
    simulate(
        "builtin:uniform",
        &["--samples", "16", "--noise", "--vignetting", "--no-truth"],
        "flat",
    );
    let out = run(&[
        "calibrate",
        "rig",
        "--images",
        "ml",
        "--rig",
        "ideal.toml",
        "--alpha-mirror",
        "am",
        "--alpha-direct",
        "ad",
        "--flat",
        "flat",
        "--out",
        "calibrated.toml",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["cameras"].as_array().unwrap().len(), 7);
    // Each placement with the 95 % bounds its own fit implies (a few hundredths).
    for r in v["cameras"].as_array().unwrap() {
        let (u, m) = (
            r["rotation_uncertainty_deg"].as_f64().unwrap(),
            r["position_uncertainty_mm"].as_f64().unwrap(),
        );
        assert!(u > 0.005 && u < 0.5 && m > 0.005 && m < 1.0, "{r}");
    }
    let text = std::fs::read_to_string(d.join("calibrated.toml")).unwrap();
    let cal = hemicam_core::rig_file::rig_from_toml(&text).unwrap();
    let actual = hemicam_core::rig_file::rig_from_toml(
        &std::fs::read_to_string(d.join("ml/rig-actual.toml")).unwrap(),
    )
    .unwrap();
    for (c, a) in cal.cameras.iter().zip(&actual.cameras) {
        let rot = (c.rig_from_cam.rotation.inverse() * a.rig_from_cam.rotation)
            .angle()
            .to_degrees();
        let pos = (c.rig_from_cam.translation - a.rig_from_cam.translation).norm();
        assert!(rot < 0.15 && pos < 0.3, "{}: {rot}° {pos} mm", c.name);
        let alpha = c.alpha_map.as_ref().expect("an α map per camera");
        assert!(d.join(alpha).exists(), "{alpha}");
        // The flat field's truth: sRGB, gains 1, cos⁴.
        let p = &c.photometric;
        assert_eq!(p.response, hemicam_core::photometric::Response::Srgb);
        for ch in 0..3 {
            assert!(
                (p.gain(ch) - 1.0).abs() < 0.02,
                "{}: gain {}",
                c.name,
                p.gain(ch)
            );
        }
        let r2 = 20f64.to_radians().tan().powi(2);
        let (fitted, cos4) = (p.vignetting.factor(r2), 20f64.to_radians().cos().powi(4));
        assert!(
            (fitted / cos4 - 1.0).abs() < 0.02,
            "{}: fall-off {fitted} vs {cos4}",
            c.name
        );
    }
    assert_eq!(v["photometric"].as_array().unwrap().len(), 7);
    // The side cameras see the scene past their mirrors, the centre camera only the
    // body: direct maps for cam1…cam6.
    for c in &cal.cameras {
        match (c.name.as_str(), &c.direct_map) {
            ("cam0", None) => {}
            ("cam0", Some(m)) => panic!("cam0 has a direct map {m}"),
            (_, Some(m)) => assert!(d.join(m).exists(), "{m}"),
            (name, None) => panic!("{name} has no direct map"),
        }
    }
    // Both compensations stitch a scene through the rig; without α maps, a clear error.
    simulate("builtin:lobby", &["--samples", "4", "--no-truth"], "scene");
    for mode in ["paper", "unmix"] {
        run(&[
            "stitch",
            "--rig",
            "calibrated.toml",
            "--frames",
            "scene",
            "--width",
            "800",
            "--mixing",
            mode,
            "--out",
            &format!("{mode}.png"),
        ]);
        assert!(d.join(format!("{mode}.png")).exists());
    }
    let out = hemicam(
        &[
            "stitch",
            "--rig",
            "ideal.toml",
            "--frames",
            "scene",
            "--width",
            "800",
            "--mixing",
            "unmix",
            "--out",
            "no.png",
        ],
        d,
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--mixing unmix") && err.contains("α map"),
        "{err}"
    );
    assert!(!d.join("no.png").exists());
    // A missing image names the camera's file.
    std::fs::remove_file(d.join("ml/cam3.png")).unwrap();
    let out = hemicam(
        &[
            "calibrate",
            "rig",
            "--images",
            "ml",
            "--rig",
            "ideal.toml",
            "--out",
            "again.toml",
        ],
        d,
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cam3.png"));
    assert!(!d.join("again.toml").exists());
}

#[test]
fn placement_averages_a_folder_of_frames() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = |args: &[&str]| ok(&hemicam(args, d));
    run(&["rig", "--out", "ideal.toml"]);
    run(&[
        "simulate",
        "--rig",
        "ideal.toml",
        "--scene",
        "builtin:mirror-light",
        "--cameras",
        "1",
        "--perturb-rot-deg",
        "0.5",
        "--perturb-mm",
        "1",
        "--samples",
        "16",
        "--noise",
        "--frames",
        "4",
        "--no-truth",
        "--out",
        "ml",
    ]);
    let args = |image: &'static str| {
        [
            "calibrate",
            "placement",
            "--rig",
            "ideal.toml",
            "--camera",
            "1",
            "--image",
            image,
        ]
    };
    let place = |image: &'static str| -> serde_json::Value {
        serde_json::from_str(&run(&[&args(image)[..], &["--json"]].concat())).unwrap()
    };
    // Four frames of the still, lit mirror, averaged: the noise's variance a quarter,
    // so the fit's own bounds about half of one frame's.
    let (one, four) = (place("ml/cam1/000000.png"), place("ml/cam1"));
    let bound = |v: &serde_json::Value| v["rotation_uncertainty_deg"].as_f64().unwrap();
    assert!(
        bound(&four) < 0.7 * bound(&one),
        "{} from four frames, {} from one",
        bound(&four),
        bound(&one)
    );
    assert_eq!(four["uncertainty_includes_intrinsics"], false);
    // A rig that records its intrinsics' standard deviations (as `calibrate intrinsics
    // --rig` writes them) widens the bounds by them: a principal point known to 0.5 px
    // turns a side camera by about 0.05°.
    let ideal = std::fs::read_to_string(d.join("ideal.toml")).unwrap();
    let at = ideal.find("name = \"cam1\"").unwrap();
    let focus = at + ideal[at..].find("focus_mm").unwrap();
    let eol = focus + ideal[focus..].find('\n').unwrap() + 1;
    let with_sd = format!(
        "{}intrinsics_sd_px = [0.8, 0.8, 0.5, 0.5]\n{}",
        &ideal[..eol],
        &ideal[eol..]
    );
    std::fs::write(d.join("with-sd.toml"), with_sd).unwrap();
    let widened: serde_json::Value = serde_json::from_str(&run(&[
        "calibrate",
        "placement",
        "--rig",
        "with-sd.toml",
        "--camera",
        "1",
        "--image",
        "ml/cam1",
        "--json",
    ]))
    .unwrap();
    assert_eq!(widened["uncertainty_includes_intrinsics"], true);
    assert_eq!(widened["rotation_deg"], four["rotation_deg"]);
    assert!(
        bound(&widened) > bound(&four) + 0.02,
        "{} with the intrinsics' standard deviations, {} without",
        bound(&widened),
        bound(&four)
    );
    // A folder without frames is refused, named.
    std::fs::create_dir(d.join("empty")).unwrap();
    fails(
        &hemicam(&args("empty"), d),
        &["empty", "no .png frames of cam1"],
    );
}
