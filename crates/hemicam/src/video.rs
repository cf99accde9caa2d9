//! Video: seven streams in, panoramas out, as a bounded pipeline.
//!
//! A reader thread decodes (or renders) the seven frames of each instant, the stitcher
//! turns them into a panorama, and a writer thread encodes and stores or publishes it.
//! The stages hand frames over through channels of one slot, and every buffer comes
//! from a small fixed pool, so a slow stage holds the others back (back-pressure) and
//! memory stays bounded. Ctrl-C stops the reader; the frames in flight are finished and
//! the sink closed cleanly.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use hemicam_core::Rig;

/// Set by Ctrl-C: the reader stops and the pipeline drains.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Installs the Ctrl-C handler (once): the first press stops cleanly, a second one
/// exits at once.
pub fn install_ctrl_c() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = ctrlc::set_handler(|| {
            if STOP.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!("\nhemicam: stopping after the frames in flight (Ctrl-C again to quit now)");
        });
    });
}

/// File extensions of videos, read and written through ffmpeg.
pub const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "mkv", "webm", "avi", "mov", "m4v"];

/// Where frames come from.
pub trait Source: Send {
    /// Frames in the source, when it ends.
    fn len(&self) -> Option<u64>;
    /// Nominal frame rate.
    fn fps(&self) -> f64;
    /// Reads frame `index` (at time `t` seconds, for live sources) into one interleaved
    /// RGB8 buffer per camera; `false` at the end.
    fn read(&mut self, index: u64, t: f64, frames: &mut [Vec<u8>]) -> Result<bool>;
    /// What it is, for messages.
    fn describe(&self) -> String;
}

/// Opens `spec`: `sim:lobby` (or `sim:SCENE` with any scene `simulate --scene` takes),
/// a folder of per-camera frame folders (`camK/000000.png …`), or a folder of
/// per-camera videos (`camK.mp4 …`, read through ffmpeg).
pub fn open_source(spec: &str, rig: &Rig, fps: f64) -> Result<Box<dyn Source>> {
    if let Some(scene) = spec.strip_prefix("sim:") {
        return Ok(Box::new(SimSource::new(rig, scene, fps)?));
    }
    let dir = Path::new(spec);
    if !dir.exists() {
        bail!(
            "{spec}: source not found (expected a folder with cam0/ … or cam0.mp4 …, or sim:lobby)"
        );
    }
    if !dir.is_dir() {
        bail!("{spec}: the source must be a folder with cam0/ … or cam0.mp4 …, or sim:lobby");
    }
    let first = &rig.cameras[0].name;
    if dir.join(first).is_dir() {
        return Ok(Box::new(ImageSequence::open(dir, rig, fps)?));
    }
    if find_video(dir, first).is_some() {
        return Ok(Box::new(FfmpegSource::open(dir, rig, fps)?));
    }
    bail!(
        "{spec}: holds neither {first}/ (frame folders) nor {first}.mp4 (videos) — expected one per camera ({})",
        rig.cameras
            .iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

fn find_video(dir: &Path, name: &str) -> Option<PathBuf> {
    VIDEO_EXTENSIONS
        .iter()
        .map(|e| dir.join(format!("{name}.{e}")))
        .find(|p| p.is_file())
}

/// Frame folders `camK/` of PNG or JPEG files, in name order.
pub struct ImageSequence {
    files: Vec<Vec<PathBuf>>,
    sizes: Vec<(String, u32, u32)>,
    fps: f64,
    dir: PathBuf,
}

impl ImageSequence {
    /// Lists every camera's frames and checks that the counts agree.
    pub fn open(dir: &Path, rig: &Rig, fps: f64) -> Result<Self> {
        let mut files = Vec::new();
        for cam in &rig.cameras {
            let sub = dir.join(&cam.name);
            let entries = std::fs::read_dir(&sub).with_context(|| {
                format!("{}: cannot read the frames of {}", sub.display(), cam.name)
            })?;
            let mut list: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    let ext = p
                        .extension()
                        .and_then(|e| e.to_str())
                        .unwrap_or("")
                        .to_ascii_lowercase();
                    let hidden = p
                        .file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with('.'));
                    !hidden && ["png", "jpg", "jpeg"].contains(&ext.as_str())
                })
                .collect();
            list.sort();
            if list.is_empty() {
                bail!(
                    "{}: no frames (PNG or JPEG) for {}",
                    sub.display(),
                    cam.name
                );
            }
            files.push(list);
        }
        let counts: Vec<usize> = files.iter().map(|f| f.len()).collect();
        if counts.iter().any(|&c| c != counts[0]) {
            let listed: Vec<String> = rig
                .cameras
                .iter()
                .zip(&counts)
                .map(|(c, n)| format!("{} {n}", c.name))
                .collect();
            bail!(
                "{}: the cameras have different frame counts ({})",
                dir.display(),
                listed.join(", ")
            );
        }
        Ok(ImageSequence {
            files,
            sizes: rig
                .cameras
                .iter()
                .map(|c| (c.name.clone(), c.intrinsics.width, c.intrinsics.height))
                .collect(),
            fps,
            dir: dir.to_path_buf(),
        })
    }
}

