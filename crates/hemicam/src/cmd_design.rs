//! `hemicam design`: the optical design of paper §2.

use crate::check;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use hemicam_core::design::{self, Infeasible, Shape};
use serde_json::{json, Value};

use crate::files::{ensure_dir, print_json};

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, allow_negative_numbers = true)]
/// Without options: the optimal design for N = 3…9. With --tilt-deg: evaluate a
/// general (sub-optimal) design such as the prototype's.
pub struct DesignArgs {
    #[command(subcommand)]
    command: Option<DesignCommand>,
    /// Number of mirror faces (default: a table for N = 3…9).
    #[arg(long, value_parser = clap::value_parser!(u32).range(3..=64))]
    faces: Option<u32>,
    /// Sensor aspect ratio a = height / width (0.75 for a 4:3 sensor mounted landscape,
    /// 4/3 = 1.3333 rotated by 90°).
    #[arg(long, default_value_t = design::LANDSCAPE_4_3, value_parser = parse_aspect)]
    aspect: f64,
    /// Evaluate a general design at this tilt of the side cameras (degrees).
    #[arg(long, value_parser = check::real(-90.0, 90.0))]
    tilt_deg: Option<f64>,
    /// Side cameras' vertical FOV for a general design (degrees; default from eq. 1).
    #[arg(long, requires = "tilt_deg", value_parser = check::positive(180.0))]
    side_vfov_deg: Option<f64>,
    /// Centre camera's vertical FOV for a general design (degrees; default from eq. 1).
    #[arg(long, requires = "tilt_deg", value_parser = check::positive(180.0))]
    centre_vfov_deg: Option<f64>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum DesignCommand {
    /// Draw the paper's Figs. 6a, 6b, 7a and 7b as SVG and PNG.
    Plot {
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Sensor aspect ratio a = height / width.
        #[arg(long, default_value_t = design::LANDSCAPE_4_3, value_parser = parse_aspect)]
        aspect: f64,
    },
}

fn parse_aspect(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && v > 0.0 && v < 10.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not a sensor aspect ratio (0 < a < 10)"))
    }
}

fn shape_names(shapes: &[Shape]) -> String {
    shapes
        .iter()
        .map(|s| match s {
            Shape::Pyramid => "pyramid",
            Shape::Prism => "prism",
            Shape::Cone => "cone",
        })
        .collect::<Vec<_>>()
        .join(", ")
}

pub fn run(args: DesignArgs) -> Result<()> {
    if let Some(DesignCommand::Plot { out, aspect }) = args.command {
        ensure_dir(&out)?;
        for fig in hemicam_io::plot::Figure::ALL {
            let [svg, png] = hemicam_io::plot::write_figure(fig, &out, aspect)?;
            println!("{}  {}  {}", fig.caption(), svg.display(), png.display());
        }
        return Ok(());
    }
    if let Some(tilt_deg) = args.tilt_deg {
        return run_general(&args, tilt_deg);
    }
    let faces: Vec<u32> = match args.faces {
        Some(n) => vec![n],
        None => (3..=9).collect(),
    };
    if args.json {
        let designs: Vec<Value> = faces
            .iter()
            .map(|&n| hemicam_io::design_json::optimal(n, args.aspect))
            .collect();
        return print_json(&json!({ "designs": designs }));
    }
    println!(
        "Optimal HEM designs, sensor aspect a = {:.4} (paper §2)",
        args.aspect
    );
    println!(
        "{:>3}  {:>8}  {:>7}  {:>9}  {:>10}  {:>17}  shapes / why not",
        "N", "tilt θ", "R", "side φ", "overall Ω", "slope ψ (eq. 2)"
    );
    for n in faces {
        match design::optimal(n, args.aspect) {
            Ok(d) => println!(
                "{:>3}  {:>7.3}°  {:>6.2}%  {:>8.3}°  {:>9.2}°  {:>7.2}°…{:>7.2}°  {}",
                n,
                d.tilt.to_degrees(),
                100.0 * d.utilization,
                d.side_vfov.to_degrees(),
                d.total_vfov.to_degrees(),
                d.slope_min.to_degrees(),
                d.slope_max.to_degrees(),
                shape_names(&d.shapes)
            ),
            Err(why) => {
                let short = match &why {
                    Infeasible::NoNonTrivialTilt => {
                        "infeasible: only the trivial tilt 90° gives D_H = d_H".to_string()
                    }
                    Infeasible::EmptySlopeInterval { .. } => format!("infeasible: {why}"),
                };
                println!(
                    "{:>3}  {:>8}  {:>7}  {:>9}  {:>10}  {:>17}  {}",
                    n, "—", "—", "—", "—", "—", short
                )
            }
        }
    }
    Ok(())
}

