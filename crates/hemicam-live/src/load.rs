//! The live system's throughput (`hemicam bench video`, `hemicam bench serve`): each
//! benchmark returns its figures as JSON and as one line for people.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hemicam_core::RigSpec;
use hemicam_sim::{render_camera, RenderSettings, World};
use hemicam_stitch::{Projection, RemapTable};
use serde_json::json;

use crate::stitcher::Mixing;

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

/// Camera rays per second of the simulator: the prototype rig in builtin:lobby,
/// 7 × 640 × 480 × `samples` thin-lens samples, the best of `repeat` runs.
pub fn simulate(samples: u32, repeat: u32) -> Result<Measured> {
    let rig = RigSpec::prototype().build()?;
    let world = World::Scene(hemicam_sim::scene::lobby());
    let settings = RenderSettings {
        samples: samples.max(1),
        ..Default::default()
    };
    let rays: u64 = rig
        .cameras
        .iter()
        .map(|c| c.intrinsics.width as u64 * c.intrinsics.height as u64 * settings.samples as u64)
        .sum();
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        for k in 0..rig.cameras.len() {
            std::hint::black_box(render_camera(&rig, k, &world, &settings));
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    let rate = rays as f64 / best;
    let threads = rayon::current_num_threads();
    Ok(Measured {
                json: json!({"bench": "simulate", "rig": "prototype", "scene": "builtin:lobby", "cameras": rig.cameras.len(),
                    "width": 640, "height": 480, "samples": settings.samples, "camera_rays": rays, "seconds": best,
                    "camera_rays_per_s": rate, "threads": threads}),
                line: format!(
                    "simulate: prototype rig, builtin:lobby, 7 × 640 × 480 × {} samples = {:.1} M camera rays in {:.2} s: {:.1} M rays/s on {} threads",
                    settings.samples,
                    rays as f64 * 1e-6,
                    best,
                    rate * 1e-6,
                    threads
                ),
            })
}

/// The per-frame stitch at the native equirect size on the current rayon pool: the
/// lobby through the prototype's f/2 lenses (true α and direct maps), `frames` frames
/// (after three warm-up ones) with the mixing compensation `mode`, the photometric
/// correction of jittered cameras if `photometric`, the remap's `kernel`; `export`
/// writes the frames, the remap as float maps and the output for the OpenCV peer.
pub fn stitch(
    mode: Mixing,
    photometric: bool,
    frames: u32,
    kernel: hemicam_stitch::Kernel,
    export: Option<std::path::PathBuf>,
) -> Result<Measured> {
    use hemicam_stitch::mixing::{Compensator, MixingSettings, Scratch};
    use hemicam_stitch::{Projection, RemapTable};
    // The export folder is made first, so a path that cannot be one fails before the run.
    if let Some(dir) = &export {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("--export {}: cannot create the folder", dir.display()))?;
    }
    let rig = RigSpec::prototype().build()?;
    // Inputs: the lobby through the prototype's f/2 lenses, and the true α maps.
    let world = World::Scene(hemicam_sim::scene::lobby());
    let settings = RenderSettings {
        samples: 4,
        ..Default::default()
    };
    let renders: Vec<_> = (0..rig.cameras.len())
        .map(|k| render_camera(&rig, k, &world, &settings))
        .collect();
    let inputs: Vec<Vec<u8>> = renders
        .iter()
        .map(|r| r.image.srgb8_interleaved())
        .collect();
    let projection = Projection::rig_equirect(&rig, Projection::native_equirect_width(&rig));
    let table = RemapTable::build(&rig, &projection);
    let used = table.source_usage();
    let mixing = mode == Mixing::Paper;
    let comps: Vec<Compensator> = if mixing {
        renders
            .iter()
            .zip(&used)
            .map(|(r, u)| Compensator::for_pixels(&r.alpha, &MixingSettings::default(), u))
            .collect()
    } else {
        Vec::new()
    };
    // The unmixing needs each camera's direct share β too: from a direct-lit frame.
    let unmixer = (mode == Mixing::Unmix).then(|| {
        let directs: Vec<Option<hemicam_core::image::Image<f32>>> = (0..rig.cameras.len())
            .map(|k| {
                let lit = |ill| render_camera(&rig, k, &World::Calibration(ill), &settings).image;
                let m = hemicam_calib::mixing::estimate_alpha(
                    &lit(hemicam_sim::scene::Illumination::AlphaMirror { level: 1.0 }),
                    Some(&lit(hemicam_sim::scene::Illumination::AlphaDirect {
                        level: 1.0,
                    })),
                    None,
                );
                m.ok().and_then(|m| m.direct)
            })
            .collect();
        let maps: Vec<hemicam_stitch::unmix::CameraMaps> = renders
            .iter()
            .zip(&directs)
            .map(|(r, d)| hemicam_stitch::unmix::CameraMaps {
                alpha: &r.alpha,
                direct: d.as_ref(),
            })
            .collect();
        hemicam_stitch::unmix::Unmixer::new(&rig, &maps, Some(&used), &Default::default())
    });
    let mut unmix_scratch = hemicam_stitch::unmix::UnmixScratch::default();
    let (w, h) = projection.size();
    let mut out = vec![0u8; (w * h * 3) as usize];
    let mut work: Vec<Vec<u8>> = inputs.clone();
    let mut scratch: Vec<Scratch> = vec![Scratch::default(); comps.len()];
    let correction = photometric.then(|| {
        let mut c = hemicam_stitch::photometric::Correction::every_camera(
            &hemicam_sim::photometric::jitter(&rig, &hemicam_sim::photometric::Jitter::default()),
        );
        c.restrict_to(
            &table,
            if mixing {
                hemicam_stitch::mixing::MAX_WINDOW / 2
            } else {
                0
            },
        );
        c
    });
    let (mut photometric_s, mut best_photometric) = (0.0, f64::INFINITY);
    // Per frame: fresh decoded frames (a copy stands in for decoding, untimed, done
    // the way the video reader decodes: the seven in parallel, so that they arrive in
    // the caches of the threads that stitch), then compensation of the band pixels in
    // place, then the remap.
    let (mut stitch_s, mut compensation_s) = (0.0, 0.0);
    // The fastest frame's stages too: on a shared machine the mean moves with the
    // neighbours' load, the minimum much less.
    let (mut best_compensation, mut best_remap) = (f64::INFINITY, f64::INFINITY);
    let mut best_frame = f64::INFINITY;
    use rayon::prelude::*;
    for i in 0..frames + 3 {
        work.par_iter_mut()
            .zip(&inputs)
            .for_each(|(wk, inp)| wk.copy_from_slice(inp));
        let t = Instant::now();
        if let Some(c) = &correction {
            work.par_iter_mut().zip(&c.cameras).for_each(|(wk, c)| {
                if let Some(c) = c {
                    c.apply_rgb8_kernel(kernel, wk);
                }
            });
        }
        let corrected = t.elapsed().as_secs_f64();
        if mixing {
            work.par_iter_mut()
                .zip(comps.par_iter().zip(scratch.par_iter_mut()))
                .for_each(|(wk, (c, s))| c.apply_rgb8_kernel(kernel, wk, s));
        }
        if let Some(u) = &unmixer {
            u.apply_rgb8(&mut work, &mut unmix_scratch);
        }
        let compensated = t.elapsed().as_secs_f64();
        let refs: Vec<&[u8]> = work.iter().map(|f| f.as_slice()).collect();
        table.apply_into_kernel(kernel, &refs, [0, 0, 0], &mut out);
        if i >= 3 {
            let stitched = t.elapsed().as_secs_f64();
            stitch_s += stitched;
            compensation_s += compensated - corrected;
            photometric_s += corrected;
            best_photometric = best_photometric.min(corrected);
            best_compensation = best_compensation.min(compensated - corrected);
            best_remap = best_remap.min(stitched - compensated);
            best_frame = best_frame.min(stitched);
        }
    }
    let fps = frames as f64 / stitch_s;
    let per_frame_ms = |s: f64| 1e3 * s / frames as f64;
    if let Some(dir) = export {
        // The seven frames side by side as one atlas (7·640 × 480), and float maps into it.
        let (sw, sh) = (640usize, 480usize);
        let mut atlas = vec![0u8; 7 * sw * sh * 3];
        for (k, f) in inputs.iter().enumerate() {
            for y in 0..sh {
                let dst = (y * 7 * sw + k * sw) * 3;
                atlas[dst..dst + sw * 3].copy_from_slice(&f[y * sw * 3..(y + 1) * sw * 3]);
            }
        }
        let img = hemicam_core::image::Image {
            width: (7 * sw) as u32,
            height: sh as u32,
            data: atlas.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        };
        hemicam_io::images::write_png_rgb8(&dir.join("atlas.png"), &img)?;
        let mut mapx = Vec::with_capacity((w * h) as usize * 4);
        let mut mapy = Vec::with_capacity((w * h) as usize * 4);
        for t in table.taps() {
            let (x, y) = if t.camera == hemicam_stitch::remap::NO_CAMERA {
                (-10.0f32, -10.0f32)
            } else {
                let (i, j) = (t.index as usize % sw, t.index as usize / sw);
                let wt = t.weights.map(|v| v as f32 / 256.0);
                (
                    (t.camera as usize * sw + i) as f32 + wt[1] + wt[3],
                    j as f32 + wt[2] + wt[3],
                )
            };
            mapx.extend_from_slice(&x.to_le_bytes());
            mapy.extend_from_slice(&y.to_le_bytes());
        }
        hemicam_io::atomic::write_atomic(&dir.join("mapx.f32"), &mapx)?;
        hemicam_io::atomic::write_atomic(&dir.join("mapy.f32"), &mapy)?;
        hemicam_io::atomic::write_atomic(&dir.join("size.txt"), format!("{w} {h}\n").as_bytes())?;
    }
    let threads = rayon::current_num_threads();
    Ok(Measured {
        json: json!({"projection": "equirect", "width": w, "height": h, "frames_per_s": fps, "mixing": mode.name(), "threads": threads,
                "photometric": photometric, "photometric_ms": per_frame_ms(photometric_s), "best_photometric_ms": if photometric { 1e3 * best_photometric } else { 0.0 },
                "compensation_ms": per_frame_ms(compensation_s), "remap_ms": per_frame_ms(stitch_s - compensation_s - photometric_s),
                "kernel": kernel.name(), "best_compensation_ms": 1e3 * best_compensation, "best_remap_ms": 1e3 * best_remap,
                "best_frame_ms": 1e3 * best_frame}),
        line: format!(
        "stitch: 7 × 640 × 480 RGB8 → {w}×{h} equirect, mixing {}, photometric {}: {fps:.1} frames/s on {threads} thread(s) ({:.1} % of pixels interpolated; per frame: photometric {:.2} ms, compensation {:.2} ms, remap {:.2} ms with the {} kernel; fastest frame's: {:.2} and {:.2} ms)",
        mode.name(),
        if photometric { "on" } else { "off" },
        100.0 * table.interpolated_fraction(),
        per_frame_ms(photometric_s),
        per_frame_ms(compensation_s),
        per_frame_ms(stitch_s - compensation_s - photometric_s),
        kernel.name(),
        1e3 * best_compensation,
        1e3 * best_remap,
        ),
    })
}
