//! `harness train` and `harness rollout` end to end on a small synthetic dataset: a run killed
//! mid-way resumes to the same weights, rollouts are scene files h5py reads, bad input fails
//! with the file and the problem named.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use dataset::Scene;

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

const SMALL_MODEL: &str = r#"
name = "small-hgn"
architecture = "hgn"
latent = 24
levels = 3
message_passing = 2
obstacles = "normals"
type_embedding = 4
history = 3
radius = 0.05
"#;

const BUDGET: &str = r#"
steps = 300
learning_rate = [1e-3, 1e-4]
noise_std = 3e-4
eval_every = 150
eval_scenes = 1
eval_rollout_frames = 10
checkpoint_every = 20
seed = 5
snapshot_every = 100
snapshot_at = [30]
"#;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn train_args<'a>(model: &'a Path, budget: &'a Path, data: &'a Path, out: &'a Path) -> Vec<&'a str> {
    let s = |p: &'a Path| p.to_str().unwrap();
    vec![
        "train",
        "--config",
        s(model),
        "--budget",
        s(budget),
        "--dataset",
        s(data),
        "--out",
        s(out),
        "--threads",
        "2",
    ]
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(HARNESS).args(args).output().expect("harness runs")
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn a_killed_training_run_resumes_to_the_same_weights_and_rolls_out_to_a_scene_file() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset::synthetic::damped_fall_dataset(&data, 2, 1, 120, 20).unwrap();
    let model = write(tmp.path(), "model.toml", SMALL_MODEL);
    let budget = write(tmp.path(), "budget.toml", BUDGET);

    let straight = tmp.path().join("straight");
    let o = run(&train_args(&model, &budget, &data, &straight));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("finished at step 300"), "{}", stderr(&o));

    // Kill a second run once it has checkpointed, then rerun the same command.
    let killed = tmp.path().join("killed");
    let mut child = Command::new(HARNESS)
        .args(train_args(&model, &budget, &data, &killed))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let state = killed.join("last/state.json");
    let start = Instant::now();
    while !state.exists() && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    child.wait().unwrap();
    let at_kill: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    let step = at_kill["step"].as_u64().unwrap();
    assert!(step > 0 && step < 300, "killed mid-run, at step {step}");
    let o = run(&train_args(&model, &budget, &data, &killed));
    assert!(o.status.success(), "{}", stderr(&o));

    let a = models::checkpoint::read_tensors(&straight.join("last/model.safetensors")).unwrap();
    let b = models::checkpoint::read_tensors(&killed.join("last/model.safetensors")).unwrap();
    assert!(
        a.keys().all(|k| a[k].equal(&b[k])),
        "the resumed run ends with other weights"
    );
    // The kept snapshots (for the bench's equal-budget comparisons) survive the kill too: the
    // same steps, the same weights, and training seconds that grow with the steps.
    let (kept, kept_again) = (train::snapshots(&straight).unwrap(), train::snapshots(&killed).unwrap());
    let steps = |s: &[train::Snapshot]| s.iter().map(|s| s.step).collect::<Vec<_>>();
    assert_eq!(steps(&kept), [30, 100, 200, 300]);
    assert_eq!(steps(&kept_again), steps(&kept));
    assert!(
        kept.windows(2).all(|w| w[0].train_seconds < w[1].train_seconds),
        "{kept:?}"
    );
    for (x, y) in kept.iter().zip(&kept_again) {
        let (a, b) = (
            models::checkpoint::read_tensors(&x.dir.join("model.safetensors")).unwrap(),
            models::checkpoint::read_tensors(&y.dir.join("model.safetensors")).unwrap(),
        );
        assert!(
            a.keys().all(|k| a[k].equal(&b[k])),
            "snapshot at step {} differs",
            x.step
        );
    }
    let rows = |p: &Path| std::fs::read_to_string(p.join("log.csv")).unwrap().lines().count();
    assert_eq!(rows(&straight), 3, "header + evaluations at 150 and 300");
    assert_eq!(rows(&killed), 3);

    // Rollout from the best checkpoint: a scene file with the ground truth's layout.
    let truth = data.join("valid/00000.h5");
    let out = tmp.path().join("rollout.h5");
    let rollout = |out: &Path, extra: &[&str]| {
        let best = straight.join("best");
        let mut args = vec![
            "rollout",
            "--checkpoint",
            best.to_str().unwrap(),
            "--scene",
            truth.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        run(&args)
    };
    let o = rollout(&out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (t, r) = (Scene::read(&truth).unwrap(), Scene::read(&out).unwrap());
    assert_eq!(
        (r.header.frames, r.header.particles),
        (t.header.frames, t.header.particles)
    );
    assert_eq!(r.frame(3), t.frame(3), "the first m + 1 frames are the ground truth's");
    assert_ne!(r.frame(19), t.frame(19));
    assert!(r.header.generator_version.contains("rollout of small-hgn"));

    // Past the scene's frames a rollout has nothing to be scored against: refused, naming both.
    let frames = (t.header.frames + 1).to_string();
    let o = rollout(&tmp.path().join("long.h5"), &["--frames", &frames]);
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains(&format!("--frames {frames}")) && e.contains("valid/00000.h5"),
        "{e}"
    );
    assert!(!tmp.path().join("long.h5").exists());
    // An --out that is a folder is refused before the rollout, naming the flag.
    let e = stderr(&rollout(tmp.path(), &[]));
    assert!(e.contains("--out") && e.contains("is a folder"), "{e}");

    // The dataset at every second frame (10 of its 20), evaluated with rollouts given from its
    // third frame on: each rollout holds the frames asked for, and the scores say which.
    let strided = tmp.path().join("stride2");
    let path = |p: &Path| p.to_str().unwrap().to_string();
    let o = run(&[
        "stride",
        "--dataset",
        &path(&data),
        "--every",
        "2",
        "--out",
        &path(&strided),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let scores = tmp.path().join("scores");
    let best = path(&straight.join("best"));
    let evaluate = |rollout_frames: &str| {
        run(&[
            "evaluate",
            "--checkpoint",
            &best,
            "--dataset",
            &path(&strided),
            "--scenes",
            "1",
            "--rollout-start",
            "2",
            "--rollout-frames",
            rollout_frames,
            "--out",
            &path(&scores),
        ])
    };
    let o = evaluate("6");
    assert!(o.status.success(), "{}", stderr(&o));
    let file = std::fs::read_dir(&scores)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .expect("the scores' JSON");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
    assert_eq!(v["scenes"][0]["frames"], 6, "{v}");
    // A window past the strided scenes' 10 frames is refused, naming the flag, not cut to fit.
    let o = evaluate("9");
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.contains("--rollout-frames 9") && e.contains("stride2"),
        "{e}"
    );
}

#[test]
fn bad_model_configs_checkpoints_and_datasets_are_named_in_the_error() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset::synthetic::damped_fall_dataset(&data, 1, 1, 40, 10).unwrap();
    let budget = write(tmp.path(), "budget.toml", BUDGET);
    let out = tmp.path().join("run");

    let typo = write(
        tmp.path(),
        "typo.toml",
        &SMALL_MODEL.replace("message_passing", "mesage_passing"),
    );
    let o = run(&train_args(&typo, &budget, &data, &out));
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("typo.toml") && e.contains("mesage_passing") && e.contains("line"),
        "{e}"
    );

    let ghost_hgn = write(
        tmp.path(),
        "ghost.toml",
        &SMALL_MODEL.replace("\"normals\"", "\"ghost-particles\""),
    );
    let e = stderr(&run(&train_args(&ghost_hgn, &budget, &data, &out)));
    assert!(e.contains("ghost.toml") && e.contains("GNS baseline"), "{e}");

    let e = stderr(&run(&train_args(
        &write(tmp.path(), "m.toml", SMALL_MODEL),
        &budget,
        &tmp.path().join("nowhere"),
        &out,
    )));
    assert!(e.contains("nowhere") && e.contains("manifest.json"), "{e}");

    let e = stderr(&run(&[
        "rollout",
        "--checkpoint",
        tmp.path().join("none").to_str().unwrap(),
        "--scene",
        "x.h5",
        "--out",
        "y.h5",
    ]));
    assert!(e.contains("none.json") && e.contains("no such checkpoint"), "{e}");

    // --stop-after 0 would still take a step: refused when parsed.
    let model = write(tmp.path(), "m.toml", SMALL_MODEL);
    let mut args = train_args(&model, &budget, &data, &out);
    args.extend(["--stop-after", "0"]);
    let o = run(&args);
    assert!(
        !o.status.success() && stderr(&o).contains("--stop-after"),
        "{}",
        stderr(&o)
    );
    assert!(!out.join("last").exists(), "no step was taken");
}
