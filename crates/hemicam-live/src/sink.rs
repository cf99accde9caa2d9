//! Where panoramas go: numbered frames, a video file (through the system's ffmpeg), or
//! the live server ([`crate::server::ServerSink`]).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};

use crate::source::require_tool;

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

/// A folder of numbered frames, each written whole (temporary name, then renamed), that
/// fills as the video runs: a run that fails or is interrupted keeps the complete frames
/// before it. The folder must be new or empty, so a run's frames never mix with another's.
pub struct ImageSequenceSink {
    dir: PathBuf,
    /// Whether `create` made the folder (and so removes it if no frame ever came).
    made: bool,
    jpeg: bool,
    width: u32,
    height: u32,
    gpano: Option<hemicam_io::images::GPano>,
    written: u64,
}

impl ImageSequenceSink {
    /// Creates `dir` (which must be missing or empty); a run that ends before its first
    /// frame removes it again.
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
        // Made now, so that a folder which cannot be made fails before the run.
        let made = !dir.exists();
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the folder", dir.display()))?;
        Ok(ImageSequenceSink {
            dir: dir.to_path_buf(),
            made,
            jpeg,
            width,
            height,
            gpano,
            written: 0,
        })
    }
}

impl Drop for ImageSequenceSink {
    fn drop(&mut self) {
        if self.made && self.written == 0 {
            // Only an empty folder is removed; anything else in it stays.
            let _ = std::fs::remove_dir(&self.dir);
        }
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
/// ffmpeg has finished it (and, for a 360° video, when its spherical metadata is in).
pub struct FfmpegSink {
    target: PathBuf,
    partial: PathBuf,
    /// For MKV and WebM with spherical metadata: the MP4 ffmpeg encodes first, which
    /// gets the `sv3d` boxes and is then remuxed into `partial` (ffmpeg carries the
    /// mapping over into Matroska's `Projection` element).
    staged: Option<PathBuf>,
    spherical: Option<hemicam_io::spherical::EquiBounds>,
    child: Child,
    stdin: Option<ChildStdin>,
    written: u64,
    /// A stream pushed to a server ([`FfmpegSink::push`]): no file to move into place.
    pushed: bool,
}

/// ffmpeg's arguments for raw RGB frames of `size` at `fps` on stdin, padded to even
/// sizes and converted to 4:2:0 for the encoder.
fn raw_input((width, height): (u32, u32), fps: f64) -> Vec<String> {
    [
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        &format!("{width}x{height}"),
        "-r",
        &format!("{fps}"),
        "-i",
        "-",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        "-pix_fmt",
        "yuv420p",
    ]
    .map(String::from)
    .to_vec()
}

/// The URL schemes [`FfmpegSink::push`] sends to, with ffmpeg's container for each.
pub const PUSH_SCHEMES: [(&str, &str); 6] = [
    ("rtmp://", "flv"),
    ("rtmps://", "flv"),
    ("srt://", "mpegts"),
    ("udp://", "mpegts"),
    ("tcp://", "mpegts"),
    ("rtsp://", "rtsp"),
];

/// Extensions of the containers whose spherical metadata is the MP4 `sv3d` box.
const MP4_EXTENSIONS: [&str; 3] = ["mp4", "mov", "m4v"];
/// Extensions of the Matroska containers, whose spherical metadata is `Projection`.
const MATROSKA_EXTENSIONS: [&str; 2] = ["mkv", "webm"];

impl FfmpegSink {
    /// Starts ffmpeg writing `target` (the codec follows the extension). With
    /// `spherical` (an equirectangular panorama's bounds in the sphere), MP4, MOV and
    /// M4V files get the Spherical Video V2 boxes and MKV and WebM files the Matroska
    /// projection element, so that 360° players show them as a sphere; other containers
    /// have no place for it.
    pub fn create(
        target: &Path,
        (width, height): (u32, u32),
        fps: f64,
        spherical: Option<hemicam_io::spherical::EquiBounds>,
    ) -> Result<Self> {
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
        // The name carries the process id so that a later run can tell a killed run's
        // leftover ([`hemicam_io::stale`]).
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        hemicam_io::stale::remove_dead(parent, &format!(".{name}.partial-"), &format!(".{ext}"));
        hemicam_io::stale::remove_dead(parent, &format!(".{name}.partial-"), ".mp4");
        let partial =
            target.with_file_name(format!(".{name}.partial-{}.{ext}", std::process::id()));
        let lower = ext.to_ascii_lowercase();
        let staged = (spherical.is_some() && MATROSKA_EXTENSIONS.contains(&lower.as_str()))
            .then(|| target.with_file_name(format!(".{name}.partial-{}.mp4", std::process::id())));
        let mut codec: Vec<&str> = Vec::new();
        if staged.is_some() && lower == "webm" {
            // WebM's codec, chosen here since ffmpeg picks by the staged file's name.
            codec.extend([
                "-c:v",
                "libvpx-vp9",
                "-row-mt",
                "1",
                "-deadline",
                "realtime",
            ]);
            codec.extend(["-cpu-used", "8", "-b:v", "0", "-crf", "33"]);
        }
        if spherical.is_some() && MP4_EXTENSIONS.contains(&lower.as_str()) {
            // The index first, so that players start before the whole file is in.
            codec.extend(["-movflags", "+faststart"]);
        }
        let mut child = Command::new("ffmpeg")
            .args(["-v", "error", "-y"])
            .args(raw_input((width, height), fps))
            .args(&codec)
            .arg(staged.as_ref().unwrap_or(&partial))
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("{}: cannot start ffmpeg", target.display()))?;
        let stdin = child.stdin.take();
        Ok(FfmpegSink {
            target: target.to_path_buf(),
            partial,
            staged,
            spherical,
            child,
            stdin,
            written: 0,
            pushed: false,
        })
    }

    /// Starts ffmpeg pushing H.264 (libx264, `veryfast`, `zerolatency`, a key frame each
    /// second) to a streaming server at `url`: FLV for `rtmp://`, MPEG-TS for `srt://`,
    /// `udp://` and `tcp://`, RTSP for `rtsp://` ([`PUSH_SCHEMES`]).
    pub fn push(url: &str, (width, height): (u32, u32), fps: f64) -> Result<Self> {
        require_tool("ffmpeg")?;
        let Some((_, format)) = PUSH_SCHEMES.iter().find(|(p, _)| url.starts_with(p)) else {
            bail!(
                "{url}: pushes go to {}",
                PUSH_SCHEMES.map(|p| p.0).join(", ")
            );
        };
        let gop = (fps.round() as u32).max(1).to_string();
        let mut child = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin"])
            .args(raw_input((width, height), fps))
            .args([
                "-c:v",
                "libx264",
                "-preset",
                "veryfast",
                "-tune",
                "zerolatency",
            ])
            .args(["-g", &gop, "-f", format, url])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("{url}: cannot start ffmpeg"))?;
        let stdin = child.stdin.take();
        Ok(FfmpegSink {
            target: PathBuf::from(url),
            partial: PathBuf::from(url),
            staged: None,
            spherical: None,
            child,
            stdin,
            written: 0,
            pushed: true,
        })
    }

