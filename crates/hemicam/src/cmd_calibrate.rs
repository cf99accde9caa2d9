//! `hemicam calibrate`: intrinsics from checkerboards, placement from mirror edges,
//! mixing-ratio maps, the photometric model, and drift from ordinary video.

use crate::check;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hemicam_calib::corners::find_chessboard;
use hemicam_calib::intrinsics::calibrate;
use serde_json::json;

use crate::files::print_json;

#[derive(Args)]
pub struct CalibrateArgs {
    #[command(subcommand)]
    what: CalibrateWhat,
}

#[derive(Subcommand)]
enum CalibrateWhat {
    /// A camera's intrinsics (fx, fy, cx, cy, k1 k2 p1 p2 k3) from checkerboard photos.
    Intrinsics(IntrinsicsArgs),
    /// A camera's per-pixel mixing ratio α (paper §5) from controlled illumination.
    Mixing(MixingArgs),
    /// A camera's pose from an image of its lit mirror face (paper §3), in the layout
    /// of the paper's Table 1, with the move to make.
    Placement(PlacementArgs),
    /// Every camera's pose (and α map) from a folder of images: the calibrated rig.
    Rig(RigCalArgs),
    /// Every camera's response, vignetting, exposure and white balance from flat
    /// fields (a uniform light: a light box, an overcast sky, builtin:uniform).
    Photometric(PhotometricArgs),
    /// Small rotations of the cameras since the rig was calibrated, from ordinary
    /// video: their mirror edges in the frames and the scene's tears across the seams
    /// (docs/drift.md); writes the updated rig.
    Drift(DriftArgs),
}

