//! `harness dataset` end to end on tiny scenes: files that h5py reads back, resumption after a
//! kill, and clear errors for bad input.

mod common;

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::Stdio;

use common::*;
use dataset::{Manifest, Scene};

#[test]
fn generated_scenes_read_back_identically_in_h5py() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(tmp.path(), "tiny.toml", TINY);
    let out = tmp.path().join("data");
    let o = dataset(&config, &out, 2);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = Manifest::read(&out).unwrap();
    assert_eq!((m.train.len(), m.valid.len(), m.test.len()), (3, 1, 1));
    assert!(m.stats.velocity.std.iter().all(|&s| s > 0.0));

    let path = out.join(&m.train[1]);
    let scene = Scene::read(&path).unwrap();
    assert_eq!(scene.header.frames, 5);
    assert_eq!(scene.obstacles.len(), 2);
    assert!(!scene.normal_grid.is_empty());
    let script = r#"
import sys, json, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
p = f["positions"]
print(json.dumps({
    "shape": list(p.shape), "compression": p.compression, "shuffle": bool(p.shuffle),
    "positions": p[...].astype(np.float64).ravel().tolist(),
    "types": f["particle_type"][...].tolist(), "substeps": f["substeps"][...].tolist(),
    "kinds": f["obstacles/kind"][...].tolist(), "rotation": f["obstacles/rotation"][...].ravel().tolist(),
    "cells": f["obstacle_normals/cells"][...].ravel().tolist(), "normals": f["obstacle_normals/normals"][...].ravel().tolist(),
    "surface": f["obstacle_surface/points"][...].astype(np.float64).ravel().tolist(),
    "dx": float(f.attrs["dx"]), "split": str(f.attrs["split"]), "config": str(f.attrs["config"]),
    "water_density": float(f["materials"][list(f["materials"].keys())[0]].attrs["density"]),
}))
"#;
    let v = python_json(script, &path);
    assert_eq!(v["shape"], serde_json::json!([5, scene.header.particles, 3]));
    assert_eq!(v["compression"], "gzip");
    assert_eq!(v["shuffle"], true);
    let floats = |k: &str| {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect::<Vec<f32>>()
    };
    let ints = |k: &str| {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_i64().unwrap())
            .collect::<Vec<i64>>()
    };
    assert_eq!(floats("positions"), scene.positions);
    assert_eq!(
        ints("types"),
        scene.particle_type.iter().map(|m| m.code() as i64).collect::<Vec<_>>()
    );
    assert_eq!(
        ints("substeps"),
        scene.substeps.iter().map(|&s| s as i64).collect::<Vec<_>>()
    );
    assert_eq!(
        ints("kinds"),
        scene.obstacles.iter().map(|o| o.kind.code() as i64).collect::<Vec<_>>()
    );
    assert_eq!(
        floats("rotation"),
        scene
            .obstacles
            .iter()
            .flat_map(|o| o.rotation.into_iter().flatten())
            .collect::<Vec<_>>()
    );
    assert_eq!(
        ints("cells"),
        scene
            .normal_grid
            .cells
            .iter()
            .flatten()
            .map(|&c| c as i64)
            .collect::<Vec<_>>()
    );
    assert_eq!(
        floats("normals"),
        scene.normal_grid.normals.iter().flatten().copied().collect::<Vec<_>>()
    );
    assert!(
        scene.obstacle_surface.len() > scene.normal_grid.len(),
        "several surface samples per normal cell"
    );
    assert_eq!(
        floats("surface"),
        scene.obstacle_surface.iter().flatten().copied().collect::<Vec<_>>()
    );
    assert_eq!(v["dx"].as_f64().unwrap() as f32, scene.header.dx);
    assert_eq!(v["split"], "train");
    assert_eq!(v["config"].as_str().unwrap(), TINY);
    assert!(v["water_density"].as_f64().unwrap() > 0.0);

    // The same seed gives the same data, whatever the number of workers.
    let again = tmp.path().join("again");
    let o = dataset(&config, &again, 1);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(scenes_of(&out), scenes_of(&again));

    // Groups of random shapes give scenes of several particle counts, which LagrangeBench
    // cannot batch: the export says so and what to do.
    let counts: std::collections::BTreeSet<usize> = scenes_of(&out).iter().map(|s| s.header.particles).collect();
    let lb = tmp.path().join("lb");
    let o = export("lagrangebench", &out, &lb);
    if counts.len() > 1 {
        let err = stderr(&o);
        assert!(
            !o.status.success() && err.contains("one particle count") && err.contains("group_shape"),
            "{err}"
        );
    } else {
        assert!(o.status.success(), "{}", stderr(&o));
    }

    // The GNS layout takes a particle count per trajectory: read as its loader reads it
    // (geoelements/gns data_loader.load_npz_data), with its codes (3 kinematic).
    let gns = tmp.path().join("gns");
    let o = export("gns", &out, &gns);
    assert!(o.status.success(), "{}", stderr(&o));
    let check = r#"
