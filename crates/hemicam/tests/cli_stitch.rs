//! `hemicam stitch` as a user runs it.

mod common;
use common::{fails, hemicam, ok, rig_and_renders};

use std::path::Path;
use std::process::Output;

/// `hemicam stitch --rig rig.toml --frames f EXTRA…` in `d`.
fn stitch(d: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["stitch", "--rig", "rig.toml", "--frames", "f"];
    args.extend_from_slice(extra);
    hemicam(&args, d)
}

#[test]
fn stitches_projections_and_refuses_bad_frames() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    rig_and_renders(d, "f", &[]);
    ok(&stitch(d, &["--out", "pano.png"]));
    let p = image::open(d.join("pano.png")).unwrap();
    // Native: 2π·f_s wide, 360° × 70° of elevation (20° … 90°).
    assert_eq!(p.width(), 3396);
    assert!((p.height() as f64 - 3396.0 * 70.0 / 360.0).abs() <= 1.0);
    // The full sphere: 2:1, opaque where a camera sees (above 20° of elevation, i.e.
    // the top 70/180 of the rows), transparent below.
    ok(&stitch(
        d,
        &["--width", "720", "--full-sphere", "--out", "sphere.png"],
    ));
    let s = image::open(d.join("sphere.png")).unwrap().to_rgba8();
    assert_eq!((s.width(), s.height()), (720, 360));
    let opaque = |y: u32| (0..720).filter(|&x| s.get_pixel(x, y)[3] == 255).count();
    assert_eq!(opaque(10), 720, "near the zenith everything is seen");
    assert_eq!(opaque(360 * 70 / 180 - 3), 720, "just above 20° elevation");
    assert!(opaque(360 * 70 / 180 + 3) < 720, "just below: gaps");
    assert_eq!(opaque(300), 0);
    ok(&stitch(
        d,
        &[
            "--projection",
            "fisheye",
            "--width",
            "400",
            "--out",
            "fish.png",
        ],
    ));
    ok(&stitch(
        d,
        &[
            "--projection",
            "perspective",
            "--pitch",
            "40",
            "--width",
            "320",
            "--out",
            "p.png",
        ],
    ));
    fails(
        &stitch(d, &["--width", "60000", "--out", "huge.png"]),
        &["GB"],
    );
    image::RgbImage::new(320, 240)
        .save(d.join("f/cam4.png"))
        .unwrap();
    fails(&stitch(d, &["--out", "x.png"]), &["cam4", "320×240"]);
    std::fs::remove_file(d.join("f/cam4.png")).unwrap();
    fails(&stitch(d, &["--out", "x.png"]), &["cam4"]);
    assert!(!d.join("x.png").exists() && !d.join("huge.png").exists());
}
