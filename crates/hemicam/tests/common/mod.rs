//! Helpers shared by the CLI integration tests: run the binary in a folder, and check
//! how it succeeded or failed.
#![allow(dead_code)] // each test file uses its own subset

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `hemicam ARGS` in `dir`.
pub fn hemicam(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hemicam"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("hemicam runs")
}

/// The prototype rig as `rig.toml` in `dir`, and its seven cameras' quick pinhole
/// renders of the lobby (one sample, no truth) in `dir/out`; `extra` adds `simulate`
/// options (`--frames 4` for a sequence).
pub fn rig_and_renders(dir: &Path, out: &str, extra: &[&str]) {
    ok(&hemicam(&["rig", "--out", "rig.toml"], dir));
    quick_renders(dir, out, extra);
}

/// Quick pinhole renders of the lobby (one sample, no truth) through `dir/rig.toml`
/// into `dir/out`; `extra` adds `simulate` options.
pub fn quick_renders(dir: &Path, out: &str, extra: &[&str]) {
    let mut args = vec![
        "simulate",
        "--rig",
        "rig.toml",
        "--samples",
        "1",
        "--pinhole",
        "--no-truth",
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    ok(&hemicam(&args, dir));
}

/// Pixels of two same-size images that differ by more than `by` in some channel.
pub fn pixels_differing(a: &image::RgbImage, b: &image::RgbImage, by: u8) -> usize {
    a.pixels()
        .zip(b.pixels())
        .filter(|(p, q)| p.0.iter().zip(q.0).any(|(x, y)| x.abs_diff(y) > by))
        .count()
}

/// Asserts success; returns stdout.
pub fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "hemicam failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Asserts failure with exactly one line on stderr that contains every `needles` and
/// does not say the same cause twice in a row.
pub fn fails(out: &Output, needles: &[&str]) {
    assert!(!out.status.success(), "expected failure, got success");
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "error is not one line: {err:?}");
    says_each_cause_once(lines[0]);
    for n in needles {
        assert!(err.contains(n), "error {err:?} does not mention {n:?}");
    }
}

/// Asserts that the error line `line` does not say the same cause twice in a row.
fn says_each_cause_once(line: &str) {
    let parts: Vec<&str> = line.split(": ").collect();
    assert!(
        parts.windows(2).all(|w| w[0] != w[1]),
        "error repeats a cause: {line:?}"
    );
}

/// A running `hemicam serve`, killed when dropped.
pub struct Server {
    pub child: std::process::Child,
    /// `http://127.0.0.1:PORT/`
    pub url: String,
    pub addr: std::net::SocketAddr,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `hemicam serve --addr 127.0.0.1:0 ARGS` in `dir` and waits for its address.
pub fn serve(args: &[&str], dir: &Path) -> Server {
    let mut all = vec!["serve", "--addr", "127.0.0.1:0"];
    all.extend_from_slice(args);
    spawn_server(&all, dir)
}

/// Starts `hemicam ARGS` (which serves HTTP) in `dir` and waits for the address it
/// prints.
pub fn spawn_server(args: &[&str], dir: &Path) -> Server {
    use std::io::BufRead;
    let mut child = Command::new(env!("CARGO_BIN_EXE_hemicam"))
        .args(args)
        .current_dir(dir)
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("hemicam serve starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            if let Some(i) = line.find("http://") {
                let rest = &line[i + 7..];
                let end = rest.find('/').unwrap_or(rest.len());
                let _ = tx.send(rest[..end].to_string());
            }
        }
    });
    let addr: std::net::SocketAddr = rx
        .recv_timeout(std::time::Duration::from_secs(60))
        .expect("serve prints its address")
        .parse()
        .unwrap();
    Server {
        child,
        url: format!("http://{addr}/"),
        addr,
    }
}

