//! The live system's throughput (`hemicam bench video`, `hemicam bench serve`): each
//! benchmark returns its figures as JSON and as one line for people.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hemicam_core::RigSpec;
use hemicam_stitch::{Projection, RemapTable};
use serde_json::json;

use crate::{open_source, Cancel, ImageSequenceSink, Pipeline, SimSource, Source, Stitcher};

/// A benchmark's figures: for scripts and for people.
pub struct Measured {
    /// Every figure, as JSON.
    pub json: serde_json::Value,
    /// One line that says what was measured.
    pub line: String,
}

/// Adds deterministic sensor-like noise (±3 levels, triangular) to a frame.
fn add_noise(frame: &mut [u8], seed: u64) {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    for v in frame.iter_mut() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let n = ((s & 3) as i32) - ((s >> 2 & 3) as i32);
        *v = (*v as i32 + n).clamp(0, 255) as u8;
    }
}

/// Frame folders → native equirect → numbered frames: `seconds` × `fps` frames of the
/// moving lobby (with sensor noise if `noise`) rendered first, then stitched as fast as
/// the pipeline goes (into JPEG if `jpeg`, else PNG), in `keep` or a temporary folder;
/// `on_frame` sees each panorama written.
pub fn video(
    seconds: f64,
    fps: f64,
    noise: bool,
    jpeg: bool,
    keep: Option<std::path::PathBuf>,
    on_frame: Option<&(dyn Fn(u64) + Sync)>,
) -> Result<Measured> {
    if !(seconds > 0.0 && fps > 0.0 && seconds * fps <= 100_000.0) {
        bail!("--seconds and --fps must be positive (and at most 100 000 frames)");
    }
    let rig = RigSpec::prototype().build()?;
    let tmp;
    let root = match &keep {
        Some(k) => {
            std::fs::create_dir_all(k).with_context(|| k.display().to_string())?;
            k.clone()
        }
        None => {
            tmp = std::env::temp_dir().join(format!("hemicam-bench-video-{}", std::process::id()));
            tmp.clone()
        }
    };
    let input = root.join("input");
    let output = root.join("output");
    for p in [&input, &output] {
        if p.exists() {
            bail!("{}: exists; give --keep an empty folder", p.display());
        }
    }
    let frames = (seconds * fps).round() as u64;
    // The input: the moving lobby, as the cameras would have recorded it.
    eprintln!(
        "rendering {frames} frames × {} cameras into {}",
        rig.cameras.len(),
        input.display()
    );
    let mut live = SimSource::new(&rig, "lobby", fps)?;
    let mut bufs = vec![Vec::new(); rig.cameras.len()];
    for cam in &rig.cameras {
        let dir = input.join(&cam.name);
        std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
    }
    let t0 = Instant::now();
    for i in 0..frames {
        Source::read(&mut live, i, i as f64 / fps, &mut bufs)?;
        use rayon::prelude::*;
        bufs.par_iter_mut()
            .zip(&rig.cameras)
            .enumerate()
            .try_for_each(|(k, (b, cam))| -> Result<()> {
                if noise {
                    add_noise(b, i * 16 + k as u64);
                }
                let k = cam.intrinsics;
                let png = hemicam_io::images::png_fast_from_rgb8_bytes(b, k.width, k.height)
                    .map_err(anyhow::Error::msg)?;
                let path = input.join(&cam.name).join(format!("{i:06}.png"));
                hemicam_io::atomic::write_replace(&path, &png)?;
                Ok(())
            })?;
    }
    let render_s = t0.elapsed().as_secs_f64();
    let input_bytes: u64 = walk_bytes(&input);
    // The measured run: frame folders → native equirect → numbered PNGs.
    let projection = Projection::rig_equirect(&rig, Projection::native_equirect_width(&rig));
    let table = RemapTable::build(&rig, &projection);
    let (w, h) = (table.width(), table.height());
    let mut stitcher = Stitcher::new(table, Vec::new());
    let source = open_source(&input.to_string_lossy(), &rig, fps)?;
    let gpano = crate::stitcher::gpano_of(&projection);
    let sink = Box::new(ImageSequenceSink::create(&output, jpeg, (w, h), gpano)?);
    let mut pipeline = Pipeline::new(source, &mut stitcher, sink);
    if let Some(f) = on_frame {
        pipeline = pipeline.on_frame(f);
    }
    let report = pipeline.run()?;
    let output_bytes = walk_bytes(&output);
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&root);
    }
    let threads = rayon::current_num_threads();
    Ok(Measured {
        json: json!({
            "bench": "video", "source": "frame folders (camK/%06d.png)", "sink": if jpeg { "numbered JPEG (4:2:0, quality 90, GPano)" } else { "numbered PNG (fast compression)" },
            "frames": report.frames, "fps_of_sequence": fps, "seconds_of_sequence": seconds,
            "noise": noise, "width": w, "height": h, "threads": threads,
            "frames_per_s": report.frames_per_s, "wall_s": report.seconds,
            "ms_per_frame": report.ms_per_frame,
            "input_mb": input_bytes as f64 / 1e6, "output_mb": output_bytes as f64 / 1e6,
            "render_input_s": render_s,
        }),
        line: format!(
            "video: {} frames of 7 × 640 × 480 PNG{} → {w}×{h} {} in {:.1} s: {:.1} frames/s on {threads} threads; per frame decode {:.1} ms, stitch {:.1} ms, encode {:.1} ms (stages overlap)",
            report.frames,
            if noise { " (with sensor noise)" } else { "" },
            if jpeg { "JPEG" } else { "PNG" },
            report.seconds,
            report.frames_per_s,
            report.ms_per_frame.decode,
            report.ms_per_frame.stitch,
            report.ms_per_frame.encode
        ),
    })
}

