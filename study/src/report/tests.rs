use super::*;
use crate::DatasetKind;
use crate::records::SolverStride;
use eval::accuracy::{AccuracyOptions, accuracy};
use eval::fixtures::{bench_of, result};

/// A results folder as a bench leaves it: one trained run (log, baselines, state), its
/// accuracy record, and a timing record with frames skipped for memory.
fn fixture(dir: &Path) {
    let data = dir.join("data");
    let manifest = dataset::synthetic::damped_fall_dataset(&data, 1, 2, 40, 14).unwrap();
    let model = eval::fixtures::tiny_hgn(&manifest.stats);
    let stages = dir.join("stages");
    std::fs::create_dir_all(&stages).unwrap();
    let run_dir = dir.join("runs").join("tiny");
    std::fs::create_dir_all(run_dir.join("last")).unwrap();
    let row = |step, one_step_train, one_step_valid, rollout_train, rollout_valid| train::LogRow {
        step,
        learning_rate: 1e-4,
        train_loss: 1.0,
        one_step_train,
        one_step_valid,
        rollout_train,
        rollout_valid,
        rollout_blow_ups: 0,
        elapsed_s: 1.0,
        steps_per_s: 10.0,
    };
    let log = [row(10, 2.0, 3.0, 0.1, 0.2), row(20, 1.5, 2.5, 0.08, 0.15)]
        .map(|r| r.to_line())
        .join("\n");
    std::fs::write(run_dir.join("log.csv"), format!("{}\n{log}\n", train::LogRow::HEADER)).unwrap();
    let baselines = models::baselines::EvalBaselines {
        constant_velocity: models::baselines::TrainValid { train: 4.0, valid: 5.0 },
        gravity: Some(models::baselines::TrainValid { train: 4.0, valid: 5.0 }),
        stay: models::baselines::TrainValid { train: 0.3, valid: 0.4 },
        ballistic: models::baselines::TrainValid { train: 0.2, valid: 0.3 },
    };
    std::fs::write(
        run_dir.join("baselines.json"),
        serde_json::to_string(&baselines).unwrap(),
    )
    .unwrap();
    let state = train::TrainState {
        step: 20,
        train_seconds: 12.5,
        ..Default::default()
    };
    std::fs::write(
        run_dir.join("last").join("state.json"),
        serde_json::to_string(&state).unwrap(),
    )
    .unwrap();
    let run = TrainedRun {
        dataset_kind: DatasetKind::Obstacles,
        dataset_dir: data.clone(),
        model: "tiny".into(),
        config: "tiny.toml".into(),
        run_dir,
        seed_of: None,
    };
    std::fs::write(stages.join("train-tiny.json"), serde_json::to_string(&run).unwrap()).unwrap();
    let a = accuracy(&model, &data, &AccuracyOptions::default()).unwrap();
    let budget_row = |model: &str, budget, step: Option<u64>, summary, scenes| crate::records::BudgetRow {
        model: model.into(),
        budget,
        step,
        train_seconds: step.map(|s| s as f64 * 0.625),
        summary,
        scenes,
    };
    // A second model at the same steps with twice tiny's errors on every scene.
    let scenes = crate::records::SceneErrors::of(&a);
    let doubled: Vec<crate::records::SceneErrors> = scenes
        .iter()
        .map(|e| crate::records::SceneErrors {
            one_step: 2.0 * e.one_step,
            rollout: 2.0 * e.rollout,
            ..e.clone()
        })
        .collect();
    let budgets = BudgetsRecord {
        dataset_kind: DatasetKind::Obstacles,
        split: dataset::Split::Valid,
        scenes: 1,
        frame_stride: 20,
        rollout_frames: 12,
        rollout_start: 30,
        steps: 20,
        seconds: 12.5,
        rows: vec![
            budget_row(
                "tiny",
                crate::records::Budget::EqualSteps,
                Some(20),
                Some(a.summary()),
                scenes,
            ),
            budget_row(
                "twice",
                crate::records::Budget::EqualSteps,
                Some(20),
                Some(a.summary()),
                doubled,
            ),
            budget_row("late", crate::records::Budget::EqualSeconds, None, None, vec![]),
        ],
    };
    std::fs::write(
        stages.join("budgets-obstacles.json"),
        serde_json::to_string(&budgets).unwrap(),
    )
    .unwrap();
    // The floor: one twin of valid/0, every particle 1 mm off in x, y and z at every frame.
    let valid0 = models::trajectory::EvalScene::of(Scene::read(&data.join(&manifest.valid[0])).unwrap());
    let twin: Vec<f32> = valid0.positions.iter().map(|x| x + 1e-3).collect();
    let floor = eval::predictability::Predictability {
        dataset: a.dataset.clone(),
        split: a.split.clone(),
        twins: vec![eval::predictability::score_twin(&valid0, twin, 4, 1e-3, 1)],
    };
    std::fs::write(
        stages.join("predictability.json"),
        serde_json::to_string(&floor).unwrap(),
    )
    .unwrap();
    let record = AccuracyRecord {
        dataset_kind: DatasetKind::Obstacles,
        accuracy: a,
        weights: Some(train::EvaluatedWeights {
            folder: "best".into(),
            step: 20,
            train_seconds: 12.5,
            averaged_from: Some(10),
        }),
        rollout_file: None,
        truth_file: None,
    };
    std::fs::write(
        stages.join("accuracy-obstacles-tiny-valid.json"),
        serde_json::to_string(&record).unwrap(),
    )
    .unwrap();
    // The same model again with a second seed (its record a copy under its own name).
    let seed2 = TrainedRun {
        model: "tiny-seed2".into(),
        config: "tiny-seed2.toml".into(),
        seed_of: Some(("tiny.toml".into(), 2)),
        ..run.clone()
    };
    std::fs::write(
        stages.join("train-tiny-seed2.json"),
        serde_json::to_string(&seed2).unwrap(),
    )
    .unwrap();
    let mut again = record.clone();
    again.accuracy.model = "tiny-seed2".into();
    std::fs::write(
        stages.join("accuracy-obstacles-tiny-seed2-valid.json"),
        serde_json::to_string(&again).unwrap(),
    )
    .unwrap();
    let bench = bench_of(vec![
        result("hgn", 10.0, Some(20.0), None),
        result("gns", 50.0, Some(100.0), Some("2 frames need 30 GiB")),
        result("gns-ghost", 80.0, None, Some("would need 40 GiB")),
    ]);
    std::fs::write(stages.join("timing.json"), serde_json::to_string(&bench).unwrap()).unwrap();
    let checks = vec![commands::PhysicsCheck {
        scene: "sand column on the floor".into(),
        criterion: "flank angle in [20, 34] degrees".into(),
        measured: "26.1 degrees".into(),
        holds: Some(true),
    }];
    std::fs::write(stages.join("physics.json"), serde_json::to_string(&checks).unwrap()).unwrap();
}

