//! `hemicam rig`: build a rig from a design, show it, export it as glTF / STL.

use crate::check;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use hemicam_core::rig::{DesignAngles, RigSpec};
use hemicam_core::{rig_file, Rig};
use serde_json::{json, Value};

use hemicam_io::atomic::write_rig;

use crate::files::{print_json, read_rig};

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, allow_negative_numbers = true)]
/// Without a subcommand: build a rig (the prototype by default) and write its file.
pub struct RigArgs {
    #[command(subcommand)]
    command: Option<RigCommand>,
    #[command(flatten)]
    build: BuildArgs,
}

#[derive(Clone, Copy, ValueEnum)]
enum Preset {
    /// The paper's prototype (§6.1): N = 6 prism, tilt 42.5°, 4 mm / 3.5 mm lenses.
    Prototype,
}

#[derive(Args)]
struct BuildArgs {
    /// Start from a preset (the default when --faces is not given).
    #[arg(long, value_enum, conflicts_with = "faces")]
    preset: Option<Preset>,
    /// Number of mirror faces of a new design.
    #[arg(long, value_parser = clap::value_parser!(u32).range(3..=64))]
    faces: Option<u32>,
    /// Tilt θ of the side cameras (degrees).
    #[arg(long, requires = "faces", conflicts_with = "optimal", value_parser = check::real(-90.0, 90.0))]
    tilt_deg: Option<f64>,
    /// Take the optimal tilt of paper §2 for the sensor's aspect ratio.
    #[arg(long, requires = "faces")]
    optimal: bool,
    /// Side cameras' vertical FOV φ (degrees; default from eq. 1 with φ_c = φ).
    #[arg(long, requires = "faces", value_parser = check::positive(180.0))]
    side_vfov_deg: Option<f64>,
    /// Centre camera's vertical FOV φ_c (degrees; default from eq. 1).
    #[arg(long, requires = "faces", value_parser = check::positive(180.0))]
    centre_vfov_deg: Option<f64>,
    /// Mirror slope ψ (degrees; default 90, a prism, where eq. 2 allows it).
    #[arg(long, value_parser = check::positive(180.0))]
    slope_deg: Option<f64>,
    /// Distance from the axis to each face at O's height (mm).
    #[arg(long, conflicts_with = "width_mm", value_parser = check::positive(1e4))]
    apothem_mm: Option<f64>,
    /// Width across flats at O's height (mm), twice the apothem.
    #[arg(long, value_parser = check::positive(2e4))]
    width_mm: Option<f64>,
    /// Sensor size in pixels, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    sensor: Option<(u32, u32)>,
    /// Pixel pitch (µm).
    #[arg(long, value_parser = check::positive(1e3))]
    pixel_pitch_um: Option<f64>,
    /// Side lens focal length (mm; default: the sensor's height spans φ).
    #[arg(long, value_parser = check::positive(1e4))]
    side_focal_mm: Option<f64>,
    /// Centre lens focal length (mm; default: the sensor's height spans φ_c).
    #[arg(long, value_parser = check::positive(1e4))]
    centre_focal_mm: Option<f64>,
    /// f-number of every lens.
    #[arg(long, value_parser = check::positive(1e3))]
    f_number: Option<f64>,
    /// Focus distance (mm).
    #[arg(long, value_parser = check::positive(1e9))]
    focus_mm: Option<f64>,
    /// Width of the flat transitions at the top edges (mm).
    #[arg(long, value_parser = check::real(0.0, 1e3))]
    transition_mm: Option<f64>,
    /// Wall thickness of the hollow body (mm).
    #[arg(long, value_parser = check::positive(1e3))]
    wall_mm: Option<f64>,
    /// Elevation of the mirrors' bottom edges (degrees; default θ − φ/2, the side cells'
    /// lower boundary).
    #[arg(long, value_parser = check::real(-90.0, 90.0))]
    mirror_bottom_elevation_deg: Option<f64>,
    /// Name written into the rig file.
    #[arg(long)]
    name: Option<String>,
    /// Output rig file (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Subcommand)]
enum RigCommand {
    /// Summarise a rig: field of view, each camera's pose and the mirror edges it sees.
    Show {
        /// The rig file.
        file: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Export a rig: as a 3-D model (glTF, STL), or for OpenCV, COLMAP and Hugin as its
    /// seven virtual cameras at O (docs/exchange.md).
    Export(ExportArgs),
}

#[derive(Args)]
struct ExportArgs {
    /// The rig file.
    file: PathBuf,
    /// glTF binary output (.glb): prism, physical and virtual camera frusta.
    #[arg(long)]
    gltf: Option<PathBuf>,
    /// STL output of the prism body alone (mm).
    #[arg(long)]
    stl: Option<PathBuf>,
    /// A folder of OpenCV FileStorage files, camK.yml: camera_matrix,
    /// distortion_coefficients, image size, rig_from_cam, and the virtual camera's.
    #[arg(long, value_name = "DIR")]
    opencv: Option<PathBuf>,
    /// A COLMAP text model (cameras.txt, images.txt, points3D.txt) of the virtual
    /// cameras; with --frames, their mirrored frames in DIR/images/.
    #[arg(long, value_name = "DIR")]
    colmap: Option<PathBuf>,
    /// A Hugin project of the virtual cameras, their pinhole images (mirrored,
    /// undistorted, masked to their cells) written beside it from --frames.
    #[arg(long, value_name = "FILE.pto", requires = "frames")]
    pto: Option<PathBuf>,
    /// Width of the equirectangular panorama the Hugin project renders (default: the
    /// rig's native width).
    #[arg(long, requires = "pto", value_parser = clap::value_parser!(u32).range(2..=check::MAX_WIDTH as i64))]
    pto_width: Option<u32>,
    /// Folder with cam0.png … camN.png: the frames --colmap and --pto write as the
    /// virtual cameras see them.
    #[arg(long)]
    frames: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{s:?} is not WIDTHxHEIGHT"))?;
    let w: u32 = w
        .parse()
        .map_err(|_| format!("{w:?} is not a width in pixels"))?;
    let h: u32 = h
        .parse()
        .map_err(|_| format!("{h:?} is not a height in pixels"))?;
    if w == 0 || h == 0 {
        return Err("a sensor needs at least one pixel".into());
    }
    Ok((w, h))
}

pub fn run(args: RigArgs) -> Result<()> {
    match args.command {
        Some(RigCommand::Show { file, json }) => show(&read_rig(&file)?, json),
        Some(RigCommand::Export(a)) => export(a),
        None => build(args.build),
    }
}

fn export(a: ExportArgs) -> Result<()> {
    if a.gltf.is_none()
        && a.stl.is_none()
        && a.opencv.is_none()
        && a.colmap.is_none()
        && a.pto.is_none()
    {
        bail!("rig export: give at least one of --gltf FILE.glb, --stl FILE.stl, --opencv DIR, --colmap DIR, --pto FILE.pto");
    }
    let rig = read_rig(&a.file)?;
    // Every frame is read and checked before anything is written.
    let frames = a
        .frames
        .as_ref()
        .map(|dir| crate::files::read_frames(&rig, dir))
        .transpose()?;
    let image_of = |i: usize, bytes: &[u8]| hemicam_core::image::Image {
        width: rig.cameras[i].intrinsics.width,
        height: rig.cameras[i].intrinsics.height,
        data: bytes.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    if let Some(path) = &a.gltf {
        hemicam_io::atomic::write_atomic(path, &hemicam_io::rig_model::rig_glb(&rig))?;
        println!(
            "wrote {} (prism, 7 camera frusta and their virtual cameras at O)",
            path.display()
        );
    }
    if let Some(path) = &a.stl {
        hemicam_io::atomic::write_atomic(path, &hemicam_io::rig_model::prism_stl(&rig))?;
        println!("wrote {} (prism body, mm)", path.display());
    }
    use hemicam_io::exchange::{colmap, hugin, opencv};
    if let Some(dir) = &a.opencv {
        let out = hemicam_io::outdir::OutputDir::create(dir)?;
        for (i, cam) in rig.cameras.iter().enumerate() {
            std::fs::write(
                out.path(format!("{}.yml", cam.name))?,
                opencv::camera_yaml(&rig, i),
            )
            .with_context(|| format!("{}: cannot write {}.yml", dir.display(), cam.name))?;
        }
        out.commit()?;
        println!(
            "wrote {} (OpenCV FileStorage: {} cameras)",
            dir.display(),
            rig.cameras.len()
        );
    }
    if let Some(dir) = &a.colmap {
        let out = hemicam_io::outdir::OutputDir::create(dir)?;
        for (name, text) in colmap::model(&rig) {
            std::fs::write(out.path(name)?, text)
                .with_context(|| format!("{}: cannot write {name}", dir.display()))?;
        }
        if let Some(frames) = &frames {
            for (i, f) in frames.iter().enumerate() {
                let img = hemicam_io::exchange::mirrored_frame(&rig, i, &image_of(i, f));
                hemicam_io::images::write_png_rgb8(
                    &out.path(format!("images/{}.png", rig.cameras[i].name))?,
                    &img,
                )?;
            }
        }
        out.commit()?;
        println!(
            "wrote {} (COLMAP text model of the virtual cameras{})",
            dir.display(),
            if frames.is_some() {
                ", with their frames"
            } else {
                ""
            }
        );
    }
    if let (Some(pto), Some(frames)) = (&a.pto, &frames) {
        let folder = match pto.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&folder)
            .with_context(|| format!("{}: cannot create the folder", folder.display()))?;
        let stem = pto
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "hugin".into());
        let mut names = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            let cam = &rig.cameras[i];
            let name = format!("{stem}-{}.png", cam.name);
            // Hugin gets the ideal camera's codes, as the stitcher works in them.
            let ideal = match hemicam_stitch::photometric::CameraCorrection::new(cam) {
                None => image_of(i, f),
                Some(c) => image_of(i, &c.apply_exact(f)),
            };
            let img = hemicam_io::exchange::pinhole_frame(&rig, i, &ideal);
            hemicam_io::images::write_png_rgba8(&folder.join(&name), &img)?;
            names.push(name);
        }
        let width = a
            .pto_width
            .unwrap_or_else(|| hemicam_stitch::Projection::native_equirect_width(&rig));
        hemicam_io::atomic::write_atomic(pto, hugin::project(&rig, &names, width).as_bytes())?;
        println!("wrote {} (Hugin project of the virtual cameras, {width}×{} equirectangular) and its {} images beside it", pto.display(), width / 2, names.len());
    }
    let not_ideal: Vec<&str> = rig
        .cameras
        .iter()
        .filter(|c| !c.photometric.is_identity())
        .map(|c| c.name.as_str())
        .collect();
    if a.colmap.is_some() && frames.is_some() && !not_ideal.is_empty() {
        eprintln!("note: COLMAP's images are the frames as recorded; {} have photometric models that hemicam's stitcher undoes", not_ideal.join(", "));
    }
    Ok(())
}

