//! Files marvel writes: HDF5 rollout logs ([`hdf5_log`]), videos and PNG frames ([`video`]),
//! all through [`AtomicOutput`]: written under a temporary name beside the target and renamed
//! into place only when complete, so a failed or interrupted run leaves no partial file and
//! never clobbers a good one.

pub mod frame_clock;
pub mod hdf5_log;
pub mod input;
pub mod video;

use std::path::{Path, PathBuf};

/// Errors from writing or reading marvel's files.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("cannot write {}: {message}", path.display())]
    Write { path: PathBuf, message: String },
    #[error("cannot read {}: {message}", path.display())]
    Read { path: PathBuf, message: String },
}

/// A file being written under a temporary name. Dropped without [`AtomicOutput::commit`] it
/// removes the temporary file.
#[derive(Debug)]
pub struct AtomicOutput {
    target: PathBuf,
    temp: PathBuf,
    committed: bool,
}

impl AtomicOutput {
    /// Prepares to write `target`: checks that its directory exists and is writable by
    /// creating the (empty) temporary file now, before any long computation.
    pub fn new(target: &Path) -> Result<AtomicOutput, IoError> {
        let write_err = |message: String| IoError::Write {
            path: target.to_path_buf(),
            message,
        };
        let name = target
            .file_name()
            .ok_or_else(|| write_err("the path has no file name".into()))?;
        if target.is_dir() {
            return Err(write_err("it is a directory".into()));
        }
        let mut temp_name = std::ffi::OsString::from(".");
        temp_name.push(name);
        temp_name.push(format!(".tmp{}", std::process::id()));
        let temp = target.with_file_name(temp_name);
        std::fs::File::create(&temp).map_err(|e| write_err(e.to_string()))?;
        Ok(AtomicOutput {
            target: target.to_path_buf(),
            temp,
            committed: false,
        })
    }

    /// Where to write the content.
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The final path.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Renames the finished temporary file onto the target.
    pub fn commit(mut self) -> Result<(), IoError> {
        std::fs::rename(&self.temp, &self.target).map_err(|e| IoError::Write {
            path: self.target.clone(),
            message: e.to_string(),
        })?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for AtomicOutput {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncommitted_output_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        {
            let out = AtomicOutput::new(&target).unwrap();
            std::fs::write(out.temp_path(), b"half").unwrap();
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn committed_output_replaces_the_target_whole() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        std::fs::write(&target, b"old").unwrap();
        let out = AtomicOutput::new(&target).unwrap();
        std::fs::write(out.temp_path(), b"new content").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
        out.commit().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"new content");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn missing_directory_is_reported_with_the_path() {
        let err = AtomicOutput::new(Path::new("/nonexistent-marvel-dir/x.h5")).unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent-marvel-dir/x.h5"),
            "{err}"
        );
    }
}
