//! The live crate through its API: pipelines of a synthetic source into a collecting
//! sink, cancellation, and the HTTP server's endpoints and limits (no process spawned).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Result;
use hemicam_core::{Rig, RigSpec};
use hemicam_live::server::{start_live, Hub, Server, HEAD_TIMEOUT, MAX_CONNECTIONS};
use hemicam_live::{Cancel, Pipeline, Sink, Source, Stitcher};
use hemicam_stitch::{Projection, RemapTable};

/// Every camera sees one flat grey that changes with the frame index.
struct Flat {
    sizes: Vec<usize>,
    frames: Option<u64>,
}

impl Flat {
    fn new(rig: &Rig, frames: Option<u64>) -> Self {
        let sizes = rig
            .cameras
            .iter()
            .map(|c| (c.intrinsics.width * c.intrinsics.height * 3) as usize)
            .collect();
        Flat { sizes, frames }
    }
}

fn level(index: u64) -> u8 {
    (40 + 7 * index % 200) as u8
}

impl Source for Flat {
    fn len(&self) -> Option<u64> {
        self.frames
    }
    fn fps(&self) -> f64 {
        50.0
    }
    fn read(&mut self, index: u64, _t: f64, frames: &mut [Vec<u8>]) -> Result<bool> {
        if self.frames.is_some_and(|n| index >= n) {
            return Ok(false);
        }
        for (f, &n) in frames.iter_mut().zip(&self.sizes) {
            f.clear();
            f.resize(n, level(index));
        }
        Ok(true)
    }
    fn describe(&self) -> String {
        "flat".into()
    }
}

/// Keeps the centre pixel of every panorama, and whether it was closed.
#[derive(Clone, Default)]
struct Collect(Arc<Mutex<(Vec<[u8; 3]>, bool)>>);

impl Sink for Collect {
    fn write(&mut self, _index: u64, rgb: &[u8], _captured: Instant) -> Result<()> {
        let mid = rgb.len() / 6 * 3;
        self.0
            .lock()
            .unwrap()
            .0
            .push([rgb[mid], rgb[mid + 1], rgb[mid + 2]]);
        Ok(())
    }
    fn finish(&mut self) -> Result<String> {
        self.0.lock().unwrap().1 = true;
        Ok("collected".into())
    }
}

fn rig_and_stitcher(width: u32) -> (Rig, Stitcher) {
    let rig = RigSpec::prototype().build().unwrap();
    let table = RemapTable::build(&rig, &Projection::rig_equirect(&rig, width));
    (rig, Stitcher::new(table, Vec::new()))
}

#[test]
fn a_pipeline_stitches_every_frame_in_order_and_closes_the_sink() {
    let (rig, mut stitcher) = rig_and_stitcher(256);
    let sink = Collect::default();
    let seen = sink.0.clone();
    let ticks = std::sync::atomic::AtomicU64::new(0);
    let tick = |n: u64| {
        ticks.store(n, std::sync::atomic::Ordering::SeqCst);
    };
    let pipeline = Pipeline::new(
        Box::new(Flat::new(&rig, Some(12))),
        &mut stitcher,
        Box::new(sink),
    )
    .on_frame(&tick);
    assert_eq!(pipeline.expected_frames(), Some(12));
    let report = pipeline.run().unwrap();
    assert_eq!((report.frames, report.output.as_str()), (12, "collected"));
    assert!(!report.interrupted);
    assert_eq!(ticks.load(std::sync::atomic::Ordering::SeqCst), 12);
    let (pixels, closed) = &*seen.lock().unwrap();
    assert!(closed);
    // The panorama's centre shows the flat grey of its own frame (the side cameras'
    // 1/ρ gain brightens it a little, never dims it), in order.
    for (i, p) in pixels.iter().enumerate() {
        let want = level(i as u64) as i32;
        assert!(
            (p[1] as i32 - want).abs() <= 4 + want / 10,
            "frame {i}: {p:?}, expected about {want}"
        );
    }
}

