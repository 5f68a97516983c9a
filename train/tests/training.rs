//! Training, checkpoints, resumption and rollout on small synthetic datasets.

mod common;

use std::path::Path;

use dataset::{Manifest, Scene};
use models::checkpoint;
use models::rollout::rollout;
use models::trajectory::{BlowUpLimits, EvalScene};
use models::{Architecture, LearnedSimulator, ModelConfig, Normaliser, SceneStatics};
use rand::SeedableRng;
use tch::Device;
use train::average::WeightAverage;
use train::{EvalPlan, Example, TrainConfig, TrainError, TrainOptions, TrainingLoss, Unroll, evaluate, train};

use common::torch_rng;

fn opts() -> TrainOptions {
    TrainOptions {
        device: Device::Cpu,
        progress: false,
        stop_after: None,
        check_memory: false,
    }
}

/// One-step MSE over all frames of the (single) training scene.
fn one_step_on_training_scene(model: &LearnedSimulator, data: &Path) -> f64 {
    let m = Manifest::read(data).unwrap();
    let scene = EvalScene::of(Scene::read(&data.join(&m.train[0])).unwrap());
    evaluate(
        model,
        std::slice::from_ref(&scene),
        &[],
        EvalPlan {
            frame_stride: 1,
            rollout_frames: 12,
        },
    )
    .one_step_train
}

#[test]
fn training_on_a_tiny_scene_drives_the_one_step_loss_down_100x() {
    let _rng = torch_rng();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    common::damped_fall_dataset(&data, 1, 1, 150, 24);
    for arch in [Architecture::Hgn, Architecture::Gns] {
        let config = common::small_model(arch);
        let stats = Manifest::read(&data).unwrap().stats;
        let budget = common::budget(800);
        tch::manual_seed(budget.seed as i64); // the initial weights train() starts from
        let before = one_step_on_training_scene(
            &LearnedSimulator::new(config.clone(), Normaliser::from_stats(&stats), Device::Cpu),
            &data,
        );
        let out = tmp.path().join(format!("run-{arch:?}"));
        let outcome = train(config, budget, &data, &out, &opts()).unwrap();
        assert!(outcome.finished);
        let best = LearnedSimulator::load(&out.join("best/model"), Device::Cpu).unwrap();
        let after = one_step_on_training_scene(&best, &data);
        eprintln!(
            "{arch:?}: one-step MSE {before:.3e} -> {after:.3e} ({:.0}x)",
            before / after
        );
        assert!(
            before / after >= 100.0,
            "{arch:?}: one-step MSE {before:.3e} -> {after:.3e}, only {:.1}x",
            before / after
        );
        let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
        assert_eq!(log.lines().count(), 2, "a header and the one evaluation: {log}");
    }
}

/// A small HGN, its two-scene dataset in a temporary folder, and a budget of `steps` that
/// evaluates every 10 with input noise on (so the random streams matter).
fn small_hgn_run(steps: u64) -> (tempfile::TempDir, std::path::PathBuf, ModelConfig, TrainConfig) {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    common::damped_fall_dataset(&data, 2, 1, 80, 16);
    let mut budget = common::budget(steps);
    budget.eval_every = 10;
    budget.noise_std = 3e-4;
    (tmp, data, common::small_model(Architecture::Hgn), budget)
}

/// The two runs' last weights are equal bit for bit.
fn assert_same_last_weights(a: &Path, b: &Path) {
    assert_same_tensors(&a.join("last/model.safetensors"), &b.join("last/model.safetensors"));
}

fn assert_same_tensors(a: &Path, b: &Path) {
    let a = checkpoint::read_tensors(a).unwrap();
    let b = checkpoint::read_tensors(b).unwrap();
    assert_eq!(a.len(), b.len());
    let differ: Vec<&String> = a.keys().filter(|k| !a[*k].equal(&b[*k])).collect();
    assert!(differ.is_empty(), "{} tensors differ: {differ:?}", differ.len());
}

#[test]
fn a_run_stopped_and_resumed_ends_with_the_same_weights_as_one_that_never_stopped() {
    let plain = resumes_to_the_same_weights(0);
    let pushed = resumes_to_the_same_weights(2);
    assert!(
        plain.iter().any(|(k, w)| !w.equal(&pushed[k])),
        "pushforward changed none of the weights: the second run did not test it"
    );
}