impl Source for ImageSequence {
    fn len(&self) -> Option<u64> {
        Some(self.files[0].len() as u64)
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn read(&mut self, index: u64, _t: f64, frames: &mut [Vec<u8>]) -> Result<bool> {
        let i = index as usize;
        if i >= self.files[0].len() {
            return Ok(false);
        }
        use rayon::prelude::*;
        frames
            .par_iter_mut()
            .zip(&self.files)
            .zip(&self.sizes)
            .try_for_each(|((buf, files), (name, w, h))| -> Result<()> {
                let path = &files[i];
                read_frame_into(path, &format!("frame {i} of {name}"), (*w, *h), buf)
            })?;
        Ok(true)
    }

    fn describe(&self) -> String {
        format!(
            "{} ({} frames per camera)",
            self.dir.display(),
            self.files[0].len()
        )
    }
}

/// Reads one camera's frame into `buf` (interleaved RGB8), refusing other channel
/// counts and sizes other than the rig's `(w, h)`; `what` names it in errors
/// ("frame of cam3", "frame 12 of cam3").
pub fn read_frame_into(
    path: &Path,
    what: &str,
    (w, h): (u32, u32),
    buf: &mut Vec<u8>,
) -> Result<()> {
    let (fw, fh) =
        hemicam_io::images::read_rgb8_into(path, buf).with_context(|| what.to_string())?;
    if (fw, fh) != (w, h) {
        bail!(
            "{}: {what} is {fw}×{fh}, the rig says {w}×{h}",
            path.display()
        );
    }
    Ok(())
}

/// Says whether an ffmpeg tool can run, with how to get it when not.
fn require_tool(tool: &str) -> Result<()> {
    match Command::new(tool)
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
            "{tool} is not installed (it reads and writes video files): install it with your package manager, e.g. `apt install ffmpeg`, or use frame folders instead"
        ),
        Err(e) => Err(anyhow!("{tool}: cannot run it: {e}")),
    }
}

/// Per-camera video files decoded by the system ffmpeg into raw RGB.
pub struct FfmpegSource {
    decoders: Vec<(String, PathBuf, Child, ChildStdout, usize)>,
    frames: Option<u64>,
    fps: f64,
    dir: PathBuf,
}

impl FfmpegSource {
    /// Probes every camera's video (size, frame count) and starts its decoder.
    pub fn open(dir: &Path, rig: &Rig, fps: f64) -> Result<Self> {
        require_tool("ffmpeg")?;
        require_tool("ffprobe")?;
        let mut counts = Vec::new();
        let mut decoders = Vec::new();
        for cam in &rig.cameras {
            let path = find_video(dir, &cam.name).with_context(|| {
                format!(
                    "{}: no video for {} ({}.mp4 …)",
                    dir.display(),
                    cam.name,
                    cam.name
                )
            })?;
            let probe = Command::new("ffprobe")
                .args(["-v", "error", "-select_streams", "v:0", "-count_packets"])
                .args(["-show_entries", "stream=width,height,nb_read_packets"])
                .args(["-of", "csv=p=0"])
                .arg(&path)
                .output()
                .with_context(|| format!("{}: ffprobe", path.display()))?;
            let text = String::from_utf8_lossy(&probe.stdout);
            let fields: Vec<u64> = text
                .trim()
                .split(',')
                .filter_map(|f| f.trim().parse().ok())
                .collect();
            if !probe.status.success() || fields.len() < 3 {
                bail!(
                    "{}: not a readable video of {} ({})",
                    path.display(),
                    cam.name,
                    String::from_utf8_lossy(&probe.stderr).trim()
                );
            }
            let k = cam.intrinsics;
            if (fields[0], fields[1]) != (k.width as u64, k.height as u64) {
                bail!(
                    "{}: the video of {} is {}×{}, the rig says {}×{}",
                    path.display(),
                    cam.name,
                    fields[0],
                    fields[1],
                    k.width,
                    k.height
                );
            }
            counts.push((cam.name.clone(), fields[2]));
            let mut child = Command::new("ffmpeg")
                .args(["-v", "error", "-nostdin", "-i"])
                .arg(&path)
                .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .with_context(|| format!("{}: cannot start ffmpeg", path.display()))?;
            let out = child.stdout.take().expect("piped");
            decoders.push((
                cam.name.clone(),
                path,
                child,
                out,
                (k.width * k.height * 3) as usize,
            ));
        }
        if counts.iter().any(|c| c.1 != counts[0].1) {
            let listed: Vec<String> = counts.iter().map(|(n, c)| format!("{n} {c}")).collect();
            bail!(
                "{}: the cameras' videos have different frame counts ({})",
                dir.display(),
                listed.join(", ")
            );
        }
        Ok(FfmpegSource {
            decoders,
            frames: counts.first().map(|c| c.1),
            fps,
            dir: dir.to_path_buf(),
        })
    }
}

