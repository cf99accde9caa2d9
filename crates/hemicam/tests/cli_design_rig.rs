//! The `hemicam design` and `hemicam rig` commands, run as a user would run them.

mod common;
use common::{fails, hemicam, ok};

#[test]
fn design_json_reproduces_the_paper() {
    let dir = tempfile::tempdir().unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&ok(&hemicam(&["design", "--json"], dir.path()))).unwrap();
    let designs = v["designs"].as_array().unwrap();
    assert_eq!(designs.len(), 7);
    let n6 = designs.iter().find(|d| d["faces"] == 6).unwrap();
    assert!((n6["tilt_deg"].as_f64().unwrap() - 40.897).abs() < 0.05);
    assert!((n6["utilization"].as_f64().unwrap() - 0.7165).abs() < 1e-4);
    assert!((n6["total_vfov_deg"].as_f64().unwrap() - 147.3).abs() < 0.05);
    assert_eq!(
        n6["shapes"],
        serde_json::json!(["pyramid", "prism", "cone"])
    );
    for n in [3, 8, 9] {
        let d = designs.iter().find(|d| d["faces"] == n).unwrap();
        assert_eq!(d["feasible"], false, "N = {n}");
        assert!(d["reason"].as_str().unwrap().len() > 10);
        assert!(d["tilt_deg"].is_null() && d["utilization"].is_null());
    }
    let keys: Vec<&String> = n6.as_object().unwrap().keys().collect();
    for k in [
        "faces",
        "aspect",
        "feasible",
        "reason",
        "tilt_deg",
        "utilization",
        "side_vfov_deg",
        "total_vfov_deg",
        "slope_min_deg",
        "slope_max_deg",
        "shapes",
    ] {
        assert!(keys.iter().any(|x| *x == k), "missing key {k}");
    }
    // a = 4/3 admits eight faces.
    let v: serde_json::Value = serde_json::from_str(&ok(&hemicam(
        &[
            "design",
            "--faces",
            "8",
            "--aspect",
            "1.3333333333",
            "--json",
        ],
        dir.path(),
    )))
    .unwrap();
    assert_eq!(v["designs"][0]["feasible"], true);
}