#[derive(Args)]
struct DriftArgs {
    /// The calibrated rig the cameras may have turned from.
    #[arg(long)]
    rig: PathBuf,
    /// The video, as `stitch --video` takes it: a folder of frame folders
    /// (cam0/000000.png …), a folder of per-camera videos, a sources.toml of live
    /// cameras, or sim:SCENE.
    #[arg(long)]
    video: String,
    /// Frames to measure (spread evenly over a video that has more).
    #[arg(long, default_value_t = 30, value_parser = clap::builder::RangedU64ValueParser::<u64>::new().range(1..=10_000))]
    frames: u64,
    /// The rig with the estimated rotations applied.
    #[arg(long)]
    out: PathBuf,
    /// Refuse a camera whose fit leaves a 95 % bound above this (degrees).
    #[arg(long, default_value_t = hemicam_calib::drift::DriftOptions::default().max_uncertainty_deg)]
    max_uncertainty_deg: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct PhotometricArgs {
    /// The rig (placed, as `calibrate rig` writes it: the flats are read deep inside
    /// each camera's cell).
    #[arg(long)]
    rig: PathBuf,
    /// Folder of reference flat-field frames cam0.png … camN.png.
    #[arg(long)]
    flat: PathBuf,
    /// Exposure series that measures the response curves: a folder of folders, each
    /// named by its exposure relative to --flat (`0.5/cam0.png …`, `0.25/…`, `2/…`).
    /// Without it every camera keeps the response the rig gives it (sRGB by default).
    #[arg(long)]
    exposures: Option<PathBuf>,
    /// Radiance of the flat field at the reference exposure (builtin:uniform: 0.5),
    /// in units where 1 is a camera's full scale at exposure 1.
    #[arg(long, default_value_t = hemicam_live::scenes::UNIFORM_RADIANCE, value_parser = check::positive(1e6))]
    flat_radiance: f64,
    /// Side of the pixel blocks averaged into one sample.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(2..=64))]
    block: u32,
    /// Keep this far (px) from the edges of each cell (default: the mirror edges'
    /// defocus blur at the camera's aperture, plus 3 px).
    #[arg(long, value_parser = check::real(0.0, 200.0))]
    margin_px: Option<f64>,
    /// The rig to write, with every camera's photometric model.
    #[arg(long)]
    out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Flags shared by `calibrate photometric` and `calibrate rig`.
struct FlatInputs<'a> {
    flat: &'a Path,
    exposures: Option<&'a Path>,
    settings: hemicam_calib::photometric::PhotometricSettings,
}

/// Calibrates the photometric model of every camera of `rig` in place; a report per
/// camera.
fn calibrate_photometric(
    rig: &mut hemicam_core::Rig,
    inputs: &FlatInputs,
) -> Result<Vec<serde_json::Value>> {
    let series = inputs
        .exposures
        .map(hemicam_io::images::exposure_series)
        .transpose()?
        .unwrap_or_default();
    // The reference flat at exposure 1, then the series: every camera's frame of each.
    let load = |dir: &Path| -> Result<Vec<_>> {
        rig.cameras
            .iter()
            .map(|cam| codes_of(&dir.join(format!("{}.png", cam.name)), cam))
            .collect()
    };
    let mut shots = vec![(1.0, load(inputs.flat)?)];
    for (t, dir) in &series {
        shots.push((*t, load(dir)?));
    }
    let fits = hemicam_calib::photometric::calibrate_cameras(rig, &shots, &inputs.settings)?;
    let mut reports = Vec::new();
    for (cam, fit) in rig.cameras.iter_mut().zip(fits) {
        let m = &fit.model;
        let corner = m.vignetting.factor(cam.intrinsics.r2_at(0.0, 0.0));
        reports.push(json!({
            "camera": cam.name,
            "response": m.response.describe(),
            "response_measured": fit.response_measured,
            "exposure": m.exposure,
            "white_balance": m.white_balance,
            "vignetting_poly": m.vignetting.poly,
            "corner_falloff": corner,
            "blocks": fit.blocks,
            "margin_px": fit.margin_px,
            "rms_percent": fit.rms_percent,
        }));
        cam.photometric = fit.model;
    }
    Ok(reports)
}

fn photometric(a: PhotometricArgs) -> Result<()> {
    let mut rig = crate::files::read_rig(&a.rig)?;
    let inputs = FlatInputs {
        flat: &a.flat,
        exposures: a.exposures.as_deref(),
        settings: hemicam_calib::photometric::PhotometricSettings {
            radiance: a.flat_radiance,
            block: a.block,
            margin_px: a.margin_px,
            ..Default::default()
        },
    };
    let reports = calibrate_photometric(&mut rig, &inputs)?;
    rig.validate()?;
    hemicam_io::atomic::write_rig(&a.out, &rig)?;
    if a.json {
        return print_json(&json!({"out": a.out, "cameras": reports}));
    }
    print_photometric(&reports);
    eprintln!("wrote {}", a.out.display());
    Ok(())
}

fn print_photometric(reports: &[serde_json::Value]) {
    println!("camera  response     exposure  white balance (r g b)   corner  fit rms");
    for r in reports {
        let wb: Vec<String> = r["white_balance"]
            .as_array()
            .map(|v| {
                v.iter()
                    .map(|x| format!("{:.3}", x.as_f64().unwrap_or(f64::NAN)))
                    .collect()
            })
            .unwrap_or_default();
        println!(
            "{:<7} {:<12} {:>8.4}  {:<22}  {:>6.3}  {:.2} %",
            r["camera"].as_str().unwrap_or("?"),
            format!(
                "{}{}",
                r["response"].as_str().unwrap_or("?"),
                if r["response_measured"].as_bool() == Some(true) {
                    " (fit)"
                } else {
                    ""
                }
            ),
            r["exposure"].as_f64().unwrap_or(f64::NAN),
            wb.join(" "),
            r["corner_falloff"].as_f64().unwrap_or(f64::NAN),
            r["rms_percent"].as_f64().unwrap_or(f64::NAN),
        );
    }
}

#[derive(Args)]
struct PlacementArgs {
    /// The (ideal) rig the camera belongs to.
    #[arg(long)]
    rig: PathBuf,
    /// Camera index (0 = centre camera).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..64))]
    camera: usize,
    /// Image of the uniformly lit mirror face (builtin:mirror-light), or a folder of
    /// frames of it, averaged (less noise: 8 frames place a camera 2–4 times as
    /// closely as one).
    #[arg(long)]
    image: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct RigCalArgs {
    /// Folder of mirror-light images cam0.png … camN.png (`simulate --scene
    /// builtin:mirror-light`), or of frame folders cam0/ … camN/ (`simulate --frames N`),
    /// each camera's frames averaged (less noise: 8 frames place a camera 2–4 times as
    /// closely as one).
    #[arg(long)]
    images: PathBuf,
    /// The ideal rig.
    #[arg(long)]
    rig: PathBuf,
    /// Folder of alpha-mirror images camK.png, for the α maps.
    #[arg(long)]
    alpha_mirror: Option<PathBuf>,
    /// Folder of alpha-direct images camK.png.
    #[arg(long)]
    alpha_direct: Option<PathBuf>,
    /// Folder of dark frames camK.png.
    #[arg(long)]
    dark: Option<PathBuf>,
    /// Folder of flat-field frames camK.png: calibrates every camera's photometric model
    /// (as `calibrate photometric`, radiance --flat-radiance), before the α maps.
    #[arg(long)]
    flat: Option<PathBuf>,
    /// With --flat: an exposure series for the response curves (`0.5/camK.png …`).
    #[arg(long, requires = "flat")]
    exposures: Option<PathBuf>,
    /// With --flat: the flat field's radiance.
    #[arg(long, default_value_t = hemicam_live::scenes::UNIFORM_RADIANCE, value_parser = check::positive(1e6))]
    flat_radiance: f64,
    /// The calibrated rig to write; α maps go to `<stem>-alpha/camK.exr` beside it.
    #[arg(long)]
    out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct MixingArgs {
    /// The rig the camera belongs to.
    #[arg(long)]
    rig: PathBuf,
    /// Camera index (0 = centre camera).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..64))]
    camera: usize,
    /// Frame lit only via the camera's own mirror face (builtin:alpha-mirror).
    #[arg(long)]
    mirror_lit: PathBuf,
    /// Frame lit only not via it (builtin:alpha-direct).
    #[arg(long)]
    direct_lit: Option<PathBuf>,
    /// Dark frame (lens capped or lights off).
    #[arg(long)]
    dark: Option<PathBuf>,
    /// Output α map (float EXR).
    #[arg(long)]
    out: PathBuf,
    /// Also write the share β of the aperture that sees past the mirror to the scene
    /// (float EXR; needs --direct-lit): what `--mixing unmix` needs beside α.
    #[arg(long)]
    direct_out: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct IntrinsicsArgs {
    /// The photos: a glob such as 'DIR/*.jpg' (quote it), or a folder.
    #[arg(
        long,
        required_unless_present = "from_opencv",
        conflicts_with = "from_opencv"
    )]
    images: Option<String>,
    /// Take the intrinsics from an OpenCV calibration instead (FileStorage YAML with
    /// camera_matrix and distortion_coefficients, as `cv2.calibrateCamera`'s users save
    /// them, or a camK.yml of `hemicam rig export --opencv`).
    #[arg(long, value_name = "FILE.yml")]
    from_opencv: Option<PathBuf>,
    /// Put the intrinsics into this rig's --camera and write the rig to --out; from
    /// checkerboards, with their standard deviations, which placement adds to its
    /// bounds.
    #[arg(long, requires_all = ["camera", "out"])]
    rig: Option<PathBuf>,
    /// With --rig: the camera (cam0 … camN) whose intrinsics these are.
    #[arg(long, requires = "rig")]
    camera: Option<String>,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, default_value = "9x6")]
    board: String,
    /// Side of a square (mm).
    #[arg(long, default_value_t = 25.0, value_parser = check::positive(1e4))]
    square_mm: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Write the intrinsics to this file (TOML), or with --rig the rig.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The files `pattern` names: every file of a folder, or a glob's matches (the `glob`
/// crate's syntax), sorted.
fn expand_glob(pattern: &str) -> Result<Vec<PathBuf>> {
    let p = Path::new(pattern);
    if p.is_dir() {
        return files_in(p);
    }
    let mut files: Vec<PathBuf> = glob::glob(pattern)
        .with_context(|| format!("--images {pattern}: not a valid pattern"))?
        .filter_map(|e| e.ok())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    Ok(files)
}

/// Every file of the folder `dir`, sorted.
fn files_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the folder", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    Ok(files)
}