#[test]
fn max_frames_stops_a_looping_source_and_cancel_stops_an_endless_one() {
    let (rig, mut stitcher) = rig_and_stitcher(256);
    let report = Pipeline::new(
        Box::new(Flat::new(&rig, Some(3))),
        &mut stitcher,
        Box::new(Collect::default()),
    )
    .looping(true)
    .max_frames(Some(7))
    .run()
    .unwrap();
    assert_eq!(report.frames, 7);

    let cancel = Cancel::new();
    let stopper = cancel.clone();
    let t = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        stopper.cancel();
    });
    let started = Instant::now();
    let report = Pipeline::new(
        Box::new(Flat::new(&rig, None)),
        &mut stitcher,
        Box::new(Collect::default()),
    )
    .realtime(true)
    .cancel(&cancel)
    .run()
    .unwrap();
    t.join().unwrap();
    assert!(report.interrupted, "{report:?}");
    assert!(report.frames >= 1, "{report:?}");
    assert!(started.elapsed() < Duration::from_secs(10));
}

/// One request on a fresh connection: (status, head, body).
fn get(addr: SocketAddr, request: &str) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut all = Vec::new();
    s.read_to_end(&mut all).unwrap();
    let split = all
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head");
    let head = String::from_utf8_lossy(&all[..split]).into_owned();
    let status = head[9..12].parse().unwrap();
    (status, head, all[split + 4..].to_vec())
}

#[test]
fn the_server_answers_its_endpoints_head_and_errors() {
    let (rig, mut stitcher) = rig_and_stitcher(512);
    let pano = (stitcher.table().width(), stitcher.table().height());
    let (addr, sink) = start_live("127.0.0.1:0", &rig, pano, -0.6, 256, 80).unwrap();
    let hub = sink.hub().clone();
    let cancel = Cancel::new();
    std::thread::scope(|s| {
        let c = cancel.clone();
        let pipe = s.spawn(move || {
            Pipeline::new(
                Box::new(Flat::new(&rig, Some(5))),
                &mut stitcher,
                Box::new(sink),
            )
            .looping(true)
            .realtime(true)
            .cancel(&c)
            .run()
        });
        let close = "Connection: close\r\n";
        let (status, head, body) = get(
            addr,
            &format!("GET /api/frame.jpg?after=3 HTTP/1.1\r\nHost: t\r\n{close}\r\n"),
        );
        assert_eq!(status, 200, "{head}");
        assert!(head.contains("Content-Type: image/jpeg"), "{head}");
        let seq: u64 = head
            .lines()
            .find_map(|l| l.strip_prefix("X-Frame-Seq: "))
            .unwrap()
            .parse()
            .unwrap();
        assert!(seq > 3);
        let img = image::load_from_memory(&body).unwrap();
        assert_eq!(img.width(), 256);

        let (status, head, body) = get(
            addr,
            &format!("HEAD /api/frame.jpg HTTP/1.1\r\nHost: t\r\n{close}\r\n"),
        );
        assert_eq!(status, 200, "{head}");
        assert!(body.is_empty(), "HEAD sent {} bytes of body", body.len());
        assert!(head.contains("Content-Length: "), "{head}");

        let (status, _, body) = get(addr, &format!("GET / HTTP/1.1\r\nHost: t\r\n{close}\r\n"));
        assert_eq!(status, 200);
        assert!(String::from_utf8_lossy(&body).contains("viewer.js"));
        let (status, _, _) = get(
            addr,
            &format!("GET /nowhere HTTP/1.1\r\nHost: t\r\n{close}\r\n"),
        );
        assert_eq!(status, 404);
        let (status, head, _) = get(
            addr,
            &format!("DELETE /api/rig HTTP/1.1\r\nHost: t\r\n{close}\r\n"),
        );
        assert_eq!(status, 405);
        assert!(head.contains("Allow: GET, HEAD"), "{head}");
        // A head larger than the limit is refused, not buffered.
        let big = "x".repeat(20_000);
        let (status, _, _) = get(
            addr,
            &format!("GET /api/rig HTTP/1.1\r\nHost: t\r\nX-Big: {big}\r\n{close}\r\n"),
        );
        assert_eq!(status, 431);
        let stats = hub.stats();
        assert!(stats["frames"].as_u64().unwrap() > 3, "{stats}");
        cancel.cancel();
        let report = pipe.join().unwrap().unwrap();
        assert!(report.interrupted);
    });
}

