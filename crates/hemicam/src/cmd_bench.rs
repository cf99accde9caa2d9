//! `hemicam bench`: throughput at the real sizes.

use std::time::Instant;

use anyhow::Result;
use clap::{Args, Subcommand};
use hemicam_core::RigSpec;
use hemicam_sim::{render_camera, RenderSettings, World};
use serde_json::json;

use crate::files::print_json;

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Camera rays per second: the prototype rig in builtin:lobby, 7 × 640 × 480,
    /// thin lenses.
    Simulate {
        /// Samples per pixel.
        #[arg(long, default_value_t = 16)]
        samples: u32,
        /// Repetitions (the best is reported).
        #[arg(long, default_value_t = 3)]
        repeat: u32,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(a: BenchArgs) -> Result<()> {
    match a.what {
        BenchWhat::Simulate {
            samples,
            repeat,
            json,
        } => {
            let rig = RigSpec::prototype().build()?;
            let world = World::Scene(hemicam_sim::scene::lobby());
            let settings = RenderSettings {
                samples: samples.max(1),
                ..Default::default()
            };
            let rays: u64 = rig
                .cameras
                .iter()
                .map(|c| {
                    c.intrinsics.width as u64 * c.intrinsics.height as u64 * settings.samples as u64
                })
                .sum();
            let mut best = f64::INFINITY;
            for _ in 0..repeat.max(1) {
                let t = Instant::now();
                for k in 0..rig.cameras.len() {
                    std::hint::black_box(render_camera(&rig, k, &world, &settings));
                }
                best = best.min(t.elapsed().as_secs_f64());
            }
            let rate = rays as f64 / best;
            let threads = rayon::current_num_threads();
            if json {
                print_json(
                    &json!({"bench": "simulate", "rig": "prototype", "scene": "builtin:lobby", "cameras": rig.cameras.len(),
                    "width": 640, "height": 480, "samples": settings.samples, "camera_rays": rays, "seconds": best,
                    "camera_rays_per_s": rate, "threads": threads}),
                )
            } else {
                println!(
                    "simulate: prototype rig, builtin:lobby, 7 × 640 × 480 × {} samples = {:.1} M camera rays in {:.2} s: {:.1} M rays/s on {} threads",
                    settings.samples,
                    rays as f64 * 1e-6,
                    best,
                    rate * 1e-6,
                    threads
                );
                Ok(())
            }
        }
    }
}