pub fn run(a: CalibrateArgs) -> Result<()> {
    match a.what {
        CalibrateWhat::Intrinsics(args) => intrinsics(args),
        CalibrateWhat::Mixing(args) => mixing(args),
        CalibrateWhat::Placement(args) => placement(args),
        CalibrateWhat::Rig(args) => rig_calibration(args),
        CalibrateWhat::Photometric(args) => photometric(args),
        CalibrateWhat::Drift(args) => drift(args),
    }
}

fn drift(a: DriftArgs) -> Result<()> {
    let rig = crate::files::read_rig(&a.rig)?;
    let mut source = hemicam_live::open_source(&a.video, &rig, 30.0)
        .with_context(|| format!("--video {}", a.video))?;
    let indices: Vec<u64> = match source.len() {
        Some(len) if len > a.frames => (0..a.frames).map(|i| i * len / a.frames).collect(),
        Some(len) => (0..len).collect(),
        None => (0..a.frames).collect(),
    };
    let mut bufs = vec![Vec::new(); rig.cameras.len()];
    let mut frames = Vec::new();
    for &i in &indices {
        if !source.read(i, i as f64 / source.fps(), &mut bufs)? {
            break;
        }
        frames.push(bufs.clone());
    }
    if frames.is_empty() {
        bail!("--video {}: no frames", a.video);
    }
    let opts = hemicam_calib::drift::DriftOptions {
        max_uncertainty_deg: a.max_uncertainty_deg,
        ..Default::default()
    };
    let luminance = hemicam_calib::drift::luminance_frames(&rig, &frames);
    let d = hemicam_calib::drift::estimate_drift(&rig, &luminance, &opts)
        .with_context(|| format!("--video {}", a.video))?;
    hemicam_io::atomic::write_rig(&a.out, &d.rig)?;
    let cams: Vec<serde_json::Value> = d
        .cameras
        .iter()
        .map(|c| {
            json!({
                "camera": c.camera,
                "name": rig.cameras[c.camera].name,
                "rotation_deg": [c.rotation.x.to_degrees(), c.rotation.y.to_degrees(), c.rotation.z.to_degrees()],
                "angle_deg": c.rotation.norm().to_degrees(),
                "uncertainty_deg": c.uncertainty_deg,
                "frames_used": c.frames_used,
            })
        })
        .collect();
    if a.json {
        return print_json(&json!({
            "cameras": cams,
            "seam_residual_before": d.seam_residual_before,
            "seam_residual_after": d.seam_residual_after,
            "seam_residual_unit": "px (RMS tear of the scene's edges across the seams)",
            "seam_crossings": d.tears,
            "absolute": d.absolute,
            "blurred_edges": d.blurred,
            "frames": frames.len(),
            "edge_points": d.edge_points,
            "out": a.out.display().to_string(),
        }));
    }
    println!(
        "{:<8} {:>27} {:>9} {:>9} {:>7}",
        "camera", "rotation (rig frame, °)", "angle °", "95 % °", "frames"
    );
    for (c, v) in d.cameras.iter().zip(&cams) {
        println!(
            "{:<8} {:>9.4}{:>9.4}{:>9.4} {:>9.4} {:>9.4} {:>7}",
            rig.cameras[c.camera].name,
            c.rotation.x.to_degrees(),
            c.rotation.y.to_degrees(),
            c.rotation.z.to_degrees(),
            v["angle_deg"].as_f64().unwrap_or(f64::NAN),
            c.uncertainty_deg,
            c.frames_used
        );
    }
    println!(
        "seams' tears {:.2} px -> {:.2} px RMS over {} edge crossings; wrote {}",
        d.seam_residual_before,
        d.seam_residual_after,
        d.tears,
        a.out.display()
    );
    if !d.absolute {
        println!("no camera's mirror edges are sharp: the rig's mean rotation is held as given (the rotations are relative)");
    }
    Ok(())
}

