//! The embedded Python and the Taichi solver behind it (`python/hgbench_mpm.py`).
//!
//! One solver per process: Taichi initialises once, and its fields have a fixed capacity so a
//! new particle count never recompiles the kernels. Each frame is one call; positions are
//! copied once, from a NumPy array the solver fills, into a Rust-owned buffer.

use std::path::PathBuf;
use std::sync::Mutex;

use pyo3::buffer::PyBuffer;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::error::{SolverError, py_err};
use crate::geometry::Vec3;
use crate::sampler::SceneSpec;
use crate::shapes::Constraint;
use dataset::config::{DatasetConfig, SolverConfig};

/// Smallest particle capacity of the solver's fields; bigger scenes round up to a power of two.
pub(crate) const MIN_CAPACITY: usize = 1 << 16;

/// The simulated frames of one scene.
pub struct Trajectory {
    /// `frames * particles * 3`, frame 0 the initial state.
    pub positions: Vec<f32>,
    /// Substeps that led to each frame (0 for frame 0).
    pub substeps: Vec<u32>,
    /// Total particle mass, and the mass the grid received in each frame's last substep:
    /// equal when the transfers conserve mass (frame 0: before any transfer, 0).
    pub particle_mass: f64,
    pub grid_mass: Vec<f64>,
    /// Each particle's tracked volume ratio after the last frame (`volume_ratios` in the
    /// solver: water's J, snow's plastic J, 1 for sand).
    pub volume_ratios: Vec<f32>,
}

struct Loaded {
    solver: Py<PyAny>,
    capacity: usize,
    resolution: u32,
}

/// What this process holds on the Python side: the solver module, imported once (paths added,
/// Taichi initialised), and the solver built for the largest scene so far.
struct Embedded {
    module: Py<PyModule>,
    solver: Option<Loaded>,
}

static EMBEDDED: Mutex<Option<Embedded>> = Mutex::new(None);

/// Where the project lives, for the solver source and the Taichi kernel cache. Both may be
/// moved with HGBENCH_PYTHON_DIR and HGBENCH_CACHE_DIR.
fn python_dir() -> PathBuf {
    std::env::var_os("HGBENCH_PYTHON_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("python"))
}

fn cache_dir() -> PathBuf {
    std::env::var_os("HGBENCH_CACHE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.cache/taichi"))
}

/// Imports one of our Python modules (`python/<name>.py`); the venv's packages are on the path
/// from the interpreter's start (`interpreter::ensure_started`).
pub(crate) fn import_ours<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyModule>> {
    let sys = py.import("sys")?;
    let dir = python_dir().to_string_lossy().to_string();
    let path = sys.getattr("path")?;
    if !path.contains(dir.as_str())? {
        path.call_method1("insert", (0, dir))?;
    }
    py.import(name)
}

fn import_solver_module(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    let module = import_ours(py, "hgbench_mpm")?;
    check_codes(&module)?;
    let cache = cache_dir();
    std::fs::create_dir_all(&cache).ok();
    module.call_method1("init_taichi", (cache.to_string_lossy().to_string(),))?;
    Ok(module)
}

/// The material and constraint codes are named in Rust (`Material`, `Constraint::CODES`) and in
/// the solver's Python; a mismatch would simulate sand as snow, so it stops the import.
fn check_codes(module: &Bound<'_, PyModule>) -> PyResult<()> {
    let materials = dataset::Material::ALL.map(|m| (m.name().to_uppercase(), m.code() as i32));
    let constraints = Constraint::CODES.map(|(name, code)| (name.to_string(), code));
    for (name, code) in materials.into_iter().chain(constraints) {
        let theirs: i32 = module.getattr(name.as_str())?.extract()?;
        if theirs != code {
            return Err(pyo3::exceptions::PyImportError::new_err(format!(
                "hgbench_mpm.py has {name} = {theirs}, the Rust side {code}: the two must agree"
            )));
        }
    }
    Ok(())
}

