//! Where the seven frames of each instant come from: frame folders, per-camera videos
//! (through the system's ffmpeg) or the live simulator.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use hemicam_core::Rig;

/// File extensions of videos, read and written through ffmpeg.
pub const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "mkv", "webm", "avi", "mov", "m4v"];

/// Where frames come from.
// `len` is the frame count where the source ends (none for a live one), not a size.
#[allow(clippy::len_without_is_empty)]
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
    /// A note for the user once it is open (how long the live simulator took to get
    /// ready), if any.
    fn note(&self) -> Option<String> {
        None
    }
    /// When the frames of the last instant read were captured, for live cameras (the
    /// glass-to-glass latency counts from it); `None` where the read itself is the
    /// capture.
    fn captured(&self) -> Option<std::time::SystemTime> {
        None
    }
    /// Hands over the run's cancellation token, for sources whose read may wait (live
    /// cameras end a wait at once when it is cancelled).
    fn set_cancel(&mut self, _cancel: &crate::Cancel) {}
    /// The frame sync's figures (per-camera skew, drops, repeats), for live cameras.
    fn sync_stats(&self) -> Option<crate::live::SyncStats> {
        None
    }
}

/// Opens `spec`: `sim:lobby` (or `sim:SCENE` with any scene `simulate --scene` takes),
/// a folder of per-camera frame folders (`camK/000000.png …`), a folder of
/// per-camera videos (`camK.mp4 …`, read through ffmpeg), or a source file
/// (`sources.toml`: live cameras and streams, [`crate::live`]).
pub fn open_source(spec: &str, rig: &Rig, fps: f64) -> Result<Box<dyn Source>> {
    open_source_with(spec, rig, fps, crate::live::LiveOptions::default())
}

/// [`open_source`] with the live cameras' run-time choices.
pub fn open_source_with(
    spec: &str,
    rig: &Rig,
    fps: f64,
    options: crate::live::LiveOptions,
) -> Result<Box<dyn Source>> {
    if crate::live::is_sources_file(spec) {
        return Ok(Box::new(crate::live::LiveSources::open(
            Path::new(spec),
            rig,
            fps,
            options,
        )?));
    }
    if let Some(scene) = spec.strip_prefix("sim:") {
        return Ok(Box::new(SimSource::new(rig, scene, fps)?));
    }
    let dir = Path::new(spec);
    if !dir.exists() {
        bail!(
            "{spec}: source not found (expected a folder with cam0/ … or cam0.mp4 …, a sources.toml, or sim:lobby)"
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
                    let ext = hemicam_io::extension_lowercase(p);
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
/// counts and sizes other than the rig's `(w, h)` — from the file's header, before any
/// pixel memory is allocated; `what` names it in errors ("frame of cam3", "frame 12 of
/// cam3").
pub fn read_frame_into(
    path: &Path,
    what: &str,
    (w, h): (u32, u32),
    buf: &mut Vec<u8>,
) -> Result<()> {
    match hemicam_io::images::read_rgb8_into(path, (w, h), buf) {
        Ok(()) => Ok(()),
        Err(hemicam_io::IoError::Size {
            found: (fw, fh), ..
        }) => bail!(
            "{}: {what} is {fw}×{fh}, the rig says {w}×{h}",
            path.display()
        ),
        Err(e) => Err(anyhow::Error::new(e).context(what.to_string())),
    }
}

/// Whether the system's ffmpeg can be run.
pub fn has_ffmpeg() -> bool {
    require_tool("ffmpeg").is_ok()
}

/// Says whether an ffmpeg tool can run, with how to get it when not.
pub(crate) fn require_tool(tool: &str) -> Result<()> {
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
    note: Option<String>,
}

impl SimSource {
    /// Prepares the scene `spec` (`lobby` or anything [`crate::scenes::load`] takes).
    pub fn new(rig: &Rig, spec: &str, fps: f64) -> Result<Self> {
        let full = if spec == "lobby" {
            "builtin:lobby".to_string()
        } else {
            spec.to_string()
        };
        let scene = match crate::scenes::load(&full).with_context(|| format!("sim:{spec}"))? {
            crate::scenes::SceneSpec::World(hemicam_sim::World::Scene(s)) => s,
            _ => bail!(
                "sim:{spec}: the live simulator renders ordinary scenes, not calibration set-ups"
            ),
        };
        let t = Instant::now();
        let source = SimSource::from_scene(rig, &scene, fps);
        let pixels: f64 = rig
            .cameras
            .iter()
            .map(|c| (c.intrinsics.width * c.intrinsics.height) as f64)
            .sum();
        let note = format!(
            "live simulator: sim:{spec} ready in {:.1} s ({:.1} % of the pixels can see motion)",
            t.elapsed().as_secs_f64(),
            100.0 * source.live.candidate_pixels() as f64 / pixels
        );
        Ok(SimSource {
            name: spec.to_string(),
            note: Some(note),
            ..source
        })
    }

    /// The live simulator of an ordinary scene through `rig`, quietly.
    pub fn from_scene(rig: &Rig, scene: &hemicam_sim::Scene, fps: f64) -> Self {
        SimSource {
            live: hemicam_sim::LiveScene::new(rig, scene, 1.0),
            fps,
            name: "scene".into(),
            note: None,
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

    fn note(&self) -> Option<String> {
        self.note.clone()
    }
}
