//! `hemicam stitch --video`: streams in, panoramas out.

mod common;
use common::{fails, fails_last, hemicam, ok, rig_and_renders};

use std::path::Path;

/// A rig and a 4-frame sequence of the moving lobby in `d/seq`.
fn setup(d: &Path) {
    rig_and_renders(d, "seq", &["--frames", "4", "--fps", "10"]);
}

fn video(d: &Path, source: &str, out: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "stitch", "--rig", "rig.toml", "--video", source, "--width", "720", "--out", out,
    ];
    args.extend_from_slice(extra);
    hemicam(&args, d)
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn frame_folders_in_numbered_frames_out_equal_single_stitches() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d);
    ok(&video(d, "seq", "out", &[]));
    assert_eq!(
        files(&d.join("out")),
        ["000000.png", "000001.png", "000002.png", "000003.png"]
    );
    // Frame k of the video is exactly the single-frame stitch of the k-th frames.
    for k in [0usize, 3] {
        let single = d.join(format!("single{k}"));
        std::fs::create_dir_all(&single).unwrap();
        for c in 0..7 {
            std::fs::copy(
                d.join(format!("seq/cam{c}/{k:06}.png")),
                single.join(format!("cam{c}.png")),
            )
            .unwrap();
        }
        let out = format!("single{k}.png");
        ok(&hemicam(
            &[
                "stitch",
                "--rig",
                "rig.toml",
                "--frames",
                &format!("single{k}"),
                "--width",
                "720",
                "--out",
                &out,
            ],
            d,
        ));
        let a = image::open(d.join(&out)).unwrap().to_rgb8();
        let b = image::open(d.join(format!("out/{k:06}.png")))
            .unwrap()
            .to_rgb8();
        assert_eq!(a.dimensions(), b.dimensions());
        assert!(a == b, "video frame {k} differs from the single stitch");
    }
    // The sphere moves: the first and last panoramas differ.
    let a = image::open(d.join("out/000000.png")).unwrap().to_rgb8();
    let b = image::open(d.join("out/000003.png")).unwrap().to_rgb8();
    assert!(a != b);
    // JPEG frames carry the GPano XMP of an equirectangular panorama.
    ok(&video(
        d,
        "seq",
        "jpg",
        &["--format", "jpg", "--max-frames", "2"],
    ));
    assert_eq!(files(&d.join("jpg")), ["000000.jpg", "000001.jpg"]);
    let j = std::fs::read(d.join("jpg/000001.jpg")).unwrap();
    assert!(String::from_utf8_lossy(&j).contains("GPano:ProjectionType>equirectangular"));
    // The live simulator as a source.
    ok(&video(d, "sim:lobby", "live", &["--max-frames", "3"]));
    assert_eq!(files(&d.join("live")).len(), 3);
    // An output folder with files in it is not overwritten.
    fails(
        &video(d, "seq", "out", &[]),
        &["out", "already holds files"],
    );
}

#[test]
fn bad_sequences_name_the_camera_and_keep_what_was_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d);
    fails(&video(d, "missing", "o1", &[]), &["missing", "not found"]);
    fails(&video(d, "rig.toml", "o1", &[]), &["rig.toml", "folder"]);
    std::fs::create_dir_all(d.join("empty")).unwrap();
    fails(&video(d, "empty", "o1", &[]), &["empty", "cam0"]);
    fails(&video(d, "seq", "o.png", &[]), &["o.png", "folder"]);
    assert!(!d.join("o1").exists());

    // Different frame counts: every camera's count is named.
    std::fs::remove_file(d.join("seq/cam4/000003.png")).unwrap();
    fails(
        &video(d, "seq", "o2", &[]),
        &["different frame counts", "cam4 3", "cam0 4"],
    );
    assert!(
        !d.join("o2").exists(),
        "nothing written for a refused source"
    );

    // A frame of the wrong size in the middle: the error names camera and frame, and
    // the panoramas before it are complete files.
    std::fs::copy(d.join("seq/cam0/000002.png"), d.join("seq/cam4/000003.png")).unwrap();
    let small = image::RgbImage::new(320, 240);
    small.save(d.join("seq/cam5/000002.png")).unwrap();
    fails_last(
        &video(d, "seq", "o3", &[]),
        &["cam5", "frame 2", "320×240", "640×480", "kept"],
    );
    let written = files(&d.join("o3"));
    assert_eq!(written, ["000000.png", "000001.png"], "{written:?}");
    for f in &written {
        image::open(d.join("o3").join(f)).expect("a complete PNG");
    }
    // A grey frame (wrong channel count).
    image::GrayImage::new(640, 480)
        .save(d.join("seq/cam5/000002.png"))
        .unwrap();
    fails_last(&video(d, "seq", "o4", &[]), &["cam5", "channel"]);
}

#[test]
fn ctrl_c_finishes_the_frames_in_flight() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&hemicam(&["rig", "--out", "rig.toml"], d));
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_hemicam"))
        .args([
            "stitch",
            "--rig",
            "rig.toml",
            "--video",
            "sim:lobby",
            "--width",
            "720",
            "--out",
            "live",
        ])
        .current_dir(d)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for some frames, then interrupt as a terminal's Ctrl-C does.
    let t = std::time::Instant::now();
    while !d.join("live/000005.png").exists() {
        assert!(t.elapsed().as_secs() < 120, "no frames appeared");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("stopped by Ctrl-C"), "{err}");
    let written = files(&d.join("live"));
    assert!(written.len() >= 6);
    // Numbered without gaps, every one complete, no temporary files left.
    for (i, f) in written.iter().enumerate() {
        assert_eq!(f, &format!("{i:06}.png"));
        image::open(d.join("live").join(f)).expect("a complete PNG");
    }
}

