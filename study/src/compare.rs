//! Training runs side by side (`harness bench curves`): the learning curves of runs that differ
//! in one option each (a budget's sampling, schedule, noise, loss; a model's size), drawn from
//! their `log.csv` on the same fixed scenes and frames, against training seconds (what a
//! budget buys) and against steps, with the better baseline as a line; and a table of what each
//! run changed against the first, its last evaluation and its lowest one-step error.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use models::baselines::EvalBaselines;
use tables::{Cell, TableBuilder};
use train::{LogRow, RunDir, RunStamp};

use crate::curves::{Metric, XAxis};
use crate::figures::{self, BASELINE_COLOUR, LinePlot, Series, Style};

/// A run folder and the name its curve carries.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledRun {
    pub label: String,
    pub dir: PathBuf,
}

impl std::str::FromStr for LabelledRun {
    type Err = String;

    /// `LABEL=DIR`, or `DIR` alone (labelled by its folder name).
    fn from_str(s: &str) -> Result<LabelledRun, String> {
        let (label, dir) = match s.split_once('=') {
            Some((l, d)) if !l.is_empty() && !d.is_empty() => (l.to_string(), PathBuf::from(d)),
            Some(_) => return Err(format!("{s:?}: expected LABEL=DIR or DIR")),
            None => {
                let dir = PathBuf::from(s);
                let label = dir.file_name().map(|n| n.to_string_lossy().into_owned());
                (label.ok_or_else(|| format!("{s:?}: a run folder has a name"))?, dir)
            }
        };
        Ok(LabelledRun { label, dir })
    }
}

/// One run as read back: its stamp (configs), its evaluations and the baselines on its frames.
struct Run {
    label: String,
    stamp: RunStamp,
    log: Vec<LogRow>,
    baselines: EvalBaselines,
}

/// The palette has 10 colours and the baseline takes one (`BASELINE_COLOUR`).
pub const MAX_RUNS: usize = 9;

fn read_run(r: &LabelledRun) -> Result<Run> {
    let dir = &r.dir;
    let stamp = RunDir::read_stamp(dir)?
        .with_context(|| format!("{}: no run.json here (not a training run folder)", dir.display()))?;
    let log = RunDir::read_log(dir)?;
    ensure!(
        !log.is_empty(),
        "{}: log.csv has no evaluation yet (a run logs one every eval_every steps)",
        dir.display()
    );
    let baselines = RunDir::read_baselines(dir).with_context(|| {
        format!(
            "{}: no baselines.json (written before a run's first step)",
            dir.display()
        )
    })?;
    Ok(Run {
        label: r.label.clone(),
        stamp,
        log,
        baselines,
    })
}

/// Curves are comparable only on the same scenes and frames: the same dataset and the same
/// evaluation plan give the same baselines, to the bit.
fn check_comparable(runs: &[Run]) -> Result<()> {
    let first = &runs[0];
    for r in &runs[1..] {
        if r.stamp.dataset != first.stamp.dataset {
            bail!(
                "{} trained on {} and {} on {}: curves on different datasets do not compare",
                first.label,
                first.stamp.dataset,
                r.label,
                r.stamp.dataset
            );
        }
        if r.baselines != first.baselines {
            bail!(
                "{} and {} were evaluated on different scenes or frames (their baselines differ: \
                 eval_scenes, eval_frame_stride or eval_rollout_frames): their curves do not compare",
                first.label,
                r.label
            );
        }
    }
    Ok(())
}

/// `key = value` for each setting of `other` that differs from `first`'s (model, then
/// budget), in the configs' own spelling; the evaluation plan and snapshots are left out (the
/// same on comparable runs, or no bearing on training).
fn differences(first: &RunStamp, other: &RunStamp) -> Vec<String> {
    const IGNORED: [&str; 8] = [
        "eval_every",
        "eval_scenes",
        "eval_rollout_frames",
        "eval_frame_stride",
        "checkpoint_every",
        "snapshot_every",
        "snapshot_at",
        "memory_limit_gib",
    ];
    let mut out = Vec::new();
    for (a, b) in [
        (settings(&first.model), settings(&other.model)),
        (settings(&first.train), settings(&other.train)),
    ] {
        let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
        for k in keys.into_iter().filter(|k| !IGNORED.contains(&k.as_str())) {
            match (a.get(k), b.get(k)) {
                (x, Some(y)) if x != Some(y) => out.push(format!("{k} = {y}")),
                (Some(_), None) => out.push(format!("{k} unset")),
                _ => {}
            }
        }
    }
    out
}

