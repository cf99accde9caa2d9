//! The bad-input matrix: for every command, inputs a careless or hostile user gives, the
//! one-line message each must produce, its exit code, and that nothing was changed: the
//! output named by `--out` is as it was (a folder of an earlier run, or missing) and no
//! temporary is left beside it.
//!
//! Exit code 2 is a refused flag (clap's parsers, `check.rs`), 1 a refused file or a
//! failure while running.

mod common;

use std::path::Path;

use common::{hemicam, names, snapshot};

/// One row: the arguments, fragments the error line must contain, the exit code.
struct Case {
    args: &'static [&'static str],
    says: &'static [&'static str],
    code: i32,
}

const fn case(args: &'static [&'static str], says: &'static [&'static str], code: i32) -> Case {
    Case { args, says, code }
}

const CASES: &[Case] = &[
    // stitch: frames whose header claims a huge image, from a folder and as a video.
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "huge",
            "--out",
            "old/p.png",
        ],
        &["huge", "cam0.png", "100000×100000", "640×480"],
        1,
    ),
    case(
        &[
            "stitch", "--rig", "rig.toml", "--video", "huge-seq", "--out", "vnew",
        ],
        &["cam0", "100000×100000", "640×480"],
        1,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "sim",
            "--yaw",
            "nan",
            "--out",
            "old/p.png",
        ],
        &["--yaw", "not a finite number"],
        2,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "sim",
            "--pitch",
            "inf",
            "--out",
            "old/p.png",
        ],
        &["--pitch", "not a finite number"],
        2,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "sim",
            "--width",
            "0",
            "--out",
            "old/p.png",
        ],
        &["--width"],
        2,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "sim",
            "--width",
            "65537",
            "--out",
            "old/p.png",
        ],
        &["--width", "65536"],
        2,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "sim",
            "--width",
            "40000",
            "--out",
            "old/p.png",
        ],
        &["40000×", "GB", "limit"],
        1,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "sim",
            "--projection",
            "perspective",
            "--fov-deg",
            "-5",
            "--out",
            "old/p.png",
        ],
        &["--fov-deg"],
        2,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "nan-rig.toml",
            "--frames",
            "sim",
            "--out",
            "old/p.png",
        ],
        &["nan-rig.toml"],
        1,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "missing.toml",
            "--frames",
            "sim",
            "--out",
            "old/p.png",
        ],
        &["missing.toml"],
        1,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--video",
            "sim:lobby",
            "--fps",
            "nan",
            "--out",
            "old",
        ],
        &["--fps"],
        2,
    ),
    case(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--video",
            "sim:lobby",
            "--max-frames",
            "0",
            "--out",
            "old",
        ],
        &["--max-frames"],
        2,
    ),
    // simulate: non-finite and absurd numbers, bad scene fields, outputs it must not touch.
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--read-noise-e",
            "nan",
            "--out",
            "old",
        ],
        &["--read-noise-e", "not a finite number"],
        2,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--perturb-mm",
            "1e12",
            "--out",
            "old",
        ],
        &["--perturb-mm", "0 … 100"],
        2,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--perturb-rot-deg",
            "-1",
            "--out",
            "old",
        ],
        &["--perturb-rot-deg"],
        2,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--exposure",
            "inf",
            "--out",
            "old",
        ],
        &["--exposure"],
        2,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--samples",
            "0",
            "--out",
            "old",
        ],
        &["--samples"],
        2,
    ),
    case(
        &[
            "simulate", "--rig", "rig.toml", "--frames", "0", "--out", "old",
        ],
        &["--frames"],
        2,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--scene",
            "nan-intensity.toml",
            "--out",
            "old",
        ],
        &["nan-intensity.toml", "environment.intensity", "finite"],
        1,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--scene",
            "negative-intensity.toml",
            "--out",
            "old",
        ],
        &["negative-intensity.toml", "environment.intensity"],
        1,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--scene",
            "bad-background.toml",
            "--out",
            "old",
        ],
        &["bad-background.toml", "background", "finite"],
        1,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--scene",
            "huge-map.png",
            "--out",
            "old",
        ],
        &["huge-map.png", "100000×100000", "at most"],
        1,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--scene",
            "builtin:checkerboard",
            "--board",
            "1000000x1000000",
            "--out",
            "old",
        ],
        &["--board", "at most 100"],
        1,
    ),
    case(
        &["simulate", "--rig", "rig.toml", "--out", "a-file"],
        &["a-file", "not a folder"],
        1,
    ),
    case(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--samples",
            "1",
            "--no-truth",
            "--out",
            "photos",
        ],
        &["photos", "did not write"],
        1,
    ),
    // calibrate.
    case(
        &[
            "calibrate",
            "intrinsics",
            "--images",
            "boards",
            "--board",
            "1000000x1000000",
        ],
        &["--board", "at most 100"],
        1,
    ),
    case(
        &[
            "calibrate",
            "intrinsics",
            "--images",
            "boards",
            "--board",
            "9x6",
            "--square-mm",
            "nan",
        ],
        &["--square-mm"],
        2,
    ),
    case(
        &[
            "calibrate",
            "intrinsics",
            "--images",
            "nowhere-*.png",
            "--board",
            "9x6",
        ],
        &["nowhere-*.png", "no file matches"],
        1,
    ),
    case(
        &[
            "calibrate",
            "intrinsics",
            "--images",
            "huge-boards",
            "--board",
            "9x6",
        ],
        &["huge-boards", "100000×100000"],
        1,
    ),
    // bench, serve, rig, design, demo.
    case(
        &["bench", "stitch", "--threads", "100000"],
        &["--threads", "1024"],
        2,
    ),
    case(
        &[
            "bench",
            "stitch",
            "--frames",
            "1",
            "--export",
            "/proc/nope/x",
        ],
        &["/proc/nope/x"],
        1,
    ),
    case(&["bench", "video", "--seconds", "nan"], &["--seconds"], 2),
    case(&["serve", "--quality", "0"], &["--quality"], 2),
    case(
        &[
            "serve",
            "--rig",
            "rig.toml",
            "--source",
            "huge-seq",
            "--addr",
            "127.0.0.1:0",
            "--max-frames",
            "3",
        ],
        &["cam0", "100000×100000", "640×480"],
        1,
    ),
    case(&["serve", "--fps", "inf"], &["--fps"], 2),
    case(
        &["rig", "--apothem-mm", "-3", "--out", "old/r.toml"],
        &["--apothem-mm"],
        2,
    ),
    case(
        &[
            "rig",
            "--faces",
            "6",
            "--tilt-deg",
            "nan",
            "--out",
            "old/r.toml",
        ],
        &["--tilt-deg"],
        2,
    ),
    case(
        &["design", "--faces", "6", "--tilt-deg", "inf"],
        &["--tilt-deg"],
        2,
    ),
    case(
        &["demo", "--quick", "--perturb-mm", "9", "--out", "old"],
        &["--perturb-mm", "0 … 3"],
        2,
    ),
    case(
        &["demo", "--quick", "--perturb-deg", "nan", "--out", "old"],
        &["--perturb-deg"],
        2,
    ),
];

