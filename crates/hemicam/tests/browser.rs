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
use std::time::{Duration, Instant};

struct Driver {
    child: std::process::Child,
    addr: std::net::SocketAddr,
    session: String,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = http(
            self.addr,
            "DELETE",
            &format!("/session/{}", self.session),
            None,
        );
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn call(addr: std::net::SocketAddr, method: &str, path: &str, body: Option<Value>) -> Value {
    let text = body.map(|b| b.to_string());
    let (status, head, bytes) = http(addr, method, path, text.as_deref());
    let v: Value =
        serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{method} {path}: {e}: {head}"));
    assert_eq!(status, 200, "{method} {path}: {v}");
    v["value"].clone()
}

impl Driver {
    fn start() -> Driver {
        let driver = std::env::var("CHROMEDRIVER").unwrap_or_else(|_| "chromedriver".into());
        let port = free_port();
        let child = std::process::Command::new(&driver)
            .arg(format!("--port={port}"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap_or_else(|e| {
                panic!("{driver}: {e} (install Debian's chromium and chromium-driver)")
            });
        let addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
        let t = Instant::now();
        while std::net::TcpStream::connect(addr).is_err() {
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "chromedriver did not start"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let binary = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": binary,
                "args": ["--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                         "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                         "--window-size=1200,700", "--hide-scrollbars"]
            }
        }}});
        let v = call(addr, "POST", "/session", Some(caps));
        let session = v["sessionId"].as_str().expect("session id").to_string();
        Driver {
            child,
            addr,
            session,
        }
    }

    fn cmd(&self, method: &str, what: &str, body: Option<Value>) -> Value {
        call(
            self.addr,
            method,
            &format!("/session/{}/{what}", self.session),
            body,
        )
    }

    fn js(&self, script: &str) -> Value {
        self.cmd(
            "POST",
            "execute/sync",
            Some(json!({"script": script, "args": []})),
        )
    }

    /// Waits until `script` returns true.
    fn wait_for(&self, script: &str, what: &str) {
        let t = Instant::now();
        while self.js(script) != Value::Bool(true) {
            let state = self.js("return JSON.stringify({mode: hemicam.mode, got: hemicam.framesReceived, drawn: hemicam.framesDrawn, error: hemicam.error, info: document.getElementById('info').textContent})");
            assert!(
                t.elapsed() < Duration::from_secs(90),
                "timed out waiting for {what}: {state}"
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    /// The canvas as a 48 × 27 grid of RGB samples, read back from WebGL.
    fn samples(&self) -> Vec<[u8; 3]> {
        let v = self.js(
            "const c = document.getElementById('view');
             const g = c.getContext('webgl2');
             const px = new Uint8Array(4);
             const out = [];
             for (let j = 0; j < 27; j++) for (let i = 0; i < 48; i++) {
               g.readPixels(Math.floor((i + 0.5) * c.width / 48), Math.floor((j + 0.5) * c.height / 27), 1, 1, g.RGBA, g.UNSIGNED_BYTE, px);
               out.push([px[0], px[1], px[2]]);
             }
             return out;",
        );
        v.as_array()
            .expect("samples")
            .iter()
            .map(|p| {
                let a = p.as_array().unwrap();
                [0, 1, 2].map(|k| a[k].as_u64().unwrap() as u8)
            })
            .collect()
    }

    /// Saves a screenshot as DIR/viewer-NAME.png when HEMICAM_SCREENSHOTS=DIR.
    fn screenshot(&self, name: &str) {
        if let Ok(dir) = std::env::var("HEMICAM_SCREENSHOTS") {
            let png = self.cmd("GET", "screenshot", None);
            let bytes = base64_decode(png.as_str().expect("base64 PNG"));
            std::fs::write(format!("{dir}/viewer-{name}.png"), bytes).unwrap();
        }
    }

    fn click(&self, css: &str) {
        let el = self.cmd(
            "POST",
            "element",
            Some(json!({"using": "css selector", "value": css})),
        );
        let id = el["element-6066-11e4-a52e-4f735466cecf"]
            .as_str()
            .expect("element")
            .to_string();
        self.cmd("POST", &format!("element/{id}/click"), Some(json!({})));
    }
}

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
    let (_, _, a) = http(server.addr, "GET", "/api/frame.jpg", None);
    let (_, _, b) = http(
        server.addr,
        "GET",
        &format!("/api/frame.jpg?after={}", seq0 + 15),
        None,
    );
    let (ia, ib) = (
        image::load_from_memory(&a).unwrap().to_rgb8(),
        image::load_from_memory(&b).unwrap().to_rgb8(),
    );
    let moved = ia
        .pixels()
        .zip(ib.pixels())
        .filter(|(p, q)| p.0.iter().zip(q.0).any(|(x, y)| x.abs_diff(y) > 40))
        .count();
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

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        _ => 63,
    };
    let clean: Vec<u8> = s
        .bytes()
        .filter(|&c| c != b'=' && !c.is_ascii_whitespace())
        .collect();
    let mut out = Vec::with_capacity(clean.len() * 3 / 4);
    for chunk in clean.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| val(c) as u32).collect();
        let n = v.iter().fold(0u32, |acc, &x| acc << 6 | x) << (6 * (4 - v.len()));
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..v.len() - 1]);
    }
    out
}