#[test]
fn design_plots_have_rendered_labels() {
    let dir = tempfile::tempdir().unwrap();
    ok(&hemicam(&["design", "plot", "--out", "plots"], dir.path()));
    for stem in [
        "fig6a-utilization",
        "fig6b-width-mismatch",
        "fig7a-slope-interval",
        "fig7b-vertical-fov",
    ] {
        let svg = std::fs::read_to_string(dir.path().join(format!("plots/{stem}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("paper Fig."),
            "{stem}.svg"
        );
        let png = image::open(dir.path().join(format!("plots/{stem}.png")))
            .unwrap()
            .to_rgb8();
        // The x-axis title sits in the bottom 40 rows: text means dark pixels there.
        let (w, h) = png.dimensions();
        let dark = (h - 40..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| png.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count();
        assert!(
            dark > 200,
            "{stem}.png: the axis title did not render ({dark} dark pixels)"
        );
    }
}

#[test]
fn prototype_rig_round_trip_show_and_export() {
    let dir = tempfile::tempdir().unwrap();
    ok(&hemicam(
        &["rig", "--preset", "prototype", "--out", "rig.toml"],
        dir.path(),
    ));
    let text = std::fs::read_to_string(dir.path().join("rig.toml")).unwrap();
    assert!(text.contains("format = \"hemicam-rig/4\""));
    let v: serde_json::Value = serde_json::from_str(&ok(&hemicam(
        &["rig", "show", "rig.toml", "--json"],
        dir.path(),
    )))
    .unwrap();
    assert_eq!(v["fov_deg"], serde_json::json!([360.0, 140.0]));
    assert_eq!(v["cameras"].as_array().unwrap().len(), 7);
    assert_eq!(
        v["cameras"][0]["visible_edges"].as_array().unwrap().len(),
        6
    );
    let side_edges = &v["cameras"][1]["visible_edges"];
    for e in ["top", "left", "right"] {
        assert!(
            side_edges.as_array().unwrap().iter().any(|x| x == e),
            "{side_edges}"
        );
    }
    let human = ok(&hemicam(&["rig", "show", "rig.toml"], dir.path()));
    assert!(human.contains("360° × 140.0°"));
    // The blind share: the thin lines behind the flat transitions on the ideal rig,
    // more once a camera leaves its pose.
    let blind = v["blind_fraction"].as_f64().unwrap();
    assert!(blind > 0.0 && blind < 0.01, "{blind}");
    let mut moved = hemicam_core::rig_file::rig_from_toml(&text).unwrap();
    moved.cameras[2].rig_from_cam.translation.z += 1.0;
    std::fs::write(
        dir.path().join("moved.toml"),
        hemicam_core::rig_file::rig_to_toml(&moved),
    )
    .unwrap();
    let w: serde_json::Value = serde_json::from_str(&ok(&hemicam(
        &["rig", "show", "moved.toml", "--json"],
        dir.path(),
    )))
    .unwrap();
    assert!(w["blind_fraction"].as_f64().unwrap() > blind, "{w}");
    ok(&hemicam(
        &[
            "rig",
            "export",
            "rig.toml",
            "--gltf",
            "rig.glb",
            "--stl",
            "prism.stl",
        ],
        dir.path(),
    ));
    let glb = std::fs::read(dir.path().join("rig.glb")).unwrap();
    assert_eq!(&glb[0..4], b"glTF");
    let stl = std::fs::read(dir.path().join("prism.stl")).unwrap();
    assert!(stl.len() > 84);
    // Other designs: the optimum of §2 and an explicit tilt.
    let optimal: toml::Table = ok(&hemicam(&["rig", "--faces", "6", "--optimal"], dir.path()))
        .parse()
        .unwrap();
    let tilt = optimal["design"]["tilt_deg"].as_float().unwrap();
    assert!((tilt - 40.897).abs() < 0.01, "{tilt}");
    ok(&hemicam(
        &[
            "rig",
            "--faces",
            "7",
            "--tilt-deg",
            "62",
            "--out",
            "seven.toml",
        ],
        dir.path(),
    ));
    let v: serde_json::Value = serde_json::from_str(&ok(&hemicam(
        &["rig", "show", "seven.toml", "--json"],
        dir.path(),
    )))
    .unwrap();
    assert_eq!(v["cameras"].as_array().unwrap().len(), 8);
}

#[test]
fn bad_input_is_refused_with_one_line_and_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fails(
        &hemicam(&["rig", "show", "missing.toml"], d),
        &["missing.toml"],
    );
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    let good = std::fs::read_to_string(d.join("rig.toml")).unwrap();
    std::fs::write(d.join("bad.toml"), good.replacen("fx = ", "fx = -", 1)).unwrap();
    fails(
        &hemicam(&["rig", "show", "bad.toml"], d),
        &["bad.toml", "cameras[0].fx"],
    );
    std::fs::write(d.join("typo.toml"), good.replacen("wall_mm", "wal_mm", 1)).unwrap();
    fails(
        &hemicam(&["rig", "show", "typo.toml"], d),
        &["typo.toml", "wal_mm"],
    );
    std::fs::write(
        d.join("five.toml"),
        good.replacen("faces = 6", "faces = 5", 1),
    )
    .unwrap();
    fails(
        &hemicam(&["rig", "export", "five.toml", "--gltf", "x.glb"], d),
        &["five.toml", "cameras"],
    );
    assert!(!d.join("x.glb").exists());
    fails(
        &hemicam(
            &["rig", "--faces", "8", "--optimal", "--out", "eight.toml"],
            d,
        ),
        &["--optimal", "90°"],
    );
    fails(
        &hemicam(
            &[
                "rig",
                "--faces",
                "6",
                "--tilt-deg",
                "40",
                "--slope-deg",
                "130",
                "--out",
                "s.toml",
            ],
            d,
        ),
        &["eq. (2)"],
    );
    fails(
        &hemicam(&["rig", "--apothem-mm", "-3", "--out", "neg.toml"], d),
        &["--apothem-mm"],
    );
    for f in ["eight.toml", "s.toml", "neg.toml"] {
        assert!(!d.join(f).exists(), "{f} was written");
    }
    let leftovers: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .filter(|n| n.to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // clap's own errors: non-zero exit too.
    assert!(!hemicam(&["design", "--faces", "2"], d).status.success());
    assert!(!hemicam(&["design", "--aspect", "nan"], d).status.success());
}
