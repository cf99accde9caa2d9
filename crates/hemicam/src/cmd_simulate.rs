//! `hemicam simulate`: ray-traced images of every camera of a rig, with ground truth.

use crate::check;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args;
use hemicam_core::image::{Image, Rgb};
use hemicam_core::photometric::Response;
use hemicam_core::rig_file;
use hemicam_core::Rig;
use hemicam_sim::board::{Board, BoardScene};
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_sim::photometric::{jitter, AutoExposure, Jitter};
use hemicam_sim::render::{
    encode_camera, render_bare, render_camera_with_progress, truth_panorama, CameraImage,
};
use rayon::prelude::*;

use hemicam_sim::{Noise, RenderSettings, World};
use serde_json::json;

use hemicam_live::scenes::{self as scenes, SceneSpec};

use crate::files::{print_json, read_rig};
use crate::progress::Progress;
use hemicam_io::outdir::OutputDir;

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct SimulateArgs {
    /// The rig to render.
    #[arg(long)]
    rig: PathBuf,
    /// builtin:lobby (default), builtin:mirror-light, builtin:alpha-mirror,
    /// builtin:alpha-direct, builtin:uniform (radiance 0.5 from every direction: the
    /// flat field of `calibrate photometric`), builtin:checkerboard, an environment map
    /// (EXR, HDR, PNG, JPEG; zenith +Z) or a TOML scene file.
    #[arg(long, default_value = "builtin:lobby")]
    scene: String,
    /// Output folder: camK.png, truth.exr, alpha/camK.exr, rig-actual.toml.
    #[arg(long)]
    out: PathBuf,
    /// Samples per pixel (aperture × pixel area).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=check::MAX_SAMPLES as i64))]
    samples: u32,
    /// Seed of every random number (aperture samples, noise, perturbation).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Pinhole cameras instead of the rig's thin lenses.
    #[arg(long)]
    pinhole: bool,
    /// Radiance multiplier before the sensor.
    #[arg(long, default_value_t = 1.0, value_parser = check::positive32(1e6))]
    exposure: f32,
    /// Natural cos⁴ vignetting (recorded in each camera's photometric model).
    #[arg(long)]
    vignetting: bool,
    /// Cameras that disagree as real ones do: per camera, seeded by --seed, exposure
    /// ±20 %, white balance ±10 % per channel, cos⁴ plus a random radial fall-off, and
    /// an sRGB or gamma 1.8…2.6 response; recorded in rig-actual.toml.
    #[arg(long)]
    photometric_jitter: bool,
    /// Every camera's response curve: srgb, linear, gamma:G (code = x^(1/G)) or
    /// curve:C1,C2,C3 (sRGB plus the EMoR-style basis, docs/rig-format.md).
    #[arg(long)]
    response: Option<String>,
    /// Sequences: auto-exposure that swings each camera's exposure by this fraction
    /// (0.2 = ±20 %) over --auto-exposure-period frames, independently per camera;
    /// the factors are written to exposures.json.
    #[arg(long, value_parser = check::real(0.0, 0.9))]
    auto_exposure: Option<f64>,
    /// Frames of one auto-exposure swing.
    #[arg(long, default_value_t = 60.0, value_parser = check::real(1.0, 1e6))]
    auto_exposure_period: f64,
    /// Sensor noise (shot + read), seeded.
    #[arg(long)]
    noise: bool,
    /// Full-scale signal in electrons for --noise.
    #[arg(long, default_value_t = 10_000.0, value_parser = check::positive32(1e9))]
    full_well_e: f32,
    /// Read noise in electrons for --noise.
    #[arg(long, default_value_t = 12.0, value_parser = check::real32(0.0, 1e6))]
    read_noise_e: f32,
    /// Misplace every camera by a random rotation up to this angle (degrees; at most 30,
    /// beyond which it is another design rather than a misplaced camera).
    #[arg(long, default_value_t = 0.0, value_parser = check::real(0.0, 30.0))]
    perturb_rot_deg: f64,
    /// Misplace every camera by a random displacement up to this length (mm; at most 100).
    #[arg(long, default_value_t = 0.0, value_parser = check::real(0.0, 100.0))]
    perturb_mm: f64,
    /// Render a sequence of this many frames: camK/000000.png …
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=check::MAX_FRAMES as i64))]
    frames: Option<u32>,
    /// Frames per second of a sequence.
    #[arg(long, default_value_t = 30.0, value_parser = check::positive(check::MAX_FPS))]
    fps: f64,
    /// Only these cameras (comma-separated indices; default all).
    #[arg(long, value_delimiter = ',')]
    cameras: Option<Vec<usize>>,
    /// Width of the truth panorama (its height is half).
    #[arg(long, default_value_t = 2048, value_parser = clap::value_parser!(u32).range(8..=16384))]
    truth_width: u32,
    /// Skip the truth panorama.
    #[arg(long)]
    no_truth: bool,
    /// Also write each camera's linear radiance as camK.exr.
    #[arg(long)]
    exr: bool,
    /// builtin:checkerboard: the camera whose intrinsics render the board.
    #[arg(long, default_value_t = 1, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..64))]
    camera: usize,
    /// builtin:checkerboard: inner corners, COLSxROWS.
    #[arg(long, default_value = "9x6")]
    board: String,
    /// builtin:checkerboard: square size (mm).
    #[arg(long, default_value_t = 25.0, value_parser = check::positive(1e4))]
    square_mm: f64,
    /// builtin:checkerboard: number of views (random poses).
    #[arg(long, default_value_t = 12, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1000))]
    views: usize,
    /// builtin:checkerboard: given poses instead of random ones, a JSON file with
    /// `{"views": [{"cam_from_board": {"rotation": [[…]…], "translation_mm": […]}}…]}`
    /// (the layout of `board-truth.json`).
    #[arg(long)]
    poses: Option<PathBuf>,
    /// Print a JSON summary.
    #[arg(long)]
    json: bool,
}

