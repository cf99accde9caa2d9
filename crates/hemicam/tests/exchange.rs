//! `rig export --opencv/--colmap/--pto` and `calibrate intrinsics --from-opencv`.
//!
//! The Hugin project is checked by Hugin's own renderer: `nona` (Debian's hugin-tools,
//! which `.ci/run` installs) renders the exported project, and its panorama must match
//! hemicam's stitch of the same frames. Where `nona` is absent that test says so and
//! passes. OpenCV's and COLMAP's readers check their files in the Python tests
//! (`python/tests/test_exchange.py`).

use std::path::Path;
use std::process::Command;

mod common;
use common::{fails, hemicam, ok};

fn nona() -> Option<&'static str> {
    Command::new("nona").arg("-h").output().ok().map(|_| "nona")
}

fn rgba(path: &Path) -> image::RgbaImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgba8()
}

/// PSNR (dB) of hemicam's panorama against nona's, over the pixels both cover, and over
/// those at least 3 px from a seam between nona's layers (`layers`: its per-image
/// remaps, which say which camera each pixel came from).
fn psnr_all_and_off_seams(
    hemi: &image::RgbaImage,
    hugin: &image::RgbaImage,
    layers: &[image::RgbaImage],
) -> (f64, f64, f64) {
    let (w, h) = hemi.dimensions();
    assert_eq!((w, h), hugin.dimensions());
    let mut owner = vec![-1i32; (w * h) as usize];
    for (i, l) in layers.iter().enumerate() {
        for (p, px) in owner.iter_mut().zip(l.pixels()) {
            if px.0[3] > 0 {
                *p = i as i32;
            }
        }
    }
    let at = |x: i64, y: i64| {
        owner[(y.clamp(0, h as i64 - 1) * w as i64 + x.rem_euclid(w as i64)) as usize]
    };
    let (mut se_all, mut n_all, mut se_off, mut n_off) = (0.0, 0u64, 0.0, 0u64);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let (a, b) = (
                hemi.get_pixel(x as u32, y as u32).0,
                hugin.get_pixel(x as u32, y as u32).0,
            );
            if a[3] != 255 || b[3] != 255 {
                continue;
            }
            let se: f64 = (0..3)
                .map(|c| (a[c] as f64 - b[c] as f64).powi(2))
                .sum::<f64>()
                / 3.0;
            se_all += se;
            n_all += 1;
            let me = at(x, y);
            let seam = (-3..=3).any(|dy| (-3..=3).any(|dx| at(x + dx, y + dy) != me));
            if !seam {
                se_off += se;
                n_off += 1;
            }
        }
    }
    let psnr = |se: f64, n: u64| 10.0 * (255.0f64.powi(2) / (se / n as f64)).log10();
    (
        psnr(se_all, n_all),
        psnr(se_off, n_off),
        n_off as f64 / n_all as f64,
    )
}

/// Exports `rig` (rendered into `frames`) as a Hugin project, renders it with nona and
/// stitches the same frames with hemicam: the two PSNRs.
fn hugin_against_hemicam(
    d: &Path,
    nona: &str,
    rig: &str,
    frames: &str,
    tag: &str,
) -> (f64, f64, f64) {
    let pto = format!("{tag}/pano.pto");
    ok(&hemicam(
        &["rig", "export", rig, "--frames", frames, "--pto", &pto],
        d,
    ));
    let run = |args: &[&str]| {
        let out = Command::new(nona)
            .args(args)
            .current_dir(d)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "nona {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&["--ignore-exposure", "-o", &format!("{tag}/nona"), &pto]);
    std::fs::create_dir_all(d.join(tag).join("layers")).unwrap();
    run(&[
        "--ignore-exposure",
        "-m",
        "PNG_m",
        "-o",
        &format!("{tag}/layers/l"),
        &pto,
    ]);
    ok(&hemicam(
        &[
            "stitch",
            "--rig",
            rig,
            "--frames",
            frames,
            "--full-sphere",
            "--out",
            &format!("{tag}/hemicam.png"),
        ],
        d,
    ));
    let layers: Vec<_> = (0..7)
        .map(|i| rgba(&d.join(format!("{tag}/layers/l{i:04}.png"))))
        .collect();
    psnr_all_and_off_seams(
        &rgba(&d.join(format!("{tag}/hemicam.png"))),
        &rgba(&d.join(format!("{tag}/nona.png"))),
        &layers,
    )
}

#[test]
fn nona_renders_the_exported_hugin_project_as_hemicam_stitches() {
    let Some(nona) = nona() else {
        eprintln!("skipped: Hugin's nona is not installed (Debian: apt install hugin-tools; .ci/run installs it)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    ok(&hemicam(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--scene",
            "builtin:lobby",
            "--samples",
            "2",
            "--no-truth",
            "--out",
            "ideal",
        ],
        d,
    ));
    let (all, off, share) =
        hugin_against_hemicam(d, nona, "ideal/rig-actual.toml", "ideal", "ideal-hugin");
    eprintln!("ideal rig: PSNR {all:.2} dB over the panorama, {off:.2} dB at 3 px or more from a seam ({:.1} % of it)", 100.0 * share);
    // The pinhole images are the mirrored frames, exactly: away from the seams both tools
    // take the same bilinear samples (hemicam's weights are fixed-point). At the seams
    // they may take a pixel from different cameras.
    assert!(off >= 50.0 && all >= 30.0, "{all} / {off} dB");
    assert!(share > 0.95, "{share}");

    // A misplaced rig with distortion and shifted principal points: the orientation
    // (roll included) and the principal-point shifts must carry over; the distorted
    // cameras are resampled twice (into the pinhole image, then by nona).
    let text = std::fs::read_to_string(d.join("rig.toml")).unwrap();
    let mut parts: Vec<String> = text.split("[[cameras]]").map(str::to_string).collect();
    for (cam, dist, dcx) in [
        (1usize, "[-0.12, 0.03, 0.0015, -0.001, 0.004]", 6.0),
        (4, "[0.05, -0.01, -0.002, 0.0012, 0.0]", -4.0),
        (0, "[-0.03, 0.01, 0.0, 0.0005, 0.0]", 3.0),
    ] {
        let p = &mut parts[cam + 1];
        *p = p.replace(
            "dist = [0.0, 0.0, 0.0, 0.0, 0.0]",
            &format!("dist = {dist}"),
        );
        let cx = p
            .lines()
            .find(|l| l.starts_with("cx = "))
            .unwrap()
            .to_string();
        let v: f64 = cx[5..].parse().unwrap();
        *p = p.replace(&cx, &format!("cx = {:?}", v + dcx));
    }
    std::fs::write(d.join("rig-d.toml"), parts.join("[[cameras]]")).unwrap();
    ok(&hemicam(
        &[
            "simulate",
            "--rig",
            "rig-d.toml",
            "--scene",
            "builtin:lobby",
            "--samples",
            "2",
            "--no-truth",
            "--perturb-rot-deg",
            "0.4",
            "--perturb-mm",
            "0.4",
            "--seed",
            "3",
            "--out",
            "misplaced",
        ],
        d,
    ));
    let (all, off, _) = hugin_against_hemicam(
        d,
        nona,
        "misplaced/rig-actual.toml",
        "misplaced",
        "misplaced-hugin",
    );
    eprintln!(
        "misplaced, distorted rig: PSNR {all:.2} dB over the panorama, {off:.2} dB off the seams"
    );
    // Half a pixel of error in a shift or a roll costs far more (about 24 dB).
    assert!(off >= 35.0 && all >= 28.0, "{all} / {off} dB");
}