impl Source for FfmpegSource {
    fn len(&self) -> Option<u64> {
        self.frames
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn read(&mut self, index: u64, _t: f64, frames: &mut [Vec<u8>]) -> Result<bool> {
        let mut ended = 0;
        for ((name, path, child, out, size), buf) in self.decoders.iter_mut().zip(frames.iter_mut())
        {
            buf.resize(*size, 0);
            let mut got = 0;
            while got < *size {
                match out.read(&mut buf[got..]) {
                    Ok(0) => break,
                    Ok(n) => got += n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => bail!(
                        "{}: reading {name}'s frames from ffmpeg: {e}",
                        path.display()
                    ),
                }
            }
            if got == 0 {
                let status = child.wait()?;
                if !status.success() {
                    let mut err = String::new();
                    if let Some(mut s) = child.stderr.take() {
                        let _ = s.read_to_string(&mut err);
                    }
                    bail!(
                        "{}: ffmpeg failed on {name}'s video at frame {index} ({status}): {}",
                        path.display(),
                        err.lines().last().unwrap_or("").trim()
                    );
                }
                ended += 1;
            } else if got < *size {
                bail!(
                    "{}: {name}'s video ended inside frame {index} ({got} of {size} bytes)",
                    path.display()
                );
            }
        }
        match ended {
            0 => Ok(true),
            n if n == self.decoders.len() => Ok(false),
            _ => bail!(
                "{}: some cameras' videos ended at frame {index} and others did not",
                self.dir.display()
            ),
        }
    }

    fn describe(&self) -> String {
        format!(
            "{} (videos through ffmpeg, {} frames)",
            self.dir.display(),
            self.frames.map(|f| f.to_string()).unwrap_or("?".into())
        )
    }
}

/// The live simulator: a moving scene traced frame by frame (see
/// [`hemicam_sim::LiveScene`]).
pub struct SimSource {
    live: hemicam_sim::LiveScene,
    fps: f64,
    name: String,
}

impl SimSource {
    /// Prepares the scene `spec` (`lobby` or anything `simulate --scene` takes).
    pub fn new(rig: &Rig, spec: &str, fps: f64) -> Result<Self> {
        let full = if spec == "lobby" {
            "builtin:lobby".to_string()
        } else {
            spec.to_string()
        };
        let scene =
            match crate::cmd_simulate::load_scene(&full).with_context(|| format!("sim:{spec}"))? {
                crate::cmd_simulate::SceneSpec::World(hemicam_sim::World::Scene(s)) => s,
                _ => bail!(
                "sim:{spec}: the live simulator renders ordinary scenes, not calibration set-ups"
            ),
            };
        let t = Instant::now();
        let source = SimSource::from_scene(rig, &scene, fps);
        let live = &source.live;
        eprintln!(
            "live simulator: sim:{spec} ready in {:.1} s ({:.1} % of the pixels can see motion)",
            t.elapsed().as_secs_f64(),
            100.0 * live.candidate_pixels() as f64
                / rig
                    .cameras
                    .iter()
                    .map(|c| (c.intrinsics.width * c.intrinsics.height) as f64)
                    .sum::<f64>()
        );
        Ok(SimSource {
            name: spec.to_string(),
            ..source
        })
    }