/// A config as a flat `key -> TOML value` table (nested tables inline), for `differences`.
fn settings(config: &impl serde::Serialize) -> BTreeMap<String, String> {
    match toml::Value::try_from(config) {
        Ok(toml::Value::Table(t)) => t.into_iter().map(|(k, v)| (k, text(&v))).collect(),
        _ => BTreeMap::new(),
    }
}

/// A value as a config file spells it: an f32 setting widened to f64 (noise_std's 0.000424264
/// as 0.00042426399886608124) is printed as the f32 it was.
fn text(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) if (*f as f32) as f64 == *f => {
            let short = format!("{}", *f as f32);
            // TOML spells a whole float 1.0, not 1.
            if short.contains(['.', 'e', 'i', 'N']) {
                short
            } else {
                format!("{short}.0")
            }
        }
        toml::Value::Array(a) => format!("[{}]", a.iter().map(text).collect::<Vec<_>>().join(", ")),
        other => other.to_string(),
    }
}

/// The palette index of the k-th run: every colour but the baseline's grey.
fn run_colour(k: usize) -> usize {
    if k < BASELINE_COLOUR { k } else { k + 1 }
}

fn plot(runs: &[Run], metric: Metric, by_seconds: bool, title: &str) -> LinePlot {
    let x = |r: &LogRow| XAxis::of(by_seconds).value(r);
    let mut series: Vec<Series> = runs
        .iter()
        .enumerate()
        .map(|(k, run)| Series {
            label: run.label.clone(),
            points: run.log.iter().map(|r| (x(r), metric.of(r))).collect(),
            style: Style::LineAndPoints,
            names: vec![],
            colour: Some(run_colour(k)),
        })
        .collect();
    let xs = runs.iter().flat_map(|r| r.log.iter().map(x));
    let (lo, hi) = xs.fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    series.push(Series {
        label: metric.baseline_name(),
        points: vec![
            (lo, metric.baseline(&runs[0].baselines)),
            (hi, metric.baseline(&runs[0].baselines)),
        ],
        style: Style::Line,
        names: vec![],
        colour: Some(BASELINE_COLOUR),
    });
    LinePlot {
        title: format!("{} MSE during training: {title}", metric.name()),
        x_label: if by_seconds {
            "training seconds"
        } else {
            "training step"
        }
        .into(),
        y_label: metric.axis().into(),
        log_x: false,
        log_y: true,
        series,
    }
}

fn table(runs: &[Run]) -> TableBuilder {
    let mut t = TableBuilder::new(&[
        "run",
        "differs from the first",
        "steps",
        "train s",
        "steps/s",
        "one-step MSE",
        "one-step ratio",
        "lowest one-step (step)",
        "rollout MSE (m^2)",
        "rollout ratio",
        "blow-ups",
    ]);
    let (b1, b2) = (
        Metric::OneStep.baseline(&runs[0].baselines),
        Metric::Rollout.baseline(&runs[0].baselines),
    );
    for run in runs {
        let last = run.log.last().expect("read_run refuses an empty log");
        let lowest = run
            .log
            .iter()
            .min_by(|a, b| a.one_step_valid.total_cmp(&b.one_step_valid))
            .expect("a row");
        let changed = differences(&runs[0].stamp, &run.stamp);
        t.row(vec![
            run.label.as_str().into(),
            if changed.is_empty() {
                "-".into()
            } else {
                changed.join(", ").into()
            },
            (last.step as usize).into(),
            last.elapsed_s.into(),
            (last.step as f64 / last.elapsed_s.max(1e-9)).into(),
            last.one_step_valid.into(),
            (last.one_step_valid / b1).into(),
            Cell::from(format!("{} ({})", tables::number(lowest.one_step_valid), lowest.step)),
            last.rollout_valid.into(),
            (last.rollout_valid / b2).into(),
            last.rollout_blow_ups.into(),
        ]);
    }
    t
}