#[test]
fn slow_clients_are_dropped_and_connections_are_capped() {
    let hub = Hub::new("{}".into());
    let server = Server::start("127.0.0.1:0", hub.clone()).unwrap();
    let addr = server.addr();
    // As many connections as allowed, each sending half a request head and stalling
    // (a slow-loris): one more is refused at once.
    let mut idle: Vec<TcpStream> = (0..MAX_CONNECTIONS)
        .map(|_| {
            let mut s = TcpStream::connect(addr).unwrap();
            s.write_all(b"GET /api/rig HTTP/1.1\r\nHost:").unwrap();
            s
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let started = Instant::now();
    let (status, _, _) = get(addr, "GET /api/rig HTTP/1.1\r\nHost: t\r\n\r\n");
    assert_eq!(status, 503);
    assert!(started.elapsed() < Duration::from_secs(2));
    // Past the head timeout the stalled ones are gone, and the server answers again.
    std::thread::sleep(HEAD_TIMEOUT + Duration::from_secs(1));
    let s = &mut idle[0];
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut rest = Vec::new();
    let _ = s.read_to_end(&mut rest);
    assert!(
        rest.is_empty() || String::from_utf8_lossy(&rest).starts_with("HTTP/1.1 408"),
        "a stalled client was answered: {}",
        String::from_utf8_lossy(&rest)
    );
    let (status, _, body) = get(
        addr,
        "GET /api/rig HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n",
    );
    assert_eq!((status, body.as_slice()), (200, &b"{}"[..]));
    drop(idle);
    let settled = Instant::now();
    while hub.stats()["connections"] != 0 && settled.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(hub.stats()["connections"], 0, "{}", hub.stats());
    // Dropping the server stops it.
    drop(server);
    assert!(TcpStream::connect_timeout(&addr, Duration::from_secs(1)).is_err());
}

/// CRC-32 (PNG's) of `data`.
fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG chunk: length, type, data, CRC.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut c = (data.len() as u32).to_be_bytes().to_vec();
    let body: Vec<u8> = kind.iter().chain(data).copied().collect();
    c.extend(&body);
    c.extend(crc32(&body).to_be_bytes());
    c
}

#[test]
fn a_frame_whose_header_claims_a_huge_image_is_refused_before_any_allocation() {
    let dir = tempfile::tempdir().unwrap();
    // 8-bit RGB, 100 000 × 100 000 (30 GB of pixels), with an empty zlib stream for
    // pixel data: 73 bytes in all.
    let mut ihdr = Vec::new();
    ihdr.extend(100_000u32.to_be_bytes());
    ihdr.extend(100_000u32.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    png.extend(chunk(b"IEND", &[]));
    let path = dir.path().join("cam0.png");
    std::fs::write(&path, &png).unwrap();
    let mut buf = Vec::new();
    let e =
        hemicam_live::read_frame_into(&path, "frame of cam0", (640, 480), &mut buf).unwrap_err();
    let e = format!("{e:#}");
    assert!(
        e.contains("cam0.png") && e.contains("100000×100000") && e.contains("640×480"),
        "{e}"
    );
    assert!(
        buf.capacity() < 1 << 20,
        "{} bytes allocated",
        buf.capacity()
    );
}
