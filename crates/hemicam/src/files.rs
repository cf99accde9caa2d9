//! Reading and writing the files the CLI deals with, with errors that name them.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use hemicam_core::{rig_file, Rig};

/// Reads and validates a rig file; errors name the file and the field.
pub fn read_rig(path: &Path) -> Result<Rig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    rig_file::rig_from_toml(&text).with_context(|| format!("{}", path.display()))
}

/// The frames `DIR/camK.png` of every camera of `rig`, as RGB8 bytes, each checked
/// against its camera's sensor before any is used.
pub fn read_frames(rig: &Rig, dir: &Path) -> Result<Vec<Vec<u8>>> {
    rig.cameras
        .iter()
        .map(|cam| {
            let path = dir.join(format!("{}.png", cam.name));
            let k = cam.intrinsics;
            let mut frame = Vec::new();
            hemicam_live::read_frame_into(
                &path,
                &format!("frame of {}", cam.name),
                (k.width, k.height),
                &mut frame,
            )?;
            Ok(frame)
        })
        .collect()
}

/// Creates an output folder (and its parents), naming it on error.
pub fn ensure_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the folder", dir.display()))
}

/// Prints a JSON value to stdout, pretty.
pub fn print_json(value: &serde_json::Value) -> Result<()> {
    let mut out = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, value)?;
    writeln!(out)?;
    Ok(())
}

/// The most inner corners a board may have along a side (real boards have tens; the
/// simulator's board scene and the detector's buffers grow with the square of it).
pub const MAX_BOARD_CORNERS: u32 = 100;

/// Parses `--board COLSxROWS` and `--square-mm` (checked by its flag) into a board of at least
/// `min × min` and at most [`MAX_BOARD_CORNERS`] inner corners a side.
pub fn parse_board(s: &str, square_mm: f64, min: u32) -> Result<hemicam_core::board::Board> {
    let (c, r) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--board {s}: expected COLSxROWS, e.g. 9x6"))?;
    let cols: u32 = c
        .parse()
        .with_context(|| format!("--board {s}: {c:?} is not a number"))?;
    let rows: u32 = r
        .parse()
        .with_context(|| format!("--board {s}: {r:?} is not a number"))?;
    if cols < min || rows < min {
        anyhow::bail!("--board {s}: needs at least {min} × {min} inner corners");
    }
    if cols > MAX_BOARD_CORNERS || rows > MAX_BOARD_CORNERS {
        anyhow::bail!(
            "--board {s}: at most {MAX_BOARD_CORNERS} × {MAX_BOARD_CORNERS} inner corners"
        );
    }
    Ok(hemicam_core::board::Board {
        cols,
        rows,
        square_mm,
    })
}