    /// The live simulator of an ordinary scene through `rig`, quietly.
    pub fn from_scene(rig: &Rig, scene: &hemicam_sim::Scene, fps: f64) -> Self {
        SimSource {
            live: hemicam_sim::LiveScene::new(rig, scene, 1.0),
            fps,
            name: "scene".into(),
        }
    }
}

impl Source for SimSource {
    fn len(&self) -> Option<u64> {
        None
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn read(&mut self, _index: u64, t: f64, frames: &mut [Vec<u8>]) -> Result<bool> {
        self.live.render_into(t, frames);
        Ok(true)
    }

    fn describe(&self) -> String {
        format!("sim:{} (live, {} fps)", self.name, self.fps)
    }
}

/// Where panoramas go.
pub trait Sink: Send {
    /// Takes panorama `index` (interleaved RGB8, `width`×`height`) captured at `captured`.
    fn write(&mut self, index: u64, rgb: &[u8], captured: Instant) -> Result<()>;
    /// Closes the output; returns what was written, for the summary.
    fn finish(&mut self) -> Result<String>;
    /// The exposure gains tracked up to the next panorama (per camera: red, green, blue),
    /// for sinks that report them.
    fn exposure(&mut self, _gains: &[[f64; 3]]) {}
}

/// A folder of numbered frames, each written whole (temporary name, then renamed).
pub struct ImageSequenceSink {
    dir: PathBuf,
    jpeg: bool,
    width: u32,
    height: u32,
    gpano: Option<hemicam_io::images::GPano>,
    written: u64,
}

impl ImageSequenceSink {
    /// Creates `dir` (which must be missing or empty).
    pub fn create(
        dir: &Path,
        jpeg: bool,
        (width, height): (u32, u32),
        gpano: Option<hemicam_io::images::GPano>,
    ) -> Result<Self> {
        if dir.is_file() {
            bail!("{}: exists and is not a folder", dir.display());
        }
        if dir.is_dir()
            && std::fs::read_dir(dir)
                .with_context(|| dir.display().to_string())?
                .next()
                .is_some()
        {
            bail!(
                "{}: already holds files; give an empty or new folder (nothing was overwritten)",
                dir.display()
            );
        }
        crate::files::ensure_dir(dir)?;
        Ok(ImageSequenceSink {
            dir: dir.to_path_buf(),
            jpeg,
            width,
            height,
            gpano,
            written: 0,
        })
    }
}

impl Sink for ImageSequenceSink {
    fn write(&mut self, index: u64, rgb: &[u8], _captured: Instant) -> Result<()> {
        let (bytes, ext) = if self.jpeg {
            (
                hemicam_io::images::jpeg_from_rgb8_bytes(
                    rgb,
                    self.width,
                    self.height,
                    90,
                    true,
                    self.gpano,
                ),
                "jpg",
            )
        } else {
            (
                hemicam_io::images::png_fast_from_rgb8_bytes(rgb, self.width, self.height),
                "png",
            )
        };
        let path = self.dir.join(format!("{index:06}.{ext}"));
        let bytes = bytes.map_err(|e| anyhow!("{}: {e}", path.display()))?;
        hemicam_io::atomic::write_replace(&path, &bytes)?;
        self.written += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<String> {
        Ok(format!("{} frames in {}", self.written, self.dir.display()))
    }
}

/// A video file encoded by the system ffmpeg; it takes its final name only when
/// ffmpeg has finished it.
pub struct FfmpegSink {
    target: PathBuf,
    partial: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    written: u64,
}

impl FfmpegSink {
    /// Starts ffmpeg writing `target` (the codec follows the extension).
    pub fn create(target: &Path, (width, height): (u32, u32), fps: f64) -> Result<Self> {
        require_tool("ffmpeg")?;
        if target.exists() {
            bail!(
                "{}: exists; give a new file name (nothing was overwritten)",
                target.display()
            );
        }
        let ext = target.extension().and_then(|e| e.to_str()).unwrap_or("mp4");
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let partial = target.with_file_name(format!(".{name}.partial.{ext}"));
        let mut child = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{width}x{height}"), "-r", &format!("{fps}")])
            .args([
                "-i",
                "-",
                "-vf",
                "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                "-pix_fmt",
                "yuv420p",
            ])
            .arg(&partial)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("{}: cannot start ffmpeg", target.display()))?;
        let stdin = child.stdin.take();
        Ok(FfmpegSink {
            target: target.to_path_buf(),
            partial,
            child,
            stdin,
            written: 0,
        })
    }

