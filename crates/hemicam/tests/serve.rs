//! `hemicam serve`: the API over loopback, with the live simulator as the source.

mod common;
use common::*;

use std::io::{BufRead, BufReader, Read, Write};
use std::time::Duration;

fn decode(jpeg: &[u8]) -> image::RgbImage {
    image::load_from_memory(jpeg).expect("a JPEG").to_rgb8()
}

#[test]
fn serve_api_streams_the_live_panorama() {
    let d = tempfile::tempdir().unwrap();
    let server = serve(&["--stream-width", "1024"], d.path());
    let (status, head, rig) = http(server.addr, "GET", "/api/rig", None);
    assert_eq!(status, 200, "{head}");
    let rig: serde_json::Value = serde_json::from_slice(&rig).unwrap();
    assert_eq!(rig["cells"].as_array().unwrap().len(), 7);
    assert_eq!(rig["panorama"]["stream_width"], 1024);
    let (sw, sh) = (
        rig["panorama"]["stream_width"].as_u64().unwrap() as u32,
        rig["panorama"]["stream_height"].as_u64().unwrap() as u32,
    );
    // The native panorama is wider than the stream, at the native height ratio.
    let (pw, ph) = (
        rig["panorama"]["width"].as_u64().unwrap(),
        rig["panorama"]["height"].as_u64().unwrap(),
    );
    assert!(pw > 3000 && (sh as f64 - 1024.0 * ph as f64 / pw as f64).abs() <= 1.0);

    // Two frames of the live stream: newer frames differ (the sphere orbits).
    let (status, head, a) = http(server.addr, "GET", "/api/frame.jpg", None);
    assert_eq!(status, 200, "{head}");
    let seq: u64 = head
        .lines()
        .find_map(|l| l.strip_prefix("X-Frame-Seq: "))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let (status, _, b) = http(
        server.addr,
        "GET",
        &format!("/api/frame.jpg?after={}", seq + 10),
        None,
    );
    assert_eq!(status, 200);
    let (ia, ib) = (decode(&a), decode(&b));
    assert_eq!(ia.dimensions(), (sw, sh));
    let differ = pixels_differing(&ia, &ib, 40);
    assert!(
        differ > 200,
        "frames 11 apart differ in only {differ} pixels"
    );
    // Not blank: the lobby's stripes span the whole range.
    let lum: Vec<u8> = ia.pixels().map(|p| p.0[1]).collect();
    assert!(lum.iter().any(|&v| v < 40) && lum.iter().any(|&v| v > 200));

    // MJPEG: two parts, each a JPEG, in order (the body is chunked: HTTP/1.1 with no
    // length).
    let mut s = std::net::TcpStream::connect(server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    s.write_all(b"GET /api/stream.mjpg HTTP/1.1\r\nHost: t\r\n\r\n")
        .unwrap();
    let mut r = BufReader::new(s);
    let mut line = String::new();
    r.read_line(&mut line).unwrap();
    assert!(line.contains("200"), "{line}");
    let mut head = String::new();
    while line != "\r\n" {
        line.clear();
        r.read_line(&mut line).unwrap();
        head.push_str(&line);
    }
    let head = head.to_ascii_lowercase();
    assert!(
        head.contains("content-type: multipart/x-mixed-replace"),
        "{head}"
    );
    assert!(head.contains("transfer-encoding: chunked"), "{head}");
    let mut r = BufReader::new(hemicam_live::load::Chunked::new(r));
    let mut seqs = Vec::new();
    while seqs.len() < 2 {
        line.clear();
        r.read_line(&mut line).unwrap();
        if let Some(v) = line.strip_prefix("X-Frame-Seq: ") {
            seqs.push(v.trim().parse::<u64>().unwrap());
        }
        if let Some(v) = line.strip_prefix("Content-Length: ") {
            let n: usize = v.trim().parse().unwrap();
            let mut skip = String::new();
            // X-Frame-Seq and the blank line come first.
            while skip != "\r\n" {
                skip.clear();
                r.read_line(&mut skip).unwrap();
                if let Some(v) = skip.strip_prefix("X-Frame-Seq: ") {
                    seqs.push(v.trim().parse::<u64>().unwrap());
                }
            }
            let mut body = vec![0u8; n];
            r.read_exact(&mut body).unwrap();
            assert_eq!(&body[..2], &[0xFF, 0xD8], "a part is not a JPEG");
        }
    }
    assert!(seqs[1] > seqs[0], "{seqs:?}");

    // HEAD: the headers of GET, no body; and the connection is kept for the next
    // request.
    let mut s = std::net::TcpStream::connect(server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    s.write_all(b"HEAD /api/rig HTTP/1.1\r\nHost: t\r\n\r\nGET /api/rig HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n")
        .unwrap();
    let mut both = Vec::new();
    s.read_to_end(&mut both).unwrap();
    let both = String::from_utf8_lossy(&both);
    let replies: Vec<&str> = both.split("HTTP/1.1 ").filter(|r| !r.is_empty()).collect();
    assert_eq!(replies.len(), 2, "{both}");
    let length = |reply: &str| -> usize {
        reply
            .lines()
            .find_map(|l| l.strip_prefix("Content-Length: "))
            .unwrap_or_else(|| panic!("{reply}"))
            .trim()
            .parse()
            .unwrap()
    };
    assert!(
        replies[0].starts_with("200") && replies[0].ends_with("\r\n\r\n"),
        "HEAD sent a body: {}",
        replies[0]
    );
    assert_eq!(length(replies[0]), length(replies[1]));
    assert!(replies[1].contains("\"cells\""), "{}", replies[1]);

    // Stats see the stitcher running and the stream client.
    let (_, _, stats) = http(server.addr, "GET", "/api/stats", None);
    let stats: serde_json::Value = serde_json::from_slice(&stats).unwrap();
    assert!(stats["frames"].as_u64().unwrap() > 10, "{stats}");
    assert!(stats["frames_per_s"].as_f64().unwrap() > 1.0, "{stats}");
    assert!(stats["exposure_gains"].is_null(), "not tracking: {stats}");
    drop(r);

    // Only its own assets and the API; GET only.
    let (status, _, page) = http(server.addr, "GET", "/", None);
    assert_eq!(status, 200);
    assert!(String::from_utf8_lossy(&page).contains("viewer.js"));
    assert_eq!(http(server.addr, "GET", "/viewer.js", None).0, 200);
    assert_eq!(http(server.addr, "GET", "/../Cargo.toml", None).0, 404);
    assert_eq!(http(server.addr, "GET", "/etc/passwd", None).0, 404);
    assert_eq!(http(server.addr, "POST", "/api/rig", Some("{}")).0, 405);
}

#[test]
fn serve_refuses_bad_sources_in_one_line() {
    let d = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let mut all = vec!["serve", "--addr", "127.0.0.1:0"];
        all.extend_from_slice(args);
        hemicam(&all, d.path())
    };
    fails(&run(&["--source", "nowhere"]), &["nowhere", "not found"]);
    fails(
        &run(&["--source", "sim:builtin:mirror-light"]),
        &["ordinary scenes"],
    );
    fails(&run(&["--fps", "0"]), &["--fps"]);
    fails(
        &hemicam(&["serve", "--addr", "256.1.1.1:80"], d.path()),
        &["--addr", "256.1.1.1:80"],
    );
}

#[test]
fn clients_share_the_stream_and_a_stalled_one_is_dropped() {
    // The bounded load test, small: every client gets frames, none errs, memory stays
    // put, and the client that stops reading is dropped.
    let d = tempfile::tempdir().unwrap();
    let out = ok(&hemicam(
        &[
            "bench",
            "serve",
            "--clients",
            "8",
            "--seconds",
            "6",
            "--stream-width",
            "2048",
            "--json",
        ],
        d.path(),
    ));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["client_errors"], 0, "{v}");
    assert!(v["client_frames_per_s_min"].as_f64().unwrap() > 1.0, "{v}");
    assert!(
        v["frames_per_s_with_clients"].as_f64().unwrap() > 1.0,
        "{v}"
    );
    assert_eq!(v["stalled_client_dropped"], true, "{v}");
    assert_eq!(
        v["stream_clients_during_load"], 8,
        "the stalled client is gone: {v}"
    );
    let grown = v["rss_mb_with_clients"].as_f64().unwrap() - v["rss_mb_alone"].as_f64().unwrap();
    assert!(grown < 64.0, "memory grew by {grown:.0} MB: {v}");
}

