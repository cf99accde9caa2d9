//! The live server: the latest panorama for any number of browsers.
//!
//! The pipeline's sink ([`ServerSink`]) shrinks each panorama to the stream width,
//! encodes it as JPEG once and publishes it in a [`Hub`]. Every HTTP connection has its
//! own thread that waits for a newer frame than the one it sent last, so a slow client
//! skips frames and a stalled one times out and is dropped; none of them can hold up
//! the stitcher. Only the embedded viewer and the API are served:
//!
//! | path | what |
//! |---|---|
//! | `/` | the WebGL viewer |
//! | `/api/rig` | the rig, its cells and the panorama's layout (JSON) |
//! | `/api/frame.jpg[?after=N]` | the latest panorama (waits for one newer than N) |
//! | `/api/stream.mjpg` | MJPEG (`multipart/x-mixed-replace`) |
//! | `/api/stats` | frames per second, latency, clients, tracked exposure gains (JSON) |

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde_json::json;

use crate::video::Sink;

const VIEWER_HTML: &str = include_str!("../assets/viewer.html");
const VIEWER_JS: &str = include_str!("../assets/viewer.js");

/// A client whose socket takes longer than this to accept a frame is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// Connections served at once; more are answered 503.
const MAX_CONNECTIONS: usize = 256;

/// One published panorama.
pub struct Frame {
    /// Sequence number, from 1.
    pub seq: u64,
    /// JPEG bytes.
    pub jpeg: Vec<u8>,
}

/// The latest frame, the clients and the figures `/api/stats` reports.
pub struct Hub {
    latest: Mutex<Option<Arc<Frame>>>,
    fresh: Condvar,
    closing: AtomicBool,
    connections: AtomicUsize,
    streams: AtomicUsize,
    dropped: AtomicU64,
    frames_sent: AtomicU64,
    window: Mutex<Window>,
    rig_json: String,
    /// Tracked exposure gains per camera (`--track-exposure`), for `/api/stats`.
    exposure: Mutex<Option<Vec<[f64; 3]>>>,
}

#[derive(Default)]
struct Window {
    /// Publication instants of the last few seconds.
    published: VecDeque<Instant>,
    /// Capture → publication (ms), of the latest frame.
    latency_ms: f64,
    encode_ms: f64,
    frames: u64,
}

impl Hub {
    pub fn new(rig_json: String) -> Arc<Hub> {
        Arc::new(Hub {
            latest: Mutex::new(None),
            fresh: Condvar::new(),
            closing: AtomicBool::new(false),
            connections: AtomicUsize::new(0),
            streams: AtomicUsize::new(0),
            dropped: AtomicU64::new(0),
            frames_sent: AtomicU64::new(0),
            window: Mutex::new(Window::default()),
            rig_json,
            exposure: Mutex::new(None),
        })
    }