#[test]
fn the_huber_loss_trains_as_the_mse_where_no_error_reaches_delta_and_differently_where_one_does() {
    // Huber is the squared error inside delta: with a delta beyond every error of the run it
    // must take the MSE run's steps exactly, and with a small one (errors of the untrained
    // network reach it on every frame) another path.
    let _rng = torch_rng();
    let (tmp, data, config, mse) = small_hgn_run(6);
    let with_delta = |delta: f64| TrainConfig {
        loss: TrainingLoss::Huber,
        huber_delta: Some(delta),
        ..mse.clone()
    };
    let weights = |name: &str, budget: TrainConfig| {
        let dir = tmp.path().join(name);
        tch::manual_seed(2);
        train(config.clone(), budget, &data, &dir, &opts()).unwrap();
        checkpoint::read_tensors(&dir.join("last/model.safetensors")).unwrap()
    };
    let (plain, wide, narrow) = (
        weights("mse", mse.clone()),
        weights("wide", with_delta(1e6)),
        weights("narrow", with_delta(0.05)),
    );
    assert!(
        plain.iter().all(|(k, w)| w.equal(&wide[k])),
        "a delta no error reaches changed the steps"
    );
    assert!(
        plain.iter().any(|(k, w)| !w.equal(&narrow[k])),
        "a delta of 0.05 changed nothing"
    );
}

/// The last weights of a run of 30 steps that resumed after 13. The pushforward's steps come
/// from the weights of their step: a resumed run takes the same ones.
fn resumes_to_the_same_weights(pushforward_steps: usize) -> std::collections::BTreeMap<String, tch::Tensor> {
    let _rng = torch_rng();
    let (tmp, data, config, mut budget) = small_hgn_run(30);
    budget.checkpoint_every = 7;
    budget.pushforward_steps = pushforward_steps;

    let straight = tmp.path().join("straight");
    tch::manual_seed(2);
    train(config.clone(), budget.clone(), &data, &straight, &opts()).unwrap();

    let resumed = tmp.path().join("resumed");
    tch::manual_seed(2);
    let first = train(
        config.clone(),
        budget.clone(),
        &data,
        &resumed,
        &TrainOptions {
            stop_after: Some(13),
            ..opts()
        },
    )
    .unwrap();
    assert!(!first.finished);
    assert_eq!(first.state.step, 13);
    tch::manual_seed(99); // what the process did before resuming must not matter
    let second = train(config, budget, &data, &resumed, &opts()).unwrap();
    assert!(second.finished);

    assert_same_last_weights(&straight, &resumed);
    // The logs agree on every column but the timings.
    let cols = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p.join("log.csv"))
            .unwrap()
            .lines()
            .map(|l| l.split(',').take(8).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(cols(&straight), cols(&resumed));
    assert_eq!(cols(&straight).len(), 4, "header + steps 10, 20, 30");
    checkpoint::read_tensors(&straight.join("last/model.safetensors")).unwrap()
}

#[test]
fn a_finished_run_trained_on_ends_with_the_weights_of_one_that_took_all_its_steps_at_once() {
    // The extension keeps the learning rate of every step already taken (the decay over the
    // first 20 steps, then the last rate held), so 20 steps then 10 more must be, bit for bit,
    // one run of 30 steps under that schedule. Any other change of budget is still refused.
    let _rng = torch_rng();
    let (tmp, data, config, first) = small_hgn_run(20);
    let longer = TrainConfig {
        steps: 30,
        decay_steps: Some(20),
        ..first.clone()
    };

    let straight = tmp.path().join("straight");
    tch::manual_seed(2);
    train(config.clone(), longer.clone(), &data, &straight, &opts()).unwrap();

    let extended = tmp.path().join("extended");
    tch::manual_seed(2);
    assert!(
        train(config.clone(), first.clone(), &data, &extended, &opts())
            .unwrap()
            .finished
    );
    let other = TrainConfig {
        steps: 30,
        ..first.clone()
    };
    let e = train(config.clone(), other, &data, &extended, &opts())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("decay_steps = 20"),
        "a change of schedule must be refused: {e}"
    );
    tch::manual_seed(99);
    let outcome = train(config, longer, &data, &extended, &opts()).unwrap();
    assert!(outcome.finished);
    assert_eq!(outcome.state.step, 30);

    assert_same_last_weights(&straight, &extended);
}

