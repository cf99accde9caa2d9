//! Live cameras: a source file naming one input per camera (a video device, a network
//! stream or a file, each read by the system's ffmpeg), their frames' capture
//! timestamps, and the grouping of the seven frames of each instant (docs/video.md).
//!
//! Each camera has an ffmpeg process that decodes its input to raw RGB on stdout and logs
//! every frame's timestamp (`showinfo`) on stderr; two threads per camera read them and
//! queue `(capture time, frame)`. Capture times are on this machine's clock: with
//! `clock = "stream"` (the default) a camera's own timestamps are mapped onto it by the
//! smallest delay (arrival − timestamp) seen over the last frames, less the wall-clock
//! cameras' transport delay (so the two kinds line up), which absorbs any offset of the
//! camera's clock and follows a slow drift; with `clock = "wall"` the timestamps are
//! taken as Unix times (cameras that stamp frames with a synchronised clock; MPEG-TS's
//! 26.5-hour wrap is undone). Timestamps are showinfo's integer ticks, not its six-digit
//! `pts_time` (a tenth of a second on an MPEG-TS clock).
//!
//! [`LiveSources::read`] then takes the next instant: the capture time of a new frame of
//! the reference camera (the live one whose frames take longest to arrive, so the
//! others' frames of that instant are already there; the panoramas follow its rate),
//! and waits until every other live camera is decided (its newest frame is no more than
//! half a frame period before the instant, so no later frame could be nearer), but
//! never longer than the tolerance after the reference frame arrived: a late camera
//! holds the others back by at most the tolerance. Each camera gives its oldest frame
//! not yet shown within the tolerance of the instant (so two cameras half a period
//! apart take turns rather than repeat and drop on their timestamps' jitter), else its
//! nearest. A camera with nothing within the tolerance repeats its last frame (a late
//! or stalled camera) and keeps a frame meant for a later instant (an early one);
//! frames passed over are dropped. A camera not yet started
//! shows black until its first frame; one silent for the timeout (5 s more for the
//! first frame, while ffmpeg opens and probes the stream) is an error (or, with
//! `on_loss = "black"`, a black cell and a warning until it comes back), never a hang.

use std::collections::{BTreeMap, VecDeque};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{bail, Context, Result};
use hemicam_core::Rig;
use serde::{Deserialize, Serialize};

use crate::source::{require_tool, Source};

/// How a camera's timestamps relate to this machine's clock.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// The camera's own clock, mapped onto this machine's by the smallest delay seen.
    #[default]
    Stream,
    /// Unix times from a clock synchronised with this machine's (NTP, PTP).
    Wall,
}

/// What happens when a camera stops delivering frames for the timeout.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum OnLoss {
    /// Stop with an error naming the camera.
    #[default]
    Error,
    /// Show its cell black, warn, and go on (it resumes when frames come back).
    Black,
}

/// The source file (`docs/video.md`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourcesFile {
    /// Format version (1).
    pub version: u32,
    /// Frames of one instant lie within this of each other (ms; default half a frame
    /// period plus 5 ms).
    pub tolerance_ms: Option<f64>,
    /// A camera that delivers nothing for this long is lost (s; default 5).
    pub timeout_s: Option<f64>,
    /// What a lost camera does (default `error`).
    #[serde(default)]
    pub on_loss: OnLoss,
    /// The clock of every camera that does not say (default `stream`).
    #[serde(default)]
    pub clock: Clock,
    /// One input per camera of the rig.
    #[serde(default)]
    pub camera: Vec<CameraInput>,
}

/// One camera's input.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraInput {
    /// The rig's camera (`cam0` …).
    pub name: String,
    /// A video device (`/dev/video0`), a network stream (`rtsp://`, `udp://`, `srt://`,
    /// `http://`, anything ffmpeg reads) or a file.
    pub input: String,
    /// ffmpeg's input format (`-f`: `v4l2`, `mpegts`, …), when it cannot tell.
    pub format: Option<String>,
    /// The capture size to ask for, `WIDTHxHEIGHT` (a device's `-video_size`).
    pub size: Option<String>,
    /// The frame rate to ask for (`-framerate`).
    pub rate: Option<f64>,
    /// The pixel format to ask for (`-input_format` for v4l2, else `-pixel_format`).
    pub pixel_format: Option<String>,
    /// This camera's clock, overriding the file's.
    pub clock: Option<Clock>,
    /// A file input is read at its own frame rate, as a camera would deliver it
    /// (default true; false reads it as fast as it decodes).
    pub realtime: Option<bool>,
    /// More input options for ffmpeg, `{ rtsp_transport = "tcp" }` → `-rtsp_transport tcp`.
    #[serde(default)]
    pub options: BTreeMap<String, String>,
}

impl CameraInput {
    fn is_file(&self) -> bool {
        !self.input.contains("://") && !self.input.starts_with("/dev/")
    }