/// The folder every case runs in: a rig, renders, an earlier run's output folder `old`,
/// a user's folder `photos`, and the bad files the cases name.
fn setup(d: &Path) {
    common::rig_and_renders(d, "sim", &[]);
    let rig = std::fs::read_to_string(d.join("rig.toml")).unwrap();
    std::fs::write(
        d.join("nan-rig.toml"),
        rig.replacen("reflectance = 0.95", "reflectance = nan", 1),
    )
    .unwrap();
    // An earlier run's output, which a refused run must leave as it is.
    common::quick_renders(d, "old", &["--cameras", "0"]);
    std::fs::create_dir(d.join("photos")).unwrap();
    std::fs::write(d.join("photos/holiday.jpg"), b"not hemicam's").unwrap();
    std::fs::write(d.join("a-file"), b"x").unwrap();
    for dir in ["huge", "huge-seq/cam0", "huge-boards", "boards"] {
        std::fs::create_dir_all(d.join(dir)).unwrap();
    }
    for k in 0..7 {
        std::fs::copy(
            d.join(format!("sim/cam{k}.png")),
            d.join(format!("huge/cam{k}.png")),
        )
        .unwrap();
        let seq = d.join(format!("huge-seq/cam{k}"));
        std::fs::create_dir_all(&seq).unwrap();
        std::fs::copy(d.join(format!("sim/cam{k}.png")), seq.join("000000.png")).unwrap();
    }
    for f in [
        "huge/cam0.png",
        "huge-seq/cam0/000000.png",
        "huge-boards/board0.png",
        "huge-map.png",
    ] {
        std::fs::write(
            d.join(f),
            hemicam_io::images::png_claiming(100_000, 100_000),
        )
        .unwrap();
    }
    std::fs::copy(d.join("sim/cam1.png"), d.join("boards/b0.png")).unwrap();
    std::fs::write(d.join("env.hdr"), b"").unwrap();
    std::fs::write(
        d.join("nan-intensity.toml"),
        "[environment]\npath = \"env.hdr\"\nintensity = nan\n",
    )
    .unwrap();
    std::fs::write(
        d.join("negative-intensity.toml"),
        "[environment]\npath = \"env.hdr\"\nintensity = -1\n",
    )
    .unwrap();
    std::fs::write(
        d.join("bad-background.toml"),
        "background = [nan, inf, -1]\n",
    )
    .unwrap();
}

#[test]
fn every_bad_input_gets_its_one_line_and_exit_code_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d);
    let old = snapshot(&d.join("old"));
    assert!(old.len() > 1, "the earlier run's folder is empty");
    let photos = snapshot(&d.join("photos"));
    let top = names(d);
    let mut failures = Vec::new();
    for c in CASES {
        let out = hemicam(c.args, d);
        let err = String::from_utf8_lossy(&out.stderr);
        // Notes about optional software (ffmpeg missing, say) are not errors.
        let lines: Vec<&str> = err
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with("hemicam: note: "))
            .collect();
        let line = lines.last().copied().unwrap_or_default();
        let mut wrong = Vec::new();
        if out.status.code() != Some(c.code) {
            wrong.push(format!("exit {:?}, expected {}", out.status.code(), c.code));
        }
        // `--video` and `serve` print what they start before they fail; the rest one line.
        let starts = c.args.contains(&"--video") || c.args[0] == "serve";
        if !(lines.len() == 1 || starts && lines.len() <= 2) {
            wrong.push(format!("{} lines", lines.len()));
        }
        if !line.starts_with("hemicam: error: ") {
            wrong.push("not an error line".into());
        }
        for s in c.says {
            if !line.contains(s) {
                wrong.push(format!("does not say {s:?}"));
            }
        }
        if snapshot(&d.join("old")) != old {
            wrong.push("changed the earlier run's folder".into());
        }
        if snapshot(&d.join("photos")) != photos {
            wrong.push("changed the user's folder".into());
        }
        if names(d) != top {
            wrong.push(format!("left {:?}", names(d)));
        }
        if !wrong.is_empty() {
            failures.push(format!("{:?}: {} — {line}", c.args, wrong.join(", ")));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        CASES.len(),
        failures.join("\n")
    );
}
