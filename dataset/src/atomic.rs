//! Files written whole or not at all, the one way every crate writes a result: the content goes
//! to `<path>.tmp` beside the target, which is then renamed over it (atomic within a file
//! system), so a reader, a crash or Ctrl-C never sees half a file. A write that fails removes
//! its temporary file, so a full disk is not left fuller.

use std::path::{Path, PathBuf};

use crate::error::{DatasetError, Result};

/// Makes `folder` if need be and checks that it takes a file (a probe written and removed):
/// what a command that writes its result there after hours of work checks before starting.
pub fn check_writable_folder(folder: &Path) -> std::io::Result<()> {
    let probe = folder.join(format!(".hgbench-write-check-{}", std::process::id()));
    std::fs::create_dir_all(folder)
        .and_then(|_| std::fs::write(&probe, b""))
        .and_then(|_| std::fs::remove_file(&probe))
}

/// The temporary file `replace_with` writes before renaming: `<path>.tmp`.
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".tmp");
    PathBuf::from(name)
}

/// Runs `write` on the temporary path, then renames it onto `path`. Errors from `write` pass
/// through unchanged; a failed rename becomes `io_error(path, error)`. Either way the
/// temporary file (or folder) is removed.
pub fn replace_with<E>(
    path: &Path,
    write: impl FnOnce(&Path) -> std::result::Result<(), E>,
    io_error: impl FnOnce(&Path, std::io::Error) -> E,
) -> std::result::Result<(), E> {
    let tmp = tmp_path(path);
    let result = write(&tmp).and_then(|()| std::fs::rename(&tmp, path).map_err(|e| io_error(path, e)));
    if result.is_err() {
        remove_quietly(&tmp);
    }
    result
}

/// `bytes` written to `path` through its temporary file; the error names the file.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<()> {
    let io = |p: &Path, source| DatasetError::Io {
        path: p.to_path_buf(),
        source,
    };
    replace_with(
        path,
        |tmp| std::fs::write(tmp, bytes.as_ref()).map_err(|e| io(tmp, e)),
        io,
    )
}

fn remove_quietly(tmp: &Path) {
    // Nothing more can be done if even the removal fails: the original error is the one to show.
    let _ = if tmp.is_dir() {
        std::fs::remove_dir_all(tmp)
    } else {
        std::fs::remove_file(tmp)
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("result.json");
        write(&path, "old").unwrap();
        let failed = replace_with(
            &path,
            |tmp| {
                std::fs::write(tmp, "half").unwrap();
                Err("disk full")
            },
            |_, _| "rename",
        );
        assert_eq!(failed, Err("disk full"));
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert!(!tmp_path(&path).exists(), "the temporary file is removed");
        write(&path, "new").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["result.json"]);
    }

    #[test]
    fn a_write_into_a_missing_folder_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("x.json");
        let message = write(&path, "x").unwrap_err().to_string();
        assert!(message.contains("x.json.tmp"), "{message}");
    }
}
