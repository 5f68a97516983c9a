//! Typed HDF5 reads and writes that name the file and the dataset or attribute on failure.

use super::*;

/// Positions `[frames, particles, 3]`: one chunk per frame (readers stream a trajectory frame
/// by frame), shuffle + deflate so plain h5py reads them.
pub(crate) fn write_trajectory(
    g: &hdf5::Group,
    path: &Path,
    name: &str,
    positions: &[f32],
    frames: usize,
    particles: usize,
) -> Result<()> {
    g.new_dataset::<f32>()
        .shape([frames, particles, 3])
        .chunk([1, particles.max(1), 3])
        .shuffle()
        .deflate(4)
        .create(name)
        .and_then(|d| d.write_raw(positions))
        .at(path, &format!("write {}/{name}", g.name()))
}

pub(super) fn write_array<T: hdf5::H5Type>(
    g: &hdf5::Group,
    path: &Path,
    name: &str,
    data: &[T],
    shape: &[usize],
) -> Result<()> {
    g.new_dataset::<T>()
        .shape(shape)
        .create(name)
        .and_then(|d| d.write_raw(data))
        .at(path, &format!("write {}/{name}", g.name()))
}

pub(super) fn read_array<T: hdf5::H5Type>(g: &hdf5::Group, path: &Path, name: &str, shape: &[usize]) -> Result<Vec<T>> {
    let ds = g
        .dataset(name)
        .map_err(|_| invalid(path, format!("missing dataset {}/{name}", g.name())))?;
    check_dtype::<T>(&ds, path, &format!("{}/{name}", g.name()))?;
    if ds.shape() != shape {
        return Err(invalid(
            path,
            format!("{}/{name} has shape {:?}, expected {shape:?}", g.name(), ds.shape()),
        ));
    }
    ds.read_raw()
        .at(path, &format!("read {}/{name} (is the file truncated?)", g.name()))
}

/// Reads a dataset of any length: the one whose length sets the others' (obstacle and cell counts).
pub(super) fn read_array_any<T: hdf5::H5Type>(g: &hdf5::Group, path: &Path, name: &str) -> Result<Vec<T>> {
    let ds = g
        .dataset(name)
        .map_err(|_| invalid(path, format!("missing dataset {}/{name}", g.name())))?;
    check_dtype::<T>(&ds, path, &format!("{}/{name}", g.name()))?;
    ds.read_raw()
        .at(path, &format!("read {}/{name} (is the file truncated?)", g.name()))
}

/// A dataset must hold exactly the type the schema says: HDF5 would convert another on reading
/// (int32 positions came back as zeros), so a file written by another tool fails here instead.
pub(super) fn check_dtype<T: hdf5::H5Type>(ds: &hdf5::Dataset, path: &Path, name: &str) -> Result<()> {
    let stored = ds
        .dtype()
        .and_then(|t| t.to_descriptor())
        .at(path, &format!("read the type of {name}"))?;
    let expected = T::type_descriptor();
    if stored != expected {
        return Err(invalid(path, format!("{name} holds {stored:?}, expected {expected:?}")));
    }
    Ok(())
}

/// Finite, and nowhere a simulation can put a particle: the solver stops a scene whose
/// particles leave the domain by 5% and a learned rollout stops half a side out
/// (`BlowUpLimits`), so a value more than a whole side outside the box is a damaged file.
/// `positions` are `[frames, particles, 3]` from frame `start`; the first bad value is named.
pub(super) fn check_positions(path: &Path, positions: &[f32], header: &SceneHeader, start: usize) -> Result<()> {
    let (lo, hi) = (header.domain_min, header.domain_max);
    let side = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
    // Written as "inside" so that a NaN, which compares false, fails it too.
    let Some(i) = positions
        .iter()
        .enumerate()
        .position(|(i, &v)| !(v >= lo[i % 3] - side && v <= hi[i % 3] + side))
    else {
        return Ok(());
    };
    let per_frame = 3 * header.particles.max(1);
    let (frame, particle) = (start + i / per_frame, (i % per_frame) / 3);
    let message = if positions[i].is_finite() {
        let p = &positions[i - i % 3..i - i % 3 + 3];
        format!(
            "/positions at frame {frame}, particle {particle} is {p:?}, more than the domain's side {side} \
             outside its box {lo:?}..{hi:?}: no simulation puts a particle there"
        )
    } else {
        format!("/positions is not finite at frame {frame}, particle {particle}")
    };
    Err(invalid(path, message))
}

pub(super) fn write_scalar_attr<T: hdf5::H5Type>(g: &hdf5::Location, path: &Path, name: &str, v: T) -> Result<()> {
    g.new_attr::<T>()
        .create(name)
        .and_then(|a| a.write_scalar(&v))
        .at(path, &format!("write attribute {name}"))
}

pub(super) fn read_scalar_attr<T: hdf5::H5Type>(g: &hdf5::Location, path: &Path, name: &str) -> Result<T> {
    let a = g
        .attr(name)
        .map_err(|_| invalid(path, format!("missing attribute {name}")))?;
    a.read_scalar().at(path, &format!("read attribute {name}"))
}

pub(super) fn write_vec_attr(g: &hdf5::Location, path: &Path, name: &str, v: &[f32; 3]) -> Result<()> {
    g.new_attr::<f32>()
        .shape([3])
        .create(name)
        .and_then(|a| a.write_raw(v))
        .at(path, &format!("write attribute {name}"))
}

pub(super) fn read_vec_attr(g: &hdf5::Location, path: &Path, name: &str) -> Result<[f32; 3]> {
    let a = g
        .attr(name)
        .map_err(|_| invalid(path, format!("missing attribute {name}")))?;
    let v: Vec<f32> = a.read_raw().at(path, &format!("read attribute {name}"))?;
    v.try_into()
        .map_err(|v: Vec<f32>| invalid(path, format!("attribute {name} has {} values, expected 3", v.len())))
}

pub(super) fn write_string_attr(g: &hdf5::Location, path: &Path, name: &str, s: &str) -> Result<()> {
    let v: VarLenUnicode = s.parse().map_err(|e| invalid(path, format!("attribute {name}: {e}")))?;
    g.new_attr::<VarLenUnicode>()
        .create(name)
        .and_then(|a| a.write_scalar(&v))
        .at(path, &format!("write attribute {name}"))
}

pub(super) fn read_string_attr(g: &hdf5::Location, path: &Path, name: &str) -> Result<String> {
    let v: VarLenUnicode = read_scalar_attr(g, path, name)?;
    Ok(v.as_str().to_string())
}