fn walk_bytes(dir: &std::path::Path) -> u64 {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    rd.filter_map(|e| e.ok())
        .map(|e| {
            let p = e.path();
            if p.is_dir() {
                walk_bytes(&p)
            } else {
                e.metadata().map(|m| m.len()).unwrap_or(0)
            }
        })
        .sum()
}

/// Resident memory of this process (MB), from /proc.
pub fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// The body of an HTTP/1.1 response sent with `Transfer-Encoding: chunked` (as the
/// server sends its MJPEG stream), read through the chunk framing.
pub struct Chunked<R> {
    inner: R,
    left: usize,
    done: bool,
}

impl<R: BufRead> Chunked<R> {
    /// Reads the body that follows the response head already read from `inner`.
    pub fn new(inner: R) -> Self {
        Chunked {
            inner,
            left: 0,
            done: false,
        }
    }
}

impl<R: BufRead> Read for Chunked<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.done || buf.is_empty() {
            return Ok(0);
        }
        if self.left == 0 {
            let mut line = String::new();
            self.inner.read_line(&mut line)?;
            if line == "\r\n" {
                // The CRLF that ends the previous chunk.
                line.clear();
                self.inner.read_line(&mut line)?;
            }
            let size = line.trim().split(';').next().unwrap_or("");
            self.left = usize::from_str_radix(size, 16).map_err(|_| {
                std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!("chunk size {line:?}"),
                )
            })?;
            if self.left == 0 {
                self.done = true;
                return Ok(0);
            }
        }
        let take = buf.len().min(self.left);
        let n = self.inner.read(&mut buf[..take])?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        self.left -= n;
        Ok(n)
    }
}

/// One MJPEG client: reads parts until `stop`, counting frames.
fn mjpeg_client(
    addr: std::net::SocketAddr,
    stop: Arc<AtomicBool>,
    frames: Arc<AtomicU64>,
) -> Result<()> {
    let mut s = TcpStream::connect(addr)?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    s.write_all(b"GET /api/stream.mjpg HTTP/1.1\r\nHost: bench\r\n\r\n")?;
    let mut r = BufReader::new(s);
    let mut line = String::new();
    r.read_line(&mut line)?;
    if !line.contains(" 200 ") {
        bail!("stream: {line}");
    }
    // The response head, then the multipart body in chunks.
    while line != "\r\n" {
        line.clear();
        if r.read_line(&mut line)? == 0 {
            bail!("stream: the response head ended early");
        }
    }
    let mut r = BufReader::new(Chunked::new(r));
    let mut body = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        let mut len = None;
        loop {
            line.clear();
            if r.read_line(&mut line)? == 0 {
                return Ok(());
            }
            if let Some(v) = line.strip_prefix("Content-Length: ") {
                len = v.trim().parse::<usize>().ok();
            }
            if line == "\r\n" && len.is_some() {
                break;
            }
        }
        body.resize(len.unwrap_or(0) + 2, 0);
        r.read_exact(&mut body)?;
        if !body.starts_with(&[0xFF, 0xD8]) {
            bail!("stream: a part is not a JPEG");
        }
        frames.fetch_add(1, Ordering::Relaxed);
    }
    Ok(())
}

