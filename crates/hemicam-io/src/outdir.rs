//! An output folder that appears complete or not at all: files are written into a
//! hidden staging folder beside it and moved into place by [`OutputDir::commit`]; a run
//! that fails or is dropped removes the staging folder.

use std::path::{Path, PathBuf};

use crate::IoError;

type Result<T> = std::result::Result<T, IoError>;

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

impl OutputDir {
    /// Creates the staging folder now, so an unwritable destination fails before any work.
    pub fn create(target: &Path) -> Result<Self> {
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if target.exists() && !target.is_dir() {
            return Err(at(target)(std::io::Error::other(
                "exists and is not a folder",
            )));
        }
        std::fs::create_dir_all(&parent).map_err(at(&parent))?;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&staging);
        std::fs::create_dir_all(&staging).map_err(at(target))?;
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

    /// Moves everything into the target folder (replacing files of the same name).
    pub fn commit(mut self) -> Result<PathBuf> {
        if !self.target.exists() {
            std::fs::rename(&self.staging, &self.target).map_err(at(&self.target))?;
        } else {
            move_tree(&self.staging, &self.target)?;
            let _ = std::fs::remove_dir_all(&self.staging);
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

fn move_tree(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(at(to))?;
    for entry in std::fs::read_dir(from).map_err(at(from))? {
        let entry = entry.map_err(at(from))?;
        let dest = to.join(entry.file_name());
        if entry.file_type().map_err(at(&dest))?.is_dir() {
            move_tree(&entry.path(), &dest)?;
        } else {
            std::fs::rename(entry.path(), &dest).map_err(at(&dest))?;
        }
    }
    Ok(())
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}
