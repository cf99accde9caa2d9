//! What killed runs leave behind, and its removal.
//!
//! Every temporary name hemicam writes under carries the writer's process id: staging
//! folders `.NAME.partial-PID` and `.NAME.old-PID` ([`crate::outdir`]), temporary files
//! `.NAME.PID.tmp` ([`crate::atomic`]) and a video being encoded
//! `.NAME.partial-PID.EXT`. A run killed with SIGKILL cannot remove its own, so before a
//! run writes to a name it removes the temporaries of that name whose process is no longer
//! alive. A process that is alive (or that this user may not signal) is left alone; a
//! dead run's id reused by a new process only delays the clean-up.

use std::path::Path;

/// Whether process `pid` exists.
pub fn alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    #[cfg(unix)]
    {
        let Some(pid) = i32::try_from(pid)
            .ok()
            .and_then(rustix::process::Pid::from_raw)
        else {
            return false;
        };
        match rustix::process::test_kill_process(pid) {
            Ok(()) => true,
            Err(e) => e != rustix::io::Errno::SRCH,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

/// The process id in `name` if it is `{prefix}PID{suffix}`.
fn pid_in(name: &str, prefix: &str, suffix: &str) -> Option<u32> {
    name.strip_prefix(prefix)?
        .strip_suffix(suffix)?
        .parse()
        .ok()
}

/// Removes the entries of `dir` named `{prefix}PID{suffix}` whose process is gone; returns
/// how many. Failures are ignored: this is tidying, not the run's work.
pub fn remove_dead(dir: &Path, prefix: &str, suffix: &str) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = pid_in(&name.to_string_lossy(), prefix, suffix) else {
            continue;
        };
        if alive(pid) {
            continue;
        }
        let path = entry.path();
        let done = if entry.file_type().is_ok_and(|t| t.is_dir()) {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        removed += usize::from(done.is_ok());
    }
    removed
}

/// If `target` (named `name` in `dir`) is missing and a dead run set its old folder aside
/// as `.NAME.old-PID` (killed between the two renames of [`crate::outdir`]'s fallback),
/// puts that folder back.
pub fn recover_set_aside(dir: &Path, name: &str, target: &Path) -> std::io::Result<()> {
    if target.exists() {
        return Ok(());
    }
    let prefix = format!(".{name}.old-");
    for entry in std::fs::read_dir(dir)?.flatten() {
        if let Some(pid) = pid_in(&entry.file_name().to_string_lossy(), &prefix, "") {
            if !alive(pid) {
                return std::fs::rename(entry.path(), target);
            }
        }
    }
    Ok(())
}

/// The id of a process that has just exited.
#[cfg(test)]
pub(crate) fn dead_pid_for_tests() -> u32 {
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let pid = child.id();
    child.wait().unwrap();
    pid
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_temporaries_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let dead = dead_pid_for_tests();
        assert!(!alive(dead) && alive(std::process::id()) && alive(1));
        for name in [
            format!(".a.png.{dead}.tmp"),
            ".a.png.1.tmp".to_string(),
            format!(".a.png.x{dead}.tmp"),
            format!(".b.png.{dead}.tmp"),
        ] {
            std::fs::write(dir.path().join(name), "").unwrap();
        }
        assert_eq!(remove_dead(dir.path(), ".a.png.", ".tmp"), 1);
        let mut left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(
            left,
            [
                ".a.png.1.tmp".to_string(),
                format!(".a.png.x{dead}.tmp"),
                format!(".b.png.{dead}.tmp")
            ]
        );
    }
}
