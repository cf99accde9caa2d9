//! The live crate through its API: pipelines of a synthetic source into a collecting
//! sink, cancellation, and the HTTP server's endpoints and limits (no process spawned).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Result;
use hemicam_core::{Rig, RigSpec};
use hemicam_live::server::{
    start_live, Hub, Server, HEAD_TIMEOUT, MAX_CONNECTIONS, MAX_PER_ADDRESS, MAX_TARGET,
};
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

/// A connection to `addr` from the loopback address `from` (any of 127.0.0.0/8).
fn connect_from(from: [u8; 4], addr: SocketAddr) -> TcpStream {
    let s = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
    s.bind(&SocketAddr::from((from, 0)).into()).unwrap();
    s.connect(&addr.into()).unwrap();
    let s: TcpStream = s.into();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    s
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
        // A target over its own limit (but within the head's) is 414.
        let long = "a".repeat(MAX_TARGET);
        let (status, _, _) = get(
            addr,
            &format!("GET /api/rig?{long} HTTP/1.1\r\nHost: t\r\n{close}\r\n"),
        );
        assert_eq!(status, 414);
        // An absolute-form target, as a proxy sends it, is served as its path.
        let (status, head, body) = get(
            addr,
            &format!("GET http://t/api/stats HTTP/1.1\r\nHost: t\r\n{close}\r\n"),
        );
        assert_eq!(status, 200, "{head}");
        assert!(String::from_utf8_lossy(&body).contains("\"frames\""));
        // A malformed request line is 400.
        let (status, _, _) = get(addr, "GET /api/rig HTTP/9.x\r\n\r\n");
        assert_eq!(status, 400);
        let stats = hub.stats();
        assert!(stats["frames"].as_u64().unwrap() > 3, "{stats}");
        // The kernel chosen at run time, one this CPU has.
        let kernel = stats["kernel"].as_str().expect("kernel");
        assert!(
            hemicam_stitch::Kernel::available()
                .iter()
                .any(|k| k.name() == kernel),
            "{stats}"
        );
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
    // A slow-loris from one address (each connection sends half a request head and
    // stalls) takes only that address's share: another address is still served, and
    // once every slot is held, one more connection is refused at once.
    let stall = |from: [u8; 4]| {
        let mut s = connect_from(from, addr);
        s.write_all(b"GET /api/rig HTTP/1.1\r\nHost:").unwrap();
        s
    };
    let mut idle: Vec<TcpStream> = (0..MAX_PER_ADDRESS)
        .map(|_| stall([127, 0, 0, 1]))
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let (status, _, _) = get(addr, "GET /api/rig HTTP/1.1\r\nHost: t\r\n\r\n");
    assert_eq!(status, 503, "one address took more than its share");
    let mut other = connect_from([127, 0, 0, 2], addr);
    other
        .write_all(b"GET /api/rig HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n")
        .unwrap();
    let mut answer = Vec::new();
    other.read_to_end(&mut answer).unwrap();
    assert!(
        answer.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&answer)
    );
    let mut from = 2u8;
    while idle.len() < MAX_CONNECTIONS {
        for _ in 0..MAX_PER_ADDRESS.min(MAX_CONNECTIONS - idle.len()) {
            idle.push(stall([127, 0, 0, from]));
        }
        from += 1;
    }
    std::thread::sleep(Duration::from_millis(300));
    let started = Instant::now();
    let mut late = connect_from([127, 0, 0, from], addr);
    late.write_all(b"GET /api/rig HTTP/1.1\r\nHost: t\r\n\r\n")
        .unwrap();
    let mut answer = Vec::new();
    late.read_to_end(&mut answer).unwrap();
    assert!(
        answer.starts_with(b"HTTP/1.1 503"),
        "{}",
        String::from_utf8_lossy(&answer)
    );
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

#[test]
fn any_bytes_on_a_connection_get_http_answers_or_a_close() {
    use hemicam_live::server::answer_raw;
    let ok = answer_raw(b"GET /api/rig HTTP/1.1\r\nHost: t\r\n\r\n");
    assert!(
        ok.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&ok)
    );
    // Two requests kept alive, the second in absolute form.
    let two = answer_raw(
        b"GET /api/stats HTTP/1.1\r\nHost: t\r\n\r\nHEAD http://t/ HTTP/1.1\r\nHost: t\r\n\r\n",
    );
    assert_eq!(
        String::from_utf8_lossy(&two)
            .matches("HTTP/1.1 200")
            .count(),
        2
    );
    for garbage in [
        &b"\x00\xff\xfe nonsense\r\n\r\n"[..],
        b"GET / HTTP/1.1\r\nHost t\r\n\r\n",
    ] {
        let a = answer_raw(garbage);
        assert!(
            a.starts_with(b"HTTP/1.1 400"),
            "{}",
            String::from_utf8_lossy(&a)
        );
    }
}

#[test]
fn a_frame_whose_header_claims_a_huge_image_is_refused_before_any_allocation() {
    let dir = tempfile::tempdir().unwrap();
    // 8-bit RGB, 100 000 × 100 000 (30 GB of pixels), in 73 bytes.
    let png = hemicam_io::images::png_claiming(100_000, 100_000);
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