#[test]
fn the_report_reads_every_model_against_its_baselines_and_keeps_the_caveats() {
    let tmp = tempfile::tempdir().unwrap();
    fixture(tmp.path());
    let md = std::fs::read_to_string(write(tmp.path()).unwrap()).unwrap();
    for column in [
        "constant velocity",
        "gravity",
        "ratio (paired 95%)",
        "against",
        "walls",
        "averaged from",
        "steps",
        "train s",
        "frame p90",
        "stay",
        "ballistic",
        "survived",
        "MSE@5 (LB)",
        "Sinkhorn (eps fixed)",
        "entered obstacles (ballistic; truth)",
    ] {
        assert!(md.contains(column), "the accuracy tables lack {column:?}:\n{md}");
    }
    assert!(
        md.contains("| obstacles | tiny | valid (development) | project | 20 | 12.5 | 10 |"),
        "the split's role, the walls and the evaluated weights' steps, seconds and averaging: {md}"
    );
    assert!(md.contains("walls = project") || md.contains("`project` moves it back"));
    assert!(
        md.contains("Seed spread")
            && md.contains("| obstacles | tiny | valid (development) | project | tiny, tiny-seed2 |"),
        "a model's seeds grouped under its first run's name: {md}"
    );
    let by_material = md
        .split("Rollouts by material")
        .nth(1)
        .and_then(|s| s.split("Per scene").next());
    assert!(
        by_material.is_some_and(|t| ["water", "sand", "snow"]
            .iter()
            .any(|m| t.contains(&format!("| obstacles | tiny | valid (development) | project | {m} |")))),
        "the rollout error split by material, a row per material: {md}"
    );
    let floor = md
        .split("## The predictability floor")
        .nth(1)
        .and_then(|s| s.split("\n## ").next());
    assert!(
        floor.is_some_and(|t| t.contains("| 1e-3 | all | 1 | 3.00e-6 |") && t.contains(" tiny 0.")),
        "the MPM's twins, the model's ratio beside them: {md}"
    );
    assert!(md.contains("a lower bound"), "the timing caveat reaches the report");
    assert!(
        md.contains("## Equal budgets")
            && md.contains("12-frame rollouts from frame 30")
            && md.contains("| obstacles | equal steps | tiny | 20 | 12.5")
            && md.contains("| obstacles | equal training seconds | late | - | - | - |"),
        "each model at each budget, and a run with no weights within it shown as such: {md}"
    );
    assert!(
        md.contains("| obstacles | equal steps | tiny | twice | 0.50x [0.50, 0.50], lower on 2/2 | 0.50x [0.50, 0.50], lower on 2/2 |"),
        "each model against each later one, paired by scene: {md}"
    );
    assert!(
        md.contains("## The solver's physics") && md.contains("| sand column on the floor | flank angle"),
        "the physics checks reach the report"
    );
    assert!(
        md.contains("| graph | ") && md.contains("(25%)"),
        "the profile's stages with their share of the frame: {md}"
    );
    assert!(
        md.contains("11.260 (estimated)"),
        "the paper's estimated figure is marked"
    );
    assert!(
        md.contains(eval::bench_models::CEILING_CAPTION) && md.contains("- hgn on quick (1 particles): inference"),
        "the speed ceiling and HGN's targets against it reach the report: {md}"
    );
    assert!(md.contains("n/a (would need 40 GiB)"));
    assert!(
        tmp.path()
            .join("figures")
            .join("curves-obstacles-one-step.png")
            .exists()
            && tmp
                .path()
                .join("figures")
                .join("curves-obstacles-one-step-time.png")
                .exists(),
        "the training curves against steps and against training seconds"
    );
}

