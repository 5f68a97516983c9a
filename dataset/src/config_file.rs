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

/// `value` of `key` must lie in [lo, hi]: the message names the key, the range and the value.
/// A NaN fails too (every comparison with it is false).
pub fn in_range<T: PartialOrd + std::fmt::Display + Copy>(key: &str, value: T, lo: T, hi: T) -> Result<(), String> {
    if value >= lo && value <= hi {
        Ok(())
    } else {
        Err(format!("{key} must be in [{lo}, {hi}], got {value}"))
    }
}

/// `value` of `key` must be finite and in (lo, hi]: for sizes and rates where 0 means nothing.
pub fn positive_up_to(key: &str, value: f64, hi: f64) -> Result<(), String> {
    if value > 0.0 && value <= hi {
        Ok(())
    } else {
        Err(format!("{key} must be in (0, {hi}], got {value}"))
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_check_names_the_key_the_range_and_the_value_and_refuses_nan() {
        assert_eq!(in_range("scene.groups", 3, 1, 10), Ok(()));
        assert_eq!(
            in_range("scene.groups", 0, 1, 10),
            Err("scene.groups must be in [1, 10], got 0".to_string())
        );
        assert!(in_range("solver.cfl", f64::NAN, 0.0, 1.0).unwrap_err().contains("NaN"));
        assert!(positive_up_to("radius", f64::INFINITY, 1.0).is_err());
        assert!(positive_up_to("radius", 0.0, 1.0).is_err());
        assert_eq!(positive_up_to("radius", 0.5, 1.0), Ok(()));
    }
}
