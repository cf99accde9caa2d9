//! The compressed live stream: the streamed panorama as H.264 in fragmented MP4, one
//! fragment per frame, for the viewer's Media Source Extensions (docs/video.md).
//!
//! The system's ffmpeg (libx264, `ultrafast`/`zerolatency`, a key frame every second)
//! encodes the frames written to [`VideoEncoder::push`]; a feeder thread writes them to
//! its stdin through a queue of two, so a slow encoder drops frames (counted) instead of
//! holding up the stitcher. A reader thread splits ffmpeg's stdout into MP4 boxes: the
//! `ftyp` and `moov` boxes are the initialisation segment, each `moof` + `mdat` pair one
//! fragment, and the first sample's flags in the `moof` (`trun`, else `tfhd`) tell
//! whether it starts with a key frame. The [`VideoHub`] keeps the initialisation segment
//! and the last fragments; a client gets the initialisation segment, then the fragments
//! from the newest key frame on, and one that falls behind the ring skips to the next
//! key frame. Box parsing is the few lines this needs, written here: the MP4 crates
//! parse whole files, not a live stream cut at box boundaries.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result};
use bytes::Bytes;
use tokio::sync::watch;

use crate::source::require_tool;

/// Fragments kept for clients that are a little behind (two seconds at 30 fps).
const RING: usize = 60;

/// One fragment (`moof` + `mdat`): one frame.
pub struct Fragment {
    /// Sequence number, from 1.
    pub seq: u64,
    /// It starts with a key frame: a client may begin here.
    pub key: bool,
    /// The `moof` and `mdat` boxes.
    pub bytes: Bytes,
}

#[derive(Default)]
struct VideoState {
    init: Option<Bytes>,
    mime: Option<String>,
    ring: VecDeque<Arc<Fragment>>,
    ended: Option<String>,
}

/// The stream's initialisation segment and last fragments, shared with the clients.
pub struct VideoHub {
    state: Mutex<VideoState>,
    /// The newest fragment's sequence number.
    newest: watch::Sender<u64>,
    /// Frames the encoder had no room for.
    pub dropped_frames: AtomicU64,
}

impl Default for VideoHub {
    fn default() -> Self {
        VideoHub {
            state: Mutex::new(VideoState::default()),
            newest: watch::Sender::new(0),
            dropped_frames: AtomicU64::new(0),
        }
    }
}

/// What a client is sent next.
pub enum Next {
    /// The next fragment in order.
    Fragment(Arc<Fragment>),
    /// It fell behind the ring and skips to this key fragment.
    Skipped(Arc<Fragment>),
    /// Nothing newer yet.
    Wait,
    /// The encoder stopped.
    Ended,
}

impl VideoHub {
    /// The initialisation segment and the MSE type (`video/mp4; codecs="avc1.…"`), once
    /// ffmpeg has written them.
    pub fn init(&self) -> Option<(Bytes, String)> {
        let s = self.state.lock().expect("video");
        Some((s.init.clone()?, s.mime.clone()?))
    }

    /// Why the encoder stopped, if it did.
    pub fn ended(&self) -> Option<String> {
        self.state.lock().expect("video").ended.clone()
    }

    /// Waits up to `timeout` for the initialisation segment.
    pub async fn wait_init(&self, timeout: Duration) -> Option<(Bytes, String)> {
        let mut rx = self.newest.subscribe();
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if let Some(i) = self.init() {
                return Some(i);
            }
            if self.ended().is_some() {
                return None;
            }
            if tokio::time::timeout_at(deadline, rx.changed())
                .await
                .is_err()
            {
                return None;
            }
        }
    }

    /// The fragment after `last` (0: the newest key fragment).
    pub fn next(&self, last: u64) -> Next {
        let s = self.state.lock().expect("video");
        let newest_key = || s.ring.iter().rev().find(|f| f.key).cloned();
        if last == 0 {
            return match newest_key() {
                Some(f) => Next::Fragment(f),
                None if s.ended.is_some() => Next::Ended,
                None => Next::Wait,
            };
        }
        match s.ring.front() {
            Some(first) if first.seq <= last + 1 => {
                match s.ring.get((last + 1 - first.seq) as usize) {
                    Some(f) => Next::Fragment(f.clone()),
                    None if s.ended.is_some() => Next::Ended,
                    None => Next::Wait,
                }
            }
            Some(_) => match newest_key() {
                Some(f) if f.seq > last => Next::Skipped(f),
                _ => Next::Wait,
            },
            None if s.ended.is_some() => Next::Ended,
            None => Next::Wait,
        }
    }

    /// Waits (up to `timeout`) for a fragment newer than `seq`.
    pub async fn wait_newer(&self, seq: u64, timeout: Duration) {
        let mut rx = self.newest.subscribe();
        let _ = tokio::time::timeout(timeout, rx.wait_for(|&n| n > seq)).await;
    }

    fn set_init(&self, init: Vec<u8>) {
        let mime = mime_of(&init);
        let mut s = self.state.lock().expect("video");
        s.init = Some(Bytes::from(init));
        s.mime = Some(mime);
        drop(s);
        self.newest.send_modify(|_| {});
    }

    fn push_fragment(&self, bytes: Vec<u8>) {
        let key = starts_with_key_frame(&bytes);
        let mut s = self.state.lock().expect("video");
        let seq = s.ring.back().map_or(1, |f| f.seq + 1);
        s.ring.push_back(Arc::new(Fragment {
            seq,
            key,
            bytes: Bytes::from(bytes),
        }));
        if s.ring.len() > RING {
            s.ring.pop_front();
        }
        drop(s);
        self.newest.send_replace(seq);
    }

    fn end(&self, why: String) {
        self.state.lock().expect("video").ended = Some(why);
        self.newest.send_modify(|_| {});
    }
}

