//! TOML config files, read one way everywhere: unknown keys are errors (each config type says
//! `deny_unknown_fields`, so a typo never falls back to a default), and every error names the
//! file, with the parser's line, column and key.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

/// Parses TOML; the message gives the line, column and offending key.
pub fn parse<T: DeserializeOwned>(text: &str) -> Result<T, String> {
    toml::from_str(text).map_err(|e| e.to_string().trim_end().to_string())
}

pub trait ConfigFile: DeserializeOwned {
    /// Checks beyond the types: ranges, combinations.
    fn check(&self) -> Result<(), String>;

    /// Reads, parses and checks a file; returns the value and the text it came from.
    fn load_with_text(path: &Path) -> Result<(Self, String), ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.into(),
            source,
        })?;
        let value: Self = parse(&text).map_err(|message| ConfigError::Parse {
            path: path.into(),
            message,
        })?;
        value.check().map_err(|message| ConfigError::Invalid {
            path: path.into(),
            message,
        })?;
        Ok((value, text))
    }

    fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::load_with_text(path).map(|(value, _)| value)
    }
}