/// The criterion is the definition: after steps 1..=5 with averaging from step 3, the average
/// is the arithmetic mean of the weights after steps 3, 4 and 5, and before step 3 it is the
/// trained weights themselves.
#[test]
fn the_average_is_the_mean_of_the_weights_after_each_step_from_the_first_averaged_one() {
    let weights = |m: &LearnedSimulator| -> Vec<Vec<f32>> {
        let mut v: Vec<(String, tch::Tensor)> = m.vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v.iter()
            .map(|(_, t)| Vec::<f32>::try_from(t.flatten(0, -1).to_kind(tch::Kind::Float)).unwrap())
            .collect()
    };
    let trained = LearnedSimulator::new(
        common::small_model(Architecture::Hgn),
        Normaliser::identity(),
        Device::Cpu,
    );
    let mut avg = WeightAverage::new(3, &trained);
    let mut after = Vec::new();
    for step in 1..=5u64 {
        // A stand-in for an update: every weight moves by a step-dependent amount.
        tch::no_grad(|| {
            for (_, mut t) in trained.vs.variables() {
                let _ = t.g_add_scalar_(step as f64 * 0.5);
            }
        });
        avg.update(step);
        after.push(weights(&trained));
        if step < 3 {
            assert_eq!(weights(&avg.averaged), weights(&trained), "before averaging, a copy");
        }
    }
    for (k, var) in weights(&avg.averaged).iter().enumerate() {
        for (i, &got) in var.iter().enumerate() {
            let want = (after[2][k][i] + after[3][k][i] + after[4][k][i]) / 3.0;
            assert!(
                (got - want).abs() <= 1e-5 * want.abs().max(1.0),
                "{got} against the mean {want}"
            );
        }
    }
}

#[test]
fn weight_averaging_resumes_to_the_same_average_and_can_be_added_when_a_run_is_trained_on() {
    // The average is a function of the steps taken, so a run stopped at step 13 (before its
    // averaging starts at 20) and at 22 (within it) must end, bit for bit, where one session
    // ends, in both the average (`last/model`) and the trained weights (`last/trained`); and a
    // plain 20-step run trained on to 30 with averaging from 20 is that same run.
    let _rng = torch_rng();
    let (tmp, data, config, plain) = small_hgn_run(20);
    let averaging = TrainConfig {
        steps: 30,
        decay_steps: Some(20),
        average_weights_from: Some(20),
        ..plain.clone()
    };
    let straight = tmp.path().join("straight");
    tch::manual_seed(2);
    train(config.clone(), averaging.clone(), &data, &straight, &opts()).unwrap();
    let (model, trained) = ("last/model.safetensors", "last/trained.safetensors");
    let differ = |a: &str, b: &str| {
        let (a, b) = (
            checkpoint::read_tensors(&straight.join(a)).unwrap(),
            checkpoint::read_tensors(&straight.join(b)).unwrap(),
        );
        a.keys().any(|k| !a[k].equal(&b[k]))
    };
    assert!(
        differ(model, trained),
        "the average of steps 20-30 is not the step-30 weights"
    );

    let stopped = tmp.path().join("stopped");
    tch::manual_seed(2);
    for stop in [13, 9] {
        let o = TrainOptions {
            stop_after: Some(stop),
            ..opts()
        };
        assert!(
            !train(config.clone(), averaging.clone(), &data, &stopped, &o)
                .unwrap()
                .finished
        );
    }
    tch::manual_seed(99);
    assert!(
        train(config.clone(), averaging.clone(), &data, &stopped, &opts())
            .unwrap()
            .finished
    );

    let extended = tmp.path().join("extended");
    tch::manual_seed(2);
    assert!(
        train(config.clone(), plain, &data, &extended, &opts())
            .unwrap()
            .finished
    );
    tch::manual_seed(99);
    assert!(train(config, averaging, &data, &extended, &opts()).unwrap().finished);

    for other in [&stopped, &extended] {
        for file in [model, trained] {
            assert_same_tensors(&straight.join(file), &other.join(file));
        }
    }
}

