//! The one validation layer for numbers given on the command line.
//!
//! Every floating-point flag is parsed by one of these clap value parsers, so a
//! non-finite or out-of-range value is refused before a command starts, with the flag
//! named (`invalid value 'nan' for '--yaw <YAW>': …`; the bad-input matrix in
//! `tests/cli_bad_input.rs` holds the cases). Counts and sizes use clap's own
//! `value_parser!(u32).range(…)` with the limits below. What a file gives is checked by the
//! file's reader (`hemicam_core::rig_file`, `hemicam_sim::scene`), field by field.

/// Parses a finite number that `ok` accepts; `range` describes those for the error.
fn number(s: &str, ok: impl Fn(f64) -> bool, range: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if !v.is_finite() {
        Err(format!("{s} is not a finite number"))
    } else if !ok(v) {
        Err(format!("{v} is not in {range}"))
    } else {
        Ok(v)
    }
}

/// A value parser: a finite number in `lo..=hi`.
pub fn real(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s| number(s, |v| (lo..=hi).contains(&v), &format!("{lo} … {hi}"))
}

/// A value parser: a finite number above 0 and at most `hi`.
pub fn positive(hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s| number(s, |v| v > 0.0 && v <= hi, &format!("(0, {hi}]"))
}

/// [`real`] for an `f32` flag.
pub fn real32(lo: f32, hi: f32) -> impl Fn(&str) -> Result<f32, String> + Clone + Send + Sync {
    let parse = real(lo.into(), hi.into());
    move |s| parse(s).map(|v| v as f32)
}

/// [`positive`] for an `f32` flag.
pub fn positive32(hi: f32) -> impl Fn(&str) -> Result<f32, String> + Clone + Send + Sync {
    let parse = positive(hi.into());
    move |s| parse(s).map(|v| v as f32)
}

/// The most threads a command starts (the kernel would refuse long before a user noticed).
pub const MAX_THREADS: u64 = 1024;
/// The most frames a sequence or a benchmark may ask for.
pub const MAX_FRAMES: u64 = 1_000_000;
/// The most samples per pixel.
pub const MAX_SAMPLES: u64 = 65_536;
/// The widest image a flag may ask for (each command's pixel budget applies too).
pub const MAX_WIDTH: u64 = 65_536;
/// The highest frame rate.
pub const MAX_FPS: f64 = 1000.0;
/// The longest benchmark phase (s).
pub const MAX_SECONDS: f64 = 3600.0;

/// The memory available to a new allocation now (Linux `MemAvailable`), if the system
/// says; a size estimate over it is refused before any work.
pub fn available_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
}

/// A bit rate: a number of bits per second, with an optional `k` or `M` (`4M`, `800k`).
pub fn bitrate(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let (num, scale) = match t.chars().last() {
        Some('k' | 'K') => (&t[..t.len() - 1], 1e3),
        Some('m' | 'M') => (&t[..t.len() - 1], 1e6),
        _ => (t, 1.0),
    };
    let v: f64 = num
        .parse()
        .map_err(|_| format!("{s}: give bits per second, as 4M or 800k"))?;
    let bits = v * scale;
    if !(10e3..=1e9).contains(&bits) {
        return Err(format!("{s}: give between 10k and 1000M bits per second"));
    }
    Ok(bits.round() as u64)
}
