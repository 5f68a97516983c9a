//! Checkpoints: a reloaded model rolls out as the saved one; bad files and configs named.

mod common;

use std::path::Path;

use common::torch_rng;
use models::checkpoint::{self, CheckpointError};
use models::rollout::rollout;
use models::trajectory::BlowUpLimits;
use models::{Architecture, LearnedSimulator, Normaliser, SceneStatics};
use tch::Device;

#[test]
fn a_saved_and_reloaded_model_rolls_out_identically() {
    let _rng = torch_rng();
    let tmp = tempfile::tempdir().unwrap();
    let scene = common::damped_fall_scene(3, 120, 20, "valid");
    for arch in [Architecture::Hgn, Architecture::Gns] {
        tch::manual_seed(4);
        let stats = {
            let (v, a) = dataset::stats::scene_stats(&scene);
            dataset::NormalisationStats {
                velocity: v.finish(),
                acceleration: a.finish(),
            }
        };
        let model = LearnedSimulator::new(common::small_model(arch), Normaliser::from_stats(&stats), Device::Cpu);
        let meta = checkpoint::CheckpointMeta {
            format: checkpoint::FORMAT.into(),
            model: model.config.clone(),
            normaliser: model.normaliser,
            step: 0,
        };
        let stem = tmp.path().join(format!("{arch:?}"));
        checkpoint::save(&model.vs, &meta, &stem).unwrap();
        let loaded = LearnedSimulator::load(&stem, Device::Cpu).unwrap();
        let statics = SceneStatics::of(&scene);
        let m = model.config.history;
        let init: Vec<&[f32]> = (0..=m).map(|t| scene.frame(t)).collect();
        let a = rollout(&model, &statics, &init, 20, BlowUpLimits::default());
        let b = rollout(&loaded, &statics, &init, 20, BlowUpLimits::default());
        assert_eq!(a.frames, 20);
        assert_eq!(a.positions, b.positions, "{arch:?}");
    }
}

#[test]
fn bad_checkpoints_and_mismatched_configs_give_clear_errors() {
    let _rng = torch_rng();
    let tmp = tempfile::tempdir().unwrap();
    let model = LearnedSimulator::new(
        common::small_model(Architecture::Hgn),
        Normaliser::identity(),
        Device::Cpu,
    );
    let meta = checkpoint::CheckpointMeta {
        format: checkpoint::FORMAT.into(),
        model: model.config.clone(),
        normaliser: model.normaliser,
        step: 0,
    };
    let stem = tmp.path().join("model");
    checkpoint::save(&model.vs, &meta, &stem).unwrap();
    let err = |stem: &Path| LearnedSimulator::load(stem, Device::Cpu).err().expect("load must fail");

    let e = err(&tmp.path().join("nothing"));
    assert!(
        matches!(e, CheckpointError::Missing { .. }) && e.to_string().contains("nothing.json"),
        "{e}"
    );

    // A config whose latent width differs from the weights'.
    let mut other = meta.clone();
    other.model.latent = 48;
    std::fs::write(checkpoint::meta_path(&stem), serde_json::to_string(&other).unwrap()).unwrap();
    let e = err(&stem);
    assert!(matches!(e, CheckpointError::Mismatch { .. }), "{e}");
    assert!(
        e.to_string().contains("do not match the model config") && e.to_string().contains("48]"),
        "{e}"
    );

    // A config of another architecture: other tensor names.
    other.model = common::small_model(Architecture::Gns);
    std::fs::write(checkpoint::meta_path(&stem), serde_json::to_string(&other).unwrap()).unwrap();
    assert!(err(&stem).to_string().contains("tensors missing"), "{}", err(&stem));

    // Not JSON, and truncated weights.
    std::fs::write(checkpoint::meta_path(&stem), "{ not json").unwrap();
    assert!(matches!(err(&stem), CheckpointError::Meta { .. }));
    std::fs::write(checkpoint::meta_path(&stem), serde_json::to_string(&meta).unwrap()).unwrap();
    let w = checkpoint::weights_path(&stem);
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    let e = err(&stem);
    assert!(
        matches!(e, CheckpointError::Weights { .. }) && e.to_string().contains("model.safetensors"),
        "{e}"
    );
}