/// A frame of camera `name` as linear RGB, refused unless it is the camera's size.
fn frame_of(
    path: &Path,
    k: &hemicam_core::Intrinsics,
    name: &str,
) -> Result<hemicam_core::image::Image<[f32; 3]>> {
    let img = hemicam_io::images::read_linear(path)?;
    if (img.width, img.height) != (k.width, k.height) {
        bail!(
            "{}: is {}×{}, but {name} is {}×{}",
            path.display(),
            img.width,
            img.height,
            k.width,
            k.height
        );
    }
    Ok(img)
}

/// A frame of camera `cam` as recorded (8-bit codes), refused unless it is the camera's
/// size.
fn codes_of(
    path: &Path,
    cam: &hemicam_core::Camera,
) -> Result<hemicam_core::image::Image<[u8; 3]>> {
    let k = cam.intrinsics;
    let img = hemicam_io::images::read_rgb8(path)?;
    if (img.width, img.height) != (k.width, k.height) {
        bail!(
            "{}: is {}×{}, but {} is {}×{}",
            path.display(),
            img.width,
            img.height,
            cam.name,
            k.width,
            k.height
        );
    }
    Ok(img)
}

/// A frame of a camera as the light that reached its lens: decoded with its response
/// and divided by its exposure, white balance and fall-off (the identity for the ideal
/// camera, whose frames are sRGB).
fn frame_with_model(
    path: &Path,
    cam: &hemicam_core::Camera,
) -> Result<hemicam_core::image::Image<[f32; 3]>> {
    let k = cam.intrinsics;
    if cam.photometric.is_identity() {
        return frame_of(path, &k, &cam.name);
    }
    let img = codes_of(path, cam)?;
    let p = &cam.photometric;
    let decode = p.response.decode8_table();
    let mut out = hemicam_core::image::Image::filled(k.width, k.height, [0.0f32; 3]);
    for y in 0..k.height {
        for x in 0..k.width {
            let v = hemicam_core::photometric::vignetting_at(cam, x as f64, y as f64);
            let c = img.get(x, y);
            out.set(
                x,
                y,
                std::array::from_fn(|ch| (decode[c[ch] as usize] / (p.gain(ch) * v)) as f32),
            );
        }
    }
    Ok(out)
}

/// A frame as linear luminance.
fn gray_of(
    path: &Path,
    k: &hemicam_core::Intrinsics,
    name: &str,
) -> Result<hemicam_core::image::Image<f32>> {
    Ok(frame_of(path, k, name)?.map(hemicam_core::image::luma))
}

/// A camera's mirror-light picture from `path`: one image, or a folder of frames of the
/// same still scene (`simulate --frames N` writes `camK/000000.png …`), averaged in
/// linear light, which divides the noise's variance by their number.
fn mirror_light_of(
    path: &Path,
    k: &hemicam_core::Intrinsics,
    name: &str,
) -> Result<hemicam_core::image::Image<f32>> {
    if !path.is_dir() {
        return gray_of(path, k, name);
    }
    let frames: Vec<PathBuf> = files_in(path)?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
        .collect();
    let frames = frames
        .iter()
        .map(|f| gray_of(f, k, name))
        .collect::<Result<Vec<_>>>()?;
    hemicam_core::image::mean_image(frames)
        .with_context(|| format!("{}: no .png frames of {name} in the folder", path.display()))
}