#[test]
fn a_baseline_decades_below_every_curve_is_named_in_the_legend_not_drawn() {
    // A run whose log rolls out from frame 0 (GNS's) has a ballistic baseline of ~1e-11,
    // exact in free fall; drawn, it would stretch the log axis over 10 decades.
    let tmp = tempfile::tempdir().unwrap();
    fixture(tmp.path());
    let tiny: TrainedRun =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("stages").join("train-tiny.json")).unwrap())
            .unwrap();
    let far_dir = tmp.path().join("runs").join("far");
    std::fs::create_dir_all(&far_dir).unwrap();
    std::fs::copy(tiny.run_dir.join("log.csv"), far_dir.join("log.csv")).unwrap();
    let mut b: models::baselines::EvalBaselines =
        serde_json::from_str(&std::fs::read_to_string(tiny.run_dir.join("baselines.json")).unwrap()).unwrap();
    b.ballistic.valid = 1e-11;
    std::fs::write(far_dir.join("baselines.json"), serde_json::to_string(&b).unwrap()).unwrap();
    let far = TrainedRun {
        model: "far".into(),
        run_dir: far_dir,
        ..tiny.clone()
    };
    let plot = curve_plot(&[tiny, far], DatasetKind::Obstacles, Metric::Rollout, XAxis::Step);
    let drawn: Vec<f64> = plot
        .series
        .iter()
        .filter(|s| s.colour == Some(BASELINE_COLOUR))
        .map(|s| s.points[0].1)
        .collect();
    // The tiny run's better rollout baseline (ballistic 0.3) is drawn; far's 1e-11 is not.
    assert_eq!(drawn, vec![0.3], "baselines drawn");
    let legend = &plot
        .series
        .iter()
        .find(|s| s.colour == Some(BASELINE_COLOUR))
        .unwrap()
        .label;
    assert!(
        legend.contains("on far's frames 1.0e-11, off the axis"),
        "the hidden baseline is named: {legend}"
    );
}