    /// Publishes a frame and wakes every waiting client.
    pub fn publish(&self, jpeg: Vec<u8>, captured: Instant, encode_ms: f64) {
        let now = Instant::now();
        let seq = {
            let mut w = self.window.lock().expect("stats");
            w.frames += 1;
            w.published.push_back(now);
            while w
                .published
                .front()
                .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(2))
            {
                w.published.pop_front();
            }
            w.latency_ms = now.duration_since(captured).as_secs_f64() * 1e3;
            w.encode_ms = encode_ms;
            w.frames
        };
        *self.latest.lock().expect("latest") = Some(Arc::new(Frame { seq, jpeg }));
        self.fresh.notify_all();
    }

    /// Waits (up to `timeout`) for a frame newer than `after`.
    pub fn wait_newer(&self, after: u64, timeout: Duration) -> Option<Arc<Frame>> {
        let deadline = Instant::now() + timeout;
        let mut guard = self.latest.lock().expect("latest");
        loop {
            if let Some(f) = guard.as_ref().filter(|f| f.seq > after) {
                return Some(f.clone());
            }
            let now = Instant::now();
            if now >= deadline || self.closing.load(Ordering::SeqCst) {
                return None;
            }
            guard = self
                .fresh
                .wait_timeout(guard, deadline - now)
                .expect("latest")
                .0;
        }
    }

    /// Published frames per second over the last two seconds.
    pub fn fps(&self) -> f64 {
        let w = self.window.lock().expect("stats");
        match (w.published.front(), w.published.back()) {
            (Some(a), Some(b)) if w.published.len() > 1 => {
                (w.published.len() - 1) as f64 / b.duration_since(*a).as_secs_f64().max(1e-9)
            }
            _ => 0.0,
        }
    }

    pub fn stats(&self) -> serde_json::Value {
        let fps = self.fps();
        let exposure = self.exposure.lock().expect("exposure").clone();
        let w = self.window.lock().expect("stats");
        json!({
            "exposure_gains": exposure,
            "frames_per_s": fps,
            "frames": w.frames,
            "latency_ms": w.latency_ms,
            "encode_ms": w.encode_ms,
            "connections": self.connections.load(Ordering::SeqCst),
            "stream_clients": self.streams.load(Ordering::SeqCst),
            "dropped_clients": self.dropped.load(Ordering::SeqCst),
            "frames_sent": self.frames_sent.load(Ordering::SeqCst),
        })
    }

    /// Stops waiting clients (the server is shutting down).
    pub fn close(&self) {
        self.closing.store(true, Ordering::SeqCst);
        self.fresh.notify_all();
    }

    pub fn dropped_clients(&self) -> u64 {
        self.dropped.load(Ordering::SeqCst)
    }

    pub fn stream_clients(&self) -> usize {
        self.streams.load(Ordering::SeqCst)
    }
}

/// The stream's size for a panorama of `pano` and a requested width (0: unchanged).
pub fn stream_size(pano: (u32, u32), width: u32) -> (u32, u32) {
    if width == 0 || width >= pano.0 {
        return pano;
    }
    let h = ((pano.1 as f64 * width as f64 / pano.0 as f64).round() as u32).max(1);
    (width, h)
}

/// The live server of a rig's equirectangular panoramas (`pano` pixels, down to
/// `min_elevation`): the hub with its `/api/rig`, the HTTP thread on `addr`, and the
/// pipeline's sink that shrinks every panorama to `stream_width` (0: as stitched) and
/// publishes it. Returns the bound address and the sink.
pub fn start_live(
    addr: &str,
    rig: &hemicam_core::Rig,
    pano: (u32, u32),
    min_elevation: f64,
    stream_width: u32,
    quality: u8,
) -> Result<(SocketAddr, ServerSink)> {
    let stream = stream_size(pano, stream_width);
    let hub = Hub::new(rig_json(rig, pano, stream, min_elevation));
    let bound = start(addr, hub.clone())?;
    Ok((bound, ServerSink::new(hub, pano, stream, quality)))
}

/// Binds `addr` and serves `hub` from a background thread; returns the bound address.
pub fn start(addr: &str, hub: Arc<Hub>) -> Result<SocketAddr> {
    let listener =
        TcpListener::bind(addr).with_context(|| format!("--addr {addr}: cannot listen there"))?;
    let local = listener.local_addr()?;
    std::thread::Builder::new()
        .name("http".into())
        .spawn(move || {
            for stream in listener.incoming() {
                let Ok(stream) = stream else { continue };
                if hub.closing.load(Ordering::SeqCst) {
                    break;
                }
                let hub = hub.clone();
                if hub.connections.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                    hub.connections.fetch_sub(1, Ordering::SeqCst);
                    let mut s = stream;
                    let _ = s.write_all(
                        b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
                    );
                    continue;
                }
                let spawned = std::thread::Builder::new()
                    .name("client".into())
                    .spawn(move || {
                        let _ = handle(stream, &hub);
                        hub.connections.fetch_sub(1, Ordering::SeqCst);
                    });
                if spawned.is_err() {
                    // Out of threads: the connection is closed by the drop.
                    continue;
                }
            }
        })?;
    Ok(local)
}

fn respond(s: &mut TcpStream, status: &str, ctype: &str, body: &[u8], extra: &str) -> Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n{extra}\r\n",
        body.len()
    );
    s.write_all(head.as_bytes())?;
    s.write_all(body)?;
    s.flush()?;
    Ok(())
}