#[test]
fn a_run_folder_of_another_config_is_refused_and_an_oversized_run_never_starts() {
    let _rng = torch_rng();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    common::damped_fall_dataset(&data, 1, 1, 60, 12);
    let out = tmp.path().join("run");
    train(
        common::small_model(Architecture::Hgn),
        common::budget(5),
        &data,
        &out,
        &opts(),
    )
    .unwrap();
    let mut other = common::small_model(Architecture::Hgn);
    other.latent = 16;
    let e = train(other, common::budget(5), &data, &out, &opts()).unwrap_err();
    assert!(
        matches!(e, TrainError::RunDir(_)) && e.to_string().contains("another config"),
        "{e}"
    );

    let big = tmp.path().join("big");
    common::damped_fall_dataset(&big, 1, 1, 3000, 8);
    let mut tight = common::budget(5);
    tight.memory_limit_gib = 1e-3;
    let fresh = tmp.path().join("tight");
    let e = train(
        common::small_model(Architecture::Gns),
        tight,
        &big,
        &fresh,
        &TrainOptions {
            check_memory: true,
            ..opts()
        },
    )
    .unwrap_err();
    match &e {
        TrainError::WouldNotFit {
            needed_gib, measured, ..
        } => assert!(*needed_gib > 1e-3 && *measured >= 1, "{e}"),
        other => panic!("expected WouldNotFit, got {other}"),
    }
    assert!(e.to_string().contains("not started"));
    assert!(!fresh.join("last").exists(), "no step was taken");
    // Evaluation scenes read whole (2 x 3000 particles x 8 frames: 0.5 MiB) past the limit:
    // refused from the headers, before the run folder exists.
    let mut tighter = common::budget(5);
    tighter.memory_limit_gib = 1e-4;
    let never = tmp.path().join("never");
    let e = train(common::small_model(Architecture::Hgn), tighter, &big, &never, &opts()).unwrap_err();
    assert!(
        e.to_string().contains("eval_scenes = ") && e.to_string().contains("not started"),
        "{e}"
    );
    assert!(!never.exists(), "nothing written");
    // That failed start trained nothing: the corrected rerun in the same folder goes ahead.
    train(
        common::small_model(Architecture::Hgn),
        common::budget(2),
        &big,
        &fresh,
        &opts(),
    )
    .unwrap();
    // A folder whose run.json does not parse is refused, never overwritten, checkpoint or not.
    let garbage = tmp.path().join("garbage");
    std::fs::create_dir_all(&garbage).unwrap();
    std::fs::write(garbage.join("run.json"), "not a stamp").unwrap();
    let e = train(
        common::small_model(Architecture::Hgn),
        common::budget(2),
        &data,
        &garbage,
        &opts(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("run.json"), "{e}");
    assert_eq!(
        std::fs::read_to_string(garbage.join("run.json")).unwrap(),
        "not a stamp"
    );
}

#[test]
fn a_second_training_on_a_folder_in_use_is_refused_naming_the_holder() {
    let _rng = torch_rng();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    common::damped_fall_dataset(&data, 1, 1, 40, 12);
    let out = tmp.path().join("run");
    let _first = dataset::lock::FolderLock::acquire(&out).unwrap();
    let e = train(
        common::small_model(Architecture::Hgn),
        common::budget(2),
        &data,
        &out,
        &opts(),
    )
    .unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains(&format!("process {}", std::process::id())) && text.contains("run"),
        "{text}"
    );
}

#[test]
fn the_training_loss_of_a_frame_without_noise_or_jitter_is_its_evaluation_error() {
    // Training and evaluation must see the same inputs and targets: on the same frame, with no
    // input noise and HGN's grid at the origin, the loss the trainer minimises is the one-step
    // error the evaluation reports. Noise and jitter then each change the loss, and only them.
    let _rng = torch_rng();
    let tmp = tempfile::tempdir().unwrap();
    common::damped_fall_dataset(tmp.path(), 1, 1, 60, 14);
    let manifest = Manifest::read(tmp.path()).unwrap();
    let scene = EvalScene::of(Scene::read(&tmp.path().join(&manifest.train[0])).unwrap());
    tch::manual_seed(3);
    let model = LearnedSimulator::new(
        common::small_model(Architecture::Hgn),
        Normaliser::from_stats(&manifest.stats),
        Device::Cpu,
    );
    let gaps = train::loss_gap(&model, &scene, 3, 1e-3, 1);
    assert_eq!(gaps.len(), (model.config.history..13).step_by(3).count());
    for g in &gaps {
        assert!(
            (g.plain - g.evaluation).abs() <= 1e-5 * g.evaluation.max(1e-12),
            "frame {}: {g:?}",
            g.frame
        );
        assert!(
            g.noise != g.plain && g.jitter != g.plain,
            "noise and jitter reach the loss: {g:?}"
        );
    }
}

