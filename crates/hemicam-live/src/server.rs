//! The live server: the latest panorama for any number of browsers, over hyper.
//!
//! The pipeline's sink ([`ServerSink`]) shrinks each panorama to the stream width,
//! encodes it as JPEG once and publishes it in a [`Hub`]. Every HTTP connection is a
//! task on one small tokio runtime that waits for a newer frame than the one it sent
//! last, so a slow client skips frames and none of them can hold up the stitcher. Only
//! the embedded viewer and the API are served:
//!
//! | path | what |
//! |---|---|
//! | `/` | the WebGL viewer |
//! | `/api/rig` | the rig, its cells and the panorama's layout (JSON) |
//! | `/api/frame.jpg[?after=N]` | the latest panorama (waits for one newer than N) |
//! | `/api/stream.mjpg` | MJPEG (`multipart/x-mixed-replace`) |
//! | `/api/stream.mp4` | H.264 in fragmented MP4, for Media Source Extensions ([`crate::video`]); its type in `X-Mime` |
//! | `/api/stats` | frames per second, latency, clients and their bandwidth, tracked exposure gains, drift estimates (JSON) |
//!
//! Limits: a request head of at most [`MAX_REQUEST_HEAD`] bytes, read within
//! [`HEAD_TIMEOUT`] (a slow-loris client is dropped then, idle keep-alive connections
//! too); a client whose socket accepts nothing for [`WRITE_TIMEOUT`] is dropped; at most
//! [`MAX_CONNECTIONS`] connections and [`MAX_PER_ADDRESS`] from one address, more are
//! answered 503 at once (each slot is held by a guard, so a connection that ends in any
//! way gives its slot back); a request target over [`MAX_TARGET`] bytes is answered 414.
//! Targets in absolute form (`GET http://host/api/stats`, as proxies send) are served as
//! their path. GET and HEAD only.

use std::collections::{HashMap, VecDeque};
use std::convert::Infallible;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use bytes::Bytes;
use http_body_util::combinators::UnsyncBoxBody;
use http_body_util::{BodyExt, Empty, Full, StreamBody};
use hyper::body::Frame as BodyFrame;
use hyper::header::{self, HeaderValue};
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{watch, Semaphore};

use crate::resize::Resizer;
use crate::Sink;

const VIEWER_HTML: &str = include_str!("../assets/viewer.html");
const VIEWER_JS: &str = include_str!("../assets/viewer.js");

/// A client whose socket accepts nothing for this long is dropped.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// A request head (and the next one on a kept-alive connection) must arrive within this.
pub const HEAD_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections served at once; more are answered 503.
pub const MAX_CONNECTIONS: usize = 256;
/// Connections served at once from one address (a host cannot take every slot).
pub const MAX_PER_ADDRESS: usize = MAX_CONNECTIONS / 2;
/// The longest request target (path and query) answered; longer ones get 414.
pub const MAX_TARGET: usize = 2048;
/// The largest request head read (hyper's smallest buffer).
pub const MAX_REQUEST_HEAD: usize = 8192;
/// How long `/api/frame.jpg` waits for a newer frame before answering 503.
const LONG_POLL: Duration = Duration::from_secs(5);
/// Bytes the kernel may queue for one client: a few frames. A client that stops
/// reading then blocks the write at once and is dropped after [`WRITE_TIMEOUT`],
/// instead of after megabytes of autotuned buffer.
const SEND_BUFFER: usize = 512 * 1024;
const BOUNDARY: &str = "hemicamframe";

/// One published panorama.
pub struct Frame {
    /// Sequence number, from 1.
    pub seq: u64,
    /// JPEG bytes.
    pub jpeg: Bytes,
}