fn handle(mut stream: TcpStream, hub: &Hub) -> Result<()> {
    stream.set_read_timeout(Some(Duration::from_secs(5)))?;
    stream.set_write_timeout(Some(WRITE_TIMEOUT))?;
    stream.set_nodelay(true)?;
    // The request head: the request line and headers, at most 8 KiB.
    let mut reader = BufReader::new((&stream).take(8192));
    let mut line = String::new();
    reader.read_line(&mut line)?;
    loop {
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 || h == "\r\n" || h == "\n" {
            break;
        }
    }
    drop(reader);
    let mut parts = line.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    if method != "GET" && method != "HEAD" {
        return respond(
            &mut stream,
            "405 Method Not Allowed",
            "text/plain",
            b"GET only\n",
            "Allow: GET\r\n",
        );
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    match path {
        "/" | "/index.html" => respond(
            &mut stream,
            "200 OK",
            "text/html; charset=utf-8",
            VIEWER_HTML.as_bytes(),
            "",
        ),
        "/viewer.js" => respond(
            &mut stream,
            "200 OK",
            "text/javascript; charset=utf-8",
            VIEWER_JS.as_bytes(),
            "",
        ),
        "/api/rig" => respond(
            &mut stream,
            "200 OK",
            "application/json",
            hub.rig_json.as_bytes(),
            "",
        ),
        "/api/stats" => {
            let body = serde_json::to_vec(&hub.stats())?;
            respond(&mut stream, "200 OK", "application/json", &body, "")
        }
        "/api/frame.jpg" => {
            let after = query
                .split('&')
                .find_map(|kv| kv.strip_prefix("after="))
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0);
            match hub.wait_newer(after, Duration::from_secs(5)) {
                Some(f) => {
                    hub.frames_sent.fetch_add(1, Ordering::Relaxed);
                    respond(
                        &mut stream,
                        "200 OK",
                        "image/jpeg",
                        &f.jpeg,
                        &format!("X-Frame-Seq: {}\r\n", f.seq),
                    )
                }
                None => respond(
                    &mut stream,
                    "503 Service Unavailable",
                    "text/plain",
                    b"no new frame yet\n",
                    "Retry-After: 1\r\n",
                ),
            }
        }
        "/api/stream.mjpg" => {
            hub.streams.fetch_add(1, Ordering::SeqCst);
            let r = stream_mjpeg(&mut stream, hub);
            hub.streams.fetch_sub(1, Ordering::SeqCst);
            if r.is_err() && !hub.closing.load(Ordering::SeqCst) {
                hub.dropped.fetch_add(1, Ordering::SeqCst);
            }
            r
        }
        _ => respond(
            &mut stream,
            "404 Not Found",
            "text/plain",
            b"not found\n",
            "",
        ),
    }
}

const BOUNDARY: &str = "hemicamframe";

/// Bytes the kernel may queue for one stream client: a few frames. A client that
/// stops reading then blocks the write at once and is dropped after [`WRITE_TIMEOUT`],
/// instead of after megabytes of autotuned buffer.
const STREAM_SEND_BUFFER: libc::c_int = 512 * 1024;

fn limit_send_buffer(s: &TcpStream) {
    use std::os::fd::AsRawFd;
    let size = STREAM_SEND_BUFFER;
    // SAFETY: a valid socket descriptor and a c_int option value of the given length.
    unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
}

fn stream_mjpeg(s: &mut TcpStream, hub: &Hub) -> Result<()> {
    limit_send_buffer(s);
    s.write_all(
        format!(
            "HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n"
        )
        .as_bytes(),
    )?;
    let mut last = 0;
    while !hub.closing.load(Ordering::SeqCst) {
        let Some(f) = hub.wait_newer(last, Duration::from_secs(1)) else {
            continue;
        };
        last = f.seq;
        let head = format!(
            "--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\nX-Frame-Seq: {}\r\n\r\n",
            f.jpeg.len(),
            f.seq
        );
        s.write_all(head.as_bytes())?;
        s.write_all(&f.jpeg)?;
        s.write_all(b"\r\n")?;
        hub.frames_sent.fetch_add(1, Ordering::Relaxed);
    }
    Ok(())
}