fn materials_dict<'py>(py: Python<'py>, config: &DatasetConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (m, p) in config.materials.each() {
        let e = PyDict::new(py);
        for (name, value) in p.named() {
            e.set_item(name, value)?;
        }
        d.set_item(m.name(), e)?;
    }
    d.set_item("gravity", config.solver.gravity)?;
    Ok(d)
}

/// A float32 or int32 NumPy array of `shape` holding `data`.
pub(crate) fn numpy_array<'py, T: Copy>(
    py: Python<'py>,
    np: &Bound<'py, PyModule>,
    data: &[T],
    dtype: &str,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    // SAFETY: T is a plain f32 / i32 (Copy, no padding); we only reinterpret its bytes.
    let bytes = unsafe { std::slice::from_raw_parts(data.as_ptr() as *const u8, std::mem::size_of_val(data)) };
    let arr = np.call_method1("frombuffer", (PyBytes::new(py, bytes), dtype))?;
    arr.call_method1("reshape", (shape.to_vec(),))?.call_method0("copy")
}

/// Obstacle constraints flattened for the solver: per obstacle a range of constraints.
struct ConstraintArrays {
    start: Vec<i32>,
    count: Vec<i32>,
    /// Bounding sphere per obstacle: centre and half the diagonal of its bounding box.
    bound: Vec<f32>,
    kind: Vec<i32>,
    a: Vec<f32>,
    b: Vec<f32>,
    s: Vec<f32>,
}

fn constraint_arrays(spec: &SceneSpec) -> ConstraintArrays {
    let mut c = ConstraintArrays {
        start: vec![],
        count: vec![],
        bound: vec![],
        kind: vec![],
        a: vec![],
        b: vec![],
        s: vec![],
    };
    for solid in &spec.obstacles {
        c.start.push(c.kind.len() as i32);
        c.count.push(solid.constraints.len() as i32);
        c.bound.extend(solid.record.centre);
        c.bound.push(0.5 * crate::geometry::norm(solid.record.size));
        for k in &solid.constraints {
            let (a, b, s): (Vec3, Vec3, [f32; 2]) = match *k {
                Constraint::Plane { n, d } => (n, [0.0; 3], [d, 0.0]),
                Constraint::Ball { c, r } => (c, [0.0; 3], [r, 0.0]),
                Constraint::Cone { apex, axis, cos, sin } => (apex, axis, [cos, sin]),
            };
            c.kind.push(k.code());
            c.a.extend(a);
            c.b.extend(b);
            c.s.extend(s);
        }
    }
    c
}

/// Finalises Taichi in this process, which is when it writes its offline kernel cache
/// (`HGBENCH_CACHE_DIR`): a plain Python does so at exit, but the embedded interpreter never
/// exits, so a process that simulated must call this when it is done, or every run compiles
/// again. A later simulation in the same process starts Taichi afresh.
pub fn shutdown() -> Result<(), SolverError> {
    let mut guard = EMBEDDED.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let Some(embedded) = guard.take() else {
        return Ok(());
    };
    Python::attach(|py| {
        drop(embedded.solver);
        embedded
            .module
            .bind(py)
            .call_method0("shutdown")
            .map(|_| ())
            .map_err(|e| py_err(py, e))
    })
}

/// Runs `f` on this process's embedded solver module, importing it (and initialising Taichi)
/// on the first call; one caller at a time.
fn with_embedded<T>(f: impl FnOnce(Python<'_>, &mut Embedded) -> Result<T, SolverError>) -> Result<T, SolverError> {
    crate::interpreter::ensure_started()?;
    let mut guard = EMBEDDED.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    Python::attach(|py| {
        if guard.is_none() {
            let module = import_solver_module(py).map_err(|err| py_err(py, err))?.unbind();
            *guard = Some(Embedded { module, solver: None });
        }
        f(py, guard.as_mut().expect("module imported"))
    })
}

/// Worst errors of the solver's 3x3 SVD (`python/hgbench_svd.py`) on one kind of F.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvdErrors {
    /// |U S V^T - F| / max(|F|, 1).
    pub reconstruction: f32,
    /// |U^T U - I| + |V^T V - I|.
    pub orthogonality: f32,
    /// |det U - 1| + |det V - 1|.
    pub determinant: f32,
    /// How far the singular values are from s0 >= s1 >= |s2|; 0 when sorted.
    pub unsorted: f32,
}