#[test]
fn video_files_through_ffmpeg() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d);
    // Without ffmpeg on the PATH: a clear message naming it and how to get it, for
    // video files in and out.
    for (src, out) in [("seq", "o.mp4"), ("vids-none", "o6")] {
        if src == "vids-none" {
            std::fs::create_dir_all(d.join(src)).unwrap();
            std::fs::write(d.join(src).join("cam0.mp4"), b"").unwrap();
        }
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_hemicam"))
            .args(["stitch", "--rig", "rig.toml", "--video", src, "--out", out])
            .env("PATH", "")
            .current_dir(d)
            .output()
            .unwrap();
        fails(&o, &["ffmpeg is not installed", "apt install ffmpeg"]);
    }
    let have_ffmpeg = std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok();
    if !have_ffmpeg {
        eprintln!("ffmpeg not installed: checked the message only (.ci/run installs it)");
        return;
    }
    // Per-camera videos made from the frame folders, read back through ffmpeg.
    std::fs::create_dir_all(d.join("vids")).unwrap();
    for c in 0..7 {
        let s = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-framerate", "10", "-i"])
            .arg(format!("seq/cam{c}/%06d.png"))
            .args(["-c:v", "ffv1"])
            .arg(format!("vids/cam{c}.mkv"))
            .current_dir(d)
            .status()
            .unwrap();
        assert!(s.success());
    }
    ok(&video(d, "vids", "from-video", &[]));
    ok(&video(d, "seq", "from-frames", &[]));
    // ffv1 is lossless: the same panoramas as from the frame folders.
    for f in files(&d.join("from-frames")) {
        let a = image::open(d.join("from-frames").join(&f))
            .unwrap()
            .to_rgb8();
        let b = image::open(d.join("from-video").join(&f))
            .unwrap()
            .to_rgb8();
        assert!(a == b, "{f} differs when read through ffmpeg");
    }
    // A video file out; it appears only once finished.
    ok(&video(d, "seq", "pano.mkv", &[]));
    let probe = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-show_entries",
            "stream=width,nb_read_frames",
            "-of",
            "csv=p=0",
            "pano.mkv",
        ])
        .current_dir(d)
        .output()
        .unwrap();
    // (csv adds an empty field for the stream's spherical side data.)
    let text = String::from_utf8_lossy(&probe.stdout);
    let fields: Vec<&str> = text.trim().split(',').take(2).collect();
    assert_eq!(fields, ["720", "4"], "{text}");
    fails(&video(d, "seq", "pano.mkv", &[]), &["pano.mkv", "exists"]);
    // 360° video: MP4, MKV and WebM carry the spherical mapping, read back by ffprobe
    // (an independent reader): equirectangular, monoscopic, and bounds that leave out
    // the sphere below the rig's field (in pixels of the full 720 × 360 sphere).
    for ext in ["mp4", "mkv", "webm"] {
        let name = format!("sphere.{ext}");
        ok(&video(d, "seq", &name, &[]));
        let probe = std::process::Command::new("ffprobe")
            .args(["-v", "error", "-show_streams", "-of", "json", &name])
            .current_dir(d)
            .output()
            .unwrap();
        let json: serde_json::Value = serde_json::from_slice(&probe.stdout).unwrap();
        let s = &json["streams"][0];
        let height = s["height"].as_u64().unwrap();
        let side = s["side_data_list"].as_array().expect("side data");
        let map = side
            .iter()
            .find(|x| x["side_data_type"] == "Spherical Mapping")
            .unwrap_or_else(|| panic!("{name}: no spherical mapping in {side:?}"));
        assert!(
            map["projection"]
                .as_str()
                .unwrap()
                .contains("equirectangular"),
            "{name}: {map}"
        );
        assert_eq!(map["bound_top"], 0, "{name}: {map}");
        assert_eq!(map["bound_left"], 0, "{name}: {map}");
        assert_eq!(map["bound_right"], 0, "{name}: {map}");
        assert_eq!(
            map["bound_bottom"].as_u64(),
            Some(360 - height),
            "{name}: {map}"
        );
        assert!(
            side.iter()
                .any(|x| x["side_data_type"] == "Stereo 3D" && x["type"] == "2D"),
            "{name}: {side:?}"
        );
    }
    // A perspective view is not a sphere: no mapping.
    ok(&video(
        d,
        "seq",
        "view.mp4",
        &["--projection", "perspective"],
    ));
    let probe = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-show_streams", "-of", "json", "view.mp4"])
        .current_dir(d)
        .output()
        .unwrap();
    assert!(!String::from_utf8_lossy(&probe.stdout).contains("Spherical"));
    // ffmpeg exiting early (it cannot open the output): said, non-zero exit.
    fails_last(
        &video(d, "seq", "nodir/pano.mkv", &[]),
        &["ffmpeg", "nodir/pano.mkv", "after"],
    );
    // A camera's video with fewer frames: the counts are named.
    let s = std::process::Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-framerate",
            "10",
            "-i",
            "seq/cam2/%06d.png",
            "-frames:v",
            "2",
            "-c:v",
            "ffv1",
            "vids/cam2.mkv",
        ])
        .current_dir(d)
        .status()
        .unwrap();
    assert!(s.success());
    fails(
        &video(d, "vids", "o5", &[]),
        &["different frame counts", "cam2 2"],
    );
}
