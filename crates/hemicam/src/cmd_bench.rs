//! `hemicam bench`: throughput at the real sizes.

use std::time::Instant;

use anyhow::{bail, Result};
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
    /// Frames per second of the per-frame stitch: 7 × 640 × 480 RGB8 in, the native
    /// equirectangular panorama out, mixing compensation on or off. Also writes the
    /// inputs for `bench/opencv_remap.py` with --export DIR.
    Stitch {
        /// Mixing compensation in the per-frame work: eq. 15 (`on`, `paper`), the
        /// unmixing from the rig's geometry (`unmix`), or none.
        #[arg(long, value_parser = ["on", "paper", "unmix", "off"], default_value = "on")]
        mixing: String,
        /// Photometric correction in the per-frame work: every camera with a vignetted,
        /// mismatched model (`simulate --photometric-jitter`, seed 0), as after
        /// `calibrate photometric`.
        #[arg(long, value_parser = ["on", "off"], default_value = "off")]
        photometric: String,
        /// Threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Frames to time.
        #[arg(long, default_value_t = 100)]
        frames: u32,
        /// The remap's inner loop (default: the fastest this CPU has); all give the same
        /// bytes.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(
            hemicam_stitch::remap::Kernel::ALL.map(|k| k.name())
        ))]
        kernel: Option<String>,
        /// Write the frames, the remap as float maps and the output for the OpenCV peer.
        #[arg(long)]
        export: Option<std::path::PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The video pipeline from frame folders: renders a sequence of the moving lobby
    /// (sensor noise added, as real frames have) into camK/%06d.png, then stitches it
    /// at the native equirectangular size into numbered PNGs, with the time of each
    /// stage.
    Video {
        /// Length of the sequence (s).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Its frame rate.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// No sensor noise in the input frames (they compress, and decode, better).
        #[arg(long)]
        clean: bool,
        /// Format of the numbered output frames.
        #[arg(long, value_parser = ["png", "jpg"], default_value = "png")]
        format: String,
        /// Keep the input and output folders here (default: a temporary folder).
        #[arg(long)]
        keep: Option<std::path::PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The live server under load: the simulated lobby stitched at native size and
    /// streamed at --stream-width, first alone, then with --clients MJPEG clients and
    /// one client that stops reading, on loopback.
    Serve {
        /// MJPEG clients in the loaded phase.
        #[arg(long, default_value_t = 50)]
        clients: usize,
        /// Length of each phase (s).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Width of the stream.
        #[arg(long, default_value_t = 2048)]
        stream_width: u32,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// A benchmark's figures: JSON for scripts, else its line.
fn print_measured(m: &hemicam_live::load::Measured, json: bool) -> Result<()> {
    if json {
        crate::files::print_json(&m.json)
    } else {
        println!("{}", m.line);
        Ok(())
    }
}

pub fn run(a: BenchArgs) -> Result<()> {
    match a.what {
        BenchWhat::Video {
            seconds,
            fps,
            clean,
            format,
            keep,
            json,
        } => {
            let progress = (!json).then(|| crate::progress::FrameProgress::new(None));
            let tick = |_: u64| {
                if let Some(p) = &progress {
                    p.inc();
                }
            };
            let m = hemicam_live::load::video(
                seconds,
                fps,
                !clean,
                format == "jpg",
                keep,
                Some(&tick),
            )?;
            if let Some(p) = &progress {
                p.clear();
            }
            print_measured(&m, json)
        }
        BenchWhat::Serve {
            clients,
            seconds,
            stream_width,
            json,
        } => {
            let m = hemicam_live::load::serve(clients, seconds, stream_width, &|line| {
                if !json {
                    eprintln!("{line}");
                }
            })?;
            print_measured(&m, json)
        }
        BenchWhat::Stitch {
            mixing,
            photometric,
            threads,
            frames,
            kernel,
            export,
            json,
        } => {
            use hemicam_stitch::remap::Kernel;
            let kernel = match kernel.as_deref() {
                None => Kernel::best(),
                Some(name) => {
                    let has = Kernel::available();
                    match has.iter().find(|k| k.name() == name) {
                        Some(&k) => k,
                        None => bail!(
                            "--kernel {name}: this CPU does not have it (it has {})",
                            has.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
                        ),
                    }
                }
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads.unwrap_or(0))
                .build()?;
            pool.install(|| {
                bench_stitch(
                    match mixing.as_str() {
                        "on" | "paper" => MixingBench::Paper,
                        "unmix" => MixingBench::Unmix,
                        _ => MixingBench::Off,
                    },
                    photometric == "on",
                    frames.max(1),
                    kernel,
                    export,
                    json,
                )
            })
        }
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

/// The mixing compensation `bench stitch` times.
#[derive(Clone, Copy, PartialEq, Eq)]
enum MixingBench {
    Off,
    Paper,
    Unmix,
}

impl MixingBench {
    fn name(self) -> &'static str {
        match self {
            MixingBench::Off => "off",
            MixingBench::Paper => "paper",
            MixingBench::Unmix => "unmix",
        }
    }
}

fn bench_stitch(
    mode: MixingBench,
    photometric: bool,
    frames: u32,
    kernel: hemicam_stitch::remap::Kernel,
    export: Option<std::path::PathBuf>,
    json: bool,
) -> Result<()> {
    use hemicam_stitch::mixing::{Compensator, MixingSettings, Scratch};
    use hemicam_stitch::{Projection, RemapTable};
    let rig = RigSpec::prototype().build()?;
    // Inputs: the lobby through the prototype's f/2 lenses, and the true α maps.
    let world = World::Scene(hemicam_sim::scene::lobby());
    let settings = RenderSettings {
        samples: 4,
        ..Default::default()
    };
    let renders: Vec<_> = (0..rig.cameras.len())
        .map(|k| render_camera(&rig, k, &world, &settings))
        .collect();
    let inputs: Vec<Vec<u8>> = renders
        .iter()
        .map(|r| r.image.srgb8_interleaved())
        .collect();
    let projection = Projection::rig_equirect(&rig, Projection::native_equirect_width(&rig));
    let table = RemapTable::build(&rig, &projection);
    let used = table.source_usage();
    let mixing = mode == MixingBench::Paper;
    let comps: Vec<Compensator> = if mixing {
        renders
            .iter()
            .zip(&used)
            .map(|(r, u)| Compensator::for_pixels(&r.alpha, &MixingSettings::default(), u))
            .collect()
    } else {
        Vec::new()
    };
    // The unmixing needs each camera's direct share β too: from a direct-lit frame.
    let unmixer = (mode == MixingBench::Unmix).then(|| {
        let directs: Vec<Option<hemicam_core::image::Image<f32>>> = (0..rig.cameras.len())
            .map(|k| {
                let lit = |ill| render_camera(&rig, k, &World::Calibration(ill), &settings).image;
                let m = hemicam_calib::mixing::estimate_alpha(
                    &lit(hemicam_sim::scene::Illumination::AlphaMirror { level: 1.0 }),
                    Some(&lit(hemicam_sim::scene::Illumination::AlphaDirect {
                        level: 1.0,
                    })),
                    None,
                );
                m.ok().and_then(|m| m.direct)
            })
            .collect();
        let maps: Vec<hemicam_stitch::unmix::CameraMaps> = renders
            .iter()
            .zip(&directs)
            .map(|(r, d)| hemicam_stitch::unmix::CameraMaps {
                alpha: &r.alpha,
                direct: d.as_ref(),
            })
            .collect();
        hemicam_stitch::unmix::Unmixer::new(&rig, &maps, Some(&used), &Default::default())
    });
    let mut unmix_scratch = hemicam_stitch::unmix::UnmixScratch::default();
    let (w, h) = projection.size();
    let mut out = vec![0u8; (w * h * 3) as usize];
    let mut work: Vec<Vec<u8>> = inputs.clone();
    let mut scratch: Vec<Scratch> = vec![Scratch::default(); comps.len()];
    let correction = photometric.then(|| {
        let mut c = hemicam_stitch::photometric::Correction::every_camera(
            &hemicam_sim::photometric::jitter(&rig, &hemicam_sim::photometric::Jitter::default()),
        );
        c.restrict_to(
            &table,
            if mixing {
                hemicam_stitch::mixing::MAX_WINDOW / 2
            } else {
                0
            },
        );
        c
    });
    let (mut photometric_s, mut best_photometric) = (0.0, f64::INFINITY);
    // Per frame: fresh decoded frames (a copy stands in for decoding, untimed, done
    // the way the video reader decodes: the seven in parallel, so that they arrive in
    // the caches of the threads that stitch), then compensation of the band pixels in
    // place, then the remap.
    let (mut stitch_s, mut compensation_s) = (0.0, 0.0);
    // The fastest frame's stages too: on a shared machine the mean moves with the
    // neighbours' load, the minimum much less.
    let (mut best_compensation, mut best_remap) = (f64::INFINITY, f64::INFINITY);
    let mut best_frame = f64::INFINITY;
    use rayon::prelude::*;
    for i in 0..frames + 3 {
        work.par_iter_mut()
            .zip(&inputs)
            .for_each(|(wk, inp)| wk.copy_from_slice(inp));
        let t = Instant::now();
        if let Some(c) = &correction {
            work.par_iter_mut().zip(&c.cameras).for_each(|(wk, c)| {
                if let Some(c) = c {
                    c.apply_rgb8_kernel(kernel, wk);
                }
            });
        }
        let corrected = t.elapsed().as_secs_f64();
        if mixing {
            work.par_iter_mut()
                .zip(comps.par_iter().zip(scratch.par_iter_mut()))
                .for_each(|(wk, (c, s))| c.apply_rgb8_kernel(kernel, wk, s));
        }
        if let Some(u) = &unmixer {
            u.apply_rgb8(&mut work, &mut unmix_scratch);
        }
        let compensated = t.elapsed().as_secs_f64();
        let refs: Vec<&[u8]> = work.iter().map(|f| f.as_slice()).collect();
        table.apply_into_kernel(kernel, &refs, [0, 0, 0], &mut out);
        if i >= 3 {
            let stitched = t.elapsed().as_secs_f64();
            stitch_s += stitched;
            compensation_s += compensated - corrected;
            photometric_s += corrected;
            best_photometric = best_photometric.min(corrected);
            best_compensation = best_compensation.min(compensated - corrected);
            best_remap = best_remap.min(stitched - compensated);
            best_frame = best_frame.min(stitched);
        }
    }
    let fps = frames as f64 / stitch_s;
    let per_frame_ms = |s: f64| 1e3 * s / frames as f64;
    if let Some(dir) = export {
        std::fs::create_dir_all(&dir)?;
        // The seven frames side by side as one atlas (7·640 × 480), and float maps into it.
        let (sw, sh) = (640usize, 480usize);
        let mut atlas = vec![0u8; 7 * sw * sh * 3];
        for (k, f) in inputs.iter().enumerate() {
            for y in 0..sh {
                let dst = (y * 7 * sw + k * sw) * 3;
                atlas[dst..dst + sw * 3].copy_from_slice(&f[y * sw * 3..(y + 1) * sw * 3]);
            }
        }
        let img = hemicam_core::image::Image {
            width: (7 * sw) as u32,
            height: sh as u32,
            data: atlas.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        };
        hemicam_io::images::write_png_rgb8(&dir.join("atlas.png"), &img)?;
        let mut mapx = Vec::with_capacity((w * h) as usize * 4);
        let mut mapy = Vec::with_capacity((w * h) as usize * 4);
        for t in table.taps() {
            let (x, y) = if t.camera == hemicam_stitch::remap::NO_CAMERA {
                (-10.0f32, -10.0f32)
            } else {
                let (i, j) = (t.index as usize % sw, t.index as usize / sw);
                let wt = t.weights.map(|v| v as f32 / 256.0);
                (
                    (t.camera as usize * sw + i) as f32 + wt[1] + wt[3],
                    j as f32 + wt[2] + wt[3],
                )
            };
            mapx.extend_from_slice(&x.to_le_bytes());
            mapy.extend_from_slice(&y.to_le_bytes());
        }
        hemicam_io::atomic::write_atomic(&dir.join("mapx.f32"), &mapx)?;
        hemicam_io::atomic::write_atomic(&dir.join("mapy.f32"), &mapy)?;
        hemicam_io::atomic::write_atomic(&dir.join("size.txt"), format!("{w} {h}\n").as_bytes())?;
    }
    let threads = rayon::current_num_threads();
    if json {
        return print_json(
            &json!({"projection": "equirect", "width": w, "height": h, "frames_per_s": fps, "mixing": mode.name(), "threads": threads,
                "photometric": photometric, "photometric_ms": per_frame_ms(photometric_s), "best_photometric_ms": if photometric { 1e3 * best_photometric } else { 0.0 },
                "compensation_ms": per_frame_ms(compensation_s), "remap_ms": per_frame_ms(stitch_s - compensation_s - photometric_s),
                "kernel": kernel.name(), "best_compensation_ms": 1e3 * best_compensation, "best_remap_ms": 1e3 * best_remap,
                "best_frame_ms": 1e3 * best_frame}),
        );
    }
    println!(
        "stitch: 7 × 640 × 480 RGB8 → {w}×{h} equirect, mixing {}, photometric {}: {fps:.1} frames/s on {threads} thread(s) ({:.1} % of pixels interpolated; per frame: photometric {:.2} ms, compensation {:.2} ms, remap {:.2} ms with the {} kernel; fastest frame's: {:.2} and {:.2} ms)",
        mode.name(),
        if photometric { "on" } else { "off" },
        100.0 * table.interpolated_fraction(),
        per_frame_ms(photometric_s),
        per_frame_ms(compensation_s),
        per_frame_ms(stitch_s - compensation_s - photometric_s),
        kernel.name(),
        1e3 * best_compensation,
        1e3 * best_remap,
    );
    Ok(())
}