/// Separable resampling of RGB8 with a triangle filter as wide as the reduction (an
/// area-like average, no aliasing of the stripes), fixed-point weights summing to 4096.
pub struct Resizer {
    src: (usize, usize),
    dst: (usize, usize),
    xs: FlatTaps,
    ys: FlatTaps,
}

fn filter_taps(src: usize, dst: usize, one: i32) -> Vec<(usize, Vec<i32>)> {
    let scale = src as f64 / dst as f64;
    let support = scale.max(1.0);
    (0..dst)
        .map(|i| {
            let centre = (i as f64 + 0.5) * scale - 0.5;
            let lo = (centre - support).ceil().max(0.0) as usize;
            let hi = ((centre + support).floor().max(0.0) as usize).min(src - 1);
            let w: Vec<f64> = (lo..=hi)
                .map(|j| (1.0 - (j as f64 - centre).abs() / support).max(0.0))
                .collect();
            let sum: f64 = w.iter().sum();
            let mut q: Vec<i32> = w
                .iter()
                .map(|v| (v / sum * one as f64).round() as i32)
                .collect();
            // Exactly `one`, so flat areas stay flat.
            let err = one - q.iter().sum::<i32>();
            let big = (0..q.len()).max_by_key(|&k| q[k]).unwrap_or(0);
            q[big] += err;
            (lo, q)
        })
        .collect()
}

/// Taps of one axis laid out flat: `taps` weights per output position starting at
/// `lo[i]` (shifted left near the end so that every tap lies inside the source).
struct FlatTaps {
    taps: usize,
    lo: Vec<usize>,
    w: Vec<u32>,
}

fn flat_taps(src: usize, dst: usize, one: i32) -> FlatTaps {
    let list = filter_taps(src, dst, one);
    let taps = list.iter().map(|t| t.1.len()).max().unwrap_or(1).min(src);
    let mut lo = Vec::with_capacity(dst);
    let mut w = vec![0u32; dst * taps];
    for (i, (l, ws)) in list.iter().enumerate() {
        let start = (*l).min(src - taps);
        lo.push(start);
        for (k, &v) in ws.iter().enumerate() {
            w[i * taps + (l - start) + k] = v as u32;
        }
    }
    FlatTaps { taps, lo, w }
}

/// One output row from one vertically resampled row, `T` taps per pixel.
#[inline(always)]
fn horizontal<const T: usize>(xs: &FlatTaps, mid: &[u16], row: &mut [u8]) {
    let (lo, w) = (&xs.lo[..row.len() / 3], &xs.w[..row.len() / 3 * T]);
    for ((o, &l), w) in row.chunks_exact_mut(3).zip(lo).zip(w.chunks_exact(T)) {
        let px = &mid[l * 3..l * 3 + 3 * T];
        let (mut r, mut g, mut b) = (1u32 << 15, 1u32 << 15, 1u32 << 15);
        for t in 0..T {
            r += px[3 * t] as u32 * w[t];
            g += px[3 * t + 1] as u32 * w[t];
            b += px[3 * t + 2] as u32 * w[t];
        }
        o[0] = (r >> 16).min(255) as u8;
        o[1] = (g >> 16).min(255) as u8;
        o[2] = (b >> 16).min(255) as u8;
    }
}

fn horizontal_any(xs: &FlatTaps, mid: &[u16], row: &mut [u8]) {
    let taps = xs.taps;
    for (x, o) in row.chunks_exact_mut(3).enumerate() {
        let base = xs.lo[x] * 3;
        let w = &xs.w[x * taps..(x + 1) * taps];
        let (mut r, mut g, mut b) = (1u32 << 15, 1u32 << 15, 1u32 << 15);
        for (t, &wk) in w.iter().enumerate() {
            let p = base + t * 3;
            r += mid[p] as u32 * wk;
            g += mid[p + 1] as u32 * wk;
            b += mid[p + 2] as u32 * wk;
        }
        o[0] = (r >> 16).min(255) as u8;
        o[1] = (g >> 16).min(255) as u8;
        o[2] = (b >> 16).min(255) as u8;
    }
}