/// The H.264 encoder of the streamed panorama.
pub struct VideoEncoder {
    hub: Arc<VideoHub>,
    frames: Option<SyncSender<Vec<u8>>>,
    free: std::sync::mpsc::Receiver<Vec<u8>>,
    child: Option<Child>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl VideoEncoder {
    /// Starts ffmpeg encoding `size` frames at up to `fps` with `bitrate` (bits/s).
    pub fn start((width, height): (u32, u32), fps: f64, bitrate: u64) -> Result<Self> {
        require_tool("ffmpeg")?;
        let gop = (fps.round() as u32).max(1).to_string();
        let rate = bitrate.to_string();
        let buf = (bitrate / 2).max(1).to_string();
        let mut child = Command::new("ffmpeg")
            .args(["-hide_banner", "-nostdin", "-loglevel", "error"])
            // Each frame stamped when ffmpeg reads it: the stream keeps the stitcher's
            // real pace, whatever it is.
            .args(["-use_wallclock_as_timestamps", "1", "-f", "rawvideo"])
            .args(["-pix_fmt", "rgb24", "-s", &format!("{width}x{height}")])
            .args(["-r", &format!("{fps}"), "-i", "-"])
            // Scaled (not padded) to even sizes, so the picture still spans the frame.
            .args([
                "-vf",
                "scale=trunc(iw/2)*2:trunc(ih/2)*2",
                "-pix_fmt",
                "yuv420p",
            ])
            .args(["-fps_mode", "passthrough", "-c:v", "libx264"])
            .args(["-preset", "ultrafast", "-tune", "zerolatency"])
            .args(["-g", &gop, "-keyint_min", &gop, "-sc_threshold", "0"])
            .args(["-b:v", &rate, "-maxrate", &rate, "-bufsize", &buf])
            .args(["-video_track_timescale", "90000", "-f", "mp4"])
            .args([
                "-movflags",
                "empty_moov+default_base_moof+frag_every_frame",
                "-",
            ])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("the live stream: cannot start ffmpeg")?;
        let mut stdin = child.stdin.take().expect("piped");
        let mut stdout = child.stdout.take().expect("piped");
        let mut stderr = child.stderr.take().expect("piped");
        let hub = Arc::new(VideoHub::default());
        let (frames, rx) = sync_channel::<Vec<u8>>(2);
        let (give_back, free) = sync_channel::<Vec<u8>>(4);
        let feeder = std::thread::Builder::new()
            .name("stream-feed".into())
            .spawn(move || {
                for f in rx {
                    if stdin.write_all(&f).is_err() {
                        break;
                    }
                    let _ = give_back.try_send(f);
                }
            })?;
        let h = hub.clone();
        let reader = std::thread::Builder::new()
            .name("stream-read".into())
            .spawn(move || {
                let why = split_boxes(&mut stdout, &h);
                let mut err = String::new();
                let _ = stderr.read_to_string(&mut err);
                let last = err.lines().last().unwrap_or("").trim().to_string();
                h.end(match why {
                    Err(e) => format!("{e}: {last}"),
                    Ok(()) if last.is_empty() => "the encoder finished".into(),
                    Ok(()) => last,
                });
            })?;
        Ok(VideoEncoder {
            hub,
            frames: Some(frames),
            free,
            child: Some(child),
            threads: vec![feeder, reader],
        })
    }

    /// The hub its fragments go to.
    pub fn hub(&self) -> &Arc<VideoHub> {
        &self.hub
    }

    /// Queues one RGB frame; drops it (counted) when the encoder is two frames behind.
    pub fn push(&mut self, rgb: &[u8]) {
        let Some(tx) = &self.frames else { return };
        let mut buf = self.free.try_recv().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(rgb);
        match tx.try_send(buf) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.hub.dropped_frames.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => self.frames = None,
        }
    }
}