import sys, json, numpy as np
d = sys.argv[1]
meta = json.load(open(d + "/metadata.json"))
with np.load(d + "/train.npz", allow_pickle=True) as f:
    data = [item for _, item in f.items()]
out = []
for positions, types in data:
    kin = types == 3
    out.append({"shape": list(positions.shape), "types": sorted(set(int(t) for t in types)),
                "static": bool(np.all(positions[:, kin] == positions[0, kin])), "kinematic": int(kin.sum()),
                "last": positions[-1, ~kin].ravel().tolist()})
print(json.dumps({"trajectories": out, "dim": meta["dim"], "sequence_length": meta["sequence_length"],
                  "radius": meta["default_connectivity_radius"], "keys": sorted(meta)}))
"#;
    let v = python_json(check, &gns);
    let trajectories = v["trajectories"].as_array().unwrap();
    assert_eq!(trajectories.len(), 3);
    let scenes = scenes_of(&out);
    for (t, scene) in trajectories.iter().zip(&scenes) {
        let kinematic = t["kinematic"].as_u64().unwrap() as usize;
        assert!(kinematic > 0, "the obstacles are exported as kinematic particles");
        assert_eq!(
            t["shape"],
            serde_json::json!([5, scene.header.particles + kinematic, 3])
        );
        assert_eq!(t["static"], true, "obstacle particles never move");
        // Streamed one trajectory at a time: each entry is its own scene's, bit for bit.
        let last: Vec<f32> = t["last"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(last, scene.frame(scene.header.frames - 1));
        let types: Vec<i64> = t["types"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_i64().unwrap())
            .collect();
        assert!(types.iter().all(|x| [3, 5, 6, 7].contains(x)), "{types:?}");
    }
    // GNS's rollout predicts sequence_length - 6 frames against positions[6:]: its
    // sequence_length is the number of frames (its docs/gns_data.md), not DeepMind's frames - 1.
    assert_eq!((v["dim"].as_u64(), v["sequence_length"].as_u64()), (Some(3), Some(5)));
    assert_eq!(v["radius"], 0.015);
    for key in ["acc_mean", "acc_std", "bounds", "dt", "vel_mean", "vel_std"] {
        assert!(
            v["keys"].as_array().unwrap().iter().any(|k| k == key),
            "metadata has {key}"
        );
    }
}

#[test]
fn a_lagrangebench_export_follows_its_loaders_rules() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(tmp.path(), "cubes.toml", &format!("{TINY}group_shape = \"cube\"\n"));
    let out = tmp.path().join("data");
    let o = dataset(&config, &out, 2);
    assert!(o.status.success(), "{}", stderr(&o));
    let lb = tmp.path().join("lb");
    let o = export("lagrangebench", &out, &lb);
    assert!(o.status.success(), "{}", stderr(&o));
    // Read as LagrangeBench reads it (h5py and its metadata keys), checked against its rules:
    // one particle count everywhere, walls only as type 1 and never moving, free materials on
    // codes it does not hold kinematic (not 1, 2 or -1), dx the particle spacing, statistics
    // as a recomputation over the training frames gives them.
    let check = r#"
