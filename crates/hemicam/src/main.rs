//! `hemicam`: the command-line tool of the HEM hemispherical camera.

mod check;
mod cmd_bench;
mod cmd_calibrate;
mod cmd_demo;
mod cmd_design;
mod cmd_rig;
mod cmd_serve;
mod cmd_simulate;
mod cmd_stitch;
mod files;
mod progress;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Software for the HEM hemispherical imaging camera (Gao, Hua & Ahuja, CVIU 2010):
/// seven cameras and a mirror prism sharing one viewpoint, 360° × 140°.
#[derive(Parser)]
#[command(name = "hemicam", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The whole system end to end on a built-in scene, with a report (start here).
    Demo(Box<cmd_demo::DemoArgs>),
    /// Optimal and general designs of an N-face camera (paper §2), and their plots.
    Design(cmd_design::DesignArgs),
    /// Build, inspect and export rigs (the prism and its cameras).
    Rig(Box<cmd_rig::RigArgs>),
    /// Ray-trace what every camera of a rig records, with the ground truth beside it.
    Simulate(Box<cmd_simulate::SimulateArgs>),
    /// Stitch seven frames, or seven streams, into panoramas (equirect, fisheye, pyramid …).
    Stitch(Box<cmd_stitch::StitchArgs>),
    /// Serve the live panorama and a WebGL viewer (default: the simulated lobby).
    Serve(Box<cmd_serve::ServeArgs>),
    /// Calibrate cameras: intrinsics from checkerboards.
    Calibrate(cmd_calibrate::CalibrateArgs),
    /// Benchmarks at the real sizes (7 × 640 × 480).
    Bench(cmd_bench::BenchArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return clap_error(e),
    };
    let result = match cli.command {
        Command::Demo(args) => cmd_demo::run(*args),
        Command::Design(args) => cmd_design::run(args),
        Command::Rig(args) => cmd_rig::run(*args),
        Command::Simulate(args) => cmd_simulate::run(*args),
        Command::Calibrate(args) => cmd_calibrate::run(args),
        Command::Stitch(args) => cmd_stitch::run(*args),
        Command::Bench(args) => cmd_bench::run(args),
        Command::Serve(args) => cmd_serve::run(*args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            eprintln!("hemicam: error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The chain of causes on one line, outermost first. A cause whose text its parent
/// already ends with (errors that print their source, like `IoError::File`) is not
/// repeated.
fn one_line(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if parts.last().is_some_and(|prev| prev.ends_with(&text)) {
            continue;
        }
        parts.push(text);
    }
    parts.join(": ").replace('\n', " ")
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Help and version go to stdout as clap formats them; argument errors become one line.
fn clap_error(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            let _ = e.print();
            ExitCode::SUCCESS
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = e.print();
            ExitCode::from(2)
        }
        _ => {
            // clap's first paragraph, on one line: the message and, for missing
            // arguments, the indented list of them.
            let text = e.to_string();
            let first: Vec<&str> = text
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect();
            let first = match first.join(" ") {
                s if s.is_empty() => "invalid arguments".to_string(),
                s => s.trim_start_matches("error: ").to_string(),
            };
            eprintln!("hemicam: error: {first} (see --help)");
            ExitCode::from(2)
        }
    }
}