/// Camera `name`'s mirror-light picture in the folder `dir`: `camK.png`, or the frames in
/// `camK/`.
fn mirror_light_in(
    dir: &Path,
    k: &hemicam_core::Intrinsics,
    name: &str,
) -> Result<hemicam_core::image::Image<f32>> {
    let (file, frames) = (dir.join(format!("{name}.png")), dir.join(name));
    if !file.exists() && frames.is_dir() {
        mirror_light_of(&frames, k, name)
    } else {
        gray_of(&file, k, name)
    }
}

fn placement_json(
    rig: &hemicam_core::Rig,
    p: &hemicam_calib::placement::Placement,
) -> serde_json::Value {
    let r = hemicam_calib::placement::report(rig, p.camera, &p.rig_from_cam);
    let ideal = hemicam_calib::placement::report(rig, p.camera, &rig.ideal_pose(p.camera));
    json!({
        "camera": rig.cameras[p.camera].name,
        "rotation_deg": r.orientation_deg,
        "ideal_rotation_deg": ideal.orientation_deg,
        "rotation_error_deg": r.rotation_error_deg,
        "offset_mm": r.offset_mm,
        "edges_used": p.edges.iter().map(|e| e.edge.to_string()).collect::<Vec<_>>(),
        "residual_px": p.residual_px,
        "rotation_uncertainty_deg": p.rotation_uncertainty_deg,
        "position_uncertainty_mm": p.position_uncertainty_mm,
        "uncertainty_includes_intrinsics": rig.cameras[p.camera].intrinsics_sd_px.is_some(),
        "move": move_text(rig, p.camera, &r.offset_mm),
    })
}

/// The move that undoes an offset, in words.
fn move_text(rig: &hemicam_core::Rig, index: usize, offset: &[f64; 3]) -> String {
    let parts: Vec<String> = match rig.cameras[index].role {
        hemicam_core::CameraRole::Side { .. } => vec![
            dir(offset[0], "toward the prism", "away from the prism"),
            dir(
                offset[1],
                "to the camera's left (clockwise seen from above)",
                "to the camera's right (anticlockwise seen from above)",
            ),
            dir(offset[2], "down", "up"),
        ],
        hemicam_core::CameraRole::Centre => vec![
            dir(offset[0], "along −X", "along +X"),
            dir(offset[1], "along −Y", "along +Y"),
            dir(
                offset[2],
                "down (away from the opening)",
                "up (toward the opening)",
            ),
        ],
    };
    fn dir(v: f64, if_positive: &str, if_negative: &str) -> String {
        format!(
            "{:.3} mm {}",
            v.abs(),
            if v > 0.0 { if_positive } else { if_negative }
        )
    }
    format!("shift {}", parts.join(", "))
}