/// The latest frame, the clients and the figures `/api/stats` reports.
pub struct Hub {
    latest: watch::Sender<Option<Arc<Frame>>>,
    closing: AtomicBool,
    connections: AtomicUsize,
    streams: AtomicUsize,
    dropped: AtomicU64,
    frames_sent: AtomicU64,
    window: Mutex<Window>,
    rig_json: String,
    /// Tracked exposure gains per camera (`--track-exposure`), for `/api/stats`.
    exposure: Mutex<Option<Vec<[f64; 3]>>>,
    /// The live cameras' frame sync, when the source has one.
    sync: Mutex<Option<crate::live::SyncStats>>,
    /// What drift tracking found (`--track-drift`).
    drift: Mutex<Option<Arc<Mutex<crate::drift::DriftStatus>>>>,
    /// The compressed stream, when it is on.
    video: Mutex<Option<Arc<crate::video::VideoHub>>>,
    /// The stream clients now connected, with what they were sent.
    meters: Mutex<Vec<Arc<Meter>>>,
}

/// What one stream client was sent, for its bandwidth in `/api/stats`.
struct Meter {
    kind: &'static str,
    since: Instant,
    bytes: AtomicU64,
    /// Fragments passed over for falling behind (the compressed stream).
    skipped: AtomicU64,
    /// `(when, bytes)` of the last few seconds.
    recent: Mutex<VecDeque<(Instant, u64)>>,
}

impl Meter {
    fn sent(&self, n: usize) {
        let now = Instant::now();
        self.bytes.fetch_add(n as u64, Ordering::Relaxed);
        let mut r = self.recent.lock().expect("meter");
        r.push_back((now, n as u64));
        while r
            .front()
            .is_some_and(|t| now.duration_since(t.0) > Duration::from_secs(2))
        {
            r.pop_front();
        }
    }

    fn json(&self) -> serde_json::Value {
        let now = Instant::now();
        let r = self.recent.lock().expect("meter");
        let recent: u64 = r
            .iter()
            .filter(|t| now.duration_since(t.0) <= Duration::from_secs(2))
            .map(|t| t.1)
            .sum();
        let window = now
            .duration_since(self.since)
            .as_secs_f64()
            .clamp(1e-3, 2.0);
        json!({
            "kind": self.kind,
            "bytes": self.bytes.load(Ordering::Relaxed),
            "bytes_per_s": recent as f64 / window,
            "seconds": now.duration_since(self.since).as_secs_f64(),
            "skipped": self.skipped.load(Ordering::Relaxed),
        })
    }
}

#[derive(Default)]
struct Window {
    /// Publication instants of the last few seconds.
    published: VecDeque<Instant>,
    /// Capture → publication (ms), of the latest frame.
    latency_ms: f64,
    /// Capture → publication (ms) of the frames of the last few seconds.
    latencies: VecDeque<(Instant, f64)>,
    encode_ms: f64,
    frames: u64,
}

impl Hub {
    /// A hub with no frame yet, answering `/api/rig` with `rig_json`.
    pub fn new(rig_json: String) -> Arc<Hub> {
        Arc::new(Hub {
            latest: watch::Sender::new(None),
            closing: AtomicBool::new(false),
            connections: AtomicUsize::new(0),
            streams: AtomicUsize::new(0),
            dropped: AtomicU64::new(0),
            frames_sent: AtomicU64::new(0),
            window: Mutex::new(Window::default()),
            rig_json,
            exposure: Mutex::new(None),
            sync: Mutex::new(None),
            drift: Mutex::new(None),
            video: Mutex::new(None),
            meters: Mutex::new(Vec::new()),
        })
    }

    /// Reports what drift tracking finds in `/api/stats`.
    pub fn set_drift(&self, status: Arc<Mutex<crate::drift::DriftStatus>>) {
        *self.drift.lock().expect("drift") = Some(status);
    }