    fn failure(&mut self, what: &str) -> anyhow::Error {
        drop(self.stdin.take());
        let status = self.child.wait().map(|s| s.to_string()).unwrap_or_default();
        let mut err = String::new();
        if let Some(mut s) = self.child.stderr.take() {
            let _ = s.read_to_string(&mut err);
        }
        // What ffmpeg wrote is kept under a name no clean-up removes (a push wrote
        // nothing here).
        let kept = self.target.with_extension(format!(
            "incomplete.{}",
            self.target
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("mp4")
        ));
        let written = self.staged.as_ref().unwrap_or(&self.partial);
        let kept = if !self.pushed && std::fs::rename(written, &kept).is_ok() {
            format!("; what it wrote is kept as {}", kept.display())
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

impl FfmpegSink {
    /// Puts the spherical metadata into the finished file (`partial`).
    fn add_spherical(&mut self, bounds: hemicam_io::spherical::EquiBounds) -> Result<()> {
        let ext = hemicam_io::extension_lowercase(&self.target);
        if MP4_EXTENSIONS.contains(&ext.as_str()) {
            hemicam_io::spherical::inject_mp4(&self.partial, bounds)
                .context("adding the spherical metadata")?;
            return Ok(());
        }
        let Some(staged) = self.staged.take() else {
            return Ok(());
        };
        let remux = (|| -> Result<()> {
            hemicam_io::spherical::inject_mp4(&staged, bounds)
                .context("adding the spherical metadata")?;
            let out = Command::new("ffmpeg")
                .args(["-v", "error", "-nostdin", "-y", "-i"])
                .arg(&staged)
                .args([
                    "-c",
                    "copy",
                    "-f",
                    if ext == "webm" { "webm" } else { "matroska" },
                ])
                .arg(&self.partial)
                .stdin(Stdio::null())
                .output()
                .with_context(|| format!("{}: cannot start ffmpeg", self.target.display()))?;
            if !out.status.success() {
                bail!(
                    "{}: ffmpeg could not remux the video into {ext} ({}): {}",
                    self.target.display(),
                    out.status,
                    String::from_utf8_lossy(&out.stderr)
                        .lines()
                        .last()
                        .unwrap_or("")
                        .trim()
                );
            }
            Ok(())
        })();
        let _ = std::fs::remove_file(&staged);
        if remux.is_err() {
            let _ = std::fs::remove_file(&self.partial);
        }
        remux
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
        if self.pushed {
            let status = self.child.wait()?;
            if !status.success() {
                return Err(self.failure("failed"));
            }
            return Ok(format!(
                "{} frames pushed to {}",
                self.written,
                self.target.display()
            ));
        }
        if self.written == 0 {
            // No panorama came (the source failed or was stopped first): no file.
            let _ = self.child.kill();
            let _ = self.child.wait();
            for p in [Some(&self.partial), self.staged.as_ref()]
                .into_iter()
                .flatten()
            {
                let _ = std::fs::remove_file(p);
            }
            return Ok(format!("no frames, so no {}", self.target.display()));
        }
        let status = self.child.wait()?;
        if !status.success() {
            return Err(self.failure("failed"));
        }
        if let Some(bounds) = self.spherical {
            self.add_spherical(bounds)?;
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