fn build(a: BuildArgs) -> Result<()> {
    let mut spec = match a.faces {
        None => RigSpec::prototype(),
        Some(faces) => {
            let tilt = match (a.tilt_deg, a.optimal) {
                (Some(t), _) => Some(t),
                (None, true) => None,
                (None, false) => bail!("--faces {faces}: give the side cameras' tilt with --tilt-deg or take the optimum with --optimal"),
            };
            RigSpec::for_angles(&DesignAngles {
                faces,
                tilt_deg: tilt,
                side_vfov_deg: a.side_vfov_deg,
                centre_vfov_deg: a.centre_vfov_deg,
                slope_deg: a.slope_deg,
                sensor: a.sensor.unwrap_or((640, 480)),
            })
            .map_err(|e| match tilt {
                None => anyhow::anyhow!("--optimal: {e}"),
                Some(_) => anyhow::Error::msg(e),
            })?
        }
    };
    if a.faces.is_none() {
        if let Some(s) = a.slope_deg {
            spec.slope_deg = s;
        }
        if let Some((w, h)) = a.sensor {
            spec.width = w;
            spec.height = h;
        }
    }
    if let Some(r) = a.apothem_mm {
        spec.apothem_mm = r;
    }
    if let Some(w) = a.width_mm {
        spec.apothem_mm = 0.5 * w;
    }
    if let Some(p) = a.pixel_pitch_um {
        spec.pixel_pitch_mm = p * 1e-3;
    }
    if let Some(f) = a.side_focal_mm {
        spec.side_focal_mm = Some(f);
    }
    if let Some(f) = a.centre_focal_mm {
        spec.centre_focal_mm = Some(f);
    }
    if let Some(n) = a.f_number {
        spec.f_number = n;
    }
    if let Some(f) = a.focus_mm {
        spec.focus_mm = f;
    }
    if let Some(t) = a.transition_mm {
        spec.transition_mm = t;
    }
    if let Some(w) = a.wall_mm {
        spec.wall_mm = w;
    }
    if let Some(e) = a.mirror_bottom_elevation_deg {
        spec.mirror_bottom_elevation_deg = Some(e);
    }
    if let Some(n) = a.name {
        spec.name = n;
    }
    let rig = spec
        .build()
        .context("the rig these options describe is not valid")?;
    match a.out {
        Some(path) => {
            write_rig(&path, &rig)?;
            eprintln!(
                "wrote {}: {} faces, 360° × {:.1}°, {} cameras",
                path.display(),
                rig.faces(),
                rig.design.total_vfov_deg(),
                rig.cameras.len()
            );
        }
        None => print!("{}", rig_file::rig_to_toml(&rig)),
    }
    Ok(())
}

