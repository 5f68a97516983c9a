//! `harness loss-gap`: on the same training frames, the evaluation's one-step error beside the
//! training loss without noise or jitter (equal by construction), with HGN's grid jitter, with
//! the input noise, and with both, as CSV on stdout and their means on stderr.

use std::path::Path;

use dataset::config_file::ConfigFile;
use models::metrics::mean;
use models::trajectory::EvalScene;
use train::LossGap;

/// The first `scenes` training scenes of `dataset`, every `stride`-th frame, with `budget`'s
/// noise and seed.
pub fn print(model: &Path, budget: &Path, dataset: &Path, scenes: usize, stride: usize) -> anyhow::Result<()> {
    let model = models::LearnedSimulator::load(model, models::Device::Cpu)?;
    let budget = train::TrainConfig::load(budget)?;
    let manifest = dataset::Manifest::read(dataset)?;
    println!("scene,frame,evaluation,plain,jitter,noise,both");
    let mut rows = Vec::new();
    for rel in manifest.train.iter().take(scenes) {
        let scene = EvalScene::of(dataset::Scene::read(&dataset.join(rel))?);
        for g in train::loss_gap(&model, &scene, stride, budget.noise_std, budget.seed) {
            println!(
                "{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e}",
                scene.name, g.frame, g.evaluation, g.plain, g.jitter, g.noise, g.both
            );
            rows.push(g);
        }
    }
    let of = |f: fn(&LossGap) -> f64| mean(&rows.iter().map(f).collect::<Vec<_>>());
    eprintln!(
        "{} frames: evaluation {:.4e}, plain loss {:.4e}, with jitter {:.4e}, with noise {:.4e}, with both {:.4e}",
        rows.len(),
        of(|g| g.evaluation),
        of(|g| g.plain),
        of(|g| g.jitter),
        of(|g| g.noise),
        of(|g| g.both)
    );
    Ok(())
}