    /// Reports the live cameras' frame sync in `/api/stats`.
    pub fn set_sync(&self, sync: crate::live::SyncStats) {
        *self.sync.lock().expect("sync") = Some(sync);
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
            let l = w.latency_ms;
            w.latencies.push_back((now, l));
            while w
                .latencies
                .front()
                .is_some_and(|t| now.duration_since(t.0) > Duration::from_secs(5))
            {
                w.latencies.pop_front();
            }
            w.encode_ms = encode_ms;
            w.frames
        };
        self.latest.send_replace(Some(Arc::new(Frame {
            seq,
            jpeg: Bytes::from(jpeg),
        })));
    }

    /// Waits (up to `timeout`) for a frame newer than `after`; `None` on time-out or
    /// when the hub closes.
    pub async fn wait_newer(&self, after: u64, timeout: Duration) -> Option<Arc<Frame>> {
        let mut rx = self.latest.subscribe();
        let newer = rx.wait_for(|f| {
            self.closing.load(Ordering::SeqCst) || f.as_ref().is_some_and(|f| f.seq > after)
        });
        let frame = tokio::time::timeout(timeout, newer)
            .await
            .ok()?
            .ok()?
            .clone();
        // The wait ends on a newer frame or on closing; a closing hub sends nothing.
        frame.filter(|_| !self.is_closing())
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

    /// Frames published so far.
    pub fn frames(&self) -> u64 {
        self.window.lock().expect("stats").frames
    }

    /// What `/api/stats` answers.
    pub fn stats(&self) -> serde_json::Value {
        let fps = self.fps();
        let exposure = self.exposure.lock().expect("exposure").clone();
        let sync = self.sync.lock().expect("sync").as_ref().map(|s| s.json());
        let drift = self
            .drift
            .lock()
            .expect("drift")
            .as_ref()
            .map(|d| d.lock().expect("drift status").json());
        let clients: Vec<serde_json::Value> = self
            .meters
            .lock()
            .expect("meters")
            .iter()
            .map(|m| m.json())
            .collect();
        let video = self.video.lock().expect("video").clone().map(|v| {
            json!({
                "mime": v.init().map(|i| i.1),
                "dropped_frames": v.dropped_frames.load(Ordering::Relaxed),
                "ended": v.ended(),
            })
        });
        let w = self.window.lock().expect("stats");
        let recent: Vec<f64> = w.latencies.iter().map(|l| l.1).collect();
        let latency = crate::Latency::of(&recent);
        json!({
            "exposure_gains": exposure,
            "frames_per_s": fps,
            "frames": w.frames,
            // Capture (live cameras: the instant's capture time; else the read) to
            // publication: the latest frame's, and over the last 5 s.
            "latency_ms": w.latency_ms,
            "latency_ms_mean": latency.mean,
            "latency_ms_p95": latency.p95,
            "latency_ms_max": latency.max,
            "sync": sync,
            "drift": drift,
            "encode_ms": w.encode_ms,
            "connections": self.connections.load(Ordering::SeqCst),
            "stream_clients": self.streams.load(Ordering::SeqCst),
            // Each MJPEG and H.264 client: bytes sent, and per second over the last 2 s.
            "clients": clients,
            "video": video,
            "dropped_clients": self.dropped.load(Ordering::SeqCst),
            "frames_sent": self.frames_sent.load(Ordering::SeqCst),
            // The remap's inner loop, chosen for this CPU at run time.
            "kernel": hemicam_stitch::Kernel::best().name(),
        })
    }

    /// Stops waiting clients (the server is shutting down).
    pub fn close(&self) {
        self.closing.store(true, Ordering::SeqCst);
        self.latest.send_modify(|_| {});
    }

    /// Whether [`Hub::close`] was called.
    pub fn is_closing(&self) -> bool {
        self.closing.load(Ordering::SeqCst)
    }

    /// Stream clients that went away or were dropped while the hub was open.
    pub fn dropped_clients(&self) -> u64 {
        self.dropped.load(Ordering::SeqCst)
    }

    /// MJPEG and H.264 clients connected now.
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
/// `min_elevation`): the hub with its `/api/rig`, the HTTP server on `addr`, and the
/// pipeline's sink that shrinks every panorama to `stream_width` (0: as stitched) and
/// publishes it (the server stops when the sink is dropped). Returns the bound address
/// and the sink.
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
    let server = Server::start(addr, hub.clone())?;
    let bound = server.addr();
    let mut sink = ServerSink::new(hub, pano, stream, quality);
    sink._server = Some(server);
    Ok((bound, sink))
}