#[test]
fn the_pareto_front_keeps_only_points_nothing_beats_on_both_axes() {
    let p = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (2.0, 3.0)];
    assert_eq!(pareto(&p), vec![true, true, false, true, true]);
}

#[test]
fn the_solver_comparison_pairs_both_sides_timed_on_one_named_host() {
    // Two scenes where the MPM takes twice the model's CPU seconds and 4x its wall time:
    // the paired ratios are exactly 2 and 4 with intervals of zero width, the host named.
    let scene = |name: &str, mpm: f64| SolverScene {
        scene: name.into(),
        particles: 30_000,
        frames: 20,
        mpm_cpu_seconds_per_frame: Some(mpm),
        mpm_wall_seconds_per_frame: Some(mpm),
        mpm_reproduced: Some(true),
        mpm_substeps_per_frame: 12.0,
        model_cpu_seconds_per_frame: Some(mpm / 2.0),
        model_ms_per_frame: 1e3 * mpm / 4.0,
        model_frames_reached: 20,
        model_rollout_mse: 0.01,
        blow_up: None,
        // Sleeping: a tenth of the model's CPU seconds (20x faster than the MPM), 1.1x its error.
        sleeping: Some(SleepingRollout {
            rule: models::sleep::SleepRule::default(),
            cpu_seconds_per_frame: Some(mpm / 20.0),
            ms_per_frame: 1e3 * mpm / 40.0,
            rollout_mse: 0.011,
            frames_reached: 20,
            awake_fraction: 0.25,
        }),
    };
    let record = SolverRecord {
        groups_factor: 10,
        model: "hgn".into(),
        model_threads: 2,
        dataset_dir: PathBuf::from("data"),
        scenes: vec![scene("valid/0", 0.4), scene("valid/1", 0.6)],
        host: Some(eval::host::Host {
            cpu: "Test CPU".into(),
            flags: vec!["avx2".into()],
            logical_cpus: 2,
        }),
        matmul_gflops: Some(150.0),
        strides: vec![],
    };
    let md = solver_caption(&record);
    assert!(
        md.contains("Test CPU (avx2; 2 logical CPUs), 2048^3 f32 matmul 150 GFLOP/s"),
        "{md}"
    );
    assert!(
        md.contains("CPU seconds, paired over scenes: 2.00x [2.00, 2.00], lower on 0/2"),
        "{md}"
    );
    assert!(
        md.contains("wall seconds, paired over scenes: 4.00x [4.00, 4.00], lower on 0/2"),
        "{md}"
    );
    assert_eq!(solver_ratios(&record.scenes[0]), (Some(2.0), Some(4.0)));
    assert!(
        md.contains("25% of the particles awake on average: MPM / model in CPU seconds 20.00x [20.00, 20.00], lower on 0/2; rollout MSE with sleeping / without 1.10x [1.10, 1.10], lower on 0/2"),
        "{md}"
    );
    // The model at 4 frames a step, twice as cheap a simulated frame as at 1: its own lines.
    let faster = |c: &SolverScene| SolverScene {
        model_cpu_seconds_per_frame: c.model_cpu_seconds_per_frame.map(|x| x / 2.0),
        ..c.clone()
    };
    let record = SolverRecord {
        strides: vec![SolverStride {
            frames_per_step: 4,
            model: "hgn-stride4".into(),
            scenes: record.scenes.iter().map(faster).collect(),
        }],
        ..record
    };
    let md = solver_caption(&record);
    assert!(md.contains("- hgn-stride4 at 4 frames a step"), "{md}");
    assert!(
        md.contains("  - MPM / hgn-stride4 in CPU seconds, paired over scenes: 4.00x [4.00, 4.00]"),
        "{md}"
    );
    assert!(
        md.contains("MPM / hgn in CPU seconds, paired over scenes: 2.00x"),
        "{md}"
    );
}
