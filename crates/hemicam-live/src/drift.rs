//! Drift tracking in the background (`--track-drift`, docs/drift.md): every so many
//! frames one is kept; once enough are, `calibrate drift`'s estimate runs on them on
//! its own thread, from the rig the stitcher is using, and a stitcher for the updated
//! rig is built there too. The pipeline swaps it in between two frames, so no frame
//! waits for the estimate. What each estimate found (every camera's rotation since the
//! run began) is kept for `/api/stats` and the run's summary; an estimate that is
//! refused (too little structure) leaves the rig as it was and says why.

use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::Result;
use hemicam_core::Rig;
use hemicam_stitch::Stitcher;
use serde_json::json;

/// Builds the stitcher of a rig (its remap table, photometric correction and mixing
/// compensation, as the run's own was built).
pub type Rebuild = Arc<dyn Fn(&Rig) -> Result<Stitcher> + Send + Sync>;

/// What `--track-drift` runs with.
pub struct DriftTracking {
    /// Every how many frames one is kept for the estimate.
    pub every: u64,
    /// Frames per estimate.
    pub frames: usize,
    /// The rig the run starts with.
    pub rig: Rig,
    /// The stitcher of an updated rig.
    pub rebuild: Rebuild,
    /// What the estimates found.
    pub status: Arc<Mutex<DriftStatus>>,
}

/// What the estimates found so far.
#[derive(Clone, Debug, Default)]
pub struct DriftStatus {
    /// Estimates finished.
    pub estimates: u64,
    /// Updates swapped into the stitcher.
    pub updates: u64,
    /// The last estimate that was accepted (JSON: every camera's rotation since the run
    /// began, its bound, the seams' tears before and after).
    pub last: Option<serde_json::Value>,
    /// Why the last estimate was refused, if it was.
    pub refused: Option<String>,
}

impl DriftStatus {
    /// For `/api/stats` and the run's summary.
    pub fn json(&self) -> serde_json::Value {
        json!({
            "estimates": self.estimates,
            "updates": self.updates,
            "last": self.last,
            "refused": self.refused,
        })
    }
}

/// An estimate's outcome: the updated rig, its stitcher and what was found.
type Outcome = Result<(Rig, Stitcher, serde_json::Value)>;

/// The pipeline's side of it.
pub(crate) struct DriftRun<'a> {
    t: &'a DriftTracking,
    kept: Vec<Vec<Vec<u8>>>,
    job: Option<JoinHandle<Outcome>>,
    current: Rig,
}

impl<'a> DriftRun<'a> {
    pub(crate) fn new(t: &'a DriftTracking) -> Self {
        DriftRun {
            t,
            kept: Vec::new(),
            job: None,
            current: t.rig.clone(),
        }
    }

    /// Keeps frame `index` (the cameras' frames as read) if it is one to keep, and
    /// starts an estimate once enough are.
    pub(crate) fn keep(&mut self, index: u64, frames: &[Vec<u8>]) {
        if self.job.is_some() || !index.is_multiple_of(self.t.every.max(1)) {
            return;
        }
        self.kept.push(frames.to_vec());
        if self.kept.len() < self.t.frames.max(1) {
            return;
        }
        let kept = std::mem::take(&mut self.kept);
        let (rig, initial, rebuild) = (
            self.current.clone(),
            self.t.rig.clone(),
            self.t.rebuild.clone(),
        );
        self.job = Some(std::thread::spawn(move || {
            let lum = hemicam_calib::drift::luminance_frames(&rig, &kept);
            let d = hemicam_calib::drift::estimate_drift(
                &rig,
                &lum,
                &hemicam_calib::drift::DriftOptions::default(),
            )?;
            let stitcher = rebuild(&d.rig)?;
            let cameras: Vec<serde_json::Value> = d
                .cameras
                .iter()
                .map(|c| {
                    let since = d.rig.cameras[c.camera].rig_from_cam.rotation
                        * initial.cameras[c.camera].rig_from_cam.rotation.inverse();
                    json!({
                        "camera": d.rig.cameras[c.camera].name,
                        "rotation_deg": since.scaled_axis().map(f64::to_degrees).as_slice(),
                        "angle_deg": since.angle().to_degrees(),
                        "uncertainty_deg": c.uncertainty_deg,
                    })
                })
                .collect();
            let v = json!({
                "cameras": cameras,
                "seam_residual_before": d.seam_residual_before,
                "seam_residual_after": d.seam_residual_after,
                "frames": kept.len(),
                "absolute": d.absolute,
            });
            Ok((d.rig, stitcher, v))
        }));
    }

    /// Between two frames: swaps in the stitcher of a finished estimate.
    pub(crate) fn between_frames(&mut self, stitcher: &mut Stitcher) {
        if self.job.as_ref().is_some_and(|j| j.is_finished()) {
            self.finish(Some(stitcher));
        }
    }

    /// Waits for an estimate still running (at the end of the run) and records it.
    pub(crate) fn end(&mut self) {
        if self.job.is_some() {
            self.finish(None);
        }
    }

    fn finish(&mut self, stitcher: Option<&mut Stitcher>) {
        let Some(job) = self.job.take() else { return };
        let outcome = job
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the drift estimate panicked")));
        let mut s = self.t.status.lock().expect("drift status");
        s.estimates += 1;
        match outcome {
            Ok((rig, new, v)) => {
                self.current = rig;
                s.last = Some(v);
                s.refused = None;
                if let Some(st) = stitcher {
                    *st = new;
                    s.updates += 1;
                }
            }
            Err(e) => s.refused = Some(format!("{e:#}")),
        }
    }
}
