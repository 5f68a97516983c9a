//! Scenes and rollouts as legacy VTK files, which ParaView opens as one time series when the
//! numbered files are selected together: `<name>_NNNN.vtk` per exported frame (an unstructured
//! grid of points with one vertex cell each, the material as point data) and
//! `<name>_obstacles.vtk` with the obstacle surface samples. Binary legacy VTK is big-endian.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::Scene;
use crate::error::{Result, io_at};

fn points_file(path: &Path, points: &[[f32; 3]], scalars: Option<(&str, &[i32])>, title: &str) -> Result<()> {
    let mut out = Vec::with_capacity(points.len() * 24 + 256);
    let n = points.len();
    write!(
        out,
        "# vtk DataFile Version 3.0\n{title}\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS {n} float\n"
    )
    .expect("in memory");
    for p in points {
        for x in p {
            out.extend_from_slice(&x.to_be_bytes());
        }
    }
    write!(out, "\nCELLS {n} {}\n", 2 * n).expect("in memory");
    for i in 0..n as i32 {
        out.extend_from_slice(&1i32.to_be_bytes());
        out.extend_from_slice(&i.to_be_bytes());
    }
    // Cell type 1: VTK_VERTEX.
    write!(out, "\nCELL_TYPES {n}\n").expect("in memory");
    for _ in 0..n {
        out.extend_from_slice(&1i32.to_be_bytes());
    }
    if let Some((name, values)) = scalars {
        write!(out, "\nPOINT_DATA {n}\nSCALARS {name} int 1\nLOOKUP_TABLE default\n").expect("in memory");
        for v in values {
            out.extend_from_slice(&v.to_be_bytes());
        }
    }
    out.push(b'\n');
    std::fs::write(path, out).map_err(io_at(path))
}

/// Writes every `every`-th frame of `scene` and its obstacle surface into `out_dir` as
/// `name_NNNN.vtk` and `name_obstacles.vtk`; returns the files written.
pub fn export_vtk(scene: &Scene, name: &str, out_dir: &Path, every: usize) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out_dir).map_err(io_at(out_dir))?;
    let material: Vec<i32> = scene.particle_type.iter().map(|m| m.code() as i32).collect();
    let mut written = Vec::new();
    for t in (0..scene.header.frames).step_by(every.max(1)) {
        let points = crate::triples(scene.frame(t));
        let path = out_dir.join(format!("{name}_{t:04}.vtk"));
        points_file(
            &path,
            &points,
            Some(("material", &material)),
            &format!("{name} frame {t} (0 water, 1 sand, 2 snow)"),
        )?;
        written.push(path);
    }
    if !scene.obstacle_surface.is_empty() {
        let path = out_dir.join(format!("{name}_obstacles.vtk"));
        points_file(
            &path,
            &scene.obstacle_surface,
            None,
            &format!("{name} obstacle surface samples"),
        )?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_written_as_binary_vtk_with_the_positions_and_materials() {
        let tmp = tempfile::tempdir().unwrap();
        let mut scene = crate::synthetic::damped_fall_scene(0, 7, 5, "test");
        scene.obstacle_surface = vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]];
        let files = export_vtk(&scene, "s", tmp.path(), 2).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into())
            .collect();
        assert_eq!(names, ["s_0000.vtk", "s_0002.vtk", "s_0004.vtk", "s_obstacles.vtk"]);

        let bytes = std::fs::read(&files[1]).unwrap();
        let header = b"# vtk DataFile Version 3.0\ns frame 2 (0 water, 1 sand, 2 snow)\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS 7 float\n";
        assert!(bytes.starts_with(header));
        let body = &bytes[header.len()..];
        let floats: Vec<f32> = body[..7 * 12]
            .chunks_exact(4)
            .map(|b| f32::from_be_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(floats, scene.frame(2));
        let rest = &body[7 * 12..];
        assert!(rest.starts_with(b"\nCELLS 7 14\n"));
        let tail = b"\nPOINT_DATA 7\nSCALARS material int 1\nLOOKUP_TABLE default\n";
        let at = rest.windows(tail.len()).position(|w| w == tail).expect("point data");
        let codes: Vec<i32> = rest[at + tail.len()..at + tail.len() + 28]
            .chunks_exact(4)
            .map(|b| i32::from_be_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(
            codes,
            scene.particle_type.iter().map(|m| m.code() as i32).collect::<Vec<_>>()
        );
        assert!(
            std::fs::read(&files[3])
                .unwrap()
                .windows(14)
                .any(|w| w == b"POINTS 2 float")
        );
    }
}
