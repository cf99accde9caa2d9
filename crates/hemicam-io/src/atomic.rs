//! Write-then-rename, so that outputs appear complete or not at all.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::IoError;

/// The temporary name a file is written under before it is renamed to `path`.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Removes the temporaries of `path` that killed runs left ([`crate::stale`]).
fn remove_dead_temporaries(path: &Path) {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    crate::stale::remove_dead(dir, &format!(".{name}."), ".tmp");
}

/// Writes `bytes` to `path` atomically: to a temporary file in the same folder, synced,
/// then renamed into place. On error the temporary file is removed and `path` is left
/// as it was.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    remove_dead_temporaries(path);
    let tmp = temp_path(path);
    let err = |source| IoError::File {
        path: path.to_path_buf(),
        source,
    };
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(e));
    }
    Ok(())
}

/// Writes a rig file ([`hemicam_core::rig_file`]) atomically.
pub fn write_rig(path: &Path, rig: &hemicam_core::Rig) -> Result<(), IoError> {
    write_atomic(path, hemicam_core::rig_file::rig_to_toml(rig).as_bytes())
}

/// As [`write_atomic`] without the flush to disk and without looking for a dead run's
/// temporaries: for the frames of a video sequence, written into a fresh staging folder
/// ([`crate::outdir`]).
pub fn write_replace(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let tmp = temp_path(path);
    let result = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    if let Err(source) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(IoError::File {
            path: path.to_path_buf(),
            source,
        });
    }
    Ok(())
}

/// Reads a whole file, naming it in the error.
pub fn read(path: &Path) -> Result<Vec<u8>, IoError> {
    std::fs::read(path).map_err(|source| IoError::File {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_whole_files_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.txt");
        write_atomic(&path, b"hello").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"hello");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // Into a folder that does not exist: an error naming the file, nothing written.
        let bad = dir.path().join("missing/b.txt");
        let e = write_atomic(&bad, b"x").unwrap_err().to_string();
        assert!(e.contains("missing/b.txt"), "{e}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
