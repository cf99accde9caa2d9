//! The per-frame stitch: (optionally) exposure tracking from the raw frames, then
//! photometric correction, mixing compensation and the remap.

use rayon::prelude::*;

use crate::mixing::{Compensator, Scratch};
use crate::photometric::{Correction, ExposureTracker};
use crate::unmix::{UnmixScratch, Unmixer};
use crate::RemapTable;

/// The stitching stage of a pipeline: built once, applied to every set of frames.
pub struct Stitcher {
    /// The remap table.
    table: RemapTable,
    /// The mixing compensation of every camera, or none (off).
    compensators: Vec<Compensator>,
    /// The photometric correction of the cameras, if any camera needs one.
    photometric: Option<Correction>,
    /// Per-frame exposure tracking, if on.
    tracker: Option<ExposureTracker>,
    /// The unmixing of the bands from the rig's geometry (`--mixing unmix`), instead
    /// of `compensators`.
    unmixer: Option<Unmixer>,
    scratch: Vec<Scratch>,
    unmix_scratch: UnmixScratch,
}

impl Stitcher {
    /// A stitcher with no photometric correction.
    pub fn new(table: RemapTable, compensators: Vec<Compensator>) -> Self {
        Stitcher {
            table,
            compensators,
            photometric: None,
            tracker: None,
            unmixer: None,
            scratch: Vec::new(),
            unmix_scratch: UnmixScratch::default(),
        }
    }

    /// A stitcher that unmixes the bands with `unmixer` (no eq. 15 compensation).
    /// Call before [`Self::with_photometric`] or [`Self::with_tracker`], so that the
    /// photometric correction covers every pixel the unmixing reads.
    pub fn with_unmixer(mut self, unmixer: Unmixer) -> Self {
        self.compensators.clear();
        self.unmixer = Some(unmixer);
        self
    }

    /// Restricts a correction to the pixels the table, the compensation's windows and
    /// the unmixing read.
    fn restrict(&self, c: &mut Correction) {
        match &self.unmixer {
            None => c.restrict_to(&self.table, self.window_radius()),
            Some(u) => {
                let mut needed = self.table.source_usage();
                for (n, r) in needed.iter_mut().zip(u.reads()) {
                    for (n, r) in n.iter_mut().zip(r) {
                        *n |= r;
                    }
                }
                c.restrict_to_pixels(&needed, 0);
            }
        }
    }

    /// The rig's photometric correction (`None`: every camera ideal), restricted to the
    /// pixels the table and the compensation read.
    pub fn with_photometric(mut self, correction: Option<Correction>) -> Self {
        self.photometric = correction.map(|mut c| {
            self.restrict(&mut c);
            c
        });
        self
    }

    /// How far around a pixel the mixing compensation reads (0 when off).
    fn window_radius(&self) -> u32 {
        if self.compensators.is_empty() {
            0
        } else {
            crate::mixing::MAX_WINDOW / 2
        }
    }

    /// Tracks each camera's exposure and white balance in every set of frames (from
    /// each camera's own change since its last frame and the seams of the raw frames)
    /// and corrects the frames by it (needs a photometric correction of every camera,
    /// [`Correction::every_camera`]).
    pub fn with_tracker(mut self, tracker: ExposureTracker, mut correction: Correction) -> Self {
        self.restrict(&mut correction);
        self.tracker = Some(tracker);
        self.photometric = Some(correction);
        self
    }

    /// Stitches one set of frames (corrected and compensated in place) into `out`.
    pub fn stitch(&mut self, frames: &mut [Vec<u8>], out: &mut [u8]) {
        if let (Some(tracker), Some(corr)) = (&mut self.tracker, &mut self.photometric) {
            // This frame's gains, from each camera's change since its last frame and the
            // seams of the raw frames.
            let gains = tracker.track(frames, corr);
            for (c, g) in corr.cameras.iter_mut().zip(gains) {
                if let Some(c) = c {
                    c.set_gains(g);
                }
            }
        }
        if let Some(corr) = &self.photometric {
            corr.cameras
                .par_iter()
                .zip(frames.par_iter_mut())
                .for_each(|(c, frame)| {
                    if let Some(c) = c {
                        c.apply_rgb8(frame);
                    }
                });
        }
        if let Some(u) = &self.unmixer {
            u.apply_rgb8(frames, &mut self.unmix_scratch);
        }
        self.scratch
            .resize_with(self.compensators.len(), Default::default);
        self.compensators
            .par_iter()
            .zip(frames.par_iter_mut())
            .zip(self.scratch.par_iter_mut())
            .for_each(|((comp, frame), scratch)| comp.apply_rgb8(frame, scratch));
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        self.table.apply_into(&refs, [0, 0, 0], out);
    }

    /// Whether stitching leaves the frames as they are (no photometric correction, mixing
    /// compensation or tracking): then [`RemapTable::apply_into`] on borrowed frames, with
    /// a black background, gives the same panorama without copying them.
    pub fn passes_frames_through(&self) -> bool {
        self.photometric.is_none()
            && self.unmixer.is_none()
            && self.compensators.is_empty()
            && self.tracker.is_none()
    }

    /// The remap table.
    pub fn table(&self) -> &RemapTable {
        &self.table
    }

    /// The tracked gains per camera and channel, if tracking.
    pub fn tracked_gains(&self) -> Option<Vec<[f64; 3]>> {
        self.tracker.as_ref().map(|t| t.gains())
    }
}
