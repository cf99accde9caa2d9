//! `hemicam demo`: the whole HEM system on a built-in scene, in one command (the work
//! is `hemicam_demo::run`).

use crate::check;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::files::print_json;

#[derive(Args)]
pub struct DemoArgs {
    /// Output folder (replaced as a whole when the demo completes).
    #[arg(long, default_value = "hemicam-demo")]
    out: PathBuf,
    /// The scene seen through the rig: builtin:lobby, an environment map (EXR, HDR,
    /// PNG) or a scene file (TOML).
    #[arg(long, default_value = "builtin:lobby")]
    scene: String,
    /// Fewer samples, frames and pixels: the whole pipeline in about 40 s (the full run
    /// takes about 80 s).
    #[arg(long)]
    quick: bool,
    /// Seed of the misplacement (and of every render).
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Largest misplacement rotation of a camera (degrees, 0…3).
    #[arg(long, default_value_t = 1.0, value_parser = check::real(0.0, 3.0))]
    perturb_deg: f64,
    /// Largest misplacement displacement of a camera (mm, 0…3).
    #[arg(long, default_value_t = 1.0, value_parser = check::real(0.0, 3.0))]
    perturb_mm: f64,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: DemoArgs) -> Result<()> {
    let options = hemicam_demo::DemoOptions {
        out: a.out,
        scene: a.scene,
        quick: a.quick,
        seed: a.seed,
        perturb_deg: a.perturb_deg,
        perturb_mm: a.perturb_mm,
    };
    let demo = hemicam_demo::run(&options, &crate::progress::Bars)?;
    if a.json {
        return print_json(&demo.summary);
    }
    print!("{}", demo.text);
    Ok(())
}