    fn failure(&mut self, what: &str) -> anyhow::Error {
        drop(self.stdin.take());
        let status = self.child.wait().map(|s| s.to_string()).unwrap_or_default();
        let mut err = String::new();
        if let Some(mut s) = self.child.stderr.take() {
            let _ = s.read_to_string(&mut err);
        }
        let kept = if self.partial.exists() {
            format!("; what it wrote is kept as {}", self.partial.display())
        } else {
            String::new()
        };
        anyhow!(
            "{}: ffmpeg {what} ({status}) after {} frames: {}{kept}",
            self.target.display(),
            self.written,
            err.lines().last().unwrap_or("no message").trim(),
        )
    }
}

impl Sink for FfmpegSink {
    fn write(&mut self, _index: u64, rgb: &[u8], _captured: Instant) -> Result<()> {
        let ok = match self.stdin.as_mut() {
            Some(s) => s.write_all(rgb).is_ok(),
            None => false,
        };
        if !ok {
            return Err(self.failure("exited early"));
        }
        self.written += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<String> {
        drop(self.stdin.take());
        let status = self.child.wait()?;
        if !status.success() {
            return Err(self.failure("failed"));
        }
        std::fs::rename(&self.partial, &self.target)
            .with_context(|| format!("{}: cannot move it into place", self.target.display()))?;
        Ok(format!(
            "{} frames in {}",
            self.written,
            self.target.display()
        ))
    }
}

/// The stitching stage (photometric correction, mixing compensation, remap).
pub use hemicam_stitch::Stitcher;

/// How to run the pipeline.
pub struct PipelineOptions {
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
    /// Pace the reader at the source's frame rate, timing live sources by the clock
    /// (a live camera does not wait for a slow stitcher: its frames are skipped).
    pub realtime: bool,
    /// Start again at the end (a looping playback, for the server).
    pub looping: bool,
    /// Show a progress bar.
    pub progress: bool,
}

/// Seconds spent per stage, summed over frames.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StageSeconds {
    pub decode: f64,
    pub stitch: f64,
    pub encode: f64,
}

/// What a run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PipelineReport {
    pub frames: u64,
    pub seconds: f64,
    pub frames_per_s: f64,
    /// Mean milliseconds per frame in each stage (the stages overlap in time).
    pub ms_per_frame: StageSeconds,
    pub interrupted: bool,
    pub output: String,
}

impl PipelineReport {
    /// "decode 1.2 ms, stitch 3.4 ms, encode 5.6 ms" per frame, naming the first stage
    /// `first` (decoding files, or rendering for the simulator).
    pub fn stages(&self, first: &str) -> String {
        let m = &self.ms_per_frame;
        format!(
            "{first} {:.1} ms, stitch {:.1} ms, encode {:.1} ms",
            m.decode, m.stitch, m.encode
        )
    }
}

struct Captured {
    index: u64,
    at: Instant,
    frames: Vec<Vec<u8>>,
    decode: f64,
}

struct Stitched {
    index: u64,
    at: Instant,
    pano: Vec<u8>,
    decode: f64,
    stitch: f64,
    /// The tracked exposure gains after this frame, when tracking.
    gains: Option<Vec<[f64; 3]>>,
}

/// Runs source → stitcher → sink until the source ends, `max_frames`, an error or
/// Ctrl-C. Every frame that reached the sink before an error is kept.
pub fn run_pipeline(
    mut source: Box<dyn Source>,
    stitcher: &mut Stitcher,
    mut sink: Box<dyn Sink>,
    cameras: usize,
    opts: &PipelineOptions,
) -> Result<PipelineReport> {
    const POOL: usize = 3;
    let (w, h) = (stitcher.table.width, stitcher.table.height);
    let pano_len = (w * h * 3) as usize;
    let fps = source.fps();
    let total = match (source.len(), opts.max_frames, opts.looping) {
        (_, Some(m), _) => Some(m),
        (Some(n), None, false) => Some(n),
        _ => None,
    };
    let progress = opts
        .progress
        .then(|| crate::progress::FrameProgress::new(total));
    let failed = AtomicBool::new(false);
    let start = Instant::now();
    let (to_stitch, from_reader) = sync_channel::<Captured>(1);
    let (to_sink, from_stitcher) = sync_channel::<Stitched>(1);
    let (free_in_tx, free_in) = sync_channel::<Vec<Vec<u8>>>(POOL);
    let (free_out_tx, free_out) = sync_channel::<Vec<u8>>(POOL);
    for _ in 0..POOL {
        free_in_tx.send(vec![Vec::new(); cameras]).expect("pool");
        free_out_tx.send(vec![0u8; pano_len]).expect("pool");
    }
    let (reader_result, sink_result) = std::thread::scope(|s| {
        let failed = &failed;
        let reader = s.spawn(move || -> Result<()> {
            let src_len = source.len();
            let mut index = 0u64;
            loop {
                if STOP.load(Ordering::SeqCst) || failed.load(Ordering::SeqCst) {
                    return Ok(());
                }
                if opts.max_frames.is_some_and(|m| index >= m) {
                    return Ok(());
                }
                let Ok(mut bufs) = free_in.recv() else {
                    return Ok(());
                };
                let t = if opts.realtime {
                    let due = start + Duration::from_secs_f64(index as f64 / fps);
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    }
                    start.elapsed().as_secs_f64()
                } else {
                    index as f64 / fps
                };
                let at = Instant::now();
                let pos = match (opts.looping, src_len) {
                    (true, Some(n)) if n > 0 => index % n,
                    _ => index,
                };
                if !source.read(pos, t, &mut bufs)? {
                    return Ok(());
                }
                let decode = at.elapsed().as_secs_f64();
                if to_stitch
                    .send(Captured {
                        index,
                        at,
                        frames: bufs,
                        decode,
                    })
                    .is_err()
                {
                    return Ok(());
                }
                index += 1;
                if opts.realtime {
                    // A live source: skip the instants that passed while we waited.
                    let behind = (start.elapsed().as_secs_f64() * fps) as u64;
                    index = index.max(behind);
                }
            }
        });
        let progress = &progress;
        let writer = s.spawn(move || -> Result<(u64, StageSeconds, String)> {
            let mut t = StageSeconds::default();
            let mut n = 0u64;
            while let Ok(f) = from_stitcher.recv() {
                let e0 = Instant::now();
                if let Some(g) = &f.gains {
                    sink.exposure(g);
                }
                if let Err(e) = sink.write(n, &f.pano, f.at) {
                    failed.store(true, Ordering::SeqCst);
                    return Err(e.context(format!("panorama {n} (source frame {})", f.index)));
                }
                t.encode += e0.elapsed().as_secs_f64();
                t.decode += f.decode;
                t.stitch += f.stitch;
                n += 1;
                if let Some(p) = progress {
                    p.inc();
                }
                let _ = free_out_tx.send(f.pano);
            }
            let output = sink.finish();
            output.map(|o| (n, t, o))
        });
        // The stitcher runs here, on the rayon pool.
        while let Ok(mut c) = from_reader.recv() {
            let Ok(mut pano) = free_out.recv() else { break };
            let s0 = Instant::now();
            stitcher.stitch(&mut c.frames, &mut pano);
            let stitch = s0.elapsed().as_secs_f64();
            let _ = free_in_tx.send(c.frames);
            if to_sink
                .send(Stitched {
                    index: c.index,
                    at: c.at,
                    pano,
                    decode: c.decode,
                    stitch,
                    gains: stitcher.tracked_gains(),
                })
                .is_err()
            {
                break;
            }
        }
        drop(to_sink);
        drop(free_in_tx);
        let r = reader
            .join()
            .unwrap_or_else(|_| Err(anyhow!("the reader panicked")));
        if r.is_err() {
            failed.store(true, Ordering::SeqCst);
        }
        let w = writer
            .join()
            .unwrap_or_else(|_| Err(anyhow!("the writer panicked")));
        (r, w)
    });
    if let Some(p) = &progress {
        p.clear();
    }
    let (output, frames_done, times) = match (reader_result, sink_result) {
        (Err(e), Ok((n, _, _))) => {
            return Err(e.context(format!("after {n} panoramas (all of them kept)")));
        }
        (_, Err(e)) => return Err(e),
        (Ok(()), Ok((n, t, o))) => (o, n, t),
    };
    let seconds = start.elapsed().as_secs_f64();
    let per = |x: f64| {
        if frames_done > 0 {
            1e3 * x / frames_done as f64
        } else {
            0.0
        }
    };
    Ok(PipelineReport {
        frames: frames_done,
        seconds,
        frames_per_s: frames_done as f64 / seconds.max(1e-9),
        ms_per_frame: StageSeconds {
            decode: per(times.decode),
            stitch: per(times.stitch),
            encode: per(times.encode),
        },
        interrupted: STOP.load(Ordering::SeqCst),
        output,
    })
}