fn run_general(args: &DesignArgs, tilt_deg: f64) -> Result<()> {
    let faces = args.faces.unwrap_or(6);
    // Eq. (1): θ + φ/2 = 90° − φ_c/2; an unspecified FOV follows from the others.
    let (side, centre) = match (args.side_vfov_deg, args.centre_vfov_deg) {
        (Some(s), Some(c)) => (s, c),
        (Some(s), None) => (s, 180.0 - 2.0 * tilt_deg - s),
        (None, Some(c)) => (180.0 - 2.0 * tilt_deg - c, c),
        (None, None) => (90.0 - tilt_deg, 90.0 - tilt_deg),
    };
    for (name, v) in [
        ("--tilt-deg", tilt_deg),
        ("side FOV", side),
        ("centre FOV", centre),
    ] {
        let ok = if name == "--tilt-deg" {
            v.is_finite() && v > -90.0 && v < 90.0
        } else {
            v.is_finite() && v > 0.0 && v < 180.0
        };
        if !ok {
            bail!(
                "{name} of {v}° is outside the range a design can have (tilt −90…90°, FOV 0…180°)"
            );
        }
    }
    let g = design::general(
        faces,
        args.aspect,
        tilt_deg.to_radians(),
        side.to_radians(),
        centre.to_radians(),
    );
    if args.json {
        return print_json(&json!({
            "general": hemicam_io::design_json::general(&g, faces, args.aspect, tilt_deg, side, centre)
        }));
    }
    let opt = design::optimal(faces, args.aspect).ok();
    println!(
        "General HEM design, N = {faces}, sensor aspect a = {:.4}",
        args.aspect
    );
    println!("  tilt θ                  {tilt_deg:.3}°");
    println!("  side / centre FOV       {side:.3}° / {centre:.3}°");
    println!(
        "  overall vertical FOV    {:.2}°  (360° × {:.0}°)",
        g.total_vfov.to_degrees(),
        g.total_vfov.to_degrees()
    );
    println!(
        "  sensor utilisation R    {:.2}%{}",
        100.0 * g.utilization,
        opt.map(|o| format!(
            "  (optimum {:.2}% at θ = {:.2}°)",
            100.0 * o.utilization,
            o.tilt.to_degrees()
        ))
        .unwrap_or_default()
    );
    println!(
        "  trapezoid               bottom edge {:.3} × sensor width, base angle {:.2}°",
        g.trapezoid.width_fraction(args.aspect),
        g.trapezoid.base_angle().to_degrees()
    );
    let gap = g.contiguity_gap.to_degrees();
    println!(
        "  side/centre seam        {}",
        if gap.abs() < 1e-9 {
            "contiguous (eq. 1 holds)".to_string()
        } else if gap > 0.0 {
            format!("GAP of {gap:.3}° between the cells")
        } else {
            format!("overlap of {:.3}°", -gap)
        }
    );
    println!(
        "  resolution side/centre  {:.3} (pixels per degree at the image centres)",
        g.resolution_ratio
    );
    println!(
        "  slope ψ (eq. 2)         {:.2}° … {:.2}°  {}",
        g.slope_min.to_degrees(),
        g.slope_max.to_degrees(),
        if g.shapes.is_empty() {
            "infeasible: the side cameras would occlude themselves".to_string()
        } else {
            shape_names(&g.shapes)
        }
    );
    Ok(())
}
