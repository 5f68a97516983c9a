use std::path::PathBuf;

/// Every error names the file it is about, so a user knows which scene to look at.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: cannot open as HDF5 (truncated, still being written, or not a scene file): {source}")]
    Open { path: PathBuf, source: hdf5::Error },
    #[error("{path}: {what}: {source}")]
    Hdf5 {
        path: PathBuf,
        what: String,
        source: hdf5::Error,
    },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a valid manifest: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
}

pub type Result<T> = std::result::Result<T, DatasetError>;

/// Attaches the file and a description to HDF5 errors.
pub(crate) trait Hdf5Context<T> {
    fn at(self, path: &std::path::Path, what: &str) -> Result<T>;
}

impl<T> Hdf5Context<T> for hdf5::Result<T> {
    fn at(self, path: &std::path::Path, what: &str) -> Result<T> {
        self.map_err(|source| DatasetError::Hdf5 {
            path: path.to_path_buf(),
            what: what.to_string(),
            source,
        })
    }
}

pub(crate) fn io_at(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}