/// A minimal HTTP/1.1 request over loopback: (status, headers, body).
pub fn http(
    addr: std::net::SocketAddr,
    method: &str,
    path: &str,
    body: Option<&str>,
) -> (u16, String, Vec<u8>) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(std::time::Duration::from_secs(120)))
        .unwrap();
    let body = body.unwrap_or("");
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    // Headers, then the body by its Content-Length (servers may keep the connection
    // open), to the end of the stream otherwise.
    let mut all = Vec::new();
    let mut buf = [0u8; 65536];
    let split = loop {
        if let Some(p) = all.windows(4).position(|w| w == b"\r\n\r\n") {
            break p;
        }
        let n = s.read(&mut buf).expect("response");
        assert!(
            n > 0,
            "{method} {path}: connection closed before the headers"
        );
        all.extend_from_slice(&buf[..n]);
    };
    let head = String::from_utf8_lossy(&all[..split]).into_owned();
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let length = head.lines().find_map(|l| {
        let (k, v) = l.split_once(':')?;
        k.eq_ignore_ascii_case("content-length")
            .then(|| v.trim().parse::<usize>().ok())?
    });
    let mut payload = all[split + 4..].to_vec();
    match length {
        Some(n) => {
            while payload.len() < n {
                let k = s.read(&mut buf).expect("body");
                assert!(k > 0, "{method} {path}: body cut short");
                payload.extend_from_slice(&buf[..k]);
            }
            payload.truncate(n);
        }
        None => {
            s.read_to_end(&mut payload).expect("body");
        }
    }
    if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        payload = dechunk(&payload);
    }
    (status, head, payload)
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let Some(eol) = b.windows(2).position(|w| w == b"\r\n") else {
            return out;
        };
        let size_text = String::from_utf8_lossy(&b[..eol]);
        let size =
            usize::from_str_radix(size_text.split(';').next().unwrap().trim(), 16).unwrap_or(0);
        if size == 0 {
            return out;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + size]);
        b = &b[eol + 2 + size + 2..];
    }
}

/// Asserts failure at run time: progress lines may come first, the error is the last
/// line, one line, contains every `needles` and does not say the same cause twice in a
/// row.
pub fn fails_last(out: &Output, needles: &[&str]) {
    assert!(!out.status.success(), "expected failure, got success");
    let err = String::from_utf8_lossy(&out.stderr);
    let last = err
        .lines()
        .rfind(|l| !l.trim().is_empty())
        .unwrap_or_default();
    assert!(last.starts_with("hemicam: error: "), "{err:?}");
    assert_eq!(err.matches("hemicam: error").count(), 1, "{err:?}");
    says_each_cause_once(last);
    for n in needles {
        assert!(last.contains(n), "error {last:?} does not mention {n:?}");
    }
}

use serde_json::{json, Value};
use std::time::{Duration, Instant};

/// A chromedriver and one headless Chromium session (W3C WebDriver over HTTP).
pub struct Driver {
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

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn call(addr: std::net::SocketAddr, method: &str, path: &str, body: Option<Value>) -> Value {
    let text = body.map(|b| b.to_string());
    let (status, head, bytes) = http(addr, method, path, text.as_deref());
    let v: Value =
        serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{method} {path}: {e}: {head}"));
    assert_eq!(status, 200, "{method} {path}: {v}");
    v["value"].clone()
}

impl Driver {
    pub fn start() -> Driver {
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

    pub fn cmd(&self, method: &str, what: &str, body: Option<Value>) -> Value {
        call(
            self.addr,
            method,
            &format!("/session/{}/{what}", self.session),
            body,
        )
    }

    pub fn js(&self, script: &str) -> Value {
        self.cmd(
            "POST",
            "execute/sync",
            Some(json!({"script": script, "args": []})),
        )
    }

    /// Waits until `script` returns true.
    pub fn wait_for(&self, script: &str, what: &str) {
        let t = Instant::now();
        while self.js(script) != Value::Bool(true) {
            let state = self.js("return JSON.stringify(window.hemicam ? {mode: hemicam.mode, got: hemicam.framesReceived, drawn: hemicam.framesDrawn, error: hemicam.error} : {result: window.result, error: window.error})");
            assert!(
                t.elapsed() < Duration::from_secs(90),
                "timed out waiting for {what}: {state}"
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    /// The canvas as a 48 × 27 grid of RGB samples, read back from WebGL.
    pub fn samples(&self) -> Vec<[u8; 3]> {
        let v = self.js(
            "const c = document.querySelector('canvas');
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
    pub fn screenshot(&self, name: &str) {
        if let Ok(dir) = std::env::var("HEMICAM_SCREENSHOTS") {
            let png = self.cmd("GET", "screenshot", None);
            let bytes = base64_decode(png.as_str().expect("base64 PNG"));
            std::fs::write(format!("{dir}/viewer-{name}.png"), bytes).unwrap();
        }
    }

    pub fn click(&self, css: &str) {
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

pub fn base64_decode(s: &str) -> Vec<u8> {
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

/// Every file under `path` (relative path → bytes; a file is itself under the empty
/// path), or an empty map if it is missing: a folder's whole state, to compare.
pub fn snapshot(path: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    if path.is_file() {
        out.insert(PathBuf::new(), std::fs::read(path).unwrap());
    } else {
        walk(path, path, &mut out);
    }
    out
}

/// The names at the top of `dir`, sorted.
pub fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}
