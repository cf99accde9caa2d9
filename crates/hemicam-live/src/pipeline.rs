//! The bounded pipeline: source → stitcher → sink.
//!
//! A reader thread decodes (or renders) the seven frames of each instant, the stitcher
//! turns them into a panorama, and a writer thread encodes and stores or publishes it.
//! The stages hand frames over through channels of one slot, and every buffer comes
//! from a small fixed pool, so a slow stage holds the others back (back-pressure) and
//! memory stays bounded. Cancelling ([`Cancel`]) stops the reader; the frames in flight
//! are finished and the sink closed cleanly.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};

use crate::{Sink, Source, Stitcher};

/// A cancellation token: clones share one flag. Cancelling stops the reader of every
/// pipeline that holds it; the frames in flight are finished.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A token not yet cancelled.
    pub fn new() -> Self {
        Self::default()
    }

    /// Cancels; returns whether it was cancelled already.
    pub fn cancel(&self) -> bool {
        self.0.swap(true, Ordering::SeqCst)
    }

    /// Whether it has been cancelled.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// One run of source → stitcher → sink, configured builder-style and started with
/// [`Pipeline::run`].
///
/// ```no_run
/// # fn main() -> anyhow::Result<()> {
/// use hemicam_live::{open_source, Cancel, ImageSequenceSink, Pipeline};
/// use hemicam_stitch::{Projection, RemapTable, Stitcher};
/// let rig = hemicam_core::RigSpec::prototype().build()?;
/// let table = RemapTable::build(&rig, &Projection::rig_equirect(&rig, 2048));
/// let size = (table.width(), table.height());
/// let mut stitcher = Stitcher::new(table, Vec::new());
/// let source = open_source("sim:lobby", &rig, 30.0)?;
/// let sink = ImageSequenceSink::create("pano".as_ref(), false, size, None)?;
/// let cancel = Cancel::new();
/// let report = Pipeline::new(source, &mut stitcher, Box::new(sink))
///     .max_frames(Some(10))
///     .cancel(&cancel)
///     .run()?;
/// println!("{} frames at {:.1} frames/s", report.frames, report.frames_per_s);
/// # Ok(()) }
/// ```
pub struct Pipeline<'a> {
    source: Box<dyn Source>,
    stitcher: &'a mut Stitcher,
    sink: Box<dyn Sink>,
    max_frames: Option<u64>,
    realtime: bool,
    looping: bool,
    cancel: Cancel,
    on_frame: Option<&'a (dyn Fn(u64) + Sync)>,
    drift: Option<&'a crate::drift::DriftTracking>,
}

/// Seconds spent per stage, summed over frames.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StageSeconds {
    /// Reading (decoding, or rendering) the seven frames.
    pub decode: f64,
    /// Stitching them.
    pub stitch: f64,
    /// Handing the panorama to the sink (encoding, writing, publishing).
    pub encode: f64,
}

/// Capture (or read) to the panorama handed to the sink, over a run (ms).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Latency {
    /// Mean.
    pub mean: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

impl Latency {
    /// The figures of `ms` (any order).
    pub fn of(ms: &[f64]) -> Self {
        if ms.is_empty() {
            return Latency::default();
        }
        let mut v = ms.to_vec();
        v.sort_by(f64::total_cmp);
        let at = ((v.len() as f64 * 0.95).ceil() as usize).clamp(1, v.len()) - 1;
        Latency {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p95: v[at],
            max: v[v.len() - 1],
        }
    }
}

/// What a run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PipelineReport {
    /// Panoramas the sink took.
    pub frames: u64,
    /// Wall-clock seconds of the run.
    pub seconds: f64,
    /// Panoramas per second.
    pub frames_per_s: f64,
    /// Mean milliseconds per frame in each stage (the stages overlap in time).
    pub ms_per_frame: StageSeconds,
    /// From capture (live cameras) or the start of the read (files) to the panorama
    /// handed over, over the last 10 000 frames: glass to glass for live cameras.
    pub latency_ms: Latency,
    /// Whether it was cancelled.
    pub interrupted: bool,
    /// What the sink wrote, for the summary.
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

impl<'a> Pipeline<'a> {
    /// A pipeline that plays `source` once, as fast as the stages go.
    pub fn new(source: Box<dyn Source>, stitcher: &'a mut Stitcher, sink: Box<dyn Sink>) -> Self {
        Pipeline {
            source,
            stitcher,
            sink,
            max_frames: None,
            realtime: false,
            looping: false,
            cancel: Cancel::new(),
            on_frame: None,
            drift: None,
        }
    }

    /// Track the cameras' drift in the background and swap the updated rig's stitcher
    /// in between frames (`--track-drift`, [`crate::drift`]).
    pub fn track_drift(mut self, t: &'a crate::drift::DriftTracking) -> Self {
        self.drift = Some(t);
        self
    }