/// The SVD's worst errors over `samples` random F of each kind `hgbench_svd.ACCURACY_CASES`
/// lists (near the identity, at snow's plastic limits, repeated, inverted, degenerate), by name.
pub fn svd_accuracy(samples: usize) -> Result<Vec<(String, SvdErrors)>, SolverError> {
    with_embedded(|py, _| {
        let e = |err| py_err(py, err);
        let svd = py.import("hgbench_svd").map_err(e)?;
        let cases = svd.call_method1("accuracy", (samples,)).map_err(e)?;
        let cases = cases
            .cast::<PyDict>()
            .map_err(|err| SolverError::Python(err.to_string()))?;
        let mut out = Vec::new();
        for (name, errors) in cases.iter() {
            let get = |key: &str| errors.get_item(key).and_then(|v| v.extract::<f32>()).map_err(e);
            out.push((
                name.extract::<String>().map_err(e)?,
                SvdErrors {
                    reconstruction: get("reconstruction")?,
                    orthogonality: get("orthogonality")?,
                    determinant: get("determinant")?,
                    unsorted: get("unsorted")?,
                },
            ));
        }
        Ok(out)
    })
}

/// Simulates `frames` frames of `spec`; `on_frame(frame)` after each. Rejects NaN and
/// particles leaving the domain instead of writing garbage.
pub fn simulate(
    config: &DatasetConfig,
    spec: &SceneSpec,
    mut on_frame: impl FnMut(usize),
) -> Result<Trajectory, SolverError> {
    let n = spec.positions.len();
    let frames = config.frames;
    let solver_cfg: SolverConfig = config.solver;
    check_initial(&spec.positions)?;
    with_embedded(|py, embedded| {
        let e = |err| py_err(py, err);
        let np = py.import("numpy").map_err(e)?;
        let materials = materials_dict(py, config).map_err(e)?;
        let solver = solver_for(py, embedded, n, solver_cfg.grid_resolution, &materials).map_err(e)?;
        let initial: Vec<f32> = spec.positions.iter().flatten().copied().collect();
        load_scene(py, &np, &solver, spec, &initial).map_err(e)?;

        let out = np.call_method1("zeros", ((n, 3), "float32")).map_err(e)?;
        let mut positions = vec![0.0f32; frames * n * 3];
        let mut substeps = vec![0u32; frames];
        let mut grid_mass = vec![0.0f64; frames];
        let particle_mass: f64 = solver
            .call_method1("particle_mass", (n,))
            .and_then(|m| m.extract())
            .map_err(e)?;
        positions[..n * 3].copy_from_slice(&initial);
        on_frame(0);
        for frame in 1..frames {
            let steps = solver
                .call_method1(
                    "step_frame",
                    (solver_cfg.frame_dt, solver_cfg.cfl, solver_cfg.max_substeps),
                )
                .map_err(|err| {
                    if err.is_instance_of::<pyo3::exceptions::PyFloatingPointError>(py) {
                        SolverError::BlowUp {
                            frame,
                            message: err.value(py).to_string(),
                        }
                    } else {
                        e(err)
                    }
                })?;
            substeps[frame] = steps.extract().map_err(e)?;
            solver.call_method1("positions", (&out,)).map_err(e)?;
            let dst = &mut positions[frame * n * 3..(frame + 1) * n * 3];
            PyBuffer::<f32>::get(&out)
                .and_then(|buf| buf.copy_to_slice(py, dst))
                .map_err(e)?;
            check_frame(dst, frame)?;
            grid_mass[frame] = solver.call_method0("grid_mass").and_then(|m| m.extract()).map_err(e)?;
            on_frame(frame);
        }
        let ratios = np.call_method1("zeros", (n, "float32")).map_err(e)?;
        solver.call_method1("volume_ratios", (&ratios,)).map_err(e)?;
        let mut volume_ratios = vec![0.0f32; n];
        PyBuffer::<f32>::get(&ratios)
            .and_then(|buf| buf.copy_to_slice(py, &mut volume_ratios))
            .map_err(e)?;
        Ok(Trajectory {
            positions,
            substeps,
            particle_mass,
            grid_mass,
            volume_ratios,
        })
    })
}