fn placement(a: PlacementArgs) -> Result<()> {
    let rig = crate::files::read_rig(&a.rig)?;
    let cam = rig.cameras.get(a.camera).with_context(|| {
        format!(
            "--camera {}: the rig has cam0…cam{}",
            a.camera,
            rig.cameras.len() - 1
        )
    })?;
    let gray = mirror_light_of(&a.image, &cam.intrinsics, &cam.name)?;
    let p = hemicam_calib::placement::estimate_placement(&rig, a.camera, &gray)?;
    let v = placement_json(&rig, &p);
    if a.json {
        return print_json(&v);
    }
    let (what, axes) = match cam.role {
        hemicam_core::CameraRole::Side { face } => (
            format!(
                "side camera of face {face}; orientation = (tilt, pan, roll) of its virtual camera"
            ),
            "(normal, tangent, vertical)",
        ),
        hemicam_core::CameraRole::Centre => (
            "centre camera; orientation = rotation about (X, Y, Z)".to_string(),
            "(X, Y, Z)",
        ),
    };
    let f3 = |x: &serde_json::Value| {
        x.as_array()
            .map(|a| {
                a.iter()
                    .map(|v| format!("{:>9.3}", v.as_f64().unwrap_or(f64::NAN)))
                    .collect::<String>()
            })
            .unwrap_or_default()
    };
    println!("{} ({what})", cam.name);
    println!(
        "edges used: {}; residual {:.3} px; 95 % bounds {:.3}°, {:.3} mm ({})",
        p.edges
            .iter()
            .map(|e| e.edge.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        p.residual_px,
        p.rotation_uncertainty_deg,
        p.position_uncertainty_mm,
        if cam.intrinsics_sd_px.is_some() {
            "the fit's and the intrinsics' standard deviations"
        } else {
            "the fit's alone: the rig records no standard deviations of the intrinsics"
        }
    );
    println!(
        "{:<10} {:>27}   {:>27}",
        "",
        "orientation (°)",
        format!("position offset {axes} (mm)")
    );
    println!(
        "{:<10} {}   {}",
        "desired",
        f3(&v["ideal_rotation_deg"]),
        f3(&json!([0.0, 0.0, 0.0]))
    );
    println!(
        "{:<10} {}   {}",
        "measured",
        f3(&v["rotation_deg"]),
        f3(&v["offset_mm"])
    );
    println!(
        "move: {}; rotation off by {:.3}°",
        v["move"].as_str().unwrap_or(""),
        v["rotation_error_deg"].as_f64().unwrap_or(f64::NAN)
    );
    Ok(())
}

fn rig_calibration(a: RigCalArgs) -> Result<()> {
    let ideal = crate::files::read_rig(&a.rig)?;
    let mut calibrated = ideal.clone();
    let stem = a
        .out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "rig".into());
    let alpha_dir_name = format!("{stem}-alpha");
    let alpha_dir = a.out.with_file_name(&alpha_dir_name);
    let mut reports = Vec::new();
    let mut alpha_maps = Vec::new();
    for (i, cam) in ideal.cameras.iter().enumerate() {
        let gray = mirror_light_in(&a.images, &cam.intrinsics, &cam.name)?;
        let p = hemicam_calib::placement::estimate_placement(&ideal, i, &gray)?;
        reports.push(placement_json(&ideal, &p));
        calibrated.cameras[i].rig_from_cam = p.rig_from_cam;
    }
    // The photometric models, read inside the placed cells, then the α maps from frames
    // linearised with them.
    let photometric = match &a.flat {
        Some(flat) => Some(calibrate_photometric(
            &mut calibrated,
            &FlatInputs {
                flat,
                exposures: a.exposures.as_deref(),
                settings: hemicam_calib::photometric::PhotometricSettings {
                    radiance: a.flat_radiance,
                    ..Default::default()
                },
            },
        )?),
        None => None,
    };
    for (i, cam) in ideal.cameras.iter().enumerate() {
        if let Some(dir) = &a.alpha_mirror {
            let model = calibrated.cameras[i].clone();
            let load = |d: &Path| frame_with_model(&d.join(format!("{}.png", cam.name)), &model);
            let lit = load(dir)?;
            let direct = a.alpha_direct.as_deref().map(load).transpose()?;
            let dark = a.dark.as_deref().map(load).transpose()?;
            let map = hemicam_calib::mixing::estimate_alpha(&lit, direct.as_ref(), dark.as_ref())
                .with_context(|| cam.name.clone())?;
            alpha_maps.push((cam.name.clone(), map.alpha));
            calibrated.cameras[i].alpha_map = Some(format!("{alpha_dir_name}/{}.exr", cam.name));
            if let Some(direct) = map.direct {
                let name = format!("{}-direct", cam.name);
                calibrated.cameras[i].direct_map = Some(format!("{alpha_dir_name}/{name}.exr"));
                alpha_maps.push((name, direct));
            }
        }
    }
    calibrated.name = format!("{} (calibrated)", ideal.name);
    calibrated.validate()?;
    if !alpha_maps.is_empty() {
        std::fs::create_dir_all(&alpha_dir)
            .with_context(|| format!("{}: cannot create", alpha_dir.display()))?;
        for (name, map) in &alpha_maps {
            hemicam_io::images::write_exr_gray(&alpha_dir.join(format!("{name}.exr")), map)?;
        }
    }
    hemicam_io::atomic::write_rig(&a.out, &calibrated)?;
    if a.json {
        return print_json(&json!({
            "out": a.out,
            "cameras": reports,
            "alpha_maps": !alpha_maps.is_empty(),
            "photometric": photometric,
        }));
    }
    if let Some(p) = &photometric {
        print_photometric(p);
    }
    for r in &reports {
        println!(
            "{:<5} rotation {:.3}° off (± {:.3}°), offset {:?} mm (± {:.3} mm), residual {:.3} px — {}",
            r["camera"].as_str().unwrap_or("?"),
            r["rotation_error_deg"].as_f64().unwrap_or(f64::NAN),
            r["rotation_uncertainty_deg"].as_f64().unwrap_or(f64::NAN),
            r["offset_mm"]
                .as_array()
                .map(|v| v
                    .iter()
                    .map(|x| format!("{:.3}", x.as_f64().unwrap_or(f64::NAN)))
                    .collect::<Vec<_>>())
                .unwrap_or_default(),
            r["position_uncertainty_mm"].as_f64().unwrap_or(f64::NAN),
            r["residual_px"].as_f64().unwrap_or(f64::NAN),
            r["move"].as_str().unwrap_or("")
        );
    }
    if alpha_maps.is_empty() {
        eprintln!("note: no --alpha-mirror folder, so the calibrated rig has no α maps (mixing compensation needs them)");
    }
    eprintln!("wrote {}", a.out.display());
    Ok(())
}

