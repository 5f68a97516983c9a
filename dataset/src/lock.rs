//! One writer per folder: a command that writes a dataset, a training run or a study's results
//! holds an advisory lock on `<folder>/.hgbench.lock` for as long as it runs. The kernel drops
//! the lock with the process, so a kill never leaves a stale one; a second command on the same
//! folder is refused at once, with the process that holds it.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use crate::error::{DatasetError, Result};

pub const LOCK_FILE: &str = ".hgbench.lock";

/// Held while alive; dropping it (or the process ending) releases the folder.
#[derive(Debug)]
pub struct FolderLock {
    _file: File,
    pub path: PathBuf,
}

impl FolderLock {
    /// Locks `dir` (created if missing) for this process, or says who holds it.
    pub fn acquire(dir: &Path) -> Result<FolderLock> {
        std::fs::create_dir_all(dir).map_err(|source| io(dir, source))?;
        let path = dir.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|source| io(&path, source))?;
        // SAFETY: flock on a descriptor we own; it blocks nothing (LOCK_NB).
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            let who = if holder.is_empty() {
                "another process".to_string()
            } else {
                format!("process {holder}")
            };
            return Err(DatasetError::Invalid {
                path: dir.to_path_buf(),
                what: format!(
                    "{who} is writing this folder (it holds {LOCK_FILE}); wait for it to finish or stop it, then rerun"
                ),
            });
        }
        let pid = std::process::id();
        let written = file
            .set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| writeln!(file, "{pid}"));
        written.map_err(|source| io(&path, source))?;
        Ok(FolderLock { _file: file, path })
    }
}

fn io(path: &Path, source: std::io::Error) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_with_the_holder_and_the_folder_frees_with_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let first = FolderLock::acquire(dir.path()).unwrap();
        // A second open file description conflicts even within one process, as another
        // process's would.
        let err = FolderLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(err.contains(&format!("process {}", std::process::id())), "{err}");
        assert!(err.contains(&dir.path().display().to_string()), "{err}");
        drop(first);
        FolderLock::acquire(dir.path()).unwrap();
    }
}
