//! The per-frame stitcher of a rig file: its photometric correction, the mixing
//! compensation chosen, exposure tracking.

use std::path::Path;

use anyhow::{bail, Context, Result};
use hemicam_core::image::Image;
use hemicam_core::rig::{Camera, Rig};
use hemicam_stitch::mixing::{Compensator, MixingSettings};
use hemicam_stitch::photometric::{Correction, ExposureTracker};
use hemicam_stitch::unmix::{CameraMaps, UnmixSettings, Unmixer};
use hemicam_stitch::{Projection, RemapTable, Stitcher};

/// The compensation of the mixing near the mirror edges (paper §5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mixing {
    /// None: the bands stay mixed.
    Off,
    /// Eq. (15) of the paper over a window.
    Paper,
    /// Per-pixel unmixing from the rig's geometry, α and direct maps
    /// (docs/unmixing.md).
    Unmix,
}

impl Mixing {
    /// The command line's name of it.
    pub fn name(self) -> &'static str {
        match self {
            Mixing::Off => "off",
            Mixing::Paper => "paper",
            Mixing::Unmix => "unmix",
        }
    }
}

/// A mixing compensation with its settings, checked.
#[derive(Clone, Copy, Debug)]
pub struct MixingChoice {
    /// Which method.
    pub mode: Mixing,
    /// Window side of `paper`.
    pub window: u32,
    /// Scene distance of `unmix` (mm; infinite: far).
    pub depth_mm: f64,
}

impl MixingChoice {
    /// From the flags (`--window`, `--unmix-depth-mm`), checked.
    pub fn new(mode: Mixing, window: u32, depth_mm: Option<f64>) -> Result<Self> {
        let depth_mm = depth_mm.unwrap_or(f64::INFINITY);
        if depth_mm.is_nan() || depth_mm <= 0.0 {
            bail!("--unmix-depth-mm {depth_mm}: must be a positive distance");
        }
        if mode == Mixing::Paper
            && (window.is_multiple_of(2) || window > hemicam_stitch::mixing::MAX_WINDOW)
        {
            bail!(
                "--window {window}: must be odd and at most {}",
                hemicam_stitch::mixing::MAX_WINDOW
            );
        }
        Ok(MixingChoice {
            mode,
            window,
            depth_mm,
        })
    }
}

/// How far from a cell boundary exposure tracking compares the two sides (output px):
/// as near as the remap's last exact pixels allow (farther, the scene itself differs
/// more across the seam; within f/2 mixing bands the bias is static).
pub const TRACKER_GAP_PX: u32 = 1;

/// The per-frame stitcher of the rig in `rig_path` over `table`: its photometric
/// correction (where a camera's model is not the ideal camera's), the mixing
/// compensation chosen (its maps read beside the rig file), exposure tracking from the
/// seams if asked for (`wrap`: the output wraps around in azimuth).
pub fn build(
    rig_path: &Path,
    rig: &Rig,
    mixing: MixingChoice,
    table: RemapTable,
    track_exposure: bool,
    wrap: bool,
) -> Result<Stitcher> {
    let maps = mixing_maps(rig_path, rig, mixing.mode)?;
    let used = table.source_usage();
    let st = match mixing.mode {
        Mixing::Off => Stitcher::new(table, Vec::new()),
        Mixing::Paper => {
            let settings = MixingSettings {
                window: mixing.window,
                ..Default::default()
            };
            let comps = maps
                .iter()
                .zip(&used)
                .map(|(m, used)| Compensator::for_pixels(&m.alpha, &settings, used))
                .collect();
            Stitcher::new(table, comps)
        }
        Mixing::Unmix => {
            let settings = UnmixSettings {
                depth_mm: mixing.depth_mm,
                ..Default::default()
            };
            let cm: Vec<CameraMaps> = maps
                .iter()
                .map(|m| CameraMaps {
                    alpha: &m.alpha,
                    direct: m.direct.as_ref(),
                })
                .collect();
            let u = Unmixer::new(rig, &cm, Some(&used), &settings);
            Stitcher::new(table, Vec::new()).with_unmixer(u)
        }
    };
    Ok(if track_exposure {
        let tracker = ExposureTracker::new(st.table(), rig.cameras.len(), TRACKER_GAP_PX, wrap);
        if tracker.seams() == 0 {
            bail!("--track-exposure: the output shows no seam between two cameras to track from");
        }
        st.with_tracker(tracker, Correction::every_camera(rig))
    } else {
        st.with_photometric(Correction::new(rig))
    })
}

/// One camera's calibrated maps, as read beside the rig file.
pub struct MixingMaps {
    /// α: the share of the aperture on the camera's mirror face (paper §5).
    pub alpha: Image<f32>,
    /// The share that sees the scene directly past the prism's edges, where calibrated.
    pub direct: Option<Image<f32>>,
}

/// The calibrated maps the mixing compensation needs (none when off): every camera's
/// α map and, for `unmix`, its direct map where it has one (a camera without one sees
/// only the body past its mirror, as the centre camera does).
pub fn mixing_maps(rig_path: &Path, rig: &Rig, mode: Mixing) -> Result<Vec<MixingMaps>> {
    if mode == Mixing::Off {
        return Ok(Vec::new());
    }
    let flag = mode.name();
    let base = rig_path.parent().unwrap_or(Path::new("."));
    let read = |cam: &Camera, rel: &str, what: &str| -> Result<Image<f32>> {
        let map = hemicam_io::images::read_exr_gray(&base.join(rel))?;
        let k = cam.intrinsics;
        if (map.width, map.height) != (k.width, k.height) {
            bail!(
                "{}: the {what} map of {} is {}×{}, the camera {}×{}",
                rel,
                cam.name,
                map.width,
                map.height,
                k.width,
                k.height
            );
        }
        Ok(map)
    };
    let mut maps = Vec::new();
    for cam in &rig.cameras {
        let rel = cam.alpha_map.as_ref().with_context(|| {
            format!("--mixing {flag}: {} has no α map in {} (make one with `hemicam calibrate rig … --alpha-mirror DIR`)", cam.name, rig_path.display())
        })?;
        let alpha = read(cam, rel, "α")?;
        let direct = match (&cam.direct_map, mode) {
            (Some(rel), Mixing::Unmix) => Some(read(cam, rel, "direct")?),
            _ => None,
        };
        maps.push(MixingMaps { alpha, direct });
    }
    if mode == Mixing::Unmix && rig.cameras.iter().all(|c| c.direct_map.is_none()) {
        bail!(
            "--mixing unmix: no camera in {} has a direct map (make them with `hemicam calibrate rig … --alpha-mirror DIR --alpha-direct DIR`)",
            rig_path.display()
        );
    }
    Ok(maps)
}

/// Where an equirectangular output sits in the full sphere (it starts at the zenith),
/// for GPano XMP; `None` for other projections.
pub fn gpano_of(projection: &Projection) -> Option<hemicam_io::images::GPano> {
    match *projection {
        Projection::Equirect { width, .. } => Some(hemicam_io::images::GPano {
            full_width: width,
            full_height: width / 2,
            top: 0,
        }),
        _ => None,
    }
}