impl Resizer {
    pub fn new(src: (u32, u32), dst: (u32, u32)) -> Self {
        let (sw, sh, dw, dh) = (
            src.0 as usize,
            src.1 as usize,
            dst.0 as usize,
            dst.1 as usize,
        );
        Resizer {
            src: (sw, sh),
            dst: (dw, dh),
            xs: flat_taps(sw, dw, 256),
            ys: flat_taps(sh, dh, 256),
        }
    }

    /// Resamples `src` (interleaved RGB8 of the source size) into `out`: vertically
    /// into one row of 16-bit values, then horizontally, eight output rows per task.
    pub fn resize(&self, src: &[u8], out: &mut Vec<u8>) {
        use rayon::prelude::*;
        let (sw, _) = self.src;
        let (dw, dh) = self.dst;
        let (srow, drow) = (sw * 3, dw * 3);
        out.resize(drow * dh, 0);
        let (xs, ys) = (&self.xs, &self.ys);
        out.par_chunks_mut(drow * 8)
            .enumerate()
            .for_each(|(band, rows)| {
                // Vertical weights sum to 256: 8-bit values accumulate exactly in u16
                // lanes (at most 255 × 256).
                let mut mid = vec![0u16; srow];
                for (j, row) in rows.chunks_mut(drow).enumerate() {
                    let y = band * 8 + j;
                    mid.fill(0);
                    for t in 0..ys.taps {
                        let wk = ys.w[y * ys.taps + t] as u16;
                        if wk == 0 {
                            continue;
                        }
                        let r = ys.lo[y] + t;
                        for (m, &v) in mid.iter_mut().zip(&src[r * srow..(r + 1) * srow]) {
                            *m = m.wrapping_add(v as u16 * wk);
                        }
                    }
                    match xs.taps {
                        1 => horizontal::<1>(xs, &mid, row),
                        2 => horizontal::<2>(xs, &mid, row),
                        3 => horizontal::<3>(xs, &mid, row),
                        4 => horizontal::<4>(xs, &mid, row),
                        5 => horizontal::<5>(xs, &mid, row),
                        _ => horizontal_any(xs, &mid, row),
                    }
                }
            });
    }
}

/// The pipeline's sink for the live server.
pub struct ServerSink {
    hub: Arc<Hub>,
    resizer: Option<Resizer>,
    size: (u32, u32),
    quality: u8,
    small: Vec<u8>,
}

impl ServerSink {
    /// The hub it publishes to.
    pub fn hub(&self) -> &Arc<Hub> {
        &self.hub
    }

    /// The streamed panorama's size.
    pub fn stream_size(&self) -> (u32, u32) {
        self.size
    }

    pub fn new(hub: Arc<Hub>, pano: (u32, u32), stream: (u32, u32), quality: u8) -> Self {
        ServerSink {
            hub,
            resizer: (pano != stream).then(|| Resizer::new(pano, stream)),
            size: stream,
            quality,
            small: Vec::new(),
        }
    }
}

impl Sink for ServerSink {
    fn write(&mut self, _index: u64, rgb: &[u8], captured: Instant) -> Result<()> {
        let t = Instant::now();
        let pixels = match &self.resizer {
            Some(r) => {
                r.resize(rgb, &mut self.small);
                &self.small[..]
            }
            None => rgb,
        };
        let jpeg = hemicam_io::images::jpeg_from_rgb8_bytes(
            pixels,
            self.size.0,
            self.size.1,
            self.quality,
            true,
            None,
        )
        .map_err(anyhow::Error::msg)?;
        self.hub
            .publish(jpeg, captured, t.elapsed().as_secs_f64() * 1e3);
        Ok(())
    }

    fn exposure(&mut self, gains: &[[f64; 3]]) {
        *self.hub.exposure.lock().expect("exposure") = Some(gains.to_vec());
    }

    fn finish(&mut self) -> Result<String> {
        self.hub.close();
        Ok(format!(
            "{} frames served",
            self.hub.window.lock().expect("stats").frames
        ))
    }
}