fn mixing(a: MixingArgs) -> Result<()> {
    let rig = crate::files::read_rig(&a.rig)?;
    let cam = rig.cameras.get(a.camera).with_context(|| {
        format!(
            "--camera {}: the rig has cam0…cam{}",
            a.camera,
            rig.cameras.len() - 1
        )
    })?;
    let k = cam.intrinsics;
    let load = |p: &Path| frame_of(p, &k, &cam.name);
    let lit = load(&a.mirror_lit)?;
    let direct = a.direct_lit.as_deref().map(load).transpose()?;
    let dark = a.dark.as_deref().map(load).transpose()?;
    let map = hemicam_calib::mixing::estimate_alpha(&lit, direct.as_ref(), dark.as_ref())
        .with_context(|| cam.name.clone())?;
    if a.direct_out.is_some() && a.direct_lit.is_none() {
        bail!("--direct-out needs --direct-lit (β comes from the direct-lit frame)");
    }
    hemicam_io::images::write_exr_gray(&a.out, &map.alpha)?;
    if let Some(path) = &a.direct_out {
        match &map.direct {
            Some(d) => hemicam_io::images::write_exr_gray(path, d)?,
            None => bail!(
                "{}: the direct-lit frame has no light (a camera that sees only the body past its mirror, such as the centre camera, has no β map)",
                a.direct_lit.as_deref().unwrap_or(Path::new("")).display()
            ),
        }
    }
    let band = map
        .alpha
        .data
        .iter()
        .filter(|&&v| v > 0.02 && v < 0.98)
        .count();
    if a.json {
        return print_json(
            &json!({"camera": cam.name, "out": a.out, "band_pixels": band,
            "mirror_level": map.mirror_level, "direct_level": map.direct_level}),
        );
    }
    println!(
        "{}: α map written to {} ({} pixels in mixing bands; mirror level {:.4}{})",
        cam.name,
        a.out.display(),
        band,
        map.mirror_level,
        map.direct_level
            .map(|l| format!(", direct level {l:.4}"))
            .unwrap_or_else(|| ", no direct light".into())
    );
    Ok(())
}

/// The rig of `--rig` and the index of its `--camera`, checked.
fn rig_camera(a: &IntrinsicsArgs) -> Result<Option<(hemicam_core::Rig, usize)>> {
    let (Some(path), Some(name)) = (&a.rig, &a.camera) else {
        return Ok(None);
    };
    let rig = crate::files::read_rig(path)?;
    let index = rig
        .cameras
        .iter()
        .position(|c| &c.name == name)
        .with_context(|| {
            format!(
                "--camera {name}: {} has cameras cam0 … cam{}",
                path.display(),
                rig.cameras.len() - 1
            )
        })?;
    Ok(Some((rig, index)))
}

/// Writes intrinsics `k` into the rig's camera (to --out), as `--rig` asks, with the
/// standard deviations of fx, fy, cx and cy where the calibration gave them (else the
/// camera's old ones are dropped: they were for other intrinsics).
fn write_into_rig(
    a: &IntrinsicsArgs,
    (mut rig, index): (hemicam_core::Rig, usize),
    k: hemicam_core::Intrinsics,
    sd: Option<[f64; 4]>,
) -> Result<()> {
    let cam = &mut rig.cameras[index];
    let old = cam.intrinsics;
    if (k.width, k.height) != (old.width, old.height) {
        bail!(
            "--camera {}: the intrinsics are for a {}×{} image, the camera's sensor is {}×{}",
            cam.name,
            k.width,
            k.height,
            old.width,
            old.height
        );
    }
    cam.intrinsics = k;
    cam.intrinsics_sd_px = sd;
    rig.validate()?;
    let out = a.out.as_ref().expect("clap requires --out with --rig");
    hemicam_io::atomic::write_rig(out, &rig)?;
    eprintln!(
        "wrote {} ({}'s intrinsics replaced)",
        out.display(),
        rig.cameras[index].name
    );
    Ok(())
}

/// `calibrate intrinsics --from-opencv`: intrinsics made elsewhere, checked and used.
fn intrinsics_from_opencv(a: &IntrinsicsArgs, path: &Path) -> Result<()> {
    let target = rig_camera(a)?;
    let size = target.as_ref().map(|(rig, i)| {
        let k = rig.cameras[*i].intrinsics;
        (k.width, k.height)
    });
    let k = hemicam_io::exchange::opencv::read_intrinsics(path, size)?;
    if a.json {
        print_json(&json!({
            "from": path, "width": k.width, "height": k.height,
            "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "dist": k.dist.to_array(),
        }))?;
    } else {
        let d = k.dist.to_array();
        println!("{}: {}×{}", path.display(), k.width, k.height);
        println!(
            "  fx {:>10.3}   fy {:>10.3}   cx {:>10.3}   cy {:>10.3}",
            k.fx, k.fy, k.cx, k.cy
        );
        println!(
            "  k1 {:.5}  k2 {:.5}  p1 {:.5}  p2 {:.5}  k3 {:.5}",
            d[0], d[1], d[2], d[3], d[4]
        );
    }
    match target {
        Some(t) => write_into_rig(a, t, k, None),
        None => {
            if let Some(out) = &a.out {
                hemicam_io::atomic::write_atomic(out, intrinsics_toml(&k, None).as_bytes())?;
            }
            Ok(())
        }
    }
}