#[test]
fn stitch_video_streams_frame_folders_to_the_live_server() {
    // `stitch --video DIR --out http://…`: the server as a sink, the folder played in a
    // loop at --fps.
    let d = tempfile::tempdir().unwrap();
    rig_and_renders(d.path(), "seq", &["--frames", "3"]);
    let server = spawn_server(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--video",
            "seq",
            "--stream-width",
            "800",
            "--out",
            "http://127.0.0.1:0",
        ],
        d.path(),
    );
    let (_, _, rig) = http(server.addr, "GET", "/api/rig", None);
    let rig: serde_json::Value = serde_json::from_slice(&rig).unwrap();
    assert_eq!(rig["panorama"]["stream_width"], 800);
    // More frames than the folder holds: it loops.
    let (status, head, jpeg) = http(server.addr, "GET", "/api/frame.jpg?after=5", None);
    assert_eq!(status, 200, "{head}");
    assert_eq!(decode(&jpeg).width(), 800);
}

#[test]
fn serve_tracks_exposure_and_reports_the_gains() {
    let d = tempfile::tempdir().unwrap();
    // A rig whose cameras disagree (the simulator records the models it rendered).
    ok(&hemicam(&["rig", "--out", "rig.toml"], d.path()));
    ok(&hemicam(
        &[
            "simulate",
            "--rig",
            "rig.toml",
            "--photometric-jitter",
            "--seed",
            "5",
            "--cameras",
            "0",
            "--samples",
            "1",
            "--pinhole",
            "--no-truth",
            "--out",
            "j",
        ],
        d.path(),
    ));
    let server = serve(
        &[
            "--rig",
            "j/rig-actual.toml",
            "--track-exposure",
            "--stream-width",
            "512",
        ],
        d.path(),
    );
    // Wait for a dozen frames, then read the gains: the live simulator renders the
    // rig's own models, which the stitcher undoes, so what is left to track is ~1.
    let (_, head, _) = http(server.addr, "GET", "/api/frame.jpg?after=12", None);
    assert!(head.contains("200"), "{head}");
    let (_, _, stats) = http(server.addr, "GET", "/api/stats", None);
    let stats: serde_json::Value = serde_json::from_slice(&stats).unwrap();
    let gains = stats["exposure_gains"]
        .as_array()
        .unwrap_or_else(|| panic!("{stats}"));
    assert_eq!(gains.len(), 7);
    for g in gains {
        for c in g.as_array().unwrap() {
            let c = c.as_f64().unwrap();
            assert!((c - 1.0).abs() < 0.03, "{stats}");
        }
    }
}
