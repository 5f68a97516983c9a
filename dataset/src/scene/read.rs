//! Reading a scene file's groups after the header: materials, obstacles, the normal grid and
//! the surface samples, each checked against what the header promises.

use super::*;

/// Everything of a scene file but the positions.
pub(super) fn read_rest(file: &hdf5::File, path: &Path, header: SceneHeader, positions: Vec<f32>) -> Result<Scene> {
    let (f, n) = (header.frames, header.particles);
    let particle_type = read_array::<u8>(file, path, "particle_type", &[n])?
        .into_iter()
        .map(|c| Material::from_code(c).ok_or_else(|| invalid(path, format!("/particle_type holds unknown code {c}"))))
        .collect::<Result<Vec<_>>>()?;
    let substeps = read_array(file, path, "substeps", &[f])?;
    Ok(Scene {
        header,
        particle_type,
        positions,
        substeps,
        materials: read_materials(file, path)?,
        obstacles: read_obstacles(file, path)?,
        normal_grid: read_normal_grid(file, path)?,
        obstacle_surface: read_obstacle_surface(file, path)?,
    })
}

/// A group of the file, or an error naming it.
pub(super) fn group(file: &hdf5::File, path: &Path, name: &str) -> Result<hdf5::Group> {
    file.group(name)
        .map_err(|_| invalid(path, format!("missing group /{name}")))
}

/// `/materials/<name>`'s parameters for each material the scene holds.
pub(super) fn read_materials(file: &hdf5::File, path: &Path) -> Result<Vec<(Material, MaterialParams)>> {
    let group = group(file, path, "materials")?;
    let mut materials = Vec::new();
    for m in Material::ALL {
        if let Ok(g) = group.group(m.name()) {
            let params = MaterialParams::from_named(
                |name| read_scalar_attr(&g, path, name),
                |problem| invalid(path, format!("/materials/{}: {problem}", m.name())),
            )?;
            materials.push((m, params));
        }
    }
    Ok(materials)
}

pub(super) fn read_obstacles(file: &hdf5::File, path: &Path) -> Result<Vec<ObstacleRecord>> {
    let og = group(file, path, "obstacles")?;
    let kinds: Vec<u8> = read_array_any(&og, path, "kind")?;
    let k = kinds.len();
    let centres: Vec<f32> = read_array(&og, path, "centre", &[k, 3])?;
    let sizes: Vec<f32> = read_array(&og, path, "size", &[k, 3])?;
    let rotations: Vec<f32> = read_array(&og, path, "rotation", &[k, 3, 3])?;
    (0..k)
        .map(|i| {
            let kind = ObstacleKind::from_code(kinds[i])
                .ok_or_else(|| invalid(path, format!("/obstacles/kind holds unknown code {}", kinds[i])))?;
            Ok(ObstacleRecord {
                kind,
                centre: std::array::from_fn(|j| centres[3 * i + j]),
                size: std::array::from_fn(|j| sizes[3 * i + j]),
                rotation: std::array::from_fn(|r| std::array::from_fn(|c| rotations[9 * i + 3 * r + c])),
            })
        })
        .collect()
}

/// `/obstacle_normals`: cell triples, a finite normal per cell, and a positive cell size.
pub(super) fn read_normal_grid(file: &hdf5::File, path: &Path) -> Result<NormalGrid> {
    let ng = group(file, path, "obstacle_normals")?;
    let cells: Vec<i32> = read_array_any(&ng, path, "cells")?;
    if !cells.len().is_multiple_of(3) {
        return Err(invalid(
            path,
            format!("/obstacle_normals/cells holds {} values, not triples", cells.len()),
        ));
    }
    let c = cells.len() / 3;
    let normals: Vec<f32> = read_array(&ng, path, "normals", &[c, 3])?;
    let cell_size: f32 = read_scalar_attr(&ng, path, "cell_size")?;
    if !(cell_size.is_finite() && cell_size > 0.0) {
        return Err(invalid(
            path,
            format!("/obstacle_normals cell_size must be finite and positive, got {cell_size}"),
        ));
    }
    if normals.iter().any(|v| !v.is_finite()) {
        return Err(invalid(
            path,
            "/obstacle_normals/normals holds non-finite values".into(),
        ));
    }
    Ok(NormalGrid::from_cells(
        cell_size,
        crate::triples(&cells),
        crate::triples(&normals),
    ))
}

/// `/obstacle_surface/points`: finite x, y, z triples.
pub(super) fn read_obstacle_surface(file: &hdf5::File, path: &Path) -> Result<Vec<[f32; 3]>> {
    let sg = group(file, path, "obstacle_surface")?;
    let points: Vec<f32> = read_array_any(&sg, path, "points")?;
    if !points.len().is_multiple_of(3) || points.iter().any(|v| !v.is_finite()) {
        return Err(invalid(
            path,
            format!(
                "/obstacle_surface/points must be finite x, y, z triples, got {} values",
                points.len()
            ),
        ));
    }
    Ok(crate::triples(&points))
}

pub(super) fn invalid(path: &Path, what: String) -> DatasetError {
    DatasetError::Invalid {
        path: path.to_path_buf(),
        what,
    }
}