/// The process's solver when its fields hold `n` particles at this resolution (fields of a new
/// shape recompile every kernel, ~25 s), else a new one that later scenes reuse.
fn solver_for<'py>(
    py: Python<'py>,
    embedded: &mut Embedded,
    n: usize,
    resolution: u32,
    materials: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyAny>> {
    if let Some(l) = embedded
        .solver
        .as_ref()
        .filter(|l| l.capacity >= n && l.resolution == resolution)
    {
        let solver = l.solver.bind(py).clone();
        solver.call_method1("set_materials", (materials,))?;
        return Ok(solver);
    }
    let capacity = n.next_power_of_two().max(MIN_CAPACITY);
    let solver = embedded
        .module
        .bind(py)
        .getattr("Solver")
        .and_then(|cls| cls.call1((capacity, resolution, materials)))?;
    embedded.solver = Some(Loaded {
        solver: solver.clone().unbind(),
        capacity,
        resolution,
    });
    Ok(solver)
}

/// Gives the solver the scene's particles (`initial`: its positions flattened; velocities,
/// materials) and obstacles.
fn load_scene<'py>(
    py: Python<'py>,
    np: &Bound<'py, PyModule>,
    solver: &Bound<'py, PyAny>,
    spec: &SceneSpec,
    initial: &[f32],
) -> PyResult<()> {
    let n = spec.positions.len();
    let velocities: Vec<f32> = spec.velocities.iter().flatten().copied().collect();
    let mats: Vec<i32> = spec.materials.iter().map(|m| m.code() as i32).collect();
    let c = constraint_arrays(spec);
    let (k, nc) = (c.start.len(), c.kind.len());
    let args = (
        numpy_array(py, np, initial, "float32", &[n, 3])?,
        numpy_array(py, np, &velocities, "float32", &[n, 3])?,
        numpy_array(py, np, &mats, "int32", &[n])?,
        numpy_array(py, np, &c.start, "int32", &[k])?,
        numpy_array(py, np, &c.count, "int32", &[k])?,
        numpy_array(py, np, &c.bound, "float32", &[k, 4])?,
        numpy_array(py, np, &c.kind, "int32", &[nc])?,
        numpy_array(py, np, &c.a, "float32", &[nc, 3])?,
        numpy_array(py, np, &c.b, "float32", &[nc, 3])?,
        numpy_array(py, np, &c.s, "float32", &[nc, 2])?,
    );
    solver.call_method1("load", args)?;
    Ok(())
}

/// Every particle starts inside the unit cube, whose faces are the walls: one outside would be
/// pushed through the wall's band on the first substep, or never reach the grid.
fn check_initial(positions: &[[f32; 3]]) -> Result<(), SolverError> {
    let outside = |p: &[f32; 3]| p.iter().any(|v| !(0.0..=1.0).contains(v));
    match positions.iter().position(outside) {
        None => Ok(()),
        Some(i) => Err(SolverError::Initial(format!(
            "{} particles outside the unit cube [0, 1]^3 (first: particle {i} at {:?})",
            positions.iter().filter(|p| outside(p)).count(),
            positions[i]
        ))),
    }
}

/// A frame with NaN or with particles far outside the unit cube is a blow-up.
fn check_frame(x: &[f32], frame: usize) -> Result<(), SolverError> {
    let bad: Vec<usize> = x
        .chunks_exact(3)
        .enumerate()
        .filter(|(_, p)| p.iter().any(|v| !v.is_finite() || *v < -0.05 || *v > 1.05))
        .map(|(i, _)| i)
        .collect();
    if bad.is_empty() {
        return Ok(());
    }
    let first = &x[bad[0] * 3..bad[0] * 3 + 3];
    Err(SolverError::BlowUp {
        frame,
        message: format!(
            "{} particles are NaN or left the domain (first: particle {} at {:?})",
            bad.len(),
            bad[0],
            first
        ),
    })
}
