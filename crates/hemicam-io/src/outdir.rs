//! An output folder that is wholly the new run or wholly the old one.
//!
//! A run writes into a hidden staging folder beside its destination,
//! `.NAME.partial-PID`, and [`OutputDir::commit`] puts the finished set in place with one
//! step: a `rename` when the destination does not exist yet, otherwise an atomic exchange
//! of the two folders (Linux `renameat2(RENAME_EXCHANGE)`), after which the old set, now
//! under the staging name, is removed. Where the exchange is not available (another
//! system, a file system without it) the old folder is first renamed aside to
//! `.NAME.old-PID`; a run killed between the two renames leaves the old set there, and the
//! next run into the same destination puts it back before it starts.
//!
//! A killed run cannot clean up after itself, so every run first removes the staging and
//! set-aside folders of runs whose process is gone ([`crate::stale`]). A run that fails or
//! is dropped removes its own staging folder.
//!
//! An existing destination is replaced as a whole, so it must be empty or a folder that
//! an earlier run wrote (it holds the marker file [`MARKER`]); any other folder is refused,
//! so that `--out ~/Pictures` cannot swap a user's files away.

use std::path::{Path, PathBuf};

use crate::stale;
use crate::IoError;

type Result<T> = std::result::Result<T, IoError>;

/// The file that marks a folder as written by hemicam (and so replaceable by a later run).
pub const MARKER: &str = ".hemicam-output";

/// The error of an operation on `path`.
fn at(path: &Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
    move |source| IoError::File {
        path: path.to_path_buf(),
        source,
    }
}

/// An output folder being written (see the module).
pub struct OutputDir {
    target: PathBuf,
    staging: PathBuf,
    committed: bool,
}

/// The folder `target` is in, and its name.
fn split(target: &Path) -> (PathBuf, String) {
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    (parent, name)
}

impl OutputDir {
    /// Checks the destination, clears what dead runs left beside it and creates the staging
    /// folder now, so an unwritable or unsuitable destination fails before any work.
    pub fn create(target: &Path) -> Result<Self> {
        let (parent, name) = split(target);
        if target.exists() && !target.is_dir() {
            return Err(at(target)(std::io::Error::other(
                "exists and is not a folder",
            )));
        }
        std::fs::create_dir_all(&parent).map_err(at(&parent))?;
        stale::recover_set_aside(&parent, &name, target).map_err(at(target))?;
        stale::remove_dead(&parent, &format!(".{name}.partial-"), "");
        stale::remove_dead(&parent, &format!(".{name}.old-"), "");
        if target.is_dir() && !replaceable(target).map_err(at(target))? {
            return Err(at(target)(std::io::Error::other(format!(
                "already holds files that hemicam did not write (no {MARKER}); give an empty \
                 or new folder, or one an earlier run wrote (nothing was changed)"
            ))));
        }
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&staging);
        std::fs::create_dir_all(&staging).map_err(at(target))?;
        std::fs::write(
            staging.join(MARKER),
            "written by hemicam; a later run into this folder replaces it as a whole\n",
        )
        .map_err(at(target))?;
        Ok(OutputDir {
            target: target.to_path_buf(),
            staging,
            committed: false,
        })
    }

    /// Where to write `rel` now; its folder is created.
    pub fn path(&self, rel: impl AsRef<Path>) -> Result<PathBuf> {
        let p = self.staging.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(at(parent))?;
        }
        Ok(p)
    }

    /// Puts the new set in place of the old as one step (see the module) and returns the
    /// destination.
    pub fn commit(mut self) -> Result<PathBuf> {
        swap_in(&self.staging, &self.target)?;
        self.committed = true;
        Ok(self.target.clone())
    }
}

/// Whether the existing folder `dir` may be replaced: it is empty or holds [`MARKER`].
fn replaceable(dir: &Path) -> std::io::Result<bool> {
    Ok(dir.join(MARKER).is_file() || std::fs::read_dir(dir)?.next().is_none())
}