/// The `hemicam-intrinsics/1` file of a calibration (with its RMS and view count where it
/// came from images).
fn intrinsics_toml(k: &hemicam_core::Intrinsics, fit: Option<(f64, usize)>) -> String {
    let head = match fit {
        Some((rms, views)) => format!("# hemicam intrinsics, {views} views, RMS {rms:.4} px\n"),
        None => "# hemicam intrinsics, imported from OpenCV\n".to_string(),
    };
    let tail = match fit {
        Some((rms, views)) => format!("rms_px = {rms}\nviews_used = {views}\n"),
        None => String::new(),
    };
    format!(
        "{head}format = \"hemicam-intrinsics/1\"\nwidth = {}\nheight = {}\nfx = {}\nfy = {}\ncx = {}\ncy = {}\ndist = [{}]\n{tail}",
        k.width,
        k.height,
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        k.dist.to_array().map(|v| v.to_string()).join(", "),
    )
}

fn intrinsics(a: IntrinsicsArgs) -> Result<()> {
    if let Some(path) = &a.from_opencv {
        return intrinsics_from_opencv(&a, path);
    }
    let target = rig_camera(&a)?;
    let pattern = a
        .images
        .clone()
        .expect("clap requires --images or --from-opencv");
    let board = crate::files::parse_board(&a.board, a.square_mm, 3)?;
    let paths = expand_glob(&pattern)?;
    if paths.is_empty() {
        bail!("--images {pattern}: no file matches");
    }
    let mut size = None;
    let mut views = Vec::new();
    let mut names = Vec::new();
    let mut rejected: Vec<(String, String)> = Vec::new();
    for p in &paths {
        let img = hemicam_io::images::read_gray8(p)?;
        match size {
            None => size = Some((img.width, img.height, p.clone())),
            Some((w, h, ref first)) if (w, h) != (img.width, img.height) => bail!(
                "{}: is {}×{}, but {} is {w}×{h}: all views must come from one camera",
                p.display(),
                img.width,
                img.height,
                first.display()
            ),
            _ => {}
        }
        match find_chessboard(&img, board.cols, board.rows) {
            Ok(c) => {
                views.push(c);
                names.push(p.display().to_string());
            }
            Err(e) => rejected.push((p.display().to_string(), e.to_string())),
        }
    }
    let (w, h, _) = size.context("no image")?;
    let cal = calibrate(w, h, &board, &views).with_context(|| {
        format!(
            "{} of {} views have a {}x{} board{}",
            views.len(),
            paths.len(),
            board.cols,
            board.rows,
            rejected
                .first()
                .map(|(n, why)| format!(" ({n}: {why})"))
                .unwrap_or_default()
        )
    })?;
    for (i, why) in &cal.rejected {
        rejected.push((names[*i].clone(), why.clone()));
    }
    let k = cal.intrinsics;
    let per_view: Vec<serde_json::Value> = cal
        .views_used
        .iter()
        .zip(&cal.per_view_rms_px)
        .map(|(&i, e)| json!({"image": names[i], "rms_px": e}))
        .collect();
    let report_only = target.is_none();
    if let Some(t) = target {
        let sd = cal.std_devs.map(|s| [s[0], s[1], s[2], s[3]]);
        write_into_rig(&a, t, k, sd)?;
    }
    if let (true, Some(out)) = (report_only, &a.out) {
        let text = intrinsics_toml(&k, Some((cal.rms_px, cal.views_used.len())));
        hemicam_io::atomic::write_atomic(out, text.as_bytes())?;
    }
    if a.json {
        return print_json(&json!({
            "views_used": cal.views_used.len(),
            "rms_px": cal.rms_px,
            "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
            "dist": k.dist.to_array(),
            "std_devs": cal.std_devs.map(|s| json!({"fx": s[0], "fy": s[1], "cx": s[2], "cy": s[3], "dist": &s[4..]})),
            "per_view": per_view,
            "rejected": rejected.iter().map(|(n, why)| json!({"image": n, "reason": why})).collect::<Vec<_>>(),
        }));
    }
    println!(
        "{} of {} views used, RMS reprojection error {:.4} px",
        cal.views_used.len(),
        paths.len(),
        cal.rms_px
    );
    let sd = cal.std_devs.unwrap_or([f64::NAN; 9]);
    println!(
        "  fx {:>10.3} ± {:.3}   fy {:>10.3} ± {:.3}",
        k.fx, sd[0], k.fy, sd[1]
    );
    println!(
        "  cx {:>10.3} ± {:.3}   cy {:>10.3} ± {:.3}",
        k.cx, sd[2], k.cy, sd[3]
    );
    let d = k.dist.to_array();
    println!(
        "  k1 {:.5}  k2 {:.5}  p1 {:.5}  p2 {:.5}  k3 {:.5}",
        d[0], d[1], d[2], d[3], d[4]
    );
    for (i, e) in cal.views_used.iter().zip(&cal.per_view_rms_px) {
        println!("  {:>8.4} px  {}", e, names[*i]);
    }
    for (n, why) in &rejected {
        println!("  rejected  {n}: {why}");
    }
    Ok(())
}
