//! `hemicam bench`: throughput at the real sizes.

use crate::check;
use anyhow::{bail, Result};
use clap::{Args, Subcommand};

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
        #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=check::MAX_SAMPLES as i64))]
        samples: u32,
        /// Repetitions (the best is reported).
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1000))]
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
        #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=check::MAX_THREADS))]
        threads: Option<usize>,
        /// Frames to time.
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=check::MAX_FRAMES as i64))]
        frames: u32,
        /// The remap's inner loop (default: the fastest this CPU has); all give the same
        /// bytes.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(
            hemicam_stitch::Kernel::ALL.map(|k| k.name())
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
        #[arg(long, default_value_t = 10.0, value_parser = check::positive(check::MAX_SECONDS))]
        seconds: f64,
        /// Its frame rate.
        #[arg(long, default_value_t = 30.0, value_parser = check::positive(check::MAX_FPS))]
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
        /// MJPEG clients in the loaded phase (all from loopback, so within the server's
        /// per-address cap).
        #[arg(long, default_value_t = 50, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=hemicam_live::server::MAX_PER_ADDRESS as u64 - 8))]
        clients: usize,
        /// Length of each phase (s).
        #[arg(long, default_value_t = 10.0, value_parser = check::positive(check::MAX_SECONDS))]
        seconds: f64,
        /// Width of the stream.
        #[arg(long, default_value_t = 2048, value_parser = clap::value_parser!(u32).range(0..=check::MAX_WIDTH as i64))]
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
            use hemicam_stitch::Kernel;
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
            use hemicam_live::stitcher::Mixing;
            let mode = match mixing.as_str() {
                "on" | "paper" => Mixing::Paper,
                "unmix" => Mixing::Unmix,
                _ => Mixing::Off,
            };
            let m = pool.install(|| {
                hemicam_live::load::stitch(mode, photometric == "on", frames.max(1), kernel, export)
            })?;
            print_measured(&m, json)
        }
        BenchWhat::Simulate {
            samples,
            repeat,
            json,
        } => {
            let m = hemicam_live::load::simulate(samples, repeat)?;
            print_measured(&m, json)
        }
    }
}
