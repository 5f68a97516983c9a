//! Small-scene regression checks: a tiny fixed dataset is simulated, a tiny HGN is measured
//! untrained and trained on it, and the numbers are compared with `reference/small_scene.csv`
//! within each row's tolerance. The MPM is bit-reproducible on one thread of one CPU, so its
//! rows are tight (another CPU rounds its vector code differently); training compounds float
//! differences between CPUs, so its rows are looser. A change
//! that breaks the physics, the features or the networks moves these numbers.

use std::path::{Path, PathBuf};

use dataset::config::{DatasetConfig, SceneId};
use dataset::config_file::ConfigFile;
use dataset::{Scene, Split};
use models::metrics::{one_step_mse, rollout_mse};
use models::rollout::rollout;
use models::trajectory::{BlowUpLimits, EvalScene};
use models::{LearnedSimulator, ModelConfig, Normaliser};
use regression::{Quantity, compare, read_reference, write_reference};
use train::TrainConfig;

fn here(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn q(name: &str, value: f64, rel_tolerance: f64) -> Quantity {
    Quantity {
        name: name.into(),
        value,
        rel_tolerance,
    }
}

fn last_frame_numbers(scene: &Scene) -> (f64, f64) {
    let n = scene.header.particles;
    let (last, before) = (
        scene.frame(scene.header.frames - 1),
        scene.frame(scene.header.frames - 2),
    );
    let centroid_y = last.chunks_exact(3).map(|p| p[1] as f64).sum::<f64>() / n as f64;
    let speed = last
        .chunks_exact(3)
        .zip(before.chunks_exact(3))
        .map(|(a, b)| (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>().sqrt())
        .sum::<f64>()
        / n as f64;
    (centroid_y, speed)
}

/// Per material at the last frame, so a change says what moved: the centroid, the spread (RMS
/// horizontal distance from the centroid), the highest particle, and the deepest particle inside
/// an obstacle or past a wall, in cells (0 while the boundaries hold).
fn per_material(scene: &Scene, name: &str) -> Vec<Quantity> {
    let solids: Vec<generator::shapes::Solid> = scene
        .obstacles
        .iter()
        .map(|&r| generator::shapes::Solid::new(r))
        .collect();
    let dx = scene.header.dx as f64;
    let last: Vec<[f32; 3]> = dataset::triples(scene.frame(scene.header.frames - 1));
    let mut out = Vec::new();
    for material in dataset::Material::ALL {
        let points: Vec<[f32; 3]> = last
            .iter()
            .zip(&scene.particle_type)
            .filter(|(_, m)| **m == material)
            .map(|(p, _)| *p)
            .collect();
        if points.is_empty() {
            continue;
        }
        let n = points.len() as f64;
        let c: [f64; 3] = std::array::from_fn(|k| points.iter().map(|p| p[k] as f64).sum::<f64>() / n);
        let spread = (points
            .iter()
            .map(|p| (p[0] as f64 - c[0]).powi(2) + (p[2] as f64 - c[2]).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let top = points.iter().map(|p| p[1] as f64).fold(f64::MIN, f64::max);
        let depth = |p: &[f32; 3]| {
            let wall = p.iter().map(|&v| (-v).max(v - 1.0)).fold(f32::MIN, f32::max);
            solids.iter().map(|s| -s.distance(*p)).fold(wall, f32::max)
        };
        let deepest = points.iter().map(depth).fold(0.0f32, f32::max) as f64 / dx;
        let key = |what: &str| format!("dataset.{name}.{}.{what}", material.name());
        for (k, v) in c.iter().enumerate() {
            out.push(q(&key(&format!("centroid_{}", ["x", "y", "z"][k])), *v, 1e-4));
        }
        out.push(q(&key("spread"), spread, 1e-3));
        out.push(q(&key("top"), top, 1e-3));
        // Rounded to a thousandth of a cell: the projection leaves rounding-level depths.
        out.push(q(&key("deepest_cells"), (deepest * 1e3).round() / 1e3, 0.05));
    }
    out
}

#[test]
fn the_tiny_scene_and_model_reproduce_the_reference_table() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let (config, text) = DatasetConfig::load(&here("configs/tiny-dataset.toml")).unwrap();
    let ids = [
        SceneId {
            split: Split::Train,
            index: 0,
        },
        SceneId {
            split: Split::Valid,
            index: 0,
        },
    ];
    let mut measured = Vec::new();
    for id in ids {
        let scene = generator::generate::generate_scene(&config, &text, id, |_| {}).unwrap();
        let (centroid_y, speed) = last_frame_numbers(&scene);
        let name = format!("{}{}", id.split.name(), id.index);
        measured.push(q(
            &format!("dataset.{name}.particles"),
            scene.header.particles as f64,
            0.0,
        ));
        measured.push(q(
            &format!("dataset.{name}.substeps"),
            scene.substeps.iter().map(|&s| s as f64).sum(),
            0.0,
        ));
        // 1e-4, not tighter: Taichi's vector code rounds differently on another CPU (the same code
        // moved train0's last centroid by 1.05e-5 of itself, 4e-7 m or 3e-5 dx, on a Zen 4 host
        // against the AMX host that blessed it); a changed law moves it by percents.
        measured.push(q(&format!("dataset.{name}.last_centroid_y"), centroid_y, 1e-4));
        measured.push(q(&format!("dataset.{name}.last_mean_speed"), speed, 1e-4));
        measured.extend(per_material(&scene, &name));
        scene.write(&data.join(id.relative_path())).unwrap();
    }
    let manifest = generator::pool::manifest_of(
        &config,
        &text,
        &data,
        vec![Split::Train.scene_path(0)],
        vec![Split::Valid.scene_path(0)],
        vec![],
    )
    .unwrap();
    manifest.write(&data).unwrap();
    measured.push(q("dataset.stats.velocity_std_y", manifest.stats.velocity.std[1], 1e-4));

    models::runtime::set_threads(1);
    let model_config = ModelConfig::load(&here("configs/tiny-model.toml")).unwrap();
    let budget = TrainConfig::load(&here("configs/tiny-train.toml")).unwrap();
    let valid = EvalScene::of(Scene::read(&data.join(&manifest.valid[0])).unwrap());
    let m = model_config.history;
    tch::manual_seed(0);
    let untrained = LearnedSimulator::new(
        model_config.clone(),
        Normaliser::from_stats(&manifest.stats),
        models::Device::Cpu,
    );
    measured.push(q(
        "model.untrained.one_step_mse",
        one_step_mse(&untrained, &valid, 1),
        1e-3,
    ));

    let run = dir.path().join("run");
    let opts = train::TrainOptions {
        device: models::Device::Cpu,
        progress: false,
        stop_after: None,
        check_memory: false,
    };
    train::train(model_config, budget, &data, &run, &opts).unwrap();
    let trained = LearnedSimulator::load(&run.join("last"), models::Device::Cpu).unwrap();
    measured.push(q("model.trained.one_step_mse", one_step_mse(&trained, &valid, 1), 0.05));
    let r = rollout(
        &trained,
        &valid.statics,
        &valid.window(m, m),
        valid.frames,
        BlowUpLimits::default(),
    );
    assert!(r.blow_up.is_none(), "the tiny rollout blew up: {:?}", r.blow_up);
    measured.push(q("model.trained.rollout_mse", rollout_mse(&r, &valid, m + 1), 0.2));

    let reference_path = here("reference/small_scene.csv");
    if std::env::var_os("HGBENCH_BLESS").is_some() {
        write_reference(&reference_path, &measured).unwrap();
        eprintln!("wrote {} (HGBENCH_BLESS)", reference_path.display());
        return;
    }
    let reference = read_reference(&reference_path).unwrap();
    let bad = compare(&measured, &reference);
    assert!(
        bad.is_empty(),
        "{} of {} quantities moved from {} (rerun with HGBENCH_BLESS=1 only for a deliberate change):\n{}",
        bad.len(),
        measured.len(),
        reference_path.display(),
        bad.join("\n")
    );
}