    /// ffmpeg's arguments up to and including the input.
    fn ffmpeg_input(&self, base: &Path) -> Vec<String> {
        let mut a: Vec<String> = Vec::new();
        if let Some(f) = &self.format {
            a.extend(["-f".into(), f.clone()]);
        }
        if let Some(s) = &self.size {
            a.extend(["-video_size".into(), s.clone()]);
        }
        if let Some(r) = self.rate {
            a.extend(["-framerate".into(), r.to_string()]);
        }
        if let Some(p) = &self.pixel_format {
            let flag = if self.format.as_deref() == Some("v4l2") {
                "-input_format"
            } else {
                "-pixel_format"
            };
            a.extend([flag.into(), p.clone()]);
        }
        for (k, v) in &self.options {
            a.extend([format!("-{k}"), v.clone()]);
        }
        let input = if self.is_file() {
            if self.realtime.unwrap_or(true) {
                a.push("-re".into());
            }
            base.join(&self.input).to_string_lossy().into_owned()
        } else {
            self.input.clone()
        };
        a.extend(["-i".into(), input]);
        a
    }
}

/// The run-time choices a command line may override.
#[derive(Clone, Copy, Debug, Default)]
pub struct LiveOptions {
    /// Overrides the file's `on_loss`.
    pub on_loss: Option<OnLoss>,
}

/// Whether `spec` names a source file (rather than a folder or `sim:`).
pub fn is_sources_file(spec: &str) -> bool {
    Path::new(spec)
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("toml"))
}

impl SourcesFile {
    /// Reads and checks `path` against the rig: one input per camera, by name.
    pub fn load(path: &Path, rig: &Rig) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read the source file", path.display()))?;
        // Some other TOML (a rig file, say) given where a source is expected.
        if let Ok(table) = text.parse::<toml::Table>() {
            if !table.contains_key("camera") {
                let rig = if table.contains_key("cameras") || table.contains_key("prism") {
                    ", it looks like a rig file"
                } else {
                    ""
                };
                bail!(
                    "{}: not a source file of live cameras (no [[camera]] inputs{rig}; docs/video.md): give a folder of frame folders, a folder of videos, a source file or sim:lobby",
                    path.display()
                );
            }
        }
        let file: SourcesFile = toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!(
                "{}: {}",
                path.display(),
                e.to_string().lines().collect::<Vec<_>>().join(" ")
            )
        })?;
        let p = path.display();
        if file.version != 1 {
            bail!(
                "{p}: version = {}: this hemicam reads source files of version 1",
                file.version
            );
        }
        if let Some(t) = file.tolerance_ms {
            if !(t.is_finite() && t > 0.0 && t <= 10_000.0) {
                bail!("{p}: tolerance_ms = {t}: give a positive number of milliseconds, at most 10000");
            }
        }
        if let Some(t) = file.timeout_s {
            if !(t.is_finite() && t > 0.0 && t <= 3600.0) {
                bail!("{p}: timeout_s = {t}: give a positive number of seconds, at most 3600");
            }
        }
        for c in &file.camera {
            if !rig.cameras.iter().any(|r| r.name == c.name) {
                bail!(
                    "{p}: camera {:?} is not in the rig (its cameras: {})",
                    c.name,
                    names(rig)
                );
            }
            if file.camera.iter().filter(|d| d.name == c.name).count() > 1 {
                bail!("{p}: camera {} is given more than once", c.name);
            }
            if c.input.trim().is_empty() {
                bail!("{p}: camera {}: input is empty", c.name);
            }
            if let Some(s) = &c.size {
                let ok = s
                    .split_once('x')
                    .is_some_and(|(w, h)| w.parse::<u32>().is_ok() && h.parse::<u32>().is_ok());
                if !ok {
                    bail!(
                        "{p}: camera {}: size = {s:?}: give WIDTHxHEIGHT, e.g. \"640x480\"",
                        c.name
                    );
                }
            }
            if let Some(r) = c.rate {
                if !(r.is_finite() && r > 0.0 && r <= 1000.0) {
                    bail!(
                        "{p}: camera {}: rate = {r}: give frames per second, at most 1000",
                        c.name
                    );
                }
            }
        }
        for cam in &rig.cameras {
            if !file.camera.iter().any(|c| c.name == cam.name) {
                bail!(
                    "{p}: no [[camera]] with name = \"{}\" (every camera of the rig needs an input: {})",
                    cam.name,
                    names(rig)
                );
            }
        }
        Ok(file)
    }
}