    /// Stop after this many frames.
    pub fn max_frames(mut self, max: Option<u64>) -> Self {
        self.max_frames = max;
        self
    }

    /// Pace the reader at the source's frame rate, timing live sources by the clock (a
    /// live camera does not wait for a slow stitcher: its frames are skipped).
    pub fn realtime(mut self, on: bool) -> Self {
        self.realtime = on;
        self
    }

    /// Start again at the end (a looping playback, for the server).
    pub fn looping(mut self, on: bool) -> Self {
        self.looping = on;
        self
    }

    /// Stop when `cancel` is cancelled (the frames in flight are finished).
    pub fn cancel(mut self, cancel: &Cancel) -> Self {
        self.cancel = cancel.clone();
        self
    }

    /// Call `f(n)` after the sink took its `n`-th panorama (from 1), e.g. for a
    /// progress bar.
    pub fn on_frame(mut self, f: &'a (dyn Fn(u64) + Sync)) -> Self {
        self.on_frame = Some(f);
        self
    }

    /// The frames this run will make, where that is known (for a progress bar).
    pub fn expected_frames(&self) -> Option<u64> {
        match (self.source.len(), self.max_frames, self.looping) {
            (_, Some(m), _) => Some(m),
            (Some(n), None, false) => Some(n),
            _ => None,
        }
    }

    /// Runs until the source ends, `max_frames`, an error or cancellation. Every frame
    /// that reached the sink before an error is kept.
    pub fn run(self) -> Result<PipelineReport> {
        let Pipeline {
            mut source,
            stitcher,
            mut sink,
            max_frames,
            realtime,
            looping,
            cancel,
            on_frame,
            drift,
        } = self;
        let mut drift = drift.map(crate::drift::DriftRun::new);
        let cancel = &cancel;
        const POOL: usize = 3;
        let (w, h) = (stitcher.table().width(), stitcher.table().height());
        let cameras = stitcher.table().sources().len();
        let pano_len = (w * h * 3) as usize;
        let fps = source.fps();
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
                source.set_cancel(cancel);
                let src_len = source.len();
                let mut index = 0u64;
                loop {
                    if cancel.is_cancelled() || failed.load(Ordering::SeqCst) {
                        return Ok(());
                    }
                    if max_frames.is_some_and(|m| index >= m) {
                        return Ok(());
                    }
                    let Ok(mut bufs) = free_in.recv() else {
                        return Ok(());
                    };
                    let t = if realtime {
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
                    let pos = match (looping, src_len) {
                        (true, Some(n)) if n > 0 => index % n,
                        _ => index,
                    };
                    if !source.read(pos, t, &mut bufs)? {
                        return Ok(());
                    }
                    let decode = at.elapsed().as_secs_f64();
                    // A live camera's frames were captured before they were read: the
                    // latency counts from the capture.
                    let at = match source.captured() {
                        Some(c) => {
                            let ago = std::time::SystemTime::now()
                                .duration_since(c)
                                .unwrap_or_default();
                            Instant::now().checked_sub(ago).unwrap_or(at)
                        }
                        None => at,
                    };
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
                    if realtime {
                        // A live source: skip the instants that passed while we waited.
                        let behind = (start.elapsed().as_secs_f64() * fps) as u64;
                        index = index.max(behind);
                    }
                }
            });
            let writer = s.spawn(move || -> Result<(u64, StageSeconds, String, Vec<f64>)> {
                let mut t = StageSeconds::default();
                let mut n = 0u64;
                let mut latencies = std::collections::VecDeque::new();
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
                    latencies.push_back(f.at.elapsed().as_secs_f64() * 1e3);
                    if latencies.len() > 10_000 {
                        latencies.pop_front();
                    }
                    t.decode += f.decode;
                    t.stitch += f.stitch;
                    n += 1;
                    if let Some(f) = on_frame {
                        f(n);
                    }
                    let _ = free_out_tx.send(f.pano);
                }
                let output = sink.finish();
                output.map(|o| (n, t, o, latencies.into()))
            });
            // The stitcher runs here, on the rayon pool.
            while let Ok(mut c) = from_reader.recv() {
                let Ok(mut pano) = free_out.recv() else { break };
                if let Some(d) = drift.as_mut() {
                    d.between_frames(stitcher);
                    // As read: the stitch corrects the frames in place.
                    d.keep(c.index, &c.frames);
                }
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
            if let Some(d) = drift.as_mut() {
                d.end();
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
        let (output, frames_done, times, latencies) = match (reader_result, sink_result) {
            (Err(e), Ok((n, _, _, _))) => {
                if n == 0 {
                    return Err(e);
                }
                return Err(e.context(format!("after {n} panoramas (all of them kept)")));
            }
            (_, Err(e)) => return Err(e),
            (Ok(()), Ok((n, t, o, l))) => (o, n, t, l),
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
            latency_ms: Latency::of(&latencies),
            interrupted: cancel.is_cancelled(),
            output,
        })
    }
}
