//! `hemicam stitch`: seven frames in, one panorama out.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use hemicam_stitch::{Projection, RemapTable, ViewAngles};

use crate::files::read_rig;

#[derive(Clone, Copy, ValueEnum)]
enum ProjectionKind {
    /// 360° × the rig's vertical FOV, row 0 the zenith.
    Equirect,
    /// A pinhole view (--yaw, --pitch, --roll, --fov-deg).
    Perspective,
    /// An equidistant fisheye whose height spans --fov-deg (the paper's Fig. 14 frontal
    /// view at 140°).
    Fisheye,
    /// The virtual truncated pyramid of paper §4 as a texture atlas, at native
    /// resolution: one tile per camera, unmirrored.
    Pyramid,
    /// A cube map as a 3 × 2 strip (+X −X +Y / −Y +Z −Z in glTF's Y-up frame).
    Cubemap,
    /// Central cylindrical, from the side cells' lowest elevation to --fov-deg's top
    /// (default 70°).
    Cylindrical,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub struct StitchArgs {
    /// The (calibrated) rig.
    #[arg(long)]
    rig: PathBuf,
    /// Folder with cam0.png … camN.png.
    #[arg(long)]
    frames: PathBuf,
    /// Output projection.
    #[arg(long, value_enum, default_value = "equirect")]
    projection: ProjectionKind,
    /// Output width (default: native, from the side cameras' angular resolution).
    #[arg(long)]
    width: Option<u32>,
    /// View azimuth (degrees).
    #[arg(long, default_value_t = 0.0)]
    yaw: f64,
    /// View elevation (degrees; 90 looks straight up the axis, the default).
    #[arg(long, default_value_t = 90.0)]
    pitch: f64,
    /// Roll about the view direction (degrees).
    #[arg(long, default_value_t = 0.0)]
    roll: f64,
    /// Field of view: horizontal for perspective (default 90), top to bottom for
    /// fisheye (default: the rig's overall vertical FOV, 140° for the prototype).
    #[arg(long)]
    fov_deg: Option<f64>,
    /// Equirectangular: the whole sphere (2:1, as 360° viewers expect), the part no
    /// camera sees transparent in a PNG (black in a JPEG).
    #[arg(long)]
    full_sphere: bool,
    /// Mixing compensation (paper §5, eq. 15): needs a rig with α maps (`calibrate rig`).
    #[arg(long, value_enum, default_value = "off")]
    mixing: Mixing,
    /// Window side for the compensation (odd).
    #[arg(long, default_value_t = 3)]
    window: u32,
    /// Output image: .png, .jpg (equirectangular JPEGs carry GPano XMP for 360°
    /// viewers) or .exr (linear).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mixing {
    Off,
    On,
}

/// Refuse outputs whose buffers would not fit in a sane amount of memory.
const MAX_OUTPUT_PIXELS: u64 = 100_000_000;

pub fn run(a: StitchArgs) -> Result<()> {
    let rig = read_rig(&a.rig)?;
    let (fs, _) = rig.native_focal_lengths();
    let native = Projection::native_equirect_width(&rig);
    let view = ViewAngles {
        yaw: a.yaw.to_radians(),
        pitch: a.pitch.to_radians(),
        roll: a.roll.to_radians(),
    };
    let projection = match a.projection {
        ProjectionKind::Equirect => {
            let width = a.width.unwrap_or(native);
            if a.full_sphere {
                Projection::equirect(width, -std::f64::consts::FRAC_PI_2)
            } else {
                Projection::rig_equirect(&rig, width)
            }
        }
        ProjectionKind::Perspective => {
            let fov = a.fov_deg.unwrap_or(90.0);
            if !(fov > 0.0 && fov < 179.0) {
                bail!("--fov-deg {fov}: a perspective view needs 0 < FOV < 179°; use --projection fisheye for wider views");
            }
            // Native: the side cameras' pixels per radian at the view's centre.
            let width = a
                .width
                .unwrap_or_else(|| (2.0 * fs * (0.5 * fov.to_radians()).tan()).round() as u32);
            Projection::Perspective {
                width,
                height: (width as f64 * 0.75).round() as u32,
                hfov: fov.to_radians(),
                view,
            }
        }
        ProjectionKind::Pyramid => Projection::pyramid(&rig),
        ProjectionKind::Cubemap => {
            // Native: a face spans 90°, at the side cameras' pixels per radian.
            Projection::Cubemap {
                size: a
                    .width
                    .map(|w| w / 3)
                    .unwrap_or_else(|| (2.0 * fs).round() as u32),
            }
        }
        ProjectionKind::Cylindrical => {
            let min_el = rig.design.min_elevation_deg().to_radians();
            let max_el = a.fov_deg.unwrap_or(70.0).to_radians();
            if !(max_el > min_el && max_el < 89f64.to_radians()) {
                bail!("--fov-deg {}: the cylinder's top elevation must lie between the cells' lowest elevation and 89°", max_el.to_degrees());
            }
            let width = a.width.unwrap_or(native);
            let f = width as f64 / std::f64::consts::TAU;
            let height = (f * (max_el.tan() - min_el.tan())).round().max(1.0) as u32;
            Projection::Cylindrical {
                width,
                height,
                max_elevation: max_el,
                min_elevation: min_el,
            }
        }
        ProjectionKind::Fisheye => {
            let fov = a.fov_deg.unwrap_or(rig.design.total_vfov_deg());
            if !(fov > 0.0 && fov <= 360.0) {
                bail!("--fov-deg {fov}: must be in 0…360°");
            }
            let size = a
                .width
                .unwrap_or_else(|| (fs * fov.to_radians()).round() as u32);
            Projection::Fisheye {
                width: size,
                height: size,
                vfov: fov.to_radians(),
                view,
            }
        }
    };
    if a.full_sphere && !matches!(a.projection, ProjectionKind::Equirect) {
        bail!("--full-sphere applies to --projection equirect only");
    }
    let (w, h) = projection.size();
    if w == 0 || h == 0 {
        bail!("--width must be at least 1");
    }
    let pixels = w as u64 * h as u64;
    if pixels > MAX_OUTPUT_PIXELS {
        bail!(
            "an output of {w}×{h} would need about {:.1} GB for the table and image; the limit is {} Mpixel",
            pixels as f64 * 15.0 / 1e9,
            MAX_OUTPUT_PIXELS / 1_000_000
        );
    }
    let ext = a
        .out
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let glb = ext == "glb";
    if glb && !matches!(projection, Projection::Pyramid { .. }) {
        bail!(
            "{}: a .glb output is the textured pyramid: use --projection pyramid",
            a.out.display()
        );
    }
    if !glb && !["png", "jpg", "jpeg", "exr"].contains(&ext.as_str()) {
        bail!(
            "{}: unsupported output format (use .png, .jpg, .exr, or .glb with --projection pyramid)",
            a.out.display()
        );
    }
    // Every frame is checked before any work.
    let mut frames = Vec::new();
    for cam in &rig.cameras {
        let path = a.frames.join(format!("{}.png", cam.name));
        let img = hemicam_io::images::read_rgb8_strict(&path)
            .with_context(|| format!("frame of {}", cam.name))?;
        let k = cam.intrinsics;
        if (img.width, img.height) != (k.width, k.height) {
            bail!(
                "{}: {} is {}×{}, the rig says {}×{}",
                path.display(),
                cam.name,
                img.width,
                img.height,
                k.width,
                k.height
            );
        }
        frames.push(img.data.iter().flatten().copied().collect::<Vec<u8>>());
    }
    let table = RemapTable::build(&rig, &projection);
    if a.mixing == Mixing::On {
        if a.window.is_multiple_of(2) || a.window > 15 {
            bail!("--window {}: must be odd and at most 15", a.window);
        }
        let settings = hemicam_stitch::mixing::MixingSettings {
            window: a.window,
            ..Default::default()
        };
        let base = a.rig.parent().unwrap_or(std::path::Path::new("."));
        let mut alphas = Vec::new();
        for cam in &rig.cameras {
            let rel = cam.alpha_map.as_ref().with_context(|| {
                format!("--mixing on: {} has no α map in {} (make one with `hemicam calibrate rig … --alpha-mirror DIR`)", cam.name, a.rig.display())
            })?;
            let alpha = hemicam_io::images::read_exr_gray(&base.join(rel))?;
            let k = cam.intrinsics;
            if (alpha.width, alpha.height) != (k.width, k.height) {
                bail!(
                    "{}: the α map of {} is {}×{}, the camera {}×{}",
                    rel,
                    cam.name,
                    alpha.width,
                    alpha.height,
                    k.width,
                    k.height
                );
            }
            alphas.push(alpha);
        }
        let used = table.source_usage();
        for ((alpha, frame), used) in alphas.iter().zip(frames.iter_mut()).zip(&used) {
            let comp = hemicam_stitch::mixing::Compensator::for_pixels(alpha, &settings, used);
            let mut scratch = Vec::with_capacity(comp.band_pixels() * 3);
            comp.apply_rgb8(frame, &mut scratch);
        }
    }
    let mut out = vec![0u8; (w * h * 3) as usize];
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    table.apply_into(&refs, [0, 0, 0], &mut out);
    let img = hemicam_core::image::Image {
        width: w,
        height: h,
        data: out.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    let gpano = match projection {
        Projection::Equirect { width, .. } => Some(hemicam_io::images::GPano {
            full_width: width,
            full_height: width / 2,
            top: 0,
        }),
        _ => None,
    };
    if let (
        true,
        Projection::Pyramid {
            tile_width,
            tile_height,
            ..
        },
    ) = (glb, &projection)
    {
        let bytes: Vec<u8> = img.data.iter().flatten().copied().collect();
        let png = hemicam_io::plot::png_from_rgb(&bytes, w, h).map_err(anyhow::Error::msg)?;
        let model =
            hemicam_io::rig_model::pyramid_glb(&rig, png, (w, h), (*tile_width, *tile_height));
        hemicam_io::atomic::write_atomic(&a.out, &model)?;
    } else if a.full_sphere && ext == "png" {
        let rgba = hemicam_core::image::Image {
            width: w,
            height: h,
            data: img
                .data
                .iter()
                .enumerate()
                .map(|(i, c)| [c[0], c[1], c[2], if table.covered(i) { 255 } else { 0 }])
                .collect(),
        };
        hemicam_io::images::write_png_rgba8(&a.out, &rgba)?;
    } else {
        hemicam_io::images::write_rgb8_by_extension(&a.out, &img, gpano)?;
    }
    eprintln!("wrote {} ({w}×{h})", a.out.display());
    Ok(())
}