fn show(rig: &Rig, as_json: bool) -> Result<()> {
    let mut s = hemicam_io::rig_summary::summary(rig);
    // The share of the field that no camera's cell pixels reach where the cameras
    // stand (the directions behind the flat transitions; slivers when a camera is off
    // its ideal pose), from the equirect table at half the native width.
    let proj = hemicam_stitch::Projection::rig_equirect(
        rig,
        (hemicam_stitch::Projection::native_equirect_width(rig) / 2).max(64),
    );
    let blind = hemicam_stitch::RemapTable::build(rig, &proj).blind_fraction();
    s["blind_fraction"] = json!(blind);
    if as_json {
        return print_json(&s);
    }
    let d = &s["design"];
    let p = &s["prism"];
    println!(
        "rig {:?}: {} faces, field of view 360° × {:.1}°",
        rig.name,
        rig.faces(),
        rig.design.total_vfov_deg()
    );
    println!(
        "design: tilt {:.3}°, side FOV {:.3}°, centre FOV {:.3}°, utilisation {:.1}%, side/centre resolution {:.3}",
        rig.design.tilt_deg,
        rig.design.side_vfov_deg,
        rig.design.centre_vfov_deg,
        100.0 * d["utilization"].as_f64().unwrap_or(f64::NAN),
        d["resolution_ratio"].as_f64().unwrap_or(f64::NAN)
    );
    println!(
        "prism: slope {:.2}°, {:.2} mm across flats, {:.2} mm tall, mirror from {:.2} to {:.2} mm above O, {:.2} mm flat transitions",
        rig.prism.slope_deg,
        p["across_flats_mm"].as_f64().unwrap_or(f64::NAN),
        p["height_mm"].as_f64().unwrap_or(f64::NAN),
        rig.prism.mirror_bottom_mm,
        rig.prism.mirror_top_mm,
        rig.prism.transition_mm
    );
    println!(
        "{:<5} {:<7} {:>7} {:>6} {:>15} {:>28} {:>17} {:>16}  edges seen",
        "cam",
        "role",
        "f (mm)",
        "f/#",
        "FOV h×v (°)",
        "position (mm)",
        "axis az/el (°)",
        "off ideal"
    );
    for c in s["cameras"].as_array().into_iter().flatten() {
        let f = |k: &str| c[k].as_f64().unwrap_or(f64::NAN);
        let pos: Vec<f64> = c["position_mm"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_f64)
            .collect();
        let role = match c["face"].as_u64() {
            Some(face) => format!("face {face}"),
            None => "centre".into(),
        };
        let edges: Vec<&str> = c["visible_edges"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_str)
            .collect();
        println!(
            "{:<5} {:<7} {:>7.2} {:>6.2} {:>7.1} × {:<5.1} {:>9.2} {:>8.2} {:>8.2}  {:>7.2} / {:<6.2} {:>5.3}mm {:>5.3}°  {}",
            c["name"].as_str().unwrap_or("?"),
            role,
            f("focal_mm"),
            f("f_number"),
            f("hfov_deg"),
            f("vfov_deg"),
            pos.first().copied().unwrap_or(f64::NAN),
            pos.get(1).copied().unwrap_or(f64::NAN),
            pos.get(2).copied().unwrap_or(f64::NAN),
            f("axis_azimuth_deg"),
            f("axis_elevation_deg"),
            f("offset_from_ideal_mm"),
            f("rotation_from_ideal_deg"),
            edges.join(", ")
        );
    }
    println!("virtual cameras (the side cameras reflected in their faces): at O, axes at elevation {:.2}°, azimuths k·{:.1}°", rig.design.tilt_deg, 360.0 / rig.faces() as f64);
    println!(
        "blind: {:.3} % of the field is seen by no camera's cell pixels where the cameras stand (filled across from both sides when stitching)",
        100.0 * blind
    );
    for c in &rig.cameras {
        if let Some(sd) = c.intrinsics_sd_px {
            println!(
                "{:<5} intrinsics known to ± {:.3} {:.3} px (fx fy), {:.3} {:.3} px (cx cy), one standard deviation; placement's bounds take them in",
                c.name, sd[0], sd[1], sd[2], sd[3]
            );
        }
    }
    for c in &rig.cameras {
        let m = &c.photometric;
        if m.is_identity() {
            continue;
        }
        println!(
            "{:<5} photometric: {}, exposure {:.4}, white balance {:.4} {:.4} {:.4}, fall-off {:.3} at 20° off axis",
            c.name,
            m.response.describe(),
            m.exposure,
            m.white_balance[0],
            m.white_balance[1],
            m.white_balance[2],
            m.vignetting.factor(20f64.to_radians().tan().powi(2))
        );
    }
    if rig.cameras.iter().all(|c| c.photometric.is_identity()) {
        println!("photometric: every camera the ideal one (sRGB, exposure 1, no fall-off; `calibrate photometric` measures them)");
    }
    Ok(())
}
