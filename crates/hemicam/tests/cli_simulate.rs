//! `hemicam simulate` as a user runs it: outputs, sequences, checkerboards, bad input.

use std::path::Path;
use std::process::Output;

mod common;
use common::{fails, hemicam, ok};

fn setup() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    ok(&hemicam(&["rig", "--out", "rig.toml"], dir.path()));
    dir
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// `hemicam simulate --rig rig.toml EXTRA…` in `d`.
fn simulate(d: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["simulate", "--rig", "rig.toml"];
    args.extend_from_slice(extra);
    hemicam(&args, d)
}

#[test]
fn writes_views_truth_alpha_and_the_actual_rig() {
    let dir = setup();
    let d = dir.path();
    let v: serde_json::Value = serde_json::from_str(&ok(&simulate(
        d,
        &[
            "--out",
            "sim",
            "--samples",
            "2",
            "--truth-width",
            "256",
            "--perturb-rot-deg",
            "0.5",
            "--perturb-mm",
            "1",
            "--seed",
            "4",
            "--exr",
            "--json",
        ],
    )))
    .unwrap();
    assert!(v["camera_rays"].as_u64().unwrap() == 7 * 640 * 480 * 2);
    for k in 0..7 {
        let img = image::open(d.join(format!("sim/cam{k}.png"))).unwrap();
        assert_eq!((img.width(), img.height()), (640, 480));
        assert!(d.join(format!("sim/cam{k}.exr")).exists());
        let a = image::open(d.join(format!("sim/alpha/cam{k}.exr")))
            .unwrap()
            .into_rgb32f();
        let max = a.pixels().map(|p| p[0]).fold(0.0f32, f32::max);
        assert!(max == 1.0, "cam{k}: α never reaches 1");
    }
    let truth = image::open(d.join("sim/truth.exr")).unwrap();
    assert_eq!((truth.width(), truth.height()), (256, 128));
    // The actual rig is the perturbed one, and it is a valid rig file.
    let actual = std::fs::read_to_string(d.join("sim/rig-actual.toml")).unwrap();
    let ideal = std::fs::read_to_string(d.join("rig.toml")).unwrap();
    assert_ne!(actual, ideal);
    ok(&hemicam(&["rig", "show", "sim/rig-actual.toml"], d));
    assert!(
        !entries(d).iter().any(|e| e.contains("partial")),
        "{:?}",
        entries(d)
    );
}

