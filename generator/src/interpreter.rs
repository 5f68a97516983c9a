//! Starts the embedded interpreter from the Python the build linked against.
//!
//! Left to itself, an embedded CPython finds its standard library from the first `python3` on
//! the PATH at run time: under cron, systemd or `env -i` that is the system's Python, whose
//! library does not match the libpython the binary loaded ("No module named 'math'"). So the
//! home comes from the build (`sys.base_prefix` of the venv's Python) unless PYTHONHOME says
//! otherwise, and the venv's site-packages go on the path before any import.

use std::ffi::{CStr, CString};
use std::path::PathBuf;
use std::sync::OnceLock;

use pyo3::ffi;
use pyo3::prelude::*;

use crate::error::SolverError;

static STARTED: OnceLock<Result<(), String>> = OnceLock::new();

/// The Python installation whose standard library the interpreter uses.
fn home() -> PathBuf {
    std::env::var_os("PYTHONHOME")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("HGBENCH_BUILD_PYTHON_HOME")))
}

/// The venv's site-packages: HGBENCH_VENV if set, else the venv the build was made against.
fn site_packages() -> PathBuf {
    match std::env::var_os("HGBENCH_VENV") {
        Some(venv) => {
            let lib = PathBuf::from(venv).join("lib");
            std::fs::read_dir(&lib)
                .ok()
                .and_then(|mut it| {
                    it.find_map(|e| e.ok().filter(|e| e.file_name().to_string_lossy().starts_with("python")))
                })
                .map(|e| e.path().join("site-packages"))
                .unwrap_or(lib)
        }
        None => PathBuf::from(env!("HGBENCH_BUILD_SITE_PACKAGES")),
    }
}

/// Starts the interpreter once per process; every later call returns the first call's outcome.
pub(crate) fn ensure_started() -> Result<(), SolverError> {
    STARTED.get_or_init(start).clone().map_err(SolverError::Python)
}

fn start() -> Result<(), String> {
    // SAFETY: a plain query of the runtime's state.
    if unsafe { ffi::Py_IsInitialized() } == 0 {
        initialize()?;
    }
    Python::attach(|py| add_site_packages(py).map_err(|e| e.to_string()))
}

fn initialize() -> Result<(), String> {
    let home = home();
    let lib = env!("HGBENCH_BUILD_PYTHON_LIB");
    let stdlib = home.join("lib").join(lib).join("os.py");
    if !stdlib.is_file() {
        let version = lib.trim_start_matches("python");
        return Err(match std::env::var_os("PYTHONHOME") {
            Some(_) => format!(
                "PYTHONHOME={} holds no Python {version} standard library ({} does not exist)",
                home.display(),
                stdlib.display()
            ),
            None => format!(
                "the Python this binary was built against ({}) is gone: {} does not exist; \
                 rebuild with `make build`, or set PYTHONHOME to a Python {version} installation",
                env!("HGBENCH_BUILD_PYTHON"),
                stdlib.display()
            ),
        });
    }
    let home = CString::new(home.to_string_lossy().as_bytes()).map_err(|e| e.to_string())?;
    // SAFETY: the config is initialised by CPython before use and cleared after; the
    // interpreter is not running (checked above) and pyo3's own start, which runs only when it
    // is not, comes after this one in every caller.
    unsafe {
        let mut config = std::mem::MaybeUninit::<ffi::PyConfig>::zeroed();
        ffi::PyConfig_InitPythonConfig(config.as_mut_ptr());
        let mut config = config.assume_init();
        // As pyo3's own start (Py_InitializeEx(0)): Python installs no signal handlers.
        config.install_signal_handlers = 0;
        let status = ffi::PyConfig_SetBytesString(&mut config, &mut config.home, home.as_ptr());
        let status = if ffi::PyStatus_Exception(status) != 0 {
            status
        } else {
            ffi::Py_InitializeFromConfig(&config)
        };
        ffi::PyConfig_Clear(&mut config);
        if ffi::PyStatus_Exception(status) != 0 {
            let why = if status.err_msg.is_null() {
                "unknown error".to_string()
            } else {
                CStr::from_ptr(status.err_msg).to_string_lossy().into_owned()
            };
            return Err(format!(
                "cannot start the embedded Python from {}: {why}",
                home.to_string_lossy()
            ));
        }
        // pyo3 expects to find the interpreter started and the GIL released.
        ffi::PyEval_SaveThread();
    }
    Ok(())
}

fn add_site_packages(py: Python<'_>) -> PyResult<()> {
    let sp = site_packages();
    if !sp.is_dir() {
        return Err(pyo3::exceptions::PyImportError::new_err(format!(
            "the project venv's site-packages {} does not exist: run `make setup` (or set HGBENCH_VENV)",
            sp.display()
        )));
    }
    py.import("site")?
        .call_method1("addsitedir", (sp.to_string_lossy().to_string(),))?;
    Ok(())
}