/// Moves the complete folder `staging` to `target`, replacing an existing `target` as a
/// whole, and removes what was there.
pub(crate) fn swap_in(staging: &Path, target: &Path) -> Result<()> {
    if !target.exists() {
        return std::fs::rename(staging, target).map_err(at(target));
    }
    #[cfg(target_os = "linux")]
    {
        use rustix::fs::{renameat_with, RenameFlags, CWD};
        match renameat_with(CWD, staging, CWD, target, RenameFlags::EXCHANGE) {
            Ok(()) => {
                // `staging` now names the old set.
                let _ = std::fs::remove_dir_all(staging);
                return Ok(());
            }
            Err(e)
                if e == rustix::io::Errno::INVAL
                    || e == rustix::io::Errno::NOSYS
                    || e == rustix::io::Errno::OPNOTSUPP => {}
            Err(e) => return Err(at(target)(e.into())),
        }
    }
    swap_in_by_two_renames(staging, target)
}

/// [`swap_in`] where the exchange is not available: the old set is renamed aside first
/// (and put back by the next run if this one is killed in between).
fn swap_in_by_two_renames(staging: &Path, target: &Path) -> Result<()> {
    let (parent, name) = split(target);
    let aside = parent.join(format!(".{name}.old-{}", std::process::id()));
    std::fs::rename(target, &aside).map_err(at(target))?;
    if let Err(e) = std::fs::rename(staging, target) {
        let _ = std::fs::rename(&aside, target);
        return Err(at(target)(e));
    }
    let _ = std::fs::remove_dir_all(&aside);
    Ok(())
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_second_run_replaces_the_first_as_a_whole() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        let first = OutputDir::create(&target).unwrap();
        std::fs::write(first.path("a.txt").unwrap(), "1").unwrap();
        std::fs::write(first.path("sub/b.txt").unwrap(), "1").unwrap();
        first.commit().unwrap();
        let second = OutputDir::create(&target).unwrap();
        std::fs::write(second.path("a.txt").unwrap(), "2").unwrap();
        // Until the commit the first run's set is whole.
        assert_eq!(std::fs::read_to_string(target.join("a.txt")).unwrap(), "1");
        assert!(target.join("sub/b.txt").exists());
        second.commit().unwrap();
        assert_eq!(std::fs::read_to_string(target.join("a.txt")).unwrap(), "2");
        assert!(
            !target.join("sub").exists(),
            "a file of the old run survived"
        );
        assert_eq!(names(dir.path()), ["out"], "a staging folder was left");
    }

    #[test]
    fn the_fallback_without_an_exchange_also_replaces_the_whole_set() {
        let dir = tempfile::tempdir().unwrap();
        let (old, new) = (dir.path().join("out"), dir.path().join("staging"));
        for (d, f) in [(&old, "old.txt"), (&new, "new.txt")] {
            std::fs::create_dir(d).unwrap();
            std::fs::write(d.join(f), "").unwrap();
        }
        swap_in_by_two_renames(&new, &old).unwrap();
        assert_eq!(names(&old), ["new.txt"]);
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn a_folder_hemicam_did_not_write_is_refused_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("photos");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("holiday.jpg"), "x").unwrap();
        let e = OutputDir::create(&target).err().unwrap().to_string();
        assert!(e.contains("photos") && e.contains("did not write"), "{e}");
        assert_eq!(names(&target), ["holiday.jpg"]);
        assert_eq!(names(dir.path()), ["photos"]);
        // An empty folder is fine.
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        let run = OutputDir::create(&empty).unwrap();
        std::fs::write(run.path("a.txt").unwrap(), "1").unwrap();
        run.commit().unwrap();
        assert_eq!(names(&empty), [MARKER, "a.txt"]);
    }

    #[test]
    fn what_dead_runs_left_is_cleared_and_a_set_aside_old_run_restored() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        let dead = stale::dead_pid_for_tests();
        // A run killed while writing, and one killed between the fallback's two renames
        // (its old set set aside, the destination missing).
        std::fs::create_dir(dir.path().join(format!(".out.partial-{dead}"))).unwrap();
        let aside = dir.path().join(format!(".out.old-{dead}"));
        std::fs::create_dir(&aside).unwrap();
        std::fs::write(aside.join(MARKER), "").unwrap();
        std::fs::write(aside.join("a.txt"), "old").unwrap();
        // A live run's staging folder is left alone.
        let live = dir.path().join(".out.partial-1");
        std::fs::create_dir(&live).unwrap();
        let run = OutputDir::create(&target).unwrap();
        assert_eq!(
            std::fs::read_to_string(target.join("a.txt")).unwrap(),
            "old"
        );
        drop(run);
        assert_eq!(names(dir.path()), [".out.partial-1", "out"]);
    }
}
