//! `hemicam stitch` as a user runs it.

mod common;
use common::{fails, hemicam, ok};

#[test]
fn stitches_projections_and_refuses_bad_frames() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    ok(&hemicam(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--samples",
            "1",
            "--pinhole",
            "--no-truth",
            "--out",
            "f",
        ],
        d,
    ));
    ok(&hemicam(
        &[
            "stitch", "--rig", "rig.toml", "--frames", "f", "--out", "pano.png",
        ],
        d,
    ));
    let p = image::open(d.join("pano.png")).unwrap();
    // Native: 2π·f_s wide, 360° × 70° of elevation (20° … 90°).
    assert_eq!(p.width(), 3396);
    assert!((p.height() as f64 - 3396.0 * 70.0 / 360.0).abs() <= 1.0);
    ok(&hemicam(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "f",
            "--projection",
            "fisheye",
            "--width",
            "400",
            "--out",
            "fish.png",
        ],
        d,
    ));
    ok(&hemicam(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "f",
            "--projection",
            "perspective",
            "--pitch",
            "40",
            "--width",
            "320",
            "--out",
            "p.png",
        ],
        d,
    ));
    fails(
        &hemicam(
            &[
                "stitch", "--rig", "rig.toml", "--frames", "f", "--width", "200000", "--out",
                "huge.png",
            ],
            d,
        ),
        &["GB"],
    );
    image::RgbImage::new(320, 240)
        .save(d.join("f/cam4.png"))
        .unwrap();
    fails(
        &hemicam(
            &[
                "stitch", "--rig", "rig.toml", "--frames", "f", "--out", "x.png",
            ],
            d,
        ),
        &["cam4", "320×240"],
    );
    std::fs::remove_file(d.join("f/cam4.png")).unwrap();
    fails(
        &hemicam(
            &[
                "stitch", "--rig", "rig.toml", "--frames", "f", "--out", "x.png",
            ],
            d,
        ),
        &["cam4"],
    );
    assert!(!d.join("x.png").exists() && !d.join("huge.png").exists());
}
