//! `hemicam calibrate`: intrinsics from checkerboards (and, as they land, placement
//! from mirror edges and mixing-ratio maps).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hemicam_calib::corners::find_chessboard;
use hemicam_calib::intrinsics::{calibrate, Board};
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
}

#[derive(Args)]
struct MixingArgs {
    /// The rig the camera belongs to.
    #[arg(long)]
    rig: PathBuf,
    /// Camera index (0 = centre camera).
    #[arg(long)]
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
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct IntrinsicsArgs {
    /// The photos: a glob such as 'DIR/*.jpg' (quote it), or a folder.
    #[arg(long)]
    images: String,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, default_value = "9x6")]
    board: String,
    /// Side of a square (mm).
    #[arg(long, default_value_t = 25.0)]
    square_mm: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Write the intrinsics to this file (TOML).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The files a glob names (`*` and `?` in the last component only), sorted.
pub fn expand_glob(pattern: &str) -> Result<Vec<PathBuf>> {
    let p = Path::new(pattern);
    if p.is_dir() {
        let mut v: Vec<PathBuf> = std::fs::read_dir(p)
            .with_context(|| format!("{pattern}: cannot read the folder"))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect();
        v.sort();
        return Ok(v);
    }
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if !name.contains(['*', '?']) {
        return Ok(vec![p.to_path_buf()]);
    }
    let dir = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("{}: cannot read the folder", dir.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| wildcard(&name, &e.file_name().to_string_lossy()))
        .map(|e| e.path())
        .collect();
    v.sort();
    Ok(v)
}

fn wildcard(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    fn go(p: &[char], n: &[char]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some('*'), _) => go(&p[1..], n) || (!n.is_empty() && go(p, &n[1..])),
            (Some('?'), Some(_)) => go(&p[1..], &n[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &n[1..]),
            _ => false,
        }
    }
    go(&p, &n)
}

fn parse_board(s: &str, square_mm: f64) -> Result<Board> {
    let (c, r) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--board {s}: expected COLSxROWS, e.g. 9x6"))?;
    let cols: u32 = c
        .parse()
        .with_context(|| format!("--board {s}: {c:?} is not a number"))?;
    let rows: u32 = r
        .parse()
        .with_context(|| format!("--board {s}: {r:?} is not a number"))?;
    if cols < 3 || rows < 3 {
        bail!("--board {s}: needs at least 3 × 3 inner corners");
    }
    if !(square_mm.is_finite() && square_mm > 0.0) {
        bail!("--square-mm must be positive, got {square_mm}");
    }
    Ok(Board {
        cols,
        rows,
        square_mm,
    })
}

pub fn run(a: CalibrateArgs) -> Result<()> {
    match a.what {
        CalibrateWhat::Intrinsics(args) => intrinsics(args),
        CalibrateWhat::Mixing(args) => mixing(args),
    }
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
    let load = |p: &Path| -> Result<hemicam_core::image::Image<[f32; 3]>> {
        let img = hemicam_io::images::read_linear(p)?;
        if (img.width, img.height) != (k.width, k.height) {
            bail!(
                "{}: is {}×{}, but {} is {}×{}",
                p.display(),
                img.width,
                img.height,
                cam.name,
                k.width,
                k.height
            );
        }
        Ok(img)
    };
    let lit = load(&a.mirror_lit)?;
    let direct = a.direct_lit.as_deref().map(load).transpose()?;
    let dark = a.dark.as_deref().map(load).transpose()?;
    let map = hemicam_calib::mixing::estimate_alpha(&lit, direct.as_ref(), dark.as_ref())
        .with_context(|| cam.name.clone())?;
    hemicam_io::images::write_exr_gray(&a.out, &map.alpha)?;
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

fn intrinsics(a: IntrinsicsArgs) -> Result<()> {
    let board = parse_board(&a.board, a.square_mm)?;
    let paths = expand_glob(&a.images)?;
    if paths.is_empty() {
        bail!("--images {}: no file matches", a.images);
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
    if let Some(out) = &a.out {
        let text = format!(
            "# hemicam intrinsics, {} views, RMS {:.4} px\nformat = \"hemicam-intrinsics/1\"\nwidth = {}\nheight = {}\nfx = {}\nfy = {}\ncx = {}\ncy = {}\ndist = [{}]\nrms_px = {}\nviews_used = {}\n",
            cal.views_used.len(),
            cal.rms_px,
            k.width,
            k.height,
            k.fx,
            k.fy,
            k.cx,
            k.cy,
            k.dist.to_array().map(|v| v.to_string()).join(", "),
            cal.rms_px,
            cal.views_used.len()
        );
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