impl Drop for VideoEncoder {
    fn drop(&mut self) {
        // Closing stdin lets ffmpeg finish; it is killed if it does not in a moment.
        drop(self.frames.take());
        let deadline = std::time::Instant::now() + Duration::from_secs(2);
        if let Some(mut c) = self.child.take() {
            while std::time::Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Reads top-level MP4 boxes from `r` into the hub until the stream ends.
fn split_boxes(r: &mut impl Read, hub: &VideoHub) -> Result<()> {
    let mut init: Vec<u8> = Vec::new();
    let mut fragment: Vec<u8> = Vec::new();
    loop {
        let mut head = [0u8; 8];
        match r.read_exact(&mut head) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e).context("the encoder's output"),
        }
        let mut size = u32::from_be_bytes(head[..4].try_into().expect("4")) as u64;
        let kind: [u8; 4] = head[4..].try_into().expect("4");
        let mut b = head.to_vec();
        if size == 1 {
            let mut large = [0u8; 8];
            r.read_exact(&mut large).context("the encoder's output")?;
            b.extend_from_slice(&large);
            size = u64::from_be_bytes(large);
        }
        let have = b.len() as u64;
        anyhow::ensure!(
            size >= have && size < 1 << 30,
            "the encoder wrote a box of {size} bytes"
        );
        let at = b.len();
        b.resize(size as usize, 0);
        r.read_exact(&mut b[at..]).context("the encoder's output")?;
        match &kind {
            b"ftyp" => init = b,
            b"moov" => {
                init.extend_from_slice(&b);
                hub.set_init(std::mem::take(&mut init));
            }
            b"moof" => fragment = b,
            b"mdat" => {
                fragment.extend_from_slice(&b);
                hub.push_fragment(std::mem::take(&mut fragment));
            }
            // styp, sidx, free, mfra: nothing a live client needs.
            _ => {}
        }
    }
}

/// The boxes inside `data` (the payload of a container box): `(type, payload)`.
fn children(data: &[u8]) -> impl Iterator<Item = (&[u8], &[u8])> {
    let mut at = 0usize;
    std::iter::from_fn(move || {
        let head = data.get(at..at + 8)?;
        let size = u32::from_be_bytes(head[..4].try_into().ok()?) as usize;
        if size < 8 || at + size > data.len() {
            return None;
        }
        let b = (&head[4..8], &data[at + 8..at + size]);
        at += size;
        Some(b)
    })
}

/// Whether a `moof` + `mdat` fragment's first sample is a sync sample (a key frame):
/// `sample_is_non_sync_sample` (bit 16 of the sample flags) clear, in the `trun`'s first
/// sample flags, its first sample's own flags, or the `tfhd`'s default.
fn starts_with_key_frame(fragment: &[u8]) -> bool {
    let Some((_, moof)) = children(fragment).find(|(t, _)| *t == b"moof") else {
        return false;
    };
    let Some((_, traf)) = children(moof).find(|(t, _)| *t == b"traf") else {
        return false;
    };
    let be = |d: &[u8], at: usize| {
        d.get(at..at + 4)
            .map(|b| u32::from_be_bytes(b.try_into().expect("4")))
    };
    let mut default = None;
    let mut first = None;
    for (t, d) in children(traf) {
        let flags = be(d, 0).unwrap_or(0) & 0x00ff_ffff;
        if t == b"tfhd" {
            // version/flags, track_id, then the optional fields in order.
            let mut at = 8;
            for (bit, len) in [(0x1, 8), (0x2, 4), (0x8, 4), (0x10, 4)] {
                if flags & bit != 0 {
                    at += len;
                }
            }
            if flags & 0x20 != 0 {
                default = be(d, at);
            }
        } else if t == b"trun" {
            // version/flags, sample_count, [data_offset], [first_sample_flags], samples.
            let mut at = 8;
            if flags & 0x1 != 0 {
                at += 4;
            }
            if flags & 0x4 != 0 {
                first = be(d, at);
            } else if flags & 0x400 != 0 {
                let skip = [0x100, 0x200].iter().filter(|&&b| flags & b != 0).count() * 4;
                first = be(d, at + skip);
            }
        }
    }
    first.or(default).is_some_and(|f| f & 0x0001_0000 == 0)
}

/// The MSE type of an initialisation segment: `avc1.PPCCLL` from its `avcC` (profile,
/// compatibility, level), or plain `video/mp4` when it has none.
fn mime_of(init: &[u8]) -> String {
    let codec = init
        .windows(4)
        .position(|w| w == b"avcC")
        .and_then(|i| init.get(i + 5..i + 8))
        .map(|p| format!("avc1.{:02X}{:02X}{:02X}", p[0], p[1], p[2]));
    match codec {
        Some(c) => format!("video/mp4; codecs=\"{c}\""),
        None => "video/mp4".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mp4_box(kind: &[u8; 4], payload: &[u8]) -> Vec<u8> {
        let mut b = ((payload.len() + 8) as u32).to_be_bytes().to_vec();
        b.extend_from_slice(kind);
        b.extend_from_slice(payload);
        b
    }

    /// A fragment whose only sample flags are the `tfhd` default.
    fn fragment(default_flags: u32) -> Vec<u8> {
        let mut tfhd = 0x20u32.to_be_bytes().to_vec();
        tfhd.extend_from_slice(&1u32.to_be_bytes());
        tfhd.extend_from_slice(&default_flags.to_be_bytes());
        let mut trun = 0x1u32.to_be_bytes().to_vec();
        trun.extend_from_slice(&1u32.to_be_bytes());
        trun.extend_from_slice(&0u32.to_be_bytes());
        let traf = [mp4_box(b"tfhd", &tfhd), mp4_box(b"trun", &trun)].concat();
        let mut f = mp4_box(b"moof", &mp4_box(b"traf", &traf));
        f.extend(mp4_box(b"mdat", &[0; 4]));
        f
    }

    #[test]
    fn key_frames_from_the_default_sample_flags() {
        assert!(starts_with_key_frame(&fragment(0x0200_0000)));
        assert!(!starts_with_key_frame(&fragment(0x0101_0000)));
        assert!(!starts_with_key_frame(&[0u8; 3]));
    }

    #[test]
    fn ffmpegs_fragments_are_split_with_their_key_frames() {
        if Command::new("ffmpeg").arg("-version").output().is_err() {
            eprintln!("ffmpeg not installed: skipped (.ci/run installs it)");
            return;
        }
        let (w, h) = (64u32, 32u32);
        let mut enc = VideoEncoder::start((w, h), 30.0, 500_000).unwrap();
        let hub = enc.hub().clone();
        for i in 0..50u32 {
            let frame: Vec<u8> = (0..w * h * 3).map(|k| ((k + 7 * i) % 251) as u8).collect();
            enc.push(&frame);
            std::thread::sleep(Duration::from_millis(30));
        }
        drop(enc);
        let (init, mime) = hub.init().expect("an initialisation segment");
        assert!(mime.starts_with("video/mp4; codecs=\"avc1."), "{mime}");
        let mut all = init.to_vec();
        let mut keys = Vec::new();
        let s = hub.state.lock().unwrap();
        for f in &s.ring {
            all.extend_from_slice(&f.bytes);
            keys.push(f.key);
        }
        let dropped = hub.dropped_frames.load(Ordering::Relaxed);
        assert_eq!(s.ring.len() as u64 + dropped, 50, "one fragment per frame");
        drop(s);
        // ffprobe, an independent reader, agrees on every frame's key flag.
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("stream.mp4");
        std::fs::write(&file, &all).unwrap();
        let out = Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
            .args(["frame=key_frame", "-of", "csv=p=0"])
            .arg(&file)
            .output()
            .unwrap();
        let probed: Vec<bool> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(|l| l.starts_with('1'))
            .collect();
        assert_eq!(
            probed,
            keys,
            "{} probed, {} fragments, {dropped} dropped",
            probed.len(),
            keys.len()
        );
        assert!(
            keys[0] && keys.iter().filter(|&&k| k).count() >= 2,
            "{keys:?}"
        );
        // A new client starts at the newest key frame.
        let Next::Fragment(f) = hub.next(0) else {
            panic!("no fragment for a new client")
        };
        assert!(f.key && f.seq > 1);
    }
}
