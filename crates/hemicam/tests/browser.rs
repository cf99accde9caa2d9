//! End to end in a real browser: `hemicam serve` with the live simulator, the viewer
//! opened in headless Chromium through chromedriver (W3C WebDriver over HTTP).
//!
//! Needs Debian's `chromium` and `chromium-driver` (`.ci/run` installs them), so it is
//! ignored by a plain `cargo test`; run it with
//! `cargo test -p hemicam --test browser -- --ignored`. Set HEMICAM_SCREENSHOTS=DIR to
//! keep a screenshot of every view there.

mod common;
use common::*;

use serde_json::{json, Value};
use std::time::Duration;

/// Spread of luminance over the samples: a blank or flat canvas has none.
fn spread(s: &[[u8; 3]]) -> f64 {
    let l: Vec<f64> = s.iter().map(|p| p[1] as f64).collect();
    let mean = l.iter().sum::<f64>() / l.len() as f64;
    (l.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / l.len() as f64).sqrt()
}

/// Fraction of samples that changed by more than 30 levels.
fn changed(a: &[[u8; 3]], b: &[[u8; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .filter(|(p, q)| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > 30))
        .count() as f64
        / a.len() as f64
}

#[test]
#[ignore = "needs chromium and chromium-driver; .ci/run runs it"]
fn viewer_shows_the_live_panorama_and_follows_the_mouse() {
    let d = tempfile::tempdir().unwrap();
    let server = serve(&[], d.path());
    let driver = Driver::start();
    driver.cmd("POST", "url", Some(json!({"url": server.url})));
    driver.wait_for(
        "return !!window.hemicam && hemicam.error === null && hemicam.framesReceived >= 3 && hemicam.framesDrawn >= 3",
        "the first frames",
    );
    assert_eq!(driver.js("return hemicam.error"), Value::Null);
    // Chromium plays the compressed stream (H.264 through Media Source Extensions).
    assert_eq!(driver.js("return hemicam.transport"), json!("h264"));

    // A panorama, not a blank canvas.
    let before = driver.samples();
    assert!(
        spread(&before) > 25.0,
        "canvas looks blank: spread {:.1}",
        spread(&before)
    );

    // The live stream: two frames received by the page differ in sequence, and the
    // server's two latest frames differ in content.
    let seq0 = driver.js("return hemicam.seq").as_u64().unwrap();
    driver.wait_for(
        &format!("return hemicam.seq > {}", seq0 + 5),
        "newer frames",
    );
    // The server sees the page's H.264 client and what it is sent per second.
    let (_, _, body) = http(server.addr, "GET", "/api/stats", None);
    let stats: Value = serde_json::from_slice(&body).unwrap();
    let clients = stats["clients"].as_array().expect("clients");
    let h264: Vec<&Value> = clients.iter().filter(|c| c["kind"] == "h264").collect();
    assert_eq!(h264.len(), 1, "{stats:#}");
    let rate = h264[0]["bytes_per_s"].as_f64().unwrap();
    assert!(rate > 1000.0, "h264 client gets {rate} B/s");
    eprintln!(
        "viewer: {} {}",
        driver.js("return document.getElementById('info').textContent"),
        driver.js(
            "const q = hemicam.videoQuality(); return [q.totalVideoFrames, q.droppedVideoFrames]"
        )
    );
    let page_bytes = driver.js("return hemicam.videoBytes").as_f64().unwrap();
    assert!(
        page_bytes > 10_000.0,
        "the page received {page_bytes} bytes"
    );
    // Two of the server's frames ten apart (counted from the first one's own sequence
    // number: the page may lag the server).
    let (_, head, a) = http(server.addr, "GET", "/api/frame.jpg", None);
    let seq_a: u64 = head
        .lines()
        .find_map(|l| l.strip_prefix("X-Frame-Seq: "))
        .expect("X-Frame-Seq")
        .trim()
        .parse()
        .unwrap();
    let (_, _, b) = http(
        server.addr,
        "GET",
        &format!("/api/frame.jpg?after={}", seq_a + 10),
        None,
    );
    let (ia, ib) = (
        image::load_from_memory(&a).unwrap().to_rgb8(),
        image::load_from_memory(&b).unwrap().to_rgb8(),
    );
    let moved = pixels_differing(&ia, &ib, 40);
    assert!(
        moved > 200,
        "the stream's frames do not change: {moved} pixels"
    );

    // Dragging turns the view: the yaw changes and most of the picture with it.
    let yaw0 = driver.js("return hemicam.yaw").as_f64().unwrap();
    let el = driver.cmd(
        "POST",
        "element",
        Some(json!({"using": "css selector", "value": "#view"})),
    );
    let origin =
        json!({"element-6066-11e4-a52e-4f735466cecf": el["element-6066-11e4-a52e-4f735466cecf"]});
    driver.cmd(
        "POST",
        "actions",
        Some(json!({"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"},
            "actions": [
                {"type": "pointerMove", "duration": 0, "origin": origin, "x": 0, "y": 0},
                {"type": "pointerDown", "button": 0},
                {"type": "pointerMove", "duration": 300, "origin": "pointer", "x": 300, "y": 40},
                {"type": "pointerUp", "button": 0}
            ]}]})),
    );
    let yaw1 = driver.js("return hemicam.yaw").as_f64().unwrap();
    assert!(
        (yaw1 - yaw0).abs() > 10.0,
        "drag did not turn the view: yaw {yaw0} → {yaw1}"
    );
    let drawn = driver.js("return hemicam.framesDrawn").as_u64().unwrap();
    driver.wait_for(
        &format!("return hemicam.framesDrawn > {}", drawn + 2),
        "a redraw",
    );
    let after = driver.samples();
    let c = changed(&before, &after);
    assert!(
        c > 0.3,
        "dragging changed only {:.0} % of the view",
        100.0 * c
    );

    // Every mode draws a picture of its own; the cell overlay changes it.
    let mut views = vec![after];
    for mode in ["fisheye", "equirect", "pyramid"] {
        driver.click(&format!("button[data-mode={mode}]"));
        let drawn = driver.js("return hemicam.framesDrawn").as_u64().unwrap();
        driver.wait_for(
            &format!(
                "return hemicam.mode === '{mode}' && hemicam.framesDrawn > {}",
                drawn + 2
            ),
            mode,
        );
        let s = driver.samples();
        driver.screenshot(mode);
        assert!(spread(&s) > 20.0, "{mode} view looks blank");
        for v in &views {
            assert!(changed(v, &s) > 0.2, "{mode} looks like the previous view");
        }
        views.push(s);
    }
    driver.click("button[data-mode=fisheye]");
    let plain = {
        let drawn = driver.js("return hemicam.framesDrawn").as_u64().unwrap();
        driver.wait_for(
            &format!("return hemicam.framesDrawn > {}", drawn + 2),
            "fisheye",
        );
        driver.samples()
    };
    driver.click("#cells");
    let drawn = driver.js("return hemicam.framesDrawn").as_u64().unwrap();
    driver.wait_for(
        &format!(
            "return hemicam.cells && hemicam.framesDrawn > {}",
            drawn + 2
        ),
        "the overlay",
    );
    let overlaid = driver.samples();
    assert!(
        changed(&plain, &overlaid) > 0.1,
        "the cell overlay changes nothing"
    );

    driver.screenshot("fisheye-cells");
    driver.click("#cells");
    driver.click("button[data-mode=perspective]");
    std::thread::sleep(Duration::from_millis(500));
    driver.screenshot("perspective");
}

#[test]
#[ignore = "needs chromium and chromium-driver; .ci/run runs it"]
fn viewer_falls_back_to_jpeg() {
    let d = tempfile::tempdir().unwrap();
    let server = serve(&[], d.path());
    let driver = Driver::start();
    driver.cmd(
        "POST",
        "url",
        Some(json!({"url": format!("{}?jpeg", server.url)})),
    );
    driver.wait_for(
        "return !!window.hemicam && hemicam.error === null && hemicam.framesReceived >= 3",
        "the first frames",
    );
    assert_eq!(driver.js("return hemicam.transport"), json!("jpeg"));
    let seq0 = driver.js("return hemicam.seq").as_u64().unwrap();
    driver.wait_for(
        &format!("return hemicam.seq > {}", seq0 + 5),
        "newer frames",
    );
    assert!(spread(&driver.samples()) > 25.0, "canvas looks blank");
    std::thread::sleep(Duration::from_secs(3));
    eprintln!(
        "viewer: {}",
        driver.js("return document.getElementById('info').textContent")
    );
}
