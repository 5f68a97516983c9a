//! How the solver fails: the embedded Python's exceptions, a frame that blew up, an initial
//! state refused.

use pyo3::prelude::*;

#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    #[error("the Python side failed: {0}")]
    Python(String),
    #[error("frame {frame}: {message}")]
    BlowUp { frame: usize, message: String },
    #[error("the initial state: {0}")]
    Initial(String),
}

/// The exception in one line for the user; its traceback to stderr (a worker's log), where a
/// developer looks.
pub(crate) fn py_err(py: Python<'_>, e: PyErr) -> SolverError {
    if let Some(tb) = e.traceback(py).and_then(|tb| tb.format().ok()) {
        eprintln!("{tb}{e}");
    }
    SolverError::Python(e.to_string())
}
