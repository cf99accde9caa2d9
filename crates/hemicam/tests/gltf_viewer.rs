//! `stitch --projection pyramid --out pyramid.glb` checked by other people's tools: the
//! Khronos glTF validator, and three.js's GLTFLoader rendering it in headless Chromium.
//!
//! Needs node with `tools/gltf-viewer`'s packages (`npm ci` there) and Debian's chromium
//! and chromium-driver; `.ci/run` provides them. Run with
//! `cargo test -p hemicam --test gltf_viewer -- --ignored`.

mod common;
use common::*;

use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

fn tools() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/gltf-viewer")
}

/// Serves `/` (view.html), `/model.glb` and `/node_modules/…` of tools/gltf-viewer.
fn file_server(glb: PathBuf) -> std::net::SocketAddr {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let root = tools().canonicalize().unwrap();
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut s) = stream else { continue };
            let (root, glb) = (root.clone(), glb.clone());
            std::thread::spawn(move || {
                let mut line = String::new();
                let mut r = BufReader::new(s.try_clone().unwrap());
                if r.read_line(&mut line).is_err() {
                    return;
                }
                loop {
                    let mut h = String::new();
                    if r.read_line(&mut h).unwrap_or(0) == 0 || h == "\r\n" {
                        break;
                    }
                }
                let path = line.split_whitespace().nth(1).unwrap_or("/");
                let path = path.split('?').next().unwrap();
                let file = match path {
                    "/" => Some(root.join("view.html")),
                    "/model.glb" => Some(glb),
                    p if p.starts_with("/node_modules/") && !p.contains("..") => {
                        Some(root.join(&p[1..]))
                    }
                    _ => None,
                };
                let body = file.and_then(|f| std::fs::read(&f).ok().map(|b| (f, b)));
                let reply = match &body {
                    Some((f, b)) => {
                        let ctype = match f.extension().and_then(|e| e.to_str()) {
                            Some("html") => "text/html",
                            Some("js") => "text/javascript",
                            Some("glb") => "model/gltf-binary",
                            _ => "application/octet-stream",
                        };
                        let mut v = format!(
                            "HTTP/1.1 200 OK\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                            b.len()
                        )
                        .into_bytes();
                        v.extend_from_slice(b);
                        v
                    }
                    None => {
                        b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
                            .to_vec()
                    }
                };
                let _ = s.write_all(&reply);
            });
        }
    });
    addr
}

#[test]
#[ignore = "needs node, tools/gltf-viewer's packages, chromium and chromium-driver; .ci/run runs it"]
fn pyramid_glb_passes_the_validator_and_renders_in_three_js() {
    assert!(
        tools().join("node_modules/three").is_dir()
            && tools().join("node_modules/gltf-validator").is_dir(),
        "run `npm ci` in tools/gltf-viewer first (.ci/run does)"
    );
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    rig_and_renders(d, "f", &[]);
    ok(&hemicam(
        &[
            "stitch",
            "--rig",
            "rig.toml",
            "--frames",
            "f",
            "--projection",
            "pyramid",
            "--out",
            "pyramid.glb",
        ],
        d,
    ));
    let glb = d.join("pyramid.glb");

    // The reference validator: no errors, no warnings, the hexagon and six trapezoids.
    let out = std::process::Command::new("node")
        .arg(tools().join("validate.mjs"))
        .arg(&glb)
        .output()
        .expect("node runs");
    let report: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("validator: {e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert!(out.status.success(), "glTF validator: {report}");
    assert_eq!(report["errors"], 0, "{report}");
    assert_eq!(report["warnings"], 0, "{report}");
    assert!(
        report["triangles"].as_u64().unwrap() >= 4 + 6 * 2,
        "{report}"
    );

    // three.js loads and draws it.
    let addr = file_server(glb);
    let driver = Driver::start();
    driver.cmd(
        "POST",
        "url",
        Some(json!({"url": format!("http://{addr}/")})),
    );
    driver.wait_for(
        "return window.result !== null || window.error !== null",
        "three.js",
    );
    assert_eq!(driver.js("return window.error"), Value::Null);
    let r = driver.js("return window.result");
    assert!(r["meshes"].as_u64().unwrap() >= 1, "{r}");
    // The atlas: 4 × 2 tiles of 640 × 480; the hexagon and six trapezoids as triangles.
    assert_eq!(
        (r["textureWidth"].as_u64(), r["textureHeight"].as_u64()),
        (Some(2560), Some(960)),
        "{r}"
    );
    assert!(r["triangles"].as_u64().unwrap() >= 4 + 6 * 2, "{r}");
    let s = driver.samples();
    let lum: Vec<f64> = s.iter().map(|p| p[1] as f64).collect();
    let mean = lum.iter().sum::<f64>() / lum.len() as f64;
    let spread = (lum.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / lum.len() as f64).sqrt();
    // The background is flat grey 0x22; the textured pyramid covers part of the view.
    let covered = s
        .iter()
        .filter(|p| p.iter().any(|&c| c.abs_diff(0x22) > 12))
        .count();
    assert!(
        spread > 20.0,
        "the rendering looks blank: spread {spread:.1}"
    );
    assert!(
        covered > s.len() / 10,
        "the pyramid covers only {covered} of {} samples",
        s.len()
    );
    driver.screenshot("gltf-three");
}