/// `/api/rig`: the rig file, the cells as cones from O (corner directions), the virtual
/// pyramid's faces, and the layout of the streamed panorama.
pub fn rig_json(
    rig: &hemicam_core::Rig,
    pano: (u32, u32),
    stream: (u32, u32),
    min_elevation: f64,
) -> String {
    let cells: Vec<serde_json::Value> = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(i, cam)| {
            let corners: Vec<nalgebra::Point3<f64>> = match cam.role {
                hemicam_core::CameraRole::Centre => (0..rig.faces()).map(|f| rig.prism.opening_edge(f).0).collect(),
                hemicam_core::CameraRole::Side { face } => rig.prism.face_polygon(face).to_vec(),
            };
            let virt = rig.ideal_virtual_pose(i);
            let axis = virt.rotation * nalgebra::Vector3::z();
            json!({
                "camera": cam.name,
                "corners": corners.iter().map(|p| { let d = p.coords.normalize(); [d.x, d.y, d.z] }).collect::<Vec<_>>(),
                "axis": [axis.x, axis.y, axis.z],
                "focal_px": cam.intrinsics.fx,
            })
        })
        .collect();
    json!({
        "name": rig.name,
        "faces": rig.faces(),
        "total_vfov_deg": rig.design.total_vfov_deg(),
        "cameras": rig.cameras.iter().map(|c| json!({"name": c.name, "width": c.intrinsics.width, "height": c.intrinsics.height})).collect::<Vec<_>>(),
        "cells": cells,
        "panorama": {
            "projection": "equirect",
            "azimuth_deg": "180 - 360 u (u = x / width), row 0 the zenith",
            "width": pano.0,
            "height": pano.1,
            "stream_width": stream.0,
            "stream_height": stream.1,
            "min_elevation_deg": min_elevation.to_degrees(),
        },
        "rig_toml": hemicam_core::rig_file::rig_to_toml(rig),
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resizer_keeps_flat_areas_and_averages_stripes() {
        let (sw, sh, dw, dh) = (3396u32, 661u32, 2048u32, 399u32);
        let mut src = vec![0u8; (sw * sh * 3) as usize];
        // Left half flat grey 77; right half one-pixel black/white columns.
        for y in 0..sh as usize {
            for x in 0..sw as usize {
                let v = if x < sw as usize / 2 {
                    77
                } else if x % 2 == 0 {
                    0
                } else {
                    255
                };
                src[(y * sw as usize + x) * 3..][..3].fill(v);
            }
        }
        let r = Resizer::new((sw, sh), (dw, dh));
        let mut out = Vec::new();
        r.resize(&src, &mut out);
        assert_eq!(out.len(), (dw * dh * 3) as usize);
        for y in [0usize, 200, 398] {
            for x in [0usize, 500, 1000] {
                assert_eq!(out[(y * dw as usize + x) * 3], 77, "flat at ({x}, {y})");
            }
            // The stripes average to mid grey: no aliasing into bars of 0 or 255.
            for x in 1100..2040 {
                let v = out[(y * dw as usize + x) * 3];
                assert!((100..=155).contains(&v), "stripes at ({x}, {y}): {v}");
            }
        }
    }

    #[test]
    fn hub_gives_each_waiter_the_newest_frame() {
        let hub = Hub::new("{}".into());
        assert!(hub.wait_newer(0, Duration::from_millis(10)).is_none());
        hub.publish(vec![1], Instant::now(), 0.0);
        hub.publish(vec![2], Instant::now(), 0.0);
        // A slow client that last saw nothing skips to the latest frame.
        let f = hub.wait_newer(0, Duration::from_millis(10)).expect("frame");
        assert_eq!((f.seq, f.jpeg.as_slice()), (2, &[2u8][..]));
        assert!(hub.wait_newer(2, Duration::from_millis(10)).is_none());
        let h2 = hub.clone();
        let t = std::thread::spawn(move || h2.wait_newer(2, Duration::from_secs(5)));
        std::thread::sleep(Duration::from_millis(50));
        hub.publish(vec![3], Instant::now(), 0.0);
        assert_eq!(t.join().unwrap().expect("woken").seq, 3);
    }
}