/// Parses `--response`.
pub fn parse_response(s: &str) -> Result<Response> {
    s.parse()
        .map_err(|e| anyhow::anyhow!("--response {s}: {e}"))
}

pub fn run(a: SimulateArgs) -> Result<()> {
    // Everything is checked before any rendering starts.
    let response = a.response.as_deref().map(parse_response).transpose()?;
    if a.auto_exposure.is_some() && a.frames.is_none() {
        bail!("--auto-exposure needs a sequence (--frames N)");
    }
    let ideal = read_rig(&a.rig)?;
    let scene = scenes::load(&a.scene)?;
    let cameras: Vec<usize> = match &a.cameras {
        Some(list) => {
            for &k in list {
                if k >= ideal.cameras.len() {
                    bail!(
                        "--cameras: camera {k} does not exist (the rig has cam0…cam{})",
                        ideal.cameras.len() - 1
                    );
                }
            }
            list.clone()
        }
        None => (0..ideal.cameras.len()).collect(),
    };
    let rig = if a.perturb_rot_deg > 0.0 || a.perturb_mm > 0.0 {
        perturb(
            &ideal,
            &Perturbation {
                rot_deg: a.perturb_rot_deg,
                mm: a.perturb_mm,
                seed: a.seed,
            },
        )
    } else {
        ideal.clone()
    };
    let mut rig = if a.photometric_jitter {
        // (--response, if given, replaces every response below.)
        jitter(
            &rig,
            &Jitter {
                seed: a.seed,
                ..Jitter::default()
            },
        )
    } else {
        rig
    };
    for cam in &mut rig.cameras {
        if let Some(r) = &response {
            cam.photometric.response = r.clone();
        }
        if a.vignetting {
            cam.photometric.vignetting.cos4 = true;
        }
    }
    let settings = RenderSettings {
        samples: a.samples,
        seed: a.seed,
        thin_lens: !a.pinhole,
        exposure: a.exposure,
        vignetting: a.vignetting,
        noise: a.noise.then_some(Noise {
            full_well_e: a.full_well_e,
            read_noise_e: a.read_noise_e,
        }),
        with_prism: true,
    };
    let out = OutputDir::create(&a.out)?;
    let started = Instant::now();
    let summary = match scene {
        SceneSpec::Checkerboard => {
            let board = crate::files::parse_board(&a.board, a.square_mm, 2)?;
            if a.camera >= rig.cameras.len() {
                bail!(
                    "--camera {}: the rig has cam0…cam{}",
                    a.camera,
                    rig.cameras.len() - 1
                );
            }
            if a.views < 1 {
                bail!("--views must be at least 1");
            }
            render_checkerboards(&rig, &a, &board, &settings, &out)?
        }
        SceneSpec::World(world) => render_world(&rig, &world, &a, &cameras, &settings, &out)?,
    };
    hemicam_io::atomic::write_atomic(
        &out.path("rig-actual.toml")?,
        rig_file::rig_to_toml(&rig).as_bytes(),
    )?;
    let seconds = started.elapsed().as_secs_f64();
    let dir = out.commit()?;
    let rays = summary.0;
    if a.json {
        print_json(&json!({
            "out": dir,
            "scene": a.scene,
            "cameras": cameras,
            "samples": a.samples,
            "camera_rays": rays,
            "seconds": seconds,
            "camera_rays_per_s": rays as f64 / seconds,
            "perturbed": a.perturb_rot_deg > 0.0 || a.perturb_mm > 0.0,
            "files": summary.1,
        }))?;
    } else {
        eprintln!(
            "wrote {} ({} files, {:.1} M camera rays in {:.1} s, {:.1} M rays/s)",
            dir.display(),
            summary.1.len(),
            rays as f64 * 1e-6,
            seconds,
            rays as f64 * 1e-6 / seconds
        );
    }
    Ok(())
}

