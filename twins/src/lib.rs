//! `harness predictability`: the twins of a split's scenes, simulated by the generator and
//! scored by `eval::predictability`, saved after each twin (a rerun resumes).

use anyhow::{Context, Result};
use commands::PredictabilityArgs;
use eval::predictability::{Predictability, metres, score_twin};

pub fn predictability(args: &PredictabilityArgs) -> Result<()> {
    let manifest = dataset::Manifest::read(&args.dataset)?;
    args.check(manifest.dx as f64)?;
    let split = args.split;
    let path = args.results(&manifest.name);
    let mut record = Predictability::load_or_new(&path, &manifest.name, split.name())?;
    let scenes: Vec<_> = manifest.split(split).iter().take(args.scenes).collect();
    anyhow::ensure!(
        !scenes.is_empty(),
        "{}: no {} scenes",
        args.dataset.display(),
        split.name()
    );
    for (i, rel) in scenes.iter().enumerate() {
        let file = args.dataset.join(rel);
        let scene = dataset::Scene::read(&file)?;
        anyhow::ensure!(
            args.given + 1 < scene.header.frames,
            "--given {}: {} has {} frames, none left to score",
            args.given,
            file.display(),
            scene.header.frames
        );
        let truth = models::trajectory::EvalScene::of(scene.clone());
        for &d in &args.displacements {
            if record.has(&truth.name, d, args.seed, args.given) {
                continue;
            }
            let start = std::time::Instant::now();
            let twin = generator::twin::perturbed_twin(&scene, d as f32, args.seed)
                .with_context(|| format!("{}: its twin", file.display()))?;
            let t = score_twin(&truth, twin, args.given, d, args.seed);
            eprintln!(
                "scene {} of {} ({}), displacement {} m: twin MSE {:.3e} m^2, ballistic {:.3e} ({:.0} s)",
                i + 1,
                scenes.len(),
                truth.name,
                metres(d),
                t.mse,
                t.ballistic_mse,
                start.elapsed().as_secs_f64()
            );
            record.twins.push(t);
            record.save(&path, false)?;
        }
    }
    generator::driver::shutdown()?;
    record.save(&path, true)?;
    println!("{}", record.markdown());
    Ok(())
}
