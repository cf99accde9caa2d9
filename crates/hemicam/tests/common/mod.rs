//! Helpers shared by the CLI integration tests: run the binary in a folder, and check
//! how it succeeded or failed.
#![allow(dead_code)] // each test file uses its own subset

use std::path::Path;
use std::process::{Command, Output};

/// Runs `hemicam ARGS` in `dir`.
pub fn hemicam(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hemicam"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("hemicam runs")
}

/// Asserts success; returns stdout.
pub fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "hemicam failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Asserts failure with exactly one line on stderr that contains every `needles`.
pub fn fails(out: &Output, needles: &[&str]) {
    assert!(!out.status.success(), "expected failure, got success");
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "error is not one line: {err:?}");
    for n in needles {
        assert!(err.contains(n), "error {err:?} does not mention {n:?}");
    }
}