#[test]
fn opencv_files_round_trip_into_a_rig_and_bad_ones_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    // A calibration made elsewhere, in OpenCV's own layout (written as cv2.FileStorage
    // writes it, data wrapped over lines).
    std::fs::write(
        d.join("calib.yml"),
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5.4312500000000000e+02, 0., 3.2175000000000000e+02, 0.,\n       5.4287500000000000e+02, 2.3825000000000000e+02, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -1.2500000000000000e-01, 3.1250000000000000e-02,\n       1.0000000000000000e-03, -5.0000000000000001e-04, 0. ]\n",
    )
    .unwrap();
    ok(&hemicam(
        &[
            "calibrate",
            "intrinsics",
            "--from-opencv",
            "calib.yml",
            "--rig",
            "rig.toml",
            "--camera",
            "cam3",
            "--out",
            "rig2.toml",
        ],
        d,
    ));
    ok(&hemicam(
        &["rig", "export", "rig2.toml", "--opencv", "cv"],
        d,
    ));
    let yml = std::fs::read_to_string(d.join("cv/cam3.yml")).unwrap();
    assert!(
        yml.contains("data: [ 543.125, 0.0, 321.75, 0.0, 542.875, 238.25, 0.0, 0.0, 1.0 ]"),
        "{yml}"
    );
    assert!(
        yml.contains("data: [ -0.125, 0.03125, 0.001, -0.0005, 0.0 ]"),
        "{yml}"
    );
    // The mirrored frame's principal point and tangential term.
    assert!(
        yml.contains("data: [ 543.125, 0.0, 317.25, 0.0, 542.875, 238.25, 0.0, 0.0, 1.0 ]"),
        "{yml}"
    );
    assert!(
        yml.contains("data: [ -0.125, 0.03125, 0.001, 0.0005, 0.0 ]"),
        "{yml}"
    );
    // Reading the export back gives the same camera.
    ok(&hemicam(
        &[
            "calibrate",
            "intrinsics",
            "--from-opencv",
            "cv/cam3.yml",
            "--rig",
            "rig2.toml",
            "--camera",
            "cam3",
            "--out",
            "rig3.toml",
        ],
        d,
    ));
    assert_eq!(
        std::fs::read(d.join("rig2.toml")).unwrap(),
        std::fs::read(d.join("rig3.toml")).unwrap()
    );

    std::fs::write(
        d.join("small.yml"),
        std::fs::read_to_string(d.join("calib.yml"))
            .unwrap()
            .replace("image_width: 640", "image_width: 320"),
    )
    .unwrap();
    fails(
        &hemicam(
            &[
                "calibrate",
                "intrinsics",
                "--from-opencv",
                "small.yml",
                "--rig",
                "rig.toml",
                "--camera",
                "cam3",
                "--out",
                "x.toml",
            ],
            d,
        ),
        &["small.yml", "320×480 differs from the camera's 640×480"],
    );
    fails(
        &hemicam(
            &[
                "calibrate",
                "intrinsics",
                "--from-opencv",
                "calib.yml",
                "--rig",
                "rig.toml",
                "--camera",
                "cam7",
                "--out",
                "x.toml",
            ],
            d,
        ),
        &["--camera cam7", "cam0 … cam6"],
    );
    assert!(!d.join("x.toml").exists());
    let out = hemicam(&["rig", "export", "rig.toml", "--pto", "p.pto"], d);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--frames"));
}
