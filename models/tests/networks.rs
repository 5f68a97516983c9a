//! Invariances of the networks, on synthetic scenes.

mod common;

use dataset::NormalisationStats;
use dataset::stats::scene_stats;
use models::{Architecture, History, LearnedSimulator, Normaliser, SceneStatics};
use tch::Device;

fn setup(architecture: Architecture) -> (LearnedSimulator, SceneStatics, History) {
    tch::manual_seed(11);
    let scene = common::damped_fall_scene(0, 400, 8, "train");
    let (v, a) = scene_stats(&scene);
    let stats = NormalisationStats {
        velocity: v.finish(),
        acceleration: a.finish(),
    };
    let config = common::small_model(architecture);
    let m = config.history;
    let model = LearnedSimulator::new(config, Normaliser::from_stats(&stats), Device::Cpu);
    let frames: Vec<&[f32]> = (2..=2 + m).map(|t| scene.frame(t)).collect();
    (model, SceneStatics::of(&scene), History::from_frames(&frames))
}

fn close(a: [f32; 3], b: [f32; 3], scale: f32) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() <= 1e-4 * scale)
}

fn scale_of(a: &[[f32; 3]]) -> f32 {
    a.iter().flatten().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-12)
}

#[test]
fn permuting_particles_permutes_predictions_and_nothing_else() {
    for arch in [Architecture::Hgn, Architecture::Gns] {
        let (model, statics, history) = setup(arch);
        let n = history.particles();
        let a = model.accelerations(&statics, &history, None);
        // A permutation that moves every particle: reverse, then rotate by a third.
        let perm: Vec<usize> = (0..n).map(|j| (n - 1 - j + n / 3) % n).collect();
        let m = history.steps;
        let permuted = History {
            positions: perm.iter().map(|&i| history.positions[i]).collect(),
            velocities: perm
                .iter()
                .flat_map(|&i| history.velocities[i * m..(i + 1) * m].to_vec())
                .collect(),
            steps: m,
        };
        let pstatics = SceneStatics {
            types: perm.iter().map(|&i| statics.types[i]).collect(),
            ..statics.clone()
        };
        let b = model.accelerations(&pstatics, &permuted, None);
        let s = scale_of(&a);
        for (j, &i) in perm.iter().enumerate() {
            assert!(
                close(b[j], a[i], s),
                "{arch:?}: particle {i} -> {j}: {:?} vs {:?}",
                b[j],
                a[i]
            );
        }
    }
}

#[test]
fn shifting_a_scene_by_whole_finest_cells_leaves_hgn_predictions_unchanged() {
    let (model, statics, history) = setup(Architecture::Hgn);
    let a = model.accelerations(&statics, &history, None);
    let r = model.config.radius;
    for cells in [[1i32, 0, 0], [3, -2, 5], [-40, 17, 200]] {
        let d: [f32; 3] = cells.map(|c| c as f32 * r);
        let shifted = History {
            positions: history
                .positions
                .iter()
                .map(|p| std::array::from_fn(|k| p[k] + d[k]))
                .collect(),
            ..history.clone()
        };
        let sstatics = SceneStatics {
            domain_min: std::array::from_fn(|k| statics.domain_min[k] + d[k]),
            domain_max: std::array::from_fn(|k| statics.domain_max[k] + d[k]),
            ..statics.clone()
        };
        let b = model.accelerations(&sstatics, &shifted, None);
        let s = scale_of(&a);
        // f32 positions 200 cells away keep ~1e-6 of a cell: allow a little more than round-off.
        for i in 0..a.len() {
            assert!(
                (0..3).all(|k| (a[i][k] - b[i][k]).abs() <= 2e-3 * s),
                "shift {cells:?}, particle {i}: {:?} vs {:?}",
                a[i],
                b[i]
            );
        }
    }
}

#[test]
fn a_frame_without_particles_predicts_nothing_and_one_particle_works() {
    for arch in [Architecture::Hgn, Architecture::Gns] {
        let (model, statics, history) = setup(arch);
        let empty = History {
            positions: vec![],
            velocities: vec![],
            steps: history.steps,
        };
        let none = SceneStatics {
            types: vec![],
            ..statics.clone()
        };
        assert!(model.accelerations(&none, &empty, None).is_empty());
        let m = history.steps;
        let one = History {
            positions: vec![history.positions[0]],
            velocities: history.velocities[..m].to_vec(),
            steps: m,
        };
        let single = SceneStatics {
            types: vec![statics.types[0]],
            ..statics.clone()
        };
        let a = model.accelerations(&single, &one, None);
        assert_eq!(a.len(), 1);
        assert!(a[0].iter().all(|x| x.is_finite()));
    }
}