#[test]
fn sequences_move_and_checkerboards_come_with_their_truth() {
    let dir = setup();
    let d = dir.path();
    ok(&simulate(
        d,
        &[
            "--out",
            "seq",
            "--samples",
            "1",
            "--pinhole",
            "--frames",
            "3",
            "--fps",
            "2",
            "--cameras",
            "1,2",
            "--no-truth",
        ],
    ));
    assert_eq!(
        entries(&d.join("seq/cam1")),
        vec!["000000.png", "000001.png", "000002.png"]
    );
    assert!(!d.join("seq/cam0").exists());
    let f0 = std::fs::read(d.join("seq/cam1/000000.png")).unwrap();
    let f1 = std::fs::read(d.join("seq/cam1/000001.png")).unwrap();
    assert_ne!(f0, f1, "the orbiting sphere must move between frames");
    ok(&simulate(
        d,
        &[
            "--scene",
            "builtin:checkerboard",
            "--camera",
            "1",
            "--views",
            "3",
            "--samples",
            "4",
            "--out",
            "boards",
        ],
    ));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("boards/board-truth.json")).unwrap())
            .unwrap();
    assert_eq!(truth["views"].as_array().unwrap().len(), 3);
    assert_eq!(
        truth["views"][0]["corners_px"].as_array().unwrap().len(),
        54
    );
    assert!(d.join("boards/board_02.png").exists());
    // Given poses reproduce the same views.
    ok(&simulate(
        d,
        &[
            "--scene",
            "builtin:checkerboard",
            "--camera",
            "1",
            "--poses",
            "boards/board-truth.json",
            "--samples",
            "4",
            "--out",
            "again",
        ],
    ));
    assert_eq!(
        std::fs::read(d.join("boards/board_01.png")).unwrap(),
        std::fs::read(d.join("again/board_01.png")).unwrap()
    );
    for scene in ["builtin:mirror-light", "builtin:alpha-direct"] {
        ok(&simulate(
            d,
            &[
                "--scene",
                scene,
                "--cameras",
                "0",
                "--samples",
                "2",
                "--out",
                "cal",
            ],
        ));
    }
    // An environment map and a scene file.
    let hdri = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/hdri/studio.exr");
    ok(&simulate(
        d,
        &[
            "--scene",
            hdri.to_str().unwrap(),
            "--cameras",
            "3",
            "--samples",
            "1",
            "--truth-width",
            "64",
            "--out",
            "env",
        ],
    ));
    std::fs::write(d.join("scene.toml"), "[[objects]]\ntype = \"box\"\nmin_mm = [500, -100, 200]\nmax_mm = [700, 100, 400]\ntexture = { pattern = \"checker\", size_mm = 50, colors = [[1, 1, 1], [0, 0, 0]] }\n").unwrap();
    ok(&simulate(
        d,
        &[
            "--scene",
            "scene.toml",
            "--cameras",
            "1",
            "--samples",
            "1",
            "--truth-width",
            "64",
            "--out",
            "file",
        ],
    ));
}

#[test]
fn bad_input_fails_before_rendering_and_leaves_nothing() {
    let dir = setup();
    let d = dir.path();
    let before = entries(d);
    fails(
        &simulate(d, &["--scene", "nowhere.exr", "--out", "o1"]),
        &["nowhere.exr"],
    );
    std::fs::write(d.join("corrupt.exr"), b"definitely not an exr").unwrap();
    fails(
        &simulate(d, &["--scene", "corrupt.exr", "--out", "o2"]),
        &["corrupt.exr"],
    );
    std::fs::write(d.join("scene.gif"), b"GIF89a").unwrap();
    fails(
        &simulate(d, &["--scene", "scene.gif", "--out", "o3"]),
        &["scene.gif", "unsupported"],
    );
    std::fs::write(d.join("bad.toml"), "[[objects]]\ntype = \"sphere\"\ncenter_mm = [0, 0, 1]\nradius_mm = -1\ntexture = { pattern = \"solid\", color = [1, 1, 1] }\n").unwrap();
    fails(
        &simulate(d, &["--scene", "bad.toml", "--out", "o4"]),
        &["bad.toml", "radius_mm"],
    );
    fails(
        &simulate(d, &["--scene", "builtin:nothing", "--out", "o5"]),
        &["builtin:nothing"],
    );
    fails(
        &simulate(d, &["--samples", "0", "--out", "o6"]),
        &["--samples"],
    );
    let rig = std::fs::read_to_string(d.join("rig.toml")).unwrap();
    std::fs::write(
        d.join("badrig.toml"),
        rig.replacen("reflectance = 0.95", "reflectance = 1.5", 1),
    )
    .unwrap();
    fails(
        &hemicam(&["simulate", "--rig", "badrig.toml", "--out", "o7"], d),
        &["badrig.toml", "prism.reflectance"],
    );
    std::fs::write(d.join("a-file"), b"x").unwrap();
    fails(&simulate(d, &["--out", "a-file/sub"]), &["a-file"]);
    fails(
        &simulate(d, &["--out", "a-file"]),
        &["a-file", "not a folder"],
    );
    let mut after = entries(d);
    after.retain(|e| {
        ![
            "corrupt.exr",
            "scene.gif",
            "bad.toml",
            "badrig.toml",
            "a-file",
        ]
        .contains(&e.as_str())
    });
    assert_eq!(after, before, "something was written");
}