fn names(rig: &Rig) -> String {
    rig.cameras
        .iter()
        .map(|c| c.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// MPEG-TS timestamps wrap at 2³³ ticks of 90 kHz.
const MPEGTS_WRAP_S: f64 = 8_589_934_592.0 / 90_000.0;
/// How much longer than the timeout a camera may take to deliver its first frame.
const STARTUP: Duration = Duration::from_secs(5);
/// Frames a camera keeps queued; older ones are dropped.
const QUEUE: usize = 4;
/// Frames over which the stream clock's offset is the smallest delay.
const OFFSET_WINDOW: usize = 150;
/// Frames over which a camera's typical delay is averaged (to pick the reference).
const RECENT: usize = 30;

/// Pushes `x` onto a window of at most `n` values.
fn push_window(w: &mut VecDeque<f64>, x: f64, n: usize) {
    w.push_back(x);
    if w.len() > n {
        w.pop_front();
    }
}

struct Queued {
    seq: u64,
    capture: f64,
    arrival: Instant,
    data: Vec<u8>,
    used: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum State {
    /// No frame yet.
    Waiting,
    Live,
    /// Silent for the timeout (black while `on_loss = "black"`).
    Lost,
}

/// What each camera's reader shares with [`LiveSources::read`].
struct Cam {
    name: String,
    input: String,
    clock: Clock,
    size: (u32, u32),
    queue: VecDeque<Queued>,
    free: Vec<Vec<u8>>,
    /// The frame shown last (for repeats).
    last: Option<(u64, Vec<u8>)>,
    state: State,
    last_arrival: Option<Instant>,
    /// A message that ends the run (ffmpeg failed, wrong frame size, a file ended).
    fatal: Option<String>,
    /// A file input ended.
    ended: bool,
    offsets: VecDeque<f64>,
    offset: f64,
    last_pts: f64,
    /// `arrival − capture` of its last frames (s), wall clock only: how long its
    /// frames take to reach hemicam.
    min_delays: VecDeque<f64>,
    /// `arrival − capture` of its last [`RECENT`] frames (s).
    recent: VecDeque<f64>,
    stats: CamStats,
}

#[derive(Clone, Debug, Default, Serialize)]
struct CamStats {
    frames_in: u64,
    used: u64,
    repeats: u64,
    drops: u64,
    /// Instants it showed black (not started, or lost).
    missing: u64,
    /// Instants its nearest frame was outside the tolerance.
    out_of_sync: u64,
    skew_sum_ms: f64,
    skew_max_ms: f64,
    skew_n: u64,
    restarts: u64,
}

impl Cam {
    /// A camera with no frame yet.
    fn new(name: &str, input: &str, clock: Clock, size: (u32, u32)) -> Cam {
        Cam {
            name: name.into(),
            input: input.into(),
            clock,
            size,
            queue: VecDeque::new(),
            free: Vec::new(),
            last: None,
            state: State::Waiting,
            last_arrival: None,
            fatal: None,
            ended: false,
            offsets: VecDeque::new(),
            offset: 0.0,
            last_pts: f64::NEG_INFINITY,
            min_delays: VecDeque::new(),
            recent: VecDeque::new(),
            stats: CamStats::default(),
        }
    }

    /// The capture time on this machine's clock of a frame stamped `pts` that arrived at
    /// `arrival` (both seconds; arrival a Unix time). A camera on its own clock is taken
    /// to reach hemicam `transport` seconds after capture at the quickest (the wall-clock
    /// cameras' smallest delay, [`Shared::transport`]).
    fn capture_time(&mut self, pts: f64, arrival: f64, transport: f64) -> Result<f64, String> {
        let t = self.clock_time(pts, arrival)?;
        let t = if self.clock == Clock::Stream {
            t - transport
        } else {
            push_window(&mut self.min_delays, arrival - t, OFFSET_WINDOW);
            t
        };
        push_window(&mut self.recent, arrival - t, RECENT);
        Ok(t)
    }

    /// The smallest delay over the window (s), for a wall-clock camera with frames.
    fn min_delay(&self) -> Option<f64> {
        (self.clock == Clock::Wall && !self.min_delays.is_empty()).then(|| {
            self.min_delays
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
        })
    }

    /// Its mean delay over the last frames (s).
    fn typical_delay(&self) -> f64 {
        if self.recent.is_empty() {
            return 0.0;
        }
        self.recent.iter().sum::<f64>() / self.recent.len() as f64
    }

    fn clock_time(&mut self, pts: f64, arrival: f64) -> Result<f64, String> {
        match self.clock {
            Clock::Wall => {
                let mut t = pts;
                if (arrival - t).abs() > 3600.0 {
                    let k = ((arrival - t) / MPEGTS_WRAP_S).round();
                    t += k * MPEGTS_WRAP_S;
                }
                if (arrival - t).abs() > 60.0 {
                    return Err(format!(
                        "clock = \"wall\", but its timestamps ({pts:.3} s) are not Unix times near this machine's clock ({arrival:.3} s): use clock = \"stream\""
                    ));
                }
                Ok(t)
            }
            Clock::Stream => {
                let d = arrival - pts;
                // A clock that jumped back (a restarted sender) starts a new window.
                if pts < self.last_pts - 1.0 || d > self.offset + 2.0 && !self.offsets.is_empty() {
                    self.offsets.clear();
                }
                self.last_pts = pts;
                self.offsets.push_back(d);
                if self.offsets.len() > OFFSET_WINDOW {
                    self.offsets.pop_front();
                }
                self.offset = self.offsets.iter().copied().fold(f64::INFINITY, f64::min);
                Ok(pts + self.offset)
            }
        }
    }
}

struct Shared {
    cams: Vec<Cam>,
    /// The source is closing: readers stop.
    cancelled: bool,
}

impl Shared {
    /// The quickest a frame travels from capture to hemicam (s): the median of the
    /// wall-clock cameras' smallest delays, 0 without any (glass-to-glass then leaves
    /// out the transport).
    fn transport(&self) -> f64 {
        let mut d: Vec<f64> = self.cams.iter().filter_map(Cam::min_delay).collect();
        if d.is_empty() {
            return 0.0;
        }
        d.sort_by(f64::total_cmp);
        d[d.len() / 2].max(0.0)
    }
}

/// Handle to the live sources' figures, for `/api/stats` and the run's summary.
#[derive(Clone)]
pub struct SyncStats {
    shared: Arc<(Mutex<Shared>, Condvar)>,
    tolerance_s: f64,
    instants: Arc<Mutex<u64>>,
}

impl SyncStats {
    /// Per-camera skew, drops, repeats and state, as JSON.
    pub fn json(&self) -> serde_json::Value {
        let s = self.shared.0.lock().expect("sync");
        let now = Instant::now();
        let transport = s.transport();
        let cams: Vec<serde_json::Value> = s
            .cams
            .iter()
            .map(|c| {
                let st = &c.stats;
                serde_json::json!({
                    "camera": c.name,
                    "input": c.input,
                    "state": c.state,
                    "clock": c.clock,
                    "frames_in": st.frames_in,
                    "used": st.used,
                    "repeats": st.repeats,
                    "drops": st.drops,
                    "missing": st.missing,
                    "out_of_sync": st.out_of_sync,
                    "restarts": st.restarts,
                    "skew_ms_mean": if st.skew_n > 0 { st.skew_sum_ms / st.skew_n as f64 } else { 0.0 },
                    "skew_ms_max": st.skew_max_ms,
                    "clock_offset_s": if c.clock == Clock::Stream { Some(c.offset - transport) } else { None },
                    "delay_ms": (!c.recent.is_empty()).then(|| c.typical_delay() * 1e3),
                    "age_ms": c.last_arrival.map(|t| now.duration_since(t).as_secs_f64() * 1e3),
                })
            })
            .collect();
        serde_json::json!({
            "tolerance_ms": self.tolerance_s * 1e3,
            "transport_ms": transport * 1e3,
            "instants": *self.instants.lock().expect("instants"),
            "cameras": cams,
        })
    }

    /// One line per camera for the run's summary.
    pub fn summary(&self) -> String {
        let s = self.shared.0.lock().expect("sync");
        s.cams
            .iter()
            .map(|c| {
                let st = &c.stats;
                format!(
                    "  {}: {} frames in, {} shown, {} repeated, {} dropped, {} black; skew mean {:.1} ms, max {:.1} ms",
                    c.name,
                    st.frames_in,
                    st.used,
                    st.repeats,
                    st.drops,
                    st.missing,
                    if st.skew_n > 0 { st.skew_sum_ms / st.skew_n as f64 } else { 0.0 },
                    st.skew_max_ms
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// Seven (or N) live inputs read through ffmpeg and grouped by capture time.
pub struct LiveSources {
    shared: Arc<(Mutex<Shared>, Condvar)>,
    children: Arc<Mutex<Vec<Option<Child>>>>,
    fps: f64,
    tolerance: f64,
    timeout: Duration,
    on_loss: OnLoss,
    opened: Instant,
    last_instant: f64,
    /// The camera whose frames set the instants.
    reference: usize,
    captured: Option<SystemTime>,
    path: PathBuf,
    warned: Vec<bool>,
    instants: Arc<Mutex<u64>>,
    threads: Vec<std::thread::JoinHandle<()>>,
    cancel: Option<crate::Cancel>,
}

impl LiveSources {
    /// Opens the source file at `path` for `rig` and starts every camera's reader.
    pub fn open(path: &Path, rig: &Rig, fps: f64, options: LiveOptions) -> Result<Self> {
        let file = SourcesFile::load(path, rig)?;
        require_tool("ffmpeg")?;
        let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let tolerance = file.tolerance_ms.unwrap_or(500.0 / fps + 5.0) / 1e3;
        let timeout = Duration::from_secs_f64(file.timeout_s.unwrap_or(5.0));
        let cams: Vec<Cam> = rig
            .cameras
            .iter()
            .map(|rc| {
                let c = file
                    .camera
                    .iter()
                    .find(|c| c.name == rc.name)
                    .expect("checked");
                Cam::new(
                    &rc.name,
                    &c.input,
                    c.clock.unwrap_or(file.clock),
                    (rc.intrinsics.width, rc.intrinsics.height),
                )
            })
            .collect();
        let n = cams.len();
        let shared = Arc::new((
            Mutex::new(Shared {
                cams,
                cancelled: false,
            }),
            Condvar::new(),
        ));
        let children = Arc::new(Mutex::new((0..n).map(|_| None).collect::<Vec<_>>()));
        let mut threads = Vec::new();
        for (k, rc) in rig.cameras.iter().enumerate() {
            let c = file
                .camera
                .iter()
                .find(|c| c.name == rc.name)
                .expect("checked")
                .clone();
            let shared = shared.clone();
            let children = children.clone();
            let base = base.clone();
            threads.push(
                std::thread::Builder::new()
                    .name(format!("{}-reader", rc.name))
                    .spawn(move || camera_reader(k, c, base, shared, children))
                    .context("cannot start a camera reader")?,
            );
        }
        Ok(LiveSources {
            shared,
            children,
            fps,
            tolerance,
            timeout,
            on_loss: options.on_loss.unwrap_or(file.on_loss),
            opened: Instant::now(),
            last_instant: f64::NEG_INFINITY,
            reference: 0,
            captured: None,
            path: path.to_path_buf(),
            warned: vec![false; n],
            instants: Arc::new(Mutex::new(0)),
            threads,
            cancel: None,
        })
    }

    /// The figures, for `/api/stats` and the summary.
    pub fn stats(&self) -> SyncStats {
        SyncStats {
            shared: self.shared.clone(),
            tolerance_s: self.tolerance,
            instants: self.instants.clone(),
        }
    }
}

impl Drop for LiveSources {
    fn drop(&mut self) {
        self.shared.0.lock().expect("sync").cancelled = true;
        for c in self.children.lock().expect("children").iter_mut().flatten() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// One camera's reader: runs ffmpeg (again, for devices and streams, when it ends) and
/// queues its frames with their capture times.
fn camera_reader(
    k: usize,
    input: CameraInput,
    base: PathBuf,
    shared: Arc<(Mutex<Shared>, Condvar)>,
    children: Arc<Mutex<Vec<Option<Child>>>>,
) {
    let (lock, cv) = &*shared;
    let size = lock.lock().expect("sync").cams[k].size;
    let bytes = (size.0 * size.1 * 3) as usize;
    loop {
        if lock.lock().expect("sync").cancelled {
            return;
        }
        let mut cmd = Command::new("ffmpeg");
        cmd.args(["-hide_banner", "-nostdin", "-nostats", "-loglevel", "info"])
            .args([
                "-fflags",
                "nobuffer",
                "-probesize",
                "500000",
                "-analyzeduration",
                "500000",
            ])
            .arg("-copyts")
            .args(input.ffmpeg_input(&base))
            .args([
                "-map",
                "0:v:0",
                "-vf",
                "showinfo=checksum=0",
                "-fps_mode",
                "passthrough",
            ])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = match cmd.spawn() {
            Ok(c) => c,
            Err(e) => {
                let mut s = lock.lock().expect("sync");
                s.cams[k].fatal = Some(format!("cannot start ffmpeg: {e}"));
                cv.notify_all();
                return;
            }
        };
        let mut out = child.stdout.take().expect("piped");
        let err = child.stderr.take().expect("piped");
        children.lock().expect("children")[k] = Some(child);
        if lock.lock().expect("sync").cancelled {
            return;
        }
        // stderr: the frames' timestamps and sizes, in order; the last other lines, for
        // messages.
        let (tx, rx) = std::sync::mpsc::channel::<(f64, u32, u32)>();
        let tail = Arc::new(Mutex::new(VecDeque::<String>::new()));
        let tail2 = tail.clone();
        let log = std::thread::spawn(move || {
            let mut time_base = None;
            for line in BufReader::new(err).lines() {
                let Ok(line) = line else { break };
                if line.contains("Parsed_showinfo") && line.contains("config in time_base:") {
                    time_base = parse_time_base(&line);
                } else if line.contains("Parsed_showinfo") && line.contains(" n:") {
                    if let Some(info) = parse_showinfo(&line, time_base) {
                        if tx.send(info).is_err() {
                            break;
                        }
                    }
                } else if !line.contains("Parsed_showinfo") {
                    let mut t = tail2.lock().expect("tail");
                    t.push_back(line);
                    if t.len() > 4 {
                        t.pop_front();
                    }
                }
            }
        });
        let mut seq = 0u64;
        let mut problem: Option<String> = None;
        while let Ok((pts, w, h)) = rx.recv() {
            if (w, h) != size {
                problem = Some(format!(
                    "its frames are {w}×{h}, the rig says {}×{} (give size = \"{}x{}\" or rescale the camera)",
                    size.0, size.1, size.0, size.1
                ));
                break;
            }
            let mut buf = {
                let mut s = lock.lock().expect("sync");
                s.cams[k].free.pop().unwrap_or_default()
            };
            buf.resize(bytes, 0);
            if out.read_exact(&mut buf).is_err() {
                break;
            }
            let arrival = unix_now();
            let mut s = lock.lock().expect("sync");
            let transport = s.transport();
            let cam = &mut s.cams[k];
            let capture = match cam.capture_time(pts, arrival, transport) {
                Ok(t) => t,
                Err(m) => {
                    problem = Some(m);
                    break;
                }
            };
            cam.stats.frames_in += 1;
            cam.last_arrival = Some(Instant::now());
            if cam.state == State::Waiting {
                cam.state = State::Live;
            }
            if cam.queue.len() >= QUEUE {
                let old = cam.queue.pop_front().expect("full");
                if !old.used {
                    cam.stats.drops += 1;
                }
                cam.free.push(old.data);
            }
            seq += 1;
            cam.queue.push_back(Queued {
                seq,
                capture,
                arrival: Instant::now(),
                data: buf,
                used: false,
            });
            drop(s);
            cv.notify_all();
        }
        drop(rx);
        let child = children.lock().expect("children")[k].take();
        let status = child.map(|mut c| {
            let _ = c.kill();
            c.wait()
        });
        let _ = log.join();
        let mut s = lock.lock().expect("sync");
        if s.cancelled {
            return;
        }
        let cam = &mut s.cams[k];
        if let Some(p) = problem {
            cam.fatal = Some(p);
            cv.notify_all();
            return;
        }
        let said = tail
            .lock()
            .expect("tail")
            .back()
            .cloned()
            .unwrap_or_default();
        if input.is_file() {
            if seq == 0 {
                cam.fatal = Some(format!(
                    "ffmpeg read no frame ({}): {}",
                    status
                        .and_then(|s| s.ok())
                        .map(|s| s.to_string())
                        .unwrap_or_default(),
                    said.trim()
                ));
            } else {
                cam.ended = true;
            }
            cv.notify_all();
            return;
        }
        // A device or stream that ended or cannot be opened (yet): try again; the
        // timeout decides when it is lost.
        cam.stats.restarts += 1;
        drop(s);
        std::thread::sleep(Duration::from_millis(300));
    }
}

/// The time base `(num, den)` of showinfo's `config in time_base: 1/90000` line.
fn parse_time_base(line: &str) -> Option<(u64, u64)> {
    let at = line.find("config in time_base:")? + "config in time_base:".len();
    let tb = line[at..].split([',', ' ']).find(|t| !t.is_empty())?;
    let (n, d) = tb.split_once('/')?;
    let (n, d) = (n.parse().ok()?, d.parse().ok()?);
    (n > 0 && d > 0).then_some((n, d))
}

/// `(time in seconds, width, height)` of a showinfo frame line. The time is the
/// integer `pts:` in the time base where one is known: `pts_time:` is printed with six
/// significant digits, a tenth of a second for MPEG-TS clocks past 10⁴ s.
fn parse_showinfo(line: &str, time_base: Option<(u64, u64)>) -> Option<(f64, u32, u32)> {
    let field = |key: &str| {
        let at = line.find(key)? + key.len();
        line[at..].split_whitespace().next()
    };
    let exact = time_base.and_then(|(n, d)| {
        let pts: i64 = field(" pts:")?.parse().ok()?;
        Some(pts as f64 * n as f64 / d as f64)
    });
    let pts = match exact {
        Some(t) => t,
        None => field("pts_time:")?.parse().ok()?,
    };
    let (w, h) = field(" s:")?.split_once('x')?;
    Some((pts, w.parse().ok()?, h.parse().ok()?))
}

impl Source for LiveSources {
    fn len(&self) -> Option<u64> {
        None
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn read(&mut self, _index: u64, _t: f64, frames: &mut [Vec<u8>]) -> Result<bool> {
        let (lock, cv) = &*self.shared;
        let mut s = lock.lock().expect("sync");
        let half = 0.5 / self.fps;
        let instant = loop {
            if self.cancel.as_ref().is_some_and(|c| c.is_cancelled()) {
                return Ok(false);
            }
            let now = Instant::now();
            for (k, cam) in s.cams.iter_mut().enumerate() {
                if let Some(m) = &cam.fatal {
                    bail!("{}: {} ({}): {m}", self.path.display(), cam.name, cam.input);
                }
                let (silent, limit) = match cam.last_arrival {
                    Some(t) => (now.duration_since(t), self.timeout),
                    // The first frame gets longer: ffmpeg opens and probes the stream.
                    None => (now.duration_since(self.opened), self.timeout + STARTUP),
                };
                if silent > limit && cam.state != State::Lost {
                    let what = if cam.state == State::Waiting {
                        format!("no frame in {:.1} s since the start", silent.as_secs_f64())
                    } else {
                        format!(
                            "no frame for {:.1} s (the camera stopped or disconnected)",
                            silent.as_secs_f64()
                        )
                    };
                    if self.on_loss == OnLoss::Error {
                        bail!(
                            "{}: {} ({}): {what}; with on_loss = \"black\" (or --on-camera-loss black) its cell goes black instead",
                            self.path.display(),
                            cam.name,
                            cam.input
                        );
                    }
                    cam.state = State::Lost;
                    if !self.warned[k] {
                        eprintln!("hemicam: warning: {} ({}): {what}; its cell is black until it comes back", cam.name, cam.input);
                        self.warned[k] = true;
                    }
                }
                if cam.state == State::Lost && silent <= limit {
                    cam.state = State::Live;
                    eprintln!("hemicam: {} ({}) is back", cam.name, cam.input);
                }
            }
            if s.cams.iter().any(|c| c.ended) {
                return Ok(false);
            }
            // The instant: the newest frame of the reference camera, the live one whose
            // frames take longest to arrive (so the others' are there when its is),
            // when it is new.
            let current = s
                .cams
                .get(self.reference)
                .filter(|c| c.state == State::Live);
            let slowest = s
                .cams
                .iter()
                .enumerate()
                .filter(|(_, c)| c.state == State::Live && !c.queue.is_empty())
                .max_by(|a, b| a.1.typical_delay().total_cmp(&b.1.typical_delay()));
            if let Some((k, c)) = slowest {
                let keep = current.is_some_and(|r| {
                    !r.queue.is_empty()
                        // Slower by less than the tolerance: the wait covers it, and
                        // a reference that changes shifts the instants (a repeat or a
                        // drop for the others).
                        && c.typical_delay() <= r.typical_delay() + self.tolerance
                });
                if !keep {
                    self.reference = k;
                }
            }
            let reference = s
                .cams
                .get(self.reference)
                .filter(|c| c.state == State::Live)
                .and_then(|c| c.queue.back())
                .filter(|f| f.capture > self.last_instant + 0.25 / self.fps)
                .map(|f| (f.capture, f.arrival));
            if let Some((instant, arrived)) = reference {
                // A camera is decided when its newest frame is past the instant's half
                // period before it: the next one could not be nearer.
                let decided = s
                    .cams
                    .iter()
                    .filter(|c| c.state == State::Live)
                    .all(|c| c.queue.back().is_some_and(|f| f.capture >= instant - half));
                let waited = now.saturating_duration_since(arrived).as_secs_f64();
                if decided || waited >= self.tolerance {
                    break instant;
                }
                let wait = Duration::from_secs_f64(self.tolerance - waited)
                    .clamp(Duration::from_millis(1), Duration::from_millis(100));
                s = cv.wait_timeout(s, wait).expect("sync").0;
            } else {
                s = cv
                    .wait_timeout(s, Duration::from_millis(100))
                    .expect("sync")
                    .0;
            }
        };
        let tol = self.tolerance;
        for (cam, out) in s.cams.iter_mut().zip(frames.iter_mut()) {
            let bytes = (cam.size.0 * cam.size.1 * 3) as usize;
            if cam.state != State::Live {
                out.clear();
                out.resize(bytes, 0);
                cam.stats.missing += 1;
                continue;
            }
            // Its oldest frame not shown yet within the tolerance, so that two cameras
            // at the same rate, half a period apart, take turns neither repeating nor
            // dropping on their timestamps' jitter; else the nearest.
            let next = cam
                .queue
                .iter()
                .position(|f| !f.used && (f.capture - instant).abs() <= tol)
                .map(|i| (i, cam.queue[i].capture - instant));
            let nearest = next.or_else(|| {
                cam.queue
                    .iter()
                    .enumerate()
                    .min_by(|a, b| {
                        (a.1.capture - instant)
                            .abs()
                            .total_cmp(&(b.1.capture - instant).abs())
                    })
                    .map(|(i, f)| (i, f.capture - instant))
            });
            let chosen = match nearest {
                Some((i, skew)) if skew.abs() <= tol => Some(i),
                // The nearest is too old: the newest frame is the best it has (late).
                Some((i, skew)) if skew < 0.0 => {
                    cam.stats.out_of_sync += 1;
                    Some(i)
                }
                // Too new, for a later instant (early): repeat the last one shown.
                _ => {
                    cam.stats.out_of_sync += 1;
                    None
                }
            };
            if let Some(i) = chosen {
                // Frames before the chosen one are passed over.
                for _ in 0..i {
                    let old = cam.queue.pop_front().expect("older");
                    if !old.used {
                        cam.stats.drops += 1;
                    }
                    cam.free.push(old.data);
                }
                let f = cam.queue.front_mut().expect("chosen");
                let skew_ms = (f.capture - instant).abs() * 1e3;
                cam.stats.skew_n += 1;
                cam.stats.skew_sum_ms += skew_ms;
                cam.stats.skew_max_ms = cam.stats.skew_max_ms.max(skew_ms);
                if f.used {
                    cam.stats.repeats += 1;
                } else {
                    cam.stats.used += 1;
                    f.used = true;
                }
                out.clear();
                out.extend_from_slice(&f.data);
                let seq = f.seq;
                match &mut cam.last {
                    Some((s, d)) => {
                        *s = seq;
                        d.clear();
                        d.extend_from_slice(&f.data);
                    }
                    None => cam.last = Some((seq, f.data.clone())),
                }
            } else if let Some((_, d)) = &cam.last {
                cam.stats.repeats += 1;
                out.clear();
                out.extend_from_slice(d);
            } else {
                out.clear();
                out.resize(bytes, 0);
                cam.stats.missing += 1;
            }
        }
        self.last_instant = instant;
        self.captured = Some(UNIX_EPOCH + Duration::from_secs_f64(instant.max(0.0)));
        *self.instants.lock().expect("instants") += 1;
        Ok(true)
    }

    fn describe(&self) -> String {
        let s = self.shared.0.lock().expect("sync");
        format!(
            "{} ({} live cameras through ffmpeg, tolerance {:.0} ms)",
            self.path.display(),
            s.cams.len(),
            self.tolerance * 1e3
        )
    }

    fn captured(&self) -> Option<SystemTime> {
        self.captured
    }

    fn set_cancel(&mut self, cancel: &crate::Cancel) {
        self.cancel = Some(cancel.clone());
    }

    fn sync_stats(&self) -> Option<SyncStats> {
        Some(self.stats())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn showinfo_lines_give_time_and_size() {
        let l = "[Parsed_showinfo_0 @ 0x5630] n:   0 pts:3521965500 pts_time:39133 pos:    11656 fmt:yuv420p sar:1/1 s:160x120 i:P iskey:1 type:I";
        assert_eq!(parse_showinfo(l, None), Some((39133.0, 160, 120)));
        let tb = parse_time_base(
            "[Parsed_showinfo_0 @ 0x5630] config in time_base: 1/90000, frame_rate: 30/1",
        );
        assert_eq!(tb, Some((1, 90000)));
        // The integer pts keeps what pts_time's six digits lose.
        let (t, ..) = parse_showinfo(l, tb).unwrap();
        assert!((t - 39132.95).abs() < 1e-9, "{t}");
        assert_eq!(
            parse_showinfo("[Parsed_showinfo_0 @ 0x1] config in time_base: 1/90000", tb),
            None
        );
    }

    fn cam(clock: Clock) -> Cam {
        Cam::new("cam0", "x", clock, (2, 2))
    }

    #[test]
    fn own_clocks_are_as_slow_as_the_wall_clock_cameras() {
        // Two wall-clock cameras whose frames arrive 100–130 ms after capture, and one on
        // its own clock (1000 s behind) as slow as the median: its capture times come out
        // true.
        let mut shared = Shared {
            cams: vec![cam(Clock::Wall), cam(Clock::Wall), cam(Clock::Stream)],
            cancelled: false,
        };
        let now = 1.797e9;
        for i in 0..10 {
            let true_t = now + i as f64 / 30.0;
            let d = 0.100 + 0.003 * (i % 10) as f64;
            for k in 0..2 {
                shared.cams[k]
                    .capture_time(true_t, true_t + d + 0.010 * k as f64, 0.0)
                    .unwrap();
            }
        }
        let transport = shared.transport();
        assert!((transport - 0.110).abs() < 1e-6, "{transport}");
        let c = &mut shared.cams[2];
        for i in 0..10 {
            let true_t = now + i as f64 / 30.0;
            let got = c
                .capture_time(true_t - 1000.0, true_t + 0.110, transport)
                .unwrap();
            assert!((got - true_t).abs() < 1e-6, "{i}: {}", got - true_t);
        }
        // The slowest camera is the second (10 ms behind the first).
        let slowest = (0..3)
            .max_by(|&a, &b| {
                let d = |k: usize| shared.cams[k].typical_delay();
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        assert_eq!(slowest, 1);
    }

    #[test]
    fn stream_clock_takes_the_smallest_delay_and_wall_clock_unwraps_mpegts() {
        let mut c = cam(Clock::Stream);
        // A camera clock 1000 s behind, frames arriving 5–25 ms after capture.
        let delays = [0.020, 0.005, 0.025, 0.011, 0.007];
        let mut got = Vec::new();
        for (i, d) in delays.iter().enumerate() {
            let true_t = 5000.0 + i as f64 / 30.0;
            got.push(c.capture_time(true_t - 1000.0, true_t + d, 0.0).unwrap() - true_t);
        }
        // Once the 5 ms frame is seen, capture times are true + 5 ms.
        assert!((got[4] - 0.005).abs() < 1e-9, "{got:?}");
        assert!((got[2] - 0.005).abs() < 1e-9, "{got:?}");
        let mut w = cam(Clock::Wall);
        let now = 1.797e9;
        let wrapped = now % MPEGTS_WRAP_S;
        let t = w.capture_time(wrapped - 0.010, now, 0.0).unwrap();
        assert!((t - (now - 0.010)).abs() < 1e-6, "{t}");
        assert!(w.capture_time(12.0, now, 0.0).is_err());
    }
}
