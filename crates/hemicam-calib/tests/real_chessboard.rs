//! Intrinsics on real photographs, against OpenCV 5.1's `calibrateCamera` on the same
//! 13 images (data/README.md): RMS 0.408 px, fx 536.07, fy 536.01, cx 342.37, cy 235.53.

use hemicam_calib::corners::find_chessboard;
use hemicam_calib::intrinsics::{calibrate, Board};
use hemicam_core::image::Image;

fn load(path: &std::path::Path) -> Image<u8> {
    let g = image::open(path).unwrap().into_luma8();
    Image {
        width: g.width(),
        height: g.height(),
        data: g.into_raw(),
    }
}

#[test]
fn thirteen_real_views_match_opencv() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/chessboard");
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    assert_eq!(paths.len(), 13);
    let views: Vec<_> = paths
        .iter()
        .map(|p| find_chessboard(&load(p), 9, 6).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .collect();
    let board = Board {
        cols: 9,
        rows: 6,
        square_mm: 25.0,
    };
    let cal = calibrate(640, 480, &board, &views).unwrap();
    let k = cal.intrinsics;
    println!(
        "views {} rms {:.4} fx {:.3} fy {:.3} cx {:.3} cy {:.3} dist {:?} rejected {:?}",
        cal.views_used.len(),
        cal.rms_px,
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        k.dist.to_array(),
        cal.rejected
    );
    assert_eq!(cal.views_used.len(), 13, "rejected {:?}", cal.rejected);
    assert!(cal.rms_px <= 0.42, "RMS {}", cal.rms_px);
    assert!((k.fx / 536.1 - 1.0).abs() < 0.01 && (k.fy / 536.1 - 1.0).abs() < 0.01);
    assert!((k.cx - 342.4).abs() < 3.0 && (k.cy - 235.5).abs() < 3.0);
}
