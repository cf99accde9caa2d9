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
        // The name carries the process id so that a later run can tell a killed run's
        // leftover ([`hemicam_io::stale`]).
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        hemicam_io::stale::remove_dead(parent, &format!(".{name}.partial-"), &format!(".{ext}"));
        let partial =
            target.with_file_name(format!(".{name}.partial-{}.{ext}", std::process::id()));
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
        // What ffmpeg wrote is kept under a name no clean-up removes.
        let kept = self.target.with_extension(format!(
            "incomplete.{}",
            self.target
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("mp4")
        ));
        let kept = if std::fs::rename(&self.partial, &kept).is_ok() {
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