/// The HTTP server of a [`Hub`]: one thread with a tokio runtime. Dropping it stops the
/// server and closes its connections.
pub struct Server {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Binds `addr` and serves `hub` from a background thread.
    pub fn start(addr: &str, hub: Arc<Hub>) -> Result<Server> {
        let listener = std::net::TcpListener::bind(addr)
            .with_context(|| format!("--addr {addr}: cannot listen there"))?;
        let local = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .context("the HTTP server's runtime")?;
        let (stop, stopped) = tokio::sync::oneshot::channel();
        let thread = std::thread::Builder::new()
            .name("http".into())
            .spawn(move || {
                runtime.block_on(async move {
                    let Ok(listener) = tokio::net::TcpListener::from_std(listener) else {
                        return;
                    };
                    tokio::select! {
                        _ = accept_loop(listener, hub) => {}
                        _ = stopped => {}
                    }
                });
                // Dropping the runtime here cancels every connection's task.
            })?;
        Ok(Server {
            addr: local,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The connections open from each address.
type PerAddress = Arc<Mutex<HashMap<IpAddr, usize>>>;

/// A connection's slot: its share of [`MAX_CONNECTIONS`] and of its address's
/// [`MAX_PER_ADDRESS`], and its place in the hub's count, all given back when it drops.
struct Slot {
    _permit: tokio::sync::OwnedSemaphorePermit,
    per_address: PerAddress,
    ip: IpAddr,
    hub: Arc<Hub>,
}

impl Slot {
    /// A slot for a connection from `ip`, if both caps leave room.
    fn take(
        permits: &Arc<Semaphore>,
        per_address: &PerAddress,
        ip: IpAddr,
        hub: &Arc<Hub>,
    ) -> Option<Slot> {
        let mut open = per_address.lock().unwrap_or_else(|e| e.into_inner());
        let n = open.entry(ip).or_insert(0);
        if *n >= MAX_PER_ADDRESS {
            return None;
        }
        let permit = permits.clone().try_acquire_owned().ok()?;
        *n += 1;
        hub.connections.fetch_add(1, Ordering::SeqCst);
        Some(Slot {
            _permit: permit,
            per_address: per_address.clone(),
            ip,
            hub: hub.clone(),
        })
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.hub.connections.fetch_sub(1, Ordering::SeqCst);
        let mut open = self.per_address.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(n) = open.get_mut(&self.ip) {
            *n -= 1;
            if *n == 0 {
                open.remove(&self.ip);
            }
        }
    }
}

async fn accept_loop(listener: tokio::net::TcpListener, hub: Arc<Hub>) {
    let permits = Arc::new(Semaphore::new(MAX_CONNECTIONS));
    let per_address = PerAddress::default();
    loop {
        let Ok((tcp, peer)) = listener.accept().await else {
            // Out of descriptors, or a connection reset before it was accepted.
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        let Some(slot) = Slot::take(&permits, &per_address, peer.ip(), &hub) else {
            tokio::spawn(refuse(tcp));
            continue;
        };
        let _ = tcp.set_nodelay(true);
        let _ = socket2::SockRef::from(&tcp).set_send_buffer_size(SEND_BUFFER);
        let mut io = tokio_io_timeout::TimeoutStream::new(tcp);
        io.set_write_timeout(Some(WRITE_TIMEOUT));
        let hub = hub.clone();
        tokio::spawn(async move {
            serve_connection(Box::pin(io), hub).await;
            drop(slot);
        });
    }
}

/// Serves HTTP/1 on one connection `io` until it closes, with the limits of the module.
async fn serve_connection<I>(io: I, hub: Arc<Hub>)
where
    I: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let service = hyper::service::service_fn(|req| {
        let hub = hub.clone();
        async move { Ok::<_, Infallible>(route(&hub, &req).await) }
    });
    let _ = hyper::server::conn::http1::Builder::new()
        .timer(TokioTimer::new())
        .header_read_timeout(HEAD_TIMEOUT)
        .max_buf_size(MAX_REQUEST_HEAD)
        .title_case_headers(true)
        // A client that closes its sending side after the request still gets the answer.
        .half_close(true)
        .serve_connection(TokioIo::new(io), service)
        .await;
}

/// What the server answers to the bytes `request` sent on one connection that then
/// closes its sending side: the request head's fuzz target (`fuzz/`) and tests. The hub
/// is closed, so the frame endpoints answer at once instead of waiting for a frame.
#[doc(hidden)]
pub fn answer_raw(request: &[u8]) -> Vec<u8> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a one-thread tokio runtime");
    runtime.block_on(async {
        let hub = Hub::new("{}".into());
        hub.close();
        let (mut client, server) = tokio::io::duplex(64 * 1024);
        let served = tokio::spawn(serve_connection(server, hub));
        let mut answer = Vec::new();
        let talk = async {
            client.write_all(request).await?;
            client.shutdown().await?;
            client.read_to_end(&mut answer).await
        };
        let _ = tokio::time::timeout(Duration::from_secs(2), talk).await;
        served.abort();
        answer
    })
}

/// Answers 503 to a connection over the cap and closes it gracefully: what the client
/// sent is read and dropped for a moment, so that closing does not reset the
/// connection before the client has read the answer.
async fn refuse(mut tcp: tokio::net::TcpStream) {
    let busy =
        b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n";
    let linger = async {
        tcp.write_all(busy).await?;
        tcp.shutdown().await?;
        let mut sink = [0u8; 1024];
        while tcp.read(&mut sink).await? > 0 {}
        Ok::<_, std::io::Error>(())
    };
    let _ = tokio::time::timeout(WRITE_TIMEOUT, linger).await;
}

type Body = UnsyncBoxBody<Bytes, Infallible>;

fn full(bytes: impl Into<Bytes>) -> Body {
    Full::new(bytes.into()).boxed_unsync()
}

/// A response with the headers every answer carries.
fn respond(status: StatusCode, ctype: &'static str, body: Body) -> Response<Body> {
    let mut r = Response::new(body);
    *r.status_mut() = status;
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(ctype));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    r
}

fn text(status: StatusCode, body: &'static str) -> Response<Body> {
    respond(status, "text/plain", full(body))
}

async fn route<B>(hub: &Arc<Hub>, req: &Request<B>) -> Response<Body> {
    let head = req.method() == Method::HEAD;
    if req.method() != Method::GET && !head {
        let mut r = text(StatusCode::METHOD_NOT_ALLOWED, "GET only\n");
        r.headers_mut()
            .insert(header::ALLOW, HeaderValue::from_static("GET, HEAD"));
        return r;
    }
    let target = req.uri().path_and_query().map_or(0, |pq| pq.as_str().len());
    if target > MAX_TARGET {
        return text(StatusCode::URI_TOO_LONG, "request target too long\n");
    }
    let json = "application/json";
    // An absolute-form target's path is the same as an origin-form one's.
    match req.uri().path() {
        "/" | "/index.html" => respond(
            StatusCode::OK,
            "text/html; charset=utf-8",
            full(VIEWER_HTML),
        ),
        "/viewer.js" => respond(
            StatusCode::OK,
            "text/javascript; charset=utf-8",
            full(VIEWER_JS),
        ),
        "/api/rig" => respond(StatusCode::OK, json, full(hub.rig_json.clone())),
        "/api/stats" => {
            let body = serde_json::to_vec(&hub.stats()).unwrap_or_default();
            respond(StatusCode::OK, json, full(body))
        }
        "/api/frame.jpg" => {
            let after = req
                .uri()
                .query()
                .unwrap_or("")
                .split('&')
                .find_map(|kv| kv.strip_prefix("after="))
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0);
            match hub.wait_newer(after, LONG_POLL).await {
                Some(f) => {
                    if !head {
                        hub.frames_sent.fetch_add(1, Ordering::Relaxed);
                    }
                    let mut r = respond(StatusCode::OK, "image/jpeg", full(f.jpeg.clone()));
                    r.headers_mut()
                        .insert("x-frame-seq", HeaderValue::from(f.seq));
                    r
                }
                None => {
                    let mut r = text(StatusCode::SERVICE_UNAVAILABLE, "no new frame yet\n");
                    r.headers_mut()
                        .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
                    r
                }
            }
        }
        "/api/stream.mjpg" => {
            let ctype = "multipart/x-mixed-replace; boundary=hemicamframe";
            if head {
                return respond(StatusCode::OK, ctype, Empty::new().boxed_unsync());
            }
            respond(StatusCode::OK, ctype, mjpeg(hub.clone()))
        }
        "/api/stream.mp4" => {
            let Some(video) = hub.video.lock().expect("video").clone() else {
                return text(
                    StatusCode::NOT_FOUND,
                    "the compressed stream is off (serve --stream-codec h264)\n",
                );
            };
            let Some((init, mime)) = video.wait_init(LONG_POLL).await else {
                let mut r = text(StatusCode::SERVICE_UNAVAILABLE, "no stream yet\n");
                r.headers_mut()
                    .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
                return r;
            };
            let body = if head {
                Empty::new().boxed_unsync()
            } else {
                mp4_stream(hub.clone(), video, init)
            };
            let mut r = respond(StatusCode::OK, "video/mp4", body);
            if let Ok(v) = HeaderValue::from_str(&mime) {
                r.headers_mut().insert("x-mime", v);
            }
            r
        }
        _ => text(StatusCode::NOT_FOUND, "not found\n"),
    }
}

/// Counts a stream client (MJPEG or H.264) while its stream lives, with what it was
/// sent; one that goes away while the hub is open (closed by the client, or dropped for
/// not reading) counts as dropped.
struct StreamClient(Arc<Hub>, Arc<Meter>);

impl StreamClient {
    fn new(hub: Arc<Hub>, kind: &'static str) -> Self {
        hub.streams.fetch_add(1, Ordering::SeqCst);
        let meter = Arc::new(Meter {
            kind,
            since: Instant::now(),
            bytes: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
            recent: Mutex::new(VecDeque::new()),
        });
        hub.meters.lock().expect("meters").push(meter.clone());
        StreamClient(hub, meter)
    }
}

impl Drop for StreamClient {
    fn drop(&mut self) {
        self.0.streams.fetch_sub(1, Ordering::SeqCst);
        self.0
            .meters
            .lock()
            .expect("meters")
            .retain(|m| !Arc::ptr_eq(m, &self.1));
        if !self.0.is_closing() {
            self.0.dropped.fetch_add(1, Ordering::SeqCst);
        }
    }
}

/// The H.264 body: the initialisation segment, then every fragment from the newest key
/// frame on, until the hub closes or the encoder stops.
fn mp4_stream(hub: Arc<Hub>, video: Arc<crate::video::VideoHub>, init: Bytes) -> Body {
    use crate::video::Next;
    let client = StreamClient::new(hub, "h264");
    client.1.sent(init.len());
    let state = (client, video, 0u64);
    let first = futures_util::stream::once(async move { Ok(BodyFrame::data(init)) });
    let rest = futures_util::stream::unfold(state, |(client, video, mut last)| async move {
        loop {
            if client.0.is_closing() {
                return None;
            }
            match video.next(last) {
                Next::Fragment(f) => {
                    last = f.seq;
                    client.1.sent(f.bytes.len());
                    return Some((Ok(BodyFrame::data(f.bytes.clone())), (client, video, last)));
                }
                Next::Skipped(f) => {
                    client
                        .1
                        .skipped
                        .fetch_add(f.seq - last - 1, Ordering::Relaxed);
                    last = f.seq;
                    client.1.sent(f.bytes.len());
                    return Some((Ok(BodyFrame::data(f.bytes.clone())), (client, video, last)));
                }
                Next::Wait => video.wait_newer(last, Duration::from_secs(1)).await,
                Next::Ended => return None,
            }
        }
    });
    StreamBody::new(futures_util::StreamExt::chain(first, rest)).boxed_unsync()
}

/// The MJPEG body: every newer frame as one part, until the hub closes.
fn mjpeg(hub: Arc<Hub>) -> Body {
    let state = (
        StreamClient::new(hub, "mjpeg"),
        0u64,
        VecDeque::<Bytes>::new(),
    );
    let parts = futures_util::stream::unfold(state, |(client, mut last, mut pending)| async move {
        loop {
            if let Some(chunk) = pending.pop_front() {
                return Some((Ok(BodyFrame::data(chunk)), (client, last, pending)));
            }
            let hub = &client.0;
            if hub.is_closing() {
                return None;
            }
            let Some(f) = hub.wait_newer(last, Duration::from_secs(1)).await else {
                continue;
            };
            let head = format!(
                "--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\nX-Frame-Seq: {}\r\n\r\n",
                f.jpeg.len(),
                f.seq
            );
            client.1.sent(head.len() + f.jpeg.len() + 2);
            pending.extend([
                Bytes::from(head),
                f.jpeg.clone(),
                Bytes::from_static(b"\r\n"),
            ]);
            hub.frames_sent.fetch_add(1, Ordering::Relaxed);
            last = f.seq;
        }
    });
    StreamBody::new(parts).boxed_unsync()
}

/// The pipeline's sink for the live server.
pub struct ServerSink {
    hub: Arc<Hub>,
    /// The HTTP server, stopped when the sink is dropped.
    _server: Option<Server>,
    resizer: Option<Resizer>,
    size: (u32, u32),
    quality: u8,
    small: Vec<u8>,
    /// The compressed stream's encoder.
    video: Option<crate::video::VideoEncoder>,
    /// The same stream pushed to a server (`rtmp://`, `srt://`, …).
    push: Option<crate::FfmpegSink>,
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