#[test]
fn a_pushed_forward_example_starts_from_the_models_own_rollout_and_its_target_returns_to_the_true_velocity() {
    // The pushforward trick trains on the inputs a rollout makes: the history must be the
    // model's u-step rollout from the true frames (what `rollout` computes, bit for bit), and
    // the target the acceleration that brings the next velocity back to the truth's,
    // v_rolled + a = x[t+1] - x[t], so the model learns to undo its drift.
    let _rng = torch_rng();
    let scene = common::damped_fall_scene(2, 90, 16, "train");
    let stats = {
        let (v, a) = dataset::stats::scene_stats(&scene);
        dataset::NormalisationStats {
            velocity: v.finish(),
            acceleration: a.finish(),
        }
    };
    tch::manual_seed(6);
    let model = LearnedSimulator::new(
        common::small_model(Architecture::Hgn),
        Normaliser::from_stats(&stats),
        Device::Cpu,
    );
    let statics = SceneStatics::of(&scene);
    let (m, n, u, t) = (model.config.history, scene.header.particles, 3, 12);
    let block: Vec<f32> = (t - m - u..=t + 1).flat_map(|f| scene.frame(f).to_vec()).collect();
    let unroll = |steps| Unroll {
        model: &model,
        statics: &statics,
        ghosts: None,
        steps,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let ex = Example::pushed_forward(&block, n, m, unroll(u), 0.0, None, &mut rng);

    let init: Vec<&[f32]> = (t - m - u..=t - u).map(|f| scene.frame(f)).collect();
    let rolled = rollout(&model, &statics, &init, m + 1 + u, BlowUpLimits::default());
    let flat: Vec<f32> = ex.history.positions.iter().flatten().copied().collect();
    assert_eq!(flat, rolled.frame(m + u), "the history is the rollout's frame t");
    let x = |f: usize, i: usize| -> [f32; 3] {
        let p = scene.frame(f);
        [p[3 * i], p[3 * i + 1], p[3 * i + 2]]
    };
    let mut drift = 0.0f32;
    for i in 0..n {
        let (v, a) = (ex.history.velocity(i), ex.target[i]);
        let (next, now) = (x(t + 1, i), x(t, i));
        for k in 0..3 {
            let truth = next[k] - now[k];
            assert!(
                (v[k] + a[k] - truth).abs() <= 1e-6,
                "particle {i}: rolled velocity {} + target {} is not the true {truth}",
                v[k],
                a[k]
            );
            drift = drift.max((v[k] - (now[k] - x(t - 1, i)[k])).abs());
        }
    }
    assert!(
        drift > 1e-5,
        "the untrained model's rollout drifted ({drift:e}): the check above had teeth"
    );

    // No steps: the true history and target, as a plain draw makes them.
    let plain = Example::draw(&block[3 * n * u..], n, m, 0.0, None, &mut rng);
    let none = Example::pushed_forward(&block[3 * n * u..], n, m, unroll(0), 0.0, None, &mut rng);
    assert_eq!((&none.history, &none.target), (&plain.history, &plain.target));
}

#[test]
fn a_non_finite_loss_stops_training_naming_the_step_and_saves_nothing() {
    let _rng = torch_rng();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    common::damped_fall_dataset(&data, 1, 1, 40, 14);
    // A zero acceleration std makes every normalised target infinite: the loss is not finite.
    let path = data.join(dataset::manifest::MANIFEST_FILE);
    let mut manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    manifest["stats"]["acceleration"]["std"] = serde_json::json!([0.0, 0.0, 0.0]);
    std::fs::write(&path, manifest.to_string()).unwrap();
    let out = tmp.path().join("run");
    let err = train(
        common::small_model(Architecture::Hgn),
        common::budget(5),
        &data,
        &out,
        &opts(),
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("step 1:") && text.contains("not finite"), "{text}");
    assert!(
        !out.join("best").exists() && !out.join("last").exists(),
        "nothing saved"
    );
}