/// The live server under load: the live lobby stitched in real time and streamed at
/// `stream_width`, `seconds` alone, then `seconds` with `clients` MJPEG clients and one
/// that never reads (which must be dropped); `progress` sees each phase's figures.
pub fn serve(
    clients: usize,
    seconds: f64,
    stream_width: u32,
    progress: &dyn Fn(&str),
) -> Result<Measured> {
    if !(1.0..=600.0).contains(&seconds) || clients > 200 {
        bail!("--seconds must be 1…600 and --clients at most 200");
    }
    let rig = RigSpec::prototype().build()?;
    let projection = Projection::rig_equirect(&rig, Projection::native_equirect_width(&rig));
    let Projection::Equirect { min_elevation, .. } = projection else {
        unreachable!()
    };
    let table = RemapTable::build(&rig, &projection);
    let pano = (table.width(), table.height());
    let (addr, sink) =
        crate::server::start_live("127.0.0.1:0", &rig, pano, min_elevation, stream_width, 80)?;
    let (hub, stream) = (sink.hub().clone(), sink.stream_size());
    let source = open_source("sim:lobby", &rig, 30.0)?;
    let sink = Box::new(sink);
    let cancel = Cancel::new();
    let stop_pipeline = cancel.clone();
    let pipeline = std::thread::spawn(move || {
        let mut stitcher = Stitcher::new(table, Vec::new());
        Pipeline::new(source, &mut stitcher, sink)
            .realtime(true)
            .looping(true)
            .cancel(&cancel)
            .run()
    });
    let published = || hub.stats()["frames"].as_u64().unwrap_or(0);
    let phase = |label: &str| -> (f64, f64) {
        // Frames published over the phase, and the peak memory.
        let (f0, t0) = (published(), Instant::now());
        let mut peak = rss_mb();
        while t0.elapsed().as_secs_f64() < seconds {
            std::thread::sleep(Duration::from_millis(200));
            peak = peak.max(rss_mb());
        }
        let fps = (published() - f0) as f64 / t0.elapsed().as_secs_f64();
        progress(&format!(
            "{label}: {fps:.1} frames/s, peak memory {peak:.0} MB"
        ));
        (fps, peak)
    };
    // Warm up, then alone.
    std::thread::sleep(Duration::from_secs(2));
    let (fps_alone, rss_alone) = phase("stitcher alone");
    // Loaded: the clients, and one that connects and never reads.
    let stop = Arc::new(AtomicBool::new(false));
    let counters: Vec<Arc<AtomicU64>> = (0..clients).map(|_| Arc::new(AtomicU64::new(0))).collect();
    let handles: Vec<_> = counters
        .iter()
        .map(|c| {
            let (stop, c) = (stop.clone(), c.clone());
            std::thread::spawn(move || mjpeg_client(addr, stop, c))
        })
        .collect();
    let mut stalled = TcpStream::connect(addr).context("stalled client")?;
    stalled.write_all(b"GET /api/stream.mjpg HTTP/1.1\r\nHost: stalled\r\n\r\n")?;
    let dropped_before = hub.dropped_clients();
    std::thread::sleep(Duration::from_secs(1));
    let c0: Vec<u64> = counters.iter().map(|c| c.load(Ordering::Relaxed)).collect();
    let t_clients = Instant::now();
    let (fps_loaded, rss_loaded) = phase(&format!("with {clients} clients"));
    let client_fps: Vec<f64> = counters
        .iter()
        .zip(&c0)
        .map(|(c, &a)| (c.load(Ordering::Relaxed) - a) as f64 / t_clients.elapsed().as_secs_f64())
        .collect();
    let stalled_dropped = hub.dropped_clients() > dropped_before;
    let streams_during = hub.stream_clients();
    stop.store(true, Ordering::SeqCst);
    let mut client_errors = 0;
    for h in handles {
        if !matches!(h.join(), Ok(Ok(()))) {
            client_errors += 1;
        }
    }
    drop(stalled);
    stop_pipeline.cancel();
    let report = pipeline
        .join()
        .map_err(|_| anyhow::anyhow!("the pipeline panicked"))??;
    let min = client_fps.iter().copied().fold(f64::INFINITY, f64::min);
    let mean = client_fps.iter().sum::<f64>() / client_fps.len().max(1) as f64;
    let drop_percent = 100.0 * (1.0 - fps_loaded / fps_alone.max(1e-9));
    let threads = rayon::current_num_threads();
    Ok(Measured {
        json: json!({
            "bench": "serve", "source": "sim:lobby (30 fps, real time)", "stitched": {"width": pano.0, "height": pano.1},
            "stream": {"width": stream.0, "height": stream.1}, "threads": threads, "clients": clients,
            "frames_per_s_alone": fps_alone, "frames_per_s_with_clients": fps_loaded, "drop_percent": drop_percent,
            "client_frames_per_s_min": if clients > 0 { min } else { 0.0 }, "client_frames_per_s_mean": mean,
            "client_errors": client_errors, "stalled_client_dropped": stalled_dropped,
            "stream_clients_during_load": streams_during,
            "rss_mb_alone": rss_alone, "rss_mb_with_clients": rss_loaded,
            "ms_per_frame": report.ms_per_frame,
        }),
        line: format!(
            "serve: {}×{} stitched, {}×{} streamed: {fps_alone:.1} frames/s alone, {fps_loaded:.1} with {clients} MJPEG clients ({drop_percent:+.1} % drop); clients got {min:.1}–{mean:.1} frames/s; stalled client dropped: {stalled_dropped}; memory {rss_alone:.0} → {rss_loaded:.0} MB",
            pano.0, pano.1, stream.0, stream.1
        ),
    })
}