import sys, json, h5py, numpy as np
d = sys.argv[1]
meta = json.load(open(d + "/metadata.json"))
shapes, types, static, vels = set(), set(), True, []
first, worst, neighbours = [], [], []
for split in ("train", "valid", "test"):
    with h5py.File(f"{d}/{split}.h5", "r") as f:
        for k in f.keys():
            pos, t = f[k]["position"][()], f[k]["particle_type"][()]
            shapes.add(pos.shape[1:])
            types |= set(int(x) for x in np.unique(t))
            wall = t == 1
            static &= bool(np.all(pos[:, wall] == pos[0, wall]))
            if split == "train":
                vels.append((pos[1:] - pos[:-1])[:, ~wall].reshape(-1, 3))
            # jax-md's cell list: floor(extent / radius) cells an axis, the densest one's count.
            lo, hi = np.array(meta["bounds"]).T
            cells = np.floor((hi - lo) / meta["default_connectivity_radius"]).astype(int)
            c = np.clip(np.floor((pos - lo) / ((hi - lo) / cells)).astype(int), 0, cells - 1)
            key = (c[..., 0] * cells[1] + c[..., 1]) * cells[2] + c[..., 2]
            densest = [np.bincount(frame).max() for frame in key]
            first.append(densest[0]); worst.append(max(densest))
            d2 = ((pos[0][:, None] - pos[0][None]) ** 2).sum(-1)
            neighbours.append((d2 < meta["default_connectivity_radius"] ** 2).sum() / len(pos[0]))
v = np.concatenate(vels)
print(json.dumps({"shapes": [list(s) for s in shapes], "types": sorted(types), "static": static,
    "max": meta["num_particles_max"], "obstacles": meta["obstacle_particles"], "dx": meta["dx"],
    "grid_dx": meta["mpm_grid_dx"], "radius": meta["default_connectivity_radius"],
    "vel_std": meta["vel_std"], "vel_std_recomputed": v.std(axis=0).tolist(),
    "trajs": [meta["num_trajs_train"], meta["num_trajs_valid"], meta["num_trajs_test"]],
    "neighbour_list": meta["neighbour_list"], "cells": cells.tolist(),
    "occupancy": [int(max(first)), int(max(worst))], "neighbours": float(np.mean(neighbours))}))
"#;
    let v = python_json(check, &lb);
    let shapes = v["shapes"].as_array().unwrap();
    assert_eq!(shapes.len(), 1, "one particle count: {shapes:?}");
    assert_eq!(shapes[0][0], v["max"]);
    assert!(
        v["obstacles"].as_u64().unwrap() > 0,
        "the obstacles are exported as particles"
    );
    let types: Vec<i64> = v["types"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_i64().unwrap())
        .collect();
    assert!(
        types.contains(&1) && types.iter().all(|t| [0, 1, 4, 5].contains(t)),
        "{types:?}"
    );
    assert_eq!(v["static"], true, "wall particles never move");
    let (dx, grid) = (v["dx"].as_f64().unwrap(), v["grid_dx"].as_f64().unwrap());
    assert!(
        (dx - grid / 2.0).abs() < 1e-9,
        "8 particles a cell: spacing dx / 2 ({dx} vs {grid})"
    );
    assert_eq!(v["radius"], 0.015);
    assert_eq!(v["trajs"], serde_json::json!([3, 1, 1]));
    // The neighbour-list estimate, recomputed from the exported positions.
    let n = &v["neighbour_list"];
    assert_eq!(n["cells"], v["cells"]);
    assert_eq!(
        [&n["first_frame_occupancy"], &n["worst_occupancy"]],
        [&v["occupancy"][0], &v["occupancy"][1]]
    );
    let mean = |x: &serde_json::Value| x.as_f64().unwrap();
    assert!((mean(&n["mean_neighbours"]) - mean(&v["neighbours"])).abs() < 1e-3 * mean(&v["neighbours"]));
    let cells: u64 = n["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .product();
    let worst = n["worst_occupancy"].as_u64().unwrap() as usize;
    assert_eq!(
        n["worst_bytes"].as_u64().unwrap(),
        dataset::export::list_bytes(cells, worst)
    );
    // A radius under the particle spacing leaves every particle alone: refused.
    let o = harness(&[
        "export",
        "--dataset",
        out.to_str().unwrap(),
        "--out",
        tmp.path().join("lb-small").to_str().unwrap(),
        "--radius",
        "0.001",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("under the particle spacing"),
        "{}",
        stderr(&o)
    );
    for k in 0..3 {
        // A component no training particle moves along (these cubes fall straight for all 5
        // frames) has its deviation set to 1, not 0, which would divide (`RunningStats::finish`).
        let recomputed = v["vel_std_recomputed"][k].as_f64().unwrap();
        let (a, b) = (
            v["vel_std"][k].as_f64().unwrap(),
            if recomputed > 0.0 { recomputed } else { 1.0 },
        );
        assert!(
            (a - b).abs() <= 1e-3 * b.abs().max(1e-12),
            "vel_std[{k}] {a} against {b} recomputed"
        );
    }
}

#[test]
fn an_interrupted_generation_resumes_and_completes_with_the_same_data() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(tmp.path(), "tiny.toml", TINY);
    let reference = tmp.path().join("reference");
    let o = dataset(&config, &reference, 1);
    assert!(o.status.success(), "{}", stderr(&o));

    // Kill the run (parent and its worker) as soon as the first scene is reported done.
    let out = tmp.path().join("interrupted");
    let mut child = dataset_command(&config, &out, 1)
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let pid = child.id() as i32;
    let lines = BufReader::new(child.stderr.take().unwrap()).lines();
    for line in lines.map_while(Result::ok) {
        if line.contains("scene train/0") {
            // SAFETY: signalling the process group we created.
            unsafe { libc::kill(-pid, libc::SIGKILL) };
            break;
        }
    }
    let _ = child.wait();
    assert!(
        !out.join("manifest.json").exists(),
        "the run finished before it was killed"
    );
    assert!(out.join("train/00000.h5").exists());

    let o = dataset(&config, &out, 1);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("already there"), "{err}");
    assert!(
        !err.contains("scene train/0:"),
        "the finished scene was generated again: {err}"
    );
    assert_eq!(scenes_of(&out), scenes_of(&reference));

    // A scene made by another solver revision, with the same config text (a default changed in
    // the code), is made again.
    let script = "import h5py, sys, json\nwith h5py.File(sys.argv[1], 'r+') as f:\n    \
                  f.attrs['generator_version'] = 'hgbench-generator 0.1.0'\nprint(json.dumps(0))";
    python_json(script, &out.join("train/00000.h5"));
    let o = dataset(&config, &out, 1);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("scene train/0:"),
        "a scene of another solver revision was kept: {}",
        stderr(&o)
    );
    assert_eq!(scenes_of(&out), scenes_of(&reference));
}