/// Reads `runs`, draws their curves and writes `<out>/CURVES.md` beside `figures/` and
/// `tables/`; returns the markdown's path.
pub fn write(runs: &[LabelledRun], out: &Path, title: &str) -> Result<PathBuf> {
    ensure!(!runs.is_empty(), "no runs given (--run LABEL=DIR, once a run)");
    ensure!(
        runs.len() <= MAX_RUNS,
        "{} runs: at most {MAX_RUNS} fit the palette (one colour a run besides the baseline's)",
        runs.len()
    );
    let runs: Vec<Run> = runs.iter().map(read_run).collect::<Result<_>>()?;
    check_comparable(&runs)?;
    let mut md = format!(
        "# {title}\n\nRuns on `{}`, each evaluated every `eval_every` steps on the same fixed validation scenes and \
         frames (its budget's `eval_scenes`, `eval_frame_stride`, `eval_rollout_frames`), against training seconds \
         (evaluations excluded) and against steps. Ratios: over the better baseline on those frames (one step: \
         {}; rollout: {}).\n\n",
        runs[0].stamp.dataset,
        tables::number(Metric::OneStep.baseline(&runs[0].baselines)),
        tables::number(Metric::Rollout.baseline(&runs[0].baselines)),
    );
    let text = tables::write(table(&runs), &out.join("tables"), "curves")?;
    let _ = write!(md, "{text}\n(`tables/curves.csv`, `.parquet`)\n\n");
    for metric in [Metric::OneStep, Metric::Rollout] {
        for (by_seconds, suffix) in [(true, "-time"), (false, "")] {
            let stem = format!("curves-{}{suffix}", metric.name());
            figures::save(&plot(&runs, metric, by_seconds, title), &out.join("figures"), &stem)
                .map_err(anyhow::Error::msg)?;
            let _ = writeln!(
                md,
                "![{} MSE against {}](figures/{stem}.png)\n",
                metric.name(),
                if by_seconds { "training seconds" } else { "steps" }
            );
        }
    }
    let path = out.join("CURVES.md");
    std::fs::write(&path, md).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::baselines::TrainValid;

    const MODEL: &str = "name = \"hgn\"\narchitecture = \"hgn\"\nmessage_passing = 1\nobstacles = \"normals\"\n";
    const BUDGET: &str = "steps = 20\nlearning_rate = [1e-3, 1e-4]\neval_every = 10\n\
                          eval_scenes = 2\ncheckpoint_every = 10\nseed = 1\n";
    /// The rest of the first run's budget; the others spell their own noise.
    const PLAIN: &str = "noise_std = 0.0003\n";

    fn baselines(one_step: f64) -> EvalBaselines {
        EvalBaselines {
            constant_velocity: TrainValid {
                train: 6.0,
                valid: one_step,
            },
            gravity: Some(TrainValid {
                train: 6.0,
                valid: one_step + 1.0,
            }),
            stay: TrainValid { train: 0.3, valid: 0.4 },
            ballistic: TrainValid { train: 0.2, valid: 0.2 },
        }
    }

    /// A run folder as training leaves it: run.json, log.csv (valid one-step and rollout per
    /// row, 2 s a row), baselines.json.
    fn run(dir: &Path, budget_extra: &str, rows: &[(u64, f64, f64)], b: EvalBaselines) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        let stamp = RunStamp {
            model: dataset::config_file::parse(MODEL).unwrap(),
            train: dataset::config_file::parse(&format!("{BUDGET}{budget_extra}")).unwrap(),
            dataset: "quick".into(),
        };
        std::fs::write(dir.join("run.json"), serde_json::to_string(&stamp).unwrap()).unwrap();
        let lines: Vec<String> = rows
            .iter()
            .enumerate()
            .map(|(k, &(step, one_step, rollout))| {
                LogRow {
                    step,
                    learning_rate: 1e-3,
                    train_loss: 1.0,
                    one_step_train: 9.0,
                    one_step_valid: one_step,
                    rollout_train: 0.5,
                    rollout_valid: rollout,
                    rollout_blow_ups: 0,
                    elapsed_s: 2.0 * (k + 1) as f64,
                    steps_per_s: 5.0,
                }
                .to_line()
            })
            .collect();
        std::fs::write(
            dir.join("log.csv"),
            format!("{}\n{}\n", LogRow::HEADER, lines.join("\n")),
        )
        .unwrap();
        std::fs::write(dir.join("baselines.json"), serde_json::to_string(&b).unwrap()).unwrap();
        dir.to_path_buf()
    }

    fn labelled(label: &str, dir: PathBuf) -> LabelledRun {
        LabelledRun {
            label: label.into(),
            dir,
        }
    }

    #[test]
    fn a_run_is_named_label_equals_dir_or_by_its_folder() {
        let r: LabelledRun = "half noise=/runs/a".parse().unwrap();
        assert_eq!(r, labelled("half noise", "/runs/a".into()));
        assert_eq!("/runs/recipe".parse::<LabelledRun>().unwrap().label, "recipe");
        assert!("=/runs/a".parse::<LabelledRun>().is_err(), "an empty label is refused");
        assert!("x=".parse::<LabelledRun>().is_err(), "an empty folder is refused");
    }

    /// The table states what each run changed (the budget's spelling) and its ratio to the
    /// better baseline on the shared frames; the four figures are drawn.
    #[test]
    fn runs_side_by_side_give_their_changes_ratios_and_four_figures() {
        let tmp = tempfile::tempdir().unwrap();
        let first = run(
            &tmp.path().join("a"),
            PLAIN,
            &[(10, 4.0, 0.3), (20, 3.0, 0.25)],
            baselines(5.0),
        );
        let second = run(
            &tmp.path().join("b"),
            "sampling = \"impact\"\nclip_grad_norm = 1.0\nnoise_std = 0.000424264\n",
            &[(10, 3.5, 0.2), (20, 2.0, 0.1)],
            baselines(5.0),
        );
        let out = tmp.path().join("out");
        let md = write(
            &[labelled("uniform", first), labelled("impact", second)],
            &out,
            "options",
        )
        .unwrap();
        let text = std::fs::read_to_string(md).unwrap();
        let row = |label: &str| {
            text.lines()
                .find(|l| l.starts_with(&format!("| {label} |")))
                .unwrap_or_else(|| panic!("a row for {label}: {text}"))
                .to_string()
        };
        let impact = row("impact");
        assert!(
            impact.contains("sampling = \"impact\"") && impact.contains("clip_grad_norm = 1.0"),
            "{impact}"
        );
        assert!(
            impact.contains("noise_std = 0.000424264,"),
            "an f32 as its config spells it: {impact}"
        );
        assert!(
            !impact.contains("eval_every"),
            "the evaluation plan is not a change: {impact}"
        );
        // The better one-step baseline is the constant velocity's 5.0: 2.0 / 5 = 0.4; the
        // better rollout baseline the ballistic's 0.2: 0.1 / 0.2 = 0.5.
        assert!(impact.contains("| 0.4 |") && impact.contains("| 0.5 |"), "{impact}");
        assert!(
            impact.contains("2 (20)"),
            "the lowest one-step error and its step: {impact}"
        );
        assert!(row("uniform").contains("| - |"), "the first run changes nothing");
        for stem in [
            "curves-one-step",
            "curves-one-step-time",
            "curves-rollout",
            "curves-rollout-time",
        ] {
            assert!(out.join("figures").join(format!("{stem}.png")).is_file(), "{stem}");
        }
    }

    #[test]
    fn runs_on_other_frames_or_without_a_log_are_refused_by_name() {
        let tmp = tempfile::tempdir().unwrap();
        let a = run(&tmp.path().join("a"), PLAIN, &[(10, 4.0, 0.3)], baselines(5.0));
        let b = run(&tmp.path().join("b"), PLAIN, &[(10, 4.0, 0.3)], baselines(7.0));
        let out = tmp.path().join("out");
        let e = write(&[labelled("a", a.clone()), labelled("b", b)], &out, "x").unwrap_err();
        assert!(e.to_string().contains("different scenes or frames"), "{e}");
        let empty = tmp.path().join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let e = write(&[labelled("a", a), labelled("empty", empty.clone())], &out, "x").unwrap_err();
        assert!(
            e.to_string().contains(&empty.display().to_string()) && e.to_string().contains("run.json"),
            "{e}"
        );
    }
}