type Summary = (u64, Vec<String>);

fn render_world(
    rig: &Rig,
    world: &World,
    a: &SimulateArgs,
    cameras: &[usize],
    settings: &RenderSettings,
    out: &OutputDir,
) -> Result<Summary> {
    let frames = a.frames.unwrap_or(1);
    let sequence = a.frames.is_some();
    let rows: u64 = cameras
        .iter()
        .map(|&k| rig.cameras[k].intrinsics.height as u64)
        .sum();
    let progress = Progress::new(
        rows * frames as u64,
        if sequence {
            "rendering frames"
        } else {
            "rendering"
        },
    );
    let mut files = Vec::new();
    let mut rays = 0u64;
    let mut first_frame = Vec::new();
    let auto_exposure = a.auto_exposure.map(|amplitude| AutoExposure {
        amplitude,
        period_frames: a.auto_exposure_period,
        seed: a.seed,
    });
    let mut exposures = Vec::new();
    for frame in 0..frames {
        let frame_rig = match &auto_exposure {
            Some(ae) => {
                exposures.push(
                    (0..rig.cameras.len())
                        .map(|k| ae.factor(k, frame as u64))
                        .collect::<Vec<f64>>(),
                );
                ae.at_frame(rig, frame as u64)
            }
            None => rig.clone(),
        };
        let rig = &frame_rig;
        let t = frame as f64 / a.fps;
        let world_t = match world {
            // Orbiting objects stand where their orbit puts them at t (0 for one frame).
            World::Scene(s) => World::Scene(s.at_time(t)),
            other => other.clone(),
        };
        let frame_settings = RenderSettings {
            seed: settings.seed.wrapping_add(frame as u64 * 0x1000_0000),
            ..settings.clone()
        };
        // Render every camera (each in parallel over its rows), then encode and write
        // the frame's files in parallel: the encoders are single-threaded.
        let images: Vec<_> = cameras
            .iter()
            .map(|&k| {
                render_camera_with_progress(rig, k, &world_t, &frame_settings, &|n| {
                    progress.inc(n as u64)
                })
            })
            .collect();
        rays += images
            .iter()
            .map(|img| img.image.width as u64 * img.image.height as u64 * settings.samples as u64)
            .sum::<u64>();
        let truth = match (&world_t, a.no_truth) {
            (World::Scene(s), false) => Some(truth_panorama(s, a.truth_width, 2)),
            _ => None,
        };
        let write_camera = |(&k, img): (&usize, &CameraImage)| -> Result<_> {
            let cam = &rig.cameras[k];
            let mut written = Vec::new();
            let stem = if sequence {
                format!("{}/{frame:06}", cam.name)
            } else {
                cam.name.clone()
            };
            let png = format!("{stem}.png");
            let recorded = encode_camera(cam, &img.image);
            hemicam_io::images::write_png_rgb8(&out.path(&png)?, &recorded)?;
            written.push(png);
            if a.exr {
                let exr = format!("{stem}.exr");
                hemicam_io::images::write_exr(&out.path(&exr)?, &img.image)?;
                written.push(exr);
            }
            if frame != 0 {
                return Ok((written, None));
            }
            let alpha = format!("alpha/{}.exr", cam.name);
            hemicam_io::images::write_exr_gray(&out.path(&alpha)?, &img.alpha)?;
            written.push(alpha);
            // A preview to look at: α = 1 white, 0 black (linear, not sRGB).
            let preview = format!("alpha/{}.png", cam.name);
            let grey = img.alpha.map(|a| {
                let v = (a.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                [v; 3]
            });
            hemicam_io::images::write_png_rgb8(&out.path(&preview)?, &grey)?;
            written.push(preview);
            // The sheet shows what the cameras recorded (their responses included).
            let lin = hemicam_core::image::linear_from_srgb8_table();
            Ok((written, Some(recorded.map(|c| c.map(|v| lin[v as usize])))))
        };
        let write_truth = |truth: &Image<Rgb>| -> Result<String> {
            let name = if sequence {
                format!("truth/{frame:06}.exr")
            } else {
                "truth.exr".to_string()
            };
            hemicam_io::images::write_exr(&out.path(&name)?, truth)?;
            Ok(name)
        };
        let (written, truth_name) = rayon::join(
            || {
                cameras
                    .par_iter()
                    .zip(&images)
                    .map(write_camera)
                    .collect::<Result<Vec<_>>>()
            },
            || truth.as_ref().map(write_truth).transpose(),
        );
        for (names, sheet) in written? {
            files.extend(names);
            first_frame.extend(sheet);
        }
        files.extend(truth_name?);
    }
    progress.finish();
    if !exposures.is_empty() {
        // The truth of auto-exposure: per frame, each camera's factor on the exposure
        // recorded in rig-actual.toml.
        let body = serde_json::to_vec_pretty(&json!({
            "cameras": rig.cameras.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
            "amplitude": a.auto_exposure,
            "period_frames": a.auto_exposure_period,
            "factors": exposures,
        }))?;
        hemicam_io::atomic::write_atomic(&out.path("exposures.json")?, &body)?;
        files.push("exposures.json".into());
    }
    // All views at half size on one sheet, four per row (cam0 top left), as in the
    // reference figure.
    if first_frame.len() > 1 {
        let refs: Vec<&_> = first_frame.iter().collect();
        let sheet = hemicam_io::images::contact_sheet(&refs, 4, 2);
        hemicam_io::images::write_png(&out.path("sheet.png")?, &sheet)?;
        files.push("sheet.png".into());
    }
    Ok((rays, files))
}

fn render_checkerboards(
    rig: &Rig,
    a: &SimulateArgs,
    board: &Board,
    settings: &RenderSettings,
    out: &OutputDir,
) -> Result<Summary> {
    let cam = &rig.cameras[a.camera];
    let k = cam.intrinsics;
    let poses = match &a.poses {
        Some(path) => hemicam_io::board_poses::read(path)?,
        None => board.random_poses(&k, a.views, a.seed),
    };
    if a.poses.is_none() && poses.len() < a.views {
        bail!(
            "only {} of {} checkerboard poses keep the whole {}x{} board inside {}'s image: use a smaller board or fewer views",
            poses.len(),
            a.views,
            board.cols,
            board.rows,
            cam.name
        );
    }
    let progress = Progress::new(poses.len() as u64, "rendering checkerboards");
    let mut files = Vec::new();
    let mut views = Vec::new();
    for (i, pose) in poses.iter().enumerate() {
        let scene = board.scene(pose);
        let s = RenderSettings {
            seed: settings.seed.wrapping_add(i as u64),
            ..settings.clone()
        };
        let img = render_bare(&k, hemicam_core::Pose::identity(), &scene, &s);
        let name = format!("board_{i:02}.png");
        hemicam_io::images::write_png(&out.path(&name)?, &img)?;
        let corners: Vec<[f64; 2]> = board
            .object_points()
            .iter()
            .filter_map(|p| k.project(&pose.transform_point(p).coords))
            .map(|px| [px.x, px.y])
            .collect();
        let m = pose.rotation.matrix();
        views.push(json!({
            "image": name,
            "cam_from_board": {
                "rotation": [[m[(0,0)], m[(0,1)], m[(0,2)]], [m[(1,0)], m[(1,1)], m[(1,2)]], [m[(2,0)], m[(2,1)], m[(2,2)]]],
                "translation_mm": [pose.translation.x, pose.translation.y, pose.translation.z],
            },
            "corners_px": corners,
        }));
        files.push(name);
        progress.inc(1);
    }
    progress.finish();
    let truth = json!({
        "camera": cam.name,
        "board": {"cols": board.cols, "rows": board.rows, "square_mm": board.square_mm},
        "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "dist": k.dist.to_array()},
        "views": views,
    });
    let body = serde_json::to_vec_pretty(&truth)?;
    hemicam_io::atomic::write_atomic(&out.path("board-truth.json")?, &body)?;
    files.push("board-truth.json".into());
    let rays = poses.len() as u64 * k.width as u64 * k.height as u64 * settings.samples as u64;
    Ok((rays, files))
}