#[test]
fn bad_configs_are_named_with_the_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");

    let typo = write_config(tmp.path(), "typo.toml", &TINY.replace("groups = 1", "grups = 1"));
    let o = dataset(&typo, &out, 1);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("typo.toml") && err.contains("grups") && err.contains("line"),
        "{err}"
    );

    let malformed = write_config(tmp.path(), "malformed.toml", "name = \"x\"\nseed = [\n");
    let err = stderr(&dataset(&malformed, &out, 1));
    assert!(err.contains("malformed.toml") && err.contains("line"), "{err}");

    let missing = stderr(&dataset(&tmp.path().join("nope.toml"), &out, 1));
    assert!(missing.contains("nope.toml"), "{missing}");

    let crowded = TINY.replace("groups = 1", "groups = 12\ngroup_size = 0.45\nmax_tries = 20");
    let crowded = write_config(tmp.path(), "crowded.toml", &crowded);
    let o = dataset(&crowded, &tmp.path().join("crowded"), 1);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("crowded.toml") && err.contains("could not place particle group"),
        "{err}"
    );
    // That start made no scene: the corrected config goes ahead in the same folder.
    let fixed = write_config(tmp.path(), "fixed.toml", TINY);
    let o = dataset(&fixed, &tmp.path().join("crowded"), 1);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_folder_of_another_config_and_a_truncated_scene_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(
        tmp.path(),
        "tiny.toml",
        &TINY
            .replace("train = 3", "train = 1")
            .replace("valid = 1", "valid = 0")
            .replace("test = 1", "test = 0"),
    );
    let out = tmp.path().join("data");
    let o = dataset(&config, &out, 1);
    assert!(o.status.success(), "{}", stderr(&o));

    let other = write_config(tmp.path(), "other.toml", &TINY.replace("seed = 11", "seed = 12"));
    let err = stderr(&dataset(&other, &out, 1));
    assert!(err.contains("another config") && err.contains("other.toml"), "{err}");

    let scene = out.join("train/00000.h5");
    let bytes = std::fs::read(&scene).unwrap();
    let cut = tmp.path().join("cut.h5");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = harness(&["inspect", cut.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("cut.h5") && err.contains("truncated"), "{err}");
}