    /// A sink that shrinks each `pano`-sized panorama to `stream`, encodes it as JPEG
    /// of `quality` and publishes it in `hub`.
    pub fn new(hub: Arc<Hub>, pano: (u32, u32), stream: (u32, u32), quality: u8) -> Self {
        ServerSink {
            hub,
            _server: None,
            resizer: (pano != stream).then(|| Resizer::new(pano, stream)),
            size: stream,
            quality,
            small: Vec::new(),
            video: None,
            push: None,
        }
    }

    /// Also offers the stream as H.264 at `bitrate` bits/s (`/api/stream.mp4`), for a
    /// source of `fps` frames per second.
    pub fn with_video(mut self, fps: f64, bitrate: u64) -> Result<Self> {
        let enc = crate::video::VideoEncoder::start(self.size, fps, bitrate)?;
        *self.hub.video.lock().expect("video") = Some(enc.hub().clone());
        self.video = Some(enc);
        Ok(self)
    }

    /// Also pushes the stream to `url` (`rtmp://`, `srt://`, `udp://`, `rtsp://`)
    /// through ffmpeg.
    pub fn with_push(mut self, url: &str, fps: f64) -> Result<Self> {
        self.push = Some(crate::FfmpegSink::push(url, self.size, fps)?);
        Ok(self)
    }
}

impl Sink for ServerSink {
    fn write(&mut self, index: u64, rgb: &[u8], captured: Instant) -> Result<()> {
        let t = Instant::now();
        let pixels = match &mut self.resizer {
            Some(r) => {
                r.resize(rgb, &mut self.small);
                &self.small[..]
            }
            None => rgb,
        };
        if let Some(v) = &mut self.video {
            v.push(pixels);
        }
        if let Some(p) = &mut self.push {
            p.write(index, pixels, captured)?;
        }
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
        drop(self.video.take());
        let pushed = match self.push.as_mut() {
            Some(p) => format!("; {}", p.finish()?),
            None => String::new(),
        };
        Ok(format!("{} frames served{pushed}", self.hub.frames()))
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
    fn hub_gives_each_waiter_the_newest_frame() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        let hub = Hub::new("{}".into());
        let short = Duration::from_millis(10);
        rt.block_on(async {
            assert!(hub.wait_newer(0, short).await.is_none());
            hub.publish(vec![1], Instant::now(), 0.0);
            hub.publish(vec![2], Instant::now(), 0.0);
            // A slow client that last saw nothing skips to the latest frame.
            let f = hub.wait_newer(0, short).await.expect("frame");
            assert_eq!((f.seq, &f.jpeg[..]), (2, &[2u8][..]));
            assert!(hub.wait_newer(2, short).await.is_none());
        });
        // A waiter is woken by a frame published from another thread.
        let h2 = hub.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            h2.publish(vec![3], Instant::now(), 0.0);
        });
        let f = rt.block_on(hub.wait_newer(2, Duration::from_secs(5)));
        assert_eq!(f.expect("woken").seq, 3);
        t.join().unwrap();
        // Closing wakes waiters with nothing.
        hub.close();
        assert!(rt
            .block_on(hub.wait_newer(3, Duration::from_secs(5)))
            .is_none());
    }
}
